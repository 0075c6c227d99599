"""A stable-baselines3 ``VecEnv`` over the native vector environments (no per-env wrapping).

>>> from stable_baselines3 import PPO
>>> from brake_env.envs.sb3 import BrakeSB3VecEnv
>>> venv = BrakeSB3VecEnv("BrakeCrash-v0", num_envs=8)          # doctest: +SKIP
>>> PPO("MlpPolicy", venv, n_steps=128).learn(10_000)            # doctest: +SKIP

SB3 semantics: a finished sub-environment is reset in the same step; ``infos[i]`` then holds
``terminal_observation``, ``TimeLimit.truncated``, ``episode`` (``r`` return, ``l`` length,
``t`` wall time, so SB3's episode statistics work without a Monitor) and ``summary`` (the
episode summary of the environment).  Rewards are float32.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from brake_env.envs.vector import _NativeVectorEnv


class BrakeSB3VecEnv(VecEnv):
    """stable-baselines3 view of a native brake-env vector environment.

    Parameters
    ----------
    env : an environment id (``"BrakeCrash-v0"``, ``"BrakePosture-v0"``) or a native vector
        environment from ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` (it is
        switched to ``AutoresetMode.SAME_STEP`` and must not have been stepped yet).
    num_envs : number of environments when ``env`` is an id.
    **kwargs : environment arguments when ``env`` is an id.
    """

    def __init__(self, env: str | _NativeVectorEnv, num_envs: int = 1, **kwargs: Any):
        if isinstance(env, str):
            venv = gym.make_vec(env, num_envs=num_envs, vectorization_mode="vector_entry_point",
                                autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        else:
            venv = env
        native = venv.unwrapped if hasattr(venv, "unwrapped") else venv
        if not isinstance(native, _NativeVectorEnv):
            raise TypeError("BrakeSB3VecEnv needs a native brake-env vector environment "
                            "(vectorization_mode='vector_entry_point'), got "
                            f"{type(venv).__name__}")
        native.autoreset_mode = AutoresetMode.SAME_STEP
        native.metadata["autoreset_mode"] = AutoresetMode.SAME_STEP
        self.venv = native
        self._actions: np.ndarray | None = None
        self._t_start = time.time()
        super().__init__(native.num_envs, native.single_observation_space,
                         native.single_action_space)

    def reset(self) -> np.ndarray:
        seeds = self._seeds
        seed: Any = None if all(s is None for s in seeds) else list(seeds)
        options = self._options[0] if self._options and self._options[0] else None
        obs, info = self.venv.reset(seed=seed, options=options)
        self.reset_infos = [self._unbatch(info, i) for i in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        actions = self._actions.reshape(self.num_envs, -1)
        self._actions = None
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if np.any(dones):
            final_obs = info.get("final_obs")
            final_info = info.get("final_info", {})
            summary = final_info.get("summary", {})
            for i in np.flatnonzero(dones):
                row = {k: v[i] for k, v in summary.items() if not k.startswith("_")}
                infos[i]["terminal_observation"] = final_obs[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                infos[i]["summary"] = row
                if row:
                    infos[i]["episode"] = {"r": float(row["episode_return"]),
                                           "l": int(row["episode_length"]),
                                           "t": round(time.time() - self._t_start, 6)}
        return obs, rewards.astype(np.float32), dones, infos

    @staticmethod
    def _unbatch(info: dict[str, Any], i: int) -> dict[str, Any]:
        out = {}
        for key, value in info.items():
            if key.startswith("_"):
                continue
            mask = info.get(f"_{key}")
            if isinstance(value, dict):
                out[key] = BrakeSB3VecEnv._unbatch(value, i)
            elif mask is None or mask[i]:
                out[key] = value[i]
        return out

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError("the sub-environments of a native vector environment share their "
                             "attributes; set them on BrakeSB3VecEnv.venv")

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
                       ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs


__all__ = ["BrakeSB3VecEnv"]
