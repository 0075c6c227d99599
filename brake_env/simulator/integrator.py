"""Adaptive linearly implicit integration of the state derivative (SPEC section 9).

Two Rosenbrock W-methods share the step control, the schedule handling and the linear algebra
(``IntegratorParams.method``):

- ``"ros34pw2"`` (default): ROS34PW2 of Rang & Angermann (BIT 2005), four stages, order 3 with
  an embedded order-2 solution for the error estimate, stiffly accurate, L-stable, gamma =
  0.435866521508459.  Taken here in the C form of Hairer & Wanner (Solving ODEs II, IV.7:
  u_i = sum_j gamma_ij k_j), so that no product with J is needed: with v_i = u_i / h,

      (I - gamma h J) v_i = gamma (f(t + c_i h, y + h sum_j<i a_ij v_j) + sum_j<i d_ij v_j)
      y_{n+1} = y_n + h sum_i m_i v_i,      error estimate h sum_i (m_i - m^_i) v_i

  (A = alpha Gamma^-1, D = -Gamma^-1 off the diagonal, m = b Gamma^-1, m^ = b^ Gamma^-1; the
  stage times c_i = sum_j alpha_ij), four derivative evaluations a step.
- ``"ros2"``: the two-stage second-order method of Verwer, Spee, Blom & Hundsdorfer (SIAM J Sci
  Comput 1999), gamma = 1 + 1/sqrt(2), two evaluations a step; the integrator of brake-env up
  to version 0.1 (its error estimate is first order):

      (I - gamma h J) k1 = f(y_n)
      (I - gamma h J) k2 = f(y_n + h k1) - 2 k1
      y_{n+1} = y_n + 3/2 h k1 + 1/2 h k2,     error estimate h/2 (k1 + k2)

As W-methods they keep their order with any approximation J of the Jacobian (the time
derivative of the schedule included, taken as zero), so J holds only the stiff parts: the
contact/friction/joint damping d(q_ddot)/d(q_dot) = M^-1 D (friction with a small
regularisation velocity is the stiffest term), the kinematic identity dq/dt = q_dot, and the
diagonal derivatives of the CE lengths (stiff at low activation) and of the activations.
Solving with this J costs one 9x9 Cholesky factorisation per step.  Steps adapt to a mixed
absolute/relative tolerance, so the relaxed and braking phases take large steps and the crash
small ones; no randomness, threads or reductions enter, so results are bitwise reproducible.

The inputs of one call are records, not positional lists (numba-compatible NamedTuples):
:class:`Schedule` (stimulation ramp, crash pulse, belt rest lengths), :class:`StepControl`
(method, tolerances and step limits), :class:`PeakTracker` (running maxima of the crash
outputs) and :class:`Recording` (buffers for time series); :func:`integrate` returns
:class:`IntegrationStats`.

Stimulation follows a ramp schedule: ``u_from`` until ``ramp_start``, linear to ``u_to`` at
``ramp_end``, ``u_to`` afterwards (``ramp_start == ramp_end`` is a step; steps land on it, and
every stage of a step takes the stimulation of the side on which the step starts).  The vehicle
acceleration is a uniformly sampled pulse starting at ``pulse_start`` (zero outside it).
"""

from __future__ import annotations

from fractions import Fraction
from typing import Any, NamedTuple

import numpy as np

from brake_env._jit import kernel
from brake_env.model.body import N_COORDS, cholesky_factor, cholesky_substitute
from brake_env.model.muscles import CONST_ACT_DYNAMICS, MUS_D_ANKLE, MUS_D_HIP, MUS_D_KNEE
from brake_env.params import INTEGRATION_METHODS
from brake_env.simulator.derivative import (
    D_CHEST_X,
    D_F_AJ,
    D_F_AT,
    D_F_CF,
    D_F_RF,
    D_FOOT_PENETRATION,
    D_HIP_X,
    D_LAP,
    D_LAP_STRETCH,
    D_PENETRATION,
    D_SEAT_PENETRATION,
    D_SEAT_X,
    D_SEAT_Y,
    D_SHOULDER,
    D_TRUNK_THIGH,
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
    activation_terms,
    knee_panel_depth,
    make_workspace,
    state_derivative,
)

