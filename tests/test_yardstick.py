"""The CMA-ES yardstick (agents.yardstick): a reduced search beats the relaxed and random
baselines on the default BrakePosture-v1 context and its reward is that of a fresh single
environment bit for bit; the constant-action BrakeCrash-v1 search beats the relaxed constant
action on the same seeds and its mean return is reproduced by single environments."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import brake_env  # noqa: F401
from agents import yardstick as ys

BUDGET = 144
"""Reduced posture budget: 8 generations of 12, about 5 s on 2 cores."""
CRASH_KWARGS = {"time_to_impact_range": (0.2, 0.3)}
CRASH_SEEDS = [0, 1]


@pytest.fixture(scope="module")
def posture():
    return ys.best_posture_stimulation(evaluations=BUDGET, seed=0)


def test_posture_search_beats_relaxed_and_random(posture):
    relaxed = ys.relaxed_reward()
    random, actions = ys.random_rewards(None, BUDGET, seed=0)
    assert actions.shape == (BUDGET, 6) and np.all(np.abs(actions) <= 1.0)
    assert np.all(relaxed.stimulation == 0.0)
    assert relaxed.terms["reward_braking"] < -4.0          # the relaxed driver does not brake
    # the same number of episodes as the best random draw, by a clear margin
    assert posture.episodes == BUDGET
    assert posture.reward > relaxed.reward + 2.0
    assert posture.reward > np.median(random) + 2.0
    assert posture.reward > np.percentile(random, 95)
    assert len(posture.history) == BUDGET // ys.POPSIZE
    assert max(posture.history) == posture.reward
    assert posture.wall_time > 0.0


def test_posture_result_is_reproduced_by_a_single_env(posture):
    assert posture.action.shape == (6,) and posture.stimulation.shape == (6,)
    assert np.all((posture.stimulation >= 0.0) & (posture.stimulation <= 1.0))
    assert np.all(np.abs(posture.action) <= 1.0)
    np.testing.assert_array_equal(posture.stimulation, (posture.action + 1.0) / 2.0)
    env = gym.make("BrakePosture-v1")
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(posture.action)
    env.close()
    assert terminated
    assert reward == posture.reward                        # bitwise
    assert posture.terms == {k: v for k, v in info.items() if k.startswith("reward_")}
    assert sum(posture.terms.values()) == pytest.approx(posture.reward, abs=1e-12)
    assert posture.summary["episode_return"] == reward
    assert posture.summary["pedal_force"] == info["pre_impact_pedal_force"]
    for k, name in enumerate(("glutei", "hamstrings", "rectus_femoris", "vasti",
                              "gastrocnemius", "soleus")):
        assert posture.summary[f"u_{name}"] == posture.stimulation[k]


def test_posture_context_is_applied():
    ctx = {"target_pedal_force": 700.0}
    relaxed = ys.relaxed_reward(ctx)
    assert relaxed.context == ctx
    assert relaxed.summary["target_pedal_force"] == 700.0
    # braking shortfall grows with the target: 10 (700 - BF) / BW instead of 10 (400 - BF) / BW
    default = ys.relaxed_reward()
    assert relaxed.terms["reward_braking"] < default.terms["reward_braking"] - 3.0


def test_constant_crash_search_beats_relaxed_on_the_same_seeds():
    best = ys.best_constant_crash_stimulation(CRASH_SEEDS, evaluations=24,
                                              env_kwargs=CRASH_KWARGS)
    relaxed = ys.relaxed_crash_return(CRASH_SEEDS, env_kwargs=CRASH_KWARGS)
    assert best.episodes == 24 * len(CRASH_SEEDS) and best.seeds == CRASH_SEEDS
    assert np.all((best.stimulation >= 0.0) & (best.stimulation <= 1.0))
    assert best.reward >= relaxed.reward
    assert best.reward == float(np.mean(best.returns))
    # re-evaluate the constant action in single environments on the same seeds
    env = gym.make("BrakeCrash-v1", **CRASH_KWARGS)
    returns = []
    for seed in CRASH_SEEDS:
        env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            _, r, terminated, truncated, info = env.step(best.action)
            total += r
            done = terminated or truncated
        assert info["summary"]["episode_return"] == total
        returns.append(total)
    env.close()
    np.testing.assert_array_equal(best.returns, returns)
    assert float(np.mean(returns)) == best.reward
    again = ys.constant_crash_return(best.action, CRASH_SEEDS, env_kwargs=CRASH_KWARGS)
    assert again.reward == best.reward
