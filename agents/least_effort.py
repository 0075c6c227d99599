"""Least-effort stimulation that brakes at a given pedal force (the driver of the publication's
Fig. 1, SPEC section 10).

Fig. 1 of Hardin, Su & van den Bogert (2004) shows the driver "braking prior to the crash with
muscles at minimal activation and with a brake pedal force of 400 N".  SPEC section 10 reads this
as the least-effort stimulation that brakes at 400 N::

    minimise   sum_i u_i^2            over u in [0, 1]^6 (MUSCLE_NAMES order)
    subject to BF(u) = target

where BF(u) is the pre-impact pedal force of a braking-only trial,
``simulate_trial(u, params=params, pulse=pulse, crash="none").pre_impact["pedal_force"]``: the
driver ramps from the relaxed seated state to ``u`` in 0.5 s and holds it for 0.5 s (SPEC
section 7).

    from agents.least_effort import least_effort_stimulation
    result = least_effort_stimulation(400.0)
    result.stimulation, result.pedal_force, result.sum_of_squares, result.posture["knee_angle"]

Choices (and why):

* **The stimulation floor.**  The protocol raises every stimulation below
  ``params.muscles.min_stimulation`` (0.005) to that floor, so BF is flat below it and has a kink
  at it.  The search therefore runs on [floor, 1]^6, free of that kink, and the sum of squares
  is that of the stimulation the model actually receives.  A muscle the optimum does not use
  sits at the floor (0.005, contributing 2.5e-5 to the sum of squares).
* **Roughness of BF.**  BF is a deterministic function of ``u`` but not a smooth one: with
  the integrator's default steps (ROS34PW2, largest step 5 ms before impact,
  ``params.integrator.max_step``) the pre-impact sample wobbles by 0.1-0.3 N (about 3e-4
  relative) from one stimulation to the next (brake-env 0.1's ROS2 with 2 ms steps: 0.2-0.5 N;
  ROS34PW2 with 2 ms steps: 0.01-0.04 N).  Everything below is sized for that roughness.
* **Gradients.**  Central finite differences of BF with step ``fd_step`` (default 1e-2;
  one-sided at the bounds), the 12 trials of a stencil simulated as one batch: the roughness
  then costs at most ~30 N per unit stimulation in a gradient whose large components are
  250-1400 N per unit.  Steps of 2e-3 and 5e-3 leave SLSQP wandering to its iteration limit.
* **Optimiser.**  SLSQP with the equality constraint BF = target and its finite-difference
  Jacobian, the analytic gradient of the objective and bounds [floor, 1], from several
  feasible starts: the uniform direction (1, ..., 1) and ``n_random`` random directions from
  ``numpy.random.default_rng(seed)``, each scaled along its ray to the first point where BF
  reaches the target (directions that cannot reach it inside the box are skipped).  The
  objective is scaled to 1 at the start and the constraint so that SLSQP's ``ftol`` test
  accepts |BF - target| <= ``CONSTRAINT_TOL`` (0.5 N, the roughness; the default scaling would
  ask for 0.04 N, which rough BF never gives, and SLSQP would run to its iteration limit).  A
  callback (:class:`_Stall`) ends a run whose last iterates sit on the constraint without
  moving the sum of squares by more than ``STALL_RTOL``.  Runs that end off the constraint
  (more than 2 % of the target, e.g. when the first linearised step jumps to a vasti-only
  stimulation whose foot has left the toepan) are discarded.
* **Exact constraint.**  Every kept run is scaled along its own direction,
  u = clip(s * u_end, floor, 1), with ``s`` from brentq on BF(u(s)) = target, and the runs are
  compared by the sum of squares there; the smallest wins.  (A polish, SLSQP again from the
  best end point with a tighter ``ftol``, was tried: under BF's roughness it changes the sum of
  squares by less than the roughness does, so it is not done.)  The result is re-simulated with
  :func:`brake_env.simulate_trial` and must brake at the target within ``tol`` (default 1 N),
  else RuntimeError.  The sum of squares of the optimum is known to about 1e-3 relative (BF's
  roughness moves the level set BF = target by that much).
* **Report.**  :class:`OptimiserReport` lists every start, the number of trials simulated, the
  wall time, the Lagrange multiplier and the relative KKT stationarity residual
  ``|P(2u - lambda grad BF)| / |2u|`` over the muscles that are not at a bound.

BF along a ray from the relaxed driver usually rises, peaks and falls again (the foot rolls off
the toepan when the knee extensors dominate), so "the" scale of a direction is the first
crossing of the target, which is also the cheapest point on that ray.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from types import MappingProxyType
from typing import Any

import numpy as np
from scipy.optimize import brentq, minimize

from brake_env import MUSCLE_NAMES, CrashPulse, ModelParams, simulate_trial, simulate_trials

POSTURE_NAMES = ("pedal_force", "heel_distance", "hip_angle", "knee_angle", "ankle_angle",
                 "hat_com_height", "achilles_force", "accepted")
"""Keys of :attr:`LeastEffortResult.posture` (``TrialResult.pre_impact``, plus
``rejection_reasons``)."""

RAY_GRID = 24
"""Points of the scan along a ray that brackets the first crossing of the target."""

FTOL = 1e-4
"""SLSQP ``ftol`` (objective scaled to 1 at the start)."""

CONSTRAINT_TOL = 0.5
"""Newtons: SLSQP's stopping test treats the equality as met within this (BF's roughness)."""

STALL_ITERATIONS = 4
STALL_RTOL = 5e-4
"""A run stops when its last ``STALL_ITERATIONS`` iterates brake within 2 * ``CONSTRAINT_TOL``
of the target and their sums of squares agree to ``STALL_RTOL`` (relative)."""

OFF_CONSTRAINT = 0.02
"""An SLSQP run that ends farther than this fraction of the target from it is discarded."""


@dataclass(frozen=True)
class StartReport:
    """One SLSQP run: its feasible start (on the ray of direction ``direction``: 0 uniform,
    1.. random), where it ended and how; ``kept``: it ended on the constraint."""

    direction: int
    start: tuple[float, ...]
    start_sum_of_squares: float
    stimulation: tuple[float, ...]
    sum_of_squares: float
    pedal_force: float
    iterations: int
    success: bool
    message: str
    kept: bool
    scale: float = math.nan
    exact_sum_of_squares: float = math.nan
    """``scale`` s with BF(clip(s * stimulation, floor, 1)) = target (brentq) and the sum of
    squares there (NaN for a run that was not kept)."""


@dataclass(frozen=True)
class OptimiserReport:
    """How the optimum was found (see the module docstring)."""

    method: str
    fd_step: float
    seed: int
    n_random: int
    starts: tuple[StartReport, ...]
    skipped_directions: int
    best_start: int
    scale: float
    lagrange_multiplier: float
    kkt_residual: float
    free_muscles: tuple[str, ...]
    simulations: int
    wall_time_s: float


@dataclass(frozen=True)
class LeastEffortResult:
    """The least-effort stimulation that brakes at ``target_pedal_force``.

    ``stimulation``: six values in :data:`~brake_env.params.MUSCLE_NAMES` order (each at least the
    stimulation floor); ``pedal_force``: BF achieved (N); ``sum_of_squares``: sum of the squared
    stimulations; ``posture``: the pre-impact variables of the braking trial (N, m, deg,
    ``accepted``, ``rejection_reasons``); ``report``: :class:`OptimiserReport`.
    """

    target_pedal_force: float
    stimulation: tuple[float, ...]
    pedal_force: float
    sum_of_squares: float
    posture: Mapping[str, Any]
    params_hash: str
    report: OptimiserReport

    @property
    def stimulation_by_muscle(self) -> dict[str, float]:
        return dict(zip(MUSCLE_NAMES, self.stimulation, strict=True))

    def to_json_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (tuples as lists)."""
        posture = {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.posture.items()}
        return {"target_pedal_force": self.target_pedal_force,
                "muscles": list(MUSCLE_NAMES),
                "stimulation": self.stimulation_by_muscle,
                "pedal_force": self.pedal_force,
                "sum_of_squares": self.sum_of_squares,
                "posture": posture,
                "params_hash": self.params_hash,
                "report": asdict(self.report)}


