"""``sitl serve``: the simulated aircraft as a MAVLink 2 vehicle, with its camera.

One process, one loop, reading like the block diagram of a real autopilot on a bench
(:meth:`VehicleServer.tick`): streams out (sitl.mav) -> camera frame (sitl.camera_feed)
-> lockstep pause (sitl.clock) -> :class:`sitl.autopilot.SimAutopilot` steps the
dynamics (modes, targets, failsafes, its own navigation; sitl.dynamics, the same
``step`` the in-process sim flies) -> truth scored and recorded (sitl.truth).

Rooms, one job each:

* sitl.mav: the MAVLink endpoint (links, dispatch to services, streams, commands,
  params, attitude targets; its docstring lists the modules and how to add one);
* sitl.clock: pacing at ``--speedup N``, the lockstep grant protocol, the end of the run;
* sitl.camera_feed: when frames are taken, rendering, the frame stream and MJPEG view
  (sitl.frames);
* sitl.truth: truth.csv and the scoring for sitl.json;
* this module: puts them together, the select loop, the ready file and the records;
  the command line is sitl.cli.

Links: ``--mavlink URL``, repeatable (default ``udpin:127.0.0.1:14550``: the vehicle
listens and answers every client that sends to it, so the companion connects with
``udpout:127.0.0.1:14550`` and a ground station can join on the same port;
``udpout:HOST:PORT`` pushes to a listener, e.g. MAVSDK's ``udpin://``). Port 0 picks a
free port (see the ready file). HEARTBEAT also goes out at least once per wall-clock
second, so a paused or slow simulation still looks alive.

Outputs for ``sitl fly`` and tests: ``--ready-file`` (JSON with the bound ports,
written once everything listens), ``--record DIR`` (truth.csv: the true state every
step; sitl.json: truth scoring, events, counters), ``--tlog FILE`` (every message sent
on the first link and every message received, with vehicle-clock timestamps, readable
by pymavlink's mavlogdump.py), ``--wait-at-end`` (at the end of the run, write the
records, then keep answering MAVLink with the clock stopped until SIGTERM, so that a
companion stopped after the run can still hand control back and have it confirmed).
"""

from __future__ import annotations

import json
import os
import select
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from companion.config import MissionConfig
from companion.recorder import escape
from sitl import autopilot as ap
from sitl import clock, profiles
from sitl.camera_feed import CameraFeed
from sitl.mav.endpoint import MavlinkEndpoint
from sitl.mav.link import Link
from sitl.mav.mission import MissionService
from sitl.mav.signing import Signing
from sitl.mav.telemetry import Telemetry
from sitl.truth import TruthRecorder
from sitl.world import World

WALL_HEARTBEAT_S = 1.0
"""A HEARTBEAT at least this often in wall time, whatever the vehicle clock does."""


@dataclass
class ServeOptions:
    links: list[str] = field(default_factory=lambda: ["udpin:127.0.0.1:14550"])
    camera_port: int | None = 5600
    """None: no frame stream."""
    mjpeg_port: int | None = 8090
    """None: no MJPEG view."""
    speedup: float = 1.0
    lockstep: bool = False
    duration_s: float | None = None
    """Stop at this vehicle time (None: run until interrupted)."""
    stop_after_mission: Path | None = None
    """The companion's events.log: stop ``sim.after_mission_s`` (vehicle time) after its
    brain logs the mission complete there (None: no such stop)."""
    record_dir: Path | None = None
    tlog: Path | None = None
    ready_file: Path | None = None
    profile: str | None = None
    """Override the config's autopilot.profile."""
    signing_key: bytes | None = None
    """MAVLink 2 signing from the start with this key (sitl.mav.signing); None: unsigned until a SETUP_SIGNING."""
    hold_until_client: bool = False
    """Free running: keep the clock at t = 0 until a client shows up (a MAVLink message
    comes in, or a frame-stream client connects)."""
    hold_until_camera: bool = False
    """Free running: keep the clock at t = 0 until a frame-stream client connects (MAVLink
    is answered meanwhile, with the clock stopped), as lockstep starts (sitl fly: the
    companion's start-up up to its camera, seconds of wall time on a busy machine, costs
    no vehicle time; needs the frame stream)."""
    wait_at_end: bool = False
    """At the end of the run, write the records and keep answering MAVLink (clock
    stopped) until SIGTERM, so the companion can hand control back to a live vehicle."""


