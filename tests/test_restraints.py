"""Restraints and body contacts that hold a torso (SPEC section 10, restraints.md): damped,
hysteretic belts dissipate, the hardin2004 preset keeps the publication's lossless springs and
linear seat, seat cushions bottom out, and the trunk-thigh contact keeps the HAT from passing
through the thighs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from brake_env import half_sine_pulse, simulate_trial
from brake_env.model.contacts import belt_force
from brake_env.params import RESTRAINT_PRESETS, ModelParams
from brake_env.presets import version_defaults
from brake_env.simulator.derivative import DIAG_NAMES, compile_model

HAT_MASS = 0.678 * 76.6
V0 = version_defaults("v0")
"""The defaults of v0, on which the scenarios below were found (issue 24 moved the cabin)."""


def _cycle_work(stiffness: float, damping: float, unloading_ratio: float = 1.0
                ) -> tuple[float, float]:
    """Work (J) done on a belt stretched by 0.1 m at 1 m/s and released at the same speed:
    (stored while loading, returned while unloading), by the trapezoidal rule."""
    rest = 0.5
    steps = 2000
    stretch = np.linspace(0.0, 0.1, steps)

    def tension(e: float, rate: float, max_stretch: float) -> float:
        # point on the x axis, anchor at the origin, moving away (rate > 0) or back
        return belt_force(rest + e, 0.0, rate, 0.0, 0.0, 0.0, rest, max_stretch, stiffness,
                          unloading_ratio, damping, 0.0, 0.0)[2]

    loading = [tension(e, 1.0, e) for e in stretch]
    unloading = [tension(e, -1.0, 0.1) for e in stretch]
    return float(np.trapezoid(loading, stretch)), float(np.trapezoid(unloading, stretch))


def test_damped_belt_returns_less_energy_than_it_stored():
    k = 23000.0
    c = 2.0 * 0.3 * math.sqrt(k * HAT_MASS)
    stored, returned = _cycle_work(k, c)
    spring = 0.5 * k * 0.1 ** 2
    assert stored > spring and returned < spring
    assert returned < 0.5 * stored          # at 1 m/s the 0.3-critical damper dissipates most
    lossless_in, lossless_out = _cycle_work(k, 0.0)
    assert lossless_in == pytest.approx(spring, rel=1e-6)
    assert lossless_out == pytest.approx(lossless_in, rel=1e-12)


def test_hysteretic_belt_returns_a_quarter_of_what_it_stored():
    k = 23000.0
    stored, returned = _cycle_work(k, 0.0, unloading_ratio=4.0)
    spring = 0.5 * k * 0.1 ** 2
    assert stored == pytest.approx(spring, rel=1e-6)
    # unloading line from (0.1, k 0.1) to (0.075, 0): a triangle of a quarter of the area
    assert returned == pytest.approx(spring / 4.0, rel=1e-3)
    default = ModelParams().belts
    assert default.unloading_ratio == 4.0 and default.damping_ratio == 0.2
    _, with_damping = _cycle_work(k, 2.0 * 0.2 * math.sqrt(k * HAT_MASS), 4.0)
    assert with_damping < returned


def test_belt_history_is_advanced_in_a_crash():
    """The largest stretch that the integrator keeps is the largest stretch of the recording
    (the history variable moves with every accepted step, never down)."""
    from brake_env.simulator.batch import CRASH_ALWAYS, trial_rows
    from brake_env.simulator.trial import trial_setup

    setup = trial_setup(ModelParams(), None)
    trials = setup.allocate(1, record=True)
    trials.stimulation[0] = [0.2, 0.1, 0.1, 0.6, 0.3, 0.3]
    trial_rows(np.zeros(1, dtype=np.int64), trials, setup.seated, setup.model, setup.protocol,
               CRASH_ALWAYS)
    n = trials.record_count[0]
    start = trials.record_impact[0]
    stretch = trials.record_diagnostics[0, start:n, DIAG_NAMES.index("shoulder_belt_stretch")]
    assert stretch.max() > 0.1                       # the torso stretches the soft belt
    assert trials.belt_state[0, 3] == pytest.approx(stretch.max(), rel=0.02)
    assert trials.belt_state[0, 3] >= stretch.max()
    # after the peak the recorded force lies below the loading line k e: the belt unloads
    force = trials.record_diagnostics[0, start:n, DIAG_NAMES.index("shoulder_belt_force")]
    k = 11120.0 / trials.belt_state[0, 1]
    late = slice(int(np.argmax(stretch)) + 5, None)
    assert np.all(force[late] <= k * np.maximum(stretch[late], 0.0) + 1e-6)
    assert np.any(force[late] < 0.9 * k * stretch[late])


def test_hardin2004_preset_is_the_publications_lossless_spring():
    params = ModelParams().with_restraints("hardin2004")
    assert params.belts.damping_ratio == 0.0 and params.belts.unloading_ratio == 1.0
    assert params.contacts.trunk_thigh_stiffness == 0.0
    assert params.contacts.seat_bottoming_ratio == 0.0
    assert params.contacts.seat_densified_ratio == 0.0            # the published linear seat
    assert params.contacts.foot_bottomed_stiffness == 0.0         # and foot law at every depth
    model = compile_model(params)
    assert model.trunk_points.shape == (0, 2)
    # the state derivative's belt law: k = 11120 / (strain L0), F = k (L - L0), no rate term
    from brake_env.simulator.derivative import D_LAP, D_SHOULDER, evaluate
    from brake_env.simulator.seated import initial_state

    y = initial_state(params)
    y[9:18] = np.linspace(-2.0, 2.0, 9)          # fast motion: a damper would show
    th = y[2]
    point = np.array([y[0] + math.cos(th) * 0.11 - math.sin(th) * 0.30,
                      y[1] + math.sin(th) * 0.11 + math.cos(th) * 0.30])
    length = float(np.linalg.norm(np.array([-1.10, 0.95]) - point))
    rest = length / 1.5
    # a larger past stretch changes nothing: the publication's spring unloads elastically
    for past in (0.0, 2.0 * (length - rest)):
        _, diag, ok = evaluate(y, np.full(6, 0.005), params, belt_state=(0.0, rest, 0.0, past))
        assert ok and diag[D_LAP] == 0.0
        assert diag[D_SHOULDER] == pytest.approx(11120.0 / (1.0 * rest) * (length - rest),
                                                 rel=1e-12)


def test_presets_are_named_and_unknown_ones_refused():
    assert set(RESTRAINT_PRESETS) == {"default", "hardin2004", "realistic1992"}
    assert ModelParams().with_restraints("default") == ModelParams()
    real = ModelParams().with_restraints("realistic1992")
    assert real.belts.shoulder_stiffness == 50e3 and real.belts.lap_stiffness == 100e3
    with pytest.raises(ValueError, match="unknown restraint preset"):
        ModelParams().with_restraints("airbag")


@pytest.mark.parametrize("stimulation", [[0.2, 0.1, 0.1, 0.6, 0.3, 0.3], [0.05] * 6,
                                         [0.6, 0.6, 0.6, 0.6, 0.6, 0.6]])
def test_hat_cannot_pass_a_thigh_at_twice_the_default_delta_v(stimulation):
    """At 2 x 61.5 km/h every anterior trunk point stays on the near side of both thighs: its
    depth below the thigh's upper surface never reaches the thigh's thickness (twice the
    0.07 m offset), recomputed here from the recorded states."""
    params = ModelParams()
    c = params.contacts
    result = simulate_trial(stimulation, params=params, pulse=half_sine_pulse(2 * 61.5 / 3.6),
                            record=True)
    assert not result.unstable, result.status
    q = result.record.state[result.record.impact_index:, :9]
    thickness = 2.0 * c.trunk_thigh_offset
    deepest = 0.0
    for _x, _y, th, hip_r, _, _, hip_l, _, _ in q:
        for hip in (hip_r, hip_l):
            phi = th + hip                       # thigh angle; +x of its frame is anterior
            n = np.array([math.cos(phi), math.sin(phi)])
            axis = np.array([-math.sin(phi), math.cos(phi)])
            for lx, ly in c.trunk_points:
                p = np.array([math.cos(th) * lx - math.sin(th) * ly,
                              math.sin(th) * lx + math.cos(th) * ly])
                along = -float(p @ axis)
                if c.trunk_thigh_range[0] <= along <= c.trunk_thigh_range[1]:
                    deepest = max(deepest, c.trunk_thigh_offset - float(p @ n))
    assert 0.02 < deepest < thickness
    record_depth = result.record["trunk_thigh_penetration"][result.record.impact_index:]
    assert np.max(record_depth) == pytest.approx(deepest, rel=0.05)
    assert "trunk_thigh_penetration" in DIAG_NAMES


def test_trunk_thigh_contact_is_off_while_seated_and_bears_load_in_the_crash():
    result = simulate_trial([0.2, 0.1, 0.1, 0.6, 0.3, 0.3], record=True)
    force = result.record["trunk_thigh_force"]
    assert np.all(force[:result.record.impact_index] == 0.0)
    assert result.peaks["trunk_thigh_force"] > 500.0


# ---------------------------------------------------------------------------------------------
# Optional restraints (off by default): load limiter, knee bolster, steering wheel/airbag


def test_load_limiter_pays_out_at_its_force_and_never_recovers_it():
    """k = 100 N/m, limit 50 N: loading to e = 1 m saturates at 50 N; unloading with r = 4
    starts from the limit, T = 50 - 400 (1 - e), slack from e = 0.875 m down."""
    def tension(stretch, max_stretch, limit=50.0):
        return belt_force(3.0 + stretch, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0, max_stretch, 100.0, 4.0,
                          0.0, 0.0, limit)[2]

    assert tension(0.3, 0.3) == pytest.approx(30.0, rel=1e-14)
    assert tension(1.0, 1.0) == 50.0
    assert tension(0.95, 1.0) == pytest.approx(30.0, rel=1e-12)
    assert tension(0.875, 1.0) == 0.0
    assert tension(1.0, 1.0, limit=0.0) == pytest.approx(100.0, rel=1e-14)   # no limiter
    off = ModelParams()
    assert off.belts.shoulder_load_limit == 0.0
    assert not off.contacts.knee_bolster and not off.contacts.steering_wheel


def test_airbag_law_by_hand():
    from brake_env.model.contacts import LAW_AIRBAG, normal_force

    law = (40e3, 1500.0, 4000.0, 0.15, 400e3)
    assert normal_force(LAW_AIRBAG, 0.05, 0.0, *law, 1e-3)[0] == pytest.approx(2000.0)
    assert normal_force(LAW_AIRBAG, 0.12, 0.0, *law, 1e-3)[0] == pytest.approx(4000.0)
    assert normal_force(LAW_AIRBAG, 0.12, 2.0, *law, 1e-3) == pytest.approx((7000.0, 1500.0))
    assert normal_force(LAW_AIRBAG, 0.17, 0.0, *law, 1e-3)[0] == pytest.approx(
        4000.0 + 400e3 * 0.02)
    assert normal_force(LAW_AIRBAG, 0.01, -1.0, *law, 1e-3) == (0.0, 0.0)   # vented: no pull


def _gap_to(params, segment, point):
    (ax, ay), (bx, by) = segment
    length = math.hypot(bx - ax, by - ay)
    nx, ny = -(by - ay) / length, (bx - ax) / length
    return (point[0] - ax) * nx + (point[1] - ay) * ny


def test_optional_restraints_sit_where_their_sources_put_them():
    """At rest the knees are 0.20 m from the bolster along its normal and the chest point
    0.27 m from the wheel plane (restraints.md section 6), and nothing touches them."""
    from brake_env.model.body import segment_points
    from brake_env.simulator.seated import seated_state

    params = ModelParams()
    y = seated_state(params)
    pts = segment_points(y[:9], params)
    thigh = pts["knee_r"] - pts["hip"]
    knee_front = pts["knee_r"] + params.contacts.knee_point_offset * thigh / np.linalg.norm(thigh)
    assert _gap_to(params, params.cabin.knee_bolster, knee_front) == pytest.approx(0.20, abs=0.02)
    c, s = math.cos(y[2]), math.sin(y[2])
    cx, cy = params.contacts.chest_point
    chest = y[:2] + np.array([c * cx - s * cy, s * cx + c * cy])
    assert _gap_to(params, params.cabin.steering_wheel, chest) == pytest.approx(0.27, abs=0.02)


def test_knee_panel_depth_measures_the_knees_against_the_instrument_panel():
    """The ``knee_panel_depth`` peak is minus the gap of the deeper knee front to the knee
    bolster's line (here from the body's joint positions), with the bolster contact on or off.
    The publication's cabin (no panel, the default) lets a hip-extensor "plank" posture, by
    the end of a crash, put its knees far through the panel's line; with the bolster on, the
    knee stops on it within the bolster's crush."""
    from brake_env.model.body import segment_points
    from brake_env.simulator.derivative import compile_model, knee_panel_depth
    from brake_env.simulator.seated import seated_state

    for params in (ModelParams(), ModelParams().replace(contacts={"knee_bolster": True})):
        y = seated_state(params)
        pts = segment_points(y[:9], params)
        gaps = []
        for side in ("r", "l"):
            thigh = pts[f"knee_{side}"] - pts["hip"]
            front = (pts[f"knee_{side}"]
                     + params.contacts.knee_point_offset * thigh / np.linalg.norm(thigh))
            gaps.append(_gap_to(params, params.cabin.knee_bolster, front))
        model = compile_model(params)
        depth = knee_panel_depth(y, model.scalars, model.surfaces)
        assert depth == pytest.approx(-min(gaps), abs=1e-12)
        assert -0.22 < depth < -0.15

    plank = [0.984, 0.898, 0.055, 0.098, 0.719, 0.450]
    through = simulate_trial(plank).peaks["knee_panel_depth"]
    stopped = simulate_trial(plank, params=ModelParams().replace(
        contacts={"knee_bolster": True})).peaks["knee_panel_depth"]
    assert through > 0.2
    assert stopped < 0.1 and stopped < through / 3
    assert simulate_trial([0.5] * 6).peaks["knee_panel_depth"] < -0.05


