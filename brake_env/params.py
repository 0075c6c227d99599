"""The parameter record: every number of the model in one serializable, hashable object.

Defaults are those of ``SPEC.md`` (Hardin, Su & van den Bogert 2004 and the defaults the spec marks
[default]).  All values are SI (m, s, kg, N, rad) unless a field name says otherwise (``_deg``).

The record is a tree of frozen dataclasses.  ``ModelParams.to_json()`` / ``from_json()`` round-trip
exactly and ``ModelParams.hash`` is a stable digest of the canonical JSON, used to key caches and to
stamp output files with the parameters that produced them.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import numbers
import typing
from dataclasses import dataclass, field
from typing import Any

GRAVITY = 9.81
"""Gravitational acceleration used by the publication (m/s^2)."""

MUSCLE_NAMES = (
    "glutei",
    "hamstrings",
    "rectus_femoris",
    "vasti",
    "gastrocnemius",
    "soleus",
)
"""The six right-leg muscles in the publication's (Table 1) order; also the action order."""

SEGMENT_NAMES = (
    "hat",
    "thigh_r",
    "shank_r",
    "foot_r",
    "thigh_l",
    "shank_l",
    "foot_l",
)
"""The seven rigid segments; index = segment id used by the compiled model."""

COORDINATE_NAMES = (
    "x_hip",
    "y_hip",
    "theta_hat",
    "theta_hip_r",
    "theta_knee_r",
    "theta_ankle_r",
    "theta_hip_l",
    "theta_knee_l",
    "theta_ankle_l",
)
"""Generalized coordinates q (SPEC section 0)."""


@dataclass(frozen=True)
class SegmentParams:
    """One rigid segment.

    ``com`` is the centre of mass in the segment frame (m).  Long segments (HAT, thigh, shank) have
    their frame at the proximal joint with +y pointing from the distal end toward the proximal
    joint for the legs and toward the shoulder for the HAT; the foot frame has its origin at the
    ankle with +x toward the toes and +y up when the foot is flat (SPEC section 1).
    """

    mass: float
    length: float
    com: tuple[float, float]
    inertia: float


def _winter_segment(mass_fraction: float, length_fraction: float, com_fraction: float,
                    gyration: float, body_mass: float, height: float, *, upward: bool
                    ) -> SegmentParams:
    mass = mass_fraction * body_mass
    length = length_fraction * height
    com_y = com_fraction * length if upward else -com_fraction * length
    return SegmentParams(mass=mass, length=length, com=(0.0, com_y),
                         inertia=mass * (gyration * length) ** 2)


def winter_segments(body_mass: float = 76.6, height: float = 1.75
                    ) -> dict[str, SegmentParams]:
    """HAT, thigh, shank and foot from Winter's (Dempster-based) table scaled to a subject of
    ``body_mass`` (kg) and ``height`` (m); SPEC section 1.  Pass the result to ``BodyParams`` to
    simulate another subject: ``BodyParams(**winter_segments(90.0, 1.85))``."""
    return {
        "hat": _winter_segment(0.678, 0.28, 0.626, 0.496, body_mass, height, upward=True),
        "thigh": _winter_segment(0.100, 0.245, 0.433, 0.323, body_mass, height, upward=False),
        "shank": _winter_segment(0.0465, 0.246, 0.433, 0.302, body_mass, height, upward=False),
        "foot": SegmentParams(mass=0.0145 * body_mass, length=0.152 * height,
                              com=(0.0747, -0.0341),
                              inertia=0.0145 * body_mass * (0.475 * 0.152 * height) ** 2),
    }


@dataclass(frozen=True)
class BodyParams:
    """Segment parameters (SPEC section 1): Winter's table scaled to a 50th percentile male
    (76.6 kg, 1.75 m).  The body mass is the sum of the segment masses (:attr:`body_mass`), so it
    cannot disagree with them; use :func:`winter_segments` to scale to another subject."""

    hat: SegmentParams = field(default_factory=lambda: winter_segments()["hat"])
    thigh: SegmentParams = field(default_factory=lambda: winter_segments()["thigh"])
    shank: SegmentParams = field(default_factory=lambda: winter_segments()["shank"])
    foot: SegmentParams = field(default_factory=lambda: winter_segments()["foot"])
    heel_x: float = -0.0583
    """Heel point (posterior calcaneus), foot-frame x (m)."""
    toe_x: float = 0.1577
    """Toe point, foot-frame x (m)."""
    plantar_y: float = -0.0683
    """Plantar line, foot-frame y (m)."""
    gravity: float = GRAVITY

    @property
    def body_mass(self) -> float:
        """Total mass (kg): HAT plus two legs."""
        return self.hat.mass + 2.0 * (self.thigh.mass + self.shank.mass + self.foot.mass)

    @property
    def weight(self) -> float:
        """Body weight (N)."""
        return self.body_mass * self.gravity


@dataclass(frozen=True)
class MuscleParams:
    """Hill-type muscle parameters (SPEC section 2, Table 1 of the publication).

    Every tuple is in :data:`MUSCLE_NAMES` order.  Moment arms (m) are positive when the muscle
    turns the distal segment counter-clockwise (hip flexion, knee extension, ankle dorsiflexion).
    """

    max_force: tuple[float, ...] = (1705.0, 1770.0, 663.0, 7403.0, 1639.0, 3883.0)
    length_at_zero: tuple[float, ...] = (0.271, 0.383, 0.474, 0.271, 0.404, 0.201)
    slack_length: tuple[float, ...] = (0.157, 0.334, 0.398, 0.223, 0.420, 0.245)
    optimal_length: tuple[float, ...] = (0.200, 0.104, 0.081, 0.093, 0.055, 0.055)
    width: tuple[float, ...] = (0.625, 1.197, 1.443, 0.627, 0.888, 1.039)
    moment_arm_hip: tuple[float, ...] = (-0.062, -0.072, 0.034, 0.0, 0.0, 0.0)
    moment_arm_knee: tuple[float, ...] = (0.0, -0.034, 0.050, 0.042, -0.020, 0.0)
    moment_arm_ankle: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, -0.053, -0.053)
    ankle_reference_deg: float = 61.1
    """[default -> calibrated; round 5 of issue 24, v0 86.7] Angle (deg) added to the ankle
    angle in the length table of the ankle muscles (gastrocnemius, soleus): L_m = L_muscle -
    d_ankle (phi_ankle + reference).  90 (SPEC section 2's switch) measures from a foot in
    line with the shank; 0 takes the table literally, which leaves both ankle muscles slack at
    every realistic posture."""
    see_strain_at_max_force: float = 0.04
    fv_a: float = 0.25
    """Hill's curvature constant A of the concentric force-velocity curve."""
    fv_gmax: float = 1.5
    """Eccentric force asymptote (multiple of the isometric force)."""
    max_velocity: float = 10.0
    """Maximal shortening velocity (optimal lengths per second)."""
    damping: float = 0.001
    """CE damping beta (Fmax per optimal length per second)."""
    activation_time: float = 0.010
    deactivation_time: float = 0.040
    min_stimulation: float = 0.005
    """Floor of stimulation and activation; also the relaxed (seated) stimulation."""
    ce_guard_length: float = 0.1
    """Guard L_CE > 0 (optimal lengths): below it F1 fades smoothly to zero at zero length."""
    activation_dynamics: bool = True
    """[default] First-order activation dynamics; False makes activation equal stimulation."""

    @property
    def n(self) -> int:
        return len(self.max_force)


