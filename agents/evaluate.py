"""Evaluation of a trained agent or a baseline on held-out episodes, read on the risk map
(issue 9): ``brake-env evaluate RUN_DIR | --baseline {random,cmaes,relaxed,max}``.

Every policy plays the same episodes: episode k is seeded ``TEST_SEED_START + k``
(:data:`agents.train.TEST_SEED_START`, disjoint from the training and EvalCallback seeds), all
of them rows of one native vector environment.  Per episode the environment's own
``info["summary"]`` gives the pre-impact BF, HD, KA, the simulated peaks, the publication's
regression prediction (Table 4) and the injury risks; with a brake-env study (``study``) the
map fitted to its accepted trials (:func:`agents.regression.fit`) is evaluated beside it, and
each episode's F_CF and F_AJ are ranked among the study's accepted trials of similar pedal
force (within :data:`SIMILAR_BF_FRACTION` of the episode's BF).

Baselines (constant stimulation for the whole episode, as in the publication's protocol):
``relaxed`` (stimulation 0), ``max`` (stimulation 1), ``random`` (uniform in the action box,
one draw per episode from ``numpy.random.default_rng(seed)``, the random study's policy) and
``cmaes`` (:mod:`agents.yardstick`: the best action of the context, one search per distinct
context, on BrakePosture-v0; the best constant action over the evaluation seeds on
BrakeCrash-v0).

Outputs in ``DIR``: ``evaluation.md`` (the summary and the per-episode table),
``episodes.csv`` (one row per episode, :data:`EPISODE_COLUMNS` first),
``evaluation.json`` (the summary numbers), ``risk_map_F_CF.png``, ``risk_map_F_AJ.png``
(the policy's points on the map), ``predicted_vs_simulated.png``; on BrakeCrash-v0 also
``timeseries.csv`` (one row per episode and control step: stimulations, pedal force, running
peaks, around the impact) and ``timeseries.png``.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import brake_env  # noqa: F401  (registers the environments)
from agents.train import TEST_SEED_START, TrainError, load_trained
from agents.yardstick import info_row
from brake_env.params import MUSCLE_NAMES
from brake_env.registration import ENV_IDS, ENV_VERSIONS, env_name
from brake_env.risk import OUTPUTS, RiskMap, paper_risk_map

__all__ = [
    "BASELINES",
    "EPISODE_COLUMNS",
    "SIMILAR_BF_FRACTION",
    "TIMESERIES_COLUMNS",
    "EvaluationError",
    "EvaluationResult",
    "evaluate",
]

BASELINES = ("random", "cmaes", "relaxed", "max")
SIMILAR_BF_FRACTION = 0.10
"""Study trials whose BF is within this fraction of the episode's BF count as "similar"."""
MIN_SIMILAR = 10
"""Fewer similar study trials than this: no percentile (NaN)."""
CMAES_EVALUATIONS = {"BrakePosture": 960, "BrakeCrash": 240}
"""Default CMA-ES budget (candidates) per search, as :mod:`agents.yardstick`."""

EPISODE_COLUMNS = (
    "episode", "seed", "policy", "target_pedal_force", "delta_v", "pulse_duration",
    "episode_return", "accepted", "unstable", "status",
    "pedal_force", "heel_distance", "knee_angle", "hip_angle", "ankle_angle",
    "F_RF", "F_CF", "F_AJ", "peak_dorsiflexion",
    "paper_F_RF", "paper_F_CF", "paper_F_AJ", "paper_outside_domain",
    "study_F_RF", "study_F_CF", "study_F_AJ",
    "similar_trials", "F_CF_percentile", "F_AJ_percentile",
    "similar_F_CF_median", "similar_F_AJ_median",
    "calcaneal_fracture_risk", "ankle_injury_probability", "dorsiflexion_injury",
    "predicted_calcaneal_fracture_risk", "predicted_ankle_injury_probability",
)
"""Leading columns of ``episodes.csv`` (forces N, distances m, angles deg, delta-v m/s, pulse
duration s; ``paper_*``: Table 4 prediction, ``study_*``: the study's fitted map (NaN without
a study); percentiles: share of similar accepted study trials with a force at most the
episode's, 0-100, low is good).  The other summary fields (stimulations ``u_*``, peak times,
belt forces...) follow."""

