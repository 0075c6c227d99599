"""Braking trials and crashes (SPEC section 7): the public simulation API.

A trial starts from the cached relaxed seated state at t = 2.0 s, ramps the six stimulations
linearly to their targets over 0.5 s, holds them for 0.5 s, and at t = 3.0 s (impact) the
retractors lock and the crash pulse is applied for its duration plus a margin, with the
stimulation held.  :func:`simulate_trial` runs one; :func:`simulate_trials` runs many on a thread
pool (the compiled integrator releases the GIL), bitwise identical to one at a time.
"""

from __future__ import annotations

import hashlib
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from brake_env.model.pulse import CrashPulse, half_sine_pulse
from brake_env.params import MUSCLE_NAMES, ModelParams
from brake_env.simulator.derivative import (
    D_BF,
    D_HAT_HEIGHT,
    D_HD,
    DIAG_NAMES,
    N_DIAG,
    N_MUSCLES,
    N_STATE,
    SC_LAP_AX,
    SC_SH_AX,
    CompiledModel,
    compile_model,
)
from brake_env.simulator.integrator import (
    N_PEAKS,
    N_STATS,
    PEAK_NAMES,
    ST_RECORDED,
    STATUS_MESSAGES,
    STATUS_OK,
    integrate,
)
from brake_env.simulator.seated import absolute_tolerances, seated_state

PRE_IMPACT_NAMES = ("pedal_force", "heel_distance", "hip_angle", "knee_angle", "ankle_angle",
                    "hat_com_height")
"""Pre-impact variables: BF (N), HD (m), right hip/knee/ankle angles (deg, clinical convention),
HAT COM height above the seat bight (m)."""
REJECTION_REASONS = ("pedal_force", "heel_distance", "hat_com_height", "unstable")
STIMULATION_COLUMNS = tuple(f"u_{name}" for name in MUSCLE_NAMES)
RECORD_MIN_DT = 1e-4
"""Smallest interval (s) between recorded samples with ``record=True``."""


@dataclass
class TrialRecord:
    """Time series of a trial (``record=True``): ``time`` (n,) in s, ``state`` (n, 30) and
    ``diagnostics`` (n, N_DIAG) with columns :data:`DIAG_NAMES` (forces in N, lengths in m);
    ``impact_index`` is the first sample of the crash."""

    time: np.ndarray
    state: np.ndarray
    diagnostics: np.ndarray
    impact_index: int

    def __getitem__(self, name: str) -> np.ndarray:
        return self.diagnostics[:, DIAG_NAMES.index(name)]

    def to_frame(self) -> pd.DataFrame:
        from brake_env.params import COORDINATE_NAMES

        cols = {"time": self.time}
        for k, name in enumerate(COORDINATE_NAMES):
            cols[name] = self.state[:, k]
        for k, name in enumerate(DIAG_NAMES):
            cols[name] = self.diagnostics[:, k]
        return pd.DataFrame(cols)


@dataclass
class TrialResult:
    """Outcome of one trial.

    ``pre_impact``: :data:`PRE_IMPACT_NAMES` (N, m, deg), ``accepted``, ``rejection_reasons``.
    ``peaks``: F_RF, F_AT, F_CF, F_AJ (N), peak_dorsiflexion (deg) and ``t_<name>`` (s after
    impact); empty when the crash was not run.  ``unstable`` with ``status`` says why a phase
    could not be integrated; the numbers of an unstable phase are not reported.
    """

    stimulation: np.ndarray
    pre_impact: dict[str, Any]
    peaks: dict[str, float]
    unstable: bool
    status: str
    record: TrialRecord | None = None
    impact_state: np.ndarray | None = field(default=None, repr=False)

    def to_row(self) -> dict[str, Any]:
        """One flat row (the columns of :func:`simulate_trials`)."""
        row: dict[str, Any] = dict(zip(STIMULATION_COLUMNS, self.stimulation.tolist(),
                                            strict=True))
        for name in PRE_IMPACT_NAMES:
            row[name] = self.pre_impact.get(name, math.nan)
        row["accepted"] = bool(self.pre_impact.get("accepted", False))
        reasons = self.pre_impact.get("rejection_reasons", ())
        for reason in REJECTION_REASONS:
            row[f"rejected_{reason}"] = reason in reasons
        for name in PEAK_NAMES:
            row[name] = self.peaks.get(name, math.nan)
            row[f"t_{name}"] = self.peaks.get(f"t_{name}", math.nan)
        row["crashed"] = bool(self.peaks)
        row["unstable"] = self.unstable
        row["status"] = self.status
        return row

    def to_json_dict(self) -> dict[str, Any]:
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v

        pre = {k: (list(v) if isinstance(v, tuple) else clean(v)) for k, v in
               self.pre_impact.items()}
        return {"stimulation": self.stimulation.tolist(), "pre_impact": pre,
                "peaks": {k: clean(v) for k, v in self.peaks.items()},
                "unstable": self.unstable, "status": self.status}


