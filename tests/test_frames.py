"""The frame stream's client as the SITL reads it (sitl.frames.FrameClient), over a real
socket pair: GRANT records however the bytes arrive, anything else refused."""

import socket

import pytest

from companion.link import framing
from sitl.frames import ClientClosed, FrameClient


@pytest.fixture
def pair():
    sitl_end, companion_end = socket.socketpair()
    sitl_end.setblocking(False)
    yield FrameClient(sitl_end), companion_end
    sitl_end.close()
    companion_end.close()


def test_grants_split_anywhere_are_read_whole_and_in_order(pair):
    client, companion = pair
    # GIVEN two GRANTs sent as three pieces: the first whole plus half the second, then the rest
    records = framing.grant_record(20_000, 3) + framing.grant_record(40_000, 5)
    cut = len(records) * 3 // 4
    # WHEN the SITL reads after each piece
    companion.sendall(records[:cut])
    first = client.receive()
    companion.sendall(records[cut:])
    second = client.receive()
    # THEN each GRANT comes out once it is whole: (until_us, targets_sent), oldest first
    assert first == [(20_000, 3)]
    assert second == [(40_000, 5)]
    # AND with nothing more sent a read gives nothing (the socket would block)
    assert client.receive() == []


def test_a_record_other_than_grant_is_a_framing_error(pair):
    client, companion = pair
    # GIVEN a client that sends a SYNC (the SITL's record, never the client's)
    companion.sendall(framing.sync_record(1_000))
    # WHEN it is read, THEN it is refused, naming what came
    with pytest.raises(framing.FramingError, match="SYNC record"):
        client.receive()


def test_a_closed_client_says_so(pair):
    client, companion = pair
    companion.shutdown(socket.SHUT_WR)
    with pytest.raises(ClientClosed, match="closed by the client"):
        client.receive()


def test_queued_bytes_go_out_and_pending_says_when_all_have(pair):
    client, companion = pair
    # GIVEN a SYNC and an empty piece queued
    client.queue([framing.sync_record(7_000), b""])
    assert client.pending
    # WHEN flushed, THEN the peer reads the SYNC whole and nothing is left
    client.flush()
    assert not client.pending
    data = companion.recv(framing.HEADER.size)
    header = framing.unpack_header(data)
    assert header.kind is framing.Kind.SYNC and header.time_us == 7_000 and header.length == 0


def test_pieces_larger_than_the_socket_takes_go_out_whole_and_in_order(pair):
    client, companion = pair
    # GIVEN a frame's pieces (header, meta, image of 1 MB) and a SYNC queued, more than the socket buffer holds
    image = bytes(range(256)) * 4096
    pieces = framing.frame_record(3, 9_000, 1024, 341, framing.Encoding.BGR8, image[: 1024 * 341 * 3])
    client.queue([*pieces, framing.sync_record(9_000)])
    expected = b"".join(bytes(p) for p in pieces) + framing.sync_record(9_000)
    # WHEN flushed as the peer reads (each flush sends what the socket takes)
    received = bytearray()
    companion.settimeout(5.0)
    for _ in range(10_000):
        client.flush()
        if not client.pending and len(received) == len(expected):
            break
        received += companion.recv(1 << 16)
    # THEN the peer got every byte, in order, and nothing is left queued
    assert bytes(received) == expected
    assert not client.pending
