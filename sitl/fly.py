"""``sitl fly``: the product's shape in one command, the CI loop in one function.

    sitl fly CONFIG --out DIR [--no-lockstep] [--speedup N] [--timeout S] [--scene flat|textured]
             [--backend pymavlink|mavsdk] [--profile ardupilot|px4] [--signing-key FILE]
             [--mission-source config|autopilot] [--control always|avoid_only]
             [--link-loss P] [--link-latency-ms MS] [--link-jitter-ms MS] [--link-duplicate P]
             [--link-reorder P] [--link-direction both|telemetry|commands]
             [--camera-drop P] [--camera-freeze-s S] [--camera-freeze-at-s T]
             [--camera-bad-stamp-at-s T] [--camera-bad-stamp-offset-s S] [--ground-station] [--fault-seed N]

starts two OS processes on loopback, ``sitl serve`` (the simulated autopilot, its
camera and truth) and ``companion run`` (the app exactly as it would run on the
aircraft), lets them fly the mission through real UDP MAVLink and the TCP frame stream,
and waits for the end: the SITL ends the run ``sim.after_mission_s`` after the
companion's brain has sequenced the last waypoint (its events.log says so), or at
``sim.duration_s``, and writes its records; then the
companion is stopped (SIGTERM: it hands control back, to a vehicle that still answers)
and the SITL after it. A wall-clock ``--timeout`` bounds the whole run. Default is lockstep
(deterministic, as fast as the two processes go);
``--no-lockstep`` runs free at ``--speedup`` N x real time instead (N is also the pace
of a lockstep SITL whose companion has gone), from when the companion's camera client
connects, as lockstep starts (``sitl serve --hold-until-camera``; MAVLink is answered
before, with the clock stopped: the companion's start-up, seconds on a busy machine, is
then not flown by the autopilot alone, and a slow one does not change the flight). The companion always flies on
camera frames (the vision pipeline), whatever ``sensor.kind`` says: that setting is for
the in-process ``sitl sim``. ``--scene`` overrides ``camera.scene``, what the SITL's camera
draws (``scripts/demo`` flies the textured scene).

The file's waypoints are the simulated autopilot's mission at start. ``--mission-source
autopilot`` (and ``--control avoid_only``, which needs it) fly the companion the way it
flies the autopilot's mission on an aircraft: it gets ``companion.yaml`` (written in
DIR: the file without its waypoints, with ``mission.source: autopilot``) and downloads
the mission from the vehicle over MAVLink.

Faults (sitl.faults): ``--link-*`` put a UDP proxy between the companion and the
vehicle (loss, one-way latency and jitter in vehicle time, duplication, reordering; on
both directions or, with ``--link-direction``, on the telemetry or the commands only).
In lockstep (the default) the frame stream goes through a proxy too, whose relay
keeps the lockstep on the delays: 200 ms of latency is 200 ms of vehicle time however
loaded the machine is (sitl.faults says how far the run is the same run); ``--no-lockstep``
flies them free-running at ``--speedup`` (the proxy then reads vehicle time from the
stamps it passes, as it would on a real, wall-clock link). ``--camera-*`` put a proxy on the frame
stream (drops, one stall, one mis-stamped frame). ``--ground-station`` joins a
simulated MAVProxy to the companion's MAVLink port. Without any of them nothing sits
between the two processes. summary.json's ``faults`` holds what was applied and what
the proxies counted (None without faults).

DIR receives what ``sitl sim`` writes (summary.json with the same keys, timeseries.csv,
events.log, trajectory.png, states.png; written by sitl.report) plus ``flight.tlog``
(the vehicle's MAVLink log, for mavlogdump.py or a ground station), ``sitl.log`` and
``companion.log`` (both processes' output), and their records in ``sitl/`` and
``companion/``. Scoring is the SITL's, from truth: collision and clearance on every
simulation step, waypoints by truth distance (sitl.sim.TruthScore, as in ``sitl sim``).
``mission_complete`` and ``time_in_mode_s`` are sitl.sim's functions: every waypoint
reached (truth), the brain's mission sequenced to its end and no collision; each control
row's mode until the next row, the last until the end of the run. The rows of
timeseries.csv are the companion's control steps joined with the truth at that
vehicle time; their ``target_id`` is the truth obstacle nearest the aircraft while
the brain was avoiding (the brain's own ids are camera track ids).
"""

