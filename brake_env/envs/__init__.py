"""Gymnasium environments of the braking driver in a frontal crash (registered on import).

- ``BrakePosture-v0`` (:class:`~brake_env.envs.posture.BrakePostureEnv`): choose the six
  stimulations of the publication's braking protocol in one step.
- ``BrakeCrash-v0`` (:class:`~brake_env.envs.crash.BrakeCrashEnv`): closed-loop control at
  100 Hz from braking onset through the crash.

Both have native vector versions (``gym.make_vec(ID, num_envs=N,
vectorization_mode="vector_entry_point")``, :mod:`brake_env.envs.vector`) and a
stable-baselines3 adapter (:class:`brake_env.envs.sb3.BrakeSB3VecEnv`, imported lazily).
"""

from __future__ import annotations

from typing import Any

from gymnasium.envs.registration import register, registry

from brake_env.envs.crash import BrakeCrashEnv
from brake_env.envs.posture import BrakePostureEnv
from brake_env.envs.rendering import SlowMotionRecordVideo
from brake_env.envs.vector import BrakeCrashVectorEnv, BrakePostureVectorEnv

ENV_IDS = ("BrakePosture-v0", "BrakeCrash-v0")


def _register() -> None:
    if "BrakePosture-v0" not in registry:
        register(id="BrakePosture-v0", entry_point="brake_env.envs.posture:BrakePostureEnv",
                 vector_entry_point="brake_env.envs.vector:BrakePostureVectorEnv",
                 nondeterministic=False)
    if "BrakeCrash-v0" not in registry:
        register(id="BrakeCrash-v0", entry_point="brake_env.envs.crash:BrakeCrashEnv",
                 vector_entry_point="brake_env.envs.vector:BrakeCrashVectorEnv",
                 nondeterministic=False)


_register()


def __getattr__(name: str) -> Any:
    if name == "BrakeSB3VecEnv":
        from brake_env.envs.sb3 import BrakeSB3VecEnv

        return BrakeSB3VecEnv
    raise AttributeError(f"module 'brake_env.envs' has no attribute {name!r}")


__all__ = [
    "ENV_IDS",
    "BrakeCrashEnv",
    "BrakeCrashVectorEnv",
    "BrakePostureEnv",
    "BrakePostureVectorEnv",
    "BrakeSB3VecEnv",
    "SlowMotionRecordVideo",
]
