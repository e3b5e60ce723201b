"""Navigation: waypoint following and the mode manager (the companion's "brain").

Path following (Beard & McLain, *Small Unmanned Aircraft*, ch. 10): along the straight
leg from w_{i-1} to w_i with course chi_q and cross-track error e (positive right of
the path), the commanded course is chi_c = chi_q - chi_inf (2/pi) atan(k_path e).
The terminal orbit about the last waypoint uses the same book's orbit law chi_c = gamma
+ pi/2 + atan(k_orbit (d - r) / r) (clockwise). A course loop turns chi_c into roll:
psi_dot = k_chi (chi_c - psi), i.e. tan(phi) = V k_chi (chi_c - psi) / g, plus the
orbit's feed-forward roll.

Waypoint sequencing (:func:`sequence_waypoints`, also the SITL's AUTO mission): waypoint
i is passed when the aircraft crosses the half-plane through w_i whose normal bisects
the legs into and out of it. Passing it counts as *reached* only if the aircraft came
within the acceptance radius (``mission.waypoint_radius_m``) on the way; otherwise the
brain reports it *missed* (passed N m from it) and flies on to the next. The brain
sequences only in WAYPOINT mode, so an avoidance that sweeps across a half-plane does
not skip a waypoint. A waypoint inside an obstacle (or so near it that its direction
never clears the obstacle's extent by ``avoid_exit_margin``) would hold the brain in
avoidance forever, orbiting the obstacle: when the waypoint's direction has stayed
inside the target's extent while the heading turned through a full circle, the brain
reports it *unreachable* (never "reached") and flies on to the next waypoint; the last
one is reported once and the brain keeps orbiting the obstacle at R / cos(eta_d), which
stands in for the terminal orbit (the mission is then not complete: paper fig 4 is
this case, its waypoint at the cylinder's centre).

The mode manager (:func:`transition`) chooses between WAYPOINT, AVOID_CYLINDER,
FOLLOW_WALL and the terminal ORBIT, from bearings, and ranges where the sensor gives
them (to order obstacles by nearness and to place them in the world):

* Threat (entry): an obstacle threatens when the nose or the desired course lies inside
  its angular extent widened by ``avoid_enter_margin``.
* Priority: the current target is kept until it exits. Nearness decides, by range where
  there is one (the camera's tracked nearest-point range ``range_m`` with its 1-sigma;
  the geometric sensor gives edge ranges only, and its measurement model cuts every
  obstacle at r_det, so width stays its proxy). A new threat takes over from the visible
  target (:func:`takes_over`): both ranged, only if credibly nearer, r_new + k sigma_new
  + margin < r_cur - k sigma_cur (k ``preempt_range_sigma``, margin
  ``preempt_range_margin_m``; for static obstacles time to contact orders them as range
  does); a ranged threat never from an unranged target (the obstacle being passed close,
  its foot out of view or clipped by the image border, has no range and looks narrow; a
  far wall looks wide, and a misread foot can put it inside r_det); an unranged threat
  (which may be near: a foot below the view gives none) if it looks more than
  ``preempt_width_ratio`` times wider, as seen (not widened by real ends' circles, nor the
  target by the circle of the end being rounded: those are where the brain flies, not
  how near an obstacle is). With neither ranged and both in the side memory (below), the
  one avoided first keeps priority: it takes over again when back in the way (the
  cylinder just passed close, left for a misread far wall, is not flown into while that
  wall's phantom end is rounded), and the other takes over from it only while it is out
  of the way, so the two never trade places every frame. Among new threats the widest is
  taken, unless ranged ones are credibly nearer than it: then the nearest of those
  (:func:`first_threat`). While the current target is unseen, any threat takes over (a
  threat in view outranks an obstacle out of it); so does it while the target's end is
  rounded with the wall itself out of view (the circle is the brain's, not a sighting).
* Side: a cylinder is passed on the side of its edge nearer the nose (DESIGN.md): an
  obstacle to the right (side +1) is guided on its left edge with eta_d > 0. A wall is
  followed in its direction nearer the heading (psi_w with |psi - psi_w| <= 90 deg);
  it lies on the left when its visible chord is left of that direction's vanishing
  bearing -(psi - psi_w) (side -1: guided on the chord's right end, eta_d < 0). A wall
  with one real end in range is passed round that end (:func:`choose_side`). The side
  memory (next) overrides all of these.
* Side memory (:class:`SideMemory`): every obstacle that is the target is remembered
  with its side until ``side_memory_s`` after it was last the target, and placed in the
  world where its observation gives a point on it (:func:`obstacle_point`: a cylinder
  seen whole at its centre, from its range and half-width by eqs (4)-(5); a wall at its
  foot line's or its edge's range on the guided edge; the real end being rounded at that
  end), from the aircraft's position, heading, the bearing and the range. An obstacle
  that one of them covers (:func:`remembered`: the same track id; else the nearest
  remembered point ahead, within r_det, whose bearing lies inside the obstacle's extent
  widened by ``side_memory_gate_deg``) is taken on that side, whichever transition takes
  it (preemption, a new threat after an exit, the unseen target's successor), and never
  continues a followed wall on the other side (:func:`continuing_wall`). The same
  obstacle re-identified under a new id or kind is recognised by its place; another one
  in front of or behind it takes its side too, since passing that one the other way
  would cross the remembered one while it is near. Without a range an obstacle is
  recognised by its track id only, with one exception: an unranged wall that takes over
  from a target unseen (for less than ``target_lost_s``) takes the target's side, being as
  likely the same wall under a new id (fig 7 through the textured camera, at 27 s, took
  such a phantom on the other side by its vanishing point). A wall's point is placed only
  from an unclipped guided edge: the image border is no point of it.
* Kind: a target keeps the kind it was taken with until the avoidance ends; the law's
  wall terms (the virtual point's speed, epsilon_wall) follow the kind the tracker reports
  in each frame. Neither wrong law is safe on the wrong obstacle, but the mode change is the
  worse one: a cylinder turned into a wall mid-avoidance has its silhouette edge flagged a
  real end and rounded at the wall standoff from that edge, a circle that reaches into the
  cylinder (fig 4 through the textured camera passed 3.5 m from it so; kind latched: it
  orbits at R / cos(eta_d)). A wall first taken for a cylinder is passed by its edge with
  the cylinder's eta_d, the conservative reaction, and followed as a wall from its next
  avoidance. The side never changes with the kind.
* Continuity: a target out of view (the roll reversal of the sliding law can carry
  the guided edge past the border) is kept, with its side, for ``target_lost_s``; the
  tracker re-associates it by the bearing predicted from the heading change
  (companion.vision.tracker). Meanwhile the law steers on the edge bearing
  dead-reckoned the same way: a static point's bearing moves by -(psi - psi_seen)
  (parallax neglected), so the command reverses as the edge is brought back.
* Exit: when the direction to the waypoint and the desired course are both clear of
  the target's extent by ``avoid_exit_margin`` on the passing side (an edge clipped by
  the field of view never counts as clear) and the nose no longer threatens, or when
  the target has not been seen for ``target_lost_s``. The exit margin exceeds the entry
  margin: hysteresis; and the nose test keeps a target just left from re-entering at
  once (which chattered between the modes every step).

Wall ends and corners (issue 8 part 4). The wall law guides on the virtual obstacle, the
point where the wall leaves the detection range; a wall's real end nearer than that is a
fixed point, and holding a fixed point at |eta_d| < 90 deg spirals into it (rho_dot =
-V cos eta_d, eq (2)). So:

* Real end. When the followed wall's guided edge is flagged its real end
  (``ObstacleObservation.left_real_end``, with a range: the sensor's edge range, or the
  camera's foot line at the edge, or its edge range by motion parallax), the brain
  places that end in the world frame (from its own position, the heading, the bearing
  and the range; the camera's fixes are averaged with inverse-variance weights, an
  exact edge range replaces the estimate) and rounds it as a
  cylinder of radius R_e = r_det |sin eta_d_wall| cos(eta_d_cyl) centred on it, with the
  cylinder law on the tangent eta_end - side asin(R_e / rho), eqs (4)-(5): the steady
  orbit R_e / cos(eta_d_cyl) is the wall's own standoff r_det |sin eta_d_wall|, and the
  law keeps the aircraft outside R_e. Every real end with a range is widened by its
  circle in the extent the threat and exit tests see (:func:`widen_real_ends`), so an end
  met in waypoint mode threatens before its circle is reached; a wall newly threatening
  with one such end is passed round it (:func:`choose_side`). When the wall is
  seen again past the circle on the passing side (its guided edge the virtual obstacle,
  beyond the tangent: the end rounded to the far face, or a wall seen end-on running on
  behind it), the wall law resumes. Bearing and range to the end come from the placed
  point and the aircraft's position every step, so the end may leave the field of view
  while it is rounded (its centre is abeam in the orbit) and the target is kept: the mode
  manager sees the wall with its guided edge on that tangent (:func:`end_tangent`). The
  rounding ends with the avoidance (exit test on that tangent), and the path is rejoined.
* Concave corner, re-identification. While a wall is followed, another wall that runs past
  the followed edge on the passing side continues it (:func:`continuing_wall`) if it
  reaches that edge (within ``wall_corner_gap``: the faces of a corner meet there, or it is
  the same wall under a new track id) or lies wholly beyond it and threatens (the next face
  of a concave corner, which enters the detection range before the corner does). The brain
  follows it on the same side at once, ahead of the preemption and the vanishing-point
  side: a corner is followed into the next face, never crossed, and the side survives a
  new id. (Passing between the two would need a gap the bearings cannot show.) A wall the
  side memory puts on the other side is no continuation: it is an obstacle being passed
  the other way (the textured demo's near cylinder, re-seen as a wall, was attached so
  and flown into).

Guidance in the avoidance modes is companion.guidance: eq (17)/(22) (bearing only) or
(14)/(19) (range and bearing, geometric sensor only), then the autopilot's roll limit.
Tuning: :class:`companion.config.Navigation`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from companion import guidance as gd
from companion.config import MissionConfig, Navigation
from companion.messages import Measurement, ObstacleKind, ObstacleObservation, RollSetpoint, VehicleState


class Mode(enum.Enum):
    WAYPOINT = "waypoint"
    AVOID_CYLINDER = "avoid_cylinder"
    FOLLOW_WALL = "follow_wall"
    ORBIT = "orbit"
    """Terminal: orbit the last waypoint (avoidance stays armed)."""


AVOID_MODES = (Mode.AVOID_CYLINDER, Mode.FOLLOW_WALL)


@dataclass(frozen=True, slots=True)
class Target:
    """The obstacle being avoided and the side it is passed on (+1: it is on the right)."""

    track_id: int
    kind: ObstacleKind
    side: int
    last_seen_s: float


@dataclass(slots=True)
class WallEnd:
    """A followed wall's real end, placed in the world frame and rounded (module docstring)."""

    track_id: int
    north_m: float
    east_m: float
    weight: float
    """Sum of the inverse variances (1/m^2) of the foot fixes averaged so far; inf once an
    exact edge range (``left_range_m``/``right_range_m``) placed it."""


