"""The simulated autopilot: flight modes, parameters, attitude targets and failsafes.

This is what sits behind the MAVLink endpoint (sitl.mav) and in front of the one
dynamics (sitl.dynamics: eq (1), the roll loop, and the longitudinal model). It has no
sockets and no clock of its own: the caller feeds it messages and calls :meth:`step`.

Two profiles, after the real autopilots' sources and docs (DESIGN.md, MAVLink):

``ardupilot`` (ArduPlane)
    Custom modes by ArduPlane's numbers (AUTO 10, RTL 11, LOITER 12, GUIDED 15, ...),
    so pymavlink's ``mode_mapping()`` names them. SET_ATTITUDE_TARGET is honoured in
    GUIDED only. The type_mask is read as ArduPlane reads it: with the attitude-ignore
    bit (128) set, each *clear* rate-ignore bit selects that Euler angle from the
    quaternion; with it clear, all angles are taken; a clear throttle-ignore bit (64)
    sends ``thrust`` to the throttle. So 198 and 254 command roll only and leave pitch
    and throttle to the autopilot's own altitude/airspeed hold. Roll is clamped to
    ROLL_LIMIT_DEG. Each forced axis is held GUIDED_TIMEOUT after its last message,
    then the plane flies GUIDED's own navigation: a loiter about the guided point,
    which is where GUIDED was entered (ArduPlane ``ModeGuided::_enter``). It never
    resumes AUTO by itself. AUTO flies the mission's waypoints with no avoidance and,
    at its end, switches to RTL ("Mission complete, changing mode to RTL").

``px4`` (PX4 fixed wing)
    custom_mode = main_mode << 16 | sub_mode << 24 (OFFBOARD 6; AUTO 4 with LOITER 3,
    MISSION 4, RTL 5). OFFBOARD takes attitude quaternion + thrust (type_mask 7: rates
    ignored). Targets are accepted in any mode as the offboard signal, but switching to
    OFFBOARD needs that signal at > 2 Hz (one within the last 0.5 s); in OFFBOARD,
    after COM_OF_LOSS_T without one, the vehicle takes the default COM_OBL_RC_ACT,
    Position (a fixed wing holds: loiters about where it is). COM_OF_LOSS_T starts at
    the config's ``autopilot.guided_timeout_s`` (PX4's own default is 1 s). Altitude and airspeed
    then follow the commanded pitch and thrust: there is no autopilot altitude hold
    in OFFBOARD attitude mode.

What the simulator adds to both, as DESIGN.md asks: every rejected target (malformed
quaternion, NaN, inverted attitude, thrust outside [0, 1], a type_mask the profile
cannot fly, a target outside the control mode) is reported in a STATUSTEXT, at most
one per reason every :data:`TEXT_REPEAT_S` with the number suppressed; and the
GUIDED_TIMEOUT / offboard-loss fallback is announced in a STATUSTEXT, which the real
autopilots do not do.

Own navigation (AUTO, LOITER, RTL, GUIDED without targets) is sitl.navigator: the
companion's pure path laws (companion.navigation: straight lines with half-plane
switching, the orbit law), turned into roll by the course loop
tan(phi) = V k_chi (chi_c - psi) / g.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass

from companion import guidance as gd
from companion.attitude import body_rates_from_euler
from companion.config import MissionConfig
from companion.geo import global_to_ned
from companion.link.quaternion import quaternion_to_euler
from companion.longitudinal import HoldGains, hold_pitch_thrust
from sitl import dynamics
from sitl.battery import Battery, BatteryState
from sitl.mav.link import SYSTEM_ID
from sitl.mission import Mission, item_leg, mission_from_config
from sitl.mission_protocol import MAV, MissionItem
from sitl.navigator import Navigator, NavOutput
from sitl.rc import RcInput

TEXT_REPEAT_S = 2.0
"""The same rejection reason is reported at most once per this much vehicle time."""
OFFBOARD_SIGNAL_S = 0.5
"""PX4: switching to OFFBOARD needs a target within this long (> 2 Hz stream)."""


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


# --------------------------------------------------------------------------- profiles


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

_CUSTOM_MODE_ENABLED, _MANUAL_INPUT = 1, 64  # MAV_MODE_FLAG


def px4_mode_request(base_mode: int, custom_mode: int) -> str | Result:
    """The mode PX4 switches to for DO_SET_MODE / SET_MODE (base_mode, custom_mode), as
    PX4's Commander::handle_command decodes it: a mode name, or the answer PX4 gives
    without a switch. With the custom-mode flag: main mode 4 (AUTO) takes its sub mode
    (0 = MISSION; one PX4 does not have: TEMPORARILY_REJECTED, "Unsupported auto mode");
    the other main modes ignore the sub mode; a main mode PX4 does not have is ACCEPTED
    and changes nothing. Without it, the base-mode flags: AUTO -> MISSION, MANUAL_INPUT
    -> POSCTL (GUIDED), STABILIZED (STABILIZE) or MANUAL; neither: ACCEPTED, nothing."""
    if not base_mode & _CUSTOM_MODE_ENABLED:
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


# --------------------------------------------------------------------------- parameters


@dataclass(slots=True)
class Param:
    name: str
    value: float
    min_value: float
    max_value: float
    unit: str
    description: str
    reboot_required: bool = False
    """A new value is stored (and reported) but takes effect only after a reboot."""
    int_bits: int = 0
    """0: a float (MAV_PARAM_TYPE_REAL32); 8, 16 or 32: a signed integer of that width,
    whose values are whole numbers."""


class Parameters:
    """The vehicle's parameters, in a fixed order (PARAM_VALUE indices)."""

    def __init__(self, params: list[Param]):
        self._list = params
        self._by_name = {p.name: p for p in params}

    def __len__(self) -> int:
        return len(self._list)

    def __iter__(self):
        return iter(self._list)

    def index(self, name: str) -> int:
        return next(i for i, p in enumerate(self._list) if p.name == name)

    def get(self, name: str) -> Param | None:
        return self._by_name.get(name)

    def by_index(self, index: int) -> Param | None:
        return self._list[index] if 0 <= index < len(self._list) else None

    def value(self, name: str) -> float:
        return self._by_name[name].value

    def set(self, name: str, value: float) -> str | None:
        """Set a parameter; returns None, or why the value was refused (left unchanged)."""
        p = self._by_name.get(name)
        if p is None:
            return f"no parameter {name!r}"
        if not math.isfinite(value):
            return f"{name}: {value} is not a number"
        if not p.min_value <= value <= p.max_value:
            return f"{name}: {value:g} outside [{p.min_value:g}, {p.max_value:g}] {p.unit}".rstrip()
        if p.int_bits and value != int(value):
            return f"{name}: {value:g} is not a whole number (an integer parameter)"
        p.value = float(value)
        return None


