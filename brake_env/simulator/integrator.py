"""Adaptive linearly implicit integration of the state derivative (SPEC section 9).

Method: ROS2, the two-stage second-order Rosenbrock W-method of Verwer, Spee, Blom & Hundsdorfer
(SIAM J Sci Comput 1999), gamma = 1 + 1/sqrt(2):

    (I - gamma h J) k1 = f(y_n)
    (I - gamma h J) k2 = f(y_n + h k1) - 2 k1
    y_{n+1} = y_n + 3/2 h k1 + 1/2 h k2,     error estimate h/2 (k1 + k2)

As a W-method it keeps order 2 with any approximation J of the Jacobian, so J holds only the
stiff parts: the contact/friction/joint damping d(q_ddot)/d(q_dot) = M^-1 D (friction with a
small regularisation velocity is the stiffest term), the kinematic identity dq/dt = q_dot, and
the diagonal derivatives of the CE lengths (stiff at low activation) and of the activations.
Solving with this J costs one 9x9 Cholesky factorisation per step.  Steps adapt to a mixed
absolute/relative tolerance, so the relaxed and braking phases take large steps and the crash
small ones; no randomness, threads or reductions enter, so results are bitwise reproducible.

Stimulation follows a ramp schedule: ``u_from`` until ``ramp_start``, linear to ``u_to`` at
``ramp_end``, ``u_to`` afterwards (``ramp_start == ramp_end`` is a step).  The vehicle
acceleration is a uniformly sampled pulse starting at ``pulse_start`` (zero outside it).
"""

from __future__ import annotations

import numpy as np

from brake_env._jit import kernel
from brake_env.model.body import N_COORDS, cholesky_factor, cholesky_substitute
from brake_env.model.muscles import CONST_ACT_DYNAMICS, MUS_D_ANKLE, MUS_D_HIP, MUS_D_KNEE
from brake_env.simulator.derivative import (
    D_F_AJ,
    D_F_AT,
    D_F_CF,
    D_F_RF,
    IACT,
    ILCE,
    IQD,
    JAC_DACT,
    JAC_DCE,
    JAC_DCE_DMT,
    JAC_KSEE,
    N_DIAG,
    N_JAC,
    N_MUSCLES,
    N_STATE,
    make_workspace,
    state_derivative,
)

GAMMA = 1.0 + 1.0 / np.sqrt(2.0)

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_STEP_UNDERFLOW = 2
STATUS_MAX_STEPS = 3
STATUS_MESSAGES = ("ok", "non-finite or singular state", "step size underflow",
                   "too many steps")

PK_F_RF = 0
PK_F_AT = 1
PK_F_CF = 2
PK_F_AJ = 3
PK_DORSIFLEXION = 4
N_PEAKS = 5
PEAK_NAMES = ("F_RF", "F_AT", "F_CF", "F_AJ", "peak_dorsiflexion")
_PEAK_DIAG = (D_F_RF, D_F_AT, D_F_CF, D_F_AJ)

ST_T = 0
ST_H = 1
ST_STATUS = 2
ST_STEPS = 3
ST_REJECTED = 4
ST_EVALS = 5
ST_RECORDED = 6
N_STATS = 7


@kernel
def stimulation_at(t, u_from, u_to, ramp_start, ramp_end, out):
    """Ramp schedule of the stimulation at time t into out (6,)."""
    if t >= ramp_end:
        w = 1.0
    elif t <= ramp_start:
        w = 0.0
    else:
        w = (t - ramp_start) / (ramp_end - ramp_start)
    for i in range(out.shape[0]):
        out[i] = u_from[i] + w * (u_to[i] - u_from[i])


@kernel
def vehicle_acceleration_at(t, pulse_start, pulse_dt, pulse):
    """Linear interpolation of the uniformly sampled pulse (m/s^2); zero outside it."""
    x = (t - pulse_start) / pulse_dt
    n = pulse.shape[0]
    if pulse.shape[0] == 0 or x < 0.0 or x > n - 1:
        return 0.0
    i = min(int(x), n - 2)
    w = x - i
    return pulse[i] + w * (pulse[i + 1] - pulse[i])


@kernel
def _muscle_arms(muscles, i):
    return muscles[i, MUS_D_HIP], muscles[i, MUS_D_KNEE], muscles[i, MUS_D_ANKLE]


