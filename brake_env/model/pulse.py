"""Crash pulse: the vehicle's longitudinal acceleration during a frontal collision (SPEC section 6).

The model works in the vehicle frame: the contact surfaces stay put and every segment receives the
inertial force ``-m * a_vehicle(t)`` along x. The vehicle frame has x forward (SPEC section 0, the
same as NHTSA's x axis), so a frontal crash is a deceleration and ``acceleration`` is negative.

Pulses come from the [default] half-sine stand-in for NHTSA test 2075, a two-column CSV file, or an
NHTSA EV5 ASCII test download. File pulses have their pre-impact bias removed, can be filtered with
the SAE J211-1 channel frequency class (CFC) filter, and are re-timed so that t = 0 is impact.
Units are SI throughout: s, m/s, m/s^2.
"""

from __future__ import annotations

import csv
import math
import os
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import filtfilt

STANDARD_GRAVITY = 9.80665
"""Standard acceleration of gravity g0 (m/s^2), the factor for data recorded in g."""

DEFAULT_DELTA_V = 61.5 / 3.6
"""[default] Velocity change of the half-sine stand-in pulse (m/s): 61.5 km/h, SPEC section 6."""

DEFAULT_PULSE_DURATION = 0.100
"""[default] Duration of the half-sine stand-in pulse (s), SPEC section 6."""

DEFAULT_HALF_SINE_SAMPLES = 1001
"""Samples of the half-sine pulse; 0.1 ms spacing at the default duration, like NHTSA data."""

DEFAULT_CFC = 60
"""SAE J211 channel frequency class for vehicle structural acceleration (SPEC section 6)."""

J211_DESIGN_FACTOR = 2.0775
"""SAE J211-1 Appendix C: the 2-pole design frequency is this factor times the CFC (Hz)."""

FILTER_PAD_CFC_PERIODS = 1.0
"""Length of the odd-reflection padding on each end of a filtered record, in periods 1/CFC.

The impulse response of the J211 2-pole section decays as exp(-2 pi 2.0775 CFC t / sqrt(2)), i.e.
to about 1e-4 of its initial value within one period 1/CFC, so start-up transients of the padding
have died out before the first real sample is reached.
"""

DEFAULT_DELTA_V_TOLERANCE = 0.15
"""Relative tolerance of the EV5 delta-v plausibility check. A barrier test's delta-v exceeds the
impact speed by the rebound velocity (typically 5-15 %), hence the generous default."""

TEST_FIELDS = (
    "VERNO", "TITLE", "TSTOBJ", "TSTDAT", "TSTPRF", "CONNO", "TSTREF", "TSTTYP", "TSTCNF",
    "TKSURF", "TKCOND", "TEMP", "RECTYP", "LINK", "CLSSPD", "IMPANG", "OFFSET", "IMPPNT",
    "TOTCRV", "TSTCOM",
)  # fmt: skip
"""Field order of an EV5 TEST record (SPEC section 6)."""

VEHICLE_FIELDS = ("VEHNO", "MAKE", "MODEL", "YEAR")
"""Leading fields of an EV5 VEHICLE record, the only ones this module reads (SPEC section 6)."""

INSTRUMENTATION_FIELDS = (
    "VEHNO", "CURNO", "SENTYP", "SENLOC", "SENATT", "AXIS", "XUNITS", "YUNITS", "PREFIL",
    "INSMAN", "CALDAT", "INSRAT", "CHLMAX", "INIVEL", "NFP", "NLP", "DELT", "DASTAT", "CHSTAT",
    "INSCOM",
)  # fmt: skip
"""Field order of an EV5 INSTRUMENTATION record, one per channel (SPEC section 6)."""

_REQUIRED_INSTRUMENTATION_FIELDS = INSTRUMENTATION_FIELDS.index("YUNITS") + 1

# Location words ranking accelerometers for the vehicle pulse: occupant-compartment structure sees
# the deceleration the occupant is exposed to, the CG is a fair substitute, while crush-zone
# locations (engine, bumper, radiator ...) ring and decelerate earlier than the compartment.
_COMPARTMENT_WORDS = ("SILL", "SEAT", "CROSSMEMBER", "CROSS MEMBER", "FLOOR", "TUNNEL")
_CRUSH_ZONE_WORDS = ("ENGINE", "BUMPER", "RADIATOR", "FIREWALL", "HOOD", "FRONT END", "DOOR")
_CG_PATTERN = re.compile(r"\bC\.?\s?G\b|CENTER OF GRAVITY")

