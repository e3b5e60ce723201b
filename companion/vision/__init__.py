"""Vision: camera model, edge detector, tracker and camera sources (no sitl imports)."""

from companion.vision.camera_model import CameraModel, CameraModelError, Intrinsics, load_calibration
from companion.vision.detector import Detection, DetectionParams, EdgeDetector, FrameDetections
from companion.vision.pipeline import FrameOverlay, VisionPipeline
from companion.vision.sources import CameraSourceError, FrameSource, VideoCaptureSource
from companion.vision.tracker import Tracker

__all__ = [
    "CameraModel", "CameraModelError", "CameraSourceError", "Detection", "DetectionParams", "EdgeDetector",
    "FrameDetections", "FrameOverlay", "FrameSource", "Intrinsics", "Tracker", "VideoCaptureSource",
    "VisionPipeline", "load_calibration",
]
