"""The companion process: camera + MAVLink in, attitude targets out, on asyncio.

Four tasks, one per I/O boundary, under one ``asyncio.TaskGroup``:

* **mavlink receive** (the link backend's ``run``): telemetry into
  :class:`companion.link.base.VehicleTelemetry`;
* **camera**: frames -> :class:`companion.vision.VisionPipeline` (attitude interpolated
  to each frame's capture time) -> the newest Measurement;
* **control**: the state machine below, and the brain (companion.navigation.Brain, the
  object the in-process simulator flies) stepped on the vehicle clock: at every
  control period (``sim.control_rate_hz``) and at once when a frame's measurement is
  ready (so a frame's answer does not wait for the next tick);
* **heartbeat**: the companion's HEARTBEAT once a second.

Control states::

    WAITING --healthy--> TAKING --mode accepted--> IN_CONTROL --mission end--> HANDED_BACK
                                                   |     ^       (end_action loiter/rtl)
                                         unhealthy v     | healthy again
                                                  PAUSED
    IN_CONTROL / PAUSED --vehicle left the control mode--> STANDBY (never retakes it)

*Healthy* means: a vehicle HEARTBEAT within :data:`HEARTBEAT_TIMEOUT_S` (companion
monotonic clock), a complete vehicle state, and a camera frame within the frame
timeout of vehicle time. Taking control is a mode change to GUIDED (ArduPlane) or,
after :data:`PX4_PRESTREAM_S` of streaming targets, OFFBOARD (PX4). While PAUSED no
targets go out: the autopilot then holds for GUIDED_TIMEOUT and loiters (ArduPlane;
targets resume control when health returns) or fails over to Hold (PX4, which the
companion then treats as STANDBY). Every change is logged once, with its reason.

Against PX4 the companion holds altitude and airspeed itself (companion.longitudinal)
and sends pitch and thrust with the roll; against ArduPlane it sends roll only.

Lockstep (the SITL's SYNC records): the camera task handles a frame only when the SITL
pauses, after the telemetry stamped at that time has arrived, and the control task
answers every pause with a GRANT up to its next tick. Nothing in the app reads the
wall clock for control: ticks, frame staleness and the brain all run on vehicle time.

Shutdown (SIGINT/SIGTERM, or the caller's ``stop`` event): the tasks are cancelled and,
if the companion had control, it hands it back (RTL if ``mission.end_action`` is rtl,
else LOITER) before the link closes.
"""

from __future__ import annotations

import asyncio
import csv
import enum
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from companion.config import MissionConfig
from companion.link.base import (
    CONTROL_MODE, LOITER_MODE, ROLL_LIMIT_PARAM, RTL_MODE, AttitudeTarget, LinkError, VehicleLink,
)
from companion.link.frame_stream import Frame, Sync
from companion.longitudinal import HoldGains, hold_pitch_thrust
from companion.messages import Measurement, VehicleState
from companion.navigation import Brain, BrainOutput

HEARTBEAT_TIMEOUT_S = 3.0
"""No vehicle HEARTBEAT for this long (monotonic clock) is a lost link."""
VEHICLE_WAIT_S = 30.0
COMMAND_TIMEOUT_S = 1.5
PX4_PRESTREAM_S = 0.5
"""Stream targets this long (vehicle time) before asking PX4 for OFFBOARD (> 2 Hz before)."""
RETAKE_RETRY_S = 1.0
SYNC_TELEMETRY_WAIT_S = 2.0
HEALTH_POLL_S = 0.1
"""The control task looks at link health at least this often (wall), even with no news."""
CONTROL_COLUMNS = (
    "time_s", "mode", "waypoint_index", "target_id", "eta_hat_rad", "eta_d_rad", "roll_cmd_rad",
    "pitch_cmd_rad", "thrust", "mission_complete", "measurement",
)
"""Columns of control.csv: one row per brain step whose target was sent."""


class ControlState(enum.Enum):
    WAITING = "waiting"
    TAKING = "taking control"
    IN_CONTROL = "in control"
    PAUSED = "paused"
    STANDBY = "standby"
    HANDED_BACK = "handed back"


@dataclass
class AppRecord:
    """What the run leaves behind (written to ``--log-dir``)."""

    rows: list[tuple] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    latencies_ms: list[float] = field(default_factory=list)
    """Frame fully read -> the SET_ATTITUDE_TARGET computed from it sent, per frame."""
    frames: int = 0
    measurements: int = 0


