"""Shared helpers of the MAVLink tests: a SITL in a thread, a pymavlink client, bounded waits.

Everything runs on 127.0.0.1 with ports chosen by the OS (bind to port 0), and every
wait has a timeout, so a broken vehicle fails a test instead of hanging it.
"""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from companion.config import load_config, parse_config  # noqa: E402
from sitl.vehicle import ServeOptions, VehicleServer  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
MAV = mavutil.mavlink


def config(name: str = "paper_fig5_waypoints.yaml", **overrides):
    return load_config(CONFIGS / name, overrides)


def small_config(**sections):
    """A minimal mission: start at the origin heading north, one waypoint far ahead."""
    data = {
        "scenario": "mavlink_test",
        "mission": {"waypoints_ne_m": [[2000.0, 0.0]]},
        "sim": {"dt_s": 0.01},
    }
    for key, value in sections.items():
        data.setdefault(key, {}).update(value)
    return parse_config(data)


@contextlib.contextmanager
def running_vehicle(cfg, extra_links=(), **options):
    """A VehicleServer in a thread; yields it. Stopped and joined on exit.

    Its first link is ``udpin`` on a free port (see :func:`client_for`); ``extra_links``
    are more connection strings (e.g. ``udpout`` to a MAVSDK listener).
    """
    options.setdefault("camera_port", None)
    options.setdefault("mjpeg_port", None)
    opts = ServeOptions(links=["udpin:127.0.0.1:0", *extra_links], **options)
    server = VehicleServer(cfg, opts, log=lambda text: None)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.stop("test over")
        thread.join(10.0)
        assert not thread.is_alive(), "the vehicle did not stop"


def client_for(server, source_system: int = 255):
    """A pymavlink client of the server's first link; it announces itself with a heartbeat."""
    host_port = server.links[0].address.split(":", 1)[1]
    conn = mavutil.mavlink_connection("udpout:" + host_port, source_system=source_system, source_component=190)
    conn.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert conn.wait_heartbeat(timeout=5.0) is not None, "no heartbeat from the vehicle"
    return conn


def recv(conn, kind, timeout_s: float = 5.0, where=None):
    """The next message of type ``kind`` (str or list) for which ``where(msg)`` holds."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
        if msg is not None and (where is None or where(msg)):
            return msg
    raise AssertionError(f"no {kind} within {timeout_s} s")


def statustexts_until(conn, needle: str, timeout_s: float = 5.0) -> list[str]:
    """Collect STATUSTEXTs until one contains ``needle``; returns them all.

    Long texts arrive as MAVLink 2 chunks (same non-zero id, chunk_seq 0, 1, ...; the
    last chunk is shorter than 50 characters); they are joined here, as a ground
    station does.
    """
    texts: list[str] = []
    partial: dict[int, str] = {}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=max(0.01, deadline - time.monotonic()))
        if msg is None:
            continue
        text = msg.text
        if msg.id:
            partial[msg.id] = partial.get(msg.id, "") + text
            if len(text) == 50:
                continue
            text = partial.pop(msg.id)
        texts.append(text)
        if needle in text:
            return texts
    raise AssertionError(f"no STATUSTEXT containing {needle!r} within {timeout_s} s; got {texts}")


def command(conn, cmd: int, *params: float, timeout_s: float = 5.0):
    """COMMAND_LONG to the vehicle; returns its COMMAND_ACK."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    return recv(conn, "COMMAND_ACK", timeout_s, where=lambda m: m.command == cmd)


def free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
