"""Property-based fuzzing of the environments on the raw kernel state, not on the observation.

The observation is cleaned of NaN and clipped to its box before it is returned, so checking it
for finiteness proves nothing.  These tests read what the kernels hold instead
(``env.unwrapped.core.rows`` of BrakeCrash-v0, ``env.unwrapped.core.trials`` of
BrakePosture-v0) after every step of structured action sequences drawn by hypothesis (constant
actions, bang-bang switching, random walks, held corners of the box, far out-of-box values) and
assert:

- the full state (30,) is finite and the integrator status is 0, or, if the integration failed,
  that the episode ended there with ``info["unstable"]``, reward = -penalty and the other terms 0;
- the reward is finite and is the sum of the ``reward_*`` info terms; the effort term is
  -w dt mean(u^2) of the commanded stimulation and the stimulation reaching the muscles is the
  one commanded ``neural_delay`` earlier (both recomputed here);
- the raw (pre-clip) observation lies inside the documented physical range where physics says
  it must (positions and angles, activations in [floor, 1], non-negative muscle and pedal forces,
  the crash pulse's acceleration only after impact, the clock), and the returned observation is
  exactly that raw vector scaled and clipped with the table of the BrakeCrash-v0 docstring
  (written out here).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import brake_env.envs  # noqa: F401
from brake_env.envs.closed_loop import END_TOLERANCE
from brake_env.simulator.derivative import (
    D_ACCEL,
    D_ACTIVATION,
    D_BF,
    D_F_AJ,
    D_F_AT,
    D_F_CF,
    D_F_RF,
    D_HD,
    D_MUSCLE,
    N_STATE,
)

DT = 0.01
U_MIN = 0.005
FMAX = np.array([1705.0, 1770.0, 663.0, 7403.0, 1639.0, 3883.0])
BODY_WEIGHT = 76.6 * 9.81
HALF_SINE_PEAK = math.pi * (61.5 / 3.6) / (2 * 0.100)   # m/s^2, about 27 g
CRASH_TERMS = ("tracking", "crash", "effort", "braking", "posture", "unstable")
POSTURE_TERMS = ("crash", "braking", "posture", "unstable")

# The observation table of the BrakeCrash-v0 docstring: (offset, multiplier, low, high) per raw
# entry; obs = clip((raw - offset) x multiplier, low, high).
OBS_TABLE = np.array(
    [(-0.8, 10.0, -10.0, 10.0), (0.25, 10.0, -10.0, 10.0)]
    + [(0.0, 1.0, -5.0, 5.0)] * 7
    + [(0.0, 0.1, -10.0, 10.0)] * 9
    + [(0.0, 1.0, 0.0, 1.0)] * 6
    + [(0.0, 1.0 / f, 0.0, 10.0) for f in FMAX]
    + [(0.0, 1e-3, 0.0, 20.0), (0.0, 10.0, -5.0, 5.0), (0.0, 0.01, -10.0, 10.0),
       (0.0, 1.0, 0.0, 10.0), (0.0, 1.0, -1.0, 10.0), (0.0, 1e-3, 0.0, 2.0)])
OFFSET, MULT, LOW, HIGH = OBS_TABLE.T
PHYS_LOW, PHYS_HIGH = OFFSET + LOW / MULT, OFFSET + HIGH / MULT
Q, QD, ACT, FORCE, PEDAL, HD, ACCEL, TIME, TTI, TARGET = (
    slice(0, 9), slice(9, 18), slice(18, 24), slice(24, 30), 30, 31, 32, 33, 34, 35)

# ---- strategies --------------------------------------------------------------------------

EXTREMES = st.sampled_from([-1.0, 0.0, 1.0, -1.0 + 1e-7, 1.0 - 1e-7, -0.999, 0.999])
COMPONENT = st.one_of(EXTREMES, st.floats(-1.0, 1.0, width=32),
                      st.floats(-1e6, 1e6, allow_nan=False, width=32))
ACTION = st.lists(COMPONENT, min_size=6, max_size=6).map(lambda v: np.array(v, np.float32))
CORNER = st.lists(st.sampled_from([-1.0, 1.0]), min_size=6, max_size=6).map(
    lambda v: np.array(v, np.float32))
MAX_STEPS = 200


@st.composite
def action_sequences(draw) -> tuple[str, np.ndarray]:
    """(kind, actions (MAX_STEPS, 6) float32) of one of the structured kinds."""
    kind = draw(st.sampled_from(["constant", "bang_bang", "random_walk", "corners", "any"]))
    if kind == "constant":
        acts = np.repeat(draw(st.one_of(CORNER, ACTION))[None], MAX_STEPS, 0)
    elif kind == "bang_bang":
        a, b = draw(CORNER), draw(CORNER)
        period = draw(st.integers(1, 12))
        k = np.arange(MAX_STEPS)
        acts = np.where(((k // period) % 2 == 0)[:, None], a, b)
    elif kind == "random_walk":
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        sigma = draw(st.sampled_from([0.05, 0.2, 0.5]))
        start = draw(st.lists(st.floats(-1, 1), min_size=6, max_size=6))
        walk = np.asarray(start) + np.cumsum(rng.normal(0.0, sigma, (MAX_STEPS, 6)), axis=0)
        acts = np.clip(walk, -1.0, 1.0)
    elif kind == "corners":
        held = draw(st.lists(st.tuples(CORNER, st.integers(1, 40)), min_size=1, max_size=6))
        rows = [np.repeat(c[None], n, 0) for c, n in held]
        acts = np.concatenate(rows)
        acts = np.concatenate([acts] * (MAX_STEPS // len(acts) + 1))[:MAX_STEPS]
    else:
        cycle = draw(st.lists(ACTION, min_size=1, max_size=8))
        acts = np.array([cycle[k % len(cycle)] for k in range(MAX_STEPS)])
    return kind, acts.astype(np.float32)


_ENVS: dict[str, gym.Env] = {}


def env(env_id: str, **kwargs) -> gym.Env:
    key = env_id + repr(sorted(kwargs.items()))
    if key not in _ENVS:
        _ENVS[key] = gym.make(env_id, **kwargs).unwrapped
    return _ENVS[key]


def stimulation(action: np.ndarray) -> np.ndarray:
    """u = clip((a + 1) / 2, 0, 1), written out."""
    return np.clip((np.asarray(action, np.float64) + 1.0) / 2.0, 0.0, 1.0)


# ---- BrakeCrash-v0 -----------------------------------------------------------------------


def raw_observation(e, info: dict) -> np.ndarray:
    """The observation before scaling and clipping, rebuilt from the kernel's rows."""
    r = e.core.rows
    d = r.diagnostics[0]
    raw = np.empty(36)
    raw[0:18] = r.state[0, 0:18]
    raw[ACT] = d[D_ACTIVATION:D_ACTIVATION + 6]
    raw[FORCE] = d[D_MUSCLE:D_MUSCLE + 6]
    raw[PEDAL], raw[HD], raw[ACCEL] = d[D_BF], d[D_HD], d[D_ACCEL]
    # The kernel's clock: braking onset at 2 s, the end of the last step (the end of the window
    # once the episode has run to it).
    t = 2.0 + r.step[0] * DT
    if r.done[0] and t >= r.t_end[0] - END_TOLERANCE:
        t = r.t_end[0]
    raw[TIME], raw[TTI], raw[TARGET] = t - 2.0, r.t_impact[0] - t, r.target[0]
    assert raw[TIME] == pytest.approx(info["time"], abs=1e-12)
    assert raw[TTI] == pytest.approx(info["time_to_impact"], abs=1e-12)
    return raw