from __future__ import annotations

import csv
import functools
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

DEFAULT_TIMEOUT_S = 600.0
READY_TIMEOUT_S = 120.0  # a bound for a hang: start-up takes 3-4 s, 30 s and more on a machine 5x oversubscribed
COMPANION_STOP_S = 10.0


# --------------------------------------------------------------------------- command line


def add_parser(sub) -> None:
    """Register ``sitl fly`` (the heavy imports wait for the command)."""
    from typing import get_args

    from companion.config import Scene

    f = sub.add_parser("fly", help="fly CONFIG through MAVLink: sitl serve + companion run as two processes")
    f.add_argument("config", help="YAML mission file")
    f.add_argument("--out", required=True, help="output directory")
    f.add_argument("--no-lockstep", action="store_true", help="run free at --speedup x real time, not lockstep")
    f.add_argument("--speedup", type=float, default=1.0,
                   help="free-running pace, x real time (default 1; in lockstep: once the companion is gone)")
    f.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S,
                   help=f"give up after this many wall-clock seconds (default {DEFAULT_TIMEOUT_S:g})")
    f.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink",
                   help="the companion's MAVLink library")
    f.add_argument("--profile", choices=("ardupilot", "px4"), help="override autopilot.profile")
    f.add_argument("--scene", choices=get_args(Scene), help="override camera.scene (what the SITL's camera draws)")
    f.add_argument("--signing-key", metavar="FILE",
                   help="fly MAVLink 2 signed: both processes get this 32-byte key file (mode 600)")
    f.add_argument("--mission-source", choices=("config", "autopilot"),
                   help="override mission.source for the companion (autopilot: it downloads the vehicle's mission "
                   "and its config has no waypoints)")
    f.add_argument("--control", choices=("always", "avoid_only"),
                   help="override link.control for the companion (avoid_only: the vehicle flies AUTO, the companion "
                   "takes GUIDED for each detour; needs --mission-source autopilot)")
    g = f.add_argument_group("faults (sitl.faults; vehicle time)")
    g.add_argument("--link-loss", type=float, default=0.0, metavar="P", help="MAVLink datagram loss probability")
    g.add_argument("--link-latency-ms", type=float, default=0.0, metavar="MS", help="one-way MAVLink latency")
    g.add_argument("--link-jitter-ms", type=float, default=0.0, metavar="MS",
                   help="extra one-way delay, uniform in [0, MS] (order kept)")
    g.add_argument("--link-duplicate", type=float, default=0.0, metavar="P", help="datagram duplication probability")
    g.add_argument("--link-reorder", type=float, default=0.0, metavar="P",
                   help="probability a datagram arrives after the next one")
    g.add_argument("--link-direction", choices=("both", "telemetry", "commands"), default="both",
                   help="where the --link-* faults apply: telemetry = vehicle to companion (default both)")
    g.add_argument("--camera-drop", type=float, default=0.0, metavar="P", help="camera frame loss probability")
    g.add_argument("--camera-freeze-s", type=float, default=0.0, metavar="S", help="one camera stall this long")
    g.add_argument("--camera-freeze-at-s", type=float, default=30.0, metavar="T",
                   help="vehicle time the stall starts (default 30)")
    g.add_argument("--camera-bad-stamp-at-s", type=float, metavar="T",
                   help="mis-stamp the first frame captured at or after T")
    g.add_argument("--camera-bad-stamp-offset-s", type=float, default=1000.0, metavar="S",
                   help="by this much (default 1000: in the future)")
    g.add_argument("--ground-station", action="store_true",
                   help="a simulated MAVProxy on the companion's MAVLink port (REQUEST_DATA_STREAM all at 4 Hz)")
    g.add_argument("--fault-seed", type=int, default=1, help="seed of the fault draws (default 1)")
    f.set_defaults(func=cmd_fly)


