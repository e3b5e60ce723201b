"""The edge detector and vision pipeline on rendered frames (companion.vision).

Frames come from the SITL renderer; every expected bearing is computed here from the
scene's geometry (eqs (4)-(5) for cylinders, the chord end on the detection circle for
walls), never from the pipeline.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import config as cfg
from companion.messages import ObstacleKind
from companion.vision import CameraModel, DetectionParams, Intrinsics, VisionPipeline
from sitl.camera import CameraPose, Renderer
from sitl.world import World

ALT = 50.0
DEG = math.pi / 180.0


def _frame(obstacles, roll_deg=0.0, pitch_deg=0.0, heading_deg=0.0, camera=None, sensor=None):
    world = World.from_config(cfg.World.model_validate({"obstacles": obstacles}), ALT)
    renderer = Renderer(cfg.Camera(**(camera or {})), cfg.Sensor(**(sensor or {})), world)
    return renderer.render(CameraPose(0.0, 0.0, ALT, heading_deg * DEG, roll_deg * DEG, pitch_deg * DEG))


def _pipeline() -> VisionPipeline:
    return VisionPipeline(CameraModel.from_config(cfg.Camera(), cfg.Sensor()))


def _measure(obstacles, roll_deg=0.0, pitch_deg=0.0, **kw):
    img = _frame(obstacles, roll_deg, pitch_deg, **kw)
    return _pipeline().process(img, 12.5, roll_deg * DEG, pitch_deg * DEG)


def _tangents(north, east, radius):
    rho, eta = math.hypot(north, east), math.atan2(east, north)
    half = math.asin(radius / rho)
    return eta - half, eta + half


@pytest.mark.parametrize("roll_deg,pitch_deg", [(0, 0), (45, 0), (-45, 10), (30, -10), (-15, 5)])
def test_cylinder_edges_at_the_tangent_bearings_whatever_the_attitude(roll_deg, pitch_deg):
    # GIVEN a 6 m cylinder 70 m out at 12 deg right
    n, e, r = 70 * math.cos(12 * DEG), 70 * math.sin(12 * DEG), 6.0
    m = _measure([{"type": "cylinder", "center_ne_m": [n, e], "radius_m": r, "height_m": 120}], roll_deg, pitch_deg)
    # THEN one cylinder, its edges at eta -/+ asin(R/rho) to 0.05 deg, no ranges
    assert m.time_s == 12.5
    (ob,) = m.obstacles
    left, right = _tangents(n, e, r)
    assert ob.kind is ObstacleKind.CYLINDER
    assert ob.left_bearing_rad == pytest.approx(left, abs=0.05 * DEG)
    assert ob.right_bearing_rad == pytest.approx(right, abs=0.05 * DEG)
    assert not (ob.left_clipped or ob.right_clipped)
    assert ob.left_range_m is None and ob.right_range_m is None and ob.wall_relative_heading_rad is None


@pytest.mark.parametrize("wall_dir_deg,roll_deg", [(60.0, 0.0), (30.0, 25.0), (100.0, -35.0), (150.0, 10.0)])
def test_wall_end_and_relative_heading(wall_dir_deg, roll_deg):
    # GIVEN a straight wall whose near end is 70 m out at 15 deg left, running 25 m on
    # at psi_w (aircraft heading 0), 90 m tall: its top and foot are in view
    end = np.array([70 * math.cos(-15 * DEG), 70 * math.sin(-15 * DEG)])
    d = np.array([math.cos(wall_dir_deg * DEG), math.sin(wall_dir_deg * DEG)])
    far = end + 25.0 * d
    m = _measure([{"type": "wall", "points_ne_m": [end.tolist(), far.tolist()], "height_m": 90}], roll_deg)
    (ob,) = m.obstacles
    # THEN a wall; its ends' bearings; psi - psi_w (mod pi) from the vanishing point
    bearings = sorted([math.atan2(end[1], end[0]), math.atan2(far[1], far[0])])
    assert ob.kind is ObstacleKind.WALL
    assert ob.left_bearing_rad == pytest.approx(bearings[0], abs=0.05 * DEG)
    assert ob.right_bearing_rad == pytest.approx(bearings[1], abs=0.05 * DEG)
    expected = math.remainder(-wall_dir_deg * DEG, math.pi)
    assert math.remainder(ob.wall_relative_heading_rad - expected, math.pi) == pytest.approx(0.0, abs=1.0 * DEG)
    assert -math.pi / 2 < ob.wall_relative_heading_rad <= math.pi / 2


def test_wall_beyond_the_border_is_clipped_and_its_visible_end_is_the_detection_circle():
    # GIVEN a long 80 m wall parallel to the heading 40 m to the left, detection range 100 m
    d, r_det = 40.0, 100.0
    m = _measure([{"type": "wall", "points_ne_m": [[-300, -d], [300, -d]], "height_m": 80}],
                 sensor={"detection_range_m": r_det})
    (ob,) = m.obstacles
    # THEN it runs off the left border (clipped, bearing near -45 deg) and ends where it
    # leaves the detection circle: -atan2(d, sqrt(r^2 - d^2)) = -23.6 deg
    assert ob.left_clipped and not ob.right_clipped
    assert ob.left_bearing_rad < -44.0 * DEG
    assert ob.right_bearing_rad == pytest.approx(-math.atan2(d, math.sqrt(r_det**2 - d**2)), abs=0.05 * DEG)
    assert ob.kind is ObstacleKind.WALL
    assert ob.wall_relative_heading_rad == pytest.approx(0.0, abs=1.0 * DEG)


def test_obstacles_are_reported_left_to_right_with_left_le_right():
    obstacles = [
        {"type": "cylinder", "center_ne_m": [60, 20], "radius_m": 3},
        {"type": "cylinder", "center_ne_m": [80, -30], "radius_m": 5},
    ]
    m = _measure(obstacles, roll_deg=10.0)
    assert len(m.obstacles) == 2
    assert m.obstacles[0].left_bearing_rad < m.obstacles[1].left_bearing_rad
    assert all(ob.left_bearing_rad <= ob.right_bearing_rad for ob in m.obstacles)
    assert len({ob.track_id for ob in m.obstacles}) == 2


def test_overlapping_obstacles_of_like_shade_give_their_outer_edges():
    # GIVEN a 1.5 m cylinder 30 m ahead in front of a 15 m one 90 m ahead, both dark:
    # the occlusion boundary between them has too little contrast for an edge
    near, far = (30.0, 0.0, 1.5), (90.0, 3.0, 15.0)
    m = _measure([{"type": "cylinder", "center_ne_m": [n, e], "radius_m": r} for n, e, r in (near, far)])
    # THEN one extent, bounded by the outer silhouette edges (here the far one's)
    (ob,) = m.obstacles
    left, right = _tangents(*far)
    assert ob.left_bearing_rad == pytest.approx(left, abs=0.05 * DEG)
    assert ob.right_bearing_rad == pytest.approx(right, abs=0.05 * DEG)


def test_obstacle_lower_than_the_aircraft_is_not_reported():
    # GIVEN a 30 m cylinder (flown over at 50 m) and a collidable one
    m = _measure([{"type": "cylinder", "center_ne_m": [40, -5], "radius_m": 6, "height_m": 30},
                  {"type": "cylinder", "center_ne_m": [60, 25], "radius_m": 4, "height_m": 90}])
    (ob,) = m.obstacles
    assert ob.left_bearing_rad == pytest.approx(_tangents(60, 25, 4)[0], abs=0.05 * DEG)


@pytest.mark.parametrize("roll_deg,pitch_deg,camera", [
    (0, 0, {}), (40, -8, {"noise_sigma": 3.0}), (-30, 9, {"noise_sigma": 3.0, "blur_px": 0.8}),
])
def test_empty_sky_and_ground_give_no_obstacle(roll_deg, pitch_deg, camera):
    m = _measure([], roll_deg, pitch_deg, camera=camera)
    assert m is not None and m.obstacles == ()


def test_an_obstacle_filling_the_view_is_clipped_on_both_sides():
    # GIVEN a long wall across the track 30 m ahead, 65 m tall (flown at 50 m): it hides
    # the whole horizon, its top in view at atan(15 / 30) = 27 deg above it
    m = _measure([{"type": "wall", "points_ne_m": [[30, -400], [30, 400]], "height_m": 65}])
    # THEN one obstacle across the whole image, both edges at the border
    (ob,) = m.obstacles
    assert ob.left_clipped and ob.right_clipped
    assert ob.left_bearing_rad < -44.0 * DEG and ob.right_bearing_rad > 44.0 * DEG


def test_no_horizon_in_view_gives_no_measurement():
    # GIVEN the nose 60 deg up: the horizon is below the image
    assert _measure([{"type": "cylinder", "center_ne_m": [60, 0], "radius_m": 4}], pitch_deg=60.0) is None


def test_table_path_of_a_distorted_model_agrees_with_the_pinhole():
    # GIVEN a calibration with negligible distortion: its ray table is the pinhole's
    img = _frame([{"type": "cylinder", "center_ne_m": [50, -8], "radius_m": 4}], roll_deg=20.0)
    pinhole = CameraModel.from_fov(640, 480, math.radians(90.0)).intrinsics
    tabled = Intrinsics(640, 480, pinhole.fx, pinhole.fy, pinhole.cx, pinhole.cy, (1e-12, 0.0, 0.0, 0.0))
    a = _pipeline().process(img, 0.0, 20 * DEG, 0.0).obstacles[0]
    b = VisionPipeline(CameraModel(tabled)).process(img, 0.0, 20 * DEG, 0.0).obstacles[0]
    assert b.left_bearing_rad == pytest.approx(a.left_bearing_rad, abs=1e-3 * DEG)
    assert b.right_bearing_rad == pytest.approx(a.right_bearing_rad, abs=1e-3 * DEG)


@pytest.mark.parametrize("params,match", [
    (dict(canny_low=100.0, canny_high=50.0), "must not exceed"),
    (dict(bin_px=0.0), "bin_px must be a positive"),
    (dict(border_px=2), "border_px must be an integer >= 4"),
    (dict(min_edge_px=0), "min_edge_px must be an integer"),
    (dict(horizon_cover=1.5), "horizon_cover"),
    (dict(vertical_tolerance_deg=math.nan), "vertical_tolerance_deg"),
])
def test_bad_detection_parameters_are_rejected(params, match):
    with pytest.raises(ValueError, match=match):
        DetectionParams(**params)


@pytest.mark.parametrize("frame,match", [
    (np.zeros((480, 640, 3), np.float32), "uint8"),
    (np.zeros((240, 320, 3), np.uint8), "320 x 240"),
    (np.zeros((480, 640, 4), np.uint8), "BGR"),
    ([[0]], "numpy image"),
])
def test_bad_frames_are_rejected(frame, match):
    with pytest.raises(ValueError, match=match):
        _pipeline().process(frame, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("t,roll,pitch", [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, math.nan)])
def test_non_finite_time_or_attitude_is_rejected(t, roll, pitch):
    with pytest.raises(ValueError, match="finite"):
        _pipeline().process(np.zeros((480, 640, 3), np.uint8), t, roll, pitch)


def test_arbitrary_frames_keep_the_measurement_contract():
    # GIVEN frames no renderer makes: noise, random boxes and lines, saturated and black
    # images, at random attitudes, through one pipeline (the tracker sees them in a row)
    import cv2

    rng = np.random.default_rng(11)
    pipeline = _pipeline()
    # With roll the image's corners look further sideways than the horizontal FOV: the
    # widest bearing any pixel can have is the half-diagonal's, atan(hypot(W/2, H/2) / fx).
    fx = 320.0 / math.tan(cfg.Sensor().fov_half_rad)
    widest = math.atan(math.hypot(320.0, 240.0) / fx)
    for i in range(60):
        kind = i % 4
        if kind == 0:
            img = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
        elif kind == 1:
            img = np.full((480, 640, 3), int(rng.integers(0, 256)), np.uint8)
        else:
            img = _frame([], roll_deg=float(rng.uniform(-45, 45)))
            for _ in range(int(rng.integers(1, 8))):
                p, q = rng.integers(0, [640, 480], 2), rng.integers(0, [640, 480], 2)
                color = tuple(int(c) for c in rng.integers(0, 256, 3))
                if kind == 2:
                    cv2.rectangle(img, tuple(map(int, p)), tuple(map(int, q)), color, -1)
                else:
                    cv2.line(img, tuple(map(int, p)), tuple(map(int, q)), color, int(rng.integers(1, 6)))
        roll, pitch = float(rng.uniform(-0.8, 0.8)), float(rng.uniform(-0.2, 0.2))
        m = pipeline.process(img, 0.05 * i, roll, pitch)
        # THEN either no measurement, or observations as companion.messages defines them
        if m is None:
            continue
        assert m.time_s == pytest.approx(0.05 * i)
        for ob in m.obstacles:
            assert math.isfinite(ob.left_bearing_rad) and math.isfinite(ob.right_bearing_rad)
            assert -widest - 1e-9 <= ob.left_bearing_rad <= ob.right_bearing_rad <= widest + 1e-9
            assert ob.left_range_m is None and ob.right_range_m is None  # a camera measures no range
            rel = ob.wall_relative_heading_rad
            assert rel is None or (ob.kind is ObstacleKind.WALL and -math.pi / 2 < rel <= math.pi / 2)


@pytest.mark.parametrize("kind", ["uniform", "bright_tail", "constant", "two_levels", "single"])
def test_the_frame_percentile_from_its_histogram_is_numpys(kind):
    # GIVEN uint8 images whose top percent is one value, or straddles two (sky, clouds,
    # a saturated patch), of many sizes (companion.vision.horizon._percentile_u8)
    from companion.vision.horizon import _percentile_u8

    rng = np.random.default_rng(["uniform", "bright_tail", "constant", "two_levels", "single"].index(kind))
    for _ in range(200):
        n = 1 if kind == "single" else int(rng.integers(2, 4000))
        if kind == "uniform":
            img = rng.integers(0, 256, n, dtype=np.uint8)
        elif kind == "bright_tail":
            img = rng.integers(0, 120, n, dtype=np.uint8)
            img[rng.integers(0, n, max(1, n // int(rng.integers(20, 200))))] = rng.integers(200, 256)
        elif kind == "constant":
            img = np.full(n, rng.integers(0, 256), np.uint8)
        elif kind == "two_levels":
            img = rng.choice(np.array([30, 200, 201], np.uint8), n, p=[0.6, 0.39, 0.01])
        else:
            img = rng.integers(0, 256, n, dtype=np.uint8)
        img = img.reshape(1, -1)[:, ::int(rng.integers(1, 3))]
        # WHEN its percentiles are taken; THEN they are numpy's, to the last bit
        for q in (0.0, 50.0, 95.0, 99.0, 100.0):
            assert _percentile_u8(img, q) == float(np.percentile(img, q))
