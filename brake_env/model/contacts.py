"""Contact elements, friction and belts (SPEC section 4).

Every contact element is a point fixed on a segment that acts against some of the cabin surfaces
(:mod:`brake_env.model.cabin`).  Penetration ``p`` (m, >= 0) and its rate ``p_dot`` (m/s, positive
when compressing) are measured along the surface's outward normal.  Element table columns
are ``EL_*``; laws: ``LAW_FOOT`` F = a p^b + c p^d sgn(p_dot)|p_dot|^e; ``LAW_LINEAR``
F = k p + c p_dot (seat cushions; also the optional knee bolster); ``LAW_AIRBAG`` for the
optional steering wheel.  Foot and seat elements add a progressive term beyond the range of
their published law (:func:`progressive_force`: the heel pad and sole, or the foam and the
buttock tissue, bottoming out); brake-env 0.x's v0 seat instead adds a stiff plate,
:func:`bottoming_force`.  The sum is clamped at F >= 0.  Friction on every
element opposes the slip velocity v_t: F_t = -mu F_n v_t / sqrt(v_t^2 + v0^2).
"""

from __future__ import annotations

import numpy as np

from brake_env._jit import inline_kernel, kernel
from brake_env.model.cabin import (
    FLOORPAN,
    KNEE_BOLSTER,
    SEAT_BACK,
    SEAT_PAN,
    STEERING_WHEEL,
    SURF_AX,
    SURF_AY,
    SURF_END_MARGIN,
    SURF_FRONT_FACE_DEPTH,
    SURF_LENGTH,
    SURF_NX,
    SURF_NY,
    SURF_START_MARGIN,
    SURF_TX,
    SURF_TY,
    TOEPAN,
)
from brake_env.params import ModelParams

EL_SEG = 0
EL_LX = 1
EL_LY = 2
EL_LAW = 3
EL_P1 = 4
EL_P2 = 5
EL_P3 = 6
EL_P4 = 7
EL_P5 = 8
EL_SURFACES = 9
EL_GROUP = 10
EL_PROGRESSIVE_ONSET = 11
EL_PROGRESSIVE_DEPTH = 12
EL_PROGRESSIVE_STIFFNESS = 13
EL_PROGRESSIVE_DAMPING = 14
EL_COLUMNS = 15

LAW_FOOT = 0
LAW_LINEAR = 1
LAW_AIRBAG = 2

BOTTOMING_WIDTH = 0.003
"""Penetration (m) beyond the cushion travel over which the bottoming stiffness builds up
(quadratic onset: force and stiffness stay continuous, so the stiff integrator sees no kink)."""

FOOT_LAW_ELEMENT = 0
"""Row of :func:`element_table` whose law the pedal pad uses: the element table starts with
the right foot's elements, and every foot element has the same law."""

GROUP_OTHER = 0
GROUP_RIGHT_FOOT = 1
GROUP_RIGHT_REARFOOT = 2
GROUP_LEFT_FOOT = 3
GROUP_RESTRAINT = 4
"""Elements of the optional knee bolster and steering wheel/airbag: deformable restraints, so
their penetration (the crush of bolster foam and bag) is not a contact passing through."""

SEG_HAT = 0
SEG_THIGH_R = 1
SEG_FOOT_R = 3
SEG_THIGH_L = 4
SEG_FOOT_L = 6


def foot_element_positions(params: ModelParams) -> list[tuple[float, bool]]:
    """Foot-frame x (m) of the plantar elements and whether each is a rearfoot element: centres
    of equal sub-intervals of each region of the heel-to-toe line."""
    b = params.body
    span = b.toe_x - b.heel_x
    out = []
    for region, (start, end, count) in enumerate(params.contacts.foot_regions):
        for k in range(int(count)):
            frac = start + (end - start) * (k + 0.5) / count
            out.append((b.heel_x + frac * span, region == 0))
    return out


