"""BrakePosture-v0 and BrakeCrash-v0: API conformance, determinism, pickling, rewards, physics
hooks (neural delay, impact, instability) and the equality with simulate_trial."""

from __future__ import annotations

import dataclasses
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import brake_env
import brake_env.envs  # noqa: F401  (registers the environments)
from brake_env.envs.crash import BrakeCrashEnv
from brake_env.envs.posture import BrakePostureEnv
from brake_env.params import ModelParams
from brake_env.simulator.integrator import PEAK_NAMES

BRAKE = np.array([0.1, 0.1, 0.1, 0.3, 0.2, 0.2])
"""A stimulation that brakes with about 430 N in an accepted posture."""


def to_action(u: np.ndarray) -> np.ndarray:
    return (2.0 * np.asarray(u) - 1.0).astype(np.float32)


def run_crash(env: gym.Env, policy, seed: int = 0, options: dict | None = None,
              max_steps: int = 1000) -> tuple[list, float, dict]:
    obs, info = env.reset(seed=seed, options=options)
    traj = [obs]
    total = 0.0
    for k in range(max_steps):
        obs, r, term, trunc, info = env.step(policy(k, obs))
        traj.append(obs)
        total += r
        if term or trunc:
            return traj, total, info
    raise AssertionError("episode did not end")


@pytest.mark.parametrize("env_id", ["BrakePosture-v0", "BrakeCrash-v0"])
def test_gymnasium_check_env_passes_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)


@pytest.mark.parametrize("env_id", ["BrakePosture-v0", "BrakeCrash-v0"])
def test_sb3_check_env_passes_without_warnings(env_id):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True)


@pytest.mark.parametrize("env_id", ["BrakePosture-v0", "BrakeCrash-v0"])
def test_spaces_are_float32_finite_and_documented(env_id):
    env = gym.make(env_id).unwrapped
    assert env.action_space == gym.spaces.Box(-1, 1, (6,), np.float32)
    space = env.observation_space
    assert space.dtype == np.float32
    assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    assert len(env.observation_names) == space.shape[0]
    for section in ("## Action Space", "## Observation Space", "## Rewards", "## Starting State",
                    "## Episode End", "## Arguments", "## Version History"):
        assert section in type(env).__doc__
    raw = gym.make(env_id, raw_stimulation=True).unwrapped
    assert raw.action_space == gym.spaces.Box(0, 1, (6,), np.float32)


def test_registration_on_import_brake_env():
    assert "BrakePosture-v0" in gym.registry and "BrakeCrash-v0" in gym.registry
    assert gym.registry["BrakeCrash-v0"].vector_entry_point is not None


def test_posture_step_equals_simulate_trial_bitwise():
    env = gym.make("BrakePosture-v0").unwrapped
    for u in (BRAKE, np.array([0.2, 0.1, 0.1, 0.6, 0.3, 0.3]), np.zeros(6)):
        env.reset(seed=1)
        _, reward, term, trunc, info = env.step(to_action(u))
        assert term and not trunc
        stim = info["summary"]
        expected = brake_env.simulate_trial(np.clip((to_action(u).astype(np.float64) + 1) / 2,
                                                    0, 1))
        for name in PEAK_NAMES:
            assert info[f"peak_{name}"] == expected.peaks[name]
            assert stim[name] == expected.peaks[name]
            assert stim[f"t_{name}"] == expected.peaks[f"t_{name}"]
        for name, value in expected.pre_impact.items():
            assert info[f"pre_impact_{name}"] == value
            if name in stim:
                assert stim[name] == value
        bw = ModelParams().body.weight
        crash = -(expected.peaks["F_CF"] + expected.peaks["F_AJ"]) / bw
        assert info["reward_crash"] == crash
        assert reward == info["reward_crash"] + info["reward_braking"] + info["reward_posture"] \
            + info["reward_unstable"]


def test_posture_raw_stimulation_box_equals_simulate_trial():
    env = gym.make("BrakePosture-v0", raw_stimulation=True).unwrapped
    env.reset(seed=0)
    u = np.array([0.3, 0.05, 0.2, 0.5, 0.4, 0.1], dtype=np.float32)
    _, _, _, _, info = env.step(u)
    expected = brake_env.simulate_trial(u.astype(np.float64))
    assert info["peak_F_AJ"] == expected.peaks["F_AJ"]
    assert info["peak_F_CF"] == expected.peaks["F_CF"]


