"""Sweep benchmark (issue 11): encounters per second of the single-cylinder sweep
(configs/sweeps/single_cylinder.yaml) on a Dask LocalCluster of 1 and of 2 workers.

Target: 2 workers >= 1.7x one. Each figure is the flying time only (from the workers'
being ready to the last row written), on the same encounters; the load average is
printed with it, since on a shared machine the second core may not be free.
Usage: python scripts/bench_sweep.py [ENCOUNTERS] (default 400).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from sitl.sweep import engine
from sitl.sweep.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("encounters", nargs="?", type=int, default=400, help="encounters per run (default 400)")
    n = p.parse_args().encounters
    if n < 1:
        p.error("encounters must be at least 1")
    spec, base = load_spec(ROOT / "configs" / "sweeps" / "single_cylinder.yaml")
    spec = spec.model_copy(update={"encounters": n})
    rates = {}
    print(f"sweep: {n} single-cylinder encounters (geometric), {os.cpu_count()} cores")
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            load = os.getloadavg()[0]
            fig = engine.run(spec, base, Path(tmp), workers=workers, progress=False, log=lambda s: None)
            rates[workers] = fig["flown"] / fig["fly_s"]
            print(f"  {workers} worker{'s' if workers > 1 else ' '}: {rates[workers]:6.1f} encounters/s "
                  f"({fig['fly_s']:.1f} s flying, {fig['wall_s']:.1f} s with the cluster's start; "
                  f"load average {load:.1f} before)")
    ratio = rates[2] / rates[1]
    print(f"  2 workers / 1: {ratio:.2f}x (target >= 1.7x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
