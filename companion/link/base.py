"""The one interface the app flies through, whatever talks MAVLink underneath.

A backend (pymavlink: companion.link.mavlink; MAVSDK: companion.link.mavsdk_backend)
fills a :class:`VehicleTelemetry` from what the vehicle sends and carries out the few
things the app asks: wait for the vehicle, set message rates, read a parameter,
change mode, send attitude targets, send the companion's heartbeat.

Everything here is on the vehicle's clock: ``time_s`` values are the vehicle's
time_boot_ms / 1000, never the companion's wall clock. Link health (how long since the
last HEARTBEAT) is the one thing measured on the companion's monotonic clock, because
a dead link stops the vehicle clock too.
"""

from __future__ import annotations

import abc
import asyncio
import collections
import math
import time
from dataclasses import dataclass

from companion.messages import VehicleState

CONTROL_MODE = {"ardupilot": "GUIDED", "px4": "OFFBOARD"}
"""The mode in which each autopilot flies the companion's attitude targets."""
LOITER_MODE = {"ardupilot": "LOITER", "px4": "LOITER"}
RTL_MODE = {"ardupilot": "RTL", "px4": "RTL"}
ROLL_LIMIT_PARAM = {"ardupilot": "ROLL_LIMIT_DEG", "px4": "FW_R_LIM"}
ATTITUDE_HISTORY_S = 2.0
"""Attitude samples kept for interpolation to a frame's capture time."""
MAX_EXTRAPOLATION_S = 0.1
"""Beyond the newest attitude sample, extrapolate with its rates this far at most."""
MAX_TIME_JUMP_S = 5.0
TIME_JUMP_CONFIRMATIONS = 5
MAX_POSITION_M = 1.0e6
"""A local position farther than this from home is not believed (the flat-earth frame
would be meaningless there anyway)."""


class LinkError(Exception):
    """The vehicle could not be reached or refused what the app needs; str() says which."""


@dataclass(frozen=True, slots=True)
class AttitudeTarget:
    """One SET_ATTITUDE_TARGET (STYLE rule 7: None = not commanded).

    Against ArduPlane only ``roll_rad`` is commanded (type_mask 198): its TECS holds
    altitude and airspeed. Against PX4 OFFBOARD attitude mode, pitch and thrust are
    commanded too (type_mask 7) and must both be given.
    """

    time_s: float
    """Vehicle time of the state the target was computed from."""
    roll_rad: float
    pitch_rad: float | None = None
    thrust: float | None = None
    """In [0, 1]."""
    yaw_rad: float = 0.0
    """Only carried in the quaternion: fixed-wing autopilots coordinate yaw themselves."""


@dataclass(frozen=True, slots=True)
class AttitudeSample:
    time_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float
    pitch_rate_rad_s: float


