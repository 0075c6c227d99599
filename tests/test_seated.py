"""The relaxed seated phase (brake_env.simulator.seated) against SPEC sections 4, 5, 7 and 10.

After 2 s at the stimulation floor the driver must sit still and physically: nothing passes
through a surface, the external forces carry the body weight, the back rests on the seat back,
both feet on the floorpan/toepan, the hip on the seat.  Positions are recomputed here with an
independent forward kinematics written from SPEC sections 0-1, and the contact forces with the
SPEC laws, so the checks do not rest on the code under test.  The cabin is calibrated (SPEC
section 10): its surfaces are computed here from the cabin's numbers (bight, angles, lengths),
and the back points' depth and the friction v0 are taken from the defaults; the published laws
(Table 1, contact coefficients, friction 1.0) are written out.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from independent_model import (
    BACK_POINTS,
    CONTACTS,
    EXTENTS,
    HEEL,
    L_HAT,
    NOMINAL_HIP,
    SURFACES,
    TOE,
    WEIGHT,
    external_forces,
    pedal_pad_force,
    penetration,
    segment_frames,
    surface_frame,
    world,
)

from brake_env.params import ModelParams
from brake_env.simulator.seated import code_digest


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    """Point the disk cache to a fresh folder, so the state is computed by the current code."""
    folder = tmp_path_factory.mktemp("seated_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("BRAKE_ENV_CACHE", str(folder))
        yield folder


@pytest.fixture(scope="module")
def seated(cache_dir):
    from brake_env.simulator import seated as seated_module
    from brake_env.simulator.seated import seated_state

    params = ModelParams()
    # The in-memory cache may hold a state another test module loaded from the default disk
    # cache (keyed by the parameter hash only, so possibly written by older code): drop it so
    # the relaxed phase is integrated here by the current code.
    seated_module._memory.pop(params.hash, None)
    start = time.perf_counter()
    y = seated_state(params)
    elapsed = time.perf_counter() - start
    return params, y, elapsed


def describe(y):
    q = y[:9]
    deg = np.degrees(q[2:])
    return (f"hip at ({q[0]:.4f}, {q[1]:.4f}) m; HAT {deg[0]:.1f} deg; right hip/knee/ankle "
            f"{deg[1]:.1f}/{deg[2]:.1f}/{deg[3]:.1f} deg; left {deg[4]:.1f}/{deg[5]:.1f}/"
            f"{deg[6]:.1f} deg")


# ---------------------------------------------------------------------------------------------


def test_independent_kinematics_agree_with_segment_points(seated):
    from brake_env.model.body import segment_points

    params, y, _ = seated
    pts = segment_points(y[:9], params)
    for side, base in (("r", 1), ("l", 4)):
        assert pts[f"knee_{side}"] == pytest.approx(segment_frames(y[:9])[1][base + 1], abs=1e-12)
        assert pts[f"ankle_{side}"] == pytest.approx(segment_frames(y[:9])[1][base + 2],
                                                     abs=1e-12)
        assert pts[f"heel_{side}"] == pytest.approx(world(y[:9], base + 2, *HEEL), abs=1e-12)
        assert pts[f"toe_{side}"] == pytest.approx(world(y[:9], base + 2, *TOE), abs=1e-12)
    assert pts["shoulder"] == pytest.approx(world(y[:9], 0, 0.0, L_HAT), abs=1e-12)


def test_independent_cabin_agrees_with_the_surface_table():
    from brake_env.model.cabin import SURF_FRONT_FACE_DEPTH, SURFACE_NAMES, surface_table

    table = surface_table(ModelParams())
    for k, name in enumerate(SURFACE_NAMES):
        a, t, n, length = surface_frame(name)
        assert table[k, :9] == pytest.approx([*a, *t, length, *n, *EXTENTS[name]], rel=1e-12,
                                             abs=1e-15), name
    # The reference's half-plane rules hold for the seated posture: only the seat pan has a
    # front face, and it starts 4 cm down, far below anything at rest (a few mm deep).
    assert list(table[:, SURF_FRONT_FACE_DEPTH]) == [
        0.04 if name == "seat_pan" else 0.0 for name in SURFACE_NAMES]


def test_seated_posture_report(seated):
    params, y, elapsed = seated
    print(f"\nseated_state: {describe(y)}; first call {elapsed:.2f} s")
    assert y.shape == (30,) and np.all(np.isfinite(y))
    # activations at the stimulation floor
    assert y[24:30] == pytest.approx(np.full(6, 0.005), abs=1e-9)


def test_nothing_passes_through_a_surface(seated):
    _, y, _ = seated
    q = y[:9]
    _, _, pens = external_forces(y)
    foot_back = [p for seg, law, name, p in pens if law in ("foot", "back")]
    seat = [p for seg, law, name, p in pens if law == "thigh"]
    msg = f"{describe(y)}; max foot/back {max(foot_back):.4f} m, seat {max(seat):.4f} m"
    print("\n" + msg)
    assert max(foot_back) < 0.02, msg
    # The seat pan carries most of the weight (about 720 N) on 60 elements of 657.12 N/m: the
    # loaded elements would sink 720 / (60 * 657.12) = 1.8 cm on average, more at the hip end,
    # where a car seat's static sink is 30-60 mm (crash_contacts_and_pulses.md section 1.1;
    # issue 24's progressive seat), inside the 95 mm of foam and tissue.
    assert max(seat) < 0.060, msg
    # landmarks and the segment axes against every surface within its extent
    phi, origin = segment_frames(q)
    landmarks = {"heel_r": world(q, 3, *HEEL), "toe_r": world(q, 3, *TOE),
                 "heel_l": world(q, 6, *HEEL), "toe_l": world(q, 6, *TOE)}
    for name, point in landmarks.items():
        for surface in SURFACES:
            if surface in ("knee_bolster", "steering_wheel"):
                continue       # optional planes far ahead: test_restraints checks their gaps
            p, inside = penetration(point, surface)
            assert not inside or p < 0.02, (name, surface, p, msg)
    axes = {"hat": (origin[0], world(q, 0, 0.0, L_HAT))}
    for side, b in (("r", 1), ("l", 4)):
        axes[f"thigh_{side}"] = (origin[b], origin[b + 1])
        axes[f"shank_{side}"] = (origin[b + 1], origin[b + 2])
        axes[f"foot_{side}"] = (origin[b + 2], world(q, b + 2, *TOE))
        axes[f"heel_{side}"] = (origin[b + 2], world(q, b + 2, *HEEL))
    for name, (p0, p1) in axes.items():
        for s in np.linspace(0.0, 1.0, 51):
            point = p0 + s * (p1 - p0)
            for surface in SURFACES:
                if surface in ("knee_bolster", "steering_wheel"):
                    continue
                p, inside = penetration(point, surface)
                # bones stay on the cabin side; the foot's skin may compress by < 2 cm
                limit = 0.02 if name.startswith(("foot", "heel")) and s > 0.9 else 0.0
                assert not inside or p <= limit, (name, s, surface, p, msg)


def test_joints_above_the_floor_and_hip_on_the_seat(seated):
    _, y, _ = seated
    q = y[:9]
    phi, origin = segment_frames(q)
    msg = describe(y)
    for b in (1, 4):
        knee, ankle = origin[b + 1], origin[b + 2]
        assert knee[1] > 0.15, msg
        assert ankle[1] > 0.03, msg
        # ankles behind (rearward of) the toepan
        assert penetration(ankle, "toepan")[0] < 0.0, msg
    hip = origin[0]
    p_pan, inside = penetration(hip, "seat_pan")
    assert inside, msg  # the hip is over the seat pan
    assert -0.12 < p_pan < 0.0, msg  # ... above it, by less than 12 cm
    assert penetration(hip, "seat_back")[0] < 0.0, msg  # in front of the seat back
    # near the nominal hip of a seated driver (SPEC section 5: near (-0.73, 0.29), i.e.
    # (0.15, 0.12) m from SPEC's bight; the calibrated seat carries it along)
    assert math.hypot(hip[0] - NOMINAL_HIP[0], hip[1] - NOMINAL_HIP[1]) < 0.15, msg


def test_external_forces_balance_body_weight(seated):
    from brake_env.simulator.derivative import D_EXT_X, D_EXT_Y, D_SEAT_X, D_SEAT_Y, evaluate

    params, y, _ = seated
    _, diag, ok = evaluate(y, np.full(6, 0.005), params)
    assert ok
    msg = (f"external force ({diag[D_EXT_X]:.2f}, {diag[D_EXT_Y]:.2f}) N vs weight "
           f"{WEIGHT:.2f} N; {describe(y)}")
    print("\n" + msg)
    assert diag[D_EXT_Y] == pytest.approx(WEIGHT, rel=0.01), msg
    assert abs(diag[D_EXT_X]) < 5.0, msg
    # The same forces from the SPEC laws on the independent kinematics.
    totals, _, _ = external_forces(y)
    total = sum(totals.values())
    assert diag[D_EXT_X] == pytest.approx(total[0], abs=1e-3 + 1e-6 * WEIGHT), totals
    assert diag[D_EXT_Y] == pytest.approx(total[1], abs=1e-3 + 1e-6 * WEIGHT), totals
    seat = totals["seat_pan"] + totals["seat_back"]
    assert diag[D_SEAT_X] == pytest.approx(seat[0], abs=1e-3)
    assert diag[D_SEAT_Y] == pytest.approx(seat[1], abs=1e-3)


def test_near_rest(seated):
    params, y, _ = seated
    qd = y[9:18]
    assert np.max(np.abs(qd)) < 0.1, f"q_dot = {np.round(qd, 4)}; {describe(y)}"
    # kinetic energy below 1 mJ per kg of body mass
    from brake_env.model.body import dynamics

    mass_matrix, _ = dynamics(y[:9], qd, params)
    kinetic = 0.5 * qd @ mass_matrix @ qd
    assert kinetic < 1e-3 * 76.6, kinetic


def test_back_on_the_seat_back_and_feet_on_the_floor(seated):
    _, y, _ = seated
    totals, per_foot, pens = external_forces(y)
    msg = describe(y)
    back = [p for seg, law, name, p in pens if law == "back" and name == "seat_back"]
    assert len(back) == 3                         # L5, T4 and the shoulder blades
    assert max(back) > 0.0, (back, msg)          # the back rests on the seat back
    assert totals["seat_back"] @ surface_frame("seat_back")[2] > 10.0, (totals, msg)
    for seg in (3, 6):                           # both feet touch the floorpan or toepan
        foot = [p for s, law, name, p in pens if s == seg]
        assert max(foot) > 0.0, (seg, msg)
        assert per_foot[seg] > 2.0, (seg, per_foot, msg)
    thighs = [p for seg, law, name, p in pens if law == "thigh"]
    assert sum(p > 0 for p in thighs) >= 30, msg  # thighs on the seat pan


def gap(point, surface):
    """Distance (m) of a point in front of a surface (negative: penetrating), or None when the
    point is beyond the surface's extent."""
    p, inside = penetration(point, surface)
    return -p if inside else None


