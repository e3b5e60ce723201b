"""What the vehicle reported, as the app reads it: :class:`VehicleTelemetry`.

Everything stamped is on the vehicle's clock: ``time_s`` values are the vehicle's
time_boot_ms / 1000, never the companion's wall clock. Link health (how long since the
last HEARTBEAT) is the one thing measured on the companion's monotonic clock, because
a dead link stops the vehicle clock too. The parts: :class:`VehicleStatus` (mode, link
health, mission progress, home), the motion state (companion.link.motion, on the
histories of companion.link.history), the rules for clock jumps, staleness and rates
(companion.link.freshness), the clock estimate (companion.link.clock), and here the RC
channels and the waits on vehicle time.
"""

from __future__ import annotations

import asyncio
import math
import time

from companion.link.clock import VehicleClock
from companion.link.freshness import ClockJumpGuard, RateMeter, Stale, Verdict
from companion.link.history import MAX_POSITION_M, MAX_SPEED_M_S, Attitude, AttitudeSample, PositionSample
from companion.link.motion import MotionState
from companion.messages import VehicleState
from companion.mission import Home


class RcChannels:
    """The newest RC_CHANNELS: (vehicle time, the channels' pulses, us)."""

    def __init__(self) -> None:
        self._newest: tuple[float, tuple[int, ...]] | None = None

    def update(self, time_s: float, pulses_us: tuple[int, ...]) -> bool:
        """Keep it; False for a duplicate or a late, reordered one."""
        if self._newest is not None and time_s <= self._newest[0]:
            return False
        self._newest = (time_s, pulses_us)
        return True

    @property
    def heard(self) -> bool:
        return self._newest is not None

    def channel_us(self, channel: int, now_s: float, max_age_s: float) -> int | None:
        """RC ``channel`` (1-based) at vehicle time ``now_s`` from an RC_CHANNELS at most
        ``max_age_s`` old; None if there is none, or the receiver does not report it."""
        if self._newest is None or now_s - self._newest[0] > max_age_s or not 1 <= channel <= len(self._newest[1]):
            return None
        pulse = self._newest[1][channel - 1]
        return None if pulse in (0, 0xFFFF) else pulse


class TimeWaiters:
    """Tasks waiting for the vehicle clock to reach a time."""

    def __init__(self) -> None:
        self._waiting: list[tuple[float, asyncio.Future]] = []

    def advance(self, time_s: float) -> None:
        """The vehicle clock reached ``time_s``: wake those waiting for it."""
        if self._waiting:
            still = []
            for target, fut in self._waiting:
                if time_s >= target - 1e-9:
                    if not fut.done():
                        fut.set_result(None)
                else:
                    still.append((target, fut))
            self._waiting = still

    async def wait(self, time_s: float, timeout_s: float) -> bool:
        fut = asyncio.get_running_loop().create_future()
        self._waiting.append((time_s, fut))
        try:
            await asyncio.wait_for(fut, timeout_s)
            return True
        except TimeoutError:
            return False
        finally:
            self._waiting = [(t, f) for t, f in self._waiting if f is not fut]