def check_crash_step(e, k: int, tti: float, delay_steps: int, commanded: list[np.ndarray],
                     obs, reward, term, trunc, info) -> None:
    r = e.core.rows
    penalty = e.core.weights.unstable_penalty
    assert not trunc
    assert r.state.shape == (1, N_STATE)
    # The state stays finite even when the integration fails (the last accepted state).
    assert np.all(np.isfinite(r.state[0])), r.state[0]
    assert np.all(np.isfinite(r.diagnostics[0]))
    assert obs.dtype == np.float32 and e.observation_space.contains(obs)
    assert math.isfinite(reward)
    terms = {name: info[f"reward_{name}"] for name in CRASH_TERMS}
    assert reward == pytest.approx(sum(terms.values()), rel=1e-12, abs=1e-15)
    if r.status[0] != 0:
        assert term and info["unstable"] and r.done[0]
        assert reward == -penalty and terms["unstable"] == -penalty
        assert all(v == 0.0 for name, v in terms.items() if name != "unstable")
        summary = info["summary"]
        assert summary["unstable"] and not summary["crashed"]
        assert summary["status"].split(": ")[1] in ("non-finite or singular state",
                                                     "step size underflow", "too many steps")
        return
    assert not info["unstable"] and terms["unstable"] == 0.0
    # Clock: k + 1 control steps since onset, the last one ending on the window's end (cut
    # short, or stretched by at most 10 ns rather than followed by a step of a few ns).
    t_end = tti + 0.100 + 0.05
    assert term == ((k + 1) * DT >= t_end - END_TOLERANCE)
    assert info["time"] == pytest.approx(t_end if term else (k + 1) * DT, abs=1e-12)
    # Effort of the commanded stimulation; the one reaching the muscles is delay_steps old.
    u = stimulation(commanded[k])
    step_length = info["time"] - k * DT
    assert terms["effort"] == pytest.approx(-0.1 * step_length * np.mean(u * u), rel=1e-9,
                                            abs=1e-15)
    j = k - delay_steps
    applied = stimulation(commanded[j]) if j >= 0 else np.full(6, U_MIN)
    assert np.array_equal(info["stimulation"], applied)
    # Sign and timing of the other terms.
    impacted = info["impacted"]
    if abs(tti - info["time"]) > 1e-9:   # impact inside the step: it has happened by its end
        assert impacted == (tti < info["time"])
    assert terms["tracking"] <= 0.0 and terms["crash"] <= 0.0
    assert terms["braking"] <= 0.0 and terms["posture"] <= 0.0
    if not impacted:
        assert terms["crash"] == terms["braking"] == terms["posture"] == 0.0
    # The raw observation: physically bounded entries inside the documented range.
    raw = raw_observation(e, info)
    assert np.all(np.isfinite(raw))
    for part in (Q, ACT, FORCE, PEDAL, ACCEL, TIME, TTI, TARGET):
        assert np.all(PHYS_LOW[part] <= raw[part]) and np.all(raw[part] <= PHYS_HIGH[part]), \
            (part, raw[part])
    if not impacted:   # before the crash the body moves slowly
        assert np.all(np.abs(raw[QD]) <= PHYS_HIGH[QD]), raw[QD]
    assert np.all(raw[ACT] >= U_MIN) and np.all(raw[ACT] <= 1.0 + 1e-9)
    assert np.all(raw[FORCE] >= 0.0) and raw[PEDAL] >= 0.0
    if impacted:
        assert -HALF_SINE_PEAK * (1 + 1e-9) <= raw[ACCEL] <= 0.0
    else:
        assert raw[ACCEL] == 0.0
    assert raw[TTI] == pytest.approx(tti - info["time"], abs=1e-9)
    assert raw[TARGET] == 400.0
    # The observation is exactly that raw vector, scaled and clipped.
    expected = np.clip((raw - OFFSET) * MULT, LOW, HIGH).astype(np.float32)
    np.testing.assert_array_equal(obs, expected)


