"""The model's outputs and force mappings against Newton's laws on an independent model.

The references here are the independent kinematics and SPEC contact laws of
``independent_model.py``, SPEC section 1's segment table and Table 1's moment arms, written
out, plus the conservation laws:

- the pre-impact variables (BF, HD, HAT COM height, SPEC section 7) from the impact state;
- the crash outputs F_RF, F_CF, F_AJ and BF (SPEC section 7) from the foot's Newton equation;
- the muscle moments and the contact forces reach the equations of motion as virtual work
  says they must (M q_ddot changes by the generalized forces J^T F and d F);
- the crash pulse gives a free body exactly the momentum m delta-v, through the production
  integrator and the trial protocol (sign, units, resampling, timing);
- the HAT-thigh contact is an action-reaction pair: with everything else off it conserves the
  body's momentum and, without its damping, its mechanical energy;
- the acceptance flags are SPEC section 7's limits.

The code under test supplies only the state, its q_ddot and the Achilles tendon force (the
dynamics are checked against sympy in ``test_body_symbolic.py``, F_AT against the SEE law in
``test_muscles.py``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from independent_model import (
    BODY_MASS,
    CABIN,
    CONTACTS,
    HEEL,
    SEGMENT_COMS,
    SEGMENT_MASSES,
    TOE,
    element_forces,
    point_velocity,
    segment_frames,
    world,
)
from scipy.integrate import solve_ivp

from brake_env import half_sine_pulse, simulate_trial
from brake_env.model.body import dynamics
from brake_env.model.cabin import SURF_AX, SURF_AY
from brake_env.params import ModelParams
from brake_env.simulator.derivative import (
    BELT_AX,
    D_BF,
    D_F_AJ,
    D_F_AT,
    D_F_CF,
    D_F_RF,
    D_HAT_HEIGHT,
    D_HD,
    D_MUSCLE,
    D_TRUNK_THIGH,
    N_DIAG,
    SC_PEDAL_X,
    SC_PEDAL_Y,
    compile_model,
    evaluate,
)
from brake_env.simulator.protocol import belt_rest_lengths

STIMULATION = np.array([0.2, 0.1, 0.1, 0.6, 0.3, 0.3])
GRAVITY = 9.81
RIGHT_FOOT = 3
RIGHT_SHANK = 2
FOOT_MASS = SEGMENT_MASSES[RIGHT_FOOT]
FOOT_COM = SEGMENT_COMS[RIGHT_FOOT]
REARFOOT_END = HEEL[0] + 0.3 * (TOE[0] - HEEL[0])
"""The rearfoot elements lie on the posterior 30 % of the heel-to-toe line (SPEC section 4)."""
_GYRATION = ((0.496, 0.28), (0.323, 0.245), (0.302, 0.246), (0.475, 0.152))
INERTIAS = tuple(m * (rho * length * 1.75) ** 2 for m, (rho, length)
                 in zip(SEGMENT_MASSES, _GYRATION + _GYRATION[1:], strict=True))
"""m (rho L)^2 about each COM (kg m^2), with Winter's radii of gyration rho and the lengths as
fractions of H (SPEC section 1): HAT, right leg, left leg."""
MOMENT_ARMS = {   # Table 1 (m): glutei, hamstrings, rectus femoris, vasti, gastrocnemius, soleus
    "hip": (-0.062, -0.072, 0.034, 0.0, 0.0, 0.0),
    "knee": (0.0, -0.034, 0.050, 0.042, -0.020, 0.0),
    "ankle": (0.0, 0.0, 0.0, 0.0, -0.053, -0.053),
}

PEDAL_SURFACE = "pedal" if CONTACTS.pedal_pad else "toepan"
"""Where the pedal force comes from in the independent model (issue 24's pad, or v0's toepan)."""


def far_cabin(model):
    """The compiled model with every cabin surface and the pedal pad 100 m away and the belt
    anchors 1 km away: no contact with the vehicle, no belt force."""
    surfaces = model.surfaces.copy()
    surfaces[:, SURF_AX] -= 100.0
    surfaces[:, SURF_AY] -= 50.0
    scalars = model.scalars.copy()
    scalars[SC_PEDAL_X] -= 100.0
    scalars[SC_PEDAL_Y] -= 50.0
    belts = model.belts.copy()
    belts[:, BELT_AX] += 1000.0
    return model._replace(surfaces=surfaces, belts=belts, scalars=scalars)


def momentum(y):
    """Linear momentum (kg m/s, vehicle frame) of the seven segments."""
    q, qd = y[:9], y[9:18]
    return sum(m * point_velocity(q, qd, k, *com)
               for k, (m, com) in enumerate(zip(SEGMENT_MASSES, SEGMENT_COMS, strict=True)))


def mechanical_energy(y):
    """Kinetic (translation + rotation) plus gravitational energy (J)."""
    q, qd = y[:9], y[9:18]
    h = 1e-7
    omega = (segment_frames(q + h * qd)[0] - segment_frames(q - h * qd)[0]) / (2 * h)
    energy = 0.0
    for k, (m, com) in enumerate(zip(SEGMENT_MASSES, SEGMENT_COMS, strict=True)):
        v = point_velocity(q, qd, k, *com)
        energy += 0.5 * m * (v @ v) + 0.5 * INERTIAS[k] * omega[k] ** 2
        energy += m * GRAVITY * world(q, k, *com)[1]
    return energy


@pytest.fixture(scope="module")
def crash_trial():
    return simulate_trial(STIMULATION, record=True)


def test_pre_impact_variables_from_the_impact_state(crash_trial):
    """HD: horizontal distance from the right heel point to the toepan's line; HAT COM height
    above the seat bight; BF: magnitude of the pedal's force on the right foot (the pad's with
    ``contacts.pedal_pad``, else the toepan's)."""
    y = crash_trial.impact_state
    q = y[:9]
    heel = world(q, RIGHT_FOOT, *HEEL)
    toepan = math.radians(CABIN.toepan_angle_deg)
    heel_distance = heel[1] / math.tan(toepan) - heel[0]
    hat_com_height = world(q, 0, *SEGMENT_COMS[0])[1] - CABIN.seat_bight[1]
    pedal = sum(f for seg, _, _, _, name, _, f in element_forces(y)
                if seg == RIGHT_FOOT and name == PEDAL_SURFACE)
    pre = crash_trial.pre_impact
    assert pre["heel_distance"] == pytest.approx(heel_distance, abs=1e-12)
    assert pre["hat_com_height"] == pytest.approx(hat_com_height, abs=1e-12)
    assert pre["pedal_force"] == pytest.approx(np.hypot(*pedal), rel=1e-6)
    assert pre["pedal_force"] > 300.0          # the stimulation brakes: a meaningful check


