"""Passive joint moments (brake_env.model.passive) against SPEC section 3.

References: the SPEC's printed check values of the Riener & Edrich (1999) model, the model's
equations written out here, the SPEC's sign mapping, and sign/continuity properties of the
range-of-motion stops.
"""

from __future__ import annotations

import math

import pytest

from brake_env.model.passive import passive_moments, passive_table, riener_edrich
from brake_env.params import ModelParams

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def table():
    return passive_table(ModelParams())


def re_reference(ph, pk, pa):
    """Riener & Edrich (1999) as printed in SPEC section 3 (deg in, N m out, their signs)."""
    m_h = math.exp(1.4655 - 0.0034 * pk - 0.0750 * ph) - math.exp(1.3403 - 0.0226 * pk
                                                                  + 0.0305 * ph) + 8.072
    m_k = (math.exp(1.800 - 0.0460 * pa - 0.0352 * pk + 0.0217 * ph)
           - math.exp(-3.971 - 0.0004 * pa + 0.0495 * pk - 0.0128 * ph) - 4.820
           + math.exp(2.220 - 0.150 * pk))
    m_a = (math.exp(2.1016 - 0.0843 * pa - 0.0176 * pk)
           - math.exp(-7.9763 + 0.1949 * pa + 0.0008 * pk) - 1.792)
    return m_h, m_k, m_a


@pytest.mark.parametrize("angles, expected, tol", [
    ((0.0, 0.0, 0.0), (8.58, 10.42, 6.39), 0.005),
    ((82.0, 76.0, 22.0), (-0.28, -4.20, -1.48), 0.005),
    ((90.0, 0.0, 0.0), (-51.4, 47.0, 6.39), None),
])
def test_riener_edrich_spec_check_values(angles, expected, tol):
    got = riener_edrich(*angles)
    # printed precision: 2 decimals (half a unit = 0.005), except -51.4 and 47.0 (1 decimal)
    tols = (tol, tol, tol) if tol is not None else (0.05, 0.05, 0.005)
    for g, e, t in zip(got, expected, tols, strict=True):
        assert g == pytest.approx(e, abs=t + 1e-12)


def test_riener_edrich_matches_equations_on_a_grid():
    for ph in (-20.0, 0.0, 45.0, 100.0, 150.0):
        for pk in (-4.0, 10.0, 60.0, 120.0):
            for pa in (-50.0, -10.0, 0.0, 30.0, 55.0):
                got = riener_edrich(ph, pk, pa)
                ref = re_reference(ph, pk, pa)
                for g, r in zip(got, ref, strict=True):
                    assert g == pytest.approx(r, rel=1e-13, abs=1e-12), (ph, pk, pa)


def test_passive_moments_spec_check_point_in_model_convention(table):
    # Clinical (82, 76, 22) = hip flexion 82, knee flexion 76, plantarflexion 22 deg, i.e. model
    # angles hip = +82 deg, knee = -76 deg, ankle = -22 deg.  M = (-0.28, -4.20, -1.48) ->
    # tau = (M_H, -M_K, -M_A) = (-0.28, +4.20, +1.48).
    tau = passive_moments(82 * DEG, -76 * DEG, -22 * DEG, 0.0, 0.0, 0.0, table)
    assert tau[0] == pytest.approx(-0.28, abs=0.0051)
    assert tau[1] == pytest.approx(4.20, abs=0.0051)
    assert tau[2] == pytest.approx(1.48, abs=0.0051)


@pytest.mark.parametrize("hip_deg, knee_deg, ankle_deg", [
    (30.0, -40.0, 10.0),    # dorsiflexed ankle: phi_A = -10
    (80.0, -70.0, -15.0),
    (-10.0, -5.0, 25.0),
    (120.0, -130.0, -40.0),
])
def test_passive_moments_convention_mapping(table, hip_deg, knee_deg, ankle_deg):
    m_h, m_k, m_a = re_reference(hip_deg, -knee_deg, -ankle_deg)
    tau = passive_moments(hip_deg * DEG, knee_deg * DEG, ankle_deg * DEG, 0.0, 0.0, 0.0, table)
    assert tau[0] == pytest.approx(m_h, rel=1e-12)
    assert tau[1] == pytest.approx(-m_k, rel=1e-12)
    assert tau[2] == pytest.approx(-m_a, rel=1e-12)


