"""Tests of the plausibility rules (agents.plausibility) on trials frames built by hand.

Every frame holds 100 crashed, stable trials, so a share is a count: 96 of 100 within a limit
pass a 95 % rule and 94 fail it, 99 pass a 99 % rule and 98 fail it.  Two trials that did not
crash carry absurd values, which must not count.  The report's end-to-end run is in
tests/test_report.py (it reuses that module's small study).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from agents.plausibility import (
    PLAUSIBILITY_RULES,
    extreme_trials,
    plausibility_markdown,
    plausibility_table,
    study_params,
)
from brake_env.params import ModelParams

N = 100
FIRST_ID = 1000
"""Trial ids start here, so that an id is never mistaken for a row position."""
PARAMS = ModelParams()
SEAT_DEPTH = PARAMS.contacts.seat_material_depth
FOOT_DEPTH = PARAMS.contacts.foot_material_depth
PULSE_S = 0.1

# How many crashes lie beyond each rule's limit when the rule is meant to pass: at the required
# share (95 or 99 of 100) or, for the 100 % rule, none.
PASSING = {"seat_force_95": 4, "seat_force_all": 0, "seat_penetration": 1,
           "foot_penetration": 1, "torso_pitch": 4, "shoulder_belt_force": 4,
           "hip_excursion": 4, "foot_load_in_pulse": 4}
FAILING = {"seat_force_95": 6, "seat_force_all": 1, "seat_penetration": 2,
           "foot_penetration": 2, "torso_pitch": 6, "shoulder_belt_force": 6,
           "hip_excursion": 6, "foot_load_in_pulse": 6}


def _series(inside: float, beyond: float, k: int, step: float) -> np.ndarray:
    """``inside`` for every crash but the first ``k``, which get ``beyond`` + i ``step`` (the
    last of them is the worst)."""
    v = np.full(N, inside)
    v[:k] = beyond + step * np.arange(k)
    return v


def _frame(beyond: dict[str, int]) -> pd.DataFrame:
    """100 crashes with ``beyond[rule]`` of them beyond that rule's limit, then two trials that
    did not crash (absurd values, NaN peaks)."""
    seat = _series(5000.0, 20000.0, beyond["seat_force_95"], 10.0)
    seat[:beyond["seat_force_all"]] = 30000.0   # beyond 25 kN, and so beyond 15 kN too
    cols = {
        "trial": np.arange(FIRST_ID, FIRST_ID + N),
        "crashed": np.ones(N, dtype=bool), "unstable": np.zeros(N, dtype=bool),
        "seat_force": seat,
        "seat_penetration": _series(0.05, SEAT_DEPTH + 0.001, beyond["seat_penetration"],
                                    1e-4),
        "foot_penetration": _series(0.010, FOOT_DEPTH + 0.001, beyond["foot_penetration"],
                                    1e-4),
        "torso_pitch": _series(30.0, 61.0, beyond["torso_pitch"], 1.0),
        # below the range: the rule is two-sided
        "shoulder_belt_force": _series(9000.0, 4000.0, beyond["shoulder_belt_force"], -100.0),
        "hip_excursion": _series(0.15, 0.21, beyond["hip_excursion"], 0.01),
    }
    for force in ("F_RF", "F_CF", "F_AJ", "F_AT"):
        cols[force] = np.full(N, 1000.0)
        cols[f"t_{force}"] = np.full(N, 0.05)
    # late F_CF peaks: the post-pulse load harder than the load during the pulse
    cols["t_F_CF"] = _series(0.05, 0.11, beyond["foot_load_in_pulse"], 0.001)
    frame = pd.DataFrame(cols)
    junk = frame.iloc[:2].copy()
    junk["trial"] = [1, 2]
    junk["crashed"] = False
    for name in ("seat_force", "seat_penetration", "foot_penetration", "torso_pitch",
                 "hip_excursion", "t_F_CF"):
        junk[name] = 1e9
    junk[["F_RF", "F_CF", "F_AJ"]] = np.nan
    return pd.concat([frame, junk], ignore_index=True)


def _table(frame: pd.DataFrame) -> pd.DataFrame:
    return plausibility_table(frame, PARAMS, PULSE_S).set_index("rule")


def test_the_rules_are_the_issues():
    assert [r.key for r in PLAUSIBILITY_RULES] == list(PASSING)
    shares = {r.key: r.required_share for r in PLAUSIBILITY_RULES}
    assert shares == {"seat_force_95": 0.95, "seat_force_all": 1.0, "seat_penetration": 0.99,
                      "foot_penetration": 0.99, "torso_pitch": 0.95,
                      "shoulder_belt_force": 0.95, "hip_excursion": 0.95,
                      "foot_load_in_pulse": 0.95}
    table = _table(_frame(PASSING))
    limits = {key: (table.loc[key, "low"], table.loc[key, "high"]) for key in PASSING}
    assert limits["seat_force_95"][1] == 15.0 and limits["seat_force_all"][1] == 25.0  # kN
    assert limits["seat_penetration"][1] == pytest.approx(1e3 * SEAT_DEPTH)   # mm
    assert limits["foot_penetration"][1] == pytest.approx(1e3 * FOOT_DEPTH)   # mm
    assert limits["torso_pitch"][1] == 60.0
    assert limits["shoulder_belt_force"] == (5.0, 13.0)
    assert limits["hip_excursion"] == (-np.inf, 0.20)
    assert limits["foot_load_in_pulse"][1] == pytest.approx(1e3 * PULSE_S)   # ms


def test_every_rule_passes_at_its_required_share():
    table = _table(_frame(PASSING))
    assert list(table["n"]) == [N] * len(PASSING)
    assert all(table["passed"].map(lambda x: x is True or x is np.True_)), table["passed"]
    assert table.loc["seat_force_all", "share"] == 1.0
    assert table.loc["seat_penetration", "share"] == pytest.approx(0.99)
    assert table.loc["torso_pitch", "share"] == pytest.approx(0.96)


@pytest.mark.parametrize("failing", list(FAILING))
def test_exactly_one_failing_rule_fails(failing):
    beyond = {**PASSING, failing: FAILING[failing]}
    if failing == "seat_force_all":   # the crash above 25 kN is one of the four above 15 kN
        beyond["seat_force_95"] = PASSING["seat_force_95"]
    table = _table(_frame(beyond))
    verdicts = {key: bool(table.loc[key, "passed"]) for key in PASSING}
    assert verdicts == {key: key != failing for key in PASSING}
    assert table.loc[failing, "count"] == N - FAILING[failing]
    assert table.loc[failing, "share"] == pytest.approx(1 - FAILING[failing] / N)
    text = "\n".join(plausibility_markdown(table.reset_index(), []))
    assert text.count("**FAIL**") == 1 and text.count("**pass**") == len(PASSING) - 1
    description = next(r.rule for r in PLAUSIBILITY_RULES if r.key == failing)
    assert f"failing: {description}." in text


def test_the_worst_value_is_the_crash_farthest_beyond_the_limit():
    table = _table(_frame(FAILING))
    # the last of the crashes beyond each limit is the worst (row 5 of 6, trial 1005)
    assert table.loc["torso_pitch", "worst"] == pytest.approx(66.0)
    assert table.loc["torso_pitch", "worst_trial"] == FIRST_ID + 5
    assert table.loc["shoulder_belt_force", "worst"] == pytest.approx(3.5)   # kN, below 5
    assert table.loc["shoulder_belt_force", "worst_trial"] == FIRST_ID + 5
    assert table.loc["foot_load_in_pulse", "worst"] == pytest.approx(115.0)   # ms
    assert table.loc["seat_force_all", "worst"] == pytest.approx(30.0)


def test_a_single_crash_above_25_kN_fails_the_100_percent_rule():
    frame = _frame(PASSING)
    assert _table(frame).loc["seat_force_all", "passed"]
    frame.loc[N - 1, "seat_force"] = 25001.0
    table = _table(frame)
    assert not table.loc["seat_force_all", "passed"]
    assert table.loc["seat_force_all", "count"] == N - 1
    assert table.loc["seat_force_all", "worst_trial"] == FIRST_ID + N - 1
    assert table.loc["seat_force_95", "passed"]   # 95 of 100 still at most 15 kN
    frame.loc[N - 1, "seat_force"] = 25000.0   # the limit itself is met
    assert _table(frame).loc["seat_force_all", "passed"]


def test_a_force_that_stays_zero_has_no_late_peak():
    """A force never loaded in the crash keeps the tracker's time of the window's start, or a
    stale late one: it has no peak, so it meets the timing rule."""
    frame = _frame(PASSING)
    frame.loc[:9, "F_RF"] = 0.0
    frame.loc[:9, "t_F_RF"] = 0.15
    table = _table(frame)
    assert table.loc["foot_load_in_pulse", "count"] == N - PASSING["foot_load_in_pulse"]
    frame.loc[:N - 1, ["F_RF", "F_CF", "F_AJ"]] = 0.0   # no foot load at all
    row = _table(frame).loc["foot_load_in_pulse"]
    assert row["share"] == 1.0 and np.isnan(row["worst"])


def test_missing_foot_penetration_is_not_recorded():
    frame = _frame(PASSING).drop(columns="foot_penetration")
    table = _table(frame)
    row = table.loc["foot_penetration"]
    assert not row["recorded"] and pd.isna(row["passed"]) and pd.isna(row["share"])
    assert table.drop(index="foot_penetration")["recorded"].all()
    text = "\n".join(plausibility_markdown(table.reset_index(), []))
    assert ("| no foot element deeper than the material it compresses | "
            f"<= {1e3 * FOOT_DEPTH:g} mm: the heel pad and the shoe's sole") in text
    line = next(x for x in text.splitlines() if x.startswith("| no foot element"))
    assert "| not recorded |" in line
    assert "7 of 7 rules pass; not recorded by this study: no foot element" in text
    # the extreme crashes are still five, the next rule's taking the foot's place
    picked = extreme_trials(frame, PARAMS, PULSE_S)
    assert len(picked) == 5 and "foot_penetration" not in {e.rule.key for e in picked}


def test_the_limits_come_from_the_studys_parameters():
    record = ModelParams().to_dict()
    record["contacts"]["seat_material_depth"] = 0.04
    del record["contacts"]["foot_material_depth"]   # an older study: today's default
    params = study_params({"params": record})
    assert params is not None and params.contacts.seat_material_depth == 0.04
    table = plausibility_table(_frame(PASSING), params, PULSE_S).set_index("rule")
    assert table.loc["seat_penetration", "high"] == pytest.approx(40.0)
    assert not table.loc["seat_penetration", "passed"]   # 0.05 m everywhere: all too deep
    assert table.loc["foot_penetration", "high"] == pytest.approx(1e3 * FOOT_DEPTH)
    assert plausibility_table(_frame(PASSING), params, 0.2).set_index("rule").loc[
        "foot_load_in_pulse", "high"] == pytest.approx(200.0)
    # a parameter this version does not know: the depths are not recorded, nothing raises
    assert study_params({"params": {"contacts": {"no_such_field": 1.0}}}) is None
    table = plausibility_table(_frame(PASSING), None, PULSE_S).set_index("rule")
    assert not table.loc["seat_penetration", "recorded"]
    assert table.loc["torso_pitch", "recorded"]
    text = "\n".join(plausibility_markdown(table.reset_index(), None, "no params"))
    assert "not readable by this version" in text and "are not drawn: no params" in text


def _extremes_frame() -> pd.DataFrame:
    """Crash 3 has the largest seat force and the deepest seat element; crash 7 the second
    deepest; 5 the deepest foot element, 8 the largest pitch, 2 the largest H-point excursion,
    9 the shoulder-belt force farthest beyond 5-13 kN."""
    frame = _frame({key: 0 for key in PASSING})
    at = {"seat_force": {3: 60000.0, 7: 20000.0},
          "seat_penetration": {3: 0.12, 7: 0.11, 5: 0.10},
          "foot_penetration": {5: 0.03, 3: 0.02},
          "torso_pitch": {8: 70.0, 3: 65.0},
          "hip_excursion": {2: 0.4, 8: 0.3},
          "shoulder_belt_force": {9: 20000.0, 4: 3000.0}}
    for column, values in at.items():
        for row, value in values.items():
            frame.loc[row, column] = value
    return frame


def test_the_extreme_crashes_by_rule_without_duplicates():
    picked = extreme_trials(_extremes_frame(), PARAMS, PULSE_S)
    assert [(e.trial - FIRST_ID, e.rule.key, e.rank) for e in picked] == [
        (3, "seat_force_95", 1), (7, "seat_penetration", 2), (5, "foot_penetration", 1),
        (8, "torso_pitch", 1), (2, "hip_excursion", 1)]
    assert picked[1].value == pytest.approx(110.0)   # mm
    assert all(e.n == N for e in picked)
    # without the foot's column the shoulder belt's crash comes fifth
    picked = extreme_trials(_extremes_frame().drop(columns="foot_penetration"), PARAMS,
                            PULSE_S)
    assert [e.trial - FIRST_ID for e in picked] == [3, 7, 8, 2, 9]
    assert picked[-1].value == pytest.approx(20.0)   # kN
    assert [e.trial - FIRST_ID for e in extreme_trials(_extremes_frame(), PARAMS, PULSE_S,
                                                      count=2)] == [3, 7]