_BANNER_PATTERN = re.compile(r"^\s*-+\s*([A-Za-z][A-Za-z0-9 _/]*?)\s*-+\s*$")
_SECONDS_UNITS = frozenset({"", "S", "SEC", "SECS", "SECOND", "SECONDS"})
_G_UNITS = frozenset({"G", "GS", "G'S", "GS'"})
_SI_ACCEL_PATTERN = re.compile(r"M/S(EC)?(\*\*2|\^2|2|/S(EC)?)")
_CSV_UNIT_SCALE = {"g": STANDARD_GRAVITY, "m/s^2": 1.0, "m/s**2": 1.0}

# Relative spread of sample intervals accepted as uniform sampling, which the recursive CFC filter
# assumes: wide enough for times printed with a few digits, far below a dropped sample (100 %).
_UNIFORM_STEP_TOLERANCE = 0.01

PathLike = str | os.PathLike[str]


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


class DeltaVWarning(UserWarning):
    """The integrated delta-v of a loaded pulse disagrees with the expected value."""


@dataclass(frozen=True, eq=False)
class CrashPulse:
    """Vehicle longitudinal acceleration history, t = 0 at impact.

    The arrays are copied to read-only float64 arrays on construction, so a pulse cannot change
    after it has been validated. ``eq=False`` because element-wise array comparison has no single
    truth value; compare ``to_dict()`` results instead.

    Parameters
    ----------
    time : array_like, shape (n,)
        Sample times (s), strictly increasing, ``time[0] == 0`` (impact), n >= 2.
    acceleration : array_like, shape (n,)
        Vehicle acceleration along the vehicle x axis (m/s^2); x points forward, so a frontal
        crash is negative.
    name : str
        Human-readable label.
    source : dict
        Provenance (file, channel, units, bias, filter, ...); JSON-serialisable values only.

    Raises
    ------
    ValueError
        If the arrays are not 1-D, differ in length, have fewer than 2 samples, contain non-finite
        values, or if time does not start at 0 or is not strictly increasing.
    """

    time: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    name: str = "pulse"
    source: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        time = _readonly_vector(self.time, "time")
        acceleration = _readonly_vector(self.acceleration, "acceleration")
        if time.size != acceleration.size:
            raise ValueError(
                f"CrashPulse: time and acceleration differ in length ({time.size} and "
                f"{acceleration.size} samples)"
            )
        if time.size < 2:
            raise ValueError(f"CrashPulse: need at least 2 samples, got {time.size}")
        if time[0] != 0.0:
            raise ValueError(
                f"CrashPulse: time must start at 0 (impact), got time[0] = {time[0]!r}"
            )
        steps = np.diff(time)
        if np.any(steps <= 0.0):
            i = int(np.argmax(steps <= 0.0)) + 1
            raise ValueError(
                f"CrashPulse: time must be strictly increasing, but time[{i}] = {time[i]!r} s "
                f"follows time[{i - 1}] = {time[i - 1]!r} s"
            )
        # The dataclass is frozen; object.__setattr__ is the sanctioned way to store the
        # normalised (copied, read-only) values during construction.
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "acceleration", acceleration)
        object.__setattr__(self, "source", dict(self.source))

    @property
    def delta_v(self) -> float:
        """Velocity change (m/s), ``-integral(a dt)`` by the trapezoid rule; positive for a crash.

        The trapezoid rule is the exact integral of the linear interpolant that
        ``acceleration_at`` and ``sampled`` deliver to the model.
        """
        return _delta_v(self.time, self.acceleration)

    @property
    def duration(self) -> float:
        """Length of the record (s), ``time[-1]``."""
        return float(self.time[-1])

    @property
    def peak_deceleration_g(self) -> float:
        """Largest deceleration ``max(-a) / g0`` in g (positive for a crash pulse)."""
        return float(np.max(-self.acceleration)) / STANDARD_GRAVITY

    def acceleration_at(self, t: float) -> float:
        """Vehicle acceleration at time ``t`` by linear interpolation.

        Parameters
        ----------
        t : float
            Time since impact (s).

        Returns
        -------
        float
            Acceleration (m/s^2); 0 outside ``[0, duration]`` (before impact and after the record
            ends the vehicle is taken as unaccelerated).
        """
        if t < 0.0 or t > self.time[-1]:
            return 0.0
        return float(np.interp(t, self.time, self.acceleration))

    def sampled(self, dt: float, t_end: float | None = None) -> NDArray[np.float64]:
        """Acceleration on the uniform grid ``t_k = k * dt``, for fixed-step integrators.

        Parameters
        ----------
        dt : float
            Grid spacing (s), > 0.
        t_end : float, optional
            Last time to cover (s), default ``duration``; later than ``duration`` pads with zeros.
            Grid points within 1e-9 ``dt`` past ``t_end`` or ``duration`` count as on them, so
            round-off in ``k * dt`` neither drops the end point nor zeroes the last sample.

        Returns
        -------
        ndarray, shape (floor(t_end / dt) + 1,)
            Acceleration (m/s^2) at ``t_k``, linearly interpolated, 0 outside ``[0, duration]``.

        Raises
        ------
        ValueError
            If ``dt`` is not positive and finite or ``t_end`` is negative or not finite.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"sampled: dt must be positive and finite, got {dt!r}")
        end = self.duration if t_end is None else t_end
        if not (math.isfinite(end) and end >= 0.0):
            raise ValueError(f"sampled: t_end must be non-negative and finite, got {t_end!r}")
        grid = dt * np.arange(math.floor(end / dt + 1e-9) + 1)
        values = np.interp(grid, self.time, self.acceleration)
        values[grid > self.time[-1] + 1e-9 * dt] = 0.0
        return values

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready representation: ``name``, ``time`` (s), ``acceleration`` (m/s^2), ``source``.

        Returns
        -------
        dict
            Arrays as lists of floats; ``from_dict`` restores the pulse bit for bit.
        """
        return {
            "name": self.name,
            "time": self.time.tolist(),
            "acceleration": self.acceleration.tolist(),
            "source": dict(self.source),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CrashPulse:
        """Rebuild a pulse from ``to_dict`` output (e.g. after a JSON round trip).

        Parameters
        ----------
        data : mapping
            With keys ``time`` (s) and ``acceleration`` (m/s^2); ``name`` and ``source`` optional.

        Returns
        -------
        CrashPulse

        Raises
        ------
        ValueError
            If a required key is missing or the data fail validation.
        """
        missing = [key for key in ("time", "acceleration") if key not in data]
        if missing:
            raise ValueError(f"CrashPulse.from_dict: missing key(s) {missing}")
        return cls(
            time=np.asarray(data["time"], dtype=np.float64),
            acceleration=np.asarray(data["acceleration"], dtype=np.float64),
            name=str(data.get("name", "pulse")),
            source=dict(data.get("source", {})),
        )


def half_sine_pulse(
    delta_v: float = DEFAULT_DELTA_V,
    duration: float = DEFAULT_PULSE_DURATION,
    n_samples: int = DEFAULT_HALF_SINE_SAMPLES,
) -> CrashPulse:
    """[default] Half-sine deceleration pulse, the stand-in for NHTSA test 2075 (SPEC section 6).

    ``a(t) = -(pi dv / (2 T)) sin(pi t / T)`` for ``0 <= t <= T``, whose exact integral is ``-dv``.
    The samples are exact values of that function; the trapezoid ``delta_v`` of the sampled pulse
    falls short of ``dv`` by about ``(pi / (n - 1))**2 / 12`` relative (8e-7 for n = 1001).

    Parameters
    ----------
    delta_v : float
        Velocity change dv (m/s), > 0; default 61.5 km/h.
    duration : float
        Pulse duration T (s), > 0; default 0.100 s.
    n_samples : int
        Number of uniformly spaced samples on ``[0, T]``, >= 3.

    Returns
    -------
    CrashPulse
        Negative acceleration (m/s^2); peak deceleration ``pi dv / (2 T)`` (27.36 g by default).

    Raises
    ------
    ValueError
        If ``delta_v`` or ``duration`` is not positive and finite, or ``n_samples < 3``.
    """
    if not (math.isfinite(delta_v) and delta_v > 0.0):
        raise ValueError(
            f"half_sine_pulse: delta_v is the magnitude of the speed change and must be positive "
            f"and finite (the sign of the acceleration is applied here), got {delta_v!r}"
        )
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"half_sine_pulse: duration must be positive and finite, got {duration!r}")
    if n_samples < 3:
        raise ValueError(f"half_sine_pulse: n_samples must be at least 3, got {n_samples!r}")
    time = np.linspace(0.0, duration, n_samples)
    acceleration = -(math.pi * delta_v / (2.0 * duration)) * np.sin(math.pi * time / duration)
    # sin(pi) evaluates to 1.2e-16, not 0; the pulse must end at exactly zero acceleration.
    acceleration[-1] = 0.0
    return CrashPulse(
        time=time,
        acceleration=acceleration,
        name=f"half-sine {delta_v * 3.6:.1f} km/h {duration * 1e3:.0f} ms",
        source={
            "format": "half-sine",
            "delta_v_m_s": float(delta_v),
            "duration_s": float(duration),
            "n_samples": int(n_samples),
        },
    )


