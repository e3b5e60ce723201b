"""The detection-range gate with all of a track's range information (issue 8): the foot
and the motion cues fused (companion.vision.ranging.fuse_ranges, the tracker's two
filters), a foot outlier held out, a wall's nearest point from its two ranged ends, and a
sliver between two edges that does not cut an obstacle in two.

Expected values come from the geometry: a cylinder of radius R whose centre is at range
rho looks w = 2 asin(R / rho) wide and closes at rho_dot = -V cos(eta_c) (eq (2)); its
nearest point is at rho - R; a static point at range rho and bearing eta has lambda_dot =
V sin(eta) / rho (eq (3)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import config as cfg
from companion.config import TrackerConfig
from companion.messages import Foot, ObstacleKind, ObstacleObservation
from companion.navigation import real_end_fix
from companion.vision import CameraModel, Detection, Tracker, VisionPipeline
from companion.vision.detector import EdgeDetector
from companion.vision.kind import ranged_kind
from companion.vision.ranging import RangeEstimate, fuse_ranges, segment_range
from sitl.camera import CameraPose, Renderer
from sitl.world import World

V = 15.0
FPS = 30.0


def D(deg: float) -> float:
    return math.radians(deg)


# ----------------------------------------------------------------------------- fusing foot and motion


def test_agreeing_foot_and_motion_ranges_are_combined_by_inverse_variance():
    # GIVEN a foot of 100 +- 2 m and a motion range of 104 +- 4 m (1 combined sigma apart)
    fused = fuse_ranges(RangeEstimate(100.0, 2.0), RangeEstimate(104.0, 4.0), 3.0)
    # THEN the inverse-variance mean (100/4 + 104/16) / (1/4 + 1/16) = 100.8 m, 1-sigma
    # 1 / sqrt(1/4 + 1/16) = 1.789 m
    assert fused is not None
    assert fused.range_m == pytest.approx(100.8)
    assert fused.sigma_m == pytest.approx(1.0 / math.sqrt(0.25 + 0.0625))


@pytest.mark.parametrize("foot_m", [90.0, 400.0])
def test_a_foot_disagreeing_with_the_motion_range_gives_way_to_it_either_side(foot_m):
    # GIVEN a motion range of 250 +- 25 m and a foot 0.2 m sigma far outside 3 combined sigma
    # (a ground line in front of the base at 90 m; a ring higher up at 400 m)
    motion = RangeEstimate(250.0, 25.0)
    fused = fuse_ranges(RangeEstimate(foot_m, 0.2), motion, 3.0)
    # THEN the motion range, with its own sigma
    assert fused == motion


def test_one_range_alone_is_taken_as_it_is_and_none_gives_none():
    foot, motion = RangeEstimate(80.0, 1.0), RangeEstimate(81.0, 5.0)
    assert fuse_ranges(foot, None, 3.0) == foot
    assert fuse_ranges(None, motion, 3.0) == motion
    assert fuse_ranges(None, None, 3.0) is None


def test_a_wall_between_two_ranged_ends_is_as_near_as_its_nearest_point():
    # GIVEN a wall along north = 100 m from east -50 to +80 m: its ends at range
    # hypot(100, 50) +- 3 m and hypot(100, 80) +- 4 m, bearings atan2(-50, 100) and atan2(80, 100)
    left = RangeEstimate(math.hypot(100.0, 50.0), 3.0)
    right = RangeEstimate(math.hypot(100.0, 80.0), 4.0)
    got, bearing = segment_range(left, math.atan2(-50.0, 100.0), right, math.atan2(80.0, 100.0))
    # THEN its nearest point is the foot of the perpendicular, 100 m, u = 50/130 of the way
    # from the left end; to first order it moves by n . dP(u), n = north: 1-sigma
    # hypot((1 - u) cos(eta_l) 3, u cos(eta_r) 4)
    u = 50.0 / 130.0
    assert got.range_m == pytest.approx(100.0)
    assert bearing == pytest.approx(0.0, abs=1e-12)
    assert got.sigma_m == pytest.approx(math.hypot((1.0 - u) * 100.0 / math.hypot(100.0, 50.0) * 3.0,
                                                   u * 100.0 / math.hypot(100.0, 80.0) * 4.0))
    # AND a wall from (100, 20) to (150, 60) (both ends right of the nose) is nearest at
    # its near end, with that end's sigma
    near, bearing = segment_range(RangeEstimate(math.hypot(100.0, 20.0), 1.5), math.atan2(20.0, 100.0),
                         RangeEstimate(math.hypot(150.0, 60.0), 1.0), math.atan2(60.0, 150.0))
    assert near.range_m == pytest.approx(math.hypot(100.0, 20.0))
    assert near.sigma_m == pytest.approx(1.5)
    assert bearing == pytest.approx(math.atan2(20.0, 100.0))


# ----------------------------------------------------------------------------- the kind from ranges


def _edges_of_cylinder(rho: float, radius: float, sigma_edge: float):
    """A cylinder centred dead ahead at rho: both edges at the tangent length
    sqrt(rho^2 - R^2), bearings -+ asin(R / rho)."""
    beta = math.asin(radius / rho)
    tangent = math.sqrt(rho * rho - radius * radius)
    return RangeEstimate(tangent, sigma_edge), -beta, RangeEstimate(tangent, sigma_edge), beta


@pytest.mark.parametrize(("rho", "radius"), [(150.0, 20.0), (60.0, 25.0), (300.0, 40.0)])
def test_a_cylinders_foot_and_tangent_points_fit_a_cylinder_not_a_wall(rho, radius):
    # GIVEN a cylinder's nearest point rho - R by its foot (0.5 % sigma) and its edges at
    # the tangent length by parallax (5 % sigma)
    left, eta_l, right, eta_r = _edges_of_cylinder(rho, radius, 0.05 * rho)
    nearest = RangeEstimate(rho - radius, 0.005 * rho)
    # THEN a cylinder (a wall between those edges would be nearest at T cos(beta))
    assert ranged_kind(nearest, left, eta_l, right, eta_r, 3.0) is ObstacleKind.CYLINDER


def test_a_broadside_wall_and_an_oblique_one_fit_a_wall_not_a_cylinder():
    # GIVEN a wall across the nose 100 m away from east -30 to +30 m: its ends at hypot(100,
    # 30), its nearest point (the foot) at 100 m
    end = math.hypot(100.0, 30.0)
    beta = math.atan2(30.0, 100.0)
    got = ranged_kind(RangeEstimate(100.0, 0.5), RangeEstimate(end, 5.0), -beta, RangeEstimate(end, 5.0), beta, 3.0)
    # THEN a wall (a cylinder with those tangent points would be nearest at
    # T (1 - sin beta) / cos beta = 77 m)
    assert got is ObstacleKind.WALL
    # AND a wall seen obliquely, its ends 120 m and 200 m away at -10 and +20 deg: its two
    # ends' ranges differ (a cylinder's tangent lengths are equal)
    left, right = RangeEstimate(120.0, 5.0), RangeEstimate(200.0, 8.0)
    seg, _ = segment_range(left, D(-10.0), right, D(20.0))
    assert ranged_kind(RangeEstimate(seg.range_m, 0.5), left, D(-10.0), right, D(20.0), 3.0) is ObstacleKind.WALL


def test_a_thin_far_obstacle_fits_both_and_is_left_to_its_outline():
    # GIVEN a cylinder R = 3 m at 300 m (half-width 0.57 deg), edges ranged to 5 %: the two
    # models' nearest points T cos(beta) and T (1 - sin beta) / cos beta differ by 3 m,
    # under the edges' 15 m sigma
    left, eta_l, right, eta_r = _edges_of_cylinder(300.0, 3.0, 15.0)
    assert ranged_kind(RangeEstimate(297.0, 1.5), left, eta_l, right, eta_r, 3.0) is None
    # AND a degenerate width (the edges swapped or equal) gives nothing
    assert ranged_kind(RangeEstimate(297.0, 1.5), left, 0.0, right, 0.0, 3.0) is None


# ----------------------------------------------------------------------------- in the tracker


def _cylinder(n: float, centre_n: float, radius: float, foot_m: float | None, sigma_m: float = 0.3) -> Detection:
    """The aircraft at (n, 0) heading north; a cylinder centred at (centre_n, 20 m east)."""
    rho = math.hypot(centre_n - n, 20.0)
    eta = math.atan2(20.0, centre_n - n)
    half = math.asin(radius / rho)
    foot = None if foot_m is None else Foot(foot_m, sigma_m)
    return Detection(eta - half, eta + half, False, False, ObstacleKind.CYLINDER, 1.0, None, foot)


def _fly(tracker: Tracker, centre_n: float, radius: float, foot_of, seconds: float = 3.0):
    out = []
    for k in range(int(seconds * FPS)):
        t = k / FPS
        n = V * t
        truth = math.hypot(centre_n - n, 20.0) - radius
        out.append((t, truth, tracker.update(t, (_cylinder(n, centre_n, radius, foot_of(t, truth)),), 0.0, V)[0]))
    return out


def test_a_far_cylinder_whose_foot_reads_a_ground_line_in_front_stays_far():
    # GIVEN a cylinder R = 20 m whose nearest point starts 260 m away, seen with its true
    # foot for 1.5 s, then for 1.5 s with a "foot" 170 m nearer (a ground line in front of
    # its base) that moves with the ground (closing at V like a static point)
    tracker = Tracker()
    out = _fly(tracker, 280.0, 20.0, lambda t, truth: truth if t < 1.5 else truth - 170.0)
    # THEN once the motion cues range it (parallax and time to contact, confirmed), the
    # reported range is never brought near the ground line: every late frame within 3
    # sigma of the truth, and beyond r_det = 100 m by 2 sigma (the pipeline's gate)
    late = [(truth, ob) for t, truth, ob in out if t >= 2.0]
    for truth, ob in late:
        assert ob.range_m is not None and ob.range_sigma_m is not None
        assert abs(ob.range_m - truth) <= 3.0 * ob.range_sigma_m
        assert ob.range_m - 2.0 * ob.range_sigma_m > 100.0


def test_a_near_cylinder_whose_foot_reads_far_is_reported_near():
    # GIVEN a cylinder R = 10 m whose nearest point starts 80 m away, its "foot" read 150 m
    # farther in every frame (a ring of bark taken for the base)
    tracker = Tracker()
    out = _fly(tracker, 90.0, 10.0, lambda t, truth: truth + 150.0, seconds=2.0)
    # THEN once the motion cues range it, it is reported near: within 3 sigma of the truth
    late = [(truth, ob) for t, truth, ob in out if t >= 1.0]
    for truth, ob in late:
        assert ob.range_m is not None and ob.range_sigma_m is not None
        assert abs(ob.range_m - truth) <= 3.0 * ob.range_sigma_m
        assert ob.range_m + 2.0 * ob.range_sigma_m < 100.0


def test_a_near_cylinders_far_foot_refuted_by_parallax_is_not_taken_when_its_edge_clips():
    # GIVEN a cylinder R = 10 m whose nearest point starts 80 m away, its "foot" read 150 m
    # farther in every frame (a ground line behind its base), ranged near by its motion cues
    # for 2 s; THEN its left edge is clipped by the border for 1.5 s (the aircraft turning
    # toward it), so that neither its centre nor its width is sampled: the motion range
    # coasts for RANGE_COAST_S and lapses
    tracker = Tracker()
    foot_of = lambda t, truth: truth + 150.0  # noqa: E731
    out = _fly(tracker, 90.0, 10.0, foot_of, seconds=2.0)
    assert out[-1][2].range_m is not None and abs(out[-1][2].range_m - out[-1][1]) < 5.0
    border = -D(45.0)
    late = []
    for k in range(int(2.0 * FPS), int(3.5 * FPS)):
        t = k / FPS
        n = V * t
        truth = math.hypot(90.0 - n, 20.0) - 10.0
        full = _cylinder(n, 90.0, 10.0, foot_of(t, truth))
        det = Detection(border, full.right_bearing_rad, True, False, ObstacleKind.CYLINDER, 1.0, None, full.foot)
        late.append((t, truth, tracker.update(t, (det,), 0.0, V)[0]))
    # THEN while the motion range coasts it stays near the truth, and once it has lapsed the
    # track has no range (reported as near by the pipeline's gate), never the refuted foot
    for _, truth, ob in late:
        if ob.range_m is not None:
            assert ob.range_sigma_m is not None
            assert abs(ob.range_m - truth) <= 3.0 * ob.range_sigma_m + 1.0
    assert late[-1][2].range_m is None


def test_a_single_foot_outlier_is_held_out_and_a_lasting_one_restarts_the_filter():
    # GIVEN no airspeed (the foot alone ranges), a static obstacle approached at V, its foot
    # 120 m at t = 0 with 0.5 m sigma, foot_outlier_frames 3
    tracker = Tracker(TrackerConfig(foot_outlier_frames=3))

    def at(k: int, offset_m: float = 0.0):
        t = k / FPS
        det = Detection(-0.1, 0.1, False, False, ObstacleKind.CYLINDER, 1.0, None, Foot(120.0 - V * t + offset_m, 0.5))
        return tracker.update(t, (det,))[0]

    for k in range(30):
        ob = at(k)
    # WHEN one frame's foot reads 60 m nearer THEN the report stays on the approach
    truth = 120.0 - V * 30 / FPS
    ob = at(30, -60.0)
    assert ob.range_m == pytest.approx(truth, abs=1.0)
    # AND a good frame after it clears the count; two more outliers are still held out
    at(31)
    assert at(32, -60.0).range_m == pytest.approx(120.0 - V * 32 / FPS, abs=1.0)
    assert at(33, -60.0).range_m == pytest.approx(120.0 - V * 33 / FPS, abs=1.0)
    # AND the third in a row restarts the filter at the new foot (the nearer, here)
    assert at(34, -60.0).range_m == pytest.approx(120.0 - V * 34 / FPS - 60.0, abs=0.01)


def test_a_cylinder_filling_the_view_is_not_flipped_to_a_wall_by_its_outline():
    # GIVEN a track established as a cylinder over 60 frames (outline evidence 2 px each)
    tracker = Tracker()
    for k in range(60):
        ob = tracker.update(k / FPS, (Detection(D(-10.0), D(10.0), False, False, ObstacleKind.CYLINDER, 2.0,
                                                None),))[0]
    assert ob.kind is ObstacleKind.CYLINDER
    # WHEN it comes close and fills the view (both edges clipped) with its base arc taken for
    # a line (wall evidence 5 px a frame) for 2 s
    kinds = []
    for k in range(60, 120):
        det = Detection(D(-45.0), D(45.0), True, True, ObstacleKind.WALL, 5.0, 0.0)
        kinds.append(tracker.update(k / FPS, (det,))[0].kind)
    # THEN it stays a cylinder
    assert set(kinds) == {ObstacleKind.CYLINDER}
    # AND a new obstacle first seen filling the view with a wall's outline is a wall (no
    # cylinder established)
    fresh = Tracker().update(0.0, (Detection(D(-45.0), D(45.0), True, True, ObstacleKind.WALL, 5.0, 0.0),))[0]
    assert fresh.kind is ObstacleKind.WALL


# ----------------------------------------------------------------------------- a sliver between two edges


def _camera() -> CameraModel:
    c = cfg.MissionConfig(scenario="gate", mission={"waypoints_ne_m": [[0.0, 0.0]]})
    return CameraModel.from_config(c.camera, c.sensor)


@pytest.mark.parametrize("sky_beyond", [False, True])
def test_a_sliver_between_two_edges_does_not_cut_an_obstacle_in_two(sky_beyond):
    # GIVEN edges at -5, 0 and 0.05 deg (the last two one texture edge found twice, less
    # than a bin apart: too narrow to show the horizon) and 5 deg, the horizon hidden from
    # -5 to 5 deg (or, with sky_beyond, from -5 to 0.05 deg only, sky beyond)
    detector = EdgeDetector(_camera())
    edges = [(D(-5.0), None), (D(0.0), None), (D(0.05), None), (D(5.0), None)]
    n = detector._n_bins
    hidden_to = 0.05 if sky_beyond else 5.0
    cover = np.ones(n, dtype=bool)
    cover[detector._bin_of(D(-5.0), 0, n):detector._bin_of(D(hidden_to), 0, n) + 1] = False
    empty = np.empty(0)
    found = detector._obstacles(edges, (D(-40.0), D(40.0)), cover, 0, empty, empty, None)
    # THEN one obstacle from -5 to 5 deg (without the sky beyond), or from -5 to 0.05 deg (the
    # sliver joins the obstacle it touches: its wider extent, the safe side)
    assert [(round(math.degrees(d.left_bearing_rad), 3), round(math.degrees(d.right_bearing_rad), 3))
            for d in found] == ([(-5.0, 0.05)] if sky_beyond else [(-5.0, 5.0)])


# ----------------------------------------------------------------------------- rendered frames


def test_a_far_textured_cylinder_flown_at_is_tracked_not_reported_and_a_near_one_is():
    # GIVEN the textured scene at 50 m, r_det = 100 m, the aircraft flying north at 15 m/s,
    # a cylinder R = 20 m (fig 5's) 5 m east of the track whose nearest point starts 240 m
    # away, and another whose nearest point starts 75 m away, 1.5 s each
    config = cfg.MissionConfig(scenario="gate", mission={"waypoints_ne_m": [[0.0, 0.0]]},
                               camera={"scene": "textured"}, sensor={"detection_range_m": 100.0})
    for start_m, expect_reported in ((240.0, False), (75.0, True)):
        ob = {"type": "cylinder", "center_ne_m": [start_m + 20.0, 5.0], "radius_m": 20.0, "height_m": 120.0}
        world = World.from_config(cfg.World.model_validate({"obstacles": [ob]}), 50.0)
        renderer = Renderer(config.camera, config.sensor, world)
        pipeline = VisionPipeline(CameraModel(renderer.intrinsics, 0.0), tracker=Tracker(config.tracker),
                                  checks=config.vision, detection_range_m=100.0)
        reports = []
        for k in range(45):
            t = k / FPS
            m = pipeline.process(renderer.render(CameraPose(V * t, 0.0, 50.0, 0.0, 0.0, 0.0)), t, 0.0, 0.0, 0.0,
                                 50.0, V)
            assert m is not None
            reports.append(m.obstacles)
        # THEN the far one is reported in no frame, and the near one in every frame, as one
        # obstacle (a cylinder)
        if expect_reported:
            assert all(len(obs) == 1 and obs[0].kind is ObstacleKind.CYLINDER for obs in reports)
        else:
            assert not any(reports)


# ----------------------------------------------------------------------------- a foot line the track disagrees with


def _gate_pipeline(r_det_m: float) -> VisionPipeline:
    """The default mission's pipeline with detection range ``r_det_m``, for its range gate."""
    c = cfg.MissionConfig(scenario="gate", mission={"waypoints_ne_m": [[0.0, 0.0]]})
    return VisionPipeline(CameraModel.from_config(c.camera, c.sensor), tracker=Tracker(c.tracker),
                          checks=c.vision, detection_range_m=r_det_m)


