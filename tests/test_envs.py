"""BrakePosture-v1 and BrakeCrash-v1: API conformance, determinism, pickling, rewards, physics
hooks (neural delay, impact, instability) and the equality with simulate_trial."""

from __future__ import annotations

import dataclasses
import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from independent_model import external_forces
from spec_values import TABLE_4

import brake_env
import brake_env.envs  # noqa: F401  (registers the environments)
from brake_env.envs.crash import BrakeCrashEnv
from brake_env.envs.posture import BrakePostureEnv
from brake_env.params import ModelParams
from brake_env.presets import version_defaults
from brake_env.simulator.derivative import (
    D_F_AJ,
    D_F_AT,
    D_F_CF,
    D_F_RF,
    D_FOOT_PENETRATION,
    D_JOINT_X,
    D_JOINT_Y,
    D_LAP,
    D_MUSCLE,
    D_PENETRATION,
    D_REAR_X,
    D_REAR_Y,
    D_SEAT_PENETRATION,
    D_SEAT_X,
    D_SEAT_Y,
    D_SHANK_UX,
    D_SHANK_UY,
    D_SHOULDER,
    D_TRUNK_THIGH,
)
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


@pytest.mark.parametrize("env_id", ["BrakePosture-v1", "BrakeCrash-v1"])
def test_gymnasium_check_env_passes_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)


@pytest.mark.parametrize("env_id", ["BrakePosture-v1", "BrakeCrash-v1"])
def test_sb3_check_env_passes_without_warnings(env_id):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True)


@pytest.mark.parametrize("env_id", ["BrakePosture-v1", "BrakeCrash-v1"])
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
    assert "BrakePosture-v1" in gym.registry and "BrakeCrash-v1" in gym.registry
    assert gym.registry["BrakeCrash-v1"].vector_entry_point is not None


def test_posture_step_equals_simulate_trial_bitwise():
    env = gym.make("BrakePosture-v1").unwrapped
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
    env = gym.make("BrakePosture-v1", raw_stimulation=True).unwrapped
    env.reset(seed=0)
    u = np.array([0.3, 0.05, 0.2, 0.5, 0.4, 0.1], dtype=np.float32)
    _, _, _, _, info = env.step(u)
    expected = brake_env.simulate_trial(u.astype(np.float64))
    assert info["peak_F_AJ"] == expected.peaks["F_AJ"]
    assert info["peak_F_CF"] == expected.peaks["F_CF"]


def test_posture_not_braking_is_worse_than_braking():
    # on v0: the stimulations below were chosen for its postures (the reward is every version's)
    env = gym.make("BrakePosture-v0").unwrapped
    env.reset(seed=0)
    _, r_none, _, _, info_none = env.step(to_action(np.zeros(6)))
    env.reset(seed=0)
    light_brake = np.array([0.05, 0.05, 0.05, 0.3, 0.1, 0.1])          # about 440 N
    _, r_brake, _, _, info_brake = env.step(to_action(light_brake))
    assert info_brake["pre_impact_pedal_force"] > 400.0
    # Not braking lowers the crash forces here, the braking penalty must outweigh that.
    assert info_none["reward_crash"] > info_brake["reward_crash"]
    bf = info_none["pre_impact_pedal_force"]
    assert bf < 100.0
    assert info_none["reward_braking"] == pytest.approx(-10.0 * (400.0 - bf) / (76.6 * 9.81),
                                                        rel=1e-12)
    assert r_none < r_brake


