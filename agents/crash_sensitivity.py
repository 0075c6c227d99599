"""Sensitivity of the crash outputs to the parameters that the publication does not give.

The calibration (:mod:`agents.calibration`) fits the unpublished parameters to braking facts
only and never looks at a crash.  :func:`crash_sensitivity` reports what those choices, and the
restraint estimates of reference/restraints.md, do to the crash: each variant of
:data:`VARIANTS` changes one parameter from the defaults, runs the same random stimulation sets
(common random numbers) through braking and the crash, and :func:`summarise` gives the braking
ankle and knee angles, the peak forces, when they peak and the torso kinematics over the
accepted trials.  It reports; it tunes nothing.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from agents.report import EARLY_PEAK_S
from brake_env.injury import DORSIFLEXION_INJURY_DEG
from brake_env.params import ModelParams
from brake_env.simulator.trial import simulate_trials

DEFAULTS = ModelParams()
ANKLE = DEFAULTS.muscles.ankle_reference_deg
VARIANTS: list[tuple[str, dict[str, dict[str, Any]]]] = [
    ("defaults", {}),
    (f"ankle reference {ANKLE - 10:g} deg", {"muscles": {"ankle_reference_deg": ANKLE - 10}}),
    (f"ankle reference {ANKLE + 10:g} deg", {"muscles": {"ankle_reference_deg": ANKLE + 10}}),
    ("friction v0 0.10 m/s", {"contacts": {"friction_velocity": 0.10}}),
    ("friction v0 0.30 m/s", {"contacts": {"friction_velocity": 0.30}}),
    ("seat bight 3 cm forward", {"cabin": {"seat_bight": (DEFAULTS.cabin.seat_bight[0] + 0.03,
                                                          DEFAULTS.cabin.seat_bight[1])}}),
    ("belt damping ratio 0.1", {"belts": {"damping_ratio": 0.1}}),
    ("belt damping ratio 0.4", {"belts": {"damping_ratio": 0.4}}),
    ("belt damping ratio 0.6", {"belts": {"damping_ratio": 0.6}}),
    ("belt unloading ratio 2", {"belts": {"unloading_ratio": 2.0}}),
    ("belt unloading ratio 6", {"belts": {"unloading_ratio": 6.0}}),
    ("belts return no energy (unloading 1000)", {"belts": {"unloading_ratio": 1000.0}}),
    ("realistic1992 belts", {"preset": "realistic1992"}),
    ("seat densified ratio 15", {"contacts": {"seat_densified_ratio": 15.0}}),
    ("seat densified ratio 60", {"contacts": {"seat_densified_ratio": 60.0}}),
    ("seat material 75 mm", {"contacts": {"seat_material_depth": 0.075}}),
    ("foot bottomed stiffness 5e5 N/m", {"contacts": {"foot_bottomed_stiffness": 5e5}}),
    ("foot bottomed stiffness 2e6 N/m", {"contacts": {"foot_bottomed_stiffness": 2e6}}),
    ("foot material 16 mm", {"contacts": {"foot_material_depth": 0.016}}),
]
"""(label, overrides) of each variant: ``ModelParams.replace`` groups, or ``{"preset": name}``
for a restraint preset.  The ankle reference, friction v0 and the seat position are calibrated
(braking only); the belt damping and unloading ratios are restraints.md's estimates; the seat's
and the feet's progressive terms (issue 24) span the ranges of crash_contacts_and_pulses.md
sections 1-2 (the seat's end stiffness 200-500 kN/m, thinner foam, a stiffer or thinner heel
pad and sole)."""


def variant_params(overrides: dict[str, Any]) -> ModelParams:
    """The defaults with one variant's overrides (or its restraint ``preset``)."""
    if "preset" in overrides:
        return DEFAULTS.with_restraints(overrides["preset"])
    return DEFAULTS.replace(**overrides)


