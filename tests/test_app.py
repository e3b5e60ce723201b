"""companion run as a user runs it: bad arguments, no vehicle, SIGINT, a lost link, a
stalled camera, and the end-of-mission hand-back.

The companion is a real subprocess (`python -m companion.cli run`); the vehicle is sitl
serve, in a thread of the test or as `sitl fly` starts it. Between them, where a test
needs it, sit relays that can black out the MAVLink link or stall the frame stream.

The companion keeps its own clock (its link and camera timeouts are its own), so the
vehicle runs free here; each wait is for an event, bounded by HANG_S of wall time only
(a hang), never a timing assertion.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.flights import fly
from tests.mavlink_support import (
    HANG_S,
    TcpProxy,
    UdpProxy,
    client_for,
    free_port,
    recv,
    running_vehicle,
    small_config,
    wait_for,
)

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"
ENV = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")


def companion(*args: str, log: Path | None = None, **kw):
    cmd = [sys.executable, "-m", "companion.cli", "run", *args]
    if log is None:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=HANG_S, env=ENV, **kw)
    return subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT, env=ENV)


def fig5_with_link(tmp_path: Path, **link) -> Path:
    """Fig 5's config with these ``link`` settings, as ``mission.yaml`` in ``tmp_path``."""
    config = tmp_path / "mission.yaml"
    data = yaml.safe_load(FIG5.read_text())
    data["link"] = link
    config.write_text(yaml.safe_dump(data))
    return config


def stop(proc) -> int:
    if proc.poll() is None:
        proc.kill()
    return proc.wait(HANG_S)


# --------------------------------------------------------------------------- bad arguments


def test_a_bad_config_is_one_message_and_exit_status_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    data = yaml.safe_load(FIG5.read_text())
    data["autopilot"]["roll_limit_deg"] = 200
    bad.write_text(yaml.safe_dump(data))
    result = companion(str(bad))
    assert result.returncode == 2
    assert "autopilot.roll_limit_deg" in result.stderr
    assert "Traceback" not in result.stderr


def test_a_missing_config_and_a_bad_camera_url_are_exit_status_2(tmp_path):
    missing = companion(str(tmp_path / "nope.yaml"))
    assert missing.returncode == 2 and "no such file" in missing.stderr
    camera = companion(str(FIG5), "--camera", str(tmp_path / "no_such_video.mp4"))
    assert camera.returncode == 2 and "cannot open it" in camera.stderr
    stream = companion(str(FIG5), "--camera", "tcp://127.0.0.1")
    assert stream.returncode == 2 and "tcp://HOST:PORT" in stream.stderr
    assert "Traceback" not in missing.stderr + camera.stderr + stream.stderr


def test_an_unusable_connection_string_is_exit_status_2():
    result = companion(str(FIG5), "--connect", "udpin:127.0.0.1:99999")
    assert result.returncode == 2
    assert "PORT 0..65535" in result.stderr and "Traceback" not in result.stderr


def test_no_vehicle_is_said_and_exit_status_1():
    result = companion(str(FIG5), "--connect", f"udpout:127.0.0.1:{free_port()}", "--wait-vehicle", "1")
    assert result.returncode == 1
    assert "no autopilot HEARTBEAT" in result.stderr
    assert "Traceback" not in result.stderr


# --------------------------------------------------------------------------- a live vehicle


def test_sigint_hands_control_back_and_exits_cleanly(tmp_path):
    log = tmp_path / "companion.log"
    with running_vehicle(small_config(), speedup=1, camera_port=0) as server:
        gcs = client_for(server)
        proc = companion(str(FIG5), "--connect", "udpout:" + server.links[0].address.split(":", 1)[1],
                         "--camera", f"tcp://127.0.0.1:{server.frames.port}", log=log)
        try:
            wait_for(lambda: "took control in GUIDED" in log.read_text(), HANG_S, "the companion to take control")
            assert recv(gcs, "HEARTBEAT", HANG_S, where=lambda m: m.custom_mode == 15)
            # WHEN the user presses Ctrl-C
            proc.send_signal(signal.SIGINT)
            # THEN it exits 0 without a traceback, after handing control back: the vehicle loiters
            assert proc.wait(HANG_S) == 0
            text = log.read_text()
            assert "handed back: shutdown: the autopilot flies LOITER" in text
            assert "Traceback" not in text
            assert recv(gcs, "HEARTBEAT", HANG_S, where=lambda m: m.custom_mode == 12)
        finally:
            stop(proc)