def test_posture_penalises_heel_distance_and_overbraking():
    """The posture and braking penalties written out (SPEC section 7 limits, BrakePosture-v0
    docstring): -5 (1 + e) per violated criterion, e = distance outside 0-0.30 m / 0.05 m for
    HD or (BF - 1200 N) / BW; braking -10 max(0, 400 N - BF) / BW.  On v0, whose postures the
    stimulations were chosen for (the rewards are every version's)."""
    bw = 76.6 * 9.81
    env = gym.make("BrakePosture-v0").unwrapped
    env.reset(seed=0)
    # the vasti alone push the foot up the toepan until the heel rests on it (HD about -6 mm)
    _, _, _, _, info = env.step(to_action(np.array([0, 0, 0, 0.6, 0, 0])))
    hd, bf = info["pre_impact_heel_distance"], info["pre_impact_pedal_force"]
    assert info["pre_impact_rejection_reasons"] == ("heel_distance",)
    assert hd < 0.0 and 400.0 < bf <= 1200.0
    assert info["reward_posture"] == pytest.approx(-5.0 * (1.0 + (0.0 - hd) / 0.05), rel=1e-12)
    assert info["reward_braking"] == 0.0
    # rectus femoris and soleus hold the heel about 0.18 m from the toepan; with the heel
    # distance limit at 0.10 m (no stimulation reaches 0.30 m in today's cabin) it is too far
    short = version_defaults("v0").replace(protocol={"max_heel_distance": 0.10})
    limited = gym.make("BrakePosture-v0", params=short).unwrapped
    limited.reset(seed=0)
    _, _, _, _, info = limited.step(to_action(np.array([0, 0, 1, 0, 0, 0.5])))
    hd, bf = info["pre_impact_heel_distance"], info["pre_impact_pedal_force"]
    assert info["pre_impact_rejection_reasons"] == ("heel_distance",)
    assert hd > 0.10 and bf <= 1200.0
    assert info["reward_posture"] == pytest.approx(-5.0 * (1.0 + (hd - 0.10) / 0.05), rel=1e-12)
    assert info["reward_braking"] == pytest.approx(-10.0 * max(0.0, 400.0 - bf) / bw,
                                                   rel=1e-12)
    env.reset(seed=0)
    _, _, _, _, info = env.step(to_action(np.ones(6)))                      # BF 1740 N
    hd, bf = info["pre_impact_heel_distance"], info["pre_impact_pedal_force"]
    assert info["pre_impact_rejection_reasons"] == ("pedal_force",)
    assert bf > 1200.0 and 0.0 <= hd <= 0.30
    assert info["reward_posture"] == pytest.approx(-5.0 * (1.0 + (bf - 1200.0) / bw), rel=1e-12)
    assert info["reward_braking"] == 0.0
    env.reset(seed=0)
    _, _, _, _, info = env.step(to_action(BRAKE))
    assert info["reward_posture"] == 0.0 and info["pre_impact_accepted"]
    bf = info["pre_impact_pedal_force"]
    assert info["reward_braking"] == pytest.approx(-10.0 * max(0.0, 400.0 - bf) / bw,
                                                   rel=1e-12, abs=1e-15)


def test_posture_context_constant_randomized_and_pinned():
    env = gym.make("BrakePosture-v1").unwrapped
    o1, _ = env.reset(seed=0)
    o2, _ = env.reset(seed=5)
    assert np.array_equal(o1, o2)
    np.testing.assert_allclose(o1, [0.4, 1.0, 1.0], rtol=1e-6)
    env = gym.make("BrakePosture-v1", randomize_context=True).unwrapped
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
    env = gym.make("BrakePosture-v1").unwrapped
    env.reset(seed=0, options={"delta_v": 14.0, "pulse_duration": 0.11})
    _, _, _, _, info = env.step(to_action(BRAKE))
    stim = np.clip((to_action(BRAKE).astype(np.float64) + 1.0) / 2.0, 0.0, 1.0)
    expected = brake_env.simulate_trial(stim, pulse=brake_env.half_sine_pulse(14.0, 0.11))
    assert info["peak_F_AJ"] == expected.peaks["F_AJ"]


SUMMARY_KEYS = ("u_glutei", "pedal_force", "heel_distance", "knee_angle", "accepted", "F_RF",
                "F_CF", "F_AJ", "t_F_AJ", "peak_dorsiflexion", "crashed", "unstable", "status",
                "predicted_F_RF", "predicted_F_CF", "predicted_F_AJ",
                "predicted_F_RF_negative", "predicted_F_CF_negative", "predicted_F_AJ_negative",
                "predicted_outside_domain", "calcaneal_fracture_risk",
                "ankle_injury_probability", "dorsiflexion_injury",
                "predicted_calcaneal_fracture_risk", "predicted_ankle_injury_probability",
                "episode_return")