TIMESERIES_COLUMNS = (
    "episode", "step", "time", "time_from_impact", "impacted", "target_pedal_force",
    "pedal_force", "heel_distance", "vehicle_acceleration",
    *(f"u_{m}" for m in MUSCLE_NAMES),
    "peak_F_RF", "peak_F_CF", "peak_F_AJ", "reward",
)
"""Columns of ``timeseries.csv`` (BrakeCrash-v0): time (s since braking onset, at the end of
the step), time_from_impact (s, negative before impact), forces N, acceleration m/s^2, the
applied stimulations u_* in [0, 1] and the running crash peaks (0 before impact)."""


OUTPUT_FILES = ("evaluation.md", "episodes.csv", "evaluation.json", "risk_map_F_CF.png",
                "risk_map_F_AJ.png", "predicted_vs_simulated.png", "timeseries.csv",
                "timeseries.png")
"""Every file an evaluation may write; those of an earlier evaluation in the same folder are
removed before the new ones are written (once the episodes have been played), so a
BrakePosture-v0 evaluation never sits beside a BrakeCrash-v0 time series."""


class EvaluationError(ValueError):
    """Bad evaluation arguments (unknown baseline, missing run or study...)."""


@dataclass
class EvaluationResult:
    """What :func:`evaluate` wrote: ``episodes`` (one row per episode), ``timeseries``
    (BrakeCrash-v0, else None), ``summary`` (the numbers of ``evaluation.json``) and ``files``
    (name -> path)."""

    out_dir: Path
    policy: str
    env_id: str
    episodes: pd.DataFrame
    timeseries: pd.DataFrame | None
    summary: dict[str, Any]
    files: dict[str, Path] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# policies
# ---------------------------------------------------------------------------------------------


class ConstantActions:
    """Row i plays ``actions[i]`` (shape (n, 6)) at every step."""

    def __init__(self, actions: np.ndarray):
        self.actions = np.asarray(actions, dtype=np.float64)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.actions


def _box(env_kwargs: Mapping[str, Any]) -> tuple[float, float]:
    return (0.0, 1.0) if env_kwargs.get("raw_stimulation") else (-1.0, 1.0)


def _baseline_policy(name: str, env_id: str, env_kwargs: dict[str, Any], seeds: list[int],
                     contexts: list[dict[str, float]], seed: int,
                     cmaes_evaluations: int | None) -> tuple[ConstantActions, dict[str, Any]]:
    """The baseline's (n, 6) actions and a note of how they were found."""
    from agents import yardstick

    n = len(seeds)
    low, high = _box(env_kwargs)
    if name == "relaxed":
        return ConstantActions(np.full((n, 6), low)), {}
    if name == "max":
        return ConstantActions(np.full((n, 6), high)), {}
    if name == "random":
        return ConstantActions(np.random.default_rng(seed).uniform(low, high, (n, 6))), {
            "generator": f"numpy.random.default_rng({seed}).uniform({low}, {high}, ({n}, 6))"}
    budget = cmaes_evaluations or CMAES_EVALUATIONS[env_name(env_id)]
    # the yardsticks run the evaluated id's version
    env_kwargs = {**env_kwargs, "version": ENV_VERSIONS[env_id]}
    t0 = time.perf_counter()
    if env_name(env_id) == "BrakeCrash":
        best = yardstick.best_constant_crash_stimulation(seeds, evaluations=budget, seed=seed,
                                                         env_kwargs=env_kwargs)
        actions = np.tile(best.action, (n, 1))
        searches = 1
    else:
        # One search per distinct context (a fixed context: one search for every episode).
        found: dict[tuple[float, ...], np.ndarray] = {}
        actions = np.zeros((n, 6))
        for i, ctx in enumerate(contexts):
            key = tuple(ctx.values())
            if key not in found:
                found[key] = yardstick.best_posture_stimulation(
                    ctx, evaluations=budget, seed=seed, env_kwargs=env_kwargs).action
            actions[i] = found[key]
        searches = len(found)
    return ConstantActions(actions), {"cmaes_evaluations_per_search": budget,
                                      "cmaes_searches": searches,
                                      "cmaes_wall_time_s": time.perf_counter() - t0}


# ---------------------------------------------------------------------------------------------
# episodes
# ---------------------------------------------------------------------------------------------


def _make_env(env_id: str, n: int, env_kwargs: Mapping[str, Any]) -> Any:
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    try:
        return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                            autoreset_mode=AutoresetMode.NEXT_STEP, **dict(env_kwargs))
    except (TypeError, ValueError) as exc:
        raise EvaluationError(f"bad options for {env_id}: {exc}") from None


