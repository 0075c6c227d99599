"""Simulator benchmarks (SPEC section 9; issue "foundation" performance targets).

Reports: one state-derivative evaluation (us), one full trial from the cached seated state
(braking + crash, ms, median over repeats, one core), 1000 trials through ``simulate_trials`` on
all cores (s), and the same trial integrated by scipy's Radau on the same compiled derivative and
tolerances, with its own step control and with our step limits (:data:`RADAU_MODES`; ratios).

Run: ``python benchmarks/bench_simulator.py [--trials 1000] [--repeats 15] [--json OUT]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from brake_env.params import ModelParams
from brake_env.simulator.derivative import (
    N_COORDS,
    N_DIAG,
    N_JAC,
    N_STATE,
    make_workspace,
    state_derivative,
)
from brake_env.simulator.protocol import belt_rest_lengths
from brake_env.simulator.trial import simulate_trial, simulate_trials, trial_setup

STIMULATION = np.array([0.2, 0.1, 0.1, 0.6, 0.3, 0.3])


@njit(cache=True)
def _derivative_loop(n, y, u, belts, model, ws, ydot, diag, M, damping, jac):
    for _ in range(n):
        state_derivative(y, u, 0.0, belts, model, ws, ydot, diag, True, M, damping, jac)


def bench_derivative(n: int = 200_000) -> float:
    setup = trial_setup(None, None)
    args = (setup.seated.copy(), STIMULATION, np.zeros(2), setup.model, make_workspace(),
            np.zeros(N_STATE), np.zeros(N_DIAG), np.zeros((N_COORDS, N_COORDS)),
            np.zeros((N_COORDS, N_COORDS)), np.zeros(N_JAC))
    _derivative_loop(10, *args)
    t0 = time.perf_counter()
    _derivative_loop(n, *args)
    return (time.perf_counter() - t0) / n * 1e6


def bench_trial(repeats: int) -> list[float]:
    simulate_trial(STIMULATION)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        simulate_trial(STIMULATION)
        times.append((time.perf_counter() - t0) * 1e3)
    return times


def bench_batch(n: int) -> float:
    stim = np.random.default_rng(0).uniform(0, 1, (n, 6))
    simulate_trials(stim[:4])
    t0 = time.perf_counter()
    simulate_trials(stim)
    return time.perf_counter() - t0


def _compiled_derivative(setup, stimulation, accel, belts):
    """fun(t, y) for solve_ivp: the compiled state derivative called directly on preallocated
    buffers (no wrapper, so that the time is scipy's and the derivative's, not ours), with the
    stimulation ``stimulation(t)`` (6,) and vehicle acceleration ``accel(t)`` (m/s^2)."""
    model = setup.model
    ws = make_workspace()
    ydot = np.zeros(N_STATE)
    diag = np.zeros(N_DIAG)
    mass = np.empty((N_COORDS, N_COORDS))
    damping = np.empty((N_COORDS, N_COORDS))
    jac = np.empty(N_JAC)

    def fun(t, y):
        state_derivative(y, stimulation(t), accel(t), belts, model, ws, ydot, diag, False, mass,
                         damping, jac)
        return ydot.copy()

    return fun


RADAU_MODES = ("own steps", "our step limits")
"""How scipy's Radau is run: ``"own steps"``, its error control alone (it needs no step limit
for its accuracy); ``"our step limits"``, also at most ``integrator.max_step`` before impact and
``max_step_crash`` in the crash, the settings of our integrator one for one."""


def bench_radau(mode: str) -> float:
    """Wall time (s) of the same braking + crash with scipy's Radau, same derivative and
    tolerances (rtol, atol) as ours, step limits by ``mode`` (:data:`RADAU_MODES`).  Its
    Jacobian is its own finite differences; the belts' hysteresis history is held at its
    impact value (a solver without a per-step hook cannot advance it), which changes no
    timing that matters here."""
    params = ModelParams()
    setup = trial_setup(params, None)
    pr = setup.protocol
    it = params.integrator
    limits = mode == "our step limits"
    u_min = params.muscles.min_stimulation
    target = np.maximum(STIMULATION, u_min)

    def ramp(t):
        w = min(max((t - pr.t_seated) / (pr.t_ramp_end - pr.t_seated), 0.0), 1.0)
        return u_min + w * (target - u_min)

    t0 = time.perf_counter()
    braking = _compiled_derivative(setup, ramp, lambda t: 0.0, np.zeros(4))
    sol = solve_ivp(braking, (pr.t_seated, pr.t_impact), setup.seated.copy(), method="Radau",
                    rtol=it.rtol, atol=pr.braking.atol,
                    max_step=it.max_step if limits else np.inf)
    y = sol.y[:, -1]
    crash = _compiled_derivative(setup, lambda t: target,
                                 lambda t: setup.pulse.acceleration_at(t - pr.t_impact),
                                 belt_rest_lengths(y, setup.model, 0.0))
    solve_ivp(crash, (pr.t_impact, setup.t_end), y, method="Radau", rtol=it.rtol,
              atol=pr.crash.atol, max_step=it.max_step_crash if limits else np.inf)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--json", default=None, help="also write the numbers to this file")
    args = parser.parse_args()
    out = {"cores": os.cpu_count()}
    out["derivative_us"] = bench_derivative()
    print(f"state derivative (with Jacobian parts): {out['derivative_us']:.2f} us")
    times = bench_trial(args.repeats)
    out["trial_ms_median"] = statistics.median(times)
    out["trial_ms_min"] = min(times)
    print(f"full trial (braking + crash), one core: median {out['trial_ms_median']:.1f} ms, "
          f"min {out['trial_ms_min']:.1f} ms over {args.repeats}")
    out["batch_s"] = bench_batch(args.trials)
    out["batch_trials"] = args.trials
    print(f"{args.trials} trials via simulate_trials on {os.cpu_count()} cores: "
          f"{out['batch_s']:.2f} s ({args.trials / out['batch_s']:.0f} trials/s)")
    for mode in RADAU_MODES:
        key = mode.replace(" ", "_")
        bench_radau(mode)  # compiles the derivative for the arrays scipy passes
        out[f"radau_{key}_s"] = statistics.median(bench_radau(mode) for _ in range(3))
        out[f"radau_{key}_ratio"] = out[f"radau_{key}_s"] * 1e3 / out["trial_ms_median"]
        print(f"scipy Radau ({mode}), same derivative and tolerances: median "
              f"{out[f'radau_{key}_s']:.3f} s per trial ({out[f'radau_{key}_ratio']:.0f}x slower)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
