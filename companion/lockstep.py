"""The SITL's lockstep, as the companion keeps it: SYNC records in, GRANT records out.

The SITL pauses at each frame and at each control tick the companion asks for (a SYNC
record on the frame stream, companion.link.frame_stream); the companion waits for the
telemetry the SYNC names (stamped at the pause, or older through a delaying link),
handles what frames it can, takes its control step and answers with a GRANT up to its
next tick (:class:`Pace`). Without SYNC records the camera runs free.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable

from companion.alignment import FrameAligner
from companion.link.base import VehicleLink
from companion.link.frame_stream import Sync

SYNC_TELEMETRY_WAIT_S = 2.0
"""How long a pause waits for the telemetry stamped at its time (wall), s."""


class Pace:
    """Whether the SITL runs in lockstep with this companion, and its pauses.

    Known once a SYNC came (lockstep) or a second frame without one (free-running);
    until then frames wait and control is not taken, so a lockstep run is the same
    every time. In lockstep, vehicle time *now* is the pause's time, and each pause is
    acted on and answered (GRANT) once, by :meth:`hold` itself: no other task is woken
    for it (a pause comes at every control tick, 100 per simulated second).
    """

    def __init__(self, link: VehicleLink, camera, frames: FrameAligner, event: Callable[[str], None]) -> None:
        self._link = link
        self._camera = camera
        self._frames = frames
        self._event = event
        self.known = False
        self.lockstep = False

    def on_frame(self, frames: int) -> None:
        if frames >= 2:
            self.known = True  # a second frame without a SYNC: the camera runs free (unless a SYNC came)

    def on_sync(self) -> bool:
        """A SYNC came (the pause starts once its telemetry is in: :meth:`hold`); True
        for the first (the run is in lockstep)."""
        first = not self.lockstep
        self.known = self.lockstep = True
        return first

    async def hold(self, sync: Sync, act: Callable[[float], Awaitable[tuple[float | None, float]]]) -> None:
        """A SYNC record: wait for the pause's telemetry, handle the frames it brackets,
        ``act`` at the pause's time (the control step; it returns the next control tick,
        None: at once, and the control period) and answer with a GRANT up to that tick."""
        if self.on_sync():
            self._event(f"lockstep: the SITL waits for this companion (paused at t={sync.time_s:.2f} s)")
        self._link.catch_up()  # the pause's telemetry came before its SYNC
        if not await self._link.telemetry.wait_time(sync.telemetry_s, SYNC_TELEMETRY_WAIT_S):
            self._event(f"lockstep: telemetry for t={sync.telemetry_s:.2f} s did not arrive; acting on what there is")
        self._frames.drain(sync.time_s)
        tick_s, period_s = await act(sync.time_s)
        await self.answer(sync.time_s, tick_s, period_s)

    async def answer(self, now_s: float, tick_s: float | None, period_s: float) -> None:
        """GRANT the paused SITL up to the next control tick ``tick_s`` (None: one
        ``period_s`` on)."""
        until = tick_s if tick_s is not None else now_s + period_s
        await self._camera.grant(max(until, now_s + 1e-6), self._link.targets_sent)
