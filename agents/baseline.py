"""Random-activation baseline study (SPEC section 8): the publication's own method at full scale.

N stimulation sets are drawn once from ``numpy.random.default_rng(seed)`` as one (N, 6) matrix,
uniform on [0, 1), so chunking, resuming or the number of workers can never change them.  Every
set gets the braking trial; the accepted ones (SPEC section 7) also get the crash.  The sets are
simulated in chunks of ``chunk_size`` rows; each finished chunk is written atomically to
``DIR/chunks/chunk-NNNNN.parquet``, so a study killed at any point continues where it stopped when
it is run again with the same arguments, and ends with exactly the same ``DIR/trials.parquet`` as
an uninterrupted run::

    from agents.baseline import run_study
    summary = run_study("study", n=10_000, seed=0)     # both cores, progress bar on stderr
    summary.counts["accepted"], summary.trials_per_second

Layout of ``DIR``:

``manifest.json``
    The arguments that define the study (n, seed, chunk size, parameter record and hash, pulse and
    its key, brake_env version) and their fingerprint.  A second run on the same directory with
    different arguments is refused (:class:`StudyError`, naming the differences).
``chunks/chunk-NNNNN.parquet``
    One per finished chunk, stamped with the study fingerprint and chunk index; a chunk that is
    unreadable, truncated, fails its page checksums or does not match the study is recomputed.
    Beside the stamp, the schema metadata holds the :func:`brake_env.machine.machine_record` of
    the machine that computed the chunk (a Dask worker's own): a chunk computed elsewhere still
    belongs to the study, but its rows agree with this machine's only within the cross-machine
    tolerance.  A chunk written before this record existed counts as machine "unknown".
``runs.json``
    One entry per run (wall time up to its last finished chunk, chunks and trials simulated, time
    inside :func:`brake_env.simulate_trials`, the client's platform key), updated after every
    chunk.
``trials.parquet``
    The complete table, one row per set in order: index and ``trial`` column 0..N-1, then the
    columns of :func:`brake_env.simulator.protocol.result_columns`.  Written with fixed pyarrow
    settings and no timestamps: the same arguments give the same bytes.
``study.json``
    Parameter record and hash, pulse, seed, counts, versions and timing (this run and in total),
    and ``machines``: every distinct machine record (None for "unknown") with its platform key
    and the chunks and trials computed there; ``mixed_machines`` is True unless every chunk is
    known to come from one machine and software stack.  A mixed study warns
    (:class:`MixedMachinesWarning`): its rows agree only within the cross-machine tolerance of
    docs/reproducibility.md, not bitwise, with those of a study computed on one machine.

With ``scheduler`` (a dask.distributed scheduler address or ``Client``) the same chunks are
simulated as tasks on a Dask cluster; the client writes them as they complete.  The results are
bitwise identical to a local run on the workers' machine and software stack (SPEC section 9).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import math
import os
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from agents.run_dirs import exclusive_lock, stored_run
from brake_env.machine import machine_record, platform_key
from brake_env.model.pulse import CrashPulse, half_sine_pulse
from brake_env.params import MUSCLE_NAMES, ModelParams
from brake_env.simulator.protocol import REJECTION_REASONS, STIMULATION_COLUMNS, result_columns
from brake_env.simulator.trial import pulse_key, simulate_trials

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "STUDY_FORMAT",
    "UNKNOWN_MACHINE",
    "MixedMachinesWarning",
    "StudyError",
    "StudySummary",
    "draw_stimulations",
    "machine_label",
    "read_trials",
    "run_study",
    "study_columns",
]

STUDY_FORMAT = "brake-env-study/1"
"""Version of the directory layout; part of the study fingerprint."""

DEFAULT_CHUNK_SIZE = 200
"""Trials per chunk: about 3 s of work on two cores, 50 chunks for the full study."""

MANIFEST = "manifest.json"
RUNS = "runs.json"
TRIALS = "trials.parquet"
STUDY = "study.json"
CHUNK_DIR = "chunks"
_CHUNK_META_KEY = b"brake_env.study_chunk"
# Not in the stamp: the stamp decides whether a chunk belongs to the study, and a chunk computed
# on another machine does.
_CHUNK_MACHINE_KEY = b"brake_env.study_chunk_machine"

UNKNOWN_MACHINE = "unknown"
"""Platform key of chunks without a machine record (written before chunks recorded one)."""

# Fixed writer settings: together with a fixed library version they make the bytes of a table a
# function of its contents alone (pyarrow writes no timestamp).
_PARQUET_OPTIONS: dict[str, Any] = {
    "version": "2.6",
    "compression": "zstd",
    "compression_level": 3,
    "use_dictionary": True,
    "write_statistics": True,
    "data_page_version": "1.0",
    "row_group_size": 1 << 20,
    "write_page_checksum": True,
}

DASK_CONNECT_TIMEOUT = "20s"
"""How long to wait for a Dask scheduler before giving up."""

STIMULATION_GENERATOR = "numpy.random.default_rng(seed).uniform(0.0, 1.0, size=(n, 6))"


class StudyError(ValueError):
    """Bad study arguments or a study directory that cannot be used (e.g. other arguments)."""


class MixedMachinesWarning(UserWarning):
    """A study's chunks come from more than one machine or software stack (or from an unknown
    one): its rows agree only within the cross-machine tolerance, not bitwise."""


def draw_stimulations(n: int, seed: int) -> np.ndarray:
    """The study's (n, 6) stimulation matrix, glutei ... soleus, uniform on [0, 1).

    Drawn in one call, so row i depends on (seed, i) only: the first rows of a larger study are
    those of a smaller one with the same seed.
    """
    return np.random.default_rng(seed).uniform(0.0, 1.0, size=(n, len(MUSCLE_NAMES)))


def study_columns() -> list[str]:
    """Columns of ``trials.parquet``: ``trial`` then :func:`result_columns`."""
    return ["trial", *result_columns()]


def read_trials(study_dir: str | os.PathLike[str]) -> pd.DataFrame:
    """``DIR/trials.parquet`` as a DataFrame (index = trial id).

    When the directory holds the study's ``study.json``, the table must be the one it records
    (its sha256): a table edited, damaged or copied in from another study is refused, not read
    under this study's parameters and counts."""
    path = Path(study_dir) / TRIALS
    rebuild = ("the command that made the study, run again with the same brake-env version, "
               "rebuilds it from its chunks (or run the study afresh in a new directory)")
    if not path.is_file():
        raise StudyError(f"{study_dir} has no {TRIALS}: run 'brake-env study' to make it (an "
                         "interrupted study is completed by running it again)")
    record_path = Path(study_dir) / STUDY
    if record_path.is_file():
        try:
            expected = json.loads(record_path.read_text(encoding="utf-8"))["files"][
                "trials_sha256"]
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
            raise StudyError(f"{record_path} is not a readable study record ({exc}); "
                             f"{rebuild}") from None
        actual = _sha256(path)
        if actual != expected:
            raise StudyError(f"{path} is not the table that {record_path} records (sha256 "
                             f"{actual[:12]}... instead of {str(expected)[:12]}...): it was "
                             f"changed or copied from another study; {rebuild}")
    try:
        return pd.read_parquet(path)
    except (OSError, pa.ArrowException) as exc:
        raise StudyError(f"{path} is not a readable Parquet table ({exc}); {rebuild}") from None


