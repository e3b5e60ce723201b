"""The companion's frame-stream reader (companion.link.frame_stream): records read straight
into their own buffers, whatever the reads' sizes, with bad bytes skipped to the next record."""

from __future__ import annotations

import asyncio
import random

import numpy as np
import pytest

from companion.link import framing
from companion.link.frame_stream import PAUSE_BYTES, FrameStreamSource, RecordReader, StreamBroke, Sync


class FakeTransport(asyncio.Transport):
    """What RecordReader asks of its transport: pause and resume reading."""

    def __init__(self) -> None:
        super().__init__()
        self.paused = False
        self.pauses = 0

    def pause_reading(self) -> None:
        self.paused = True
        self.pauses += 1

    def resume_reading(self) -> None:
        self.paused = False


def feed(reader: RecordReader, data: bytes, chunks: list[int]) -> None:
    """As the event loop's transport does: each read fills at most what get_buffer offers."""
    pos, sizes = 0, iter(chunks)
    while pos < len(data):
        buf = reader.get_buffer(-1)
        n = min(len(buf), len(data) - pos, next(sizes, len(data)))
        buf[:n] = data[pos:pos + n]
        reader.buffer_updated(n)
        pos += n


def frame_bytes(seq: int, t_us: int, image: np.ndarray) -> bytes:
    h, w = image.shape[:2]
    return b"".join(bytes(p) for p in framing.frame_record(seq, t_us, w, h, framing.Encoding.BGR8,
                                                               image.reshape(-1).data))


def drain(reader: RecordReader) -> list:
    async def take():
        items = []
        while True:
            try:
                item = await asyncio.wait_for(reader.next(), 0.05)
            except TimeoutError:
                return items
            except StreamBroke as err:
                return [*items, err]
            if item is None:
                return [*items, None]
            items.append(item)
    return asyncio.run(take())


@pytest.mark.parametrize("split", ["one read", "byte by byte", "random"])
def test_records_split_anywhere_come_out_whole_and_in_order(split):
    # GIVEN a frame, a SYNC and a second frame on the wire
    rng = np.random.default_rng(5)
    a = rng.integers(0, 256, (48, 64, 3), np.uint8)
    b = rng.integers(0, 256, (48, 64, 3), np.uint8)
    data = frame_bytes(0, 1_000, a) + framing.sync_record(2_000) + frame_bytes(1, 3_000, b)
    chunks = {"one read": [len(data)], "byte by byte": [1] * len(data),
              "random": [random.Random(3).randint(1, 5000) for _ in range(len(data))]}[split]
    reader = RecordReader()
    reader.connection_made(FakeTransport())
    # WHEN it arrives in reads of those sizes
    feed(reader, data, chunks)
    items = drain(reader)
    # THEN the three records come out whole, in order, with their payloads to the byte
    kinds = [h.kind for h, _ in items]
    assert kinds == [framing.Kind.FRAME, framing.Kind.SYNC, framing.Kind.FRAME]
    assert [h.time_us for h, _ in items] == [1_000, 2_000, 3_000]
    meta = framing.FRAME_META.size
    assert items[0][1][meta:].tobytes() == a.tobytes()
    assert items[1][1].size == 0
    assert items[2][1][meta:].tobytes() == b.tobytes()


def test_garbage_and_a_grant_are_errors_and_the_next_record_is_read():
    # GIVEN random bytes (without the magic), then a GRANT (the SITL never sends one), then a SYNC
    garbage = bytes(random.Random(1).getrandbits(8) for _ in range(300)).replace(framing.MAGIC, b"xxxx")
    data = garbage + framing.grant_record(5, 1) + framing.sync_record(7_000)
    reader = RecordReader()
    reader.connection_made(FakeTransport())
    # WHEN read in small pieces
    feed(reader, data, [17] * len(data))
    items = drain(reader)
    # THEN each bad header is one FramingError, and the SYNC after them is read
    errors = [i for i in items if isinstance(i, framing.FramingError)]
    records = [i for i in items if not isinstance(i, framing.FramingError)]
    assert errors and any("GRANT" in str(e) for e in errors)
    assert [(h.kind, h.time_us) for h, _ in records] == [(framing.Kind.SYNC, 7_000)]


