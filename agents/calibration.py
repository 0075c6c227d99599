"""Calibration of the parameters the publication does not give, against its braking facts
(SPEC section 10): Table 2 (mean and SD of the accepted trials' pedal force, hip, knee and ankle
angles and heel distance) and the braking Achilles tendon force range 0.8-3 kN; with
``crash=True`` also against the crash results the publication released as calibration targets
(``reference/hardin2004_calibration_targets.md``, :data:`CRASH_TARGETS`): the acceptance
counts, the Table 3 mean peak forces, peaks within 60 ms and the share of crashes that
dorsiflex beyond 45 deg.

Free parameters (:data:`FREE_PARAMETERS`, each with bounds): the seat position (the bight's
fore-aft and height), the seat pan and seat back angles, the back-contact depth of the L5/T4
points, the ankle reference of the muscle-length table and the friction regularisation
velocity; optionally (:data:`TOEPAN_ANGLE`, calibration round 4) the toepan angle, which SPEC
section 5 sets to 45 deg without a source.  Published values (Table 1, the contact laws, seat
stiffness and damping, friction 1.0, the belts) stay.  Without ``crash`` only the braking phase is
simulated: the crash is never looked at.

The objective uses common random numbers (the same stimulation sets for every candidate) and is
minimised with CMA-ES (the maintained ``cma`` package); :func:`sensitivity` gives central finite
differences of every statistic with respect to every free parameter.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from agents.report import EARLY_PEAK_S
from brake_env.injury import DORSIFLEXION_INJURY_DEG
from brake_env.params import ModelParams
from brake_env.simulator.trial import simulate_trials

TABLE2 = {
    "pedal_force": (597.0, 202.0),
    "hip_angle": (82.0, 11.0),
    "knee_angle": (-76.0, 12.0),
    "ankle_angle": (-22.0, 25.0),
    "heel_distance": (0.132, 0.069),
}
"""Table 2 of the publication: mean and SD over the accepted trials (N, deg, m)."""

ACHILLES_RANGE = (800.0, 3000.0)
"""Braking Achilles tendon force from the lowest to the highest activation (N), publication."""

CRASH_TARGETS = {
    "accepted_fraction": (0.365, 0.05),
    "pedal_and_heel_fraction": (0.421, 0.05),
    "F_RF_mean": (476.0, 0.15),
    "F_CF_mean": (2934.0, 0.15),
    "F_AJ_mean": (4425.0, 0.15),
}
"""Released crash targets: (value, tolerance) of the accepted fraction (3,647 of 10,000) and
of the fraction that passes the pedal-force and heel-distance criteria (4,209), tolerance in
fraction points; and of the Table 3 mean peak forces over the accepted trials (N), tolerance
relative (the issue's 15 %)."""

MIN_PEAK_WITHIN_SHARE = 0.80
"""Share of crashes whose F_CF and F_AJ peak within the publication's 60 ms
(:data:`agents.report.EARLY_PEAK_S`; issue 24)."""
DORSIFLEXION_SHARE = (0.05, 0.20)
"""Share of crashes dorsiflexing beyond the injury threshold
(:data:`brake_env.injury.DORSIFLEXION_INJURY_DEG`, 45 deg; the publication: roughly 10 %;
issue 24 asks for 5-20 %)."""

MIN_ACCEPTED_FRACTION = 0.3
"""Below this accepted fraction a candidate is penalised (the statistics become noise)."""

MIN_THIGH_CONTACT = 15
"""The seated fit of issue 8 (thighs on the seat pan): in the settled relaxed posture at least
this many of each thigh's 30 seat-pan elements press on the pan, as ``tests/test_seated.py``
asserts for the defaults (the knee end may lift off near the pan's front edge)."""


@dataclass(frozen=True)
class FreeParameter:
    """One calibrated parameter: its name, bounds and the SPEC default it starts from, and how a
    value is written into the parameter record."""

    name: str
    low: float
    high: float
    default: float
    unit: str
    apply: Callable[[dict[str, dict[str, Any]], float, ModelParams], None]
    read: Callable[[ModelParams], float]
    """The parameter's value in a parameter record (its unit)."""


def _set_bight_x(g: dict[str, dict[str, Any]], v: float, base: ModelParams) -> None:
    y = g.get("cabin", {}).get("seat_bight", base.cabin.seat_bight)[1]
    g.setdefault("cabin", {})["seat_bight"] = (v, y)


def _set_bight_y(g: dict[str, dict[str, Any]], v: float, base: ModelParams) -> None:
    x = g.get("cabin", {}).get("seat_bight", base.cabin.seat_bight)[0]
    g.setdefault("cabin", {})["seat_bight"] = (x, v)


def _set(group: str, field: str) -> Callable[[dict[str, dict[str, Any]], float, ModelParams],
                                             None]:
    def apply(g: dict[str, dict[str, Any]], v: float, base: ModelParams) -> None:
        g.setdefault(group, {})[field] = float(v)

    return apply


def _set_back_depth(g: dict[str, dict[str, Any]], v: float, base: ModelParams) -> None:
    (_, y5), (_, y4) = base.contacts.back_points
    # T4 sits 1 cm further back than L5, as in SPEC section 4's default points.
    g.setdefault("contacts", {})["back_points"] = ((-v, y5), (-v - 0.01, y4))


FREE_PARAMETERS = (
    FreeParameter("seat_bight_x", -1.00, -0.76, -0.88, "m", _set_bight_x,
                  lambda p: p.cabin.seat_bight[0]),
    FreeParameter("seat_bight_y", 0.10, 0.28, 0.17, "m", _set_bight_y,
                  lambda p: p.cabin.seat_bight[1]),
    FreeParameter("seat_pan_angle_deg", 4.0, 22.0, 14.04, "deg",
                  _set("cabin", "seat_pan_angle_deg"), lambda p: p.cabin.seat_pan_angle_deg),
    FreeParameter("seat_back_angle_deg", 15.0, 35.0, 25.03, "deg",
                  _set("cabin", "seat_back_angle_deg"), lambda p: p.cabin.seat_back_angle_deg),
    FreeParameter("back_depth", 0.06, 0.22, 0.09, "m", _set_back_depth,
                  lambda p: -p.contacts.back_points[0][0]),
    FreeParameter("ankle_reference_deg", 60.0, 120.0, 90.0, "deg",
                  _set("muscles", "ankle_reference_deg"), lambda p: p.muscles.ankle_reference_deg),
    FreeParameter("friction_velocity", 0.02, 0.5, 0.05, "m/s",
                  _set("contacts", "friction_velocity"), lambda p: p.contacts.friction_velocity),
)
"""The parameters the publication does not give, with bounds (SPEC section 10)."""

TOEPAN_ANGLE = FreeParameter("toepan_angle_deg", 30.0, 65.0, 45.0, "deg",
                             _set("cabin", "toepan_angle_deg"), lambda p: p.cabin.toepan_angle_deg)
"""The toepan's angle above the floorpan: a cabin angle that the publication does not give (a
1992 Ford Taurus's, not public) and SPEC section 5 sets to 45 deg; free in calibration round 4
(``run_calibration.py --toepan-angle``).  It turns the foot's bearing surface, so it moves the
ankle angle's spread and the lever of the toepan's force about the ankle, which the braking
Achilles force balances (about 0.06-0.07 m on a 45 deg toepan, where a plantarflexed foot bears
on its toes)."""


def _set_forefoot_end(g: dict[str, dict[str, Any]], v: float, base: ModelParams) -> None:
    regions = list(base.contacts.foot_regions)
    start, _, count = regions[-1]
    regions[-1] = (start, float(v), count)
    g.setdefault("contacts", {})["foot_regions"] = tuple(regions)


FOREFOOT_END = FreeParameter("forefoot_end", 0.80, 1.0, 1.0, "of the heel-to-toe length",
                             _set_forefoot_end, lambda p: p.contacts.foot_regions[-1][1])
"""Where the forefoot's contact elements end along the heel-to-toe line (the publication's 22
elements: their placement is not given): from the toe pads beyond the metatarsal heads (0.8;
the ball of the foot lies at about 0.73 of the foot length, crash_contacts_and_pulses.md
section 3) to the toe tip (1.0, SPEC section 4's layout).  Free in the crash calibration of
issue 24 (``run_calibration.py --crash --forefoot-end``)."""


PEDAL_PAD = (
    FreeParameter("pedal_along", 0.0, 0.25, 0.15, "m", _set("cabin", "pedal_along"),
                  lambda p: p.cabin.pedal_along),
    FreeParameter("pedal_standoff", 0.0, 0.06, 0.02, "m", _set("cabin", "pedal_standoff"),
                  lambda p: p.cabin.pedal_standoff),
)
"""The pedal pad's place (``contacts.pedal_pad``), unpublished: up the toepan from the
junction to where the ball of a foot with its heel on the floor meets it (about 200 mm along
the shoe plane from the heel point, SAE J4004's BOFRP; crash_contacts_and_pulses.md section 3),
and in front of the toepan from flush ("fully depressed to the toepan surface") to a pad left
short of it by its travel stop."""


def free_parameters_named(names: Sequence[str]) -> tuple[FreeParameter, ...]:
    """The free parameters of these names (a run's ``settings["free"]``), in that order."""
    known = {p.name: p for p in (*FREE_PARAMETERS, TOEPAN_ANGLE, FOREFOOT_END, *PEDAL_PAD)}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown free parameter(s) {unknown}; known: {sorted(known)}")
    return tuple(known[n] for n in names)


def params_for(values: Sequence[float], base: ModelParams | None = None,
               free: Sequence[FreeParameter] = FREE_PARAMETERS) -> ModelParams:
    """The parameter record with the free parameters set to ``values`` (their units)."""
    base = base if base is not None else ModelParams()
    groups: dict[str, dict[str, Any]] = {}
    for p, v in zip(free, values, strict=True):
        p.apply(groups, float(v), base)
    return base.replace(**groups)


def braking_statistics(trials: pd.DataFrame, max_kinetic_energy: float | None = None
                       ) -> dict[str, float]:
    """Mean and SD (ddof 1) of the Table 2 variables over the accepted trials, the accepted
    fraction and the 2nd/98th percentiles of the braking Achilles force.

    ``max_kinetic_energy`` (J): count as accepted only the trials also at rest at impact (the
    body's kinetic energy at most this), a stricter protocol than the publication's three
    criteria, for the question whether its "stable braking postures" can meet Table 2."""
    keep = trials["accepted"].to_numpy(dtype=bool)
    if max_kinetic_energy is not None:
        keep = keep & (trials["kinetic_energy"].to_numpy(dtype=float) <= max_kinetic_energy)
    accepted = trials[keep]
    out: dict[str, float] = {"accepted_fraction": len(accepted) / max(len(trials), 1)}
    for name in TABLE2:
        out[f"{name}_mean"] = float(accepted[name].mean()) if len(accepted) else math.nan
        out[f"{name}_sd"] = float(accepted[name].std()) if len(accepted) > 1 else math.nan
    force = accepted["achilles_force"].to_numpy()
    out["achilles_force_p02"] = float(np.percentile(force, 2)) if len(force) else math.nan
    out["achilles_force_p98"] = float(np.percentile(force, 98)) if len(force) else math.nan
    return out


def crash_statistics(trials: pd.DataFrame) -> dict[str, float]:
    """The released crash targets' statistics of a ``crash="accepted"`` frame: the fraction
    passing the pedal-force and heel-distance criteria, the mean peak F_RF, F_CF and F_AJ over
    the accepted, crashed trials (N), the share of them whose F_CF and F_AJ each peak within
    60 ms, and the share dorsiflexing beyond 45 deg."""
    passed = ~(trials["rejected_pedal_force"].to_numpy(dtype=bool)
               | trials["rejected_heel_distance"].to_numpy(dtype=bool))
    crashed = trials[trials["accepted"].to_numpy(dtype=bool)
                     & trials["crashed"].to_numpy(dtype=bool)]
    out = {"pedal_and_heel_fraction": float(passed.mean()) if len(trials) else math.nan}
    for force in ("F_RF", "F_CF", "F_AJ"):
        out[f"{force}_mean"] = float(crashed[force].mean()) if len(crashed) else math.nan
    for force in ("F_CF", "F_AJ"):
        out[f"{force}_within_60ms"] = (float((crashed[f"t_{force}"] <= EARLY_PEAK_S).mean())
                                       if len(crashed) else math.nan)
    out["dorsiflexion_share"] = (float((crashed["peak_dorsiflexion"]
                                        > DORSIFLEXION_INJURY_DEG).mean())
                                 if len(crashed) else math.nan)
    return out


def thighs_on_seat_pan(params: ModelParams) -> tuple[int, int]:
    """(right, left) number of thigh elements that press on the seat pan in the settled relaxed
    posture (``seated_state``), from the element table and the seat pan's contact law."""
    from brake_env.model.body import body_points
    from brake_env.model.cabin import SEAT_PAN, surface_table
    from brake_env.model.contacts import (
        EL_LY,
        EL_SEG,
        EL_SURFACES,
        SEG_THIGH_L,
        SEG_THIGH_R,
        element_table,
        surface_contact,
    )
    from brake_env.simulator.seated import seated_state

    c = params.contacts
    elements = element_table(params)
    surfaces = surface_table(params)
    points = body_points(seated_state(params)[:9], elements[:, EL_SEG:EL_LY + 1], params)
    counts = {SEG_THIGH_R: 0, SEG_THIGH_L: 0}
    for e, (x, y) in enumerate(points):
        seg = int(elements[e, EL_SEG])
        if seg not in counts or not int(elements[e, EL_SURFACES]) >> SEAT_PAN & 1:
            continue
        if surface_contact(x, y, 0.0, 0.0, elements, e, surfaces, SEAT_PAN, c.friction,
                           c.friction_velocity, c.velocity_smoothing)[2] > 0.0:
            counts[seg] += 1
    return counts[SEG_THIGH_R], counts[SEG_THIGH_L]


def objective_terms(stats: dict[str, float]) -> dict[str, float]:
    """The squared, SD-normalised misfits of the calibration targets (0 = on target)."""
    terms = {}
    for name, (mean, sd) in TABLE2.items():
        terms[f"{name}_mean"] = ((stats[f"{name}_mean"] - mean) / sd) ** 2
        terms[f"{name}_sd"] = (stats[f"{name}_sd"] / sd - 1.0) ** 2
    low, high = ACHILLES_RANGE
    terms["achilles_low"] = (max(0.0, stats["achilles_force_p02"] - low) / low) ** 2
    terms["achilles_high"] = (max(0.0, high - stats["achilles_force_p98"]) / high) ** 2
    if "F_CF_mean" in stats:
        terms.update(_crash_terms(stats))
    else:
        short = max(0.0, MIN_ACCEPTED_FRACTION - stats["accepted_fraction"])
        terms["acceptance"] = (short / MIN_ACCEPTED_FRACTION * 10.0) ** 2
    return {k: (v if math.isfinite(v) else 1e3) for k, v in terms.items()}


def _crash_terms(stats: dict[str, float]) -> dict[str, float]:
    """Misfits of :data:`CRASH_TARGETS` (1 = off by the tolerance), of the peak timing (1 = a
    share 0.1 short of :data:`MIN_PEAK_WITHIN_SHARE`) and of the dorsiflexion share (1 = 0.05
    outside :data:`DORSIFLEXION_SHARE`)."""
    terms = {}
    for name in ("accepted_fraction", "pedal_and_heel_fraction"):
        target, tolerance = CRASH_TARGETS[name]
        terms[name] = ((stats[name] - target) / tolerance) ** 2
    for name in ("F_RF_mean", "F_CF_mean", "F_AJ_mean"):
        target, tolerance = CRASH_TARGETS[name]
        terms[name] = ((stats[name] / target - 1.0) / tolerance) ** 2
    for force in ("F_CF", "F_AJ"):
        short = max(0.0, MIN_PEAK_WITHIN_SHARE - stats[f"{force}_within_60ms"])
        terms[f"{force}_within_60ms"] = (short / 0.1) ** 2
    low, high = DORSIFLEXION_SHARE
    share = stats["dorsiflexion_share"]
    terms["dorsiflexion_share"] = (max(0.0, low - share, share - high) / 0.05) ** 2
    return terms


def evaluate(values: Sequence[float], stimulations: np.ndarray, base: ModelParams | None = None,
             free: Sequence[FreeParameter] = FREE_PARAMETERS, workers: int | None = None,
             max_kinetic_energy: float | None = None, crash: bool = False
             ) -> tuple[float, dict[str, float]]:
    """(objective, statistics) of one candidate on ``stimulations``: braking trials only, or
    with ``crash`` also the crash of every accepted trial and the crash targets."""
    try:
        params = params_for(values, base, free)
        trials = simulate_trials(stimulations, params=params,
                                 crash="accepted" if crash else "none", workers=workers)
    except (ValueError, RuntimeError) as exc:
        return 1e4, {"error": str(exc)}
    stats = braking_statistics(trials, max_kinetic_energy)
    if crash:
        stats.update(crash_statistics(trials))
    terms = objective_terms(stats)
    return float(sum(terms.values())), {**stats, **{f"misfit_{k}": v for k, v in terms.items()}}


def _to_unit(values: Sequence[float], free: Sequence[FreeParameter]) -> np.ndarray:
    return np.array([(v - p.low) / (p.high - p.low) for v, p in zip(values, free, strict=True)])


def _from_unit(x: Sequence[float], free: Sequence[FreeParameter]) -> np.ndarray:
    return np.array([p.low + min(max(v, 0.0), 1.0) * (p.high - p.low)
                     for v, p in zip(x, free, strict=True)])


def calibrate(out_dir: str | Path, n_trials: int = 400, seed: int = 0, max_evaluations: int = 300,
              population: int | None = None, sigma0: float = 0.2,
              start: Sequence[float] | None = None,
              free: Sequence[FreeParameter] = FREE_PARAMETERS,
              workers: int | None = None,
              max_kinetic_energy: float | None = None, crash: bool = False,
              base: ModelParams | None = None) -> dict[str, Any]:
    """Run CMA-ES (bounds scaled to [0, 1]) and write ``history.csv`` (one row per evaluation,
    appended as it runs) and ``result.json`` (best values, statistics, settings, run time).
    ``max_kinetic_energy``: as in :func:`braking_statistics`; ``crash``: as in
    :func:`evaluate`; ``base``: the record the free parameters are set in (default: the
    defaults), recorded in the settings by its hash.

    Resumable: evaluations already in ``history.csv`` for the same settings are replayed into
    the optimiser instead of being simulated again."""
    import cma

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    stimulations = rng.uniform(0.0, 1.0, (n_trials, 6))
    settings = {"n_trials": n_trials, "seed": seed, "max_evaluations": max_evaluations,
                "population": population, "sigma0": sigma0,
                "free": [p.name for p in free],
                "start": list(start) if start is not None else [p.default for p in free]}
    if max_kinetic_energy is not None:
        settings["max_kinetic_energy"] = max_kinetic_energy
    if crash:
        settings["crash"] = True
    if base is not None:
        settings["base_params_hash"] = base.hash
    history_path = out / "history.csv"
    done: dict[tuple[float, ...], float] = {}
    settings_path = out / "settings.json"
    if settings_path.exists() and json.loads(settings_path.read_text()) == settings \
            and history_path.exists():
        old = pd.read_csv(history_path)
        for _, row in old.iterrows():
            done[tuple(round(float(row[p.name]), 12) for p in free)] = float(row["objective"])
    else:
        settings_path.write_text(json.dumps(settings, indent=2))
        history_path.unlink(missing_ok=True)
    x0 = _to_unit(settings["start"], free)
    options = {"bounds": [0.0, 1.0], "maxfevals": max_evaluations, "seed": seed + 1,
               "verbose": -9}
    if population:
        options["popsize"] = population
    es = cma.CMAEvolutionStrategy(list(x0), sigma0, options)
    t0 = time.perf_counter()
    best: tuple[float, np.ndarray, dict[str, float]] = (math.inf, x0, {})
    evaluations = 0
    while not es.stop():
        candidates = es.ask()
        scores = []
        for x in candidates:
            values = _from_unit(x, free)
            key = tuple(round(float(v), 12) for v in values)
            if key in done:
                score, stats = done[key], {}
            else:
                score, stats = evaluate(values, stimulations, base=base, free=free,
                                        workers=workers, max_kinetic_energy=max_kinetic_energy,
                                        crash=crash)
                row = {p.name: float(v) for p, v in zip(free, values, strict=True)}
                row.update({"objective": score, **{k: v for k, v in stats.items()
                                                    if isinstance(v, float)}})
                pd.DataFrame([row]).to_csv(history_path, mode="a", index=False,
                                           header=not history_path.exists())
            evaluations += 1
            scores.append(score)
            if score < best[0]:
                best = (score, values, stats)
        es.tell(candidates, scores)
    best_values = best[1]
    if not best[2]:
        _, best_stats = evaluate(best_values, stimulations, base=base, free=free,
                                 workers=workers, max_kinetic_energy=max_kinetic_energy,
                                 crash=crash)
    else:
        best_stats = best[2]
    result = {"objective": best[0],
              "values": {p.name: float(v) for p, v in zip(free, best_values, strict=True)},
              "statistics": best_stats, "evaluations": evaluations,
              "wall_time_s": time.perf_counter() - t0, "settings": settings}
    (out / "result.json").write_text(json.dumps(result, indent=2))
    return result


def sensitivity(values: Sequence[float], n_trials: int = 400, seed: int = 0,
                relative_step: float = 0.05, free: Sequence[FreeParameter] = FREE_PARAMETERS,
                workers: int | None = None, max_kinetic_energy: float | None = None,
                crash: bool = False, base: ModelParams | None = None) -> pd.DataFrame:
    """Central finite differences of every braking statistic with respect to every free
    parameter, at ``values`` (step: ``relative_step`` of each parameter's range), with common
    random numbers.  Rows: parameters; columns: d(statistic)/d(parameter) in their units."""
    stimulations = np.random.default_rng(seed).uniform(0.0, 1.0, (n_trials, 6))
    rows = {}
    for k, p in enumerate(free):
        h = relative_step * (p.high - p.low)
        up = np.array(values, dtype=float)
        down = up.copy()
        up[k] = min(up[k] + h, p.high)
        down[k] = max(down[k] - h, p.low)
        _, s_up = evaluate(up, stimulations, base=base, free=free, workers=workers,
                           max_kinetic_energy=max_kinetic_energy, crash=crash)
        _, s_down = evaluate(down, stimulations, base=base, free=free, workers=workers,
                             max_kinetic_energy=max_kinetic_energy, crash=crash)
        rows[p.name] = {name: (s_up[name] - s_down[name]) / (up[k] - down[k])
                        for name in s_up if name in s_down and not name.startswith("misfit")
                        and isinstance(s_up[name], float)}
    return pd.DataFrame(rows).T


__all__ = ["ACHILLES_RANGE", "CRASH_TARGETS", "FOREFOOT_END", "FREE_PARAMETERS", "TABLE2",
           "PEDAL_PAD", "TOEPAN_ANGLE",
           "FreeParameter", "braking_statistics", "calibrate", "crash_statistics", "evaluate",
           "free_parameters_named",
           "objective_terms", "params_for", "sensitivity"]
