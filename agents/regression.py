"""Ordinary least squares fit of the publication's Eq. 2 risk map to simulated trials.

:func:`fit` estimates, for each of F_RF, F_CF and F_AJ (N), the ten coefficients of the quadratic
in BF (N), HD (m) and KA (deg) with statsmodels and returns a :class:`brake_env.risk.RiskMap`.
The model itself (the equation, design matrix, published Table 4 map, predictions with domain and
negative-force flags) lives in :mod:`brake_env.risk`, and the injury references used to read the
map in :mod:`brake_env.injury`.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import statsmodels.api as sm

from brake_env.risk import (
    _PREDICTOR_COLUMNS,
    COEFFICIENT_NAMES,
    OUTPUTS,
    ForceFit,
    RiskMap,
    design_matrix,
)

__all__ = [
    "MIN_OBSERVATIONS",
    "fit",
]

MIN_OBSERVATIONS = len(COEFFICIENT_NAMES) + 1
"""Smallest number of trials :func:`fit` accepts (one residual degree of freedom)."""


def _select_rows(trials: pd.DataFrame, accepted_only: bool) -> pd.DataFrame:
    needed = [*_PREDICTOR_COLUMNS, *OUTPUTS, "unstable"]
    if accepted_only:
        needed.append("accepted")
    missing = [c for c in needed if c not in trials.columns]
    if missing:
        raise ValueError(f"trials is missing required column(s): {', '.join(missing)}")

    # eq(...) rather than astype(bool): a missing flag (NaN/None) must not count as a valid
    # stable/accepted trial.
    keep = np.array(trials["unstable"].eq(False), dtype=bool)
    if accepted_only:
        keep &= np.array(trials["accepted"].eq(True), dtype=bool)
    values = trials[[*_PREDICTOR_COLUMNS, *OUTPUTS]].apply(pd.to_numeric, errors="coerce")
    # One common row set for the three outputs, as in the publication.
    keep &= np.isfinite(values.to_numpy(dtype=float)).all(axis=1)
    return values.loc[keep]


def fit(trials: pd.DataFrame, accepted_only: bool = True) -> RiskMap:
    """Fit Eq. 2 by ordinary least squares to simulated trials.

    Parameters
    ----------
    trials : pandas.DataFrame
        One row per trial with columns ``pedal_force`` (BF, N), ``heel_distance`` (HD, m),
        ``knee_angle`` (KA, deg), ``F_RF``, ``F_CF``, ``F_AJ`` (N), ``unstable`` (bool) and,
        when ``accepted_only``, ``accepted`` (bool).
    accepted_only : bool, default True
        Use only trials with ``accepted`` True (SPEC section 7 acceptance).

    Returns
    -------
    RiskMap
        Source ``"fit to N trials"``. Rows used: ``unstable`` is False, ``accepted`` is True
        (if ``accepted_only``) and all six needed values are finite; the same rows serve the
        three outputs. ``rmse`` is ``sqrt(SSR / df_resid)``; ``rms_residual`` is
        ``sqrt(SSR / n_obs)``. r2, F statistic and p-value are statsmodels' (centred, model
        with intercept).

    Raises
    ------
    ValueError
        If a required column is missing, fewer than :data:`MIN_OBSERVATIONS` (11) rows remain,
        or the predictors do not determine all ten coefficients.
    """
    data = _select_rows(trials, accepted_only)
    n_obs = len(data)
    if n_obs < MIN_OBSERVATIONS:
        raise ValueError(
            f"need at least {MIN_OBSERVATIONS} usable trials to fit the 10 coefficients of "
            f"Eq. 2, got {n_obs}"
        )

    x = design_matrix(*(data[c].to_numpy() for c in _PREDICTOR_COLUMNS))
    # The raw columns span ~1 (HD^2) to ~1e6 (BF^2); scaling each column to unit maximum keeps
    # the least-squares problem well conditioned. The fit is equivalent: beta = beta_s / scale.
    scale = np.abs(x).max(axis=0)
    scale[scale == 0.0] = 1.0
    x_scaled = x / scale
    rank = np.linalg.matrix_rank(x_scaled)
    if rank < x.shape[1]:
        raise ValueError(
            f"the selected trials do not determine the {x.shape[1]} coefficients of Eq. 2 "
            f"(design matrix rank {rank}); BF, HD and KA must vary independently"
        )

    fits = {}
    for name in OUTPUTS:
        result = sm.OLS(data[name].to_numpy(dtype=float), x_scaled, hasconst=True).fit()
        fits[name] = ForceFit(
            coefficients=np.asarray(result.params) / scale,
            standard_errors=np.asarray(result.bse) / scale,
            r2=float(result.rsquared),
            rmse=math.sqrt(float(result.mse_resid)),
            rms_residual=math.sqrt(float(result.ssr) / n_obs),
            f_statistic=float(result.fvalue),
            f_pvalue=float(result.f_pvalue),
            n_obs=int(result.nobs),
            df_resid=float(result.df_resid),
        )
    return RiskMap(fits=fits, source=f"fit to {n_obs} trials")
