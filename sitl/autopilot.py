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
one per reason every :data:`sitl.targets.TEXT_REPEAT_S` with the number suppressed; and the
GUIDED_TIMEOUT / offboard-loss fallback is announced in a STATUSTEXT, which the real
autopilots do not do.

Own navigation (AUTO, LOITER, RTL, GUIDED without targets) is sitl.navigator: the
companion's pure path laws (companion.navigation: straight lines with half-plane
switching, the orbit law), turned into roll by the course loop
tan(phi) = V k_chi (chi_c - psi) / g.

Where each rule lives: the profiles' modes, numbers and request answers in
sitl.profiles; parameters and the loops they set in sitl.parameters; the type_mask
rules and the held targets in sitl.targets; the control mode (targets, timeout,
offboard loss) in sitl.control_mode; the guided commands in sitl.guided; what AUTO
flies and the mission protocol's host in sitl.auto; this module joins them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion import guidance as gd
from companion.attitude import body_rates_from_euler
from companion.config import MissionConfig
from companion.longitudinal import hold_pitch_thrust
from sitl import dynamics
from sitl.auto import AutoMission
from sitl.battery import Battery, BatteryState
from sitl.control_mode import CompanionControl
from sitl.guided import GuidedCommands
from sitl.mission import Mission, mission_from_config
from sitl.navigator import Navigator, NavOutput
from sitl.parameters import hold_gains, make_parameters, roll_loop
from sitl.profiles import (
    ARDUPILOT,
    CUSTOM_MODE_ENABLED,
    PX4,
    ModeSpec,
    Nav,
    Profile,
    Result,
    Severity,
    px4_mode_request,
)
from sitl.rc import RcInput
from sitl.targets import Rejection, RejectionTexts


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

    Inputs: :meth:`request_mode`, :meth:`set_param`, and its parts' (the companion's
    targets: :attr:`control`, sitl.control_mode; the guided commands: :attr:`guided`,
    sitl.guided; the mission: :attr:`auto`, sitl.auto, the mission protocol's host);
    :meth:`step` advances the aircraft. Outputs: :meth:`snapshot` and the STATUSTEXTs
    collected in :attr:`texts` (the caller sends and clears them). It holds what the
    parts share (the mode, the guided point in :attr:`nav`, the altitude held, the
    parameters, the aircraft's state), the mode changes, which touch every part
    (:meth:`enter`), the RC input (sitl.rc: overrides, the flight-mode switch) and the
    step that joins them in the order of the block diagram; its own navigation is
    sitl.navigator, the loops the parameters set sitl.parameters, the dynamics
    sitl.dynamics.

    About 180 lines, over the house's ~150: the state the parts share (``__init__``),
    the mode requests by name and by number with the one mode change every part reacts
    to, the step and the snapshot, which read every part. Each is a few lines that call
    the parts; apart, they would each need all of the shared state again.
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
        self.auto = AutoMission(self)
        self.guided = GuidedCommands(self)
        self.control = CompanionControl(self)
        self.texts: list[tuple[Severity, str]] = []
        self._rejections = RejectionTexts()
        self.mode = profile.mode(profile.initial_mode)
        self.roll_cmd_rad = 0.0
        self.pitch_cmd_rad = 0.0
        self.throttle_cmd = self.airframe.trim_throttle
        self.loop_rate_hz = config.autopilot.loop_rate_hz
        """ArduPilot's SCHED_LOOP_RATE in force (latched at boot, as ArduPilot does)."""
        self.radio = RadioControl(self)
        self.battery = Battery(config.sim.battery_capacity_mah, config.sim.battery_cells)
        self.enter(self.mode)

    # -- inputs ------------------------------------------------------------------------

    def say(self, severity: Severity, text: str) -> None:
        self.texts.append((severity, text))

    def reject(self, rejection: Rejection) -> None:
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
        if not self.control.may_enter(spec):
            return Result.TEMPORARILY_REJECTED, "no offboard signal"
        if spec is not self.mode:
            self.enter(spec)
        return Result.ACCEPTED, ""

    def request_custom_mode(self, custom_mode: int, base_mode: int = CUSTOM_MODE_ENABLED) -> tuple[Result, str]:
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

    def enter(self, spec: ModeSpec) -> None:
        here = (self.truth.north_m, self.truth.east_m)
        previous = self.mode
        self.mode = spec
        self.control.entered(spec)
        if spec.nav is Nav.MISSION:
            self.auto.resume(here)
        elif spec.name == self.profile.rtl_mode:
            self.nav.orbit_center = (0.0, 0.0)
        else:  # LOITER, CIRCLE, GUIDED: about where the mode was entered
            self.nav.orbit_center = here
        if previous is not spec:
            self.say(Severity.INFO, f"Mode {spec.name}")

    # -- the step ----------------------------------------------------------------------

    def orbit_roll(self, radius_m: float | None = None) -> float:
        r = radius_m if radius_m is not None else self.params.value(self.profile.loiter_radius_param)
        return self.nav.orbit_roll(self.truth, self.longitudinal.airspeed_m_s, r)

    def _longitudinal_commands(self, in_control: bool) -> tuple[float, float]:
        hold = hold_pitch_thrust(
            self.longitudinal.altitude_m, self.longitudinal.airspeed_m_s, self.altitude_ref_m,
            self.guided.airspeed_target(), hold_gains(self.params, self.airframe),
        )
        forced_pitch, forced_throttle = self.control.forced_pitch_throttle()
        pitch = forced_pitch if in_control and forced_pitch is not None else hold.pitch_rad
        throttle = forced_throttle if in_control and forced_throttle is not None else hold.throttle
        return pitch, throttle

    def step(self, dt_s: float) -> None:
        """Fly ``dt_s``: the mode's commands, then the inner loops and eq (1).

        Time is counted in steps (time_s = steps * dt_s), so it does not drift.
        """
        self.radio.read_mode_switch()
        nav = self.mode.nav
        if nav is Nav.COMPANION:
            roll = self.control.roll()
        elif nav is Nav.MISSION:
            roll = self.auto.roll()
        else:
            roll = self.orbit_roll()
        in_control = self.mode.nav is Nav.COMPANION
        pitch, throttle = self._longitudinal_commands(in_control)
        loop = roll_loop(self.params, self.profile, self.config, self.longitudinal.airspeed_m_s)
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
            **self.auto.status(), roll_cmd_rad=self.roll_cmd_rad, pitch_cmd_rad=self.pitch_cmd_rad,
            altitude_ref_m=self.altitude_ref_m, airspeed_ref_m_s=self.guided.airspeed_target(), nav=self.nav.output,
            rc_us=self.radio.channels(), battery=self.battery.state(),
        )


