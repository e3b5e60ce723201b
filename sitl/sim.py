"""The in-process closed loop: sensors -> brain -> autopilot -> dynamics, at fixed steps.

The loop below is the whole simulator, written out once like the block diagram:

    every frame period:   measurement = sensor.measure(t, truth)
    every control period: setpoint    = brain.step(telemetry(truth), newest frame or None)
    every dt:             truth       = dynamics.step(truth, roll command, roll loop, dt)
                          score clearance and collision from truth

The brain is the same object the MAVLink companion flies (companion.navigation.Brain).
Truth is used only to drive the sensor and to score.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from companion.config import MissionConfig
from companion.messages import Measurement, VehicleState
from companion.navigation import Brain, Mode
from sitl import dynamics
from sitl.world import World

LOG_COLUMNS = (
    "time_s", "north_m", "east_m", "heading_rad", "roll_rad", "roll_cmd_rad", "mode",
    "waypoint_index", "target_id", "eta_hat_rad", "eta_d_rad", "clearance_m",
    "cylinder_id", "cylinder_range_m",
)
"""Columns of the flight log, one row per control step (timeseries.csv has these).
``target_id`` is the sensor's track id; ``cylinder_id``/``cylinder_range_m`` are truth:
the world index of the cylinder whose surface is nearest and the range to its centre."""


class Sensor(Protocol):
    def measure(self, time_s: float, state: dynamics.AircraftState) -> Measurement | None: ...


@dataclass
class FlightLog:
    """Rows of :data:`LOG_COLUMNS` plus events; ``array(name)`` gives a column."""

    rows: list[tuple] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)

    def array(self, name: str) -> np.ndarray:
        i = LOG_COLUMNS.index(name)
        if name == "mode":
            return np.array([r[i] for r in self.rows], dtype=object)
        return np.array([np.nan if r[i] is None else r[i] for r in self.rows], dtype=float)


@dataclass
class SimResult:
    config: MissionConfig
    world: World
    log: FlightLog
    collided: bool
    min_clearance_m: float
    waypoints_reached: int
    mission_complete: bool
    sim_time_s: float
    wall_time_s: float
    time_in_mode_s: dict[str, float]
    sensor_kind: str


def roll_loop(config: MissionConfig) -> dynamics.RollLoop:
    ap = config.autopilot
    return dynamics.RollLoop(
        airspeed_m_s=config.vehicle.airspeed_m_s,
        roll_limit_rad=ap.roll_limit_rad,
        roll_time_constant_s=ap.roll_time_constant_s,
        roll_rate_limit_rad_s=ap.roll_rate_limit_rad_s,
        second_order=ap.roll_response == "second_order",
        natural_frequency_rad_s=ap.roll_natural_frequency_rad_s,
        damping_ratio=ap.roll_damping_ratio,
    )


def initial_state(config: MissionConfig) -> dynamics.AircraftState:
    n, e = config.vehicle.initial.position_ne_m
    return dynamics.AircraftState(n, e, config.vehicle.initial.heading_rad, 0.0)


def make_sensor(config: MissionConfig, world: World) -> Sensor:
    if config.sensor.kind == "vision":
        from sitl.camera import VisionSensor  # OpenCV rendering only when asked for

        return VisionSensor(config, world)
    from sitl.sensors import GeometricSensor

    return GeometricSensor(config.sensor, world)


def nearest_cylinder(cylinders, north_m: float, east_m: float) -> tuple[int | None, float | None]:
    """World index of the cylinder whose surface is nearest, and the range to its centre."""
    best, best_gap, best_range = None, math.inf, None
    for c in cylinders:
        rho = math.hypot(north_m - c.north_m, east_m - c.east_m)
        if rho - c.radius_m < best_gap:
            best, best_gap, best_range = c.index, rho - c.radius_m, rho
    return best, best_range


class WaypointScore:
    """Scores waypoints from truth: waypoint i counts once the aircraft passes within
    ``mission.waypoint_radius_m`` of it after waypoint i-1 was reached."""

    def __init__(self, config: MissionConfig):
        self._wps = [(float(n), float(e)) for n, e in config.mission.waypoints_ne_m]
        self._r2 = config.mission.waypoint_radius_m**2
        self.reached = 0

    def update(self, north_m: float, east_m: float) -> None:
        if self.reached < len(self._wps):
            wn, we = self._wps[self.reached]
            if (north_m - wn) ** 2 + (east_m - we) ** 2 <= self._r2:
                self.reached += 1


class TruthScore:
    """The scoring of a flight from truth, the one used by ``sitl sim`` and ``sitl serve``:
    call :meth:`step` after every simulation step.

    Collision: the whole step is tested against the world (a thin wall cannot be jumped
    through), skipped only when the step is shorter than the clearance at its start (it
    cannot reach any obstacle then). Clearance: at every step's end. Waypoints:
    :class:`WaypointScore`.
    """

    def __init__(self, config: MissionConfig, world: World, north_m: float, east_m: float):
        self.world = world
        self.waypoints = WaypointScore(config)
        self.collided = False
        self.clearance_m = world.clearance_m(north_m, east_m)
        """At the end of the last step."""
        self.min_clearance_m = self.clearance_m

    def step(self, north0_m: float, east0_m: float, north1_m: float, east1_m: float) -> list[str]:
        """Score the step from (north0, east0) to (north1, east1); returns the events it gave."""
        events = []
        if (self.clearance_m <= math.hypot(north1_m - north0_m, east1_m - east0_m)
                and self.world.collided((north0_m, east0_m), (north1_m, east1_m))):
            if not self.collided:
                events.append("COLLISION")
            self.collided = True
        self.clearance_m = self.world.clearance_m(north1_m, east1_m)
        if self.clearance_m < self.min_clearance_m:
            self.min_clearance_m = self.clearance_m
        before = self.waypoints.reached
        self.waypoints.update(north1_m, east1_m)
        if self.waypoints.reached != before:
            events.append(f"truth: waypoint {before} reached")
        return events


def mission_complete(collided: bool, waypoints_reached: int, waypoints_total: int, brain_complete: bool) -> bool:
    """summary.json's ``mission_complete``, in ``sitl sim`` and ``sitl fly`` alike: truth
    reached every waypoint, the brain sequenced its mission to the end, and the aircraft
    never collided."""
    return not collided and waypoints_reached == waypoints_total and brain_complete


def time_in_mode(rows: Iterable[tuple[float, str]], end_s: float) -> dict[str, float]:
    """Seconds spent in each mode from (time_s, mode) control rows in time order: the mode
    changes only at control steps, so each row's mode holds until the next row, the last
    until the end of the flight ``end_s`` (``sitl sim`` and ``sitl fly`` alike)."""
    out = {m.value: 0.0 for m in Mode}
    prev: tuple[float, str] | None = None
    for row in rows:
        if prev is not None:
            out[prev[1]] += row[0] - prev[0]
        prev = row
    if prev is not None:
        out[prev[1]] += max(0.0, end_s - prev[0])
    return {k: round(v, 3) for k, v in out.items()}


def log_modes(log: FlightLog) -> Iterator[tuple[float, str]]:
    """The (time_s, mode) pairs of a flight log's rows."""
    i_t, i_mode = LOG_COLUMNS.index("time_s"), LOG_COLUMNS.index("mode")
    return ((row[i_t], row[i_mode]) for row in log.rows)


