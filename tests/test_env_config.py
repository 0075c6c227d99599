"""The environment configuration records: defaults from the rewards module, validation that
names the field, a JSON round trip, a stable hash, and the environments built from them."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import brake_env  # noqa: F401  (registers the environments)
from brake_env.envs.config import CrashConfig, PostureConfig
from brake_env.envs.rewards import (
    CRASH_TERMS,
    CRASH_WEIGHT_DEFAULTS,
    POSTURE_TERMS,
    POSTURE_WEIGHT_DEFAULTS,
)


@pytest.mark.parametrize("cls", [PostureConfig, CrashConfig])
def test_json_round_trip_and_hash(cls):
    cfg = cls(target_pedal_force=550.0, randomize_context=True, delta_v_range=(12.0, 15.0))
    back = cls.from_json(cfg.to_json())
    assert back == cfg and back.hash == cfg.hash
    assert cls().hash != cfg.hash
    assert cls().hash == cls().hash


def test_weight_defaults_come_from_the_rewards_module():
    assert CrashConfig().weights == CRASH_WEIGHT_DEFAULTS
    assert PostureConfig().weights == POSTURE_WEIGHT_DEFAULTS
    # every crash term but "unstable" has a weight; the posture env has no tracking/effort
    assert {"tracking_weight", "effort_weight"} <= set(CRASH_WEIGHT_DEFAULTS)
    assert not {"tracking_weight", "effort_weight"} & set(POSTURE_WEIGHT_DEFAULTS)
    assert set(POSTURE_TERMS) < set(CRASH_TERMS)


@pytest.mark.parametrize(("cls", "field", "value"), [
    (CrashConfig, "neural_delay", -0.01),
    (CrashConfig, "control_frequency", 0.0),
    (CrashConfig, "time_to_impact_range", (1.0, 0.5)),
    (CrashConfig, "tracking_weight", float("nan")),
    (CrashConfig, "render_crash_substeps", 0),
    (CrashConfig, "observe_time_to_impact", "yes"),
    (PostureConfig, "target_pedal_force", 5000.0),
    (PostureConfig, "delta_v_range", (0.0, 1e9)),
    (PostureConfig, "ankle_weight", -1.0),
    (PostureConfig, "randomize_context", 1),
    (PostureConfig, "target_pedal_force", True),
    (PostureConfig, "target_pedal_force", "600"),
    (CrashConfig, "delta_v_range", ("10", "20")),
    (CrashConfig, "render_crash_substeps", "a"),
    (CrashConfig, "render_crash_substeps", None),
    (CrashConfig, "render_crash_substeps", 2.5),
])
def test_bad_values_name_the_field(cls, field, value):
    with pytest.raises(ValueError, match=f"{cls.__name__}.{field}"):
        cls(**{field: value})


@pytest.mark.parametrize("env_id", ["BrakePosture-v0", "BrakeCrash-v0"])
@pytest.mark.parametrize("threads", ["a", 0, 1.5, True])
def test_bad_thread_counts_are_named(env_id, threads):
    with pytest.raises(ValueError, match="num_threads must be a whole number >= 1"):
        gym.make(env_id, num_threads=threads)


def test_numbers_of_any_real_type_are_taken():
    import fractions

    for value in (np.array(600.0), np.float32(600.0), np.int64(600), fractions.Fraction(600)):
        assert PostureConfig(target_pedal_force=value).target_pedal_force == 600.0
    assert CrashConfig(delta_v_range=(np.array(10.0), 20)).delta_v_range == (10.0, 20.0)


def test_unknown_option_lists_the_valid_ones():
    with pytest.raises(ValueError, match=r"has no option\(s\) \['tracking_wieght'\].*neural_delay"):
        gym.make("BrakeCrash-v0", tracking_wieght=1.0)
    with pytest.raises(ValueError, match="BrakePosture-v0 has no option"):
        gym.make("BrakePosture-v0", neural_delay=0.0)


def test_environment_from_config_equals_environment_from_keywords():
    cfg = CrashConfig(neural_delay=0.02, tracking_weight=2.0)
    a = gym.make("BrakeCrash-v0", config=cfg).unwrapped
    b = gym.make("BrakeCrash-v0", neural_delay=0.02, tracking_weight=2.0).unwrapped
    assert a.config == b.config == cfg
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=4)
    action = np.full(6, 0.2, np.float32)
    for _ in range(5):
        ra = a.step(action)
        rb = b.step(action)
        assert np.array_equal(ra[0], rb[0]) and ra[1] == rb[1]
    # keywords override the config's fields
    c = gym.make("BrakeCrash-v0", config=cfg, neural_delay=0.0).unwrapped
    assert c.config.neural_delay == 0.0 and c.config.tracking_weight == 2.0
