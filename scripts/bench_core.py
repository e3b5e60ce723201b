"""Core benchmark: in-process geometric simulation speed and the cost of one guidance call.

Targets: geometric simulation >= 300x real time at 100 Hz dynamics on one core and one
guidance call < 20 us (issue 2); vision simulation >= 20x real time at a 30 fps camera
(issue 3). Prints figures; the machine's noise is the reader's to judge,
so each figure is the best of several repeats.
"""

from __future__ import annotations

import math
import sys
import timeit
from pathlib import Path

from companion import guidance as gd
from companion.config import load_config
from companion.messages import Measurement, ObstacleKind, ObstacleObservation, VehicleState
from companion.navigation import Brain
from sitl import sim

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ["paper_fig4_cylinder.yaml", "paper_fig5_waypoints.yaml", "paper_fig6_straight_wall.yaml",
           "paper_fig7_sine_wall.yaml"]


def best_of(fn, number: int, repeat: int = 5) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def main() -> int:
    print("== in-process geometric simulation (100 Hz dynamics, one vehicle, one core) ==")
    worst = math.inf
    for name in CONFIGS:
        config = load_config(ROOT / "configs" / name)
        runs = [sim.run(config) for _ in range(3)]
        best = min(runs, key=lambda r: r.wall_time_s)
        factor = best.sim_time_s / best.wall_time_s
        worst = min(worst, factor)
        print(f"  {name:34s} {best.sim_time_s:6.0f} s simulated in {best.wall_time_s:6.3f} s  "
              f"= {factor:7.0f}x real time"
              f"  (bearings {config.measurement_rate_hz:g} Hz, control {config.guidance.control_rate_hz:g} Hz)")
    print(f"  slowest: {worst:.0f}x real time (target >= 300x)")

    print("== in-process vision simulation (renderer + OpenCV pipeline at the camera's 30 fps, one core) ==")
    import cv2

    cv2.setNumThreads(1)
    worst_vision = math.inf
    for name in CONFIGS:
        config = load_config(ROOT / "configs" / name, {"sensor.kind": "vision", "camera.frame_rate_hz": 30})
        result = sim.run(config)
        factor = result.sim_time_s / result.wall_time_s
        worst_vision = min(worst_vision, factor)
        print(f"  {name:34s} {result.sim_time_s:6.0f} s simulated in {result.wall_time_s:6.3f} s  "
              f"= {factor:7.1f}x real time")
    print(f"  slowest: {worst_vision:.1f}x real time (target >= 20x)")

    print("== one guidance call ==")
    d = math.radians
    sliding = best_of(lambda: gd.roll_sliding(d(20), d(35), 15.0, 1.0, 0.5, d(2)), 20000)
    lyap = best_of(lambda: gd.roll_lyapunov(d(20), d(35), 30.0, 15.0, 0.5), 20000)
    wall = best_of(lambda: gd.roll_sliding(d(-20), d(-30), 15.0, 1.0, 0.5, d(2), 14.0, d(10)), 20000)
    config = load_config(ROOT / "configs" / "paper_fig5_waypoints.yaml")
    brain = Brain(config)
    meas = Measurement(0.0, (ObstacleObservation(3, ObstacleKind.CYLINDER, d(-5), d(20), left_range_m=80.0,
                                                 right_range_m=80.0),))
    vs = VehicleState(0.0, 0.0, 0.0, 50.0, 0.0, 15.0, 0.0)
    step = best_of(lambda: brain.step(vs, meas), 5000)
    print(f"  sliding law, eq (17):            {sliding * 1e6:6.2f} us")
    print(f"  Lyapunov law, eq (14):           {lyap * 1e6:6.2f} us")
    print(f"  wall sliding law, eq (22):       {wall * 1e6:6.2f} us")
    print(f"  whole brain step (mode manager): {step * 1e6:6.2f} us   (target for one guidance call < 20 us)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
