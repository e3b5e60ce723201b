"""MAVLink 2 message signing: the key file, pymavlink's signing set up, refusals counted.

The one place for both ends (``companion run --signing-key`` and ``sitl serve
--signing-key``); no sockets here: the functions take a pymavlink connection (or its
``mav``) that the caller opened.

Key file: exactly 32 bytes (the SHA-256 secret of the MAVLink 2 signing spec), readable
by its owner only (as ssh insists on for a private key: a key that group or others can
read is refused). Make one with ``head -c 32 /dev/urandom > key && chmod 600 key``.

Signing (https://mavlink.io/en/guide/message_signing.html): every message sent is
signed (pymavlink's ``setup_signing``, ``sign_outgoing=True``); a message received is
believed only if its signature verifies with the key and its timestamp is newer than the
last one of its stream (link id, system, component). The rest is refused before anyone
reads it, except the ones ArduPilot lets through unsigned (:data:`ACCEPT_UNSIGNED`:
RADIO_STATUS and RADIO, which a telemetry radio injects and cannot sign). Each refusal
is counted by reason (:class:`Refusals`): ``unsigned``, ``wrong key`` (the signature does
not verify: another key, or a corrupted packet) and ``old timestamp`` (it verifies but its
timestamp is not newer than one already seen on its stream).

Timestamp (10 us units since 2015-01-01 00:00 UTC): each end starts from the wall
clock (:func:`wall_clock_timestamp`), as the spec allows a system with a clock to do;
pymavlink adds one per message sent and moves it up to any newer timestamp it accepts,
and :func:`keep_up` moves it up to the wall clock as it runs (ArduPilot does so from GPS
time, MAVProxy every 10 s): counting messages alone falls behind the clock, and a peer
that joins later refuses a new stream more than a minute behind its own timestamp.
Nothing is persisted: monotonic across restarts holds as long as the host's clock does
not step back (one message per 10 us would be needed to outrun it).

pymavlink's own check records a stream's timestamp before it compares the signature, so
one forged packet with a far-future timestamp would make the genuine sender's next
packets look replayed; :func:`enable` puts the signature comparison first, as the C
library (and so ArduPilot) does.
"""

from __future__ import annotations

import hashlib
import stat
import time
from collections import Counter
from pathlib import Path

from companion.config import ConfigError

KEY_BYTES = 32
MAVLINK_EPOCH_UNIX_S = 1420070400
"""2015-01-01 00:00:00 UTC, the signing timestamp's zero."""
TIMESTAMP_UNITS_PER_S = 100_000
"""The signing timestamp counts 10 us units."""
ACCEPT_UNSIGNED = (109, 166)
"""RADIO_STATUS and RADIO: let through unsigned, as ArduPilot's accept_unsigned_callback
does (its USB channel 0, which it accepts entirely, has no counterpart here)."""
REASONS = ("unsigned", "wrong key", "old timestamp")
REPORT_PERIOD_S = 5.0
"""At most one report of the refusal counts per this many seconds of wall clock (a
flood of forged packets must not become a flood of STATUSTEXT)."""
_SIGNATURE_BYTES = 13  # link id (1), timestamp (6), signature (6)
_V2_MAGIC = 0xFD
_IFLAG_SIGNED = 0x01
_INVALID_SIGNATURE = "Invalid signature"
"""pymavlink's BAD_DATA reason for a packet its signing refused."""


class SigningKeyError(ConfigError):
    """A --signing-key file that cannot be used; ``str()`` says which and why."""


def load_key(path: str | Path) -> bytes:
    """The 32-byte key in ``path``. Raises :class:`SigningKeyError` (one line naming the
    file) if it is missing, not a regular file, readable or writable by group or others,
    or not exactly 32 bytes long."""
    p = Path(path)
    try:
        info = p.stat()
    except FileNotFoundError:
        raise SigningKeyError(f"--signing-key {p}: no such file") from None
    except OSError as err:
        raise SigningKeyError(f"--signing-key {p}: cannot read it ({err.strerror})") from None
    if not stat.S_ISREG(info.st_mode):
        raise SigningKeyError(f"--signing-key {p}: not a regular file")
    mode = stat.S_IMODE(info.st_mode)
    if mode & 0o077:
        raise SigningKeyError(f"--signing-key {p}: permissions {mode:04o} are too open (group or others can "
                              f"use it); chmod 600 {p}")
    try:
        key = p.read_bytes()
    except OSError as err:
        raise SigningKeyError(f"--signing-key {p}: cannot read it ({err.strerror})") from None
    if len(key) != KEY_BYTES:
        raise SigningKeyError(f"--signing-key {p}: {len(key)} bytes, a signing key is exactly {KEY_BYTES} "
                              f"(make one with: head -c {KEY_BYTES} /dev/urandom > {p}; chmod 600 {p})")
    return key


