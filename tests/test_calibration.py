"""The calibration of the unpublished parameters (agents.calibration): the objective written out
by hand, parameters applied to the record, and a reduced CMA-ES run that writes its history,
resumes without simulating again and never touches the crash."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from agents import calibration as cal
from brake_env.params import ModelParams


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
