"""Tests of the random-activation study (agents.baseline, ``brake-env study``).

One reference study of N = 200 sets in chunks of 40 (about 4 s) is run once through the CLI; the
other tests compare against its bytes: a second run, an interrupted-then-resumed run (stopped by
``max_chunks``, by SIGKILL of a real ``brake-env study`` process, and with damaged, foreign and
missing chunk files), and the same chunks on a two-process Dask cluster.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from agents import baseline
from agents.baseline import (
    MixedMachinesWarning,
    StudyError,
    draw_stimulations,
    run_study,
    study_columns,
)
from brake_env import ModelParams, half_sine_pulse, simulate_trials
from brake_env.cli import COMMANDS, main
from brake_env.machine import machine_record, platform_key
from brake_env.params import MUSCLE_NAMES

N = 200
CHUNK = 40
SEED = 3
ARGS = ["--n", str(N), "--seed", str(SEED), "--chunk-size", str(CHUNK), "--no-progress"]


MACHINE_KEY = b"brake_env.study_chunk_machine"


def _bytes(path: Path) -> bytes:
    return Path(path).read_bytes()


def _other_machine() -> dict:
    """This machine's record with another CPU and numpy: a machine whose rows may differ."""
    other = machine_record()
    other.update(cpu_model="Other CPU 9000", isa_level="x86-64-v4")
    other["versions"]["numpy"] = "0.0.other"
    return other


