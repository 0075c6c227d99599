"""Gymnasium environments of the braking driver in a frontal crash.

The ids are registered by :mod:`brake_env.registration` (``import brake_env`` is enough).

- ``BrakePosture-v0`` (:class:`~brake_env.envs.posture.BrakePostureEnv`): choose the six
  stimulations of the publication's braking protocol in one step.
- ``BrakeCrash-v0`` (:class:`~brake_env.envs.crash.BrakeCrashEnv`): closed-loop control at
  100 Hz from braking onset through the crash.

Each has the versions v0 and v1 (``BrakeCrash-v1``, ...), which differ in their model
defaults only (:mod:`brake_env.presets`).  Both have native vector versions
(``gym.make_vec(ID, num_envs=N, vectorization_mode="vector_entry_point")``,
:mod:`brake_env.envs.vector`) and a stable-baselines3 adapter
(:class:`brake_env.envs.sb3.BrakeSB3VecEnv`, imported lazily).
"""

from __future__ import annotations

from typing import Any

from brake_env.envs.crash import BrakeCrashEnv
from brake_env.envs.posture import BrakePostureEnv
from brake_env.envs.rendering import SlowMotionRecordVideo
from brake_env.envs.vector import BrakeCrashVectorEnv, BrakePostureVectorEnv
from brake_env.registration import ENV_IDS, register_envs

# Importing brake_env (the parent package) has registered the ids already; the call covers a
# registry that was cleared in between, and is a no-op otherwise.
register_envs()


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
