"""The error every pulse file reader raises for a missing, unreadable or malformed file."""

from __future__ import annotations

import os
from pathlib import Path

PathLike = str | os.PathLike[str]
"""A file path as the readers accept it."""


class PulseFileError(ValueError):
    """A pulse file is missing, unreadable or malformed.

    The message starts with the offending file's path, followed by what is wrong (with the line
    number where one applies).

    Parameters
    ----------
    path : str or os.PathLike
        The offending file.
    problem : str
        What is wrong with it.
    """

    def __init__(self, path: PathLike, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = Path(path)
        self.problem = problem

    def __reduce__(self) -> tuple[type[PulseFileError], tuple[Path, str]]:
        # The default reduction replays only the message, which lacks the two-argument signature;
        # batch workers (multiprocessing, dask) must be able to send this error back.
        return type(self), (self.path, self.problem)