def test_settled_posture_touches_every_surface_as_intended(seated):
    """Each intended contact of the relaxed posture, landmark by landmark: L5 and T4 on the seat
    back, the thighs on the seat pan, both heels on the floorpan, the left toes on the toepan and
    the right foot's sole on the brake pedal's pad (issue 24), each touching (gap <= 5 mm) and
    none sunk in (back and foot elements <= 25 mm; SPEC section 5: thighs on the pan, back on
    the seat back, both feet on floor/toepan, nothing through)."""
    _, y, _ = seated
    q = y[:9]
    msg = describe(y)
    touch, sunk = 0.005, 0.025
    gaps = {}
    for k, (lx, ly) in enumerate(BACK_POINTS):
        gaps[f"back_{k}/seat_back"] = gap(world(q, 0, lx, ly), "seat_back")
    for side, seg in (("r", 3), ("l", 6)):
        gaps[f"heel_{side}/floorpan"] = gap(world(q, seg, *HEEL), "floorpan")
        if side == "l" or not CONTACTS.pedal_pad:
            gaps[f"toe_{side}/toepan"] = gap(world(q, seg, *TOE), "toepan")
    if CONTACTS.pedal_pad:
        pad = pedal_pad_force(q, y[9:18])
        gaps["sole_r/pedal"] = -pad[5] if pad[5] >= 0.0 else None
    report = ", ".join(f"{name} {1e3 * g:.1f} mm" if g is not None else f"{name} off the extent"
                       for name, g in gaps.items())
    print(f"\ngaps (negative = penetrating): {report}; {msg}")
    for name, g in gaps.items():
        assert g is not None and -sunk <= g <= touch, (name, g, report, msg)
    # no back or foot element sunk into any surface by more than 25 mm
    _, _, pens = external_forces(y)
    for seg, law, name, p in pens:
        if law in ("back", "foot"):
            assert p <= sunk, (seg, law, name, p, msg)
    # the thighs on the seat pan: the hip-end elements of each thigh press into it, and so does
    # most of each thigh (the knee end may lift off near the pan's front edge)
    for seg in (1, 4):
        thigh = [p for s, law, name, p in pens if s == seg and law == "thigh"]
        assert len(thigh) == 30
        assert thigh[0] > 0.0, (seg, thigh[0], msg)
        assert sum(p > 0.0 for p in thigh) >= 15, (seg, np.round(thigh, 4), msg)


