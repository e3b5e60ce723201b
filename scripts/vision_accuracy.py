#!/usr/bin/env python3
"""Accuracy of the vision sensor on randomised rendered frames, against the geometric truth.

    scripts/vision_accuracy [--frames 1000] [--empty 300] [--seed 1]

Scenes and scoring: sitl.vision_eval (1 to 4 obstacles within the detection range,
roll within +-45 deg, pitch within +-10 deg, image effects from none to noise 3 +
blur + exposure changes; obstacle-free scenes of sky, ground, horizon and noise). Every
figure is single-frame (a fresh tracker per frame). Exit status 0 when every target
of the issue "See the obstacles" is met.
"""

from __future__ import annotations

import argparse
import time

import cv2

from companion import config as cfg
from sitl.vision_eval import evaluate

TARGETS = (
    ("cylinder_edge_median_deg", "cylinder edge-bearing error, median", "deg", "<=", 0.15),
    ("cylinder_edge_p95_deg", "cylinder edge-bearing error, p95", "deg", "<=", 0.5),
    ("wall_heading_p95_deg", "wall relative orientation error, p95", "deg", "<=", 2.0),
    ("recall", "recall, obstacles wider than 4 px in range", "", ">=", 0.99),
    ("empty_false_frame_rate", "obstacle-free frames with a false obstacle", "", "<=", 0.01),
)
INFO = (
    ("cylinder_edges", "cylinder edges scored", ""),
    ("cylinder_edge_max_deg", "cylinder edge-bearing error, max", "deg"),
    ("wall_edges", "wall end edges scored", ""),
    ("wall_edge_median_deg", "wall end bearing error, median", "deg"),
    ("wall_edge_p95_deg", "wall end bearing error, p95", "deg"),
    ("walls_with_heading", "walls with an orientation (of matched)", ""),
    ("wall_heading_median_deg", "wall relative orientation error, median", "deg"),
    ("kind_accuracy", "kind right (cylinder by default when undecided)", ""),
    ("kind_undecided_fraction", "kind undecided in the single frame", ""),
    ("kind_wrong_when_decided", "kind wrong when the outline decided", ""),
    ("recall_total", "obstacles counted for recall", ""),
    ("false_obstacle_frame_rate", "obstacle frames with a false obstacle", ""),
    ("no_measurement_frames", "frames without a horizon (no measurement)", ""),
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000, help="obstacle scenes (default 1000)")
    ap.add_argument("--empty", type=int, default=300, help="obstacle-free scenes (default 300)")
    ap.add_argument("--seed", type=int, default=1, help="scene generator seed (default 1)")
    args = ap.parse_args()
    if args.frames < 1 or args.empty < 0:
        ap.error("--frames must be >= 1 and --empty >= 0")
    cv2.setNumThreads(1)
    config = cfg.MissionConfig(scenario="vision_accuracy", mission={"waypoints_ne_m": [[0.0, 0.0]]})
    t0 = time.perf_counter()
    s = evaluate(config, args.frames, args.empty, seed=args.seed).summary()
    took = time.perf_counter() - t0
    w, h = config.camera.width_px, config.camera.height_px
    print(f"vision accuracy: {args.frames} obstacle frames + {args.empty} obstacle-free, {w}x{h}, "
          f"{config.sensor.fov_deg:g} deg FOV, detection range {config.sensor.detection_range_m:g} m, "
          f"seed {args.seed} ({took:.1f} s)")
    ok = True
    for key, label, unit, op, target in TARGETS:
        value = s[key]
        met = value <= target if op == "<=" else value >= target
        ok &= met
        shown = f"{value:.4f} {unit}".strip() if unit else f"{100 * value:.2f} %"
        goal = f"{target:g} {unit}".strip() if unit else f"{100 * target:g} %"
        print(f"  {label:48s} {shown:>14s}   target {op} {goal:<8s} {'ok' if met else 'MISSED'}")
    for key, label, unit in INFO:
        value = s[key]
        if isinstance(value, int):
            shown = f"{value}" + (f" / {s['walls_matched']}" if key == "walls_with_heading" else "")
        elif unit:
            shown = f"{value:.4f} {unit}"
        else:
            shown = f"{100 * value:.2f} %"
        print(f"  {label:48s} {shown:>14s}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
