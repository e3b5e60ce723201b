"""The companion process: camera + MAVLink in, attitude targets out, on asyncio.

Five tasks, one per I/O boundary, under one ``asyncio.TaskGroup``:

* **mavlink receive** (the link backend's ``run``): telemetry into
  :class:`companion.link.base.VehicleTelemetry`;
* **clock** (TIMESYNC at :data:`TIMESYNC_PERIOD_S`, HEARTBEAT once a second): the
  vehicle-time estimate (companion.link.clock) and the companion's own heartbeat;
* **rates**: the link is shared (a ground station's REQUEST_DATA_STREAM replaces the
  rates this companion asked for on ArduPilot): a stream arriving below
  ``link.min_rate_fraction`` of the accepted rate is asked for again, at most every
  ``link.rate_retry_s``, and said;
* **camera**: frames wait, bounded, for the telemetry that brackets their capture time,
  then go through :class:`companion.vision.VisionPipeline` with the attitude *at that
  time* (companion.control.frame_verdict; dropped frames are counted by reason);
* **control**: the control state (companion.control.control_transition) and the brain
  (companion.navigation.Brain, the object the in-process simulator flies) stepped on
  the vehicle clock: at every control period (``guidance.control_rate_hz``) and at once
  when a frame's measurement is ready. A measurement is flown with the state at its
  capture time, so bearings and heading belong together.

*Healthy* means: a message from the vehicle within ``link.link_timeout_s`` (companion
monotonic clock: any message, not only HEARTBEAT, so packet loss is not a lost link), a
HEARTBEAT recent enough to know the mode, attitude and position no older than
``link.max_telemetry_age_ms`` and airspeed no older than ``link.max_airspeed_age_ms``
at the vehicle time now (ages include the link delay, from TIMESYNC), and a usable
camera frame within ``link.camera_timeout_ms`` (frames that arrive but show no
horizon, no edges or a saturated exposure make the camera *unhealthy*, said as such,
never an obstacle filling the view). Control states: companion.control.

Rates: the companion asks for ATTITUDE, LOCAL_POSITION_NED and VFR_HUD at the
``link`` section's rates; a refused rate is retried at half the rate, down to the
least it can fly on (attitude samples at most half ``link.max_attitude_gap_ms`` apart,
position and airspeed twice per allowed age); below that it does not fly and says so
(:class:`LinkError`, exit status 1).

Against PX4 the companion holds altitude and airspeed itself (companion.longitudinal)
and sends pitch and thrust with the roll; against ArduPlane it sends roll only.

Lockstep (the SITL's SYNC records): the SITL pauses at each frame and at each control
tick the companion asks for; the companion waits for the telemetry stamped at the
pause, handles what frames it can, and answers with a GRANT up to its next tick.
Nothing in the app reads the wall clock for control: ticks, staleness, retries and the
brain all run on vehicle time.

Shutdown (SIGINT/SIGTERM, or the caller's ``stop`` event): the tasks are cancelled and,
if the companion had control, it hands it back (RTL if ``mission.end_action`` is rtl,
else LOITER) before the link closes.
"""

from __future__ import annotations

import asyncio
import collections
import time
from pathlib import Path

from companion.config import MissionConfig
from companion.control import COMMANDING, ControlState, FrameVerdict, Health, control_transition, frame_verdict
from companion.link.base import (
    CONTROL_MODE,
    LOITER_MODE,
    ROLL_LIMIT_PARAM,
    RTL_MODE,
    AttitudeTarget,
    LinkError,
    Stale,
    VehicleLink,
)
from companion.link.frame_stream import Sync
from companion.longitudinal import hold_pitch_thrust
from companion.messages import Frame, Measurement, VehicleState
from companion.navigation import Brain, BrainOutput
from companion.recorder import Recorder, escape

