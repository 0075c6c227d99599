"""Planar multibody dynamics of the 7-segment, 9-DOF driver (SPEC section 1).

The body is a tree: the HAT is the floating base (hip position ``q[0:2]``, absolute angle
``q[2]``), each leg a chain thigh -> shank -> foot whose joint angles ``q[3:9]`` are relative
(child to parent, counter-clockwise positive).  A segment's absolute angle is the sum of the angles
along its chain, and a point fixed in segment ``s`` at local coordinates ``r`` sits at
``O_s + R(phi_s) r``.

Everything here is a pure, compiled function over arrays.  The segment table ``segments`` has one
row per segment, columns ``SEG_*``:

=============  ==========================================================================
column         meaning
=============  ==========================================================================
SEG_PARENT     parent segment index (-1 for the HAT)
SEG_COORD      index in q of the coordinate that rotates this segment
SEG_JX, SEG_JY joint location in the parent's frame (m)
SEG_MASS       mass (kg)
SEG_INERTIA    moment of inertia about the centre of mass (kg m^2)
SEG_CX, SEG_CY centre of mass in the segment's frame (m)
=============  ==========================================================================

Equations of motion: ``M(q) q_ddot = Q - h(q, q_dot)`` with ``M = sum m J_c^T J_c + I J_phi^T
J_phi`` and ``h = sum m J_c^T (J_c_dot q_dot)``.  External point forces enter through
:func:`add_point_force` (Jacobian transpose), joint moments directly on their coordinate.
"""

from __future__ import annotations

import numpy as np

from brake_env._jit import kernel
from brake_env.params import ModelParams

N_SEGMENTS = 7
N_COORDS = 9

SEG_PARENT = 0
SEG_COORD = 1
SEG_JX = 2
SEG_JY = 3
SEG_MASS = 4
SEG_INERTIA = 5
SEG_CX = 6
SEG_CY = 7
SEG_COLUMNS = 8


def segment_table(params: ModelParams) -> np.ndarray:
    """Segment table (7, SEG_COLUMNS) from the parameter record."""
    b = params.body
    rows = []
    for side in range(2):
        coord0 = 3 + 3 * side
        parent0 = 1 + 3 * side
        rows += [
            (0, coord0, 0.0, 0.0, b.thigh),
            (parent0, coord0 + 1, 0.0, -b.thigh.length, b.shank),
            (parent0 + 1, coord0 + 2, 0.0, -b.shank.length, b.foot),
        ]
    table = np.zeros((N_SEGMENTS, SEG_COLUMNS))
    table[0] = (-1, 2, 0.0, 0.0, b.hat.mass, b.hat.inertia, b.hat.com[0], b.hat.com[1])
    for i, (parent, coord, jx, jy, seg) in enumerate(rows, start=1):
        table[i] = (parent, coord, jx, jy, seg.mass, seg.inertia, seg.com[0], seg.com[1])
    return table


