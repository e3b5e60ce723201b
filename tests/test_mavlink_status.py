"""What the autopilot is doing, as a ground station reads it: NAV_CONTROLLER_OUTPUT,
POSITION_TARGET_GLOBAL_INT, ATTITUDE_TARGET, RC_CHANNELS (and RC_CHANNELS_OVERRIDE),
BATTERY_STATUS, EKF_STATUS_REPORT / ESTIMATOR_STATUS, over UDP to a real pymavlink
client of a lockstep vehicle.

Expected values are derived from what the same vehicle reports elsewhere at the same
instant (its position, airspeed, attitude) and the geometry of the leg or guided point,
with the field semantics of ArduPlane's GCS_MAVLINK_Plane (send_nav_controller_output,
send_position_target_global_int) and GCS_MAVLINK::handle_rc_channels_override; the
quaternion is decoded with pymavlink's own Quaternion, not the code under test.
"""

from __future__ import annotations

import asyncio
import math

import pytest
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from pymavlink.quaternion import Quaternion

from companion.geo import ned_to_global
from tests.mavlink_support import (
    MAV,
    client_for,
    command,
    drain,
    free_port,
    recv,
    running_vehicle,
    small_config,
    statustexts_until,
)
from tests.mavsdk_support import connect, first

GUIDED, LOITER = 15, 12
WAYPOINT_N_M = 2000.0


def cfg(profile: str = "ardupilot", heading_deg: float = 20.0):
    """Start at the origin heading 20 deg east of the leg to a waypoint 2 km north."""
    return small_config(autopilot={"profile": profile}, vehicle={"initial": {"heading_deg": heading_deg}})


def same_instant(conn, kind: str, others: list[str], timeout_s: float = 5.0) -> dict:
    """The next ``kind`` and the latest of ``others`` sent with it: all the stamped ones
    (time_boot_ms) at one time. The vehicle builds every message due at one step from the
    same state, in a fixed order, so an unstamped message (NAV_CONTROLLER_OUTPUT, VFR_HUD)
    sent at a step where the 10 Hz position is due comes after that step's position."""
    latest: dict = {}
    while True:
        msg = recv(conn, [kind, *others], timeout_s)
        latest[msg.get_type()] = msg
        if msg.get_type() != kind or not all(o in latest for o in others):
            continue
        stamps = {m.time_boot_ms for m in latest.values() if hasattr(m, "time_boot_ms")}
        if len(stamps) <= 1:
            return latest


def angle_off_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def param_set(conn, name: str, value: float) -> None:
    conn.mav.param_set_send(1, 1, name.encode(), value, MAV.MAV_PARAM_TYPE_REAL32)
    got = recv(conn, "PARAM_VALUE", where=lambda m: m.param_id == name)
    assert got.param_value == value


def goto(conn, home, north_m: float, east_m: float, altitude_m: float) -> tuple[float, float]:
    """A guided goto (DO_REPOSITION with the change-mode flag, as MAVSDK's goto_location)
    to a point about home, accepted; its latitude and longitude, deg."""
    lat, lon = ned_to_global(north_m, east_m, home.lat_deg, home.lon_deg)
    conn.mav.command_int_send(1, 1, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_CMD_DO_REPOSITION, 0, 0,
                              -1, MAV.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0, int(round(lat * 1e7)),
                              int(round(lon * 1e7)), altitude_m)
    ack = recv(conn, "COMMAND_ACK", where=lambda m: m.command == MAV.MAV_CMD_DO_REPOSITION)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    return lat, lon


def count_rate_hz(conn, kind: str, seconds: float) -> float:
    """Messages of ``kind`` per vehicle second over ``seconds`` (LOCAL_POSITION_NED's stamps)."""
    drain(conn)
    start = recv(conn, "LOCAL_POSITION_NED").time_boot_ms
    n = 0
    while True:
        msg = recv(conn, ["LOCAL_POSITION_NED", kind])
        if msg.get_type() == kind:
            n += 1
        elif msg.time_boot_ms >= start + seconds * 1000:
            return n / seconds