def test_hip_seat_height_shows_a_driver_pushed_up_off_the_seat():
    """The pre-impact ``hip_seat_height`` is the hip joint's distance to the seat pan's line
    (here by hand from the cabin's numbers): about the thigh elements' 0.07 m offset less the
    cushion's sink for a relaxed driver, and far more for a hip-extensor plank, which the
    publication's HAT COM criterion accepts."""
    # on v0, whose 20 mm cushion sink and plank stimulation these numbers describe
    params = V0
    relaxed = simulate_trial(np.zeros(6), crash="none", params=V0)
    hip = relaxed.impact_state[:2]
    by_hand = _gap_to(params, params.cabin.seat_pan, hip)
    assert relaxed.pre_impact["hip_seat_height"] == pytest.approx(by_hand, abs=1e-12)
    offset, travel = params.contacts.thigh_offset, params.contacts.seat_cushion_travel
    assert offset - travel - 0.005 < by_hand < offset
    plank = simulate_trial([0.984, 0.898, 0.055, 0.098, 0.719, 0.450], crash="none",
                           params=V0).pre_impact
    assert plank["accepted"] and plank["hip_seat_height"] > by_hand + 0.15


def test_kinetic_energy_at_impact_shows_a_driver_still_moving():
    """The pre-impact ``kinetic_energy`` is the body's, relative to the vehicle, by hand: for a
    pure translation 0.5 m v^2 with the whole body's mass, and for the impact state the sum over
    the segments of 0.5 m |v_com|^2 + 0.5 I omega^2 from finite differences of the landmarks'
    positions.  A relaxed driver is at rest; a hip-extensor plank, which the publication's
    criteria accept, is falling back at impact."""
    # on v0, whose plank stimulation this is
    from brake_env.model.body import kinetic_energy, segment_points, segment_table

    params = V0
    b = params.body
    bodies = [b.hat, b.thigh, b.shank, b.foot, b.thigh, b.shank, b.foot]
    mass = sum(seg.mass for seg in bodies)
    q = simulate_trial(np.zeros(6), crash="none", params=V0).impact_state[:9]
    assert kinetic_energy(q, np.r_[0.3, -0.4, np.zeros(7)], segment_table(params)) == \
        pytest.approx(0.5 * mass * 0.25, rel=1e-12)

    plank = simulate_trial([0.9833, 0.9617, 0.0030, 0.0778, 0.6789, 0.2180], crash="none",
                           params=V0)
    q, qd = plank.impact_state[:9], plank.impact_state[9:18]
    h = 1e-6
    com_velocity = (segment_points(q + h * qd, params)["com"]
                    - segment_points(q - h * qd, params)["com"]) / (2 * h)
    # absolute angular velocities down the tree: HAT, then each leg's hip, knee, ankle
    rates = [qd[2]] + [qd[2] + qd[j:j + k].sum() for j in (3, 6) for k in (1, 2, 3)]
    by_hand = sum(0.5 * seg.mass * v @ v + 0.5 * seg.inertia * w ** 2
                  for seg, v, w in zip(bodies, com_velocity, rates, strict=True))
    assert plank.pre_impact["kinetic_energy"] == pytest.approx(by_hand, rel=1e-6)
    assert plank.pre_impact["accepted"] and plank.pre_impact["kinetic_energy"] > 10.0
    relaxed = simulate_trial(np.zeros(6), crash="none", params=V0).pre_impact
    assert 0.0 <= relaxed["kinetic_energy"] < 1e-3