def run_crash_episode(e, acts: np.ndarray, tti: float, delay: float, seed: int,
                      fail_at: int | None = None) -> tuple[dict, float]:
    """Run one episode of the drawn actions, checking every step; (last info, return)."""
    obs, info = e.reset(seed=seed, options={"time_to_impact": tti})
    assert np.all(np.isfinite(e.core.rows.state[0])) and e.core.rows.status[0] == 0
    np.testing.assert_array_equal(
        obs, np.clip((raw_observation(e, info) - OFFSET) * MULT, LOW, HIGH).astype(np.float32))
    delay_steps = math.floor(delay / DT + 1e-9)
    protocol = e.core.protocol
    commanded: list[np.ndarray] = []
    total = 0.0
    try:
        for k in range(MAX_STEPS):
            if k == fail_at:   # the integrator gives up after one step: "too many steps"
                e.core.protocol = protocol._replace(
                    braking=protocol.braking._replace(max_steps=1),
                    crash=protocol.crash._replace(max_steps=1))
            commanded.append(acts[k])
            out = e.step(acts[k])
            check_crash_step(e, k, tti, delay_steps, commanded, *out)
            total += out[1]
            if k == fail_at:
                assert out[4]["unstable"] and out[2]
            if out[2]:
                return out[4], total
    finally:
        e.core.protocol = protocol
    raise AssertionError("episode did not end")


