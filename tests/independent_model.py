"""An independent model of the driver for the tests: forward kinematics written from SPEC
sections 0-1, the cabin's surfaces from its own numbers (SPEC sections 5 and 10), the contact
laws of SPEC section 4 (and the seat's and the feet's progressive terms beyond their range,
issue 24) and the published friction,
none of them taken from the code under test.  The calibrated numbers (cabin, back-point depth,
friction v0) are read from the defaults; every law and published coefficient is written out.
Used by ``test_seated.py`` (the relaxed posture) and ``test_mechanics_by_hand.py`` (the crash
outputs and the force mappings)."""

from __future__ import annotations

import math

import numpy as np

from brake_env.params import ModelParams

WEIGHT = 76.6 * 9.81
H = 1.75
L_HAT, L_THIGH, L_SHANK = 0.28 * H, 0.245 * H, 0.246 * H
HEEL, TOE, PLANTAR = (-0.0583, -0.0683), (0.1577, -0.0683), -0.0683
BODY_MASS = 76.6
_LEG_MASSES = (0.100 * BODY_MASS, 0.0465 * BODY_MASS, 0.0145 * BODY_MASS)
SEGMENT_MASSES = (0.678 * BODY_MASS, *_LEG_MASSES, *_LEG_MASSES)
"""SPEC section 1's mass fractions (kg): HAT, thigh/shank/foot right, then left."""
_LEG_COMS = ((0.0, -0.433 * L_THIGH), (0.0, -0.433 * L_SHANK), (0.0747, -0.0341))
SEGMENT_COMS = ((0.0, 0.626 * L_HAT), *_LEG_COMS, *_LEG_COMS)
"""Each segment's COM in its own frame (m, SPEC section 1): 0.626 and 0.433 of the length from
the proximal joint (toward the shoulder for the HAT, distally for the legs), the foot's from
the ankle."""


def cabin_surfaces(cabin):
    """The four surfaces from the cabin's own numbers (seat bight, angles, lengths; SPEC sections
    5 and 10), start -> end with the outward normal to the left (into the cabin), written here
    with our own trigonometry rather than taken from ``CabinParams``' derived segments."""
    bx, by = cabin.seat_bight
    pan = math.radians(cabin.seat_pan_angle_deg)
    back = math.radians(cabin.seat_back_angle_deg)      # recline from vertical
    toe = math.radians(cabin.toepan_angle_deg)
    return {
        "floorpan": ((-cabin.floorpan_length, 0.0), (0.0, 0.0)),
        "toepan": ((0.0, 0.0), (cabin.toepan_length * math.cos(toe),
                                cabin.toepan_length * math.sin(toe))),
        "seat_pan": ((bx, by), (bx + cabin.seat_pan_length * math.cos(pan),
                                by + cabin.seat_pan_length * math.sin(pan))),
        # from the top down to the bight, so the normal points forward
        "seat_back": ((bx - cabin.seat_back_length * math.sin(back),
                       by + cabin.seat_back_length * math.cos(back)), (bx, by)),
        # the optional restraints are given as segments
        "knee_bolster": cabin.knee_bolster,
        "steering_wheel": cabin.steering_wheel,
    }


def cabin_extents(cabin):
    """How far (m) each surface acts past its (start, end): ends shared with another surface
    act ``junction_margin`` past them (floorpan/toepan corner, seat bight), and the seat back
    acts ``seat_back_extension`` below the bight (the seat is a solid block there)."""
    m = cabin.junction_margin
    return {"floorpan": (0.0, m), "toepan": (m, 0.0), "seat_pan": (m, 0.0),
            "seat_back": (0.0, max(m, cabin.seat_back_extension)), "knee_bolster": (0.0, 0.0),
            "steering_wheel": (0.0, 0.0)}


CABIN = ModelParams().cabin
SURFACES = cabin_surfaces(CABIN)
EXTENTS = cabin_extents(CABIN)
CONTACTS = ModelParams().contacts
BACK_POINTS = CONTACTS.back_points
FRICTION = 1.0                                  # published (SPEC section 4)
FRICTION_V0 = CONTACTS.friction_velocity        # calibrated (SPEC section 10)
# SPEC section 5's bight (-0.88, 0.17) and nominal hip (-0.73, 0.29): the nominal hip sits
# (0.15, 0.12) m from the bight, which moves with the calibrated seat
NOMINAL_HIP = (CABIN.seat_bight[0] + 0.15, CABIN.seat_bight[1] + 0.12)
FOOT_SURFACES = ("floorpan", "toepan")


# ---------------------------------------------------------------------------------------------
# Independent kinematics and contact laws