def element_table(params: ModelParams) -> np.ndarray:
    """(n_elements, EL_COLUMNS) table of all contact elements."""
    c = params.contacts
    b = params.body
    rows = []
    foot_surfaces = (1 << FLOORPAN) | (1 << TOEPAN)
    foot_progressive = (c.foot_law_range, c.foot_material_depth, c.foot_bottomed_stiffness,
                        c.foot_bottoming_damping)
    for seg, side_group in ((SEG_FOOT_R, GROUP_RIGHT_FOOT), (SEG_FOOT_L, GROUP_LEFT_FOOT)):
        for x, rear in foot_element_positions(params):
            group = GROUP_RIGHT_REARFOOT if rear and side_group == GROUP_RIGHT_FOOT else side_group
            rows.append((seg, x, b.plantar_y, LAW_FOOT, c.foot_a, c.foot_b, c.foot_c, c.foot_d,
                         c.foot_e, foot_surfaces, group, *foot_progressive))
    thigh_law = (LAW_LINEAR, c.thigh_stiffness, c.thigh_damping,
                 *_bottoming(c, c.thigh_stiffness, c.thigh_damping))
    for seg in (SEG_THIGH_R, SEG_THIGH_L):
        for k in range(c.thigh_count):
            along = -c.thigh_extent * b.thigh.length * k / (c.thigh_count - 1)
            rows.append((seg, -c.thigh_offset, along, *thigh_law, 1 << SEAT_PAN, GROUP_OTHER,
                         *_seat_progressive(c, c.thigh_stiffness)))
    # The back also meets the seat pan: a trunk that reclines or slides down lies on the seat,
    # it does not pass under it.
    back_law = (LAW_LINEAR, c.back_stiffness, c.back_damping,
                *_bottoming(c, c.back_stiffness, c.back_damping))
    for x, y in (*c.back_points, *upper_back_points(c)):
        rows.append((SEG_HAT, x, y, *back_law, (1 << SEAT_BACK) | (1 << SEAT_PAN), GROUP_OTHER,
                     *_seat_progressive(c, c.back_stiffness)))
    if c.knee_bolster:
        # the front of each knee, on the thigh axis just beyond the knee joint
        for seg in (SEG_THIGH_R, SEG_THIGH_L):
            rows.append((seg, 0.0, -(b.thigh.length + c.knee_point_offset), LAW_LINEAR,
                         c.knee_bolster_stiffness, c.knee_bolster_damping, 0.0, 0.0, 0.0,
                         1 << KNEE_BOLSTER, GROUP_RESTRAINT, *NO_PROGRESSIVE))
    if c.steering_wheel:
        rows.append((SEG_HAT, *c.chest_point, LAW_AIRBAG, c.airbag_stiffness, c.airbag_damping,
                     c.airbag_force_limit, c.wheel_rim_depth, c.wheel_rim_stiffness,
                     1 << STEERING_WHEEL, GROUP_RESTRAINT, *NO_PROGRESSIVE))
    return np.array(rows, dtype=np.float64)


def upper_back_points(c) -> list[tuple[float, float]]:
    """HAT-frame point (m) of the shoulder-blade element (``contacts.upper_back_height``; none
    at height 0): on the line through the first two back points, ``upper_back_clearance``
    anterior of it."""
    if c.upper_back_height <= 0.0 or len(c.back_points) < 2:
        return []
    (x0, y0), (x1, y1) = c.back_points[0], c.back_points[1]
    x = x0 + (x1 - x0) * (c.upper_back_height - y0) / (y1 - y0)
    return [(x + c.upper_back_clearance, c.upper_back_height)]


NO_PROGRESSIVE = (0.0, 0.0, 0.0, 0.0)
"""Progressive-term columns of an element without one (stiffness 0)."""


