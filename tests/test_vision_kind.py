"""Cylinder or wall (companion.vision.kind): the outline looked for between the silhouette
edges' ends, and the kind from ranges decided only where the ranges tell the two models
apart (issue 8: fig 5's cylinders taken for walls through the textured camera).

Expected values come from the geometry: a cylinder of radius R whose centre is at range
rho has half-width beta = asin(R / rho), tangent length T = rho cos(beta) and its
nearest point at rho - R; its top circle, h above the camera, is seen at tan(elevation)
h / T at its edges and h / (rho - R) at its centre.
"""

from __future__ import annotations

import math

import pytest

from companion import config as cfg
from companion.config import load_config
from companion.messages import ObstacleKind
from companion.vision import CameraModel, Detection, Tracker, VisionPipeline
from companion.vision.kind import outline_bound, ranged_kind
from companion.vision.ranging import RangeEstimate, segment_range
from sitl.camera import CameraPose, Renderer
from sitl.world import World

V = 15.0
FPS = 30.0
ALT = 50.0


def D(deg: float) -> float:
    return math.radians(deg)


# ----------------------------------------------------------------------------- the outline's bound


@pytest.mark.parametrize(("rho", "radius", "h"), [(640.0, 20.0, 70.0), (60.0, 25.0, 70.0), (150.0, 20.0, -50.0)])
def test_a_cylinders_arc_reaches_the_bound_of_its_edges_ends_and_no_further(rho, radius, h):
    # GIVEN a cylinder's top (h > 0) or base (h < 0) circle seen from its axis' side: at
    # its edges tan(el) = h / T, at its centre h / (rho - R)
    beta = math.asin(radius / rho)
    t_edge, t_centre = h / (rho * math.cos(beta)), h / (rho - radius)
    # THEN the bound from its edges' ends is its centre's, exactly (no tolerance)
    assert outline_bound(t_edge, beta, 0.0) == pytest.approx(t_centre, rel=1e-9)
    # AND a tolerance widens it away from the horizon by that much elevation
    assert math.atan(abs(outline_bound(t_edge, beta, D(0.5)))) == pytest.approx(math.atan(abs(t_centre)) + D(0.5))


def test_a_walls_line_between_its_ends_stays_within_the_bound():
    # GIVEN a wall 70 m above the camera's height at D = 100 m, its normal at 10 deg, seen
    # from -15 to 25 deg (its top t = (h / D) cos(eta - eta_n), highest at the normal)
    h, dist, eta_n = 70.0, 100.0, D(10.0)
    a, b = D(-15.0), D(25.0)
    ends = [h / dist * math.cos(e - eta_n) for e in (a, b)]
    # THEN its highest point is within the bound from its higher end
    assert h / dist <= outline_bound(max(ends), 0.5 * (b - a), 0.0)


# ----------------------------------------------------------------------------- the kind from ranges


def test_ranges_that_cannot_tell_a_thin_far_cylinder_from_a_wall_decide_nothing():
    # GIVEN fig 5's cylinder 1 at 660 m (half-width 1.65 deg) through the textured camera:
    # edges ranged by parallax at 691 +- 60 and 679 +- 47 m (T = 680 m), its foot misread
    # at 873 +- 49 m. The two models' nearest points (664 and 679 m) are 15 m apart,
    # under the 1-sigmas; the foot fits neither, the wall's by 2.9 sigma, the cylinder's by 3.4
    got = ranged_kind(RangeEstimate(873.0, 49.0), RangeEstimate(691.0, 60.0), D(15.0), RangeEstimate(679.0, 47.0),
                      D(18.3), 3.0)
    # THEN no kind (main: a wall, 2 px a frame, and the track followed as a wall)
    assert got is None


@pytest.mark.parametrize(("foot_m", "left_m", "eta_l_deg", "eta_r_deg"), [(295.0, 359.0, 17.6, 26.5),
                                                                        (296.0, 362.0, 17.3, 26.4)])
def test_an_edge_ranged_on_an_obstacle_behind_does_not_make_a_cylinder_a_wall(foot_m, left_m, eta_l_deg, eta_r_deg):
    # GIVEN fig 5's cylinder 0, 295 m away, with cylinder 1 (740 m) just beyond its left
    # edge in the same extent (frames 3.0 and 3.2 s of the flight): its foot 1 m sigma, its
    # right edge (its own tangent point, T = 311 m) 309 +- 5 m, its left edge (cylinder
    # 1's, misranged by the switch) 359-362 +- 12 m
    foot, left, right = RangeEstimate(foot_m, 1.0), RangeEstimate(left_m, 12.0), RangeEstimate(309.0, 5.0)
    eta_l, eta_r = D(eta_l_deg), D(eta_r_deg)
    # WHEN judged: the edges are apart (4 sigma: not one tangent length) and the foot 2.5-2.7
    # sigma nearer than the wall's nearest point (its right end), but 1.5-2.3 sigma from
    # the nearest point of the cylinder tangent to the right edge alone,
    # T (1 - sin beta) / cos beta
    seg, _ = segment_range(left, eta_l, right, eta_r)
    assert 2.4 < (seg.range_m - foot.range_m) / math.hypot(seg.sigma_m, foot.sigma_m) < 2.8
    # THEN no kind (main: a wall, 2 px a frame: the track flipped to a wall in 0.5 s)
    assert ranged_kind(foot, left, eta_l, right, eta_r, 3.0) is None


