"""The fault harness (sitl.faults): measured on real UDP/TCP sockets on 127.0.0.1
against the configured values, the `sitl fly` options' errors, and the two closed-loop
cells issue 7 requires (they failed before the companion's time alignment and link
ownership landed: collision with the ground station, no waypoint at 200 ms / 10 %).

Statistical bounds: a count of k successes in n independent draws of probability p is
Binomial(n, p); the tests allow Z = 5 standard deviations, sqrt(n p (1 - p)), a false
alarm about once in 1.7 million runs, while a wrong probability (e.g. 0.2 for 0.3 at
n = 2000) is 10 sigma away.
"""

from __future__ import annotations

import json
import math
import os
import select
import socket
import threading
import time
from pathlib import Path

import pytest
import yaml

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.link import framing
from sitl import cli
from sitl.clock import TARGET_WAIT_S
from sitl.faults import (
    CLOCK_EXTRAPOLATION_MAX_S,
    CameraFaults,
    Faults,
    FrameStreamFaultProxy,
    GroundStation,
    LinkFaults,
    MavlinkFaultProxy,
    VehicleClock,
    _Direction,
    attitude_time_s,
    command_of,
    mavlink_id,
    stamp_s,
)
from tests.flights import fly
from tests.mavlink_support import HANG_S, running_vehicle, small_config, wait_for

MAV = mavutil.mavlink
ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"
Z = 5.0


def binomial_bounds(n: int, p: float) -> tuple[float, float]:
    sd = math.sqrt(n * p * (1.0 - p))
    return n * p - Z * sd, n * p + Z * sd


class Bench:
    """A fake companion and a fake vehicle around one MavlinkFaultProxy."""

    def __init__(self, telemetry=LinkFaults(), commands=LinkFaults(), speedup=1.0, seed=3):
        self.vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle.bind(("127.0.0.1", 0))
        self.companion = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.companion.bind(("127.0.0.1", 0))
        self.proxy = MavlinkFaultProxy(self.vehicle.getsockname(), telemetry, commands, seed=seed,
                                       speedup=speedup).start()
        self.proxy_addr = ("127.0.0.1", self.proxy.port)
        self.proxy_vehicle_side: tuple | None = None

    def close(self):
        self.proxy.stop()
        self.vehicle.close()
        self.companion.close()

    def commands(self, n: int, batch: int = 50) -> list[int]:
        """Send n numbered datagrams companion -> vehicle in batches, each once the proxy
        has read the one before (no socket buffer fills, however the threads are
        scheduled); the numbers that arrive, in order: all that the proxy's counters say
        it delivers (each not lost, twice if duplicated; a held one goes out late)."""
        got: list[int] = []
        for start in range(0, n, batch):
            for i in range(start, min(n, start + batch)):
                self.companion.sendto(b"cmd %d" % i, self.proxy_addr)
            sent = min(n, start + batch)
            wait_for(lambda sent=sent: self.proxy.stats()["commands"]["received"] == sent, HANG_S,
                     "the proxy to read the batch")
            got += self._drain(self.vehicle, 0.0)
        c = self.proxy.stats()["commands"]
        while len(got) < c["received"] - c["lost"] + c["duplicated"]:
            one = self._drain(self.vehicle, HANG_S, at_most=1)
            assert one, "a datagram the proxy owes never came"
            got += one
        return got + self._drain(self.vehicle, 0.0)

    def _drain(self, sock, wait_s: float, at_most: int | None = None) -> list[int]:
        """What ``sock`` has (waiting up to ``wait_s`` for the first), up to ``at_most``."""
        out: list[int] = []
        while (at_most is None or len(out) < at_most) and select.select([sock], [], [], wait_s)[0]:
            data, addr = sock.recvfrom(65535)
            if sock is self.vehicle:
                self.proxy_vehicle_side = addr
            out.append(int(data.split()[1]))
            wait_s = 0.0
        return out


@pytest.fixture
def bench():
    made = []

    def make(**kw):
        b = Bench(**kw)
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()


def attitude_packet(mav, time_ms: int) -> bytes:
    return mav.attitude_encode(time_ms, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)


# --------------------------------------------------------------------------- the UDP proxy


def test_loss_rate_on_the_wire_matches_the_configured_probability(bench):
    # GIVEN a proxy losing 30 % of the commands
    b = bench(commands=LinkFaults(loss=0.3))
    n = 2000
    # WHEN 2000 numbered datagrams are sent through it
    got = b.commands(n)
    # THEN the number lost is Binomial(2000, 0.3) within 5 sigma, each datagram arrives at most once, in order
    lo, hi = binomial_bounds(n, 0.3)
    assert lo <= n - len(got) <= hi
    assert got == sorted(set(got))
    assert b.proxy.stats()["commands"] == {"received": n, "lost": n - len(got), "duplicated": 0, "reordered": 0,
                                           "delivered": len(got)}


