"""The SITL frame stream as a camera source: ``--camera tcp://HOST:PORT``.

A client of ``sitl serve``'s frame server (wire format: companion.link.framing). It
yields :class:`companion.messages.Frame` (an image with its capture time on the vehicle clock) and, in
lockstep, :class:`Sync` (the SITL is paused at that vehicle time and waits for
:meth:`FrameStreamSource.grant`).

It never gives up and never raises on bad input: if the server is not there yet it
retries; if the stream breaks mid-record it says so and reconnects; if a record is
malformed (random bytes, a truncated or inconsistent frame) it says what was wrong,
skips to the next record magic and goes on.
"""

from __future__ import annotations

import asyncio
import collections
import time
from dataclasses import dataclass
from urllib.parse import urlsplit

import cv2
import numpy as np

from companion.link import framing
from companion.messages import Frame

RECONNECT_S = 0.5
STAGE_BYTES = 1 << 16
"""What one read takes while a record's header is awaited (the header, and what follows it)."""
PAUSE_BYTES = 1 << 17
"""Reading pauses while more than this waits to be taken (one frame, as a camera driver
with one buffer: outside lockstep the SITL then drops frames rather than queue them)."""


@dataclass(frozen=True, slots=True)
class Sync:
    """Lockstep: the SITL is paused at ``time_s`` until it gets a GRANT; the newest
    telemetry sent before it is stamped ``telemetry_s`` (``time_s`` from the SITL itself,
    older through a link that delays it: companion.link.framing)."""

    time_s: float
    telemetry_s: float


def parse_camera_url(url: str) -> tuple[str, int]:
    """``tcp://HOST:PORT`` -> (host, port). Raises ValueError with the accepted form."""
    parts = urlsplit(url)
    if parts.scheme != "tcp" or not parts.hostname or parts.port is None:
        raise ValueError(f"camera URL {url!r}: the SITL frame stream is tcp://HOST:PORT, e.g. tcp://127.0.0.1:5600")
    return parts.hostname, parts.port


class StreamBroke(Exception):
    """The frame stream ended mid-record, or the connection failed."""


class RecordReader(asyncio.BufferedProtocol):
    """The frame stream's records, read by the event loop's transport straight into each
    record's own buffer: one copy, kernel to image (a 640 x 480 BGR frame is 0.9 MB, 30
    per simulated second; a StreamReader copies each four more times).

    :meth:`next` gives (header, payload) of each whole record in order, or the
    :class:`companion.link.framing.FramingError` of a header that did not decode, after
    which the bytes up to the next record magic are skipped. Pure apart from the
    transport it is given (tests drive :meth:`get_buffer` / :meth:`buffer_updated`).
    """

    def __init__(self) -> None:
        self._stage = bytearray(STAGE_BYTES)
        self._staged = 0
        self._header: framing.Header | None = None
        self._body: np.ndarray | None = None
        """The payload being filled (the current record's), or None between records."""
        self._got = 0
        self._items: collections.deque[tuple[framing.Header, np.ndarray] | framing.FramingError] = (
            collections.deque())
        self._queued_bytes = 0
        self._transport: asyncio.Transport | None = None
        self._paused = False
        self._waiter: asyncio.Future | None = None
        self._ended = False
        self._broke: str | None = None
        """Why the stream broke (None: it ended cleanly, between records, or has not ended)."""

    # -- the transport's side ----------------------------------------------------------

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport), "a stream transport (TCP)"
        self._transport = transport

    def get_buffer(self, sizehint: int) -> memoryview:
        if self._body is not None:
            return self._body.data[self._got:]
        return memoryview(self._stage)[self._staged:]

    def buffer_updated(self, nbytes: int) -> None:
        if self._body is not None:
            self._got += nbytes
            if self._got == len(self._body):
                assert self._header is not None
                self._push((self._header, self._body))
                self._header, self._body = None, None
            return
        self._staged += nbytes
        self._split()

    def eof_received(self) -> bool:
        return False  # the transport closes; connection_lost follows

    def connection_lost(self, exc: Exception | None) -> None:
        self._ended = True
        if exc is not None:
            self._broke = f"{type(exc).__name__}: {exc}"
        elif self._body is not None or self._staged:
            self._broke = "closed mid-record"
        self._wake()

    # -- the reader's side -------------------------------------------------------------

    async def next(self) -> tuple[framing.Header, np.ndarray] | framing.FramingError | None:
        """The next record (or a header's error); None once the stream has ended
        cleanly. Raises :class:`StreamBroke` if it broke mid-record."""
        while not self._items:
            if self._ended:
                if self._broke is not None:
                    raise StreamBroke(self._broke)
                return None
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None
        item = self._items.popleft()
        if not isinstance(item, framing.FramingError):
            self._queued_bytes -= item[1].size
        if self._paused and self._queued_bytes <= PAUSE_BYTES and self._transport is not None:
            self._paused = False
            self._transport.resume_reading()
        return item

    # -- inside ------------------------------------------------------------------------

    def _split(self) -> None:
        """Whole records out of the staged bytes; a longer payload is then read into its own buffer."""
        stage, n, pos = self._stage, self._staged, 0
        size = framing.HEADER.size
        while n - pos >= size:
            try:
                header = framing.unpack_header(bytes(stage[pos:pos + size]))
                if header.kind is framing.Kind.GRANT:
                    raise framing.FramingError("a GRANT record (the SITL sends FRAME and SYNC)")
            except framing.FramingError as err:
                self._push(err)
                at = stage.find(framing.MAGIC, pos + 1, n)
                pos = at if at >= 0 else max(pos + 1, n - (len(framing.MAGIC) - 1))  # a magic may straddle reads
                continue
            pos += size
            body = np.empty(header.length, np.uint8)
            take = min(header.length, n - pos)
            body[:take] = np.frombuffer(stage, np.uint8, take, pos)
            pos += take
            if take < header.length:  # the rest of it straight from the socket
                self._header, self._body, self._got = header, body, take
                break
            self._push((header, body))
        rest = n - pos
        stage[:rest] = stage[pos:n]
        self._staged = rest

    def _push(self, item: tuple[framing.Header, np.ndarray] | framing.FramingError) -> None:
        self._items.append(item)
        if not isinstance(item, framing.FramingError):
            self._queued_bytes += item[1].size
        if not self._paused and self._queued_bytes > PAUSE_BYTES and self._transport is not None:
            self._paused = True
            self._transport.pause_reading()
        self._wake()

    def _wake(self) -> None:
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)


