"""The integrator's end evaluation, reused by the next control interval (EndEvaluation)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import brake_env  # noqa: F401  (registers the environments)
from brake_env.envs import BrakeCrashVectorEnv
from brake_env.params import ModelParams
from brake_env.simulator.derivative import IQD


def _episode(forget: bool, seed: int = 3, perturb_at: int | None = None, **kwargs):
    """A random-action BrakeCrash-v0 episode: everything it returns, its final state and its
    derivative evaluations.  ``forget`` invalidates the kept evaluation before every step;
    ``perturb_at`` nudges a velocity by 1e-9 rad/s before that step."""
    env = gym.make("BrakeCrash-v0", **kwargs).unwrapped
    rows = env.core.rows
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    k = 0
    while True:
        if forget:
            rows.end_evaluation.valid[:] = False
        if perturb_at == k:
            rows.state[0, IQD + 4] += 1e-9
        obs, reward, terminated, truncated, info = env.step(
            rng.uniform(-1, 1, 6).astype(np.float32))
        out += [obs, np.array([reward]),
                np.array([v for v in info.values() if np.isscalar(v)], dtype=float)]
        k += 1
        if terminated or truncated:
            break
    values = np.concatenate([np.ravel(x).astype(float) for x in out])
    return values, rows.state[0].copy(), int(rows.evaluations[0]), k


def test_reuse_is_bit_identical_and_saves_one_evaluation_per_pre_impact_step():
    kept, state_kept, evals_kept, steps = _episode(forget=False)
    fresh, state_fresh, evals_fresh, _ = _episode(forget=True)
    assert np.array_equal(kept, fresh)
    assert np.array_equal(state_kept, state_fresh)
    # Every step after the first starts where the last ended: at least the pre-impact ones
    # (most of an episode) reuse, some crash steps too (belt history unchanged).
    assert evals_fresh - evals_kept >= steps // 2
    assert evals_fresh - evals_kept <= steps - 1


def test_a_changed_state_is_evaluated_afresh():
    kept, _, evals_kept, _ = _episode(forget=False, perturb_at=20)
    fresh, _, evals_fresh, _ = _episode(forget=True, perturb_at=20)
    unperturbed, _, _, _ = _episode(forget=False)
    assert np.array_equal(kept, fresh)
    assert not np.array_equal(kept, unperturbed)
    assert evals_kept < evals_fresh


def test_without_activation_dynamics_nothing_is_reused():
    # The stimulation then drives the muscle forces directly: the kept evaluation is stale.
    params = ModelParams().replace(muscles={"activation_dynamics": False})
    kept, _, evals_kept, _ = _episode(forget=False, params=params)
    fresh, _, evals_fresh, _ = _episode(forget=True, params=params)
    assert np.array_equal(kept, fresh)
    assert evals_kept == evals_fresh


@pytest.mark.parametrize("neural_delay", [0.0, 0.025])
def test_reuse_with_other_delays(neural_delay):
    kept, _, evals_kept, _ = _episode(forget=False, neural_delay=neural_delay)
    fresh, _, evals_fresh, _ = _episode(forget=True, neural_delay=neural_delay)
    assert np.array_equal(kept, fresh)
    assert evals_kept < evals_fresh


@pytest.mark.parametrize("autoreset_mode", ["NextStep", "SameStep"])
def test_vector_env_with_autoresets_on_two_threads_is_bit_identical(autoreset_mode):
    """Rows on two threads, each through several autoresets (reset_row forgets the kept
    evaluation): every step's results and row state compared as bytes."""
    def run(forget):
        env = BrakeCrashVectorEnv(num_envs=4, num_threads=2, autoreset_mode=autoreset_mode,
                                  time_to_impact_range=(0.2, 0.4))
        rows = env.core.rows
        rng = np.random.default_rng(7)
        obs, _ = env.reset(seed=7)
        trace = [obs.tobytes()]
        for _ in range(150):
            if forget:
                rows.end_evaluation.valid[:] = False
            obs, reward, terminated, truncated, _ = env.step(
                rng.uniform(-1, 1, (4, 6)).astype(np.float32))
            r = env.core.rows
            trace.append(b"".join(x.tobytes() for x in (
                obs, reward, terminated, truncated, r.state, r.diagnostics, r.belt_state,
                r.peaks, r.step_size, r.status)))
        env.close()
        return trace, env.core.rows.evaluations.sum()

    kept, evals_kept = run(forget=False)
    fresh, evals_fresh = run(forget=True)
    assert kept == fresh
    assert evals_kept < evals_fresh
