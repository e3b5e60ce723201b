"""The vision pipeline on the SITL's textured scene (camera.scene: textured): haze, a
textured ground, clouds, a treeline or hills on the horizon, textured obstacle surfaces.

Frames are rendered by sitl.camera at a known attitude and given to the pipeline with
that attitude; expected bearings come from the scene's geometry (eqs (4)-(5)), never
from the pipeline.
"""

from __future__ import annotations

import math

import pytest

from companion import config as cfg
from companion.vision import CameraModel, VisionPipeline
from companion.vision.pipeline import VisionStatusKind
from sitl.camera import CameraPose, Renderer
from sitl.world import World

ALT = 50.0
DEG = math.pi / 180.0


def _frame(obstacles, roll_deg=0.0, pitch_deg=0.0, heading_deg=0.0, north=0.0, east=0.0, **camera):
    world = World.from_config(cfg.World.model_validate({"obstacles": obstacles}), ALT)
    renderer = Renderer(cfg.Camera(scene="textured", **camera), cfg.Sensor(), world)
    return renderer.render(CameraPose(north, east, ALT, heading_deg * DEG, roll_deg * DEG, pitch_deg * DEG))


def _pipeline(detection_range_m=None) -> VisionPipeline:
    return VisionPipeline(CameraModel.from_config(cfg.Camera(), cfg.Sensor()), detection_range_m=detection_range_m)


LOOKS = [
    {},
    {"horizon": "treeline", "horizon_distance_m": 1500.0, "horizon_height_m": 30.0},
    {"horizon": "treeline", "horizon_distance_m": 400.0, "horizon_height_m": 40.0},
    {"horizon": "hills", "horizon_distance_m": 800.0, "horizon_height_m": 20.0},
    {"visibility_m": 2000.0, "cloud_cover": 0.6},
    {"noise_sigma": 3.0, "blur_px": 0.7, "exposure_gain": 0.7},
]


@pytest.mark.parametrize("look", LOOKS)
@pytest.mark.parametrize("roll_deg,pitch_deg,heading_deg", [(0, 0, 0), (40, -8, 130), (-35, 7, -60)])
def test_an_obstacle_free_textured_frame_is_checked_and_empty(look, roll_deg, pitch_deg, heading_deg):
    # GIVEN sky, haze, clouds, textured ground and (in some) a treeline or hills below the
    # flight altitude, no obstacle, the true attitude
    img = _frame([], roll_deg, pitch_deg, heading_deg, 300.0, -700.0, **look)
    pipeline = _pipeline()
    m = pipeline.process(img, 0.0, roll_deg * DEG, pitch_deg * DEG, heading_deg * DEG, ALT)
    # THEN the hazy horizon is found where the attitude puts it (main: ATTITUDE_MISMATCH on
    # most such frames) and nothing is reported: ground lines, clouds and terrain are not obstacles
    status = pipeline.last_status
    assert status is not None and status.kind is VisionStatusKind.OK, status
    assert status.pitch_disagreement_rad is not None and abs(status.pitch_disagreement_rad) < 0.3 * DEG
    assert m is not None and m.obstacles == ()


def _tangents(north, east, radius):
    rho, eta = math.hypot(north, east), math.atan2(east, north)
    half = math.asin(radius / rho)
    return eta - half, eta + half


@pytest.mark.parametrize("roll_deg,pitch_deg", [(0, 0), (30, -5), (-40, 6)])
@pytest.mark.parametrize("radius", [1.0, 6.0])
def test_a_textured_cylinder_is_one_obstacle_with_its_tangent_bearings(roll_deg, pitch_deg, radius):
    # GIVEN a bark or concrete cylinder 70 m ahead, 20 deg right, taller than the flight
    north, east = 70.0 * math.cos(20 * DEG), 70.0 * math.sin(20 * DEG)
    img = _frame([{"type": "cylinder", "center_ne_m": [north, east], "radius_m": radius, "height_m": 120.0}],
                 roll_deg, pitch_deg, horizon="treeline")
    m = _pipeline().process(img, 0.0, roll_deg * DEG, pitch_deg * DEG, 0.0, ALT)
    # THEN one obstacle (its surface texture does not split it), edges on the tangents (4)-(5)
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    left, right = _tangents(north, east, radius)
    assert ob.left_bearing_rad == pytest.approx(left, abs=0.1 * DEG)
    assert ob.right_bearing_rad == pytest.approx(right, abs=0.1 * DEG)


