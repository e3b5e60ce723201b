"""``sitl serve --hold-until-client``: a free-running SITL whose clock starts when a
client shows up (its first MAVLink message, or a camera client); ``--hold-until-camera``:
when a camera client connects, MAVLink answered meanwhile, which is what ``sitl fly
--no-lockstep`` runs (as lockstep starts), so that a companion slow to start (seconds on
a busy machine) does not find the aircraft already past the first obstacle, flown there
by the autopilot alone, and a slow start-up does not change the flight.

A real SITL in a thread, pushing its MAVLink to a real pymavlink listener (which sends
nothing), a real MAVLink client and a real TCP client of the frame stream, on 127.0.0.1.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from sitl import cli
from tests.mavlink_support import HANG_S, MAV, free_port, recv, running_vehicle, small_config

SPEEDUP = 20.0
HELD_WALL_S = 1.0
"""How long the test watches the held vehicle: 20 s of flight at SPEEDUP were it running."""


@pytest.mark.parametrize("client", ["mavlink", "camera"])
def test_the_clock_stays_at_zero_until_a_client_shows_up_then_runs_free(client):
    # GIVEN sitl serve free running at 20x, held until a client shows up, pushing its MAVLink
    # to a listener that sends nothing
    port = free_port()
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    try:
        with running_vehicle(small_config(), extra_links=[f"udpout:127.0.0.1:{port}"], speedup=SPEEDUP,
                             camera_port=0, hold_until_client=True) as server:
            # WHEN a wall second passes with no client (heartbeats go once a wall second, held or not)
            assert listener.wait_heartbeat(timeout=HANG_S) is not None
            stamps = []
            until = time.monotonic() + HELD_WALL_S
            while time.monotonic() < until:
                msg = listener.recv_match(blocking=True, timeout=0.05)
                if msg is not None and hasattr(msg, "time_boot_ms"):
                    stamps.append(msg.time_boot_ms)
            # THEN the vehicle clock has not moved: no stamp past 0, and it is where it started
            assert server.time_s == 0.0
            assert all(stamp == 0 for stamp in stamps), stamps
            assert (server.autopilot.truth.north_m, server.autopilot.truth.east_m) == (0.0, 0.0)
            # WHEN a client shows up: a ground station's heartbeat, or the companion's camera client
            if client == "mavlink":
                gcs = mavutil.mavlink_connection("udpout:" + server.links[0].address.split(":", 1)[1])
                gcs.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                shown_up = gcs
            else:
                shown_up = socket.create_connection(("127.0.0.1", server.frames.port), timeout=HANG_S)
            try:
                # THEN the clock runs, at the pace asked for: 2 s of flight in well under HANG_S
                later = recv(listener, "LOCAL_POSITION_NED", HANG_S, where=lambda m: m.time_boot_ms >= 2000)
                assert later.x > 15.0  # north at 15 m/s for about 2 s
            finally:
                shown_up.close()
    finally:
        listener.close()


def test_held_until_the_camera_mavlink_is_answered_with_the_clock_stopped_then_it_runs():
    # GIVEN sitl serve free running at 20x, held until a camera client connects (sitl fly --no-lockstep)
    with running_vehicle(small_config(), speedup=SPEEDUP, camera_port=0, hold_until_camera=True) as server:
        # WHEN a MAVLink client (the companion starting up) asks for a stream and a wall second passes
        gcs = mavutil.mavlink_connection("udpout:" + server.links[0].address.split(":", 1)[1])
        try:
            gcs.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            gcs.mav.command_long_send(1, 1, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                      MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000, 0, 0, 0, 0, 0)
            # THEN it is answered, and the clock stays at 0: nothing stamped comes, the aircraft has not moved
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=HANG_S)
            assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED
            until = time.monotonic() + HELD_WALL_S
            while time.monotonic() < until:
                msg = gcs.recv_match(blocking=True, timeout=0.05)
                assert msg is None or getattr(msg, "time_boot_ms", 0) == 0, msg
            assert server.time_s == 0.0
            assert (server.autopilot.truth.north_m, server.autopilot.truth.east_m) == (0.0, 0.0)
            # WHEN the camera client connects THEN the clock runs at the pace asked for
            with socket.create_connection(("127.0.0.1", server.frames.port), timeout=HANG_S):
                later = recv(gcs, "LOCAL_POSITION_NED", HANG_S, where=lambda m: m.time_boot_ms >= 2000)
            assert later.x > 15.0  # north at 15 m/s for about 2 s
        finally:
            gcs.close()


def test_hold_until_camera_without_a_camera_is_a_one_line_error(capsys):
    config = Path(__file__).resolve().parent.parent / "configs" / "paper_fig5_waypoints.yaml"
    assert cli.main(["serve", str(config), "--hold-until-camera", "--no-camera"]) == 2
    err = capsys.readouterr().err
    assert err == "error: --hold-until-camera needs the frame stream (the clock starts when its client connects)\n"
