"""The integration methods: ROS34PW2's published coefficients against the Rosenbrock order
conditions, its C form against the textbook form, and the observed order of both methods in the
compiled integrator on the model itself."""

from __future__ import annotations

import numpy as np
import pytest

from brake_env.params import ModelParams
from brake_env.simulator.derivative import N_DIAG, N_STATE
from brake_env.simulator.integrator import (
    METHOD_ROS2,
    METHOD_ROS34PW2,
    ROS34PW2_ALPHA,
    ROS34PW2_B,
    ROS34PW2_B_EMBEDDED,
    ROS34PW2_GAMMA,
    ROS34PW2_GAMMA_MATRIX,
    Schedule,
    StepControl,
    c_form,
    integrate,
    no_end_evaluation,
    no_recording,
    untracked_peaks,
)
from brake_env.simulator.trial import simulate_trial, trial_setup

STIMULATION = np.array([0.2, 0.1, 0.1, 0.6, 0.3, 0.3])


def _order_condition_residuals(b: np.ndarray, order: int) -> list[float]:
    """Residuals of the Rosenbrock order conditions up to ``order`` (Hairer & Wanner, Solving
    ODEs II, Table IV.7.1) for weights b, with beta = alpha + Gamma off the diagonal."""
    alpha = ROS34PW2_ALPHA
    beta = alpha + np.tril(ROS34PW2_GAMMA_MATRIX, -1)
    g = ROS34PW2_GAMMA
    a = alpha.sum(axis=1)
    bp = beta.sum(axis=1)
    residuals = [b.sum() - 1.0]
    if order >= 2:
        residuals.append(b @ bp - (0.5 - g))
    if order >= 3:
        residuals.append(b @ a**2 - 1.0 / 3.0)
        residuals.append(b @ beta @ bp - (1.0 / 6.0 - g + g * g))
    return residuals


def test_ros34pw2_coefficients_satisfy_the_order_conditions():
    assert np.allclose(_order_condition_residuals(ROS34PW2_B, 3), 0.0, atol=1e-14)
    assert np.allclose(_order_condition_residuals(ROS34PW2_B_EMBEDDED, 2), 0.0, atol=1e-14)
    # The embedded solution is genuinely of lower order (else the error estimate is blind).
    assert max(abs(r) for r in _order_condition_residuals(ROS34PW2_B_EMBEDDED, 3)) > 1e-3
    # Stiffly accurate: the weights are the last row of alpha + Gamma.
    assert np.allclose(ROS34PW2_B, ROS34PW2_ALPHA[-1] + ROS34PW2_GAMMA_MATRIX[-1], atol=1e-14)


def test_ros34pw2_is_l_stable():
    """R(z) = 1 + z b^T (I - z B)^-1 1 (B = alpha + Gamma): |R| <= 1 on the imaginary axis
    and in the left half-plane, R -> 0 at infinity."""
    beta = ROS34PW2_ALPHA + ROS34PW2_GAMMA_MATRIX

    def stability(z):
        return 1.0 + z * ROS34PW2_B @ np.linalg.solve(np.eye(4) - z * beta, np.ones(4))

    magnitudes = np.logspace(-3, 6, 400)
    assert max(abs(stability(1j * y)) for y in magnitudes) <= 1.0 + 1e-12
    assert max(abs(stability(-x + 1j * y)) for x in magnitudes[::10]
               for y in magnitudes[::10]) < 1.0
    assert abs(stability(-1e9)) < 1e-8


def _rosenbrock_k_form(f, jac, y, h):
    """One step of the textbook form (Hairer & Wanner IV.7.4):
    (I - h gamma J) k_i = h f(y + sum alpha_ij k_j) + h J sum gamma_ij k_j."""
    n = y.size
    k = np.zeros((4, n))
    W = np.eye(n) - h * ROS34PW2_GAMMA * jac
    for i in range(4):
        rhs = h * f(y + ROS34PW2_ALPHA[i, :i] @ k[:i]) + h * jac @ (
            ROS34PW2_GAMMA_MATRIX[i, :i] @ k[:i])
        k[i] = np.linalg.solve(W, rhs)
    return y + ROS34PW2_B @ k


def _rosenbrock_c_form(f, jac, y, h):
    """One step of the C form that the compiled integrator uses (module docstring)."""
    a, d, m, _, _ = c_form(ROS34PW2_ALPHA, ROS34PW2_GAMMA_MATRIX, ROS34PW2_B,
                           ROS34PW2_B_EMBEDDED)
    g = ROS34PW2_GAMMA
    W = np.eye(y.size) - h * g * jac
    v = np.zeros((4, y.size))
    for i in range(4):
        v[i] = np.linalg.solve(W, g * (f(y + h * a[i, :i] @ v[:i]) + d[i, :i] @ v[:i]))
    return y + h * m @ v