@dataclass
class StudySummary:
    """What :func:`run_study` did.  For a complete study the same numbers are in ``study.json``.

    ``complete`` is False when the run stopped early (``max_chunks``); ``trials_path`` and
    ``study_path`` are then None and ``counts`` covers the finished chunks only.
    Times are in s; ``wall_time_s``, ``simulation_time_s``, ``simulation_fraction`` and
    ``trials_per_second`` describe this run, the ``total_*`` fields every run of the study.
    ``mixed_machines`` is True unless every finished chunk is known to come from one machine and
    software stack (:func:`brake_env.machine.platform_key`).
    """

    out_dir: Path
    complete: bool
    n: int
    seed: int
    chunk_size: int
    n_chunks: int
    chunks_done: int
    chunks_computed: int
    chunks_reused: int
    chunks_recomputed: int
    trials_simulated: int
    counts: dict[str, int]
    wall_time_s: float
    simulation_time_s: float
    simulation_fraction: float | None
    trials_per_second: float | None
    total_wall_time_s: float
    total_simulation_time_s: float
    total_trials_per_second: float | None
    params_hash: str
    pulse_key: str
    mode: str
    trials_path: Path | None = None
    study_path: Path | None = None
    trials_sha256: str | None = None
    mixed_machines: bool = False
    record: dict[str, Any] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        for key in ("out_dir", "trials_path", "study_path"):
            out[key] = None if out[key] is None else str(out[key])
        return out


