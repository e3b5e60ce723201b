"""Shared helpers of the MAVLink tests: a SITL in a thread, a pymavlink client, bounded waits.

Everything runs on 127.0.0.1 with ports chosen by the OS (bind to port 0), and every
wait has a timeout, so a broken vehicle fails a test instead of hanging it.

A vehicle started with ``running_vehicle(cfg, lockstep=True)`` runs in lockstep with
the test (:class:`Lockstep`): it advances one simulation step at a time, and only
while a helper here (:func:`recv`, :func:`statustexts_until`, :func:`command`) waits
for a message that has not come yet. Their timeouts are then vehicle seconds, and the
test can be as slow as the machine makes it without the vehicle running ahead of it:
a GUIDED timeout, a rate or a roll response comes out the same on a busy machine. A
wall-clock bound (:data:`HANG_S`) remains on every wait, for a hung process only.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import socket
import subprocess
import sys
import threading
import time
import weakref
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.config import parse_config
from companion.link import framing
from sitl.clock import LOCKSTEP_TIMEOUT_S
from sitl.vehicle import ServeOptions, VehicleServer

MAV = mavutil.mavlink
HANG_S = 60.0
"""Wall-clock bound of a wait that only a hung process misses (not a timing assertion)."""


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


_CLOCKS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
"""The :class:`Lockstep` of each lockstep server and of each client of one."""

LOCKSTEP_CAMERA = {"width_px": 64, "height_px": 48, "frame_rate_hz": 0.01}
"""The camera of a lockstep vehicle: its frames go to the clock, which ignores them,
so the smallest and rarest (one at t = 0, then one per 100 s)."""


@contextlib.contextmanager
def running_vehicle(cfg, extra_links=(), lockstep: bool = False, **options):
    """A VehicleServer in a thread; yields it. Stopped and joined on exit.

    Its first link is ``udpin`` on a free port (see :func:`client_for`); ``extra_links``
    are more connection strings (e.g. ``udpout`` to a MAVSDK listener). ``lockstep``:
    the test holds the vehicle's clock (module docstring; the camera is then
    :data:`LOCKSTEP_CAMERA`); otherwise it runs free at ``speedup`` x real time.
    """
    options.setdefault("camera_port", 0 if lockstep else None)
    options.setdefault("mjpeg_port", None)
    if lockstep:
        cfg = cfg.model_copy(update={"camera": cfg.camera.model_copy(update=LOCKSTEP_CAMERA)})
    opts = ServeOptions(links=["udpin:127.0.0.1:0", *extra_links], lockstep=lockstep, **options)
    server = VehicleServer(cfg, opts, log=print)  # pytest shows it for a failed test only
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    clock = None
    try:
        if lockstep:
            clock = _CLOCKS[server] = Lockstep(server.frames.port, cfg.sim.dt_s)
        yield server
    finally:
        server.stop("test over")
        thread.join(HANG_S)
        if clock is not None:
            clock.close()
        assert not thread.is_alive(), "the vehicle did not stop"


class Lockstep:
    """The clock of a lockstep vehicle, held by the test: the vehicle's camera client,
    which answers each SYNC with a GRANT of one simulation step only when a helper of
    this module waits for a message that has not come yet (protocol in
    companion.link.framing). Between waits the vehicle stands still, so what a test
    does and when, in vehicle time, does not depend on how fast the machine is."""

    def __init__(self, port: int, dt_s: float):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=HANG_S)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._file = self.sock.makefile("rb")
        self.step_us = int(round(dt_s * 1e6))
        self.targets_sent = 0
        """SET_ATTITUDE_TARGETs the test has sent (see :func:`count_target`)."""
        self.paused_us = self._next_sync()
        """Vehicle time at which the vehicle waits, us."""

    def _read(self, n: int) -> bytes:
        data = self._file.read(n)
        if len(data) != n:
            raise AssertionError("the vehicle closed the lockstep connection")
        return data

    def _next_sync(self) -> int:
        while True:
            header = framing.unpack_header(self._read(framing.HEADER.size))
            if header.length:
                self._read(header.length)  # a FRAME: not looked at
            if header.kind is framing.Kind.SYNC:
                return header.time_us

    def step(self) -> None:
        """Let the vehicle run one step; returns when it waits again."""
        self.sock.sendall(framing.grant_record(self.paused_us + self.step_us, self.targets_sent))
        self.paused_us = self._next_sync()

    def caught_up(self, conn) -> bool:
        """Has ``conn`` read everything the vehicle sent up to its pause? (The vehicle's
        last message on each link before it pauses is an ATTITUDE stamped then.)"""
        att = conn.messages.get("ATTITUDE")
        return att is not None and att.time_boot_ms * 1000 >= self.paused_us

    def close(self) -> None:
        self._file.close()
        self.sock.close()


def client_for(server, source_system: int = 255, link: int = 0):
    """A pymavlink client of the server's first (or ``link``-th) link; it announces itself
    with a heartbeat."""
    host_port = server.links[link].address.split(":", 1)[1]
    conn = mavutil.mavlink_connection("udpout:" + host_port, source_system=source_system, source_component=190)
    with contextlib.suppress(OSError):  # room for ~40 s of a lockstep vehicle's messages (default: ~2 s)
        conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, CLIENT_RCVBUF_BYTES)
    clock = _CLOCKS.get(server)
    if clock is not None:
        _CLOCKS[conn] = clock
    conn.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert conn.wait_heartbeat(timeout=HANG_S) is not None, "no heartbeat from the vehicle"
    return conn


CLIENT_RCVBUF_BYTES = 4 << 20
"""Receive buffer asked for a client (the kernel caps it at net.core.rmem_max): a client
the test does not read meanwhile keeps what the vehicle sends instead of dropping it."""


def clock_of(conn_or_server) -> Lockstep | None:
    """The :class:`Lockstep` of a lockstep server or of a client of one, else None."""
    return _CLOCKS.get(conn_or_server)


def count_target(conn) -> None:
    """Note one SET_ATTITUDE_TARGET sent on ``conn``: a lockstep vehicle waits for it to
    arrive before it next advances."""
    clock = _CLOCKS.get(conn)
    if clock is not None:
        clock.targets_sent += 1


def messages(conn, kind, timeout_s: float):
    """The messages of type ``kind`` (str or list) as they come, until ``timeout_s``
    has passed, then AssertionError: vehicle seconds on a lockstep vehicle, which is
    stepped while nothing is waiting to be read; otherwise wall seconds."""
    clock = _CLOCKS.get(conn)
    hang = time.monotonic() + HANG_S
    if clock is None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = conn.recv_match(type=kind, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
            if msg is not None:
                yield msg
        raise AssertionError(f"no {kind} within {timeout_s} s")
    end_us = clock.paused_us + int(round(timeout_s * 1e6))
    lost = time.monotonic() + LOCKSTEP_TIMEOUT_S / 2
    while True:
        msg = conn.recv_match(type=kind, blocking=False)
        if msg is not None:
            yield msg
            continue
        if clock.caught_up(conn):
            if clock.paused_us >= end_us:
                raise AssertionError(f"no {kind} within {timeout_s} s of vehicle time")
            clock.step()
            lost = time.monotonic() + LOCKSTEP_TIMEOUT_S / 2
            continue
        if time.monotonic() > min(hang, lost):  # before the vehicle gives up on the clock
            raise AssertionError(f"the vehicle's messages up to t = {clock.paused_us / 1e6} s never came "
                                 "(lost to a full socket buffer? drain() a client not read for long)")
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.01)  # the rest is on its way
        if msg is not None:
            yield msg


def drain(conn) -> None:
    """Read and drop whatever ``conn`` has received so far, so that it next reads fresh
    messages, not a backlog. A client not read for long (a second client of a lockstep
    vehicle, while the test reads the first) may have lost messages to a full socket
    buffer, the lockstep marker among them: the vehicle is then stepped once, for a
    new one."""
    while conn.recv_match(blocking=False) is not None:
        pass
    clock = _CLOCKS.get(conn)
    if clock is not None:
        clock.step()


def wait_vehicle_s(conn, seconds: float) -> int:
    """Wait until ``seconds`` of vehicle time have passed, read from the stamps of the
    vehicle's LOCAL_POSITION_NED (after a :func:`drain`, so not from a backlog); returns
    the time_boot_ms reached. Bounded by :data:`HANG_S` of wall time on a free vehicle."""
    drain(conn)
    timeout_s = seconds + 1.0 if conn in _CLOCKS else HANG_S
    start = recv(conn, "LOCAL_POSITION_NED", timeout_s).time_boot_ms
    end = start + int(round(seconds * 1000.0))
    return recv(conn, "LOCAL_POSITION_NED", timeout_s, where=lambda m: m.time_boot_ms >= end).time_boot_ms


def recv(conn, kind, timeout_s: float = 5.0, where=None):
    """The next message of type ``kind`` (str or list) for which ``where(msg)`` holds,
    within ``timeout_s`` (see :func:`messages`)."""
    for msg in messages(conn, kind, timeout_s):
        if where is None or where(msg):
            return msg
    raise AssertionError("unreachable: messages() ends by raising")


def statustexts_until(conn, needle: str, timeout_s: float = 5.0) -> list[str]:
    """Collect STATUSTEXTs until one contains ``needle``; returns them all.

    Long texts arrive as MAVLink 2 chunks (same non-zero id, chunk_seq 0, 1, ...; the
    last chunk is shorter than 50 characters); they are joined here, as a ground
    station does.
    """
    texts: list[str] = []
    partial: dict[int, str] = {}
    try:
        for msg in messages(conn, "STATUSTEXT", timeout_s):
            text = msg.text
            if msg.id:
                partial[msg.id] = partial.get(msg.id, "") + text
                if len(text) == 50:
                    continue
                text = partial.pop(msg.id)
            texts.append(text)
            if needle in text:
                return texts
    except AssertionError as err:
        raise AssertionError(f"no STATUSTEXT containing {needle!r}: {err}; got {texts}") from None
    raise AssertionError("unreachable: messages() ends by raising")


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
    """Poll ``predicate`` until it returns something true; that value, or AssertionError
    after ``timeout_s`` of wall time (a bound for a hang: give a generous one)."""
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


PROCESS_ENV = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
"""The environment of the ``sitl serve`` / ``companion run`` subprocesses of a test."""


@dataclass
class ServedMission:
    """A lockstep ``sitl serve`` subprocess and the ground station on its second link
    (:func:`served_with_ground_station`)."""

    mission: Path
    tmp_path: Path
    gcs: object
    """A pymavlink ``udpin`` connection (system 255) the vehicle pushes its second link to."""
    sitl: subprocess.Popen
    addresses: dict
    """The vehicle's ready file: its ``mavlink`` links and ``camera`` URL."""
    companion: subprocess.Popen | None = None

    def start_companion(self) -> subprocess.Popen:
        """``companion run`` of the mission on the vehicle's first link and its camera;
        its log in ``companion.log``, its records in ``companion/``."""
        with (self.tmp_path / "companion.log").open("w") as out:
            self.companion = subprocess.Popen(
                [sys.executable, "-m", "companion.cli", "run", str(self.mission), "--connect",
                 "udpout:" + self.addresses["mavlink"][0].split(":", 1)[1], "--camera", self.addresses["camera"],
                 "--log-dir", str(self.tmp_path / "companion")], stdout=out, stderr=subprocess.STDOUT,
                env=PROCESS_ENV)
        return self.companion