METHOD_ROS2 = INTEGRATION_METHODS.index("ros2")
METHOD_ROS34PW2 = INTEGRATION_METHODS.index("ros34pw2")

GAMMA = 1.0 + 1.0 / np.sqrt(2.0)
"""ROS2's gamma."""

ROS34PW2_GAMMA = 0.435866521508459
ROS34PW2_ALPHA = np.array([
    [0.0, 0.0, 0.0, 0.0],
    [0.87173304301691801, 0.0, 0.0, 0.0],
    [0.84457060015369423, -0.11299064236484185, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0]])
ROS34PW2_GAMMA_MATRIX = np.array([
    [ROS34PW2_GAMMA, 0.0, 0.0, 0.0],
    [-0.87173304301691801, ROS34PW2_GAMMA, 0.0, 0.0],
    [-0.90338057013044082, 0.054180672388095326, ROS34PW2_GAMMA, 0.0],
    [0.24212380706095346, -1.2232505839045147, 0.54526025533510214, ROS34PW2_GAMMA]])
ROS34PW2_B = np.array([0.24212380706095346, -1.2232505839045147, 1.5452602553351020,
                       ROS34PW2_GAMMA])
ROS34PW2_B_EMBEDDED = np.array([0.37810903145819369, -0.096042292212423178, 0.5,
                                0.2179332607542295])
"""ROS34PW2's published coefficients (Rang & Angermann 2005, Table 2): alpha_ij, gamma_ij,
the weights b_i of the order-3 solution and b^_i of the embedded order-2 one."""


