"""The crash ablation (agents/crash_ablation.py): the publication's record is SPEC's, the chain
of deviations ends on its target exactly and names what no step covers, and a short run gives
every column with the unchanged steps not simulated again."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from agents.crash_ablation import (
    ABLATION_STEPS,
    OTHER_DIFFERENCES,
    ablation_chain,
    crash_ablation,
    publication_params,
)
from brake_env.model.pulse import half_sine_pulse
from brake_env.params import RESTRAINT_PRESETS, ModelParams


def test_the_chain_ends_on_the_defaults_exactly():
    chain = ablation_chain()
    assert chain[0].params == publication_params()
    assert chain[-1].params == ModelParams() and chain[-1].params.hash == ModelParams().hash
    assert [s.label for s in chain[1:-1]] == [label for label, _ in ABLATION_STEPS]
    for label, fields in ABLATION_STEPS:       # a misspelt field would never be applied
        for group, name in fields:
            assert name in {f.name for f in dataclasses.fields(getattr(ModelParams(), group))}, \
                (label, group, name)


def test_every_default_deviation_from_the_publication_has_its_own_step():
    other = ablation_chain()[-1]
    assert other.changes == (), (
        f"default field(s) that no ABLATION_STEPS entry covers: {other.label}; add them to the "
        "step they belong to")


def test_a_field_no_step_covers_ends_in_other_differences():
    target = ModelParams().replace(muscles={"damping": 0.002}, passive={"joint_damping": 0.7})
    chain = ablation_chain(target)
    assert chain[-1].params == target
    other = chain[-1]
    assert other.label.startswith(OTHER_DIFFERENCES)
    assert "muscles.damping" in other.label and "passive.joint_damping" in other.label
    assert {f for f, _, _ in other.changes} == {("muscles", "damping"),
                                                ("passive", "joint_damping")}
    assert [(a, b) for _, a, b in other.changes] == [(0.001, 0.002), (0.5, 0.7)]


def test_publication_params_are_specs_cabin_and_the_hardin2004_restraints():
    p = publication_params()
    cab = p.cabin
    # SPEC section 5, typed here by hand
    assert np.allclose(cab.seat_pan, ((-0.88, 0.17), (-0.40, 0.29)), atol=1e-12)
    assert np.allclose(cab.seat_back, ((-1.155, 0.759), (-0.88, 0.17)), atol=1e-12)
    assert np.allclose(cab.toepan, ((0.0, 0.0), (0.30, 0.30)), atol=1e-12)
    assert round(cab.seat_pan_angle_deg, 2) == 14.04 and round(cab.seat_back_angle_deg, 2) == 25.03
    assert math.isclose(cab.toepan_angle_deg, 45.0)
    # SPEC sections 2 and 4
    assert p.contacts.back_points == ((-0.09, 0.08), (-0.10, 0.40))
    assert p.contacts.friction_velocity == 0.05 and p.muscles.ankle_reference_deg == 90.0
    assert p.contacts.foot_regions == ((0.0, 0.3, 8), (0.3, 0.6, 6), (0.6, 1.0, 8))
    for group, values in RESTRAINT_PRESETS["hardin2004"].items():
        for name, value in values.items():
            assert getattr(getattr(p, group), name) == value, (group, name)
    c = p.contacts
    assert (c.pedal_pad, c.seat_densified_ratio, c.foot_bottomed_stiffness) == (False, 0.0, 0.0)
    assert (c.seat_bottoming_ratio, c.trunk_thigh_stiffness, c.upper_back_height) == (0, 0, 0)
    assert (p.belts.damping_ratio, p.belts.unloading_ratio) == (0.0, 1.0)


def test_a_short_ablation_simulates_only_the_steps_that_change_something():
    target = publication_params().replace(belts={"unloading_ratio": 4.0, "damping_ratio": 0.2},
                                          contacts={"upper_back_height": 0.48})
    weaker = half_sine_pulse(delta_v=10.0)
    table = crash_ablation(n=12, seed=2, target=target, pulse=weaker)
    labels = [label for label, _ in ABLATION_STEPS]
    assert list(table.label) == ["publication (hardin2004)", *labels,
                                 f"{OTHER_DIFFERENCES}: none", "pulse"]
    simulated = table.step[table.simulated].tolist()
    assert simulated == [0, 1 + labels.index("belt hysteresis and damping"),
                         1 + labels.index("upper back element"), len(table) - 1]
    assert (table.changes[~table.simulated] == "no change").all()
    assert "-> half-sine 36.0 km/h" in table.changes.iloc[-1]
    for column in ("F_RF_mean", "F_CF_mean", "F_AJ_mean", "t_F_RF_median", "t_F_CF_median",
                   "t_F_AJ_median", "F_CF_in_60ms", "F_AJ_in_60ms", "dorsiflexion_over_45",
                   "heel_loaded", "seat_force_median", "seat_force_p95", "seat_force_max",
                   "seat_penetration_p99", "foot_penetration_median", "foot_penetration_p99",
                   "torso_pitch_median", "torso_pitch_p95", "hip_excursion_p95",
                   "shoulder_belt_median", "pedal_lever_arm_median", "pedal_lever_arm_p10",
                   "pedal_lever_arm_p90", "achilles_force_p2", "achilles_force_p98",
                   "accepted_fraction", "bf_hd_fraction", "pedal_force_mean", "hip_angle_mean",
                   "knee_angle_mean", "ankle_angle_mean", "heel_distance_mean"):
        assert column in table, column
    rows = table.to_dict("records")
    stats = [c for c in table.columns if c not in ("step", "label", "changes", "simulated")]
    unchanged = rows[2]                        # the shoulder-belt point: the row above's numbers
    assert [unchanged[c] for c in stats] == [rows[1][c] for c in stats]
    publication, belts, target, pulse = rows[0], rows[1], rows[-2], rows[-1]
    for before, after in ((publication, belts), (target, pulse)):    # both act from the impact on
        assert after["accepted_fraction"] == before["accepted_fraction"]
        assert after["pedal_lever_arm_median"] == before["pedal_lever_arm_median"]
    assert belts["torso_pitch_median"] < publication["torso_pitch_median"] - 5.0
    assert pulse["shoulder_belt_median"] < 0.8 * target["shoulder_belt_median"]
