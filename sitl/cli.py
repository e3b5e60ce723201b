"""The ``sitl`` command: fly missions on the built-in simulated aircraft.

    sitl sim CONFIG --out DIR [--law sliding|lyapunov] [--sensor geometric|vision] [--scene flat|textured]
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
import math
import sys
from pathlib import Path
from typing import get_args

from companion.cli import run_command, warn_outside_envelope
from companion.config import Scene, load_config


def _load(path: str, law: str | None, sensor: str | None, scene: str | None = None):
    overrides: dict[str, object] = {}
    if law:
        overrides["guidance.law"] = law
    if sensor:
        overrides["sensor.kind"] = sensor
    if scene:
        overrides["camera.scene"] = scene
    from sitl.mission import require_waypoints

    config = load_config(path, overrides)
    require_waypoints(config, path)
    return config


def cmd_sim(args: argparse.Namespace) -> int:
    from sitl import report, sim

    config = _load(args.config, args.law, args.sensor, args.scene)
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


def cmd_serve(args: argparse.Namespace) -> int:
    from companion.signing import load_key
    from sitl.mav.link import LinkError
    from sitl.vehicle import ServeOptions, VehicleServer

    config = _load(args.config, None, None, args.scene)
    problems = []
    if not (math.isfinite(args.speedup) and args.speedup > 0):
        problems.append(f"--speedup must be a positive number, got {args.speedup}")
    for name in ("camera_port", "mjpeg_port"):
        port = getattr(args, name)
        if not 0 <= port <= 65535:
            problems.append(f"--{name.replace('_', '-')} must be 0..65535, got {port}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        problems.append(f"--duration must be a positive number of seconds, got {args.duration}")
    if args.lockstep and args.no_camera:
        problems.append("--lockstep needs the frame stream (it paces the SITL by the companion's answers)")
    if args.hold_until_camera and args.no_camera:
        problems.append("--hold-until-camera needs the frame stream (the clock starts when its client connects)")
    if problems:
        for p in problems:
            print(f"error: {p}", file=sys.stderr)
        return 2
    options = ServeOptions(
        signing_key=load_key(args.signing_key) if args.signing_key else None,  # SigningKeyError: exit status 2
        links=args.mavlink or ["udpin:127.0.0.1:14550"],
        camera_port=None if args.no_camera else args.camera_port,
        mjpeg_port=None if args.no_mjpeg else args.mjpeg_port,
        speedup=args.speedup, lockstep=args.lockstep, duration_s=args.duration,
        stop_after_mission=Path(args.stop_after_mission) if args.stop_after_mission else None,
        record_dir=Path(args.record) if args.record else None,
        tlog=Path(args.tlog) if args.tlog else None,
        ready_file=Path(args.ready_file) if args.ready_file else None,
        profile=args.profile, wait_at_end=args.wait_at_end, hold_until_client=args.hold_until_client,
        hold_until_camera=args.hold_until_camera,
    )
    try:
        server = VehicleServer(config, options, log=lambda text: print(text, flush=True))
    except OSError as err:
        print(f"error: cannot open the vehicle's sockets or files: {err}", file=sys.stderr)
        return 2
    except LinkError as err:
        print(f"error: --mavlink: {err}", file=sys.stderr)
        return 2
    server.run()
    return 0


def _add_serve_parser(sub) -> None:
    s = sub.add_parser("serve", help="run the aircraft as a MAVLink vehicle with a camera stream")
    s.add_argument("config", help="YAML mission file")
    s.add_argument("--mavlink", action="append", metavar="URL",
                   help="MAVLink link, repeatable (default udpin:127.0.0.1:14550; port 0 = any free port)")
    s.add_argument("--camera-port", type=int, default=5600, help="frame stream TCP port on 127.0.0.1 (default 5600)")
    s.add_argument("--no-camera", action="store_true", help="no frame stream")
    s.add_argument("--mjpeg-port", type=int, default=8090, help="MJPEG view HTTP port on 127.0.0.1 (default 8090)")
    s.add_argument("--no-mjpeg", action="store_true", help="no MJPEG view")
    s.add_argument("--speedup", type=float, default=1.0, help="run N times faster than real time (default 1)")
    s.add_argument("--lockstep", action="store_true",
                   help="advance only as the companion answers each frame (deterministic, as fast as both go)")
    s.add_argument("--profile", choices=("ardupilot", "px4"), help="override autopilot.profile")
    s.add_argument("--scene", choices=get_args(Scene), help="override camera.scene (what the camera stream shows)")
    s.add_argument("--duration", type=float, help="stop at this vehicle time, s (default: run until interrupted)")
    s.add_argument("--stop-after-mission", metavar="EVENTS_LOG",
                   help="stop sim.after_mission_s after the companion's brain logs the mission complete in this "
                        "events.log (its --log-dir; sitl fly passes it)")
    s.add_argument("--record", metavar="DIR", help="write truth.csv and sitl.json here at exit")
    s.add_argument("--tlog", metavar="FILE", help="write a MAVLink telemetry log (.tlog)")
    s.add_argument("--ready-file", metavar="FILE", help="write the bound addresses as JSON once listening")
    s.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing with this 32-byte key file (mode 600); see sitl/mav/signing.py")
    s.add_argument("--hold-until-client", action="store_true",
                   help="keep the clock at 0 until a client shows up (a MAVLink message comes in or a "
                        "frame-stream client connects), then run (lockstep starts at the camera client)")
    s.add_argument("--hold-until-camera", action="store_true",
                   help="keep the clock at 0 until a frame-stream client connects (MAVLink is answered meanwhile), "
                        "then run free, as lockstep starts")
    s.add_argument("--wait-at-end", action="store_true",
                   help="at the end of the run write the records, then keep answering MAVLink until SIGTERM")
    s.set_defaults(func=cmd_serve)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl", description="Built-in fixed-wing SITL for bearing-only guidance.")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sim", help="fly a mission in process (fast, deterministic)")
    s.add_argument("config", help="YAML mission file")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--law", choices=("sliding", "lyapunov"), help="override guidance.law")
    s.add_argument("--sensor", choices=("geometric", "vision"), help="override sensor.kind")
    s.add_argument("--scene", choices=get_args(Scene), help="override camera.scene (what --sensor vision sees)")
    s.set_defaults(func=cmd_sim)
    pp = sub.add_parser("paper", help="reproduce the paper's four figures with both laws, plus report.md")
    pp.add_argument("--out", required=True, help="output directory")
    pp.add_argument("--configs", default=str(Path(__file__).resolve().parent.parent / "configs"),
                    help="directory holding paper_fig*.yaml (default: the repo's configs/)")
    pp.set_defaults(func=cmd_paper)
    _add_serve_parser(sub)
    from sitl import fly  # sitl fly: sitl serve and companion run as two processes

    fly.add_parser(sub)
    from sitl import sweep  # Monte Carlo encounter sweeps on Dask

    sweep.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    return run_command(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
