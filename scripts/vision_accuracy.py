#!/usr/bin/env python3
"""Accuracy of the vision sensor on randomised rendered frames, against the geometric truth.

    scripts/vision_accuracy [--frames 1000] [--empty 300] [--seed 1]
                            [--error-frames 300] [--error-empty 150]

Scenes and scoring: sitl.vision_eval (1 to 4 obstacles within the detection range,
roll within +-45 deg, pitch within +-10 deg, image effects from none to noise 3 +
blur + exposure changes; obstacle-free scenes of sky, ground, horizon and noise). Every
figure is single-frame (a fresh tracker per frame).

Then the tolerance of attitude error: the same kind of scenes (fewer), each rendered at
the true attitude and measured with roll or pitch off by 0, 0.5, 1, 2 and 5 deg (random
sign per frame; the horizon is in view in every frame at these attitudes): phantom
obstacles per frame on obstacle-free and on obstacle frames, edge-bearing error, recall,
and the frames the pipeline gave no measurement for, by its status.

Exit status 0 when every target is met (those of the issue "See the obstacles", and
issue 7's "no phantom obstacle at 1 deg of attitude error").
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
    ("no_measurement_frames", "frames without a measurement", ""),
)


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
    ap.add_argument("--frames", type=int, default=1000, help="obstacle scenes (default 1000)")
    ap.add_argument("--empty", type=int, default=300, help="obstacle-free scenes (default 300)")
    ap.add_argument("--seed", type=int, default=1, help="scene generator seed (default 1)")
    ap.add_argument("--error-frames", type=int, default=300, help="obstacle scenes per attitude-error row "
                    "(default 300; 0 skips the table)")
    ap.add_argument("--error-empty", type=int, default=150, help="obstacle-free scenes per attitude-error row "
                    "(default 150)")
    args = ap.parse_args()
    if args.frames < 1 or args.empty < 0 or args.error_frames < 0 or args.error_empty < 0:
        ap.error("--frames must be >= 1 and --empty, --error-frames, --error-empty >= 0")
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
    refused = ", ".join(f"{k} {v}" for k, v in sorted(s["statuses"].items()) if k != "OK")
    if refused:
        print(f"  {'  of which, by pipeline status':48s} {refused:>14s}")
    if args.error_frames or args.error_empty:
        ok &= attitude_error_table(config, args.error_frames, args.error_empty, args.seed)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