@pytest.mark.parametrize("look", [{}, {"horizon": "treeline"}])
@pytest.mark.parametrize("roll_err_deg", [5.0, -5.0])
def test_a_textured_frame_with_a_5_deg_roll_error_is_refused_with_the_disagreement(look, roll_err_deg):
    # GIVEN a textured frame measured with the roll 5 deg off
    img = _frame([], 10.0, 2.0, **look)
    pipeline = _pipeline()
    # THEN the hazy horizon shows the disagreement: refused, not read as obstacles
    assert pipeline.process(img, 0.0, (10.0 + roll_err_deg) * DEG, 2.0 * DEG) is None
    status = pipeline.last_status
    assert status is not None and status.kind is VisionStatusKind.ATTITUDE_MISMATCH
    assert status.roll_disagreement_rad == pytest.approx(-roll_err_deg * DEG, abs=0.3 * DEG)


@pytest.mark.parametrize("pitch_err_deg", [5.0, -5.0])
def test_a_textured_frame_with_a_5_deg_pitch_error_is_refused(pitch_err_deg):
    # GIVEN a textured frame (no terrain) measured with the pitch 5 deg off
    img = _frame([], 10.0, 2.0)
    pipeline = _pipeline()
    # THEN refused (known limitation: the disagreement reported is that of a ground line or
    # a cloud base within the near search band, not the error; README)
    assert pipeline.process(img, 0.0, 10.0 * DEG, (2.0 + pitch_err_deg) * DEG) is None
    status = pipeline.last_status
    assert status is not None and status.kind is VisionStatusKind.ATTITUDE_MISMATCH


def test_a_cylinder_ranged_beyond_the_detection_range_is_tracked_not_reported():
    # GIVEN a 4 m cylinder 220 m ahead (every obstacle is drawn on the textured scene) and
    # one 60 m ahead, r_det 100 m
    obstacles = [{"type": "cylinder", "center_ne_m": [220.0, -40.0], "radius_m": 4.0, "height_m": 130.0},
                 {"type": "cylinder", "center_ne_m": [60.0, 25.0], "radius_m": 3.0, "height_m": 130.0}]
    img = _frame(obstacles, 0.0, -3.0)
    pipeline = _pipeline(detection_range_m=100.0)
    m = pipeline.process(img, 0.0, 0.0, -3.0 * DEG, 0.0, ALT)
    # THEN the far one is ranged to its nearest point (rho - R = 219.6 m) and tracked, not
    # reported; the near one is reported, unranged: its foot, atan(50 / 62.2) = 38.8 deg
    # down, is below the view (the bottom edge at 20 deg right of the nose, 3 deg nose-down:
    # atan(tan(39.9 deg) cos(20 deg)) = 38.1 deg down; a foot out of view is near)
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    left, right = _tangents(60.0, 25.0, 3.0)
    assert ob.left_bearing_rad == pytest.approx(left, abs=0.1 * DEG)
    assert ob.right_bearing_rad == pytest.approx(right, abs=0.1 * DEG)
    overlay = pipeline.last_overlay
    assert overlay is not None and overlay.detections is not None
    far = [d for d in overlay.detections.detections if d.right_bearing_rad < 0.0]
    assert len(far) == 1 and far[0].foot is not None
    assert far[0].foot.range_m == pytest.approx(math.hypot(220.0, 40.0) - 4.0, rel=0.05)


