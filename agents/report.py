"""Report of a random-activation study (SPEC section 8): tables, the Eq. 2 fit and figures.

:func:`write_report` reads ``DIR/trials.parquet`` and ``DIR/study.json`` (as written by
:func:`agents.baseline.run_study`) and writes::

    DIR/report.md                 readable summary (markdown tables, figure links)
    DIR/tables/acceptance.csv     counts per acceptance criterion
    DIR/tables/pre_impact.csv     mean and SD of the pre-impact variables (accepted trials)
    DIR/tables/peak_forces.csv    mean and SD of the peaks (crashed, stable trials) with the fit
                                  statistics of our Eq. 2 fit and of the published map
    DIR/tables/coefficients.csv   our coefficients and standard errors beside Table 4's
    DIR/tables/injury.csv         dorsiflexion > 45 deg, forces beyond the references, Kuppa risk
    DIR/tables/peak_times.csv     when the peaks occur after impact
    DIR/tables/fidelity.csv       the fidelity checks (SPEC section 10), one block per check
                                  (column ``section``); the same numbers in DIR/fidelity.json
    DIR/tables/plausibility.csv   the plausibility rules (agents.plausibility), one per row
    DIR/risk_map_fit.json         our fitted risk map (brake_env.risk.RiskMap.to_dict())
    DIR/figures/*.png             peaks against BF/HD/KA, risk maps, fit quality, and the
                                  five most extreme crashes (extreme_trial_<trial>.png)

The provenance table names the machine and software stack that computed the trials (CPU
model, ISA level, C library, numba and numpy; ``study.json``'s ``machines``), and a study
computed on more than one gets a note beneath it: its rows agree across machines only within the
cross-machine tolerance, not bit for bit.  A study.json from before machines were recorded says
"machine not recorded".

Standard deviations are sample SDs (ddof = 1).  Means of forces are over the crashed, stable trials
with finite peaks, which are exactly the accepted trials whose crash could be integrated.

The *Fidelity* section (:func:`fidelity_tables`) sets the study beside what the model must
reproduce (SPEC.md section 10, reference/restraints.md sections 2 and 6): Table 2 of the
publication over the accepted trials, the braking Achilles tendon force range, when the peaks
occur, and the crash kinematics against literature ranges.  Studies written before the kinematic
outputs existed get "not recorded" in those rows.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from agents.baseline import STUDY, StudyError, machine_label, read_trials
from agents.regression import fit
from brake_env.injury import (
    CALCANEAL_FRACTURE_THRESHOLD_N,
    DORSIFLEXION_INJURY_DEG,
    ankle_injury_probability,
)
from brake_env.risk import (
    COEFFICIENT_NAMES,
    DOMAIN,
    OUTPUTS,
    PAPER_SOURCE,
    RiskMap,
    paper_risk_map,
)
from brake_env.simulator.integrator import FORCE_PEAKS

__all__ = [
    "PEAK_VARIABLES",
    "PRE_IMPACT_VARIABLES",
    "CALIBRATION_TARGETS",
    "KINEMATIC_VARIABLES",
    "KinematicVariable",
    "acceptance_table",
    "achilles_range",
    "calibration_table",
    "coefficient_comparison",
    "fidelity_tables",
    "injury_table",
    "kinematic_check_table",
    "kinematic_summary_table",
    "peak_force_table",
    "peak_time_table",
    "pre_impact_table",
    "rebound_table",
    "share_within",
    "write_report",
]

PRE_IMPACT_VARIABLES = (
    ("pedal_force", "BF, brake pedal force", "N"),
    ("heel_distance", "HD, heel distance to the toepan", "m"),
    ("hip_angle", "hip angle (flexion +)", "deg"),
    ("knee_angle", "KA, knee angle (flexion -)", "deg"),
    ("ankle_angle", "ankle angle (plantarflexion -)", "deg"),
    ("hat_com_height", "HAT COM height above the seat bight", "m"),
    ("achilles_force", "F_AT, braking Achilles tendon force", "N"),
    ("hip_seat_height", "hip joint (H-point) height above the seat pan", "m"),
    ("kinetic_energy", "body's kinetic energy relative to the vehicle", "J"),
)
PEAK_VARIABLES = (
    ("F_RF", "rearfoot force", "N"),
    ("F_AT", "Achilles tendon force", "N"),
    ("F_CF", "calcaneal force", "N"),
    ("F_AJ", "ankle joint force", "N"),
    ("peak_dorsiflexion", "peak ankle dorsiflexion", "deg"),
)
TERMS = {
    "a0": "1", "b1": "BF", "b2": "HD", "b3": "KA", "c12": "BF HD", "c13": "BF KA",
    "c23": "HD KA", "c11": "BF^2", "c22": "HD^2", "c33": "KA^2",
}
KUPPA_50_PERCENT_N = 4572.0 / 0.670
EARLY_PEAK_S = 0.060
"""The publication's peaks occurred within 60 ms of impact (SPEC section 7)."""
DEFAULT_PULSE_DURATION_S = 0.1
"""Pulse duration (s) assumed when study.json does not record one (the SPEC half-sine)."""

CALIBRATION_TARGETS = (
    ("pedal_force", "BF, brake pedal force", "N", 597.0, 202.0),
    ("hip_angle", "hip angle (flexion +)", "deg", 82.0, 11.0),
    ("knee_angle", "KA, knee angle (flexion -)", "deg", -76.0, 12.0),
    ("ankle_angle", "ankle angle (plantarflexion -)", "deg", -22.0, 25.0),
    ("heel_distance", "HD, heel distance to the toepan", "m", 0.132, 0.069),
)
"""Table 2 of the publication, over the accepted trials: (column, label, unit, mean, SD)."""
MEAN_TOLERANCE_SD = 0.5
"""A calibrated mean lies within this many target SDs of the target mean."""
SD_TOLERANCE = 0.30
"""A calibrated SD lies within this fraction of the target SD."""
ACHILLES_RANGE_N = (800.0, 3000.0)
"""Braking Achilles tendon force from the lowest to the highest activation (SPEC section 10)."""
ACHILLES_PERCENTILES = (2.0, 98.0)
TIMED_FORCES = ("F_RF", "F_CF", "F_AJ", "F_AT")
"""Forces of the fidelity section's peak-time table."""
REBOUND_FORCES = ("F_CF", "F_AJ")
SETTLED_KINETIC_ENERGY_J = 1.0
"""A braking posture is at rest at impact when the body's kinetic energy is at most this (J):
the whole body moving at 0.16 m/s, or the trunk alone turning about the hip at 29 deg/s."""
PASS_FRACTION = 0.95
"""A kinematic check (and the publication's 60 ms) passes when this fraction of trials meets it."""


class KinematicVariable(NamedTuple):
    """A crash-kinematics output: ``column`` of trials.parquet, shown as ``value * scale`` in
    ``unit``; ``literature`` (restraints.md) as text and, when it is numeric, as the ``band`` to
    shade (display units); ``check`` (lo, hi) the pass range of the kinematic check (display units,
    +-inf for one-sided), None if the variable is only summarised."""

    column: str
    label: str
    unit: str
    scale: float
    literature: str
    band: tuple[float, float] | None
    check: tuple[float, float] | None
    check_text: str
    log_scale: bool = False
    """Draw its distribution on a logarithmic axis (a quantity spread over decades)."""


