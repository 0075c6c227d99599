"""experiments/agents/plot_curves.py on hand-made run folders: which runs it takes, how it
names randomised-context runs, and the numbers of its results table."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pandas as pd
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "agents" / "plot_curves.py"


def _plot_curves():
    spec = importlib.util.spec_from_file_location("plot_curves", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(runs: Path, name: str, returns: list[float], held_out: float | None,
         finished: bool = True) -> None:
    run = runs / name
    (run / "eval").mkdir(parents=True)
    pd.DataFrame({"timesteps": [100 * (k + 1) for k in range(len(returns))],
                  "wall_time_s": [10.0 * (k + 1) for k in range(len(returns))],
                  "mean_return": returns, "std_return": 0.0}).to_csv(run / "eval.csv",
                                                                     index=False)
    (run / "run.json").write_text(json.dumps({"finished": finished}))
    if held_out is not None:
        (run / "eval" / "evaluation.json").write_text(json.dumps({"mean_return": held_out}))


def test_results_table_by_hand(tmp_path):
    _run(tmp_path, "ppo-BrakePosture-v0-seed0", [-5.0, -3.0], -3.1)
    _run(tmp_path, "ppo-BrakePosture-v0-seed1", [-6.0, -4.0], -3.9)
    _run(tmp_path, "ppo-BrakePosture-v0-seed2", [-6.0, -1.0], None, finished=False)  # skipped
    _run(tmp_path, "sac-BrakePosture-v0-random-seed0", [-7.0, -2.5], -2.6)
    _run(tmp_path, "cmaes-BrakePosture-v0", [-1.0], -1.0)                    # not a run name
    _plot_curves().main(tmp_path)
    lines = (tmp_path / "results.md").read_text().splitlines()[2:]
    rows = {tuple(cells[:2]): cells[2:] for cells in
            ([c.strip() for c in line.strip("|").split("|")] for line in lines)}
    assert set(rows) == {("BrakePosture-v0", "ppo"),
                         ("BrakePosture-v0 (randomised context)", "sac")}
    mean, sd, held_mean, held_sd, seeds = rows[("BrakePosture-v0", "ppo")]
    assert (float(mean), float(held_mean), int(seeds)) == (-3.5, -3.5, 2)
    assert float(sd) == pytest.approx(0.707, abs=1e-3)       # SD of -3 and -4
    assert float(held_sd) == pytest.approx(0.566, abs=1e-3)  # SD of -3.1 and -3.9
    assert rows[("BrakePosture-v0 (randomised context)", "sac")][0] == "-2.500"
    assert (tmp_path / "curves.png").stat().st_size > 0