def test_a_saturated_textured_frame_is_unhealthy():
    # GIVEN the textured scene at 4x exposure: the sky and most of the ground clip to white
    img = _frame([{"type": "cylinder", "center_ne_m": [60, 0], "radius_m": 4}], exposure_gain=4.0)
    pipeline = _pipeline()
    # THEN camera unhealthy, not an obstacle filling the view
    assert pipeline.process(img, 0.0, 0.0, 0.0) is None
    status = pipeline.last_status
    assert status is not None and status.kind is VisionStatusKind.UNHEALTHY
    assert status.reason.startswith("saturated exposure")


def test_a_textured_frame_without_the_horizon_in_view_says_so():
    # GIVEN the nose 60 deg down over textured ground: no horizon in the image
    img = _frame([], 0.0, -60.0)
    pipeline = _pipeline()
    assert pipeline.process(img, 0.0, 0.0, -60.0 * DEG) is None
    status = pipeline.last_status
    assert status is not None and status.kind is VisionStatusKind.NO_HORIZON


FIG6_WALL = {"type": "wall", "points_ne_m": [[-150.0, -519.6], [1150.0, 1732.1]], "height_m": 120.0}
"""Fig 6's wall (configs/paper_fig6_straight_wall.yaml): through (150, 0) at psi_w = 60 deg."""
FIG6_PSI_W = math.atan2(1732.1 + 519.6, 1150.0 + 150.0)
FIG6_R_DET = 80.0


@pytest.mark.parametrize("standoff_m,dpsi_deg,roll_deg", [(40.0, 0.0, 0.0), (40.0, 0.0, 20.0), (40.0, 5.0, -10.0),
                                                          (30.0, -5.0, 15.0)])
def test_a_textured_wall_followed_is_a_wall_cut_at_the_virtual_point(standoff_m, dpsi_deg, roll_deg):
    # GIVEN fig 6's brick wall on the left, the aircraft standoff_m from it, heading
    # psi_w + dpsi, rolled, r_det 80 m (the wall is drawn whole, to its real ends 2 km away)
    u = (math.cos(FIG6_PSI_W), math.sin(FIG6_PSI_W))
    left = (-u[1], u[0])
    n, e = 150.0 + 400.0 * u[0] + standoff_m * left[0], 400.0 * u[1] + standoff_m * left[1]
    psi = FIG6_PSI_W + dpsi_deg * DEG
    img = _frame([FIG6_WALL], roll_deg, 0.0, math.degrees(psi), n, e)
    pipeline = _pipeline(detection_range_m=FIG6_R_DET)
    m = pipeline.process(img, 0.0, roll_deg * DEG, 0.0, psi, ALT)
    # THEN one wall, psi - psi_w within 0.5 deg, its foot line at the standoff (within 2 %),
    # and its edge toward the nose moved to the paper's virtual obstacle: the point of the
    # wall at range r_det, bearing -(90 deg - dpsi) + acos(standoff / r_det) ... from the nose
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    assert ob.kind.name == "WALL"
    assert ob.wall_relative_heading_rad == pytest.approx(dpsi_deg * DEG, abs=0.5 * DEG)
    assert ob.foot is not None and ob.foot.line_distance_m == pytest.approx(standoff_m, rel=0.02)
    virtual = -(90.0 * DEG + dpsi_deg * DEG) + math.acos(standoff_m / FIG6_R_DET)
    assert not ob.right_clipped and not ob.right_real_end
    assert ob.right_bearing_rad == pytest.approx(virtual, abs=1.0 * DEG)