@pytest.mark.parametrize(("profile", "sign", "aspd_unit"), [("ardupilot", 1.0, 100.0), ("px4", -1.0, 1.0)])
def test_nav_controller_output_is_the_autopilots_own_leg(profile, sign, aspd_unit):
    # GIVEN AUTO / MISSION on the leg from the start to a waypoint 2 km north, heading 20 deg off it (to the right)
    with running_vehicle(cfg(profile), lockstep=True) as server:
        conn = client_for(server)
        for _ in range(3):
            got = same_instant(conn, "NAV_CONTROLLER_OUTPUT", ["LOCAL_POSITION_NED", "VFR_HUD", "ATTITUDE"])
            nav, pos, hud = got["NAV_CONTROLLER_OUTPUT"], got["LOCAL_POSITION_NED"], got["VFR_HUD"]
            dn, de = WAYPOINT_N_M - pos.x, -pos.y
            # THEN wp_dist and target_bearing (ArduPlane: 0..360, PX4: -180..180) are the waypoint's
            assert nav.wp_dist == pytest.approx(math.hypot(dn, de), abs=1.0)
            assert (0 <= nav.target_bearing < 360) if profile == "ardupilot" else (-180 <= nav.target_bearing <= 180)
            assert angle_off_deg(nav.target_bearing, math.degrees(math.atan2(de, dn))) <= 1.0
            # AND xtrack_error is the L1's cross product: the aircraft east of a northbound leg is
            # negative on ArduPlane (A_air x AB), positive on PX4 (AB x A_air)
            assert pos.y > 0 and nav.xtrack_error == pytest.approx(-sign * pos.y, abs=0.05)
            # AND it steers back left: a course west of north, a left (negative) roll
            assert -90 < nav.nav_bearing < 0 and nav.nav_roll < 0
            # AND alt_error / aspd_error: the held 50 m and 15 m/s less the reported ones on ArduPlane
            # (airspeed in cm/s), the other way round on PX4 (m/s)
            assert nav.alt_error == pytest.approx(sign * (50.0 + pos.z), abs=0.01)
            assert nav.aspd_error == pytest.approx(sign * (15.0 - hud.airspeed) * aspd_unit, abs=0.01 * aspd_unit)


@pytest.mark.parametrize(("profile", "param", "scale"), [("ardupilot", "AIRSPEED_CRUISE", 100.0),
                                                         ("px4", "FW_AIRSPD_TRIM", -1.0)])
def test_airspeed_error_units_per_profile(profile, param, scale):
    with running_vehicle(cfg(profile), lockstep=True) as server:
        conn = client_for(server)
        # WHEN the airspeed held is raised from 15 to 18 m/s
        param_set(conn, param, 18.0)
        got = same_instant(conn, "NAV_CONTROLLER_OUTPUT", ["VFR_HUD"])
        # THEN aspd_error = (18 - airspeed) in cm/s on ArduPlane (its "incorrect units"), and
        # airspeed - 18 in m/s on PX4 (TECS's filtered airspeed less its setpoint)
        nav = got["NAV_CONTROLLER_OUTPUT"]
        assert nav.aspd_error == pytest.approx((18.0 - got["VFR_HUD"].airspeed) * scale, rel=0.01)
        assert abs(nav.aspd_error) > 2.0 * abs(scale)
        # WHEN a guided goto asks for 80 m THEN alt_error is 80 m - altitude on ArduPlane, the other way on PX4
        home = server.config.home
        lat, lon = goto(conn, home, 300.0, 300.0, 80.0)
        drain(conn)
        got = same_instant(conn, "NAV_CONTROLLER_OUTPUT", ["LOCAL_POSITION_NED"])
        sign = 1.0 if profile == "ardupilot" else -1.0
        assert got["NAV_CONTROLLER_OUTPUT"].alt_error == pytest.approx(sign * (80.0 + got["LOCAL_POSITION_NED"].z),
                                                                       abs=0.01)
        assert abs(got["NAV_CONTROLLER_OUTPUT"].alt_error) > 20.0