class VehicleTelemetry:
    """The latest of what the vehicle reported, kept by the backend's receive task.

    ``changed`` is set on every update, so tasks can wait for news instead of polling.
    """

    def __init__(self):
        self.autopilot: str | None = None
        """"ardupilot" or "px4", from the first autopilot HEARTBEAT."""
        self.mode: str | None = None
        self.time_s: float | None = None
        """Newest vehicle time seen in any time-stamped message."""
        self.last_heartbeat_monotonic: float | None = None
        self._attitude: collections.deque[AttitudeSample] = collections.deque()
        self._position: tuple[float, float, float, float] | None = None
        self.airspeed_m_s: float | None = None
        self.rejected_samples = 0
        """Samples refused as implausible (NaN, out of range, a clock jump)."""
        self._jump_candidates: list[float] = []
        self.changed = asyncio.Event()
        self._time_waiters: list[tuple[float, asyncio.Future]] = []

    # -- updates from the backend --------------------------------------------------

    def on_heartbeat(self, mode: str) -> None:
        self.mode = mode
        self.last_heartbeat_monotonic = time.monotonic()
        self.changed.set()

    def _plausible_time(self, time_s: float) -> bool:
        """A vehicle clock does not jump: a time more than MAX_TIME_JUMP_S away from the
        current one is refused, unless TIME_JUMP_CONFIRMATIONS consecutive samples agree
        on the new clock (the vehicle rebooted, or this companion started late)."""
        if not math.isfinite(time_s):
            return False
        if self.time_s is None or -MAX_TIME_JUMP_S <= time_s - self.time_s <= MAX_TIME_JUMP_S:
            self._jump_candidates.clear()
            return True
        self._jump_candidates.append(time_s)
        recent = self._jump_candidates[-TIME_JUMP_CONFIRMATIONS:]
        if len(recent) == TIME_JUMP_CONFIRMATIONS and max(recent) - min(recent) < MAX_TIME_JUMP_S:
            self._jump_candidates.clear()
            self.time_s = None  # a new clock: start over
            self._attitude.clear()
            return True
        return False

    def on_time(self, time_s: float) -> None:
        if not self._plausible_time(time_s):
            self.rejected_samples += 1
            return
        if self.time_s is None or time_s > self.time_s:
            self.time_s = time_s
            if self._time_waiters:
                still = []
                for target, fut in self._time_waiters:
                    if time_s >= target - 1e-9:
                        if not fut.done():
                            fut.set_result(None)
                    else:
                        still.append((target, fut))
                self._time_waiters = still
        self.changed.set()

    def on_attitude(self, sample: AttitudeSample) -> bool:
        """Store one attitude sample; False (and counted) if it is not plausible."""
        values = (sample.time_s, sample.roll_rad, sample.pitch_rad, sample.yaw_rad, sample.roll_rate_rad_s,
                  sample.pitch_rate_rad_s)
        if not all(math.isfinite(v) for v in values) or max(abs(sample.roll_rad), abs(sample.pitch_rad),
                                                           abs(sample.yaw_rad)) > math.pi + 1e-3 or (
                not self._plausible_time(sample.time_s)):
            self.rejected_samples += 1
            return False
        hist = self._attitude
        if hist and sample.time_s < hist[-1].time_s:
            self.rejected_samples += 1
            return False
        hist.append(sample)
        while hist and hist[0].time_s < sample.time_s - ATTITUDE_HISTORY_S:
            hist.popleft()
        self.on_time(sample.time_s)
        return True

    def on_position(self, time_s: float, north_m: float, east_m: float, altitude_m: float) -> bool:
        if not all(math.isfinite(v) for v in (time_s, north_m, east_m, altitude_m)) or (
                max(abs(north_m), abs(east_m), abs(altitude_m)) > MAX_POSITION_M):
            self.rejected_samples += 1
            return False
        self._position = (time_s, north_m, east_m, altitude_m)
        self.on_time(time_s)
        return True

    def on_airspeed(self, airspeed_m_s: float) -> bool:
        if not (math.isfinite(airspeed_m_s) and 0.0 <= airspeed_m_s < 1000.0):
            self.rejected_samples += 1
            return False
        self.airspeed_m_s = airspeed_m_s
        self.changed.set()
        return True

    # -- what the app reads --------------------------------------------------------

    def heartbeat_age_s(self) -> float | None:
        if self.last_heartbeat_monotonic is None:
            return None
        return time.monotonic() - self.last_heartbeat_monotonic

    def state(self) -> VehicleState | None:
        """The newest complete state (attitude + position + airspeed), or None."""
        if not self._attitude or self._position is None or self.airspeed_m_s is None:
            return None
        a = self._attitude[-1]
        _, north, east, alt = self._position
        return VehicleState(time_s=a.time_s, north_m=north, east_m=east, altitude_m=alt, heading_rad=a.yaw_rad,
                            airspeed_m_s=self.airspeed_m_s, roll_rad=a.roll_rad, pitch_rad=a.pitch_rad)

    def attitude_at(self, time_s: float) -> tuple[float, float] | None:
        """Roll and pitch at ``time_s``: interpolated between samples, or extrapolated
        with the newest sample's rates up to MAX_EXTRAPOLATION_S; None without samples."""
        hist = self._attitude
        if not hist:
            return None
        newest = hist[-1]
        if time_s >= newest.time_s:
            dt = min(time_s - newest.time_s, MAX_EXTRAPOLATION_S)
            return (newest.roll_rad + newest.roll_rate_rad_s * dt, newest.pitch_rad + newest.pitch_rate_rad_s * dt)
        if time_s <= hist[0].time_s:
            return hist[0].roll_rad, hist[0].pitch_rad
        for older, newer in zip(reversed(list(hist)[:-1]), reversed(hist)):
            if older.time_s <= time_s:
                span = newer.time_s - older.time_s
                w = 0.0 if span <= 0 else (time_s - older.time_s) / span
                return (older.roll_rad + w * (newer.roll_rad - older.roll_rad),
                        older.pitch_rad + w * (newer.pitch_rad - older.pitch_rad))
        return hist[0].roll_rad, hist[0].pitch_rad

    async def wait_time(self, time_s: float, timeout_s: float) -> bool:
        """Wait until the vehicle clock reaches ``time_s``; False on timeout."""
        if self.time_s is not None and self.time_s >= time_s - 1e-9:
            return True
        fut = asyncio.get_running_loop().create_future()
        self._time_waiters.append((time_s, fut))
        try:
            await asyncio.wait_for(fut, timeout_s)
            return True
        except TimeoutError:
            return False
        finally:
            self._time_waiters = [(t, f) for t, f in self._time_waiters if f is not fut]


class VehicleLink(abc.ABC):
    """What the app needs from a MAVLink backend."""

    def __init__(self):
        self.telemetry = VehicleTelemetry()
        self.targets_sent = 0
        """SET_ATTITUDE_TARGETs sent so far (the lockstep GRANT reports it)."""
        self.on_text = lambda severity, text: None
        """Called with each STATUSTEXT from the vehicle (severity, text)."""

    @abc.abstractmethod
    async def run(self) -> None:
        """The receive task: fill :attr:`telemetry` until cancelled."""

    @abc.abstractmethod
    async def wait_vehicle(self, timeout_s: float) -> str:
        """Wait for the autopilot's first HEARTBEAT; returns "ardupilot" or "px4".
        Raises :class:`LinkError` on timeout or an autopilot this app cannot fly."""

    @abc.abstractmethod
    async def send_heartbeat(self) -> None:
        """The companion's own HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER)."""

    @abc.abstractmethod
    async def request_rates(self, rates_hz: dict[str, float], timeout_s: float) -> list[str]:
        """Ask for message rates (by MAVLink message name); returns the refusals, as text."""

    @abc.abstractmethod
    async def read_param(self, name: str, timeout_s: float) -> float | None:
        """A parameter's value, or None if the vehicle did not answer."""

    @abc.abstractmethod
    async def set_mode(self, mode: str, timeout_s: float) -> tuple[bool, str]:
        """Change mode by name (GUIDED, OFFBOARD, LOITER, RTL); (accepted, why not)."""

    @abc.abstractmethod
    async def send_target(self, target: AttitudeTarget) -> None:
        """Send one attitude target; counts it in :attr:`targets_sent`."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release the connection."""
