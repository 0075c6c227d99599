"""The state derivative: the one implementation of the model's dynamics that every trial, batch
and environment integrates (SPEC section 9).

State ``y`` (30,): ``q`` (9) generalized coordinates (m, rad), ``q_dot`` (9), CE lengths (6, m)
and activations (6) of the right-leg muscles.  Inputs: stimulation ``u`` (6, in [0, 1]), vehicle
acceleration (m/s^2, x forward, negative when braking/crashing) and the belts' rest lengths (m;
<= 0 while the retractors are unlocked).

Besides ``y_dot``, :func:`state_derivative` fills a diagnostics vector (``D_*`` indices: contact,
belt and muscle forces, the four crash outputs, pre-impact variables) and, when asked, the pieces
of the Jacobian the linearly implicit integrator uses: the generalized damping matrix
``dQ/dq_dot`` of contacts and joints (9, 9), the mass matrix, and the diagonal d(y_dot)/dy of the
CE lengths and activations.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from brake_env._jit import inline_kernel, kernel
from brake_env.model.body import (
    N_COORDS,
    N_SEGMENTS,
    SEG_CX,
    SEG_CY,
    SEG_MASS,
    cholesky_solve,
    com_jacobian,
    kinematics,
    mass_matrix_and_bias,
    segment_table,
)
from brake_env.model.cabin import (
    KNEE_BOLSTER,
    SEAT_BACK,
    SEAT_PAN,
    SURF_NX,
    SURF_NY,
    SURF_TX,
    SURF_TY,
    TOEPAN,
    surface_table,
)
from brake_env.model.contacts import (
    EL_GROUP,
    EL_LX,
    EL_LY,
    EL_SEG,
    EL_SURFACES,
    FOOT_LAW_ELEMENT,
    GROUP_LEFT_FOOT,
    GROUP_OTHER,
    GROUP_RESTRAINT,
    GROUP_RIGHT_FOOT,
    GROUP_RIGHT_REARFOOT,
    SEG_FOOT_R,
    SEG_HAT,
    SEG_THIGH_L,
    SEG_THIGH_R,
    belt_force,
    element_table,
    pedal_contact,
    surface_contact,
    surface_depth,
    toepan_heel_distance,
)
from brake_env.model.muscles import (
    CONST_ACT_DYNAMICS,
    CONST_U_MIN,
    MUS_D_ANKLE,
    MUS_D_HIP,
    MUS_D_KNEE,
    activation_rate,
    muscle_state,
    muscle_table,
    musculotendon_length,
)
from brake_env.model.passive import passive_moments, passive_table
from brake_env.params import ModelParams

N_MUSCLES = 6
IQ = 0
IQD = 9
ILCE = 18
IACT = 24
N_STATE = 30

JAC_DCE = 0
JAC_DACT = 6
JAC_KSEE = 12
JAC_DCE_DMT = 18
N_JAC = 24

SC_GRAVITY = 0
SC_FRICTION = 1
SC_V0 = 2
SC_VSMOOTH = 3
SC_BELT_FREF = 4
SC_HEEL_X = 5
SC_PLANTAR_Y = 6
SC_BIGHT_Y = 7
SC_HAT_MASS = 8
SC_TT_STIFFNESS = 9
SC_TT_DAMPING = 10
SC_TT_OFFSET = 11
SC_TT_START = 12
SC_TT_END = 13
SC_TT_STOP_DEPTH = 14
SC_TT_STOP_STIFFNESS = 15
SC_KNEE_REACH = 16
SC_TOE_X = 17
SC_PEDAL_X = 18
SC_PEDAL_Y = 19
SC_PEDAL_SCALE = 20
"""Forefoot elements' laws the pedal pad acts as (0: no pad, the toepan is the pedal)."""
SC_COUNT = 21

BELT_LAP = 0
BELT_SHOULDER = 1
BELT_AX = 0
BELT_AY = 1
BELT_PX = 2
BELT_PY = 3
BELT_STRAIN = 4
BELT_STIFFNESS = 5
BELT_DAMPING_RATIO = 6
BELT_UNLOADING_RATIO = 7
BELT_LOAD_LIMIT = 8
BELT_DAMPING_ONSET = 9
BELT_COLUMNS = 10
"""Belt table: anchor (vehicle frame), body point (HAT frame), elongation at the reference
force, stiffness override (0: from the elongation), damping ratio, unloading-stiffness
ratio, load limit (N, 0 = none) and the spring tension over which the damping phases in (N),
one row per belt."""

