"""One entry point for pulse files: the reader is chosen by the file's suffix."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from brake_env.model.pulse import CrashPulse
from brake_env.pulse_files.csv_file import load_csv_pulse
from brake_env.pulse_files.errors import PathLike, PulseFileError
from brake_env.pulse_files.ev5 import load_ev5_pulse


def load_pulse(path: PathLike, **kwargs: Any) -> CrashPulse:
    """Load a pulse file, choosing the reader by suffix (case-insensitive).

    Parameters
    ----------
    path : str or os.PathLike
        ``.csv`` (``load_csv_pulse``) or ``.ev5`` (``load_ev5_pulse``).
    **kwargs
        Passed to the reader.

    Returns
    -------
    CrashPulse

    Raises
    ------
    PulseFileError
        For any other suffix, or from the reader.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return load_csv_pulse(path, **kwargs)
    if suffix == ".ev5":
        return load_ev5_pulse(path, **kwargs)
    raise PulseFileError(
        path, f"unsupported pulse file type {path.suffix!r}; expected .csv or .ev5 (NHTSA header)"
    )