class EndTangent(NamedTuple):
    """The circle of radius R_e about a placed wall end, seen from the aircraft."""

    eta_end_rad: float
    """Bearing of the end from the nose, unwrapped to the passing side's half turn (side +1:
    in [-pi/2, 3 pi/2), so an end behind on the right stays right of every direction)."""
    half_width_rad: float
    """asin(R_e / rho), eq (4); pi/2 when the aircraft is inside the circle."""
    tangent_range_m: float
    """sqrt(rho^2 - R_e^2), eq (5); 0 inside the circle."""


class Transition(NamedTuple):
    """What :func:`transition` decided."""

    mode: Mode
    target: Target | None
    observation: ObstacleObservation | None
    """The target's observation in this frame; None when unseen (or no target)."""
    events: tuple[str, ...]


class Passed(NamedTuple):
    """An obstacle avoided recently and the side it was kept on, seen from the aircraft now
    (:class:`SideMemory`; module docstring, "Side memory")."""

    track_id: int
    side: int
    since_s: float
    """When it first became the target (since it is remembered): of two obstacles in the
    way, the one avoided first keeps priority (module docstring, "Priority")."""
    bearing_rad: float | None
    """Bearing from the nose of the point the brain placed on it (:func:`obstacle_point`),
    while that point is ahead (within a quarter turn of the nose) and within the detection
    range; None otherwise, or never placed: then it is recognised by its track id only."""
    range_m: float | None
    """Range of that point (None with ``bearing_rad``)."""


class WaypointPassed(NamedTuple):
    """A waypoint whose half-plane the aircraft crossed (:func:`sequence_waypoints`)."""

    waypoint_index: int
    closest_m: float
    """Closest approach to the waypoint on the way to it, m."""
    reached: bool
    """closest_m <= the acceptance radius; False: passed but missed."""


@dataclass(frozen=True, slots=True)
class BrainOutput:
    """One brain step: the setpoint plus what the caller logs and plots."""

    setpoint: RollSetpoint
    mode: Mode
    events: tuple[str, ...]
    """Human-readable transitions of this step (mode changes, waypoints, lost targets)."""
    mission_complete: bool
    """Every waypoint sequenced (reached, missed or unreachable: the events say which)."""
    waypoint_index: int
    """Index of the waypoint being flown to (== number of waypoints once complete)."""
    desired_course_rad: float
    target_id: int | None = None
    eta_hat_rad: float | None = None
    """Measured bearing of the guided edge, in an avoidance mode with the target in this
    frame; None otherwise."""
    eta_d_rad: float | None = None
    """Desired edge bearing (signed), in an avoidance mode; None otherwise."""


# --------------------------------------------------------------------------- pure helpers


def line_course_rad(
    north_m: float, east_m: float, start_ne: tuple[float, float], end_ne: tuple[float, float],
    path_gain_per_m: float, approach_angle_rad: float,
) -> float:
    """Beard & McLain straight-line law: chi_c = chi_q - chi_inf (2/pi) atan(k_path e_py)."""
    chi_q = math.atan2(end_ne[1] - start_ne[1], end_ne[0] - start_ne[0])
    e_py = -math.sin(chi_q) * (north_m - start_ne[0]) + math.cos(chi_q) * (east_m - start_ne[1])
    return gd.wrap_pi(chi_q - approach_angle_rad * (2.0 / math.pi) * math.atan(path_gain_per_m * e_py))


