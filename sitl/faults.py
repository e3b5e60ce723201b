"""Faults between the companion and the vehicle, for ``sitl fly`` and the tests.

Three pieces, each a thread of the ``sitl fly`` process (or of a test) on 127.0.0.1:

* :class:`MavlinkFaultProxy`, a UDP proxy for MAVLink. The companion sends to the
  proxy's port (``--connect udpout:127.0.0.1:PORT``); the proxy is one client of the
  vehicle's ``udpin`` port. Per direction (``telemetry`` = vehicle -> companion,
  ``commands`` = companion -> vehicle) a :class:`LinkFaults` says: loss probability,
  one-way latency, jitter, duplication and reordering. Every datagram (one MAVLink
  packet) draws four numbers from its stream's ``random.Random``, seeded from the seed,
  the direction and the stream. HEARTBEAT and TIMESYNC, which both processes send on
  their wall clocks too (:data:`UNPACED_IDS`), have a stream each and take exactly the
  latency (lost or duplicated, never jittered or reordered: a stale HEARTBEAT does not
  overtake the COMMAND_ACK of a mode change); everything else shares the direction's
  stream. So a run is determined by the seed and the order of that stream's datagrams,
  which, in lockstep, the wall clock changes only through what is sent on a wall clock
  and is not a HEARTBEAT or TIMESYNC: the companion's start-up requests and
  retransmissions read after the clock's start, its rate check's requests on a lossy
  link (on a quiet machine two lockstep runs with jitter, duplication and reordering
  were the same to the last digit; at a load of 20 on 2 cores some were not).

  - loss: the datagram is dropped with probability ``loss``;
  - latency and jitter: it is delivered ``latency_ms + U(0, jitter_ms)`` later, never
    before the one admitted before it (a radio or a serial line delays, it does not
    reorder: jitter alone keeps the order);
  - duplicate: it is delivered twice, back to back, with probability ``duplicate``;
  - reorder: with probability ``reorder`` it is held and delivered just after the next
    datagram of its direction (at most one is held at a time; a held datagram with no
    successor within :data:`REORDER_HOLD_MAX_S` of vehicle time goes out alone).

  **Delays are in vehicle time.** The proxy keeps a :class:`VehicleClock`: the newest
  ``time_boot_ms`` of the time-stamped messages passing from the vehicle (ATTITUDE,
  LOCAL_POSITION_NED, ...: :data:`STAMPED_IDS`); a datagram is admitted at that time
  (or at its own stamp, which is the same) and is due the latency later. The
  vehicle-time age of every stamped message at delivery and the delay of every command
  are measured (``telemetry_age_ms``, ``command_delay_ms`` in
  :meth:`MavlinkFaultProxy.stats`), so a run shows the latency it really had. Until
  the vehicle's clock starts (``sitl fly`` holds the SITL's clock at 0 until the
  companion's camera connects) the proxy's clock
  runs on the wall clock from the proxy's start, so the start-up's commands and answers
  go through, delayed; the clock's start restarts it there, and what is queued keeps
  the delay it has left.

  **In lockstep** (``lockstep=True``, the default of ``sitl fly``) the frame stream goes
  through a :class:`FrameStreamFaultProxy` whose :class:`LockstepRelay` stands between
  the SITL's pauses and the companion, so that 200 ms of latency is 200 ms of vehicle
  time on any machine under any load:

  - the proxy's clock does not run past the stamps (a paused vehicle's time stands);
    at each SYNC(t) the relay waits for the pause's marker (the ATTITUDE stamped t the
    SITL sends before it), sets the clock to t and delivers everything due by t. A
    pause the companion is to see (at its GRANT's time, or at a frame) is then
    forwarded with the stamp of the newest ATTITUDE delivered (companion.link.framing:
    the SYNC's payload), which the companion waits for instead of t: at its pause t it
    has exactly the telemetry a 200 ms link would have brought by t (its newest
    ATTITUDE at least 200 ms old: ``pause_attitude_age_ms``), and nothing newer.
  - a GRANT is rewritten: the SITL waits (sitl.clock: up to ``TARGET_WAIT_S``, 1 s of wall
    time) for the SET_ATTITUDE_TARGETs a GRANT announces, and a delayed one is not in
    flight yet; so the GRANT announces the number the proxy has delivered, and runs the
    SITL only up to the next command's due time, where the relay stops it (a pause it
    answers itself) and delivers the command: a command reaches the vehicle at its
    vehicle time, never stalls a pause, and a lost one is not waited for. (Not for the
    HEARTBEATs and TIMESYNCs the companion sends on its wall clock: they go out at the
    first pause at or after their time, so that where the vehicle pauses, and so what it
    sends, is the same in every run.)
  - a companion that waits for an answer while it holds a pause (a COMMAND_LONG such
    as the mode change: companion.link waits for its COMMAND_ACK, retransmitting on its
    wall clock) would hold the vehicle clock its answer needs. As on a real link, the
    vehicle flies on meanwhile: the relay runs the SITL a step at a time until the
    COMMAND_ACK has been delivered (or, lost, until the link's longest round trip
    plus :data:`DRIVE_MARGIN_S` is over), then holds it at that time for the
    companion's GRANT; the companion's next pause is the vehicle's time then. (This
    stays deterministic while the round trip runs faster than the companion's wall
    timeout per attempt, 0.5 s: vehicle time in lockstep passes several times faster.)

  **Free running** (``sitl fly --no-lockstep``, the wall-clock link of a real radio) the
  clock is advanced at the run's speed-up between two stamps (by at most
  :data:`CLOCK_EXTRAPOLATION_MAX_S`): at N x real time a 200 ms latency is a 200/N ms
  wall delay, and it stays 200 ms of vehicle time when the SITL falls behind N x or
  is stopped; the clock's resolution is the stamp period, and a process starved of
  CPU shows in the run (scripts/faults: "starved").

* :class:`FrameStreamFaultProxy`, a TCP proxy for the camera frame stream
  (companion.link.framing). FRAME records are dropped with probability ``drop``,
  not forwarded at all while their capture time is in a freeze (the camera stalls:
  ``freeze_s`` seconds of vehicle time from ``freeze_at_s``), and the first frame
  captured at or after ``bad_stamp_at_s`` can be stamped ``bad_stamp_offset_s`` off
  (the issue: one frame stamped 1000 s in the future switched the companion's
  staleness check off). SYNC and GRANT records pass untouched (without link faults),
  so camera faults work in lockstep too (the SITL still pauses; the companion answers
  with no frame); given the link proxy (``link``) it is the lockstep relay's path.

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
import queue
import random
import select
import socket
import statistics
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

from companion.link import framing
from sitl.clock import LOCKSTEP_TIMEOUT_S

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
MAVLINK_ID_HEARTBEAT = 0
MAVLINK_ID_ATTITUDE = 30
MAVLINK_ID_TIMESYNC = 111
MAVLINK_ID_COMMAND_INT = 75
MAVLINK_ID_COMMAND_LONG = 76
MAVLINK_ID_COMMAND_ACK = 77
MAVLINK_ID_SET_ATTITUDE_TARGET = 82
TIME_EPS_S = 1e-9
"""Vehicle times this close are the same time (as sitl.clock's lockstep compares them)."""
GCS_HEARTBEAT_PERIOD_S = 1.0
GCS_STREAM_RATE_HZ = 4
"""MAVProxy's default ``streamrate``."""
GCS_STREAM_REQUEST_PERIOD_S = 15.0
"""MAVProxy re-sends REQUEST_DATA_STREAM every 15 s (``msg_period``), changed or not."""
UDP_MAX = 65535
RELAY_WAIT_S = LOCKSTEP_TIMEOUT_S
"""Lockstep: how long (wall) the relay waits for the ATTITUDE that marks a pause, or for
the SET_ATTITUDE_TARGETs a GRANT announces, to be read by the proxy's own thread (sent
already, on loopback): a hang bound, not a pace (at 2 s for the marker and 1 s for the
targets, the proxy's threads starved at a load of 20 on 2 cores ran past them 4 times
in one 72 s flight)."""
DRIVE_MARGIN_S = 0.1
"""Lockstep: a command's answer is waited for (the vehicle flies on) for the longest
round trip of the link plus this much vehicle time (the vehicle answers at its next
step, the answer is delivered at the SITL's next pause); then it is taken as lost."""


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


def check(faults: Faults) -> None:
    """Raise :class:`FaultError` naming every bad value."""
    if faults.telemetry == faults.commands:
        problems = faults.telemetry.problems("link")
    else:
        problems = faults.telemetry.problems("telemetry") + faults.commands.problems("commands")
    problems += faults.camera.problems()
    if problems:
        raise FaultError("; ".join(problems))


# --------------------------------------------------------------------------- MAVLink


def mavlink_id(datagram: bytes) -> int | None:
    """The message id of a MAVLink 1 or 2 packet; None for anything else."""
    if len(datagram) >= 10 and datagram[0] == 0xFD:
        return datagram[7] | datagram[8] << 8 | datagram[9] << 16
    if len(datagram) >= 6 and datagram[0] == 0xFE:
        return datagram[5]
    return None


def _payload_u(datagram: bytes, offset: int, size: int) -> int:
    """An unsigned little-endian payload field (MAVLink 2 trims trailing zero bytes)."""
    start = 10 if datagram[0] == 0xFD else 6
    n = max(0, min(datagram[1] - offset, size))
    return int.from_bytes(datagram[start + offset:start + offset + n].ljust(size, b"\0"), "little")


def _time_boot_first_ids() -> frozenset[int]:
    """The messages whose first field on the wire is time_boot_ms (ATTITUDE,
    LOCAL_POSITION_NED, GLOBAL_POSITION_INT, RC_CHANNELS, ...), from pymavlink's dialect."""
    from sitl.mav.link import MAV

    return frozenset(mid for mid, cls in MAV.mavlink_map.items()
                     if cls.ordered_fieldnames and cls.ordered_fieldnames[0] == "time_boot_ms")


STAMPED_IDS = _time_boot_first_ids()


def stamp_s(datagram: bytes) -> float | None:
    """time_boot_ms of a time-stamped packet (:data:`STAMPED_IDS`), in s; None for anything else."""
    if mavlink_id(datagram) not in STAMPED_IDS:
        return None
    return _payload_u(datagram, 0, 4) * 1e-3


def attitude_time_s(datagram: bytes) -> float | None:
    """time_boot_ms of an ATTITUDE packet (MAVLink 1 or 2), in s; None for anything else."""
    return stamp_s(datagram) if mavlink_id(datagram) == MAVLINK_ID_ATTITUDE else None


COMMAND_IDS = frozenset((MAVLINK_ID_COMMAND_LONG, MAVLINK_ID_COMMAND_INT, MAVLINK_ID_COMMAND_ACK))
UNPACED_IDS = frozenset((MAVLINK_ID_HEARTBEAT, MAVLINK_ID_TIMESYNC))
"""What the companion sends on its wall clock (companion.app's clock task)."""


def command_of(datagram: bytes) -> int | None:
    """The MAV_CMD of a COMMAND_LONG, COMMAND_INT or COMMAND_ACK; None for anything else."""
    msg_id = mavlink_id(datagram)
    if msg_id in COMMAND_IDS and msg_id != MAVLINK_ID_COMMAND_ACK:
        return _payload_u(datagram, 28, 2)  # after seven 4-byte fields (wire order: size first)
    if msg_id == MAVLINK_ID_COMMAND_ACK:
        return _payload_u(datagram, 0, 2)
    return None


class VehicleClock:
    """Vehicle time as a proxy sees it: the newest stamp, run on at ``speedup`` x the
    wall clock for at most ``extrapolation_max_s`` (0 in lockstep: a paused vehicle's
    time stands); never backwards once started. Before the vehicle's clock has started
    (no stamp past 0: ``sitl serve --hold-until-camera`` or ``--lockstep`` keep it at 0
    until the companion's camera connects) it runs from 0 at its creation at
    ``speedup`` x the wall clock, so that the start-up's commands and answers still go
    through, delayed; the first stamp past 0 (or :meth:`start`: the first lockstep
    pause) restarts it there."""

    def __init__(self, speedup: float, wall=time.monotonic, extrapolation_max_s: float = CLOCK_EXTRAPOLATION_MAX_S):
        self.speedup = speedup
        self.extrapolation_max_s = extrapolation_max_s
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
        return self.start(time_s)

    def start(self, time_s: float) -> float:
        """The vehicle's clock is at ``time_s`` (a lockstep pause: started, even at 0);
        returns how far the clock jumped (0 once started)."""
        if self._stamped:
            return self.observe(time_s)
        jump = time_s - self.now()
        self._stamp_s, self._stamp_wall, self._stamped, self._last = time_s, self._wall(), True, time_s
        return jump

    def now(self) -> float:
        ahead = (self._wall() - self._stamp_wall) * self.speedup
        if self._stamped:
            ahead = min(ahead, self.extrapolation_max_s)
        self._last = max(self._last, self._stamp_s + ahead)
        return self._last


class _Stream:
    """The draws and the order of one message id in one direction."""

    def __init__(self, seed: str):
        self.rng = random.Random(seed)
        self.last_due = -math.inf
        self.held: tuple[bytes, int, float] | None = None
        """(datagram, copies, vehicle time it was held at)."""


class _Direction:
    """The fault draws and the counters of one direction.

    The HEARTBEATs and TIMESYNCs (sent on the two processes' wall clocks too:
    :data:`UNPACED_IDS`) have a :class:`_Stream` (random draws) of their own each and
    take exactly the latency (lost or duplicated, never jittered or reordered); the
    rest share one (draws, the order jitter keeps, the one datagram held for
    reordering), so that the fate of the k-th ATTITUDE or SET_ATTITUDE_TARGET does not
    depend on how many of the others came between."""

    def __init__(self, name: str, faults: LinkFaults, seed: int):
        self.name = name
        self.faults = faults
        self._seed = f"{seed}:{name}"
        self._streams: dict[int | None, _Stream] = {}
        self._holding = 0
        """How many streams hold a datagram."""
        self.received = self.lost = self.duplicated = self.reordered = self.delivered = 0

    def _stream(self, data: bytes) -> tuple[_Stream, bool]:
        """(its stream, whether it is sent on a wall clock: :data:`UNPACED_IDS`)."""
        msg_id = mavlink_id(data)
        key = msg_id if msg_id in UNPACED_IDS else None
        stream = self._streams.get(key)
        if stream is None:
            stream = self._streams[key] = _Stream(f"{self._seed}:{key}")
        return stream, key is not None

    def admit(self, data: bytes, now_s: float) -> list[tuple[float, bytes, float]]:
        """The (due vehicle time, datagram, vehicle time it came) deliveries one arriving
        datagram causes."""
        f = self.faults
        st, unpaced = self._stream(data)
        u_loss, u_dup, u_reorder, u_jitter = (st.rng.random() for _ in range(4))
        if unpaced:  # exactly the latency: neither jitter nor reordering moves it past the others
            u_reorder, u_jitter = 1.0, 0.0
        self.received += 1
        if u_loss < f.loss:
            self.lost += 1
            return []
        copies = 2 if u_dup < f.duplicate else 1
        self.duplicated += copies - 1
        if st.held is None and u_reorder < f.reorder:
            st.held = (data, copies, now_s)
            self._holding += 1
            self.reordered += 1
            return []
        due = max(st.last_due, now_s + (f.latency_ms + u_jitter * f.jitter_ms) * 1e-3)
        st.last_due = due
        out = [(due, data, now_s)] * copies
        if st.held is not None:
            held, held_copies, held_at = st.held
            st.held = None
            self._holding -= 1
            out += [(due, held, held_at)] * held_copies
        return out

    def restart(self, jump_s: float) -> list[tuple[float, bytes, float]]:
        """The vehicle's clock started, the proxy's jumping by ``jump_s``
        (:meth:`VehicleClock.start`): a held datagram goes out with the delay it has left
        (the deliveries returned), and the draws and the order start anew, so that what
        came before (the start-up's requests, retransmitted on the companion's wall
        clock) does not change the run."""
        out: list[tuple[float, bytes, float]] = []
        for st in self._streams.values():
            if st.held is not None:
                data, copies, held_at = st.held
                out += [(held_at + jump_s + self.faults.latency_ms * 1e-3, data, math.nan)] * copies
        self._streams.clear()
        self._holding = 0
        self._seed += ":started"
        return out

    def expire_held(self, now_s: float) -> list[tuple[float, bytes, float]]:
        """A held datagram that waited too long for a successor goes out alone."""
        out: list[tuple[float, bytes, float]] = []
        if not self._holding:
            return out
        for st in self._streams.values():
            if st.held is None or now_s - st.held[2] < REORDER_HOLD_MAX_S - TIME_EPS_S:
                continue
            data, copies, held_at = st.held
            st.held = None
            self._holding -= 1
            due = max(st.last_due, held_at + self.faults.latency_ms * 1e-3)
            st.last_due = due
            out += [(due, data, held_at)] * copies
        return out

    def next_expiry_s(self, paced_only: bool = False) -> float:
        """When the first held datagram goes out alone (inf: none is held); ``paced_only``:
        of the messages not sent on a wall clock (:data:`UNPACED_IDS`)."""
        if not self._holding:
            return math.inf
        return min((st.held[2] + REORDER_HOLD_MAX_S for key, st in self._streams.items()
                    if st.held is not None and not (paced_only and key in UNPACED_IDS)), default=math.inf)

    def round_trip_part_s(self) -> float:
        """The longest one datagram can take this way, vehicle s (a reordered one waits
        at most :data:`REORDER_HOLD_MAX_S` more)."""
        f = self.faults
        return (f.latency_ms + f.jitter_ms) * 1e-3 + (REORDER_HOLD_MAX_S if f.reorder else 0.0)

    def counters(self) -> dict:
        return {"received": self.received, "lost": self.lost, "duplicated": self.duplicated,
                "reordered": self.reordered, "delivered": self.delivered}


class _Queue:
    """The datagrams on their way: per direction (0 telemetry, 1 commands) a heap of (due
    vehicle time, order, datagram, vehicle time it came: NaN before the clock started),
    and the due times of the commands not in :data:`UNPACED_IDS` (where a lockstep SITL
    is stopped)."""

    def __init__(self) -> None:
        self._heaps: tuple[list[tuple[float, int, bytes, float]], ...] = ([], [])
        self._paced: list[float] = []
        self._order = 0

    def push(self, direction: int, due_s: float, data: bytes, came_s: float) -> None:
        heapq.heappush(self._heaps[direction], (due_s, self._order, data, came_s))
        self._order += 1
        if direction == 1 and mavlink_id(data) not in UNPACED_IDS:
            heapq.heappush(self._paced, due_s)

    def shift(self, jump_s: float) -> None:
        """The clock jumped: every datagram keeps the delay it has left."""
        for q in self._heaps:
            q[:] = [(due + jump_s, order, data, came_s + jump_s) for due, order, data, came_s in q]
            heapq.heapify(q)
        self._paced[:] = [due + jump_s for due in self._paced]
        heapq.heapify(self._paced)

    def pop_due(self, now_s: float) -> tuple[int, bytes, float] | None:
        """The next (direction, datagram, came) due by ``now_s``, in due order across the
        two directions; None when none is."""
        telemetry, commands = self._heaps
        t_due = telemetry[0][0] if telemetry else math.inf
        c_due = commands[0][0] if commands else math.inf
        if min(t_due, c_due) > now_s + TIME_EPS_S:
            return None
        direction = 0 if t_due <= c_due else 1
        _, _, data, came_s = heapq.heappop(self._heaps[direction])
        return direction, data, came_s

    def next_due_s(self) -> float:
        return min((q[0][0] for q in self._heaps if q), default=math.inf)

    def next_paced_command_s(self, now_s: float) -> float:
        paced = self._paced
        while paced and paced[0] <= now_s + TIME_EPS_S:
            heapq.heappop(paced)  # delivered
        return paced[0] if paced else math.inf


def _quantiles(values: list[float]) -> dict:
    v = sorted(values)
    return {
        "samples": len(v),
        "min": round(v[0], 1) if v else None,
        "p50": round(statistics.median(v), 1) if v else None,
        "p95": round(v[int(0.95 * (len(v) - 1))], 1) if v else None,
        "max": round(v[-1], 1) if v else None,
    }


class MavlinkFaultProxy:
    """UDP proxy between one MAVLink client (the companion) and the vehicle's port.

    ``port``: where the client sends. Deliveries wait on the proxy's
    :class:`VehicleClock` (``speedup``: the pace of a free-running SITL). ``lockstep``:
    the SITL runs in lockstep through a :class:`FrameStreamFaultProxy` given this proxy
    as its ``link``: the clock does not run on past the stamps, and the frame stream's
    pauses drive it (module docstring).

    Its size (about 220 lines): one thread's two sockets, the clock and the lockstep
    hooks the frame-stream proxy calls, all under one lock; the queue of datagrams on
    their way is :class:`_Queue`.
    """

    def __init__(self, vehicle: tuple[str, int], telemetry: LinkFaults, commands: LinkFaults, seed: int = 1,
                 speedup: float = 1.0, host: str = "127.0.0.1", lockstep: bool = False):
        self.vehicle = vehicle
        self.lockstep = lockstep
        self.clock = VehicleClock(speedup, extrapolation_max_s=0.0 if lockstep else CLOCK_EXTRAPOLATION_MAX_S)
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
        self._queue = _Queue()
        self._ages_ms: list[float] = []
        self._command_delays_ms: list[float] = []
        self._target_ages_ms: list[float] = []
        self._stamp_gap_max_s = 0.0
        """The largest step between the ATTITUDE stamps read (the ATTITUDE period, unless
        some were lost before the proxy read them)."""
        self._attitude_s = 0.0
        """The newest ATTITUDE stamp read from the vehicle (a lockstep pause's marker)."""
        self.targets_in = 0
        """SET_ATTITUDE_TARGETs read from the client (what its GRANTs count)."""
        self.targets_out = 0
        """SET_ATTITUDE_TARGETs delivered to the vehicle (what the vehicle's lockstep waits for)."""
        self.newest_attitude_delivered_s: float | None = None
        """Stamp of the newest ATTITUDE delivered to the client (its lockstep marker)."""
        self.client_time_s: float | None = None
        """Lockstep: the vehicle time of the client's pause (set by the relay): what it
        sends is sent then, however late this thread reads it (the vehicle may have
        stepped on after the GRANT, which waits only for the targets it announces)."""
        self.on_request: Callable[[int, float], None] | None = None
        """Called (MAV_CMD, vehicle time) for each command read from the client (the lockstep relay)."""
        self.on_answer: Callable[[int], None] | None = None
        """Called (MAV_CMD) for each COMMAND_ACK delivered to the client."""
        self.cond = threading.Condition()
        """Held while the queue, the clock and the counters change (by any thread), so that
        :meth:`stats` counts a datagram whole; notified on every datagram read."""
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
        whatever thread asks) and what the link did, in vehicle time: the age at
        delivery of the time-stamped telemetry (ATTITUDE, LOCAL_POSITION_NED, ...: now
        minus its time_boot_ms), the delay of every command (delivered minus received),
        and the age at delivery of the state each SET_ATTITUDE_TARGET was computed from
        (its time_boot_ms, companion.flight: both latencies, the loop's delay)."""
        with self.cond:
            telemetry, commands = self.telemetry.counters(), self.commands.counters()
            ages, delays, targets = list(self._ages_ms), list(self._command_delays_ms), list(self._target_ages_ms)
        return {
            "telemetry": telemetry,
            "commands": commands,
            "telemetry_age_ms": _quantiles(ages),
            "command_delay_ms": _quantiles(delays),
            "target_state_age_ms": _quantiles(targets),
            "stamp_gap_max_ms": round(self._stamp_gap_max_s * 1e3, 1),
        }

    # -- under self.cond -------------------------------------------------------------

    def _schedule(self, direction: int, deliveries: list[tuple[float, bytes, float]]) -> None:
        for due, data, came_s in deliveries:
            self._queue.push(direction, due, data, came_s if self.clock.started else math.nan)

    def _start(self, jump_s: float) -> None:
        """The vehicle's clock started, the proxy's jumping by ``jump_s``: every queued
        datagram keeps the delay it has left; the directions start anew (:meth:`_Direction.restart`)."""
        self._queue.shift(jump_s)
        for direction, d in enumerate((self.telemetry, self.commands)):
            self._schedule(direction, d.restart(jump_s))

    def _deliver(self, direction: int, data: bytes, came_s: float) -> None:
        try:
            if direction == 0:
                if self._client_addr is None:
                    return
                self._client_sock.sendto(data, self._client_addr)
                self.telemetry.delivered += 1
                stamp = stamp_s(data)
                if stamp is not None and math.isfinite(came_s):
                    # (one that came before the clock started is stamped by a held clock, not when it was sent)
                    self._ages_ms.append((self.clock.now() - stamp) * 1e3)
                if stamp is not None and self.clock.started and mavlink_id(data) == MAVLINK_ID_ATTITUDE:
                    self.newest_attitude_delivered_s = max(self.newest_attitude_delivered_s or 0.0, stamp)
                if self.on_answer is not None and (cmd := command_of(data)) is not None:
                    self.on_answer(cmd)
            else:
                self._vehicle_sock.sendto(data, self.vehicle)
                self.commands.delivered += 1
                if math.isfinite(came_s):
                    self._command_delays_ms.append((self.clock.now() - came_s) * 1e3)
                if mavlink_id(data) == MAVLINK_ID_SET_ATTITUDE_TARGET:
                    self.targets_out += 1
                    if (stamp := stamp_s(data)) is not None and math.isfinite(came_s):
                        self._target_ages_ms.append((self.clock.now() - stamp) * 1e3)
        except OSError:
            pass  # as a lossy radio would: the datagram is gone

    def deliver_due(self) -> None:
        """Deliver everything due on the clock now (and held datagrams that waited too long)."""
        now = self.clock.now()
        for d, direction in ((self.telemetry, 0), (self.commands, 1)):
            self._schedule(direction, d.expire_held(now))
        while (item := self._queue.pop_due(now)) is not None:
            self._deliver(*item)

    def next_due_s(self) -> float:
        """The vehicle time of the next delivery; inf: none."""
        return min(self._queue.next_due_s(), self.commands.next_expiry_s(), self.telemetry.next_expiry_s())

    def next_paced_command_s(self) -> float:
        """When the next command not sent on a wall clock (not :data:`UNPACED_IDS`) is due
        at the vehicle; inf: none. (A lockstep SITL stops there; a HEARTBEAT or TIMESYNC
        goes out at the pause at or after its time, so that where the vehicle pauses, and
        so what it sends, does not depend on the companion's wall clock.)"""
        return min(self._queue.next_paced_command_s(self.clock.now()), self.commands.next_expiry_s(paced_only=True))

    def round_trip_s(self) -> float:
        """The longest a command and its answer can take, vehicle s."""
        return self.commands.round_trip_part_s() + self.telemetry.round_trip_part_s()

    def at_pause(self, t: float, timeout_s: float) -> bool:
        """The vehicle is paused at ``t`` (a lockstep SYNC): wait (up to ``timeout_s`` of
        wall time, releasing the lock) until its marker, an ATTITUDE stamped ``t``, has
        been read, so that everything it sent before has; then the clock is at ``t`` and
        everything due by then is delivered. False: the marker never came."""
        came = self.cond.wait_for(lambda: self._attitude_s >= t - TIME_EPS_S or self._stop.is_set(), timeout_s)
        started = self.clock.started
        jump = self.clock.start(t)
        if not started:
            self._start(jump)
        self.deliver_due()
        return came

    def await_targets(self, count: int, timeout_s: float) -> bool:
        """Wait (up to ``timeout_s`` of wall time) until ``count`` SET_ATTITUDE_TARGETs came
        from the client (a GRANT announces them), then deliver what is due now."""
        came = self.cond.wait_for(lambda: self.targets_in >= count or self._stop.is_set(), timeout_s)
        self.deliver_due()
        return came

    # -- the thread --------------------------------------------------------------------

    def _read(self, sock: socket.socket) -> None:
        try:
            data, addr = sock.recvfrom(UDP_MAX)
        except OSError:
            return
        if sock is self._client_sock:
            self._client_addr = addr
            now = self.clock.now() if self.client_time_s is None else self.client_time_s
            self._schedule(1, self.commands.admit(data, now))
            msg_id = mavlink_id(data)
            if msg_id == MAVLINK_ID_SET_ATTITUDE_TARGET:
                self.targets_in += 1
            elif self.on_request is not None and (cmd := command_of(data)) is not None:
                self.on_request(cmd, now)
        else:
            stamp = stamp_s(data)
            if stamp is not None:
                if mavlink_id(data) == MAVLINK_ID_ATTITUDE:
                    if self.clock.started:
                        self._stamp_gap_max_s = max(self._stamp_gap_max_s, stamp - self._attitude_s)
                    self._attitude_s = max(self._attitude_s, stamp)
                started = self.clock.started
                jump = self.clock.observe(stamp)
                if not started and self.clock.started:
                    self._start(jump)
            self._schedule(0, self.telemetry.admit(data, self.clock.now()))
        self.cond.notify_all()

    def _run(self) -> None:
        socks = [self._client_sock, self._vehicle_sock]
        speedup = self.clock.speedup
        while not self._stop.is_set():
            with self.cond:
                self.deliver_due()
                now = self.clock.now()
                first = self.next_due_s()
            if not math.isfinite(first) or (self.lockstep and self.clock.started):
                wait = 0.1  # in lockstep the clock moves with what is read (or with a pause)
            else:
                wait = max(0.0005, (first - now) / speedup)
            readable, _, _ = select.select(socks, [], [], min(wait, 0.1))
            with self.cond:
                for sock in readable:
                    self._read(sock)
        with self.cond:
            self.cond.notify_all()


# --------------------------------------------------------------------------- lockstep


class LockstepRelay:
    """The link proxy's part in lockstep (module docstring, "In lockstep"): it sits
    between the SITL's SYNC / GRANT and the companion's, on the frame stream, and decides
    for every pause of the SITL whether the companion is asked (its SYNC, telling it
    which telemetry it has: the newest ATTITUDE delivered) or the relay answers itself
    (the SITL stops where a delayed command is due, or runs on while the companion waits
    for an answer). All of it under the link proxy's lock."""

    def __init__(self, link: MavlinkFaultProxy):
        self._link = link
        self._cond = link.cond
        link.on_request = self._on_request
        link.on_answer = self._on_answer
        self._send_sitl: Callable[[bytes], None] | None = None
        self._send_client: Callable[[bytes], None] | None = None
        self._ages_ms: list[float] = []
        self.forwarded = self.answered = self.drives = self.marker_timeouts = self.target_timeouts = 0
        self._reset()

    def _reset(self) -> None:
        self._sitl: tuple[float, bool, bool] | None = None
        """The SITL's pause waiting for a GRANT: (time, a frame was sent at it, its SYNC went to the companion)."""
        self._frame = False
        """A FRAME came since the last SYNC."""
        self._companion_pause_s: float | None = None
        """The pause the companion was asked about and has not answered."""
        self._companion_until_s = 0.0
        """The companion's last GRANT: when it needs to act next."""
        self._awaiting: dict[int, float] = {}
        """Commands the companion sent while it holds a pause, with the vehicle time by
        which their answer is back (or lost)."""

    def connect(self, send_sitl: Callable[[bytes], None] | None, send_client: Callable[[bytes], None] | None) -> None:
        """A new companion connection (or none): the protocol starts over."""
        with self._cond:
            self._reset()
            self._link.client_time_s = None
            self._send_sitl, self._send_client = send_sitl, send_client

    def stats(self) -> dict:
        with self._cond:
            return {"pauses_forwarded": self.forwarded, "pauses_answered_by_proxy": self.answered,
                    "drives": self.drives, "marker_timeouts": self.marker_timeouts,
                    "target_timeouts": self.target_timeouts,
                    "pause_attitude_age_ms": _quantiles(self._ages_ms)}

    def frame(self) -> None:
        with self._cond:
            self._frame = True

    def on_sync(self, time_us: int) -> None:
        """The SITL paused (its SYNC)."""
        t = time_us * 1e-6
        with self._cond:
            if not self._link.at_pause(t, RELAY_WAIT_S):
                self.marker_timeouts += 1
            self._sitl, self._frame = (t, self._frame, False), False
            self._decide()

    def on_grant(self, until_us: int, targets_sent: int) -> None:
        """The companion answered its pause (its GRANT)."""
        with self._cond:
            if not self._link.await_targets(targets_sent, RELAY_WAIT_S):
                self.target_timeouts += 1
            self._companion_pause_s, self._companion_until_s = None, until_us * 1e-6
            self._awaiting.clear()
            if self._sitl is not None:
                self._decide()

    def _on_request(self, command: int, now_s: float) -> None:
        """A command from the companion: while it holds a pause, it waits for the answer
        (companion.link: COMMAND_LONG with retransmission), as the vehicle flies on."""
        if self._companion_pause_s is None:
            return
        self._awaiting[command] = now_s + self._link.round_trip_s() + DRIVE_MARGIN_S
        self.drives += 1
        if self._sitl is not None:
            self._decide()

    def _on_answer(self, command: int) -> None:
        self._awaiting.pop(command, None)

    def _decide(self) -> None:
        assert self._sitl is not None, "_decide() with the SITL running"
        t, frame, forwarded = self._sitl
        if self._companion_pause_s is None:
            if not forwarded and (frame or t >= self._companion_until_s - TIME_EPS_S):
                self._forward(t, frame)
            else:  # the companion acts later: on until then, stopping where a command is due
                self._grant(t, min(self._companion_until_s, self._link.next_paced_command_s()))
            return
        for command, by_s in list(self._awaiting.items()):
            if by_s <= t + TIME_EPS_S:
                del self._awaiting[command]  # lost, one way or the other: the companion retries on its clock
        if self._awaiting:  # the companion waits for an answer: the vehicle flies on, a step at a time
            self._link.client_time_s = None  # what it sends meanwhile (a retransmission) is sent at the vehicle's time
            self._grant(t, t)  # (every step a pause: where it pauses does not depend on what is queued when)
        # else the companion is busy with its pause: the SITL waits for it

    def _forward(self, t: float, frame: bool) -> None:
        marker = self._link.newest_attitude_delivered_s
        marker_us = 0 if marker is None else int(round(marker * 1e6))
        if marker is not None:
            self._ages_ms.append((t - marker) * 1e3)
        self._sitl = (t, frame, True)
        self._companion_pause_s = self._link.client_time_s = t
        self.forwarded += 1
        if self._send_client is not None:
            self._send_client(framing.sync_record(int(round(t * 1e6)), marker_us))

    def _grant(self, t: float, until_s: float) -> None:
        until_us = max(int(round(until_s * 1e6)), int(round(t * 1e6)) + 1)  # at least one step on
        assert self._sitl is not None
        if not self._sitl[2]:
            self.answered += 1  # a pause the companion did not see
        self._sitl = None
        if self._send_sitl is not None:
            self._send_sitl(framing.grant_record(until_us, self._link.targets_out))


# --------------------------------------------------------------------------- camera


def _read_record(src: socket.socket) -> tuple[framing.Header, bytes, bytes] | None:
    """One record (header, its 24 bytes, payload); None at the end of the stream."""
    def read_exactly(n: int) -> bytes | None:
        buf = bytearray()
        while len(buf) < n:
            chunk = src.recv(min(n - len(buf), 1 << 20))
            if not chunk:
                return None
            buf += chunk
        return bytes(buf)

    raw = read_exactly(framing.HEADER.size)
    if raw is None:
        return None
    header = framing.unpack_header(raw)
    payload = read_exactly(header.length) if header.length else b""
    return None if payload is None else (header, raw, payload)


class FrameStreamFaultProxy:
    """TCP proxy of the frame stream: the companion connects to ``port``, the proxy to
    the SITL's camera at ``upstream``. One client at a time; it reconnects as the
    companion does. ``link``: the MAVLink fault proxy of a lockstep run, whose
    :class:`LockstepRelay` this stream's SYNC and GRANT records go through."""

    def __init__(self, upstream: tuple[str, int], faults: CameraFaults, seed: int = 1, host: str = "127.0.0.1",
                 link: MavlinkFaultProxy | None = None):
        self.upstream = upstream
        self.faults = faults
        self.relay = None if link is None else LockstepRelay(link)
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
        out: dict = {"frames_in": self.frames_in, "dropped": self.frames_dropped, "frozen": self.frames_frozen,
               "restamped": self.frames_restamped}
        if self.relay is not None:
            out["lockstep"] = self.relay.stats()
        return out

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
                # records are small and answered (SYNC, GRANT): Nagle would hold each for an ACK
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._active = (client, sitl)
            send_sitl = _locked_sender(sitl)
            writer = _QueuedWriter(client)
            send_client = writer.send
            if self.relay is not None:
                self.relay.connect(send_sitl, send_client)
            up = threading.Thread(target=self._up, args=(client, sitl, send_sitl), name="camera proxy up",
                                  daemon=True)
            up.start()
            self._down(sitl, client, send_client)
            for s in self._active:
                _shutdown(s)
            self._active = ()
            if self.relay is not None:
                self.relay.connect(None, None)
            writer.close()
            up.join(5.0)
            client.close()
            sitl.close()

    def _up(self, src: socket.socket, dst: socket.socket, send: Callable[..., None]) -> None:
        """Companion -> SITL (GRANTs): untouched, or through the lockstep relay; the
        companion leaving ends both ways."""
        try:
            if self.relay is None:
                while data := src.recv(1 << 16):
                    send(data)
            else:
                while (record := _read_record(src)) is not None:
                    header, raw, payload = record
                    if header.kind is framing.Kind.GRANT:
                        self.relay.on_grant(header.time_us, framing.unpack_grant(payload))
                    else:  # not the companion's to send: the SITL says so and drops it
                        send(raw + payload)
        except (OSError, framing.FramingError):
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

    def _down(self, src: socket.socket, dst: socket.socket, send: Callable[..., None]) -> None:
        """SITL -> companion, record by record (the stream is well formed: the SITL wrote it)."""
        try:
            while not self._stop.is_set() and (record := _read_record(src)) is not None:
                header, raw, payload = record
                if header.kind is framing.Kind.FRAME:
                    if self.relay is not None:
                        self.relay.frame()  # the SITL pauses at it, whether the companion gets it or not
                    keep, stamp_us = self._keep(header)
                    if not keep:
                        continue
                    raw = framing.pack_header(header.kind, header.seq, stamp_us, header.length)
                elif header.kind is framing.Kind.SYNC and self.relay is not None:
                    self.relay.on_sync(header.time_us)
                    continue
                send(raw, payload)
        except (OSError, framing.FramingError):
            return


class _QueuedWriter:
    """Whole records to the companion from any thread, written by a thread of its own:
    while the companion waits for a command's answer the relay runs the SITL on, and its
    frames wait here for the companion to read again instead of blocking the SITL's
    stream (at most a round trip of frames: the SITL pauses at each frame otherwise)."""

    def __init__(self, sock: socket.socket):
        self._sock = sock
        self._queue: queue.SimpleQueue[tuple[bytes, ...] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="camera proxy writer", daemon=True)
        self._thread.start()

    def send(self, *pieces: bytes) -> None:
        self._queue.put(pieces)

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join(5.0)

    def _run(self) -> None:
        while (pieces := self._queue.get()) is not None:
            try:
                self._sock.sendall(b"".join(pieces))  # one write per record
            except OSError:
                _shutdown(self._sock)  # the companion is gone: the SITL's stream ends too (see _down)
                while self._queue.get() is not None:
                    pass
                return


def _locked_sender(sock: socket.socket) -> Callable[..., None]:
    """sendall of whole records from any thread (a record's pieces are not interleaved)."""
    lock = threading.Lock()

    def send(*pieces: bytes) -> None:
        with lock:
            sock.sendall(b"".join(pieces))

    return send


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