def segment_frames(q):
    """Absolute angle and origin of the 7 segments (HAT, thigh/shank/foot right, then left)."""
    phi = np.zeros(7)
    origin = np.zeros((7, 2))
    phi[0] = q[2]
    origin[0] = q[0], q[1]
    for side in range(2):
        b, c = 1 + 3 * side, 3 + 3 * side
        phi[b] = q[2] + q[c]
        phi[b + 1] = phi[b] + q[c + 1]
        phi[b + 2] = phi[b + 1] + q[c + 2]
        origin[b] = origin[0]
        # the distal joint sits at (0, -L) in the proximal segment's frame
        origin[b + 1] = origin[b] + L_THIGH * np.array([math.sin(phi[b]), -math.cos(phi[b])])
        origin[b + 2] = origin[b + 1] + L_SHANK * np.array([math.sin(phi[b + 1]),
                                                            -math.cos(phi[b + 1])])
    return phi, origin


def world(q, seg, lx, ly):
    phi, origin = segment_frames(q)
    c, s = math.cos(phi[seg]), math.sin(phi[seg])
    return origin[seg] + np.array([c * lx - s * ly, s * lx + c * ly])


def surface_frame(name):
    (ax, ay), (bx, by) = SURFACES[name]
    length = math.hypot(bx - ax, by - ay)
    t = np.array([bx - ax, by - ay]) / length
    n = np.array([-t[1], t[0]])
    return np.array([ax, ay]), t, n, length


def penetration(point, name):
    """(penetration, inside-extent) of a point against a surface; the extent includes the
    margins by which the surface acts past its ends (:func:`cabin_extents`)."""
    a, t, n, length = surface_frame(name)
    d = point - a
    along = d @ t
    before, after = EXTENTS[name]
    return -(d @ n), -before <= along <= length + after


def contact_elements():
    """(segment, lx, ly, law, surfaces) from the SPEC section 4 layout (the foot regions'
    placement read from the defaults: calibrated, issue 24)."""
    out = []
    span = TOE[0] - HEEL[0]
    for seg in (3, 6):
        for start, end, count in CONTACTS.foot_regions:
            for k in range(count):
                x = HEEL[0] + span * (start + (end - start) * (k + 0.5) / count)
                out.append((seg, x, PLANTAR, "foot", FOOT_SURFACES))
    for seg in (1, 4):
        for k in range(30):
            out.append((seg, -0.07, -0.85 * L_THIGH * k / 29, "thigh", ("seat_pan",)))
    # L5 and T4 (calibrated depth) against the seat back, and against the seat pan, so a
    # reclining trunk lies on the seat (SPEC section 10); and the shoulder-blade element on
    # their line at its height, its clearance in front of it
    (x5, y5), (x4, y4) = BACK_POINTS
    h = CONTACTS.upper_back_height
    shoulder_blade = (x5 + (x4 - x5) * (h - y5) / (y4 - y5) + CONTACTS.upper_back_clearance, h)
    for lx, ly in (*BACK_POINTS, shoulder_blade):
        out.append((0, lx, ly, "back", ("seat_back", "seat_pan")))
    return out


def smooth_signed_power(v, e, vs=1e-3):
    """sgn(v)|v|^e; below vs the odd cubic a x + b x^3 (x = |v|/vs) matching value and slope at
    vs: a + b = 1, a + 3 b = e."""
    r = abs(v)
    if r >= vs:
        value = r**e
    else:
        x = r / vs
        value = vs**e * ((3 - e) / 2 * x + (e - 1) / 2 * x**3)
    return math.copysign(value, v) if v != 0 else 0.0


SEAT_TERM = (0.020, 0.095, 30.0, 1.0)
"""The seat's progressive term (issue 24): from the 20 mm cushion travel to the 95 mm of foam and
buttock tissue, added stiffness rising to 30 times the cushion's, Hunt-Crossley damping 1 s/m."""
FOOT_TERM = (0.010, 0.020, 1.0e6, 1.0)
"""The foot's (issue 24): from the published law's 10 mm to the 20 mm heel pad and sole, rising
to 1e6 N/m per element, Hunt-Crossley damping 1 s/m."""


def progressive(p, p_dot, onset, depth, stiffness, damping):
    """Added force beyond ``onset``: its stiffness rises as ((p - onset) / (depth - onset))^2 to
    ``stiffness`` at ``depth`` and stays there; the elastic force is that stiffness integrated
    from the onset, times (1 + damping p_dot)."""
    e = p - onset
    if e <= 0.0:
        return 0.0
    span = depth - onset
    if e < span:
        elastic = stiffness * e**3 / (3.0 * span**2)
    else:
        elastic = stiffness * (span / 3.0 + (e - span))
    return elastic * (1.0 + damping * p_dot)


BONE_ON_PAN = (0.095, 300.0, 0.003)
"""Beyond the seat's material (95 mm) the occupant's bone meets the pan: stiffness 300 x the
cushion's and damping sqrt(300) x its damping, phased in linearly over the first 3 mm."""