VEHICLE_WAIT_S = 30.0
COMMAND_TIMEOUT_S = 1.5
PX4_PRESTREAM_S = 0.5
"""Stream targets this long (vehicle time) before asking PX4 for OFFBOARD (> 2 Hz before)."""
RETAKE_RETRY_S = 1.0
"""After a refused mode change, try again this much later (vehicle time)."""
SYNC_TELEMETRY_WAIT_S = 2.0
HEALTH_POLL_S = 0.1
"""The control task looks at link health at least this often (wall), even with no news."""
TIMESYNC_PERIOD_S = 0.25
"""TIMESYNC requests this often (companion clock); the heartbeat goes every fourth."""
RATE_CHECK_S = 0.25
"""The rates task looks at the measured rates this often (companion clock)."""
PENDING_FRAMES = 16
"""Frames waiting for telemetry, at most (the oldest is dropped beyond)."""
MISSION_MODES = {"ardupilot": "AUTO", "px4": "MISSION"}
"""The autopilot flying its own mission, blind to obstacles: where standing down loiters."""


class CompanionApp:
    """One companion run: see the module docstring."""

    def __init__(self, config: MissionConfig, link: VehicleLink, camera, pipeline, log=print,
                 vehicle_wait_s: float = VEHICLE_WAIT_S, log_dir: Path | None = None):
        self.config = config
        self.link = link
        self.camera = camera
        self.pipeline = pipeline
        self._log = log
        self._vehicle_wait_s = vehicle_wait_s
        self._lk = config.link
        self.brain = Brain(config)
        self.recorder = Recorder(log_dir)
        self.state = ControlState.WAITING
        self.autopilot: str = "ardupilot"
        self._period_s = 1.0 / config.guidance.control_rate_hz
        self._hold = config.altitude_hold.gains()
        self._wake = link.telemetry.changed
        self._measurement: Measurement | None = None
        self._measurement_arrival: float | None = None
        self._pending: collections.deque[Frame] = collections.deque()
        self._newest_used_s: float | None = None
        self._last_good_frame_s: float | None = None
        self._last_brain_s: float | None = None
        self._next_tick_s: float | None = None
        self._healthy_at_s: float | None = None
        self._problem_kind = ""
        self._lockstep = False
        self._camera_known = False
        """Whether the camera is a lockstep SITL stream is known: a SYNC came (lockstep), or a
        second frame without one (free-running). Until then frames wait and control is not
        taken, so a lockstep run is the same every time."""
        self._sync_s: float | None = None
        self._sync_answered = asyncio.Event()
        self._prestream_from_s: float | None = None
        self._retry_after_s = -float("inf")
        self._mission_done_logged = False
        self._vision_errors = 0
        self._vision_problem: str | None = None
        """Why the newest processed frame gave no measurement (pipeline.last_status), if it did not."""
        self._rates: dict[str, float] = {}
        """Message rates the vehicle accepted, Hz."""
        self._rate_asked_s: dict[str, float] = {}
        self._health_timer: asyncio.TimerHandle | None = None

    # -- logging -----------------------------------------------------------------------

    def event(self, text: str) -> None:
        t = self.link.telemetry.time_s or 0.0
        self.recorder.event(t, text)
        self._log(f"[{t:8.2f}] {escape(text)}")

    def _drop(self, frame: Frame, why: str) -> None:
        self.recorder.dropped[why] += 1
        n = self.recorder.dropped[why]
        if n <= 3 or n % 100 == 0:
            self.event(f"camera: frame {frame.seq} (t={frame.time_s:.3f} s) dropped: {why} ({n} so far)")

    # -- the app -----------------------------------------------------------------------

    async def run(self, stop: asyncio.Event) -> None:
        """Fly until ``stop`` is set, then hand control back (with the link still read,
        so the mode change is confirmed). Raises :class:`LinkError` (in an
        ExceptionGroup) if the vehicle cannot be reached or cannot stream what the
        companion needs."""
        self.link.on_text = lambda severity, text: self.event(f"vehicle: {text}")
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self.link.run(), name="mavlink receive")
                tg.create_task(self._clock_task(), name="clock")
                tg.create_task(self._until(stop), name="stop")
                await self._start()
                tg.create_task(self._rates_task(), name="rates")
                tg.create_task(self._camera_task(), name="camera")
                tg.create_task(self._control_task(), name="control")
        except* _Stop:
            pass

    def close(self) -> dict:
        """Finish the records; returns the figures (frames, latency, dropped frames)."""
        return self.recorder.close(self._lockstep, self.state.value)

    async def _until(self, stop: asyncio.Event) -> None:
        await stop.wait()
        await self._hand_back("shutdown")
        raise _Stop

    async def _start(self) -> None:
        self.autopilot = await self.link.wait_vehicle(self._vehicle_wait_s)
        self.event(f"vehicle found: {self.autopilot}, mode {self.link.telemetry.mode}")
        self._healthy_at_s = self.link.telemetry.now_s()  # standing down counts from here
        lk = self._lk
        wanted = {  # name: (asked, least usable)
            "ATTITUDE": (lk.attitude_rate_hz, 2.0 / lk.max_attitude_gap_s),
            "LOCAL_POSITION_NED": (lk.position_rate_hz, 2.0 / lk.max_telemetry_age_s),
            "VFR_HUD": (lk.airspeed_rate_hz, 2.0 / lk.max_airspeed_age_s),
        }
        for name, (asked, least) in wanted.items():
            self._rates[name] = await self._negotiate_rate(name, asked, min(asked, least))
            self._rate_asked_s[name] = self.link.telemetry.time_s or 0.0
        name = ROLL_LIMIT_PARAM[self.autopilot]
        limit = await self.link.read_param(name, COMMAND_TIMEOUT_S)
        configured = self.config.autopilot.roll_limit_deg
        if limit is None:
            self.event(f"warning: no answer for {name}; assuming the configured roll limit {configured:g} deg")
        elif limit + 1e-3 < configured:
            self.event(f"warning: vehicle {name} is {limit:g} deg, below the configured {configured:g} deg: "
                       "commands will be clipped and the guarantee envelope shrinks")

    async def _negotiate_rate(self, name: str, asked_hz: float, least_hz: float) -> float:
        """The highest rate from ``asked_hz`` down (halving) that the vehicle accepts;
        :class:`LinkError` if none down to ``least_hz`` is."""
        hz = asked_hz
        refusals: list[str] = []
        while hz >= least_hz - 1e-9:
            why = await self.link.request_rate(name, hz, COMMAND_TIMEOUT_S)
            if why is None:
                if refusals:
                    self.event(f"link: {name} at {hz:g} Hz accepted after refusals ({'; '.join(refusals)})")
                return hz
            refusals.append(f"{hz:g} Hz: {why}")
            hz /= 2.0
        raise LinkError(f"the vehicle refused {name} at every rate from {asked_hz:g} down to {least_hz:g} Hz "
                        f"({'; '.join(refusals)}); the companion cannot fly on less")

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
        tel = self.link.telemetry
        while True:
            await asyncio.sleep(RATE_CHECK_S)
            now = tel.time_s
            if now is None or tel.link_age_s() is None or tel.link_age_s() > self._lk.link_timeout_s:
                continue
            for name, rate in self._rates.items():
                measured = tel.measured_rate_hz(name)
                since = now - self._rate_asked_s[name]  # negative after a vehicle reboot: due at once
                if measured >= self._lk.min_rate_fraction * rate or 0.0 <= since < self._lk.rate_retry_s:
                    continue
                self._rate_asked_s[name] = now
                self.event(f"link: {name} arrives at {measured:.0f} Hz, below the {rate:g} Hz the vehicle accepted "
                           "(another client changed the link's rates, or the vehicle restarted): asking again")
                why = await self.link.request_rate(name, rate, COMMAND_TIMEOUT_S)
                if why is not None:
                    self.event(f"link: {name} at {rate:g} Hz not confirmed ({why}); will ask again")

    # -- camera ------------------------------------------------------------------------

    async def _camera_task(self) -> None:
        async for item in self.camera.records():
            if isinstance(item, Sync):
                await self._on_sync(item.time_s)
                continue
            self.recorder.frames += 1
            if len(self._pending) >= PENDING_FRAMES:
                self._drop(self._pending.popleft(), "too many frames waiting for telemetry")
            self._pending.append(item)
            if not self._camera_known and self.recorder.frames >= 2:
                self._camera_known = True  # a second frame without a SYNC: the camera runs free
            if self._camera_known and not self._lockstep:  # in lockstep frames are handled at the pause
                self._drain_frames(self._now())

    async def _on_sync(self, time_s: float) -> None:
        self._camera_known = True
        if not self._lockstep:
            self._lockstep = True
            self.event(f"lockstep: the SITL waits for this companion (paused at t={time_s:.2f} s)")
        if not await self.link.telemetry.wait_time(time_s, SYNC_TELEMETRY_WAIT_S):
            self.event(f"lockstep: telemetry for t={time_s:.2f} s did not arrive; acting on what there is")
        self._sync_s = time_s
        self._drain_frames(time_s)
        self._sync_answered.clear()
        self._wake.set()
        await self._sync_answered.wait()

    def _now(self) -> float | None:
        """Vehicle time now: the pause in lockstep, else the clock estimate."""
        if self._lockstep and self._sync_s is not None:
            return self._sync_s
        return self.link.telemetry.now_s()

    def _drain_frames(self, now_s: float | None) -> None:
        """Handle the waiting frames, oldest first, as companion.control.frame_verdict says."""
        if now_s is None:
            return
        lk, tel = self._lk, self.link.telemetry
        while self._pending:
            frame = self._pending[0]
            attitude = tel.attitude_at(frame.time_s, lk.max_extrapolation_s, lk.max_attitude_gap_s)
            verdict = frame_verdict(frame.time_s, now_s, attitude is not None, self._newest_used_s,
                                    lk.max_frame_age_s, lk.max_frame_age_s)
            if verdict is FrameVerdict.WAIT:
                return
            self._pending.popleft()
            if verdict is not FrameVerdict.PROCESS or attitude is None:
                self._drop(frame, verdict.value)
                continue
            self._newest_used_s = frame.time_s
            self._process(frame, attitude.roll_rad, attitude.pitch_rad, attitude.yaw_rad)

    def _process(self, frame: Frame, roll_rad: float, pitch_rad: float, yaw_rad: float) -> None:
        try:
            state = self.link.telemetry.state_at(frame.time_s, self._lk.max_extrapolation_s,
                                                 self._lk.max_telemetry_age_s)
            height_m = state.altitude_m if state is not None and state.altitude_m > 0.0 else None  # above home
            m = self.pipeline.process(frame.image, frame.time_s, roll_rad, pitch_rad, heading_rad=yaw_rad,
                                      height_m=height_m)
        except ValueError as err:
            self._vision_errors += 1
            if self._vision_errors <= 5:
                self.event(f"vision: frame {frame.seq} skipped: {err}")
            return
        if m is None:
            status = self.pipeline.last_status
            self._vision_problem = status.reason if status is not None else "no measurement"
            self.recorder.dropped[status.kind.value if status is not None else "no measurement"] += 1
            return
        self._vision_problem = None
        self.recorder.measurements += 1
        self._last_good_frame_s = m.time_s
        self._measurement = m
        self._measurement_arrival = frame.arrival_monotonic
        self._wake.set()

    # -- control -----------------------------------------------------------------------

    async def _control_task(self) -> None:
        loop = asyncio.get_running_loop()

        def health_poll() -> None:  # look at link health even when nothing arrives
            self._wake.set()
            self._health_timer = loop.call_later(HEALTH_POLL_S, health_poll)

        health_poll()
        try:
            while True:
                await self._wake.wait()
                self._wake.clear()
                await self._control_once()
        finally:
            if self._health_timer is not None:
                self._health_timer.cancel()

    async def _control_once(self) -> None:
        if self._lockstep:
            if self._sync_s is None or self._sync_answered.is_set():
                return
            now_s: float | None = self._sync_s
        else:
            now_s = self._now()
            if self._camera_known:
                self._drain_frames(now_s)
        if now_s is not None:
            await self._control(now_s)
        if self._lockstep and self._sync_s is not None and not self._sync_answered.is_set():
            until = self._next_tick_s if self._next_tick_s is not None else self._sync_s + self._period_s
            await self.camera.grant(max(until, self._sync_s + 1e-6), self.link.targets_sent)
            self._sync_answered.set()

    def _health(self, now_s: float) -> Health:
        tel, lk = self.link.telemetry, self._lk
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
        age = None if self._last_good_frame_s is None else now_s - self._last_good_frame_s
        if (age is None or age > lk.camera_timeout_s) and self._vision_problem is not None:
            # frames arrive but say nothing of the world
            return Health(f"camera unhealthy: {self._vision_problem}", link_alive=True, kind="camera")
        if age is None:
            return Health("no usable camera frame yet", link_alive=True, kind="camera")
        if age > lk.camera_timeout_s:
            return Health(f"camera frames stale (newest usable {age:.2f} s old{self._drop_summary()})",
                          link_alive=True, kind="camera")
        return Health(None, link_alive=True)

    def _drop_summary(self) -> str:
        if not self.recorder.dropped:
            return ""
        return "; dropped so far: " + ", ".join(f"{n} {why}" for why, n in self.recorder.dropped.most_common(3))

    async def _control(self, now_s: float) -> None:
        tel = self.link.telemetry
        health = self._health(now_s)
        if health.problem is None or not health.link_alive or self._healthy_at_s is None:
            self._healthy_at_s = now_s  # a dead link does not count towards standing down: no mode change gets through
        control_mode = CONTROL_MODE[self.autopilot]
        decision = control_transition(self.state, health, tel.mode, control_mode, now_s - self._healthy_at_s,
                                      self._lk.stand_down_s, self._problem_kind)
        self._problem_kind = health.kind
        if decision.reason is not None:
            was = self.state
            self._set_state(decision.state, decision.reason or "")
            if decision.stand_down:
                await self._stand_down(was)
                return
            if decision.state is ControlState.WAITING:
                self._prestream_from_s = None
        st = self.state
        if st in (ControlState.PAUSED, ControlState.STANDBY, ControlState.STOOD_DOWN, ControlState.HANDED_BACK):
            return
        if st is ControlState.WAITING:
            if health.problem is None and self._camera_known and now_s >= self._retry_after_s:
                await self._take_control(now_s)
            return
        if st is ControlState.TAKING:
            await self._step(now_s)
            if self._prestream_from_s is not None and now_s - self._prestream_from_s >= PX4_PRESTREAM_S:
                await self._request_control(now_s)
            return
        out = await self._step(now_s)
        if out is not None and out.mission_complete:
            await self._mission_complete()

    def _set_state(self, state: ControlState, why: str) -> None:
        self.state = state
        self.event(f"{state.value}: {why}")

    async def _take_control(self, now_s: float) -> None:
        if self.autopilot == "px4":
            self._prestream_from_s = now_s
            self._next_tick_s = None
            self._set_state(ControlState.TAKING, f"streaming targets {PX4_PRESTREAM_S:g} s before OFFBOARD")
            await self._step(now_s)
            return
        await self._request_control(now_s)

    async def _request_control(self, now_s: float) -> None:
        mode = CONTROL_MODE[self.autopilot]
        ok, why = await self.link.set_mode(mode, COMMAND_TIMEOUT_S)
        if not ok:
            self._set_state(ControlState.WAITING, f"the vehicle refused {mode} ({why}); retrying")
            self._retry_after_s = now_s + RETAKE_RETRY_S
            self._prestream_from_s = None
            return
        self._set_state(ControlState.IN_CONTROL, f"took control in {mode}")
        if self.autopilot != "px4":
            await self._step(now_s)

    def _brain_state(self, now_s: float, measurement: Measurement | None) -> VehicleState | None:
        """The state to fly: at the measurement's capture time when there is one (the
        bearings were taken then), else the newest; never older than the last step."""
        tel, lk = self.link.telemetry, self._lk
        if measurement is not None and (self._last_brain_s is None or measurement.time_s >= self._last_brain_s):
            at = tel.state_at(measurement.time_s, lk.max_extrapolation_s, lk.max_telemetry_age_s)
            if at is not None:
                return at
        state = tel.state(now_s, lk.max_telemetry_age_s, lk.max_airspeed_age_s)
        return None if isinstance(state, Stale) else state

    async def _step(self, now_s: float) -> BrainOutput | None:
        """One brain step if a tick is due or a measurement is new; send its target."""
        measurement = self._measurement
        if measurement is None and self._next_tick_s is not None and now_s < self._next_tick_s - 1e-9:
            return None
        state = self._brain_state(now_s, measurement)
        if state is None:
            return None
        self._measurement = None
        arrival, self._measurement_arrival = self._measurement_arrival, None
        out = self.brain.step(state, measurement)
        self._last_brain_s = state.time_s
        for text in out.events:
            self.event(f"brain: {text}")
        target = self._target(state, out)
        await self.link.send_target(target)
        if arrival is not None:
            self.recorder.latency((time.perf_counter() - arrival) * 1000.0)
        self._next_tick_s = now_s + self._period_s
        self.recorder.row((
            state.time_s, out.mode.value, out.waypoint_index, out.target_id, out.eta_hat_rad, out.eta_d_rad,
            target.roll_rad, target.pitch_rad, target.thrust, out.mission_complete, measurement is not None,
        ))
        return out

    def _target(self, state: VehicleState, out: BrainOutput) -> AttitudeTarget:
        roll = out.setpoint.roll_rad
        if self.autopilot != "px4":
            return AttitudeTarget(state.time_s, roll)
        hold = hold_pitch_thrust(state.altitude_m, state.airspeed_m_s, self.config.vehicle.altitude_m,
                                 self.config.vehicle.airspeed_m_s, self._hold)
        return AttitudeTarget(state.time_s, roll, hold.pitch_rad, hold.throttle, yaw_rad=state.heading_rad)

    async def _mission_complete(self) -> None:
        action = self.config.mission.end_action
        if action == "orbit":
            if not self._mission_done_logged:
                self._mission_done_logged = True
                self.event("mission complete: orbiting the last waypoint (end_action orbit)")
            return
        await self._hand_back(f"mission complete (end_action {action})")

    def _hand_back_mode(self) -> str:
        return (RTL_MODE if self.config.mission.end_action == "rtl" else LOITER_MODE)[self.autopilot]

    async def _stand_down(self, was: ControlState) -> None:
        """Give the aircraft to the autopilot's own loiter (or RTL): if the companion had
        control, or the vehicle flies its mission blind (from WAITING). A pilot flying
        any other mode is left alone."""
        if was not in COMMANDING and self.link.telemetry.mode != MISSION_MODES[self.autopilot]:
            self.event(f"standing down: not commanding; the vehicle stays in {self.link.telemetry.mode}")
            return
        await self._set_autopilot_mode("standing down")

    async def _hand_back(self, why: str) -> None:
        if self.state not in COMMANDING:
            return
        self.state = ControlState.HANDED_BACK
        await self._set_autopilot_mode(f"handed back: {why}")

    async def _set_autopilot_mode(self, what: str) -> None:
        mode = self._hand_back_mode()
        try:
            ok, reason = await self.link.set_mode(mode, COMMAND_TIMEOUT_S)
        except LinkError as err:
            ok, reason = False, str(err)
        if ok:
            self.event(f"{what}: the autopilot flies {mode}")
        else:
            self.event(f"{what}: {mode} not confirmed ({reason}); the autopilot's own timeout applies")


class _Stop(Exception):
    """Raised inside the TaskGroup to cancel every task on shutdown."""

