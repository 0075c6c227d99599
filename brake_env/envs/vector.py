"""Native vector environments: all sub-environments step in one compiled, GIL-free call.

``gym.make_vec("BrakeCrash-v0", num_envs=N, vectorization_mode="vector_entry_point")`` (and
``BrakePosture-v0``, and the ``-v1`` ids) return these.  Sub-environment i is bitwise identical
to a single environment reset with seed ``seed + i`` (or ``seed[i]``) and given the same actions.

Autoreset follows :class:`gymnasium.vector.AutoresetMode` (``autoreset_mode=`` argument):
``NEXT_STEP`` (default, as ``SyncVectorEnv``: the step after a sub-environment ended resets it,
returning its first observation with reward 0 and no termination), ``SAME_STEP`` (reset
immediately; the terminal observation and info are in ``info["final_obs"]`` /
``info["final_info"]``) or ``DISABLED`` (reset with ``reset(options={"reset_mask": mask})``).
Infos are batched the Gymnasium way: ``info[key]`` is an array over sub-environments with a
boolean mask ``info["_" + key]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from brake_env.envs.actions import to_stimulation
from brake_env.envs.config import CrashConfig, PostureConfig
from brake_env.envs.crash import CrashCore
from brake_env.envs.posture import PostureCore
from brake_env.envs.rendering import FrameRecorder
from brake_env.envs.rewards import CRASH_TERMS
from brake_env.envs.scenario import options_dict
from brake_env.model.pulse import CrashPulse
from brake_env.params import ModelParams
from brake_env.presets import CURRENT_VERSION, version_params


def _mode(value: Any) -> AutoresetMode:
    if isinstance(value, AutoresetMode):
        return value
    try:
        return AutoresetMode(value)
    except ValueError:
        names = [m.value for m in AutoresetMode]
        raise ValueError(f"autoreset_mode must be an AutoresetMode or one of {names}, got "
                         f"{value!r}") from None


class _NativeVectorEnv(VectorEnv):
    """Autoreset, seeding and info batching around a ``CrashCore``/``PostureCore``."""

    core: Any

    def _init_spaces(self, num_envs: int, autoreset_mode: Any, render_mode: str | None,
                     render_fps: float, version: str) -> None:
        self.num_envs = num_envs
        self.version = version
        self.autoreset_mode = _mode(autoreset_mode)
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": render_fps,
                         "autoreset_mode": self.autoreset_mode}
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"vector render_mode must be 'rgb_array' or None, got "
                             f"{render_mode!r}")
        self.render_mode = render_mode
        self.single_observation_space = self.core.observation_space
        self.single_action_space = self.core.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._autoreset = np.zeros(num_envs, dtype=np.bool_)
        self._ended = np.ones(num_envs, dtype=np.bool_)
        self._never_reset = np.ones(num_envs, dtype=np.bool_)
        self._all = np.arange(num_envs, dtype=np.int64)
        self._frames = FrameRecorder(self.core.scenario.params, human=False,
                                     title=type(self).__name__.replace("VectorEnv",
                                                                       f"-{version}"))

    @property
    def np_random_generators(self) -> list[np.random.Generator | None]:
        """The generators of the sub-environments (each as a single env's ``np_random``)."""
        return self._rngs

    # ---- reset -----------------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed if isinstance(seed, int) else None)
        n = self.num_envs
        if seed is None or isinstance(seed, int):
            seeds = [None if seed is None else seed + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed must be an int or a list of {n} seeds, got {seed!r}")
        options = options_dict(options)
        mask = options.pop("reset_mask", None)
        if mask is None:
            rows = self._all
        else:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},)")
            rows = self._all[mask]
        for i in rows:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
            self.core.reset_row(int(i), self._rngs[i], options)
        self._after_reset(rows)
        self._autoreset[rows] = False
        self._ended[rows] = False
        self._never_reset[rows] = False
        info: dict[str, Any] = {}
        self._reset_info(info, rows)
        return self.core.obs.copy(), info

    def _after_reset(self, rows: np.ndarray) -> None:
        pass

    # ---- step ------------------------------------------------------------------------------
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        if self._never_reset.any():
            raise RuntimeError(f"call reset() before step(): sub-environment(s) "
                               f"{self._all[self._never_reset].tolist()} were never reset")
        stim = to_stimulation(actions, self.core.raw_stimulation, (self.num_envs,))
        core = self.core
        mode = self.autoreset_mode
        info: dict[str, Any] = {}
        if mode == AutoresetMode.NEXT_STEP:
            reset_rows = self._all[self._autoreset]
            step_rows = self._all[~self._autoreset]
            for i in reset_rows:
                core.reset_row(int(i), self._rngs[i], None)
            self._after_reset(reset_rows)
        else:
            if np.any(self._ended):
                raise RuntimeError("sub-environment(s) "
                                   f"{self._all[self._ended].tolist()} ended or were never "
                                   "reset: call reset() (with options={'reset_mask': mask} "
                                   "in AutoresetMode.DISABLED) first")
            reset_rows = self._all[:0]
            step_rows = self._all
        core.step_rows(step_rows, stim)
        rewards = core.rew.copy()
        rewards[reset_rows] = 0.0
        terminated = self._terminated()
        terminated[reset_rows] = False
        truncated = np.zeros(self.num_envs, dtype=np.bool_)
        obs = core.obs.copy()
        self._step_info(info, step_rows)
        self._reset_info(info, reset_rows)
        if mode == AutoresetMode.SAME_STEP:
            done_rows = self._all[terminated]
            for i in done_rows:
                final = self._final_info(int(i))
                self._add_info(info, {"final_obs": obs[i].copy(), "final_info": final}, int(i))
                core.reset_row(int(i), self._rngs[i], None)
            self._after_reset(done_rows)
            for i in done_rows:
                obs[i] = core.obs[i]
        elif mode == AutoresetMode.DISABLED:
            self._ended |= terminated
        self._autoreset = terminated | truncated
        return obs, rewards, terminated, truncated, info

    def _final_info(self, i: int) -> dict[str, Any]:
        return self.core.info_row(i, stepped=True)

    def _terminated(self) -> np.ndarray:
        raise NotImplementedError

    def _step_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        raise NotImplementedError

    def _reset_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        raise NotImplementedError

    def close_extras(self, **kwargs: Any) -> None:
        self._frames.close()
        self.core.close()

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode is None:
            return None
        return tuple(self._frames.draw(self._snapshot(i)) for i in range(self.num_envs))

    def _snapshot(self, i: int) -> Any:
        raise NotImplementedError

    def __repr__(self) -> str:
        name = type(self).__name__
        spec_id = self.spec.id if getattr(self, "spec", None) is not None else ""
        return f"{name}({spec_id}, num_envs={self.num_envs})"


