#!/usr/bin/env python3
"""Range from pixels: foot-range accuracy over randomised frames, flat and textured scenes.

Prints, per scene, the relative error of the foot range (median, p95) between 20 and
150 m at 50 m height (sitl.range_eval), the fraction of frames whose foot is in view,
and how often the reported 1-sigma covers the error. With ``--motion N``, then the same
for the ranges without the foot (motion parallax of a wall's end, time to contact and
parallax of a cylinder) over N randomised short flights per scene
(sitl.range_eval.evaluate_motion_ranges). With ``--gate N``, the detection-range policy
over N randomised short flights per scene with every cue (foot, parallax, time to
contact): how often an obstacle beyond 1.1 r_det is reported, and the recall of those
within it (sitl.range_eval.evaluate_range_gate).
"""

from __future__ import annotations

import argparse

from companion import config as cfg
from sitl.range_eval import evaluate_motion_ranges, evaluate_range_gate, evaluate_ranges


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000, help="frames per scene (default 1000)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scenes", default="flat,textured", help="comma-separated camera.scene values")
    ap.add_argument("--motion", type=int, default=0, metavar="N",
                    help="also N short flights per scene ranged without the foot (default 0: none)")
    ap.add_argument("--gate", type=int, default=0, metavar="N",
                    help="also N short flights per scene through the detection-range policy (default 0: none)")
    args = ap.parse_args()
    if args.frames > 0:
        _foot_table(args)
    if args.motion > 0:
        _motion_table(args)
    if args.gate > 0:
        _gate_table(args)
    return 0


def _config(scene: str) -> cfg.MissionConfig:
    return cfg.MissionConfig(scenario="range_accuracy", mission={"waypoints_ne_m": [[0.0, 0.0]]},
                             camera={"scene": scene})


def _foot_table(args: argparse.Namespace) -> None:
    print("| scene | measured by | frames | foot in view | ranged (of in view) | no measurement "
          "| rel. error median | p95 | within 2 sigma |")
    print("|---|---|---|---|---|---|---|---|---|")
    for scene in args.scenes.split(","):
        for detector_only in (False, True):
            s = evaluate_ranges(_config(scene), args.frames, seed=args.seed, detector_only=detector_only).summary()
            by = "detector at the true attitude" if detector_only else "pipeline"
            print(f"| {scene} | {by} | {s['frames']} | {s['foot_in_view']} | "
                  f"{100 * s['ranged_fraction_in_view']:.1f} % | {s['no_measurement']} | "
                  f"{100 * s['relative_error_median']:.2f} % | {100 * s['relative_error_p95']:.2f} % | "
                  f"{100 * s['within_2_sigma']:.0f} % |")


def _motion_table(args: argparse.Namespace) -> None:
    print()
    print("| scene | cue (no foot) | flights | frames in view (last 0.5 s) | ranged (of in view) "
          "| rel. error median | p95 | within 2 sigma |")
    print("|---|---|---|---|---|---|---|---|")
    names = {"cylinder": "cylinder: time to contact + parallax", "wall_end": "wall end: parallax"}
    for scene in args.scenes.split(","):
        res = evaluate_motion_ranges(_config(scene), args.motion, seed=args.seed)
        for cue, name in names.items():
            s = res.summary(cue)
            print(f"| {scene} | {name} | {s['encounters']} | {s['frames_in_view']} | "
                  f"{100 * s['ranged_fraction_in_view']:.1f} % | {100 * s['relative_error_median']:.2f} % | "
                  f"{100 * s['relative_error_p95']:.2f} % | {100 * s['within_2_sigma']:.0f} % |")


def _gate_table(args: argparse.Namespace) -> None:
    print()
    print("| scene | flights | frames beyond 1.1 r_det (last 0.5 s) | of them reported | flights beyond throughout, "
          "reported in any frame | frames within r_det in view | recall |")
    print("|---|---|---|---|---|---|---|")
    for scene in args.scenes.split(","):
        s = evaluate_range_gate(_config(scene), args.gate, seed=args.seed).summary()
        print(f"| {scene} | {s['encounters']} | {s['far_frames']} | {100 * s['far_reported_fraction']:.1f} % | "
              f"{s['far_encounters_reported']} of {s['far_encounters']} | {s['near_frames']} | "
              f"{100 * s['near_recall']:.1f} % |")


if __name__ == "__main__":
    raise SystemExit(main())
