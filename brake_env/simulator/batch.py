"""Compiled, batched stepping kernels of the Gymnasium environments (:mod:`brake_env.envs`).

Every environment, single or vectorized, keeps its whole dynamic state in one row of a float64
matrix ``S`` (columns ``S_*``) and one row of an int64 matrix ``I`` (columns ``I_*``).  The
kernels below advance, observe and reward any subset of rows; they are ``nogil`` so a thread pool
can run disjoint row subsets on several cores.  A row never reads another row, so the result of
an environment does not depend on the batch size, the row order or the thread count: a vector
environment is bitwise identical to the same environments run one at a time.

Closed-loop crash episodes (``BrakeCrash-v0``) advance one control interval per call
(:func:`crash_step_rows`): the stimulation follows the step schedule of the integrator (the
action commanded ``delay`` earlier switches on inside the interval), the interval is split at
impact (the retractors lock there and the integrator switches to the crash step size), running
peaks are tracked from impact on, and the reward terms, observation and termination are written.

One-shot braking trials (``BrakePosture-v0``) run the publication's protocol with exactly the
integrator calls of :func:`brake_env.simulator.trial.simulate_trial` (:func:`posture_braking_rows`
and :func:`posture_crash_rows`), so their peaks are bitwise those of ``simulate_trial``.
"""

from __future__ import annotations

import numpy as np

from brake_env._jit import kernel
from brake_env.simulator.derivative import (
    D_ACCEL,
    D_ACTIVATION,
    D_BF,
    D_HAT_HEIGHT,
    D_HD,
    D_MUSCLE,
    IQ,
    IQD,
    N_DIAG,
    N_MUSCLES,
    N_STATE,
    SC_LAP_AX,
    SC_SH_AX,
)
from brake_env.simulator.integrator import (
    N_PEAKS,
    N_STATS,
    PK_F_AJ,
    PK_F_CF,
    ST_EVALS,
    ST_H,
    ST_RECORDED,
    STATUS_OK,
    integrate,
)

# ---- float state row -----------------------------------------------------------------------
S_Y = 0
S_H = S_Y + N_STATE
S_T_IMPACT = S_H + 1
S_T_END = S_T_IMPACT + 1
S_BELT = S_T_END + 1
S_PEAK = S_BELT + 2
S_PEAK_T = S_PEAK + N_PEAKS
S_REPORTED = S_PEAK_T + N_PEAKS
S_TARGET = S_REPORTED + 2
S_DIAG = S_TARGET + 1
S_DIAG_IMPACT = S_DIAG + N_DIAG
S_Y_IMPACT = S_DIAG_IMPACT + N_DIAG
S_U = S_Y_IMPACT + N_STATE
S_HIST = S_U + N_MUSCLES
"""Start of the action history ring (``hist_len`` x 6 stimulations); the row has
``S_HIST + 6 hist_len`` columns."""

# ---- int state row -------------------------------------------------------------------------
I_K = 0
I_IMPACTED = 1
I_DONE = 2
I_STATUS = 3
I_EVALS = 4
I_COUNT = 5

# ---- configuration vector (shared by all rows) ---------------------------------------------
C_T0 = 0
C_DT = 1
C_DELAY_STEPS = 2
C_DELAY_REM = 3
C_U_MIN = 4
C_MAX_STEP = 5
C_MAX_STEP_CRASH = 6
C_MIN_STEP = 7
C_MAX_STEPS = 8
C_RTOL = 9
C_PULSE_DT = 10
C_W_TRACK = 11
C_W_EFFORT = 12
C_W_CF = 13
C_W_AJ = 14
C_W_BRAKE = 15
C_W_POSTURE = 16
C_UNSTABLE_PENALTY = 17
C_BODY_WEIGHT = 18
C_MAX_PEDAL = 19
C_MAX_HD = 20
C_MAX_HAT = 21
C_OBS_TTI = 22
C_HIST_LEN = 23
C_REC_DT = 24
C_HD_SCALE = 25
C_HAT_SCALE = 26
C_BELT_SLACK = 27
C_COUNT = 28

