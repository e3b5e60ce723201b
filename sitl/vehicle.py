"""``sitl serve``: the simulated aircraft as a MAVLink 2 vehicle, with its camera.

One process, one loop, reading like the block diagram of a real autopilot on a bench:
MAVLink in -> :class:`sitl.autopilot.SimAutopilot` (modes, targets, failsafes, its
own navigation) -> sitl.dynamics (the same ``step`` the in-process sim flies) ->
telemetry, camera frames and truth scoring out.

MAVLink (pymavlink, MAVLink 2, system 1 component 1)
    Links: ``--mavlink URL``, repeatable, pymavlink connection strings (default
    ``udpin:127.0.0.1:14550``: the vehicle listens and answers every client that
    sends to it, so the companion connects with ``udpout:127.0.0.1:14550`` and a
    ground station can join on the same port; ``udpout:HOST:PORT`` pushes to a
    listener, e.g. MAVSDK's ``udpin://``). Port 0 picks a free port (see the ready
    file).

    Streams (vehicle-time rates, per link, changed with SET_MESSAGE_INTERVAL or the
    legacy REQUEST_DATA_STREAM): HEARTBEAT 1 Hz (MAV_TYPE_FIXED_WING; also at least
    once per wall-clock second, so a paused or slow simulation still looks alive),
    ATTITUDE 25 Hz, GLOBAL_POSITION_INT and LOCAL_POSITION_NED 10 Hz, VFR_HUD 4 Hz,
    GPS_RAW_INT 2 Hz, SYS_STATUS, SYSTEM_TIME, EXTENDED_SYS_STATE 1 Hz, HOME_POSITION
    0.5 Hz; ATTITUDE_QUATERNION on request. ATTITUDE's rollspeed/pitchspeed/yawspeed
    are the body rates p, q, r (as on ArduPilot and PX4), not Euler angle rates.
    Positions are NED from home = the config's ``home`` lat/lon (flat earth, metres to
    degrees on the WGS-84 equatorial radius).

    Message rates follow the profile (sitl.autopilot.message_interval): ArduPilot
    refuses (DENIED, and the STATUSTEXT "Requested rate for message ID n too fast.
    Increase SCHED_LOOP_RATE") an interval under 0.8 x SCHED_LOOP_RATE in whole ms, and
    keeps the rate it had; at ArduPlane's default loop of 50 Hz the fastest is 40 Hz.
    PX4 accepts any rate. Either way the SITL sends at most once per simulation step
    (``sim.dt_s``): a faster accepted rate is clamped to it and a STATUSTEXT says so.
    A link is one connection string: every UDP client of one ``udpin`` port shares it
    (one set of rates, every message to all of them), as an ArduPilot serial/UDP port
    shared through a router does. REQUEST_DATA_STREAM (ArduPilot) sets the rate of each
    message of a stream group on that link, replacing what SET_MESSAGE_INTERVAL asked
    there (a ground station joining the companion's port changes the companion's
    rates); it is capped at the loop's floor without refusal. PX4 ignores it.

    Commands (COMMAND_LONG and COMMAND_INT, answered by COMMAND_ACK): DO_SET_MODE (an
    unknown or unsimulated mode is FAILED; PX4 OFFBOARD without a setpoint stream
    TEMPORARILY_REJECTED), SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL and
    REQUEST_MESSAGE(MESSAGE_INTERVAL, id) (answered with MESSAGE_INTERVAL),
    REQUEST_MESSAGE (any stream plus AUTOPILOT_VERSION and HOME_POSITION; others
    UNSUPPORTED), REQUEST_AUTOPILOT_CAPABILITIES,
    NAV_RETURN_TO_LAUNCH, NAV_LOITER_UNLIM, MISSION_START, COMPONENT_ARM_DISARM (arming
    is a no-op, the aircraft starts airborne; disarming in flight is DENIED); anything
    else UNSUPPORTED. Also SET_MODE (acknowledged like ArduPilot does, command 11),
    PARAM_REQUEST_READ / PARAM_REQUEST_LIST / PARAM_SET (echoed by PARAM_VALUE with
    the value in force; a refused value is left unchanged and explained in a
    STATUSTEXT), TIMESYNC (answered, vehicle clock in ns), SET_ATTITUDE_TARGET (see
    sitl.autopilot for each profile's rules). Malformed bytes are counted and skipped.

Time (``--speedup N``, ``--lockstep``)
    The vehicle clock starts at 0 (time_boot_ms) and advances in ``sim.dt_s`` steps:
    paced to the wall clock times N, or, in lockstep, exactly as the companion allows:
    the SITL pauses at every frame it sends and at the time the companion last
    granted, and goes on when the companion answers (protocol in
    companion.link.framing). Lockstep starts paused at t = 0 until the companion's
    camera client connects; if that client leaves, the SITL runs free at N x and says
    so, and re-engages lockstep when a client connects again.

Outputs for ``sitl fly`` and tests: ``--ready-file`` (JSON with the bound ports,
written once everything listens), ``--record DIR`` (truth.csv: the true state every
step; sitl.json: truth scoring, events, counters), ``--tlog FILE`` (every message sent
on the first link and every message received, with vehicle-clock timestamps, readable
by pymavlink's mavlogdump.py), ``--wait-at-end`` (at the end of the run, write the
records, then keep answering MAVLink with the clock stopped until SIGTERM, so that a
companion stopped after the run can still hand control back and have it confirmed).
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from struct import error as struct_error
from typing import TYPE_CHECKING

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: MAVLink 2 on the wire

from pymavlink import mavutil

from companion.config import MissionConfig
from companion.link.base import LinkError
from companion.link.mavlink import open_connection, read_messages
from companion.link.quaternion import euler_to_quaternion
from companion.recorder import escape
from sitl import autopilot as ap
from sitl.truth import TruthRecorder
from sitl.world import World

if TYPE_CHECKING:
    from sitl.camera import Renderer
    from sitl.frames import FrameServer, MjpegServer

MAV = mavutil.mavlink
if MAV.WIRE_PROTOCOL_VERSION != "2.0":
    raise ImportError("pymavlink was imported for MAVLink 1 before sitl.vehicle: set MAVLINK20=1 before importing it")

SYSTEM_ID = 1
COMPONENT_ID = MAV.MAV_COMP_ID_AUTOPILOT1
EARTH_RADIUS_M = 6378137.0
LOCKSTEP_TIMEOUT_S = 10.0
"""Lockstep: a companion that does not answer a SYNC within this long is disconnected."""
TARGET_WAIT_S = 1.0
"""Lockstep: how long to wait for announced SET_ATTITUDE_TARGETs to arrive over UDP."""
WALL_HEARTBEAT_S = 1.0
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255  # "4.5.0 official", ArduPilot style

DEFAULT_RATES_HZ: dict[int, float] = {
    MAV.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    MAV.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    MAV.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    MAV.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE: 25.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.0,
    MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    MAV.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    MAV.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}
"""Every message the vehicle can stream, with its default rate (0 = on request)."""
ONE_SHOT = (MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)
"""Messages REQUEST_MESSAGE can ask for besides the streams."""
STATE_MESSAGES = (
    MAV.MAVLINK_MSG_ID_ATTITUDE, MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, MAV.MAVLINK_MSG_ID_VFR_HUD,
)
"""Sent at once to a client that appears, so it has a full state without waiting."""
LEGACY_STREAMS = {
    MAV.MAV_DATA_STREAM_EXTENDED_STATUS: (MAV.MAVLINK_MSG_ID_SYS_STATUS, MAV.MAVLINK_MSG_ID_GPS_RAW_INT),
    MAV.MAV_DATA_STREAM_POSITION: (MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    MAV.MAV_DATA_STREAM_EXTRA1: (MAV.MAVLINK_MSG_ID_ATTITUDE,),
    MAV.MAV_DATA_STREAM_EXTRA2: (MAV.MAVLINK_MSG_ID_VFR_HUD,),
    MAV.MAV_DATA_STREAM_EXTRA3: (MAV.MAVLINK_MSG_ID_SYSTEM_TIME, MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
}
"""REQUEST_DATA_STREAM groups (as ArduPilot groups them, for ground stations that use it)."""

_SENSORS = (
    MAV.MAV_SYS_STATUS_SENSOR_3D_GYRO | MAV.MAV_SYS_STATUS_SENSOR_3D_ACCEL | MAV.MAV_SYS_STATUS_SENSOR_3D_MAG
    | MAV.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | MAV.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | MAV.MAV_SYS_STATUS_SENSOR_GPS | MAV.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | MAV.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | MAV.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | MAV.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | MAV.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
_CAPABILITIES = (
    MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | MAV.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | MAV.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | MAV.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
)


def ned_to_global(north_m: float, east_m: float, home_lat_deg: float, home_lon_deg: float) -> tuple[float, float]:
    """Flat-earth NED offset from home -> latitude, longitude in degrees."""
    lat = home_lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home_lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))))
    return lat, lon


# --------------------------------------------------------------------------- telemetry


class Telemetry:
    """Builds the vehicle's messages from an autopilot snapshot."""

    def __init__(self, config: MissionConfig, profile: ap.Profile, epoch_us: int):
        self._home = config.home
        self._profile = profile
        self._epoch_us = epoch_us
        self._mav = MAV.MAVLink(None, SYSTEM_ID, COMPONENT_ID)

    def build(self, msg_id: int, s: ap.Snapshot):
        m = self._mav
        t_ms = int(round(s.time_s * 1000.0))
        if msg_id == MAV.MAVLINK_MSG_ID_HEARTBEAT:
            base = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV.MAV_MODE_FLAG_SAFETY_ARMED | s.base_flags
            return m.heartbeat_encode(MAV.MAV_TYPE_FIXED_WING, self._profile.mav_autopilot, base, s.custom_mode,
                                      MAV.MAV_STATE_ACTIVE)
        if msg_id == MAV.MAVLINK_MSG_ID_ATTITUDE:
            # rollspeed, pitchspeed, yawspeed are body rates p, q, r, as ArduPilot and PX4 fill them
            return m.attitude_encode(t_ms, s.roll_rad, s.pitch_rad, s.heading_rad, s.p_rad_s, s.q_rad_s, s.r_rad_s)
        if msg_id == MAV.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q = euler_to_quaternion(s.roll_rad, s.pitch_rad, s.heading_rad)
            return m.attitude_quaternion_encode(t_ms, *q, s.p_rad_s, s.q_rad_s, s.r_rad_s)
        vn, ve, vd = s.velocity_ned_m_s
        if msg_id == MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return m.local_position_ned_encode(t_ms, s.north_m, s.east_m, -s.altitude_m, vn, ve, vd)
        lat, lon = ned_to_global(s.north_m, s.east_m, self._home.lat_deg, self._home.lon_deg)
        heading_cdeg = int(round(math.degrees(s.heading_rad) * 100.0)) % 36000
        amsl_m = self._home.alt_amsl_m + s.altitude_m
        if msg_id == MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return m.global_position_int_encode(
                t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(amsl_m * 1000)),
                int(round(s.altitude_m * 1000)), int(round(vn * 100)), int(round(ve * 100)), int(round(vd * 100)),
                heading_cdeg)
        if msg_id == MAV.MAVLINK_MSG_ID_GPS_RAW_INT:
            ground = math.hypot(vn, ve)
            course = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000
            return m.gps_raw_int_encode(int(s.time_s * 1e6), MAV.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
                                        int(round(lon * 1e7)), int(round(amsl_m * 1000)), 80, 120,
                                        int(round(ground * 100)), course, 14)
        if msg_id == MAV.MAVLINK_MSG_ID_VFR_HUD:
            return m.vfr_hud_encode(s.airspeed_m_s, math.hypot(vn, ve), heading_cdeg // 100,
                                    int(round(s.throttle * 100)), amsl_m, -vd)
        if msg_id == MAV.MAVLINK_MSG_ID_SYS_STATUS:
            return m.sys_status_encode(_SENSORS, _SENSORS, _SENSORS, 250, 12600, 850, 80, 0, 0, 0, 0, 0, 0)
        if msg_id == MAV.MAVLINK_MSG_ID_SYSTEM_TIME:
            return m.system_time_encode(self._epoch_us + int(s.time_s * 1e6), t_ms)
        if msg_id == MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return m.extended_sys_state_encode(MAV.MAV_VTOL_STATE_UNDEFINED, MAV.MAV_LANDED_STATE_IN_AIR)
        if msg_id == MAV.MAVLINK_MSG_ID_HOME_POSITION:
            return m.home_position_encode(int(round(self._home.lat_deg * 1e7)), int(round(self._home.lon_deg * 1e7)),
                                          int(round(self._home.alt_amsl_m * 1000)), 0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0),
                                          0.0, 0.0, 0.0, int(s.time_s * 1e6))
        if msg_id == MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return m.autopilot_version_encode(_CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                              0, 0, 0x5349544C)  # uid "SITL"
        raise KeyError(msg_id)