def test_a_textured_wall_under_clouds_with_a_road_in_front_is_a_wall_ranged_at_its_foot():
    # GIVEN a brick wall 150 m off across the view, clouds above its top and a road and
    # field edges in front of its foot (outline pixels of neither belong to the wall)
    wall = {"type": "wall", "points_ne_m": [[150.0, -120.0], [150.0, 60.0]], "height_m": 120.0}
    img = _frame([wall], 0.0, -5.0, 0.0, cloud_cover=0.6)
    pipeline = _pipeline()
    m = pipeline.process(img, 0.0, 0.0, -5.0 * DEG, 0.0, ALT)
    # THEN a wall seen face on (psi - psi_w = -90 deg: wrapped to +-90), its foot line 150 m off
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    assert ob.kind.name == "WALL"
    assert abs(ob.wall_relative_heading_rad) == pytest.approx(90.0 * DEG, abs=0.5 * DEG)
    assert ob.foot is not None and ob.foot.line_distance_m == pytest.approx(150.0, rel=0.03)


def _fig6_pose(standoff_m: float, along_m: float = 400.0) -> tuple[float, float]:
    """North, east of a point standoff_m from fig 6's wall on its south-east side (the wall on
    the left of psi_w), along_m from (150, 0) along it."""
    u = (math.cos(FIG6_PSI_W), math.sin(FIG6_PSI_W))
    return 150.0 + along_m * u[0] - standoff_m * u[1], along_m * u[1] + standoff_m * u[0]


@pytest.mark.parametrize("standoff_m,along_m,dpsi_deg,roll_deg", [(82.07, -55.97, -73.07, -0.78),
                                                                  (88.4, -57.95, -72.7, -1.6)])
def test_a_textured_wall_filling_the_view_is_a_wall_with_its_orientation(standoff_m, along_m, dpsi_deg, roll_deg):
    # GIVEN fig 6's brick wall across the whole view, turning towards it (its top in view
    # over part of the image's width only, its foot hidden against a field of like shade):
    # poses flown in fig 6 through the textured camera
    n, e = _fig6_pose(standoff_m, along_m)
    psi = FIG6_PSI_W + dpsi_deg * DEG
    img = _frame([FIG6_WALL], roll_deg, 0.0, math.degrees(psi), n, e)
    pipeline = _pipeline()
    m = pipeline.process(img, 0.0, roll_deg * DEG, 0.0, psi, ALT)
    # THEN one wall spanning the view (both edges clipped), psi - psi_w within 0.5 deg: the
    # top's coverage counts where the top is in view (main: undecided, no orientation, so
    # the side to follow it on was a coin toss)
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    assert ob.left_clipped and ob.right_clipped
    assert ob.kind.name == "WALL"
    assert ob.wall_relative_heading_rad == pytest.approx(dpsi_deg * DEG, abs=0.5 * DEG)


@pytest.mark.parametrize("standoff_m,along_m,dpsi_deg,roll_deg", [(154.6, 470.0, -22.0, 25.4),
                                                                  (86.8, 280.0, 19.4, -37.0),
                                                                  (101.6, -75.8, 12.3, -16.0),
                                                                  (126.4, 52.3, 22.4, -36.8)])
def test_a_textured_wall_seen_obliquely_rolled_has_its_vanishing_point_and_foot(standoff_m, along_m, dpsi_deg,
                                                                                roll_deg):
    # GIVEN fig 6's wall seen obliquely from poses flown in fig 6 through the textured
    # camera: clouds above its top, ground lines (roads, field edges, furrows) below its
    # foot, the renderer's surface bands on its face, the aircraft rolled
    n, e = _fig6_pose(standoff_m, along_m)
    psi = FIG6_PSI_W + dpsi_deg * DEG
    img = _frame([FIG6_WALL], roll_deg, 0.0, math.degrees(psi), n, e)
    pipeline = _pipeline(detection_range_m=FIG6_R_DET)
    pipeline.process(img, 0.0, roll_deg * DEG, 0.0, psi, ALT)
    # THEN the frame's one obstacle is a wall with psi - psi_w within 0.5 deg and its foot
    # line at the standoff within 2 % (main: a ground line's vanishing point, the foot
    # line a furrow 20-60 m off, so the wall's far end was flagged a real end within r_det)
    overlay = pipeline.last_overlay
    assert overlay is not None and overlay.detections is not None and len(overlay.detections.detections) == 1
    det = overlay.detections.detections[0]
    assert det.kind_evidence is not None and det.kind_evidence.name == "WALL"
    assert det.wall_relative_heading_rad == pytest.approx(dpsi_deg * DEG, abs=0.5 * DEG)
    assert det.foot is not None and det.foot.line_distance_m == pytest.approx(standoff_m, rel=0.02)


