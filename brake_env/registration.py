"""Gymnasium registration of ``BrakePosture`` and ``BrakeCrash``, versions v0 and v1, by
entry-point strings.

Gymnasium imports an environment's module only when ``gym.make`` / ``gym.make_vec`` needs it, so
registering by strings keeps ``import brake_env`` free of the environment, vector and rendering
modules. Both ``brake_env`` and ``brake_env.envs`` call :func:`register_envs`; it is idempotent.

The versions share their entry points and differ in their model defaults only: each id passes
``version=`` (a preset of :mod:`brake_env.presets`) to the environment, whose ``params`` then
apply on top of that version's defaults (a dict of groups) or replace them (a ``ModelParams``).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from brake_env.presets import VERSIONS

_ENTRY_POINTS = {
    "BrakePosture": ("brake_env.envs.posture:BrakePostureEnv",
                     "brake_env.envs.vector:BrakePostureVectorEnv"),
    "BrakeCrash": ("brake_env.envs.crash:BrakeCrashEnv",
                   "brake_env.envs.vector:BrakeCrashVectorEnv"),
}
"""Environment name -> (entry point, native vector entry point), as ``module:attribute``
strings."""

ENV_VERSIONS = {f"{name}-{version}": version for version in VERSIONS for name in _ENTRY_POINTS}
"""Environment id -> its parameter preset (the id's version)."""
ENV_IDS = tuple(ENV_VERSIONS)
"""Every registered id: ``BrakePosture-v0``, ``BrakeCrash-v0``, ``BrakePosture-v1``,
``BrakeCrash-v1``."""


def env_name(env_id: str) -> str:
    """The environment an id names, without its version: ``"BrakePosture"`` or
    ``"BrakeCrash"`` (ValueError for an id of :data:`ENV_IDS`' families it is not)."""
    name = env_id.rsplit("-", 1)[0]
    if env_id not in ENV_VERSIONS:
        raise ValueError(f"unknown environment id {env_id!r}; the ids are {', '.join(ENV_IDS)}")
    return name


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` with gymnasium, skipping ids that are already
    registered.

    Skipping (rather than re-registering) keeps a second call silent: gymnasium warns when an id
    is overridden, and a user's own registration of the same id is left alone.
    """
    for env_id, version in ENV_VERSIONS.items():
        if env_id in registry:
            continue
        entry_point, vector_entry_point = _ENTRY_POINTS[env_id.split("-")[0]]
        register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point,
                 nondeterministic=False, kwargs={"version": version})
