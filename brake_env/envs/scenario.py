"""The scenario of an episode: the parameter set, the crash pulse and the context distribution
(target pedal force, pulse delta-v and duration) shared by both environments."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from brake_env.envs.config import MAX_DELTA_V, MAX_PULSE_DURATION, MAX_TARGET_PEDAL_FORCE
from brake_env.envs.config import check_number as _check
from brake_env.model.pulse import CrashPulse, half_sine_pulse
from brake_env.params import ModelParams
from brake_env.simulator.protocol import resample_pulse
from brake_env.simulator.trial import trial_setup

CONTEXT_OPTIONS = ("target_pedal_force", "delta_v", "pulse_duration")
"""``reset(options=...)`` keys that pin a context entry."""


@dataclass(frozen=True)
class Context:
    """The scenario of one episode: target pedal force (N), pulse delta-v (m/s) and duration (s).

    ``custom`` marks the constructor's own pulse (delta-v and duration then describe it)."""

    target_pedal_force: float
    delta_v: float
    pulse_duration: float
    custom: bool = False


class Scenario:
    """The parameter set, the default pulse and the context distribution of an environment
    (``config``: a :class:`~brake_env.envs.config.PostureConfig` or ``CrashConfig``)."""

    def __init__(self, params: ModelParams | None, pulse: CrashPulse | None, config: Any):
        params = params if params is not None else ModelParams()
        if not isinstance(params, ModelParams):
            raise TypeError(f"params must be a ModelParams, got {type(params).__name__}")
        if pulse is not None and not isinstance(pulse, CrashPulse):
            raise TypeError(f"pulse must be a CrashPulse, got {type(pulse).__name__}")
        self.params = params
        self.config = config
        self.pulse = pulse if pulse is not None else half_sine_pulse()
        self.setup = trial_setup(params, self.pulse)
        self.target_pedal_force = config.target_pedal_force
        self.default_context = Context(config.target_pedal_force, float(self.pulse.delta_v),
                                       float(self.pulse.duration), True)
        self.body_weight = params.body.weight
        self.u_min = params.muscles.min_stimulation

    def draw(self, rng: np.random.Generator, options: dict[str, Any]) -> Context:
        """Draw a context (always the same random draws, whatever ``options`` pins)."""
        cfg = self.config
        ctx = self.default_context
        force, dv, duration, custom = (ctx.target_pedal_force, ctx.delta_v, ctx.pulse_duration,
                                       True)
        if cfg.randomize_context:
            force = float(rng.uniform(*cfg.target_pedal_force_range))
            dv = float(rng.uniform(*cfg.delta_v_range))
            duration = float(rng.uniform(*cfg.pulse_duration_range))
            custom = False
        if "target_pedal_force" in options:
            force = _check("options['target_pedal_force']", options["target_pedal_force"], 0.0,
                           MAX_TARGET_PEDAL_FORCE)
        if "delta_v" in options:
            dv = _check("options['delta_v']", options["delta_v"], 0.0, MAX_DELTA_V,
                        open_low=True)
            custom = False
        if "pulse_duration" in options:
            duration = _check("options['pulse_duration']", options["pulse_duration"], 0.0,
                              MAX_PULSE_DURATION, open_low=True)
            custom = False
        return Context(force, dv, duration, custom)

    def pulse_samples(self, ctx: Context) -> tuple[np.ndarray, float]:
        """(pulse samples on the integrator's grid, pulse duration) for a context; the default
        pulse gives exactly the arrays of :func:`~brake_env.simulator.trial.simulate_trial`."""
        if ctx.custom:
            return self.setup.pulse_samples, float(self.setup.pulse.duration)
        pulse = half_sine_pulse(ctx.delta_v, ctx.pulse_duration)
        return resample_pulse(pulse, self.setup.protocol.pulse_dt), pulse.duration

    def described(self, ctx: Context, duration: float) -> Context:
        """The context as reported: a custom pulse is described by its own delta-v."""
        dv = ctx.delta_v if not ctx.custom else float(self.pulse.delta_v)
        return Context(ctx.target_pedal_force, dv, duration, ctx.custom)


def options_dict(options: Any) -> dict[str, Any]:
    """A copy of ``reset(options=...)`` as a dict (None: empty); ValueError if not a mapping."""
    if options is not None and not isinstance(options, Mapping):
        raise ValueError(f"reset options must be a dict (or None), got {options!r}")
    return dict(options or {})


def check_reset_options(options: dict[str, Any] | None, allowed: tuple[str, ...], env_id: str
                        ) -> dict[str, Any]:
    """A copy of ``options``; ValueError naming the unknown keys."""
    options = options_dict(options)
    unknown = set(options) - set(allowed)
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; {env_id} accepts "
                         f"{', '.join(allowed[:-1])} and {allowed[-1]}")
    return options


class PulseTable:
    """Per-row crash pulse samples (rows, n) with their lengths; grows to the longest pulse."""

    def __init__(self, n: int, width: int):
        self.samples = np.zeros((n, width))
        self.length = np.zeros(n, dtype=np.int64)

    def set(self, i: int, samples: np.ndarray) -> None:
        if len(samples) > self.samples.shape[1]:
            grown = np.zeros((self.samples.shape[0], len(samples)))
            grown[:, :self.samples.shape[1]] = self.samples
            self.samples = grown
        self.samples[i, :len(samples)] = samples
        self.samples[i, len(samples):] = 0.0
        self.length[i] = len(samples)


__all__ = ["CONTEXT_OPTIONS", "Context", "PulseTable", "Scenario", "check_reset_options"]
