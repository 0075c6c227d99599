"""Pieces shared by the environments: actions, contexts, pulses, the thread runner and the episode
summary (trial-result fields, the publication's regression prediction and the injury risks)."""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from brake_env.model.pulse import (
    DEFAULT_DELTA_V,
    DEFAULT_PULSE_DURATION,
    CrashPulse,
    half_sine_pulse,
)
from brake_env.params import MUSCLE_NAMES, ModelParams
from brake_env.simulator import batch
from brake_env.simulator.integrator import PEAK_NAMES
from brake_env.simulator.trial import PRE_IMPACT_NAMES, REJECTION_REASONS, _setup

DEFAULT_TARGET_PEDAL_FORCE = 400.0
"""Target brake pedal force (N) of both environments."""

DEFAULT_TARGET_PEDAL_FORCE_RANGE = (200.0, 800.0)
"""Range (N) of the target pedal force when the context is randomized."""

DEFAULT_DELTA_V_RANGE = (40.0 / 3.6, 70.0 / 3.6)
"""Range (m/s) of the half-sine pulse's velocity change when the context is randomized."""

DEFAULT_PULSE_DURATION_RANGE = (0.08, 0.12)
"""Range (s) of the half-sine pulse's duration when the context is randomized."""

MAX_TARGET_PEDAL_FORCE = 2000.0
"""Largest accepted target pedal force (N)."""

MAX_DELTA_V = 2.0 * DEFAULT_DELTA_V
"""Largest accepted pulse velocity change (m/s) of a context (2 x 61.5 km/h)."""

MAX_PULSE_DURATION = 0.3
"""Longest accepted pulse duration (s) of a context."""

HD_PENALTY_SCALE = 0.05
"""Heel-distance excess (m) that doubles the posture penalty of a violated HD criterion."""

HAT_PENALTY_SCALE = 0.05
"""HAT-COM-height excess (m) that doubles the posture penalty of the seat criterion."""

RISK_THRESHOLD_DORSIFLEXION = 45.0
CALCANEAL_FRACTURE_N = 4000.0

_risk_map = None
_risk_lock = threading.Lock()


def risk_functions() -> tuple[Any, Callable[[float], float], float, float]:
    """(paper risk map, Kuppa ankle injury probability, calcaneal threshold N, dorsiflexion deg),
    imported lazily (statsmodels is slow to import)."""
    global _risk_map
    from agents.regression import (
        CALCANEAL_FRACTURE_THRESHOLD_N,
        DORSIFLEXION_INJURY_DEG,
        ankle_injury_probability,
        paper_risk_map,
    )

    with _risk_lock:
        if _risk_map is None:
            _risk_map = paper_risk_map()
    return _risk_map, ankle_injury_probability, CALCANEAL_FRACTURE_THRESHOLD_N, \
        DORSIFLEXION_INJURY_DEG


@dataclass(frozen=True)
class Context:
    """The scenario of one episode: target pedal force (N), pulse delta-v (m/s) and duration (s).

    ``custom`` marks the constructor's own pulse (delta-v and duration then describe it)."""

    target_pedal_force: float
    delta_v: float
    pulse_duration: float
    custom: bool = False


def check_range(name: str, value: Sequence[float], low: float, high: float) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a (low, high) pair of numbers, got {value!r}") from exc
    if not (math.isfinite(a) and math.isfinite(b) and low <= a <= b <= high):
        raise ValueError(f"{name} must satisfy {low} <= low <= high <= {high}, got {(a, b)!r}")
    return a, b


def check_number(name: str, value: Any, low: float, high: float, *, open_low: bool = False
                 ) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc
    ok = math.isfinite(v) and (low < v if open_low else low <= v) and v <= high
    if not ok:
        bound = "(" if open_low else "["
        raise ValueError(f"{name} must lie in {bound}{low}, {high}], got {value!r}")
    return v


