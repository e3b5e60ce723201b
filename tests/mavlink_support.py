"""Shared helpers of the MAVLink tests: a SITL in a thread, a pymavlink client, bounded waits.

Everything runs on 127.0.0.1 with ports chosen by the OS (bind to port 0), and every
wait has a timeout, so a broken vehicle fails a test instead of hanging it.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.config import parse_config
from sitl.vehicle import ServeOptions, VehicleServer

MAV = mavutil.mavlink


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


def client_for(server, source_system: int = 255, link: int = 0):
    """A pymavlink client of the server's first (or ``link``-th) link; it announces itself
    with a heartbeat."""
    host_port = server.links[link].address.split(":", 1)[1]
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


def wait_for(predicate, timeout_s: float, what: str):
    """Poll ``predicate`` until it returns something true; that value, or AssertionError."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


class TcpProxy(threading.Thread):
    """TCP proxy from the companion (down side) to the SITL's frame server (up side),
    with injections, cuts and stalls; a new client gets a new upstream connection."""

    def __init__(self, upstream: tuple[str, int]):
        super().__init__(daemon=True)
        self.upstream = upstream
        self.listen = socket.create_server(("127.0.0.1", 0))
        self.port = self.listen.getsockname()[1]
        self._lock = threading.Lock()
        self._down: socket.socket | None = None
        self._up: socket.socket | None = None
        self.connections = 0
        self.stalled = False
        """While True, nothing is forwarded (the bytes wait in the sockets)."""
        self.stopped = False

    def run(self) -> None:
        while not self.stopped:
            socks = [self.listen] + [s for s in (self._down, self._up) if s is not None and not self.stalled]
            readable, _, _ = select.select(socks, [], [], 0.05)
            for s in readable:
                if s is self.listen:
                    conn, _ = self.listen.accept()
                    with self._lock:
                        self._close()
                        self._down, self._up = conn, socket.create_connection(self.upstream)
                        self.connections += 1
                    continue
                with self._lock:
                    if s not in (self._down, self._up):
                        continue
                    other = self._up if s is self._down else self._down
                    try:
                        data = s.recv(1 << 20)
                        if not data:
                            raise ConnectionError
                        other.sendall(data)
                    except OSError:
                        self._close()

    def _close(self) -> None:
        for s in (self._down, self._up):
            if s is not None:
                s.close()
        self._down = self._up = None

    def inject(self, data: bytes, to_sitl: bool) -> None:
        with self._lock:
            target = self._up if to_sitl else self._down
            if target is not None:
                target.sendall(data)

    def cut(self) -> None:
        with self._lock:
            self._close()

    def stop(self) -> None:
        self.stopped = True
        self.join(2.0)
        self.listen.close()


class UdpProxy(threading.Thread):
    """UDP relay from a client (the companion, udpout to :attr:`port`) to ``upstream``
    (the SITL's udpin link) and back; ``blackout`` drops everything both ways."""

    def __init__(self, upstream: tuple[str, int]):
        super().__init__(daemon=True)
        self.upstream = upstream
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.client = None
        self.blackout = False
        self.stopped = False

    def run(self) -> None:
        while not self.stopped:
            readable, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in readable:
                data, addr = s.recvfrom(65535)
                if self.blackout:
                    continue
                if s is self.front:
                    self.client = addr
                    self.back.sendto(data, self.upstream)
                elif self.client is not None:
                    self.front.sendto(data, self.client)

    def stop(self) -> None:
        self.stopped = True
        self.join(2.0)
        self.front.close()
        self.back.close()
