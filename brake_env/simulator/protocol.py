"""The trial protocol (SPEC section 7), defined once for every client: :func:`simulate_trial`,
:func:`simulate_trials`, the baseline study and both environments.

- **Timeline**: relaxed seated phase until ``t_seated`` (2 s), stimulation ramp from the floor to
  the targets until ``t_ramp_end`` (+0.5 s), hold until ``t_impact`` (+0.5 s), crash window of
  pulse duration + ``crash_margin`` (:func:`crash_end_time`).
- **Crash pulse**: resampled on the integrator's uniform grid (:func:`resample_pulse`).
- **Retractor lock**: at impact the belts' rest lengths become the anchor-to-point distances plus
  the slack (:func:`locked_belt_rest_lengths`).
- **Pre-impact variables and acceptance**: BF, HD, hip/knee/ankle angles and HAT COM height at
  impact (with F_AT, the hip's height above the seat pan and the body's kinetic energy, which are
  not criteria), and the three acceptance criteria (:func:`rejection_flags`,
  :func:`pre_impact_variables`).
- **Outputs**: the running peaks of the crash (:data:`~brake_env.simulator.integrator.PEAK_NAMES`,
  :func:`peak_values`) and the flat result row (:func:`result_row`).

:class:`Protocol` is the compiled form of these settings, built once per parameter set by
:func:`compile_protocol`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from brake_env._jit import kernel
from brake_env.model.body import N_COORDS, kinetic_energy, segment_table
from brake_env.model.cabin import SEAT_PAN, SURF_AX, SURF_AY, SURF_NX, SURF_NY, surface_table
from brake_env.model.pulse import CrashPulse
from brake_env.params import INTEGRATION_METHODS, MUSCLE_NAMES, ModelParams
from brake_env.simulator.derivative import (
    BELT_AX,
    BELT_AY,
    BELT_PX,
    BELT_PY,
    D_BF,
    D_CHEST_X,
    D_F_AT,
    D_HAT_HEIGHT,
    D_HD,
    D_HIP_X,
    D_PEDAL_MOMENT,
    N_MUSCLES,
)
from brake_env.simulator.integrator import (
    PEAK_NAMES,
    PK_CHEST_EXCURSION,
    PK_HIP_EXCURSION,
    StepControl,
)

PRE_IMPACT_NAMES = ("pedal_force", "heel_distance", "hip_angle", "knee_angle", "ankle_angle",
                    "hat_com_height", "achilles_force", "hip_seat_height", "kinetic_energy",
                    "pedal_lever_arm")
"""Pre-impact variables: BF (N), HD (m), right hip/knee/ankle angles (deg, clinical convention),
HAT COM height above the seat bight (m), the braking Achilles tendon force F_AT (N), the
height of the hip joint (H-point) above the seat pan's line (m; about 0.05 for a relaxed driver:
the thigh's posterior offset less the cushion's sink) and the body's kinetic energy relative to
the vehicle (J; near 0 for the publication's "stable braking postures", 1 J is the whole body
moving at 0.16 m/s).  The last two are not criteria of the publication: they show the drivers
who pushed themselves up off the seat while the reclining trunk kept their HAT COM under the
0.60 m limit, and those still moving when the crash begins (the pelvis still rising).  Then
the pedal force's lever arm about the right ankle (m, its moment over BF; positive when it
dorsiflexes the foot; NaN without pedal force): the lever against which the calf muscles
brake, since F_AT times their moment arm balances BF times it."""

REJECTION_REASONS = ("pedal_force", "heel_distance", "hat_com_height", "unstable")
"""Why a trial is not accepted: one of the three criteria of SPEC section 7, or a braking phase
that could not be integrated."""

REJECT_PEDAL_FORCE = 1
REJECT_HEEL_DISTANCE = 2
REJECT_HAT_COM_HEIGHT = 4
"""Bits of :func:`rejection_flags`, in :data:`REJECTION_REASONS` order."""

STIMULATION_COLUMNS = tuple(f"u_{name}" for name in MUSCLE_NAMES)

RECORD_MIN_DT = 1e-4
"""Smallest interval (s) between recorded samples of a trial's time series."""

N_BELTS = 2
BELT_STATE_SIZE = 2 * N_BELTS
"""Per-trial belt history: the lap and shoulder rest lengths (m, <= 0 while unlocked), then
their largest stretch so far (m), which the webbing's unloading path starts from."""
"""Lap belt (0) and shoulder belt (1)."""

HIP_R, KNEE_R, ANKLE_R = 3, 4, 5
"""Coordinates of the right hip, knee and ankle angles in q."""


