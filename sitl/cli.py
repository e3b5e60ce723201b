"""The ``sitl`` command: fly missions on the built-in simulated aircraft.

    sitl sim CONFIG --out DIR [--law sliding|lyapunov] [--sensor geometric|vision]
    sitl paper --out DIR
    sitl serve CONFIG [--mavlink URL] [--speedup N | --lockstep] ...   (sitl.vehicle)
    sitl fly CONFIG --out DIR [--lockstep | --speedup N] ...           (sitl.fly)
    sitl sweep SPEC --out DIR [--scheduler URL] [--workers N] [--resume] (sitl.sweep)
    sitl sweep replay DIR ROW_ID --out DIR2

Every user error (bad config, unwritable output) is one message on stderr and exit
status 2; no tracebacks.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from companion.cli import run_command, warn_outside_envelope
from companion.config import load_config


def _load(path: str, law: str | None, sensor: str | None):
    overrides: dict[str, object] = {}
    if law:
        overrides["guidance.law"] = law
    if sensor:
        overrides["sensor.kind"] = sensor
    return load_config(path, overrides)


def cmd_sim(args: argparse.Namespace) -> int:
    from sitl import report, sim

    config = _load(args.config, args.law, args.sensor)
    warn_outside_envelope(config)
    out = Path(args.out)
    if config.sensor.kind == "vision":
        result = _run_vision(config, out)
    else:
        result = sim.run(config)
    s = report.write_outputs(result, out)
    print(
        f"{s['scenario']}: mission_complete={s['mission_complete']} collided={s['collided']} "
        f"min_clearance={s['min_clearance_m']:.1f} m waypoints={s['waypoints_reached']}/{s['waypoints_total']} "
        f"sim {s['sim_time_s']:.0f} s in {s['wall_time_s']:.2f} s wall"
    )
    print(f"outputs in {args.out}/")
    return 0


def _run_vision(config, out: Path):
    """Fly through the renderer and the OpenCV pipeline, writing camera.mp4 with overlays."""
    import cv2

    from sitl import sim
    from sitl.camera import CameraVideo, VisionSensor
    from sitl.world import World

    cv2.setNumThreads(1)  # one core per simulated aircraft; OpenCV's pool only contends
    world = World.from_config(config.world, config.vehicle.altitude_m)
    sensor = VisionSensor(config, world)
    out.mkdir(parents=True, exist_ok=True)
    with CameraVideo(out / "camera.mp4", sensor.camera, fps=config.camera.frame_rate_hz) as video:

        def record(t, truth, output):
            video.add_newest(sensor, mode=output.mode.value, eta_d_rad=output.eta_d_rad,
                             eta_hat_rad=output.eta_hat_rad, target_id=output.target_id)

        return sim.run(config, sensor=sensor, on_control=record)


def cmd_paper(args: argparse.Namespace) -> int:
    from sitl import paper

    paper.reproduce(Path(args.configs), Path(args.out))
    print(f"figures and report.md in {args.out}/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl", description="Built-in fixed-wing SITL for bearing-only guidance.")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sim", help="fly a mission in process (fast, deterministic)")
    s.add_argument("config", help="YAML mission file")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--law", choices=("sliding", "lyapunov"), help="override guidance.law")
    s.add_argument("--sensor", choices=("geometric", "vision"), help="override sensor.kind")
    s.set_defaults(func=cmd_sim)
    pp = sub.add_parser("paper", help="reproduce the paper's four figures with both laws, plus report.md")
    pp.add_argument("--out", required=True, help="output directory")
    pp.add_argument("--configs", default=str(Path(__file__).resolve().parent.parent / "configs"),
                    help="directory holding paper_fig*.yaml (default: the repo's configs/)")
    pp.set_defaults(func=cmd_paper)
    from sitl import fly  # the MAVLink subcommands: sitl serve, sitl fly

    fly.add_parsers(sub)
    from sitl import sweep  # Monte Carlo encounter sweeps on Dask

    sweep.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    return run_command(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
