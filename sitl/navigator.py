"""The simulated autopilot's own navigation: mission legs, orbits, the course loop.

What AUTO / MISSION, LOITER, RTL and GUIDED without targets fly (sitl.autopilot picks
which): straight lines between the mission's waypoints with half-plane switching, and
the orbit law about a centre, from the companion's pure path laws
(companion.navigation), turned into roll by the course loop
tan(phi) = V k_chi (chi_c - psi) / g, with the steady-turn roll fed forward near the
circle. Pure: state in, roll out; the autopilot says what happened.
"""

from __future__ import annotations

import math

from companion import guidance as gd
from companion.config import MissionConfig
from companion.navigation import course_roll_rad, line_course_rad, orbit_course_rad, sequence_waypoints
from sitl.dynamics import AircraftState

ORBIT_FEEDFORWARD_BAND = 1.0
"""Orbit roll feed-forward applies within this many radii of the circle."""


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

    def course_roll(self, s: AircraftState, airspeed_m_s: float, chi_c: float, feedforward_rad: float = 0.0) -> float:
        return course_roll_rad(airspeed_m_s, self._k_chi, gd.wrap_pi(chi_c - s.heading_rad)) + feedforward_rad

    def orbit_roll(self, s: AircraftState, airspeed_m_s: float, radius_m: float) -> float:
        """Roll to orbit :attr:`orbit_center` at ``radius_m``, clockwise."""
        c = self.orbit_center
        chi = orbit_course_rad(s.north_m, s.east_m, c, radius_m, self._orbit_gain)
        d = math.hypot(s.north_m - c[0], s.east_m - c[1])
        near = abs(d - radius_m) < ORBIT_FEEDFORWARD_BAND * radius_m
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
        return self.course_roll(s, airspeed_m_s, chi)
