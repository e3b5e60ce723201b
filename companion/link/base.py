"""The one interface the app flies through, whatever talks MAVLink underneath.

A backend (pymavlink: companion.link.mavlink; MAVSDK: companion.link.mavsdk_backend)
fills a :class:`VehicleTelemetry` from what the vehicle sends and carries out the few
things the app asks: wait for the vehicle, set message rates, read a parameter,
change mode, send attitude targets, send the companion's heartbeat and what a ground
station sees of it (STATUSTEXT, NAMED_VALUE_FLOAT: companion.ground).

The telemetry (companion.link.telemetry: its histories, companion.link.history, and
the rules for clock jumps and staleness, companion.link.freshness) is named here too,
where the backends and the app import it from.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

from companion.link.freshness import Stale as Stale
from companion.link.history import AttitudeSample as AttitudeSample
from companion.link.history import PositionSample as PositionSample
from companion.link.telemetry import VehicleTelemetry as VehicleTelemetry
from companion.mission import Home, Item
from companion.signing import Refusals

CONTROL_MODE = {"ardupilot": "GUIDED", "px4": "OFFBOARD"}
"""The mode in which each autopilot flies the companion's attitude targets."""
LOITER_MODE = {"ardupilot": "LOITER", "px4": "LOITER"}
RTL_MODE = {"ardupilot": "RTL", "px4": "RTL"}
ROLL_LIMIT_PARAM = {"ardupilot": "ROLL_LIMIT_DEG", "px4": "FW_R_LIM"}


class LinkError(Exception):
    """The vehicle could not be reached or refused what the app needs; str() says which."""


@dataclass(frozen=True, slots=True)
class AttitudeTarget:
    """One SET_ATTITUDE_TARGET (STYLE rule 7: None = not commanded).

    Against ArduPlane only ``roll_rad`` is commanded (type_mask 198): its TECS holds
    altitude and airspeed. Against PX4 OFFBOARD attitude mode, pitch and thrust are
    commanded too (type_mask 7) and must both be given.
    """

    time_s: float
    """Vehicle time of the state the target was computed from."""
    roll_rad: float
    pitch_rad: float | None = None
    thrust: float | None = None
    """In [0, 1]."""
    yaw_rad: float = 0.0
    """Only carried in the quaternion: fixed-wing autopilots coordinate yaw themselves."""


class VehicleLink(abc.ABC):
    """What the app needs from a MAVLink backend."""

    def __init__(self):
        self.telemetry = VehicleTelemetry()
        self.targets_sent = 0
        """SET_ATTITUDE_TARGETs sent so far (the lockstep GRANT reports it)."""
        self.on_text = lambda severity, text: None
        """Called with each STATUSTEXT from the vehicle (severity, text)."""
        self.on_note = lambda text: None
        """Called with what the link itself reports (the messages its signing refused)."""
        self.refusals: Refusals | None = None
        """A signed link's refused messages by reason (companion.signing); None: unsigned."""

    @abc.abstractmethod
    async def run(self) -> None:
        """The receive task: fill :attr:`telemetry` until cancelled."""

    @abc.abstractmethod
    def catch_up(self) -> None:
        """Handle now every message already received but not yet read. In lockstep the
        vehicle sends all of a pause's telemetry before its SYNC, so the pause is then
        acted on with all of it, whatever the two processes' scheduling (a receive task
        that has not run yet would leave the newest ATTITUDE out). Nothing to do for a
        backend that reads on its own thread (MAVSDK)."""

    @abc.abstractmethod
    async def wait_vehicle(self, timeout_s: float) -> str:
        """Wait for the autopilot's first HEARTBEAT; returns "ardupilot" or "px4".
        Raises :class:`LinkError` on timeout or an autopilot this app cannot fly."""

    @abc.abstractmethod
    async def send_heartbeat(self) -> None:
        """The companion's own HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER)."""

    @abc.abstractmethod
    async def send_statustext(self, severity: int, text: str, text_id: int, chunk_seq: int) -> None:
        """One STATUSTEXT (at most 50 ASCII characters: one chunk of a longer text, which
        companion.ground splits; ``text_id`` 0 for a text of one chunk). :class:`LinkError`
        if the backend could not send it."""

    @abc.abstractmethod
    async def send_named_float(self, time_s: float, name: str, value: float) -> None:
        """One NAMED_VALUE_FLOAT (name at most 10 characters), stamped with vehicle time
        ``time_s``; :class:`LinkError` if the backend could not send it."""

    @abc.abstractmethod
    async def send_timesync(self) -> None:
        """A TIMESYNC request; its answer feeds ``telemetry.clock``."""

    @abc.abstractmethod
    async def request_rate(self, name: str, rate_hz: float, timeout_s: float) -> str | None:
        """Ask for one message (by MAVLink name) at this rate; None if accepted, else why not."""

    @abc.abstractmethod
    async def read_param(self, name: str, timeout_s: float) -> float | None:
        """A parameter's value, or None if the vehicle did not answer."""

    @abc.abstractmethod
    async def set_mode(self, mode: str, timeout_s: float) -> tuple[bool, str]:
        """Change mode by name (GUIDED, OFFBOARD, LOITER, RTL); (accepted, why not)."""

    async def download_mission(self, timeout_s: float, attempts: int) -> tuple[list[Item], Home]:
        """The vehicle's stored mission (MISSION_REQUEST_LIST, MISSION_COUNT, then
        MISSION_REQUEST_INT -> MISSION_ITEM_INT per item, MISSION_ACK), each answer waited
        for ``timeout_s`` and asked again up to ``attempts`` times, and its HOME_POSITION.
        Raises :class:`LinkError` saying which answer never came (or what was refused),
        or that the backend has no mission protocol (the MAVSDK one)."""
        raise LinkError("this MAVLink backend does not download missions: use --backend pymavlink")

    async def set_mission_current(self, seq: int, timeout_s: float, attempts: int) -> bool:
        """MISSION_SET_CURRENT; True once MISSION_CURRENT says ``seq``."""
        raise LinkError("this MAVLink backend does not set the mission item: use --backend pymavlink")

    @abc.abstractmethod
    async def send_target(self, target: AttitudeTarget) -> None:
        """Send one attitude target; counts it in :attr:`targets_sent`."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release the connection."""