def _over_rows(arr: np.ndarray | None, values: np.ndarray, rows: np.ndarray, n: int
               ) -> np.ndarray:
    """An info array over all n sub-envs holding ``values`` at the sorted ``rows``: ``arr``
    (or zeros) with the values scattered in, or, for every row and no ``arr``, the values
    themselves (callers pass fresh arrays, never views of the rows' state)."""
    if arr is None and len(rows) == n:
        return values
    if arr is None:
        arr = np.zeros((n, *values.shape[1:]), dtype=values.dtype)
    arr[rows] = values
    return arr


def _masked(info: dict[str, Any], key: str, values: np.ndarray, mask: np.ndarray) -> None:
    info[key] = values
    info[f"_{key}"] = mask.copy()


class BrakeCrashVectorEnv(_NativeVectorEnv):
    """N BrakeCrash environments (of one version) stepped by one compiled call over the CPU cores.

    Accepts every argument of :class:`~brake_env.envs.crash.BrakeCrashEnv` (``version`` and
    ``params`` included, with the same meaning) plus ``num_envs``, ``autoreset_mode`` and
    ``num_threads`` (default: all cores; the results do not depend on it).
    """

    def __init__(self, num_envs: int = 1, autoreset_mode: Any = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, num_threads: int | None = None,
                 params: ModelParams | Mapping[str, Any] | None = None,
                 pulse: CrashPulse | None = None, config: CrashConfig | None = None,
                 version: str = CURRENT_VERSION, **options: Any):
        self.config = CrashConfig.from_options(config, **options)
        self.core = CrashCore(num_envs, version_params(version, params), pulse, self.config,
                              num_threads)
        self._init_spaces(self.core.n, autoreset_mode, render_mode, 25, version)
        self.dt = self.core.dt

    def _after_reset(self, rows: np.ndarray) -> None:
        if len(rows):
            self.core.observe_rows(np.ascontiguousarray(rows, dtype=np.int64))

    def _terminated(self) -> np.ndarray:
        return self.core.rows.done.copy()

    def _reset_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        if len(rows):
            self._common_info(info, rows)

    def _step_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        core = self.core
        n = self.num_envs
        mask = np.zeros(n, dtype=np.bool_)
        mask[rows] = True
        for k, name in enumerate(CRASH_TERMS):
            _masked(info, f"reward_{name}", _over_rows(None, core.terms[rows, k], rows, n), mask)
        self._common_info(info, rows)
        for i in rows[core.rows.done[rows]]:
            self._add_info(info, {"summary": core.summary(int(i))}, int(i))

    def _common_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        """Per-step keys of ``CrashCore.info_row`` as masked arrays."""
        core = self.core
        n = self.num_envs
        mask = info.get("_time")
        mask = np.zeros(n, dtype=np.bool_) if mask is None else mask.copy()
        mask[rows] = True

        def put(key: str, values: np.ndarray, m: np.ndarray = mask,
                where: np.ndarray = rows) -> None:
            info[key] = _over_rows(info.get(key), values, where, n)
            info[f"_{key}"] = m.copy()

        for key, values in core.info_arrays(rows).items():
            put(key, values)
        hit = rows[core.rows.impacted[rows]]
        if len(hit):
            pmask = info.get("_pre_impact_pedal_force")
            pmask = np.zeros(n, dtype=np.bool_) if pmask is None else pmask.copy()
            pmask[hit] = True
            pre = [core.pre_impact[i] for i in hit]
            for name in pre[0]:
                if name == "rejection_reasons":
                    values = np.empty(len(hit), dtype=object)
                    values[:] = [p[name] for p in pre]
                else:
                    values = np.array([p[name] for p in pre])
                put(f"pre_impact_{name}", values, pmask, hit)

    def _snapshot(self, i: int) -> Any:
        return self.core.snapshot(i)