# ---------------------------------------------------------------------------------------------
# small helpers
# ---------------------------------------------------------------------------------------------


def _now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _json_text(obj: Any) -> str:
    return json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n"


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _atomic_write_json(path: Path, obj: Any) -> None:
    _atomic_write_bytes(path, _json_text(obj).encode("utf-8"))


def _table_bytes(table: pa.Table) -> bytes:
    sink = io.BytesIO()
    pq.write_table(table, sink, **_PARQUET_OPTIONS)
    return sink.getvalue()


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _pulse_record(pulse: CrashPulse) -> dict[str, Any]:
    return {
        "key": pulse_key(pulse),
        "name": pulse.name,
        "delta_v_km_h": pulse.delta_v * 3.6,
        "duration_s": pulse.duration,
        "peak_deceleration_g": pulse.peak_deceleration_g,
        "source": dict(pulse.source),
    }


# ---------------------------------------------------------------------------------------------
# manifest: the arguments that define a study
# ---------------------------------------------------------------------------------------------


def _identity(n: int, seed: int, chunk_size: int, params: ModelParams,
              pulse: CrashPulse) -> dict[str, Any]:
    import brake_env
    from brake_env.simulator.seated import code_digest

    return {
        "format": STUDY_FORMAT,
        "n": n,
        "seed": seed,
        "chunk_size": chunk_size,
        "params_hash": params.hash,
        "pulse_key": pulse_key(pulse),
        "brake_env_version": brake_env.__version__,
        # chunks simulated by other physics code must not be combined with these
        "code_digest": code_digest(),
    }


def _fingerprint(identity: dict[str, Any]) -> str:
    canonical = json.dumps(identity, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()[:16]


_IDENTITY_LABELS = {
    "format": "study directory format",
    "n": "n (number of stimulation sets)",
    "seed": "seed",
    "chunk_size": "chunk size",
    "params_hash": "model parameters (params hash)",
    "pulse_key": "crash pulse (pulse key)",
    "brake_env_version": "brake_env version",
    "code_digest": "model and simulator source (code digest)",
}


def _check_manifest(out_dir: Path, identity: dict[str, Any]) -> dict[str, Any] | None:
    """The stored manifest if it matches ``identity``; None for a new directory."""
    return stored_run(out_dir, MANIFEST, identity, _IDENTITY_LABELS, (CHUNK_DIR, TRIALS, STUDY),
                      "a study", StudyError)


# ---------------------------------------------------------------------------------------------
# chunks
# ---------------------------------------------------------------------------------------------


def _chunk_path(out_dir: Path, k: int) -> Path:
    return out_dir / CHUNK_DIR / f"chunk-{k:05d}.parquet"


def _chunk_bounds(k: int, n: int, chunk_size: int) -> tuple[int, int]:
    return k * chunk_size, min(n, (k + 1) * chunk_size)


def _chunk_frame(frame: pd.DataFrame, start: int) -> pd.DataFrame:
    frame = frame.reset_index(drop=True)
    frame.insert(0, "trial", np.arange(start, start + len(frame), dtype=np.int64))
    return frame[study_columns()]


def _write_chunk(path: Path, frame: pd.DataFrame, fingerprint: str, k: int, start: int,
                 stop: int, machine: dict[str, Any]) -> None:
    """Write chunk k (rows start..stop-1) with its stamp and the record of the machine that
    computed it."""
    table = pa.Table.from_pandas(frame, preserve_index=False)
    stamp = json.dumps({"fingerprint": fingerprint, "chunk": k, "start": start, "stop": stop})
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           _CHUNK_META_KEY: stamp.encode(),
                                           _CHUNK_MACHINE_KEY: json.dumps(machine).encode()})
    _atomic_write_bytes(path, _table_bytes(table))


def _chunk_machine(metadata: dict[bytes, bytes]) -> dict[str, Any] | None:
    """The machine record of a chunk's schema metadata; None (machine unknown) when the chunk
    has none or an unreadable one: the rows are still the study's, only their origin is lost."""
    try:
        machine = json.loads(metadata[_CHUNK_MACHINE_KEY])
    except (KeyError, ValueError):
        return None
    return machine if isinstance(machine, dict) else None


