"""The companion app against a scripted vehicle, in process: no sockets, no SITL.

A fake link plays a vehicle whose clock runs RATE times faster than the companion's
(as a SITL at a speed-up) and whose telemetry can stop part by part; a fake camera
sends frames stamped on that clock; a fake pipeline records which frames it was given.
What the app does with them is the time-alignment contract of companion.app.

The vehicle's clock is the wall clock times RATE, so a busy machine covers less of a
scenario in a given vehicle time; each test therefore runs until the event it checks
has happened (bounded by HANG_S of wall time, for a hang), not for a fixed vehicle time."""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

import numpy as np

from companion.app import CompanionApp
from companion.config import load_config
from companion.control import ControlState
from companion.link.base import AttitudeSample, AttitudeTarget, PositionSample, VehicleLink
from companion.link.frame_stream import Frame
from companion.messages import Measurement

FIG5 = Path(__file__).resolve().parent.parent / "configs" / "paper_fig5_waypoints.yaml"
RATE = 10.0
"""Vehicle seconds per companion second."""
HANG_S = 60.0
"""Wall-clock bound of a scenario: a hung app, not a timing assertion."""


class ScriptedVehicle(VehicleLink):
    """A vehicle flying straight north at 15 m/s; ``attitude_until_s`` /
    ``position_until_s`` stop those streams at that vehicle time."""

    def __init__(self, attitude_until_s: float = math.inf, position_until_s: float = math.inf):
        super().__init__()
        self.t0 = time.monotonic()
        self.attitude_until_s = attitude_until_s
        self.position_until_s = position_until_s
        self.targets: list[AttitudeTarget] = []
        self.texts: list[tuple[int, str, int, int]] = []
        self.values: list[tuple[float, str, float]] = []

    def vehicle_s(self) -> float:
        return RATE * (time.monotonic() - self.t0)

    async def run(self) -> None:
        tel, k = self.telemetry, 0
        while True:
            t = self.vehicle_s()
            if t <= self.attitude_until_s:
                tel.on_attitude(AttitudeSample(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            if t <= self.position_until_s:
                tel.on_position(PositionSample(t, 15.0 * t, 0.0, 50.0, 15.0, 0.0))
            tel.on_time(t)
            tel.on_airspeed(15.0)
            if k % 10 == 0:
                tel.on_heartbeat(tel.mode or "AUTO")
            k += 1
            await asyncio.sleep(0.02 / RATE)  # 50 Hz of vehicle time

    def catch_up(self) -> None:
        pass  # run() hands every sample over as it makes it

    async def wait_vehicle(self, timeout_s: float) -> str:
        self.telemetry.autopilot = "ardupilot"
        return "ardupilot"

    async def send_heartbeat(self) -> None:
        pass

    async def send_statustext(self, severity: int, text: str, text_id: int, chunk_seq: int) -> None:
        self.texts.append((severity, text, text_id, chunk_seq))

    async def send_named_float(self, time_s: float, name: str, value: float) -> None:
        self.values.append((time_s, name, value))

    async def send_timesync(self) -> None:
        now = time.monotonic()
        self.telemetry.on_timesync(now, now, self.vehicle_s())

    async def request_rate(self, name: str, rate_hz: float, timeout_s: float) -> str | None:
        return None

    async def read_param(self, name: str, timeout_s: float) -> float | None:
        return 45.0

    async def set_mode(self, mode: str, timeout_s: float) -> tuple[bool, str]:
        self.telemetry.mode = mode
        return True, ""

    async def send_target(self, target: AttitudeTarget) -> None:
        self.targets.append(target)
        self.targets_sent += 1

    async def close(self) -> None:
        pass


class Camera:
    """Frames at 30 Hz of the vehicle's time, stamped with it."""

    def __init__(self, vehicle: ScriptedVehicle):
        self.vehicle = vehicle

    async def records(self):
        seq = 0
        while True:
            yield Frame(np.zeros((4, 4, 3), np.uint8), self.vehicle.vehicle_s(), seq, time.perf_counter())
            seq += 1
            await asyncio.sleep(1.0 / 30.0 / RATE)

    async def grant(self, until_s: float, targets_sent: int) -> None:
        pass

    async def close(self) -> None:
        pass


class Pipeline:
    """Records the (capture time, roll) of every frame it is given; sees nothing."""

    last_status = None

    def __init__(self):
        self.given: list[float] = []

    def process(self, image, time_s, roll_rad, pitch_rad, heading_rad=None, height_m=None, airspeed_m_s=None):
        self.given.append(time_s)
        return Measurement(time_s, ())


def run_app(app: CompanionApp, until) -> None:
    """Run ``app`` until ``until()`` holds (polled every 10 ms of wall time), then stop it;
    AssertionError if that takes HANG_S."""

    async def main() -> None:
        stop = asyncio.Event()
        task = asyncio.create_task(app.run(stop))
        try:
            async with asyncio.timeout(HANG_S):
                while not until():
                    await asyncio.sleep(0.01)
        except TimeoutError:
            raise AssertionError(f"the scenario did not come about within {HANG_S:g} s") from None
        finally:
            stop.set()
            await asyncio.wait_for(task, HANG_S)

    asyncio.run(main())


TOO_OLD = "older than link.max_frame_age_ms (late frame, or telemetry never caught up)"


def test_a_frame_whose_attitude_never_arrives_is_dropped_not_flown():
    # GIVEN a vehicle whose ATTITUDE stops once the app commands on frames it was given
    # (an event, not a fixed vehicle time: a busy machine may take longer to get there),
    # while frames keep coming; and a stand-down (link.stand_down_s) beyond the scenario,
    # so that how long a busy machine lets it run on does not change the app's state
    vehicle = ScriptedVehicle()
    pipeline = Pipeline()
    config = load_config(FIG5, {"link.stand_down_s": 600.0})
    app = CompanionApp(config, vehicle, Camera(vehicle), pipeline, log=lambda text: None)

    def attitude_stopped_and_frames_dropped() -> bool:
        if vehicle.attitude_until_s == math.inf:
            if app.state is ControlState.IN_CONTROL and pipeline.given and vehicle.targets:
                vehicle.attitude_until_s = vehicle.vehicle_s()
            return False
        return vehicle.vehicle_s() >= vehicle.attitude_until_s + 3.0 and app.recorder.dropped[TOO_OLD] > 0

    run_app(app, attitude_stopped_and_frames_dropped)
    stopped_s = vehicle.attitude_until_s
    # THEN no frame captured after the last attitude sample (plus the 5 ms it may be
    # propagated) was given to the vision pipeline: each was dropped and counted
    newest = app.link.telemetry.newest_attitude_s()
    assert newest is not None and newest <= stopped_s + 1e-9
    assert pipeline.given and max(pipeline.given) <= newest + app.config.link.max_extrapolation_s + 1e-9
    # every frame is accounted for: given to vision, dropped with a reason, or still waiting
    dropped = sum(app.recorder.dropped.values())
    assert app.recorder.frames == len(pipeline.given) + dropped + len(app.frames.pending)
    assert app.recorder.dropped[TOO_OLD] > 0
    # AND the app stopped commanding on the stale attitude (then handed back at shutdown): no
    # target is for a time past the last attitude sample and the propagation it allows (a frame
    # that old may still be flown)
    assert app.state is ControlState.HANDED_BACK
    assert vehicle.targets and max(t.time_s for t in vehicle.targets) <= (
        newest + app.config.link.max_extrapolation_s + 1e-9)


def test_a_stale_position_makes_the_app_stop_commanding_and_say_which():
    # GIVEN a vehicle whose LOCAL_POSITION_NED stops 1 s after the app took control; attitude goes on
    vehicle = ScriptedVehicle()
    texts: list[str] = []
    config = load_config(FIG5)
    pipeline = Pipeline()
    app = CompanionApp(config, vehicle, Camera(vehicle), pipeline, log=texts.append)

    def position_stops_after_take_over() -> bool:
        if vehicle.position_until_s == math.inf and any("took control" in t for t in texts):
            vehicle.position_until_s = vehicle.vehicle_s() + 1.0
        return any("standing down" in t for t in texts)

    run_app(app, position_stops_after_take_over)
    stale_from_s = vehicle.position_until_s
    # THEN it took control, stopped commanding once the position was older than the
    # limit, and named the position as the reason
    paused = [t for t in texts if "stopped commanding" in t]
    assert any("took control" in t for t in texts)
    assert paused and "position" in paused[0] and "attitude" not in paused[0]
    limit_s = config.link.max_telemetry_age_s
    # AND no target went out computed from a state after the position went stale
    assert vehicle.targets and max(t.time_s for t in vehicle.targets) <= stale_from_s + limit_s + 0.1
    # AND after link.stand_down_s of it, the vehicle still answering, it stood down
    assert any("stood down: cannot fly safely" in t and "position" in t for t in texts)
    assert any("standing down: the autopilot flies LOITER" in t for t in texts)


def test_a_frame_stamped_in_the_future_is_dropped_and_does_not_freeze_the_staleness_check():
    # GIVEN a camera that stamps its 61st frame 1000 s ahead, then stalls (frames stop) once
    # that frame is out and t >= 4 s
    vehicle = ScriptedVehicle()
    pipeline = Pipeline()
    config = load_config(FIG5)

    class BadCamera(Camera):
        stalled_at_s: float | None = None

        async def records(self):
            seq = 0
            while seq <= 60 or self.vehicle.vehicle_s() < 4.0:
                stamp = self.vehicle.vehicle_s() + (1000.0 if seq == 60 else 0.0)
                yield Frame(np.zeros((4, 4, 3), np.uint8), stamp, seq, time.perf_counter())
                seq += 1
                await asyncio.sleep(1.0 / 30.0 / RATE)
            self.stalled_at_s = self.vehicle.vehicle_s()
            await asyncio.Event().wait()  # the camera stalls

    texts: list[str] = []
    camera = BadCamera(vehicle)
    app = CompanionApp(config, vehicle, camera, pipeline, log=texts.append)
    seen: list[ControlState] = []  # the app's state once the stall is older than twice the camera timeout

    def stall_old() -> bool:
        stalled = camera.stalled_at_s
        if stalled is None or vehicle.vehicle_s() < stalled + 2.0 * config.link.camera_timeout_ms / 1000.0:
            return False
        seen.append(app.state)
        return True

    run_app(app, stall_old)
    # THEN the future frame was dropped, never given to vision
    assert app.recorder.dropped["stamped in the future of the vehicle clock"] == 1
    assert camera.stalled_at_s is not None and max(pipeline.given) <= camera.stalled_at_s
    # AND the stall was noticed: not commanding, because the camera frames are stale
    assert seen[-1] in (ControlState.PAUSED, ControlState.STOOD_DOWN)
    said = [t for t in texts if "commanding" in t or "stood down" in t]
    assert said and "camera frames stale" in said[-1]
