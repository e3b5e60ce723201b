"""The RC avoidance switch, read from the vehicle's RC_CHANNELS, and what it does to the control state.

``link.avoidance_switch_channel`` arms and disarms the companion: at or above
``link.avoidance_switch_threshold_us`` it is armed; below it, or not reported for
``link.link_timeout_s``, it is disarmed. Until the first RC_CHANNELS has had
``link.link_timeout_s`` to arrive the switch reads disarmed without a word.

Disarmed, the companion stands by, handing a control it holds back to the autopilot's
mission mode (AUTO / MISSION; companion.handover), and says so; armed again, it watches
(WAITING) and may take control. A standby for a pilot's mode change stays a standby
whatever the switch does.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable

from companion.config import Link
from companion.control import COMMANDING, ControlState
from companion.ground import SEVERITY_INFO, SEVERITY_NOTICE
from companion.link.base import VehicleTelemetry


class AvoidanceSwitch:
    """The switch's position, when it changed, and the control state it sets (module docstring)."""

    def __init__(self, lk: Link, telemetry: VehicleTelemetry, say: Callable[[int, str], None],
                 set_state: Callable[[ControlState, str], None], to_mission: Callable[[], Awaitable[str]]) -> None:
        self._lk = lk
        self._tel = telemetry
        self._say = say
        self._set_state = set_state
        self._to_mission = to_mission
        """Hands a control the companion holds to the mission mode; says how that went."""
        self._switched_off = False
        """Standing by because the switch disarmed avoidance (re-arming ends it)."""
        self._armed: bool | None = None
        """The switch as last said (None: not read yet, or no switch)."""
        self._from_s: float | None = None
        """Vehicle time the switch was first looked at."""

    def read(self, now_s: float) -> tuple[bool, str] | None:
        """The switch at ``now_s``: (armed, what it reads), or None without one."""
        lk = self._lk
        channel = lk.avoidance_switch_channel
        if not channel:
            return None
        pulse = self._tel.rc_channel_us(channel, now_s, lk.link_timeout_s)
        if pulse is None:
            if not self._tel.rc_heard:
                return False, f"no RC_CHANNELS from the vehicle in {lk.link_timeout_s:g} s"
            return False, f"RC channel {channel} not reported for {lk.link_timeout_s:g} s"
        if pulse >= lk.avoidance_switch_threshold_us:
            return True, f"RC channel {channel} at {pulse} us"
        return False, f"RC channel {channel} at {pulse} us, below {lk.avoidance_switch_threshold_us} us"

    def look(self, now_s: float) -> tuple[bool, str | None]:
        """(armed, what it reads if that changed, else None); armed without a switch."""
        switch = self.read(now_s)
        if switch is None:
            return True, None
        armed, reading = switch
        if self._from_s is None:
            self._from_s = now_s
        if not (armed or self._tel.rc_heard) and now_s - self._from_s < self._lk.link_timeout_s:
            return False, None  # the first RC_CHANNELS is on its way: not armed, not worth a word yet
        if armed == self._armed:
            return armed, None
        self._armed = armed
        return armed, reading

    async def follow(self, now_s: float, state: ControlState) -> bool:
        """Arm or disarm avoidance in ``state`` by the switch (module docstring); False while disarmed."""
        armed, reading = self.look(now_s)
        if reading is None:
            return armed
        if armed:
            if self._switched_off:
                self._switched_off = False
                self._set_state(ControlState.WAITING, f"avoidance armed ({reading}): watching")
            else:
                self._say(SEVERITY_INFO, f"avoidance armed ({reading})")
            return True
        if state in COMMANDING:
            handed = await self._to_mission()
            self._switched_off = True
            self._set_state(ControlState.STANDBY, f"avoidance disarmed ({reading}): {handed}")
        elif state in (ControlState.WAITING, ControlState.WATCHING):
            self._switched_off = True
            self._set_state(ControlState.STANDBY, f"avoidance disarmed ({reading}): not taking control")
        else:
            self._say(SEVERITY_NOTICE, f"avoidance disarmed ({reading}); {state.value} already")
        return False
