"""Faults between the companion and the vehicle, for ``sitl fly`` and the tests.

Three pieces, each a thread of the ``sitl fly`` process (or of a test) on 127.0.0.1:

* :class:`MavlinkFaultProxy`, a UDP proxy for MAVLink. The companion sends to the
  proxy's port (``--connect udpout:127.0.0.1:PORT``); the proxy is one client of the
  vehicle's ``udpin`` port. Per direction (``telemetry`` = vehicle -> companion,
  ``commands`` = companion -> vehicle) a :class:`LinkFaults` says: loss probability,
  one-way latency, jitter, duplication and reordering. Every datagram (one MAVLink
  packet) draws four numbers from the direction's own ``random.Random`` seeded from
  the seed and the direction's name, so a run is determined by the seed and the
  order in which datagrams arrive.

  - loss: the datagram is dropped with probability ``loss``;
  - latency and jitter: it is delivered ``latency_ms + U(0, jitter_ms)`` later, never
    before the one admitted before it (a radio or a serial line delays, it does not
    reorder: jitter alone keeps the order);
  - duplicate: it is delivered twice, back to back, with probability ``duplicate``;
  - reorder: with probability ``reorder`` it is held and delivered just after the next
    datagram of its direction (at most one is held at a time; a held datagram with no
    successor within :data:`REORDER_HOLD_MAX_S` of vehicle time goes out alone).

  **Delays are in vehicle time.** The proxy keeps a :class:`VehicleClock`: the newest
  ``time_boot_ms`` of the ATTITUDE messages passing from the vehicle, advanced at the
  run's speed-up between two of them (by at most :data:`CLOCK_EXTRAPOLATION_MAX_S`).
  Free-running at N x real time a 200 ms latency is then a 200/N ms wall delay, and
  it stays 200 ms of vehicle time when the SITL falls behind N x or is stopped. The
  vehicle-time age of every ATTITUDE at delivery is measured (``telemetry_age_ms`` in
  :meth:`MavlinkFaultProxy.stats`), so a run can show the latency it really had. The
  clock's resolution is the ATTITUDE period (10-20 ms at the rates the companion asks).
  Until the vehicle's clock starts (``sitl fly`` holds the SITL's clock at 0 until the
  companion's camera connects) the proxy's clock runs on the wall clock from the
  proxy's start, so the start-up's commands and answers go through, delayed; the first
  stamp past 0 restarts it there, and what is queued keeps the delay it has left.

  **Not in lockstep.** In lockstep the vehicle clock moves only when the companion
  answers: the SITL waits (up to 1 s of wall time, each time) for every
  SET_ATTITUDE_TARGET the companion announced, and the companion waits for the
  ATTITUDE stamped at each pause. A packet held "until the vehicle clock has advanced
  by the latency" is then waited for by the very process whose clock it waits on: the
  run stalls instead of being delayed, and a lost packet costs a timeout. So link
  faults need a free-running SITL: :func:`check` refuses the combination and ``sitl
  fly`` runs free whenever a link fault is asked for.

* :class:`FrameStreamFaultProxy`, a TCP proxy for the camera frame stream
  (companion.link.framing). FRAME records are dropped with probability ``drop``,
  not forwarded at all while their capture time is in a freeze (the camera stalls:
  ``freeze_s`` seconds of vehicle time from ``freeze_at_s``), and the first frame
  captured at or after ``bad_stamp_at_s`` can be stamped ``bad_stamp_offset_s`` off
  (the issue: one frame stamped 1000 s in the future switched the companion's
  staleness check off). SYNC and GRANT records pass untouched, so camera faults work
  in lockstep too (the SITL still pauses; the companion answers with no frame).

* :class:`GroundStation`, a real pymavlink client joining the *same* MAVLink port of
  the vehicle as the companion, as ``mavproxy.py --master udpout:HOST:PORT`` does:
  HEARTBEAT as MAV_TYPE_GCS every second and REQUEST_DATA_STREAM(MAV_DATA_STREAM_ALL,
  4 Hz) at once and then every 15 s (MAVProxy's ``streamrate`` default and its
  ``msg_period``), both on the vehicle clock read from the vehicle's messages. The
  SITL keeps stream rates per link, like ArduPilot: every client of one ``udpin`` port
  shares them, so the ground station's request replaces the companion's rates.
"""

from __future__ import annotations

import contextlib
import heapq
import math
import random
import select
import socket
import statistics
import threading
import time
from dataclasses import asdict, dataclass, field

from companion.link import framing