D_PEDAL_X = 0
D_PEDAL_Y = 1
D_REAR_X = 2
D_REAR_Y = 3
D_F_AT = 4
D_SHANK_UX = 5
D_SHANK_UY = 6
D_JOINT_X = 7
D_JOINT_Y = 8
D_BF = 9
D_F_RF = 10
D_F_CF = 11
D_F_AJ = 12
D_HD = 13
D_HAT_HEIGHT = 14
D_LAP = 15
D_SHOULDER = 16
D_EXT_X = 17
D_EXT_Y = 18
D_ACCEL = 19
D_SEAT_X = 20
D_SEAT_Y = 21
D_MUSCLE = 22
D_ACTIVATION = 28
D_TRUNK_THIGH = 34
D_PENETRATION = 35
D_TRUNK_PENETRATION = 36
D_HIP_X = 37
D_CHEST_X = 38
D_LAP_STRETCH = 39
D_SHOULDER_STRETCH = 40
D_SEAT_PENETRATION = 41
D_FOOT_PENETRATION = 42
D_PEDAL_MOMENT = 43
N_DIAG = 44

DIAG_NAMES = (
    "pedal_force_x", "pedal_force_y", "rearfoot_force_x", "rearfoot_force_y", "F_AT",
    "shank_axis_x", "shank_axis_y", "ankle_joint_force_x", "ankle_joint_force_y", "pedal_force",
    "F_RF", "F_CF", "F_AJ", "heel_distance", "hat_com_height", "lap_belt_force",
    "shoulder_belt_force", "external_force_x", "external_force_y", "vehicle_acceleration",
    "seat_force_x", "seat_force_y",
    "force_glutei", "force_hamstrings", "force_rectus_femoris", "force_vasti",
    "force_gastrocnemius", "force_soleus",
    "activation_glutei", "activation_hamstrings", "activation_rectus_femoris",
    "activation_vasti", "activation_gastrocnemius", "activation_soleus",
    "trunk_thigh_force", "max_penetration", "trunk_thigh_penetration", "hip_x", "chest_x",
    "lap_belt_stretch", "shoulder_belt_stretch", "seat_penetration", "foot_penetration",
    "pedal_moment",
)
"""Names (and units by convention: N, m, m/s^2) of the diagnostics vector.  ``max_penetration``
is the deepest penetration (m) of any contact element into a cabin surface it touches,
``chest_x`` the x of the shoulder belt's body point (m), ``*_belt_stretch`` the belt's
length beyond its rest length (m, negative while slack, 0 while unlocked),
``seat_penetration`` the deepest penetration (m) of a seat element (thigh or back),
``foot_penetration`` that of a foot element (either foot), ``pedal_moment`` the moment (N m,
counter-clockwise positive: dorsiflexing) of the pedal force about the right ankle."""


class CompiledModel(NamedTuple):
    """The parameter record as the arrays the compiled kernels read."""

    segments: np.ndarray
    muscles: np.ndarray
    muscle_const: np.ndarray
    passive: np.ndarray
    elements: np.ndarray
    surfaces: np.ndarray
    scalars: np.ndarray
    belts: np.ndarray
    trunk_points: np.ndarray