def cfc_filter(signal: ArrayLike, dt: float, cfc: float = DEFAULT_CFC) -> NDArray[np.float64]:
    """SAE J211-1 channel frequency class filter (Appendix C), phaseless 4-pole.

    The J211 2-pole Butterworth-type recursion

        y[n] = a0 x[n] + a1 x[n-1] + a2 x[n-2] + b1 y[n-1] + b2 y[n-2]

    with ``wd = 2 pi CFC 2.0775``, ``wa = tan(wd T / 2)``, ``a0 = wa^2 / (1 + sqrt(2) wa + wa^2)``,
    ``a1 = 2 a0``, ``a2 = a0``, ``b1 = -2 (wa^2 - 1) / (1 + sqrt(2) wa + wa^2)``,
    ``b2 = (-1 + sqrt(2) wa - wa^2) / (1 + sqrt(2) wa + wa^2)`` is run forward and then backward,
    which cancels its phase and squares its magnitude (-3 dB near 1.667 CFC, e.g. 100 Hz for CFC
    60).

    End treatment: each end is extended by an odd (point-symmetric) reflection of
    ``FILTER_PAD_CFC_PERIODS / CFC`` seconds of data and each pass starts from the filter's steady
    state for the first padded value (``scipy.signal.filtfilt`` with ``padtype="odd"``). Odd
    reflection continues both the value and the slope, so a constant passes unchanged and the ends
    carry no start-up transient; the padding is removed from the output. Records shorter than the
    padding use all their samples as padding.

    Parameters
    ----------
    signal : array_like, shape (n,)
        Uniformly sampled signal (any unit; the output has the same unit), n >= 2, finite.
    dt : float
        Sample interval T (s), > 0.
    cfc : float
        Channel frequency class (Hz), > 0; the design frequency ``2.0775 CFC`` must be below the
        Nyquist frequency ``1 / (2 dt)``.

    Returns
    -------
    ndarray, shape (n,)
        Filtered signal.

    Raises
    ------
    ValueError
        For a non-1-D, too short or non-finite signal, a non-positive ``dt`` or ``cfc``, or a
        sampling rate too low for the class.
    """
    x = np.asarray(signal, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"cfc_filter: signal must be 1-D, got shape {x.shape}")
    if x.size < 2:
        raise ValueError(f"cfc_filter: signal needs at least 2 samples, got {x.size}")
    if not np.all(np.isfinite(x)):
        raise ValueError(
            f"cfc_filter: signal contains non-finite values (first at index "
            f"{int(np.argmin(np.isfinite(x)))})"
        )
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"cfc_filter: dt must be positive and finite, got {dt!r}")
    if not (math.isfinite(cfc) and cfc > 0.0):
        raise ValueError(f"cfc_filter: cfc must be positive and finite, got {cfc!r}")
    half_angle = math.pi * J211_DESIGN_FACTOR * cfc * dt  # wd T / 2
    if half_angle >= math.pi / 2.0:
        raise ValueError(
            f"cfc_filter: sampling rate {1.0 / dt:g} Hz is too low for CFC {cfc:g}; the design "
            f"frequency {J211_DESIGN_FACTOR * cfc:g} Hz must be below the Nyquist frequency"
        )
    wa = math.tan(half_angle)
    denominator = 1.0 + math.sqrt(2.0) * wa + wa * wa
    a0 = wa * wa / denominator
    b1 = -2.0 * (wa * wa - 1.0) / denominator
    b2 = (-1.0 + math.sqrt(2.0) * wa - wa * wa) / denominator
    padlen = min(x.size - 1, math.ceil(FILTER_PAD_CFC_PERIODS / (cfc * dt)))
    # J211 writes the feedback terms with a plus sign; lfilter's denominator carries them negated.
    return filtfilt([a0, 2.0 * a0, a0], [1.0, -b1, -b2], x, padtype="odd", padlen=padlen)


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
        data rows, a non-numeric or non-finite (NaN, inf) cell, or time that is not strictly
        increasing.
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
            "delta_v_m_s": _delta_v(time, acceleration),
        },
    )