def make_parameters(profile: Profile, config: MissionConfig) -> Parameters:
    ap, v = config.autopilot, config.vehicle
    return Parameters([
        Param(profile.roll_limit_param, ap.roll_limit_deg, 5.0, 85.0, "deg", "Roll limit"),
        Param(profile.timeout_param, ap.guided_timeout_s, 0.1, 120.0, "s",
              "Hold the last target this long after targets stop, then loiter"),
        Param(profile.loiter_radius_param, ap.loiter_radius_m, 10.0, 1000.0, "m", "Loiter radius"),
        Param(profile.airspeed_param, v.airspeed_m_s, 5.0, 60.0, "m/s", "Cruise airspeed held by the autopilot"),
        Param("ROLL_TCONST_S", ap.roll_time_constant_s, 0.01, 5.0, "s", "Roll response time constant (SITL)"),
        Param("ROLL_RATE_MAX", ap.roll_rate_limit_deg_s, 5.0, 720.0, "deg/s", "Roll rate limit (SITL)"),
        Param("TRIM_THROTTLE", config.sim.airframe_trim_throttle * 100.0, 0.0, 100.0, "%",
              "Throttle of level flight at trim"),
        Param("ROLL_NATFREQ", ap.roll_natural_frequency_rad_s, 0.1, 50.0, "rad/s",
              "Second-order roll response natural frequency (SITL; used when autopilot.roll_response is second_order)"),
        Param("ROLL_DAMPING", ap.roll_damping_ratio, 0.1, 2.0, "",
              "Second-order roll response damping ratio (SITL; used when autopilot.roll_response is second_order)"),
        *([Param("SCHED_LOOP_RATE", ap.loop_rate_hz, 50.0, 400.0, "Hz",
                 "Main loop rate; message rates above 0.8 x this are refused", reboot_required=True)]
          if profile is ARDUPILOT else []),
        Param(profile.sysid_param, SYSTEM_ID, 1.0, 255.0, "", "MAVLink system id of this vehicle",
              reboot_required=True, int_bits=profile.sysid_bits),
        *(_rc_parameters() if profile is ARDUPILOT else []),
    ])


ARDUPLANE_FLTMODES = (11, 11, 5, 5, 0, 0)
"""FLTMODE1..6 defaults of ArduPlane (config.h FLIGHT_MODE_1..6): RTL, RTL, FBWA, FBWA,
MANUAL, MANUAL; of these the SITL flies RTL only (the others are FAILED, as any mode it
does not fly): set them (PARAM_SET) to the modes a pilot's switch should select."""


