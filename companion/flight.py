"""The brain flown on telemetry: one step, one attitude target.

The brain (companion.navigation.Brain, the object the in-process simulator flies) is
stepped on the vehicle clock: at every control period (``guidance.control_rate_hz``) and at
once when a frame's measurement is ready. A measurement is flown with the state at its
capture time, so bearings and heading belong together; without one, with the newest
state. Against PX4 the companion holds altitude and airspeed itself
(companion.longitudinal) and sends pitch and thrust with the roll; against ArduPlane it
sends roll only.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from companion.alignment import FrameAligner
from companion.config import MissionConfig
from companion.ground import SEVERITY_INFO, GroundValues
from companion.link.base import AttitudeTarget, Stale, VehicleLink
from companion.longitudinal import hold_pitch_thrust
from companion.messages import Measurement, VehicleState
from companion.navigation import Brain, BrainOutput
from companion.recorder import Recorder


class Flight:
    """Steps the brain when a tick is due or a measurement is new; sends its target."""

    def __init__(self, config: MissionConfig, link: VehicleLink, frames: FrameAligner, recorder: Recorder,
                 say: Callable[[int, str], None], values: GroundValues) -> None:
        self.config = config
        self._link = link
        self._frames = frames
        self._recorder = recorder
        self._say = say
        """Logs an event and tells the ground station (MAV_SEVERITY, text)."""
        self._values = values
        self.brain = Brain(config)
        self.autopilot = "ardupilot"
        """"ardupilot" or "px4", set when the vehicle is found."""
        self.period_s = 1.0 / config.guidance.control_rate_hz
        self.next_tick_s: float | None = None
        """Vehicle time of the next periodic step (None: at once)."""
        self._hold = config.altitude_hold.gains()
        self._last_brain_s: float | None = None

    def _state_to_fly(self, now_s: float, measurement: Measurement | None) -> VehicleState | None:
        """The state to fly: at the measurement's capture time when there is one (the
        bearings were taken then), else the newest; never older than the last step."""
        tel, lk = self._link.telemetry, self.config.link
        if measurement is not None and (self._last_brain_s is None or measurement.time_s >= self._last_brain_s):
            at = tel.state_at(measurement.time_s, lk.max_extrapolation_s, lk.max_telemetry_age_s)
            if at is not None:
                return at
        state = tel.state(now_s, lk.max_telemetry_age_s, lk.max_airspeed_age_s)
        return None if isinstance(state, Stale) else state

    async def step(self, now_s: float) -> BrainOutput | None:
        """One brain step if a tick is due or a measurement is new (None otherwise, or
        when no state can be flown)."""
        measurement = self._frames.peek()
        if measurement is None and self.next_tick_s is not None and now_s < self.next_tick_s - 1e-9:
            return None
        state = self._state_to_fly(now_s, measurement)
        if state is None:
            return None
        measurement, arrival = self._frames.take()
        out = self.brain.step(state, measurement)
        self._last_brain_s = state.time_s
        for text in out.events:
            self._say(SEVERITY_INFO, f"brain: {text}")
        self._values.on_step(state.time_s, out, measurement)
        target = self._target(state, out)
        await self._link.send_target(target)
        if arrival is not None:
            self._recorder.latency((time.perf_counter() - arrival) * 1000.0)
        self.next_tick_s = now_s + self.period_s
        self._recorder.row((
            state.time_s, out.mode.value, out.waypoint_index, out.target_id, out.eta_hat_rad, out.eta_d_rad,
            target.roll_rad, target.pitch_rad, target.thrust, out.mission_complete, measurement is not None,
        ))
        return out

    def _target(self, state: VehicleState, out: BrainOutput) -> AttitudeTarget:
        roll = out.setpoint.roll_rad
        if self.autopilot != "px4":
            return AttitudeTarget(state.time_s, roll)
        vehicle = self.config.vehicle
        hold = hold_pitch_thrust(state.altitude_m, state.airspeed_m_s, vehicle.altitude_m, vehicle.airspeed_m_s,
                                 self._hold)
        return AttitudeTarget(state.time_s, roll, hold.pitch_rad, hold.throttle, yaw_rad=state.heading_rad)
