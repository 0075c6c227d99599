"""Crash pulse: the vehicle's longitudinal acceleration during a frontal collision (SPEC section 6).

The model works in the vehicle frame: the contact surfaces stay put and every segment receives the
inertial force ``-m * a_vehicle(t)`` along x. The vehicle frame has x forward (SPEC section 0, the
same as NHTSA's x axis), so a frontal crash is a deceleration and ``acceleration`` is negative.

This module holds the pulse type, :class:`CrashPulse`, and the [default] half-sine stand-in for
NHTSA test 2075. Reading pulses from CSV files and NHTSA EV5 downloads, with bias removal and the
SAE J211-1 CFC filter, lives beside it in :mod:`brake_env.pulse_files`.
Units are SI throughout: s, m/s, m/s^2.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

STANDARD_GRAVITY = 9.80665
"""Standard acceleration of gravity g0 (m/s^2), the factor for data recorded in g."""

DEFAULT_DELTA_V = 61.5 / 3.6
"""[default] Velocity change of the half-sine stand-in pulse (m/s): 61.5 km/h, SPEC section 6."""

DEFAULT_PULSE_DURATION = 0.100
"""[default] Duration of the half-sine stand-in pulse (s), SPEC section 6."""

DEFAULT_HALF_SINE_SAMPLES = 1001
"""Samples of the half-sine pulse; 0.1 ms spacing at the default duration, like NHTSA data."""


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
        return integrated_delta_v(self.time, self.acceleration)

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
    # math.sin, not np.sin: numpy's SIMD sine (AVX-512 builds) rounds differently from the C
    # library's, which would give the same pulse other last bits on another CPU.
    phase = math.pi * time / duration
    acceleration = -(math.pi * delta_v / (2.0 * duration)) * np.array([math.sin(v) for v in phase])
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


def integrated_delta_v(time: ArrayLike, acceleration: ArrayLike) -> float:
    """Velocity change (m/s) of an acceleration record, ``-integral(a dt)`` by the trapezoid rule.

    The one definition of a pulse's delta-v: :attr:`CrashPulse.delta_v` and the file readers
    (:mod:`brake_env.pulse_files`), which report it before the pulse is built, both use it.

    Parameters
    ----------
    time : array_like, shape (n,)
        Sample times (s).
    acceleration : array_like, shape (n,)
        Vehicle acceleration (m/s^2), negative in a frontal crash.

    Returns
    -------
    float
        Delta-v (m/s), positive for a crash.
    """
    return -float(np.trapezoid(acceleration, time))
