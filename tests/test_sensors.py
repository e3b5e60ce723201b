"""Tests of sitl.sensors.GeometricSensor: bearings, ranges and flags from plane geometry.

Conventions (companion.messages): bearing from the nose, positive right; heading psi
clockwise from north; a cylinder's silhouette is eta -/+ asin(R/rho), eqs (4)-(5); a
wall is seen as its piece inside the detection circle, whose end where the wall leaves
the circle is the paper's virtual obstacle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import config as cfg
from companion.messages import ObstacleKind
from sitl.dynamics import AircraftState
from sitl.sensors import GeometricSensor
from sitl.world import World

FOV_HALF = math.radians(45.0)
R_DET = 100.0


def sensor(*obstacles: dict, flight_altitude_m: float | None = None, **sensor_fields) -> GeometricSensor:
    fields = {"fov_deg": 90.0, "detection_range_m": R_DET} | sensor_fields
    world = World.from_config(cfg.World.model_validate({"obstacles": list(obstacles)}), flight_altitude_m)
    return GeometricSensor(cfg.Sensor(**fields), world)


def at(n: float = 0.0, e: float = 0.0, heading_deg: float = 0.0) -> AircraftState:
    return AircraftState(n, e, math.radians(heading_deg), 0.0)


def cylinder(n: float, e: float, r: float, height_m: float = 100.0) -> dict:
    return {"type": "cylinder", "center_ne_m": [n, e], "radius_m": r, "height_m": height_m}


def wall(*points: tuple[float, float], height_m: float = 100.0) -> dict:
    return {"type": "wall", "points_ne_m": [list(p) for p in points], "height_m": height_m}


def seen(s: GeometricSensor, state: AircraftState):
    m = s.measure(1.25, state)
    assert m is not None and m.time_s == 1.25
    return m.obstacles


def only(s: GeometricSensor, state: AircraftState):
    obs = seen(s, state)
    assert len(obs) == 1
    return obs[0]


# --- cylinders -----------------------------------------------------------------------


def test_cylinder_dead_ahead_has_symmetric_tangent_edges():
    # GIVEN a cylinder R = 10 m dead ahead, centre at rho = 50 m
    o = only(sensor(cylinder(50.0, 0.0, 10.0)), at())
    # THEN its edges are at -/+ asin(R/rho) with the tangent range sqrt(rho^2 - R^2)
    half = math.asin(10.0 / 50.0)
    assert (o.left_bearing_rad, o.right_bearing_rad) == pytest.approx((-half, half), abs=1e-12)
    assert o.left_range_m == pytest.approx(math.sqrt(50.0**2 - 10.0**2))
    assert o.right_range_m == pytest.approx(math.sqrt(50.0**2 - 10.0**2))
    assert o.kind is ObstacleKind.CYLINDER and o.track_id == 0
    assert not o.left_clipped and not o.right_clipped and o.wall_relative_heading_rad is None


def test_cylinder_30_degrees_right():
    # GIVEN a cylinder R = 5 m whose centre is 80 m away, 30 deg right of the nose
    eta = math.radians(30.0)
    o = only(sensor(cylinder(80.0 * math.cos(eta), 80.0 * math.sin(eta), 5.0)), at())
    half = math.asin(5.0 / 80.0)
    assert (o.left_bearing_rad, o.right_bearing_rad) == pytest.approx((eta - half, eta + half), abs=1e-12)


def test_heading_change_shifts_every_bearing_by_minus_that_change():
    # GIVEN a cylinder and a wall seen from the same place
    s = sensor(cylinder(70.0, 10.0, 8.0), wall((60.0, -40.0), (60.0, 40.0)))
    base = seen(s, at(heading_deg=0.0))
    for dpsi_deg in (-20.0, 7.5, 15.0):
        # WHEN the aircraft turns right by dpsi
        turned = seen(s, at(heading_deg=dpsi_deg))
        dpsi = math.radians(dpsi_deg)
        # THEN every unclipped bearing moves left by exactly dpsi
        for a, b in zip(base, turned, strict=True):
            if not (a.left_clipped or b.left_clipped):
                assert b.left_bearing_rad == pytest.approx(a.left_bearing_rad - dpsi, abs=1e-12)
            if not (a.right_clipped or b.right_clipped):
                assert b.right_bearing_rad == pytest.approx(a.right_bearing_rad - dpsi, abs=1e-12)


def test_cylinder_behind_is_not_reported():
    # GIVEN a cylinder 40 m behind, well within range
    assert seen(sensor(cylinder(-40.0, 0.0, 10.0)), at()) == ()


def test_cylinder_just_beyond_detection_range_is_not_reported_just_inside_is():
    # GIVEN the nearest surface point 1 cm beyond, then 1 cm within, the detection range
    r = 10.0
    assert seen(sensor(cylinder(R_DET + r + 0.01, 0.0, r)), at()) == ()
    o = only(sensor(cylinder(R_DET + r - 0.01, 0.0, r)), at())
    assert o.right_bearing_rad == pytest.approx(math.asin(r / (R_DET + r - 0.01)))


def test_cylinder_partly_outside_the_fov_is_clipped_to_the_border():
    # GIVEN a cylinder whose centre is at 44 deg right, half-width asin(10/60) = 9.6 deg
    eta = math.radians(44.0)
    half = math.asin(10.0 / 60.0)
    o = only(sensor(cylinder(60.0 * math.cos(eta), 60.0 * math.sin(eta), 10.0)), at())
    # THEN the right edge is the FOV border, flagged, and the left edge is true
    assert o.right_clipped and o.right_bearing_rad == pytest.approx(FOV_HALF)
    assert not o.left_clipped and o.left_bearing_rad == pytest.approx(eta - half)
    # AND the clipped edge keeps the true tangent range
    assert o.right_range_m == pytest.approx(math.sqrt(60.0**2 - 10.0**2))
    # AND mirrored on the left
    o = only(sensor(cylinder(60.0 * math.cos(eta), -60.0 * math.sin(eta), 10.0)), at())
    assert o.left_clipped and o.left_bearing_rad == pytest.approx(-FOV_HALF)
    assert not o.right_clipped and o.right_bearing_rad == pytest.approx(-eta + half)


def test_cylinder_wholly_outside_the_fov_is_not_reported():
    # GIVEN a cylinder at 60 deg right whose left edge is at 60 - 5.7 = 54 deg > 45 deg
    eta = math.radians(60.0)
    assert seen(sensor(cylinder(50.0 * math.cos(eta), 50.0 * math.sin(eta), 5.0)), at()) == ()


def test_no_report_from_inside_a_cylinder():
    # GIVEN the aircraft inside a cylinder (it has collided) THEN nothing is reported
    assert seen(sensor(cylinder(3.0, 0.0, 10.0)), at()) == ()


def test_no_occlusion_a_cylinder_behind_another_is_still_reported():
    # GIVEN two cylinders in line ahead THEN both are reported, in index order
    obs = seen(sensor(cylinder(30.0, 0.0, 5.0), cylinder(80.0, 0.0, 5.0)), at())
    assert [o.track_id for o in obs] == [0, 1]


def test_obstacles_lower_than_the_flight_altitude_are_not_sensed():
    # GIVEN a 20 m cylinder and a 20 m wall ahead of an aircraft at 50 m, and a 60 m cylinder
    s = sensor(
        cylinder(40.0, 0.0, 5.0, height_m=20.0),
        wall((50.0, -30.0), (50.0, 30.0), height_m=20.0),
        cylinder(60.0, 20.0, 5.0, height_m=60.0),
        flight_altitude_m=50.0,
    )
    # THEN only the tall one is reported
    assert [o.track_id for o in seen(s, at())] == [2]


# --- walls ---------------------------------------------------------------------------


@pytest.mark.parametrize("d", [20.0, 57.0])
def test_wall_parallel_on_the_left_gives_the_virtual_obstacle_at_minus_asin_d_over_rdet(d):
    # GIVEN a long straight wall along north, d metres to the left of an aircraft heading north
    o = only(sensor(wall((-1000.0, -d), (1000.0, -d))), at())
    # THEN the nose-side chord end (right edge) is where the wall leaves the detection
    # circle: bearing -asin(d / r_det), range r_det
    assert o.kind is ObstacleKind.WALL
    assert o.right_bearing_rad == pytest.approx(-math.asin(d / R_DET), abs=1e-12)
    assert o.right_range_m == pytest.approx(R_DET)
    assert not o.right_clipped
    # AND the rest of the chord, running back behind the aircraft, is clipped at the
    # left FOV border; its true end is the rear circle crossing, also at range r_det
    assert o.left_clipped and o.left_bearing_rad == pytest.approx(-FOV_HALF)
    assert o.left_range_m == pytest.approx(R_DET)
    # AND the aircraft is parallel to the wall
    assert o.wall_relative_heading_rad == pytest.approx(0.0, abs=1e-12)


def test_wall_parallel_on_the_right_mirrors_it():
    o = only(sensor(wall((-1000.0, 30.0), (1000.0, 30.0))), at())
    assert o.left_bearing_rad == pytest.approx(math.asin(30.0 / R_DET), abs=1e-12)
    assert not o.left_clipped and o.right_clipped


def test_wall_at_60_degrees_gives_relative_heading_minus_60_whichever_way_it_is_drawn():
    # GIVEN a straight wall through (50, 0) in direction psi_w = 60 deg, aircraft heading north
    u = (math.cos(math.radians(60.0)), math.sin(math.radians(60.0)))
    a = (50.0 - 200.0 * u[0], -200.0 * u[1])
    b = (50.0 + 200.0 * u[0], 200.0 * u[1])
    for points in ((a, b), (b, a)):
        o = only(sensor(wall(*points)), at())
        # THEN psi - psi_w = -60 deg (psi_w taken mod pi: 240 deg is the same wall)
        assert o.wall_relative_heading_rad == pytest.approx(math.radians(-60.0), abs=1e-12)


def test_perpendicular_approach_sees_the_chord_ends_at_plus_minus_acos_d_over_rdet():
    # GIVEN a long wall across the track 80 m ahead
    o = only(sensor(wall((80.0, -500.0), (80.0, 500.0))), at())
    # THEN the chord ends are at -/+ acos(d / r_det) = 36.9 deg, both at range r_det
    edge = math.acos(80.0 / R_DET)
    assert (o.left_bearing_rad, o.right_bearing_rad) == pytest.approx((-edge, edge), abs=1e-12)
    assert (o.left_range_m, o.right_range_m) == pytest.approx((R_DET, R_DET))
    assert not o.left_clipped and not o.right_clipped
    # AND the wall direction is 90 deg from the heading: -pi/2 is wrapped to +pi/2
    assert o.wall_relative_heading_rad == pytest.approx(math.pi / 2.0)


def test_perpendicular_wall_close_ahead_fills_the_fov():
    # GIVEN the wall 30 m ahead: chord ends at +-72.5 deg, beyond the +-45 deg FOV
    o = only(sensor(wall((30.0, -500.0), (30.0, 500.0))), at())
    assert (o.left_bearing_rad, o.right_bearing_rad) == pytest.approx((-FOV_HALF, FOV_HALF))
    assert o.left_clipped and o.right_clipped


def test_a_real_wall_end_inside_the_range():
    # GIVEN a short wall from (50, 0) to (50, 30), wholly inside the detection circle
    o = only(sensor(wall((50.0, 0.0), (50.0, 30.0))), at())
    # THEN its edges are its two real ends: dead ahead at 50 m, and atan(30/50) right at
    # hypot(50, 30) m, both less than r_det
    assert o.left_bearing_rad == pytest.approx(0.0, abs=1e-12)
    assert o.right_bearing_rad == pytest.approx(math.atan2(30.0, 50.0))
    assert o.left_range_m == pytest.approx(50.0)
    assert o.right_range_m == pytest.approx(math.hypot(50.0, 30.0))


def test_one_wall_end_real_the_other_on_the_circle():
    # GIVEN a wall from (60, 10) running east far beyond the detection range
    o = only(sensor(wall((60.0, 10.0), (60.0, 500.0))), at())
    # THEN the left edge is the real end; the right one the circle crossing at
    # east = sqrt(r^2 - 60^2) = 80, i.e. bearing atan(80/60), clipped at 45 deg
    assert o.left_bearing_rad == pytest.approx(math.atan2(10.0, 60.0))
    assert o.left_range_m == pytest.approx(math.hypot(60.0, 10.0))
    assert o.right_clipped and o.right_range_m == pytest.approx(R_DET)


def test_wall_behind_or_beyond_range_is_not_reported():
    assert seen(sensor(wall((-50.0, -100.0), (-50.0, 100.0))), at()) == ()
    assert seen(sensor(wall((100.5, -300.0), (100.5, 300.0))), at()) == ()


@pytest.mark.parametrize("reverse", [False, True])
def test_of_two_pieces_of_one_wall_the_one_nearer_the_nose_is_reported(reverse):
    # GIVEN a U-shaped wall that leaves the detection circle and comes back:
    # (30,-40) -> (150,-40) -> (150,60) -> (30,60), drawn either way round. Piece 1 runs
    # from the real end at (30,-40) to the crossing at (sqrt(100^2-40^2), -40); piece 2
    # from the crossing (80, 60) to the real end (30, 60).
    points = [(30.0, -40.0), (150.0, -40.0), (150.0, 60.0), (30.0, 60.0)]
    o = only(sensor(wall(*(points[::-1] if reverse else points))), at())
    # THEN piece 1 is reported: its nose-side edge is at -atan(40/91.65) = -23.6 deg,
    # nearer the nose than piece 2's left edge at atan(60/80) = 36.9 deg
    assert o.right_bearing_rad == pytest.approx(-math.atan2(40.0, math.sqrt(100.0**2 - 40.0**2)))
    assert o.right_range_m == pytest.approx(R_DET)
    # AND its other end, the real end at bearing -53.1 deg, is clipped at the border
    assert o.left_clipped and o.left_bearing_rad == pytest.approx(-FOV_HALF)
    assert o.left_range_m == pytest.approx(50.0)
    assert o.wall_relative_heading_rad == pytest.approx(0.0, abs=1e-12)


def _brute_force_wall_extent(points: np.ndarray, state: AircraftState, fov: float, r_det: float):
    """Reference by dense sampling: the inside-the-circle runs of a 1 cm sample of the
    polyline, bearings unwrapped with numpy, extent clipped to the FOV modulo 2 pi, the
    run nearest the nose kept. Returns (left, right, left_clipped, right_clipped) or None."""
    t = np.linspace(0.0, 1.0, 51)[:-1]
    a, b = points[:-1], points[1:]
    dense = (a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]).reshape(-1, 2)
    dense = np.vstack([dense, points[-1:]])
    rel = dense - np.array([state.north_m, state.east_m])
    inside = np.hypot(rel[:, 0], rel[:, 1]) <= r_det
    edges = np.flatnonzero(np.diff(np.concatenate([[0], inside.astype(int), [0]])))
    best, best_nose = None, math.inf
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        u = np.unwrap(np.arctan2(rel[start:stop, 1], rel[start:stop, 0])) - state.heading_rad
        lo, hi = float(u.min()), float(u.max())
        for k in range(math.ceil((lo - fov) / (2 * math.pi)), math.floor((hi + fov) / (2 * math.pi)) + 1):
            left, right = max(lo - 2 * math.pi * k, -fov), min(hi - 2 * math.pi * k, fov)
            nose = 0.0 if left <= 0.0 <= right else min(abs(left), abs(right))
            if nose < best_nose:
                best_nose = nose
                best = (left, right, lo - 2 * math.pi * k < -fov, hi - 2 * math.pi * k > fov)
    return best


@pytest.mark.parametrize("r_det", [100.0, 45.0])
def test_sine_wall_extent_matches_a_dense_brute_force_walk(r_det):
    # GIVEN a 500 m sine wall (A 20 m, lambda 100 m: bays deeper than r_det is wide at 45 m)
    # and random poses 2-90 m from it, any heading
    sine = {"type": "sine_wall", "start_ne_m": [0.0, 0.0], "direction_deg": 20.0, "length_m": 500.0,
            "amplitude_m": 20.0, "wavelength_m": 100.0}
    s = sensor(sine, detection_range_m=r_det)
    points = World.from_config(cfg.World.model_validate({"obstacles": [sine]})).walls[0].points_ne_m
    rng = np.random.default_rng(7)
    compared = 0
    for _ in range(60):
        i = int(rng.integers(0, len(points) - 1))
        tangent = points[i + 1] - points[i]
        normal = np.array([-tangent[1], tangent[0]]) / np.linalg.norm(tangent)
        p = points[i] + rng.choice([-1.0, 1.0]) * rng.uniform(2.0, 90.0) * normal
        state = AircraftState(float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi)), 0.0)
        expected = _brute_force_wall_extent(points, state, FOV_HALF, r_det)
        obs = seen(s, state)
        # THEN the sensor sees the wall exactly when the brute force does ...
        assert (len(obs) == 1) == (expected is not None)
        if expected is None:
            continue
        # ... with the same edges (to the sample's resolution) and clip flags
        o = obs[0]
        assert o.left_bearing_rad == pytest.approx(expected[0], abs=1e-3)
        assert o.right_bearing_rad == pytest.approx(expected[1], abs=1e-3)
        assert (o.left_clipped, o.right_clipped) == expected[2:]
        compared += 1
    assert compared >= 20  # the poses did exercise visible walls


# --- noise and dropouts --------------------------------------------------------------


def test_bearing_noise_has_the_configured_sigma_on_each_edge_independently():
    # GIVEN 2 deg noise and a wide cylinder dead ahead (edges at -/+ 23.6 deg)
    sigma = math.radians(2.0)
    s = sensor(cylinder(50.0, 0.0, 20.0), bearing_noise_deg=2.0, seed=3)
    half = math.asin(20.0 / 50.0)
    n = 3000
    err = np.array([[o.left_bearing_rad + half, o.right_bearing_rad - half] for o in (only(s, at()) for _ in range(n))])
    # THEN each edge's error has mean 0 (within 5 standard errors sigma/sqrt(n)) ...
    assert np.all(np.abs(err.mean(axis=0)) < 5.0 * sigma / math.sqrt(n))
    # ... standard deviation sigma (within 5 standard errors sigma/sqrt(2n)) ...
    assert np.all(np.abs(err.std(axis=0, ddof=1) - sigma) < 5.0 * sigma / math.sqrt(2 * n))
    # ... and the two edges are uncorrelated (|r| < 5/sqrt(n))
    assert abs(np.corrcoef(err.T)[0, 1]) < 5.0 / math.sqrt(n)


def test_wall_relative_heading_gets_the_same_noise():
    sigma = math.radians(2.0)
    s = sensor(wall((-1000.0, -30.0), (1000.0, -30.0)), bearing_noise_deg=2.0, seed=4)
    rel = np.array([only(s, at()).wall_relative_heading_rad for _ in range(2000)])
    assert abs(rel.std(ddof=1) - sigma) < 5.0 * sigma / math.sqrt(2 * 2000)


def test_noise_never_puts_the_left_edge_right_of_the_right_edge():
    # GIVEN a far, narrow cylinder (edges 0.6 deg apart) and 3 deg noise
    s = sensor(cylinder(99.0, 0.0, 0.5), bearing_noise_deg=3.0, seed=5)
    obs = [only(s, at()) for _ in range(500)]
    # THEN left <= right in every frame, and crossed edges did occur (were merged)
    assert all(o.left_bearing_rad <= o.right_bearing_rad for o in obs)
    assert any(o.left_bearing_rad == o.right_bearing_rad for o in obs)


def test_noise_does_not_move_a_clipped_edge_off_the_fov_border():
    s = sensor(wall((-1000.0, -30.0), (1000.0, -30.0)), bearing_noise_deg=2.0, seed=6)
    assert all(only(s, at()).left_bearing_rad == -FOV_HALF for _ in range(50))


def test_dropout_rate_is_near_the_configured_probability():
    # GIVEN p = 0.3 and 4000 frames
    p, n = 0.3, 4000
    s = sensor(cylinder(50.0, 0.0, 5.0), dropout_probability=p, seed=11)
    dropped = sum(s.measure(0.01 * k, at()) is None for k in range(n))
    # THEN the dropped fraction is within 4.5 binomial standard deviations of p
    assert abs(dropped / n - p) < 4.5 * math.sqrt(p * (1.0 - p) / n)


def test_same_seed_same_frames_other_seed_other_frames():
    def run(seed: int):
        s = sensor(cylinder(50.0, 0.0, 5.0), dropout_probability=0.2, bearing_noise_deg=1.0, seed=seed)
        return [s.measure(0.01 * k, at()) for k in range(200)]

    assert run(1) == run(1)
    assert run(1) != run(2)


def test_no_dropout_by_default():
    s = sensor(cylinder(50.0, 0.0, 5.0))
    assert all(s.measure(0.01 * k, at()) is not None for k in range(500))


# --- bad input -----------------------------------------------------------------------


def test_non_finite_state_is_rejected():
    s = sensor(cylinder(50.0, 0.0, 5.0))
    with pytest.raises(ValueError, match="must be finite"):
        s.measure(0.0, AircraftState(math.nan, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="must be finite"):
        s.measure(math.inf, at())


def test_bad_constructor_arguments_are_rejected():
    with pytest.raises(TypeError, match="world must be a sitl.world.World"):
        GeometricSensor(cfg.Sensor(), cfg.World())
