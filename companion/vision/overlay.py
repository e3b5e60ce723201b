"""Drawing what the vision pipeline saw onto its frame (for camera.mp4 and debugging).

Bearings are drawn as the images of vertical world lines (they tilt with the roll),
so an overlay line lies on the obstacle edge it measured. Colours (BGR): Canny edges
yellow, cylinder edges green, wall ends orange (dashed where clipped by the image
border), the horizon white, the desired bearing eta_d magenta, the guided edge
eta_hat cyan.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from companion.messages import ObstacleKind
from companion.vision.camera_model import CameraModel
from companion.vision.pipeline import FrameOverlay

EDGE_BGR = (0, 220, 255)
CYLINDER_BGR = (60, 220, 60)
WALL_BGR = (0, 140, 255)
HORIZON_BGR = (255, 255, 255)
ETA_D_BGR = (255, 0, 255)
ETA_HAT_BGR = (255, 255, 0)
_ELEVATIONS = np.radians(np.linspace(-35.0, 35.0, 15))


def _vertical_line(camera: CameraModel, eta_rad: float, roll: float, pitch: float) -> np.ndarray:
    u, v = camera.bearing_to_pixel(np.full_like(_ELEVATIONS, eta_rad), _ELEVATIONS, roll, pitch)
    ok = np.isfinite(u) & np.isfinite(v)
    return np.stack([u[ok], v[ok]], axis=1)


def _polyline(img: np.ndarray, pts: np.ndarray, colour, thickness: int = 1, dashed: bool = False) -> None:
    if len(pts) < 2:
        return
    p = np.rint(pts * 16.0).astype(np.int32)
    if not dashed:
        cv2.polylines(img, [p], False, colour, thickness, cv2.LINE_AA, 4)
        return
    for a, b in zip(p[:-1:2], p[1::2], strict=True):
        cv2.line(img, tuple(int(c) for c in a), tuple(int(c) for c in b), colour, thickness, cv2.LINE_AA, 4)


def draw_overlay(frame_bgr: np.ndarray, camera: CameraModel, overlay: FrameOverlay | None, *,
                 mode: str | None = None, eta_d_rad: float | None = None, eta_hat_rad: float | None = None,
                 target_id: int | None = None) -> np.ndarray:
    """A copy of the frame with the overlay drawn on it (module docstring)."""
    img = frame_bgr.copy()
    if overlay is None:
        return img
    roll, pitch = overlay.roll_rad, overlay.pitch_rad
    found = overlay.detections
    if found is not None:
        # Paint the edge pixels: copy a plain-colour image through the edge mask (a
        # numpy boolean assignment is ten times slower).
        paint = np.repeat(np.array([[EDGE_BGR]], dtype=np.uint8), img.shape[1], axis=1)
        cv2.copyTo(np.repeat(paint, img.shape[0], axis=0), found.edges, img)
        lo, hi = found.horizon_bearings_rad
        etas = np.linspace(lo, hi, 32)
        u, v = camera.bearing_to_pixel(etas, np.zeros_like(etas), roll, pitch)
        _polyline(img, np.stack([u, v], axis=1), HORIZON_BGR)
    m = overlay.measurement
    if m is not None:
        for ob in m.obstacles:
            colour = WALL_BGR if ob.kind is ObstacleKind.WALL else CYLINDER_BGR
            thick = 3 if ob.track_id == target_id else 2
            for eta, clipped in ((ob.left_bearing_rad, ob.left_clipped), (ob.right_bearing_rad, ob.right_clipped)):
                _polyline(img, _vertical_line(camera, eta, roll, pitch), colour, thick, dashed=clipped)
            label = f"{ob.track_id} {ob.kind.value}"
            if ob.wall_relative_heading_rad is not None:
                label += f" {math.degrees(ob.wall_relative_heading_rad):+.1f}deg"
            mid = 0.5 * (ob.left_bearing_rad + ob.right_bearing_rad)
            u, v = camera.bearing_to_pixel(np.array([mid]), np.array([math.radians(12.0)]), roll, pitch)
            if np.isfinite(u[0]) and np.isfinite(v[0]):
                cv2.putText(img, label, (int(u[0]) - 30, int(v[0])), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1,
                            cv2.LINE_AA)
    for marker, marker_bgr in ((eta_d_rad, ETA_D_BGR), (eta_hat_rad, ETA_HAT_BGR)):
        if marker is not None and math.isfinite(marker):
            _polyline(img, _vertical_line(camera, marker, roll, pitch), marker_bgr, 1, dashed=marker_bgr == ETA_D_BGR)
    text = f"t={overlay.time_s:7.2f}s roll={math.degrees(roll):+5.1f}"
    if mode is not None:
        text += f"  {mode}"
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
    cv2.rectangle(img, (4, 4), (12 + tw, 12 + th), (0, 0, 0), -1)
    cv2.putText(img, text, (8, 8 + th), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return img