def _set_chunk_machine(path: Path, record: dict | None) -> None:
    """Rewrite a chunk file's machine record (None: remove it, as in a chunk written before
    machines were recorded), keeping its rows and its stamp."""
    table = pq.read_table(path)
    metadata = {k: v for k, v in table.schema.metadata.items() if k != MACHINE_KEY}
    if record is not None:
        metadata[MACHINE_KEY] = json.dumps(record).encode()
    pq.write_table(table.replace_schema_metadata(metadata), path, **baseline._PARQUET_OPTIONS)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The reference study, run through the CLI; returns (directory, stdout)."""
    out = tmp_path_factory.mktemp("study") / "ref"
    import io
    from contextlib import redirect_stdout

    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(["study", *ARGS, "--out", str(out)])
    assert code == 0
    return out, buf.getvalue()


def test_study_registered():
    # the CLI imports its command modules when it builds its parser
    assert main(["study", "--help"]) == 0
    assert {"study", "report", "simulate", "params"} <= set(COMMANDS)


def test_stimulations_deterministic_and_uniform():
    u = draw_stimulations(5000, 11)
    assert u.shape == (5000, len(MUSCLE_NAMES))
    assert np.array_equal(u, np.random.default_rng(11).uniform(0, 1, (5000, 6)))
    assert np.array_equal(draw_stimulations(100, 11), u[:100])  # chunking cannot change rows
    assert u.min() >= 0.0 and u.max() < 1.0
    assert np.allclose(u.mean(axis=0), 0.5, atol=0.02)
    assert not np.array_equal(draw_stimulations(100, 12), u[:100])


def test_small_study_end_to_end(reference):
    out, stdout = reference
    assert f"wrote {out / 'trials.parquet'}" in stdout and "trials/s" in stdout
    trials = pd.read_parquet(out / "trials.parquet")
    assert list(trials.columns) == study_columns()
    assert isinstance(trials.index, pd.RangeIndex) and trials.index.equals(pd.RangeIndex(N))
    assert np.array_equal(trials["trial"].to_numpy(), np.arange(N))
    u = trials[[f"u_{m}" for m in MUSCLE_NAMES]].to_numpy()
    assert np.array_equal(u, draw_stimulations(N, SEED))

    # Crash exactly for the accepted (and stable) sets; peaks only where crashed.
    assert trials["crashed"].equals(trials["accepted"] & ~trials["unstable"])
    assert trials.loc[trials["crashed"], "F_AJ"].notna().all()
    assert trials.loc[~trials["crashed"], "F_AJ"].isna().all()
    acc = trials["accepted"]
    assert 0 < acc.sum() < N  # this seed has both accepted and rejected sets
    rejected_bf = ~trials["pedal_force"].between(0, 1200)
    assert trials["rejected_pedal_force"].equals(rejected_bf)

    study = json.loads((out / "study.json").read_text())
    c = study["counts"]
    assert c["total"] == N
    assert c["accepted"] == int(acc.sum())
    assert c["rejected"] == N - c["accepted"]
    assert c["crashed"] == int(trials["crashed"].sum())
    assert c["unstable"] == int(trials["unstable"].sum())
    for reason in ("pedal_force", "heel_distance", "hat_com_height", "unstable"):
        assert c[f"rejected_{reason}"] == int(trials[f"rejected_{reason}"].sum())
    params = ModelParams()
    assert study["params_hash"] == params.hash
    assert ModelParams.from_dict(study["params"]).hash == params.hash
    assert study["pulse"]["key"] == baseline.pulse_key(half_sine_pulse())
    assert (study["n"], study["seed"], study["chunk_size"], study["n_chunks"]) == (N, SEED,
                                                                                   CHUNK, 5)
    assert set(study["versions"]) >= {"brake_env", "numpy", "numba", "python"}
    t = study["timing"]
    assert t["wall_time_s"] > 0 and t["trials_per_second"] > 0
    # a share of wall-clock time: recorded, not a speed check (it falls with load and with cold
    # caches; experiments/README.md measures it on an idle machine)
    assert 0.0 < t["simulation_fraction"] <= 1.0
    assert t["trials_simulated"] == N and t["chunks_computed"] == 5
    assert t["total_wall_time_s"] == pytest.approx(t["wall_time_s"])
    import hashlib

    assert study["files"]["trials_sha256"] == hashlib.sha256(
        _bytes(out / "trials.parquet")).hexdigest()
    # No timestamps, paths or machines in the table's metadata.
    meta = pq.read_metadata(out / "trials.parquet")
    assert b"brake_env.study_chunk" not in (meta.metadata or {})
    assert MACHINE_KEY not in (meta.metadata or {})


def test_study_records_its_machine(reference, tmp_path):
    out, _ = reference
    here = machine_record()
    study = json.loads((out / "study.json").read_text())
    assert study["machines"] == [{"platform_key": platform_key(here), "record": here,
                                  "chunks": [[0, 4]], "n_chunks": 5, "n_trials": N}]
    assert study["mixed_machines"] is False
    assert [r["machine_key"] for r in json.loads((out / "runs.json").read_text())] == [
        platform_key(here)]
    for chunk in sorted((out / "chunks").glob("chunk-*.parquet")):
        assert json.loads(pq.read_schema(chunk).metadata[MACHINE_KEY]) == here
    # Reassembling one machine's chunks does not warn.
    d = tmp_path / "copy"
    shutil.copytree(out, d)
    with warnings.catch_warnings():
        warnings.simplefilter("error", MixedMachinesWarning)
        again = run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False)
    assert again.chunks_reused == 5 and not again.mixed_machines


def test_chunks_from_another_machine_make_a_mixed_study(reference, tmp_path):
    """Chunk 1 computed elsewhere (its machine record rewritten, its stamp kept), chunks 3 and 4
    still to do: the resumed study keeps chunk 1, says it is mixed and warns, and its table is
    byte for byte the unmixed one (the machine records stay in the chunks)."""
    out, _ = reference
    d = tmp_path / "mixed"
    shutil.copytree(out, d)
    for k in (3, 4):
        (d / "chunks" / f"chunk-{k:05d}.parquet").unlink()
    other = _other_machine()
    _set_chunk_machine(d / "chunks" / "chunk-00001.parquet", other)
    with pytest.warns(MixedMachinesWarning, match=r"(?s)do not all come from one known machine"
                      r".*Other CPU 9000.*cross-machine tolerance .*docs/reproducibility.md, "
                      r"not bitwise"):
        summary = run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False)
    assert summary.complete and summary.chunks_reused == 3 and summary.chunks_computed == 2
    assert summary.mixed_machines
    study = json.loads((d / "study.json").read_text())
    assert study["mixed_machines"] is True
    here = machine_record()
    assert [(m["platform_key"], m["record"], m["chunks"], m["n_chunks"], m["n_trials"])
            for m in study["machines"]] == [
        (platform_key(here), here, [[0, 0], [2, 4]], 4, 4 * CHUNK),
        (platform_key(other), other, [[1, 1]], 1, CHUNK)]
    assert _bytes(d / "trials.parquet") == _bytes(out / "trials.parquet")


def test_a_chunk_without_a_machine_record_counts_as_unknown(reference, tmp_path):
    """A chunk written before chunks recorded their machine is reused (it belongs to the study)
    but its machine is "unknown", which makes the study mixed."""
    out, _ = reference
    d = tmp_path / "old"
    shutil.copytree(out, d)
    _set_chunk_machine(d / "chunks" / "chunk-00002.parquet", None)
    with pytest.warns(MixedMachinesWarning, match=r"unknown \(not recorded in the chunk files\) "
                                                  r"for 1 chunk \("):
        summary = run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False)
    assert summary.chunks_reused == 5 and summary.chunks_computed == 0
    study = json.loads((d / "study.json").read_text())
    assert study["mixed_machines"] is True
    assert [(m["platform_key"], m["record"], m["chunks"]) for m in study["machines"]] == [
        (platform_key(machine_record()), machine_record(), [[0, 1], [3, 4]]),
        ("unknown", None, [[2, 2]])]
    assert _bytes(d / "trials.parquet") == _bytes(out / "trials.parquet")
    # Old chunks alone: one "machine", but not known to be one, so still mixed.
    for chunk in (d / "chunks").glob("chunk-*.parquet"):
        _set_chunk_machine(chunk, None)
    with pytest.warns(MixedMachinesWarning, match="for 5 chunks"):
        run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False)
    study = json.loads((d / "study.json").read_text())
    assert study["mixed_machines"] is True
    assert [(m["platform_key"], m["chunks"]) for m in study["machines"]] == [("unknown",
                                                                               [[0, 4]])]


def test_rows_equal_direct_simulation(reference):
    """Chunked study rows are bitwise those of one simulate_trials call on the same sets."""
    out, _ = reference
    trials = pd.read_parquet(out / "trials.parquet")
    rows = [0, 41, 119, 199]
    direct = simulate_trials(draw_stimulations(N, SEED)[rows], crash="accepted", workers=1)
    got = trials.iloc[rows].drop(columns="trial").reset_index(drop=True)
    pd.testing.assert_frame_equal(got, direct, check_exact=True)


def test_reproducible_bytes(reference, tmp_path):
    out, _ = reference
    again = tmp_path / "again"
    summary = run_study(again, n=N, seed=SEED, chunk_size=CHUNK, workers=1, progress=False)
    assert summary.complete and summary.chunks_computed == 5
    assert _bytes(again / "trials.parquet") == _bytes(out / "trials.parquet")
    # A different seed gives a different table.
    other = run_study(tmp_path / "other", n=CHUNK, seed=SEED + 1, chunk_size=CHUNK,
                      progress=False)
    assert _bytes(other.trials_path) != _bytes(out / "trials.parquet")


def test_a_changed_or_foreign_table_is_refused_and_rebuilt(reference, tmp_path):
    """read_trials (the report's and the evaluation's reader) refuses a trials.parquet that is
    not the one study.json records: a flipped bit, another study's table, a truncated file.
    Running the study again rebuilds the recorded bytes from its chunks."""
    out, _ = reference
    d = tmp_path / "copy"
    shutil.copytree(out, d)
    table = d / "trials.parquet"
    original = _bytes(table)
    flipped = bytearray(original)
    flipped[len(flipped) // 2] ^= 1
    other = run_study(tmp_path / "other", n=CHUNK, seed=SEED + 1, chunk_size=CHUNK,
                      progress=False)
    for damaged in (bytes(flipped), _bytes(other.trials_path), original[:5]):
        table.write_bytes(damaged)
        with pytest.raises(StudyError, match="is not the table that .*study.json records"):
            baseline.read_trials(d)
    rebuilt = run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False)
    assert rebuilt.chunks_computed == 0 and _bytes(table) == original
    assert len(baseline.read_trials(d)) == N
    # Without a study record a table is read as it is, and an unreadable one named.
    (d / "study.json").unlink()
    table.write_bytes(original[:5])
    with pytest.raises(StudyError, match="is not a readable Parquet table"):
        baseline.read_trials(d)


def test_a_damaged_run_history_is_kept_aside_with_a_warning(reference, tmp_path):
    out, _ = reference
    d = tmp_path / "copy"
    shutil.copytree(out, d)
    (d / "runs.json").write_text("{not json")
    with pytest.warns(UserWarning, match=r"runs.json was damaged .*kept as runs.json.damaged"):
        summary = run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False)
    assert (d / "runs.json.damaged").read_text() == "{not json"
    assert len(json.loads((d / "runs.json").read_text())) == 1
    assert summary.complete and _bytes(d / "trials.parquet") == _bytes(out / "trials.parquet")


def test_resume_after_max_chunks_and_damage(reference, tmp_path):
    out, _ = reference
    d = tmp_path / "resume"
    seen = []
    part = run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False, max_chunks=3,
                     on_chunk=seen.append)
    assert not part.complete and part.chunks_done == 3 and seen == [0, 1, 2]
    assert part.trials_path is None
    assert not (d / "trials.parquet").exists() and not (d / "study.json").exists()
    chunks = sorted((d / "chunks").glob("chunk-*.parquet"))
    assert [c.name for c in chunks] == [f"chunk-{k:05d}.parquet" for k in range(3)]

    # Damage: truncate chunk 1 (as if killed while writing without the atomic rename), put a
    # foreign chunk (another seed) in place of chunk 2, leave a stale temporary file.
    data = chunks[1].read_bytes()
    chunks[1].write_bytes(data[: len(data) // 2])
    foreign = run_study(tmp_path / "foreign", n=CHUNK * 3, seed=SEED + 1, chunk_size=CHUNK,
                        progress=False)
    shutil.copy(foreign.out_dir / "chunks" / "chunk-00002.parquet", chunks[2])
    (d / "chunks" / ".chunk-00003.parquet.tmp-999").write_bytes(b"partial")

    done = run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False, workers=1)
    assert done.complete
    assert done.chunks_reused == 1 and done.chunks_recomputed == 2 and done.chunks_computed == 4
    assert not list((d / "chunks").glob(".chunk-*"))
    assert _bytes(d / "trials.parquet") == _bytes(out / "trials.parquet")
    t = json.loads((d / "study.json").read_text())["timing"]
    assert t["runs"] == 2 and t["chunks_computed"] == 4
    assert t["total_wall_time_s"] > t["wall_time_s"] > 0

    # Flip one byte inside a data page of chunk 0 (the middle of its largest column chunk, away
    # from the page headers, which the checksums do not cover): the page checksum catches it.
    c0 = d / "chunks" / "chunk-00000.parquet"
    raw = bytearray(c0.read_bytes())
    group = pq.ParquetFile(c0).metadata.row_group(0)
    largest = max((group.column(k) for k in range(group.num_columns)),
                  key=lambda col: col.total_compressed_size)
    raw[largest.data_page_offset + largest.total_compressed_size // 2] ^= 0xFF
    c0.write_bytes(bytes(raw))
    again = run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False)
    assert again.chunks_recomputed == 1 and again.chunks_computed == 1
    assert _bytes(d / "trials.parquet") == _bytes(out / "trials.parquet")

    # Complete: a rerun simulates nothing and rewrites the same bytes.
    rerun = run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False)
    assert rerun.chunks_computed == 0 and rerun.chunks_reused == 5
    assert rerun.trials_per_second is None
    assert _bytes(d / "trials.parquet") == _bytes(out / "trials.parquet")


def test_resume_after_sigkill(reference, tmp_path):
    """Kill a real ``brake-env study`` process once two chunks are on disk, then resume it."""
    out, _ = reference
    d = tmp_path / "killed"
    cmd = [sys.executable, "-m", "brake_env.cli", "study", *ARGS, "--workers", "1", "--out",
           str(d)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((d / "chunks").glob("chunk-*.parquet"))) >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (d / "trials.parquet").exists()
    before = len(list((d / "chunks").glob("chunk-*.parquet")))
    assert 2 <= before < 5

    assert main(["study", *ARGS, "--out", str(d)]) == 0
    assert _bytes(d / "trials.parquet") == _bytes(out / "trials.parquet")
    t = json.loads((d / "study.json").read_text())["timing"]
    assert t["chunks_reused"] == before and t["chunks_computed"] == 5 - before


def test_different_arguments_refused(reference, capsys, monkeypatch):
    out, _ = reference
    stamp = _bytes(out / "trials.parquet")
    with pytest.raises(StudyError, match=r"seed: 3 in the directory, 4 requested"):
        run_study(out, n=N, seed=SEED + 1, chunk_size=CHUNK, progress=False)
    with pytest.raises(StudyError, match=r"n \(number of stimulation sets\): 200") as exc:
        run_study(out, n=N + 1, seed=SEED, chunk_size=CHUNK + 1, progress=False)
    assert "chunk size: 40 in the directory, 41 requested" in str(exc.value)
    assert "seed" not in str(exc.value)
    with pytest.raises(StudyError, match="model parameters"):
        run_study(out, n=N, seed=SEED, chunk_size=CHUNK, progress=False,
                  params=ModelParams().replace(contacts={"friction": 0.8}))
    with pytest.raises(StudyError, match="crash pulse"):
        run_study(out, n=N, seed=SEED, chunk_size=CHUNK, progress=False,
                  pulse=half_sine_pulse(duration=0.09))
    assert isinstance(StudyError("x"), ValueError)
    # the same arguments on other model or simulator code: its chunks are not mixed in
    with monkeypatch.context() as mp:
        mp.setattr("brake_env.simulator.seated.code_digest", lambda: "edited")
        with pytest.raises(StudyError, match=r"model and simulator source \(code digest\): "
                                             r"'[0-9a-f]{12}' in the directory, 'edited'"):
            run_study(out, n=N, seed=SEED, chunk_size=CHUNK, progress=False)

    capsys.readouterr()
    assert main(["study", "--n", "150", "--seed", str(SEED), "--chunk-size", str(CHUNK),
                 "--no-progress", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("brake-env: error: ") and "n (number of stimulation sets)" in err
    assert "Traceback" not in err
    assert _bytes(out / "trials.parquet") == stamp  # nothing was touched


def test_a_study_that_produced_nothing_restarts_with_other_arguments(tmp_path):
    """A manifest without chunks (the run failed or was stopped before its first chunk) is no
    study to keep: other arguments start afresh in the directory."""
    out = tmp_path / "s"
    first = run_study(out, n=N, seed=SEED, chunk_size=CHUNK, progress=False, max_chunks=0)
    assert not first.complete and first.chunks_done == 0
    again = run_study(out, n=CHUNK, seed=SEED + 1, chunk_size=CHUNK, progress=False)
    assert again.complete and again.n == CHUNK


def test_bad_study_arguments(tmp_path, capsys):
    for argv in (["--n", "0"], ["--n", "x"], ["--seed", "-1"], ["--chunk-size", "0"],
                 ["--workers", "0"], ["--n", "99999999999999"]):
        assert main(["study", *argv, "--out", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err
        assert "brake-env: error:" in err and "internal error" not in err, err
    assert main(["study", "--n", "10"]) == 2  # --out is required
    assert main(["study", "--n", "10", "--out", ""]) == 2  # not the current directory
    assert "empty path" in capsys.readouterr().err
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(StudyError, match="not a directory"):
        run_study(f, n=10, progress=False)
    (tmp_path / "alien" / "chunks").mkdir(parents=True)
    with pytest.raises(StudyError, match="no manifest.json"):
        run_study(tmp_path / "alien", n=10, progress=False)
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / "manifest.json").write_text("{not json")
    with pytest.raises(StudyError, match="damaged"):
        run_study(damaged, n=10, progress=False)
    assert not (tmp_path / "bad").exists()


def test_scheduler_without_dask(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(StudyError, match=r"dask\.distributed.*pip install"):
        run_study(tmp_path / "d", n=10, chunk_size=5, scheduler="tcp://127.0.0.1:1",
                  progress=False)


def test_dask_local_cluster_equals_local_run(reference, tmp_path):
    """The same bytes on a two-process Dask cluster; each chunk records its worker's machine,
    which the second half of the study pretends is another one."""
    distributed = pytest.importorskip("distributed")
    out, _ = reference
    d = tmp_path / "dask"
    other = _other_machine()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, host="127.0.0.1") as cluster:
        # Half through the address (as the CLI does), the rest through a Client object.
        part = run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False, max_chunks=2,
                         scheduler=cluster.scheduler_address)
        assert not part.complete and part.chunks_done == 2 and not part.mixed_machines
        with distributed.Client(cluster) as client:
            # The workers' processes report another machine from now on; the client does not.
            client.run(exec, "import agents.baseline as b\n"
                             f"b.machine_record = lambda: {other!r}", {})
            with pytest.warns(MixedMachinesWarning, match="Other CPU 9000"):
                summary = run_study(d, n=N, seed=SEED, chunk_size=CHUNK, progress=False,
                                    scheduler=client)
    assert summary.complete and summary.mode == "dask" and summary.chunks_computed == 3
    assert _bytes(d / "trials.parquet") == _bytes(out / "trials.parquet")
    study = json.loads((d / "study.json").read_text())
    assert [(m["record"], m["chunks"]) for m in study["machines"]] == [
        (machine_record(), [[0, 1]]), (other, [[2, 4]])]
    assert study["mixed_machines"] is True
    assert {r["machine_key"] for r in json.loads((d / "runs.json").read_text())} == {
        platform_key(machine_record())}
    assert study["timing"]["mode"] == "dask" and study["timing"]["slots"] == 2
    assert "distributed" in study["versions"]
    assert 0 < study["timing"]["simulation_fraction"] <= 1.0


def test_scheduler_unreachable(monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(baseline, "DASK_CONNECT_TIMEOUT", "1s")
    with pytest.raises(StudyError, match="cannot connect to the Dask scheduler"):
        baseline._run_dask("tcp://127.0.0.1:1", [0], draw_stimulations(5, 0), 5, 5,
                           ModelParams(), half_sine_pulse(), "x", None, None, None, {})


def test_scheduler_address_with_an_unknown_scheme_is_refused_at_once():
    pytest.importorskip("distributed")
    with pytest.raises(StudyError, match=r"bad Dask scheduler address 'foo://bar': unknown "
                                         r"address scheme 'foo'"):
        baseline._run_dask("foo://bar", [0], draw_stimulations(5, 0), 5, 5, ModelParams(),
                           half_sine_pulse(), "x", None, None, None, {})