def test_thigh_count_of_the_calibration_matches_the_independent_model(seated):
    """``agents.calibration.thighs_on_seat_pan`` (the calibration's seated fit, from the code's
    kinematics and contact law) counts the same thigh elements on the seat pan as the
    independent kinematics here."""
    from agents.calibration import MIN_THIGH_CONTACT, thighs_on_seat_pan

    params, y, _ = seated
    _, _, pens = external_forces(y)
    counts = tuple(sum(p > 0.0 for s, law, name, p in pens if s == seg and law == "thigh")
                   for seg in (1, 4))
    assert thighs_on_seat_pan(params) == counts
    assert min(counts) >= MIN_THIGH_CONTACT


def test_max_penetration_diagnostic_is_the_deepest_element(seated):
    """``max_penetration`` (the crash's penetration check) is the deepest element in any surface
    it acts against, within the surface's extent: here the thighs' hip ends in the seat pan."""
    from brake_env.simulator.derivative import D_PENETRATION, evaluate

    params, y, _ = seated
    _, diag, ok = evaluate(y, np.full(6, 0.005), params)
    assert ok
    _, _, pens = external_forces(y)
    deepest = max(pens, key=lambda row: row[3])
    assert diag[D_PENETRATION] == pytest.approx(deepest[3], abs=1e-9), deepest
    assert deepest[1] == "thigh" and deepest[2] == "seat_pan", deepest


