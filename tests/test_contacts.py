"""Contact elements, friction and belts (brake_env.model.contacts, cabin) against SPEC section 4.

References: the SPEC's force laws evaluated here as literal arithmetic, hand-made surfaces, the
SPEC element layout, finite differences and the belt's strain definition.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from brake_env.model.cabin import (
    FLOORPAN,
    SEAT_BACK,
    SEAT_PAN,
    SURF_COLUMNS,
    SURF_FRONT_FACE_DEPTH,
    TOEPAN,
    surface_table,
)
from brake_env.model.contacts import (
    EL_COLUMNS,
    EL_GROUP,
    EL_LAW,
    EL_LX,
    EL_LY,
    EL_P1,
    EL_P2,
    EL_P5,
    EL_SEG,
    EL_SURFACES,
    GROUP_RIGHT_REARFOOT,
    LAW_FOOT,
    LAW_LINEAR,
    SEG_FOOT_L,
    SEG_FOOT_R,
    SEG_HAT,
    SEG_THIGH_L,
    SEG_THIGH_R,
    belt_force,
    element_table,
    foot_element_positions,
    normal_force,
    smooth_power,
    surface_contact,
    toepan_heel_distance,
)
from brake_env.params import ModelParams

FOOT = (8839.0, 1.066, 376.8, 0.4456, 0.3896)
V_SMOOTH = 1e-3
V0 = 0.05
R2 = math.sqrt(2.0)


def foot_law(p, p_dot):
    """SPEC: F = a p^b + c p^d sgn(p_dot)|p_dot|^e, clamped at 0 (|p_dot| above v_smooth)."""
    f = 8839 * p**1.066 + 376.8 * p**0.4456 * math.copysign(abs(p_dot) ** 0.3896, p_dot)
    return max(0.0, f)


def element_row(law, params):
    row = np.zeros((1, EL_COLUMNS))
    row[0, EL_LAW] = law
    row[0, EL_P1:EL_P1 + len(params)] = params
    return row


def floor_surface():
    """One floor row: start (-1, 0), tangent (1, 0), length 2, normal (0, 1)."""
    s = np.zeros((1, SURF_COLUMNS))
    s[0, :7] = (-1.0, 0.0, 1.0, 0.0, 2.0, 0.0, 1.0)
    return s


# ---------------------------------------------------------------------------------------------
# Normal force laws


def test_foot_law_hand_values():
    p = 0.005
    # compressing at 0.2 m/s
    expected = 8839 * 0.005**1.066 + 376.8 * 0.005**0.4456 * 0.2**0.3896
    f, slope = normal_force(LAW_FOOT, p, 0.2, *FOOT, V_SMOOTH)
    assert f == pytest.approx(expected, rel=1e-13)
    assert 45.0 < f < 55.0  # about 50 N, i.e. a sanity check on the literal above
    assert slope == pytest.approx(376.8 * 0.005**0.4456 * 0.3896 * 0.2 ** (0.3896 - 1),
                                  rel=1e-12)
    # restituting at 0.2 m/s
    expected = 8839 * 0.005**1.066 - 376.8 * 0.005**0.4456 * 0.2**0.3896
    assert expected > 0.0
    assert normal_force(LAW_FOOT, p, -0.2, *FOOT, V_SMOOTH)[0] == pytest.approx(expected,
                                                                                 rel=1e-12)
    # static
    assert normal_force(LAW_FOOT, p, 0.0, *FOOT, V_SMOOTH)[0] == pytest.approx(
        8839 * 0.005**1.066, rel=1e-13)
    # restituting fast: the law would pull, clamped at 0
    assert 8839 * 0.005**1.066 - 376.8 * 0.005**0.4456 * 2.0**0.3896 < 0.0
    assert normal_force(LAW_FOOT, p, -2.0, *FOOT, V_SMOOTH) == (0.0, 0.0)


def test_foot_law_against_reference_on_a_grid():
    for p in (1e-4, 1e-3, 0.003, 0.01, 0.03):
        for p_dot in (-3.0, -0.5, -0.01, 0.002, 0.05, 1.0, 5.0):
            got = normal_force(LAW_FOOT, p, p_dot, *FOOT, V_SMOOTH)[0]
            assert got == pytest.approx(foot_law(p, p_dot), rel=1e-12, abs=1e-12), (p, p_dot)


def test_foot_law_slope_matches_finite_difference():
    h = 1e-7
    for p_dot in (-0.3, -0.01, -5e-4, 0.0, 3e-4, 0.02, 0.7):
        f, slope = normal_force(LAW_FOOT, 0.004, p_dot, *FOOT, V_SMOOTH)
        assert f > 0.0
        fd = (normal_force(LAW_FOOT, 0.004, p_dot + h, *FOOT, V_SMOOTH)[0]
              - normal_force(LAW_FOOT, 0.004, p_dot - h, *FOOT, V_SMOOTH)[0]) / (2 * h)
        assert slope == pytest.approx(fd, rel=1e-5), p_dot


def test_linear_law_hand_values():
    k, c = 657.12, 57.92
    f, slope = normal_force(LAW_LINEAR, 0.01, 0.05, k, c, 0.0, 0.0, 0.0, V_SMOOTH)
    assert f == pytest.approx(657.12 * 0.01 + 57.92 * 0.05, rel=1e-14)  # 9.4672 N
    assert slope == 57.92
    assert normal_force(LAW_LINEAR, 0.01, -0.05, k, c, 0.0, 0.0, 0.0, V_SMOOTH)[0] == (
        pytest.approx(657.12 * 0.01 - 57.92 * 0.05, rel=1e-14))
    assert normal_force(LAW_LINEAR, 0.01, -1.0, k, c, 0.0, 0.0, 0.0, V_SMOOTH) == (0.0, 0.0)
    # back law
    f, _ = normal_force(LAW_LINEAR, 0.02, 0.0, 19715.0, 1737.5, 0.0, 0.0, 0.0, V_SMOOTH)
    assert f == pytest.approx(19715.0 * 0.02, rel=1e-14)


# ---------------------------------------------------------------------------------------------
# smooth_power


@pytest.mark.parametrize("exponent", [0.3896, 0.5, 0.9])
def test_smooth_power_continuity_at_v_smooth(exponent):
    vs = V_SMOOTH
    for sign in (1.0, -1.0):
        below = smooth_power(sign * vs * (1 - 1e-10), exponent, vs)
        above = smooth_power(sign * vs * (1 + 1e-10), exponent, vs)
        assert below[0] == pytest.approx(sign * vs**exponent, rel=1e-8)
        assert above[0] == pytest.approx(sign * vs**exponent, rel=1e-8)
        # slope of |x|^e at vs: e vs^(e - 1), from both sides
        assert below[1] == pytest.approx(exponent * vs ** (exponent - 1), rel=1e-8)
        assert above[1] == pytest.approx(exponent * vs ** (exponent - 1), rel=1e-8)
    # exact power above v_smooth, odd, zero at zero, finite slope at zero
    assert smooth_power(0.2, exponent, vs)[0] == pytest.approx(0.2**exponent, rel=1e-14)
    assert smooth_power(-0.2, exponent, vs)[0] == pytest.approx(-(0.2**exponent), rel=1e-14)
    assert smooth_power(0.0, exponent, vs)[0] == 0.0
    assert math.isfinite(smooth_power(0.0, exponent, vs)[1])
    for r in np.linspace(-2 * vs, 2 * vs, 41):
        assert smooth_power(r, exponent, vs)[0] == pytest.approx(-smooth_power(-r, exponent,
                                                                               vs)[0], abs=0)
        # the replacement stays within vs^e of the exact power
        assert abs(smooth_power(r, exponent, vs)[0]
                   - math.copysign(abs(r) ** exponent, r)) <= vs**exponent
        h = 1e-9
        fd = (smooth_power(r + h, exponent, vs)[0] - smooth_power(r - h, exponent, vs)[0]) / (
            2 * h)
        if abs(abs(r) - vs) > 2 * h and r != 0.0:
            assert smooth_power(r, exponent, vs)[1] == pytest.approx(fd, rel=1e-5)


# ---------------------------------------------------------------------------------------------
# surface_contact on hand-made surfaces


def test_floor_contact_normal_and_friction():
    surfaces = floor_surface()
    elements = element_row(LAW_FOOT, FOOT)
    # p = 5 mm, compressing at 0.2 m/s, slipping forward at 0.1 m/s
    fx, fy, fn, c_n, c_t, _ = surface_contact(0.3, -0.005, 0.1, -0.2, elements, 0, surfaces, 0,
                                           1.0, V0, V_SMOOTH)
    fn_hand = 8839 * 0.005**1.066 + 376.8 * 0.005**0.4456 * 0.2**0.3896
    assert fn == pytest.approx(fn_hand, rel=1e-13)
    assert fy == pytest.approx(fn_hand, rel=1e-13)
    assert fx == pytest.approx(-1.0 * fn_hand * 0.1 / math.sqrt(0.1**2 + 0.05**2), rel=1e-13)
    # slipping backward, mu = 0.6: friction forward
    fx, fy, fn, _, _, _ = surface_contact(0.3, -0.005, -0.1, -0.2, elements, 0, surfaces, 0, 0.6,
                                       V0, V_SMOOTH)
    assert fx == pytest.approx(0.6 * fn_hand * 0.1 / math.sqrt(0.1**2 + 0.05**2), rel=1e-13)
    # friction magnitude never exceeds mu F_n, reaching it at large slip
    fx, fy, fn, _, _, _ = surface_contact(0.3, -0.005, 100.0, -0.2, elements, 0, surfaces, 0, 1.0,
                                       V0, V_SMOOTH)
    assert abs(fx) < fn and abs(fx) == pytest.approx(fn, rel=2e-7)


def test_floor_contact_damping_coefficients_match_finite_differences():
    surfaces = floor_surface()
    elements = element_row(LAW_FOOT, FOOT)
    px, py, vx, vy = 0.3, -0.004, 0.03, -0.1
    _, _, _, c_n, c_t, _ = surface_contact(px, py, vx, vy, elements, 0, surfaces, 0, 1.0, V0,
                                        V_SMOOTH)
    h = 1e-7
    fy_p = surface_contact(px, py, vx, vy + h, elements, 0, surfaces, 0, 1.0, V0, V_SMOOTH)[1]
    fy_m = surface_contact(px, py, vx, vy - h, elements, 0, surfaces, 0, 1.0, V0, V_SMOOTH)[1]
    assert -(fy_p - fy_m) / (2 * h) == pytest.approx(c_n, rel=1e-5)  # dF/dv = -c_n n n^T
    fx_p = surface_contact(px, py, vx + h, vy, elements, 0, surfaces, 0, 1.0, V0, V_SMOOTH)[0]
    fx_m = surface_contact(px, py, vx - h, vy, elements, 0, surfaces, 0, 1.0, V0, V_SMOOTH)[0]
    assert -(fx_p - fx_m) / (2 * h) == pytest.approx(c_t, rel=1e-5)


@pytest.mark.parametrize("px, py", [
    (-1.01, -0.005),   # behind the start of the segment
    (1.01, -0.005),    # beyond its end (start -1 + length 2)
    (0.3, 0.001),      # above the floor
    (0.3, 0.0),        # touching, no penetration
])
def test_no_force_outside_extent_or_without_penetration(px, py):
    surfaces = floor_surface()
    for law, params in ((LAW_FOOT, FOOT), (LAW_LINEAR, (657.12, 57.92))):
        elements = element_row(law, params)
        out = surface_contact(px, py, 0.1, -0.5, elements, 0, surfaces, 0, 1.0, V0, V_SMOOTH)
        assert out == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_contact_inside_extent_edges():
    surfaces = floor_surface()
    elements = element_row(LAW_LINEAR, (1000.0, 0.0))
    for px in (-0.999, 0.999):
        assert surface_contact(px, -0.01, 0.0, 0.0, elements, 0, surfaces, 0, 1.0, V0,
                               V_SMOOTH)[2] == pytest.approx(10.0, rel=1e-12)


def test_sloped_toepan_contact():
    params = ModelParams()
    surfaces = surface_table(params)
    a = math.radians(52.1)                      # the calibrated toepan angle (issue 24)
    assert params.cabin.toepan_angle_deg == 52.1
    n = np.array([-math.sin(a), math.cos(a)])   # toepan normal, into the cabin (up and rearward)
    t = np.array([math.cos(a), math.sin(a)])    # toepan tangent, up the slope
    k, c = 657.12, 57.92
    elements = element_row(LAW_LINEAR, (k, c))
    point = 0.2 * t - 0.004 * n      # 0.2 m up the toepan, 4 mm deep
    vel = -0.1 * n + 0.05 * t        # compressing at 0.1 m/s, slipping up at 0.05 m/s
    fx, fy, fn, _, _, _ = surface_contact(point[0], point[1], vel[0], vel[1], elements, 0, surfaces,
                                       TOEPAN, 1.0, V0, V_SMOOTH)
    fn_hand = 657.12 * 0.004 + 57.92 * 0.1
    ft_hand = -1.0 * fn_hand * 0.05 / math.sqrt(0.05**2 + 0.05**2)
    assert fn == pytest.approx(fn_hand, rel=1e-12)
    assert fx == pytest.approx(fn_hand * n[0] + ft_hand * t[0], rel=1e-12)
    assert fy == pytest.approx(fn_hand * n[1] + ft_hand * t[1], rel=1e-12)
    # the same point is not in contact with the floorpan (it is above it)
    assert surface_contact(point[0], point[1], vel[0], vel[1], elements, 0, surfaces, FLOORPAN,
                           1.0, V0, V_SMOOTH)[2] == 0.0


def test_surface_table_hand_values():
    params = ModelParams()
    cab = params.cabin
    s = surface_table(params)
    # the floorpan's end and the toepan's start meet at (0, 0): both act 0.05 m past it (SPEC
    # section 5's floorpan and toepan length; the toepan's angle is calibrated, SPEC: 45 deg)
    assert (cab.floorpan_length, cab.toepan_angle_deg, cab.toepan_length) == pytest.approx(
        (0.60, 52.1, 0.3 * R2), rel=1e-15)
    assert s[FLOORPAN] == pytest.approx([-0.6, 0.0, 1.0, 0.0, 0.6, 0.0, 1.0, 0.0, 0.05, 0.0],
                                        abs=1e-15)
    c52, s52 = math.cos(math.radians(52.1)), math.sin(math.radians(52.1))
    assert s[TOEPAN] == pytest.approx([0.0, 0.0, c52, s52, 0.3 * R2, -s52, c52,
                                       0.05, 0.0, 0.0], rel=1e-14, abs=1e-15)
    # only the seat pan is the top of a block with a front face, 4 cm down
    assert list(s[:, SURF_FRONT_FACE_DEPTH]) == [0.0, 0.0, 0.04, 0.0, 0.0, 0.0]
    # the seat bight joins seat pan (start) and seat back (end); the seat back also acts
    # seat_back_extension (0.25 m) below the bight, along its own line
    assert cab.junction_margin == 0.05 and cab.seat_back_extension == 0.25
    assert (s[SEAT_PAN, 7], s[SEAT_PAN, 8], s[SEAT_BACK, 7], s[SEAT_BACK, 8]) == (
        0.05, 0.0, 0.0, 0.25)
    # the seat pan from the (calibrated) bight, SPEC section 5's 14 deg nose-up and 0.495 m
    # (the rise (0.48, 0.12) of SPEC's segment), normal up
    bx, by = cab.seat_bight
    length = math.hypot(0.48, 0.12)
    assert cab.seat_pan_length == pytest.approx(length, rel=1e-15)
    assert cab.seat_pan_angle_deg == 6.2                           # calibrated (SPEC: 14.04)
    c9, s9 = math.cos(math.radians(6.2)), math.sin(math.radians(6.2))
    assert s[SEAT_PAN, :7] == pytest.approx([bx, by, c9, s9, length, -s9, c9], rel=1e-13)
    assert math.degrees(math.atan2(0.12, 0.48)) == pytest.approx(14.0, abs=0.05)
    # seat back: top end rearward and up of the bight by its length at the (calibrated) recline
    # from vertical, ending at the bight; the normal points forward (into the cabin) and up, at
    # the recline angle above horizontal
    recline = math.radians(cab.seat_back_angle_deg)
    back_length = math.hypot(0.275, 0.589)                       # SPEC section 5's length
    assert cab.seat_back_length == pytest.approx(back_length, rel=1e-15)
    top = (bx - back_length * math.sin(recline), by + back_length * math.cos(recline))
    assert s[SEAT_BACK, :2] == pytest.approx(top, rel=1e-13)
    assert s[SEAT_BACK, 0] + s[SEAT_BACK, 4] * s[SEAT_BACK, 2] == pytest.approx(bx, rel=1e-13)
    assert s[SEAT_BACK, 1] + s[SEAT_BACK, 4] * s[SEAT_BACK, 3] == pytest.approx(by, rel=1e-13)
    nx, ny = s[SEAT_BACK, 5], s[SEAT_BACK, 6]
    assert nx > 0.85 and ny > 0.0
    assert math.degrees(math.atan2(ny, nx)) == pytest.approx(cab.seat_back_angle_deg, abs=1e-12)
    assert s[SEAT_BACK, 4] == pytest.approx(back_length, rel=1e-13)


def test_no_gap_in_the_floor_toepan_corner():
    params = ModelParams()
    surfaces = surface_table(params)
    elements = element_row(LAW_FOOT, FOOT)
    for x in np.linspace(-0.003, 0.006, 19):
        # (x, -0.004) is below the floor (y < 0) and below/behind the toepan (y < x): inside
        # the solid, so at least one surface must push it out
        total = sum(surface_contact(x, -0.004, 0.0, 0.0, elements, 0, surfaces, k, 1.0, V0,
                                    V_SMOOTH)[2] for k in (FLOORPAN, TOEPAN))
        assert total > 0.0, x


def test_heel_distance_to_the_toepan():
    surfaces = surface_table(ModelParams())
    # the calibrated 52.1 deg toepan through the origin: its x at height y is y / tan(52.1 deg),
    # so HD = y / tan(52.1 deg) - x
    cot = 1.0 / math.tan(math.radians(52.1))
    assert toepan_heel_distance(-0.1, 0.02, surfaces) == pytest.approx(0.02 * cot + 0.1,
                                                                       rel=1e-14)
    assert toepan_heel_distance(-0.25, 0.0, surfaces) == pytest.approx(0.25, rel=1e-14)
    assert toepan_heel_distance(0.1, 0.05, surfaces) == pytest.approx(0.05 * cot - 0.1,
                                                                      rel=1e-14)


# ---------------------------------------------------------------------------------------------
# Belts


def test_belt_force_tension_only():
    # anchor at the origin, body point at (3, 4) at rest: length 5
    def belt(px, py, ax, ay, rest, k, vx=0.0, vy=0.0, c=0.0, onset=0.0):
        return belt_force(px, py, vx, vy, ax, ay, rest, 0.0, k, 1.0, c, onset, 0.0)[:3]

    fx, fy, tension = belt(3.0, 4.0, 0.0, 0.0, 4.0, 100.0)
    assert tension == pytest.approx(100.0 * (5 - 4), rel=1e-14)
    assert (fx, fy) == pytest.approx((-60.0, -80.0), rel=1e-14)  # pulls toward the anchor
    assert belt(3.0, 4.0, 0.0, 0.0, 5.0, 100.0) == (0.0, 0.0, 0.0)
    assert belt(3.0, 4.0, 0.0, 0.0, 6.0, 100.0) == (0.0, 0.0, 0.0)   # slack
    assert belt(3.0, 4.0, 0.0, 0.0, 0.0, 100.0) == (0.0, 0.0, 0.0)   # not locked
    assert belt(3.0, 4.0, 0.0, 0.0, -1.0, 100.0) == (0.0, 0.0, 0.0)
    fx, fy, tension = belt(-1.0, 2.0, 1.0, 1.0, 1.0, 50.0)
    length = math.sqrt(5.0)
    assert tension == pytest.approx(50.0 * (length - 1.0), rel=1e-14)
    assert (fx, fy) == pytest.approx((tension * 2 / length, tension * -1 / length), rel=1e-14)
    # damping acts on the stretching rate (moving away from the anchor at 0.6 m/s along the
    # belt: (3, 4)/5 * v with v = (0.36, 0.48)), only while stretched, never below zero
    _, _, t_damped = belt(3.0, 4.0, 0.0, 0.0, 4.0, 100.0, 0.36, 0.48, 50.0)
    assert t_damped == pytest.approx(100.0 + 50.0 * 0.6, rel=1e-14)
    _, _, t_paying_back = belt(3.0, 4.0, 0.0, 0.0, 4.0, 100.0, -3.6, -4.8, 50.0)
    assert t_paying_back == 0.0
    assert belt(3.0, 4.0, 0.0, 0.0, 5.5, 100.0, 3.6, 4.8, 50.0) == (0.0, 0.0, 0.0)
    # with a 400 N onset the damping phases in with the spring tension: at 100 N of spring a
    # quarter of it (100 + 0.25 * 30), from 400 N on all of it (rest 1: spring 400 N)
    _, _, t_onset = belt(3.0, 4.0, 0.0, 0.0, 4.0, 100.0, 0.36, 0.48, 50.0, 400.0)
    assert t_onset == pytest.approx(100.0 + 0.25 * 50.0 * 0.6, rel=1e-14)
    _, _, t_full = belt(3.0, 4.0, 0.0, 0.0, 1.0, 100.0, 0.36, 0.48, 50.0, 400.0)
    assert t_full == pytest.approx(400.0 + 50.0 * 0.6, rel=1e-14)
    # no jump where the webbing takes up load while lengthening fast (10 m/s): a Kelvin-Voigt
    # belt (onset 0) carries 500 N a micrometre into its stretch, the phased one 6e-4 N
    jump = [belt(3.0, 4.0, 0.0, 0.0, 5.0 - 1e-6, 100.0, 6.0, 8.0, 50.0, onset)[2]
            for onset in (0.0, 100.0)]
    assert jump[0] == pytest.approx(500.0, rel=1e-6)
    assert jump[1] == pytest.approx(1e-4 + 1e-6 * 500.0, rel=1e-6)


def test_belt_hysteresis_by_hand():
    """Below its largest stretch e_max the belt follows T = k e_max - r k (e_max - e): with
    k = 100 N/m, r = 4, e_max = 1 m it carries 100 N at e = 1, 60 N at 0.9, 0 from 0.75 down,
    and above e_max it is back on the loading line T = k e."""
    def tension(stretch, max_stretch, ratio=4.0, rate=0.0, c=0.0):
        return belt_force(3.0 + stretch, 0.0, rate, 0.0, 0.0, 0.0, 3.0, max_stretch, 100.0,
                          ratio, c, 0.0, 0.0)

    assert tension(1.0, 1.0)[2] == pytest.approx(100.0, rel=1e-14)
    assert tension(0.9, 1.0)[2] == pytest.approx(60.0, rel=1e-12)
    assert tension(0.8, 1.0)[2] == pytest.approx(20.0, rel=1e-12)
    assert tension(0.75, 1.0)[:3] == (0.0, 0.0, 0.0)
    assert tension(0.5, 1.0)[:3] == (0.0, 0.0, 0.0)
    assert tension(1.2, 1.0)[2] == pytest.approx(120.0, rel=1e-14)
    assert tension(0.9, 1.0, ratio=1.0)[2] == pytest.approx(90.0, rel=1e-14)   # elastic
    assert tension(0.9, 1.0)[3] == pytest.approx(0.9, rel=1e-14)               # the stretch
    # damping only while the webbing carries load: not in the residual set
    assert tension(0.5, 1.0, rate=1.0, c=50.0)[2] == 0.0
    assert tension(0.9, 1.0, rate=1.0, c=50.0)[2] == pytest.approx(110.0, rel=1e-12)


def test_belt_strain_definition_in_the_state_derivative():
    """Lap belt: 11120 N at 15 % elongation; shoulder: 11120 N at 100 % (SPEC section 4)."""
    from brake_env.simulator.derivative import D_EXT_X, D_EXT_Y, D_LAP, D_SHOULDER, evaluate
    from brake_env.simulator.seated import initial_state

    params = ModelParams()
    y = initial_state(params)
    x, yh, th = y[0], y[1], y[2]

    def world(lx, ly):
        return np.array([x + math.cos(th) * lx - math.sin(th) * ly,
                         yh + math.sin(th) * lx + math.cos(th) * ly])

    params = params.with_restraints("hardin2004")
    lap_anchor, shoulder_anchor = np.array([-0.95, 0.10]), np.array([-1.10, 0.95])
    lap_d = lap_anchor - world(0.12, 0.10)
    sh_d = shoulder_anchor - world(0.11, 0.30)
    lap_len, sh_len = np.linalg.norm(lap_d), np.linalg.norm(sh_d)
    u = np.full(6, 0.005)
    _, free, ok = evaluate(y, u, params)
    assert ok and free[D_LAP] == 0.0 and free[D_SHOULDER] == 0.0
    _, locked, ok = evaluate(y, u, params, belt_state=(lap_len / 1.15, sh_len / 2.0))
    assert ok
    assert locked[D_LAP] == pytest.approx(11120.0, rel=1e-9)
    assert locked[D_SHOULDER] == pytest.approx(11120.0, rel=1e-9)
    belt = 11120.0 * lap_d / lap_len + 11120.0 * sh_d / sh_len
    assert locked[D_EXT_X] - free[D_EXT_X] == pytest.approx(belt[0], rel=1e-9)
    assert locked[D_EXT_Y] - free[D_EXT_Y] == pytest.approx(belt[1], rel=1e-9)
    # rest length above the current length: slack belts carry nothing
    _, slack, _ = evaluate(y, u, params, belt_state=(lap_len * 1.01, sh_len * 1.01))
    assert slack[D_LAP] == 0.0 and slack[D_SHOULDER] == 0.0


# ---------------------------------------------------------------------------------------------
# Element layout


def test_element_layout():
    params = ModelParams()
    el = element_table(params)
    seg = el[:, EL_SEG].astype(int)
    assert el.shape == (22 + 22 + 30 + 30 + 3, EL_COLUMNS)
    heel, toe, plantar = -0.0583, 0.1577, -0.0683
    span = toe - heel
    for foot in (SEG_FOOT_R, SEG_FOOT_L):
        rows = el[seg == foot]
        assert len(rows) == 22
        assert np.all(rows[:, EL_LY] == plantar)
        assert np.all(rows[:, EL_LAW] == LAW_FOOT)
        assert np.all(rows[:, EL_P1:EL_P5 + 1] == np.array(FOOT))
        assert np.all(rows[:, EL_SURFACES] == (1 << FLOORPAN) | (1 << TOEPAN))
        frac = np.sort((rows[:, EL_LX] - heel) / span)
        assert np.sum(frac < 0.3) == 8
        assert np.sum((frac > 0.3) & (frac < 0.6)) == 6
        assert np.sum(frac > 0.6) == 8
        assert frac[0] > 0.0 and frac[-1] < 1.0
        # centres of equal sub-intervals of each region
        # (the forefoot ends at 0.95 of the heel-to-toe line: calibrated, issue 24)
        expected = np.concatenate([0.3 * (np.arange(8) + 0.5) / 8,
                                   0.3 + 0.3 * (np.arange(6) + 0.5) / 6,
                                   0.6 + 0.35 * (np.arange(8) + 0.5) / 8])
        assert frac == pytest.approx(expected, abs=1e-12)
    rear = el[el[:, EL_GROUP] == GROUP_RIGHT_REARFOOT]
    assert len(rear) == 8
    assert np.all(rear[:, EL_SEG] == SEG_FOOT_R)
    assert np.all(rear[:, EL_LX] < heel + 0.3 * span)
    positions = foot_element_positions(params)
    assert sum(is_rear for _, is_rear in positions) == 8
    assert len(positions) == 22
    thigh_length = 0.245 * 1.75
    for thigh in (SEG_THIGH_R, SEG_THIGH_L):
        rows = el[seg == thigh]
        assert len(rows) == 30
        assert np.all(rows[:, EL_LX] == pytest.approx(-0.07))  # posterior offset
        ys = np.sort(rows[:, EL_LY])
        assert ys[-1] == pytest.approx(0.0, abs=1e-15)        # at the hip
        assert ys[0] == pytest.approx(-0.85 * thigh_length, rel=1e-12)
        assert np.diff(ys) == pytest.approx(np.full(29, 0.85 * thigh_length / 29), rel=1e-9)
        assert np.all(rows[:, EL_LAW] == LAW_LINEAR)
        assert np.all(rows[:, EL_P1] == 657.12) and np.all(rows[:, EL_P2] == 57.92)
        assert np.all(rows[:, EL_SURFACES] == 1 << SEAT_PAN)
    hat = el[seg == SEG_HAT]
    assert len(hat) == 3
    # L5 and T4 at the calibrated back-contact depth (SPEC section 10; SPEC section 4 had
    # (-0.09, 0.08), (-0.10, 0.40)), the published back stiffness and damping, against the seat
    # back and the seat pan (a reclining trunk lies on the seat, it does not pass under it);
    # the shoulder-blade element 0.48 m up, on the L5-T4 line (x = -0.156 - 0.01 * 0.40 / 0.32
    # = -0.1685 there) and 1 cm in front of it
    assert sorted(map(tuple, hat[:2, [EL_LX, EL_LY]])) == [(-0.166, 0.40), (-0.156, 0.08)]
    assert hat[2, EL_LX] == pytest.approx(-0.1585, rel=1e-12) and hat[2, EL_LY] == 0.48
    publication = element_table(params.with_restraints("hardin2004"))
    assert (publication[:, EL_SEG] == SEG_HAT).sum() == 2
    assert np.all(hat[:, EL_P1] == 19715.0) and np.all(hat[:, EL_P2] == 1737.5)
    assert np.all(hat[:, EL_SURFACES] == (1 << SEAT_BACK) | (1 << SEAT_PAN))
    assert np.all(hat[:, EL_LAW] == LAW_LINEAR)


def block_floor(front_face_depth):
    """floor_surface() as the top of a block whose end face (x = 1) starts that deep."""
    s = floor_surface()
    s[0, SURF_FRONT_FACE_DEPTH] = front_face_depth
    return s


def test_seat_front_face_by_hand():
    elements = element_row(LAW_LINEAR, (1000.0, 50.0))
    half_plane, block = floor_surface(), block_floor(0.03)
    # within the front-face depth the top acts as before, even 5 mm from the edge
    for py in (-0.02, -0.03):
        assert surface_contact(0.995, py, 0.1, -0.2, elements, 0, block, 0, 1.0, V0,
                               V_SMOOTH) == surface_contact(0.995, py, 0.1, -0.2, elements, 0,
                                                            half_plane, 0, 1.0, V0, V_SMOOTH)
    # 0.15 m down and 5 mm behind the end face, moving back at 0.2 m/s and up at 0.1 m/s: the
    # face pushes forward with k 0.005 + c 0.2 = 15 N, its friction opposes the upward slip
    fx, fy, fn, c_n, c_t, depth = surface_contact(0.995, -0.15, -0.2, 0.1, elements, 0, block,
                                                  0, 1.0, V0, V_SMOOTH)
    assert (fn, depth) == pytest.approx((15.0, 0.005), rel=1e-12)
    assert fx == pytest.approx(15.0, rel=1e-12)
    assert fy == pytest.approx(-15.0 * 0.1 / math.sqrt(0.1**2 + V0**2), rel=1e-12)
    # the half-plane would have pushed it up from 0.15 m deep: k 0.15 - c 0.1
    assert surface_contact(0.995, -0.15, -0.2, 0.1, elements, 0, half_plane, 0, 1.0, V0,
                           V_SMOOTH)[2] == pytest.approx(145.0, rel=1e-12)
    # deep but nearer the top than the end face: the top (the nearer face) acts
    assert surface_contact(0.5, -0.15, 0.0, 0.0, elements, 0, block, 0, 1.0, V0,
                           V_SMOOTH)[:3] == pytest.approx((0.0, 150.0, 150.0), rel=1e-12)
    # in front of the end face: nothing
    assert surface_contact(1.001, -0.15, -0.2, 0.1, elements, 0, block, 0, 1.0, V0,
                           V_SMOOTH) == (0.0,) * 6
    # the damping coefficients come back in the top's frame: c_t along x, c_n along y
    h = 1e-7
    point = (0.995, -0.15)
    fx_p = surface_contact(*point, -0.2 + h, 0.1, elements, 0, block, 0, 1.0, V0, V_SMOOTH)[0]
    fx_m = surface_contact(*point, -0.2 - h, 0.1, elements, 0, block, 0, 1.0, V0, V_SMOOTH)[0]
    fy_p = surface_contact(*point, -0.2, 0.1 + h, elements, 0, block, 0, 1.0, V0, V_SMOOTH)[1]
    fy_m = surface_contact(*point, -0.2, 0.1 - h, elements, 0, block, 0, 1.0, V0, V_SMOOTH)[1]
    assert -(fx_p - fx_m) / (2 * h) == pytest.approx(c_t, rel=1e-5) and c_t == 50.0
    assert -(fy_p - fy_m) / (2 * h) == pytest.approx(c_n, rel=1e-5)
