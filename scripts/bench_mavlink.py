#!/usr/bin/env python3
"""MAVLink benchmark: the companion's reaction latency and the lockstep flight speed.

    python scripts/bench_mavlink.py [--realtime-s 60] [--out DIR]

1. Latency. The fig-5 mission flown over MAVLink in real time (``sitl fly --no-lockstep
   --speedup 1``) with the 30 fps camera, for ``--realtime-s`` seconds of flight. The
   companion times each frame from the moment its last byte was read off the socket to
   the moment the SET_ATTITUDE_TARGET computed from it was written to the MAVLink
   socket (vision, brain and send included). Target: p99 <= 10 ms.
2. Speed. The whole fig-5 mission flown in lockstep (``sitl fly``): simulated seconds
   per wall-clock second, process start-up included. Target: >= 10x.

Both runs are two real OS processes on loopback, as in CI; the figures depend on the
machine and on what else runs on it. Prints one line per figure.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--realtime-s", type=float, default=30.0, help="seconds of real-time flight for the latency")
    p.add_argument("--out", help="keep the flights' outputs here (default: a temporary directory)")
    args = p.parse_args()
    if not args.realtime_s > 0:
        print("error: --realtime-s must be positive", file=sys.stderr)
        return 2
    from sitl.fly import fly

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp)
        data = yaml.safe_load(FIG5.read_text())
        data.setdefault("sim", {})["duration_s"] = args.realtime_s
        realtime_cfg = out / "fig5_realtime.yaml"
        out.mkdir(parents=True, exist_ok=True)
        realtime_cfg.write_text(yaml.safe_dump(data))
        rt = fly(realtime_cfg, out / "realtime", lockstep=False, speedup=1.0, timeout_s=args.realtime_s + 120.0)
        lat = json.loads((out / "realtime" / "companion" / "latency.json").read_text())
        fps = lat["frames"] / rt["summary"]["sim_time_s"] if rt["summary"]["sim_time_s"] else float("nan")
        print(f"mavlink latency, frame arrival -> SET_ATTITUDE_TARGET sent (real time, {fps:.0f} fps, "
              f"{lat['latency_samples']} frames): p50 {lat['latency_p50_ms']:.2f} ms, "
              f"p99 {lat['latency_p99_ms']:.2f} ms, max {lat['latency_max_ms']:.2f} ms (target p99 <= 10 ms)")
        ls = fly(FIG5, out / "lockstep", timeout_s=600.0)
        s = ls["summary"]
        print(f"mavlink lockstep fig-5 flight: {s['sim_time_s']:.1f} s simulated in {s['wall_time_s']:.1f} s wall "
              f"= {s['speed_x_real_time']:.1f}x real time (target >= 10x); mission_complete={s['mission_complete']} "
              f"collided={s['collided']}")
        for problem in rt["problems"] + ls["problems"]:
            print(f"warning: {problem}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
