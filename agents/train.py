"""Training PPO and SAC agents (stable-baselines3) on the native vector environments (issue 9).

``brake-env train --algo ppo --env BrakePosture-v0 --steps 50000 --seed 0 --out DIR`` and, from
Python, :func:`train`.  The environment is :class:`~brake_env.envs.sb3.BrakeSB3VecEnv` (all
sub-environments in one compiled call over the cores), wrapped in ``VecMonitor`` and, where the
hyperparameters ask for it, ``VecNormalize``.

Hyperparameters come from RL Baselines3 Zoo YAML files, ``experiments/agents/hyperparams/
{ppo,sac}.yml``, one entry per environment id, in the zoo's format: ``n_envs``, ``n_timesteps``,
``policy``, ``normalize`` (true/false or a string of a dict of ``VecNormalize`` arguments),
``policy_kwargs`` (a string such as ``"dict(net_arch=[64, 64])"``), ``lin_<x>`` linear schedules,
and the algorithm's own arguments.  The same files drive ``python -m rl_zoo3.train ... -conf
experiments/agents/hyperparams/ppo.yml``.

Seeds (all disjoint, so evaluation never sees a training episode):

- training: sub-environment i of a run with ``--seed S`` is seeded ``S * 1000 + i`` (S < 1000,
  at most 1000 sub-environments), the networks and the algorithm with S;
- the EvalCallback: episode k of every evaluation is seeded ``EVAL_SEED_START + k`` (the same
  held-out episodes at every evaluation, so the curve compares like with like);
- ``brake-env evaluate``: ``TEST_SEED_START + k`` (:mod:`agents.evaluate`).

Layout of ``DIR``:

``run.json``
    The arguments that define the run (algorithm, env id and options, steps, seed, resolved
    hyperparameters, model parameter and env config hashes, brake_env version) and, once
    finished, the result: steps, wall time and env steps/s of every invocation, package
    versions, the last and best evaluation.  A second run on the same ``DIR`` with different
    arguments is refused (:class:`TrainError`, naming the differences).
``model.zip``, ``vecnormalize.pkl``
    The final model and its observation/reward normalisation (when used).
``checkpoints/``
    ``model_<steps>_steps.zip`` with its ``vecnormalize``, ``replay_buffer`` (SAC) and
    ``rngs`` (the environments' generators) files, and a ``.json`` marker written last: an
    interrupted run continues from the newest complete checkpoint when the same command is run
    again, up to the same total number of steps.  Older checkpoints are removed.  The
    continued run is not bitwise the uninterrupted one: the work since the checkpoint is done
    again from a fresh reset of the environments (with their saved generators).
``best/best_model.zip``, ``best/vecnormalize.pkl``, ``evaluations.npz``
    The EvalCallback's best model with the normalisation it was evaluated with, and its log
    (of the last invocation).
``eval.csv``
    Every evaluation of every invocation: env steps, wall time (s, summed over invocations),
    mean and SD of the held-out episode returns.
``tb/``
    TensorBoard logs (``tensorboard --logdir DIR/tb``).
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import pickle
import platform
import re
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

import brake_env  # noqa: F401  (registers the environments)
from agents.run_dirs import exclusive_lock, stored_run
from brake_env.registration import ENV_IDS

__all__ = [
    "ALGOS",
    "EVAL_SEED_START",
    "HYPERPARAMS_DIR",
    "MAX_SEED",
    "TEST_SEED_START",
    "Hyperparams",
    "TrainError",
    "TrainSummary",
    "TrainedPolicy",
    "load_hyperparams",
    "load_trained",
    "train",
    "training_seeds",
]

ALGOS = ("ppo", "sac")
"""Algorithms of ``brake-env train``."""
HYPERPARAMS_DIR = Path(__file__).resolve().parents[1] / "experiments" / "agents" / "hyperparams"
"""Where ``<algo>.yml`` lives (the RL Zoo format)."""
RUN_FORMAT = "brake-env-train/1"
"""Version of the run directory layout; part of the run's identity."""
MAX_SEED = 999
"""Largest ``--seed``: sub-environment seeds are ``seed * 1000 + i``."""
MAX_ENVS = 1000
"""Most sub-environments of a run (so that the seed blocks of two runs never overlap)."""
EVAL_SEED_START = 1_000_000
"""First episode seed of the EvalCallback's held-out episodes."""
TEST_SEED_START = 2_000_000
"""First episode seed of ``brake-env evaluate`` (disjoint from training and EvalCallback)."""
TORCH_THREADS = 1
"""Threads of torch while training (the simulation uses every core)."""
DEFAULT_EVAL_EPISODES = 16
"""Held-out episodes per evaluation during training."""
N_EVALUATIONS = 20
"""Evaluations per run when ``eval_freq`` is not given."""
N_CHECKPOINTS = 10
"""Checkpoints per run when ``checkpoint_freq`` is not given."""