REORDER_HOLD_MAX_S = 1.0
"""A datagram held for reordering goes out alone after this much vehicle time."""
CLOCK_EXTRAPOLATION_MAX_S = 0.02
"""The proxy's vehicle clock runs on at most this far past the newest stamp seen (one
control period at 50 Hz): a vehicle that falls behind or stops cannot let held
packets out early by more than this."""
PROXY_RCVBUF_BYTES = 4 << 20
"""Receive buffer of each proxy socket: a proxy thread starved of CPU for seconds keeps
what arrives meanwhile (the default, ~200 KB, held about 1.5 s of a vehicle's telemetry:
the kernel dropped the rest, beyond the configured loss, and the next stamp jumped the
proxy's clock by the gap)."""
MAVLINK_ID_ATTITUDE = 30
GCS_HEARTBEAT_PERIOD_S = 1.0
GCS_STREAM_RATE_HZ = 4
"""MAVProxy's default ``streamrate``."""
GCS_STREAM_REQUEST_PERIOD_S = 15.0
"""MAVProxy re-sends REQUEST_DATA_STREAM every 15 s (``msg_period``), changed or not."""
UDP_MAX = 65535


class FaultError(ValueError):
    """A fault setting that cannot be applied; the message says which and why."""


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class LinkFaults:
    """Faults of one direction of the MAVLink link (delays in vehicle time)."""

    loss: float = 0.0
    """Probability that a datagram is dropped, 0..1."""
    latency_ms: float = 0.0
    """One-way delay, ms of vehicle time, >= 0."""
    jitter_ms: float = 0.0
    """Extra delay uniform in [0, jitter_ms], ms of vehicle time, >= 0 (order kept)."""
    duplicate: float = 0.0
    """Probability that a datagram is delivered twice, 0..1."""
    reorder: float = 0.0
    """Probability that a datagram is delivered after the next one, 0..1."""

    @property
    def active(self) -> bool:
        return any((self.loss, self.latency_ms, self.jitter_ms, self.duplicate, self.reorder))

    def problems(self, name: str) -> list[str]:
        out = []
        for key in ("loss", "duplicate", "reorder"):
            v = getattr(self, key)
            if not (math.isfinite(v) and 0.0 <= v <= (0.99 if key == "loss" else 1.0)):
                top = "0.99 (a link that loses everything is not a link)" if key == "loss" else "1"
                out.append(f"{name} {key} must be a probability from 0 to {top}, got {v}")
        for key in ("latency_ms", "jitter_ms"):
            v = getattr(self, key)
            if not (math.isfinite(v) and 0.0 <= v <= 60_000.0):
                out.append(f"{name} {key} must be 0..60000 ms of vehicle time, got {v}")
        return out


@dataclass(frozen=True)
class CameraFaults:
    """Faults of the camera frame stream (times on the vehicle clock)."""

    drop: float = 0.0
    """Probability that a frame is lost, 0..1."""
    freeze_s: float = 0.0
    """Length of one camera stall (no frames at all), s of vehicle time; 0: none."""
    freeze_at_s: float = 30.0
    """Vehicle time at which the stall starts, s."""
    bad_stamp_at_s: float | None = None
    """The first frame captured at or after this vehicle time is mis-stamped; None: none."""
    bad_stamp_offset_s: float = 1000.0
    """How far that frame's stamp is off (positive: in the future), s."""

    @property
    def active(self) -> bool:
        return bool(self.drop or self.freeze_s or self.bad_stamp_at_s is not None)

    def problems(self) -> list[str]:
        out = []
        if not (math.isfinite(self.drop) and 0.0 <= self.drop <= 1.0):
            out.append(f"camera drop must be a probability from 0 to 1, got {self.drop}")
        for key in ("freeze_s", "freeze_at_s"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0.0):
                out.append(f"camera {key} must be a non-negative number of seconds, got {v}")
        if self.bad_stamp_at_s is not None and not (math.isfinite(self.bad_stamp_at_s) and self.bad_stamp_at_s >= 0):
            out.append(f"camera bad_stamp_at_s must be a non-negative number of seconds, got {self.bad_stamp_at_s}")
        if not math.isfinite(self.bad_stamp_offset_s) or self.bad_stamp_offset_s == 0:
            out.append(f"camera bad_stamp_offset_s must be a finite, non-zero number of seconds, "
                       f"got {self.bad_stamp_offset_s}")
        return out


