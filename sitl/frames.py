"""The SITL's camera outputs: the frame stream to the companion and an MJPEG view.

Frame stream (``sitl serve --camera-port``, default 5600; a TCP server on 127.0.0.1)
    One client at a time, the companion (``companion run --camera
    tcp://127.0.0.1:5600``). Each rendered frame goes out as a FRAME record, raw BGR8
    with its capture time on the vehicle clock; the wire format, and the SYNC / GRANT
    records of lockstep, are documented in :mod:`companion.link.framing` (one
    definition, used by both ends). Outside lockstep the stream never holds the
    vehicle back: if the previous frame has not left the socket yet, the new one is
    dropped and counted (the freshest frame wins, as with a real camera driver). A
    second client is refused while one is connected; a client that sends anything but
    well-formed GRANT records is disconnected with a message saying what it sent.

MJPEG view (``sitl serve --mjpeg-port``, default 8090; HTTP on 127.0.0.1)
    ``http://127.0.0.1:8090/`` in a browser shows the camera live, with the vehicle
    time, mode and sequence number drawn on it; ``/stream.mjpg`` is the bare
    ``multipart/x-mixed-replace`` stream and ``/frame.jpg`` the latest frame. Frames
    are JPEG-encoded in the HTTP threads, at most :data:`MJPEG_MAX_FPS` per viewer, and
    only while someone watches.
"""

from __future__ import annotations

import collections
import http.server
import itertools
import math
import select
import socket
import threading
import time

import cv2
import numpy as np

from companion.link import framing

DEFAULT_CAMERA_PORT = 5600
DEFAULT_MJPEG_PORT = 8090
MJPEG_MAX_FPS = 15.0
STILL_WAIT_S = 2.0
"""/frame.jpg waits this long for a frame when none was being rendered."""
STILL_WATCH_S = 5.0
"""After a /frame.jpg request, frames are rendered for the view this long."""
SENDMSG_PIECES = 64
"""At most this many queued pieces per sendmsg (well under the system's IOV_MAX)."""
BLOCKING_SEND_TIMEOUT_S = 10.0
"""Lockstep: a client that does not take a frame within this long is dropped."""


class ClientClosed(Exception):
    """The frame-stream client closed its end."""


class FrameClient:
    """The one connected client of the frame stream: its socket, the bytes queued to it
    and the GRANT records read from it. Every failure is raised (OSError,
    :class:`ClientClosed`, framing.FramingError) for the server to drop the client."""

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self._out: collections.deque[memoryview] = collections.deque()
        self._in = bytearray()

    @property
    def pending(self) -> bool:
        """Bytes are still waiting to go out."""
        return bool(self._out)

    def receive(self) -> list[tuple[int, int]]:
        """Read what has arrived; the (until_us, targets_sent) of each whole GRANT in it."""
        try:
            data = self.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return []
        if not data:
            raise ClientClosed("closed by the client")
        self._in += data
        grants = []
        while len(self._in) >= framing.HEADER.size:
            header = framing.unpack_header(bytes(self._in[: framing.HEADER.size]))
            if header.kind is not framing.Kind.GRANT:
                raise framing.FramingError(f"a {header.kind.name} record (clients send GRANT only)")
            end = framing.HEADER.size + header.length
            if len(self._in) < end:
                break
            targets = framing.unpack_grant(bytes(self._in[framing.HEADER.size:end]))
            del self._in[:end]
            grants.append((header.time_us, targets))
        return grants

    def queue(self, pieces: list[bytes | memoryview]) -> None:
        for p in pieces:
            if len(p):
                self._out.append(memoryview(p))

    def flush(self) -> None:
        """Send what the socket takes now: every queued piece in one sendmsg (a frame's
        header, meta and image leave as one write, not three segments to wake the
        reader for)."""
        out = self._out
        while out:
            try:
                n = self.sock.sendmsg(list(itertools.islice(out, SENDMSG_PIECES)))
            except (BlockingIOError, InterruptedError):
                return
            if n == 0:
                return
            while n and n >= len(out[0]):
                n -= len(out.popleft())
            if n:
                out[0] = out[0][n:]