def test_duplication_rate_matches_and_copies_come_back_to_back(bench):
    b = bench(commands=LinkFaults(duplicate=0.2))
    n = 1000
    got = b.commands(n)
    lo, hi = binomial_bounds(n, 0.2)
    assert lo <= len(got) - n <= hi
    # every datagram arrives, a duplicate right after its original
    assert sorted(set(got)) == list(range(n))
    assert all(got[i] <= got[i + 1] for i in range(len(got) - 1))


def test_reordering_swaps_a_datagram_with_its_successor_at_the_configured_rate(bench):
    b = bench(commands=LinkFaults(reorder=0.2))
    n = 2000
    got = b.commands(n)  # the last one may be held, then sent alone after REORDER_HOLD_MAX_S
    # THEN nothing is lost, and each reordered datagram arrives right after the next one
    assert sorted(got) == list(range(n))
    swaps = sum(1 for i in range(len(got) - 1) if got[i] > got[i + 1])
    assert swaps == b.proxy.stats()["commands"]["reordered"]
    # a datagram is drawn for holding only while none is held: n - swaps draws of p = 0.2
    lo, hi = binomial_bounds(n - swaps, 0.2)
    assert lo <= swaps <= hi


def test_latency_is_vehicle_time_divided_by_the_speedup_without_stamps(bench):
    # GIVEN 200 ms of one-way latency on commands, a SITL running free at 4x (so 50 ms wall)
    b = bench(commands=LinkFaults(latency_ms=200.0), speedup=4.0)
    delays = []
    for i in range(10):
        t0 = time.monotonic()
        b.companion.sendto(b"cmd %d" % i, b.proxy_addr)
        assert select.select([b.vehicle], [], [], 2.0)[0], "datagram never arrived"
        b.vehicle.recvfrom(100)
        delays.append(time.monotonic() - t0)
    # THEN no datagram is early, and the median is within 25 ms of scheduling slack
    assert min(delays) >= 0.050 - 0.002
    assert sorted(delays)[5] <= 0.050 + 0.025


def test_telemetry_latency_is_measured_on_the_vehicle_clock_from_the_stamps(bench):
    # GIVEN a vehicle streaming ATTITUDE every 10 ms of vehicle time, at 4x (2.5 ms wall apart),
    # and 200 ms of latency (plus 0-40 ms jitter) on the telemetry
    latency_ms, jitter_ms, period_ms, n = 200.0, 40.0, 10, 200
    b = bench(telemetry=LinkFaults(latency_ms=latency_ms, jitter_ms=jitter_ms), speedup=4.0)
    mav = MAV.MAVLink(None, 1, 1)
    b.companion.sendto(b"cmd 0", b.proxy_addr)  # the companion makes itself known
    assert select.select([b.vehicle], [], [], HANG_S)[0]
    _, proxy_side = b.vehicle.recvfrom(100)
    lags_ms, stamps = [], []
    sent_ms = 0
    # WHEN it streams until the n-th sample has come through (the stream goes on: the
    # proxy's clock is the stamps, so a sample is due only once later ones have passed)
    for k in range(1, n + 10 * n):  # from t = 10 ms: the proxy's clock is the vehicle's from a stamp past 0
        if stamps and stamps[-1] >= period_ms * n:
            break
        sent_ms = period_ms * k
        b.vehicle.sendto(attitude_packet(mav, sent_ms), proxy_side)
        deadline = time.monotonic() + 0.0025
        while (left := deadline - time.monotonic()) > 0:
            if select.select([b.companion], [], [], left)[0]:
                data, _ = b.companion.recvfrom(1000)
                stamp_ms = round(attitude_time_s(data) * 1e3)
                stamps.append(stamp_ms)
                lags_ms.append(sent_ms - stamp_ms)  # how far the vehicle clock is past the delivered sample
    # THEN every sample came, in order, none early on this sender's clock (which is at or
    # past the newest stamp the proxy has seen, and the proxy's clock runs at most
    # CLOCK_EXTRAPOLATION_MAX_S past that)
    cap_ms = CLOCK_EXTRAPOLATION_MAX_S * 1e3
    assert stamps == [period_ms * k for k in range(1, len(stamps) + 1)] and len(stamps) >= n  # (a burst kept
    # back by one sample's jitter can bring more than the n-th in the last look)
    assert min(lags_ms) >= latency_ms - cap_ms
    # AND the vehicle-time age of each sample at delivery, as the proxy's clock measures it
    # from the stamps it has read (so however late the threads run), is the latency plus
    # the jitter: at least the latency; at most latency + jitter + two extrapolation caps
    # (when admitted the clock is at most cap - period past the stamp; between two looks it
    # moves at most one stamp and the cap); the median near latency + jitter / 2 (the median
    # of ~190 uniform draws: +-7 ms is 5 sigma)
    stats = b.proxy.stats()
    assert stats["stamp_gap_max_ms"] == period_ms  # the proxy read every stamp
    age = stats["telemetry_age_ms"]
    assert age["samples"] >= n
    assert age["min"] >= latency_ms
    assert age["max"] <= latency_ms + jitter_ms + 2 * cap_ms
    assert latency_ms + jitter_ms / 2 - 7.0 <= age["p50"] <= latency_ms + jitter_ms / 2 + 2 * cap_ms + 7.0


