#!/usr/bin/env python3
"""Time the SITL truth geometry: World.clearance_m + World.collided per 100 Hz step and
GeometricSensor.measure per frame, on the scenes the speed contract names.

    .venv/bin/python scripts/bench_geometry.py

Scenes: 5 cylinders + 2 straight walls; 3 cylinders + a straight wall + a 500 m sine wall
(~1000 segments at 0.5 m); the paper's fig 7 sine wall (2200 m, ~4400 segments). The
aircraft flies along the sine wall at a wall-following standoff, weaving a little, and
heading 10 deg either side of the wall, the situation the simulation spends its time in.
Each figure is the best of several repeats in CPU time of this process
(``time.process_time``: the machine is shared, and CPU time does not count the time
other processes hold the cores), in microseconds.
"cold" runs start from a fresh World and sensor, so they include building the per-cell
caches on first visit (what one simulated flight sees); "warm" ones revisit cached cells.
"""

from __future__ import annotations

import math
import time
from itertools import pairwise

from companion import config as cfg
from sitl.dynamics import AircraftState
from sitl.sensors import GeometricSensor
from sitl.world import World

REPEATS = 5


def _world(obstacles: list[dict]) -> World:
    return World.from_config(cfg.World.model_validate({"obstacles": obstacles}))


def scenes() -> dict[str, tuple[list[dict], float]]:
    """name -> (obstacles, east of the flight line)."""
    cylinders = [{"type": "cylinder", "center_ne_m": [100 + 40 * i, 20 * (-1) ** i], "radius_m": 10} for i in range(5)]
    straight = [{"type": "wall", "points_ne_m": [[0, 80], [400, 80]]},
                {"type": "wall", "points_ne_m": [[0, -80], [400, -90]]}]
    sine_500 = {"type": "sine_wall", "start_ne_m": [0, -100], "direction_deg": 0, "length_m": 500,
                "amplitude_m": 20, "wavelength_m": 100}
    fig7 = {"type": "sine_wall", "start_ne_m": [-100, -60], "direction_deg": 0, "length_m": 2200,
            "amplitude_m": 20, "wavelength_m": 300}
    return {
        "5 cylinders + 2 straight walls": (cylinders + straight, -43.0),
        "3 cylinders + wall + 500 m sine wall": (cylinders[:3] + straight[:1] + [sine_500], -43.0),
        "fig 7: 2200 m sine wall": ([fig7], -30.0),
    }


def path(east_m: float, n: int = 2000) -> list[AircraftState]:
    """North along the wall at 0.15 m per step (15 m/s at 100 Hz), weaving +-5 m."""
    return [
        AircraftState(0.15 * k, east_m + 5.0 * math.sin(0.01 * k), math.radians(10.0) * math.sin(0.003 * k), 0.0)
        for k in range(n)
    ]


def best_us(setup, fn, n: int) -> float:
    """Best CPU time per call of ``fn(setup())`` over REPEATS, setup not timed."""
    best = math.inf
    for _ in range(REPEATS):
        arg = setup()
        t0 = time.process_time()
        fn(arg)
        best = min(best, (time.process_time() - t0) / n)
    return best * 1e6


def main() -> None:
    sensor_cfg = cfg.Sensor(fov_deg=90, detection_range_m=100, bearing_noise_deg=0.5)
    print(f"{'scene':38s} {'':5s} {'clearance':>9s} {'collided':>8s} {'both':>6s} {'measure':>8s}  (CPU us per call)")
    for name, (obstacles, east_m) in scenes().items():
        _bench_scene(name, obstacles, east_m, sensor_cfg)


def _bench_scene(name: str, obstacles: list[dict], east_m: float, sensor_cfg: cfg.Sensor) -> None:
    """One scene's row: cold (tree built in the timing) and warm."""
    states = path(east_m)
    pts = [(s.north_m, s.east_m) for s in states]
    steps = list(pairwise(pts))
    warm_world = _world(obstacles)
    warm_sensor = GeometricSensor(sensor_cfg, warm_world)

    def clearance(world: World) -> None:
        for p in pts[1:]:
            world.clearance_m(*p)

    def collided(world: World) -> None:
        for p0, p1 in steps:
            world.collided(p0, p1)

    def measure(sensor: GeometricSensor) -> None:
        for s in states:
            sensor.measure(0.0, s)

    for label, new_world, new_sensor in (
        ("cold", lambda: _world(obstacles), lambda: GeometricSensor(sensor_cfg, _world(obstacles))),
        ("warm", lambda: warm_world, lambda: warm_sensor),
    ):
        c = best_us(new_world, clearance, len(steps))
        k = best_us(new_world, collided, len(steps))
        m = best_us(new_sensor, measure, len(states))
        print(f"{name if label == 'cold' else '':38s} {label:5s} {c:9.2f} {k:8.2f} {c + k:6.2f} {m:8.1f}")

if __name__ == "__main__":
    main()