def compile_model(params: ModelParams) -> CompiledModel:
    """Turn a :class:`~brake_env.params.ModelParams` into the arrays of the compiled model."""
    muscles, const = muscle_table(params)
    b, c, belts = params.body, params.contacts, params.belts
    sc = np.zeros(SC_COUNT)
    sc[SC_GRAVITY] = b.gravity
    sc[SC_FRICTION] = c.friction
    sc[SC_V0] = c.friction_velocity
    sc[SC_VSMOOTH] = c.velocity_smoothing
    sc[SC_BELT_FREF] = belts.reference_force
    sc[SC_HEEL_X] = b.heel_x
    sc[SC_PLANTAR_Y] = b.plantar_y
    sc[SC_BIGHT_Y] = params.cabin.seat_bight[1]
    sc[SC_HAT_MASS] = b.hat.mass
    sc[SC_TT_STIFFNESS] = c.trunk_thigh_stiffness
    sc[SC_TT_DAMPING] = c.trunk_thigh_damping
    sc[SC_TT_OFFSET] = c.trunk_thigh_offset
    sc[SC_TT_START], sc[SC_TT_END] = c.trunk_thigh_range
    sc[SC_TT_STOP_DEPTH] = c.trunk_thigh_stop_depth
    sc[SC_TT_STOP_STIFFNESS] = c.trunk_thigh_stop_stiffness
    sc[SC_KNEE_REACH] = b.thigh.length + c.knee_point_offset
    sc[SC_TOE_X] = b.toe_x
    if c.pedal_pad:
        sc[SC_PEDAL_X], sc[SC_PEDAL_Y] = params.cabin.pedal_point
        start, end, count = c.foot_regions[-1]
        spacing = (end - start) * (b.toe_x - b.heel_x) / count
        sc[SC_PEDAL_SCALE] = params.cabin.pedal_pad_length / spacing
    belt_table = np.zeros((2, BELT_COLUMNS))
    belt_table[BELT_LAP] = (*belts.lap_anchor, *belts.lap_point, belts.lap_strain_at_reference,
                            belts.lap_stiffness, belts.damping_ratio, belts.unloading_ratio,
                            0.0, belts.damping_onset_force)
    belt_table[BELT_SHOULDER] = (*belts.shoulder_anchor, *belts.shoulder_point,
                                 belts.shoulder_strain_at_reference, belts.shoulder_stiffness,
                                 belts.damping_ratio, belts.unloading_ratio,
                                 belts.shoulder_load_limit, belts.damping_onset_force)
    trunk = np.array(c.trunk_points, dtype=np.float64).reshape(-1, 2)
    if c.trunk_thigh_stiffness == 0.0 and c.trunk_thigh_damping == 0.0:
        trunk = np.zeros((0, 2))
    return CompiledModel(segment_table(params), muscles, const, passive_table(params),
                         element_table(params), surface_table(params), sc, belt_table, trunk)


class Workspace(NamedTuple):
    phi: np.ndarray
    omega: np.ndarray
    origin: np.ndarray
    origin_vel: np.ndarray
    j_origin: np.ndarray
    j_phi: np.ndarray
    bias_origin: np.ndarray
    seg_force: np.ndarray
    seg_damping: np.ndarray
    Q: np.ndarray
    chol: np.ndarray
    jc: np.ndarray
    cos_phi: np.ndarray
    sin_phi: np.ndarray
    sj: np.ndarray


@kernel
def make_workspace():
    """Scratch arrays of one derivative evaluation (one per thread)."""
    return (np.empty(N_SEGMENTS), np.empty(N_SEGMENTS), np.empty((N_SEGMENTS, 2)),
            np.empty((N_SEGMENTS, 2)), np.empty((N_SEGMENTS, 2, N_COORDS)),
            np.empty((N_SEGMENTS, N_COORDS)), np.empty((N_SEGMENTS, 2)),
            np.empty((N_SEGMENTS, 3)), np.empty((N_SEGMENTS, 3, 3)), np.empty(N_COORDS),
            np.empty((N_COORDS, N_COORDS)), np.empty((2, N_COORDS)), np.empty(N_SEGMENTS),
            np.empty(N_SEGMENTS), np.empty((3, N_COORDS)))


@inline_kernel
def activation_terms(u, y, i, mconst):
    """Muscle i's activation a, da/dt (1/s) and d(da/dt)/da at state y and stimulation u (6,):
    the only place where u enters the derivative.  Without activation dynamics a is the
    stimulation itself (clipped to [u_min, 1]) and both rates are zero."""
    u_min = mconst[CONST_U_MIN]
    ui = min(max(u[i], u_min), 1.0)
    if mconst[CONST_ACT_DYNAMICS] == 0.0:
        return ui, 0.0, 0.0
    a = max(y[IACT + i], u_min)
    rate, drate = activation_rate(ui, a, mconst)
    return a, rate, drate


