"""The subcommands that run the agents' side of brake-env: ``study`` (the random-activation
baseline, :mod:`agents.baseline`), ``report`` (:mod:`agents.report`) and ``demo`` (every layer
end to end).  Registered into :mod:`brake_env.cli`, which imports this module by name."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from brake_env.cli import (
    EXIT_OK,
    PROG,
    CliError,
    add_model_arguments,
    error_reason,
    int_at_least,
    load_params_file,
    load_pulse_file,
    register_command,
)


def _add_study_arguments(p: argparse.ArgumentParser) -> None:
    from agents.baseline import DEFAULT_CHUNK_SIZE

    p.add_argument("--n", type=int_at_least(1), default=10_000,
                   help="number of random stimulation sets (default: 10000)")
    p.add_argument("--seed", type=int_at_least(0), default=0,
                   help="seed of numpy.random.default_rng for the stimulation sets (default: 0)")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="study directory (created; an existing study there is resumed)")
    add_model_arguments(p)
    p.add_argument("--chunk-size", type=int_at_least(1), default=DEFAULT_CHUNK_SIZE, metavar="K",
                   help=f"trials per chunk, the unit of resumption (default: "
                        f"{DEFAULT_CHUNK_SIZE})")
    p.add_argument("--workers", type=int_at_least(1), metavar="W",
                   help="simulation threads (default: all cores; with --scheduler: 1 per task)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the chunks on a dask.distributed scheduler, e.g. tcp://host:8786")
    p.add_argument("--max-chunks", type=int_at_least(0), metavar="M",
                   help="stop after simulating M chunks (run again to continue)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def _run_study(args: argparse.Namespace) -> int:
    params = load_params_file(args.params)
    pulse = load_pulse_file(args.pulse, args.pulse_units, not args.no_pulse_check)
    from agents.baseline import StudyError, run_study

    try:
        summary = run_study(args.out, n=args.n, seed=args.seed, params=params, pulse=pulse,
                            chunk_size=args.chunk_size, workers=args.workers,
                            scheduler=args.scheduler, progress=not args.no_progress,
                            max_chunks=args.max_chunks)
    except StudyError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot write the study directory {args.out}: "
                       f"{error_reason(exc)}") from None
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; finished chunks are kept in {args.out}: run the same "
              "command again to resume", file=sys.stderr)
        return 130
    print(format_study_summary(summary))
    return EXIT_OK


def format_study_summary(s: Any) -> str:
    """A few readable lines about a :class:`~agents.baseline.StudySummary`."""
    c = s.counts
    lines = []
    if s.complete:
        lines.append(f"wrote {s.trials_path} and {s.study_path}")
    else:
        lines.append(f"study in {s.out_dir} is incomplete: {s.chunks_done} of {s.n_chunks} "
                     "chunks done; run the same command again to continue")
    lines.append(f"trials {c['total']} of {s.n}: accepted {c['accepted']}, rejected "
                 f"{c['rejected']} (pedal force {c['rejected_pedal_force']}, heel distance "
                 f"{c['rejected_heel_distance']}, HAT COM height {c['rejected_hat_com_height']}, "
                 f"unstable {c['rejected_unstable']}); crashed {c['crashed']}, unstable "
                 f"{c['unstable']}")
    rate = "n/a" if s.trials_per_second is None else f"{s.trials_per_second:.1f}"
    frac = "n/a" if s.simulation_fraction is None else f"{100 * s.simulation_fraction:.1f} %"
    lines.append(f"this run: {s.chunks_computed} chunks simulated, {s.chunks_reused} reused"
                 + (f", {s.chunks_recomputed} damaged and recomputed" if s.chunks_recomputed
                    else "")
                 + f"; wall time {s.wall_time_s:.1f} s, {rate} trials/s, {frac} in simulation")
    if s.total_wall_time_s > s.wall_time_s + 1e-9:
        lines.append(f"all runs: wall time {s.total_wall_time_s:.1f} s")
    return "\n".join(lines)


def _add_report_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("study_dir", metavar="DIR", help="a finished 'brake-env study' directory")


def _run_report(args: argparse.Namespace) -> int:
    from agents.baseline import StudyError
    from agents.report import write_report

    try:
        path = write_report(args.study_dir)
    except StudyError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot write the report in {args.study_dir}: "
                       f"{error_reason(exc)}") from None
    print(f"wrote {path}")
    return EXIT_OK


register_command("study", "run (or resume) the random-activation baseline study (SPEC section 8)",
                 _add_study_arguments, _run_study)
register_command("report", "write report.md, CSVs and figures of a finished study",
                 _add_report_arguments, _run_report)


# ---------------------------------------------------------------------------------------------
# train
# ---------------------------------------------------------------------------------------------


def parse_env_options(items: list[str] | None) -> dict[str, Any]:
    """``NAME=VALUE`` pairs (VALUE as JSON, else as text) as environment options."""
    import json

    out: dict[str, Any] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise CliError(f"--env-option {item!r} is not NAME=VALUE")
        try:
            value = json.loads(text)
        except ValueError:
            value = text
        out[name] = tuple(value) if isinstance(value, list) else value
    return out


def _add_env_option_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env-option", action="append", metavar="NAME=VALUE",
                   help="environment option, e.g. randomize_context=true (repeatable)")


def _add_train_arguments(p: argparse.ArgumentParser) -> None:
    from agents.train import ALGOS, DEFAULT_EVAL_EPISODES, MAX_SEED
    from brake_env.registration import ENV_IDS

    p.add_argument("--algo", required=True, choices=ALGOS, help="stable-baselines3 algorithm")
    p.add_argument("--env", required=True, choices=ENV_IDS, metavar="ID",
                   help=f"environment id: {', '.join(ENV_IDS)}")
    p.add_argument("--steps", type=int_at_least(1), metavar="N",
                   help="total env steps (default: n_timesteps of the hyperparameter file)")
    p.add_argument("--seed", type=int_at_least(0), default=0,
                   help=f"seed, 0-{MAX_SEED} (default: 0)")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="run directory (created; an interrupted run there is resumed)")
    _add_env_option_argument(p)
    p.add_argument("--hyperparams", metavar="FILE.yml",
                   help="RL Zoo hyperparameter file (default: "
                        "experiments/agents/hyperparams/ALGO.yml)")
    p.add_argument("--eval-freq", type=int_at_least(1), metavar="STEPS",
                   help="env steps between evaluations on held-out seeds (default: N / 20)")
    p.add_argument("--eval-episodes", type=int_at_least(1), default=DEFAULT_EVAL_EPISODES,
                   metavar="K", help=f"held-out episodes per evaluation (default: "
                                     f"{DEFAULT_EVAL_EPISODES})")
    p.add_argument("--checkpoint-freq", type=int_at_least(1), metavar="STEPS",
                   help="env steps between checkpoints (default: N / 10)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def _run_train(args: argparse.Namespace) -> int:
    from agents.train import MAX_SEED, TrainError, train

    if args.seed > MAX_SEED:
        raise CliError(f"--seed must be at most {MAX_SEED}, got {args.seed}")

    def terminated(signum: int, frame: Any) -> None:
        # As Ctrl-C: run.json records the steps reached; the checkpoints stay for a resume.
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminated)
    try:
        summary = train(args.out, args.algo, args.env, args.steps, args.seed,
                        env_kwargs=parse_env_options(args.env_option),
                        hyperparams_file=args.hyperparams, eval_freq=args.eval_freq,
                        eval_episodes=args.eval_episodes, checkpoint_freq=args.checkpoint_freq,
                        progress=not args.no_progress)
    except TrainError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot write the run directory {args.out}: "
                       f"{error_reason(exc)}") from None
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; checkpoints are kept in {args.out}: run the same command "
              "again to resume", file=sys.stderr)
        return 130
    print(format_train_summary(summary))
    return EXIT_OK


def format_train_summary(s: Any) -> str:
    """A few readable lines about a :class:`~agents.train.TrainSummary`."""
    if s.already_finished:
        head = f"{s.out_dir} already holds the finished run ({s.num_timesteps} env steps)"
    elif s.resumed_from is not None:
        head = (f"resumed from the checkpoint at {s.resumed_from} env steps; trained "
                f"{s.steps_this_run} more to {s.num_timesteps}")
    else:
        head = f"trained {s.num_timesteps} env steps"
    rate = "n/a" if s.steps_per_second is None else f"{s.steps_per_second:.0f}"
    lines = [head, f"model: {s.model_path}" + (f", normalisation: {s.vecnormalize_path}"
                                               if s.vecnormalize_path else ""),
             f"wall time {s.wall_time_s:.1f} s this run, {s.total_wall_time_s:.1f} s in all; "
             f"{rate} env steps/s while learning"]
    for label, ev in (("last", s.last_eval), ("best", s.best_eval)):
        if ev:
            lines.append(f"{label} evaluation on held-out seeds: mean return "
                         f"{ev['mean_return']:.3f} (SD {ev['std_return']:.3f}) at "
                         f"{int(ev['timesteps'])} steps")
    lines.append(f"run record: {s.out_dir / 'run.json'}; TensorBoard: tensorboard --logdir "
                 f"{s.out_dir / 'tb'}")
    return "\n".join(lines)


register_command("train", "train a PPO or SAC agent (stable-baselines3) on a brake-env "
                 "environment; resumable", _add_train_arguments, _run_train)


# ---------------------------------------------------------------------------------------------
# evaluate
# ---------------------------------------------------------------------------------------------


def _add_evaluate_arguments(p: argparse.ArgumentParser) -> None:
    from agents.evaluate import BASELINES
    from brake_env.registration import ENV_IDS

    p.add_argument("model_dir", metavar="MODEL_DIR", nargs="?",
                   help="a finished 'brake-env train' directory")
    p.add_argument("--baseline", choices=BASELINES,
                   help="evaluate a baseline instead of a trained model")
    p.add_argument("--env", choices=ENV_IDS, metavar="ID",
                   help="environment id (default: the model's; required with --baseline)")
    p.add_argument("--episodes", type=int_at_least(1), default=20, metavar="N",
                   help="held-out episodes (default: 20)")
    p.add_argument("--out", metavar="DIR", required=True, help="folder for the outputs")
    p.add_argument("--study", metavar="STUDY_DIR",
                   help="a finished 'brake-env study': its fitted risk map and percentiles")
    _add_env_option_argument(p)
    p.add_argument("--seed", type=int_at_least(0), default=0,
                   help="seed of the random baseline and of CMA-ES (default: 0)")
    p.add_argument("--cmaes-evaluations", type=int_at_least(1), metavar="K",
                   help="CMA-ES candidates per search (default: 960 posture, 240 crash)")
    p.add_argument("--model", choices=("final", "best"), default="final",
                   help="the run's final model or its best on the held-out evaluations "
                        "during training (default: final)")


def _run_evaluate(args: argparse.Namespace) -> int:
    from agents.evaluate import EvaluationError, evaluate

    try:
        result = evaluate(args.out, model_dir=args.model_dir, baseline=args.baseline,
                          env_id=args.env, episodes=args.episodes, study_dir=args.study,
                          env_kwargs=parse_env_options(args.env_option), seed=args.seed,
                          cmaes_evaluations=args.cmaes_evaluations, which=args.model)
    except EvaluationError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot write the evaluation to {args.out}: "
                       f"{error_reason(exc)}") from None
    s = result.summary
    print(f"{result.policy} on {result.env_id}: mean return {s['mean_return']:.3f} (SD "
          f"{s['std_return']:.3f}) over {s['episodes']} held-out episodes")
    print(f"wrote {result.files['evaluation.md']} with "
          + ", ".join(name for name in result.files if name != "evaluation.md"))
    return EXIT_OK


register_command("evaluate", "evaluate a trained agent or a baseline on held-out episodes and "
                 "the risk map", _add_evaluate_arguments, _run_evaluate)


# ---------------------------------------------------------------------------------------------
# demo
# ---------------------------------------------------------------------------------------------


DEMO_PPO_STEPS = 4096
"""Env steps of the demo's PPO run (BrakePosture-v1 episodes, about a minute on 2 cores)."""
DEMO_CMAES_EVALUATIONS = 240
"""The demo's CMA-ES budget (a quarter of the yardstick's default, about 5 s on 2 cores)."""
DEMO_EPISODES = 20
"""Held-out episodes of each demo evaluation."""


