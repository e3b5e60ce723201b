"""RC_CHANNELS_OVERRIDE: a ground station's sticks and switches (sitl.rc keeps the channels).

ArduPilot (GCS_MAVLINK::handle_rc_channels_override) obeys only the system SYSID_MYGCS
(255 by default) and drops anyone else's override without a word; the SITL drops it
too but says why once per sender (STATUSTEXT), as it explains every refusal. The
channel rules, RC_OVERRIDE_TIME and the flight-mode switch are sitl.rc's. PX4 turns
an override into manual-control input through its RC mapping, which has no flight-mode
channel by default; that path is not simulated: the PX4 profile streams its radio's
channels and says, once, that overrides are ignored.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sitl import profiles
from sitl.mav.link import Link, addressed_to_us

if TYPE_CHECKING:
    from sitl.mav.endpoint import MavlinkEndpoint

CHANNEL_FIELDS = tuple(f"chan{i}_raw" for i in range(1, 19))
"""RC_CHANNELS_OVERRIDE's channel fields (9-18 are MAVLink 2 extensions: 0 if absent)."""


class RcOverrides:
    messages = ("RC_CHANNELS_OVERRIDE",)

    def __init__(self, endpoint: MavlinkEndpoint):
        self._autopilot = endpoint.autopilot
        self._refused_said: set[int] = set()
        self.accepted = 0
        """Overrides obeyed."""

    def handle(self, link: Link, msg) -> None:
        autopilot = self._autopilot
        if not addressed_to_us(msg):
            return
        sender = msg.get_srcSystem()
        if autopilot.profile is not profiles.ARDUPILOT:
            self._say_once(sender, "RC_CHANNELS_OVERRIDE ignored: PX4's manual-control input is not simulated")
            return
        gcs = int(autopilot.params.value("SYSID_MYGCS"))
        if sender != gcs:
            self._say_once(sender, f"RC_CHANNELS_OVERRIDE from system {sender} ignored: only SYSID_MYGCS "
                                   f"({gcs}) is obeyed")
            return
        autopilot.radio.override([int(getattr(msg, name, 0)) for name in CHANNEL_FIELDS])
        self.accepted += 1

    def _say_once(self, sender: int, text: str) -> None:
        if sender not in self._refused_said:
            self._refused_said.add(sender)
            self._autopilot.say(profiles.Severity.WARNING, text)
