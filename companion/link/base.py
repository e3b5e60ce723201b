"""The one interface the app flies through, whatever talks MAVLink underneath.

A backend (pymavlink: companion.link.mavlink; MAVSDK: companion.link.mavsdk_backend)
fills a :class:`VehicleTelemetry` from what the vehicle sends and carries out the few
things the app asks: wait for the vehicle, set message rates, read a parameter,
change mode, send attitude targets, send the companion's heartbeat and what a ground
station sees of it (STATUSTEXT, NAMED_VALUE_FLOAT: companion.ground).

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

from companion.attitude import euler_rates_from_body
from companion.guidance import wrap_pi
from companion.link.clock import VehicleClock
from companion.messages import VehicleState
from companion.mission import Home, Item
from companion.signing import Refusals

CONTROL_MODE = {"ardupilot": "GUIDED", "px4": "OFFBOARD"}
"""The mode in which each autopilot flies the companion's attitude targets."""
LOITER_MODE = {"ardupilot": "LOITER", "px4": "LOITER"}
RTL_MODE = {"ardupilot": "RTL", "px4": "RTL"}
ROLL_LIMIT_PARAM = {"ardupilot": "ROLL_LIMIT_DEG", "px4": "FW_R_LIM"}
ATTITUDE_HISTORY_S = 2.0
"""Attitude and position samples kept for interpolation to a frame's capture time, s."""
RATE_WINDOW_S = 0.5
"""Message rates are measured over this much vehicle time, s."""
MAX_SPEED_M_S = 1000.0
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
    """One ATTITUDE: Euler angles and the body rates p, q, r (as MAVLink carries them)."""

    time_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float
    """p, body axis (not the Euler rate phi_dot: companion.attitude converts)."""
    pitch_rate_rad_s: float
    """q, body axis."""
    yaw_rate_rad_s: float = 0.0
    """r, body axis."""


@dataclass(frozen=True, slots=True)
class PositionSample:
    """One LOCAL_POSITION_NED (altitude positive up)."""

    time_s: float
    north_m: float
    east_m: float
    altitude_m: float
    north_m_s: float = 0.0
    east_m_s: float = 0.0


@dataclass(frozen=True, slots=True)
class Attitude:
    """Roll, pitch and yaw at one instant (interpolated or briefly propagated)."""

    time_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class Stale:
    """Telemetry that must not be flown on, and why (names the field and its age)."""

    reason: str


