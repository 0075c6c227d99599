"""Check a calibration run's best values on fresh stimulation sets (not the run's common random
numbers): Table 2 and the Achilles force range over larger braking-only studies, one per seed.

    python experiments/calibration/check_candidate.py experiments/calibration/run4 [--n 2000]
        [--seeds 100 101]

Writes ``check.json`` and ``check.md`` into the run folder (about 5 s per 2000 sets on 2 cores).
The parameters not calibrated are today's defaults (``--version v0``: v0's), so the check
measures the run's values on that model: its parameter hash is printed with the result.

``--seated-fit`` checks instead the run's best evaluation (lowest objective in ``history.csv``)
whose settled relaxed posture also keeps at least ``MIN_THIGH_CONTACT`` elements of each thigh
on the seat pan (the seated fit that the suite asserts for the defaults), and writes
``check_seated_fit.json`` and ``check_seated_fit.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from agents.calibration import (
    ACHILLES_RANGE,
    MIN_THIGH_CONTACT,
    TABLE2,
    braking_statistics,
    free_parameters_named,
    params_for,
    thighs_on_seat_pan,
)
from brake_env.params import ModelParams
from brake_env.presets import CURRENT_VERSION, VERSIONS, version_defaults
from brake_env.simulator.trial import simulate_trials


def seated_fit_candidate(run: Path, free: tuple, base: ModelParams
                         ) -> tuple[dict[str, float], dict]:
    """The lowest-objective evaluation of the run whose relaxed posture (on ``base`` with the
    run's values) has at least ``MIN_THIGH_CONTACT`` thigh elements on the seat pan on each
    side: (values, selection)."""
    history = pd.read_csv(run / "history.csv").sort_values("objective", kind="stable")
    for rank, (_, row) in enumerate(history.iterrows(), start=1):
        values = {p.name: float(row[p.name]) for p in free}
        thighs = thighs_on_seat_pan(params_for([values[p.name] for p in free], base, free))
        if min(thighs) >= MIN_THIGH_CONTACT:
            return values, {"rule": f"lowest objective with at least {MIN_THIGH_CONTACT} "
                                    "elements of each thigh on the seat pan at rest",
                            "rank": rank, "objective": float(row["objective"]),
                            "thigh_elements_on_seat_pan": list(thighs)}
    raise SystemExit(f"no evaluation in {run / 'history.csv'} meets the seated fit")


def check(run: Path, n: int, seeds: list[int], seated_fit: bool = False,
          version: str = CURRENT_VERSION) -> dict:
    result = json.loads((run / "result.json").read_text())
    free = free_parameters_named(result["settings"]["free"])
    base = version_defaults(version)
    if seated_fit:
        values, selection = seated_fit_candidate(run, free, base)
        params = params_for([values[p.name] for p in free], base, free)
    else:
        values = result["values"]
        params = params_for([values[p.name] for p in free], base, free)
        selection = {"rule": "best objective", "rank": 1, "objective": result["objective"],
                     "thigh_elements_on_seat_pan": list(thighs_on_seat_pan(params))}
    out = {"run": str(run), "n": n, "params_hash": params.hash, "values": values,
           "selection": selection,
           "max_kinetic_energy": result["settings"].get("max_kinetic_energy"), "studies": {}}
    t0 = time.perf_counter()
    for seed in seeds:
        stimulations = np.random.default_rng(seed).uniform(0.0, 1.0, (n, 6))
        out["studies"][str(seed)] = braking_statistics(
            simulate_trials(stimulations, params=params, crash="none"),
            result["settings"].get("max_kinetic_energy"))
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def markdown(out: dict) -> str:
    sel = out["selection"]
    values = ", ".join(f"{k} {v:.4g}" for k, v in out["values"].items())
    lines = [f"# Held-out check of `{out['run']}`", "",
             f"Candidate: {sel['rule']} (number {sel['rank']} of the run's evaluations by "
             f"objective, {sel['objective']:.3f}; thigh elements on the seat pan at rest, "
             f"right/left: {sel['thigh_elements_on_seat_pan'][0]}/"
             f"{sel['thigh_elements_on_seat_pan'][1]} of 30): {values}.", "",
             f"{out['n']} fresh random stimulation sets per seed, braking only (params hash "
             f"`{out['params_hash']}`), {out['wall_time_s']:.0f} s"
             + ("." if out["max_kinetic_energy"] is None else
                f"; accepted trials counted only at rest at impact (kinetic energy at most "
                f"{out['max_kinetic_energy']:g} J)."), "",
             "| seed | accepted | " + " | ".join(f"{k} mean off (SDs) / SD ratio" for k in TABLE2)
             + " | Achilles force p02-p98 (N) |",
             "| --- | --- |" + " --- |" * (len(TABLE2) + 1)]
    for seed, s in out["studies"].items():
        cells = [f"{(s[f'{k}_mean'] - m) / sd:+.2f} / {s[f'{k}_sd'] / sd:.2f}"
                 for k, (m, sd) in TABLE2.items()]
        lines.append(f"| {seed} | {s['accepted_fraction']:.3f} | " + " | ".join(cells)
                     + f" | {s['achilles_force_p02']:.0f}-{s['achilles_force_p98']:.0f} |")
    lines += ["", f"Targets: means within 0.5 SD, SD ratios 0.70-1.30, Achilles force spanning "
              f"{ACHILLES_RANGE[0]:.0f}-{ACHILLES_RANGE[1]:.0f} N."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a calibration run folder (with result.json)")
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 101])
    parser.add_argument("--version", choices=VERSIONS, default=CURRENT_VERSION,
                        help="the model the run's values are checked on: an environment "
                             "version's defaults (default: the current)")
    parser.add_argument("--seated-fit", action="store_true",
                        help="check the best evaluation that also keeps the thighs on the seat pan")
    args = parser.parse_args(argv)
    out = check(args.run, args.n, args.seeds, args.seated_fit, args.version)
    name = "check_seated_fit" if args.seated_fit else "check"
    (args.run / f"{name}.json").write_text(json.dumps(out, indent=2) + "\n")
    (args.run / f"{name}.md").write_text(markdown(out))
    print(markdown(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
