"""The publication's regression risk map of peak foot/ankle crash forces (Eq. 2, Table 4).

For each output y in {F_RF, F_CF, F_AJ} (peak rearfoot, calcaneal and ankle joint force, N)::

    y = a0 + b1 BF + b2 HD + b3 KA
           + c12 BF HD + c13 BF KA + c23 HD KA
           + c11 BF^2 + c22 HD^2 + c33 KA^2

with BF the brake pedal force (N), HD the heel distance to the toepan (m) and KA the knee
angle (deg, clinical convention, negative in flexion), all taken just before impact.

The module provides the published coefficients (Hardin et al. 2004, Table 4; SPEC section 8),
the :class:`RiskMap` container and predictions with domain-of-validity and negative-force flags.
It needs numpy only (pandas is imported on demand by the table methods); fitting the same model
to simulated trials is :func:`agents.regression.fit`, and the injury references used to read the
map are in :mod:`brake_env.injury`.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "COEFFICIENT_NAMES",
    "DOMAIN",
    "OUTPUTS",
    "PAPER_SOURCE",
    "ForceFit",
    "Prediction",
    "RiskMap",
    "design_matrix",
    "paper_risk_map",
]

COEFFICIENT_NAMES: tuple[str, ...] = (
    "a0", "b1", "b2", "b3", "c12", "c13", "c23", "c11", "c22", "c33",
)
"""Names of the Eq. 2 terms, in the publication's order (columns of :func:`design_matrix`)."""

OUTPUTS: tuple[str, ...] = ("F_RF", "F_CF", "F_AJ")
"""Regressed peak forces: rearfoot, calcaneal and ankle joint force (N)."""

DOMAIN: dict[str, tuple[float, float]] = {
    "BF": (100.0, 1200.0),
    "HD": (0.0, 0.25),
    "KA": (-110.0, -40.0),
}
"""Domain of validity of the published map (inclusive bounds): BF in N, HD in m, KA in deg."""

PAPER_SOURCE = "Hardin et al. 2004, Table 4"

# Table 4 of the publication, written as in the paper: (mantissa, standard-error mantissa,
# decimal exponent) per coefficient, so the transcription can be checked line by line.
_TABLE4: dict[str, dict[str, tuple[float, float, int]]] = {
    "F_RF": {
        "a0": (1.741, 0.764, 3),
        "b1": (3.184, 0.852, 0),
        "b2": (-1.962, 0.135, 4),
        "b3": (7.539, 14.063, 0),
        "c12": (5.903, 0.755, 0),
        "c13": (4.668, 0.752, -2),
        "c23": (2.327, 1.198, 1),
        "c11": (-1.022, 0.276, -3),
        "c22": (3.867, 0.229, 4),
        "c33": (2.328, 0.663, -1),
    },
    "F_CF": {
        "a0": (-1.257, 0.123, 4),
        "b1": (1.286, 0.137, 1),
        "b2": (-3.617, 0.216, 4),
        "b3": (-3.120, 0.226, 2),
        "c12": (1.509, 0.121, 1),
        "c13": (1.750, 0.121, -1),
        "c23": (-5.547, 0.192, 2),
        "c11": (9.970, 4.430, -4),
        "c22": (-8.603, 0.367, 4),
        "c33": (-1.494, 0.106, 0),
    },
    "F_AJ": {
        "a0": (-1.195, 0.101, 4),
        "b1": (1.564, 0.112, 1),
        "b2": (-1.526, 1.779, 3),
        "b3": (-2.421, 0.186, 2),
        "c12": (-8.310, 0.997, 0),
        "c13": (1.226, 0.099, -1),
        "c23": (-5.119, 0.158, 2),
        "c11": (-1.337, 0.364, -3),
        "c22": (-1.423, 0.030, 5),
        "c33": (-1.186, 0.087, 0),
    },
}

# Column names of the predictors in a trial table (SPEC section 7), consumed by
# agents.regression.fit().
_PREDICTOR_COLUMNS = ("pedal_force", "heel_distance", "knee_angle")


def _broadcast_inputs(
    BF: ArrayLike, HD: ArrayLike, KA: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    bf, hd, ka = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (BF, HD, KA)))
    return bf, hd, ka


