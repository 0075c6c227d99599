"""The parameter record (brake_env.params): JSON round trip, stable hash, validation, SPEC defaults.

Independent references: the SPEC tables (sections 1-5) written here as literal numbers, the
``json`` module itself, and a fresh Python process for the stability of the hash.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

from brake_env.params import (
    MUSCLE_NAMES,
    BodyParams,
    CabinParams,
    ModelParams,
    SegmentParams,
    winter_segments,
)

REL = 1e-12


def _leaves(obj, path=()):
    """(path, value) of every numeric leaf of a to_dict() tree (bools excluded)."""
    if isinstance(obj, dict):
        for key, value in obj.items():
            yield from _leaves(value, (*path, key))
    elif isinstance(obj, list | tuple):
        for index, value in enumerate(obj):
            yield from _leaves(value, (*path, index))
    elif isinstance(obj, int | float) and not isinstance(obj, bool):
        yield path, obj


def _set(data, path, value):
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


def _dotted(path):
    """'group.field' part of a leaf path (string keys only): what an error message must name."""
    return ".".join(k for k in path if isinstance(k, str))


def _plain(params: ModelParams) -> dict:
    """A JSON-plain (lists, no tuples) copy of the record's dict."""
    return json.loads(params.to_json())


# ---------------------------------------------------------------------------------------------
# JSON round trip and hash


def test_json_round_trip_default():
    p = ModelParams()
    text = p.to_json()
    back = ModelParams.from_json(text)
    assert back == p
    assert back.to_json() == text
    assert back.hash == p.hash
    # Tuples come back as tuples (not lists), so the records stay hashable and comparable.
    assert isinstance(back.muscles.max_force, tuple)
    assert isinstance(back.passive.range_of_motion_deg[0], tuple)


def test_json_round_trip_modified_values_exact():
    # Values that do not print as short decimals must still round-trip bit for bit.
    p = ModelParams().replace(muscles={"damping": 1.0 / 3.0, "max_force": (1705.0, 1770.0,
                                                                          663.0, 7403.0,
                                                                          1639.0, math.pi * 1e3)},
                              contacts={"friction": 0.1 + 0.2, "thigh_count": 25},
                              passive={"range_of_motion_deg": ((-31.0, 150.0), (-150.0, 4.0),
                                                               (-55.0, 55.0))})
    back = ModelParams.from_json(p.to_json())
    assert back == p
    assert back.muscles.damping == 1.0 / 3.0
    assert back.muscles.max_force[5] == math.pi * 1e3
    assert back.contacts.friction == 0.1 + 0.2
    assert back.contacts.thigh_count == 25
    # Also through compact JSON (indent=None).
    assert ModelParams.from_json(p.to_json(indent=None)) == p


def test_hash_format_and_key_order_independence():
    p = ModelParams()
    h = p.hash
    assert len(h) == 16 and all(c in "0123456789abcdef" for c in h)
    data = _plain(p)

    def reverse(obj):
        if isinstance(obj, dict):
            return {k: reverse(obj[k]) for k in reversed(list(obj))}
        return obj

    assert ModelParams.from_dict(reverse(data)).hash == h


def test_hash_is_kept_per_record_and_survives_pickling():
    """The digest is computed once per record (it keys every trial's cache): a copy with a
    change gets its own, the original keeps its own, and a pickled record carries the same."""
    p = ModelParams()
    h = p.hash
    assert p.__dict__["hash"] == h  # kept on the record, not recomputed per access
    canonical = json.dumps(json.loads(p.to_json()), sort_keys=True, separators=(",", ":"))
    assert h == hashlib.sha256(canonical.encode()).hexdigest()[:16]
    q = p.replace(contacts={"friction": 0.8})
    assert q.hash != h and p.hash == h
    back = pickle.loads(pickle.dumps(q))
    assert back == q and back.hash == q.hash
    assert ModelParams.from_json(q.to_json()).hash == q.hash


def _hashes_in_subprocess(json_text: str, seed: str) -> list[str]:
    """Hashes of the default record and of the record in ``json_text``, computed by a fresh
    interpreter with the given PYTHONHASHSEED."""
    code = ("import sys; from brake_env.params import ModelParams; "
            "print(ModelParams().hash); print(ModelParams.from_json(sys.stdin.read()).hash)")
    env = dict(os.environ, PYTHONHASHSEED=seed)
    out = subprocess.run([sys.executable, "-c", code], input=json_text, env=env,
                         capture_output=True, text=True, check=True, timeout=120)
    return out.stdout.split()