class _PedalForce:
    """BF(u) on [floor, 1]^6 with a count of the trials simulated."""

    def __init__(self, params: ModelParams, pulse: CrashPulse | None, workers: int) -> None:
        self.params = params
        self.pulse = pulse
        self.workers = workers
        self.floor = float(params.muscles.min_stimulation)
        self.count = 0
        self._cache: dict[bytes, float] = {}

    def many(self, stimulations: np.ndarray) -> np.ndarray:
        """BF of each row (NaN for an unstable trial); a trial is deterministic, so repeated
        stimulations are served from a cache."""
        u = np.clip(np.asarray(stimulations, dtype=np.float64), self.floor, 1.0)
        keys = [row.tobytes() for row in u]
        todo = sorted({k: i for i, k in enumerate(keys) if k not in self._cache}.values())
        if todo:
            self.count += len(todo)
            df = simulate_trials(u[todo], params=self.params, pulse=self.pulse,
                                 workers=self.workers, crash="none")
            bf = np.where(df["unstable"].to_numpy(dtype=bool), np.nan,
                          df["pedal_force"].to_numpy(dtype=np.float64))
            for i, f in zip(todo, bf, strict=True):
                self._cache[keys[i]] = float(f)
        return np.array([self._cache[k] for k in keys])

    def __call__(self, u: np.ndarray) -> float:
        return float(self.many(np.asarray(u, dtype=np.float64)[None, :])[0])

    def gradient(self, u: np.ndarray, h: float) -> np.ndarray:
        """Central differences (one-sided at the bounds), one batch of 12 trials."""
        u = np.asarray(u, dtype=np.float64)
        points, widths = [], []
        for i in range(len(u)):
            hi, lo = min(u[i] + h, 1.0), max(u[i] - h, self.floor)
            up, down = u.copy(), u.copy()
            up[i], down[i] = hi, lo
            points += [up, down]
            widths.append(hi - lo)
        f = self.many(np.array(points))
        return (f[0::2] - f[1::2]) / np.array(widths)


