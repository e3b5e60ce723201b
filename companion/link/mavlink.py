"""The pymavlink backend of :class:`companion.link.base.VehicleLink`.

Connection strings are pymavlink's (``udpout:127.0.0.1:14550``, ``udpin:0.0.0.0:14550``,
``tcp:HOST:PORT``, ``/dev/ttyACM0,115200``). The socket is read from the asyncio loop
(``add_reader``), one task: :meth:`PymavlinkLink.run`.

What goes out, per autopilot (DESIGN.md, MAVLink):

* ArduPlane: SET_ATTITUDE_TARGET type_mask 198 (ignore attitude, throttle and the pitch
  and yaw rates: ArduPlane then takes the roll from the quaternion and leaves pitch and
  throttle to its TECS); mode changes by DO_SET_MODE with ArduPlane's mode numbers.
* PX4: type_mask 7 (attitude quaternion + thrust, rates ignored); DO_SET_MODE with PX4's
  main/sub modes (pymavlink's ``px4_map``).

Only messages from the autopilot that answered first (its system and component ids)
are believed; everything else on the link is ignored. Bytes that do not parse are
counted in :attr:`PymavlinkLink.bad_bytes`, implausible values (NaN attitude, ...) in
``telemetry.rejected_samples``; neither stops the link.

With a signing key (``companion run --signing-key``, companion.signing) everything sent
is MAVLink 2 signed and whatever is not signed with the key is refused before it is
read (an unsigned impostor's HEARTBEAT never becomes "the vehicle"), counted by reason
in :attr:`PymavlinkLink.refusals` and reported through ``on_note``.
"""

from __future__ import annotations

import asyncio
import functools
import os
import time
from collections.abc import Callable

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: MAVLink 2 on the wire

from pymavlink import mavutil

from companion.link.base import (
    AttitudeSample,
    AttitudeTarget,
    LinkError,
    PositionSample,
    VehicleLink,
    VehicleTelemetry,
)
from companion.link.quaternion import euler_to_quaternion
from companion.mission import Home, Item
from companion.signing import Refusals, keep_up
from companion.signing import enable as enable_signing

MAV = mavutil.mavlink
if MAV.WIRE_PROTOCOL_VERSION != "2.0":
    raise ImportError("pymavlink was imported for MAVLink 1 first: set MAVLINK20=1 before importing it")

ROLL_ONLY_TYPE_MASK = (
    MAV.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE | MAV.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
    | MAV.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE | MAV.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)
"""198: ArduPlane reads roll from the quaternion and nothing else."""
ATTITUDE_THRUST_TYPE_MASK = (
    MAV.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | MAV.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | MAV.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)
