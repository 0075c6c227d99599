"""Tests of the Eq. 2 risk map: design and Table 4 map (brake_env.risk), OLS fit
(agents.regression), flags and injury references (brake_env.injury)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from agents.regression import fit
from brake_env.injury import (
    CALCANEAL_FRACTURE_THRESHOLD_N,
    DORSIFLEXION_INJURY_DEG,
    ankle_injury_probability,
)
from brake_env.risk import (
    COEFFICIENT_NAMES,
    OUTPUTS,
    ForceFit,
    RiskMap,
    design_matrix,
    paper_risk_map,
)

# Table 4 re-typed independently from SPEC section 8, as (value, standard error) per coefficient
# in the order a0, b1, b2, b3, c12, c13, c23, c11, c22, c33.
TABLE4 = {
    "F_RF": [
        (1.741e3, 0.764e3), (3.184e0, 0.852e0), (-1.962e4, 0.135e4), (7.539e0, 14.063e0),
        (5.903e0, 0.755e0), (4.668e-2, 0.752e-2), (2.327e1, 1.198e1), (-1.022e-3, 0.276e-3),
        (3.867e4, 0.229e4), (2.328e-1, 0.663e-1),
    ],
    "F_CF": [
        (-1.257e4, 0.123e4), (1.286e1, 0.137e1), (-3.617e4, 0.216e4), (-3.120e2, 0.226e2),
        (1.509e1, 0.121e1), (1.750e-1, 0.121e-1), (-5.547e2, 0.192e2), (9.970e-4, 4.430e-4),
        (-8.603e4, 0.367e4), (-1.494e0, 0.106e0),
    ],
    "F_AJ": [
        (-1.195e4, 0.101e4), (1.564e1, 0.112e1), (-1.526e3, 1.779e3), (-2.421e2, 0.186e2),
        (-8.310e0, 0.997e0), (1.226e-1, 0.099e-1), (-5.119e2, 0.158e2), (-1.337e-3, 0.364e-3),
        (-1.423e5, 0.030e5), (-1.186e0, 0.087e0),
    ],
}
TRUE_COEFFICIENTS = {name: np.array([v for v, _ in rows]) for name, rows in TABLE4.items()}


def synthetic_trials(
    n: int, noise_sd: float, seed: int = 0, coefficients: dict | None = None
) -> pd.DataFrame:
    """Trials over the domain of validity with outputs from known Eq. 2 coefficients."""
    coefficients = TRUE_COEFFICIENTS if coefficients is None else coefficients
    rng = np.random.default_rng(seed)
    bf = rng.uniform(100.0, 1200.0, n)
    hd = rng.uniform(0.0, 0.25, n)
    ka = rng.uniform(-110.0, -40.0, n)
    data = {"pedal_force": bf, "heel_distance": hd, "knee_angle": ka}
    for name in OUTPUTS:
        c = coefficients[name]
        # Written out term by term so the test does not rely on design_matrix's column order.
        exact = (
            c[0] + c[1] * bf + c[2] * hd + c[3] * ka + c[4] * bf * hd + c[5] * bf * ka
            + c[6] * hd * ka + c[7] * bf**2 + c[8] * hd**2 + c[9] * ka**2
        )
        data[name] = exact + rng.normal(0.0, noise_sd, n)
    data["accepted"] = np.ones(n, dtype=bool)
    data["unstable"] = np.zeros(n, dtype=bool)
    return pd.DataFrame(data)


# --- design matrix and published map ------------------------------------------------------------


def test_design_matrix_columns_in_publication_order() -> None:
    x = design_matrix(2.0, 3.0, 5.0)
    assert x.shape == (1, 10)
    np.testing.assert_array_equal(x[0], [1, 2, 3, 5, 6, 10, 15, 4, 9, 25])


def test_design_matrix_broadcasts_and_flattens() -> None:
    x = design_matrix(np.array([[1.0], [2.0]]), np.array([10.0, 20.0, 30.0]), -1.0)
    assert x.shape == (6, 10)
    np.testing.assert_array_equal(x[:, 1], [1, 1, 1, 2, 2, 2])
    np.testing.assert_array_equal(x[:, 2], [10, 20, 30, 10, 20, 30])
    np.testing.assert_array_equal(x[:, 3], -1.0)


def test_paper_map_matches_table4() -> None:
    risk_map = paper_risk_map()
    assert risk_map.source == "Hardin et al. 2004, Table 4"
    for name, rows in TABLE4.items():
        np.testing.assert_array_equal(risk_map[name].coefficients, [v for v, _ in rows])
        np.testing.assert_array_equal(risk_map[name].standard_errors, [s for _, s in rows])
        assert not risk_map[name].is_fitted
    assert risk_map["F_RF"].coefficients[0] == 1741.0
    assert risk_map["F_RF"].standard_errors[0] == 764.0


def test_coefficient_table_layout() -> None:
    table = paper_risk_map().coefficient_table()
    assert list(table.index) == list(COEFFICIENT_NAMES)
    assert list(table.columns) == ["F_RF", "F_RF_se", "F_CF", "F_CF_se", "F_AJ", "F_AJ_se"]
    assert table.loc["c22", "F_AJ"] == -1.423e5
    assert table.loc["c22", "F_AJ_se"] == 0.030e5
    assert table.loc["c11", "F_CF"] == 9.970e-4


def test_published_prediction_by_hand() -> None:
    p = paper_risk_map().predict(500.0, 0.1, -76.0)
    bf, hd, ka = 500.0, 0.1, -76.0
    f_cf = (
        -1.257e4 + 1.286e1 * 500 + (-3.617e4) * 0.1 + (-3.120e2) * (-76)
        + 1.509e1 * 500 * 0.1 + 1.750e-1 * 500 * (-76) + (-5.547e2) * 0.1 * (-76)
        + 9.970e-4 * 500**2 + (-8.603e4) * 0.1**2 + (-1.494e0) * (-76) ** 2
    )
    # Same sum evaluated in mental arithmetic, term by term:
    # -12570 + 6430 - 3617 + 23712 + 754.5 - 6650 + 4215.72 + 249.25 - 860.3 - 8629.344
    assert f_cf == pytest.approx(3034.826, abs=1e-9)
    assert float(p.F_CF) == pytest.approx(f_cf, rel=1e-12)
    f_rf = (
        1.741e3 + 3.184e0 * bf + (-1.962e4) * hd + 7.539e0 * ka + 5.903e0 * bf * hd
        + 4.668e-2 * bf * ka + 2.327e1 * hd * ka + (-1.022e-3) * bf**2 + 3.867e4 * hd**2
        + 2.328e-1 * ka**2
    )
    f_aj = (
        -1.195e4 + 1.564e1 * bf + (-1.526e3) * hd + (-2.421e2) * ka + (-8.310e0) * bf * hd
        + 1.226e-1 * bf * ka + (-5.119e2) * hd * ka + (-1.337e-3) * bf**2
        + (-1.423e5) * hd**2 + (-1.186e0) * ka**2
    )
    assert float(p.F_RF) == pytest.approx(f_rf, rel=1e-12)
    assert float(p.F_AJ) == pytest.approx(f_aj, rel=1e-12)
    assert f_rf == pytest.approx(618.3468, abs=1e-9)
    assert f_aj == pytest.approx(4325.554, abs=1e-9)
    assert not p.outside_domain
    assert not any(bool(v) for v in p.negative.values())


# --- flags --------------------------------------------------------------------------------------


def test_negative_prediction_is_flagged_and_reported_as_zero() -> None:
    # Corner of the domain (BF 100 N, HD 0.25 m, KA -40 deg): light braking, heel far from the
    # toepan, extended knee. Hand-computed F_AJ from Table 4:
    f_aj_raw = (
        -1.195e4 + 1.564e1 * 100 + (-1.526e3) * 0.25 + (-2.421e2) * (-40)
        + (-8.310e0) * 100 * 0.25 + 1.226e-1 * 100 * (-40) + (-5.119e2) * 0.25 * (-40)
        + (-1.337e-3) * 100**2 + (-1.423e5) * 0.25**2 + (-1.186e0) * (-40) ** 2
    )
    assert f_aj_raw == pytest.approx(-7467.37, abs=1e-9)
    p = paper_risk_map().predict(100.0, 0.25, -40.0)
    assert float(p.raw["F_AJ"]) == pytest.approx(f_aj_raw, rel=1e-12)
    assert bool(p.negative["F_AJ"])
    assert float(p.F_AJ) == 0.0
    assert not p.outside_domain  # the corner itself is inside (bounds inclusive)


def test_negative_flags_over_domain_grid() -> None:
    bf, hd, ka = np.meshgrid(
        np.linspace(100, 1200, 12), np.linspace(0, 0.25, 6), np.linspace(-110, -40, 8),
        indexing="ij",
    )
    p = paper_risk_map().predict(bf, hd, ka)
    assert p.F_AJ.shape == bf.shape
    for name in OUTPUTS:
        raw = p.raw[name]
        np.testing.assert_array_equal(p.negative[name], raw < 0)
        np.testing.assert_array_equal(getattr(p, name), np.maximum(raw, 0.0))
    # The published quadratic does go negative inside its own domain; make sure we saw it.
    assert p.negative["F_AJ"].any() and not p.negative["F_AJ"].all()
    assert not p.outside_domain.any()


@pytest.mark.parametrize(
    ("bf", "hd", "ka", "outside"),
    [
        (100.0, 0.0, -110.0, False),
        (1200.0, 0.25, -40.0, False),
        (600.0, 0.1, -75.0, False),
        (99.9, 0.1, -75.0, True),
        (1200.1, 0.1, -75.0, True),
        (600.0, -0.001, -75.0, True),
        (600.0, 0.2501, -75.0, True),
        (600.0, 0.1, -110.1, True),
        (600.0, 0.1, -39.9, True),
        (600.0, 0.1, 75.0, True),  # knee extension sign: outside
        (np.nan, 0.1, -75.0, True),
    ],
)
def test_domain_flags(bf: float, hd: float, ka: float, outside: bool) -> None:
    assert bool(paper_risk_map().predict(bf, hd, ka).outside_domain) is outside


def test_outside_domain_still_predicts() -> None:
    p = paper_risk_map().predict(1500.0, 0.1, -75.0)
    assert bool(p.outside_domain)
    assert np.isfinite(p.raw["F_CF"])


# --- broadcasting and output containers ---------------------------------------------------------


def test_predict_broadcasts_like_pointwise_calls() -> None:
    risk_map = paper_risk_map()
    bf = np.array([[200.0], [700.0], [1100.0]])
    hd = np.array([0.0, 0.05, 0.15, 0.3])
    p = risk_map.predict(bf, hd, -80.0)
    assert p.F_CF.shape == (3, 4)
    assert p.outside_domain.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            q = risk_map.predict(bf[i, 0], hd[j], -80.0)
            for name in OUTPUTS:
                assert getattr(p, name)[i, j] == float(getattr(q, name))
                assert p.raw[name][i, j] == float(q.raw[name])
            assert p.outside_domain[i, j] == bool(q.outside_domain)
    np.testing.assert_array_equal(p.outside_domain[:, 3], True)  # HD 0.3 m
    np.testing.assert_array_equal(p.outside_domain[:, :3], False)


def test_prediction_bits_do_not_depend_on_batch() -> None:
    rng = np.random.default_rng(9)
    bf = rng.uniform(100, 1200, 1001)
    hd = rng.uniform(0, 0.25, 1001)
    ka = rng.uniform(-110, -40, 1001)
    risk_map = paper_risk_map()
    full = risk_map.predict(bf, hd, ka)
    for sl in (slice(0, 1), slice(3, 10), slice(500, 1001)):
        part = risk_map.predict(bf[sl], hd[sl], ka[sl])
        for name in OUTPUTS:
            np.testing.assert_array_equal(part.raw[name], full.raw[name][sl])


def test_scalar_inputs_give_zero_dimensional_arrays() -> None:
    p = paper_risk_map().predict(500.0, 0.1, -76.0)
    assert np.ndim(p.F_CF) == 0
    assert isinstance(float(p.F_CF), float)


def test_as_dict_and_to_frame() -> None:
    p = paper_risk_map().predict(np.array([100.0, 500.0]), np.array([0.25, 0.1]), -40.0)
    d = p.as_dict()
    expected = ["BF", "HD", "KA", *OUTPUTS, *(f"{n}_raw" for n in OUTPUTS),
                *(f"{n}_negative" for n in OUTPUTS), "outside_domain"]
    assert list(d) == expected
    frame = p.to_frame()
    assert list(frame.columns) == expected
    assert len(frame) == 2
    assert frame.loc[0, "F_AJ"] == 0.0 and frame.loc[0, "F_AJ_negative"]
    np.testing.assert_array_equal(frame["KA"], [-40.0, -40.0])


# --- JSON ---------------------------------------------------------------------------------------


def test_json_round_trip_paper_map() -> None:
    original = paper_risk_map()
    restored = RiskMap.from_dict(json.loads(json.dumps(original.to_dict())))
    assert restored.source == original.source
    pd.testing.assert_frame_equal(restored.coefficient_table(), original.coefficient_table())
    assert restored["F_CF"].r2 is None


def test_json_round_trip_fitted_map() -> None:
    original = fit(synthetic_trials(200, noise_sd=30.0, seed=3))
    restored = RiskMap.from_dict(json.loads(json.dumps(original.to_dict())))
    assert restored.source == original.source == "fit to 200 trials"
    pd.testing.assert_frame_equal(restored.coefficient_table(), original.coefficient_table())
    pd.testing.assert_frame_equal(restored.statistics_table(), original.statistics_table())
    assert isinstance(restored["F_RF"].n_obs, int)


def test_force_fit_validates_shape_and_is_read_only() -> None:
    with pytest.raises(ValueError, match="shape"):
        ForceFit(coefficients=np.zeros(9), standard_errors=np.zeros(10))
    f = paper_risk_map()["F_RF"]
    with pytest.raises(ValueError):
        f.coefficients[0] = 0.0
    with pytest.raises(AttributeError):
        f.r2 = 1.0  # type: ignore[misc]


def test_risk_map_requires_the_three_outputs() -> None:
    fits = dict(paper_risk_map().fits)
    del fits["F_AJ"]
    with pytest.raises(ValueError, match="keys"):
        RiskMap(fits=fits, source="x")


# --- fitting ------------------------------------------------------------------------------------


def test_fit_recovers_coefficients_within_standard_errors() -> None:
    n, sigma = 2000, 50.0
    trials = synthetic_trials(n, noise_sd=sigma, seed=1)
    risk_map = fit(trials)
    assert risk_map.source == f"fit to {n} trials"

    x = np.column_stack([np.ones(n), *(trials[c] for c in ("pedal_force", "heel_distance",
                                                          "knee_angle"))])
    bf, hd, ka = x[:, 1], x[:, 2], x[:, 3]
    x = np.column_stack([x, bf * hd, bf * ka, hd * ka, bf**2, hd**2, ka**2])
    # Standard errors with the true sigma, from a column-scaled QR (no squared conditioning).
    scale = np.abs(x).max(axis=0)
    r_inv = np.linalg.inv(np.linalg.qr(x / scale, mode="r"))
    true_se = sigma * np.sqrt(np.sum(r_inv**2, axis=1)) / scale

    for name in OUTPUTS:
        f = risk_map[name]
        z = (f.coefficients - TRUE_COEFFICIENTS[name]) / f.standard_errors
        assert np.all(np.abs(z) < 4.0), (name, z)
        # sigma-hat has ~1990 degrees of freedom: relative error ~1.6 %.
        np.testing.assert_allclose(f.standard_errors, true_se, rtol=0.06)
        assert f.rmse == pytest.approx(sigma, rel=0.06)
        assert f.n_obs == n and f.df_resid == n - 10
        assert f.r2 > 0.99


def test_fit_noise_free_recovers_exactly() -> None:
    risk_map = fit(synthetic_trials(2000, noise_sd=0.0, seed=2))
    for name in OUTPUTS:
        np.testing.assert_allclose(
            risk_map[name].coefficients, TRUE_COEFFICIENTS[name], rtol=1e-8, atol=0.0
        )
        assert risk_map[name].r2 == pytest.approx(1.0, abs=1e-12)


def test_fit_statistics_match_independent_numpy_computation() -> None:
    n, p = 500, 9  # p regressors besides the intercept
    trials = synthetic_trials(n, noise_sd=400.0, seed=4)
    risk_map = fit(trials)

    bf = trials["pedal_force"].to_numpy()
    hd = trials["heel_distance"].to_numpy()
    ka = trials["knee_angle"].to_numpy()
    x = np.column_stack(
        [np.ones(n), bf, hd, ka, bf * hd, bf * ka, hd * ka, bf**2, hd**2, ka**2]
    )
    # Normal equations on unit-norm columns; unscaled they would square a ~1e8 condition number.
    norms = np.linalg.norm(x, axis=0)
    xs = x / norms
    xtx_inv = np.linalg.inv(xs.T @ xs)
    for name in OUTPUTS:
        y = trials[name].to_numpy()
        beta = (xtx_inv @ (xs.T @ y)) / norms
        beta_lstsq = np.linalg.lstsq(x, y, rcond=None)[0]
        np.testing.assert_allclose(beta, beta_lstsq, rtol=1e-7)
        resid = y - x @ beta
        ssr = float(resid @ resid)
        sst = float(np.sum((y - y.mean()) ** 2))
        df_resid = n - p - 1
        sigma2 = ssr / df_resid
        se = np.sqrt(sigma2 * np.diag(xtx_inv)) / norms
        r2 = 1.0 - ssr / sst
        f_stat = ((sst - ssr) / p) / (ssr / df_resid)
        f_p = stats.f.sf(f_stat, p, df_resid)

        f = risk_map[name]
        np.testing.assert_allclose(f.coefficients, beta, rtol=1e-8)
        np.testing.assert_allclose(f.standard_errors, se, rtol=1e-8)
        assert f.r2 == pytest.approx(r2, rel=1e-10)
        assert f.rmse == pytest.approx(math.sqrt(sigma2), rel=1e-10)
        assert f.rms_residual == pytest.approx(math.sqrt(ssr / n), rel=1e-10)
        assert f.f_statistic == pytest.approx(f_stat, rel=1e-9)
        assert f.f_pvalue == pytest.approx(f_p, rel=1e-6, abs=1e-300)
        assert f.n_obs == n and f.df_resid == df_resid


def test_f_pvalue_is_large_for_pure_noise() -> None:
    zero = {name: np.zeros(10) for name in OUTPUTS}
    risk_map = fit(synthetic_trials(60, noise_sd=100.0, seed=5, coefficients=zero))
    table = risk_map.statistics_table()
    assert list(table.index) == list(OUTPUTS)
    # With no signal the p-value is uniform; these seeds are not in the rejection region.
    assert (table["f_pvalue"] > 0.01).all()
    assert (table["r2"] < 0.5).all()


def test_fit_uses_only_accepted_stable_finite_rows() -> None:
    clean = synthetic_trials(300, noise_sd=20.0, seed=6)
    bad = synthetic_trials(6, noise_sd=0.0, seed=7)
    bad[list(OUTPUTS)] = 1e7  # would wreck the fit if used
    # Row 0 not accepted, 1 unstable, 2 NaN target, 3 infinite predictor, 4 and 5 missing flags.
    bad["accepted"] = pd.Series([False, True, True, True, True, None], dtype=object)
    bad["unstable"] = pd.Series([False, True, False, False, None, False], dtype=object)
    bad.loc[2, "F_CF"] = np.nan
    bad.loc[3, "heel_distance"] = np.inf
    trials = pd.concat([clean.astype({"accepted": object, "unstable": object}), bad],
                       ignore_index=True)

    risk_map = fit(trials)
    reference = fit(clean)
    assert risk_map.source == "fit to 300 trials"
    pd.testing.assert_frame_equal(risk_map.coefficient_table(), reference.coefficient_table())

    # Without the acceptance filter the non-accepted (but stable, finite) rows 0 and 5 enter.
    assert fit(trials, accepted_only=False)["F_RF"].n_obs == 302


@pytest.mark.parametrize(
    "column",
    ["pedal_force", "heel_distance", "knee_angle", "F_RF", "F_CF", "F_AJ", "unstable",
     "accepted"],
)
def test_fit_names_missing_column(column: str) -> None:
    trials = synthetic_trials(50, noise_sd=10.0).drop(columns=column)
    with pytest.raises(ValueError, match=column):
        fit(trials)


def test_accepted_column_not_needed_without_acceptance_filter() -> None:
    trials = synthetic_trials(50, noise_sd=10.0).drop(columns="accepted")
    assert fit(trials, accepted_only=False)["F_CF"].n_obs == 50


def test_fit_needs_eleven_rows() -> None:
    trials = synthetic_trials(11, noise_sd=10.0, seed=8)
    assert fit(trials)["F_AJ"].df_resid == 1
    with pytest.raises(ValueError, match="at least 11"):
        fit(trials.iloc[:10])
    trials.loc[0, "accepted"] = False
    with pytest.raises(ValueError, match="got 10"):
        fit(trials)


def test_fit_rejects_rank_deficient_design() -> None:
    trials = synthetic_trials(100, noise_sd=10.0)
    trials["knee_angle"] = -75.0
    with pytest.raises(ValueError, match="rank"):
        fit(trials)


# --- injury references --------------------------------------------------------------------------


def test_injury_reference_values() -> None:
    assert CALCANEAL_FRACTURE_THRESHOLD_N == 4000.0
    assert DORSIFLEXION_INJURY_DEG == 45.0


def test_ankle_injury_probability() -> None:
    f50_newton = 4.572 / 0.670 * 1000.0  # 6824 N
    assert f50_newton == pytest.approx(6823.9, abs=0.1)
    assert ankle_injury_probability(f50_newton) == pytest.approx(0.5, abs=1e-12)
    assert ankle_injury_probability(6800.0) == pytest.approx(0.5, abs=0.01)
    assert ankle_injury_probability(0.0) == pytest.approx(1.0 / (1.0 + math.exp(4.572)))
    assert ankle_injury_probability(10000.0) == pytest.approx(
        1.0 / (1.0 + math.exp(4.572 - 6.70)), rel=1e-12
    )
    forces = np.array([[0.0, 4000.0], [8000.0, 1e6]])
    p = ankle_injury_probability(forces)
    assert isinstance(p, np.ndarray) and p.shape == (2, 2)
    assert np.all(np.diff(p.ravel()) > 0) and p[1, 1] == pytest.approx(1.0)
    assert isinstance(ankle_injury_probability(5000.0), float)
