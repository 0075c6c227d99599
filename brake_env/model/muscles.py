"""Hill-type muscles of the right leg (SPEC section 2): contractile element (CE) in series with a
quadratic series elastic element (SEE), first-order activation dynamics.

The compiled kernels take a muscle table ``muscles`` (6, MUS_COLUMNS), built from the parameter
record by :func:`muscle_table`, and a small vector of shared constants ``MUSCLE_CONST_*``.
Lengths in m, forces in N, CE velocity ``v`` in optimal lengths per second (negative shortening).
"""

from __future__ import annotations

import math

import numpy as np

from brake_env._jit import kernel
from brake_env.params import ModelParams

MUS_FMAX = 0
MUS_L0 = 1
MUS_SLACK = 2
MUS_LOPT = 3
MUS_WIDTH = 4
MUS_D_HIP = 5
MUS_D_KNEE = 6
MUS_D_ANKLE = 7
MUS_KSEE = 8
MUS_COLUMNS = 9

CONST_A = 0
CONST_GMAX = 1
CONST_VMAX = 2
CONST_C3 = 3
CONST_BETA = 4
CONST_T_ACT = 5
CONST_T_DEACT = 6
CONST_U_MIN = 7
CONST_ANKLE_OFFSET = 8
CONST_ACT_DYNAMICS = 9
CONST_CE_GUARD = 10
CONST_COUNT = 11


def muscle_table(params: ModelParams) -> tuple[np.ndarray, np.ndarray]:
    """(muscles (6, MUS_COLUMNS), constants (CONST_COUNT,)) for the compiled kernels."""
    m = params.muscles
    table = np.zeros((m.n, MUS_COLUMNS))
    table[:, MUS_FMAX] = m.max_force
    table[:, MUS_L0] = m.length_at_zero
    table[:, MUS_SLACK] = m.slack_length
    table[:, MUS_LOPT] = m.optimal_length
    table[:, MUS_WIDTH] = m.width
    table[:, MUS_D_HIP] = m.moment_arm_hip
    table[:, MUS_D_KNEE] = m.moment_arm_knee
    table[:, MUS_D_ANKLE] = m.moment_arm_ankle
    table[:, MUS_KSEE] = table[:, MUS_FMAX] / (m.see_strain_at_max_force * table[:, MUS_SLACK]) ** 2
    const = np.zeros(CONST_COUNT)
    const[CONST_A] = m.fv_a
    const[CONST_GMAX] = m.fv_gmax
    const[CONST_VMAX] = m.max_velocity
    const[CONST_C3] = m.max_velocity * m.fv_a * (m.fv_gmax - 1.0) / (m.fv_a + 1.0)
    const[CONST_BETA] = m.damping
    const[CONST_T_ACT] = m.activation_time
    const[CONST_T_DEACT] = m.deactivation_time
    const[CONST_U_MIN] = m.min_stimulation
    const[CONST_ANKLE_OFFSET] = math.radians(m.ankle_reference_deg)
    const[CONST_ACT_DYNAMICS] = 1.0 if m.activation_dynamics else 0.0
    const[CONST_CE_GUARD] = m.ce_guard_length
    return table, const


@kernel
def musculotendon_length(i, hip, knee, ankle, muscles, const):
    """Musculotendon length (m) with constant moment arms, L = L0 - sum_j d_j phi_j."""
    ankle_ref = ankle + const[CONST_ANKLE_OFFSET] if muscles[i, MUS_D_ANKLE] != 0.0 else ankle
    return (muscles[i, MUS_L0] - muscles[i, MUS_D_HIP] * hip - muscles[i, MUS_D_KNEE] * knee
            - muscles[i, MUS_D_ANKLE] * ankle_ref)


@kernel
def force_length(norm_length, width, guard):
    """CE force-length factor F1 and its derivative dF1/d(norm_length).

    The parabola of SPEC section 2, zero outside it.  Muscles with W > 1 (hamstrings, rectus
    femoris, soleus) would still produce force at zero length, so a slack tendon would let the CE
    shorten through zero; the guard L_CE > 0 multiplies F1 by the smoothstep
    x^2 (3 - 2 x), x = norm_length / guard, below ``guard`` optimal lengths.  Smooth, so the
    stiff integrator sees no jump (a hard cut-off at zero makes it chatter there)."""
    if norm_length <= 0.0:
        return 0.0, 0.0
    x = (norm_length - 1.0) / width
    f1 = 1.0 - x * x
    if f1 <= 0.0:
        return 0.0, 0.0
    df1 = -2.0 * x / width
    if norm_length >= guard:
        return f1, df1
    z = norm_length / guard
    s = z * z * (3.0 - 2.0 * z)
    ds = 6.0 * z * (1.0 - z) / guard
    return f1 * s, df1 * s + f1 * ds


