"""Tests of sitl.world: clearance, step collision, flight-altitude filtering and bounds.

Expected values come from plane geometry (point-to-circle and point-to-line distances)
or from a dense brute-force sample of the analytic curve, never from the code's own
search hierarchy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import config as cfg
from sitl.world import CylinderObstacle, WallObstacle, World


def world(*obstacles: dict, flight_altitude_m: float | None = None) -> World:
    return World.from_config(cfg.World.model_validate({"obstacles": list(obstacles)}), flight_altitude_m)


def cylinder(n: float, e: float, r: float, height_m: float = 100.0) -> dict:
    return {"type": "cylinder", "center_ne_m": [n, e], "radius_m": r, "height_m": height_m}


def wall(*points: tuple[float, float], height_m: float = 100.0) -> dict:
    return {"type": "wall", "points_ne_m": [list(p) for p in points], "height_m": height_m}


SINE = {"type": "sine_wall", "start_ne_m": [10.0, -30.0], "direction_deg": 30.0, "length_m": 500.0,
        "amplitude_m": 20.0, "wavelength_m": 100.0}


def sine_curve(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The analytic trace of SINE (config docstring): points, unit tangents and unit normals."""
    d = np.array([math.cos(math.radians(30.0)), math.sin(math.radians(30.0))])
    n = np.array([-d[1], d[0]])
    k = 2.0 * math.pi / 100.0
    pts = np.array([10.0, -30.0]) + s[:, None] * d + (20.0 * np.sin(k * s))[:, None] * n
    tangent = d + (20.0 * k * np.cos(k * s))[:, None] * n
    tangent /= np.linalg.norm(tangent, axis=1)[:, None]
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    return pts, tangent, normal


# --- clearance -----------------------------------------------------------------------


def test_empty_world_has_infinite_clearance_and_no_collision():
    # GIVEN no obstacles THEN nothing is near and nothing can be hit
    w = world()
    assert w.clearance_m(0.0, 0.0) == math.inf
    assert not w.collided((0.0, 0.0), (10.0, 10.0))


def test_cylinder_clearance_is_distance_to_centre_minus_radius_and_negative_inside():
    # GIVEN a cylinder of radius 10 at (100, 50)
    w = world(cylinder(100.0, 50.0, 10.0))
    # THEN at 30-40-50 triangle distance 50 from the centre the clearance is 40 ...
    assert w.clearance_m(100.0 - 30.0, 50.0 - 40.0) == pytest.approx(40.0)
    # ... on the surface 0, and 4 m inside it is -4
    assert w.clearance_m(110.0, 50.0) == pytest.approx(0.0, abs=1e-12)
    assert w.clearance_m(100.0, 56.0) == pytest.approx(-4.0)


def test_wall_clearance_is_distance_to_the_segment_including_beyond_its_ends():
    # GIVEN a straight wall from (0, 0) to (100, 0) (along north)
    w = world(wall((0.0, 0.0), (100.0, 0.0)))
    # THEN abeam it the clearance is the perpendicular distance, on either side
    assert w.clearance_m(40.0, 7.0) == pytest.approx(7.0)
    assert w.clearance_m(40.0, -7.0) == pytest.approx(7.0)
    # AND beyond an end it is the distance to that end (3-4-5)
    assert w.clearance_m(103.0, 4.0) == pytest.approx(5.0)
    # AND on the wall it is zero: walls have no thickness, never negative
    assert w.clearance_m(50.0, 0.0) == 0.0


def test_clearance_is_the_nearest_of_several_obstacles():
    # GIVEN a cylinder 20 m away and a wall 5 m away
    w = world(cylinder(0.0, 30.0, 10.0), wall((-50.0, -5.0), (50.0, -5.0)))
    # THEN the clearance is the wall's
    assert w.clearance_m(0.0, 0.0) == pytest.approx(5.0)