@kernel
def kinematics(q, qd, segments, phi, omega, origin, origin_vel, j_origin, j_phi, bias_origin):
    """Absolute angles, origins, their velocities and Jacobians of every segment.

    Fills (in place): ``phi[7]``, ``omega[7]`` (rad, rad/s), ``origin[7, 2]``, ``origin_vel[7, 2]``
    (m, m/s), ``j_origin[7, 2, 9]`` (d origin / d q), ``j_phi[7, 9]`` and ``bias_origin[7, 2]``
    (origin acceleration when q_ddot = 0, m/s^2).  Parents come before children in the table.
    """
    for s in range(N_SEGMENTS):
        parent = int(segments[s, SEG_PARENT])
        coord = int(segments[s, SEG_COORD])
        for k in range(N_COORDS):
            j_phi[s, k] = 0.0
            j_origin[s, 0, k] = 0.0
            j_origin[s, 1, k] = 0.0
        if parent < 0:
            phi[s] = q[coord]
            omega[s] = qd[coord]
            origin[s, 0] = q[0]
            origin[s, 1] = q[1]
            origin_vel[s, 0] = qd[0]
            origin_vel[s, 1] = qd[1]
            j_origin[s, 0, 0] = 1.0
            j_origin[s, 1, 1] = 1.0
            bias_origin[s, 0] = 0.0
            bias_origin[s, 1] = 0.0
        else:
            c = np.cos(phi[parent])
            sn = np.sin(phi[parent])
            rx = c * segments[s, SEG_JX] - sn * segments[s, SEG_JY]
            ry = sn * segments[s, SEG_JX] + c * segments[s, SEG_JY]
            w = omega[parent]
            phi[s] = phi[parent] + q[coord]
            omega[s] = w + qd[coord]
            origin[s, 0] = origin[parent, 0] + rx
            origin[s, 1] = origin[parent, 1] + ry
            origin_vel[s, 0] = origin_vel[parent, 0] - w * ry
            origin_vel[s, 1] = origin_vel[parent, 1] + w * rx
            for k in range(N_COORDS):
                j_phi[s, k] = j_phi[parent, k]
                j_origin[s, 0, k] = j_origin[parent, 0, k] - j_phi[parent, k] * ry
                j_origin[s, 1, k] = j_origin[parent, 1, k] + j_phi[parent, k] * rx
            bias_origin[s, 0] = bias_origin[parent, 0] - w * w * rx
            bias_origin[s, 1] = bias_origin[parent, 1] - w * w * ry
        j_phi[s, coord] += 1.0


@kernel
def point_world(s, lx, ly, phi, origin):
    """World position of the point with local coordinates (lx, ly) on segment s, and its offset
    (rx, ry) from the segment origin."""
    c = np.cos(phi[s])
    sn = np.sin(phi[s])
    rx = c * lx - sn * ly
    ry = sn * lx + c * ly
    return origin[s, 0] + rx, origin[s, 1] + ry, rx, ry


@kernel
def point_velocity(s, rx, ry, omega, origin_vel):
    """Velocity of the point at world offset (rx, ry) from the origin of segment s."""
    return origin_vel[s, 0] - omega[s] * ry, origin_vel[s, 1] + omega[s] * rx


@kernel
def add_point_force(s, rx, ry, fx, fy, seg_force):
    """Accumulate a force (fx, fy) acting at world offset (rx, ry) from the origin of segment s.

    ``seg_force[s] = (Fx, Fy, moment about the segment origin)``; :func:`generalized_force` maps
    the accumulated loads to generalized forces.
    """
    seg_force[s, 0] += fx
    seg_force[s, 1] += fy
    seg_force[s, 2] += rx * fy - ry * fx


@kernel
def generalized_force(seg_force, j_origin, j_phi, Q):
    """Add the generalized forces of the per-segment loads to Q (Jacobian transpose)."""
    for s in range(N_SEGMENTS):
        for k in range(N_COORDS):
            Q[k] += (j_origin[s, 0, k] * seg_force[s, 0] + j_origin[s, 1, k] * seg_force[s, 1]
                     + j_phi[s, k] * seg_force[s, 2])


@kernel
def mass_matrix_and_bias(segments, phi, omega, j_origin, j_phi, bias_origin, gravity,
                         vehicle_accel, M, Q, jc):
    """Mass matrix M (9, 9) and, added into Q, the generalized forces of gravity, of the vehicle's
    inertial load (-m a_vehicle along x) and minus the velocity-product terms h.  ``jc`` (2, 9)
    is scratch."""
    for a in range(N_COORDS):
        for b in range(N_COORDS):
            M[a, b] = 0.0
    for s in range(N_SEGMENTS):
        m = segments[s, SEG_MASS]
        inertia = segments[s, SEG_INERTIA]
        rx, ry, bx, by = com_jacobian(s, segments, phi, omega, j_origin, j_phi, bias_origin, jc)
        fx = -m * vehicle_accel - m * bx
        fy = -m * gravity - m * by
        for a in range(N_COORDS):
            Q[a] += jc[0, a] * fx + jc[1, a] * fy
            ma0 = m * jc[0, a]
            ma1 = m * jc[1, a]
            ia = inertia * j_phi[s, a]
            for b in range(a + 1):
                M[a, b] += ma0 * jc[0, b] + ma1 * jc[1, b] + ia * j_phi[s, b]
    for a in range(N_COORDS):
        for b in range(a):
            M[b, a] = M[a, b]