def test_guided_point_and_attitude_target():
    config = cfg()
    home = config.home
    with running_vehicle(config, lockstep=True) as server:
        conn = client_for(server)
        # GIVEN a guided goto 500 m east at 80 m (DO_REPOSITION with the change-mode flag)
        lat, lon = goto(conn, home, 0.0, 500.0, 80.0)
        # THEN POSITION_TARGET_GLOBAL_INT is that point, MAV_FRAME_GLOBAL (AMSL), only the position a target
        drain(conn)
        target = recv(conn, "POSITION_TARGET_GLOBAL_INT")
        assert (target.lat_int, target.lon_int) == (int(round(lat * 1e7)), int(round(lon * 1e7)))
        assert target.alt == pytest.approx(home.alt_amsl_m + 80.0)
        assert target.coordinate_frame == MAV.MAV_FRAME_GLOBAL and target.type_mask & 0b111 == 0
        assert target.type_mask & 0b111111000 == 0b111111000
        # AND NAV_CONTROLLER_OUTPUT navigates the loiter about it: wp_dist is the distance to the point
        got = same_instant(conn, "NAV_CONTROLLER_OUTPUT", ["LOCAL_POSITION_NED"])
        pos = got["LOCAL_POSITION_NED"]
        assert got["NAV_CONTROLLER_OUTPUT"].wp_dist == pytest.approx(math.hypot(pos.x, 500.0 - pos.y), abs=1.0)
        # WHEN the companion's target forces 20 deg of roll (type_mask 198)
        q = Quaternion([math.radians(20.0), 0.0, 0.0]).q
        for _ in range(20):
            conn.mav.set_attitude_target_send(0, 1, 1, 198, list(q), 0, 0, 0, 0)
            got = same_instant(conn, "ATTITUDE_TARGET", ["ATTITUDE"])
        # THEN ATTITUDE_TARGET is that roll, with the heading of ATTITUDE (the same quaternion convention)
        roll, _pitch, yaw = Quaternion(list(got["ATTITUDE_TARGET"].q)).euler
        assert math.degrees(roll) == pytest.approx(20.0, abs=0.01)
        assert yaw == pytest.approx(got["ATTITUDE"].yaw, abs=1e-4)
        assert got["ATTITUDE_TARGET"].type_mask == 7 and 0.0 <= got["ATTITUDE_TARGET"].thrust <= 1.0
        # AND the aircraft's roll is converging on it
        assert 5.0 < math.degrees(got["ATTITUDE"].roll) <= 20.0 + 1e-4  # float32 on the wire


def test_px4_position_target_is_the_mission_item_and_absent_in_offboard_attitude():
    config = cfg("px4")
    home = config.home
    with running_vehicle(config, lockstep=True) as server:
        conn = client_for(server)
        # GIVEN MISSION, flying to its first item 2 km north at 50 m
        target = recv(conn, "POSITION_TARGET_GLOBAL_INT")
        lat, lon = ned_to_global(WAYPOINT_N_M, 0.0, home.lat_deg, home.lon_deg)
        # THEN PX4's form: MAV_FRAME_GLOBAL_INT, type_mask 0, the item's point at its altitude above sea level
        assert (target.coordinate_frame, target.type_mask) == (MAV.MAV_FRAME_GLOBAL_INT, 0)
        assert (target.lat_int, target.lon_int) == (int(round(lat * 1e7)), int(round(lon * 1e7)))
        assert target.alt == pytest.approx(home.alt_amsl_m + 50.0)
        # WHEN OFFBOARD attitude flies (targets streamed first, > 2 Hz)
        q = list(Quaternion([0.0, 0.0, 0.0]).q)
        for _ in range(15):
            conn.mav.set_attitude_target_send(0, 1, 1, 7, q, 0, 0, 0, 0.5)
            recv(conn, "LOCAL_POSITION_NED")
        assert command(conn, MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6).result == \
            MAV.MAV_RESULT_ACCEPTED
        drain(conn)
        # THEN no position target: PX4 sends it only under position control
        seen = []
        for _ in range(30):  # 3 s of vehicle time
            conn.mav.set_attitude_target_send(0, 1, 1, 7, q, 0, 0, 0, 0.5)
            msg = recv(conn, ["LOCAL_POSITION_NED", "POSITION_TARGET_GLOBAL_INT"])
            seen.append(msg.get_type())
        assert server.autopilot.mode.name == "OFFBOARD"
        assert "POSITION_TARGET_GLOBAL_INT" not in seen and len(seen) == 30