def load_ev5_pulse(
    header_path: PathLike,
    vehicle: int = 1,
    channel: int | None = None,
    filter_cfc: float | None = DEFAULT_CFC,
    expected_delta_v: float | None = None,
    delta_v_tolerance: float = DEFAULT_DELTA_V_TOLERANCE,
) -> CrashPulse:
    """Load the vehicle pulse from an NHTSA EV5 ASCII test download (SPEC section 6).

    The header ``NAME.EV5`` has sections opened by banners such as ``----- TEST -----`` (matched by
    the section name, any number of dashes) and ``|``-separated records. Among the INSTRUMENTATION
    channels with ``VEHNO == vehicle``, ``SENTYP == "AC"`` and ``AXIS == "XG"`` the one chosen is,
    in order of preference, at an occupant-compartment location (SENLOC/SENATT mentioning SILL,
    SEAT, CROSSMEMBER, FLOOR or TUNNEL; "REAR" locations first), at the vehicle CG, somewhere
    unrecognised, or in the crush zone (ENGINE, BUMPER, RADIATOR, ...); ties go to the lowest
    CURNO. Its data file ``NAME.NNN`` (CURNO, 3 digits) holds time (s) and value (YUNITS) columns.

    Processing: convert to m/s^2, subtract the mean of the pre-impact (t < 0) samples, filter the
    whole record with ``cfc_filter``, keep t >= 0 (shifted so the first kept sample is exactly 0).
    The delta-v is then checked against ``expected_delta_v`` or, for a vehicle-to-barrier test
    (TSTCNF "VTB" or mentioning BARRIER), the TEST record's closing speed CLSSPD; a mismatch beyond
    ``delta_v_tolerance`` issues a ``DeltaVWarning``. A vehicle-to-vehicle closing speed is not
    the delta-v of either vehicle, so it is not used.

    Parameters
    ----------
    header_path : str or os.PathLike
        The ``.EV5`` header file; channel files are expected in the same directory.
    vehicle : int
        VEHNO of the vehicle whose pulse is wanted.
    channel : int, optional
        CURNO of an accelerometer channel to use instead of the automatic choice.
    filter_cfc : float or None
        J211 channel frequency class; None for data already filtered.
    expected_delta_v : float, optional
        Expected velocity change (m/s), > 0.
    delta_v_tolerance : float
        Relative tolerance of the delta-v check, > 0.

    Returns
    -------
    CrashPulse
        Acceleration in m/s^2 (negative in a frontal crash), with the test, channel and
        processing recorded in ``source``.

    Raises
    ------
    PulseFileError
        If the header lacks an INSTRUMENTATION section or has a malformed record, no channel
        matches (the message lists the channels present), the channel file is missing, a line of
        it is not two numbers, it has fewer than two samples, non-increasing or non-uniform time,
        or the units are not seconds and G's / m/s^2.
    ValueError
        If ``expected_delta_v`` or ``delta_v_tolerance`` is not positive.
    """
    header_path = Path(header_path)
    if expected_delta_v is not None and not (
        math.isfinite(expected_delta_v) and expected_delta_v > 0.0
    ):
        raise ValueError(f"expected_delta_v must be positive (m/s), got {expected_delta_v!r}")
    if not (math.isfinite(delta_v_tolerance) and delta_v_tolerance > 0.0):
        raise ValueError(f"delta_v_tolerance must be positive, got {delta_v_tolerance!r}")
    sections = _read_ev5_sections(header_path)
    if "INSTRUMENTATION" not in sections:
        found = ", ".join(sorted(sections)) or "none"
        raise PulseFileError(header_path, f"no INSTRUMENTATION section (sections found: {found})")
    channels = [
        _ev5_channel(header_path, line, fields) for line, fields in sections["INSTRUMENTATION"]
    ]
    if not channels:
        raise PulseFileError(header_path, "INSTRUMENTATION section has no channel records")
    chosen, candidates = _select_channel(header_path, channels, vehicle, channel)
    record = chosen.record
    if record["XUNITS"].upper() not in _SECONDS_UNITS:
        raise PulseFileError(
            header_path,
            f"line {chosen.line}: CURNO {chosen.curno} has XUNITS {record['XUNITS']!r}; "
            f"expected seconds",
        )
    unit_scale = _ev5_unit_scale(header_path, chosen)
    channel_path = header_path.with_suffix(f".{chosen.curno:03d}")
    if not channel_path.is_file():
        raise PulseFileError(
            channel_path, f"channel file not found (CURNO {chosen.curno} of {header_path})"
        )
    time, value = _read_channel_file(channel_path)
    time, acceleration, conditioning = _condition(
        channel_path, time, value * unit_scale, remove_bias=True, filter_cfc=filter_cfc
    )
    delta_v = _delta_v(time, acceleration)
    test = _first_record(sections, "TEST", TEST_FIELDS)
    expected, expected_origin = _expected_delta_v(test, expected_delta_v)
    check = "skipped: " + expected_origin if expected is None else "ok"
    if expected is not None and abs(delta_v - expected) > delta_v_tolerance * expected:
        check = "mismatch"
        warnings.warn(
            f"{header_path}: integrated delta-v of CURNO {chosen.curno} ({record['SENLOC']}) is "
            f"{delta_v:.2f} m/s ({delta_v * 3.6:.1f} km/h), but {expected:.2f} m/s "
            f"({expected * 3.6:.1f} km/h) is expected from {expected_origin}; the difference "
            f"{abs(delta_v - expected) / expected:.0%} exceeds {delta_v_tolerance:.0%}. Check the "
            f"channel choice, units and bias.",
            DeltaVWarning,
            stacklevel=2,
        )
    return CrashPulse(
        time=time,
        acceleration=acceleration,
        name=f"{header_path.stem} VEHNO {chosen.vehno} CURNO {chosen.curno:03d} {record['SENLOC']}",
        source={
            "format": "NHTSA EV5",
            "file": str(header_path),
            "channel_file": str(channel_path),
            "vehno": chosen.vehno,
            "curno": chosen.curno,
            "senloc": record["SENLOC"],
            "senatt": record["SENATT"],
            "axis": record["AXIS"],
            "yunits": record["YUNITS"],
            "unit_scale_m_s2": unit_scale,
            "candidate_curnos": [c.curno for c in candidates],
            "instrumentation": record,
            "test": test,
            "vehicle": _vehicle_record(sections, chosen.vehno),
            **conditioning,
            "delta_v_m_s": delta_v,
            "expected_delta_v_m_s": expected,
            "expected_delta_v_origin": expected_origin,
            "delta_v_check": check,
        },
    )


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