@dataclass(frozen=True)
class PassiveParams:
    """Passive joint moments (SPEC section 3): Riener & Edrich (1999) plus damping and stops.

    ``range_of_motion_deg`` is (lower, upper) for hip, knee and ankle in the model's angle
    convention (deg).  Inside it the double-exponential model is used as published; beyond it the
    exponentials are evaluated at the limit and a quadratic stop of ``stop_stiffness`` is added,
    which keeps the moments finite and physical at any angle.
    """

    elastic: bool = True
    """Apply the Riener & Edrich elastic moments and the stops (False: damping only, e.g. for
    energy checks)."""
    joint_damping: float = 0.5
    """Viscous joint damping (N m s/rad), every joint of both legs."""
    range_of_motion_deg: tuple[tuple[float, float], ...] = ((-30.0, 160.0), (-160.0, 5.0),
                                                            (-60.0, 60.0))
    stop_stiffness: float = 30000.0
    """Quadratic range-of-motion stop (N m/rad^2) outside ``range_of_motion_deg``: about 1 kN m
    at 10 deg beyond a limit, enough to hold the crash loads of the leg (a few hundred N m)."""


@dataclass(frozen=True)
class ContactParams:
    """Contact elements, friction and belts (SPEC section 4)."""

    foot_regions: tuple[tuple[float, float, int], ...] = ((0.0, 0.3, 8), (0.3, 0.6, 6),
                                                          (0.6, 0.95, 8))
    """[default -> calibrated] (start, end, count) of rearfoot, midfoot and forefoot elements as
    fractions of the heel-to-toe length; elements sit at the centres of equal sub-intervals of
    each region.  The publication gives 22 elements in three regions, not their placement;
    SPEC section 4's forefoot ends at the toe tip (1.0, v0), the crash calibration of issue
    24 (round 5) ends it at 0.95 (range 0.8-1.0: from the toe pads beyond the metatarsal heads
    to the tip)."""
    foot_a: float = 8839.0
    foot_b: float = 1.066
    foot_c: float = 376.8
    foot_d: float = 0.4456
    foot_e: float = 0.3896
    foot_law_range: float = 0.010
    """[default added, issue 24] Penetration (m) up to which the published foot law holds alone:
    the deformation range of its source data, a shod heel struck in vivo (Aerts & De Clercq
    1993; heel pads deform about 10 mm at running loads, Aerts et al. 1995, and 11.3 mm at most
    in an in-vivo drop test, Kinoshita et al. 1993: crash_contacts_and_pulses.md section 2.1).
    Beyond it the progressive term of :func:`brake_env.model.contacts.progressive_force` adds
    the stiffening of a heel pad and sole that bottom out."""
    foot_material_depth: float = 0.020
    """[default added, issue 24] Compressible depth (m) under a foot element: a heel pad of
    about 16 mm in vivo (median, dual fluoroscopy) on a thin driving shoe's sole of about 4 mm;
    the usable heel depth is 10-20 mm, 7-14 mm at the ball (crash_contacts_and_pulses.md
    sections 2.1-2.2).  The progressive term reaches its full stiffness here, and an element
    deeper than this compresses bone (the plausibility check)."""
    foot_bottomed_stiffness: float = 1.0e6
    """[default added, issue 24] Added stiffness (N/m per element) of a bottomed heel pad and
    sole, reached at ``foot_material_depth``: above about 2 kN a foot region acts nearly rigid,
    at least 2e6 N/m (crash_contacts_and_pulses.md section 2.2), which the 2-4 elements of a
    toe or heel contact give.  0 = the published law at every depth (``hardin2004``)."""
    foot_bottoming_damping: float = 1.0
    """[default added, issue 24] Hunt-Crossley damping (s/m) of the foot's progressive term:
    0.5-1.5 s/m gives the heel pad's 30-60 % loss (crash_contacts_and_pulses.md section 2.3)."""
    thigh_count: int = 30
    thigh_extent: float = 0.85
    """Thigh elements run from the hip to this fraction of the thigh length."""
    thigh_offset: float = 0.07
    """Posterior offset of the thigh elements from the thigh axis (m)."""
    thigh_stiffness: float = 657.12
    thigh_damping: float = 57.92
    back_points: tuple[tuple[float, float], ...] = ((-0.156, 0.08), (-0.166, 0.40))
    """[default -> calibrated] L5 and T4 points of the back in the HAT frame (m).  SPEC section
    4's (-0.09, 0.08), (-0.10, 0.40) put the back surface 9-10 cm behind the hip joint; the
    calibration (experiments/calibration) moved both 6.6 cm deeper (round 5 of issue 24; v0's
    round 4: 10.4 cm)."""
    upper_back_height: float = 0.48
    """[default added, SPEC section 10] Height (m, along the trunk from the hip) of one more
    back element, at the shoulder blades, on the line through the two back points and
    ``upper_back_clearance`` in front of it, with the back's law: with L5 and T4 alone the
    upper trunk (T4 is 0.40 m up, the shoulders 0.49 m) passes through the seat back when
    strong hip extensors recline it over the seat back, in 10 % of random stimulations.
    0 = the publication's two back elements."""
    upper_back_clearance: float = 0.01
    """The shoulder-blade element sits this far (m) in front of the back line, so that in an
    upright posture the publication's two elements carry the back: on the calibrated seat the
    relaxed driver's shoulder blades just touch the seat back (0.2 mm, against 0.5 and 8 mm at
    L5 and T4)."""
    back_stiffness: float = 19715.0
    back_damping: float = 1737.5
    seat_cushion_travel: float = 0.020
    """[default added, SPEC section 10] Penetration (m) of a seat-pan or seat-back element at
    which the cushion bottoms out: the publication sized both cushions for "a total seat
    deformation of 2 cm under full body weight".  Up to it the published linear law holds."""
    seat_bottoming_ratio: float = 300.0
    """[default added, SPEC section 10; changed in issue 24] Stiffness of a bottomed seat
    element as a multiple of its cushion stiffness, a stop that builds up over 3 mm
    (``BOTTOMING_WIDTH``); its damping follows the publication's critical-damping rule (times
    the square root of the ratio).  With the progressive term (``seat_densified_ratio`` > 0)
    it starts at ``seat_material_depth``: the occupant's bone on the pan through the compressed
    foam and tissue, 200 kN/m on a thigh element (a handful of elements under the femur: the
    MN/m of bone on a frame).  Without it (v0: 1000) it starts at the cushion's 20 mm travel:
    a plate 1000 times stiffer than the cushion, which put 20 kN (median) and up to 376 kN on
    the body in a crash.  0 = none."""
    seat_material_depth: float = 0.095
    """[default added, issue 24] Compressible depth (m) under a seat element: 80 mm of cushion
    foam under the hip (Wang, Xing & Huang 2019 recommend more than 80 mm) and the 10-25 mm of
    buttock tissue left to compress under a crash load (Makhsous et al. 2011, Sonenblum et al.
    2020), crash_contacts_and_pulses.md sections 1.1-1.2.  Beyond the cushion travel the
    progressive term (the foam densifying, the tissue in series) rises to its full stiffness
    here; deeper, the occupant's bone loads the pan (the plausibility check)."""
    seat_densified_ratio: float = 30.0
    """[default added, issue 24] Added stiffness of a seat element at ``seat_material_depth`` as
    a multiple of its cushion stiffness: 20 kN/m on a thigh element, so the 20-30 thigh
    elements that carry a crash load give 390-590 kN/m (crash_contacts_and_pulses.md section
    1.1: 10-30 kN/m on the foam's plateau, then a rise to 200-500 kN/m, the pan or frame; the
    published cushion's 39 kN/m over all 60 elements is the plateau).  0 = no progressive term
    (``hardin2004``; v0 has the plate of ``seat_bottoming_ratio`` instead)."""
    seat_densification_damping: float = 1.0
    """[default added, issue 24] Hunt-Crossley damping (s/m) of the seat's progressive term: a
    50-90 % loss at 0.5-1 m/s, PU foam's 50-80 % hysteresis (crash_contacts_and_pulses.md
    section 1.1)."""
    seat_front_face_depth: float = 0.04
    """[default added, SPEC section 10] The seat cushion is a block with a front face, not a
    half-plane: a point inside it deeper than this (m) below the seat pan, and nearer to the
    pan's front edge line than to its top, meets the front face (pushed forward along the pan)
    instead of the top.  As a half-plane the top caught a lower back that had slid forward past
    the front edge 0.15 m deep when it came back, and the bottomed cushion threw the body out
    of the seat with meganewtons.  Only the front corner is affected (deeper than this and
    nearer the edge's line than the top), where the cushion's front rounds off; a point that
    re-enters there from the front meets the face, not the bottomed top.  The price is a jump
    where the two regions meet: a point that rises inside the face region through this depth
    meets the top's law there at once.  0 = the publication's line segment (no front face)."""
    trunk_points: tuple[tuple[float, float], ...] = ((0.14, 0.15), (0.14, 0.25), (0.13, 0.35))
    """[default added, SPEC section 10] Anterior HAT points (HAT frame, m) of the trunk-thigh
    contact that keeps the torso from passing through the thighs (restraints.md section 6)."""
    trunk_thigh_offset: float = 0.07
    """Upper (anterior) surface of each thigh above the thigh axis (m), mirroring the seat-pan
    elements' posterior offset."""
    trunk_thigh_range: tuple[float, float] = (0.02, 0.43)
    """Extent of that surface along the thigh from the hip (m)."""
    trunk_thigh_stiffness: float = 15000.0
    """Per trunk point and thigh (N/m): soft, because the abdomen is (restraints.md: 30 kN/m per
    point over both thighs); 0 disables the contact (the publication has none)."""
    trunk_thigh_damping: float = 500.0
    """Per trunk point and thigh (N s/m): dissipative, so the torso does not bounce off."""
    trunk_thigh_stop_depth: float = 0.10
    """Penetration (m) beyond which the compressed abdomen stiffens."""
    trunk_thigh_stop_stiffness: float = 150000.0
    """Added stiffness (N/m, per point and thigh) beyond the stop depth: restraints.md's
    300 kN/m over both thighs, as the initial slope of a progressive stop
    k e (1 + (e / w)^2) (w = ``brake_env.simulator.derivative.TRUNK_STOP_WIDTH``, 0.02 m), so
    that the compressed abdomen stiffens toward bone-on-bone contact instead of letting any
    force drive the trunk through (restraints.md gives only the linear term)."""
    pedal_pad: bool = True
    """[default added, issue 24] The right foot brakes on a pedal pad
    (``cabin.pedal_along``, ``cabin.pedal_standoff``, ``cabin.pedal_pad_length``) whose face
    meets the sole flat, :func:`brake_env.model.contacts.pedal_contact`; the pedal force BF is
    the pad's force, and the toepan still stops the right foot's elements (the footwell).
    False: the toepan is the pedal, the publication's literal model (``hardin2004``, v0)."""
    knee_bolster: bool = False
    """[optional, off] Knee-bolster contact: the front of each knee against
    ``cabin.knee_bolster`` (the publication has none; restraints.md section 6)."""
    knee_point_offset: float = 0.05
    """Front of the knee beyond the knee joint along the thigh axis (m)."""
    knee_bolster_stiffness: float = 120e3
    """Per knee (N/m): restraints.md section 6 (a femur loading rate of about 250 N/ms at
    knee impact, Rupp et al.).  The 4x unloading there is represented by the damping."""
    knee_bolster_damping: float = 1000.0
    """Per knee (N s/m): about 0.4 of critical for the 10 kg that a knee brings."""
    steering_wheel: bool = False
    """[optional, off] Chest against the steering-wheel/airbag plane ``cabin.steering_wheel``:
    the 1992 Taurus had a standard driver airbag, the publication models belts only
    (restraints.md sections 1.3 and 6).  Use it with a belt load limiter."""
    chest_point: tuple[float, float] = (0.14, 0.33)
    """Front of the chest that meets the airbag (HAT frame, m; restraints.md section 6)."""
    airbag_stiffness: float = 40e3
    """Airbag (N/m) until its force limit; 0 = a wheel without a bag (rim only)."""
    airbag_force_limit: float = 4000.0
    """Force (N) at which the vented bag levels off (driver airbags: a 3-5 kN plateau)."""
    airbag_damping: float = 1500.0
    """Airbag damping (N s/m, about 0.5 of critical on the HAT's mass): the vented bag
    dissipates instead of throwing the torso back."""
    wheel_rim_depth: float = 0.15
    """Airbag crush (m) beyond which the chest meets the wheel rim."""
    wheel_rim_stiffness: float = 400e3
    """Wheel rim stiffness (N/m) beyond ``wheel_rim_depth`` (restraints.md section 6)."""
    friction: float = 1.0
    friction_velocity: float = 0.075
    """[default -> calibrated] Regularisation velocity v0 of the friction law (m/s); SPEC
    section 4's default 0.05, calibrated (experiments/calibration; round 5 of issue 24, v0's
    round 4: 0.210)."""
    velocity_smoothing: float = 1e-3
    """Velocity (m/s) below which |p_dot|^e of the foot damping is replaced by its tangent-matched
    odd polynomial; keeps the law Lipschitz (stiff integrators need it) while changing the force by
    less than c p^d (1e-3)^e."""


