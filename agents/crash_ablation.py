"""Crash ablation (issue 24): from the publication's model to the defaults, one deviation at a time.

:func:`publication_params` is Hardin et al. (2004) as SPEC sections 2-5 give it: the
``hardin2004`` restraints, SPEC section 5's cabin, section 4's back points and friction v0,
section 2's +90 deg ankle reference and every issue-24 term off.  :func:`ablation_chain` walks
from it to a target record (default ``ModelParams()``) through :data:`ABLATION_STEPS`, each
copying a few fields from the target, then a catch-all step for whatever still differs, so the
chain always ends on the target exactly.  :func:`crash_ablation` runs the same random
stimulation sets (common random numbers) through braking and the crash at every record, and
last under the target's crash pulse; :func:`agents.crash_sensitivity.summarise` gives each
row's statistics.  It reports; it tunes nothing.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from agents.crash_sensitivity import summarise
from brake_env.model.pulse import CrashPulse, half_sine_pulse
from brake_env.params import CabinParams, ContactParams, ModelParams
from brake_env.simulator.trial import pulse_key, simulate_trials

Field = tuple[str, str]
"""A field of the record: (group, name), e.g. ``("belts", "damping_ratio")``."""

SPEC_SEAT_BIGHT = (-0.88, 0.17)
SPEC_SEAT_FRONT_EDGE = (-0.40, 0.29)
SPEC_SEAT_BACK_TOP = (-1.155, 0.759)
SPEC_TOEPAN_END = (0.30, 0.30)
"""SPEC section 5's cabin (vehicle frame, m): the seat bight, the seat pan's front edge, the
seat back's top and the toepan's upper end (the floorpan-toepan junction is the origin)."""
SPEC_BACK_POINTS = ((-0.09, 0.08), (-0.10, 0.40))
"""SPEC section 4's L5 and T4 back points (HAT frame, m)."""
SPEC_FRICTION_VELOCITY = 0.05
"""SPEC section 4's friction regularisation velocity v0 (m/s)."""
SPEC_ANKLE_REFERENCE_DEG = 90.0
"""SPEC section 2's ankle reference: the length table measured from a foot in line with the
shank (deg)."""
ISSUE_24_OFF = {"pedal_pad": False, "seat_densified_ratio": 0.0, "foot_bottomed_stiffness": 0.0}
"""The issue-24 terms switched off (``contacts``): the toepan is the pedal, the published seat
and foot laws at every depth.  ``hardin2004`` holds them today; named here so the publication's
model stays that if the preset's scope changes."""


SPEC_FOOT_REGIONS = ((0.0, 0.3, 8), (0.3, 0.6, 6), (0.6, 1.0, 8))
"""SPEC section 4's foot layout: rearfoot, midfoot and forefoot elements to the toe tip."""


def publication_params() -> ModelParams:
    """Hardin et al. (2004) as SPEC gives it: ``hardin2004`` restraints (lossless belts on the
    substernum, no trunk-thigh contact, linear cushions, two back elements), SPEC section 5's
    cabin (angles from its segments: 14.04 deg pan, 25.03 deg recline, 45 deg toepan), section
    4's back points, foot layout and v0, section 2's ankle reference and the issue-24 terms
    off."""
    (bx, by), (fx, fy), (tx, ty) = SPEC_SEAT_BIGHT, SPEC_SEAT_FRONT_EDGE, SPEC_SEAT_BACK_TOP
    cabin = {"seat_bight": SPEC_SEAT_BIGHT,
             "seat_pan_angle_deg": math.degrees(math.atan2(fy - by, fx - bx)),
             "seat_back_angle_deg": math.degrees(math.atan2(bx - tx, ty - by)),   # from vertical
             "toepan_angle_deg": math.degrees(math.atan2(SPEC_TOEPAN_END[1],
                                                         SPEC_TOEPAN_END[0]))}
    return ModelParams().with_restraints("hardin2004").replace(
        cabin=cabin, muscles={"ankle_reference_deg": SPEC_ANKLE_REFERENCE_DEG},
        contacts={"back_points": SPEC_BACK_POINTS, "friction_velocity": SPEC_FRICTION_VELOCITY,
                  "foot_regions": SPEC_FOOT_REGIONS, **ISSUE_24_OFF})


def _named(cls: type, group: str, prefix: str) -> tuple[Field, ...]:
    """The fields of the record class ``cls`` (group ``group``) whose names start ``prefix``."""
    return tuple((group, f.name) for f in dataclasses.fields(cls) if f.name.startswith(prefix))


ABLATION_STEPS: tuple[tuple[str, tuple[Field, ...]], ...] = (
    ("belt hysteresis and damping", (("belts", "unloading_ratio"), ("belts", "damping_ratio"),
                                     ("belts", "damping_onset_force"))),
    ("shoulder-belt point", (("belts", "shoulder_point"),)),
    ("trunk-thigh contact", (("contacts", "trunk_points"),
                             *_named(ContactParams, "contacts", "trunk_thigh_"))),
    ("seat law", tuple(("contacts", name) for name in (
        "seat_cushion_travel", "seat_bottoming_ratio", "seat_densified_ratio",
        "seat_material_depth", "seat_densification_damping"))),
    ("seat front face", (("contacts", "seat_front_face_depth"),)),
    ("upper back element", (("contacts", "upper_back_height"),
                            ("contacts", "upper_back_clearance"))),
    ("foot law", tuple(("contacts", name) for name in (
        "foot_law_range", "foot_material_depth", "foot_bottomed_stiffness",
        "foot_bottoming_damping"))),
    ("pedal contact", (("contacts", "pedal_pad"), *_named(CabinParams, "cabin", "pedal_"))),
    ("foot element placement", (("contacts", "foot_regions"),)),
    ("toepan angle", (("cabin", "toepan_angle_deg"),)),
    ("rest of the cabin calibration", (
        ("cabin", "seat_bight"), ("cabin", "seat_pan_angle_deg"),
        ("cabin", "seat_back_angle_deg"), ("contacts", "back_points"),
        ("contacts", "friction_velocity"), ("muscles", "ankle_reference_deg"))),
)
"""(label, fields) of each deviation from the publication, in the order the ablation applies
them: restraints first, then the seat, the foot and pedal, the cabin's calibration.  The seat
law includes the cushion travel (the onset of its bottoming), as the foot law its source range."""
OTHER_DIFFERENCES = "other differences"
"""Label of the catch-all step: every field that still differs after :data:`ABLATION_STEPS`."""


