"""Fixed-seed rollouts of both environments (single and vector), canonicalised for exact
comparison: the record that a refactor must reproduce bit for bit.

``python tests/golden_rollouts.py`` rewrites ``tests/data/golden_rollouts.json.gz``; do that only
when a change is *meant* to alter the environments' numbers, and say so in the commit.
``tests/data/golden_rollouts_ros2.json.gz`` is never rewritten: the record of brake-env 0.1's
integrator, which ``method="ros2"`` must keep reproducing.
"""

from __future__ import annotations

import gzip
import json
import math
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import brake_env  # noqa: F401  (registers the environments)
from brake_env.params import ModelParams

GOLDEN_PATH = Path(__file__).parent / "data" / "golden_rollouts.json.gz"
ROS2_GOLDEN_PATH = Path(__file__).parent / "data" / "golden_rollouts_ros2.json.gz"
"""The same rollouts recorded with brake-env 0.1's ROS2 integrator (before ROS34PW2 became the
default), reproduced by :data:`ROS2_INTEGRATOR`."""
ROS2_INTEGRATOR = {"method": "ros2", "max_step": 2e-3, "max_step_crash": 2e-4}
ROS2_RECORD_PHYSICS: dict[str, dict[str, Any]] = {
    "cabin": {"seat_bight": (-0.799, 0.263), "seat_pan_angle_deg": 12.5,
              "seat_back_angle_deg": 25.7, "toepan_angle_deg": 45.0,
              "knee_bolster": ((0.052, 0.455), (-0.006, 0.647)),
              "steering_wheel": ((-0.435, 0.505), (-0.266, 0.867))},
    "contacts": {"back_points": ((-0.198, 0.08), (-0.208, 0.40)), "friction_velocity": 0.210},
    "muscles": {"ankle_reference_deg": 86.9},
    "belts": {"damping_onset_force": 0.0},
}
"""The physics defaults when that record was made, which the defaults have left since (the
calibrated cabin of round 4 with the seated fit, the belt damping's onset): the ROS2 record is
reproduced on its own physics."""


def canonical(value: Any) -> Any:
    """A JSON-able copy of ``value`` in which every float keeps its exact bits (repr round-trips;
    NaN and infinities become strings) and arrays, tuples and numpy scalars become lists and
    Python numbers."""
    if isinstance(value, dict):
        return {str(k): canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, np.ndarray):
        return {"dtype": str(value.dtype), "shape": list(value.shape),
                "data": [canonical(v) for v in value.ravel().tolist()]}
    if isinstance(value, list | tuple):
        return [canonical(v) for v in value]
    if isinstance(value, np.generic):
        return canonical(value.item())
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    raise TypeError(f"cannot canonicalise {type(value).__name__}")


def _single(env_id: str, seed: int, episodes: int, kwargs: dict[str, Any],
            options: dict[str, Any] | None = None) -> list[Any]:
    env = gym.make(env_id, **kwargs).unwrapped
    rng = np.random.default_rng(seed)
    out = []
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep, options=options)
        steps = [{"obs": obs, "info": info}]
        while True:
            action = rng.uniform(-1.0, 1.0, 6).astype(np.float32)
            obs, reward, term, trunc, info = env.step(action)
            steps.append({"obs": obs, "reward": reward, "terminated": term,
                          "truncated": trunc, "info": info})
            if term or trunc:
                break
        out.append(steps)
    env.close()
    return out


def _vector(env_id: str, num_envs: int, seed: int, n_steps: int, kwargs: dict[str, Any]
            ) -> list[Any]:
    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        num_threads=2, **kwargs)
    rng = np.random.default_rng(seed)
    obs, info = venv.reset(seed=seed)
    steps = [{"obs": obs, "info": info}]
    for _ in range(n_steps):
        actions = rng.uniform(-1.0, 1.0, (num_envs, 6)).astype(np.float32)
        obs, reward, term, trunc, info = venv.step(actions)
        steps.append({"obs": obs, "reward": reward, "terminated": term, "truncated": trunc,
                      "info": info})
    venv.close()
    return steps


def rollouts(integrator: dict[str, Any] | None = None,
             physics: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Every recorded rollout, canonicalised (``integrator``: overrides of the default
    ``params.integrator``; ``physics``: overrides of other parameter groups)."""
    overrides = {**(physics or {}), **({"integrator": integrator} if integrator else {})}
    extra = {"params": ModelParams().replace(**overrides)} if overrides else {}
    crash_fast = {"time_to_impact_range": (0.2, 0.4), **extra}
    return canonical({
        "posture_single": _single("BrakePosture-v0", 0, 3, extra),
        "posture_random_context": _single("BrakePosture-v0", 10, 2,
                                          {"randomize_context": True, **extra}),
        "posture_vector": _vector("BrakePosture-v0", 3, 20, 3, extra),
        "crash_single": _single("BrakeCrash-v0", 0, 2, crash_fast),
        "crash_random_context": _single("BrakeCrash-v0", 30, 1,
                                        {**crash_fast, "randomize_context": True,
                                         "neural_delay": 0.025}),
        "crash_vector": _vector("BrakeCrash-v0", 3, 40, 60, crash_fast),
    })


def main() -> int:
    GOLDEN_PATH.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(GOLDEN_PATH, "wt", encoding="utf-8") as f:
        json.dump(rollouts(), f, separators=(",", ":"))
    print(f"wrote {GOLDEN_PATH} ({GOLDEN_PATH.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