@kernel
def state_derivative(y, u, vehicle_accel, belt_state, model, ws, ydot, diag, want_jac, M, damping,
                     diag_jac):
    """Evaluate y_dot (30,) and diagnostics (N_DIAG,) at state y.

    Parameters
    ----------
    y : (30,) state; u : (6,) stimulation; vehicle_accel : m/s^2; belt_state : (4,) lap and
    shoulder rest lengths (m, <= 0 = unlocked), then their largest stretch so far (m);
    model : CompiledModel; ws : Workspace.
    want_jac : also fill ``damping`` (9, 9) = dQ/dq_dot (symmetric, negative semi-definite) and
    ``diag_jac`` (N_JAC,): d(dL_CE/dt)/dL_CE, d(da/dt)/da, SEE stiffness dF/dL_SEE (N/m) and
    d(dL_CE/dt)/dL_mt per muscle (``JAC_*`` offsets).  ``M`` (9, 9) always receives the mass
    matrix.

    Returns
    -------
    bool: False if the mass matrix is not positive definite or anything is non-finite.
    """
    segments = model.segments
    muscles = model.muscles
    mconst = model.muscle_const
    passive = model.passive
    elements = model.elements
    surfaces = model.surfaces
    sc = model.scalars
    (phi, omega, origin, origin_vel, j_origin, j_phi, bias_origin, seg_force, seg_damping, Q,
     chol, jc, cos_phi, sin_phi, sj) = ws
    q = y[IQ:IQ + N_COORDS]
    qd = y[IQD:IQD + N_COORDS]
    kinematics(q, qd, segments, phi, omega, origin, origin_vel, j_origin, j_phi, bias_origin)
    for s in range(N_SEGMENTS):
        cos_phi[s] = np.cos(phi[s])
        sin_phi[s] = np.sin(phi[s])
        for k in range(3):
            seg_force[s, k] = 0.0
            if want_jac:
                for m in range(3):
                    seg_damping[s, k, m] = 0.0
    for k in range(N_DIAG):
        diag[k] = 0.0
    friction = sc[SC_FRICTION]
    v0 = sc[SC_V0]
    v_smooth = sc[SC_VSMOOTH]

    n_surfaces = surfaces.shape[0]
    pedal_pad = sc[SC_PEDAL_SCALE] > 0.0
    for e in range(elements.shape[0]):
        s = int(elements[e, EL_SEG])
        lx = elements[e, EL_LX]
        ly = elements[e, EL_LY]
        rx = cos_phi[s] * lx - sin_phi[s] * ly
        ry = sin_phi[s] * lx + cos_phi[s] * ly
        px = origin[s, 0] + rx
        py = origin[s, 1] + ry
        vx = origin_vel[s, 0] - omega[s] * ry
        vy = origin_vel[s, 1] + omega[s] * rx
        mask = int(elements[e, EL_SURFACES])
        group = int(elements[e, EL_GROUP])
        for k in range(n_surfaces):
            if not (mask >> k) & 1:
                continue
            # Most pairs are apart: screening them here skips the inlined contact law.
            if surface_depth(px, py, surfaces, k) <= 0.0:
                continue
            fx, fy, fn, c_n, c_t, depth = surface_contact(px, py, vx, vy, elements, e, surfaces,
                                                          k, friction, v0, v_smooth)
            if group != GROUP_RESTRAINT and depth > diag[D_PENETRATION]:
                diag[D_PENETRATION] = depth
            if group == GROUP_OTHER and depth > diag[D_SEAT_PENETRATION]:
                diag[D_SEAT_PENETRATION] = depth
            if (group == GROUP_RIGHT_FOOT or group == GROUP_RIGHT_REARFOOT
                    or group == GROUP_LEFT_FOOT) and depth > diag[D_FOOT_PENETRATION]:
                diag[D_FOOT_PENETRATION] = depth
            if fn == 0.0:
                continue
            seg_force[s, 0] += fx
            seg_force[s, 1] += fy
            seg_force[s, 2] += rx * fy - ry * fx
            if s == SEG_FOOT_R:
                if k == TOEPAN and not pedal_pad:
                    diag[D_PEDAL_X] += fx
                    diag[D_PEDAL_Y] += fy
                    diag[D_PEDAL_MOMENT] += rx * fy - ry * fx
                if group == GROUP_RIGHT_REARFOOT:
                    diag[D_REAR_X] += fx
                    diag[D_REAR_Y] += fy
            if k == SEAT_PAN or k == SEAT_BACK:
                diag[D_SEAT_X] += fx
                diag[D_SEAT_Y] += fy
            if want_jac:
                _add_point_damping(seg_damping, s, rx, ry, surfaces, k, c_n, c_t)

    if pedal_pad:
        _pedal_pad(elements, sc, cos_phi, sin_phi, origin, origin_vel, omega, seg_force,
                   seg_damping, want_jac, friction, v0, v_smooth, diag)

    foot_force_x = seg_force[SEG_FOOT_R, 0]
    foot_force_y = seg_force[SEG_FOOT_R, 1]
    contact_x = 0.0
    contact_y = 0.0
    for s in range(N_SEGMENTS):
        contact_x += seg_force[s, 0]
        contact_y += seg_force[s, 1]

    c0 = cos_phi[SEG_HAT]
    s0 = sin_phi[SEG_HAT]
    belts = model.belts
    for b in range(belts.shape[0]):
        lx = belts[b, BELT_PX]
        ly = belts[b, BELT_PY]
        rx = c0 * lx - s0 * ly
        ry = s0 * lx + c0 * ly
        rest = belt_state[b]
        stiffness = 0.0
        belt_damping = 0.0
        if rest > 0.0:
            stiffness = belts[b, BELT_STIFFNESS]
            if stiffness == 0.0:
                stiffness = sc[SC_BELT_FREF] / (belts[b, BELT_STRAIN] * rest)
            belt_damping = (2.0 * belts[b, BELT_DAMPING_RATIO]
                            * np.sqrt(stiffness * sc[SC_HAT_MASS]))
        fx, fy, tension, stretch = belt_force(
            origin[SEG_HAT, 0] + rx, origin[SEG_HAT, 1] + ry,
            origin_vel[SEG_HAT, 0] - omega[SEG_HAT] * ry,
            origin_vel[SEG_HAT, 1] + omega[SEG_HAT] * rx, belts[b, BELT_AX], belts[b, BELT_AY],
            rest, belt_state[belts.shape[0] + b], stiffness, belts[b, BELT_UNLOADING_RATIO],
            belt_damping, belts[b, BELT_DAMPING_ONSET], belts[b, BELT_LOAD_LIMIT])
        diag[D_LAP_STRETCH + b] = stretch
        seg_force[SEG_HAT, 0] += fx
        seg_force[SEG_HAT, 1] += fy
        seg_force[SEG_HAT, 2] += rx * fy - ry * fx
        diag[D_LAP + b] = tension
        contact_x += fx
        contact_y += fy
        if b == BELT_SHOULDER:
            diag[D_CHEST_X] = origin[SEG_HAT, 0] + rx
    diag[D_HIP_X] = origin[SEG_HAT, 0]
    _trunk_thigh_contact(model.trunk_points, sc, cos_phi, sin_phi, origin, origin_vel, omega,
                         seg_force, diag)
    diag[D_EXT_X] = contact_x
    diag[D_EXT_Y] = contact_y

    for k in range(N_COORDS):
        Q[k] = 0.0
    for s in range(N_SEGMENTS):
        for k in range(N_COORDS):
            Q[k] += (j_origin[s, 0, k] * seg_force[s, 0] + j_origin[s, 1, k] * seg_force[s, 1]
                     + j_phi[s, k] * seg_force[s, 2])

    for side in range(2):
        c = 3 + 3 * side
        t_hip, t_knee, t_ankle = passive_moments(q[c], q[c + 1], q[c + 2], qd[c], qd[c + 1],
                                                 qd[c + 2], passive)
        Q[c] += t_hip
        Q[c + 1] += t_knee
        Q[c + 2] += t_ankle

    f_at = 0.0
    for i in range(N_MUSCLES):
        a, rate, drate = activation_terms(u, y, i, mconst)
        ydot[IACT + i] = rate
        length_mt = musculotendon_length(i, q[3], q[4], q[5], muscles, mconst)
        force, ce_rate, dce, k_see, dce_dmt = muscle_state(i, length_mt, y[ILCE + i], a,
                                                           muscles, mconst)
        ydot[ILCE + i] = ce_rate
        Q[3] += muscles[i, MUS_D_HIP] * force
        Q[4] += muscles[i, MUS_D_KNEE] * force
        Q[5] += muscles[i, MUS_D_ANKLE] * force
        diag[D_MUSCLE + i] = force
        diag[D_ACTIVATION + i] = a
        if muscles[i, MUS_D_ANKLE] != 0.0:
            f_at += force
        if want_jac:
            diag_jac[JAC_DCE + i] = dce
            diag_jac[JAC_DACT + i] = drate
            diag_jac[JAC_KSEE + i] = k_see
            diag_jac[JAC_DCE_DMT + i] = dce_dmt

    mass_matrix_and_bias(segments, phi, omega, j_origin, j_phi, bias_origin, sc[SC_GRAVITY],
                         vehicle_accel, M, Q, jc)
    qdd = ydot[IQD:IQD + N_COORDS]
    if not cholesky_solve(M, Q, chol, qdd):
        return False
    for k in range(N_COORDS):
        ydot[IQ + k] = qd[k]

    if want_jac:
        _assemble_damping(seg_damping, j_origin, j_phi, passive[0], sj, damping)

    _crash_outputs(segments, phi, omega, origin, j_origin, j_phi, bias_origin, jc, qdd,
                   foot_force_x, foot_force_y, f_at, vehicle_accel, sc, diag)
    diag[D_HD] = toepan_heel_distance(*_heel_point(phi, origin, sc), surfaces)
    hat = segments[SEG_HAT]
    diag[D_HAT_HEIGHT] = (origin[SEG_HAT, 1] + sin_phi[SEG_HAT] * hat[SEG_CX]
                          + cos_phi[SEG_HAT] * hat[SEG_CY] - sc[SC_BIGHT_Y])
    diag[D_ACCEL] = vehicle_accel

    for k in range(N_STATE):
        if not np.isfinite(ydot[k]):
            return False
    return True