def test_a_wall_foot_line_farther_than_the_track_is_dropped_and_its_end_ranged_by_parallax():
    # GIVEN a wall tracked at 60 +- 2 m whose left end is ranged by parallax at 60 +- 2 m,
    # r_det 100 m, and a foot line in this frame 500 m off (a ground line far beyond it)
    pipeline = _gate_pipeline(100.0)
    far_line = Foot(range_m=500.0, range_sigma_m=10.0, line_normal_bearing_rad=D(-10.0), line_distance_m=500.0)
    ob = ObstacleObservation(
        track_id=1, kind=ObstacleKind.WALL, left_bearing_rad=D(-20.0), right_bearing_rad=D(30.0),
        right_clipped=True, wall_relative_heading_rad=D(40.0), left_range_m=60.0, left_range_sigma_m=2.0,
        range_m=60.0, range_sigma_m=2.0, foot=far_line,
    )
    # WHEN the detection-range policy reports it
    (out,) = pipeline._within_detection_range((ob,))
    # THEN the line is not passed on, the left end (60 + 2 sigma + margin < 100 m) is a real
    # end, and the brain ranges that end by its parallax range, not at ~500 / cos(10 deg) m
    # on the line
    assert out.foot is None and out.left_real_end and not out.right_real_end
    assert real_end_fix(out, 1) == (60.0, 2.0)
    # AND with the line agreeing with the track (60 m), the line cuts the wall as before
    near_line = Foot(range_m=60.0, range_sigma_m=1.0, line_normal_bearing_rad=D(-10.0), line_distance_m=59.0)
    (cut,) = pipeline._within_detection_range((ObstacleObservation(
        track_id=1, kind=ObstacleKind.WALL, left_bearing_rad=D(-20.0), right_bearing_rad=D(30.0),
        right_clipped=True, wall_relative_heading_rad=D(40.0), range_m=60.0, range_sigma_m=2.0, foot=near_line),))
    assert cut.foot is near_line