# ---- reward terms --------------------------------------------------------------------------
R_TRACKING = 0
R_CRASH = 1
R_EFFORT = 2
R_BRAKING = 3
R_POSTURE = 4
R_UNSTABLE = 5
N_TERMS = 6
TERM_NAMES = ("tracking", "crash", "effort", "braking", "posture", "unstable")

# ---- raw observation entries (before scaling); OBS_TTI is dropped when hidden --------------
OBS_Q = 0
OBS_QD = 9
OBS_ACT = 18
OBS_FORCE = 24
OBS_PEDAL = 30
OBS_HD = 31
OBS_ACCEL = 32
OBS_TIME = 33
OBS_TTI = 34
OBS_TARGET = 35
N_OBS_RAW = 36


def row_width(hist_len: int) -> int:
    """Columns of the float state row for an action history of ``hist_len`` entries."""
    return S_HIST + N_MUSCLES * hist_len


@kernel
def constraint_penalty(diag, target, C):
    """(braking, posture) penalties (>= 0) of a pre-impact state with diagnostics ``diag``.

    braking = w_brake max(0, target - BF) / body weight; posture = w_posture (1 + excess / scale)
    for each acceptance criterion of SPEC section 7 that is violated: BF above the maximum
    (excess in body weights), HD outside [0, max] (in ``hd_scale``), HAT COM height at or above
    the maximum (in ``hat_scale``).
    """
    bw = C[C_BODY_WEIGHT]
    bf = diag[D_BF]
    braking = C[C_W_BRAKE] * max(0.0, target - bf) / bw
    w = C[C_W_POSTURE]
    posture = 0.0
    if bf > C[C_MAX_PEDAL]:
        posture += w * (1.0 + (bf - C[C_MAX_PEDAL]) / bw)
    hd = diag[D_HD]
    if hd < 0.0:
        posture += w * (1.0 - hd / C[C_HD_SCALE])
    elif hd > C[C_MAX_HD]:
        posture += w * (1.0 + (hd - C[C_MAX_HD]) / C[C_HD_SCALE])
    hat = diag[D_HAT_HEIGHT]
    if hat >= C[C_MAX_HAT]:
        posture += w * (1.0 + (hat - C[C_MAX_HAT]) / C[C_HAT_SCALE])
    return braking, posture


@kernel
def _locked_belts(y, sc, slack, out):
    """Belt rest lengths (m) when the retractors lock in state y (anchor-to-point distance)."""
    x = y[0]
    yy = y[1]
    c = np.cos(y[2])
    s = np.sin(y[2])
    for b in range(2):
        off = SC_LAP_AX if b == 0 else SC_SH_AX
        px = x + c * sc[off + 2] - s * sc[off + 3]
        py = yy + s * sc[off + 2] + c * sc[off + 3]
        dx = sc[off] - px
        dy = sc[off + 1] - py
        out[b] = np.sqrt(dx * dx + dy * dy) + slack


@kernel
def _observe(i, t, S, C, scale_off, scale_mul, lo, hi, raw, obs):
    t0 = C[C_T0]
    for m in range(9):
        raw[OBS_Q + m] = S[i, S_Y + IQ + m]
        raw[OBS_QD + m] = S[i, S_Y + IQD + m]
    for m in range(N_MUSCLES):
        raw[OBS_ACT + m] = S[i, S_DIAG + D_ACTIVATION + m]
        raw[OBS_FORCE + m] = S[i, S_DIAG + D_MUSCLE + m]
    raw[OBS_PEDAL] = S[i, S_DIAG + D_BF]
    raw[OBS_HD] = S[i, S_DIAG + D_HD]
    raw[OBS_ACCEL] = S[i, S_DIAG + D_ACCEL]
    raw[OBS_TIME] = t - t0
    raw[OBS_TTI] = S[i, S_T_IMPACT] - t
    raw[OBS_TARGET] = S[i, S_TARGET]
    show_tti = C[C_OBS_TTI] != 0.0
    j = 0
    for m in range(N_OBS_RAW):
        if m == OBS_TTI and not show_tti:
            continue
        v = raw[m]
        if not np.isfinite(v):
            v = scale_off[m]
        v = (v - scale_off[m]) * scale_mul[m]
        v = min(max(v, lo[m]), hi[m])
        obs[i, j] = np.float32(v)
        j += 1


