"""Crash ablation: from the publication's model to the defaults, one deviation at a time.

The command-line front of :mod:`agents.crash_ablation` (issue 24): Hardin et al. (2004) as SPEC
gives it, then each step of its ``ABLATION_STEPS`` (restraints, seat, foot and pedal, the
cabin's calibration), whatever else differs, and the crash pulse, ending on ``ModelParams()``;
the same random stimulation sets at every step, braking and the crash of the accepted trials.
It reports; it tunes nothing and commits nothing.

    python experiments/calibration/crash_ablation.py [--n 2000] [--seed 1] [--out DIR]

Writes ``DIR/crash_ablation.csv`` (SI units: N, m, s, deg, fractions) and
``DIR/crash_ablation.md`` (default DIR: experiments/calibration/crash_ablation).
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from agents.crash_ablation import crash_ablation
from brake_env.model.pulse import half_sine_pulse
from brake_env.params import ModelParams
from brake_env.simulator.trial import pulse_key

COLUMNS = ("accepted (BF & HD)", "BF / hip / knee / ankle / HD", "F_RF / F_CF / F_AJ kN",
           "t peak RF / CF / AJ ms", "CF / AJ peak <= 60 ms", "dorsiflexion > 45 deg",
           "heel loaded", "seat force median / p95 / max kN", "seat pen. p99 mm",
           "foot pen. median / p99 mm", "pitch median / p95 deg", "H-point exc. p95 m",
           "shoulder belt median kN", "lever arm median (p10, p90) mm", "F_AT p2-p98 kN")
"""The markdown table's statistics columns (after the step number and label)."""


def _cells(r: dict[str, Any]) -> list[str]:
    """One row's statistics, compactly, in :data:`COLUMNS` order."""
    def pct(x: float) -> str:
        return f"{100 * x:.0f} %"

    def ms(t: float) -> str:
        return "-" if math.isnan(t) else f"{1000 * t:.0f}"     # NaN: the force never rose above 0

    return [
        f"{pct(r['accepted_fraction'])} ({pct(r['bf_hd_fraction'])})",
        f"{r['pedal_force_mean']:.0f} / {r['hip_angle_mean']:.0f} / {r['knee_angle_mean']:.0f}"
        f" / {r['ankle_angle_mean']:.0f} / {r['heel_distance_mean']:.3f}",
        " / ".join(f"{r[f'{p}_mean'] / 1000:.2f}" for p in ("F_RF", "F_CF", "F_AJ")),
        " / ".join(ms(r[f"t_{p}_median"]) for p in ("F_RF", "F_CF", "F_AJ")),
        f"{pct(r['F_CF_in_60ms'])} / {pct(r['F_AJ_in_60ms'])}",
        pct(r["dorsiflexion_over_45"]), pct(r["heel_loaded"]),
        f"{r['seat_force_median'] / 1000:.1f} / {r['seat_force_p95'] / 1000:.1f} / "
        f"{r['seat_force_max'] / 1000:.0f}",
        f"{1000 * r['seat_penetration_p99']:.0f}",
        f"{1000 * r['foot_penetration_median']:.0f} / {1000 * r['foot_penetration_p99']:.0f}",
        f"{r['torso_pitch_median']:.0f} / {r['torso_pitch_p95']:.0f}",
        f"{r['hip_excursion_p95']:.3f}", f"{r['shoulder_belt_median'] / 1000:.1f}",
        f"{1000 * r['pedal_lever_arm_median']:.0f} ({1000 * r['pedal_lever_arm_p10']:.0f}, "
        f"{1000 * r['pedal_lever_arm_p90']:.0f})",
        f"{r['achilles_force_p2'] / 1000:.2f}-{r['achilles_force_p98'] / 1000:.2f}",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("experiments/calibration/crash_ablation"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    table = crash_ablation(args.n, args.seed)
    elapsed = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "crash_ablation.csv", index=False)
    pulse = half_sine_pulse()
    lines = ["# Crash ablation: from the publication's model to the defaults", "",
             f"{args.n} random stimulation sets (seed {args.seed}), the same at every step; "
             f"target: `ModelParams()`, parameter hash {ModelParams().hash}, pulse "
             f"{pulse.name} ({pulse_key(pulse)}). Each step copies its fields from the target "
             "onto the previous step's record; \"=\": no change, the row above. Statistics over "
             "the accepted, crashed trials; the fractions of all trials; BF (N), hip, knee, "
             "ankle (deg) and HD (m) are Table 2's means; peak times are medians after impact "
             "over the crashes with that force; the lever arm is the pedal force's about the "
             "ankle (positive: dorsiflexing) and F_AT the braking Achilles force, both over the "
             f"accepted trials. Run time {elapsed:.0f} s; command "
             f"`{shlex.join(['python', *sys.argv])}`.", "",
             "| # | step | " + " | ".join(COLUMNS) + " |",
             "| ---: | --- |" + " ---: |" * len(COLUMNS)]
    rows = table.to_dict("records")
    for r in rows:
        cells = _cells(r) if r["simulated"] else ["="] * len(COLUMNS)
        lines.append(f"| {r['step']} | {r['label']} | " + " | ".join(cells) + " |")
    lines += ["", "Changes of each step (before -> after):", ""]
    lines += [f"{r['step']}. {r['label']}: {r['changes']}" for r in rows]
    (args.out / "crash_ablation.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
