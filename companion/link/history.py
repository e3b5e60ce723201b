"""Attitude and position as short time-indexed histories, read at any instant inside them.

A frame is de-rotated with the attitude *at its capture time*: interpolated between the
two samples that bracket it, or propagated past the newest one with the Euler rates
(from the body rates, companion.attitude) by a few milliseconds at most, never further.
Position is interpolated the same way, or carried past the newest sample by its
velocity. Pure: no clock, no I/O; :class:`companion.link.telemetry.VehicleTelemetry`
feeds and reads these.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

from companion.attitude import euler_rates_from_body
from companion.guidance import wrap_pi

ATTITUDE_HISTORY_S = 2.0
"""Attitude and position samples kept for interpolation to a frame's capture time, s."""
MAX_SPEED_M_S = 1000.0
MAX_POSITION_M = 1.0e6
"""A local position farther than this from home is not believed (the flat-earth frame
would be meaningless there anyway)."""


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

    def plausible(self) -> bool:
        """Finite, and angles within +-pi (the time is judged by the clock's rules)."""
        values = (self.time_s, self.roll_rad, self.pitch_rad, self.yaw_rad, self.roll_rate_rad_s,
                  self.pitch_rate_rad_s, self.yaw_rate_rad_s)
        return all(math.isfinite(v) for v in values) and max(
            abs(self.roll_rad), abs(self.pitch_rad), abs(self.yaw_rad)) <= math.pi + 1e-3


@dataclass(frozen=True, slots=True)
class PositionSample:
    """One LOCAL_POSITION_NED (altitude positive up)."""

    time_s: float
    north_m: float
    east_m: float
    altitude_m: float
    north_m_s: float = 0.0
    east_m_s: float = 0.0

    def plausible(self) -> bool:
        """Finite, within :data:`MAX_POSITION_M` of home and :data:`MAX_SPEED_M_S`."""
        values = (self.time_s, self.north_m, self.east_m, self.altitude_m, self.north_m_s, self.east_m_s)
        return all(math.isfinite(v) for v in values) and max(
            abs(self.north_m), abs(self.east_m), abs(self.altitude_m)) <= MAX_POSITION_M and max(
            abs(self.north_m_s), abs(self.east_m_s)) <= MAX_SPEED_M_S


@dataclass(frozen=True, slots=True)
class Attitude:
    """Roll, pitch and yaw at one instant (interpolated or briefly propagated)."""

    time_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


class _Stamped(Protocol):
    @property
    def time_s(self) -> float: ...


S = TypeVar("S", bound=_Stamped)


class SampleHistory(Generic[S]):
    """The samples of the last :data:`ATTITUDE_HISTORY_S`, strictly ordered by time."""

    def __init__(self) -> None:
        self._samples: collections.deque[S] = collections.deque()

    def add(self, sample: S) -> bool:
        """Keep ``sample``; False for a duplicate or a late, reordered one."""
        hist = self._samples
        if hist and sample.time_s <= hist[-1].time_s:
            return False
        hist.append(sample)
        while hist and hist[0].time_s < sample.time_s - ATTITUDE_HISTORY_S:
            hist.popleft()
        return True

    @property
    def newest(self) -> S | None:
        return self._samples[-1] if self._samples else None

    def clear(self) -> None:
        self._samples.clear()

    def bracket(self, time_s: float) -> tuple[S, S | None] | None:
        """(older, newer): the samples at or before and after ``time_s`` (newer None past
        the newest); None when ``time_s`` is before the history. Searched from the newest
        end: a frame's capture time is nearly always within the last few samples."""
        hist = self._samples
        if not hist or time_s < hist[0].time_s:
            return None
        newer = None
        for sample in reversed(hist):
            if sample.time_s <= time_s:
                return sample, newer
            newer = sample
        return hist[0], newer


class AttitudeHistory(SampleHistory[AttitudeSample]):
    def at(self, time_s: float, max_extrapolation_s: float, max_gap_s: float) -> Attitude | None:
        """The attitude at ``time_s``: interpolated between the two samples around it
        when they are at most ``max_gap_s`` apart (a wider gap hides a manoeuvre), or
        propagated past the newest sample with the Euler rates (converted from the body
        rates) by at most ``max_extrapolation_s``. None otherwise: the caller waits for
        newer telemetry or drops the frame; it never guesses further."""
        pair = self.bracket(time_s)
        if pair is None:
            return None
        older, newer = pair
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


class PositionHistory(SampleHistory[PositionSample]):
    def at(self, time_s: float, max_age_s: float) -> tuple[float, float, float] | None:
        """(north, east, altitude) at ``time_s``: interpolated, or carried past the newest
        sample with its velocity by at most ``max_age_s``; None otherwise."""
        pair = self.bracket(time_s)
        if pair is None:
            return None
        older, newer = pair
        if newer is None:  # past the newest sample: carry it with its velocity
            dt = time_s - older.time_s
            if dt > max_age_s:
                return None
            return older.north_m + older.north_m_s * dt, older.east_m + older.east_m_s * dt, older.altitude_m
        w = _weight(older.time_s, newer.time_s, time_s)
        return (older.north_m + w * (newer.north_m - older.north_m), older.east_m + w * (newer.east_m - older.east_m),
                older.altitude_m + w * (newer.altitude_m - older.altitude_m))


def _weight(t0: float, t1: float, t: float) -> float:
    return 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
