"""brake-env: fast, validated simulations of a braking driver in a frontal car crash.

The 2D musculoskeletal model of Hardin, Su & van den Bogert (2004) — parameters
(:class:`ModelParams`), body, muscles, contacts, cabin and crash pulse — integrated by one compiled
state derivative (:mod:`brake_env.simulator`).

>>> import brake_env
>>> result = brake_env.simulate_trial([0.2, 0.1, 0.1, 0.6, 0.3, 0.3])  # doctest: +SKIP
>>> result.pre_impact["pedal_force"], result.peaks["F_AJ"]  # doctest: +SKIP
"""

import importlib
from typing import Any

from brake_env.model.pulse import CrashPulse, half_sine_pulse
from brake_env.params import MUSCLE_NAMES, ModelParams
from brake_env.pulse_files import PulseFileError, load_pulse
from brake_env.registration import register_envs
from brake_env.simulator.seated import seated_state
from brake_env.simulator.trial import TrialRecord, TrialResult, simulate_trial, simulate_trials

__version__ = "0.1.0"

# BrakePosture and BrakeCrash (v0, v1), by entry-point strings: gymnasium imports the environment
# modules (and their rendering) only when an environment is made.
register_envs()


def __getattr__(name: str) -> Any:
    # ``brake_env.envs`` is not imported by ``import brake_env`` (it pulls in the vector envs and
    # rendering), yet ``brake_env.envs.BrakeCrashEnv`` after ``import brake_env`` keeps working.
    if name == "envs":
        return importlib.import_module("brake_env.envs")
    raise AttributeError(f"module 'brake_env' has no attribute {name!r}")


__all__ = [
    "MUSCLE_NAMES",
    "CrashPulse",
    "ModelParams",
    "PulseFileError",
    "TrialRecord",
    "TrialResult",
    "half_sine_pulse",
    "load_pulse",
    "seated_state",
    "simulate_trial",
    "simulate_trials",
]
