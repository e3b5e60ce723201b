"""``sitl sweep``: Monte Carlo encounter sweeps on Dask, and the measured envelope.

    sitl sweep SPEC.yaml --out DIR [--scheduler tcp://HOST:PORT] [--workers N] [--resume] [--csv]
    sitl sweep replay DIR ROW_ID --out DIR2

The sweep file (:mod:`sitl.sweep.spec`) names a base mission and distributions; each
encounter (:mod:`sitl.sweep.encounter`) is drawn from (seed, row id), flown in process
and kept as one row; :mod:`sitl.sweep.engine` runs them on Dask and writes the table
(``results.parquet``, Parquet part files as it goes); :mod:`sitl.sweep.results` writes
``report.md`` and the plots. ``replay`` flies one row again with the outputs of
``sitl sim`` (and writes its mission as ``config.yaml``, which ``sitl sim`` flies too).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

from companion.config import parse_config


def cmd_sweep(args: argparse.Namespace) -> int:
    if args.spec == "replay":
        return _replay(args)
    if args.rest:
        print(f"error: unexpected arguments after the sweep file: {' '.join(args.rest)}", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print(f"error: --workers must be at least 1, got {args.workers}", file=sys.stderr)
        return 2
    from sitl.sweep import engine, results
    from sitl.sweep.spec import load_spec

    spec, base = load_spec(args.spec)
    out = Path(args.out)
    try:
        figures = engine.run(spec, base, out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                             progress=not args.no_progress)
    except KeyboardInterrupt:
        on_disk = engine.read_parts(out, engine.schema(spec)).num_rows
        print(f"sweep: interrupted with {on_disk} of {spec.encounters} encounters on disk in {out}/parts; "
              f"`sitl sweep {args.spec} --out {out} --resume` flies the rest", file=sys.stderr)
        raise
    table = engine.finish(spec, out, args.csv)
    head = results.write(spec, table.to_pylist(), out, figures)
    if figures["flown"]:
        print(f"sweep: flew {figures['flown']} encounters on {figures['workers']} workers in {figures['wall_s']:.1f} s "
              f"({figures['flown'] / figures['wall_s']:.1f} encounters/s; "
              f"{figures['flown'] / figures['fly_s']:.1f} once the workers were up)")
    print(f"sweep: {head['avoided']}/{head['flown']} avoided, {head['errors']} errors, {head['timeouts']} timeouts; "
          f"inside the envelope {head['inside_collided']} collisions in {head['inside']} "
          f"(95 % upper bound on the failure rate {100.0 * head['inside_failure_upper95']:.3g} %)")
    print(f"table, report.md and plots in {out}/")
    return 0


def _replay(args: argparse.Namespace) -> int:
    from sitl import report, sim
    from sitl.sweep import encounter, engine

    if len(args.rest) != 2:
        print("error: usage: sitl sweep replay DIR ROW_ID --out DIR2", file=sys.stderr)
        return 2
    src, row = Path(args.rest[0]), args.rest[1]
    spec, base = engine.load_recorded(src)
    try:
        row_id = int(row)
    except ValueError:
        print(f"error: ROW_ID must be an integer, got {row!r}", file=sys.stderr)
        return 2
    if not 0 <= row_id < spec.encounters:
        print(f"error: ROW_ID must be in [0, {spec.encounters}), got {row_id}", file=sys.stderr)
        return 2
    _, data = encounter.build(spec, base, row_id)
    config = parse_config(data, f"{src} row {row_id}")
    from companion.cli import warn_outside_envelope

    warn_outside_envelope(config)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    if config.sensor.kind == "vision":
        from sitl.cli import _run_vision

        result = _run_vision(config, out)
    else:
        result = sim.run(config)
    s = report.write_outputs(result, out)
    print(f"row {row_id}: collided={s['collided']} min_clearance={s['min_clearance_m']:.2f} m "
          f"mission_complete={s['mission_complete']}")
    print(f"outputs in {out}/ (the mission: {out}/config.yaml)")
    return 0


def add_parser(sub) -> None:
    s = sub.add_parser(
        "sweep", help="Monte Carlo encounter sweep on Dask (or: sweep replay DIR ROW_ID --out DIR2)",
        usage="sitl sweep SPEC.yaml --out DIR [--scheduler tcp://HOST:PORT] [--workers N] [--resume] [--csv]\n"
              "       sitl sweep replay DIR ROW_ID --out DIR2")
    s.add_argument("spec", help="sweep file (YAML), or 'replay'")
    s.add_argument("rest", nargs="*", help=argparse.SUPPRESS)
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--scheduler", help="address of an existing Dask scheduler (default: a LocalCluster here)")
    s.add_argument("--workers", type=int,
                   help="LocalCluster workers (default: the cores); with --scheduler, wait for this many")
    s.add_argument("--resume", action="store_true", help="finish an interrupted sweep in --out")
    s.add_argument("--csv", action="store_true", help="also write results.csv")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_sweep)


__all__ = ["add_parser", "cmd_sweep"]
