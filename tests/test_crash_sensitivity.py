"""The crash-sensitivity report (agents/crash_sensitivity.py): its statistics by hand, and the
physics it must show: belts act only from the impact on, the ankle reference already while
braking."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from agents.crash_sensitivity import VARIANTS, crash_sensitivity, summarise, variant_params
from brake_env.params import ModelParams


def test_summarise_by_hand():
    nan = float("nan")
    df = pd.DataFrame({
        "accepted": [True, True, True, False], "crashed": [True, True, False, False],
        "rejected_pedal_force": [False, False, False, True],
        "rejected_heel_distance": [False, False, False, False],
        "rejected_unstable": [False, False, False, False],
        "pedal_force": [400.0, 600.0, 9e9, 9e9], "hip_angle": [80.0, 90.0, 0.0, 0.0],
        "heel_distance": [0.10, 0.20, 9.0, 9.0],
        "ankle_angle": [-10.0, -30.0, -99.0, -99.0], "knee_angle": [-70.0, -80.0, 0.0, 0.0],
        "achilles_force": [1000.0, 2000.0, 3000.0, 9e9],
        "pedal_lever_arm": [0.02, 0.04, nan, 9.0],
        "F_RF": [0.0, 100.0, 9e9, 9e9], "t_F_RF": [0.0, 0.03, 0.0, 0.0],
        "F_CF": [1000.0, 2000.0, 9e9, 9e9],
        "F_AJ": [3000.0, 5000.0, 9e9, 9e9], "t_F_CF": [0.05, 0.12, 0.0, 0.0],
        "t_F_AJ": [0.05, 0.07, 0.0, 0.0], "torso_pitch": [10.0, 30.0, 0.0, 0.0],
        "peak_dorsiflexion": [20.0, 50.0, 99.0, 99.0],
        "hip_excursion": [0.08, 0.10, 0.0, 0.0], "shoulder_belt_force": [8e3, 1e4, 0.0, 0.0],
        "seat_force": [5e3, 25e3, 9e9, 9e9], "seat_penetration": [0.02, 0.03, 9.0, 9.0],
        "foot_penetration": [0.010, 0.020, 9.0, 9.0]})
    s = summarise(df, pulse_duration=0.1)
    assert s["accepted_fraction"] == 0.75                 # three of four, crashed or not
    assert s["bf_hd_fraction"] == 0.75                    # the fourth fails the pedal force
    assert (s["ankle_angle_mean"], s["knee_angle_mean"]) == (-20.0, -75.0)   # crashed only
    assert (s["pedal_force_mean"], s["hip_angle_mean"]) == (500.0, 85.0)
    assert s["heel_distance_mean"] == pytest.approx(0.15)
    assert (s["F_CF_mean"], s["F_AJ_mean"]) == (1500.0, 4000.0)
    assert s["F_CF_p95"] == pytest.approx(1950.0)          # linear interpolation of 1000, 2000
    assert (s["F_CF_in_pulse"], s["F_AJ_in_pulse"]) == (0.5, 1.0)
    assert (s["F_CF_in_60ms"], s["F_AJ_in_60ms"]) == (0.5, 0.5)
    assert s["t_F_RF_median"] == 0.03                      # the unloaded heel has no peak
    assert s["t_F_AJ_median"] == pytest.approx(0.06)
    assert (s["dorsiflexion_over_45"], s["heel_loaded"]) == (0.5, 0.5)
    assert (s["torso_pitch_median"], s["shoulder_belt_median"]) == (20.0, 9e3)
    assert s["torso_pitch_p95"] == pytest.approx(29.0)
    assert s["hip_excursion_p95"] == pytest.approx(0.099)
    assert (s["seat_force_median"], s["seat_force_max"]) == (15e3, 25e3)
    assert s["seat_force_p95"] == pytest.approx(24e3)      # 5 + 0.95 * (25 - 5) kN
    assert s["seat_penetration_median"] == pytest.approx(0.025)
    assert s["seat_penetration_max"] == 0.03
    assert s["seat_penetration_p99"] == pytest.approx(0.0299)
    assert s["foot_penetration_median"] == pytest.approx(0.015)
    assert s["foot_penetration_p99"] == pytest.approx(0.0199)
    # pre-impact spreads over the accepted trials, crashed or not; no pedal force, no lever arm
    assert s["pedal_lever_arm_median"] == pytest.approx(0.03)
    assert (s["pedal_lever_arm_p10"], s["pedal_lever_arm_p90"]) == pytest.approx((0.022, 0.038))
    assert (s["achilles_force_p2"], s["achilles_force_p98"]) == pytest.approx((1040.0, 2960.0))


def test_belts_change_the_crash_not_the_braking_and_the_ankle_reference_both():
    ankle = ModelParams().muscles.ankle_reference_deg
    variants = [VARIANTS[0], ("belt damping 0.6", {"belts": {"damping_ratio": 0.6}}),
                ("ankle -10", {"muscles": {"ankle_reference_deg": ankle - 10}})]
    base, belts, lower = crash_sensitivity(n=16, seed=3, variants=variants).to_dict("records")
    for key in ("accepted_fraction", "ankle_angle_mean", "knee_angle_mean"):
        assert belts[key] == base[key]          # the belts lock at impact
    assert belts["torso_pitch_median"] < base["torso_pitch_median"] - 5.0
    assert lower["ankle_angle_mean"] > base["ankle_angle_mean"] + 5.0   # less plantarflexed


def test_every_variant_is_a_valid_parameter_set_with_a_unique_label():
    labels = [label for label, _ in VARIANTS]
    assert len(set(labels)) == len(labels) and labels[0] == "defaults"
    hashes = {variant_params(overrides).hash for _, overrides in VARIANTS}
    assert len(hashes) == len(VARIANTS)          # each variant really changes something
    assert variant_params({}).hash == ModelParams().hash
    assert np.isclose(variant_params({"preset": "realistic1992"}).belts.lap_stiffness, 100e3)
