"""The action space of both environments: six muscle stimulations."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from brake_env.params import MUSCLE_NAMES
from brake_env.simulator.derivative import N_MUSCLES


def action_space(raw_stimulation: bool) -> spaces.Box:
    """``Box(-1, 1, (6,))`` (``Box(0, 1, (6,))`` for raw stimulations), float32."""
    low = 0.0 if raw_stimulation else -1.0
    return spaces.Box(low, 1.0, (N_MUSCLES,), np.float32)


def to_stimulation(action: Any, raw_stimulation: bool, batch_shape: tuple[int, ...] = ()
                   ) -> np.ndarray:
    """Validate actions and map them to stimulations in [0, 1] (float64).

    ``(a + 1) / 2`` for the default [-1, 1] box, identity for the raw box; finite values outside
    the box are clipped.  Raises ValueError for a wrong shape or non-finite or non-numeric
    entries.
    """
    shape = (*batch_shape, N_MUSCLES)
    try:
        a = np.asarray(action)
    except (TypeError, ValueError):
        a = np.empty(0, dtype=object)
    # Real numbers only: numpy would read "0.1", True or 0.1+2j as numbers.
    if a.dtype.kind not in "fiu":
        raise ValueError(f"action must be an array of shape {shape} of real numbers "
                         f"(stimulations of {', '.join(MUSCLE_NAMES)}), got {action!r}")
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape} (one value per muscle: "
                         f"{', '.join(MUSCLE_NAMES)}), got shape {a.shape}")
    if not batch_shape:
        # One action: six Python floats are cheaper than four ufunc calls, which cost a
        # single environment's step a twentieth of its time.  Same IEEE arithmetic, same bits.
        values = a.tolist()
        if not all(map(math.isfinite, values)):
            raise ValueError(f"action must be finite, got {values}")
        if not raw_stimulation:
            values = [(x + 1.0) * 0.5 for x in values]
        return np.array([0.0 if x <= 0.0 else 1.0 if x >= 1.0 else x for x in values])
    a = a.astype(np.float64, copy=False)
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite, got {a.tolist()}")
    # The ufuncs rather than np.clip, whose dispatch costs twice as much.
    stimulation = np.maximum(a, 0.0) if raw_stimulation else np.maximum((a + 1.0) * 0.5, 0.0)
    return np.minimum(stimulation, 1.0, out=stimulation)


__all__ = ["action_space", "to_stimulation"]
