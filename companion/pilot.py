"""Who flies, as I/O: the control state (companion.control) carried out on the vehicle.

*Healthy* (:func:`assess_health`) means: a message from the vehicle within
``link.link_timeout_s`` (companion monotonic clock: any message, not only HEARTBEAT, so
packet loss is not a lost link), a HEARTBEAT recent enough to know the mode, attitude
and position no older than ``link.max_telemetry_age_ms`` and airspeed no older than
``link.max_airspeed_age_ms`` at the vehicle time now (ages include the link delay, from
TIMESYNC), and a usable camera frame within ``link.camera_timeout_ms``
(companion.alignment).

:class:`Pilot` turns each health check into the control transition (a pure function,
companion.control.control_transition) and does what it asks: take control (GUIDED;
against PX4 OFFBOARD after streaming targets :data:`PX4_PRESTREAM_S` first), step the
brain while in control (companion.flight), stand down, and hand back at mission end or
shutdown (RTL if ``mission.end_action`` is rtl, else LOITER).

An avoidance switch (companion.avoidance_switch) arms and disarms the companion.

With ``link.control: avoid_only`` the vehicle flies its AUTO mission and the companion
takes GUIDED only for a detour, then hands back to AUTO (companion.handover). The
companion knows which GUIDED is its own: it watches only in AUTO and commands only in
the GUIDED it asked for, so any other mode change (a pilot's, a ground station's, the
autopilot's RTL at the end of its mission) puts it in STANDBY; it does not re-arm by
itself (restart it, as after any stand-by).
"""

from __future__ import annotations

from collections.abc import Callable

from companion.avoidance_switch import AvoidanceSwitch
from companion.config import Link, MissionConfig
from companion.control import COMMANDING, ControlState, Health, control_transition
from companion.flight import Flight
from companion.ground import SEVERITY_INFO, SEVERITY_NOTICE, SEVERITY_WARNING
from companion.handover import COMMAND_TIMEOUT_S, Handover
from companion.link.base import CONTROL_MODE, Stale, VehicleLink
from companion.navigation import AVOID_MODES, BrainOutput

PX4_PRESTREAM_S = 0.5
"""Stream targets this long (vehicle time) before asking PX4 for OFFBOARD (> 2 Hz before)."""
RETAKE_RETRY_S = 1.0
"""After a refused mode change, try again this much later (vehicle time)."""
WARNING_STATES = (ControlState.PAUSED, ControlState.STANDBY, ControlState.STOOD_DOWN)
"""States said as warnings to a ground station (the others are notices)."""


def assess_health(link: VehicleLink, lk: Link, now_s: float, camera_problem: str | None) -> Health:
    """Can the companion fly at vehicle time ``now_s`` (module docstring)?"""
    tel = link.telemetry
    link_age = tel.link_age_s()
    if link_age is None or link_age > lk.link_timeout_s:
        heard = "never heard" if link_age is None else f"no message for {link_age:.1f} s"
        return Health(f"lost the vehicle link ({heard})", link_alive=False, kind="link")
    hb_age = tel.heartbeat_age_s()
    if hb_age is None or hb_age > 2.0 * lk.link_timeout_s:
        return Health("no vehicle HEARTBEAT: its mode is unknown", link_alive=True, kind="heartbeat")
    state = tel.state(now_s, lk.max_telemetry_age_s, lk.max_airspeed_age_s)
    if isinstance(state, Stale):
        return Health(state.reason, link_alive=True, kind="telemetry")
    if camera_problem is not None:
        return Health(camera_problem, link_alive=True, kind="camera")
    return Health(None, link_alive=True)


