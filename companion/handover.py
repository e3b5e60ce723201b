"""Handing the aircraft back to the autopilot: to its mission, or its loiter or RTL (companion.pilot decides when).

With ``link.control: avoid_only`` (companion.control's second diagram) the vehicle flies
its AUTO mission and the companion watches (the brain stepped on every frame, no
targets sent). When the brain leaves waypoint tracking (a threat), it takes GUIDED
(OFFBOARD on PX4) as companions on ArduPilot do and flies the avoidance; once the brain
has tracked waypoints again for one step (so a waypoint the detour passed is
sequenced), it makes the brain's next waypoint the autopilot's current item
(MISSION_SET_CURRENT, only if it differs) and hands back to AUTO, which resumes there.
A detour that ends past the last waypoint, with no item after it, ends the mission as
``mission.end_action`` says. Every hand-over is a STATUSTEXT with its reason.
:class:`Handover` keeps the detour's account and sends the hand-back; disarming the
avoidance switch hands back to the mission mode the same way. At mission end, on
standing down and at shutdown the autopilot gets the aircraft in RTL if
``mission.end_action`` is rtl, else LOITER.
"""

from __future__ import annotations

from collections.abc import Callable

from companion.config import MissionConfig
from companion.flight import Flight
from companion.ground import SEVERITY_INFO, SEVERITY_NOTICE, SEVERITY_WARNING
from companion.link.base import LOITER_MODE, RTL_MODE, LinkError, VehicleLink
from companion.navigation import AVOID_MODES, BrainOutput

COMMAND_TIMEOUT_S = 1.5
"""How long a mode change waits for the vehicle's answer (retries included), s."""
MISSION_MODES = {"ardupilot": "AUTO", "px4": "MISSION"}
"""The autopilot flying its own mission, blind to obstacles: where standing down loiters."""


class Handover:
    """The hand-overs to the autopilot; avoid_only, the detour's account (module docstring)."""

    def __init__(self, config: MissionConfig, link: VehicleLink, flight: Flight,
                 say: Callable[[int, str], None]) -> None:
        self.config = config
        self._link = link
        self._flight = flight
        self._say = say
        self._clear_steps = 0
        """In control: brain steps in a row that tracked waypoints (hand back at 2)."""
        self._waypoints_passed: list[str] = []
        """In control: the brain's waypoint events of this detour."""
        self._last_clear = ""
        """In control: the brain's event that ended the avoidance (the hand-back's reason)."""
        self._waiting_said = False
        """Said once that avoidance arms only in the mission mode."""

    @property
    def mission_mode(self) -> str:
        return MISSION_MODES[self._flight.autopilot]

    def watch(self) -> str | None:
        """Healthy, waiting: why to watch once the vehicle flies its mission, else None."""
        mode = self._link.telemetry.mode
        if mode == self.mission_mode:
            self._flight.next_tick_s = None
            return f"the vehicle flies {mode}; avoiding only (link.control avoid_only)"
        if not self._waiting_said:
            self._waiting_said = True
            self._say(SEVERITY_INFO, f"waiting: avoidance arms when the vehicle flies {self.mission_mode} (now {mode})")
        return None

    def taken(self) -> None:
        """The companion took control: the detour starts."""
        self._clear_steps = 0

    def cleared(self, out: BrainOutput) -> bool:
        """In control, one brain step: note the detour's waypoints; True once the brain
        has tracked waypoints again for two steps (module docstring)."""
        self._waypoints_passed += [e for e in out.events if e.startswith("waypoint ")]
        if out.mode in AVOID_MODES:
            self._clear_steps = 0
            return False
        self._last_clear = next((e for e in out.events if "->" in e), self._last_clear)
        self._clear_steps += 1
        return self._clear_steps >= 2

    def resume_seq(self) -> int | None:
        """The item the mission resumes at: the brain's next waypoint's (None: no item
        after it, or no autopilot mission)."""
        mission = self._flight.mission
        return None if mission is None else mission.seq_to_resume(self._flight.brain.waypoint_index)

    async def to_mission(self, seq: int | None) -> tuple[bool, str]:
        """Make ``seq`` current (if given) and ask for the mission mode: (confirmed, why not)."""
        if seq is not None:
            await self._set_resume_item(seq)
        return await self._link.set_mode(self.mission_mode, COMMAND_TIMEOUT_S)

    async def switched_off(self, resume: bool) -> str:
        """The avoidance switch disarmed in control: to the mission mode (``resume``: at
        the item the detour got to); how that went."""
        ok, why = await self.to_mission(self.resume_seq() if resume else None)
        mode = self.mission_mode
        return f"the autopilot flies {mode}" if ok else f"{mode} not confirmed ({why})"

    def handed_back(self, seq: int) -> str:
        """The hand-back's reason (the detour's account); the detour ends."""
        passed = f"; in the detour: {', '.join(self._waypoints_passed)}" if self._waypoints_passed else ""
        why = f"handed back to {self.mission_mode} at mission item #{seq}: {self._last_clear or 'way clear'}{passed}"
        self._waypoints_passed = []
        self._last_clear = ""
        self._clear_steps = 0
        return why

    async def _set_resume_item(self, seq: int) -> None:
        """MISSION_SET_CURRENT ``seq`` before AUTO resumes, unless it is current already."""
        tel = self._link.telemetry
        if tel.mission_seq != seq:
            md = self.config.mission
            if not await self._link.set_mission_current(seq, md.download_timeout_s, md.download_attempts):
                self._say(SEVERITY_WARNING, f"MISSION_SET_CURRENT {seq} not confirmed; the autopilot resumes at "
                                            f"item #{tel.mission_seq}")

    async def to_autopilot(self, what: str) -> None:
        """The autopilot's own loiter (RTL if ``mission.end_action`` is rtl), said with ``what``."""
        mode = (RTL_MODE if self.config.mission.end_action == "rtl" else LOITER_MODE)[self._flight.autopilot]
        try:
            ok, reason = await self._link.set_mode(mode, COMMAND_TIMEOUT_S)
        except LinkError as err:
            ok, reason = False, str(err)
        if ok:
            self._say(SEVERITY_NOTICE, f"{what}: the autopilot flies {mode}")
        else:
            self._say(SEVERITY_WARNING, f"{what}: {mode} not confirmed ({reason}); the autopilot's own timeout applies")
