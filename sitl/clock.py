"""The vehicle clock of ``sitl serve``: pacing, lockstep, and when the run ends.

The vehicle clock starts at 0 (time_boot_ms) and advances in ``sim.dt_s`` steps:
paced to the wall clock times N (:class:`Pacer`, ``--speedup N``), or, in lockstep
(:class:`Lockstep`, ``--lockstep``), exactly as the companion allows: the SITL pauses
at every frame it sends and at the time the companion last granted, and goes on when
the companion answers (protocol in companion.link.framing). Lockstep starts paused at
t = 0 until the companion's camera client connects; if that client leaves, the SITL
runs free at N x and says so, and re-engages lockstep when a client connects again.
Free running with ``--hold-until-client``, the clock stays at 0 until a client shows up
(its first MAVLink message, or a camera client); with ``--hold-until-camera``, until a
camera client connects (``sitl fly --no-lockstep``).

The run ends at ``--duration`` or ``sim.after_mission_s`` after the companion's brain
logged the mission complete in its events.log (:class:`RunEnd`,
``--stop-after-mission``), whichever comes first.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from sitl.mav.link import MAV

if TYPE_CHECKING:
    from sitl.frames import FrameServer
    from sitl.mav.endpoint import MavlinkEndpoint

LOCKSTEP_TIMEOUT_S = 10.0
"""Lockstep: a companion that does not answer a SYNC within this long is disconnected."""
TARGET_WAIT_S = 1.0
"""Lockstep: how long to wait for announced SET_ATTITUDE_TARGETs to arrive over UDP."""
LAG_REANCHOR_S = 1.0
"""Free running: more than this far behind the wall clock, the pace starts again from now."""


class Pacer:
    """Free running at ``speedup`` x the wall clock, from an anchor (wall, vehicle time)."""

    def __init__(self, speedup: float, note):
        self.speedup = speedup
        self._note = note
        self._anchor = (time.monotonic(), 0.0)
        self._lag_said = False

    def reanchor(self, t: float) -> None:
        """Vehicle time ``t`` is now."""
        self._anchor = (time.monotonic(), t)

    def wait_s(self, t: float) -> float:
        """Wall seconds until vehicle time ``t`` is due (<= 0: due now; < -LAG_REANCHOR_S: late)."""
        wall0, t0 = self._anchor
        return (t - t0) / self.speedup - (time.monotonic() - wall0)

    def lagging(self, t: float) -> None:
        """The loop fell behind: say so once, and pace from vehicle time ``t`` now."""
        if not self._lag_said:
            self._note(f"running slower than {self.speedup:g}x real time; re-anchoring")
            self._lag_said = True
        self.reanchor(t)


class Host(Protocol):
    """What the clock needs of the process around it."""

    @property
    def stopping(self) -> bool: ...

    @property
    def time_s(self) -> float:
        """The vehicle clock now."""

    def tick(self) -> None:
        """Everything at the vehicle time now, then one step (lockstep pauses inside)."""

    def poll(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for input and handle it (links, the frame stream)."""

    def idle(self) -> None:
        """The wall-clock chores of a waiting vehicle (heartbeat, end of run)."""


def run(host: Host, lockstep: Lockstep, pacer: Pacer, held: Callable[[], bool] = lambda: False) -> None:
    """Step the vehicle until the host stops: as lockstep allows while it is engaged,
    otherwise at the pacer's pace, handling input while it waits; not at all while
    ``held()`` (the clock stays, input is handled, the pace starts when it is released)."""
    pacer.reanchor(host.time_s)
    while not host.stopping:
        if lockstep.engaged():
            host.tick()  # its pauses read the links
            continue
        if held():
            host.poll(0.05)
            host.idle()
            pacer.reanchor(host.time_s)
            continue
        wait_s = pacer.wait_s(host.time_s)
        if wait_s <= 1e-9 / pacer.speedup:
            host.tick()
            if wait_s < -LAG_REANCHOR_S:
                pacer.lagging(host.time_s)
            host.poll(0.0)
        else:
            host.poll(wait_s)
        host.idle()