HEEL_LOADED = np.array([0.58, 0.95, 0.27, 0.35, 0.31, 0.08])
"""A braking posture whose heel meets the floor in the crash (F_RF about 1.6 kN)."""


@pytest.mark.parametrize("stimulation", [STIMULATION, HEEL_LOADED], ids=["ankle", "heel"])
def test_crash_foot_forces_from_the_foots_newton_equation(stimulation):
    """At crash states through the pulse: the shank's force on the foot is m (a_COM + a_vehicle
    x + g y) less the contact forces (the foot's Newton equation in the vehicle frame, a_COM by
    second differences along the trajectory through q, q_dot and the model's q_ddot); F_AJ adds
    the Achilles tendon's compressive pull along the shank axis; F_RF is the rearfoot elements'
    force, F_CF = |F_RF + F_AT|, BF the toepan's."""
    trial = simulate_trial(stimulation, record=True)
    record = trial.record
    i0 = record.impact_index
    model = compile_model(ModelParams())
    belts = belt_rest_lengths(trial.impact_state, model)
    pulse = half_sine_pulse()
    h = 1e-4
    checked = []
    for j in range(i0 + 5, len(record.time), 10):
        y = record.state[j]
        accel = pulse.acceleration_at(record.time[j] - record.time[i0])
        ydot, diag, ok = evaluate(y, stimulation, vehicle_accel=accel, belt_state=belts,
                                  model=model)
        assert ok
        q, qd, qdd = y[:9], y[9:18], ydot[9:18]
        ahead, behind = (world(q + s * qd * h + 0.5 * qdd * h * h, RIGHT_FOOT, *FOOT_COM)
                         for s in (1.0, -1.0))
        com_accel = (ahead - 2.0 * world(q, RIGHT_FOOT, *FOOT_COM) + behind) / h**2
        contact, rearfoot, pedal = np.zeros(2), np.zeros(2), np.zeros(2)
        for seg, lx, _, _, name, _, f in element_forces(y):
            if seg != RIGHT_FOOT:
                continue
            contact += f
            rearfoot += f if lx < REARFOOT_END and name != "pedal" else 0.0
            pedal += f if name == PEDAL_SURFACE else 0.0
        shank_force = FOOT_MASS * (com_accel + np.array([accel, GRAVITY])) - contact
        _, origin = segment_frames(q)
        axis = origin[RIGHT_SHANK] - origin[RIGHT_FOOT]          # ankle -> knee
        achilles = diag[D_F_AT] * axis / np.linalg.norm(axis)
        expected = {D_F_AJ: np.hypot(*(shank_force - achilles)),
                    D_F_RF: np.hypot(*rearfoot), D_F_CF: np.hypot(*(rearfoot + achilles)),
                    D_BF: np.hypot(*pedal)}
        for index, value in expected.items():
            assert diag[index] == pytest.approx(value, rel=1e-5, abs=1e-3), (j, index)
        checked.append((accel, diag[D_F_AJ], diag[D_F_RF], diag[D_F_AT]))
    accel, f_aj, f_rf, f_at = np.array(checked).T
    # the states span the pulse, with the ankle, the Achilles tendon and the rearfoot loaded
    assert len(checked) >= 10 and accel.min() < -200.0
    assert f_aj.max() > 1000.0 and f_at.max() > 100.0
    if stimulation is HEEL_LOADED:
        assert f_rf.max() > 1000.0