def _read_chunk(path: Path, fingerprint: str, k: int, start: int, stop: int,
                stimulations: np.ndarray) -> tuple[pd.DataFrame, dict[str, Any] | None] | None:
    """The chunk's rows and machine record (None if unknown) if the file is a complete, intact
    chunk k of this study, else None."""
    try:
        table = pq.read_table(path, page_checksum_verification=True)
        metadata = table.schema.metadata or {}
        stamp = json.loads(metadata[_CHUNK_META_KEY])
        frame = table.to_pandas()
    except Exception:  # noqa: BLE001 - any failure to read means: recompute it
        return None
    if stamp != {"fingerprint": fingerprint, "chunk": k, "start": start, "stop": stop}:
        return None
    if list(frame.columns) != study_columns() or len(frame) != stop - start:
        return None
    if not np.array_equal(frame["trial"].to_numpy(), np.arange(start, stop)):
        return None
    u = frame[list(STIMULATION_COLUMNS)].to_numpy(dtype=np.float64)
    if not np.array_equal(u, stimulations[start:stop]):
        return None
    return frame, _chunk_machine(metadata)


def _simulate_chunk_task(stimulations: np.ndarray, params_json: str, params_hash: str,
                         pulse_dict: dict[str, Any], key: str,
                         workers: int) -> tuple[pd.DataFrame, float, dict[str, Any]]:
    """Dask task: simulate one chunk on a worker; returns the frame, the seconds it took and the
    worker's machine record (the client's machine is not the one that computed it)."""
    params = ModelParams.from_json(params_json)
    pulse = CrashPulse.from_dict(pulse_dict)
    if params.hash != params_hash or pulse_key(pulse) != key:
        raise RuntimeError("the worker rebuilt different parameters or pulse (params hash "
                           f"{params.hash} vs {params_hash}, pulse key {pulse_key(pulse)} vs "
                           f"{key}): mismatched brake_env versions on the cluster?")
    t0 = time.perf_counter()
    frame = simulate_trials(stimulations, params, pulse, workers=workers, crash="accepted")
    return frame, time.perf_counter() - t0, machine_record()


# ---------------------------------------------------------------------------------------------
# counts and the final table
# ---------------------------------------------------------------------------------------------


def count_trials(frame: pd.DataFrame) -> dict[str, int]:
    """Counts of a trial table: total, accepted, rejected (any and per criterion), crashed,
    unstable (braking / crash)."""
    status = frame["status"].astype(str)
    counts = {
        "total": len(frame),
        "accepted": int(frame["accepted"].sum()),
        "rejected": int((~frame["accepted"].astype(bool)).sum()),
    }
    for reason in REJECTION_REASONS:
        counts[f"rejected_{reason}"] = int(frame[f"rejected_{reason}"].sum())
    counts["crashed"] = int(frame["crashed"].sum())
    counts["unstable"] = int(frame["unstable"].sum())
    counts["unstable_braking"] = int(status.str.startswith("braking").sum())
    counts["unstable_crash"] = int(status.str.startswith("crash").sum())
    return counts


def _assemble(out_dir: Path, n_chunks: int) -> Path:
    """Concatenate the chunk files in order into trials.parquet (deterministic bytes: the
    chunks' schema metadata, stamps and machine records, stays behind in the chunks)."""
    frames = [pq.read_table(_chunk_path(out_dir, k)).to_pandas() for k in range(n_chunks)]
    frame = pd.concat(frames, ignore_index=True)
    frame.index = pd.RangeIndex(len(frame))
    table = pa.Table.from_pandas(frame, preserve_index=None)
    path = out_dir / TRIALS
    _atomic_write_bytes(path, _table_bytes(table))
    return path


# ---------------------------------------------------------------------------------------------
# the machines that computed the chunks
# ---------------------------------------------------------------------------------------------


def _index_ranges(indices: list[int]) -> list[list[int]]:
    """Sorted indices as inclusive [first, last] runs: [0, 1, 2, 4] -> [[0, 2], [4, 4]]."""
    ranges: list[list[int]] = []
    for k in sorted(indices):
        if ranges and k == ranges[-1][1] + 1:
            ranges[-1][1] = k
        else:
            ranges.append([k, k])
    return ranges