class Protocol(NamedTuple):
    """The protocol of one parameter set, as the compiled kernels read it (times in s)."""

    t_seated: float
    t_ramp_end: float
    t_impact: float
    crash_margin: float
    u_min: float
    """Stimulation floor (relaxed seated stimulation)."""
    pulse_dt: float
    """Sample interval (s) of resampled crash pulses."""
    belt_slack: float
    max_pedal_force: float
    max_heel_distance: float
    max_hat_com_height: float
    seat_pan_line: tuple[float, float, float, float]
    """A point (m) of the seat pan's line and its unit normal into the cabin, vehicle frame."""
    segments: np.ndarray
    """The body's segment table (:func:`~brake_env.model.body.segment_table`), for the
    pre-impact kinetic energy."""
    braking: StepControl
    """Error control before impact."""
    crash: StepControl
    """Error control during the crash (smaller largest step)."""


def absolute_tolerances(params: ModelParams) -> np.ndarray:
    """Per-component absolute tolerances (30,) of the state, from ``params.integrator``."""
    it = params.integrator
    return np.concatenate([np.full(N_COORDS, it.atol_position),
                           np.full(N_COORDS, it.atol_velocity),
                           np.full(N_MUSCLES, it.atol_muscle_length),
                           np.full(N_MUSCLES, it.atol_activation)])


def compile_protocol(params: ModelParams) -> Protocol:
    """The :class:`Protocol` of a parameter set."""
    pr, it = params.protocol, params.integrator
    atol = absolute_tolerances(params)
    method = INTEGRATION_METHODS.index(it.method)
    return Protocol(
        t_seated=float(pr.seated_duration),
        t_ramp_end=float(pr.seated_duration + pr.ramp_duration),
        t_impact=float(pr.impact_time),
        crash_margin=float(pr.crash_margin),
        u_min=float(params.muscles.min_stimulation),
        pulse_dt=float(it.pulse_sample_dt),
        belt_slack=float(params.belts.slack),
        max_pedal_force=float(pr.max_pedal_force),
        max_heel_distance=float(pr.max_heel_distance),
        max_hat_com_height=float(pr.max_hat_com_height),
        seat_pan_line=tuple(float(v) for v in surface_table(params)[
            SEAT_PAN, [SURF_AX, SURF_AY, SURF_NX, SURF_NY]]),
        segments=segment_table(params),
        braking=StepControl(atol, float(it.rtol), float(it.max_step), float(it.min_step),
                            int(it.max_steps), method),
        crash=StepControl(atol, float(it.rtol), float(it.max_step_crash), float(it.min_step),
                          int(it.max_steps), method),
    )


def resample_pulse(pulse: CrashPulse, dt: float) -> np.ndarray:
    """The pulse's acceleration (m/s^2) on the uniform grid k dt, k = 0 .. floor(duration/dt)."""
    n = int(math.floor(pulse.duration / dt)) + 1
    return np.interp(np.arange(n) * dt, pulse.time, pulse.acceleration)


def crash_end_time(t_impact: float, pulse_duration: float, crash_margin: float) -> float:
    """End (s) of the crash window: impact + pulse duration + margin."""
    return t_impact + pulse_duration + crash_margin


@kernel
def locked_belt_rest_lengths(y, belts, slack, out):
    """The belt state (BELT_STATE_SIZE,) into ``out`` when the retractors lock in state y: rest
    lengths = the anchor-to-point distances plus ``slack`` (m), largest stretch 0.  ``belts`` is
    ``CompiledModel.belts``."""
    c = np.cos(y[2])
    s = np.sin(y[2])
    for b in range(N_BELTS):
        lx = belts[b, BELT_PX]
        ly = belts[b, BELT_PY]
        px = y[0] + c * lx - s * ly
        py = y[1] + s * lx + c * ly
        out[b] = math.hypot(belts[b, BELT_AX] - px, belts[b, BELT_AY] - py) + slack
        out[N_BELTS + b] = 0.0


@kernel
def set_excursion_origins(impact_diagnostics, offsets):
    """Peak offsets (N_PEAKS,) that make the tracked hip and chest positions excursions since
    impact (m, forward positive); every other peak is absolute."""
    offsets[:] = 0.0
    offsets[PK_HIP_EXCURSION] = impact_diagnostics[D_HIP_X]
    offsets[PK_CHEST_EXCURSION] = impact_diagnostics[D_CHEST_X]


def belt_rest_lengths(y: np.ndarray, model: Any, slack: float = 0.0) -> np.ndarray:
    """The belt state (BELT_STATE_SIZE,) when the retractors lock in state y (30,) of a
    :class:`~brake_env.simulator.derivative.CompiledModel`: rest lengths (m), then zero stretch."""
    out = np.zeros(BELT_STATE_SIZE)
    locked_belt_rest_lengths(np.ascontiguousarray(y, dtype=np.float64), model.belts,
                             float(slack), out)
    return out


@kernel
def rejection_flags(diag, protocol):
    """Acceptance of a pre-impact state (SPEC section 7): 0 if accepted, else the sum of the
    ``REJECT_*`` bits of the violated criteria (NaN fails every criterion it enters)."""
    flags = 0
    bf = diag[D_BF]
    if not (0.0 <= bf and bf <= protocol.max_pedal_force):
        flags |= REJECT_PEDAL_FORCE
    hd = diag[D_HD]
    if not (0.0 <= hd and hd <= protocol.max_heel_distance):
        flags |= REJECT_HEEL_DISTANCE
    if not diag[D_HAT_HEIGHT] < protocol.max_hat_com_height:
        flags |= REJECT_HAT_COM_HEIGHT
    return flags