def orbit_course_rad(
    north_m: float, east_m: float, center_ne: tuple[float, float], radius_m: float, gain: float,
) -> float:
    """Clockwise orbit law: chi_c = gamma + pi/2 + atan(k_orbit (d - r) / r), k_orbit = ``gain``."""
    dn, de = north_m - center_ne[0], east_m - center_ne[1]
    gamma = math.atan2(de, dn)
    d = math.hypot(dn, de)
    return gd.wrap_pi(gamma + math.pi / 2.0 + math.atan(gain * (d - radius_m) / radius_m))


def course_roll_rad(airspeed_m_s: float, course_gain_per_s: float, course_error_rad: float) -> float:
    """Course loop: psi_dot = k_chi (chi_c - psi), i.e. tan(phi) = V k_chi (chi_c - psi) / g."""
    return math.atan(airspeed_m_s * course_gain_per_s * course_error_rad / gd.GRAVITY_M_S2)


def passed_half_plane(
    north_m: float, east_m: float, prev_ne: tuple[float, float], wp_ne: tuple[float, float],
    next_ne: tuple[float, float] | None,
) -> bool:
    """True once (p - w_i) . n_i >= 0, n_i the bisector of the legs into and out of w_i."""
    qn, qe = wp_ne[0] - prev_ne[0], wp_ne[1] - prev_ne[1]
    q = math.hypot(qn, qe) or 1.0
    nn, ne = qn / q, qe / q
    if next_ne is not None:
        rn, re = next_ne[0] - wp_ne[0], next_ne[1] - wp_ne[1]
        r = math.hypot(rn, re)
        if r > 0.0:
            nn, ne = nn + rn / r, ne + re / r
    return (north_m - wp_ne[0]) * nn + (east_m - wp_ne[1]) * ne >= 0.0


def sequence_waypoints(
    index: int, north_m: float, east_m: float, leg_start_ne: tuple[float, float],
    waypoints: list[tuple[float, float]], closest_m: float = math.inf,
    acceptance_radius_m: float = math.inf,
) -> tuple[int, tuple[WaypointPassed, ...]]:
    """Half-plane waypoint switching from waypoint ``index`` at this position.

    ``leg_start_ne`` is where the leg to waypoint 0 began; ``closest_m`` the closest
    approach to waypoint ``index`` before this position. Returns the new index and the
    waypoints passed now (several if the position is past more than one half-plane),
    each reached if the aircraft came within ``acceptance_radius_m`` of it (the default,
    inf: every waypoint passed is reached, as an autopilot's AUTO mission counts them).
    """
    passed = []
    while index < len(waypoints):
        prev = leg_start_ne if index == 0 else waypoints[index - 1]
        nxt = waypoints[index + 1] if index + 1 < len(waypoints) else None
        if not passed_half_plane(north_m, east_m, prev, waypoints[index], nxt):
            break
        d = min(closest_m, math.hypot(north_m - waypoints[index][0], east_m - waypoints[index][1]))
        passed.append(WaypointPassed(index, d, d <= acceptance_radius_m))
        index += 1
        closest_m = math.inf
    return index, tuple(passed)


def width_rad(ob: ObstacleObservation) -> float:
    return ob.right_bearing_rad - ob.left_bearing_rad


def threatens(ob: ObstacleObservation, directions_rad: tuple[float, ...], margin_rad: float) -> bool:
    """Does any of the relative directions lie inside the extent widened by the margin?"""
    lo, hi = ob.left_bearing_rad - margin_rad, ob.right_bearing_rad + margin_rad
    return any(lo <= d <= hi for d in directions_rad)


def nearest_range(ob: ObstacleObservation) -> tuple[float, float] | None:
    """(range, 1-sigma) of the obstacle's nearest point when the sensor measured it (the
    camera's tracked ``range_m``); None otherwise. The geometric sensor gives edge ranges,
    not the nearest point, so for it width stays the proxy (module docstring, "Priority")."""
    r, sigma = ob.range_m, ob.range_sigma_m
    if r is None or sigma is None or not (math.isfinite(r) and math.isfinite(sigma)) or r < 0.0:
        return None
    return r, sigma


def credibly_nearer(a: ObstacleObservation, b: ObstacleObservation, nav: Navigation) -> bool:
    """Are both ranged and ``a`` nearer than ``b`` beyond doubt: r_a + k sigma_a + margin <
    r_b - k sigma_b (k = ``preempt_range_sigma``, margin ``preempt_range_margin_m``)?"""
    ra, rb = nearest_range(a), nearest_range(b)
    if ra is None or rb is None:
        return False
    k = nav.preempt_range_sigma
    return ra[0] + k * ra[1] + nav.preempt_range_margin_m < rb[0] - k * rb[1]


def first_threat(threats: Sequence[ObstacleObservation], nav: Navigation) -> ObstacleObservation:
    """Of several new threats, the one taken: the widest, unless ranged threats are credibly
    nearer than it; then the nearest of those."""
    widest = max(threats, key=width_rad)
    nearer = [ob for ob in threats if credibly_nearer(ob, widest, nav)]
    return min(nearer, key=lambda ob: ob.range_m or 0.0) if nearer else widest


def takes_over(new: ObstacleObservation, current: ObstacleObservation, target: Target, passed: Sequence[Passed],
               current_threatens: bool, nav: Navigation) -> bool:
    """Does a new threat take over from the visible target (module docstring, "Priority")?
    Both ranged: if credibly nearer. A ranged threat never takes over from an unranged
    target; an unranged one, which may be near, from a ranged one by width. Neither ranged:
    by width, except between two obstacles of the side memory: then the one avoided first
    keeps priority (takes over again when back in the way; the other takes over from it only
    while it is out of the way)."""
    ranged_new, ranged_current = nearest_range(new) is not None, nearest_range(current) is not None
    if ranged_new:
        return ranged_current and credibly_nearer(new, current, nav)
    wider = width_rad(new) > nav.preempt_width_ratio * width_rad(current)
    if ranged_current:
        return wider
    mine = next((p for p in passed if p.track_id == target.track_id), None)
    memo = remembered(new, passed, nav.side_memory_gate_rad)
    if memo is None or mine is None or memo.track_id == mine.track_id:
        return wider
    if memo.since_s < mine.since_s:  # avoided before the target: back in the way
        return True
    return wider and not current_threatens


def remembered(ob: ObstacleObservation, passed: Sequence[Passed], gate_rad: float) -> Passed | None:
    """The recently avoided obstacle that decides ``ob``'s side (module docstring, "Side
    memory"): the one with its track id, else the nearest whose placed point lies inside
    its extent widened by ``gate_rad`` (the same obstacle re-identified, or one in front of
    or behind it: passing ``ob`` on the other side would cross it). None: no constraint."""
    best = None
    for p in passed:
        if p.track_id == ob.track_id:
            return p
        if p.bearing_rad is None or p.range_m is None:
            continue
        if ob.left_bearing_rad - gate_rad <= p.bearing_rad <= ob.right_bearing_rad + gate_rad and (
                best is None or best.range_m is None or p.range_m < best.range_m):
            best = p
    return best


