"""The driver's drawing (brake_env.plotting): the seat contact surfaces it draws lie where the
independent model puts the contact elements."""

from __future__ import annotations

import numpy as np
from independent_model import L_HAT, L_THIGH, contact_elements, world
from matplotlib.figure import Figure

from brake_env.plotting import draw_posture
from brake_env.simulator.trial import trial_setup


def test_posture_draws_the_seat_contact_surfaces_through_the_elements():
    """Besides the stick figure (hip - shoulder, hip - knee - ankle), one thin line per thigh
    and one behind the HAT pass through every seat and back element: the surface that touches
    the seat is what a reader checks against it, not the bone axes 7-20 cm away."""
    q = trial_setup().seated[:9]
    ax = Figure().add_subplot()
    lw = 2.5
    draw_posture(ax, q, lw=lw)
    thin = [line.get_xydata() for line in ax.get_lines() if line.get_linewidth() == lw * 0.4]
    assert len(thin) == 3
    # The independent layout lists each segment's elements from the hip outward; each line
    # runs hip -> those elements in that order -> knee (thighs) or shoulder (HAT).
    expected = {0: [], 1: [], 4: []}
    for seg, lx, ly, law, _ in contact_elements():
        if law in ("thigh", "back"):
            expected[seg].append(world(q, seg, lx, ly))
    far_end = {0: world(q, 0, 0.0, L_HAT), 1: world(q, 1, 0.0, -L_THIGH),
               4: world(q, 4, 0.0, -L_THIGH)}
    for seg, points in expected.items():
        route = np.array([world(q, 0, 0.0, 0.0), *points, far_end[seg]])
        matches = [line for line in thin
                   if line.shape == route.shape and np.allclose(line, route, atol=1e-9)]
        assert len(matches) == 1, seg


def test_force_legend_sits_above_the_curves():
    """The legend of the force panel gets its own band: every curve stays below the lowest
    edge of the legend box, so no peak is hidden behind it (soleus alone peaks F_AJ at 113 ms,
    where a legend in the upper right used to sit)."""
    from brake_env.plotting import trial_figure
    from brake_env.simulator.trial import simulate_trial

    fig = trial_figure(simulate_trial([0, 0, 0, 0, 0, 1.0], record=True))
    fig.canvas.draw()
    ax = next(a for a in fig.axes if a.get_title().startswith("crash: forces"))
    legend_bottom = ax.transData.inverted().transform(
        ax.get_legend().get_window_extent())[0, 1]
    highest = max(float(np.nanmax(line.get_ydata())) for line in ax.get_lines()
                  if line.get_label().startswith(("rearfoot", "Achilles", "calcaneal", "ankle",
                                                   "pedal")))
    assert highest < legend_bottom
