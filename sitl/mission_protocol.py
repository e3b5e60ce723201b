"""The MAVLink mission protocol of the simulated autopilot, as a pure state machine.

Fed decoded messages with who sent them and the vehicle time, it returns the replies
(and STATUSTEXTs) the real autopilot would send; :meth:`MissionProtocol.tick` runs the
re-requests and timeouts. It has no sockets and no clock: the endpoint (sitl.vehicle)
sends the replies, and the mission itself is kept and flown by the autopilot
(sitl.autopilot; sitl.auto is the host), reached through :class:`MissionHost`.

Transfers are of MISSION_ITEM_INT (https://mavlink.io/en/services/mission.html):
upload MISSION_COUNT -> (request, MISSION_ITEM_INT)* -> MISSION_ACK; download
MISSION_REQUEST_LIST -> MISSION_COUNT -> (MISSION_REQUEST_INT -> MISSION_ITEM_INT)* ->
MISSION_ACK; MISSION_CLEAR_ALL -> MISSION_ACK; MISSION_SET_CURRENT -> MISSION_CURRENT.
Only the mission (MAV_MISSION_TYPE_MISSION) is stored: a download of the fence or the
rally points is an empty list, an upload of them is UNSUPPORTED.

Each profile answers as its autopilot's source does:

``ardupilot`` (libraries/GCS_MAVLink/MissionItemProtocol.cpp, GCS_Common.cpp, AP_Mission)
    Item 0 is home: a download returns home (the config's ``home``) at seq 0, whatever
    was uploaded there. Uploads ask for each item with MISSION_REQUEST (not _INT:
    ``queued_request_send``; clients answer with MISSION_ITEM_INT), again every 1 s
    without an answer, and are cancelled (MISSION_ACK OPERATION_CANCELLED, "Mission
    upload timeout") 8 s after the last item. A MISSION_COUNT over :data:`ARDUPILOT_MAX_ITEMS`
    is NO_SPACE ("Only n items are supported"); the same sender may restart an upload,
    another is DENIED, and downloads are DENIED while an upload runs. An item other
    than the one asked for is INVALID_SEQUENCE (the transfer goes on); an item while
    nothing is uploaded is ERROR. Downloads are stateless: any seq may be asked; one
    past the end is answered with MISSION_COUNT (to "educate the GCS") and
    INVALID_SEQUENCE. The legacy MISSION_REQUEST is answered with MISSION_ITEM and
    "got MISSION_REQUEST; use MISSION_REQUEST_INT!" once; a MISSION_ITEM with "got
    MISSION_ITEM; GCS should send MISSION_ITEM_INT". MISSION_CLEAR_ALL is ERROR while
    the mission runs (AUTO) or an upload is on. MISSION_SET_CURRENT is answered by
    MISSION_CURRENT with the seq asked, or not at all if refused. A MISSION_ITEM_INT
    with current = 2 is a guided goto, current = 3 an altitude change (GUIDED only,
    else ERROR), as ArduPlane's ``handle_guided_request``. Item checks as
    ``AP_Mission::mavlink_int_to_mission_cmd``: unknown command UNSUPPORTED, a frame
    other than global (absolute, relative, terrain) for a located command
    UNSUPPORTED_FRAME, latitude / longitude out of range INVALID_PARAM5_X / 6_Y, NaN or
    inf parameters INVALID_PARAMn (NAV_WAYPOINT's param4 may be NaN). The current
    flag of a downloaded item is 1 only where ArduPilot's ``get_item`` sets it (it
    compares the command id with the current index, so in practice 0), autocontinue 1.
    The SITL stores the mission when the upload completes (ArduPilot writes items to
    storage as they arrive, so an aborted upload there leaves a mixture).

``px4`` (src/modules/mavlink/mavlink_mission.cpp)
    No home item: seq 0 is the first waypoint. Uploads ask with MISSION_REQUEST_INT
    (MISSION_REQUEST after the client sent a MISSION_ITEM), again every 250 ms; 5 s
    without a message ends any transfer with the STATUSTEXT "Operation timeout" and no
    ACK. Out-of-sequence items are ignored (the re-request follows); a MISSION_COUNT
    over :data:`PX4_MAX_ITEMS` is NO_SPACE; MISSION_COUNT 0 clears. A repeated
    MISSION_COUNT before the first item re-requests it, later it is ERROR ("WPM: REJ.
    CMD: Busy"), from another sender ERROR. Downloads keep state: requests must come in
    order (the same again is answered), another seq is ERROR ("WPM: REJ. CMD: Req. WP
    was unexpected") and ends the download, as does the client's MISSION_ACK; a request
    outside a download is ignored. A downloaded item's current flag is 1 on the
    current item. The upload's item flagged current becomes the current item.
    MISSION_SET_CURRENT outside the list: "WPM: WP CURR CMD: Not in list", no reply.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: MAVLink 2 on the wire

from pymavlink import mavutil

MAV = mavutil.mavlink

ARDUPILOT_MAX_ITEMS = 724
"""ArduPilot: AP_Mission::num_commands_max(), (storage bytes - 4) / 15 (depends on the
board; 724 is a 10.86 kB mission area). Home counts as one."""
PX4_MAX_ITEMS = 500
"""PX4: MAX_COUNT of the mission (dataman DM_KEY_WAYPOINTS_OFFBOARD_x_MAX)."""
ARDUPILOT_RETRY_S = 1.0
"""ArduPilot re-requests an item after 1 s (1000 ms + the link's stream slowdown, 0 here)."""
ARDUPILOT_UPLOAD_TIMEOUT_S = 8.0
"""ArduPilot cancels an upload this long after the last item arrived (upload_timeout_ms)."""
PX4_RETRY_S = 0.25
"""PX4: MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT."""
PX4_TIMEOUT_S = 5.0
"""PX4: MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT, since the last message of the transfer."""

MISSION = MAV.MAV_MISSION_TYPE_MISSION
GLOBAL_FRAMES = frozenset({
    MAV.MAV_FRAME_GLOBAL, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
"""Frames whose x, y are latitude, longitude (degrees * 1e7 in MISSION_ITEM_INT)."""
LOCATED_COMMANDS = frozenset({
    MAV.MAV_CMD_NAV_WAYPOINT, MAV.MAV_CMD_NAV_LOITER_UNLIM, MAV.MAV_CMD_NAV_LOITER_TURNS,
    MAV.MAV_CMD_NAV_LOITER_TIME, MAV.MAV_CMD_NAV_LAND, MAV.MAV_CMD_NAV_TAKEOFF,
    MAV.MAV_CMD_NAV_LOITER_TO_ALT, MAV.MAV_CMD_DO_SET_HOME, MAV.MAV_CMD_DO_LAND_START,
})
"""Commands stored with a location (AP_Mission::stored_in_location, those a plane flies)."""
KNOWN_COMMANDS = LOCATED_COMMANDS | frozenset({
    MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV.MAV_CMD_DO_JUMP, MAV.MAV_CMD_DO_CHANGE_SPEED,
    MAV.MAV_CMD_NAV_DELAY, MAV.MAV_CMD_CONDITION_DELAY, MAV.MAV_CMD_CONDITION_DISTANCE,
    MAV.MAV_CMD_DO_SET_SERVO, MAV.MAV_CMD_DO_SET_RELAY, MAV.MAV_CMD_DO_AUTOTUNE_ENABLE,
})
"""Commands the mission stores (any other is UNSUPPORTED); what AUTO flies is sitl.auto's."""


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One MISSION_ITEM_INT, as stored: x, y are latitude, longitude in degrees * 1e7 in
    a global frame (else the command's own values), z the altitude in m (frame
    relative) or a command value."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MISSION

    @classmethod
    def from_message(cls, msg) -> MissionItem:
        """From a MISSION_ITEM_INT, or a MISSION_ITEM (float degrees, converted)."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            if msg.frame in GLOBAL_FRAMES:
                x, y = int(round(x * 1e7)), int(round(y * 1e7))
            else:
                x, y = int(x), int(y)
        return cls(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue),
                   float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4), int(x), int(y),
                   float(msg.z), int(getattr(msg, "mission_type", MISSION)))

    def to_message(self, target_system: int, target_component: int, as_int: bool = True):
        """MISSION_ITEM_INT (or the legacy MISSION_ITEM, float degrees) addressed to a client."""
        if as_int:
            return MAV.MAVLink_mission_item_int_message(
                target_system, target_component, self.seq, self.frame, self.command, self.current,
                self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z,
                self.mission_type)
        scale = 1e-7 if self.frame in GLOBAL_FRAMES else 1.0
        return MAV.MAVLink_mission_item_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, self.x * scale, self.y * scale, self.z,
            self.mission_type)


def check_item(item: MissionItem) -> int:
    """MAV_MISSION_ACCEPTED, or the MAV_MISSION_RESULT an autopilot refuses this item with
    (ArduPilot AP_Mission::sanity_check_params / mavlink_int_to_mission_cmd; PX4's
    parse_mavlink_mission_item refuses the same frames and commands)."""
    if item.command not in KNOWN_COMMANDS:
        return MAV.MAV_MISSION_UNSUPPORTED
    params = (item.param1, item.param2, item.param3, item.param4)
    for i, p in enumerate(params):
        nan_ok = i == 3 and item.command == MAV.MAV_CMD_NAV_WAYPOINT
        if math.isinf(p) or (math.isnan(p) and not nan_ok):
            return MAV.MAV_MISSION_INVALID_PARAM1 + i
    if not math.isfinite(item.z):
        return MAV.MAV_MISSION_INVALID_PARAM7
    if item.command in LOCATED_COMMANDS:
        if item.frame not in GLOBAL_FRAMES:
            return MAV.MAV_MISSION_UNSUPPORTED_FRAME
        if abs(item.x) > 900_000_000:
            return MAV.MAV_MISSION_INVALID_PARAM5_X
        if abs(item.y) > 1_800_000_000:
            return MAV.MAV_MISSION_INVALID_PARAM6_Y
    return MAV.MAV_MISSION_ACCEPTED


class MissionHost(Protocol):
    """What the protocol needs of the autopilot that keeps and flies the mission."""

    def mission_items(self) -> Sequence[MissionItem]:
        """The stored mission as a download reads it (ArduPilot: item 0 is home)."""
        ...

    def store_mission(self, items: Sequence[MissionItem]) -> None:
        """A completed upload (seq 0..n-1)."""
        ...

    def clear_mission(self) -> bool:
        """MISSION_CLEAR_ALL; False if refused (ArduPilot: while the mission runs)."""
        ...

    def set_mission_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT; False if refused."""
        ...

    def mission_current(self) -> int:
        """The current item's seq."""
        ...

    def guided_item(self, item: MissionItem) -> bool:
        """ArduPilot: a MISSION_ITEM_INT with current 2 (goto) or 3 (altitude); False if refused."""
        ...


@dataclass(frozen=True, slots=True)
class Sender:
    """Who sent a message: the link it came on (any object the endpoint gives) and its ids."""

    link: Any
    system: int
    component: int


@dataclass(slots=True)
class Replies:
    """What one input makes the autopilot send."""

    messages: list[tuple[Any, Any]] = field(default_factory=list)
    """(link, pymavlink message), in order."""
    texts: list[tuple[int, str]] = field(default_factory=list)
    """(MAV_SEVERITY, STATUSTEXT) to broadcast."""

    def send(self, to: Sender, msg) -> None:
        self.messages.append((to.link, msg))

    def ack(self, to: Sender, result: int, mission_type: int = MISSION) -> None:
        self.send(to, MAV.MAVLink_mission_ack_message(to.system, to.component, result, mission_type))

    def say(self, severity: int, text: str) -> None:
        self.texts.append((severity, text))


@dataclass(slots=True)
class _Upload:
    peer: Sender
    count: int
    items: list[MissionItem]
    last_receive_s: float
    last_request_s: float
    int_requests: bool
    item_warned: bool = False


@dataclass(slots=True)
class _Download:
    """PX4's SENDLIST state (ArduPilot keeps none for downloads)."""

    peer: Sender
    count: int
    next_seq: int
    last_receive_s: float
    int_items: bool


def count_message(to: Sender, count: int, mission_type: int = MISSION):
    return MAV.MAVLink_mission_count_message(to.system, to.component, count, mission_type)


def _same_peer(a: Sender, b: Sender) -> bool:
    """The same client (system and component), on whichever link."""
    return (a.system, a.component) == (b.system, b.component)


class Uploads:
    """Uploads (MISSION_COUNT, the vehicle's requests, MISSION_ITEM_INT, MISSION_ACK):
    one at a time, re-requested and timed out by :meth:`tick`, stored on the host
    when complete. Cross-transfer rules (PX4 refuses an upload while a download runs)
    are :class:`MissionProtocol`'s."""

    def __init__(self, ardupilot: bool, host: MissionHost, max_items: int):
        self.ardupilot = ardupilot
        self.host = host
        self.max_items = max_items
        self.current: _Upload | None = None
        self._last_upload: tuple[Sender, int] | None = None
        """PX4: who completed the last upload and its count (a repeated last item is acked again)."""
        self._retry_s = ARDUPILOT_RETRY_S if ardupilot else PX4_RETRY_S

    @property
    def active(self) -> bool:
        return self.current is not None

    def tick(self, now_s: float, out: Replies) -> None:
        up = self.current
        if up is None:
            return
        if self.ardupilot and now_s - up.last_receive_s > ARDUPILOT_UPLOAD_TIMEOUT_S:
            self.current = None
            out.say(MAV.MAV_SEVERITY_WARNING, "Mission upload timeout")
            out.ack(up.peer, MAV.MAV_MISSION_OPERATION_CANCELLED)
        elif not self.ardupilot and now_s - up.last_receive_s > PX4_TIMEOUT_S:
            self.current = None
            out.say(MAV.MAV_SEVERITY_CRITICAL, "Operation timeout")
        elif now_s - up.last_request_s > self._retry_s:
            self._request_item(up, now_s, out)

    def _request_item(self, up: _Upload, now_s: float, out: Replies) -> None:
        seq = len(up.items)
        p = up.peer
        if up.int_requests:
            out.send(p, MAV.MAVLink_mission_request_int_message(p.system, p.component, seq, MISSION))
        else:
            out.send(p, MAV.MAVLink_mission_request_message(p.system, p.component, seq, MISSION))
        up.last_request_s = now_s

    def count(self, count: int, sender: Sender, now_s: float, out: Replies) -> None:
        """MISSION_COUNT: start (or restart) an upload."""
        up = self.current
        if self.ardupilot:
            if up is not None and not _same_peer(sender, up.peer):
                out.ack(sender, MAV.MAV_MISSION_DENIED)
                return
            self.current = None  # the same sender restarts its upload
            if count > self.max_items:
                out.ack(sender, MAV.MAV_MISSION_NO_SPACE)
                out.say(MAV.MAV_SEVERITY_WARNING, f"Only {self.max_items} items are supported")
                return
        else:
            if up is not None:
                up.last_receive_s = now_s
                if not _same_peer(sender, up.peer):
                    out.ack(sender, MAV.MAV_MISSION_ERROR)
                elif up.items:
                    out.say(MAV.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: Busy")
                    out.ack(up.peer, MAV.MAV_MISSION_ERROR)
                else:  # our first request was lost: ask again
                    self._request_item(up, now_s, out)
                return
            if count > self.max_items:
                out.ack(sender, MAV.MAV_MISSION_NO_SPACE)
                return
        if count == 0:
            self.host.store_mission(())
            out.ack(sender, MAV.MAV_MISSION_ACCEPTED)
            return
        self.current = _Upload(sender, count, [], now_s, now_s, int_requests=not self.ardupilot)
        self._request_item(self.current, now_s, out)

    def item(self, item: MissionItem, legacy: bool, sender: Sender, now_s: float, out: Replies) -> None:
        """MISSION_ITEM_INT (or the legacy MISSION_ITEM) of an upload."""
        up = self.current
        if up is None:
            if not self.ardupilot and self._last_upload == (sender, item.seq + 1):
                out.ack(sender, MAV.MAV_MISSION_ACCEPTED)  # our ACK was lost: the client sent the last item again
                return
            if not self.ardupilot:
                out.say(MAV.MAV_SEVERITY_CRITICAL, "IGN MISSION_ITEM: No transfer")
            out.ack(sender, MAV.MAV_MISSION_ERROR)
            return
        if not self._in_sequence(up, item, legacy, sender, now_s, out):
            return
        result = check_item(item)
        if result != MAV.MAV_MISSION_ACCEPTED:
            self.current = None
            if not self.ardupilot:
                out.say(MAV.MAV_SEVERITY_CRITICAL, "IGN MISSION_ITEM: Invalid item")
            out.ack(up.peer, result)
            return
        up.items.append(item)
        up.last_receive_s = now_s
        if len(up.items) < up.count:
            self._request_item(up, now_s, out)
            return
        self.current = None
        self._last_upload = (up.peer, up.count)
        self.host.store_mission(up.items)
        if self.ardupilot:
            out.say(MAV.MAV_SEVERITY_INFO, "Flight plan received")
        out.ack(up.peer, MAV.MAV_MISSION_ACCEPTED)

    def _in_sequence(self, up: _Upload, item: MissionItem, legacy: bool, sender: Sender, now_s: float,
                     out: Replies) -> bool:
        """Is ``item`` the one asked for, from the uploader? (Each autopilot's answer if not.)"""
        same = _same_peer(sender, up.peer)
        if self.ardupilot:
            if item.seq != len(up.items):
                out.ack(sender, MAV.MAV_MISSION_INVALID_SEQUENCE)
                return False
            if not same:
                out.ack(sender, MAV.MAV_MISSION_DENIED)
                return False
            if legacy and not up.item_warned:
                up.item_warned = True
                out.say(MAV.MAV_SEVERITY_WARNING, "got MISSION_ITEM; GCS should send MISSION_ITEM_INT")
            return True
        if not same:
            out.say(MAV.MAV_SEVERITY_CRITICAL, "REJ. MIS ITEM: partner id mismatch")
            return False
        up.last_receive_s = now_s
        up.int_requests = not legacy  # PX4 answers in the client's mode
        return item.seq == len(up.items)  # else ignored: the re-request asks for the one expected

    def cancel(self) -> None:
        self.current = None


class Downloads:
    """Downloads (MISSION_REQUEST_LIST, MISSION_COUNT, MISSION_REQUEST_INT, the items):
    stateless on ArduPilot (any seq may be asked), PX4's SENDLIST state otherwise. Both
    refuse while ``uploads`` runs one."""

    def __init__(self, ardupilot: bool, host: MissionHost, uploads: Uploads):
        self.ardupilot = ardupilot
        self.host = host
        self._uploads = uploads
        self.current: _Download | None = None
        self._request_warned = False

    @property
    def active(self) -> bool:
        return self.current is not None

    def tick(self, now_s: float, out: Replies) -> None:
        down = self.current
        if down is not None and now_s - down.last_receive_s > PX4_TIMEOUT_S:
            self.current = None
            out.say(MAV.MAV_SEVERITY_CRITICAL, "Operation timeout")

    def request_list(self, sender: Sender, now_s: float, out: Replies) -> None:
        count = len(self.host.mission_items())
        if self.ardupilot:
            if self._uploads.active:
                out.ack(sender, MAV.MAV_MISSION_DENIED)
                return
            out.send(sender, count_message(sender, count))
            return
        down = self.current
        if down is not None and down.next_seq >= down.count:
            self.current = down = None  # all sent, the client's ACK lost: start again
        if self._uploads.active or (down is not None and down.peer != sender):
            out.say(MAV.MAV_SEVERITY_INFO, "Mission download request ignored, already active")
            return
        self.current = _Download(sender, count, 0, now_s, int_items=True)
        out.send(sender, count_message(sender, count))

    def _item_for(self, seq: int, to: Sender, as_int: bool):
        item = self.host.mission_items()[seq]
        if self.ardupilot:
            current = 1 if item.command == self.host.mission_current() else 0  # AP_Mission::get_item's test
            autocontinue = 1
        else:
            current = 1 if seq == self.host.mission_current() else 0
            autocontinue = item.autocontinue
        return MissionItem(seq, item.frame, item.command, current, autocontinue, item.param1, item.param2,
                           item.param3, item.param4, item.x, item.y, item.z).to_message(
                               to.system, to.component, as_int)

    def request(self, seq: int, as_int: bool, sender: Sender, now_s: float, out: Replies) -> None:
        """MISSION_REQUEST_INT (or the legacy MISSION_REQUEST) for item ``seq``."""
        if self.ardupilot:
            self._ardupilot_request(seq, as_int, sender, out)
            return
        down = self.current
        if down is None:
            return  # PX4 ignores requests outside a download (buggy OSDs send them)
        if sender != down.peer:
            out.say(MAV.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: partner id mismatch")
            return
        down.last_receive_s = now_s
        down.int_items = as_int
        if seq == down.next_seq and seq < down.count:
            down.next_seq += 1
        elif seq != down.next_seq - 1 or seq >= len(self.host.mission_items()):
            self.current = None
            out.ack(sender, MAV.MAV_MISSION_ERROR)
            out.say(MAV.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: Req. WP was unexpected")
            return
        out.send(sender, self._item_for(seq, sender, as_int))

    def _ardupilot_request(self, seq: int, as_int: bool, sender: Sender, out: Replies) -> None:
        count = len(self.host.mission_items())
        if self._uploads.active:
            out.ack(sender, MAV.MAV_MISSION_DENIED)
            return
        if seq >= count:
            out.send(sender, count_message(sender, count))
            out.ack(sender, MAV.MAV_MISSION_INVALID_SEQUENCE)
            return
        if not as_int and not self._request_warned:
            self._request_warned = True
            out.say(MAV.MAV_SEVERITY_WARNING, "got MISSION_REQUEST; use MISSION_REQUEST_INT!")
        out.send(sender, self._item_for(seq, sender, as_int))

    def client_ack(self, sender: Sender) -> None:
        down = self.current
        if down is not None and down.peer == sender:
            self.current = None  # PX4: the download is over, whatever the client says


class MissionProtocol:
    """The mission protocol of one autopilot (``ardupilot`` or ``px4``): call
    :meth:`handle` for every mission message addressed to the vehicle and :meth:`tick`
    as vehicle time passes; both return the :class:`Replies` to send. Its parts:
    :class:`Uploads`, :class:`Downloads`; here the dispatch, the rules across them
    (clear, set current, PX4's busy refusals), ArduPilot's guided items and the fence
    and rally types."""

    def __init__(self, profile: str, host: MissionHost, max_items: int | None = None):
        if profile not in ("ardupilot", "px4"):
            raise ValueError(f"unknown autopilot profile {profile!r}")
        self.ardupilot = profile == "ardupilot"
        self.host = host
        self.max_items = max_items if max_items is not None else (
            ARDUPILOT_MAX_ITEMS if self.ardupilot else PX4_MAX_ITEMS)
        self.uploads = Uploads(self.ardupilot, host, self.max_items)
        self.downloads = Downloads(self.ardupilot, host, self.uploads)

    @property
    def uploading(self) -> bool:
        return self.uploads.active

    @property
    def busy(self) -> bool:
        """A transfer is on (:meth:`tick` has something to time)."""
        return self.uploads.active or self.downloads.active

    def handle(self, msg, sender: Sender, now_s: float) -> Replies:
        """One MISSION_* message for this vehicle, from ``sender``, at vehicle time ``now_s``."""
        out = Replies()
        kind = msg.get_type()
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if kind == "MISSION_SET_CURRENT":
            self._set_current(int(msg.seq), sender, out)
        elif kind == "MISSION_ACK":
            self.downloads.client_ack(sender)
        elif mission_type != MISSION:
            self._other_type(kind, mission_type, sender, out)
        elif kind == "MISSION_COUNT":
            self._count(int(msg.count), sender, now_s, out)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(MissionItem.from_message(msg), kind == "MISSION_ITEM", sender, now_s, out)
        elif kind == "MISSION_REQUEST_LIST":
            self.downloads.request_list(sender, now_s, out)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self.downloads.request(int(msg.seq), kind == "MISSION_REQUEST_INT", sender, now_s, out)
        elif kind == "MISSION_CLEAR_ALL":
            self._clear(sender, out)
        return out

    def tick(self, now_s: float) -> Replies:
        """Re-requests and timeouts at vehicle time ``now_s``."""
        out = Replies()
        self.uploads.tick(now_s, out)
        self.downloads.tick(now_s, out)
        return out

    def _count(self, count: int, sender: Sender, now_s: float, out: Replies) -> None:
        if not self.ardupilot and self.downloads.active:
            out.say(MAV.MAV_SEVERITY_CRITICAL, "WPM: IGN MISSION_COUNT: Busy")
            out.ack(sender, MAV.MAV_MISSION_ERROR)
            return
        self.uploads.count(count, sender, now_s, out)

    def _item(self, item: MissionItem, legacy: bool, sender: Sender, now_s: float, out: Replies) -> None:
        if self.ardupilot and item.current in (2, 3):  # a guided goto / altitude change, not an upload
            ok = self.host.guided_item(item)
            out.ack(sender, MAV.MAV_MISSION_ACCEPTED if ok else MAV.MAV_MISSION_ERROR)
            return
        self.uploads.item(item, legacy, sender, now_s, out)

    def _clear(self, sender: Sender, out: Replies) -> None:
        if self.ardupilot:
            up = self.uploads.current
            if up is not None and not _same_peer(sender, up.peer):
                out.ack(sender, MAV.MAV_MISSION_DENIED)
                return
            self.uploads.cancel()
        elif self.busy:
            out.say(MAV.MAV_SEVERITY_CRITICAL, "WPM: IGN CLEAR CMD: Busy")
            return
        ok = self.host.clear_mission()
        out.ack(sender, MAV.MAV_MISSION_ACCEPTED if ok else MAV.MAV_MISSION_ERROR)

    def _set_current(self, seq: int, sender: Sender, out: Replies) -> None:
        if not self.ardupilot:
            if self.busy:
                out.say(MAV.MAV_SEVERITY_CRITICAL, "WPM: IGN WP CURR CMD: Busy")
                return
            if seq >= len(self.host.mission_items()) or not self.host.set_mission_current(seq):
                out.say(MAV.MAV_SEVERITY_CRITICAL, "WPM: WP CURR CMD: Not in list")
            return  # the change shows in the MISSION_CURRENT the endpoint sends on every change
        if self.host.set_mission_current(seq):
            # ArduPilot echoes the seq asked: ground stations take it as the acknowledgement
            total = max(len(self.host.mission_items()) - 1, 0)
            out.send(sender, MAV.MAVLink_mission_current_message(seq, total, 0, 0))

    def _other_type(self, kind: str, mission_type: int, sender: Sender, out: Replies) -> None:
        """Fence and rally points: none stored, none accepted."""
        if kind == "MISSION_REQUEST_LIST":
            out.send(sender, count_message(sender, 0, mission_type))
        elif kind in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL",
                      "MISSION_REQUEST_INT", "MISSION_REQUEST"):
            out.ack(sender, MAV.MAV_MISSION_UNSUPPORTED, mission_type)