@dataclass(frozen=True)
class BeltParams:
    """Lap and shoulder belt (SPEC section 4). Anchors in the vehicle frame, points in the HAT
    frame (m)."""

    lap_anchor: tuple[float, float] = (-0.95, 0.10)
    lap_point: tuple[float, float] = (0.12, 0.10)
    lap_strain_at_reference: float = 0.15
    shoulder_anchor: tuple[float, float] = (-1.10, 0.95)
    shoulder_point: tuple[float, float] = (0.10, 0.40)
    """[default changed, SPEC section 10] Body point of the shoulder belt (HAT frame, m): the
    sagittal resultant of a diagonal belt that crosses the chest from the clavicle to the lower
    ribs, near mid-sternum (restraints.md sections 5-6).  SPEC section 4's substernum
    (0.11, 0.30), kept by the ``hardin2004`` preset, lies 7 mm below the rigid HAT's centre of
    mass (0.307 m up the trunk), so that belt stops the centre of mass but has no lever arm
    against pitch: the lap belt, 0.2 m below it, spins the HAT forward at up to 21 rad/s and
    its hip end swings 20-35 cm up out of the seat after the pulse."""
    shoulder_strain_at_reference: float = 1.00
    reference_force: float = 11120.0
    lap_stiffness: float = 0.0
    """Lap belt stiffness (N/m); 0 (default) derives it from the elongation at the reference
    force, k = F_ref / (strain L0), as the publication does."""
    shoulder_stiffness: float = 0.0
    """Shoulder belt stiffness (N/m); 0 (default): F_ref / (strain L0)."""
    slack: float = 0.0
    """[default] The retractors lock at impact: before it the belts carry no force, at impact
    their rest length becomes the anchor-to-point distance plus this slack (m; 0 = snug, no
    pretension)."""
    damping_ratio: float = 0.2
    """[default changed, SPEC section 10] Viscous webbing damping as a fraction of critical,
    c = 2 zeta sqrt(k m_HAT), acting only while the belt carries load (the force stays >= 0)
    (restraints.md section 6: zeta 0.2; 0 = the publication's lossless springs)."""
    damping_onset_force: float = 100.0
    """[default added] The webbing damping phases in linearly while a belt's spring tension
    rises from 0 to this force (N), so a belt that takes up load while lengthening (the
    retractor locks on a driver still moving) starts at zero force instead of jumping to
    c dL/dt (about 350 N on the lap belt at 0.3 m/s): a force jump in the state, on which
    scipy's Radau fails at the lock.  100 N is 1 % of the belts' crash loads.  0 = at once
    (a Kelvin-Voigt belt).  With a load limiter below this force the damping keeps the share
    limit / onset while the retractor pays out."""
    shoulder_load_limit: float = 0.0
    """[optional, off] Shoulder-belt load limiter (N): above this force the retractor pays out
    webbing, which is never recovered; 0 = none (a 1992 car: no limiter).  restraints.md
    sections 1.3 and 6: 4 kN (Foret-Bruno et al. 1998), only together with
    ``contacts.steering_wheel``: without it a limited belt lets the rigid HAT fold."""
    unloading_ratio: float = 4.0
    """[default changed, SPEC section 10] Webbing hysteresis: below its largest stretch so far
    a belt unloads (and reloads) along a line this many times steeper than its loading line,
    so it returns a quarter of the energy it stored and keeps a set of 3/4 of its largest
    stretch, as webbing and a locked retractor do (restraints.md sections 1 and 6: 4, sweep
    2-6); 1 = elastic unloading, the publication's springs.  Without it a belt stretched
    0.3 m by the torso throws the body up and back after the pulse."""


