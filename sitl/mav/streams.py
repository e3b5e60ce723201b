"""Message streams: what each link gets, how often, and the requests that change it.

Rates are on the vehicle clock and per link (a link is one connection string: every
UDP client of one ``udpin`` port shares it, one set of rates, every message to all of
them, as an ArduPilot serial/UDP port shared through a router does). Defaults
(:data:`DEFAULT_RATES_HZ`): HEARTBEAT 1 Hz, ATTITUDE 25 Hz, GLOBAL_POSITION_INT and
LOCAL_POSITION_NED 10 Hz, VFR_HUD 4 Hz, GPS_RAW_INT 2 Hz, SYS_STATUS, SYSTEM_TIME,
EXTENDED_SYS_STATE and MISSION_CURRENT 1 Hz, HOME_POSITION 0.5 Hz; what the autopilot is
doing (sitl.mav.status): NAV_CONTROLLER_OUTPUT, ATTITUDE_TARGET and RC_CHANNELS 2 Hz,
POSITION_TARGET_GLOBAL_INT, BATTERY_STATUS and the estimator's report 1 Hz
(EKF_STATUS_REPORT on ArduPilot, ESTIMATOR_STATUS on PX4: each profile streams its
own); ATTITUDE_QUATERNION on request.

SET_MESSAGE_INTERVAL follows the profile (sitl.profiles.message_interval): ArduPilot
refuses (DENIED, and the STATUSTEXT "Requested rate for message ID n too fast. Increase
SCHED_LOOP_RATE") an interval under 0.8 x SCHED_LOOP_RATE in whole ms and keeps the
rate it had; PX4 accepts any rate. Either way the SITL sends at most once per
simulation step (``sim.dt_s``): a faster accepted rate is clamped to it and a
STATUSTEXT says so. GET_MESSAGE_INTERVAL is answered by MESSAGE_INTERVAL and then the
COMMAND_ACK, as ArduPilot (handle_command_get_message_interval sends it before it
returns the result) and PX4 do; REQUEST_MESSAGE(MESSAGE_INTERVAL, id) and REQUEST_MESSAGE of a stream, of
AUTOPILOT_VERSION or HOME_POSITION (and REQUEST_AUTOPILOT_CAPABILITIES) are acknowledged
first, the message follows (ArduPilot queues it; others UNSUPPORTED).
REQUEST_DATA_STREAM (ArduPilot) sets the rate of each message of a stream group on
that link, replacing what SET_MESSAGE_INTERVAL asked there (a ground station joining
the companion's port changes the companion's rates); it is capped at the loop's floor
without refusal. PX4 ignores it.

A client heard for the first time gets a HEARTBEAT and the state messages at once
(:data:`STATE_MESSAGES`), so it has a full state without waiting.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sitl import profiles
from sitl.mav.commands import UNSUPPORTED, Reply, params
from sitl.mav.link import MAV, Link, addressed_to_us

if TYPE_CHECKING:
    from sitl.mav.endpoint import MavlinkEndpoint

DEFAULT_RATES_HZ: dict[int, float] = {
    MAV.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    MAV.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    MAV.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    MAV.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE: 25.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.0,
    MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    MAV.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    MAV.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    MAV.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    MAV.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 2.0,
    MAV.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: 1.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0,
    MAV.MAVLINK_MSG_ID_RC_CHANNELS: 2.0,
    MAV.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
}
"""Every message both profiles can stream, with its default rate (0 = on request)."""
PROFILE_RATES_HZ: dict[str, dict[int, float]] = {
    "ardupilot": {MAV.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0},
    "px4": {MAV.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0},
}
"""... and those of one profile only."""


def stream_rates(profile: str) -> dict[int, float]:
    """The messages a profile streams, with their default rates."""
    return {**DEFAULT_RATES_HZ, **PROFILE_RATES_HZ[profile]}

ONE_SHOT = (MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)
"""Messages REQUEST_MESSAGE can ask for besides the streams."""
STATE_MESSAGES = (
    MAV.MAVLINK_MSG_ID_ATTITUDE, MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, MAV.MAVLINK_MSG_ID_VFR_HUD,
)
"""Sent at once to a client that appears, so it has a full state without waiting."""
LEGACY_STREAMS = {
    MAV.MAV_DATA_STREAM_EXTENDED_STATUS: (MAV.MAVLINK_MSG_ID_SYS_STATUS, MAV.MAVLINK_MSG_ID_GPS_RAW_INT,
                                          MAV.MAVLINK_MSG_ID_MISSION_CURRENT, MAV.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
                                          MAV.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT),
    MAV.MAV_DATA_STREAM_POSITION: (MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    MAV.MAV_DATA_STREAM_RC_CHANNELS: (MAV.MAVLINK_MSG_ID_RC_CHANNELS,),
    MAV.MAV_DATA_STREAM_EXTRA1: (MAV.MAVLINK_MSG_ID_ATTITUDE, MAV.MAVLINK_MSG_ID_ATTITUDE_TARGET),
    MAV.MAV_DATA_STREAM_EXTRA2: (MAV.MAVLINK_MSG_ID_VFR_HUD,),
    MAV.MAV_DATA_STREAM_EXTRA3: (MAV.MAVLINK_MSG_ID_SYSTEM_TIME, MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                                 MAV.MAVLINK_MSG_ID_BATTERY_STATUS, MAV.MAVLINK_MSG_ID_EKF_STATUS_REPORT),
}
"""REQUEST_DATA_STREAM groups (as ArduPilot groups them, for ground stations that use it)."""


def _interval_s(hz: float) -> float | None:
    return 1.0 / hz if hz > 0 else None


@dataclass
class _Schedule:
    """One link's streams: interval (None: off) and next due vehicle time of each message."""

    interval_s: dict[int, float | None]
    next_due_s: dict[int, float]
    legacy_ignored_said: bool = False

    @classmethod
    def of(cls, rates_hz: dict[int, float]) -> _Schedule:
        return cls({mid: _interval_s(hz) for mid, hz in rates_hz.items()}, dict.fromkeys(rates_hz, 0.0))