class FrameStreamSource:
    """Reads the SITL frame stream; see the module docstring."""

    def __init__(self, url: str, log=print):
        self.url = url
        self.host, self.port = parse_camera_url(url)
        self._log = log
        self._transport: asyncio.WriteTransport | None = None
        self.connected = False
        self.errors = 0
        """Malformed records and broken connections seen so far."""

    async def records(self):
        """Frames and Syncs, forever (reconnecting as needed)."""
        announced = False
        loop = asyncio.get_running_loop()
        while True:
            try:
                transport, reader = await loop.create_connection(RecordReader, self.host, self.port)
            except OSError as err:
                if not announced:
                    self._log(f"camera: waiting for {self.url} ({err.strerror or err})")
                    announced = True
                await asyncio.sleep(RECONNECT_S)
                continue
            announced = False
            self._transport = transport
            self.connected = True
            self._log(f"camera: connected to {self.url}")
            try:
                async for item in self._read(reader):
                    yield item
                self._log("camera: the stream closed")
            except StreamBroke as err:
                self.errors += 1
                self._log(f"camera: the stream broke ({err}); reconnecting")
            finally:
                self.connected = False
                self._transport = None
                transport.close()
            await asyncio.sleep(RECONNECT_S)

    async def _read(self, reader: RecordReader):
        while True:
            item = await reader.next()
            if item is None:
                return
            if isinstance(item, framing.FramingError):
                self._malformed(item)
                continue
            header, payload = item
            if header.kind is framing.Kind.SYNC:
                try:
                    telemetry_us = framing.unpack_sync(header, bytes(payload))  # 0 or 8 bytes
                except framing.FramingError as err:
                    self._malformed(err)
                    telemetry_us = header.time_us
                yield Sync(header.time_us * 1e-6, telemetry_us * 1e-6)
                continue
            try:
                image = self._decode(header, payload)
            except framing.FramingError as err:
                self._malformed(err)
                continue
            yield Frame(image, header.time_us * 1e-6, header.seq, time.perf_counter())

    @staticmethod
    def _decode(header: framing.Header, payload: np.ndarray) -> np.ndarray:
        meta = framing.unpack_frame_meta(header.length, payload[: framing.FRAME_META.size].tobytes())
        data = payload[framing.FRAME_META.size:]
        if meta.encoding is framing.Encoding.BGR8:
            return data.reshape(meta.height, meta.width, 3)
        image = cv2.imdecode(data, cv2.IMREAD_COLOR)
        if image is None or image.shape[:2] != (meta.height, meta.width):
            raise framing.FramingError(f"JPEG frame does not decode to {meta.width}x{meta.height}")
        return image

    def _malformed(self, err: framing.FramingError) -> None:
        self.errors += 1
        if self.errors <= 10 or self.errors % 100 == 0:
            self._log(f"camera: malformed record skipped: {err} ({self.errors} so far)")

    async def grant(self, until_s: float, targets_sent: int) -> None:
        """Lockstep: let the SITL run until ``until_s`` (vehicle time)."""
        if self._transport is not None and not self._transport.is_closing():
            self._transport.write(framing.grant_record(int(round(until_s * 1e6)), targets_sent))

    async def close(self) -> None:
        if self._transport is not None:
            self._transport.close()


class ThreadedSource:
    """Any blocking :class:`companion.vision.sources.FrameSource` (a
    ``VideoCaptureSource``: camera device, video file, RTSP/HTTP stream) with the
    asynchronous interface of :class:`FrameStreamSource`: ``read()`` runs in a worker
    thread, one frame at a time. No lockstep (only the SITL stream pauses for answers).
    When the source ends, :meth:`records` ends: the app then sees stale frames.
    """

    def __init__(self, source, name: str, log=print):
        self._source = source
        self.name = name
        self._log = log

    async def records(self):
        while True:
            frame = await asyncio.to_thread(self._source.read)
            if frame is None:
                self._log(f"camera: {self.name} has no more frames")
                return
            yield frame

    async def grant(self, until_s: float, targets_sent: int) -> None:
        """Nothing to grant: a real camera does not wait."""

    async def close(self) -> None:
        await asyncio.to_thread(self._source.close)
