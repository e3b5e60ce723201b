"""The companion's attitude targets as the simulated autopilot reads and holds them.

SET_ATTITUDE_TARGET decoded by each profile's type_mask rules (sitl.autopilot's
docstring), checked (finite, non-inverted, thrust in [0, 1]) or rejected with a reason;
the rejection texts rate-limited; the forced axes held for the profile's timeout
(:class:`TargetHold`). Pure: vehicle time comes in as an argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.link.quaternion import quaternion_to_euler
from sitl.profiles import PX4, Profile

TEXT_REPEAT_S = 2.0
"""The same rejection reason is reported at most once per this much vehicle time."""
OFFBOARD_SIGNAL_S = 0.5
"""PX4: switching to OFFBOARD needs a target within this long (> 2 Hz stream)."""


@dataclass(frozen=True, slots=True)
class AttitudeCommand:
    """The axes a SET_ATTITUDE_TARGET forces; None = not forced by this message."""

    roll_rad: float | None
    pitch_rad: float | None
    throttle: float | None


@dataclass(frozen=True, slots=True)
class Rejection:
    key: str
    """Reason category, for rate-limiting the STATUSTEXT."""
    text: str


QUATERNION_NORM_TOLERANCE = 0.05
"""|q| must be within this of 1."""


def _selected_axes(profile: Profile, type_mask: int) -> tuple[bool, bool, bool] | Rejection:
    """Which of roll, pitch, throttle a type_mask forces, per the profile's rules."""
    if profile is PX4:
        attitude = not type_mask & 128
        rates_ignored = type_mask & 7 == 7
        thrust = not type_mask & 64
        if attitude and rates_ignored and thrust:
            return True, True, True
        if not attitude and not rates_ignored:
            return Rejection("type_mask", f"type_mask {type_mask}: body-rate setpoints are not simulated; "
                                          "PX4 fixed-wing offboard here takes attitude + thrust, type_mask 7")
        if attitude and rates_ignored:
            return Rejection("type_mask", f"type_mask {type_mask}: offboard attitude needs thrust "
                                          "(throttle bit 64 clear), type_mask 7")
        return Rejection("type_mask", f"type_mask {type_mask}: neither attitude alone nor rates alone; "
                                      "use type_mask 7 (attitude + thrust)")
    inverted = (type_mask ^ 0xFF) & 0xFF
    att = inverted & 0b10000111
    roll = bool(att & 0b10000001) or att == 0b10000000
    pitch = bool(att & 0b10000010) or att == 0b10000000
    throttle = bool(inverted & 0b01000000)
    if not (roll or pitch or throttle):
        return Rejection("type_mask", f"type_mask {type_mask} selects no roll, pitch or throttle; "
                                      "roll only is 198 (or 254)")
    return roll, pitch, throttle


def decode_attitude_target(
    profile: Profile, type_mask: int, q: tuple[float, float, float, float], thrust: float
) -> AttitudeCommand | Rejection:
    """Turn SET_ATTITUDE_TARGET fields into forced axes, or say why not.

    Only the fields the type_mask selects are checked: a NaN in an ignored field is
    fine (it is ignored). Roll and pitch must be non-inverted (|angle| < 90 deg); the
    caller clamps them to the limits, as the autopilots do. Thrust must lie in [0, 1].
    """
    axes = _selected_axes(profile, int(type_mask))
    if isinstance(axes, Rejection):
        return axes
    use_roll, use_pitch, use_throttle = axes
    roll = pitch = throttle = None
    if use_roll or use_pitch:
        if not all(math.isfinite(c) for c in q):
            return Rejection("nan", f"quaternion {_fmt_q(q)} is not finite")
        norm = math.sqrt(sum(c * c for c in q))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            return Rejection("quaternion", f"malformed quaternion {_fmt_q(q)}: norm {norm:.3g}, expected 1")
        w, x, y, z = (c / norm for c in q)
        r, p, _ = quaternion_to_euler((w, x, y, z))
        if use_roll:
            if abs(r) >= math.pi / 2:
                return Rejection("roll", f"roll {math.degrees(r):.0f} deg is inverted flight")
            roll = r
        if use_pitch:
            if abs(p) >= math.pi / 2 - 1e-6:
                return Rejection("pitch", f"pitch {math.degrees(p):.0f} deg is vertical")
            pitch = p
    if use_throttle:
        if not math.isfinite(thrust):
            return Rejection("thrust_nan", f"thrust {thrust} is not finite")
        if not 0.0 <= thrust <= 1.0:
            return Rejection("thrust", f"thrust {thrust:g} outside [0, 1]")
        throttle = float(thrust)
    return AttitudeCommand(roll, pitch, throttle)