def test_muscle_moments_reach_the_equations_of_motion_by_table_1(crash_trial):
    """Slackening every tendon (CE lengths +0.1 m) changes M q_ddot by exactly the muscles'
    generalized forces: sum_i d_ij F_SEE,i on the right hip, knee and ankle, zero elsewhere."""
    y = crash_trial.impact_state.copy()
    model = compile_model(ModelParams())
    ydot, diag, _ = evaluate(y, STIMULATION, model=model)
    slack = y.copy()
    slack[18:24] += 0.1
    ydot_slack, diag_slack, _ = evaluate(slack, STIMULATION, model=model)
    assert np.all(diag_slack[D_MUSCLE:D_MUSCLE + 6] == 0.0)
    tendon = diag[D_MUSCLE:D_MUSCLE + 6]
    assert tendon.max() > 300.0
    mass_matrix, _ = dynamics(y[:9], y[9:18])
    generalized = mass_matrix @ (ydot[9:18] - ydot_slack[9:18])
    expected = np.zeros(9)
    expected[3:6] = [np.dot(MOMENT_ARMS[joint], tendon) for joint in ("hip", "knee", "ankle")]
    assert generalized == pytest.approx(expected, abs=1e-8 * tendon.max())


def test_contact_forces_reach_the_equations_of_motion_through_their_jacobians(crash_trial):
    """Removing the cabin changes M q_ddot by sum_e J_e^T F_e over the contact elements, with
    the forces from the SPEC laws and the point Jacobians J_e by finite differences of the
    independent kinematics (a braking state with random velocities, so that damping and
    friction act too)."""
    y = crash_trial.impact_state.copy()
    y[9:18] += np.random.default_rng(1).uniform(-0.3, 0.3, 9)
    model = compile_model(ModelParams())
    ydot, _, _ = evaluate(y, STIMULATION, model=model)
    ydot_free, _, _ = evaluate(y, STIMULATION, model=far_cabin(model))
    mass_matrix, _ = dynamics(y[:9], y[9:18])
    generalized = mass_matrix @ (ydot[9:18] - ydot_free[9:18])
    q = y[:9]
    h = 1e-7
    expected = np.zeros(9)
    for seg, lx, ly, _, _, _, f in element_forces(y):
        if not f.any():
            continue
        jacobian = np.column_stack([(world(q + h * e, seg, lx, ly) - world(q - h * e, seg, lx, ly))
                                    / (2 * h) for e in np.eye(9)])
        expected += jacobian.T @ f
    scale = np.abs(expected).max()
    assert scale > 500.0
    assert generalized == pytest.approx(expected, abs=1e-6 * scale)


def test_pulse_gives_a_free_body_the_momentum_of_its_delta_v():
    """Far from every surface and belt, through the production braking and crash integration:
    over the crash window the body gains m delta-v rearward of the vehicle (x) and falls under
    gravity alone (y); internal forces (muscles, passive moments, HAT-thigh) cannot change it."""
    from brake_env.simulator.batch import CRASH_ALWAYS, trial_rows
    from brake_env.simulator.trial import trial_setup

    pulse = half_sine_pulse()
    setup = trial_setup(ModelParams(), pulse)
    trials = setup.allocate(1)
    trials.stimulation[0] = STIMULATION
    trial_rows(np.zeros(1, dtype=np.int64), trials, setup.seated, far_cabin(setup.model),
               setup.protocol, CRASH_ALWAYS)
    assert trials.braking_status[0] == 0 and trials.crash_status[0] == 0
    gained = momentum(trials.state[0]) - momentum(trials.impact_state[0])
    window = setup.t_end - setup.protocol.t_impact
    assert pulse.delta_v == pytest.approx(61.5 / 3.6, rel=1e-5)
    assert gained[0] == pytest.approx(BODY_MASS * pulse.delta_v, rel=1e-5)
    assert gained[1] == pytest.approx(-BODY_MASS * GRAVITY * window, rel=1e-5)


