"""What a ground station sees of the companion, as data (the link backends send it).

* **STATUSTEXT** for every control-state change (taking control, in control, paused,
  stood down, standby, handed back) and every brain event (WAYPOINT -> AVOID_CYLINDER /
  FOLLOW_WALL / back, waypoints reached or missed, mission complete), with the reason.
  A text longer than one STATUSTEXT (:data:`STATUSTEXT_CHARS`) goes out as MAVLink 2
  chunks (same non-zero ``id``, ``chunk_seq`` 0, 1, ...; every chunk but the last full,
  the last shorter, as the message definition says; ground stations join them), at most
  :data:`MAX_CHUNKS`, cut with "..." beyond (:func:`statustext_chunks`). Texts are rate
  limited on the vehicle clock (:class:`TextLimiter`: ``link.statustext_rate_hz``
  sustained, bursts of ``link.statustext_burst``); a text that does not fit is counted
  and the count rides on the next one that goes.
* **NAMED_VALUE_FLOAT** at ``link.ground_values_rate_hz`` (vehicle time), names at most
  10 characters (:data:`VALUE_NAMES`): the edge bearing eta_hat and its target eta_d
  (deg), the target's range from the camera (m), the brain's mode and the control
  state as numbers (:data:`NAV_MODE_NUMBERS`, :data:`CONTROL_STATE_NUMBERS`). A value
  that is not known (not avoiding, no range, not flying) is not sent.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from companion.control import ControlState
from companion.link.base import LinkError, VehicleLink
from companion.messages import Measurement
from companion.navigation import BrainOutput, Mode

SEVERITY_WARNING = 4
SEVERITY_NOTICE = 5
SEVERITY_INFO = 6
"""MAV_SEVERITY values (RFC 5424) of the companion's texts."""
STATUSTEXT_CHARS = 50
"""Characters in one STATUSTEXT (one chunk of a longer text)."""
MAX_CHUNKS = 4
"""Chunks of one text at most (200 characters)."""
PREFIX = "avoid: "
"""Starts every text: ground stations that print texts without their component (MAVProxy) say whose."""
NAV_MODE_NUMBERS = {Mode.WAYPOINT: 0, Mode.AVOID_CYLINDER: 1, Mode.FOLLOW_WALL: 2, Mode.ORBIT: 3}
"""``nav_mode`` values."""
CONTROL_STATE_NUMBERS = {
    ControlState.WAITING: 0, ControlState.TAKING: 1, ControlState.IN_CONTROL: 2, ControlState.PAUSED: 3,
    ControlState.STANDBY: 4, ControlState.STOOD_DOWN: 5, ControlState.HANDED_BACK: 6, ControlState.WATCHING: 7,
}
"""``ctl_state`` values."""
VALUE_NAMES = ("etahat_deg", "eta_d_deg", "range_m", "nav_mode", "ctl_state")
"""NAMED_VALUE_FLOAT names, in the order they are sent."""


def statustext_chunks(text: str) -> list[str]:
    """``text`` (ASCII, control characters escaped by the caller) as STATUSTEXT chunks:
    one when it fits, else full chunks and a shorter last one (an empty one when the
    text fills its chunks exactly), at most :data:`MAX_CHUNKS`."""
    n = STATUSTEXT_CHARS
    if len(text) <= n:
        return [text]
    if len(text) >= n * MAX_CHUNKS:
        text = text[:n * MAX_CHUNKS - 4] + "..."  # 199 characters: the last chunk stays short
    chunks = [text[i:i + n] for i in range(0, len(text), n)]
    if len(chunks[-1]) == n:
        chunks.append("")
    return chunks


def ascii_text(text: str) -> str:
    """What a STATUSTEXT can carry: printable ASCII ("?" for anything else)."""
    return "".join(c if " " <= c <= "~" else "?" for c in text)


class TextLimiter:
    """A token bucket on the vehicle clock: ``rate_hz`` texts per second sustained,
    ``burst`` at once; refused texts are counted until one goes."""

    def __init__(self, rate_hz: float, burst: int) -> None:
        self._rate_hz = rate_hz
        self._burst = float(burst)
        self._tokens = float(burst)
        self._at_s: float | None = None
        self.skipped = 0
        """Texts refused since the last one that went."""

    def allow(self, now_s: float) -> bool:
        if self._at_s is not None and now_s > self._at_s:
            self._tokens = min(self._burst, self._tokens + (now_s - self._at_s) * self._rate_hz)
        if self._at_s is None or now_s > self._at_s:
            self._at_s = now_s
        if self._tokens < 1.0:
            self.skipped += 1
            return False
        self._tokens -= 1.0
        return True


