"""brake-env evaluate (agents.evaluate): the outputs hold the listed columns and files, the
regression predictions and study percentiles are those computed independently here, CMA-ES beats
the random baseline on the same held-out episodes, a BrakeCrash-v1 evaluation writes the time
series around the impact, and bad arguments are refused.  No reward value is hard-coded."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from agents import evaluate as ev
from agents import train as tr
from agents.baseline import read_trials, run_study
from agents.regression import fit
from brake_env.cli import main
from brake_env.injury import ankle_injury_probability
from brake_env.risk import paper_risk_map

CRASH_KWARGS = {"time_to_impact_range": (0.2, 0.3)}
TINY = """\
BrakePosture-v1:
  n_envs: 4
  policy: 'MlpPolicy'
  normalize: true
  n_steps: 4
  batch_size: 8
  n_epochs: 1
  policy_kwargs: "dict(net_arch=[8])"
BrakeCrash-v1:
  n_envs: 4
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  n_steps: 16
  batch_size: 32
  n_epochs: 1
  policy_kwargs: "dict(net_arch=[8])"
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    run_study(out, n=300, seed=0, progress=False)
    return out


@pytest.fixture(scope="module")
def random_eval(tmp_path_factory, study):
    return ev.evaluate(tmp_path_factory.mktemp("random"), baseline="random",
                       env_id="BrakePosture-v1", episodes=8, study_dir=study, seed=0)