def test_passive_damping(table):
    angles = (40 * DEG, -60 * DEG, -5 * DEG)
    rates = (1.0, -2.0, 0.5)
    still = passive_moments(*angles, 0.0, 0.0, 0.0, table)
    moving = passive_moments(*angles, *rates, table)
    for s, m, r in zip(still, moving, rates, strict=True):
        assert m - s == pytest.approx(-0.5 * r, rel=1e-12)
    # also outside the range of motion
    far = (170 * DEG, 10 * DEG, 70 * DEG)
    still = passive_moments(*far, 0.0, 0.0, 0.0, table)
    moving = passive_moments(*far, *rates, table)
    for s, m, r in zip(still, moving, rates, strict=True):
        assert m - s == pytest.approx(-0.5 * r, rel=1e-9)


def test_elastic_switch_off_leaves_only_damping():
    p = ModelParams()
    if not hasattr(p.passive, "elastic"):
        pytest.skip("no passive.elastic switch")
    off = passive_table(p.replace(passive={"elastic": False}))
    tau = passive_moments(150 * DEG, 20 * DEG, -90 * DEG, 1.0, -2.0, 0.5, off)
    assert tau == pytest.approx((-0.5, 1.0, -0.25), rel=1e-14)


# index of the moment, model angle (deg) far outside the range, expected sign of the moment
FAR_CASES = [
    (1, (45.0, 60.0, 0.0), -1),       # knee hyperextended 60 deg: push back into flexion
    (1, (45.0, 10.0, 0.0), -1),
    (1, (45.0, -200.0, 0.0), +1),     # knee flexed beyond 160 deg: push toward extension
    (2, (45.0, -60.0, 100.0), -1),    # ankle dorsiflexed 100 deg: push toward plantarflexion
    (2, (45.0, -60.0, -100.0), +1),   # ankle plantarflexed 100 deg: push toward dorsiflexion
    (2, (45.0, -60.0, 3000.0), -1),
    (0, (200.0, -60.0, 0.0), -1),     # hip flexed 200 deg: push toward extension
    (0, (-90.0, -60.0, 0.0), +1),     # hip hyperextended 90 deg: push toward flexion
    (0, (200.0, 60.0, 100.0), -1),    # all three out at once
    (1, (200.0, 60.0, 100.0), -1),
    (2, (200.0, 60.0, 100.0), -1),
]


@pytest.mark.parametrize("joint, angles_deg, sign", FAR_CASES)
def test_far_outside_range_is_finite_and_restoring(table, joint, angles_deg, sign):
    angles = [a * DEG for a in angles_deg]
    tau = passive_moments(*angles, 0.0, 0.0, 0.0, table)
    assert all(math.isfinite(t) for t in tau)
    assert sign * tau[joint] > 0.0, tau
    # and it grows as the joint goes further out
    further = list(angles)
    further[joint] += sign * (-5 * DEG)
    tau2 = passive_moments(*further, 0.0, 0.0, 0.0, table)
    assert sign * tau2[joint] > sign * tau[joint]


def test_stop_hand_value(table):
    # 0.1 rad beyond the knee's +5 deg limit: the exponentials are held at the limit and the
    # quadratic stop adds -30000 * 0.1^2 = -300 N m (PassiveParams.stop_stiffness default).
    assert ModelParams().passive.stop_stiffness == 30000.0
    hip, ankle = 45.0, -10.0
    knee = 5 * DEG + 0.1
    _, m_k, _ = re_reference(hip, -5.0, -ankle)
    tau = passive_moments(hip * DEG, knee, ankle * DEG, 0.0, 0.0, 0.0, table)
    assert tau[1] == pytest.approx(-m_k - 30000.0 * 0.1**2, rel=1e-12)


@pytest.mark.parametrize("joint, limit_deg, outward", [(0, -30.0, -1), (0, 160.0, +1),
                                                       (1, -160.0, -1), (1, 5.0, +1),
                                                       (2, -60.0, -1), (2, 60.0, +1)])
def test_continuous_at_range_limits(table, joint, limit_deg, outward):
    base = [45 * DEG, -60 * DEG, -10 * DEG]
    for eps in (1e-9, 1e-6):
        inside = list(base)
        outside = list(base)
        inside[joint] = limit_deg * DEG - outward * eps
        outside[joint] = limit_deg * DEG + outward * eps
        t_in = passive_moments(*inside, 0.0, 0.0, 0.0, table)
        t_out = passive_moments(*outside, 0.0, 0.0, 0.0, table)
        for a, b in zip(t_in, t_out, strict=True):
            # the Riener & Edrich slopes near the limits are below 1e4 N m/rad (ankle at +60
            # deg: 0.0843 /deg * 445 N m = 2.1e3 N m/rad)
            assert a == pytest.approx(b, abs=1e4 * eps + 1e-9)
        assert -outward * t_out[joint] >= -outward * t_in[joint] - 1e4 * eps