class CompanionApp:
    """One companion run: see the module docstring."""

    def __init__(self, config: MissionConfig, link: VehicleLink, camera, pipeline, log=print,
                 vehicle_wait_s: float = VEHICLE_WAIT_S):
        self.config = config
        self.link = link
        self.camera = camera
        self.pipeline = pipeline
        self._log = log
        self._vehicle_wait_s = vehicle_wait_s
        self.brain = Brain(config)
        self.record = AppRecord()
        self.state = ControlState.WAITING
        self.autopilot: str | None = None
        self._period_s = 1.0 / config.sim.control_rate_hz
        self._frame_timeout_s = max(0.5, 5.0 / config.camera.frame_rate_hz)
        self._hold = HoldGains()
        self._wake = link.telemetry.changed
        self._measurement: Measurement | None = None
        self._measurement_arrival: float | None = None
        self._last_frame_s: float | None = None
        self._next_tick_s: float | None = None
        self._lockstep = False
        self._sync_s: float | None = None
        self._sync_answered = asyncio.Event()
        self._stashed: Frame | None = None
        self._prestream_from_s: float | None = None
        self._retry_after = 0.0
        self._mission_done_logged = False
        self._vision_errors = 0

    # -- logging -----------------------------------------------------------------------

    def event(self, text: str) -> None:
        t = self.link.telemetry.time_s or 0.0
        self.record.events.append((t, text))
        self._log(f"[{t:8.2f}] {text}")

    # -- the app -----------------------------------------------------------------------

    async def run(self, stop: asyncio.Event) -> None:
        """Fly until ``stop`` is set, then hand control back (with the link still read,
        so the mode change is confirmed). Raises :class:`LinkError` (in an
        ExceptionGroup) if the vehicle cannot be reached."""
        self.link.on_text = lambda severity, text: self.event(f"vehicle: {text}")
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self.link.run(), name="mavlink receive")
                tg.create_task(self._heartbeat_task(), name="heartbeat")
                tg.create_task(self._until(stop), name="stop")
                await self._start()
                tg.create_task(self._camera_task(), name="camera")
                tg.create_task(self._control_task(), name="control")
        except* _Stop:
            pass

    async def _until(self, stop: asyncio.Event) -> None:
        await stop.wait()
        await self._hand_back("shutdown")
        raise _Stop

    async def _start(self) -> None:
        self.autopilot = await self.link.wait_vehicle(self._vehicle_wait_s)
        self.event(f"vehicle found: {self.autopilot}, mode {self.link.telemetry.mode}")
        rate = self.config.sim.control_rate_hz
        refused = await self.link.request_rates(
            {"ATTITUDE": rate, "LOCAL_POSITION_NED": rate, "VFR_HUD": min(rate, 10.0)}, COMMAND_TIMEOUT_S)
        for r in refused:
            self.event(f"warning: the vehicle refused a message rate: {r}")
        name = ROLL_LIMIT_PARAM[self.autopilot]
        limit = await self.link.read_param(name, COMMAND_TIMEOUT_S)
        configured = self.config.autopilot.roll_limit_deg
        if limit is None:
            self.event(f"warning: no answer for {name}; assuming the configured roll limit {configured:g} deg")
        elif limit + 1e-3 < configured:
            self.event(f"warning: vehicle {name} is {limit:g} deg, below the configured {configured:g} deg: "
                       "commands will be clipped and the guarantee envelope shrinks")

    async def _heartbeat_task(self) -> None:
        while True:
            await self.link.send_heartbeat()
            await asyncio.sleep(1.0)

    # -- camera ------------------------------------------------------------------------

    async def _camera_task(self) -> None:
        async for item in self.camera.records():
            if isinstance(item, Sync):
                await self._on_sync(item.time_s)
                continue
            self.record.frames += 1
            if self._lockstep:
                self._stashed = item  # handled at the pause, with the telemetry of its instant
            else:
                self._process(item)

    async def _on_sync(self, time_s: float) -> None:
        if not self._lockstep:
            self._lockstep = True
            self.event(f"lockstep: the SITL waits for this companion (paused at t={time_s:.2f} s)")
        if not await self.link.telemetry.wait_time(time_s, SYNC_TELEMETRY_WAIT_S):
            self.event(f"lockstep: telemetry for t={time_s:.2f} s did not arrive; acting on what there is")
        if self._stashed is not None:
            frame, self._stashed = self._stashed, None
            self._process(frame)
        self._sync_s = time_s
        self._sync_answered.clear()
        self._wake.set()
        await self._sync_answered.wait()

    def _process(self, frame: Frame) -> None:
        tel = self.link.telemetry
        self._last_frame_s = frame.time_s if self._last_frame_s is None else max(self._last_frame_s, frame.time_s)
        attitude = tel.attitude_at(frame.time_s)
        if attitude is None:
            return
        try:
            m = self.pipeline.process(frame.image, frame.time_s, *attitude)
        except ValueError as err:
            self._vision_errors += 1
            if self._vision_errors <= 5:
                self.event(f"vision: frame {frame.seq} skipped: {err}")
            return
        if m is not None:
            self.record.measurements += 1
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
            self._health_timer.cancel()

    async def _control_once(self) -> None:
        if self._lockstep:
            if self._sync_s is None or self._sync_answered.is_set():
                return
            now_s = self._sync_s
        else:
            now_s = self.link.telemetry.time_s
        await self._control(now_s)
        if self._lockstep and self._sync_s is not None and not self._sync_answered.is_set():
            until = self._next_tick_s if self._next_tick_s is not None else now_s + self._period_s
            await self.camera.grant(max(until, now_s + 1e-6), self.link.targets_sent)
            self._sync_answered.set()

    def _health(self, now_s: float | None) -> str | None:
        """None when healthy, else the reason."""
        tel = self.link.telemetry
        age = tel.heartbeat_age_s()
        if age is None or age > HEARTBEAT_TIMEOUT_S:
            return f"lost the vehicle heartbeat ({'never heard' if age is None else f'{age:.1f} s ago'})"
        if tel.state() is None or now_s is None:
            return "no complete vehicle state yet"
        if self._last_frame_s is None:
            return "no camera frame yet"
        if now_s - self._last_frame_s > self._frame_timeout_s:
            return f"camera frames stale (newest {now_s - self._last_frame_s:.2f} s old)"
        return None

    async def _control(self, now_s: float | None) -> None:
        tel = self.link.telemetry
        why = self._health(now_s)
        control_mode = CONTROL_MODE[self.autopilot]
        st = self.state
        if st in (ControlState.IN_CONTROL, ControlState.PAUSED) and tel.mode != control_mode:
            self._set_state(ControlState.STANDBY, f"the vehicle left {control_mode} (now {tel.mode}): someone else "
                                                  "flies it; not commanding")
            return
        if st is ControlState.IN_CONTROL and why is not None:
            self._set_state(ControlState.PAUSED, f"stopped commanding: {why}")
            return
        if st is ControlState.PAUSED and why is None:
            self._set_state(ControlState.IN_CONTROL, "healthy again: commanding")
        if st is ControlState.WAITING:
            if why is not None or time.monotonic() < self._retry_after:
                return
            await self._take_control(now_s)
            return
        if st is ControlState.TAKING:
            if why is not None:
                self._set_state(ControlState.WAITING, f"not taking control: {why}")
                self._prestream_from_s = None
                return
            await self._step(now_s)
            if now_s - self._prestream_from_s >= PX4_PRESTREAM_S:
                await self._request_control(now_s)
            return
        if self.state is ControlState.IN_CONTROL:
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
            self._retry_after = time.monotonic() + RETAKE_RETRY_S
            return
        self._set_state(ControlState.IN_CONTROL, f"took control in {mode}")
        if self.autopilot != "px4":
            await self._step(now_s)

    async def _step(self, now_s: float) -> BrainOutput | None:
        """One brain step if a tick is due or a measurement is new; send its target."""
        measurement = self._measurement
        if measurement is None and self._next_tick_s is not None and now_s < self._next_tick_s - 1e-9:
            return None
        state = self.link.telemetry.state()
        if state is None:
            return None
        self._measurement = None
        arrival, self._measurement_arrival = self._measurement_arrival, None
        out = self.brain.step(state, measurement)
        for text in out.events:
            self.event(f"brain: {text}")
        target = self._target(state, out)
        await self.link.send_target(target)
        if arrival is not None:
            self.record.latencies_ms.append((time.perf_counter() - arrival) * 1000.0)
        self._next_tick_s = now_s + self._period_s
        self.record.rows.append((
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

    async def _hand_back(self, why: str) -> None:
        if self.state not in (ControlState.IN_CONTROL, ControlState.PAUSED, ControlState.TAKING):
            return
        action = self.config.mission.end_action
        mode = (RTL_MODE if action == "rtl" else LOITER_MODE)[self.autopilot]
        self.state = ControlState.HANDED_BACK
        try:
            ok, reason = await self.link.set_mode(mode, COMMAND_TIMEOUT_S)
        except LinkError as err:
            ok, reason = False, str(err)
        if ok:
            self.event(f"handed back: {why}: the autopilot flies {mode}")
        else:
            self.event(f"handed back: {why}: {mode} not confirmed ({reason}); the autopilot's own timeout applies")

    # -- outputs -----------------------------------------------------------------------

    def write_log(self, out_dir: Path) -> dict:
        """control.csv, events.log and latency.json in ``out_dir``; returns the latency figures."""
        out_dir.mkdir(parents=True, exist_ok=True)
        with (out_dir / "control.csv").open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(CONTROL_COLUMNS)
            for row in self.record.rows:
                w.writerow(["" if x is None else (f"{x:.6g}" if isinstance(x, float) else x) for x in row])
        (out_dir / "events.log").write_text("".join(f"{t:9.2f}  {text}\n" for t, text in self.record.events))
        lat = sorted(self.record.latencies_ms)
        figures = {
            "frames": self.record.frames,
            "measurements": self.record.measurements,
            "latency_samples": len(lat),
            "latency_p50_ms": _percentile(lat, 50),
            "latency_p99_ms": _percentile(lat, 99),
            "latency_max_ms": lat[-1] if lat else None,
            "lockstep": self._lockstep,
            "final_state": self.state.value,
        }
        (out_dir / "latency.json").write_text(json.dumps(figures | {"latencies_ms": lat}, indent=1) + "\n")
        return figures


class _Stop(Exception):
    """Raised inside the TaskGroup to cancel every task on shutdown."""


def _percentile(sorted_values: list[float], q: float) -> float | None:
    if not sorted_values:
        return None
    k = (len(sorted_values) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (k - lo)
