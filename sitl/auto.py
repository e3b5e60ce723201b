"""What the simulated autopilot flies in AUTO / MISSION, and its mission as the protocol sees it.

The stored items and where AUTO is in them are sitl.mission's (pure); this part flies
the current item (a waypoint leg through sitl.navigator, LOITER_UNLIM, RETURN_TO_LAUNCH,
the DO commands started with a NAV item), ends the mission as each autopilot does
(ArduPlane: "Mission complete, changing mode to RTL"; PX4: loiter at the last
waypoint), and is the :class:`sitl.mission_protocol.MissionHost` the mission protocol
stores uploads in and reads downloads from. MISSION_CURRENT's fields are reported here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from sitl.mission_protocol import MAV, MissionItem
from sitl.profiles import ARDUPILOT, PX4, Nav, Severity

if TYPE_CHECKING:
    from sitl.autopilot import SimAutopilot


class AutoMission:
    """The mission of one :class:`sitl.autopilot.SimAutopilot`: flown in its mission
    mode, stored and read by the mission protocol."""

    def __init__(self, autopilot: SimAutopilot):
        self._ap = autopilot
        self.reached: list[int] = []
        """Seqs of mission items reached since the caller last took them (MISSION_ITEM_REACHED)."""

    # -- flying it ---------------------------------------------------------------------

    def resume(self, here_ne_m: tuple[float, float]) -> None:
        """The mission mode entered at ``here_ne_m``: on at the current item, from the
        start once finished."""
        m = self._ap.mission
        self._ap.nav.leg_start = here_ne_m
        self._start_item(m.first_seq if m.finished else m.current)

    def roll(self) -> float:
        """AUTO / MISSION: the roll that flies the current item (sitl.mission says which are flown)."""
        a, m = self._ap, self._ap.mission
        if m.finished:
            return self._end()
        leg = m.leg()
        if leg.altitude_m is not None:
            a.altitude_ref_m = leg.altitude_m
        if leg.command == MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            a.enter(a.profile.mode(a.profile.rtl_mode))
            return a.orbit_roll()
        target = leg.target_ne_m if leg.target_ne_m is not None else a.nav.leg_start
        if leg.command == MAV.MAV_CMD_NAV_LOITER_UNLIM:
            a.nav.orbit_center = target
            return a.orbit_roll(leg.radius_m)
        roll = a.nav.waypoint_roll(a.truth, a.longitudinal.airspeed_m_s, target, m.next_waypoint_ne())
        if roll is not None:
            return roll
        self.reached.append(leg.seq)
        a.say(Severity.INFO, f"Reached waypoint #{leg.seq}")
        self._start_item(leg.seq + 1)
        return self.roll()  # bounded: each call starts a later item

    def _end(self) -> float:
        a = self._ap
        if a.profile is ARDUPILOT:
            a.say(Severity.INFO, "Mission complete, changing mode to RTL")
            a.enter(a.profile.mode(a.profile.rtl_mode))
        else:
            a.say(Severity.INFO, "Mission finished, loitering")
            a.enter(a.profile.mode(a.profile.loiter_mode))
            last = a.mission.last_waypoint_ne()
            if last is not None:
                a.nav.orbit_center = last
        return a.orbit_roll()

    def _start_item(self, seq: int) -> None:
        dos, notes = self._ap.mission.start(seq)
        for note in notes:
            self._ap.say(Severity.INFO, note)
        for item in dos:
            self._ap.guided.change_speed(item.param1, item.param2, item.param3)

    # -- the MissionHost of sitl.mission_protocol ----------------------------------------

    def mission_items(self) -> list[MissionItem]:
        return self._ap.mission.items

    def mission_current(self) -> int:
        return self._ap.mission.current

    def store_mission(self, items: Sequence[MissionItem]) -> None:
        """A completed upload. ArduPilot goes on at the current index; PX4 makes the item
        flagged current (else the first) current."""
        m = self._ap.mission
        current = m.current
        if self._ap.profile is PX4:
            current = next((it.seq for it in items if it.current == 1), 0)
        m.replace(items)
        self._set_current(current)

    def clear_mission(self) -> bool:
        a = self._ap
        if a.profile is ARDUPILOT and a.mode.nav is Nav.MISSION:
            return False  # AP_Mission::clear refuses while the mission runs
        a.mission.replace([])
        a.mission.current = a.mission.first_seq
        return True

    def set_mission_current(self, seq: int) -> bool:
        n = len(self._ap.mission.items)
        if seq >= n or (self._ap.profile is ARDUPILOT and n <= 1):
            return False
        self._set_current(seq)
        return True

    def _set_current(self, seq: int) -> None:
        a = self._ap
        if a.mode.nav is Nav.MISSION:
            a.nav.leg_start = (a.truth.north_m, a.truth.east_m)
            self._start_item(seq)
        else:  # the next AUTO resumes there
            a.mission.current = max(seq, a.mission.first_seq)

    def guided_item(self, item: MissionItem) -> bool:
        """A guided goto or altitude item: sitl.guided's (the protocol hands it here)."""
        return self._ap.guided.mission_item(item)

    # -- MISSION_CURRENT ---------------------------------------------------------------

    def status(self) -> dict[str, int]:
        """MISSION_CURRENT's fields now (see :class:`sitl.autopilot.Snapshot`)."""
        seq, total, state, mode = self.status_key()
        return {"mission_seq": seq, "mission_total": total, "mission_state": state, "mission_mode": mode}

    def status_key(self) -> tuple[int, int, int, int]:
        """MISSION_CURRENT's seq, total, mission_state, mission_mode now."""
        a, m = self._ap, self._ap.mission
        n = len(m.items)
        in_mission = a.mode.nav is Nav.MISSION
        if n - m.first_seq <= 0:
            state = MAV.MISSION_STATE_NO_MISSION
        elif m.finished:
            state = MAV.MISSION_STATE_COMPLETE
        elif in_mission:
            state = MAV.MISSION_STATE_ACTIVE
        else:
            state = MAV.MISSION_STATE_PAUSED if m.current > m.first_seq else MAV.MISSION_STATE_NOT_STARTED
        total = max(n - 1, 0) if a.profile is ARDUPILOT else (n if n > 0 else 65535)
        return max(min(m.current, n - 1), 0), total, state, 1 if in_mission else 2
