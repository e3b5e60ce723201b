"""The two autopilots the SITL is: their modes, numbers and parameter names, and how
each answers a mode change or a message-rate request.

``ardupilot`` is ArduPlane (custom modes by its numbers), ``px4`` the PX4 fixed wing
(custom_mode = main_mode << 16 | sub_mode << 24); what each does in flight is
sitl.autopilot's docstring. Pure data and pure functions, from the real autopilots'
sources (each function names the one it follows).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


class Severity(enum.IntEnum):
    """MAV_SEVERITY values used in STATUSTEXT."""

    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6


class Result(enum.IntEnum):
    """MAV_RESULT values of COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Nav(enum.Enum):
    """What the autopilot's own navigation does in a mode."""

    MISSION = "mission"
    ORBIT = "orbit"
    COMPANION = "companion"
    """Targets from the companion; the fallback is an orbit about the guided point."""


@dataclass(frozen=True, slots=True)
class ModeSpec:
    name: str
    custom_mode: int
    nav: Nav
    base_flags: int
    """MAV_MODE_FLAG bits besides CUSTOM_MODE_ENABLED and SAFETY_ARMED."""


_STABILIZE, _GUIDED, _AUTO = 16, 8, 4  # MAV_MODE_FLAG_STABILIZE/GUIDED/AUTO_ENABLED
_AUTO_FLAGS = _STABILIZE | _GUIDED | _AUTO


def _px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class Profile:
    """One autopilot's modes, parameter names and target rules."""

    name: str
    mav_autopilot: int
    """MAV_AUTOPILOT_ARDUPILOTMEGA (3) or MAV_AUTOPILOT_PX4 (12)."""
    modes: tuple[ModeSpec, ...]
    known_unsimulated: dict[int, str]
    """custom_mode -> name of the real autopilot's modes this SITL cannot fly (-> FAILED)."""
    initial_mode: str
    control_mode: str
    """The mode in which the companion's targets fly the aircraft."""
    loiter_mode: str
    rtl_mode: str
    roll_limit_param: str
    timeout_param: str
    loiter_radius_param: str
    airspeed_param: str
    sysid_param: str
    sysid_bits: int
    """Integer width of the system-id parameter (ArduPlane AP_Int16, PX4 int32)."""
    legacy_streams: bool
    """REQUEST_DATA_STREAM sets stream-group rates (ArduPilot); PX4 ignores it."""
    params_bytewise: bool
    """Integer parameters travel as their bytes in PARAM_VALUE's float (PX4,
    PARAM_ENCODE_BYTEWISE) or as the float of their value (ArduPilot, C cast)."""

    def mode(self, name: str) -> ModeSpec:
        return next(m for m in self.modes if m.name == name)

    def mode_by_custom(self, custom_mode: int) -> ModeSpec | None:
        return next((m for m in self.modes if m.custom_mode == custom_mode), None)


ARDUPILOT = Profile(
    name="ardupilot",
    mav_autopilot=3,
    modes=(
        ModeSpec("CIRCLE", 1, Nav.ORBIT, _AUTO_FLAGS),
        ModeSpec("AUTO", 10, Nav.MISSION, _AUTO_FLAGS),
        ModeSpec("RTL", 11, Nav.ORBIT, _AUTO_FLAGS),
        ModeSpec("LOITER", 12, Nav.ORBIT, _AUTO_FLAGS),
        ModeSpec("GUIDED", 15, Nav.COMPANION, _AUTO_FLAGS),
    ),
    known_unsimulated={
        0: "MANUAL", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FBWA", 6: "FBWB", 7: "CRUISE",
        8: "AUTOTUNE", 13: "TAKEOFF", 14: "AVOID_ADSB", 16: "INITIALISING", 17: "QSTABILIZE", 18: "QHOVER",
        19: "QLOITER", 20: "QLAND", 21: "QRTL", 22: "QAUTOTUNE", 23: "QACRO", 24: "THERMAL",
        25: "LOITERALTQLAND", 26: "AUTOLAND",
    },
    initial_mode="AUTO",
    control_mode="GUIDED",
    loiter_mode="LOITER",
    rtl_mode="RTL",
    roll_limit_param="ROLL_LIMIT_DEG",
    timeout_param="GUIDED_TIMEOUT",
    loiter_radius_param="WP_LOITER_RAD",
    airspeed_param="AIRSPEED_CRUISE",
    sysid_param="SYSID_THISMAV",
    sysid_bits=16,
    legacy_streams=True,
    params_bytewise=False,
)