def rejection_reasons(flags: int) -> tuple[str, ...]:
    """Names (in :data:`REJECTION_REASONS`) of the bits set in ``flags``."""
    bits = (REJECT_PEDAL_FORCE, REJECT_HEEL_DISTANCE, REJECT_HAT_COM_HEIGHT)
    return tuple(name for name, bit in zip(REJECTION_REASONS[:3], bits, strict=True)
                 if flags & bit)


UNSTABLE_PRE_IMPACT: dict[str, Any] = {"accepted": False, "rejection_reasons": ("unstable",)}
"""Pre-impact record of a trial whose braking phase could not be integrated."""


def _hip_seat_height(y: np.ndarray, seat_pan_line: tuple[float, float, float, float]) -> float:
    ax, ay, nx, ny = seat_pan_line
    return float((y[0] - ax) * nx + (y[1] - ay) * ny)


def pre_impact_variables(diag: np.ndarray, y: np.ndarray, protocol: Protocol) -> dict[str, Any]:
    """Pre-impact variables (:data:`PRE_IMPACT_NAMES`) from the diagnostics and state at impact,
    with the acceptance decision and the reasons for a rejection."""
    flags = rejection_flags(diag, protocol)
    return {
        "pedal_force": float(diag[D_BF]),
        "heel_distance": float(diag[D_HD]),
        "hip_angle": math.degrees(y[HIP_R]),
        "knee_angle": math.degrees(y[KNEE_R]),
        "ankle_angle": math.degrees(y[ANKLE_R]),
        "hat_com_height": float(diag[D_HAT_HEIGHT]),
        "achilles_force": float(diag[D_F_AT]),
        "hip_seat_height": _hip_seat_height(y, protocol.seat_pan_line),
        "kinetic_energy": float(kinetic_energy(y[:N_COORDS], y[N_COORDS:2 * N_COORDS],
                                               protocol.segments)),
        "pedal_lever_arm": (float(diag[D_PEDAL_MOMENT] / diag[D_BF]) if diag[D_BF] > 0.0
                            else math.nan),
        "accepted": flags == 0,
        "rejection_reasons": rejection_reasons(flags),
    }


def peak_values(values: np.ndarray, times: np.ndarray) -> dict[str, float]:
    """Peaks as a dict: ``<name>`` (N or deg) and ``t_<name>`` (s after impact) for each of
    :data:`PEAK_NAMES`."""
    out = {}
    for k, name in enumerate(PEAK_NAMES):
        out[name] = float(values[k])
        out[f"t_{name}"] = float(times[k])
    return out


def result_row(stimulation: np.ndarray, pre_impact: dict[str, Any] | None,
               peaks: dict[str, float], unstable: bool, status: str) -> dict[str, Any]:
    """The flat result row of a trial or episode (columns :func:`result_columns`): stimulation,
    pre-impact variables, acceptance and its reasons, peaks and their times (NaN when the crash
    was not run or failed), ``crashed``, ``unstable``, ``status``."""
    pre = pre_impact or {}
    row: dict[str, Any] = dict(zip(STIMULATION_COLUMNS, np.asarray(stimulation).tolist(),
                                   strict=True))
    for name in PRE_IMPACT_NAMES:
        row[name] = float(pre.get(name, math.nan))
    row["accepted"] = bool(pre.get("accepted", False))
    reasons = pre.get("rejection_reasons", ())
    for reason in REJECTION_REASONS:
        row[f"rejected_{reason}"] = reason in reasons
    for name in PEAK_NAMES:
        row[name] = peaks.get(name, math.nan)
        row[f"t_{name}"] = peaks.get(f"t_{name}", math.nan)
    row["crashed"] = bool(peaks)
    row["unstable"] = bool(unstable)
    row["status"] = status
    return row


def result_columns() -> list[str]:
    """Column order of :func:`result_row` (and of :func:`simulate_trials`)."""
    cols = list(STIMULATION_COLUMNS) + list(PRE_IMPACT_NAMES) + ["accepted"]
    cols += [f"rejected_{r}" for r in REJECTION_REASONS]
    for name in PEAK_NAMES:
        cols += [name, f"t_{name}"]
    return cols + ["crashed", "unstable", "status"]


__all__ = [
    "BELT_STATE_SIZE", "PRE_IMPACT_NAMES", "RECORD_MIN_DT", "REJECTION_REASONS",
    "STIMULATION_COLUMNS", "Protocol", "absolute_tolerances", "belt_rest_lengths",
    "compile_protocol", "crash_end_time", "locked_belt_rest_lengths", "peak_values",
    "pre_impact_variables", "rejection_flags",
    "rejection_reasons", "resample_pulse", "result_columns", "result_row", "set_excursion_origins",
]