def _add_demo_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", metavar="DIR", default="brake-env-demo",
                   help="folder for the demo's outputs (default: ./brake-env-demo)")
    p.add_argument("--n", type=int, default=200,
                   help="stimulation sets of the small baseline study (default: 200)")
    p.add_argument("--ppo-steps", type=int_at_least(1), default=DEMO_PPO_STEPS, metavar="N",
                   help=f"env steps of the short PPO run (default: {DEMO_PPO_STEPS})")
    p.add_argument("--cmaes-evaluations", type=int_at_least(1), default=DEMO_CMAES_EVALUATIONS,
                   metavar="K", help=f"CMA-ES candidates of the yardstick (default: "
                                     f"{DEMO_CMAES_EVALUATIONS})")


def _run_demo(args: argparse.Namespace) -> int:
    """One trial with its figure, a small baseline study with its report, one closed-loop
    BrakeCrash-v1 episode, a short PPO run on BrakePosture-v1 and its evaluation against the
    random and CMA-ES baselines: every layer of the product, end to end, in a few minutes."""
    import gymnasium as gym
    import numpy as np

    from agents.baseline import run_study
    from agents.report import write_report
    from brake_env.plotting import trial_figure
    from brake_env.simulator.trial import simulate_trial

    if args.n < 20:
        raise CliError(f"--n must be at least 20 for the regression, got {args.n}")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"cannot create demo folder {out}: {error_reason(exc)}") from None
    stimulation = [0.2, 0.1, 0.1, 0.6, 0.3, 0.3]
    print(f"1/5  one braking trial and crash, stimulation {stimulation}")
    result = simulate_trial(stimulation, record=True)
    pre, peaks = result.pre_impact, result.peaks
    print(f"     pedal force BF {pre['pedal_force']:.0f} N, heel distance HD "
          f"{pre['heel_distance']:.3f} m, knee angle KA {pre['knee_angle']:.1f} deg -> "
          f"calcaneal force F_CF {peaks['F_CF']:.0f} N, ankle joint force F_AJ "
          f"{peaks['F_AJ']:.0f} N")
    trial_figure(result).savefig(out / "trial.png", dpi=120)
    print(f"     figure: {out / 'trial.png'}")
    print(f"2/5  baseline study of {args.n} random stimulation sets, then its report")
    study_dir = out / "study"
    summary = run_study(study_dir, n=args.n, seed=0, progress=False)
    report = write_report(study_dir)
    print(f"     {summary.counts.get('accepted', 0)} of {args.n} accepted; report: {report}")
    print("3/5  one BrakeCrash-v1 episode, constant moderate braking")
    env = gym.make("BrakeCrash-v1")
    env.reset(seed=0)
    action = np.array(stimulation, dtype=np.float32) * 2.0 - 1.0
    total, steps, done, info = 0.0, 0, False, {}
    while not done:
        _, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        steps += 1
        done = terminated or truncated
    env.close()
    summary_info = info.get("summary", {})
    peak_cf = summary_info.get("F_CF", float("nan"))
    peak_aj = summary_info.get("F_AJ", float("nan"))
    print(f"     {steps} steps, return {total:.2f}, F_CF {peak_cf:.0f} N, F_AJ {peak_aj:.0f} N")
    _demo_agents(out, study_dir, args.ppo_steps, args.cmaes_evaluations)
    return EXIT_OK