@kernel
def knee_panel_depth(y, sc, surfaces):
    """Depth (m) of the front of the deeper knee beyond the knee bolster's line (the lower
    instrument panel, ``cabin.knee_bolster``; negative: in front of it) in state y, whether the
    bolster contact is on or not: the publication's cabin has no panel, so with the contact off
    this says where a knee would have passed through one.  The knee front lies
    ``contacts.knee_point_offset`` beyond the knee joint on the thigh axis, and each thigh
    hangs from the hip at its absolute angle q2 + q_hip (SPEC section 0).  A crash peak only,
    from the state: the state derivative does not need it."""
    reach = sc[SC_KNEE_REACH]
    deepest = -np.inf
    for hip in (3, 6):
        phi = y[2] + y[hip]
        depth = surface_depth(y[0] + reach * np.sin(phi), y[1] - reach * np.cos(phi), surfaces,
                              KNEE_BOLSTER)
        deepest = max(deepest, depth)
    return deepest


TRUNK_STOP_WIDTH = 0.02
"""Penetration beyond the trunk-thigh stop depth (m) over which the stop stiffness doubles."""


@kernel
def _trunk_thigh_contact(points, sc, cos_phi, sin_phi, origin, origin_vel, omega, seg_force,
                         diag):
    """Trunk-thigh contact: anterior HAT points against the upper (anterior) surface of each
    thigh, F = max(0, k p + c p_dot) (+ a stiffer abdomen beyond the stop depth), equal and
    opposite on HAT and thigh.  Adds the total normal force and the deepest penetration (m) to
    the diagnostics."""
    if points.shape[0] == 0:
        return
    k = sc[SC_TT_STIFFNESS]
    c = sc[SC_TT_DAMPING]
    offset = sc[SC_TT_OFFSET]
    s_start = sc[SC_TT_START]
    s_end = sc[SC_TT_END]
    stop = sc[SC_TT_STOP_DEPTH]
    k_stop = sc[SC_TT_STOP_STIFFNESS]
    ch = cos_phi[SEG_HAT]
    sh = sin_phi[SEG_HAT]
    for j in range(points.shape[0]):
        rx = ch * points[j, 0] - sh * points[j, 1]
        ry = sh * points[j, 0] + ch * points[j, 1]
        px = origin[SEG_HAT, 0] + rx
        py = origin[SEG_HAT, 1] + ry
        vx = origin_vel[SEG_HAT, 0] - omega[SEG_HAT] * ry
        vy = origin_vel[SEG_HAT, 1] + omega[SEG_HAT] * rx
        for t in (SEG_THIGH_R, SEG_THIGH_L):
            # Thigh frame: +x anterior (the contact normal), +y from the knee toward the hip.
            nx = cos_phi[t]
            ny = sin_phi[t]
            dx = px - origin[t, 0]
            dy = py - origin[t, 1]
            along = -(-ny * dx + nx * dy)
            p = offset - (nx * dx + ny * dy)
            # Beyond 3 offsets the point is behind the thigh, not on it.
            if p <= 0.0 or p > 3.0 * offset or along < s_start or along > s_end:
                continue
            qvx = origin_vel[t, 0] - omega[t] * dy
            qvy = origin_vel[t, 1] + omega[t] * dx
            p_dot = -((vx - qvx) * nx + (vy - qvy) * ny)
            force = k * p + c * p_dot
            if p > stop:
                # The compressed abdomen stiffens progressively toward bone-on-bone contact.
                excess = p - stop
                force += k_stop * excess * (1.0 + (excess / TRUNK_STOP_WIDTH) ** 2)
            if force <= 0.0:
                continue
            fx = force * nx
            fy = force * ny
            seg_force[SEG_HAT, 0] += fx
            seg_force[SEG_HAT, 1] += fy
            seg_force[SEG_HAT, 2] += rx * fy - ry * fx
            seg_force[t, 0] -= fx
            seg_force[t, 1] -= fy
            seg_force[t, 2] -= dx * fy - dy * fx
            diag[D_TRUNK_THIGH] += force
            if p > diag[D_TRUNK_PENETRATION]:
                diag[D_TRUNK_PENETRATION] = p