@settings(max_examples=60, deadline=None)
@given(seq=action_sequences(), seed=st.integers(0, 2**31 - 1),
       tti=st.one_of(st.floats(0.0, 1.5), st.sampled_from([0.0, 0.005, 0.01, 0.3, 1.0, 1.5])),
       delay=st.sampled_from([0.0, 0.013, 0.03]))
def test_crash_action_sequences_keep_the_state_finite_and_rewards_consistent(seq, seed, tti,
                                                                             delay):
    """Whole episodes, crash included, with the raw state checked after every step."""
    kind, acts = seq
    e = env("BrakeCrash-v0", neural_delay=delay)
    info, total = run_crash_episode(e, acts, tti, delay, seed)
    s = info["summary"]
    assert s["crashed"] and not s["unstable"], (kind, s["status"])
    r = e.core.rows
    assert np.all(np.isfinite(r.peaks[0])) and np.all(r.peaks[0, :4] >= 0.0)
    for k, name in enumerate(("F_RF", "F_AT", "F_CF", "F_AJ", "peak_dorsiflexion")):
        assert s[name] == r.peaks[0, k]
    assert s["episode_return"] == pytest.approx(total, rel=1e-12, abs=1e-12)
    assert s["episode_length"] == round((tti + 0.15) / DT + 0.5 - 1e-6)   # ceil


@settings(max_examples=20, deadline=None)
@given(seq=action_sequences(), seed=st.integers(0, 1000), tti=st.floats(0.0, 0.1),
       fail_at=st.integers(0, 14))
def test_crash_failed_integration_ends_the_episode_with_the_penalty(seq, seed, tti, fail_at):
    """Force the integrator to give up at a drawn step (before or during the crash): the
    episode ends there, flagged, with a finite state and observation and only the penalty."""
    _, acts = seq
    e = env("BrakeCrash-v0", neural_delay=0.0, unstable_penalty=42.0)
    info, total = run_crash_episode(e, acts, tti, 0.0, seed, fail_at=fail_at)
    assert info["unstable"] and e.core.rows.status[0] == 3     # STATUS_MAX_STEPS
    phase = "crash" if info["impacted"] else "braking"
    assert info["summary"]["status"] == f"{phase}: too many steps"
    assert math.isnan(info["summary"]["F_AJ"])
    assert info["summary"]["episode_return"] == pytest.approx(total, rel=1e-12, abs=1e-12)


@settings(max_examples=4, deadline=None)
@given(value=st.sampled_from([0.0, 1.0, 0.5]), seed=st.integers(0, 1000))
def test_raw_box_boundary_actions(value, seed):
    """The raw [0, 1] box: u = a, its faces and centre."""
    e = env("BrakeCrash-v0", raw_stimulation=True, neural_delay=0.0)
    e.reset(seed=seed, options={"time_to_impact": 0.05})
    action = np.full(6, value, np.float32)
    for k in range(MAX_STEPS):
        obs, reward, term, _, info = e.step(action)
        r = e.core.rows
        assert np.all(np.isfinite(r.state[0])) and r.status[0] == 0
        assert reward == pytest.approx(sum(info[f"reward_{n}"] for n in CRASH_TERMS),
                                       rel=1e-12, abs=1e-15)
        assert np.array_equal(info["stimulation"], np.full(6, float(value)))
        assert info["reward_effort"] == pytest.approx(
            -0.1 * (info["time"] - k * DT) * value**2, rel=1e-9, abs=1e-15)
        if term:
            break
    assert term and info["summary"]["crashed"]