# --------------------------------------------------------------------------- one link


class Link:
    """One MAVLink connection with its own stream intervals."""

    def __init__(self, url: str, default_rates_hz: dict[int, float]):
        self.url = url
        self.conn = open_connection(url, SYSTEM_ID, COMPONENT_ID)
        self.interval_s: dict[int, float | None] = {
            mid: (1.0 / hz if hz > 0 else None) for mid, hz in default_rates_hz.items()
        }
        self.next_due: dict[int, float] = dict.fromkeys(default_rates_hz, 0.0)
        self.bad_bytes = 0
        self.known_clients = 0
        self.legacy_ignored_said = False

    @property
    def address(self) -> str:
        """The URL with the port actually bound (udpin/tcpin with port 0)."""
        kind = self.url.split(":", 1)[0]
        port = getattr(self.conn, "port", None)
        if kind in ("udpin", "udp", "tcpin") and port is not None and hasattr(port, "getsockname"):
            host, bound = port.getsockname()[:2]
            return f"{kind}:{host}:{bound}"
        return self.url

    def fileno(self) -> int:
        return self.conn.fd

    def clients(self) -> int:
        return len(getattr(self.conn, "clients", ()))

    def send(self, msg) -> bytes:
        self.conn.mav.send(msg)
        return msg.get_msgbuf()

    def close(self) -> None:
        self.conn.close()