class Scenario:
    """The parameter set, the default pulse and the context distribution of an environment."""

    def __init__(self, params: ModelParams | None, pulse: CrashPulse | None,
                 target_pedal_force: float, randomize_context: bool,
                 target_pedal_force_range: Sequence[float], delta_v_range: Sequence[float],
                 pulse_duration_range: Sequence[float]):
        params = params if params is not None else ModelParams()
        if not isinstance(params, ModelParams):
            raise TypeError(f"params must be a ModelParams, got {type(params).__name__}")
        if pulse is not None and not isinstance(pulse, CrashPulse):
            raise TypeError(f"pulse must be a CrashPulse, got {type(pulse).__name__}")
        self.params = params
        self.custom_pulse = pulse is not None
        self.pulse = pulse if pulse is not None else half_sine_pulse()
        self.setup = _setup(params, self.pulse)
        self.target_pedal_force = check_number("target_pedal_force", target_pedal_force, 0.0,
                                               MAX_TARGET_PEDAL_FORCE)
        self.randomize_context = bool(randomize_context)
        self.target_pedal_force_range = check_range(
            "target_pedal_force_range", target_pedal_force_range, 0.0, MAX_TARGET_PEDAL_FORCE)
        self.delta_v_range = check_range("delta_v_range", delta_v_range, 1e-3, MAX_DELTA_V)
        self.pulse_duration_range = check_range("pulse_duration_range", pulse_duration_range,
                                                1e-3, MAX_PULSE_DURATION)
        self.default_context = Context(self.target_pedal_force, float(self.pulse.delta_v),
                                       float(self.pulse.duration), True)
        self.body_weight = params.body.weight
        self.u_min = params.muscles.min_stimulation

    def draw(self, rng: np.random.Generator, options: dict[str, Any]) -> Context:
        """Draw a context (always the same random draws, whatever ``options`` pins)."""
        ctx = self.default_context
        force, dv, duration, custom = (ctx.target_pedal_force, ctx.delta_v, ctx.pulse_duration,
                                       True)
        if self.randomize_context:
            force = float(rng.uniform(*self.target_pedal_force_range))
            dv = float(rng.uniform(*self.delta_v_range))
            duration = float(rng.uniform(*self.pulse_duration_range))
            custom = False
        if "target_pedal_force" in options:
            force = check_number("options['target_pedal_force']", options["target_pedal_force"],
                                 0.0, MAX_TARGET_PEDAL_FORCE)
        if "delta_v" in options:
            dv = check_number("options['delta_v']", options["delta_v"], 0.0, MAX_DELTA_V,
                              open_low=True)
            custom = False
        if "pulse_duration" in options:
            duration = check_number("options['pulse_duration']", options["pulse_duration"], 0.0,
                                    MAX_PULSE_DURATION, open_low=True)
            custom = False
        return Context(force, dv, duration, custom)

    def pulse_samples(self, ctx: Context) -> tuple[np.ndarray, float]:
        """(pulse samples on the integrator's grid, pulse duration) for a context; the default
        pulse gives exactly the arrays of :func:`~brake_env.simulator.trial.simulate_trial`."""
        if ctx.custom:
            return self.setup.pulse, float(self.setup.pulse_model.duration)
        pulse = half_sine_pulse(ctx.delta_v, ctx.pulse_duration)
        dt = self.setup.pulse_dt
        n = int(math.floor(pulse.duration / dt)) + 1
        return np.interp(np.arange(n) * dt, pulse.time, pulse.acceleration), pulse.duration


def action_space(raw_stimulation: bool) -> spaces.Box:
    low = 0.0 if raw_stimulation else -1.0
    return spaces.Box(low, 1.0, (6,), np.float32)


def to_stimulation(action: Any, raw_stimulation: bool, batch_shape: tuple[int, ...] = ()
                   ) -> np.ndarray:
    """Validate actions and map them to stimulations in [0, 1] (float64).

    ``(a + 1) / 2`` for the default [-1, 1] box, identity for the raw box; finite values outside
    the box are clipped.  Raises ValueError for a wrong shape or non-finite or non-numeric
    entries.
    """
    shape = (*batch_shape, 6)
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"action must be an array of shape {shape} of numbers "
                         f"(stimulations of {', '.join(MUSCLE_NAMES)}), got {action!r}") from exc
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape} (one value per muscle: "
                         f"{', '.join(MUSCLE_NAMES)}), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {a.tolist()}")
    if raw_stimulation:
        return np.clip(a, 0.0, 1.0)
    return np.clip((a + 1.0) * 0.5, 0.0, 1.0)


def penalty_config(scenario: Scenario, weights: dict[str, float]) -> np.ndarray:
    """Configuration vector (``batch.C_*``) with the constraint-penalty entries filled."""
    p = scenario.params.protocol
    C = np.zeros(batch.C_COUNT)
    C[batch.C_W_BRAKE] = weights["braking"]
    C[batch.C_W_POSTURE] = weights["posture"]
    C[batch.C_BODY_WEIGHT] = scenario.body_weight
    C[batch.C_MAX_PEDAL] = p.max_pedal_force
    C[batch.C_MAX_HD] = p.max_heel_distance
    C[batch.C_MAX_HAT] = p.max_hat_com_height
    C[batch.C_HD_SCALE] = HD_PENALTY_SCALE
    C[batch.C_HAT_SCALE] = HAT_PENALTY_SCALE
    return C


def check_weight(name: str, value: Any) -> float:
    return check_number(name, value, 0.0, 1e9)


CHUNKS_PER_THREAD = 4
"""Row subsets per thread of :class:`ThreadRunner` (dynamic load balancing)."""