def _machines(computed_on: dict[int, dict[str, Any] | None], n: int,
              chunk_size: int) -> list[dict[str, Any]]:
    """``study.json``'s ``machines``: one entry per distinct machine record (None: unknown),
    in the order of their first chunk, with its platform key, chunk index ranges and counts.

    Records are told apart whole, so a kernel update between runs shows as a second entry with
    the same platform key (and does not make the study mixed)."""
    groups: dict[str, dict[str, Any]] = {}
    indices: dict[str, list[int]] = {}
    for k in sorted(computed_on):
        record = computed_on[k]
        canonical = json.dumps(record, sort_keys=True)
        if canonical not in groups:
            key = UNKNOWN_MACHINE if record is None else platform_key(record)
            groups[canonical] = {"platform_key": key, "record": record, "chunks": [],
                                 "n_chunks": 0, "n_trials": 0}
            indices[canonical] = []
        start, stop = _chunk_bounds(k, n, chunk_size)
        groups[canonical]["n_chunks"] += 1
        groups[canonical]["n_trials"] += stop - start
        indices[canonical].append(k)
    for canonical, entry in groups.items():
        entry["chunks"] = _index_ranges(indices[canonical])
    return list(groups.values())


def _is_mixed(machines: list[dict[str, Any]]) -> bool:
    """Whether the chunks are not all known to come from one machine and software stack (one
    platform key, none unknown): only then do its rows agree bitwise with a one-machine run."""
    keys = {m["platform_key"] for m in machines}
    return len(keys) > 1 or UNKNOWN_MACHINE in keys


def machine_label(entry: dict[str, Any]) -> str:
    """One entry of ``study.json``'s ``machines`` in words: platform key, CPU model, ISA level,
    C library, the numba version and target CPU, the numpy version, and the chunks computed
    there."""
    record = entry["record"]
    count = entry["n_chunks"]
    chunks = f"{count} chunk{'' if count == 1 else 's'} ({entry['n_trials']} trials)"
    if record is None:
        return f"{UNKNOWN_MACHINE} (not recorded in the chunk files) for {chunks}"
    v = record.get("versions", {})
    return (f"{entry['platform_key']} ({record.get('cpu_model')}, {record.get('isa_level')}, "
            f"{record.get('libc') or record.get('os')}, numba {v.get('numba')} for "
            f"{record.get('numba_cpu')}, numpy {v.get('numpy')}) for {chunks}")


def _mixed_message(machines: list[dict[str, Any]]) -> str:
    return ("the study's chunks do not all come from one known machine and software stack: "
            + "; ".join(machine_label(m) for m in machines)
            + ". Rows computed on different machines agree only within the cross-machine "
              "tolerance documented in docs/reproducibility.md, not bitwise; run the study on "
              "one machine (in a new directory) for bitwise reproducible rows")


# ---------------------------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------------------------


def _read_runs(path: Path) -> list[Any]:
    """The run history of ``runs.json`` (empty if there is none).  A damaged history (timing
    only: the results live in the chunks) is kept beside it as ``runs.json.damaged`` with a
    warning, not overwritten, and a new history starts."""
    if not path.exists():
        return []
    try:
        runs = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(runs, list):
            return runs
        problem = f"not a list but {type(runs).__name__}"
    except (OSError, ValueError) as exc:
        problem = str(exc)
    aside = path.with_name(path.name + ".damaged")
    os.replace(path, aside)
    warnings.warn(f"{path} was damaged ({problem}); kept as {aside.name}, and the run history "
                  "starts again (the results are in the chunks and are unaffected)", stacklevel=3)
    return []


MAX_STUDY_SETS = 10_000_000
"""Most stimulation sets of one study: they are drawn in one call (480 MB at this size), and at
about 270 trials/s on two cores such a study already takes ten hours."""


