"""The MAVSDK backend of :class:`companion.link.base.VehicleLink`, for PX4 offboard.

mavsdk 4.x on PyPI is the native binding (no mavsdk_server, no gRPC): ``Mavsdk(
Configuration...)``, ``add_any_connection(url)``, ``first_autopilot()``, and the
asyncio plugins in ``mavsdk.asyncio.plugins``. MAVSDK then does some of the MAVLink
work itself: it sends the companion's heartbeat (from component 191, as the pymavlink
backend), re-sends the last offboard setpoint at
about 20 Hz, and sends DO_SET_MODE for ``Offboard.start()`` (PX4 OFFBOARD) and
``Action.hold()`` / ``return_to_launch()``. Attitude targets go out as
``Offboard.set_attitude`` (roll, pitch, yaw in degrees and thrust), which MAVSDK encodes
as SET_ATTITUDE_TARGET type_mask 7. STATUSTEXT and NAMED_VALUE_FLOAT (companion.ground)
go through MAVSDK's MavlinkDirect plugin; the autopilot's mission (``mission.source:
autopilot``) through its MissionRaw plugin (download, current item, progress).

Only PX4 is flown through this backend: MAVSDK's attitude offboard would force pitch
and throttle on ArduPlane too (type_mask 7), where the companion should send roll only;
use the pymavlink backend there.

URLs: MAVSDK's own (``udpin://0.0.0.0:14540``, ``udpout://HOST:PORT``,
``tcpout://HOST:PORT``, ``serial:///dev/ttyACM0:57600``) or the pymavlink strings the
other backend takes, translated (``udpin:H:P`` -> ``udpin://H:P``, ``tcp:H:P`` ->
``tcpout://H:P``, ``/dev/X,B`` -> ``serial:///dev/X:B``).

Health: MAVSDK does not expose heartbeats, only a connection state that it drops after
missing them; while connected, this backend refreshes the telemetry's heartbeat time.
The vehicle clock comes from ATTITUDE (``EulerAngle.timestamp_us``).
"""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import Callable
from typing import Any

from companion.link.base import (
    AttitudeSample,
    AttitudeTarget,
    LinkError,
    PositionSample,
    VehicleLink,
    VehicleTelemetry,
)
from companion.mission import Home, Item

HEARTBEAT_REFRESH_S = 0.5
ITEMS_BOUND = 50
"""A MAVSDK download is one call: it is bounded as if the mission had this many items."""
COMPONENT_ID = 191
"""MAV_COMP_ID_ONBOARD_COMPUTER, as the pymavlink backend (MAVSDK's companion default is 195)."""
_MODE_NAMES = {"OFFBOARD": "OFFBOARD", "HOLD": "LOITER", "MISSION": "MISSION", "RETURN_TO_LAUNCH": "RTL"}
_RATE_SETTERS = {
    "ATTITUDE": "set_rate_attitude_euler",
    "LOCAL_POSITION_NED": "set_rate_position_velocity_ned",
    "VFR_HUD": "set_rate_fixedwing_metrics",
}


