"""Throughput of brake-env next to a peer: MuJoCo ``Walker2d-v5`` (issue 10, item 1).

Measures, in one run and with the same wall-clock duration per measurement:

* single-env steps/s of ``Walker2d-v5``, ``BrakeCrash-v0`` and ``BrakePosture-v0``
  (``gym.make``, default wrappers, auto-reset on ``terminated or truncated``; the reset time is
  included, as in a training loop);
* vector-env steps/s at N = 8 and 64: ``Walker2d-v5`` with ``gym.make_vec(...,
  vectorization_mode="sync")`` and ``"async"`` (one worker process per sub-env), brake-env with
  its native vector envs (``vectorization_mode="vector_entry_point"``).  Vector envs auto-reset
  themselves (NEXT_STEP mode); the reset steps are not counted, only real steps.

For BrakePosture-v0 a step is a whole episode (braking trial + crash), so its numbers are
episodes/s.  Actions are random (``action_space.sample()``, seeded with ``--seed``); every
environment takes one step before timing starts (numba compilation, caches, worker start-up).
The measurements are interleaved (Walker2d, brake-env, Walker2d, brake-env, ... for each
configuration, the whole sequence ``--repeats`` times) so that drift in machine load hits both
sides alike; the table shows medians and the min-max range over the repeats.

Targets (issue 10): BrakeCrash-v0 native vector env on 2 cores >= 1.5x Walker2d-v5 single-env
steps/s; single BrakeCrash-v0 env >= 0.75x Walker2d-v5 single env.

Needs the ``bench`` extra (``pip install -e .[bench]``, i.e. ``gymnasium[mujoco]``); without
MuJoCo the Walker2d-v5 rows are reported as unavailable and only brake-env is measured.

Run: ``python benchmarks/bench_peers.py [--duration 5] [--repeats 3] [--sizes 8 64]
[--no-async] [--seed 0] [--json OUT]``  (about 3 minutes with the defaults on 2 cores)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import brake_env.envs  # noqa: F401  (registers the environments)

WALKER = "Walker2d-v5"


def mujoco_status() -> str | None:
    """None if Walker2d-v5 can be created, else the reason why not."""
    try:
        import mujoco  # noqa: F401

        env = gym.make(WALKER)
        env.reset(seed=0)
        env.close()
    except Exception as exc:  # ImportError, DependencyNotInstalled, GL / build problems, ...
        return f"{type(exc).__name__}: {exc}"
    return None


def single_rate(env_id: str, duration: float, seed: int) -> float:
    """Steps/s of one ``gym.make`` env under random actions, auto-resetting."""
    env = gym.make(env_id)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    _, _, term, trunc, _ = env.step(env.action_space.sample())   # warm-up (numba compile)
    if term or trunc:
        env.reset()
    steps = 0
    start = time.perf_counter()
    while (elapsed := time.perf_counter() - start) < duration:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        steps += 1
        if term or trunc:
            env.reset()
    env.close()
    return steps / elapsed


def vector_rate(env_id: str, n: int, mode: str, duration: float, seed: int) -> float:
    """Real (non-reset) sub-env steps/s of a vector env under random actions."""
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode=mode)
    mode_ = venv.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
    next_step = mode_ == gym.vector.AutoresetMode.NEXT_STEP
    venv.reset(seed=seed)
    venv.action_space.seed(seed)
    _, _, term, trunc, _ = venv.step(venv.action_space.sample())   # warm-up
    previous = (term | trunc) if next_step else np.zeros(n, dtype=bool)
    steps = 0
    start = time.perf_counter()
    while (elapsed := time.perf_counter() - start) < duration:
        _, _, term, trunc, _ = venv.step(venv.action_space.sample())
        steps += n - int(np.count_nonzero(previous))
        if next_step:
            previous = term | trunc
    venv.close()
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=5.0, help="seconds per measurement")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 64])
    parser.add_argument("--no-async", action="store_true",
                        help="skip Walker2d-v5 with the async (multi-process) vector env")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=str, default=None)
    args = parser.parse_args()

    load = os.getloadavg()[0]
    print(f"cores: {os.cpu_count()}, 1-min load average before the run: {load:.2f}")
    versions = {"gymnasium": gym.__version__}
    problem = mujoco_status()
    if problem is None:
        import mujoco

        versions["mujoco"] = mujoco.__version__
    else:
        print(f"MuJoCo {WALKER} unavailable ({problem}); install the bench extra: "
              "pip install -e .[bench]   -- measuring brake-env only")
    print("versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()))

    d, s = args.duration, args.seed
    # (label, unit, callable); consecutive entries alternate Walker2d / brake-env
    plan: list[tuple[str, str, Callable[[], float]]] = []
    if problem is None:
        plan.append((f"{WALKER} single", "steps/s", lambda: single_rate(WALKER, d, s)))
    plan.append(("BrakeCrash-v0 single", "steps/s", lambda: single_rate("BrakeCrash-v0", d, s)))
    plan.append(("BrakePosture-v0 single", "episodes/s",
                 lambda: single_rate("BrakePosture-v0", d, s)))
    for n in args.sizes:
        modes = ["sync"] + ([] if args.no_async else ["async"])
        if problem is None:
            plan.append((f"{WALKER} sync N={n}", "steps/s",
                         lambda n=n: vector_rate(WALKER, n, "sync", d, s)))
        plan.append((f"BrakeCrash-v0 vector N={n}", "steps/s",
                     lambda n=n: vector_rate("BrakeCrash-v0", n, "vector_entry_point", d, s)))
        if problem is None and "async" in modes:
            plan.append((f"{WALKER} async N={n}", "steps/s",
                         lambda n=n: vector_rate(WALKER, n, "async", d, s)))
        plan.append((f"BrakePosture-v0 vector N={n}", "episodes/s",
                     lambda n=n: vector_rate("BrakePosture-v0", n, "vector_entry_point", d, s)))

    results: dict[str, list[float]] = {label: [] for label, _, _ in plan}
    failures: dict[str, str] = {}
    t_run = time.perf_counter()
    for r in range(args.repeats):
        for label, unit, fn in plan:
            if label in failures:
                continue
            try:
                rate = fn()
            except Exception as exc:   # e.g. async workers failing on a small machine
                failures[label] = f"{type(exc).__name__}: {exc}"
                print(f"  [{r + 1}/{args.repeats}] {label}: FAILED ({failures[label]})")
                continue
            results[label].append(rate)
            print(f"  [{r + 1}/{args.repeats}] {label:28s} {rate:10.1f} {unit}", flush=True)
    wall = time.perf_counter() - t_run

    medians = {k: statistics.median(v) for k, v in results.items() if v}
    print(f"\nmedians over {args.repeats} repeats of {d:g} s each (run took {wall:.0f} s):")
    print(f"{'measurement':30s} {'median':>10s} {'min':>10s} {'max':>10s}  unit     us/unit")
    for label, unit, _ in plan:
        v = results[label]
        if not v:
            print(f"{label:30s} {'failed':>10s}  {failures.get(label, '')}")
            continue
        m = medians[label]
        print(f"{label:30s} {m:10.1f} {min(v):10.1f} {max(v):10.1f}  {unit:10s}"
              f"{1e6 / m:8.0f}")

    ratios: dict[str, float] = {}
    base = medians.get(f"{WALKER} single")
    if base:
        print(f"\nratios to {WALKER} single-env steps/s ({base:.0f}):")
        targets = {"BrakeCrash-v0 single": 0.75}
        targets.update({f"BrakeCrash-v0 vector N={n}": 1.5 for n in args.sizes})
        for label, target in targets.items():
            if label in medians:
                ratio = medians[label] / base
                ratios[f"{label} / {WALKER} single"] = ratio
                verdict = "meets" if ratio >= target else "MISSES"
                print(f"  {label:28s} {ratio:6.2f}x  (target >= {target}x: {verdict})")
        for n in args.sizes:
            for mode in ("sync", "async"):
                peer = medians.get(f"{WALKER} {mode} N={n}")
                mine = medians.get(f"BrakeCrash-v0 vector N={n}")
                if peer and mine:
                    ratios[f"BrakeCrash-v0 vector N={n} / {WALKER} {mode} N={n}"] = mine / peer
                    print(f"  BrakeCrash-v0 vector N={n:<3d} / {WALKER} {mode} N={n:<3d} "
                          f"{mine / peer:6.2f}x  (for information)")

    out = {"cpu_count": os.cpu_count(), "load_average_1min_before": load,
           "load_average_1min_after": os.getloadavg()[0], "versions": versions,
           "duration_s": d, "repeats": args.repeats, "seed": s,
           "mujoco_unavailable": problem, "failures": failures,
           "units": {label: unit for label, unit, _ in plan},
           "samples": results, "medians": medians, "ratios": ratios}
    print(f"1-min load average after the run: {out['load_average_1min_after']:.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