def _fmt_q(q) -> str:
    return "(" + ", ".join(f"{c:.3g}" for c in q) + ")"


class RejectionTexts:
    """The STATUSTEXT of each rejected target, at most one per reason every
    :data:`TEXT_REPEAT_S` of vehicle time, with the number suppressed meanwhile."""

    def __init__(self) -> None:
        self._last_s: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def text(self, rejection: Rejection, t: float) -> str | None:
        """What to say about ``rejection`` at vehicle time ``t``; None: nothing yet (counted)."""
        last = self._last_s.get(rejection.key)
        if last is not None and t - last < TEXT_REPEAT_S:
            self._suppressed[rejection.key] = self._suppressed.get(rejection.key, 0) + 1
            return None
        n = self._suppressed.pop(rejection.key, 0)
        self._last_s[rejection.key] = t
        return f"Target rejected: {rejection.text}" + (f" (+{n} more)" if n else "")


@dataclass(slots=True)
class _Forced:
    value: float
    time_s: float


class TargetHold:
    """The companion's attitude targets as the control mode holds them: which axes are
    forced and since when (each is held for the profile's timeout after its last
    target), the latest command (PX4 flies it on entering OFFBOARD) and the offboard
    signal (PX4 enters OFFBOARD only with a target within :data:`OFFBOARD_SIGNAL_S`)."""

    def __init__(self) -> None:
        self._roll: _Forced | None = None
        self._pitch: _Forced | None = None
        self._throttle: _Forced | None = None
        self.last_s: float | None = None
        """Vehicle time of the last accepted target (None: none yet)."""
        self.last_command: AttitudeCommand | None = None
        self.were_fresh = False
        """Some axis was forced at the last step (a change of that is announced)."""
        self.received = 0
        """Targets accepted so far."""

    def accept(self, command: AttitudeCommand, t: float, in_control: bool) -> None:
        """A valid target at vehicle time ``t``; it forces its axes only ``in_control``."""
        self.received += 1
        self.last_s = t
        self.last_command = command
        if in_control:
            self.force(command, t)

    def force(self, command: AttitudeCommand, t: float) -> None:
        if command.roll_rad is not None:
            self._roll = _Forced(command.roll_rad, t)
        if command.pitch_rad is not None:
            self._pitch = _Forced(command.pitch_rad, t)
        if command.throttle is not None:
            self._throttle = _Forced(command.throttle, t)

    def release(self) -> None:
        """A mode change: nothing is forced any more."""
        self._roll = self._pitch = self._throttle = None
        self.were_fresh = False

    def signal_ok(self, t: float) -> bool:
        return self.last_s is not None and t - self.last_s <= OFFBOARD_SIGNAL_S

    def fresh(self, t: float, timeout_s: float) -> tuple[float | None, float | None, float | None]:
        """Roll, pitch, throttle forced at ``t`` (each None once older than ``timeout_s``, or never forced)."""
        return _held(self._roll, t, timeout_s), _held(self._pitch, t, timeout_s), _held(self._throttle, t, timeout_s)


def _held(forced: _Forced | None, t: float, timeout_s: float) -> float | None:
    return forced.value if forced is not None and t - forced.time_s < timeout_s else None