class VehicleStatus:
    """What the vehicle says of itself without a time stamp: its autopilot and mode, the
    link's health (on the companion's monotonic clock: a dead link stops the vehicle
    clock too), the mission's progress and home. :class:`VehicleTelemetry` adds the
    time-stamped samples.

    ``changed`` is set on every update, so tasks can wait for news instead of polling.
    """

    def __init__(self) -> None:
        self.autopilot: str | None = None
        """"ardupilot" or "px4", from the first autopilot HEARTBEAT."""
        self.mode: str | None = None
        self.last_heartbeat_monotonic: float | None = None
        self.last_message_monotonic: float | None = None
        """Companion time of the newest message of any kind from the vehicle."""
        self.rejected_samples = 0
        """Samples refused as implausible (NaN, out of range, out of order, a clock jump)."""
        self.mission_seq: int | None = None
        """MISSION_CURRENT.seq: the autopilot's current mission item."""
        self.mission_total: int | None = None
        """MISSION_CURRENT.total: its items, ArduPilot's home left out (0: not reported)."""
        self.mission_reached_seq: int | None = None
        """MISSION_ITEM_REACHED.seq: the last mission item the autopilot reached."""
        self.home: Home | None = None
        """HOME_POSITION: where the downloaded mission's latitudes and longitudes are placed."""
        self.changed = asyncio.Event()

    def on_message(self) -> None:
        """Any message from the vehicle: the link is alive."""
        self.last_message_monotonic = time.monotonic()

    def _news(self) -> None:
        self.on_message()
        self.changed.set()

    def on_heartbeat(self, mode: str) -> None:
        self.mode = mode
        self.last_heartbeat_monotonic = time.monotonic()
        self._news()

    def on_mission_current(self, seq: int, total: int) -> None:
        self.mission_seq, self.mission_total = seq, total
        self._news()

    def on_mission_reached(self, seq: int) -> None:
        self.mission_reached_seq = seq
        self._news()

    def on_home(self, home: Home) -> None:
        if math.isfinite(home.lat_deg) and math.isfinite(home.lon_deg) and abs(home.lat_deg) <= 90.0 and (
                abs(home.lon_deg) <= 180.0 and max(abs(home.north_m), abs(home.east_m)) <= MAX_POSITION_M):
            self.home = home
        else:
            self.rejected_samples += 1

    def heartbeat_age_s(self) -> float | None:
        """Companion seconds since the last HEARTBEAT (the mode's age)."""
        return None if self.last_heartbeat_monotonic is None else time.monotonic() - self.last_heartbeat_monotonic

    def link_age_s(self) -> float | None:
        """Companion seconds since the last message of any kind: the link's health."""
        return None if self.last_message_monotonic is None else time.monotonic() - self.last_message_monotonic


