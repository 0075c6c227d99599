"""The simulator: energy, convergence, agreement with scipy's Radau, determinism, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import Radau, solve_ivp

import brake_env
from brake_env.model.body import mechanical_energy
from brake_env.model.cabin import SURF_AX, SURF_AY
from brake_env.model.pulse import half_sine_pulse
from brake_env.params import ModelParams
from brake_env.simulator.derivative import D_EXT_X, D_EXT_Y, N_STATE, compile_model, evaluate
from brake_env.simulator.protocol import belt_rest_lengths
from brake_env.simulator.seated import initial_state
from brake_env.simulator.trial import simulate_trial, simulate_trials, trial_setup

STIMULATION = [0.2, 0.1, 0.1, 0.6, 0.3, 0.3]
PRE = ("pedal_force", "heel_distance", "hip_angle", "knee_angle", "ankle_angle",
       "hat_com_height")
PEAKS = ("F_RF", "F_AT", "F_CF", "F_AJ")


def conservative_params() -> ModelParams:
    """No dissipation and no external loads but gravity: belts unlocked (and lossless, the
    ``hardin2004`` restraints, which have no trunk-thigh contact either), passive moments and
    damping off, muscles too weak to matter.  The cabin is moved away by
    :func:`conservative_model`."""
    return ModelParams().with_restraints("hardin2004").replace(
        passive={"elastic": False, "joint_damping": 0.0}, muscles={"max_force": (1e-9,) * 6})


def conservative_model(params: ModelParams):
    """The compiled model with every cabin surface moved 100 m rearward and 50 m down (no
    contacts): the floorpan/toepan junction is the vehicle frame's origin, so the cabin's
    parameters cannot move those two away, and the seated start stands on them."""
    model = compile_model(params)
    assert model.trunk_points.shape[0] == 0          # no trunk-thigh contact
    surfaces = model.surfaces.copy()
    surfaces[:, SURF_AX] -= 100.0
    surfaces[:, SURF_AY] -= 50.0
    return model._replace(surfaces=surfaces)


def test_energy_conserved_by_full_state_derivative():
    params = conservative_params()
    model = conservative_model(params)
    y0 = initial_state(ModelParams())
    rng = np.random.default_rng(3)
    y0[9:18] = rng.uniform(-2.0, 2.0, 9)
    u = np.full(6, 0.005)
    _, diag, _ = evaluate(y0, u, params, model=model)
    assert diag[D_EXT_X] == 0.0 and diag[D_EXT_Y] == 0.0     # the seated start touches nothing

    def rhs(_t, y):
        ydot, _, ok = evaluate(y, u, params, model=model)
        assert ok
        return ydot

    sol = solve_ivp(rhs, (0.0, 0.5), y0, method="DOP853", rtol=1e-10, atol=1e-10,
                    dense_output=False, t_eval=np.linspace(0, 0.5, 11))
    assert sol.success
    energy = [mechanical_energy(sol.y[:9, k].copy(), sol.y[9:18, k].copy(), model.segments,
                                params.body.gravity) for k in range(sol.y.shape[1])]
    scale = abs(energy[0]) + 0.5 * float(np.sum(y0[9:18] ** 2))
    assert np.max(np.abs(np.array(energy) - energy[0])) < 1e-7 * scale


def test_static_weight_balance_after_braking():
    result = simulate_trial(STIMULATION, record=True)
    rec = result.record
    i = rec.impact_index - 1
    weight = 76.6 * 9.81
    # Just before impact the body is nearly still: contacts carry the weight.
    assert rec["external_force_y"][i] == pytest.approx(weight, rel=0.03)
    assert abs(rec["external_force_x"][i]) < 0.03 * weight


def _trial(params: ModelParams) -> dict[str, float]:
    r = simulate_trial(STIMULATION, params=params)
    assert not r.unstable, r.status
    return {**{k: r.pre_impact[k] for k in PRE}, **{k: r.peaks[k] for k in PEAKS}}


def _relative_change(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    out = {}
    for k in a:
        scale = max(abs(a[k]), 1.0 if "angle" in k else 0.0,
                    50.0 if k.startswith("F_") or k == "pedal_force" else 0.0,
                    0.005 if k == "heel_distance" else 0.0)
        out[k] = abs(a[k] - b[k]) / scale
    return out


def test_converged_when_tolerances_and_steps_are_halved():
    base = ModelParams()
    it = base.integrator
    half = base.replace(integrator={
        "rtol": it.rtol / 2, "atol_position": it.atol_position / 2,
        "atol_velocity": it.atol_velocity / 2, "atol_muscle_length": it.atol_muscle_length / 2,
        "atol_activation": it.atol_activation / 2, "max_step": it.max_step / 2,
        "max_step_crash": it.max_step_crash / 2})
    change = _relative_change(_trial(base), _trial(half))
    assert max(change.values()) < 0.01, change


def test_agrees_with_scipy_radau_reference():
    params = ModelParams()
    setup = trial_setup(params, None)
    pr = setup.protocol
    model = setup.model
    u_target = np.asarray(STIMULATION)
    u_min = params.muscles.min_stimulation
    pulse = setup.pulse

    def braking(t, y):
        w = min(max((t - pr.t_seated) / (pr.t_ramp_end - pr.t_seated), 0.0), 1.0)
        u = u_min + w * (np.maximum(u_target, u_min) - u_min)
        return evaluate(y, u, params, model=model)[0]

    y = setup.seated.copy()
    sol = solve_ivp(braking, (pr.t_seated, pr.t_impact), y, method="Radau", rtol=1e-7,
                    atol=1e-9)
    y_impact = sol.y[:, -1]
    _, diag, _ = evaluate(y_impact, u_target, params, model=model)
    belts = belt_rest_lengths(y_impact, model, 0.0)
    names = brake_env.simulator.derivative.DIAG_NAMES
    stretch = [names.index("lap_belt_stretch"), names.index("shoulder_belt_stretch")]

    def diagnostics(t, y):
        accel = pulse.acceleration_at(t - pr.t_impact)
        return evaluate(y, u_target, params, vehicle_accel=accel, belt_state=belts, model=model)

    # The belts' largest stretch is a history variable, advanced after every accepted step as
    # brake-env's integrator does: step Radau by hand and update it between steps.
    solver = Radau(lambda t, y: diagnostics(t, y)[0], pr.t_impact, y_impact, setup.t_end,
                   rtol=1e-7, atol=1e-9)
    ts = np.linspace(pr.t_impact, setup.t_end, 1501)
    peaks = dict.fromkeys(PEAKS, 0.0)
    k = 0
    while solver.status == "running":
        solver.step()
        dense = solver.dense_output()
        while k < ts.size and ts[k] <= solver.t:
            d = diagnostics(ts[k], dense(ts[k]))[1]
            for name in PEAKS:
                peaks[name] = max(peaks[name], d[names.index(name)])
            k += 1
        d = diagnostics(solver.t, solver.y)[1]
        for b in range(2):
            belts[2 + b] = max(belts[2 + b], d[stretch[b]])
    assert solver.status == "finished" and k == ts.size
    reference = {"pedal_force": diag[9], "heel_distance": diag[13],
                 "hip_angle": math.degrees(y_impact[3]), "knee_angle": math.degrees(y_impact[4]),
                 "ankle_angle": math.degrees(y_impact[5]), "hat_com_height": diag[14], **peaks}
    change = _relative_change(reference, _trial(params))
    assert max(change.values()) < 0.01, change


def test_batch_equals_single_and_is_deterministic():
    rng = np.random.default_rng(11)
    stim = rng.uniform(0, 1, (6, 6))
    one = simulate_trials(stim, workers=1)
    two = simulate_trials(stim, workers=2)
    again = simulate_trials(stim, workers=2)
    cols = [c for c in one.columns if c != "status"]
    np.testing.assert_array_equal(one[cols].to_numpy(float), two[cols].to_numpy(float))
    np.testing.assert_array_equal(two[cols].to_numpy(float), again[cols].to_numpy(float))
    for i in (0, 5):
        row = simulate_trial(stim[i]).to_row()
        for c in cols:
            a, b = row[c], one.iloc[i][c]
            assert (a == b) or (isinstance(a, float) and math.isnan(a) and math.isnan(b)), c


@pytest.mark.parametrize("bad, message", [
    ([0.1] * 5, "6 numbers"),
    ([0.1] * 5 + [float("nan")], "finite"),
    ([0.1] * 5 + [1.5], r"\[0, 1\]"),
    ([0.1] * 5 + [-0.1], r"\[0, 1\]"),
    ("abc", "6 numbers"),
    (["0.1"] * 6, "6 numbers"),
    ([True] * 6, "6 numbers"),
    ([0.1] * 5 + [None], "6 numbers"),
    ([[0.1, 0.2]] * 3, "6 numbers"),
])
def test_bad_stimulation_is_rejected(bad, message):
    with pytest.raises(ValueError, match=message):
        simulate_trial(bad)


def test_bad_batch_names_the_row():
    stim = np.full((3, 6), 0.5)
    stim[1, 2] = np.inf
    with pytest.raises(ValueError, match=r"stimulations\[1\]"):
        simulate_trials(stim)
    with pytest.raises(ValueError, match="shape"):
        simulate_trials(np.zeros((3, 5)))
    with pytest.raises(ValueError, match=r"\(N, 6\) array of numbers"):
        simulate_trials(np.full((3, 6), "0.5"))


def test_failed_integration_is_flagged_not_raised_and_not_numbers(monkeypatch):
    # A step budget far too small for the braking phase; the (cached) seated state is reused.
    seated = brake_env.seated_state()
    monkeypatch.setattr(brake_env.simulator.trial, "seated_state", lambda _params: seated)
    params = ModelParams().replace(integrator={"max_steps": 50})
    frame = simulate_trials(np.full((2, 6), 0.4), params=params)
    assert frame["unstable"].all()
    assert frame[list(PEAKS)].isna().all().all()
    assert frame["status"].str.contains("too many steps").all()
    assert not frame["accepted"].any()


def test_default_setup_is_the_setup_of_the_defaults():
    """simulate_trial(u) with no parameters or pulse runs SPEC.md's model on the default pulse:
    the cached setup of the defaults, not one built from a stale or shared record."""
    setup = trial_setup()
    assert setup is trial_setup(ModelParams(), half_sine_pulse())
    assert setup.params == ModelParams() and setup.params.hash == ModelParams().hash
    assert setup.pulse.to_dict() == half_sine_pulse().to_dict()


def test_state_vector_size():
    assert initial_state(ModelParams()).shape == (N_STATE,)