def test_lost_heartbeat_and_stale_frames_stop_commanding_and_control_resumes(tmp_path):
    log = tmp_path / "companion.log"
    cfg = small_config(autopilot={"guided_timeout_s": 3.0})
    with running_vehicle(cfg, speedup=2, camera_port=0) as server:
        host, port = server.links[0].address.split(":")[1:]
        mavlink = UdpProxy((host, int(port)))
        frames = TcpProxy(("127.0.0.1", server.frames.port))
        mavlink.start()
        frames.start()
        proc = companion(str(FIG5), "--connect", f"udpout:127.0.0.1:{mavlink.port}",
                         "--camera", f"tcp://127.0.0.1:{frames.port}", log=log)
        def guided_now() -> str:
            """The vehicle's latest GUIDED event: following targets, or loitering without them."""
            return ([t for _, t in server.truth.events if "GUIDED:" in t] or [""])[-1]

        try:
            wait_for(lambda: "took control in GUIDED" in log.read_text(), HANG_S, "the companion to take control")
            # GIVEN the vehicle following the companion's targets (on a busy machine the
            # companion may take control and pause before its first target goes out)
            wait_for(lambda: guided_now().endswith("following attitude targets"), HANG_S,
                     "the vehicle to follow the companion's targets")
            # WHEN the MAVLink link goes dark for longer than the 3 s link timeout
            mavlink.blackout = True
            wait_for(lambda: "commanding: lost the vehicle link" in log.read_text(), HANG_S,
                     "the companion to notice the lost link")
            # THEN the vehicle, without targets, holds for GUIDED_TIMEOUT and loiters
            wait_for(lambda: "loitering at the guided point" in guided_now(), HANG_S, "the vehicle's GUIDED timeout")
            # WHEN the link comes back THEN the companion says so and commands again; the vehicle follows
            mavlink.blackout = False
            wait_for(lambda: "healthy again: commanding" in log.read_text(), HANG_S, "the companion to resume")
            wait_for(lambda: guided_now().endswith("following attitude targets"), HANG_S,
                     "the vehicle to follow targets again")
            # WHEN the camera stalls THEN it stops commanding, saying why, and resumes when frames return
            before = log.read_text().count("healthy again")
            stale_before = log.read_text().count("stopped commanding: camera frames stale")
            frames.stalled = True
            wait_for(lambda: log.read_text().count("stopped commanding: camera frames stale") > stale_before, HANG_S,
                     "the companion to notice stale frames")
            frames.stalled = False
            wait_for(lambda: log.read_text().count("healthy again") > before, HANG_S, "the companion to resume")
            assert proc.poll() is None
            assert recv(client_for(server), "HEARTBEAT", HANG_S).custom_mode == 15  # a fresh client: no old heartbeats
        finally:
            stop(proc)
            mavlink.stop()
            frames.stop()


# --------------------------------------------------------------------------- mission end


@pytest.mark.parametrize(("end_action", "mode"), [("loiter", "LOITER"), ("rtl", "RTL")])
def test_mission_end_hands_control_back_as_configured(tmp_path, end_action, mode):
    # GIVEN one waypoint 300 m ahead, nothing in the way, and an end action
    mission = tmp_path / "mission.yaml"
    mission.write_text(yaml.safe_dump({
        "scenario": f"end_{end_action}",
        "vehicle": {"initial": {"position_ne_m": [0, 0], "heading_deg": 0}},
        "mission": {"waypoints_ne_m": [[300, 0]], "end_action": end_action},
        "sim": {"duration_s": 50, "after_mission_s": 12},
    }))
    result = fly(mission, tmp_path / "out", timeout_s=120)
    assert result["problems"] == []
    log = (tmp_path / "out" / "companion.log").read_text()
    # THEN at mission end the companion hands back, and the vehicle flies that mode from then on
    assert f"handed back: mission complete (end_action {end_action}): the autopilot flies {mode}" in log
    with (tmp_path / "out" / "sitl" / "truth.csv").open() as f:
        truth = list(csv.DictReader(f))
    assert truth[-1]["mode"] == mode
    first = next(i for i, r in enumerate(truth) if r["mode"] == mode)
    assert {r["mode"] for r in truth[first:]} == {mode}
    # AND the autopilot's own navigation flies it: RTL heads for home, LOITER circles where it was
    home_range = [math.hypot(float(r["north_m"]), float(r["east_m"])) for r in truth[first:]]
    if mode == "RTL":  # turned around: in the last 3 s (300 steps) it closes on home at nearly V = 15 m/s
        assert (home_range[-301] - home_range[-1]) / 3.0 > 0.9 * 15.0
    else:
        start = (float(truth[first]["north_m"]), float(truth[first]["east_m"]))
        spread = [math.hypot(float(r["north_m"]) - start[0], float(r["east_m"]) - start[1]) for r in truth[first:]]
        assert max(spread) < 2.2 * 60.0  # within the loiter circle's diameter (WP_LOITER_RAD 60 m)