@kernel
def crash_observe_rows(rows, S, I, C, scale_off, scale_mul, lo, hi, obs):
    """Observations of the given rows (e.g. after a reset) into obs (N, n_obs) float32."""
    raw = np.empty(N_OBS_RAW)
    for r in range(rows.shape[0]):
        i = rows[r]
        t = C[C_T0] + I[i, I_K] * C[C_DT]
        if I[i, I_DONE] != 0:
            t = min(t, S[i, S_T_END])
        _observe(i, t, S, C, scale_off, scale_mul, lo, hi, raw, obs)


@kernel
def _history_get(S, i, j, hist_len, u_min, out):
    """Action j (0-based step index) from row i's history ring; the floor before step 0."""
    if j < 0:
        for m in range(N_MUSCLES):
            out[m] = u_min
        return
    base = S_HIST + N_MUSCLES * (j % hist_len)
    for m in range(N_MUSCLES):
        out[m] = S[i, base + m]


@kernel
def _crash_step_one(i, S, I, actions, C, model, atol, pulses, plen, scale_off, scale_mul, lo,
                    hi, obs, rew, terms, rec_t, rec_y, rec_diag, rec_n, raw, u_from, u_to,
                    diag_out, stats, scratch_belts, zero_belts):
    t0 = C[C_T0]
    dt = C[C_DT]
    k = I[i, I_K]
    hist_len = int(C[C_HIST_LEN])
    m_delay = int(C[C_DELAY_STEPS])
    u_min = C[C_U_MIN]
    t_a = t0 + k * dt
    t_end = S[i, S_T_END]
    t_b = t0 + (k + 1) * dt
    last = False
    if t_b >= t_end - 1e-12:
        t_b = t_end
        last = True
    # Record the commanded stimulation and pick the one that reaches the muscles.
    base = S_HIST + N_MUSCLES * (k % hist_len)
    effort = 0.0
    for m in range(N_MUSCLES):
        S[i, base + m] = actions[i, m]
        effort += actions[i, m] * actions[i, m]
    effort /= N_MUSCLES
    _history_get(S, i, k - m_delay - 1, hist_len, u_min, u_from)
    _history_get(S, i, k - m_delay, hist_len, u_min, u_to)
    switch = t_a + C[C_DELAY_REM]
    for m in range(N_MUSCLES):
        S[i, S_U + m] = u_to[m]
    for m in range(N_TERMS):
        terms[i, m] = 0.0

    y = S[i, S_Y:S_Y + N_STATE]
    peaks = S[i, S_PEAK:S_PEAK + N_PEAKS]
    peak_t = S[i, S_PEAK_T:S_PEAK_T + N_PEAKS]
    pulse = pulses[i, :plen[i]]
    t_imp = S[i, S_T_IMPACT]
    target = S[i, S_TARGET]
    bw = C[C_BODY_WEIGHT]
    max_steps = int(C[C_MAX_STEPS])
    rec_dt = C[C_REC_DT]
    status = STATUS_OK
    t_pre = 0.0
    bf_pre = S[i, S_DIAG + D_BF]
    t = t_a
    # Pre-impact part of the interval.
    if I[i, I_IMPACTED] == 0:
        t_stop = t_b if t_imp >= t_b else t_imp
        if t_stop > t:
            n0 = rec_n[i]
            status = integrate(y, t, t_stop, S[i, S_H], model, u_from, u_to, switch, switch,
                               t_imp, C[C_PULSE_DT], pulse, zero_belts, atol, C[C_RTOL],
                               C[C_MAX_STEP], C[C_MIN_STEP], max_steps, False, t_imp, peaks,
                               peak_t, rec_t[i, n0:], rec_y[i, n0:], rec_diag[i, n0:],
                               rec_dt if rec_dt > 0.0 else dt, diag_out, stats)
            I[i, I_EVALS] += int(stats[ST_EVALS])
            rec_n[i] = n0 + int(stats[ST_RECORDED])
            if status == STATUS_OK:
                S[i, S_H] = stats[ST_H]
                for m in range(N_DIAG):
                    S[i, S_DIAG + m] = diag_out[m]
                t_pre = t_stop - t
                bf_pre = diag_out[D_BF]
                t = t_stop
        if status == STATUS_OK and t_imp < t_b:
            # Impact: the retractors lock, pre-impact variables are frozen.
            I[i, I_IMPACTED] = 1
            for m in range(N_DIAG):
                S[i, S_DIAG_IMPACT + m] = S[i, S_DIAG + m]
            for m in range(N_STATE):
                S[i, S_Y_IMPACT + m] = y[m]
            _locked_belts(y, model[6], C[C_BELT_SLACK], scratch_belts)
            S[i, S_BELT] = scratch_belts[0]
            S[i, S_BELT + 1] = scratch_belts[1]
            braking, posture = constraint_penalty(S[i, S_DIAG:S_DIAG + N_DIAG], target, C)
            terms[i, R_BRAKING] = -braking
            terms[i, R_POSTURE] = -posture
    # Crash part of the interval.
    if status == STATUS_OK and I[i, I_IMPACTED] != 0 and t_b > t:
        n0 = rec_n[i]
        status = integrate(y, t, t_b, S[i, S_H], model, u_from, u_to, switch, switch, t_imp,
                           C[C_PULSE_DT], pulse, S[i, S_BELT:S_BELT + 2], atol, C[C_RTOL],
                           C[C_MAX_STEP_CRASH], C[C_MIN_STEP], max_steps, True, t_imp, peaks,
                           peak_t, rec_t[i, n0:], rec_y[i, n0:], rec_diag[i, n0:],
                           rec_dt if rec_dt > 0.0 else dt, diag_out, stats)
        I[i, I_EVALS] += int(stats[ST_EVALS])
        rec_n[i] = n0 + int(stats[ST_RECORDED])
        if status == STATUS_OK:
            S[i, S_H] = stats[ST_H]
            for m in range(N_DIAG):
                S[i, S_DIAG + m] = diag_out[m]
            cf = max(peaks[PK_F_CF], 0.0)
            aj = max(peaks[PK_F_AJ], 0.0)
            d_cf = cf - S[i, S_REPORTED]
            d_aj = aj - S[i, S_REPORTED + 1]
            S[i, S_REPORTED] = cf
            S[i, S_REPORTED + 1] = aj
            terms[i, R_CRASH] = -(C[C_W_CF] * d_cf + C[C_W_AJ] * d_aj) / bw
    I[i, I_K] = k + 1
    if status != STATUS_OK:
        I[i, I_STATUS] = status
        I[i, I_DONE] = 1
        for m in range(N_TERMS):
            terms[i, m] = 0.0
        terms[i, R_UNSTABLE] = -C[C_UNSTABLE_PENALTY]
        t_b = t
    else:
        terms[i, R_TRACKING] = -C[C_W_TRACK] * t_pre * abs(bf_pre - target) / bw
        terms[i, R_EFFORT] = -C[C_W_EFFORT] * (t_b - t_a) * effort
        if last:
            I[i, I_DONE] = 1
    total = 0.0
    for m in range(N_TERMS):
        total += terms[i, m]
    rew[i] = total
    _observe(i, t_b, S, C, scale_off, scale_mul, lo, hi, raw, obs)


