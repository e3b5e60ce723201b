"""When telemetry is believed: vehicle-clock jumps, the parts' ages, message rates.

Pure rules on vehicle times (time_boot_ms / 1000), no clock of their own:
:class:`companion.link.telemetry.VehicleTelemetry` applies them to what it receives.
"""

from __future__ import annotations

import collections
import enum
import math
from dataclasses import dataclass

RATE_WINDOW_S = 0.5
"""Message rates are measured over this much vehicle time, s."""
MAX_TIME_JUMP_S = 5.0
TIME_JUMP_CONFIRMATIONS = 5


@dataclass(frozen=True, slots=True)
class Stale:
    """Telemetry that must not be flown on, and why (names the field and its age)."""

    reason: str


def staleness(ages_s: dict[str, float | None], limits_s: dict[str, float]) -> Stale | None:
    """:class:`Stale` naming each part never received or older than its limit; None if none is."""
    problems = []
    for part, age in ages_s.items():
        if age is None:
            problems.append(f"no {part} yet")
        elif age > limits_s[part]:
            problems.append(f"{part} {age * 1000.0:.0f} ms old (limit {limits_s[part] * 1000.0:.0f} ms)")
    return Stale("stale telemetry: " + ", ".join(problems)) if problems else None


class Verdict(enum.Enum):
    SAME_CLOCK = "same clock"
    NEW_CLOCK = "new clock"
    """Believed, but everything from the old clock must be forgotten."""
    REFUSED = "refused"


class ClockJumpGuard:
    """A vehicle clock does not jump: a time more than :data:`MAX_TIME_JUMP_S` away from
    the current one is refused, unless :data:`TIME_JUMP_CONFIRMATIONS` consecutive
    samples agree on the new clock (the vehicle rebooted, or this companion started late)."""

    def __init__(self) -> None:
        self._candidates: list[float] = []

    def judge(self, time_s: float, current_s: float | None) -> Verdict:
        """The verdict on a stamp ``time_s`` given the newest believed time ``current_s``."""
        if not math.isfinite(time_s):
            return Verdict.REFUSED
        if current_s is None or -MAX_TIME_JUMP_S <= time_s - current_s <= MAX_TIME_JUMP_S:
            self._candidates.clear()
            return Verdict.SAME_CLOCK
        self._candidates.append(time_s)
        recent = self._candidates[-TIME_JUMP_CONFIRMATIONS:]
        if len(recent) == TIME_JUMP_CONFIRMATIONS and max(recent) - min(recent) < MAX_TIME_JUMP_S:
            self._candidates.clear()
            return Verdict.NEW_CLOCK
        return Verdict.REFUSED


class RateMeter:
    """Samples per vehicle second of each message over the last :data:`RATE_WINDOW_S`."""

    def __init__(self) -> None:
        self._stamps: dict[str, collections.deque[float]] = {}

    def stamp(self, name: str, time_s: float) -> None:
        stamps = self._stamps.setdefault(name, collections.deque())
        stamps.append(time_s)
        while stamps and stamps[0] < time_s - RATE_WINDOW_S:
            stamps.popleft()

    def rate_hz(self, name: str, newest_s: float | None) -> float:
        """``name``'s rate over the window before vehicle time ``newest_s`` (0 when none)."""
        stamps = self._stamps.get(name)
        if not stamps or newest_s is None:
            return 0.0
        return sum(1 for t in stamps if t > newest_s - RATE_WINDOW_S) / RATE_WINDOW_S

    def clear(self) -> None:
        self._stamps.clear()
