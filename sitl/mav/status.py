"""What the autopilot is doing, for a ground station: its navigation, targets, RC, battery, estimator.

Builders of the messages a ground station and MAVSDK expect of a fixed wing beyond
its state (sitl.mav.telemetry has those), each from an autopilot snapshot (pure), with
the fields as the real autopilots fill them:

NAV_CONTROLLER_OUTPUT (ArduPlane GCS_MAVLINK_Plane::send_nav_controller_output; PX4
    MavlinkStreamNavControllerOutput): nav_roll / nav_pitch the roll and pitch the
    autopilot tracks (deg); nav_bearing the own navigation's commanded course
    (-180..180 deg); target_bearing the bearing to the point it navigates to (the
    waypoint, or the loiter / guided point: ArduPlane 0..360, PX4 -180..180); wp_dist
    the distance to it (m, at most 65535). The errors differ in sign and unit:
    ArduPlane alt_error = altitude held - altitude (m), aspd_error = airspeed held -
    airspeed in cm/s ("incorrect units", its PR#7933: airspeed_error * 100),
    xtrack_error its L1's A_air x AB (m, positive left of the leg); PX4 alt_error =
    altitude - altitude held, aspd_error = airspeed - airspeed held (m/s, TECS's
    filtered less setpoint), xtrack_error its L1's AB x A_air (positive right). In a
    loiter xtrack_error is the distance outside the circle on both.
POSITION_TARGET_GLOBAL_INT: the point the own navigation flies to (in GUIDED the
    guided point) with the altitude held above mean sea level. ArduPlane
    (send_position_target_global_int): MAV_FRAME_GLOBAL, everything but the position
    ignored. PX4 (MavlinkStreamPositionTargetGlobalInt): MAV_FRAME_GLOBAL_INT, type_mask
    0, and nothing at all without position control (OFFBOARD attitude).
ATTITUDE_TARGET: the roll and pitch the autopilot tracks with the present heading,
    as a quaternion by the same convention as ATTITUDE_QUATERNION
    (companion.link.quaternion), body rates ignored (type_mask 7: the SITL has no rate
    setpoint; PX4 sends its rate setpoint with type_mask 0), thrust = throttle. PX4
    streams it; ArduPlane sends it only for a quadplane in VTOL flight, so on the
    ArduPilot profile it is the SITL's addition, for a ground station to compare the
    roll commanded with the roll flown.
RC_CHANNELS: the 16 channels as the autopilot reads them (sitl.rc), chan17/18
    UINT16_MAX (unused), rssi 255 (unknown).
BATTERY_STATUS: the model of sitl.battery (cell voltages, current, charge and energy
    drawn, remaining, time remaining at the present current).
EKF_STATUS_REPORT (ArduPilot) / ESTIMATOR_STATUS (PX4): a healthy, converged filter
    on perfect sensors: attitude, velocity, absolute and relative position flags set
    (no height above ground: no rangefinder), constant small test ratios.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from companion.config import MavlinkHome
from companion.geo import ned_to_global
from companion.guidance import wrap_pi
from companion.link.quaternion import euler_to_quaternion
from sitl import autopilot as ap
from sitl import profiles
from sitl.mav.link import MAV
from sitl.rc import NO_CHANGE

POSITION_TARGET_MASK = (
    MAV.POSITION_TARGET_TYPEMASK_VX_IGNORE | MAV.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | MAV.POSITION_TARGET_TYPEMASK_VZ_IGNORE | MAV.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | MAV.POSITION_TARGET_TYPEMASK_AY_IGNORE | MAV.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | MAV.POSITION_TARGET_TYPEMASK_YAW_IGNORE | MAV.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE | 0xF000
)
"""ArduPlane's: only the position is a target (0xF000, its "last byte")."""
ATTITUDE_TARGET_MASK = (
    MAV.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | MAV.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | MAV.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)
ESTIMATOR_FLAGS = (
    MAV.ESTIMATOR_ATTITUDE | MAV.ESTIMATOR_VELOCITY_HORIZ | MAV.ESTIMATOR_VELOCITY_VERT
    | MAV.ESTIMATOR_POS_HORIZ_REL | MAV.ESTIMATOR_POS_HORIZ_ABS | MAV.ESTIMATOR_POS_VERT_ABS
    | MAV.ESTIMATOR_PRED_POS_HORIZ_REL | MAV.ESTIMATOR_PRED_POS_HORIZ_ABS
)
"""ESTIMATOR_STATUS_FLAGS of a healthy filter with GPS (EKF_STATUS_FLAGS has the same bits)."""
TEST_RATIO = 0.05
"""The filter's innovation test ratios (< 0.5 is healthy to a ground station)."""
BATTERY_CELLS_IN_VOLTAGES = 10
"""BATTERY_STATUS.voltages holds 10 cells; cells 11-14 go in voltages_ext."""


def _deg_int(angle_rad: float) -> int:
    return int(round(math.degrees(angle_rad)))


def _distance_bearing(s: ap.Snapshot, target_ne_m: tuple[float, float]) -> tuple[float, float]:
    dn, de = target_ne_m[0] - s.north_m, target_ne_m[1] - s.east_m
    return math.hypot(dn, de), math.atan2(de, dn)


