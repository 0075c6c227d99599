"""The environments reproduce the recorded fixed-seed rollouts (observations, rewards,
terminations and every info entry): within :data:`~golden_rollouts.CROSS_MACHINE` on any
machine, and bit for bit on the machine and software stack that recorded them.  Each version's
ids reproduce their version's record (v0's numbers never change)."""

from __future__ import annotations

import copy
import functools
import gzip
import json
import operator

import numpy as np
import pytest
from golden_rollouts import (
    CROSS_MACHINE,
    GOLDEN_MACHINE_PATHS,
    GOLDEN_PATHS,
    ROS2_GOLDEN_PATH,
    ROS2_INTEGRATOR,
    ROS2_RECORD,
    ROS2_RECORD_PHYSICS,
    differences,
    rollouts,
)

from brake_env.machine import machine_record, platform_key
from brake_env.presets import VERSIONS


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


ADDED_OUTPUTS = ("knee_panel_depth", "hip_seat_height", "kinetic_energy", "seat_force",
                 "foot_penetration", "pedal_lever_arm")
"""Outputs added after a golden file was recorded (a crash peak, a pre-impact variable): new
info and summary entries, which leave every recorded entry unchanged
(:func:`_without_added_outputs`)."""


def _without_added_outputs(value):
    """``value`` without the info and summary entries of :data:`ADDED_OUTPUTS` (``NAME``,
    ``t_NAME``, ``peak_NAME``, ``pre_impact_NAME``, and a vector env's ``_``-prefixed masks of
    them)."""
    added = {f"{prefix}{name}" for name in ADDED_OUTPUTS
             for prefix in ("", "t_", "peak_", "pre_impact_")}
    if isinstance(value, dict):
        return {k: _without_added_outputs(v) for k, v in value.items()
                if k.removeprefix("_") not in added}
    if isinstance(value, list):
        return [_without_added_outputs(v) for v in value]
    return value


def test_added_outputs_are_in_the_rollouts():
    """:func:`_without_added_outputs` removes something: the new outputs are really there, so the
    comparison with an older record below is not vacuous about them."""
    now = json.loads(_now("v0"))
    first = now["crash_single"][0][0]["info"]
    assert "peak_knee_panel_depth" in first
    assert "peak_knee_panel_depth" not in _without_added_outputs(first)
    last = now["crash_single"][0][-1]["info"]
    stripped = _without_added_outputs(last)
    assert "peak_seat_force" in first and "peak_seat_force" not in _without_added_outputs(first)
    for name in ("hip_seat_height", "kinetic_energy"):
        assert f"pre_impact_{name}" in last and name in last["summary"]
        assert f"pre_impact_{name}" not in stripped and name not in stripped["summary"]


@functools.cache
def _golden(version: str) -> str:
    with gzip.open(GOLDEN_PATHS[version], "rt", encoding="utf-8") as f:
        return f.read()


@functools.cache
def _now(version: str) -> str:
    return json.dumps(rollouts(version))


def _report(found: list[str]) -> str:
    return "\n".join(found[:10]) + (f"\n... {len(found) - 10} more" if len(found) > 10 else "")


def test_every_version_has_a_golden_file():
    assert sorted(GOLDEN_PATHS) == sorted(GOLDEN_MACHINE_PATHS) == sorted(VERSIONS)
    assert all(path.is_file() for path in GOLDEN_PATHS.values())


@pytest.mark.parametrize("version", VERSIONS)
def test_rollouts_match_the_recorded_golden_file_within_the_cross_machine_tolerance(version):
    """The ids of ``version`` (``BrakeCrash-v0``, ...) reproduce that version's record."""
    found = differences(json.loads(_now(version)), json.loads(_golden(version)), CROSS_MACHINE)
    assert not found, _report(found)


@pytest.mark.parametrize("version", VERSIONS)
def test_rollouts_match_the_golden_file_bitwise_on_the_machine_that_recorded_it(version):
    """On the machine and software stack that wrote the record (the same CPU model too: no
    other CPU is assumed to give the same last bits), nothing may move at all: a refactor that
    changes a last bit is caught here, where the cross-machine tolerance would let it pass."""
    recorded = json.loads(GOLDEN_MACHINE_PATHS[version].read_text(encoding="utf-8"))
    here = machine_record()
    if (platform_key(here), here["cpu_model"]) != (platform_key(recorded),
                                                     recorded["cpu_model"]):
        changed = sorted(k for k in recorded if recorded[k] != here.get(k))
        pytest.skip(f"recorded on another machine or software stack (differs in {changed}): "
                    "compared within the cross-machine tolerance only")
    now, golden = json.loads(_now(version)), json.loads(_golden(version))
    assert _first_difference(now, golden) is None, _first_difference(now, golden)


