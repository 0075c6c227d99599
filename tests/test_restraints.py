"""Restraints and body contacts that hold a torso (SPEC section 10, restraints.md): damped belts
dissipate, the hardin2004 preset keeps the publication's lossless springs, and the trunk-thigh
contact keeps the HAT from passing through the thighs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from brake_env import half_sine_pulse, simulate_trial
from brake_env.model.contacts import belt_force
from brake_env.params import RESTRAINT_PRESETS, ModelParams
from brake_env.simulator.derivative import DIAG_NAMES, compile_model

HAT_MASS = 0.678 * 76.6


def _cycle_work(stiffness: float, damping: float) -> tuple[float, float]:
    """Work (J) done on a belt stretched by 0.1 m at 1 m/s and released at the same speed:
    (stored while loading, returned while unloading), by the trapezoidal rule."""
    rest = 0.5
    steps = 2000
    stretch = np.linspace(0.0, 0.1, steps)

    def tension(e: float, rate: float) -> float:
        # point on the x axis, anchor at the origin, moving away (rate > 0) or back
        return belt_force(rest + e, 0.0, rate, 0.0, 0.0, 0.0, rest, stiffness, damping)[2]

    loading = [tension(e, 1.0) for e in stretch]
    unloading = [tension(e, -1.0) for e in stretch]
    return float(np.trapezoid(loading, stretch)), float(np.trapezoid(unloading, stretch))


def test_damped_belt_returns_less_energy_than_it_stored():
    k = 23000.0
    c = 2.0 * 0.3 * math.sqrt(k * HAT_MASS)
    stored, returned = _cycle_work(k, c)
    spring = 0.5 * k * 0.1 ** 2
    assert stored > spring and returned < spring
    assert returned < 0.5 * stored          # at 1 m/s the 0.3-critical damper dissipates most
    lossless_in, lossless_out = _cycle_work(k, 0.0)
    assert lossless_in == pytest.approx(spring, rel=1e-6)
    assert lossless_out == pytest.approx(lossless_in, rel=1e-12)


def test_hardin2004_preset_is_the_publications_lossless_spring():
    params = ModelParams().with_restraints("hardin2004")
    assert params.belts.damping_ratio == 0.0
    assert params.contacts.trunk_thigh_stiffness == 0.0
    model = compile_model(params)
    assert model.trunk_points.shape == (0, 2)
    # the state derivative's belt law: k = 11120 / (strain L0), F = k (L - L0), no rate term
    from brake_env.simulator.derivative import D_LAP, D_SHOULDER, evaluate
    from brake_env.simulator.seated import initial_state

    y = initial_state(params)
    y[9:18] = np.linspace(-2.0, 2.0, 9)          # fast motion: a damper would show
    th = y[2]
    point = np.array([y[0] + math.cos(th) * 0.11 - math.sin(th) * 0.30,
                      y[1] + math.sin(th) * 0.11 + math.cos(th) * 0.30])
    length = float(np.linalg.norm(np.array([-1.10, 0.95]) - point))
    rest = length / 1.5
    _, diag, ok = evaluate(y, np.full(6, 0.005), params, belt_rest=(0.0, rest))
    assert ok and diag[D_LAP] == 0.0
    assert diag[D_SHOULDER] == pytest.approx(11120.0 / (1.0 * rest) * (length - rest), rel=1e-12)


def test_presets_are_named_and_unknown_ones_refused():
    assert set(RESTRAINT_PRESETS) == {"default", "hardin2004", "realistic1992"}
    assert ModelParams().with_restraints("default") == ModelParams()
    real = ModelParams().with_restraints("realistic1992")
    assert real.belts.shoulder_stiffness == 50e3 and real.belts.lap_stiffness == 100e3
    with pytest.raises(ValueError, match="unknown restraint preset"):
        ModelParams().with_restraints("airbag")


@pytest.mark.parametrize("stimulation", [[0.2, 0.1, 0.1, 0.6, 0.3, 0.3], [0.05] * 6,
                                         [0.6, 0.6, 0.6, 0.6, 0.6, 0.6]])
def test_hat_cannot_pass_a_thigh_at_twice_the_default_delta_v(stimulation):
    """At 2 x 61.5 km/h every anterior trunk point stays on the near side of both thighs: its
    depth below the thigh's upper surface never reaches the thigh's thickness (twice the
    0.07 m offset), recomputed here from the recorded states."""
    params = ModelParams()
    c = params.contacts
    result = simulate_trial(stimulation, params=params, pulse=half_sine_pulse(2 * 61.5 / 3.6),
                            record=True)
    assert not result.unstable, result.status
    q = result.record.state[result.record.impact_index:, :9]
    thickness = 2.0 * c.trunk_thigh_offset
    deepest = 0.0
    for _x, _y, th, hip_r, _, _, hip_l, _, _ in q:
        for hip in (hip_r, hip_l):
            phi = th + hip                       # thigh angle; +x of its frame is anterior
            n = np.array([math.cos(phi), math.sin(phi)])
            axis = np.array([-math.sin(phi), math.cos(phi)])
            for lx, ly in c.trunk_points:
                p = np.array([math.cos(th) * lx - math.sin(th) * ly,
                              math.sin(th) * lx + math.cos(th) * ly])
                along = -float(p @ axis)
                if c.trunk_thigh_range[0] <= along <= c.trunk_thigh_range[1]:
                    deepest = max(deepest, c.trunk_thigh_offset - float(p @ n))
    assert 0.02 < deepest < thickness
    record_depth = result.record["trunk_thigh_penetration"][result.record.impact_index:]
    assert np.max(record_depth) == pytest.approx(deepest, rel=0.05)
    assert "trunk_thigh_penetration" in DIAG_NAMES


def test_trunk_thigh_contact_is_off_while_seated_and_bears_load_in_the_crash():
    result = simulate_trial([0.2, 0.1, 0.1, 0.6, 0.3, 0.3], record=True)
    force = result.record["trunk_thigh_force"]
    assert np.all(force[:result.record.impact_index] == 0.0)
    assert result.peaks["trunk_thigh_force"] > 500.0