def _seat_progressive(c, stiffness: float) -> tuple[float, float, float, float]:
    """(onset, depth (m), end stiffness (N/m), damping (s/m)) of a seat element's progressive
    term: from the cushion travel, rising to ``seat_densified_ratio`` times the element's
    cushion stiffness at ``seat_material_depth``."""
    return (c.seat_cushion_travel, c.seat_material_depth, stiffness * c.seat_densified_ratio,
            c.seat_densification_damping)


def _bottoming(c, stiffness: float, damping: float) -> tuple[float, float, float]:
    """(travel (m), stiffness (N/m), damping (N s/m)) of a seat element's bottoming term: the
    cushion stiffness times ``seat_bottoming_ratio`` and, by the publication's own rule for the
    cushion (critical damping of the same mass share, c = 2 sqrt(k m)), its damping times the
    square root of the ratio.  It starts where the compressible material ends: at the
    cushion's travel without the progressive term (v0), at ``seat_material_depth`` with it
    (the occupant's bone on the pan)."""
    ratio = c.seat_bottoming_ratio
    travel = c.seat_material_depth if c.seat_densified_ratio > 0.0 else c.seat_cushion_travel
    return travel, stiffness * ratio, damping * ratio ** 0.5


@inline_kernel
def bottoming_force(p, p_dot, travel, stiffness, damping):
    """Force (N) and dF/dp_dot (N s/m) that a bottomed seat cushion adds at penetration p (m)
    and rate p_dot (m/s): zero up to ``travel``, then k e^2 / (2 w) + c p_dot e / w over the
    onset width w = BOTTOMING_WIDTH, and k (e - w / 2) + c p_dot beyond it (e = p - travel)."""
    excess = p - travel
    if stiffness == 0.0 or excess <= 0.0:
        return 0.0, 0.0
    if excess < BOTTOMING_WIDTH:
        share = excess / BOTTOMING_WIDTH
        return 0.5 * stiffness * excess * share + damping * share * p_dot, damping * share
    return stiffness * (excess - 0.5 * BOTTOMING_WIDTH) + damping * p_dot, damping


@inline_kernel
def progressive_force(p, p_dot, onset, depth, stiffness, damping):
    """Force (N) and dF/dp_dot (N s/m) that a compressed layer adds at penetration p (m) and
    rate p_dot (m/s) beyond the range of the element's own law: zero up to ``onset``; from there
    the added stiffness rises as ((p - onset) / (depth - onset))^2 to ``stiffness`` (N/m) at
    ``depth``, the material's full compression, and stays at it beyond (bone on the pan or
    floor); the elastic force E(p) is its integral, a cube as in the cubic foot laws of
    crash_contacts_and_pulses.md section 2.3, continuous with continuous slope.  Hunt-Crossley
    damping E(p) (1 + h p_dot) (h = ``damping``, s/m): no force jump at the onset, and a loss
    that grows with the impact speed (foam, heel pad).  Stiffness 0: none."""
    excess = p - onset
    if stiffness == 0.0 or excess <= 0.0:
        return 0.0, 0.0
    span = depth - onset
    if excess < span:
        # the cube written out: no libm pow (whose last bits differ between glibc's paths)
        share = excess / span
        elastic = stiffness * span / 3.0 * (share * share * share)
    else:
        elastic = stiffness * (span / 3.0 + excess - span)
    return elastic * (1.0 + damping * p_dot), elastic * damping


@inline_kernel
def smooth_power(rate, exponent, v_smooth):
    """sgn(rate) |rate|^exponent, replaced below |rate| < v_smooth by the odd cubic that matches
    its value and slope at v_smooth (keeps the law Lipschitz); returns (value, derivative)."""
    r = abs(rate)
    if r >= v_smooth:
        value = r ** exponent
        slope = exponent * value / r
    else:
        scale = v_smooth ** exponent
        x = r / v_smooth
        a = 0.5 * (3.0 - exponent)
        b = 0.5 * (exponent - 1.0)
        value = scale * (a * x + b * x * x * x)
        slope = scale * (a + 3.0 * b * x * x) / v_smooth
    return (value if rate >= 0.0 else -value), slope