class VehicleTelemetry:
    """What the vehicle reported, kept by the backend's receive task, with its age.

    Attitude and position are kept as short histories (:data:`ATTITUDE_HISTORY_S`), so
    a frame can be de-rotated with the attitude *at its capture time*: interpolated
    between the two samples that bracket it, or propagated past the newest one with the
    Euler rates (from the body rates) by a few milliseconds at most, never further
    (:meth:`attitude_at`). Every field has an age against the vehicle time now
    (:meth:`now_s`, from companion.link.clock), and :meth:`state` refuses a state any
    part of which is older than the caller allows. Airspeed (VFR_HUD has no stamp) is
    stamped with the newest vehicle time when it arrives.

    ``changed`` is set on every update, so tasks can wait for news instead of polling.
    """

    def __init__(self) -> None:
        self.autopilot: str | None = None
        """"ardupilot" or "px4", from the first autopilot HEARTBEAT."""
        self.mode: str | None = None
        self.time_s: float | None = None
        """Newest vehicle time seen in any time-stamped message."""
        self.last_heartbeat_monotonic: float | None = None
        self.last_message_monotonic: float | None = None
        """Companion time of the newest message of any kind from the vehicle."""
        self.clock = VehicleClock()
        self._attitude: collections.deque[AttitudeSample] = collections.deque()
        self._position: collections.deque[PositionSample] = collections.deque()
        self._airspeed: tuple[float, float] | None = None
        self._rc: tuple[float, tuple[int, ...]] | None = None
        """(vehicle time, the channels' pulses, us) of the newest RC_CHANNELS."""
        self._stamps: dict[str, collections.deque[float]] = {}
        self.rejected_samples = 0
        """Samples refused as implausible (NaN, out of range, out of order, a clock jump)."""
        self._jump_candidates: list[float] = []
        self.mission_seq: int | None = None
        """MISSION_CURRENT.seq: the autopilot's current mission item."""
        self.mission_total: int | None = None
        """MISSION_CURRENT.total: its items, ArduPilot's home left out (0: not reported)."""
        self.mission_reached_seq: int | None = None
        """MISSION_ITEM_REACHED.seq: the last mission item the autopilot reached."""
        self.home: Home | None = None
        """HOME_POSITION: where the downloaded mission's latitudes and longitudes are placed."""
        self.changed = asyncio.Event()
        self._time_waiters: list[tuple[float, asyncio.Future]] = []

    # -- updates from the backend --------------------------------------------------

    def on_message(self) -> None:
        """Any message from the vehicle: the link is alive."""
        self.last_message_monotonic = time.monotonic()

    def on_heartbeat(self, mode: str) -> None:
        self.mode = mode
        self.last_heartbeat_monotonic = time.monotonic()
        self.on_message()
        self.changed.set()

    def on_timesync(self, sent_monotonic_s: float, received_monotonic_s: float, vehicle_s: float) -> None:
        if self._plausible_time(vehicle_s):
            self.clock.on_round_trip(sent_monotonic_s, received_monotonic_s, vehicle_s)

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
            self._position.clear()
            self._airspeed = None
            self._stamps.clear()
            self.clock.reset()
            return True
        return False

    def on_mission_current(self, seq: int, total: int) -> None:
        self.mission_seq, self.mission_total = seq, total
        self.on_message()
        self.changed.set()

    def on_mission_reached(self, seq: int) -> None:
        self.mission_reached_seq = seq
        self.on_message()
        self.changed.set()

    def on_home(self, home: Home) -> None:
        if math.isfinite(home.lat_deg) and math.isfinite(home.lon_deg) and abs(home.lat_deg) <= 90.0 and (
                abs(home.lon_deg) <= 180.0 and max(abs(home.north_m), abs(home.east_m)) <= MAX_POSITION_M):
            self.home = home
        else:
            self.rejected_samples += 1

    def on_time(self, time_s: float) -> None:
        if not self._plausible_time(time_s):
            self.rejected_samples += 1
            return
        self.on_message()
        self.clock.on_stamp(time.monotonic(), time_s)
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

    def _stamp(self, name: str, time_s: float) -> None:
        stamps = self._stamps.setdefault(name, collections.deque())
        stamps.append(time_s)
        while stamps and stamps[0] < time_s - RATE_WINDOW_S:
            stamps.popleft()

    def on_attitude(self, sample: AttitudeSample) -> bool:
        """Store one attitude sample; False (and counted) if it is not plausible."""
        values = (sample.time_s, sample.roll_rad, sample.pitch_rad, sample.yaw_rad, sample.roll_rate_rad_s,
                  sample.pitch_rate_rad_s, sample.yaw_rate_rad_s)
        if not all(math.isfinite(v) for v in values) or max(abs(sample.roll_rad), abs(sample.pitch_rad),
                                                           abs(sample.yaw_rad)) > math.pi + 1e-3 or (
                not self._plausible_time(sample.time_s)):
            self.rejected_samples += 1
            return False
        hist = self._attitude
        if hist and sample.time_s <= hist[-1].time_s:
            self.rejected_samples += 1  # a duplicate or a late, reordered packet
            return False
        hist.append(sample)
        while hist and hist[0].time_s < sample.time_s - ATTITUDE_HISTORY_S:
            hist.popleft()
        self._stamp("ATTITUDE", sample.time_s)
        self.on_time(sample.time_s)
        return True

    def on_position(self, sample: PositionSample) -> bool:
        values = (sample.time_s, sample.north_m, sample.east_m, sample.altitude_m, sample.north_m_s, sample.east_m_s)
        if not all(math.isfinite(v) for v in values) or (
                max(abs(sample.north_m), abs(sample.east_m), abs(sample.altitude_m)) > MAX_POSITION_M) or (
                max(abs(sample.north_m_s), abs(sample.east_m_s)) > MAX_SPEED_M_S) or (
                not self._plausible_time(sample.time_s)):
            self.rejected_samples += 1
            return False
        hist = self._position
        if hist and sample.time_s <= hist[-1].time_s:
            self.rejected_samples += 1
            return False
        hist.append(sample)
        while hist and hist[0].time_s < sample.time_s - ATTITUDE_HISTORY_S:
            hist.popleft()
        self._stamp("LOCAL_POSITION_NED", sample.time_s)
        self.on_time(sample.time_s)
        return True

    def on_airspeed(self, airspeed_m_s: float) -> bool:
        if not (math.isfinite(airspeed_m_s) and 0.0 <= airspeed_m_s < MAX_SPEED_M_S) or self.time_s is None:
            self.rejected_samples += 1
            return False
        self._airspeed = (self.time_s, airspeed_m_s)
        self._stamp("VFR_HUD", self.time_s)
        self.on_message()
        self.changed.set()
        return True

    def on_rc_channels(self, time_s: float, pulses_us: tuple[int, ...]) -> bool:
        """One RC_CHANNELS: the first ``chancount`` channels' pulses (0 or UINT16_MAX: unused)."""
        if not self._plausible_time(time_s) or (self._rc is not None and time_s <= self._rc[0]):
            self.rejected_samples += 1
            return False
        self._rc = (time_s, pulses_us)
        self._stamp("RC_CHANNELS", time_s)
        self.on_time(time_s)
        return True

    # -- what the app reads --------------------------------------------------------

    @property
    def rc_heard(self) -> bool:
        """An RC_CHANNELS has come (since the vehicle clock started)."""
        return self._rc is not None

    def rc_channel_us(self, channel: int, now_s: float, max_age_s: float) -> int | None:
        """RC ``channel`` (1-based) at vehicle time ``now_s`` from an RC_CHANNELS at most
        ``max_age_s`` old; None if there is none, or the receiver does not report it."""
        if self._rc is None or now_s - self._rc[0] > max_age_s or not 1 <= channel <= len(self._rc[1]):
            return None
        pulse = self._rc[1][channel - 1]
        return None if pulse in (0, 0xFFFF) else pulse

    def heartbeat_age_s(self) -> float | None:
        """Companion seconds since the last HEARTBEAT (the mode's age)."""
        if self.last_heartbeat_monotonic is None:
            return None
        return time.monotonic() - self.last_heartbeat_monotonic

    def link_age_s(self) -> float | None:
        """Companion seconds since the last message of any kind: the link's health."""
        if self.last_message_monotonic is None:
            return None
        return time.monotonic() - self.last_message_monotonic

    def now_s(self) -> float | None:
        """The vehicle time now (estimated: companion.link.clock); None before any stamp."""
        return self.clock.now_s(time.monotonic())

    def measured_rate_hz(self, name: str) -> float:
        """Samples per vehicle second of ATTITUDE, LOCAL_POSITION_NED, VFR_HUD or RC_CHANNELS over the
        last :data:`RATE_WINDOW_S` before the newest one (0 when none)."""
        stamps = self._stamps.get(name)
        if not stamps or self.time_s is None:
            return 0.0
        return sum(1 for t in stamps if t > self.time_s - RATE_WINDOW_S) / RATE_WINDOW_S

    def ages_s(self, now_s: float) -> dict[str, float | None]:
        """Age of each part of the state at vehicle time ``now_s`` (None: never received)."""
        return {
            "attitude": now_s - self._attitude[-1].time_s if self._attitude else None,
            "position": now_s - self._position[-1].time_s if self._position else None,
            "airspeed": now_s - self._airspeed[0] if self._airspeed else None,
        }

    def state(self, now_s: float, max_age_s: float, max_airspeed_age_s: float | None = None) -> VehicleState | Stale:
        """The newest state, or :class:`Stale` naming each part older than its limit at
        vehicle time ``now_s`` (or never received): ``max_age_s`` for attitude and
        position, ``max_airspeed_age_s`` (default the same) for airspeed. Position is
        carried to the attitude's time with its velocity."""
        limits = {"attitude": max_age_s, "position": max_age_s,
                  "airspeed": max_age_s if max_airspeed_age_s is None else max_airspeed_age_s}
        problems = []
        for part, age in self.ages_s(now_s).items():
            if age is None:
                problems.append(f"no {part} yet")
            elif age > limits[part]:
                problems.append(f"{part} {age * 1000.0:.0f} ms old (limit {limits[part] * 1000.0:.0f} ms)")
        if problems:
            return Stale("stale telemetry: " + ", ".join(problems))
        a = self._attitude[-1]
        state = self._state(Attitude(a.time_s, a.roll_rad, a.pitch_rad, a.yaw_rad), max_age_s)
        return state if state is not None else Stale("stale telemetry: no position near the attitude's time")

    def state_at(self, time_s: float, max_extrapolation_s: float, max_age_s: float) -> VehicleState | None:
        """The state at ``time_s`` (a frame's capture time): attitude as
        :meth:`attitude_at`, position interpolated (or carried by its velocity at most
        ``max_age_s``); None when either is not known at that time."""
        attitude = self.attitude_at(time_s, max_extrapolation_s, max_age_s)
        return None if attitude is None else self._state(attitude, max_age_s)

    def _state(self, attitude: Attitude, max_age_s: float) -> VehicleState | None:
        position = self._position_at(attitude.time_s, max_age_s)
        if position is None or self._airspeed is None:
            return None
        north, east, alt = position
        return VehicleState(time_s=attitude.time_s, north_m=north, east_m=east, altitude_m=alt,
                            heading_rad=attitude.yaw_rad, airspeed_m_s=self._airspeed[1], roll_rad=attitude.roll_rad,
                            pitch_rad=attitude.pitch_rad)

    def _position_at(self, time_s: float, max_age_s: float) -> tuple[float, float, float] | None:
        hist = self._position
        if not hist or time_s < hist[0].time_s:
            return None
        older, newer = _bracket(hist, time_s)
        if newer is None:  # past the newest sample: carry it with its velocity
            dt = time_s - older.time_s
            if dt > max_age_s:
                return None
            return older.north_m + older.north_m_s * dt, older.east_m + older.east_m_s * dt, older.altitude_m
        w = _weight(older.time_s, newer.time_s, time_s)
        return (older.north_m + w * (newer.north_m - older.north_m), older.east_m + w * (newer.east_m - older.east_m),
                older.altitude_m + w * (newer.altitude_m - older.altitude_m))

    def attitude_at(self, time_s: float, max_extrapolation_s: float, max_gap_s: float) -> Attitude | None:
        """The attitude at ``time_s``: interpolated between the two samples around it
        when they are at most ``max_gap_s`` apart (a wider gap hides a manoeuvre), or
        propagated past the newest sample with the Euler rates (converted from the body
        rates) by at most ``max_extrapolation_s``. None otherwise: the caller waits for
        newer telemetry or drops the frame; it never guesses further."""
        hist = self._attitude
        if not hist or time_s < hist[0].time_s:
            return None
        older, newer = _bracket(hist, time_s)
        if newer is None:
            dt = time_s - older.time_s
            if dt > max_extrapolation_s:
                return None
            roll_dot, pitch_dot, yaw_dot = euler_rates_from_body(
                older.roll_rad, older.pitch_rad, older.roll_rate_rad_s, older.pitch_rate_rad_s, older.yaw_rate_rad_s)
            return Attitude(time_s, older.roll_rad + roll_dot * dt, older.pitch_rad + pitch_dot * dt,
                            wrap_pi(older.yaw_rad + yaw_dot * dt))
        if newer.time_s - older.time_s > max_gap_s:
            return None
        w = _weight(older.time_s, newer.time_s, time_s)
        return Attitude(time_s, older.roll_rad + w * (newer.roll_rad - older.roll_rad),
                        older.pitch_rad + w * (newer.pitch_rad - older.pitch_rad),
                        wrap_pi(older.yaw_rad + w * wrap_pi(newer.yaw_rad - older.yaw_rad)))

    def newest_attitude_s(self) -> float | None:
        return self._attitude[-1].time_s if self._attitude else None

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