class VehicleTelemetry(VehicleStatus):
    """What the vehicle reported, kept by the backend's receive task, with its age.

    Time-stamped samples are judged here (plausible values, one vehicle clock: a new
    clock forgets the old one's samples) and kept in a companion.link.motion.MotionState,
    which gives the state now or at a frame's capture time (:meth:`attitude_at`) and
    refuses a state any part of which is older than the caller allows (:meth:`state`).
    The vehicle time now is estimated by companion.link.clock (:meth:`now_s`).
    """

    def __init__(self) -> None:
        super().__init__()
        self.time_s: float | None = None
        """Newest vehicle time seen in any time-stamped message."""
        self.clock = VehicleClock()
        self._motion = MotionState()
        self._rc = RcChannels()
        self._rates = RateMeter()
        self._guard = ClockJumpGuard()
        self._waiters = TimeWaiters()

    # -- updates from the backend --------------------------------------------------

    def on_timesync(self, sent_monotonic_s: float, received_monotonic_s: float, vehicle_s: float) -> None:
        if self._plausible_time(vehicle_s):
            self.clock.on_round_trip(sent_monotonic_s, received_monotonic_s, vehicle_s)

    def _plausible_time(self, time_s: float) -> bool:
        """companion.link.freshness.ClockJumpGuard; on a new clock, everything is forgotten."""
        verdict = self._guard.judge(time_s, self.time_s)
        if verdict is Verdict.NEW_CLOCK:
            self.time_s = None  # a new clock: start over
            self._motion.clear()
            self._rates.clear()
            self.clock.reset()
        return verdict is not Verdict.REFUSED

    def on_time(self, time_s: float) -> None:
        if not self._plausible_time(time_s):
            self.rejected_samples += 1
            return
        self.on_message()
        self.clock.on_stamp(time.monotonic(), time_s)
        if self.time_s is None or time_s > self.time_s:
            self.time_s = time_s
            self._waiters.advance(time_s)
        self.changed.set()

    def _stamped(self, name: str, time_s: float, kept: bool) -> bool:
        """A time-stamped sample ``kept`` (or refused and counted): its rate and the clock."""
        if not kept:
            self.rejected_samples += 1
            return False
        self._rates.stamp(name, time_s)
        self.on_time(time_s)
        return True

    def on_attitude(self, sample: AttitudeSample) -> bool:
        """Store one attitude sample; False (and counted) if it is not plausible."""
        kept = sample.plausible() and self._plausible_time(sample.time_s) and self._motion.add_attitude(sample)
        return self._stamped("ATTITUDE", sample.time_s, kept)

    def on_position(self, sample: PositionSample) -> bool:
        kept = sample.plausible() and self._plausible_time(sample.time_s) and self._motion.add_position(sample)
        return self._stamped("LOCAL_POSITION_NED", sample.time_s, kept)

    def on_airspeed(self, airspeed_m_s: float) -> bool:
        if not (math.isfinite(airspeed_m_s) and 0.0 <= airspeed_m_s < MAX_SPEED_M_S) or self.time_s is None:
            self.rejected_samples += 1
            return False
        self._motion.set_airspeed(self.time_s, airspeed_m_s)
        self._rates.stamp("VFR_HUD", self.time_s)
        self._news()
        return True

    def on_rc_channels(self, time_s: float, pulses_us: tuple[int, ...]) -> bool:
        """One RC_CHANNELS: the first ``chancount`` channels' pulses (0 or UINT16_MAX: unused)."""
        kept = self._plausible_time(time_s) and self._rc.update(time_s, pulses_us)
        return self._stamped("RC_CHANNELS", time_s, kept)

    # -- what the app reads --------------------------------------------------------

    @property
    def rc_heard(self) -> bool:
        """An RC_CHANNELS has come (since the vehicle clock started)."""
        return self._rc.heard

    def rc_channel_us(self, channel: int, now_s: float, max_age_s: float) -> int | None:
        """:meth:`RcChannels.channel_us`."""
        return self._rc.channel_us(channel, now_s, max_age_s)

    def now_s(self) -> float | None:
        """The vehicle time now (estimated: companion.link.clock); None before any stamp."""
        return self.clock.now_s(time.monotonic())

    def measured_rate_hz(self, name: str) -> float:
        """Samples per vehicle second of ATTITUDE, LOCAL_POSITION_NED, VFR_HUD or RC_CHANNELS over the
        last :data:`~companion.link.freshness.RATE_WINDOW_S` before the newest one (0 when none)."""
        return self._rates.rate_hz(name, self.time_s)

    def ages_s(self, now_s: float) -> dict[str, float | None]:
        """:meth:`companion.link.motion.MotionState.ages_s`."""
        return self._motion.ages_s(now_s)

    def state(self, now_s: float, max_age_s: float, max_airspeed_age_s: float | None = None) -> VehicleState | Stale:
        """:meth:`companion.link.motion.MotionState.state`: the newest state, or why it is stale."""
        return self._motion.state(now_s, max_age_s, max_airspeed_age_s)

    def state_at(self, time_s: float, max_extrapolation_s: float, max_age_s: float) -> VehicleState | None:
        """:meth:`companion.link.motion.MotionState.state_at`: the state at a frame's capture time."""
        return self._motion.state_at(time_s, max_extrapolation_s, max_age_s)

    def attitude_at(self, time_s: float, max_extrapolation_s: float, max_gap_s: float) -> Attitude | None:
        """:meth:`companion.link.history.AttitudeHistory.at`."""
        return self._motion.attitude_at(time_s, max_extrapolation_s, max_gap_s)

    def newest_attitude_s(self) -> float | None:
        return self._motion.newest_attitude_s()

    async def wait_time(self, time_s: float, timeout_s: float) -> bool:
        """Wait until the vehicle clock reaches ``time_s``; False on timeout."""
        if self.time_s is not None and self.time_s >= time_s - 1e-9:
            return True
        return await self._waiters.wait(time_s, timeout_s)