@inline_kernel
def normal_force(law, p, p_dot, p1, p2, p3, p4, p5, v_smooth):
    """:func:`law_force` clamped at F >= 0 (a contact only pushes): the normal force (N) of an
    element without a progressive term and dF/dp_dot (N s/m)."""
    force, slope = law_force(law, p, p_dot, p1, p2, p3, p4, p5, v_smooth)
    if force <= 0.0:
        return 0.0, 0.0
    return force, slope


@inline_kernel
def law_force(law, p, p_dot, p1, p2, p3, p4, p5, v_smooth):
    """Force (N, before the clamp at 0) of one element's own law and dF/dp_dot (N s/m) at
    penetration p > 0 (m).

    ``LAW_AIRBAG`` (chest on the steering wheel): p1..p5 = k, c, force limit, rim depth, rim
    stiffness: F = min(k p, limit) + c p_dot + k_rim max(0, p - rim depth): the bag's pressure
    force levels off as it vents, then the rim behind it is met.

    ``LAW_FOOT``: p1..p5 = a, b, c, d, e; ``LAW_LINEAR``: p1, p2 = k, c and p3, p4, p5 = travel,
    stiffness and damping of :func:`bottoming_force` (stiffness 0: a linear cushion without
    bottoming, the publication's law)."""
    if law == LAW_FOOT:
        log_p = np.log(p)
        pd = np.exp(p4 * log_p)
        g, dg = smooth_power(p_dot, p5, v_smooth)
        force = p1 * np.exp(p2 * log_p) + p3 * pd * g
        slope = p3 * pd * dg
    elif law == LAW_AIRBAG:
        force = min(p1 * p, p3) + p2 * p_dot
        if p > p4:
            force += p5 * (p - p4)
        slope = p2
    else:
        extra, extra_slope = bottoming_force(p, p_dot, p3, p4, p5)
        force = p1 * p + p2 * p_dot + extra
        slope = p2 + extra_slope
    return force, slope


@inline_kernel
def surface_depth(px, py, surfaces, k):
    """Depth (m) of the point (px, py) below surface k's line: positive inside, before the
    segment's ends are checked.  The cheap screen of :func:`surface_contact`, which starts
    with it; a caller may skip the contact when it is not positive."""
    return -((px - surfaces[k, SURF_AX]) * surfaces[k, SURF_NX]
             + (py - surfaces[k, SURF_AY]) * surfaces[k, SURF_NY])


@inline_kernel
def surface_contact(px, py, vx, vy, elements, e, surfaces, k, friction, v0, v_smooth):
    """Force (fx, fy) of surface k on element e, a point at (px, py) moving at (vx, vy), with the
    normal force, the damping coefficients (c_n, c_t) >= 0 of the linearised law
    dF/dv = -(c_n n n^T + c_t t t^T) and the penetration (m).  Zero when the point is outside
    the segment or not penetrating.  (Indices rather than row views: views cost reference
    counting in the hot loop.)

    A surface with a front face (``SURF_FRONT_FACE_DEPTH`` > 0) is the top of a block: a point
    deeper than that below the top and nearer to the end line meets the end face instead, with
    the end face's normal (the surface tangent) and tangent (minus the normal); its damping
    coefficients come back swapped, (c_t, c_n), so that c_n n n^T + c_t t t^T in the top's
    (n, t) is still the linearised law."""
    p = surface_depth(px, py, surfaces, k)
    if p <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    dx = px - surfaces[k, SURF_AX]
    dy = py - surfaces[k, SURF_AY]
    tx = surfaces[k, SURF_TX]
    ty = surfaces[k, SURF_TY]
    nx = surfaces[k, SURF_NX]
    ny = surfaces[k, SURF_NY]
    along = dx * tx + dy * ty
    if (along < -surfaces[k, SURF_START_MARGIN]
            or along > surfaces[k, SURF_LENGTH] + surfaces[k, SURF_END_MARGIN]):
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    front_face = surfaces[k, SURF_FRONT_FACE_DEPTH]
    if front_face > 0.0 and p > front_face:
        behind_face = surfaces[k, SURF_LENGTH] - along
        if behind_face < p:
            if behind_face <= 0.0:
                return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            fx, fy, fn, c_n, c_t = _face_force(behind_face, -(vx * tx + vy * ty),
                                               -(vx * nx + vy * ny), tx, ty, -nx, -ny,
                                               elements, e, friction, v0, v_smooth)
            return fx, fy, fn, c_t, c_n, behind_face
    fx, fy, fn, c_n, c_t = _face_force(p, -(vx * nx + vy * ny), vx * tx + vy * ty, nx, ny,
                                       tx, ty, elements, e, friction, v0, v_smooth)
    return fx, fy, fn, c_n, c_t, p


