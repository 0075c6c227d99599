"""Tests of the study report (agents.report, agents.figures, ``brake-env report``).

One small study (N = 150, about 3 s) is reported through the CLI; its tables are checked against
statistics computed here directly from trials.parquet, its figures for being real pictures.  The
fidelity tables are checked on a synthetic trials frame whose fractions are worked out by hand,
and the "not recorded" path on a tiny study stripped of the kinematic columns.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
import shutil

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread

from agents.baseline import run_study
from agents.figures import risk_map_figure
from agents.regression import fit
from agents.report import (
    KINEMATIC_VARIABLES,
    _fidelity_markdown,
    fidelity_tables,
    paper_style,
    peak_time_table,
    write_report,
)
from brake_env.cli import main
from brake_env.machine import machine_record, platform_key
from brake_env.risk import COEFFICIENT_NAMES, OUTPUTS, paper_risk_map

N = 150

FIGURES = ("peaks_vs_predictors.png", "risk_map_F_RF.png", "risk_map_F_CF.png",
           "risk_map_F_AJ.png", "fit_quality.png", "kinematics.png")
TABLES = ("acceptance.csv", "pre_impact.csv", "peak_forces.csv", "coefficients.csv",
          "injury.csv", "peak_times.csv", "fidelity.csv", "plausibility.csv")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "study"
    run_study(out, n=N, seed=5, chunk_size=50, progress=False)
    return out


@pytest.fixture(scope="module")
def reported(study):
    assert main(["report", str(study)]) == 0
    return study, pd.read_parquet(study / "trials.parquet")


def test_report_files(reported, capsys):
    study, _ = reported
    text = (study / "report.md").read_text()
    for heading in ("# Random-activation baseline study", "## Acceptance",
                    "## Pre-impact variables", "## Peak crash forces", "## Coefficients",
                    "## Injury references", "## When the peaks occur", "## Fidelity",
                    "### Calibration targets", "### Peak times", "### Crash kinematics",
                    "**Rebound check**", "**Fidelity summary**", "## Figures"):
        assert heading in text, heading
    # Every link in the report points at a file that exists.
    links = re.findall(r"\]\(([^)]+)\)", text)
    assert {f"figures/{f}" for f in FIGURES} <= set(links)
    for link in links:
        assert (study / link).is_file(), link
    # Markdown tables: header separator rows present, no raw NaN in the text.
    assert "| --- |" in text and "nan" not in text.lower()
    for name in TABLES:
        assert len(pd.read_csv(study / "tables" / name)) > 0
    for name in FIGURES:
        image = imread(study / "figures" / name)
        assert image.shape[0] > 400 and image.shape[1] > 600
        rgb = image[..., :3].reshape(-1, 3)
        assert float(np.ptp(rgb)) > 0.5
        assert np.unique(rgb, axis=0).shape[0] > 50, name  # not a blank canvas


def test_report_statistics_match_parquet(reported):
    study, trials = reported
    tables = study / "tables"
    acc = pd.read_csv(tables / "acceptance.csv").set_index("criterion")["count"]
    assert acc["total"] == N
    assert acc["accepted"] == int(trials["accepted"].sum())
    assert acc["rejected_pedal_force"] == int((~trials["pedal_force"].between(0, 1200)).sum())
    assert acc["crashed"] == int(trials["crashed"].sum())

    accepted = trials[trials["accepted"]]
    pre = pd.read_csv(tables / "pre_impact.csv").set_index("variable")
    assert pre.loc["pedal_force", "mean"] == pytest.approx(accepted["pedal_force"].mean(),
                                                           rel=1e-9)
    assert pre.loc["knee_angle", "sd"] == pytest.approx(accepted["knee_angle"].std(ddof=1),
                                                        rel=1e-9)
    assert pre.loc["heel_distance", "n"] == len(accepted)

    crashed = trials[trials["crashed"] & ~trials["unstable"]]
    peaks = pd.read_csv(tables / "peak_forces.csv").set_index("variable")
    ours = fit(trials)
    for force in OUTPUTS:
        assert peaks.loc[force, "mean"] == pytest.approx(crashed[force].mean(), rel=1e-9)
        assert peaks.loc[force, "sd"] == pytest.approx(crashed[force].std(ddof=1), rel=1e-9)
        assert peaks.loc[force, "r2"] == pytest.approx(ours[force].r2, rel=1e-9)
        assert peaks.loc[force, "rmse"] == pytest.approx(ours[force].rmse, rel=1e-9)
        assert peaks.loc[force, "f_statistic"] == pytest.approx(ours[force].f_statistic,
                                                                rel=1e-9)
    # The published map's r^2 on our trials, computed independently.
    pred = paper_risk_map().predict(crashed["pedal_force"], crashed["heel_distance"],
                                    crashed["knee_angle"])
    y = crashed["F_AJ"].to_numpy()
    r2 = 1 - np.sum((y - pred.F_AJ) ** 2) / np.sum((y - y.mean()) ** 2)
    assert peaks.loc["F_AJ", "paper_map_r2"] == pytest.approx(r2, rel=1e-9)

    coefs = pd.read_csv(tables / "coefficients.csv").set_index("coefficient")
    assert list(coefs.index) == list(COEFFICIENT_NAMES)
    paper = paper_risk_map()
    for force in OUTPUTS:
        np.testing.assert_allclose(coefs[f"{force}_paper"], paper[force].coefficients,
                                   rtol=1e-9)
        np.testing.assert_allclose(coefs[f"{force}_ours"], ours[force].coefficients, rtol=1e-8)
        np.testing.assert_allclose(coefs[f"{force}_ours_se"], ours[force].standard_errors,
                                   rtol=1e-8)

    injury = pd.read_csv(tables / "injury.csv").set_index("measure")
    assert injury.loc["dorsiflexion_gt_45", "value"] == pytest.approx(
        float((crashed["peak_dorsiflexion"] > 45).mean()))
    assert injury.loc["F_RF_gt_4000", "count"] == int((crashed["F_RF"] > 4000).sum())
    kuppa = 1 / (1 + np.exp(4.572 - 0.670 * crashed["F_AJ"] / 1000))
    assert injury.loc["kuppa_risk_mean", "value"] == pytest.approx(kuppa.mean(), rel=1e-9)

    saved = json.loads((study / "risk_map_fit.json").read_text())
    assert saved["fits"]["F_CF"]["n_obs"] == ours["F_CF"].n_obs

    # The markdown shows the same numbers.
    text = (study / "report.md").read_text()
    assert f"| accepted (every criterion met) | {acc['accepted']} |" in text
    assert f"n = {len(accepted)})" in text
    assert paper_style(paper["F_RF"].coefficients[0], paper["F_RF"].standard_errors[0]) in text


def _machine_row(text: str) -> str:
    return next(line for line in text.splitlines() if line.startswith("| machine |"))


def test_report_names_the_machine(reported):
    study, _ = reported
    text = (study / "report.md").read_text()
    here = machine_record()
    row = _machine_row(text)
    for part in (platform_key(here), here["cpu_model"], here["isa_level"],
                 f"numba {here['versions']['numba']} for {here['numba_cpu']}",
                 f"numpy {here['versions']['numpy']}", "3 chunks (150 trials)"):
        assert part in row, part
    assert "mixed" not in text.lower()


def test_plausibility_section_in_report(reported):
    """The Plausibility table in the kinematics part of the Fidelity section, its numbers those
    of trials.parquet, and the five most extreme crashes drawn, re-simulated exactly."""
    from agents.plausibility import PLAUSIBILITY_RULES

    study, trials = reported
    text = (study / "report.md").read_text()
    section = text[text.index("### Plausibility"):text.index("**Fidelity summary**")]
    assert text.index("### Crash kinematics") < text.index("### Plausibility")
    assert "| rule | limit | required share | measured share | worst | verdict |" in section
    for rule in PLAUSIBILITY_RULES:
        assert f"| {rule.rule} |" in section, rule.key
    assert "**Plausibility summary**" in section and "not recorded" not in section
    table = pd.read_csv(study / "tables" / "plausibility.csv").set_index("rule")
    assert list(table.index) == [r.key for r in PLAUSIBILITY_RULES]
    crashed = trials[trials["crashed"] & ~trials["unstable"]]
    seat = crashed["seat_force"]
    assert table.loc["seat_force_95", "share"] == pytest.approx(float((seat <= 15000).mean()))
    assert table.loc["seat_force_all", "worst"] == pytest.approx(seat.max() / 1e3)
    assert table.loc["seat_force_all", "worst_trial"] == crashed.loc[seat.idxmax(), "trial"]
    depth = json.loads((study / "study.json").read_text())["params"]["contacts"][
        "foot_material_depth"]
    assert table.loc["foot_penetration", "high"] == pytest.approx(1e3 * depth)
    assert table.loc["foot_penetration", "share"] == pytest.approx(
        float((crashed["foot_penetration"] <= depth).mean()))
    drawn = re.findall(r"^- \[trial (\d+)\]\(figures/(extreme_trial_\d+\.png)\): (.+)$",
                       section, re.MULTILINE)
    assert len(drawn) == 5 and len({trial for trial, _, _ in drawn}) == 5
    assert drawn[0][0] == str(table.loc["seat_force_95", "worst_trial"])
    assert drawn[0][2].startswith("largest seat force")
    assert "re-simulation differs" not in section   # the same model: the same peaks
    for _, name, _ in drawn:
        image = imread(study / "figures" / name)
        assert image.shape[0] > 400 and np.unique(image[..., :3].reshape(-1, 3),
                                                  axis=0).shape[0] > 50, name


def test_report_of_a_mixed_study(reported, tmp_path):
    """Two chunks computed here, one on a machine with another CPU and numpy (as study.json
    records it): the provenance says "mixed" and a note beneath it names both machines."""
    study, _ = reported
    d = tmp_path / "mixed"
    shutil.copytree(study, d)
    record = json.loads((d / "study.json").read_text())
    [here] = record["machines"]
    other = copy.deepcopy(here)
    other["record"]["cpu_model"] = "Other CPU 9000"
    other["record"]["versions"]["numpy"] = "0.0.other"
    other["platform_key"] = platform_key(other["record"])
    here.update(chunks=[[0, 0], [2, 2]], n_chunks=2, n_trials=100)
    other.update(chunks=[[1, 1]], n_chunks=1, n_trials=50)
    record["machines"].append(other)
    record["mixed_machines"] = True
    (d / "study.json").write_text(json.dumps(record))
    text = write_report(d).read_text()
    assert "**mixed**: computed on 2 machines/software stacks" in _machine_row(text)
    note = next(line for line in text.splitlines() if line.startswith("**Mixed machines**"))
    for part in (here["platform_key"], other["platform_key"], "Other CPU 9000",
                 "numpy 0.0.other", "2 chunks (100 trials)", "1 chunk (50 trials)",
                 "agree within the documented cross-machine tolerance",
                 "not bit for bit"):
        assert part in note, part
    # The note sits right under the provenance table, before the first section.
    assert text.index("**Mixed machines**") < text.index("## Acceptance")


def test_paper_style():
    assert paper_style(1.741e3, 0.764e3) == "1.741(0.764)e3"
    assert paper_style(-1.022e-3, 0.276e-3) == "-1.022(0.276)e-3"
    assert paper_style(7.539, 14.063) == "7.539(14.063)e0"
    assert paper_style(math.nan, 1.0) == "–"


def test_risk_map_marks_negative_predictions():
    """The published F_CF map is negative at low BF and high HD (KA = -50): hatched there."""
    pred = paper_risk_map().predict(150.0, 0.24, -50.0)
    assert bool(pred.negative["F_CF"]) and float(pred.F_CF) == 0.0
    fig = risk_map_figure("F_CF", [paper_risk_map()], resolution=31)
    hatches = [h for ax in fig.axes[:3] for c in ax.collections
               for h in (getattr(c, "hatches", None) or ()) if h]
    assert "////" in hatches  # the negative region is drawn
    assert "xx" not in hatches  # the map's grid lies inside the domain of validity
    with pytest.raises(ValueError, match="force must be one of"):
        risk_map_figure("F_AT", [paper_risk_map()])


def test_report_errors(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    partial = tmp_path / "partial"
    run_study(partial, n=20, chunk_size=10, progress=False, max_chunks=1)
    assert main(["report", str(partial)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("brake-env: error:") and "study.json" in err
    with pytest.raises(ValueError):
        write_report(partial)


# ---------------------------------------------------------------------------------------------
# fidelity section
# ---------------------------------------------------------------------------------------------

# Eight accepted (and crashed) trials and two rejected ones with absurd values, which must not
# count.  Z has sample mean 0 and sample SD 1, so m + s * Z has mean m and SD s exactly.
_Z = np.array([-2.0, -1.0, -1.0, 0.0, 0.0, 1.0, 1.0, 2.0]) / math.sqrt(12.0 / 7.0)
ACCEPTED = 8


def _synthetic_trials() -> pd.DataFrame:
    def acc(values, rejected=9e9):
        return np.concatenate([np.asarray(values, dtype=float), [rejected, rejected]])

    # Table 2 targets (mean, SD) and the (offset in target SDs, SD ratio) built in:
    # pedal +0.25 / 1.10 pass; hip -0.60 / 1.00 fails (mean); knee 0 / 0.65 fails (SD);
    # ankle +0.49 / 1.29 pass; heel 0 / 1.35 fails (SD).
    built = {"pedal_force": (597, 202, 0.25, 1.10), "hip_angle": (82, 11, -0.60, 1.00),
             "knee_angle": (-76, 12, 0.0, 0.65), "ankle_angle": (-22, 25, 0.49, 1.29),
             "heel_distance": (0.132, 0.069, 0.0, 1.35)}
    cols = {name: acc(m + k * s + r * s * _Z) for name, (m, s, k, r) in built.items()}
    cols["hat_com_height"] = acc(np.full(ACCEPTED, 0.4))
    # 2nd-98th percentile (linear interpolation, positions 0.14 and 6.86 of 0..7):
    # 600 + 0.14 * 1400 = 796 N (<= 800) and 2000 + 0.86 * 1100 = 2946 N (< 3000): fails;
    # min-max 600-3100 N spans 0.8-3 kN: passes.
    cols["achilles_force"] = acc([600, 2000, 2000, 2000, 2000, 2000, 2000, 3100], rejected=1e4)
    cols["accepted"] = np.r_[[True] * ACCEPTED, [False, False]]
    cols["crashed"] = cols["accepted"].copy()
    cols["unstable"] = np.zeros(ACCEPTED + 2, dtype=bool)
    nan2 = [np.nan, np.nan]
    peaks = {
        # within 60 ms 4/8 (0.06 counts), within the 100 ms pulse 6/8 (0.10 counts), median 65 ms
        "F_RF": [0.01, 0.02, 0.05, 0.06, 0.07, 0.10, 0.11, 0.14],
        # late only in trial 0: within 60 ms 7/8
        "F_CF": [0.13] + [0.03] * 7,
        # late only in trial 1: within 60 ms 7/8
        "F_AJ": [0.04, 0.12] + [0.04] * 6,
        # all within 60 ms: meets the publication
        "F_AT": [0.02] * 8,
        "peak_dorsiflexion": [0.05] * 8,
    }
    for name, times in peaks.items():
        cols[name] = np.r_[np.linspace(1000.0, 2000.0, ACCEPTED), nan2]
        cols[f"t_{name}"] = np.r_[times, nan2]
    kin = {
        # <= 60 deg: 6 of 8 (60 counts) -> 75 %, fails; median 45, 5th pct 13.5, 95th 66.85
        "torso_pitch": [10, 20, 30, 40, 50, 60, 61, 70],
        # 0.05-0.20 m: 7 of 8 -> 87.5 %, fails
        "hip_excursion": [0.10] * 7 + [0.25],
        "chest_excursion": [0.25] * 8,
        "lap_belt_force": [8000.0] * 8,
        # 5-13 kN, ends included: 8 of 8, passes
        "shoulder_belt_force": [5000, 6000, 7000, 8000, 9000, 10000, 12000, 13000],
        "trunk_thigh_force": [2000.0] * 8,
        # <= 25 mm: 8 of 8, passes
        "max_penetration": [0.001] * 7 + [0.024],
        # <= 25 mm: 7 of 8 -> 87.5 %, fails
        "seat_penetration": [0.001] * 7 + [0.026],
        "seat_force": [3000.0, 6000.0, 9000.0, 12000.0, 15000.0, 30000.0, 60000.0, 200000.0],
        # <= 0 (in front of the panel), the end included: 8 of 8, passes
        "knee_panel_depth": [-0.2] * 7 + [0.0],
    }
    for name, values in kin.items():
        cols[name] = np.r_[values, nan2]
        cols[f"t_{name}"] = np.r_[[0.08] * ACCEPTED, nan2]
    # a pre-impact variable (no peak time); <= 1 J, the end included: 7 of 8 -> 87.5 %, fails
    cols["kinetic_energy"] = np.r_[[0.01] * 6 + [1.0, 5.0], nan2]
    return pd.DataFrame(cols)


def _flag(x):
    """A pass/fail cell as a Python bool (pandas may hold it as numpy.bool_); anything else
    (None, NaN, a number) fails the test."""
    assert isinstance(x, bool | np.bool_), repr(x)
    return bool(x)


def test_fidelity_tables_by_hand():
    trials = _synthetic_trials()
    tables = fidelity_tables(trials)

    cal = tables["calibration"].set_index("variable")
    assert list(cal["n"]) == [ACCEPTED] * 5
    expected = {"pedal_force": (0.25, 1.10, True), "hip_angle": (-0.60, 1.00, False),
                "knee_angle": (0.0, 0.65, False), "ankle_angle": (0.49, 1.29, True),
                "heel_distance": (0.0, 1.35, False)}
    for name, (offset, ratio, passed) in expected.items():
        assert cal.loc[name, "offset_sd"] == pytest.approx(offset, abs=1e-9), name
        assert cal.loc[name, "sd_ratio"] == pytest.approx(ratio, rel=1e-9), name
        assert _flag(cal.loc[name, "passed"]) is passed, name
    assert _flag(cal.loc["hip_angle", "mean_ok"]) is False
    assert _flag(cal.loc["hip_angle", "sd_ok"]) is True
    assert _flag(cal.loc["knee_angle", "mean_ok"]) is True
    assert _flag(cal.loc["knee_angle", "sd_ok"]) is False
    assert cal.loc["pedal_force", "mean"] == pytest.approx(597 + 0.25 * 202)
    # at rest at impact: the first 7 accepted trials (kinetic energy 0.01 J six times, then 1 J)
    settled = tables["calibration_settled"].set_index("variable")
    assert list(settled["n"]) == [7] * 5
    hip = 82 - 0.60 * 11 + 11 * _Z[:7]
    assert settled.loc["hip_angle", "mean"] == pytest.approx(hip.mean())
    assert settled.loc["hip_angle", "sd_ratio"] == pytest.approx(hip.std(ddof=1) / 11)
    assert settled["passed"].isna().all() and settled["mean_ok"].isna().all()   # no verdict

    ach = tables["achilles"].set_index("measure")
    assert ach.loc["percentile_2_98", "low"] == pytest.approx(796.0)
    assert ach.loc["percentile_2_98", "high"] == pytest.approx(2946.0)
    assert _flag(ach.loc["percentile_2_98", "passed"]) is False
    assert (ach.loc["min_max", "low"], ach.loc["min_max", "high"]) == (600.0, 3100.0)
    assert _flag(ach.loc["min_max", "passed"]) is True

    times = tables["peak_times"].set_index("variable")
    assert list(times.index) == ["F_RF", "F_CF", "F_AJ", "F_AT"]
    assert times.loc["F_RF", "within_60ms"] == pytest.approx(4 / 8)
    assert times.loc["F_RF", "within_pulse"] == pytest.approx(6 / 8)
    assert times.loc["F_RF", "after_pulse"] == pytest.approx(2 / 8)
    assert times.loc["F_RF", "median_s"] == pytest.approx(0.065)
    assert times.loc["F_CF", "within_60ms"] == pytest.approx(7 / 8)
    assert times.loc["F_AJ", "after_pulse"] == pytest.approx(1 / 8)
    assert [_flag(x) for x in times["meets_publication"]] == [False, False, False, True]
    # The pulse duration is the one given, not a constant.
    short = peak_time_table(trials, pulse_duration=0.05).set_index("variable")
    assert short.loc["F_RF", "within_pulse"] == pytest.approx(3 / 8)

    reb = tables["rebound"].set_index("variable")
    assert reb.loc["F_CF", "fraction"] == pytest.approx(1 / 8)
    assert reb.loc["F_AJ", "fraction"] == pytest.approx(1 / 8)
    assert reb.loc["F_CF or F_AJ", "count"] == 2
    assert reb.loc["F_CF or F_AJ", "fraction"] == pytest.approx(2 / 8)

    checks = tables["kinematic_checks"].set_index("variable")
    assert list(checks.index) == ["torso_pitch", "hip_excursion", "shoulder_belt_force",
                                  "max_penetration", "seat_penetration", "knee_panel_depth",
                                  "kinetic_energy"]
    assert list(checks["n"]) == [ACCEPTED] * 7
    for name, fraction, passed in (("torso_pitch", 6 / 8, False),
                                   ("hip_excursion", 7 / 8, False),
                                   ("shoulder_belt_force", 1.0, True),
                                   ("max_penetration", 1.0, True),
                                   ("seat_penetration", 7 / 8, False),
                                   ("knee_panel_depth", 1.0, True),
                                   ("kinetic_energy", 7 / 8, False)):
        assert checks.loc[name, "fraction"] == pytest.approx(fraction), name
        assert _flag(checks.loc[name, "passed"]) is passed, name

    kin = tables["kinematics"].set_index("variable")
    assert list(kin.index) == [v.column for v in KINEMATIC_VARIABLES]
    assert kin.loc["torso_pitch", "median"] == pytest.approx(45.0)
    assert kin.loc["torso_pitch", "p5"] == pytest.approx(13.5)
    assert kin.loc["torso_pitch", "p95"] == pytest.approx(66.85)
    assert kin.loc["shoulder_belt_force", "median"] == pytest.approx(8.5)  # kN
    assert kin.loc["max_penetration", "max"] == pytest.approx(24.0)  # mm


def test_fidelity_section_in_report(reported):
    study, trials = reported
    text = (study / "report.md").read_text()
    section = text[text.index("## Fidelity"):text.index("## Figures")]
    assert "not recorded" not in section
    assert "![kinematics.png](figures/kinematics.png)" in text
    for row in ("| BF, brake pedal force (N) | 597 (202) |", "| F_RF |", "| F_AT |",
                "<= 60 deg forward of vertical", "| 5-13 kN |", "| 0.05-0.20 m |",
                "| <= 25 mm |", "spans at least 0.8-3 kN"):
        assert row in section, row
    saved = json.loads((study / "fidelity.json").read_text())
    assert saved["pulse_duration_s"] == pytest.approx(0.1)
    crashed = trials[trials["crashed"] & ~trials["unstable"]]
    checks = {r["variable"]: r for r in saved["kinematic_checks"]}
    pitch = crashed["torso_pitch"]
    assert checks["torso_pitch"]["fraction"] == pytest.approx(float((pitch <= 60).mean()))
    belt = crashed["shoulder_belt_force"]
    assert checks["shoulder_belt_force"]["fraction"] == pytest.approx(
        float(belt.between(5000, 13000).mean()))
    times = {r["variable"]: r for r in saved["peak_times"]}
    # a crash that never loads the calcaneus has no F_CF peak to time
    loaded = crashed[crashed["F_CF"] > 0.0]
    assert times["F_CF"]["n_unloaded"] == len(crashed) - len(loaded)
    assert times["F_CF"]["after_pulse"] == pytest.approx(float((loaded["t_F_CF"] > 0.1).mean()))
    accepted = trials[trials["accepted"]]
    cal = {r["variable"]: r for r in saved["calibration"]}
    assert cal["knee_angle"]["offset_sd"] == pytest.approx(
        (accepted["knee_angle"].mean() + 76) / 12, rel=1e-9)
    settled = accepted[accepted["kinetic_energy"] <= 1.0]
    assert 0 < len(settled) <= len(accepted)
    cal = {r["variable"]: r for r in saved["calibration_settled"]}
    assert cal["hip_angle"]["n"] == len(settled)
    assert cal["hip_angle"]["sd_ratio"] == pytest.approx(settled["hip_angle"].std() / 11,
                                                         rel=1e-9)
    csv = pd.read_csv(study / "tables" / "fidelity.csv")
    assert set(csv["section"]) == {"calibration", "calibration_settled", "achilles",
                                   "peak_times", "rebound", "kinematic_checks", "kinematics"}


def test_fidelity_section_of_an_old_study(tmp_path):
    """A study from before the kinematic outputs (and without the pulse in study.json): the
    report still writes, says "not recorded" and draws no kinematics figure."""
    old = tmp_path / "old"
    run_study(old, n=30, seed=2, chunk_size=30, progress=False)
    trials = pd.read_parquet(old / "trials.parquet")
    gone = ["achilles_force"] + [c for v in KINEMATIC_VARIABLES
                                 for c in (v.column, f"t_{v.column}")]
    trials.drop(columns=gone, errors="ignore").to_parquet(old / "trials.parquet")
    record = json.loads((old / "study.json").read_text())
    del record["pulse"]
    del record["machines"], record["mixed_machines"]
    # An old study's record names its own table.
    record["files"]["trials_sha256"] = hashlib.sha256(
        (old / "trials.parquet").read_bytes()).hexdigest()
    (old / "study.json").write_text(json.dumps(record))
    text = write_report(old).read_text()
    section = text[text.index("## Fidelity"):text.index("## Figures")]
    assert section.count("not recorded") >= 1 + len(KINEMATIC_VARIABLES) + 4
    assert "100 ms assumed" in section
    assert "| machine | machine not recorded |" in text
    assert "| F_CF |" in section  # the peak times are still there
    assert not (old / "figures" / "kinematics.png").exists()
    assert "kinematics.png" not in text
    saved = json.loads((old / "fidelity.json").read_text())
    assert saved["pulse_duration_recorded"] is False
    assert all(r["recorded"] is False for r in saved["kinematic_checks"])
    assert all(r["passed"] is None for r in saved["kinematic_checks"])


def test_a_force_that_is_never_loaded_has_no_peak_time():
    """A heel that never touches the floor in the crash has F_RF 0 and the peak tracker's time
    of the window start: not a peak at impact, within 60 ms.  Those trials are counted as
    never loaded and left out of every time statistic (the 10,000-set study has F_RF 0 in
    over 75 % of its crashes, so counting them put F_RF "within 60 ms" in 92 % of them)."""
    trials = _synthetic_trials()
    never = np.r_[[True] * 3, [False] * (ACCEPTED - 3), [False, False]]
    trials.loc[never, "F_RF"] = 0.0
    trials.loc[never, "t_F_RF"] = 0.0
    trials.loc[never, "trunk_thigh_force"] = 0.0
    trials.loc[never, "t_trunk_thigh_force"] = 0.0
    times = peak_time_table(trials).set_index("variable")
    assert times.loc["F_RF", "n_unloaded"] == 3
    assert times.loc["F_RF", "n"] == ACCEPTED - 3
    # The remaining times 0.06, 0.07, 0.10, 0.11, 0.14: one within 60 ms, three in the pulse.
    assert times.loc["F_RF", "within_60ms"] == pytest.approx(1 / 5)
    assert times.loc["F_RF", "within_pulse"] == pytest.approx(3 / 5)
    assert times.loc["F_RF", "median_s"] == pytest.approx(0.10)
    assert times.loc["trunk_thigh_force", "n_unloaded"] == 3
    # Angles and excursions have no "unloaded" state: every trial counts.
    assert times.loc["peak_dorsiflexion", "n_unloaded"] == 0
    assert times.loc["torso_pitch", "n"] == ACCEPTED
    assert times.loc["F_CF", "n_unloaded"] == 0
    assert fidelity_tables(trials)["peak_times"].set_index("variable").loc[
        "F_RF", "within_60ms"] == pytest.approx(1 / 5)

    # Never loaded in any crash: recorded, with no peak time, and not reported as missing.
    crashed = trials["crashed"].to_numpy()
    trials.loc[crashed, "F_RF"] = 0.0
    trials.loc[crashed, "t_F_RF"] = 0.0
    text = "\n".join(_fidelity_markdown(fidelity_tables(trials), 0.1, True, False))
    assert f"| F_RF | all {ACCEPTED} |" in text
    assert "F_RF peak time" not in text


def test_kinematics_figure_draws_the_kinetic_energy_on_a_log_axis():
    """The kinetic energy at impact spans five decades (a settled driver's 1e-4 J to a trunk
    falling back at 60 J), the seat force three (0.3 to 400 kN): their panels have logarithmic
    bins, the other panels linear ones."""
    from agents.figures import kinematics_figure

    trials = _synthetic_trials()
    fig = kinematics_figure(trials, KINEMATIC_VARIABLES)
    axes = [ax for ax in fig.axes if ax.get_visible() and ax.get_title()]
    logs = [v.label for v in KINEMATIC_VARIABLES if v.log_scale]
    assert sorted(v.column for v in KINEMATIC_VARIABLES if v.log_scale) == ["kinetic_energy",
                                                                              "seat_force"]
    log = [any(ax.get_title().replace("\n", " ").startswith(label) for label in logs)
           for ax in axes]
    assert sum(log) == 2 and len(axes) == len(KINEMATIC_VARIABLES)
    assert [ax.get_xscale() for ax in axes] == ["log" if x else "linear" for x in log]


def test_machine_provenance_of_one_machine_and_chunks_of_unknown_origin():
    """One known machine and chunks from before chunks recorded theirs: the report says so, not
    "2 machines"."""
    from agents.report import _machine_provenance

    here = {"platform_key": "abc123abc123", "record": {"cpu_model": "CPU", "versions": {}},
            "chunks": [[0, 1]], "n_chunks": 2, "n_trials": 20}
    unknown = {"platform_key": "unknown", "record": None, "chunks": [[2, 4]], "n_chunks": 3,
               "n_trials": 30}
    cell, note = _machine_provenance({"machines": [here, unknown], "mixed_machines": True})
    assert cell == ("**mixed**: computed on 1 machine/software stack and 3 chunks of unknown "
                    "origin (the machine that computed them is not recorded) (see below)")
    assert note is not None and "abc123abc123" in note
    cell, _ = _machine_provenance({"machines": [unknown], "mixed_machines": True})
    assert cell.startswith("**mixed**: 3 chunks of unknown origin")