def validate_stimulation(stimulation: Any) -> np.ndarray:
    """The stimulation as a float64 (6,) array; ValueError unless it is 6 finite numbers in
    [0, 1]."""
    try:
        u = np.asarray(stimulation, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"stimulation must be 6 numbers in [0, 1], got {stimulation!r}") from exc
    if u.shape != (N_MUSCLES,):
        raise ValueError(f"stimulation must be 6 numbers in [0, 1] ({', '.join(MUSCLE_NAMES)}), "
                         f"got shape {u.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError(f"stimulation must be finite, got {u.tolist()}")
    if np.any(u < 0.0) or np.any(u > 1.0):
        raise ValueError(f"stimulation must lie in [0, 1], got {u.tolist()}")
    return u


class _Setup:
    """Per-parameter-set arrays shared by every trial (read-only, safe across threads)."""

    def __init__(self, params: ModelParams, pulse: CrashPulse):
        self.params = params
        self.model: CompiledModel = compile_model(params)
        self.model_tuple = tuple(self.model)
        self.seated = seated_state(params)
        self.atol = absolute_tolerances(params)
        dt = params.integrator.pulse_sample_dt
        n = int(math.floor(pulse.duration / dt)) + 1
        grid = np.arange(n) * dt
        self.pulse_dt = dt
        self.pulse = np.interp(grid, pulse.time, pulse.acceleration)
        self.pulse_model = pulse
        pr = params.protocol
        self.t_seated = pr.seated_duration
        self.t_ramp_end = pr.seated_duration + pr.ramp_duration
        self.t_impact = pr.impact_time
        self.t_end = pr.impact_time + pulse.duration + pr.crash_margin


def belt_rest_lengths(y: np.ndarray, model: CompiledModel, slack: float) -> np.ndarray:
    """Lap and shoulder belt rest lengths (m) when the retractors lock in state y."""
    sc = model.scalars
    x, yy, th = y[0], y[1], y[2]
    c, s = math.cos(th), math.sin(th)
    out = np.zeros(2)
    for b, off in enumerate((SC_LAP_AX, SC_SH_AX)):
        px = x + c * sc[off + 2] - s * sc[off + 3]
        py = yy + s * sc[off + 2] + c * sc[off + 3]
        out[b] = math.hypot(sc[off] - px, sc[off + 1] - py) + slack
    return out


def pre_impact_variables(diag: np.ndarray, y: np.ndarray, protocol: Any) -> dict[str, Any]:
    """Pre-impact variables (SPEC section 7) from the diagnostics and state at impact, with the
    acceptance decision and the reasons for a rejection (names in :data:`REJECTION_REASONS`)."""
    pre: dict[str, Any] = {
        "pedal_force": float(diag[D_BF]),
        "heel_distance": float(diag[D_HD]),
        "hip_angle": math.degrees(y[3]),
        "knee_angle": math.degrees(y[4]),
        "ankle_angle": math.degrees(y[5]),
        "hat_com_height": float(diag[D_HAT_HEIGHT]),
    }
    reasons = []
    if not 0.0 <= pre["pedal_force"] <= protocol.max_pedal_force:
        reasons.append("pedal_force")
    if not 0.0 <= pre["heel_distance"] <= protocol.max_heel_distance:
        reasons.append("heel_distance")
    if not pre["hat_com_height"] < protocol.max_hat_com_height:
        reasons.append("hat_com_height")
    pre["accepted"] = not reasons
    pre["rejection_reasons"] = tuple(reasons)
    return pre


def _run(setup: _Setup, u: np.ndarray, record: bool, crash: str) -> TrialResult:
    p = setup.params
    it = p.integrator
    y = setup.seated.copy()
    u_min = np.full(N_MUSCLES, p.muscles.min_stimulation)
    u_target = np.maximum(u, p.muscles.min_stimulation)
    records = []

    def buffers(duration: float, max_step: float) -> tuple[np.ndarray, ...]:
        cap = int(duration / min(RECORD_MIN_DT, max_step)) + 16 if record else 0
        return np.zeros(cap), np.zeros((cap, N_STATE)), np.zeros((cap, N_DIAG))

    def phase(t0: float, t1: float, u_from: np.ndarray, belts: np.ndarray, max_step: float,
              track: bool, peaks: np.ndarray, times: np.ndarray) -> tuple[int, np.ndarray]:
        rec = buffers(t1 - t0, max_step)
        diag = np.zeros(N_DIAG)
        stats = np.zeros(N_STATS)
        status = integrate(y, t0, t1, max_step, setup.model_tuple, u_from, u_target,
                           setup.t_seated, setup.t_ramp_end, setup.t_impact, setup.pulse_dt,
                           setup.pulse, belts, setup.atol, it.rtol, max_step, it.min_step,
                           it.max_steps, track, setup.t_impact, peaks, times, *rec,
                           RECORD_MIN_DT, diag, stats)
        if record:
            n = int(stats[ST_RECORDED])
            records.append(tuple(r[:n] for r in rec))
        return status, diag

    none_peaks = np.zeros(N_PEAKS)
    status, diag = phase(setup.t_seated, setup.t_impact, u_min, np.zeros(2), it.max_step, False,
                         none_peaks, none_peaks.copy())
    if status != STATUS_OK:
        return TrialResult(u, {"accepted": False, "rejection_reasons": ("unstable",)}, {}, True,
                           f"braking: {STATUS_MESSAGES[status]}", _record(records))
    pre = pre_impact_variables(diag, y, p.protocol)
    reasons = pre["rejection_reasons"]
    impact_state = y.copy()
    if crash == "none" or (crash == "accepted" and reasons):
        return TrialResult(u, pre, {}, False, "ok", _record(records), impact_state)
    peaks = np.full(N_PEAKS, -np.inf)
    times = np.zeros(N_PEAKS)
    belts = belt_rest_lengths(y, setup.model, p.belts.slack)
    status, _ = phase(setup.t_impact, setup.t_end, u_target, belts, it.max_step_crash, True, peaks,
                      times)
    if status != STATUS_OK:
        return TrialResult(u, pre, {}, True, f"crash: {STATUS_MESSAGES[status]}",
                           _record(records), impact_state)
    out = {}
    for k, name in enumerate(PEAK_NAMES):
        out[name] = float(peaks[k])
        out[f"t_{name}"] = float(times[k])
    return TrialResult(u, pre, out, False, "ok", _record(records), impact_state)


def _record(records: list[tuple[np.ndarray, ...]]) -> TrialRecord | None:
    if not records:
        return None
    return TrialRecord(np.concatenate([r[0] for r in records]),
                       np.concatenate([r[1] for r in records]),
                       np.concatenate([r[2] for r in records]), len(records[0][0]))


_SETUPS: dict[tuple[str, str], _Setup] = {}


def _setup(params: ModelParams | None, pulse: CrashPulse | None) -> _Setup:
    params = params or ModelParams()
    pulse = pulse or half_sine_pulse()
    if not isinstance(params, ModelParams):
        raise TypeError(f"params must be a ModelParams, got {type(params).__name__}")
    if not isinstance(pulse, CrashPulse):
        raise TypeError(f"pulse must be a CrashPulse, got {type(pulse).__name__}")
    key = (params.hash, pulse_key(pulse))
    if key not in _SETUPS:
        if len(_SETUPS) > 16:
            _SETUPS.clear()
        _SETUPS[key] = _Setup(params, pulse)
    return _SETUPS[key]


def pulse_key(pulse: CrashPulse) -> str:
    """Digest of a pulse's samples (identifies it in caches and output files)."""
    h = hashlib.sha256(np.ascontiguousarray(pulse.time).tobytes())
    h.update(np.ascontiguousarray(pulse.acceleration).tobytes())
    return h.hexdigest()[:16]


def simulate_trial(stimulation: Any, params: ModelParams | None = None,
                   pulse: CrashPulse | None = None, record: bool = False,
                   crash: str = "always") -> TrialResult:
    """Simulate one braking trial and the crash that follows.

    Parameters
    ----------
    stimulation : six target stimulations in [0, 1], :data:`~brake_env.params.MUSCLE_NAMES` order.
    params : model parameters (default: SPEC.md).
    pulse : crash pulse (default: the 61.5 km/h, 100 ms half-sine).
    record : keep the time series (``result.record``).
    crash : ``"always"`` (default), ``"accepted"`` (only for an accepted pre-impact posture) or
        ``"none"``.
    """
    if crash not in ("always", "accepted", "none"):
        raise ValueError(f"crash must be 'always', 'accepted' or 'none', got {crash!r}")
    u = validate_stimulation(stimulation)
    return _run(_setup(params, pulse), u, record, crash)


def simulate_trials(stimulations: Any, params: ModelParams | None = None,
                    pulse: CrashPulse | None = None, workers: int | None = None,
                    crash: str = "always") -> pd.DataFrame:
    """Simulate many trials on a thread pool; one DataFrame row per trial, in input order.

    ``stimulations`` is (N, 6) in [0, 1].  Columns: ``u_<muscle>``, the pre-impact variables,
    ``accepted``, ``rejected_<reason>``, the peaks and their times, ``crashed``, ``unstable`` and
    ``status``.  ``workers`` defaults to the number of CPU cores.  Every row is bitwise identical
    to :func:`simulate_trial` on that stimulation, whatever the worker count.
    """
    if crash not in ("always", "accepted", "none"):
        raise ValueError(f"crash must be 'always', 'accepted' or 'none', got {crash!r}")
    try:
        u = np.asarray(stimulations, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError("stimulations must be an (N, 6) array of numbers in [0, 1]") from exc
    if u.ndim != 2 or u.shape[1] != N_MUSCLES:
        raise ValueError(f"stimulations must have shape (N, 6), got {u.shape}")
    for i, row in enumerate(u):
        try:
            validate_stimulation(row)
        except ValueError as exc:
            raise ValueError(f"stimulations[{i}]: {exc}") from None
    setup = _setup(params, pulse)
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if workers == 1 or len(u) < 2:
        rows = [_run(setup, row, False, crash).to_row() for row in u]
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            rows = [r.to_row() for r in pool.map(lambda row: _run(setup, row, False, crash), u)]
    return pd.DataFrame(rows, columns=trial_columns())


def trial_columns() -> list[str]:
    """Column order of :func:`simulate_trials`."""
    cols = list(STIMULATION_COLUMNS) + list(PRE_IMPACT_NAMES) + ["accepted"]
    cols += [f"rejected_{r}" for r in REJECTION_REASONS]
    for name in PEAK_NAMES:
        cols += [name, f"t_{name}"]
    return cols + ["crashed", "unstable", "status"]


__all__ = ["TrialRecord", "TrialResult", "simulate_trial", "simulate_trials"]