class VehicleServer:
    """The ``sitl serve`` process: one autopilot, its links, its camera, its clock.

    Where the rooms meet: the wiring, the tick of the block diagram, the select loop
    over every socket and the run's start and end; what it writes is
    :class:`ServeOutputs`'s.
    """

    def __init__(self, config: MissionConfig, options: ServeOptions, log=print):
        self.config = config
        self.options = options
        self._log = log
        self._stop: str | None = None
        self.outputs = ServeOutputs(self, log)
        """Started first: its wall clock times the whole process."""
        self.profile = profiles.PROFILES[options.profile or config.autopilot.profile]
        self.autopilot = ap.SimAutopilot(config, self.profile)
        self.dt_s = config.sim.dt_s
        world = World.from_config(config.world, config.vehicle.altitude_m)
        t0 = self.autopilot.truth
        self.truth = TruthRecorder(config, world, t0.north_m, t0.east_m, options.record_dir)
        epoch_us = int(time.time() * 1e6)
        self.endpoint = MavlinkEndpoint(options.links, self.autopilot, Telemetry(config, self.profile, epoch_us),
                                        epoch_us, self._note, options.tlog)
        self.mission = self.endpoint.register(MissionService(self.endpoint))
        self.signing = self.endpoint.register(Signing(self.endpoint, options.signing_key))
        self.camera = CameraFeed(config, world, self.autopilot, options.camera_port, options.mjpeg_port, self._note)
        self.lockstep = clock.Lockstep(self.camera.frames if options.lockstep else None, self.endpoint, self,
                                       self.camera.send_frame, self._note)
        self.pacer = clock.Pacer(options.speedup, self._note)
        self.end = clock.RunEnd(options.duration_s, config.sim.after_mission_s, options.stop_after_mission, self._note)

    @property
    def links(self) -> list[Link]:
        return self.endpoint.links

    @property
    def frames(self):
        return self.camera.frames

    @property
    def mjpeg(self):
        return self.camera.mjpeg

    @property
    def stopping(self) -> bool:
        return self._stop is not None

    @property
    def time_s(self) -> float:
        return self.autopilot.time_s

    def _note(self, text: str) -> None:
        t = self.autopilot.time_s
        self.truth.event(t, text)
        self._log(f"[{t:8.2f}] {escape(text)}")  # one line per note, whatever it quotes

    # -- the loop ----------------------------------------------------------------------

    def tick(self) -> None:
        """Everything at vehicle time t, then one step to t + dt."""
        t = self.autopilot.time_s
        if self.end.reached(t):
            self._stop = "end of run"
            return
        self.endpoint.streams.send_due(t)
        lockstep = self.lockstep.engaged()
        frame_sent = self.camera.due(t) and self.camera.send_frame(t, lockstep)
        if lockstep and self.lockstep.due(t, frame_sent):
            if not self.lockstep.pause(t, frame_sent):
                if self.stopping:
                    return
                self._note(f"lockstep: companion gone, running free at {self.options.speedup:g}x")
                self.pacer.reanchor(self.autopilot.time_s)
        before = self.autopilot.truth
        self.autopilot.step(self.dt_s)
        self.mission.tick(self.autopilot.time_s)
        for event in self.truth.step(before.north_m, before.east_m, self.autopilot):
            self._note(event)
        self.endpoint.flush_texts()

    def poll(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for input and handle all that is ready."""
        rlist: list = [*self.endpoint.links, *self.camera.read_fds()]
        try:
            readable, writable, _ = select.select(rlist, self.camera.write_fds(), [], max(0.0, timeout_s))
        except InterruptedError:
            return
        for obj in readable:
            if isinstance(obj, Link):
                self.endpoint.read(obj)
            else:
                self.camera.handle_readable(obj)
        if writable:
            self.camera.handle_writable()
        self.signing.tick()
        self.endpoint.flush_texts()

    def idle(self) -> None:
        """Wall-clock chores: the end of the run (the companion's events.log), the heartbeat."""
        self.end.poll(self.autopilot.time_s)
        if time.monotonic() - self.endpoint.last_heartbeat_wall >= WALL_HEARTBEAT_S:
            self.endpoint.heartbeat()

    def _held(self) -> bool:
        """The clock waits for a client (ServeOptions.hold_until_client, hold_until_camera)."""
        frames = self.camera.frames
        if self.options.hold_until_camera and frames is not None and frames.connections == 0:
            return True
        return self.options.hold_until_client and self.endpoint.messages_in == 0 and (
            frames is None or frames.connections == 0)

    def stop(self, reason: str = "stopped") -> None:
        """Ask :meth:`run` to end (from another thread); it returns within one poll."""
        self._stop = reason

    def run(self) -> None:
        """Serve until the end of the run or SIGINT/SIGTERM (main thread only); then
        write the records."""
        def on_signal(signum, _frame):
            self._stop = signal.Signals(signum).name

        main = threading.current_thread() is threading.main_thread()
        previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
        try:
            self.outputs.write_ready()
            clock.run(self, self.lockstep, self.pacer, self._held)
            if self._stop == "end of run" and self.options.wait_at_end:
                self._hold_at_end()
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
            self._note(f"stopping: {self._stop}")
            self.outputs.write_records(self._stop)
            self.close()

    def _hold_at_end(self) -> None:
        """The run is over (records written): the clock stays, MAVLink is still answered
        (a companion can hand control back) until SIGINT/SIGTERM or :meth:`stop`."""
        self._note("run over: records written; clock stopped, still answering MAVLink until SIGTERM")
        self.outputs.write_records(self._stop)
        self._stop = None
        while self._stop is None:
            self.poll(0.1)
            self.idle()

    def close(self) -> None:
        self.truth.close()
        self.endpoint.close()
        self.camera.close()


class ServeOutputs:
    """What ``sitl serve`` writes of a :class:`VehicleServer`: the ready file (once
    everything listens) and the records (sitl.truth's, with the run's counters)."""

    def __init__(self, server: VehicleServer, log=print):
        self._server = server
        self._log = log
        self._wall_start = time.monotonic()

    def write_ready(self) -> None:
        v = self._server
        frames, mjpeg = v.camera.frames, v.camera.mjpeg
        info = {
            "pid": os.getpid(),
            "profile": v.profile.name,
            "mavlink": [link.address for link in v.endpoint.links],
            "camera": f"tcp://{frames.host}:{frames.port}" if frames else None,
            "mjpeg": f"http://{mjpeg.host}:{mjpeg.port}/" if mjpeg else None,
            "scene": v.config.camera.scene,
            "lockstep": v.options.lockstep,
            "speedup": v.options.speedup,
            "signing": v.signing.key is not None,
        }
        self._log("SITL ready: " + "  ".join(f"{k}={val}" for k, val in info.items() if k != "pid"))
        if v.options.ready_file is not None:
            tmp = Path(str(v.options.ready_file) + ".tmp")
            tmp.write_text(json.dumps(info))
            tmp.replace(v.options.ready_file)

    def write_records(self, stop_reason: str | None) -> None:
        v = self._server
        v.truth.write({
            "scenario": v.config.scenario,
            "profile": v.profile.name,
            "waypoints_total": len(v.config.mission.waypoints_ne_m),
            "sim_time_s": round(v.autopilot.time_s, 6),
            "wall_time_s": round(time.monotonic() - self._wall_start, 3),
            "stop_reason": stop_reason,
            "lockstep": v.options.lockstep,
            "speedup": v.options.speedup,
            "frames_sent": v.camera.frames_sent,
            "frames_dropped": v.camera.frames_dropped,
            "render_errors": v.camera.render_errors,
            "mavlink_messages_in": v.endpoint.messages_in,
            "mavlink_bad_bytes": v.endpoint.bad_bytes,
            "lockstep_pauses": v.lockstep.pauses,
            "signing": v.signing.record(),
        })
