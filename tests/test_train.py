"""brake-env train (agents.train): short PPO/SAC runs on the native vector envs save a model that
reloads and evaluates identically, the same seed trains the same model and another seed does
not, a killed run resumes from its checkpoint, the RL Zoo entry point runs, and bad arguments
are refused with messages naming what is wrong.  Rewards are only compared with each other."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agents import train as tr
from agents.evaluate import evaluate
from brake_env import ModelParams
from brake_env.cli import main
from brake_env.presets import version_defaults

REPO = Path(__file__).resolve().parents[1]
SMALL = """\
BrakePosture-v0:
  n_envs: 8
  n_timesteps: 64
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 4
  batch_size: 16
  n_epochs: 2
  learning_rate: lin_1e-3
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=[16, 16])"
"""
SMALL_SAC = """\
BrakePosture-v0:
  n_envs: 8
  policy: 'MlpPolicy'
  normalize: true
  buffer_size: 2000
  learning_starts: 16
  batch_size: 16
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[16, 16])"
"""
KW = {"eval_freq": 32, "eval_episodes": 4, "progress": False}


def _yaml(tmp_path: Path, text: str, name: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return _yaml(tmp_path_factory.mktemp("hp"), SMALL, "ppo.yml")


@pytest.fixture(scope="module")
def ppo_runs(tmp_path_factory, small):
    root = tmp_path_factory.mktemp("runs")
    return {name: (root / name, tr.train(root / name, "ppo", "BrakePosture-v0", 64, seed,
                                          hyperparams_file=small, **KW))
            for name, seed in (("a", 3), ("b", 3), ("c", 4))}


def _weights(run_dir: Path) -> list[np.ndarray]:
    policy = tr.load_trained(run_dir)
    return [p.detach().numpy().copy() for p in policy.model.policy.parameters()]


def test_run_directory_holds_model_normalisation_logs_and_record(ppo_runs):
    out, summary = ppo_runs["a"]
    assert summary.num_timesteps >= 64 and summary.resumed_from is None
    for name in ("model.zip", "vecnormalize.pkl", "eval.csv", "evaluations.npz",
                 "best/best_model.zip", "run.json"):
        assert (out / name).is_file(), name
    assert any((out / "tb").rglob("events.out.tfevents.*"))
    assert tr.latest_checkpoint(out / "checkpoints") is not None
    record = json.loads((out / "run.json").read_text())
    args = record["arguments"]
    assert args["algo"] == "ppo" and args["seed"] == 3 and args["steps"] == 64
    # the run records the parameters of the id's version, not today's defaults
    assert args["params_hash"] == version_defaults("v0").hash != ModelParams().hash
    assert args["hyperparams"]["n_envs"] == 8
    assert record["finished"] and record["num_timesteps"] == summary.num_timesteps
    for key in ("torch", "stable_baselines3", "gymnasium", "numpy", "brake_env"):
        assert key in record["versions"]
    assert record["total_wall_time_s"] > 0 and record["steps_per_second"] > 0
    curve = tr.read_eval_curve(out)
    assert [row["timesteps"] for row in curve] == sorted(row["timesteps"] for row in curve)
    assert len(curve) >= 2


def test_reload_evaluates_identically_and_the_seed_decides_the_model(ppo_runs, tmp_path):
    a, b, c = (ppo_runs[k][0] for k in "abc")
    for wa, wb in zip(_weights(a), _weights(b), strict=True):
        np.testing.assert_array_equal(wa, wb)
    assert any(not np.array_equal(wa, wc)
               for wa, wc in zip(_weights(a), _weights(c), strict=True))
    first = evaluate(tmp_path / "e1", model_dir=a, episodes=3).episodes
    again = evaluate(tmp_path / "e2", model_dir=a, episodes=3).episodes
    twin = evaluate(tmp_path / "e3", model_dir=b, episodes=3).episodes
    cols = ["episode_return", "F_CF", "F_AJ", "pedal_force", "u_vasti"]
    np.testing.assert_array_equal(first[cols].to_numpy(), again[cols].to_numpy())
    np.testing.assert_array_equal(first[cols].to_numpy(), twin[cols].to_numpy())
    # the loaded policy acts as the model does with the saved normalisation applied by hand
    policy = tr.load_trained(a)
    obs = np.array([[0.4, 1.0, 1.0]], dtype=np.float32)
    manual, _ = policy.model.predict(policy.normalizer.normalize_obs(obs), deterministic=True)
    np.testing.assert_array_equal(policy.act(obs), manual)


def test_best_model_reloads_with_its_normalisation_and_reproduces_its_evaluation(ppo_runs,
                                                                                  tmp_path):
    out, _ = ppo_runs["a"]
    assert (out / "best" / "vecnormalize.pkl").is_file()
    best = evaluate(tmp_path, model_dir=out, episodes=2, which="best")
    # the default context is fixed, so the held-out test episodes are those of the
    # EvalCallback (float32 rewards there)
    logged = max(row["mean_return"] for row in tr.read_eval_curve(out))
    assert best.summary["mean_return"] == pytest.approx(logged, rel=1e-6)
    with pytest.raises(tr.TrainError, match="which must be one of"):
        tr.load_trained(out, "last")


def test_missing_or_damaged_run_files_are_named(ppo_runs, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(ppo_runs["a"][0], copy)
    (copy / "vecnormalize.pkl").write_text("garbage\n")
    with pytest.raises(tr.TrainError, match=r"cannot load the normalisation statistics .*"
                                            r"vecnormalize\.pkl"):
        tr.load_trained(copy)
    (copy / "vecnormalize.pkl").unlink()
    with pytest.raises(tr.TrainError, match=r"vecnormalize\.pkl is missing: the run was "
                                            r"trained on normalised observations"):
        tr.load_trained(copy)
    (copy / "model.zip").write_bytes(b"not a zip")
    with pytest.raises(tr.TrainError, match=r"cannot load the final model .*model\.zip"):
        tr.load_trained(copy)


def test_a_run_with_evaluations_but_no_checkpoint_keeps_its_arguments(ppo_runs, small, tmp_path):
    """Evaluations come before the first checkpoint: a run stopped between them has results
    (eval.csv, best/, tb/) that other arguments must not be mixed with."""
    import shutil

    stopped = tmp_path / "stopped"
    stopped.mkdir()
    for name in ("run.json", "eval.csv"):
        shutil.copy(ppo_runs["a"][0] / name, stopped / name)
    with pytest.raises(tr.TrainError, match=r"seed \(--seed\): 3 in the directory, 5 requested"):
        tr.train(stopped, "ppo", "BrakePosture-v0", 64, 5, hyperparams_file=small, **KW)


def test_finished_run_is_not_trained_again(ppo_runs, small):
    out, summary = ppo_runs["a"]
    before = (out / "model.zip").read_bytes()
    again = tr.train(out, "ppo", "BrakePosture-v0", 64, 3, hyperparams_file=small, **KW)
    assert again.already_finished and again.num_timesteps == summary.num_timesteps
    assert (out / "model.zip").read_bytes() == before


def test_other_arguments_on_an_existing_run_are_refused(ppo_runs, small, capsys):
    out, _ = ppo_runs["a"]
    with pytest.raises(tr.TrainError, match=r"seed \(--seed\): 3 in the directory, 5 requested"):
        tr.train(out, "ppo", "BrakePosture-v0", 64, 5, hyperparams_file=small, **KW)
    code = main(["train", "--algo", "ppo", "--env", "BrakePosture-v0", "--steps", "128",
                 "--seed", "3", "--out", str(out), "--hyperparams", str(small)])
    err = capsys.readouterr().err
    assert code == 2 and "total env steps (--steps): 64 in the directory, 128 requested" in err


@pytest.mark.parametrize(("argv", "message"), [
    (["--algo", "dqn"], "invalid choice: 'dqn'"),
    (["--algo", "ppo", "--steps", "0"], "0 is less than 1"),
    (["--algo", "ppo", "--seed", "1000"], "--seed must be at most 999"),
    (["--algo", "ppo", "--env-option", "braking_weight"], "is not NAME=VALUE"),
    (["--algo", "ppo", "--env-option", "warp=3"], "has no option(s) ['warp']"),
])
def test_bad_cli_arguments_give_clear_errors(tmp_path, small, capsys, argv, message):
    base = ["train", "--env", "BrakePosture-v0", "--out", str(tmp_path / "r"),
            "--hyperparams", str(small), "--no-progress"]
    code = main(base + argv)
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "r" / "model.zip").exists()


def test_bad_hyperparameters_name_the_file_and_key(tmp_path):
    with pytest.raises(tr.TrainError, match="no entry for BrakeCrash-v0"):
        tr.load_hyperparams("ppo", "BrakeCrash-v0", _yaml(tmp_path, SMALL, "a.yml"))
    bad = _yaml(tmp_path, SMALL.replace("n_envs: 8", "n_envs: 0"), "b.yml")
    with pytest.raises(tr.TrainError, match=r"b\.yml \[BrakePosture-v0\]: n_envs must be"):
        tr.load_hyperparams("ppo", "BrakePosture-v0", bad)
    typo = _yaml(tmp_path, SMALL + "  n_stepz: 3\n", "c.yml")
    with pytest.raises(tr.TrainError, match="n_stepz"):
        tr.train(tmp_path / "r", "ppo", "BrakePosture-v0", 8, 0, hyperparams_file=typo, **KW)
    not_a_rate = _yaml(tmp_path, SMALL.replace("lin_1e-3", "abc"), "d.yml")
    with pytest.raises(tr.TrainError, match=r"d\.yml \[BrakePosture-v0\]: the PPO arguments "
                                            r"are not valid: AssertionError"):
        tr.train(tmp_path / "r", "ppo", "BrakePosture-v0", 8, 0, hyperparams_file=not_a_rate,
                 **KW)
    # the failed runs produced nothing, so the corrected file trains in the same directory
    fixed = tr.train(tmp_path / "r", "ppo", "BrakePosture-v0", 8, 0,
                     hyperparams_file=_yaml(tmp_path, SMALL, "e.yml"), **KW)
    assert fixed.num_timesteps >= 8
    with pytest.raises(tr.TrainError, match="unknown algorithm 'a2c'"):
        tr.train(tmp_path / "r2", "a2c", "BrakePosture-v0", 8, 0)
    with pytest.raises(tr.TrainError, match="steps must be a whole number >= 1"):
        tr.train(tmp_path / "r3", "ppo", "BrakePosture-v0", 0, 0, hyperparams_file=typo)


def test_shipped_hyperparameter_files_resolve_for_both_envs():
    for algo in tr.ALGOS:
        for env_id in ("BrakePosture-v0", "BrakeCrash-v0"):
            hp = tr.load_hyperparams(algo, env_id)
            assert 1 <= hp.n_envs <= tr.MAX_ENVS and hp.n_timesteps >= 1
            assert isinstance(hp.algo_kwargs["policy_kwargs"], dict)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "brake_env.cli", *args]


def test_killed_sac_run_resumes_from_its_checkpoint(tmp_path):
    hp = _yaml(tmp_path, SMALL_SAC, "sac.yml")
    out = tmp_path / "run"
    argv = _cli("train", "--algo", "sac", "--env", "BrakePosture-v0", "--steps", "640",
                "--seed", "1", "--out", str(out), "--hyperparams", str(hp),
                "--checkpoint-freq", "64", "--eval-freq", "320", "--eval-episodes", "2",
                "--no-progress")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
                            start_new_session=True)
    ckpt = out / "checkpoints"
    deadline = time.monotonic() + 120
    try:
        while not (ckpt.is_dir() and tr.latest_checkpoint(ckpt) is not None):
            assert proc.poll() is None, proc.stdout.read().decode()
            assert time.monotonic() < deadline, "no checkpoint within 120 s"
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    first = tr.latest_checkpoint(out / "checkpoints")
    assert first is not None and 0 < first < 640
    assert not (out / "model.zip").exists()
    assert any((out / "checkpoints").glob("model_replay_buffer_*_steps.pkl"))
    done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=180)
    assert done.returncode == 0, done.stderr
    resumed = tr.latest_checkpoint(out / "checkpoints")
    record = json.loads((out / "run.json").read_text())
    last = record["runs"][-1]
    assert last["resumed_from"] is not None and last["resumed_from"] >= first
    assert last["start_timesteps"] == last["resumed_from"]
    assert record["finished"] and record["num_timesteps"] >= 640
    assert resumed is not None and resumed >= last["resumed_from"]
    assert (out / "model.zip").is_file() and "resumed from the checkpoint" in done.stdout
    assert tr.load_trained(out).model.num_timesteps == record["num_timesteps"]


def test_rl_zoo_entry_point_trains_a_few_hundred_steps(tmp_path):
    argv = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env",
            "BrakePosture-v0", "--gym-packages", "brake_env", "-conf",
            str(REPO / "experiments/agents/hyperparams/ppo.yml"), "-n", "256",
            "--log-folder", str(tmp_path / "zoo"), "--eval-freq", "-1", "--seed", "0",
            "--num-threads", "1"]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    saved = list((tmp_path / "zoo" / "ppo").glob("BrakePosture-v0_*/BrakePosture-v0.zip"))
    assert saved, done.stdout[-2000:]
    from stable_baselines3 import PPO

    assert PPO.load(saved[0], device="cpu").num_timesteps >= 256