def test_polyline_wall_clearance_at_a_corner():
    # GIVEN an L-shaped wall (0,0)->(50,0)->(50,50)
    w = world(wall((0.0, 0.0), (50.0, 0.0), (50.0, 50.0)))
    # THEN outside the corner the nearest point is the corner vertex (3-4-5 scaled)
    assert w.clearance_m(56.0, -8.0) == pytest.approx(10.0)
    # AND inside the L the nearer leg counts
    assert w.clearance_m(45.0, 20.0) == pytest.approx(5.0)


def test_sine_wall_clearance_matches_a_dense_sample_of_the_curve():
    # GIVEN a 500 m sine wall (amplitude 20 m, wavelength 100 m) and points scattered
    # near it, on both sides, in its concave bays and far from it
    w = world(SINE)
    curve, _, _ = sine_curve(np.linspace(0.0, 500.0, 100_001))  # 5 mm spacing
    rng = np.random.default_rng(1)
    s = rng.uniform(-50.0, 550.0, 300)
    offset = np.concatenate([rng.uniform(-3.0, 3.0, 100), rng.uniform(-60.0, 60.0, 150), rng.uniform(-300, 300, 50)])
    base, _, normal = sine_curve(s)
    queries = base + offset[:, None] * normal
    for q in queries:
        # THEN the clearance equals the brute-force distance to the curve, to within the
        # polyline's chord error A (2 pi / lambda)^2 step^2 / 8 = 2.5 mm plus sampling
        expected = float(np.min(np.hypot(curve[:, 0] - q[0], curve[:, 1] - q[1])))
        assert w.clearance_m(float(q[0]), float(q[1])) == pytest.approx(expected, abs=0.006)


