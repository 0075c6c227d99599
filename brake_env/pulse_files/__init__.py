"""Crash pulses from files: two-column CSV and NHTSA EV5 ASCII test downloads (SPEC section 6).

The pulse type itself, :class:`~brake_env.model.pulse.CrashPulse`, belongs to the model; this
package only turns files into pulses. File pulses have their pre-impact bias removed, can be
filtered with the SAE J211-1 channel frequency class (CFC) filter (:mod:`.conditioning`), and are
re-timed so that t = 0 is impact. Units are SI throughout: s, m/s, m/s^2.

>>> from brake_env.pulse_files import load_pulse
>>> pulse = load_pulse("test.ev5")  # doctest: +SKIP
"""

from brake_env.pulse_files.conditioning import (
    DEFAULT_CFC,
    FILTER_PAD_CFC_PERIODS,
    J211_DESIGN_FACTOR,
    cfc_filter,
)
from brake_env.pulse_files.csv_file import load_csv_pulse
from brake_env.pulse_files.errors import PathLike, PulseFileError
from brake_env.pulse_files.ev5 import (
    DEFAULT_DELTA_V_TOLERANCE,
    INSTRUMENTATION_FIELDS,
    TEST_FIELDS,
    VEHICLE_FIELDS,
    CrushZoneChannelWarning,
    DeltaVWarning,
    load_ev5_pulse,
)
from brake_env.pulse_files.load import load_pulse

__all__ = [
    "DEFAULT_CFC",
    "DEFAULT_DELTA_V_TOLERANCE",
    "FILTER_PAD_CFC_PERIODS",
    "INSTRUMENTATION_FIELDS",
    "J211_DESIGN_FACTOR",
    "TEST_FIELDS",
    "VEHICLE_FIELDS",
    "CrushZoneChannelWarning",
    "DeltaVWarning",
    "PathLike",
    "PulseFileError",
    "cfc_filter",
    "load_csv_pulse",
    "load_ev5_pulse",
    "load_pulse",
]