def table4_by_hand(name: str, bf: float, hd: float, ka: float) -> float:
    """Eq. 2 of the publication with the Table 4 coefficients (N, m, deg)."""
    c = TABLE_4[name]
    return (c["a0"] + c["b1"] * bf + c["b2"] * hd + c["b3"] * ka + c["c12"] * bf * hd
            + c["c13"] * bf * ka + c["c23"] * hd * ka + c["c11"] * bf**2 + c["c22"] * hd**2
            + c["c33"] * ka**2)


def kuppa_by_hand(force_n: float) -> float:
    """Kuppa et al. (2001): P(AIS 2+) = 1 / (1 + exp(4.572 - 0.670 F)), F in kN."""
    return 1.0 / (1.0 + math.exp(4.572 - 0.670 * force_n / 1000.0))


def check_summary_against_the_publication(s: dict, knee_angle_rad: float) -> None:
    """The summary's prediction and risks against Table 4, the domain of validity, the Kuppa
    logistic and the injury thresholds of SPEC section 8, all written out here."""
    for key in SUMMARY_KEYS:
        assert key in s, key
    bf, hd, ka = s["pedal_force"], s["heel_distance"], s["knee_angle"]
    assert ka == math.degrees(knee_angle_rad)        # KA in deg, clinical = model convention
    for name in ("F_RF", "F_CF", "F_AJ"):
        raw = table4_by_hand(name, bf, hd, ka)
        assert s[f"predicted_{name}_negative"] is (raw < 0.0), name
        assert s[f"predicted_{name}"] == pytest.approx(max(raw, 0.0), rel=1e-12, abs=1e-9), name
    inside = 100.0 <= bf <= 1200.0 and -110.0 <= ka <= -40.0 and 0.0 <= hd <= 0.25
    assert s["predicted_outside_domain"] is (not inside)
    assert s["ankle_injury_probability"] == pytest.approx(kuppa_by_hand(s["F_AJ"]), rel=1e-12)
    assert s["predicted_ankle_injury_probability"] == pytest.approx(
        kuppa_by_hand(max(table4_by_hand("F_AJ", bf, hd, ka), 0.0)), rel=1e-12)
    assert s["calcaneal_fracture_risk"] is (s["F_RF"] >= 4000.0)
    assert s["predicted_calcaneal_fracture_risk"] is (
        max(table4_by_hand("F_RF", bf, hd, ka), 0.0) >= 4000.0)
    assert s["dorsiflexion_injury"] is (s["peak_dorsiflexion"] > 45.0)


@pytest.mark.parametrize("u", [
    BRAKE,                                    # inside the domain, F_CF predicted negative
    np.zeros(6),                              # BF ~3 N: outside the domain
    np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0]),  # heel off, dorsiflexion beyond 45 deg
    np.ones(6),                               # overbraking: large predictions
], ids=["brake", "relaxed", "vasti", "full"])
def test_posture_summary_prediction_and_risks_match_table4_and_kuppa_by_hand(u):
    env = gym.make("BrakePosture-v1").unwrapped
    env.reset(seed=0)
    _, _, _, _, info = env.step(to_action(u))
    s = info["summary"]
    assert s["crashed"] and not s["unstable"]
    check_summary_against_the_publication(s, env.core.trials.impact_state[0, 4])


def test_crash_summary_prediction_and_risks_match_table4_and_kuppa_by_hand():
    env = gym.make("BrakeCrash-v1").unwrapped
    _, _, info = run_crash(env, lambda k, o: to_action(BRAKE), seed=0,
                           options={"time_to_impact": 0.8})
    s = info["summary"]
    assert s["crashed"] and not s["unstable"]
    check_summary_against_the_publication(s, env.core.rows.impact_state[0, 4])


def test_posture_step_before_reset_raises():
    env = BrakePostureEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6, np.float32))


