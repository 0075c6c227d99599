"""Figures of the random-activation study (SPEC section 8): peaks against the predictors, the
regression risk maps, the quality of the fits and the distributions of the crash kinematics.

Everything draws on :class:`matplotlib.figure.Figure` objects created directly (no pyplot), so it
works under any backend and leaves no global state::

    fig = risk_map_figure("F_CF", [paper_risk_map(), fit(trials)], trials)
    fig.savefig("risk_map_F_CF.png", dpi=110)
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from brake_env.injury import CALCANEAL_FRACTURE_THRESHOLD_N
from brake_env.risk import DOMAIN, OUTPUTS, RiskMap

__all__ = [
    "KUPPA_50_PERCENT_N",
    "PREDICTORS",
    "RISK_MAP_BF",
    "RISK_MAP_HD",
    "RISK_MAP_KA",
    "THRESHOLDS",
    "fit_quality_figure",
    "kinematics_figure",
    "peaks_vs_predictors_figure",
    "risk_map_figure",
]

KUPPA_50_PERCENT_N = 4572.0 / 0.670
"""Ankle axial force (N) of 50 % AIS 2+ risk in Kuppa et al. (2001): 6824 N."""

THRESHOLDS: dict[str, tuple[float, str]] = {
    "F_RF": (CALCANEAL_FRACTURE_THRESHOLD_N, "4000 N (calcaneal fracture)"),
    "F_CF": (CALCANEAL_FRACTURE_THRESHOLD_N, "4000 N (calcaneal fracture)"),
    "F_AJ": (KUPPA_50_PERCENT_N, "6.8 kN (50 % AIS 2+, Kuppa)"),
}
"""Injury reference drawn on each force's plots: (force in N, label)."""

PREDICTORS = (
    ("pedal_force", "BF, brake pedal force (N)"),
    ("heel_distance", "HD, heel distance (m)"),
    ("knee_angle", "KA, knee angle (deg, flexion -)"),
)
FORCE_LABELS = {
    "F_RF": "$F_{RF}$ rearfoot (N)",
    "F_CF": "$F_{CF}$ calcaneal (N)",
    "F_AJ": "$F_{AJ}$ ankle joint (N)",
}
RISK_MAP_BF = (100.0, 1200.0)
RISK_MAP_HD = (0.0, 0.25)
RISK_MAP_KA = (-50.0, -76.0, -100.0)
KA_BAND_DEG = 10.0
"""Trials within this many degrees of a map's knee angle are overlaid on it."""

TITLE_WIDTH = 44
"""Characters per line of a kinematics panel's title (longer labels wrap)."""


def _usable(trials: pd.DataFrame) -> pd.DataFrame:
    """Crashed, stable trials with finite peaks (the rows the forces are summarised over)."""
    keep = trials["crashed"].eq(True) & trials["unstable"].eq(False)
    out = trials.loc[keep]
    finite = np.isfinite(out[list(OUTPUTS)].to_numpy(dtype=float)).all(axis=1)
    return out.loc[finite]


def peaks_vs_predictors_figure(trials: pd.DataFrame,
                               figsize: tuple[float, float] = (12.0, 10.0)) -> Figure:
    """3 x 3 scatter: rows F_RF, F_CF, F_AJ; columns BF, HD, KA (crashed, stable trials).

    The injury reference of each force is a dashed line; points are translucent so that the
    density shows.
    """
    data = _usable(trials)
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(3, 3, sharey="row", sharex="col", squeeze=False)
    alpha = float(np.clip(30.0 / max(len(data), 1) ** 0.5, 0.05, 0.6))
    for i, force in enumerate(OUTPUTS):
        y = data[force].to_numpy(dtype=float)
        level, label = THRESHOLDS[force]
        for j, (column, xlabel) in enumerate(PREDICTORS):
            ax = axes[i, j]
            ax.scatter(data[column].to_numpy(dtype=float), y, s=4, alpha=alpha,
                       color=f"C{i}", edgecolors="none", rasterized=True)
            ax.axhline(level, color="0.15", ls="--", lw=1.0, label=label)
            ax.grid(True, alpha=0.3)
            if i == 2:
                ax.set_xlabel(xlabel)
            if j == 0:
                ax.set_ylabel(FORCE_LABELS[force])
        axes[i, 0].legend(loc="upper left", fontsize=8)
    fig.suptitle(f"Peak crash forces against the pre-impact variables ({len(data)} crashed, "
                 "stable trials)")
    return fig


