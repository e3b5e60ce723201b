"""MAVLink 2 signing on both ends (companion.signing, sitl.mav.signing): real UDP on
127.0.0.1, ``sitl serve --signing-key`` as its own OS process, pymavlink clients with
the key, without it and with another key, and a whole ``sitl fly`` signed.

Waits are on messages (a COMMAND_ACK, the STATUSTEXT that reports the refusals), each
bounded; a refused message is shown refused by the vehicle's own count of it.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion import cli as companion_cli
from companion import signing
from sitl import cli as sitl_cli
from tests.flights import FIG5_FIRST_S, fly_fig5_first_seconds
from tests.mavlink_support import (
    command,
    free_port,
    recv,
    running_vehicle,
    small_config,
    statustexts_until,
    wait_for,
)

MAV = mavutil.mavlink
ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"
KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))


def key_file(tmp_path: Path, data: bytes = KEY, mode: int = 0o600, name: str = "key") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    path.chmod(mode)
    return path


# --------------------------------------------------------------------------- the key file


def test_a_private_32_byte_key_file_loads(tmp_path):
    # GIVEN a 32-byte file of mode 600 (WHEN loaded) THEN its bytes are the key
    assert signing.load_key(key_file(tmp_path)) == KEY
    assert signing.load_key(key_file(tmp_path, mode=0o400, name="read_only")) == KEY


@pytest.mark.parametrize(("data", "mode", "needle"), [
    (KEY, 0o644, "permissions 0644 are too open"),
    (KEY, 0o640, "permissions 0640 are too open"),
    (KEY[:16], 0o600, "16 bytes, a signing key is exactly 32"),
    (b"", 0o600, "0 bytes"),
    (None, 0o600, "no such file"),
], ids=["0644", "0640", "16_bytes", "empty", "missing"])
def test_a_bad_key_file_is_one_error_line_and_status_2_for_both_commands(tmp_path, capsys, data, mode, needle):
    # GIVEN a key file readable by others, of the wrong size, or missing
    path = key_file(tmp_path, data, mode) if data is not None else tmp_path / "missing"
    config = str(ROOT / "configs" / "paper_fig4_cylinder.yaml")
    for argv, main in (
        (["serve", config, "--no-camera", "--no-mjpeg", "--mavlink", "udpin:127.0.0.1:0", "--signing-key", str(path)],
         sitl_cli.main),
        (["run", config, "--signing-key", str(path)], companion_cli.main),
        (["fly", config, "--out", str(tmp_path / "out"), "--signing-key", str(path)], sitl_cli.main),
    ):
        # WHEN a command is started with it
        status = main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        # THEN it stops at once: exit status 2, one line naming the file and what is wrong
        assert status == 2, argv
        assert len(err) == 1 and err[0].startswith("error: --signing-key ") and str(path) in err[0], err
        assert needle in err[0], err


def test_mavsdk_backend_refuses_the_signing_key_saying_why(tmp_path, capsys):
    # GIVEN a good key WHEN the companion is asked to sign through MAVSDK, which cannot
    status = companion_cli.main(["run", str(ROOT / "configs" / "paper_fig4_cylinder.yaml"), "--backend", "mavsdk",
                                 "--signing-key", str(key_file(tmp_path))])
    err = capsys.readouterr().err.strip().splitlines()
    # THEN one line says so, exit status 2
    assert status == 2 and len(err) == 1 and "MAVSDK has no MAVLink signing API" in err[0], err


def test_signature_and_timestamp_follow_the_spec():
    # GIVEN the spec: signature = SHA-256(key + packet up to the signature)[:6]; timestamp in 10 us since 2015
    mav = MAV.MAVLink(None, 1, 1)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = KEY, True, 123
    packet = MAV.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)
    # THEN a packet pymavlink signed with the key verifies with it and not with another
    assert signing.is_signed(packet)
    assert signing.signature_matches(KEY, packet) and not signing.signature_matches(OTHER_KEY, packet)
    assert not signing.is_signed(MAV.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(MAV.MAVLink(None, 1, 1)))
    assert signing.wall_clock_timestamp(signing.MAVLINK_EPOCH_UNIX_S + 1.5) == 150_000
    assert signing.wall_clock_timestamp(0.0) == 0  # a clock before 2015: not negative


def test_the_refusal_report_is_rate_limited_and_only_on_change():
    # GIVEN counts that change (WHEN asked for a report at wall times 0, 1, 6, 20)
    r = signing.Refusals()
    assert r.report(0.0) is None  # nothing refused: nothing to say
    r.counts["unsigned"] += 1
    first = r.report(0.0)
    r.counts["wrong key"] += 2
    within = r.report(1.0)
    after = r.report(signing.REPORT_PERIOD_S + 1.0)
    unchanged = r.report(20.0)
    # THEN the first change is said at once, the next one period later, no change never
    assert first == "Signing: refused 1 messages (1 unsigned)"
    assert within is None
    assert after == "Signing: refused 3 messages (1 unsigned, 2 wrong key)"
    assert unchanged is None


# --------------------------------------------------------------------------- sitl serve as a process


def _client(port: int, source_system: int, key: bytes | None, component: int = 190):
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=source_system,
                                      source_component=component)
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True, link_id=source_system)
    return conn


def _announce(conn) -> None:
    conn.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)


@pytest.fixture
def signed_vehicle(tmp_path):
    """``sitl serve --signing-key`` in its own process; yields (port, record dir)."""
    ready = tmp_path / "ready.json"
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump({"scenario": "signing", "mission": {"waypoints_ne_m": [[3000.0, 0.0]]}}))
    record = tmp_path / "record"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "serve", str(config), "--mavlink", "udpin:127.0.0.1:0", "--no-camera",
         "--no-mjpeg", "--ready-file", str(ready), "--record", str(record), "--signing-key",
         str(key_file(tmp_path))],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=dict(os.environ, MAVLINK20="1"))
    try:
        wait_for(lambda: ready.exists() or proc.poll() is not None, 120.0, "sitl serve ready")
        assert proc.poll() is None, proc.stdout.read().decode() if proc.stdout else ""
        info = json.loads(ready.read_text())
        assert info["signing"] is True
        port = int(info["mavlink"][0].rsplit(":", 1)[1])
        yield port, record, proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        proc.wait(20.0)


def test_signed_vehicle_talks_to_the_key_holder_and_refuses_and_counts_the_others(signed_vehicle):
    port, record, proc = signed_vehicle
    # GIVEN sitl serve --signing-key, and three pymavlink clients: with the key, without one, with another key
    good = _client(port, 255, KEY)
    unsigned = _client(port, 254, None)
    forger = _client(port, 253, OTHER_KEY)
    try:
        # WHEN the key holder says hello and sends a command
        _announce(good)
        hb = recv(good, "HEARTBEAT", where=lambda m: m.get_srcSystem() == 1)
        ack = command(good, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        # THEN it hears signed replies that verify with its key, and the command is accepted
        assert hb._signed and ack._signed and ack.result == MAV.MAV_RESULT_ACCEPTED
        assert good.mav.signing.goodsig_count >= 2 and good.mav.signing.badsig_count == 0
        # WHEN the other two send a heartbeat and the same command, and the unsigned one a
        # RADIO_STATUS (which ArduPilot lets through unsigned: a radio cannot sign)
        for conn in (unsigned, forger):
            _announce(conn)
            conn.mav.command_long_send(1, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0,
                                       MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        unsigned.mav.radio_status_send(200, 190, 100, 10, 10, 0, 0)
        # THEN a STATUSTEXT reports what was refused, by reason (both arrive within one report period)
        texts = statustexts_until(good, "2 wrong key", timeout_s=2 * signing.REPORT_PERIOD_S + 2.0)
        assert texts[-1] == "Signing: refused 4 messages (2 unsigned, 2 wrong key)", texts
        # AND the client without the key hears packets that are signed (it has nothing to check them with)
        heard = recv(unsigned, "HEARTBEAT", where=lambda m: m.get_srcSystem() == 1)
        assert signing.is_signed(heard.get_msgbuf()) and not heard._signed
        # AND neither was answered: no COMMAND_ACK reached them (the vehicle answers a
        # command within one poll; the report above came after both were read)
        assert unsigned.recv_match(type="COMMAND_ACK", blocking=False) is None
        assert forger.recv_match(type="COMMAND_ACK", blocking=False) is None
        # WHEN a signed packet of the key holder is sent again, byte for byte
        request = good.mav.command_long_encode(1, 1, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               MAV.MAVLINK_MSG_ID_VFR_HUD, 500000, 0, 0, 0, 0, 0)
        good.mav.send(request)
        good.write(bytes(request.get_msgbuf()))
        # THEN the first copy is answered, the replayed one refused as an old timestamp
        assert recv(good, "COMMAND_ACK", where=lambda m: m.command == MAV.MAV_CMD_SET_MESSAGE_INTERVAL).result == 0
        statustexts_until(good, "1 old timestamp", timeout_s=2 * signing.REPORT_PERIOD_S + 2.0)
    finally:
        for conn in (good, unsigned, forger):
            conn.close()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(20.0) == 0
    # AND sitl.json keeps the counts (the RADIO_STATUS was not refused)
    rec = json.loads((record / "sitl.json").read_text())
    assert rec["signing"] == {"active": True, "setups": 0,
                              "refused": {"unsigned": 2, "wrong key": 2, "old timestamp": 1}}
    assert rec["mavlink_bad_bytes"] == 0  # refusals are not counted as junk
    log = proc.stdout.read().decode() if proc.stdout else ""
    assert "STATUSTEXT Signing: refused 5 messages (2 unsigned, 2 wrong key, 1 old timestamp)" in log


# --------------------------------------------------------------------------- SETUP_SIGNING


def test_setup_signing_turns_signing_on_and_then_must_itself_be_signed():
    # GIVEN an unsigned vehicle and a ground station
    with running_vehicle(small_config()) as server:
        host_port = server.links[0].address.split(":", 1)[1]
        gcs = mavutil.mavlink_connection("udpout:" + host_port, source_system=255, source_component=190)
        other = mavutil.mavlink_connection("udpout:" + host_port, source_system=250, source_component=190)
        try:
            _announce(gcs)
            recv(gcs, "HEARTBEAT", where=lambda m: m.get_srcSystem() == 1)
            # WHEN the ground station sends SETUP_SIGNING (unsigned: the link is not signed yet) and takes the key
            gcs.mav.setup_signing_send(1, 1, list(KEY), signing.wall_clock_timestamp())
            statustexts_until(gcs, "Signing key set")
            gcs.setup_signing(KEY, sign_outgoing=True, link_id=1)
            # THEN its commands are answered, signed
            ack = command(gcs, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert ack._signed and ack.result == MAV.MAV_RESULT_ACCEPTED
            # WHEN someone without the key tries to turn signing off with an unsigned SETUP_SIGNING
            other.mav.setup_signing_send(1, 1, [0] * 32, 0)
            # THEN it is refused and counted, and signing stays on
            statustexts_until(gcs, "1 unsigned", timeout_s=2 * signing.REPORT_PERIOD_S + 2.0)
            assert server.signing.key == KEY and server.signing.setups == 1
            # WHEN the key holder turns it off (a signed all-zero SETUP_SIGNING)
            gcs.mav.setup_signing_send(1, 1, [0] * 32, 0)
            gcs.disable_signing()  # what the vehicle says next is unsigned (read from the socket after this)
            statustexts_until(gcs, "Signing disabled")
            # THEN an unsigned client is answered again
            ack = command(other, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert not ack._signed and ack.result == MAV.MAV_RESULT_ACCEPTED
            assert server.signing.key is None
        finally:
            gcs.close()
            other.close()


# --------------------------------------------------------------------------- a whole flight signed


def test_a_signed_flight_flies_exactly_as_the_unsigned_one(fig5_first_seconds_flight, tmp_path):
    # GIVEN the first 20 s of fig 5 (into the first avoidance), flown in lockstep unsigned (the
    # suite's shared flight, tests/conftest.py) and signed
    plain_out, plain = fig5_first_seconds_flight
    signed = fly_fig5_first_seconds(tmp_path / "signed", signing_key=key_file(tmp_path))
    assert plain["problems"] == signed["problems"] == [], (plain["problems"], signed["problems"])
    assert plain["summary"]["sim_time_s"] == signed["summary"]["sim_time_s"] == FIG5_FIRST_S
    # THEN the true trajectory and every companion command are the same to the last digit
    for record in ("sitl/truth.csv", "companion/control.csv"):
        plain_rows = (plain_out / record).read_text().splitlines()
        signed_rows = (tmp_path / "signed" / record).read_text().splitlines()
        first = next((i for i, (a, b) in enumerate(zip(plain_rows, signed_rows, strict=False)) if a != b), None)
        where = None if first is None else (first, plain_rows[first], signed_rows[first])
        assert first is None and len(plain_rows) == len(signed_rows), (record, where, len(plain_rows), len(signed_rows))
    # AND it was signed, end to end, with nothing refused on either side
    vehicle = json.loads((tmp_path / "signed" / "sitl" / "sitl.json").read_text())["signing"]
    companion = json.loads((tmp_path / "signed" / "companion" / "latency.json").read_text())["signing_refused"]
    assert vehicle == {"active": True, "setups": 0, "refused": {"unsigned": 0, "wrong key": 0, "old timestamp": 0}}
    assert companion == {"unsigned": 0, "wrong key": 0, "old timestamp": 0}
    assert json.loads((plain_out / "companion" / "latency.json").read_text())["signing_refused"] is None
    log = mavutil.mavlink_connection(str(tmp_path / "signed" / "flight.tlog"))
    kinds = {True: 0, False: 0}
    while (msg := log.recv_match(type=["ATTITUDE", "SET_ATTITUDE_TARGET"])) is not None:
        kinds[signing.is_signed(msg.get_msgbuf())] += 1
    assert kinds[True] > 1000 and kinds[False] == 0, kinds


# --------------------------------------------------------------------------- companion run as a process


def test_signed_companion_believes_only_the_key_holder_and_counts_the_others(tmp_path):
    # GIVEN companion run --signing-key listening on a UDP port, and three "vehicles":
    # the key holder (ArduPilot), an unsigned impostor and one with another key (both PX4)
    port = free_port()
    log_dir = tmp_path / "companion"
    proc = subprocess.Popen(
        [sys.executable, "-m", "companion.cli", "run", str(FIG5), "--connect", f"udpin:127.0.0.1:{port}",
         "--camera", f"tcp://127.0.0.1:{free_port(socket.SOCK_STREAM)}", "--log-dir", str(log_dir),
         "--wait-vehicle", "30", "--signing-key", str(key_file(tmp_path))],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=dict(os.environ, MAVLINK20="1"))
    vehicle = _client(port, 1, KEY, component=1)
    impostor = _client(port, 7, None, component=1)
    forger = _client(port, 8, OTHER_KEY, component=1)
    requests: list = []
    texts: list[str] = []
    try:
        # WHEN all three send heartbeats (the key holder last) and the key holder answers
        # the companion's commands
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and proc.poll() is None:
            for conn, autopilot in ((impostor, MAV.MAV_AUTOPILOT_PX4), (forger, MAV.MAV_AUTOPILOT_PX4),
                                    (vehicle, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA)):
                conn.mav.heartbeat_send(MAV.MAV_TYPE_FIXED_WING, autopilot, 0, 0, MAV.MAV_STATE_ACTIVE)
            msg = vehicle.recv_match(type=["COMMAND_LONG", "STATUSTEXT"], blocking=True, timeout=0.2)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
            else:
                requests.append(msg)
                vehicle.mav.command_ack_send(msg.command, MAV.MAV_RESULT_ACCEPTED, 0, 0, msg.get_srcSystem(),
                                             msg.get_srcComponent())
            # done once the last rate was asked and the refusals reported, whichever came last
            # (the report comes about companion.signing.REPORT_PERIOD_S after the first refusal)
            asked_all = any(int(m.param1) == MAV.MAVLINK_MSG_ID_VFR_HUD for m in requests
                            if m.command == MAV.MAV_CMD_SET_MESSAGE_INTERVAL)
            if asked_all and any("Signing: refused" in t for t in texts):
                break
    finally:
        proc.send_signal(signal.SIGTERM)
        out = proc.communicate(timeout=60.0)[0].decode()
        for conn in (vehicle, impostor, forger):
            conn.close()
    # THEN the companion's commands were signed and verified with the key, and it took the
    # key holder's answers: each rate was asked once, at the configured rate (an
    # unanswered request would have been retried at half the rate)
    asked = [int(m.param1) for m in requests if m.command == MAV.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert asked == [MAV.MAVLINK_MSG_ID_ATTITUDE, MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                     MAV.MAVLINK_MSG_ID_VFR_HUD], out
    assert all(m._signed for m in requests) and vehicle.mav.signing.badsig_count == 0
    # AND the vehicle it believes is the key holder's ArduPilot, not the impostors' PX4
    events = (log_dir / "events.log").read_text()
    assert "vehicle found: ardupilot" in events, events
    # AND the others were refused and counted: in a STATUSTEXT (signed) to the key holder,
    # in events.log and latency.json
    assert any("Signing: refused" in t for t in texts), texts
    refused = json.loads((log_dir / "latency.json").read_text())["signing_refused"]
    assert refused["unsigned"] >= 1 and refused["wrong key"] >= 1 and refused["old timestamp"] == 0, refused
    assert "Signing: refused" in events, events


def test_a_link_kept_up_with_the_wall_clock_is_believed_by_a_peer_that_joins_later():
    # GIVEN a signing link that has counted messages for an hour (its timestamp an hour
    # behind the clock) and a peer that joins now, its own timestamp from the clock
    old, peer = _Conn(), _Conn()
    signing.enable(old, KEY, link_id=0, timestamp=signing.wall_clock_timestamp() - 3600 * 100_000)
    signing.enable(peer, KEY, link_id=1)

    def believed() -> bool:
        packet = MAV.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(old.mav)
        return any(m.get_type() == "HEARTBEAT" for m in peer.mav.parse_buffer(packet) or [])

    # WHEN it sends THEN the peer refuses a new stream more than a minute behind its own timestamp
    assert not believed()
    # WHEN the link keeps up with the clock THEN the peer believes it
    signing.keep_up(old.mav)
    assert believed()


class _Conn:
    """What signing.enable needs of a pymavlink connection, without a socket."""

    def __init__(self, system: int = 1):
        self.mav = MAV.MAVLink(None, system, 1)
        self.mav.robust_parsing = True

    def setup_signing(self, key, **kw):
        mavutil.mavfile.setup_signing(self, key, **kw)


def test_a_forged_packet_does_not_lock_the_genuine_sender_out():
    # GIVEN a receiver, the genuine sender, and a forger using the sender's ids and link id
    # with another key and a timestamp an hour ahead
    receiver, genuine, forger = _Conn(system=9), _Conn(), _Conn()
    signing.enable(receiver, KEY, link_id=0)
    signing.enable(genuine, KEY, link_id=3)
    signing.enable(forger, OTHER_KEY, link_id=3, timestamp=signing.wall_clock_timestamp() + 3600 * 100_000)
    refusals = signing.Refusals()

    def heard(conn) -> list[str]:
        packet = MAV.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(conn.mav)
        msgs = receiver.mav.parse_buffer(packet) or []
        return [m.get_type() for m in msgs if not refusals.refused(m, KEY)]

    # WHEN the genuine sender, the forger, then the genuine sender again send a heartbeat
    # THEN both genuine ones are believed, the forgery refused as a wrong key (the
    # signature is checked before the stream's timestamp is recorded, as the C library does)
    assert heard(genuine) == ["HEARTBEAT"]
    assert heard(forger) == []
    assert heard(genuine) == ["HEARTBEAT"]
    assert refusals.as_dict() == {"unsigned": 0, "wrong key": 1, "old timestamp": 0}
