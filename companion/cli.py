"""The ``companion`` command: fly a mission through a MAVLink autopilot and a camera.

    companion run CONFIG --connect URL --camera URL [--backend pymavlink|mavsdk]
                  [--log-dir DIR] [--source-system N] [--wait-vehicle S] [--signing-key FILE]

``--connect``: a pymavlink connection string (default ``udpout:127.0.0.1:14550``, the
address ``sitl serve`` listens on; ``udpin:0.0.0.0:14550``, ``tcp:HOST:PORT`` and
``/dev/ttyACM0,115200`` work too). With ``--backend mavsdk`` (PX4 offboard through
mavsdk 4.x) the same strings are accepted, or MAVSDK's own (``udpin://0.0.0.0:14540``).
``--camera``: ``tcp://HOST:PORT``, the SITL's frame stream (default
``tcp://127.0.0.1:5600``), or anything ``cv2.VideoCapture`` opens (a device index such
as ``0``, a video file, an ``rtsp://`` or ``http://`` stream), whose frames are stamped
with the vehicle time at which they were read.
``--signing-key``: a 32-byte key file readable by its owner only (companion.signing):
everything sent is MAVLink 2 signed and only correctly signed messages are believed;
refusals are counted in events.log and latency.json. pymavlink backend only (MAVSDK
has no signing API: refused with ``--backend mavsdk``).

Exit status: 0 after a clean stop (SIGINT/SIGTERM: control is handed back first, no
traceback), 2 for a bad config or bad arguments, a connection string that cannot be
opened included (the message names the problem), 1 when the vehicle cannot be reached.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
from pathlib import Path

from companion.config import ConfigError, load_config
from companion.signing import load_key


def _open_camera(spec: str, clock, log):
    """The SITL frame stream for tcp://..., else cv2.VideoCapture (device, file, URL).
    Raises CameraSourceError (user-facing) if it cannot be opened."""
    from companion.link.frame_stream import FrameStreamSource, ThreadedSource

    if spec.startswith("tcp://"):
        return FrameStreamSource(spec, log=log)
    from companion.vision import VideoCaptureSource

    return ThreadedSource(VideoCaptureSource(spec, clock=clock), spec, log=log)


def _open_link(backend: str, url: str, source_system: int, signing_key: bytes | None):
    if backend == "mavsdk":
        from companion.link.mavsdk_backend import MavsdkLink

        return MavsdkLink(url)
    from companion.link.mavlink import PymavlinkLink

    return PymavlinkLink(url, source_system=source_system, signing_key=signing_key)


async def _run(args, config, pipeline, camera, clock_box, signing_key: bytes | None) -> int:
    from companion.app import CompanionApp
    from companion.link.base import LinkError

    def log(text: str) -> None:
        print(text, flush=True)

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        link = _open_link(args.backend, args.connect, args.source_system, signing_key)
    except LinkError as err:  # a connection string that cannot be used: a bad argument
        print(f"error: --connect: {err}", file=sys.stderr)
        await camera.close()
        return 2
    clock_box.append(link)
    app = CompanionApp(config, link, camera, pipeline, log=log, vehicle_wait_s=args.wait_vehicle,
                       log_dir=Path(args.log_dir) if args.log_dir else None)
    status = 0
    try:
        await app.run(stop)
        log("companion: stopped")
    except* LinkError as group:
        print(f"error: {group.exceptions[0]}", file=sys.stderr)
        status = 1
    finally:
        await camera.close()
        await link.close()
        figures = app.close()
        if figures["latency_samples"]:
            log(f"companion: frame->target latency p50 {figures['latency_p50_ms']:.2f} ms, "
                f"p99 {figures['latency_p99_ms']:.2f} ms over {figures['latency_samples']} frames")
        if figures["frames_dropped"]:
            dropped = ", ".join(f"{n} {why}" for why, n in figures["frames_dropped"].items())
            log(f"companion: frames not flown on: {dropped}")
    return status


def cmd_run(args: argparse.Namespace) -> int:
    from companion.link.frame_stream import parse_camera_url
    from companion.vision import CameraModel, CameraSourceError, Tracker, VisionPipeline

    config = load_config(args.config)
    warn_outside_envelope(config)
    if args.camera.startswith("tcp://"):
        try:
            parse_camera_url(args.camera)
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    if not (args.wait_vehicle > 0 and args.wait_vehicle < float("inf")):
        print(f"error: --wait-vehicle must be a positive number of seconds, got {args.wait_vehicle}", file=sys.stderr)
        return 2
    if not 1 <= args.source_system <= 255:
        print(f"error: --source-system must be 1..255, got {args.source_system}", file=sys.stderr)
        return 2
    if args.backend == "mavsdk" and config.link.avoidance_switch_channel:
        print("error: link.avoidance_switch_channel needs --backend pymavlink: the MAVSDK backend does not "
              "read RC_CHANNELS", file=sys.stderr)
        return 2
    signing_key = None
    if args.signing_key is not None:
        if args.backend == "mavsdk":
            print("error: --signing-key needs --backend pymavlink: MAVSDK has no MAVLink signing API (see the README)",
                  file=sys.stderr)
            return 2
        signing_key = load_key(args.signing_key)  # a SigningKeyError is one line, exit status 2 (run_command)
    # a CameraModelError (bad calibration file) is a ConfigError: run_command reports it
    pipeline = VisionPipeline(CameraModel.from_config(config.camera, config.sensor),
                              tracker=Tracker(config.tracker), checks=config.vision,
                              detection_range_m=config.sensor.detection_range_m)
    clock_box: list = []  # the link, once open: a live camera's frames are stamped on its vehicle clock

    def vehicle_clock() -> float:
        now = clock_box[0].telemetry.now_s() if clock_box else None
        return now if now is not None else 0.0

    try:
        camera = _open_camera(args.camera, vehicle_clock, lambda text: print(text, flush=True))
    except CameraSourceError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return asyncio.run(_run(args, config, pipeline, camera, clock_box, signing_key))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="companion",
                                description="Bearing-only obstacle avoidance through a MAVLink autopilot.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="fly CONFIG's mission: camera in, SET_ATTITUDE_TARGET out")
    r.add_argument("config", help="YAML mission file")
    r.add_argument("--connect", default="udpout:127.0.0.1:14550", help="MAVLink connection (pymavlink string)")
    r.add_argument("--camera", default="tcp://127.0.0.1:5600",
                   help="tcp://HOST:PORT (SITL frame stream), or a device index, video file or stream URL")
    r.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink",
                   help="MAVLink library (mavsdk: PX4 offboard through mavsdk 4.x)")
    r.add_argument("--log-dir", help="write control.csv and events.log here as it flies, latency.json at exit")
    r.add_argument("--source-system", type=int, default=1, help="MAVLink system id of the companion (default 1)")
    r.add_argument("--wait-vehicle", type=float, default=30.0, metavar="S",
                   help="give up if no autopilot heartbeat comes within S seconds (default 30)")
    r.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing: a 32-byte key file, mode 600 (pymavlink backend only)")
    r.set_defaults(func=cmd_run)
    return p


def warn_outside_envelope(config) -> list[str]:
    """Print each guarantee-envelope warning (companion.envelope.check) on stderr, once,
    at load: shared by ``companion run``, ``sitl sim`` and ``sitl fly``. Returns them."""
    from companion import envelope

    warnings = envelope.check(config)
    for w in warnings:
        print(f"warning: outside the guarantee envelope: {w}", file=sys.stderr)
    return warnings


def run_command(args: argparse.Namespace) -> int:
    """Run the parsed subcommand: the one error boundary of the ``companion`` and ``sitl``
    commands. A user error, a bad mission or calibration file (:class:`ConfigError`, whose
    text names the file) or a file or socket the OS refuses (:class:`OSError`), is one
    message on stderr and exit status 2, never a traceback; Ctrl-C is exit status 130.
    Anything else is a programming error and keeps its traceback."""
    try:
        return args.func(args)
    except (ConfigError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def main(argv: list[str] | None = None) -> int:
    return run_command(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