def obstacle_point(ob: ObstacleObservation, side: int) -> tuple[float, float] | None:
    """(bearing, range) of a point on the obstacle, for the side memory: a cylinder seen
    whole, its centre (eqs (4)-(5): rho = t / cos(h) from the tangent range t, or
    rho = r_n / (1 - sin h) from the nearest point's, h its half-width); a cylinder with
    one edge clipped, its guided tangent point if that edge has a range; a wall, the point
    of its foot line at the guided edge, else that edge's own range. None without a range
    or with the guided edge clipped (the image border is no point of the obstacle)."""
    edge = guided_edge_rad(ob, side)
    edge_clipped = ob.left_clipped if side > 0 else ob.right_clipped
    edge_range = ob.left_range_m if side > 0 else ob.right_range_m
    point: tuple[float, float | None] | None = None
    if ob.kind is ObstacleKind.CYLINDER:
        half = 0.5 * width_rad(ob)
        if not (ob.left_clipped or ob.right_clipped) and 0.0 < half < 0.5 * math.pi:
            mid = 0.5 * (ob.left_bearing_rad + ob.right_bearing_rad)
            tangent = [r for r in (ob.left_range_m, ob.right_range_m) if r is not None]
            near = nearest_range(ob)
            if tangent:
                point = (mid, sum(tangent) / len(tangent) / math.cos(half))
            elif near is not None:
                point = (mid, near[0] / (1.0 - math.sin(half)))
        elif not edge_clipped:
            point = (edge, edge_range)
    elif not edge_clipped:
        # A clipped edge is the image border, not a point of the wall: the foot line there
        # moves with the view (and a line misread by a few degrees put the point outside the
        # wall's extent when it was re-identified, fig 7 through the textured camera).
        foot_range = ob.foot.range_at(edge) if ob.foot is not None else None
        point = (edge, foot_range if foot_range is not None else edge_range)
    if point is None or point[1] is None or not (math.isfinite(point[0]) and math.isfinite(point[1])):
        return None
    return (point[0], point[1]) if point[1] > 0.0 else None


def choose_side(ob: ObstacleObservation, end_radius_m: float = 0.0) -> int:
    """+1: pass with the obstacle on the right (guide its left edge), -1: the mirror.

    A wall with one ranged real end (:func:`real_end_fix`) is passed round that end: the
    detour round a known end is bounded, the wall beyond its other edge may go on (and seen
    end-on, the vanishing-point test below is a coin toss). A wall with both ends ranged
    is passed like a cylinder, its extent widened by the ends' circles of ``end_radius_m``
    (:func:`widen_real_ends`)."""
    if ob.kind is ObstacleKind.WALL:
        left_end, right_end = real_end_fix(ob, 1) is not None, real_end_fix(ob, -1) is not None
        if left_end != right_end:
            return 1 if left_end else -1
        if left_end:
            ob = widen_real_ends(ob, end_radius_m)
        elif ob.wall_relative_heading_rad is not None:
            vanishing = -ob.wall_relative_heading_rad
            mid = 0.5 * (ob.left_bearing_rad + ob.right_bearing_rad)
            return -1 if mid < vanishing else 1
    return 1 if abs(ob.left_bearing_rad) <= abs(ob.right_bearing_rad) else -1


def clear_of(ob: ObstacleObservation, side: int, directions_rad: tuple[float, ...], margin_rad: float) -> bool:
    """Are all directions clear of the extent, by the margin, on the passing side?"""
    if side > 0:
        return not ob.left_clipped and all(d < ob.left_bearing_rad - margin_rad for d in directions_rad)
    return not ob.right_clipped and all(d > ob.right_bearing_rad + margin_rad for d in directions_rad)


def guided_edge_rad(ob: ObstacleObservation, side: int) -> float:
    """The edge the law steers on: the left one when the obstacle is passed on the right."""
    return ob.left_bearing_rad if side > 0 else ob.right_bearing_rad


def real_end_fix(ob: ObstacleObservation, side: int) -> tuple[float, float | None] | None:
    """(range, 1-sigma or None if exact) of the guided edge when it is the wall's real end:
    the sensor's exact edge range, else the camera's foot line at the edge's bearing (its
    sigma grows as range^2, as the pipeline's cut assumes), else the camera's edge range
    (motion parallax, with its 1-sigma). None when the edge is not a real end or has no
    usable range."""
    flagged = ob.left_real_end if side > 0 else ob.right_real_end
    if ob.kind is not ObstacleKind.WALL or not flagged:
        return None
    rng = ob.left_range_m if side > 0 else ob.right_range_m
    sigma = ob.left_range_sigma_m if side > 0 else ob.right_range_sigma_m
    if rng is not None and sigma is None:
        return (rng, None) if math.isfinite(rng) and rng > 0.0 else None
    foot = ob.foot
    r = None if foot is None else foot.range_at(guided_edge_rad(ob, side))
    if foot is not None and r is not None and math.isfinite(r) and r > 0.0 and foot.range_m > 0.0:
        return r, foot.range_sigma_m * (r / foot.range_m) ** 2
    if rng is not None and sigma is not None and math.isfinite(rng) and rng > 0.0 and math.isfinite(sigma):
        return rng, sigma
    return None


def widen_real_ends(ob: ObstacleObservation, radius_m: float) -> ObstacleObservation:
    """The observation with each real end that has a range (:func:`real_end_fix`) widened
    outward by its circle of ``radius_m``, asin(R / rho) (a quarter turn within it): the
    extent the threat, side and exit tests see, since such an end is rounded at that circle."""
    if ob.kind is not ObstacleKind.WALL or not (ob.left_real_end or ob.right_real_end):
        return ob
    left, right = ob.left_bearing_rad, ob.right_bearing_rad
    for side in (1, -1):
        fix = real_end_fix(ob, side)
        if fix is None:
            continue
        half = math.asin(radius_m / fix[0]) if fix[0] > radius_m else 0.5 * math.pi
        if side > 0:
            left -= half
        else:
            right += half
    if (left, right) == (ob.left_bearing_rad, ob.right_bearing_rad):
        return ob
    return dataclasses.replace(ob, left_bearing_rad=left, right_bearing_rad=right)


def end_tangent(
    north_m: float, east_m: float, heading_rad: float, end_ne: tuple[float, float], radius_m: float, side: int,
) -> EndTangent:
    """Bearing, half-width and tangent range of the circle of ``radius_m`` about a wall end
    (eqs (4)-(5)), the end's bearing unwrapped to the passing side (:class:`EndTangent`)."""
    dn, de = end_ne[0] - north_m, end_ne[1] - east_m
    eta = gd.wrap_pi(math.atan2(de, dn) - heading_rad)
    if side > 0 and eta < -0.5 * math.pi:
        eta += 2.0 * math.pi
    elif side < 0 and eta > 0.5 * math.pi:
        eta -= 2.0 * math.pi
    rho = math.hypot(dn, de)
    if rho <= radius_m:
        return EndTangent(eta, 0.5 * math.pi, 0.0)
    return EndTangent(eta, math.asin(radius_m / rho), math.sqrt(rho * rho - radius_m * radius_m))