def test_hat_thigh_contact_conserves_momentum_and_energy():
    """The HAT pitched 38 deg forward onto the thighs at 4 rad/s, away from the cabin, with the
    muscles, the passive joint moments and the contact's damping off: the HAT-thigh contact
    engages, the momentum changes by gravity alone and the mechanical energy is the same before
    and after (it acts on both bodies, equal and opposite, and stores energy only while on)."""
    params = ModelParams().replace(
        passive={"elastic": False, "joint_damping": 0.0}, muscles={"max_force": (1e-9,) * 6},
        contacts={"trunk_thigh_damping": 0.0})
    from brake_env.simulator.seated import initial_state

    y0 = initial_state(ModelParams())
    y0[9:18] = 0.0
    pitch = math.radians(38.0)
    y0[2] -= pitch
    y0[[3, 6]] += pitch
    y0[[11, 12, 15]] = -4.0, 4.0, 4.0
    model = far_cabin(compile_model(params))
    u = np.full(6, 0.005)
    largest = [0.0]

    def rhs(_, y):
        ydot, diag, _ = evaluate(y, u, model=model)
        largest[0] = max(largest[0], diag[D_TRUNK_THIGH])
        return ydot

    end = 0.3
    sol = solve_ivp(rhs, (0.0, end), y0, method="DOP853", rtol=1e-10, atol=1e-10)
    assert sol.success
    y1 = sol.y[:, -1]
    assert largest[0] > 100.0
    change = momentum(y1) - momentum(y0)
    assert change[0] == pytest.approx(0.0, abs=1e-6)
    assert change[1] == pytest.approx(-BODY_MASS * GRAVITY * end, rel=1e-7)
    assert mechanical_energy(y1) == pytest.approx(mechanical_energy(y0), rel=1e-7)
    _, diag_end, _ = evaluate(y1, u, model=model)
    assert diag_end[D_TRUNK_THIGH] == 0.0              # ... and it has let go again


def test_acceptance_flags_are_the_spec_limits():
    """0 <= BF <= 1200 N, 0 <= HD <= 0.30 m, HAT COM below 0.60 m above the bight (SPEC
    section 7), each at and just past its limit; NaN fails."""
    from brake_env.simulator.protocol import (
        REJECT_HAT_COM_HEIGHT,
        REJECT_HEEL_DISTANCE,
        REJECT_PEDAL_FORCE,
        rejection_flags,
    )
    from brake_env.simulator.trial import trial_setup

    protocol = trial_setup(ModelParams()).protocol
    cases = [((0.0, 0.0, 0.0), 0), ((1200.0, 0.30, 0.5999), 0),
             ((1200.001, 0.1, 0.3), REJECT_PEDAL_FORCE), ((-1e-9, 0.1, 0.3), REJECT_PEDAL_FORCE),
             ((500.0, 0.30001, 0.3), REJECT_HEEL_DISTANCE),
             ((500.0, -1e-9, 0.3), REJECT_HEEL_DISTANCE),
             ((500.0, 0.1, 0.60), REJECT_HAT_COM_HEIGHT),
             ((math.nan, math.nan, math.nan),
              REJECT_PEDAL_FORCE | REJECT_HEEL_DISTANCE | REJECT_HAT_COM_HEIGHT)]
    diag = np.zeros(N_DIAG)
    for (bf, hd, hat), flags in cases:
        diag[[D_BF, D_HD, D_HAT_HEIGHT]] = bf, hd, hat
        assert rejection_flags(diag, protocol) == flags, (bf, hd, hat)


@pytest.mark.parametrize("slack", [0.0, 0.025])
def test_belts_lock_at_the_anchor_to_point_distance_plus_the_slack(slack):
    """SPEC section 4: at impact each belt's rest length becomes the distance from its vehicle
    anchor to its body point (lap: abdomen, shoulder: sternum; HAT frame), plus the slack; the
    trial's record shows the stretch -slack at that instant."""
    params = ModelParams().replace(belts={"slack": slack})
    trial = simulate_trial(STIMULATION, params, record=True)
    belts = params.belts
    q = trial.impact_state[:9]
    expected = [math.dist(anchor, world(q, 0, *point)) + slack
                for anchor, point in ((belts.lap_anchor, belts.lap_point),
                                      (belts.shoulder_anchor, belts.shoulder_point))]
    locked = belt_rest_lengths(trial.impact_state, compile_model(params), slack)
    assert locked == pytest.approx([*expected, 0.0, 0.0], abs=1e-12)
    assert min(expected) > 0.3                     # the belts span the body, not a point
    frame = trial.record.to_frame().iloc[trial.record.impact_index]
    assert frame["time"] == pytest.approx(params.protocol.impact_time)
    assert frame["lap_belt_stretch"] == pytest.approx(-slack, abs=1e-12)
    assert frame["shoulder_belt_stretch"] == pytest.approx(-slack, abs=1e-12)
