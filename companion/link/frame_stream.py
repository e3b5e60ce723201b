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
import time
from dataclasses import dataclass
from urllib.parse import urlsplit

import cv2
import numpy as np

from companion.link import framing
from companion.messages import Frame

RECONNECT_S = 0.5
READ_CHUNK = 1 << 20


@dataclass(frozen=True, slots=True)
class Sync:
    """Lockstep: the SITL is paused at ``time_s`` until it gets a GRANT."""

    time_s: float


def parse_camera_url(url: str) -> tuple[str, int]:
    """``tcp://HOST:PORT`` -> (host, port). Raises ValueError with the accepted form."""
    parts = urlsplit(url)
    if parts.scheme != "tcp" or not parts.hostname or parts.port is None:
        raise ValueError(f"camera URL {url!r}: the SITL frame stream is tcp://HOST:PORT, e.g. tcp://127.0.0.1:5600")
    return parts.hostname, parts.port


class FrameStreamSource:
    """Reads the SITL frame stream; see the module docstring."""

    def __init__(self, url: str, log=print):
        self.url = url
        self.host, self.port = parse_camera_url(url)
        self._log = log
        self._writer: asyncio.StreamWriter | None = None
        self.connected = False
        self.errors = 0
        """Malformed records and broken connections seen so far."""

    async def records(self):
        """Frames and Syncs, forever (reconnecting as needed)."""
        announced = False
        while True:
            try:
                reader, writer = await asyncio.open_connection(self.host, self.port)
            except OSError as err:
                if not announced:
                    self._log(f"camera: waiting for {self.url} ({err.strerror or err})")
                    announced = True
                await asyncio.sleep(RECONNECT_S)
                continue
            announced = False
            self._writer = writer
            self.connected = True
            self._log(f"camera: connected to {self.url}")
            try:
                async for item in self._read(reader):
                    yield item
                self._log("camera: the stream closed")
            except (asyncio.IncompleteReadError, ConnectionError) as err:
                self.errors += 1
                self._log(f"camera: the stream broke mid-record ({type(err).__name__}); reconnecting")
            finally:
                self.connected = False
                self._writer = None
                writer.close()
            await asyncio.sleep(RECONNECT_S)

    async def _read(self, reader: asyncio.StreamReader):
        buf = bytearray()
        while True:
            while len(buf) < framing.HEADER.size:
                chunk = await reader.read(READ_CHUNK)
                if not chunk:
                    if buf:
                        raise asyncio.IncompleteReadError(bytes(buf), None)
                    return
                buf += chunk
            try:
                header = framing.unpack_header(bytes(buf[: framing.HEADER.size]))
                if header.kind is framing.Kind.GRANT:
                    raise framing.FramingError("a GRANT record (the SITL sends FRAME and SYNC)")
            except framing.FramingError as err:
                self._malformed(err)
                self._resync(buf)
                continue
            del buf[: framing.HEADER.size]
            if len(buf) < header.length:
                buf += await reader.readexactly(header.length - len(buf))
            payload = bytes(buf[: header.length])
            del buf[: header.length]
            if header.kind is framing.Kind.SYNC:
                yield Sync(header.time_us * 1e-6)
                continue
            try:
                image = self._decode(header, payload)
            except framing.FramingError as err:
                self._malformed(err)
                continue
            yield Frame(image, header.time_us * 1e-6, header.seq, time.perf_counter())

    @staticmethod
    def _decode(header: framing.Header, payload: bytes) -> np.ndarray:
        meta = framing.unpack_frame_meta(header.length, payload[: framing.FRAME_META.size])
        data = payload[framing.FRAME_META.size:]
        if meta.encoding is framing.Encoding.BGR8:
            return np.frombuffer(data, np.uint8).reshape(meta.height, meta.width, 3)
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if image is None or image.shape[:2] != (meta.height, meta.width):
            raise framing.FramingError(f"JPEG frame does not decode to {meta.width}x{meta.height}")
        return image

    def _malformed(self, err: framing.FramingError) -> None:
        self.errors += 1
        if self.errors <= 10 or self.errors % 100 == 0:
            self._log(f"camera: malformed record skipped: {err} ({self.errors} so far)")

    @staticmethod
    def _resync(buf: bytearray) -> None:
        """Drop bytes up to the next record magic (after the current position)."""
        at = buf.find(framing.MAGIC, 1)
        if at < 0:
            keep = len(framing.MAGIC) - 1  # a magic may straddle the next read
            del buf[: max(0, len(buf) - keep)]
        else:
            del buf[:at]

    async def grant(self, until_s: float, targets_sent: int) -> None:
        """Lockstep: let the SITL run until ``until_s`` (vehicle time)."""
        writer = self._writer
        if writer is None:
            return
        writer.write(framing.grant_record(int(round(until_s * 1e6)), targets_sent))
        try:
            await writer.drain()
        except ConnectionError:
            pass

    async def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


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
