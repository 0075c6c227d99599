"""Reading text pulse files: decoding, number cells and increasing time, with file/line context.

Shared by the CSV and EV5 readers so both report a bad file the same way, as a
:class:`~brake_env.pulse_files.errors.PulseFileError` naming the file and the line.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from brake_env.pulse_files.errors import PulseFileError


def _read_text(path: Path, encoding: str) -> str:
    if not path.exists():
        raise PulseFileError(path, "file not found")
    try:
        return path.read_text(encoding=encoding)
    except (OSError, UnicodeDecodeError) as exc:
        raise PulseFileError(path, f"cannot read file ({exc})") from exc


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _parse_number(path: Path, where: str, cell: str) -> float:
    try:
        number = float(cell)
    except ValueError:
        raise PulseFileError(path, f"{where}: non-numeric value {cell.strip()!r}") from None
    if not math.isfinite(number):
        raise PulseFileError(path, f"{where}: non-finite value {cell.strip()!r} (NaN or inf)")
    return number


def _check_increasing(
    path: Path, time: NDArray[np.float64], lines: Sequence[int], unit: str
) -> None:
    steps = np.diff(time)
    if np.any(steps <= 0.0):
        i = int(np.argmax(steps <= 0.0)) + 1
        raise PulseFileError(
            path,
            f"{unit} {lines[i]}: time {float(time[i])!r} s does not increase from the previous "
            f"{float(time[i - 1])!r} s; time must be strictly increasing",
        )
