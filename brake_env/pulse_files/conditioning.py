"""Conditioning of recorded pulses: SAE J211-1 CFC filtering, bias removal and re-timing to impact.

Units: s, and the acceleration's own unit (m/s^2 once a reader has converted it).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import lfilter

from brake_env.pulse_files.errors import PulseFileError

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

PLAUSIBLE_DELTA_V_M_S = (1.0, 40.0)
"""Range of a frontal crash pulse's delta-v (m/s; 3.6-144 km/h) that a loaded file must give:
NHTSA's tests run at 8-90 km/h.  Outside it the file's units are almost surely wrong (time in
ms, m/s^2 read as g) or its sign (x forward: a frontal pulse is negative)."""

MAX_PULSE_DURATION_S = 2.0
"""Longest pulse record accepted (s after impact): crash tests record 0.2-1 s, and the crash
simulation runs for the whole record, so a record in milliseconds read as seconds would run
for minutes."""

# Relative spread of sample intervals accepted as uniform sampling, which the recursive CFC filter
# assumes: wide enough for times printed with a few digits, far below a dropped sample (100 %).
_UNIFORM_STEP_TOLERANCE = 0.01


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
    state for the first padded value (what ``scipy.signal.filtfilt`` does with ``padtype="odd"``,
    here with the steady state in closed form: filtfilt solves for it with LAPACK, whose kernels,
    chosen for the CPU at run time, gave the filtered pulse other last bits on another CPU). Odd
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
    return forward_backward_filter((a0, 2.0 * a0, a0), (1.0, -b1, -b2), x, padlen)


def forward_backward_filter(b: tuple[float, float, float], a: tuple[float, float, float],
                            x: NDArray[np.float64], padlen: int) -> NDArray[np.float64]:
    """``scipy.signal.filtfilt(b, a, x, padtype="odd", padlen=padlen)`` of a 2-pole filter
    (``a[0] == 1``), with the steady state of the filter's delay line in closed form.

    For the transposed direct form of ``lfilter``, the state z of a constant input 1 solves
    (I - C^T) z = b[1:] - a[1:] b[0], C the companion matrix of a: with 2 poles,
    z0 = (B0 + B1) / (1 + a1 + a2) and z1 = B1 - a2 z0.
    """
    if a[0] != 1.0:
        raise ValueError(f"forward_backward_filter: a[0] must be 1, got {a[0]!r}")
    if not 0 <= padlen < x.size:
        raise ValueError(f"forward_backward_filter: padlen must be in [0, {x.size}), "
                         f"got {padlen}")
    b_1 = b[1] - a[1] * b[0]
    b_2 = b[2] - a[2] * b[0]
    z_0 = (b_1 + b_2) / (1.0 + a[1] + a[2])
    steady = np.array([z_0, b_2 - a[2] * z_0])
    start, end = x[0], x[-1]
    extended = np.concatenate((2.0 * start - x[padlen:0:-1], x,
                               2.0 * end - x[-2:-(padlen + 2):-1]))
    forward, _ = lfilter(b, a, extended, zi=steady * extended[0])
    backward, _ = lfilter(b, a, forward[::-1], zi=steady * forward[-1])
    filtered = backward[::-1]
    return filtered[padlen:filtered.size - padlen]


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
        try:
            acceleration = cfc_filter(acceleration, step, filter_cfc)
        except ValueError as exc:
            raise PulseFileError(
                path,
                f"{str(exc).removeprefix('cfc_filter: ')} (a sample every {step:.6g} s: is the "
                "time column in seconds? Crash channels are sampled at 1-20 kHz)",
            ) from None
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


def check_plausible(path: Path, time: NDArray[np.float64],
                    acceleration: NDArray[np.float64], remedy: str = "") -> None:
    """Refuse a conditioned pulse (t = 0 at impact, m/s^2) whose delta-v or duration no frontal
    crash has (:data:`PLAUSIBLE_DELTA_V_M_S`, :data:`MAX_PULSE_DURATION_S`), naming the file,
    the values, the likely mistake and ``remedy`` (a reader's own advice)."""
    from brake_env.model.pulse import integrated_delta_v

    delta_v = integrated_delta_v(time, acceleration)
    duration = float(time[-1])
    low, high = PLAUSIBLE_DELTA_V_M_S
    hint = ("check that time is in seconds and the acceleration units (g or m/s^2), and that a "
            f"frontal crash is negative (x points forward){remedy}; load with "
            "check_plausible=False (--no-pulse-check) to accept it anyway")
    if duration > MAX_PULSE_DURATION_S:
        raise PulseFileError(path, f"the pulse lasts {duration:.6g} s after impact, longer than "
                                   f"any crash record ({MAX_PULSE_DURATION_S:g} s); {hint}")
    if not low <= delta_v <= high:
        raise PulseFileError(
            path, f"delta-v {delta_v:.6g} m/s ({delta_v * 3.6:.6g} km/h) over {duration:.6g} s "
                  f"is outside the range of frontal crashes, {low:g}-{high:g} m/s "
                  f"({low * 3.6:g}-{high * 3.6:g} km/h); {hint}")