PX4 = Profile(
    name="px4",
    mav_autopilot=12,
    modes=(
        ModeSpec("LOITER", _px4_mode(4, 3), Nav.ORBIT, _AUTO_FLAGS),
        ModeSpec("MISSION", _px4_mode(4, 4), Nav.MISSION, _AUTO_FLAGS),
        ModeSpec("RTL", _px4_mode(4, 5), Nav.ORBIT, _AUTO_FLAGS),
        ModeSpec("OFFBOARD", _px4_mode(6), Nav.COMPANION, _AUTO_FLAGS),
    ),
    known_unsimulated={
        _px4_mode(1): "MANUAL", _px4_mode(2): "ALTCTL", _px4_mode(3): "POSCTL", _px4_mode(5): "ACRO",
        _px4_mode(7): "STABILIZED", _px4_mode(4, 2): "TAKEOFF", _px4_mode(4, 6): "LAND",
        _px4_mode(4, 8): "FOLLOWME", _px4_mode(4, 9): "PRECLAND",
        **{_px4_mode(4, 10 + n): f"EXTERNAL{n}" for n in range(1, 9)},
    },
    initial_mode="MISSION",
    control_mode="OFFBOARD",
    loiter_mode="LOITER",
    rtl_mode="RTL",
    roll_limit_param="FW_R_LIM",
    timeout_param="COM_OF_LOSS_T",
    loiter_radius_param="NAV_LOITER_RAD",
    airspeed_param="FW_AIRSPD_TRIM",
    sysid_param="MAV_SYS_ID",
    sysid_bits=32,
    legacy_streams=False,
    params_bytewise=True,
)

PROFILES = {p.name: p for p in (ARDUPILOT, PX4)}

CUSTOM_MODE_ENABLED, _MANUAL_INPUT = 1, 64  # MAV_MODE_FLAG


def px4_mode_request(base_mode: int, custom_mode: int) -> str | Result:
    """The mode PX4 switches to for DO_SET_MODE / SET_MODE (base_mode, custom_mode), as
    PX4's Commander::handle_command decodes it: a mode name, or the answer PX4 gives
    without a switch. With the custom-mode flag: main mode 4 (AUTO) takes its sub mode
    (0 = MISSION; one PX4 does not have: TEMPORARILY_REJECTED, "Unsupported auto mode");
    the other main modes ignore the sub mode; a main mode PX4 does not have is ACCEPTED
    and changes nothing. Without it, the base-mode flags: AUTO -> MISSION, MANUAL_INPUT
    -> POSCTL (GUIDED), STABILIZED (STABILIZE) or MANUAL; neither: ACCEPTED, nothing."""
    if not base_mode & CUSTOM_MODE_ENABLED:
        if base_mode & _AUTO:
            return "MISSION"
        if base_mode & _MANUAL_INPUT:
            return "POSCTL" if base_mode & _GUIDED else "STABILIZED" if base_mode & _STABILIZE else "MANUAL"
        return Result.ACCEPTED
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    key = _px4_mode(main, (sub or 4) if main == 4 else 0)
    spec = PX4.mode_by_custom(key)
    name = spec.name if spec is not None else PX4.known_unsimulated.get(key)
    if name is not None:
        return name
    return Result.TEMPORARILY_REJECTED if main == 4 else Result.ACCEPTED


# --------------------------------------------------------------------------- message rates
#
# What each autopilot answers to SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM, from their
# sources: ArduPilot GCS_MAVLINK::set_message_interval, cap_message_interval and
# handle_request_data_stream (libraries/GCS_MAVLink/GCS_Common.cpp); PX4
# MavlinkReceiver::set_message_interval (src/modules/mavlink/mavlink_receiver.cpp).


