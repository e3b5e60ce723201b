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
    """Where the autopilot flies by itself: the mission (``mission_index``, the leg it
    is on) and the centre of its orbits (``orbit_center``)."""

    def __init__(self, config: MissionConfig, start_ne_m: tuple[float, float]):
        nav = config.navigation
        self.waypoints = [(float(n), float(e)) for n, e in config.mission.waypoints_ne_m]
        self._k_chi = nav.course_gain_per_s
        self._k_path = nav.path_gain_per_m
        self._chi_inf = nav.approach_angle_rad
        self._orbit_gain = nav.orbit_gain
        self.mission_index = 0
        self._leg_start = start_ne_m
        self.orbit_center = start_ne_m

    def start_mission(self, here_ne_m: tuple[float, float]) -> None:
        """The mission is (re)started from here: its leg begins here; a finished mission starts over."""
        self._leg_start = here_ne_m
        if self.mission_index >= len(self.waypoints):
            self.mission_index = 0

    def course_roll(self, s: AircraftState, airspeed_m_s: float, chi_c: float, feedforward_rad: float = 0.0) -> float:
        return course_roll_rad(airspeed_m_s, self._k_chi, gd.wrap_pi(chi_c - s.heading_rad)) + feedforward_rad

    def orbit_roll(self, s: AircraftState, airspeed_m_s: float, radius_m: float) -> float:
        """Roll to orbit :attr:`orbit_center` at ``radius_m``, clockwise."""
        c = self.orbit_center
        chi = orbit_course_rad(s.north_m, s.east_m, c, radius_m, self._orbit_gain)
        d = math.hypot(s.north_m - c[0], s.east_m - c[1])
        near = abs(d - radius_m) < ORBIT_FEEDFORWARD_BAND * radius_m
        return self.course_roll(s, airspeed_m_s, chi, gd.turn_roll_rad(airspeed_m_s, radius_m) if near else 0.0)

    def mission_roll(self, s: AircraftState, airspeed_m_s: float) -> tuple[float | None, list[int]]:
        """Roll along the mission's current leg (None: the last waypoint is passed, the
        mission is over) and the indices of the waypoints passed on this step."""
        self.mission_index, passed = sequence_waypoints(
            self.mission_index, s.north_m, s.east_m, self._leg_start, self.waypoints)
        reached = [p.waypoint_index for p in passed]
        i = self.mission_index
        if i >= len(self.waypoints):
            return None, reached
        start = self._leg_start if i == 0 else self.waypoints[i - 1]
        chi = line_course_rad(s.north_m, s.east_m, start, self.waypoints[i], self._k_path, self._chi_inf)
        return self.course_roll(s, airspeed_m_s, chi), reached
