"""Independent symbolic check of the free-body multibody dynamics (SPEC sections 0 and 1).

The 7-segment, 9-DOF planar driver is rebuilt here from the words of the SPEC with
``sympy.physics.mechanics`` (reference frames, points, rigid bodies and Kane's method), without
using anything from ``brake_env.model.body`` except the functions under test.  Only numbers
(masses, lengths, inertias, gravity) are taken from the parameter record; the COM locations are
built from the SPEC fractions (0.626 L, -0.433 L, foot (0.0747, -0.0341)).

Checked: mass matrix and forcing against the symbolic model to round-off, symmetry and positive
definiteness of M, conservation of mechanical energy of the free body under gravity, agreement of
the energy functions, and a hand-computed standing posture.
"""

from __future__ import annotations

import numpy as np
import pytest

sympy = pytest.importorskip("sympy")
me = pytest.importorskip("sympy.physics.mechanics")
solve_ivp = pytest.importorskip("scipy.integrate").solve_ivp

from brake_env.model import body  # noqa: E402
from brake_env.params import ModelParams  # noqa: E402

N_Q = 9
SEED = 20240611


class SymbolicModel:
    """Lambdified mass matrix, forcing and energy of the symbolic model."""

    def __init__(self, params: ModelParams) -> None:
        b = params.body
        q = me.dynamicsymbols("q0:9")
        u = me.dynamicsymbols("u0:9")
        accel, grav = sympy.symbols("a_vehicle g")
        N = me.ReferenceFrame("N")
        fixed_point = me.Point("O")
        fixed_point.set_vel(N, 0)

        # Frames: HAT absolute angle q2; thigh = HAT + hip; shank = thigh + knee; foot = shank +
        # ankle (relative rotations about z compose into sums of angles).
        hat = me.ReferenceFrame("HAT")
        hat.orient_axis(N, N.z, q[2])
        hip = fixed_point.locatenew("hip", q[0] * N.x + q[1] * N.y)

        # (frame, origin point, COM local (x, y), mass, inertia about COM)
        segments = [(hat, hip, (0.0, 0.626 * b.hat.length), b.hat.mass, b.hat.inertia)]
        for side, c0 in (("r", 3), ("l", 6)):
            thigh = me.ReferenceFrame(f"thigh_{side}")
            thigh.orient_axis(hat, hat.z, q[c0])
            shank = me.ReferenceFrame(f"shank_{side}")
            shank.orient_axis(thigh, thigh.z, q[c0 + 1])
            foot = me.ReferenceFrame(f"foot_{side}")
            foot.orient_axis(shank, shank.z, q[c0 + 2])
            knee = hip.locatenew(f"knee_{side}", -b.thigh.length * thigh.y)
            ankle = knee.locatenew(f"ankle_{side}", -b.shank.length * shank.y)
            segments += [
                (thigh, hip, (0.0, -0.433 * b.thigh.length), b.thigh.mass, b.thigh.inertia),
                (shank, knee, (0.0, -0.433 * b.shank.length), b.shank.mass, b.shank.inertia),
                (foot, ankle, (0.0747, -0.0341), b.foot.mass, b.foot.inertia),
            ]

        qdot_to_u = {qi.diff(): ui for qi, ui in zip(q, u, strict=True)}
        bodies, loads = [], []
        kinetic = sympy.Integer(0)
        potential = sympy.Integer(0)
        for k, (frame, origin, (cx, cy), mass, inertia) in enumerate(segments):
            com = origin.locatenew(f"com{k}", cx * frame.x + cy * frame.y)
            vel = com.pos_from(fixed_point).dt(N).xreplace(qdot_to_u)
            com.set_vel(N, vel)
            omega = frame.ang_vel_in(N).xreplace(qdot_to_u)
            frame.set_ang_vel(N, omega)
            rb = me.RigidBody(f"seg{k}", com, frame, mass,
                              (me.inertia(frame, 0, 0, inertia), com))
            bodies.append(rb)
            # Gravity along -y and the vehicle's inertial load -m a along +x, at the COM.
            loads.append((com, -mass * accel * N.x - mass * grav * N.y))
            kinetic += sympy.Rational(1, 2) * (mass * vel.dot(vel)
                                               + inertia * omega.dot(N.z) ** 2)
            potential += mass * grav * com.pos_from(fixed_point).dot(N.y)

        kane = me.KanesMethod(N, q_ind=list(q), u_ind=list(u),
                              kd_eqs=[qi.diff() - ui for qi, ui in zip(q, u, strict=True)])
        kane.kanes_equations(bodies, loads)

        qs = sympy.symbols("x0:9")
        us = sympy.symbols("v0:9")
        plain = dict(zip(q, qs, strict=True)) | dict(zip(u, us, strict=True))
        mass_matrix = kane.mass_matrix.xreplace(plain)
        forcing = kane.forcing.xreplace(plain)
        energy = (kinetic + potential).xreplace(plain)
        args = (qs, us, accel, grav)
        self.gravity = b.gravity
        self._mass = sympy.lambdify(args, mass_matrix, modules="numpy", cse=True)
        self._forcing = sympy.lambdify(args, forcing, modules="numpy", cse=True)
        self._energy = sympy.lambdify(args, energy, modules="numpy", cse=True)

    def mass_matrix(self, q, qd):
        return np.asarray(self._mass(q, qd, 0.0, self.gravity), dtype=float)

    def forcing(self, q, qd, vehicle_accel):
        out = self._forcing(q, qd, vehicle_accel, self.gravity)
        return np.asarray(out, dtype=float).reshape(N_Q)

    def energy(self, q, qd):
        return float(self._energy(q, qd, 0.0, self.gravity))


