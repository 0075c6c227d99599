"""Passive joint moments of both legs (SPEC section 3): Riener & Edrich (1999) two-joint
double-exponential model, viscous joint damping, and quadratic range-of-motion stops.

Inside the exponentials the angles are in degrees in Riener & Edrich's own convention (hip
flexion +, knee flexion +, ankle plantarflexion +) and the moments (N m) have the same signs.
:func:`passive_moments` maps model angles (rad, counter-clockwise) in and model moments out.
"""

from __future__ import annotations

import numpy as np

from brake_env._jit import kernel
from brake_env.params import ModelParams

RAD2DEG = 180.0 / np.pi

PAS_DAMPING = 0
PAS_STOP = 1
PAS_HIP_LO = 2
PAS_HIP_HI = 3
PAS_KNEE_LO = 4
PAS_KNEE_HI = 5
PAS_ANKLE_LO = 6
PAS_ANKLE_HI = 7
PAS_ELASTIC = 8
PAS_COUNT = 9


def passive_table(params: ModelParams) -> np.ndarray:
    """Constants (PAS_COUNT,) of the compiled kernel; limits in rad."""
    p = params.passive
    out = np.zeros(PAS_COUNT)
    out[PAS_DAMPING] = p.joint_damping
    out[PAS_STOP] = p.stop_stiffness
    out[PAS_HIP_LO:PAS_ANKLE_HI + 1] = np.deg2rad(np.asarray(p.range_of_motion_deg).ravel())
    out[PAS_ELASTIC] = 1.0 if p.elastic else 0.0
    return out


@kernel
def riener_edrich(hip_flexion, knee_flexion, ankle_plantarflexion):
    """(M_H, M_K, M_A) in N m of Riener & Edrich (1999); angles in deg, their convention."""
    ph = hip_flexion
    pk = knee_flexion
    pa = ankle_plantarflexion
    m_hip = (np.exp(1.4655 - 0.0034 * pk - 0.0750 * ph)
             - np.exp(1.3403 - 0.0226 * pk + 0.0305 * ph) + 8.072)
    m_knee = (np.exp(1.800 - 0.0460 * pa - 0.0352 * pk + 0.0217 * ph)
              - np.exp(-3.971 - 0.0004 * pa + 0.0495 * pk - 0.0128 * ph) - 4.820
              + np.exp(2.220 - 0.150 * pk))
    m_ankle = (np.exp(2.1016 - 0.0843 * pa - 0.0176 * pk)
               - np.exp(-7.9763 + 0.1949 * pa + 0.0008 * pk) - 1.792)
    return m_hip, m_knee, m_ankle


@kernel
def _stop(angle, lo, hi, stiffness):
    """Clamped angle and the quadratic stop moment (model convention, N m) beyond [lo, hi]."""
    if angle > hi:
        return hi, -stiffness * (angle - hi) ** 2
    if angle < lo:
        return lo, stiffness * (lo - angle) ** 2
    return angle, 0.0


@kernel
def passive_moments(hip, knee, ankle, hip_rate, knee_rate, ankle_rate, table):
    """Passive moments (N m, model counter-clockwise convention) at hip, knee and ankle of one
    leg from model angles (rad) and angular rates (rad/s): elastic + stops + damping.

    Beyond the range of motion the exponentials are held at their value at the limit and a
    quadratic stop takes over, so the moments stay finite and restoring at any angle."""
    damping = table[PAS_DAMPING]
    if table[PAS_ELASTIC] == 0.0:
        return -damping * hip_rate, -damping * knee_rate, -damping * ankle_rate
    stiff = table[PAS_STOP]
    hip_c, stop_hip = _stop(hip, table[PAS_HIP_LO], table[PAS_HIP_HI], stiff)
    knee_c, stop_knee = _stop(knee, table[PAS_KNEE_LO], table[PAS_KNEE_HI], stiff)
    ankle_c, stop_ankle = _stop(ankle, table[PAS_ANKLE_LO], table[PAS_ANKLE_HI], stiff)
    m_hip, m_knee, m_ankle = riener_edrich(hip_c * RAD2DEG, -knee_c * RAD2DEG, -ankle_c * RAD2DEG)
    return (m_hip + stop_hip - damping * hip_rate,
            -m_knee + stop_knee - damping * knee_rate,
            -m_ankle + stop_ankle - damping * ankle_rate)
