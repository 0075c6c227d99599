"""The publication's Fig. 1: the driver braking at 400 N with least effort, in the cabin.

Computes the least-effort stimulation that brakes at 400 N (SPEC section 10;
:func:`agents.least_effort.least_effort_stimulation`) for the current default ``ModelParams()``,
re-simulates its braking trial with a record, and writes next to this script::

    fig1.json            stimulation, BF, sum of squares, posture, parameter hash, optimiser
                         report, run time, versions
    fig1_timeseries.csv  the braking trial (2.0-3.0 s, every 10 ms): pedal and Achilles
                         force, heel distance, right-leg angles, muscle forces
    fig1.png             the driver in the cabin at impact (and relaxed, at 2.0 s), the
                         stimulation, and the pedal force over the ramp and hold
    fig1.md              the posture beside Table 2 of the publication

Rerun after any change of the defaults; everything is regenerated (about 15 s on one core)::

    python experiments/fig1/run_fig1.py [--out DIR] [--target 400] [--workers 1]

The script puts its own checkout first on ``sys.path``, so ``brake_env`` and ``agents`` are this
repository's, whatever is installed; ``fig1.json`` records which ``brake_env`` was used.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import matplotlib  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import brake_env  # noqa: E402
from agents.calibration import ACHILLES_RANGE, TABLE2  # noqa: E402
from agents.least_effort import least_effort_stimulation  # noqa: E402
from brake_env import MUSCLE_NAMES, ModelParams, seated_state, simulate_trial  # noqa: E402
from brake_env.model.body import N_COORDS, segment_points  # noqa: E402
from brake_env.plotting import draw_belts, draw_cabin, draw_posture  # noqa: E402
from brake_env.simulator.derivative import DIAG_NAMES  # noqa: E402

TABLE2_ORDER = ("pedal_force", "hip_angle", "knee_angle", "ankle_angle", "heel_distance")
UNITS = {"pedal_force": "N", "heel_distance": "m", "hip_angle": "deg", "knee_angle": "deg",
         "ankle_angle": "deg", "hat_com_height": "m", "achilles_force": "N"}
RIGHT_LEG = {"hip": 3, "knee": 4, "ankle": 5}
"""Indices of the right-leg joint coordinates in q (brake_env.params.COORDINATE_NAMES)."""
CSV_EVERY = 0.01
"""Sample interval (s) of the time-series CSV."""


def git_state() -> dict:
    def run(*args: str) -> str:
        return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()

    try:
        return {"commit": run("rev-parse", "HEAD"),
                "brake_env_modified": bool(run("status", "--porcelain", "--", "brake_env"))}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "brake_env_modified": None}


def hold_summary(record, target: float) -> dict:
    """How steady the braking is at impact: BF over the hold and its rate over the last 0.1 s."""
    t = np.asarray(record.time)
    bf = np.asarray(record["pedal_force"])
    hold = t >= t[-1] - 0.5 + 1e-9
    k = int(np.argmin(np.abs(t - (t[-1] - 0.1))))
    return {"pedal_force_min_over_hold": float(bf[hold].min()),
            "pedal_force_max_over_hold": float(bf[hold].max()),
            "pedal_force_rate_last_100ms": float((bf[-1] - bf[k]) / (t[-1] - t[k])),
            "pedal_force_at_2_9s": float(bf[k]),
            "achilles_force_max_over_trial": float(np.max(record["F_AT"])),
            "target": target}


def write_timeseries(path: Path, record) -> None:
    t = np.asarray(record.time)
    keep = [0]
    for i in range(1, len(t)):
        if t[i] - t[keep[-1]] >= CSV_EVERY - 1e-9 or i == len(t) - 1:
            keep.append(i)
    cols = {"time_s": t[keep],
            "pedal_force_N": np.asarray(record["pedal_force"])[keep],
            "achilles_force_N": np.asarray(record["F_AT"])[keep],
            "heel_distance_m": np.asarray(record["heel_distance"])[keep],
            "hat_com_height_m": np.asarray(record["hat_com_height"])[keep]}
    for joint, j in RIGHT_LEG.items():
        cols[f"{joint}_angle_deg"] = np.degrees(np.asarray(record.state)[keep, j])
    for m in MUSCLE_NAMES:
        cols[f"force_{m}_N"] = np.asarray(record[f"force_{m}"])[keep]
    names = list(cols)
    lines = [",".join(names)]
    for r in range(len(keep)):
        lines.append(",".join(f"{cols[n][r]:.6g}" for n in names))
    path.write_text("\n".join(lines) + "\n")


def draw_figure(path: Path, params: ModelParams, result, trial, seated_q: np.ndarray) -> None:
    record = trial.record
    q = np.asarray(trial.impact_state)[:N_COORDS]
    fig = Figure(figsize=(12.5, 6.2), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.35, 1.0))
    ax = fig.add_subplot(grid[:, 0])
    ax_u = fig.add_subplot(grid[0, 1])
    ax_f = fig.add_subplot(grid[1, 1])

    draw_cabin(ax, params)
    draw_posture(ax, seated_q, params, label="relaxed, seated (t = 2.0 s)", color="0.6",
                 linestyle="--", lw=1.6)
    draw_posture(ax, q, params, label=f"braking, BF {result.pedal_force:.0f} N (t = 3.0 s)")
    draw_belts(ax, q, params, label="belts")
    # Toepan force on the right foot, drawn at the toe (0.1 m per 400 N).
    diag = np.asarray(record.diagnostics)[-1]
    fx, fy = diag[DIAG_NAMES.index("pedal_force_x")], diag[DIAG_NAMES.index("pedal_force_y")]
    toe = segment_points(q, params)["toe_r"]
    ax.annotate("", xy=(toe[0] + fx * 0.1 / 400.0, toe[1] + fy * 0.1 / 400.0), xytext=toe,
                arrowprops={"arrowstyle": "-|>", "color": "tab:red", "lw": 2})
    ax.plot([], [], color="tab:red", lw=2, label="toepan force on the right foot")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x, forward (m)")
    ax.set_ylabel("y, up (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    p = result.posture
    verdict = ("accepted" if p["accepted"] else
               "rejected: " + ", ".join(p["rejection_reasons"]))
    ax.set_title(f"hip {p['hip_angle']:.0f}, knee {p['knee_angle']:.0f}, ankle "
                 f"{p['ankle_angle']:.0f} deg; heel distance {p['heel_distance']:.4f} m; "
                 f"{verdict}", fontsize=9)

    u = np.array(result.stimulation)
    ax_u.bar(range(len(u)), u, color="tab:blue")
    floor = params.muscles.min_stimulation
    ax_u.axhline(floor, color="0.4", ls=":", lw=1, label=f"floor {floor:g}")
    for i, v in enumerate(u):
        ax_u.text(i, v, f"{v:.3f}", ha="center", va="bottom", fontsize=8)
    ax_u.set_xticks(range(len(u)), [m.replace("_", "\n") for m in MUSCLE_NAMES], fontsize=8)
    ax_u.set_ylabel("stimulation")
    ax_u.set_ylim(0, max(0.05, 1.2 * float(u.max())))
    ax_u.set_title(f"least-effort stimulation, sum of squares {result.sum_of_squares:.4f}",
                   fontsize=9)
    ax_u.legend(loc="upper left", fontsize=8)

    t = np.asarray(record.time)
    ax_f.plot(t, record["pedal_force"], color="tab:blue", label="pedal force BF")
    ax_f.plot(t, record["F_AT"], color="tab:green", label="Achilles tendon force")
    ax_f.axhline(result.target_pedal_force, color="tab:red", ls="--", lw=1,
                 label=f"target {result.target_pedal_force:g} N")
    ax_f.axvspan(t[-1] - 0.5, t[-1], color="0.9", zorder=0, label="hold")
    ax_f.set_xlabel("time (s): ramp 2.0-2.5 s, hold 2.5-3.0 s")
    ax_f.set_ylabel("force (N)")
    ax_f.grid(True, alpha=0.3)
    ax_f.legend(loc="best", fontsize=8)
    fig.suptitle("Fig. 1: braking before the crash with least effort (sum of squared "
                 f"stimulations) at {result.target_pedal_force:g} N; parameters "
                 f"{result.params_hash}", fontsize=10)
    fig.savefig(path, dpi=100)


def write_markdown(path: Path, out: dict) -> None:
    p = out["posture"]
    lines = ["# Fig. 1: the driver braking at 400 N with least effort", "",
             f"Generated by `experiments/fig1/run_fig1.py` for the default `ModelParams()` "
             f"(hash `{out['params_hash']}`, commit `{out['git']['commit']}`"
             f"{', brake_env modified' if out['git']['brake_env_modified'] else ''}) in "
             f"{out['run_time_s']:.1f} s.", "",
             "Least-effort stimulation: minimise the sum of squared stimulations subject to a "
             f"pre-impact pedal force of {out['target_pedal_force']:g} N "
             "(`agents/least_effort.py`).", "",
             "| muscle | stimulation |", "| --- | --- |"]
    for m, v in out["stimulation"].items():
        lines.append(f"| {m} | {v:.4f} |")
    lines += ["", f"Sum of squares {out['sum_of_squares']:.5f}; pedal force "
              f"{out['pedal_force']:.2f} N.", "",
              "## Posture at impact beside Table 2 of the publication", "",
              "Table 2 is the mean (SD) over all accepted random-stimulation trials, not the "
              "Fig. 1 driver, so this compares one braking posture with the spread of the "
              "published ones.", "",
              "| variable | this model (least effort, 400 N) | Table 2 mean (SD) | offset (SDs) |",
              "| --- | --- | --- | --- |"]
    for name in TABLE2_ORDER:
        mean, sd = TABLE2[name]
        fmt = ".4f" if UNITS[name] == "m" else ".1f"
        lines.append(f"| {name} ({UNITS[name]}) | {p[name]:{fmt}} | {mean:g} ({sd:g}) | "
                     f"{(p[name] - mean) / sd:+.2f} |")
    lines += [f"| hat_com_height (m) | {p['hat_com_height']:.3f} | (not published; < 0.60 to "
              "be accepted) | |",
              f"| achilles_force (N) | {p['achilles_force']:.0f} | "
              f"{ACHILLES_RANGE[0]:.0f}-{ACHILLES_RANGE[1]:.0f} over all braking trials | |",
              "", "## Notes (computed)", ""]
    notes = []
    if p["accepted"]:
        notes.append("The braking posture is accepted by the SPEC section 7 criteria.")
    else:
        notes.append("The braking posture is **rejected** by the SPEC section 7 criteria ("
                     + ", ".join(p["rejection_reasons"]) + ").")
    if p["achilles_force"] < ACHILLES_RANGE[0]:
        notes.append(f"The braking Achilles tendon force ({p['achilles_force']:.0f} N) is below "
                     f"the publication's lowest braking value ({ACHILLES_RANGE[0]:.0f} N).")
    h = out["hold"]
    rates = out["joint_rates_at_impact_deg_s"]
    notes.append(f"Steadiness at impact: BF {h['pedal_force_at_2_9s']:.1f} N at 2.9 s and "
                 f"{out['pedal_force']:.1f} N at 3.0 s ({h['pedal_force_rate_last_100ms']:+.0f} "
                 f"N/s); right-leg joint rates hip {rates['hip']:+.1f}, knee "
                 f"{rates['knee']:+.1f}, ankle {rates['ankle']:+.1f} deg/s.")
    r = out["report"]
    notes.append(f"Optimiser: {r['method']}, {len(r['starts'])} runs from "
                 f"{len(r['starts']) + r['skipped_directions']} directions "
                 f"({r['skipped_directions']} cannot reach the target), "
                 f"{r['simulations']} braking trials, KKT residual {r['kkt_residual']:.3f}, "
                 f"Lagrange multiplier {r['lagrange_multiplier']:.3g} per N.")
    lines += [f"- {n}" for n in notes]
    lines += ["", "Files: `fig1.json` (everything above and the optimiser's report), "
              "`fig1_timeseries.csv` (the braking trial), `fig1.png` (the figure).", ""]
    path.write_text("\n".join(lines))


def finite_or_none(v):
    """JSON without NaN: non-finite floats become null (e.g. the exact sum of squares of a
    discarded optimiser run)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: finite_or_none(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [finite_or_none(x) for x in v]
    return v


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=HERE, help="output directory (default: here)")
    ap.add_argument("--target", type=float, default=400.0, help="pedal force (N)")
    ap.add_argument("--workers", type=int, default=1, help="threads per batch of trials")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    ap.add_argument("--n-random", type=int, default=4, help="random starts")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)

    params = ModelParams()
    result = least_effort_stimulation(args.target, params=params, n_random=args.n_random,
                                      seed=args.seed, workers=args.workers)
    trial = simulate_trial(result.stimulation, params=params, crash="none", record=True)
    if trial.pre_impact["pedal_force"] != result.pedal_force:
        print(f"warning: the recorded trial brakes at {trial.pre_impact['pedal_force']!r} N, "
              f"the optimiser's at {result.pedal_force!r} N", file=sys.stderr)
    seated_q = np.asarray(seated_state(params))[:N_COORDS]
    rates = {j: math.degrees(float(trial.impact_state[N_COORDS + k]))
             for j, k in RIGHT_LEG.items()}

    write_timeseries(args.out / "fig1_timeseries.csv", trial.record)
    draw_figure(args.out / "fig1.png", params, result, trial, seated_q)

    out = result.to_json_dict()
    out["table2"] = {k: {"mean": TABLE2[k][0], "sd": TABLE2[k][1]} for k in TABLE2_ORDER}
    out["offset_in_table2_sd"] = {k: (result.posture[k] - TABLE2[k][0]) / TABLE2[k][1]
                                  for k in TABLE2_ORDER}
    out["hold"] = hold_summary(trial.record, args.target)
    out["joint_rates_at_impact_deg_s"] = rates
    out["settings"] = {"target": args.target, "seed": args.seed, "n_random": args.n_random,
                       "workers": args.workers}
    out["git"] = git_state()
    out["versions"] = {"brake_env": brake_env.__version__, "brake_env_path":
                       str(Path(brake_env.__file__).resolve().parent), "python":
                       platform.python_version(), "numpy": np.__version__,
                       "scipy": scipy.__version__, "matplotlib": matplotlib.__version__}
    out["optimiser_wall_time_s"] = result.report.wall_time_s
    out["run_time_s"] = time.perf_counter() - t0
    write_markdown(args.out / "fig1.md", out)
    text = json.dumps(finite_or_none(out), indent=2, allow_nan=False)
    (args.out / "fig1.json").write_text(text + "\n")
    print(f"least-effort stimulation at {result.pedal_force:.2f} N: "
          + ", ".join(f"{m} {v:.4f}" for m, v in zip(MUSCLE_NAMES, result.stimulation,
                                                     strict=True))
          + f"; sum of squares {result.sum_of_squares:.5f}; run time {out['run_time_s']:.1f} s"
          f" -> {args.out}")
    return out


if __name__ == "__main__":
    main()