def _demo_agents(out: Path, study_dir: Path, ppo_steps: int, cmaes_evaluations: int) -> None:
    """Steps 4 and 5 of the demo: a short PPO run, then PPO, random and CMA-ES on the same
    held-out episodes, read against the demo's study."""
    from agents.evaluate import evaluate
    from agents.train import TrainError, train
    from brake_env.envs.config import DEFAULT_TARGET_PEDAL_FORCE

    env_id = "BrakePosture-v1"
    print(f"4/5  PPO on {env_id}, {ppo_steps} env steps (hyperparameters: "
          "experiments/agents/hyperparams/ppo.yml)")
    try:
        run = train(out / "ppo", "ppo", env_id, ppo_steps, seed=0,
                    eval_freq=max(1, ppo_steps // 4), progress=False)
    except TrainError as exc:
        raise CliError(f"demo PPO run: {exc}") from None
    rate = "n/a" if run.steps_per_second is None else f"{run.steps_per_second:.0f}"
    print(f"     {run.num_timesteps} env steps in {run.total_wall_time_s:.0f} s ({rate} steps/s)"
          f"; model: {run.model_path}; record: {run.out_dir / 'run.json'}")
    print(f"5/5  evaluation on {DEMO_EPISODES} held-out episodes: PPO (its best model), "
          f"random, CMA-ES ({cmaes_evaluations} candidates)")
    # The default context is fixed, so the held-out seeds only vary the random baseline.
    print(f"     {env_id}'s default context is fixed ({DEFAULT_TARGET_PEDAL_FORCE:.0f} N target, "
          "the default pulse): a deterministic policy scores the same in every episode")
    rows = []
    # PPO's best model on its held-out evaluations, as CMA-ES reports its best candidate.
    for name, kwargs in (("ppo", {"model_dir": run.out_dir, "which": "best"}),
                         ("random", {"baseline": "random", "env_id": env_id}),
                         ("cmaes", {"baseline": "cmaes", "env_id": env_id,
                                    "cmaes_evaluations": cmaes_evaluations})):
        result = evaluate(out / f"eval-{name}", episodes=DEMO_EPISODES, study_dir=study_dir,
                          **kwargs)
        m = result.summary["means"]
        rows.append((name, result.summary["mean_return"], m["F_CF"], m["F_AJ"],
                     result.files["evaluation.md"]))
    print(f"     {'policy':<8}{'return':>9}{'F_CF (N)':>10}{'F_AJ (N)':>10}  report")
    for name, ret, cf, aj, path in rows:
        print(f"     {name:<8}{ret:>9.3f}{cf or float('nan'):>10.0f}{aj or float('nan'):>10.0f}"
              f"  {path}")


register_command("demo", "run every layer end to end: a trial, a small study and report, an "
                 "RL environment episode, a short PPO run evaluated against baselines",
                 _add_demo_arguments, _run_demo)


