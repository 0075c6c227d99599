"""Check a calibration run's best values on fresh stimulation sets (not the run's common random
numbers): Table 2 and the Achilles force range over larger braking-only studies, one per seed.

    python experiments/calibration/check_candidate.py experiments/calibration/run4 [--n 2000]
        [--seeds 100 101]

Writes ``check.json`` and ``check.md`` into the run folder (about 5 s per 2000 sets on 2 cores).
The parameters not calibrated are today's defaults, so the check measures the run's values on
today's model: its parameter hash is printed with the result.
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
    TABLE2,
    braking_statistics,
    free_parameters_named,
    params_for,
)
from brake_env.simulator.trial import simulate_trials


def check(run: Path, n: int, seeds: list[int]) -> dict:
    result = json.loads((run / "result.json").read_text())
    free = free_parameters_named(result["settings"]["free"])
    params = params_for([result["values"][p.name] for p in free], free=free)
    out = {"run": str(run), "n": n, "params_hash": params.hash,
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
    lines = [f"# Held-out check of `{out['run']}`", "",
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
    args = parser.parse_args(argv)
    out = check(args.run, args.n, args.seeds)
    (args.run / "check.json").write_text(json.dumps(out, indent=2) + "\n")
    (args.run / "check.md").write_text(markdown(out))
    print(markdown(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
