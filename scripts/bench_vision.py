#!/usr/bin/env python3
"""Time the camera path on one core: the SITL renderer and the companion's vision pipeline.

    .venv/bin/python scripts/bench_vision.py [--frames N]

Frames: N randomised 640x480 scenes (sitl.vision_eval: 1 to 4 obstacles within the
detection range, roll within +-45 deg, pitch within +-10 deg, image effects from
noise-free to noise 3 + blur + exposure changes), rendered once. Figures, each the
best of several passes over all frames (the machine is shared), per frame:

* render: ``Renderer.render`` of each scene's pose, with the default camera (no image
  effects, as the paper configs fly) and with the scene's effects (noise, blur), in the
  ``flat`` scene; then the ``textured`` scene (camera.scene: haze, textured ground, sky
  and clouds, textured surfaces, every obstacle to any range), without and with a
  treeline on the horizon, and its ratio to flat;
* pipeline: ``VisionPipeline.process`` (grey conversion, Canny, edges -> bearings,
  tracking) with a fresh tracker per frame;
* bare Canny: ``cv2.Canny`` with the pipeline's thresholds on the grey frames, and the
  pipeline / Canny ratio;
* in-process vision simulation: ``sitl.sim.run`` of the paper's fig 4 and fig 6 configs
  (the first SIM_S seconds) with ``sensor.kind: vision`` at 30 fps, in the ``flat`` scene
  (as the test suite flies them) and in the ``textured`` one: simulated seconds per
  second, of wall-clock and of CPU time.

Targets (issue "See the obstacles"): pipeline >= 300 fps and at most 3x the bare
Canny; render >= 300 fps (flat); issue 8: textured render >= 200 fps, pipeline on
textured frames >= 300 fps, in-process textured vision simulation >= 15x real time at
30 fps. One core: OpenCV and BLAS single-threaded, the process pinned to one CPU.
Figures are wall-clock (the best pass) with the CPU time beside them: on a shared
machine the CPU time is the one to read.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from companion import config as cfg  # noqa: E402
from companion.config import load_config  # noqa: E402
from companion.vision import CameraModel, VisionPipeline  # noqa: E402
from sitl import sim  # noqa: E402
from sitl.camera import CameraPose, Renderer, VisionSensor  # noqa: E402
from sitl.vision_eval import EFFECTS, random_scene  # noqa: E402
from sitl.world import World  # noqa: E402

PASSES = 5
SIM_S = 20.0
"""Simulated seconds of each in-process textured vision run."""
SIM_CONFIGS = ("paper_fig4_cylinder.yaml", "paper_fig6_straight_wall.yaml")
ROOT = Path(__file__).resolve().parent.parent


def _one_core() -> str:
    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"CPU {cpu}"
    return "unpinned"


def _best_per_frame_s(work, n: int) -> tuple[float, float]:
    """Best wall-clock and best CPU (this thread's) time per frame over PASSES passes."""
    best, best_cpu = math.inf, math.inf
    for _ in range(PASSES):
        t0, c0 = time.perf_counter(), time.thread_time()
        work()
        best = min(best, (time.perf_counter() - t0) / n)
        best_cpu = min(best_cpu, (time.thread_time() - c0) / n)
    return best, best_cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200, help="randomised frames (default 200)")
    args = ap.parse_args()
    if args.frames < 1:
        ap.error("--frames must be at least 1")
    where = _one_core()
    config = cfg.MissionConfig(scenario="bench_vision", mission={"waypoints_ne_m": [[0.0, 0.0]]})
    rng = np.random.default_rng(2024)
    alt = config.vehicle.altitude_m
    scenes, clean, textured, treeline = [], [], [], []
    cam_textured = config.camera.model_copy(update={"scene": "textured"})
    cam_treeline = cam_textured.model_copy(update={"horizon": "treeline"})
    for k in range(args.frames):
        world_cfg, heading = random_scene(rng, config)
        world = World.from_config(world_cfg, alt)
        sensor_cfg = config.sensor.model_copy(update={"seed": k})
        camera_cfg = config.camera.model_copy(update=EFFECTS[k % len(EFFECTS)])
        roll = math.radians(float(rng.uniform(-45.0, 45.0)))
        pitch = math.radians(float(rng.uniform(-10.0, 10.0)))
        pose = CameraPose(0.0, 0.0, alt, heading, roll, pitch)
        scenes.append((Renderer(camera_cfg, sensor_cfg, world), pose))
        clean.append((Renderer(config.camera, sensor_cfg, world), pose))
        textured.append((Renderer(cam_textured, sensor_cfg, world), pose))
        treeline.append((Renderer(cam_treeline, sensor_cfg, world), pose))
    frames = [(r.render(p), p.roll_rad, p.pitch_rad) for r, p in scenes]
    grays = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f, _, _ in frames]
    frames_tex = [(r.render(p), p.roll_rad, p.pitch_rad) for r, p in textured]
    grays_tex = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f, _, _ in frames_tex]
    pipeline = VisionPipeline(CameraModel.from_config(config.camera, config.sensor))
    lo, hi = pipeline.detector.params.canny_low, pipeline.detector.params.canny_high

    def renders(pairs):
        def work():
            for r, p in pairs:
                r.render(p)
        return work

    def pipeline_on(frame_list):
        def work():
            for f, roll, pitch in frame_list:
                pipeline.tracker.reset()
                pipeline.process(f, 0.0, roll, pitch)
        return work

    def canny_on(gray_list):
        def work():
            for g in gray_list:
                cv2.Canny(g, lo, hi)
        return work

    n = len(frames)
    t_render, c_render = _best_per_frame_s(renders(clean), n)
    t_effects, c_effects = _best_per_frame_s(renders(scenes), n)
    t_tex, c_tex = _best_per_frame_s(renders(textured), n)
    t_tree, c_tree = _best_per_frame_s(renders(treeline), n)
    t_pipe, c_pipe = _best_per_frame_s(pipeline_on(frames), n)
    t_canny, c_canny = _best_per_frame_s(canny_on(grays), n)
    t_pipe_tex, c_pipe_tex = _best_per_frame_s(pipeline_on(frames_tex), n)
    t_canny_tex, c_canny_tex = _best_per_frame_s(canny_on(grays_tex), n)
    w, h = config.camera.width_px, config.camera.height_px
    print(f"vision bench: {n} randomised {w}x{h} frames (1-4 obstacles, roll +-45 deg, pitch +-10 deg), "
          f"one core ({where}), best of {PASSES} passes")
    def line(name, t, c, note=""):
        print(f"  {name:18s}{t * 1e6:8.1f} us/frame  {1.0 / t:7.0f} fps  "
              f"(cpu {c * 1e6:7.1f} us, {1.0 / c:5.0f} fps)  {note}")

    line("render flat", t_render, c_render, "(target >= 300 fps)")
    line("render + effects", t_effects, c_effects,
         f"(noise/blur/exposure of {len(EFFECTS) - 1} in {len(EFFECTS)} frames)")
    line("render textured", t_tex, c_tex, f"(target >= 200 fps; {t_tex / t_render:.1f} x the flat render)")
    line("  + treeline", t_tree, c_tree)
    line("vision pipeline", t_pipe, c_pipe, "(target >= 300 fps)")
    line("bare cv2.Canny", t_canny, c_canny)
    print(f"  pipeline / Canny  {t_pipe / t_canny:8.2f} x                        (target <= 3 x)")
    line("pipeline textured", t_pipe_tex, c_pipe_tex, "(issue 8 target >= 300 fps)")
    line("Canny textured", t_canny_tex, c_canny_tex, f"(pipeline / Canny {t_pipe_tex / t_canny_tex:.2f} x)")
    print(f"  render + pipeline {(t_render + t_pipe) * 1e6:8.1f} us/frame: at 30 fps, "
          f"{1.0 / (30.0 * (t_render + t_pipe)):5.1f} x real time for the camera path alone")
    simulation("flat")
    worst_wall, worst_cpu = simulation("textured")
    ok = (1.0 / t_render >= 300.0 and 1.0 / t_effects >= 300.0 and 1.0 / t_pipe >= 300.0 and t_pipe / t_canny <= 3.0
          and 1.0 / t_tex >= 200.0 and 1.0 / t_pipe_tex >= 300.0 and worst_cpu >= 15.0)
    return 0 if ok else 1