def test_hash_stable_across_processes():
    p = ModelParams()
    q = p.replace(contacts={"friction": 0.8}, belts={"slack": 0.01})
    assert p.hash != q.hash
    for seed in ("0", "12345"):
        assert _hashes_in_subprocess(q.to_json(), seed) == [p.hash, q.hash]


@pytest.mark.parametrize("group, values", [
    ("muscles", {"damping": 0.001 * (1 + 1e-12)}),
    ("muscles", {"ankle_reference_deg": 89.0}),
    ("contacts", {"friction": 0.9}),
    ("body", {"gravity": 9.80665}),
    ("cabin", {"toepan_angle_deg": 44.0}),
    ("integrator", {"rtol": 1e-4}),
    ("protocol", {"seated_duration": 2.5}),
])
def test_hash_changes_with_one_value(group, values):
    p = ModelParams()
    q = p.replace(**{group: values})
    assert q != p
    assert q.hash != p.hash
    # Changing it back restores the hash.
    original = {k: getattr(getattr(p, group), k) for k in values}
    assert q.replace(**{group: original}).hash == p.hash


# ---------------------------------------------------------------------------------------------
# Validation


def test_from_json_rejects_unknown_keys():
    data = _plain(ModelParams())
    data["muscles"]["bogus_gain"] = 1.0
    with pytest.raises(ValueError, match=r"muscles.*bogus_gain"):
        ModelParams.from_json(json.dumps(data))
    data = _plain(ModelParams())
    data["not_a_group"] = {}
    with pytest.raises(ValueError, match="not_a_group"):
        ModelParams.from_json(json.dumps(data))
    data = _plain(ModelParams())
    data["body"]["thigh"]["colour"] = "red"
    with pytest.raises(ValueError, match=r"thigh.*colour"):
        ModelParams.from_json(json.dumps(data))


@pytest.mark.parametrize("path, value, name", [
    (("body", "thigh", "mass"), -7.66, "body.thigh.mass"),
    (("body", "hat", "inertia"), 0.0, "body.hat.inertia"),
    (("body", "foot", "length"), float("nan"), "body.foot.length"),
    (("body", "gravity"), float("inf"), "body.gravity"),
    (("muscles", "max_force", 5), float("nan"), "muscles.max_force"),
    (("muscles", "slack_length", 1), -0.334, "muscles.slack_length"),
    (("muscles", "optimal_length", 0), 0.0, "muscles.optimal_length"),
    (("muscles", "fv_gmax"), 0.9, "muscles.fv_gmax"),
    (("muscles", "min_stimulation"), 1.5, "muscles.min_stimulation"),
    (("muscles", "activation_time"), float("nan"), "muscles.activation_time"),
    (("contacts", "friction"), -0.1, "contacts.friction"),
    (("contacts", "friction"), float("nan"), "contacts.friction"),
    (("contacts", "foot_a"), float("nan"), "contacts.foot_a"),
    (("contacts", "thigh_stiffness"), -657.12, "contacts.thigh_stiffness"),
    (("integrator", "rtol"), float("nan"), "integrator.rtol"),
    (("passive", "stop_stiffness"), -1.0, "passive.stop_stiffness"),
    (("belts", "slack"), float("nan"), "belts.slack"),
    (("belts", "damping_onset_force"), -1.0, "belts.damping_onset_force"),
])
def test_from_json_rejects_bad_values_naming_the_parameter(path, value, name):
    data = _plain(ModelParams())
    _set(data, path, value)
    text = json.dumps(data)  # NaN / Infinity tokens are what json.dumps writes for them
    with pytest.raises(ValueError) as info:
        ModelParams.from_json(text)
    assert name in str(info.value), str(info.value)