def continuing_wall(
    obstacles: tuple[ObstacleObservation, ...], target: Target, followed_edge_rad: float, gap_rad: float,
    threat_directions: tuple[float, ...], margin_rad: float, passed: Sequence[Passed] = (),
    memory_gate_rad: float = 0.0,
) -> ObstacleObservation | None:
    """Another wall that continues the followed one on the passing side (module docstring):
    it runs past the followed edge on that side (within ``gap_rad``) and either reaches the
    edge (the faces of a corner meet there; the same wall under a new id covers it) or lies
    wholly beyond it and threatens (the next face of a concave corner, seen ahead before
    the corner itself is in range). Of several, the one reaching farthest on that side.
    None when the followed edge is behind the beam (a rounded end left behind): what lies
    ahead does not continue it. A wall that a recently avoided obstacle (``passed``, by
    track id or placed point: :func:`remembered`) puts on the other side never continues
    it: that is an obstacle being passed the other way, not the followed wall's next face."""
    if abs(followed_edge_rad) > 0.5 * math.pi:
        return None
    best = None
    for ob in obstacles:
        if ob.kind is not ObstacleKind.WALL or ob.track_id == target.track_id:
            continue
        memo = remembered(ob, passed, memory_gate_rad)
        if memo is not None and memo.side != target.side:
            continue
        # Bearings mirrored so that the passing side is always "less than the edge".
        near, far = (ob.left_bearing_rad, ob.right_bearing_rad) if target.side > 0 else (
            -ob.right_bearing_rad, -ob.left_bearing_rad)
        edge = target.side * followed_edge_rad
        if near >= edge + gap_rad:
            continue  # nothing of it on the passing side
        if far < edge - gap_rad and not threatens(ob, threat_directions, margin_rad):
            continue  # wholly on the passing side, apart from the wall, and out of the way
        if best is None or near < best[0]:
            best = (near, ob)
    return best[1] if best is not None else None


# --------------------------------------------------------------------------- the brain


class Route:
    """The waypoints flown, the one next and the leg to it (module docstring, "Waypoint
    sequencing"): the closest approach to the next one so far, sequencing in WAYPOINT mode,
    and the commanded course of the leg or of the terminal orbit about the last one."""

    def __init__(self, config: MissionConfig, waypoints_ne_m: Sequence[tuple[float, float]]):
        self._config = config
        self.waypoints = [(float(n), float(e)) for n, e in waypoints_ne_m]
        self.index = 0
        self.leg_start: tuple[float, float] | None = None
        """Where the first leg starts: where the aircraft was at the first step."""
        self._closest_m = math.inf
        """Closest approach to the next waypoint so far."""

    @property
    def complete(self) -> bool:
        return self.index >= len(self.waypoints)

    @property
    def next_waypoint(self) -> tuple[float, float] | None:
        return None if self.complete else self.waypoints[self.index]

    def replace(self, waypoints_ne_m: Sequence[tuple[float, float]], index: int) -> None:
        """Fly these waypoints from now on, to waypoint ``index`` next, the first leg from here."""
        self.waypoints = [(float(n), float(e)) for n, e in waypoints_ne_m]
        self.leg_start = None
        self.go_to(index)

    def go_to(self, index: int) -> None:
        """Waypoint ``index`` next (clamped; ``len(waypoints)``: the mission is over)."""
        self.index = max(0, min(index, len(self.waypoints)))
        self._closest_m = math.inf

    def sequence(self, state: VehicleState, sequencing: bool, events: list[str]) -> None:
        """Track the closest approach to the next waypoint; when ``sequencing`` (WAYPOINT
        mode), pass the waypoints whose half-planes were crossed, saying reached or missed."""
        if self.leg_start is None:
            self.leg_start = (state.north_m, state.east_m)
        if self.complete:
            return
        wn, we = self.waypoints[self.index]
        self._closest_m = min(self._closest_m, math.hypot(state.north_m - wn, state.east_m - we))
        if not sequencing:
            return
        radius = self._config.mission.waypoint_radius_m
        self.index, passed = sequence_waypoints(
            self.index, state.north_m, state.east_m, self.leg_start, self.waypoints, self._closest_m, radius,
        )
        for p in passed:
            self._closest_m = math.inf
            if p.reached:
                events.append(f"waypoint {p.waypoint_index} reached")
            else:
                events.append(f"waypoint {p.waypoint_index} missed: passed {p.closest_m:.1f} m from it "
                              f"(acceptance radius {radius:g} m); not reached")
        if passed and self.complete:
            events.append(f"mission complete: last waypoint {'reached' if passed[-1].reached else 'missed'}")

    def desired_course(self, state: VehicleState) -> tuple[float, float]:
        """Commanded course and feed-forward roll of the active path (leg or orbit), after
        :meth:`sequence` has been called once."""
        nav = self._config.navigation
        if self.complete:
            chi = orbit_course_rad(state.north_m, state.east_m, self.waypoints[-1], nav.orbit_radius_m,
                                   nav.orbit_gain)
            return chi, gd.turn_roll_rad(state.airspeed_m_s, nav.orbit_radius_m)
        i = self.index
        assert self.leg_start is not None, "sequence() starts the first leg"
        start = self.leg_start if i == 0 else self.waypoints[i - 1]
        return line_course_rad(state.north_m, state.east_m, start, self.waypoints[i], nav.path_gain_per_m,
                               nav.approach_angle_rad), 0.0


AvoidLaw = Callable[[VehicleState, ObstacleObservation, int, float, float], float]
"""The brain's roll command for a target's guided edge: (state, observation, side, eta_d,
heading turned since it was seen) -> roll, rad."""


