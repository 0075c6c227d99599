"""The action space of both environments: six muscle stimulations."""

from __future__ import annotations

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
    a = a.astype(np.float64, copy=False)
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape} (one value per muscle: "
                         f"{', '.join(MUSCLE_NAMES)}), got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite, got {a.tolist()}")
    # The ufuncs rather than np.clip: a single environment's step is short enough that
    # np.clip's dispatch costs a tenth of it.
    stimulation = np.maximum(a, 0.0) if raw_stimulation else np.maximum((a + 1.0) * 0.5, 0.0)
    return np.minimum(stimulation, 1.0, out=stimulation)


__all__ = ["action_space", "to_stimulation"]
