"""Bad input on every wire, to both endpoints, while they fly: nobody crashes, nobody stops flying.

The SITL and the companion run as the two processes ``sitl fly`` starts, but wired by
hand so the test can reach every input: the companion listens (udpin) and the SITL
pushes to it, the SITL also listens on a second link for a "ground station", and the
frame stream goes through a TCP proxy that can inject bytes in both directions and cut
the connection. Then, mid-flight: random bytes, truncated MAVLink frames, out-of-range
SET_ATTITUDE_TARGET fields to the SITL, implausible telemetry to the companion,
garbage and truncated records on the frame stream both ways, and junk HTTP to the
MJPEG view.

The two processes run free (lockstep would not survive the cut frame stream), so the
test waits for events (a log line, a reconnection, an interval on the vehicle clock),
each bounded by HANG_S of wall time only, and the vehicle's GUIDED_TIMEOUT is 10 s:
what counts is that targets never stopped, not how fast a busy machine resumes them.
"""

from __future__ import annotations

import json
import math
import os
import random
import socket
import subprocess
import sys
from pathlib import Path

import yaml

from companion.link import framing
from companion.link.quaternion import euler_to_quaternion
from tests.mavlink_support import (
    HANG_S,
    MAV,
    TcpProxy,
    free_port,
    mavutil,
    recv,
    statustexts_until,
    wait_for,
    wait_vehicle_s,
)

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"


def packed(msg, system: int = 1, component: int = 1) -> bytes:
    mav = MAV.MAVLink(None, system, component)
    return msg.pack(mav)


