"""The vehicle's messages, built from an autopilot snapshot (pure: no sockets, no clock).

Positions are NED from home = the config's ``home`` lat/lon (flat earth, companion.geo).
ATTITUDE's rollspeed/pitchspeed/yawspeed are the body rates p, q, r (as on ArduPilot and PX4), not Euler angle rates.

What the autopilot is doing (its navigation, targets, RC, battery, estimator) is built
by sitl.mav.status. SYS_STATUS carries the battery of sitl.battery.

AUTOPILOT_VERSION says which autopilot the profile is (:data:`VERSIONS`): its firmware
version, and the capability bits the real autopilot sets less those of the protocols
this SITL does not implement (a ground station would otherwise try them and time out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.config import MissionConfig
from companion.geo import ned_to_global
from companion.link.quaternion import euler_to_quaternion
from sitl import autopilot as ap
from sitl import profiles
from sitl.mav import status
from sitl.mav.link import COMPONENT_ID, MAV, SYSTEM_ID

_SENSORS = (
    MAV.MAV_SYS_STATUS_SENSOR_3D_GYRO | MAV.MAV_SYS_STATUS_SENSOR_3D_ACCEL | MAV.MAV_SYS_STATUS_SENSOR_3D_MAG
    | MAV.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | MAV.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | MAV.MAV_SYS_STATUS_SENSOR_GPS | MAV.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | MAV.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | MAV.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | MAV.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | MAV.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | MAV.MAV_SYS_STATUS_SENSOR_RC_RECEIVER | MAV.MAV_SYS_STATUS_SENSOR_BATTERY
)

_FENCE_HEALTHY = MAV.MAV_SYS_STATUS_GEOFENCE
"""No fence is configured, so none is present or enabled, and none is breached: ArduPilot
sets the geofence health bit whenever the fence has not failed (GCS_MAVLINK's sensor
flags); without it a ground station (MAVProxy) reports a fence breach."""


def _version(major: int, minor: int, patch: int) -> int:
    """MAVLink's flight_sw_version: major, minor, patch, FIRMWARE_VERSION_TYPE_OFFICIAL (255)."""
    return (major << 24) | (minor << 16) | (patch << 8) | MAV.FIRMWARE_VERSION_TYPE_OFFICIAL


@dataclass(frozen=True, slots=True)
class AutopilotVersion:
    flight_sw_version: int
    middleware_sw_version: int
    capabilities: int
    """MAV_PROTOCOL_CAPABILITY bits."""


VERSIONS = {
    # ArduPlane 4.5.0 (GCS_MAVLINK_Plane::capabilities); not simulated: MISSION_FLOAT, FENCE,
    # RALLY, SET_POSITION_TARGET_LOCAL_NED, TERRAIN, FLIGHT_TERMINATION, FTP.
    "ardupilot": AutopilotVersion(
        _version(4, 5, 0), 0,
        MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | MAV.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | MAV.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | MAV.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | MAV.MAV_PROTOCOL_CAPABILITY_MISSION_INT | MAV.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT),
    # PX4 v1.15.4 (Mavlink::send_autopilot_capabilities: middleware = flight version, params
    # encoded bytewise); not simulated: MISSION_FLOAT, FENCE, RALLY, FTP,
    # SET_POSITION_TARGET_LOCAL_NED, SET_ACTUATOR_TARGET, FLIGHT_TERMINATION.
    "px4": AutopilotVersion(
        _version(1, 15, 4), _version(1, 15, 4),
        MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | MAV.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | MAV.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | MAV.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | MAV.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | MAV.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE),
}
"""AUTOPILOT_VERSION per profile."""
UID_SITL = 0x5349544C
"""AUTOPILOT_VERSION.uid: "SITL"."""