@pytest.mark.parametrize("bad", [np.full(6, np.nan), np.zeros(5), np.zeros((1, 6)), "brake",
                                 [0, 0, 0, np.inf, 0, 0], ["0.1"] * 6, [True] * 6,
                                 np.zeros(6, complex), None, [0.1, [0.2], 0, 0, 0, 0]])
@pytest.mark.parametrize("env_id", ["BrakePosture-v1", "BrakeCrash-v1"])
def test_bad_actions_raise_value_error(env_id, bad):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


@pytest.mark.parametrize("env_id", ["BrakePosture-v1", "BrakeCrash-v1"])
def test_reset_options_must_be_a_dict(env_id):
    env = gym.make(env_id).unwrapped
    with pytest.raises(ValueError, match=r"reset options must be a dict \(or None\), got \[1, 2\]"):
        env.reset(seed=0, options=[1, 2])


def test_crash_determinism_same_seed_same_trajectory():
    env = gym.make("BrakeCrash-v1").unwrapped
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


@pytest.mark.parametrize("env_id", ["BrakePosture-v1", "BrakeCrash-v1"])
def test_pickled_env_continues_identically(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=3)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, size=(300, 6)).astype(np.float32)
    steps = 0
    if env_id == "BrakeCrash-v1":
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
    env = gym.make("BrakeCrash-v1", tracking_weight=0.0, effort_weight=0.0, braking_weight=0.0,
                   posture_weight=0.0, calcaneal_weight=2.0, ankle_weight=0.5).unwrapped
    _, total, info = run_crash(env, lambda k, o: to_action(BRAKE), seed=0,
                               options={"time_to_impact": 0.6})
    s = info["summary"]
    bw = ModelParams().body.weight
    np.testing.assert_allclose(total, -(2.0 * s["F_CF"] + 0.5 * s["F_AJ"]) / bw, rtol=1e-12)
    assert s["crashed"] and not s["unstable"]


def test_crash_pinned_impact_time_and_window_length():
    # on v0, whose braking the assertions below were written for (the protocol is every version's)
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
            bf = info["pre_impact_pedal_force"]
            assert info["reward_braking"] == pytest.approx(
                -10.0 * max(0.0, 400.0 - bf) / (76.6 * 9.81), rel=1e-12, abs=1e-15)
            assert info["reward_posture"] == 0.0 and info["pre_impact_accepted"]
        elif impact_step is not None:
            assert info["reward_braking"] == 0.0 and info["reward_posture"] == 0.0
        if term:
            break
    assert impact_step == 51       # impact at 0.505 s falls inside the 51st 10 ms step
    # window: impact + 0.1 s pulse + 0.05 s margin = 0.655 s -> 66 steps, the last shortened
    assert n == 66
    assert info["time"] == pytest.approx(0.655, abs=1e-12)
    assert info["time_to_impact"] == pytest.approx(-0.15, abs=1e-12)


def test_crash_impact_time_is_random_in_range():
    env = gym.make("BrakeCrash-v1").unwrapped
    tti = [env.reset(seed=s)[1]["time_to_impact"] for s in range(30)]
    assert 0.5 <= min(tti) and max(tti) <= 1.5 and np.std(tti) > 0.15
    env = gym.make("BrakeCrash-v1", time_to_impact_range=(0.2, 0.3)).unwrapped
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
    """Per step before impact, tracking = -5 dt |BF - 400 N| / BW with BF the pedal force at
    the end of the step (written out); summed, braking near the target beats not braking."""
    bw = 76.6 * 9.81
    env = gym.make("BrakeCrash-v1").unwrapped

    def tracking(u: np.ndarray) -> float:
        env.reset(seed=0, options={"time_to_impact": 1.0})
        total = 0.0
        for _ in range(100):
            _, _, _, _, info = env.step(to_action(u))
            assert not info["impacted"]
            assert info["reward_tracking"] == pytest.approx(
                -5.0 * 0.01 * abs(info["pedal_force"] - 400.0) / bw, rel=1e-12, abs=1e-15)
            total += info["reward_tracking"]
        return total

    assert tracking(BRAKE) > tracking(np.zeros(6)) + 1.0