@inline_kernel
def _face_force(p, p_dot, vt, nx, ny, tx, ty, elements, e, friction, v0, v_smooth):
    """(fx, fy, fn, c_n, c_t) of element e's law at penetration p (m) and rate p_dot (m/s)
    against a face with outward normal n and tangent t, with friction against the slip
    velocity vt (m/s) along t."""
    fn, c_n = law_force(int(elements[e, EL_LAW]), p, p_dot, elements[e, EL_P1],
                        elements[e, EL_P2], elements[e, EL_P3], elements[e, EL_P4],
                        elements[e, EL_P5], v_smooth)
    extra, extra_slope = progressive_force(p, p_dot, elements[e, EL_PROGRESSIVE_ONSET],
                                           elements[e, EL_PROGRESSIVE_DEPTH],
                                           elements[e, EL_PROGRESSIVE_STIFFNESS],
                                           elements[e, EL_PROGRESSIVE_DAMPING])
    fn += extra
    c_n += extra_slope
    if fn <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    root = np.sqrt(vt * vt + v0 * v0)
    ft = -friction * fn * vt / root
    c_t = friction * fn * v0 * v0 / (root * root * root)
    return fn * nx + ft * tx, fn * ny + ft * ty, fn, c_n, c_t


@inline_kernel
def pedal_contact(foot_x, foot_y, foot_vx, foot_vy, omega, cos_phi, sin_phi, pedal_x, pedal_y,
                  heel_x, toe_x, plantar_y, elements, e, scale, friction, v0, v_smooth):
    """Force of the brake pedal's pad on the right foot's sole (SPEC section 10, issue 24).

    The pad is a point of the vehicle (``pedal_x``, ``pedal_y``, m) against the sole, the
    foot-frame line y = ``plantar_y`` between ``heel_x`` and ``toe_x``: the reverse of an
    element against a surface.  Its penetration is the pad's depth above that line and its
    force acts along the foot's own normal (foot-frame +y), through the pad, at the sole point
    over it: the pad's face meets the sole flat, as a pad on a pivoting pedal arm and a shoe
    sole that conforms to it do, so the pedal's force keeps its lever about the ankle when the
    foot turns (a foot on the toepan plane plantarflexes until the toepan's force passes a few
    cm from the ankle).  The law is foot element ``e``'s times ``scale``, the number of
    forefoot elements that the pad's length covers; friction along the sole.  The foot's
    origin (the ankle) is at (``foot_x``, ``foot_y``) moving at (``foot_vx``, ``foot_vy``),
    turning at ``omega``.  Returns (fx, fy, fn, c_n, c_t, p, rx, ry): the force on the foot
    (N), its normal part, the damping coefficients of :func:`surface_contact`, the penetration
    (m) and the sole point relative to the ankle (m); all zero without contact (the pad beyond
    the sole's ends, or deeper than the ankle's height above the sole: the foot passed under
    it)."""
    dx = pedal_x - foot_x
    dy = pedal_y - foot_y
    along = cos_phi * dx + sin_phi * dy
    p = -sin_phi * dx + cos_phi * dy - plantar_y
    if p <= 0.0 or p > -plantar_y or along < heel_x or along > toe_x:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    rx = cos_phi * along - sin_phi * plantar_y
    ry = sin_phi * along + cos_phi * plantar_y
    vx = foot_vx - omega * ry
    vy = foot_vy + omega * rx
    nx = -sin_phi
    ny = cos_phi
    fx, fy, fn, c_n, c_t = _face_force(p, -(vx * nx + vy * ny), vx * cos_phi + vy * sin_phi,
                                       nx, ny, cos_phi, sin_phi, elements, e, friction, v0,
                                       v_smooth)
    return (scale * fx, scale * fy, scale * fn, scale * c_n, scale * c_t, p, rx, ry)


