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

An avoidance switch (``link.avoidance_switch_channel``, read from the vehicle's
RC_CHANNELS) arms and disarms the companion: disarmed (the channel below
``link.avoidance_switch_threshold_us``, or not reported for ``link.link_timeout_s``) it
stands by, handing a control it holds back to the autopilot's mission mode (AUTO /
MISSION), and says so; armed again, it watches (WAITING) and may take control. A
standby for a pilot's mode change stays a standby whatever the switch does.

With ``link.control: avoid_only`` (companion.control's second diagram) the vehicle flies
its AUTO mission and the companion watches (the brain stepped on every frame, no
targets sent). When the brain leaves waypoint tracking (a threat), it takes GUIDED
(OFFBOARD on PX4) as companions on ArduPilot do and flies the avoidance; once the brain
has tracked waypoints again for one step (so a waypoint the detour passed is
sequenced), it makes the brain's next waypoint the autopilot's current item
(MISSION_SET_CURRENT, only if it differs) and hands back to AUTO, which resumes there.
A detour that ends past the last waypoint, with no item after it, ends the mission as
``mission.end_action`` says. Every hand-over is a STATUSTEXT with its reason. The
companion knows which GUIDED is its own: it watches only in AUTO and commands only in
the GUIDED it asked for, so any other mode change (a pilot's, a ground station's, the
autopilot's RTL at the end of its mission) puts it in STANDBY; it does not re-arm by
itself (restart it, as after any stand-by).
"""

from __future__ import annotations

from collections.abc import Callable

from companion.config import Link, MissionConfig
from companion.control import COMMANDING, ControlState, Health, control_transition
from companion.flight import Flight
from companion.ground import SEVERITY_INFO, SEVERITY_NOTICE, SEVERITY_WARNING
from companion.link.base import CONTROL_MODE, LOITER_MODE, RTL_MODE, LinkError, Stale, VehicleLink
from companion.navigation import AVOID_MODES, BrainOutput

COMMAND_TIMEOUT_S = 1.5
"""How long a mode change waits for the vehicle's answer (retries included), s."""
PX4_PRESTREAM_S = 0.5
"""Stream targets this long (vehicle time) before asking PX4 for OFFBOARD (> 2 Hz before)."""
RETAKE_RETRY_S = 1.0
"""After a refused mode change, try again this much later (vehicle time)."""
MISSION_MODES = {"ardupilot": "AUTO", "px4": "MISSION"}
"""The autopilot flying its own mission, blind to obstacles: where standing down loiters."""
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
        self._armed: bool | None = None
        """The avoidance switch as last said (None: not read yet, or no switch)."""
        self._switched_off = False
        """Standing by because the switch disarmed avoidance (re-arming ends it)."""
        self._switch_from_s: float | None = None
        """Vehicle time the switch was first looked at."""

        self._avoid_only = config.link.control == "avoid_only"
        self._clear_steps = 0
        """avoid_only, in control: brain steps in a row that tracked waypoints (hand back at 2)."""
        self._waypoints_passed: list[str] = []
        """avoid_only, in control: the brain's waypoint events of this detour."""
        self._last_clear = ""
        """avoid_only, in control: the brain's event that ended the avoidance (the hand-back's reason)."""
        self._waiting_said = False
        """avoid_only: said once that avoidance arms only in the mission mode."""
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
        if not await self._follow_switch(now_s):
            return
        if health.problem is None or not health.link_alive or self._healthy_at_s is None:
            self._healthy_at_s = now_s  # a dead link does not count towards standing down: no mode change gets through
        watched = None
        if self.state is ControlState.WATCHING and health.problem is None:
            watched = await self._flight.step(now_s, command=False)  # first: the autopilot's last item reached counts
        decision = control_transition(self.state, health, self._link.telemetry.mode, CONTROL_MODE[self.autopilot],
                                      now_s - self._healthy_at_s, self.config.link.stand_down_s, self._problem_kind,
                                      self._watch_mode, self._avoid_only and self._flight.brain.mission_complete)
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
                self._watch(now_s)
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

    def _switch(self, now_s: float) -> tuple[bool, str] | None:
        """The avoidance switch at ``now_s``: (armed, what it reads), or None without one."""
        lk = self.config.link
        channel = lk.avoidance_switch_channel
        if not channel:
            return None
        tel = self._link.telemetry
        pulse = tel.rc_channel_us(channel, now_s, lk.link_timeout_s)
        if pulse is None:
            if not tel.rc_heard:
                return False, f"no RC_CHANNELS from the vehicle in {lk.link_timeout_s:g} s"
            return False, f"RC channel {channel} not reported for {lk.link_timeout_s:g} s"
        if pulse >= lk.avoidance_switch_threshold_us:
            return True, f"RC channel {channel} at {pulse} us"
        return False, f"RC channel {channel} at {pulse} us, below {lk.avoidance_switch_threshold_us} us"

    async def _follow_switch(self, now_s: float) -> bool:
        """Arm or disarm avoidance by the switch (module docstring); False while disarmed."""
        switch = self._switch(now_s)
        if switch is None:
            return True
        armed, reading = switch
        if self._switch_from_s is None:
            self._switch_from_s = now_s
        waited_s = now_s - self._switch_from_s
        if not (armed or self._link.telemetry.rc_heard) and waited_s < self.config.link.link_timeout_s:
            return False  # the first RC_CHANNELS is on its way: not armed, not worth a word yet
        if armed == self._armed:
            return armed
        self._armed = armed
        if armed:
            if self._switched_off:
                self._switched_off = False
                self._set_state(ControlState.WAITING, f"avoidance armed ({reading}): watching")
            else:
                self._say(SEVERITY_INFO, f"avoidance armed ({reading})")
            return True
        was = self.state
        if was in COMMANDING:
            mission = self._flight.mission if self._avoid_only else None
            seq = None if mission is None else mission.seq_to_resume(self._flight.brain.waypoint_index)
            if seq is not None:  # avoiding only: the mission resumes where the detour got to
                await self._set_resume_item(seq)
            mode = MISSION_MODES[self.autopilot]
            ok, why = await self._link.set_mode(mode, COMMAND_TIMEOUT_S)
            handed = f"the autopilot flies {mode}" if ok else f"{mode} not confirmed ({why})"
            self._switched_off = True
            self._set_state(ControlState.STANDBY, f"avoidance disarmed ({reading}): {handed}")
        elif was in (ControlState.WAITING, ControlState.WATCHING):
            self._switched_off = True
            self._set_state(ControlState.STANDBY, f"avoidance disarmed ({reading}): not taking control")
        else:
            self._say(SEVERITY_NOTICE, f"avoidance disarmed ({reading}); {was.value} already")
        return False

    @property
    def _watch_mode(self) -> str | None:
        """The autopilot's mission mode when the companion only avoids, else None."""
        return MISSION_MODES[self.autopilot] if self._avoid_only else None

    def _watch(self, now_s: float) -> None:
        """avoid_only, healthy: watch once the vehicle flies its mission."""
        mode = self._link.telemetry.mode
        if mode == self._watch_mode:
            self._set_state(ControlState.WATCHING, f"the vehicle flies {mode}; avoiding only (link.control "
                                                   "avoid_only)")
            self._flight.next_tick_s = None
        elif not self._waiting_said:
            self._waiting_said = True
            self._say(SEVERITY_INFO, f"waiting: avoidance arms when the vehicle flies {self._watch_mode} (now {mode})")

    async def _detour(self, now_s: float, out: BrainOutput) -> None:
        """avoid_only, in control: note the detour's waypoints; hand back once the brain
        tracks waypoints again (module docstring)."""
        self._waypoints_passed += [e for e in out.events if e.startswith("waypoint ")]
        if out.mode in AVOID_MODES:
            self._clear_steps = 0
            return
        self._last_clear = next((e for e in out.events if "->" in e), self._last_clear)
        self._clear_steps += 1
        if self._clear_steps < 2 or now_s < self._retry_after_s:
            return
        mission = self._flight.mission
        assert mission is not None, "avoid_only needs mission.source autopilot (companion.config)"
        seq = mission.seq_to_resume(self._flight.brain.waypoint_index)
        if seq is None:
            await self._mission_complete()
            return
        await self._resume_mission(now_s, seq)

    async def _set_resume_item(self, seq: int) -> None:
        """MISSION_SET_CURRENT ``seq`` before AUTO resumes, unless it is current already."""
        tel = self._link.telemetry
        if tel.mission_seq != seq:
            md = self.config.mission
            if not await self._link.set_mission_current(seq, md.download_timeout_s, md.download_attempts):
                self._say(SEVERITY_WARNING, f"MISSION_SET_CURRENT {seq} not confirmed; the autopilot resumes at "
                                            f"item #{tel.mission_seq}")

    async def _resume_mission(self, now_s: float, seq: int) -> None:
        passed = f"; in the detour: {', '.join(self._waypoints_passed)}" if self._waypoints_passed else ""
        await self._set_resume_item(seq)
        mode = MISSION_MODES[self.autopilot]
        ok, why = await self._link.set_mode(mode, COMMAND_TIMEOUT_S)
        if not ok:
            self._say(SEVERITY_WARNING, f"the vehicle refused {mode} ({why}); still in control, retrying in "
                                        f"{RETAKE_RETRY_S:g} s")
            self._retry_after_s = now_s + RETAKE_RETRY_S
            return
        self._set_state(ControlState.WATCHING, f"handed back to {mode} at mission item #{seq}: "
                                               f"{self._last_clear or 'way clear'}{passed}")
        self._waypoints_passed = []
        self._last_clear = ""
        self._clear_steps = 0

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
        self._clear_steps = 0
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
        if was not in COMMANDING and mode != MISSION_MODES[self.autopilot]:
            self._say(SEVERITY_NOTICE, f"standing down: not commanding; the vehicle stays in {mode}")
            return
        await self._set_autopilot_mode("standing down")

    async def hand_back(self, why: str) -> None:
        """Hand control back to the autopilot, if the companion holds it."""
        if self.state not in COMMANDING:
            return
        self.state = ControlState.HANDED_BACK
        await self._set_autopilot_mode(f"handed back: {why}")

    async def _set_autopilot_mode(self, what: str) -> None:
        mode = (RTL_MODE if self.config.mission.end_action == "rtl" else LOITER_MODE)[self.autopilot]
        try:
            ok, reason = await self._link.set_mode(mode, COMMAND_TIMEOUT_S)
        except LinkError as err:
            ok, reason = False, str(err)
        if ok:
            self._say(SEVERITY_NOTICE, f"{what}: the autopilot flies {mode}")
        else:
            self._say(SEVERITY_WARNING, f"{what}: {mode} not confirmed ({reason}); the autopilot's own timeout applies")