RUN_JSON = "run.json"
MODEL = "model.zip"
VECNORMALIZE = "vecnormalize.pkl"
CHECKPOINT_DIR = "checkpoints"
BEST_DIR = "best"
BEST_MODEL = "best_model.zip"
TB_DIR = "tb"
MODELS = ("final", "best")
"""Which model of a run to load: the final one or the EvalCallback's best."""
EVAL_CSV = "eval.csv"
_PREFIX = "model"
_ZOO_ONLY_KEYS = ("env_wrapper", "vec_env_wrapper", "frame_stack", "callback")
"""RL Zoo keys that ``brake-env train`` does not implement (refused with a message)."""


class TrainError(ValueError):
    """Bad training arguments or a run directory that cannot be used (e.g. other arguments)."""


# ---------------------------------------------------------------------------------------------
# hyperparameters (RL Baselines3 Zoo format)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Hyperparams:
    """One resolved zoo entry.

    ``n_envs``: sub-environments; ``n_timesteps``: the file's default budget (env steps);
    ``policy``: SB3 policy name; ``normalize``: ``VecNormalize`` keyword arguments, or None for
    no normalisation; ``algo_kwargs``: the remaining keys, passed to the algorithm (schedules
    and ``policy_kwargs`` as Python objects); ``raw``: the entry as written in the file (what
    ``run.json`` records and compares).
    """

    n_envs: int
    n_timesteps: int
    policy: str
    normalize: dict[str, Any] | None
    algo_kwargs: dict[str, Any]
    raw: dict[str, Any]
    source: str


def _linear(initial: float) -> Callable[[float], float]:
    """The zoo's ``lin_<x>`` schedule: x at the start, falling linearly to 0 at the end
    (SB3 passes the remaining progress, 1 -> 0)."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def _policy_kwargs(text: str, where: str) -> dict[str, Any]:
    """A zoo ``policy_kwargs`` string such as ``"dict(net_arch=[64, 64], activation_fn=
    nn.Tanh)"`` as a dict; only ``dict`` and ``nn`` (torch.nn) are in scope."""
    from torch import nn

    try:
        value = eval(text, {"__builtins__": {}}, {"dict": dict, "nn": nn})  # noqa: S307
    except Exception as exc:  # noqa: BLE001 - any error in the user's expression
        raise TrainError(f"{where}: policy_kwargs {text!r} is not a valid expression "
                         f"({type(exc).__name__}: {exc})") from None
    if not isinstance(value, dict):
        raise TrainError(f"{where}: policy_kwargs must evaluate to a dict, got "
                         f"{type(value).__name__}")
    return value


def _normalize(value: Any, gamma: Any, where: str) -> dict[str, Any] | None:
    if isinstance(value, bool):
        kwargs: dict[str, Any] | None = {} if value else None
    elif isinstance(value, str):
        try:
            kwargs = eval(value, {"__builtins__": {}}, {"dict": dict})  # noqa: S307
        except Exception as exc:  # noqa: BLE001
            raise TrainError(f"{where}: normalize {value!r} is not a valid expression "
                             f"({exc})") from None
        if not isinstance(kwargs, dict):
            raise TrainError(f"{where}: normalize must be true, false or a dict, got {value!r}")
    else:
        raise TrainError(f"{where}: normalize must be true, false or a dict string, got "
                         f"{value!r}")
    if kwargs is not None and gamma is not None:
        # As the zoo does: the reward is normalised by the return of the algorithm's discount.
        kwargs.setdefault("gamma", float(gamma))
    return kwargs


