"""Environment benchmarks with ``gymnasium.utils.performance`` (issue 4 performance targets).

Reports env steps per second of single BrakeCrash-v0 / BrakePosture-v0 environments
(``benchmark_step``) and of the native vector environments at N = 1, 8, 64, 256
(``benchmark_vector_step``: counts only real steps, not NEXT_STEP autoresets; random actions).
For BrakePosture-v0 a step is a whole episode (braking trial + crash).  Also reports the
integrator work per BrakeCrash-v0 step before and during the crash.

Targets: >= 5,000 BrakeCrash-v0 steps/s with the vector env on 2 cores, >= 20 BrakePosture-v0
episodes/s.

Run: ``python benchmarks/bench_envs.py [--duration 5] [--sizes 1 8 64 256] [--json OUT]``
"""

from __future__ import annotations

import argparse
import json
import os
import time

import gymnasium as gym
import numpy as np
from gymnasium.utils.performance import benchmark_init, benchmark_step, benchmark_vector_step

import brake_env.envs  # noqa: F401  (registers the environments)


def crash_step_costs(episodes: int = 5) -> dict[str, float]:
    """Mean wall time (us) and derivative evaluations per BrakeCrash-v0 step, by phase."""
    env = gym.make("BrakeCrash-v0").unwrapped
    env.reset(seed=0)
    env.step(env.action_space.sample())
    cost = {0: [], 1: []}
    evals = {0: [], 1: []}
    for ep in range(episodes):
        env.reset(seed=ep)
        env.action_space.seed(ep)
        while True:
            e0 = env.core.rows.evaluations[0]
            t0 = time.perf_counter()
            _, _, term, _, _ = env.step(env.action_space.sample())
            dt = time.perf_counter() - t0
            if term:
                break
            phase = int(env.core.rows.impacted[0])
            cost[phase].append(dt * 1e6)
            evals[phase].append(env.core.rows.evaluations[0] - e0)
    return {"pre_impact_us": float(np.mean(cost[0])), "crash_us": float(np.mean(cost[1])),
            "pre_impact_evals": float(np.mean(evals[0])), "crash_evals": float(np.mean(evals[1])),
            "pre_impact_steps_per_episode": len(cost[0]) / episodes,
            "crash_steps_per_episode": len(cost[1]) / episodes}


def vector_steps_constant_action(n: int, duration: float) -> float:
    """Like ``benchmark_vector_step`` but with a smooth policy: every sub-env brakes with the
    same constant stimulation (the integrator needs fewer steps than under random actions,
    which switch all six stimulations every 10 ms)."""
    venv = gym.make_vec("BrakeCrash-v0", num_envs=n, vectorization_mode="vector_entry_point")
    action = np.tile((2.0 * np.array([0.1, 0.1, 0.1, 0.3, 0.2, 0.2]) - 1.0).astype(np.float32),
                     (n, 1))
    venv.reset(seed=0)
    venv.step(action)
    steps = 0
    previous = np.zeros(n, dtype=bool)
    start = time.time()
    while time.time() - start < duration:
        _, _, term, trunc, _ = venv.step(action)
        steps += n - int(np.count_nonzero(previous))
        previous = term | trunc
    rate = steps / (time.time() - start)
    venv.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 8, 64, 256])
    parser.add_argument("--json", type=str, default=None)
    args = parser.parse_args()
    out: dict[str, object] = {"cpu_count": os.cpu_count()}
    load = os.getloadavg()[0]
    out["load_average_1min_before"] = load
    print(f"cores: {os.cpu_count()}, 1-min load average before the run: {load:.2f}")

    for env_id, unit in (("BrakeCrash-v0", "steps/s"), ("BrakePosture-v0", "episodes/s")):
        env = gym.make(env_id)
        env.reset(seed=0)
        env.step(env.action_space.sample())       # compile / warm the caches
        env.action_space.seed(0)
        rate = benchmark_step(env, target_duration=args.duration, seed=0)
        out[f"{env_id} single"] = rate
        print(f"{env_id:16s} single env        {rate:9.1f} {unit}")
        init = benchmark_init(lambda env_id=env_id: gym.make(env_id), target_duration=1, seed=0)
        out[f"{env_id} init+reset per s"] = init
        for n in args.sizes:
            venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
            rate = benchmark_vector_step(venv, target_duration=args.duration, seed=0)
            venv.close()
            out[f"{env_id} vector N={n}"] = rate
            print(f"{env_id:16s} vector env N={n:<4d} {rate:9.1f} {unit}")
    for n in args.sizes[-1:]:
        rate = vector_steps_constant_action(n, args.duration)
        out[f"BrakeCrash-v0 vector N={n} constant braking action"] = rate
        print(f"BrakeCrash-v0    vector env N={n:<4d} {rate:9.1f} steps/s (constant braking "
              "action instead of random actions)")
    costs = crash_step_costs()
    out["crash_step_costs"] = costs
    print("BrakeCrash-v0 step cost, single env: "
          f"pre-impact {costs['pre_impact_us']:.0f} us ({costs['pre_impact_evals']:.1f} "
          f"derivative evaluations), crash {costs['crash_us']:.0f} us "
          f"({costs['crash_evals']:.1f} evaluations); per episode "
          f"{costs['pre_impact_steps_per_episode']:.0f} + "
          f"{costs['crash_steps_per_episode']:.0f} steps")
    out["load_average_1min_after"] = os.getloadavg()[0]
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
