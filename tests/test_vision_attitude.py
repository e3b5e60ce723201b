"""The vision pipeline's checks of a frame (companion.vision.pipeline): the given roll
and pitch against the image's horizon, and the camera's health.

Frames are rendered at the true attitude (sitl.camera) and given to the pipeline with a
known attitude error, so the expected disagreement is minus that error; expected edge
bearings come from the scene's geometry (eqs (4)-(5)), never from the pipeline.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from companion import config as cfg
from companion.config import ConfigError, load_config
from companion.vision import CameraModel, VisionPipeline
from companion.vision.pipeline import VisionStatusKind
from sitl.camera import CameraPose, Renderer
from sitl.world import World

ALT = 50.0
DEG = math.pi / 180.0


def _frame(obstacles, roll_deg=0.0, pitch_deg=0.0, camera=None):
    world = World.from_config(cfg.World.model_validate({"obstacles": obstacles}), ALT)
    renderer = Renderer(cfg.Camera(**(camera or {})), cfg.Sensor(), world)
    return renderer.render(CameraPose(0.0, 0.0, ALT, 0.0, roll_deg * DEG, pitch_deg * DEG))


def _pipeline() -> VisionPipeline:
    return VisionPipeline(CameraModel.from_config(cfg.Camera(), cfg.Sensor()))


def _tangents(north, east, radius):
    rho, eta = math.hypot(north, east), math.atan2(east, north)
    half = math.asin(radius / rho)
    return eta - half, eta + half


ERRORS = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (1.0, -1.0), (-2.0, 2.0)]


@pytest.mark.parametrize("roll_deg,pitch_deg,camera", [
    (0, 0, {}), (35, -8, {"noise_sigma": 3.0}), (-40, 6, {"noise_sigma": 2.0, "blur_px": 0.7}),
])
@pytest.mark.parametrize("roll_err_deg,pitch_err_deg", ERRORS)
def test_an_empty_frame_with_attitude_error_stays_empty(roll_deg, pitch_deg, camera, roll_err_deg, pitch_err_deg):
    # GIVEN an obstacle-free frame and an attitude off by up to 2 deg (on main, 1 deg of
    # pitch read such a frame as a wall)
    img = _frame([], roll_deg, pitch_deg, camera)
    pipeline = _pipeline()
    m = pipeline.process(img, 1.0, (roll_deg + roll_err_deg) * DEG, (pitch_deg + pitch_err_deg) * DEG)
    # THEN no obstacle, and the status gives the error back from the horizon (to 0.1 deg)
    assert m is not None and m.obstacles == ()
    status = pipeline.last_status
    assert status.kind is VisionStatusKind.OK and status.ok
    assert status.roll_disagreement_rad == pytest.approx(-roll_err_deg * DEG, abs=0.1 * DEG)
    assert status.pitch_disagreement_rad == pytest.approx(-pitch_err_deg * DEG, abs=0.1 * DEG)


@pytest.mark.parametrize("roll_err_deg,pitch_err_deg", ERRORS[:5])
def test_obstacles_with_attitude_error_keep_their_edges_and_gain_no_phantom(roll_err_deg, pitch_err_deg):
    # GIVEN a 6 m cylinder 70 m out at 12 deg right and a wall whose near end is 60 m out
    # at 25 deg left, rendered at roll 20 deg, pitch -4 deg; given 1 deg off
    n, e, r = 70 * math.cos(12 * DEG), 70 * math.sin(12 * DEG), 6.0
    end = np.array([60 * math.cos(-25 * DEG), 60 * math.sin(-25 * DEG)])
    far = end + 20.0 * np.array([math.cos(120 * DEG), math.sin(120 * DEG)])
    obstacles = [{"type": "cylinder", "center_ne_m": [n, e], "radius_m": r, "height_m": 120},
                 {"type": "wall", "points_ne_m": [end.tolist(), far.tolist()], "height_m": 90}]
    img = _frame(obstacles, 20.0, -4.0)
    m = _pipeline().process(img, 0.0, (20.0 + roll_err_deg) * DEG, (-4.0 + pitch_err_deg) * DEG)
    # THEN exactly the two obstacles, edges at their geometric bearings to 0.05 deg
    wall, cyl = m.obstacles
    assert cyl.left_bearing_rad == pytest.approx(_tangents(n, e, r)[0], abs=0.05 * DEG)
    assert cyl.right_bearing_rad == pytest.approx(_tangents(n, e, r)[1], abs=0.05 * DEG)
    ends = sorted([math.atan2(end[1], end[0]), math.atan2(far[1], far[0])])
    assert wall.left_bearing_rad == pytest.approx(ends[0], abs=0.05 * DEG)
    assert wall.right_bearing_rad == pytest.approx(ends[1], abs=0.05 * DEG)


def test_a_short_piece_of_horizon_checks_the_pitch_alone():
    # GIVEN two long 65 m walls 30 m ahead with a 4 m gap straight ahead: the horizon shows
    # only in the gap, atan(2 / 30) = +-3.8 deg (43 px: too short for its slope); pitch
    # given 1 deg off
    walls = [{"type": "wall", "points_ne_m": [[30, -400], [30, -2]], "height_m": 65},
             {"type": "wall", "points_ne_m": [[30, 2], [30, 400]], "height_m": 65}]
    pipeline = _pipeline()
    m = pipeline.process(_frame(walls), 0.0, 0.0, 1.0 * DEG)
    # THEN the two walls, nothing in the gap; the pitch error found, the roll unchecked
    left, right = m.obstacles
    gap = math.atan2(2.0, 30.0)
    assert left.left_clipped and left.right_bearing_rad == pytest.approx(-gap, abs=0.05 * DEG)
    assert right.right_clipped and right.left_bearing_rad == pytest.approx(gap, abs=0.05 * DEG)
    status = pipeline.last_status
    assert status.kind is VisionStatusKind.OK
    assert status.roll_disagreement_rad is None
    assert status.pitch_disagreement_rad == pytest.approx(-1.0 * DEG, abs=0.1 * DEG)


@pytest.mark.parametrize("roll_err_deg,pitch_err_deg,axis", [(5.0, 0.0, "roll"), (0.0, -5.0, "pitch")])
def test_a_5_deg_attitude_error_is_refused_with_the_disagreement(roll_err_deg, pitch_err_deg, axis):
    # GIVEN a frame with a cylinder, given 5 deg off (the bound is 2.5 deg)
    img = _frame([{"type": "cylinder", "center_ne_m": [60, 10], "radius_m": 4}], 10.0, 3.0)
    pipeline = _pipeline()
    tracks_before = pipeline.tracker
    m = pipeline.process(img, 0.0, (10.0 + roll_err_deg) * DEG, (3.0 + pitch_err_deg) * DEG)
    # THEN no measurement; the status says the image's horizon disagrees, by -error
    assert m is None
    status = pipeline.last_status
    assert status.kind is VisionStatusKind.ATTITUDE_MISMATCH and not status.ok
    assert status.roll_disagreement_rad == pytest.approx(-roll_err_deg * DEG, abs=0.1 * DEG)
    assert status.pitch_disagreement_rad == pytest.approx(-pitch_err_deg * DEG, abs=0.1 * DEG)
    expected = re.escape(f"{axis} {-(roll_err_deg + pitch_err_deg):+.0f}.") + r"\d\d deg"
    assert re.search(expected, status.reason) is not None
    assert "attitude_mismatch_max_deg 2.5" in status.reason
    assert pipeline.tracker is tracks_before and pipeline.last_overlay.detections is None


def test_the_bound_is_the_config_value():
    # GIVEN the same 5 deg roll error and a bound raised to 6 deg
    img = _frame([], 0.0, 0.0)
    pipeline = VisionPipeline(CameraModel.from_config(cfg.Camera(), cfg.Sensor()),
                              checks=cfg.Vision(attitude_mismatch_max_deg=6.0, horizon_search_deg=10.0))
    m = pipeline.process(img, 0.0, 5.0 * DEG, 0.0)
    # THEN the frame is corrected from the horizon and measured: no obstacle
    assert m is not None and m.obstacles == ()
    assert pipeline.last_status.roll_disagreement_rad == pytest.approx(-5.0 * DEG, abs=0.1 * DEG)


def test_a_capped_lens_is_unhealthy_not_an_obstacle_filling_the_view():
    # GIVEN a capped lens: near black (level 6) with sensor noise, no edge anywhere
    rng = np.random.default_rng(3)
    img = np.clip(6.0 + rng.normal(0.0, 2.0, (480, 640, 3)), 0, 255).astype(np.uint8)
    pipeline = _pipeline()
    # THEN no measurement and "unhealthy: no edges" (main read it as an obstacle filling the view)
    assert pipeline.process(img, 0.0, 0.0, 0.0) is None
    status = pipeline.last_status
    assert status.kind is VisionStatusKind.UNHEALTHY
    assert status.reason.startswith("no edges: 0 edge pixels")


def test_a_blank_frame_of_a_wall_filling_the_view_is_unhealthy_too():
    # GIVEN a flat-shaded wall 12 m ahead filling the view: not one edge (a single frame
    # cannot tell it from a blank camera)
    img = _frame([{"type": "wall", "points_ne_m": [[12, -400], [12, 400]], "height_m": 150}])
    pipeline = _pipeline()
    assert pipeline.process(img, 0.0, 0.0, 0.0) is None
    assert pipeline.last_status.kind is VisionStatusKind.UNHEALTHY
    assert "no edges" in pipeline.last_status.reason


@pytest.mark.parametrize("img,which", [
    (None, "white"),  # the renderer at 4x exposure: sky and ground clip to 255
    (np.zeros((480, 640, 3), np.uint8), "black"),
])
def test_a_saturated_frame_is_unhealthy(img, which):
    if img is None:
        img = _frame([{"type": "cylinder", "center_ne_m": [60, 0], "radius_m": 4}], camera={"exposure_gain": 4.0})
    pipeline = _pipeline()
    assert pipeline.process(img, 0.0, 0.0, 0.0) is None
    status = pipeline.last_status
    assert status.kind is VisionStatusKind.UNHEALTHY
    # THEN unhealthy with the fraction clipped (the dark cylinder is not: 93 % for white)
    match = re.match(r"saturated exposure: (\d+) % of the pixels at full (\w+)", status.reason)
    assert match is not None and int(match[1]) > 50 and match[2] == which


def test_no_horizon_in_view_says_so():
    # GIVEN the nose 60 deg up: the attitude puts the horizon below the image
    pipeline = _pipeline()
    img = _frame([{"type": "cylinder", "center_ne_m": [60, 0], "radius_m": 4}], pitch_deg=60.0)
    assert pipeline.process(img, 0.0, 0.0, 60.0 * DEG) is None
    assert pipeline.last_status.kind is VisionStatusKind.NO_HORIZON
    assert "pitch +60.0 deg" in pipeline.last_status.reason


def test_the_status_is_none_before_the_first_frame():
    assert _pipeline().last_status is None


def test_a_search_band_inside_the_bound_is_a_config_error(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("scenario: s\nmission: {waypoints_ne_m: [[0, 0]]}\n"
                    "vision: {attitude_mismatch_max_deg: 3, horizon_search_deg: 2}\n", encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value).startswith(f"{path}: vision")
    assert "horizon_search_deg (2) must exceed attitude_mismatch_max_deg (3)" in str(info.value)


@pytest.mark.parametrize("mount_deg", [10.0, -8.0])
@pytest.mark.parametrize("roll_deg", [0.0, 17.0])
def test_a_tilted_camera_mount_is_taken_out_of_the_horizon_check(mount_deg, roll_deg):
    # GIVEN a camera tilted on its mount and a cylinder 60 m ahead, 10 m right
    from companion.config import parse_config
    from companion.vision import CameraModel, VisionPipeline
    from sitl.camera import CameraPose, Renderer
    from sitl.world import World

    cfg = parse_config({"scenario": "mount", "mission": {"waypoints_ne_m": [[500, 0]]},
                        "camera": {"mount_pitch_deg": mount_deg},
                        "world": {"obstacles": [{"type": "cylinder", "center_ne_m": [60, 10], "radius_m": 8}]}})
    renderer = Renderer(cfg.camera, cfg.sensor, World.from_config(cfg.world, 50.0))
    pipeline = VisionPipeline(CameraModel.from_config(cfg.camera, cfg.sensor), checks=cfg.vision)
    roll, pitch = math.radians(roll_deg), 0.05
    frame = renderer.render(CameraPose(0.0, 0.0, 50.0, 0.0, roll, pitch))
    # WHEN measured with the true body attitude
    m = pipeline.process(frame, 0.0, roll, pitch)
    # THEN the image's horizon agrees with it (the mount is not read as a pitch error)
    assert pipeline.last_status.kind.name == "OK"
    assert abs(pipeline.last_status.pitch_disagreement_rad) < math.radians(0.1)
    # AND the edges are the tangent bearings eta -/+ asin(R/rho), eqs (4)-(5)
    rho, eta = math.hypot(60.0, 10.0), math.atan2(10.0, 60.0)
    (ob,) = m.obstacles
    assert ob.left_bearing_rad == pytest.approx(eta - math.asin(8.0 / rho), abs=math.radians(0.05))
    assert ob.right_bearing_rad == pytest.approx(eta + math.asin(8.0 / rho), abs=math.radians(0.05))