@contextlib.contextmanager
def served_with_ground_station(tmp_path: Path, mission: Path, *serve_args: str):
    """``sitl serve MISSION --lockstep`` as a subprocess (``serve_args`` added, e.g.
    ``--duration``), its first link ``udpin`` for the companion, its second pushing to a
    pymavlink ground station, its log in ``sitl.log``; yields a :class:`ServedMission`
    once the vehicle is ready. On exit both processes are stopped (SIGTERM, then SIGKILL
    after 10 s) and the ground station closed."""
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
    ready = tmp_path / "ready.json"
    served = None
    sitl = None
    try:
        with (tmp_path / "sitl.log").open("w") as out:
            sitl = subprocess.Popen(
                [sys.executable, "-m", "sitl.cli", "serve", str(mission), "--lockstep", "--mavlink",
                 "udpin:127.0.0.1:0", "--mavlink", f"udpout:127.0.0.1:{gcs.port.getsockname()[1]}",
                 "--camera-port", "0", "--no-mjpeg", "--ready-file", str(ready), *serve_args],
                stdout=out, stderr=subprocess.STDOUT, env=PROCESS_ENV)
        addresses = json.loads(wait_for(lambda: ready.exists() and ready.read_text(), 120.0, "sitl ready"))
        served = ServedMission(mission, tmp_path, gcs, sitl, addresses)
        yield served
    finally:
        for proc in (served.companion if served is not None else None, sitl):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(10.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(10.0)
        gcs.close()