def wall_clock_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp of ``unix_s`` (default now): 10 us units since 2015."""
    now = time.time() if unix_s is None else unix_s
    return int(max(0.0, now - MAVLINK_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S)


def is_signed(packet: bytes) -> bool:
    """A MAVLink 2 packet with the signed flag (a MAVLink 1 packet never is)."""
    return len(packet) > 2 and packet[0] == _V2_MAGIC and bool(packet[2] & _IFLAG_SIGNED)


def signature_matches(key: bytes, packet: bytes) -> bool:
    """The packet's 6-byte signature is SHA-256(key + packet up to it)[:6] (the spec's)."""
    if len(packet) <= _SIGNATURE_BYTES:
        return False
    return hashlib.sha256(key + bytes(packet[:-6])).digest()[:6] == bytes(packet[-6:])


def accept_unsigned(_mav, msg_id: int) -> bool:
    """pymavlink's ``allow_unsigned_callback``: ArduPilot's list (:data:`ACCEPT_UNSIGNED`)."""
    return msg_id in ACCEPT_UNSIGNED


def enable(conn, key: bytes, link_id: int, timestamp: int | None = None) -> None:
    """Sign everything ``conn`` (a pymavlink connection) sends with ``key`` and refuse
    what it receives unsigned or signed otherwise (see the module docstring). The
    timestamp starts at ``timestamp`` or, by default, the wall clock."""
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=accept_unsigned,
                       initial_timestamp=wall_clock_timestamp() if timestamp is None else timestamp,
                       link_id=link_id)
    mav = conn.mav
    if not hasattr(mav, "_signature_first"):
        check = mav.check_signature  # pymavlink's: stream timestamp, then signature

        def signature_first(msgbuf, src_system, src_component):
            if not signature_matches(mav.signing.secret_key, msgbuf):
                return False  # a forgery leaves the stream's timestamp alone
            return check(msgbuf, src_system, src_component)

        mav.check_signature = signature_first
        mav._signature_first = True


def keep_up(mav) -> None:
    """Move a signing link's timestamp (``mav``: a connection's pymavlink ``mav``) up
    to the wall clock; never back. Cheap: call it as often as the link is read."""
    s = mav.signing
    if s.secret_key is not None:
        s.timestamp = max(s.timestamp, wall_clock_timestamp())


def disable(conn) -> None:
    """Back to unsigned: nothing signed, everything accepted."""
    conn.disable_signing()


class Refusals:
    """Messages a signing link refused, counted by reason (:data:`REASONS`), and the
    rate-limited report of the counts."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        self._reported_total = 0
        self._next_report_s = 0.0

    def refused(self, msg, key: bytes | None) -> bool:
        """True (and counted) if ``msg``, a BAD_DATA from pymavlink, is a message its
        signing refused; False for other bad bytes (left to the caller to count)."""
        if msg.get_type() != "BAD_DATA" or key is None or getattr(msg, "reason", "") != _INVALID_SIGNATURE:
            return False
        packet = bytes(msg.get_msgbuf() or b"")
        if not is_signed(packet):
            reason = "unsigned"
        elif not signature_matches(key, packet):
            reason = "wrong key"
        else:
            reason = "old timestamp"
        self.counts[reason] += 1
        return True

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_dict(self) -> dict[str, int]:
        """Every reason with its count (zeros included), for a JSON record."""
        return {reason: self.counts[reason] for reason in REASONS}

    def report(self, now_s: float | None = None) -> str | None:
        """The counts as one line if they changed since the last report and the last
        report is :data:`REPORT_PERIOD_S` old (wall clock, ``time.monotonic()``); else None."""
        total = self.total  # counts only grow: the total changes when any does
        if total == self._reported_total:
            return None
        now = time.monotonic() if now_s is None else now_s
        if now < self._next_report_s:
            return None
        self._reported_total = total
        self._next_report_s = now + REPORT_PERIOD_S
        return self.text()

    def text(self) -> str:
        parts = ", ".join(f"{n} {reason}" for reason, n in self.as_dict().items() if n)
        return f"Signing: refused {self.total} messages ({parts or 'none'})"
