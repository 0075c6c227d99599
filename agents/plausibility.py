"""Plausibility of a study's crashes: the rules of :data:`PLAUSIBILITY_RULES`, each with its own
required share of the crashed, stable trials, and the five most extreme crashes drawn as
``brake-env simulate --plot`` draws a trial.

:func:`agents.report.write_report` writes the table as ``tables/plausibility.csv``, the figures
as ``figures/extreme_trial_<trial>.png`` and both into the Fidelity section of ``report.md``.
Limits that the kinematic checks already hold come from :data:`agents.report.KINEMATIC_VARIABLES`;
the material depths come from the study's parameter record, the pulse duration from its pulse.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from agents.report import (
    KINEMATIC_VARIABLES,
    NOT_RECORDED,
    _fmt,
    _md,
    _pct,
    _verdict,
    crashed_trials,
    share_within,
)
from brake_env.model.pulse import CrashPulse
from brake_env.params import ModelParams

__all__ = ["PLAUSIBILITY_RULES", "EXTREME_RULES", "Extreme", "PlausibilityRule",
           "draw_extreme_trials", "extreme_trials", "plausibility_markdown",
           "plausibility_table", "study_params"]


class PlausibilityRule(NamedTuple):
    """A rule that ``required_share`` of the crashes must meet: the per-crash value of
    ``columns`` (trials.parquet, times ``scale`` in ``unit``) lies in [``low``, ``high``].
    ``high`` as text names where it comes from at report time: a ``contacts`` field of the
    study's :class:`~brake_env.params.ModelParams` (m), or ``"pulse"`` (the pulse duration, s).
    Several columns (the foot forces) make a value of their latest peak time after impact, a
    force that stays 0 having no peak."""

    key: str
    rule: str
    columns: tuple[str, ...]
    unit: str
    scale: float
    low: float
    high: float | str
    required_share: float
    source: str
    """Where the limit comes from (shown beside it)."""
    extreme: str
    """What the crash farthest beyond the limit has (the caption of its figure)."""


def _kinematic(column: str) -> Any:
    return next(v for v in KINEMATIC_VARIABLES if v.column == column)


_SEAT, _PITCH, _BELT, _HIP = (_kinematic(c) for c in ("seat_force", "torso_pitch",
                                                      "shoulder_belt_force", "hip_excursion"))
_KINEMATIC_SOURCE = "the kinematic check above"
PLAUSIBILITY_RULES = (
    PlausibilityRule("seat_force_95", "seat force at most 15 kN", ("seat_force",), _SEAT.unit,
                     _SEAT.scale, -math.inf, 15.0, 0.95, "", "largest seat force"),
    PlausibilityRule("seat_force_all", "seat force at most 25 kN", ("seat_force",), _SEAT.unit,
                     _SEAT.scale, -math.inf, 25.0, 1.0, "", "largest seat force"),
    PlausibilityRule("seat_penetration", "no seat element deeper than the material it "
                     "compresses", ("seat_penetration",), "mm", 1e3, -math.inf,
                     "seat_material_depth", 0.99, "80 mm of cushion foam and the buttock "
                     "tissue on it (docstring of `contacts.seat_material_depth`, "
                     "brake_env/params.py)", "deepest seat element"),
    PlausibilityRule("foot_penetration", "no foot element deeper than the material it "
                     "compresses", ("foot_penetration",), "mm", 1e3, -math.inf,
                     "foot_material_depth", 0.99, "the heel pad and the shoe's sole "
                     "(docstring of `contacts.foot_material_depth`, brake_env/params.py)",
                     "deepest foot element"),
    PlausibilityRule("torso_pitch", "torso pitch (forward of vertical) at most "
                     f"{_PITCH.check[1]:g} {_PITCH.unit}", (_PITCH.column,), _PITCH.unit,
                     _PITCH.scale, *_PITCH.check, 0.95, _KINEMATIC_SOURCE,
                     "largest torso pitch"),
    PlausibilityRule("shoulder_belt_force", f"shoulder-belt force within {_BELT.check_text}",
                     (_BELT.column,), _BELT.unit, _BELT.scale, *_BELT.check, 0.95,
                     _KINEMATIC_SOURCE, "shoulder-belt force nearest to or farthest "
                     "beyond an end of its range"),
    PlausibilityRule("hip_excursion", f"H-point excursion at most {_HIP.check[1]:g} "
                     f"{_HIP.unit}", (_HIP.column,), _HIP.unit, _HIP.scale, -math.inf,
                     _HIP.check[1], 0.95, "the upper end of the kinematic check above",
                     "largest H-point excursion"),
    PlausibilityRule("foot_load_in_pulse", "no foot loading after the pulse harder than "
                     "during it (F_RF, F_CF and F_AJ peak within the pulse)",
                     ("F_RF", "F_CF", "F_AJ"), "ms", 1e3, -math.inf, "pulse", 0.95,
                     "the study's pulse duration (study.json `pulse.duration_s`)",
                     "latest foot-force peak"),
)
"""The plausibility rules (limits in display units)."""
EXTREME_RULES = ("seat_force_95", "seat_penetration", "foot_penetration", "torso_pitch",
                 "hip_excursion", "shoulder_belt_force", "foot_load_in_pulse")
"""Keys of the rules whose most extreme crash is drawn, in this order, until five are."""
N_EXTREMES = 5
_RULES = {rule.key: rule for rule in PLAUSIBILITY_RULES}


class Extreme(NamedTuple):
    """Crash ``trial`` (trials.parquet's ``trial``) is at ``rank`` (1: farthest beyond the limit)
    of the ``n`` crashes by ``rule``, with ``value`` (display units)."""

    trial: int
    rule: PlausibilityRule
    value: float
    rank: int
    n: int


def study_params(study: dict[str, Any]) -> ModelParams | None:
    """The parameters a study ran with (study.json's ``params``; fields it lacks take today's
    defaults), None when this version cannot read them (a parameter it does not know)."""
    try:
        return ModelParams.from_dict(study.get("params", {}))
    except (ValueError, TypeError):
        return None


def _high(rule: PlausibilityRule, params: ModelParams | None, pulse_duration: float) -> float:
    """The rule's upper limit in display units (NaN: its parameter record is not readable)."""
    if not isinstance(rule.high, str):
        return rule.high
    if rule.high == "pulse":
        return pulse_duration * rule.scale
    return math.nan if params is None else getattr(params.contacts, rule.high) * rule.scale


def _values(data: pd.DataFrame, rule: PlausibilityRule) -> np.ndarray | None:
    """Per-crash value of ``rule`` in display units (None: a column not recorded).  Of several
    forces, the latest peak time of those loaded; -inf when none is (no peak, so no late one)."""
    if len(rule.columns) == 1:
        column = rule.columns[0]
        return data[column].to_numpy(dtype=float) * rule.scale if column in data else None
    if not all(c in data and f"t_{c}" in data for c in rule.columns):
        return None
    times = [np.where(data[f].to_numpy(dtype=float) > 0.0,
                      data[f"t_{f}"].to_numpy(dtype=float), -np.inf) for f in rule.columns]
    return np.max(times, axis=0) * rule.scale


def _trial_ids(data: pd.DataFrame) -> np.ndarray:
    """Each row's trials.parquet ``trial`` (the index where a frame lacks the column)."""
    return (data["trial"] if "trial" in data else data.index).to_numpy()


def _beyond(values: np.ndarray, low: float, high: float) -> np.ndarray:
    """How far each value lies beyond the limits (negative inside).  A value -inf (no peak)
    under a limit -inf gives NaN on that side, which fmax passes over."""
    with np.errstate(invalid="ignore"):
        return np.fmax(low - values, values - high)


def plausibility_table(trials: pd.DataFrame, params: ModelParams | None,
                       pulse_duration: float) -> pd.DataFrame:
    """Each rule over the crashed, stable trials: limits (display units), the share inside them,
    the worst value (farthest beyond a limit) and its trial, and whether the share reaches the
    rule's ``required_share``.  A column the study lacks, or a limit from an unreadable
    parameter record: ``recorded`` False, no numbers.  ``pulse_duration`` in s."""
    data = crashed_trials(trials)
    ids = _trial_ids(data)
    rows = []
    for rule in PLAUSIBILITY_RULES:
        high = _high(rule, params, pulse_duration)
        values = _values(data, rule)
        row: dict[str, Any] = {"rule": rule.key, "description": rule.rule, "unit": rule.unit,
                               "low": rule.low, "high": high, "limit_source": rule.source,
                               "required_share": rule.required_share,
                               "recorded": values is not None and not math.isnan(high)}
        if row["recorded"]:
            keep = ~np.isnan(values)
            v, trial = values[keep], ids[keep]
            count, share = share_within(v, rule.low, high)
            row.update(n=len(v), count=count, share=share,
                       passed=bool(share >= rule.required_share) if len(v) else None)
            worst = int(np.argmax(_beyond(v, rule.low, high))) if len(v) else None
            if worst is not None and math.isfinite(v[worst]):
                row.update(worst=v[worst], worst_trial=int(trial[worst]))
        rows.append(row)
    cols = ["rule", "description", "unit", "low", "high", "limit_source", "required_share",
            "recorded", "n", "count", "share", "worst", "worst_trial", "passed"]
    return pd.DataFrame(rows).reindex(columns=cols)


def extreme_trials(trials: pd.DataFrame, params: ModelParams | None, pulse_duration: float,
                   count: int = N_EXTREMES) -> list[Extreme]:
    """The ``count`` crashes to draw: by each rule of :data:`EXTREME_RULES` in turn (those
    recorded), the crash farthest beyond its limit that is not drawn for an earlier rule."""
    data = crashed_trials(trials)
    ids = _trial_ids(data)
    chosen: list[Extreme] = []
    for key in EXTREME_RULES:
        if len(chosen) == count:
            break
        rule = _RULES[key]
        values, high = _values(data, rule), _high(rule, params, pulse_duration)
        if values is None or math.isnan(high):
            continue
        beyond = _beyond(values, rule.low, high)
        # NaN (not computed) and -inf (no peak) are never extreme
        order = [i for i in np.argsort(-beyond, kind="stable") if np.isfinite(beyond[i])]
        drawn = {e.trial for e in chosen}
        pick = next((i for i in order if int(ids[i]) not in drawn), None)
        if pick is not None:
            chosen.append(Extreme(int(ids[pick]), rule, float(values[pick]),
                                  order.index(pick) + 1, len(order)))
    return chosen


def draw_extreme_trials(trials: pd.DataFrame, extremes: list[Extreme], params: ModelParams,
                        pulse: CrashPulse, figures_dir: Path) -> list[tuple[Extreme, str, str]]:
    """Re-simulate each extreme crash from its stimulation with the study's ``params`` and
    ``pulse`` and save its :func:`brake_env.plotting.trial_figure` in ``figures_dir``; returns
    (extreme, file name, note) with the note naming the peaks that the re-simulation does not
    reproduce (the model or its defaults changed since the study), empty when all agree."""
    from brake_env.params import MUSCLE_NAMES
    from brake_env.plotting import trial_figure
    from brake_env.simulator.trial import simulate_trial

    by_id = trials.set_index("trial") if "trial" in trials else trials
    for old in figures_dir.glob("extreme_trial_*.png"):   # a previous report's extremes
        old.unlink()
    out = []
    for extreme in extremes:
        row = by_id.loc[extreme.trial]
        result = simulate_trial(row[[f"u_{m}" for m in MUSCLE_NAMES]].to_numpy(dtype=float),
                                params=params, pulse=pulse, record=True)
        name = f"extreme_trial_{extreme.trial}.png"
        trial_figure(result, params).savefig(figures_dir / name, dpi=100)
        shared = [k for k in result.peaks if k in row.index]
        differ = [k for k in shared if not np.isclose(result.peaks[k], float(row[k]),
                                                      rtol=1e-6, atol=0.0, equal_nan=True)]
        note = "" if not differ else (
            f" The re-simulation differs in {len(differ)} of its {len(shared)} peaks ({differ[0]} "
            f"{result.peaks[differ[0]]:.4g} against the study's {float(row[differ[0]]):.4g}): "
            "the model or its defaults changed since the study.")
        out.append((extreme, name, note))
    return out


def _limit_text(rule: PlausibilityRule, low: float, high: float) -> str:
    text = (f"{low:g}-{high:g} {rule.unit}" if math.isfinite(low)
            else f"<= {high:g} {rule.unit}")
    return f"{text}: {rule.source}" if rule.source else text


def plausibility_markdown(table: pd.DataFrame,
                          drawn: list[tuple[Extreme, str, str]] | None,
                          not_drawn: str = "") -> list[str]:
    """The Plausibility subsection: the table, a summary and the links to the extreme crashes
    (``drawn``; None with the reason ``not_drawn`` when they could not be re-simulated)."""
    counted = table["n"].dropna()
    n = int(counted.max()) if len(counted) else 0
    out = [f"### Plausibility (crashed, stable trials, n = {n})\n",
           "Does the crash stay physical? Each rule must hold in its share of the crashes. The "
           "worst value is that of the crash farthest beyond the limit; a penetration limit is "
           "the material an element compresses, from the study's parameters; a foot force "
           "that stays 0 has no peak and meets the timing rule. Table: "
           "[tables/plausibility.csv](tables/plausibility.csv).\n"]
    rows, failed, missing = [], [], []
    for r in table.to_dict("records"):
        rule = _RULES[r["rule"]]
        required = _pct(r["required_share"])
        if not r["recorded"]:
            limit = _limit_text(rule, r["low"], r["high"]) if math.isfinite(r["high"]) \
                else f"{rule.source}: study.json's params not readable by this version"
            rows.append([r["description"], limit, required, NOT_RECORDED, "–", "–"])
            missing.append(r["description"])
            continue
        worst = "–" if not math.isfinite(r["worst"]) else \
            f"{_fmt(r['worst'], 3)} {r['unit']} (trial {int(r['worst_trial'])})"
        rows.append([r["description"], _limit_text(rule, r["low"], r["high"]), required,
                     f"{_pct(r['share'])} ({int(r['count'])} of {int(r['n'])})", worst,
                     _verdict(r["passed"])])
        if isinstance(r["passed"], bool | np.bool_) and not r["passed"]:
            failed.append(r["description"])
    out.append(_md(["rule", "limit", "required share", "measured share", "worst", "verdict"],
                   rows, "llrrrl") + "\n")
    decided = int(table["passed"].notna().sum())
    summary = f"**Plausibility summary**: {decided - len(failed)} of {decided} rules pass"
    if failed:
        summary += "; failing: " + "; ".join(failed)
    if missing:
        summary += "; not recorded by this study: " + "; ".join(missing)
    out.append(summary + ".\n")
    if drawn is None:
        out.append(f"The most extreme crashes are not drawn: {not_drawn}.\n")
    elif drawn:
        out.append("The most extreme crashes, re-simulated from their stimulation with the "
                   "study's parameters and pulse (the figure of `brake-env simulate --plot`):\n")
        out.append("\n".join(
            f"- [trial {e.trial}](figures/{name}): {e.rule.extreme}, {_fmt(e.value, 3)} "
            f"{e.rule.unit} (rule: {e.rule.rule}; rank {e.rank} of {e.n}).{note}"
            for e, name, note in drawn) + "\n")
    return out
