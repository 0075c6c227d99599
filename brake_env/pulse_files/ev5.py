"""Reader of NHTSA EV5 ASCII test downloads: the vehicle pulse from a header and its channel files.

The header ``NAME.EV5`` lists the test, vehicles and instrumentation channels (SPEC section 6);
the chosen accelerometer's samples are in ``NAME.NNN``. Units: s, m/s, m/s^2.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from brake_env.model.pulse import STANDARD_GRAVITY, CrashPulse, integrated_delta_v
from brake_env.pulse_files._text import _check_increasing, _parse_number, _read_text
from brake_env.pulse_files.conditioning import DEFAULT_CFC, _condition
from brake_env.pulse_files.conditioning import check_plausible as plausible
from brake_env.pulse_files.errors import PathLike, PulseFileError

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
_CRUSH_ZONE_RANK = 3
_CG_PATTERN = re.compile(r"\bC\.?\s?G\b|CENTER OF GRAVITY")

_BANNER_PATTERN = re.compile(r"^\s*-+\s*([A-Za-z][A-Za-z0-9 _/]*?)\s*-+\s*$")
_SECONDS_UNITS = frozenset({"", "S", "SEC", "SECS", "SECOND", "SECONDS"})
_G_UNITS = frozenset({"G", "GS", "G'S", "GS'"})
_SI_ACCEL_PATTERN = re.compile(r"M/S(EC)?(\*\*2|\^2|2|/S(EC)?)")


class DeltaVWarning(UserWarning):
    """The integrated delta-v of a loaded pulse disagrees with the expected value."""


class CrushZoneChannelWarning(UserWarning):
    """The channel chosen automatically sits in the crush zone (engine, bumper, ...): no
    compartment, CG or other vehicle x accelerometer was found."""


def load_ev5_pulse(
    header_path: PathLike,
    vehicle: int = 1,
    channel: int | None = None,
    filter_cfc: float | None = DEFAULT_CFC,
    expected_delta_v: float | None = None,
    delta_v_tolerance: float = DEFAULT_DELTA_V_TOLERANCE,
    check_plausible: bool = True,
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
    check_plausible : bool
        Refuse a delta-v or duration that no frontal crash has
        (``brake_env.pulse_files.conditioning.check_plausible``): the sign of wrong units or of
        a wrong channel, which the comparison with the test's speed only warns about.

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
        the units are not seconds and G's / m/s^2, or (``check_plausible``) the pulse's delta-v
        or duration is implausible.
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
    if check_plausible:
        plausible(channel_path, time, acceleration,
                  f", or choose another of the channels {[c.curno for c in candidates]} "
                  "with channel=CURNO")
    delta_v = integrated_delta_v(time, acceleration)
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
    if _location_preference(candidates[0])[0] == _CRUSH_ZONE_RANK:
        warnings.warn(
            f"{path}: the only x accelerometers of VEHNO {vehicle} are in the crush zone; using "
            f"{candidates[0].describe()}, which overstates the occupant compartment's pulse. "
            f"Check the INSTRUMENTATION records (channels: {listing}), or choose one with "
            "channel=CURNO.",
            CrushZoneChannelWarning,
            stacklevel=3,
        )
    return candidates[0], candidates


def _location_preference(channel: _Ev5Channel) -> tuple[int, bool, int]:
    text = f"{channel.record['SENLOC']} {channel.record['SENATT']}".upper()
    if any(word in text for word in _CRUSH_ZONE_WORDS):
        rank = _CRUSH_ZONE_RANK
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