def risk_map_figure(force: str, maps: Sequence[RiskMap], trials: pd.DataFrame | None = None,
                    titles: Sequence[str] | None = None, ka_levels: Sequence[float] = RISK_MAP_KA,
                    resolution: int = 121,
                    figsize: tuple[float, float] | None = None) -> Figure:
    """Contour maps of the predicted ``force`` over BF (100-1200 N) x HD (0-0.25 m).

    One row per knee angle in ``ka_levels`` (deg), one column per risk map (e.g. the
    publication's and our fit, side by side) on a common colour scale.  The force's injury
    reference is drawn as a thick black contour; regions where the raw prediction is negative
    (reported as 0) are hatched ``//``, points outside the domain of validity ``xx``.  With
    ``trials``, the accepted, crashed trials whose knee angle lies within 10 deg of the row's
    are overlaid, to show where the fit has data.
    """
    if force not in OUTPUTS:
        raise ValueError(f"force must be one of {OUTPUTS}, got {force!r}")
    titles = list(titles) if titles is not None else [m.source for m in maps]
    bf = np.linspace(*RISK_MAP_BF, resolution)
    hd = np.linspace(*RISK_MAP_HD, resolution)
    BF, HD = np.meshgrid(bf, hd)
    preds = [[m.predict(BF, HD, ka) for m in maps] for ka in ka_levels]
    vmax = max(float(np.max(getattr(p, force))) for row in preds for p in row)
    vmax = max(vmax, 1.0)
    level, level_label = THRESHOLDS[force]
    levels = MaxNLocator(nbins=20).tick_values(0.0, vmax)
    norm = Normalize(0.0, float(levels[-1]))
    data = None
    if trials is not None:
        data = _usable(trials)
        data = data.loc[data["accepted"].eq(True)]
    figsize = figsize or (5.2 * len(maps) + 1.2, 3.9 * len(ka_levels))
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(len(ka_levels), len(maps), squeeze=False, sharex=True, sharey=True)
    mappable = None
    for i, ka in enumerate(ka_levels):
        for j, pred in enumerate(preds[i]):
            ax = axes[i, j]
            z = getattr(pred, force)
            mappable = ax.contourf(BF, HD, z, levels=levels, norm=norm, cmap="viridis",
                                   extend="neither")
            if np.nanmin(z) < level < np.nanmax(z):
                cs = ax.contour(BF, HD, z, levels=[level], colors="k", linewidths=2.2)
                ax.clabel(cs, fmt=lambda v: f"{v / 1e3:.1f} kN", fontsize=8)
            negative = pred.negative[force]
            if negative.any():
                ax.contourf(BF, HD, negative.astype(float), levels=[0.5, 1.5], colors="none",
                            hatches=["////"])
                ax.contour(BF, HD, negative.astype(float), levels=[0.5], colors="w",
                           linewidths=0.8)
            if pred.outside_domain.any():
                ax.contourf(BF, HD, pred.outside_domain.astype(float), levels=[0.5, 1.5],
                            colors="none", hatches=["xx"])
            if data is not None and len(data):
                near = data.loc[(data["knee_angle"] - ka).abs() <= KA_BAND_DEG]
                ax.scatter(near["pedal_force"], near["heel_distance"], s=3, color="w",
                           alpha=0.5, edgecolors="none", rasterized=True)
                if len(near) == 0:
                    ax.text(0.5, 0.5, f"no trials within {KA_BAND_DEG:g} deg of this KA",
                            transform=ax.transAxes, ha="center", va="center", fontsize=9,
                            color="w", bbox={"facecolor": "0.2", "alpha": 0.6, "lw": 0})
            ax.set_xlim(*RISK_MAP_BF)
            ax.set_ylim(*RISK_MAP_HD)
            if i == 0:
                ax.set_title(titles[j], fontsize=10)
            if i == len(ka_levels) - 1:
                ax.set_xlabel("BF, brake pedal force (N)")
            if j == 0:
                ax.set_ylabel(f"KA = {ka:g} deg\nHD, heel distance (m)")
    cbar = fig.colorbar(mappable, ax=axes, shrink=0.85)
    cbar.set_label(f"predicted {FORCE_LABELS[force]}")
    cbar.ax.axhline(level, color="k", lw=2)
    handles = [Line2D([], [], color="k", lw=2.2, label=level_label),
               Patch(facecolor="none", edgecolor="0.3", hatch="////",
                     label="raw prediction < 0 (reported as 0)"),
               Patch(facecolor="none", edgecolor="0.3", hatch="xx",
                     label="outside domain of validity")]
    if data is not None:
        handles.append(Line2D([], [], ls="none", marker="o", markersize=3, color="0.6",
                              label=f"our trials, KA within {KA_BAND_DEG:g} deg"))
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8)
    fig.suptitle(f"Risk map: predicted peak {FORCE_LABELS[force]} over BF x HD "
                 f"(domain BF {DOMAIN['BF'][0]:g}-{DOMAIN['BF'][1]:g} N, HD "
                 f"{DOMAIN['HD'][0]:g}-{DOMAIN['HD'][1]:g} m)")
    return fig