def test_bad_input_on_every_wire_leaves_both_endpoints_running_and_flying(tmp_path):
    rng = random.Random(20261213)
    # a 320 x 240 camera: the proxy thread below copies every frame, in this process
    mission = tmp_path / "mission.yaml"
    data = yaml.safe_load(FIG5.read_text())
    data["camera"] = {"width_px": 320, "height_px": 240}
    data["autopilot"]["guided_timeout_s"] = 10.0
    # The vehicle runs free (1.5x): after the frame stream's cut below, a companion starved of
    # CPU by other work (a busy machine) waits seconds of vehicle time for usable frames, and
    # at the default 5 s it stood down (LOITER), which is not what this test is about. The
    # binding bound is the GUIDED timeout: targets that stopped for 10 s still fail the test.
    data["link"] = {"stand_down_s": 30.0}
    mission.write_text(yaml.safe_dump(data))
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    companion_port = free_port()
    ready_file = tmp_path / "ready.json"
    sitl_log, companion_log = tmp_path / "sitl.log", tmp_path / "companion.log"
    sitl = companion = proxy = None
    try:
        with sitl_log.open("w") as out:
            sitl = subprocess.Popen(
                [sys.executable, "-m", "sitl.cli", "serve", str(mission), "--mavlink",
                 f"udpout:127.0.0.1:{companion_port}", "--mavlink", "udpin:127.0.0.1:0", "--camera-port", "0",
                 "--mjpeg-port", "0", "--speedup", "1.5", "--ready-file", str(ready_file),
                 "--record", str(tmp_path / "sitl"), "--tlog", str(tmp_path / "flight.tlog")],
                stdout=out, stderr=subprocess.STDOUT, env=env)
        ready = json.loads(wait_for(lambda: ready_file.exists() and ready_file.read_text(), HANG_S, "sitl ready"))
        cam_host, cam_port = ready["camera"].removeprefix("tcp://").split(":")
        proxy = TcpProxy((cam_host, int(cam_port)))
        proxy.start()
        with companion_log.open("w") as out:
            companion = subprocess.Popen(
                [sys.executable, "-m", "companion.cli", "run", str(mission), "--connect",
                 f"udpin:127.0.0.1:{companion_port}", "--camera", f"tcp://127.0.0.1:{proxy.port}"],
                stdout=out, stderr=subprocess.STDOUT, env=env)
        wait_for(lambda: "took control in GUIDED" in companion_log.read_text(), HANG_S, "the companion in control")
        gcs = mavutil.mavlink_connection("udpout:" + ready["mavlink"][1].split(":", 1)[1], source_system=200)
        gcs.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        recv(gcs, "HEARTBEAT", HANG_S)
        watch = mavutil.mavlink_connection("udpout:" + ready["mavlink"][1].split(":", 1)[1], source_system=202)
        watch.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        recv(watch, "HEARTBEAT", HANG_S)  # the vehicle clock, read without touching gcs's STATUSTEXTs
        to_sitl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sitl_addr = tuple(ready["mavlink"][1].split(":")[1:])
        sitl_addr = (sitl_addr[0], int(sitl_addr[1]))
        to_companion = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        companion_addr = ("127.0.0.1", companion_port)

        # WHEN out-of-range SET_ATTITUDE_TARGET fields reach the SITL, each a different fault
        bad_targets = [
            (198, (math.nan, 0.0, 0.0, 0.0), 0.0),
            (198, (0.5, 0.0, 0.0, 0.0), 0.0),
            (198, euler_to_quaternion(math.radians(170.0), 0.0, 0.0), 0.0),
            (7, euler_to_quaternion(0.1, 0.0, 0.0), 5.0),
            (199, euler_to_quaternion(0.1, 0.0, 0.0), 0.0),
        ]
        for mask, q, thrust in bad_targets:
            gcs.mav.set_attitude_target_send(0, 1, 1, mask, q, math.inf, math.nan, 1e30, thrust)
        # AND implausible telemetry, as if from the vehicle, reaches the companion, and a target too
        t_ms = 10_000
        for msg in (
            MAV.MAVLink_attitude_message(t_ms, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0),
            MAV.MAVLink_attitude_message(4_000_000_000, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0),
            MAV.MAVLink_attitude_message(t_ms, 50.0, -50.0, 99.0, 0.0, 0.0, 0.0),
            MAV.MAVLink_local_position_ned_message(t_ms, math.inf, 0.0, -50.0, 0.0, 0.0, 0.0),
            MAV.MAVLink_local_position_ned_message(t_ms, 1e12, 0.0, -50.0, 0.0, 0.0, 0.0),
            MAV.MAVLink_vfr_hud_message(math.nan, 0.0, 0, 0, 0.0, 0.0),
            MAV.MAVLink_vfr_hud_message(-3.0, 0.0, 0, 0, 0.0, 0.0),
            MAV.MAVLink_set_attitude_target_message(0, 1, 191, 7, (math.nan,) * 4, 0, 0, 0, 9.0),
        ):
            to_companion.sendto(packed(msg), companion_addr)
        # AND random bytes and truncated MAVLink frames hit both MAVLink endpoints (after the
        # targets: a truncated frame can swallow the packet after it, as in any MAVLink parser)
        whole = packed(MAV.MAVLink_param_request_read_message(1, 1, b"ROLL_LIMIT_DEG", -1), 200, 190)
        for _ in range(60):
            garbage = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 280)))
            to_sitl.sendto(garbage, sitl_addr)
            to_companion.sendto(garbage, companion_addr)
            to_sitl.sendto(whole[: rng.randint(1, len(whole) - 1)], sitl_addr)
            to_companion.sendto(whole[: rng.randint(1, len(whole) - 1)], companion_addr)
        # AND the frame stream gets garbage, a truncated frame and a cut, both ways
        proxy.inject(bytes(rng.getrandbits(8) for _ in range(5000)), to_sitl=False)
        proxy.inject(b"".join(framing.frame_record(0, 1, 320, 240, framing.Encoding.BGR8, b"\0" * 1000)[:2]),
                     to_sitl=False)
        wait_for(lambda: "malformed record skipped" in companion_log.read_text(), HANG_S,
                 "the companion to read the garbage")
        proxy.inject(framing.pack_header(framing.Kind.FRAME, 0, 0, 10) + b"notagrant!", to_sitl=True)
        wait_for(lambda: proxy.connections >= 2, HANG_S, "the companion to reconnect after the SITL dropped it")
        wait_vehicle_s(watch, 0.5)
        proxy.inject(framing.frame_record(1, 2, 320, 240, framing.Encoding.BGR8, b"\1" * 5000)[0], to_sitl=False)
        proxy.cut()
        wait_for(lambda: proxy.connections >= 3, HANG_S, "the companion to reconnect after the cut")
        # AND junk reaches the MJPEG view
        mjpeg_host, mjpeg_port = ready["mjpeg"].removeprefix("http://").rstrip("/").split(":")
        with socket.create_connection((mjpeg_host, int(mjpeg_port)), timeout=HANG_S) as junk:
            junk.sendall(bytes(rng.getrandbits(8) for _ in range(300)) + b"\r\n\r\n")
            junk.recv(1024)

        # THEN every rejected target was reported by the SITL
        texts = " | ".join(statustexts_until(gcs, "selects no", timeout_s=HANG_S))
        for reason in ("not finite", "malformed quaternion", "inverted", "outside [0, 1]"):
            assert reason in texts
        # AND 2 s of flight later both are running, and the vehicle (asked by a fresh ground
        # station, which has no backlog to read) answers, is still in GUIDED and flies
        wait_vehicle_s(watch, 2.0)
        assert sitl.poll() is None and companion.poll() is None
        checker = mavutil.mavlink_connection("udpout:" + ready["mavlink"][1].split(":", 1)[1], source_system=201)
        checker.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert recv(checker, "HEARTBEAT", HANG_S, where=lambda m: m.get_srcSystem() == 1).custom_mode == 15
        checker.mav.param_request_read_send(1, 1, b"ROLL_LIMIT_DEG", -1)
        assert recv(checker, "PARAM_VALUE", HANG_S, where=lambda m: m.param_id == "ROLL_LIMIT_DEG").param_value == 50.0
        a = recv(checker, "LOCAL_POSITION_NED", HANG_S)
        b = recv(checker, "LOCAL_POSITION_NED", HANG_S, where=lambda m: m.time_boot_ms >= a.time_boot_ms + 1000)
        assert math.hypot(b.x - a.x, b.y - a.y) > 10.0
        # AND the companion commands (it is in control, or back in control, and targets flow)
        assert "malformed record skipped" in companion_log.read_text()

        def last_state() -> str:
            return [line for line in companion_log.read_text().splitlines() if "] in control" in line
                    or "] paused" in line or "] healthy again" in line or "] standby" in line][-1]

        wait_for(lambda: "paused" not in last_state(), HANG_S, "the companion to command again")
        assert "standby" not in last_state()
        sitl_events = sitl_log.read_text()
        assert "protocol error" in sitl_events
        assert "no attitude target for" not in sitl_events  # targets never stopped for GUIDED_TIMEOUT
        # WHEN both are asked to stop THEN both stop cleanly, without a traceback
        companion.terminate()
        assert companion.wait(HANG_S) == 0
        sitl.terminate()
        assert sitl.wait(HANG_S) == 0
        assert "Traceback" not in companion_log.read_text() + sitl_log.read_text()
    finally:
        for proc in (companion, sitl):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(5.0)
        if proxy is not None:
            proxy.stop()
