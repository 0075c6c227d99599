"""Tests of the study report (agents.report, agents.figures, ``brake-env report``).

One small study (N = 150, about 3 s) is reported through the CLI; its tables are checked against
statistics computed here directly from trials.parquet, its figures for being real pictures.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread

from agents.baseline import run_study
from agents.figures import risk_map_figure
from agents.regression import fit
from agents.report import paper_style, write_report
from brake_env.cli import main
from brake_env.risk import COEFFICIENT_NAMES, OUTPUTS, paper_risk_map

N = 150

FIGURES = ("peaks_vs_predictors.png", "risk_map_F_RF.png", "risk_map_F_CF.png",
           "risk_map_F_AJ.png", "fit_quality.png")
TABLES = ("acceptance.csv", "pre_impact.csv", "peak_forces.csv", "coefficients.csv",
          "injury.csv", "peak_times.csv")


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
                    "## Injury references", "## When the peaks occur", "## Figures"):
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