def test_clearance_rejects_a_non_finite_point():
    w = world(cylinder(0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="clearance_m: position must be finite"):
        w.clearance_m(math.nan, 0.0)


# --- collision -----------------------------------------------------------------------


def test_a_step_through_a_thin_wall_collides_though_both_ends_are_clear():
    # GIVEN a zero-thickness wall along north at east = 0
    w = world(wall((0.0, 0.0), (100.0, 0.0)))
    # WHEN one 100 Hz step at 15 m/s (0.15 m) jumps from 5 cm left to 10 cm right
    p0, p1 = (50.0, -0.05), (50.0, 0.10)
    # THEN both samples have positive clearance, yet the step collided
    assert w.clearance_m(*p0) > 0.0 and w.clearance_m(*p1) > 0.0
    assert w.collided(p0, p1)
    # AND the reverse step too
    assert w.collided(p1, p0)


def test_steps_that_miss_a_wall_do_not_collide():
    w = world(wall((0.0, 0.0), (100.0, 0.0)))
    # GIVEN a step parallel to the wall 1 cm away THEN no collision
    assert not w.collided((10.0, 0.01), (10.15, 0.01))
    # AND a step across the wall's line just beyond its end
    assert not w.collided((100.01, -0.1), (100.01, 0.1))


def test_touching_a_wall_counts_as_collision():
    w = world(wall((0.0, 0.0), (100.0, 0.0)))
    # GIVEN a step ending exactly on the wall THEN collided
    assert w.collided((20.0, -0.1), (20.0, 0.0))
    # AND a step lying along the wall's own line, overlapping it
    assert w.collided((-0.1, 0.0), (0.05, 0.0))
    # AND a step along the line that stops short of the wall does not
    assert not w.collided((-0.3, 0.0), (-0.15, 0.0))
    # AND a zero-length step is a point test
    assert w.collided((30.0, 0.0), (30.0, 0.0))
    assert not w.collided((30.0, 0.01), (30.0, 0.01))


def test_a_step_whose_chord_cuts_a_cylinder_collides():
    # GIVEN a cylinder of radius 1 at the origin
    w = world(cylinder(0.0, 0.0, 1.0))
    # WHEN a (long) step passes through it with both ends outside THEN collided
    assert w.collided((-2.0, 0.5), (2.0, 0.5))
    # AND a step passing 1 mm outside its surface does not
    assert not w.collided((-2.0, 1.001), (2.0, 1.001))
    # AND a step starting inside does
    assert w.collided((0.0, 0.0), (0.1, 0.0))


def test_steps_across_a_sine_wall_collide_and_steps_beside_it_do_not():
    # GIVEN the sine wall and 0.15 m steps straddling the analytic curve at many places
    w = world(SINE)
    s = np.linspace(0.3, 499.7, 400)
    pts, tangent, normal = sine_curve(s)
    for p, t, n in zip(pts, tangent, normal, strict=True):
        # THEN a step across the wall collides
        assert w.collided(tuple(p - 0.07 * n), tuple(p + 0.08 * n))
        # AND a step along the wall 0.3 m to one side does not
        q = p + 0.3 * n
        assert not w.collided(tuple(q - 0.075 * t), tuple(q + 0.075 * t))


def test_collided_rejects_non_finite_points():
    w = world(cylinder(0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="collided: step end points must be finite"):
        w.collided((0.0, 0.0), (math.inf, 0.0))


# --- flight altitude -----------------------------------------------------------------


def test_obstacles_lower_than_the_flight_altitude_are_kept_but_flown_over():
    # GIVEN a 30 m cylinder and a 30 m wall under an aircraft at 50 m, and a 50 m cylinder
    w = world(
        cylinder(0.0, 0.0, 10.0, height_m=30.0),
        wall((-10.0, 5.0), (10.0, 5.0), height_m=30.0),
        cylinder(200.0, 0.0, 10.0, height_m=50.0),
        flight_altitude_m=50.0,
    )
    # THEN all are in the world (the camera renders them), the low ones flagged
    assert [c.collidable for c in w.cylinders] == [False, True]
    assert [x.collidable for x in w.walls] == [False]
    # AND clearance and collision ignore the low ones: the nearest is the 50 m tall
    # cylinder (as tall as the flight altitude counts), 190 m away
    assert w.clearance_m(0.0, 0.0) == pytest.approx(190.0)
    assert not w.collided((0.0, -20.0), (0.0, 20.0))
    assert w.collided((190.0, 0.0), (195.0, 0.0))


def test_without_a_flight_altitude_every_obstacle_is_collidable():
    w = world(cylinder(0.0, 0.0, 10.0, height_m=1.0))
    assert w.cylinders[0].collidable
    assert w.clearance_m(20.0, 0.0) == pytest.approx(10.0)


@pytest.mark.parametrize("altitude", [math.nan, -1.0, "50"])
def test_a_bad_flight_altitude_is_rejected(altitude):
    with pytest.raises(ValueError, match="flight_altitude_m must be"):
        World.from_config(cfg.World(), altitude)


# --- obstacle validation and bounds ---------------------------------------------------


def test_bad_obstacles_built_directly_are_rejected():
    with pytest.raises(ValueError, match="radius_m must be finite and > 0"):
        CylinderObstacle(0, 0.0, 0.0, 0.0, 10.0)
    with pytest.raises(ValueError, match="points 1 and 2 are the same point"):
        WallObstacle(3, np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]]), 10.0)
    with pytest.raises(ValueError, match=r"must be an \(N, 2\) array"):
        WallObstacle(3, np.array([[0.0, 0.0]]), 10.0)


def test_bounds_enclose_every_obstacle_including_low_ones():
    # GIVEN a cylinder at (100, -20) R 10, a low wall (-5, 40)->(30, 60)
    w = world(cylinder(100.0, -20.0, 10.0), wall((-5.0, 40.0), (30.0, 60.0), height_m=5.0), flight_altitude_m=50.0)
    # THEN the box is the union of the cylinder's square and the wall's points
    assert w.bounds_ne_m() == pytest.approx((-5.0, 110.0, -30.0, 60.0))


def test_empty_world_bounds_are_the_empty_box():
    n_min, n_max, e_min, e_max = world().bounds_ne_m()
    assert (n_min, e_min) == (math.inf, math.inf) and (n_max, e_max) == (-math.inf, -math.inf)
