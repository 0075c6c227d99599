"""Figures of a trial: the driver in the cabin and the crash time series (SPEC sections 5, 7).

Everything here draws on :class:`matplotlib.figure.Figure` objects created directly (no pyplot),
so it is safe under any backend, in threads, and leaves no global figure state behind::

    result = brake_env.simulate_trial(u, record=True)
    fig = trial_figure(result)
    fig.savefig("trial.png", dpi=120)

The vehicle frame of SPEC section 0 is drawn as is: x forward (to the right), y up, origin at the
floorpan/toepan junction.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure

from brake_env.injury import DORSIFLEXION_INJURY_DEG
from brake_env.model.body import N_COORDS, body_points, segment_points
from brake_env.model.cabin import (
    KNEE_BOLSTER,
    SURF_AX,
    SURF_AY,
    SURF_FRONT_FACE_DEPTH,
    SURF_LENGTH,
    SURF_NX,
    SURF_NY,
    SURF_TX,
    SURF_TY,
    surface_enabled,
    surface_table,
)
from brake_env.model.contacts import (
    EL_GROUP,
    EL_LX,
    EL_LY,
    EL_SEG,
    GROUP_OTHER,
    SEG_HAT,
    SEG_THIGH_L,
    SEG_THIGH_R,
    element_table,
)
from brake_env.params import ModelParams

SURFACE_COLOR = "0.55"
BELT_COLOR = "tab:olive"
PRE_IMPACT_COLOR = "tab:blue"
PEAK_COLOR = "tab:red"
END_COLOR = "tab:purple"

FORCE_SERIES = (
    ("F_RF", "rearfoot force $F_{RF}$", "tab:orange"),
    ("F_AT", "Achilles tendon $F_{AT}$", "tab:green"),
    ("F_CF", "calcaneal force $F_{CF}$", "tab:purple"),
    ("F_AJ", "ankle joint force $F_{AJ}$", "tab:red"),
    ("pedal_force", "pedal force", "tab:blue"),
)
"""(diagnostic name, legend label, colour) of the force panel."""


def _lighter(color: Any, amount: float = 0.55) -> tuple[float, float, float]:
    """``color`` blended toward white by ``amount`` (0 = unchanged, 1 = white)."""
    r, g, b = to_rgb(color)
    return (r + (1 - r) * amount, g + (1 - g) * amount, b + (1 - b) * amount)


def _hat_point(q: np.ndarray, point: tuple[float, float]) -> np.ndarray:
    """World position of a point given in the HAT frame: hip + R(theta_HAT) point."""
    c, s = math.cos(q[2]), math.sin(q[2])
    return np.array([q[0] + c * point[0] - s * point[1], q[1] + s * point[0] + c * point[1]])


def draw_cabin(ax: Axes, params: ModelParams | None = None, color: Any = SURFACE_COLOR,
               label: bool = True) -> list:
    """Draw the floorpan, toepan, seat pan, seat back and the optional restraints that are on
    (knee bolster, steering wheel) as thick grey lines and the belt anchors as markers; returns
    the artists.  A knee bolster that is off is still drawn, thin and dashed, as the line of the
    instrument panel that the crash output ``knee_panel_depth`` measures the knees against."""
    params = params or ModelParams()
    artists = []
    for k, row in enumerate(surface_table(params)):
        ax0, ay0 = row[SURF_AX], row[SURF_AY]
        bx, by = ax0 + row[SURF_TX] * row[SURF_LENGTH], ay0 + row[SURF_TY] * row[SURF_LENGTH]
        if not surface_enabled(params, k):
            if k == KNEE_BOLSTER:
                artists += ax.plot([ax0, bx], [ay0, by], color=color, lw=1.5, linestyle="--",
                                   zorder=1, label="instrument panel (no contact)"
                                   if label else None)
            continue
        artists += ax.plot([ax0, bx], [ay0, by], color=color, lw=6, solid_capstyle="round",
                           zorder=1, label="cabin" if (label and k == 0) else None)
        if row[SURF_FRONT_FACE_DEPTH] > 0.0 and row[SURF_NY] > 0.0:
            # the cushion's front face, down its own line to the floor
            drop = by / row[SURF_NY]
            artists += ax.plot([bx, bx - row[SURF_NX] * drop], [by, 0.0], color=color, lw=3,
                               zorder=1)
    if params.contacts.pedal_pad:
        # the pad's face, square to the sole that it meets flat, drawn along the toepan
        half = 0.5 * params.cabin.pedal_pad_length
        a = math.radians(params.cabin.toepan_angle_deg)
        px, py = params.cabin.pedal_point
        artists += ax.plot([px - half * math.cos(a), px + half * math.cos(a)],
                           [py - half * math.sin(a), py + half * math.sin(a)], color="0.15",
                           lw=4, solid_capstyle="butt", zorder=2,
                           label="brake pedal pad" if label else None)
    belts = params.belts
    xs = [belts.lap_anchor[0], belts.shoulder_anchor[0]]
    ys = [belts.lap_anchor[1], belts.shoulder_anchor[1]]
    artists += ax.plot(xs, ys, linestyle="none", marker="s", markersize=8, color="0.25",
                       zorder=4, label="belt anchors" if label else None)
    return artists


def _seat_contact_points(q: np.ndarray, params: ModelParams, table: np.ndarray,
                         segment: int) -> np.ndarray:
    """World positions (k, 2) of ``segment``'s seat and back contact elements, from the hip
    outward (``table``: the model's own :func:`element_table`)."""
    mine = table[(table[:, EL_SEG] == segment) & (table[:, EL_GROUP] == GROUP_OTHER)]
    mine = mine[np.argsort(np.abs(mine[:, EL_LY]))]
    return body_points(q, mine[:, [EL_SEG, EL_LX, EL_LY]], params)


def draw_posture(ax: Axes, q: np.ndarray, params: ModelParams | None = None,
                 label: str | None = None, color: Any = PRE_IMPACT_COLOR, linestyle: str = "-",
                 lw: float = 2.5) -> list:
    """Draw the stick figure of the generalized coordinates ``q`` (first 9 entries used).

    HAT as a line hip -> shoulder, each leg hip - knee - ankle and the foot as the triangle
    ankle - heel - toe; the passive left leg is drawn lighter and behind the right leg.  Thin
    lines join each segment's seat contact elements (the posterior thigh, the back points):
    the body's surface against the seat, which lies 7 cm below the thigh axis and 20 cm
    behind the HAT line.  Returns the artists.
    """
    params = params or ModelParams()
    q = np.asarray(q, dtype=np.float64)[:N_COORDS]
    pts = segment_points(q, params)
    artists = []
    light = _lighter(color)
    table = element_table(params)
    for seg, ends, col, z in ((SEG_THIGH_L, ("hip", "knee_l"), light, 2),
                              (SEG_THIGH_R, ("hip", "knee_r"), color, 3),
                              (SEG_HAT, ("hip", "shoulder"), color, 3)):
        surface = np.array([pts[ends[0]], *_seat_contact_points(q, params, table, seg),
                            pts[ends[1]]])
        artists += ax.plot(surface[:, 0], surface[:, 1], color=col, lw=lw * 0.4,
                           ls=linestyle, zorder=z)
    for side, col, z in (("l", light, 2), ("r", color, 3)):
        leg = np.array([pts["hip"], pts[f"knee_{side}"], pts[f"ankle_{side}"]])
        foot = np.array([pts[f"ankle_{side}"], pts[f"heel_{side}"], pts[f"toe_{side}"],
                         pts[f"ankle_{side}"]])
        artists += ax.plot(leg[:, 0], leg[:, 1], color=col, lw=lw, ls=linestyle, zorder=z,
                           marker="o", markersize=3.5)
        artists += ax.plot(foot[:, 0], foot[:, 1], color=col, lw=lw * 0.8, ls=linestyle,
                           zorder=z)
    hat = np.array([pts["hip"], pts["shoulder"]])
    artists += ax.plot(hat[:, 0], hat[:, 1], color=color, lw=lw * 1.6, ls=linestyle, zorder=3,
                       marker="o", markersize=4, label=label)
    return artists


def draw_belts(ax: Axes, q: np.ndarray, params: ModelParams | None = None,
               color: Any = BELT_COLOR, linestyle: str = "-", label: str | None = None) -> list:
    """Draw the lap and shoulder belts as straight lines from their vehicle anchors to their body
    points (HAT frame) in posture ``q``; returns the artists."""
    params = params or ModelParams()
    q = np.asarray(q, dtype=np.float64)
    b = params.belts
    artists = []
    for k, (anchor, point) in enumerate(((b.lap_anchor, b.lap_point),
                                         (b.shoulder_anchor, b.shoulder_point))):
        p = _hat_point(q, point)
        artists += ax.plot([anchor[0], p[0]], [anchor[1], p[1]], color=color, lw=1.8,
                           ls=linestyle, zorder=2, label=label if k == 0 else None)
    return artists


def _peak_index(result: Any, time: np.ndarray, f_aj: np.ndarray, start: int) -> int | None:
    """Record index at the time of peak F_AJ (from ``result.peaks`` when the crash finished,
    else the largest finite recorded value)."""
    if len(time) <= start:
        return None
    t_impact = time[start]
    t_peak = result.peaks.get("t_F_AJ") if result.peaks else None
    if t_peak is not None and math.isfinite(t_peak):
        return start + int(np.argmin(np.abs(time[start:] - (t_impact + t_peak))))
    crash = f_aj[start:]
    finite = np.isfinite(crash)
    if not finite.any():
        return None
    return start + int(np.nanargmax(np.where(finite, crash, np.nan)))


def trial_figure(result: Any, params: ModelParams | None = None,
                 figsize: tuple[float, float] = (13.0, 7.0)) -> Figure:
    """Figure of one recorded trial (``simulate_trial(..., record=True)``).

    Left: the cabin with the posture at impact (solid) and at the time of peak ankle joint force
    F_AJ (dashed), each with its belts, and at the end of the crash window (dotted).  Right:
    forces (F_RF, F_AT, F_CF, F_AJ, pedal force) and the right ankle angle against time after
    impact (ms).

    ``params`` must be those the trial was simulated with (default: SPEC.md).  Raises
    ValueError if the result carries no record.
    """
    record = getattr(result, "record", None)
    if record is None:
        raise ValueError("trial_figure needs a recorded trial: simulate with record=True")
    params = params or ModelParams()
    fig = Figure(figsize=figsize, layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.15, 1.0))
    ax_cabin = fig.add_subplot(grid[:, 0])
    ax_force = fig.add_subplot(grid[0, 1])
    ax_angle = fig.add_subplot(grid[1, 1], sharex=ax_force)

    time = np.asarray(record.time)
    state = np.asarray(record.state)
    start = min(int(record.impact_index), len(time))
    crashed = len(time) > start

    # Cabin and postures.
    draw_cabin(ax_cabin, params)
    if crashed:
        q_impact = state[start, :N_COORDS]
        impact_label = "at impact (t = 0)"
    else:
        q_impact = state[-1, :9]
        impact_label = f"end of braking (t = {time[-1]:.2f} s)" if len(time) else "no samples"
    if len(time) and np.all(np.isfinite(q_impact)):
        draw_posture(ax_cabin, q_impact, params, label=impact_label, color=PRE_IMPACT_COLOR)
        if crashed:
            draw_belts(ax_cabin, q_impact, params, label="belts")
    f_aj = np.asarray(record["F_AJ"]) if len(time) else np.zeros(0)
    k_peak = _peak_index(result, time, f_aj, start) if crashed else None
    if k_peak is not None and np.all(np.isfinite(state[k_peak, :9])):
        t_ms = 1e3 * (time[k_peak] - time[start])
        draw_posture(ax_cabin, state[k_peak, :9], params, color=PEAK_COLOR, linestyle="--",
                     label=f"at peak $F_{{AJ}}$ (t = {t_ms:.1f} ms)")
        draw_belts(ax_cabin, state[k_peak, :9], params, linestyle="--")
    last = len(time) - 1
    if crashed and last > start and last != k_peak and np.all(np.isfinite(state[last, :9])):
        # where the body ends up: late motion (a torso still pitching, a pelvis leaving the
        # seat) shows here, not at the force peak
        t_ms = 1e3 * (time[last] - time[start])
        draw_posture(ax_cabin, state[last, :9], params, color=END_COLOR, linestyle=":",
                     label=f"end of the crash window (t = {t_ms:.0f} ms)", lw=2.0)
    ax_cabin.set_aspect("equal", adjustable="datalim")
    ax_cabin.set_xlabel("x, forward (m)")
    ax_cabin.set_ylabel("y, up (m)")
    ax_cabin.set_title("driver in the cabin (vehicle frame)")
    ax_cabin.grid(True, alpha=0.3)
    ax_cabin.legend(loc="upper right", fontsize=8)

    # Time series after impact.
    if crashed:
        t = 1e3 * (time[start:] - time[start])
        for name, label, color in FORCE_SERIES:
            ax_force.plot(t, np.asarray(record[name])[start:], color=color, lw=1.5, label=label)
        ankle = np.degrees(state[start:, 5])
        ax_angle.plot(t, ankle, color="tab:brown", lw=1.5, label="right ankle angle")
        if np.nanmax(np.where(np.isfinite(ankle), ankle, np.nan), initial=-np.inf) > 30.0:
            ax_angle.axhline(DORSIFLEXION_INJURY_DEG, color="0.3", ls=":", lw=1,
                             label=f"{DORSIFLEXION_INJURY_DEG:.0f} deg dorsiflexion")
        if k_peak is not None:
            t_peak = 1e3 * (time[k_peak] - time[start])
            for ax in (ax_force, ax_angle):
                ax.axvline(t_peak, color=PEAK_COLOR, ls="--", lw=0.8)
        # The legend gets a band of its own above the curves: in a fixed corner it hid peaks.
        top = max(float(np.nanmax(np.asarray(record[name])[start:], initial=0.0))
                  for name, _, _ in FORCE_SERIES)
        ax_force.set_ylim(top=1.3 * top if top > 0 else 1.0)
        ax_force.legend(loc="upper center", fontsize=8, ncol=3)
        ax_angle.legend(loc="best", fontsize=8)
    else:
        for ax in (ax_force, ax_angle):
            ax.text(0.5, 0.5, "no crash phase in this record", transform=ax.transAxes,
                    ha="center", va="center", color="0.4")
    ax_force.set_ylabel("force (N)")
    ax_force.set_title("crash: forces on the right foot")
    ax_angle.set_ylabel("ankle angle (deg, dorsiflexion +)")
    ax_angle.set_xlabel("time after impact (ms)")
    for ax in (ax_force, ax_angle):
        ax.grid(True, alpha=0.3)
    ax_force.tick_params(labelbottom=True)

    fig.suptitle(_title(result), fontsize=10)
    return fig


def _title(result: Any) -> str:
    parts = []
    u = getattr(result, "stimulation", None)
    if u is not None:
        parts.append("stimulation " + " ".join(f"{v:.2f}" for v in np.asarray(u)))
    pre = getattr(result, "pre_impact", {}) or {}
    if "pedal_force" in pre:
        parts.append(f"BF {pre['pedal_force']:.0f} N, HD {pre['heel_distance']:.3f} m, "
                     f"knee {pre['knee_angle']:.0f} deg")
        parts.append("accepted" if pre.get("accepted") else
                     "rejected (" + ", ".join(pre.get("rejection_reasons", ())) + ")")
    if getattr(result, "unstable", False):
        parts.append(f"UNSTABLE: {result.status}")
    return " | ".join(parts)


__all__ = ["draw_belts", "draw_cabin", "draw_posture", "trial_figure"]
