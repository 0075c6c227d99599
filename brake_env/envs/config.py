"""The configuration records of the environments: one frozen, validated dataclass per
environment holding every constructor option (not the model parameters or the pulse, which
have records of their own), with a JSON round trip and a stable hash, like
:class:`~brake_env.params.ModelParams`.

>>> cfg = CrashConfig(neural_delay=0.02)
>>> CrashConfig.from_json(cfg.to_json()) == cfg
True
>>> CrashConfig(neural_delay=-1.0)
Traceback (most recent call last):
...
ValueError: CrashConfig.neural_delay must lie in [0.0, 1.0], got -1.0
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import numbers
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from brake_env.envs.rewards import CRASH_WEIGHT_DEFAULTS, POSTURE_WEIGHT_DEFAULTS
from brake_env.model.pulse import DEFAULT_DELTA_V
from brake_env.params import whole_number

DEFAULT_TARGET_PEDAL_FORCE = 400.0
"""Target brake pedal force (N) of both environments."""
DEFAULT_TARGET_PEDAL_FORCE_RANGE = (200.0, 800.0)
"""Range (N) of the target pedal force when the context is randomized."""
DEFAULT_DELTA_V_RANGE = (40.0 / 3.6, 70.0 / 3.6)
"""Range (m/s) of the half-sine pulse's velocity change when the context is randomized."""
DEFAULT_PULSE_DURATION_RANGE = (0.08, 0.12)
"""Range (s) of the half-sine pulse's duration when the context is randomized."""
MAX_TARGET_PEDAL_FORCE = 2000.0
"""Largest accepted target pedal force (N)."""
MAX_DELTA_V = 2.0 * DEFAULT_DELTA_V
"""Largest accepted pulse velocity change (m/s) of a context (2 x 61.5 km/h)."""
MAX_PULSE_DURATION = 0.3
"""Longest accepted pulse duration (s) of a context."""
MAX_WEIGHT = 1e9
"""Largest accepted reward weight."""

DEFAULT_CONTROL_FREQUENCY = 100.0
"""Control steps per second (Hz) of BrakeCrash-v0."""
DEFAULT_NEURAL_DELAY = 0.030
"""Delay (s) between an action and its arrival at the muscles."""
DEFAULT_TIME_TO_IMPACT_RANGE = (0.5, 1.5)
"""Range (s after braking onset) of the uniformly drawn impact time."""
MAX_TIME_TO_IMPACT = 5.0
"""Latest accepted impact time (s after braking onset)."""
DEFAULT_RENDER_CRASH_SUBSTEPS = 10
"""Frames per control step during the crash with ``render_mode="rgb_array_list"``."""


