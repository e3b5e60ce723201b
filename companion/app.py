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
* **control**: at every wake-up (news from the vehicle, a measurement, or
  :data:`HEALTH_POLL_S` without news; once the run is known to be in lockstep this task
  ends, and each pause is acted on by the camera task that reads it: companion.lockstep)
  the health (companion.pilot.assess_health) and
  the control state (companion.pilot.Pilot, which steps the brain through
  companion.flight while in control), then what a ground station is due to see
  (companion.ground: the STATUSTEXTs of the state changes and brain events, the
  NAMED_VALUE_FLOATs);
* **stop**: on the caller's ``stop`` event, hand control back and end the others;
* **mission** (``mission.source: autopilot``): the autopilot's mission, downloaded at
  start (before control starts: without it there is nothing to fly, and the run ends
  with a :class:`LinkError` that says why) and again when MISSION_CURRENT says it
  changed (companion.mission_sync).

Lockstep (the SITL's SYNC records, companion.lockstep): the SITL pauses at each frame
and at each control tick the companion asks for; the companion waits for the telemetry
stamped at the pause, handles what frames it can, and answers with a GRANT up to its
next tick.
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
from companion.config import MissionConfig
from companion.control import ControlState
from companion.flight import Flight
from companion.ground import SEVERITY_WARNING, GroundReport, GroundValues
from companion.link.base import LinkError, VehicleLink
from companion.link.frame_stream import Sync
from companion.lockstep import Pace
from companion.mission_sync import MissionSync
from companion.pilot import COMMAND_TIMEOUT_S, Pilot, assess_health
from companion.rates import RateKeeper
from companion.recorder import Recorder, escape

VEHICLE_WAIT_S = 30.0
HEALTH_POLL_S = 0.1
"""The control task looks at link health at least this often (wall), even with no news."""
TIMESYNC_PERIOD_S = 0.25
"""TIMESYNC requests this often (companion clock); the heartbeat goes every fourth."""
RATE_CHECK_S = 0.25
"""The rates task looks at the measured rates this often (companion clock)."""


class CompanionApp:
    """One companion run: the parts and the tasks that feed them (module docstring).

    About 160 lines, at the house's ~150: the start-up and the thin tasks (clock, rates,
    mission, camera, control) that each hand their input to a part (FrameAligner,
    GroundReport, the control state in companion.control, the Recorder); one control
    step is :meth:`_control_once`, which joins them."""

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
        self.missions = MissionSync(config, link, self.flight, self.say, self.event)
        self.rates = RateKeeper(link, lk, self.event)
        self.pace = Pace(link, camera, self.frames, self.event)
        self._acting = asyncio.Lock()
        """One control step at a time (the control task's, or a lockstep pause's)."""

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
            await self.missions.start()
        await self.flight.check_roll_limit(COMMAND_TIMEOUT_S, self.event)

    # -- the tasks ---------------------------------------------------------------------

    async def _mission_task(self) -> None:
        while True:
            await asyncio.sleep(RATE_CHECK_S)
            await self.missions.check()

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
                await pace.hold(item, self._at_pause)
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
            while not self.pace.lockstep:  # in lockstep each pause is acted on by the camera task (Pace.hold)
                await self._wake.wait()
                self._wake.clear()
                if not self.pace.lockstep:
                    await self._control_once(self.link.telemetry.now_s())
        finally:
            if timer is not None:
                timer.cancel()

    async def _at_pause(self, now_s: float) -> tuple[float | None, float]:
        """Lockstep: the control step at the pause's time; the next tick and the period, for the GRANT."""
        await self._control_once(now_s)
        return self.flight.next_tick_s, self.flight.period_s

    async def _control_once(self, now_s: float | None) -> None:
        """Health, control state and brain at vehicle time ``now_s`` (None: not known
        yet), then what a ground station is due to see."""
        pace = self.pace
        async with self._acting:
            if pace.known and not pace.lockstep:
                self.frames.drain(now_s)
            if now_s is not None:
                health = assess_health(self.link, self.config.link, now_s, self.frames.camera_problem(now_s))
                await self.pilot.control(now_s, health, pace.known)
            await self.ground.send(now_s, self.state)


class _Stop(Exception):
    """Raised inside the TaskGroup to cancel every task on shutdown."""