def run(config: MissionConfig, sensor: Sensor | None = None, on_control=None) -> SimResult:
    """Fly ``config`` in process. ``on_control(t, truth, output)`` is called each control
    step (the vision run uses it to record frames)."""
    world = World.from_config(config.world, config.vehicle.altitude_m)
    sensor = sensor if sensor is not None else make_sensor(config, world)
    brain = Brain(config)
    loop = roll_loop(config)
    truth = initial_state(config)
    score = TruthScore(config, world, truth.north_m, truth.east_m)
    log = FlightLog()
    dt = config.sim.dt_s
    frame_period, control_period = 1.0 / config.measurement_rate_hz, 1.0 / config.guidance.control_rate_hz
    v, alt = config.vehicle.airspeed_m_s, config.vehicle.altitude_m
    cylinders = [c for c in world.cylinders if c.collidable]

    t, next_frame, next_control = 0.0, 0.0, 0.0
    roll_cmd, frame, mode = 0.0, None, Mode.WAYPOINT
    end_time = config.sim.duration_s
    wall_start = time.perf_counter()
    n_steps = int(round(config.sim.duration_s / dt))
    for k in range(n_steps):
        t = k * dt
        if t >= end_time:
            break
        if t + 1e-9 >= next_frame:  # sensor
            next_frame += frame_period
            m = sensor.measure(t, truth)
            if m is not None:
                frame = m
        if t + 1e-9 >= next_control:  # brain
            next_control += control_period
            telemetry = VehicleState(t, truth.north_m, truth.east_m, alt, truth.heading_rad, v, truth.roll_rad)
            out = brain.step(telemetry, frame)
            frame = None
            roll_cmd, mode = out.setpoint.roll_rad, out.mode
            for ev in out.events:
                log.events.append((t, ev))
            near_id, near_range = nearest_cylinder(cylinders, truth.north_m, truth.east_m)
            log.rows.append((
                t, truth.north_m, truth.east_m, truth.heading_rad, truth.roll_rad, roll_cmd, mode.value,
                out.waypoint_index, out.target_id, out.eta_hat_rad, out.eta_d_rad,
                score.clearance_m, near_id, near_range,
            ))
            if on_control is not None:
                on_control(t, truth, out)
            if out.mission_complete and end_time == config.sim.duration_s:
                end_time = min(end_time, t + config.sim.after_mission_s)
        new = dynamics.step(truth, roll_cmd, loop, dt)  # autopilot inner loop + eq (1)
        for ev in score.step(truth.north_m, truth.east_m, new.north_m, new.east_m):
            log.events.append((t + dt, ev))
        truth = new
    sim_time = t + dt
    reached = score.waypoints.reached
    return SimResult(
        config=config, world=world, log=log, collided=score.collided, min_clearance_m=score.min_clearance_m,
        waypoints_reached=reached,
        mission_complete=mission_complete(score.collided, reached, len(config.mission.waypoints_ne_m),
                                          brain.mission_complete),
        sim_time_s=sim_time, wall_time_s=time.perf_counter() - wall_start,
        time_in_mode_s=time_in_mode(log_modes(log), sim_time),
        sensor_kind=config.sensor.kind,
    )
