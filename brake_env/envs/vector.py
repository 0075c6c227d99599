"""Native vector environments: all sub-environments step in one compiled, GIL-free call.

``gym.make_vec("BrakeCrash-v0", num_envs=N, vectorization_mode="vector_entry_point")`` (and
``BrakePosture-v0``) return these.  Sub-environment i is bitwise identical to a single
environment reset with seed ``seed + i`` (or ``seed[i]``) and given the same actions.

Autoreset follows :class:`gymnasium.vector.AutoresetMode` (``autoreset_mode=`` argument):
``NEXT_STEP`` (default, as ``SyncVectorEnv``: the step after a sub-environment ended resets it,
returning its first observation with reward 0 and no termination), ``SAME_STEP`` (reset
immediately; the terminal observation and info are in ``info["final_obs"]`` /
``info["final_info"]``) or ``DISABLED`` (reset with ``reset(options={"reset_mask": mask})``).
Infos are batched the Gymnasium way: ``info[key]`` is an array over sub-environments with a
boolean mask ``info["_" + key]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from brake_env.envs import _common
from brake_env.envs.crash import CrashCore
from brake_env.envs.posture import PostureCore
from brake_env.simulator.batch import (
    C_T0,
    I_DONE,
    I_IMPACTED,
    I_K,
    I_STATUS,
    S_DIAG,
    S_DIAG_IMPACT,
    S_PEAK,
    S_T_END,
    S_TARGET,
    S_U,
    S_Y_IMPACT,
    TERM_NAMES,
)
from brake_env.simulator.derivative import D_ACCEL, D_BF, D_HAT_HEIGHT, D_HD, N_MUSCLES
from brake_env.simulator.integrator import PEAK_NAMES


def _mode(value: Any) -> AutoresetMode:
    if isinstance(value, AutoresetMode):
        return value
    try:
        return AutoresetMode(value)
    except ValueError:
        names = [m.value for m in AutoresetMode]
        raise ValueError(f"autoreset_mode must be an AutoresetMode or one of {names}, got "
                         f"{value!r}") from None


class _NativeVectorEnv(_common.PicklableRendererMixin, VectorEnv):
    """Autoreset, seeding and info batching around a ``CrashCore``/``PostureCore``."""

    core: Any

    def _init_spaces(self, num_envs: int, autoreset_mode: Any, render_mode: str | None,
                     render_fps: float) -> None:
        self.num_envs = num_envs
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
        self._all = np.arange(num_envs, dtype=np.int64)
        self._renderer = None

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
        options = dict(options or {})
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
        info: dict[str, Any] = {}
        self._reset_info(info, rows)
        return self.core.obs.copy(), info

    def _after_reset(self, rows: np.ndarray) -> None:
        pass

    # ---- step ------------------------------------------------------------------------------
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        stim = _common.to_stimulation(actions, self.core.raw_stimulation, (self.num_envs,))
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
        self.core.close()

    def __repr__(self) -> str:
        name = type(self).__name__
        spec_id = self.spec.id if getattr(self, "spec", None) is not None else ""
        return f"{name}({spec_id}, num_envs={self.num_envs})"


def _masked(info: dict[str, Any], key: str, values: np.ndarray, mask: np.ndarray) -> None:
    info[key] = values
    info[f"_{key}"] = mask.copy()


class BrakeCrashVectorEnv(_NativeVectorEnv):
    """N BrakeCrash-v0 environments stepped by one compiled call over the CPU cores.

    Accepts every argument of :class:`~brake_env.envs.crash.BrakeCrashEnv` plus ``num_envs``,
    ``autoreset_mode`` and ``num_threads`` (default: all cores; the results do not depend on it).
    """

    def __init__(self, num_envs: int = 1, autoreset_mode: Any = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, num_threads: int | None = None,
                 **kwargs: Any):
        self.core = CrashCore(num_envs, num_threads=num_threads, **kwargs)
        self._init_spaces(self.core.n, autoreset_mode, render_mode, 25)
        self.dt = self.core.dt

    def _after_reset(self, rows: np.ndarray) -> None:
        if len(rows):
            self.core.observe_rows(np.ascontiguousarray(rows, dtype=np.int64))

    def _terminated(self) -> np.ndarray:
        return self.core.I[:, I_DONE] != 0

    def _reset_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        if len(rows):
            self._common_info(info, rows)

    def _step_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        core = self.core
        n = self.num_envs
        mask = np.zeros(n, dtype=np.bool_)
        mask[rows] = True
        for k, name in enumerate(TERM_NAMES):
            values = np.zeros(n)
            values[rows] = core.terms[rows, k]
            _masked(info, f"reward_{name}", values, mask)
        self._common_info(info, rows)
        for i in rows[core.I[rows, I_DONE] != 0]:
            self._add_info(info, {"summary": core.summary(int(i))}, int(i))

    def _common_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        """Per-step keys of ``CrashCore.info_row`` as masked arrays (vectorized)."""
        core = self.core
        S, I = core.S, core.I
        n = self.num_envs
        mask = info.get("_time")
        mask = np.zeros(n, dtype=np.bool_) if mask is None else mask.copy()
        mask[rows] = True
        t0 = core.C[C_T0]

        def put(key: str, values: np.ndarray, dtype: Any, m: np.ndarray = mask,
                where: np.ndarray = rows) -> None:
            arr = info.get(key)
            if arr is None:
                arr = np.zeros((n, *values.shape[1:]), dtype=dtype)
            arr[where] = values
            info[key] = arr
            info[f"_{key}"] = m.copy()

        t = t0 + I[rows, I_K] * core.dt
        done = I[rows, I_DONE] != 0
        t = np.where(done, np.minimum(t, S[rows, S_T_END]), t) - t0
        impacted = I[rows, I_IMPACTED] != 0
        put("time", t, np.float64)
        put("time_to_impact", core.tti[rows] - t, np.float64)
        put("impacted", impacted, np.bool_)
        put("pedal_force", S[rows, S_DIAG + D_BF], np.float64)
        put("heel_distance", S[rows, S_DIAG + D_HD], np.float64)
        put("hat_com_height", S[rows, S_DIAG + D_HAT_HEIGHT], np.float64)
        put("vehicle_acceleration", S[rows, S_DIAG + D_ACCEL], np.float64)
        put("target_pedal_force", S[rows, S_TARGET], np.float64)
        put("stimulation", S[rows, S_U:S_U + N_MUSCLES], np.float64)
        for k, name in enumerate(PEAK_NAMES):
            put(f"peak_{name}", np.where(impacted, S[rows, S_PEAK + k], 0.0), np.float64)
        put("unstable", I[rows, I_STATUS] != 0, np.bool_)
        hit = rows[impacted]
        if len(hit):
            pmask = info.get("_pre_impact_pedal_force")
            pmask = np.zeros(n, dtype=np.bool_) if pmask is None else pmask.copy()
            pmask[hit] = True
            pr = core.scenario.params.protocol
            d = S[hit, S_DIAG_IMPACT:]
            y = S[hit, S_Y_IMPACT:]
            bf, hd, hat = d[:, D_BF], d[:, D_HD], d[:, D_HAT_HEIGHT]
            values = {
                "pedal_force": bf, "heel_distance": hd, "hip_angle": np.degrees(y[:, 3]),
                "knee_angle": np.degrees(y[:, 4]), "ankle_angle": np.degrees(y[:, 5]),
                "hat_com_height": hat,
            }
            bad_bf = ~((bf >= 0.0) & (bf <= pr.max_pedal_force))
            bad_hd = ~((hd >= 0.0) & (hd <= pr.max_heel_distance))
            bad_hat = ~(hat < pr.max_hat_com_height)
            reasons = np.empty(len(hit), dtype=object)
            for j in range(len(hit)):
                reasons[j] = tuple(r for r, bad in (("pedal_force", bad_bf[j]),
                                                    ("heel_distance", bad_hd[j]),
                                                    ("hat_com_height", bad_hat[j])) if bad)
            values["accepted"] = ~(bad_bf | bad_hd | bad_hat)
            values["rejection_reasons"] = reasons
            for name, v in values.items():
                put(f"pre_impact_{name}", v, v.dtype, pmask, hit)

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode is None:
            return None
        from brake_env.envs.rendering import Renderer, Snapshot
        from brake_env.simulator.batch import S_PEAK as SP
        from brake_env.simulator.batch import S_Y

        core = self.core
        if self._renderer is None:
            self._renderer = Renderer(core.scenario.params, title="BrakeCrash-v0")
        frames = []
        for i in range(self.num_envs):
            t = core.time_of(i)
            t_imp = float(core.tti[i])
            frames.append(self._renderer.draw(Snapshot(
                t, core.S[i, S_Y:S_Y + 9].copy(), core.S[i, S_DIAG:].copy(),
                bool(core.I[i, I_IMPACTED]), t - t_imp, float(core.S[i, S_TARGET]),
                core.S[i, SP:SP + 5].copy())))
        return tuple(frames)


class BrakePostureVectorEnv(_NativeVectorEnv):
    """N BrakePosture-v0 environments: the trials of a step run in two compiled calls
    (braking, crash) over the CPU cores.

    Accepts every argument of :class:`~brake_env.envs.posture.BrakePostureEnv` plus
    ``num_envs``, ``autoreset_mode`` and ``num_threads``.
    """

    def __init__(self, num_envs: int = 1, autoreset_mode: Any = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, num_threads: int | None = None,
                 **kwargs: Any):
        self.core = PostureCore(num_envs, num_threads=num_threads, **kwargs)
        self._init_spaces(self.core.n, autoreset_mode, render_mode, 1)

    def _terminated(self) -> np.ndarray:
        return np.ones(self.num_envs, dtype=np.bool_)

    def _final_info(self, i: int) -> dict[str, Any]:
        return self.core.info_row(i)

    def _reset_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        for i in rows:
            self._add_info(info, self.core.info_reset(int(i)), int(i))

    def _step_info(self, info: dict[str, Any], rows: np.ndarray) -> None:
        for i in rows:
            self._add_info(info, self.core.info_row(int(i)), int(i))

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode is None:
            return None
        from brake_env.envs.rendering import Renderer, Snapshot
        from brake_env.simulator.integrator import N_PEAKS

        core = self.core
        if self._renderer is None:
            self._renderer = Renderer(core.scenario.params, title="BrakePosture-v0")
        frames = []
        for i in range(self.num_envs):
            frames.append(self._renderer.draw(Snapshot(
                1.0, core.y_impact[i, :9].copy() if np.any(core.y_impact[i])
                else core.scenario.setup.seated[:9].copy(), core.diag[i].copy(), False, 0.0,
                float(core.target[i]), np.zeros(N_PEAKS))))
        return tuple(frames)


__all__ = ["BrakeCrashVectorEnv", "BrakePostureVectorEnv"]
