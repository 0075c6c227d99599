"""Tests of brake_env.model.pulse (crash pulses) and brake_env.pulse_files (SAE J211 CFC filter,
CSV and NHTSA EV5 readers)."""

from __future__ import annotations

import dataclasses
import json
import math
import pickle
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from brake_env.model.pulse import DEFAULT_DELTA_V, STANDARD_GRAVITY, CrashPulse, half_sine_pulse
from brake_env.pulse_files import (
    CrushZoneChannelWarning,
    DeltaVWarning,
    PulseFileError,
    cfc_filter,
    load_csv_pulse,
    load_ev5_pulse,
    load_pulse,
)

G0 = 9.80665
DT = 1.0e-4  # 10 kHz, a common NHTSA sampling rate


def half_sine(t: np.ndarray, delta_v: float, duration: float) -> np.ndarray:
    """Reference half-sine acceleration (m/s^2), zero outside [0, duration]."""
    inside = (t >= 0.0) & (t <= duration)
    return np.where(inside, -(np.pi * delta_v / (2 * duration)) * np.sin(np.pi * t / duration), 0.0)


def assert_names_file(excinfo: pytest.ExceptionInfo[BaseException], path: Path) -> None:
    assert str(excinfo.value).startswith(str(path))


# --------------------------------------------------------------------------------------- half-sine


def test_default_delta_v_is_61_5_km_h() -> None:
    assert DEFAULT_DELTA_V == 61.5 / 3.6
    assert STANDARD_GRAVITY == G0


def test_half_sine_default_matches_spec() -> None:
    pulse = half_sine_pulse()
    assert pulse.delta_v == pytest.approx(61.5 / 3.6, rel=1e-6)
    assert pulse.delta_v == pytest.approx(17.0833, rel=1e-4)
    # pi * 17.0833 m/s / (2 * 0.100 s) = 268.35 m/s^2 = 27.36 g
    assert pulse.peak_deceleration_g == pytest.approx(math.pi * (61.5 / 3.6) / 0.2 / G0, rel=1e-12)
    assert pulse.peak_deceleration_g == pytest.approx(27.36, abs=0.01)
    assert pulse.duration == pytest.approx(0.100, abs=1e-15)
    assert pulse.time.size == 1001
    assert np.all(pulse.acceleration <= 0.0)
    assert pulse.acceleration[0] == 0.0 and pulse.acceleration[-1] == 0.0
    assert np.argmin(pulse.acceleration) == 500  # peak at T/2


@settings(max_examples=50, deadline=None)
@given(
    delta_v=st.floats(0.5, 40.0),
    duration=st.floats(0.02, 0.3),
    n_samples=st.integers(1001, 4001),
)
def test_half_sine_delta_v_and_shape(delta_v: float, duration: float, n_samples: int) -> None:
    pulse = half_sine_pulse(delta_v, duration, n_samples)
    assert pulse.delta_v == pytest.approx(delta_v, rel=1e-6)
    np.testing.assert_allclose(
        pulse.acceleration,
        half_sine(pulse.time, delta_v, duration),
        rtol=1e-12,
        atol=1e-12 * delta_v / duration,
    )


@pytest.mark.parametrize(
    "kwargs", [{"delta_v": 0.0}, {"delta_v": -17.0}, {"duration": 0.0}, {"n_samples": 2}]
)
def test_half_sine_rejects_bad_arguments(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="half_sine_pulse"):
        half_sine_pulse(**kwargs)


# ------------------------------------------------------------------------------------ CrashPulse


