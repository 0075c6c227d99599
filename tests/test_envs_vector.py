"""Native vector environments: bitwise equal to single environments, Gymnasium autoreset
semantics, thread-count independence, pickling and the stable-baselines3 adapter."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import brake_env.envs  # noqa: F401
from brake_env.envs.vector import BrakeCrashVectorEnv, BrakePostureVectorEnv

N = 5
SEED = 11


def actions_for(steps: int, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, size=(steps, n, 6)).astype(np.float32)


def single_rollouts(env_id: str, acts: np.ndarray, seed: int, **kwargs) -> list[list[tuple]]:
    """Per sub-env list of (obs, reward, terminated, info) following NEXT_STEP autoreset."""
    out = []
    for i in range(acts.shape[1]):
        env = gym.make(env_id, **kwargs).unwrapped
        obs, info = env.reset(seed=seed + i)
        rows = [(obs, 0.0, False, info)]
        done = False
        for k in range(acts.shape[0]):
            if done:
                obs, info = env.reset()
                rows.append((obs, 0.0, False, info))
                done = False
                continue
            obs, r, term, trunc, info = env.step(acts[k, i])
            rows.append((obs, r, term, info))
            done = term or trunc
        out.append(rows)
    return out


def unbatch(info: dict, i: int) -> dict:
    out = {}
    for key, value in info.items():
        if key.startswith("_"):
            continue
        if isinstance(value, dict):
            sub = unbatch(value, i)
            if sub:
                out[key] = sub
        elif info[f"_{key}"][i]:
            out[key] = value[i]
    return out


def same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    if isinstance(a, float) and np.isnan(a):
        return bool(np.isnan(b))
    return a == b


@pytest.mark.parametrize(("env_id", "steps"), [("BrakeCrash-v1", 170), ("BrakePosture-v1", 5)])
def test_vector_env_equals_single_envs_bitwise(env_id, steps):
    acts = actions_for(steps, N)
    expected = single_rollouts(env_id, acts, SEED)
    venv = gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point")
    obs, info = venv.reset(seed=SEED)
    episodes_ended = 0
    for i in range(N):
        assert np.array_equal(obs[i], expected[i][0][0])
        assert same(unbatch(info, i), expected[i][0][3])
    for k in range(steps):
        obs, rew, term, trunc, info = venv.step(acts[k])
        assert not trunc.any()
        for i in range(N):
            e_obs, e_rew, e_term, e_info = expected[i][k + 1]
            assert np.array_equal(obs[i], e_obs), (k, i)
            assert rew[i] == e_rew, (k, i)
            assert term[i] == e_term, (k, i)
            assert same(unbatch(info, i), e_info), (k, i)
            episodes_ended += bool(e_term)
    assert episodes_ended >= N       # every sub-env finished at least one episode
    venv.close()


def test_vector_results_do_not_depend_on_thread_count_or_batch_position():
    acts = actions_for(60, 4, seed=3)
    results = []
    for threads in (1, 2, 3):
        venv = BrakeCrashVectorEnv(num_envs=4, num_threads=threads,
                                   time_to_impact_range=(0.3, 0.4))
        venv.reset(seed=[5, 6, 7, 8])
        trace = [venv.step(a)[:3] for a in acts]
        results.append(trace)
    for other in results[1:]:
        for (o1, r1, t1), (o2, r2, t2) in zip(results[0], other, strict=True):
            assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(t1, t2)
    # env with seed 7 in position 0 of a batch of 2 equals position 2 of the batch of 4
    venv = BrakeCrashVectorEnv(num_envs=2, time_to_impact_range=(0.3, 0.4))
    venv.reset(seed=[7, 8])
    for k, a in enumerate(acts):
        obs, *_ = venv.step(a[2:])
        assert np.array_equal(obs[0], results[0][k][0][2])


def test_same_step_autoreset_reports_final_obs_and_info():
    venv = BrakeCrashVectorEnv(num_envs=3, autoreset_mode=AutoresetMode.SAME_STEP,
                               time_to_impact_range=(0.1, 0.2))
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    single = gym.make("BrakeCrash-v1", time_to_impact_range=(0.1, 0.2)).unwrapped
    venv.reset(seed=0)
    s_obs, _ = single.reset(seed=0)
    a = np.zeros((3, 6), np.float32)
    for _ in range(60):
        obs, rew, term, trunc, info = venv.step(a)
        s_obs, s_rew, s_term, _, s_info = single.step(a[0])
        assert rew[0] == s_rew
        if term[0]:
            assert s_term
            assert np.array_equal(info["final_obs"][0], s_obs)
            assert info["final_info"]["summary"]["F_AJ"][0] == s_info["summary"]["F_AJ"]
            s_obs, _ = single.reset()
            assert np.array_equal(obs[0], s_obs)
            return
        assert np.array_equal(obs[0], s_obs)
    raise AssertionError("no episode ended")


def test_disabled_autoreset_needs_reset_mask():
    venv = BrakePostureVectorEnv(num_envs=2, autoreset_mode="Disabled")
    venv.reset(seed=0)
    _, first, term, _, _ = venv.step(np.zeros((2, 6), np.float32))
    assert term.all()
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 6), np.float32))
    venv.reset(options={"reset_mask": np.array([True, True])})
    # The constant context makes the episode after the masked reset repeat the first one.
    _, again, term, _, _ = venv.step(np.zeros((2, 6), np.float32))
    assert term.all() and np.array_equal(again, first) and np.all(first < 0.0)


@pytest.mark.parametrize("mode", ["NextStep", "SameStep", "Disabled"])
@pytest.mark.parametrize("cls", [BrakeCrashVectorEnv, BrakePostureVectorEnv])
def test_step_before_reset_is_refused_in_every_autoreset_mode(cls, mode):
    venv = cls(num_envs=2, autoreset_mode=mode)
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        venv.step(np.zeros((2, 6), np.float32))
    # ... and a partial reset leaves the others refused
    venv.reset(seed=0, options={"reset_mask": np.array([True, False])})
    with pytest.raises(RuntimeError, match=r"sub-environment\(s\) \[1\] were never reset"):
        venv.step(np.zeros((2, 6), np.float32))
    venv.reset(seed=0)
    venv.step(np.zeros((2, 6), np.float32))


@pytest.mark.parametrize("num_envs", [0, -2, 2.5, True, "4", None, 10**12, 1e300])
@pytest.mark.parametrize("env_id", ["BrakeCrash-v1", "BrakePosture-v1"])
def test_bad_num_envs_is_refused_by_name(env_id, num_envs):
    """True would be one sub-environment, "4" a TypeError deep inside: both are refused."""
    with pytest.raises(ValueError, match=r"num_envs must be a whole number (>= 1|in \[1, )"):
        gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point")


def test_vector_bad_actions_raise_value_error():
    venv = BrakeCrashVectorEnv(num_envs=3)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((2, 6), np.float32))
    bad = np.zeros((3, 6), np.float32)
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        venv.step(bad)


def test_vector_env_pickles_and_continues():
    venv = BrakeCrashVectorEnv(num_envs=3)
    venv.reset(seed=1)
    acts = actions_for(80, 3, seed=2)
    for a in acts[:20]:
        venv.step(a)
    clone = pickle.loads(pickle.dumps(venv))
    for a in acts[20:]:
        x, y = venv.step(a), clone.step(a)
        assert np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1])


def test_sb3_adapter_runs_ppo_and_reports_episodes():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnv

    from brake_env.envs.sb3 import BrakeSB3VecEnv

    venv = BrakeSB3VecEnv("BrakeCrash-v1", num_envs=4, time_to_impact_range=(0.05, 0.1))
    assert isinstance(venv, VecEnv) and venv.num_envs == 4
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    assert model.num_timesteps >= 64
    assert len(model.ep_info_buffer) > 0                 # episodes ended and were counted
    obs = venv.reset()
    assert obs.shape == (4, 36) and obs.dtype == np.float32
    venv.step_async(np.zeros((4, 6), np.float32))
    obs, rew, done, infos = venv.step_wait()
    assert rew.dtype == np.float32 and len(infos) == 4
    venv.close()


def test_sb3_adapter_terminal_observation_and_posture():
    from brake_env.envs.sb3 import BrakeSB3VecEnv

    venv = BrakeSB3VecEnv("BrakePosture-v1", num_envs=2)
    venv.seed(3)
    venv.reset()
    venv.step_async(np.zeros((2, 6), np.float32))
    obs, rew, done, infos = venv.step_wait()
    assert done.all()
    for info in infos:
        assert info["terminal_observation"].shape == (3,)
        assert "F_AJ" in info["summary"] and info["episode"]["l"] == 1