def test_battery_status_drains_as_its_current_says():
    with running_vehicle(cfg(), lockstep=True) as server:
        conn = client_for(server)
        first = same_instant(conn, "BATTERY_STATUS", ["SYS_STATUS"])
        t0 = server.autopilot.time_s
        drain(conn)
        currents = []
        for _ in range(10):
            currents.append(recv(conn, "BATTERY_STATUS").current_battery / 100.0)
        last = same_instant(conn, "BATTERY_STATUS", ["SYS_STATUS"])
        dt_s = server.autopilot.time_s - t0
        a, b = first["BATTERY_STATUS"], last["BATTERY_STATUS"]
        # THEN the charge drawn grew by the current times the time (mAh = A s / 3.6), to its whole-mAh rounding
        mean_a = sum(currents) / len(currents)
        assert b.current_consumed - a.current_consumed == pytest.approx(mean_a * dt_s / 3.6, abs=1.5)
        # AND the cells add up to SYS_STATUS's voltage, a 3S LiPo's range; remaining agrees with SYS_STATUS
        cells = [v for v in b.voltages if v != 0xFFFF]
        assert len(cells) == 3 and all(3500 <= v <= 4200 for v in cells)
        assert sum(cells) == pytest.approx(last["SYS_STATUS"].voltage_battery, abs=3)
        assert b.battery_remaining == last["SYS_STATUS"].battery_remaining <= a.battery_remaining
        assert b.current_battery == last["SYS_STATUS"].current_battery > 0
        assert b.type == MAV.MAV_BATTERY_TYPE_LIPO and b.time_remaining > 0


def test_mavsdk_reads_the_battery_rc_and_health():
    # GIVEN the ardupilot profile at real time, a second link pushing to a MAVSDK ground station
    port = free_port()

    async def scenario():
        mavsdk, system = await connect(port)
        try:
            telemetry = TelemetryAsync(system)
            # MAVSDK publishes what it has so far (an RcStatus before the first RC_CHANNELS, a Health
            # before the first position): each wait is for what the streams make of it, bounded by HANG_S
            battery = await first(telemetry.subscribe_battery(), where=lambda b: math.isfinite(b.current_battery_a))
            rc = await first(telemetry.subscribe_rc_status(), where=lambda r: r.is_available)
            health = await first(telemetry.subscribe_health(), where=lambda h: h.is_global_position_ok
                                 and h.is_local_position_ok and h.is_home_position_ok)
            return battery, rc, health
        finally:
            mavsdk.destroy()

    with running_vehicle(cfg(), extra_links=[f"udpout:127.0.0.1:{port}"], speedup=1) as server:
        battery, rc, health = asyncio.run(scenario())
        status = recv(client_for(server), "BATTERY_STATUS")
    # THEN MAVSDK reads BATTERY_STATUS as sent: volts (the cells' sum), amps, Ah drawn, percent left
    assert battery.voltage_v == pytest.approx(sum(v for v in status.voltages if v != 0xFFFF) / 1000.0, abs=0.05)
    assert battery.current_battery_a == pytest.approx(status.current_battery / 100.0, abs=0.5)
    assert 0.0 <= battery.capacity_consumed_ah <= status.current_consumed / 1000.0 + 1e-3
    assert 99.0 <= battery.remaining_percent <= 100.0
    # AND the RC receiver from RC_CHANNELS, and a healthy estimate and home from SYS_STATUS and the
    # streams: the waits above (a TimeoutError if MAVSDK never said so)
    assert rc.was_available_once and health.is_home_position_ok


@pytest.mark.parametrize(("profile", "present", "absent"), [
    ("ardupilot", "EKF_STATUS_REPORT", "ESTIMATOR_STATUS"), ("px4", "ESTIMATOR_STATUS", "EKF_STATUS_REPORT")])
def test_each_profile_streams_its_own_estimator_report(profile, present, absent):
    with running_vehicle(cfg(profile), lockstep=True) as server:
        conn = client_for(server)
        seen = set()
        for _ in range(3):  # 3 s of vehicle time at 1 Hz
            seen.add(recv(conn, [present, absent], timeout_s=1.5).get_type())
        assert seen == {present}
        report = recv(conn, present)
        healthy = (MAV.EKF_ATTITUDE | MAV.EKF_VELOCITY_HORIZ | MAV.EKF_VELOCITY_VERT | MAV.EKF_POS_HORIZ_ABS
                   | MAV.EKF_POS_VERT_ABS)
        assert report.flags & healthy == healthy
        assert not report.flags & (MAV.EKF_UNINITIALIZED | MAV.EKF_CONST_POS_MODE | MAV.EKF_GPS_GLITCHING)