def _bracket(hist, time_s: float):
    """(older, newer): the samples at or before and after ``time_s`` (newer None past the
    newest). ``hist`` is ordered by time and ``time_s`` is not before its first sample.
    Searched from the newest end: a frame's capture time is nearly always within the last
    few samples."""
    newer = None
    for sample in reversed(hist):
        if sample.time_s <= time_s:
            return sample, newer
        newer = sample
    return hist[0], newer


def _weight(t0: float, t1: float, t: float) -> float:
    return 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)


class VehicleLink(abc.ABC):
    """What the app needs from a MAVLink backend."""

    def __init__(self):
        self.telemetry = VehicleTelemetry()
        self.targets_sent = 0
        """SET_ATTITUDE_TARGETs sent so far (the lockstep GRANT reports it)."""
        self.on_text = lambda severity, text: None
        """Called with each STATUSTEXT from the vehicle (severity, text)."""
        self.on_note = lambda text: None
        """Called with what the link itself reports (the messages its signing refused)."""
        self.refusals: Refusals | None = None
        """A signed link's refused messages by reason (companion.signing); None: unsigned."""

    @abc.abstractmethod
    async def run(self) -> None:
        """The receive task: fill :attr:`telemetry` until cancelled."""

    @abc.abstractmethod
    def catch_up(self) -> None:
        """Handle now every message already received but not yet read. In lockstep the
        vehicle sends all of a pause's telemetry before its SYNC, so the pause is then
        acted on with all of it, whatever the two processes' scheduling (a receive task
        that has not run yet would leave the newest ATTITUDE out). Nothing to do for a
        backend that reads on its own thread (MAVSDK)."""

    @abc.abstractmethod
    async def wait_vehicle(self, timeout_s: float) -> str:
        """Wait for the autopilot's first HEARTBEAT; returns "ardupilot" or "px4".
        Raises :class:`LinkError` on timeout or an autopilot this app cannot fly."""

    @abc.abstractmethod
    async def send_heartbeat(self) -> None:
        """The companion's own HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER)."""

    @abc.abstractmethod
    async def send_statustext(self, severity: int, text: str, text_id: int, chunk_seq: int) -> None:
        """One STATUSTEXT (at most 50 ASCII characters: one chunk of a longer text, which
        companion.ground splits; ``text_id`` 0 for a text of one chunk). :class:`LinkError`
        if the backend could not send it."""

    @abc.abstractmethod
    async def send_named_float(self, time_s: float, name: str, value: float) -> None:
        """One NAMED_VALUE_FLOAT (name at most 10 characters), stamped with vehicle time
        ``time_s``; :class:`LinkError` if the backend could not send it."""

    @abc.abstractmethod
    async def send_timesync(self) -> None:
        """A TIMESYNC request; its answer feeds ``telemetry.clock``."""

    @abc.abstractmethod
    async def request_rate(self, name: str, rate_hz: float, timeout_s: float) -> str | None:
        """Ask for one message (by MAVLink name) at this rate; None if accepted, else why not."""

    @abc.abstractmethod
    async def read_param(self, name: str, timeout_s: float) -> float | None:
        """A parameter's value, or None if the vehicle did not answer."""

    @abc.abstractmethod
    async def set_mode(self, mode: str, timeout_s: float) -> tuple[bool, str]:
        """Change mode by name (GUIDED, OFFBOARD, LOITER, RTL); (accepted, why not)."""

    async def download_mission(self, timeout_s: float, attempts: int) -> tuple[list[Item], Home]:
        """The vehicle's stored mission (MISSION_REQUEST_LIST, MISSION_COUNT, then
        MISSION_REQUEST_INT -> MISSION_ITEM_INT per item, MISSION_ACK), each answer waited
        for ``timeout_s`` and asked again up to ``attempts`` times, and its HOME_POSITION.
        Raises :class:`LinkError` saying which answer never came (or what was refused),
        or that the backend has no mission protocol (the MAVSDK one)."""
        raise LinkError("this MAVLink backend does not download missions: use --backend pymavlink")

    async def set_mission_current(self, seq: int, timeout_s: float, attempts: int) -> bool:
        """MISSION_SET_CURRENT; True once MISSION_CURRENT says ``seq``."""
        raise LinkError("this MAVLink backend does not set the mission item: use --backend pymavlink")

    @abc.abstractmethod
    async def send_target(self, target: AttitudeTarget) -> None:
        """Send one attitude target; counts it in :attr:`targets_sent`."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release the connection."""
