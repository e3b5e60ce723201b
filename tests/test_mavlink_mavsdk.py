"""A MAVLink client written elsewhere, mavsdk 4.x's native binding, flies against sitl serve.

MAVSDK recognises ArduPilot and PX4 from their heartbeats and decodes their modes with
its own tables, so these tests check that the SITL is an ordinary vehicle to it: found
by ``first_autopilot()``, position / attitude / flight mode in its telemetry, and PX4
offboard attitude control through its Offboard plugin.

MAVSDK keeps its own time, so the vehicle runs free at real time here; what the tests
wait for is an event (a mode, a message), bounded by :data:`HANG_S` only, and an
interval of flight is measured on the vehicle clock through a pymavlink client.
"""

from __future__ import annotations

import asyncio
import math

import pytest
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from tests.mavlink_support import (
    MAV,
    client_for,
    command,
    free_port,
    running_vehicle,
    small_config,
    wait_vehicle_s,
)
from tests.mavsdk_support import connect, first

EARTH_RADIUS_M = 6378137.0
MAVSDK_ARDUPILOT, MAVSDK_PX4 = 2, 1  # mavsdk.Autopilot


def test_mavsdk_reads_position_attitude_and_flight_mode_of_sitl_serve():
    port = free_port()
    # GIVEN the ardupilot profile 1500 m south of home heading north at 50 m, flying AUTO
    # to a waypoint straight ahead, with a second link pushing to a MAVSDK listener
    cfg = small_config(vehicle={"altitude_m": 50.0, "initial": {"position_ne_m": [-1500.0, 0.0], "heading_deg": 0}},
                       home={"lat_deg": 40.0, "lon_deg": -111.0, "alt_amsl_m": 1400.0})

    async def scenario(gcs):
        mavsdk, system = await connect(port)
        try:
            assert await system.autopilot_type() == MAVSDK_ARDUPILOT
            telemetry = TelemetryAsync(system)
            position = await first(telemetry.subscribe_position())
            euler = await first(telemetry.subscribe_attitude_euler())
            mode = await first(telemetry.subscribe_flight_mode())
            # WHEN a ground station on the other link switches to RTL THEN MAVSDK sees it
            ack = await asyncio.to_thread(command, gcs, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH)
            assert ack.result == MAV.MAV_RESULT_ACCEPTED
            await first(telemetry.subscribe_flight_mode(), where=lambda m: m == FlightMode.RETURN_TO_LAUNCH)
            return position, euler, mode
        finally:
            mavsdk.destroy()

    with running_vehicle(cfg, extra_links=[f"udpout:127.0.0.1:{port}"], speedup=1) as server:
        gcs = client_for(server)
        position, euler, mode = asyncio.run(scenario(gcs))
    # THEN position is on home's meridian, less than 1500 m south of home (flown north at
    # 15 m/s for however long MAVSDK took, under 100 s), at 50 m above home
    assert 40.0 - math.degrees(1500.0 / EARTH_RADIUS_M) <= position.latitude_deg < 40.0
    assert position.longitude_deg == pytest.approx(-111.0, abs=1e-7)
    assert position.relative_altitude_m == pytest.approx(50.0, abs=0.1)
    assert position.absolute_altitude_m == pytest.approx(1450.0, abs=0.1)
    # AND attitude is wings level heading north, AND AUTO is MAVSDK's MISSION
    assert euler.roll_deg == pytest.approx(0.0, abs=0.5)
    assert euler.yaw_deg == pytest.approx(0.0, abs=0.5)
    assert mode == FlightMode.MISSION


def test_mavsdk_offboard_attitude_flies_the_px4_profile():
    port = free_port()
    # COM_OF_LOSS_T 3 s: MAVSDK resends the setpoint at 20 Hz from its own thread, and on
    # a busy machine that thread may stall for longer than PX4's default 1 s
    cfg = small_config(autopilot={"profile": "px4", "guided_timeout_s": 3.0})

    async def scenario(gcs):
        mavsdk, system = await connect(port)
        try:
            assert await system.autopilot_type() == MAVSDK_PX4
            telemetry = TelemetryAsync(system)
            offboard = OffboardAsync(system)
            # WHEN MAVSDK sets an attitude (it then resends at 20 Hz) and starts offboard
            await offboard.set_attitude(Attitude(20.0, 0.0, 0.0, 0.5))
            await offboard.start()
            await first(telemetry.subscribe_flight_mode(), where=lambda m: m == FlightMode.OFFBOARD)
            # THEN the SITL rolls to 20 deg (first-order lag of 0.3 s: within 0.2 deg after
            # 1.5 s of vehicle time)
            await asyncio.to_thread(wait_vehicle_s, gcs, 1.5)
            euler = await first(telemetry.subscribe_attitude_euler())
            # WHEN MAVSDK stops offboard THEN PX4 would hold: the SITL leaves OFFBOARD
            await offboard.stop()
            after = await first(telemetry.subscribe_flight_mode(), where=lambda m: m != FlightMode.OFFBOARD)
            return euler, after
        finally:
            mavsdk.destroy()

    with running_vehicle(cfg, extra_links=[f"udpout:127.0.0.1:{port}"], speedup=1) as server:
        euler, after = asyncio.run(scenario(client_for(server)))
    assert euler.roll_deg == pytest.approx(20.0, abs=0.5)
    assert after == FlightMode.HOLD
