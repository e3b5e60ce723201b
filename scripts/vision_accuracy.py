#!/usr/bin/env python3
"""Accuracy of the vision sensor on randomised rendered frames, against the geometric truth.

    scripts/vision_accuracy [--scene flat|textured|both] [--frames 2000] [--empty 300]
                            [--range-frames 1000] [--seed 1]
                            [--error-frames 300] [--error-empty 150] [--misses FILE]

Scenes and scoring: sitl.vision_eval. ``flat``: 1 to 4 obstacles within the detection
range, roll within +-45 deg, pitch within +-10 deg, image effects from none to noise 3
+ blur + exposure changes; obstacle-free scenes of sky, ground, horizon and noise.
``textured``: the same kinds of obstacles from 10 to 300 m (every one drawn; the
pipeline ranges them and reports only those within the detection range), a random look
per scene (sun, clouds, haze, a treeline or hills on the horizon in half), anywhere over
the ground on any heading. Every figure is single-frame (a fresh tracker per frame).
The foot-range rows come from sitl.range_eval (one obstacle 20-150 m away at 50 m
height, only frames with the foot in view).

Printed as one table, a column per scene, each figure against the issue's target
("See what a real camera sees"). Then, for the flat scene, the tolerance of attitude
error: the same kind of scenes (fewer), each rendered at the true attitude and measured
with roll or pitch off by 0, 0.5, 1, 2 and 5 deg (random sign per frame): phantom
obstacles per frame on obstacle-free and on obstacle frames, edge-bearing error,
recall, and the frames the pipeline gave no measurement for, by its status.

``--misses FILE`` writes every recall miss (sitl.vision_eval.AccuracyResult.misses: the
truth obstacle and what re-renders its frame) as JSON, keyed by scene.

Exit status 0 when every target is met in every scene run (and issue 7's "no phantom
obstacle at 1 deg of attitude error" on flat).
"""

from __future__ import annotations

import argparse
import json
import time

import cv2

from companion import config as cfg
from sitl.range_eval import evaluate_ranges
from sitl.vision_eval import evaluate

TARGETS = (
    ("cylinder_edge_median_deg", "cylinder edge-bearing error, median", "deg", "<=", 0.2),
    ("cylinder_edge_p95_deg", "cylinder edge-bearing error, p95", "deg", "<=", 0.75),
    ("wall_edge_p95_deg", "wall edge / virtual-point bearing error, p95", "deg", "<=", 1.0),
    ("recall", "recall, obstacles wider than 4 px within r_det", "", ">=", 0.99),
    ("empty_false_frame_rate", "obstacle-free frames with a false obstacle", "", "<=", 0.01),
    ("beyond_or_terrain_frame_rate", "frames reporting beyond 1.1 r_det or on terrain", "", "<=", 0.005),
    ("range_median", "foot range, relative error median (20-150 m)", "", "<=", 0.05),
    ("range_p95", "foot range, relative error p95 (20-150 m)", "", "<=", 0.15),
)
INFO = (
    ("cylinder_edges", "cylinder edges scored", ""),
    ("cylinder_edge_max_deg", "cylinder edge-bearing error, max", "deg"),
    ("wall_edges", "wall edges scored", ""),
    ("wall_edge_median_deg", "wall edge / virtual-point bearing error, median", "deg"),
    ("walls_with_heading", "walls with an orientation (of matched)", ""),
    ("wall_heading_median_deg", "wall relative orientation error, median", "deg"),
    ("wall_heading_p95_deg", "wall relative orientation error, p95", "deg"),
    ("kind_accuracy", "kind right (cylinder by default when undecided)", ""),
    ("kind_undecided_fraction", "kind undecided in the single frame", ""),
    ("kind_wrong_when_decided", "kind wrong when the outline decided", ""),
    ("recall_total", "obstacles counted for recall", ""),
    ("false_obstacle_frame_rate", "obstacle frames with a false obstacle", ""),
    ("far_frames", "frames with an obstacle beyond 1.1 r_det", ""),
    ("beyond_frames", "  of which reported it", ""),
    ("terrain_frames", "frames with a treeline or hills", ""),
    ("terrain_false_frames", "  of which with a false obstacle", ""),
    ("no_measurement_frames", "frames without a measurement", ""),
    ("range_in_view", "foot-range frames with the foot in view", ""),
    ("range_ranged", "  of which ranged", ""),
    ("range_within_2_sigma", "foot range within 2 sigma", ""),
)