def test_from_json_rejects_wrong_tuple_length_and_type():
    data = _plain(ModelParams())
    data["muscles"]["width"] = data["muscles"]["width"][:5]
    with pytest.raises(ValueError, match="muscles.width"):
        ModelParams.from_json(json.dumps(data))
    data = _plain(ModelParams())
    data["muscles"] = [1, 2, 3]
    with pytest.raises(ValueError, match="muscles"):
        ModelParams.from_json(json.dumps(data))
    data = _plain(ModelParams())
    data["body"]["thigh"]["mass"] = "heavy"
    with pytest.raises(ValueError, match="body.thigh.mass"):
        ModelParams.from_json(json.dumps(data))


# Every numeric leaf of the record, set to NaN, must be rejected with an error naming it: a NaN
# geometry, count or damping cannot be physical and otherwise only surfaces deep inside the
# compiled model (or not at all).
@pytest.mark.parametrize("group", ["body", "muscles", "passive", "contacts", "belts", "cabin",
                                   "protocol", "integrator"])
def test_every_numeric_field_rejects_nan(group):
    base = _plain(ModelParams())
    accepted = []
    unnamed = []
    for path, _ in _leaves(base[group], (group,)):
        data = _plain(ModelParams())
        _set(data, path, float("nan"))
        try:
            ModelParams.from_dict(data)
        except ValueError as err:
            if _dotted(path) not in str(err):
                unnamed.append((path, str(err)))
        else:
            accepted.append(path)
    assert not accepted and not unnamed, (f"NaN accepted at {accepted}; rejected without "
                                          f"naming the parameter: {unnamed}")


@pytest.mark.parametrize("group", ["body", "muscles", "passive", "contacts", "belts", "cabin",
                                   "protocol", "integrator"])
def test_every_numeric_field_rejects_a_number_too_large_for_a_float(group):
    """JSON allows integers of any length; Python's float() of one over 1.8e308 raises an
    OverflowError, which must come out as the ValueError that names the parameter."""
    huge = 10**400
    unnamed = []
    for path, _ in _leaves(_plain(ModelParams())[group], (group,)):
        data = _plain(ModelParams())
        _set(data, path, huge)
        with pytest.raises(ValueError) as info:
            ModelParams.from_dict(data)
        if _dotted(path) not in str(info.value):
            unnamed.append((path, str(info.value)))
    assert not unnamed, unnamed


@pytest.mark.parametrize("group, values, name", [
    ("contacts", {"thigh_count": 100_000_000}, "contacts.thigh_count"),
    ("contacts", {"foot_regions": ((0.0, 0.3, 10**6), (0.3, 0.6, 6), (0.6, 1.0, 8))},
     "contacts.foot_regions[0]"),
    ("integrator", {"pulse_sample_dt": 1e-10}, "integrator.pulse_sample_dt"),
    ("integrator", {"pulse_sample_dt": 0.01}, "integrator.pulse_sample_dt"),
    ("integrator", {"max_steps": 2**64}, "integrator.max_steps"),
    ("contacts", {"foot_regions": ((0.0, 0.5, 150), (0.5, 1.0, 150))}, "contacts.foot_regions"),
    ("contacts", {"back_points": ((-0.2, 0.1),) * 201}, "contacts.back_points"),
    ("protocol", {"hold_duration": 1e6}, "protocol.hold_duration"),
    ("contacts", {"thigh_count": 1}, "contacts.thigh_count"),
    ("contacts", {"thigh_damping": -57.92}, "contacts.thigh_damping"),
    ("passive", {"joint_damping": -0.5}, "passive.joint_damping"),
    ("belts", {"lap_strain_at_reference": 0.0}, "belts.lap_strain_at_reference"),
    ("body", {"gravity": -9.81}, "body.gravity"),
    ("muscles", {"max_velocity": 0.0}, "muscles.max_velocity"),
])
def test_replace_rejects_unphysical_values(group, values, name):
    with pytest.raises(ValueError) as info:
        ModelParams().replace(**{group: values})
    assert name in str(info.value), str(info.value)


def test_replace_validates_group_and_field_names():
    p = ModelParams()
    with pytest.raises(ValueError, match="bogus"):
        p.replace(bogus={"x": 1})
    with pytest.raises(ValueError, match="not_a_field"):
        p.replace(muscles={"not_a_field": 1.0})
    with pytest.raises(ValueError, match="MuscleParams"):
        p.replace(muscles={"not_a_field": 1.0})
    # A valid replace changes exactly that field and leaves the original untouched.
    q = p.replace(contacts={"friction": 0.7})
    assert q.contacts.friction == 0.7 and p.contacts.friction == 1.0
    assert q.muscles == p.muscles and q.body == p.body
    assert dataclass_fields_equal_except(p.contacts, q.contacts, {"friction"})


