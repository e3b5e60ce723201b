"""The autopilot's stored mission and where AUTO is in it (pure: no clock, no sockets).

The items are MISSION_ITEM_INTs (sitl.mission_protocol.MissionItem), as uploaded or as
the config's YAML mission becomes at start (:func:`mission_from_config`): ArduPilot's
item 0 is home (the config's ``home``), then one NAV_WAYPOINT per YAML waypoint at
``vehicle.altitude_m`` above home (MAV_FRAME_GLOBAL_RELATIVE_ALT); PX4's mission starts
at seq 0 with the first waypoint.

AUTO (ArduPilot) / MISSION (PX4) flies NAV_WAYPOINT (a straight leg to it, reached
when the half-plane at it is passed), NAV_LOITER_UNLIM (a clockwise loiter about it,
radius |param3| or the loiter-radius parameter, for ever), NAV_RETURN_TO_LAUNCH (the
RTL mode, as ArduPlane and PX4 switch to it) and DO_CHANGE_SPEED (param1 0 airspeed,
1 ground speed; param2 m/s). A latitude and longitude of 0, 0 is "here", as ArduPilot
reads it. Other commands are stored, announced as not simulated and skipped. DO
commands run as each autopilot runs them: ArduPilot starts those after a NAV command
together with it (AP_Mission loads the DO commands up to the next NAV command while
the NAV command flies); PX4 runs the items in order, a DO command when it becomes
current.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from companion.config import ConfigError, MavlinkHome, MissionConfig
from companion.geo import global_to_ned, ned_to_global
from sitl.mission_protocol import MAV, MissionItem

FLOWN_NAV = frozenset({MAV.MAV_CMD_NAV_WAYPOINT, MAV.MAV_CMD_NAV_LOITER_UNLIM, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH})
"""The NAV commands AUTO flies; AUTO's current item is always one of them (or past the end)."""
RUN_DO = frozenset({MAV.MAV_CMD_DO_CHANGE_SPEED})
"""The DO commands AUTO carries out."""
RELATIVE_FRAMES = frozenset({
    MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT, MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
"""Altitude above home (terrain is flat at home's height in the SITL)."""


def home_item(home: MavlinkHome) -> MissionItem:
    """ArduPilot's item 0: home, NAV_WAYPOINT in MAV_FRAME_GLOBAL (z above mean sea level)."""
    return MissionItem(0, MAV.MAV_FRAME_GLOBAL, MAV.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                       int(round(home.lat_deg * 1e7)), int(round(home.lon_deg * 1e7)), float(home.alt_amsl_m))


def waypoint_item(seq: int, lat_deg: float, lon_deg: float, altitude_m: float) -> MissionItem:
    """A NAV_WAYPOINT at ``altitude_m`` above home."""
    return MissionItem(seq, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0,
                       0.0, int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), float(altitude_m))


def require_waypoints(config: MissionConfig, path: str | Path) -> None:
    """The SITL flies and scores the file's waypoints: a file without them (``mission.source:
    autopilot``, the companion's side) is a :class:`ConfigError` for ``sitl sim``, ``serve``
    and ``fly``."""
    if not config.mission.waypoints_ne_m:
        raise ConfigError(
            f"{path}: mission.waypoints_ne_m: the simulated autopilot needs its mission in the file (its mission at "
            "start, and what the run is scored on); give the waypoints with mission.source config, and fly them "
            "the companion's way with sitl fly --mission-source autopilot")


def mission_from_config(config: MissionConfig, home_is_item_0: bool) -> list[MissionItem]:
    """The YAML mission as the autopilot's stored items."""
    home = config.home
    items = [home_item(home)] if home_is_item_0 else []
    for n, e in config.mission.waypoints_ne_m:
        lat, lon = ned_to_global(n, e, home.lat_deg, home.lon_deg)
        items.append(waypoint_item(len(items), lat, lon, config.vehicle.altitude_m))
    return items


@dataclass(frozen=True, slots=True)
class Leg:
    """What the current item asks AUTO to fly."""

    seq: int
    command: int
    target_ne_m: tuple[float, float] | None
    """The item's point, m from home; None: here (latitude and longitude 0, 0)."""
    altitude_m: float | None
    """Above home; None: keep the altitude (z 0 with 0, 0)."""
    radius_m: float | None
    """NAV_LOITER_UNLIM: |param3|; None: the loiter-radius parameter."""


def item_leg(item: MissionItem, home: MavlinkHome) -> Leg:
    """Where an item is, m from home, and its altitude above home."""
    here = item.x == 0 and item.y == 0
    target = None if here else global_to_ned(item.x * 1e-7, item.y * 1e-7, home.lat_deg, home.lon_deg)
    if here and item.z == 0:
        altitude = None
    elif item.frame in RELATIVE_FRAMES:
        altitude = item.z
    else:
        altitude = item.z - home.alt_amsl_m
    radius = abs(item.param3) if item.command == MAV.MAV_CMD_NAV_LOITER_UNLIM and item.param3 != 0 else None
    return Leg(item.seq, item.command, target, altitude, radius)


class Mission:
    """The stored items and the current one, for one profile."""

    def __init__(self, items: Sequence[MissionItem], home: MavlinkHome, ardupilot: bool):
        self.home = home
        self.ardupilot = ardupilot
        self.items: list[MissionItem] = []
        self._legs: list[Leg] = []
        self.current = self.first_seq
        self._do_done = 0
        """ArduPilot: DO items before this seq already ran with their NAV command."""
        self.replace(items)

    @property
    def first_seq(self) -> int:
        """The first item AUTO can fly: 1 on ArduPilot (0 is home), 0 on PX4."""
        return 1 if self.ardupilot else 0

    def replace(self, items: Sequence[MissionItem]) -> None:
        """New items (an upload); ArduPilot's item 0 reads as home whatever was sent there
        (an empty upload or a clear leaves no items: AP_Mission::truncate(0))."""
        stored = [MissionItem(i, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,
                              it.param3, it.param4, it.x, it.y, it.z) for i, it in enumerate(items)]
        if self.ardupilot and stored:
            stored[0] = home_item(self.home)
        self.items = stored
        self._legs = [item_leg(it, self.home) for it in stored]
        """Each item's leg, converted once (the mission is flown every step)."""
        self._do_done = 0

    @property
    def finished(self) -> bool:
        return self.current >= len(self.items)

    def start(self, seq: int) -> tuple[list[MissionItem], list[str]]:
        """Make the first flown NAV item at or after ``seq`` current. Returns the DO items
        to carry out now, and a note for each item skipped (not simulated)."""
        dos: list[MissionItem] = []
        notes: list[str] = []
        i = max(seq, self.first_seq)
        while i < len(self.items) and self.items[i].command not in FLOWN_NAV:
            if not self.ardupilot or i >= self._do_done:
                self._collect(self.items[i], dos, notes)
            i += 1
        self.current = i
        if self.ardupilot and i < len(self.items):
            j = i + 1
            while j < len(self.items) and self.items[j].command not in FLOWN_NAV:
                self._collect(self.items[j], dos, notes)
                j += 1
            self._do_done = j
        return dos, notes

    @staticmethod
    def _collect(item: MissionItem, dos: list[MissionItem], notes: list[str]) -> None:
        if item.command in RUN_DO:
            dos.append(item)
        else:
            notes.append(f"Mission item {item.seq}: command {item.command} not simulated, skipped")

    def leg(self, seq: int | None = None) -> Leg:
        return self._legs[self.current if seq is None else seq]

    def next_waypoint_ne(self) -> tuple[float, float] | None:
        """The point of the NAV_WAYPOINT flown after the current one, if that is next."""
        for item in self.items[self.current + 1:]:
            if item.command in FLOWN_NAV:
                if item.command != MAV.MAV_CMD_NAV_WAYPOINT:
                    return None
                return self.leg(item.seq).target_ne_m
        return None

    def last_waypoint_ne(self) -> tuple[float, float] | None:
        """The last NAV_WAYPOINT's point (PX4 loiters there at the end)."""
        for item in reversed(self.items[self.first_seq:]):
            if item.command == MAV.MAV_CMD_NAV_WAYPOINT:
                return self.leg(item.seq).target_ne_m
        return None