class FrameServer:
    """The frame stream's TCP server side (non-blocking; driven by the SITL's loop): the
    listening socket, at most one :class:`FrameClient`, the GRANTs it sent, and when a
    frame goes out or is dropped. Any error on the client drops it and all of its state
    (:meth:`drop`); the record formats are companion.link.framing's, the pacing that
    reads the GRANTs is sitl.clock's."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_CAMERA_PORT, log=print):
        self._log = log
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listen.bind((host, port))
        self._listen.listen(4)
        self._listen.setblocking(False)
        self.host, self.port = self._listen.getsockname()[:2]
        self._client: FrameClient | None = None
        self.grants: collections.deque[tuple[int, int]] = collections.deque()
        """(until_us, targets_sent) of GRANT records received, oldest first."""
        self.frames_sent = 0
        self.frames_dropped = 0
        self.connections = 0
        """How many clients have connected so far (the SITL re-syncs on a new one)."""

    @property
    def connected(self) -> bool:
        return self._client is not None

    def read_fds(self) -> list[socket.socket]:
        return [self._listen] + ([self._client.sock] if self._client is not None else [])

    def write_fds(self) -> list[socket.socket]:
        return [self._client.sock] if self._client is not None and self._client.pending else []

    def handle_readable(self, sock: socket.socket) -> None:
        if sock is self._listen:
            self._accept()
        elif self._client is not None and sock is self._client.sock:
            try:
                self.grants.extend(self._client.receive())
            except framing.FramingError as err:
                self.drop(f"protocol error: {err}")
            except (OSError, ClientClosed) as err:
                self.drop(str(err))

    def handle_writable(self) -> None:
        self._flush()

    def _accept(self) -> None:
        try:
            conn, addr = self._listen.accept()
        except BlockingIOError:
            return
        if self._client is not None:
            self._log(f"camera: refused a second client from {addr[0]}:{addr[1]} (one is connected)")
            conn.close()
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._client = FrameClient(conn)
        self.grants.clear()
        self.connections += 1
        self._log(f"camera: client connected from {addr[0]}:{addr[1]}")

    def drop(self, why: str) -> None:
        if self._client is None:
            return
        self._log(f"camera: client disconnected: {why}")
        try:
            self._client.sock.close()
        finally:
            self._client = None
            self.grants.clear()

    def _flush(self) -> None:
        if self._client is not None:
            try:
                self._client.flush()
            except OSError as err:
                self.drop(str(err))

    def _flush_blocking(self) -> None:
        deadline = time.monotonic() + BLOCKING_SEND_TIMEOUT_S
        while self._client is not None and self._client.pending:
            left = deadline - time.monotonic()
            if left <= 0:
                self.drop(f"did not read a frame within {BLOCKING_SEND_TIMEOUT_S:g} s")
                return
            select.select([], [self._client.sock], [], min(left, 0.5))
            self._flush()

    def _queue(self, pieces: list[bytes | memoryview]) -> None:
        assert self._client is not None
        self._client.queue(pieces)
        self._flush()

    def send_frame(self, seq: int, time_us: int, image: np.ndarray, lockstep: bool) -> bool:
        """Send one BGR8 frame. Outside lockstep a frame is dropped (False) while the
        previous one is still going out; in lockstep it is always delivered."""
        if self._client is None:
            return False
        if self._client.pending and not lockstep:
            self.frames_dropped += 1
            return False
        h, w = image.shape[:2]
        self._queue(framing.frame_record(seq, time_us, w, h, framing.Encoding.BGR8,
                                            np.ascontiguousarray(image).reshape(-1).data))
        if lockstep:
            self._flush_blocking()
        self.frames_sent += 1
        return True

    def send_sync(self, time_us: int) -> None:
        if self._client is not None:
            self._queue([framing.sync_record(time_us)])
            self._flush_blocking()

    def close(self) -> None:
        self.drop("SITL stopping")
        self._listen.close()


class _LatestFrame:
    """The newest frame for the MJPEG threads (shared between threads under a lock)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._image: np.ndarray | None = None
        self._caption = ""
        self._serial = 0
        self.viewers = 0
        self.last_still_request = -math.inf
        """time.monotonic() of the last /frame.jpg request (someone looking at stills)."""

    def publish(self, image: np.ndarray, caption: str) -> None:
        with self._cond:
            self._image, self._caption = image, caption
            self._serial += 1
            self._cond.notify_all()

    def wait_newer(self, serial: int, timeout_s: float) -> tuple[int, np.ndarray | None, str]:
        with self._cond:
            self._cond.wait_for(lambda: self._serial != serial, timeout=timeout_s)
            return self._serial, self._image, self._caption


