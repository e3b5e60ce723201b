"""The companion's camera model: intrinsics, pixel <-> bearing de-rotation, calibration files.

Expected values come from the pinhole and the frames of DESIGN.md, written out here
independently: camera x right / y down / z forward = body y / z / x; a level-frame vector
l becomes R_x(phi) R_y(theta) l in body axes (3-2-1 Euler angles, yaw removed).
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from companion import config as cfg
from companion.vision import CameraModel, CameraModelError, load_calibration

W, H = 640, 480


def _rx(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[1, 0, 0], [0, c, s], [0, -s, c]])


def _ry(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])


def _level_to_pixel(level_pts, roll, pitch, fx, fy, cx, cy):
    body = level_pts @ (_rx(roll) @ _ry(pitch)).T
    x, y, z = body[:, 1], body[:, 2], body[:, 0]  # camera axes
    return fx * x / z + cx, fy * y / z + cy


def test_intrinsics_from_fov_put_the_image_border_at_half_the_fov():
    # GIVEN a 90 deg horizontal FOV at 640 x 480
    cam = CameraModel.from_fov(W, H, math.radians(90.0))
    k = cam.intrinsics
    # THEN fx = (W/2) / tan(45 deg) = 320, square pixels, centre at ((W-1)/2, (H-1)/2)
    assert (k.fx, k.fy, k.cx, k.cy) == pytest.approx((320.0, 320.0, 319.5, 239.5))
    # AND the outer edge of the last pixel column (u = W - 0.5) is at +45 deg
    eta, el = cam.pixel_to_bearing(np.array([W - 0.5]), np.array([k.cy]), 0.0, 0.0)
    assert math.degrees(eta[0]) == pytest.approx(45.0, abs=1e-9)
    assert el[0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("roll_deg,pitch_deg", [(0, 0), (30, 0), (-45, 10), (20, -10)])
def test_centre_pixel_looks_along_the_nose(roll_deg, pitch_deg):
    # GIVEN the optical axis along body x: roll turns the image about it
    cam = CameraModel.from_fov(W, H, math.radians(90.0))
    k = cam.intrinsics
    eta, el = cam.pixel_to_bearing(np.array([k.cx]), np.array([k.cy]), math.radians(roll_deg), math.radians(pitch_deg))
    # THEN the centre pixel has bearing 0 and elevation = pitch
    assert eta[0] == pytest.approx(0.0, abs=1e-12)
    assert math.degrees(el[0]) == pytest.approx(pitch_deg, abs=1e-9)


@pytest.mark.parametrize("roll_deg,pitch_deg", [(0, 0), (45, 0), (-45, 10), (30, -10), (-10, 7)])
def test_a_vertical_world_line_has_one_bearing_after_derotation(roll_deg, pitch_deg):
    # GIVEN points of a vertical line 30 m ahead, 10 m right, from 20 m above to 40 m below
    cam = CameraModel.from_fov(W, H, math.radians(90.0))
    k = cam.intrinsics
    z = np.linspace(-20.0, 40.0, 25)
    pts = np.stack([np.full_like(z, 30.0), np.full_like(z, 10.0), z], axis=1)
    roll, pitch = math.radians(roll_deg), math.radians(pitch_deg)
    u, v = _level_to_pixel(pts, roll, pitch, k.fx, k.fy, k.cx, k.cy)
    inside = (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
    assert inside.sum() >= 5
    # WHEN de-rotated with the same attitude
    eta, el = cam.pixel_to_bearing(u[inside], v[inside], roll, pitch)
    # THEN every pixel has the bearing atan2(10, 30), and elevation atan2(-z, hypot)
    assert np.allclose(eta, math.atan2(10.0, 30.0), atol=1e-9)
    assert np.allclose(el, np.arctan2(-z[inside], math.hypot(30.0, 10.0)), atol=1e-9)


def test_bearing_to_pixel_inverts_pixel_to_bearing_and_is_nan_behind():
    cam = CameraModel.from_fov(W, H, math.radians(90.0))
    roll, pitch = math.radians(-33.0), math.radians(6.0)
    u = np.array([10.0, 320.25, 600.5])
    v = np.array([20.0, 240.75, 470.0])
    eta, el = cam.pixel_to_bearing(u, v, roll, pitch)
    u2, v2 = cam.bearing_to_pixel(eta, el, roll, pitch)
    assert np.allclose(u2, u, atol=1e-9) and np.allclose(v2, v, atol=1e-9)
    ub, vb = cam.bearing_to_pixel(np.array([math.pi]), np.array([0.0]), 0.0, 0.0)
    assert np.isnan(ub[0]) and np.isnan(vb[0])


def test_fov_out_of_range_is_rejected():
    with pytest.raises(CameraModelError, match="field of view"):
        CameraModel.from_fov(W, H, math.radians(180.0))


# ------------------------------------------------------------------ calibration files

K = np.array([[500.0, 0.0, 322.0], [0.0, 505.0, 241.0], [0.0, 0.0, 1.0]])
D = np.array([-0.21, 0.05, 0.001, -0.0005, 0.0])


def _write_opencv(path, k=K, d=D, w=W, h=H):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", w)
    fs.write("image_height", h)
    fs.write("camera_matrix", k)
    fs.write("distortion_coefficients", d.reshape(-1, 1))
    fs.release()


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_opencv_calibration_files_load(tmp_path, suffix):
    # GIVEN a calibration written by OpenCV's FileStorage (YAML or JSON)
    path = tmp_path / f"cam{suffix}"
    _write_opencv(path)
    k = load_calibration(path, W, H)
    assert (k.fx, k.fy, k.cx, k.cy) == (500.0, 505.0, 322.0, 241.0)
    assert k.distortion == pytest.approx(tuple(D))


def test_ros_camera_info_yaml_and_legacy_header_load(tmp_path):
    path = tmp_path / "ost.yaml"
    path.write_text(
        "%YAML:1.0\n"
        "image_width: 640\nimage_height: 480\ncamera_name: narrow_stereo\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 322, 0, 505, 241, 0, 0, 1]\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.21, 0.05, 0.001, -0.0005, 0.0]\n"
    )
    k = load_calibration(path)
    assert (k.width_px, k.height_px, k.fx, k.cy) == (640, 480, 500.0, 241.0)
    assert len(k.distortion) == 5


def test_distorted_camera_round_trips_and_matches_opencv(tmp_path):
    # GIVEN a camera with radial and tangential distortion
    path = tmp_path / "cam.yaml"
    _write_opencv(path)
    cam = CameraModel(load_calibration(path))
    # WHEN a direction is projected (OpenCV's distortion model) and read back
    pts = np.array([[0.1, -0.05, 1.0], [-0.4, 0.3, 1.0], [0.5, 0.35, 1.0]])
    ref, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    u, v = cam.project_camera_points(pts)
    assert np.allclose(np.stack([u, v], axis=1), ref.reshape(-1, 2), atol=1e-6)
    x_n, y_n = cam.normalized(u, v)
    # THEN the ray table (cv2.undistortPoints, interpolated) recovers the direction
    assert np.allclose(x_n, pts[:, 0], atol=2e-4) and np.allclose(y_n, pts[:, 1], atol=2e-4)


@pytest.mark.parametrize("text,match", [
    ("camera_matrix: [1, 2\n  x: ]]", "invalid YAML"),
    ("- just\n- a list\n", "must be a mapping"),
    ("image_width: 640\nimage_height: 480\n", "camera_matrix: missing"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 2, cols: 2, data: [1, 0, 0, 1]}\n", "shape 2 x 2"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [1, 0, 0]}\n", "has 3 values"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [-5, 0, 320, 0, 5, 240, 0, 0, 1]}\n",
     "fx and fy must be positive"),
    ("image_width: 640\nimage_height: 480\n"
     "camera_matrix: {rows: 3, cols: 3, data: [5, 0, 320, 0, 5, 240, 0, 0, .nan]}\n",
     "finite"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [5, 0, 900, 0, 5, 240, 0, 0, 1]}\n",
     "principal point"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [5, 0, 320, 0, 5, 240, 0, 0, 1]}\n"
     "distortion_coefficients: {rows: 1, cols: 3, data: [0, 0, 0]}\n", "distortion_coefficients: shape 1 x 3"),
    ("image_width: six\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [5, 0, 320, 0, 5, 240, 0, 0, 1]}\n",
     "image_width: must be an integer"),
])
def test_bad_calibration_files_give_specific_errors(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(CameraModelError, match=match) as err:
        load_calibration(path)
    assert str(path) in str(err.value)


def test_bad_json_and_missing_file(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"image_width": 640})[:-3])
    with pytest.raises(CameraModelError, match="invalid JSON"):
        load_calibration(path)
    with pytest.raises(CameraModelError, match="no such calibration file"):
        load_calibration(tmp_path / "nope.yaml")


def test_calibration_for_another_resolution_is_rejected_via_the_config(tmp_path):
    # GIVEN a 1280 x 960 calibration and a camera configured for 640 x 480
    path = tmp_path / "cam.yaml"
    _write_opencv(path, w=1280, h=960)
    camera = cfg.Camera(calibration_file=path)
    with pytest.raises(CameraModelError, match="calibrated for 1280 x 960"):
        CameraModel.from_config(camera, cfg.Sensor())


# ------------------------------------------------------------------ mount pitch


def _level_to_pixel_mounted(level_pts, roll, pitch, mount, fx, fy, cx, cy):
    """As _level_to_pixel, the camera tilted up from body x by ``mount`` about body y:
    camera-body axes R_y(mount) R_x(roll) R_y(pitch) l."""
    body = level_pts @ (_ry(mount) @ _rx(roll) @ _ry(pitch)).T
    x, y, z = body[:, 1], body[:, 2], body[:, 0]
    return fx * x / z + cx, fy * y / z + cy


@pytest.mark.parametrize("roll_deg,pitch_deg,mount_deg", [(0, 0, 10), (0, 5, -20), (30, 0, 15), (-40, 8, 25)])
def test_a_pixel_on_the_true_horizon_is_at_elevation_0_with_a_mount_pitch(roll_deg, pitch_deg, mount_deg):
    # GIVEN a camera tilted up by the mount pitch, the aircraft rolled and pitched
    roll, pitch, mount = (math.radians(a) for a in (roll_deg, pitch_deg, mount_deg))
    cam = CameraModel.from_fov(W, H, math.radians(90.0), mount_pitch_rad=mount)
    k = cam.intrinsics
    # AND the true horizon in the image: level directions at elevation 0, projected by
    # the mounted strapdown camera (written out independently above)
    etas = np.radians(np.array([-30.0, -10.0, 0.0, 12.0, 35.0]))
    level = np.stack([np.cos(etas), np.sin(etas), np.zeros_like(etas)], axis=1)
    u, v = _level_to_pixel_mounted(level, roll, pitch, mount, k.fx, k.fy, k.cx, k.cy)
    # WHEN those pixels are de-rotated with the attitude (the model knows its mount)
    eta, el = cam.pixel_to_bearing(u, v, roll, pitch)
    # THEN each is at elevation 0 and at its bearing
    assert el == pytest.approx(np.zeros_like(etas), abs=1e-9)
    assert eta == pytest.approx(etas, abs=1e-9)
    # AND without the mount the same pixels would be read off the horizon (the mount matters)
    _, el_unmounted = CameraModel.from_fov(W, H, math.radians(90.0)).pixel_to_bearing(u, v, roll, pitch)
    assert np.abs(el_unmounted).max() > math.radians(abs(mount_deg)) * 0.5
    # AND bearing_to_pixel is the inverse
    u2, v2 = cam.bearing_to_pixel(etas, np.zeros_like(etas), roll, pitch)
    assert u2 == pytest.approx(u, abs=1e-6) and v2 == pytest.approx(v, abs=1e-6)


def test_level_camera_with_a_mount_pitch_puts_the_horizon_at_cy_plus_fy_tan_mount():
    # GIVEN wings level, pitch 0, a camera mounted 12 deg nose-up
    mount = math.radians(12.0)
    cam = CameraModel.from_config(cfg.Camera(mount_pitch_deg=12.0), cfg.Sensor())
    assert cam.mount_pitch_rad == pytest.approx(mount)
    k = cam.intrinsics
    # THEN the horizon row at the centre column is cy + fy tan(mount) (below the centre)
    _, el = cam.pixel_to_bearing(np.array([k.cx]), np.array([k.cy + k.fy * math.tan(mount)]), 0.0, 0.0)
    assert el[0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("bad", [math.nan, math.radians(95.0)])
def test_an_impossible_mount_pitch_is_a_clear_error(bad):
    with pytest.raises(CameraModelError, match="mount pitch"):
        CameraModel.from_fov(W, H, math.radians(90.0), mount_pitch_rad=bad)
