"""The vision sensor of the companion: frame + attitude in, Measurement out.

:class:`VisionPipeline` chains the edge detector (companion.vision.detector) and the
tracker (companion.vision.tracker) and produces the same
:class:`companion.messages.Measurement` the geometric sensor does: edge bearings
left <= right, clipped flags at the image border, ``wall_relative_heading_rad`` for
walls, and no ranges (a camera has none). The roll and pitch must be the attitude at
the frame's capture time (telemetry interpolated to ``time_s``): the de-rotation is
only as good as that attitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.messages import Measurement
from companion.vision.camera_model import CameraModel
from companion.vision.detector import DetectionParams, EdgeDetector, FrameDetections
from companion.vision.tracker import Tracker


@dataclass(frozen=True)
class FrameOverlay:
    """What one processed frame showed, for drawing (companion.vision.overlay)."""

    time_s: float
    roll_rad: float
    pitch_rad: float
    detections: FrameDetections | None
    """None when the frame had no horizon in view (no measurement)."""
    measurement: Measurement | None


class VisionPipeline:
    """Camera frames -> tracked obstacle bearings (module docstring)."""

    def __init__(self, camera: CameraModel, params: DetectionParams = DetectionParams(),
                 tracker: Tracker | None = None):
        self.camera = camera
        self.detector = EdgeDetector(camera, params)
        self.tracker = tracker if tracker is not None else Tracker()
        self.last_overlay: FrameOverlay | None = None

    def process(self, frame: np.ndarray, time_s: float, roll_rad: float, pitch_rad: float,
                heading_rad: float | None = None) -> Measurement | None:
        """Measure one frame (BGR (H, W, 3) or grey (H, W), uint8) taken at ``time_s``
        with this roll and pitch. None when the horizon is not in view. ``heading_rad``
        (psi at capture, None if unknown) lets the tracker predict where a static
        obstacle's bearings move as the aircraft turns (companion.vision.tracker).

        Raises ValueError for a frame of the wrong size or type, or a non-finite time
        or attitude.
        """
        gray = self._gray(frame)
        if not (math.isfinite(time_s) and math.isfinite(roll_rad) and math.isfinite(pitch_rad)):
            raise ValueError(
                f"vision: time and attitude must be finite, got t={time_s}, roll={roll_rad}, pitch={pitch_rad}"
            )
        found = self.detector.detect(gray, roll_rad, pitch_rad)
        measurement = None
        if found is not None:
            measurement = Measurement(time_s, self.tracker.update(time_s, found.detections, heading_rad))
        self.last_overlay = FrameOverlay(time_s, roll_rad, pitch_rad, found, measurement)
        return measurement

    def _gray(self, frame: np.ndarray) -> np.ndarray:
        w, h = self.camera.width_px, self.camera.height_px
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
            raise ValueError(f"vision: the frame must be a uint8 numpy image, got {type(frame).__name__}"
                             f"{'' if not isinstance(frame, np.ndarray) else ' of ' + str(frame.dtype)}")
        if frame.ndim == 3 and frame.shape[2] == 3:
            gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        elif frame.ndim == 2:
            gray = np.ascontiguousarray(frame)
        else:
            raise ValueError(f"vision: the frame must be BGR (H, W, 3) or grey (H, W), got shape {frame.shape}")
        if gray.shape != (h, w):
            raise ValueError(
                f"vision: the frame is {gray.shape[1]} x {gray.shape[0]} but the camera model is {w} x {h} "
                "(camera.width_px/height_px or the calibration file)"
            )
        return gray