def episode_contexts(env_id: str, env_kwargs: Mapping[str, Any], seeds: list[int]
                     ) -> list[dict[str, float]]:
    """The context (target pedal force N, delta-v m/s, pulse duration s) each seed's episode
    meets, read from the reset info."""
    env = _make_env(env_id, len(seeds), env_kwargs)
    try:
        _, info = env.reset(seed=seeds)
    finally:
        env.close()
    return [{k: float(info[k][i]) for k in ("target_pedal_force", "delta_v", "pulse_duration")}
            for i in range(len(seeds))]


def play(env_id: str, env_kwargs: Mapping[str, Any], policy: Any, seeds: list[int],
         record_series: bool) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Play one episode per seed, all as rows of one vector env, until every row has ended.

    Returns the episode summaries (in seed order) and, with ``record_series``, one record per
    row and step (:data:`TIMESERIES_COLUMNS`).
    """
    n = len(seeds)
    env = _make_env(env_id, n, env_kwargs)
    summaries: list[dict[str, Any]] = [{} for _ in range(n)]
    series: list[dict[str, Any]] = []
    try:
        obs, _ = env.reset(seed=seeds)
        done = np.zeros(n, dtype=np.bool_)
        step = 0
        while not done.all():
            obs, rewards, terminated, truncated, info = env.step(policy.act(obs))
            step += 1
            live = np.flatnonzero(~done)
            if record_series:
                for i in live:
                    series.append(_series_row(info, int(i), step, float(rewards[i])))
            for i in live[(terminated | truncated)[live]]:
                summaries[i] = info_row(info["summary"], int(i))
                done[i] = True
    finally:
        env.close()
    return summaries, series


def _series_row(info: Mapping[str, Any], i: int, step: int, reward: float) -> dict[str, Any]:
    t = float(info["time"][i])
    row: dict[str, Any] = {
        "episode": i, "step": step, "time": t,
        "time_from_impact": -float(info["time_to_impact"][i]),
        "impacted": bool(info["impacted"][i]),
        "target_pedal_force": float(info["target_pedal_force"][i]),
        "pedal_force": float(info["pedal_force"][i]),
        "heel_distance": float(info["heel_distance"][i]),
        "vehicle_acceleration": float(info["vehicle_acceleration"][i]),
    }
    for k, m in enumerate(MUSCLE_NAMES):
        row[f"u_{m}"] = float(info["stimulation"][i][k])
    for name in OUTPUTS:
        row[f"peak_{name}"] = float(info[f"peak_{name}"][i])
    row["reward"] = reward
    return row


# ---------------------------------------------------------------------------------------------
# reading the episodes on the risk map and against the study
# ---------------------------------------------------------------------------------------------


def _study(study_dir: str | os.PathLike[str] | None) -> tuple[pd.DataFrame | None,
                                                              RiskMap | None]:
    """The study's accepted, crashed, stable trials and the map fitted to them."""
    if study_dir is None:
        return None, None
    from agents.baseline import StudyError, read_trials
    from agents.regression import fit

    try:
        trials = read_trials(study_dir)
    except StudyError as exc:
        raise EvaluationError(str(exc)) from None
    keep = (trials["accepted"].eq(True) & trials["crashed"].eq(True)
            & trials["unstable"].eq(False))
    accepted = trials.loc[keep]
    try:
        fitted = fit(accepted)
    except ValueError as exc:
        raise EvaluationError(f"cannot fit the risk map to the study in {study_dir}: "
                              f"{exc}") from None
    return accepted, fitted