def test_a_video_file_camera_flies_until_it_runs_out_then_commanding_stops(tmp_path):
    # GIVEN a 2 s video (cv2.VideoWriter, MJPG) of the SITL's camera size: sky over ground
    import cv2
    import numpy as np

    video = tmp_path / "camera.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    frame = np.zeros((480, 640, 3), np.uint8)
    frame[:240] = (230, 200, 160)
    frame[240:] = (80, 130, 110)
    for _ in range(60):
        writer.write(frame)
    writer.release()
    # AND a vehicle that holds the companion's last (level) target however long its targets stop
    # (GUIDED_TIMEOUT 120 s), and a companion that waits as long (link.stand_down_s 600 s): the
    # vehicle runs free, so a companion starved of CPU for seconds misses targets and telemetry
    # (on a busy machine the vehicle then loitered, banked, and the video's level horizon no
    # longer matched); only what the file shows decides the outcome
    config = fig5_with_link(tmp_path, stand_down_s=600.0)
    log = tmp_path / "companion.log"
    with running_vehicle(small_config(autopilot={"guided_timeout_s": 120.0}), speedup=1) as server:
        proc = companion(str(config), "--connect", "udpout:" + server.links[0].address.split(":", 1)[1],
                         "--camera", str(video), log=log)
        try:
            # THEN the companion takes control on the file's frames (stamped with the vehicle clock)
            wait_for(lambda: "took control in GUIDED" in log.read_text(), HANG_S, "the companion to take control")
            # AND when the file ends it says so and stops commanding: frames are stale (or, paused
            # already by a stall, says that it still does not command, now because they are stale)
            wait_for(lambda: "has no more frames" in log.read_text(), HANG_S, "the end of the video")

            def stale_after_the_end() -> bool:
                after = log.read_text().split("has no more frames", 1)[1]
                return any(f"{said} commanding: camera frames stale" in after for said in ("stopped", "still not"))

            wait_for(stale_after_the_end, HANG_S, "the companion to stop commanding")
        finally:
            stop(proc)


def test_a_capped_lens_is_a_sick_camera_not_an_obstacle_and_the_companion_stands_down(tmp_path):
    # GIVEN a camera that sees nothing (a capped lens: black frames) and a vehicle flying AUTO
    import cv2
    import numpy as np

    video = tmp_path / "capped.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    for _ in range(30):
        writer.write(np.zeros((480, 640, 3), np.uint8))
    writer.release()
    config = fig5_with_link(tmp_path, stand_down_s=2.0)
    log = tmp_path / "companion.log"
    with running_vehicle(small_config(), speedup=1) as server:
        gcs = client_for(server)
        proc = companion(str(config), "--connect", "udpout:" + server.links[0].address.split(":", 1)[1],
                         "--camera", str(video), log=log)
        try:
            # THEN it never takes control, says the camera is unhealthy, and after
            # link.stand_down_s hands the blind AUTO mission to LOITER
            wait_for(lambda: "stood down: cannot fly safely" in log.read_text(), HANG_S, "the companion to stand down")
            text = log.read_text()
            assert "camera unhealthy: " in text and "took control" not in text
            wait_for(lambda: "standing down: the autopilot flies LOITER" in log.read_text(), HANG_S, "LOITER")
            assert recv(gcs, "HEARTBEAT", HANG_S, where=lambda m: m.custom_mode == 12)
        finally:
            stop(proc)