def _real(value: Any) -> float:
    """A real number (a 0-d real array too) as a float; TypeError for anything else (True,
    "600" and 1j included, which ``float`` would take or half-take)."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "fiu":
        return float(value)
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise TypeError(value)
    return float(value)


def check_number(name: str, value: Any, low: float, high: float, *, open_low: bool = False
                 ) -> float:
    """``value`` as a float in [low, high] (or (low, high]); ValueError naming ``name``."""
    try:
        v = _real(value)
    except TypeError as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc
    ok = math.isfinite(v) and (low < v if open_low else low <= v) and v <= high
    if not ok:
        bound = "(" if open_low else "["
        raise ValueError(f"{name} must lie in {bound}{low}, {high}], got {value!r}")
    return v


def check_range(name: str, value: Any, low: float, high: float) -> tuple[float, float]:
    """``value`` as a (low, high) pair within [low, high]; ValueError naming ``name``."""
    try:
        a, b = (_real(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a (low, high) pair of numbers, got {value!r}") from exc
    if not (math.isfinite(a) and math.isfinite(b) and low <= a <= b <= high):
        raise ValueError(f"{name} must satisfy {low} <= low <= high <= {high}, got {(a, b)!r}")
    return a, b


def _check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


@dataclass(frozen=True)
class _EnvConfig:
    """Shared fields, validation and serialisation of the environment configurations."""

    ENV_ID: ClassVar[str] = ""
    target_pedal_force: float = DEFAULT_TARGET_PEDAL_FORCE
    randomize_context: bool = False
    target_pedal_force_range: tuple[float, float] = DEFAULT_TARGET_PEDAL_FORCE_RANGE
    delta_v_range: tuple[float, float] = DEFAULT_DELTA_V_RANGE
    pulse_duration_range: tuple[float, float] = DEFAULT_PULSE_DURATION_RANGE
    raw_stimulation: bool = False

    def __post_init__(self) -> None:
        checked = self._checked()
        for name, value in checked.items():
            object.__setattr__(self, name, value)

    def _checked(self) -> dict[str, Any]:
        cls = type(self).__name__

        def path(name: str) -> str:
            return f"{cls}.{name}"

        out: dict[str, Any] = {
            "target_pedal_force": check_number(path("target_pedal_force"),
                                               self.target_pedal_force, 0.0,
                                               MAX_TARGET_PEDAL_FORCE),
            "randomize_context": _check_bool(path("randomize_context"), self.randomize_context),
            "target_pedal_force_range": check_range(path("target_pedal_force_range"),
                                                    self.target_pedal_force_range, 0.0,
                                                    MAX_TARGET_PEDAL_FORCE),
            "delta_v_range": check_range(path("delta_v_range"), self.delta_v_range, 1e-3,
                                         MAX_DELTA_V),
            "pulse_duration_range": check_range(path("pulse_duration_range"),
                                                self.pulse_duration_range, 1e-3,
                                                MAX_PULSE_DURATION),
            "raw_stimulation": _check_bool(path("raw_stimulation"), self.raw_stimulation),
        }
        for name in self.weight_names():
            out[name] = check_number(path(name), getattr(self, name), 0.0, MAX_WEIGHT)
        return out

    @classmethod
    def weight_names(cls) -> tuple[str, ...]:
        """The reward-weight fields (see :mod:`brake_env.envs.rewards`)."""
        return tuple(f.name for f in dataclasses.fields(cls)
                     if f.name.endswith("_weight") or f.name == "unstable_penalty")

    @property
    def weights(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in self.weight_names()}

    @classmethod
    def from_options(cls, config: _EnvConfig | None = None, **options: Any) -> Any:
        """``config`` (default: the defaults) with ``options`` replaced; unknown names raise
        a ValueError that lists the valid ones."""
        base = config if config is not None else cls()
        if not isinstance(base, cls):
            raise TypeError(f"config must be a {cls.__name__}, got {type(base).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(f"{cls.ENV_ID} has no option(s) {unknown}; the options are "
                             f"{sorted(known)} (plus params, pulse, render_mode, num_threads, "
                             "version)")
        return dataclasses.replace(base, **options) if options else base

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        if not isinstance(data, dict):
            raise ValueError(f"{cls.__name__}: expected an object, got {type(data).__name__}")
        return cls.from_options(None, **{k: tuple(v) if isinstance(v, list) else v
                                         for k, v in data.items()})

    @classmethod
    def from_json(cls, text: str) -> Any:
        return cls.from_dict(json.loads(text))

    @property
    def hash(self) -> str:
        """Stable 16-hex-digit digest of the canonical JSON."""
        canonical = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class PostureConfig(_EnvConfig):
    """Options of BrakePosture-v0 (see the environment's docstring for their meaning)."""

    ENV_ID: ClassVar[str] = "BrakePosture-v0"
    calcaneal_weight: float = POSTURE_WEIGHT_DEFAULTS["calcaneal_weight"]
    ankle_weight: float = POSTURE_WEIGHT_DEFAULTS["ankle_weight"]
    braking_weight: float = POSTURE_WEIGHT_DEFAULTS["braking_weight"]
    posture_weight: float = POSTURE_WEIGHT_DEFAULTS["posture_weight"]
    unstable_penalty: float = POSTURE_WEIGHT_DEFAULTS["unstable_penalty"]


@dataclass(frozen=True)
class CrashConfig(_EnvConfig):
    """Options of BrakeCrash-v0 (see the environment's docstring for their meaning)."""

    ENV_ID: ClassVar[str] = "BrakeCrash-v0"
    control_frequency: float = DEFAULT_CONTROL_FREQUENCY
    neural_delay: float = DEFAULT_NEURAL_DELAY
    time_to_impact_range: tuple[float, float] = DEFAULT_TIME_TO_IMPACT_RANGE
    observe_time_to_impact: bool = True
    render_crash_substeps: int = DEFAULT_RENDER_CRASH_SUBSTEPS
    tracking_weight: float = CRASH_WEIGHT_DEFAULTS["tracking_weight"]
    calcaneal_weight: float = CRASH_WEIGHT_DEFAULTS["calcaneal_weight"]
    ankle_weight: float = CRASH_WEIGHT_DEFAULTS["ankle_weight"]
    effort_weight: float = CRASH_WEIGHT_DEFAULTS["effort_weight"]
    braking_weight: float = CRASH_WEIGHT_DEFAULTS["braking_weight"]
    posture_weight: float = CRASH_WEIGHT_DEFAULTS["posture_weight"]
    unstable_penalty: float = CRASH_WEIGHT_DEFAULTS["unstable_penalty"]

    def _checked(self) -> dict[str, Any]:
        out = super()._checked()
        cls = type(self).__name__
        out["control_frequency"] = check_number(f"{cls}.control_frequency",
                                                self.control_frequency, 0.0, 1e4, open_low=True)
        out["neural_delay"] = check_number(f"{cls}.neural_delay", self.neural_delay, 0.0, 1.0)
        out["time_to_impact_range"] = check_range(f"{cls}.time_to_impact_range",
                                                  self.time_to_impact_range, 0.0,
                                                  MAX_TIME_TO_IMPACT)
        out["observe_time_to_impact"] = _check_bool(f"{cls}.observe_time_to_impact",
                                                    self.observe_time_to_impact)
        out["render_crash_substeps"] = whole_number(f"{cls}.render_crash_substeps",
                                                    self.render_crash_substeps, 1)
        return out

    @property
    def dt(self) -> float:
        """Control interval (s)."""
        return 1.0 / self.control_frequency


__all__ = [
    "DEFAULT_CONTROL_FREQUENCY", "DEFAULT_DELTA_V_RANGE", "DEFAULT_NEURAL_DELAY",
    "DEFAULT_PULSE_DURATION_RANGE", "DEFAULT_RENDER_CRASH_SUBSTEPS",
    "DEFAULT_TARGET_PEDAL_FORCE", "DEFAULT_TARGET_PEDAL_FORCE_RANGE",
    "DEFAULT_TIME_TO_IMPACT_RANGE", "MAX_DELTA_V", "MAX_PULSE_DURATION", "MAX_TARGET_PEDAL_FORCE",
    "MAX_TIME_TO_IMPACT", "CrashConfig", "PostureConfig", "check_number", "check_range",
]
