"""Calibrate the unpublished parameters against the publication's braking facts (SPEC section
10) and write the report of targets, achieved values and sensitivities.

    python experiments/calibration/run_calibration.py [--out experiments/calibration/run]
        [--trials 400] [--evaluations 250] [--seed 0] [--start probe|defaults] [--toepan-angle]
        [--at-rest] [--sigma0 S] [--crash] [--forefoot-end] [--start-from RUN]

``--start-from RUN`` starts from the lowest-objective evaluation in RUN's ``history.csv`` (a
previous round; parameters it did not have start at their defaults).  ``--crash`` adds the
crash targets the publication released (acceptance counts, Table 3 mean peak forces, peaks
within 60 ms, dorsiflexion share; issue 24): every candidate then also crashes its accepted
trials.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from agents.calibration import (
    ACHILLES_RANGE,
    CRASH_TARGETS,
    FOREFOOT_END,
    FREE_PARAMETERS,
    PEDAL_PAD,
    TABLE2,
    TOEPAN_ANGLE,
    FreeParameter,
    calibrate,
    sensitivity,
)
from agents.report import SETTLED_KINETIC_ENERGY_J

PROBE_START = (-0.84, 0.17, 14.04, 25.03, 0.185, 90.0, 0.18)
"""First round's start: SPEC's cabin with the seat 4 cm forward, the back points 9.5 cm deeper
and v0 = 0.18 m/s (the probe of the physical-fidelity issue); the other values are SPEC's."""


def _markdown_table(table) -> str:
    if table.empty:
        return "(not computed)"
    head = "| parameter | " + " | ".join(table.columns) + " |"
    rule = "| --- |" + " --- |" * len(table.columns)
    rows = [f"| {name} | " + " | ".join(f"{v:.3g}" for v in row) + " |"
            for name, row in table.iterrows()]
    return "\n".join([head, rule, *rows])


def write_report(out: Path, result: dict, table, free=FREE_PARAMETERS) -> None:
    s = result["statistics"]
    crash = result["settings"].get("crash", False)
    phases = "braking and crash" if crash else "braking phase only"
    lines = [f"# Calibration of the unpublished parameters ({phases})", "",
             f"CMA-ES, {result['evaluations']} evaluations of {result['settings']['n_trials']} "
             f"random stimulation sets (common random numbers, seed "
             f"{result['settings']['seed']}), {result['wall_time_s'] / 60:.1f} min on 2 cores; "
             f"objective {result['objective']:.3f}.", "",
             "## Calibrated values", "", "| parameter | value | bounds | SPEC default |",
             "| --- | --- | --- | --- |"]
    for p in free:
        lines.append(f"| {p.name} ({p.unit}) | {result['values'][p.name]:.4g} | "
                     f"{p.low:g} to {p.high:g} | {p.default:g} |")
    at_rest = result["settings"].get("max_kinetic_energy")
    population = ("accepted trials" if at_rest is None else
                  f"accepted trials at rest at impact, kinetic energy at most {at_rest:g} J")
    lines += ["", f"## Targets (Table 2, {population}) against achieved", "",
              "| variable | target mean (SD) | achieved mean (SD) | mean off by (target SDs) | "
              "SD ratio |", "| --- | --- | --- | --- | --- |"]
    for name, (mean, sd) in TABLE2.items():
        m, d = s[f"{name}_mean"], s[f"{name}_sd"]
        lines.append(f"| {name} | {mean:g} ({sd:g}) | {m:.4g} ({d:.3g}) | "
                     f"{(m - mean) / sd:+.2f} | {d / sd:.2f} |")
    lines += ["", f"Braking Achilles tendon force, 2nd-98th percentile over accepted trials: "
              f"{s['achilles_force_p02']:.0f}-{s['achilles_force_p98']:.0f} N (publication "
              f"{ACHILLES_RANGE[0]:.0f}-{ACHILLES_RANGE[1]:.0f} N). Accepted fraction "
              f"{s['accepted_fraction']:.2f}.", ""]
    if crash:
        lines += ["## Crash targets against achieved", "", "| statistic | target | achieved |",
                  "| --- | --- | --- |"]
        for name, (target, tolerance) in CRASH_TARGETS.items():
            lines.append(f"| {name} | {target:g} (+/- {tolerance:g}) | {s[name]:.4g} |")
        for name in ("F_CF_within_60ms", "F_AJ_within_60ms"):
            lines.append(f"| {name} | >= 0.8 | {s[name]:.3g} |")
        lines += [f"| dorsiflexion_share | 0.05-0.20 | {s['dorsiflexion_share']:.3g} |", ""]
    lines += ["## Sensitivity (central differences at the calibrated values)", "",
              "d(statistic)/d(parameter), statistic units per parameter unit:", "",
              _markdown_table(table)]
    (out / "report.md").write_text("\n".join(lines) + "\n")


