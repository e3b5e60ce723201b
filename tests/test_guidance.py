"""Independent tests of companion.guidance: eqs (4)-(6), (8), (14), (17), (19), (22).

Every expected value is derived here from the paper, DESIGN.md or plane geometry, not
from the implementation. The edge kinematics used to judge the laws is the one DESIGN.md
states (and which ``test_*_kinematics_match_geometry`` checks against finite differences
of real positions):

    eta_hat_dot = [V sin(eta_hat) - V_w sin(psi - psi_w + eta_hat)] / rho_hat - g/V tan(phi)

with V_w = V cos(psi - psi_w) (eq 8) for a wall and V_w = 0 for a cylinder (eq 6).
Geometry helpers work in the NED plane: positions (north, east), headings clockwise
from north, bearings positive to the right of the nose.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.guidance import (
    GRAVITY_M_S2,
    cylinder_edge,
    edge_drift_rad_s,
    limit_roll,
    orbit_radius_m,
    orbit_roll_rad,
    roll_lyapunov,
    roll_sliding,
    sat,
    turn_radius_m,
    turn_roll_rad,
    wall_point_speed_m_s,
    wall_standoff_m,
    wrap_half_pi,
    wrap_pi,
)

G = GRAVITY_M_S2
DEG = math.pi / 180.0
PROPERTY = settings(max_examples=150, deadline=None)


# --- independent models -------------------------------------------------------------


def edge_rate(eta_hat, rho_hat, v, roll, v_w=0.0, rel_heading=0.0):
    """eta_hat_dot under the roll ``roll`` (DESIGN.md wall kinematics; eq (6) when v_w = 0)."""
    return (v * math.sin(eta_hat) - v_w * math.sin(rel_heading + eta_hat)) / rho_hat - G / v * math.tan(roll)


def bearing_and_range(aircraft_ne, heading, target_ne):
    """Range and bearing (from the nose, positive right) of a point, from positions."""
    dn, de = target_ne[0] - aircraft_ne[0], target_ne[1] - aircraft_ne[1]
    line_of_sight = math.atan2(de, dn)
    return math.hypot(dn, de), math.atan2(math.sin(line_of_sight - heading), math.cos(line_of_sight - heading))


def fly(start_ne, heading0, v, roll, t):
    """Position and heading after t seconds at constant roll (closed form of eq (1))."""
    rate = G / v * math.tan(roll)
    if rate == 0.0:
        return (start_ne[0] + v * t * math.cos(heading0), start_ne[1] + v * t * math.sin(heading0)), heading0
    heading = heading0 + rate * t
    north = start_ne[0] + v / rate * (math.sin(heading) - math.sin(heading0))
    east = start_ne[1] - v / rate * (math.cos(heading) - math.cos(heading0))
    return (north, east), heading


def eq14(eta_hat, eta_d, rho_hat, v, k):
    """Eq (14) as printed in the paper."""
    return math.atan(v**2 / (G * rho_hat) * math.sin(eta_hat) + v * k / G * (eta_hat - eta_d))


def eq17(eta_hat, eta_d, v, rho_hat_min, beta0, epsilon):
    """Eq (17) as printed in the paper."""
    s = (eta_hat - eta_d) / epsilon
    return math.atan(v / G * (abs(v * math.sin(eta_hat)) / rho_hat_min + beta0) * max(-1.0, min(1.0, s)))


# --- edge geometry, eqs (4)-(5) -----------------------------------------------------


@pytest.mark.parametrize("side", [+1, -1])
def test_cylinder_edge_is_the_tangent_point_of_eqs_4_5(side):
    # GIVEN a cylinder R = 20 m whose centre is 50 m away, 10 deg right of the nose
    rho, eta, radius = 50.0, 10 * DEG, 20.0
    # WHEN the guided edge is computed (side +1: left edge, -1: right edge)
    eta_hat, rho_hat = cylinder_edge(rho, eta, radius, side)
    # THEN it is the tangent point eta -/+ asin(R/rho) at the tangent length sqrt(rho^2 - R^2)
    assert eta_hat == pytest.approx(eta - side * math.asin(radius / rho), abs=1e-12)
    assert rho_hat == pytest.approx(math.sqrt(rho**2 - radius**2), rel=1e-12)
    # AND it satisfies eq (4) R = rho |sin(eta - eta_hat)| and eq (5) rho_hat = rho cos(eta - eta_hat)
    assert radius == pytest.approx(side * rho * math.sin(eta - eta_hat), rel=1e-12)
    assert rho_hat == pytest.approx(rho * math.cos(eta - eta_hat), rel=1e-12)


def test_cylinder_edge_is_where_the_line_of_sight_grazes_the_circle():
    # GIVEN an aircraft at the origin heading 30 deg and a cylinder at (80, 60), R = 25 m
    heading, centre, radius = 30 * DEG, (80.0, 60.0), 25.0
    rho, eta = bearing_and_range((0.0, 0.0), heading, centre)
    for side in (+1, -1):
        # WHEN the edge is computed
        eta_hat, rho_hat = cylinder_edge(rho, eta, radius, side)
        # THEN the point at (rho_hat, eta_hat) lies on the circle and the ray there is tangent
        lam = heading + eta_hat
        point = (rho_hat * math.cos(lam), rho_hat * math.sin(lam))
        assert math.dist(point, centre) == pytest.approx(radius, rel=1e-9)
        radial = (point[0] - centre[0], point[1] - centre[1])
        assert radial[0] * math.cos(lam) + radial[1] * math.sin(lam) == pytest.approx(0.0, abs=1e-9)


@PROPERTY
@given(
    radius=st.floats(0.5, 200.0),
    excess=st.floats(1e-3, 1000.0),
    eta=st.floats(-math.pi, math.pi),
    side=st.sampled_from([+1, -1]),
)
def test_cylinder_edge_satisfies_eqs_4_5_everywhere_outside(radius, excess, eta, side):
    # GIVEN any aircraft position outside a cylinder
    rho = radius + excess
    # WHEN the edge is computed
    eta_hat, rho_hat = cylinder_edge(rho, eta, radius, side)
    # THEN eqs (4)-(5) hold and the edge lies on the documented side of the centre
    assert side * rho * math.sin(eta - eta_hat) == pytest.approx(radius, rel=1e-9)
    assert rho * math.cos(eta - eta_hat) == pytest.approx(rho_hat, rel=1e-9, abs=1e-9)
    assert 0.0 < side * (eta - eta_hat) <= math.pi / 2


@pytest.mark.parametrize("rho", [19.9, 5.0, 0.0])
def test_cylinder_edge_inside_the_cylinder_is_nan(rho):
    # GIVEN an aircraft inside a 20 m cylinder WHEN the edge is asked for THEN there is none
    assert all(math.isnan(x) for x in cylinder_edge(rho, 0.3, 20.0, +1))


def test_cylinder_edge_of_an_obstacle_behind_keeps_its_geometry():
    # GIVEN a cylinder straight behind (eta = pi), R = 10 m at 40 m
    rho, radius = 40.0, 10.0
    left, _ = cylinder_edge(rho, math.pi, radius, +1)
    right, _ = cylinder_edge(rho, math.pi, radius, -1)
    # THEN the edges are pi -/+ asin(R/rho) as one contiguous extent, left <= right
    # (companion.messages.ObstacleObservation's convention), not split by wrapping
    assert left == pytest.approx(math.pi - math.asin(0.25), abs=1e-12)
    assert right - left == pytest.approx(2 * math.asin(0.25), abs=1e-12)


@pytest.mark.parametrize("side", [0, 2, -3])
def test_cylinder_edge_rejects_a_side_that_is_not_plus_or_minus_one(side):
    # GIVEN a side that names no edge (e.g. sign(0) from an obstacle dead ahead)
    # THEN the call fails loudly rather than returning the centre or a wrong angle
    with pytest.raises(ValueError, match="side"):
        cylinder_edge(50.0, 0.1, 20.0, side)


# --- orbit, turn, wall standoff, eq (8) ---------------------------------------------


@pytest.mark.parametrize("eta_d", [10 * DEG, 35 * DEG, -35 * DEG, 70 * DEG])
def test_orbit_radius_holds_the_edge_at_eta_d(eta_d):
    # GIVEN a cylinder R = 20 m and a desired edge bearing eta_d
    radius = 20.0
    r = orbit_radius_m(radius, eta_d)
    # THEN r = R / cos(eta_d) = R sqrt(1 + tan^2 eta_d) (paper, fig. 3)
    assert r == pytest.approx(radius * math.sqrt(1 + math.tan(eta_d) ** 2), rel=1e-12)
    # AND flying that circle (centre abeam on the eta_d side) puts the near edge at eta_d
    side = 1 if eta_d > 0 else -1
    eta_hat, rho_hat = cylinder_edge(r, side * math.pi / 2, radius, side)
    assert eta_hat == pytest.approx(eta_d, abs=1e-12)
    assert rho_hat == pytest.approx(radius * math.tan(abs(eta_d)), rel=1e-12)


@pytest.mark.parametrize("eta_d", [35 * DEG, -35 * DEG])
def test_orbit_roll_is_the_coordinated_turn_of_that_radius(eta_d):
    # GIVEN V = 15 m/s, R = 20 m: the orbit radius is 20 / cos 35 deg = 24.415 m
    v, radius = 15.0, 20.0
    r = radius / math.cos(eta_d)
    # THEN tan(phi) = V^2 / (g r), turning toward the obstacle (right for eta_d > 0)
    roll = orbit_roll_rad(radius, eta_d, v)
    assert math.tan(abs(roll)) == pytest.approx(v**2 / (G * r), rel=1e-12)
    assert math.copysign(1.0, roll) == math.copysign(1.0, eta_d)
    # AND the coordinated turn radius of that roll is the orbit radius
    assert turn_radius_m(v, roll) == pytest.approx(r, rel=1e-12)


def test_turn_radius_is_infinite_wings_level():
    assert turn_radius_m(15.0, 0.0) == math.inf


def test_turn_roll_is_the_coordinated_turn_of_a_circle_and_inverts_turn_radius():
    # GIVEN V = 15 m/s on a 60 m circle: psi_dot = V / r = 0.25 rad/s
    v, r = 15.0, 60.0
    roll = turn_roll_rad(v, r)
    # THEN eq (1) psi_dot = g/V tan(phi) gives that turn rate (tan phi = 225 / (g 60) = 0.3824)
    assert G / v * math.tan(roll) == pytest.approx(v / r, rel=1e-12)
    assert math.degrees(roll) == pytest.approx(20.93, abs=0.01)
    # AND turn_radius_m takes it back to the circle; a straight line needs no roll
    assert turn_radius_m(v, roll) == pytest.approx(r, rel=1e-12)
    assert turn_roll_rad(v, math.inf) == 0.0


@pytest.mark.parametrize(("angle", "expected"), [
    (0.0, 0.0), (0.25 * math.pi, 0.25 * math.pi), (0.75 * math.pi, -0.25 * math.pi),
    (-0.75 * math.pi, 0.25 * math.pi), (0.5 * math.pi, 0.5 * math.pi), (-0.5 * math.pi, 0.5 * math.pi),
    (2.0 * math.pi + 0.1, 0.1), (-3.0 * math.pi - 0.1, -0.1),
])
def test_wrap_half_pi_takes_a_line_direction_into_minus_to_plus_half_pi(angle, expected):
    # GIVEN a direction of an unoriented line (a wall), WHEN wrapped,
    # THEN it lands in (-pi/2, pi/2], pi/2 itself included and -pi/2 mapped to it
    assert wrap_half_pi(angle) == pytest.approx(expected, abs=1e-12)
    # AND it is the same line: a multiple of pi away
    k = (angle - wrap_half_pi(angle)) / math.pi
    assert k == pytest.approx(round(k), abs=1e-9)


@pytest.mark.parametrize("angle", [math.nan, math.inf, -math.inf])
def test_wrap_half_pi_of_a_non_finite_angle_is_nan(angle):
    assert math.isnan(wrap_half_pi(angle))


@pytest.mark.parametrize("eta_d", [20 * DEG, -20 * DEG, 60 * DEG])
def test_wall_standoff_puts_the_chord_end_at_eta_d(eta_d):
    # GIVEN an aircraft flying parallel to a straight wall at the predicted standoff d
    r_det = 100.0
    d = wall_standoff_m(r_det, eta_d)
    side = 1 if eta_d > 0 else -1
    # WHEN the wall (the line east = side * d, heading north) leaves the detection circle
    chord_end = (math.sqrt(r_det**2 - d**2), side * d)
    rho, eta = bearing_and_range((0.0, 0.0), 0.0, chord_end)
    # THEN that point, the virtual obstacle, is at r_det and bearing eta_d; d = r_det |sin eta_d|
    assert rho == pytest.approx(r_det, rel=1e-12)
    assert eta == pytest.approx(eta_d, abs=1e-12)
    assert d == pytest.approx(r_det * abs(math.sin(eta_d)), rel=1e-12)


@pytest.mark.parametrize("psi, psi_w", [(0.0, 60 * DEG), (100 * DEG, 60 * DEG), (-30 * DEG, 45 * DEG)])
def test_wall_point_speed_is_the_velocity_projected_on_the_wall_eq8(psi, psi_w):
    # GIVEN V = 15 m/s on heading psi and a wall along psi_w
    v = 15.0
    velocity = (v * math.cos(psi), v * math.sin(psi))
    along_wall = (math.cos(psi_w), math.sin(psi_w))
    # THEN V_w is the projection of the velocity on the wall direction
    expected = velocity[0] * along_wall[0] + velocity[1] * along_wall[1]
    assert wall_point_speed_m_s(v, psi - psi_w) == pytest.approx(expected, abs=1e-12)


# --- the kinematics the laws are judged with ----------------------------------------


@pytest.mark.parametrize("roll", [0.0, 25 * DEG, -40 * DEG])
@pytest.mark.parametrize("side", [+1, -1])
def test_cylinder_edge_kinematics_match_geometry_eq6(roll, side):
    # GIVEN an aircraft at V = 15 m/s holding a roll, and a cylinder R = 15 m ahead-right
    v, radius, centre, heading0 = 15.0, 15.0, (60.0, 25.0), 10 * DEG
    dt = 1e-4

    def edge_at(t):
        position, heading = fly((0.0, 0.0), heading0, v, roll, t)
        return cylinder_edge(*bearing_and_range(position, heading, centre), radius, side)

    # WHEN the edge bearing is differentiated along the real flight path
    measured = (edge_at(dt)[0] - edge_at(-dt)[0]) / (2 * dt)
    # THEN it matches eq (6): V/rho_hat sin(eta_hat) - g/V tan(phi), whose zero-roll part
    # is the module's edge drift
    eta_hat, rho_hat = edge_at(0.0)
    assert measured == pytest.approx(edge_rate(eta_hat, rho_hat, v, roll), rel=1e-6, abs=1e-9)
    assert edge_drift_rad_s(eta_hat, rho_hat, v) == pytest.approx(v / rho_hat * math.sin(eta_hat), rel=1e-12)


@pytest.mark.parametrize("roll", [0.0, -20 * DEG])
@pytest.mark.parametrize("psi_w, v_w", [(60 * DEG, 12.0), (-20 * DEG, 15.0), (170 * DEG, 4.0)])
def test_moving_point_kinematics_match_geometry(roll, psi_w, v_w):
    # GIVEN a point sliding along a wall direction psi_w at V_w and an aircraft at 15 m/s
    v, heading0, point0 = 15.0, 5 * DEG, (70.0, 30.0)
    dt = 1e-4

    def bearing_at(t):
        position, heading = fly((0.0, 0.0), heading0, v, roll, t)
        point = (point0[0] + v_w * t * math.cos(psi_w), point0[1] + v_w * t * math.sin(psi_w))
        return bearing_and_range(position, heading, point)

    # WHEN its bearing is differentiated along the real flight path
    measured = (bearing_at(dt)[1] - bearing_at(-dt)[1]) / (2 * dt)
    # THEN it matches DESIGN.md's eta_dot = [V sin eta - V_w sin(psi - psi_w + eta)]/rho - g/V tan(phi)
    rho, eta = bearing_at(0.0)
    rel = heading0 - psi_w
    assert measured == pytest.approx(edge_rate(eta, rho, v, roll, v_w, rel), rel=1e-6, abs=1e-9)
    assert edge_drift_rad_s(eta, rho, v, v_w, rel) == pytest.approx(edge_rate(eta, rho, v, 0.0, v_w, rel), rel=1e-12)


# --- each law at its equilibrium ----------------------------------------------------


@pytest.mark.parametrize("eta_d", [35 * DEG, -35 * DEG, 15 * DEG, -60 * DEG])
def test_range_law_on_the_steady_orbit_commands_the_orbit_roll(eta_d):
    # GIVEN the steady orbit: edge at eta_d, rho_hat = R tan|eta_d|, V = 15, R = 20 (paper sec. 4)
    v, radius, k = 15.0, 20.0, 0.5
    rho_hat = radius * math.tan(abs(eta_d))
    # WHEN the range-and-bearing law is evaluated there
    roll = roll_lyapunov(eta_d, eta_d, rho_hat, v, k)
    # THEN it commands tan(phi) = V^2 / (g R / cos eta_d) toward the obstacle's side
    expected = math.copysign(math.atan(v**2 * math.cos(eta_d) / (G * radius)), eta_d)
    assert roll == pytest.approx(expected, abs=1e-12)
    # AND the edge then stands still (eq 6)
    assert edge_rate(eta_d, rho_hat, v, roll) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("eta_d", [35 * DEG, -35 * DEG])
def test_sliding_law_holds_an_orbit_with_the_edge_inside_the_boundary_layer(eta_d):
    # GIVEN the paper's parameters V = 15, R = 20, beta0 = 0.5, rho_hat_min = 1, epsilon = 2 deg
    v, radius, beta0, rho_hat_min, eps = 15.0, 20.0, 0.5, 1.0, 2 * DEG
    side = math.copysign(1.0, eta_d)

    def needed(edge):  # roll that holds the steady orbit whose edge is at ``edge`` (eq 6 = 0)
        return side * math.atan(v**2 * math.cos(edge) / (G * radius))

    # WHEN the edge sits exactly at eta_d the bearing-only law commands no turn (s = 0) ...
    assert roll_sliding(eta_d, eta_d, v, rho_hat_min, beta0, eps) == 0.0
    # ... and at eta_d + epsilon (further out) at least the orbit's turn
    outer = eta_d + side * eps
    assert side * roll_sliding(outer, eta_d, v, rho_hat_min, beta0, eps) >= side * needed(outer)
    # THEN (intermediate values) the steady orbit has its edge within epsilon of eta_d,
    # radius between R / cos(eta_d) and R / cos(eta_d + epsilon): the bisection finds it
    lo, hi = eta_d, outer
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if side * (roll_sliding(mid, eta_d, v, rho_hat_min, beta0, eps) - needed(mid)) < 0:
            lo = mid
        else:
            hi = mid
    assert 0.0 < side * (lo - eta_d) < eps


@pytest.mark.parametrize("eta_d", [35 * DEG, -35 * DEG])
@pytest.mark.parametrize("rho_hat", [30.0, 100.0])
def test_wall_laws_fly_wings_level_parallel_to_the_wall(eta_d, rho_hat):
    # GIVEN psi = psi_w (parallel), the virtual obstacle at eta_d, V_w = V (eq 8)
    v = 15.0
    # THEN both wall laws command wings level: the wall point keeps its bearing
    assert roll_lyapunov(eta_d, eta_d, rho_hat, v, 0.5, v, 0.0) == pytest.approx(0.0, abs=1e-12)
    assert roll_sliding(eta_d, eta_d, v, 1.0, 0.5, 2 * DEG, v, 0.0) == 0.0
    assert edge_rate(eta_d, rho_hat, v, 0.0, v, 0.0) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("rel_heading", [0.0, 0.7, -1.2])
def test_cylinder_laws_are_the_wall_laws_with_zero_wall_speed_remark_3_1(rel_heading):
    # GIVEN a state, and wall laws with V_w = 0 at any relative heading
    eta_hat, eta_d, rho_hat, v = 20 * DEG, 35 * DEG, 40.0, 15.0
    # THEN they are eqs (14) and (17) as printed (in eq (6)'s sign convention); the paper's
    # (19) as printed would give the negative of (14)
    assert roll_lyapunov(eta_hat, eta_d, rho_hat, v, 0.5, 0.0, rel_heading) == pytest.approx(
        eq14(eta_hat, eta_d, rho_hat, v, 0.5), abs=1e-12
    )
    assert roll_sliding(eta_hat, eta_d, v, 1.0, 0.5, 2 * DEG, 0.0, rel_heading) == pytest.approx(
        eq17(eta_hat, eta_d, v, 1.0, 0.5, 2 * DEG), abs=1e-12
    )


# --- signs --------------------------------------------------------------------------


def _laws(eta_hat, eta_d, rho_hat=50.0, v=15.0):
    return {
        "lyapunov": roll_lyapunov(eta_hat, eta_d, rho_hat, v, 0.5),
        "sliding": roll_sliding(eta_hat, eta_d, v, 1.0, 0.5, 2 * DEG),
    }


@pytest.mark.parametrize("law", ["lyapunov", "sliding"])
def test_edge_left_of_desired_turns_left_and_moves_it_right(law):
    # GIVEN an obstacle passed on the right (eta_d = 35 deg) whose edge is only 10 deg right
    eta_hat, eta_d, rho_hat, v = 10 * DEG, 35 * DEG, 50.0, 15.0
    roll = _laws(eta_hat, eta_d, rho_hat, v)[law]
    # THEN the aircraft turns left, away from the obstacle, and the edge moves right (eq 6)
    assert roll < 0.0
    assert edge_rate(eta_hat, rho_hat, v, roll) > 0.0


@pytest.mark.parametrize("law", ["lyapunov", "sliding"])
def test_edge_right_of_desired_turns_toward_it_and_moves_it_left(law):
    # GIVEN the edge further out (60 deg) than desired (35 deg)
    eta_hat, eta_d, rho_hat, v = 60 * DEG, 35 * DEG, 50.0, 15.0
    roll = _laws(eta_hat, eta_d, rho_hat, v)[law]
    # THEN the aircraft turns right and the edge comes back toward the nose
    assert roll > 0.0
    assert edge_rate(eta_hat, rho_hat, v, roll) < 0.0


@pytest.mark.parametrize("law", ["lyapunov", "sliding"])
def test_edge_dead_ahead_of_a_left_obstacle_turns_right(law):
    # GIVEN an obstacle passed on the left (eta_d = -35 deg) with its edge on the nose
    roll = _laws(0.0, -35 * DEG)[law]
    # THEN the aircraft turns right, away from it
    assert roll > 0.0


@pytest.mark.parametrize("law", ["lyapunov", "sliding"])
def test_edge_behind_right_is_brought_forward(law):
    # GIVEN an edge behind on the right (170 deg) with eta_d = 35 deg
    eta_hat, eta_d, rho_hat, v = 170 * DEG, 35 * DEG, 50.0, 15.0
    roll = _laws(eta_hat, eta_d, rho_hat, v)[law]
    # THEN the command is a finite right turn that moves the edge toward the nose
    assert 0.0 < roll < math.pi / 2
    assert edge_rate(eta_hat, rho_hat, v, roll) < 0.0


# --- Lyapunov decrease over random states -------------------------------------------

angles = st.floats(-math.pi, math.pi)
desired = st.floats(-80 * DEG, 80 * DEG)
airspeeds = st.floats(5.0, 40.0)
rel_headings = st.floats(-math.pi / 2, math.pi / 2)  # psi - psi_w, companion.messages' range
gains = st.floats(0.05, 5.0)


@PROPERTY
@given(
    eta_hat=angles, eta_d=desired, rho_hat=st.floats(0.5, 1000.0), v=airspeeds, k=gains,
    rel=rel_headings, wall=st.booleans(),
)
def test_range_laws_make_the_lyapunov_function_decrease_at_rate_k(eta_hat, eta_d, rho_hat, v, k, rel, wall):
    # GIVEN any state near a cylinder (V_w = 0) or a wall (V_w = V cos(psi - psi_w), eq 8)
    v_w = v * math.cos(rel) if wall else 0.0
    # WHEN the range-and-bearing law (14)/(19) commands the roll
    roll = roll_lyapunov(eta_hat, eta_d, rho_hat, v, k, v_w, rel)
    # THEN with W = s^2/2, s = eta_hat - eta_d: W_dot = s s_dot = -k s^2
    s = eta_hat - eta_d
    s_dot = edge_rate(eta_hat, rho_hat, v, roll, v_w, rel)
    assert s * s_dot == pytest.approx(-k * s * s, rel=1e-8, abs=1e-9)


@PROPERTY
@given(
    eta_hat=angles, eta_d=desired, rho_hat_min=st.floats(0.5, 50.0), extra_range=st.floats(0.0, 1000.0),
    v=airspeeds, beta0=gains, epsilon=st.floats(0.1 * DEG, 20 * DEG), rel=rel_headings, wall=st.booleans(),
)
def test_sliding_laws_make_s_shrink_by_at_least_beta0_outside_the_boundary_layer(
    eta_hat, eta_d, rho_hat_min, extra_range, v, beta0, epsilon, rel, wall
):
    # GIVEN any state with rho_hat >= rho_hat_min, near a cylinder or a wall
    rho_hat = rho_hat_min + extra_range
    v_w = v * math.cos(rel) if wall else 0.0
    # WHEN the bearing-only law (17)/(22) commands the roll (it never needs rho_hat)
    roll = roll_sliding(eta_hat, eta_d, v, rho_hat_min, beta0, epsilon, v_w, rel)
    # THEN eq (18)/(23): s s_dot <= -beta0 |s| whenever |s| > epsilon
    s = eta_hat - eta_d
    s_dot = edge_rate(eta_hat, rho_hat, v, roll, v_w, rel)
    if abs(s) > epsilon:
        assert s * s_dot <= -beta0 * abs(s) + 1e-9 * (1.0 + abs(s_dot))
    # AND the command never exceeds a right angle (it is finite, before any roll limit)
    assert abs(roll) < math.pi / 2


@PROPERTY
@given(
    eta_hat=angles, eta_d=desired, rho_hat=st.floats(0.5, 1000.0), v=airspeeds, k=gains,
    rel=rel_headings, v_w=st.floats(0.0, 40.0),
)
def test_laws_are_side_agnostic_mirror_images(eta_hat, eta_d, rho_hat, v, k, rel, v_w):
    # GIVEN a state and its left-right mirror image (bearings and psi - psi_w negated)
    # THEN every law's roll command is mirrored too: one law serves both sides
    assert roll_lyapunov(-eta_hat, -eta_d, rho_hat, v, k, v_w, -rel) == pytest.approx(
        -roll_lyapunov(eta_hat, eta_d, rho_hat, v, k, v_w, rel), abs=1e-12
    )
    assert roll_sliding(-eta_hat, -eta_d, v, 1.0, k, 2 * DEG, v_w, -rel) == pytest.approx(
        -roll_sliding(eta_hat, eta_d, v, 1.0, k, 2 * DEG, v_w, rel), abs=1e-12
    )


def test_a_small_roll_limit_can_break_the_sliding_guarantee():
    # GIVEN an edge at 60 deg, 5 m away, wanted at 30 deg, V = 15 m/s: it drifts outward at
    # V sin(60)/5 = 2.6 rad/s, so holding it needs g/V tan(phi) > 2.6 + beta0, phi > 78 deg
    eta_hat, eta_d, rho_hat, v = 60 * DEG, 30 * DEG, 5.0, 15.0
    roll = roll_sliding(eta_hat, eta_d, v, 1.0, 0.5, 2 * DEG)
    s = eta_hat - eta_d
    # WHEN unlimited, the command satisfies eq (18)
    assert s * edge_rate(eta_hat, rho_hat, v, roll) <= -0.5 * abs(s)
    # BUT WHEN the autopilot clamps it to 45 deg, g/V tan(45) = 0.65 rad/s < 2.6 rad/s:
    clamped = limit_roll(roll, 45 * DEG)
    assert clamped == pytest.approx(45 * DEG)
    # THEN s grows: the Lyapunov function increases. Avoidance holds only inside the envelope
    # (turn radius V^2/(g tan phi_max) against detection range)
    assert s * edge_rate(eta_hat, rho_hat, v, clamped) > 0.0


# --- closed loop: the laws fly the orbit of fig. 3 ----------------------------------


@pytest.mark.parametrize("law", ["lyapunov", "sliding"])
@pytest.mark.parametrize("side", [+1, -1])
def test_closed_loop_converges_to_the_orbit_radius(law, side):
    # GIVEN V = 15 m/s heading north, a cylinder R = 20 m at 150 m, 30 m off to one side,
    # passed on that side with eta_d = side * 35 deg; roll applied directly (no lag or limit)
    v, radius, eta_d, eps = 15.0, 20.0, side * 35 * DEG, 2 * DEG
    centre = (150.0, side * 30.0)
    position, heading, dt = (0.0, 0.0), 0.0, 0.005
    radii, closest = [], math.inf
    # WHEN the law is flown for 60 s against the true edge geometry (eq (1), 200 Hz)
    for step in range(int(60.0 / dt)):
        eta_hat, rho_hat = cylinder_edge(*bearing_and_range(position, heading, centre), radius, side)
        if law == "lyapunov":
            roll = roll_lyapunov(eta_hat, eta_d, rho_hat, v, 0.5)
        else:
            roll = roll_sliding(eta_hat, eta_d, v, 10.0, 0.5, eps)
        position, heading = fly(position, heading, v, roll, dt)
        closest = min(closest, math.dist(position, centre))
        if step * dt >= 50.0:
            radii.append(math.dist(position, centre))
    # THEN it never touches the cylinder
    assert closest > radius
    # AND it circles at R / cos(eta_d) (paper fig. 3); the sliding law's edge
    # rests within epsilon of eta_d, so its radius lies between R/cos(eta_d) and R/cos(eta_d + eps)
    if law == "lyapunov":
        assert min(radii) == pytest.approx(radius / math.cos(eta_d), rel=1e-3)
        assert max(radii) == pytest.approx(radius / math.cos(eta_d), rel=1e-3)
    else:
        assert min(radii) >= radius / math.cos(eta_d) * (1 - 1e-3)
        assert max(radii) <= radius / math.cos(abs(eta_d) + eps) * (1 + 1e-3)


# --- degenerate inputs --------------------------------------------------------------

LYAPUNOV_ARGS = (0.3, 0.6, 40.0, 15.0, 0.5, 10.0, 0.2)
SLIDING_ARGS = (0.3, 0.6, 15.0, 1.0, 0.5, 0.035, 10.0, 0.2)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("index", range(len(LYAPUNOV_ARGS)))
def test_range_law_non_finite_input_gives_no_command(index, bad):
    # GIVEN a valid state with one argument NaN or infinite
    args = list(LYAPUNOV_ARGS)
    assert math.isfinite(roll_lyapunov(*args))
    args[index] = bad
    # THEN the law returns NaN, the documented "no command"
    assert math.isnan(roll_lyapunov(*args))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("index", range(len(SLIDING_ARGS)))
def test_sliding_law_non_finite_input_gives_no_command(index, bad):
    args = list(SLIDING_ARGS)
    assert math.isfinite(roll_sliding(*args))
    args[index] = bad
    assert math.isnan(roll_sliding(*args))


@pytest.mark.parametrize("index", range(3))
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_cylinder_edge_non_finite_input_gives_no_edge(index, bad):
    args = [50.0, 0.2, 20.0]
    args[index] = bad
    assert all(math.isnan(x) for x in cylinder_edge(*args, +1))


@pytest.mark.parametrize("rho_hat", [0.0, -1.0])
@pytest.mark.parametrize("eta_hat", [20 * DEG, -50 * DEG])
def test_range_law_at_zero_range_saturates_toward_the_edge(eta_hat, rho_hat):
    # GIVEN the edge point reached (rho_hat = 0): eq (6)'s drift V sin(eta_hat)/rho_hat
    # sweeps the edge outward without bound
    v, eta_d = 15.0, 35 * DEG
    roll = roll_lyapunov(eta_hat, eta_d, rho_hat, v, 0.5)
    # THEN the command is the limit of eq (14) as rho_hat -> 0+: a right-angle turn toward
    # the edge's side, the one that sweeps the edge back toward the nose
    assert roll == pytest.approx(math.copysign(math.pi / 2, eta_hat), abs=1e-6)
    assert roll == pytest.approx(eq14(eta_hat, eta_d, 1e-12, v, 0.5), abs=1e-6)


def test_range_law_at_zero_range_with_the_edge_on_the_nose_is_the_bearing_term_only():
    # GIVEN rho_hat = 0 and eta_hat = 0: sin(eta_hat) = 0, so no drift term is left
    roll = roll_lyapunov(0.0, 35 * DEG, 0.0, 15.0, 0.5)
    # THEN the command is atan(V k / g (0 - eta_d)): a left turn of finite size
    assert roll == pytest.approx(math.atan(15.0 * 0.5 / G * (-35 * DEG)), abs=1e-12)


@pytest.mark.parametrize("x, expected", [(0.3, 0.3), (-0.7, -0.7), (1.0, 1.0), (2.5, 1.0), (-9.0, -1.0),
                                         (math.inf, 1.0), (-math.inf, -1.0)])
def test_sat_clips_to_unit_interval(x, expected):
    assert sat(x) == expected


def test_sat_of_nan_is_nan():
    assert math.isnan(sat(math.nan))


@pytest.mark.parametrize("roll, expected", [(0.2, 0.2), (-0.2, -0.2), (1.0, 0.5), (-1.0, -0.5)])
def test_limit_roll_clamps_symmetrically(roll, expected):
    assert limit_roll(roll, 0.5) == expected


def test_limit_roll_keeps_nan():
    assert math.isnan(limit_roll(math.nan, 0.5))


@pytest.mark.parametrize(
    "angle, expected",
    [(math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi), (-3 * math.pi, math.pi),
     (0.0, 0.0), (-math.pi / 2, -math.pi / 2), (2 * math.pi + 0.5, 0.5), (-2 * math.pi - 0.5, -0.5),
     (1.5 * math.pi, -0.5 * math.pi)],
)
def test_wrap_pi_maps_into_half_open_interval(angle, expected):
    assert wrap_pi(angle) == pytest.approx(expected, abs=1e-12)


@PROPERTY
@given(angle=st.floats(-1e4, 1e4))
def test_wrap_pi_is_in_range_and_differs_by_whole_turns(angle):
    wrapped = wrap_pi(angle)
    assert -math.pi < wrapped <= math.pi
    turns = (angle - wrapped) / (2 * math.pi)
    assert turns == pytest.approx(round(turns), abs=1e-9)


@pytest.mark.parametrize("angle", [math.nan, math.inf, -math.inf])
def test_wrap_pi_of_non_finite_is_nan(angle):
    # GIVEN a heading that is not a number WHEN wrapped THEN NaN, like the laws' "no command"
    assert math.isnan(wrap_pi(angle))


@pytest.mark.parametrize("rel", [math.inf, -math.inf, math.nan])
def test_wall_point_speed_of_a_non_finite_heading_is_no_command(rel):
    # GIVEN a corrupted relative heading (math.cos(inf) would raise) THEN NaN, and the wall
    # law fed with it returns its "no command" instead of raising inside the brain
    assert math.isnan(wall_point_speed_m_s(15.0, rel))
    assert math.isnan(roll_sliding(0.1, 0.5, 15.0, 1.0, 0.5, 0.2, wall_point_speed_m_s(15.0, rel), rel))