KINEMATIC_VARIABLES = (
    KinematicVariable(
        "torso_pitch", "peak torso (HAT) pitch, forward of vertical", "deg", 1.0,
        "torso rotation of a few tens of degrees (about 25-45 deg from the initial recline), "
        "never a fold onto the thighs; check model 31-39 deg forward of vertical",
        None, (-math.inf, 60.0), "<= 60 deg forward of vertical"),
    KinematicVariable(
        "hip_excursion", "hip (H-point) forward excursion", "m", 1.0,
        "H-point 0.10-0.15 m (PMHS 48 km/h: 0.12-0.15 m)", (0.10, 0.15), (0.05, 0.20),
        "0.05-0.20 m"),
    KinematicVariable(
        "chest_excursion", "chest forward excursion", "m", 1.0,
        "0.2-0.3 m (Hybrid III, 56 km/h NCAP)", (0.2, 0.3), None, ""),
    KinematicVariable(
        "lap_belt_force", "peak lap-belt force", "kN", 1e-3,
        "about 5-9 kN (Hybrid III, 56 km/h NCAP, from memory); check model 11-14 kN",
        (5.0, 9.0), None, ""),
    KinematicVariable(
        "shoulder_belt_force", "peak shoulder-belt force", "kN", 1e-3,
        "7-10 kN at 48-56 km/h (PMHS 48 km/h: 7.8 +- 0.6 kN); up to 13 kN plausible at "
        "61.5 km/h with a rigid HAT", (7.0, 10.0), (5.0, 13.0), "5-13 kN"),
    KinematicVariable(
        "trunk_thigh_force", "peak trunk-thigh contact force", "kN", 1e-3,
        "small, a few kN (band drawn 0-5 kN; check model 4.7 kN)", (0.0, 5.0), None, ""),
    KinematicVariable(
        "max_penetration", "deepest penetration into a cabin surface", "mm", 1e3,
        "none (model check: contacts are not passed through); the feet follow the published "
        "heel law, which reaches 25 mm at 173 N per element", None, (-math.inf, 25.0),
        "<= 25 mm"),
    KinematicVariable(
        "seat_penetration", "deepest penetration of a thigh or back element into the seat",
        "mm", 1e3, "the cushions bottom out beyond their 20 mm travel", None,
        (-math.inf, 25.0), "<= 25 mm"),
    KinematicVariable(
        "seat_force", "peak seat force on the body (pan and back, normal and friction)", "kN",
        1e-3, "seat pan and anti-submarining ramp together a few kN to about 15 kN in frontal "
        "sled tests at 48-56 km/h (from memory; restraints.md gives none); shaded 2-15 kN",
        (2.0, 15.0), None, "", log_scale=True),
    KinematicVariable(
        "knee_panel_depth", "knee front beyond the instrument-panel line", "mm", 1e3,
        "drivers' knees sit about 200 mm from the knee bolster (Atkinson et al. 2009, "
        "restraints.md section 6); the publication has no panel (nor do the defaults: "
        "contacts.knee_bolster), so a knee beyond its line would have struck it",
        None, (-math.inf, 0.0), "<= 0 mm (negative: clearance)"),
    KinematicVariable(
        "kinetic_energy", "body's kinetic energy at impact (relative to the vehicle)", "J", 1.0,
        "at rest: the publication's accepted trials are \"stable braking postures\"; 1 J is the "
        "whole body moving at 0.16 m/s, or the trunk alone turning about the hip at 29 deg/s",
        None, (-math.inf, SETTLED_KINETIC_ENERGY_J), f"<= {SETTLED_KINETIC_ENERGY_J:g} J",
        log_scale=True),
)
"""The crash-kinematics outputs with the ranges of restraints.md sections 2 and 6, and the
motion of the braking posture when the crash begins."""


# ---------------------------------------------------------------------------------------------
# row selections
# ---------------------------------------------------------------------------------------------


def accepted_trials(trials: pd.DataFrame) -> pd.DataFrame:
    return trials.loc[trials["accepted"].eq(True)]


def crashed_trials(trials: pd.DataFrame) -> pd.DataFrame:
    """Crashed, stable trials with finite peak forces (the population of the force tables)."""
    keep = trials["crashed"].eq(True) & trials["unstable"].eq(False)
    out = trials.loc[keep]
    return out.loc[np.isfinite(out[list(OUTPUTS)].to_numpy(dtype=float)).all(axis=1)]


# ---------------------------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------------------------


def acceptance_table(trials: pd.DataFrame, protocol: dict[str, float] | None = None
                     ) -> pd.DataFrame:
    """Counts per acceptance criterion (a trial can fail more than one)."""
    p = {"max_pedal_force_N": 1200.0, "max_heel_distance_m": 0.30,
         "max_hat_com_height_m": 0.60, **(protocol or {})}
    n = len(trials)
    status = trials["status"].astype(str)
    rows = [
        ("total", "all stimulation sets", n),
        ("accepted", "accepted (every criterion met)", int(trials["accepted"].sum())),
        ("rejected", "rejected (any criterion)", int((~trials["accepted"].astype(bool)).sum())),
        ("rejected_pedal_force", f"BF outside [0, {p['max_pedal_force_N']:g}] N",
         int(trials["rejected_pedal_force"].sum())),
        ("rejected_heel_distance", f"HD outside [0, {p['max_heel_distance_m']:g}] m",
         int(trials["rejected_heel_distance"].sum())),
        ("rejected_hat_com_height", f"HAT COM not below {p['max_hat_com_height_m']:g} m",
         int(trials["rejected_hat_com_height"].sum())),
        ("rejected_unstable", "braking phase unstable", int(trials["rejected_unstable"].sum())),
        ("crashed", "crash simulated to the end", int(trials["crashed"].sum())),
        ("unstable_crash", "crash unstable", int(status.str.startswith("crash").sum())),
    ]
    frame = pd.DataFrame(rows, columns=["criterion", "description", "count"])
    frame["fraction"] = frame["count"] / n if n else np.nan
    return frame


def _describe(values: pd.Series) -> dict[str, float]:
    v = values.to_numpy(dtype=float)
    v = v[np.isfinite(v)]
    if not len(v):
        return {"n": 0, "mean": np.nan, "sd": np.nan, "min": np.nan, "max": np.nan}
    return {"n": len(v), "mean": float(v.mean()),
            "sd": float(v.std(ddof=1)) if len(v) > 1 else np.nan,
            "min": float(v.min()), "max": float(v.max())}


def pre_impact_table(trials: pd.DataFrame) -> pd.DataFrame:
    """Mean, SD, min and max of the pre-impact variables over the accepted trials."""
    data = accepted_trials(trials)
    rows = [{"variable": name, "description": label, "unit": unit, **_describe(data[name])}
            for name, label, unit in PRE_IMPACT_VARIABLES if name in data]
    return pd.DataFrame(rows)