class _Stall:
    """SLSQP callback: StopIteration once the iterates stop improving (see ``STALL_*``)."""

    def __init__(self, bf: _PedalForce, target: float) -> None:
        self.bf, self.target = bf, target
        self.history: list[tuple[float, float]] = []

    def __call__(self, intermediate_result: Any) -> None:  # scipy passes OptimizeResult by name
        x = np.clip(intermediate_result.x, self.bf.floor, 1.0)
        self.history.append((float(x @ x), self.bf(x)))  # BF at x is cached by the line search
        last = self.history[-STALL_ITERATIONS:]
        if len(last) == STALL_ITERATIONS:
            ss = [h[0] for h in last]
            if (max(abs(h[1] - self.target) for h in last) <= 2.0 * CONSTRAINT_TOL
                    and max(ss) - min(ss) <= STALL_RTOL * min(ss)):
                raise StopIteration


def _slsqp(bf: _PedalForce, x0: np.ndarray, target: float, fd_step: float, maxiter: int,
           direction: int) -> StartReport:
    """One SLSQP run of the least-effort problem from ``x0``."""
    scale = float(x0 @ x0)
    c = FTOL / CONSTRAINT_TOL  # SLSQP stops once |constraint| < FTOL: |BF - T| < CONSTRAINT_TOL
    constraint = {"type": "eq", "fun": lambda u: (bf(u) - target) * c,
                  "jac": lambda u: bf.gradient(u, fd_step)[None, :] * c}
    res = minimize(lambda u: float(u @ u) / scale, x0, jac=lambda u: 2.0 * u / scale,
                   bounds=[(bf.floor, 1.0)] * len(x0), constraints=[constraint],
                   method="SLSQP", callback=_Stall(bf, target),
                   options={"ftol": FTOL, "maxiter": maxiter})
    x = np.clip(res.x, bf.floor, 1.0)
    f = bf(x)
    ok = bool(math.isfinite(f) and abs(f - target) <= OFF_CONSTRAINT * target)
    return StartReport(direction, tuple(x0.tolist()), scale, tuple(x.tolist()), float(x @ x),
                       float(f), int(res.nit), bool(res.success), str(res.message), ok)


