"""The simulated autopilot's control mode: the companion's attitude targets and their loss.

GUIDED (ArduPlane) or OFFBOARD (PX4) flies the axes the companion's SET_ATTITUDE_TARGETs
force (decoded and held by sitl.targets), each for the profile's timeout after its
last target; then ArduPlane loiters about the guided point and says so, and PX4 takes
its offboard-loss action (Position: a fixed wing loiters) with a failsafe text. PX4
enters OFFBOARD only with a setpoint stream (> 2 Hz) and flies its latest setpoint on
entry. The loiter about the guided point is navigated all along (ArduPlane's GUIDED
runs it under a forced roll), so its output is reported and ready when targets stop.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sitl.profiles import ARDUPILOT, PX4, ModeSpec, Severity
from sitl.targets import Rejection, TargetHold, decode_attitude_target

if TYPE_CHECKING:
    from sitl.autopilot import SimAutopilot


class CompanionControl:
    """The control mode of one :class:`sitl.autopilot.SimAutopilot`."""

    def __init__(self, autopilot: SimAutopilot):
        self._ap = autopilot
        self.targets = TargetHold()

    def _timeout_s(self) -> float:
        return self._ap.params.value(self._ap.profile.timeout_param)

    def in_control(self) -> bool:
        """The companion's targets fly the aircraft now (GUIDED / OFFBOARD)."""
        return self._ap.mode.name == self._ap.profile.control_mode

    def attitude_target(self, type_mask: int, q: tuple[float, float, float, float], thrust: float) -> None:
        """SET_ATTITUDE_TARGET, already addressed to this vehicle."""
        a = self._ap
        decoded = decode_attitude_target(a.profile, type_mask, q, thrust)
        if isinstance(decoded, Rejection):
            a.reject(decoded)
            return
        in_control = self.in_control()
        if a.profile is ARDUPILOT and not in_control:
            a.reject(Rejection("mode", f"SET_ATTITUDE_TARGET is honoured in GUIDED only (mode {a.mode.name})"))
            return
        self.targets.accept(decoded, a.time_s, in_control)  # PX4 outside OFFBOARD: only the offboard signal

    def may_enter(self, spec: ModeSpec) -> bool:
        """PX4 refuses OFFBOARD without a setpoint stream (and says so)."""
        if spec.name == "OFFBOARD" and not self.targets.signal_ok(self._ap.time_s):
            self._ap.say(Severity.WARNING,
                         "Switching to Offboard is currently not available: no setpoint stream (>2 Hz)")
            return False
        return True

    def entered(self, spec: ModeSpec) -> None:
        """A mode change: nothing forced any more, but PX4 flies the latest setpoint of the
        stream on entering OFFBOARD."""
        targets = self.targets
        targets.release()
        if spec.name == "OFFBOARD" and targets.last_command is not None and targets.last_s is not None:
            targets.force(targets.last_command, targets.last_s)
            targets.were_fresh = True

    def roll(self) -> float:
        """Roll in the control mode, and the timeout / signal-loss handling."""
        a = self._ap
        loiter_roll = a.orbit_roll()
        roll, pitch, throttle = self.targets.fresh(a.time_s, self._timeout_s())
        fresh = roll is not None or pitch is not None or throttle is not None
        timeout = self._timeout_s()
        if a.profile is PX4 and not fresh:
            a.say(Severity.CRITICAL, f"Failsafe: offboard signal lost for {timeout:g} s, holding (loiter)")
            a.enter(a.profile.mode(a.profile.loiter_mode))
            return a.orbit_roll()
        if self.targets.were_fresh and not fresh:
            a.say(Severity.WARNING, f"GUIDED: no attitude target for {timeout:g} s, loitering at the guided point")
        elif fresh and not self.targets.were_fresh and self.targets.last_s is not None:
            a.say(Severity.INFO, f"{a.mode.name}: following attitude targets")
        self.targets.were_fresh = fresh
        return roll if roll is not None else loiter_roll

    def forced_pitch_throttle(self) -> tuple[float | None, float | None]:
        """The pitch and throttle the targets force now (None: the autopilot's own hold)."""
        _, pitch, throttle = self.targets.fresh(self._ap.time_s, self._timeout_s())
        return pitch, throttle