@dataclass(frozen=True, slots=True)
class IntervalAnswer:
    """The answer to one SET_MESSAGE_INTERVAL."""

    result: Result
    interval_s: float | None = None
    """If ACCEPTED: the interval now in force; None stops the stream (unless ``default``)."""
    default: bool = False
    """If ACCEPTED: back to the message's default rate (interval 0 was asked)."""
    text: str | None = None
    """The STATUSTEXT the autopilot sends with the answer, if any."""
    severity: Severity = Severity.WARNING
    """Of that STATUSTEXT."""


def ardupilot_min_interval_ms(loop_rate_hz: float) -> int:
    """ArduPilot's floor on a message interval, whole ms: cap_message_interval raises an
    interval with interval_ms * 800 < loop period (us) to int(loop period / 800), "no
    faster than 0.8 x SCHED_LOOP_RATE" (50 Hz loop: 25 ms, 40 Hz; 400 Hz: 3 ms, 333 Hz)."""
    return (1_000_000 // int(loop_rate_hz)) // 800


def message_interval(profile: Profile, msg_id: int, interval_us: float, loop_rate_hz: float) -> IntervalAnswer:
    """SET_MESSAGE_INTERVAL(msg_id, interval_us) for a message the vehicle streams.

    ArduPilot: 0 = default, -1 = stop, other negatives DENIED; the interval is counted
    in whole milliseconds (int(us) // 1000, at least 1, at most 60 s), and an interval
    under :func:`ardupilot_min_interval_ms` is DENIED with "Requested rate for message
    ID n too fast. Increase SCHED_LOOP_RATE" and the rate in force is left as it was.
    At ArduPlane's default SCHED_LOOP_RATE of 50 Hz the fastest accepted rate is 40 Hz.

    PX4: any negative stops the stream, 0 is the default, any positive interval is
    ACCEPTED as asked (the MAVLink module sends as fast as its loop and the link allow;
    there is no refusal); HEARTBEAT's rate cannot be set (FAILED).

    A non-finite interval is DENIED with a reason by both (the SITL's strictness: PX4
    would read NaN as "default", ArduPilot's cast is undefined).
    """
    if not math.isfinite(interval_us):
        return IntervalAnswer(Result.DENIED, text=f"SET_MESSAGE_INTERVAL: interval {interval_us} us is not a number")
    if profile is PX4:
        if msg_id == 0:  # MAVLINK_MSG_ID_HEARTBEAT
            return IntervalAnswer(Result.FAILED, text="SET_MESSAGE_INTERVAL: the HEARTBEAT rate cannot be changed")
        if interval_us < -0.00001:
            return IntervalAnswer(Result.ACCEPTED, None)
        if interval_us > 0.00001:
            return IntervalAnswer(Result.ACCEPTED, interval_us * 1e-6)
        return IntervalAnswer(Result.ACCEPTED, default=True)
    if interval_us == 0:
        return IntervalAnswer(Result.ACCEPTED, default=True)
    if interval_us == -1:
        return IntervalAnswer(Result.ACCEPTED, None)
    if interval_us < 0:
        return IntervalAnswer(Result.DENIED, text=f"SET_MESSAGE_INTERVAL: interval {interval_us:g} us "
                                                  "(use -1 off, 0 default, >0 us)")
    interval_ms = 1 if interval_us < 1000 else (60000 if interval_us > 60e6 else int(interval_us) // 1000)
    if interval_ms < ardupilot_min_interval_ms(loop_rate_hz):
        return IntervalAnswer(Result.DENIED, text=f"Requested rate for message ID {msg_id} too fast. "
                                                  "Increase SCHED_LOOP_RATE", severity=Severity.INFO)
    return IntervalAnswer(Result.ACCEPTED, interval_ms * 1e-3)


def stream_group_interval_s(rate_hz: int, loop_rate_hz: float) -> float | None:
    """ArduPilot's REQUEST_DATA_STREAM: a group rate in Hz (0 stops it) becomes
    1000 // rate ms (at most 60 s), silently raised to the loop's floor (no refusal,
    no text: cap_message_interval). None: the group is stopped."""
    if rate_hz <= 0:
        return None
    interval_ms = max(min(1000 // rate_hz, 60000), ardupilot_min_interval_ms(loop_rate_hz))
    return interval_ms * 1e-3