@dataclass(frozen=True)
class _Ev5Channel:
    line: int
    vehno: int
    curno: int
    record: dict[str, str]

    def describe(self) -> str:
        r = self.record
        return (
            f"CURNO {self.curno} (VEHNO {self.vehno}, SENTYP {r['SENTYP'] or '?'}, "
            f"{r['SENLOC'] or '?'} / {r['SENATT'] or '?'}, AXIS {r['AXIS'] or '?'})"
        )


def _readonly_vector(values: ArrayLike, label: str) -> NDArray[np.float64]:
    try:
        array = np.array(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"CrashPulse: {label} must be numeric ({exc})") from exc
    if array.ndim != 1:
        raise ValueError(f"CrashPulse: {label} must be 1-D, got shape {array.shape}")
    finite = np.isfinite(array)
    if not np.all(finite):
        i = int(np.argmin(finite))
        raise ValueError(f"CrashPulse: {label}[{i}] is not finite ({array[i]!r})")
    array.setflags(write=False)
    return array


def _delta_v(time: NDArray[np.float64], acceleration: NDArray[np.float64]) -> float:
    return -float(np.trapezoid(acceleration, time))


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
            f"{unit} {lines[i]}: time {time[i]!r} s does not increase from the previous "
            f"{time[i - 1]!r} s; time must be strictly increasing",
        )