class EndRounder:
    """A followed wall's real end: placed in the world frame from its fixes (foot fixes
    averaged with inverse-variance weights, an exact edge range replacing them), then
    rounded as a cylinder of radius R_e = r_det |sin eta_d_wall| cos(eta_d_cyl) (module
    docstring, "Wall ends and corners"). ``end`` is None while no end is being rounded."""

    def __init__(self, config: MissionConfig):
        self._config = config
        g = config.guidance
        self.radius_m = gd.wall_standoff_m(config.sensor.detection_range_m, g.eta_d_wall_rad) * math.cos(
            g.eta_d_cylinder_rad)
        """R_e: the cylinder law's steady orbit R_e / cos(eta_d_cyl) is the wall standoff."""
        self.end: WallEnd | None = None

    def place(self, state: VehicleState, ob: ObstacleObservation, side: int, events: list[str]) -> None:
        """Place (or refine) the wall's real end in the world when its guided edge is one."""
        fix = real_end_fix(ob, side)
        if fix is None:
            return
        rng, sigma = fix
        lam = state.heading_rad + guided_edge_rad(ob, side)
        n, e = state.north_m + rng * math.cos(lam), state.east_m + rng * math.sin(lam)
        end = self.end
        if end is None:
            weight = math.inf if sigma is None else 1.0 / max(sigma * sigma, 1e-12)
            self.end = WallEnd(ob.track_id, n, e, weight)
            standoff = self.radius_m / math.cos(self._config.guidance.eta_d_cylinder_rad)
            events.append(
                f"obstacle {ob.track_id}: its guided edge is the wall's real end, {rng:.1f} m away: rounding it as a "
                f"point obstacle at the wall standoff {standoff:.1f} m"
            )
        elif sigma is None:
            end.north_m, end.east_m, end.weight = n, e, math.inf
        elif math.isfinite(end.weight):
            w = 1.0 / max(sigma * sigma, 1e-12)
            total = end.weight + w
            end.north_m += (n - end.north_m) * w / total
            end.east_m += (e - end.east_m) * w / total
            end.weight = total

    def wall_beyond(self, state: VehicleState, ob: ObstacleObservation, side: int) -> bool:
        """Is the wall seen past the rounded end's circle on the passing side? Its guided edge
        is then the virtual obstacle (not an end, not the image border) beyond the circle's
        tangent: the end has been rounded to the wall's far face (or the wall, seen end-on,
        runs on behind it), and orbiting on would cross the wall, so the wall law resumes."""
        assert self.end is not None
        if ob.left_real_end if side > 0 else ob.right_real_end:
            return False
        if ob.left_clipped if side > 0 else ob.right_clipped:
            return False
        tan = end_tangent(state.north_m, state.east_m, state.heading_rad, (self.end.north_m, self.end.east_m),
                          self.radius_m, side)
        return side * (guided_edge_rad(ob, side) - (tan.eta_end_rad - side * tan.half_width_rad)) < 0.0

    def observation(self, state: VehicleState, side: int, seen: ObstacleObservation | None) -> ObstacleObservation:
        """The wall target while its end is rounded: its guided edge on the tangent to the
        circle R_e about the end, the far edge the wall's (if seen) or the circle's."""
        end = self.end
        assert end is not None
        tan = end_tangent(state.north_m, state.east_m, state.heading_rad, (end.north_m, end.east_m),
                          self.radius_m, side)
        edge = tan.eta_end_rad - side * tan.half_width_rad
        far = tan.eta_end_rad + side * tan.half_width_rad
        far_clipped = False
        if seen is not None:
            seen_far = seen.right_bearing_rad if side > 0 else seen.left_bearing_rad
            if (seen_far - far) * side > 0.0:
                far, far_clipped = seen_far, seen.right_clipped if side > 0 else seen.left_clipped
        left, right = (edge, far) if side > 0 else (far, edge)
        return ObstacleObservation(
            end.track_id, ObstacleKind.WALL, min(left, right), max(left, right),
            left_clipped=side < 0 and far_clipped, right_clipped=side > 0 and far_clipped,
            wall_relative_heading_rad=seen.wall_relative_heading_rad if seen is not None else None,
        )

    def round(self, state: VehicleState, side: int, eta_d: float, law: AvoidLaw) -> tuple[float, float]:
        """(roll, guided edge bearing) rounding the placed end as a cylinder of radius R_e,
        ``law`` the brain's roll command for an edge (:meth:`Brain._avoid`)."""
        end = self.end
        assert end is not None
        tan = end_tangent(state.north_m, state.east_m, state.heading_rad, (end.north_m, end.east_m),
                          self.radius_m, side)
        edge = tan.eta_end_rad - side * tan.half_width_rad
        if tan.tangent_range_m <= 0.0:  # inside the circle: turn away as hard as allowed
            return -side * self._config.autopilot.roll_limit_rad, edge
        cyl = ObstacleObservation(
            end.track_id, ObstacleKind.CYLINDER, edge if side > 0 else tan.eta_end_rad - tan.half_width_rad,
            tan.eta_end_rad + tan.half_width_rad if side > 0 else edge,
            left_range_m=tan.tangent_range_m, right_range_m=tan.tangent_range_m,
        )
        roll = law(state, cyl, side, eta_d, 0.0)
        if side * edge > 0.0:
            # The tangent lies on the passing side of the nose: the straight line misses the
            # circle, and at zero roll eq (6) moves the edge toward eta_d on its own
            # (eta_hat_dot = V sin(eta_hat) / rho_hat, of the sign of side), so W = s^2 / 2
            # decreases without turning away from the end. Only turns toward it are kept:
            # the end met along the wall is rounded from the wall standoff without a swing.
            roll = side * max(side * roll, 0.0)
        return roll, edge


@dataclass(slots=True)
class _Avoided:
    """One obstacle of the side memory: its side, when it was last the target, and the
    point placed on it in the world frame (None until it had a range)."""

    side: int
    first_target_s: float
    last_target_s: float
    north_m: float | None = None
    east_m: float | None = None


class SideMemory:
    """The obstacles avoided recently and the side each was kept on (module docstring,
    "Side memory"): noted every step one is the target, placed in the world when its
    observation gives a point on it (:func:`obstacle_point`, or the wall end being rounded),
    forgotten ``navigation.side_memory_s`` after it was last the target."""

    def __init__(self, config: MissionConfig):
        self._hold_s = config.navigation.side_memory_s
        self._r_det_m = config.sensor.detection_range_m
        self._avoided: dict[int, _Avoided] = {}

    def note(self, state: VehicleState, target: Target, ob: ObstacleObservation | None,
             end: WallEnd | None) -> None:
        """The target this step, with its observation in this frame (None: unseen) and the
        real end being rounded (its placed point stands for the obstacle)."""
        entry = self._avoided.setdefault(target.track_id, _Avoided(target.side, state.time_s, state.time_s))
        entry.side, entry.last_target_s = target.side, state.time_s
        north = east = None
        if end is not None:
            north, east = end.north_m, end.east_m
        elif ob is not None and (point := obstacle_point(ob, target.side)) is not None:
            lam = state.heading_rad + point[0]
            north, east = state.north_m + point[1] * math.cos(lam), state.east_m + point[1] * math.sin(lam)
        if north is not None and east is not None and math.isfinite(north) and math.isfinite(east):
            entry.north_m, entry.east_m = north, east

    def seen_from(self, state: VehicleState) -> tuple[Passed, ...]:
        """The obstacles remembered now, their placed points seen from the aircraft (a point
        behind the beam or beyond the detection range gives no bearing)."""
        t = state.time_s
        for track_id in [k for k, a in self._avoided.items() if not t - a.last_target_s <= self._hold_s]:
            del self._avoided[track_id]
        out = []
        for track_id, a in self._avoided.items():
            bearing = rng = None
            if a.north_m is not None and a.east_m is not None:
                dn, de = a.north_m - state.north_m, a.east_m - state.east_m
                eta, rho = gd.wrap_pi(math.atan2(de, dn) - state.heading_rad), math.hypot(dn, de)
                if abs(eta) <= 0.5 * math.pi and rho <= self._r_det_m:
                    bearing, rng = eta, rho
            out.append(Passed(track_id, a.side, a.first_target_s, bearing, rng))
        return tuple(out)