def _rc_parameters() -> list[Param]:
    """ArduPlane's RC input parameters (sitl.rc)."""
    return [
        Param("SYSID_MYGCS", 255, 1.0, 255.0, "", "The ground station whose RC_CHANNELS_OVERRIDE is obeyed",
              int_bits=16),
        Param("RC_OVERRIDE_TIME", 3.0, -1.0, 120.0, "s",
              "An RC override lasts this long after the last one (negative: for ever; 0: overrides disabled)"),
        Param("FLTMODE_CH", 8, 0.0, 16.0, "", "RC channel of the flight-mode switch (0: none)", int_bits=8),
        *(Param(f"FLTMODE{i + 1}", mode, 0.0, 26.0, "", f"Flight mode of switch position {i + 1} (mode number)",
                int_bits=8) for i, mode in enumerate(ARDUPLANE_FLTMODES)),
    ]


# --------------------------------------------------------------------------- attitude targets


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


# --------------------------------------------------------------------------- the autopilot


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


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Everything telemetry reports, at one instant (truth of the simulated aircraft)."""

    time_s: float
    north_m: float
    east_m: float
    altitude_m: float
    heading_rad: float
    roll_rad: float
    pitch_rad: float
    airspeed_m_s: float
    p_rad_s: float
    """Body roll rate p (about body x), as a gyro and MAVLink ATTITUDE.rollspeed report it."""
    q_rad_s: float
    """Body pitch rate q (about body y): psi_dot sin(phi) in a level turn."""
    r_rad_s: float
    """Body yaw rate r (about body z): psi_dot cos(phi) in a level turn."""
    throttle: float
    mode: str
    custom_mode: int
    base_flags: int
    mission_seq: int = 0
    """MISSION_CURRENT: the current item (the last one once the mission is over)."""
    mission_total: int = 0
    """MISSION_CURRENT.total: items, not counting ArduPilot's home (PX4: 65535 if none)."""
    mission_state: int = 0
    """MISSION_STATE."""
    mission_mode: int = 0
    """MISSION_CURRENT.mission_mode: 1 in the mission mode, 2 suspended."""
    roll_cmd_rad: float = 0.0
    """The roll the autopilot tracks (the companion's, or its own navigation's), limited."""
    pitch_cmd_rad: float = 0.0
    altitude_ref_m: float = 0.0
    """The altitude held, above home."""
    airspeed_ref_m_s: float = 0.0
    """The airspeed held."""
    nav: NavOutput | None = None
    """The own navigation's last output (in GUIDED it keeps the loiter about the guided
    point, which is also what a forced roll falls back to)."""
    rc_us: tuple[int, ...] = ()
    """RC channels 1-16 as the autopilot reads them (sitl.rc), us."""
    battery: BatteryState | None = None

    @property
    def velocity_ned_m_s(self) -> tuple[float, float, float]:
        horizontal = self.airspeed_m_s * math.cos(self.pitch_rad)
        return (horizontal * math.cos(self.heading_rad), horizontal * math.sin(self.heading_rad),
                -self.airspeed_m_s * math.sin(self.pitch_rad))


