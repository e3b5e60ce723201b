"""Protocol details as the real autopilots have them, seen by a plain pymavlink client.

Expected values come from the autopilots' sources, cited at each test: ArduPilot
libraries/GCS_MAVLink/GCS_Common.cpp, PX4 src/modules/mavlink/mavlink_main.cpp
(send_autopilot_capabilities) and src/modules/commander/Commander.cpp
(handle_command, VEHICLE_CMD_DO_SET_MODE); never from the code under test.
"""

from __future__ import annotations

import pytest

from tests.mavlink_support import MAV, client_for, command, recv, running_vehicle, small_config, statustexts_until

PX4_MISSION = (4 << 16) | (4 << 24)
PX4_LOITER = (4 << 16) | (3 << 24)
CUSTOM = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def px4_config():
    return small_config(autopilot={"profile": "px4"})


def answers_in_order(conn, cmd: int, kinds: list[str], timeout_s: float = 5.0) -> list:
    """Messages of ``kinds`` as they arrive, up to and including the COMMAND_ACK of ``cmd``."""
    seen = []
    while True:
        msg = recv(conn, kinds, timeout_s)
        seen.append(msg)
        if msg.get_type() == "COMMAND_ACK" and msg.command == cmd:
            return seen


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
def test_get_message_interval_sends_message_interval_before_its_ack(profile):
    # GIVEN either profile, ATTITUDE at its default 25 Hz (40 000 us)
    with running_vehicle(small_config(autopilot={"profile": profile}), lockstep=True) as server:
        conn = client_for(server)
        # WHEN GET_MESSAGE_INTERVAL(ATTITUDE)
        conn.mav.command_long_send(1, 1, MAV.MAV_CMD_GET_MESSAGE_INTERVAL, 0, MAV.MAVLINK_MSG_ID_ATTITUDE,
                                   0, 0, 0, 0, 0, 0)
        seen = answers_in_order(conn, MAV.MAV_CMD_GET_MESSAGE_INTERVAL, ["MESSAGE_INTERVAL", "COMMAND_ACK"])
        # THEN MESSAGE_INTERVAL comes first (ArduPilot's handle_command_get_message_interval sends it,
        # then returns the result that the ACK carries), then ACCEPTED
        assert [m.get_type() for m in seen] == ["MESSAGE_INTERVAL", "COMMAND_ACK"]
        assert (seen[0].message_id, seen[0].interval_us) == (MAV.MAVLINK_MSG_ID_ATTITUDE, 1_000_000 // 25)
        assert seen[1].result == MAV.MAV_RESULT_ACCEPTED
        # WHEN it asks about a message the vehicle does not stream THEN UNSUPPORTED and no MESSAGE_INTERVAL
        conn.mav.command_long_send(1, 1, MAV.MAV_CMD_GET_MESSAGE_INTERVAL, 0, MAV.MAVLINK_MSG_ID_RAW_IMU,
                                   0, 0, 0, 0, 0, 0)
        seen = answers_in_order(conn, MAV.MAV_CMD_GET_MESSAGE_INTERVAL, ["MESSAGE_INTERVAL", "COMMAND_ACK"])
        assert [m.get_type() for m in seen] == ["COMMAND_ACK"]
        assert seen[0].result == MAV.MAV_RESULT_UNSUPPORTED
        # AND REQUEST_MESSAGE(MESSAGE_INTERVAL) keeps ArduPilot's order: the ACK, then the queued message
        conn.mav.command_long_send(1, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0, MAV.MAVLINK_MSG_ID_MESSAGE_INTERVAL,
                                   MAV.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0)
        ack = recv(conn, ["MESSAGE_INTERVAL", "COMMAND_ACK"])
        assert ack.get_type() == "COMMAND_ACK" and ack.result == MAV.MAV_RESULT_ACCEPTED
        assert recv(conn, "MESSAGE_INTERVAL").interval_us == 40_000


def decode_version(v: int) -> tuple[int, int, int, int]:
    """MAVLink flight_sw_version: major, minor, patch, FIRMWARE_VERSION_TYPE (MSB first)."""
    return (v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF


def autopilot_version(conn):
    assert command(conn, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == \
        MAV.MAV_RESULT_ACCEPTED
    return recv(conn, "AUTOPILOT_VERSION")


def test_px4_profile_reports_a_px4_version_and_px4s_capabilities():
    with running_vehicle(px4_config(), lockstep=True) as server:
        version = autopilot_version(client_for(server))
    # THEN a PX4 release number (1.x, official), which PX4 also puts in middleware_sw_version
    major, _minor, _patch, kind = decode_version(version.flight_sw_version)
    assert major == 1 and kind == MAV.FIRMWARE_VERSION_TYPE_OFFICIAL
    assert version.middleware_sw_version == version.flight_sw_version
    # AND the capability bits PX4 sets for what this vehicle does, PARAM_ENCODE_BYTEWISE among them
    caps = version.capabilities
    for bit in ("MAVLINK2", "SET_ATTITUDE_TARGET", "PARAM_FLOAT", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE",
                "MISSION_INT"):
        assert caps & getattr(MAV, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit
    # AND none for protocols it does not simulate (a ground station would try them and time out)
    for bit in ("MISSION_FENCE", "MISSION_RALLY", "FTP", "FLIGHT_TERMINATION"):
        assert not caps & getattr(MAV, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit


def test_ardupilot_profile_reports_an_arduplane_version():
    with running_vehicle(small_config(), lockstep=True) as server:
        version = autopilot_version(client_for(server))
    major, _minor, _patch, kind = decode_version(version.flight_sw_version)
    assert major == 4 and kind == MAV.FIRMWARE_VERSION_TYPE_OFFICIAL
    assert not version.capabilities & MAV.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE


def test_px4_answers_unknown_modes_as_px4s_commander_does():
    with running_vehicle(px4_config(), lockstep=True) as server:
        conn = client_for(server)
        assert recv(conn, "HEARTBEAT").custom_mode == PX4_MISSION

        def set_mode(base, main, sub=0):
            return command(conn, MAV.MAV_CMD_DO_SET_MODE, base, main, sub).result

        # WHEN a main mode PX4 does not have (9) THEN ACCEPTED and nothing changes (the decode leaves
        # the nav state at NAVIGATION_STATE_MAX, TRANSITION_NOT_CHANGED is not DENIED)
        assert set_mode(CUSTOM, 9) == MAV.MAV_RESULT_ACCEPTED
        # WHEN an AUTO sub mode PX4 does not have (7, the old RTGS) THEN TEMPORARILY_REJECTED, "Unsupported auto mode"
        assert set_mode(CUSTOM, 4, 7) == MAV.MAV_RESULT_TEMPORARILY_REJECTED
        statustexts_until(conn, "Unsupported auto mode")
        assert recv(conn, "HEARTBEAT").custom_mode == PX4_MISSION
        # WHEN LOITER, then AUTO with sub mode 0 THEN that is MISSION
        assert set_mode(CUSTOM, 4, 3) == MAV.MAV_RESULT_ACCEPTED
        assert recv(conn, "HEARTBEAT", where=lambda m: m.custom_mode == PX4_LOITER)
        assert set_mode(CUSTOM, 4, 0) == MAV.MAV_RESULT_ACCEPTED
        assert recv(conn, "HEARTBEAT", where=lambda m: m.custom_mode == PX4_MISSION)
        # WHEN the base mode alone says AUTO (no custom-mode flag) THEN MISSION too, from LOITER
        assert set_mode(CUSTOM, 4, 3) == MAV.MAV_RESULT_ACCEPTED
        assert set_mode(MAV.MAV_MODE_FLAG_AUTO_ENABLED, 0) == MAV.MAV_RESULT_ACCEPTED
        assert recv(conn, "HEARTBEAT", where=lambda m: m.custom_mode == PX4_MISSION)
        # WHEN a real PX4 mode this SITL does not fly (POSCTL, any sub mode) THEN FAILED with the reason
        assert set_mode(CUSTOM, 3, 1) == MAV.MAV_RESULT_FAILED
        statustexts_until(conn, "POSCTL failed: not simulated")


@pytest.mark.parametrize(("profile", "name", "kind", "bytewise"), [
    # ArduPlane: SYSID_THISMAV is an AP_Int16, sent as the float of its value (C cast)
    ("ardupilot", "SYSID_THISMAV", MAV.MAV_PARAM_TYPE_INT16, False),
    # PX4: MAV_SYS_ID is an int32, sent as its bytes in the float (PARAM_ENCODE_BYTEWISE)
    ("px4", "MAV_SYS_ID", MAV.MAV_PARAM_TYPE_INT32, True),
])
def test_the_system_id_is_an_integer_parameter_encoded_as_the_autopilot_does(profile, name, kind, bytewise):
    import struct

    def wire(value: int) -> float:
        return struct.unpack("<f", struct.pack("<i", value))[0] if bytewise else float(value)

    with running_vehicle(small_config(autopilot={"profile": profile}), lockstep=True) as server:
        conn = client_for(server)
        # WHEN the system id is read by name THEN it is 1 (the vehicle's id on the wire), typed as an integer
        conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        p = recv(conn, "PARAM_VALUE", where=lambda m: m.param_id == name)
        assert p.param_type == kind and p.param_value == wire(1)
        # WHEN it is set to 7, encoded the autopilot's way THEN 7 is echoed and a reboot is said to be needed
        conn.mav.param_set_send(1, 1, name.encode(), wire(7), kind)
        assert recv(conn, "PARAM_VALUE", where=lambda m: m.param_id == name).param_value == wire(7)
        assert name in statustexts_until(conn, "reboot")[-1]
        # WHEN a fraction is set THEN it is refused and the whole number kept
        if not bytewise:
            conn.mav.param_set_send(1, 1, name.encode(), 2.5, kind)
            assert "not a whole number" in statustexts_until(conn, "whole number")[-1]


def test_sys_status_reports_the_fence_healthy_so_a_ground_station_sees_no_breach():
    # ArduPilot (GCS_MAVLINK sensor flags): the geofence health bit is set whenever the fence has not
    # failed; MAVProxy's fence module says "fence breach" when it is clear
    with running_vehicle(small_config(), lockstep=True) as server:
        status = recv(client_for(server), "SYS_STATUS")
        assert status.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_GEOFENCE
        assert not status.onboard_control_sensors_enabled & MAV.MAV_SYS_STATUS_GEOFENCE
