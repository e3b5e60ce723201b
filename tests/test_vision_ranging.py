"""Range from pixels (issue 8, parts 2-3): the foot over flat ground at a known height.

GIVEN flat-scene frames of one obstacle whose foot is in view, WHEN the pipeline is
given the camera's height, THEN each obstacle's range is h / tan(depression of its
foot), to the accuracy the pixel allows (DESIGN.md: 0.1 deg of depression is 0.6 % at
150 m from 50 m); the detection range becomes the companion's policy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import config as cfg
from companion.messages import Foot, ObstacleKind
from companion.vision import CameraModel, VisionPipeline
from companion.vision.detector import Detection, DetectionParams
from companion.vision.foot import FootFinder
from companion.vision.outline import cylinder_shape
from companion.vision.tracker import Tracker
from sitl.camera import CameraPose, Renderer
from sitl.dynamics import AircraftState
from sitl.sensors import GeometricSensor
from sitl.world import World

ALT_M = 50.0


def _config(draw_range_m: float = 400.0) -> cfg.MissionConfig:
    return cfg.MissionConfig(scenario="ranging", mission={"waypoints_ne_m": [[0.0, 0.0]]},
                             sensor={"detection_range_m": draw_range_m})


def _frame(config: cfg.MissionConfig, obstacles: list[dict], roll: float = 0.0, pitch: float = 0.0):
    world = World.from_config(cfg.World(obstacles=obstacles), ALT_M)
    return Renderer(config.camera, config.sensor, world).render(CameraPose(0.0, 0.0, ALT_M, 0.0, roll, pitch)), world


def _pipeline(config: cfg.MissionConfig, r_det: float | None = None) -> VisionPipeline:
    return VisionPipeline(CameraModel.from_config(config.camera, config.sensor), detection_range_m=r_det)


@pytest.mark.parametrize("surface_range_m,bearing_deg,roll_deg,pitch_deg",
                         [(70.0, 0.0, 0.0, 0.0), (110.0, -20.0, 15.0, 3.0), (150.0, 25.0, -25.0, -5.0)])
def test_cylinder_range_from_its_foot(surface_range_m, bearing_deg, roll_deg, pitch_deg):
    # GIVEN a 6 m cylinder whose nearest surface point is at a known range
    config = _config()
    b = math.radians(bearing_deg)
    rho = surface_range_m + 6.0
    image, _ = _frame(config, [{"type": "cylinder", "center_ne_m": [rho * math.cos(b), rho * math.sin(b)],
                                "radius_m": 6.0, "height_m": 120.0}], math.radians(roll_deg), math.radians(pitch_deg))
    # WHEN measured with the height
    m = _pipeline(config).process(image, 0.0, math.radians(roll_deg), math.radians(pitch_deg), 0.0, ALT_M)
    # THEN one obstacle, ranged within 1 % (the pixel's 0.18 deg of depression is 1.1 % at
    # 150 m) and within 3 of its own sigmas
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    assert ob.range_m == pytest.approx(surface_range_m, rel=0.01)
    assert 0.0 < ob.range_sigma_m < 0.02 * surface_range_m
    assert abs(ob.range_m - surface_range_m) <= 3.0 * ob.range_sigma_m + 0.002 * surface_range_m


def test_wall_foot_line_and_its_range_at_each_bearing():
    # GIVEN a wall from (90, 20) to (200, 100): its line passes 36.76 m from the aircraft
    config = _config()
    a, b = (90.0, 20.0), (200.0, 100.0)
    image, _ = _frame(config, [{"type": "wall", "points_ne_m": [list(a), list(b)], "height_m": 100.0}])
    m = _pipeline(config).process(image, 0.0, 0.0, 0.0, 0.0, ALT_M)
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    assert ob.kind is ObstacleKind.WALL and ob.foot is not None
    dn, de = b[0] - a[0], b[1] - a[1]
    distance = abs(a[0] * de - a[1] * dn) / math.hypot(dn, de)
    normal = math.atan2(-dn, de) if a[0] * de - a[1] * dn > 0 else math.atan2(dn, -de)
    # THEN the foot line is the wall's line (distance and normal bearing), and its range at
    # the near end's bearing is the near end's range (the wall's nearest point in view)
    assert ob.foot.line_distance_m == pytest.approx(distance, rel=0.02)
    assert math.degrees(ob.foot.line_normal_bearing_rad) == pytest.approx(math.degrees(normal), abs=1.0)
    near_end = math.atan2(a[1], a[0])
    assert ob.foot.range_at(near_end) == pytest.approx(math.hypot(*a), rel=0.01)
    assert ob.range_m == pytest.approx(math.hypot(*a), rel=0.01)


def test_no_height_no_range():
    # GIVEN the same cylinder frame WHEN measured without a height THEN no range (None, as
    # the geometric sensor's ranges are None from a camera)
    config = _config()
    image, _ = _frame(config, [{"type": "cylinder", "center_ne_m": [100.0, 0.0], "radius_m": 6.0, "height_m": 120.0}])
    m = _pipeline(config).process(image, 0.0, 0.0, 0.0, 0.0)
    assert m is not None and m.obstacles[0].range_m is None and m.obstacles[0].range_sigma_m is None


def test_foot_below_the_image_gives_no_range():
    # GIVEN a cylinder 25 m away from 50 m: its foot is 63 deg down, below the 37 deg of the image
    config = _config()
    image, _ = _frame(config, [{"type": "cylinder", "center_ne_m": [31.0, 0.0], "radius_m": 6.0, "height_m": 120.0}])
    m = _pipeline(config, r_det=100.0).process(image, 0.0, 0.0, 0.0, 0.0, ALT_M)
    # THEN it is reported, without a range (near: a threat)
    assert m is not None and len(m.obstacles) == 1 and m.obstacles[0].range_m is None


def test_beyond_the_detection_range_is_tracked_not_reported():
    # GIVEN cylinders at 75 m and 160 m (nearest surface) drawn, and a policy range of 100 m
    config = _config()
    obstacles = [{"type": "cylinder", "center_ne_m": [80.0, -30.0], "radius_m": 5.0, "height_m": 120.0},
                 {"type": "cylinder", "center_ne_m": [160.0, 60.0], "radius_m": 5.0, "height_m": 120.0}]
    image, _ = _frame(config, obstacles)
    pipeline = _pipeline(config, r_det=100.0)
    m = pipeline.process(image, 0.0, 0.0, 0.0, 0.0, ALT_M)
    # THEN only the near one is reported; both are detected (the far one is tracked)
    assert m is not None and len(m.obstacles) == 1
    assert m.obstacles[0].range_m == pytest.approx(math.hypot(80.0, 30.0) - 5.0, rel=0.01)
    assert len(pipeline.last_overlay.detections.detections) == 2
    # and without a policy range both are reported
    assert len(_pipeline(config).process(image, 0.0, 0.0, 0.0, 0.0, ALT_M).obstacles) == 2


def test_wall_drawn_whole_is_cut_at_the_detection_range_by_its_foot():
    # GIVEN a long wall drawn whole (the renderer cuts at 400 m), running away to the right
    # ahead, and the companion's detection range 80 m (fig 6's)
    config = _config()
    wall = {"type": "wall", "points_ne_m": [[20.0, -40.0], [300.0, 160.0]], "height_m": 120.0}  # 44 m off
    image, world = _frame(config, [wall])
    m = _pipeline(config, r_det=80.0).process(image, 0.0, 0.0, 0.0, 0.0, ALT_M)
    # THEN the wall's extent is the chord inside 80 m: its far end is the paper's virtual
    # obstacle (the geometric sensor's piece end at range r_det), within 1 deg
    truth = GeometricSensor(_config(80.0).sensor.model_copy(update={"fov_deg": 170.0}), world).measure(
        0.0, AircraftState(0.0, 0.0, 0.0, 0.0)).obstacles[0]
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    assert ob.kind is ObstacleKind.WALL
    assert truth.right_range_m == pytest.approx(80.0, abs=0.5)  # truth's right end: the circle crossing
    assert not ob.right_clipped
    assert math.degrees(ob.right_bearing_rad) == pytest.approx(math.degrees(truth.right_bearing_rad), abs=1.0)
    # and without the policy the edge is where the wall fades far away (> 20 deg further right)
    whole = _pipeline(config).process(image, 0.0, 0.0, 0.0, 0.0, ALT_M).obstacles[0]
    assert whole.right_bearing_rad > truth.right_bearing_rad + math.radians(20.0)


def test_wall_end_nearer_than_the_detection_range_is_kept():
    # GIVEN a wall whose real end is 89 m away, the policy range 100 m
    config = _config()
    image, _ = _frame(config, [{"type": "wall", "points_ne_m": [[80.0, -150.0], [80.0, 40.0]], "height_m": 120.0}])
    m = _pipeline(config, r_det=100.0).process(image, 0.0, 0.0, 0.0, 0.0, ALT_M)
    # THEN the right edge stays at the real end (bearing atan2(40, 80)), its foot ranged 89 m
    ob = m.obstacles[0]
    assert math.degrees(ob.right_bearing_rad) == pytest.approx(math.degrees(math.atan2(40.0, 80.0)), abs=0.2)
    assert ob.foot.range_at(ob.right_bearing_rad) == pytest.approx(math.hypot(80.0, 40.0), rel=0.02)


def _detection(range_m: float | None, sigma_m: float = 2.0) -> Detection:
    foot = None if range_m is None else Foot(range_m, sigma_m)
    return Detection(-0.1, 0.1, False, False, ObstacleKind.CYLINDER, 1.0, None, foot)


def test_tracker_filters_the_range():
    # GIVEN a static obstacle approached at 15 m/s, its foot ranged every 1/30 s with
    # +-2 m of alternating error (sigma 2 m)
    tracker = Tracker()
    out = None
    for i in range(90):
        t = i / 30.0
        out = tracker.update(t, (_detection(120.0 - 15.0 * t + (2.0 if i % 2 else -2.0)),))[0]
    # THEN the filtered range follows the approach with less than the measurement's error,
    # and its 1-sigma is below the measurement's
    assert out.range_m == pytest.approx(120.0 - 15.0 * 89 / 30.0, abs=1.0)
    assert out.range_sigma_m < 2.0
    # WHEN the foot is not seen for a while THEN the range is predicted, its sigma growing,
    # and forgotten after RANGE_COAST_S
    coast = tracker.update(3.2, (_detection(None),))[0]
    assert coast.range_m == pytest.approx(120.0 - 15.0 * 3.2, abs=1.5)
    assert coast.range_sigma_m > out.range_sigma_m
    assert tracker.update(4.5, (_detection(None),))[0].range_m is None


def test_bad_height_is_refused():
    config = _config()
    image, _ = _frame(config, [])
    for bad in (0.0, -5.0, math.nan):
        with pytest.raises(ValueError, match="height"):
            _pipeline(config).process(image, 0.0, 0.0, 0.0, 0.0, bad)


@pytest.mark.parametrize("surface_range_m,side", [(120.0, -1.0), (160.0, 1.0)])
def test_a_cylinder_with_one_edge_clipped_is_ranged_through_its_visible_edge(surface_range_m, side):
    # GIVEN a 10 m cylinder at the image's side, its outer edge beyond the 90 deg field of
    # view (half-width unknown), its foot in view
    config = _config()
    b = side * math.radians(45.0)
    rho = surface_range_m + 10.0
    image, _ = _frame(config, [{"type": "cylinder", "center_ne_m": [rho * math.cos(b), rho * math.sin(b)],
                                "radius_m": 10.0, "height_m": 120.0}])
    m = _pipeline(config).process(image, 0.0, 0.0, 0.0, 0.0, ALT_M)
    # THEN it is one obstacle with that edge clipped, ranged within 5 % of rho - R: the base
    # arc through where the visible edge ends, its half-width the one the foot's pixels cover
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    assert (ob.left_clipped, ob.right_clipped) == ((True, False) if side < 0 else (False, True))
    assert ob.range_m == pytest.approx(surface_range_m, rel=0.05)
    assert abs(ob.range_m - surface_range_m) <= 3.0 * ob.range_sigma_m + 0.01 * surface_range_m


@pytest.mark.parametrize("edges_m", [400.0, 900.0])
def test_a_cylinders_base_outline_nearer_than_where_its_edges_fade_is_ranged_by_the_outline(edges_m):
    # GIVEN the outline pixels of a 15 m cylinder's base arc 150 m away (nearest surface:
    # tan_el = k / shape, k = -h (1 - sin beta) / 150), and its silhouette edges ending higher,
    # where they faded against the ground behind (the tangent-point elevation of edges_m:
    # tan_el = -(h / edges_m) (1 - sin beta) / cos beta)
    config = _config()
    camera = CameraModel.from_config(config.camera, config.sensor)
    params = DetectionParams()
    near_m, radius_m = 150.0, 15.0
    beta = math.asin(radius_m / (near_m + radius_m))
    eta = np.linspace(-beta, beta, 200)[1:-1]
    tan_el = -ALT_M * (1.0 - math.sin(beta)) / near_m / cylinder_shape(eta, math.sin(beta))
    v_end = -(ALT_M / edges_m) * (1.0 - math.sin(beta)) / math.cos(beta)
    # WHEN its foot is found
    foot = FootFinder(camera, params).foot(-beta, beta, False, False, None, None, eta, tan_el, ALT_M,
                                           {-beta: v_end, beta: v_end})
    # THEN it is the outline's range, trusted to foot_outline_sigma of it, not widened by the
    # disagreement: beyond a 100 m detection range by more than 2 sigma (the disagreement as
    # its 1-sigma, 250-750 m, would reach inside it)
    assert foot is not None
    assert foot.range_m == pytest.approx(near_m, rel=0.005)
    assert foot.range_sigma_m == pytest.approx(params.foot_outline_sigma * foot.range_m, rel=1e-6)
    assert foot.range_m - 2.0 * foot.range_sigma_m > 100.0


@pytest.mark.parametrize("sides", [(), ("left",), ("left", "right")])
def test_a_poles_edges_ending_on_a_ground_line_behind_give_no_range(sides):
    # GIVEN a 1 m pole 150 m away with no outline pixels between its edges, both edges ending
    # at its base's tangent points (tan_el = -(h / 150) (1 - sin beta) / cos beta), and a
    # straight ground line across the view through those two points (tan_el = -(h / D)
    # cos(eta), D = h cos(beta) / -tan_el) seen outside the edges on ``sides``
    config = _config()
    camera = CameraModel.from_config(config.camera, config.sensor)
    params = DetectionParams()
    f = camera.intrinsics.fx
    near_m, radius_m = 150.0, 1.0
    beta = math.asin(radius_m / (near_m + radius_m))
    v_end = -(ALT_M / near_m) * (1.0 - math.sin(beta)) / math.cos(beta)
    line_m = ALT_M * math.cos(beta) / -v_end
    pieces = {"left": np.arange(-beta - 40.0 / f, -beta - 4.0 / f, 0.5 / f),
              "right": np.arange(beta + 4.0 / f, beta + 40.0 / f, 0.5 / f)}
    eta = np.concatenate([pieces[s] for s in sides] + [np.empty(0)])
    tan_el = -(ALT_M / line_m) * np.cos(eta)
    # WHEN its foot is found
    foot = FootFinder(camera, params).foot(-beta, beta, False, False, None, None, eta, tan_el, ALT_M,
                                           {-beta: v_end, beta: v_end})
    # THEN with the line running on past both edges, the edges ended where the ground behind
    # turned the pole's shade, not at its base: no range (reported, as a foot out of view);
    # with it on one side at most (the base's shadow), the edges' range with 25 % of it
    if len(sides) == 2:
        assert foot is None
    else:
        assert foot is not None
        assert foot.range_m == pytest.approx(near_m, rel=0.005)
        assert foot.range_sigma_m == pytest.approx(params.foot_unconfirmed_sigma * foot.range_m, rel=1e-6)
