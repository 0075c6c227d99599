"""A CMA-ES yardstick (issue 9): the strongest non-RL answer the RL agents must reach.

Direct search with the maintained ``cma`` package over the six muscle actions, evaluated in
batches by the native vector environments (one generation = one compiled, GIL-free call over
the CPU cores):

- :func:`best_posture_stimulation`: BrakePosture-v0 (one-step episodes), the action that
  maximises the episode reward of one context.  The reward is deterministic for a fixed
  context, so every candidate is evaluated exactly once and no per-candidate seeds are needed.
- :func:`best_constant_crash_stimulation`: BrakeCrash-v0, the best *constant* action (the same
  six values at every 100 Hz step) by mean episode return over a fixed list of episode seeds
  (common random numbers: every candidate meets the same impact times and contexts).
- Baselines on the same interfaces: :func:`relaxed_reward` (all actions -1, stimulation 0, the
  floor a do-nothing driver gets), :func:`random_rewards` (uniform random actions),
  :func:`relaxed_crash_return` and :func:`constant_crash_return`.

Choices (the same for both searches):

- Search space: the environment's action box, ``[-1, 1]^6`` by default (stimulation
  ``u = (a + 1) / 2``; ``env_kwargs={"raw_stimulation": True}`` searches ``[0, 1]^6``).  Bounds
  are handled by cma's ``bounds`` option (its default ``BoundTransform``: every candidate
  returned by ``ask()`` lies in the box, so the environment never clips).
- Start: the box centre (stimulation 0.5 for every muscle), ``sigma0`` = a quarter of the box
  width (0.5 on ``[-1, 1]``), the usual recommendation for a bounded search.
- Population: 12 (cma's default for 6 dimensions is 9; 12 fills both cores evenly and explores
  a little more widely).  ``seed`` seeds cma (``seed + 1``, cma treats 0 as "random").
- Budget: ``evaluations`` counts candidates (BrakePosture-v0: one episode each; BrakeCrash-v0:
  ``len(seeds)`` episodes each).  Default 960 posture candidates = 80 generations, about 20-25 s
  on 2 cores (one trial, braking plus crash, is about 23 ms of one core).  The search stops at
  the budget or at cma's own termination criteria, whichever comes first.

Units: actions and stimulations are dimensionless, shape (6,), in the muscle order of
``brake_env.params.MUSCLE_NAMES`` (glutei, hamstrings, rectus femoris, vasti, gastrocnemius,
soleus); rewards are dimensionless (forces over body weight, see ``brake_env/envs/rewards.py``);
wall times are seconds.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

import brake_env  # noqa: F401  (registers the environments)
from brake_env.envs.actions import to_stimulation

POSTURE_ID = "BrakePosture-v1"
CRASH_ID = "BrakeCrash-v1"
"""The ids the yardsticks run (the current version); ``env_kwargs={"version": "v0"}`` runs them
on another version's defaults, as :mod:`agents.evaluate` does for a run of that version."""
POPSIZE = 12
"""Candidates per CMA-ES generation."""
POSTURE_EVALUATIONS = 960
"""Default BrakePosture-v0 budget (candidates = episodes), about 20-25 s on 2 cores."""
CRASH_EVALUATIONS = 240
"""Default BrakeCrash-v0 budget (candidates; each runs ``len(seeds)`` episodes)."""
CONTEXT_SEED = 0
"""Seed of every BrakePosture-v0 reset: it only matters for context entries that are drawn
(``randomize_context=True`` and a context that does not pin them), and then every candidate
meets the same draw."""


@dataclass
class YardstickResult:
    """The best action found (or a baseline's) and how it was found.

    ``action``: (6,) in the environment's action box; ``stimulation``: (6,) in [0, 1], what
    the muscles receive; ``reward``: the episode reward (BrakePosture-v0) or the mean episode
    return over the seeds (BrakeCrash-v0); ``returns``: per-episode values behind ``reward``
    (shape (1,) or (len(seeds),)); ``terms``: the reward terms ``reward_<name>`` from ``info``
    (BrakeCrash-v0: summed over each episode, then averaged over the seeds); ``summary``: the
    episode's ``info["summary"]`` (BrakeCrash-v0: the first seed's; all of them in
    ``summaries``); ``episodes``: episodes simulated; ``wall_time``: s; ``history``: best
    reward of each generation (not cumulative); ``context``: the reset options used.
    """

    action: np.ndarray
    stimulation: np.ndarray
    reward: float
    returns: np.ndarray
    terms: dict[str, float]
    summary: dict[str, Any]
    episodes: int
    wall_time: float
    history: list[float] = field(default_factory=list)
    context: dict[str, Any] | None = None
    summaries: list[dict[str, Any]] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)


