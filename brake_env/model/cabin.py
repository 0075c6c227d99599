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
KNEE_BOLSTER = 4
STEERING_WHEEL = 5
SURFACE_NAMES = ("floorpan", "toepan", "seat_pan", "seat_back", "knee_bolster",
                 "steering_wheel")
"""Every cabin surface; the last two are optional restraints that act only when
``contacts.knee_bolster`` / ``contacts.steering_wheel`` are on."""


def surface_enabled(params: ModelParams, k: int) -> bool:
    """Whether surface k takes part in the model (the optional restraints may be off)."""
    if k == KNEE_BOLSTER:
        return params.contacts.knee_bolster
    if k == STEERING_WHEEL:
        return params.contacts.steering_wheel
    return True

SURF_AX = 0
SURF_AY = 1
SURF_TX = 2
SURF_TY = 3
SURF_LENGTH = 4
SURF_NX = 5
SURF_NY = 6
SURF_START_MARGIN = 7
SURF_END_MARGIN = 8
SURF_FRONT_FACE_DEPTH = 9
SURF_COLUMNS = 10


def surface_table(params: ModelParams) -> np.ndarray:
    """(6, SURF_COLUMNS): start point, unit tangent, length, outward unit normal, the margins
    (m) by which the surface acts past its start and end, and the depth (m) below which the
    surface's end is a face of a solid block (the seat pan's front face,
    ``contacts.seat_front_face_depth``; 0 = none), in :data:`SURFACE_NAMES` order.

    An end shared with another surface gets ``cabin.junction_margin``: without it a point just
    beneath a concave corner is past the end of one surface and before the start of the other."""
    ends = [getattr(params.cabin, name) for name in SURFACE_NAMES]
    table = np.zeros((len(SURFACE_NAMES), SURF_COLUMNS))
    for k, name in enumerate(SURFACE_NAMES):
        (ax, ay), (bx, by) = ends[k]
        length = float(np.hypot(bx - ax, by - ay))
        if not length > 0.0:
            raise ValueError(f"cabin.{name} has zero length")
        tx, ty = (bx - ax) / length, (by - ay) / length

        def shared(point: tuple[float, float], k: int = k) -> bool:
            return any(np.allclose(point, end, atol=1e-9) for j, pair in enumerate(ends)
                       if j != k for end in pair)

        margin = params.cabin.junction_margin
        end_margin = margin if shared((bx, by)) else 0.0
        if k == SEAT_BACK:
            end_margin = max(end_margin, params.cabin.seat_back_extension)
        front_face = params.contacts.seat_front_face_depth if k == SEAT_PAN else 0.0
        table[k] = (ax, ay, tx, ty, length, -ty, tx, margin if shared((ax, ay)) else 0.0,
                    end_margin, front_face)
    return table

