"""The reward terms of both environments: each term's name, weight argument, defaults and
formula, and their compiled implementations (one definition, used by the kernels).

With BW the body weight (N), F* the target pedal force (N) and BF, HD the pedal force and heel
distance before impact:

| term | weight argument | Posture | Crash | formula |
| --- | --- | --- | --- | --- |
| tracking | `tracking_weight` (1/s) | - | 5 | -w dt_pre abs(BF - F*) / BW per step pre-impact |
| crash | `calcaneal_weight`, | 1 | 1 | -(w_CF F_CF + w_AJ F_AJ) / BW of the peaks |
|       | `ankle_weight` | 1 | 1 | (BrakeCrash-v0: of their increase over the step) |
| effort | `effort_weight` (1/s) | - | 0.1 | -w dt mean(u^2) per step |
| braking | `braking_weight` | 10 | 10 | -w max(0, F* - BF) / BW at impact |
| posture | `posture_weight` | 5 | 5 | -w sum(1 + e) over the violated criteria at impact |
| unstable | `unstable_penalty` | 100 | 100 | -penalty if the integration fails (others 0) |

The posture excesses e: (BF - max BF) / BW above the pedal-force limit; HD outside [0, max HD]
in units of :data:`HEEL_DISTANCE_PENALTY_SCALE`; HAT COM height at or above the seat criterion in
units of :data:`HAT_HEIGHT_PENALTY_SCALE` (SPEC section 7 gives the limits).
"""

from __future__ import annotations

from typing import NamedTuple

from brake_env._jit import kernel
from brake_env.simulator.derivative import D_BF, D_HAT_HEIGHT, D_HD
from brake_env.simulator.integrator import PK_F_AJ, PK_F_CF

HEEL_DISTANCE_PENALTY_SCALE = 0.05
"""Heel-distance excess (m) that doubles the posture penalty of a violated HD criterion."""

HAT_HEIGHT_PENALTY_SCALE = 0.05
"""HAT-COM-height excess (m) that doubles the posture penalty of the seat criterion."""

CRASH_TERMS = ("tracking", "crash", "effort", "braking", "posture", "unstable")
"""Reward terms of BrakeCrash-v0, in the order of the kernel's term rows."""

POSTURE_TERMS = ("crash", "braking", "posture", "unstable")
"""Reward terms of BrakePosture-v0."""
P_CRASH, P_BRAKING, P_POSTURE, P_UNSTABLE = range(len(POSTURE_TERMS))

CRASH_WEIGHT_DEFAULTS = {"tracking_weight": 5.0, "calcaneal_weight": 1.0, "ankle_weight": 1.0,
                         "effort_weight": 0.1, "braking_weight": 10.0, "posture_weight": 5.0,
                         "unstable_penalty": 100.0}
"""Default weights of BrakeCrash-v0 (constructor argument -> value)."""

POSTURE_WEIGHT_DEFAULTS = {"calcaneal_weight": 1.0, "ankle_weight": 1.0, "braking_weight": 10.0,
                           "posture_weight": 5.0, "unstable_penalty": 100.0}
"""Default weights of BrakePosture-v0 (constructor argument -> value)."""


class RewardWeights(NamedTuple):
    """The weights as the kernels read them (0 for a term an environment does not have), with
    the body weight (N) that normalises the forces and the posture-penalty scales (m)."""

    tracking: float
    calcaneal: float
    ankle: float
    effort: float
    braking: float
    posture: float
    unstable_penalty: float
    body_weight: float
    heel_distance_scale: float = HEEL_DISTANCE_PENALTY_SCALE
    hat_height_scale: float = HAT_HEIGHT_PENALTY_SCALE


def reward_weights(values: dict[str, float], body_weight: float) -> RewardWeights:
    """:class:`RewardWeights` from constructor-argument values (missing terms weigh 0)."""
    return RewardWeights(
        tracking=float(values.get("tracking_weight", 0.0)),
        calcaneal=float(values["calcaneal_weight"]), ankle=float(values["ankle_weight"]),
        effort=float(values.get("effort_weight", 0.0)),
        braking=float(values["braking_weight"]), posture=float(values["posture_weight"]),
        unstable_penalty=float(values["unstable_penalty"]), body_weight=float(body_weight))


@kernel
def constraint_penalties(diag, target, weights, protocol):
    """(braking, posture) penalties (>= 0) of a pre-impact state with diagnostics ``diag`` and
    target pedal force ``target`` (N); ``protocol`` holds the acceptance limits."""
    bw = weights.body_weight
    bf = diag[D_BF]
    braking = weights.braking * max(0.0, target - bf) / bw
    w = weights.posture
    posture = 0.0
    if bf > protocol.max_pedal_force:
        posture += w * (1.0 + (bf - protocol.max_pedal_force) / bw)
    hd = diag[D_HD]
    if hd < 0.0:
        posture += w * (1.0 - hd / weights.heel_distance_scale)
    elif hd > protocol.max_heel_distance:
        posture += w * (1.0 + (hd - protocol.max_heel_distance) / weights.heel_distance_scale)
    hat = diag[D_HAT_HEIGHT]
    if hat >= protocol.max_hat_com_height:
        posture += w * (1.0 + (hat - protocol.max_hat_com_height) / weights.hat_height_scale)
    return braking, posture


@kernel
def crash_force_term(calcaneal_force, ankle_force, weights):
    """-(w_CF F_CF + w_AJ F_AJ) / BW for forces (or force increases) in N."""
    return -(weights.calcaneal * calcaneal_force + weights.ankle * ankle_force) \
        / weights.body_weight


@kernel
def tracking_term(duration, pedal_force, target, weights):
    """-w_track dt |BF - F*| / BW over ``duration`` (s) before impact."""
    return -weights.tracking * duration * abs(pedal_force - target) / weights.body_weight


@kernel
def effort_term(duration, mean_square_stimulation, weights):
    """-w_effort dt mean(u^2) over ``duration`` (s)."""
    return -weights.effort * duration * mean_square_stimulation




@kernel
def posture_rewards(rows, peaks, impact_diagnostics, braking_status, crash_status, target,
                    weights, protocol, terms, rew):
    """BrakePosture-v0 reward terms (N, 4; :data:`POSTURE_TERMS` order) and rewards (N,) of
    the given rows of a finished batch of trials (peaks (N, N_PEAKS), statuses (N,))."""
    for r in range(rows.shape[0]):
        i = rows[r]
        for m in range(len(POSTURE_TERMS)):
            terms[i, m] = 0.0
        if braking_status[i] != 0 or crash_status[i] != 0:
            terms[i, P_UNSTABLE] = -weights.unstable_penalty
        else:
            terms[i, P_CRASH] = crash_force_term(peaks[i, PK_F_CF], peaks[i, PK_F_AJ], weights)
            braking, posture = constraint_penalties(impact_diagnostics[i], target[i], weights,
                                                    protocol)
            terms[i, P_BRAKING] = -braking
            terms[i, P_POSTURE] = -posture
        rew[i] = (terms[i, P_CRASH] + terms[i, P_BRAKING] + terms[i, P_POSTURE]
                  + terms[i, P_UNSTABLE])


__all__ = [
    "CRASH_TERMS", "CRASH_WEIGHT_DEFAULTS", "HAT_HEIGHT_PENALTY_SCALE",
    "HEEL_DISTANCE_PENALTY_SCALE", "POSTURE_TERMS", "POSTURE_WEIGHT_DEFAULTS", "RewardWeights",
    "constraint_penalties", "crash_force_term", "effort_term", "posture_rewards",
    "reward_weights", "tracking_term",
]
