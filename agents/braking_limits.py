"""Why the calibration cannot meet three of its targets with the published values.

The calibration (:mod:`agents.calibration`) moves only the parameters that the publication does
not give.  Three targets stayed out of reach in every run: the SD of the braking pedal force
(Table 2: 202 N), the braking Achilles tendon force range (0.8-3 kN, from the lowest to the
highest activation) and, in the crash, contact penetrations of at most 25 mm.  This module
measures the mechanism behind each, on braking trials and on the published laws alone; it tunes
nothing.

- :func:`pedal_force_structure`: an ordinary least-squares fit of the pedal force on the six
  stimulations.  When one stimulation (the vasti's) carries the pedal force almost linearly,
  the accepted trials (BF <= 1200 N) spread nearly uniformly from the weakest push to the cut,
  and their SD is that of a uniform distribution, about (1200 - BF_low) / sqrt(12), whatever
  the seat does.
- :func:`calibration_candidates`: the smallest pedal-force SD among the calibration runs'
  candidates that met every Table 2 mean.
- :func:`achilles_states`: the Achilles tendon force of single stimulations (all muscles at
  full stimulation, the triceps surae alone, the least-effort 400 N driver of Fig. 1) at impact
  and at its peak over the braking simulation (the publication's "peak F_AT from our braking
  simulations"), with the triceps' normalised CE lengths and force-length factors.
- :func:`heel_law_forces`: the force of one foot element of the published contact law at
  given penetrations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from agents.calibration import TABLE2
from brake_env.model.muscles import force_length
from brake_env.params import MUSCLE_NAMES, ModelParams
from brake_env.simulator.derivative import ILCE
from brake_env.simulator.trial import simulate_trial

STIMULATION_COLUMNS = tuple(f"u_{name}" for name in MUSCLE_NAMES)
"""The stimulation columns of a trials table, in the muscle order."""
TRICEPS = (MUSCLE_NAMES.index("gastrocnemius"), MUSCLE_NAMES.index("soleus"))


def pedal_force_structure(trials: pd.DataFrame, max_pedal_force: float = 1200.0) -> dict:
    """OLS of ``pedal_force`` on an intercept and the six stimulations over all braking trials
    (coefficients in N per unit stimulation, r^2), and the accepted trials' pedal force: mean,
    SD, 1st/50th/99th percentiles, the SD of a uniform distribution from their 1st percentile
    to ``max_pedal_force`` (N), and the cut below which the same trials would have Table 2's
    SD."""
    x = np.column_stack([np.ones(len(trials)), trials[list(STIMULATION_COLUMNS)].to_numpy()])
    y = trials["pedal_force"].to_numpy(dtype=float)
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    residual = y - x @ coef
    accepted = trials.loc[trials["accepted"], "pedal_force"].to_numpy(dtype=float)
    low, median, high = np.percentile(accepted, [1, 50, 99])
    return {
        "n": len(trials), "n_accepted": len(accepted),
        "coefficients": {"intercept": float(coef[0]),
                         **{c: float(b) for c, b in zip(STIMULATION_COLUMNS, coef[1:],
                                                        strict=True)}},
        "r2": float(1.0 - residual.var() / y.var()),
        "accepted_mean": float(accepted.mean()), "accepted_sd": float(accepted.std(ddof=1)),
        "accepted_p01": float(low), "accepted_p50": float(median), "accepted_p99": float(high),
        "uniform_sd": float((max_pedal_force - low) / math.sqrt(12.0)),
        "target_sd": TABLE2["pedal_force"][1],
        "cut_for_target_sd": _cut_for_sd(accepted, TABLE2["pedal_force"][1]),
    }


def _cut_for_sd(pedal_force: np.ndarray, target_sd: float) -> float | None:
    """The upper BF cut (N, to 5 N) below which these pedal forces have the target SD: the
    largest cut whose SD does not exceed it (None if even the smallest cut's SD does)."""
    values = np.sort(pedal_force)
    best = None
    for cut in np.arange(values[0] + 100.0, values[-1] + 5.0, 5.0):
        kept = values[values <= cut]
        if len(kept) > 1 and kept.std(ddof=1) <= target_sd:
            best = float(cut)
    return best


def calibration_candidates(histories: Sequence[Path], min_accepted_fraction: float = 0.3,
                           mean_tolerance_sd: float = 0.5) -> dict:
    """Over every candidate of the calibration histories (``history.csv`` of
    ``experiments/calibration/run*``) with at least ``min_accepted_fraction`` accepted and every
    Table 2 mean within ``mean_tolerance_sd`` target SDs: how many there are and the smallest
    pedal-force and largest ankle-angle SD ratios among them."""
    frames = [pd.read_csv(p) for p in histories if Path(p).exists()]
    if not frames:
        return {"histories": 0, "candidates": 0}
    h = pd.concat(frames, ignore_index=True)
    ok = h["accepted_fraction"] >= min_accepted_fraction
    for name, (mean, sd) in TABLE2.items():
        ok &= ((h[f"{name}_mean"] - mean) / sd).abs() <= mean_tolerance_sd
    good = h[ok]
    return {"histories": len(frames), "evaluated": len(h), "candidates": len(good),
            "min_pedal_force_sd_ratio": float(good["pedal_force_sd"].min()
                                              / TABLE2["pedal_force"][1]) if len(good) else None,
            "max_ankle_angle_sd_ratio": float(good["ankle_angle_sd"].max()
                                              / TABLE2["ankle_angle"][1]) if len(good) else None}


def achilles_states(stimulations: dict[str, Sequence[float]],
                    params: ModelParams | None = None) -> pd.DataFrame:
    """One row per named stimulation: pedal force, ankle angle and Achilles tendon force at
    impact, the Achilles force's peak over the braking simulation (the recorded states,
    2.0-3.0 s), and per triceps muscle the CE length over its optimum (l = L_CE / L_CEopt) and
    the model's force-length factor at impact (SPEC's parabola max(0, 1 - ((l - 1) / W)^2),
    faded to zero below ``muscles.ce_guard_length``)."""
    params = params or ModelParams()
    m = params.muscles
    rows = []
    for name, u in stimulations.items():
        r = simulate_trial(np.asarray(u, dtype=float), params=params, record=True,
                           crash="none")
        frame = r.record.to_frame()
        braking = frame[frame["time"] <= params.protocol.impact_time + 1e-12]
        row = {"stimulation": name, "u": [round(float(v), 3) for v in u],
               "pedal_force": r.pre_impact["pedal_force"],
               "ankle_angle": r.pre_impact["ankle_angle"],
               "achilles_force": r.pre_impact["achilles_force"],
               "achilles_force_peak": float(braking["F_AT"].max())}
        for i in TRICEPS:
            length = r.impact_state[ILCE + i] / m.optimal_length[i]
            row[f"{MUSCLE_NAMES[i]}_length"] = float(length)
            row[f"{MUSCLE_NAMES[i]}_force_length"] = force_length(
                float(length), m.width[i], m.ce_guard_length)[0]
        rows.append(row)
    return pd.DataFrame(rows)


def heel_law_forces(penetrations_m: Sequence[float], params: ModelParams | None = None,
                    elements: int = 8) -> pd.DataFrame:
    """Quasi-static force (N) of one foot contact element of the published law, a p^b, at each
    penetration, and of ``elements`` elements sharing a load equally (the rearfoot has 8)."""
    c = (params or ModelParams()).contacts
    rows = [{"penetration_mm": 1e3 * p, "element_force": c.foot_a * p ** c.foot_b,
             f"force_of_{elements}_elements": elements * c.foot_a * p ** c.foot_b}
            for p in penetrations_m]
    return pd.DataFrame(rows)