def test_posture_not_braking_is_worse_than_braking():
    env = gym.make("BrakePosture-v0").unwrapped
    env.reset(seed=0)
    _, r_none, _, _, info_none = env.step(to_action(np.zeros(6)))
    env.reset(seed=0)
    _, r_brake, _, _, info_brake = env.step(to_action(BRAKE))
    # Not braking lowers the crash forces here, the braking penalty must outweigh that.
    assert info_none["reward_crash"] > info_brake["reward_crash"]
    assert info_none["reward_braking"] < -5.0
    assert r_none < r_brake


def test_posture_penalises_heel_distance_and_overbraking():
    env = gym.make("BrakePosture-v0").unwrapped
    env.reset(seed=0)
    _, _, _, _, info = env.step(to_action(np.array([0, 0, 0, 1, 0, 0])))   # heel off (HD 0.33)
    assert "heel_distance" in info["pre_impact_rejection_reasons"]
    assert info["reward_posture"] < -5.0
    env.reset(seed=0)
    _, _, _, _, info = env.step(to_action(np.ones(6)))                      # BF 1887 N
    assert "pedal_force" in info["pre_impact_rejection_reasons"]
    assert info["reward_posture"] < -5.0
    env.reset(seed=0)
    _, _, _, _, info = env.step(to_action(BRAKE))
    assert info["reward_posture"] == 0.0 and info["pre_impact_accepted"]


def test_posture_context_constant_randomized_and_pinned():
    env = gym.make("BrakePosture-v0").unwrapped
    o1, _ = env.reset(seed=0)
    o2, _ = env.reset(seed=5)
    assert np.array_equal(o1, o2)
    np.testing.assert_allclose(o1, [0.4, 1.0, 1.0], rtol=1e-6)
    env = gym.make("BrakePosture-v0", randomize_context=True).unwrapped
    obs = np.array([env.reset(seed=s)[0] for s in range(20)])
    assert obs[:, 0].min() >= 0.2 and obs[:, 0].max() <= 0.8
    assert len(np.unique(obs[:, 1])) == 20
    pinned, info = env.reset(seed=3, options={"target_pedal_force": 600.0, "delta_v": 15.0,
                                              "pulse_duration": 0.09})
    np.testing.assert_allclose(pinned, [0.6, 15.0 / (61.5 / 3.6), 0.9], rtol=1e-6)
    assert info == {"target_pedal_force": 600.0, "delta_v": 15.0, "pulse_duration": 0.09}
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"time_to_impact": 1.0})
    with pytest.raises(ValueError, match="delta_v"):
        env.reset(options={"delta_v": -1.0})


def test_posture_pinned_pulse_matches_simulate_trial_with_that_pulse():
    env = gym.make("BrakePosture-v0").unwrapped
    env.reset(seed=0, options={"delta_v": 14.0, "pulse_duration": 0.11})
    _, _, _, _, info = env.step(to_action(BRAKE))
    stim = np.clip((to_action(BRAKE).astype(np.float64) + 1.0) / 2.0, 0.0, 1.0)
    expected = brake_env.simulate_trial(stim, pulse=brake_env.half_sine_pulse(14.0, 0.11))
    assert info["peak_F_AJ"] == expected.peaks["F_AJ"]


def test_summary_has_trial_fields_prediction_and_risks():
    from brake_env.injury import ankle_injury_probability
    from brake_env.risk import paper_risk_map

    env = gym.make("BrakePosture-v0").unwrapped
    env.reset(seed=0)
    _, _, _, _, info = env.step(to_action(BRAKE))
    s = info["summary"]
    for key in ("u_glutei", "pedal_force", "heel_distance", "knee_angle", "accepted", "F_RF",
                "F_CF", "F_AJ", "t_F_AJ", "peak_dorsiflexion", "crashed", "unstable", "status",
                "predicted_F_RF", "predicted_F_CF", "predicted_F_AJ", "predicted_outside_domain",
                "calcaneal_fracture_risk", "ankle_injury_probability", "dorsiflexion_injury",
                "predicted_ankle_injury_probability", "episode_return"):
        assert key in s, key
    pred = paper_risk_map().predict(s["pedal_force"], s["heel_distance"], s["knee_angle"])
    assert s["predicted_F_AJ"] == float(pred.F_AJ)
    assert s["ankle_injury_probability"] == ankle_injury_probability(s["F_AJ"])
    assert s["calcaneal_fracture_risk"] == (s["F_RF"] >= 4000.0)


def test_posture_step_before_reset_raises():
    env = BrakePostureEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6, np.float32))