def test_a_textured_wall_whose_near_end_is_out_of_view_is_clipped_there_not_ended():
    # GIVEN a 150 m brick wall along psi_w = 60 deg starting at (150, 0), the aircraft 30 m
    # to its side and 40 m short of its start, heading psi_w + 10 deg, rolled 15 deg: the
    # near end 50 m away at -46.9 deg, outside the image (a texture edge of the face lies
    # within a few pixels of the image's left border)
    psi_w = 60.0 * DEG
    u = (math.cos(psi_w), math.sin(psi_w))
    start = (150.0, 0.0)
    end = (start[0] + 150.0 * u[0], start[1] + 150.0 * u[1])
    n, e = start[0] - 40.0 * u[0] - 30.0 * u[1], start[1] - 40.0 * u[1] + 30.0 * u[0]
    psi = psi_w + 10.0 * DEG
    wall = {"type": "wall", "points_ne_m": [list(start), list(end)], "height_m": 120.0}
    img = _frame([wall], 15.0, 0.0, math.degrees(psi), n, e)
    pipeline = _pipeline()
    m = pipeline.process(img, 0.0, 15.0 * DEG, 0.0, psi, ALT)
    # THEN one obstacle, clipped on the left (not ended at the texture edge: an end 50 m off
    # would be a real end within r_det), its right edge on the far end's bearing
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    far = math.atan2(end[1] - e, end[0] - n) - psi
    assert ob.left_clipped
    assert not ob.right_clipped and ob.right_bearing_rad == pytest.approx(far, abs=0.1 * DEG)


@pytest.mark.parametrize("surface_m,bearing_deg,sun_deg", [(70.0, 0.0, 200.0), (30.0, -25.0, 60.0)])
def test_a_near_shaded_concrete_cylinder_is_one_obstacle(surface_m, bearing_deg, sun_deg):
    # GIVEN an 18 m concrete cylinder (panel joints every 6 m, sun shading across it)
    # surface_m from its nearest point, the aircraft level
    radius = 18.0
    rho = radius + surface_m
    north, east = rho * math.cos(bearing_deg * DEG), rho * math.sin(bearing_deg * DEG)
    img = _frame([{"type": "cylinder", "center_ne_m": [north, east], "radius_m": radius, "height_m": 120.0}],
                 sun_azimuth_deg=sun_deg)
    m = _pipeline().process(img, 0.0, 0.0, 0.0, 0.0, ALT)
    # THEN one obstacle with its tangent bearings (4)-(5) (main: cut in two at a panel
    # joint a pixel from another edge); a tangent outside the image: clipped there
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    left, right = _tangents(north, east, radius)
    half_fov = 45.0 * DEG
    if left < -half_fov:
        assert ob.left_clipped
    else:
        assert ob.left_bearing_rad == pytest.approx(left, abs=0.1 * DEG)
    assert ob.right_bearing_rad == pytest.approx(right, abs=0.1 * DEG)