# ---- BrakePosture-v0 ---------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(action=st.one_of(CORNER, ACTION), seed=st.integers(0, 2**31 - 1))
def test_posture_any_action_keeps_the_trial_finite(action, seed):
    e = env("BrakePosture-v0")
    e.reset(seed=seed)
    obs, reward, term, trunc, info = e.step(action)
    assert term and not trunc
    t = e.core.trials
    assert t.braking_status[0] == 0 and t.crash_status[0] == 0 and t.crashed[0]
    assert not info["unstable"]
    for array in (t.state[0], t.impact_state[0], t.impact_diagnostics[0], t.peaks[0],
                  t.belt_state[0]):
        assert np.all(np.isfinite(array))
    assert np.all(t.peaks[0, :4] >= 0.0) and np.all(t.belt_state[0] > 0.0)
    np.testing.assert_array_equal(t.stimulation[0], np.maximum(stimulation(action), U_MIN))
    assert math.isfinite(reward)
    terms = {name: info[f"reward_{name}"] for name in POSTURE_TERMS}
    assert reward == pytest.approx(sum(terms.values()), rel=1e-12, abs=1e-15)
    assert terms["unstable"] == 0.0
    # The crash term from the peaks, written out: -(F_CF + F_AJ) / BW.
    assert terms["crash"] == pytest.approx(
        -(t.peaks[0, 2] + t.peaks[0, 3]) / BODY_WEIGHT, rel=1e-12)
    # The braking term: -10 max(0, 400 - BF) / BW at impact.
    bf = t.impact_diagnostics[0, D_BF]
    assert bf >= 0.0
    assert terms["braking"] == pytest.approx(-10.0 * max(0.0, 400.0 - bf) / BODY_WEIGHT,
                                             rel=1e-12, abs=1e-15)
    assert info["pre_impact_pedal_force"] == bf
    # Peaks are maxima over the crash: at least the value at impact (the first crash state).
    d = t.impact_diagnostics[0]
    for k, col in enumerate((D_F_RF, D_F_AT, D_F_CF, D_F_AJ)):
        assert info[f"peak_{('F_RF', 'F_AT', 'F_CF', 'F_AJ')[k]}"] == t.peaks[0, k] >= d[col]
    assert obs.dtype == np.float32 and e.observation_space.contains(obs)


@settings(max_examples=10, deadline=None)
@given(bad=st.one_of(
    st.lists(st.floats(allow_nan=True), min_size=6, max_size=6).filter(
        lambda v: not np.all(np.isfinite(v))),
    st.lists(st.floats(-1, 1), min_size=0, max_size=12).filter(lambda v: len(v) != 6)))
def test_nan_or_misshaped_actions_raise_value_error(bad):
    for env_id in ("BrakePosture-v0", "BrakeCrash-v0"):
        e = env(env_id)
        e.reset(seed=0)
        with pytest.raises(ValueError, match="action"):
            e.step(np.array(bad, dtype=np.float64))


@pytest.mark.parametrize("tti, steps", [(1e-9, 15), (0.0, 15), (2e-8, 16), (0.005, 16)])
def test_a_window_ending_nanoseconds_after_a_step_takes_no_extra_step(tti, steps):
    """The case the fuzzing above found: a crash window that ends 1 ns after a control step's
    end.  That step ends the episode on the window's end; it is not followed by a 1 ns step.
    A window 20 ns (or 5 ms) past the step still gets its own last, short step."""
    e = env("BrakeCrash-v0", neural_delay=0.0)
    e.reset(seed=0, options={"time_to_impact": tti})
    term, taken = False, 0
    while not term and taken < 40:
        _, _, term, _, info = e.step(np.zeros(6, np.float32))
        taken += 1
    assert term and taken == steps and info["summary"]["episode_length"] == steps
    assert info["time"] == pytest.approx(tti + 0.15, abs=1e-15)
