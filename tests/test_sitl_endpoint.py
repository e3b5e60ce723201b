"""The SITL's MAVLink endpoint as a place to add protocols, and its own UDP reader.

Real UDP on 127.0.0.1 and a real pymavlink client; the expected bytes and counts come
from the MAVLink 2 framing (a HEARTBEAT packet is 21 bytes: 10 header, 9 payload, 2 CRC).
"""

from __future__ import annotations

import socket
import threading
import time

import pytest

from sitl.mav.commands import Reply
from sitl.mav.link import Link
from sitl.vehicle import ServeOptions, VehicleServer
from tests.mavlink_support import MAV, client_for, command, recv, small_config


class NoLogs:
    """A stand-in protocol the SITL lacks: answers LOG_REQUEST_LIST with a LOG_ENTRY of no logs."""

    messages = ("LOG_REQUEST_LIST",)

    def __init__(self, endpoint):
        self.endpoint = endpoint
        self.asked = 0

    def handle(self, link, msg) -> None:
        self.asked += 1
        self.endpoint.send(link, MAV.MAVLink_log_entry_message(0, 0, 0, 0, 0))


def test_a_registered_service_and_command_handler_answer_a_real_client():
    # GIVEN a vehicle with one more service and one more command handler, registered before it runs
    server = VehicleServer(small_config(), ServeOptions(links=["udpin:127.0.0.1:0"], camera_port=None,
                                                        mjpeg_port=None, speedup=10), log=lambda text: None)
    service = server.endpoint.register(NoLogs(server.endpoint))
    server.endpoint.commands.register(MAV.MAV_CMD_DO_SET_SERVO, lambda link, msg: Reply(
        MAV.MAV_RESULT_DENIED if msg.param2 <= 0 else MAV.MAV_RESULT_ACCEPTED))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        conn = client_for(server)
        # WHEN a client asks for the log list THEN the service answers it
        conn.mav.log_request_list_send(1, 1, 0, 0xFFFF)
        assert recv(conn, "LOG_ENTRY").num_logs == 0
        assert service.asked == 1
        # AND the command handler answers its command, by the value the client sent
        assert command(conn, MAV.MAV_CMD_DO_SET_SERVO, 1, 1500.0).result == MAV.MAV_RESULT_ACCEPTED
        assert command(conn, MAV.MAV_CMD_DO_SET_SERVO, 1, -1.0).result == MAV.MAV_RESULT_DENIED
        # AND a message type can have one service only: a second one is refused at once
        with pytest.raises(ValueError, match="LOG_REQUEST_LIST is already answered by NoLogs"):
            server.endpoint.register(NoLogs(server.endpoint))
    finally:
        server.stop("test over")
        thread.join(10.0)
    assert not thread.is_alive()


def heartbeat_bytes(seq: int) -> bytes:
    mav = MAV.MAVLink(None, 255, 190)
    mav.seq = seq
    return MAV.MAVLink_heartbeat_message(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(mav)


def receive_until(link: Link, n: int, timeout_s: float = 5.0) -> list:
    got: list = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        got += list(link.receive(100))
        time.sleep(0.01)
    return got


def test_a_truncated_packet_is_dropped_with_its_datagram_and_the_next_datagram_is_whole():
    link = Link("udpin:127.0.0.1:0")
    port = int(link.address.rsplit(":", 1)[1])
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        whole = heartbeat_bytes(1)
        assert len(whole) == 21  # MAVLink 2 HEARTBEAT: 10 header + 9 payload + 2 CRC
        # GIVEN a datagram that ends 8 bytes into a packet, then a datagram with a whole one
        sender.sendto(whole[:8], ("127.0.0.1", port))
        sender.sendto(heartbeat_bytes(2), ("127.0.0.1", port))
        # THEN the second packet is read, and exactly the 8 stray bytes are counted as bad
        got = receive_until(link, 1)
        assert [(m.get_type(), m.get_seq()) for m in got] == [("HEARTBEAT", 2)]
        assert link.bad_bytes == 8
        # AND random junk on its own is counted, never yielded
        sender.sendto(b"\x00junk\xff" * 3, ("127.0.0.1", port))
        sender.sendto(heartbeat_bytes(3), ("127.0.0.1", port))
        got = receive_until(link, 1)
        assert [m.get_seq() for m in got] == [3]
        assert link.bad_bytes == 8 + 18
    finally:
        sender.close()
        link.close()