_SEAT_PAN_RISE = (0.48, 0.12)
_KNEE_BOLSTER = ((-0.068, 0.381), (-0.126, 0.573))
_STEERING_WHEEL = ((-0.578, 0.403), (-0.409, 0.765))
# Both placed relative to the relaxed driver (the docstrings below); when the cabin was
# recalibrated (issue 24) they moved with the relaxed driver's knee front and chest point
# (v0: ((0.027, 0.45), (-0.031, 0.642)) and ((-0.473, 0.511), (-0.304, 0.873))).
_SEAT_BACK_RISE = (0.275, 0.589)


@dataclass(frozen=True)
class CabinParams:
    """Cabin geometry (SPEC section 5) as a packaging engineer describes it, in the vehicle frame
    (x forward, y up, origin at the floorpan/toepan junction; m and deg).  The four contact
    surfaces are derived from these numbers (:attr:`floorpan`, :attr:`toepan`, :attr:`seat_pan`,
    :attr:`seat_back`); moving the seat is a change of :attr:`seat_bight` alone.

    With SPEC section 5's bight (-0.88, 0.17), seat pan angle (14.04 deg), seat back recline
    (25.03 deg) and toepan angle (45 deg) the numbers reproduce its segments: floorpan
    (-0.60, 0)-(0, 0), toepan to (0.30, 0.30), seat pan to (-0.40, 0.29), seat back to
    (-1.155, 0.759).  The defaults are calibrated (SPEC section 10,
    experiments/calibration, round 5 of issue 24, fitted to the braking and the released crash
    targets together): the bight at (-0.891, 0.212), the pan at 6.2 deg, the back reclined
    30.6 deg, the toepan at 52.1 deg, the brake pedal's pad 0.169 m up the toepan and 0.020 m
    in front of it.  v0 (round 4, braking targets only): (-0.831, 0.280), 9.3, 26.8 and
    52.0 deg, no pad.
    """

    seat_bight: tuple[float, float] = (-0.891, 0.212)
    """[default -> calibrated] Seat reference point: where seat pan and seat back meet (m).
    SPEC section 5 has (-0.88, 0.17); calibrated (experiments/calibration) against Table 2."""
    seat_pan_angle_deg: float = 6.2
    """[default -> calibrated] Seat pan angle above horizontal, nose up (deg); SPEC section 5's
    segment gives 14.04."""
    seat_pan_length: float = math.hypot(*_SEAT_PAN_RISE)
    """Seat pan length from the bight to the front edge (m)."""
    seat_back_angle_deg: float = 30.6
    """[default -> calibrated] Seat back recline from vertical (deg); SPEC section 5's segment
    gives 25.03."""
    seat_back_length: float = math.hypot(*_SEAT_BACK_RISE)
    """Seat back length from the bight upward (m)."""
    toepan_angle_deg: float = 52.1
    """[default -> calibrated] Toepan angle above horizontal (deg); SPEC section 5's segment
    gives 45 (without a source: the Taurus's is not public)."""
    toepan_length: float = 0.30 * math.sqrt(2.0)
    floorpan_length: float = 0.60
    """Floorpan length rearward of the junction (m)."""
    pedal_along: float = 0.169
    """[default added, issue 24; calibrated, range 0-0.25 m] Where the fully depressed brake
    pedal's pad sits: its distance (m) up the toepan from the junction.  The pad meets the
    ball of the foot, about 200 mm along the shoe plane from the heel point (SAE J4004's
    BOFRP; crash_contacts_and_pulses.md section 3)."""
    pedal_standoff: float = 0.020
    """[default added, issue 24; calibrated, range 0-0.06 m] The fully depressed pad's face in
    front of the toepan, along its normal (m): the pad's thickness and the carpet ("the brake
    pedal was fully depressed to the toepan surface": the pedal at the end of its travel, its
    pad on the toepan)."""
    pedal_pad_length: float = 0.07
    """[default added, issue 24] Length of the pad along the sole (m; pads are about 60-80 mm,
    crash_contacts_and_pulses.md section 3): the pad acts as many forefoot elements' law as
    its length covers."""
    junction_margin: float = 0.05
    """Where two surfaces meet (the floorpan-toepan corner), each acts this far (m) past the
    shared end point, so a point just beneath the concave corner still meets a surface."""
    seat_back_extension: float = 0.25
    """The seat back acts this far (m) below the bight along its own line: the seat is a solid
    block there, so a back point that reclines past the bight meets it instead of passing
    under the seat pan (only the back's contact points act against the seat back)."""
    knee_bolster: tuple[tuple[float, float], tuple[float, float]] = _KNEE_BOLSTER
    """[optional] Knee bolster (lower instrument panel), lower to upper end (m; normal toward
    the occupant): 0.20 m ahead of the relaxed driver's knees along the thigh (drivers' knees
    sit about 200 mm from the bolster, Atkinson et al. 2009, restraints.md section 6)."""
    steering_wheel: tuple[tuple[float, float], tuple[float, float]] = _STEERING_WHEEL
    """[optional] Steering-wheel/airbag plane, lower to upper end (m): normal to a column
    25 deg above horizontal, 0.27 m ahead of the relaxed driver's chest point (NHTSA's advice
    of at least 25 cm, restraints.md section 6), from 0.10 m below to 0.30 m above the chest's
    foot point (the bag; its lower edge stays clear of the thighs)."""

    @property
    def floorpan(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return ((-self.floorpan_length, 0.0), (0.0, 0.0))

    @property
    def toepan(self) -> tuple[tuple[float, float], tuple[float, float]]:
        a = math.radians(self.toepan_angle_deg)
        return ((0.0, 0.0), (self.toepan_length * math.cos(a), self.toepan_length * math.sin(a)))

    @property
    def pedal_point(self) -> tuple[float, float]:
        """The pedal pad's point (m): ``pedal_along`` up the toepan, ``pedal_standoff`` in front
        of it along its outward normal."""
        a = math.radians(self.toepan_angle_deg)
        return (self.pedal_along * math.cos(a) - self.pedal_standoff * math.sin(a),
                self.pedal_along * math.sin(a) + self.pedal_standoff * math.cos(a))

    @property
    def seat_pan(self) -> tuple[tuple[float, float], tuple[float, float]]:
        a = math.radians(self.seat_pan_angle_deg)
        bx, by = self.seat_bight
        return ((bx, by), (bx + self.seat_pan_length * math.cos(a),
                           by + self.seat_pan_length * math.sin(a)))

    @property
    def seat_back(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """From its top end down to the bight (the order sets the outward normal)."""
        a = math.radians(self.seat_back_angle_deg)
        bx, by = self.seat_bight
        return ((bx - self.seat_back_length * math.sin(a),
                 by + self.seat_back_length * math.cos(a)), (bx, by))


@dataclass(frozen=True)
class ProtocolParams:
    """Braking trial and crash protocol (SPEC section 7)."""

    seated_duration: float = 2.0
    ramp_duration: float = 0.5
    hold_duration: float = 0.5
    crash_margin: float = 0.05
    """[default] The crash window is the pulse duration plus this margin (s)."""
    max_pedal_force: float = 1200.0
    max_heel_distance: float = 0.30
    max_hat_com_height: float = 0.60
    initial_posture_deg: tuple[float, ...] = (0.0, 0.0, 22.0, 78.0, -72.0, -13.0, 78.0, -72.0,
                                              -13.0)
    """Starting guess of the relaxed seated phase: q with the angles in deg (x, y of the hip are
    replaced by ``initial_hip``)."""
    initial_hip: tuple[float, float] = (-0.73, 0.295)

    @property
    def braking_duration(self) -> float:
        return self.ramp_duration + self.hold_duration

    @property
    def impact_time(self) -> float:
        return self.seated_duration + self.ramp_duration + self.hold_duration


INTEGRATION_METHODS = ("ros2", "ros34pw2")
"""Names of the integration methods (``IntegratorParams.method``)."""


@dataclass(frozen=True)
class IntegratorParams:
    """Adaptive linearly implicit (Rosenbrock W-method) integrator settings (SPEC section 9)."""

    method: str = "ros34pw2"
    """``"ros34pw2"`` (order 3, four evaluations a step) or ``"ros2"`` (order 2, two: brake-env
    0.1's integrator, which took max_step 2 ms and max_step_crash 0.2 ms); see
    :mod:`brake_env.simulator.integrator`.  Chosen by ``benchmarks/bench_accuracy.py``: over
    300 random trials, ROS34PW2 with the steps below is within 0.9 % of a tight reference on
    every pre-impact variable and crash peak at the 99th percentile, ROS2 with its steps
    within 2 %, at half the evaluations."""
    rtol: float = 1e-3
    atol_position: float = 1e-5
    """Absolute tolerance of coordinates (m or rad)."""
    atol_velocity: float = 1e-3
    atol_muscle_length: float = 1e-6
    atol_activation: float = 1e-4
    max_step: float = 5e-3
    """Largest step (s) before impact."""
    max_step_crash: float = 1e-3
    """Largest step (s) during the crash; also bounds the time resolution of the peaks."""
    min_step: float = 1e-9
    """A step below this ends the trial as unstable."""
    max_steps: int = 200_000
    pulse_sample_dt: float = 1e-4
    """The crash pulse is resampled on this uniform grid (s) for the compiled model."""


@dataclass(frozen=True)
class ModelParams:
    """Every parameter of the model, with SPEC.md defaults.

    Examples
    --------
    >>> p = ModelParams()
    >>> ModelParams.from_json(p.to_json()) == p
    True
    >>> q = p.replace(muscles={"damping": 0.002})
    >>> q.hash != p.hash
    True
    """

    body: BodyParams = field(default_factory=BodyParams)
    muscles: MuscleParams = field(default_factory=MuscleParams)
    passive: PassiveParams = field(default_factory=PassiveParams)
    contacts: ContactParams = field(default_factory=ContactParams)
    belts: BeltParams = field(default_factory=BeltParams)
    cabin: CabinParams = field(default_factory=CabinParams)
    protocol: ProtocolParams = field(default_factory=ProtocolParams)
    integrator: IntegratorParams = field(default_factory=IntegratorParams)

    def __post_init__(self) -> None:
        for group in dataclasses.fields(self):
            object.__setattr__(self, group.name,
                               _conform(getattr(self, group.name), _hints(ModelParams)[group.name],
                                        group.name))
        _validate(self)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelParams:
        return _build(cls, data, "ModelParams")

    @classmethod
    def from_json(cls, text: str) -> ModelParams:
        return cls.from_dict(json.loads(text))

    @functools.cached_property
    def hash(self) -> str:
        """Stable 16-hex-digit digest of the canonical JSON (independent of dict order).

        Computed once per record (the tree is frozen): every trial keys its cache on it, and
        the canonical JSON takes about 0.3 ms."""
        canonical = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()[:16]

    def with_restraints(self, name: str) -> ModelParams:
        """A copy with the named restraint set of :data:`RESTRAINT_PRESETS` (``"default"``,
        ``"hardin2004"``, ``"realistic1992"``): the belt and trunk-thigh parameters it names
        are set to the preset's values (the defaults' values for the others)."""
        if name not in RESTRAINT_PRESETS:
            raise ValueError(f"unknown restraint preset {name!r}; choose one of "
                             f"{sorted(RESTRAINT_PRESETS)}")
        keys = {group: set(values) for group, values in
                RESTRAINT_PRESETS["hardin2004"].items()}
        for group, values in RESTRAINT_PRESETS["realistic1992"].items():
            keys.setdefault(group, set()).update(values)
        defaults = ModelParams()
        groups: dict[str, dict[str, Any]] = {
            group: {k: getattr(getattr(defaults, group), k) for k in names}
            for group, names in keys.items()}
        for group, values in RESTRAINT_PRESETS[name].items():
            groups[group].update(values)
        return self.replace(**groups)

    def replace(self, **groups: dict[str, Any]) -> ModelParams:
        """Return a copy with some fields of some groups replaced, e.g.
        ``p.replace(contacts={"friction": 0.8})``; a nested group given as a dict (a segment
        of ``body``) replaces only the fields it names."""
        return _build(ModelParams, groups, "ModelParams", self)


RESTRAINT_PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "default": {},
    "hardin2004": {
        "belts": {"damping_ratio": 0.0, "unloading_ratio": 1.0, "lap_stiffness": 0.0,
                  "shoulder_stiffness": 0.0, "shoulder_point": (0.11, 0.30)},
        "contacts": {"trunk_thigh_stiffness": 0.0, "trunk_thigh_damping": 0.0,
                     "trunk_thigh_stop_stiffness": 0.0, "seat_bottoming_ratio": 0.0,
                     "seat_densified_ratio": 0.0, "foot_bottomed_stiffness": 0.0,
                     "pedal_pad": False,
                     "seat_front_face_depth": 0.0, "upper_back_height": 0.0},
    },
    "realistic1992": {
        "belts": {"lap_stiffness": 100e3, "shoulder_stiffness": 50e3},
    },
}
"""Named restraint sets (parameter overrides applied by :meth:`ModelParams.with_restraints`):

- ``default``: the publication's belt stiffness (15 % and 100 % elongation at 11,120 N) with
  webbing hysteresis and damping, the shoulder belt's resultant at mid-sternum, the trunk-thigh
  contact, a shoulder-blade back element, and seat cushions and feet whose published laws
  stiffen progressively beyond their range, the foam and the heel pad bottoming out (SPEC
  section 10, issue 24).
- ``hardin2004``: the publication's lossless springs on the substernum, no trunk-thigh contact,
  linear seat cushions without bottoming or front face, the published foot law at every depth,
  the toepan as the pedal (no pad), two back elements (SPEC section 4).
- ``realistic1992``: effective belt stiffness of a 1992 3-point belt at the body, shoulder
  50 kN/m and lap 100 kN/m (restraints.md sections 1.1 and 6), with the default's hysteresis,
  damping, contact and cushions.
"""


def _build(cls: type, data: Any, path: str, base: Any = None) -> Any:
    """``base`` (default: the defaults of ``cls``) with the fields that the plain JSON-style
    ``data`` names replaced; nested groups given as dicts are merged the same way, so a partial
    record (a ``--params`` file naming a few values) keeps every other value."""
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected an object, got {type(data).__name__}")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - known
    if unknown:
        label = path if path == cls.__name__ else f"{path} ({cls.__name__})"
        raise ValueError(f"{label} has no parameter(s) {sorted(unknown)}")
    base = cls() if base is None else base
    changes = {}
    for name, value in data.items():
        sub = _DATACLASS_FIELDS.get((cls, name))
        if sub is not None and isinstance(value, dict):
            changes[name] = _build(sub, value, f"{path}.{name}", getattr(base, name))
        else:
            changes[name] = _tuplify(value)
    return dataclasses.replace(base, **changes)


def _tuplify(value: Any) -> Any:
    """JSON-style values as the record stores them: lists (and numpy arrays) become tuples,
    numpy scalars Python numbers."""
    if hasattr(value, "tolist") and not isinstance(value, bool):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return tuple(_tuplify(v) for v in value)
    return value


_DATACLASS_FIELDS = {
    (ModelParams, "body"): BodyParams,
    (ModelParams, "muscles"): MuscleParams,
    (ModelParams, "passive"): PassiveParams,
    (ModelParams, "contacts"): ContactParams,
    (ModelParams, "belts"): BeltParams,
    (ModelParams, "cabin"): CabinParams,
    (ModelParams, "protocol"): ProtocolParams,
    (ModelParams, "integrator"): IntegratorParams,
    (BodyParams, "hat"): SegmentParams,
    (BodyParams, "thigh"): SegmentParams,
    (BodyParams, "shank"): SegmentParams,
    (BodyParams, "foot"): SegmentParams,
}


MAX_REGION_ELEMENTS = 200
"""Most contact elements of one foot (the defaults: 22), along one thigh (30), and most back
or trunk points (3): each costs every state-derivative evaluation, and a count of millions
would exhaust the memory."""
MAX_NUM_ENVS = 65_536
"""Most sub-environments of one vector environment (each row holds its own state, schedule and
recording buffers; RL setups use 8-1024)."""
MAX_PHASE_DURATION = 10.0
"""Longest seated, ramp, hold phase or crash margin (s; the defaults: 2, 0.5, 0.5, 0.05)."""
PULSE_SAMPLE_DT_RANGE = (1e-6, 1e-3)
"""Bounds (s) of the crash pulse's resampling grid: finer than 1 us only costs memory (1e-10 s
made 16 GB of samples), coarser than 1 ms would cut a crash pulse's peaks."""


def whole_number(name: str, value: Any, minimum: int, maximum: int | None = None) -> int:
    """``value`` as an int >= ``minimum`` (and <= ``maximum`` if given; a whole float is taken,
    True and "3" are not); ValueError naming ``name``."""
    if isinstance(value, numbers.Integral):
        whole = not isinstance(value, bool)
    else:
        whole = (isinstance(value, numbers.Real) and math.isfinite(value)
                 and float(value).is_integer())
    if not whole or value < minimum or (maximum is not None and value > maximum):
        bounds = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ValueError(f"{name} must be a whole number {bounds}, got {value!r}")
    return int(value)


_HINT_CACHE: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    """The declared field types of a record class (resolved once)."""
    if cls not in _HINT_CACHE:
        _HINT_CACHE[cls] = typing.get_type_hints(cls)
    return _HINT_CACHE[cls]


def _conform(value: Any, hint: Any, path: str) -> Any:
    """``value`` as the record stores the declared type ``hint`` (a float field holds a float, so
    ``1`` and ``1.0`` give one hash; a whole float in an int field becomes an int; tuples of the
    declared length; numbers finite), or a ValueError naming the parameter.  Nested records are
    conformed field by field."""
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, hint):
            raise ValueError(f"{path} must be a {hint.__name__} record (an object of its "
                             f"parameters), got {value!r}")
        hints = _hints(hint)
        return dataclasses.replace(value, **{
            f.name: _conform(getattr(value, f.name), hints[f.name], f"{path}.{f.name}")
            for f in dataclasses.fields(value)})
    value = _tuplify(value)
    if typing.get_origin(hint) is tuple:
        items = typing.get_args(hint)
        if items[-1] is Ellipsis:
            if not isinstance(value, tuple):
                raise ValueError(f"{path} must be a list, got {value!r}")
            items = (items[0],) * len(value)
        elif not isinstance(value, tuple) or len(value) != len(items):
            shape = {2: " (x, y)", 3: " (start, end, count)"}.get(len(items), "")
            raise ValueError(f"{path} must hold {len(items)} values{shape}, got {value!r}")
        return tuple(_conform(v, item, f"{path}[{k}]")
                     for k, (v, item) in enumerate(zip(value, items, strict=True)))
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{path} is a switch: it must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{path} must be a name, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{path} must be a number, got {value!r}")
    try:
        finite = math.isfinite(value)
    except OverflowError:
        raise ValueError(f"{path} must be a finite number, got an integer too large for a "
                         "float") from None
    if not finite:
        raise ValueError(f"{path} must be a finite number, got {value!r}")
    if hint is int:
        if isinstance(value, float) and not value.is_integer():
            raise ValueError(f"{path} must be a whole number, got {value!r}")
        if not -2**63 <= value < 2**63:
            raise ValueError(f"{path} must fit a 64-bit integer, got {value!r}")
        return int(value)
    return float(value)