def _brusselator(y):
    return np.array([1.0 + y[0] ** 2 * y[1] - 4.0 * y[0], 3.0 * y[0] - y[0] ** 2 * y[1]])


def _brusselator_jacobian(y):
    return np.array([[2.0 * y[0] * y[1] - 4.0, y[0] ** 2], [3.0 - 2.0 * y[0] * y[1], -y[0] ** 2]])


def test_c_form_equals_the_textbook_form():
    y = np.array([1.5, 3.0])
    for jac in (_brusselator_jacobian(y), np.zeros((2, 2)), np.array([[-30.0, 1.0], [2.0, -5.0]])):
        assert np.allclose(_rosenbrock_c_form(_brusselator, jac, y, 0.05),
                           _rosenbrock_k_form(_brusselator, jac, y, 0.05), rtol=0, atol=1e-13)


def test_c_form_is_the_exactly_rounded_inverse():
    """The C-form coefficients are Gamma^-1 products rounded once from exact rationals (not a
    LAPACK inverse, whose last bits depend on the CPU's kernels): exactly lower triangular,
    A_21 = alpha_21 / gamma exactly, and every one equal to sympy's exact value rounded to the
    nearest double."""
    import sympy

    a, d, m, e, c = c_form(ROS34PW2_ALPHA, ROS34PW2_GAMMA_MATRIX, ROS34PW2_B,
                           ROS34PW2_B_EMBEDDED)
    assert np.all(np.triu(a) == 0.0) and np.all(np.triu(d) == 0.0)
    assert a[1, 0] == 2.0
    exact = sympy.Matrix(4, 4, [sympy.Rational(float(v)) for v in ROS34PW2_GAMMA_MATRIX.ravel()])
    inverse = exact.inv()
    alpha = sympy.Matrix(4, 4, [sympy.Rational(float(v)) for v in ROS34PW2_ALPHA.ravel()])
    b = sympy.Matrix(1, 4, [sympy.Rational(float(v)) for v in ROS34PW2_B])
    b_hat = sympy.Matrix(1, 4, [sympy.Rational(float(v)) for v in ROS34PW2_B_EMBEDDED])

    def nearest(matrix):
        return np.array(matrix.evalf(40).tolist(), dtype=float)

    couple = -inverse
    for i in range(4):
        couple[i, i] = 0
    assert np.array_equal(a, nearest(alpha * inverse))
    assert np.array_equal(d, nearest(couple))
    assert np.array_equal(m, nearest(b * inverse)[0])
    assert np.array_equal(e, nearest((b - b_hat) * inverse)[0])
    assert np.array_equal(c, nearest(alpha * sympy.ones(4, 1))[:, 0])


@pytest.mark.parametrize("jacobian", ["exact", "zero", "frozen"])
def test_ros34pw2_is_third_order_with_any_jacobian(jacobian):
    """A W-method: order 3 whether J is the Jacobian, zero or the one of the start state."""
    y0 = np.array([1.5, 3.0])
    frozen = _brusselator_jacobian(y0)

    def solve(n):
        y = y0.copy()
        for _ in range(n):
            jac = {"exact": _brusselator_jacobian(y), "zero": np.zeros((2, 2)),
                   "frozen": frozen}[jacobian]
            y = _rosenbrock_c_form(_brusselator, jac, y, 1.0 / n)
        return y

    reference = solve(4096)
    errors = [np.abs(solve(n) - reference).max() for n in (16, 32, 64)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 2.7) & (orders < 4.5)), orders


def _fixed_steps(method: int, h: float, y0: np.ndarray, t0: float, duration: float,
                 stimulation: np.ndarray = STIMULATION) -> np.ndarray:
    """The model integrated with constant steps h (tolerances that never reject a step)."""
    setup = trial_setup()
    pr = setup.protocol
    y = y0.copy()
    control = StepControl(np.full(N_STATE, 1e6), 1e6, h, 1e-12, 10**7, method)
    schedule = Schedule(stimulation, stimulation, 0.0, 0.0, 1e9, pr.pulse_dt,
                        setup.pulse_samples, np.zeros(4))
    stats = integrate(y, t0, t0 + duration, h, setup.model, schedule, control,
                      untracked_peaks(), no_recording(), np.zeros(N_DIAG), no_end_evaluation())
    assert stats.status == 0 and stats.rejected == 0
    return y


