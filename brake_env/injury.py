"""Injury reference values and risk functions used to read crash forces (SPEC section 8).

- Calcaneal fracture: at least :data:`CALCANEAL_FRACTURE_THRESHOLD_N` (4000 N) of rearfoot force.
- Ankle injury: dorsiflexion beyond :data:`DORSIFLEXION_INJURY_DEG` (45 deg) is associated with
  ankle injury (Begeman & Prasad 1990).
- AIS 2+ foot/ankle injury from the ankle axial force: the logistic risk curve of Kuppa et al.
  (2001), :func:`ankle_injury_probability` (50 % at 6.8 kN).

This module depends on numpy and scipy only, so the environments and plotting can use it without
importing the analysis package (``agents``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import expit

__all__ = [
    "CALCANEAL_FRACTURE_THRESHOLD_N",
    "DORSIFLEXION_INJURY_DEG",
    "ankle_injury_probability",
]

CALCANEAL_FRACTURE_THRESHOLD_N = 4000.0
"""Rearfoot force (N) below which calcaneal fracture is not expected (SPEC section 8)."""

DORSIFLEXION_INJURY_DEG = 45.0
"""Ankle dorsiflexion (deg) beyond which ankle injury is associated (Begeman & Prasad 1990)."""

# Kuppa et al. (2001) logistic risk of AIS 2+ foot/ankle injury,
# P = 1 / (1 + exp(_KUPPA_INTERCEPT - _KUPPA_SLOPE_PER_KN * F)) with F the ankle axial force in kN.
_KUPPA_INTERCEPT = 4.572
"""Intercept of the Kuppa et al. (2001) logistic (dimensionless)."""

_KUPPA_SLOPE_PER_KN = 0.670
"""Slope of the Kuppa et al. (2001) logistic (1/kN)."""


def ankle_injury_probability(F_newton: ArrayLike) -> NDArray[np.float64] | float:
    """Risk of AIS 2+ foot/ankle injury from the ankle axial force (Kuppa et al. 2001).

    ``P = 1 / (1 + exp(4.572 - 0.670 F))`` with F in kN; P = 0.5 at 4.572/0.670 = 6.824 kN.

    Parameters
    ----------
    F_newton : array_like
        Ankle axial (joint) force in N.

    Returns
    -------
    float or ndarray
        Probability in [0, 1]; a float for scalar input, else an array of the input shape.
    """
    force_kn = np.asarray(F_newton, dtype=float) / 1000.0
    # expit is the logistic function without overflow for large |argument|.
    probability = expit(_KUPPA_SLOPE_PER_KN * force_kn - _KUPPA_INTERCEPT)
    return float(probability) if probability.ndim == 0 else probability
