"""COMMAND_LONG, COMMAND_INT and SET_MODE: one handler per command id, one COMMAND_ACK each.

A handler is ``handler(link, msg) -> Reply``; :meth:`Commands.register` adds one (the
streams service registers the interval and message requests; a mission protocol would
register MISSION_START, DO_SET_MISSION_CURRENT, ...). A command nobody registered is
UNSUPPORTED. Messages a handler wants sent with its answer go in :class:`Reply`:
``before`` the COMMAND_ACK (ArduPilot's and PX4's GET_MESSAGE_INTERVAL) or ``after`` it
(what REQUEST_MESSAGE asks for, which ArduPilot queues behind the ACK).

Built in here: DO_SET_MODE (decoded as each autopilot does: SimAutopilot.request_custom_mode; a mode
this SITL does not fly is FAILED with a STATUSTEXT; ArduPilot: an unknown number
FAILED; PX4: an unknown main mode ACCEPTED with nothing changed and an unknown AUTO sub
mode TEMPORARILY_REJECTED, as PX4's Commander answers them; PX4 OFFBOARD without a
setpoint stream TEMPORARILY_REJECTED), NAV_RETURN_TO_LAUNCH,
NAV_LOITER_UNLIM, MISSION_START, COMPONENT_ARM_DISARM (arming is a no-op, the aircraft
starts airborne; disarming in flight is DENIED); SET_MODE is acknowledged as ArduPilot
does (COMMAND_ACK of command 11).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sitl import profiles
from sitl.mav.link import MAV, SYSTEM_ID, Link, addressed_to_us

if TYPE_CHECKING:
    from sitl.mav.endpoint import MavlinkEndpoint


@dataclass(frozen=True, slots=True)
class Reply:
    """A command's answer: its MAV_RESULT and the messages that go with it."""

    result: profiles.Result
    before: tuple[Any, ...] = ()
    """Sent before the COMMAND_ACK."""
    after: tuple[Any, ...] = ()
    """Sent after the COMMAND_ACK."""


Handler = Callable[[Link, Any], Reply]
UNSUPPORTED = Reply(profiles.Result.UNSUPPORTED)


def params(msg) -> tuple[float, float, float, float]:
    """param1..param4 of a COMMAND_LONG or COMMAND_INT."""
    return msg.param1, msg.param2, msg.param3, msg.param4


class Commands:
    """Dispatches commands by id (see the module docstring)."""

    messages = ("COMMAND_LONG", "COMMAND_INT", "SET_MODE")

    def __init__(self, endpoint: MavlinkEndpoint):
        self._endpoint = endpoint
        self._autopilot = endpoint.autopilot
        self._handlers: dict[int, Handler] = {}
        profile = self._autopilot.profile
        self.register(MAV.MAV_CMD_DO_SET_MODE, self._do_set_mode)
        self.register(MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH, self._mode_command(profile.rtl_mode))
        self.register(MAV.MAV_CMD_NAV_LOITER_UNLIM, self._mode_command(profile.loiter_mode))
        self.register(MAV.MAV_CMD_MISSION_START, self._mode_command(profile.initial_mode))
        self.register(MAV.MAV_CMD_COMPONENT_ARM_DISARM, self._arm_disarm)

    def register(self, command: int, handler: Handler) -> None:
        """Answer ``command`` with ``handler`` (replacing the one there, if any)."""
        self._handlers[command] = handler

    def handle(self, link: Link, msg) -> None:
        if msg.get_type() == "SET_MODE":
            if msg.target_system in (0, SYSTEM_ID):
                result, _ = self._autopilot.request_custom_mode(msg.custom_mode, msg.base_mode)
                self._ack(link, msg, MAV.MAVLINK_MSG_ID_SET_MODE, result)
            return
        if not addressed_to_us(msg):
            return
        handler = self._handlers.get(msg.command)
        reply = handler(link, msg) if handler is not None else UNSUPPORTED
        for m in reply.before:
            self._endpoint.send(link, m)
        self._ack(link, msg, msg.command, reply.result)
        for m in reply.after:
            self._endpoint.send(link, m)

    def _ack(self, link: Link, msg, command: int, result: int) -> None:
        self._endpoint.send(link, MAV.MAVLink_command_ack_message(command, int(result), 0, 0, msg.get_srcSystem(),
                                                                  msg.get_srcComponent()))

    # -- the built-in commands ---------------------------------------------------------

    def _do_set_mode(self, link: Link, msg) -> Reply:
        p = params(msg)
        if self._autopilot.profile is profiles.PX4:
            result, _ = self._autopilot.request_custom_mode((int(p[1]) << 16) | (int(p[2]) << 24), int(p[0]))
        elif int(p[0]) & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result, _ = self._autopilot.request_custom_mode(int(p[1]))
        else:
            self._endpoint.statustext(MAV.MAV_SEVERITY_WARNING,
                                      "DO_SET_MODE needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and a custom mode")
            result = profiles.Result.FAILED
        return Reply(result)

    def _mode_command(self, mode: str) -> Handler:
        def handler(link: Link, msg) -> Reply:
            result, _ = self._autopilot.request_mode(mode)
            return Reply(result)

        return handler

    def _arm_disarm(self, link: Link, msg) -> Reply:
        if msg.param1 >= 0.5:
            return Reply(profiles.Result.ACCEPTED)
        self._endpoint.statustext(MAV.MAV_SEVERITY_WARNING, "Disarm refused: the aircraft is flying")
        return Reply(profiles.Result.DENIED)
