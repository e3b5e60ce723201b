"""Memory over a long flight: fig 5, then orbiting its last waypoint, for ``--duration``
simulated seconds (default 2 h) through ``sitl fly``, free-running at ``--speedup``.

Prints the resident memory (VmRSS) of ``sitl serve`` and ``companion run`` every
``--every`` simulated seconds (the vehicle time is read from the truth.csv the SITL
streams), then whether each stayed flat within ``--tolerance`` (10 %) after the first
``--warmup`` simulated seconds. Exit status 0 if both did, 1 if not, 2 if the flight failed.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

from sitl.fly import fly  # noqa: E402 - after the MAVLink 2 choice

FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"


def rss_mb(pid: int) -> float | None:
    """Resident set size of a live process (Linux /proc), MB; None once it has gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    return None


def vehicle_time_s(truth_csv: Path) -> float | None:
    """The time of the last complete row of the SITL's truth.csv, as it is being written."""
    try:
        with truth_csv.open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            lines = f.read().split(b"\n")
    except OSError:
        return None
    for line in reversed(lines[:-1]):  # the last piece may be a row still being written
        try:
            return float(line.split(b",", 1)[0])
        except ValueError:
            continue
    return None


class Sampler(threading.Thread):
    def __init__(self, truth_csv: Path, every_s: float, sitl_pid: int, companion_pid: int):
        super().__init__(name="soak-sampler", daemon=True)
        self.truth_csv, self.every_s = truth_csv, every_s
        self.pids = {"sitl serve": sitl_pid, "companion run": companion_pid}
        self.samples: list[tuple[float, dict[str, float | None]]] = []
        self.done = threading.Event()

    def run(self) -> None:
        next_s = 0.0
        print(f"{'vehicle time':>12s}  {'sitl serve RSS':>14s}  {'companion run RSS':>17s}", flush=True)
        while not self.done.wait(0.5):
            t = vehicle_time_s(self.truth_csv)
            if t is None or t < next_s:
                continue
            rss = {name: rss_mb(pid) for name, pid in self.pids.items()}
            if all(v is None for v in rss.values()):
                return
            self.samples.append((t, rss))
            shown = "  ".join(f"{'gone' if v is None else f'{v:.1f} MB':>{w}s}"
                              for v, w in zip(rss.values(), (14, 17), strict=True))
            print(f"{t / 60.0:9.1f} min  {shown}", flush=True)
            next_s = (int(t // self.every_s) + 1) * self.every_s


def verdict(samples: list[tuple[float, dict[str, float | None]]], warmup_s: float, tolerance: float) -> bool:
    ok = True
    for name in ("sitl serve", "companion run"):
        values = [v for t, rss in samples if t >= warmup_s and (v := rss[name]) is not None]
        if len(values) < 2:
            print(f"{name}: fewer than two samples after {warmup_s / 60:g} min: no verdict")
            ok = False
            continue
        lo, hi = min(values), max(values)
        flat = hi <= lo * (1.0 + tolerance)
        ok &= flat
        print(f"{name}: {lo:.1f} to {hi:.1f} MB after the first {warmup_s / 60:g} min "
              f"(+{100 * (hi / lo - 1):.1f} %): {'flat' if flat else 'NOT flat'} within {100 * tolerance:g} %")
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=7200.0, help="simulated seconds (default 7200)")
    ap.add_argument("--speedup", type=float, default=8.0,
                    help="free-running pace, x real time (default 8: at 10-20x a shared 2-core machine starved "
                         "the companion of frames and fig 5 collided)")
    ap.add_argument("--every", type=float, default=300.0, help="sample every this many simulated s (default 300)")
    ap.add_argument("--warmup", type=float, default=600.0,
                    help="judge flatness after this many simulated s (default 600)")
    ap.add_argument("--tolerance", type=float, default=0.10, help="flat within this fraction (default 0.10)")
    ap.add_argument("--out", type=Path, help="output directory (default: a temporary one)")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="soak-"))
    out.mkdir(parents=True, exist_ok=True)
    data = yaml.safe_load(FIG5.read_text())
    data["scenario"] = f"soak_{data['scenario']}"
    data.setdefault("sim", {}).update({"duration_s": args.duration, "after_mission_s": args.duration})
    config_path = out / "soak.yaml"
    config_path.write_text(yaml.safe_dump(data))
    samplers: list[Sampler] = []

    def on_started(sitl_proc, companion_proc, _ready) -> None:
        sampler = Sampler(out / "sitl" / "truth.csv", args.every, sitl_proc.pid, companion_proc.pid)
        samplers.append(sampler)
        sampler.start()

    print(f"soak: fig 5 then its orbit, {args.duration / 60:g} min simulated, free-running at {args.speedup:g}x; "
          f"records in {out}", flush=True)
    wall0 = time.monotonic()
    result = fly(config_path, out, lockstep=False, speedup=args.speedup,
                 timeout_s=max(600.0, 4.0 * args.duration / args.speedup), on_started=on_started)
    wall = time.monotonic() - wall0
    for sampler in samplers:
        sampler.done.set()
        sampler.join(timeout=5.0)
    s = result["summary"]
    print(f"flown: {s.get('sim_time_s', 0):.0f} s simulated in {wall:.0f} s wall "
          f"({s.get('sim_time_s', 0) / wall:.1f}x), mission_complete={s.get('mission_complete')}, "
          f"collided={s.get('collided')}; problems: {result['problems'] or 'none'}")
    if not samplers or s.get("sim_time_s", 0) < 0.9 * args.duration:
        return 2
    return 0 if verdict(samplers[0].samples, args.warmup, args.tolerance) else 1


if __name__ == "__main__":
    sys.exit(main())
