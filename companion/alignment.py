"""Camera frames in time with the telemetry: wait, align, measure.

A frame is de-rotated only with the attitude *at its capture time*, so it waits,
bounded by ``link.max_frame_age_ms``, for the ATTITUDE samples that bracket that time;
it then goes through the vision pipeline with that attitude (and the height above home
at that time), or is dropped and counted by reason (companion.control.frame_verdict:
too old, stamped in the future of the vehicle clock, older than one already used). The
newest measurement waits here, with its arrival time for the latency figures, until the
control loop flies it (:meth:`FrameAligner.take`).

Frames that arrive but show no horizon, no edges or a saturated exposure make the
camera *unhealthy*, said as such (:meth:`FrameAligner.camera_problem`), never an
obstacle filling the view.
"""

from __future__ import annotations

import asyncio
import collections
from collections.abc import Callable

from companion.config import Link
from companion.control import FrameVerdict, frame_verdict
from companion.link.base import VehicleTelemetry
from companion.messages import Frame, Measurement
from companion.recorder import Recorder

PENDING_FRAMES = 16
"""Frames waiting for telemetry, at most (the oldest is dropped beyond)."""
VISION_ERRORS_SAID = 5
"""Vision errors said in the events, at most (all are counted as skipped frames)."""


class FrameAligner:
    """The frames waiting for telemetry and the newest measurement (module docstring)."""

    def __init__(self, telemetry: VehicleTelemetry, pipeline, recorder: Recorder, lk: Link,
                 event: Callable[[str], None], wake: asyncio.Event) -> None:
        self._tel = telemetry
        self._pipeline = pipeline
        self._recorder = recorder
        self._lk = lk
        self._event = event
        self._wake = wake
        self.pending: collections.deque[Frame] = collections.deque()
        self._newest_used_s: float | None = None
        self._last_good_frame_s: float | None = None
        self._vision_errors = 0
        self._vision_problem: str | None = None
        """Why the newest processed frame gave no measurement (pipeline.last_status), if it did not."""
        self._measurement: Measurement | None = None
        self._arrival: float | None = None

    def peek(self) -> Measurement | None:
        """The newest measurement not yet flown (kept)."""
        return self._measurement

    def take(self) -> tuple[Measurement | None, float | None]:
        """The newest measurement not yet flown and its frame's arrival (perf_counter), once."""
        out = self._measurement, self._arrival
        self._measurement = self._arrival = None
        return out

    def add(self, frame: Frame) -> None:
        self._recorder.frames += 1
        if len(self.pending) >= PENDING_FRAMES:
            self._drop(self.pending.popleft(), "too many frames waiting for telemetry")
        self.pending.append(frame)

    def drain(self, now_s: float | None) -> None:
        """Handle the waiting frames, oldest first, as companion.control.frame_verdict says."""
        if now_s is None:
            return
        lk = self._lk
        while self.pending:
            frame = self.pending[0]
            attitude = self._tel.attitude_at(frame.time_s, lk.max_extrapolation_s, lk.max_attitude_gap_s)
            verdict = frame_verdict(frame.time_s, now_s, attitude is not None, self._newest_used_s,
                                    lk.max_frame_age_s, lk.max_frame_age_s)
            if verdict is FrameVerdict.WAIT:
                return
            self.pending.popleft()
            if verdict is not FrameVerdict.PROCESS or attitude is None:
                self._drop(frame, verdict.value)
                continue
            self._newest_used_s = frame.time_s
            self._process(frame, attitude.roll_rad, attitude.pitch_rad, attitude.yaw_rad)

    def _drop(self, frame: Frame, why: str) -> None:
        dropped = self._recorder.dropped
        dropped[why] += 1
        n = dropped[why]
        if n <= 3 or n % 100 == 0:
            self._event(f"camera: frame {frame.seq} (t={frame.time_s:.3f} s) dropped: {why} ({n} so far)")

    def _process(self, frame: Frame, roll_rad: float, pitch_rad: float, yaw_rad: float) -> None:
        try:
            state = self._tel.state_at(frame.time_s, self._lk.max_extrapolation_s, self._lk.max_telemetry_age_s)
            height_m = state.altitude_m if state is not None and state.altitude_m > 0.0 else None  # above home
            airspeed_m_s = state.airspeed_m_s if state is not None else None
            m = self._pipeline.process(frame.image, frame.time_s, roll_rad, pitch_rad, heading_rad=yaw_rad,
                                       height_m=height_m, airspeed_m_s=airspeed_m_s)
        except ValueError as err:
            self._vision_errors += 1
            if self._vision_errors <= VISION_ERRORS_SAID:
                self._event(f"vision: frame {frame.seq} skipped: {err}")
            return
        if m is None:
            status = self._pipeline.last_status
            self._vision_problem = status.reason if status is not None else "no measurement"
            self._recorder.dropped[status.kind.value if status is not None else "no measurement"] += 1
            return
        self._vision_problem = None
        self._recorder.measurements += 1
        self._last_good_frame_s = m.time_s
        self._measurement = m
        self._arrival = frame.arrival_monotonic
        self._wake.set()

    def camera_problem(self, now_s: float) -> str | None:
        """Why the camera cannot be flown on at vehicle time ``now_s``, or None."""
        age = None if self._last_good_frame_s is None else now_s - self._last_good_frame_s
        timeout_s = self._lk.camera_timeout_s
        if (age is None or age > timeout_s) and self._vision_problem is not None:
            return f"camera unhealthy: {self._vision_problem}"  # frames arrive but say nothing of the world
        if age is None:
            return "no usable camera frame yet"
        if age > timeout_s:
            return f"camera frames stale (newest usable {age:.2f} s old{self._drop_summary()})"
        return None

    def _drop_summary(self) -> str:
        dropped = self._recorder.dropped
        if not dropped:
            return ""
        return "; dropped so far: " + ", ".join(f"{n} {why}" for why, n in dropped.most_common(3))