@dataclass(frozen=True)
class Faults:
    """Everything ``sitl fly`` can put between the companion and the vehicle."""

    telemetry: LinkFaults = field(default_factory=LinkFaults)
    """Vehicle -> companion."""
    commands: LinkFaults = field(default_factory=LinkFaults)
    """Companion -> vehicle."""
    camera: CameraFaults = field(default_factory=CameraFaults)
    ground_station: bool = False
    """A simulated ground station on the companion's MAVLink port."""
    seed: int = 1

    @property
    def link_active(self) -> bool:
        return self.telemetry.active or self.commands.active

    @property
    def active(self) -> bool:
        return self.link_active or self.camera.active or self.ground_station

    def as_dict(self) -> dict:
        return asdict(self)


def check(faults: Faults, lockstep: bool) -> None:
    """Raise :class:`FaultError` naming every bad value (and link faults in lockstep)."""
    if faults.telemetry == faults.commands:
        problems = faults.telemetry.problems("link")
    else:
        problems = faults.telemetry.problems("telemetry") + faults.commands.problems("commands")
    problems += faults.camera.problems()
    if faults.link_active and lockstep:
        problems.append("link faults (loss, latency, jitter, duplication, reordering) need a free-running SITL: "
                        "in lockstep a held packet stalls the vehicle clock instead of being delayed on it "
                        "(see sitl/faults.py); use --no-lockstep --speedup N")
    if problems:
        raise FaultError("; ".join(problems))


# --------------------------------------------------------------------------- MAVLink


def attitude_time_s(datagram: bytes) -> float | None:
    """time_boot_ms of an ATTITUDE packet (MAVLink 1 or 2), in s; None for anything else."""
    if len(datagram) >= 10 and datagram[0] == 0xFD:
        msg_id, start = datagram[7] | datagram[8] << 8 | datagram[9] << 16, 10
    elif len(datagram) >= 6 and datagram[0] == 0xFE:
        msg_id, start = datagram[5], 6
    else:
        return None
    if msg_id != MAVLINK_ID_ATTITUDE:
        return None
    n = min(datagram[1], 4)  # MAVLink 2 trims trailing zero bytes of the payload
    return int.from_bytes(datagram[start:start + n].ljust(4, b"\0"), "little") * 1e-3


class VehicleClock:
    """Vehicle time as a proxy sees it: the newest stamp, run on at ``speedup`` x the
    wall clock for at most :data:`CLOCK_EXTRAPOLATION_MAX_S`; never backwards once
    stamped. Before the vehicle's clock has started (no stamp past 0: ``sitl serve
    --hold-until-camera`` keeps it at 0 until the companion's camera connects) it runs
    from 0 at its creation at ``speedup`` x the wall clock, so that the start-up's
    commands and answers still go through, delayed; the first stamp past 0 restarts it
    there."""

    def __init__(self, speedup: float, wall=time.monotonic):
        self.speedup = speedup
        self._wall = wall
        self._stamp_s = 0.0
        self._stamp_wall = wall()
        self._stamped = False
        self._last = 0.0

    @property
    def started(self) -> bool:
        """The vehicle's clock has started (a stamp past 0 came): :meth:`now` is its time."""
        return self._stamped

    def observe(self, time_s: float) -> float:
        """A vehicle stamp; returns how far the clock jumped: 0, except at the first
        stamp past 0, which sets the clock to it (the run before it was wall time, not
        the vehicle's), forwards or back. A stamp of 0 before it is a held clock's."""
        if self._stamped:
            if time_s > self._stamp_s:
                self._stamp_s, self._stamp_wall = time_s, self._wall()
            return 0.0
        if time_s <= 0.0:
            return 0.0
        jump = time_s - self.now()
        self._stamp_s, self._stamp_wall, self._stamped, self._last = time_s, self._wall(), True, time_s
        return jump

    def now(self) -> float:
        ahead = (self._wall() - self._stamp_wall) * self.speedup
        if self._stamped:
            ahead = min(ahead, CLOCK_EXTRAPOLATION_MAX_S)
        self._last = max(self._last, self._stamp_s + ahead)
        return self._last