def test_ranges_that_fit_one_model_far_better_still_decide():
    # GIVEN a broadside wall 100 m off from -30 to 30 m (ends at hypot(100, 30)) and a
    # cylinder R = 20 m at rho = 150 m, ranged at 0.5 % (foot) and 5 % (edges)
    end = math.hypot(100.0, 30.0)
    beta = math.atan2(30.0, 100.0)
    wall = ranged_kind(RangeEstimate(100.0, 0.5), RangeEstimate(end, 5.0), -beta, RangeEstimate(end, 5.0), beta, 3.0)
    b = math.asin(20.0 / 150.0)
    t = 150.0 * math.cos(b)
    cyl = ranged_kind(RangeEstimate(130.0, 0.75), RangeEstimate(t, 7.5), -b, RangeEstimate(t, 7.5), b, 3.0)
    # THEN a wall and a cylinder
    assert (wall, cyl) == (ObstacleKind.WALL, ObstacleKind.CYLINDER)


# ----------------------------------------------------------------------------- rendered frames, over frames


FIG5_POSES = [
    # (north, east, heading deg, roll deg) flown in fig 5 through the textured camera, and
    # the cylinder (its index in the file) that the outline took for a wall there, m away
    ((-94.9, -0.1, -3.47, -27.66), 2, 1028.0),
    ((372.3, -152.4, 12.78, -6.83), 2, 695.0),
    ((519.3, -98.2, 77.53, 16.45), 3, 1027.0),
    ((993.8, 33.5, 29.58, -7.62), 3, 624.0),
    ((1060.3, 58.5, 41.3, 18.48), 3, 572.0),
]


@pytest.fixture(scope="module")
def fig5():
    return load_config("configs/paper_fig5_waypoints.yaml", {"sensor.kind": "vision", "camera.scene": "textured"})


@pytest.mark.parametrize(("pose", "index", "range_m"), FIG5_POSES)
def test_fig5s_far_cylinders_under_clouds_are_never_taken_for_walls(fig5, pose, index, range_m):
    # GIVEN fig 5's world through the textured camera (clouds, haze, ground lines), the
    # aircraft at a pose flown in fig 5, flying on straight at 15 m/s for 0.2 s (6 frames),
    # the pipeline without a detection range (every track reported) and with the height and
    # airspeed (ranges from the foot and parallax)
    world = World.from_config(fig5.world, ALT)
    renderer = Renderer(fig5.camera, fig5.sensor, world)
    pipeline = VisionPipeline(CameraModel(renderer.intrinsics, 0.0), tracker=Tracker(fig5.tracker),
                              checks=fig5.vision)
    north, east, psi_deg, roll_deg = pose
    psi, roll = D(psi_deg), D(roll_deg)
    cyl = fig5.world.obstacles[index]
    assert isinstance(cyl, cfg.Cylinder)
    kinds = []
    for k in range(6):
        t = k / FPS
        n, e = north + V * t * math.cos(psi), east + V * t * math.sin(psi)
        rho = math.hypot(cyl.center_ne_m[0] - n, cyl.center_ne_m[1] - e)
        assert rho - cyl.radius_m == pytest.approx(range_m, abs=10.0)
        m = pipeline.process(renderer.render(CameraPose(n, e, ALT, psi, roll, 0.0)), t, roll, 0.0, psi, ALT, V)
        assert m is not None
        eta = math.remainder(math.atan2(cyl.center_ne_m[1] - e, cyl.center_ne_m[0] - n) - psi, math.tau)
        beta = math.asin(cyl.radius_m / rho)
        seen = [ob for ob in m.obstacles if ob.left_bearing_rad <= eta + beta and ob.right_bearing_rad >= eta - beta]
        assert len(seen) == 1
        kinds.append(seen[0].kind)
    # THEN its track is a cylinder in every frame (main: a wall in 4 to 6 of them, its top
    # outline a cloud's edge or its foot a road in front, and fig 5 flew 58 s in FOLLOW_WALL)
    assert set(kinds) == {ObstacleKind.CYLINDER}


# ----------------------------------------------------------------------------- the kind score over frames


def test_one_weak_frame_makes_no_wall_and_a_decayed_wall_is_a_cylinder_again():
    # GIVEN the default tracker (outline evidence decays by 0.95 a frame; a wall above
    # tracker.wall_score_px = 0.5 px) and an obstacle dead ahead 10 deg wide
    def det(kind, evidence):
        return (Detection(D(-5.0), D(5.0), False, False, kind, evidence, None),)

    tracker = Tracker()
    # WHEN one frame's outline says wall weakly (0.4 px: a cloud's edge above a far cylinder)
    first = tracker.update(0.0, det(ObstacleKind.WALL, 0.4))[0]
    # THEN it is still a cylinder (main: a wall from any positive score)
    assert first.kind is ObstacleKind.CYLINDER
    # AND a clear frame (3 px) makes it a wall
    assert tracker.update(1.0 / FPS, det(ObstacleKind.WALL, 3.0))[0].kind is ObstacleKind.WALL
    # AND with no evidence after that it stays a wall while the decayed score (3.38 x 0.95^n)
    # exceeds 0.5 px, n < 38 frames, and is a cylinder from then on (main: a wall for ever,
    # the score 1e-3 after 5 s)
    kinds = [tracker.update((2 + n) / FPS, det(None, 0.0))[0].kind for n in range(150)]
    n_wall = math.ceil(math.log(0.5 / (0.4 * 0.95 + 3.0)) / math.log(0.95))
    assert kinds[:n_wall - 1] == [ObstacleKind.WALL] * (n_wall - 1)
    assert set(kinds[n_wall:]) == {ObstacleKind.CYLINDER}