@pytest.mark.parametrize("bad", [np.full(6, np.nan), np.zeros(5), np.zeros((1, 6)), "brake",
                                 [0, 0, 0, np.inf, 0, 0]])
@pytest.mark.parametrize("env_id", ["BrakePosture-v0", "BrakeCrash-v0"])
def test_bad_actions_raise_value_error(env_id, bad):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


def test_crash_determinism_same_seed_same_trajectory():
    env = gym.make("BrakeCrash-v0").unwrapped
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(400, 6)).astype(np.float32)
    a, ra, ia = run_crash(env, lambda k, o: actions[k], seed=7)
    b, rb, ib = run_crash(env, lambda k, o: actions[k], seed=7)
    assert len(a) == len(b)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert ra == rb
    assert ia["summary"]["F_AJ"] == ib["summary"]["F_AJ"]
    c, _, _ = run_crash(env, lambda k, o: actions[k], seed=8)
    assert len(c) != len(a) or not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


@pytest.mark.parametrize("env_id", ["BrakePosture-v0", "BrakeCrash-v0"])
def test_pickled_env_continues_identically(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=3)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, size=(300, 6)).astype(np.float32)
    steps = 0
    if env_id == "BrakeCrash-v0":
        for k in range(40):
            env.step(actions[k])
        steps = 40
    clone = pickle.loads(pickle.dumps(env))
    for k in range(steps, 300):
        a = env.step(actions[k])
        b = clone.step(actions[k])
        assert np.array_equal(a[0], b[0]) and a[1] == b[1] and a[2] == b[2]
        if a[2]:
            assert a[4]["summary"]["F_CF"] == b[4]["summary"]["F_CF"]
            break
    # The generators travelled too: the next episodes agree.
    assert np.array_equal(env.reset()[0], clone.reset()[0])
    assert env.np_random.bit_generator.state == clone.np_random.bit_generator.state


def test_crash_episode_reward_sum_equals_weighted_peaks():
    env = gym.make("BrakeCrash-v0", tracking_weight=0.0, effort_weight=0.0, braking_weight=0.0,
                   posture_weight=0.0, calcaneal_weight=2.0, ankle_weight=0.5).unwrapped
    _, total, info = run_crash(env, lambda k, o: to_action(BRAKE), seed=0,
                               options={"time_to_impact": 0.6})
    s = info["summary"]
    bw = ModelParams().body.weight
    np.testing.assert_allclose(total, -(2.0 * s["F_CF"] + 0.5 * s["F_AJ"]) / bw, rtol=1e-12)
    assert s["crashed"] and not s["unstable"]


def test_crash_pinned_impact_time_and_window_length():
    env = gym.make("BrakeCrash-v0").unwrapped
    obs, info = env.reset(seed=0, options={"time_to_impact": 0.505})
    assert info["time_to_impact"] == 0.505
    n = 0
    impact_step = None
    while True:
        obs, r, term, trunc, info = env.step(to_action(BRAKE))
        n += 1
        if info["impacted"] and impact_step is None:
            impact_step = n
            assert info["reward_braking"] <= 0.0
            assert "pre_impact_pedal_force" in info
        if term:
            break
    assert impact_step == 51       # impact at 0.505 s falls inside the 51st 10 ms step
    # window: impact + 0.1 s pulse + 0.05 s margin = 0.655 s -> 66 steps, the last shortened
    assert n == 66
    assert info["time"] == pytest.approx(0.655, abs=1e-12)
    assert info["time_to_impact"] == pytest.approx(-0.15, abs=1e-12)


def test_crash_impact_time_is_random_in_range():
    env = gym.make("BrakeCrash-v0").unwrapped
    tti = [env.reset(seed=s)[1]["time_to_impact"] for s in range(30)]
    assert 0.5 <= min(tti) and max(tti) <= 1.5 and np.std(tti) > 0.15
    env = gym.make("BrakeCrash-v0", time_to_impact_range=(0.2, 0.3)).unwrapped
    assert 0.2 <= env.reset(seed=0)[1]["time_to_impact"] <= 0.3