class RadioControl:
    """The RC input of one :class:`SimAutopilot`: the radio's channels and a ground
    station's overrides (sitl.rc), which last RC_OVERRIDE_TIME, and ArduPlane's
    flight-mode switch, read each step: a new band on FLTMODE_CH selects FLTMODEn (a
    pilot's mode change, which always wins over a companion's GUIDED)."""

    def __init__(self, autopilot: SimAutopilot):
        self._ap = autopilot
        self._input = RcInput()

    def _override_time_s(self) -> float:
        p = self._ap.params.get("RC_OVERRIDE_TIME")
        return p.value if p is not None else 0.0

    def channels(self) -> tuple[int, ...]:
        """RC channels 1-16 now, overrides included, us."""
        return self._input.values(self._ap.time_s, self._override_time_s())

    def override(self, values_us) -> None:
        """RC_CHANNELS_OVERRIDE from the ground station the vehicle obeys (ArduPilot)."""
        self._input.override(values_us, self._ap.time_s)

    def read_mode_switch(self) -> None:
        a = self._ap
        if a.profile is not ARDUPILOT:
            return
        position = self._input.mode_switch(int(a.params.value("FLTMODE_CH")), a.time_s, self._override_time_s())
        if position is not None:
            number = int(a.params.value(f"FLTMODE{position + 1}"))
            a.say(Severity.INFO, f"RC mode switch: position {position + 1}, FLTMODE{position + 1} = {number}")
            a.request_custom_mode(number)