"""7: PX4 offboard attitude + thrust."""
AUTOPILOTS = {MAV.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", MAV.MAV_AUTOPILOT_PX4: "px4"}
_NOT_VEHICLES = (MAV.MAV_TYPE_GCS, MAV.MAV_TYPE_ONBOARD_CONTROLLER, MAV.MAV_TYPE_GIMBAL, MAV.MAV_TYPE_CAMERA)
COMMAND_ATTEMPTS = 3
STATUSTEXT_CHARS = 50
"""Characters in one STATUSTEXT (one chunk of a longer text)."""
TIMESYNC_FORGET_S = 5.0
"""A TIMESYNC request unanswered this long is forgotten."""
_NETWORK_KINDS = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
CONNECTION_FORMS = "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial DEVICE[,BAUD]"


def open_connection(url: str, source_system: int, source_component: int):
    """pymavlink's ``mavlink_connection`` with the string checked first, and every
    failure a :class:`LinkError` that says what is wrong with it."""
    kind, sep, rest = url.partition(":")
    if sep and kind in _NETWORK_KINDS:
        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise LinkError(f"MAVLink connection {url!r}: expected {kind}:HOST:PORT with PORT 0..65535")
    elif url.startswith(("/dev/", "COM")) or url.split(",")[0].startswith("/"):
        try:
            import serial  # noqa: F401 - pymavlink needs it for serial links
        except ImportError:
            raise LinkError(f"MAVLink connection {url!r}: serial links need the pyserial package") from None
    else:
        raise LinkError(f"MAVLink connection {url!r}: not understood; use {CONNECTION_FORMS}")
    try:
        return mavutil.mavlink_connection(url, source_system=source_system, source_component=source_component,
                                          robust_parsing=True)
    except Exception as err:  # noqa: BLE001 - whatever the transport raises, said in one line
        raise LinkError(f"cannot open MAVLink connection {url!r}: {err}") from None


def read_messages(conn, limit: int):
    """Up to ``limit`` messages waiting on a pymavlink connection (BAD_DATA included).

    Over UDP every datagram carries whole packets, so the bytes a datagram leaves
    unparsed (a truncated packet) are dropped, as BAD_DATA, before the next datagram:
    otherwise the parser would glue them to the next packet and lose that one too.
    Streams (TCP, serial) have no such boundary and are parsed as pymavlink does.
    Hostile input can make pymavlink raise; that datagram is then dropped as BAD_DATA.
    """
    if not isinstance(conn, mavutil.mavudp):
        for _ in range(limit):
            try:
                msg = conn.recv_msg()
            except Exception as err:  # noqa: BLE001 - pymavlink raises assorted errors on hostile bytes
                yield MAV.MAVLink_bad_data(b"", f"unparseable input ({type(err).__name__})")
                continue
            if msg is None:
                return
            yield msg
        return
    parser = conn.mav
    n = 0
    while n < limit:
        data = conn.recv()
        if not data:
            return
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception as err:  # noqa: BLE001
            msgs = [MAV.MAVLink_bad_data(bytes(data), f"unparseable datagram ({type(err).__name__})")]
        if parser.buf_len():
            leftover = bytes(parser.buf[parser.buf_index:])
            parser.buf = bytearray()  # pymavlink's parser state: reset as its constructor sets it
            parser.buf_index = 0
            parser.expected_length = MAV.HEADER_LEN_V1 + 2
            msgs.append(MAV.MAVLink_bad_data(leftover, "truncated packet at the end of a datagram"))
        n += len(msgs)
        yield from msgs


class MavlinkInbox:
    """What the vehicle sends, sorted: telemetry into ``telemetry``, answers to the
    requests waiting for them (COMMAND_ACK, PARAM_VALUE, TIMESYNC), STATUSTEXT
    (reassembled from MAVLink 2 chunks) to ``on_text``. Only the autopilot that
    answered first is believed."""

    def __init__(self, telemetry: VehicleTelemetry, on_text: Callable[[int, str], None]) -> None:
        self.telemetry = telemetry
        self._on_text = on_text
        self.target: tuple[int, int] | None = None
        """The vehicle's (system, component), from its first autopilot HEARTBEAT."""
        self.vehicle = asyncio.get_running_loop().create_future()
        """Resolves to "ardupilot" or "px4" (or a LinkError) at the first autopilot HEARTBEAT."""
        self._acks: dict[int, list[asyncio.Future]] = {}
        self._params: dict[str, list[asyncio.Future]] = {}
        self._mission: dict[tuple, list[asyncio.Future]] = {}
        """Waiting for a mission answer: ("MISSION_COUNT",), ("MISSION_ITEM_INT", seq),
        ("MISSION_CURRENT", seq) or ("HOME_POSITION",); a refusing MISSION_ACK fails them."""
        self._text_parts: dict[int, str] = {}
        self._timesync_sent: dict[int, float] = {}

    def expect_ack(self, command: int) -> asyncio.Future:
        fut = asyncio.get_running_loop().create_future()
        self._acks.setdefault(command, []).append(fut)
        return fut

    def expect_param(self, name: str) -> asyncio.Future:
        fut = asyncio.get_running_loop().create_future()
        self._params.setdefault(name, []).append(fut)
        return fut

    def expect_mission(self, *key) -> asyncio.Future:
        fut = asyncio.get_running_loop().create_future()
        self._mission.setdefault(tuple(key), []).append(fut)
        return fut

    def timesync_sent(self, ts1: int, monotonic_s: float) -> None:
        sent = self._timesync_sent
        self._timesync_sent = {k: v for k, v in sent.items() if monotonic_s - v < TIMESYNC_FORGET_S}
        self._timesync_sent[ts1] = monotonic_s

    def handle(self, msg) -> None:
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT" and self.target is None:
            if msg.type in _NOT_VEHICLES or msg.autopilot == MAV.MAV_AUTOPILOT_INVALID:
                return
            self.target = src
            if not self.vehicle.done():
                name = AUTOPILOTS.get(msg.autopilot)
                if name is None:
                    self.vehicle.set_exception(LinkError(
                        f"the vehicle's autopilot is MAV_AUTOPILOT {msg.autopilot}; this companion flies "
                        "ArduPilot (3) and PX4 (12)"))
                    return
                self.telemetry.autopilot = name
                self.vehicle.set_result(name)
        if src != self.target:
            return
        tel = self.telemetry
        tel.on_message()
        if kind == "HEARTBEAT":
            tel.on_heartbeat(self._mode_name(msg))
        elif kind == "ATTITUDE":  # rollspeed/pitchspeed/yawspeed are the body rates p, q, r
            tel.on_attitude(AttitudeSample(msg.time_boot_ms / 1000.0, msg.roll, msg.pitch, msg.yaw, msg.rollspeed,
                                           msg.pitchspeed, msg.yawspeed))
        elif kind == "LOCAL_POSITION_NED":
            tel.on_position(PositionSample(msg.time_boot_ms / 1000.0, msg.x, msg.y, -msg.z, msg.vx, msg.vy))
        elif kind == "TIMESYNC":
            sent = self._timesync_sent.pop(msg.ts1, None)
            if msg.tc1 != 0 and sent is not None:
                tel.on_timesync(sent, time.monotonic(), msg.tc1 * 1e-9)
        elif kind == "VFR_HUD":
            tel.on_airspeed(msg.airspeed)
        elif kind == "RC_CHANNELS":
            chans = tuple(getattr(msg, f"chan{i}_raw") for i in range(1, 19))
            tel.on_rc_channels(msg.time_boot_ms / 1000.0, chans[:min(msg.chancount, 18)])
        elif kind in ("GLOBAL_POSITION_INT", "SYSTEM_TIME"):
            tel.on_time(msg.time_boot_ms / 1000.0)
        elif kind == "COMMAND_ACK":
            _resolve(self._acks.pop(msg.command, []), msg.result)
        elif kind == "PARAM_VALUE":
            _resolve(self._params.pop(msg.param_id, []), float(msg.param_value))
        elif kind == "STATUSTEXT":
            self._statustext(msg)
        elif kind == "MISSION_CURRENT":
            tel.on_mission_current(msg.seq, msg.total)
            _resolve(self._mission.pop(("MISSION_CURRENT", msg.seq), []), msg.seq)
        elif kind == "MISSION_ITEM_REACHED":
            tel.on_mission_reached(msg.seq)
        elif kind == "HOME_POSITION":
            tel.on_home(Home(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.x, msg.y))
            if tel.home is not None:
                _resolve(self._mission.pop(("HOME_POSITION",), []), tel.home)
        elif kind in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK") and (
                getattr(msg, "mission_type", MAV.MAV_MISSION_TYPE_MISSION) == MAV.MAV_MISSION_TYPE_MISSION):
            self._mission_answer(kind, msg)

    def _mission_answer(self, kind: str, msg) -> None:
        if kind == "MISSION_COUNT":
            _resolve(self._mission.pop(("MISSION_COUNT",), []), msg.count)
        elif kind == "MISSION_ITEM_INT":
            item = Item(msg.seq, msg.frame, msg.command, msg.x, msg.y, msg.z)
            _resolve(self._mission.pop(("MISSION_ITEM_INT", msg.seq), []), item)
        elif msg.type != MAV.MAV_MISSION_ACCEPTED:  # the vehicle refused the transfer under way
            result = MAV.enums["MAV_MISSION_RESULT"].get(msg.type)
            err = LinkError(f"the vehicle refused the mission download: MISSION_ACK "
                            f"{result.name if result is not None else msg.type}")
            for key in [k for k in self._mission if k[0] in ("MISSION_COUNT", "MISSION_ITEM_INT")]:
                for fut in self._mission.pop(key):
                    if not fut.done():
                        fut.set_exception(err)

    def _statustext(self, msg) -> None:
        text = msg.text
        if msg.id:  # MAVLink 2 chunked text: the last chunk is shorter than 50 characters
            self._text_parts[msg.id] = self._text_parts.get(msg.id, "") + text
            if len(text) == STATUSTEXT_CHARS:
                return
            text = self._text_parts.pop(msg.id)
        self._on_text(msg.severity, text)

    def _mode_name(self, hb) -> str:
        if self.telemetry.autopilot == "px4":
            return mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode)
        names = mavutil.mode_mapping_bynumber(hb.type) or {}
        return names.get(hb.custom_mode, f"MODE({hb.custom_mode})")