def _condition(
    path: Path,
    time: NDArray[np.float64],
    acceleration: NDArray[np.float64],
    *,
    remove_bias: bool,
    filter_cfc: float | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], dict[str, Any]]:
    """Bias removal, optional CFC filtering and trimming to t >= 0, shared by the file readers."""
    pre_impact = time < 0.0
    n_pre = int(np.count_nonzero(pre_impact))
    bias = float(np.mean(acceleration[pre_impact])) if remove_bias and n_pre else 0.0
    acceleration = acceleration - bias
    if filter_cfc is not None:
        step = (time[-1] - time[0]) / (time.size - 1)
        spread = float(np.max(np.abs(np.diff(time) - step)))
        if spread > _UNIFORM_STEP_TOLERANCE * step:
            raise PulseFileError(
                path,
                f"sampling is not uniform (intervals deviate by up to {spread:.3g} s from the "
                f"mean {step:.3g} s); the CFC filter needs uniform sampling",
            )
        # Filtering the pre-impact samples too gives the recursive filter real history at impact.
        acceleration = cfc_filter(acceleration, step, filter_cfc)
    keep = ~pre_impact
    if np.count_nonzero(keep) < 2:
        raise PulseFileError(
            path, f"{int(np.count_nonzero(keep))} sample(s) at t >= 0; a pulse needs at least 2"
        )
    impact = float(time[keep][0])
    info = {
        "bias_removed_m_s2": bias,
        "bias_samples": n_pre,
        "filter": None if filter_cfc is None else "SAE J211-1 CFC, two-pass 2-pole (Appendix C)",
        "cfc": filter_cfc,
        "time_shift_s": -impact,
    }
    return time[keep] - impact, acceleration[keep], info


