"""The camera model: intrinsics, distortion, and pixel <-> bearing with attitude de-rotation.

Frames (DESIGN.md; written once here for the vision code):

* Body: x forward, y right, z down. NED to body is the 3-2-1 (yaw psi, pitch theta,
  roll phi) rotation, so ``v_body = R_x(phi) R_y(theta) R_z(psi) v_ned`` with the
  passive (frame) rotation matrices below.
* Level: NED turned by the heading only (x forward along the nose's horizontal
  projection, y right, z down). Bearing ``eta = atan2(y, x)`` (positive right of the
  nose, as companion.messages) and elevation ``atan2(-z, hypot(x, y))`` (positive up) are
  measured in this frame, so they do not depend on roll or pitch.
* Camera (strapdown along body x, OpenCV convention): x right (body y), y down
  (body z), z forward (body x). A pinhole projects ``(X, Y, Z)`` to
  ``u = fx X/Z + cx, v = fy Y/Z + cy``; pixel centres are at integer ``(u, v)``, so a
  W-pixel-wide image spans u in [-0.5, W - 0.5].

* Mount: the camera may be tilted up from body x by a fixed mount pitch ``mu``
  (``camera.mount_pitch_deg``): its axes are the body axes turned by ``R_y(mu)``
  (positive up, like the aircraft's pitch), ``v_cam = P^T R_y(mu) v_body``.

De-rotation: a pixel's ray in camera coordinates is turned into the level frame with
the roll and pitch at the frame's capture time and the mount pitch, ``v_level =
(R_y(mu) R_x(phi) R_y(theta))^T P v_cam``. A vertical world line then has one bearing
whatever the attitude: every point (x, y, z) of it has the same atan2(y, x). With roll,
the mount pitch is not simply added to the aircraft's pitch: it turns about the
(rolled) body y axis.

Intrinsics come either from the horizontal field of view and the resolution (square
pixels, principal point at the image centre, no distortion: ``fx = (W/2) / tan(fov/2)``,
``cx = (W - 1)/2``, so the image border is exactly at +-fov/2), or from a calibration file
(:func:`load_calibration`).

Calibration file format: the layout OpenCV's calibration tools write (``cv::FileStorage``
YAML or JSON, e.g. ``opencv/samples/cpp/calibration.cpp``) and ROS ``camera_calibration``
(``ost.yaml``) also uses::

    image_width: 640
    image_height: 480
    camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}

The ``!!opencv-matrix`` tag, the ``dt`` key and a leading ``%YAML:1.0`` line are
accepted; distortion has 4, 5, 8, 12 or 14 coefficients (OpenCV's model); the
distortion entry may be omitted (no distortion). The file is read and its YAML parsed
as a mission file is (``companion.config.read_text``, ``parse_yaml``: the same size,
nesting and error messages). Every problem is a :class:`CameraModelError` naming the file
and the field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from companion.config import BoundedLoader, ConfigError, parse_yaml, read_text

_CAMERA_FROM_BODY_AXES = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""Columns: camera x, y, z expressed in body axes, so ``v_body = P v_cam``."""
_DISTORTION_LENGTHS = (4, 5, 8, 12, 14)


class CameraModelError(ConfigError):
    """A camera model could not be built. ``str()`` is the whole user-facing message.

    A :class:`ConfigError`: the calibration file is part of the mission configuration, so
    every command reports it the same way (one message, exit status 2).
    """


