"""Braking trials as rows of one compiled, GIL-free kernel (SPEC section 7).

:func:`trial_rows` runs the publication's protocol (:mod:`brake_env.simulator.protocol`) for
any subset of the rows of a :class:`TrialBatch`: from the relaxed seated state, ramp the six
stimulations from the floor to their targets, hold them, and at impact lock the retractors and
integrate the crash window with the running peaks tracked.  :func:`~brake_env.simulator.trial.
simulate_trial`, :func:`~brake_env.simulator.trial.simulate_trials`, the baseline study and
``BrakePosture-v0`` are all clients of this one kernel; rows are independent, so a batch gives
the same bits whatever the subset, order or thread count.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from brake_env._jit import kernel
from brake_env.simulator.derivative import N_DIAG, N_MUSCLES, N_STATE
from brake_env.simulator.integrator import (
    N_PEAKS,
    STATUS_OK,
    PeakTracker,
    Recording,
    Schedule,
    integrate,
    no_end_evaluation,
    untracked_peaks,
)
from brake_env.simulator.protocol import (
    BELT_STATE_SIZE,
    RECORD_MIN_DT,
    Protocol,
    locked_belt_rest_lengths,
    rejection_flags,
    set_excursion_origins,
)

CRASH_ALWAYS = 0
"""Run the crash after every braking phase that could be integrated."""
CRASH_ACCEPTED = 1
"""Run the crash only after an accepted pre-impact posture."""
CRASH_NONE = 2
"""Stop at impact."""
CRASH_MODES = {"always": CRASH_ALWAYS, "accepted": CRASH_ACCEPTED, "none": CRASH_NONE}


class TrialBatch(NamedTuple):
    """Inputs and outputs of N trials (one row each), as the kernel reads and writes them.

    Inputs: ``stimulation`` (N, 6) target stimulations (already floored at ``u_min``),
    ``pulses`` (P, n) resampled crash pulses (m/s^2) with ``pulse_length`` (P,) valid samples,
    ``pulse_index`` (N,) the pulse of each row, ``t_end`` (N,) end of each crash window (s).

    Outputs: ``state`` (N, 30) final state, ``impact_state`` (N, 30) and ``impact_diagnostics``
    (N, N_DIAG) at impact, ``belt_state`` (N, 2) locked rest lengths (m), ``peaks`` /
    ``peak_times`` (N, N_PEAKS) (-inf / 0 where no crash ran), ``braking_status`` /
    ``crash_status`` (N,) integrator status, ``crashed`` (N,) the crash was integrated,
    ``rejection`` (N,) :func:`~brake_env.simulator.protocol.rejection_flags`.

    Recording (capacity ``cap`` = 0: off): ``record_time`` (N, cap), ``record_state`` (N, cap,
    30), ``record_diagnostics`` (N, cap, N_DIAG), ``record_count`` (N,) samples written,
    ``record_impact`` (N,) index of the first crash sample.
    """

    stimulation: np.ndarray
    pulses: np.ndarray
    pulse_length: np.ndarray
    pulse_index: np.ndarray
    t_end: np.ndarray
    state: np.ndarray
    impact_state: np.ndarray
    impact_diagnostics: np.ndarray
    belt_state: np.ndarray
    peaks: np.ndarray
    peak_times: np.ndarray
    braking_status: np.ndarray
    crash_status: np.ndarray
    crashed: np.ndarray
    rejection: np.ndarray
    record_time: np.ndarray
    record_state: np.ndarray
    record_diagnostics: np.ndarray
    record_count: np.ndarray
    record_impact: np.ndarray


def allocate_trials(n: int, pulses: np.ndarray, record_capacity: int = 0) -> TrialBatch:
    """A :class:`TrialBatch` of n rows over the pulse table ``pulses`` (P, n_samples), all rows
    on pulse 0, with room for ``record_capacity`` recorded samples per row."""
    pulses = np.ascontiguousarray(np.atleast_2d(pulses), dtype=np.float64)
    return TrialBatch(
        stimulation=np.zeros((n, N_MUSCLES)),
        pulses=pulses,
        pulse_length=np.full(pulses.shape[0], pulses.shape[1], dtype=np.int64),
        pulse_index=np.zeros(n, dtype=np.int64),
        t_end=np.zeros(n),
        state=np.zeros((n, N_STATE)),
        impact_state=np.zeros((n, N_STATE)),
        impact_diagnostics=np.zeros((n, N_DIAG)),
        belt_state=np.zeros((n, BELT_STATE_SIZE)),
        peaks=np.full((n, N_PEAKS), -np.inf),
        peak_times=np.zeros((n, N_PEAKS)),
        braking_status=np.zeros(n, dtype=np.int64),
        crash_status=np.zeros(n, dtype=np.int64),
        crashed=np.zeros(n, dtype=np.bool_),
        rejection=np.zeros(n, dtype=np.int64),
        record_time=np.zeros((n, record_capacity)),
        record_state=np.zeros((n, record_capacity, N_STATE)),
        record_diagnostics=np.zeros((n, record_capacity, N_DIAG)),
        record_count=np.zeros(n, dtype=np.int64),
        record_impact=np.zeros(n, dtype=np.int64),
    )


def record_capacity(protocol: Protocol, crash_duration: float) -> int:
    """Recorded samples per trial that always suffice: one per ``RECORD_MIN_DT`` (or per
    largest step, if smaller) in each phase, plus the phase ends."""
    braking = protocol.t_impact - protocol.t_seated
    per_phase = 16
    return (int(braking / min(RECORD_MIN_DT, protocol.braking.max_step)) + per_phase
            + int(crash_duration / min(RECORD_MIN_DT, protocol.crash.max_step)) + per_phase)


@kernel
def _trial_row(i, trials, seated, model, protocol, crash_mode, u_floor, diag_end, offsets):
    y = trials.state[i]
    for k in range(N_STATE):
        y[k] = seated[k]
    u = trials.stimulation[i]
    p = trials.pulse_index[i]
    pulse = trials.pulses[p, :trials.pulse_length[p]]
    belts = trials.belt_state[i]
    belts[:] = 0.0
    peaks = trials.peaks[i]
    peaks[:] = -np.inf
    trials.peak_times[i, :] = 0.0
    trials.crash_status[i] = STATUS_OK
    trials.crashed[i] = False
    trials.rejection[i] = 0
    braking = integrate(
        y, protocol.t_seated, protocol.t_impact, protocol.braking.max_step, model,
        Schedule(u_floor, u, protocol.t_seated, protocol.t_ramp_end, protocol.t_impact,
                 protocol.pulse_dt, pulse, belts),
        protocol.braking, untracked_peaks(),
        Recording(trials.record_time[i], trials.record_state[i], trials.record_diagnostics[i],
                  RECORD_MIN_DT),
        trials.impact_diagnostics[i], no_end_evaluation())
    trials.braking_status[i] = braking.status
    n_braking = braking.recorded
    trials.record_count[i] = n_braking
    trials.record_impact[i] = n_braking
    if braking.status != STATUS_OK:
        return
    trials.impact_state[i, :] = y
    flags = rejection_flags(trials.impact_diagnostics[i], protocol)
    trials.rejection[i] = flags
    if crash_mode == CRASH_NONE or (crash_mode == CRASH_ACCEPTED and flags != 0):
        return
    locked_belt_rest_lengths(y, model.belts, protocol.belt_slack, belts)
    set_excursion_origins(trials.impact_diagnostics[i], offsets)
    crash = integrate(
        y, protocol.t_impact, trials.t_end[i], protocol.crash.max_step, model,
        Schedule(u, u, protocol.t_seated, protocol.t_ramp_end, protocol.t_impact,
                 protocol.pulse_dt, pulse, belts),
        protocol.crash, PeakTracker(True, protocol.t_impact, peaks, trials.peak_times[i],
                                    offsets),
        Recording(trials.record_time[i, n_braking:], trials.record_state[i, n_braking:],
                  trials.record_diagnostics[i, n_braking:], RECORD_MIN_DT),
        diag_end, no_end_evaluation())
    trials.crash_status[i] = crash.status
    trials.crashed[i] = crash.status == STATUS_OK
    trials.record_count[i] = n_braking + crash.recorded


@kernel
def trial_rows(rows, trials, seated, model, protocol, crash_mode):
    """Run the trials of ``rows`` (int64 indices into ``trials``, a :class:`TrialBatch`) from
    the ``seated`` state (30,) with the compiled ``model`` and ``protocol``; ``crash_mode`` is
    one of ``CRASH_*``."""
    u_floor = np.full(N_MUSCLES, protocol.u_min)
    diag_end = np.zeros(N_DIAG)
    offsets = np.zeros(N_PEAKS)
    for r in range(rows.shape[0]):
        _trial_row(rows[r], trials, seated, model, protocol, crash_mode, u_floor, diag_end,
                   offsets)


__all__ = [
    "CRASH_ACCEPTED", "CRASH_ALWAYS", "CRASH_MODES", "CRASH_NONE", "TrialBatch",
    "allocate_trials", "record_capacity", "trial_rows",
]
