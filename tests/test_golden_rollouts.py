"""The environments reproduce, bit for bit, the fixed-seed rollouts recorded before the protocol
and kernel refactor (issue 7): observations, rewards, terminations and every info entry."""

from __future__ import annotations

import gzip
import json

from golden_rollouts import GOLDEN_PATH, ROS2_GOLDEN_PATH, ROS2_INTEGRATOR, rollouts


def _first_difference(a, b, path="") -> str | None:
    if type(a) is not type(b):
        return f"{path}: {type(a).__name__} {a!r:.80} != {type(b).__name__} {b!r:.80}"
    if isinstance(a, dict):
        if a.keys() != b.keys():
            return f"{path}: keys differ: {sorted(set(a) ^ set(b))}"
        for k in a:
            d = _first_difference(a[k], b[k], f"{path}.{k}")
            if d:
                return d
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{path}: length {len(a)} != {len(b)}"
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            d = _first_difference(x, y, f"{path}[{k}]")
            if d:
                return d
        return None
    return None if a == b else f"{path}: {a!r} != {b!r}"


def test_rollouts_match_the_recorded_golden_file_bitwise():
    with gzip.open(GOLDEN_PATH, "rt", encoding="utf-8") as f:
        golden = json.load(f)
    now = json.loads(json.dumps(rollouts()))
    assert _first_difference(now, golden) is None, _first_difference(now, golden)


def test_ros2_integrator_reproduces_the_rollouts_recorded_with_it_bitwise():
    """The ROS2 path of the integrator is brake-env 0.1's integrator, bit for bit."""
    with gzip.open(ROS2_GOLDEN_PATH, "rt", encoding="utf-8") as f:
        golden = json.load(f)
    now = json.loads(json.dumps(rollouts(ROS2_INTEGRATOR)))
    assert _first_difference(now, golden) is None, _first_difference(now, golden)