def dataclass_fields_equal_except(a, b, names):
    da, db = a.__dict__, b.__dict__
    return all(da[k] == db[k] for k in da if k not in names)


# ---------------------------------------------------------------------------------------------
# Defaults equal the SPEC values


def test_body_defaults_match_spec_table():
    b = ModelParams().body
    assert b.body_mass == pytest.approx(76.6, rel=1e-12) and b.gravity == 9.81
    # SPEC section 1 table (printed to 4-5 digits): mass, length, |COM y|, inertia.
    table = {
        "hat": (51.935, 0.490, 0.3067, 3.068),
        "thigh": (7.660, 0.4288, 0.1857, 0.1469),
        "shank": (3.562, 0.4305, 0.1864, 0.0602),
        "foot": (1.111, 0.266, None, 0.0178),
    }
    for name, (mass, length, com, inertia) in table.items():
        seg = getattr(b, name)
        assert seg.mass == pytest.approx(mass, abs=6e-4), name
        assert seg.length == pytest.approx(length, abs=6e-5), name
        assert seg.inertia == pytest.approx(inertia, abs=6e-4), name
        if com is not None:
            assert seg.com[0] == 0.0
            assert abs(seg.com[1]) == pytest.approx(com, abs=6e-5), name
    # Exact Winter fractions.
    assert b.thigh.mass == pytest.approx(0.100 * 76.6, rel=REL)
    assert b.thigh.mass == pytest.approx(7.66, rel=REL)
    assert b.hat.length == pytest.approx(0.49, rel=REL)
    assert b.hat.mass == pytest.approx(0.678 * 76.6, rel=REL)
    assert b.hat.inertia == pytest.approx(0.678 * 76.6 * (0.496 * 0.49) ** 2, rel=REL)
    assert b.thigh.inertia == pytest.approx(7.66 * (0.323 * 0.245 * 1.75) ** 2, rel=REL)
    assert b.shank.inertia == pytest.approx(0.0465 * 76.6 * (0.302 * 0.246 * 1.75) ** 2,
                                            rel=REL)
    # Foot: m (0.475 L)^2 with L = 0.266; the SPEC's 1.111 kg is 0.0145 * 76.6 rounded.
    assert b.foot.inertia == pytest.approx(1.111 * (0.475 * 0.266) ** 2, rel=5e-4)
    assert b.foot.inertia == pytest.approx(0.0145 * 76.6 * (0.475 * 0.266) ** 2, rel=REL)
    assert b.foot.com == (0.0747, -0.0341)
    # COM toward the shoulder on the HAT (+y), toward the distal joint on the legs (-y).
    assert b.hat.com[1] == pytest.approx(0.626 * 0.49, rel=REL)
    assert b.thigh.com[1] == pytest.approx(-0.433 * 0.245 * 1.75, rel=REL)
    assert b.shank.com[1] == pytest.approx(-0.433 * 0.246 * 1.75, rel=REL)
    assert (b.heel_x, b.toe_x, b.plantar_y) == (-0.0583, 0.1577, -0.0683)
    assert b.weight == pytest.approx(76.6 * 9.81, rel=REL)
    assert isinstance(b.thigh, SegmentParams)


def _segment_mass(b):
    return b.hat.mass + 2 * (b.thigh.mass + b.shank.mass + b.foot.mass)


def test_segment_masses_add_up_to_body_mass():
    # Winter fractions 0.678 + 2 (0.100 + 0.0465 + 0.0145) = 1
    b = ModelParams().body
    assert _segment_mass(b) == pytest.approx(76.6, rel=1e-12)
    assert b.weight == pytest.approx(_segment_mass(b) * 9.81, rel=1e-12)


def test_body_mass_is_derived_from_the_segments():
    # The total mass cannot disagree with the segments; another subject is scaled with Winter.
    with pytest.raises(ValueError, match="body_mass"):
        ModelParams().replace(body={"body_mass": 90.0})
    b = BodyParams(**winter_segments(90.0, 1.85))
    assert _segment_mass(b) == pytest.approx(90.0, rel=1e-12)
    assert b.body_mass == pytest.approx(90.0, rel=1e-12)
    assert b.thigh.length == pytest.approx(0.245 * 1.85, rel=1e-12)


