"""One MAVLink connection of the vehicle: open it, read what arrives, send (transport only).

The SITL's own, not the companion's (companion.link.mavlink): the two ends of every
test then share no parsing code, so a fault in one cannot hide in the other.

Connection strings are pymavlink's network forms: ``udpin:HOST:PORT`` (listen; every
client that sends to the port is answered, all of them sharing the link), ``udpout:``,
``udp:``, ``tcpin:``, ``tcp:``; port 0 binds a free port (:attr:`Link.address`).

Over UDP each datagram carries whole packets, so bytes a datagram leaves unparsed (a
truncated packet) are counted as bad and dropped with the datagram: the parser is not
left half-way, where it would swallow the next datagram's first packet. Over TCP the
bytes are a stream and pymavlink resynchronises on its own.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import TYPE_CHECKING

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: MAVLink 2 on the wire

from pymavlink import mavutil

if TYPE_CHECKING:
    from companion.signing import Refusals

MAV = mavutil.mavlink
if MAV.WIRE_PROTOCOL_VERSION != "2.0":
    raise ImportError("pymavlink was imported for MAVLink 1 before sitl.mav: set MAVLINK20=1 before importing it")

SYSTEM_ID = 1
COMPONENT_ID = MAV.MAV_COMP_ID_AUTOPILOT1
KINDS = ("udpin", "udpout", "udp", "tcpin", "tcp")
"""The connection kinds a simulated vehicle serves (a SITL has no serial port)."""


def addressed_to_us(msg) -> bool:
    """The message's target system and component (when it has them) are this vehicle or broadcast (0)."""
    return (getattr(msg, "target_system", 0) in (0, SYSTEM_ID)
            and getattr(msg, "target_component", 0) in (0, COMPONENT_ID))


class LinkError(Exception):
    """A connection string the vehicle cannot open; str() says why."""


def _checked(url: str) -> str:
    kind, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if kind not in KINDS or not host or not port.isdigit() or int(port) > 65535:
        raise LinkError(f"MAVLink connection {url!r}: expected KIND:HOST:PORT with KIND one of "
                        f"{', '.join(KINDS)} and PORT 0..65535")
    return url


class Link:
    """One MAVLink connection: what it received, what it sends, its clients."""

    def __init__(self, url: str):
        self.url = _checked(url)
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=SYSTEM_ID, source_component=COMPONENT_ID,
                                                   robust_parsing=True)
        except Exception as err:  # noqa: BLE001 - whatever the socket layer raises, said in one line
            raise LinkError(f"cannot open MAVLink connection {url!r}: {err}") from None
        self.bad_bytes = 0
        """Bytes that did not parse as MAVLink (junk, truncated or corrupt packets)."""
        self.refusals: Refusals | None = None
        """Where the messages this link's signing refused are counted (sitl.mav.signing sets it)."""
        self._known_clients = 0

    @property
    def address(self) -> str:
        """The URL with the port actually bound (udpin/tcpin with port 0)."""
        kind = self.url.split(":", 1)[0]
        sock = getattr(self.conn, "port", None)
        if kind in ("udpin", "udp", "tcpin") and sock is not None and hasattr(sock, "getsockname"):
            host, bound = sock.getsockname()[:2]
            return f"{kind}:{host}:{bound}"
        return self.url

    def fileno(self) -> int:
        return self.conn.fd

    def new_client(self) -> bool:
        """True once each time a new UDP client has been heard on a listening link."""
        clients = len(getattr(self.conn, "clients", ()))
        if clients <= self._known_clients:
            return False
        self._known_clients = clients
        return True

    def receive(self, limit: int) -> Iterator:
        """Up to about ``limit`` well-formed messages waiting on the link (bad bytes are
        counted in :attr:`bad_bytes`, never yielded). Bounded, so a flood cannot starve
        the simulation."""
        n = 0
        while n < limit:
            batch = self._next_batch()
            if batch is None:
                return
            for msg in batch:
                if msg.get_type() == "BAD_DATA":
                    if self.refusals is None or not self.refusals.refused(msg, self.conn.mav.signing.secret_key):
                        self.bad_bytes += len(msg.get_msgbuf() or b"") or 1
                else:
                    n += 1
                    yield msg

    def _next_batch(self) -> list | None:
        """The messages of the next datagram (UDP) or the next message (TCP); None: nothing waits."""
        if not isinstance(self.conn, mavutil.mavudp):
            try:
                msg = self.conn.recv_msg()
            except Exception:  # noqa: BLE001 - pymavlink raises assorted errors on hostile bytes
                return [MAV.MAVLink_bad_data(b"\0", "unparseable input")]
            return None if msg is None else [msg]
        data = self.conn.recv()
        if not data:
            return None
        parser = self.conn.mav
        try:
            batch = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001
            batch = [MAV.MAVLink_bad_data(bytes(data), "unparseable datagram")]
        left = parser.buf_len()
        if left:  # a truncated packet ends the datagram: drop it and start the next one clean
            self.bad_bytes += left
            parser.buf = bytearray()
            parser.buf_index = 0
            parser.expected_length = MAV.HEADER_LEN_V1 + 2
        return batch

    def send(self, msg) -> bytes:
        """Send one message (packed with this link's sequence numbers); its bytes."""
        self.conn.mav.send(msg)
        return msg.get_msgbuf()

    def forward(self, buf: bytes) -> None:
        """A packet another link received, sent on as it came (ids, sequence and signature kept)."""
        self.conn.write(buf)

    def close(self) -> None:
        self.conn.close()