@kernel
def crash_step_rows(rows, S, I, actions, C, model, atol, pulses, plen, scale_off, scale_mul, lo,
                    hi, obs, rew, terms, rec_t, rec_y, rec_diag, rec_n):
    """Advance the given rows by one control interval (see the module docstring).

    ``actions`` (N, 6) are stimulations in [0, 1]; ``obs`` (N, n_obs) float32, ``rew`` (N,) and
    ``terms`` (N, N_TERMS) receive the results of the stepped rows.  ``rec_*`` (N, cap, ...)
    record intermediate states for rendering (capacity 0 = off), ``rec_n`` (N,) counts them.
    """
    raw = np.empty(N_OBS_RAW)
    u_from = np.empty(N_MUSCLES)
    u_to = np.empty(N_MUSCLES)
    diag_out = np.zeros(N_DIAG)
    stats = np.zeros(N_STATS)
    scratch = np.zeros(2)
    zero_belts = np.zeros(2)
    for r in range(rows.shape[0]):
        _crash_step_one(rows[r], S, I, actions, C, model, atol, pulses, plen, scale_off,
                        scale_mul, lo, hi, obs, rew, terms, rec_t, rec_y, rec_diag, rec_n, raw,
                        u_from, u_to, diag_out, stats, scratch, zero_belts)


