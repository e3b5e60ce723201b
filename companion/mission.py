"""The autopilot's mission as the companion flies it (``mission.source: autopilot``), pure.

A download (companion.link: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT
-> MISSION_ITEM_INT per item -> MISSION_ACK) gives the stored items; :func:`from_items`
turns their NAV_WAYPOINTs into the brain's waypoints, north/east in metres about the
vehicle's local origin: each item's latitude and longitude about HOME_POSITION's (flat
earth, companion.geo), plus HOME_POSITION's own local x, y (home's place in the frame of
LOCAL_POSITION_NED, which the brain flies in). The other items are kept out of the
brain's path: ArduPilot's item 0 (home), DO commands (the autopilot runs them), loiters,
RTL and items at "here" (latitude and longitude 0, 0). Each waypoint remembers its
item's seq, so the autopilot's current item (MISSION_CURRENT) and the brain's waypoint
index map both ways (:meth:`AutopilotMission.index_of_seq`, :meth:`seq_to_resume`).

When the mission changes on the vehicle (another client uploaded one, or cleared it),
the companion downloads it again. The standard says so with an id (MISSION_CURRENT's
mission_id, PX4); ArduPilot sends none, and the pymavlink dialect here carries none,
so a change is told by MISSION_CURRENT's ``total`` (the items, ArduPilot's home left
out) differing from the downloaded count (:meth:`AutopilotMission.total_changed`). An
edit that keeps the count is not seen.
"""

from __future__ import annotations

import math
import os
from bisect import bisect_left
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: MAVLink 2 on the wire

from pymavlink import mavutil

from companion.geo import global_to_ned

MAV = mavutil.mavlink
GLOBAL_FRAMES = frozenset({
    MAV.MAV_FRAME_GLOBAL, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
"""Frames whose x, y are latitude and longitude (degrees * 1e7 in MISSION_ITEM_INT)."""
NO_MISSION_TOTAL = 65535
"""MISSION_CURRENT.total when the vehicle holds no mission (PX4)."""


class MissionError(Exception):
    """The vehicle's mission cannot be flown by the companion; str() says why."""


@dataclass(frozen=True, slots=True)
class Item:
    """One downloaded MISSION_ITEM_INT, the fields the companion reads."""

    seq: int
    frame: int
    command: int
    x: int
    """Latitude, degrees * 1e7 (global frames)."""
    y: int
    """Longitude, degrees * 1e7 (global frames)."""
    z: float


@dataclass(frozen=True, slots=True)
class Home:
    """HOME_POSITION: where home is on the Earth and in the local (LOCAL_POSITION_NED) frame."""

    lat_deg: float
    lon_deg: float
    north_m: float = 0.0
    east_m: float = 0.0


@dataclass(frozen=True, slots=True)
class AutopilotMission:
    """The brain's waypoints from the autopilot's mission, with their items' seqs."""

    waypoints_ne_m: tuple[tuple[float, float], ...]
    seqs: tuple[int, ...]
    """The mission seq of each waypoint, increasing."""
    count: int
    """Items in the download (MISSION_COUNT), home included where the autopilot has one."""
    autopilot: str
    skipped: tuple[str, ...] = ()
    """What was left out of the path, one text per item (for the log)."""

    @property
    def expected_total(self) -> int:
        """MISSION_CURRENT.total for this mission: ArduPilot leaves home out of it."""
        return self.count - 1 if self.autopilot == "ardupilot" and self.count > 0 else self.count

    def total_changed(self, total: int) -> bool:
        """A MISSION_CURRENT ``total`` that says the vehicle's mission is no longer this one
        (0: the vehicle does not report it)."""
        return total != 0 and total != self.expected_total and not (
            total == NO_MISSION_TOTAL and self.expected_total == 0)

    def index_of_seq(self, seq: int) -> int:
        """The brain's waypoint index for the autopilot's current item ``seq``: the first
        waypoint at or after it (len: past the last waypoint)."""
        return bisect_left(self.seqs, seq)

    def seq_to_resume(self, index: int) -> int | None:
        """The item to make current when the brain flies to waypoint ``index``; None past
        the last waypoint with no item after it (the mission is over)."""
        if index < len(self.seqs):
            return self.seqs[index]
        after = self.seqs[-1] + 1 if self.seqs else 0
        return after if after < self.count else None

    def describe(self) -> str:
        wps = ", ".join(f"#{s} [{n:.0f}, {e:.0f}]" for s, (n, e) in zip(self.seqs, self.waypoints_ne_m, strict=True))
        return f"{self.count} items, {len(self.seqs)} waypoints: {wps}"


def from_items(items: list[Item], home: Home, autopilot: str, max_distance_m: float) -> AutopilotMission:
    """The brain's mission from a download (module docstring). Raises
    :class:`MissionError` if nothing can be flown: no items, no NAV_WAYPOINT with a
    place, or a waypoint farther than ``max_distance_m`` from home (the flat-earth
    frame's bound, companion.config.MAX_DISTANCE_M)."""
    if not items:
        raise MissionError("the vehicle has no mission (MISSION_COUNT 0): upload one from a ground station, "
                           "or fly the file's waypoints (mission.source config)")
    waypoints: list[tuple[float, float]] = []
    seqs: list[int] = []
    skipped: list[str] = []
    for item in items:
        name = _command_name(item.command)
        if autopilot == "ardupilot" and item.seq == 0:
            continue  # ArduPilot's home
        if item.command != MAV.MAV_CMD_NAV_WAYPOINT:
            skipped.append(f"#{item.seq} {name} (the autopilot's)")
            continue
        if item.frame not in GLOBAL_FRAMES:
            skipped.append(f"#{item.seq} {name} in frame {item.frame} (not latitude/longitude)")
            continue
        if item.x == 0 and item.y == 0:
            skipped.append(f"#{item.seq} {name} at 0, 0 (\"here\")")
            continue
        north, east = global_to_ned(item.x * 1e-7, item.y * 1e-7, home.lat_deg, home.lon_deg)
        north, east = north + home.north_m, east + home.east_m
        if not (math.isfinite(north) and math.isfinite(east)) or math.hypot(north, east) > max_distance_m:
            raise MissionError(f"mission item #{item.seq} ({name}) is {math.hypot(north, east) / 1000.0:.0f} km "
                               f"from home, beyond the {max_distance_m / 1000.0:.0f} km the companion flies in")
        waypoints.append((north, east))
        seqs.append(item.seq)
    if not waypoints:
        raise MissionError(f"the vehicle's mission ({len(items)} items) has no NAV_WAYPOINT with a latitude and "
                           "longitude: nothing for the companion to fly to")
    return AutopilotMission(tuple(waypoints), tuple(seqs), len(items), autopilot, tuple(skipped))


def _command_name(command: int) -> str:
    entry = MAV.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command}"