def _resolve(futures: list[asyncio.Future], value) -> None:
    for fut in futures:
        if not fut.done():
            fut.set_result(value)


class MissionClient:
    """The requesting side of the mission protocol (download, MISSION_SET_CURRENT) on a
    pymavlink connection: each request sent, its answer waited for through the
    :class:`MavlinkInbox`, and asked again a few times."""

    def __init__(self, conn, inbox: MavlinkInbox) -> None:
        self._conn = conn
        self._inbox = inbox

    async def _ask(self, key: tuple, send: Callable[[], None], timeout_s: float, attempts: int):
        """Send, wait ``timeout_s`` for the answer ``key``, again up to ``attempts`` times;
        the answer, or None."""
        for _ in range(attempts):
            fut = self._inbox.expect_mission(*key)
            send()
            try:
                return await asyncio.wait_for(fut, timeout_s)
            except TimeoutError:
                continue
        return None

    async def download(self, target: tuple[int, int], timeout_s: float, attempts: int) -> tuple[list[Item], Home]:
        """:meth:`companion.link.base.VehicleLink.download_mission` from the vehicle ``target``."""
        sysid, compid = target
        mav, mission = self._conn.mav, MAV.MAV_MISSION_TYPE_MISSION
        home = self._inbox.telemetry.home
        if home is None:
            home = await self._ask(("HOME_POSITION",), lambda: mav.command_long_send(
                sysid, compid, MAV.MAV_CMD_REQUEST_MESSAGE, 0, MAV.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0),
                timeout_s, attempts)
            if home is None:
                raise LinkError(f"no HOME_POSITION from the vehicle ({attempts} requests, {timeout_s:g} s each): "
                                "its mission's latitudes and longitudes cannot be placed")
        count = await self._ask(("MISSION_COUNT",), lambda: mav.mission_request_list_send(sysid, compid, mission),
                                timeout_s, attempts)
        if count is None:
            raise LinkError(f"no MISSION_COUNT for {attempts} MISSION_REQUEST_LIST ({timeout_s:g} s each): the "
                            "vehicle does not answer the mission protocol")
        items = []
        for seq in range(count):
            item = await self._ask(("MISSION_ITEM_INT", seq), functools.partial(
                mav.mission_request_int_send, sysid, compid, seq, mission), timeout_s, attempts)
            if item is None:
                mav.mission_ack_send(sysid, compid, MAV.MAV_MISSION_OPERATION_CANCELLED, mission)
                raise LinkError(f"no MISSION_ITEM_INT {seq} of {count} for {attempts} MISSION_REQUEST_INT "
                                f"({timeout_s:g} s each): mission download abandoned")
            items.append(item)
        mav.mission_ack_send(sysid, compid, MAV.MAV_MISSION_ACCEPTED, mission)
        return items, home

    async def set_current(self, target: tuple[int, int], seq: int, timeout_s: float, attempts: int) -> bool:
        """MISSION_SET_CURRENT to ``target``; True once MISSION_CURRENT says ``seq``."""
        sysid, compid = target
        answer = await self._ask(("MISSION_CURRENT", seq), lambda: self._conn.mav.mission_set_current_send(
            sysid, compid, seq), timeout_s, attempts)
        return answer is not None