def test_a_stream_cut_mid_record_broke_and_one_cut_between_records_ended():
    # GIVEN a SYNC, then half a frame, and the connection closes
    image = np.zeros((10, 10, 3), np.uint8)
    whole = framing.sync_record(1) + frame_bytes(0, 2, image)
    cut = RecordReader()
    cut.connection_made(FakeTransport())
    feed(cut, whole[:-50], [len(whole)])
    cut.connection_lost(None)
    # THEN the SYNC is read, then the stream is said broken
    items = drain(cut)
    assert items[0][0].kind is framing.Kind.SYNC and isinstance(items[1], StreamBroke)
    # AND GIVEN the whole of both records before the close: both are read, then the end (None)
    clean = RecordReader()
    clean.connection_made(FakeTransport())
    feed(clean, whole, [len(whole)])
    clean.connection_lost(None)
    items = drain(clean)
    assert [i[0].kind for i in items[:2]] == [framing.Kind.SYNC, framing.Kind.FRAME] and items[2] is None


def test_reading_pauses_while_a_frame_waits_and_resumes_once_it_is_taken():
    # GIVEN a frame larger than the pause threshold, read and not yet taken
    side = int((PAUSE_BYTES / 3) ** 0.5) + 8
    image = np.ones((side, side, 3), np.uint8)
    transport = FakeTransport()
    reader = RecordReader()
    reader.connection_made(transport)
    feed(reader, frame_bytes(0, 1, image) + framing.sync_record(2), [1 << 20])
    # THEN reading is paused (outside lockstep the SITL drops frames rather than queue them)
    assert transport.paused
    # WHEN the frame is taken
    asyncio.run(reader.next())
    # THEN reading resumes (only a SYNC is left)
    assert not transport.paused and transport.pauses == 1


def test_the_source_reads_frames_and_syncs_from_a_server_and_sends_grants():
    # GIVEN a frame server on 127.0.0.1 that sends a frame, junk and a SYNC, then reads a GRANT
    image = np.random.default_rng(2).integers(0, 256, (240, 320, 3), np.uint8)
    grants: list[bytes] = []

    async def main():
        async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            writer.write(frame_bytes(4, 40_000, image) + b"junk!" + framing.sync_record(50_000))
            await writer.drain()
            grants.append(await reader.readexactly(framing.HEADER.size + framing.GRANT_PAYLOAD.size))
            writer.close()

        server = await asyncio.start_server(serve, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        logs: list[str] = []
        source = FrameStreamSource(f"tcp://127.0.0.1:{port}", log=logs.append)
        items = []
        async with server:
            async for item in source.records():
                items.append(item)
                if isinstance(item, Sync):
                    await source.grant(0.06, 3)
                    break
            await source.close()
        return items, logs, source.errors

    items, logs, errors = asyncio.run(asyncio.wait_for(main(), 10.0))
    # THEN the frame arrives whole, the junk is one malformed record, the SYNC its time
    frame, sync = items
    assert frame.seq == 4 and frame.time_s == pytest.approx(0.04) and np.array_equal(frame.image, image)
    assert isinstance(sync, Sync) and sync.time_s == pytest.approx(0.05)
    assert errors == 1 and any("malformed record skipped" in line for line in logs)
    # AND the GRANT the server read says until 60 ms with 3 targets sent
    header = framing.unpack_header(grants[0][: framing.HEADER.size])
    assert header.kind is framing.Kind.GRANT and header.time_us == 60_000
    assert framing.unpack_grant(grants[0][framing.HEADER.size:]) == 3