def _whole(value: Any, name: str, minimum: int, where: str) -> int:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise TrainError(f"{where}: {name} must be a number, got {value!r}") from None
    if not math.isfinite(number) or number != int(number) or number < minimum:
        raise TrainError(f"{where}: {name} must be a whole number >= {minimum}, got {value!r}")
    return int(number)


def resolve_hyperparams(raw: Mapping[str, Any], where: str) -> Hyperparams:
    """A zoo entry (as read from YAML) as :class:`Hyperparams`; ``where`` names it in errors."""
    entry = dict(raw)
    refused = [k for k in _ZOO_ONLY_KEYS if k in entry]
    if refused:
        raise TrainError(f"{where}: brake-env train does not implement the zoo key(s) "
                         f"{refused}; remove them")
    n_envs = _whole(entry.pop("n_envs", 1), "n_envs", 1, where)
    if n_envs > MAX_ENVS:
        raise TrainError(f"{where}: n_envs must be at most {MAX_ENVS}, got {n_envs}")
    n_timesteps = _whole(entry.pop("n_timesteps", 100_000), "n_timesteps", 1, where)
    policy = str(entry.pop("policy", "MlpPolicy"))
    normalize = _normalize(entry.pop("normalize", False), entry.get("gamma"), where)
    kwargs: dict[str, Any] = {}
    for key, value in entry.items():
        if key == "policy_kwargs":
            kwargs[key] = _policy_kwargs(value, where) if isinstance(value, str) else value
        elif isinstance(value, str) and value.startswith("lin_"):
            try:
                kwargs[key] = _linear(float(value[len("lin_"):]))
            except ValueError:
                raise TrainError(f"{where}: {key} {value!r} is not a linear schedule "
                                 "'lin_<number>'") from None
        else:
            kwargs[key] = value
    return Hyperparams(n_envs, n_timesteps, policy, normalize, kwargs, dict(raw), where)


