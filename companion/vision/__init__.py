"""Vision: camera model, edge detector, tracker and camera sources (no sitl imports)."""

from companion.vision.camera_model import CameraModel, CameraModelError, Intrinsics, load_calibration
from companion.vision.detector import Detection, DetectionParams, EdgeDetector, FrameDetections
from companion.vision.pipeline import FrameOverlay, VisionPipeline
from companion.vision.tracker import Tracker

__all__ = [
    "CameraModel", "CameraModelError", "Detection", "DetectionParams", "EdgeDetector", "FrameDetections",
    "FrameOverlay", "Intrinsics", "Tracker", "VisionPipeline", "load_calibration",
]