@kernel
def toepan_heel_distance(hx, hy, surfaces):
    """Horizontal distance (m) from the point (hx, hy) to the toepan line, positive when the point
    is behind (rearward of) the toepan."""
    t = surfaces[TOEPAN]
    return surf_x_at_height(t, hy) - hx


@kernel
def surf_x_at_height(surf, y):
    """x (m) of the surface's line at height y (the line must not be horizontal)."""
    return surf[SURF_AX] + (y - surf[SURF_AY]) * surf[SURF_TX] / surf[SURF_TY]


@kernel
def belt_force(px, py, vx, vy, anchor_x, anchor_y, rest_length, max_stretch, stiffness,
               unloading_ratio, damping, damping_onset, load_limit):
    """Tension-only belt from the anchor to a body point at (px, py) moving at (vx, vy), with
    webbing hysteresis and an optional load limiter.  Stretch e = L - L0; loading line
    T_load(e) = k e, or min(k e, ``load_limit``) with a limiter (> 0, N: the retractor pays out
    webbing at that force).  Loading (e >= ``max_stretch`` e_max, the largest stretch so far):
    T = T_load(e).  Unloading and reloading below it: the steeper line
    T = T_load(e_max) - r k (e_max - e) (r = ``unloading_ratio``; r = 1 is an elastic spring,
    r > 1 returns only part of the stored energy and leaves a set; paid-out webbing is never
    recovered).  Plus c dL/dt while the webbing carries load, phased in linearly while the
    spring tension rises from 0 to ``damping_onset`` (N; 0: at once), so the force has no jump
    where the webbing takes up load while lengthening (a Kelvin-Voigt belt jumps there by
    c dL/dt); the total clamped at T >= 0 so a damper never pulls a belt that is paying back
    (and at the load limit).  Returns
    (fx, fy, T) of the force on the body point (N) and e (m).  A non-positive rest length
    means the belt is not locked."""
    if rest_length <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    dx = anchor_x - px
    dy = anchor_y - py
    length = np.sqrt(dx * dx + dy * dy)
    stretch = length - rest_length
    if stretch <= 0.0:
        return 0.0, 0.0, 0.0, stretch
    if stretch >= max_stretch:
        tension = stiffness * stretch
        if 0.0 < load_limit < tension:
            tension = load_limit
    else:
        peak = stiffness * max_stretch
        if 0.0 < load_limit < peak:
            peak = load_limit
        tension = peak - unloading_ratio * stiffness * (max_stretch - stretch)
        if tension <= 0.0:
            return 0.0, 0.0, 0.0, stretch
    if damping != 0.0:
        share = 1.0
        if tension < damping_onset:
            share = tension / damping_onset
        tension += share * damping * -(dx * vx + dy * vy) / length
        if tension <= 0.0:
            return 0.0, 0.0, 0.0, stretch
        if 0.0 < load_limit < tension:
            tension = load_limit
    return tension * dx / length, tension * dy / length, tension, stretch