def _episode_frame(summaries: list[dict[str, Any]], seeds: list[int], policy: str,
                   study: pd.DataFrame | None, fitted: RiskMap | None) -> pd.DataFrame:
    frame = pd.DataFrame(summaries)
    frame.insert(0, "episode", np.arange(len(frame)))
    frame.insert(1, "seed", seeds)
    frame.insert(2, "policy", policy)
    for name in OUTPUTS:
        frame[f"paper_{name}"] = frame[f"predicted_{name}"]
    frame["paper_outside_domain"] = frame["predicted_outside_domain"]
    bf, hd, ka = (frame[c].to_numpy(dtype=float)
                  for c in ("pedal_force", "heel_distance", "knee_angle"))
    if fitted is not None:
        pred = fitted.predict(bf, hd, ka)
        for name in OUTPUTS:
            frame[f"study_{name}"] = np.where(np.isfinite(bf), getattr(pred, name), np.nan)
    else:
        for name in OUTPUTS:
            frame[f"study_{name}"] = np.nan
    similar = np.zeros(len(frame), dtype=np.int64)
    ranks = {name: np.full(len(frame), np.nan) for name in ("F_CF", "F_AJ")}
    medians = {name: np.full(len(frame), np.nan) for name in ("F_CF", "F_AJ")}
    if study is not None:
        study_bf = study["pedal_force"].to_numpy(dtype=float)
        for i in range(len(frame)):
            if not np.isfinite(bf[i]):
                continue
            near = np.abs(study_bf - bf[i]) <= SIMILAR_BF_FRACTION * abs(bf[i])
            similar[i] = int(near.sum())
            if similar[i] < MIN_SIMILAR:
                continue
            for name in ranks:
                values = study[name].to_numpy(dtype=float)[near]
                medians[name][i] = float(np.median(values))
                own = float(frame[name].iloc[i])
                if np.isfinite(own):        # an unstable crash has no peak to rank
                    ranks[name][i] = 100.0 * float(np.mean(values <= own))
    frame["similar_trials"] = similar
    for name in ranks:
        frame[f"{name}_percentile"] = ranks[name]
        frame[f"similar_{name}_median"] = medians[name]
    rest = [c for c in frame.columns if c not in EPISODE_COLUMNS
            and not c.startswith("predicted_F_") and c != "predicted_outside_domain"]
    return frame[[*EPISODE_COLUMNS, *rest]]


def _mean(frame: pd.DataFrame, column: str) -> float | None:
    values = pd.to_numeric(frame[column], errors="coerce").to_numpy(dtype=float)
    values = values[np.isfinite(values)]
    return float(values.mean()) if len(values) else None


def _summary(frame: pd.DataFrame, policy: str, env_id: str, env_kwargs: dict[str, Any],
             note: dict[str, Any], study_dir: Any, wall: float) -> dict[str, Any]:
    returns = frame["episode_return"].to_numpy(dtype=float)
    out: dict[str, Any] = {
        "policy": policy, "env_id": env_id, "env_kwargs": env_kwargs,
        "episodes": len(frame), "seeds": [int(frame["seed"].iloc[0]),
                                          int(frame["seed"].iloc[-1])],
        "mean_return": float(returns.mean()), "std_return": float(returns.std()),
        "accepted_fraction": float(frame["accepted"].astype(bool).mean()),
        "unstable_episodes": int(frame["unstable"].astype(bool).sum()),
        "means": {c: _mean(frame, c) for c in (
            "pedal_force", "heel_distance", "knee_angle", "F_RF", "F_CF", "F_AJ",
            "paper_F_RF", "paper_F_CF", "paper_F_AJ", "study_F_RF", "study_F_CF",
            "study_F_AJ", "F_CF_percentile", "F_AJ_percentile", "ankle_injury_probability",
            "predicted_ankle_injury_probability")},
        "calcaneal_fracture_risk_episodes": int(frame["calcaneal_fracture_risk"]
                                                .astype(bool).sum()),
        "study": None if study_dir is None else str(study_dir),
        "wall_time_s": wall,
        **note,
    }
    for name in ("F_CF", "F_AJ"):
        own, med = frame[name].to_numpy(dtype=float), frame[f"similar_{name}_median"]
        ratio = own / med.to_numpy(dtype=float)
        ratio = ratio[np.isfinite(ratio)]
        out[f"{name}_reduction_vs_similar_median_percent"] = (
            float(100.0 * (1.0 - np.mean(ratio))) if len(ratio) else None)
    return out


# ---------------------------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------------------------


def _risk_map_figures(frame: pd.DataFrame, maps: list[RiskMap], titles: list[str],
                      study: pd.DataFrame | None, out: Path) -> dict[str, Path]:
    from agents.figures import risk_map_figure

    data = frame.loc[np.isfinite(frame["pedal_force"].to_numpy(dtype=float))]
    ka = float(np.round(data["knee_angle"].median())) if len(data) else -76.0
    files = {}
    for force in ("F_CF", "F_AJ"):
        fig = risk_map_figure(force, maps, study, titles=titles, ka_levels=(ka,),
                              figsize=(max(10.0, 5.2 * len(maps) + 1.2), 5.0))
        for ax in fig.axes[:len(maps)]:
            ax.scatter(data["pedal_force"], data["heel_distance"], s=40, marker="*",
                       color="tab:red", edgecolors="k", linewidths=0.5, zorder=5,
                       label="policy (pre-impact BF, HD)")
        fig.axes[0].legend(loc="upper right", fontsize=8)
        path = out / f"risk_map_{force}.png"
        fig.savefig(path, dpi=100)
        files[path.name] = path
    return files