def _read_ev5_sections(path: Path) -> dict[str, list[tuple[int, list[str]]]]:
    """Section name -> (line number, fields) of each record, up to the END banner."""
    # latin-1 decodes any byte, so odd characters in free-text fields cannot make a header
    # unreadable.
    text = _read_text(path, encoding="latin-1")
    sections: dict[str, list[tuple[int, list[str]]]] = {}
    current: str | None = None
    for number, line in enumerate(text.splitlines(), start=1):
        banner = _BANNER_PATTERN.match(line)
        if banner:
            current = banner.group(1).upper()
            if current == "END":
                break
            sections.setdefault(current, [])
        elif current is not None and line.strip():
            sections[current].append((number, [f.strip() for f in line.split("|")]))
    return sections


def _ev5_channel(path: Path, line: int, fields: list[str]) -> _Ev5Channel:
    if len(fields) < _REQUIRED_INSTRUMENTATION_FIELDS:
        raise PulseFileError(
            path,
            f"line {line}: malformed INSTRUMENTATION record: {len(fields)} '|'-separated field(s), "
            f"need at least {_REQUIRED_INSTRUMENTATION_FIELDS} (VEHNO ... YUNITS)",
        )
    padded = fields + [""] * (len(INSTRUMENTATION_FIELDS) - len(fields))
    record = dict(zip(INSTRUMENTATION_FIELDS, padded, strict=False))
    try:
        vehno, curno = int(record["VEHNO"]), int(record["CURNO"])
    except ValueError:
        raise PulseFileError(
            path,
            f"line {line}: malformed INSTRUMENTATION record: VEHNO {record['VEHNO']!r} and "
            f"CURNO {record['CURNO']!r} must be integers",
        ) from None
    return _Ev5Channel(line=line, vehno=vehno, curno=curno, record=record)