@kernel
def _heel_point(phi, origin, sc):
    c = np.cos(phi[SEG_FOOT_R])
    s = np.sin(phi[SEG_FOOT_R])
    hx = sc[SC_HEEL_X]
    hy = sc[SC_PLANTAR_Y]
    return origin[SEG_FOOT_R, 0] + c * hx - s * hy, origin[SEG_FOOT_R, 1] + s * hx + c * hy


@kernel
def _crash_outputs(segments, phi, omega, origin, j_origin, j_phi, bias_origin, jc, qdd,
                   foot_force_x, foot_force_y, f_at, vehicle_accel, sc, diag):
    """F_RF, F_AT, F_CF, F_AJ and the pedal force (SPEC section 7) into diag."""
    kx = origin[SEG_FOOT_R - 1, 0] - origin[SEG_FOOT_R, 0]
    ky = origin[SEG_FOOT_R - 1, 1] - origin[SEG_FOOT_R, 1]
    norm = np.sqrt(kx * kx + ky * ky)
    ux = kx / norm
    uy = ky / norm
    diag[D_SHANK_UX] = ux
    diag[D_SHANK_UY] = uy
    diag[D_F_AT] = f_at
    # Newton's equation of the foot gives the force the shank exerts on it.
    _, _, bx, by = com_jacobian(SEG_FOOT_R, segments, phi, omega, j_origin, j_phi, bias_origin, jc)
    ax = bx
    ay = by
    for k in range(N_COORDS):
        ax += jc[0, k] * qdd[k]
        ay += jc[1, k] * qdd[k]
    m = segments[SEG_FOOT_R, SEG_MASS]
    joint_x = m * ax - foot_force_x + m * vehicle_accel
    joint_y = m * ay - foot_force_y + m * sc[SC_GRAVITY]
    diag[D_JOINT_X] = joint_x
    diag[D_JOINT_Y] = joint_y
    diag[D_BF] = np.sqrt(diag[D_PEDAL_X] ** 2 + diag[D_PEDAL_Y] ** 2)
    rx = diag[D_REAR_X]
    ry = diag[D_REAR_Y]
    diag[D_F_RF] = np.sqrt(rx * rx + ry * ry)
    diag[D_F_CF] = np.sqrt((rx + f_at * ux) ** 2 + (ry + f_at * uy) ** 2)
    # The tendon's pull on the calcaneus is carried by bone-on-bone contact in reality, but only
    # as a moment in the multibody model: add it as compression.
    diag[D_F_AJ] = np.sqrt((joint_x - f_at * ux) ** 2 + (joint_y - f_at * uy) ** 2)