def test_a_wall_whose_foot_is_within_r_det_is_reported_whatever_its_track_range_says():
    # GIVEN r_det 100 m and a wall and a cylinder both tracked at 300 +- 5 m, whose feet in
    # this frame read 60 +- 2 m
    pipeline = _gate_pipeline(100.0)
    line = Foot(range_m=60.0, range_sigma_m=2.0, line_normal_bearing_rad=D(0.0), line_distance_m=60.0)
    wall = ObstacleObservation(
        track_id=1, kind=ObstacleKind.WALL, left_bearing_rad=D(-20.0), right_bearing_rad=D(20.0),
        left_clipped=True, right_clipped=True, wall_relative_heading_rad=D(90.0), range_m=300.0, range_sigma_m=5.0,
        foot=line)
    cylinder = ObstacleObservation(
        track_id=2, kind=ObstacleKind.CYLINDER, left_bearing_rad=D(30.0), right_bearing_rad=D(32.0),
        range_m=300.0, range_sigma_m=5.0, foot=Foot(range_m=60.0, range_sigma_m=2.0))
    # WHEN the detection-range policy reports them
    reported = pipeline._within_detection_range((wall, cylinder))
    # THEN the wall is (its foot within r_det: errs near), the cylinder is not (its track's
    # motion range, 300 - 2 x 5 m, beyond r_det, as the gate over frames wants)
    assert [ob.track_id for ob in reported] == [1]


