"""Whole-stack speed of one checkout through public APIs only, so two checkouts (before and after a
change) can be run alternately on the same machine and compared as ratios.

Prints one JSON line: single-trial median (ms, one core), a 400-trial batch (s, all cores),
BrakeCrash-v0 steps/s (single env and native vector env with 64 sub-envs) and BrakePosture-v0
episodes/s (vector env, 64).

    PYTHONPATH=/path/to/other/checkout python benchmarks/bench_side_by_side.py
"""

from __future__ import annotations

import json
import statistics
import time

import gymnasium as gym
import numpy as np

import brake_env


def _steps_per_second(env_id: str, num_envs: int, duration: float) -> float:
    rng = np.random.default_rng(0)
    if num_envs == 1:
        env = gym.make(env_id).unwrapped
        env.reset(seed=0)
        env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < duration:
            _, _, term, _, _ = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            steps += 1
            if term:
                env.reset()
        return steps / (time.perf_counter() - t0)
    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    venv.step(rng.uniform(-1, 1, (num_envs, 6)).astype(np.float32))
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < duration:
        venv.step(rng.uniform(-1, 1, (num_envs, 6)).astype(np.float32))
        steps += num_envs
    return steps / (time.perf_counter() - t0)


def main() -> None:
    u = np.array([0.2, 0.1, 0.1, 0.6, 0.3, 0.3])
    brake_env.simulate_trial(u)
    times = []
    for _ in range(15):
        t0 = time.perf_counter()
        brake_env.simulate_trial(u)
        times.append((time.perf_counter() - t0) * 1e3)
    stim = np.random.default_rng(0).uniform(0, 1, (400, 6))
    brake_env.simulate_trials(stim[:4])
    t0 = time.perf_counter()
    brake_env.simulate_trials(stim)
    batch = time.perf_counter() - t0
    out = {"trial_ms": statistics.median(times), "batch400_s": batch,
           "crash_single_sps": _steps_per_second("BrakeCrash-v0", 1, 3.0),
           "crash_vec64_sps": _steps_per_second("BrakeCrash-v0", 64, 4.0),
           "posture_vec64_eps": _steps_per_second("BrakePosture-v0", 64, 4.0)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