@kernel
def posture_braking_rows(rows, Y, U, model, atol, rtol, max_step, min_step, max_steps, u_min,
                         t_seated, t_ramp_end, t_impact, pulse_dt, pulses, plen, diag, status):
    """Braking phase of :func:`~brake_env.simulator.trial.simulate_trial` for the given rows.

    Y (N, 30) holds the seated state on entry and the impact state on exit; U (N, 6) the target
    stimulations (already floored); diag (N, N_DIAG) receives the pre-impact diagnostics and
    status (N,) the integrator status.
    """
    u_floor = np.full(N_MUSCLES, u_min)
    peaks = np.zeros(N_PEAKS)
    times = np.zeros(N_PEAKS)
    empty = np.zeros(0)
    stats = np.zeros(N_STATS)
    belts = np.zeros(2)
    for r in range(rows.shape[0]):
        i = rows[r]
        status[i] = integrate(Y[i], t_seated, t_impact, max_step, model, u_floor, U[i], t_seated,
                              t_ramp_end, t_impact, pulse_dt, pulses[i, :plen[i]], belts, atol,
                              rtol, max_step, min_step, max_steps, False, t_impact, peaks, times,
                              empty, np.zeros((0, N_STATE)), np.zeros((0, N_DIAG)), 1e-4,
                              diag[i], stats)


@kernel
def posture_crash_rows(rows, Y, U, model, atol, rtol, max_step_crash, min_step, max_steps,
                       t_seated, t_ramp_end, t_impact, t_end, pulse_dt, pulses, plen, belts,
                       peaks, peak_times, status):
    """Crash phase of :func:`~brake_env.simulator.trial.simulate_trial` for the given rows.

    ``belts`` (N, 2) are the locked rest lengths; ``peaks``/``peak_times`` (N, N_PEAKS) must be
    -inf / 0 on entry; ``t_end`` (N,) is each row's end of the crash window.
    """
    empty = np.zeros(0)
    stats = np.zeros(N_STATS)
    diag = np.zeros(N_DIAG)
    for r in range(rows.shape[0]):
        i = rows[r]
        status[i] = integrate(Y[i], t_impact, t_end[i], max_step_crash, model, U[i], U[i],
                              t_seated, t_ramp_end, t_impact, pulse_dt, pulses[i, :plen[i]],
                              belts[i], atol, rtol, max_step_crash, min_step, max_steps, True,
                              t_impact, peaks[i], peak_times[i], empty, np.zeros((0, N_STATE)),
                              np.zeros((0, N_DIAG)), 1e-4, diag, stats)


__all__ = [
    "C_COUNT", "I_COUNT", "N_OBS_RAW", "N_TERMS", "TERM_NAMES", "constraint_penalty",
    "crash_observe_rows", "crash_step_rows", "posture_braking_rows", "posture_crash_rows",
    "row_width",
]