def fit_quality_figure(trials: pd.DataFrame, maps: Sequence[RiskMap],
                       titles: Sequence[str] | None = None,
                       figsize: tuple[float, float] | None = None) -> Figure:
    """Simulated against predicted peak force: one row per map, one column per force, on the
    accepted, crashed, stable trials; the diagonal is the perfect prediction."""
    titles = list(titles) if titles is not None else [m.source for m in maps]
    data = _usable(trials)
    data = data.loc[data["accepted"].eq(True)]
    figsize = figsize or (12.0, 3.8 * len(maps))
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(len(maps), len(OUTPUTS), squeeze=False)
    alpha = float(np.clip(30.0 / max(len(data), 1) ** 0.5, 0.05, 0.6))
    for i, m in enumerate(maps):
        pred = m.predict(data["pedal_force"], data["heel_distance"], data["knee_angle"])
        for j, force in enumerate(OUTPUTS):
            ax = axes[i, j]
            y = data[force].to_numpy(dtype=float)
            p = np.asarray(getattr(pred, force))
            ax.scatter(p, y, s=4, alpha=alpha, color=f"C{j}", edgecolors="none",
                       rasterized=True)
            lo = float(min(np.min(p, initial=0.0), np.min(y, initial=0.0)))
            hi = float(max(np.max(p, initial=1.0), np.max(y, initial=1.0)))
            ax.plot([lo, hi], [lo, hi], color="0.2", lw=1)
            ss_res = float(np.sum((y - p) ** 2))
            ss_tot = float(np.sum((y - y.mean()) ** 2)) if len(y) else float("nan")
            r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")
            ax.set_title(f"{titles[i]}: {force}, $r^2$ = {r2:.3f}", fontsize=9)
            ax.set_xlabel("predicted (N)")
            if j == 0:
                ax.set_ylabel("simulated (N)")
            ax.grid(True, alpha=0.3)
    fig.suptitle(f"Eq. 2 predictions against the simulation ({len(data)} accepted, crashed, "
                 "stable trials)")
    return fig


CHECK_COLOR = "tab:green"
BAND_COLOR = "tab:orange"
MAX_BINS = 40