def _prediction_figure(frame: pd.DataFrame, with_study: bool, out: Path) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12.0, 4.0), layout="constrained")
    axes = fig.subplots(1, 3, squeeze=False)[0]
    for ax, name in zip(axes, OUTPUTS, strict=True):
        sim = frame[name].to_numpy(dtype=float)
        ax.scatter(frame[f"paper_{name}"], sim, s=18, label="Table 4 map", color="tab:blue")
        if with_study:
            ax.scatter(frame[f"study_{name}"], sim, s=18, marker="s", label="study's fit",
                       color="tab:orange")
        finite = np.concatenate([sim, frame[f"paper_{name}"].to_numpy(dtype=float)])
        finite = finite[np.isfinite(finite)]
        if len(finite):
            lo, hi = float(finite.min()), float(finite.max())
            ax.plot([lo, hi], [lo, hi], color="0.3", lw=1, ls="--", label="simulated = predicted")
        ax.set_xlabel(f"predicted {name} (N)")
        ax.set_ylabel(f"simulated peak {name} (N)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Simulated peak crash forces against the regression's prediction "
                 "(one point per episode)")
    path = out / "predicted_vs_simulated.png"
    fig.savefig(path, dpi=100)
    return path


def _timeseries_figure(series: pd.DataFrame, out: Path, max_episodes: int = 8) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 9.0), layout="constrained")
    ax_u, ax_bf, ax_peak = fig.subplots(3, 1, sharex=True)
    episodes = sorted(series["episode"].unique())[:max_episodes]
    for e in episodes:
        rows = series.loc[series["episode"] == e]
        t = rows["time_from_impact"].to_numpy()
        ax_bf.plot(t, rows["pedal_force"], lw=1, color=f"C{e % 10}")
        ax_bf.plot(t, rows["target_pedal_force"], lw=0.8, ls=":", color=f"C{e % 10}")
        ax_peak.plot(t, rows["peak_F_CF"], lw=1, color=f"C{e % 10}")
        ax_peak.plot(t, rows["peak_F_AJ"], lw=1, ls="--", color=f"C{e % 10}")
    first = series.loc[series["episode"] == episodes[0]]
    for k, m in enumerate(MUSCLE_NAMES):
        ax_u.plot(first["time_from_impact"], first[f"u_{m}"], lw=1.2, color=f"C{k}", label=m)
    t_warn = -float(first["time"].iloc[-1] - first["time_from_impact"].iloc[-1])
    for ax in (ax_u, ax_bf, ax_peak):
        ax.axvline(0.0, color="k", lw=1.2)
        ax.axvline(t_warn, color="0.5", lw=1, ls="--")
        ax.grid(True, alpha=0.3)
    ax_u.set_ylabel("applied stimulation")
    ax_u.set_title(f"episode {episodes[0]}: stimulations (dashed line: collision warning and "
                   "braking onset, solid: impact)", fontsize=10)
    ax_u.legend(ncols=6, fontsize=8, loc="upper left")
    ax_bf.set_ylabel("pedal force BF (N)\n(dotted: target)")
    ax_peak.set_ylabel("running peak (N)\nF_CF solid, F_AJ dashed")
    ax_peak.set_xlabel("time from impact (s)")
    fig.suptitle(f"BrakeCrash-v0 around the collision warning and the impact "
                 f"({len(episodes)} episodes)")
    path = out / "timeseries.png"
    fig.savefig(path, dpi=100)
    return path


# ---------------------------------------------------------------------------------------------
# evaluation.md
# ---------------------------------------------------------------------------------------------


def _fmt(value: Any, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value))
    return f"{float(value):.{digits}f}"


MD_COLUMNS = (
    ("episode", 0), ("episode_return", 3), ("pedal_force", 0), ("heel_distance", 3),
    ("knee_angle", 1), ("F_RF", 0), ("paper_F_RF", 0), ("F_CF", 0), ("paper_F_CF", 0),
    ("study_F_CF", 0), ("F_CF_percentile", 0), ("F_AJ", 0), ("paper_F_AJ", 0),
    ("study_F_AJ", 0), ("F_AJ_percentile", 0), ("ankle_injury_probability", 4),
    ("calcaneal_fracture_risk", 0),
)
MD_MAX_ROWS = 30