class Brain:
    """Mode manager + guidance: measurements and vehicle state in, roll setpoint out.

    One synchronous object, driven by the in-process simulator and by the asyncio app
    alike. Call :meth:`step` at the control rate with the frame that arrived since the
    last step, or None when none did. While the target is not in the newest frame the
    law steers on its edge bearing dead-reckoned from the heading (module docstring).

    Its size (about 200 lines, over the house's 150): :meth:`step` is the mode manager's
    one sequence (route, end rounding, transition, law), each stage already a part
    (:class:`Route`, :class:`EndRounder`, :class:`SideMemory`, :func:`transition`); what
    is left is the state they share and the order they run in.
    """

    def __init__(self, config: MissionConfig, waypoints_ne_m: Sequence[tuple[float, float]] | None = None):
        self.config = config
        self.route = Route(config, config.mission.waypoints_ne_m if waypoints_ne_m is None else waypoints_ne_m)
        """The file's waypoints, or those given (the autopilot's mission: :meth:`set_mission`)."""
        self.mode = Mode.WAYPOINT
        self.target: Target | None = None
        self._last_roll = 0.0
        self._seen: tuple[ObstacleObservation, float] | None = None
        """The target's newest observation and the heading then (for dead reckoning)."""
        self._wp_hidden = False
        """Was the waypoint's direction inside the target's extent in its newest observation?"""
        self._hidden_turn_rad = 0.0
        """Heading turned while the waypoint's direction stayed inside the target's extent."""
        self._prev_heading_rad: float | None = None
        self._unreachable_said = False
        """The last waypoint was reported unreachable (said once; the obstacle is orbited)."""
        self._ends = EndRounder(config)
        """The wall target's real end being rounded, once its guided edge was seen to be one."""
        self._memory = SideMemory(config)
        """The obstacles avoided recently and their sides."""

    @property
    def mission_complete(self) -> bool:
        return self.route.complete

    @property
    def waypoint_index(self) -> int:
        return self.route.index

    @waypoint_index.setter
    def waypoint_index(self, index: int) -> None:
        self.route.index = index

    @property
    def waypoints_ne_m(self) -> tuple[tuple[float, float], ...]:
        return tuple(self.route.waypoints)

    def set_mission(self, waypoints_ne_m: Sequence[tuple[float, float]], index: int = 0) -> None:
        """Fly these waypoints from now on (the autopilot's mission, downloaded again after a
        change), to waypoint ``index`` next."""
        self.route.replace(waypoints_ne_m, index)
        self._unreachable_said = False
        self._hidden_turn_rad = 0.0

    def set_waypoint(self, index: int) -> None:
        """Fly to waypoint ``index`` next (the autopilot's current item moved: it sequenced
        one, or a ground station set another), the leg from the one before it (from here
        for the first). ``len(waypoints)`` and beyond: the mission is over."""
        self.route.go_to(index)
        self._unreachable_said = False
        self._hidden_turn_rad = 0.0

    def step(self, state: VehicleState, measurement: Measurement | None) -> BrainOutput:
        nav = self.config.navigation
        events: list[str] = []
        self.route.sequence(state, self.mode is Mode.WAYPOINT, events)
        chi_c, roll_ff = self.route.desired_course(state)
        course_rel = gd.wrap_pi(chi_c - state.heading_rad)
        wp_rel = None
        if (wp := self.route.next_waypoint) is not None:
            wp_rel = gd.wrap_pi(math.atan2(wp[1] - state.east_m, wp[0] - state.north_m) - state.heading_rad)

        raw = measurement.obstacles if measurement is not None else ()
        obstacles = raw
        old_target = self.target
        raw_ob = None  # the target's own observation in this frame, as the sensor gave it
        followed = None  # the wall target's guided edge now (corner / re-identification test)
        if old_target is not None:
            raw_ob = next((ob for ob in raw if ob.track_id == old_target.track_id), None)
            ends = self._ends
            if ends.end is not None and raw_ob is not None and ends.wall_beyond(state, raw_ob, old_target.side):
                events.append(f"obstacle {old_target.track_id}: the wall runs on past its end's circle on the "
                              "passing side: following it again (wall law)")
                self._ends.end = None
            if self._ends.end is not None:  # its end is rounded: the mode manager sees the tangent
                rounded = self._ends.observation(state, old_target.side, raw_ob)
                obstacles = (*(ob for ob in obstacles if ob.track_id != old_target.track_id), rounded)
                followed = guided_edge_rad(rounded, old_target.side)
            elif old_target.kind is ObstacleKind.WALL:
                if raw_ob is not None:
                    followed = guided_edge_rad(raw_ob, old_target.side)
                elif self._seen is not None:
                    followed = guided_edge_rad(self._seen[0], old_target.side) - gd.wrap_pi(
                        state.heading_rad - self._seen[1])
        self.mode, self.target, target_ob, mode_events = transition(
            self.mode, self.target, obstacles, state.time_s, (0.0, course_rel),
            (course_rel,) if wp_rel is None else (course_rel, wp_rel), self.mission_complete, nav, followed,
            self._ends.radius_m, self._memory.seen_from(state), raw_ob, self._ends.end is not None,
        )
        events.extend(mode_events)
        if self.target is None or old_target is None or self.target.track_id != old_target.track_id:
            self._seen, self._wp_hidden, self._hidden_turn_rad = None, False, 0.0
            self._ends.end = None
            raw_ob = None if self.target is None else next(
                (ob for ob in raw if ob.track_id == self.target.track_id), None)

        eta_hat = eta_d = None
        roll = math.nan
        if self.mode in AVOID_MODES:
            assert self.target is not None, "transition() gives every avoidance mode a target"
            g = self.config.guidance
            side = self.target.side
            eta_d = side * (g.eta_d_wall_rad if self.target.kind is ObstacleKind.WALL else g.eta_d_cylinder_rad)
            if raw_ob is not None:
                self._ends.place(state, raw_ob, side, events)
            self._memory.note(state, self.target, raw_ob, self._ends.end)
            if self._ends.end is not None:
                eta_d = side * g.eta_d_cylinder_rad
                roll, eta_hat = self._ends.round(state, side, eta_d, self._avoid)
                if wp_rel is not None and target_ob is not None:
                    self._wp_hidden = not clear_of(target_ob, side, (wp_rel,), nav.avoid_exit_margin_rad)
            elif raw_ob is not None and target_ob is not None:
                eta_hat = guided_edge_rad(raw_ob, side)
                roll = self._avoid(state, raw_ob, side, eta_d, 0.0)
                if math.isfinite(roll):
                    self._seen = (raw_ob, state.heading_rad)
                if wp_rel is not None:
                    self._wp_hidden = not clear_of(target_ob, side, (wp_rel,), nav.avoid_exit_margin_rad)
            elif self._seen is not None:  # out of view: dead-reckon the edge with the heading change
                ob, heading_seen = self._seen
                roll = self._avoid(state, ob, side, eta_d, gd.wrap_pi(state.heading_rad - heading_seen))
            else:
                roll = self._last_roll
            self._check_unreachable(state, events)
        else:
            roll = course_roll_rad(state.airspeed_m_s, nav.course_gain_per_s, course_rel) + roll_ff
        self._prev_heading_rad = state.heading_rad
        roll = gd.limit_roll(roll, self.config.autopilot.roll_limit_rad)
        if not math.isfinite(roll):
            events.append("guidance gave no finite command; holding the last roll")
            roll = self._last_roll
        self._last_roll = roll
        return BrainOutput(
            setpoint=RollSetpoint(state.time_s, roll),
            mode=self.mode,
            events=tuple(events),
            mission_complete=self.mission_complete,
            waypoint_index=self.waypoint_index,
            desired_course_rad=chi_c,
            target_id=self.target.track_id if self.target else None,
            eta_hat_rad=eta_hat,
            eta_d_rad=eta_d,
        )

    # -- internals -------------------------------------------------------------------

    def _check_unreachable(self, state: VehicleState, events: list[str]) -> None:
        """A waypoint whose direction stays inside the target's extent through a full
        turn about it is inside (or hugging) the obstacle: unreachable, go on."""
        prev = self._prev_heading_rad
        if not self._wp_hidden or self.mission_complete or self.target is None:
            self._hidden_turn_rad = 0.0
            return
        if prev is not None and math.isfinite(prev) and math.isfinite(state.heading_rad):
            self._hidden_turn_rad += gd.wrap_pi(state.heading_rad - prev)
        if abs(self._hidden_turn_rad) < 2.0 * math.pi:
            return
        i = self.route.index
        last = i == len(self.route.waypoints) - 1
        if last and self._unreachable_said:
            return
        events.append(
            f"waypoint {i} unreachable: its direction stayed inside obstacle {self.target.track_id}'s extent "
            "through a full turn about it (inside or against the obstacle); not reached, "
            + ("orbiting the obstacle instead of the last waypoint" if last else "going on to the next")
        )
        if last:  # the avoidance orbit about the obstacle stands in for the terminal orbit
            self._unreachable_said = True
            return
        self.route.go_to(i + 1)
        self._wp_hidden, self._hidden_turn_rad = False, 0.0

    def _avoid(self, state: VehicleState, ob: ObstacleObservation, side: int, eta_d: float, turn_rad: float) -> float:
        """The paper's roll command for the target's guided edge, the bearings of ``ob``
        shifted by a heading change ``turn_rad`` since it was seen (0: seen now)."""
        g = self.config.guidance
        eta_hat = (ob.left_bearing_rad if side > 0 else ob.right_bearing_rad) - turn_rad
        rho_hat = ob.left_range_m if side > 0 else ob.right_range_m
        v = state.airspeed_m_s
        rel, v_w, eps = 0.0, 0.0, g.epsilon_cylinder_rad
        if ob.kind is ObstacleKind.WALL:
            rel = (ob.wall_relative_heading_rad or 0.0) + turn_rad
            v_w, eps = gd.wall_point_speed_m_s(v, rel), g.epsilon_wall_rad
        if g.law == "lyapunov" and rho_hat is not None:
            return gd.roll_lyapunov(eta_hat, eta_d, rho_hat, v, g.k_per_s, v_w, rel)
        return gd.roll_sliding(eta_hat, eta_d, v, g.rho_hat_min_m, g.beta0_rad_s, eps, v_w, rel)


