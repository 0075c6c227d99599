"""Integrator settings: accuracy against a tight reference and cost, side by side.

For each setting (method, tolerance scale, largest steps before impact and in the crash), runs
the same random trials (``crash="always"``, so rejected postures count too) and BrakeCrash-v0
episodes with random actions, and prints the wall time, the derivative evaluations per
environment step and the 99th percentile over trials of the relative error of every pre-impact
variable and crash peak against a ROS34PW2 solution at 1 % of the tolerances and steps of at
most 1 ms before impact and 0.1 ms in the crash.  Relative errors use a floor per quantity
(50 N, 5 mm, 1 deg) so that values near zero do not dominate.  This is the evidence behind
``IntegratorParams``' defaults.

Run: ``python benchmarks/bench_accuracy.py [--trials 300] [--episodes 4] [--json OUT]``
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd

import brake_env  # noqa: F401  (registers the environments)
from brake_env.params import IntegratorParams, ModelParams
from brake_env.simulator.trial import simulate_trials

FLOOR = {"pedal_force": 50.0, "heel_distance": 0.005, "hip_angle": 1.0, "knee_angle": 1.0,
         "ankle_angle": 1.0, "hat_com_height": 0.005, "F_RF": 50.0, "F_AT": 50.0, "F_CF": 50.0,
         "F_AJ": 50.0, "torso_pitch": 1.0, "hip_excursion": 0.005, "lap_belt_force": 50.0,
         "shoulder_belt_force": 50.0}
"""Compared quantities and the floor (N, m or deg) of each relative error's denominator."""
PRE_IMPACT = ("pedal_force", "heel_distance", "hip_angle", "knee_angle", "ankle_angle",
              "hat_com_height")

SETTINGS: dict[str, dict[str, Any]] = {
    "ros2, steps 2 / 0.2 ms (0.1 default)": {"method": "ros2", "max_step": 2e-3,
                                             "max_step_crash": 2e-4},
    "ros34pw2, steps 2 / 0.2 ms": {"method": "ros34pw2", "max_step": 2e-3,
                                   "max_step_crash": 2e-4},
    "ros34pw2, steps 5 / 0.5 ms": {"method": "ros34pw2", "max_step": 5e-3,
                                   "max_step_crash": 5e-4},
    "ros34pw2, steps 5 / 1 ms (default)": {"method": "ros34pw2", "max_step": 5e-3,
                                           "max_step_crash": 1e-3},
    "ros34pw2, steps 10 / 1 ms": {"method": "ros34pw2", "max_step": 1e-2,
                                  "max_step_crash": 1e-3},
    "ros34pw2, steps 5 / 1 ms, tolerances / 2": {"method": "ros34pw2", "max_step": 5e-3,
                                                 "max_step_crash": 1e-3, "scale": 0.5},
    # Before impact the error control alone, with tolerances tight enough for the same
    # accuracy: is a step limit the cheaper way to it?
    "ros34pw2, steps 50 / 1 ms, tolerances / 3": {"method": "ros34pw2", "max_step": 5e-2,
                                                  "max_step_crash": 1e-3, "scale": 1 / 3},
    "ros34pw2, steps 50 / 1 ms, tolerances / 10": {"method": "ros34pw2", "max_step": 5e-2,
                                                   "max_step_crash": 1e-3, "scale": 0.1},
}


def integrator_params(method: str, max_step: float, max_step_crash: float,
                      scale: float = 1.0) -> ModelParams:
    """The default model with these integrator settings (tolerances times ``scale``)."""
    d = IntegratorParams()
    return ModelParams().replace(integrator={
        "method": method, "max_step": max_step, "max_step_crash": max_step_crash,
        "rtol": d.rtol * scale, "atol_position": d.atol_position * scale,
        "atol_velocity": d.atol_velocity * scale,
        "atol_muscle_length": d.atol_muscle_length * scale,
        "atol_activation": d.atol_activation * scale})


def run_trials(params: ModelParams, stimulations: np.ndarray) -> tuple[pd.DataFrame, float]:
    start = time.perf_counter()
    table = simulate_trials(stimulations, params=params, crash="always")
    return table, time.perf_counter() - start


def run_episodes(params: ModelParams, episodes: int) -> tuple[np.ndarray, float, float]:
    """Returns of random-action BrakeCrash-v0 episodes, evaluations per step, wall time (s)."""
    env = gym.make("BrakeCrash-v0", params=params).unwrapped
    returns, evaluations, steps = [], 0, 0
    start = time.perf_counter()
    for episode in range(episodes):
        rng = np.random.default_rng(100 + episode)
        env.reset(seed=episode)
        total = 0.0
        while True:
            _, reward, terminated, truncated, _ = env.step(
                rng.uniform(-1.0, 1.0, 6).astype(np.float32))
            total += reward
            steps += 1
            if terminated or truncated:
                break
        returns.append(total)
        evaluations += int(env.core.rows.evaluations[0])
    env.close()
    return np.array(returns), evaluations / steps, time.perf_counter() - start


def p99_errors(table: pd.DataFrame, reference: pd.DataFrame) -> dict[str, float]:
    """99th percentile over the trials stable in both of |x - x_ref| / max(|x_ref|, floor)."""
    both = ~table.unstable & ~reference.unstable
    out = {}
    for name, floor in FLOOR.items():
        x = table.loc[both, name].to_numpy(float)
        y = reference.loc[both, name].to_numpy(float)
        finite = np.isfinite(x) & np.isfinite(y)
        error = np.abs(x[finite] - y[finite]) / np.maximum(np.abs(y[finite]), floor)
        out[name] = float(np.percentile(error, 99))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=300)
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    stimulations = np.random.default_rng(11).uniform(0.0, 1.0, (args.trials, 6))
    reference_params = integrator_params("ros34pw2", 1e-3, 1e-4, scale=0.01)
    reference, reference_time = run_trials(reference_params, stimulations)
    reference_returns, _, _ = run_episodes(reference_params, args.episodes)
    print(f"reference: {reference_time:.1f} s for {args.trials} trials")
    results = {}
    for name, setting in SETTINGS.items():
        params = integrator_params(**setting)
        table, wall = run_trials(params, stimulations)
        returns, per_step, env_wall = run_episodes(params, args.episodes)
        errors = p99_errors(table, reference)
        worst = max(errors, key=errors.get)
        return_error = float(np.max(np.abs(returns - reference_returns)
                                    / np.abs(reference_returns)))
        results[name] = {"trials_s": wall, "env_evaluations_per_step": per_step,
                         "env_s": env_wall, "p99_relative_error": errors,
                         "episode_return_max_relative_error": return_error}
        pre = max(errors[k] for k in PRE_IMPACT)
        peaks = max(v for k, v in errors.items() if k not in PRE_IMPACT)
        print(f"{name:42s} trials {wall:5.2f} s | env {per_step:5.1f} evaluations/step | p99 "
              f"error: pre-impact {100 * pre:.2f} %, peaks {100 * peaks:.2f} % (worst {worst}) "
              f"| returns {100 * return_error:.2f} %", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"trials": args.trials, "episodes": args.episodes,
                       "reference_s": reference_time, "results": results}, f, indent=2)


if __name__ == "__main__":
    main()