@kernel
def _factor(M, damping, jac, muscles, h, chol):
    """Cholesky factor of the velocity block of (I - gamma h J) into chol.

    With the CE lengths and q eliminated, the block is M - gamma h D + sum_i w_i d_i d_i^T, where
    d_i are muscle i's moment arms (right hip, knee, ankle) and w_i couples its SEE stiffness
    k_i and CE rate derivatives.  False if not positive definite (the step is then rejected)."""
    n = M.shape[0]
    gh = GAMMA * h
    for i in range(n):
        for j in range(i + 1):
            chol[i, j] = M[i, j] - gh * damping[i, j]
    for m in range(N_MUSCLES):
        k = jac[JAC_KSEE + m]
        if k == 0.0:
            continue
        w = gh * gh * k * (1.0 - gh * jac[JAC_DCE_DMT + m] / (1.0 - gh * jac[JAC_DCE + m]))
        d = _muscle_arms(muscles, m)
        for a in range(3):
            for b in range(a + 1):
                chol[3 + a, 3 + b] += w * d[a] * d[b]
    return cholesky_factor(chol, chol)


@kernel
def _solve_stage(r, h, M, jac, muscles, chol, rhs_v, kv, k, act_dynamics):
    """k = (I - gamma h J)^-1 r for the structured J (see :func:`_factor`)."""
    gh = GAMMA * h
    for a in range(N_COORDS):
        acc = 0.0
        for b in range(N_COORDS):
            acc += M[a, b] * r[IQD + b]
        rhs_v[a] = acc
    for m in range(N_MUSCLES):
        k_see = jac[JAC_KSEE + m]
        if k_see == 0.0:
            continue
        d = _muscle_arms(muscles, m)
        dr = d[0] * r[3] + d[1] * r[4] + d[2] * r[5]
        mu = jac[JAC_DCE_DMT + m]
        coef = -gh * k_see * (dr + (r[ILCE + m] - gh * mu * dr) / (1.0 - gh * jac[JAC_DCE + m]))
        for a in range(3):
            rhs_v[3 + a] += coef * d[a]
    cholesky_substitute(chol, rhs_v, kv)
    for a in range(N_COORDS):
        k[IQD + a] = kv[a]
        k[a] = r[a] + gh * kv[a]
    for m in range(N_MUSCLES):
        d = _muscle_arms(muscles, m)
        dk = d[0] * k[3] + d[1] * k[4] + d[2] * k[5]
        k[ILCE + m] = (r[ILCE + m] - gh * jac[JAC_DCE_DMT + m] * dk) / (1.0 - gh * jac[JAC_DCE + m])
        if act_dynamics:
            k[IACT + m] = r[IACT + m] / (1.0 - gh * jac[JAC_DACT + m])
        else:
            k[IACT + m] = 0.0


@kernel
def _observe(t, y, diag, t_ref, track_peaks, peaks, peak_times):
    if not track_peaks:
        return
    for p in range(4):
        value = diag[_PEAK_DIAG[p]]
        if value > peaks[p]:
            peaks[p] = value
            peak_times[p] = t - t_ref
    dorsi = y[5] * 180.0 / np.pi
    if dorsi > peaks[PK_DORSIFLEXION]:
        peaks[PK_DORSIFLEXION] = dorsi
        peak_times[PK_DORSIFLEXION] = t - t_ref