def faults_from_args(args):
    """The :class:`sitl.faults.Faults` the ``sitl fly`` options ask for."""
    from sitl.faults import CameraFaults, Faults, LinkFaults

    link = LinkFaults(loss=args.link_loss, latency_ms=args.link_latency_ms, jitter_ms=args.link_jitter_ms,
                      duplicate=args.link_duplicate, reorder=args.link_reorder)
    none = LinkFaults()
    camera = CameraFaults(drop=args.camera_drop, freeze_s=args.camera_freeze_s, freeze_at_s=args.camera_freeze_at_s,
                          bad_stamp_at_s=args.camera_bad_stamp_at_s, bad_stamp_offset_s=args.camera_bad_stamp_offset_s)
    return Faults(telemetry=link if args.link_direction in ("both", "telemetry") else none,
                  commands=link if args.link_direction in ("both", "commands") else none,
                  camera=camera, ground_station=args.ground_station, seed=args.fault_seed)


def cmd_fly(args) -> int:
    from companion.cli import warn_outside_envelope
    from companion.config import load_config
    from companion.vision import CameraModel
    from sitl.mission import require_waypoints

    config = load_config(args.config, _serve_overrides(args.profile, args.scene))
    require_waypoints(config, args.config)
    companion_overrides = companion_overrides_from_args(args)
    companion_config(Path(args.config), config, companion_overrides)  # a bad combination: one error now
    CameraModel.from_config(config.camera, config.sensor)  # a bad calibration file: one error now, not two logs
    warn_outside_envelope(config)  # here once; the companion's copy goes to companion.log
    if not (math.isfinite(args.speedup) and args.speedup > 0):
        print(f"error: --speedup must be a positive number, got {args.speedup}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        print(f"error: --timeout must be a positive number of seconds, got {args.timeout}", file=sys.stderr)
        return 2
    if args.signing_key is not None:
        from companion.signing import load_key

        load_key(args.signing_key)  # a bad key file: one error now (SigningKeyError, exit status 2), not two logs
        if args.backend == "mavsdk":
            print("error: --signing-key needs --backend pymavlink: MAVSDK has no MAVLink signing API", file=sys.stderr)
            return 2
    from sitl.faults import FaultError, check

    faults = faults_from_args(args)
    try:
        check(faults)
    except FaultError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    result = fly(Path(args.config), Path(args.out), lockstep=not args.no_lockstep, speedup=args.speedup,
                 timeout_s=args.timeout, log=lambda text: print(text, flush=True),
                 backend=args.backend, profile=args.profile, scene=args.scene, config=config,
                 faults=faults if faults.active else None, signing_key=args.signing_key,
                 companion_overrides=companion_overrides)
    s = result["summary"]
    pace = "lockstep" if s["lockstep"] else f"{s['speedup']:g}x"
    print(
        f"{s['scenario']} over MAVLink ({pace}): "
        f"mission_complete={s['mission_complete']} collided={s['collided']} "
        f"min_clearance={s['min_clearance_m']:.1f} m waypoints={s['waypoints_reached']}/{s['waypoints_total']} "
        f"sim {s['sim_time_s']:.0f} s in {s['wall_time_s']:.1f} s wall ({s['speed_x_real_time']:.1f}x)"
    )
    for problem in result["problems"]:
        print(f"warning: {problem}", file=sys.stderr)
    print(f"outputs in {args.out}/")
    return 0 if not result["problems"] else 1


def _serve_overrides(profile: str | None, scene: str | None) -> dict[str, object]:
    """The config fields ``--profile`` and ``--scene`` override: the SITL's (``sitl serve`` is
    passed both options), and this process's copy it scores and reports with."""
    overrides: dict[str, object] = {}
    if profile:
        overrides["autopilot.profile"] = profile
    if scene:
        overrides["camera.scene"] = scene
    return overrides


def companion_overrides_from_args(args) -> dict[str, object]:
    overrides: dict[str, object] = {}
    if args.mission_source:
        overrides["mission.source"] = args.mission_source
    if args.control:
        overrides["link.control"] = args.control
    return overrides


def companion_config(config_path: Path, config, overrides: dict[str, object]) -> tuple[dict, object] | None:
    """The companion's own config when ``overrides`` change it: (its YAML data, the
    validated config), else None (it reads ``config_path``). With ``mission.source
    autopilot`` the waypoints are left out: the companion downloads them from the
    vehicle. A combination that does not validate is a :class:`ConfigError`."""
    from companion.config import parse_config

    if not overrides:
        return None
    data = config.model_dump(mode="json", exclude_unset=True)
    for dotted, value in overrides.items():
        section, key = dotted.split(".")
        data.setdefault(section, {})[key] = value
    if config.camera.calibration_file is not None:  # read from the working directory, wherever the copy is
        data["camera"]["calibration_file"] = str(Path(config.camera.calibration_file).resolve())
    if data.get("mission", {}).get("source") == "autopilot":
        data["mission"].pop("waypoints_ne_m", None)
    return data, parse_config(data, f"{config_path} with {', '.join(f'{k}={v}' for k, v in overrides.items())}")


# --------------------------------------------------------------------------- the run


def _wait_file(path: Path, proc: subprocess.Popen, timeout_s: float) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():
            return json.loads(path.read_text())
        if proc.poll() is not None:
            raise RuntimeError(f"sitl serve exited with status {proc.returncode} before it was ready")
        time.sleep(0.05)
    raise RuntimeError(f"sitl serve was not ready within {timeout_s:g} s")


def _stop(proc: subprocess.Popen | None, timeout_s: float) -> int | None:
    """SIGTERM, then SIGKILL after ``timeout_s``; the exit status."""
    if proc is None:
        return None
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    return proc.returncode


def fly(config_path: Path, out: Path, lockstep: bool = True, speedup: float = 1.0,
        timeout_s: float = DEFAULT_TIMEOUT_S, backend: str = "pymavlink", profile: str | None = None,
        scene: str | None = None, config=None, on_started=None, log=None, faults=None, cancel=None,
        signing_key: str | Path | None = None, companion_overrides: dict[str, object] | None = None,
        injector_factory=None, plots: bool = True) -> dict:
    """Fly ``config_path`` as two processes; write the outputs in ``out``.

    ``speedup`` is the free-running pace (all of it without ``lockstep``).
    ``on_started(sitl_proc, companion_proc, ready)`` is called once both run (tests use
    it to interfere; the companion may then die without that counting as a problem);
    ``log(text)``, if given, hears where the camera view is. ``faults`` (a
    :class:`sitl.faults.Faults`) puts the fault proxies and the ground station in
    place (a bad value raises :class:`sitl.faults.FaultError`).
    ``injector_factory`` (default :func:`start_injectors`, same arguments but ``lockstep``) starts those
    proxies (tests put their own in the camera stream's or the link's path). ``cancel``
    (a threading.Event), once set, ends the run early (both processes stopped).
    ``signing_key`` (a key file) makes both processes sign (``--signing-key``).
    ``profile`` and ``scene`` override ``autopilot.profile`` and ``camera.scene`` in the SITL
    (the companion reads neither: it learns the autopilot from its heartbeat, and its camera
    is what the frames show).
    ``companion_overrides`` (dotted fields: ``mission.source``, ``link.control``) give the
    companion its own config, ``companion.yaml`` in ``out`` (:func:`companion_config`).
    Returns {"summary": the summary dict, "problems": [what went wrong, as text]}.
    Both processes are always reaped.
    """
    from companion.config import load_config

    config = config or load_config(config_path, _serve_overrides(profile, scene))
    if faults is not None:
        from sitl.faults import check

        check(faults)
    out.mkdir(parents=True, exist_ok=True)
    companion_path = config_path
    own = companion_config(config_path, config, companion_overrides or {})
    if own is not None:
        import yaml

        companion_path = out / "companion.yaml"
        companion_path.write_text(yaml.safe_dump(own[0], sort_keys=False))
    ready_file = out / "sitl.ready.json"
    ready_file.unlink(missing_ok=True)
    (out / "sitl" / "sitl.json").unlink(missing_ok=True)
    (out / "companion" / "events.log").unlink(missing_ok=True)  # an older run's end is not this one's
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    serve_cmd = [
        sys.executable, "-m", "sitl.cli", "serve", str(config_path),
        "--mavlink", "udpin:127.0.0.1:0", "--camera-port", "0", "--mjpeg-port", "0",
        "--ready-file", str(ready_file), "--record", str(out / "sitl"), "--tlog", str(out / "flight.tlog"),
        "--stop-after-mission", str(out / "companion" / "events.log"),
        "--duration", repr(config.sim.duration_s), "--wait-at-end",
    ]
    # the clock starts when the companion's camera client connects, in lockstep or free running
    serve_cmd += ["--speedup", repr(speedup)] + (["--lockstep"] if lockstep else ["--hold-until-camera"])
    if profile:
        serve_cmd += ["--profile", profile]
    if scene:
        serve_cmd += ["--scene", scene]
    signing = ["--signing-key", str(signing_key)] if signing_key is not None else []
    serve_cmd += signing
    problems: list[str] = []
    sitl = companion = None
    injectors: dict = {}
    wall0 = time.monotonic()
    with (out / "sitl.log").open("w") as sitl_log, (out / "companion.log").open("w") as comp_log:
        try:
            sitl = subprocess.Popen(serve_cmd, stdout=sitl_log, stderr=subprocess.STDOUT, env=env)
            ready = _wait_file(ready_file, sitl, READY_TIMEOUT_S)
            connect, camera = "udpout:" + ready["mavlink"][0].split(":", 1)[1], ready["camera"]
            if faults is not None:
                factory = injector_factory or functools.partial(start_injectors, lockstep=lockstep)
                connect, camera = factory(faults, ready, speedup, injectors, connect, camera)
            companion_cmd = [
                sys.executable, "-m", "companion.cli", "run", str(companion_path),
                "--connect", connect, "--camera", camera,
                "--log-dir", str(out / "companion"), "--backend", backend, *signing,
            ]
            companion = subprocess.Popen(companion_cmd, stdout=comp_log, stderr=subprocess.STDOUT, env=env)
            if faults is not None and faults.ground_station:
                from sitl.faults import GroundStation

                injectors["ground_station"] = GroundStation(_host_port(ready["mavlink"][0])).start()
            if log is not None:
                log(f"flying {config.scenario}: sitl serve (pid {sitl.pid}) + companion run (pid {companion.pid}); "
                    f"camera view at {ready['mjpeg']}")
            if on_started is not None:
                on_started(sitl, companion, ready)
            deadline = wall0 + timeout_s
            run_over = out / "sitl" / "sitl.json"
            while sitl.poll() is None and not run_over.exists():
                if time.monotonic() > deadline:
                    problems.append(f"timed out after {timeout_s:g} s wall")
                    break
                if cancel is not None and cancel.is_set():
                    problems.append("cancelled")
                    break
                if companion.poll() is not None and on_started is None:
                    problems.append(f"companion exited early with status {companion.returncode}")
                    break
                time.sleep(0.05)
        except RuntimeError as err:
            problems.append(str(err))
        finally:  # the companion first, so that it hands control back to a live vehicle
            companion_status = _stop(companion, COMPANION_STOP_S)
            measured = {}
            for name, injector in injectors.items():  # after the companion's hand-back went through them
                injector.stop()
                measured[name] = injector.stats()
            sitl_status = _stop(sitl, 20.0)
    wall = time.monotonic() - wall0
    if sitl_status not in (0, None):
        problems.append(f"sitl serve exited with status {sitl_status}")
    if companion_status not in (0, None) and on_started is None:
        problems.append(f"companion exited with status {companion_status}")
    record = None if faults is None else faults.as_dict() | {"measured": measured}
    summary = write_outputs(config, out, wall, lockstep=lockstep, speedup=speedup,
                            companion_status=companion_status, problems=problems, faults=record, plots=plots)
    return {"summary": summary, "problems": problems}


def _host_port(url: str) -> tuple[str, int]:
    """``udpin:HOST:PORT`` / ``tcp://HOST:PORT`` -> (HOST, PORT)."""
    address = url.split("//", 1)[1] if "//" in url else url.split(":", 1)[1]
    host, _, port = address.rpartition(":")
    return host, int(port)


def start_injectors(faults, ready: dict, speedup: float, injectors: dict, connect: str,
                    camera: str, lockstep: bool = False) -> tuple[str, str]:
    """Start the proxies ``faults`` needs (into ``injectors``, name -> a proxy with
    ``stop()`` and ``stats()``, stopped by :func:`fly` after the companion); returns the
    companion's --connect and --camera (``connect``, ``camera`` where no proxy sits).
    ``ready`` is the SITL's ready file (its bound ports). Link faults in ``lockstep``
    put the frame stream through a proxy too, whose relay keeps the lockstep on the
    link proxy's delays (sitl.faults)."""
    from sitl.faults import FrameStreamFaultProxy, MavlinkFaultProxy

    link_proxy = None
    if faults.link_active:
        link_proxy = MavlinkFaultProxy(_host_port(ready["mavlink"][0]), faults.telemetry, faults.commands,
                                       seed=faults.seed, speedup=speedup, lockstep=lockstep)
        injectors["link"] = link_proxy.start()
        connect = f"udpout:127.0.0.1:{link_proxy.port}"
    if faults.camera.active or (lockstep and link_proxy is not None):
        camera_proxy = FrameStreamFaultProxy(_host_port(ready["camera"]), faults.camera, seed=faults.seed,
                                             link=link_proxy if lockstep else None)
        injectors["camera"] = camera_proxy.start()
        camera = f"tcp://127.0.0.1:{camera_proxy.port}"
    return connect, camera


# --------------------------------------------------------------------------- outputs


def _read_csv(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _truth_at(path: Path, dt_s: float):
    """A generator: send it vehicle times in increasing order, it yields the truth row
    (a dict) of the last simulation step at or before each (None before the first),
    reading truth.csv once, as a stream (a flight of hours is not held in memory)."""
    if not path.exists():
        t = yield None
        while True:
            t = yield None
    with path.open(newline="") as f:
        rows = (r for r in csv.DictReader(f) if None not in r.values())  # not a cut last row
        current, ahead = None, next(rows, None)
        t = yield None
        while True:
            k = max(0, int(round(t / dt_s)) - 1)  # truth row k is the state after step k
            while ahead is not None and int(round(float(ahead["time_s"]) / dt_s)) - 1 <= k:
                current, ahead = ahead, next(rows, None)
            t = yield current if current is not None else ahead


def _num(text: str):
    return None if text == "" else float(text)


def _read_events(path: Path) -> list[tuple[float, str]]:
    """The companion's events.log: ``time_s  text`` lines, the text escaped by
    companion.recorder. A line without a time in front (a raw newline in a vehicle's
    STATUSTEXT, from a companion that did not escape it) continues the event before it
    (sitl.report escapes what it writes)."""
    events: list[tuple[float, str]] = []
    if not path.exists():
        return events
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        stamp, _, text = line.strip().partition("  ")
        try:
            t = float(stamp)
        except ValueError:
            t = math.nan
        if math.isfinite(t):
            events.append((t, "companion: " + text.strip()))
        elif events:
            events[-1] = (events[-1][0], events[-1][1] + "\n" + line)
        else:
            events.append((0.0, "companion: " + line))
    return events


def write_outputs(config, out: Path, wall_time_s: float, lockstep: bool, speedup: float,
                  companion_status: int | None, problems: list[str] | None = None,
                  faults: dict | None = None, plots: bool = True) -> dict:
    """Join the two processes' records into sitl.report's outputs (``plots``: with the
    plots); returns the summary.
    A control row that does not parse (a companion killed mid-write) is left out and
    counted in ``problems``; ``faults`` (what the fault harness applied) goes into the
    summary as is."""
    from companion.navigation import Mode
    from sitl import report
    from sitl.sim import FlightLog, SimResult, log_modes, mission_complete, nearest_cylinder, time_in_mode
    from sitl.world import World

    world = World.from_config(config.world, config.vehicle.altitude_m)
    cylinders = [c for c in world.cylinders if c.collidable]
    record_path = out / "sitl" / "sitl.json"
    record = json.loads(record_path.read_text()) if record_path.exists() else {}
    truth = _truth_at(out / "sitl" / "truth.csv", config.sim.dt_s)
    next(truth)
    control = _read_csv(out / "companion" / "control.csv")
    latency_path = out / "companion" / "latency.json"
    latency = json.loads(latency_path.read_text()) if latency_path.exists() else {}
    log = FlightLog()
    brain_complete = False
    parsed = []
    for row in control:
        try:
            parsed.append((float(row["time_s"]), float(row["roll_cmd_rad"]), Mode(row["mode"]).value,
                           int(row["waypoint_index"]), _num(row.get("target_id") or ""), _num(row["eta_hat_rad"]),
                           _num(row["eta_d_rad"]), row["mission_complete"] == "True"))
        except (KeyError, TypeError, ValueError):
            continue
        if not math.isfinite(parsed[-1][0]):
            parsed.pop()
    if len(parsed) < len(control) and problems is not None:
        problems.append(f"{len(control) - len(parsed)} of {len(control)} rows of companion/control.csv "
                        "did not parse and were left out")
    parsed.sort(key=lambda p: p[0])
    for t, roll_cmd, mode, wp_index, target_id, eta_hat, eta_d, complete in parsed:
        tr = truth.send(t)
        n, e = (float(tr["north_m"]), float(tr["east_m"])) if tr else (math.nan, math.nan)
        near_id, near_range = nearest_cylinder(cylinders, n, e) if tr else (None, None)
        log.rows.append((
            t, n, e, float(tr["heading_rad"]) if tr else math.nan, float(tr["roll_rad"]) if tr else math.nan,
            roll_cmd, mode, wp_index, target_id, eta_hat, eta_d, float(tr["clearance_m"]) if tr else math.nan,
            near_id, near_range,
        ))
        brain_complete = brain_complete or complete
    log.events += _read_events(out / "companion" / "events.log")
    log.events += [(float(t), "sitl: " + text) for t, text in record.get("events", [])]
    log.events.sort(key=lambda ev: ev[0])
    total = len(config.mission.waypoints_ne_m)
    reached = int(record.get("waypoints_reached", 0))
    collided = bool(record.get("collided", False))
    sim_time_s = float(record.get("sim_time_s", 0.0))
    result = SimResult(
        config=config, world=world, log=log, collided=collided,
        min_clearance_m=float(record.get("min_clearance_m", math.nan)), waypoints_reached=reached,
        mission_complete=mission_complete(collided, reached, total, brain_complete), sim_time_s=sim_time_s,
        wall_time_s=wall_time_s, time_in_mode_s=time_in_mode(log_modes(log), sim_time_s),
        sensor_kind="vision",
    )
    if log.rows:
        summary = report.write_outputs(result, out, plots)
    else:
        summary = report.summary(result)
    summary |= {
        "transport": "mavlink",
        "lockstep": lockstep,
        "speedup": speedup,
        "profile": record.get("profile", config.autopilot.profile),
        "speed_x_real_time": result.sim_time_s / wall_time_s if wall_time_s > 0 else None,
        "sitl_stop_reason": record.get("stop_reason"),
        "companion_exit_status": companion_status,
        "companion_final_state": latency.get("final_state"),
        "frames_sent": record.get("frames_sent"),
        "frames_dropped": record.get("frames_dropped"),
        "latency_p50_ms": latency.get("latency_p50_ms"),
        "latency_p99_ms": latency.get("latency_p99_ms"),
        "faults": faults,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