def _select_channel(
    path: Path, channels: list[_Ev5Channel], vehicle: int, curno: int | None
) -> tuple[_Ev5Channel, list[_Ev5Channel]]:
    """The chosen channel and all candidates that were considered, best first."""
    listing = "; ".join(c.describe() for c in channels)
    if curno is not None:
        matches = [c for c in channels if c.curno == curno]
        if not matches:
            raise PulseFileError(path, f"no channel with CURNO {curno}; channels: {listing}")
        if matches[0].record["SENTYP"].upper() != "AC":
            raise PulseFileError(
                path, f"CURNO {curno} is not an accelerometer: {matches[0].describe()}"
            )
        return matches[0], matches
    candidates = sorted(
        (
            c
            for c in channels
            if c.vehno == vehicle
            and c.record["SENTYP"].upper() == "AC"
            and c.record["AXIS"].upper() == "XG"
        ),
        key=_location_preference,
    )
    if not candidates:
        raise PulseFileError(
            path,
            f"no accelerometer channel with VEHNO {vehicle}, SENTYP AC and AXIS XG; "
            f"channels: {listing}",
        )
    return candidates[0], candidates


def _location_preference(channel: _Ev5Channel) -> tuple[int, bool, int]:
    text = f"{channel.record['SENLOC']} {channel.record['SENATT']}".upper()
    if any(word in text for word in _CRUSH_ZONE_WORDS):
        rank = 3
    elif any(word in text for word in _COMPARTMENT_WORDS):
        rank = 0
    elif _CG_PATTERN.search(text):
        rank = 1
    else:
        rank = 2
    return rank, "REAR" not in text, channel.curno


def _ev5_unit_scale(path: Path, channel: _Ev5Channel) -> float:
    units = re.sub(r"\s+", "", channel.record["YUNITS"].upper())
    if units in _G_UNITS:
        return STANDARD_GRAVITY
    if _SI_ACCEL_PATTERN.fullmatch(units):
        return 1.0
    raise PulseFileError(
        path,
        f"line {channel.line}: CURNO {channel.curno} has YUNITS {channel.record['YUNITS']!r}; "
        f"expected G's or M/S**2",
    )


def _read_channel_file(path: Path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    text = _read_text(path, encoding="latin-1")
    samples: list[tuple[float, float]] = []
    lines: list[int] = []
    for number, line in enumerate(text.splitlines(), start=1):
        cells = line.split()
        if not cells:
            continue
        if len(cells) != 2:
            raise PulseFileError(
                path, f"line {number}: expected 2 columns (time, value), found {len(cells)}"
            )
        t, y = (_parse_number(path, f"line {number}", cell) for cell in cells)
        samples.append((t, y))
        lines.append(number)
    if len(samples) < 2:
        raise PulseFileError(path, f"{len(samples)} sample(s); a channel needs at least 2")
    data = np.array(samples)
    _check_increasing(path, data[:, 0], lines, "line")
    return data[:, 0], data[:, 1]


def _first_record(
    sections: Mapping[str, list[tuple[int, list[str]]]], name: str, names: Sequence[str]
) -> dict[str, str] | None:
    records = sections.get(name)
    return dict(zip(names, records[0][1], strict=False)) if records else None


def _vehicle_record(
    sections: Mapping[str, list[tuple[int, list[str]]]], vehno: int
) -> dict[str, str] | None:
    for _, fields in sections.get("VEHICLE", []):
        if fields[0].isdigit() and int(fields[0]) == vehno:
            return dict(zip(VEHICLE_FIELDS, fields, strict=False))
    return None


def _expected_delta_v(
    test: Mapping[str, str] | None, expected_delta_v: float | None
) -> tuple[float | None, str]:
    """Expected delta-v (m/s) and where it comes from, or None and why there is none."""
    if expected_delta_v is not None:
        return float(expected_delta_v), "the expected_delta_v argument"
    if test is None:
        return None, "no TEST record"
    configuration = test.get("TSTCNF", "").upper()
    if configuration != "VTB" and "BARRIER" not in configuration:
        return None, f"TSTCNF {configuration!r} is not a vehicle-to-barrier test"
    try:
        closing_speed = float(test.get("CLSSPD", ""))
    except ValueError:
        return None, "no numeric CLSSPD in the TEST record"
    if not (math.isfinite(closing_speed) and closing_speed > 0.0):
        return None, f"CLSSPD {closing_speed!r} is not a positive speed"
    return closing_speed / 3.6, f"the TEST record's CLSSPD {closing_speed:g} km/h (barrier test)"