class ThreadRunner:
    """Runs a compiled, GIL-free row kernel over disjoint, interleaved row subsets on a small
    thread pool (the calling thread takes the first subset).  Results do not depend on the
    thread count: rows are independent."""

    def __init__(self, num_threads: int | None = None):
        n = num_threads if num_threads is not None else (os.cpu_count() or 1)
        if int(n) != n or n < 1:
            raise ValueError(f"num_threads must be a positive integer, got {num_threads!r}")
        self.num_threads = int(n)
        self._pool: ThreadPoolExecutor | None = None

    def run(self, fn: Callable[..., Any], rows: np.ndarray, *args: Any) -> None:
        n = min(self.num_threads, len(rows))
        if n <= 1:
            if len(rows):
                fn(rows, *args)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=self.num_threads - 1,
                                            thread_name_prefix="brake_env")
        # More chunks than threads, taken dynamically: rows differ in cost (a crash step costs
        # about ten pre-impact steps), so a static split would leave a core idle.
        n_chunks = min(len(rows), CHUNKS_PER_THREAD * n)
        parts = iter([np.ascontiguousarray(rows[j::n_chunks]) for j in range(n_chunks)])
        lock = threading.Lock()

        def work() -> None:
            while True:
                with lock:
                    part = next(parts, None)
                if part is None:
                    return
                fn(part, *args)

        futures = [self._pool.submit(work) for _ in range(n - 1)]
        work()
        for f in futures:
            f.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __getstate__(self) -> dict[str, Any]:
        return {"num_threads": self.num_threads}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.num_threads = state["num_threads"]
        self._pool = None


def summary(stimulation: np.ndarray, pre: dict[str, Any] | None, peaks: np.ndarray | None,
            peak_times: np.ndarray | None, unstable: bool, status: str,
            extra: dict[str, Any]) -> dict[str, Any]:
    """The episode summary: the fields of ``TrialResult.to_row()`` (stimulation, pre-impact
    variables, acceptance, peaks and their times after impact, crashed/unstable/status), the
    publication's regression prediction (``predicted_*``) for the episode's BF, HD and KA, and
    the injury risks of SPEC section 8 for the simulated and the predicted forces.

    Quantities that do not exist (no impact reached, unstable crash) are NaN.
    """
    risk_map, ankle_risk, calc_threshold, dorsi_threshold = risk_functions()
    nan = math.nan
    row: dict[str, Any] = {f"u_{m}": float(v) for m, v in zip(MUSCLE_NAMES, stimulation,
                                                             strict=True)}
    pre = pre or {}
    for name in PRE_IMPACT_NAMES:
        row[name] = float(pre.get(name, nan))
    row["accepted"] = bool(pre.get("accepted", False))
    reasons = pre.get("rejection_reasons", ("unstable",) if unstable and not pre else ())
    for reason in REJECTION_REASONS:
        row[f"rejected_{reason}"] = reason in reasons
    crashed = peaks is not None
    for k, name in enumerate(PEAK_NAMES):
        row[name] = float(peaks[k]) if crashed else nan
        row[f"t_{name}"] = float(peak_times[k]) if crashed else nan
    row["crashed"] = crashed
    row["unstable"] = bool(unstable)
    row["status"] = status
    if pre:
        pred = risk_map.predict(pre["pedal_force"], pre["heel_distance"], pre["knee_angle"])
        for name in ("F_RF", "F_CF", "F_AJ"):
            row[f"predicted_{name}"] = float(getattr(pred, name))
            row[f"predicted_{name}_negative"] = bool(pred.negative[name])
        row["predicted_outside_domain"] = bool(pred.outside_domain)
        row["predicted_calcaneal_fracture_risk"] = row["predicted_F_RF"] >= calc_threshold
        row["predicted_ankle_injury_probability"] = float(ankle_risk(row["predicted_F_AJ"]))
    else:
        for name in ("F_RF", "F_CF", "F_AJ"):
            row[f"predicted_{name}"] = nan
            row[f"predicted_{name}_negative"] = False
        row["predicted_outside_domain"] = True
        row["predicted_calcaneal_fracture_risk"] = False
        row["predicted_ankle_injury_probability"] = nan
    if crashed:
        row["calcaneal_fracture_risk"] = row["F_RF"] >= calc_threshold
        row["ankle_injury_probability"] = float(ankle_risk(row["F_AJ"]))
        row["dorsiflexion_injury"] = row["peak_dorsiflexion"] > dorsi_threshold
    else:
        row["calcaneal_fracture_risk"] = False
        row["ankle_injury_probability"] = nan
        row["dorsiflexion_injury"] = False
    row.update(extra)
    return row


class PicklableRendererMixin:
    """Pickling for objects holding a lazily built matplotlib ``_renderer``, which must not
    travel with a pickle (it is rebuilt on the next render)."""

    _renderer: Any

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)


class RenderedEnvMixin(PicklableRendererMixin):
    """``close`` and pickling shared by the single environments, each holding a numerical
    ``core`` and a renderer."""

    core: Any

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.core.close()


__all__ = [
    "PicklableRendererMixin",
    "DEFAULT_DELTA_V",
    "DEFAULT_PULSE_DURATION",
    "DEFAULT_TARGET_PEDAL_FORCE",
    "Context",
    "Scenario",
    "RenderedEnvMixin",
    "ThreadRunner",
    "action_space",
    "summary",
    "to_stimulation",
]
