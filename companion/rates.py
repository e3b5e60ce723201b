"""The telemetry streams the companion flies on: asked for once, then kept.

At start the companion asks for ATTITUDE, LOCAL_POSITION_NED and VFR_HUD (and
RC_CHANNELS with an avoidance switch, ``link.avoidance_switch_channel``) at the
``link`` section's rates; a refused rate is retried at half the rate, down to the least
it can fly on (attitude samples at most half ``link.max_attitude_gap_ms`` apart,
position and airspeed twice per allowed age); below that it does not fly and says so
(:class:`~companion.link.base.LinkError`, exit status 1).

The link is shared (a ground station's REQUEST_DATA_STREAM replaces the rates this
companion asked for on ArduPilot): a stream arriving below ``link.min_rate_fraction``
of the accepted rate is asked for again, at most every ``link.rate_retry_s`` of
vehicle time, and said.
"""

from __future__ import annotations

from collections.abc import Callable

from companion.config import Link
from companion.link.base import LinkError, VehicleLink

COMMAND_TIMEOUT_S = 1.5
"""How long a rate request waits for the vehicle's answer (retries included), s."""


class RateKeeper:
    """Negotiates the streams (:meth:`negotiate`) and keeps them (:meth:`check`)."""

    def __init__(self, link: VehicleLink, lk: Link, event: Callable[[str], None]) -> None:
        self._link = link
        self._lk = lk
        self._event = event
        self.rates_hz: dict[str, float] = {}
        """Message rates the vehicle accepted, Hz."""
        self._asked_s: dict[str, float] = {}

    async def negotiate(self) -> None:
        lk = self._lk
        wanted = {  # name: (asked, least usable)
            "ATTITUDE": (lk.attitude_rate_hz, 2.0 / lk.max_attitude_gap_s),
            "LOCAL_POSITION_NED": (lk.position_rate_hz, 2.0 / lk.max_telemetry_age_s),
            "VFR_HUD": (lk.airspeed_rate_hz, 2.0 / lk.max_airspeed_age_s),
        }
        if lk.avoidance_switch_channel:  # the switch read at least once per link timeout
            wanted["RC_CHANNELS"] = (lk.rc_channels_rate_hz, 2.0 / lk.link_timeout_s)
        for name, (asked, least) in wanted.items():
            self.rates_hz[name] = await self._negotiate(name, asked, min(asked, least))
            self._asked_s[name] = self._link.telemetry.time_s or 0.0

    async def _negotiate(self, name: str, asked_hz: float, least_hz: float) -> float:
        """The highest rate from ``asked_hz`` down (halving) that the vehicle accepts;
        :class:`LinkError` if none down to ``least_hz`` is."""
        hz = asked_hz
        refusals: list[str] = []
        while hz >= least_hz - 1e-9:
            why = await self._link.request_rate(name, hz, COMMAND_TIMEOUT_S)
            if why is None:
                if refusals:
                    self._event(f"link: {name} at {hz:g} Hz accepted after refusals ({'; '.join(refusals)})")
                return hz
            refusals.append(f"{hz:g} Hz: {why}")
            hz /= 2.0
        raise LinkError(f"the vehicle refused {name} at every rate from {asked_hz:g} down to {least_hz:g} Hz "
                        f"({'; '.join(refusals)}); the companion cannot fly on less")

    async def check(self) -> None:
        """Ask again for every stream arriving too slowly (not while the link is down)."""
        tel, lk = self._link.telemetry, self._lk
        now = tel.time_s
        link_age = tel.link_age_s()
        if now is None or link_age is None or link_age > lk.link_timeout_s:
            return
        for name, rate in self.rates_hz.items():
            measured = tel.measured_rate_hz(name)
            since = now - self._asked_s[name]  # negative after a vehicle reboot: due at once
            if measured >= lk.min_rate_fraction * rate or 0.0 <= since < lk.rate_retry_s:
                continue
            self._asked_s[name] = now
            self._event(f"link: {name} arrives at {measured:.0f} Hz, below the {rate:g} Hz the vehicle accepted "
                        "(another client changed the link's rates, or the vehicle restarted): asking again")
            why = await self._link.request_rate(name, rate, COMMAND_TIMEOUT_S)
            if why is not None:
                self._event(f"link: {name} at {rate:g} Hz not confirmed ({why}); will ask again")
