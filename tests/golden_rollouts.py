"""Fixed-seed rollouts of both environments (single and vector), canonicalised for exact
comparison: the record that a refactor must reproduce, and that another machine must reproduce
within :data:`CROSS_MACHINE` (docs/reproducibility.md).  Each environment version has its own
record (:data:`GOLDEN_PATHS`), made with its ids (``BrakeCrash-v0``, ``BrakeCrash-v1``, ...).

``python tests/golden_rollouts.py [VERSION ...]`` rewrites the records of the versions named
(default: the current version, ``v1``, whose numbers follow the model's defaults) and the
record of the machine that wrote each (:data:`GOLDEN_MACHINE_PATHS`; on that machine and
software stack the rollouts must match bit for bit); do that only when a change is *meant* to
alter those environments' numbers, and say so in the commit.  A version other than the current
one must keep its numbers (Gymnasium's versioning convention): its record is rewritten only by
naming it, for a change of last bits within :data:`CROSS_MACHINE`.
``tests/data/golden_rollouts_ros2.json.gz`` is never rewritten: the record of brake-env 0.1's
integrator, which ``method="ros2"`` must keep reproducing on v0.
"""

from __future__ import annotations

import gzip
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import brake_env  # noqa: F401  (registers the environments)
from brake_env.machine import machine_record
from brake_env.presets import CURRENT_VERSION, VERSIONS

DATA = Path(__file__).parent / "data"
GOLDEN_PATHS = {"v0": DATA / "golden_rollouts.json.gz", "v1": DATA / "golden_rollouts_v1.json.gz"}
"""Environment version -> its record of :func:`rollouts`."""
GOLDEN_MACHINE_PATHS = {"v0": DATA / "golden_rollouts.machine.json",
                        "v1": DATA / "golden_rollouts_v1.machine.json"}
"""Environment version -> the :func:`brake_env.machine.machine_record` of the machine and
software stack that wrote its record (the versions' records may come from different machines)."""
ROS2_GOLDEN_PATH = DATA / "golden_rollouts_ros2.json.gz"
"""The v0 rollouts recorded with brake-env 0.1's ROS2 integrator (before ROS34PW2 became the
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
"""The physics defaults when that record was made, which v0's defaults have left since (the
calibrated cabin of round 4 with the seated fit, the belt damping's onset): the ROS2 record is
reproduced on its own physics, these values on top of v0's defaults."""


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


