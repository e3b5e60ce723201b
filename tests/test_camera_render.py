"""The SITL camera renderer (sitl.camera.Renderer): geometry, visibility, effects.

Expected image positions are derived here from the pinhole and the frames of
DESIGN.md, independently of the code: fx = (W/2) / tan(fov/2), cx = (W-1)/2, pixel
centres at integers; a ray (x, y, 1) in camera axes is (1, x, y) in body axes, and a
body vector b is R_y(theta)^T R_x(phi)^T b in the level frame. Edges are located in the
image by pixel coverage: across an anti-aliased step between intensities A and B, the
covered fraction (I - A) / (B - A) of each pixel sums to the edge's distance from the
window's end.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import config as cfg
from sitl.camera import CameraPose, Renderer
from sitl.world import World

W, H, FOV_DEG = 640, 480, 90.0
FX = (W / 2) / math.tan(math.radians(FOV_DEG) / 2)
CX, CY = (W - 1) / 2, (H - 1) / 2
ALT = 50.0


def _renderer(obstacles: list[dict], camera: dict | None = None, sensor: dict | None = None) -> Renderer:
    world = World.from_config(cfg.World.model_validate({"obstacles": obstacles}), ALT)
    return Renderer(cfg.Camera(**(camera or {})), cfg.Sensor(**(sensor or {})), world)


def _gray(img: np.ndarray) -> np.ndarray:
    return img.astype(float) @ np.array([0.114, 0.587, 0.299])


def _pose(roll_deg: float = 0.0, pitch_deg: float = 0.0, heading_deg: float = 0.0, north: float = 0.0,
          east: float = 0.0) -> CameraPose:
    return CameraPose(north, east, ALT, math.radians(heading_deg), math.radians(roll_deg), math.radians(pitch_deg))


def _boundary(profile: np.ndarray, start: int, a: float, b: float) -> float:
    """Position of a step from intensity a (at the window's start) to b (at its end):
    start - 0.5 + number of pixels still at a, counted by coverage."""
    covered_b = np.clip((profile - a) / (b - a), 0.0, 1.0)
    return start - 0.5 + float(np.sum(1.0 - covered_b))


def _column(eta_rad: float) -> float:
    return CX + FX * math.tan(eta_rad)


# ------------------------------------------------------------------ geometry


def test_cylinder_silhouette_columns_match_the_tangent_bearings():
    # GIVEN a thin cylinder 60 m ahead, 1.3 m to the right (a sub-pixel offset)
    rho_n, rho_e, r = 60.0, 1.3, 2.0
    cylinder = {"type": "cylinder", "center_ne_m": [rho_n, rho_e], "radius_m": r, "height_m": 120}
    img = _gray(_renderer([cylinder]).render(_pose()))
    # THEN on a row just above the horizon, its edges lie at the tangent bearings
    # eta -/+ asin(R/rho) (eqs 4-5), to a tenth of a pixel
    rho = math.hypot(rho_n, rho_e)
    eta = math.atan2(rho_e, rho_n)
    left, right = _column(eta - math.asin(r / rho)), _column(eta + math.asin(r / rho))
    row = img[int(CY) - 20]
    sky, body = row[5], row[int(round((left + right) / 2))]
    i0 = int(left) - 4
    assert _boundary(row[i0:i0 + 9], i0, sky, body) == pytest.approx(left, abs=0.1)
    i1 = int(right) - 4
    assert _boundary(row[i1:i1 + 9], i1, body, sky) == pytest.approx(right, abs=0.1)


@pytest.mark.parametrize("pitch_deg", [-10.0, 0.0, 7.0])
def test_pitch_moves_the_horizon_by_fy_tan_pitch(pitch_deg):
    # GIVEN no obstacles, wings level, nose up by pitch
    img = _gray(_renderer([]).render(_pose(pitch_deg=pitch_deg)))
    # THEN at the centre column the sky/ground boundary is at cy + fy tan(pitch)
    # (OpenCV's anti-aliasing places horizontal edges to ~0.3 px, vertical ones to 0.05)
    col = img[:, W // 2]
    expected = CY + FX * math.tan(math.radians(pitch_deg))
    v0 = int(expected) - 4
    assert _boundary(col[v0:v0 + 9], v0, col[5], col[H - 5]) == pytest.approx(expected, abs=0.35)


@pytest.mark.parametrize("roll_deg", [-45.0, 20.0, 40.0])
def test_roll_tilts_the_horizon_strapdown(roll_deg):
    # GIVEN a rolled aircraft (right wing down positive), level pitch
    img = _gray(_renderer([]).render(_pose(roll_deg=roll_deg)))
    # THEN the horizon through the centre has dv = -tan(roll) du
    slope = -math.tan(math.radians(roll_deg))
    sky, ground = img[2, W // 2], img[H - 3, W // 2]
    for du in (-120, 120):
        u = int(round(CX + du))
        expected = CY + slope * (u - CX)
        v0 = int(expected) - 5
        col = img[v0:v0 + 11, u]
        assert _boundary(col, v0, sky, ground) == pytest.approx(expected, abs=0.35)


def test_a_vertical_world_edge_tilts_with_the_roll():
    # GIVEN a tall thin cylinder dead ahead and the aircraft rolled 30 deg right
    roll = 30.0
    img = _gray(_renderer([{"type": "cylinder", "center_ne_m": [60, 0], "radius_m": 2, "height_m": 200}]).render(
        _pose(roll_deg=roll)))
    # THEN its silhouette runs along (sin(roll), cos(roll)) in the image (x right, y
    # down): the world's down vector (0, sin, cos) in camera axes at zero pitch
    centres = []
    for v in (int(CY) - 60, int(CY) + 60):
        dark = np.flatnonzero(img[v] < 80)
        centres.append((v, dark.mean()))
    (v_a, u_a), (v_b, u_b) = centres
    assert math.degrees(math.atan2(u_b - u_a, v_b - v_a)) == pytest.approx(roll, abs=0.5)


def test_wall_is_drawn_up_to_where_it_leaves_the_detection_circle():
    # GIVEN a long wall parallel to the heading, 40 m to the right, detection range 80 m
    d, r_det = 40.0, 80.0
    rend = _renderer([{"type": "wall", "points_ne_m": [[-300, d], [300, d]], "height_m": 120}],
                     sensor={"detection_range_m": r_det})
    img = _gray(rend.render(_pose()))
    # THEN its visible end is the chord end at bearing atan2(d, sqrt(r^2 - d^2)) (30 deg)
    expected = _column(math.atan2(d, math.sqrt(r_det**2 - d**2)))
    row = img[int(CY) - 20]
    u0 = int(expected) - 4
    assert _boundary(row[u0:u0 + 9], u0, row[5], row[W - 5]) == pytest.approx(expected, abs=0.15)


def test_detection_range_limits_visibility_like_the_geometric_sensor():
    # GIVEN cylinders whose nearest surface point is just outside / inside the range
    empty = _renderer([]).render(_pose())
    r_det, radius = 100.0, 5.0
    def at(north_m):
        return _renderer([{"type": "cylinder", "center_ne_m": [north_m, 0], "radius_m": radius}]).render(_pose())

    beyond, inside = at(r_det + radius + 0.5), at(r_det + radius - 0.5)
    # THEN the one beyond is not drawn and the one within is
    assert np.array_equal(beyond, empty)
    assert not np.array_equal(inside, empty)


def test_obstacle_behind_is_not_drawn():
    empty = _renderer([]).render(_pose())
    behind = _renderer([{"type": "cylinder", "center_ne_m": [-30, 0], "radius_m": 5}]).render(_pose())
    assert np.array_equal(behind, empty)


def test_nearer_obstacle_occludes_farther_one():
    # GIVEN a thin near cylinder in front of a wide far one, on the same bearing
    near = {"type": "cylinder", "center_ne_m": [30, 0], "radius_m": 1.0, "height_m": 120}
    far = {"type": "cylinder", "center_ne_m": [90, 0], "radius_m": 12.0, "height_m": 120}
    unseen = {"type": "cylinder", "center_ne_m": [-500, 0], "radius_m": 1.0}  # keeps far's index (shade)
    both = _renderer([near, far]).render(_pose())
    near_only = _renderer([near]).render(_pose())
    far_only = _renderer([unseen, far]).render(_pose())
    row = int(CY) - 30
    # THEN the centre shows the near one, and beside it the far one
    assert np.array_equal(both[row, W // 2], near_only[row, W // 2])
    beside = int(round(_column(math.atan2(6.0, 90.0))))
    assert np.array_equal(both[row, beside], far_only[row, beside])


def test_inside_a_cylinder_the_whole_frame_is_the_obstacle():
    img = _renderer([{"type": "cylinder", "center_ne_m": [1, 0], "radius_m": 5}]).render(_pose())
    assert (img == img[0, 0]).all()


def test_low_cylinder_seen_from_above_shows_its_top_below_the_horizon():
    # GIVEN a cylinder lower than the aircraft flies
    cylinder = {"type": "cylinder", "center_ne_m": [40, 0], "radius_m": 6, "height_m": 30}
    img = _gray(_renderer([cylinder]).render(_pose()))
    # THEN it is drawn entirely below the horizon: its top at depression atan(20/34..46)
    dark = np.flatnonzero(img[:, W // 2] < 90)
    top_row = CY + FX * (ALT - 30) / (40 + 6)  # far rim of the top face, nearest the horizon
    assert dark.min() == pytest.approx(top_row, abs=1.5)


# ------------------------------------------------------------------ effects


def test_same_seed_same_frames_other_seed_other_noise():
    obstacles = [{"type": "cylinder", "center_ne_m": [50, 5], "radius_m": 4}]
    poses = [_pose(roll_deg=5.0 * k) for k in range(3)]
    cam = {"noise_sigma": 3.0, "exposure_jitter": 0.2}
    a = [_renderer(obstacles, cam, {"seed": 4}).render(p) for p in poses]
    b = [_renderer(obstacles, cam, {"seed": 4}).render(p) for p in poses]
    c = [_renderer(obstacles, cam, {"seed": 5}).render(p) for p in poses]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not any(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_noise_has_the_configured_sigma():
    sigma = 4.0
    img = _renderer([], {"noise_sigma": sigma}).render(_pose()).astype(float)
    clean = _renderer([]).render(_pose()).astype(float)
    patch = (img - clean)[20:200, 20:600]  # sky, far from the horizon
    assert patch.std() == pytest.approx(sigma, rel=0.05)
    assert abs(patch.mean()) < 0.1


def test_exposure_gain_scales_brightness():
    dim = _renderer([], {"exposure_gain": 0.5}).render(_pose()).astype(float)
    nominal = _renderer([]).render(_pose()).astype(float)
    assert dim[10, 10] == pytest.approx(0.5 * nominal[10, 10], abs=1.0)
    assert dim[H - 10, 10] == pytest.approx(0.5 * nominal[H - 10, 10], abs=1.0)


def test_blur_spreads_the_horizon():
    sharp = _gray(_renderer([]).render(_pose()))
    blurred = _gray(_renderer([], {"blur_px": 2.0}).render(_pose()))
    step_sharp = np.abs(np.diff(sharp[:, W // 2])).max()
    step_blur = np.abs(np.diff(blurred[:, W // 2])).max()
    # a Gaussian of sigma 2 px spreads a step's largest pixel difference by ~1/(sqrt(2 pi) 2)
    assert step_blur < 0.35 * step_sharp


@pytest.mark.parametrize("bad", [
    dict(north=math.nan), dict(roll_deg=math.inf),
])
def test_non_finite_pose_is_rejected(bad):
    with pytest.raises(ValueError, match="finite"):
        _renderer([]).render(_pose(**bad))


def test_camera_below_ground_is_rejected():
    with pytest.raises(ValueError, match="above the ground"):
        _renderer([]).render(CameraPose(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
