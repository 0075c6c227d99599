"""Braking trials and crashes (SPEC section 7): the public simulation API.

A trial starts from the cached relaxed seated state at t = 2.0 s, ramps the six stimulations
linearly to their targets over 0.5 s, holds them for 0.5 s, and at t = 3.0 s (impact) the
retractors lock and the crash pulse is applied for its duration plus a margin, with the
stimulation held (:mod:`brake_env.simulator.protocol`).  :func:`simulate_trial` runs one,
:func:`simulate_trials` many over the CPU cores; both are clients of the one row kernel
:func:`~brake_env.simulator.batch.trial_rows`, so a batch is bitwise identical to one trial at a
time.
"""

from __future__ import annotations

import functools
import hashlib
import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from brake_env.model.pulse import CrashPulse, half_sine_pulse
from brake_env.params import MUSCLE_NAMES, ModelParams
from brake_env.simulator.batch import (
    CRASH_MODES,
    TrialBatch,
    allocate_trials,
    record_capacity,
    trial_rows,
)
from brake_env.simulator.derivative import DIAG_NAMES, N_MUSCLES, CompiledModel, compile_model
from brake_env.simulator.integrator import FORCE_PEAKS, STATUS_MESSAGES, STATUS_OK
from brake_env.simulator.protocol import (
    UNSTABLE_PRE_IMPACT,
    Protocol,
    compile_protocol,
    crash_end_time,
    peak_values,
    pre_impact_variables,
    resample_pulse,
    result_columns,
    result_row,
)
from brake_env.simulator.runner import ThreadRunner
from brake_env.simulator.seated import seated_state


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

    ``pre_impact``: :data:`~brake_env.simulator.protocol.PRE_IMPACT_NAMES` (N, m, deg),
    ``accepted``, ``rejection_reasons``.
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
        return result_row(self.stimulation, self.pre_impact, self.peaks, self.unstable,
                          self.status)

    def to_json_dict(self) -> dict[str, Any]:
        """The result as strict JSON values: non-finite numbers become null, and so does the
        peak time of a force that stayed 0
        (:data:`~brake_env.simulator.integrator.FORCE_PEAKS`: no peak, so no time; the
        table of ``brake-env simulate`` says "never loaded")."""
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v

        pre = {k: (list(v) if isinstance(v, tuple) else clean(v)) for k, v in
               self.pre_impact.items()}
        peaks = {k: clean(v) for k, v in self.peaks.items()}
        for name in FORCE_PEAKS:
            if peaks.get(name) == 0.0:
                peaks[f"t_{name}"] = None
        return {"stimulation": self.stimulation.tolist(), "pre_impact": pre, "peaks": peaks,
                "unstable": self.unstable, "status": self.status}


def _numbers(values: Any, what: str) -> np.ndarray:
    """``values`` as a float64 array if they are numbers (not strings, booleans or objects,
    which the environments' actions refuse too); ValueError naming ``what``."""
    try:
        raw = np.asarray(values)
        if raw.dtype.kind not in "fiu":
            raise TypeError(f"{raw.dtype} values")
        return raw.astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what}, got {values!r} ({exc})") from None


