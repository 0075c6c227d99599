"""The progressive seat and foot terms and the pedal pad (issue 24, brake_env.model.contacts).

References: the published laws written out as literal arithmetic (SPEC section 4), the
progressive term's integral done by hand, finite differences, work around closed loops (a
conservative force does none), and the lever arm of a force along the sole's normal computed
in the foot's own frame.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from brake_env.model.cabin import SURF_COLUMNS
from brake_env.model.contacts import (
    EL_COLUMNS,
    EL_LAW,
    EL_P1,
    EL_PROGRESSIVE_DAMPING,
    EL_PROGRESSIVE_DEPTH,
    EL_PROGRESSIVE_ONSET,
    EL_PROGRESSIVE_STIFFNESS,
    LAW_FOOT,
    LAW_LINEAR,
    element_table,
    pedal_contact,
    progressive_force,
    surface_contact,
)
from brake_env.params import ModelParams
from brake_env.presets import version_defaults

FOOT = (8839.0, 1.066, 376.8, 0.4456, 0.3896)
THIGH = (657.12, 57.92)
V0 = 0.05
V_SMOOTH = 1e-3


def published_foot(p, p_dot):
    return 8839.0 * p ** 1.066 + 376.8 * p ** 0.4456 * math.copysign(abs(p_dot) ** 0.3896, p_dot)


def row(law, params, progressive):
    r = np.zeros((1, EL_COLUMNS))
    r[0, EL_LAW] = law
    r[0, EL_P1:EL_P1 + len(params)] = params
    (r[0, EL_PROGRESSIVE_ONSET], r[0, EL_PROGRESSIVE_DEPTH], r[0, EL_PROGRESSIVE_STIFFNESS],
     r[0, EL_PROGRESSIVE_DAMPING]) = progressive
    return r


def floor():
    s = np.zeros((1, SURF_COLUMNS))
    s[0, :7] = (-1.0, 0.0, 1.0, 0.0, 2.0, 0.0, 1.0)
    return s


def normal(law, params, progressive, p, p_dot):
    """The normal force of one element p (m) deep in a floor, compressing at p_dot (m/s)."""
    return surface_contact(0.0, -p, 0.0, -p_dot, row(law, params, progressive), 0, floor(), 0,
                           0.0, V0, V_SMOOTH)[2]


SEAT_TERM = (0.020, 0.095, 30.0 * 657.12, 1.0)
FOOT_TERM = (0.010, 0.020, 1.0e6, 1.0)


def test_the_progressive_term_is_the_hand_integral_of_its_stiffness():
    onset, depth, k, _ = SEAT_TERM
    n = 2.0                       # the stiffness rises as the square of the compression
    span = depth - onset
    for p in (0.0, 0.01, 0.02, 0.03, 0.06, 0.095, 0.12):
        e = p - onset
        if e <= 0.0:
            hand = 0.0
        elif e < span:
            hand = k * e ** (n + 1) / ((n + 1) * span ** n)
        else:
            hand = k * span / (n + 1) + k * (e - span)
        assert progressive_force(p, 0.0, onset, depth, k, 0.0)[0] == pytest.approx(
            hand, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("term", [SEAT_TERM, FOOT_TERM])
def test_the_progressive_term_is_smooth_and_monotone(term):
    onset, depth, k, _ = term
    p = np.linspace(0.0, depth * 1.5, 4001)
    force = np.array([progressive_force(x, 0.0, onset, depth, k, 0.0)[0] for x in p])
    assert np.all(np.diff(force) >= 0.0)
    # continuous slope: the finite-difference stiffness jumps nowhere, also not at the onset
    # or at the depth where it reaches k
    stiffness = np.diff(force) / np.diff(p)
    assert np.max(np.abs(np.diff(stiffness))) < 0.01 * k
    assert stiffness[-1] == pytest.approx(k, rel=1e-6)


def test_the_published_laws_hold_unchanged_inside_their_range():
    for p in (0.001, 0.005, 0.0099):
        for p_dot in (-0.05, 0.0, 0.3):
            assert normal(LAW_FOOT, FOOT, FOOT_TERM, p, p_dot) == pytest.approx(
                max(0.0, published_foot(p, p_dot)), rel=1e-12)
    for p in (0.001, 0.01, 0.0199):
        for p_dot in (-0.05, 0.0, 0.3):
            assert normal(LAW_LINEAR, THIGH, SEAT_TERM, p, p_dot) == pytest.approx(
                max(0.0, 657.12 * p + 57.92 * p_dot), rel=1e-12)


def test_beyond_their_range_the_laws_stiffen_toward_bone_on_floor():
    # the foot: near the material depth, far stiffer than the published law alone
    h = 1e-6
    for p in (0.018, 0.025):
        published = (published_foot(p + h, 0.0) - published_foot(p - h, 0.0)) / (2 * h)
        law = (normal(LAW_FOOT, FOOT, FOOT_TERM, p + h, 0.0)
               - normal(LAW_FOOT, FOOT, FOOT_TERM, p - h, 0.0)) / (2 * h)
        assert law > 50.0 * published
    # a heel or toe contact of 2-3 elements carrying 5 kN stays inside the 20 mm material (the
    # published law alone: 0.13 m for 1 kN on one element)
    p = np.linspace(0.0, 0.05, 50001)
    force = np.array([normal(LAW_FOOT, FOOT, FOOT_TERM, x, 0.0) for x in p])
    assert 0.010 < p[np.searchsorted(force, 5000.0 / 3)] < 0.020
    assert 0.010 < p[np.searchsorted(force, 5000.0 / 2)] < 0.020


@pytest.mark.parametrize("law, params, term", [(LAW_FOOT, FOOT, FOOT_TERM),
                                               (LAW_LINEAR, THIGH, SEAT_TERM)])
def test_a_load_unload_cycle_dissipates(law, params, term):
    """Work done on the element over a compression to well beyond the onset and back at
    1 m/s is positive (the contact absorbs energy; an elastic law would return it all)."""
    depth = term[1]
    p = np.linspace(1e-6, depth, 4001)
    loading = np.array([normal(law, params, term, x, 1.0) for x in p])
    unloading = np.array([normal(law, params, term, x, -1.0) for x in p])
    absorbed = np.trapezoid(loading - unloading, p)
    stored = np.trapezoid(loading, p)
    assert 0.2 * stored < absorbed <= stored


def test_the_element_table_carries_the_terms_only_where_they_are_on():
    for off in (version_defaults("v0"), ModelParams().with_restraints("hardin2004")):
        assert np.all(element_table(off)[:, EL_PROGRESSIVE_STIFFNESS] == 0.0)
    on = element_table(ModelParams())
    c = ModelParams().contacts
    foot = on[:, EL_LAW] == LAW_FOOT
    assert np.all(on[foot, EL_PROGRESSIVE_STIFFNESS] == 1.0e6)
    assert np.all(on[foot, EL_PROGRESSIVE_ONSET] == c.foot_law_range)
    seat = (on[:, EL_LAW] == LAW_LINEAR) & (on[:, EL_P1] == c.thigh_stiffness)
    assert seat.sum() == 2 * c.thigh_count
    assert np.all(on[seat, EL_PROGRESSIVE_STIFFNESS] == 30.0 * c.thigh_stiffness)
    assert np.all(on[seat, EL_PROGRESSIVE_DEPTH] == c.seat_material_depth)


def test_a_material_depth_within_the_laws_range_is_refused():
    with pytest.raises(ValueError, match="seat_material_depth"):
        ModelParams().replace(contacts={"seat_material_depth": 0.015})
    with pytest.raises(ValueError, match="foot_material_depth"):
        ModelParams().replace(contacts={"foot_material_depth": 0.010})


# ---------------------------------------------------------------------------------------------
# the pedal pad

HEEL_X, TOE_X, PLANTAR_Y = -0.0583, 0.1577, -0.0683
PAD_SCALE = 6.5


def pad(phi, ankle=(0.0, 0.0), pedal=(0.09, -0.0633), velocity=(0.0, 0.0, 0.0), friction=0.0):
    """pedal_contact with the foot's ankle at ``ankle`` turned by ``phi`` (rad); the default pad
    presses 5 mm into the sole 9 cm ahead of the ankle, for phi = 0."""
    elements = row(LAW_FOOT, FOOT, FOOT_TERM)
    return pedal_contact(ankle[0], ankle[1], velocity[0], velocity[1], velocity[2],
                         math.cos(phi), math.sin(phi), pedal[0], pedal[1], HEEL_X, TOE_X,
                         PLANTAR_Y, elements, 0, PAD_SCALE, friction, V0, V_SMOOTH)


def test_the_pad_pushes_along_the_soles_normal_with_the_foot_law():
    fx, fy, fn, _, _, p, rx, ry = pad(0.0)
    assert p == pytest.approx(0.005, rel=1e-9)
    assert fn == pytest.approx(PAD_SCALE * published_foot(0.005, 0.0), rel=1e-9)
    assert (fx, fy) == pytest.approx((0.0, fn), abs=1e-9)
    assert (rx, ry) == pytest.approx((0.09, PLANTAR_Y), rel=1e-12)


@pytest.mark.parametrize("phi_deg", [-40.0, -15.0, 10.0, 35.0])
def test_the_pads_lever_about_the_ankle_turns_with_the_foot(phi_deg):
    """The pad's force stays square to the sole, so its lever about the ankle is the distance
    along the sole to the pad, however the foot is turned: rotate the whole scene with it."""
    phi = math.radians(phi_deg)
    c, s = math.cos(phi), math.sin(phi)
    pedal = (c * 0.09 - s * -0.0633, s * 0.09 + c * -0.0633)
    fx, fy, fn, _, _, _, rx, ry = pad(phi, pedal=pedal)
    assert fn == pytest.approx(PAD_SCALE * published_foot(0.005, 0.0), rel=1e-9)
    assert (rx * fy - ry * fx) / fn == pytest.approx(0.09, rel=1e-9)


@pytest.mark.parametrize("pedal", [(0.2, -0.06), (-0.08, -0.06), (0.05, -0.075), (0.05, 0.02)])
def test_no_pad_force_beyond_the_sole_or_above_the_foot(pedal):
    """Beyond the toe, behind the heel, below the sole, or above the ankle (the foot passed
    under the pad): no contact."""
    assert pad(0.0, pedal=pedal) == (0.0,) * 8


def test_the_pads_elastic_force_does_no_work_around_a_closed_loop():
    """With the foot still (no damping, no friction) the pad's force is the gradient of a
    potential of the foot's pose: its work over a closed loop of poses vanishes (a force along
    the toepan's normal applied at the sole would not be; this one is the reaction through a
    point of the vehicle)."""
    t = np.linspace(0.0, 2.0 * math.pi, 20001)
    x = 0.010 * np.cos(t)
    y = 0.004 * np.sin(2.0 * t) + 0.003
    phi = 0.08 * np.sin(t)
    work = 0.0
    generalized = []
    for xi, yi, pi in zip(x, y, phi, strict=True):
        fx, fy, _, _, _, _, rx, ry = pad(pi, ankle=(xi, yi))
        generalized.append((fx, fy, rx * fy - ry * fx))
    g = np.array(generalized)
    dq = np.diff(np.column_stack([x, y, phi]), axis=0)
    mid = 0.5 * (g[1:] + g[:-1])
    work = float(np.sum(mid * dq))
    loop = float(np.sum(np.abs(mid * dq)))
    assert loop > 1.0
    assert abs(work) < 1e-4 * loop


def test_the_pads_damping_coefficients_match_finite_differences():
    h = 1e-7
    base = dict(phi=0.2, pedal=(math.cos(0.2) * 0.09 + math.sin(0.2) * 0.0633,
                                math.sin(0.2) * 0.09 - math.cos(0.2) * 0.0633))
    _, _, _, c_n, c_t, _, _, _ = pad(velocity=(0.02, -0.05, 0.0), friction=1.0, **base)
    nx, ny = -math.sin(0.2), math.cos(0.2)
    tx, ty = math.cos(0.2), math.sin(0.2)

    def force(v):
        return np.array(pad(velocity=(*v, 0.0), friction=1.0, **base)[:2])

    v = np.array([0.02, -0.05])
    dn = (force(v + h * np.array([nx, ny])) - force(v - h * np.array([nx, ny]))) / (2 * h)
    dt = (force(v + h * np.array([tx, ty])) - force(v - h * np.array([tx, ty]))) / (2 * h)
    assert -(dn @ np.array([nx, ny])) == pytest.approx(c_n, rel=1e-5)
    assert -(dt @ np.array([tx, ty])) == pytest.approx(c_t, rel=1e-5)


# ---------------------------------------------------------------------------------------------
# the corner stimulations crash inside the materials

CORNERS = [np.zeros(6), np.ones(6), *np.eye(6)]
"""All muscles at their floor, all at 1, and each alone at 1 (issue 24's corner stimulations)."""


SEAT_MATERIAL_MAX = 0.080 + 0.025
"""The thickest seat material the sources give (m): 80 mm of foam under the hip and up to 25 mm
of buttock tissue left to compress (crash_contacts_and_pulses.md sections 1.1-1.2); the seat
law's ``seat_material_depth`` (95 mm, with 15 mm of tissue) is its nominal depth."""


def test_the_corner_stimulations_crash_with_plausible_seat_force_and_depths():
    """Seat force under 25 kN and no element deeper than the material it compresses (seat:
    foam and tissue; foot: heel pad and sole; params.py gives each thickness and its source)
    for every corner stimulation, on the defaults (v0's plate put up to 376 kN on the body).
    The hip extensors alone press a thigh element 1.6-3.3 mm past the seat's nominal 95 mm,
    into the bone-on-pan stop, still inside the thickest sourced material."""
    from brake_env.simulator.trial import simulate_trials

    params = ModelParams()
    trials = simulate_trials(np.array(CORNERS), params=params, crash="always")
    assert trials["crashed"].all() and not trials["unstable"].any()
    c = params.contacts
    assert (trials["seat_force"] < 25e3).all(), trials["seat_force"].tolist()
    assert (trials["seat_penetration"] <= SEAT_MATERIAL_MAX).all(), (
        trials["seat_penetration"].tolist())
    assert (trials["seat_penetration"] <= c.seat_material_depth).sum() >= 6
    assert (trials["foot_penetration"] <= c.foot_material_depth).all(), (
        trials["foot_penetration"].tolist())