def test_airbag_holds_the_torso_that_a_load_limiter_lets_go():
    """A 4 kN shoulder-belt limiter alone lets the torso pitch and the chest travel further;
    the airbag takes over (restraints.md section 5): less pitch and chest excursion, the
    belt never above its limit, and the bag's force reported as no contact penetration."""
    stim = [0.2, 0.1, 0.1, 0.6, 0.3, 0.3]
    limited = ModelParams().replace(belts={"shoulder_load_limit": 4000.0})
    with_bag = limited.replace(contacts={"steering_wheel": True, "knee_bolster": True})
    alone = simulate_trial(stim, params=limited).peaks
    bag = simulate_trial(stim, params=with_bag).peaks
    assert alone["shoulder_belt_force"] <= 4000.0 * 1.001
    assert bag["shoulder_belt_force"] <= 4000.0 * 1.001
    assert bag["chest_excursion"] < alone["chest_excursion"] - 0.02
    assert bag["torso_pitch"] < alone["torso_pitch"] - 5.0
    assert bag["max_penetration"] < 0.1


def test_a_reclined_trunk_lies_on_the_seat_back_not_through_it():
    """Strong hip extensors recline the trunk: with L5 and T4 alone (the publication's back) the
    upper trunk passes through the seat back (the shoulder ends on or behind its surface); the
    shoulder-blade element keeps it in front, about a trunk's depth."""
    # on v0, whose reclining stimulation this is
    from brake_env.model.body import segment_points

    def shoulder_gap(params):
        r = simulate_trial([0.893, 0.821, 0.325, 0.042, 0.102, 0.861], params=params,
                           crash="none", record=True)
        shoulder = segment_points(r.record.state[-1, :9], params)["shoulder"]
        (ax, ay), (bx, by) = params.cabin.seat_back
        length = math.hypot(bx - ax, by - ay)
        normal = np.array([-(by - ay), bx - ax]) / length          # forward, into the cabin
        return float((shoulder - np.array([ax, ay])) @ normal)

    assert shoulder_gap(V0) > 0.10
    assert shoulder_gap(V0.replace(contacts={"upper_back_height": 0.0})) < 0.02


