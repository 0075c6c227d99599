"""The compiled, GIL-free step of BrakeCrash-v0 episodes held as rows of :class:`EpisodeRows`.

One call of :func:`step_rows` advances any subset of rows by one control interval: the
stimulation follows the step schedule of the integrator (the action commanded ``delay`` earlier
switches on inside the interval), the interval is split at impact (the retractors lock there,
the pre-impact variables are frozen and the integrator switches to the crash step size), running
peaks are tracked from impact on, and the reward terms (:mod:`brake_env.envs.rewards`),
observation and termination are written.  Rows are independent, so the results do not depend on
which rows are stepped together or on the thread count.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from brake_env._jit import kernel
from brake_env.envs.rewards import (
    CRASH_TERMS,
    constraint_penalties,
    crash_force_term,
    effort_term,
    tracking_term,
)
from brake_env.model.body import N_COORDS
from brake_env.simulator.derivative import (
    D_ACCEL,
    D_ACTIVATION,
    D_BF,
    D_HD,
    D_MUSCLE,
    IQ,
    IQD,
    N_DIAG,
    N_MUSCLES,
    N_STATE,
)
from brake_env.simulator.integrator import (
    N_PEAKS,
    PK_F_AJ,
    PK_F_CF,
    STATUS_OK,
    EndEvaluation,
    PeakTracker,
    Recording,
    Schedule,
    allocate_end_evaluations,
    end_evaluation_row,
    integrate,
)
from brake_env.simulator.protocol import (
    BELT_STATE_SIZE,
    locked_belt_rest_lengths,
    set_excursion_origins,
)

R_TRACKING, R_CRASH, R_EFFORT, R_BRAKING, R_POSTURE, R_UNSTABLE = range(len(CRASH_TERMS))
N_TERMS = len(CRASH_TERMS)

END_TOLERANCE = 1e-8
"""A control interval ending within this (s) of the crash window's end is the last one, and
ends on it: a window that ends a few ns after a control step (a time to impact of 1e-9 s) gets
no last step of a few ns."""

# ---- raw observation entries (before scaling); OBS_TIME_TO_IMPACT is dropped when hidden ----
OBS_Q = 0
OBS_QD = OBS_Q + N_COORDS
OBS_ACTIVATION = OBS_QD + N_COORDS
OBS_FORCE = OBS_ACTIVATION + N_MUSCLES
OBS_PEDAL = OBS_FORCE + N_MUSCLES
OBS_HD = OBS_PEDAL + 1
OBS_ACCEL = OBS_HD + 1
OBS_TIME = OBS_ACCEL + 1
OBS_TIME_TO_IMPACT = OBS_TIME + 1
OBS_TARGET = OBS_TIME_TO_IMPACT + 1
N_OBS_RAW = OBS_TARGET + 1


class EpisodeRows(NamedTuple):
    """N BrakeCrash-v0 episodes, one row each (times in s since the start of the trial clock).

    ``state`` (N, 30), ``step_size`` (N,) the integrator's next step, ``t_impact`` / ``t_end``
    (N,), ``belt_state`` (N, 2) locked rest lengths (m), ``peaks`` / ``peak_times`` (N, N_PEAKS)
    running maxima since impact, ``credited`` (N, 2) the F_CF and F_AJ peaks already charged to
    the reward, ``target`` (N,) target pedal force (N), ``diagnostics`` (N, N_DIAG) at the end of
    the last step, ``impact_diagnostics`` / ``impact_state`` frozen at impact, ``stimulation``
    (N, 6) reaching the muscles at the end of the last step, ``history`` (N, hist_len, 6) ring of
    commanded stimulations, ``step`` (N,) control steps taken, ``impacted`` / ``done`` (N,),
    ``status`` (N,) integrator status, ``evaluations`` (N,) derivative evaluations so far,
    ``pulses`` (N, n) / ``pulse_length`` (N,) the crash pulses, the recording of the last
    step (``record_*``, capacity 0 = off), and ``end_evaluation``, each row's last derivative
    evaluation (:class:`~brake_env.simulator.integrator.EndEvaluation`), with which the next
    step starts.
    """

    state: np.ndarray
    step_size: np.ndarray
    t_impact: np.ndarray
    t_end: np.ndarray
    belt_state: np.ndarray
    peaks: np.ndarray
    peak_times: np.ndarray
    peak_offsets: np.ndarray
    credited: np.ndarray
    target: np.ndarray
    diagnostics: np.ndarray
    impact_diagnostics: np.ndarray
    impact_state: np.ndarray
    stimulation: np.ndarray
    history: np.ndarray
    step: np.ndarray
    impacted: np.ndarray
    done: np.ndarray
    status: np.ndarray
    evaluations: np.ndarray
    pulses: np.ndarray
    pulse_length: np.ndarray
    record_time: np.ndarray
    record_state: np.ndarray
    record_diagnostics: np.ndarray
    record_count: np.ndarray
    end_evaluation: EndEvaluation


def allocate_episodes(n: int, history_length: int, pulse_width: int,
                      record_capacity: int) -> EpisodeRows:
    """An :class:`EpisodeRows` of n rows, every episode marked done."""
    return EpisodeRows(
        state=np.zeros((n, N_STATE)), step_size=np.zeros(n), t_impact=np.zeros(n),
        t_end=np.zeros(n), belt_state=np.zeros((n, BELT_STATE_SIZE)), peaks=np.zeros((n, N_PEAKS)),
        peak_times=np.zeros((n, N_PEAKS)), peak_offsets=np.zeros((n, N_PEAKS)),
        credited=np.zeros((n, 2)), target=np.zeros(n),
        diagnostics=np.zeros((n, N_DIAG)), impact_diagnostics=np.zeros((n, N_DIAG)),
        impact_state=np.zeros((n, N_STATE)), stimulation=np.zeros((n, N_MUSCLES)),
        history=np.zeros((n, history_length, N_MUSCLES)), step=np.zeros(n, dtype=np.int64),
        impacted=np.zeros(n, dtype=np.bool_), done=np.ones(n, dtype=np.bool_),
        status=np.zeros(n, dtype=np.int64), evaluations=np.zeros(n, dtype=np.int64),
        pulses=np.zeros((n, pulse_width)), pulse_length=np.zeros(n, dtype=np.int64),
        record_time=np.zeros((n, record_capacity)),
        record_state=np.zeros((n, record_capacity, N_STATE)),
        record_diagnostics=np.zeros((n, record_capacity, N_DIAG)),
        record_count=np.zeros(n, dtype=np.int64),
        end_evaluation=allocate_end_evaluations(n, BELT_STATE_SIZE))


class ControlTiming(NamedTuple):
    """The control clock: trial time of braking onset ``t0`` (s), control interval ``dt`` (s),
    the neural delay as whole intervals ``delay_steps`` plus ``delay_remainder`` (s), the
    length of the action history ring and the interval between recorded states (s)."""

    t0: float
    dt: float
    delay_steps: int
    delay_remainder: float
    history_length: int
    record_dt: float


class ObservationScale(NamedTuple):
    """obs = clip((raw - offset) x multiplier, low, high) per raw entry (N_OBS_RAW,), with the
    time-to-impact entry dropped unless ``show_time_to_impact``."""

    offset: np.ndarray
    multiplier: np.ndarray
    low: np.ndarray
    high: np.ndarray
    show_time_to_impact: bool


@kernel
def _observe(i, t, rows, timing, scale, raw, obs):
    for m in range(N_COORDS):
        raw[OBS_Q + m] = rows.state[i, IQ + m]
        raw[OBS_QD + m] = rows.state[i, IQD + m]
    for m in range(N_MUSCLES):
        raw[OBS_ACTIVATION + m] = rows.diagnostics[i, D_ACTIVATION + m]
        raw[OBS_FORCE + m] = rows.diagnostics[i, D_MUSCLE + m]
    raw[OBS_PEDAL] = rows.diagnostics[i, D_BF]
    raw[OBS_HD] = rows.diagnostics[i, D_HD]
    raw[OBS_ACCEL] = rows.diagnostics[i, D_ACCEL]
    raw[OBS_TIME] = t - timing.t0
    raw[OBS_TIME_TO_IMPACT] = rows.t_impact[i] - t
    raw[OBS_TARGET] = rows.target[i]
    j = 0
    for m in range(N_OBS_RAW):
        if m == OBS_TIME_TO_IMPACT and not scale.show_time_to_impact:
            continue
        v = raw[m]
        if not np.isfinite(v):
            v = scale.offset[m]
        v = (v - scale.offset[m]) * scale.multiplier[m]
        v = min(max(v, scale.low[m]), scale.high[m])
        obs[i, j] = np.float32(v)
        j += 1


@kernel
def episode_time(rows, i, timing):
    """Trial time (s) of row i: the end of its last control step, which is the window's end
    once the episode has run to it (see :data:`END_TOLERANCE`)."""
    t = timing.t0 + rows.step[i] * timing.dt
    if rows.done[i] and t >= rows.t_end[i] - END_TOLERANCE:
        t = rows.t_end[i]
    return t


@kernel
def observe_rows(select, rows, timing, scale, obs):
    """Observations of the selected rows (e.g. after a reset) into obs (N, n_obs) float32."""
    raw = np.empty(N_OBS_RAW)
    for r in range(select.shape[0]):
        i = select[r]
        _observe(i, episode_time(rows, i, timing), rows, timing, scale, raw, obs)


@kernel
def _commanded(rows, i, j, timing, u_min, out):
    """Action j (0-based step index) from row i's history ring; the floor before step 0."""
    if j < 0:
        for m in range(N_MUSCLES):
            out[m] = u_min
        return
    slot = j % timing.history_length
    for m in range(N_MUSCLES):
        out[m] = rows.history[i, slot, m]


