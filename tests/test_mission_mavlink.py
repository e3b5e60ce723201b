"""The mission over real UDP with pymavlink against ``sitl serve`` (in a thread, 127.0.0.1):
a ground station's ``wp list`` the MAVProxy way, DO_SET_MISSION_CURRENT, DO_CHANGE_ALTITUDE
and SET_POSITION_TARGET_GLOBAL_INT as ArduPlane answers them."""

from __future__ import annotations

from tests.mavlink_support import MAV, client_for, command, recv, running_vehicle, small_config, statustexts_until

HOME = {"lat_deg": 40.0, "lon_deg": -111.0, "alt_amsl_m": 1400.0}


def cfg(profile: str = "ardupilot"):
    return small_config(home=HOME, autopilot={"profile": profile},
                        mission={"waypoints_ne_m": [[500.0, 0.0], [500.0, 500.0], [0.0, 500.0]]})


def test_wp_list_returns_home_and_the_yaml_waypoints():
    with running_vehicle(cfg(), lockstep=True) as server:
        gcs = client_for(server)
        # WHEN a ground station lists the mission (MISSION_REQUEST_LIST, then each item)
        gcs.mav.mission_request_list_send(1, 1, MAV.MAV_MISSION_TYPE_MISSION)
        count = recv(gcs, "MISSION_COUNT").count
        items = []
        for seq in range(count):
            gcs.mav.mission_request_int_send(1, 1, seq, MAV.MAV_MISSION_TYPE_MISSION)
            items.append(recv(gcs, "MISSION_ITEM_INT", where=lambda m, seq=seq: m.seq == seq))
        gcs.mav.mission_ack_send(1, 1, MAV.MAV_MISSION_ACCEPTED, MAV.MAV_MISSION_TYPE_MISSION)
    # THEN it is home and the three YAML waypoints, at vehicle.altitude_m above home
    assert count == 4
    assert (items[0].x, items[0].y, items[0].z) == (400000000, -1110000000, 1400.0)
    assert all(i.command == MAV.MAV_CMD_NAV_WAYPOINT for i in items)
    assert [i.z for i in items[1:]] == [50.0, 50.0, 50.0]
    assert items[2].x == items[1].x and items[2].y > items[1].y  # [500, 500]: east of [500, 0]


def test_do_set_mission_current_jumps_and_the_stream_reports_it():
    with running_vehicle(cfg(), lockstep=True) as server:
        gcs = client_for(server)
        # WHEN DO_SET_MISSION_CURRENT 3 THEN ACCEPTED and MISSION_CURRENT says 3
        assert command(gcs, MAV.MAV_CMD_DO_SET_MISSION_CURRENT, 3).result == MAV.MAV_RESULT_ACCEPTED
        assert recv(gcs, "MISSION_CURRENT", where=lambda m: m.seq == 3).total == 3
        # AND past the end it is FAILED (DENIED with the reset flag, as ArduPilot checks first)
        assert command(gcs, MAV.MAV_CMD_DO_SET_MISSION_CURRENT, 9).result == MAV.MAV_RESULT_FAILED
        assert command(gcs, MAV.MAV_CMD_DO_SET_MISSION_CURRENT, 9, 1).result == MAV.MAV_RESULT_DENIED
        # AND the MISSION_SET_CURRENT message is answered by MISSION_CURRENT with its seq
        gcs.mav.mission_set_current_send(1, 1, 2)
        assert recv(gcs, "MISSION_CURRENT", where=lambda m: m.seq == 2) is not None
        assert server.autopilot.mission.current == 2


def test_altitude_commands_in_guided_and_position_targets_refused_outside_it():
    with running_vehicle(cfg(), lockstep=True) as server:
        gcs = client_for(server)
        # WHEN a position target comes in AUTO THEN a STATUSTEXT says it is ignored
        gcs.mav.set_position_target_global_int_send(0, 1, 1, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111011,
                                                    0, 0, 80.0, 0, 0, 0, 0, 0, 0, 0, 0)
        assert "honoured in GUIDED only" in statustexts_until(gcs, "SET_POSITION_TARGET_GLOBAL_INT")[-1]
        assert command(gcs, MAV.MAV_CMD_DO_CHANGE_ALTITUDE, 1480.0, MAV.MAV_FRAME_GLOBAL).result == \
            MAV.MAV_RESULT_FAILED
        # WHEN in GUIDED THEN DO_CHANGE_ALTITUDE 1480 m AMSL holds 80 m above home
        assert command(gcs, MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15).result == \
            MAV.MAV_RESULT_ACCEPTED
        assert command(gcs, MAV.MAV_CMD_DO_CHANGE_ALTITUDE, 1480.0, MAV.MAV_FRAME_GLOBAL).result == \
            MAV.MAV_RESULT_ACCEPTED
        assert server.autopilot.altitude_ref_m == 80.0
        # AND a position target with only the altitude (bits 1, 2 set: position ignored) holds 65 m
        gcs.mav.set_position_target_global_int_send(0, 1, 1, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111011,
                                                    0, 0, 65.0, 0, 0, 0, 0, 0, 0, 0, 0)
        # (a command's ACK after it: the vehicle reads one socket in order, so the target was handled)
        command(gcs, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert server.autopilot.altitude_ref_m == 65.0


def test_autopilot_version_advertises_mission_int():
    with running_vehicle(cfg("px4"), lockstep=True) as server:
        gcs = client_for(server)
        command(gcs, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        version = recv(gcs, "AUTOPILOT_VERSION")
    assert version.capabilities & MAV.MAV_PROTOCOL_CAPABILITY_MISSION_INT