def _move(record: dict, path: tuple, factor: float) -> dict:
    """A copy of ``record`` with the float at ``path`` moved by ``factor`` times what
    :data:`CROSS_MACHINE` allows there: one crash step for a peak time; else the relative
    tolerance times the largest magnitude of the quantity anywhere in the record (plus a float32
    rounding for an observation)."""
    moved = copy.deepcopy(record)
    parent = functools.reduce(operator.getitem, path[:-1], moved)
    value = parent[path[-1]]
    if any(isinstance(key, str) and key.startswith("t_") for key in path):
        allowed = CROSS_MACHINE.peak_time
    else:
        allowed = CROSS_MACHINE.relative * _largest(record, path)
        if "obs" in path:
            allowed += float(np.spacing(np.float32(abs(value))))
    parent[path[-1]] = value + factor * allowed
    return moved


def _largest(record, path: tuple) -> float:
    """Largest magnitude of the quantity at ``path`` (same keys, any list indices)."""
    if not path:
        return abs(record) if isinstance(record, float) else 0.0
    key, rest = path[0], path[1:]
    if isinstance(key, int):
        return max(_largest(item, rest) for item in record)
    return _largest(record[key], rest) if key in record else 0.0


@pytest.mark.parametrize("path", [
    ("crash_single", 0, 0, "info", "heel_distance"),
    ("crash_single", 1, -1, "reward"),
    ("crash_single", 0, -1, "info", "summary", "F_AJ"),
    ("crash_single", 0, -1, "info", "summary", "t_F_AJ"),
    ("crash_vector", 5, "obs", "data", 7),
    ("crash_vector", 50, "info", "summary", "t_F_AJ", "data", 0),
])
def test_a_value_moved_by_ten_tolerances_fails_the_comparison(path):
    """The comparison can fail: a recorded value moved by 10x what the tolerance allows there
    is reported, by its path; moved by half of it, it is not."""
    golden = json.loads(_golden("v0"))
    found = differences(_move(golden, path, 10.0), golden, CROSS_MACHINE)
    assert len(found) == 1 and found[0].startswith(f".{path[0]}[{path[1]}]"), found
    assert not differences(_move(golden, path, 0.5), golden, CROSS_MACHINE)


SWITCH_FIXED = "crash_random_context"
"""The one recorded rollout whose neural delay (25 ms) puts the stimulation switch inside the
10 ms control step.  brake-env 0.1 evaluated the last stage of the step that ends on the switch
(at the switch itself) with the stimulation after it; the integrator now uses the one before it
(test_integrator.py: a switch inside a call equals two calls), so this rollout moves within
the integrator's accuracy."""


def test_ros2_integrator_reproduces_the_rollouts_recorded_with_it():
    """The ROS2 path of the integrator is brake-env 0.1's integrator (within
    :data:`~golden_rollouts.ROS2_RECORD`: the record was made on another machine, before the
    CPU-independent posture fit),
    except for the stimulation switch inside a step (:data:`SWITCH_FIXED`), which moves only
    within the integrator's accuracy: every episode summary value within 0.1 %, peak times
    within 0.5 ms.
    The record predates :data:`ADDED_OUTPUTS`, which are left out of the comparison, and the
    physics defaults of v0 today, so it is run with the v0 ids on the physics of its time
    (:data:`ROS2_RECORD_PHYSICS`)."""
    with gzip.open(ROS2_GOLDEN_PATH, "rt", encoding="utf-8") as f:
        golden = json.load(f)
    now = _without_added_outputs(json.loads(json.dumps(rollouts("v0", ROS2_INTEGRATOR,
                                                                ROS2_RECORD_PHYSICS))))
    fixed_now, fixed_golden = now.pop(SWITCH_FIXED), golden.pop(SWITCH_FIXED)
    found = differences(now, golden, ROS2_RECORD)
    assert not found, _report(found)
    assert _first_difference(fixed_now, fixed_golden) is not None
    for episode_now, episode_golden in zip(fixed_now, fixed_golden, strict=True):
        summary_now = episode_now[-1]["info"]["summary"]
        summary_golden = episode_golden[-1]["info"]["summary"]
        assert summary_now.keys() == summary_golden.keys()
        for key, value in summary_golden.items():
            if isinstance(value, float):
                tolerance = 5e-4 if key.startswith("t_") else 1e-3 * abs(value)
                assert abs(summary_now[key] - value) <= tolerance, (key, summary_now[key], value)
            else:
                assert summary_now[key] == value, key
