"""The simulated autopilot's guided commands: where GUIDED goes, the altitude and airspeed held.

DO_REPOSITION (a guided goto), DO_CHANGE_SPEED, DO_CHANGE_ALTITUDE,
SET_POSITION_TARGET_GLOBAL_INT and ArduPlane's guided MISSION_ITEM_INT (current 2 or 3),
each as ArduPlane's GCS_MAVLINK_Plane / GCS_Common handle it (PX4 where it differs). No
sockets: sitl.mav.mission decodes the messages and calls these; what they move (the
guided point, the mode, the altitude held) belongs to :class:`sitl.autopilot.SimAutopilot`,
which this part is given; the airspeed held is this part's own.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from companion.geo import global_to_ned
from sitl.mission import item_leg
from sitl.mission_protocol import MissionItem
from sitl.profiles import ARDUPILOT, Result, Severity
from sitl.targets import Rejection

if TYPE_CHECKING:
    from sitl.autopilot import SimAutopilot


class GuidedCommands:
    """The guided commands of one :class:`sitl.autopilot.SimAutopilot`, and the airspeed
    it holds (DO_CHANGE_SPEED's, else the cruise parameter)."""

    def __init__(self, autopilot: SimAutopilot):
        self._ap = autopilot
        self.airspeed_target_m_s: float | None = None
        """DO_CHANGE_SPEED's airspeed; None: the cruise-airspeed parameter."""
        self.min_groundspeed_m_s = 0.0
        """DO_CHANGE_SPEED's ground speed (ArduPlane's MIN_GNDSPD; no wind: the airspeed's floor)."""

    def _in_control_mode(self) -> bool:
        return self._ap.mode.name == self._ap.profile.control_mode

    def mission_item(self, item: MissionItem) -> bool:
        """ArduPlane's MISSION_ITEM_INT with current 2 (guided goto, GUIDED only) or 3
        (altitude change)."""
        a = self._ap
        leg = item_leg(item, a.config.home)
        if item.current == 3:
            if leg.altitude_m is None:
                return False
            a.altitude_ref_m = leg.altitude_m
            return True
        if not self._in_control_mode() or leg.target_ne_m is None:
            return False
        a.nav.orbit_center = leg.target_ne_m
        if leg.altitude_m is not None:
            a.altitude_ref_m = leg.altitude_m
        return True

    def change_speed(self, speed_type: float, speed_m_s: float, throttle_pct: float) -> bool:
        """DO_CHANGE_SPEED as ArduPlane's do_change_speed: type 0 airspeed (-2: back to
        the cruise parameter; else within that parameter's range), type 1 ground speed
        (the airspeed's floor, no wind here); a throttle in (0, 100] % sets
        TRIM_THROTTLE. False: nothing changed."""
        a = self._ap
        limits = a.params.get(a.profile.airspeed_param)
        assert limits is not None
        if int(speed_type) == 0:
            if speed_m_s == -2.0:
                self.airspeed_target_m_s = None
                return True
            if limits.min_value <= speed_m_s <= limits.max_value:
                self.airspeed_target_m_s = float(speed_m_s)
                a.say(Severity.INFO, f"Set airspeed {int(speed_m_s)} m/s")
                return True
        elif int(speed_type) == 1 and 0.0 <= speed_m_s <= limits.max_value:
            a.say(Severity.INFO, f"Set groundspeed {int(speed_m_s)}")
            self.min_groundspeed_m_s = float(speed_m_s)
            return True
        if 0.0 < throttle_pct <= 100.0:
            a.say(Severity.INFO, f"Set throttle {int(throttle_pct)}")
            a.params.set("TRIM_THROTTLE", throttle_pct)
            return True
        return False

    def airspeed_target(self) -> float:
        """The airspeed the autopilot holds: DO_CHANGE_SPEED's, else the cruise parameter,
        raised to the minimum ground speed."""
        cruise = self.airspeed_target_m_s
        if cruise is None:
            cruise = self._ap.params.value(self._ap.profile.airspeed_param)
        return max(cruise, self.min_groundspeed_m_s)

    def reposition(self, lat_e7: int, lon_e7: int, altitude_m: float | None, change_mode: bool) -> Result:
        """DO_REPOSITION (a guided goto): ArduPlane takes it in GUIDED, or switches to
        GUIDED with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, and loiters about the point at
        the loiter radius; PX4 holds (LOITER) about it. ``altitude_m`` above home (None:
        keep). A point outside +-90/+-180 deg, or at exactly 0, 0 (an unset location:
        ArduPilot's Location::sanitize would put the aircraft's own position there, and
        ArduPlane refuses the command rather than fly to it), is DENIED."""
        a = self._ap
        if abs(lat_e7) > 900_000_000 or abs(lon_e7) > 1_800_000_000 or (lat_e7 == 0 and lon_e7 == 0):
            return Result.DENIED
        if a.profile is ARDUPILOT:
            if not change_mode and not self._in_control_mode():
                a.say(Severity.WARNING, "DO_REPOSITION outside GUIDED needs MAV_DO_REPOSITION_FLAGS_CHANGE_MODE")
                return Result.FAILED
            wanted = a.profile.control_mode
        else:
            wanted = a.profile.loiter_mode
        if a.mode.name != wanted:
            a.request_mode(wanted)
        self._move_guided_point(lat_e7, lon_e7)
        if altitude_m is not None:
            a.altitude_ref_m = altitude_m
        return Result.ACCEPTED

    def change_altitude(self, altitude_m: float) -> Result:
        """DO_CHANGE_ALTITUDE: the altitude held in GUIDED (above home)."""
        a = self._ap
        if not self._in_control_mode():
            a.say(Severity.WARNING, f"DO_CHANGE_ALTITUDE is honoured in {a.profile.control_mode} only")
            return Result.FAILED
        a.altitude_ref_m = altitude_m
        return Result.ACCEPTED

    def position_target(self, type_mask: int, lat_e7: int, lon_e7: int, altitude_m: float) -> bool:
        """SET_POSITION_TARGET_GLOBAL_INT in GUIDED: a clear position bit (1, 2) moves the
        guided point, a clear altitude bit (4) the altitude held (above home). Outside
        GUIDED it is ignored, as ArduPlane ignores it, and the SITL says why (at most
        once per :data:`sitl.targets.TEXT_REPEAT_S`). False: ignored."""
        a = self._ap
        if not self._in_control_mode():
            a.reject(Rejection("position_target", "SET_POSITION_TARGET_GLOBAL_INT is honoured in "
                                                  f"{a.profile.control_mode} only (mode {a.mode.name})"))
            return False
        if not type_mask & 0b11:
            self._move_guided_point(lat_e7, lon_e7)
        if not type_mask & 0b100:
            a.altitude_ref_m = altitude_m
        return True

    def _move_guided_point(self, lat_e7: int, lon_e7: int) -> None:
        h = self._ap.config.home
        self._ap.nav.orbit_center = global_to_ned(lat_e7 * 1e-7, lon_e7 * 1e-7, h.lat_deg, h.lon_deg)