def test_muscle_defaults_match_spec_table_1():
    m = ModelParams().muscles
    assert MUSCLE_NAMES == ("glutei", "hamstrings", "rectus_femoris", "vasti", "gastrocnemius",
                            "soleus")
    # name: Fmax, L at q=0, L_slack, L_CEopt, W, d_hip, d_knee, d_ankle  (SPEC section 2)
    table = {
        "glutei": (1705, 0.271, 0.157, 0.200, 0.625, -0.062, 0, 0),
        "hamstrings": (1770, 0.383, 0.334, 0.104, 1.197, -0.072, -0.034, 0),
        "rectus_femoris": (663, 0.474, 0.398, 0.081, 1.443, 0.034, 0.050, 0),
        "vasti": (7403, 0.271, 0.223, 0.093, 0.627, 0, 0.042, 0),
        "gastrocnemius": (1639, 0.404, 0.420, 0.055, 0.888, 0, -0.020, -0.053),
        "soleus": (3883, 0.201, 0.245, 0.055, 1.039, 0, 0, -0.053),
    }
    fields = ("max_force", "length_at_zero", "slack_length", "optimal_length", "width",
              "moment_arm_hip", "moment_arm_knee", "moment_arm_ankle")
    for i, name in enumerate(MUSCLE_NAMES):
        for field_name, expected in zip(fields, table[name], strict=True):
            assert getattr(m, field_name)[i] == expected, (name, field_name)
    assert m.max_force[5] == 3883.0
    assert (m.fv_a, m.fv_gmax, m.max_velocity, m.damping) == (0.25, 1.5, 10.0, 0.001)
    assert (m.activation_time, m.deactivation_time, m.min_stimulation) == (0.010, 0.040, 0.005)
    assert m.see_strain_at_max_force == 0.04
    # [default -> calibrated] SPEC section 2's +90 deg switch became an angle, calibrated
    # against Table 2 (SPEC section 10)
    assert m.ankle_reference_deg == 61.1 and m.activation_dynamics is True