def test_a_wall_clipped_by_the_border_is_as_near_as_its_foot_line():
    # GIVEN r_det 80 m and a wall clipped at the left border, its foot line 56 m off
    # (abeam), the nearest foot point in view 180 m off and its track at 180 +- 1 m: fig 6's
    # wall at t = 8.3 s, followed at its standoff with a sliver of it in the view's corner
    pipeline = _gate_pipeline(80.0)
    line = Foot(range_m=180.0, range_sigma_m=0.7, line_normal_bearing_rad=D(-90.0), line_distance_m=56.0)
    wall = ObstacleObservation(
        track_id=1, kind=ObstacleKind.WALL, left_bearing_rad=D(-45.0), right_bearing_rad=D(-28.0),
        left_clipped=True, wall_relative_heading_rad=D(0.0), range_m=180.0, range_sigma_m=0.7, foot=line)
    # WHEN the detection-range policy reports it
    # THEN it is reported (the wall runs on out of view, as near as 56 m), and the same wall
    # seen whole (not clipped) is not (its nearest point in view is its nearest, 180 m)
    assert [ob.track_id for ob in pipeline._within_detection_range((wall,))] == [1]
    whole = ObstacleObservation(
        track_id=1, kind=ObstacleKind.WALL, left_bearing_rad=D(-40.0), right_bearing_rad=D(-28.0),
        wall_relative_heading_rad=D(0.0), range_m=180.0, range_sigma_m=0.7, foot=line)
    assert pipeline._within_detection_range((whole,)) == ()
