"""The vehicle endpoint's mission side: the mission protocol on the links, the guided
commands, MISSION_CURRENT and MISSION_ITEM_REACHED.

Glue only: sitl.mission_protocol decides the answers, sitl.autopilot keeps and flies
the mission. A service of sitl.mav.endpoint: :meth:`MissionService.handle` takes the
MISSION_* messages and SET_POSITION_TARGET_GLOBAL_INT; it registers the commands below
with the endpoint's commands; :meth:`MissionService.tick` runs the protocol's
re-requests and timeouts and, after each step, sends MISSION_ITEM_REACHED for each item
reached and MISSION_CURRENT when the current item (or the mission, or its state)
changed (MISSION_CURRENT is also streamed at 1 Hz, sitl.mav.streams).

Commands (COMMAND_LONG or COMMAND_INT, as ArduPlane's GCS_MAVLINK_Plane and
GCS_Common handle them):

* DO_REPOSITION: the guided goto (MAVSDK ``goto_location`` sends it as COMMAND_INT,
  MAV_FRAME_GLOBAL_INT, absolute altitude, param2 MAV_DO_REPOSITION_FLAGS_CHANGE_MODE);
  a COMMAND_LONG's param5/6/7 are read as latitude, longitude, absolute altitude (as
  ArduPilot converts a located COMMAND_LONG). See sitl.guided.GuidedCommands.reposition.
* DO_CHANGE_SPEED (MAVSDK ``set_current_speed``: param1 1 ground speed, param2 m/s):
  sitl.guided.GuidedCommands.change_speed; FAILED when nothing changed.
* DO_CHANGE_ALTITUDE (param1 altitude, param2 its MAV_FRAME): GUIDED only.
* DO_SET_MISSION_CURRENT (param1 seq; param2 1 resets the mission first, DENIED past
  the end): ACCEPTED and a MISSION_CURRENT at once, else FAILED.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from sitl import profiles
from sitl.mav.commands import Reply
from sitl.mav.link import Link, addressed_to_us
from sitl.mission_protocol import MAV, MissionProtocol, Sender

if TYPE_CHECKING:
    from sitl.mav.endpoint import MavlinkEndpoint

ABSOLUTE_FRAMES = frozenset({MAV.MAV_FRAME_GLOBAL, MAV.MAV_FRAME_GLOBAL_INT})
"""Altitude above mean sea level; every other global frame is above home here."""


class MissionService:
    """The mission on one vehicle's links."""

    messages = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                "MISSION_SET_CURRENT", "SET_POSITION_TARGET_GLOBAL_INT")
    commands = (MAV.MAV_CMD_DO_REPOSITION, MAV.MAV_CMD_DO_CHANGE_SPEED, MAV.MAV_CMD_DO_CHANGE_ALTITUDE,
                MAV.MAV_CMD_DO_SET_MISSION_CURRENT)

    def __init__(self, endpoint: MavlinkEndpoint):
        self.autopilot = endpoint.autopilot
        self.protocol = MissionProtocol(self.autopilot.profile.name, self.autopilot.auto)
        self._send = endpoint.send
        self._broadcast = endpoint.broadcast
        self._current_sent: tuple[int, int, int, int] | None = None
        for cmd in self.commands:
            endpoint.commands.register(cmd, lambda link, msg: Reply(self.command(link, msg)))

    def _out(self, replies) -> None:
        for link, msg in replies.messages:
            self._send(link, msg)
        for severity, text in replies.texts:
            self.autopilot.say(profiles.Severity(severity), text)

    def handle(self, link: Link, msg) -> None:
        """A message of :attr:`messages` (ignored unless addressed to this vehicle)."""
        if not addressed_to_us(msg):
            return
        if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
            self.autopilot.guided.position_target(int(msg.type_mask), int(msg.lat_int), int(msg.lon_int),
                                                  self._altitude_above_home(float(msg.alt), int(msg.coordinate_frame)))
            return
        sender = Sender(link, msg.get_srcSystem(), msg.get_srcComponent())
        self._out(self.protocol.handle(msg, sender, self.autopilot.time_s))

    def _altitude_above_home(self, altitude_m: float, frame: int) -> float:
        return altitude_m - self.autopilot.config.home.alt_amsl_m if frame in ABSOLUTE_FRAMES else altitude_m

    def command(self, link: Link, msg) -> profiles.Result:
        """One of :attr:`commands`; the endpoint's commands send the COMMAND_ACK."""
        a = self.autopilot
        cmd = msg.command
        if cmd == MAV.MAV_CMD_DO_REPOSITION:
            if msg.get_type() == "COMMAND_INT":
                lat_e7, lon_e7, alt, frame = int(msg.x), int(msg.y), float(msg.z), int(msg.frame)
            else:
                if not (math.isfinite(msg.param5) and math.isfinite(msg.param6)):
                    return profiles.Result.DENIED
                lat_e7, lon_e7 = int(round(msg.param5 * 1e7)), int(round(msg.param6 * 1e7))
                alt, frame = float(msg.param7), MAV.MAV_FRAME_GLOBAL
            altitude = self._altitude_above_home(alt, frame) if math.isfinite(alt) else None
            change_mode = bool(int(msg.param2) & MAV.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) if math.isfinite(
                msg.param2) else False
            return a.guided.reposition(lat_e7, lon_e7, altitude, change_mode)
        if cmd == MAV.MAV_CMD_DO_CHANGE_SPEED:
            ok = a.guided.change_speed(msg.param1, msg.param2, msg.param3)
            return profiles.Result.ACCEPTED if ok else profiles.Result.FAILED
        if cmd == MAV.MAV_CMD_DO_CHANGE_ALTITUDE:
            if not math.isfinite(msg.param1):
                return profiles.Result.DENIED
            return a.guided.change_altitude(self._altitude_above_home(msg.param1, int(msg.param2)))
        if cmd == MAV.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(msg.param1) if math.isfinite(msg.param1) else -1
            if msg.param2 > 0.5 and not 0 <= seq < len(a.mission.items):
                return profiles.Result.DENIED
            if seq < 0 or not a.auto.set_mission_current(seq):
                return profiles.Result.FAILED
            self._current_sent = None  # volunteer the current item (ArduPilot's MSG_CURRENT_WAYPOINT)
            return profiles.Result.ACCEPTED
        return profiles.Result.UNSUPPORTED

    def tick(self, now_s: float) -> None:
        """After a step: the protocol's timers, then what the mission did (every step:
        nothing is built unless something is due or changed)."""
        if self.protocol.busy:
            self._out(self.protocol.tick(now_s))
        reached = self.autopilot.auto.reached
        if reached:
            for seq in reached:
                self._broadcast(MAV.MAVLink_mission_item_reached_message(seq))
            reached.clear()
        key = self.autopilot.auto.status_key()
        if key != self._current_sent:
            self._current_sent = key
            self._broadcast(MAV.MAVLink_mission_current_message(*key))