def _first_crossing(bf: _PedalForce, direction: np.ndarray, target: float,
                    xtol: float = 1e-9) -> float | None:
    """Smallest scale s with BF(clip(s d, floor, 1)) = target on s in (0, 1 / max d], or None.
    (Below the floor the clip makes BF constant, so the scan starts there.)"""
    d = np.asarray(direction, dtype=np.float64)
    s_max = 1.0 / float(np.max(d))
    s = np.linspace(bf.floor / float(np.max(d)), s_max, RAY_GRID)
    f = bf.many(np.outer(s, d)) - target
    for k in range(len(s) - 1):
        if f[k] < 0.0 <= f[k + 1]:
            return float(brentq(lambda x: bf(x * d) - target, s[k], s[k + 1], xtol=xtol))
    return None


def _on_constraint(bf: _PedalForce, run: StartReport, target: float) -> StartReport:
    """``run`` with its end point's exact scale onto the constraint and the sum of squares
    there."""
    x = np.array(run.stimulation)
    s = _exact_scale(bf, x, target)
    u = np.clip(s * x, bf.floor, 1.0)
    return replace(run, scale=s, exact_sum_of_squares=float(u @ u))


def _exact_scale(bf: _PedalForce, u_opt: np.ndarray, target: float,
                 tol: float = 1e-3) -> float:
    """Scale s near 1 with BF(clip(s u_opt, floor, 1)) = target (brentq; where BF's roughness
    makes it jump across the target, the jump); 1.0 if BF there is within ``tol`` N already."""
    def g(s: float) -> float:
        return bf(np.clip(s * u_opt, bf.floor, 1.0)) - target

    g1 = g(1.0)
    if abs(g1) <= tol:
        return 1.0
    s_max = 1.0 / float(np.max(u_opt))
    step = 0.005
    # Bracket on the side that moves BF toward the target; widen geometrically.
    for _ in range(12):
        lo, hi = max(1.0 - step, 0.0), min(1.0 + step, s_max)
        glo, ghi = g(lo), g(hi)
        if g1 < 0.0 < ghi or ghi < 0.0 < g1:
            return float(brentq(g, 1.0, hi, xtol=1e-10, rtol=1e-12))
        if g1 < 0.0 < glo or glo < 0.0 < g1:
            return float(brentq(g, lo, 1.0, xtol=1e-10, rtol=1e-12))
        step *= 2.0
    raise RuntimeError(f"could not bracket BF = {target:g} N along the optimum's direction "
                       f"(BF there {g1 + target:.1f} N)")


def _check_target(target_pedal_force: Any) -> float:
    try:
        target = float(target_pedal_force)
    except (TypeError, ValueError):
        raise ValueError(f"target_pedal_force must be a positive number of newtons, got "
                         f"{target_pedal_force!r}") from None
    if not math.isfinite(target) or target <= 0.0:
        raise ValueError(f"target_pedal_force must be a finite positive force (N), got "
                         f"{target_pedal_force!r}")
    return target


