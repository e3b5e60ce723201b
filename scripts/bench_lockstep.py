#!/usr/bin/env python3
"""Lockstep MAVLink flight cost: CPU seconds per simulated second of each process.

    python scripts/bench_lockstep.py [CONFIG] [--duration-s S] [--out DIR]

Flies CONFIG (default the fig-5 mission) with ``sitl fly`` in lockstep: ``sitl serve
--lockstep`` and ``companion run`` as two real OS processes over UDP MAVLink and the
TCP frame stream on 127.0.0.1, as in the suite. Prints, for each process, the CPU time
(user + system, read from /proc/PID/stat every 50 ms while it runs: the last few ms of
its shutdown are not counted) per simulated second, the lockstep pauses (SYNC records,
sitl.json) per simulated second, frames per simulated second, and the wall time.

CPU, not wall time, is the figure: on a shared machine the wall time of a lockstep
flight is set by whatever else runs, its CPU much less so. Process start-up (imports,
the renderer's first frame) is included; it is printed apart (the CPU each process had
used when the vehicle clock started).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"
SAMPLE_S = 0.05
TICKS_S = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float | None:
    """User + system CPU of a live process (None once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICKS_S  # utime, stime (fields 14, 15 of proc(5))


class CpuWatch:
    """Samples both processes' CPU until they end; keeps the last reading of each, and
    the reading at the moment the SITL's log says the companion's camera connected
    (the vehicle clock starts then)."""

    def __init__(self, sitl_log: Path) -> None:
        self._sitl_log = sitl_log
        self.last: dict[str, float] = {}
        self.at_start: dict[str, float] = {}
        self._pids: dict[str, int] = {}
        self._thread = threading.Thread(target=self._run, daemon=True)

    def started(self, sitl, companion, _ready) -> None:
        self._pids = {"sitl serve": sitl.pid, "companion run": companion.pid}
        self._thread.start()

    def _run(self) -> None:
        while self._pids:
            for name, pid in list(self._pids.items()):
                value = cpu_s(pid)
                if value is None:
                    del self._pids[name]
                else:
                    self.last[name] = value
            if not self.at_start and "lockstep: companion connected" in self._sitl_log.read_text(errors="replace"):
                self.at_start = dict(self.last)
            time.sleep(SAMPLE_S)

    def join(self) -> None:
        self._thread.join(5.0)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config", nargs="?", default=str(FIG5), help="mission YAML (default: the fig-5 mission)")
    p.add_argument("--duration-s", type=float, help="fly at most this long (vehicle time; default the config's)")
    p.add_argument("--out", help="keep the flight's outputs here (default: a temporary directory)")
    args = p.parse_args()
    if args.duration_s is not None and not args.duration_s > 0:
        p.error("--duration-s must be positive")
    from sitl.fly import fly

    config = Path(args.config)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        if args.duration_s is not None:
            data = yaml.safe_load(config.read_text())
            data.setdefault("sim", {})["duration_s"] = args.duration_s
            config = out / "bench.yaml"
            config.write_text(yaml.safe_dump(data))
        watch = CpuWatch(out / "flight" / "sitl.log")
        load0 = os.getloadavg()[0]
        result = fly(config, out / "flight", timeout_s=1200.0, on_started=watch.started)
        watch.join()
        s = result["summary"]
        sitl = json.loads((out / "flight" / "sitl" / "sitl.json").read_text())
        sim_s = s["sim_time_s"]
        print(f"lockstep flight {s['scenario']}: {sim_s:.1f} s simulated in {s['wall_time_s']:.1f} s wall "
              f"({s['speed_x_real_time']:.1f}x real time; load average {load0:.1f} at start, {os.cpu_count()} cores); "
              f"mission_complete={s['mission_complete']} waypoints={s['waypoints_reached']}/{s['waypoints_total']} "
              f"min_clearance={s['min_clearance_m']:.2f} m")
        total = 0.0
        for name in ("sitl serve", "companion run"):
            used = watch.last.get(name, float("nan"))
            start = watch.at_start.get(name, float("nan"))
            total += used
            print(f"  {name:14s} {used / sim_s:6.3f} CPU s per simulated s ({used:6.1f} s CPU, "
                  f"{start:4.1f} s of it before the clock started)")
        print(f"  {'both':14s} {total / sim_s:6.3f} CPU s per simulated s")
        print(f"  lockstep pauses {sitl['lockstep_pauses'] / sim_s:6.1f} per simulated s; "
              f"frames {sitl['frames_sent'] / sim_s:5.1f} per simulated s")
        for problem in result["problems"]:
            print(f"warning: {problem}", file=sys.stderr)
    return 1 if result["problems"] else 0


if __name__ == "__main__":
    sys.exit(main())
