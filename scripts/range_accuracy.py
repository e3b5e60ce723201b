#!/usr/bin/env python3
"""Range from pixels: foot-range accuracy over randomised frames, flat and textured scenes.

Prints, per scene, the relative error of the foot range (median, p95) between 20 and
150 m at 50 m height (sitl.range_eval), the fraction of frames whose foot is in view,
and how often the reported 1-sigma covers the error.
"""

from __future__ import annotations

import argparse

from companion import config as cfg
from sitl.range_eval import evaluate_ranges


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000, help="frames per scene (default 1000)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scenes", default="flat,textured", help="comma-separated camera.scene values")
    args = ap.parse_args()
    print("| scene | measured by | frames | foot in view | ranged (of in view) | no measurement "
          "| rel. error median | p95 | within 2 sigma |")
    print("|---|---|---|---|---|---|---|---|---|")
    for scene in args.scenes.split(","):
        for detector_only in (False, True):
            config = cfg.MissionConfig(scenario="range_accuracy", mission={"waypoints_ne_m": [[0.0, 0.0]]},
                                       camera={"scene": scene})
            s = evaluate_ranges(config, args.frames, seed=args.seed, detector_only=detector_only).summary()
            by = "detector at the true attitude" if detector_only else "pipeline"
            print(f"| {scene} | {by} | {s['frames']} | {s['foot_in_view']} | "
                  f"{100 * s['ranged_fraction_in_view']:.1f} % | {s['no_measurement']} | "
                  f"{100 * s['relative_error_median']:.2f} % | {100 * s['relative_error_p95']:.2f} % | "
                  f"{100 * s['within_2_sigma']:.0f} % |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