def _shade_ranges(ax: Any, values: np.ndarray, check: tuple[float, float] | None,
                  band: tuple[float, float] | None, log_scale: bool = False) -> None:
    """Histogram of ``values`` with the check range (green) and literature band (orange,
    hatched) shaded; the x limits take in the data and every finite range end.  ``log_scale``:
    logarithmic bins and axis over the positive values (a quantity spread over decades; linear
    when fewer than two distinct positive values remain)."""
    positive = values[values > 0]
    if log_scale and len(positive) and np.ptp(positive) > 0:
        ends = [e for r in (check, band) if r is not None for e in r
                if math.isfinite(e) and e > 0]
        lo = min([float(positive.min())] + ends) / 1.5
        hi = max([float(positive.max())] + ends) * 1.5
        if check is not None:
            ax.axvspan(max(check[0], lo), min(check[1], hi), color=CHECK_COLOR, alpha=0.18, lw=0)
        if band is not None:
            ax.axvspan(max(band[0], lo), min(band[1], hi), facecolor="none",
                       edgecolor=BAND_COLOR, hatch="///", lw=0.8, alpha=0.9)
        ax.hist(positive, bins=np.geomspace(positive.min(), positive.max(), MAX_BINS + 1),
                color="C0", alpha=0.8)
        ax.axvline(float(np.median(positive)), color="0.15", ls="--", lw=1.0)
        ax.set_xscale("log")
        ax.set_xlim(lo, hi)
        ax.grid(True, alpha=0.3)
        return
    ends = [e for r in (check, band) if r is not None for e in r if math.isfinite(e)]
    if check is not None and not math.isfinite(check[0]) and len(values) and values.min() >= 0:
        ends.append(0.0)  # a non-negative quantity below a one-sided bound: show from 0
    lo = min([float(values.min())] + ends) if len(values) else min(ends, default=0.0)
    hi = max([float(values.max())] + ends) if len(values) else max(ends, default=1.0)
    pad = 0.05 * (hi - lo) if hi > lo else 1.0
    lo, hi = lo - pad, hi + pad
    if check is not None:
        ax.axvspan(max(check[0], lo), min(check[1], hi), color=CHECK_COLOR, alpha=0.18, lw=0)
    if band is not None:
        ax.axvspan(max(band[0], lo), min(band[1], hi), facecolor="none", edgecolor=BAND_COLOR,
                   hatch="///", lw=0.8, alpha=0.9)
    if len(values):
        bins: Any = 10
        if np.ptp(values) > 0:
            bins = np.histogram_bin_edges(values, bins="auto")
            bins = bins if len(bins) <= MAX_BINS + 1 else MAX_BINS
        ax.hist(values, bins=bins, color="C0", alpha=0.8)
        ax.axvline(float(np.median(values)), color="0.15", ls="--", lw=1.0)
    else:
        ax.text(0.5, 0.5, "no finite values", transform=ax.transAxes, ha="center",
                va="center")
    ax.set_xlim(lo, hi)
    ax.grid(True, alpha=0.3)


def kinematics_figure(trials: pd.DataFrame, variables: Sequence[Any],
                      achilles_range_n: tuple[float, float] | None = None,
                      figsize: tuple[float, float] | None = None) -> Figure:
    """Histograms of the crash-kinematics outputs over the crashed, stable trials, one panel per
    variable, with the kinematic check's pass range shaded green and the literature range
    hatched orange.

    ``variables`` holds records with the fields of :class:`agents.report.KinematicVariable`
    (``column``, ``label``, ``unit``, ``scale``, ``band``, ``check``, optionally ``log_scale``);
    those whose column the trials lack are skipped.  With ``achilles_range_n`` (N) and an
    ``achilles_force`` column, a last panel shows the braking Achilles tendon force over the
    accepted trials (in kN) with that range as the literature band.
    """
    data = _usable(trials)
    panels = []
    for var in variables:
        if var.column in data:
            v = data[var.column].to_numpy(dtype=float) * var.scale
            panels.append((textwrap.fill(f"{var.label} ({var.unit})", TITLE_WIDTH),
                           v[np.isfinite(v)], var.check, var.band,
                           getattr(var, "log_scale", False)))
    if achilles_range_n is not None and "achilles_force" in trials:
        acc = trials.loc[trials["accepted"].eq(True), "achilles_force"].to_numpy(dtype=float)
        lo, hi = achilles_range_n
        panels.append((f"braking Achilles tendon force, accepted trials (kN)\ntarget range "
                       f"{lo / 1e3:g}-{hi / 1e3:g} kN (SPEC section 10)",
                       acc[np.isfinite(acc)] / 1e3, None, (lo / 1e3, hi / 1e3), False))
    ncols = min(4, max(len(panels), 1))
    nrows = max(1, math.ceil(len(panels) / ncols))
    figsize = figsize or (3.6 * ncols + 0.6, 3.0 * nrows + 0.9)
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax, (title, values, check, band, log_scale) in zip(axes.flat, panels, strict=False):
        _shade_ranges(ax, values, check, band, log_scale)
        if check is not None and len(values):
            inside = float(np.mean((values >= check[0]) & (values <= check[1])))
            title += f"\n{100 * inside:.0f} % in the check range"
        ax.set_title(title, fontsize=9)
        ax.set_ylabel("trials")
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    handles = [Patch(facecolor=CHECK_COLOR, alpha=0.18, label="check range (pass)"),
               Patch(facecolor="none", edgecolor=BAND_COLOR, hatch="///",
                     label="literature range"),
               Line2D([], [], color="0.15", ls="--", lw=1.0, label="median")]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8)
    fig.suptitle(f"Crash kinematics against the literature ({len(data)} crashed, stable "
                 "trials)")
    return fig
