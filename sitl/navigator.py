"""The simulated autopilot's own navigation: mission legs, orbits, the course loop.

What AUTO / MISSION, LOITER, RTL and GUIDED without targets fly (sitl.autopilot picks
which): straight lines between the mission's waypoints with half-plane switching, and
the orbit law about a centre, from the companion's pure path laws
(companion.navigation), turned into roll by the course loop
tan(phi) = V k_chi (chi_c - psi) / g, with the steady-turn roll fed forward near the
circle. Pure: state in, roll out; the autopilot says what happened.

Each call also leaves what it navigated by in :attr:`Navigator.output`
(:class:`NavOutput`: NAV_CONTROLLER_OUTPUT and POSITION_TARGET_GLOBAL_INT report it),
as ArduPlane's L1 controller keeps its nav bearing, target and crosstrack error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion import guidance as gd
from companion.config import MissionConfig
from companion.navigation import course_roll_rad, line_course_rad, orbit_course_rad, sequence_waypoints
from sitl.dynamics import AircraftState

ORBIT_FEEDFORWARD_BAND = 1.0
"""Orbit roll feed-forward applies within this many radii of the circle."""


@dataclass(frozen=True, slots=True)
class NavOutput:
    """What the autopilot's own navigation steered by at its last step."""

    course_rad: float
    """The commanded course chi_c (NAV_CONTROLLER_OUTPUT.nav_bearing)."""
    target_ne_m: tuple[float, float]
    """The point navigated to: the waypoint of the leg, or the orbit's centre, m from home."""
    crosstrack_m: float
    """On a leg: the signed distance off the line, as ArduPlane's L1 (A_air x AB): positive
    left of the track, negative right. In an orbit: distance from the circle, positive outside."""
    on_leg: bool
    """A leg (else an orbit)."""


class Navigator:
    """Where the autopilot flies by itself: the leg it is on (from :attr:`leg_start`) and
    the centre of its orbits (:attr:`orbit_center`). What the legs are is the mission's
    (sitl.mission): this only flies them."""

    def __init__(self, config: MissionConfig, start_ne_m: tuple[float, float]):
        nav = config.navigation
        self._k_chi = nav.course_gain_per_s
        self._k_path = nav.path_gain_per_m
        self._chi_inf = nav.approach_angle_rad
        self._orbit_gain = nav.orbit_gain
        self.leg_start = start_ne_m
        self.orbit_center = start_ne_m
        self.output = NavOutput(0.0, start_ne_m, 0.0, False)

    def course_roll(self, s: AircraftState, airspeed_m_s: float, chi_c: float, feedforward_rad: float = 0.0) -> float:
        return course_roll_rad(airspeed_m_s, self._k_chi, gd.wrap_pi(chi_c - s.heading_rad)) + feedforward_rad

    def orbit_roll(self, s: AircraftState, airspeed_m_s: float, radius_m: float) -> float:
        """Roll to orbit :attr:`orbit_center` at ``radius_m``, clockwise."""
        c = self.orbit_center
        chi = orbit_course_rad(s.north_m, s.east_m, c, radius_m, self._orbit_gain)
        d = math.hypot(s.north_m - c[0], s.east_m - c[1])
        near = abs(d - radius_m) < ORBIT_FEEDFORWARD_BAND * radius_m
        self.output = NavOutput(chi, c, d - radius_m, False)
        return self.course_roll(s, airspeed_m_s, chi, gd.turn_roll_rad(airspeed_m_s, radius_m) if near else 0.0)

    def waypoint_roll(self, s: AircraftState, airspeed_m_s: float, target_ne_m: tuple[float, float],
                      next_ne_m: tuple[float, float] | None) -> float | None:
        """Roll along the leg from :attr:`leg_start` to ``target_ne_m``; None once the
        half-plane at the target (the bisector towards ``next_ne_m``, if any) is passed:
        the target is reached and the next leg starts there."""
        index, _ = sequence_waypoints(0, s.north_m, s.east_m, self.leg_start,
                                      [target_ne_m] + ([next_ne_m] if next_ne_m is not None else []))
        if index > 0:
            self.leg_start = target_ne_m
            return None
        chi = line_course_rad(s.north_m, s.east_m, self.leg_start, target_ne_m, self._k_path, self._chi_inf)
        self.output = NavOutput(chi, target_ne_m, _crosstrack_m(self.leg_start, target_ne_m, s), True)
        return self.course_roll(s, airspeed_m_s, chi)


def _crosstrack_m(a: tuple[float, float], b: tuple[float, float], s: AircraftState) -> float:
    """ArduPlane's L1 crosstrack error A_air x AB (north, east): positive left of A -> B."""
    dn, de = b[0] - a[0], b[1] - a[1]
    length = math.hypot(dn, de)
    if length < 1e-9:
        return 0.0
    return ((s.north_m - a[0]) * de - (s.east_m - a[1]) * dn) / length