class AblationStep(NamedTuple):
    """One record of the chain: its label, the (field, before, after) values it changed (empty:
    no change) and the record after it."""

    label: str
    changes: tuple[tuple[Field, Any, Any], ...]
    params: ModelParams


def differing_fields(a: ModelParams, b: ModelParams) -> list[Field]:
    """The (group, name) fields whose values differ between two records, in record order."""
    return [(group.name, f.name) for group in dataclasses.fields(ModelParams)
            for f in dataclasses.fields(getattr(a, group.name))
            if getattr(getattr(a, group.name), f.name) != getattr(getattr(b, group.name), f.name)]


def ablation_chain(target: ModelParams | None = None) -> list[AblationStep]:
    """The records from :func:`publication_params` to ``target`` (default ``ModelParams()``):
    the publication's, one per :data:`ABLATION_STEPS` entry, then
    :data:`OTHER_DIFFERENCES` (its label naming the fields).  AssertionError if the last record
    is not the target; ValueError naming the step if a step gives an invalid record."""
    target = ModelParams() if target is None else target
    params = publication_params()
    chain = [AblationStep("publication (hardin2004)", (), params)]
    covered = {f for _, fields in ABLATION_STEPS for f in fields}
    leftover = [f for f in differing_fields(params, target) if f not in covered]
    other = f"{OTHER_DIFFERENCES}: {', '.join('.'.join(f) for f in leftover) or 'none'}"
    for label, fields in (*ABLATION_STEPS, (other, tuple(leftover))):
        differing = set(differing_fields(params, target))
        changes = tuple((f, getattr(getattr(params, f[0]), f[1]),
                         getattr(getattr(target, f[0]), f[1])) for f in fields if f in differing)
        groups: dict[str, dict[str, Any]] = {}
        for (group, name), _, value in changes:
            groups.setdefault(group, {})[name] = value
        try:
            params = params.replace(**groups)
        except ValueError as exc:
            raise ValueError(f"ablation step {label!r} gives an invalid record: {exc}") from exc
        chain.append(AblationStep(label, changes, params))
    if params != target:
        raise AssertionError("the ablation chain does not end on the target; still differing: "
                             + ", ".join(".".join(f) for f in differing_fields(params, target)))
    return chain


def _value(v: Any) -> str:
    """A field value, compactly: numbers with 4 significant digits, tuples recursively."""
    if isinstance(v, tuple):
        return "(" + ", ".join(_value(x) for x in v) + ")"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def describe(changes: tuple[tuple[Field, Any, Any], ...]) -> str:
    """The changes of a step as text ("group.name before -> after; ..."), or "no change"."""
    return "; ".join(f"{'.'.join(f)} {_value(a)} -> {_value(b)}" for f, a, b in changes) \
        or "no change"


def crash_ablation(n: int = 2000, seed: int = 1, target: ModelParams | None = None,
                   pulse: CrashPulse | None = None) -> pd.DataFrame:
    """One row per record of :func:`ablation_chain` and a last one, "pulse", that runs the
    target under ``pulse`` (default: the default half-sine, no change): step number, label,
    ``changes`` (:func:`describe`), ``simulated`` (False: no change, the previous row's
    statistics) and :func:`summarise`'s statistics over ``n`` uniform random stimulation sets
    drawn from ``seed``, the same for every row; braking and the crash of accepted trials."""
    default_pulse = half_sine_pulse()
    pulse = default_pulse if pulse is None else pulse
    stimulations = np.random.default_rng(seed).uniform(0.0, 1.0, (n, 6))
    chain = ablation_chain(target)
    pulse_changes = (() if pulse_key(pulse) == pulse_key(default_pulse) else
                     ((("crash", "pulse"), f"{default_pulse.name} ({pulse_key(default_pulse)})",
                       f"{pulse.name} ({pulse_key(pulse)})"),))
    runs = [(s.label, s.changes, s.params, default_pulse) for s in chain]
    runs.append(("pulse", pulse_changes, chain[-1].params, pulse))
    rows: list[dict[str, Any]] = []
    for k, (label, changes, params, crash_pulse) in enumerate(runs):
        simulated = k == 0 or bool(changes)
        if simulated:
            df = simulate_trials(stimulations, params=params, pulse=crash_pulse,
                                 crash="accepted")
            stats = summarise(df, crash_pulse.duration)
        rows.append({"step": k, "label": label, "changes": describe(changes),
                     "simulated": simulated, **stats})
    return pd.DataFrame(rows)


__all__ = ["ABLATION_STEPS", "OTHER_DIFFERENCES", "AblationStep", "ablation_chain",
           "crash_ablation", "describe", "differing_fields", "publication_params"]
