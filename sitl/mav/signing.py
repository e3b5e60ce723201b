"""The vehicle's MAVLink 2 signing, a service of sitl.mav.endpoint: ``sitl serve
--signing-key FILE`` and SETUP_SIGNING.

The key file, pymavlink's signing and the refusal counts are companion.signing's (the
same rules on both ends); this is what the vehicle adds, as ArduPilot does it
(libraries/GCS_MAVLink/GCS_Signing.cpp):

* One key for every link (each its own link id, its index), set at start from
  ``--signing-key`` or later by SETUP_SIGNING. Once a key is set, every message the
  vehicle sends is signed, and what it receives unsigned or signed otherwise is refused
  before it is read, except RADIO_STATUS and RADIO (companion.signing.ACCEPT_UNSIGNED).
* SETUP_SIGNING sets the key (and timestamp) on every link at once; an all-zero key
  with a zero timestamp turns signing off. On a link without signing anyone may send
  it; once signing is on it must itself be signed with the key in force (an unsigned
  or forged one is refused and counted like any other message). ArduPilot answers
  nothing when it takes the key; it refuses SETUP_SIGNING while armed ("ERROR: Won't
  setup signing when armed"). The SITL's aircraft is armed and airborne from t = 0 and
  cannot be disarmed, so the SITL takes the key anyway and says, in a STATUSTEXT, that
  ArduPilot would not: on a real aircraft, set the key up on the ground.
* The key lives in memory (the SITL has no parameter storage): a restarted SITL is
  signed again only by ``--signing-key``. The signing timestamp starts from, and keeps
  up with, the wall clock (companion.signing.keep_up), as ArduPilot's does with GPS time;
  a SETUP_SIGNING's initial_timestamp only moves it forward.
* The refusals, by reason, are reported by STATUSTEXT (WARNING) when they change, at
  most every companion.signing.REPORT_PERIOD_S of wall clock, in the SITL's log and
  events, and in sitl.json (``signing``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from companion.signing import Refusals, disable, enable, keep_up, wall_clock_timestamp
from sitl import profiles
from sitl.mav.link import addressed_to_us

if TYPE_CHECKING:
    from sitl.mav.endpoint import MavlinkEndpoint


class Signing:
    """Signing on every link of ``endpoint``, from the start with ``key`` (None:
    unsigned until a SETUP_SIGNING). The links count what they refuse in
    :attr:`refusals` (each link's ``refusals``)."""

    messages = ("SETUP_SIGNING",)

    def __init__(self, endpoint: MavlinkEndpoint, key: bytes | None):
        self._links = endpoint.links
        self._say = endpoint.autopilot.say
        self.refusals = Refusals()
        self.setups = 0
        """SETUP_SIGNING messages taken."""
        for link in self._links:
            link.refusals = self.refusals
        if key is not None:
            self._set(key, wall_clock_timestamp())

    @property
    def key(self) -> bytes | None:
        return self._links[0].conn.mav.signing.secret_key if self._links else None

    def _set(self, key: bytes, timestamp: int) -> None:
        for link_id, link in enumerate(self._links):
            enable(link.conn, key, link_id, timestamp)

    def handle(self, link, msg) -> None:
        """SETUP_SIGNING (it got here: unsigned on an unsigned link, or signed with the
        key in force)."""
        if not addressed_to_us(msg):
            return
        key = bytes(msg.secret_key)
        self.setups += 1
        if not any(key) and msg.initial_timestamp == 0:
            for each in self._links:
                disable(each.conn)
            self._say(profiles.Severity.INFO, "Signing disabled by SETUP_SIGNING")
            return
        current = max(each.conn.mav.signing.timestamp for each in self._links)  # 0 unsigned
        self._set(key, max(int(msg.initial_timestamp), wall_clock_timestamp(), current))
        self._say(profiles.Severity.INFO, "Signing key set (ArduPilot refuses SETUP_SIGNING armed)")

    def tick(self) -> None:
        """After each read of the links: timestamps kept up with the wall clock, the
        refusal counts as a STATUSTEXT when they changed (rate limited)."""
        for link in self._links:
            keep_up(link.conn.mav)
        text = self.refusals.report()
        if text is not None:
            self._say(profiles.Severity.WARNING, text)

    def record(self) -> dict:
        """For sitl.json."""
        return {"active": self.key is not None, "setups": self.setups, "refused": self.refusals.as_dict()}