@kernel
def _pedal_pad(elements, sc, cos_phi, sin_phi, origin, origin_vel, omega, seg_force,
               seg_damping, want_jac, friction, v0, v_smooth, diag):
    """The pedal pad's force on the right foot (:func:`brake_env.model.contacts.pedal_contact`)
    into the foot's forces and damping and into the pedal force's diagnostics."""
    f = SEG_FOOT_R
    fx, fy, fn, c_n, c_t, p, rx, ry = pedal_contact(
        origin[f, 0], origin[f, 1], origin_vel[f, 0], origin_vel[f, 1], omega[f], cos_phi[f],
        sin_phi[f], sc[SC_PEDAL_X], sc[SC_PEDAL_Y], sc[SC_HEEL_X], sc[SC_TOE_X],
        sc[SC_PLANTAR_Y], elements, FOOT_LAW_ELEMENT, sc[SC_PEDAL_SCALE], friction, v0,
        v_smooth)
    if p > diag[D_PENETRATION]:
        diag[D_PENETRATION] = p
    if p > diag[D_FOOT_PENETRATION]:
        diag[D_FOOT_PENETRATION] = p
    if fn == 0.0:
        return
    moment = rx * fy - ry * fx
    seg_force[f, 0] += fx
    seg_force[f, 1] += fy
    seg_force[f, 2] += moment
    diag[D_PEDAL_X] += fx
    diag[D_PEDAL_Y] += fy
    diag[D_PEDAL_MOMENT] += moment
    if want_jac:
        _add_damping(seg_damping, f, rx, ry, -sin_phi[f], cos_phi[f], cos_phi[f], sin_phi[f],
                     c_n, c_t)