def test_outputs_hold_the_listed_columns_and_files(random_eval):
    out = random_eval.out_dir
    for name in ("evaluation.md", "episodes.csv", "evaluation.json", "risk_map_F_CF.png",
                 "risk_map_F_AJ.png", "predicted_vs_simulated.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    frame = pd.read_csv(out / "episodes.csv")
    assert list(frame.columns[:len(ev.EPISODE_COLUMNS)]) == list(ev.EPISODE_COLUMNS)
    assert len(frame) == 8
    assert list(frame["seed"]) == [tr.TEST_SEED_START + k for k in range(8)]
    for column in ("u_glutei", "u_soleus", "t_F_CF", "episode_return"):
        assert column in frame.columns
    text = (out / "evaluation.md").read_text()
    assert "random on BrakePosture-v1" in text and "| episode | episode_return" in text
    assert text.count("\n| ") >= 8 + 2


def test_predictions_percentiles_and_risks_are_recomputed(random_eval, study):
    frame = random_eval.episodes
    ok = frame.loc[np.isfinite(frame["pedal_force"].to_numpy(dtype=float))]
    bf, hd, ka = (ok[c].to_numpy(dtype=float) for c in ("pedal_force", "heel_distance",
                                                         "knee_angle"))
    paper = paper_risk_map().predict(bf, hd, ka)
    trials = read_trials(study)
    accepted = trials.loc[trials["accepted"] & trials["crashed"] & ~trials["unstable"]]
    fitted = fit(accepted).predict(bf, hd, ka)
    for name in ("F_RF", "F_CF", "F_AJ"):
        np.testing.assert_allclose(ok[f"paper_{name}"], getattr(paper, name), rtol=1e-12)
        np.testing.assert_allclose(ok[f"study_{name}"], getattr(fitted, name), rtol=1e-9)
        assert not np.allclose(ok[f"paper_{name}"], ok[f"study_{name}"])
    np.testing.assert_allclose(ok["ankle_injury_probability"],
                               ankle_injury_probability(ok["F_AJ"].to_numpy()), rtol=1e-12)
    np.testing.assert_array_equal(ok["calcaneal_fracture_risk"], ok["F_RF"] >= 4000.0)
    ranked = 0
    for _, row in ok.iterrows():
        near = accepted.loc[(accepted["pedal_force"] - row["pedal_force"]).abs()
                            <= ev.SIMILAR_BF_FRACTION * row["pedal_force"]]
        assert row["similar_trials"] == len(near)
        if len(near) >= ev.MIN_SIMILAR:
            ranked += 1
            assert row["F_CF_percentile"] == pytest.approx(
                100.0 * np.mean(near["F_CF"] <= row["F_CF"]))
            assert row["similar_F_AJ_median"] == pytest.approx(np.median(near["F_AJ"]))
        else:
            assert np.isnan(row["F_CF_percentile"])
    assert ranked >= 1


def test_cmaes_beats_random_on_the_same_episodes(tmp_path, random_eval):
    cma = ev.evaluate(tmp_path, baseline="cmaes", env_id="BrakePosture-v1", episodes=8,
                      cmaes_evaluations=48)
    assert cma.summary["cmaes_searches"] == 1          # the default context is fixed
    assert list(cma.episodes["seed"]) == list(random_eval.episodes["seed"])
    assert cma.summary["mean_return"] > random_eval.summary["mean_return"]
    assert cma.episodes["episode_return"].nunique() == 1


def test_trained_model_is_evaluated_with_its_environment(tmp_path):
    hp = tmp_path / "ppo.yml"
    hp.write_text(TINY, encoding="utf-8")
    run = tmp_path / "run"
    tr.train(run, "ppo", "BrakePosture-v1", 16, 0, env_kwargs={"target_pedal_force": 500.0},
             hyperparams_file=hp, eval_freq=16, eval_episodes=2, progress=False)
    result = ev.evaluate(tmp_path / "eval", model_dir=run, episodes=2)
    assert result.env_id == "BrakePosture-v1"
    assert (result.episodes["target_pedal_force"] == 500.0).all()
    assert result.summary["trained_timesteps"] >= 16
    with pytest.raises(ev.EvaluationError, match="was trained on BrakePosture-v1"):
        ev.evaluate(tmp_path / "x", model_dir=run, env_id="BrakeCrash-v1")


def test_crash_evaluation_writes_the_time_series_around_the_impact(tmp_path):
    result = ev.evaluate(tmp_path, baseline="max", env_id="BrakeCrash-v1", episodes=2,
                         env_kwargs=CRASH_KWARGS)
    series = pd.read_csv(tmp_path / "timeseries.csv")
    assert list(series.columns) == list(ev.TIMESERIES_COLUMNS)
    assert (tmp_path / "timeseries.png").stat().st_size > 0
    assert sorted(series["episode"].unique()) == [0, 1]
    for e, rows in series.groupby("episode"):
        t = rows["time_from_impact"].to_numpy()
        assert t[0] < 0.0 < t[-1] and np.all(np.diff(t) > 0)
        assert (rows.loc[rows["time_from_impact"] < -1e-9, "peak_F_CF"] == 0.0).all()
        assert rows["peak_F_CF"].iloc[-1] == pytest.approx(result.episodes["F_CF"].iloc[e])
        # returns are the sums of the recorded step rewards
        assert rows["reward"].sum() == pytest.approx(result.episodes["episode_return"].iloc[e])
        # stimulation 1 arrives after the neural delay (30 ms)
        assert rows["u_vasti"].iloc[0] < 0.5 and rows["u_vasti"].iloc[-1] == 1.0
    # a posture evaluation into the same folder leaves no stale crash time series there
    (tmp_path / "notes.txt").write_text("mine")
    again = ev.evaluate(tmp_path, baseline="max", env_id="BrakePosture-v1", episodes=2)
    assert not (tmp_path / "timeseries.csv").exists() and not (tmp_path / "timeseries.png").exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "notes.txt") == sorted(
        path.name for path in again.files.values())
    assert "# Evaluation: max on BrakePosture-v1" in (tmp_path / "evaluation.md").read_text()
    # ... and an evaluation that fails leaves the earlier one as it was
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(ValueError, match="target_pedal_forse"):
        ev.evaluate(tmp_path, baseline="max", env_id="BrakePosture-v1", episodes=2,
                    env_kwargs={"target_pedal_forse": 500.0})
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_trained_crash_policy_gets_its_time_series(tmp_path):
    hp = tmp_path / "ppo.yml"
    hp.write_text(TINY, encoding="utf-8")
    run = tmp_path / "run"
    tr.train(run, "ppo", "BrakeCrash-v1", 64, 0, env_kwargs=CRASH_KWARGS, hyperparams_file=hp,
             eval_freq=64, eval_episodes=2, progress=False)
    result = ev.evaluate(tmp_path / "eval", model_dir=run, episodes=2)
    assert result.env_id == "BrakeCrash-v1" and result.timeseries is not None
    assert (tmp_path / "eval" / "timeseries.png").is_file()
    # after the neural delay (3 steps) the stimulations follow the observations: a
    # closed-loop policy, not a constant one
    late = result.timeseries.loc[result.timeseries["step"] > 5]
    u = late[[f"u_{m}" for m in ("glutei", "vasti", "soleus")]].to_numpy()
    assert np.ptp(u, axis=0).max() > 0.0
    np.testing.assert_allclose(result.timeseries.groupby("episode")["reward"].sum(),
                               result.episodes["episode_return"], rtol=1e-9)


@pytest.mark.parametrize(("argv", "message"), [
    (["--baseline", "random"], "--baseline needs --env"),
    (["--baseline", "best", "--env", "BrakePosture-v1"], "invalid choice: 'best'"),
    (["--env", "BrakePosture-v1"], "give either a trained run directory or --baseline"),
    (["nowhere", "--baseline", "max"], "not both"),
    (["nowhere"], "is not a brake-env train directory"),
    (["--baseline", "max", "--env", "BrakePosture-v1", "--episodes", "0"], "0 is less than 1"),
    (["--baseline", "max", "--env", "BrakePosture-v1", "--study", "nostudy"],
     "has no trials.parquet"),
])
def test_bad_arguments_give_clear_errors(tmp_path, capsys, argv, message):
    code = main(["evaluate", "--out", str(tmp_path / "e"), *argv])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "e" / "evaluation.md").exists()
