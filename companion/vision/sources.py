"""Camera sources behind one interface: frames with capture times on the vehicle clock.

:class:`FrameSource` is what the vision code reads from: ``read()`` returns the next
:class:`companion.messages.Frame` (BGR image + capture time), or None once the
stream has ended; ``close()`` releases it. Implementations:

* :class:`VideoCaptureSource`: anything ``cv2.VideoCapture`` opens: a device index
  (``0`` or ``"0"``), a video file, or a stream URL (``rtsp://...``, ``http://...``).
  Capture times come from the caller's ``clock`` (the vehicle clock, for a live
  camera), or else from the stream's own timestamps (a file: frame k at k / fps).
* ``sitl.camera.RendererSource``: the SITL renderer in process (it lives in sitl,
  since companion never imports sitl).
* ``companion.link.frame_stream.FrameStreamSource`` reads the SITL's frame stream
  over TCP (asynchronous, for the companion app).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import cv2
import numpy as np

from companion.messages import Frame


class CameraSourceError(Exception):
    """A camera source could not be opened. ``str()`` is the user-facing message."""


class FrameSource(Protocol):
    def read(self) -> Frame | None:
        """The next frame, or None when the stream has ended."""

    def close(self) -> None:
        """Release the camera; reading after this returns None."""


def parse_capture_spec(spec: int | str) -> int | str:
    """A device index for ``0`` / ``"0"``, else the path or URL unchanged.

    Raises CameraSourceError for an empty or negative spec.
    """
    if isinstance(spec, bool):
        raise CameraSourceError(f"camera {spec!r}: expected a device index, a video file or a URL")
    if isinstance(spec, int):
        if spec < 0:
            raise CameraSourceError(f"camera {spec}: a device index must be >= 0")
        return spec
    text = str(spec).strip()
    if not text:
        raise CameraSourceError("camera: empty source (give a device index, a video file or a URL)")
    if text.isdigit():
        return int(text)
    return text


class VideoCaptureSource:
    """Frames from ``cv2.VideoCapture`` (module docstring)."""

    def __init__(self, spec: int | str, clock: Callable[[], float] | None = None):
        self.spec = parse_capture_spec(spec)
        self._clock = clock
        self._cap: cv2.VideoCapture | None = cv2.VideoCapture(self.spec)
        if not self._cap.isOpened():
            self._cap.release()
            what = f"device {self.spec}" if isinstance(self.spec, int) else repr(self.spec)
            raise CameraSourceError(f"camera {what}: cv2.VideoCapture cannot open it (no such device, "
                                    "file or stream, or no backend for its format)")
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and fps > 0.0 else None
        self._seq = 0

    def read(self) -> Frame | None:
        if self._cap is None:
            return None
        ok, image = self._cap.read()
        if not ok or image is None:
            return None
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        elif image.shape[2] == 4:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
        if self._clock is not None:
            time_s = float(self._clock())
        else:
            pos_ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)
            if pos_ms > 0.0 or self._seq == 0 or self.fps is None:
                time_s = pos_ms / 1000.0
            else:
                time_s = self._seq / self.fps
        frame = Frame(image=np.ascontiguousarray(image), time_s=time_s, seq=self._seq,
                      arrival_monotonic=time.perf_counter())
        self._seq += 1
        return frame

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __enter__(self) -> VideoCaptureSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
