"""The calibration of the unpublished parameters (agents.calibration): the objective written out
by hand, parameters applied to the record, and a reduced CMA-ES run that writes its history,
resumes without simulating again and never touches the crash."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from agents import calibration as cal
from brake_env.params import ModelParams
from brake_env.presets import version_defaults


def test_objective_terms_by_hand():
    stats = {"accepted_fraction": 0.8, "achilles_force_p02": 900.0, "achilles_force_p98": 2500.0}
    for name, (mean, sd) in cal.TABLE2.items():
        stats[f"{name}_mean"] = mean + 0.5 * sd
        stats[f"{name}_sd"] = 1.2 * sd
    terms = cal.objective_terms(stats)
    for name in cal.TABLE2:
        assert terms[f"{name}_mean"] == pytest.approx(0.25)
        assert terms[f"{name}_sd"] == pytest.approx(0.04)
    assert terms["achilles_low"] == pytest.approx((100.0 / 800.0) ** 2)
    assert terms["achilles_high"] == pytest.approx((500.0 / 3000.0) ** 2)
    assert terms["acceptance"] == 0.0
    stats["accepted_fraction"] = 0.15
    assert cal.objective_terms(stats)["acceptance"] == pytest.approx(25.0)
    stats["pedal_force_mean"] = math.nan
    assert cal.objective_terms(stats)["pedal_force_mean"] == 1e3


def test_braking_statistics_by_hand_and_at_rest_only():
    """Table 2 statistics over the accepted trials; with ``max_kinetic_energy`` over those also
    at rest at impact (the accepted fraction counts only them)."""
    trials = pd.DataFrame({name: [mean, mean + sd, mean + 2 * sd, 0.0]
                           for name, (mean, sd) in cal.TABLE2.items()})
    trials["accepted"] = [True, True, True, False]
    trials["achilles_force"] = [100.0, 200.0, 300.0, 400.0]
    trials["kinetic_energy"] = [0.01, 0.5, 20.0, 0.0]
    every = cal.braking_statistics(trials)
    assert every["accepted_fraction"] == 0.75
    at_rest = cal.braking_statistics(trials, max_kinetic_energy=1.0)
    assert at_rest["accepted_fraction"] == 0.5
    for name, (mean, sd) in cal.TABLE2.items():
        assert every[f"{name}_mean"] == pytest.approx(mean + sd)
        assert every[f"{name}_sd"] == pytest.approx(sd)
        assert at_rest[f"{name}_mean"] == pytest.approx(mean + 0.5 * sd)
        assert at_rest[f"{name}_sd"] == pytest.approx(sd / math.sqrt(2.0))
    assert at_rest["achilles_force_p98"] == pytest.approx(198.0)


def test_free_parameters_are_unpublished_and_applied_to_the_record():
    names = {p.name for p in cal.FREE_PARAMETERS}
    assert names == {"seat_bight_x", "seat_bight_y", "seat_pan_angle_deg",
                     "seat_back_angle_deg", "back_depth", "ankle_reference_deg",
                     "friction_velocity"}
    values = [-0.85, 0.2, 12.0, 27.0, 0.15, 80.0, 0.2]
    p = cal.params_for(values)
    assert p.cabin.seat_bight == (-0.85, 0.2)
    assert (p.cabin.seat_pan_angle_deg, p.cabin.seat_back_angle_deg) == (12.0, 27.0)
    assert p.contacts.back_points == ((-0.15, 0.08), (-0.16, 0.40))
    assert p.muscles.ankle_reference_deg == 80.0 and p.contacts.friction_velocity == 0.2
    # published values stay
    d = ModelParams()
    assert p.muscles == d.muscles.__class__(**{**d.muscles.__dict__, "ankle_reference_deg": 80.0})
    assert (p.contacts.friction, p.contacts.thigh_stiffness) == (1.0, 657.12)
    assert p.belts == d.belts


def test_every_free_parameter_reads_back_the_value_it_writes():
    free = cal.FREE_PARAMETERS + (cal.TOEPAN_ANGLE,)
    defaults = ModelParams()
    values = [p.low + 0.3 * (p.high - p.low) for p in free]
    p = cal.params_for(values, free=free)
    for f, v in zip(free, values, strict=True):
        assert f.read(p) == pytest.approx(v, abs=1e-12), f.name
        assert f.low <= f.read(defaults) <= f.high, f.name
    assert p.cabin.toepan_angle_deg == pytest.approx(40.5)
    # the toepan keeps its length and its junction with the floorpan
    assert p.cabin.toepan_length == defaults.cabin.toepan_length


def test_reduced_calibration_run_writes_history_and_resumes(tmp_path, monkeypatch):
    free = cal.FREE_PARAMETERS[:2]
    calls = []
    real = cal.simulate_trials

    def counting(*args, **kwargs):
        calls.append(kwargs.get("crash"))
        return real(*args, **kwargs)

    monkeypatch.setattr(cal, "simulate_trials", counting)
    result = cal.calibrate(tmp_path, n_trials=16, seed=3, max_evaluations=6, population=3,
                           free=free, workers=2)
    assert math.isfinite(result["objective"])
    assert set(calls) == {"none"}                      # only braking trials, never the crash
    history = pd.read_csv(tmp_path / "history.csv")
    assert len(history) == len(calls) == result["evaluations"] >= 6
    assert result["objective"] == pytest.approx(history["objective"].min())
    for p in free:
        assert history[p.name].between(p.low, p.high).all()
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved["values"].keys() == {p.name for p in free}
    # the same command again replays the history instead of simulating it
    calls.clear()
    again = cal.calibrate(tmp_path, n_trials=16, seed=3, max_evaluations=6, population=3,
                          free=free, workers=2)
    assert again["objective"] == result["objective"]
    assert len(calls) <= 1                             # at most the final re-evaluation


def test_sensitivity_has_a_row_per_parameter():
    free = cal.FREE_PARAMETERS[5:6]
    table = cal.sensitivity([90.0], n_trials=12, seed=1, free=free, workers=2)
    assert list(table.index) == ["ankle_reference_deg"]
    assert np.isfinite(table.loc["ankle_reference_deg", "ankle_angle_mean"])


def test_script_calibrates_the_toepan_angle_and_counts_trials_at_rest(tmp_path):
    """Rounds 4 and 5 of run_calibration.py, reduced: the toepan angle free as well, and
    (``--at-rest``) only the accepted trials at rest at impact counted."""
    root = Path(__file__).resolve().parents[1]
    script = str(root / "experiments/calibration/run_calibration.py")
    common = ["--trials", "8", "--evaluations", "4", "--start", "defaults", "--toepan-angle",
              "--no-sensitivity"]
    for out, extra in ((tmp_path / "round4", []), (tmp_path / "round5", ["--at-rest"])):
        subprocess.run([sys.executable, script, "--out", str(out), *common, *extra],
                       check=True, cwd=root, capture_output=True, text=True)
        result = json.loads((out / "result.json").read_text())
        assert result["settings"]["free"][-1] == "toepan_angle_deg"
        assert result["settings"]["start"][-1] == ModelParams().cabin.toepan_angle_deg
        assert 30.0 <= result["values"]["toepan_angle_deg"] <= 65.0
        report = (out / "report.md").read_text()
        assert "| toepan_angle_deg (deg) |" in report
        assert ("at rest at impact" in report) == bool(extra)
        assert result["settings"].get("max_kinetic_energy") == (1.0 if extra else None)


def test_held_out_check_uses_the_runs_own_free_parameters(tmp_path):
    root = Path(__file__).resolve().parents[1]
    result = json.loads((root / "experiments/calibration/run4/result.json").read_text())
    (tmp_path / "result.json").write_text(json.dumps(result))
    subprocess.run([sys.executable, str(root / "experiments/calibration/check_candidate.py"),
                    str(tmp_path), "--n", "12", "--seeds", "5"],
                   check=True, cwd=root, capture_output=True, text=True)
    out = json.loads((tmp_path / "check.json").read_text())
    free = cal.free_parameters_named(result["settings"]["free"])
    expected = cal.params_for([result["values"][p.name] for p in free], free=free)
    assert expected.cabin.toepan_angle_deg == pytest.approx(result["values"]["toepan_angle_deg"])
    assert out["params_hash"] == expected.hash != ModelParams().hash
    assert set(out["studies"]) == {"5"} and "| 5 |" in (tmp_path / "check.md").read_text()
    with pytest.raises(ValueError, match="unknown free parameter"):
        cal.free_parameters_named(["seat_height"])


def test_seated_fit_check_takes_the_best_evaluation_that_keeps_the_thighs_on_the_pan(tmp_path):
    """``check_candidate.py --seated-fit``: of two evaluations, the better one (round 4's best,
    whose flatter pan leaves 14 of each thigh's 30 elements on it at rest) fails the seated fit,
    so the check takes the other (v0's defaults, round 4's best evaluation with the seated fit,
    16 of 30), both on v0's model."""
    root = Path(__file__).resolve().parents[1]
    result = json.loads((root / "experiments/calibration/run4/result.json").read_text())
    free = cal.free_parameters_named(result["settings"]["free"])
    defaults = {p.name: p.read(version_defaults("v0")) for p in free}
    history = pd.DataFrame([{**result["values"], "objective": 0.5}, {**defaults, "objective": 0.9}])
    history.to_csv(tmp_path / "history.csv", index=False)
    (tmp_path / "result.json").write_text(json.dumps(result))
    subprocess.run([sys.executable, str(root / "experiments/calibration/check_candidate.py"),
                    str(tmp_path), "--n", "12", "--seeds", "5", "--seated-fit", "--version",
                    "v0"],
                   check=True, cwd=root, capture_output=True, text=True)
    out = json.loads((tmp_path / "check_seated_fit.json").read_text())
    assert out["selection"]["rank"] == 2 and out["selection"]["objective"] == 0.9
    assert out["selection"]["thigh_elements_on_seat_pan"] == [16, 16]
    assert out["values"] == pytest.approx(defaults)
    assert not (tmp_path / "check.json").exists()
    best = cal.params_for([result["values"][p.name] for p in free], version_defaults("v0"), free)
    assert max(cal.thighs_on_seat_pan(best)) < cal.MIN_THIGH_CONTACT