class PymavlinkLink(VehicleLink):
    """A companion's MAVLink link through pymavlink: the connection (opened here, the
    one place), the receive task feeding a :class:`MavlinkInbox`, and what the
    companion sends.

    About 160 lines, a little over the house's ~150: one short method per operation of
    :class:`VehicleLink` (a message sent, a command with its ACK, a rate, a parameter, a
    mode), each a few lines over the one connection; the parsing is the inbox's and the
    mission protocol :class:`MissionClient`'s."""

    def __init__(self, url: str, source_system: int = 1, source_component: int = MAV.MAV_COMP_ID_ONBOARD_COMPUTER,
                 signing_key: bytes | None = None):
        super().__init__()
        self.url = url
        self._conn = open_connection(url, source_system, source_component)
        if signing_key is not None:  # everything sent signed, nothing believed unless signed (companion.signing)
            enable_signing(self._conn, signing_key, link_id=0)
            self.refusals = Refusals()
        self._inbox = MavlinkInbox(self.telemetry, lambda severity, text: self.on_text(severity, text))
        self._missions = MissionClient(self._conn, self._inbox)
        self.bad_bytes = 0

    # -- receive -----------------------------------------------------------------------

    async def run(self) -> None:
        """Read the socket from the event loop's reader callback itself (no task to wake
        per datagram: in lockstep a datagram comes at every pause); a failure there ends
        this task with it."""
        loop = asyncio.get_running_loop()
        fd = self._conn.fd
        failed: asyncio.Future[None] = loop.create_future()

        def readable() -> None:
            try:
                self._drain()
            except Exception as err:  # noqa: BLE001 - raised below, in this task, as before
                loop.remove_reader(fd)
                if not failed.done():
                    failed.set_exception(err)

        loop.add_reader(fd, readable)
        try:
            await failed
        finally:
            loop.remove_reader(fd)

    def catch_up(self) -> None:
        self._drain()

    def _drain(self) -> None:
        """What waits on the socket, up to 2000 messages (more left: the reader fires
        again after the other callbacks ran)."""
        for msg in read_messages(self._conn, 2000):
            if msg.get_type() == "BAD_DATA":
                if self.refusals is None or not self.refusals.refused(msg, self._conn.mav.signing.secret_key):
                    self.bad_bytes += len(msg.get_msgbuf() or b"") or 1
                continue
            self._inbox.handle(msg)
        if self.refusals is not None:
            keep_up(self._conn.mav)
            report = self.refusals.report()
            if report is not None:
                self.on_note(report)

    # -- requests ----------------------------------------------------------------------

    async def wait_vehicle(self, timeout_s: float) -> str:
        try:
            return await asyncio.wait_for(asyncio.shield(self._inbox.vehicle), timeout_s)
        except TimeoutError:
            raise LinkError(f"no autopilot HEARTBEAT on {self.url} within {timeout_s:g} s") from None

    def _require_target(self) -> tuple[int, int]:
        if self._inbox.target is None:
            raise LinkError("no vehicle yet (no autopilot HEARTBEAT)")
        return self._inbox.target

    async def command(self, cmd: int, *params: float, timeout_s: float = 1.5) -> int | None:
        """COMMAND_LONG with retransmission; the MAV_RESULT, or None without an answer."""
        sysid, compid = self._require_target()
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(COMMAND_ATTEMPTS):
            fut = self._inbox.expect_ack(cmd)
            self._conn.mav.command_long_send(sysid, compid, cmd, attempt, *p)
            try:
                return await asyncio.wait_for(fut, timeout_s / COMMAND_ATTEMPTS)
            except TimeoutError:
                continue
        return None

    async def download_mission(self, timeout_s: float, attempts: int) -> tuple[list[Item], Home]:
        return await self._missions.download(self._require_target(), timeout_s, attempts)

    async def set_mission_current(self, seq: int, timeout_s: float, attempts: int) -> bool:
        return await self._missions.set_current(self._require_target(), seq, timeout_s, attempts)

    async def send_heartbeat(self) -> None:
        self._conn.mav.heartbeat_send(MAV.MAV_TYPE_ONBOARD_CONTROLLER, MAV.MAV_AUTOPILOT_INVALID, 0, 0,
                                      MAV.MAV_STATE_ACTIVE)

    async def send_statustext(self, severity: int, text: str, text_id: int, chunk_seq: int) -> None:
        self._conn.mav.statustext_send(severity, text.encode("ascii"), text_id, chunk_seq)

    async def send_named_float(self, time_s: float, name: str, value: float) -> None:
        self._conn.mav.named_value_float_send(_time_boot_ms(time_s), name.encode("ascii"), value)

    async def send_timesync(self) -> None:
        self._require_target()
        ts1 = time.monotonic_ns()
        self._inbox.timesync_sent(ts1, time.monotonic())
        self._conn.mav.timesync_send(0, ts1)

    async def request_rate(self, name: str, rate_hz: float, timeout_s: float) -> str | None:
        msg_id = getattr(MAV, f"MAVLINK_MSG_ID_{name}")
        result = await self.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz, timeout_s=timeout_s)
        if result == MAV.MAV_RESULT_ACCEPTED:
            return None
        return "no answer" if result is None else MAV.enums["MAV_RESULT"][result].name

    async def read_param(self, name: str, timeout_s: float) -> float | None:
        sysid, compid = self._require_target()
        for _ in range(COMMAND_ATTEMPTS):
            fut = self._inbox.expect_param(name)
            self._conn.mav.param_request_read_send(sysid, compid, name.encode(), -1)
            try:
                return await asyncio.wait_for(fut, timeout_s / COMMAND_ATTEMPTS)
            except TimeoutError:
                continue
        return None

    async def set_mode(self, mode: str, timeout_s: float) -> tuple[bool, str]:
        if self.telemetry.autopilot == "px4":
            if mode not in mavutil.px4_map:
                return False, f"PX4 has no mode {mode!r}"
            base, main, sub = mavutil.px4_map[mode]
            result = await self.command(MAV.MAV_CMD_DO_SET_MODE, base, main, sub, timeout_s=timeout_s)
        else:
            number = (mavutil.mode_mapping_byname(MAV.MAV_TYPE_FIXED_WING) or {}).get(mode)
            if number is None:
                return False, f"ArduPlane has no mode {mode!r}"
            result = await self.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number,
                                        timeout_s=timeout_s)
        if result == MAV.MAV_RESULT_ACCEPTED:
            self.telemetry.mode = mode  # acknowledged: the next heartbeat will say so too
            return True, ""
        return False, "no answer" if result is None else MAV.enums["MAV_RESULT"][result].name

    async def send_target(self, target: AttitudeTarget) -> None:
        sysid, compid = self._require_target()
        if target.pitch_rad is None and target.thrust is None:
            mask, pitch, thrust = ROLL_ONLY_TYPE_MASK, 0.0, 0.0
        elif target.pitch_rad is not None and target.thrust is not None:
            mask, pitch, thrust = ATTITUDE_THRUST_TYPE_MASK, target.pitch_rad, target.thrust
        else:
            raise ValueError("an attitude target commands pitch and thrust together, or neither")
        q = euler_to_quaternion(target.roll_rad, pitch, target.yaw_rad)
        self._conn.mav.set_attitude_target_send(_time_boot_ms(target.time_s), sysid, compid, mask, q, 0.0, 0.0, 0.0,
                                                thrust)
        self.targets_sent += 1

    async def close(self) -> None:
        self._conn.close()


def _time_boot_ms(time_s: float) -> int:
    """A vehicle time as MAVLink's time_boot_ms (uint32, wrapping)."""
    return int(round(time_s * 1000.0)) & 0xFFFFFFFF