def _r2_rmse(y: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    resid = y - p
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else np.nan
    return r2, float(np.sqrt(np.mean(resid**2)))


def peak_force_table(trials: pd.DataFrame, ours: RiskMap | None,
                     paper: RiskMap | None = None) -> pd.DataFrame:
    """Mean and SD of every peak over the crashed, stable trials, with (for F_RF, F_CF, F_AJ) our
    fit's n, r^2, RMSE (residual standard error), F and p, and the published map's r^2 and RMS
    error when it predicts the same accepted trials."""
    paper = paper or paper_risk_map()
    data = crashed_trials(trials)
    fit_rows = accepted_trials(data)
    pred = paper.predict(fit_rows["pedal_force"], fit_rows["heel_distance"],
                         fit_rows["knee_angle"]) if len(fit_rows) else None
    rows = []
    for name, label, unit in PEAK_VARIABLES:
        row: dict[str, Any] = {"variable": name, "description": label, "unit": unit,
                               **_describe(data[name])}
        if name in OUTPUTS and ours is not None:
            f = ours[name]
            row.update(fit_n=f.n_obs, r2=f.r2, rmse=f.rmse, f_statistic=f.f_statistic,
                       f_pvalue=f.f_pvalue)
            if pred is not None:
                r2, rms = _r2_rmse(fit_rows[name].to_numpy(dtype=float),
                                   np.asarray(getattr(pred, name)))
                row.update(paper_map_r2=r2, paper_map_rms_error=rms)
        rows.append(row)
    cols = ["variable", "description", "unit", "n", "mean", "sd", "min", "max", "fit_n", "r2",
            "rmse", "f_statistic", "f_pvalue", "paper_map_r2", "paper_map_rms_error"]
    return pd.DataFrame(rows).reindex(columns=cols)


def coefficient_comparison(ours: RiskMap | None, paper: RiskMap | None = None) -> pd.DataFrame:
    """One row per Eq. 2 coefficient: term, then per force our value and SE and Table 4's."""
    paper = paper or paper_risk_map()
    frame = pd.DataFrame({"coefficient": list(COEFFICIENT_NAMES),
                          "term": [TERMS[c] for c in COEFFICIENT_NAMES]})
    for force in OUTPUTS:
        if ours is not None:
            frame[f"{force}_ours"] = ours[force].coefficients
            frame[f"{force}_ours_se"] = ours[force].standard_errors
        frame[f"{force}_paper"] = paper[force].coefficients
        frame[f"{force}_paper_se"] = paper[force].standard_errors
    return frame


def injury_table(trials: pd.DataFrame) -> pd.DataFrame:
    """Fractions of the crashed, stable trials beyond the injury references of SPEC section 8."""
    data = crashed_trials(trials)
    n = len(data)
    dorsi = data["peak_dorsiflexion"].to_numpy(dtype=float)
    f_rf = data["F_RF"].to_numpy(dtype=float)
    f_cf = data["F_CF"].to_numpy(dtype=float)
    f_aj = data["F_AJ"].to_numpy(dtype=float)
    risk = np.asarray(ankle_injury_probability(f_aj)) if n else np.zeros(0)

    def frac(mask: np.ndarray) -> tuple[int, float]:
        count = int(np.sum(mask))
        return count, (count / n if n else np.nan)

    rows = []
    for measure, description, mask in (
        ("dorsiflexion_gt_45", f"peak dorsiflexion > {DORSIFLEXION_INJURY_DEG:g} deg "
         "(Begeman & Prasad 1990)", dorsi > DORSIFLEXION_INJURY_DEG),
        ("F_RF_gt_4000", f"F_RF > {CALCANEAL_FRACTURE_THRESHOLD_N:g} N (calcaneal fracture "
         "reference)", f_rf > CALCANEAL_FRACTURE_THRESHOLD_N),
        ("F_CF_gt_4000", f"F_CF > {CALCANEAL_FRACTURE_THRESHOLD_N:g} N",
         f_cf > CALCANEAL_FRACTURE_THRESHOLD_N),
        ("F_AJ_gt_6824", "F_AJ > 6.82 kN (50 % AIS 2+ risk, Kuppa et al. 2001)",
         f_aj > KUPPA_50_PERCENT_N),
    ):
        count, fraction = frac(mask)
        rows.append({"measure": measure, "description": description, "n": n, "count": count,
                     "value": fraction})
    rows.append({"measure": "kuppa_risk_mean", "description": "mean Kuppa P(AIS 2+) from F_AJ",
                 "n": n, "count": np.nan,
                 "value": float(risk.mean()) if n else np.nan})
    rows.append({"measure": "kuppa_risk_max", "description": "largest Kuppa P(AIS 2+) from F_AJ",
                 "n": n, "count": np.nan, "value": float(risk.max()) if n else np.nan})
    return pd.DataFrame(rows)


def peak_time_table(trials: pd.DataFrame,
                    pulse_duration: float | None = DEFAULT_PULSE_DURATION_S,
                    window: float | None = None) -> pd.DataFrame:
    """When the peaks occur (s after impact) over the crashed, stable trials: median, quartiles,
    the fraction within 60 ms (the publication's), within the pulse (t <= ``pulse_duration``),
    after it, and on the last 0.5 ms of the window (peak possibly cut off by the end of the
    simulation).  One row per peak of :data:`PEAK_VARIABLES`, then per kinematic peak that the
    study recorded.  ``pulse_duration`` None leaves the pulse columns empty.

    A force that stays 0 over the whole window (a heel that never touches the floor, a trunk
    that never meets the thighs) has no peak: its recorded time is the start of the window.
    Those trials are counted in ``n_unloaded`` and left out of every time statistic, which
    would otherwise count them as peaks at impact, within 60 ms."""
    data = crashed_trials(trials)
    rows = []
    names = [(name, label) for name, label, _ in PEAK_VARIABLES]
    names += [(v.column, v.label) for v in KINEMATIC_VARIABLES if f"t_{v.column}" in data]
    for name, label in names:
        t = data[f"t_{name}"].to_numpy(dtype=float)
        finite = np.isfinite(t)
        unloaded = np.zeros_like(finite)
        if name in FORCE_PEAKS and name in data:
            unloaded = finite & ~(data[name].to_numpy(dtype=float) > 0.0)
        t = t[finite & ~unloaded]
        row: dict[str, Any] = {"variable": name, "description": label, "n": len(t),
                               "n_unloaded": int(unloaded.sum()), "pulse_s": pulse_duration}
        if len(t):
            q1, med, q3 = np.percentile(t, [25, 50, 75])
            row.update(median_s=med, q1_s=q1, q3_s=q3, within_60ms=float(np.mean(
                t <= EARLY_PEAK_S)))
            if pulse_duration is not None:
                row["within_pulse"] = float(np.mean(t <= pulse_duration))
                row["after_pulse"] = float(np.mean(t > pulse_duration))
            if window is not None:
                row["at_window_end"] = float(np.mean(t >= window - 5e-4))
        rows.append(row)
    cols = ["variable", "description", "n", "n_unloaded", "median_s", "q1_s", "q3_s",
            "within_60ms", "pulse_s", "within_pulse", "after_pulse", "at_window_end"]
    return pd.DataFrame(rows).reindex(columns=cols)


# ---------------------------------------------------------------------------------------------
# fidelity (SPEC section 10)
# ---------------------------------------------------------------------------------------------


def _finite(values: pd.Series) -> np.ndarray:
    v = values.to_numpy(dtype=float)
    return v[np.isfinite(v)]


def calibration_table(trials: pd.DataFrame, settled_only: bool = False) -> pd.DataFrame:
    """Table 2 of the publication beside the accepted trials: our mean and SD, the mean's offset
    in target SDs, the SD ratio, and whether the mean lies within 0.5 target SD and the SD within
    30 % of the target SD.  ``settled_only``: over the accepted trials at rest at impact (kinetic
    energy at most :data:`SETTLED_KINETIC_ENERGY_J`; "not recorded" without that column), with
    no verdict (``mean_ok``, ``sd_ok`` and ``passed`` empty): not a target."""
    data = accepted_trials(trials)
    if settled_only:
        if "kinetic_energy" not in data:
            data = data.iloc[:0, :0]
        else:
            data = data.loc[data["kinetic_energy"].to_numpy(dtype=float)
                            <= SETTLED_KINETIC_ENERGY_J]
    rows = []
    for name, label, unit, mean, sd in CALIBRATION_TARGETS:
        row: dict[str, Any] = {"variable": name, "description": label, "unit": unit,
                               "target_mean": mean, "target_sd": sd,
                               "recorded": name in data}
        if name in data:
            d = _describe(data[name])
            offset = (d["mean"] - mean) / sd
            ratio = d["sd"] / sd
            mean_ok = bool(abs(offset) <= MEAN_TOLERANCE_SD) if math.isfinite(offset) else None
            sd_ok = bool(abs(ratio - 1.0) <= SD_TOLERANCE) if math.isfinite(ratio) else None
            row.update(n=d["n"], mean=d["mean"], sd=d["sd"], offset_sd=offset, sd_ratio=ratio)
            if not settled_only:   # the targets apply to the publication's protocol only
                row.update(mean_ok=mean_ok, sd_ok=sd_ok, passed=None if mean_ok is None
                           or sd_ok is None else mean_ok and sd_ok)
        rows.append(row)
    cols = ["variable", "description", "unit", "recorded", "n", "target_mean", "target_sd",
            "mean", "sd", "offset_sd", "sd_ratio", "mean_ok", "sd_ok", "passed"]
    return pd.DataFrame(rows).reindex(columns=cols)


def achilles_range(trials: pd.DataFrame) -> pd.DataFrame:
    """The braking Achilles tendon force over the accepted trials against 0.8-3 kN: one row for
    the 2nd-98th percentile range and one for min-max; each passes when it spans at least
    0.8-3 kN (low end <= 800 N and high end >= 3000 N)."""
    data = accepted_trials(trials)
    lo_t, hi_t = ACHILLES_RANGE_N
    recorded = "achilles_force" in data
    v = _finite(data["achilles_force"]) if recorded else np.zeros(0)
    rows = []
    for measure in ("percentile_2_98", "min_max"):
        row: dict[str, Any] = {"measure": measure, "recorded": recorded, "n": len(v),
                               "target_low": lo_t, "target_high": hi_t}
        if len(v):
            if measure == "min_max":
                low, high = float(v.min()), float(v.max())
            else:
                low, high = (float(x) for x in np.percentile(v, ACHILLES_PERCENTILES))
            row.update(low=low, high=high, passed=bool(low <= lo_t and high >= hi_t))
        rows.append(row)
    cols = ["measure", "recorded", "n", "low", "high", "target_low", "target_high", "passed"]
    return pd.DataFrame(rows).reindex(columns=cols)


def rebound_table(trials: pd.DataFrame,
                  pulse_duration: float = DEFAULT_PULSE_DURATION_S) -> pd.DataFrame:
    """Fraction of the crashed, stable trials whose overall F_CF (F_AJ, either) peak comes after
    the pulse: exactly the trials whose post-pulse load exceeded the load during the pulse (the
    peak during the pulse itself is not stored)."""
    data = crashed_trials(trials)
    late = {}
    for force in REBOUND_FORCES:
        t = data[f"t_{force}"].to_numpy(dtype=float)
        late[force] = np.where(np.isfinite(t), t > pulse_duration, np.nan)
    rows = []
    for name, mask in (*late.items(),
                       (" or ".join(REBOUND_FORCES), np.fmax(*late.values()))):
        m = mask[np.isfinite(mask)]
        rows.append({"variable": name, "n": len(m), "pulse_s": pulse_duration,
                     "count": int(m.sum()), "fraction": float(m.mean()) if len(m) else np.nan})
    return pd.DataFrame(rows)


def share_within(values: np.ndarray, low: float, high: float) -> tuple[int, float]:
    """Count and share of ``values`` in [``low``, ``high``], ends included (share NaN when there
    are none): the measure of the kinematic checks and of the plausibility rules."""
    ok = (values >= low) & (values <= high)
    return int(ok.sum()), float(ok.mean()) if len(values) else np.nan


def kinematic_check_table(trials: pd.DataFrame) -> pd.DataFrame:
    """The kinematic checks over the crashed, stable trials: the fraction inside each check's
    range and whether at least 95 % are ("not recorded": ``recorded`` False, no numbers)."""
    data = crashed_trials(trials)
    rows = []
    for var in KINEMATIC_VARIABLES:
        if var.check is None:
            continue
        lo, hi = var.check
        row: dict[str, Any] = {"variable": var.column, "description": var.label,
                               "unit": var.unit, "target": var.check_text, "low": lo,
                               "high": hi, "recorded": var.column in data,
                               "required_fraction": PASS_FRACTION}
        if var.column in data:
            v = _finite(data[var.column]) * var.scale
            count, fraction = share_within(v, lo, hi)
            row.update(n=len(v), count=count, fraction=fraction,
                       passed=bool(fraction >= PASS_FRACTION) if len(v) else None)
        rows.append(row)
    cols = ["variable", "description", "unit", "target", "low", "high", "recorded", "n",
            "count", "fraction", "required_fraction", "passed"]
    return pd.DataFrame(rows).reindex(columns=cols)


def kinematic_summary_table(trials: pd.DataFrame, window: float | None = None) -> pd.DataFrame:
    """Median, 5th and 95th percentile, min and max (display units) of each kinematic output over
    the crashed, stable trials, beside the literature range (restraints.md); with the crash
    ``window`` (s), the fraction of peaks on its last 0.5 ms (``at_window_end``: the peak may
    have been cut off, the value is then a lower bound)."""
    data = crashed_trials(trials)
    rows = []
    for var in KINEMATIC_VARIABLES:
        row: dict[str, Any] = {"variable": var.column, "description": var.label,
                               "unit": var.unit, "recorded": var.column in data,
                               "literature": var.literature,
                               "band_low": var.band[0] if var.band else np.nan,
                               "band_high": var.band[1] if var.band else np.nan}
        if var.column in data:
            v = _finite(data[var.column]) * var.scale
            row["n"] = len(v)
            if len(v):
                p5, med, p95 = np.percentile(v, [5, 50, 95])
                row.update(median=med, p5=p5, p95=p95, min=float(v.min()), max=float(v.max()))
            if window is not None and f"t_{var.column}" in data:
                t = _finite(data[f"t_{var.column}"])
                row["at_window_end"] = float(np.mean(t >= window - 5e-4)) if len(t) else np.nan
        rows.append(row)
    cols = ["variable", "description", "unit", "recorded", "n", "median", "p5", "p95", "min",
            "max", "at_window_end", "band_low", "band_high", "literature"]
    return pd.DataFrame(rows).reindex(columns=cols)


def fidelity_tables(trials: pd.DataFrame,
                    pulse_duration: float = DEFAULT_PULSE_DURATION_S,
                    window: float | None = None) -> dict[str, pd.DataFrame]:
    """Every table of the Fidelity section, by name: ``calibration`` (and
    ``calibration_settled``, over the accepted trials at rest at impact), ``achilles``,
    ``peak_times`` (F_RF, F_CF, F_AJ, F_AT, with ``meets_publication``: at least 95 % within
    60 ms), ``rebound``, ``kinematic_checks`` and ``kinematics``."""
    times = peak_time_table(trials, pulse_duration, window)
    times = times.loc[times["variable"].isin(TIMED_FORCES)].set_index("variable")
    times = times.reindex(list(TIMED_FORCES)).reset_index()
    times["meets_publication"] = [bool(x >= PASS_FRACTION) if math.isfinite(x) else None
                                  for x in times["within_60ms"].astype(float)]
    return {
        "calibration": calibration_table(trials),
        "calibration_settled": calibration_table(trials, settled_only=True),
        "achilles": achilles_range(trials),
        "peak_times": times,
        "rebound": rebound_table(trials, pulse_duration),
        "kinematic_checks": kinematic_check_table(trials),
        "kinematics": kinematic_summary_table(trials, window),
    }


def _json_value(x: Any) -> Any:
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    if x is None or (isinstance(x, float) and math.isnan(x)) or x is pd.NA:
        return None
    return x


def fidelity_records(tables: dict[str, pd.DataFrame]) -> dict[str, list[dict[str, Any]]]:
    """The fidelity tables as JSON-ready records (NaN as None)."""
    return {name: [{k: _json_value(v) for k, v in row.items()}
                   for row in frame.to_dict("records")]
            for name, frame in tables.items()}


def fidelity_csv(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """The fidelity tables stacked into one frame, the table's name in column ``section``."""
    return pd.concat([frame.assign(section=name) for name, frame in tables.items()],
                     ignore_index=True).pipe(
        lambda f: f.reindex(columns=["section"] + [c for c in f.columns if c != "section"]))


def domain_coverage(trials: pd.DataFrame) -> dict[str, float]:
    """Fraction of the accepted trials inside the published domain of validity, per variable."""
    data = accepted_trials(trials)
    out: dict[str, float] = {"n": len(data)}
    inside = np.ones(len(data), dtype=bool)
    for key, column in (("BF", "pedal_force"), ("HD", "heel_distance"), ("KA", "knee_angle")):
        lo, hi = DOMAIN[key]
        v = data[column].to_numpy(dtype=float)
        ok = (v >= lo) & (v <= hi)
        out[key] = float(ok.mean()) if len(v) else np.nan
        inside &= ok
    out["all"] = float(inside.mean()) if len(data) else np.nan
    return out


# ---------------------------------------------------------------------------------------------
# formatting
# ---------------------------------------------------------------------------------------------


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool | np.bool_):
        return str(bool(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    if not math.isfinite(v):
        return "–"
    if v == 0:
        return "0"
    if abs(v) >= 1e5 or abs(v) < 1e-3:
        return f"{v:.{digits - 1}e}"
    decimals = max(0, digits - 1 - int(math.floor(math.log10(abs(v)))))
    return f"{v:.{decimals}f}"


def _fmt_p(p: Any) -> str:
    if p is None or not math.isfinite(float(p)):
        return "–"
    p = float(p)
    return "< 1e-300" if p == 0.0 else (f"{p:.2e}" if p < 1e-3 else f"{p:.3f}")


def _pct(x: Any) -> str:
    if x is None or not math.isfinite(float(x)):
        return "–"
    return f"{100 * float(x):.1f} %"


def paper_style(value: float, se: float) -> str:
    """A coefficient as in Table 4: mantissa(SE mantissa)e exponent, e.g. 1.741(0.764)e3."""
    if not (math.isfinite(value) and math.isfinite(se)):
        return "–"
    if value == 0:
        return f"0({se:.3g})"
    exp = int(math.floor(math.log10(abs(value))))
    scale = 10.0**exp
    return f"{value / scale:.3f}({se / scale:.3f})e{exp}"


def _md(header: list[str], rows: list[list[str]], align: str | None = None) -> str:
    align = align or "l" + "r" * (len(header) - 1)
    marks = {"l": "---", "r": "---:", "c": ":---:"}
    lines = ["| " + " | ".join(header) + " |",
             "| " + " | ".join(marks[a] for a in align) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------------------------


def _load_study(study_dir: Path) -> dict[str, Any]:
    path = study_dir / STUDY
    if not path.is_file():
        raise StudyError(f"{study_dir} has no {STUDY}: run 'brake-env study' to finish it")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise StudyError(f"{path} is not valid JSON: {exc}") from None


def _save(fig: Any, path: Path, dpi: int = 110) -> None:
    fig.savefig(path, dpi=dpi)


def write_report(study_dir: str | os.PathLike[str]) -> Path:
    """Write ``report.md``, the CSV tables, ``risk_map_fit.json`` and the figures of a finished
    study; returns the path of ``report.md``.

    Raises :class:`~agents.baseline.StudyError` (a ValueError) if the directory holds no finished
    study.
    """
    from agents.figures import (
        RISK_MAP_KA,
        fit_quality_figure,
        kinematics_figure,
        peaks_vs_predictors_figure,
        risk_map_figure,
    )
    from agents.plausibility import (
        draw_extreme_trials,
        extreme_trials,
        plausibility_markdown,
        plausibility_table,
        study_params,
    )
    from brake_env.model.pulse import CrashPulse

    root = Path(study_dir)
    if not root.is_dir():
        raise StudyError(f"study directory {root} does not exist")
    study = _load_study(root)
    trials = read_trials(root)
    tables_dir = root / "tables"
    figures_dir = root / "figures"
    tables_dir.mkdir(exist_ok=True)
    figures_dir.mkdir(exist_ok=True)

    paper = paper_risk_map()
    fit_error = None
    try:
        ours: RiskMap | None = fit(trials)
    except ValueError as exc:
        ours, fit_error = None, str(exc)
    if ours is not None:
        (root / "risk_map_fit.json").write_text(
            json.dumps(ours.to_dict(), indent=2, allow_nan=False) + "\n", encoding="utf-8")

    pulse = study.get("pulse", {})
    recorded_pulse = pulse.get("duration_s")
    pulse_duration = float(recorded_pulse) if recorded_pulse is not None \
        else DEFAULT_PULSE_DURATION_S
    margin = (study.get("params", {}).get("protocol", {}) or {}).get("crash_margin")
    window = pulse_duration + margin if recorded_pulse is not None and margin is not None \
        else None

    acceptance = acceptance_table(trials, study.get("acceptance"))
    pre = pre_impact_table(trials)
    peaks = peak_force_table(trials, ours, paper)
    coefs = coefficient_comparison(ours, paper)
    injury = injury_table(trials)
    times = peak_time_table(trials, pulse_duration, window)
    coverage = domain_coverage(trials)
    fidelity = fidelity_tables(trials, pulse_duration, window)
    params = study_params(study)
    plausibility = plausibility_table(trials, params, pulse_duration)
    csv = {"acceptance": acceptance, "pre_impact": pre, "peak_forces": peaks,
           "coefficients": coefs, "injury": injury, "peak_times": times,
           "fidelity": fidelity_csv(fidelity), "plausibility": plausibility}
    for name, frame in csv.items():
        frame.to_csv(tables_dir / f"{name}.csv", index=False, float_format="%.10g")
    (root / "fidelity.json").write_text(json.dumps(
        {"pulse_duration_s": pulse_duration, "pulse_duration_recorded": recorded_pulse is not None,
         "pass_fraction": PASS_FRACTION, **fidelity_records(fidelity)},
        indent=2, allow_nan=False) + "\n", encoding="utf-8")

    # Figures.
    figures = []
    has_crashes = len(crashed_trials(trials)) > 0
    if has_crashes:
        _save(peaks_vs_predictors_figure(trials), figures_dir / "peaks_vs_predictors.png")
        figures.append(("peaks_vs_predictors.png", "Peak F_RF, F_CF and F_AJ against BF, HD and "
                        "KA (one point per crashed, stable trial; dashed: injury reference)."))
    maps, titles = [paper], [f"publication ({PAPER_SOURCE})"]
    if ours is not None:
        maps.append(ours)
        titles.append(f"our fit ({ours.source})")
    for force in OUTPUTS:
        fig = risk_map_figure(force, maps, trials if has_crashes else None, titles=titles)
        _save(fig, figures_dir / f"risk_map_{force}.png")
        figures.append((f"risk_map_{force}.png",
                        f"Risk map of {force} over BF x HD at KA = "
                        + ", ".join(f"{k:g}" for k in RISK_MAP_KA) + " deg: publication's "
                        "coefficients (left) and our fit (right); thick contour: injury "
                        "reference; hatched: negative raw prediction; white dots: our trials "
                        "within 10 deg of the knee angle."))
    if has_crashes:
        short = ["publication", "our fit"][:len(maps)]
        _save(fit_quality_figure(trials, maps, short), figures_dir / "fit_quality.png")
        figures.append(("fit_quality.png", "Simulated against predicted peak forces, for the "
                        "published map and our fit (diagonal: perfect prediction)."))

    kinematic_recorded = [v for v in KINEMATIC_VARIABLES if v.column in trials]
    if has_crashes and kinematic_recorded:
        _save(kinematics_figure(trials, kinematic_recorded, achilles_range_n=ACHILLES_RANGE_N),
              figures_dir / "kinematics.png")
        figures.append(("kinematics.png", "Distributions of the crash kinematics over the "
                        "crashed, stable trials (and of the braking Achilles tendon force over "
                        "the accepted trials): green, the range of the kinematic check; orange "
                        "hatched, the literature range (restraints.md); dashed, the median."))

    extremes = extreme_trials(trials, params, pulse_duration)
    drawn, not_drawn = None, ""
    if params is None:
        not_drawn = "this version cannot read the parameters in study.json"
    elif "pulse_samples" not in study:
        not_drawn = "study.json does not record the pulse's samples"
    else:
        drawn = draw_extreme_trials(trials, extremes, params,
                                    CrashPulse.from_dict(study["pulse_samples"]), figures_dir)
    plausible = plausibility_markdown(plausibility, drawn, not_drawn)

    text = _markdown(root, study, trials, acceptance, pre, peaks, coefs, injury, times,
                     coverage, ours, fit_error, figures, window, fidelity, pulse_duration,
                     recorded_pulse is not None, plausible)
    path = root / "report.md"
    path.write_text(text, encoding="utf-8")
    return path


MACHINE_NOT_RECORDED = "machine not recorded"
"""The provenance of a study.json written before studies recorded their machines."""


def _machine_provenance(study: dict[str, Any]) -> tuple[str, str | None]:
    """The provenance table's machine cell, and for a study computed on more than one machine
    or software stack the note to show beneath the table (None otherwise)."""
    machines = study.get("machines")
    if not machines:
        return MACHINE_NOT_RECORDED, None
    labels = "; ".join(machine_label(m) for m in machines)
    if not study.get("mixed_machines"):
        return labels, None
    known = len({m["platform_key"] for m in machines if m["record"] is not None})
    unknown = sum(m["n_chunks"] for m in machines if m["record"] is None)
    parts = [f"computed on {known} machine{'s' if known > 1 else ''}/software "
             f"stack{'s' if known > 1 else ''}"] if known else []
    if unknown:
        parts.append(f"{unknown} chunk{'s' if unknown > 1 else ''} of unknown origin (the "
                     "machine that computed them is not recorded)")
    where = " and ".join(parts)
    note = (f"**Mixed machines**: {where}: {labels}; rows from different machines agree within "
            "the documented cross-machine tolerance (docs/reproducibility.md), not bit for "
            "bit.\n")
    return f"**mixed**: {where} (see below)", note


def _markdown(root: Path, study: dict[str, Any], trials: pd.DataFrame, acceptance: pd.DataFrame,
              pre: pd.DataFrame, peaks: pd.DataFrame, coefs: pd.DataFrame,
              injury: pd.DataFrame, times: pd.DataFrame, coverage: dict[str, float],
              ours: RiskMap | None, fit_error: str | None, figures: list[tuple[str, str]],
              window: float | None, fidelity: dict[str, pd.DataFrame], pulse_duration: float,
              pulse_recorded: bool, plausibility: list[str]) -> str:
    t = study.get("timing", {})
    v = study.get("versions", {})
    pulse = study.get("pulse", {})
    machine, mixed_note = _machine_provenance(study)
    out: list[str] = []
    out.append("# Random-activation baseline study\n")
    out.append("Hardin, Su & van den Bogert (2004) method (SPEC.md section 8): uniform random "
               "stimulation of the six right-leg muscles, braking for every set, acceptance "
               "(SPEC section 7), crash for every accepted set, and the quadratic regression "
               "(Eq. 2) of the peak forces on BF, HD and KA.\n")
    info = [
        ["stimulation sets (n)", str(study.get("n", len(trials)))],
        ["seed", f"{study.get('seed')} (`{study.get('stimulation', {}).get('generator', '')}`)"],
        ["chunk size / chunks", f"{study.get('chunk_size')} / {study.get('n_chunks')}"],
        ["model parameters (hash)", f"`{study.get('params_hash')}`"],
        ["crash pulse", f"{pulse.get('name')} (delta-v {_fmt(pulse.get('delta_v_km_h'))} km/h, "
                        f"{_fmt(1e3 * pulse.get('duration_s', math.nan))} ms, peak "
                        f"{_fmt(pulse.get('peak_deceleration_g'))} g; key `{pulse.get('key')}`)"],
        ["crash window", "–" if window is None else f"{1e3 * window:g} ms after impact"],
        ["versions", ", ".join(f"{k} {val}" for k, val in v.items())],
        ["machine", machine],
        ["wall time (this run)", f"{_fmt(t.get('wall_time_s'))} s, "
                                 f"{_fmt(t.get('trials_per_second'))} trials/s, "
                                 f"{_pct(t.get('simulation_fraction'))} inside simulate_trials "
                                 f"({t.get('mode')}; {t.get('chunks_computed')} chunks simulated, "
                                 f"{t.get('chunks_reused')} reused)"],
        ["wall time (all runs)", f"{_fmt(t.get('total_wall_time_s'))} s over {t.get('runs')} "
                                 f"run(s)"],
        ["trials.parquet sha256", f"`{study.get('files', {}).get('trials_sha256')}`"],
    ]
    out.append(_md(["", ""], info, "ll") + "\n")
    if mixed_note is not None:
        out.append(mixed_note)

    out.append("## Acceptance\n")
    out.append(_md(["criterion", "count", "fraction"],
                   [[r.description, str(r.count), _pct(r.fraction)]
                    for r in acceptance.itertuples()]) + "\n")
    out.append("A trial can fail more than one criterion. Table: "
               "[tables/acceptance.csv](tables/acceptance.csv).\n")

    n_acc = int(acceptance.loc[acceptance.criterion == "accepted", "count"].iloc[0])
    out.append(f"## Pre-impact variables (accepted trials, n = {n_acc})\n")
    out.append(_md(["variable", "unit", "mean", "SD", "min", "max"],
                   [[r.description, r.unit, _fmt(r.mean), _fmt(r.sd), _fmt(r.min), _fmt(r.max)]
                    for r in pre.itertuples()]) + "\n")
    dom = DOMAIN
    out.append(f"Inside the publication's domain of validity (BF {dom['BF'][0]:g}-"
               f"{dom['BF'][1]:g} N, HD {dom['HD'][0]:g}-{dom['HD'][1]:g} m, KA "
               f"{dom['KA'][0]:g} to {dom['KA'][1]:g} deg): BF {_pct(coverage.get('BF'))}, HD "
               f"{_pct(coverage.get('HD'))}, KA {_pct(coverage.get('KA'))}, all three "
               f"{_pct(coverage.get('all'))} of the accepted trials. Table: "
               "[tables/pre_impact.csv](tables/pre_impact.csv).\n")

    n_crash = int(peaks["n"].iloc[0]) if len(peaks) else 0
    out.append(f"## Peak crash forces (crashed, stable trials, n = {n_crash}) and the Eq. 2 "
               "fit\n")
    rows = []
    for r in peaks.itertuples():
        rows.append([f"{r.variable} ({r.unit})", _fmt(r.mean), _fmt(r.sd), _fmt(r.min),
                     _fmt(r.max), _fmt(r.r2, 3), _fmt(r.rmse), _fmt(r.f_statistic),
                     _fmt_p(r.f_pvalue), _fmt(r.paper_map_r2, 3),
                     _fmt(r.paper_map_rms_error)])
    out.append(_md(["peak", "mean", "SD", "min", "max", "our r²", "our RMSE (N)", "F", "p",
                    "paper map r²", "paper map RMS error (N)"], rows) + "\n")
    if ours is None:
        out.append(f"No fit: {fit_error}\n")
    else:
        out.append(f"Our fit: ordinary least squares of Eq. 2 on {ours['F_RF'].n_obs} accepted, "
                   "crashed, stable trials (statsmodels); RMSE is the residual standard error "
                   "sqrt(SSR / (n - 10)). *Paper map* columns: the publication's Table 4 "
                   "coefficients predicting the same trials (r² = 1 - SSR / SST, negative when "
                   "worse than the mean). SPEC.md lists no r² of the publication's own fits "
                   "to compare with. Table: [tables/peak_forces.csv](tables/peak_forces.csv).\n")

    out.append("## Coefficients: our fit beside the publication's (Table 4)\n")
    out.append("Value(standard error)e exponent, units giving N with BF in N, HD in m, KA in "
               "deg.\n")
    header = ["coefficient", "term"]
    for force in OUTPUTS:
        header += [f"{force} ours", f"{force} paper"]
    rows = []
    for r in coefs.to_dict("records"):
        row = [r["coefficient"], r["term"]]
        for force in OUTPUTS:
            row.append(paper_style(r[f"{force}_ours"], r[f"{force}_ours_se"])
                       if ours is not None else "–")
            row.append(paper_style(r[f"{force}_paper"], r[f"{force}_paper_se"]))
        rows.append(row)
    out.append(_md(header, rows, "ll" + "r" * (len(header) - 2)) + "\n")
    out.append("Table: [tables/coefficients.csv](tables/coefficients.csv); our map as JSON: "
               "[risk_map_fit.json](risk_map_fit.json).\n")

    out.append(f"## Injury references (crashed, stable trials, n = {n_crash})\n")
    rows = []
    for r in injury.itertuples():
        count = "–" if not math.isfinite(float(r.count)) else str(int(r.count))
        value = _pct(r.value) if r.measure.endswith(("gt_45", "gt_4000", "gt_6824")) \
            else _fmt(r.value, 3)
        rows.append([r.description, count, value])
    out.append(_md(["measure", "count", "fraction / value"], rows) + "\n")
    out.append("Table: [tables/injury.csv](tables/injury.csv).\n")

    out.append("## When the peaks occur\n")
    rows = []
    for r in times.itertuples():
        rows.append([r.description, str(int(r.n_unloaded)), _fmt(1e3 * r.median_s, 3),
                     _fmt(1e3 * r.q1_s, 3), _fmt(1e3 * r.q3_s, 3), _pct(r.within_60ms),
                     _pct(r.after_pulse), _pct(r.at_window_end)])
    out.append(_md(["peak", "never loaded", "median (ms)", "Q1 (ms)", "Q3 (ms)", "within 60 ms",
                    "after the pulse", "at the window end"], rows) + "\n")
    notes = ["The publication's peaks occurred within 60 ms of impact. Peaks on the last 0.5 ms "
             "of the crash window may have been cut off by the end of the simulation. A force "
             "that stays 0 through the crash (never loaded) has no peak time and is left out "
             "of the time columns. Table: [tables/peak_times.csv](tables/peak_times.csv)."]
    late = times.set_index("variable")["after_pulse"]
    late_forces = [f for f in OUTPUTS if f in late and math.isfinite(late[f]) and late[f] > 0.5]
    if late_forces:
        notes.append(f"**Note:** most peaks of {', '.join(late_forces)} occur after the crash "
                     "pulse has ended, unlike the publication's; the regression then describes "
                     "that late event (see the time series of a single trial with "
                     "`brake-env simulate --plot`).")
    out.append(" ".join(notes) + "\n")

    out.extend(_fidelity_markdown(fidelity, pulse_duration, pulse_recorded,
                                  any(name == "kinematics.png" for name, _ in figures),
                                  plausibility))

    out.append("## Figures\n")
    for name, caption in figures:
        out.append(f"**{name}**: {caption}\n")
        out.append(f"![{name}](figures/{name})\n")
    return "\n".join(out)


NOT_RECORDED = "not recorded"


def _verdict(passed: Any) -> str:
    if passed is None or (isinstance(passed, float) and math.isnan(passed)):
        return "–"
    return "**pass**" if bool(passed) else "**FAIL**"


def _scaled(value: Any, scale: float, digits: int = 3) -> str:
    try:
        return _fmt(float(value) * scale, digits)
    except (TypeError, ValueError):
        return "–"


def _fidelity_markdown(tables: dict[str, pd.DataFrame], pulse_duration: float,
                       pulse_recorded: bool, has_figure: bool,
                       plausibility: list[str] | None = None) -> list[str]:
    """The Fidelity section (SPEC.md section 10; restraints.md sections 2 and 6), with the
    ``plausibility`` subsection's lines after the crash kinematics."""
    out = ["## Fidelity\n",
           "What the model must reproduce (SPEC.md section 10) and the literature ranges of the "
           "crash kinematics (reference/restraints.md sections 2 and 6), beside this study. "
           "Every number is in [tables/fidelity.csv](tables/fidelity.csv) (column `section`) "
           "and [fidelity.json](fidelity.json).\n"]
    verdicts: list[tuple[str, Any]] = []
    missing: list[str] = []

    cal = tables["calibration"]
    n_acc = int(cal["n"].dropna().max()) if cal["n"].notna().any() else 0
    out.append(f"### Calibration targets (Table 2 of the publication; accepted trials, "
               f"n = {n_acc})\n")
    rows = []
    for r in cal.to_dict("records"):
        target = f"{_fmt(r['target_mean'], 3)} ({_fmt(r['target_sd'], 3)})"
        if not r["recorded"]:
            rows.append([f"{r['description']} ({r['unit']})", target, NOT_RECORDED, "–", "–",
                         "–"])
            missing.append(f"Table 2 {r['variable']}")
            continue
        rows.append([f"{r['description']} ({r['unit']})", target,
                     f"{_fmt(r['mean'], 3)} ({_fmt(r['sd'], 3)})",
                     f"{r['offset_sd']:+.2f}" if math.isfinite(r["offset_sd"]) else "–",
                     _fmt(r["sd_ratio"], 3), _verdict(r["passed"])])
        verdicts.append((f"Table 2 {r['variable']}", r["passed"]))
    out.append(_md(["variable", "target mean (SD)", "ours mean (SD)",
                    "mean offset (target SDs)", "SD ratio (ours / target)", "verdict"],
                   rows) + "\n")
    out.append(f"Pass: mean within {MEAN_TOLERANCE_SD:g} target SD and SD within "
               f"{100 * SD_TOLERANCE:.0f} % of the target SD (ratio "
               f"{1 - SD_TOLERANCE:g}-{1 + SD_TOLERANCE:g}).\n")
    settled = tables["calibration_settled"]
    if settled["recorded"].any():
        n_settled = int(settled["n"].dropna().max()) if settled["n"].notna().any() else 0
        rows = [[f"{r['description']} ({r['unit']})",
                 f"{_fmt(r['mean'], 3)} ({_fmt(r['sd'], 3)})",
                 f"{r['offset_sd']:+.2f}" if math.isfinite(r["offset_sd"]) else "–",
                 _fmt(r["sd_ratio"], 3)]
                for r in settled.to_dict("records")]
        out.append(f"The same over the {n_settled} accepted trials at rest at impact (kinetic "
                   f"energy at most {SETTLED_KINETIC_ENERGY_J:g} J; the publication calls its "
                   "accepted trials \"stable braking postures\", its criteria do not test it). "
                   "Not a target, so no verdict: it shows how much of each spread comes from "
                   "drivers still moving when the crash begins.\n")
        out.append(_md(["variable", "ours mean (SD)", "mean offset (target SDs)",
                        "SD ratio (ours / target)"], rows) + "\n")

    ach = tables["achilles"]
    lo_t, hi_t = ACHILLES_RANGE_N
    if not bool(ach["recorded"].iloc[0]):
        out.append(f"Braking Achilles tendon force (target: spans at least {lo_t / 1e3:g}-"
                   f"{hi_t / 1e3:g} kN over the accepted trials): {NOT_RECORDED}.\n")
        missing.append("Achilles force range")
    else:
        rows = []
        labels = {"percentile_2_98": "2nd-98th percentile", "min_max": "min-max"}
        for r in ach.to_dict("records"):
            rows.append([labels[r["measure"]], str(int(r["n"])),
                         f"{_scaled(r['low'], 1e-3)}-{_scaled(r['high'], 1e-3)} kN",
                         f"spans at least {lo_t / 1e3:g}-{hi_t / 1e3:g} kN",
                         _verdict(r["passed"])])
            verdicts.append((f"Achilles force {labels[r['measure']]}", r["passed"]))
        out.append(_md(["braking Achilles tendon force (accepted trials)", "n", "range",
                        "target", "verdict"], rows) + "\n")

    times = tables["peak_times"]
    counted = times["n"] + times["n_unloaded"]
    n_crash = int(counted.max()) if len(times) and counted.notna().any() else 0
    pulse_ms = 1e3 * pulse_duration
    pulse_note = "" if pulse_recorded else " (not in study.json: 100 ms assumed)"
    out.append(f"### Peak times (crashed, stable trials, n = {n_crash}; pulse "
               f"{pulse_ms:g} ms{pulse_note})\n")
    rows = []
    for r in times.to_dict("records"):
        recorded = math.isfinite(float(r["n"]))
        if recorded and not r["n"] and r["n_unloaded"]:
            # recorded, but the force stayed 0 in every crash: no peak to time
            rows.append([str(r["variable"]), f"all {int(r['n_unloaded'])}", "–", "–", "–", "–",
                         "–"])
            continue
        if not recorded or not r["n"]:
            missing_text = NOT_RECORDED if not recorded else "no trials"
            rows.append([str(r["variable"]), missing_text, "–", "–", "–", "–", "–"])
            missing.append(f"{r['variable']} peak time")
            continue
        rows.append([str(r["variable"]), str(int(r["n_unloaded"])),
                     _fmt(1e3 * r["median_s"], 3), _pct(r["within_60ms"]),
                     _pct(r["within_pulse"]), _pct(r["after_pulse"]),
                     _verdict(r["meets_publication"])])
        verdicts.append((f"{r['variable']} peak within 60 ms", r["meets_publication"]))
    out.append(_md(["peak", "never loaded (no peak)", "median (ms)",
                    "within 60 ms (publication)", f"within the pulse (0-{pulse_ms:g} ms)",
                    "after the pulse", f"verdict (>= {100 * PASS_FRACTION:.0f} % within 60 ms)"],
                   rows) + "\n")
    out.append("Fractions are of the trials in which the force was nonzero at some time of the "
               "crash window; a force that stays 0 has no peak time.\n")
    reb = tables["rebound"]
    parts = [f"{r.variable} {_pct(r.fraction)} ({r.count} of {r.n})" for r in reb.itertuples()]
    out.append("**Rebound check**: fraction of the crashed trials whose F_CF or F_AJ peak "
               "after the pulse exceeds the peak during the pulse: " + "; ".join(parts)
               + ". The peak during the pulse is not stored; these are the trials whose "
               "overall peak comes after the pulse, which are exactly the trials whose "
               "post-pulse load was the harder.\n")

    checks = tables["kinematic_checks"]
    kin = tables["kinematics"]
    out.append(f"### Crash kinematics against the literature (crashed, stable trials, "
               f"n = {n_crash})\n")
    rows = []
    for r in checks.to_dict("records"):
        label = f"{r['description']} ({r['unit']})"
        if not r["recorded"]:
            rows.append([label, r["target"], NOT_RECORDED, "–"])
            missing.append(f"{r['variable']} {r['target']}")
            continue
        rows.append([label, r["target"], f"{_pct(r['fraction'])} ({int(r['count'])} of "
                     f"{int(r['n'])})", _verdict(r["passed"])])
        verdicts.append((f"{r['variable']} {r['target']}", r["passed"]))
    out.append(_md(["check", "target", "trials meeting it",
                    f"verdict (>= {100 * PASS_FRACTION:.0f} % of trials)"], rows) + "\n")
    rows = []
    for r in kin.to_dict("records"):
        label = f"{r['description']} ({r['unit']})"
        if not r["recorded"]:
            rows.append([label, NOT_RECORDED, "–", "–", "–", r["literature"]])
            continue
        rows.append([label, _fmt(r["median"], 3), _fmt(r["p5"], 3), _fmt(r["p95"], 3),
                     f"{_fmt(r['min'], 3)} to {_fmt(r['max'], 3)}", r["literature"]])
    out.append(_md(["output", "median", "5th pct", "95th pct", "min to max",
                    "literature (restraints.md)"], rows, "lrrrrl") + "\n")
    cut = [f"{r['description']} ({_pct(r['at_window_end'])})" for r in kin.to_dict("records")
           if math.isfinite(float(r["at_window_end"])) and r["at_window_end"] > 0.5]
    if cut:
        out.append("**Peaks cut off by the crash window**: most peaks of " + "; ".join(cut)
                   + " lie on the window's last 0.5 ms, so those values are lower bounds "
                   "(the motion was still growing when the simulation ended).\n")
    if not kin["recorded"].any():
        out.append("This study predates the kinematic outputs (trials.parquet has none of "
                   "their columns): re-run it with the current model to fill this part.\n")
    elif has_figure:
        out.append("Distributions: [figures/kinematics.png](figures/kinematics.png).\n")
    out.extend(plausibility or [])

    decided = [(name, bool(p)) for name, p in verdicts
               if p is not None and not (isinstance(p, float) and math.isnan(p))]
    failed = [name for name, p in decided if not p]
    summary = f"**Fidelity summary**: {len(decided) - len(failed)} of {len(decided)} checks pass"
    if failed:
        summary += "; failing: " + ", ".join(failed)
    if missing:
        summary += f"; {len(missing)} not recorded by this study: " + ", ".join(missing)
    out.append(summary + ".\n")
    return out