def _validate(p: ModelParams) -> None:
    """Reject values that cannot be physical, naming the parameter (the record is conformed:
    every number is finite and of its declared type)."""

    def positive(path: str, value: float) -> None:
        if not value > 0:
            raise ValueError(f"{path} must be a finite positive number, got {value!r}")

    def non_negative(path: str, value: float) -> None:
        if not value >= 0:
            raise ValueError(f"{path} must be >= 0, got {value!r}")

    for name in ("hat", "thigh", "shank", "foot"):
        seg = getattr(p.body, name)
        for attr in ("mass", "length", "inertia"):
            positive(f"body.{name}.{attr}", getattr(seg, attr))
    positive("body.gravity", p.body.gravity)
    if not p.body.heel_x < p.body.toe_x:
        raise ValueError(f"body.heel_x ({p.body.heel_x}) must lie behind body.toe_x "
                         f"({p.body.toe_x})")
    m = p.muscles
    n = m.n
    for attr in ("max_force", "length_at_zero", "slack_length", "optimal_length", "width",
                 "moment_arm_hip", "moment_arm_knee", "moment_arm_ankle"):
        values = getattr(m, attr)
        if len(values) != 6:
            raise ValueError(f"muscles.{attr} must hold 6 numbers ({', '.join(MUSCLE_NAMES)}), "
                             f"got {values!r}")
    for attr in ("max_force", "slack_length", "optimal_length", "width"):
        for i, v in enumerate(getattr(m, attr)):
            positive(f"muscles.{attr}[{MUSCLE_NAMES[i] if n == 6 else i}]", v)
    for attr in ("see_strain_at_max_force", "fv_a", "max_velocity", "damping",
                 "activation_time", "deactivation_time", "min_stimulation", "ce_guard_length"):
        positive(f"muscles.{attr}", getattr(m, attr))
    if not m.fv_gmax > 1.0:
        raise ValueError(f"muscles.fv_gmax must exceed 1, got {m.fv_gmax!r}")
    if not m.min_stimulation < 1.0:
        raise ValueError(f"muscles.min_stimulation must be below 1, got {m.min_stimulation!r}")
    pa = p.passive
    non_negative("passive.joint_damping", pa.joint_damping)
    positive("passive.stop_stiffness", pa.stop_stiffness)
    if len(pa.range_of_motion_deg) != 3:
        raise ValueError("passive.range_of_motion_deg must hold (lower, upper) for hip, knee and "
                         "ankle")
    for joint, bounds in zip(("hip", "knee", "ankle"), pa.range_of_motion_deg, strict=True):
        if not bounds[0] < bounds[1]:
            raise ValueError(f"passive.range_of_motion_deg ({joint}) must be (lower, upper) with "
                             f"lower < upper, got {bounds!r}")
    c = p.contacts
    for attr in ("foot_a", "foot_b", "foot_c", "foot_d", "foot_e", "thigh_stiffness",
                 "back_stiffness", "friction_velocity", "velocity_smoothing", "thigh_extent"):
        positive(f"contacts.{attr}", getattr(c, attr))
    for attr in ("friction", "thigh_damping", "back_damping", "thigh_offset"):
        non_negative(f"contacts.{attr}", getattr(c, attr))
    whole_number("contacts.thigh_count", c.thigh_count, 2, MAX_REGION_ELEMENTS)
    for name in ("foot_regions", "back_points", "trunk_points"):
        if len(getattr(c, name)) > MAX_REGION_ELEMENTS:
            raise ValueError(f"contacts.{name} may hold at most {MAX_REGION_ELEMENTS} entries, "
                             f"got {len(getattr(c, name))}")
    for name, what in (("foot_regions", "the feet could not touch the floor and toepan (no "
                                        "pedal force)"),
                       ("back_points", "the back could not touch the seat back")):
        if not getattr(c, name):
            raise ValueError(f"contacts.{name} must not be empty: {what}")
    for k, region in enumerate(c.foot_regions):
        start, end, n_elements = region
        whole_number(f"contacts.foot_regions[{k}] count", n_elements, 1, MAX_REGION_ELEMENTS)
        if not 0.0 <= start < end <= 1.0:
            raise ValueError(f"contacts.foot_regions[{k}] = {region!r} must have "
                             "0 <= start < end <= 1")
    per_foot = sum(int(region[2]) for region in c.foot_regions)
    if per_foot > MAX_REGION_ELEMENTS:
        raise ValueError(f"contacts.foot_regions hold {per_foot} elements per foot; at most "
                         f"{MAX_REGION_ELEMENTS}")
    for attr in ("upper_back_height", "upper_back_clearance", "seat_cushion_travel",
                 "seat_bottoming_ratio", "seat_front_face_depth", "seat_densified_ratio",
                 "seat_densification_damping", "foot_bottomed_stiffness",
                 "foot_bottoming_damping", "trunk_thigh_offset",
                 "trunk_thigh_stiffness", "trunk_thigh_damping",
                 "trunk_thigh_stop_depth", "trunk_thigh_stop_stiffness"):
        non_negative(f"contacts.{attr}", getattr(c, attr))
    for layer, onset, depth in (("seat", "seat_cushion_travel", "seat_material_depth"),
                                ("foot", "foot_law_range", "foot_material_depth")):
        if not 0.0 < getattr(c, onset) < getattr(c, depth):
            raise ValueError(f"contacts.{depth} ({getattr(c, depth)!r} m) must exceed "
                             f"contacts.{onset} ({getattr(c, onset)!r} m) > 0: the {layer}'s "
                             "progressive term runs from one to the other")
    if not 0.0 <= c.trunk_thigh_range[0] < c.trunk_thigh_range[1]:
        raise ValueError("contacts.trunk_thigh_range must be (start, end) with 0 <= start < end, "
                         f"got {c.trunk_thigh_range!r}")
    be = p.belts
    for attr in ("lap_strain_at_reference", "shoulder_strain_at_reference", "reference_force"):
        positive(f"belts.{attr}", getattr(be, attr))
    if p.belts.unloading_ratio < 1.0:
        raise ValueError("belts.unloading_ratio must be >= 1 (1 = elastic unloading), got "
                         f"{p.belts.unloading_ratio!r}")
    for attr in ("slack", "damping_ratio", "lap_stiffness", "shoulder_stiffness",
                 "damping_onset_force"):
        non_negative(f"belts.{attr}", getattr(be, attr))
    cab = p.cabin
    non_negative("cabin.junction_margin", cab.junction_margin)
    non_negative("cabin.seat_back_extension", cab.seat_back_extension)
    for attr in ("knee_point_offset", "knee_bolster_stiffness", "knee_bolster_damping",
                 "airbag_stiffness", "airbag_force_limit", "airbag_damping", "wheel_rim_depth",
                 "wheel_rim_stiffness"):
        non_negative(f"contacts.{attr}", getattr(c, attr))
    non_negative("belts.shoulder_load_limit", be.shoulder_load_limit)
    non_negative("cabin.pedal_standoff", cab.pedal_standoff)
    positive("cabin.pedal_pad_length", cab.pedal_pad_length)
    if not 0.0 <= cab.pedal_along <= cab.toepan_length:
        raise ValueError(f"cabin.pedal_along ({cab.pedal_along!r} m) must lie on the toepan, "
                         f"0 to cabin.toepan_length ({cab.toepan_length!r} m)")
    for attr in ("seat_pan_length", "seat_back_length", "toepan_length", "floorpan_length"):
        positive(f"cabin.{attr}", getattr(cab, attr))
    for attr, low, high in (("seat_pan_angle_deg", -30.0, 45.0),
                            ("seat_back_angle_deg", -10.0, 60.0),
                            ("toepan_angle_deg", 10.0, 80.0)):
        value = getattr(cab, attr)
        if not low <= value <= high:
            raise ValueError(f"cabin.{attr} must lie in [{low}, {high}] deg, got {value!r}")
    pr = p.protocol
    for attr in ("seated_duration", "ramp_duration", "hold_duration", "crash_margin",
                 "max_pedal_force", "max_heel_distance", "max_hat_com_height"):
        positive(f"protocol.{attr}", getattr(pr, attr))
    for attr in ("seated_duration", "ramp_duration", "hold_duration", "crash_margin"):
        if getattr(pr, attr) > MAX_PHASE_DURATION:
            raise ValueError(f"protocol.{attr} must be at most {MAX_PHASE_DURATION:g} s (a "
                             f"recorded trial keeps every 0.1 ms), got {getattr(pr, attr)!r}")
    if len(pr.initial_posture_deg) != 9:
        raise ValueError("protocol.initial_posture_deg must hold 9 numbers (q, angles in deg)")
    it = p.integrator
    if it.method not in INTEGRATION_METHODS:
        raise ValueError(f"integrator.method must be one of {list(INTEGRATION_METHODS)}, "
                         f"got {it.method!r}")
    for attr in ("rtol", "atol_position", "atol_velocity", "atol_muscle_length",
                 "atol_activation", "max_step", "max_step_crash", "min_step",
                 "pulse_sample_dt"):
        positive(f"integrator.{attr}", getattr(it, attr))
    whole_number("integrator.max_steps", it.max_steps, 1)
    low, high = PULSE_SAMPLE_DT_RANGE
    if not low <= it.pulse_sample_dt <= high:
        raise ValueError(f"integrator.pulse_sample_dt must lie in [{low:g}, {high:g}] s (the "
                         f"pulse's resampling grid), got {it.pulse_sample_dt!r}")
    for attr in ("max_step", "max_step_crash"):
        if not it.min_step < getattr(it, attr):
            raise ValueError(f"integrator.min_step ({it.min_step!r}) must be below "
                             f"integrator.{attr} ({getattr(it, attr)!r})")