def nav_controller_output(m, s: ap.Snapshot, home: MavlinkHome, profile: profiles.Profile):
    nav = s.nav
    assert nav is not None, "a snapshot of the autopilot carries its navigation"
    distance_m, bearing_rad = _distance_bearing(s, nav.target_ne_m)
    target_bearing = _deg_int(bearing_rad)
    alt_error = s.altitude_ref_m - s.altitude_m
    aspd_error = s.airspeed_ref_m_s - s.airspeed_m_s
    xtrack = nav.crosstrack_m
    if profile is profiles.ARDUPILOT:
        target_bearing %= 360
        aspd_error *= 100.0
    else:
        alt_error, aspd_error = -alt_error, -aspd_error
        xtrack = -xtrack if nav.on_leg else xtrack
    return m.nav_controller_output_encode(
        math.degrees(s.roll_cmd_rad), math.degrees(s.pitch_cmd_rad), _deg_int(wrap_pi(nav.course_rad)),
        target_bearing, min(int(round(distance_m)), 65535), alt_error, aspd_error, xtrack)


def position_target_global_int(m, s: ap.Snapshot, home: MavlinkHome, profile: profiles.Profile):
    nav = s.nav
    assert nav is not None, "a snapshot of the autopilot carries its navigation"
    if profile is profiles.PX4 and s.mode == profile.control_mode:
        return None
    frame, mask = ((MAV.MAV_FRAME_GLOBAL, POSITION_TARGET_MASK) if profile is profiles.ARDUPILOT
                   else (MAV.MAV_FRAME_GLOBAL_INT, 0))
    lat, lon = ned_to_global(nav.target_ne_m[0], nav.target_ne_m[1], home.lat_deg, home.lon_deg)
    return m.position_target_global_int_encode(
        int(round(s.time_s * 1000.0)), frame, mask, int(round(lat * 1e7)),
        int(round(lon * 1e7)), home.alt_amsl_m + s.altitude_ref_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def attitude_target(m, s: ap.Snapshot, home: MavlinkHome, profile: profiles.Profile):
    q = euler_to_quaternion(s.roll_cmd_rad, s.pitch_cmd_rad, s.heading_rad)
    return m.attitude_target_encode(int(round(s.time_s * 1000.0)), ATTITUDE_TARGET_MASK, q, 0.0, 0.0, 0.0,
                                    s.throttle)


def rc_channels(m, s: ap.Snapshot, home: MavlinkHome, profile: profiles.Profile):
    return m.rc_channels_encode(int(round(s.time_s * 1000.0)), len(s.rc_us), *s.rc_us, NO_CHANGE, NO_CHANGE, 255)


def battery_status(m, s: ap.Snapshot, home: MavlinkHome, profile: profiles.Profile):
    b = s.battery
    assert b is not None, "a snapshot of the autopilot carries its battery"
    cell_mv = int(round(b.voltage_v / b.cells * 1000.0))
    voltages = [cell_mv] * min(b.cells, BATTERY_CELLS_IN_VOLTAGES)
    voltages += [NO_CHANGE] * (BATTERY_CELLS_IN_VOLTAGES - len(voltages))
    ext = [cell_mv] * max(b.cells - BATTERY_CELLS_IN_VOLTAGES, 0)
    ext += [0] * (4 - len(ext))
    remaining_pct = int(round(b.remaining_fraction * 100.0))
    charge = (MAV.MAV_BATTERY_CHARGE_STATE_OK if remaining_pct > 20 else
              MAV.MAV_BATTERY_CHARGE_STATE_LOW if remaining_pct > 10 else MAV.MAV_BATTERY_CHARGE_STATE_CRITICAL)
    return m.battery_status_encode(
        0, MAV.MAV_BATTERY_FUNCTION_ALL, MAV.MAV_BATTERY_TYPE_LIPO, 0x7FFF, voltages, int(round(b.current_a * 100)),
        int(round(b.consumed_mah)), int(round(b.energy_j / 100.0)), remaining_pct,
        int(round(b.time_remaining_s)), charge, ext)


def ekf_status_report(m, s: ap.Snapshot, home: MavlinkHome, profile: profiles.Profile):
    return m.ekf_status_report_encode(ESTIMATOR_FLAGS, TEST_RATIO, TEST_RATIO, TEST_RATIO, TEST_RATIO, 0.0,
                                      TEST_RATIO)


def estimator_status(m, s: ap.Snapshot, home: MavlinkHome, profile: profiles.Profile):
    return m.estimator_status_encode(int(s.time_s * 1e6), ESTIMATOR_FLAGS, TEST_RATIO, TEST_RATIO, TEST_RATIO,
                                     TEST_RATIO, 0.0, TEST_RATIO, 0.5, 0.8)


Builder = Callable[..., object | None]
BUILDERS: dict[int, Builder] = {
    MAV.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: nav_controller_output,
    MAV.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: position_target_global_int,
    MAV.MAVLINK_MSG_ID_ATTITUDE_TARGET: attitude_target,
    MAV.MAVLINK_MSG_ID_RC_CHANNELS: rc_channels,
    MAV.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    MAV.MAVLINK_MSG_ID_EKF_STATUS_REPORT: ekf_status_report,
    MAV.MAVLINK_MSG_ID_ESTIMATOR_STATUS: estimator_status,
}
"""Message id -> builder(mavlink, snapshot, home, profile); None: nothing to send in this state."""