def _validate_int(name: str, value: Any, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise StudyError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise StudyError(f"{name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise StudyError(f"{name} must be at most {maximum:,}, got {value:,}")
    return int(value)


def run_study(out_dir: str | os.PathLike[str], n: int = 10_000, seed: int = 0,
              params: ModelParams | None = None, pulse: CrashPulse | None = None,
              chunk_size: int = DEFAULT_CHUNK_SIZE, workers: int | None = None,
              scheduler: Any = None, progress: bool = True,
              max_chunks: int | None = None,
              on_chunk: Callable[[int], None] | None = None) -> StudySummary:
    """Run (or resume) the random-activation study in ``out_dir``.

    Parameters
    ----------
    out_dir : study directory (created if needed).  If it already holds a study, the arguments
        must be the same: the finished chunks are kept and only the missing ones simulated.
    n : number of stimulation sets.
    seed : seed of :func:`draw_stimulations`.
    params, pulse : model parameters and crash pulse (defaults: SPEC.md, the half-sine).
    chunk_size : trials per chunk (the unit of work, of resumption and of Dask tasks).
    workers : threads of :func:`brake_env.simulate_trials` (default: all cores locally, 1 per
        Dask task).  Not part of the study's identity: results do not depend on it.
    scheduler : a dask.distributed scheduler address (``"tcp://host:8786"``) or ``Client``;
        None runs locally.
    progress : show a tqdm progress bar on stderr.
    max_chunks : stop after simulating this many chunks (for tests and time-boxed runs); the
        study is then incomplete (``complete`` False) and is finished by running it again.
    on_chunk : called with the chunk index after each chunk file is written.

    Returns
    -------
    StudySummary

    Raises
    ------
    StudyError (a ValueError)
        Bad arguments, a directory holding a study with other arguments (the message names them),
        a damaged manifest, or another run using the directory.
    """
    t_start = time.perf_counter()
    if not str(out_dir).strip():
        raise StudyError("the study directory must be named, got an empty path")
    n = _validate_int("n", n, 1, MAX_STUDY_SETS)
    seed = _validate_int("seed", seed, 0)
    chunk_size = _validate_int("chunk_size", chunk_size, 1)
    if workers is not None:
        workers = _validate_int("workers", workers, 1)
    if max_chunks is not None:
        max_chunks = _validate_int("max_chunks", max_chunks, 0)
    params = ModelParams() if params is None else params
    pulse = half_sine_pulse() if pulse is None else pulse
    if not isinstance(params, ModelParams):
        raise StudyError(f"params must be a ModelParams, got {type(params).__name__}")
    if not isinstance(pulse, CrashPulse):
        raise StudyError(f"pulse must be a CrashPulse, got {type(pulse).__name__}")

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise StudyError(f"{out} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    identity = _identity(n, seed, chunk_size, params, pulse)
    fingerprint = _fingerprint(identity)
    n_chunks = math.ceil(n / chunk_size)

    with exclusive_lock(out, "brake-env study", StudyError):
        manifest = _check_manifest(out, identity)
        if manifest is None:
            manifest = {
                "arguments": identity,
                "fingerprint": fingerprint,
                "n_chunks": n_chunks,
                "stimulation": {"generator": STIMULATION_GENERATOR,
                                "columns": list(STIMULATION_COLUMNS)},
                "crash": "accepted",
                "created_utc": _now(),
                "params": params.to_dict(),
                "pulse": {**_pulse_record(pulse), "samples": pulse.to_dict()},
            }
            _atomic_write_json(out / MANIFEST, manifest)
        (out / CHUNK_DIR).mkdir(exist_ok=True)
        for stale in (out / CHUNK_DIR).glob(".chunk-*.tmp-*"):
            stale.unlink(missing_ok=True)
        return _run(out, identity, fingerprint, n_chunks, params, pulse, workers, scheduler,
                    progress, max_chunks, on_chunk, t_start)


def _run(out: Path, identity: dict[str, Any], fingerprint: str, n_chunks: int,
         params: ModelParams, pulse: CrashPulse, workers: int | None, scheduler: Any,
         progress: bool, max_chunks: int | None, on_chunk: Callable[[int], None] | None,
         t_start: float) -> StudySummary:
    n, seed, chunk_size = identity["n"], identity["seed"], identity["chunk_size"]
    stimulations = draw_stimulations(n, seed)
    mode = "local" if scheduler is None else "dask"
    here = machine_record()

    # Which chunks are already done (intact and belonging to this study), and where were they
    # computed (None: unknown)?
    done: dict[int, pd.DataFrame] = {}
    computed_on: dict[int, dict[str, Any] | None] = {}
    recomputed = 0
    for k in range(n_chunks):
        path = _chunk_path(out, k)
        if path.exists():
            found = _read_chunk(path, fingerprint, k, *_chunk_bounds(k, n, chunk_size),
                                stimulations)
            if found is None:
                recomputed += 1
                path.unlink()
            else:
                done[k], computed_on[k] = found
    todo = [k for k in range(n_chunks) if k not in done]
    reused = len(done)
    if todo:
        # An incomplete directory must never look complete.
        for name in (TRIALS, STUDY):
            (out / name).unlink(missing_ok=True)
    if max_chunks is not None:
        todo = todo[:max_chunks]

    runs_path = out / RUNS
    runs = _read_runs(runs_path)
    run_entry: dict[str, Any] = {
        "started_utc": _now(), "mode": mode, "workers": workers, "wall_time_s": 0.0,
        "simulation_time_s": 0.0, "chunks_computed": 0, "trials_simulated": 0,
        "chunks_reused": reused, "chunks_recomputed": recomputed, "finished": False,
        "machine_key": platform_key(here),
    }
    runs.append(run_entry)

    def record(k: int, frame: pd.DataFrame, sim_seconds: float,
               machine: dict[str, Any]) -> None:
        start, stop = _chunk_bounds(k, n, chunk_size)
        chunk = _chunk_frame(frame, start)
        _write_chunk(_chunk_path(out, k), chunk, fingerprint, k, start, stop, machine)
        done[k] = chunk
        computed_on[k] = machine
        run_entry["simulation_time_s"] += sim_seconds
        run_entry["chunks_computed"] += 1
        run_entry["trials_simulated"] += stop - start
        run_entry["wall_time_s"] = time.perf_counter() - t_start
        _atomic_write_json(runs_path, runs)
        if on_chunk is not None:
            on_chunk(k)

    from tqdm.auto import tqdm

    done_trials = sum(len(f) for f in done.values())
    with tqdm(total=n, initial=done_trials, unit="trial", desc="study", file=sys.stderr,
              disable=not progress, dynamic_ncols=True, smoothing=0.1) as bar:
        if todo and scheduler is None:
            for k in todo:
                start, stop = _chunk_bounds(k, n, chunk_size)
                t0 = time.perf_counter()
                frame = simulate_trials(stimulations[start:stop], params, pulse, workers=workers,
                                        crash="accepted")
                record(k, frame, time.perf_counter() - t0, here)
                bar.update(stop - start)
        elif todo:
            _run_dask(scheduler, todo, stimulations, n, chunk_size, params, pulse, fingerprint,
                      workers, record, bar, run_entry)

    complete = len(done) == n_chunks
    machines = _machines(computed_on, n, chunk_size)
    mixed = _is_mixed(machines)
    if complete and mixed:
        warnings.warn(_mixed_message(machines), MixedMachinesWarning, stacklevel=3)
    run_entry["finished"] = complete
    trials_path = study_path = None
    sha = None
    record_json: dict[str, Any] = {}
    if complete:
        trials_path = _assemble(out, n_chunks)
        sha = _sha256(trials_path)
    wall = time.perf_counter() - t_start
    run_entry["wall_time_s"] = wall
    _atomic_write_json(runs_path, runs)

    frames = [done[k] for k in sorted(done)]
    counts = count_trials(pd.concat(frames, ignore_index=True)) if frames else \
        count_trials(pd.DataFrame(columns=study_columns()))
    sim = run_entry["simulation_time_s"]
    total_wall = sum(float(r.get("wall_time_s", 0.0)) for r in runs)
    total_sim = sum(float(r.get("simulation_time_s", 0.0)) for r in runs)
    simulated = run_entry["trials_simulated"]
    slots = run_entry.get("slots", 1)
    summary = StudySummary(
        out_dir=out, complete=complete, n=n, seed=seed, chunk_size=chunk_size,
        n_chunks=n_chunks, chunks_done=len(done), chunks_computed=run_entry["chunks_computed"],
        chunks_reused=reused, chunks_recomputed=recomputed, trials_simulated=simulated,
        counts=counts, wall_time_s=wall, simulation_time_s=sim,
        simulation_fraction=(sim / (wall * slots)) if simulated else None,
        trials_per_second=(simulated / wall) if simulated else None,
        total_wall_time_s=total_wall, total_simulation_time_s=total_sim,
        total_trials_per_second=(counts["total"] / total_wall) if complete and total_wall > 0
        else None,
        params_hash=params.hash, pulse_key=pulse_key(pulse), mode=mode,
        trials_path=trials_path, trials_sha256=sha, mixed_machines=mixed,
    )
    if complete:
        record_json = _study_record(summary, identity, fingerprint, params, pulse, runs,
                                    run_entry, machines)
        study_path = out / STUDY
        _atomic_write_json(study_path, record_json)
        summary.study_path = study_path
        summary.record = record_json
    return summary


def _study_record(s: StudySummary, identity: dict[str, Any], fingerprint: str,
                  params: ModelParams, pulse: CrashPulse, runs: list[dict[str, Any]],
                  run_entry: dict[str, Any], machines: list[dict[str, Any]]) -> dict[str, Any]:
    versions = machine_record()["versions"]
    if s.mode == "dask":
        import dask
        import distributed

        versions["dask"] = dask.__version__
        versions["distributed"] = distributed.__version__
    return {
        "format": STUDY_FORMAT,
        "fingerprint": fingerprint,
        "n": s.n,
        "seed": s.seed,
        "chunk_size": s.chunk_size,
        "n_chunks": s.n_chunks,
        "stimulation": {"generator": STIMULATION_GENERATOR,
                        "columns": list(STIMULATION_COLUMNS)},
        "crash": "accepted",
        "acceptance": {
            "max_pedal_force_N": params.protocol.max_pedal_force,
            "max_heel_distance_m": params.protocol.max_heel_distance,
            "max_hat_com_height_m": params.protocol.max_hat_com_height,
        },
        "counts": s.counts,
        "files": {"trials": TRIALS, "trials_sha256": s.trials_sha256,
                  "columns": study_columns()},
        "timing": {
            "mode": s.mode,
            "workers": run_entry.get("workers"),
            "slots": run_entry.get("slots", 1),
            "wall_time_s": s.wall_time_s,
            "simulation_time_s": s.simulation_time_s,
            "simulation_fraction": s.simulation_fraction,
            "trials_simulated": s.trials_simulated,
            "trials_per_second": s.trials_per_second,
            "chunks_computed": s.chunks_computed,
            "chunks_reused": s.chunks_reused,
            "chunks_recomputed": s.chunks_recomputed,
            "runs": len(runs),
            "total_wall_time_s": s.total_wall_time_s,
            "total_simulation_time_s": s.total_simulation_time_s,
            "total_trials_per_second": s.total_trials_per_second,
            "note": "wall_time_s, simulation_* and trials_per_second describe this run; total_* "
                    "add every run of this directory (runs.json), each up to its last finished "
                    "chunk. simulation_fraction = time inside simulate_trials / wall time (with "
                    "Dask: summed task time / (wall time x worker threads)).",
        },
        "versions": versions,
        "machines": machines,
        "mixed_machines": s.mixed_machines,
        "params_hash": s.params_hash,
        "pulse": _pulse_record(pulse),
        "params": params.to_dict(),
        "pulse_samples": pulse.to_dict(),
    }


def _run_dask(scheduler: Any, todo: list[int], stimulations: np.ndarray, n: int,
              chunk_size: int, params: ModelParams, pulse: CrashPulse, fingerprint: str,
              workers: int | None,
              record: Callable[[int, pd.DataFrame, float, dict[str, Any]], None],
              bar: Any, run_entry: dict[str, Any]) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise StudyError("--scheduler needs dask.distributed, which is not installed: "
                         "pip install 'brake-env[dask]'") from None
    own_client = not isinstance(scheduler, Client)
    if own_client:
        from distributed.comm import parse_address
        from distributed.comm.registry import get_backend

        if isinstance(scheduler, str):
            try:
                # A bad address is refused here: a Client that fails on it hangs in its
                # destructor.  (Cluster objects are passed to the Client as they are.)
                get_backend(parse_address(scheduler)[0])
            except ValueError as exc:
                raise StudyError(f"bad Dask scheduler address {scheduler!r}: {exc}") from None
        try:
            client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise StudyError(f"cannot connect to the Dask scheduler {scheduler!r}: "
                             f"{exc}") from None
    else:
        client = scheduler
    try:
        threads = client.nthreads()
        run_entry["slots"] = max(1, sum(threads.values())) if threads else 1
        task_workers = workers or 1
        params_json = params.to_json()
        pulse_dict = pulse.to_dict()
        [params_f, pulse_f] = client.scatter([params_json, pulse_dict], broadcast=True)
        futures = {}
        for k in todo:
            start, stop = _chunk_bounds(k, n, chunk_size)
            fut = client.submit(_simulate_chunk_task, stimulations[start:stop], params_f,
                                params.hash, pulse_f, pulse_key(pulse), task_workers,
                                key=f"brake-env-study-{fingerprint}-chunk-{k:05d}", pure=False)
            futures[fut.key] = (k, fut)
        with client.as_current():
            for fut in as_completed([f for _, f in futures.values()]):
                k, _ = futures[fut.key]
                frame, seconds, machine = fut.result()
                record(k, frame, seconds, machine)
                start, stop = _chunk_bounds(k, n, chunk_size)
                bar.update(stop - start)
                fut.release()
    finally:
        if own_client:
            client.close()