def test_the_relaxed_driver_sinks_into_the_seat_as_into_a_car_seat(seated):
    """A car seat's static sink is 30-60 mm (crash_contacts_and_pulses.md section 1.1); the
    relaxed driver's deepest thigh element sinks that far into the progressive seat (issue 24),
    within its 95 mm of foam and tissue, and no foot element passes its published law's 10 mm
    range.  The publication's linear cushion alone lets the thighs' hip ends sink deeper (657.12
    N/m per element carrying about 720 N over 40 of 60 elements); v0's plate, 1000 times
    stiffer than the cushion, held them near the 20 mm travel."""
    _, y, _ = seated
    _, _, pens = external_forces(y)
    seat = max((row for row in pens if row[1] in ("thigh", "back")), key=lambda row: row[3])
    foot = max((row for row in pens if row[1] == "foot"), key=lambda row: row[3])
    assert 0.030 <= seat[3] <= 0.060, (seat, describe(y))
    assert foot[3] <= 0.010, (foot, describe(y))
    from brake_env.presets import version_defaults
    from brake_env.simulator.derivative import D_SEAT_PENETRATION, evaluate
    from brake_env.simulator.seated import seated_state

    depths = {}
    for name, params in (("linear", ModelParams().replace(contacts={"seat_densified_ratio": 0.0,
                                                                   "seat_bottoming_ratio": 0.0})),
                         ("v0", version_defaults("v0"))):
        _, diag, ok = evaluate(seated_state(params), np.full(6, 0.005), params)
        assert ok
        depths[name] = diag[D_SEAT_PENETRATION]
    assert depths["linear"] > seat[3] + 0.005 and depths["v0"] < 0.025, depths


# ---------------------------------------------------------------------------------------------
# Cache


def test_seated_state_is_cached(seated):
    from brake_env.simulator.seated import seated_state

    params, y, _ = seated
    start = time.perf_counter()
    again = seated_state(params)
    elapsed = time.perf_counter() - start
    assert elapsed < 0.1, elapsed
    assert again.tobytes() == y.tobytes()
    # a copy: mutating the result does not corrupt the cache
    again[0] += 1.0
    assert seated_state(params).tobytes() == y.tobytes()
    # an equal record (rebuilt from JSON) hits the same entry
    assert seated_state(ModelParams.from_json(params.to_json())).tobytes() == y.tobytes()


