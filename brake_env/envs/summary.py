"""The episode summary of both environments: the trial-result row, the publication's regression
prediction for the episode's BF, HD and KA, and the injury risks (SPEC section 8)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from brake_env.injury import (
    CALCANEAL_FRACTURE_THRESHOLD_N,
    DORSIFLEXION_INJURY_DEG,
    ankle_injury_probability,
)
from brake_env.risk import paper_risk_map
from brake_env.simulator.protocol import UNSTABLE_PRE_IMPACT, peak_values, result_row

_PAPER_RISK_MAP = paper_risk_map()


def episode_summary(stimulation: np.ndarray, pre: dict[str, Any] | None,
                    peaks: np.ndarray | None, peak_times: np.ndarray | None, unstable: bool,
                    status: str, extra: dict[str, Any]) -> dict[str, Any]:
    """The fields of :func:`~brake_env.simulator.protocol.result_row` (``pre`` None: no impact
    reached; ``peaks`` None: no crash), the predictions ``predicted_F_RF/F_CF/F_AJ`` with their
    flags, the injury risks for the simulated and the predicted forces, then ``extra``.

    Quantities that do not exist (no impact reached, unstable crash) are NaN.
    """
    nan = math.nan
    if pre is None and unstable:
        pre_row: dict[str, Any] | None = UNSTABLE_PRE_IMPACT
    else:
        pre_row = pre
    peak_row = peak_values(peaks, peak_times) if peaks is not None else {}
    row = result_row(stimulation, pre_row, peak_row, unstable, status)
    if pre:
        pred = _PAPER_RISK_MAP.predict(pre["pedal_force"], pre["heel_distance"],
                                       pre["knee_angle"])
        for name in ("F_RF", "F_CF", "F_AJ"):
            row[f"predicted_{name}"] = float(getattr(pred, name))
            row[f"predicted_{name}_negative"] = bool(pred.negative[name])
        row["predicted_outside_domain"] = bool(pred.outside_domain)
        row["predicted_calcaneal_fracture_risk"] = (row["predicted_F_RF"]
                                                    >= CALCANEAL_FRACTURE_THRESHOLD_N)
        row["predicted_ankle_injury_probability"] = float(
            ankle_injury_probability(row["predicted_F_AJ"]))
    else:
        for name in ("F_RF", "F_CF", "F_AJ"):
            row[f"predicted_{name}"] = nan
            row[f"predicted_{name}_negative"] = False
        row["predicted_outside_domain"] = True
        row["predicted_calcaneal_fracture_risk"] = False
        row["predicted_ankle_injury_probability"] = nan
    if peaks is not None:
        row["calcaneal_fracture_risk"] = row["F_RF"] >= CALCANEAL_FRACTURE_THRESHOLD_N
        row["ankle_injury_probability"] = float(ankle_injury_probability(row["F_AJ"]))
        row["dorsiflexion_injury"] = row["peak_dorsiflexion"] > DORSIFLEXION_INJURY_DEG
    else:
        row["calcaneal_fracture_risk"] = False
        row["ankle_injury_probability"] = nan
        row["dorsiflexion_injury"] = False
    row.update(extra)
    return row


__all__ = ["episode_summary"]