def _shown(value, unit: str, walls_matched: int | None = None) -> str:
    if value is None:
        return "-"
    if isinstance(value, int):
        return f"{value}" + (f" / {walls_matched}" if walls_matched is not None else "")
    if value != value:  # NaN: nothing scored
        return "-"
    return f"{value:.4f} {unit}" if unit else f"{100 * value:.2f} %"


def scene_figures(config: cfg.MissionConfig, scene: str, frames: int, empty: int, range_frames: int,
                  seed: int) -> dict:
    """Every figure of the table for one scene (and its recall misses, ``misses``)."""
    res = evaluate(config, frames, empty, seed=seed, scene=scene)
    s = res.summary() | {"misses": res.misses}
    if range_frames:
        r_cfg = config.model_copy(update={"camera": config.camera.model_copy(update={"scene": scene})})
        r = evaluate_ranges(r_cfg, range_frames, seed=seed).summary()
        s.update(range_median=r["relative_error_median"], range_p95=r["relative_error_p95"],
                 range_in_view=r["foot_in_view"], range_ranged=r["ranged"], range_within_2_sigma=r["within_2_sigma"])
    return s


def print_table(results: dict[str, dict]) -> bool:
    """The side-by-side table; True when every target is met in every scene."""
    scenes = list(results)
    print(f"  {'':50s}" + "".join(f"{sc:>22s}" for sc in scenes) + "   target")
    ok = True
    for key, label, unit, op, target in TARGETS:
        cells = []
        for sc in scenes:
            value = results[sc].get(key)
            if value is None or value != value:
                cells.append(f"{'-':>22s}")
                continue
            met = value <= target if op == "<=" else value >= target
            ok &= met
            cells.append(f"{_shown(value, unit) + (' ok' if met else ' MISSED'):>22s}")
        goal = f"{target:g} {unit}".strip() if unit else f"{100 * target:g} %"
        print(f"  {label:50s}" + "".join(cells) + f"   {op} {goal}")
    for key, label, unit in INFO:
        cells = []
        for sc in scenes:
            value = results[sc].get(key)
            of = results[sc]["walls_matched"] if key == "walls_with_heading" else None
            cells.append(f"{_shown(value, unit, of):>22s}")
        print(f"  {label:50s}" + "".join(cells))
    cells = [", ".join(f"{k} {v}" for k, v in sorted(results[sc]["statuses"].items()) if k != "OK") or "-"
             for sc in scenes]
    print(f"  {'frames refused, by pipeline status':50s}" + "".join(f"{c:>22s}" for c in cells))
    return ok


ERRORS_DEG = (0.5, 1.0, 2.0, 5.0)
"""Injected errors, deg; 5 deg lies beyond vision.attitude_mismatch_max_deg (2.5): refused."""
PHANTOM_TARGET_AT_DEG = 1.0