def least_effort_stimulation(target_pedal_force: float = 400.0,
                             params: ModelParams | None = None,
                             pulse: CrashPulse | None = None,
                             tol: float = 1.0, *, n_random: int = 4, seed: int = 0,
                             fd_step: float = 1e-2, maxiter: int = 60,
                             workers: int = 1) -> LeastEffortResult:
    """The stimulation of least sum of squares whose braking trial presses the pedal with
    ``target_pedal_force`` newtons (within ``tol``); see the module docstring for the method.

    ``params``: model parameters (default ``ModelParams()``); ``pulse``: passed through to the
    simulation (the braking trial does not use it); ``n_random``, ``seed``: random starts besides
    the uniform one; ``fd_step``: finite-difference step; ``maxiter``: SLSQP iterations per start;
    ``workers``: threads of each batch of trials (1 keeps to one core).  About 800 braking
    trials with the defaults (10 s on one core of the development machine).

    Raises ValueError for a target that is not a finite positive force, or one at or below the
    pedal force of the relaxed driver; RuntimeError when no start reaches the target.
    """
    target = _check_target(target_pedal_force)
    if not (math.isfinite(tol) and tol > 0.0):
        raise ValueError(f"tol must be a finite positive force (N), got {tol!r}")
    if not (math.isfinite(fd_step) and 0.0 < fd_step < 0.1):
        raise ValueError(f"fd_step must lie in (0, 0.1), got {fd_step!r}")
    params = params if params is not None else ModelParams()
    t0 = time.perf_counter()
    bf = _PedalForce(params, pulse, workers)
    relaxed = bf(np.full(len(MUSCLE_NAMES), bf.floor))
    if not target > relaxed:
        raise ValueError(f"target_pedal_force must exceed the relaxed driver's pedal force "
                         f"{relaxed:.1f} N, got {target:g}")

    rng = np.random.default_rng(seed)
    directions = [np.ones(len(MUSCLE_NAMES))] + [rng.random(len(MUSCLE_NAMES))
                                                 for _ in range(n_random)]
    runs: list[StartReport] = []
    skipped = 0
    for k, d in enumerate(directions):
        s = _first_crossing(bf, d, target)
        if s is None:
            skipped += 1
            continue
        runs.append(_slsqp(bf, np.clip(s * d, bf.floor, 1.0), target, fd_step, maxiter, k))
    if not any(r.kept for r in runs):
        raise RuntimeError(f"no start reached BF = {target:g} N: {skipped} of "
                           f"{len(directions)} directions cannot reach it inside [0, 1]^6 and "
                           f"{len(runs)} SLSQP runs ended off the constraint")
    # Compare the runs exactly on the constraint: each end point scaled along its direction to
    # BF = target (SLSQP ends within ~0.5 N of it, worth ~2.5e-3 in the sum of squares).
    runs = [_on_constraint(bf, r, target) if r.kept else r for r in runs]
    best = min((k for k, r in enumerate(runs) if r.kept),
               key=lambda k: runs[k].exact_sum_of_squares)
    s = runs[best].scale
    u = np.clip(s * np.array(runs[best].stimulation), bf.floor, 1.0)

    # KKT check: 2u = lambda grad BF on the muscles that are not at a bound.
    g = bf.gradient(u, fd_step)
    free = (u > bf.floor + 1e-9) & (u < 1.0 - 1e-9)
    lam = float(2.0 * (u[free] @ g[free]) / (g[free] @ g[free])) if free.any() else math.nan
    resid = (float(np.linalg.norm(2.0 * u[free] - lam * g[free]) / np.linalg.norm(2.0 * u[free]))
             if free.any() else math.nan)

    trial = simulate_trial(u, params=params, pulse=pulse, crash="none")
    bf.count += 1
    if trial.unstable:
        raise RuntimeError(f"the least-effort stimulation's trial is unstable: {trial.status}")
    pedal = float(trial.pre_impact["pedal_force"])
    if abs(pedal - target) > tol:
        raise RuntimeError(f"BF {pedal:.3f} N misses the target {target:g} N by more than "
                           f"tol = {tol:g} N")
    posture = {k: (bool(trial.pre_impact[k]) if k == "accepted" else
                   float(trial.pre_impact[k])) for k in POSTURE_NAMES}
    posture["rejection_reasons"] = tuple(trial.pre_impact.get("rejection_reasons", ()))

    report = OptimiserReport(
        method="SLSQP", fd_step=float(fd_step), seed=int(seed), n_random=int(n_random),
        starts=tuple(runs), skipped_directions=skipped, best_start=best, scale=float(s),
        lagrange_multiplier=lam, kkt_residual=resid,
        free_muscles=tuple(m for m, f in zip(MUSCLE_NAMES, free, strict=True) if f),
        simulations=bf.count, wall_time_s=time.perf_counter() - t0)
    return LeastEffortResult(
        target_pedal_force=target, stimulation=tuple(float(v) for v in u), pedal_force=pedal,
        sum_of_squares=float(u @ u), posture=MappingProxyType(posture),
        params_hash=params.hash, report=report)


__all__ = ["LeastEffortResult", "OptimiserReport", "POSTURE_NAMES", "StartReport",
           "least_effort_stimulation"]