def test_the_proxy_clock_runs_on_the_wall_until_the_first_stamp_then_restarts_there():
    # GIVEN a proxy clock at 2x on a wall clock the test moves
    wall = [100.0]
    clock = VehicleClock(2.0, wall=lambda: wall[0])
    # WHEN 3 s of wall time pass with no stamp (a vehicle held until its camera connects sends none)
    wall[0] += 3.0
    # THEN it has run 6 s, and a stamp of 0 (a held vehicle's) does not stop it; the first stamp
    # past 0 sets it to that stamp (a jump back) and says by how much
    assert clock.now() == pytest.approx(6.0)
    assert clock.observe(0.0) == 0.0
    wall[0] += 1.0
    assert clock.now() == pytest.approx(8.0)
    assert clock.observe(0.5) == pytest.approx(-7.5)
    assert clock.now() == 0.5
    # AND from then on it is the stamps: run on past the newest by at most the cap, never back
    wall[0] += 1.0
    assert clock.now() == pytest.approx(0.5 + CLOCK_EXTRAPOLATION_MAX_S)
    assert clock.observe(0.51) == 0.0 and clock.observe(0.2) == 0.0
    assert clock.now() == pytest.approx(0.5 + CLOCK_EXTRAPOLATION_MAX_S)


def test_a_command_queued_before_the_first_stamp_keeps_the_delay_it_has_left(bench):
    # GIVEN 200 ms of command latency at 1x, and a proxy that has run 1 s on the wall clock with no
    # stamp (as before a held vehicle's clock starts)
    b = bench(commands=LinkFaults(latency_ms=200.0), speedup=1.0)
    b.companion.sendto(b"cmd 0", b.proxy_addr)
    assert select.select([b.vehicle], [], [], HANG_S)[0]
    _, proxy_side = b.vehicle.recvfrom(100)
    time.sleep(1.0)  # not a timing: how far the proxy's clock has run when the vehicle's starts
    # WHEN a command is queued, then the vehicle's clock starts and runs, one ATTITUDE per 10 ms,
    # each sent once the proxy has read the one before
    mav = MAV.MAVLink(None, 1, 1)
    b.companion.sendto(b"cmd 1", b.proxy_addr)
    wait_for(lambda: b.proxy.stats()["commands"]["received"] == 2, HANG_S, "the command at the proxy")
    arrived_at_ms = None
    for k in range(1, 300):
        b.vehicle.sendto(attitude_packet(mav, 10 * k), proxy_side)
        wait_for(lambda k=k: b.proxy.stats()["telemetry"]["received"] == k, HANG_S, "the stamp at the proxy")
        if select.select([b.vehicle], [], [], 0)[0]:
            arrived_at_ms = 10 * k
            break
    # THEN it arrives within its 200 ms on the vehicle's new clock (at most one stamp period late
    # to this test's look), not 200 ms after the 1 s the proxy's clock had run on the wall
    assert arrived_at_ms is not None and arrived_at_ms <= 200 + 10
    assert b.vehicle.recvfrom(100)[0] == b"cmd 1"


def test_the_fault_draws_are_determined_by_the_seed_and_the_arrival_order():
    def losses(seed):
        d = _Direction("telemetry", LinkFaults(loss=0.3, duplicate=0.1, reorder=0.1, jitter_ms=5.0), seed)
        return [d.admit(b"%d" % i, i * 0.01) for i in range(500)]

    assert losses(7) == losses(7)
    assert losses(7) != losses(8)


def test_attitude_stamps_are_read_from_mavlink_2_packets_including_a_zero_stamp():
    mav = MAV.MAVLink(None, 1, 1)
    assert attitude_time_s(attitude_packet(mav, 123456)) == pytest.approx(123.456)
    assert attitude_time_s(mav.attitude_encode(0, 0, 0, 0, 0, 0, 0).pack(mav)) == 0.0  # payload trimmed to 1 byte
    assert attitude_time_s(mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)) is None
    assert attitude_time_s(b"\xfd\x01") is None