@pytest.mark.parametrize(("method", "low", "high"),
                         [(METHOD_ROS2, 1.4, 2.4), (METHOD_ROS34PW2, 2.5, 3.4)])
@pytest.mark.parametrize("stimulation", [STIMULATION, [0.1, 0.1, 0.1, 0.5, 0.1, 0.1],
                                         [0.2, 0.1, 0.1, 0.3, 0.2, 0.2]])
def test_observed_order_on_the_model(method, low, high, stimulation):
    """Braking with the feet on the toepan (its stiff contacts, friction and muscles; J holds
    only their stiff parts), 50 ms after the ramp: halving the step divides the error by
    2^order.  With steps of 0.25 ms down to 31 us, where the stiff contact modes are resolved:
    at the controller's own steps (2 ms to 0.25 ms) the stiff regime lowers the observed order
    by an amount that changes from one posture to the next (ROS2 1.4-2.1, ROS34PW2 1.6-3.0 over
    the postures measured, experiments/README.md).  On v1's stiffer foot contacts (the bottomed
    heel pad and sole, the pedal pad: issue 24) ROS2's lowest observed order here is 1.50."""
    stimulation = np.asarray(stimulation, dtype=float)
    record = simulate_trial(stimulation, params=ModelParams(), record=True).record
    protocol = trial_setup().protocol
    i = int(np.searchsorted(record.time, protocol.t_ramp_end + 0.05))
    y0, t0 = record.state[i], float(record.time[i])
    steps = 2.5e-4 / 2.0 ** np.arange(4)
    reference = _fixed_steps(method, steps[-1] / 32, y0, t0, 0.01, stimulation)
    errors = np.array([np.abs(_fixed_steps(method, h, y0, t0, 0.01, stimulation)
                              - reference)[:18].max() for h in steps])
    order = float(np.mean(np.log2(errors[:-1] / errors[1:])))
    assert low < order < high, (errors, order)


def test_ros34pw2_is_more_accurate_than_ros2_at_the_same_step():
    record = simulate_trial(STIMULATION, params=ModelParams(), record=True).record
    protocol = trial_setup().protocol
    i = int(np.searchsorted(record.time, protocol.t_ramp_end + 0.05))
    y0, t0 = record.state[i], float(record.time[i])
    reference = _fixed_steps(METHOD_ROS34PW2, 2e-3 / 256, y0, t0, 0.05)
    error = {m: np.abs(_fixed_steps(m, 2e-3, y0, t0, 0.05) - reference)[:18].max()
             for m in (METHOD_ROS2, METHOD_ROS34PW2)}
    # 0.05 of ROS2's error on v0; 0.052 on v1's stiffer foot contacts (issue 24)
    assert error[METHOD_ROS34PW2] < 0.1 * error[METHOD_ROS2], error


def test_unknown_method_is_rejected():
    with pytest.raises(ValueError, match="integrator.method must be one of"):
        ModelParams().replace(integrator={"method": "rk4"})
    with pytest.raises(ValueError, match="must be a number"):
        ModelParams().replace(contacts={"friction": "high"})


@pytest.mark.parametrize("method", [METHOD_ROS2, METHOD_ROS34PW2])
def test_a_stimulation_switch_inside_a_call_equals_two_calls(method):
    """A step switch of the stimulation (a neural delay off the control grid) splits a call
    into two with constant stimulation, bit for bit: the step that ends on the switch sees the
    stimulation before it in every stage, its last one (at the switch itself) included."""
    setup = trial_setup()
    pr = setup.protocol
    control = pr.braking._replace(method=method)
    u_before = np.full(6, 0.05)
    t0, switch, t_end = 1.0, 1.0047, 1.03

    def run(calls):
        y = setup.seated.copy()
        h = 2e-3
        for u_from, u_to, t_a, t_b in calls:
            schedule = Schedule(u_from, u_to, switch, switch, 1e9, pr.pulse_dt,
                                setup.pulse_samples, np.zeros(4))
            stats = integrate(y, t_a, t_b, h, setup.model, schedule, control, untracked_peaks(),
                              no_recording(), np.zeros(N_DIAG), no_end_evaluation())
            assert stats.status == 0
            h = stats.h
        return y

    one_call = run([(u_before, STIMULATION, t0, t_end)])
    two_calls = run([(u_before, u_before, t0, switch), (STIMULATION, STIMULATION, switch, t_end)])
    assert np.array_equal(one_call, two_calls)