class SimAutopilot:
    """One simulated autopilot of a given profile, flying the config's aircraft.

    Inputs: :meth:`request_mode`, :meth:`attitude_target`, :meth:`set_param`;
    :meth:`step` advances the aircraft. Outputs: :meth:`snapshot` and the STATUSTEXTs
    collected in :attr:`texts` (the caller sends and clears them). Its parts: the
    companion's targets (:class:`TargetHold`), its own navigation
    (sitl.navigator.Navigator), the longitudinal hold (companion.longitudinal), the RC
    input (sitl.rc: overrides, the flight-mode switch), the battery (sitl.battery) and the
    dynamics (sitl.dynamics); this class holds the modes and the step that joins them.

    About 230 lines, over the house's ~150, and kept whole: a mode change touches every
    part (OFFBOARD re-forces the latest setpoint, MISSION restarts the leg, LOITER and
    GUIDED re-centre the orbit, the end of the mission changes mode), and the step reads
    them all in the order of the block diagram; split further, each piece would need
    the others' state. The mission (sitl.mission keeps the items) adds the
    :class:`sitl.mission_protocol.MissionHost` methods and the guided commands
    (DO_REPOSITION, DO_CHANGE_SPEED, ...), about 200 lines more: they change the mode,
    the guided point and the altitude and airspeed held, which this class owns; a class
    of their own is the next split. The RC input adds about 30 lines (the override
    timeout and the mode switch read each step, which changes the mode).
    """

    def __init__(self, config: MissionConfig, profile: Profile):
        self.config = config
        self.profile = profile
        self.params = make_parameters(profile, config)
        self.time_s = 0.0
        self._steps = 0
        n, e = config.vehicle.initial.position_ne_m
        self.truth = dynamics.AircraftState(n, e, config.vehicle.initial.heading_rad, 0.0)
        self.longitudinal = dynamics.LongitudinalState(config.vehicle.altitude_m, config.vehicle.airspeed_m_s, 0.0)
        self.airframe = dynamics.Airframe(
            trim_airspeed_m_s=config.vehicle.airspeed_m_s, trim_throttle=config.sim.airframe_trim_throttle,
            full_throttle_accel_m_s2=config.sim.airframe_full_throttle_accel_m_s2)
        self.altitude_ref_m = config.vehicle.altitude_m
        self.nav = Navigator(config, (n, e))
        self.mission = Mission(mission_from_config(config, profile is ARDUPILOT), config.home, profile is ARDUPILOT)
        self.reached: list[int] = []
        """Seqs of mission items reached since the caller last took them (MISSION_ITEM_REACHED)."""
        self.airspeed_target_m_s: float | None = None
        """DO_CHANGE_SPEED's airspeed; None: the cruise-airspeed parameter."""
        self.min_groundspeed_m_s = 0.0
        """DO_CHANGE_SPEED's ground speed (ArduPlane's MIN_GNDSPD; no wind: the airspeed's floor)."""
        self.targets = TargetHold()
        self.texts: list[tuple[Severity, str]] = []
        self._rejections = RejectionTexts()
        self.mode = profile.mode(profile.initial_mode)
        self.roll_cmd_rad = 0.0
        self.pitch_cmd_rad = 0.0
        self.throttle_cmd = self.airframe.trim_throttle
        self.loop_rate_hz = config.autopilot.loop_rate_hz
        """ArduPilot's SCHED_LOOP_RATE in force (latched at boot, as ArduPilot does)."""
        self.rc = RcInput()
        self.battery = Battery(config.sim.battery_capacity_mah, config.sim.battery_cells)
        self._enter(self.mode)

    # -- inputs ------------------------------------------------------------------------

    def say(self, severity: Severity, text: str) -> None:
        self.texts.append((severity, text))

    def _reject(self, rejection: Rejection) -> None:
        text = self._rejections.text(rejection, self.time_s)
        if text is not None:
            self.say(Severity.WARNING, text)

    def request_mode(self, name: str) -> tuple[Result, str]:
        """A mode change by name (from DO_SET_MODE, SET_MODE or a NAV command)."""
        spec = next((m for m in self.profile.modes if m.name == name), None)
        if spec is None:
            why = "not simulated" if name in self.profile.known_unsimulated.values() else "unknown mode"
            self.say(Severity.WARNING, f"Mode change to {name} failed: {why}")
            return Result.FAILED, why
        if spec.name == "OFFBOARD" and not self.targets.signal_ok(self.time_s):
            self.say(Severity.WARNING, "Switching to Offboard is currently not available: no setpoint stream (>2 Hz)")
            return Result.TEMPORARILY_REJECTED, "no offboard signal"
        if spec is not self.mode:
            self._enter(spec)
        return Result.ACCEPTED, ""

    def request_custom_mode(self, custom_mode: int, base_mode: int = _CUSTOM_MODE_ENABLED) -> tuple[Result, str]:
        """A mode change by number (DO_SET_MODE, SET_MODE), decoded as the profile does."""
        if self.profile is PX4:
            answer = px4_mode_request(base_mode, custom_mode)
            if answer is Result.TEMPORARILY_REJECTED:
                self.say(Severity.CRITICAL, "Unsupported auto mode")
                return answer, "unsupported auto mode"
            if isinstance(answer, Result):
                return answer, "no mode named: nothing changes"
            return self.request_mode(answer)
        spec = self.profile.mode_by_custom(custom_mode)
        if spec is None and custom_mode in self.profile.known_unsimulated:
            return self.request_mode(self.profile.known_unsimulated[custom_mode])
        if spec is None:
            self.say(Severity.WARNING, f"Mode change to custom mode {custom_mode} failed: not a mode of this vehicle")
            return Result.FAILED, "unknown custom mode"
        return self.request_mode(spec.name)

    def attitude_target(self, type_mask: int, q: tuple[float, float, float, float], thrust: float) -> None:
        """SET_ATTITUDE_TARGET, already addressed to this vehicle."""
        decoded = decode_attitude_target(self.profile, type_mask, q, thrust)
        if isinstance(decoded, Rejection):
            self._reject(decoded)
            return
        in_control = self.mode.name == self.profile.control_mode
        if self.profile is ARDUPILOT and not in_control:
            self._reject(Rejection("mode", f"SET_ATTITUDE_TARGET is honoured in GUIDED only (mode {self.mode.name})"))
            return
        self.targets.accept(decoded, self.time_s, in_control)  # PX4 outside OFFBOARD: only the offboard signal

    def set_param(self, name: str, value: float) -> str | None:
        """PARAM_SET; returns None or why it was refused. Limits take effect at once; a
        reboot-required parameter (SCHED_LOOP_RATE) is stored and said to wait for a
        reboot, which this SITL never does (set it in the config instead)."""
        err = self.params.set(name, value)
        param = self.params.get(name)
        if err is not None:
            self.say(Severity.WARNING, f"PARAM_SET refused: {err}")
        elif param is not None and param.reboot_required:
            self.say(Severity.INFO, f"{name} takes effect after a reboot (SITL: set it in the config)")
        return err

    # -- modes -------------------------------------------------------------------------

    def _enter(self, spec: ModeSpec) -> None:
        here = (self.truth.north_m, self.truth.east_m)
        previous = self.mode
        self.mode = spec
        targets = self.targets
        targets.release()
        if spec.name == "OFFBOARD" and targets.last_command is not None and targets.last_s is not None:
            targets.force(targets.last_command, targets.last_s)  # PX4 flies the latest setpoint of the stream
            targets.were_fresh = True
        if spec.nav is Nav.MISSION:  # resume at the current item; from the start once finished
            self.nav.leg_start = here
            self._start_item(self.mission.first_seq if self.mission.finished else self.mission.current)
        elif spec.name == self.profile.rtl_mode:
            self.nav.orbit_center = (0.0, 0.0)
        else:  # LOITER, CIRCLE, GUIDED: about where the mode was entered
            self.nav.orbit_center = here
        if previous is not spec:
            self.say(Severity.INFO, f"Mode {spec.name}")

    # -- the step ----------------------------------------------------------------------

    def roll_loop(self) -> dynamics.RollLoop:
        return dynamics.RollLoop(
            airspeed_m_s=self.longitudinal.airspeed_m_s,
            roll_limit_rad=math.radians(self.params.value(self.profile.roll_limit_param)),
            roll_time_constant_s=self.params.value("ROLL_TCONST_S"),
            roll_rate_limit_rad_s=math.radians(self.params.value("ROLL_RATE_MAX")),
            second_order=self.config.autopilot.roll_response == "second_order",
            natural_frequency_rad_s=self.params.value("ROLL_NATFREQ"),
            damping_ratio=self.params.value("ROLL_DAMPING"),
        )

    def _orbit_roll(self, radius_m: float | None = None) -> float:
        r = radius_m if radius_m is not None else self.params.value(self.profile.loiter_radius_param)
        return self.nav.orbit_roll(self.truth, self.longitudinal.airspeed_m_s, r)

    def _mission_roll(self) -> float:
        """AUTO / MISSION: fly the current item (sitl.mission says which are flown)."""
        m = self.mission
        if m.finished:
            return self._mission_end()
        leg = m.leg()
        if leg.altitude_m is not None:
            self.altitude_ref_m = leg.altitude_m
        if leg.command == MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._enter(self.profile.mode(self.profile.rtl_mode))
            return self._orbit_roll()
        target = leg.target_ne_m if leg.target_ne_m is not None else self.nav.leg_start
        if leg.command == MAV.MAV_CMD_NAV_LOITER_UNLIM:
            self.nav.orbit_center = target
            return self._orbit_roll(leg.radius_m)
        roll = self.nav.waypoint_roll(self.truth, self.longitudinal.airspeed_m_s, target, m.next_waypoint_ne())
        if roll is not None:
            return roll
        self.reached.append(leg.seq)
        self.say(Severity.INFO, f"Reached waypoint #{leg.seq}")
        self._start_item(leg.seq + 1)
        return self._mission_roll()  # bounded: each call starts a later item

    def _mission_end(self) -> float:
        if self.profile is ARDUPILOT:
            self.say(Severity.INFO, "Mission complete, changing mode to RTL")
            self._enter(self.profile.mode(self.profile.rtl_mode))
        else:
            self.say(Severity.INFO, "Mission finished, loitering")
            self._enter(self.profile.mode(self.profile.loiter_mode))
            last = self.mission.last_waypoint_ne()
            if last is not None:
                self.nav.orbit_center = last
        return self._orbit_roll()

    def _start_item(self, seq: int) -> None:
        dos, notes = self.mission.start(seq)
        for note in notes:
            self.say(Severity.INFO, note)
        for item in dos:
            self.change_speed(item.param1, item.param2, item.param3)

    # -- the mission, for sitl.mission_protocol (MissionHost) ----------------------------

    def mission_items(self) -> list[MissionItem]:
        return self.mission.items

    def mission_current(self) -> int:
        return self.mission.current

    def store_mission(self, items) -> None:
        """A completed upload. ArduPilot goes on at the current index; PX4 makes the item
        flagged current (else the first) current."""
        current = self.mission.current
        if self.profile is PX4:
            current = next((it.seq for it in items if it.current == 1), 0)
        self.mission.replace(items)
        self._set_current(current)

    def clear_mission(self) -> bool:
        if self.profile is ARDUPILOT and self.mode.nav is Nav.MISSION:
            return False  # AP_Mission::clear refuses while the mission runs
        self.mission.replace([])
        self.mission.current = self.mission.first_seq
        return True

    def set_mission_current(self, seq: int) -> bool:
        n = len(self.mission.items)
        if seq >= n or (self.profile is ARDUPILOT and n <= 1):
            return False
        self._set_current(seq)
        return True

    def _set_current(self, seq: int) -> None:
        if self.mode.nav is Nav.MISSION:
            self.nav.leg_start = (self.truth.north_m, self.truth.east_m)
            self._start_item(seq)
        else:  # the next AUTO resumes there
            self.mission.current = max(seq, self.mission.first_seq)

    def guided_item(self, item: MissionItem) -> bool:
        """ArduPlane's MISSION_ITEM_INT with current 2 (guided goto, GUIDED only) or 3
        (altitude change)."""
        leg = item_leg(item, self.config.home)
        if item.current == 3:
            if leg.altitude_m is None:
                return False
            self.altitude_ref_m = leg.altitude_m
            return True
        if self.mode.name != self.profile.control_mode or leg.target_ne_m is None:
            return False
        self.nav.orbit_center = leg.target_ne_m
        if leg.altitude_m is not None:
            self.altitude_ref_m = leg.altitude_m
        return True

    # -- guided commands ---------------------------------------------------------------

    def change_speed(self, speed_type: float, speed_m_s: float, throttle_pct: float) -> bool:
        """DO_CHANGE_SPEED as ArduPlane's do_change_speed: type 0 airspeed (-2: back to
        the cruise parameter; else within that parameter's range), type 1 ground speed
        (the airspeed's floor, no wind here); a throttle in (0, 100] % sets
        TRIM_THROTTLE. False: nothing changed."""
        limits = self.params.get(self.profile.airspeed_param)
        assert limits is not None
        if int(speed_type) == 0:
            if speed_m_s == -2.0:
                self.airspeed_target_m_s = None
                return True
            if limits.min_value <= speed_m_s <= limits.max_value:
                self.airspeed_target_m_s = float(speed_m_s)
                self.say(Severity.INFO, f"Set airspeed {int(speed_m_s)} m/s")
                return True
        elif int(speed_type) == 1 and 0.0 <= speed_m_s <= limits.max_value:
            self.say(Severity.INFO, f"Set groundspeed {int(speed_m_s)}")
            self.min_groundspeed_m_s = float(speed_m_s)
            return True
        if 0.0 < throttle_pct <= 100.0:
            self.say(Severity.INFO, f"Set throttle {int(throttle_pct)}")
            self.params.set("TRIM_THROTTLE", throttle_pct)
            return True
        return False

    def airspeed_target(self) -> float:
        """The airspeed the autopilot holds: DO_CHANGE_SPEED's, else the cruise parameter,
        raised to the minimum ground speed."""
        cruise = self.airspeed_target_m_s
        if cruise is None:
            cruise = self.params.value(self.profile.airspeed_param)
        return max(cruise, self.min_groundspeed_m_s)

    def reposition(self, lat_e7: int, lon_e7: int, altitude_m: float | None, change_mode: bool) -> Result:
        """DO_REPOSITION (a guided goto): ArduPlane takes it in GUIDED, or switches to
        GUIDED with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, and loiters about the point at
        the loiter radius; PX4 holds (LOITER) about it. ``altitude_m`` above home (None:
        keep). A point outside +-90/+-180 deg, or at exactly 0, 0 (an unset location:
        ArduPilot's Location::sanitize would put the aircraft's own position there, and
        ArduPlane refuses the command rather than fly to it), is DENIED."""
        if abs(lat_e7) > 900_000_000 or abs(lon_e7) > 1_800_000_000 or (lat_e7 == 0 and lon_e7 == 0):
            return Result.DENIED
        if self.profile is ARDUPILOT:
            if not change_mode and self.mode.name != self.profile.control_mode:
                self.say(Severity.WARNING, "DO_REPOSITION outside GUIDED needs MAV_DO_REPOSITION_FLAGS_CHANGE_MODE")
                return Result.FAILED
            wanted = self.profile.control_mode
        else:
            wanted = self.profile.loiter_mode
        if self.mode.name != wanted:
            self.request_mode(wanted)
        h = self.config.home
        self.nav.orbit_center = global_to_ned(lat_e7 * 1e-7, lon_e7 * 1e-7, h.lat_deg, h.lon_deg)
        if altitude_m is not None:
            self.altitude_ref_m = altitude_m
        return Result.ACCEPTED

    def change_altitude(self, altitude_m: float) -> Result:
        """DO_CHANGE_ALTITUDE: the altitude held in GUIDED (above home)."""
        if self.mode.name != self.profile.control_mode:
            self.say(Severity.WARNING, f"DO_CHANGE_ALTITUDE is honoured in {self.profile.control_mode} only")
            return Result.FAILED
        self.altitude_ref_m = altitude_m
        return Result.ACCEPTED

    def position_target(self, type_mask: int, lat_e7: int, lon_e7: int, altitude_m: float) -> bool:
        """SET_POSITION_TARGET_GLOBAL_INT in GUIDED: a clear position bit (1, 2) moves the
        guided point, a clear altitude bit (4) the altitude held (above home). Outside
        GUIDED it is ignored, as ArduPlane ignores it, and the SITL says why (at most
        once per :data:`TEXT_REPEAT_S`). False: ignored."""
        if self.mode.name != self.profile.control_mode:
            self._reject(Rejection("position_target", "SET_POSITION_TARGET_GLOBAL_INT is honoured in "
                                                      f"{self.profile.control_mode} only (mode {self.mode.name})"))
            return False
        if not type_mask & 0b11:
            h = self.config.home
            self.nav.orbit_center = global_to_ned(lat_e7 * 1e-7, lon_e7 * 1e-7, h.lat_deg, h.lon_deg)
        if not type_mask & 0b100:
            self.altitude_ref_m = altitude_m
        return True

    def _timeout_s(self) -> float:
        return self.params.value(self.profile.timeout_param)

    def _companion_roll(self) -> float:
        """Roll in the control mode, and the timeout / signal-loss handling. The loiter
        about the guided point is navigated all along (ArduPlane's GUIDED runs it under a
        forced roll), so its output is reported and ready when the targets stop."""
        loiter_roll = self._orbit_roll()
        roll, pitch, throttle = self.targets.fresh(self.time_s, self._timeout_s())
        fresh = roll is not None or pitch is not None or throttle is not None
        timeout = self._timeout_s()
        if self.profile is PX4 and not fresh:
            self.say(Severity.CRITICAL, f"Failsafe: offboard signal lost for {timeout:g} s, holding (loiter)")
            self._enter(self.profile.mode(self.profile.loiter_mode))
            return self._orbit_roll()
        if self.targets.were_fresh and not fresh:
            self.say(Severity.WARNING, f"GUIDED: no attitude target for {timeout:g} s, loitering at the guided point")
        elif fresh and not self.targets.were_fresh and self.targets.last_s is not None:
            self.say(Severity.INFO, f"{self.mode.name}: following attitude targets")
        self.targets.were_fresh = fresh
        return roll if roll is not None else loiter_roll

    def _longitudinal_commands(self, in_control: bool) -> tuple[float, float]:
        hold = hold_pitch_thrust(
            self.longitudinal.altitude_m, self.longitudinal.airspeed_m_s, self.altitude_ref_m,
            self.airspeed_target(), self._hold_gains(),
        )
        _, forced_pitch, forced_throttle = self.targets.fresh(self.time_s, self._timeout_s())
        pitch = forced_pitch if in_control and forced_pitch is not None else hold.pitch_rad
        throttle = forced_throttle if in_control and forced_throttle is not None else hold.throttle
        return pitch, throttle

    def _hold_gains(self) -> HoldGains:
        return dataclasses.replace(
            HoldGains(), trim_throttle=self.params.value("TRIM_THROTTLE") / 100.0,
            full_throttle_accel_m_s2=self.airframe.full_throttle_accel_m_s2,
            pitch_limit_rad=self.airframe.pitch_limit_rad,
        )

    def step(self, dt_s: float) -> None:
        """Fly ``dt_s``: the mode's commands, then the inner loops and eq (1).

        Time is counted in steps (time_s = steps * dt_s), so it does not drift.
        """
        self._read_mode_switch()
        nav = self.mode.nav
        if nav is Nav.COMPANION:
            roll = self._companion_roll()
        elif nav is Nav.MISSION:
            roll = self._mission_roll()
        else:
            roll = self._orbit_roll()
        in_control = self.mode.nav is Nav.COMPANION
        pitch, throttle = self._longitudinal_commands(in_control)
        loop = self.roll_loop()
        self.roll_cmd_rad = gd.limit_roll(roll, loop.roll_limit_rad)
        self.pitch_cmd_rad, self.throttle_cmd = pitch, throttle
        self.truth = dynamics.step(self.truth, self.roll_cmd_rad, loop, dt_s)
        self.longitudinal = dynamics.step_longitudinal(self.longitudinal, pitch, throttle, self.airframe, dt_s)
        self.battery.step(throttle, dt_s)
        self._steps += 1
        self.time_s = self._steps * dt_s

    def snapshot(self) -> Snapshot:
        """The state now; the rates are the body rates p, q, r (what the real autopilots put
        in ATTITUDE), from the Euler rates of the model at this instant."""
        s, lon = self.truth, self.longitudinal
        p, q, r = body_rates_from_euler(
            s.roll_rad, lon.pitch_rad, s.roll_rate_rad_s, lon.pitch_rate_rad_s,
            dynamics.turn_rate_rad_s(lon.airspeed_m_s, s.roll_rad),
        )
        return Snapshot(
            time_s=self.time_s, north_m=s.north_m, east_m=s.east_m, altitude_m=lon.altitude_m,
            heading_rad=s.heading_rad, roll_rad=s.roll_rad, pitch_rad=lon.pitch_rad,
            airspeed_m_s=lon.airspeed_m_s, p_rad_s=p, q_rad_s=q, r_rad_s=r, throttle=self.throttle_cmd,
            mode=self.mode.name, custom_mode=self.mode.custom_mode, base_flags=self.mode.base_flags,
            **self.mission_status(), roll_cmd_rad=self.roll_cmd_rad, pitch_cmd_rad=self.pitch_cmd_rad,
            altitude_ref_m=self.altitude_ref_m, airspeed_ref_m_s=self.airspeed_target(), nav=self.nav.output,
            rc_us=self.rc_channels(), battery=self.battery.state(),
        )

    # -- RC input (sitl.rc) ------------------------------------------------------------

    def _override_time_s(self) -> float:
        p = self.params.get("RC_OVERRIDE_TIME")
        return p.value if p is not None else 0.0

    def rc_channels(self) -> tuple[int, ...]:
        """RC channels 1-16 now, overrides included, us."""
        return self.rc.values(self.time_s, self._override_time_s())

    def rc_override(self, values_us) -> None:
        """RC_CHANNELS_OVERRIDE from the ground station the vehicle obeys (ArduPilot)."""
        self.rc.override(values_us, self.time_s)

    def _read_mode_switch(self) -> None:
        """ArduPlane's flight-mode switch: a new band on FLTMODE_CH selects FLTMODEn (a
        pilot's mode change, which always wins over a companion's GUIDED)."""
        if self.profile is not ARDUPILOT:
            return
        position = self.rc.mode_switch(int(self.params.value("FLTMODE_CH")), self.time_s, self._override_time_s())
        if position is not None:
            number = int(self.params.value(f"FLTMODE{position + 1}"))
            self.say(Severity.INFO, f"RC mode switch: position {position + 1}, FLTMODE{position + 1} = {number}")
            self.request_custom_mode(number)

    def mission_status(self) -> dict[str, int]:
        """MISSION_CURRENT's fields now (see :class:`Snapshot`)."""
        seq, total, state, mode = self.mission_status_key()
        return {"mission_seq": seq, "mission_total": total, "mission_state": state, "mission_mode": mode}

    def mission_status_key(self) -> tuple[int, int, int, int]:
        """MISSION_CURRENT's seq, total, mission_state, mission_mode now."""
        m = self.mission
        n = len(m.items)
        in_mission = self.mode.nav is Nav.MISSION
        if n - m.first_seq <= 0:
            state = MAV.MISSION_STATE_NO_MISSION
        elif m.finished:
            state = MAV.MISSION_STATE_COMPLETE
        elif in_mission:
            state = MAV.MISSION_STATE_ACTIVE
        else:
            state = MAV.MISSION_STATE_PAUSED if m.current > m.first_seq else MAV.MISSION_STATE_NOT_STARTED
        total = max(n - 1, 0) if self.profile is ARDUPILOT else (n if n > 0 else 65535)
        return max(min(m.current, n - 1), 0), total, state, 1 if in_mission else 2