def info_row(info: Mapping[str, Any], i: int) -> dict[str, Any]:
    """Sub-environment i's entries of a batched Gymnasium info dict (masks dropped)."""
    out: dict[str, Any] = {}
    for key, values in info.items():
        if key.startswith("_"):
            continue
        mask = info.get(f"_{key}")
        if mask is not None and not mask[i]:
            continue
        if isinstance(values, Mapping):
            out[key] = info_row(values, i)
        else:
            v = values[i]
            out[key] = v.item() if isinstance(v, np.generic) else v
    return out


def _bounds(space: gym.spaces.Box) -> tuple[float, float]:
    return float(space.low.flat[0]), float(space.high.flat[0])


def _raw(env_kwargs: Mapping[str, Any] | None) -> bool:
    return bool((env_kwargs or {}).get("raw_stimulation", False))


# ---- BrakePosture-v0 -----------------------------------------------------------------------

class _PostureBatch:
    """Evaluates (n, 6) actions on one context in a BrakePosture-v0 vector env (no autoreset;
    every batch is a fresh reset with the context's options)."""

    def __init__(self, n: int, context: Mapping[str, Any] | None,
                 env_kwargs: Mapping[str, Any] | None):
        self.n = n
        self.context = dict(context) if context is not None else None
        self.env = gym.make_vec(POSTURE_ID, num_envs=n, vectorization_mode="vector_entry_point",
                                autoreset_mode=AutoresetMode.DISABLED, **dict(env_kwargs or {}))
        self.low, self.high = _bounds(self.env.single_action_space)
        self.episodes = 0

    def __call__(self, actions: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """Rewards (n,) and the batched info of the n actions."""
        self.env.reset(seed=[CONTEXT_SEED] * self.n, options=self.context)
        _, rewards, _, _, info = self.env.step(actions)
        self.episodes += self.n
        return np.asarray(rewards, dtype=np.float64), info

    def close(self) -> None:
        self.env.close()


def _posture_result(action: np.ndarray, reward: float, info_row: dict[str, Any],
                    raw: bool) -> YardstickResult:
    terms = {k: float(v) for k, v in info_row.items() if k.startswith("reward_")}
    return YardstickResult(action=np.array(action, dtype=np.float64),
                           stimulation=to_stimulation(action, raw), reward=float(reward),
                           returns=np.array([reward]), terms=terms,
                           summary=dict(info_row.get("summary", {})), episodes=0,
                           wall_time=0.0)


def _strategy(low: float, high: float, popsize: int, seed: int, sigma0: float | None) -> Any:
    """CMA-ES over the six actions in [low, high], started at the box centre with a step of a
    quarter of its width (or ``sigma0``)."""
    import cma

    sigma = 0.25 * (high - low) if sigma0 is None else float(sigma0)
    return cma.CMAEvolutionStrategy(np.full(6, 0.5 * (low + high)), sigma,
                                    {"bounds": [low, high], "popsize": popsize,
                                     "seed": seed + 1, "verbose": -9})


def best_posture_stimulation(context: Mapping[str, Any] | None = None, *,
                             evaluations: int = POSTURE_EVALUATIONS, seed: int = 0,
                             env_kwargs: Mapping[str, Any] | None = None,
                             popsize: int = POPSIZE, sigma0: float | None = None
                             ) -> YardstickResult:
    """CMA-ES over the six BrakePosture-v0 actions, maximising the episode reward of one
    context.

    ``context``: ``reset(options=...)`` keys ``target_pedal_force`` (N), ``delta_v`` (m/s),
    ``pulse_duration`` (s); None = the environment's default context (400 N, the half-sine
    pulse of 17.083 m/s in 0.1 s).  ``evaluations``: candidate budget (= episodes, rounded up
    to whole generations of ``popsize``).  ``seed``: the optimiser's seed.  ``env_kwargs``:
    constructor arguments of the environment (weights, ``params``, ``raw_stimulation``...).
    ``sigma0``: initial step size in action units (default: a quarter of the box width).
    Returns the best candidate seen (its reward, terms and summary are those the vector env
    reported for it) and the per-generation best rewards.
    """
    t0 = time.perf_counter()
    batch = _PostureBatch(popsize, context, env_kwargs)
    es = _strategy(batch.low, batch.high, popsize, seed, sigma0)
    best: tuple[float, np.ndarray, dict[str, Any]] | None = None
    history: list[float] = []
    try:
        while batch.episodes < evaluations and not es.stop():
            candidates = es.ask()
            actions = np.array(candidates, dtype=np.float64)
            rewards, info = batch(actions)
            k = int(np.argmax(rewards))
            history.append(float(rewards[k]))
            if best is None or rewards[k] > best[0]:
                best = (float(rewards[k]), actions[k].copy(), info_row(info, k))
            es.tell(candidates, list(-rewards))
    finally:
        batch.close()
    assert best is not None
    result = _posture_result(best[1], best[0], best[2], _raw(env_kwargs))
    result.episodes = batch.episodes
    result.wall_time = time.perf_counter() - t0
    result.history = history
    result.context = dict(context) if context is not None else None
    return result


def relaxed_reward(context: Mapping[str, Any] | None = None, *,
                   env_kwargs: Mapping[str, Any] | None = None) -> YardstickResult:
    """The floor: every action at the box's low end (stimulation 0, the relaxed driver does
    not brake), one BrakePosture-v0 episode on ``context`` (as in
    :func:`best_posture_stimulation`)."""
    t0 = time.perf_counter()
    batch = _PostureBatch(1, context, env_kwargs)
    try:
        action = np.full((1, 6), batch.low)
        rewards, info = batch(action)
    finally:
        batch.close()
    result = _posture_result(action[0], rewards[0], info_row(info, 0), _raw(env_kwargs))
    result.episodes = 1
    result.wall_time = time.perf_counter() - t0
    result.context = dict(context) if context is not None else None
    return result


def random_rewards(context: Mapping[str, Any] | None = None, n: int = 100, seed: int = 0, *,
                   env_kwargs: Mapping[str, Any] | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Rewards (n,) of n actions drawn uniformly from the action box
    (``numpy.random.default_rng(seed)``), and the actions (n, 6), on ``context``; all n in one
    vector-env step."""
    batch = _PostureBatch(n, context, env_kwargs)
    try:
        actions = np.random.default_rng(seed).uniform(batch.low, batch.high, (n, 6))
        rewards, _ = batch(actions)
    finally:
        batch.close()
    return rewards, actions


# ---- BrakeCrash-v0 -------------------------------------------------------------------------

class _CrashBatch:
    """Evaluates m constant actions on every seed: a BrakeCrash-v0 vector env of
    m x len(seeds) rows (row ``c * len(seeds) + s`` = candidate c on seed s)."""

    def __init__(self, m: int, seeds: Sequence[int], env_kwargs: Mapping[str, Any] | None):
        self.m = m
        self.seeds = [int(s) for s in seeds]
        if not self.seeds:
            raise ValueError("seeds must name at least one episode seed")
        self.n = m * len(self.seeds)
        # NEXT_STEP autoreset: a row that ended is reset on the following step and its
        # later rewards are ignored (DISABLED refuses to step once any row has ended).
        self.env = gym.make_vec(CRASH_ID, num_envs=self.n, vectorization_mode="vector_entry_point",
                                autoreset_mode=AutoresetMode.NEXT_STEP, **dict(env_kwargs or {}))
        self.low, self.high = _bounds(self.env.single_action_space)
        self.episodes = 0

    def __call__(self, actions: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]], list[str]]:
        """Episode returns (m, len(seeds)), summed reward terms (m, len(seeds), k), the
        summaries (row order) and the term names."""
        n, ns = self.n, len(self.seeds)
        self.env.reset(seed=self.seeds * self.m)
        per_row = np.repeat(np.asarray(actions, dtype=np.float64), ns, axis=0)
        returns = np.zeros(n)
        done = np.zeros(n, dtype=np.bool_)
        names: list[str] = []
        terms = None
        summaries: list[dict[str, Any]] = [{} for _ in range(n)]
        while not done.all():
            _, rewards, terminated, truncated, info = self.env.step(per_row)
            live = ~done
            returns[live] += rewards[live]
            if terms is None:
                names = sorted(k for k in info if k.startswith("reward_"))
                terms = np.zeros((n, len(names)))
            for j, name in enumerate(names):
                terms[live, j] += info[name][live]
            ended = live & (terminated | truncated)
            for i in np.flatnonzero(ended):
                summaries[i] = info_row(info["summary"], int(i)) if "summary" in info else {}
            done |= ended
        self.episodes += n
        assert terms is not None
        return (returns.reshape(self.m, ns), terms.reshape(self.m, ns, len(names)), summaries,
                names)

    def close(self) -> None:
        self.env.close()


def _crash_result(action: np.ndarray, returns: np.ndarray, terms: np.ndarray,
                  summaries: list[dict[str, Any]], names: list[str], seeds: list[int],
                  raw: bool) -> YardstickResult:
    return YardstickResult(action=np.array(action, dtype=np.float64),
                           stimulation=to_stimulation(action, raw),
                           reward=float(np.mean(returns)), returns=np.array(returns),
                           terms={k: float(v) for k, v in zip(names, terms.mean(axis=0),
                                                              strict=True)},
                           summary=summaries[0], summaries=summaries, episodes=0,
                           wall_time=0.0, seeds=list(seeds))


def constant_crash_return(action: Sequence[float], seeds: Sequence[int], *,
                          env_kwargs: Mapping[str, Any] | None = None) -> YardstickResult:
    """One constant action (6,) held for every step of BrakeCrash-v0 episodes reset with the
    given seeds; ``reward`` is the mean episode return over the seeds."""
    t0 = time.perf_counter()
    batch = _CrashBatch(1, seeds, env_kwargs)
    try:
        a = np.asarray(action, dtype=np.float64).reshape(1, 6)
        returns, terms, summaries, names = batch(a)
    finally:
        batch.close()
    result = _crash_result(a[0], returns[0], terms[0], summaries, names, batch.seeds,
                           _raw(env_kwargs))
    result.episodes = batch.episodes
    result.wall_time = time.perf_counter() - t0
    return result


def relaxed_crash_return(seeds: Sequence[int], *,
                         env_kwargs: Mapping[str, Any] | None = None) -> YardstickResult:
    """The floor of BrakeCrash-v0: stimulation 0 (every action at the box's low end) at every
    step, mean return over the seeds."""
    low = 0.0 if _raw(env_kwargs) else -1.0
    return constant_crash_return(np.full(6, low), seeds, env_kwargs=env_kwargs)


def best_constant_crash_stimulation(seeds: Sequence[int], *,
                                    evaluations: int = CRASH_EVALUATIONS, seed: int = 0,
                                    env_kwargs: Mapping[str, Any] | None = None,
                                    popsize: int = POPSIZE, sigma0: float | None = None
                                    ) -> YardstickResult:
    """CMA-ES over one constant BrakeCrash-v0 action (the same (6,) action at every step),
    maximising the mean episode return over ``seeds`` (common random numbers: every candidate
    is evaluated on the same episode seeds, so their impact times and contexts are shared).

    A generation is one vector env of ``popsize * len(seeds)`` rows stepped to the end of the
    longest episode.  ``evaluations`` counts candidates (episodes = candidates x len(seeds)).
    ``env_kwargs``: constructor arguments (e.g. ``time_to_impact_range=(0.2, 0.3)`` for short
    episodes, ``neural_delay``).  Settings as :func:`best_posture_stimulation`.
    """
    t0 = time.perf_counter()
    batch = _CrashBatch(popsize, seeds, env_kwargs)
    es = _strategy(batch.low, batch.high, popsize, seed, sigma0)
    best: YardstickResult | None = None
    history: list[float] = []
    ns = len(batch.seeds)
    candidates_run = 0
    try:
        while candidates_run < evaluations and not es.stop():
            candidates = es.ask()
            actions = np.array(candidates, dtype=np.float64)
            returns, terms, summaries, names = batch(actions)
            candidates_run += popsize
            means = returns.mean(axis=1)
            k = int(np.argmax(means))
            history.append(float(means[k]))
            if best is None or means[k] > best.reward:
                best = _crash_result(actions[k], returns[k], terms[k],
                                     summaries[k * ns:(k + 1) * ns], names, batch.seeds,
                                     _raw(env_kwargs))
            es.tell(candidates, list(-means))
    finally:
        batch.close()
    assert best is not None
    best.episodes = batch.episodes
    best.wall_time = time.perf_counter() - t0
    best.history = history
    return best


__all__ = ["YardstickResult", "best_constant_crash_stimulation", "best_posture_stimulation",
           "constant_crash_return", "random_rewards", "relaxed_crash_return", "relaxed_reward"]