def design_matrix(BF: ArrayLike, HD: ArrayLike, KA: ArrayLike) -> NDArray[np.float64]:
    """Build the Eq. 2 design matrix.

    The three inputs are broadcast against each other and flattened in C order.

    Parameters
    ----------
    BF : array_like
        Brake pedal force (N).
    HD : array_like
        Heel distance to the toepan (m).
    KA : array_like
        Knee angle (deg, negative in flexion).

    Returns
    -------
    ndarray, shape (n, 10)
        Columns in the order of :data:`COEFFICIENT_NAMES`:
        1, BF, HD, KA, BF*HD, BF*KA, HD*KA, BF^2, HD^2, KA^2.
    """
    bf, hd, ka = (np.ravel(a) for a in _broadcast_inputs(BF, HD, KA))
    return np.column_stack(
        [np.ones_like(bf), bf, hd, ka, bf * hd, bf * ka, hd * ka, bf**2, hd**2, ka**2]
    )


def _optional_float(value: Any) -> float | None:
    return None if value is None else float(value)


def _readonly_vector(values: ArrayLike, name: str) -> NDArray[np.float64]:
    vector = np.array(values, dtype=float)
    if vector.shape != (len(COEFFICIENT_NAMES),):
        raise ValueError(
            f"{name} must have shape ({len(COEFFICIENT_NAMES)},), got {vector.shape}"
        )
    # A frozen dataclass only freezes the attribute binding; lock the buffer as well.
    vector.setflags(write=False)
    return vector


