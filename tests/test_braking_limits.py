"""The analysis of the calibration's unreachable targets (agents.braking_limits) and its
command-line front, against hand-built data and the published laws."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from agents import braking_limits as bl
from brake_env.presets import version_defaults

ROOT = Path(__file__).resolve().parent.parent


def test_pedal_force_structure_recovers_a_known_linear_law():
    """BF = 100 + 1400 u_vasti + 50 u_glutei exactly: the fit returns those gains with r^2 1,
    and the accepted trials' (BF <= 1200) uniform SD is (1200 - p1) / sqrt(12)."""
    rng = np.random.default_rng(3)
    u = rng.uniform(0, 1, (4000, 6))
    trials = pd.DataFrame(u, columns=bl.STIMULATION_COLUMNS)
    trials["pedal_force"] = 100.0 + 1400.0 * u[:, 3] + 50.0 * u[:, 0]
    trials["accepted"] = trials["pedal_force"] <= 1200.0
    s = bl.pedal_force_structure(trials)
    assert s["coefficients"]["intercept"] == pytest.approx(100.0, abs=1e-8)
    assert s["coefficients"]["u_vasti"] == pytest.approx(1400.0, abs=1e-8)
    assert s["coefficients"]["u_glutei"] == pytest.approx(50.0, abs=1e-8)
    assert s["coefficients"]["u_soleus"] == pytest.approx(0.0, abs=1e-8)
    assert s["r2"] == pytest.approx(1.0)
    low = np.percentile(trials.loc[trials["accepted"], "pedal_force"], 1)
    assert s["uniform_sd"] == pytest.approx((1200.0 - low) / math.sqrt(12.0))
    # the accepted BF is then nearly uniform up to the cut: its SD is close to the uniform one
    assert s["accepted_sd"] == pytest.approx(s["uniform_sd"], rel=0.05)
    # uniform from about 100 N: an SD of 202 N needs a width of 202 sqrt(12) = 700 N
    assert s["cut_for_target_sd"] == pytest.approx(100.0 + 202.0 * math.sqrt(12.0), abs=25.0)


def test_calibration_candidates_filter_by_every_table2_mean(tmp_path):
    base = {"accepted_fraction": 0.7, "pedal_force_mean": 597.0, "pedal_force_sd": 300.0,
            "hip_angle_mean": 82.0, "hip_angle_sd": 11.0, "knee_angle_mean": -76.0,
            "knee_angle_sd": 12.0, "ankle_angle_mean": -22.0, "ankle_angle_sd": 15.0,
            "heel_distance_mean": 0.132, "heel_distance_sd": 0.069}
    rows = [base, {**base, "pedal_force_sd": 250.0, "ankle_angle_sd": 20.0},
            # off target by 0.6 knee SDs: not a candidate however small its BF SD
            {**base, "knee_angle_mean": -76.0 + 0.6 * 12.0, "pedal_force_sd": 150.0},
            {**base, "accepted_fraction": 0.2, "pedal_force_sd": 100.0}]
    pd.DataFrame(rows).to_csv(tmp_path / "history.csv", index=False)
    c = bl.calibration_candidates([tmp_path / "history.csv", tmp_path / "missing.csv"])
    assert (c["histories"], c["evaluated"], c["candidates"]) == (1, 4, 2)
    assert c["min_pedal_force_sd_ratio"] == pytest.approx(250.0 / 202.0)
    assert c["max_ankle_angle_sd_ratio"] == pytest.approx(20.0 / 25.0)
    assert bl.calibration_candidates([tmp_path / "missing.csv"]) == {"histories": 0,
                                                                      "candidates": 0}


def test_heel_law_forces_by_hand():
    """a p^b with the publication's a = 8839, b = 1.066: 173.2 N per element at 25 mm."""
    h = bl.heel_law_forces([0.025, 0.05]).set_index("penetration_mm")
    assert h.loc[25.0, "element_force"] == pytest.approx(173.22, abs=0.01)
    assert h.loc[25.0, "force_of_8_elements"] == pytest.approx(8 * 173.22, abs=0.1)
    assert h.loc[50.0, "element_force"] / h.loc[25.0, "element_force"] == pytest.approx(
        2.0 ** 1.066)


def test_fully_stimulated_triceps_shortens_into_the_flat_of_its_force_length_curve():
    """The mechanism the report states, on the model it was stated for (v0: the toepan is the
    pedal): with every muscle at 1, the triceps' CE ends far below its optimal length and the
    Achilles force far below the triceps' 5.5 kN; the least-effort driver's stays near its
    optimum."""
    rows = bl.achilles_states({"all": [1.0] * 6, "light": [0.05, 0.005, 0.02, 0.28, 0.01, 0.08]},
                              params=version_defaults("v0"))
    rows = rows.set_index("stimulation")
    assert rows.loc["all", "soleus_length"] < 0.3
    assert rows.loc["all", "achilles_force"] < 1500.0
    assert rows.loc["all", "achilles_force_peak"] >= rows.loc["all", "achilles_force"]
    assert 0.6 < rows.loc["light", "soleus_length"] < 1.2
    # SPEC's parabola above the CE guard (0.1 optimal lengths), faded by a smoothstep below it
    ell, width = rows.loc["all", "soleus_length"], 1.039
    parabola = 1.0 - ((ell - 1.0) / width) ** 2
    z = ell / 0.1
    expected = parabola if ell >= 0.1 else parabola * z * z * (3.0 - 2.0 * z)
    assert rows.loc["all", "soleus_force_length"] == pytest.approx(expected)


def test_script_writes_its_report(tmp_path):
    subprocess.run([sys.executable, str(ROOT / "experiments/calibration/braking_limits.py"),
                    "--n", "40", "--out", str(tmp_path)], check=True, cwd=ROOT,
                   capture_output=True, text=True)
    out = json.loads((tmp_path / "braking_limits.json").read_text())
    assert out["n"] == 40 and out["pedal_force"]["n"] == 40
    assert len(out["achilles_states"]) >= 2
    text = (tmp_path / "braking_limits.md").read_text()
    assert "## Pedal force SD" in text and "## Braking Achilles tendon force" in text