def test_crash_neural_delay_holds_the_stimulation_back():
    def activations(delay: float, steps: int, action: np.ndarray) -> np.ndarray:
        env = BrakeCrashEnv(neural_delay=delay)
        obs, _ = env.reset(seed=0, options={"time_to_impact": 1.0})
        for _ in range(steps):
            obs, *_ = env.step(action)
        return obs[18:24]

    hi, lo = np.ones(6, np.float32), -np.ones(6, np.float32)
    assert np.array_equal(activations(0.03, 3, hi), activations(0.03, 3, lo))
    assert np.all(activations(0.03, 4, hi) > activations(0.03, 4, lo) + 0.1)
    assert np.array_equal(activations(0.025, 2, hi), activations(0.025, 2, lo))
    assert np.all(activations(0.025, 3, hi) > activations(0.025, 3, lo) + 0.05)
    assert np.all(activations(0.0, 1, hi) > activations(0.0, 1, lo) + 0.1)


def test_crash_tracking_reward_prefers_the_target_force():
    env = gym.make("BrakeCrash-v0").unwrapped

    def tracking(u: np.ndarray) -> float:
        env.reset(seed=0, options={"time_to_impact": 1.0})
        total = 0.0
        for _ in range(100):
            _, _, _, _, info = env.step(to_action(u))
            total += info["reward_tracking"]
        return total

    assert tracking(BRAKE) > tracking(np.zeros(6)) + 1.0


def test_crash_not_braking_is_worse_than_braking():
    env = gym.make("BrakeCrash-v0").unwrapped
    _, r_none, i_none = run_crash(env, lambda k, o: to_action(np.zeros(6)), seed=0,
                                  options={"time_to_impact": 1.0})
    _, r_brake, i_brake = run_crash(env, lambda k, o: to_action(BRAKE), seed=0,
                                    options={"time_to_impact": 1.0})
    assert i_none["summary"]["pedal_force"] < 50.0
    assert r_none < r_brake - 3.0


def test_crash_hidden_time_to_impact():
    env = gym.make("BrakeCrash-v0", observe_time_to_impact=False).unwrapped
    assert env.observation_space.shape == (35,)
    assert "time_to_impact" not in env.observation_names
    obs, _ = env.reset(seed=0)
    assert obs.shape == (35,)
    full = gym.make("BrakeCrash-v0").unwrapped
    o2, _ = full.reset(seed=0)
    assert np.array_equal(np.delete(o2, 34), obs)


def test_crash_unstable_integration_terminates_with_penalty_and_finite_obs():
    env = gym.make("BrakeCrash-v0", unstable_penalty=42.0).unwrapped
    obs, _ = env.reset(seed=0)
    protocol = env.core.protocol
    # The integrator gives up: "too many steps".
    env.core.protocol = protocol._replace(braking=protocol.braking._replace(max_steps=3))
    obs, r, term, trunc, info = env.step(to_action(BRAKE))
    assert term and info["unstable"]
    assert r == -42.0 and info["reward_unstable"] == -42.0
    assert np.all(np.isfinite(obs)) and obs in env.observation_space
    assert info["summary"]["unstable"] and "too many steps" in info["summary"]["status"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(to_action(BRAKE))


def test_posture_unstable_integration_is_flagged():
    env = gym.make("BrakePosture-v0").unwrapped
    setup = env.core.scenario.setup
    env.core.scenario.setup = dataclasses.replace(setup, protocol=setup.protocol._replace(
        braking=setup.protocol.braking._replace(max_steps=3)))
    env.reset(seed=0)
    obs, r, term, _, info = env.step(to_action(BRAKE))
    assert term and info["unstable"] and r == -100.0
    assert np.all(np.isfinite(obs))


def test_crash_info_has_reward_terms_and_peaks():
    env = gym.make("BrakeCrash-v0").unwrapped
    _, _, info = run_crash(env, lambda k, o: to_action(BRAKE), seed=2)
    for term in ("tracking", "crash", "effort", "braking", "posture", "unstable"):
        assert f"reward_{term}" in info
    for name in PEAK_NAMES:
        assert info[f"peak_{name}"] == info["summary"][name]
    assert info["summary"]["F_CF"] > 1000.0


def test_constructor_arguments_are_validated():
    with pytest.raises(ValueError, match="neural_delay"):
        BrakeCrashEnv(neural_delay=-0.01)
    with pytest.raises(ValueError, match="time_to_impact_range"):
        BrakeCrashEnv(time_to_impact_range=(1.0, 0.5))
    with pytest.raises(ValueError, match="tracking_weight"):
        BrakeCrashEnv(tracking_weight=float("nan"))
    with pytest.raises(ValueError, match="render_mode"):
        BrakePostureEnv(render_mode="ansi")
    with pytest.raises(TypeError, match="ModelParams"):
        BrakePostureEnv(params={"body": {}})
