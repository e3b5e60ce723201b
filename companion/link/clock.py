"""The vehicle's clock, as seen from the companion: vehicle time now, and the link delay.

Telemetry is stamped with the vehicle's time since boot, but it arrives late (a
telemetry radio adds 50-300 ms) and a stamp says nothing about how late. So "how old
is this attitude?" needs the vehicle time *now*:

    vehicle_now(m) = s + rate (m - m_s) + d

``s`` the newest stamp received, at companion time ``m_s``; ``rate`` vehicle seconds
per companion second (1 on an aircraft, N for a SITL running N times faster than real
time); ``d`` the one-way link delay. ``d`` and ``rate`` come from TIMESYNC round trips
(MAVLink's clock protocol, answered by ArduPilot and PX4 with their boot time in ns):
sent at companion time m1, answered with vehicle time v, received at m2. The fastest
recent trip gives d = rate (m2 - m1) / 2 (exact when both directions are alike; a
telemetry-only delay is under-estimated by half); ``rate`` is the least-squares slope of
v against (m1 + m2) / 2. Anchoring on the newest stamp rather than on an old round trip
keeps a small rate error from growing: the stamp is at most a telemetry period old
while the link lives, and when the link dies every age grows at once, as it should.
Without TIMESYNC answers d = 0 and rate = 1 (ages are then at least right relative to
each other). A TIMESYNC answer is also a stamp (the vehicle read its clock, the answer
came one way back), and a stamp equal to the newest re-anchors it: while the vehicle's
clock stands still (``sitl serve --hold-until-camera`` before the camera connects, a
lockstep pause) the answers keep saying so, and vehicle time runs on at most one
TIMESYNC period past it instead of with the companion's clock.

Pure: the caller passes the companion's monotonic times.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

WINDOW = 16
"""Round trips kept (at the TIMESYNC rate of the link backend, a few seconds)."""
MIN_TRIPS = 3
"""Round trips needed before the rate is fitted."""


@dataclass(frozen=True, slots=True)
class RoundTrip:
    """One answered TIMESYNC."""

    mid_monotonic_s: float
    """Companion time half-way between request and answer."""
    vehicle_s: float
    """The vehicle time in the answer."""
    round_trip_s: float
    """Request to answer, companion time."""


class VehicleClock:
    """Vehicle time from the companion's monotonic clock (module docstring)."""

    def __init__(self) -> None:
        self._trips: collections.deque[RoundTrip] = collections.deque(maxlen=WINDOW)
        self._rate = 1.0
        self._newest_stamp_s: float | None = None
        self._newest_stamp_monotonic_s: float | None = None

    @property
    def rate(self) -> float:
        """Vehicle seconds per companion second (1 in real time)."""
        return self._rate

    def reset(self) -> None:
        """A new vehicle clock (reboot): forget everything."""
        self._trips.clear()
        self._rate = 1.0
        self._newest_stamp_s = self._newest_stamp_monotonic_s = None

    def on_round_trip(self, sent_monotonic_s: float, received_monotonic_s: float, vehicle_s: float) -> None:
        """One TIMESYNC answer. Ignored if not finite or out of order."""
        rtt = received_monotonic_s - sent_monotonic_s
        if not (math.isfinite(vehicle_s) and math.isfinite(rtt) and rtt >= 0.0):
            return
        self._trips.append(RoundTrip(sent_monotonic_s + 0.5 * rtt, vehicle_s, rtt))
        self._fit_rate()
        self.on_stamp(received_monotonic_s, vehicle_s)  # read by the vehicle, then one way back: a stamp

    def on_stamp(self, received_monotonic_s: float, vehicle_s: float) -> None:
        """A telemetry stamp received at this companion time. One equal to the newest
        re-anchors it: the vehicle's clock is stopped (a SITL held until the camera
        connects, or paused), and vehicle time does not run on past what it says."""
        if self._newest_stamp_s is None or vehicle_s >= self._newest_stamp_s:
            self._newest_stamp_s = vehicle_s
            self._newest_stamp_monotonic_s = received_monotonic_s

    def now_s(self, monotonic_s: float) -> float | None:
        """Vehicle time at this companion time; None before any stamp."""
        if self._newest_stamp_s is None or self._newest_stamp_monotonic_s is None:
            return None
        since = max(0.0, monotonic_s - self._newest_stamp_monotonic_s)
        return self._newest_stamp_s + self._rate * since + (self.link_delay_s() or 0.0)

    def link_delay_s(self) -> float | None:
        """Half the fastest recent round trip, in vehicle seconds; None without answers."""
        if not self._trips:
            return None
        return 0.5 * self._rate * min(trip.round_trip_s for trip in self._trips)

    def _fit_rate(self) -> None:
        trips = self._trips
        if len(trips) < MIN_TRIPS:
            return
        ms = [t.mid_monotonic_s for t in trips]
        vs = [t.vehicle_s for t in trips]
        m0, v0 = sum(ms) / len(ms), sum(vs) / len(vs)
        sxx = sum((m - m0) ** 2 for m in ms)
        if sxx < 0.25:  # trips spread over well under a second: too short for a slope
            return
        rate = sum((m - m0) * (v - v0) for m, v in zip(ms, vs, strict=True)) / sxx
        if math.isfinite(rate) and rate > 0.0:
            self._rate = rate
