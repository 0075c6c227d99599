"""Gymnasium registration of ``BrakePosture-v0`` and ``BrakeCrash-v0`` by entry-point strings.

Gymnasium imports an environment's module only when ``gym.make`` / ``gym.make_vec`` needs it, so
registering by strings keeps ``import brake_env`` free of the environment, vector and rendering
modules. Both ``brake_env`` and ``brake_env.envs`` call :func:`register_envs`; it is idempotent.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENV_IDS = ("BrakePosture-v0", "BrakeCrash-v0")

_ENTRY_POINTS = {
    "BrakePosture-v0": ("brake_env.envs.posture:BrakePostureEnv",
                        "brake_env.envs.vector:BrakePostureVectorEnv"),
    "BrakeCrash-v0": ("brake_env.envs.crash:BrakeCrashEnv",
                      "brake_env.envs.vector:BrakeCrashVectorEnv"),
}
"""Environment id -> (entry point, native vector entry point), as ``module:attribute`` strings."""


def register_envs() -> None:
    """Register both environments with gymnasium, skipping ids that are already registered.

    Skipping (rather than re-registering) keeps a second call silent: gymnasium warns when an id
    is overridden, and a user's own registration of the same id is left alone.
    """
    for env_id in ENV_IDS:
        if env_id in registry:
            continue
        entry_point, vector_entry_point = _ENTRY_POINTS[env_id]
        register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point,
                 nondeterministic=False)
