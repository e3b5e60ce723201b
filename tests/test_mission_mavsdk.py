"""MAVSDK (mavsdk 4.x, the project's venv) flies the SITL's mission protocol and guided
commands against a real ``sitl serve`` loop on 127.0.0.1 (see test_mavlink_mavsdk.py):
mission_raw uploads a mission, downloads it back, starts it, and follows MISSION_CURRENT;
Action's goto_location and set_current_speed are accepted by the ArduPilot profile, and
Param's get_param_int reads SYSID_THISMAV."""

from __future__ import annotations

import asyncio
import math

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.plugins.mission_raw import MissionItem as RawItem

from companion.geo import global_to_ned, ned_to_global
from tests.mavlink_support import MAV, client_for, command, free_port, recv, running_vehicle, small_config
from tests.mavsdk_support import connect

HOME = {"lat_deg": 40.0, "lon_deg": -111.0, "alt_amsl_m": 1400.0}


def raw(seq: int, north_m: float, east_m: float, alt_m: float, current: int = 0, home: bool = False) -> RawItem:
    lat, lon = ned_to_global(north_m, east_m, HOME["lat_deg"], HOME["lon_deg"])
    frame = MAV.MAV_FRAME_GLOBAL if home else MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return RawItem(seq, frame, MAV.MAV_CMD_NAV_WAYPOINT, current, 1, 0.0, 0.0, 0.0, 0.0,
                   int(round(lat * 1e7)), int(round(lon * 1e7)), alt_m, 0)


def fields(item) -> tuple:
    return (item.seq, item.frame, item.command, item.current, item.autocontinue, item.param1, item.param2,
            item.param3, item.param4, item.x, item.y, item.z, item.mission_type)


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
def test_mavsdk_mission_raw_uploads_downloads_starts_and_follows_mission_current(profile):
    port = free_port()
    cfg = small_config(home=HOME, autopilot={"profile": profile})
    # GIVEN three waypoints 250 m apart ahead of the aircraft (it starts at home heading
    # north at 15 m/s), ArduPilot's list led by home (QGroundControl's habit: current on item 0)
    legs = [(250.0, 0.0), (500.0, 0.0), (750.0, 0.0)]
    if profile == "ardupilot":
        items = [raw(0, 0.0, 0.0, HOME["alt_amsl_m"], current=1, home=True)]
        items += [raw(i + 1, n, e, 60.0) for i, (n, e) in enumerate(legs)]
    else:
        items = [raw(i, n, e, 60.0, current=int(i == 0)) for i, (n, e) in enumerate(legs)]
    first_wp = 1 if profile == "ardupilot" else 0

    async def scenario(gcs):
        mavsdk, system = await connect(port)
        try:
            mission = MissionRawAsync(system)
            await mission.upload_mission(items)
            back = await mission.download_mission()
            await mission.start_mission()
            progress = []
            async for p in mission.subscribe_mission_progress():  # bounded: wait_for below
                progress.append((p.current, p.total))
                if p.current >= first_wp + 2:
                    break
            return back, progress
        finally:
            mavsdk.destroy()

    with running_vehicle(cfg, extra_links=[f"udpout:127.0.0.1:{port}"], speedup=10) as server:
        gcs = client_for(server)
        # the mission starts from LOITER, so that starting it is seen
        assert command(gcs, MAV.MAV_CMD_NAV_LOITER_UNLIM).result == MAV.MAV_RESULT_ACCEPTED
        back, progress = asyncio.run(asyncio.wait_for(scenario(gcs), 60.0))
        # the vehicle's own MISSION_CURRENT stream, read by pymavlink, agrees (older ones queued first)
        current = recv(gcs, "MISSION_CURRENT", where=lambda m: m.seq >= first_wp + 2)
        mode = server.autopilot.mode.name
    # THEN the download is the upload, field for field; on ArduPilot but for the current
    # flag, which ArduPilot's get_item sets only where a command id equals the current index
    # (never here), and home, which reads back as the vehicle's home (the same point here)
    assert len(back) == len(items)
    for up, down in zip(items, back, strict=True):
        if profile == "ardupilot":
            assert fields(down)[:3] + fields(down)[4:] == fields(up)[:3] + fields(up)[4:]
            assert down.current == 0
        else:
            assert fields(down) == fields(up)
    # AND the mission runs: MISSION_CURRENT advances through the waypoints in order
    seqs = [c for c, _ in progress]
    assert seqs == sorted(seqs) and seqs[-1] == first_wp + 2
    assert first_wp + 1 in seqs
    assert mode in ("AUTO", "MISSION")
    assert current.mission_state == MAV.MISSION_STATE_ACTIVE and current.mission_mode == 1
    assert current.total == 3  # ArduPilot's total leaves home out


def test_mavsdk_goto_location_and_set_current_speed_on_the_ardupilot_profile():
    port = free_port()
    cfg = small_config(home=HOME, autopilot={"loiter_radius_m": 60.0})
    target_ne = (400.0, 300.0)
    lat, lon = ned_to_global(*target_ne, HOME["lat_deg"], HOME["lon_deg"])

    async def scenario():
        mavsdk, system = await connect(port)
        try:
            action = ActionAsync(system)
            # WHEN MAVSDK sends a guided goto (DO_REPOSITION as COMMAND_INT, absolute altitude)
            await action.goto_location(lat, lon, HOME["alt_amsl_m"] + 70.0, float("nan"))
            # AND a speed (DO_CHANGE_SPEED, ground speed 18 m/s): both raise on anything but ACCEPTED
            await action.set_current_speed(18.0)
            # AND MAVSDK reads the system id as the integer it is (WRONG_TYPE or TIMEOUT raise)
            assert await ParamAsync(system).get_param_int("SYSID_THISMAV") == 1
        finally:
            mavsdk.destroy()

    with running_vehicle(cfg, extra_links=[f"udpout:127.0.0.1:{port}"], speedup=20) as server:
        gcs = client_for(server)
        asyncio.run(asyncio.wait_for(scenario(), 30.0))
        # GUIDED (custom mode 15), entered by MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (older heartbeats queued first)
        recv(gcs, "HEARTBEAT", where=lambda m: m.get_srcSystem() == 1 and m.custom_mode == 15)
        a = server.autopilot
        guided_point, altitude_ref, airspeed = a.nav.orbit_center, a.altitude_ref_m, a.guided.airspeed_target()
        # THEN it flies to the point and loiters about it at WP_LOITER_RAD: sample a lap
        start = recv(gcs, "GLOBAL_POSITION_INT").time_boot_ms
        distances = []
        while True:  # bounded: 120 s of vehicle time, 6 s at 20x
            pos = recv(gcs, "GLOBAL_POSITION_INT")
            if pos.time_boot_ms - start > 120_000:
                break
            if pos.time_boot_ms - start > 90_000:
                n, e = global_to_ned(pos.lat * 1e-7, pos.lon * 1e-7, HOME["lat_deg"], HOME["lon_deg"])
                distances.append(math.hypot(n - target_ne[0], e - target_ne[1]))
    assert guided_point == pytest.approx(target_ne, abs=0.05)
    assert altitude_ref == pytest.approx(70.0, abs=1e-3)
    assert airspeed == 18.0
    assert min(distances) == pytest.approx(60.0, rel=0.15) and max(distances) == pytest.approx(60.0, rel=0.15)