def bone_on_pan(k, c, p, p_dot):
    depth, ratio, width = BONE_ON_PAN
    excess = p - depth
    if excess <= 0.0:
        return 0.0
    share = min(excess / width, 1.0)
    stiff = ratio * k
    spring = 0.5 * stiff * excess * share if share < 1.0 else stiff * (excess - 0.5 * width)
    return spring + math.sqrt(ratio) * c * share * p_dot


def normal_law(law, p, p_dot):
    if law == "foot":
        f = (8839 * p**1.066 + 376.8 * p**0.4456 * smooth_signed_power(p_dot, 0.3896)
             + progressive(p, p_dot, *FOOT_TERM))
    else:
        k, c = (657.12, 57.92) if law == "thigh" else (19715.0, 1737.5)
        onset, depth, ratio, damping = SEAT_TERM
        f = (k * p + c * p_dot + progressive(p, p_dot, onset, depth, ratio * k, damping)
             + bone_on_pan(k, c, p, p_dot))
    return max(f, 0.0)


def point_velocity(q, qd, seg, lx, ly, h=1e-7):
    """Velocity (m/s) of a body point, by central differences of the independent kinematics."""
    return (world(q + h * qd, seg, lx, ly) - world(q - h * qd, seg, lx, ly)) / (2 * h)


def element_forces(y):
    """Every element against every surface it acts on, by the SPEC laws: yields (segment, lx,
    ly, law, surface, penetration (m, -1 beyond the surface's extent), force (2,) on the body
    (N, normal + friction; zero when not in contact))."""
    q, qd = y[:9], y[9:18]
    for seg, lx, ly, law, names in contact_elements():
        point = world(q, seg, lx, ly)
        vel = point_velocity(q, qd, seg, lx, ly)
        for name in names:
            p, inside = penetration(point, name)
            force = np.zeros(2)
            if p > 0 and inside:
                _, t, n, _ = surface_frame(name)
                fn = normal_law(law, p, -(vel @ n))
                vt = vel @ t
                force = fn * n - FRICTION * fn * vt / math.sqrt(vt**2 + FRICTION_V0**2) * t
            yield seg, lx, ly, law, name, (p if inside else -1.0), force
    if CONTACTS.pedal_pad:
        yield pedal_pad_force(q, qd)


def pedal_point():
    """The pedal pad (issue 24): ``pedal_along`` up the toepan line from the junction and
    ``pedal_standoff`` in front of it along the toepan's normal (m)."""
    a, t, n, _ = surface_frame("toepan")
    return a + CABIN.pedal_along * t + CABIN.pedal_standoff * n


def pedal_pad_force(q, qd):
    """The pad against the right foot's sole, as an element row of :func:`element_forces`
    (segment 3, the sole point over the pad, law "pedal", surface "pedal"): the pad point's
    height above the sole line, in the foot's frame, is the penetration; the force is the foot
    law times the forefoot elements the pad's length covers, along the foot's normal, with
    friction against the sole point's slip along the sole."""
    phi, origin = segment_frames(q)
    c, s = math.cos(phi[3]), math.sin(phi[3])
    x_axis, y_axis = np.array([c, s]), np.array([-s, c])
    d = pedal_point() - origin[3]
    along, p = d @ x_axis, d @ y_axis - PLANTAR
    if not (0.0 < p <= -PLANTAR and HEEL[0] <= along <= TOE[0]):
        return 3, along, PLANTAR, "pedal", "pedal", -1.0, np.zeros(2)
    start, end, count = CONTACTS.foot_regions[-1]
    scale = CABIN.pedal_pad_length / ((end - start) * (TOE[0] - HEEL[0]) / count)
    vel = point_velocity(q, qd, 3, along, PLANTAR)
    fn = scale * normal_law("foot", p, -(vel @ y_axis))
    vt = vel @ x_axis
    force = fn * y_axis - FRICTION * fn * vt / math.sqrt(vt**2 + FRICTION_V0**2) * x_axis
    return 3, along, PLANTAR, "pedal", "pedal", p, force


def external_forces(y):
    """Sum of contact forces (normal + friction) by the SPEC laws, per surface, the normal
    force under each foot, and per-element penetrations (segment, law, surface, p)."""
    totals = {name: np.zeros(2) for name in (*SURFACES, "pedal")}
    per_foot = {3: 0.0, 6: 0.0}
    pens = []
    for seg, _, _, law, name, p, force in element_forces(y):
        pens.append((seg, law, name, p))
        totals[name] += force
        if seg in per_foot and p > 0 and name != "pedal":
            per_foot[seg] += force @ surface_frame(name)[2]
    return totals, per_foot, pens