@kernel
def force_velocity(v, const):
    """CE force-velocity factor F2(v) and dF2/dv, v in optimal lengths per second."""
    vmax = const[CONST_VMAX]
    a = const[CONST_A]
    if v <= 0.0:
        den = vmax - v / a
        return (vmax + v) / den, vmax * (1.0 + 1.0 / a) / (den * den)
    c3 = const[CONST_C3]
    gmax = const[CONST_GMAX]
    den = v + c3
    return (gmax * v + c3) / den, c3 * (gmax - 1.0) / (den * den)


@kernel
def see_force(see_length, slack, k_see):
    """SEE force (N) and stiffness dF/dL (N/m): k (L - L_slack)^2 when taut, else 0."""
    stretch = see_length - slack
    if stretch <= 0.0:
        return 0.0, 0.0
    return k_see * stretch * stretch, 2.0 * k_see * stretch


@kernel
def ce_velocity(g, f, const):
    """Root v of g F2(v) + beta v = f (SPEC section 2 closed form, cancellation-free).

    g = a F1 (activation times force-length), f = F_SEE / Fmax.  Unique because the left side
    increases strictly with v.
    """
    beta = const[CONST_BETA]
    vmax = const[CONST_VMAX]
    a = const[CONST_A]
    if f < g:
        b = g + beta * vmax + f / a
        d = b * b + 4.0 * (beta / a) * (g - f) * vmax
        return -2.0 * (g - f) * vmax / (b + np.sqrt(d))
    c3 = const[CONST_C3]
    c = f - g * const[CONST_GMAX] - beta * c3
    d = c * c + 4.0 * beta * (f - g) * c3
    if c <= 0.0:
        return 2.0 * (f - g) * c3 / (np.sqrt(d) - c)
    return (c + np.sqrt(d)) / (2.0 * beta)


@kernel
def muscle_state(i, length_mt, length_ce, activation, muscles, const):
    """SEE force (N), CE rate dL_CE/dt (m/s), d(dL_CE/dt)/dL_CE (1/s), SEE stiffness dF/dL_SEE
    (N/m) and d(dL_CE/dt)/dL_mt (1/s) of muscle i.

    The derivatives feed the linearly implicit integrator; they follow from differentiating
    g F2(v) + beta v = f implicitly.
    """
    fmax = muscles[i, MUS_FMAX]
    lopt = muscles[i, MUS_LOPT]
    force, stiffness = see_force(length_mt - length_ce, muscles[i, MUS_SLACK], muscles[i, MUS_KSEE])
    f1, df1 = force_length(length_ce / lopt, muscles[i, MUS_WIDTH], const[CONST_CE_GUARD])
    g = activation * f1
    f = force / fmax
    v = ce_velocity(g, f, const)
    f2, df2 = force_velocity(v, const)
    denom = g * df2 + const[CONST_BETA]
    dg_dl = activation * df1 / lopt
    df_dl = -stiffness / fmax
    dv_dl = (df_dl - f2 * dg_dl) / denom
    return force, v * lopt, dv_dl * lopt, stiffness, stiffness / fmax / denom * lopt


@kernel
def isometric_ce_length(i, length_mt, activation, muscles, const):
    """CE length (m) at isometric equilibrium (v = 0): a F1(L_CE/L_opt) = F_SEE(L_mt - L_CE)/Fmax,
    on the taut-SEE side, by bisection.

    When the musculotendon is shorter than the tendon's slack length, no CE length makes the
    tendon taut and no positive isometric length exists; the CE then starts at the guard length
    (``ce_guard_length`` optimal lengths), from where it shortens as the dynamics dictate."""
    fmax = muscles[i, MUS_FMAX]
    lopt = muscles[i, MUS_LOPT]
    slack = muscles[i, MUS_SLACK]
    hi = length_mt - slack
    if hi <= 0.0:
        return const[CONST_CE_GUARD] * lopt
    lo = 0.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        force, _ = see_force(length_mt - mid, slack, muscles[i, MUS_KSEE])
        f1, _ = force_length(mid / lopt, muscles[i, MUS_WIDTH], const[CONST_CE_GUARD])
        if force / fmax > activation * f1:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-15:
            break
    return 0.5 * (lo + hi)


@kernel
def activation_rate(u, a, const):
    """da/dt (1/s) of the activation dynamics and its derivative with respect to a."""
    rate = u / const[CONST_T_ACT] + (1.0 - u) / const[CONST_T_DEACT]
    return (u - a) * rate, -rate