class BrakePostureVectorEnv(_NativeVectorEnv):
    """N BrakePosture environments (of one version): the trials of a step run in one compiled
    call over the CPU cores.

    Accepts every argument of :class:`~brake_env.envs.posture.BrakePostureEnv` (``version`` and
    ``params`` included, with the same meaning) plus ``num_envs``, ``autoreset_mode`` and
    ``num_threads``.
    """

    def __init__(self, num_envs: int = 1, autoreset_mode: Any = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, num_threads: int | None = None,
                 params: ModelParams | Mapping[str, Any] | None = None,
                 pulse: CrashPulse | None = None, config: PostureConfig | None = None,
                 version: str = CURRENT_VERSION, **options: Any):
        self.config = PostureConfig.from_options(config, **options)
        self.core = PostureCore(num_envs, version_params(version, params), pulse, self.config,
                                num_threads)
        self._init_spaces(self.core.n, autoreset_mode, render_mode, 1, version)
        self._stepped = np.zeros(self.core.n, dtype=np.bool_)

    def _after_reset(self, rows: np.ndarray) -> None:
        self._stepped[rows] = False

    def _terminated(self) -> np.ndarray:
        return np.ones(self.num_envs, dtype=np.bool_)

    def _final_info(self, i: int) -> dict[str, Any]:
        return self.core.info_row(i)

    def _reset_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        for i in rows:
            self._add_info(info, self.core.info_reset(int(i)), int(i))

    def _step_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        self._stepped[rows] = True
        for i in rows:
            self._add_info(info, self.core.info_row(int(i)), int(i))

    def _snapshot(self, i: int) -> Any:
        return self.core.snapshot(i, bool(self._stepped[i]))


__all__ = ["BrakeCrashVectorEnv", "BrakePostureVectorEnv"]