def test_passive_contact_belt_cabin_protocol_defaults_match_spec():
    p = ModelParams()
    assert p.passive.joint_damping == 0.5
    assert p.passive.range_of_motion_deg == ((-30.0, 160.0), (-160.0, 5.0), (-60.0, 60.0))
    c = p.contacts
    # [default -> calibrated] the forefoot's elements end at 0.95 of the heel-to-toe line (issue
    # 24; SPEC section 4's layout ends them at the toe tip)
    assert c.foot_regions == ((0.0, 0.3, 8), (0.3, 0.6, 6), (0.6, 0.95, 8))
    assert (c.foot_a, c.foot_b, c.foot_c, c.foot_d, c.foot_e) == (8839.0, 1.066, 376.8, 0.4456,
                                                                  0.3896)
    assert (c.thigh_count, c.thigh_extent, c.thigh_offset) == (30, 0.85, 0.07)
    assert (c.thigh_stiffness, c.thigh_damping) == (657.12, 57.92)
    # [default -> calibrated] back-contact depth and friction v0 (SPEC section 10; SPEC section
    # 4 had (-0.09, 0.08), (-0.10, 0.40) and 0.05 m/s); the published stiffness, damping and
    # friction coefficient stay
    assert c.back_points == ((-0.156, 0.08), (-0.166, 0.40))
    assert (c.back_stiffness, c.back_damping) == (19715.0, 1737.5)
    assert (c.friction, c.friction_velocity) == (1.0, 0.075)
    b = p.belts
    assert (b.lap_anchor, b.shoulder_anchor) == ((-0.95, 0.10), (-1.10, 0.95))
    # [default changed] the shoulder belt's resultant at mid-sternum; the publication's
    # substernum stays in the hardin2004 preset
    assert (b.lap_point, b.shoulder_point) == ((0.12, 0.10), (0.10, 0.40))
    assert p.with_restraints("hardin2004").belts.shoulder_point == (0.11, 0.30)
    assert (b.lap_strain_at_reference, b.shoulder_strain_at_reference) == (0.15, 1.00)
    assert b.reference_force == 11120.0 and b.slack == 0.0
    # [default changed] webbing hysteresis and damping (SPEC section 10, restraints.md section
    # 6); the stiffness stays the publication's (derived from the elongations, no override)
    assert (b.damping_ratio, b.unloading_ratio) == (0.2, 4.0)
    assert b.damping_onset_force == 100.0   # [default added] no force jump at the lock
    assert (b.lap_stiffness, b.shoulder_stiffness) == (0.0, 0.0)
    # [default added] beyond the publication's 2 cm the seat stiffens progressively through its
    # 95 mm of foam and tissue, to 30 times the cushion's stiffness, then the bone meets the pan
    # (300 times: v0 had a 1000x plate from 2 cm on), and the feet beyond 10 mm through their
    # 20 mm of heel pad and sole (issue 24)
    assert (c.seat_cushion_travel, c.seat_bottoming_ratio) == (0.020, 300.0)
    assert (c.seat_material_depth, c.seat_densified_ratio) == (0.095, 30.0)
    assert (c.foot_law_range, c.foot_material_depth, c.foot_bottomed_stiffness) == (
        0.010, 0.020, 1.0e6)
    lossless = p.with_restraints("hardin2004").belts
    assert lossless.unloading_ratio == 1.0
    published = p.with_restraints("hardin2004").contacts
    assert (published.seat_bottoming_ratio, published.seat_densified_ratio,
            published.foot_bottomed_stiffness, published.pedal_pad) == (0.0, 0.0, 0.0, False)
    assert lossless.damping_ratio == 0.0 and (lossless.lap_stiffness,
                                              lossless.shoulder_stiffness) == (0.0, 0.0)
    assert (lossless.lap_strain_at_reference, lossless.shoulder_strain_at_reference,
            lossless.reference_force) == (0.15, 1.00, 11120.0)
    # [default -> calibrated] cabin placement, recline and toepan (SPEC section 10): SPEC
    # section 5 has the bight at (-0.88, 0.17), the seat back 25 deg from vertical and the
    # toepan at 45 deg
    cab = p.cabin
    assert cab.seat_bight == (-0.891, 0.212) and cab.seat_back_angle_deg == 30.6
    assert cab.seat_pan_angle_deg == 6.2
    assert cab.seat_pan_length == pytest.approx(math.hypot(0.48, 0.12), rel=1e-15)
    assert cab.seat_back_length == pytest.approx(math.hypot(0.275, 0.589), rel=1e-15)
    assert (cab.toepan_angle_deg, cab.floorpan_length) == (52.1, 0.60)
    assert c.pedal_pad and (cab.pedal_along, cab.pedal_standoff) == (0.169, 0.020)
    assert cab.toepan_length == pytest.approx(0.30 * math.sqrt(2.0), rel=1e-15)
    assert (cab.junction_margin, cab.seat_back_extension) == (0.05, 0.25)
    # SPEC section 5's segments from the cabin's numbers (the calibrated defaults move the seat
    # and turn the toepan; with SPEC's bight and angles the numbers reproduce SPEC's points)
    spec_recline = math.degrees(math.atan2(0.275, 0.589))
    cab = CabinParams(seat_bight=(-0.88, 0.17), seat_back_angle_deg=spec_recline,
                      seat_pan_angle_deg=math.degrees(math.atan2(0.12, 0.48)),
                      toepan_angle_deg=45.0)
    assert np.allclose(cab.floorpan, ((-0.60, 0.0), (0.0, 0.0)), atol=1e-12)
    assert np.allclose(cab.toepan, ((0.0, 0.0), (0.30, 0.30)), atol=1e-12)
    assert np.allclose(cab.seat_pan, ((-0.88, 0.17), (-0.40, 0.29)), atol=1e-12)
    assert np.allclose(cab.seat_back, ((-1.155, 0.759), (-0.88, 0.17)), atol=1e-12)
    pr = p.protocol
    assert (pr.seated_duration, pr.ramp_duration, pr.hold_duration) == (2.0, 0.5, 0.5)
    assert pr.impact_time == 3.0 and pr.crash_margin == 0.05
    assert (pr.max_pedal_force, pr.max_heel_distance, pr.max_hat_com_height) == (1200.0, 0.30,
                                                                                 0.60)


