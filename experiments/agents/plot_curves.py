"""Learning curves of the full runs: mean and spread (min-max) over seeds of the held-out
evaluation return, against env steps and against wall time, with the CMA-ES and random levels
drawn in; and the results table (mean and SD over seeds of the final evaluation).

    python experiments/agents/plot_curves.py experiments/agents/runs

expects ``RUNS/<algo>-<env>-seed<S>/eval.csv`` and ``run.json`` (as written by ``brake-env
train``; unfinished runs are skipped; ``<algo>-<env>-random-seed<S>`` are runs on randomised
contexts, shown as their own environment) and, optionally, ``RUNS/levels.json``
(``{"<env>": {"cmaes": R, "random": R}}``, e.g. the mean returns of ``brake-env evaluate
--baseline cmaes|random``) and each run's held-out evaluation ``eval/evaluation.json``.
Writes ``RUNS/curves.png``, ``RUNS/curves.csv`` (the curves on a common step grid) and
``RUNS/results.md``.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

RUN_NAME = re.compile(r"(?P<algo>ppo|sac)-(?P<env>Brake\w+-v\d)(?P<random>-random)?"
                      r"-seed(?P<seed>\d+)")
RANDOM_CONTEXT = " (randomised context)"
GRID_POINTS = 50


def _finished(run: Path) -> bool:
    """Whether the run's run.json says it reached its step count (a run still training, or
    killed, is left out of the curves and the table)."""
    try:
        return bool(json.loads((run / "run.json").read_text()).get("finished"))
    except (OSError, ValueError):
        return False


def load_curves(runs: Path) -> pd.DataFrame:
    """All eval.csv rows of the finished runs, with algo, env and seed columns."""
    frames = []
    for path in sorted(runs.glob("*/eval.csv")):
        match = RUN_NAME.fullmatch(path.parent.name)
        if match is None or not _finished(path.parent):
            continue
        frame = pd.read_csv(path)
        frame["algo"] = match["algo"]
        frame["env"] = match["env"] + (RANDOM_CONTEXT if match["random"] else "")
        frame["seed"] = int(match["seed"])
        frame["run"] = path.parent.name
        frames.append(frame)
    if not frames:
        raise SystemExit(f"no <algo>-<env>-seed<S>/eval.csv under {runs}")
    return pd.concat(frames, ignore_index=True)


def _held_out(run: Path) -> float:
    """Mean return of the run's final model on the held-out episodes of ``brake-env evaluate``
    (``eval/evaluation.json``), NaN when it has not been evaluated."""
    try:
        return float(json.loads((run / "eval" / "evaluation.json").read_text())["mean_return"])
    except (OSError, ValueError, KeyError):
        return float("nan")


def on_grid(curves: pd.DataFrame, x: str) -> pd.DataFrame:
    """Each (algo, env) group's seeds interpolated onto a common grid of ``x``; columns mean,
    low, high over the seeds."""
    rows = []
    for (algo, env), group in curves.groupby(["algo", "env"]):
        runs = [g.sort_values(x) for _, g in group.groupby("seed")]
        end = min(float(r[x].iloc[-1]) for r in runs)
        start = max(float(r[x].iloc[0]) for r in runs)
        grid = np.linspace(start, end, GRID_POINTS)
        values = np.array([np.interp(grid, r[x], r["mean_return"]) for r in runs])
        for k, g in enumerate(grid):
            rows.append({"algo": algo, "env": env, "x": x, "value": g,
                         "mean": values[:, k].mean(), "low": values[:, k].min(),
                         "high": values[:, k].max(), "seeds": len(runs)})
    return pd.DataFrame(rows)


def main(runs: Path) -> None:
    curves = load_curves(runs)
    levels_path = runs / "levels.json"
    levels = json.loads(levels_path.read_text()) if levels_path.exists() else {}
    grids = pd.concat([on_grid(curves, "timesteps"), on_grid(curves, "wall_time_s")])
    grids.to_csv(runs / "curves.csv", index=False)
    envs = sorted(curves["env"].unique())
    fig = Figure(figsize=(12.0, 4.2 * len(envs)), layout="constrained")
    axes = fig.subplots(len(envs), 2, squeeze=False)
    for i, env in enumerate(envs):
        for j, (x, label) in enumerate((("timesteps", "env steps"),
                                        ("wall_time_s", "wall time (s)"))):
            ax = axes[i, j]
            for k, algo in enumerate(sorted(curves["algo"].unique())):
                g = grids[(grids["env"] == env) & (grids["algo"] == algo) & (grids["x"] == x)]
                if g.empty:
                    continue
                ax.plot(g["value"], g["mean"], color=f"C{k}",
                        label=f"{algo} (mean of {int(g['seeds'].iloc[0])} seeds)")
                ax.fill_between(g["value"], g["low"], g["high"], color=f"C{k}", alpha=0.25)
            for name, style in (("cmaes", "--"), ("random", ":")):
                if name in levels.get(env, {}):
                    ax.axhline(levels[env][name], color="k", ls=style, label=name)
            ax.set_xlabel(label)
            ax.set_ylabel("held-out mean episode return")
            ax.set_title(env)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
    fig.savefig(runs / "curves.png", dpi=110)
    final = curves.sort_values("timesteps").groupby(["algo", "env", "seed"]).tail(1).copy()
    final["held_out"] = [_held_out(runs / run) for run in final["run"]]
    table = final.groupby(["env", "algo"]).agg(
        mean=("mean_return", "mean"), std=("mean_return", "std"), count=("mean_return", "count"),
        held_out_mean=("held_out", "mean"), held_out_std=("held_out", "std"))
    lines = ["| env | algo | last training evaluation, mean | SD over seeds | held-out return "
             "(50 episodes), mean | SD over seeds | seeds |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for (env, algo), row in table.iterrows():
        lines.append(f"| {env} | {algo} | {row['mean']:.3f} | {row['std']:.3f} | "
                     f"{row['held_out_mean']:.3f} | {row['held_out_std']:.3f} | "
                     f"{int(row['count'])} |")
    (runs / "results.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {runs / 'curves.png'}, {runs / 'curves.csv'}, {runs / 'results.md'}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "experiments/agents/runs"))
