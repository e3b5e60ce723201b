"""The companion process: camera + MAVLink in, attitude targets out, on asyncio.

Six tasks, one per I/O boundary, under one ``asyncio.TaskGroup``, each thin: the
decisions are in the parts they call.

* **mavlink receive** (the link backend's ``run``): telemetry into
  :class:`companion.link.base.VehicleTelemetry`;
* **clock** (TIMESYNC at :data:`TIMESYNC_PERIOD_S`, HEARTBEAT once a second): the
  vehicle-time estimate (companion.link.clock) and the companion's own heartbeat;
* **rates**: the streams kept at the rates the vehicle accepted (companion.rates);
* **camera**: frames into companion.alignment, which waits, bounded, for the telemetry
  that brackets their capture time and measures them with the attitude *at that time*;
* **control**: at every wake-up (news from the vehicle, a measurement, a lockstep pause,
  or :data:`HEALTH_POLL_S` without news) the health (companion.pilot.assess_health) and
  the control state (companion.pilot.Pilot, which steps the brain through
  companion.flight while in control), then what a ground station is due to see
  (companion.ground: the STATUSTEXTs of the state changes and brain events, the
  NAMED_VALUE_FLOATs);
* **stop**: on the caller's ``stop`` event, hand control back and end the others;
* **mission** (``mission.source: autopilot``): the autopilot's mission, downloaded at
  start (before control starts: without it there is nothing to fly, and the run ends
  with a :class:`LinkError` that says why) and again when MISSION_CURRENT says it
  changed (companion.mission).

Lockstep (the SITL's SYNC records): the SITL pauses at each frame and at each control
tick the companion asks for; the companion waits for the telemetry stamped at the
pause, handles what frames it can, and answers with a GRANT up to its next tick.
Nothing in the app reads the wall clock for control: ticks, staleness, retries and the
brain all run on vehicle time.

Shutdown (SIGINT/SIGTERM, or the caller's ``stop`` event): if the companion had control,
it hands it back (RTL if ``mission.end_action`` is rtl, else LOITER) with the link still
read, so the mode change is confirmed; then the tasks are cancelled and the link closes.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

from companion.alignment import FrameAligner
from companion.config import MAX_DISTANCE_M, MissionConfig
from companion.control import ControlState
from companion.flight import Flight
from companion.ground import SEVERITY_INFO, SEVERITY_WARNING, GroundReport, GroundValues
from companion.link.base import ROLL_LIMIT_PARAM, LinkError, VehicleLink
from companion.link.frame_stream import Sync
from companion.mission import AutopilotMission, MissionError, from_items
from companion.pilot import COMMAND_TIMEOUT_S, Pilot, assess_health
from companion.rates import RateKeeper
from companion.recorder import Recorder, escape

VEHICLE_WAIT_S = 30.0
SYNC_TELEMETRY_WAIT_S = 2.0
HEALTH_POLL_S = 0.1
"""The control task looks at link health at least this often (wall), even with no news."""
TIMESYNC_PERIOD_S = 0.25
"""TIMESYNC requests this often (companion clock); the heartbeat goes every fourth."""
RATE_CHECK_S = 0.25
"""The rates task looks at the measured rates this often (companion clock)."""


class CompanionApp:
    """One companion run: the parts and the tasks that feed them (module docstring)."""

    def __init__(self, config: MissionConfig, link: VehicleLink, camera, pipeline, log=print,
                 vehicle_wait_s: float = VEHICLE_WAIT_S, log_dir: Path | None = None):
        self.config = config
        self.link = link
        self.camera = camera
        self._log = log
        self._vehicle_wait_s = vehicle_wait_s
        self.recorder = Recorder(log_dir)
        self._wake = link.telemetry.changed
        lk = config.link
        self.frames = FrameAligner(link.telemetry, pipeline, self.recorder, lk, self.event, self._wake)
        self.ground = GroundReport(link, lk.statustext_rate_hz, lk.statustext_burst,
                                   GroundValues(lk.ground_values_rate_hz, lk.camera_timeout_s), self.event)
        self.flight = Flight(config, link, self.frames, self.recorder, self.say, self.ground.values)
        self.pilot = Pilot(config, link, self.flight, self.say)
        self.rates = RateKeeper(link, lk, self.event)
        self.pace = Pace()

    @property
    def state(self) -> ControlState:
        return self.pilot.state

    def event(self, text: str) -> None:
        t = self.link.telemetry.time_s or 0.0
        self.recorder.event(t, text)
        self._log(f"[{t:8.2f}] {escape(text)}")

    def say(self, severity: int, text: str) -> None:
        """An event a ground station is told of too (companion.ground)."""
        self.event(text)
        self.ground.say(self.link.telemetry.time_s or 0.0, severity, text)

    async def run(self, stop: asyncio.Event) -> None:
        """Fly until ``stop`` is set, then hand control back (with the link still read,
        so the mode change is confirmed). Raises :class:`LinkError` (in an
        ExceptionGroup) if the vehicle cannot be reached or cannot stream what the
        companion needs."""
        self.link.on_text = lambda severity, text: self.event(f"vehicle: {text}")
        self.link.on_note = lambda text: self.say(SEVERITY_WARNING, text)  # e.g. what its signing refused
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self.link.run(), name="mavlink receive")
                tg.create_task(self._clock_task(), name="clock")
                tg.create_task(self._until(stop), name="stop")
                await self._start()
                tg.create_task(self._rates_task(), name="rates")
                if self.config.mission.source == "autopilot":
                    tg.create_task(self._mission_task(), name="mission")
                tg.create_task(self._camera_task(), name="camera")
                tg.create_task(self._control_task(), name="control")
        except* _Stop:
            pass

    def close(self) -> dict:
        """Finish the records; returns the figures (frames, latency, dropped frames,
        messages the link's signing refused)."""
        refusals = self.link.refusals
        return self.recorder.close(self.pace.lockstep, self.state.value,
                                   signing_refused=None if refusals is None else refusals.as_dict())

    async def _until(self, stop: asyncio.Event) -> None:
        await stop.wait()
        await self.pilot.hand_back("shutdown")
        await self.ground.send(None, self.state)
        raise _Stop

    async def _start(self) -> None:
        autopilot = await self.link.wait_vehicle(self._vehicle_wait_s)
        self.flight.autopilot = autopilot
        self.event(f"vehicle found: {autopilot}, mode {self.link.telemetry.mode}")
        self.pilot.found(self.link.telemetry.now_s())
        await self.rates.negotiate()
        if self.config.mission.source == "autopilot":
            try:
                self.flight.set_mission(await self._download_mission())
            except MissionError as err:
                raise LinkError(f"mission.source autopilot: {err}") from None
        name = ROLL_LIMIT_PARAM[autopilot]
        limit = await self.link.read_param(name, COMMAND_TIMEOUT_S)
        configured = self.config.autopilot.roll_limit_deg
        if limit is None:
            self.event(f"warning: no answer for {name}; assuming the configured roll limit {configured:g} deg")
        elif limit + 1e-3 < configured:
            self.event(f"warning: vehicle {name} is {limit:g} deg, below the configured {configured:g} deg: "
                       "commands will be clipped and the guarantee envelope shrinks")

    async def _download_mission(self) -> AutopilotMission:
        """The vehicle's mission, downloaded and placed (:class:`LinkError`, :class:`MissionError`)."""
        md = self.config.mission
        items, home = await self.link.download_mission(md.download_timeout_s, md.download_attempts)
        mission = from_items(items, home, self.flight.autopilot, MAX_DISTANCE_M)
        self.say(SEVERITY_INFO, f"mission: downloaded from the autopilot: {mission.describe()}")
        for text in mission.skipped:
            self.event(f"mission: not on the companion's path: {text}")
        return mission

    # -- the tasks ---------------------------------------------------------------------

    async def _mission_task(self) -> None:
        """Download the mission again when the vehicle's MISSION_CURRENT says it changed;
        a download that fails keeps the mission flown and is tried again at the next change."""
        tried_total: int | None = None
        while True:
            await asyncio.sleep(RATE_CHECK_S)
            mission, total = self.flight.mission, self.link.telemetry.mission_total
            if mission is None or total is None or not mission.total_changed(total) or total == tried_total:
                continue
            tried_total = total  # once per change: a total the download does not explain is not asked again
            self.say(SEVERITY_INFO, f"mission: changed on the vehicle ({total} items, was {mission.expected_total}); "
                                    "downloading it again")
            try:
                self.flight.set_mission(await self._download_mission())
            except (LinkError, MissionError) as err:
                self.say(SEVERITY_WARNING, f"mission: {err}; still flying the mission downloaded before")

    async def _clock_task(self) -> None:
        n = 0
        while True:
            if n % 4 == 0:
                await self.link.send_heartbeat()
            try:
                await self.link.send_timesync()
            except LinkError:
                pass  # no vehicle yet
            n += 1
            await asyncio.sleep(TIMESYNC_PERIOD_S)

    async def _rates_task(self) -> None:
        while True:
            await asyncio.sleep(RATE_CHECK_S)
            await self.rates.check()

    async def _camera_task(self) -> None:
        pace = self.pace
        async for item in self.camera.records():
            if isinstance(item, Sync):
                if pace.on_sync():
                    self.event(f"lockstep: the SITL waits for this companion (paused at t={item.time_s:.2f} s)")
                self.link.catch_up()  # the pause's telemetry came before its SYNC
                if not await self.link.telemetry.wait_time(item.time_s, SYNC_TELEMETRY_WAIT_S):
                    self.event(f"lockstep: telemetry for t={item.time_s:.2f} s did not arrive; acting on what there is")
                pace.pause(item.time_s)
                self.frames.drain(item.time_s)
                self._wake.set()
                await pace.answered.wait()
                continue
            self.frames.add(item)
            pace.on_frame(self.recorder.frames)
            if pace.known and not pace.lockstep:  # in lockstep frames are handled at the pause
                self.frames.drain(self.link.telemetry.now_s())

    async def _control_task(self) -> None:
        loop = asyncio.get_running_loop()
        timer: asyncio.TimerHandle | None = None

        def health_poll() -> None:  # look at link health even when nothing arrives
            nonlocal timer
            self._wake.set()
            timer = loop.call_later(HEALTH_POLL_S, health_poll)

        health_poll()
        try:
            while True:
                await self._wake.wait()
                self._wake.clear()
                await self._control_once()
        finally:
            if timer is not None:
                timer.cancel()

    async def _control_once(self) -> None:
        pace = self.pace
        if pace.lockstep:
            now_s = pace.pause_s()
            if now_s is None:
                return  # between pauses: the vehicle is not waiting
        else:
            now_s = self.link.telemetry.now_s()
            if pace.known:
                self.frames.drain(now_s)
        if now_s is not None:
            health = assess_health(self.link, self.config.link, now_s, self.frames.camera_problem(now_s))
            await self.pilot.control(now_s, health, pace.known)
        await self.ground.send(now_s, self.state)
        if pace.lockstep and now_s is not None:
            tick = self.flight.next_tick_s
            until = tick if tick is not None else now_s + self.flight.period_s
            await self.camera.grant(max(until, now_s + 1e-6), self.link.targets_sent)
            pace.answered.set()


class Pace:
    """Whether the SITL runs in lockstep with this companion, and the pause it waits in.

    Known once a SYNC came (lockstep) or a second frame without one (free-running);
    until then frames wait and control is not taken, so a lockstep run is the same
    every time. In lockstep, vehicle time *now* is the pause's time; a pause is answered
    (GRANT) once, by the control task.
    """

    def __init__(self) -> None:
        self.known = False
        self.lockstep = False
        self._sync_s: float | None = None
        self.answered = asyncio.Event()
        """Set when the current pause has been answered."""

    def on_frame(self, frames: int) -> None:
        if frames >= 2:
            self.known = True  # a second frame without a SYNC: the camera runs free (unless a SYNC came)

    def on_sync(self) -> bool:
        """A SYNC came (the pause starts once its telemetry is in: :meth:`pause`); True
        for the first (the run is in lockstep)."""
        first = not self.lockstep
        self.known = self.lockstep = True
        return first

    def pause(self, time_s: float) -> None:
        """The vehicle waits at ``time_s`` for an answer."""
        self._sync_s = time_s
        self.answered.clear()

    def pause_s(self) -> float | None:
        """The pause's vehicle time while it waits for an answer, else None."""
        return None if self._sync_s is None or self.answered.is_set() else self._sync_s


class _Stop(Exception):
    """Raised inside the TaskGroup to cancel every task on shutdown."""
