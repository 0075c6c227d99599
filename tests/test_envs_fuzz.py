"""Property-based fuzzing of the environments: random, extreme (+-1, 0) and boundary actions
never give a non-finite observation or reward, and observations stay inside their bounds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import brake_env.envs  # noqa: F401

EXTREMES = st.sampled_from([-1.0, 0.0, 1.0, -1.0 + 1e-7, 1.0 - 1e-7, -0.999, 0.999])
COMPONENT = st.one_of(EXTREMES, st.floats(-1.0, 1.0, width=32),
                      st.floats(-1e6, 1e6, allow_nan=False, width=32))
ACTION = st.lists(COMPONENT, min_size=6, max_size=6).map(lambda v: np.array(v, np.float32))

_ENVS: dict[str, gym.Env] = {}


def env(env_id: str, **kwargs) -> gym.Env:
    key = env_id + repr(sorted(kwargs.items()))
    if key not in _ENVS:
        _ENVS[key] = gym.make(env_id, **kwargs).unwrapped
    return _ENVS[key]


def check(e: gym.Env, obs: np.ndarray, reward: float) -> None:
    assert obs.dtype == np.float32 and np.all(np.isfinite(obs))
    assert e.observation_space.contains(obs)
    assert np.isfinite(reward)


@settings(max_examples=12, deadline=None)
@given(action=ACTION, seed=st.integers(0, 2**31 - 1))
def test_posture_any_action_gives_finite_results(action, seed):
    e = env("BrakePosture-v0")
    obs, _ = e.reset(seed=seed)
    check(e, obs, 0.0)
    obs, reward, term, _, info = e.step(action)
    check(e, obs, reward)
    assert term
    assert np.isfinite(info["reward_crash"]) and np.isfinite(info["reward_posture"])


@settings(max_examples=6, deadline=None)
@given(actions=st.lists(ACTION, min_size=1, max_size=8), seed=st.integers(0, 2**31 - 1),
       tti=st.floats(0.0, 0.25), delay=st.sampled_from([0.0, 0.013, 0.03]))
def test_crash_any_action_sequence_gives_finite_results(actions, seed, tti, delay):
    """Cycle the drawn actions through a whole (short) episode, crash included."""
    e = env("BrakeCrash-v0", neural_delay=delay)
    obs, _ = e.reset(seed=seed, options={"time_to_impact": tti})
    check(e, obs, 0.0)
    total = 0.0
    for k in range(200):
        obs, reward, term, trunc, info = e.step(actions[k % len(actions)])
        check(e, obs, reward)
        total += reward
        if term:
            break
    assert term and np.isfinite(total)
    assert np.isfinite(info["summary"]["F_AJ"]) or info["unstable"]


@settings(max_examples=4, deadline=None)
@given(value=st.sampled_from([0.0, 1.0, 0.5]), seed=st.integers(0, 1000))
def test_raw_box_boundary_actions(value, seed):
    e = env("BrakeCrash-v0", raw_stimulation=True, time_to_impact_range=(0.0, 0.1))
    obs, _ = e.reset(seed=seed)
    action = np.full(6, value, np.float32)
    for _ in range(200):
        obs, reward, term, _, _ = e.step(action)
        check(e, obs, reward)
        if term:
            break
    assert term


@settings(max_examples=10, deadline=None)
@given(bad=st.one_of(
    st.lists(st.floats(allow_nan=True), min_size=6, max_size=6).filter(
        lambda v: not np.all(np.isfinite(v))),
    st.lists(st.floats(-1, 1), min_size=0, max_size=12).filter(lambda v: len(v) != 6)))
def test_nan_or_misshaped_actions_raise_value_error(bad):
    import pytest

    for env_id in ("BrakePosture-v0", "BrakeCrash-v0"):
        e = env(env_id)
        e.reset(seed=0)
        with pytest.raises(ValueError, match="action"):
            e.step(np.array(bad, dtype=np.float64))