def test_a_body_that_slid_past_the_seat_front_is_not_thrown_out_of_it():
    """Strong hip extensors lift the pelvis off the seat; in the crash the lower back slides
    forward past the seat pan's front edge, drops below it and comes back with the belt.  As a
    half-plane the pan caught the L5 point 0.15 m deep and its bottomed cushion threw the body
    up with meganewtons (lap belt 42 kN, F_AJ 40 kN); the cushion's front face meets it
    instead."""
    # on v0, whose cushion plate and stimulation this is
    stimulation = [0.776, 0.997, 0.068, 0.064, 0.930, 0.329]

    def crash(params):
        r = simulate_trial(stimulation, params=params, record=True)
        after = slice(r.record.impact_index, None)
        return r.peaks, np.abs(r.record["seat_force_y"][after]).max()

    half_plane, seat_force = crash(V0.replace(contacts={"seat_front_face_depth": 0}))
    assert half_plane["seat_penetration"] > 0.12 and seat_force > 1e6
    block, seat_force = crash(V0)
    assert block["seat_penetration"] < 0.025 and seat_force < 0.1e6
    assert block["lap_belt_force"] < 0.5 * half_plane["lap_belt_force"]
    assert block["F_AJ"] < 3000.0 < 10 * 3000.0 < half_plane["F_AJ"]