def test_crash_not_braking_is_worse_than_braking():
    env = gym.make("BrakeCrash-v1").unwrapped
    _, r_none, i_none = run_crash(env, lambda k, o: to_action(np.zeros(6)), seed=0,
                                  options={"time_to_impact": 1.0})
    _, r_brake, i_brake = run_crash(env, lambda k, o: to_action(BRAKE), seed=0,
                                    options={"time_to_impact": 1.0})
    assert i_none["summary"]["pedal_force"] < 50.0
    assert r_none < r_brake - 0.5


def test_crash_hidden_time_to_impact():
    env = gym.make("BrakeCrash-v1", observe_time_to_impact=False).unwrapped
    assert env.observation_space.shape == (35,)
    assert "time_to_impact" not in env.observation_names
    obs, _ = env.reset(seed=0)
    assert obs.shape == (35,)
    full = gym.make("BrakeCrash-v1").unwrapped
    o2, _ = full.reset(seed=0)
    assert np.array_equal(np.delete(o2, 34), obs)


def test_crash_unstable_integration_terminates_with_penalty_and_finite_obs():
    env = gym.make("BrakeCrash-v1", unstable_penalty=42.0).unwrapped
    obs, _ = env.reset(seed=0)
    protocol = env.core.protocol
    # The integrator gives up: "too many steps".
    env.core.protocol = protocol._replace(braking=protocol.braking._replace(max_steps=1))
    obs, r, term, trunc, info = env.step(to_action(BRAKE))
    assert term and info["unstable"]
    assert r == -42.0 and info["reward_unstable"] == -42.0
    assert np.all(np.isfinite(obs)) and obs in env.observation_space
    assert info["summary"]["unstable"] and "too many steps" in info["summary"]["status"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(to_action(BRAKE))


def test_posture_unstable_integration_is_flagged():
    env = gym.make("BrakePosture-v1").unwrapped
    setup = env.core.scenario.setup
    env.core.scenario.setup = dataclasses.replace(setup, protocol=setup.protocol._replace(
        braking=setup.protocol.braking._replace(max_steps=3)))
    env.reset(seed=0)
    obs, r, term, _, info = env.step(to_action(BRAKE))
    assert term and info["unstable"] and r == -100.0
    assert np.all(np.isfinite(obs))


def crash_outputs_by_hand(state: np.ndarray, diag: np.ndarray) -> np.ndarray:
    """(n, 5) F_RF, F_AT, F_CF, F_AJ (N) and ankle dorsiflexion (deg) of n states, from their
    components as SPEC section 7 defines them: the rearfoot force vector, the SEE forces of
    gastrocnemius and soleus, the shank axis (ankle to knee) from the joint angles, the force
    the shank exerts on the foot."""
    rear = diag[:, [D_REAR_X, D_REAR_Y]]
    f_at = diag[:, D_MUSCLE + 4] + diag[:, D_MUSCLE + 5]
    phi_shank = state[:, 2] + state[:, 3] + state[:, 4]      # HAT + hip + knee, absolute
    axis = np.column_stack([-np.sin(phi_shank), np.cos(phi_shank)])
    np.testing.assert_allclose(diag[:, [D_SHANK_UX, D_SHANK_UY]], axis, rtol=0, atol=1e-12)
    joint = diag[:, [D_JOINT_X, D_JOINT_Y]]
    return np.column_stack([
        np.hypot(rear[:, 0], rear[:, 1]), f_at,
        np.hypot(*(rear + f_at[:, None] * axis).T), np.hypot(*(joint - f_at[:, None] * axis).T),
        state[:, 5] * 180.0 / np.pi])


def hat_point(state: np.ndarray, local: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """World position and velocity (n, 2) of a point fixed in the HAT frame (SPEC section 0:
    HAT origin at the hip (q0, q1), absolute angle q2, counter-clockwise)."""
    th, w = state[:, 2], state[:, 11]
    c, s = np.cos(th), np.sin(th)
    r = np.column_stack([c * local[0] - s * local[1], s * local[0] + c * local[1]])
    vel = state[:, 9:11] + w[:, None] * np.column_stack([-r[:, 1], r[:, 0]])
    return state[:, 0:2] + r, vel


def knee_panel_depth_by_hand(state: np.ndarray, params: ModelParams) -> np.ndarray:
    """Depth (n,) of the deeper knee front beyond the knee bolster's line (m, negative in front
    of it), from SPEC section 0's kinematics: the thigh hangs from the hip at the absolute angle
    q2 + q_hip, counter-clockwise from straight down, and the knee front lies
    ``knee_point_offset`` beyond the knee joint on the thigh axis."""
    (ax, ay), (bx, by) = params.cabin.knee_bolster
    length = math.hypot(bx - ax, by - ay)
    normal = np.array([-(by - ay), bx - ax]) / length   # left of lower -> upper: the cabin side
    reach = params.body.thigh.length + params.contacts.knee_point_offset
    depths = []
    for hip_coordinate in (3, 6):
        phi = state[:, 2] + state[:, hip_coordinate]
        knee = state[:, 0:2] + reach * np.column_stack([np.sin(phi), -np.cos(phi)])
        depths.append(-((knee - [ax, ay]) @ normal))
    return np.maximum(*depths)


def restraint_forces_by_hand(state: np.ndarray, belt_state: np.ndarray, params: ModelParams,
                             prior_stretch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) lap and shoulder belt tensions and the total trunk-thigh force (N), SPEC sections
    4 and 10 written out, and (n, 2) where the belt values are exact: a belt is tension-only,
    T = k (L - L0) + s c dL/dt on its loading line, the damping's share s = min(1, k (L - L0) /
    onset) phasing it in over the first ``damping_onset_force`` of spring tension (L - L0
    rising through a new largest stretch
    of the recorded samples, ``prior_stretch`` (2,) the largest before them, updated in place)
    with k = F_ref / (strain L0) and c = 2 zeta sqrt(k m_HAT), clamped at T >= 0; below it
    the belt unloads along a steeper line from a largest stretch that the samples need not
    contain, so there T is only bounded by the loading line's value.
    Each trunk point presses on the upper surface of each thigh (offset anterior of the thigh
    axis, within the range along it from the hip, at most 3 offsets deep) with
    max(0, k p + c p_dot), stiffened beyond the stop depth."""
    b, c = params.belts, params.contacts
    out = np.zeros((len(state), 3))
    exact = np.zeros((len(state), 2), dtype=bool)
    for col, (anchor, point, strain, rest) in enumerate((
            (b.lap_anchor, b.lap_point, b.lap_strain_at_reference, belt_state[0]),
            (b.shoulder_anchor, b.shoulder_point, b.shoulder_strain_at_reference,
             belt_state[1]))):
        pos, vel = hat_point(state, point)
        d = np.asarray(anchor) - pos
        length = np.hypot(d[:, 0], d[:, 1])
        k = b.reference_force / (strain * rest)
        damping = 2.0 * b.damping_ratio * math.sqrt(k * params.body.hat.mass)
        rate = -np.sum(d * vel, axis=1) / length                   # dL/dt
        stretch = length - rest
        spring = k * stretch
        share = np.minimum(1.0, spring / b.damping_onset_force) if b.damping_onset_force else 1.0
        tension = spring + share * damping * rate
        out[:, col] = np.where((stretch > 0.0) & (tension > 0.0), tension, 0.0)
        # loading for sure where the stretch rises through the sample to a new maximum
        running = np.maximum.accumulate(np.maximum(stretch, prior_stretch[col]))
        before = np.concatenate([[prior_stretch[col]], running[:-1]])
        rising = np.concatenate([stretch[1:] >= stretch[:-1], [False]])
        exact[:, col] = (stretch >= before) & rising
        prior_stretch[col] = running[-1]
        offset = c.trunk_thigh_offset
    for local in c.trunk_points:
        pos, vel = hat_point(state, local)
        for hip_coord in (3, 6):
            phi = state[:, 2] + state[:, hip_coord]
            w = state[:, 11] + state[:, 9 + hip_coord]
            n = np.column_stack([np.cos(phi), np.sin(phi)])        # thigh frame +x, anterior
            d = pos - state[:, 0:2]                                 # from the hip
            along = -(-n[:, 1] * d[:, 0] + n[:, 0] * d[:, 1])       # toward the knee
            p = offset - np.sum(n * d, axis=1)
            thigh_vel = state[:, 9:11] + w[:, None] * np.column_stack([-d[:, 1], d[:, 0]])
            p_dot = -np.sum((vel - thigh_vel) * n, axis=1)
            excess = np.maximum(p - c.trunk_thigh_stop_depth, 0.0)
            force = (c.trunk_thigh_stiffness * p + c.trunk_thigh_damping * p_dot
                     + c.trunk_thigh_stop_stiffness * excess * (1.0 + (excess / 0.02) ** 2))
            on = ((p > 0.0) & (p <= 3.0 * offset) & (along >= c.trunk_thigh_range[0])
                  & (along <= c.trunk_thigh_range[1]) & (force > 0.0))
            out[:, 2] += np.where(on, force, 0.0)
    return out, exact


def test_crash_running_peaks_bound_the_recorded_crash_states():
    """The running peaks of BrakeCrash-v1 against the crash states the kernel records.

    With ``render_mode="rgb_array_list"`` every step records the integrator's accepted states
    at least dt / substeps apart (``core.rows.record_*``).  That recording and the peak tracker
    are separate consumers of the same accepted states, so:

    - the crash outputs of every recorded state, recomputed here from their components (rearfoot
      force, SEE forces, shank axis from the joint angles, joint force), equal the diagnostics:
      the diagnostics are SPEC section 7's formulas;
    - the running peak (``info["peak_*"]``, then the summary) is never below any recorded crash
      state: it is a maximum over the whole crash, kept across steps, not the last value;
    - it is within 2 % of the largest recorded value: it tracks these quantities (not others,
      not the pre-impact phase, which peaks elsewhere), only more finely than the recording;
    - each step's crash reward is exactly -(increase of the F_CF and F_AJ peaks) / BW.

    It cannot prove the peak between two recorded states is right (the recording is coarser
    than the integrator's steps); test_simulator checks convergence of the peaks.
    """
    bw = 76.6 * 9.81
    env = gym.make("BrakeCrash-v1", render_mode="rgb_array_list",
                   render_crash_substeps=25).unwrapped
    env.reset(seed=2, options={"time_to_impact": 0.3})
    params = env.params
    n_peaks = len(PEAK_NAMES)
    assert PEAK_NAMES[:5] == ("F_RF", "F_AT", "F_CF", "F_AJ", "peak_dorsiflexion")
    recorded_max = np.full(n_peaks, -np.inf)
    previous = np.full(n_peaks, -np.inf)
    crash_states = 0
    prior_stretch = np.zeros(2)
    while True:
        _, _, term, _, info = env.step(to_action(BRAKE))
        rows = env.core.rows
        peaks = np.array([info[f"peak_{name}"] for name in PEAK_NAMES])
        if not info["impacted"]:
            assert np.all(peaks == 0.0) and info["reward_crash"] == 0.0
            continue
        assert np.array_equal(peaks, rows.peaks[0])
        assert np.all(peaks >= previous)
        d_cf, d_aj = peaks[2] - max(previous[2], 0.0), peaks[3] - max(previous[3], 0.0)
        assert info["reward_crash"] == pytest.approx(-(d_cf + d_aj) / bw, rel=1e-12, abs=1e-15)
        previous = peaks
        n = int(rows.record_count[0])
        times = rows.record_time[0, :n]
        crash = times > rows.t_impact[0]       # the state at impact is also recorded pre-lock
        if crash.any():
            state = rows.record_state[0, :n][crash]
            diag = rows.record_diagnostics[0, :n][crash]
            forces = crash_outputs_by_hand(state, diag)
            np.testing.assert_allclose(forces[:, :4], diag[:, [D_F_RF, D_F_AT, D_F_CF, D_F_AJ]],
                                       rtol=1e-12, atol=1e-9)
            # the kinematic checks: torso pitch forward of vertical (deg), forward excursions of
            # the hip and of the shoulder belt's chest point since the impact state (m)
            impact = rows.impact_state[0][None, :]
            chest = hat_point(state, params.belts.shoulder_point)[0][:, 0]
            chest_at_impact = hat_point(impact, params.belts.shoulder_point)[0][0, 0]
            restraints, exact = restraint_forces_by_hand(state, rows.belt_state[0], params,
                                                         prior_stretch)
            simulated = diag[:, [D_LAP, D_SHOULDER, D_TRUNK_THIGH]]
            np.testing.assert_allclose(restraints[:, 2], simulated[:, 2], rtol=1e-9, atol=1e-6)
            for col in range(2):
                np.testing.assert_allclose(restraints[exact[:, col], col],
                                           simulated[exact[:, col], col], rtol=1e-9, atol=1e-6)
                assert np.all(simulated[:, col] <= restraints[:, col] * (1 + 1e-9) + 1e-6)
            restraints[:, :2] = np.where(exact, restraints[:, :2], simulated[:, :2])
            # the seat's resultant on the body, by the independent model's SPEC laws
            seat = np.array([np.hypot(*(totals["seat_pan"] + totals["seat_back"]))
                             for totals in (external_forces(y)[0] for y in state)])
            np.testing.assert_allclose(seat, np.hypot(diag[:, D_SEAT_X], diag[:, D_SEAT_Y]),
                                       rtol=1e-6, atol=1e-2)
            by_hand = np.column_stack([
                forces, -np.degrees(state[:, 2]), state[:, 0] - impact[0, 0],
                chest - chest_at_impact, restraints,
                diag[:, D_PENETRATION],       # deepest elements, checked by test_seated/contacts
                diag[:, D_SEAT_PENETRATION], knee_panel_depth_by_hand(state, params),
                np.hypot(diag[:, D_SEAT_X], diag[:, D_SEAT_Y]), diag[:, D_FOOT_PENETRATION]])
            assert by_hand.shape[1] == n_peaks
            assert np.all(by_hand <= peaks * (1 + 1e-12) + 1e-9), (by_hand.max(0), peaks)
            recorded_max = np.maximum(recorded_max, by_hand.max(0))
            crash_states += len(by_hand)
        if term:
            break
    assert crash_states > 140                  # 0.15 s of crash, steps of at most 1 ms
    s = info["summary"]
    final = np.array([s[name] for name in PEAK_NAMES])
    print("\n" + ", ".join(f"{name} {f:.4g} (recorded {r:.4g})"
                           for name, f, r in zip(PEAK_NAMES, final, recorded_max, strict=True)))
    assert np.array_equal(final, previous)
    assert np.all(final >= recorded_max - 1e-9)
    forces = [0, 1, 2, 3, 8, 9, 10]            # F_RF, F_AT, F_CF, F_AJ, belts, trunk-thigh
    np.testing.assert_allclose(final[forces], recorded_max[forces], rtol=0.02)
    np.testing.assert_allclose(final[[4, 5]], recorded_max[[4, 5]], atol=0.2)        # deg
    np.testing.assert_allclose(final[[6, 7, 11, 13]], recorded_max[[6, 7, 11, 13]],
                               atol=1e-3)                                            # m
    assert -0.25 < final[13] < -0.05          # a braced driver's knees stay clear of the panel
    assert final[2] > 1000.0 and final[3] > 1000.0
    assert final[8] > 1000.0 and final[9] > 1000.0       # the belts hold the torso
    for name in PEAK_NAMES:
        assert 0.0 <= s[f"t_{name}"] <= 0.15 + 1e-9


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
        BrakePostureEnv(params=[("body", {})])