@kernel
def _advance(i, rows, t, t_stop, model, schedule, control, tracker, record_dt, diag_out):
    """Integrate row i from t to t_stop, appending to its recording; on success keep the next
    step size and the final diagnostics.  Returns the integrator status."""
    n0 = rows.record_count[i]
    stats = integrate(rows.state[i], t, t_stop, rows.step_size[i], model, schedule, control,
                      tracker,
                      Recording(rows.record_time[i, n0:], rows.record_state[i, n0:],
                                rows.record_diagnostics[i, n0:], record_dt),
                      diag_out, end_evaluation_row(rows.end_evaluation, i))
    rows.evaluations[i] += stats.evaluations
    rows.record_count[i] = n0 + stats.recorded
    if stats.status == STATUS_OK:
        rows.step_size[i] = stats.h
        rows.diagnostics[i, :] = diag_out
    return stats.status


@kernel
def _step_one(i, rows, actions, model, protocol, timing, weights, scale, obs, rew, terms, raw,
              u_from, u_to, diag_out, zero_belts):
    dt = timing.dt
    k = rows.step[i]
    u_min = protocol.u_min
    t_a = timing.t0 + k * dt
    t_end = rows.t_end[i]
    t_b = timing.t0 + (k + 1) * dt
    last = False
    if t_b >= t_end - END_TOLERANCE:
        t_b = t_end
        last = True
    # Record the commanded stimulation and pick the one that reaches the muscles.
    slot = k % timing.history_length
    effort = 0.0
    for m in range(N_MUSCLES):
        rows.history[i, slot, m] = actions[i, m]
        effort += actions[i, m] * actions[i, m]
    effort /= N_MUSCLES
    _commanded(rows, i, k - timing.delay_steps - 1, timing, u_min, u_from)
    _commanded(rows, i, k - timing.delay_steps, timing, u_min, u_to)
    switch = t_a + timing.delay_remainder
    for m in range(N_MUSCLES):
        rows.stimulation[i, m] = u_to[m]
    for m in range(N_TERMS):
        terms[i, m] = 0.0

    y = rows.state[i]
    tracker = PeakTracker(True, rows.t_impact[i], rows.peaks[i], rows.peak_times[i],
                          rows.peak_offsets[i])
    pulse = rows.pulses[i, :rows.pulse_length[i]]
    t_imp = rows.t_impact[i]
    target = rows.target[i]
    record_dt = timing.record_dt if timing.record_dt > 0.0 else dt
    status = STATUS_OK
    t_pre = 0.0
    bf_pre = rows.diagnostics[i, D_BF]
    t = t_a
    # Pre-impact part of the interval.
    if not rows.impacted[i]:
        t_stop = t_b if t_imp >= t_b else t_imp
        if t_stop > t:
            status = _advance(i, rows, t, t_stop, model,
                              Schedule(u_from, u_to, switch, switch, t_imp, protocol.pulse_dt,
                                       pulse, zero_belts),
                              protocol.braking,
                              PeakTracker(False, t_imp, tracker.values, tracker.times,
                                          tracker.offsets),
                              record_dt, diag_out)
            if status == STATUS_OK:
                t_pre = t_stop - t
                bf_pre = diag_out[D_BF]
                t = t_stop
        if status == STATUS_OK and t_imp < t_b:
            # Impact: the retractors lock, the pre-impact variables are frozen.
            rows.impacted[i] = True
            rows.impact_diagnostics[i, :] = rows.diagnostics[i]
            rows.impact_state[i, :] = y
            locked_belt_rest_lengths(y, model.belts, protocol.belt_slack, rows.belt_state[i])
            set_excursion_origins(rows.impact_diagnostics[i], rows.peak_offsets[i])
            braking, posture = constraint_penalties(rows.diagnostics[i], target, weights,
                                                    protocol)
            terms[i, R_BRAKING] = -braking
            terms[i, R_POSTURE] = -posture
    # Crash part of the interval.
    if status == STATUS_OK and rows.impacted[i] and t_b > t:
        status = _advance(i, rows, t, t_b, model,
                          Schedule(u_from, u_to, switch, switch, t_imp, protocol.pulse_dt,
                                   pulse, rows.belt_state[i]),
                          protocol.crash, tracker, record_dt, diag_out)
        if status == STATUS_OK:
            cf = max(rows.peaks[i, PK_F_CF], 0.0)
            aj = max(rows.peaks[i, PK_F_AJ], 0.0)
            d_cf = cf - rows.credited[i, 0]
            d_aj = aj - rows.credited[i, 1]
            rows.credited[i, 0] = cf
            rows.credited[i, 1] = aj
            terms[i, R_CRASH] = crash_force_term(d_cf, d_aj, weights)
    rows.step[i] = k + 1
    if status != STATUS_OK:
        rows.status[i] = status
        rows.done[i] = True
        for m in range(N_TERMS):
            terms[i, m] = 0.0
        terms[i, R_UNSTABLE] = -weights.unstable_penalty
        t_b = t
    else:
        terms[i, R_TRACKING] = tracking_term(t_pre, bf_pre, target, weights)
        terms[i, R_EFFORT] = effort_term(t_b - t_a, effort, weights)
        if last:
            rows.done[i] = True
    total = 0.0
    for m in range(N_TERMS):
        total += terms[i, m]
    rew[i] = total
    _observe(i, t_b, rows, timing, scale, raw, obs)


@kernel
def step_rows(select, rows, actions, model, protocol, timing, weights, scale, obs, rew, terms):
    """Advance the selected rows (int64 indices) of ``rows`` by one control interval.

    ``actions`` (N, 6) are stimulations in [0, 1]; ``obs`` (N, n_obs) float32, ``rew`` (N,) and
    ``terms`` (N, N_TERMS) receive the results of the stepped rows.  The caller resets
    ``rows.record_count`` of the stepped rows before the call.
    """
    raw = np.empty(N_OBS_RAW)
    u_from = np.empty(N_MUSCLES)
    u_to = np.empty(N_MUSCLES)
    diag_out = np.zeros(N_DIAG)
    zero_belts = np.zeros(BELT_STATE_SIZE)
    for r in range(select.shape[0]):
        _step_one(select[r], rows, actions, model, protocol, timing, weights, scale, obs, rew,
                  terms, raw, u_from, u_to, diag_out, zero_belts)


__all__ = [
    "N_OBS_RAW", "N_TERMS", "OBS_TIME_TO_IMPACT", "ControlTiming", "EpisodeRows",
    "ObservationScale", "allocate_episodes", "episode_time", "observe_rows", "step_rows",
]
