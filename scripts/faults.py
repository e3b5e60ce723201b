"""The fault table of issue 7: missions flown over MAVLink through sitl.faults.

    scripts/faults [--missions fig5,demo] [--loss 0,10,30] [--latency 0,50,200,500]
                   [--no-ground-station] [--speedup N] [--jobs 2] [--out out/faults]

Every cell is one ``sitl fly`` run, free-running at ``--speedup`` x real time (as on a
wall-clock radio link; ``sitl fly`` also flies link faults in lockstep), with the loss and the one-way latency
(vehicle time) on both directions of the link, seed 1; plus, per mission, one run
with a simulated ground station (MAVProxy-like, REQUEST_DATA_STREAM all at 4 Hz) on
the companion's MAVLink port and no link fault. A cell reads "waypoints reached/total,
closest clearance, COLLIDED or ok, the companion's final state"; a cell whose SITL
could not hold the pace (it re-anchored its clock) or dropped more than 5 % of its
frames because the companion did not read them in time is marked "(starved)": its
outcome says more about the machine's load than about the faults. The measured
vehicle-time age of the telemetry at delivery (median) is printed under each table.
Runs go ``--jobs`` at a time; each run's outputs stay in OUT/<mission>/<cell>/.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("MAVLINK20", "1")

from sitl.faults import Faults, LinkFaults  # noqa: E402
from sitl.fly import fly  # noqa: E402

MISSIONS = {"fig5": ROOT / "configs" / "paper_fig5_waypoints.yaml", "demo": ROOT / "configs" / "demo_mission.yaml"}
DEFAULT_SPEEDUP = 4.0
"""What a quiet 2-core machine holds with two flights at a time: one fig 5 flight at 4x
used 0.67 core (22 s user + 8 s system in 45 s) and kept 3.9x with 3 of 4982 frames
dropped. A loaded machine starves at less (see "(starved)")."""
GROUND_STATION = "ground station"


def _numbers(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    return values


def _missions(text: str) -> list[str]:
    names = [v.strip() for v in text.split(",") if v.strip()]
    unknown = [n for n in names if n not in MISSIONS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"missions are {', '.join(MISSIONS)}; got {text!r}")
    return names


def cell_faults(loss_pct: float | None, latency_ms: float | None) -> Faults:
    """The faults of one cell; no loss and latency given: the ground-station cell."""
    if loss_pct is None or latency_ms is None:
        return Faults(ground_station=True)
    link = LinkFaults(loss=loss_pct / 100.0, latency_ms=latency_ms)
    return Faults(telemetry=link, commands=link)


STARVED_FRAME_DROP = 0.05
"""A cell whose SITL dropped more than this fraction of its frames (the companion did
not read them in time) was starved of CPU, like one whose SITL fell behind its pace."""


def starved(s: dict) -> bool:
    sent, dropped = s.get("frames_sent") or 0, s.get("frames_dropped") or 0
    return (any("running slower" in text for _, text in s.get("_events", []))
            or dropped > STARVED_FRAME_DROP * max(1, sent + dropped))


def cell_text(s: dict) -> str:
    slow = starved(s)
    return (f"{s['waypoints_reached']}/{s['waypoints_total']}, {s['min_clearance_m']:.1f} m, "
            f"{'**COLLIDED**' if s['collided'] else 'ok'}, {s.get('companion_final_state')}"
            + (" (starved)" if slow else ""))


CANCEL = threading.Event()
"""Set on SIGINT/SIGTERM: the flights under way stop their processes and end."""


def run_cell(mission: str, loss_pct, latency_ms, speedup: float, out: Path, timeout_s: float) -> dict:
    name = "ground_station" if loss_pct is None else f"loss{loss_pct:g}_lat{latency_ms:g}"
    cell_out = out / mission / name
    faults = cell_faults(loss_pct, latency_ms)
    if CANCEL.is_set():
        raise KeyboardInterrupt
    result = fly(MISSIONS[mission], cell_out, lockstep=False, speedup=speedup, timeout_s=timeout_s,
                 faults=faults if faults.active else None, cancel=CANCEL)
    s = dict(result["summary"])
    record = cell_out / "sitl" / "sitl.json"
    s["_events"] = json.loads(record.read_text()).get("events", []) if record.exists() else []
    s["_problems"] = result["problems"]
    return s


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="scripts/faults", description=__doc__.split("\n\n")[0])
    p.add_argument("--missions", type=_missions, default=list(MISSIONS), help="comma-separated: fig5,demo")
    p.add_argument("--loss", type=_numbers, default=[0.0, 10.0, 30.0], help="loss, %% (default 0,10,30)")
    p.add_argument("--latency", type=_numbers, default=[0.0, 50.0, 200.0, 500.0],
                   help="one-way latency, ms of vehicle time (default 0,50,200,500)")
    p.add_argument("--no-ground-station", action="store_true", help="skip the ground-station cells")
    p.add_argument("--speedup", type=float, default=DEFAULT_SPEEDUP,
                   help=f"free-running pace, x real time (default {DEFAULT_SPEEDUP:g})")
    p.add_argument("--jobs", type=int, default=2, help="flights at a time (default 2: both cores)")
    p.add_argument("--out", default="out/faults", help="output directory (default out/faults)")
    p.add_argument("--timeout", type=float, default=900.0, help="wall-clock limit per flight, s")
    args = p.parse_args(argv)
    bad = [f"--loss {v:g} is not 0..99 %" for v in args.loss if not 0 <= v <= 99]
    bad += [f"--latency {v:g} is not 0..60000 ms" for v in args.latency if not 0 <= v <= 60000]
    if not 0 < args.speedup <= 100:
        bad.append(f"--speedup {args.speedup:g} is not in (0, 100]")
    if args.jobs < 1:
        bad.append(f"--jobs {args.jobs} must be at least 1")
    if bad:
        print("error: " + "; ".join(bad), file=sys.stderr)
        return 2
    out = Path(args.out)
    cells = [(m, loss, lat) for m in args.missions for loss in args.loss for lat in args.latency]
    if not args.no_ground_station:
        cells += [(m, None, None) for m in args.missions]
    print(f"{len(cells)} flights, free-running at {args.speedup:g}x real time, {args.jobs} at a time; "
          f"loss and latency on both directions; outputs in {out}/; {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f} before", flush=True)
    wall0 = time.monotonic()

    def on_signal(signum, _frame):
        CANCEL.set()
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = {c: pool.submit(run_cell, *c, args.speedup, out, args.timeout) for c in cells}
        results = {}
        for c, f in futures.items():
            try:
                results[c] = f.result()
            except KeyboardInterrupt:
                print("interrupted: the flights under way stop their processes", file=sys.stderr)
                CANCEL.set()
                return 130
            s = results[c]
            label = GROUND_STATION if c[1] is None else f"loss {c[1]:g} %, latency {c[2]:g} ms"
            print(f"  {c[0]}, {label}: {cell_text(s)}" + (f"  [{'; '.join(s['_problems'])}]" if s["_problems"]
                                                            else ""), flush=True)
    wall = time.monotonic() - wall0
    print()
    for m in args.missions:
        print(f"### {m} ({MISSIONS[m].name}), {args.speedup:g}x, one-way latency in vehicle time\n")
        print("| loss \\ latency | " + " | ".join(f"{v:g} ms" for v in args.latency) + " |")
        print("|---" * (len(args.latency) + 1) + "|")
        for loss in args.loss:
            print(f"| {loss:g} % | " + " | ".join(cell_text(results[(m, loss, lat)]) for lat in args.latency) + " |")
        if not args.no_ground_station:
            print(f"| {GROUND_STATION} (no loss, no latency) | {cell_text(results[(m, None, None)])} |"
                  + " |" * (len(args.latency) - 1))
        ages = []
        for loss in args.loss:
            for lat in args.latency:
                cell_faults_seen = results[(m, loss, lat)].get("faults") or {}
                age = cell_faults_seen.get("measured", {}).get("link", {}).get("telemetry_age_ms", {}).get("p50")
                if age is not None:
                    ages.append(f"{loss:g} %/{lat:g} ms: {age:g} ms")
        if ages:
            print("\nmeasured telemetry age at delivery (median, vehicle time): " + ", ".join(ages))
        print()
    speeds = [s["speed_x_real_time"] for s in results.values() if s.get("speed_x_real_time")]
    pace = f"; achieved pace {min(speeds):.1f}-{max(speeds):.1f}x real time (start-up included)" if speeds else ""
    print(f"total wall time {wall:.0f} s for {len(cells)} flights ({args.jobs} at a time){pace}; "
          f"{sum(starved(s) for s in results.values())} cells starved; load average {os.getloadavg()[0]:.1f} after")
    return 0


if __name__ == "__main__":
    sys.exit(main())