@inline_kernel
def _add_point_damping(seg_damping, s, rx, ry, surfaces, k, c_n, c_t):
    """:func:`_add_damping` of an element against surface k (its normal and tangent)."""
    _add_damping(seg_damping, s, rx, ry, surfaces[k, SURF_NX], surfaces[k, SURF_NY],
                 surfaces[k, SURF_TX], surfaces[k, SURF_TY], c_n, c_t)


@inline_kernel
def _add_damping(seg_damping, s, rx, ry, nx, ny, tx, ty, c_n, c_t):
    """Add G^T K G of one contact point at (rx, ry) from segment s's origin to the segment's 3x3
    damping block, where K = c_n n n^T + c_t t t^T (sign: the force is -K v) and G maps
    (v_origin, omega) to the point velocity."""
    k00 = c_n * nx * nx + c_t * tx * tx
    k01 = c_n * nx * ny + c_t * tx * ty
    k11 = c_n * ny * ny + c_t * ty * ty
    g0 = -ry
    g1 = rx
    seg_damping[s, 0, 0] += k00
    seg_damping[s, 0, 1] += k01
    seg_damping[s, 1, 1] += k11
    seg_damping[s, 0, 2] += k00 * g0 + k01 * g1
    seg_damping[s, 1, 2] += k01 * g0 + k11 * g1
    seg_damping[s, 2, 2] += g0 * (k00 * g0 + k01 * g1) + g1 * (k01 * g0 + k11 * g1)


@kernel
def _assemble_damping(seg_damping, j_origin, j_phi, joint_damping, sj, damping):
    """damping = -(sum_s S_s^T C_s S_s) - joint damping, with S_s = [J_origin; J_phi] (3, 9)."""
    for a in range(N_COORDS):
        for b in range(N_COORDS):
            damping[a, b] = 0.0
    for s in range(N_SEGMENTS):
        d = seg_damping[s]
        if d[0, 0] == 0.0 and d[1, 1] == 0.0 and d[2, 2] == 0.0:
            continue
        d[1, 0] = d[0, 1]
        d[2, 0] = d[0, 2]
        d[2, 1] = d[1, 2]
        for k in range(N_COORDS):
            sj[0, k] = j_origin[s, 0, k]
            sj[1, k] = j_origin[s, 1, k]
            sj[2, k] = j_phi[s, k]
        for a in range(N_COORDS):
            ca0 = d[0, 0] * sj[0, a] + d[0, 1] * sj[1, a] + d[0, 2] * sj[2, a]
            ca1 = d[1, 0] * sj[0, a] + d[1, 1] * sj[1, a] + d[1, 2] * sj[2, a]
            ca2 = d[2, 0] * sj[0, a] + d[2, 1] * sj[1, a] + d[2, 2] * sj[2, a]
            if ca0 == 0.0 and ca1 == 0.0 and ca2 == 0.0:
                continue
            for b in range(N_COORDS):
                damping[a, b] -= ca0 * sj[0, b] + ca1 * sj[1, b] + ca2 * sj[2, b]
    for k in range(3, N_COORDS):
        damping[k, k] -= joint_damping


def evaluate(y: np.ndarray, u: np.ndarray, params: ModelParams | None = None,
             vehicle_accel: float = 0.0, belt_state: Any = (0.0, 0.0),
             model: CompiledModel | None = None) -> tuple[np.ndarray, np.ndarray, bool]:
    """(y_dot, diagnostics, ok) at one state: a convenience wrapper for tests and inspection.
    ``belt_state``: the rest lengths (2,) (m), optionally followed by the largest stretches (2,)
    (m, default 0: the belts are on their loading line)."""
    model = model or compile_model(params or ModelParams())
    belts = np.zeros(2 * model.belts.shape[0])
    given = np.asarray(belt_state, dtype=np.float64).ravel()
    if given.size not in (model.belts.shape[0], belts.size):
        raise ValueError(f"belt_state must hold {model.belts.shape[0]} rest lengths, optionally "
                         f"followed by as many largest stretches; got {given.size} values")
    belts[:given.size] = given
    ydot = np.zeros(N_STATE)
    diag = np.zeros(N_DIAG)
    ok = state_derivative(np.ascontiguousarray(y, dtype=np.float64),
                          np.ascontiguousarray(u, dtype=np.float64), float(vehicle_accel),
                          belts, model, make_workspace(),
                          ydot, diag, False, np.empty((N_COORDS, N_COORDS)),
                          np.empty((N_COORDS, N_COORDS)), np.empty(N_JAC))
    return ydot, diag, ok
