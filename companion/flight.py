"""The brain flown on telemetry: one step, one attitude target.

The brain (companion.navigation.Brain, the object the in-process simulator flies) is
stepped on the vehicle clock: at every control period (``guidance.control_rate_hz``) and at
once when a frame's measurement is ready. A measurement is flown with the state at its
capture time, so bearings and heading belong together; without one, with the newest
state. Against PX4 the companion holds altitude and airspeed itself
(companion.longitudinal) and sends pitch and thrust with the roll; against ArduPlane it
sends roll only.

With ``mission.source: autopilot`` the brain flies the downloaded mission
(:meth:`Flight.set_mission`); while the companion only watches (``link.control:
avoid_only``) the brain is stepped without commanding and its waypoint follows the
autopilot's (:meth:`Flight._follow_autopilot`: MISSION_CURRENT, MISSION_ITEM_REACHED).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from companion.alignment import FrameAligner
from companion.config import MissionConfig
from companion.ground import SEVERITY_INFO, GroundValues
from companion.link.base import ROLL_LIMIT_PARAM, AttitudeTarget, Stale, VehicleLink
from companion.longitudinal import hold_pitch_thrust
from companion.messages import Measurement, VehicleState
from companion.mission import AutopilotMission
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
        self.mission: AutopilotMission | None = None
        """The autopilot's mission the brain flies (mission.source autopilot), else None."""
        self._followed: tuple[int | None, int | None] = (None, None)
        """The autopilot's MISSION_CURRENT and MISSION_ITEM_REACHED seqs last followed."""

    async def check_roll_limit(self, timeout_s: float, event: Callable[[str], None]) -> None:
        """Warn (``event``) if the vehicle's roll limit is unknown or below the configured one."""
        name = ROLL_LIMIT_PARAM[self.autopilot]
        limit = await self._link.read_param(name, timeout_s)
        configured = self.config.autopilot.roll_limit_deg
        if limit is None:
            event(f"warning: no answer for {name}; assuming the configured roll limit {configured:g} deg")
        elif limit + 1e-3 < configured:
            event(f"warning: vehicle {name} is {limit:g} deg, below the configured {configured:g} deg: "
                  "commands will be clipped and the guarantee envelope shrinks")

    def set_mission(self, mission: AutopilotMission) -> None:
        """Fly the autopilot's (new) mission, from the waypoint of its current item."""
        self.mission = mission
        seq = self._link.telemetry.mission_seq
        self.brain.set_mission(mission.waypoints_ne_m, 0 if seq is None else mission.index_of_seq(seq))
        self._followed = (seq, self._link.telemetry.mission_reached_seq)

    def _follow_autopilot(self) -> bool:
        """While the autopilot flies its mission: the brain's waypoint is the one of its
        current item (it sequenced one, or a ground station set another), and past the
        last waypoint it reached. True if the brain's waypoint changed."""
        mission, tel = self.mission, self._link.telemetry
        if mission is None or (tel.mission_seq, tel.mission_reached_seq) == self._followed:
            return False
        seen_seq, seen_reached = self._followed
        self._followed = (tel.mission_seq, tel.mission_reached_seq)
        brain, was = self.brain, self.brain.waypoint_index
        index = was
        if tel.mission_seq is not None and tel.mission_seq != seen_seq:
            index = mission.index_of_seq(tel.mission_seq)
        reached = tel.mission_reached_seq
        if reached is not None and reached != seen_reached and reached in mission.seqs:
            index = max(index, mission.seqs.index(reached) + 1)
        if index == was:
            return False
        brain.set_waypoint(index)
        n = len(mission.seqs)
        if index >= n > was:
            self._say(SEVERITY_INFO, f"brain: mission complete: the autopilot reached its last waypoint "
                                     f"(#{mission.seqs[-1]})")
        else:
            self._say(SEVERITY_INFO, f"brain: waypoint {brain.waypoint_index} next, as the autopilot's mission "
                                     f"(item #{tel.mission_seq})")
        return True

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

    async def step(self, now_s: float, command: bool = True) -> BrainOutput | None:
        """One brain step if a tick is due or a measurement is new (None otherwise, or
        when no state can be flown). ``command`` False: the autopilot flies its mission
        and the companion watches: no target is sent, and the brain follows the
        autopilot's mission item."""
        followed = not command and self._follow_autopilot()
        measurement = self._frames.peek()
        if measurement is None and not followed and self.next_tick_s is not None and (
                now_s < self.next_tick_s - 1e-9):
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
        if command:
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