def validate_stimulation(stimulation: Any) -> np.ndarray:
    """The stimulation as a float64 (6,) array; ValueError unless it is 6 finite numbers in
    [0, 1]."""
    u = _numbers(stimulation, "stimulation must be 6 numbers in [0, 1]")
    if u.shape != (N_MUSCLES,):
        raise ValueError(f"stimulation must be 6 numbers in [0, 1] ({', '.join(MUSCLE_NAMES)}), "
                         f"got shape {u.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError(f"stimulation must be finite, got {u.tolist()}")
    if np.any(u < 0.0) or np.any(u > 1.0):
        raise ValueError(f"stimulation must lie in [0, 1], got {u.tolist()}")
    return u


@dataclass(frozen=True, eq=False)
class TrialSetup:
    """Everything the trials of one parameter set and pulse share (read-only, thread-safe):
    the compiled model and protocol, the relaxed seated state (30,), the pulse and its samples
    on the integrator's grid, and the end of the crash window (s)."""

    params: ModelParams
    pulse: CrashPulse
    model: CompiledModel
    protocol: Protocol
    seated: np.ndarray
    pulse_samples: np.ndarray
    t_end: float

    def allocate(self, n: int, record: bool = False) -> TrialBatch:
        """A :class:`~brake_env.simulator.batch.TrialBatch` of n rows on this pulse."""
        cap = record_capacity(self.protocol, self.t_end - self.protocol.t_impact) if record else 0
        trials = allocate_trials(n, self.pulse_samples, cap)
        trials.t_end[:] = self.t_end
        return trials


_SETUPS: dict[tuple[str, str], TrialSetup] = {}
_SETUPS_LOCK = threading.Lock()
_MAX_SETUPS = 16


@functools.cache
def _defaults() -> tuple[ModelParams, CrashPulse]:
    """SPEC.md's parameters and the default pulse, made once: both are immutable, and building
    them (with the parameters' validation) would cost a trial about 0.6 ms each time."""
    return ModelParams(), half_sine_pulse()


def trial_setup(params: ModelParams | None = None, pulse: CrashPulse | None = None
                ) -> TrialSetup:
    """The (cached) :class:`TrialSetup` of a parameter set (default: SPEC.md) and crash pulse
    (default: the 61.5 km/h, 100 ms half-sine)."""
    if params is None or pulse is None:
        default_params, default_pulse = _defaults()
        params = params if params is not None else default_params
        pulse = pulse if pulse is not None else default_pulse
    if not isinstance(params, ModelParams):
        raise TypeError(f"params must be a ModelParams, got {type(params).__name__}")
    if not isinstance(pulse, CrashPulse):
        raise TypeError(f"pulse must be a CrashPulse, got {type(pulse).__name__}")
    key = (params.hash, pulse_key(pulse))
    with _SETUPS_LOCK:
        setup = _SETUPS.get(key)
    if setup is None:
        protocol = compile_protocol(params)
        setup = TrialSetup(
            params=params, pulse=pulse, model=compile_model(params), protocol=protocol,
            seated=seated_state(params),
            pulse_samples=resample_pulse(pulse, protocol.pulse_dt),
            t_end=crash_end_time(protocol.t_impact, pulse.duration, protocol.crash_margin))
        with _SETUPS_LOCK:
            if len(_SETUPS) >= _MAX_SETUPS:
                _SETUPS.clear()
            _SETUPS[key] = setup
    return setup


def trial_result(setup: TrialSetup, trials: TrialBatch, i: int, stimulation: np.ndarray
                 ) -> TrialResult:
    """The :class:`TrialResult` of row i of a batch run by
    :func:`~brake_env.simulator.batch.trial_rows` (``stimulation``: as given, before the
    floor)."""
    record = None
    if trials.record_time.shape[1]:
        n = int(trials.record_count[i])
        record = TrialRecord(trials.record_time[i, :n].copy(), trials.record_state[i, :n].copy(),
                             trials.record_diagnostics[i, :n].copy(),
                             int(trials.record_impact[i]))
    braking = int(trials.braking_status[i])
    if braking != STATUS_OK:
        return TrialResult(stimulation, dict(UNSTABLE_PRE_IMPACT), {}, True,
                           f"braking: {STATUS_MESSAGES[braking]}", record)
    pre = pre_impact_variables(trials.impact_diagnostics[i], trials.impact_state[i],
                               setup.protocol)
    impact_state = trials.impact_state[i].copy()
    crash = int(trials.crash_status[i])
    if crash != STATUS_OK:
        return TrialResult(stimulation, pre, {}, True, f"crash: {STATUS_MESSAGES[crash]}",
                           record, impact_state)
    peaks = peak_values(trials.peaks[i], trials.peak_times[i]) if trials.crashed[i] else {}
    return TrialResult(stimulation, pre, peaks, False, "ok", record, impact_state)


def _crash_mode(crash: str) -> int:
    if crash not in CRASH_MODES:
        raise ValueError(f"crash must be 'always', 'accepted' or 'none', got {crash!r}")
    return CRASH_MODES[crash]


def _run(setup: TrialSetup, stimulations: np.ndarray, crash: str, record: bool,
         workers: int | None) -> TrialBatch:
    """Run the trials of ``stimulations`` (N, 6) through the row kernel on ``workers``
    threads."""
    mode = _crash_mode(crash)
    trials = setup.allocate(len(stimulations), record)
    trials.stimulation[:] = np.maximum(stimulations, setup.protocol.u_min)
    runner = ThreadRunner(workers, chunks_per_thread=None)
    try:
        runner.run(trial_rows, np.arange(len(stimulations), dtype=np.int64), trials,
                   setup.seated, setup.model, setup.protocol, mode)
    finally:
        runner.close()
    return trials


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
    _crash_mode(crash)
    u = validate_stimulation(stimulation)
    setup = trial_setup(params, pulse)
    trials = _run(setup, u[None, :], crash, record, 1)
    return trial_result(setup, trials, 0, u)


def simulate_trials(stimulations: Any, params: ModelParams | None = None,
                    pulse: CrashPulse | None = None, workers: int | None = None,
                    crash: str = "always") -> pd.DataFrame:
    """Simulate many trials over the CPU cores; one DataFrame row per trial, in input order.

    ``stimulations`` is (N, 6) in [0, 1].  Columns: ``u_<muscle>``, the pre-impact variables,
    ``accepted``, ``rejected_<reason>``, the peaks and their times, ``crashed``, ``unstable`` and
    ``status``.  ``workers`` defaults to the number of CPU cores.  Every row is bitwise identical
    to :func:`simulate_trial` on that stimulation, whatever the worker count.
    """
    _crash_mode(crash)
    u = _numbers(stimulations, "stimulations must be an (N, 6) array of numbers in [0, 1]")
    if u.ndim != 2 or u.shape[1] != N_MUSCLES:
        raise ValueError(f"stimulations must have shape (N, 6), got {u.shape}")
    for i, row in enumerate(u):
        try:
            validate_stimulation(row)
        except ValueError as exc:
            raise ValueError(f"stimulations[{i}]: {exc}") from None
    if workers is not None and (int(workers) != workers or workers < 1):
        raise ValueError(f"workers must be >= 1, got {workers}")
    setup = trial_setup(params, pulse)
    trials = _run(setup, u, crash, False, workers)
    rows = [trial_result(setup, trials, i, u[i]).to_row() for i in range(len(u))]
    return pd.DataFrame(rows, columns=result_columns())


__all__ = ["TrialRecord", "TrialResult", "TrialSetup", "simulate_trial", "simulate_trials",
           "trial_setup"]