def _markdown(frame: pd.DataFrame, summary: dict[str, Any], files: dict[str, Path]) -> str:
    m = summary["means"]
    lines = [
        f"# Evaluation: {summary['policy']} on {summary['env_id']}",
        "",
        f"{summary['episodes']} held-out episodes, seeds {summary['seeds'][0]}-"
        f"{summary['seeds'][1]}; environment options {summary['env_kwargs'] or 'default'}; "
        f"study {summary['study'] or 'none given'}.",
        "",
        "| quantity | mean |",
        "| --- | --- |",
        f"| episode return | {_fmt(summary['mean_return'], 3)} (SD "
        f"{_fmt(summary['std_return'], 3)}) |",
        f"| accepted (SPEC section 7) | {100 * summary['accepted_fraction']:.0f} % |",
        f"| unstable episodes | {summary['unstable_episodes']} |",
        f"| BF (N) / HD (m) / KA (deg) | {_fmt(m['pedal_force'], 0)} / "
        f"{_fmt(m['heel_distance'], 3)} / {_fmt(m['knee_angle'], 1)} |",
    ]
    for name in OUTPUTS:
        lines.append(f"| {name} simulated / Table 4 / study fit (N) | {_fmt(m[name], 0)} / "
                     f"{_fmt(m['paper_' + name], 0)} / {_fmt(m['study_' + name], 0)} |")
    lines += [
        f"| F_CF / F_AJ percentile among similar-BF accepted study trials | "
        f"{_fmt(m['F_CF_percentile'], 0)} / {_fmt(m['F_AJ_percentile'], 0)} |",
        f"| F_CF / F_AJ below the similar trials' median by | "
        f"{_fmt(summary['F_CF_reduction_vs_similar_median_percent'], 1)} % / "
        f"{_fmt(summary['F_AJ_reduction_vs_similar_median_percent'], 1)} % |",
        f"| ankle injury probability (Kuppa), simulated / predicted | "
        f"{_fmt(m['ankle_injury_probability'], 4)} / "
        f"{_fmt(m['predicted_ankle_injury_probability'], 4)} |",
        f"| episodes with F_RF >= 4000 N (calcaneal fracture) | "
        f"{summary['calcaneal_fracture_risk_episodes']} |",
        "",
        f"Similar pedal force: study trials with BF within {100 * SIMILAR_BF_FRACTION:g} % of "
        f"the episode's (at least {MIN_SIMILAR}); percentile = share of them with a force at "
        "most the episode's (low is good).",
        "",
        "## Episodes",
        "",
        "| " + " | ".join(c for c, _ in MD_COLUMNS) + " |",
        "| " + " | ".join("---" for _ in MD_COLUMNS) + " |",
    ]
    for _, row in frame.head(MD_MAX_ROWS).iterrows():
        lines.append("| " + " | ".join(_fmt(row[c], d) for c, d in MD_COLUMNS) + " |")
    if len(frame) > MD_MAX_ROWS:
        lines.append(f"\n({len(frame) - MD_MAX_ROWS} more rows in episodes.csv)")
    lines += ["", "## Files", ""]
    lines += [f"- `{name}`" for name in files]
    lines += ["", "![risk map F_CF](risk_map_F_CF.png)", "",
              "![predicted vs simulated](predicted_vs_simulated.png)"]
    if "timeseries.png" in files:
        lines += ["", "![time series](timeseries.png)"]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------
# the evaluation
# ---------------------------------------------------------------------------------------------


