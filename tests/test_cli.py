"""Tests of the command-line interface (brake_env.cli) and the trial figure (brake_env.plotting).

Five simulations in total (about 1 s each once the compiled code is cached): table + plot, JSON,
params round trip, a CSV pulse, and one run of the installed ``brake-env`` console script.
Every bad-input case fails before a simulation starts.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from brake_env import ModelParams
from brake_env.cli import COMMANDS, main
from brake_env.params import MUSCLE_NAMES
from brake_env.simulator.trial import simulate_trial

U = ["0.2", "0.1", "0.1", "0.6", "0.3", "0.3"]
PRE_KEYS = {"pedal_force", "heel_distance", "hip_angle", "knee_angle", "ankle_angle",
            "hat_com_height", "accepted", "rejection_reasons"}
PEAK_KEYS = {"F_RF", "F_AT", "F_CF", "F_AJ", "peak_dorsiflexion", "t_F_RF", "t_F_AT", "t_F_CF",
             "t_F_AJ", "t_peak_dorsiflexion"}


def _check_json_result(out: str, hash_: str) -> dict:
    data = json.loads(out)  # exactly one JSON document on stdout, nothing else
    assert set(data) >= {"stimulation", "pre_impact", "peaks", "unstable", "status",
                         "params_hash"}
    assert data["params_hash"] == hash_
    assert data["stimulation"] == [float(u) for u in U]
    assert PRE_KEYS <= set(data["pre_impact"])
    assert data["unstable"] is False and data["status"] == "ok"
    assert PEAK_KEYS <= set(data["peaks"])
    assert all(math.isfinite(data["peaks"][k]) for k in PEAK_KEYS)
    assert data["peaks"]["F_AJ"] > 0
    return data


def test_subcommands_registered():
    assert {"simulate", "params"} <= set(COMMANDS)
    for cmd in COMMANDS.values():
        assert callable(cmd.add_arguments) and callable(cmd.run)


def test_help_exits_zero(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "simulate" in out and "params" in out
    assert main(["simulate", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--stimulation" in out and all(name in out for name in MUSCLE_NAMES[:3])


def test_module_help_lists_every_command():
    # ``python -m brake_env.cli`` runs the file as __main__; every command must be registered
    # by then, including those defined below the entry point functions (demo once was not).
    proc = subprocess.run([sys.executable, "-m", "brake_env.cli", "--help"],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    listed = {line.split()[0] for line in proc.stdout.splitlines()
              if line.startswith("    ") and line.split()}
    assert {"simulate", "params", "study", "report", "demo"} <= listed, proc.stdout
    assert set(COMMANDS) <= listed


def test_simulate_table_and_plot(tmp_path, capsys):
    png = tmp_path / "trial.png"
    assert main(["simulate", "--stimulation", *U, "--plot", str(png)]) == 0
    captured = capsys.readouterr()
    out = captured.out
    assert "Traceback" not in captured.err
    for text in ("brake pedal force BF", "heel distance HD", "knee angle KA", "HAT COM height",
                 "hip above the seat pan", "kinetic energy", "accepted", "F_RF", "F_AT", "F_CF",
                 "F_AJ", "dorsiflexion", " N ", " ms", " deg", ModelParams().hash):
        assert text in out, text
    # The pedal force row carries a number in N.
    row = next(line for line in out.splitlines() if "brake pedal force" in line)
    assert float(row.split()[-2]) >= 0 and row.split()[-1] == "N"

    from matplotlib.image import imread

    assert png.stat().st_size > 20_000
    image = imread(png)
    assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 500
    assert float(np.ptp(image[..., :3])) > 0.5  # not a blank/uniform canvas
    assert np.unique(image[..., :3].reshape(-1, 3), axis=0).shape[0] > 20


def test_simulate_table_gives_no_time_for_a_force_never_loaded(capsys):
    """The calf muscles alone stand the driver on the toes: the rearfoot never touches, so F_RF
    has no peak and no peak time (its stored time is 0), while the loaded forces print theirs."""
    calves = ["0", "0", "0", "0", "1", "1"]
    result = simulate_trial([float(u) for u in calves])
    assert result.peaks["F_RF"] == 0.0 and result.peaks["F_AJ"] > 0.0
    assert main(["simulate", "--stimulation", *calves]) == 0
    crash = capsys.readouterr().out.split("Crash peaks")[1].splitlines()
    f_rf = next(line for line in crash if "F_RF" in line)
    f_aj = next(line for line in crash if "F_AJ" in line)
    assert f_rf.endswith("never loaded") and " ms" not in f_rf
    assert " ms" in f_aj and "never loaded" not in f_aj
    # ... and the JSON has no time for it either (null), but one for a loaded force.
    assert main(["simulate", "--stimulation", *calves, "--json"]) == 0
    peaks = json.loads(capsys.readouterr().out)["peaks"]
    assert peaks["F_RF"] == 0.0 and peaks["t_F_RF"] is None
    assert peaks["F_AJ"] > 0.0 and peaks["t_F_AJ"] > 0.0


def test_simulate_json(capsys):
    assert main(["simulate", "--stimulation", *U, "--json"]) == 0
    captured = capsys.readouterr()
    _check_json_result(captured.out, ModelParams().hash)
    assert "Traceback" not in captured.err


def test_params_round_trip(tmp_path, capsys):
    path = tmp_path / "params.json"
    assert main(["params", "--out", str(path)]) == 0
    out = capsys.readouterr().out
    default = ModelParams()
    assert default.hash in out and str(path) in out
    assert ModelParams.from_json(path.read_text()) == default

    # Printing on stdout gives the same JSON (the hash goes to stderr).
    assert main(["params"]) == 0
    captured = capsys.readouterr()
    assert ModelParams.from_json(captured.out) == default
    assert default.hash in captured.err

    # An edited file is validated and gets its own hash (no simulation needed).
    data = json.loads(path.read_text())
    data["muscles"]["damping"] = 0.002
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(data))
    assert main(["params", "--params", str(edited)]) == 0
    captured = capsys.readouterr()
    assert ModelParams.from_json(captured.out).muscles.damping == 0.002
    assert default.hash not in captured.err

    # The written file drives a simulation.
    assert main(["simulate", "--stimulation", *U, "--params", str(path), "--json"]) == 0
    _check_json_result(capsys.readouterr().out, default.hash)


def test_simulate_csv_pulse(tmp_path, capsys):
    t = np.linspace(0.0, 0.09, 181)
    dv = 15.0  # m/s
    accel_g = -(math.pi * dv / (2 * 0.09)) * np.sin(math.pi * t / 0.09) / 9.80665
    path = tmp_path / "pulse.csv"
    path.write_text("time_s,accel_g\n" + "".join(f"{a},{b}\n" for a, b in zip(t, accel_g,
                                                                               strict=True)))
    assert main(["simulate", "--stimulation", *U, "--pulse", str(path), "--json"]) == 0
    data = _check_json_result(capsys.readouterr().out, ModelParams().hash)
    assert data["pulse"]["name"] == "pulse"
    # The crash window follows the pulse (0.09 s + 0.05 s margin).
    assert all(data["peaks"][f"t_{k}"] <= 0.14 + 1e-9 for k in ("F_RF", "F_AJ"))


def test_simulate_implausible_pulse_with_no_pulse_check(tmp_path, capsys):
    """A sign-flipped pulse (a rear impact) is refused, and simulated when asked for."""
    t = np.linspace(0.0, 0.1, 101)
    path = tmp_path / "flipped.csv"
    path.write_text("".join(f"{a},{27.35 * math.sin(math.pi * a / 0.1)}\n" for a in t))
    argv = ["simulate", "--stimulation", *U, "--pulse", str(path), "--json"]
    assert main(argv) == 2
    assert "delta-v -17.0" in capsys.readouterr().err
    assert main([*argv, "--no-pulse-check"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["pulse"]["name"] == "flipped"


def _bad_inputs(tmp_path: Path) -> list[tuple[list[str], str]]:
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("{not json")
    bad_value = tmp_path / "negative.json"
    bad_value.write_text(json.dumps({"muscles": {"damping": -1.0}}))
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps({"muscels": {}}))
    flat_cabin = tmp_path / "flat_cabin.json"
    flat_cabin.write_text(json.dumps({"cabin": {"floorpan_length": 0.0}}))
    bad_pulse = tmp_path / "pulse.csv"
    bad_pulse.write_text("time,accel\n0.0,1.0\n0.01,abc\n")
    short_pulse = tmp_path / "short.csv"
    short_pulse.write_text("0.0,1.0\n")
    in_ms = tmp_path / "milliseconds.csv"        # a 61.5 km/h half-sine with time in ms
    in_ms.write_text("".join(f"{1e3 * t},{-27.35 * math.sin(math.pi * t / 0.1)}\n"
                             for t in np.linspace(0.0, 0.1, 101)))
    ev5 = tmp_path / "test.ev5"
    ev5.write_text("")
    bad_anchor = tmp_path / "anchor.json"
    bad_anchor.write_text(json.dumps({"belts": {"lap_anchor": 0.5}}))
    sim = ["simulate", "--stimulation"]
    return [
        ([*sim, "0.1", "0.2", "0.3"], "needs 6 values"),
        ([*sim, *U, "0.4"], "got 7"),
        ([*sim, "0.1", "x", "0.1", "0.1", "0.1", "0.1"], "'x' (hamstrings) is not a number"),
        ([*sim, "0.1", "0.1", "0.1", "1.5", "0.1", "0.1"], "1.5 (vasti) is outside [0, 1]"),
        ([*sim, "-0.1", "0.1", "0.1", "0.1", "0.1", "0.1"], "-0.1 (glutei) is outside [0, 1]"),
        ([*sim, "nan", "0.1", "0.1", "0.1", "0.1", "0.1"], "not a finite number"),
        (["simulate"], "--stimulation"),
        ([*sim, *U, "--pulse", str(bad_pulse)], str(bad_pulse)),
        ([*sim, *U, "--pulse", str(short_pulse)], str(short_pulse)),
        ([*sim, *U, "--pulse", str(tmp_path / "missing.csv")], "file not found"),
        ([*sim, *U, "--pulse", str(tmp_path / "pulse.txt")], "unsupported pulse file type"),
        ([*sim, *U, "--pulse", str(in_ms)], "lasts 100 s after impact"),
        ([*sim, *U, "--pulse-units", "m/s^2"], "--pulse-units needs --pulse FILE.csv"),
        ([*sim, *U, "--pulse", str(ev5), "--pulse-units", "g"],
         "--pulse-units applies to a CSV pulse"),
        ([*sim, *U, "--pulse", str(tmp_path / "pulse.txt"), "--pulse-units", "g"],
         "unsupported pulse file type"),
        ([*sim, *U, "--params", str(bad_anchor)], "belts.lap_anchor must hold 2 values"),
        ([*sim, *U, "--params", str(bad_json)], "not valid JSON"),
        ([*sim, *U, "--params", str(bad_value)], "muscles.damping"),
        ([*sim, *U, "--params", str(unknown)], "muscels"),
        ([*sim, *U, "--params", str(flat_cabin)], "cabin.floorpan_length"),
        ([*sim, *U, "--params", str(tmp_path / "missing.json")], "missing.json"),
        ([*sim, *U, "--plot", str(tmp_path / "no_dir" / "x.png")], "does not exist"),
        ([*sim, *U, "--plot", str(tmp_path / "x.nope")], "unsupported file type"),
        (["params", "--params", str(bad_json)], "not valid JSON"),
        (["frobnicate"], "invalid choice"),
        ([], "COMMAND"),
    ]


def test_bad_inputs_exit_2(tmp_path, capsys):
    for argv, expected in _bad_inputs(tmp_path):
        code = main(argv)
        captured = capsys.readouterr()
        assert code == 2, (argv, captured.err)
        assert captured.err.startswith("brake-env: error: "), (argv, captured.err)
        assert expected in captured.err, (argv, captured.err)
        assert "Traceback" not in captured.err and "Traceback" not in captured.out
        assert captured.out == "", argv


def test_trial_figure_needs_record():
    from brake_env import TrialResult
    from brake_env.plotting import trial_figure

    result = TrialResult(np.zeros(6), {}, {}, False, "ok")
    with pytest.raises(ValueError, match="record=True"):
        trial_figure(result)


def test_draw_functions_on_plain_figure():
    from matplotlib.figure import Figure

    from brake_env.plotting import draw_belts, draw_cabin, draw_posture
    from brake_env.simulator.seated import initial_posture

    params = ModelParams()
    q = initial_posture(params)[:9]
    fig = Figure()
    ax = fig.add_subplot()
    assert draw_cabin(ax, params)
    assert draw_posture(ax, q, params, label="seated")
    assert draw_belts(ax, q, params)
    # The seated body lies inside the cabin's bounding box, the right way up.
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 < -1.0 and x1 > 0.2 and y0 < 0.0 and y1 > 0.7


def test_console_script_json():
    exe = Path(sys.executable).with_name("brake-env")
    script = str(exe) if exe.exists() else shutil.which("brake-env")
    assert script, "console script brake-env is not installed"
    proc = subprocess.run([script, "simulate", "--stimulation", *U, "--json"],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    _check_json_result(proc.stdout, ModelParams().hash)
    bad = subprocess.run([script, "simulate", "--stimulation", "2", "0", "0", "0", "0", "0"],
                         capture_output=True, text=True, timeout=300, check=False)
    assert bad.returncode == 2
    assert bad.stderr.startswith("brake-env: error: ") and "Traceback" not in bad.stderr


def test_demo_runs_every_layer(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "demo"), "--n", "40", "--ppo-steps", "64",
                 "--cmaes-evaluations", "24"]) == 0
    out = capsys.readouterr().out
    assert all(f"{k}/5" in out for k in range(1, 6))
    for name in ("ppo", "random", "cmaes"):
        assert (tmp_path / "demo" / f"eval-{name}" / "evaluation.md").exists()
    assert (tmp_path / "demo" / "ppo" / "model.zip").exists()
    assert (tmp_path / "demo" / "trial.png").stat().st_size > 20_000
    assert (tmp_path / "demo" / "study" / "trials.parquet").exists()
    assert (tmp_path / "demo" / "study" / "report.md").exists()
    assert "return" in out and "nan" not in out.lower()


def test_demo_rejects_tiny_study(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--n", "5"]) == 2
    assert "--n must be at least 20" in capsys.readouterr().err