# A concrete cylinder near the aircraft on the open ground: where its silhouette edges cross
# a field of its own grey shade they fade, while its base lies below the view (from
# scripts/vision_accuracy's textured frames 418, 1031 and 1304 of seed 1, the other
# obstacles left out): scenery, sun, clouds, haze, hills; the aircraft's position, heading,
# roll and pitch; the cylinder's centre, radius and height.
FADING_EDGES = [
    ({"scenery_seed": 1, "sun_azimuth_deg": 298.6, "sun_elevation_deg": 26.8, "cloud_cover": 0.25,
      "visibility_m": 9650.0, "horizon": "hills", "horizon_distance_m": 573.0, "horizon_height_m": 19.1,
      "noise_sigma": 2.0, "exposure_gain": 0.8},
     (-724.2, -978.7, 2.655, -18.71, -3.40), ((-696.05, -993.48), 6.92, 144.0)),
    ({"scenery_seed": 1, "sun_azimuth_deg": 307.9, "sun_elevation_deg": 58.4, "cloud_cover": 0.6,
      "visibility_m": 8976.0, "horizon": "hills", "horizon_distance_m": 746.0, "horizon_height_m": 11.0,
      "noise_sigma": 2.0, "exposure_gain": 0.8},
     (1471.71, -490.0, 83.537, -1.42, 0.77), ((1500.69, -447.56), 12.54, 135.6)),
    ({"scenery_seed": 1, "sun_azimuth_deg": 254.1, "sun_elevation_deg": 68.3, "cloud_cover": 0.25,
      "visibility_m": 16780.0, "horizon": "hills", "horizon_distance_m": 358.0, "horizon_height_m": 18.0,
      "noise_sigma": 1.5, "blur_px": 0.5, "exposure_gain": 0.7},
     (954.52, 1220.43, 166.742, 6.93, -0.15), ((917.25, 1214.39), 9.73, 106.0)),
]


def _cylinder_frame(look: dict, pose: tuple, cylinder: tuple) -> tuple:
    """The textured frame of one cylinder ((centre NE, radius, height)) seen from ``pose``
    ((north, east, heading, roll, pitch), deg) in ``look``: (image, range to its centre,
    its centre's bearing, the image row of its base's nearest point, atan(h / (rho - R))
    below the horizon)."""
    north, east, heading_deg, roll_deg, pitch_deg = pose
    (cn, ce), radius, height = cylinder
    img = _frame([{"type": "cylinder", "center_ne_m": [cn, ce], "radius_m": radius, "height_m": height}],
                 roll_deg, pitch_deg, heading_deg, north, east, **look)
    rho = math.hypot(cn - north, ce - east)
    eta = math.atan2(ce - east, cn - north) - heading_deg * DEG
    eta = math.atan2(math.sin(eta), math.cos(eta))
    camera = CameraModel.from_config(cfg.Camera(), cfg.Sensor())
    _, v = camera.bearing_to_pixel(eta, -math.atan(ALT / (rho - radius)), roll_deg * DEG, pitch_deg * DEG)
    return img, rho, eta, float(v)


@pytest.mark.parametrize("look,pose,cylinder", FADING_EDGES)
def test_a_near_cylinder_whose_edges_fade_above_its_base_below_the_view_is_reported(look, pose, cylinder):
    # GIVEN a concrete cylinder 25-40 m from its nearest point whose silhouette edges fade
    # against a field of its shade at 5-9 deg below the horizon (main read 250-550 m from
    # where they end, beyond r_det = 100 m by 2 of its 25 % sigmas: not reported)
    img, rho, eta, base_v = _cylinder_frame(look, pose, cylinder)
    _, _, heading_deg, roll_deg, pitch_deg = pose
    radius = cylinder[1]
    # ... and its base's nearest point, atan(h / (rho - R)) below the horizon, below the view
    assert rho - radius < 50.0 and base_v > cfg.Camera().height_px
    pipeline = _pipeline(detection_range_m=100.0)
    m = pipeline.process(img, 0.0, roll_deg * DEG, pitch_deg * DEG, heading_deg * DEG, ALT)
    # THEN it is reported, unranged (the surface between its edges runs on out of the view,
    # so does its base: a foot below the view is near), on its tangent bearings (4)-(5)
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    half = math.asin(radius / rho)
    assert ob.left_bearing_rad == pytest.approx(eta - half, abs=0.1 * DEG)
    assert ob.right_bearing_rad == pytest.approx(eta + half, abs=0.1 * DEG)
    assert ob.range_m is None