@pytest.fixture(scope="module")
def params() -> ModelParams:
    return ModelParams()


@pytest.fixture(scope="module")
def symbolic(params) -> SymbolicModel:
    return SymbolicModel(params)


def random_states(n: int, seed: int = SEED):
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(n):
        q = rng.uniform(-1.5, 1.5, N_Q)
        qd = rng.uniform(-5.0, 5.0, N_Q)
        accel = rng.uniform(-300.0, 300.0)
        states.append((q, qd, accel))
    return states


STATES = random_states(20)


@pytest.mark.parametrize("k", range(len(STATES)))
def test_mass_matrix_and_forcing_match_symbolic(symbolic, params, k):
    q, qd, accel = STATES[k]
    M, f = body.dynamics(q, qd, params, vehicle_accel=accel)
    M_ref = symbolic.mass_matrix(q, qd)
    f_ref = symbolic.forcing(q, qd, accel)
    assert M.shape == (N_Q, N_Q) and f.shape == (N_Q,)
    np.testing.assert_allclose(M, M_ref, rtol=1e-10, atol=1e-9 * np.abs(M_ref).max())
    np.testing.assert_allclose(f, f_ref, rtol=1e-10, atol=1e-9 * np.abs(f_ref).max())


def test_velocity_terms_match_symbolic(symbolic, params):
    """Isolate the velocity-product terms: f(q, qd) - f(q, 0) at zero vehicle acceleration."""
    for q, qd, _ in STATES:
        _, f = body.dynamics(q, qd, params, vehicle_accel=0.0)
        _, f0 = body.dynamics(q, np.zeros(N_Q), params, vehicle_accel=0.0)
        ref = symbolic.forcing(q, qd, 0.0) - symbolic.forcing(q, np.zeros(N_Q), 0.0)
        np.testing.assert_allclose(f - f0, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


@pytest.mark.parametrize("k", range(len(STATES)))
def test_mass_matrix_symmetric_positive_definite(params, k):
    q, qd, accel = STATES[k]
    M, _ = body.dynamics(q, qd, params, vehicle_accel=accel)
    np.testing.assert_allclose(M, M.T, rtol=0.0, atol=1e-12 * np.abs(M).max())
    eig = np.linalg.eigvalsh(0.5 * (M + M.T))
    assert eig.min() > 1e-6 * eig.max(), f"eigenvalues {eig}"
    np.linalg.cholesky(M)


def test_energy_functions_agree(symbolic, params):
    segments = body.segment_table(params)
    g = params.body.gravity
    for q, qd, _ in STATES:
        e_code = body.mechanical_energy(q, qd, segments, g)
        e_ref = symbolic.energy(q, qd)
        assert e_code == pytest.approx(e_ref, rel=1e-11, abs=1e-9)
    # Kinetic part alone (potential removed by differencing with qd = 0) equals qd^T M qd / 2.
    for q, qd, _ in STATES[:5]:
        ke_code = (body.mechanical_energy(q, qd, segments, g)
                   - body.mechanical_energy(q, np.zeros(N_Q), segments, g))
        M, _ = body.dynamics(q, qd, params)
        assert ke_code == pytest.approx(0.5 * qd @ M @ qd, rel=1e-11)
        assert ke_code > 0.0


def test_energy_conserved_free_body(params):
    segments = body.segment_table(params)
    g = params.body.gravity
    rng = np.random.default_rng(SEED + 1)
    q0 = np.concatenate([[-0.7, 0.3], rng.uniform(-0.8, 0.8, 7)])
    qd0 = rng.uniform(-3.0, 3.0, N_Q)

    def rhs(_t, y):
        M, f = body.dynamics(y[:N_Q], y[N_Q:], params, vehicle_accel=0.0)
        return np.concatenate([y[N_Q:], np.linalg.solve(M, f)])

    t_eval = np.linspace(0.0, 1.0, 101)
    sol = solve_ivp(rhs, (0.0, 1.0), np.concatenate([q0, qd0]), method="DOP853", rtol=1e-11,
                    atol=1e-11, t_eval=t_eval)
    assert sol.success, sol.message
    energy = np.array([body.mechanical_energy(y[:N_Q], y[N_Q:], segments, g) for y in sol.y.T])
    kinetic0 = energy[0] - body.mechanical_energy(q0, np.zeros(N_Q), segments, g)
    assert kinetic0 > 50.0, "initial state should be moderately energetic"
    # The body falls freely: the motion is substantial, not a trivial near-rest trajectory.
    assert abs(sol.y[1, -1] - q0[1]) > 1.0
    scale = max(abs(energy[0]), kinetic0)
    drift = np.abs(energy - energy[0]).max() / scale
    assert drift < 1e-7, f"relative energy drift {drift:.3e}"


def test_standing_posture_by_hand(params):
    b = params.body
    total = b.hat.mass + 2.0 * (b.thigh.mass + b.shank.mass + b.foot.mass)
    assert total == pytest.approx(76.6, rel=1e-12)
    g = b.gravity
    accel = 123.4
    M, f = body.dynamics(np.zeros(N_Q), np.zeros(N_Q), params, vehicle_accel=accel)
    assert f[1] == pytest.approx(-total * g, rel=1e-12)
    assert f[0] == pytest.approx(-total * accel, rel=1e-12)
    assert M[0, 0] == pytest.approx(total, rel=1e-12)
    assert M[1, 1] == pytest.approx(total, rel=1e-12)
    assert M[0, 1] == pytest.approx(0.0, abs=1e-12)
    # Ankle moment of the foot's load (COM at (0.0747, -0.0341) from the ankle):
    # tau = x F_y - y F_x with F = (-m a, -m g).
    m_f = b.foot.mass
    tau_ankle = 0.0747 * (-m_f * g) - (-0.0341) * (-m_f * accel)
    assert f[5] == pytest.approx(tau_ankle, rel=1e-12)
    assert f[8] == pytest.approx(tau_ankle, rel=1e-12)
    # Standing upright, M[2, 2] is the whole-body moment of inertia about the hip.
    l_t, l_s = b.thigh.length, b.shank.length
    leg = (b.thigh.inertia + b.thigh.mass * (0.433 * l_t) ** 2
           + b.shank.inertia + b.shank.mass * (l_t + 0.433 * l_s) ** 2
           + b.foot.inertia + m_f * (0.0747 ** 2 + (l_t + l_s + 0.0341) ** 2))
    i_hip = b.hat.inertia + b.hat.mass * (0.626 * b.hat.length) ** 2 + 2.0 * leg
    assert M[2, 2] == pytest.approx(i_hip, rel=1e-12)
