"""Hill-type muscle kernels (brake_env.model.muscles) against SPEC section 2.

References are independent of the code: numbers written as literal arithmetic from the SPEC's
equations and Table 1, closed-form properties (continuity, roots), central finite differences.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from brake_env.model.muscles import (
    CONST_C3,
    MUS_KSEE,
    activation_rate,
    ce_velocity,
    force_length,
    force_velocity,
    isometric_ce_length,
    muscle_state,
    muscle_table,
    musculotendon_length,
    see_force,
)
from brake_env.params import MUSCLE_NAMES, ModelParams

GUARD = 0.1  # ModelParams().muscles.ce_guard_length (checked below)
BETA = 0.001
VMAX = 10.0
A = 0.25
GMAX = 1.5
C3 = 10 * 0.25 * 0.5 / 1.25  # = 1.0

# SPEC Table 1: Fmax, L at q = 0, L_slack, L_CEopt, W, d_hip, d_knee, d_ankle
TABLE_1 = {
    "glutei": (1705, 0.271, 0.157, 0.200, 0.625, -0.062, 0.0, 0.0),
    "hamstrings": (1770, 0.383, 0.334, 0.104, 1.197, -0.072, -0.034, 0.0),
    "rectus_femoris": (663, 0.474, 0.398, 0.081, 1.443, 0.034, 0.050, 0.0),
    "vasti": (7403, 0.271, 0.223, 0.093, 0.627, 0.0, 0.042, 0.0),
    "gastrocnemius": (1639, 0.404, 0.420, 0.055, 0.888, 0.0, -0.020, -0.053),
    "soleus": (3883, 0.201, 0.245, 0.055, 1.039, 0.0, 0.0, -0.053),
}
SOLEUS = MUSCLE_NAMES.index("soleus")
GASTROC = MUSCLE_NAMES.index("gastrocnemius")


@pytest.fixture(scope="module")
def tables():
    return muscle_table(ModelParams())


def f2_reference(v: float) -> float:
    """SPEC F2 written out independently of the code under test."""
    if v <= 0.0:
        return (VMAX + v) / (VMAX - v / A)
    return (GMAX * v + C3) / (v + C3)


def f1_reference(norm_length: float, width: float) -> float:
    """SPEC F1 with the documented smoothstep guard x^2 (3 - 2x), x = l / guard, below it."""
    if norm_length <= 0.0:
        return 0.0
    f1 = max(0.0, 1.0 - ((norm_length - 1.0) / width) ** 2)
    if norm_length < GUARD:
        x = norm_length / GUARD
        f1 *= x * x * (3.0 - 2.0 * x)
    return f1


def test_constants(tables):
    _, const = tables
    m = ModelParams().muscles
    assert m.ce_guard_length == GUARD
    assert const[CONST_C3] == pytest.approx(1.0, rel=1e-15)
    assert (m.fv_a, m.fv_gmax, m.max_velocity, m.damping) == (A, GMAX, VMAX, BETA)


# ---------------------------------------------------------------------------------------------
# Force-length


@pytest.mark.parametrize("length, w, expected", [
    (1.2, 0.625, 1 - (0.2 / 0.625) ** 2),   # 0.8976
    (0.5, 0.625, 1 - (0.5 / 0.625) ** 2),   # 0.36
    (1.0, 1.443, 1.0),
    (2.1, 1.197, 1 - (1.1 / 1.197) ** 2),
    (0.3, 1.039, 1 - (0.7 / 1.039) ** 2),
    (1.5, 0.888, 1 - (0.5 / 0.888) ** 2),
])
def test_force_length_hand_values(length, w, expected):
    f1, df1 = force_length(length, w, GUARD)
    assert f1 == pytest.approx(expected, rel=1e-14)
    assert df1 == pytest.approx(-2 * (length - 1) / w**2, rel=1e-12, abs=1e-15)


def test_force_length_slope_hand_value():
    # d/dl [1 - ((l - 1)/W)^2] at l = 1.2, W = 0.625: -2 * 0.2 / 0.625^2 = -1.024
    assert force_length(1.2, 0.625, GUARD)[1] == pytest.approx(-1.024, rel=1e-13)


@pytest.mark.parametrize("length, w", [(1.7, 0.625), (0.3, 0.625), (1.625, 0.625), (0.375, 0.625),
                                  (2.5, 1.443), (3.0, 1.039), (0.0, 1.197), (-0.2, 1.443),
                                  (10.0, 0.888)])
def test_force_length_zero_outside_parabola(length, w):
    assert force_length(length, w, GUARD) == (0.0, 0.0)


def test_force_length_guard_hand_value():
    # Hamstrings W = 1.197 at l = 0.05: x = 0.5, smoothstep 0.25 * (3 - 1) = 0.5.
    f1, _ = force_length(0.05, 1.197, GUARD)
    assert f1 == pytest.approx(0.5 * (1 - (0.95 / 1.197) ** 2), rel=1e-14)
    # l = 0.02: x = 0.2, smoothstep 0.04 * 2.6 = 0.104.
    f1, _ = force_length(0.02, 1.443, GUARD)
    assert f1 == pytest.approx(0.104 * (1 - (0.98 / 1.443) ** 2), rel=1e-13)


@pytest.mark.parametrize("w", [1.197, 1.443, 1.039])
def test_force_length_guard_continuity(w):
    eps = 1e-10
    below = force_length(GUARD - eps, w, GUARD)
    above = force_length(GUARD + eps, w, GUARD)
    assert below[0] == pytest.approx(above[0], abs=1e-9)
    assert below[1] == pytest.approx(above[1], abs=1e-6)  # smoothstep has zero slope at x = 1
    # ... and it fades to zero at zero length, with zero slope
    tiny = force_length(1e-9, w, GUARD)
    assert tiny[0] < 1e-15 and abs(tiny[1]) < 1e-6


def test_force_length_derivative_matches_finite_difference():
    h = 1e-7
    for w in (0.625, 0.888, 1.039, 1.197, 1.443):
        for length in np.linspace(0.01, 2.4, 97):
            if abs(length - GUARD) < 2 * h or abs(abs(length - 1) - w) < 1e-3:
                continue
            f_plus = force_length(length + h, w, GUARD)[0]
            f_minus = force_length(length - h, w, GUARD)[0]
            fd = (f_plus - f_minus) / (2 * h)
            f1, df1 = force_length(length, w, GUARD)
            assert df1 == pytest.approx(fd, rel=1e-6, abs=1e-7), (w, length)
            assert f1 == pytest.approx(f1_reference(length, w), rel=1e-13, abs=1e-16)


# ---------------------------------------------------------------------------------------------
# Force-velocity


@pytest.mark.parametrize("v, expected", [
    (-2.0, (10 - 2) / (10 + 2 / 0.25)),     # 8/18
    (-5.0, (10 - 5) / (10 + 5 / 0.25)),     # 1/6
    (-0.5, (10 - 0.5) / (10 + 0.5 / 0.25)),
    (1.0, (1.5 * 1 + 1.0) / (1 + 1.0)),     # 1.25
    (3.0, (1.5 * 3 + 1.0) / (3 + 1.0)),     # 1.375
    (0.1, (0.15 + 1.0) / 1.1),
])
def test_force_velocity_hand_values(v, expected, tables):
    _, const = tables
    assert force_velocity(v, const)[0] == pytest.approx(expected, rel=1e-14)


def test_force_velocity_limits_and_continuity(tables):
    _, const = tables
    assert force_velocity(0.0, const)[0] == 1.0
    assert force_velocity(-10.0, const)[0] == pytest.approx(0.0, abs=1e-15)
    assert force_velocity(1e9, const)[0] == pytest.approx(1.5, rel=1e-8)
    # Slope at 0 from both sides, by hand: Vmax (1 + 1/A) / Vmax^2 = 0.5 and
    # c3 (gmax - 1) / c3^2 = 0.5; check with one-sided differences of the value.
    h = 1e-7
    left = (force_velocity(0.0, const)[0] - force_velocity(-h, const)[0]) / h
    right = (force_velocity(h, const)[0] - force_velocity(0.0, const)[0]) / h
    assert left == pytest.approx(0.5, rel=1e-5)
    assert right == pytest.approx(0.5, rel=1e-5)
    assert force_velocity(-1e-12, const)[1] == pytest.approx(0.5, rel=1e-9)
    assert force_velocity(1e-12, const)[1] == pytest.approx(0.5, rel=1e-9)
    assert force_velocity(1e-15, const)[0] == pytest.approx(1.0, abs=1e-14)
    assert force_velocity(-1e-15, const)[0] == pytest.approx(1.0, abs=1e-14)


def test_force_velocity_derivative_matches_finite_difference(tables):
    _, const = tables
    h = 1e-6
    for v in np.concatenate([np.linspace(-9.9, -0.01, 40), np.linspace(0.01, 50.0, 40)]):
        fd = (force_velocity(v + h, const)[0] - force_velocity(v - h, const)[0]) / (2 * h)
        assert force_velocity(v, const)[1] == pytest.approx(fd, rel=1e-6), v
        assert force_velocity(v, const)[0] == pytest.approx(f2_reference(v), rel=1e-14)


# ---------------------------------------------------------------------------------------------
# Series elastic element


def test_see_stiffness_table(tables):
    table, _ = tables
    for i, name in enumerate(MUSCLE_NAMES):
        fmax, _, slack = TABLE_1[name][:3]
        assert table[i, MUS_KSEE] == pytest.approx(fmax / (0.04 * slack) ** 2, rel=1e-14), name
    # soleus by hand: 3883 / (0.04 * 0.245)^2 = 3883 / 9.604e-5 N/m^2
    assert table[SOLEUS, MUS_KSEE] == pytest.approx(3883 / 9.604e-5, rel=1e-12)


def test_see_force_hand_values(tables):
    table, _ = tables
    k = table[SOLEUS, MUS_KSEE]
    # 4 % strain gives Fmax
    force, stiffness = see_force(0.245 * 1.04, 0.245, k)
    assert force == pytest.approx(3883.0, rel=1e-12)
    assert stiffness == pytest.approx(2 * 3883.0 / (0.04 * 0.245), rel=1e-12)
    # 2 % strain gives Fmax / 4
    assert see_force(0.245 * 1.02, 0.245, k)[0] == pytest.approx(3883.0 / 4, rel=1e-12)
    # slack: no force, no stiffness
    assert see_force(0.245, 0.245, k) == (0.0, 0.0)
    assert see_force(0.2, 0.245, k) == (0.0, 0.0)
    # every muscle: F = Fmax at 4 % strain
    for i, name in enumerate(MUSCLE_NAMES):
        fmax, _, slack = TABLE_1[name][:3]
        assert see_force(slack * 1.04, slack, table[i, MUS_KSEE])[0] == pytest.approx(fmax,
                                                                                    rel=1e-12)


# ---------------------------------------------------------------------------------------------
# CE velocity (closed form root)


def _residual_scale(g, f):
    return max(f, g, 1e-3)


def test_ce_velocity_solves_the_force_balance(tables):
    _, const = tables
    rng = np.random.default_rng(20240611)
    n = 10_000
    g = rng.uniform(0.0, 1.0, n)
    f = rng.uniform(0.0, 1.8, n)
    g[:500] = 0.0                                      # zero activation
    g[500:1500] = 0.005 * rng.uniform(0.0, 1.0, 1000)  # activation floor times F1
    f[1500:1600] = g[1500:1600]                        # isometric
    f[1600:1700] = 0.0                                 # slack tendon
    g[1700:1750] = 1.0
    f[1750:1800] = 1.8
    f[1800:1850] = g[1800:1850] * (1 + 1e-12)          # nearly isometric, both branches
    f[1850:1900] = g[1850:1900] * (1 - 1e-12)
    worst = 0.0
    for gi, fi in zip(g, f, strict=True):
        v = ce_velocity(gi, fi, const)
        residual = gi * f2_reference(v) + BETA * v - fi
        worst = max(worst, abs(residual) / _residual_scale(gi, fi))
        if fi < gi:
            assert v < 0.0
        elif fi > gi:
            assert v > 0.0
        assert v > -VMAX  # shortening never reaches Vmax (F2 = 0 there)
    assert worst < 1e-12, worst


def test_ce_velocity_hand_values(tables):
    _, const = tables
    # g = 0: beta v = f  ->  v = f / beta
    assert ce_velocity(0.0, 0.7, const) == pytest.approx(0.7 / 0.001, rel=1e-13)
    # f = g: v = 0
    assert ce_velocity(0.4, 0.4, const) == 0.0
    # g = 1, f = 0: (10 + v)/(10 - 4 v) = -0.001 v, i.e. 10 + v = -0.01 v + 0.004 v^2, so
    # 0.004 v^2 - 1.01 v - 10 = 0 with the root in (-10, 0) (about -9.54):
    v_hand = (1.01 - math.sqrt(1.01**2 + 4 * 0.004 * 10)) / (2 * 0.004)
    assert ce_velocity(1.0, 0.0, const) == pytest.approx(v_hand, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# muscle_state derivatives


@pytest.mark.parametrize("i, length_mt, length_ce, activation", [
    (SOLEUS, 0.29, 0.040, 0.5),         # shortening
    (SOLEUS, 0.30, 0.045, 0.1),         # lengthening (tendon force above a F1)
    (GASTROC, 0.50, 0.070, 1.0),
    (0, 0.40, 0.230, 0.3),              # glutei
    (3, 0.33, 0.100, 0.005),            # vasti at the activation floor
    (1, 0.46, 0.110, 0.8),              # hamstrings
])
def test_muscle_state_derivatives_match_finite_differences(tables, i, length_mt, length_ce,
                                                           activation):
    table, const = tables
    force, rate, drate_dce, stiffness, drate_dmt = muscle_state(i, length_mt, length_ce,
                                                                activation, table, const)
    assert force > 0.0
    assert abs(rate) > 1e-6  # away from v = 0, where F2 has a kink in its second derivative
    h = 1e-8
    plus = muscle_state(i, length_mt, length_ce + h, activation, table, const)
    minus = muscle_state(i, length_mt, length_ce - h, activation, table, const)
    assert drate_dce == pytest.approx((plus[1] - minus[1]) / (2 * h), rel=1e-5)
    plus = muscle_state(i, length_mt + h, length_ce, activation, table, const)
    minus = muscle_state(i, length_mt - h, length_ce, activation, table, const)
    assert drate_dmt == pytest.approx((plus[1] - minus[1]) / (2 * h), rel=1e-5)
    assert stiffness == pytest.approx((plus[0] - minus[0]) / (2 * h), rel=1e-6)
    # the rate is in m/s: v (L_CEopt/s) times L_CEopt
    lopt = TABLE_1[MUSCLE_NAMES[i]][3]
    fmax = TABLE_1[MUSCLE_NAMES[i]][0]
    g = activation * f1_reference(length_ce / lopt, TABLE_1[MUSCLE_NAMES[i]][4])
    v = rate / lopt
    assert g * f2_reference(v) + BETA * v == pytest.approx(force / fmax, rel=1e-10, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# Isometric initial CE length


@pytest.fixture(scope="module")
def seated_q():
    from brake_env.simulator.seated import initial_posture

    return initial_posture(ModelParams())


@pytest.mark.parametrize("activation", [0.005, 1.0])
@pytest.mark.parametrize("i", range(6))
def test_isometric_ce_length_gives_zero_velocity(tables, seated_q, i, activation):
    table, const = tables
    q = seated_q
    name = MUSCLE_NAMES[i]
    fmax, _, slack, lopt, width = TABLE_1[name][:5]
    length_mt = musculotendon_length(i, q[3], q[4], q[5], table, const)
    length_ce = isometric_ce_length(i, length_mt, activation, table, const)
    assert 0.0 < length_ce < length_mt - slack, (name, length_mt, length_ce)
    # independent evaluation of the two forces
    stretch = length_mt - length_ce - slack
    f_see = fmax / (0.04 * slack) ** 2 * stretch**2 / fmax
    g = activation * f1_reference(length_ce / lopt, width)
    assert f_see > 0.0  # taut-SEE root
    assert abs(ce_velocity(g, f_see, const)) < 1e-9, (name, g, f_see)
    assert abs(muscle_state(i, length_mt, length_ce, activation, table, const)[1]) < 1e-9 * lopt


@pytest.mark.parametrize("activation", [0.005, 1.0])
def test_isometric_ce_length_positive_with_slack_tendon(tables, activation):
    table, const = tables
    length_ce = isometric_ce_length(SOLEUS, 0.2, activation, table, const)
    assert 0.0 < length_ce <= 0.2


def ankle_reference(params: ModelParams) -> float:
    """The ankle reference of the length table (rad), SPEC section 2's switch: pi/2 measures
    the ankle angle from a foot in line with the shank; a calibrated angle after SPEC
    section 10 (``ankle_reference_deg``), else the boolean ``ankle_length_offset``."""
    m = params.muscles
    if hasattr(m, "ankle_reference_deg"):
        return math.radians(m.ankle_reference_deg)
    return 0.5 * math.pi if m.ankle_length_offset else 0.0


def achilles_force_by_hand(state: np.ndarray, params: ModelParams) -> np.ndarray:
    """F_AT = F_SEE(gastrocnemius) + F_SEE(soleus) of states (n, 30), SPEC section 2 written
    out with Table 1: L_MT = L_muscle - d_knee phi_knee - d_ankle (phi_ankle + reference),
    L_SEE = L_MT - L_CE (state[18:24]), F_SEE = Fmax / (0.04 L_slack)^2 (L_SEE - L_slack)^2 when
    taut, else 0."""
    state = np.atleast_2d(state)
    knee, ankle = state[:, 4], state[:, 5]
    total = np.zeros(len(state))
    for name in ("gastrocnemius", "soleus"):
        fmax, l_muscle, slack, _, _, d_hip, d_knee, d_ankle = TABLE_1[name]
        assert d_hip == 0.0
        length_mt = l_muscle - d_knee * knee - d_ankle * (ankle + ankle_reference(params))
        stretch = length_mt - state[:, 18 + MUSCLE_NAMES.index(name)] - slack
        total += np.where(stretch > 0.0, fmax / (0.04 * slack) ** 2 * stretch**2, 0.0)
    return total


def test_achilles_tendon_force_of_a_trial_equals_the_see_law_by_hand():
    """The Achilles tendon force a trial reports (diagnostics F_AT, its crash peak) against the
    SEE law evaluated by hand from the recorded state (joint angles and CE lengths)."""
    from brake_env import simulate_trial
    from brake_env.simulator.derivative import D_F_AT, D_MUSCLE

    params = ModelParams()
    result = simulate_trial(np.array([0.1, 0.1, 0.1, 0.3, 0.6, 0.6]), record=True)
    assert not result.unstable
    rec = result.record
    i = rec.impact_index
    by_hand = achilles_force_by_hand(rec.state, params)
    assert rec.time[i] == pytest.approx(3.0, abs=1e-12)
    # At impact (the state the crash starts from) and at the largest recorded crash force.
    k = i + int(np.argmax(by_hand[i:]))
    assert by_hand[k] > 1000.0                    # a taut tendon: not comparing zeros
    for j in (i, k):
        assert rec.diagnostics[j, D_F_AT] == pytest.approx(by_hand[j], rel=1e-9, abs=1e-9)
        assert rec["F_AT"][j] == pytest.approx(
            rec["force_gastrocnemius"][j] + rec["force_soleus"][j], rel=1e-12, abs=1e-12)
    # Every recorded state, braking and crash, slack phases (F = 0) included.
    assert np.count_nonzero(by_hand > 100.0) > 100
    np.testing.assert_allclose(rec.diagnostics[:, D_F_AT], by_hand, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(rec.diagnostics[:, D_MUSCLE + GASTROC]
                               + rec.diagnostics[:, D_MUSCLE + SOLEUS], by_hand, rtol=1e-9,
                               atol=1e-6)
    # The crash peak: at least every recorded crash state, within 1 % of their maximum.
    crash = by_hand[i + 1:]
    assert result.peaks["F_AT"] >= crash.max() * (1 - 1e-12)
    assert result.peaks["F_AT"] == pytest.approx(crash.max(), rel=0.01)


def test_achilles_force_at_full_activation_is_a_few_kn(tables, seated_q):
    # SPEC section 2: with the pi/2 ankle reference, the Achilles tendon carries a few kN at full
    # activation in a braking posture.  The kernel's force is checked against the SEE law by hand
    # at the isometric CE lengths (their zero velocity is checked above).
    table, const = tables
    q = seated_q
    state = np.zeros(30)
    state[:9] = q
    total = 0.0
    for i in (GASTROC, SOLEUS):
        length_mt = musculotendon_length(i, q[3], q[4], q[5], table, const)
        state[18 + i] = isometric_ce_length(i, length_mt, 1.0, table, const)
        total += muscle_state(i, length_mt, state[18 + i], 1.0, table, const)[0]
    assert total == pytest.approx(achilles_force_by_hand(state, ModelParams())[0], rel=1e-12)
    print(f"Achilles tendon force at full activation, seated posture: {total:.0f} N")
    assert 1000.0 < total < 6000.0


# ---------------------------------------------------------------------------------------------
# Activation dynamics


@pytest.mark.parametrize("u, a, expected, slope", [
    (0.5, 0.2, (0.5 - 0.2) * (0.5 / 0.01 + 0.5 / 0.04), -(0.5 / 0.01 + 0.5 / 0.04)),  # 18.75
    (1.0, 0.005, 0.995 * 100.0, -100.0),
    (0.005, 1.0, -0.995 * (0.005 / 0.01 + 0.995 / 0.04), -(0.005 / 0.01 + 0.995 / 0.04)),
    (0.3, 0.3, 0.0, -(0.3 / 0.01 + 0.7 / 0.04)),
])
def test_activation_rate_hand_values(tables, u, a, expected, slope):
    _, const = tables
    rate, drate = activation_rate(u, a, const)
    assert rate == pytest.approx(expected, rel=1e-14, abs=1e-14)
    assert drate == pytest.approx(slope, rel=1e-14)


# ---------------------------------------------------------------------------------------------
# Musculotendon length


@pytest.mark.parametrize("reference_deg", [None, 90.0])
def test_musculotendon_length_hand_values(reference_deg):
    """Table 1 written out, L_MT = L_muscle - sum d phi with the ankle angle measured from the
    ankle reference: the calibrated default (61.1 deg, SPEC section 10) and SPEC section 2's
    +90 deg (a foot in line with the shank)."""
    params = ModelParams()
    if reference_deg is None:
        assert params.muscles.ankle_reference_deg == 61.1
        reference = math.radians(61.1)
    else:
        params = params.replace(muscles={"ankle_reference_deg": reference_deg})
        reference = math.pi / 2
    table, const = muscle_table(params)
    hip, knee, ankle = 0.3, -0.5, 0.2
    expected = {
        "glutei": 0.271 + 0.062 * 0.3,
        "hamstrings": 0.383 + 0.072 * 0.3 + 0.034 * (-0.5),
        "rectus_femoris": 0.474 - 0.034 * 0.3 - 0.050 * (-0.5),
        "vasti": 0.271 - 0.042 * (-0.5),
        "gastrocnemius": 0.404 + 0.020 * (-0.5) + 0.053 * (0.2 + reference),
        "soleus": 0.201 + 0.053 * (0.2 + reference),
    }
    for i, name in enumerate(MUSCLE_NAMES):
        got = musculotendon_length(i, hip, knee, ankle, table, const)
        assert got == pytest.approx(expected[name], rel=1e-14), name
    # neutral posture: soleus 0.201 + 0.053 reference (0.28425 at pi/2, 0.25752 at 61.1 deg),
    # longer than its slack length 0.245
    neutral = musculotendon_length(SOLEUS, 0.0, 0.0, 0.0, table, const)
    assert neutral == pytest.approx(0.201 + 0.053 * reference, rel=1e-14)
    assert neutral > 0.245


def test_without_ankle_offset_ankle_muscles_are_slack_at_neutral(seated_q):
    params = ModelParams().replace(muscles={"ankle_reference_deg": 0.0})
    table, const = muscle_table(params)
    # Literal table: L = L0 - sum d phi; at neutral L = L0 < L_slack for both ankle muscles.
    assert musculotendon_length(SOLEUS, 0.0, 0.0, 0.0, table, const) == pytest.approx(0.201)
    assert musculotendon_length(GASTROC, 0.0, 0.0, 0.0, table, const) == pytest.approx(0.404)
    assert musculotendon_length(SOLEUS, 0.1, -0.3, 0.2, table, const) == pytest.approx(
        0.201 + 0.053 * 0.2, rel=1e-14)
    q = seated_q
    for i in (GASTROC, SOLEUS):
        slack = TABLE_1[MUSCLE_NAMES[i]][2]
        for hip, knee, ankle in ((0.0, 0.0, 0.0), (q[3], q[4], q[5])):
            length_mt = musculotendon_length(i, hip, knee, ankle, table, const)
            assert length_mt < slack
            for length_ce in (0.2 * length_mt, 0.01, 0.05):
                assert muscle_state(i, length_mt, length_ce, 1.0, table, const)[0] == 0.0
    # the other muscles do not depend on the switch
    default_table, default_const = muscle_table(ModelParams())
    for i in range(4):
        assert musculotendon_length(i, 0.4, -0.6, 0.3, table, const) == musculotendon_length(
            i, 0.4, -0.6, 0.3, default_table, default_const)