def test_a_near_cylinder_clipped_by_the_border_whose_edge_fades_is_reported():
    # GIVEN a concrete cylinder 35 m from its nearest point, 10.8 m radius, filling the
    # view's right side (its right tangent beyond the border), whose left edge fades against
    # a track of its shade 6.5 deg below the horizon (main ranged it through that edge's end,
    # 361 m: not reported; scripts/vision_accuracy's textured frame 736 of seed 1)
    north, east, heading_deg, roll_deg, pitch_deg = -37.19, 1088.15, 12.871, 13.05, -8.41
    cn, ce, radius = -11.41, 1125.78, 10.78
    img = _frame([{"type": "cylinder", "center_ne_m": [cn, ce], "radius_m": radius, "height_m": 138.3}],
                 roll_deg, pitch_deg, heading_deg, north, east, scenery_seed=1, sun_azimuth_deg=263.5,
                 sun_elevation_deg=18.8, cloud_cover=0.6, visibility_m=19700.0)
    rho = math.hypot(cn - north, ce - east)
    eta = math.atan2(ce - east, cn - north) - heading_deg * DEG
    pipeline = _pipeline(detection_range_m=100.0)
    m = pipeline.process(img, 0.0, roll_deg * DEG, pitch_deg * DEG, heading_deg * DEG, ALT)
    # THEN it is reported, unranged (the surface beside its edge runs on out of the view),
    # its left edge on the tangent (4), clipped on the right
    assert m is not None and len(m.obstacles) == 1
    ob = m.obstacles[0]
    assert ob.left_bearing_rad == pytest.approx(eta - math.asin(radius / rho), abs=0.1 * DEG)
    assert ob.right_clipped and ob.range_m is None


# Concrete cylinders 64-81 m off whose edges fade against green fields of their grey's
# luminance, their bases in view (from sitl.range_eval's textured frames 98 and 120 of seed 1).
FADING_EDGES_BASE_IN_VIEW = [
    ({"scenery_seed": 1, "sun_azimuth_deg": 157.4, "sun_elevation_deg": 60.3, "cloud_cover": 0.6,
      "visibility_m": 9937.0, "horizon": "hills", "horizon_distance_m": 486.0, "horizon_height_m": 16.8,
      "noise_sigma": 1.5, "blur_px": 0.5, "exposure_gain": 0.7},
     (1153.41, -1440.9, -4.205, 6.35, -5.70), ((1228.49, -1424.59), 12.48, 73.1)),
    ({"scenery_seed": 0, "sun_azimuth_deg": 159.6, "sun_elevation_deg": 69.7, "cloud_cover": 0.6,
      "visibility_m": 7700.0, "horizon": "treeline", "horizon_distance_m": 822.0, "horizon_height_m": 38.3},
     (-1712.72, 1970.8, -111.889, -0.54, 3.49), ((-1750.75, 1887.1), 11.3, 124.6)),
]


@pytest.mark.parametrize("look,pose,cylinder", FADING_EDGES_BASE_IN_VIEW)
def test_a_cylinder_whose_edges_fade_above_its_base_in_view_keeps_its_range(look, pose, cylinder):
    # GIVEN a concrete cylinder whose edges fade against a field of its grey's luminance,
    # its base in view against the green ground in front (the same luminance: in grey the
    # surface would seem to run on out of the view; its colour ends at the base)
    img, _, _, base_v = _cylinder_frame(look, pose, cylinder)
    _, _, heading_deg, roll_deg, pitch_deg = pose
    assert base_v < cfg.Camera().height_px - 10  # the base in view
    m = _pipeline().process(img, 0.0, roll_deg * DEG, pitch_deg * DEG, heading_deg * DEG, ALT)
    # THEN the surface is not taken to run on out of the view: the cylinder keeps a range
    # (its edges', as on main: 114 and 145 m, with their disagreement as the 1-sigma)
    assert m is not None and len(m.obstacles) == 1
    assert m.obstacles[0].range_m is not None
