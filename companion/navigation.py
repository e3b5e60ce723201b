"""Navigation: waypoint following and the mode manager (the companion's "brain").

Path following (Beard & McLain, *Small Unmanned Aircraft*, ch. 10): along the straight
leg from w_{i-1} to w_i with course chi_q and cross-track error e (positive right of
the path), the commanded course is chi_c = chi_q - chi_inf (2/pi) atan(k_path e).
Waypoints switch when the aircraft crosses the half-plane through w_i whose normal
bisects the two legs. The terminal orbit about the last waypoint uses the same book's
orbit law chi_c = gamma + pi/2 + atan(k_orbit (d - r) / r) (clockwise). A course loop
turns chi_c into roll: psi_dot = k_chi (chi_c - psi), i.e. tan(phi) = V k_chi (chi_c -
psi) / g, plus the orbit's feed-forward roll.

The mode manager (:func:`transition`) chooses between WAYPOINT, AVOID_CYLINDER,
FOLLOW_WALL and the terminal ORBIT, from bearings alone:

* Threat (entry): an obstacle threatens when the nose or the desired course lies inside
  its angular extent widened by ``avoid_enter_margin``.
* Priority: the current target is kept until it exits; among new threats the one that
  looks widest is taken (angular width is the only proxy of nearness without range),
  and a threat that looks more than ``PREEMPT_WIDTH_RATIO`` times wider than the
  current target takes over.
* Side: a cylinder is passed on the side of its edge nearer the nose (DESIGN.md): an
  obstacle to the right (side +1) is guided on its left edge with eta_d > 0. A wall is
  followed in its direction nearer the heading (psi_w with |psi - psi_w| <= 90 deg);
  it lies on the left when its visible chord is left of that direction's vanishing
  bearing -(psi - psi_w) (side -1: guided on the chord's right end, eta_d < 0).
* Exit: when the direction to the waypoint and the desired course are both clear of
  the target's extent by ``avoid_exit_margin`` on the passing side (an edge clipped by
  the field of view never counts as clear), or when the target has not been seen for
  ``TARGET_LOST_S``. The exit margin exceeds the entry margin: hysteresis.
* Waypoints are sequenced only in WAYPOINT mode, so an avoidance that sweeps across a
  waypoint's half-plane does not skip it.

Guidance in the avoidance modes is companion.guidance: eq (17)/(22) (bearing only) or
(14)/(19) (range and bearing, geometric sensor only), then the autopilot's roll limit.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from companion import guidance as gd
from companion.config import MissionConfig
from companion.messages import Measurement, ObstacleKind, ObstacleObservation, RollSetpoint, VehicleState

TARGET_LOST_S = 1.0
"""An avoidance target unseen this long is dropped (the last command is held meanwhile)."""
PREEMPT_WIDTH_RATIO = 1.5
"""A new threat must look this many times wider than the current target to take over."""
ORBIT_GAIN = 2.0
"""k_orbit of the terminal orbit law (dimensionless)."""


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


@dataclass(frozen=True, slots=True)
class BrainOutput:
    """One brain step: the setpoint plus what the caller logs and plots."""

    setpoint: RollSetpoint
    mode: Mode
    events: tuple[str, ...]
    """Human-readable transitions of this step (mode changes, waypoints, lost targets)."""
    mission_complete: bool
    waypoint_index: int
    """Index of the waypoint being flown to (== number of waypoints once complete)."""
    desired_course_rad: float
    target_id: int | None = None
    eta_hat_rad: float | None = None
    """Bearing of the guided edge, in an avoidance mode; None otherwise."""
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


def orbit_course_rad(north_m: float, east_m: float, center_ne: tuple[float, float], radius_m: float) -> float:
    """Clockwise orbit law: chi_c = gamma + pi/2 + atan(k_orbit (d - r) / r)."""
    dn, de = north_m - center_ne[0], east_m - center_ne[1]
    gamma = math.atan2(de, dn)
    d = math.hypot(dn, de)
    return gd.wrap_pi(gamma + math.pi / 2.0 + math.atan(ORBIT_GAIN * (d - radius_m) / radius_m))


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


def width_rad(ob: ObstacleObservation) -> float:
    return ob.right_bearing_rad - ob.left_bearing_rad


def threatens(ob: ObstacleObservation, directions_rad: tuple[float, ...], margin_rad: float) -> bool:
    """Does any of the relative directions lie inside the extent widened by the margin?"""
    lo, hi = ob.left_bearing_rad - margin_rad, ob.right_bearing_rad + margin_rad
    return any(lo <= d <= hi for d in directions_rad)


def choose_side(ob: ObstacleObservation) -> int:
    """+1: pass with the obstacle on the right (guide its left edge), -1: the mirror."""
    if ob.kind is ObstacleKind.WALL and ob.wall_relative_heading_rad is not None:
        vanishing = -ob.wall_relative_heading_rad
        mid = 0.5 * (ob.left_bearing_rad + ob.right_bearing_rad)
        return -1 if mid < vanishing else 1
    return 1 if abs(ob.left_bearing_rad) <= abs(ob.right_bearing_rad) else -1


def clear_of(ob: ObstacleObservation, side: int, directions_rad: tuple[float, ...], margin_rad: float) -> bool:
    """Are all directions clear of the extent, by the margin, on the passing side?"""
    if side > 0:
        return not ob.left_clipped and all(d < ob.left_bearing_rad - margin_rad for d in directions_rad)
    return not ob.right_clipped and all(d > ob.right_bearing_rad + margin_rad for d in directions_rad)


# --------------------------------------------------------------------------- the brain


class Brain:
    """Mode manager + guidance: measurements and vehicle state in, roll setpoint out.

    One synchronous object, driven by the in-process simulator and by the asyncio app
    alike. Call :meth:`step` at the control rate with the frame that arrived since the
    last step, or None when none did (the avoidance command is then held: it depends on
    bearings only, which have not changed).
    """

    def __init__(self, config: MissionConfig):
        g, nav, ap = config.guidance, config.navigation, config.autopilot
        self._waypoints = [tuple(map(float, w)) for w in config.mission.waypoints_ne_m]
        self._use_range = g.law == "lyapunov"
        self._k = g.k_per_s
        self._beta0 = g.beta0_rad_s
        self._rho_min = g.rho_hat_min_m
        self._eps_cyl = g.epsilon_cylinder_rad
        self._eps_wall = g.epsilon_wall_rad
        self._eta_d_cyl = g.eta_d_cylinder_rad
        self._eta_d_wall = g.eta_d_wall_rad
        self._k_path = nav.path_gain_per_m
        self._chi_inf = nav.approach_angle_rad
        self._k_chi = nav.course_gain_per_s
        self._enter = nav.avoid_enter_margin_rad
        self._exit = nav.avoid_exit_margin_rad
        self._orbit_r = nav.orbit_radius_m
        self._roll_limit = ap.roll_limit_rad
        self.mode = Mode.WAYPOINT
        self.waypoint_index = 0
        self.target: Target | None = None
        self._leg_start: tuple[float, float] | None = None
        self._last_roll = 0.0

    @property
    def mission_complete(self) -> bool:
        return self.waypoint_index >= len(self._waypoints)

    def step(self, state: VehicleState, measurement: Measurement | None) -> BrainOutput:
        events: list[str] = []
        if self._leg_start is None:
            self._leg_start = (state.north_m, state.east_m)
        self._sequence_waypoints(state, events)
        chi_c, roll_ff = self._desired_course(state)
        course_rel = gd.wrap_pi(chi_c - state.heading_rad)
        directions = (0.0, course_rel)
        wp_rel = None
        if not self.mission_complete:
            wn, we = self._waypoints[self.waypoint_index]
            wp_rel = gd.wrap_pi(math.atan2(we - state.east_m, wn - state.north_m) - state.heading_rad)

        obstacles = measurement.obstacles if measurement is not None else ()
        self.mode, self.target, target_ob = transition(
            self.mode, self.target, obstacles, state.time_s, directions,
            (course_rel,) if wp_rel is None else (course_rel, wp_rel),
            self._enter, self._exit, self.mission_complete, events,
        )

        eta_hat = eta_d = None
        if self.mode in AVOID_MODES:
            side = self.target.side
            eta_d = side * (self._eta_d_wall if self.target.kind is ObstacleKind.WALL else self._eta_d_cyl)
            if target_ob is None:  # no new frame of the target: hold the last command
                roll = self._last_roll
            else:
                eta_hat = target_ob.left_bearing_rad if side > 0 else target_ob.right_bearing_rad
                roll = self._avoid(state, target_ob, side, eta_hat, eta_d)
        else:
            roll = course_roll_rad(state.airspeed_m_s, self._k_chi, course_rel) + roll_ff
        roll = gd.limit_roll(roll, self._roll_limit)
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

    def _sequence_waypoints(self, state: VehicleState, events: list[str]) -> None:
        if self.mode is not Mode.WAYPOINT:
            return
        while not self.mission_complete:
            i = self.waypoint_index
            prev = self._leg_start if i == 0 else self._waypoints[i - 1]
            nxt = self._waypoints[i + 1] if i + 1 < len(self._waypoints) else None
            if not passed_half_plane(state.north_m, state.east_m, prev, self._waypoints[i], nxt):
                return
            self.waypoint_index += 1
            events.append(f"waypoint {i} reached")
            if self.mission_complete:
                events.append("mission complete: last waypoint reached")

    def _desired_course(self, state: VehicleState) -> tuple[float, float]:
        """Commanded course and feed-forward roll of the active path (leg or orbit)."""
        if self.mission_complete:
            center = self._waypoints[-1]
            chi = orbit_course_rad(state.north_m, state.east_m, center, self._orbit_r)
            ff = gd.turn_roll_rad(state.airspeed_m_s, self._orbit_r)
            return chi, ff
        i = self.waypoint_index
        start = self._leg_start if i == 0 else self._waypoints[i - 1]
        return line_course_rad(state.north_m, state.east_m, start, self._waypoints[i], self._k_path, self._chi_inf), 0.0

    def _avoid(self, state: VehicleState, ob: ObstacleObservation, side: int, eta_hat: float, eta_d: float) -> float:
        """The paper's roll command for the target's guided edge."""
        rho_hat = ob.left_range_m if side > 0 else ob.right_range_m
        v = state.airspeed_m_s
        rel, v_w, eps = 0.0, 0.0, self._eps_cyl
        if ob.kind is ObstacleKind.WALL:
            rel = ob.wall_relative_heading_rad or 0.0
            v_w, eps = gd.wall_point_speed_m_s(v, rel), self._eps_wall
        if self._use_range and rho_hat is not None:
            return gd.roll_lyapunov(eta_hat, eta_d, rho_hat, v, self._k, v_w, rel)
        return gd.roll_sliding(eta_hat, eta_d, v, self._rho_min, self._beta0, eps, v_w, rel)


def transition(
    mode: Mode,
    target: Target | None,
    obstacles: tuple[ObstacleObservation, ...],
    time_s: float,
    threat_directions: tuple[float, ...],
    clear_directions: tuple[float, ...],
    enter_margin_rad: float,
    exit_margin_rad: float,
    mission_complete: bool,
    events: list[str],
) -> tuple[Mode, Target | None, ObstacleObservation | None]:
    """The mode manager's one transition function.

    Returns the new mode, the new target and the target's observation in this frame
    (None when unseen); appends what happened to ``events``.
    """
    path_mode = Mode.ORBIT if mission_complete else Mode.WAYPOINT
    current = None
    if target is not None:
        current = next((ob for ob in obstacles if ob.track_id == target.track_id), None)
        if current is not None:
            target = Target(target.track_id, target.kind, target.side, time_s)
            if clear_of(current, target.side, clear_directions, exit_margin_rad):
                events.append(f"{mode.name} -> {path_mode.name}: way clear of obstacle {target.track_id}")
                target, current = None, None
        elif time_s - target.last_seen_s > TARGET_LOST_S:
            events.append(f"{mode.name} -> {path_mode.name}: obstacle {target.track_id} lost")
            target = None

    threats = [ob for ob in obstacles if threatens(ob, threat_directions, enter_margin_rad)]
    if threats:
        widest = max(threats, key=width_rad)
        if target is None or (
            current is not None and widest.track_id != target.track_id
            and width_rad(widest) > PREEMPT_WIDTH_RATIO * width_rad(current)
        ):
            side = choose_side(widest)
            new_mode = Mode.FOLLOW_WALL if widest.kind is ObstacleKind.WALL else Mode.AVOID_CYLINDER
            events.append(
                f"{mode.name if target is None else 'obstacle ' + str(target.track_id)} -> {new_mode.name}: "
                f"obstacle {widest.track_id} ({widest.kind.value}) threatens, keeping it on the "
                f"{'right' if side > 0 else 'left'}"
            )
            return new_mode, Target(widest.track_id, widest.kind, side, time_s), widest
    if target is None:
        return path_mode, None, None
    new_mode = Mode.FOLLOW_WALL if target.kind is ObstacleKind.WALL else Mode.AVOID_CYLINDER
    return new_mode, target, current