@dataclass(frozen=True, slots=True)
class Seen:
    """A value and the vehicle time it was measured at."""

    value: float
    time_s: float


class GroundValues:
    """The newest values to graph and when they are due (``rate_hz`` of vehicle time;
    0: never). Bearings and range come from measurements: they are sent while younger
    than ``max_age_s`` (the camera timeout), then not at all."""

    def __init__(self, rate_hz: float, max_age_s: float) -> None:
        self._period_s = 1.0 / rate_hz if rate_hz > 0.0 else math.inf
        self._max_age_s = max_age_s
        self._next_s: float | None = None
        self._nav_mode: Mode | None = None
        self._eta_hat: Seen | None = None
        self._eta_d: Seen | None = None
        self._range: Seen | None = None
        self._target_id: int | None = None

    def on_step(self, time_s: float, out: BrainOutput, measurement: Measurement | None) -> None:
        """One brain step at vehicle time ``time_s`` (the state it flew), with the
        measurement it flew (the target's range is read there)."""
        if out.target_id != self._target_id:
            self._eta_hat = self._range = None
            self._target_id = out.target_id
        self._nav_mode = out.mode
        if out.eta_hat_rad is not None:
            self._eta_hat = Seen(math.degrees(out.eta_hat_rad), time_s)
        self._eta_d = None if out.eta_d_rad is None else Seen(math.degrees(out.eta_d_rad), time_s)
        if measurement is not None and out.target_id is not None:
            for ob in measurement.obstacles:
                if ob.track_id == out.target_id and ob.range_m is not None:
                    self._range = Seen(ob.range_m, measurement.time_s)

    def due(self, now_s: float, state: ControlState) -> list[tuple[str, float]]:
        """(name, value) pairs to send at vehicle time ``now_s``: empty unless due. Brain
        values only while the companion flies (in control, or taking it) or watches."""
        if self._period_s == math.inf or (self._next_s is not None and now_s < self._next_s - 1e-9):
            return []
        if self._next_s is None or now_s - self._next_s > self._period_s:
            self._next_s = now_s  # the first, or after a pause of the clock: start over from now
        self._next_s += self._period_s
        out: list[tuple[str, float]] = []
        if state in (ControlState.IN_CONTROL, ControlState.TAKING, ControlState.WATCHING):
            for name, seen in zip(VALUE_NAMES[:3], (self._eta_hat, self._eta_d, self._range), strict=True):
                if seen is not None and now_s - seen.time_s <= self._max_age_s:
                    out.append((name, seen.value))
            if self._nav_mode is not None:
                out.append(("nav_mode", float(NAV_MODE_NUMBERS[self._nav_mode])))
        out.append(("ctl_state", float(CONTROL_STATE_NUMBERS[state])))
        return out


class GroundReport:
    """Sends what the ground station sees through the link: texts queued by
    :meth:`say` (rate limited, chunked) and the values, when :meth:`send` runs (the
    control task, after each look at the situation)."""

    def __init__(self, link: VehicleLink, rate_hz: float, burst: int, values: GroundValues,
                 event: Callable[[str], None]) -> None:
        self._link = link
        self._limiter = TextLimiter(rate_hz, burst)
        self.values = values
        self._event = event
        self._queue: list[tuple[int, str]] = []
        self._next_id = 0
        self.failures = 0
        """Messages the backend could not send (said in the events, the first and every 100th)."""

    def say(self, now_s: float, severity: int, text: str) -> None:
        if not self._limiter.allow(now_s):
            return
        skipped, self._limiter.skipped = self._limiter.skipped, 0
        more = f" ({skipped} earlier texts not sent: rate limit)" if skipped else ""
        self._queue.append((severity, ascii_text(PREFIX + text + more)))

    async def send(self, now_s: float | None, state: ControlState) -> None:
        """Send the queued texts and, at vehicle time ``now_s``, the values due. A
        message the backend cannot send is counted, never a reason to stop flying."""
        queue, self._queue = self._queue, []
        try:
            for severity, text in queue:
                chunks = statustext_chunks(text)
                text_id = 0
                if len(chunks) > 1:
                    self._next_id = self._next_id % 65535 + 1
                    text_id = self._next_id
                for seq, chunk in enumerate(chunks):
                    await self._link.send_statustext(severity, chunk, text_id, seq)
            if now_s is not None:
                for name, value in self.values.due(now_s, state):
                    await self._link.send_named_float(now_s, name, value)
        except LinkError as err:
            self.failures += 1
            if self.failures == 1 or self.failures % 100 == 0:
                self._event(f"ground station: {err} ({self.failures} so far; the rest of this batch dropped)")