def test_replace_accepts_json_lists_arrays_and_nested_groups():
    import numpy as np

    p = ModelParams()
    q = p.replace(contacts={"back_points": [[-0.18, 0.08], [-0.19, 0.40]]})
    assert q.contacts.back_points == ((-0.18, 0.08), (-0.19, 0.40))
    r = p.replace(contacts={"back_points": np.array([[-0.18, 0.08], [-0.19, 0.40]])})
    assert r == q and r.hash == q.hash
    s = p.replace(body={"hat": {"mass": 50.0, "length": 0.49, "com": [0.0, 0.3],
                                "inertia": 3.0}})
    assert s.body.hat.com == (0.0, 0.3) and s.body.hat.mass == 50.0
    assert ModelParams.from_json(q.to_json()) == q


@pytest.mark.parametrize("group, values, message", [
    ("belts", {"lap_anchor": 0.5}, r"belts.lap_anchor must hold 2 values \(x, y\), got 0.5"),
    ("belts", {"lap_anchor": [-0.95, 0.1, 7]}, r"belts.lap_anchor must hold 2 values"),
    ("contacts", {"chest_point": [0.1]}, r"contacts.chest_point must hold 2 values"),
    ("contacts", {"back_points": [0.1, 0.2]}, r"contacts.back_points\[0\] must hold 2 values"),
    ("contacts", {"back_points": 5}, r"contacts.back_points must be a list"),
    ("contacts", {"foot_regions": [[0.0, 1.0]]},
     r"contacts.foot_regions\[0\] must hold 3 values \(start, end, count\)"),
    ("contacts", {"foot_regions": []}, r"contacts.foot_regions must not be empty"),
    ("contacts", {"back_points": []}, r"contacts.back_points must not be empty"),
    ("contacts", {"friction": True}, r"contacts.friction must be a number, got True"),
    ("contacts", {"knee_bolster": 0.5}, r"contacts.knee_bolster is a switch"),
    ("muscles", {"activation_dynamics": 0}, r"muscles.activation_dynamics is a switch"),
    ("contacts", {"thigh_count": 30.5}, r"contacts.thigh_count must be a whole number"),
    ("muscles", {"max_force": 3.0}, r"muscles.max_force must be a list"),
    ("integrator", {"min_step": 0.01}, r"integrator.min_step \(0.01\) must be below "
                                      r"integrator.max_step"),
    ("integrator", {"method": 2}, r"integrator.method must be a name"),
])
def test_fields_of_the_wrong_type_or_shape_are_refused_by_name(group, values, message):
    """Every field is checked against its declared type when the record is built (from JSON,
    ``replace`` or the constructor), so a mistake is named at once, not deep in a run."""
    with pytest.raises(ValueError, match=message):
        ModelParams().replace(**{group: values})
    data = _plain(ModelParams())
    data[group].update(values)
    with pytest.raises(ValueError, match=message):
        ModelParams.from_dict(data)


def test_numbers_are_stored_as_their_declared_type():
    """An int in a float field and a whole float in an int field are the same parameters, with
    the same hash (a JSON file that writes 1 for 1.0 is not a different study)."""
    p = ModelParams()
    q = p.replace(contacts={"friction": 1, "thigh_count": 30.0})
    assert q == p and q.hash == p.hash
    assert type(q.contacts.friction) is float and type(q.contacts.thigh_count) is int
    r = p.replace(contacts={"thigh_count": np.int64(30), "friction": np.float32(1.0)})
    assert r.hash == p.hash


def test_groups_must_be_records_and_partial_segments_keep_their_other_values():
    with pytest.raises(ValueError, match="contacts must be a ContactParams record"):
        ModelParams().replace(contacts=5)
    with pytest.raises(ValueError, match="contacts must be a ContactParams record"):
        ModelParams(contacts=5)
    with pytest.raises(ValueError, match="body.hat must be a SegmentParams record"):
        ModelParams().replace(body={"hat": 5})
    default = ModelParams().body.hat
    for p in (ModelParams().replace(body={"hat": {"mass": 60.0}}),
              ModelParams.from_dict({"body": {"hat": {"mass": 60.0}}})):
        assert p.body.hat.mass == 60.0
        assert (p.body.hat.length, p.body.hat.com, p.body.hat.inertia) == (
            default.length, default.com, default.inertia)