@kernel
def com_jacobian(s, segments, phi, omega, j_origin, j_phi, bias_origin, jc):
    """Fill jc (2, 9) with the COM Jacobian of segment s; return the COM offset from the segment
    origin (rx, ry) and the COM bias acceleration (bx, by) (m/s^2, at q_ddot = 0)."""
    c = np.cos(phi[s])
    sn = np.sin(phi[s])
    rx = c * segments[s, SEG_CX] - sn * segments[s, SEG_CY]
    ry = sn * segments[s, SEG_CX] + c * segments[s, SEG_CY]
    for k in range(N_COORDS):
        jc[0, k] = j_origin[s, 0, k] - j_phi[s, k] * ry
        jc[1, k] = j_origin[s, 1, k] + j_phi[s, k] * rx
    w2 = omega[s] * omega[s]
    return rx, ry, bias_origin[s, 0] - w2 * rx, bias_origin[s, 1] - w2 * ry


@kernel
def cholesky_factor(A, L):
    """Lower Cholesky factor of the symmetric positive definite A (reads the lower triangle)
    into L; L may be A itself.  Returns False when A is not positive definite."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i + 1):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if not acc > 0.0:
                    return False
                L[i, i] = np.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    return True


@kernel
def cholesky_substitute(L, b, x):
    """Solve L L^T x = b given the Cholesky factor L."""
    n = L.shape[0]
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= L[i, k] * x[k]
        x[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * x[k]
        x[i] = acc / L[i, i]


@kernel
def cholesky_solve(A, b, L, x):
    """Solve A x = b for a symmetric positive definite A by Cholesky; L is scratch.

    Returns False when A is not positive definite (the caller flags the state unstable)."""
    if not cholesky_factor(A, L):
        return False
    cholesky_substitute(L, b, x)
    return True


@kernel
def _posed(q, qd, segments):
    """Kinematics at (q, qd) in fresh arrays: phi, omega, origin, j_origin, j_phi, bias."""
    phi = np.empty(N_SEGMENTS)
    omega = np.empty(N_SEGMENTS)
    origin = np.empty((N_SEGMENTS, 2))
    origin_vel = np.empty((N_SEGMENTS, 2))
    j_origin = np.empty((N_SEGMENTS, 2, N_COORDS))
    j_phi = np.empty((N_SEGMENTS, N_COORDS))
    bias = np.empty((N_SEGMENTS, 2))
    kinematics(q, qd, segments, phi, omega, origin, origin_vel, j_origin, j_phi, bias)
    return phi, omega, origin, j_origin, j_phi, bias


@kernel
def _kinetic(qd, segments, phi, omega, j_origin, j_phi, bias):
    M = np.empty((N_COORDS, N_COORDS))
    Q = np.zeros(N_COORDS)
    mass_matrix_and_bias(segments, phi, omega, j_origin, j_phi, bias, 0.0, 0.0, M, Q,
                         np.empty((2, N_COORDS)))
    # Written out, not qd @ (M @ qd): numba hands @ to the BLAS of scipy, whose kernels (chosen
    # for the CPU at run time) sum in their own order (docs/reproducibility.md).
    energy = 0.0
    for i in range(N_COORDS):
        row = 0.0
        for j in range(N_COORDS):
            row += M[i, j] * qd[j]
        energy += qd[i] * row
    return 0.5 * energy


@kernel
def kinetic_energy(q, qd, segments):
    """Kinetic energy (J) of the body moving with velocities ``qd`` at ``q``: 0.5 qd' M qd."""
    phi, omega, _, j_origin, j_phi, bias = _posed(q, qd, segments)
    return _kinetic(qd, segments, phi, omega, j_origin, j_phi, bias)


