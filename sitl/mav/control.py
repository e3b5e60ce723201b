"""What an offboard computer flies and times the vehicle by: SET_ATTITUDE_TARGET, TIMESYNC.

SET_ATTITUDE_TARGET goes to the autopilot (sitl.autopilot: each profile's rules); every
one received is counted, addressed to this vehicle or not, because lockstep waits for
the number the companion says it sent (companion.link.framing). TIMESYNC requests
(tc1 = 0) are answered with the vehicle clock in ns.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sitl.mav.link import MAV, Link, addressed_to_us

if TYPE_CHECKING:
    from sitl.mav.endpoint import MavlinkEndpoint


class AttitudeTargets:
    messages = ("SET_ATTITUDE_TARGET",)

    def __init__(self, endpoint: MavlinkEndpoint):
        self._autopilot = endpoint.autopilot
        self.received = 0
        """SET_ATTITUDE_TARGETs that have arrived, for anyone (lockstep counts them)."""

    def handle(self, link: Link, msg) -> None:
        self.received += 1
        if addressed_to_us(msg):
            self._autopilot.control.attitude_target(msg.type_mask, tuple(msg.q), msg.thrust)


class TimeSync:
    messages = ("TIMESYNC",)

    def __init__(self, endpoint: MavlinkEndpoint):
        self._endpoint = endpoint

    def handle(self, link: Link, msg) -> None:
        if msg.tc1 == 0:
            now_ns = int(round(self._endpoint.autopilot.time_s * 1e9))
            self._endpoint.send(link, MAV.MAVLink_timesync_message(now_ns, msg.ts1))