def c_form(alpha: np.ndarray, gamma: np.ndarray, b: np.ndarray, b_embedded: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, D, m, m - m^, c) of a Rosenbrock method in the C form (see the module docstring).

    Computed in exact rational arithmetic from the coefficients' binary values and rounded
    once: a LAPACK inverse and BLAS products would take the last bits from whichever kernels
    OpenBLAS picks for the CPU, and every trial's numbers with them (docs/reproducibility.md).
    """
    n = len(b)

    def exact(matrix: Any) -> list[list[Fraction]]:
        return [[Fraction(float(v)) for v in row] for row in np.atleast_2d(matrix)]

    def product(x: list[list[Fraction]], y: list[list[Fraction]]) -> list[list[Fraction]]:
        return [[sum((x[i][k] * y[k][j] for k in range(len(y))), Fraction(0))
                 for j in range(len(y[0]))] for i in range(len(x))]

    def rounded(x: list[list[Fraction]]) -> np.ndarray:
        return np.array([[float(v) for v in row] for row in x])

    g = exact(gamma)
    if any(g[i][j] != 0 for i in range(n) for j in range(i + 1, n)):
        raise ValueError("c_form: gamma must be lower triangular")
    # Gamma^-1 by forward substitution, column by column (Gamma is lower triangular).
    inverse = [[Fraction(0)] * n for _ in range(n)]
    for j in range(n):
        for i in range(j, n):
            known = sum((g[i][k] * inverse[k][j] for k in range(j, i)), Fraction(0))
            inverse[i][j] = ((1 if i == j else 0) - known) / g[i][i]
    couple = [[-inverse[i][j] if i != j else Fraction(0) for j in range(n)] for i in range(n)]
    m = product(exact(b), inverse)
    m_embedded = product(exact(b_embedded), inverse)
    c = [[sum(row, Fraction(0))] for row in exact(alpha)]
    return (rounded(product(exact(alpha), inverse)), rounded(couple), rounded(m)[0],
            rounded([[x - y for x, y in zip(m[0], m_embedded[0], strict=True)]])[0],
            rounded(c)[:, 0])


R34_A, R34_D, R34_M, R34_E, R34_C = c_form(ROS34PW2_ALPHA, ROS34PW2_GAMMA_MATRIX, ROS34PW2_B,
                                            ROS34PW2_B_EMBEDDED)
R34_STAGES = 4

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
PK_TORSO_PITCH = 5
PK_HIP_EXCURSION = 6
PK_CHEST_EXCURSION = 7
PK_LAP_BELT = 8
PK_SHOULDER_BELT = 9
PK_TRUNK_THIGH = 10
PK_PENETRATION = 11
PK_SEAT_PENETRATION = 12
PK_KNEE_PANEL = 13
PK_SEAT_FORCE = 14
PK_FOOT_PENETRATION = 15
N_PEAKS = 16
PEAK_NAMES = ("F_RF", "F_AT", "F_CF", "F_AJ", "peak_dorsiflexion", "torso_pitch",
              "hip_excursion", "chest_excursion", "lap_belt_force", "shoulder_belt_force",
              "trunk_thigh_force", "max_penetration", "seat_penetration", "knee_panel_depth",
              "seat_force", "foot_penetration")
"""Running maxima tracked during the crash: the four foot/ankle forces (N), ankle dorsiflexion
(deg), the kinematic checks (torso pitch forward of vertical, deg; forward excursion of the hip
joint and of the chest point since impact, m; lap, shoulder belt and trunk-thigh forces, N;
deepest penetration of any contact element into a cabin surface, and of a seat element, m;
depth of the front of a knee beyond the instrument panel's line, m, negative: clearance;
magnitude of the seat pan's and seat back's resultant force on the body, normal and friction,
N; deepest penetration of a foot element, m)."""
FORCE_PEAKS = ("F_RF", "F_AT", "F_CF", "F_AJ", "lap_belt_force", "shoulder_belt_force",
               "trunk_thigh_force", "seat_force")
"""The peaks of :data:`PEAK_NAMES` that are forces (N): one that stays 0 over the crash has no
peak, and its recorded time (the start of the window) is no peak time."""
_PEAK_DIAG = (D_F_RF, D_F_AT, D_F_CF, D_F_AJ, -1, -1, D_HIP_X, D_CHEST_X, D_LAP, D_SHOULDER,
              D_TRUNK_THIGH, D_PENETRATION, D_SEAT_PENETRATION, -1, -1, D_FOOT_PENETRATION)
"""Diagnostic of each peak (-1: computed in :func:`_observe`, from the state (dorsiflexion,
torso pitch, the knees) or from two diagnostics (the seat force's components))."""

CORNER_TOLERANCE = 1e-9
"""Relative overshoot of a step past a schedule corner that still lands on the corner (and
relative shortfall of a recording interval that still counts as complete)."""


class Schedule(NamedTuple):
    """What drives the model over one call: the stimulation ramp (``u_from`` (6,) until
    ``ramp_start``, linear to ``u_to`` (6,) at ``ramp_end``, s), the crash pulse (m/s^2,
    uniformly sampled every ``pulse_dt`` s from ``pulse_start``; empty = none) and the belt
    state (4,): rest lengths (m; <= 0 while the retractors are unlocked) and largest stretches
    (m), the latter updated in place after every accepted step."""

    u_from: np.ndarray
    u_to: np.ndarray
    ramp_start: float
    ramp_end: float
    pulse_start: float
    pulse_dt: float
    pulse: np.ndarray
    belt_state: np.ndarray


class StepControl(NamedTuple):
    """Error control and limits: per-component absolute tolerances (30,), relative tolerance,
    largest and smallest step (s), most steps per call, and the method (``METHOD_*``)."""

    atol: np.ndarray
    rtol: float
    max_step: float
    min_step: float
    max_steps: int
    method: int


class PeakTracker(NamedTuple):
    """Running maxima (:data:`PEAK_NAMES`) over every accepted state when ``track``:
    ``values`` (N_PEAKS,) and ``times`` (N_PEAKS,, s after ``ref_time``), updated in place, of
    the observed values minus ``offsets`` (N_PEAKS,: the impact positions of the excursions)."""

    track: bool
    ref_time: float
    values: np.ndarray
    times: np.ndarray
    offsets: np.ndarray


class Recording(NamedTuple):
    """Buffers for the first accepted state at or after each point t0 + k ``min_dt`` (s) of a
    call from t0, and the last one: ``time`` (cap,), ``state`` (cap, 30), ``diagnostics``
    (cap, N_DIAG); filled until full (capacity 0 = no recording)."""

    time: np.ndarray
    state: np.ndarray
    diagnostics: np.ndarray
    min_dt: float


class EndEvaluation(NamedTuple):
    """The last derivative evaluation of a call (at its end state), kept for the next call.

    A closed-loop caller integrates one control interval per call, and each call starts from
    the state at which the previous one ended, with a new stimulation.  The derivative is a
    pure function of (y, u, vehicle acceleration, belt state), and with activation dynamics u
    enters only da/dt and d(da/dt)/da; so the first evaluation of the next call is the stored
    one with those 12 numbers recomputed, bit for bit (one evaluation with its Jacobian parts
    of the 10-19 of a 10 ms interval).  The stored key (state, acceleration, belt state) is
    compared with the new call's, so a reset, an impact (belts lock, the pulse starts) or a
    belt history that moved falls back to a full evaluation.  The model is not part of the
    key: a memory belongs to one model (an environment's rows keep theirs for their life).

    ``valid`` (1,) bool, or (0,) for no memory (:func:`no_end_evaluation`); key ``y``
    (N_STATE,), ``vehicle_accel`` (1,) m/s^2, ``belt_state`` (4,); the evaluation itself:
    ``ydot`` (N_STATE,), ``diag`` (N_DIAG,), ``M`` and ``damping`` (9, 9), ``diag_jac``
    (N_JAC,).  The integrator works in these buffers directly.
    """

    valid: np.ndarray
    y: np.ndarray
    vehicle_accel: np.ndarray
    belt_state: np.ndarray
    ydot: np.ndarray
    diag: np.ndarray
    M: np.ndarray
    damping: np.ndarray
    diag_jac: np.ndarray


def allocate_end_evaluations(n: int, belt_state_size: int) -> EndEvaluation:
    """An :class:`EndEvaluation` of n rows (leading dimension n, all invalid) for schedules
    with belt states of ``belt_state_size``; row i is :func:`end_evaluation_row`."""
    return EndEvaluation(
        np.zeros(n, dtype=np.bool_), np.zeros((n, N_STATE)), np.zeros(n),
        np.zeros((n, belt_state_size)), np.zeros((n, N_STATE)), np.zeros((n, N_DIAG)),
        np.zeros((n, N_COORDS, N_COORDS)), np.zeros((n, N_COORDS, N_COORDS)),
        np.zeros((n, N_JAC)))


@kernel
def end_evaluation_row(memory, i):
    """Row i of an :func:`allocate_end_evaluations` record, as views."""
    return EndEvaluation(memory.valid[i:i + 1], memory.y[i], memory.vehicle_accel[i:i + 1],
                         memory.belt_state[i], memory.ydot[i], memory.diag[i], memory.M[i],
                         memory.damping[i], memory.diag_jac[i])


@kernel
def no_end_evaluation():
    """An :class:`EndEvaluation` that keeps nothing (whole trials: one call per phase)."""
    return EndEvaluation(np.zeros(0, dtype=np.bool_), np.empty(N_STATE), np.empty(1),
                         np.empty(0), np.empty(N_STATE), np.empty(N_DIAG),
                         np.empty((N_COORDS, N_COORDS)), np.empty((N_COORDS, N_COORDS)),
                         np.empty(N_JAC))


@kernel
def _end_evaluation_matches(memory, y, accel, belt_state):
    if not memory.valid[0] or memory.vehicle_accel[0] != accel:
        return False
    for k in range(N_STATE):
        if memory.y[k] != y[k]:
            return False
    for k in range(belt_state.shape[0]):
        if memory.belt_state[k] != belt_state[k]:
            return False
    return True


@kernel
def _keep_end_evaluation(memory, y, accel, belt_state):
    for k in range(N_STATE):
        memory.y[k] = y[k]
    memory.vehicle_accel[0] = accel
    for k in range(belt_state.shape[0]):
        memory.belt_state[k] = belt_state[k]
    memory.valid[0] = True


class IntegrationStats(NamedTuple):
    """Outcome of :func:`integrate`: final time (s), last step size (s), ``STATUS_*``, accepted
    and rejected steps, derivative evaluations, states written to the recording."""

    t: float
    h: float
    status: int
    steps: int
    rejected: int
    evaluations: int
    recorded: int


@kernel
def untracked_peaks():
    """A :class:`PeakTracker` that tracks nothing."""
    return PeakTracker(False, 0.0, np.zeros(N_PEAKS), np.zeros(N_PEAKS), np.zeros(N_PEAKS))


@kernel
def no_recording():
    """A :class:`Recording` of capacity 0."""
    return Recording(np.zeros(0), np.zeros((0, N_STATE)), np.zeros((0, N_DIAG)), 1.0)


@kernel
def stimulation_at(t, schedule, out):
    """Ramp schedule of the stimulation at time t into out (6,)."""
    ramp_start = schedule.ramp_start
    ramp_end = schedule.ramp_end
    if t >= ramp_end:
        w = 1.0
    elif t <= ramp_start:
        w = 0.0
    else:
        w = (t - ramp_start) / (ramp_end - ramp_start)
    u_from = schedule.u_from
    u_to = schedule.u_to
    for i in range(out.shape[0]):
        out[i] = u_from[i] + w * (u_to[i] - u_from[i])


@kernel
def vehicle_acceleration_at(t, schedule):
    """Linear interpolation of the uniformly sampled pulse (m/s^2); zero outside it."""
    pulse = schedule.pulse
    x = (t - schedule.pulse_start) / schedule.pulse_dt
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
def _factor(M, damping, jac, muscles, gh, chol):
    """Cholesky factor of the velocity block of (I - gh J) into chol (gh = gamma h, s).

    With the CE lengths and q eliminated, the block is M - gamma h D + sum_i w_i d_i d_i^T, where
    d_i are muscle i's moment arms (right hip, knee, ankle) and w_i couples its SEE stiffness
    k_i and CE rate derivatives.  False if not positive definite (the step is then rejected)."""
    n = M.shape[0]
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
def _update_belt_history(belt_state, diag):
    """Raise each locked belt's largest stretch to its stretch in the accepted state of
    ``diag``: the webbing's history variable, advanced once per accepted step (within a step
    it is constant, as in the history variables of crash FE codes)."""
    n_belts = belt_state.shape[0] // 2
    for b in range(n_belts):
        if belt_state[b] > 0.0 and diag[D_LAP_STRETCH + b] > belt_state[n_belts + b]:
            belt_state[n_belts + b] = diag[D_LAP_STRETCH + b]


@kernel
def _solve_stage(r, gh, M, jac, muscles, chol, rhs_v, kv, k, act_dynamics):
    """k = (I - gh J)^-1 r for the structured J (see :func:`_factor`)."""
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
def _observe(t, y, diag, tracker, model):
    if not tracker.track:
        return
    peaks = tracker.values
    peak_times = tracker.times
    for p in range(N_PEAKS):
        if p == PK_DORSIFLEXION:
            value = y[5] * 180.0 / np.pi
        elif p == PK_TORSO_PITCH:
            value = -y[2] * 180.0 / np.pi
        elif p == PK_KNEE_PANEL:
            value = knee_panel_depth(y, model.scalars, model.surfaces)
        elif p == PK_SEAT_FORCE:
            value = np.hypot(diag[D_SEAT_X], diag[D_SEAT_Y])
        else:
            value = diag[_PEAK_DIAG[p]] - tracker.offsets[p]
        if value > peaks[p]:
            peaks[p] = value
            peak_times[p] = t - tracker.ref_time


class StepWork(NamedTuple):
    """Scratch arrays of one :func:`integrate` call (stage slopes, trial state, linear
    algebra), allocated once per call by :func:`_step_work`."""

    stages: np.ndarray
    slope: np.ndarray
    residual: np.ndarray
    y_new: np.ndarray
    diag: np.ndarray
    M: np.ndarray
    damping: np.ndarray
    jac: np.ndarray
    chol: np.ndarray
    rhs_v: np.ndarray
    kv: np.ndarray
    u: np.ndarray


@kernel
def _step_work():
    return StepWork(np.empty((R34_STAGES, N_STATE)), np.empty(N_STATE), np.empty(N_STATE),
                    np.empty(N_STATE), np.empty(N_DIAG), np.empty((N_COORDS, N_COORDS)),
                    np.empty((N_COORDS, N_COORDS)), np.empty(N_JAC),
                    np.empty((N_COORDS, N_COORDS)), np.empty(N_COORDS), np.empty(N_COORDS),
                    np.empty(N_MUSCLES))


@kernel
def _stage_derivative(y, t, t_step, schedule, model, ws, work):
    """f at a stage (time t) of the step from t_step (no Jacobian) into ``work.slope``; False
    if not finite.  A step switch of the stimulation (``ramp_start == ramp_end``) counts by the
    step's start: steps end on it, and their last stage, at its very time, must still see the
    stimulation before it."""
    if schedule.ramp_start == schedule.ramp_end:
        stimulation_at(t_step, schedule, work.u)
    else:
        stimulation_at(t, schedule, work.u)
    return state_derivative(y, work.u, vehicle_acceleration_at(t, schedule),
                            schedule.belt_state, model, ws, work.slope, work.diag, False,
                            work.M, work.damping, work.jac)


@kernel
def _error_norm(y, y_new, error, h, control):
    """RMS over the state of h error_i / (atol_i + rtol max(|y_i|, |y_new_i|))."""
    acc = 0.0
    for i in range(N_STATE):
        scale = control.atol[i] + control.rtol * max(abs(y[i]), abs(y_new[i]))
        e = h * error[i] / scale
        acc += e * e
    return np.sqrt(acc / N_STATE)


@kernel
def _ros2_attempt(y, t, h, ydot, M, diag_jac, model, schedule, control, ws, work, act_dynamics):
    """One ROS2 step from (t, y) with the factorised (I - gamma h J) in ``work.chol``: the
    new state into ``work.y_new``; returns (error norm, inf if a stage failed; evaluations)."""
    gh = GAMMA * h
    k1 = work.stages[0]
    k2 = work.stages[1]
    y2 = work.y_new
    muscles = model.muscles
    _solve_stage(ydot, gh, M, diag_jac, muscles, work.chol, work.rhs_v, work.kv, k1,
                 act_dynamics)
    for i in range(N_STATE):
        y2[i] = y[i] + h * k1[i]
    if not _stage_derivative(y2, t + h, t, schedule, model, ws, work):
        return np.inf, 1
    r2 = work.residual
    for i in range(N_STATE):
        r2[i] = work.slope[i] - 2.0 * k1[i]
    _solve_stage(r2, gh, M, diag_jac, muscles, work.chol, work.rhs_v, work.kv, k2,
                 act_dynamics)
    for i in range(N_STATE):
        y2[i] = y[i] + h * (1.5 * k1[i] + 0.5 * k2[i])
        r2[i] = 0.5 * (k1[i] + k2[i])
    return _error_norm(y, y2, r2, h, control), 1


@kernel
def _ros34pw2_attempt(y, t, h, ydot, M, diag_jac, model, schedule, control, ws, work,
                      act_dynamics):
    """One ROS34PW2 step (C form, see the module docstring); as :func:`_ros2_attempt`."""
    gh = ROS34PW2_GAMMA * h
    v = work.stages
    stage_y = work.y_new
    r = work.residual
    muscles = model.muscles
    evals = 0
    for s in range(R34_STAGES):
        if s == 0:
            for i in range(N_STATE):
                r[i] = ROS34PW2_GAMMA * ydot[i]
        else:
            for i in range(N_STATE):
                acc = 0.0
                for j in range(s):
                    acc += R34_A[s, j] * v[j, i]
                stage_y[i] = y[i] + h * acc
            evals += 1
            if not _stage_derivative(stage_y, t + R34_C[s] * h, t, schedule, model, ws,
                                     work):
                return np.inf, evals
            for i in range(N_STATE):
                acc = work.slope[i]
                for j in range(s):
                    acc += R34_D[s, j] * v[j, i]
                r[i] = ROS34PW2_GAMMA * acc
        _solve_stage(r, gh, M, diag_jac, muscles, work.chol, work.rhs_v, work.kv, v[s],
                     act_dynamics)
    for i in range(N_STATE):
        new = 0.0
        error = 0.0
        for s in range(R34_STAGES):
            new += R34_M[s] * v[s, i]
            error += R34_E[s] * v[s, i]
        stage_y[i] = y[i] + h * new
        r[i] = error
    return _error_norm(y, stage_y, r, h, control), evals


@kernel
def _step_ratio(err, third_order):
    """Next step over this one for an error norm err: 0.9 err^(-1/(p+1)), p the order of the
    error estimate (2 for ROS34PW2, 1 for ROS2)."""
    if third_order:
        return 0.9 / np.cbrt(err)
    return 0.9 / np.sqrt(err)


@kernel
def integrate(y, t0, t_end, h0, model, schedule, control, tracker, recording, diag_out,
              memory):
    """Integrate y (30,, in place) from t0 to t_end (s) with first step h0 (s).

    ``model`` is the :class:`~brake_env.simulator.derivative.CompiledModel`, ``schedule`` a
    :class:`Schedule`, ``control`` a :class:`StepControl`; ``tracker`` (:class:`PeakTracker`)
    and ``recording`` (:class:`Recording`) are updated in place; ``diag_out`` (N_DIAG,) receives
    the diagnostics of the final state; ``memory`` (:class:`EndEvaluation`, or
    :func:`no_end_evaluation`) supplies the first evaluation if the previous call ended at this
    call's start, and keeps this call's last one.  Returns :class:`IntegrationStats`.
    """
    ws = make_workspace()
    work = _step_work()
    mconst = model.muscle_const
    act_dynamics = mconst[CONST_ACT_DYNAMICS] != 0.0
    third_order = control.method == METHOD_ROS34PW2
    gamma = ROS34PW2_GAMMA if third_order else GAMMA
    # The top-of-step evaluation works in the memory's buffers, so the last one is kept as is.
    ydot = memory.ydot
    diag = memory.diag
    M = memory.M
    damping = memory.damping
    diag_jac = memory.diag_jac
    remember = memory.valid.shape[0] > 0
    reuse = remember and act_dynamics and _end_evaluation_matches(
        memory, y, vehicle_acceleration_at(t0, schedule), schedule.belt_state)
    if remember:
        memory.valid[0] = False
    u = np.empty(N_MUSCLES)
    max_step = control.max_step
    min_step = control.min_step
    belt_state = schedule.belt_state
    t = t0
    h = min(h0, max_step)
    status = STATUS_OK
    steps = 0
    rejected = 0
    evals = 0
    n_rec = 0
    next_rec = t0
    capacity = recording.time.shape[0]
    while True:
        stimulation_at(t, schedule, u)
        accel = vehicle_acceleration_at(t, schedule)
        if reuse:
            reuse = False
            # Finite: the rest of the evaluation was checked when it was made, and callers
            # pass finite stimulations (the environments refuse others).
            for i in range(N_MUSCLES):
                _, rate, drate = activation_terms(u, y, i, mconst)
                ydot[IACT + i] = rate
                diag_jac[JAC_DACT + i] = drate
        else:
            evals += 1
            if not state_derivative(y, u, accel, belt_state, model, ws, ydot, diag, True, M,
                                    damping, diag_jac):
                status = STATUS_NONFINITE
                break
        if remember and t >= t_end:
            # The key before the belt history below moves: the state this evaluation saw.
            _keep_end_evaluation(memory, y, accel, belt_state)
        _observe(t, y, diag, tracker, model)
        _update_belt_history(belt_state, diag)
        # Record the first accepted state at or after each point of the grid t0 + k min_dt, so
        # that a call of length T gives T / min_dt samples whatever the step sizes.
        if n_rec < capacity and (t >= next_rec - recording.min_dt * CORNER_TOLERANCE
                                 or t >= t_end):
            recording.time[n_rec] = t
            recording.state[n_rec] = y
            recording.diagnostics[n_rec] = diag
            n_rec += 1
            next_rec = t0 + (np.floor((t - t0) / recording.min_dt + CORNER_TOLERANCE) + 1.0) \
                * recording.min_dt
        if t >= t_end:
            break
        if steps >= control.max_steps:
            status = STATUS_MAX_STEPS
            break
        while True:
            h = min(h, max_step)
            # Land exactly on the ramp's corners and on t_end: the schedule is not smooth there.
            for corner in (schedule.ramp_start, schedule.ramp_end, t_end):
                if t < corner < t + h * (1.0 + CORNER_TOLERANCE):
                    h = corner - t
            t_new = t + h
            if not _factor(M, damping, diag_jac, model.muscles, gamma * h, work.chol):
                rejected += 1
                h *= 0.25
                if h < min_step:
                    status = STATUS_STEP_UNDERFLOW
                    break
                continue
            if third_order:
                err, n_evals = _ros34pw2_attempt(y, t, h, ydot, M, diag_jac, model, schedule,
                                                 control, ws, work, act_dynamics)
            else:
                err, n_evals = _ros2_attempt(y, t, h, ydot, M, diag_jac, model, schedule,
                                             control, ws, work, act_dynamics)
            evals += n_evals
            if err <= 1.0:
                t = t_new if t_new < t_end else t_end
                for i in range(N_STATE):
                    y[i] = work.y_new[i]
                steps += 1
                factor = 5.0 if err < 1e-4 else min(5.0, _step_ratio(err, third_order))
                h = h * max(factor, 0.2)
                break
            rejected += 1
            h = h * (0.25 if not np.isfinite(err) else max(0.2, _step_ratio(err, third_order)))
            if h < min_step:
                status = STATUS_STEP_UNDERFLOW
                break
        if status != STATUS_OK:
            break
    for i in range(N_DIAG):
        diag_out[i] = diag[i]
    return IntegrationStats(t, h, status, steps, rejected, evals, n_rec)


__all__ = [
    "FORCE_PEAKS", "METHOD_ROS2", "METHOD_ROS34PW2", "N_PEAKS", "PEAK_NAMES",
    "STATUS_MESSAGES", "STATUS_OK",
    "EndEvaluation", "IntegrationStats", "PeakTracker", "Recording", "Schedule", "StepControl",
    "allocate_end_evaluations", "end_evaluation_row", "integrate", "no_end_evaluation",
    "no_recording", "untracked_peaks",
]