# --------------------------------------------------------------------------- the server


@dataclass
class ServeOptions:
    links: list[str] = field(default_factory=lambda: ["udpin:127.0.0.1:14550"])
    camera_port: int | None = 5600
    """None: no frame stream."""
    mjpeg_port: int | None = 8090
    """None: no MJPEG view."""
    speedup: float = 1.0
    lockstep: bool = False
    duration_s: float | None = None
    """Stop at this vehicle time (None: run until interrupted)."""
    stop_after_mission: Path | None = None
    """The companion's events.log: stop ``sim.after_mission_s`` (vehicle time) after its
    brain logs the mission complete there (None: no such stop)."""
    record_dir: Path | None = None
    tlog: Path | None = None
    ready_file: Path | None = None
    profile: str | None = None
    """Override the config's autopilot.profile."""
    wait_at_end: bool = False
    """At the end of the run, write the records and keep answering MAVLink (clock
    stopped) until SIGTERM, so the companion can hand control back to a live vehicle."""


class VehicleServer:
    """The ``sitl serve`` process: one autopilot, its links, its camera, its clock."""

    def __init__(self, config: MissionConfig, options: ServeOptions, log=print):
        self.config = config
        self.options = options
        self._log = log
        self.profile = ap.PROFILES[options.profile or config.autopilot.profile]
        self.autopilot = ap.SimAutopilot(config, self.profile)
        self.dt_s = config.sim.dt_s
        self._epoch_us = int(time.time() * 1e6)
        self.telemetry = Telemetry(config, self.profile, self._epoch_us)
        self.links = [Link(url, DEFAULT_RATES_HZ) for url in options.links]
        self.world = World.from_config(config.world, config.vehicle.altitude_m)
        t0 = self.autopilot.truth
        self.truth = TruthRecorder(config, self.world, t0.north_m, t0.east_m, options.record_dir)
        self._companion_events = CompanionMissionWatch(options.stop_after_mission)
        self.frames: FrameServer | None = None
        self.mjpeg: MjpegServer | None = None
        self.renderer: Renderer | None = None
        self._text_id = 0
        if options.camera_port is not None or options.mjpeg_port is not None:
            from sitl import frames

            if options.camera_port is not None:
                self.frames = frames.FrameServer(port=options.camera_port, log=self._note)
            if options.mjpeg_port is not None:
                self.mjpeg = frames.MjpegServer(port=options.mjpeg_port)
        self._frame_period_s = 1.0 / config.camera.frame_rate_hz
        self._next_frame_s = 0.0
        self._frame_seq = 0
        self._last_mjpeg_wall = 0.0
        self._grant_until_s = 0.0
        self._lockstep_seen_client = False
        self._targets_in = 0
        self._last_wall_heartbeat = 0.0
        self._attitude_sent_s: float | None = None
        """Vehicle time of the last ATTITUDE that went out on every link (lockstep marker)."""
        self._end_s = options.duration_s
        self._stop: str | None = None
        self._tlog = open(options.tlog, "wb") if options.tlog else None
        self._wall_start = time.monotonic()
        self.messages_in = 0
        self.render_errors = 0

    # -- logging -----------------------------------------------------------------------

    def _note(self, text: str) -> None:
        t = self.autopilot.time_s
        self.truth.event(t, text)
        self._log(f"[{t:8.2f}] {escape(text)}")  # one line per note, whatever it quotes

    def _tlog_write(self, buf: bytes) -> None:
        if self._tlog is not None:
            stamp = self._epoch_us + int(self.autopilot.time_s * 1e6)
            self._tlog.write(stamp.to_bytes(8, "big") + buf)

    # -- sending -----------------------------------------------------------------------

    def _send(self, link: Link, msg) -> None:
        buf = link.send(msg)
        if link is self.links[0]:
            self._tlog_write(buf)

    def _broadcast(self, msg) -> None:
        for link in self.links:
            self._send(link, msg)

    def _statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT, in MAVLink 2 chunks of 50 characters when longer (id != 0)."""
        self._note(f"STATUSTEXT {text}")
        data = text.encode("utf-8", "replace")
        chunks = [data[i:i + 50] for i in range(0, len(data), 50)] or [b""]
        text_id = 0
        if len(chunks) > 1:
            self._text_id = self._text_id % 65535 + 1
            text_id = self._text_id
        for i, chunk in enumerate(chunks):
            self._broadcast(MAV.MAVLink_statustext_message(severity, chunk, text_id, i))

    def _flush_texts(self) -> None:
        texts, self.autopilot.texts = self.autopilot.texts, []
        for severity, text in texts:
            self._statustext(int(severity), text)

    def _stream(self, link: Link, msg_id: int) -> None:
        self._send(link, self.telemetry.build(msg_id, self.autopilot.snapshot()))

    def _send_due_streams(self, t: float) -> None:
        snap = None
        built: dict[int, object] = {}
        for link in self.links:
            for msg_id, interval in link.interval_s.items():
                if interval is None or link.next_due[msg_id] > t + 1e-9:
                    continue
                due = link.next_due[msg_id] + interval
                link.next_due[msg_id] = due if due > t else t + interval
                if msg_id not in built:
                    snap = snap or self.autopilot.snapshot()
                    built[msg_id] = self.telemetry.build(msg_id, snap)
                self._send(link, built[msg_id])
                if msg_id == MAV.MAVLINK_MSG_ID_HEARTBEAT:
                    self._last_wall_heartbeat = time.monotonic()
        self._attitude_sent_s = t if len(self.links) == 1 and MAV.MAVLINK_MSG_ID_ATTITUDE in built else None

    def _wall_heartbeat(self) -> None:
        if self._end_s is None or self._end_s > self.autopilot.time_s:
            done_s = self._companion_events.poll()
            if done_s is not None:
                self._note(f"companion: mission complete at t={done_s:.2f} s: the run ends "
                           f"{self.config.sim.after_mission_s:g} s after it")
                end = done_s + self.config.sim.after_mission_s
                self._end_s = end if self._end_s is None else min(self._end_s, end)
        if time.monotonic() - self._last_wall_heartbeat >= WALL_HEARTBEAT_S:
            self._broadcast(self.telemetry.build(MAV.MAVLINK_MSG_ID_HEARTBEAT, self.autopilot.snapshot()))
            self._last_wall_heartbeat = time.monotonic()

    # -- receiving ---------------------------------------------------------------------

    def _poll(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for input and handle all that is ready."""
        rlist: list = list(self.links)
        wlist: list = []
        if self.frames is not None:
            rlist += self.frames.read_fds()
            wlist += self.frames.write_fds()
        try:
            readable, writable, _ = select.select(rlist, wlist, [], max(0.0, timeout_s))
        except InterruptedError:
            return
        for obj in readable:
            if isinstance(obj, Link):
                self._read_link(obj)
            elif self.frames is not None:
                self.frames.handle_readable(obj)
        if writable and self.frames is not None:
            self.frames.handle_writable()
        self._flush_texts()

    def _read_link(self, link: Link) -> None:
        for msg in read_messages(link.conn, 1000):  # bounded: a flood cannot starve the simulation
            if msg.get_type() == "BAD_DATA":
                link.bad_bytes += len(msg.get_msgbuf() or b"") or 1
                continue
            self.messages_in += 1
            self._tlog_write(msg.get_msgbuf())
            try:
                self._handle(link, msg)
            except (ValueError, TypeError, OverflowError, struct_error) as err:
                self._statustext(MAV.MAV_SEVERITY_WARNING, f"{msg.get_type()} ignored: {err}")
        if link.clients() > link.known_clients:
            link.known_clients = link.clients()
            self._send(link, self.telemetry.build(MAV.MAVLINK_MSG_ID_HEARTBEAT, self.autopilot.snapshot()))
            for msg_id in STATE_MESSAGES:
                self._stream(link, msg_id)

    @staticmethod
    def _for_us(msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, SYSTEM_ID) and tc in (0, COMPONENT_ID)

    def _handle(self, link: Link, msg) -> None:
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            self._targets_in += 1
            if self._for_us(msg):
                self.autopilot.attitude_target(msg.type_mask, tuple(msg.q), msg.thrust)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_us(msg):
                self._command(link, msg)
        elif kind == "SET_MODE":
            if msg.target_system in (0, SYSTEM_ID):
                result, _ = self.autopilot.request_custom_mode(msg.custom_mode)
                self._ack(link, msg, MAV.MAVLINK_MSG_ID_SET_MODE, result)
        elif kind == "PARAM_REQUEST_LIST":
            if self._for_us(msg):
                for i in range(len(self.autopilot.params)):
                    self._param_value(link, i)
        elif kind == "PARAM_REQUEST_READ":
            if self._for_us(msg):
                self._param_read(link, msg)
        elif kind == "PARAM_SET":
            if self._for_us(msg):
                name = _param_name(msg.param_id)
                if self.autopilot.params.get(name) is None:
                    self._statustext(MAV.MAV_SEVERITY_WARNING, f"PARAM_SET: no parameter {name!r}")
                    return
                self.autopilot.set_param(name, msg.param_value)
                self._param_value(link, self.autopilot.params.index(name))
        elif kind == "REQUEST_DATA_STREAM":
            if self._for_us(msg):
                self._legacy_stream(link, msg)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                now_ns = int(round(self.autopilot.time_s * 1e9))
                self._send(link, MAV.MAVLink_timesync_message(now_ns, msg.ts1))

    def _ack(self, link: Link, msg, command: int, result: int) -> None:
        self._send(link, MAV.MAVLink_command_ack_message(command, int(result), 0, 0, msg.get_srcSystem(),
                                                          msg.get_srcComponent()))

    def _command(self, link: Link, msg) -> None:
        cmd = msg.command
        p = (msg.param1, msg.param2, msg.param3, msg.param4)
        result = ap.Result.UNSUPPORTED
        after = None
        if cmd == MAV.MAV_CMD_DO_SET_MODE:
            if self.profile is ap.PX4:
                result, _ = self.autopilot.request_custom_mode((int(p[1]) << 16) | (int(p[2]) << 24))
            elif int(p[0]) & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result, _ = self.autopilot.request_custom_mode(int(p[1]))
            else:
                self._statustext(MAV.MAV_SEVERITY_WARNING,
                                 "DO_SET_MODE needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and a custom mode")
                result = ap.Result.FAILED
        elif cmd == MAV.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(link, int(p[0]), p[1])
        elif cmd == MAV.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(p[0])
            if msg_id in link.interval_s:
                interval = link.interval_s[msg_id]
                after = MAV.MAVLink_message_interval_message(msg_id, -1 if interval is None else
                                                             int(round(interval * 1e6)))
                result = ap.Result.ACCEPTED
        elif cmd == MAV.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p[0])
            if msg_id == MAV.MAVLINK_MSG_ID_MESSAGE_INTERVAL and int(p[1]) in link.interval_s:
                interval = link.interval_s[int(p[1])]  # the current way to GET_MESSAGE_INTERVAL
                after = MAV.MAVLink_message_interval_message(int(p[1]), -1 if interval is None else
                                                             int(round(interval * 1e6)))
                result = ap.Result.ACCEPTED
            elif msg_id in DEFAULT_RATES_HZ or msg_id in ONE_SHOT:
                after = self.telemetry.build(msg_id, self.autopilot.snapshot())
                result = ap.Result.ACCEPTED
        elif cmd == MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            after = self.telemetry.build(MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION, self.autopilot.snapshot())
            result = ap.Result.ACCEPTED
        elif cmd == MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result, _ = self.autopilot.request_mode(self.profile.rtl_mode)
        elif cmd == MAV.MAV_CMD_NAV_LOITER_UNLIM:
            result, _ = self.autopilot.request_mode(self.profile.loiter_mode)
        elif cmd == MAV.MAV_CMD_MISSION_START:
            result, _ = self.autopilot.request_mode(self.profile.initial_mode)
        elif cmd == MAV.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                result = ap.Result.ACCEPTED
            else:
                self._statustext(MAV.MAV_SEVERITY_WARNING, "Disarm refused: the aircraft is flying")
                result = ap.Result.DENIED
        self._ack(link, msg, cmd, result)
        if after is not None:
            self._send(link, after)

    def _set_interval(self, link: Link, msg_id: int, interval_us: float) -> ap.Result:
        """SET_MESSAGE_INTERVAL on one link, answered by the profile's rule
        (sitl.autopilot.message_interval); the SITL then sends at most once per step."""
        if msg_id not in link.interval_s:
            self.autopilot.say(ap.Severity.WARNING, f"SET_MESSAGE_INTERVAL: message {msg_id} is not streamed")
            return ap.Result.UNSUPPORTED
        answer = ap.message_interval(self.profile, msg_id, interval_us, self.autopilot.loop_rate_hz)
        if answer.text is not None:  # queued, so it follows the COMMAND_ACK as ArduPilot's does
            self.autopilot.say(answer.severity, answer.text)
        if answer.result != ap.Result.ACCEPTED:
            return answer.result
        if answer.default:
            hz = DEFAULT_RATES_HZ[msg_id]
            self._set_stream(link, msg_id, 1.0 / hz if hz > 0 else None)
        else:
            self._set_stream(link, msg_id, answer.interval_s, say_clamped=True)
        return ap.Result.ACCEPTED

    def _set_stream(self, link: Link, msg_id: int, interval_s: float | None, say_clamped: bool = False) -> None:
        if interval_s is not None and interval_s < self.dt_s - 1e-12:
            if say_clamped:
                self.autopilot.say(ap.Severity.INFO, f"Message {msg_id} interval clamped to "
                                                     f"{self.dt_s * 1e3:g} ms (the simulation step)")
            interval_s = self.dt_s
        link.interval_s[msg_id] = interval_s
        link.next_due[msg_id] = self.autopilot.time_s

    def _legacy_stream(self, link: Link, msg) -> None:
        """REQUEST_DATA_STREAM: ArduPilot sets the rate of each message of the group on
        this link, replacing what SET_MESSAGE_INTERVAL asked there; PX4 ignores it."""
        if not self.profile.legacy_streams:
            if not link.legacy_ignored_said:
                link.legacy_ignored_said = True
                self.autopilot.say(ap.Severity.INFO, "REQUEST_DATA_STREAM ignored (PX4 does): use SET_MESSAGE_INTERVAL")
            return
        if msg.start_stop not in (0, 1):
            return
        rate = msg.req_message_rate if msg.start_stop == 1 else 0
        interval = ap.stream_group_interval_s(rate, self.autopilot.loop_rate_hz)
        groups = LEGACY_STREAMS.values() if msg.req_stream_id == MAV.MAV_DATA_STREAM_ALL else (
            LEGACY_STREAMS.get(msg.req_stream_id, ()),)
        for group in groups:
            for msg_id in group:
                self._set_stream(link, msg_id, interval)

    def _param_value(self, link: Link, index: int) -> None:
        p = self.autopilot.params.by_index(index)
        if p is None:
            return
        self._send(link, MAV.MAVLink_param_value_message(p.name.encode(), p.value, MAV.MAV_PARAM_TYPE_REAL32,
                                                          len(self.autopilot.params), index))

    def _param_read(self, link: Link, msg) -> None:
        params = self.autopilot.params
        if msg.param_index >= 0:
            if params.by_index(msg.param_index) is None:
                self._statustext(MAV.MAV_SEVERITY_WARNING, f"PARAM_REQUEST_READ: no parameter index {msg.param_index}")
                return
            self._param_value(link, msg.param_index)
            return
        name = _param_name(msg.param_id)
        if params.get(name) is None:
            self._statustext(MAV.MAV_SEVERITY_WARNING, f"PARAM_REQUEST_READ: no parameter {name!r}")
            return
        self._param_value(link, params.index(name))

    # -- camera ------------------------------------------------------------------------

    def _camera_wanted(self) -> bool:
        if self.frames is not None and self.frames.connected:
            return True
        return self.mjpeg is not None and self.mjpeg.watched() and (
            time.monotonic() - self._last_mjpeg_wall >= 1.0 / 15.0)

    def _render(self):
        from sitl.camera import CameraPose, Renderer  # OpenCV only once a frame is wanted

        if self.renderer is None:
            self.renderer = Renderer(self.config.camera, self.config.sensor, self.world)
        s = self.autopilot.snapshot()
        return self.renderer.render(CameraPose(s.north_m, s.east_m, s.altitude_m, s.heading_rad, s.roll_rad,
                                               s.pitch_rad))

    def _send_frame(self, t: float, lockstep: bool) -> bool:
        try:
            image = self._render()
        except Exception as err:  # noqa: BLE001 - a renderer bug must not bring the vehicle down: the frame is lost
            self.render_errors += 1
            if self.render_errors <= 3:
                self._note(f"camera: frame at t={t:.2f} s not rendered ({type(err).__name__}: {err})")
            self._frame_seq += 1
            return False
        sent = False
        if self.frames is not None and self.frames.connected:
            sent = self.frames.send_frame(self._frame_seq, int(round(t * 1e6)), image, lockstep)
        if self.mjpeg is not None and self.mjpeg.watched():
            self._last_mjpeg_wall = time.monotonic()
            self.mjpeg.publish(image, f"t={t:7.2f} s  {self.autopilot.mode.name}  #{self._frame_seq}")
        self._frame_seq += 1
        return sent

    # -- lockstep ----------------------------------------------------------------------

    def _lockstep_engaged(self) -> bool:
        if not self.options.lockstep or self.frames is None:
            return False
        return self.frames.connected or not self._lockstep_seen_client

    def _pause(self, t: float, frame_sent: bool, frames: FrameServer) -> None:
        """Lockstep: stay at vehicle time t until the companion's GRANT."""
        connections = frames.connections
        while not frames.connected and self._stop is None:
            self._poll(0.05)
            self._wall_heartbeat()
        if self._stop is not None:
            return
        if frames.connections != connections or not self._lockstep_seen_client:
            self._lockstep_seen_client = True
            self._note(f"lockstep: companion connected, paused at t={t:.2f} s until it answers each frame")
            if not frame_sent:
                self._send_frame(t, lockstep=True)
        if self._attitude_sent_s != t:  # the marker: every link's last message stamped t
            self._broadcast(self.telemetry.build(MAV.MAVLINK_MSG_ID_ATTITUDE, self.autopilot.snapshot()))
        frames.send_sync(int(round(t * 1e6)))
        deadline = time.monotonic() + LOCKSTEP_TIMEOUT_S
        while not frames.grants and frames.connected and self._stop is None:
            if time.monotonic() > deadline:
                frames.drop(f"no GRANT within {LOCKSTEP_TIMEOUT_S:g} s of SYNC at t={t:.2f} s")
                break
            self._poll(0.05)
            self._wall_heartbeat()
        if not frames.grants:
            if self._stop is None:
                self._note(f"lockstep: companion gone, running free at {self.options.speedup:g}x")
                self._reanchor()
            return
        until_us, targets_sent = frames.grants.popleft()
        deadline = time.monotonic() + TARGET_WAIT_S
        while self._targets_in < targets_sent and time.monotonic() < deadline:
            self._poll(0.002)
        if self._targets_in < targets_sent:
            self._note(f"lockstep: {targets_sent - self._targets_in} announced SET_ATTITUDE_TARGET never arrived")
            self._targets_in = targets_sent
        self._grant_until_s = until_us * 1e-6

    # -- the loop ----------------------------------------------------------------------

    def _score(self, before) -> None:
        s = self.autopilot.truth
        lon = self.autopilot.longitudinal
        row = (self.autopilot.time_s, s.north_m, s.east_m, lon.altitude_m, s.heading_rad, s.roll_rad,
               lon.pitch_rad, lon.airspeed_m_s, self.autopilot.roll_cmd_rad, self.autopilot.mode.name)
        for ev in self.truth.step(before.north_m, before.east_m, row):
            self._note(ev)

    def _tick(self) -> None:
        """Everything at vehicle time t, then one step to t + dt."""
        t = self.autopilot.time_s
        if self._end_s is not None and t >= self._end_s - 1e-9:
            self._stop = "end of run"
            return
        self._send_due_streams(t)
        lockstep = self._lockstep_engaged()
        frame_sent = False
        if t + 1e-9 >= self._next_frame_s:
            self._next_frame_s += self._frame_period_s
            if self._camera_wanted():
                frame_sent = self._send_frame(t, lockstep)
        if lockstep and self.frames is not None and (
                frame_sent or t >= self._grant_until_s - 1e-9 or not self.frames.connected):
            self._pause(t, frame_sent, self.frames)
            if self._stop is not None:
                return
        before = self.autopilot.truth
        self.autopilot.step(self.dt_s)
        self._score(before)
        self._flush_texts()

    def _reanchor(self) -> None:
        self._anchor = (time.monotonic(), self.autopilot.time_s)

    def _write_ready(self) -> None:
        info = {
            "pid": os.getpid(),
            "profile": self.profile.name,
            "mavlink": [link.address for link in self.links],
            "camera": f"tcp://{self.frames.host}:{self.frames.port}" if self.frames else None,
            "mjpeg": f"http://{self.mjpeg.host}:{self.mjpeg.port}/" if self.mjpeg else None,
            "lockstep": self.options.lockstep,
            "speedup": self.options.speedup,
        }
        self._log("SITL ready: " + "  ".join(f"{k}={v}" for k, v in info.items() if k != "pid"))
        if self.options.ready_file is not None:
            tmp = Path(str(self.options.ready_file) + ".tmp")
            tmp.write_text(json.dumps(info))
            tmp.replace(self.options.ready_file)

    def stop(self, reason: str = "stopped") -> None:
        """Ask :meth:`run` to end (from another thread); it returns within one poll."""
        self._stop = reason

    def run(self) -> None:
        """Serve until the end of the run or SIGINT/SIGTERM (main thread only); then
        write the records."""
        def on_signal(signum, _frame):
            self._stop = signal.Signals(signum).name

        main = threading.current_thread() is threading.main_thread()
        previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
        try:
            self._write_ready()
            self._reanchor()
            lag_warned = False
            while self._stop is None:
                if self._lockstep_engaged():
                    self._tick()  # its pauses read the links
                    continue
                wall0, t0 = self._anchor
                now = time.monotonic()
                allowed = t0 + (now - wall0) * self.options.speedup
                t = self.autopilot.time_s
                if t <= allowed + 1e-9:
                    self._tick()
                    if allowed - t > 1.0 * self.options.speedup:
                        if not lag_warned:
                            self._note(f"running slower than {self.options.speedup:g}x real time; re-anchoring")
                            lag_warned = True
                        self._reanchor()
                    self._poll(0.0)
                else:
                    self._poll((t - allowed) / self.options.speedup)
                self._wall_heartbeat()
            if self._stop == "end of run" and self.options.wait_at_end:
                self._hold_at_end()
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
            self._note(f"stopping: {self._stop}")
            self._write_records()
            self.close()

    def _hold_at_end(self) -> None:
        """The run is over (records written): the clock stays, MAVLink is still answered
        (a companion can hand control back) until SIGINT/SIGTERM or :meth:`stop`."""
        self._note("run over: records written; clock stopped, still answering MAVLink until SIGTERM")
        self._write_records()
        self._stop = None
        while self._stop is None:
            self._poll(0.1)
            self._wall_heartbeat()

    def _write_records(self) -> None:
        wall = time.monotonic() - self._wall_start
        self.truth.write({
            "scenario": self.config.scenario,
            "profile": self.profile.name,
            "waypoints_total": len(self.config.mission.waypoints_ne_m),
            "sim_time_s": round(self.autopilot.time_s, 6),
            "wall_time_s": round(wall, 3),
            "stop_reason": self._stop,
            "lockstep": self.options.lockstep,
            "speedup": self.options.speedup,
            "frames_sent": self.frames.frames_sent if self.frames else 0,
            "frames_dropped": self.frames.frames_dropped if self.frames else 0,
            "render_errors": self.render_errors,
            "mavlink_messages_in": self.messages_in,
            "mavlink_bad_bytes": sum(link.bad_bytes for link in self.links),
        })

    def close(self) -> None:
        self.truth.close()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        for link in self.links:
            link.close()
        if self.frames is not None:
            self.frames.close()
        if self.mjpeg is not None:
            self.mjpeg.close()