def _jpeg(image: np.ndarray, caption: str) -> bytes:
    img = image.copy()
    cv2.putText(img, caption, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, caption, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
    return buf.tobytes() if ok else b""


_PAGE = b"""<!doctype html><html><head><title>sitl camera</title></head>
<body style="background:#222;color:#ddd;font-family:sans-serif">
<p>SITL camera (the companion's view). Raw stream: <a href="/stream.mjpg">/stream.mjpg</a></p>
<img src="/stream.mjpg" style="max-width:100%"></body></html>"""


class MjpegServer:
    """HTTP server of the MJPEG view, in daemon threads."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_MJPEG_PORT):
        self.latest = _LatestFrame()
        latest = self.latest

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, format, *args):
                pass

            def do_GET(self):
                if self.path in ("/", "/index.html"):
                    self._send(200, "text/html", _PAGE)
                elif self.path == "/frame.jpg":
                    latest.last_still_request = time.monotonic()
                    _, image, caption = latest.wait_newer(-1, 0.0)
                    if image is None:  # nobody was watching: the SITL renders one now
                        _, image, caption = latest.wait_newer(latest._serial, STILL_WAIT_S)
                    if image is None:
                        self._send(503, "text/plain", b"no frame yet\n")
                    else:
                        self._send(200, "image/jpeg", _jpeg(image, caption))
                elif self.path == "/stream.mjpg":
                    self._stream()
                else:
                    self._send(404, "text/plain", b"not found: try / or /stream.mjpg\n")

            def _send(self, code: int, ctype: str, body: bytes) -> None:
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def _stream(self) -> None:
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                with latest._cond:
                    latest.viewers += 1
                try:
                    serial, last = -1, 0.0
                    while True:
                        serial, image, caption = latest.wait_newer(serial, 1.0)
                        if image is None:
                            continue
                        wait = 1.0 / MJPEG_MAX_FPS - (time.monotonic() - last)
                        if wait > 0:
                            time.sleep(wait)
                        last = time.monotonic()
                        jpg = _jpeg(image, caption)
                        self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
                                         + str(len(jpg)).encode() + b"\r\n\r\n" + jpg + b"\r\n")
                except (BrokenPipeError, ConnectionResetError, OSError):
                    pass
                finally:
                    with latest._cond:
                        latest.viewers -= 1

        self._httpd = http.server.ThreadingHTTPServer((host, port), Handler)
        self._httpd.daemon_threads = True
        bound_host, self.port = self._httpd.server_address[:2]
        self.host = bound_host if isinstance(bound_host, str) else bytes(bound_host).decode()
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="mjpeg", daemon=True)
        self._thread.start()

    @property
    def viewers(self) -> int:
        return self.latest.viewers

    def watched(self) -> bool:
        """Someone streams, or asked for a still within the last STILL_WATCH_S."""
        return self.latest.viewers > 0 or time.monotonic() - self.latest.last_still_request < STILL_WATCH_S

    def publish(self, image: np.ndarray, caption: str) -> None:
        self.latest.publish(image, caption)

    def close(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