def evaluate(out_dir: str | os.PathLike[str], model_dir: str | os.PathLike[str] | None = None,
             baseline: str | None = None, env_id: str | None = None, episodes: int = 20,
             study_dir: str | os.PathLike[str] | None = None,
             env_kwargs: Mapping[str, Any] | None = None, seed: int = 0,
             cmaes_evaluations: int | None = None, which: str = "final") -> EvaluationResult:
    """Evaluate a trained run (``model_dir``) or a ``baseline`` on ``episodes`` held-out
    episodes and write the outputs listed in the module docstring to ``out_dir``.

    ``env_id`` and ``env_kwargs`` default to the run's (a baseline needs ``env_id``; a run
    refuses another environment).  ``seed``: the random baseline's draw and the CMA-ES seed.
    ``cmaes_evaluations``: the CMA-ES budget per search (default :data:`CMAES_EVALUATIONS`).
    ``which``: the run's ``"final"`` model or its EvalCallback ``"best"`` (on a fixed context
    the latter is the analogue of CMA-ES's best candidate seen).
    """
    t0 = time.perf_counter()
    if (model_dir is None) == (baseline is None):
        raise EvaluationError("give either a trained run directory or --baseline, not "
                              f"{'both' if model_dir is not None else 'neither'}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise EvaluationError(f"episodes must be a whole number >= 1, got {episodes!r}")
    if cmaes_evaluations is not None and cmaes_evaluations < 1:
        raise EvaluationError(f"cmaes_evaluations must be >= 1, got {cmaes_evaluations}")
    seeds = [TEST_SEED_START + k for k in range(episodes)]
    note: dict[str, Any] = {}
    if model_dir is not None:
        try:
            trained = load_trained(model_dir, which)
        except TrainError as exc:
            raise EvaluationError(str(exc)) from None
        if env_id is not None and env_id != trained.env_id:
            raise EvaluationError(f"the run in {model_dir} was trained on {trained.env_id}, "
                                  f"not {env_id}")
        env_id = trained.env_id
        kwargs = {**trained.env_kwargs, **dict(env_kwargs or {})}
        policy: Any = trained
        args = trained.record["arguments"]
        name = f"{args['algo']} ({Path(model_dir).name}, seed {args['seed']}, {which} model)"
        note = {"run": str(model_dir), "trained_timesteps": trained.record.get("num_timesteps")}
    else:
        if baseline not in BASELINES:
            raise EvaluationError(f"unknown baseline {baseline!r}; choose one of "
                                  f"{', '.join(BASELINES)}")
        if env_id is None:
            raise EvaluationError("--baseline needs --env (one of " + ", ".join(ENV_IDS) + ")")
        kwargs = dict(env_kwargs or {})
        name = baseline
    if env_id not in ENV_IDS:
        raise EvaluationError(f"unknown environment {env_id!r}; choose one of "
                              f"{', '.join(ENV_IDS)}")
    study, fitted = _study(study_dir)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if baseline is not None:
        # Only the posture search is per context; the crash search is over the seeds.
        contexts = (episode_contexts(env_id, kwargs, seeds) if env_name(env_id) == "BrakePosture"
                    else [{} for _ in seeds])
        policy, note = _baseline_policy(baseline, env_id, kwargs, seeds, contexts, seed,
                                        cmaes_evaluations)
    crash = env_name(env_id) == "BrakeCrash"
    summaries, series = play(env_id, kwargs, policy, seeds, record_series=crash)
    frame = _episode_frame(summaries, seeds, name, study, fitted)
    # Only now that the new evaluation exists: a failed one leaves the earlier files alone.
    for stale in OUTPUT_FILES:
        (out / stale).unlink(missing_ok=True)
    files: dict[str, Path] = {}
    frame.to_csv(out / "episodes.csv", index=False)
    files["episodes.csv"] = out / "episodes.csv"
    timeseries = None
    if crash:
        timeseries = pd.DataFrame(series, columns=list(TIMESERIES_COLUMNS))
        timeseries.to_csv(out / "timeseries.csv", index=False)
        files["timeseries.csv"] = out / "timeseries.csv"
        files["timeseries.png"] = _timeseries_figure(timeseries, out)
    maps = [paper_risk_map()] + ([fitted] if fitted is not None else [])
    titles = ["Table 4 (Hardin et al. 2004)"] + ([f"fit to {study_dir}"] if fitted else [])
    files.update(_risk_map_figures(frame, maps, titles, study, out))
    files["predicted_vs_simulated.png"] = _prediction_figure(frame, fitted is not None, out)
    summary = _summary(frame, name, env_id, kwargs, note, study_dir, time.perf_counter() - t0)
    (out / "evaluation.json").write_text(json.dumps(summary, indent=2, default=str) + "\n",
                                         encoding="utf-8")
    files["evaluation.json"] = out / "evaluation.json"
    files["evaluation.md"] = out / "evaluation.md"
    (out / "evaluation.md").write_text(_markdown(frame, summary, files), encoding="utf-8")
    return EvaluationResult(out, name, env_id, frame, timeseries, summary, files)
