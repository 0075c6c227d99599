"""The least-effort stimulation that brakes at 400 N (publication Fig. 1, SPEC section 10):
it brakes at 400 N on an independent simulation, and no sampled stimulation that brakes at
400 N costs less.  About 35 s (one optimisation plus ~1500 braking trials on one core)."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from agents.least_effort import POSTURE_NAMES, least_effort_stimulation
from brake_env import MUSCLE_NAMES, ModelParams, simulate_trial, simulate_trials

TARGET = 400.0
N_DIRECTIONS = 30
SEED = 20040401
GRID = 20
LOCAL_RTOL = 3e-3
"""Tolerance of the neighbourhood test: three times the ~1e-3 to which BF's roughness lets a
sum of squares on the constraint be known (the global sample uses the brief's 1e-3)."""


@pytest.fixture(scope="module")
def optimum():
    return least_effort_stimulation(TARGET)


def _pedal_force(u):
    return simulate_trial(u, crash="none").pre_impact["pedal_force"]


def _cheapest_on_ray(d):
    """The first s in (0, 1 / max d] with BF(s d) = TARGET (grid scan, then brentq), or None."""
    s = np.linspace(0.0, 1.0 / d.max(), GRID + 1)[1:]
    bf = simulate_trials(np.outer(s, d), crash="none", workers=1)["pedal_force"].to_numpy()
    f = bf - TARGET
    if f[0] >= 0.0:
        return None  # never happens for 400 N: the first grid point brakes at under 60 N
    for k in range(GRID - 1):
        if f[k] < 0.0 <= f[k + 1]:
            return brentq(lambda x: _pedal_force(x * d) - TARGET, s[k], s[k + 1], xtol=1e-7)
    return None


def test_brakes_at_target_on_an_independent_simulation(optimum):
    u = np.array(optimum.stimulation)
    assert u.shape == (len(MUSCLE_NAMES),)
    assert np.all((u >= 0.0) & (u <= 1.0))
    trial = simulate_trial(u, crash="none")
    assert not trial.unstable
    assert abs(trial.pre_impact["pedal_force"] - TARGET) <= 5.0
    assert abs(optimum.pedal_force - TARGET) <= 1.0
    assert optimum.sum_of_squares == pytest.approx(float(u @ u), rel=1e-12)
    for name in POSTURE_NAMES:
        assert optimum.posture[name] == trial.pre_impact[name], name
    assert optimum.params_hash == ModelParams().hash


def test_no_sampled_stimulation_braking_at_target_costs_less(optimum):
    floor = ModelParams().muscles.min_stimulation
    rng = np.random.default_rng(SEED)
    directions = [rng.random(len(MUSCLE_NAMES)) for _ in range(N_DIRECTIONS)]
    directions += list(np.eye(len(MUSCLE_NAMES)))
    costs = []
    for d in directions:
        s = _cheapest_on_ray(d)
        if s is None:
            continue  # this direction cannot brake at 400 N inside [0, 1]^6
        # The model raises stimulations below the floor to it: count what the muscles receive.
        u = np.maximum(s * d, floor)
        costs.append(float(u @ u))
        assert u @ u >= optimum.sum_of_squares * (1.0 - 1e-3), (d.tolist(), s, u @ u)
    # Enough of the sample reaches 400 N, and it would catch an unoptimised answer: the
    # uniform stimulation that brakes at 400 N costs more than the best sampled one.
    assert len(costs) >= 10
    s_uniform = _cheapest_on_ray(np.ones(len(MUSCLE_NAMES)))
    assert s_uniform is not None
    assert min(costs) < len(MUSCLE_NAMES) * s_uniform**2


def test_no_nearby_stimulation_braking_at_target_costs_noticeably_less(optimum):
    # Random directions in [0, 1]^6 land far from the optimum (their cheapest 400 N points cost
    # nearly twice as much); rays through perturbations of the optimum by +/-10 % and +/-30 % per
    # muscle test that it is a local minimum on the constraint, up to BF's roughness (0.2-0.6 N
    # at 400 N, so a sum of squares on the constraint is known to ~1e-3 relative).
    floor = ModelParams().muscles.min_stimulation
    u_opt = np.array(optimum.stimulation)
    rng = np.random.default_rng(SEED + 1)
    for spread in (0.1,) * 6 + (0.3,) * 8:
        d = np.maximum(u_opt * (1.0 + spread * (2.0 * rng.random(len(MUSCLE_NAMES)) - 1.0)),
                       floor)
        s = _cheapest_on_ray(d)
        assert s is not None, d.tolist()
        u = np.maximum(s * d, floor)
        assert u @ u >= optimum.sum_of_squares * (1.0 - LOCAL_RTOL), (d.tolist(), s, u @ u)


@pytest.mark.parametrize("bad", [-400.0, 0.0, math.nan, math.inf, -math.inf, "lots", None])
def test_bad_target_raises_naming_the_argument(bad):
    with pytest.raises(ValueError, match="target_pedal_force"):
        least_effort_stimulation(bad)


def test_target_below_the_relaxed_pedal_force_raises():
    with pytest.raises(ValueError, match="target_pedal_force"):
        least_effort_stimulation(0.5)