@pytest.mark.parametrize(
    ("time", "accel", "message"),
    [
        ([0.0, 0.1, 0.2], [0.0, -1.0], "differ in length"),
        ([0.0], [0.0], "at least 2 samples"),
        ([0.0, 0.1, 0.1], [0.0, -1.0, 0.0], "strictly increasing"),
        ([0.0, 0.2, 0.1], [0.0, -1.0, 0.0], r"time\[2\]"),
        ([0.01, 0.1], [0.0, -1.0], "start at 0"),
        ([0.0, 0.1], [0.0, np.nan], r"acceleration\[1\] is not finite"),
        ([0.0, np.inf], [0.0, 1.0], r"time\[1\] is not finite"),
        ([[0.0, 0.1]], [[0.0, 1.0]], "1-D"),
        (["a", "b"], [0.0, 1.0], "numeric"),
    ],
)
def test_crash_pulse_validation(time: list, accel: list, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CrashPulse(time=time, acceleration=accel, name="bad")


def test_crash_pulse_is_immutable_copy() -> None:
    t = np.array([0.0, 0.05, 0.1])
    a = np.array([0.0, -100.0, 0.0])
    pulse = CrashPulse(t, a, "tri", {"kind": "test"})
    a[1] = 5.0
    assert pulse.acceleration[1] == -100.0
    with pytest.raises(ValueError):
        pulse.acceleration[1] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        pulse.name = "other"  # type: ignore[misc]
    assert pulse.time.dtype == np.float64


def test_crash_pulse_integrals_and_interpolation() -> None:
    pulse = CrashPulse([0.0, 0.05, 0.1], [0.0, -100.0, 0.0], "tri")
    assert pulse.delta_v == pytest.approx(5.0, rel=1e-14)  # triangle area 0.1 * 100 / 2
    assert pulse.duration == 0.1
    assert pulse.peak_deceleration_g == pytest.approx(100.0 / G0)
    assert pulse.acceleration_at(0.025) == pytest.approx(-50.0)
    assert pulse.acceleration_at(0.05) == -100.0
    assert pulse.acceleration_at(0.0) == 0.0
    # Outside the record the vehicle is unaccelerated, even where the record ends off zero.
    clipped = CrashPulse([0.0, 0.05, 0.1], [-30.0, -100.0, -20.0], "clipped")
    assert clipped.acceleration_at(0.0) == -30.0
    assert clipped.acceleration_at(0.1) == -20.0
    assert clipped.acceleration_at(-1e-9) == 0.0
    assert clipped.acceleration_at(0.1 + 1e-9) == 0.0
    np.testing.assert_array_equal(
        clipped.sampled(0.05, t_end=0.2), [-30.0, -100.0, -20.0, 0.0, 0.0]
    )


def test_sampled_uniform_grid() -> None:
    pulse = half_sine_pulse()
    on_samples = pulse.sampled(1e-4)
    assert on_samples.size == 1001
    np.testing.assert_allclose(on_samples, pulse.acceleration, rtol=0, atol=1e-9)
    coarse = pulse.sampled(0.003, t_end=0.15)
    grid = 0.003 * np.arange(51)
    np.testing.assert_allclose(coarse, half_sine(grid, DEFAULT_DELTA_V, 0.1), rtol=1e-5, atol=1e-3)
    assert np.all(coarse[grid > 0.1] == 0.0)
    # 0.3 / 0.1 evaluates to 2.9999999999999996; the end point must still be on the grid.
    np.testing.assert_array_equal(CrashPulse([0.0, 0.3], [-1.0, -2.0]).sampled(0.1)[-1], -2.0)
    assert CrashPulse([0.0, 0.3], [-1.0, -2.0]).sampled(0.1).size == 4
    with pytest.raises(ValueError, match="dt"):
        pulse.sampled(0.0)
    with pytest.raises(ValueError, match="t_end"):
        pulse.sampled(1e-3, t_end=-1.0)


def test_to_dict_json_round_trip() -> None:
    pulse = half_sine_pulse(12.3, 0.08, 801)
    text = json.dumps(pulse.to_dict())
    back = CrashPulse.from_dict(json.loads(text))
    assert back.name == pulse.name
    assert back.source == pulse.source
    assert np.array_equal(back.time, pulse.time)
    assert np.array_equal(back.acceleration, pulse.acceleration)
    with pytest.raises(ValueError, match="acceleration"):
        CrashPulse.from_dict({"time": [0.0, 1.0]})


# ------------------------------------------------------------------------------------ CFC filter


def rms_gain_and_phase(frequency: float, cfc: float = 60.0) -> tuple[float, float]:
    """Steady-state gain and phase (rad) of cfc_filter for a sinusoid, from a 1 s record."""
    t = np.arange(10001) * DT
    y = cfc_filter(np.sin(2 * np.pi * frequency * t), DT, cfc)
    window = (t >= 0.2) & (t < 0.8)  # whole number of periods for the tested frequencies
    s = np.sin(2 * np.pi * frequency * t[window])
    c = np.cos(2 * np.pi * frequency * t[window])
    in_phase = 2 * np.mean(y[window] * s)
    quadrature = 2 * np.mean(y[window] * c)
    return math.hypot(in_phase, quadrature), math.atan2(quadrature, in_phase)


def j211_double_pass_gain(frequency: float, cfc: float, dt: float) -> float:
    """|H|^2 of the bilinear 2-pole Butterworth designed at 2.0775 CFC (two passes)."""
    wa = math.tan(math.pi * 2.0775 * cfc * dt)
    return 1.0 / (1.0 + (math.tan(math.pi * frequency * dt) / wa) ** 4)


def test_cfc_filter_dc_gain_is_one() -> None:
    x = np.full(3000, 3.7)
    np.testing.assert_allclose(cfc_filter(x, DT, 60), x, rtol=1e-12)


@pytest.mark.parametrize(
    ("frequency", "low_db", "high_db"),
    [
        (10.0, -0.5, 0.5),  # passband, J211 CFC 60 corridor +-0.5 dB
        (60.0, -1.0, 0.5),  # F_H = CFC: +0.5 / -1 dB
        (100.0, -3.5, -2.5),  # F_N = 1.667 CFC: nominal -3 dB
        (300.0, -40.0, -24.0),  # stopband, well below -10 dB
    ],
)
def test_cfc60_frequency_response(frequency: float, low_db: float, high_db: float) -> None:
    gain, phase = rms_gain_and_phase(frequency)
    gain_db = 20 * math.log10(gain)
    assert low_db <= gain_db <= high_db
    # The exact J211 coefficients reproduce the analytic response of the design.
    assert gain == pytest.approx(j211_double_pass_gain(frequency, 60.0, DT), rel=1e-4)
    assert abs(phase) < 1e-4  # phaseless


def test_cfc_class_scales_cutoff() -> None:
    gain_60, _ = rms_gain_and_phase(100.0, cfc=60.0)
    gain_180, _ = rms_gain_and_phase(100.0, cfc=180.0)
    assert gain_60 == pytest.approx(1 / math.sqrt(2), rel=0.02)
    assert gain_180 == pytest.approx(j211_double_pass_gain(100.0, 180.0, DT), rel=1e-4)
    assert gain_180 > 0.99


def test_cfc_filter_ends_carry_no_transient() -> None:
    # A slow signal with a steep ramp at both ends: the odd-reflection padding and steady-state
    # start must pass it unchanged up to the very first and last samples.
    t = np.arange(3000) * DT
    x = 5.0 + 200.0 * t + 30.0 * np.sin(2 * np.pi * 3.0 * t)
    y = cfc_filter(x, DT, 60)
    assert np.max(np.abs(y - x)) < 1e-3 * np.ptp(x)


def test_cfc_filter_zero_phase_on_symmetric_pulse() -> None:
    t = np.arange(1001) * DT
    x = np.exp(-0.5 * ((t - 0.05) / 0.004) ** 2)
    y = cfc_filter(x, DT, 60)
    assert np.argmax(y) == np.argmax(x) == 500
    np.testing.assert_allclose(y, y[::-1], atol=1e-6)
    assert y.max() < x.max()  # it did filter


@pytest.mark.parametrize(("n", "padlen"), [(1000, 50), (10, 9), (5, 0), (300, 299)])
def test_forward_backward_filter_is_scipys_filtfilt(n: int, padlen: int) -> None:
    """The CPU-independent forward-backward pass (closed-form steady state) against scipy's
    ``filtfilt``, which solves for the steady state with LAPACK: the same filter to round-off."""
    from scipy.signal import filtfilt

    from brake_env.pulse_files.conditioning import forward_backward_filter

    x = np.random.default_rng(n).normal(size=n).cumsum()
    b, a = (0.01, 0.02, 0.01), (1.0, -1.7, 0.74)
    reference = filtfilt(b, a, x, padtype="odd", padlen=padlen)
    np.testing.assert_allclose(forward_backward_filter(b, a, x, padlen), reference,
                               rtol=0, atol=1e-13 * np.max(np.abs(reference)))


def test_half_sine_samples_are_the_c_librarys_sine() -> None:
    """Each sample is math.sin of its phase times the amplitude, whatever numpy's SIMD sine
    would give (it rounds differently only on AVX-512 machines, so only there can this test
    tell np.sin from math.sin)."""
    pulse = half_sine_pulse()
    amplitude = math.pi * DEFAULT_DELTA_V / (2.0 * pulse.duration)
    expected = [-amplitude * math.sin(math.pi * t / pulse.duration) for t in pulse.time[:-1]]
    assert pulse.acceleration[:-1].tolist() == expected


@settings(max_examples=30, deadline=None)
@given(duration=st.floats(0.03, 0.2), delta_v=st.floats(1.0, 30.0))
def test_cfc_filter_preserves_delta_v(duration: float, delta_v: float) -> None:
    t = np.arange(-200, 3001) * DT
    a = half_sine(t, delta_v, duration)
    filtered = cfc_filter(a, DT, 60)
    assert -np.trapezoid(filtered, t) == pytest.approx(-np.trapezoid(a, t), rel=1e-4)


@pytest.mark.parametrize(
    ("signal", "dt", "cfc", "message"),
    [
        (np.zeros(100), 1 / 200, 60, "too low"),
        (np.array([0.0, np.nan, 1.0]), DT, 60, "non-finite"),
        (np.zeros(100), 0.0, 60, "dt"),
        (np.zeros(100), DT, -60, "cfc"),
        (np.zeros((10, 2)), DT, 60, "1-D"),
        (np.zeros(1), DT, 60, "at least 2"),
    ],
)
def test_cfc_filter_rejects_bad_input(
    signal: np.ndarray, dt: float, cfc: float, message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        cfc_filter(signal, dt, cfc)


# ------------------------------------------------------------------------------------ CSV reader


def write_csv(path: Path, t: np.ndarray, a: np.ndarray, header: str | None = None) -> Path:
    lines = [] if header is None else [header]
    lines += [f"{ti:.10g},{ai:.9g}" for ti, ai in zip(t, a, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(("units", "scale"), [("g", G0), ("m/s^2", 1.0), ("G", G0)])
@pytest.mark.parametrize("header", [None, "time_s,accel"])
def test_csv_units_and_header(tmp_path: Path, units: str, scale: float, header: str | None) -> None:
    t = np.arange(1001) * DT
    a = half_sine(t, 15.0, 0.1)
    path = write_csv(tmp_path / "pulse.csv", t, a / scale, header)
    pulse = load_csv_pulse(path, units=units)
    np.testing.assert_allclose(pulse.acceleration, a, rtol=1e-7, atol=1e-6)
    assert pulse.delta_v == pytest.approx(15.0, rel=1e-5)
    assert pulse.source["header"] == (None if header is None else ["time_s", "accel"])
    assert pulse.source["file"] == str(path)
    assert pulse.name == "pulse"


@pytest.mark.parametrize(("mistake", "time_scale", "accel_scale", "units", "message"), [
    ("time in ms", 1e3, 1.0, "m/s^2", r"lasts 100 s after impact"),
    ("time in us", 1e-6, 1.0, "m/s^2", r"delta-v 1.5e-05 m/s"),
    ("m/s^2 read as g", 1.0, 1.0, "g", r"\(529\.\d+ km/h\)"),
    ("acceleration x 1e6", 1.0, 1e6, "m/s^2", r"delta-v 1\.5e\+07 m/s"),
    ("sign flipped", 1.0, -1.0, "m/s^2", r"delta-v -15 m/s"),
])
def test_csv_implausible_pulses_are_refused_naming_the_likely_mistake(
        tmp_path: Path, mistake: str, time_scale: float, accel_scale: float, units: str,
        message: str) -> None:
    t = np.arange(1001) * DT
    path = write_csv(tmp_path / "pulse.csv", t * time_scale,
                     half_sine(t, 15.0, 0.1) * accel_scale)
    with pytest.raises(PulseFileError, match=message) as info:
        load_csv_pulse(path, units=units)
    assert str(path) in str(info.value) and "check_plausible=False" in str(info.value)
    # ... unless the user says it is meant
    assert load_csv_pulse(path, units=units, check_plausible=False).time.size == 1001


def test_ev5_implausible_channel_is_refused(tmp_path: Path) -> None:
    header = write_ev5(tmp_path, config="VTV")
    with pytest.raises(PulseFileError, match=r"v01234\.002: delta-v .* outside the range.*"
                                             r"choose another of the channels"):
        load_ev5_pulse(header, channel=2)          # the noise-only channel
    assert load_ev5_pulse(header, channel=2, check_plausible=False).source["curno"] == 2


def test_csv_bias_removal_and_time_shift(tmp_path: Path) -> None:
    t = np.arange(-100, 1001) * DT
    bias = 0.4 * G0
    path = write_csv(tmp_path / "biased.csv", t, (half_sine(t, 15.0, 0.1) + bias) / G0)
    pulse = load_csv_pulse(path, units="g")
    assert pulse.time[0] == 0.0 and pulse.time.size == 1001
    assert pulse.source["bias_removed_m_s2"] == pytest.approx(bias, rel=1e-6)
    assert pulse.source["bias_samples"] == 100
    assert pulse.delta_v == pytest.approx(15.0, rel=1e-5)
    kept = load_csv_pulse(path, units="g", remove_bias=False)
    assert kept.delta_v == pytest.approx(15.0 - bias * 0.1, rel=1e-5)


def test_csv_all_positive_time_shifted_to_impact(tmp_path: Path) -> None:
    t = 0.5 + np.arange(1001) * DT
    path = write_csv(tmp_path / "late.csv", t, half_sine(t - 0.5, 10.0, 0.1), "t,a")
    pulse = load_csv_pulse(path, units="m/s^2")
    assert pulse.time[0] == 0.0
    assert pulse.duration == pytest.approx(0.1, abs=1e-9)
    assert pulse.source["time_shift_s"] == pytest.approx(-0.5)
    assert pulse.source["bias_samples"] == 0


def test_csv_column_selection_and_filter(tmp_path: Path) -> None:
    t = np.arange(-100, 2001) * DT
    a = half_sine(t, 15.0, 0.1) + 20.0 * np.sin(2 * np.pi * 1000 * t)
    rows = enumerate(zip(t, a, strict=True))
    lines = ["index;accel_m_s2;time_s"] + [f"{i};{ai:.17g};{ti:.17g}" for i, (ti, ai) in rows]
    path = tmp_path / "three.csv"
    path.write_text("\n".join(lines))
    pulse = load_csv_pulse(
        path, units="m/s^2", time_column=2, accel_column=1, delimiter=";", filter_cfc=60
    )
    assert pulse.source["cfc"] == 60
    truth = half_sine(pulse.time, 15.0, 0.1)
    assert np.max(np.abs(pulse.acceleration - truth)) < 0.02 * np.max(np.abs(truth))


def test_filter_on_a_time_column_in_ms_names_the_file_and_the_units(tmp_path: Path) -> None:
    """Time written in ms reads as a 10 Hz record, too coarse for CFC 60: a PulseFileError
    naming the file and asking about the time unit, not the filter's own ValueError."""
    t_ms = np.arange(-100, 2001) * DT * 1e3
    a = half_sine(t_ms * 1e-3, 15.0, 0.1)
    path = tmp_path / "ms.csv"
    path.write_text("\n".join(f"{ti:.17g},{ai:.17g}" for ti, ai in zip(t_ms, a, strict=True)))
    with pytest.raises(PulseFileError, match=r"ms\.csv.*too low for CFC 60.*in seconds"):
        load_csv_pulse(path, units="m/s^2", filter_cfc=60)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("0.0,1.0\n", "1 data row"),
        ("time,accel\n", "0 data row"),
        ("0.0,1.0\n0.001,abc\n0.002,1.0\n", "row 2, column 1: non-numeric value 'abc'"),
        ("0.0,1.0\n0.001,\n", "row 2, column 1: non-numeric"),
        ("0.0,1.0\n0.002,2.0\n0.001,3.0\n", "row 3: time .* strictly increasing"),
        ("0.0,1.0\n0.001,nan\n0.002,3.0\n", "row 2, column 1: non-finite value 'nan'"),
        ("t,a\n0.0,1.0\n0.001,2.0,5.0\n", "row 3: 3 column.*expected 2"),
        ("0.0\n0.001\n", "row 1: 1 column"),
        ("0.0,1.0\n\n0.001,2.0\n0.001,2.0\n", "row 4: time"),
    ],
)
def test_csv_malformed(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(PulseFileError, match=message) as excinfo:
        load_csv_pulse(path)
    assert_names_file(excinfo, path)


def test_csv_missing_file_and_unknown_units(tmp_path: Path) -> None:
    missing = tmp_path / "nope.csv"
    with pytest.raises(PulseFileError, match="file not found") as excinfo:
        load_csv_pulse(missing)
    assert_names_file(excinfo, missing)
    path = write_csv(tmp_path / "ok.csv", np.arange(3) * DT, np.zeros(3))
    with pytest.raises(ValueError, match="unknown units 'ft/s'") as excinfo:
        load_csv_pulse(path, units="ft/s")
    assert_names_file(excinfo, path)


def test_pulse_file_error_pickles(tmp_path: Path) -> None:
    error = PulseFileError(tmp_path / "x.csv", "row 3: non-numeric value 'a'")
    copy = pickle.loads(pickle.dumps(error))
    assert str(copy) == str(error) and copy.path == error.path and copy.problem == error.problem


def test_csv_needs_two_post_impact_samples(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "pre.csv", np.array([-0.002, -0.001, 0.0]), np.zeros(3))
    with pytest.raises(PulseFileError, match="1 sample.* t >= 0"):
        load_csv_pulse(path)


# ------------------------------------------------------------------------------------ EV5 reader

SILL_DELTA_V = 16.4  # m/s: 56.3 km/h barrier impact plus ~5 % rebound
SILL_DURATION = 0.09
ENGINE_DELTA_V = 14.0
ENGINE_DURATION = 0.04
BIAS_G = 0.5
CHANNEL_TIME = np.round(np.arange(-200, 2501) * DT, 10)  # -20 ms ... 250 ms

TEST_RECORD = (
    "5|NCAP FRONTAL BARRIER 1992 FORD TAURUS|FORD TAURUS|1992-03-12|TRC|DTNH22-92-C-07001|"
    "TRC9212|NCAP|{config}|CON|DRY|22|ANA|NA|{speed}|0|0|CDC|4|FULL FRONTAL RIGID BARRIER"
)
INSTRUMENTATION = {
    1: "1|1|AC|ENGINE TOP|NA|XG|SEC|G'S|3000|ENDEVCO|1992-02-01|10000|2000|0|-200|2500|0.0001|"
    "AM|OK|",
    2: "1|2|AC|LEFT REAR SILL|NA|YG|SEC|G'S|3000|ENDEVCO|1992-02-01|10000|200|0|-200|2500|"
    "0.0001|AM|OK|",
    3: "1|3|LC|DRIVER SEAT BELT|SHOULDER|XG|SEC|NWT|3000|DENTON|1992-02-01|10000|20000|0|-200|"
    "2500|0.0001|AM|OK|",
    4: "1|4|AC|RIGHT REAR SILL|NA|XG|SEC|{units}|3000|ENDEVCO|1992-02-01|10000|200|0|-200|2500|"
    "0.0001|AM|OK|",
}


def sill_truth(t: np.ndarray) -> np.ndarray:
    return half_sine(t, SILL_DELTA_V, SILL_DURATION)


def channel_signals() -> dict[int, np.ndarray]:
    """Channel values in G's: offset and high-frequency noise as in a raw crash recording."""
    rng = np.random.default_rng(2075)
    t = CHANNEL_TIME

    def noise(amplitude: float) -> np.ndarray:
        ringing = 3.0 * amplitude * np.sin(2 * np.pi * 800.0 * t + 0.3)
        return ringing + amplitude * rng.standard_normal(t.size)

    return {
        1: half_sine(t, ENGINE_DELTA_V, ENGINE_DURATION) / G0 - 0.2 + noise(2.0),
        2: 0.1 + noise(0.2),
        3: np.clip(-200.0 * sill_truth(t), 0.0, None),
        4: sill_truth(t) / G0 + BIAS_G + noise(0.3),
    }


def write_ev5(
    directory: Path,
    *,
    name: str = "v01234",
    config: str = "VTB",
    speed: str = "56.3",
    sill_units: str = "G'S",
    instrumentation: dict[int, str] | None = None,
    with_instrumentation: bool = True,
) -> Path:
    """A small but complete EV5 download: header NAME.EV5 and channel files NAME.001 ..."""
    records = dict(INSTRUMENTATION) if instrumentation is None else instrumentation
    lines = [
        "----- EV5 -----",
        "EV5|NHTSA VEHICLE CRASH TEST DATA|ASCII|",
        "-------- TEST --------",
        TEST_RECORD.format(config=config, speed=speed),
        "----- VEHICLE -----",
        "1|FORD|TAURUS|1992|LX|4D|1WT89|1550|FWD|TRANSVERSE|V6|",
        "---- OCCUPANT ----",
        "1|01|H3|50M|78|DRIVER|",
        "----- RESTRAINT -----",
        "1|01|BELT|3PT|DRIVER|",
    ]
    if with_instrumentation:
        lines.append("------------- INSTRUMENTATION -------------")
        lines += [record.format(units=sill_units) for record in records.values()]
    lines.append("----- END -----")
    header = directory / f"{name}.EV5"
    header.write_text("\n".join(lines) + "\n")
    signals = channel_signals()
    si_scale = G0 if sill_units.startswith("M") else 1.0
    for curno in records:
        # Channels beyond the standard four record the sill pulse.
        values = signals[curno] if curno in (1, 2, 3) else signals[4] * si_scale
        rows = (f"{t:15.7E}{v:15.6E}" for t, v in zip(CHANNEL_TIME, values, strict=True))
        (directory / f"{name}.{curno:03d}").write_text("\n".join(rows) + "\n")
    return header


def test_ev5_selects_rear_sill_and_conditions_pulse(tmp_path: Path) -> None:
    header = write_ev5(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a plausible pulse must not warn
        pulse = load_ev5_pulse(header)
    source = pulse.source
    assert source["curno"] == 4
    assert source["senloc"] == "RIGHT REAR SILL"
    assert source["channel_file"] == str(tmp_path / "v01234.004")
    assert source["candidate_curnos"] == [4, 1]
    assert source["unit_scale_m_s2"] == G0
    assert source["cfc"] == 60
    assert source["bias_samples"] == 200
    assert source["bias_removed_m_s2"] == pytest.approx(BIAS_G * G0, abs=0.05 * G0)
    assert source["delta_v_check"] == "ok"
    assert source["test"]["CLSSPD"] == "56.3"
    assert source["vehicle"] == {"VEHNO": "1", "MAKE": "FORD", "MODEL": "TAURUS", "YEAR": "1992"}
    json.dumps(pulse.to_dict())
    assert pulse.time[0] == 0.0 and pulse.time.size == 2501
    assert pulse.delta_v == pytest.approx(SILL_DELTA_V, rel=0.02)
    assert pulse.delta_v == pytest.approx(source["delta_v_m_s"], rel=1e-12)
    # Units converted and noise filtered: close to the true pulse, negative (frontal crash).
    truth = sill_truth(pulse.time)
    assert pulse.peak_deceleration_g == pytest.approx(np.max(-truth) / G0, rel=0.05)
    assert np.sqrt(np.mean((pulse.acceleration - truth) ** 2)) < 0.1 * G0
    assert abs(np.mean(pulse.acceleration[pulse.time > 0.15])) < 0.05 * G0


def test_ev5_si_units_give_same_pulse(tmp_path: Path) -> None:
    in_g = load_ev5_pulse(write_ev5(tmp_path, name="in_g"))
    in_si = load_ev5_pulse(write_ev5(tmp_path, name="in_si", sill_units="M/SEC**2"))
    assert in_si.source["unit_scale_m_s2"] == 1.0
    np.testing.assert_allclose(in_si.acceleration, in_g.acceleration, rtol=1e-5, atol=1e-3)


def test_ev5_channel_override(tmp_path: Path) -> None:
    header = write_ev5(tmp_path, config="VTV")
    pulse = load_ev5_pulse(header, channel=1)
    assert pulse.source["curno"] == 1
    assert pulse.source["senloc"] == "ENGINE TOP"
    assert pulse.delta_v == pytest.approx(ENGINE_DELTA_V, rel=0.05)
    assert pulse.source["delta_v_check"].startswith("skipped")
    with pytest.raises(PulseFileError, match="not an accelerometer") as excinfo:
        load_ev5_pulse(header, channel=3)
    assert_names_file(excinfo, header)
    with pytest.raises(PulseFileError, match="no channel with CURNO 9"):
        load_ev5_pulse(header, channel=9)


@pytest.mark.parametrize(
    ("locations", "expected"),
    [
        ({1: "ENGINE TOP", 2: "VEHICLE CG", 3: "REAR SEAT CROSSMEMBER"}, 3),
        ({1: "ENGINE TOP", 2: "C.G.", 3: "LEFT FRONT BUMPER"}, 2),
        ({1: "RADIATOR", 2: "LEFT FRONT FLOOR PAN", 3: "LEFT REAR SILL"}, 3),
        ({1: "RIGHT REAR SILL", 2: "LEFT REAR SILL", 3: "VEHICLE CG"}, 1),
        ({1: "ENGINE CROSSMEMBER", 2: "VEHICLE CG"}, 2),
        ({1: "STEERING COLUMN", 2: "VEHICLE CG"}, 2),
        ({1: "LEFT FRONT BUMPER", 2: "STEERING COLUMN"}, 2),
    ],
)
def test_ev5_location_preference(tmp_path: Path, locations: dict[int, str], expected: int) -> None:
    records = {
        curno: INSTRUMENTATION[4].replace("1|4|", f"1|{curno}|").replace("RIGHT REAR SILL", loc)
        for curno, loc in locations.items()
    }
    header = write_ev5(tmp_path, instrumentation=records, config="VTV")
    # the choice of channel only: most of these synthetic channels are not plausible pulses
    assert load_ev5_pulse(header, check_plausible=False).source["curno"] == expected


def test_ev5_crush_zone_channel_is_used_with_a_warning(tmp_path: Path) -> None:
    """A sill record with its location fields lost leaves only the engine and bumper
    accelerometers: the engine's is used, with a warning naming every channel, and an explicit
    channel choice does not warn."""
    records = {1: INSTRUMENTATION[1],
               4: INSTRUMENTATION[4].replace("RIGHT REAR SILL", "LEFT FRONT BUMPER")}
    header = write_ev5(tmp_path, instrumentation=records, config="VTV")
    with pytest.warns(CrushZoneChannelWarning, match=r"crush zone.*CURNO 1.*channel=CURNO"):
        pulse = load_ev5_pulse(header, check_plausible=False)
    assert pulse.source["curno"] == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", CrushZoneChannelWarning)
        load_ev5_pulse(header, channel=1, check_plausible=False)


def test_ev5_delta_v_mismatch_warns(tmp_path: Path) -> None:
    header = write_ev5(tmp_path, speed="30.0")
    with pytest.warns(DeltaVWarning, match=r"CLSSPD 30 km/h") as record:
        pulse = load_ev5_pulse(header)
    assert str(header) in str(record[0].message)
    assert pulse.source["delta_v_check"] == "mismatch"
    with pytest.warns(DeltaVWarning, match="expected_delta_v argument"):
        load_ev5_pulse(header, expected_delta_v=10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_ev5_pulse(header, expected_delta_v=SILL_DELTA_V)
        # Vehicle-to-vehicle: the closing speed is not the vehicle's delta-v, so no check.
        vtv = load_ev5_pulse(write_ev5(tmp_path, name="vtv", config="VTV", speed="30.0"))
    assert "vehicle-to-barrier" in vtv.source["delta_v_check"]


def test_ev5_missing_channel_file(tmp_path: Path) -> None:
    header = write_ev5(tmp_path)
    (tmp_path / "v01234.004").unlink()
    with pytest.raises(PulseFileError, match="channel file not found") as excinfo:
        load_ev5_pulse(header)
    assert_names_file(excinfo, tmp_path / "v01234.004")
    assert str(header) in str(excinfo.value)


def test_ev5_no_longitudinal_accelerometer(tmp_path: Path) -> None:
    records = {curno: INSTRUMENTATION[curno] for curno in (2, 3)}
    header = write_ev5(tmp_path, instrumentation=records)
    with pytest.raises(PulseFileError, match="no accelerometer channel") as excinfo:
        load_ev5_pulse(header)
    assert_names_file(excinfo, header)
    assert "CURNO 2 (VEHNO 1, SENTYP AC, LEFT REAR SILL / NA, AXIS YG)" in str(excinfo.value)
    assert "CURNO 3" in str(excinfo.value)
    with pytest.raises(PulseFileError, match="VEHNO 2"):
        load_ev5_pulse(write_ev5(tmp_path, name="v2"), vehicle=2)


def test_ev5_garbage_number(tmp_path: Path) -> None:
    header = write_ev5(tmp_path)
    channel = tmp_path / "v01234.004"
    lines = channel.read_text().splitlines()
    lines[10] = "  1.0000000E-03   -1.2O0000E+00"
    channel.write_text("\n".join(lines))
    with pytest.raises(PulseFileError, match="line 11: non-numeric value") as excinfo:
        load_ev5_pulse(header)
    assert_names_file(excinfo, channel)


@pytest.mark.parametrize(
    ("replacement", "message"),
    [
        ("1.0E-03", "line 11: expected 2 columns"),
        ("1.0E-03 nan", "line 11: non-finite"),
        ("-1.0E+00 0.0", "line 11: time .* strictly increasing"),
    ],
)
def test_ev5_malformed_channel_lines(tmp_path: Path, replacement: str, message: str) -> None:
    header = write_ev5(tmp_path)
    channel = tmp_path / "v01234.004"
    lines = channel.read_text().splitlines()
    lines[10] = replacement
    channel.write_text("\n".join(lines))
    with pytest.raises(PulseFileError, match=message) as excinfo:
        load_ev5_pulse(header)
    assert_names_file(excinfo, channel)


def test_ev5_non_uniform_sampling(tmp_path: Path) -> None:
    header = write_ev5(tmp_path)
    channel = tmp_path / "v01234.004"
    lines = channel.read_text().splitlines()
    channel.write_text("\n".join(lines[:10] + lines[11:]))  # a dropped sample
    with pytest.raises(PulseFileError, match="not uniform") as excinfo:
        load_ev5_pulse(header)
    assert_names_file(excinfo, channel)
    assert load_ev5_pulse(header, filter_cfc=None).source["cfc"] is None


def test_ev5_time_units_must_be_seconds(tmp_path: Path) -> None:
    records = {4: INSTRUMENTATION[4].replace("|XG|SEC|", "|XG|MSEC|")}
    header = write_ev5(tmp_path, instrumentation=records)
    with pytest.raises(PulseFileError, match="XUNITS 'MSEC'") as excinfo:
        load_ev5_pulse(header)
    assert_names_file(excinfo, header)


def test_ev5_too_few_samples(tmp_path: Path) -> None:
    header = write_ev5(tmp_path)
    channel = tmp_path / "v01234.004"
    channel.write_text("  0.0000000E+00   -1.000000E+00\n")
    with pytest.raises(PulseFileError, match="1 sample") as excinfo:
        load_ev5_pulse(header)
    assert_names_file(excinfo, channel)


def test_ev5_missing_instrumentation(tmp_path: Path) -> None:
    header = write_ev5(tmp_path, with_instrumentation=False)
    with pytest.raises(PulseFileError, match="no INSTRUMENTATION section") as excinfo:
        load_ev5_pulse(header)
    assert_names_file(excinfo, header)
    assert "TEST" in str(excinfo.value)


def test_ev5_malformed_record(tmp_path: Path) -> None:
    header = write_ev5(tmp_path, instrumentation={4: INSTRUMENTATION[4], 5: "1|5|AC|SILL"})
    with pytest.raises(PulseFileError, match="line 13: malformed INSTRUMENTATION") as excinfo:
        load_ev5_pulse(header)
    assert_names_file(excinfo, header)
    bad_curno = INSTRUMENTATION[4].replace("1|4|", "1|X4|")
    header = write_ev5(tmp_path, name="curno", instrumentation={4: bad_curno})
    with pytest.raises(PulseFileError, match="line 12: .*must be integers"):
        load_ev5_pulse(header)


def test_ev5_unknown_units(tmp_path: Path) -> None:
    header = write_ev5(tmp_path, sill_units="FT/S**2")
    with pytest.raises(PulseFileError, match="YUNITS 'FT/S\\*\\*2'") as excinfo:
        load_ev5_pulse(header)
    assert_names_file(excinfo, header)


def test_ev5_missing_header(tmp_path: Path) -> None:
    with pytest.raises(PulseFileError, match="file not found"):
        load_ev5_pulse(tmp_path / "absent.EV5")


# ------------------------------------------------------------------------------------ dispatcher


def test_load_pulse_dispatch(tmp_path: Path) -> None:
    t = np.arange(1001) * DT
    csv_path = write_csv(tmp_path / "PULSE.CSV", t, half_sine(t, 15.0, 0.1) / G0)
    assert load_pulse(csv_path, units="g").source["format"] == "csv"
    header = write_ev5(tmp_path)
    ev5 = load_pulse(header.rename(tmp_path / "v01234.ev5"))
    assert ev5.source["format"] == "NHTSA EV5"
    other = tmp_path / "pulse.txt"
    other.write_text("0 0\n")
    with pytest.raises(PulseFileError, match="unsupported pulse file type '.txt'") as excinfo:
        load_pulse(other)
    assert_names_file(excinfo, other)