def rollouts(version: str = "v0", integrator: dict[str, Any] | None = None,
             physics: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Every recorded rollout of the ids of ``version``, canonicalised (``integrator``:
    overrides of the version's ``params.integrator``; ``physics``: overrides of other parameter
    groups; both on top of the version's defaults)."""
    overrides = {**(physics or {}), **({"integrator": integrator} if integrator else {})}
    extra = {"params": overrides} if overrides else {}
    crash_fast = {"time_to_impact_range": (0.2, 0.4), **extra}
    posture, crash = f"BrakePosture-{version}", f"BrakeCrash-{version}"
    return canonical({
        "posture_single": _single(posture, 0, 3, extra),
        "posture_random_context": _single(posture, 10, 2, {"randomize_context": True, **extra}),
        "posture_vector": _vector(posture, 3, 20, 3, extra),
        "crash_single": _single(crash, 0, 2, crash_fast),
        "crash_random_context": _single(crash, 30, 1,
                                        {**crash_fast, "randomize_context": True,
                                         "neural_delay": 0.025}),
        "crash_vector": _vector(crash, 3, 40, 60, crash_fast),
    })


@dataclass(frozen=True)
class Tolerance:
    """How far a recomputed rollout may lie from a record.

    Every float within ``relative`` times its quantity's scale: the largest magnitude that
    quantity (an info entry, the reward, an observation vector: the path with every list index
    dropped) takes anywhere in the record, because round-off reaches a quantity in proportion to
    its typical size, not to its value at one instant (a belt force of 1e-12 N at first touch
    carries the noise of the kilonewtons it reaches later).  float32 values (observations) may
    differ by one float32 rounding more; peak times (``t_*`` entries, s) by ``peak_time``.
    Integers, booleans, strings, keys, lengths and dtypes must be equal."""

    relative: float
    peak_time: float


CROSS_MACHINE = Tolerance(relative=1e-6, peak_time=1e-3)
"""The tolerance that the recorded rollouts hold on any machine: measured, they lie within
2.2e-8 of their quantities' scales on glibc's other math path and 2.4e-8 on an AVX-512 machine
(with the code before the CPU-independent setup), peak times within 4e-9 s; so 1e-6 leaves a
margin of 40, and peak times are held to one crash step (1 ms).  docs/reproducibility.md."""
ROS2_RECORD = Tolerance(relative=1e-4, peak_time=1e-3)
"""The tolerance of the ROS2 record (another machine, brake-env 0.1): its first BrakePosture-v0
episode crashes near a step-size decision, so the crash's step grid shifts by 3.5e-9 s on a
machine with FMA and the peaks sampled on it move by up to 4.2e-6 of their scales (1.3e-13 on
glibc's other math path): 1e-4 leaves a margin of 24."""


def _quantity(path: str) -> str:
    return re.sub(r"\[\d+\]", "[]", path)


def quantity_scales(record: Any, path: str = "", scales: dict[str, float] | None = None
                    ) -> dict[str, float]:
    """Largest magnitude of every float quantity of ``record`` (path without list indices)."""
    scales = {} if scales is None else scales
    if isinstance(record, dict):
        for key, value in record.items():
            quantity_scales(value, f"{path}.{key}", scales)
    elif isinstance(record, list):
        for value in record:
            quantity_scales(value, f"{path}[]", scales)
    elif isinstance(record, float):
        scales[path] = max(scales.get(path, 0.0), abs(record))
    return scales


def differences(now: Any, recorded: Any, tolerance: Tolerance) -> list[str]:
    """Every place where canonical rollouts ``now`` lie outside ``tolerance`` of ``recorded``,
    as ``"path: now != recorded (...)"`` lines; empty when they agree."""
    found: list[str] = []
    _compare(now, recorded, tolerance, quantity_scales(recorded), "", False, False, found)
    return found


def _compare(now: Any, recorded: Any, tolerance: Tolerance, scales: dict[str, float],
             path: str, float32: bool, peak_time: bool, found: list[str]) -> None:
    if type(now) is not type(recorded):
        found.append(f"{path}: {type(now).__name__} {now!r:.80} != "
                     f"{type(recorded).__name__} {recorded!r:.80}")
    elif isinstance(now, dict):
        if now.keys() != recorded.keys():
            found.append(f"{path}: keys differ: {sorted(set(now) ^ set(recorded))}")
            return
        single = float32 or now.get("dtype") == "float32"
        for key in now:
            # A vector env's peak time is an array record ({"dtype", "shape", "data"}): its
            # data keep the peak-time tolerance of the key above them.
            _compare(now[key], recorded[key], tolerance, scales, f"{path}.{key}", single,
                     peak_time or key.removeprefix("_").startswith("t_"), found)
    elif isinstance(now, list):
        if len(now) != len(recorded):
            found.append(f"{path}: length {len(now)} != {len(recorded)}")
            return
        for k, (a, b) in enumerate(zip(now, recorded, strict=True)):
            _compare(a, b, tolerance, scales, f"{path}[{k}]", float32, peak_time, found)
    elif isinstance(now, float):
        if peak_time:
            allowed = tolerance.peak_time
        else:
            allowed = tolerance.relative * scales[_quantity(path)]
            if float32:
                allowed += float(np.spacing(np.float32(abs(recorded))))
        if not abs(now - recorded) <= allowed:
            found.append(f"{path}: {now!r} != {recorded!r} (differs by "
                         f"{abs(now - recorded):.3g}, allowed {allowed:.3g})")
    elif now != recorded:
        found.append(f"{path}: {now!r} != {recorded!r}")


def main(versions: list[str]) -> int:
    """Record the rollouts of ``versions`` (empty: the current version)."""
    versions = versions or [CURRENT_VERSION]
    unknown = [v for v in versions if v not in VERSIONS]
    if unknown:
        print(f"unknown version(s) {unknown}; the versions are {', '.join(VERSIONS)}",
              file=sys.stderr)
        return 2
    DATA.mkdir(parents=True, exist_ok=True)
    for version in versions:
        path, machine_path = GOLDEN_PATHS[version], GOLDEN_MACHINE_PATHS[version]
        # mtime 0: the same rollouts give the same file bytes.
        with open(path, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as f:
            f.write(json.dumps(rollouts(version), separators=(",", ":")).encode("utf-8"))
        machine_path.write_text(json.dumps(machine_record(), indent=2) + "\n",
                                encoding="utf-8")
        print(f"wrote {path} ({path.stat().st_size} bytes) and {machine_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
