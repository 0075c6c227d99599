"""Output directories that a rerun resumes (the baseline study, training runs): the one rule for
recognising a directory's run and refusing other arguments with a message that names them."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

LOCK = ".lock"
"""Lock file inside a run directory."""


@contextlib.contextmanager
def exclusive_lock(out: Path, command: str, error: type[Exception]) -> Iterator[None]:
    """Hold an exclusive lock on the run directory ``out`` for the block, so two runs of
    ``command`` (e.g. "brake-env study") cannot write the same files; ``error`` if another run
    holds it."""
    import fcntl

    fh = open(out / LOCK, "a+")  # noqa: SIM115 - held for the duration of the run
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise error(f"another '{command}' run is using {out}") from None
        yield
    finally:
        fh.close()


def stored_run(out: Path, record_name: str, identity: Mapping[str, Any],
               labels: Mapping[str, str], leftover_names: Sequence[str], what: str,
               error: type[Exception]) -> dict[str, Any] | None:
    """The JSON record ``out / record_name`` if its ``"arguments"`` match ``identity`` on every
    key of ``labels``; None for a new directory.

    Raises ``error`` when the directory holds any of ``leftover_names`` without the record (not
    a run this program can resume), when the record is unreadable, or when the arguments differ
    and the run has produced something (one of ``leftover_names`` is a file or a non-empty
    folder; the message names each differing argument by its label, with both values).  A run
    that failed before producing anything (e.g. on a typo in its inputs) is no run to keep:
    other arguments start afresh there (None).  ``what`` names the run in messages ("a study",
    "a training run")."""
    path = out / record_name
    if not path.exists():
        leftovers = [name for name in leftover_names if (out / name).exists()]
        if leftovers:
            raise error(f"{out} holds {', '.join(leftovers)} but no {record_name}: it is not "
                        f"{what} this program can resume; use another --out directory")
        return None
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        stored = record["arguments"]
        if not isinstance(stored, dict):
            raise TypeError("'arguments' is not an object")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise error(f"{path} is unreadable or damaged ({exc}); delete {out} to start "
                    "afresh") from None
    diffs = [f"{label}: {stored.get(key)!r} in the directory, {identity[key]!r} requested"
             for key, label in labels.items() if stored.get(key) != identity[key]]
    if diffs and not any(_holds_something(out / name) for name in leftover_names):
        return None
    if diffs:
        raise error(f"{out} already holds {what} with different arguments ("
                    + "; ".join(diffs) + "). Run it with its own arguments to resume it, "
                    "or use another --out directory")
    return record


def _holds_something(path: Path) -> bool:
    """A file, or a folder with anything in it."""
    return path.is_file() or (path.is_dir() and any(path.iterdir()))