# --------------------------------------------------------------------------- lockstep


STEP_MS = 10
"""The fake SITL's step (sitl's default ``sim.dt_s``)."""


def recv_record(sock: socket.socket) -> tuple[framing.Header, bytes]:
    def exactly(n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = sock.recv(n - len(buf))
            assert chunk, "the frame stream closed"
            buf += chunk
        return buf

    header = framing.unpack_header(exactly(framing.HEADER.size))
    return header, exactly(header.length) if header.length else b""


class FakeLockstepSitl(threading.Thread):
    """A SITL as sitl.clock keeps lockstep, on real sockets: it steps STEP_MS at a time,
    sends an ATTITUDE stamped at every step, and at each step at or past the last GRANT's
    time pauses (after the step's ATTITUDE, which is its marker: SYNC(t)), waits for the
    GRANT, then for the SET_ATTITUDE_TARGETs it announces (at most TARGET_WAIT_S, as the
    SITL does), and answers a COMMAND_LONG with a COMMAND_ACK at the pause it arrives at.
    Before the camera client connects it is held at 0, streaming ATTITUDE stamped 0."""

    def __init__(self, end_ms: int):
        super().__init__(daemon=True)
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.camera = socket.create_server(("127.0.0.1", 0))
        self.end_ms = end_ms
        self.mav = MAV.MAVLink(None, 1, 1)
        self.pauses_ms: list[int] = []
        self.targets_at_ms: list[tuple[int, float]] = []
        """(pause, the target's stamp in s) for each SET_ATTITUDE_TARGET that arrived."""
        self.commands_at_ms: list[int] = []
        self.target_waits: list[float] = []
        """Wall seconds each pause waited for its announced targets (0: they were there)."""
        self.error: Exception | None = None

    def run(self):
        try:
            self._run()
        except (AssertionError, OSError, framing.FramingError) as err:  # the test thread says what went wrong
            self.error = err

    def _read_udp(self, t_ms: int, peer: list) -> tuple[int, int]:
        """Handle what has arrived; (targets, commands) read."""
        targets = commands = 0
        while select.select([self.udp], [], [], 0)[0]:
            data, addr = self.udp.recvfrom(65535)
            peer[:] = [addr]
            msg_id = mavlink_id(data)
            if msg_id == MAV.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
                targets += 1
                self.targets_at_ms.append((t_ms, stamp_s(data)))
            elif msg_id == MAV.MAVLINK_MSG_ID_COMMAND_LONG:
                commands += 1
                self.commands_at_ms.append(t_ms)
                self.udp.sendto(self.mav.command_ack_encode(command_of(data), 0).pack(self.mav), addr)
        return targets, commands

    def _run(self):
        peer: list = []
        while not peer:  # the companion's first message, through the proxy: where the telemetry goes
            assert select.select([self.udp], [], [], HANG_S)[0], "no client"
            self._read_udp(0, peer)
        self.camera.settimeout(0.02)
        while True:  # held at 0 until the camera client connects
            self.udp.sendto(attitude_packet(self.mav, 0), peer[0])
            try:
                stream, _ = self.camera.accept()
                break
            except TimeoutError:
                continue
        stream.settimeout(HANG_S)
        until_ms, received, t_ms = 0, 0, 0
        while t_ms <= self.end_ms:
            self.udp.sendto(attitude_packet(self.mav, t_ms), peer[0])
            if t_ms >= until_ms:
                self.pauses_ms.append(t_ms)
                stream.sendall(framing.sync_record(t_ms * 1000))
                header, payload = recv_record(stream)
                assert header.kind is framing.Kind.GRANT
                until_ms, announced = round(header.time_us / 1000), framing.unpack_grant(payload)
                wall0 = time.monotonic()
                received += self._read_udp(t_ms, peer)[0]
                while received < announced and time.monotonic() - wall0 < TARGET_WAIT_S:
                    select.select([self.udp], [], [], 0.002)
                    received += self._read_udp(t_ms, peer)[0]
                self.target_waits.append(time.monotonic() - wall0 if received < announced else 0.0)
                received = max(received, announced)
            t_ms += STEP_MS
        stream.close()


class FakeCompanion:
    """A companion as companion.lockstep keeps lockstep: at each SYNC it waits for the
    telemetry the SYNC names, acts, and GRANTs up to its next tick, every ``tick_ms``."""

    def __init__(self, proxy_port: int, camera_port: int):
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.proxy = ("127.0.0.1", proxy_port)
        self.camera_port = camera_port
        self.mav = MAV.MAVLink(None, 255, 191)
        self.newest_attitude_s: float | None = None
        self.acks: list[int] = []
        self.targets_sent = 0

    def read(self, wait_s: float = 0.0) -> None:
        while select.select([self.udp], [], [], wait_s)[0]:
            data, _ = self.udp.recvfrom(65535)
            if (t := attitude_time_s(data)) is not None:
                self.newest_attitude_s = max(self.newest_attitude_s or 0.0, t)
            elif mavlink_id(data) == MAV.MAVLINK_MSG_ID_COMMAND_ACK:
                self.acks.append(command_of(data))
            wait_s = 0.0

    def wait_attitude(self, t_s: float) -> None:
        deadline = time.monotonic() + HANG_S
        while self.newest_attitude_s is None or self.newest_attitude_s < t_s - 1e-9:
            assert time.monotonic() < deadline, f"the ATTITUDE stamped {t_s} never came"
            self.read(0.01)

    def send(self, msg) -> None:
        self.udp.sendto(msg.pack(self.mav), self.proxy)


def test_lockstep_delays_are_vehicle_time_and_an_awaited_answer_flies_the_vehicle_on():
    # GIVEN a lockstep SITL and a companion acting every 50 ms (20 Hz), through the fault
    # proxies with 230 ms of one-way latency both ways (not a multiple of either period)
    latency_ms, tick_ms = 230, 50
    sitl = FakeLockstepSitl(end_ms=1500)
    link = MavlinkFaultProxy(sitl.udp.getsockname(), LinkFaults(latency_ms=latency_ms),
                             LinkFaults(latency_ms=latency_ms), lockstep=True).start()
    camera = FrameStreamFaultProxy(sitl.camera.getsockname(), CameraFaults(), link=link).start()
    companion = FakeCompanion(link.port, camera.port)
    sitl.start()
    seen: list[tuple[int, int, float]] = []
    """(pause, the SYNC's telemetry stamp, the companion's newest ATTITUDE), ms, ms, s."""
    held_until_ack_s = None
    try:
        companion.send(MAV.MAVLink_heartbeat_message(MAV.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 4, 3))
        companion.wait_attitude(0.0)  # its start-up: the held vehicle's telemetry, on the proxy's wall clock
        stream = socket.create_connection(("127.0.0.1", camera.port), timeout=HANG_S)
        while True:
            try:
                header, payload = recv_record(stream)
            except (AssertionError, OSError):
                break  # the SITL's run is over
            assert header.kind is framing.Kind.SYNC
            t_ms, telemetry_us = round(header.time_us / 1000), framing.unpack_sync(header, payload)
            companion.wait_attitude(telemetry_us * 1e-6)
            seen.append((t_ms, round(telemetry_us / 1000), companion.newest_attitude_s))
            # WHEN it sends one SET_ATTITUDE_TARGET at t = 0, and at t = 500 ms a COMMAND_LONG whose
            # answer it waits for before it GRANTs (as companion.link's set_mode does)
            if t_ms == 0:
                companion.send(MAV.MAVLink_set_attitude_target_message(0, 1, 1, 0b111, [1, 0, 0, 0], 0, 0, 0, 0.5))
                companion.targets_sent += 1
            if t_ms == 500:
                companion.send(MAV.MAVLink_command_long_message(1, 1, MAV.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0,
                                                                0))
                deadline = time.monotonic() + HANG_S
                while not companion.acks:
                    assert time.monotonic() < deadline, "the COMMAND_ACK never came"
                    companion.read(0.01)
                held_until_ack_s = companion.newest_attitude_s
            stream.sendall(framing.grant_record((t_ms + tick_ms) * 1000, companion.targets_sent))
        sitl.join(HANG_S)
    finally:
        camera.stop()
        link.stop()
    assert sitl.error is None, sitl.error
    relay = camera.stats()["lockstep"]
    # THEN at each of its pauses the companion has the telemetry a 230 ms link brings by then:
    # its newest ATTITUDE is the one stamped 230 ms ago, rounded to the 10 ms stamps (before the
    # first one is due, the held clock's), and the SYNC named exactly that one
    for t_ms, telemetry_ms, newest_s in seen:
        expected_ms = max(0, (t_ms - latency_ms) // STEP_MS * STEP_MS)
        assert (telemetry_ms, round(newest_s * 1000)) == (expected_ms, expected_ms), t_ms
    assert relay["marker_timeouts"] == relay["target_timeouts"] == 0
    # AND the target sent at t = 0 reached the vehicle at t = 230 ms exactly, a pause the proxy
    # made and answered itself (the companion acts at multiples of 50 ms), and no pause waited
    # for an announced target in flight
    assert sitl.targets_at_ms == [(latency_ms, 0.0)]
    assert latency_ms in sitl.pauses_ms and latency_ms not in [t for t, _, _ in seen]
    assert max(sitl.target_waits) == 0.0
    # AND the command sent at its pause 500 ms reached the vehicle at 730 ms; while the companion
    # waited for the answer the vehicle flew on, and the answer came back at 960 ms (then the
    # companion's newest ATTITUDE was 730 ms's); its next pause is the vehicle's time then, 960 ms
    assert sitl.commands_at_ms == [500 + latency_ms]
    assert held_until_ack_s == pytest.approx((500 + latency_ms) * 1e-3)
    after = [t for t, _, _ in seen if t > 500]
    assert after[0] == 500 + 2 * latency_ms
    assert relay["drives"] == 1
    # AND after that the companion's pauses are its ticks again, 50 ms apart
    assert after[1:6] == [after[0] + tick_ms * k for k in range(1, 6)]


# --------------------------------------------------------------------------- the camera proxy


def test_camera_proxy_drops_freezes_and_misstamps_frames_as_configured():
    # GIVEN a fake frame server sending 300 tiny frames 10 ms of vehicle time apart, then a SYNC
    server = socket.create_server(("127.0.0.1", 0))
    faults = CameraFaults(drop=0.2, freeze_s=0.5, freeze_at_s=1.0, bad_stamp_at_s=2.0, bad_stamp_offset_s=1000.0)
    image = bytes(4 * 4 * 3)
    with FrameStreamFaultProxy(server.getsockname(), faults, seed=5) as proxy:
        client = socket.create_connection(("127.0.0.1", proxy.port), timeout=5.0)
        sitl_side, _ = server.accept()
        for k in range(300):
            sitl_side.sendall(b"".join(bytes(p) for p in framing.frame_record(k, k * 10_000, 4, 4,
                                                                                framing.Encoding.BGR8, image)))
        sitl_side.sendall(framing.sync_record(3_000_000))
        records, buf = [], b""
        while not records or records[-1].kind is not framing.Kind.SYNC:
            chunk = client.recv(1 << 16)
            assert chunk, "stream closed early"
            buf += chunk
            while len(buf) >= framing.HEADER.size:
                h = framing.unpack_header(buf[:framing.HEADER.size])
                if len(buf) < framing.HEADER.size + h.length:
                    break
                records.append(h)
                buf = buf[framing.HEADER.size + h.length:]
        # AND a GRANT goes the other way untouched
        client.sendall(framing.grant_record(3_010_000, 7))
        grant = sitl_side.recv(100)
        client.close()
        sitl_side.close()
    server.close()
    frames = [r for r in records if r.kind is framing.Kind.FRAME]
    seqs = [f.seq for f in frames]
    # THEN no frame captured in the stall [1.0, 1.5) s arrives (50 frames), the others are lost at 20 %
    assert not any(100 <= s < 150 for s in seqs)
    lo, hi = binomial_bounds(250, 0.2)
    assert lo <= 250 - len(frames) <= hi
    assert proxy.stats()["frozen"] == 50
    # AND the first frame delivered at or after 2.0 s is stamped 1000 s in the future, only that one
    first_late = next(f for f in frames if f.seq >= 200)
    assert first_late.time_us == first_late.seq * 10_000 + 1_000_000_000
    assert all(f.time_us == f.seq * 10_000 for f in frames if f is not first_late)
    assert records[-1] == framing.Header(framing.Kind.SYNC, 0, 3_000_000, 0)
    assert grant == framing.grant_record(3_010_000, 7)


# --------------------------------------------------------------------------- the ground station


def attitude_rate_hz(conn, vehicle_s: float, timeout_s: float = HANG_S) -> float:
    """ATTITUDE messages per second of vehicle time over the next ``vehicle_s`` seconds of it."""
    stamps = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and (len(stamps) < 2 or stamps[-1] - stamps[0] < vehicle_s):
        msg = conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.5)
        if msg is not None:
            stamps.append(msg.time_boot_ms * 1e-3)
    assert len(stamps) >= 2, "no ATTITUDE stream"
    return (len(stamps) - 1) / (stamps[-1] - stamps[0])


def test_a_ground_station_on_the_same_port_replaces_the_companions_rates():
    # GIVEN a SITL at 5x and a client asking for ATTITUDE at 40 Hz on its udpin port (the fastest
    # ArduPlane's default SCHED_LOOP_RATE of 50 Hz accepts: 0.8 x the loop rate)
    with running_vehicle(small_config(), speedup=5.0) as server:
        host_port = server.links[0].address.split(":", 1)[1]
        conn = mavutil.mavlink_connection("udpout:" + host_port, source_system=254, source_component=191)
        conn.mav.heartbeat_send(MAV.MAV_TYPE_ONBOARD_CONTROLLER, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert conn.wait_heartbeat(timeout=HANG_S) is not None
        conn.mav.command_long_send(1, 1, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 0, MAV.MAVLINK_MSG_ID_ATTITUDE,
                                   25_000, 0, 0, 0, 0, 0)
        assert attitude_rate_hz(conn, 2.0) == pytest.approx(40.0, rel=0.1)
        # WHEN a ground station joins the same port, as mavproxy.py --master udpout:... does
        host, port = host_port.rsplit(":", 1)
        with GroundStation((host, int(port))) as gcs:
            rate = attitude_rate_hz(conn, 4.0)  # includes the switch; then measure the steady rate
            rate = attitude_rate_hz(conn, 4.0)
            stats = gcs.stats()
        conn.close()
    # THEN the client's ATTITUDE falls to the ground station's 4 Hz: rates are per link, as in ArduPilot
    assert rate == pytest.approx(4.0, rel=0.15)
    assert stats["stream_requests_sent"] >= 1 and stats["heartbeats_sent"] >= 4
    assert stats["messages_in"] > 0


# --------------------------------------------------------------------------- sitl fly


@pytest.mark.parametrize("option, value, says", [
    ("--link-loss", "1.5", "link loss must be a probability"),
    ("--link-loss", "nan", "link loss must be a probability"),
    ("--link-latency-ms", "-5", "link latency_ms must be 0..60000"),
    ("--link-jitter-ms", "inf", "link jitter_ms must be 0..60000"),
    ("--link-duplicate", "-0.1", "link duplicate must be a probability"),
    ("--link-reorder", "2", "link reorder must be a probability"),
    ("--camera-drop", "1.1", "camera drop must be a probability"),
    ("--camera-freeze-s", "-1", "camera freeze_s must be a non-negative"),
    ("--camera-bad-stamp-offset-s", "0", "camera bad_stamp_offset_s must be a finite, non-zero"),
])
def test_bad_fault_values_are_one_line_errors_with_exit_status_2(tmp_path, capsys, option, value, says):
    status = cli.main(["fly", str(FIG5), "--out", str(tmp_path / "out"), "--no-lockstep", option, value])
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("error: ") and says in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()  # nothing was started


def test_one_direction_is_named_when_only_it_is_faulty(tmp_path, capsys):
    status = cli.main(["fly", str(FIG5), "--out", str(tmp_path / "o"), "--link-direction", "telemetry",
                       "--link-latency-ms", "-1"])
    assert status == 2
    assert "telemetry latency_ms" in capsys.readouterr().err


def test_a_camera_stall_through_sitl_fly_in_lockstep_pauses_the_companion_and_is_counted(tmp_path):
    # GIVEN the first 14 s of fig 5 in lockstep, with the camera stalled for 2 s from t = 8 s
    data = yaml.safe_load(FIG5.read_text())
    data["sim"]["duration_s"] = 14
    path = tmp_path / "fig5_14s.yaml"
    path.write_text(yaml.safe_dump(data))
    faults = Faults(camera=CameraFaults(freeze_s=2.0, freeze_at_s=8.0))
    result = fly(path, tmp_path / "out", lockstep=True, timeout_s=120.0, faults=faults)
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    # THEN the proxy withheld the 2 s x 30 fps frames of the stall (one either way at its edges)
    assert result["problems"] == []
    assert s["faults"]["measured"]["camera"]["frozen"] == pytest.approx(2.0 * 30, abs=1)
    # AND the companion said it stopped commanding on stale frames inside the stall, and resumed
    events = (tmp_path / "out" / "companion" / "events.log").read_text().splitlines()
    stale = [float(e.split()[0]) for e in events if "camera frames stale" in e]
    assert stale and 8.0 < stale[0] < 10.0
    assert any("healthy again" in e and float(e.split()[0]) >= 10.0 for e in events)


# --------------------------------------------------------------------------- closed loop (issue 7)


def short_fig5(tmp_path: Path, **sections) -> Path:
    """Fig 5's first leg: the cylinder on the path at 250 m and the one at 700 m, then the
    waypoint at [900, 0] (the first two of fig 5's obstacles, the ones the issue's runs hit);
    ``sections`` replace keys of the config's sections."""
    data = yaml.safe_load(FIG5.read_text())
    for section, values in sections.items():
        data.setdefault(section, {}).update(values)
    data["world"]["obstacles"] = data["world"]["obstacles"][:2]
    data["mission"]["waypoints_ne_m"] = [[900, 0]]
    data["sim"]["duration_s"] = 130  # the leg takes about 100 s with both detours (measured: 787 m by 90 s)
    data["sim"]["after_mission_s"] = 2
    path = tmp_path / "short_fig5.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


FLIGHT_TIMEOUT_S = 600.0
"""Wall-clock bound of one closed-loop flight: a hang, not a speed target (a lockstep
flight's wall time is its CPU time over the share of the cores it gets: the 200 ms / 10 %
cell took 31 s at a load of 9 on 2 cores, 180 s at 15)."""
SMALL_CAMERA = {"width_px": 320, "height_px": 240}
"""A quarter of the default camera's pixels to render and detect: the flight costs less
CPU (the lockstep flight's wall time is its CPU time; the vision pipeline sees the
cylinders at this size too: the free-running cell flew with it before lockstep)."""
SIM_STEP_MS = 10.0
"""sim.dt_s of the configs: a delayed command reaches the vehicle at the first step at or
after its due time."""


def test_fig5_with_200_ms_latency_and_10_percent_loss_avoids_and_reaches_every_waypoint(tmp_path):
    # GIVEN fig 5's first leg in lockstep over a link with 200 ms one-way latency (vehicle time)
    # and 10 % loss both ways
    faults = Faults(telemetry=LinkFaults(loss=0.1, latency_ms=200.0), commands=LinkFaults(loss=0.1, latency_ms=200.0))
    result = fly(short_fig5(tmp_path, camera=SMALL_CAMERA), tmp_path / "out", lockstep=True,
                 timeout_s=FLIGHT_TIMEOUT_S, faults=faults)
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert result["problems"] == []
    assert s["lockstep"] and s["frames_dropped"] == 0
    # THEN the faults were applied as asked: 10 % lost each way
    link, relay = s["faults"]["measured"]["link"], s["faults"]["measured"]["camera"]["lockstep"]
    assert s["faults"]["telemetry"]["latency_ms"] == 200.0
    for direction in ("telemetry", "commands"):
        lo, hi = binomial_bounds(link[direction]["received"], 0.1)
        assert lo <= link[direction]["lost"] <= hi
    # AND every time-stamped message the companion got (ATTITUDE, LOCAL_POSITION_NED, ...) was
    # at least 200 ms of vehicle time old when delivered, and at most one stamp period more (the
    # proxy's clock moves from stamp to stamp); at every pause the companion acted at, its newest
    # ATTITUDE was at least 200 ms old, and at most pauses (those whose ATTITUDE was not lost)
    # within one ATTITUDE period of that
    age = link["telemetry_age_ms"]
    assert age["samples"] > 1000 and 200.0 <= age["min"] and age["max"] <= 200.0 + link["stamp_gap_max_ms"], link
    pause_age = relay["pause_attitude_age_ms"]
    assert pause_age["samples"] > 1000 and 200.0 <= pause_age["min"], relay
    assert pause_age["p50"] <= 200.0 + link["stamp_gap_max_ms"], relay
    # AND every command reached the vehicle 200 ms of vehicle time after the companion sent it
    # (at the first simulation step from then on), so each SET_ATTITUDE_TARGET acted on a state at
    # least 400 ms old by then (it is stamped with its state's time: both ways of the link)
    delay = link["command_delay_ms"]
    assert delay["samples"] > 1000 and 200.0 <= delay["min"] and delay["max"] <= 200.0 + SIM_STEP_MS, link
    assert link["target_state_age_ms"]["min"] >= 400.0, link
    # AND the lockstep never waited on the wall clock for a marker or an announced target
    assert relay["marker_timeouts"] == relay["target_timeouts"] == 0, relay
    # AND no collision, every waypoint
    assert not s["collided"]
    assert s["waypoints_reached"] == s["waypoints_total"]


def test_fig5_with_a_ground_station_on_the_companions_port_avoids_and_reaches_every_waypoint(tmp_path):
    # GIVEN fig 5's first leg with a MAVProxy-like ground station re-requesting all streams at 4 Hz,
    # in lockstep (a ground station delays nothing, so the run need not be free: free at 2x it was
    # starved on a busy machine, 141 of 2059 frames dropped)
    result = fly(short_fig5(tmp_path), tmp_path / "out", lockstep=True, timeout_s=FLIGHT_TIMEOUT_S,
                 faults=Faults(ground_station=True))
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["lockstep"] and s["frames_dropped"] == 0
    assert s["faults"]["measured"]["ground_station"]["stream_requests_sent"] >= 1
    # THEN no collision, every waypoint
    assert result["problems"] == []
    assert not s["collided"]
    assert s["waypoints_reached"] == s["waypoints_total"]