def test_rc_channels_stream_and_override_rules():
    with running_vehicle(cfg(), lockstep=True) as server:
        gcs = client_for(server)  # system 255: ArduPlane's default SYSID_MYGCS
        rc = recv(gcs, "RC_CHANNELS")
        assert rc.chancount == 16 and (rc.chan1_raw, rc.chan3_raw, rc.chan8_raw) == (1500, 1000, 1500)
        # WHEN channel 1 is overridden, the rest left (UINT16_MAX)
        sent_ms = server.autopilot.time_s * 1000.0  # the lockstep vehicle waits while the test sends
        gcs.mav.rc_channels_override_send(1, 1, 1600, *[0xFFFF] * 7)
        assert recv(gcs, "RC_CHANNELS", where=lambda m: m.chan1_raw == 1600).chan2_raw == 1500
        # THEN the override lasts RC_OVERRIDE_TIME (3 s of vehicle time) after the last one
        released = recv(gcs, "RC_CHANNELS", timeout_s=5.0, where=lambda m: m.chan1_raw == 1500)
        assert 3000 <= released.time_boot_ms - sent_ms <= 3000 + 500 + 20  # RC_CHANNELS every 500 ms
        # WHEN another system (254) overrides THEN nothing changes, and the SITL says why, once
        other = client_for(server, source_system=254)
        other.mav.rc_channels_override_send(1, 1, 1700, *[0xFFFF] * 7)
        assert "only SYSID_MYGCS (255)" in statustexts_until(other, "RC_CHANNELS_OVERRIDE")[-1]
        assert recv(gcs, "RC_CHANNELS").chan1_raw == 1500
        # AND a rate asked through the RC_CHANNELS stream group (REQUEST_DATA_STREAM) is kept
        gcs.mav.request_data_stream_send(1, 1, MAV.MAV_DATA_STREAM_RC_CHANNELS, 10, 1)
        assert count_rate_hz(gcs, "RC_CHANNELS", 2.0) == pytest.approx(10.0, abs=1.0)
        assert command(gcs, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
                       200_000).result == MAV.MAV_RESULT_ACCEPTED
        assert count_rate_hz(gcs, "NAV_CONTROLLER_OUTPUT", 2.0) == pytest.approx(5.0, abs=1.0)


def test_the_mode_switch_channel_is_a_pilot_mode_change():
    with running_vehicle(cfg(), lockstep=True) as server:
        gcs = client_for(server)
        # GIVEN GUIDED, and FLTMODE6 set to LOITER (ArduPlane's default there is MANUAL)
        assert command(gcs, MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED).result == \
            MAV.MAV_RESULT_ACCEPTED
        param_set(gcs, "FLTMODE6", LOITER)
        # WHEN the pilot's switch on channel 8 goes to position 6 (>= 1750 us) and stays (the GCS keeps sending)
        t_set = None
        for _ in range(100):
            gcs.mav.rc_channels_override_send(1, 1, *[0xFFFF] * 7, 1900)
            hb = recv(gcs, "HEARTBEAT", timeout_s=2.0)
            t_set = t_set if t_set is not None else server.autopilot.time_s
            if hb.custom_mode == LOITER:
                break
        # THEN the vehicle is in LOITER (the switch held 0.2 s first: ArduPilot's debounce)
        assert hb.custom_mode == LOITER
        assert server.autopilot.mode.name == "LOITER"
        # WHEN a pulse outside 900..2200 comes THEN it is ignored
        gcs.mav.rc_channels_override_send(1, 1, *[0xFFFF] * 7, 2300)
        assert command(gcs, MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED).result == \
            MAV.MAV_RESULT_ACCEPTED
        assert recv(gcs, "HEARTBEAT", timeout_s=2.0, where=lambda m: m.custom_mode == GUIDED) is not None
        for _ in range(2):
            assert recv(gcs, "HEARTBEAT", timeout_s=2.0).custom_mode == GUIDED