def load_hyperparams(algo: str, env_id: str, path: str | os.PathLike[str] | None = None
                     ) -> Hyperparams:
    """The entry ``env_id`` of ``path`` (default ``experiments/agents/hyperparams/<algo>.yml``)."""
    import yaml

    file = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    try:
        data = yaml.safe_load(file.read_text(encoding="utf-8"))
    except OSError as exc:
        raise TrainError(f"cannot read the hyperparameter file {file}: "
                         f"{exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise TrainError(f"hyperparameter file {file} is not valid YAML: {exc}") from None
    if not isinstance(data, dict) or env_id not in data:
        known = sorted(data) if isinstance(data, dict) else []
        raise TrainError(f"hyperparameter file {file} has no entry for {env_id} (entries: "
                         f"{known})")
    if not isinstance(data[env_id], dict):
        raise TrainError(f"{file}: the entry {env_id} must be a mapping of hyperparameters")
    return resolve_hyperparams(data[env_id], f"{file} [{env_id}]")


# ---------------------------------------------------------------------------------------------
# environments
# ---------------------------------------------------------------------------------------------


def training_seeds(seed: int, n_envs: int) -> list[int]:
    """Episode-stream seeds of the training sub-environments: ``seed * 1000 + i``."""
    return [seed * MAX_ENVS + i for i in range(n_envs)]


def _vec_env(env_id: str, n_envs: int, env_kwargs: Mapping[str, Any]) -> Any:
    from stable_baselines3.common.vec_env import VecMonitor

    from brake_env.envs.sb3 import BrakeSB3VecEnv

    try:
        venv = BrakeSB3VecEnv(env_id, num_envs=n_envs, **dict(env_kwargs))
    except (TypeError, ValueError) as exc:
        raise TrainError(f"bad options for {env_id}: {exc}") from None
    return VecMonitor(venv)


def _native(venv: Any) -> Any:
    """The native brake-env vector environment under the SB3 wrappers."""
    from brake_env.envs.sb3 import BrakeSB3VecEnv

    while not isinstance(venv, BrakeSB3VecEnv):
        venv = venv.venv
    return venv.venv


# ---------------------------------------------------------------------------------------------
# the run directory: identity, lock, checkpoints
# ---------------------------------------------------------------------------------------------


def _now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _write_json(path: Path, obj: Any) -> None:
    _atomic_write_text(path, json.dumps(obj, indent=2, allow_nan=False, default=str) + "\n")


def _env_config(env_id: str, env_kwargs: Mapping[str, Any]) -> Any:
    from brake_env.envs.config import CrashConfig, PostureConfig
    from brake_env.registration import env_name

    cls = PostureConfig if env_name(env_id) == "BrakePosture" else CrashConfig
    try:
        return cls.from_options(None, **dict(env_kwargs))
    except (TypeError, ValueError) as exc:
        raise TrainError(f"bad options for {env_id}: {exc}") from None


def _identity(algo: str, env_id: str, env_kwargs: Mapping[str, Any], steps: int, seed: int,
              hp: Hyperparams) -> dict[str, Any]:
    from brake_env.presets import version_defaults
    from brake_env.registration import ENV_VERSIONS

    return {
        "format": RUN_FORMAT,
        "algo": algo,
        "env_id": env_id,
        "env_kwargs": dict(env_kwargs),
        "env_config_hash": _env_config(env_id, env_kwargs).hash,
        "steps": steps,
        "seed": seed,
        "hyperparams": hp.raw,
        "params_hash": version_defaults(ENV_VERSIONS[env_id]).hash,
        "brake_env_version": brake_env.__version__,
    }


_IDENTITY_LABELS = {
    "format": "run directory format",
    "algo": "algorithm (--algo)",
    "env_id": "environment (--env)",
    "env_kwargs": "environment options (--env-option)",
    "env_config_hash": "environment configuration (config hash)",
    "steps": "total env steps (--steps)",
    "seed": "seed (--seed)",
    "hyperparams": "hyperparameters",
    "params_hash": "model parameters (params hash)",
    "brake_env_version": "brake_env version",
}


def _check_run_dir(out: Path, identity: dict[str, Any]) -> dict[str, Any] | None:
    """The stored run record if its arguments match ``identity``; None for a new directory."""
    return stored_run(out, RUN_JSON, identity, _IDENTITY_LABELS,
                      (MODEL, CHECKPOINT_DIR, EVAL_CSV, BEST_DIR, TB_DIR), "a training run",
                      TrainError)


def _checkpoint_file(directory: Path, steps: int, kind: str, ext: str) -> Path:
    return directory / f"{_PREFIX}_{kind}{steps}_steps.{ext}"


def latest_checkpoint(directory: Path) -> int | None:
    """Env steps of the newest complete checkpoint in ``directory`` (its ``.json`` marker is
    written after every other file), or None."""
    steps = []
    for marker in directory.glob(f"{_PREFIX}_*_steps.json"):
        match = re.fullmatch(rf"{_PREFIX}_(\d+)_steps\.json", marker.name)
        if match and _checkpoint_file(directory, int(match[1]), "", "zip").exists():
            steps.append(int(match[1]))
    return max(steps) if steps else None


def _make_checkpoint_callback(directory: Path, every_calls: int) -> Any:
    from stable_baselines3.common.callbacks import CheckpointCallback

    class Checkpoints(CheckpointCallback):
        """SB3's checkpoints plus the environments' generators and a marker written last;
        checkpoints older than the newest complete one are removed."""

        def _on_step(self) -> bool:
            saving = self.n_calls % self.save_freq == 0
            result = super()._on_step()
            if saving:
                steps = self.num_timesteps
                with open(_checkpoint_file(directory, steps, "rngs_", "pkl"), "wb") as fh:
                    pickle.dump(_native(self.training_env).np_random_generators, fh)
                _write_json(_checkpoint_file(directory, steps, "", "json"),
                            {"num_timesteps": steps, "saved_utc": _now()})
                for old in directory.glob(f"{_PREFIX}_*"):
                    match = re.search(r"_(\d+)_steps\.", old.name)
                    if match and int(match[1]) < steps:
                        old.unlink(missing_ok=True)
            return result

    return Checkpoints(every_calls, str(directory), name_prefix=_PREFIX,
                       save_replay_buffer=True, save_vecnormalize=True)


def _make_eval_callback(out: Path, eval_env: Any, every_calls: int, episodes: int,
                        wall_offset: float, t_start: float) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class SaveBestNormalization(BaseCallback):
        """Beside ``best/best_model.zip``: the normalisation statistics it was evaluated with."""

        def _on_step(self) -> bool:
            norm = self.model.get_vec_normalize_env()
            if norm is not None:
                norm.save(str(out / BEST_DIR / VECNORMALIZE))
            return True

    class HeldOutEval(EvalCallback):
        """EvalCallback on the same held-out episodes every time (seeds EVAL_SEED_START + k),
        appending each result to ``eval.csv`` with the wall time."""

        def _on_step(self) -> bool:
            due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            if due:
                self.eval_env.seed(EVAL_SEED_START)
            result = super()._on_step()
            if due:
                _append_eval(out / EVAL_CSV, self.num_timesteps,
                             wall_offset + time.perf_counter() - t_start, self.last_mean_reward,
                             float(np.std(self.evaluations_results[-1])))
            return result

    callback = HeldOutEval(eval_env, n_eval_episodes=episodes, eval_freq=every_calls,
                           best_model_save_path=str(out / BEST_DIR), log_path=str(out),
                           deterministic=True, verbose=0,
                           callback_on_new_best=SaveBestNormalization())
    # After a resume, best/ is replaced only by a model better than every earlier evaluation.
    earlier = [row["mean_return"] for row in read_eval_curve(out)]
    if earlier:
        callback.best_mean_reward = max(earlier)
    return callback


EVAL_COLUMNS = ("timesteps", "wall_time_s", "mean_return", "std_return")


def _append_eval(path: Path, steps: int, wall: float, mean: float, std: float) -> None:
    new = not path.exists()
    with open(path, "a", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        if new:
            writer.writerow(EVAL_COLUMNS)
        writer.writerow([steps, f"{wall:.3f}", repr(float(mean)), repr(float(std))])


def read_eval_curve(run_dir: str | os.PathLike[str]) -> list[dict[str, float]]:
    """The rows of ``DIR/eval.csv`` (empty if no evaluation has run yet)."""
    path = Path(run_dir) / EVAL_CSV
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


# ---------------------------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------------------------


@dataclass
class TrainSummary:
    """What :func:`train` did.  ``num_timesteps``: env steps of the final model (at least the
    requested ``steps``: PPO finishes its last rollout); ``resumed_from``: env steps of the
    checkpoint this invocation continued from (None: started afresh or already finished);
    ``steps_this_run``, ``wall_time_s`` (s) and ``steps_per_second`` describe this
    invocation, ``total_wall_time_s`` all of them."""

    out_dir: Path
    algo: str
    env_id: str
    num_timesteps: int
    resumed_from: int | None
    already_finished: bool
    steps_this_run: int
    wall_time_s: float
    steps_per_second: float | None
    total_wall_time_s: float
    model_path: Path
    vecnormalize_path: Path | None
    last_eval: dict[str, float] | None
    best_eval: dict[str, float] | None
    record: dict[str, Any] = field(default_factory=dict, repr=False)


def _versions() -> dict[str, str]:
    import gymnasium
    import numba
    import stable_baselines3
    import torch

    return {"brake_env": brake_env.__version__, "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__, "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "gymnasium": gymnasium.__version__}


def _load_model(cls: Any, path: Path, **kwargs: Any) -> Any:
    """``cls.load(path)`` on the CPU.  An off-policy model saved with n-step returns keeps them
    in its replay buffer class and arguments; SB3 re-reads its ``n_steps`` too and warns that
    it is ignored, which is true and harmless, so that one warning is silenced."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom "
                                r"`replay_buffer_class` \(`NStepReplayBuffer`\)")
        return cls.load(str(path), device="cpu", **kwargs)


def _algo_class(algo: str) -> Any:
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]


def _check_args(algo: str, env_id: str, steps: Any, seed: Any) -> None:
    if algo not in ALGOS:
        raise TrainError(f"unknown algorithm {algo!r}; choose one of {', '.join(ALGOS)}")
    if env_id not in ENV_IDS:
        raise TrainError(f"unknown environment {env_id!r}; choose one of {', '.join(ENV_IDS)}")
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
        raise TrainError(f"steps must be a whole number >= 1, got {steps!r}")
    if (isinstance(seed, bool) or not isinstance(seed, int | np.integer)
            or not 0 <= seed <= MAX_SEED):
        raise TrainError(f"seed must be a whole number in [0, {MAX_SEED}], got {seed!r}")


def train(out_dir: str | os.PathLike[str], algo: str, env_id: str, steps: int | None = None,
          seed: int = 0, env_kwargs: Mapping[str, Any] | None = None,
          hyperparams_file: str | os.PathLike[str] | None = None,
          eval_freq: int | None = None, eval_episodes: int = DEFAULT_EVAL_EPISODES,
          checkpoint_freq: int | None = None, progress: bool = True,
          verbose: int = 0) -> TrainSummary:
    """Train (or resume, or find finished) one agent in ``out_dir``.

    Parameters
    ----------
    out_dir : run directory (created).  If it holds a run, the arguments must be the same; an
        interrupted run continues from its newest complete checkpoint, a finished one is left
        as it is.
    algo : ``"ppo"`` or ``"sac"``.
    env_id : ``"BrakePosture-v0"`` or ``"BrakeCrash-v0"``.
    steps : total env steps (default: the hyperparameter file's ``n_timesteps``).
    seed : 0-999; networks, algorithm and the training episodes (sub-env i: seed * 1000 + i).
    env_kwargs : environment options (e.g. ``{"randomize_context": True}``).
    hyperparams_file : a zoo YAML file (default ``experiments/agents/hyperparams/<algo>.yml``).
    eval_freq : env steps between evaluations on the held-out episodes (default: steps / 20).
    eval_episodes : held-out episodes per evaluation.
    checkpoint_freq : env steps between checkpoints (default: steps / 10).
    progress : SB3's progress bar (tqdm + rich) on stderr.
    verbose : SB3 verbosity (0 silent, 1 training statistics).

    Raises
    ------
    TrainError (a ValueError)
        Bad arguments or hyperparameters, or a directory holding another run (the message names
        the differences).
    """
    t_start = time.perf_counter()
    env_kwargs = dict(env_kwargs or {})
    _check_args(algo, env_id, steps if steps is not None else 1, seed)
    hp = load_hyperparams(algo, env_id, hyperparams_file)
    steps = int(hp.n_timesteps if steps is None else steps)
    seed = int(seed)
    if eval_episodes < 1:
        raise TrainError(f"eval_episodes must be >= 1, got {eval_episodes}")
    for name, value in (("eval_freq", eval_freq), ("checkpoint_freq", checkpoint_freq)):
        if value is not None and value < 1:
            raise TrainError(f"{name} must be >= 1 env steps, got {value}")
    identity = _identity(algo, env_id, env_kwargs, steps, seed, hp)

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise TrainError(f"{out} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    with exclusive_lock(out, "brake-env train", TrainError):
        record = _check_run_dir(out, identity)
        if record is None:
            record = {"arguments": identity, "created_utc": _now(), "runs": [],
                      "finished": False}
            _write_json(out / RUN_JSON, record)
        if record.get("finished") and (out / MODEL).exists():
            return _summary(out, record, None, True, 0, time.perf_counter() - t_start)
        return _run(out, record, hp, algo, env_id, env_kwargs, steps, seed, eval_freq,
                    eval_episodes, checkpoint_freq, progress, verbose, t_start)


def _run(out: Path, record: dict[str, Any], hp: Hyperparams, algo: str, env_id: str,
         env_kwargs: dict[str, Any], steps: int, seed: int, eval_freq: int | None,
         eval_episodes: int, checkpoint_freq: int | None, progress: bool, verbose: int,
         t_start: float) -> TrainSummary:
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecNormalize

    # The networks are small; two torch threads competing with the simulation's threads on
    # two cores made SAC's gradient steps 40 times slower (152 vs 3.8 ms, measured).
    torch.set_num_threads(TORCH_THREADS)
    cls = _algo_class(algo)
    ckpt_dir = out / CHECKPOINT_DIR
    resume = latest_checkpoint(ckpt_dir) if ckpt_dir.is_dir() else None
    venv = _vec_env(env_id, hp.n_envs, env_kwargs)
    eval_n = min(eval_episodes, MAX_ENVS)
    eval_env = _vec_env(env_id, eval_n, env_kwargs)
    if hp.normalize is not None:
        eval_env = VecNormalize(eval_env, training=False, norm_reward=False,
                                **{k: v for k, v in hp.normalize.items()
                                   if k not in ("norm_reward", "training")})
    if resume is None:
        if hp.normalize is not None:
            venv = VecNormalize(venv, **hp.normalize)
        try:
            model = cls(hp.policy, venv, seed=seed, verbose=verbose, device="cpu",
                        tensorboard_log=str(out / TB_DIR), **hp.algo_kwargs)
        except (TypeError, ValueError, AssertionError) as exc:
            # SB3 checks some values with assert (e.g. a learning rate that is not a number)
            raise TrainError(f"{hp.source}: the {algo.upper()} arguments are not valid: "
                             f"{type(exc).__name__}: {exc}") from None
        venv.seed(seed * MAX_ENVS)
    else:
        norm_path = _checkpoint_file(ckpt_dir, resume, "vecnormalize_", "pkl")
        if hp.normalize is not None:
            venv = VecNormalize.load(str(norm_path), venv)
        model = _load_model(cls, _checkpoint_file(ckpt_dir, resume, "", "zip"), env=venv,
                            tensorboard_log=str(out / TB_DIR))
        buffer = _checkpoint_file(ckpt_dir, resume, "replay_buffer_", "pkl")
        if hasattr(model, "replay_buffer") and buffer.exists():
            model.load_replay_buffer(str(buffer))
        with open(_checkpoint_file(ckpt_dir, resume, "rngs_", "pkl"), "rb") as fh:
            rngs = pickle.load(fh)
        _native(venv)._rngs[:] = rngs

    wall_before = float(sum(r.get("wall_time_s", 0.0) for r in record["runs"]))
    start_steps = int(model.num_timesteps)
    every_eval = eval_freq or max(1, steps // N_EVALUATIONS)
    every_ckpt = checkpoint_freq or max(1, steps // N_CHECKPOINTS)
    ckpt_dir.mkdir(exist_ok=True)
    callbacks = CallbackList([
        _make_checkpoint_callback(ckpt_dir, max(1, every_ckpt // hp.n_envs)),
        _make_eval_callback(out, eval_env, max(1, every_eval // hp.n_envs), eval_episodes,
                            wall_before, t_start),
    ])
    run_entry: dict[str, Any] = {"started_utc": _now(), "resumed_from": resume,
                                 "start_timesteps": start_steps, "finished": False}
    record["runs"].append(run_entry)
    _write_json(out / RUN_JSON, record)
    t_learn = time.perf_counter()
    try:
        model.learn(total_timesteps=max(0, steps - start_steps), callback=callbacks,
                    reset_num_timesteps=resume is None, progress_bar=progress,
                    tb_log_name=f"{algo}_{env_id}_seed{seed}")
    finally:
        learn_time = time.perf_counter() - t_learn
        run_entry.update({"end_timesteps": int(model.num_timesteps),
                          "learn_time_s": learn_time,
                          "wall_time_s": time.perf_counter() - t_start})
        _write_json(out / RUN_JSON, record)
        venv.close()
        eval_env.close()
    model.save(str(out / MODEL))
    if hp.normalize is not None:
        model.get_vec_normalize_env().save(str(out / VECNORMALIZE))
    done = int(model.num_timesteps) - start_steps
    run_entry.update({"finished": True, "steps": done,
                      "steps_per_second": done / learn_time if learn_time > 0 else None,
                      "wall_time_s": time.perf_counter() - t_start})
    record.update({"finished": True, "versions": _versions(), "num_timesteps":
                   int(model.num_timesteps), "finished_utc": _now()})
    summary = _summary(out, record, resume, False, done, time.perf_counter() - t_start)
    record.update({"total_wall_time_s": summary.total_wall_time_s,
                   "steps_per_second": summary.steps_per_second,
                   "last_eval": summary.last_eval, "best_eval": summary.best_eval})
    _write_json(out / RUN_JSON, record)
    summary.record = record
    return summary


def _summary(out: Path, record: dict[str, Any], resume: int | None, already: bool,
             done: int, wall: float) -> TrainSummary:
    curve = read_eval_curve(out)
    # Interrupted invocations count too: their steps up to the interruption, their time.
    learn = sum(float(r.get("learn_time_s", 0.0)) for r in record["runs"])
    steps = sum(int(r.get("end_timesteps", r.get("start_timesteps", 0)))
                - int(r.get("start_timesteps", 0)) for r in record["runs"])
    norm = out / VECNORMALIZE
    return TrainSummary(
        out_dir=out, algo=record["arguments"]["algo"], env_id=record["arguments"]["env_id"],
        num_timesteps=int(record.get("num_timesteps", 0)), resumed_from=resume,
        already_finished=already, steps_this_run=done, wall_time_s=wall,
        steps_per_second=(steps / learn) if learn > 0 else None,
        total_wall_time_s=float(sum(r.get("wall_time_s", 0.0) for r in record["runs"])),
        model_path=out / MODEL, vecnormalize_path=norm if norm.exists() else None,
        last_eval=curve[-1] if curve else None,
        best_eval=max(curve, key=lambda r: r["mean_return"]) if curve else None,
        record=record)


# ---------------------------------------------------------------------------------------------
# a trained policy, for evaluation
# ---------------------------------------------------------------------------------------------


@dataclass
class TrainedPolicy:
    """A finished run loaded for acting: ``model`` (SB3), ``normalizer`` (the run's
    ``VecNormalize`` statistics, or None), the run's ``env_id``, ``env_kwargs`` and record."""

    model: Any
    normalizer: Any
    env_id: str
    env_kwargs: dict[str, Any]
    record: dict[str, Any]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions (n, 6) for raw observations (n, obs_dim)."""
        if self.normalizer is not None:
            obs = self.normalizer.normalize_obs(obs)
        actions, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(actions, dtype=np.float64)


def load_trained(run_dir: str | os.PathLike[str], which: str = "final") -> TrainedPolicy:
    """The final model of a finished ``brake-env train`` directory, or (``which="best"``) the
    EvalCallback's best one (``best/``: the model and the normalisation it was evaluated
    with)."""
    if which not in MODELS:
        raise TrainError(f"which must be one of {MODELS}, got {which!r}")
    out = Path(run_dir)
    try:
        record = json.loads((out / RUN_JSON).read_text(encoding="utf-8"))
        args = record["arguments"]
    except (OSError, ValueError, KeyError) as exc:
        raise TrainError(f"{out} is not a brake-env train directory (no readable {RUN_JSON}: "
                         f"{exc})") from None
    if not record.get("finished") or not (out / MODEL).exists():
        raise TrainError(f"the training run in {out} has not finished: run the same "
                         "'brake-env train' command again to complete it")
    folder, name = (out, MODEL) if which == "final" else (out / BEST_DIR, BEST_MODEL)
    if not (folder / name).exists():
        raise TrainError(f"{out} has no {which} model ({folder / name})")
    try:
        model = _load_model(_algo_class(args["algo"]), folder / name)
    except Exception as exc:  # noqa: BLE001 - SB3 and zipfile raise many kinds on a bad file
        raise TrainError(f"cannot load the {which} model {folder / name}: "
                         f"{type(exc).__name__}: {exc}") from None
    raw = args["hyperparams"]
    normalized = _normalize(raw.get("normalize", False), raw.get("gamma"), str(out / RUN_JSON))
    normalizer = None
    if normalized is not None:
        if not (folder / VECNORMALIZE).exists():
            raise TrainError(f"{folder / VECNORMALIZE} is missing: the run was trained on "
                             "normalised observations, and its policy acts only through the "
                             "statistics saved there")
        try:
            with open(folder / VECNORMALIZE, "rb") as fh:
                normalizer = pickle.load(fh)
            normalizer.training = False
        except Exception as exc:  # noqa: BLE001 - unpickling a damaged file raises anything
            raise TrainError(f"cannot load the normalisation statistics {folder / VECNORMALIZE}"
                             f": {type(exc).__name__}: {exc}") from None
    return TrainedPolicy(model, normalizer, args["env_id"], dict(args["env_kwargs"]), record)