class Lockstep:
    """The SITL side of the frame server's SYNC / GRANT protocol (companion.link.framing)."""

    def __init__(self, frames: FrameServer | None, endpoint: MavlinkEndpoint, host: Host,
                 send_frame: Callable[[float, bool], bool], note):
        self._frames = frames
        """None: no lockstep."""
        self._endpoint = endpoint
        self._host = host
        self._send_frame = send_frame
        self._note = note
        self.grant_until_s = 0.0
        """The companion needs to act at this vehicle time (its last GRANT)."""
        self._seen_client = False
        self.pauses = 0
        """SYNCs sent so far (each a pause answered or waited for)."""

    def engaged(self) -> bool:
        """Pacing by the companion: its camera client is connected, or none has come yet."""
        return self._frames is not None and (self._frames.connected or not self._seen_client)

    def due(self, t: float, frame_sent: bool) -> bool:
        """Whether to pause at vehicle time ``t`` (before stepping on)."""
        return self._frames is not None and (
            frame_sent or t >= self.grant_until_s - 1e-9 or not self._frames.connected)

    def pause(self, t: float, frame_sent: bool) -> bool:
        """Stay at vehicle time ``t`` until the companion's GRANT. False: the companion is
        gone (the caller runs free) or the process is stopping."""
        frames, host = self._frames, self._host
        assert frames is not None, "pause() without a frame server: see due()"
        connections = frames.connections
        while not frames.connected and not host.stopping:
            host.poll(0.05)
            host.idle()
        if host.stopping:
            return False
        if frames.connections != connections or not self._seen_client:
            self._seen_client = True
            self._note(f"lockstep: companion connected, paused at t={t:.2f} s until it answers each frame")
            if not frame_sent:
                self._send_frame(t, True)
        streams = self._endpoint.streams
        if streams.attitude_sent_s != t:  # the marker: every link's last message stamped t
            autopilot = self._endpoint.autopilot
            self._endpoint.broadcast(self._endpoint.telemetry.build(MAV.MAVLINK_MSG_ID_ATTITUDE,
                                                                    autopilot.snapshot()))
        frames.send_sync(int(round(t * 1e6)))
        self.pauses += 1
        deadline = time.monotonic() + LOCKSTEP_TIMEOUT_S
        while not frames.grants and frames.connected and not host.stopping:
            if time.monotonic() > deadline:
                frames.drop(f"no GRANT within {LOCKSTEP_TIMEOUT_S:g} s of SYNC at t={t:.2f} s")
                break
            host.poll(0.05)
            host.idle()
        if not frames.grants:
            return False
        until_us, targets_sent = frames.grants.popleft()
        self._wait_for_targets(targets_sent)
        self.grant_until_s = until_us * 1e-6
        return True

    def _wait_for_targets(self, targets_sent: int) -> None:
        """The SET_ATTITUDE_TARGETs the GRANT announces are in flight over UDP: let them land."""
        targets = self._endpoint.targets
        deadline = time.monotonic() + TARGET_WAIT_S
        while targets.received < targets_sent and time.monotonic() < deadline:
            self._host.poll(0.002)
        if targets.received < targets_sent:
            self._note(f"lockstep: {targets_sent - targets.received} announced SET_ATTITUDE_TARGET never arrived")
            targets.received = targets_sent


class RunEnd:
    """When the run ends, on the vehicle clock: at ``duration_s`` (None: never by itself),
    or ``after_mission_s`` after the companion's brain logged the mission complete in
    ``events_log`` (None: not watched), whichever is first."""

    def __init__(self, duration_s: float | None, after_mission_s: float, events_log: Path | None, note):
        self.end_s = duration_s
        self._after_mission_s = after_mission_s
        self._watch = CompanionMissionWatch(events_log)
        self._note = note

    def reached(self, t: float) -> bool:
        return self.end_s is not None and t >= self.end_s - 1e-9

    def poll(self, t: float) -> None:
        """Look for the companion's event (cheap: the watch reads the file at most every 0.1 s)."""
        if self.end_s is not None and self.end_s <= t:
            return
        done_s = self._watch.poll()
        if done_s is not None:
            self._note(f"companion: mission complete at t={done_s:.2f} s: the run ends "
                       f"{self._after_mission_s:g} s after it")
            end = done_s + self._after_mission_s
            self.end_s = end if self.end_s is None else min(self.end_s, end)


class CompanionMissionWatch:
    """Reads a companion's events.log as it grows (``sitl fly``: the two processes share
    a disk) for its brain's "mission complete" event, so that the run ends only after the
    brain, not only truth, has sequenced the last waypoint."""

    EVENT = "brain: mission complete"
    """How companion.app logs the brain's event (companion.navigation says the rest)."""
    PERIOD_S = 0.1
    """Wall-clock time between reads of the file (the run loop asks far more often)."""

    def __init__(self, path: Path | None):
        self._path = path
        self._next_read = 0.0
        self._offset = 0
        self._partial = ""
        self._done_s: float | None = None

    def poll(self) -> float | None:
        """The vehicle time of the event, returned once: by the first call that finds it
        in the file; None before and after."""
        if self._done_s is not None or self._path is None or time.monotonic() < self._next_read:
            return None
        self._next_read = time.monotonic() + self.PERIOD_S
        try:
            with self._path.open("rb") as f:
                f.seek(self._offset)
                data = f.read(1 << 20)
        except OSError:
            return None
        self._offset += len(data)
        *lines, self._partial = (self._partial + data.decode("utf-8", "replace")).split("\n")
        for line in lines:
            stamp, _, text = line.strip().partition("  ")
            if text.startswith(self.EVENT):
                try:
                    self._done_s = float(stamp)
                except ValueError:
                    continue
                break
        return self._done_s
