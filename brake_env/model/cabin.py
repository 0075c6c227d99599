"""Cabin geometry (SPEC section 5): the vehicle-frame line segments the body touches.

Each surface is a segment from ``start`` to ``end``; its outward unit normal points to the left of
that direction, into the cabin.  Row layout of the compiled surface table: ``SURF_*`` columns.
"""

from __future__ import annotations

import numpy as np

from brake_env.params import ModelParams

FLOORPAN = 0
TOEPAN = 1
SEAT_PAN = 2
SEAT_BACK = 3
SURFACE_NAMES = ("floorpan", "toepan", "seat_pan", "seat_back")

SURF_AX = 0
SURF_AY = 1
SURF_TX = 2
SURF_TY = 3
SURF_LENGTH = 4
SURF_NX = 5
SURF_NY = 6
SURF_COLUMNS = 7


def surface_table(params: ModelParams) -> np.ndarray:
    """(4, SURF_COLUMNS): start point, unit tangent, length and outward unit normal of every
    surface, in :data:`SURFACE_NAMES` order."""
    table = np.zeros((len(SURFACE_NAMES), SURF_COLUMNS))
    for k, name in enumerate(SURFACE_NAMES):
        (ax, ay), (bx, by) = getattr(params.cabin, name)
        length = float(np.hypot(bx - ax, by - ay))
        if not length > 0.0:
            raise ValueError(f"cabin.{name} has zero length")
        tx, ty = (bx - ax) / length, (by - ay) / length
        table[k] = (ax, ay, tx, ty, length, -ty, tx)
    return table