def _r_y(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def body_from_level(roll_rad: float, pitch_rad: float) -> np.ndarray:
    """R_x(phi) R_y(theta): level-frame vector -> body-frame vector (3-2-1, yaw removed)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    r_x = np.array([[1.0, 0.0, 0.0], [0.0, cr, sr], [0.0, -sr, cr]])
    return r_x @ _r_y(pitch_rad)


def mount_from_level(roll_rad: float, pitch_rad: float, mount_pitch_rad: float = 0.0) -> np.ndarray:
    """R_y(mu) R_x(phi) R_y(theta): level-frame vector -> the mounted camera's body-like
    axes (x along the optical axis, y right, z down); module docstring."""
    m = body_from_level(roll_rad, pitch_rad)
    return _r_y(mount_pitch_rad) @ m if mount_pitch_rad != 0.0 else m


def level_from_camera(roll_rad: float, pitch_rad: float, mount_pitch_rad: float = 0.0) -> np.ndarray:
    """Rotation taking a camera-frame ray to the level frame at this roll and pitch, for a
    camera tilted up by ``mount_pitch_rad`` (prefer :meth:`CameraModel.level_from_camera`,
    which knows the camera's mount)."""
    return mount_from_level(roll_rad, pitch_rad, mount_pitch_rad).T @ _CAMERA_FROM_BODY_AXES


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics (pixels) and OpenCV distortion coefficients of one camera."""

    width_px: int
    height_px: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = ()
    """OpenCV order (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]]); () = none."""

    @classmethod
    def from_fov(cls, width_px: int, height_px: int, hfov_rad: float) -> Intrinsics:
        """Square pixels, centred principal point, no distortion (module docstring)."""
        if not (width_px > 0 and height_px > 0):
            raise CameraModelError(f"image size must be positive, got {width_px} x {height_px}")
        if not (0.0 < hfov_rad < math.pi):
            raise CameraModelError(f"horizontal field of view must be in (0, 180) deg, got {math.degrees(hfov_rad):g}")
        f = 0.5 * width_px / math.tan(0.5 * hfov_rad)
        return cls(width_px, height_px, f, f, 0.5 * (width_px - 1), 0.5 * (height_px - 1))

    @classmethod
    def from_config(cls, camera_cfg, sensor_cfg) -> Intrinsics:
        """From ``companion.config.Camera`` (+ ``Sensor.fov_deg``); the calibration file wins."""
        if camera_cfg.calibration_file is not None:
            return load_calibration(camera_cfg.calibration_file, camera_cfg.width_px, camera_cfg.height_px)
        return cls.from_fov(camera_cfg.width_px, camera_cfg.height_px, math.radians(sensor_cfg.fov_deg))

    @property
    def camera_matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return any(k != 0.0 for k in self.distortion)

    def without_distortion(self) -> Intrinsics:
        return Intrinsics(self.width_px, self.height_px, self.fx, self.fy, self.cx, self.cy)


class CameraModel:
    """Pixel <-> bearing for one camera.

    An undistorted camera's normalised coordinates are linear in the pixel position and
    computed exactly. A distorted one has a precomputed ray table: for every pixel
    centre the undistorted normalised coordinates (x/z, y/z) of its ray (from
    cv2.undistortPoints), interpolated bilinearly at sub-pixel positions.
    """

    def __init__(self, intrinsics: Intrinsics, mount_pitch_rad: float = 0.0):
        if not (math.isfinite(mount_pitch_rad) and abs(mount_pitch_rad) < 0.5 * math.pi):
            raise CameraModelError(
                f"camera mount pitch must be finite and within +-90 deg, got {mount_pitch_rad!r} rad")
        self.intrinsics = intrinsics
        self.mount_pitch_rad = float(mount_pitch_rad)
        """Tilt of the optical axis above body x (module docstring), rad."""
        self.ray_x: np.ndarray | None = None
        """Distorted cameras: x/z of each pixel centre's ray, row-major (H * W,); else None."""
        self.ray_y: np.ndarray | None = None
        """As :attr:`ray_x`, for y/z."""
        if intrinsics.has_distortion:
            w, h = intrinsics.width_px, intrinsics.height_px
            us, vs = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            pts = np.stack([us.ravel(), vs.ravel()], axis=1).reshape(-1, 1, 2)
            und = cv2.undistortPoints(pts, intrinsics.camera_matrix, np.asarray(intrinsics.distortion))
            self.ray_x = np.ascontiguousarray(und[:, 0, 0])
            self.ray_y = np.ascontiguousarray(und[:, 0, 1])

    @classmethod
    def from_fov(cls, width_px: int, height_px: int, hfov_rad: float, mount_pitch_rad: float = 0.0) -> CameraModel:
        return cls(Intrinsics.from_fov(width_px, height_px, hfov_rad), mount_pitch_rad)

    @classmethod
    def from_config(cls, camera_cfg, sensor_cfg) -> CameraModel:
        """From ``companion.config.Camera`` (+ ``Sensor.fov_deg``); the calibration file wins.
        The mount pitch is ``camera.mount_pitch_deg``."""
        return cls(Intrinsics.from_config(camera_cfg, sensor_cfg), camera_cfg.mount_pitch_rad)

    @property
    def width_px(self) -> int:
        return self.intrinsics.width_px

    @property
    def height_px(self) -> int:
        return self.intrinsics.height_px

    # ----------------------------------------------------------------- pixel -> ray

    def normalized(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Undistorted normalised coordinates (x/z, y/z) at sub-pixel (u, v).

        Exact for an undistorted camera (anywhere); with distortion, positions are
        clamped to the table's pixel-centre grid [0, W-1] x [0, H-1].
        """
        k = self.intrinsics
        if not k.has_distortion:  # linear in the pixel position: exact
            return (np.asarray(u, dtype=np.float64) - k.cx) / k.fx, (np.asarray(v, dtype=np.float64) - k.cy) / k.fy
        w, h = self.width_px, self.height_px
        u = np.clip(np.asarray(u, dtype=np.float64), 0.0, w - 1.0)
        v = np.clip(np.asarray(v, dtype=np.float64), 0.0, h - 1.0)
        u0 = np.minimum(u.astype(np.int64), w - 2)
        v0 = np.minimum(v.astype(np.int64), h - 2)
        fu, fv = u - u0, v - v0
        i00 = v0 * w + u0
        out = []
        assert self.ray_x is not None and self.ray_y is not None, "a distorted camera has its ray table"
        for flat in (self.ray_x, self.ray_y):
            a, b = flat[i00], flat[i00 + 1]
            c, d = flat[i00 + w], flat[i00 + w + 1]
            top = a + fu * (b - a)
            out.append(top + fv * (c + fu * (d - c) - top))
        return out[0], out[1]

    @property
    def body_from_mount(self) -> np.ndarray:
        """Rotation from the mounted camera's body-like axes back to the body axes."""
        return _r_y(self.mount_pitch_rad).T

    def level_from_camera(self, roll_rad: float, pitch_rad: float) -> np.ndarray:
        """Rotation taking this camera's rays to the level frame at the aircraft's roll and
        pitch (the mount pitch included)."""
        return level_from_camera(roll_rad, pitch_rad, self.mount_pitch_rad)

    def level_rays(self, x_n: np.ndarray, y_n: np.ndarray, roll_rad: float, pitch_rad: float) -> np.ndarray:
        """(N, 3) level-frame rays (not unit) of normalised image points."""
        m = self.level_from_camera(roll_rad, pitch_rad)
        return np.stack([m[i, 0] * x_n + m[i, 1] * y_n + m[i, 2] for i in range(3)], axis=-1)

    def pixel_to_bearing(self, u, v, roll_rad: float, pitch_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """(bearing eta, elevation) in radians of sub-pixel image points, de-rotated."""
        x_n, y_n = self.normalized(u, v)
        return rays_to_bearing(self.level_rays(x_n, y_n, roll_rad, pitch_rad))

    # ----------------------------------------------------------------- ray -> pixel

    def bearing_to_pixel(
        self, eta_rad, elevation_rad, roll_rad: float, pitch_rad: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Image position (with distortion) of level-frame directions; NaN behind the camera."""
        eta = np.asarray(eta_rad, dtype=np.float64)
        el = np.asarray(elevation_rad, dtype=np.float64)
        ce = np.cos(el)
        level = np.stack([ce * np.cos(eta), ce * np.sin(eta), -np.sin(el)], axis=-1)
        cam = level @ self.level_from_camera(roll_rad, pitch_rad)  # row vectors: (M^T v)^T
        return self.project_camera_points(cam)

    def project_camera_points(self, cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels of (N, 3) camera-frame points/directions; NaN where z <= 0."""
        cam = np.asarray(cam, dtype=np.float64)
        z = cam[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.where(z > 0.0, cam[..., 0] / z, np.nan)
            y = np.where(z > 0.0, cam[..., 1] / z, np.nan)
        k = self.intrinsics
        if k.has_distortion:
            x, y = _distort(x, y, k.distortion)
        return k.fx * x + k.cx, k.fy * y + k.cy


def rays_to_bearing(level: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bearing eta = atan2(y, x) and elevation atan2(-z, hypot(x, y)) of level rays."""
    x, y, z = level[..., 0], level[..., 1], level[..., 2]
    return np.arctan2(y, x), np.arctan2(-z, np.hypot(x, y))


def _distort(x: np.ndarray, y: np.ndarray, coeffs: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's distortion model applied to normalised coordinates (cv2.projectPoints)."""
    flat = np.stack([np.ravel(x), np.ravel(y), np.ones(np.size(x))], axis=1)
    finite = np.isfinite(flat).all(axis=1)
    out = np.full((flat.shape[0], 2), np.nan)
    if finite.any():
        pts, _ = cv2.projectPoints(flat[finite].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), np.eye(3),
                                   np.asarray(coeffs))
        out[finite] = pts.reshape(-1, 2)
    return out[:, 0].reshape(np.shape(x)), out[:, 1].reshape(np.shape(y))


# --------------------------------------------------------------------- calibration


class _CalibrationLoader(BoundedLoader):
    """The mission files' loader that also reads OpenCV's ``!!opencv-matrix`` maps as plain mappings."""


_CalibrationLoader.add_constructor(
    "tag:yaml.org,2002:opencv-matrix", lambda loader, node: loader.construct_mapping(node, deep=True)  # type: ignore[arg-type]
)


def _read_matrix(path: Path, data: dict, key: str, shapes: tuple[tuple[int, int], ...]) -> np.ndarray:
    node = data.get(key)
    if not isinstance(node, dict) or not {"rows", "cols", "data"} <= node.keys():
        raise CameraModelError(f"{path}: {key}: expected a matrix {{rows, cols, data}}, got {node!r}")
    rows, cols, values = node["rows"], node["cols"], node["data"]
    if not (isinstance(rows, int) and isinstance(cols, int)) or not isinstance(values, list):
        raise CameraModelError(f"{path}: {key}: rows and cols must be integers and data a list")
    if len(values) != rows * cols:
        raise CameraModelError(f"{path}: {key}: data has {len(values)} values, rows x cols = {rows * cols}")
    try:
        arr = np.array(values, dtype=np.float64).reshape(rows, cols)
    except (TypeError, ValueError):
        raise CameraModelError(f"{path}: {key}: data must be numbers, got {values!r}") from None
    if not np.isfinite(arr).all():
        raise CameraModelError(f"{path}: {key}: data must be finite, got {values!r}")
    if (rows, cols) not in shapes:
        raise CameraModelError(f"{path}: {key}: shape {rows} x {cols} is not one of {shapes}")
    return arr


def _parse_calibration_text(path: Path, text: str) -> object:
    if path.suffix.lower() == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as err:
            raise CameraModelError(f"{path}: line {err.lineno}, column {err.colno}: invalid JSON: {err.msg}") from None
        except RecursionError:  # json's decoder recurses once per nesting level
            raise CameraModelError(f"{path}: invalid JSON: nested too deeply") from None
        except ValueError:  # an integer beyond Python's 4300-digit limit
            raise CameraModelError(f"{path}: invalid JSON: an integer too long to be a number here") from None
    lines = text.splitlines()
    if lines and lines[0].startswith("%YAML"):
        # OpenCV writes "%YAML:1.0", which is not YAML syntax; a comment in its place keeps line numbers true
        text = "\n".join(["#"] + lines[1:])
    return parse_yaml(path, text, _CalibrationLoader, CameraModelError)


def load_calibration(path: Path | str, width_px: int | None = None, height_px: int | None = None) -> Intrinsics:
    """Read an OpenCV/ROS calibration file (module docstring). Raises :class:`CameraModelError`.

    ``width_px``/``height_px``, when given, must match the calibrated image size: a
    calibration is only valid at the resolution it was made at.
    """
    path = Path(path)
    data = _parse_calibration_text(path, read_text(path, "calibration file", CameraModelError))
    if not isinstance(data, dict):
        raise CameraModelError(
            f"{path}: the calibration file must be a mapping with camera_matrix, got {type(data).__name__}"
        )
    for key in ("image_width", "image_height", "camera_matrix"):
        if key not in data:
            raise CameraModelError(f"{path}: {key}: missing")
    w, h = data["image_width"], data["image_height"]
    for key, value in (("image_width", w), ("image_height", h)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 2:
            raise CameraModelError(f"{path}: {key}: must be an integer >= 2, got {value!r}")
    k = _read_matrix(path, data, "camera_matrix", ((3, 3),))
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    if not (fx > 0.0 and fy > 0.0):
        raise CameraModelError(f"{path}: camera_matrix: fx and fy must be positive, got fx={fx:g}, fy={fy:g}")
    if k[1, 0] != 0.0 or k[2, 0] != 0.0 or k[2, 1] != 0.0 or k[2, 2] != 1.0:
        raise CameraModelError(f"{path}: camera_matrix: must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
    if k[0, 1] != 0.0:
        raise CameraModelError(f"{path}: camera_matrix: skew {k[0, 1]:g} is not supported (must be 0)")
    if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
        raise CameraModelError(
            f"{path}: camera_matrix: principal point ({cx:g}, {cy:g}) lies outside the {w} x {h} image"
        )
    distortion: tuple[float, ...] = ()
    if data.get("distortion_coefficients") is not None:
        shapes = tuple((1, n) for n in _DISTORTION_LENGTHS) + tuple((n, 1) for n in _DISTORTION_LENGTHS)
        distortion = tuple(float(x) for x in _read_matrix(path, data, "distortion_coefficients", shapes).ravel())
    if width_px is not None and height_px is not None and (w, h) != (width_px, height_px):
        raise CameraModelError(
            f"{path}: calibrated for {w} x {h} images, but the camera is configured for "
            f"{width_px} x {height_px} (camera.width_px, camera.height_px)"
        )
    return Intrinsics(w, h, float(fx), float(fy), float(cx), float(cy), distortion)