def test_code_digest_ignores_docstrings_and_comments_but_not_code():
    import ast

    from brake_env.simulator.seated import _without_docstrings

    def digest(source):
        return ast.dump(_without_docstrings(ast.parse(source)))

    base = 'def f(x):\n    """Twice x."""\n    return 2 * x  # why\n\nK = 1.0\n"""K\'s unit."""\n'
    assert digest(base) == digest(base.replace("Twice x.", "Double").replace("# why", ""))
    assert digest(base) == digest(base.replace('"""K\'s unit."""', ""))
    assert digest(base) != digest(base.replace("2 * x", "3 * x"))
    assert digest(base) != digest(base.replace("K = 1.0", "K = 1.5"))
    assert digest('def f():\n    """Only a docstring."""\n') == digest("def f():\n    pass\n")


def test_parameter_change_changes_hash_and_cache_key(cache_dir):
    from brake_env.simulator.seated import _cache_file

    p = ModelParams()
    changed = p.replace(contacts={"friction": 0.9})
    assert changed.hash != p.hash
    assert _cache_file(changed) != _cache_file(p)
    assert p.hash in _cache_file(p).name and changed.hash in _cache_file(changed).name
    assert _cache_file(p).parent == Path(os.environ["BRAKE_ENV_CACHE"])


def test_disk_cache_written_by_another_process_has_the_same_bits(seated, tmp_path):
    params, y, _ = seated
    code = ("from brake_env.simulator.seated import seated_state; seated_state()")
    env = dict(os.environ, BRAKE_ENV_CACHE=str(tmp_path))
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=600,
                   capture_output=True)
    from brake_env.machine import machine_record, platform_key

    machine = platform_key(machine_record())
    stored = np.load(tmp_path / f"seated-{params.hash}-{code_digest()}-{machine}.npy")
    assert stored.tobytes() == y.tobytes()


def test_the_disk_cache_is_keyed_by_the_machine(cache_dir, monkeypatch):
    """A seated state computed on another machine or software stack (a home folder shared by
    Dask workers on several hosts) is not picked up: the file name carries the platform key."""
    from brake_env.simulator import seated as seated_module

    here = seated_module._cache_file(ModelParams())
    other = {**seated_module.machine_record(), "numba_cpu": "another-cpu"}
    monkeypatch.setattr(seated_module, "machine_record", lambda: other)
    assert seated_module._cache_file(ModelParams()) != here


@pytest.mark.parametrize("cabin", [{}, {"seat_bight": (-0.80, 0.27), "toepan_angle_deg": 45.0}])
def test_posture_fit_agrees_with_scipy_least_squares(cabin):
    """The fitted starting posture (Levenberg-Marquardt in plain float operations, so that its
    bits do not depend on the CPU's LAPACK kernels) is scipy's least-squares solution of the same
    landmark conditions, to round-off, and meets them to 1e-9 m."""
    from scipy.optimize import least_squares

    from brake_env.simulator import seated as seated_module

    params = ModelParams().replace(cabin=cabin) if cabin else ModelParams()
    captured = {}

    def capture(residual, guess):
        captured["residual"], captured["guess"] = residual, guess
        return original(residual, guess)

    original = seated_module.fit_least_squares
    seated_module.fit_least_squares = capture
    try:
        q = seated_module.initial_posture(params)
    finally:
        seated_module.fit_least_squares = original
    reference = least_squares(captured["residual"], captured["guess"], xtol=1e-15, ftol=1e-15,
                              gtol=1e-15)
    np.testing.assert_allclose(q, reference.x, rtol=0, atol=1e-11)
    assert np.max(np.abs(captured["residual"](q))) < 1e-9


def test_least_squares_fit_of_a_known_problem():
    """fit_least_squares on a problem with a known answer: the Rosenbrock valley as residuals
    (10 (x1 - x0^2), 1 - x0), minimum at (1, 1), from the classic start (-1.2, 1)."""
    from brake_env.simulator.seated import fit_least_squares

    x, worst = fit_least_squares(lambda x: np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]]),
                                 np.array([-1.2, 1.0]))
    np.testing.assert_allclose(x, [1.0, 1.0], rtol=0, atol=1e-12)
    assert worst < 1e-12


def test_least_squares_fit_names_a_non_finite_start():
    from brake_env.simulator.seated import fit_least_squares

    with pytest.raises(ValueError, match="not all finite"):
        fit_least_squares(lambda x: np.array([x[0], math.nan]), np.array([1.0]))
