"""The camera of ``sitl serve``: when a frame is taken, rendering it, and where it goes.

Frames are taken every 1 / ``camera.frame_rate_hz`` of vehicle time, rendered
(sitl.camera, imported with OpenCV only once a frame is wanted) only when someone takes
them: the frame stream's client (the companion), or the MJPEG view while watched (at
most :data:`MJPEG_VIEW_FPS` of wall time). A renderer error loses that frame, is
counted, and said for the first :data:`RENDER_ERRORS_SAID`; the vehicle flies on.
"""

from __future__ import annotations

import socket
import time
from typing import TYPE_CHECKING

from companion.config import MissionConfig
from sitl.world import World

if TYPE_CHECKING:
    from sitl.autopilot import SimAutopilot
    from sitl.camera import Renderer
    from sitl.frames import FrameServer, MjpegServer

MJPEG_VIEW_FPS = 15.0
RENDER_ERRORS_SAID = 3


class CameraFeed:
    """The frame server, the MJPEG view and the renderer behind them (either server may be off)."""

    def __init__(self, config: MissionConfig, world: World, autopilot: SimAutopilot,
                 camera_port: int | None, mjpeg_port: int | None, note):
        self._config = config
        self._world = world
        self._autopilot = autopilot
        self._note = note
        self.frames: FrameServer | None = None
        self.mjpeg: MjpegServer | None = None
        self._renderer: Renderer | None = None
        if camera_port is not None or mjpeg_port is not None:
            from sitl import frames  # OpenCV: only with a camera output

            if camera_port is not None:
                self.frames = frames.FrameServer(port=camera_port, log=note)
            if mjpeg_port is not None:
                self.mjpeg = frames.MjpegServer(port=mjpeg_port)
        self._period_s = 1.0 / config.camera.frame_rate_hz
        self._next_s = 0.0
        self._seq = 0
        self._last_view_wall = 0.0
        self.render_errors = 0

    def due(self, t: float) -> bool:
        """A frame is taken at vehicle time ``t`` and someone wants it (advances the frame clock)."""
        if t + 1e-9 < self._next_s:
            return False
        self._next_s += self._period_s
        if self.frames is not None and self.frames.connected:
            return True
        return self.mjpeg is not None and self.mjpeg.watched() and (
            time.monotonic() - self._last_view_wall >= 1.0 / MJPEG_VIEW_FPS)

    def send_frame(self, t: float, lockstep: bool) -> bool:
        """Render the view now and send it; True if the frame stream took it."""
        try:
            image = self._render()
        except Exception as err:  # noqa: BLE001 - a renderer bug must not bring the vehicle down: the frame is lost
            self.render_errors += 1
            if self.render_errors <= RENDER_ERRORS_SAID:
                self._note(f"camera: frame at t={t:.2f} s not rendered ({type(err).__name__}: {err})")
            self._seq += 1
            return False
        sent = False
        if self.frames is not None and self.frames.connected:
            sent = self.frames.send_frame(self._seq, int(round(t * 1e6)), image, lockstep)
        if self.mjpeg is not None and self.mjpeg.watched():
            self._last_view_wall = time.monotonic()
            self.mjpeg.publish(image, f"t={t:7.2f} s  {self._autopilot.mode.name}  #{self._seq}")
        self._seq += 1
        return sent

    def _render(self):
        from sitl.camera import CameraPose, Renderer  # OpenCV only once a frame is wanted

        if self._renderer is None:
            self._renderer = Renderer(self._config.camera, self._config.sensor, self._world)
        s = self._autopilot.snapshot()
        return self._renderer.render(CameraPose(s.north_m, s.east_m, s.altitude_m, s.heading_rad, s.roll_rad,
                                                s.pitch_rad))

    # -- the frame stream's sockets, for the process's select loop ---------------------

    def read_fds(self) -> list[socket.socket]:
        return self.frames.read_fds() if self.frames is not None else []

    def write_fds(self) -> list[socket.socket]:
        return self.frames.write_fds() if self.frames is not None else []

    def handle_readable(self, sock: socket.socket) -> None:
        if self.frames is not None:
            self.frames.handle_readable(sock)

    def handle_writable(self) -> None:
        if self.frames is not None:
            self.frames.handle_writable()

    @property
    def frames_sent(self) -> int:
        return self.frames.frames_sent if self.frames is not None else 0

    @property
    def frames_dropped(self) -> int:
        return self.frames.frames_dropped if self.frames is not None else 0

    def close(self) -> None:
        if self.frames is not None:
            self.frames.close()
        if self.mjpeg is not None:
            self.mjpeg.close()