class CompanionMissionWatch:
    """Reads a companion's events.log as it grows (``sitl fly``: the two processes share
    a disk) for its brain's "mission complete" event, so that the run ends only after the
    brain, not only truth, has sequenced the last waypoint."""

    EVENT = "brain: mission complete"
    """How companion.app logs the brain's event (companion.navigation says the rest)."""
    PERIOD_S = 0.1
    """Wall-clock time between reads of the file (the run loop asks far more often)."""

    def __init__(self, path: Path | None):
        self._path = path
        self._next_read = 0.0
        self._offset = 0
        self._partial = ""
        self._done_s: float | None = None

    def poll(self) -> float | None:
        """The vehicle time of the event, returned once: by the first call that finds it
        in the file; None before and after."""
        if self._done_s is not None or self._path is None or time.monotonic() < self._next_read:
            return None
        self._next_read = time.monotonic() + self.PERIOD_S
        try:
            with self._path.open("rb") as f:
                f.seek(self._offset)
                data = f.read(1 << 20)
        except OSError:
            return None
        self._offset += len(data)
        *lines, self._partial = (self._partial + data.decode("utf-8", "replace")).split("\n")
        for line in lines:
            stamp, _, text = line.strip().partition("  ")
            if text.startswith(self.EVENT):
                try:
                    self._done_s = float(stamp)
                except ValueError:
                    continue
                break
        return self._done_s


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()