class Streams:
    """The streams of every link, and the requests about them (see the module docstring)."""

    messages = ("REQUEST_DATA_STREAM",)

    def __init__(self, endpoint: MavlinkEndpoint):
        self._endpoint = endpoint
        self._autopilot = endpoint.autopilot
        self._telemetry = endpoint.telemetry
        self._dt_s = self._autopilot.config.sim.dt_s
        self._rates_hz = stream_rates(self._autopilot.profile.name)
        self._schedules = {link: _Schedule.of(self._rates_hz) for link in endpoint.links}
        self._next_s = 0.0
        """The earliest vehicle time any stream is due (send_due skips the steps before it)."""
        self.attitude_sent_s: float | None = None
        """Vehicle time of the last ATTITUDE that went out on every link (lockstep's marker)."""
        commands = endpoint.commands
        commands.register(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, self._set_interval)
        commands.register(MAV.MAV_CMD_GET_MESSAGE_INTERVAL, self._get_interval)
        commands.register(MAV.MAV_CMD_REQUEST_MESSAGE, self._request_message)
        commands.register(MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, self._request_capabilities)

    def send_due(self, t: float) -> None:
        """Send every stream due at vehicle time ``t`` (each message built once for all links)."""
        if t + 1e-9 < self._next_s:  # most steps (100 Hz steps, 25 Hz the fastest default stream)
            self.attitude_sent_s = None
            return
        snap = None
        built: dict[int, object] = {}
        next_s = math.inf
        for link, schedule in self._schedules.items():
            for msg_id, interval in schedule.interval_s.items():
                if interval is None:
                    continue
                if schedule.next_due_s[msg_id] > t + 1e-9:
                    next_s = min(next_s, schedule.next_due_s[msg_id])
                    continue
                due = schedule.next_due_s[msg_id] + interval
                schedule.next_due_s[msg_id] = due = due if due > t else t + interval
                next_s = min(next_s, due)
                if msg_id not in built:
                    snap = snap or self._autopilot.snapshot()
                    built[msg_id] = self._telemetry.build(msg_id, snap)
                if built[msg_id] is not None:  # None: the autopilot has nothing to say in this state
                    self._endpoint.send(link, built[msg_id])
                if msg_id == MAV.MAVLINK_MSG_ID_HEARTBEAT:
                    self._endpoint.last_heartbeat_wall = time.monotonic()
        self._next_s = next_s
        one_link = len(self._schedules) == 1
        self.attitude_sent_s = t if one_link and built.get(MAV.MAVLINK_MSG_ID_ATTITUDE) is not None else None

    def greet(self, link: Link) -> None:
        """A new client on ``link``: HEARTBEAT and the state messages now."""
        snap = self._autopilot.snapshot()
        for msg_id in (MAV.MAVLINK_MSG_ID_HEARTBEAT, *STATE_MESSAGES):
            self._endpoint.send(link, self._telemetry.build(msg_id, snap))

    # -- requests ----------------------------------------------------------------------

    def handle(self, link: Link, msg) -> None:
        """REQUEST_DATA_STREAM: ArduPilot sets the rate of each message of the group on
        this link, replacing what SET_MESSAGE_INTERVAL asked there; PX4 ignores it."""
        if not addressed_to_us(msg):
            return
        schedule = self._schedules[link]
        if not self._autopilot.profile.legacy_streams:
            if not schedule.legacy_ignored_said:
                schedule.legacy_ignored_said = True
                self._autopilot.say(profiles.Severity.INFO,
                                    "REQUEST_DATA_STREAM ignored (PX4 does): use SET_MESSAGE_INTERVAL")
            return
        if msg.start_stop not in (0, 1):
            return
        rate = msg.req_message_rate if msg.start_stop == 1 else 0
        interval = profiles.stream_group_interval_s(rate, self._autopilot.loop_rate_hz)
        groups = LEGACY_STREAMS.values() if msg.req_stream_id == MAV.MAV_DATA_STREAM_ALL else (
            LEGACY_STREAMS.get(msg.req_stream_id, ()),)
        for group in groups:
            for msg_id in group:
                if msg_id in schedule.interval_s:  # the other profile's estimator report is not
                    self._set_stream(schedule, msg_id, interval)

    def _set_interval(self, link: Link, msg) -> Reply:
        """SET_MESSAGE_INTERVAL on one link, answered by the profile's rule
        (sitl.profiles.message_interval); the SITL then sends at most once per step."""
        p = params(msg)
        msg_id, interval_us = int(p[0]), p[1]
        schedule = self._schedules[link]
        if msg_id not in schedule.interval_s:
            self._autopilot.say(profiles.Severity.WARNING, f"SET_MESSAGE_INTERVAL: message {msg_id} is not streamed")
            return UNSUPPORTED
        answer = profiles.message_interval(self._autopilot.profile, msg_id, interval_us, self._autopilot.loop_rate_hz)
        if answer.text is not None:  # queued, so it follows the COMMAND_ACK as ArduPilot's does
            self._autopilot.say(answer.severity, answer.text)
        if answer.result != profiles.Result.ACCEPTED:
            return Reply(answer.result)
        if answer.default:
            self._set_stream(schedule, msg_id, _interval_s(self._rates_hz[msg_id]))
        else:
            self._set_stream(schedule, msg_id, answer.interval_s, say_clamped=True)
        return Reply(profiles.Result.ACCEPTED)

    def _set_stream(self, schedule: _Schedule, msg_id: int, interval_s: float | None,
                    say_clamped: bool = False) -> None:
        if interval_s is not None and interval_s < self._dt_s - 1e-12:
            if say_clamped:
                self._autopilot.say(profiles.Severity.INFO, f"Message {msg_id} interval clamped to "
                                                      f"{self._dt_s * 1e3:g} ms (the simulation step)")
            interval_s = self._dt_s
        schedule.interval_s[msg_id] = interval_s
        schedule.next_due_s[msg_id] = now_s = self._autopilot.time_s
        self._next_s = min(self._next_s, now_s)

    def _interval_message(self, link: Link, msg_id: int):
        """MESSAGE_INTERVAL of ``msg_id`` on ``link`` (-1: off), or None if it is not a stream."""
        intervals = self._schedules[link].interval_s
        if msg_id not in intervals:
            return None
        interval = intervals[msg_id]
        return MAV.MAVLink_message_interval_message(msg_id, -1 if interval is None else int(round(interval * 1e6)))

    def _get_interval(self, link: Link, msg) -> Reply:
        answer = self._interval_message(link, int(msg.param1))
        return UNSUPPORTED if answer is None else Reply(profiles.Result.ACCEPTED, before=(answer,))

    def _request_message(self, link: Link, msg) -> Reply:
        p = params(msg)
        msg_id = int(p[0])
        if msg_id == MAV.MAVLINK_MSG_ID_MESSAGE_INTERVAL:  # the current way to GET_MESSAGE_INTERVAL
            answer = self._interval_message(link, int(p[1]))
            return UNSUPPORTED if answer is None else Reply(profiles.Result.ACCEPTED, after=(answer,))
        if msg_id in self._rates_hz or msg_id in ONE_SHOT:
            msg = self._telemetry.build(msg_id, self._autopilot.snapshot())
            return Reply(profiles.Result.ACCEPTED, after=(msg,)) if msg is not None else Reply(profiles.Result.FAILED)
        return UNSUPPORTED

    def _request_capabilities(self, link: Link, msg) -> Reply:
        version = self._telemetry.build(MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION, self._autopilot.snapshot())
        return Reply(profiles.Result.ACCEPTED, after=(version,))