def attitude_error_table(config: cfg.MissionConfig, frames: int, empty: int, seed: int) -> bool:
    """Print the attitude-error table; True when no phantom appears at PHANTOM_TARGET_AT_DEG."""
    print(f"attitude error: {frames} obstacle frames + {empty} obstacle-free per row, rendered at the true "
          f"attitude, measured at true + error (random sign)")
    print(f"  {'error':>13s} {'phantoms/frame':>15s} {'phantoms/frame':>15s} {'edge median':>12s} "
          f"{'edge p95':>9s} {'recall':>8s}  no measurement (status)")
    print(f"  {'':>13s} {'(obstacle-free)':>15s} {'(obstacles)':>15s} {'deg':>12s} {'deg':>9s}")
    rows = [("none", 0.0, 0.0)] + [(axis, e if axis == "roll" else 0.0, e if axis == "pitch" else 0.0)
                                   for axis in ("roll", "pitch") for e in ERRORS_DEG]
    ok = True
    for axis, roll_e, pitch_e in rows:
        s = evaluate(config, frames, empty, seed=seed, roll_error_deg=roll_e, pitch_error_deg=pitch_e).summary()
        err = max(roll_e, pitch_e)
        label = "0" if axis == "none" else f"{axis} {err:g} deg"
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(s["statuses"].items()) if k != "OK")
        recall = f"{100 * s['recall']:7.2f}%" if s["recall_total"] else "-"
        print(f"  {label:>13s} {s['empty_phantoms_per_frame']:15.3f} {s['obstacle_phantoms_per_frame']:15.3f} "
              f"{s['cylinder_edge_median_deg']:12.4f} {s['cylinder_edge_p95_deg']:9.4f} "
              f"{recall:>8s}  {s['no_measurement_frames']}" + (f" ({statuses})" if statuses else ""))
        if err <= PHANTOM_TARGET_AT_DEG:
            ok &= s["phantoms_per_frame"] == 0.0
    print(f"  target: no phantom obstacle up to {PHANTOM_TARGET_AT_DEG:g} deg of roll or pitch error "
          f"{'ok' if ok else 'MISSED'}")
    return ok


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=("flat", "textured", "both"), default="both",
                    help="camera.scene to measure on (default both, side by side)")
    ap.add_argument("--frames", type=int, default=2000, help="obstacle scenes per scene (default 2000)")
    ap.add_argument("--empty", type=int, default=300, help="obstacle-free scenes per scene (default 300)")
    ap.add_argument("--range-frames", type=int, default=1000, help="foot-range scenes per scene (default 1000; "
                    "0 skips them)")
    ap.add_argument("--seed", type=int, default=1, help="scene generator seed (default 1)")
    ap.add_argument("--error-frames", type=int, default=300, help="obstacle scenes per attitude-error row "
                    "(default 300; 0 skips the table)")
    ap.add_argument("--error-empty", type=int, default=150, help="obstacle-free scenes per attitude-error row "
                    "(default 150)")
    ap.add_argument("--misses", metavar="FILE", help="write every recall miss, with its frame, as JSON")
    args = ap.parse_args()
    if args.frames < 1 or min(args.empty, args.range_frames, args.error_frames, args.error_empty) < 0:
        ap.error("--frames must be >= 1 and --empty, --range-frames, --error-frames, --error-empty >= 0")
    cv2.setNumThreads(1)
    config = cfg.MissionConfig(scenario="vision_accuracy", mission={"waypoints_ne_m": [[0.0, 0.0]]})
    scenes = ("flat", "textured") if args.scene == "both" else (args.scene,)
    t0 = time.perf_counter()
    results = {sc: scene_figures(config, sc, args.frames, args.empty, args.range_frames, args.seed) for sc in scenes}
    took = time.perf_counter() - t0
    w, h = config.camera.width_px, config.camera.height_px
    print(f"vision accuracy: {args.frames} obstacle frames + {args.empty} obstacle-free per scene, "
          f"{args.range_frames} foot-range frames, {w}x{h}, {config.sensor.fov_deg:g} deg FOV, detection range "
          f"{config.sensor.detection_range_m:g} m, seed {args.seed} ({took:.1f} s)")
    ok = print_table(results)
    if args.misses:
        with open(args.misses, "w") as f:
            json.dump({sc: r["misses"] for sc, r in results.items()}, f)
        print(f"recall misses written to {args.misses}: " + ", ".join(f"{sc} {len(r['misses'])}"
                                                                         for sc, r in results.items()))
    if "flat" in scenes and (args.error_frames or args.error_empty):
        ok &= attitude_error_table(config, args.error_frames, args.error_empty, args.seed)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