def to_mavsdk_url(url: str) -> str:
    """A pymavlink connection string in MAVSDK's form (MAVSDK URLs pass unchanged)."""
    if "://" in url:
        return url
    kind, _, rest = url.partition(":")
    if kind in ("udpin", "udp"):
        return f"udpin://{rest}"
    if kind == "udpout":
        return f"udpout://{rest}"
    if kind in ("tcp", "tcpout"):
        return f"tcpout://{rest}"
    if url.startswith("/dev/"):
        device, _, baud = url.partition(",")
        return f"serial://{device}:{baud or 57600}"
    raise LinkError(f"cannot use {url!r} with MAVSDK: give udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                    "a serial device, or a MAVSDK URL (udpin://0.0.0.0:14540)")


class MavsdkLink(VehicleLink):
    """A companion's link through mavsdk 4.x (PX4 offboard): the connection and its
    plugins, the requests; what it receives is :class:`MavsdkFeed`'s, the mission
    :class:`MavsdkMission`'s."""

    def __init__(self, url: str):
        super().__init__()
        self.url = to_mavsdk_url(url)
        self._mavsdk: Any = None
        """mavsdk.asyncio.Mavsdk once wait_vehicle has run (MAVSDK ships no type information)."""
        self._system: Any = None
        self._ready = asyncio.Event()

    async def wait_vehicle(self, timeout_s: float) -> str:
        from mavsdk import ComponentType
        from mavsdk.asyncio import Configuration, Mavsdk, MavsdkConnectionError
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        configuration = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        configuration.component_id = COMPONENT_ID
        self._mavsdk = Mavsdk(configuration)
        try:
            await self._mavsdk.add_any_connection(self.url)
        except MavsdkConnectionError as err:
            raise LinkError(f"MAVSDK cannot open {self.url}: {err}") from None
        system = await self._mavsdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise LinkError(f"no autopilot found by MAVSDK on {self.url} within {timeout_s:g} s")
        autopilot = int(await system.autopilot_type())
        if autopilot != 1:  # mavsdk.Autopilot.PX4
            raise LinkError("the mavsdk backend flies PX4 offboard only; use --backend pymavlink for ArduPilot")
        self._system = system
        self._telemetry = TelemetryAsync(system)
        self._offboard = OffboardAsync(system)
        self._action = ActionAsync(system)
        self._param = ParamAsync(system)
        self._direct = MavlinkDirectAsync(system)
        self._mission_raw = MissionRawAsync(system)
        self._mission = MavsdkMission(self._mission_raw, self._telemetry)
        self.telemetry.autopilot = "px4"
        self._ready.set()
        return "px4"

    # -- receive -----------------------------------------------------------------------

    async def run(self) -> None:
        await self._ready.wait()
        await MavsdkFeed(self._system, self._telemetry, self.telemetry,
                         lambda severity, text: self.on_text(severity, text), self._mission_raw).run()

    def catch_up(self) -> None:
        """MAVSDK reads on its own thread and hands messages over as they come."""

    # -- requests ----------------------------------------------------------------------

    async def send_heartbeat(self) -> None:
        """MAVSDK sends the companion's heartbeat itself (MAV_TYPE_ONBOARD_CONTROLLER,
        MAV_AUTOPILOT_INVALID, 1 Hz, from :data:`COMPONENT_ID`; system_status 0)."""

    async def send_statustext(self, severity: int, text: str, text_id: int, chunk_seq: int) -> None:
        await self._send("STATUSTEXT", {"severity": severity, "text": text, "id": text_id, "chunk_seq": chunk_seq})

    async def send_named_float(self, time_s: float, name: str, value: float) -> None:
        await self._send("NAMED_VALUE_FLOAT", {"time_boot_ms": int(round(time_s * 1000.0)) & 0xFFFFFFFF,
                                               "name": name, "value": value})

    async def _send(self, name: str, fields: dict) -> None:
        """Any MAVLink message, through MAVSDK's MavlinkDirect (fields as JSON); a
        refusal is a :class:`LinkError`."""
        from mavsdk import MavsdkError
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        try:
            await self._direct.send_message(MavlinkMessage(name, 0, 0, 0, 0, json.dumps(fields)))
        except MavsdkError as err:
            raise LinkError(f"MAVSDK did not send {name}: {err}") from None

    async def send_timesync(self) -> None:
        """MAVSDK keeps its own TIMESYNC and does not expose it: ages are then relative
        to the newest stamp (the link delay counts as zero)."""

    async def request_rate(self, name: str, rate_hz: float, timeout_s: float) -> str | None:
        from mavsdk import MavsdkError

        setter = _RATE_SETTERS.get(name)
        if setter is None:
            return "no MAVSDK rate setter"
        try:
            await asyncio.wait_for(getattr(self._telemetry, setter)(rate_hz), timeout_s)
        except (MavsdkError, TimeoutError) as err:
            return str(err) or "no answer"
        return None

    async def read_param(self, name: str, timeout_s: float) -> float | None:
        from mavsdk import MavsdkError

        try:
            return float(await asyncio.wait_for(self._param.get_param_float(name), timeout_s))
        except (MavsdkError, TimeoutError):
            return None

    async def set_mode(self, mode: str, timeout_s: float) -> tuple[bool, str]:
        from mavsdk import MavsdkError

        calls = {"OFFBOARD": self._offboard.start, "LOITER": self._action.hold, "RTL": self._action.return_to_launch,
                 "MISSION": self._mission_raw.start_mission}
        if mode not in calls:
            return False, f"the mavsdk backend cannot switch to {mode!r}"
        try:
            await asyncio.wait_for(calls[mode](), timeout_s)
        except TimeoutError:
            return False, "no answer"
        except MavsdkError as err:  # MissionRawError among them
            return False, str(err)
        self.telemetry.mode = mode
        return True, ""

    async def download_mission(self, timeout_s: float, attempts: int) -> tuple[list[Item], Home]:
        return await self._mission.download(timeout_s, attempts)

    async def set_mission_current(self, seq: int, timeout_s: float, attempts: int) -> bool:
        return await self._mission.set_current(seq, timeout_s, attempts)

    async def send_target(self, target: AttitudeTarget) -> None:
        from mavsdk.asyncio.plugins.offboard import Attitude

        if target.pitch_rad is None or target.thrust is None:
            raise ValueError("PX4 offboard attitude needs pitch and thrust with the roll")
        await self._offboard.set_attitude(Attitude(math.degrees(target.roll_rad), math.degrees(target.pitch_rad),
                                                   math.degrees(target.yaw_rad), target.thrust))
        self.targets_sent += 1

    async def close(self) -> None:
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None


class MavsdkMission:
    """The autopilot's mission through MAVSDK's MissionRaw plugin: the download (with the
    home position, from the telemetry plugin) and the current item."""

    def __init__(self, mission_raw: Any, telemetry: Any) -> None:
        self._raw = mission_raw
        """mavsdk's MissionRawAsync."""
        self._telemetry = telemetry
        """mavsdk's TelemetryAsync."""

    async def download(self, timeout_s: float, attempts: int) -> tuple[list[Item], Home]:
        """MAVSDK's MissionRaw download (its own requests, timeouts and retries), bounded by
        ``timeout_s`` for each of ``attempts`` x (items + 1) answers, and the home position
        (latitude and longitude; MAVSDK gives no local x, y: home is taken as the local origin)."""
        from mavsdk.asyncio.plugins.mission_raw import MissionRawError
        from mavsdk.asyncio.plugins.telemetry import TelemetryError

        bound_s = timeout_s * attempts * (ITEMS_BOUND + 1)
        try:
            raw = await asyncio.wait_for(self._raw.download_mission(), bound_s)
            home = await asyncio.wait_for(self._telemetry.home(), timeout_s * attempts)
        except (MissionRawError, TelemetryError) as err:
            raise LinkError(f"MAVSDK: mission download failed: {err}") from None
        except TimeoutError:
            raise LinkError(f"MAVSDK: no mission or home position within {bound_s:g} s") from None
        items = [Item(int(i.seq), int(i.frame), int(i.command), int(i.x), int(i.y), float(i.z)) for i in raw]
        return items, Home(float(home.latitude_deg), float(home.longitude_deg))

    async def set_current(self, seq: int, timeout_s: float, attempts: int) -> bool:
        from mavsdk.asyncio.plugins.mission_raw import MissionRawError

        try:
            await asyncio.wait_for(self._raw.set_current_mission_item(seq), timeout_s * attempts)
        except (MissionRawError, TimeoutError):
            return False
        return True


class MavsdkFeed:
    """The receive side: one task per MAVSDK telemetry subscription, into a
    :class:`VehicleTelemetry`. MAVSDK exposes no heartbeats, only a connection state
    that it drops after missing them; while connected, the heartbeat time is refreshed."""

    def __init__(self, system: Any, plugin: Any, telemetry: VehicleTelemetry,
                 on_text: Callable[[int, str], None], mission_raw: Any = None) -> None:
        self._system = system
        self._plugin = plugin
        """mavsdk's TelemetryAsync."""
        self._mission_raw = mission_raw
        """mavsdk's MissionRawAsync: the mission progress (MISSION_CURRENT's seq and total)."""
        self.telemetry = telemetry
        self._on_text = on_text
        self._connected = True
        self._body_rates = (0.0, 0.0, 0.0)

    async def run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._attitude())
            tg.create_task(self._rates())
            tg.create_task(self._position())
            tg.create_task(self._airspeed())
            tg.create_task(self._flight_mode())
            tg.create_task(self._texts())
            tg.create_task(self._connection())
            tg.create_task(self._heartbeat_refresh())
            if self._mission_raw is not None:
                tg.create_task(self._mission_progress())

    async def _mission_progress(self) -> None:
        async for p in self._mission_raw.subscribe_mission_progress():
            self.telemetry.on_mission_current(int(p.current), int(p.total))

    async def _attitude(self) -> None:
        async for e in self._plugin.subscribe_attitude_euler():
            p, q, r = self._body_rates
            self.telemetry.on_attitude(AttitudeSample(
                e.timestamp_us * 1e-6, math.radians(e.roll_deg), math.radians(e.pitch_deg),
                math.radians(((e.yaw_deg + 180.0) % 360.0) - 180.0), p, q, r))

    async def _rates(self) -> None:
        async for w in self._plugin.subscribe_attitude_angular_velocity_body():
            self._body_rates = (w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s)

    async def _position(self) -> None:
        async for pv in self._plugin.subscribe_position_velocity_ned():
            t = self.telemetry.time_s  # MAVSDK gives no stamp: the newest vehicle time
            if t is not None:
                self.telemetry.on_position(PositionSample(t, pv.position.north_m, pv.position.east_m,
                                                          -pv.position.down_m, pv.velocity.north_m_s,
                                                          pv.velocity.east_m_s))

    async def _airspeed(self) -> None:
        async for m in self._plugin.subscribe_fixedwing_metrics():
            self.telemetry.on_airspeed(m.airspeed_m_s)

    async def _flight_mode(self) -> None:
        async for mode in self._plugin.subscribe_flight_mode():
            self.telemetry.on_heartbeat(_MODE_NAMES.get(mode.name, mode.name))

    async def _texts(self) -> None:
        async for t in self._plugin.subscribe_status_text():
            self._on_text(int(t.type), t.text)

    async def _connection(self) -> None:
        async for connected in self._system.is_connected_state():
            self._connected = connected

    async def _heartbeat_refresh(self) -> None:
        while True:
            if self._connected and self.telemetry.mode is not None:
                self.telemetry.on_heartbeat(self.telemetry.mode)
            await asyncio.sleep(HEARTBEAT_REFRESH_S)
