"""Reader of two-column CSV pulse files: time (s) and vehicle x acceleration (g or m/s^2).

Named ``csv_file`` rather than ``csv`` so it is never mistaken for the standard library's ``csv``
module, which it uses.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from brake_env.model.pulse import STANDARD_GRAVITY, CrashPulse, integrated_delta_v
from brake_env.pulse_files._text import _check_increasing, _is_number, _parse_number, _read_text
from brake_env.pulse_files.conditioning import _condition
from brake_env.pulse_files.conditioning import check_plausible as plausible
from brake_env.pulse_files.errors import PathLike, PulseFileError

# Acceleration units of a CSV column -> factor to m/s^2 (keys lower case).
_CSV_UNIT_SCALE = {"g": STANDARD_GRAVITY, "m/s^2": 1.0, "m/s**2": 1.0}


def load_csv_pulse(
    path: PathLike,
    units: str = "g",
    time_column: int = 0,
    accel_column: int = 1,
    *,
    delimiter: str = ",",
    remove_bias: bool = True,
    filter_cfc: float | None = None,
    name: str | None = None,
    check_plausible: bool = True,
) -> CrashPulse:
    """Load a pulse from a CSV file of time (s) and vehicle x acceleration.

    A first row whose time and acceleration cells are both non-numeric is taken as a header. Rows
    are counted as lines of the file (1-based) in error messages; blank lines are skipped. Samples
    before impact (t < 0), when present, give the bias (their mean acceleration), which is
    subtracted before they are dropped. Time is then shifted so that impact, the first sample with
    t >= 0 (the first sample if there are no negative times), is t = 0.

    Parameters
    ----------
    path : str or os.PathLike
        CSV file.
    units : {"g", "m/s^2"}
        Units of the acceleration column ("m/s**2" is accepted too; case-insensitive).
    time_column, accel_column : int
        Zero-based column indices of time (s) and acceleration.
    delimiter : str
        Field separator.
    remove_bias : bool
        Subtract the mean pre-impact acceleration. Turn off when the pre-impact samples carry real
        acceleration (e.g. braking before the crash) rather than sensor offset.
    filter_cfc : float, optional
        If given, apply ``cfc_filter`` with this class (needs uniform sampling); default none, as
        CSV pulses are usually already processed.
    name : str, optional
        Pulse name; default the file stem.
    check_plausible : bool
        Refuse a delta-v or duration that no frontal crash has
        (``brake_env.pulse_files.conditioning.check_plausible``): the sign of wrong units.

    Returns
    -------
    CrashPulse
        Acceleration in m/s^2, with provenance in ``source``.

    Raises
    ------
    ValueError
        For an unknown ``units`` string or invalid column indices.
    PulseFileError
        If the file is missing or unreadable, has inconsistent or too few columns, fewer than two
        data rows, a non-numeric or non-finite (NaN, inf) cell, time that is not strictly
        increasing, or (``check_plausible``) an implausible delta-v or duration.
    """
    path = Path(path)
    unit_key = units.strip().lower()
    if unit_key not in _CSV_UNIT_SCALE:
        raise ValueError(f"{path}: unknown units {units!r}; expected 'g' or 'm/s^2'")
    if min(time_column, accel_column) < 0 or time_column == accel_column:
        raise ValueError(
            f"{path}: time_column ({time_column}) and accel_column ({accel_column}) must be "
            f"distinct non-negative column indices"
        )
    columns = (time_column, accel_column)
    text = _read_text(path, encoding="utf-8-sig")
    header: list[str] | None = None
    n_columns = 0
    first_row = 0
    values: list[tuple[float, float]] = []
    rows: list[int] = []
    reader = csv.reader(text.splitlines(), delimiter=delimiter)
    for cells in reader:
        if not any(cell.strip() for cell in cells):
            continue
        row = reader.line_num
        if not n_columns:
            n_columns, first_row = len(cells), row
            if n_columns <= max(columns):
                raise PulseFileError(
                    path,
                    f"row {row}: {n_columns} column(s), but time_column={time_column} and "
                    f"accel_column={accel_column} need at least {max(columns) + 1}",
                )
            if not any(_is_number(cells[c]) for c in columns):
                header = [cell.strip() for cell in cells]
                continue
        elif len(cells) != n_columns:
            raise PulseFileError(
                path,
                f"row {row}: {len(cells)} column(s), expected {n_columns} as in row {first_row}",
            )
        numbers = [_parse_number(path, f"row {row}, column {c}", cells[c]) for c in columns]
        values.append((numbers[0], numbers[1]))
        rows.append(row)
    if len(values) < 2:
        raise PulseFileError(path, f"{len(values)} data row(s); a pulse needs at least 2")
    data = np.array(values)
    time = data[:, 0]
    _check_increasing(path, time, rows, "row")
    acceleration = data[:, 1] * _CSV_UNIT_SCALE[unit_key]
    time, acceleration, conditioning = _condition(
        path, time, acceleration, remove_bias=remove_bias, filter_cfc=filter_cfc
    )
    if check_plausible:
        plausible(path, time, acceleration)
    return CrashPulse(
        time=time,
        acceleration=acceleration,
        name=path.stem if name is None else name,
        source={
            "format": "csv",
            "file": str(path),
            "units": units,
            "time_column": time_column,
            "accel_column": accel_column,
            "header": header,
            **conditioning,
            "delta_v_m_s": integrated_delta_v(time, acceleration),
        },
    )