class Telemetry:
    """Builds the vehicle's messages from an autopilot snapshot."""

    def __init__(self, config: MissionConfig, profile: profiles.Profile, epoch_us: int):
        self._home = config.home
        self._profile = profile
        self._version = VERSIONS[profile.name]
        self._epoch_us = epoch_us
        self._mav = MAV.MAVLink(None, SYSTEM_ID, COMPONENT_ID)

    def build(self, msg_id: int, s: ap.Snapshot):
        """Message ``msg_id`` at snapshot ``s``; None if the autopilot sends none in that state."""
        m = self._mav
        builder = status.BUILDERS.get(msg_id)
        if builder is not None:
            return builder(m, s, self._home, self._profile)
        t_ms = int(round(s.time_s * 1000.0))
        if msg_id == MAV.MAVLINK_MSG_ID_HEARTBEAT:
            base = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV.MAV_MODE_FLAG_SAFETY_ARMED | s.base_flags
            return m.heartbeat_encode(MAV.MAV_TYPE_FIXED_WING, self._profile.mav_autopilot, base, s.custom_mode,
                                      MAV.MAV_STATE_ACTIVE)
        if msg_id == MAV.MAVLINK_MSG_ID_ATTITUDE:
            # rollspeed, pitchspeed, yawspeed are body rates p, q, r, as ArduPilot and PX4 fill them
            return m.attitude_encode(t_ms, s.roll_rad, s.pitch_rad, s.heading_rad, s.p_rad_s, s.q_rad_s, s.r_rad_s)
        if msg_id == MAV.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q = euler_to_quaternion(s.roll_rad, s.pitch_rad, s.heading_rad)
            return m.attitude_quaternion_encode(t_ms, *q, s.p_rad_s, s.q_rad_s, s.r_rad_s)
        vn, ve, vd = s.velocity_ned_m_s
        if msg_id == MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return m.local_position_ned_encode(t_ms, s.north_m, s.east_m, -s.altitude_m, vn, ve, vd)
        lat, lon = ned_to_global(s.north_m, s.east_m, self._home.lat_deg, self._home.lon_deg)
        heading_cdeg = int(round(math.degrees(s.heading_rad) * 100.0)) % 36000
        amsl_m = self._home.alt_amsl_m + s.altitude_m
        if msg_id == MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return m.global_position_int_encode(
                t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(amsl_m * 1000)),
                int(round(s.altitude_m * 1000)), int(round(vn * 100)), int(round(ve * 100)), int(round(vd * 100)),
                heading_cdeg)
        if msg_id == MAV.MAVLINK_MSG_ID_GPS_RAW_INT:
            ground = math.hypot(vn, ve)
            course = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000
            return m.gps_raw_int_encode(int(s.time_s * 1e6), MAV.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
                                        int(round(lon * 1e7)), int(round(amsl_m * 1000)), 80, 120,
                                        int(round(ground * 100)), course, 14)
        if msg_id == MAV.MAVLINK_MSG_ID_VFR_HUD:
            return m.vfr_hud_encode(s.airspeed_m_s, math.hypot(vn, ve), heading_cdeg // 100,
                                    int(round(s.throttle * 100)), amsl_m, -vd)
        if msg_id == MAV.MAVLINK_MSG_ID_SYS_STATUS:
            b = s.battery
            assert b is not None, "a snapshot of the autopilot carries its battery"
            return m.sys_status_encode(_SENSORS, _SENSORS, _SENSORS | _FENCE_HEALTHY, 250,
                                       int(round(b.voltage_v * 1000)), int(round(b.current_a * 100)),
                                       int(round(b.remaining_fraction * 100)), 0, 0, 0, 0, 0, 0)
        if msg_id == MAV.MAVLINK_MSG_ID_SYSTEM_TIME:
            return m.system_time_encode(self._epoch_us + int(s.time_s * 1e6), t_ms)
        if msg_id == MAV.MAVLINK_MSG_ID_MISSION_CURRENT:
            return m.mission_current_encode(s.mission_seq, s.mission_total, s.mission_state, s.mission_mode)
        if msg_id == MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return m.extended_sys_state_encode(MAV.MAV_VTOL_STATE_UNDEFINED, MAV.MAV_LANDED_STATE_IN_AIR)
        if msg_id == MAV.MAVLINK_MSG_ID_HOME_POSITION:
            return m.home_position_encode(int(round(self._home.lat_deg * 1e7)), int(round(self._home.lon_deg * 1e7)),
                                          int(round(self._home.alt_amsl_m * 1000)), 0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0),
                                          0.0, 0.0, 0.0, int(s.time_s * 1e6))
        if msg_id == MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            v = self._version
            return m.autopilot_version_encode(v.capabilities, v.flight_sw_version, v.middleware_sw_version, 0, 0,
                                              [0] * 8, [0] * 8, [0] * 8, 0, 0, UID_SITL)
        raise KeyError(msg_id)