# --------------------------------------------------------------------------- command line


def cmd_serve(args) -> int:
    import sys

    from companion.config import load_config

    config = load_config(args.config)
    problems = []
    if not (math.isfinite(args.speedup) and args.speedup > 0):
        problems.append(f"--speedup must be a positive number, got {args.speedup}")
    for name in ("camera_port", "mjpeg_port"):
        port = getattr(args, name)
        if not 0 <= port <= 65535:
            problems.append(f"--{name.replace('_', '-')} must be 0..65535, got {port}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        problems.append(f"--duration must be a positive number of seconds, got {args.duration}")
    if args.lockstep and args.no_camera:
        problems.append("--lockstep needs the frame stream (it paces the SITL by the companion's answers)")
    if problems:
        for p in problems:
            print(f"error: {p}", file=sys.stderr)
        return 2
    options = ServeOptions(
        links=args.mavlink or ["udpin:127.0.0.1:14550"],
        camera_port=None if args.no_camera else args.camera_port,
        mjpeg_port=None if args.no_mjpeg else args.mjpeg_port,
        speedup=args.speedup, lockstep=args.lockstep, duration_s=args.duration,
        stop_after_mission=Path(args.stop_after_mission) if args.stop_after_mission else None,
        record_dir=Path(args.record) if args.record else None,
        tlog=Path(args.tlog) if args.tlog else None,
        ready_file=Path(args.ready_file) if args.ready_file else None,
        profile=args.profile, wait_at_end=args.wait_at_end,
    )
    try:
        server = VehicleServer(config, options, log=lambda text: print(text, flush=True))
    except OSError as err:
        print(f"error: cannot open the vehicle's sockets or files: {err}", file=sys.stderr)
        return 2
    except LinkError as err:
        print(f"error: --mavlink: {err}", file=sys.stderr)
        return 2
    server.run()
    return 0