def transition(
    mode: Mode,
    target: Target | None,
    obstacles: tuple[ObstacleObservation, ...],
    time_s: float,
    threat_directions: tuple[float, ...],
    clear_directions: tuple[float, ...],
    mission_complete: bool,
    nav: Navigation,
    followed_edge_rad: float | None = None,
    end_radius_m: float = 0.0,
    passed: Sequence[Passed] = (),
    target_seen: ObstacleObservation | None = None,
    rounding: bool = False,
) -> Transition:
    """The mode manager's one transition function (module docstring): the new mode, the
    new target, the target's observation in this frame (each ranged real end widened by
    its circle) and what happened.

    ``followed_edge_rad``: a wall target's guided edge bearing now (seen, dead-reckoned or
    the rounded end's tangent), for the corner test (:func:`continuing_wall`); None skips it.
    ``end_radius_m``: R_e, the circle a wall's real end is rounded at (0: ends not widened):
    the threat, exit and width tests see each ranged real end with it (:func:`widen_real_ends`),
    and the side of an end-on wall is chosen with it (:func:`choose_side`).
    ``passed``: the obstacles avoided recently, with their sides, seen from here (the side
    memory, :class:`SideMemory`): an obstacle one of them covers is taken on its side only.
    ``rounding``: ``obstacles`` holds the rounded end's tangent in place of the target
    (:meth:`EndRounder.observation`), and ``target_seen`` is the target's own observation
    in this frame (None: the wall is out of view, and for preemption the target is unseen).
    Preemption compares observations as seen, not widened by end circles: the circles are
    where the brain flies, not how near an obstacle is.
    """
    raw = obstacles
    if end_radius_m > 0.0:
        obstacles = tuple(widen_real_ends(ob, end_radius_m) for ob in raw)
    events: list[str] = []
    path_mode = Mode.ORBIT if mission_complete else Mode.WAYPOINT
    current = None
    if target is not None and target.kind is ObstacleKind.WALL and followed_edge_rad is not None:
        # Before the exit and lost tests: a corner's next face blocks the way the followed
        # face may already leave clear, and a new id may stand for the wall just lost.
        nxt = continuing_wall(obstacles, target, followed_edge_rad, nav.wall_corner_gap_rad, threat_directions,
                              nav.avoid_enter_margin_rad, passed, nav.side_memory_gate_rad)
        if nxt is not None:
            events.append(
                f"obstacle {target.track_id} -> obstacle {nxt.track_id}: a wall continuing past the followed edge "
                f"(a corner, or the same wall re-identified), keeping it on the "
                f"{'right' if target.side > 0 else 'left'}"
            )
            return Transition(Mode.FOLLOW_WALL, Target(nxt.track_id, ObstacleKind.WALL, target.side, time_s), nxt,
                              tuple(events))
    if target is not None:
        current = next((ob for ob in obstacles if ob.track_id == target.track_id), None)
        if current is not None:
            target = Target(target.track_id, target.kind, target.side, time_s)
            if (clear_of(current, target.side, clear_directions, nav.avoid_exit_margin_rad)
                    and not threatens(current, threat_directions, nav.avoid_enter_margin_rad)):
                events.append(f"{mode.name} -> {path_mode.name}: way clear of obstacle {target.track_id}")
                target, current = None, None
        elif time_s - target.last_seen_s > nav.target_lost_s:
            events.append(f"{mode.name} -> {path_mode.name}: obstacle {target.track_id} lost")
            target = None

    threats = [ob for ob in obstacles if threatens(ob, threat_directions, nav.avoid_enter_margin_rad)]
    if threats:
        mine = target_seen if rounding else current
        if target is not None and current is not None and mine is None:  # the end's wall out of view
            threats = [ob for ob in threats if ob.track_id != target.track_id]
        first: ObstacleObservation | None = first_threat(threats, nav) if threats else None
        if target is not None and current is not None and mine is not None:
            in_way = threatens(current, threat_directions, nav.avoid_enter_margin_rad)
            as_seen = {ob.track_id: ob for ob in raw}
            mine = mine if rounding else as_seen[target.track_id]
            contenders = [ob for ob in threats if ob.track_id != target.track_id
                          and takes_over(as_seen[ob.track_id], mine, target, passed, in_way, nav)]
            first = first_threat(contenders, nav) if contenders else None
        if first is not None:
            seen = next(ob for ob in raw if ob.track_id == first.track_id)
            memo = remembered(seen, passed, nav.side_memory_gate_rad)
            # The target just out of view, an unranged wall in the way is as likely the same wall
            # under a new id (nothing places it elsewhere): it takes the target's side.
            heir = target if (memo is None and current is None and seen.kind is ObstacleKind.WALL
                              and nearest_range(seen) is None) else None
            why = ""
            if memo is not None:
                side = memo.side
                why = " (the side it was passed on)" if memo.track_id == first.track_id else (
                    f" (the side obstacle {memo.track_id}, there, was passed on)")
            elif heir is not None:
                side = heir.side
                why = f" (the side of obstacle {heir.track_id}, unseen)"
            else:
                side = choose_side(seen, end_radius_m)
            new_mode = _mode_for(first.kind)
            unseen = " (unseen)" if target is not None and (current is None or mine is None) else ""
            events.append(
                f"{mode.name if target is None else 'obstacle ' + str(target.track_id) + unseen} -> "
                f"{new_mode.name}: obstacle {first.track_id} ({first.kind.value}) threatens, keeping it on the "
                f"{'right' if side > 0 else 'left'}{why}"
            )
            return Transition(new_mode, Target(first.track_id, first.kind, side, time_s), first, tuple(events))
    if target is None:
        return Transition(path_mode, None, None, tuple(events))
    return Transition(_mode_for(target.kind), target, current, tuple(events))


def _mode_for(kind: ObstacleKind) -> Mode:
    return Mode.FOLLOW_WALL if kind is ObstacleKind.WALL else Mode.AVOID_CYLINDER