def summarise(df: pd.DataFrame, pulse_duration: float) -> dict[str, float]:
    """Statistics of a :func:`simulate_trials` frame (N, s after impact, deg, m, fractions);
    ``pulse_duration`` (s) separates peaks within and after the pulse.

    The crash statistics and the Table 2 means (``<variable>_mean``) are over the accepted,
    crashed trials; the pedal force's lever arm about the ankle (10th, 50th and 90th
    percentiles over those with pedal force) and the braking Achilles force (2nd and 98th) over the
    accepted trials, crashed or not.  A force peak's time (``t_<peak>_median``) is the median
    over the crashes in which that force rose above 0 (a force that stays 0 has no peak).  The
    fractions are of all trials: accepted, and passing the pedal-force and heel-distance
    criteria (``bf_hd_fraction``; a braking phase that could not be integrated passes none)."""
    a = df[df.accepted & df.crashed]
    accepted = df[df.accepted]
    row = {"accepted_fraction": float(df.accepted.mean()),
           "bf_hd_fraction": float((~df.rejected_pedal_force & ~df.rejected_heel_distance
                                    & ~df.rejected_unstable).mean()),
           "ankle_angle_mean": float(a.ankle_angle.mean()),
           "knee_angle_mean": float(a.knee_angle.mean())}
    for variable in ("pedal_force", "hip_angle", "heel_distance"):
        row[f"{variable}_mean"] = float(a[variable].mean())
    for peak in ("F_RF", "F_CF", "F_AJ"):
        row[f"{peak}_mean"] = float(a[peak].mean())
        row[f"{peak}_p95"] = float(np.percentile(a[peak], 95))
        row[f"t_{peak}_median"] = float(a.loc[a[peak] > 0.0, f"t_{peak}"].median())
    for peak in ("F_CF", "F_AJ"):
        row[f"{peak}_in_pulse"] = float((a[f"t_{peak}"] <= pulse_duration).mean())
        row[f"{peak}_in_60ms"] = float((a[f"t_{peak}"] <= EARLY_PEAK_S).mean())
    row["dorsiflexion_over_45"] = float((a.peak_dorsiflexion > DORSIFLEXION_INJURY_DEG).mean())
    row["heel_loaded"] = float((a.F_RF > 0.0).mean())
    row["torso_pitch_median"] = float(a.torso_pitch.median())
    row["torso_pitch_p95"] = float(np.percentile(a.torso_pitch, 95))
    row["hip_excursion_median"] = float(a.hip_excursion.median())
    row["hip_excursion_p95"] = float(np.percentile(a.hip_excursion, 95))
    row["shoulder_belt_median"] = float(a.shoulder_belt_force.median())
    row["seat_force_median"] = float(a.seat_force.median())
    row["seat_force_p95"] = float(np.percentile(a.seat_force, 95))
    row["seat_force_max"] = float(a.seat_force.max())
    row["seat_penetration_median"] = float(a.seat_penetration.median())
    row["seat_penetration_p99"] = float(np.percentile(a.seat_penetration, 99))
    row["seat_penetration_max"] = float(a.seat_penetration.max())
    row["foot_penetration_median"] = float(a.foot_penetration.median())
    row["foot_penetration_p99"] = float(np.percentile(a.foot_penetration, 99))
    lever_arm = accepted.pedal_lever_arm.dropna()      # NaN: no pedal force, no lever
    row["pedal_lever_arm_median"] = float(lever_arm.median())
    for q in (10, 90):
        row[f"pedal_lever_arm_p{q}"] = float(np.percentile(lever_arm, q))
    for q in (2, 98):
        row[f"achilles_force_p{q}"] = float(np.percentile(accepted.achilles_force, q))
    return row


def crash_sensitivity(n: int = 400, seed: int = 0,
                      variants: list[tuple[str, dict[str, Any]]] | None = None,
                      pulse_duration: float = 0.1) -> pd.DataFrame:
    """One row per variant (default :data:`VARIANTS`): its :func:`summarise` statistics over
    ``n`` uniform random stimulation sets drawn from ``seed``, the same for every variant."""
    stimulations = np.random.default_rng(seed).uniform(0.0, 1.0, (n, 6))
    rows = []
    for label, overrides in variants if variants is not None else VARIANTS:
        df = simulate_trials(stimulations, params=variant_params(overrides), crash="accepted")
        rows.append({"variant": label, **summarise(df, pulse_duration)})
    return pd.DataFrame(rows)


__all__ = ["VARIANTS", "crash_sensitivity", "summarise", "variant_params"]