@kernel
def mechanical_energy(q, qd, segments, gravity):
    """Kinetic + gravitational potential energy (J) of the free body (no springs)."""
    phi, omega, origin, j_origin, j_phi, bias = _posed(q, qd, segments)
    potential = 0.0
    for s in range(N_SEGMENTS):
        _, cy, _, _ = point_world(s, segments[s, SEG_CX], segments[s, SEG_CY], phi, origin)
        potential += segments[s, SEG_MASS] * gravity * cy
    return _kinetic(qd, segments, phi, omega, j_origin, j_phi, bias) + potential


def dynamics(q: np.ndarray, qd: np.ndarray, params: ModelParams | None = None,
             vehicle_accel: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Mass matrix M (9, 9) and forcing f (9,) of the free body: ``M q_ddot = f`` under gravity
    and the vehicle's inertial load only (no muscles, passive moments, contacts or belts).

    A convenience wrapper for tests and inspection; the simulator calls the compiled kernels.
    """
    segments = segment_table(params or ModelParams())
    q = np.ascontiguousarray(q, dtype=np.float64)
    qd = np.ascontiguousarray(qd, dtype=np.float64)
    phi, omega, _, j_origin, j_phi, bias = _posed(q, qd, segments)
    M = np.empty((N_COORDS, N_COORDS))
    f = np.zeros(N_COORDS)
    gravity = (params or ModelParams()).body.gravity
    mass_matrix_and_bias(segments, phi, omega, j_origin, j_phi, bias, gravity, vehicle_accel,
                         M, f, np.empty((2, N_COORDS)))
    return M, f


def body_points(q: np.ndarray, segments_and_points: np.ndarray,
                params: ModelParams | None = None) -> np.ndarray:
    """World positions (n, 2) (m) of body points given as rows (segment index, x, y) in their
    segment's frame (m), e.g. the first three columns of the contact element table."""
    segments = segment_table(params or ModelParams())
    phi, _, origin, _, _, _ = _posed(np.ascontiguousarray(q, dtype=np.float64), np.zeros(N_COORDS),
                                     segments)
    out = np.empty((len(segments_and_points), 2))
    for k, (s, lx, ly) in enumerate(segments_and_points):
        out[k] = point_world(int(s), lx, ly, phi, origin)[:2]
    return out


def segment_points(q: np.ndarray, params: ModelParams | None = None) -> dict[str, np.ndarray]:
    """World positions (m) of the joints and landmarks for drawing and geometric checks:
    hip, shoulder, knees, ankles, heels, toes and segment centres of mass."""
    params = params or ModelParams()
    b = params.body
    segments = segment_table(params)
    names = ["hip", "shoulder"]
    rows = [(0, 0.0, 0.0), (0, 0.0, b.hat.length)]
    for side, base in (("r", 1), ("l", 4)):
        names += [f"knee_{side}", f"ankle_{side}", f"heel_{side}", f"toe_{side}"]
        rows += [(base + 1, 0.0, 0.0), (base + 2, 0.0, 0.0), (base + 2, b.heel_x, b.plantar_y),
                 (base + 2, b.toe_x, b.plantar_y)]
    rows += [(s, segments[s, SEG_CX], segments[s, SEG_CY]) for s in range(N_SEGMENTS)]
    world = body_points(q, np.array(rows, dtype=np.float64), params)
    pts = dict(zip(names, world[:len(names)], strict=True))
    pts["com"] = world[len(names):]
    return pts
