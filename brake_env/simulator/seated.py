"""The relaxed seated phase (SPEC section 7, 0-2 s): identical for every trial of a parameter set,
so it is computed once and cached in memory and on disk, keyed by :attr:`ModelParams.hash`.

The phase starts from :func:`initial_posture`, a geometric fit of the body into the cabin (back on
the seat back, thighs on the seat pan, heels on the floorpan, toes on the toepan, each with a small
penetration), and settles under gravity with every muscle at the stimulation floor.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import math
import os
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from brake_env.machine import machine_record, platform_key
from brake_env.model.body import N_COORDS, N_SEGMENTS, kinematics, point_world
from brake_env.model.cabin import (
    FLOORPAN,
    SEAT_BACK,
    SEAT_PAN,
    SURF_AX,
    SURF_AY,
    SURF_NX,
    SURF_NY,
    TOEPAN,
)
from brake_env.model.contacts import SEG_FOOT_L, SEG_FOOT_R, SEG_HAT, SEG_THIGH_L, SEG_THIGH_R
from brake_env.model.muscles import isometric_ce_length, musculotendon_length
from brake_env.params import ModelParams
from brake_env.simulator.derivative import (
    IACT,
    ILCE,
    N_DIAG,
    N_MUSCLES,
    N_STATE,
    CompiledModel,
    compile_model,
)
from brake_env.simulator.integrator import (
    STATUS_MESSAGES,
    Schedule,
    integrate,
    no_end_evaluation,
    no_recording,
    untracked_peaks,
)
from brake_env.simulator.protocol import BELT_STATE_SIZE, compile_protocol

INITIAL_PENETRATION = 0.003
"""Penetration (m) of the contact landmarks in the fitted starting posture."""

CACHE_ENV = "BRAKE_ENV_CACHE"
"""Environment variable naming the on-disk cache folder (default ``~/.cache/brake_env``); set it
to an empty string to disable the disk cache."""

_memory: dict[str, np.ndarray] = {}
_lock = threading.Lock()


def initial_posture(params: ModelParams, model: CompiledModel | None = None) -> np.ndarray:
    """Generalized coordinates q (9,) of the fitted starting posture.

    Landmark conditions fix the nine coordinates in the least-squares sense: the back points
    (``contacts.back_points``) on the seat back, the hip-end and knee-end thigh elements of both
    thighs on the seat pan, heel points on the floorpan and toe points on the toepan, each
    penetrating by :data:`INITIAL_PENETRATION`.  Solved by :func:`fit_least_squares` from
    ``protocol.initial_posture_deg``/``initial_hip``.
    """
    model = model or compile_model(params)
    c, b = params.contacts, params.body
    surfaces = model.surfaces
    n = N_SEGMENTS
    buffers = (np.empty(n), np.empty(n), np.empty((n, 2)), np.empty((n, 2)),
               np.empty((n, 2, N_COORDS)), np.empty((n, N_COORDS)), np.empty((n, 2)))
    landmarks = [(SEG_HAT, x, y, SEAT_BACK) for x, y in c.back_points]
    for seg in (SEG_THIGH_R, SEG_THIGH_L):
        landmarks += [(seg, -c.thigh_offset, 0.0, SEAT_PAN),
                      (seg, -c.thigh_offset, -c.thigh_extent * b.thigh.length, SEAT_PAN)]
    for seg in (SEG_FOOT_R, SEG_FOOT_L):
        landmarks += [(seg, b.heel_x, b.plantar_y, FLOORPAN), (seg, b.toe_x, b.plantar_y, TOEPAN)]

    def residual(q: np.ndarray) -> np.ndarray:
        kinematics(q, np.zeros(N_COORDS), model.segments, *buffers)
        out = np.empty(len(landmarks))
        for k, (seg, lx, ly, surf) in enumerate(landmarks):
            x, y, _, _ = point_world(seg, lx, ly, buffers[0], buffers[2])
            sx, sy = surfaces[surf, SURF_AX], surfaces[surf, SURF_AY]
            nx, ny = surfaces[surf, SURF_NX], surfaces[surf, SURF_NY]
            out[k] = -((x - sx) * nx + (y - sy) * ny) - INITIAL_PENETRATION
        return out

    guess = np.deg2rad(np.asarray(params.protocol.initial_posture_deg, dtype=np.float64))
    guess[:2] = params.protocol.initial_hip
    try:
        q, worst = fit_least_squares(residual, guess)
    except ValueError as exc:
        raise ValueError(f"cannot fit the body into the cabin geometry: {exc}; check "
                         "params.cabin and params.protocol.initial_posture_deg") from None
    if not worst <= 1e-6:
        raise ValueError("cannot fit the body into the cabin geometry: the seat, floorpan and "
                         f"toepan landmarks leave residuals up to {worst:.3g} m; check "
                         "params.cabin and params.protocol.initial_posture_deg")
    return q


FIT_MAX_ITERATIONS = 200
"""Most iterations of :func:`fit_least_squares`."""
_DIFFERENCE_STEP = 2.0 ** -26
"""Relative step of the forward differences: the square root of the double precision epsilon,
which balances truncation against round-off."""


def fit_least_squares(residual: Callable[[np.ndarray], np.ndarray], guess: np.ndarray
                      ) -> tuple[np.ndarray, float]:
    """x minimising the sum of squares of ``residual(x)`` (m >= n values of n unknowns), and
    max |residual(x)|.

    Levenberg-Marquardt with a forward-difference Jacobian and linear algebra written out in a
    fixed order of plain float operations.  Not scipy's ``least_squares``: its QR and SVD run
    in OpenBLAS/LAPACK kernels chosen for the CPU at run time, which changed the fitted
    posture's last bits from one CPU model to the next, and so every trial's
    (docs/reproducibility.md).  The damping (relative to the normal matrix's
    largest diagonal entry) is divided by 3 after a step that lowers the sum of squares and
    multiplied by 4 after one that does not (then the step is not taken); the iteration stops
    when no step lowers it any more even with a damping of 1e10, or after
    :data:`FIT_MAX_ITERATIONS`.
    """
    x = [float(v) for v in guess]
    n = len(x)
    r = [float(v) for v in residual(np.array(x))]
    cost = math.fsum(v * v for v in r)
    if not math.isfinite(cost):
        raise ValueError(f"fit_least_squares: the residuals at the starting point {x} are not "
                         f"all finite: {r}")
    damping = 1e-3
    for _ in range(FIT_MAX_ITERATIONS):
        columns = []
        for j in range(n):
            step = _DIFFERENCE_STEP * max(1.0, abs(x[j]))
            shifted = list(x)
            shifted[j] += step
            step = shifted[j] - x[j]
            moved = residual(np.array(shifted))
            columns.append([(float(moved[i]) - r[i]) / step for i in range(len(r))])
        normal = [[math.fsum(a * b for a, b in zip(columns[i], columns[j], strict=True))
                   for j in range(n)] for i in range(n)]
        gradient = [math.fsum(a * b for a, b in zip(columns[i], r, strict=True))
                    for i in range(n)]
        scale = max(normal[i][i] for i in range(n))
        while True:
            damped = [[normal[i][j] + (damping * scale if i == j else 0.0) for j in range(n)]
                      for i in range(n)]
            delta = _gauss_solve(damped, [-g for g in gradient])
            if delta is not None:
                trial = [x[i] + delta[i] for i in range(n)]
                trial_r = [float(v) for v in residual(np.array(trial))]
                trial_cost = math.fsum(v * v for v in trial_r)
                if trial_cost < cost:
                    x, r, cost = trial, trial_r, trial_cost
                    damping = max(damping / 3.0, 1e-15)
                    break
            if damping >= 1e10:
                return np.array(x), float(np.max(np.abs(r)))
            damping *= 4.0
        if cost == 0.0:
            break
    return np.array(x), float(np.max(np.abs(r)))


def _gauss_solve(a: list[list[float]], b: list[float]) -> list[float] | None:
    """Solution of a x = b by Gaussian elimination with partial pivoting, in a fixed order of
    float operations (None if a pivot vanishes)."""
    n = len(b)
    rows = [list(row) + [b[i]] for i, row in enumerate(a)]
    for k in range(n):
        pivot = max(range(k, n), key=lambda i: abs(rows[i][k]))
        if rows[pivot][k] == 0.0:
            return None
        rows[k], rows[pivot] = rows[pivot], rows[k]
        for i in range(k + 1, n):
            factor = rows[i][k] / rows[k][k]
            for j in range(k, n + 1):
                rows[i][j] -= factor * rows[k][j]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        x[i] = (rows[i][n] - math.fsum(rows[i][j] * x[j] for j in range(i + 1, n))) / rows[i][i]
    return x


def initial_state(params: ModelParams, model: CompiledModel | None = None) -> np.ndarray:
    """State y (30,) at t = 0: fitted posture at rest, activations at the floor, CE lengths at
    isometric equilibrium (SPEC section 2)."""
    model = model or compile_model(params)
    q = initial_posture(params, model)
    y = np.zeros(N_STATE)
    y[:N_COORDS] = q
    u_min = params.muscles.min_stimulation
    for i in range(N_MUSCLES):
        length = musculotendon_length(i, q[3], q[4], q[5], model.muscles, model.muscle_const)
        y[ILCE + i] = isometric_ce_length(i, length, u_min, model.muscles, model.muscle_const)
        y[IACT + i] = u_min
    return y


@functools.cache
def code_digest() -> str:
    """Digest of the model and simulator code (``model/``, ``simulator/``, ``params.py``): a
    cached seated state, or a study's chunks, are only valid for the code that computed them,
    not just for its parameters.  It digests each module's syntax tree without docstrings, so
    comments, docstrings and layout do not count."""
    package = Path(__file__).resolve().parent.parent
    paths = [*sorted((package / "model").glob("*.py")),
             *sorted((package / "simulator").glob("*.py")), package / "params.py"]
    h = hashlib.sha256()
    for path in paths:
        h.update(path.name.encode())
        h.update(ast.dump(_without_docstrings(ast.parse(path.read_bytes()))).encode())
    return h.hexdigest()[:12]


def _without_docstrings(tree: ast.Module) -> ast.Module:
    """The tree with every docstring (and attribute docstring: a string statement) removed."""
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            kept = [stmt for stmt in body if not (isinstance(stmt, ast.Expr) and isinstance(
                stmt.value, ast.Constant) and isinstance(stmt.value.value, str))]
            node.body = kept or [ast.Pass()]
    return tree


def _relax(y: np.ndarray, model: CompiledModel, params: ModelParams) -> int:
    """Integrate y in place over the seated phase: stimulation at the floor, no pulse, belts
    unlocked.  Returns the integrator status."""
    protocol = compile_protocol(params)
    u = np.full(N_MUSCLES, protocol.u_min)
    # The pulse interval is irrelevant without samples; 1 s keeps the division finite.
    schedule = Schedule(u, u, 0.0, 0.0, 0.0, 1.0, np.zeros(0), np.zeros(BELT_STATE_SIZE))
    stats = integrate(y, 0.0, protocol.t_seated, protocol.braking.max_step, model, schedule,
                      protocol.braking, untracked_peaks(), no_recording(), np.zeros(N_DIAG),
                      no_end_evaluation())
    return stats.status


def _cache_file(params: ModelParams) -> Path | None:
    folder = os.environ.get(CACHE_ENV)
    if folder == "":
        return None
    root = Path(folder) if folder else Path.home() / ".cache" / "brake_env"
    # Keyed by the machine and software stack too: a home folder shared by several hosts (Dask
    # workers) must not hand one machine's seated state to another (docs/reproducibility.md).
    machine = platform_key(machine_record())
    return root / f"seated-{params.hash}-{code_digest()}-{machine}.npy"


def seated_state(params: ModelParams | None = None) -> np.ndarray:
    """State (30,) at the end of the relaxed seated phase (t = protocol.seated_duration).

    Computed once per parameter hash; later calls return a copy from memory or from the disk
    cache.  Raises RuntimeError if the relaxed phase itself cannot be integrated.
    """
    params = params or ModelParams()
    key = params.hash
    with _lock:
        if key in _memory:
            return _memory[key].copy()
        path = _cache_file(params)
        if path is not None and path.exists():
            try:
                cached = np.load(path)
                if cached.shape == (N_STATE,) and np.all(np.isfinite(cached)):
                    _memory[key] = cached
                    return cached.copy()
            except (OSError, ValueError):
                pass
        model = compile_model(params)
        y = initial_state(params, model)
        status = _relax(y, model, params)
        if status != 0:
            raise RuntimeError(
                f"the relaxed seated phase could not be integrated ({STATUS_MESSAGES[status]}) "
                f"with parameters {key}: the parameters leave no settled seated posture "
                "(check the values changed from the defaults, e.g. with 'brake-env params')")
        _memory[key] = y.copy()
        if path is not None:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
                np.save(tmp, y)
                os.replace(tmp, path)
            except OSError:
                pass
        return y