class Pilot:
    """The control state and the mode changes it takes (module docstring)."""

    def __init__(self, config: MissionConfig, link: VehicleLink, flight: Flight,
                 say: Callable[[int, str], None]) -> None:
        self.config = config
        self._link = link
        self._flight = flight
        self._say = say
        """Logs an event and tells the ground station (MAV_SEVERITY, text)."""
        self.state = ControlState.WAITING
        self._healthy_at_s: float | None = None
        self._problem_kind = ""
        self._prestream_from_s: float | None = None
        self._retry_after_s = -float("inf")
        self._mission_done_logged = False
        self._avoid_only = config.link.control == "avoid_only"
        self._handover = Handover(config, link, flight, say)
        self._switch = AvoidanceSwitch(config.link, link.telemetry, say, self._set_state,
                                       lambda: self._handover.switched_off(self._avoid_only))
        self._take_why = ""
        """What made the companion take control (avoid_only: the threat), for its STATUSTEXT."""

    @property
    def autopilot(self) -> str:
        return self._flight.autopilot

    def found(self, now_s: float | None) -> None:
        """The vehicle answered: standing down counts from here."""
        self._healthy_at_s = now_s

    async def control(self, now_s: float, health: Health, may_take: bool) -> None:
        """One look at the situation: the transition, then what the state asks for.
        ``may_take``: control may be taken (the camera's pace is known)."""
        if not await self._switch.follow(now_s, self.state):
            return
        if health.problem is None or not health.link_alive or self._healthy_at_s is None:
            self._healthy_at_s = now_s  # a dead link does not count towards standing down: no mode change gets through
        watched = None
        if self.state is ControlState.WATCHING and health.problem is None:
            watched = await self._flight.step(now_s, command=False)  # first: the autopilot's last item reached counts
        decision = control_transition(self.state, health, self._link.telemetry.mode, CONTROL_MODE[self.autopilot],
                                      now_s - self._healthy_at_s, self.config.link.stand_down_s, self._problem_kind,
                                      self._handover.mission_mode if self._avoid_only else None,
                                      self._avoid_only and self._flight.brain.mission_complete)
        self._problem_kind = health.kind
        if decision.reason is not None:
            was = self.state
            self._set_state(decision.state, decision.reason)
            if decision.stand_down:
                await self._stand_down(was)
                return
            if decision.state is ControlState.WAITING:
                self._prestream_from_s = None
        st = self.state
        if st is ControlState.WAITING:
            if health.problem is None and may_take and self._avoid_only:
                if (why := self._handover.watch()) is not None:
                    self._set_state(ControlState.WATCHING, why)
            elif health.problem is None and may_take and now_s >= self._retry_after_s:
                await self._take_control(now_s)
        elif st is ControlState.WATCHING:
            if watched is not None and watched.mode in AVOID_MODES and now_s >= self._retry_after_s:
                threat = next((e for e in watched.events if "threatens" in e), watched.mode.name)
                await self._take_control(now_s, f": {threat}")
        elif st is ControlState.TAKING:
            await self._flight.step(now_s)
            if self._prestream_from_s is not None and now_s - self._prestream_from_s >= PX4_PRESTREAM_S:
                await self._request_control(now_s)
        elif st is ControlState.IN_CONTROL:
            out = await self._flight.step(now_s)
            if out is not None and self._avoid_only:
                await self._detour(now_s, out)
            elif out is not None and out.mission_complete:
                await self._mission_complete()

    async def _detour(self, now_s: float, out: BrainOutput) -> None:
        """avoid_only, in control: hand back once the brain tracks waypoints again (companion.handover)."""
        if not self._handover.cleared(out) or now_s < self._retry_after_s:
            return
        assert self._flight.mission is not None, "avoid_only needs mission.source autopilot (companion.config)"
        seq = self._handover.resume_seq()
        if seq is None:
            await self._mission_complete()
            return
        ok, why = await self._handover.to_mission(seq)
        if not ok:
            self._say(SEVERITY_WARNING, f"the vehicle refused {self._handover.mission_mode} ({why}); still in "
                                        f"control, retrying in {RETAKE_RETRY_S:g} s")
            self._retry_after_s = now_s + RETAKE_RETRY_S
            return
        self._set_state(ControlState.WATCHING, self._handover.handed_back(seq))

    def _set_state(self, state: ControlState, why: str) -> None:
        self.state = state
        self._say(SEVERITY_WARNING if state in WARNING_STATES else SEVERITY_NOTICE, f"{state.value}: {why}")

    async def _take_control(self, now_s: float, why: str = "") -> None:
        """``why``: what made the companion take control (avoid_only: the threat)."""
        self._take_why = why
        if self.autopilot == "px4":
            self._prestream_from_s = now_s
            self._flight.next_tick_s = None
            self._set_state(ControlState.TAKING, f"streaming targets {PX4_PRESTREAM_S:g} s before OFFBOARD{why}")
            await self._flight.step(now_s)
            return
        await self._request_control(now_s)

    async def _request_control(self, now_s: float) -> None:
        mode = CONTROL_MODE[self.autopilot]
        ok, why = await self._link.set_mode(mode, COMMAND_TIMEOUT_S)
        if not ok:
            back = ControlState.WATCHING if self._avoid_only else ControlState.WAITING
            self._set_state(back, f"the vehicle refused {mode} ({why}); retrying")
            self._retry_after_s = now_s + RETAKE_RETRY_S
            self._prestream_from_s = None
            return
        self._set_state(ControlState.IN_CONTROL, f"took control in {mode}{self._take_why}")
        self._handover.taken()
        if self.autopilot != "px4":
            await self._flight.step(now_s)

    async def _mission_complete(self) -> None:
        action = self.config.mission.end_action
        if action == "orbit":
            if not self._mission_done_logged:
                self._mission_done_logged = True
                self._say(SEVERITY_INFO, "mission complete: orbiting the last waypoint (end_action orbit)")
            return
        await self.hand_back(f"mission complete (end_action {action})")

    async def _stand_down(self, was: ControlState) -> None:
        """Give the aircraft to the autopilot's own loiter (or RTL): if the companion had
        control, or the vehicle flies its mission blind (from WAITING). A pilot flying
        any other mode is left alone."""
        mode = self._link.telemetry.mode
        if was not in COMMANDING and mode != self._handover.mission_mode:
            self._say(SEVERITY_NOTICE, f"standing down: not commanding; the vehicle stays in {mode}")
            return
        await self._handover.to_autopilot("standing down")

    async def hand_back(self, why: str) -> None:
        """Hand control back to the autopilot, if the companion holds it."""
        if self.state not in COMMANDING:
            return
        self.state = ControlState.HANDED_BACK
        await self._handover.to_autopilot(f"handed back: {why}")