class _Direction:
    """The fault draws and the counters of one direction."""

    def __init__(self, name: str, faults: LinkFaults, seed: int):
        self.name = name
        self.faults = faults
        self._rng = random.Random(f"{seed}:{name}")
        self._last_due = -math.inf
        self._held: tuple[bytes, int, float] | None = None
        """(datagram, copies, vehicle time it was held at)."""
        self.received = self.lost = self.duplicated = self.reordered = self.delivered = 0

    def admit(self, data: bytes, now_s: float) -> list[tuple[float, bytes]]:
        """The (due vehicle time, datagram) deliveries one arriving datagram causes."""
        f = self.faults
        u_loss, u_dup, u_reorder, u_jitter = (self._rng.random() for _ in range(4))
        self.received += 1
        if u_loss < f.loss:
            self.lost += 1
            return []
        copies = 2 if u_dup < f.duplicate else 1
        self.duplicated += copies - 1
        if self._held is None and u_reorder < f.reorder:
            self._held = (data, copies, now_s)
            self.reordered += 1
            return []
        due = max(self._last_due, now_s + (f.latency_ms + u_jitter * f.jitter_ms) * 1e-3)
        self._last_due = due
        out = [(due, data)] * copies
        if self._held is not None:
            held, held_copies, _ = self._held
            self._held = None
            out += [(due, held)] * held_copies
        return out

    def shift(self, jump_s: float) -> None:
        """The clock jumped by ``jump_s`` (:meth:`VehicleClock.observe`): what is held
        keeps the delay it has left."""
        self._last_due += jump_s
        if self._held is not None:
            data, copies, held_at = self._held
            self._held = (data, copies, held_at + jump_s)

    def expire_held(self, now_s: float) -> list[tuple[float, bytes]]:
        """A held datagram that waited too long for a successor goes out alone."""
        if self._held is None or now_s - self._held[2] < REORDER_HOLD_MAX_S:
            return []
        data, copies, held_at = self._held
        self._held = None
        due = max(self._last_due, held_at + self.faults.latency_ms * 1e-3)
        self._last_due = due
        return [(due, data)] * copies

    def counters(self) -> dict:
        return {"received": self.received, "lost": self.lost, "duplicated": self.duplicated,
                "reordered": self.reordered, "delivered": self.delivered}


