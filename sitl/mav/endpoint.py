"""The vehicle's MAVLink endpoint: its links, the services that answer, what goes out.

:class:`MavlinkEndpoint` reads every link, hands each message to the one service
registered for its type, and is the one way out (:meth:`~MavlinkEndpoint.send`,
:meth:`~MavlinkEndpoint.broadcast`, :meth:`~MavlinkEndpoint.statustext`), which also
keeps the tlog. A service is any object with ``messages`` (the message types it
answers) and ``handle(link, msg)``; the endpoint builds the standard ones
(sitl.mav.streams, .commands, .params, .control, .rc) and :meth:`~MavlinkEndpoint.register`
adds more (a mission protocol: MISSION_*; message signing: SETUP_SIGNING, with the
keys set on each :class:`~sitl.mav.link.Link`'s parser). Commands are one more level
down: :class:`sitl.mav.commands.Commands` dispatches COMMAND_LONG / COMMAND_INT by
command id to handlers registered there.

A broadcast (a message without a target: a companion's HEARTBEAT, STATUSTEXT,
NAMED_VALUE_FLOAT) is forwarded to the vehicle's other links as it came, as ArduPilot's
MAVLink routing does, so a ground station on another port sees the companion; never
back onto the link it came from.

A message that makes a service raise ValueError, TypeError, OverflowError or a
struct error (a field out of range for what it asks) is answered by a STATUSTEXT
saying so; it never stops the vehicle.
"""

from __future__ import annotations

import time
from pathlib import Path
from struct import error as struct_error
from typing import IO, Protocol, TypeVar

from sitl import autopilot as ap
from sitl.mav import commands, control, params, rc, streams
from sitl.mav.link import MAV, Link
from sitl.mav.telemetry import Telemetry

READ_LIMIT = 1000
"""Messages read from one link per poll (a flood cannot starve the simulation)."""
TEXT_CHUNK = 50
"""STATUSTEXT characters per message; longer texts go as MAVLink 2 chunks."""


class Service(Protocol):
    """Answers some message types (see the module docstring)."""

    @property
    def messages(self) -> tuple[str, ...]:
        """The message types it answers."""

    def handle(self, link: Link, msg) -> None: ...


S = TypeVar("S", bound=Service)


class MavlinkEndpoint:
    """The links and services of one vehicle; ``note(text)`` records what it says."""

    def __init__(self, urls: list[str], autopilot: ap.SimAutopilot, telemetry: Telemetry, epoch_us: int,
                 note, tlog: Path | None = None):
        self.autopilot = autopilot
        self.telemetry = telemetry
        self._epoch_us = epoch_us
        self._note = note
        self._services: dict[str, Service] = {}
        self._text_id = 0
        self._tlog: IO[bytes] | None = None
        self.links: list[Link] = []
        self.messages_in = 0
        self.last_heartbeat_wall = 0.0
        """time.monotonic() of the last HEARTBEAT sent on every link."""
        try:
            for url in urls:
                self.links.append(Link(url))
            self._tlog = open(tlog, "wb") if tlog else None
        except BaseException:
            self.close()
            raise
        self.commands = self.register(commands.Commands(self))
        self.streams = self.register(streams.Streams(self))
        self.params = self.register(params.Params(self))
        self.targets = self.register(control.AttitudeTargets(self))
        self.register(control.TimeSync(self))
        self.rc = self.register(rc.RcOverrides(self))

    def register(self, service: S) -> S:
        """Route ``service.messages`` to ``service``; each type has one service."""
        for kind in service.messages:
            if kind in self._services:
                raise ValueError(f"{kind} is already answered by {type(self._services[kind]).__name__}")
            self._services[kind] = service
        return service

    # -- in ----------------------------------------------------------------------------

    def read(self, link: Link) -> None:
        """Handle everything waiting on ``link``; greet a client heard for the first time."""
        for msg in link.receive(READ_LIMIT):
            self.messages_in += 1
            self._tlog_write(msg.get_msgbuf())
            if not hasattr(msg, "target_system"):  # a broadcast: on to the other links, as a router does
                for other in self.links:
                    if other is not link:
                        other.forward(msg.get_msgbuf())
            service = self._services.get(msg.get_type())
            if service is None:
                continue
            try:
                service.handle(link, msg)
            except (ValueError, TypeError, OverflowError, struct_error) as err:
                self.statustext(MAV.MAV_SEVERITY_WARNING, f"{msg.get_type()} ignored: {err}")
        if link.new_client():
            self.streams.greet(link)

    # -- out ---------------------------------------------------------------------------

    def send(self, link: Link, msg) -> None:
        buf = link.send(msg)
        if link is self.links[0]:
            self._tlog_write(buf)

    def broadcast(self, msg) -> None:
        for link in self.links:
            self.send(link, msg)

    def heartbeat(self) -> None:
        """A HEARTBEAT on every link now (the wall-clock one of a paused or slow vehicle)."""
        self.broadcast(self.telemetry.build(MAV.MAVLINK_MSG_ID_HEARTBEAT, self.autopilot.snapshot()))
        self.last_heartbeat_wall = time.monotonic()

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link, in MAVLink 2 chunks of 50 characters when longer (id != 0)."""
        self._note(f"STATUSTEXT {text}")
        data = text.encode("utf-8", "replace")
        chunks = [data[i:i + TEXT_CHUNK] for i in range(0, len(data), TEXT_CHUNK)] or [b""]
        text_id = 0
        if len(chunks) > 1:
            self._text_id = self._text_id % 65535 + 1
            text_id = self._text_id
        for i, chunk in enumerate(chunks):
            self.broadcast(MAV.MAVLink_statustext_message(severity, chunk, text_id, i))

    def flush_texts(self) -> None:
        """Send what the autopilot has said since the last call."""
        texts, self.autopilot.texts = self.autopilot.texts, []
        for severity, text in texts:
            self.statustext(int(severity), text)

    def _tlog_write(self, buf: bytes) -> None:
        if self._tlog is not None:
            stamp = self._epoch_us + int(self.autopilot.time_s * 1e6)
            self._tlog.write(stamp.to_bytes(8, "big") + buf)

    @property
    def bad_bytes(self) -> int:
        return sum(link.bad_bytes for link in self.links)

    def close(self) -> None:
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        for link in self.links:
            link.close()