def _current_values(free: tuple[FreeParameter, ...]) -> list[float]:
    """The free parameters' values in today's default ``ModelParams``."""
    from brake_env.params import ModelParams

    p = ModelParams()
    return [f.read(p) for f in free]


def _best_of(run: Path, free: tuple[FreeParameter, ...]) -> list[float]:
    """The lowest-objective evaluation of ``run/history.csv`` (its values of ``free``; a
    parameter the run did not have takes today's default)."""
    import pandas as pd

    history = pd.read_csv(run / "history.csv")
    best = history.loc[history["objective"].idxmin()]
    defaults = _current_values(free)
    return [float(best[p.name]) if p.name in best else d for p, d in zip(free, defaults,
                                                                          strict=True)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/calibration/run")
    parser.add_argument("--trials", type=int, default=400)
    parser.add_argument("--evaluations", type=int, default=250)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-sensitivity", action="store_true")
    parser.add_argument("--start", choices=("probe", "defaults"), default="probe",
                        help="start from the probe point or from today's defaults (a second "
                             "round after a model change)")
    parser.add_argument("--toepan-angle", action="store_true",
                        help="also calibrate the toepan angle (round 4; it starts at 45 deg)")
    parser.add_argument("--at-rest", action="store_true",
                        help="count as accepted only the trials also at rest at impact (kinetic "
                             "energy at most 1 J): a stricter protocol than the publication's")
    parser.add_argument("--forefoot-end", action="store_true",
                        help="also calibrate where the forefoot elements end (issue 24)")
    parser.add_argument("--pedal-pad", action="store_true",
                        help="brake on the pedal pad (contacts.pedal_pad) and calibrate its place")
    parser.add_argument("--start-from", default=None, metavar="RUN",
                        help="start from the best evaluation of a previous run's history.csv")
    parser.add_argument("--crash", action="store_true",
                        help="also crash the accepted trials and fit the released crash targets")
    parser.add_argument("--sigma0", type=float, default=None,
                        help="CMA-ES's initial step in the unit box (default 0.2 from the probe "
                             "point, 0.08 from the defaults)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    t0 = time.perf_counter()
    free = (FREE_PARAMETERS + ((TOEPAN_ANGLE,) if args.toepan_angle else ())
            + ((FOREFOOT_END,) if args.forefoot_end else ())
            + (PEDAL_PAD if args.pedal_pad else ()))
    from brake_env.params import ModelParams

    base = ModelParams().replace(contacts={"pedal_pad": True}) if args.pedal_pad else None
    if args.start_from is not None:
        start = _best_of(Path(args.start_from), free)
    elif args.start == "probe":
        start = list(PROBE_START) + [p.default for p in free[len(PROBE_START):]]
    else:
        start = _current_values(free)
    sigma0 = (args.sigma0 if args.sigma0 is not None
              else 0.2 if args.start == "probe" and args.start_from is None else 0.08)
    at_rest = SETTLED_KINETIC_ENERGY_J if args.at_rest else None
    result = calibrate(out, n_trials=args.trials, seed=args.seed,
                       max_evaluations=args.evaluations, start=start, sigma0=sigma0, free=free,
                       max_kinetic_energy=at_rest, crash=args.crash, base=base)
    values = [result["values"][p.name] for p in free]
    if args.no_sensitivity:
        import pandas as pd

        table = pd.DataFrame()
    else:
        table = sensitivity(values, n_trials=args.trials, seed=args.seed, free=free,
                            max_kinetic_energy=at_rest, crash=args.crash, base=base)
        table.to_csv(out / "sensitivity.csv")
    result["total_wall_time_s"] = time.perf_counter() - t0
    (out / "result.json").write_text(json.dumps(result, indent=2))
    write_report(out, result, table, free)
    print(json.dumps({"objective": result["objective"], "values": result["values"]}, indent=2))
    print(f"wrote {out / 'report.md'}", file=sys.stderr)
    return 0 if np.isfinite(result["objective"]) else 1


if __name__ == "__main__":
    sys.exit(main())