@dataclass(frozen=True, eq=False)
class ForceFit:
    """Eq. 2 coefficients for one output force.

    Attributes
    ----------
    coefficients : ndarray, shape (10,)
        Coefficients in :data:`COEFFICIENT_NAMES` order, in units that give N with BF in N,
        HD in m and KA in deg (e.g. b1 in N/N, b2 in N/m, c22 in N/m^2).
    standard_errors : ndarray, shape (10,)
        Standard errors of the coefficients, same units.
    r2 : float or None
        Coefficient of determination (centred). None for published coefficients.
    rmse : float or None
        Root mean squared error in N, ``sqrt(SSR / df_resid)``: the residual standard error,
        i.e. the estimate of the noise standard deviation used for the standard errors.
    rms_residual : float or None
        Plain root mean square of the residuals in N, ``sqrt(SSR / n_obs)``.
    f_statistic : float or None
        Overall F statistic of the regression against the intercept-only model.
    f_pvalue : float or None
        p-value of ``f_statistic``.
    n_obs : int or None
        Number of trials in the fit.
    df_resid : float or None
        Residual degrees of freedom, ``n_obs - 10``.

    Notes
    -----
    Equality is identity (``eq=False``) because element-wise array comparison has no single
    truth value; compare ``coefficients`` explicitly instead.
    """

    coefficients: NDArray[np.float64]
    standard_errors: NDArray[np.float64]
    r2: float | None = None
    rmse: float | None = None
    rms_residual: float | None = None
    f_statistic: float | None = None
    f_pvalue: float | None = None
    n_obs: int | None = None
    df_resid: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "coefficients", _readonly_vector(self.coefficients, "coefficients")
        )
        object.__setattr__(
            self, "standard_errors", _readonly_vector(self.standard_errors, "standard_errors")
        )

    @property
    def is_fitted(self) -> bool:
        """True when the fit statistics are available (fitted, not transcribed)."""
        return self.n_obs is not None

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable representation (coefficients keyed by name)."""
        return {
            "coefficients": dict(zip(COEFFICIENT_NAMES, self.coefficients.tolist(), strict=True)),
            "standard_errors": dict(
                zip(COEFFICIENT_NAMES, self.standard_errors.tolist(), strict=True)
            ),
            "r2": self.r2,
            "rmse": self.rmse,
            "rms_residual": self.rms_residual,
            "f_statistic": self.f_statistic,
            "f_pvalue": self.f_pvalue,
            "n_obs": self.n_obs,
            "df_resid": self.df_resid,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ForceFit:
        """Inverse of :meth:`to_dict`."""
        n_obs = data.get("n_obs")
        return cls(
            coefficients=[data["coefficients"][name] for name in COEFFICIENT_NAMES],
            standard_errors=[data["standard_errors"][name] for name in COEFFICIENT_NAMES],
            r2=_optional_float(data.get("r2")),
            rmse=_optional_float(data.get("rmse")),
            rms_residual=_optional_float(data.get("rms_residual")),
            f_statistic=_optional_float(data.get("f_statistic")),
            f_pvalue=_optional_float(data.get("f_pvalue")),
            n_obs=None if n_obs is None else int(n_obs),
            df_resid=_optional_float(data.get("df_resid")),
        )


@dataclass(frozen=True, eq=False)
class Prediction:
    """Risk-map prediction at one or more (BF, HD, KA) points.

    All arrays have the broadcast shape of the inputs; scalar inputs give 0-d numpy arrays
    (use ``float(p.F_CF)`` to get a Python float).

    Attributes
    ----------
    BF, HD, KA : ndarray
        The broadcast inputs (N, m, deg).
    F_RF, F_CF, F_AJ : ndarray
        Predicted peak forces (N); a negative raw prediction is reported as 0.
    raw : dict of str to ndarray
        Unclipped predictions (N), keyed by output name.
    negative : dict of str to ndarray of bool
        True where the raw prediction is < 0 (and therefore reported as 0).
    outside_domain : ndarray of bool
        True where the point is outside :data:`DOMAIN` (bounds inclusive) or not finite.
    """

    BF: NDArray[np.float64]
    HD: NDArray[np.float64]
    KA: NDArray[np.float64]
    F_RF: NDArray[np.float64]
    F_CF: NDArray[np.float64]
    F_AJ: NDArray[np.float64]
    raw: dict[str, NDArray[np.float64]]
    negative: dict[str, NDArray[np.bool_]]
    outside_domain: NDArray[np.bool_]

    def as_dict(self) -> dict[str, NDArray[Any]]:
        """Flat dict of arrays.

        Keys: ``BF, HD, KA``, the three forces, ``<force>_raw``, ``<force>_negative`` and
        ``outside_domain``.
        """
        out: dict[str, NDArray[Any]] = {"BF": self.BF, "HD": self.HD, "KA": self.KA}
        for name in OUTPUTS:
            out[name] = getattr(self, name)
        for name in OUTPUTS:
            out[f"{name}_raw"] = self.raw[name]
        for name in OUTPUTS:
            out[f"{name}_negative"] = self.negative[name]
        out["outside_domain"] = self.outside_domain
        return out

    def to_frame(self) -> pd.DataFrame:
        """One row per point (inputs flattened in C order), columns as in :meth:`as_dict`."""
        import pandas as pd

        return pd.DataFrame({key: np.ravel(value) for key, value in self.as_dict().items()})


def _outside_domain(
    bf: NDArray[np.float64], hd: NDArray[np.float64], ka: NDArray[np.float64]
) -> NDArray[np.bool_]:
    inside = np.ones(bf.shape, dtype=bool)
    for values, key in ((bf, "BF"), (hd, "HD"), (ka, "KA")):
        low, high = DOMAIN[key]
        # NaN fails both comparisons, so non-finite inputs count as outside.
        inside &= (values >= low) & (values <= high)
    return ~inside


def _evaluate(coefficients: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    # Element-wise accumulation in a fixed term order instead of x @ coefficients: BLAS may
    # round differently depending on the number of rows, and a point's prediction must not
    # depend on what else is in the batch (SPEC section 9).
    total = np.zeros(x.shape[0])
    for k, coefficient in enumerate(coefficients):
        total += coefficient * x[:, k]
    return total


@dataclass(frozen=True, eq=False)
class RiskMap:
    """The three Eq. 2 regressions and where they come from.

    Attributes
    ----------
    fits : mapping of str to ForceFit
        Keys exactly ``"F_RF"``, ``"F_CF"``, ``"F_AJ"``.
    source : str
        ``"Hardin et al. 2004, Table 4"`` for the published map, ``"fit to N trials"`` for a
        map returned by :func:`agents.regression.fit`.
    """

    fits: Mapping[str, ForceFit]
    source: str

    def __post_init__(self) -> None:
        if set(self.fits) != set(OUTPUTS):
            raise ValueError(f"fits must have keys {OUTPUTS}, got {tuple(self.fits)}")
        # Fix the key order so tables and JSON always list the forces the same way.
        object.__setattr__(self, "fits", {name: self.fits[name] for name in OUTPUTS})

    def __getitem__(self, name: str) -> ForceFit:
        return self.fits[name]

    def predict(self, BF: ArrayLike, HD: ArrayLike, KA: ArrayLike) -> Prediction:
        """Evaluate Eq. 2.

        The inputs are broadcast against each other.

        Parameters
        ----------
        BF : array_like
            Brake pedal force (N).
        HD : array_like
            Heel distance (m).
        KA : array_like
            Knee angle (deg, negative in flexion).

        Returns
        -------
        Prediction
            Forces in N with the broadcast shape (0-d arrays for scalar inputs), negative raw
            values reported as 0 and flagged, and out-of-domain points flagged.
        """
        bf, hd, ka = _broadcast_inputs(BF, HD, KA)
        shape = bf.shape
        x = design_matrix(bf, hd, ka)
        raw = {
            name: _evaluate(self.fits[name].coefficients, x).reshape(shape) for name in OUTPUTS
        }
        negative = {name: value < 0.0 for name, value in raw.items()}
        clipped = {name: np.where(negative[name], 0.0, raw[name]) for name in OUTPUTS}
        return Prediction(
            BF=bf.copy(),
            HD=hd.copy(),
            KA=ka.copy(),
            raw=raw,
            negative=negative,
            outside_domain=_outside_domain(bf, hd, ka),
            **clipped,
        )

    def coefficient_table(self) -> pd.DataFrame:
        """Coefficients and standard errors.

        Returns
        -------
        pandas.DataFrame
            Index :data:`COEFFICIENT_NAMES`; columns ``F_RF, F_RF_se, F_CF, F_CF_se, F_AJ,
            F_AJ_se`` (units per coefficient, see :class:`ForceFit`).
        """
        import pandas as pd

        columns: dict[str, NDArray[np.float64]] = {}
        for name, force_fit in self.fits.items():
            columns[name] = force_fit.coefficients
            columns[f"{name}_se"] = force_fit.standard_errors
        return pd.DataFrame(columns, index=pd.Index(COEFFICIENT_NAMES, name="coefficient"))

    def statistics_table(self) -> pd.DataFrame:
        """Goodness-of-fit statistics, one row per output (None/NaN for published maps).

        Columns: ``r2, rmse`` (N), ``rms_residual`` (N), ``f_statistic, f_pvalue, n_obs,
        df_resid``.
        """
        import pandas as pd

        keys = ("r2", "rmse", "rms_residual", "f_statistic", "f_pvalue", "n_obs", "df_resid")
        return pd.DataFrame(
            {key: [getattr(f, key) for f in self.fits.values()] for key in keys},
            index=pd.Index(list(self.fits), name="output"),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable representation."""
        return {
            "source": self.source,
            "fits": {name: force_fit.to_dict() for name, force_fit in self.fits.items()},
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RiskMap:
        """Inverse of :meth:`to_dict`."""
        return cls(
            fits={name: ForceFit.from_dict(d) for name, d in data["fits"].items()},
            source=str(data["source"]),
        )


@functools.cache
def _paper_fits() -> dict[str, ForceFit]:
    # Parsed once; ForceFit is frozen with read-only arrays, so the instances can be shared.
    fits = {}
    for name, table in _TABLE4.items():
        rows = [table[c] for c in COEFFICIENT_NAMES]
        # Parse "mantissa e exponent" as one decimal literal: m * 10.0**e can be an ulp off.
        fits[name] = ForceFit(
            coefficients=[float(f"{m!r}e{e}") for m, _, e in rows],
            standard_errors=[float(f"{s!r}e{e}") for _, s, e in rows],
        )
    return fits


def paper_risk_map() -> RiskMap:
    """The published regression risk map (Hardin et al. 2004, Table 4; SPEC section 8).

    The coefficients are parsed once and cached; each call returns a new :class:`RiskMap`
    (with its own ``fits`` dict) sharing the immutable :class:`ForceFit` objects.

    Returns
    -------
    RiskMap
        Coefficients and standard errors only; the fit statistics are None.
    """
    return RiskMap(fits=_paper_fits(), source=PAPER_SOURCE)