@kernel
def integrate(y, t0, t_end, h0, model, u_from, u_to, ramp_start, ramp_end, pulse_start,
              pulse_dt, pulse, belt_rest, atol, rtol, max_step, min_step, max_steps,
              track_peaks, peak_ref_time, peaks, peak_times, rec_t, rec_y, rec_diag,
              rec_min_dt, diag_out, stats):
    """Integrate y (30,, in place) from t0 to t_end.

    ``peaks``/``peak_times`` (N_PEAKS,) are updated with running maxima over every accepted state
    when ``track_peaks`` (times relative to ``peak_ref_time``).  Accepted states at least
    ``rec_min_dt`` apart are written to ``rec_t``/``rec_y``/``rec_diag`` until they are full
    (capacity 0 = no recording).  ``diag_out`` receives the diagnostics of the final state and
    ``stats`` (N_STATS,) the final time, last step size, status, steps, rejections, derivative
    evaluations and records written.  Returns the status (``STATUS_*``).
    """
    ws = make_workspace()
    act_dynamics = model[2][CONST_ACT_DYNAMICS] != 0.0
    ydot = np.empty(N_STATE)
    ydot2 = np.empty(N_STATE)
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    y2 = np.empty(N_STATE)
    r2 = np.empty(N_STATE)
    diag = np.empty(N_DIAG)
    diag2 = np.empty(N_DIAG)
    M = np.empty((N_COORDS, N_COORDS))
    M2 = np.empty((N_COORDS, N_COORDS))
    damping = np.empty((N_COORDS, N_COORDS))
    diag_jac = np.empty(N_JAC)
    scratch_jac = np.empty(N_JAC)
    muscles = model[1]
    chol = np.empty((N_COORDS, N_COORDS))
    rhs_v = np.empty(N_COORDS)
    kv = np.empty(N_COORDS)
    u = np.empty(N_MUSCLES)
    t = t0
    h = min(h0, max_step)
    status = STATUS_OK
    steps = 0
    rejected = 0
    evals = 0
    n_rec = 0
    last_rec = -np.inf
    capacity = rec_t.shape[0]
    while True:
        stimulation_at(t, u_from, u_to, ramp_start, ramp_end, u)
        accel = vehicle_acceleration_at(t, pulse_start, pulse_dt, pulse)
        evals += 1
        if not state_derivative(y, u, accel, belt_rest, model, ws, ydot, diag, True, M, damping,
                                diag_jac):
            status = STATUS_NONFINITE
            break
        _observe(t, y, diag, peak_ref_time, track_peaks, peaks, peak_times)
        if n_rec < capacity and (t - last_rec >= rec_min_dt or t >= t_end):
            rec_t[n_rec] = t
            rec_y[n_rec] = y
            rec_diag[n_rec] = diag
            n_rec += 1
            last_rec = t
        if t >= t_end:
            break
        if steps >= max_steps:
            status = STATUS_MAX_STEPS
            break
        while True:
            h = min(h, max_step)
            # Land exactly on the ramp's corners and on t_end: the schedule is not smooth there.
            for corner in (ramp_start, ramp_end, t_end):
                if t < corner < t + h * (1.0 + 1e-9):
                    h = corner - t
            t_new = t + h
            if not _factor(M, damping, diag_jac, muscles, h, chol):
                rejected += 1
                h *= 0.25
                if h < min_step:
                    status = STATUS_STEP_UNDERFLOW
                    break
                continue
            _solve_stage(ydot, h, M, diag_jac, muscles, chol, rhs_v, kv, k1, act_dynamics)
            for i in range(N_STATE):
                y2[i] = y[i] + h * k1[i]
            stimulation_at(t_new, u_from, u_to, ramp_start, ramp_end, u)
            accel = vehicle_acceleration_at(t_new, pulse_start, pulse_dt, pulse)
            evals += 1
            ok = state_derivative(y2, u, accel, belt_rest, model, ws, ydot2, diag2, False, M2,
                                  damping, scratch_jac)
            err = np.inf
            if ok:
                for i in range(N_STATE):
                    r2[i] = ydot2[i] - 2.0 * k1[i]
                _solve_stage(r2, h, M, diag_jac, muscles, chol, rhs_v, kv, k2, act_dynamics)
                acc = 0.0
                for i in range(N_STATE):
                    y2[i] = y[i] + h * (1.5 * k1[i] + 0.5 * k2[i])
                    scale = atol[i] + rtol * max(abs(y[i]), abs(y2[i]))
                    e = 0.5 * h * (k1[i] + k2[i]) / scale
                    acc += e * e
                err = np.sqrt(acc / N_STATE)
            if err <= 1.0:
                t = t_new if t_new < t_end else t_end
                for i in range(N_STATE):
                    y[i] = y2[i]
                steps += 1
                factor = 5.0 if err < 1e-4 else min(5.0, 0.9 / np.sqrt(err))
                h = h * max(factor, 0.2)
                break
            rejected += 1
            h = h * (0.25 if not np.isfinite(err) else max(0.2, 0.9 / np.sqrt(err)))
            if h < min_step:
                status = STATUS_STEP_UNDERFLOW
                break
        if status != STATUS_OK:
            break
    for i in range(N_DIAG):
        diag_out[i] = diag[i]
    stats[ST_T] = t
    stats[ST_H] = h
    stats[ST_STATUS] = status
    stats[ST_STEPS] = steps
    stats[ST_REJECTED] = rejected
    stats[ST_EVALS] = evals
    stats[ST_RECORDED] = n_rec
    return status