def simulation(scene: str) -> tuple[float, float]:
    """The in-process vision simulation on the ``scene`` (module docstring); returns the
    slowest run's real-time factors (wall-clock, CPU). Each run's CPU time per camera
    frame is split into the render, the pipeline and the rest (dynamics, brain, logging),
    and the multiple of real time at 30 fps that this budget allows is printed beside it."""
    print(f"  in-process {scene} vision simulation, 30 fps camera, first {SIM_S:g} s of each:")
    worst_wall, worst_cpu = math.inf, math.inf
    for name in SIM_CONFIGS:
        config = load_config(ROOT / "configs" / name, {
            "sensor.kind": "vision", "camera.frame_rate_hz": 30, "camera.scene": scene,
            "sim.duration_s": SIM_S})
        sensor = VisionSensor(config, World.from_config(config.world, config.vehicle.altitude_m))
        spent = {"render": 0.0, "pipeline": 0.0, "frames": 0}
        sensor.renderer.render = _timed(sensor.renderer.render, spent, "render")  # type: ignore[method-assign]
        sensor.pipeline.process = _timed(sensor.pipeline.process, spent, "pipeline")  # type: ignore[method-assign]
        c0 = time.process_time()
        result = sim.run(config, sensor)
        cpu = time.process_time() - c0
        wall_x, cpu_x = result.sim_time_s / result.wall_time_s, result.sim_time_s / cpu
        worst_wall, worst_cpu = min(worst_wall, wall_x), min(worst_cpu, cpu_x)
        n = max(1, int(spent["frames"]))
        render_ms, pipe_ms = 1e3 * spent["render"] / n, 1e3 * spent["pipeline"] / n
        rest_ms = 1e3 * cpu / n - render_ms - pipe_ms
        print(f"    {name:32s}{result.sim_time_s:6.1f} s simulated: {wall_x:5.1f} x real time "
              f"(cpu {cpu_x:5.1f} x); per frame: render {render_ms:.2f} + pipeline {pipe_ms:.2f} + rest "
              f"{rest_ms:.2f} ms = {render_ms + pipe_ms + rest_ms:.2f} ms, "
              f"{1e3 / (30.0 * (render_ms + pipe_ms + rest_ms)):.1f} x at 30 fps")
    target = (f"  (target >= 15 x: {1e3 / (30.0 * 15.0):.2f} ms a frame for render, pipeline and the rest)"
              if scene == "textured" else "")
    print(f"    slowest{'':25s}{worst_wall:5.1f} x real time (cpu {worst_cpu:5.1f} x){target}")
    return worst_wall, worst_cpu


def _timed(fn, spent: dict, key: str):
    """``fn`` with its CPU time added to ``spent[key]`` (and, for the render, a frame counted)."""
    def call(*args, **kwargs):
        c0 = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[key] += time.process_time() - c0
            if key == "render":
                spent["frames"] += 1
    return call


if __name__ == "__main__":
    raise SystemExit(main())