class MavlinkFaultProxy:
    """UDP proxy between one MAVLink client (the companion) and the vehicle's port.

    ``port``: where the client sends. Deliveries wait on the proxy's
    :class:`VehicleClock` (``speedup``: the pace of a free-running SITL).
    """

    def __init__(self, vehicle: tuple[str, int], telemetry: LinkFaults, commands: LinkFaults, seed: int = 1,
                 speedup: float = 1.0, host: str = "127.0.0.1"):
        self.vehicle = vehicle
        self.clock = VehicleClock(speedup)
        self._client_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._client_sock.bind((host, 0))
        self._vehicle_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._vehicle_sock.bind((host, 0))
        for sock in (self._client_sock, self._vehicle_sock):
            with contextlib.suppress(OSError):  # the kernel caps it at net.core.rmem_max
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, PROXY_RCVBUF_BYTES)
        self.port = self._client_sock.getsockname()[1]
        self._client_addr: tuple[str, int] | None = None
        self.telemetry = _Direction("telemetry", telemetry, seed)
        self.commands = _Direction("commands", commands, seed)
        self._queue: list[tuple[float, int, int, bytes]] = []
        """Heap of (due vehicle time, order, 0 telemetry / 1 commands, datagram)."""
        self._order = 0
        self._ages_ms: list[float] = []
        self._stamp_s = 0.0
        self._stamp_gap_max_s = 0.0
        """The largest step between the stamps read (the ATTITUDE period, unless some were
        lost before the proxy read them)."""
        self._lock = threading.Lock()
        """Held while a datagram is admitted, so that :meth:`stats` counts it whole."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink fault proxy", daemon=True)

    def start(self) -> MavlinkFaultProxy:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self._client_sock.close()
        self._vehicle_sock.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def stats(self) -> dict:
        """Counters per direction (of whole datagrams: one admitted is counted in full,
        whatever thread asks) and the measured vehicle-time age of delivered ATTITUDE."""
        with self._lock:
            telemetry, commands = self.telemetry.counters(), self.commands.counters()
        ages = sorted(self._ages_ms)
        return {
            "telemetry": telemetry,
            "commands": commands,
            "telemetry_age_ms": {
                "samples": len(ages),
                "min": round(ages[0], 1) if ages else None,
                "p50": round(statistics.median(ages), 1) if ages else None,
                "p95": round(ages[int(0.95 * (len(ages) - 1))], 1) if ages else None,
                "max": round(ages[-1], 1) if ages else None,
            },
            "stamp_gap_max_ms": round(self._stamp_gap_max_s * 1e3, 1),
        }

    def _schedule(self, direction: int, deliveries: list[tuple[float, bytes]]) -> None:
        for due, data in deliveries:
            heapq.heappush(self._queue, (due, self._order, direction, data))
            self._order += 1

    def _shift(self, jump_s: float) -> None:
        """The clock jumped (its first stamp): every queued datagram keeps the delay it has left."""
        self._queue = [(due + jump_s, order, direction, data) for due, order, direction, data in self._queue]
        heapq.heapify(self._queue)
        self.telemetry.shift(jump_s)
        self.commands.shift(jump_s)

    def _deliver(self, direction: int, data: bytes) -> None:
        try:
            if direction == 0:
                if self._client_addr is None:
                    return
                self._client_sock.sendto(data, self._client_addr)
                self.telemetry.delivered += 1
                stamp = attitude_time_s(data)
                if stamp is not None and self.clock.started:  # before, the clock is the wall's
                    self._ages_ms.append((self.clock.now() - stamp) * 1e3)
            else:
                self._vehicle_sock.sendto(data, self.vehicle)
                self.commands.delivered += 1
        except OSError:
            pass  # as a lossy radio would: the datagram is gone

    def _run(self) -> None:
        socks = [self._client_sock, self._vehicle_sock]
        speedup = self.clock.speedup
        while not self._stop.is_set():
            now = self.clock.now()
            for d, direction in ((self.telemetry, 0), (self.commands, 1)):
                self._schedule(direction, d.expire_held(now))
            while self._queue and self._queue[0][0] <= now:
                _, _, direction, data = heapq.heappop(self._queue)
                self._deliver(direction, data)
            wait = 0.1 if not self._queue else max(0.0005, (self._queue[0][0] - now) / speedup)
            readable, _, _ = select.select(socks, [], [], min(wait, 0.1))
            for sock in readable:
                try:
                    data, addr = sock.recvfrom(UDP_MAX)
                except OSError:
                    continue
                with self._lock:
                    if sock is self._client_sock:
                        self._client_addr = addr
                        self._schedule(1, self.commands.admit(data, self.clock.now()))
                    else:
                        stamp = attitude_time_s(data)
                        if stamp is not None and self.clock.started:
                            self._stamp_gap_max_s = max(self._stamp_gap_max_s, stamp - self._stamp_s)
                        if stamp is not None and (jump := self.clock.observe(stamp)):
                            self._shift(jump)
                        if stamp is not None:
                            self._stamp_s = max(self._stamp_s, stamp)
                        self._schedule(0, self.telemetry.admit(data, self.clock.now()))


# --------------------------------------------------------------------------- camera


class FrameStreamFaultProxy:
    """TCP proxy of the frame stream: the companion connects to ``port``, the proxy to
    the SITL's camera at ``upstream``. One client at a time; it reconnects as the
    companion does."""

    def __init__(self, upstream: tuple[str, int], faults: CameraFaults, seed: int = 1, host: str = "127.0.0.1"):
        self.upstream = upstream
        self.faults = faults
        self._rng = random.Random(f"{seed}:camera")
        self._listen = socket.create_server((host, 0))
        self._listen.settimeout(0.1)
        self.port = self._listen.getsockname()[1]
        self._stop = threading.Event()
        self._bad_stamp_done = False
        self._active: tuple[socket.socket, ...] = ()
        self.frames_in = self.frames_dropped = self.frames_frozen = self.frames_restamped = 0
        self._thread = threading.Thread(target=self._accept_loop, name="camera fault proxy", daemon=True)

    def start(self) -> FrameStreamFaultProxy:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for sock in self._active:
            _shutdown(sock)
        self._thread.join(5.0)
        self._listen.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def stats(self) -> dict:
        return {"frames_in": self.frames_in, "dropped": self.frames_dropped, "frozen": self.frames_frozen,
                "restamped": self.frames_restamped}

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._listen.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                sitl = socket.create_connection(self.upstream, timeout=5.0)
            except OSError:
                client.close()
                continue
            for s in (client, sitl):
                s.settimeout(None)
            self._active = (client, sitl)
            up = threading.Thread(target=self._pipe, args=(client, sitl), name="camera proxy up", daemon=True)
            up.start()
            self._down(sitl, client)
            for s in self._active:
                _shutdown(s)
            self._active = ()
            up.join(5.0)
            client.close()
            sitl.close()

    def _pipe(self, src: socket.socket, dst: socket.socket) -> None:
        """Companion -> SITL (GRANTs), untouched; the companion leaving ends both ways."""
        try:
            while data := src.recv(1 << 16):
                dst.sendall(data)
        except OSError:
            pass
        _shutdown(dst)

    def _keep(self, header: framing.Header) -> tuple[bool, int]:
        """(forward it?, the stamp to forward) for one FRAME."""
        self.frames_in += 1
        f = self.faults
        u = self._rng.random()
        t = header.time_us * 1e-6
        if f.freeze_s > 0 and f.freeze_at_s <= t < f.freeze_at_s + f.freeze_s:
            self.frames_frozen += 1
            return False, header.time_us
        if u < f.drop:
            self.frames_dropped += 1
            return False, header.time_us
        if f.bad_stamp_at_s is not None and not self._bad_stamp_done and t >= f.bad_stamp_at_s:
            self._bad_stamp_done = True
            self.frames_restamped += 1
            return True, max(0, header.time_us + int(round(f.bad_stamp_offset_s * 1e6)))
        return True, header.time_us

    def _down(self, src: socket.socket, dst: socket.socket) -> None:
        """SITL -> companion, record by record (the stream is well formed: the SITL wrote it)."""
        def read_exactly(n: int) -> bytes | None:
            buf = bytearray()
            while len(buf) < n:
                chunk = src.recv(min(n - len(buf), 1 << 20))
                if not chunk:
                    return None
                buf += chunk
            return bytes(buf)

        try:
            while not self._stop.is_set():
                raw = read_exactly(framing.HEADER.size)
                if raw is None:
                    return
                header = framing.unpack_header(raw)
                payload = read_exactly(header.length) if header.length else b""
                if payload is None:
                    return
                if header.kind is framing.Kind.FRAME:
                    keep, stamp_us = self._keep(header)
                    if not keep:
                        continue
                    raw = framing.pack_header(header.kind, header.seq, stamp_us, header.length)
                dst.sendall(raw)
                if payload:
                    dst.sendall(payload)
        except (OSError, framing.FramingError):
            return


def _shutdown(sock: socket.socket) -> None:
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass


# --------------------------------------------------------------------------- ground station


class GroundStation:
    """A pymavlink ground station on the vehicle's MAVLink port (see the module docstring)."""

    def __init__(self, vehicle: tuple[str, int], stream_rate_hz: int = GCS_STREAM_RATE_HZ):
        import os

        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        self._mav = mavutil.mavlink
        self.conn = mavutil.mavlink_connection(f"udpout:{vehicle[0]}:{vehicle[1]}", source_system=255,
                                               source_component=self._mav.MAV_COMP_ID_MISSIONPLANNER)
        self.stream_rate_hz = stream_rate_hz
        self.vehicle_time_s: float | None = None
        self.heartbeats_sent = self.requests_sent = self.messages_in = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ground station", daemon=True)

    def start(self) -> GroundStation:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.conn.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def stats(self) -> dict:
        return {"heartbeats_sent": self.heartbeats_sent, "stream_requests_sent": self.requests_sent,
                "stream_rate_hz": self.stream_rate_hz, "messages_in": self.messages_in}

    def _heartbeat(self) -> None:
        m = self._mav
        self.conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
        self.heartbeats_sent += 1

    def _request_streams(self) -> None:
        self.conn.mav.request_data_stream_send(1, 0, self._mav.MAV_DATA_STREAM_ALL, self.stream_rate_hz, 1)
        self.requests_sent += 1

    def _run(self) -> None:
        self._heartbeat()  # udpout: the vehicle answers a client once it has heard it
        self._request_streams()
        next_heartbeat_s = next_request_s = None
        while not self._stop.is_set():
            readable, _, _ = select.select([self.conn.fd], [], [], 0.05)
            if readable:
                while (msg := self.conn.recv_msg()) is not None:
                    self.messages_in += 1
                    t_ms = getattr(msg, "time_boot_ms", None)
                    if t_ms is not None and msg.get_srcSystem() == 1:
                        self.vehicle_time_s = max(self.vehicle_time_s or 0.0, t_ms * 1e-3)
            t = self.vehicle_time_s
            if t is None:
                continue
            if next_heartbeat_s is None or next_request_s is None:
                next_heartbeat_s, next_request_s = t + GCS_HEARTBEAT_PERIOD_S, t + GCS_STREAM_REQUEST_PERIOD_S
            if t >= next_heartbeat_s:
                self._heartbeat()
                next_heartbeat_s = t + GCS_HEARTBEAT_PERIOD_S
            if t >= next_request_s:
                self._request_streams()
                next_request_s = t + GCS_STREAM_REQUEST_PERIOD_S
