"""Wire format of the SITL's camera frame stream (pure: bytes in, records out).

The stream is one TCP connection from the companion (client) to the SITL (server,
``sitl serve --camera-port``). Both directions carry records; every record is a
24-byte little-endian header followed by ``length`` payload bytes:

    offset size field
         0    4 magic    b"BGFS"
         4    1 version  1
         5    1 kind     1 FRAME, 2 SYNC (SITL -> companion), 3 GRANT (companion -> SITL)
         6    2 reserved 0
         8    4 seq      FRAME: frame counter from 0; 0 otherwise
        12    8 time_us  FRAME: capture time, SYNC: the paused time, GRANT: run-until
                         time; all on the vehicle clock (microseconds since boot, the
                         clock of MAVLink time_boot_ms)
        20    4 length   payload bytes that follow

FRAME payload: ``width u16, height u16, encoding u8, 3 pad bytes`` then the image:
encoding 0 = raw BGR8, row-major, width*height*3 bytes; 1 = one JPEG file.

Lockstep (``sitl serve --lockstep``) adds SYNC and GRANT. The SITL pauses at every
frame it sends and whenever it reaches the last granted time; before pausing at vehicle
time t it has sent every MAVLink message and every frame stamped <= t, and it sends an
ATTITUDE stamped t on every MAVLink link after them. Then it sends SYNC(t) and waits.
The companion answers each SYNC with GRANT(until, targets_sent) once it has acted on
everything up to t: ``until`` is the next vehicle time at which it needs to act (its
next control tick), ``targets_sent`` (payload, u32) the number of SET_ATTITUDE_TARGET
messages it has sent so far, so the SITL can wait for the UDP datagrams to land before
it advances. Every run with the same config is then the same run, however fast or slow
the two processes are.

Decoding is defensive: a bad magic, an unknown version or kind, an implausible length,
or a FRAME whose payload does not match its size is a :class:`FramingError` naming the
problem; the reader resynchronises on the next magic.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

MAGIC = b"BGFS"
VERSION = 1
HEADER = struct.Struct("<4sBBHIQI")
FRAME_META = struct.Struct("<HHB3x")
GRANT_PAYLOAD = struct.Struct("<I")
SYNC_PAYLOAD = struct.Struct("<Q")
MAX_PAYLOAD_BYTES = 64 * 1024 * 1024
"""Larger lengths are refused (a 4096 x 4096 BGR frame is 48 MiB)."""


class FramingError(ValueError):
    """A record that cannot be decoded; the message says why."""


class Kind(enum.IntEnum):
    FRAME = 1
    SYNC = 2
    GRANT = 3


class Encoding(enum.IntEnum):
    BGR8 = 0
    JPEG = 1


@dataclass(frozen=True, slots=True)
class Header:
    kind: Kind
    seq: int
    time_us: int
    length: int


def pack_header(kind: Kind, seq: int, time_us: int, length: int) -> bytes:
    return HEADER.pack(MAGIC, VERSION, int(kind), 0, seq & 0xFFFFFFFF, max(0, int(time_us)), length)


def unpack_header(data: bytes) -> Header:
    """Decode a 24-byte header. Raises :class:`FramingError`."""
    if len(data) != HEADER.size:
        raise FramingError(f"header is {len(data)} bytes, expected {HEADER.size}")
    magic, version, kind, _, seq, time_us, length = HEADER.unpack(data)
    if magic != MAGIC:
        raise FramingError(f"bad magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise FramingError(f"unsupported version {version}, expected {VERSION}")
    try:
        k = Kind(kind)
    except ValueError:
        raise FramingError(f"unknown record kind {kind}") from None
    if length > MAX_PAYLOAD_BYTES:
        raise FramingError(f"payload length {length} exceeds {MAX_PAYLOAD_BYTES}")
    return Header(k, seq, time_us, length)


def frame_record(
    seq: int, time_us: int, width: int, height: int, encoding: Encoding, image: bytes | memoryview,
) -> list[bytes | memoryview]:
    """The pieces of one FRAME record (header, meta, image), ready for sendmsg/writelines."""
    meta = FRAME_META.pack(width, height, int(encoding))
    return [pack_header(Kind.FRAME, seq, time_us, len(meta) + len(image)), meta, image]


@dataclass(frozen=True, slots=True)
class FrameMeta:
    width: int
    height: int
    encoding: Encoding


def unpack_frame_meta(payload_length: int, meta: bytes) -> FrameMeta:
    """Check a FRAME's meta against its payload length. Raises :class:`FramingError`."""
    if payload_length < FRAME_META.size:
        raise FramingError(f"FRAME payload of {payload_length} bytes is shorter than its {FRAME_META.size}-byte meta")
    width, height, encoding = FRAME_META.unpack(meta)
    try:
        enc = Encoding(encoding)
    except ValueError:
        raise FramingError(f"unknown frame encoding {encoding}") from None
    if width == 0 or height == 0:
        raise FramingError(f"frame size {width}x{height} is empty")
    image_bytes = payload_length - FRAME_META.size
    if enc is Encoding.BGR8 and image_bytes != width * height * 3:
        raise FramingError(f"BGR8 frame {width}x{height} needs {width * height * 3} bytes, record has {image_bytes}")
    return FrameMeta(width, height, enc)


def sync_record(time_us: int, telemetry_us: int | None = None) -> bytes:
    if telemetry_us is None:
        return pack_header(Kind.SYNC, 0, time_us, 0)
    return pack_header(Kind.SYNC, 0, time_us, SYNC_PAYLOAD.size) + SYNC_PAYLOAD.pack(max(0, int(telemetry_us)))


def unpack_sync(header: Header, payload: bytes) -> int:
    """The telemetry stamp a SYNC's client waits for, us (``time_us`` without a payload)."""
    if len(payload) == 0:
        return header.time_us
    if len(payload) != SYNC_PAYLOAD.size:
        raise FramingError(f"SYNC payload is {len(payload)} bytes, expected 0 or {SYNC_PAYLOAD.size}")
    return SYNC_PAYLOAD.unpack(payload)[0]


def grant_record(until_us: int, targets_sent: int) -> bytes:
    return pack_header(Kind.GRANT, 0, until_us, GRANT_PAYLOAD.size) + GRANT_PAYLOAD.pack(targets_sent & 0xFFFFFFFF)


def unpack_grant(payload: bytes) -> int:
    if len(payload) != GRANT_PAYLOAD.size:
        raise FramingError(f"GRANT payload is {len(payload)} bytes, expected {GRANT_PAYLOAD.size}")
    return GRANT_PAYLOAD.unpack(payload)[0]
