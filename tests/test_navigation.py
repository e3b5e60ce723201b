"""Waypoint following and the mode manager, step by step (no simulator).

Expected values come from the geometry of the situation, not from the code.
"""

import dataclasses
import math

import pytest

from companion.config import parse_config
from companion.messages import Foot, Measurement, ObstacleKind, ObstacleObservation, VehicleState
from companion.navigation import (
    Brain,
    Mode,
    Passed,
    SideMemory,
    Target,
    choose_side,
    clear_of,
    first_threat,
    line_course_rad,
    obstacle_point,
    orbit_course_rad,
    passed_half_plane,
    sequence_waypoints,
    takes_over,
    threatens,
    transition,
    width_rad,
)

D = math.radians


def config(**mission):
    return parse_config({"scenario": "t", "mission": {"waypoints_ne_m": [[1000, 0]], **mission}})


def state(t=0.0, n=0.0, e=0.0, psi=0.0, v=15.0):
    return VehicleState(t, n, e, 50.0, psi, v, 0.0)


def cyl(track, left_deg, right_deg, **kw):
    return ObstacleObservation(track, ObstacleKind.CYLINDER, D(left_deg), D(right_deg), **kw)


def wall(track, left_deg, right_deg, rel_deg, **kw):
    return ObstacleObservation(track, ObstacleKind.WALL, D(left_deg), D(right_deg),
                               wall_relative_heading_rad=D(rel_deg), **kw)


# ----------------------------------------------------------------------------- path laws


def test_on_the_line_the_course_is_the_line_direction():
    # GIVEN a leg due east and an aircraft on it; THEN chi_c = chi_q = 90 deg
    chi = line_course_rad(0.0, 50.0, (0.0, 0.0), (0.0, 100.0), 0.02, D(60))
    assert chi == pytest.approx(D(90))


def test_far_right_of_the_line_the_course_approaches_at_chi_inf():
    # GIVEN a leg due north, aircraft 10 km east (right of it): course -> chi_q - chi_inf
    chi = line_course_rad(0.0, 10_000.0, (0.0, 0.0), (100.0, 0.0), 0.02, D(60))
    assert chi == pytest.approx(-D(60), abs=D(0.2))


def test_left_of_the_line_steers_right():
    chi = line_course_rad(0.0, -20.0, (0.0, 0.0), (100.0, 0.0), 0.02, D(60))
    # e_py = -20: chi = 60 deg * (2/pi) atan(0.4)
    assert chi == pytest.approx(D(60) * 2 / math.pi * math.atan(0.4))


def test_orbit_course_on_the_circle_is_tangent_clockwise():
    # GIVEN an aircraft due north of the centre on the circle; clockwise tangent is east
    assert orbit_course_rad(60.0, 0.0, (0.0, 0.0), 60.0, 2.0) == pytest.approx(D(90))
    # half the radius inside: atan(k_orbit (30 - 60) / 60) = -45 deg, turned outward
    assert orbit_course_rad(30.0, 0.0, (0.0, 0.0), 60.0, 2.0) == pytest.approx(D(45))


def test_half_plane_switching_uses_the_bisector():
    # Leg north to (100, 0), next leg east: bisector normal (1, 1)/sqrt 2 through the waypoint
    assert not passed_half_plane(90.0, 0.0, (0.0, 0.0), (100.0, 0.0), (100.0, 100.0))
    assert passed_half_plane(95.0, 6.0, (0.0, 0.0), (100.0, 0.0), (100.0, 100.0))
    # last waypoint: plane normal to the leg
    assert passed_half_plane(100.0, -500.0, (0.0, 0.0), (100.0, 0.0), None)


# ----------------------------------------------------------------------------- threat / side / exit


def test_threat_when_the_nose_is_inside_the_widened_extent():
    ob = cyl(1, 12, 30)
    assert not threatens(ob, (0.0,), D(10))  # nose 12 deg left of the extent
    assert threatens(ob, (0.0,), D(13))
    assert threatens(ob, (D(20),), 0.0)  # desired course through it


def test_cylinder_side_is_the_edge_nearer_the_nose():
    assert choose_side(cyl(1, -5, 25)) == 1  # obstacle to the right: guide its left edge
    assert choose_side(cyl(1, -25, 5)) == -1


def test_wall_side_from_its_vanishing_direction():
    # GIVEN psi - psi_w = -60 deg (wall runs 60 deg right of the heading), chord left of
    # the vanishing bearing +60 deg: the wall is on the left of the followed direction
    assert choose_side(wall(1, -45, 45, -60, left_clipped=True, right_clipped=True)) == -1
    # mirrored
    assert choose_side(wall(1, -45, 45, 60, left_clipped=True, right_clipped=True)) == 1


def test_exit_needs_clearance_on_the_passing_side_and_a_real_edge():
    ob = cyl(1, 10, 40)
    assert clear_of(ob, 1, (D(-15),), D(20))  # 25 deg left of the left edge
    assert not clear_of(ob, 1, (D(-5),), D(20))
    assert not clear_of(ob, -1, (D(-15),), D(20))  # wrong side
    assert not clear_of(cyl(1, -45, 40, left_clipped=True), 1, (D(-80),), D(20))


# ----------------------------------------------------------------------------- the brain


def test_brain_follows_the_leg_without_obstacles():
    brain = Brain(config())
    out = brain.step(state(psi=D(10)), Measurement(0.0))
    assert out.mode is Mode.WAYPOINT
    # course loop: tan(phi) = V k_chi (chi_c - psi) / g with chi_c = 0
    expected = math.atan(15.0 * 0.8 * D(-10) / 9.80665)
    assert out.setpoint.roll_rad == pytest.approx(expected)


def test_brain_enters_avoidance_and_turns_away_from_an_obstacle_ahead():
    brain = Brain(config())
    out = brain.step(state(), Measurement(0.0, (cyl(7, -5, 20),)))
    assert out.mode is Mode.AVOID_CYLINDER and out.target_id == 7
    assert out.eta_d_rad == pytest.approx(D(35))  # obstacle to the right: eta_d > 0
    assert out.eta_hat_rad == pytest.approx(D(-5))
    assert out.setpoint.roll_rad == pytest.approx(-D(45))  # sliding law saturated left, clamped to the roll limit


def test_brain_holds_the_command_between_frames_and_drops_a_lost_target():
    brain = Brain(config())
    first = brain.step(state(0.0), Measurement(0.0, (cyl(7, -5, 20),)))
    held = brain.step(state(0.5), None)
    assert held.mode is Mode.AVOID_CYLINDER and held.setpoint.roll_rad == first.setpoint.roll_rad
    assert held.eta_hat_rad is None and held.eta_d_rad == first.eta_d_rad
    lost_s = brain.config.navigation.target_lost_s + 0.1
    lost = brain.step(state(lost_s), Measurement(lost_s))
    assert lost.mode is Mode.WAYPOINT and any("lost" in e for e in lost.events)


def test_brain_exits_when_the_waypoint_is_clear_and_not_before():
    brain = Brain(config())
    brain.step(state(0.0), Measurement(0.0, (cyl(7, -5, 20),)))
    # edge at +35 deg, waypoint (due north, bearing 0) only 35 deg left of it: exit margin 20 -> clear
    out = brain.step(state(0.1, psi=0.0), Measurement(0.1, (cyl(7, 35, 60),)))
    assert out.mode is Mode.WAYPOINT
    brain = Brain(config())
    brain.step(state(0.0), Measurement(0.0, (cyl(7, -5, 20),)))
    out = brain.step(state(0.1), Measurement(0.1, (cyl(7, 15, 60),)))  # only 15 deg clear
    assert out.mode is Mode.AVOID_CYLINDER


def test_waypoints_are_not_sequenced_while_avoiding():
    brain = Brain(config(waypoints_ne_m=[[100, 0], [200, 0]]))
    brain.step(state(0.0), Measurement(0.0, (cyl(7, -5, 20),)))
    # GIVEN the aircraft is carried past waypoint 0's half-plane while avoiding
    out = brain.step(state(0.1, n=150.0, e=40.0), Measurement(0.1, (cyl(7, 0, 20),)))
    assert out.mode is Mode.AVOID_CYLINDER and out.waypoint_index == 0


def test_mission_complete_switches_to_the_terminal_orbit():
    brain = Brain(config(waypoints_ne_m=[[100, 0]]))
    brain.step(state(0.0), None)
    out = brain.step(state(1.0, n=101.0), None)
    assert out.mission_complete and out.mode is Mode.ORBIT
    assert "waypoint 0 reached" in out.events


# ----------------------------------------------------------------------------- waypoint sequencing


LEGS = [(100.0, 0.0), (100.0, 100.0), (200.0, 100.0)]


def test_sequencing_before_the_half_plane_passes_nothing():
    assert sequence_waypoints(0, 90.0, 0.0, (0.0, 0.0), LEGS) == (0, ())


def test_sequencing_counts_a_pass_as_reached_only_within_the_acceptance_radius():
    # GIVEN the aircraft crosses waypoint 0's bisector half-plane 7.8 m from it
    index, passed = sequence_waypoints(0, 95.0, 6.0, (0.0, 0.0), LEGS, acceptance_radius_m=30.0)
    assert index == 1 and passed[0].waypoint_index == 0 and passed[0].reached
    assert passed[0].closest_m == pytest.approx(math.hypot(5.0, 6.0))
    # WHEN it crosses 58 m from it instead, having never been closer than 45 m: missed
    index, passed = sequence_waypoints(0, 150.0, -30.0, (0.0, 0.0), LEGS, closest_m=45.0, acceptance_radius_m=30.0)
    assert index == 1 and not passed[0].reached and passed[0].closest_m == 45.0
    # AND without an acceptance radius (an AUTO mission) every pass is reached
    assert sequence_waypoints(0, 150.0, -30.0, (0.0, 0.0), LEGS)[1][0].reached


def test_sequencing_passes_several_waypoints_in_one_step_and_ends_at_the_last():
    # GIVEN a position past the half-planes of waypoints 0, 1 and 2 at once
    index, passed = sequence_waypoints(0, 300.0, 300.0, (0.0, 0.0), LEGS)
    assert index == 3 and [p.waypoint_index for p in passed] == [0, 1, 2]
    # AND once complete there is nothing more to pass; NaN positions pass nothing
    assert sequence_waypoints(3, 300.0, 300.0, (0.0, 0.0), LEGS) == (3, ())
    assert sequence_waypoints(0, math.nan, 0.0, (0.0, 0.0), LEGS) == (0, ())


def test_the_brain_reports_a_waypoint_passed_far_away_as_missed_not_reached():
    # GIVEN waypoint 0 at (100, 0) with the default 30 m acceptance radius, and the
    # aircraft next seen past its half-plane at (140, 60), 72 m from it, never nearer
    brain = Brain(config(waypoints_ne_m=[[100, 0], [100, 500]]))
    brain.step(state(0.0), None)
    out = brain.step(state(1.0, n=140.0, e=60.0), None)
    assert out.waypoint_index == 1
    assert not any("reached" in e and "not reached" not in e for e in out.events)
    assert any(e.startswith("waypoint 0 missed: passed 72.1 m from it") for e in out.events)


# ----------------------------------------------------------------------------- target continuity


def test_a_target_out_of_view_for_1_s_is_kept_with_its_side():
    # GIVEN avoidance of cylinder 7, on the right (side +1, eta_d > 0), at 30 frames/s
    brain = Brain(config())
    first = brain.step(state(0.0), Measurement(0.0, (cyl(7, -5, 20),)))
    assert first.target_id == 7 and first.eta_d_rad > 0.0
    # WHEN it is out of view for 1 s (frames arrive, without it)
    for k in range(1, 31):
        out = brain.step(state(k / 30.0), Measurement(k / 30.0))
        # THEN the brain keeps it, with its side
        assert out.mode is Mode.AVOID_CYLINDER and out.target_id == 7 and out.eta_d_rad == first.eta_d_rad
    # AND when it comes back with its id the avoidance goes on against it, same side
    back = brain.step(state(31 / 30.0), Measurement(31 / 30.0, (cyl(7, 5, 40),)))
    assert back.target_id == 7 and back.eta_d_rad == first.eta_d_rad and back.eta_hat_rad == pytest.approx(D(5))


def test_an_unseen_target_is_steered_on_its_dead_reckoned_edge():
    # GIVEN cylinder 7's left edge at -5 deg, eta_d = +35 deg: the law turns hard left
    brain = Brain(config())
    first = brain.step(state(0.0), Measurement(0.0, (cyl(7, -5, 20),)))
    assert first.setpoint.roll_rad == pytest.approx(-D(45))
    # WHEN it is out of view and the heading has since turned 50 deg left
    out = brain.step(state(0.5, psi=D(-50)), Measurement(0.5))
    # THEN the edge, a static point, is at -5 + 50 = 45 deg, beyond eta_d + epsilon (40):
    # the command reverses to the right (saturated), before the edge is seen again
    assert out.target_id == 7 and out.setpoint.roll_rad == pytest.approx(D(45))


def test_a_new_threat_takes_over_while_the_target_is_unseen():
    # GIVEN avoidance of cylinder 7, then a frame without it but with cylinder 9 on the
    # nose (a narrower one, which would not preempt a visible target)
    brain = Brain(config())
    brain.step(state(0.0), Measurement(0.0, (cyl(7, -5, 20),)))
    out = brain.step(state(0.2), Measurement(0.2, (cyl(9, -4, 4),)))
    # THEN cylinder 9 is the target
    assert out.mode is Mode.AVOID_CYLINDER and out.target_id == 9
    # WHILE with cylinder 7 in view the same threat does not take over
    brain = Brain(config())
    brain.step(state(0.0), Measurement(0.0, (cyl(7, -5, 20),)))
    out = brain.step(state(0.2), Measurement(0.2, (cyl(7, -5, 20), cyl(9, -4, 4))))
    assert out.target_id == 7


def test_no_exit_while_the_nose_still_points_into_the_target():
    # GIVEN avoidance of cylinder 7 on the right, its left edge 5 deg right of the nose
    # (nose inside the 10 deg entry margin) and the waypoint direction 40 deg clear of it
    brain = Brain(config())
    brain.step(state(0.0), Measurement(0.0, (cyl(7, -5, 20),)))
    out = brain.step(state(0.1, psi=D(45)), Measurement(0.1, (cyl(7, 5, 30),)))
    # THEN it stays in avoidance (exiting would re-enter on the next frame: chatter)
    assert out.mode is Mode.AVOID_CYLINDER and not out.events


def test_a_much_wider_threat_preempts_the_current_target():
    brain = Brain(config())
    brain.step(state(0.0), Measurement(0.0, (cyl(1, -2, 4),)))
    out = brain.step(state(0.1), Measurement(0.1, (cyl(1, -2, 4), wall(2, -40, 40, 80))))
    assert out.mode is Mode.FOLLOW_WALL and out.target_id == 2


def test_nan_bearing_gives_a_finite_held_command():
    brain = Brain(config())
    ok = brain.step(state(0.0), Measurement(0.0, (cyl(7, -5, 20),)))
    out = brain.step(state(0.1), Measurement(0.1, (cyl(7, math.nan, 20),)))
    assert math.isfinite(out.setpoint.roll_rad) and out.setpoint.roll_rad == ok.setpoint.roll_rad
    assert any("no finite command" in e for e in out.events)


# ----------------------------------------------------------------------------- safety property

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

angles = st.one_of(st.floats(-math.pi, math.pi), st.sampled_from([math.nan, math.inf, -math.inf]))
observations = st.builds(
    lambda track, kind, a, b, lc, rc, rel, rng: ObstacleObservation(
        track, kind, min(a, b) if not (math.isnan(a) or math.isnan(b)) else a, max(a, b) if not (
            math.isnan(a) or math.isnan(b)) else b, lc, rc, rel if kind is ObstacleKind.WALL else None, rng, rng),
    st.integers(0, 3), st.sampled_from(list(ObstacleKind)), angles, angles, st.booleans(), st.booleans(),
    st.one_of(st.none(), angles), st.one_of(st.none(), st.floats(0.0, 500.0)),
)
frames = st.one_of(st.none(), st.lists(observations, max_size=4).map(tuple))


@settings(max_examples=150, deadline=None)
@given(
    law=st.sampled_from(["sliding", "lyapunov"]),
    steps=st.lists(st.tuples(frames, st.floats(-2000, 2000), st.floats(-2000, 2000), angles,
                             st.one_of(st.floats(5.0, 30.0), st.just(math.nan))), min_size=1, max_size=25),
)
def test_every_setpoint_is_finite_and_within_the_roll_limit(law, steps):
    # GIVEN any sequence of frames (NaN and inf bearings, clipped edges, missing ranges and
    # wall headings) and vehicle states (NaN/inf heading, NaN airspeed included)
    brain = Brain(parse_config({"scenario": "t", "guidance": {"law": law},
                                "mission": {"waypoints_ne_m": [[300, 0], [300, 300]]}}))
    limit = math.radians(45.0)
    for i, (obs, n, e, psi, v) in enumerate(steps):
        t = 0.1 * i
        out = brain.step(VehicleState(t, n, e, 50.0, psi, v, 0.0), None if obs is None else Measurement(t, obs))
        # THEN the one output the autopilot gets is always a finite roll inside its limit
        assert math.isfinite(out.setpoint.roll_rad)
        assert abs(out.setpoint.roll_rad) <= limit + 1e-12


# ----------------------------------------------------------------------------- misclassification
# Priority by range, side memory and kind flips (module docstring, "Priority", "Side
# memory"): the brain stays safe when the camera gets a range or a kind wrong. The
# situations are those of the textured demo mission's collision (issue 8).

NAV = config().navigation


def seen_cylinder(track, aircraft, centre, radius, *, ranged=True, kind=ObstacleKind.CYLINDER, fov_deg=45.0):
    """A cylinder as the camera reports it from ``aircraft`` (n, e, psi_deg): edges eta -/+
    asin(R/rho) clipped to the field of view, eqs (4)-(5), and its nearest point rho - R
    (1-sigma 1 m) when ``ranged``."""
    n, e, psi = aircraft
    dn, de = centre[0] - n, centre[1] - e
    rho = math.hypot(dn, de)
    eta = math.degrees(math.atan2(de, dn)) - psi
    half = math.degrees(math.asin(radius / rho))
    left, right = max(eta - half, -fov_deg), min(eta + half, fov_deg)
    return ObstacleObservation(
        track, kind, D(left), D(right), left_clipped=eta - half < -fov_deg, right_clipped=eta + half > fov_deg,
        wall_relative_heading_rad=0.0 if kind is ObstacleKind.WALL else None,
        range_m=rho - radius if ranged else None, range_sigma_m=1.0 if ranged else None)


def test_a_far_wide_wall_with_a_range_does_not_preempt_a_near_cylinder():
    # GIVEN cylinder 13 avoided, its nearest point 47 m away (sigma 2 m), 15 deg wide
    near = cyl(13, -20, -5, range_m=47.0, range_sigma_m=2.0)
    target = Target(13, ObstacleKind.CYLINDER, -1, 0.0)
    # WHEN a wall 33 deg wide across the nose is reported at 89 m (its foot misread: it is
    # hundreds of metres away), more than preempt_width_ratio (1.5) times wider
    far = wall(14, -4, 29, 60, range_m=89.0, range_sigma_m=1.0)
    assert width_rad(far) > NAV.preempt_width_ratio * width_rad(near)
    out = transition(Mode.AVOID_CYLINDER, target, (near, far), 0.1, (0.0,), (0.0,), False, NAV)
    # THEN the cylinder stays the target: 89 + 2 x 1 + 10 m is not below 47 - 2 x 2 m
    assert out.target == Target(13, ObstacleKind.CYLINDER, -1, 0.1) and out.mode is Mode.AVOID_CYLINDER
    # AND a threat credibly nearer does take over, however narrow: 20 + 2 + 10 < 43
    close = cyl(15, -2, 3, range_m=20.0, range_sigma_m=1.0)
    out = transition(Mode.AVOID_CYLINDER, target, (near, close), 0.1, (0.0,), (0.0,), False, NAV)
    assert out.target is not None and out.target.track_id == 15
    # BUT one nearer only within the sigmas and the margin does not: 36 + 2 + 10 > 43
    out = transition(Mode.AVOID_CYLINDER, target, (near, cyl(15, -2, 30, range_m=36.0, range_sigma_m=1.0)), 0.1,
                     (0.0,), (0.0,), False, NAV)
    assert out.target is not None and out.target.track_id == 13


def test_a_ranged_wall_does_not_preempt_an_unranged_cylinder_clipped_by_the_border():
    # GIVEN the demo's near cylinder seen clipped at the image border, 9 deg wide, with no
    # range (its foot below the view: it may be very near) and the far wall with a range
    near = cyl(13, -48, -39, left_clipped=True)
    far = wall(14, -4, 29, 60, range_m=89.0, range_sigma_m=1.0)
    target = Target(13, ObstacleKind.CYLINDER, -1, 0.0)
    out = transition(Mode.AVOID_CYLINDER, target, (near, far), 0.1, (0.0,), (D(-30),), False, NAV)
    # THEN the cylinder stays the target (a range does not show the wall nearer than it)
    assert out.target is not None and out.target.track_id == 13
    # WHILE an unranged threat that wide (as near as the cylinder, for all the brain knows)
    # takes over by width, as without ranges
    out = transition(Mode.AVOID_CYLINDER, target, (near, wall(14, -4, 29, 60)), 0.1, (0.0,), (D(-30),), False, NAV)
    assert out.target is not None and out.target.track_id == 14


def test_of_new_threats_a_credibly_nearer_one_is_taken_before_a_wider_one():
    # GIVEN no target and two threats: a wall 40 deg wide at 85 m, a cylinder 10 deg wide at 30 m
    threats = (wall(1, -20, 20, 60, range_m=85.0, range_sigma_m=2.0), cyl(2, -5, 5, range_m=30.0, range_sigma_m=2.0))
    assert first_threat(threats, NAV).track_id == 2
    # AND without ranges the widest, as before
    assert first_threat((wall(1, -20, 20, 60), cyl(2, -5, 5)), NAV).track_id == 1
    # AND a threat with no range takes over by width, 1.5 times, from a target with or without one
    target = Target(1, ObstacleKind.CYLINDER, 1, 0.0)
    for ranged in ({}, {"range_m": 40.0, "range_sigma_m": 1.0}):
        assert takes_over(cyl(2, -5, 5), cyl(1, -2, 2, **ranged), target, (), True, NAV)
        assert not takes_over(cyl(2, -5, 5), cyl(1, -4, 4, **ranged), target, (), True, NAV)


def test_a_recently_avoided_obstacle_is_never_attached_on_the_other_side_as_a_continuing_wall():
    # GIVEN wall 14 followed on the right (guided on its left edge, at -10 deg) and
    # obstacle 13, avoided a moment ago keeping it on the LEFT, now seen as a wall that
    # reaches the followed edge and runs on left of it: to continuing_wall a corner
    followed = wall(14, -10, 20, 0)
    back = wall(13, -44, -9, 0, left_clipped=True)
    target = Target(14, ObstacleKind.WALL, 1, 0.0)
    plain = transition(Mode.FOLLOW_WALL, target, (followed, back), 0.1, (0.0,), (0.0,), False, NAV, D(-10))
    assert plain.target is not None and (plain.target.track_id, plain.target.side) == (13, 1)
    # WHEN the side memory says 13 was kept on the left
    passed = (Passed(13, -1, 0.0, None, None),)
    out = transition(Mode.FOLLOW_WALL, target, (followed, back), 0.1, (0.0,), (0.0,), False, NAV, D(-10),
                     passed=passed)
    # THEN it is not taken for the followed wall's next face on the right
    assert out.target == Target(14, ObstacleKind.WALL, 1, 0.1)
    # AND when it threatens with wall 14 out of view, it is taken on the left, as it was passed
    out = transition(Mode.FOLLOW_WALL, target, (wall(13, -30, 5, 0, left_clipped=True),), 0.2, (0.0,), (0.0,),
                     False, NAV, D(-10), passed=passed)
    assert out.target is not None and (out.target.track_id, out.target.side) == (13, -1)
    assert any("keeping it on the left (the side it was passed on)" in e for e in out.events)


def test_a_placed_obstacle_keeps_its_side_under_a_new_track_id_and_kind():
    # GIVEN a cylinder of 15 m radius at (100, 20) approached from the origin heading
    # north, ranged: it is passed on the right (its left edge nearer the nose), side +1
    brain = Brain(config())
    centre, radius = (100.0, 20.0), 15.0
    out = brain.step(state(0.0), Measurement(0.0, (seen_cylinder(3, (0, 0, 0), centre, radius),)))
    assert out.target_id == 3 and brain.target is not None and brain.target.side == 1
    # WHEN the tracker loses it (target_lost_s) and, 2 s on and 30 m nearer, sees a "wall"
    # with a new id covering the same bearings, whose vanishing point puts it on the left
    lost_s = brain.config.navigation.target_lost_s + 0.1
    brain.step(state(lost_s, n=10.0), Measurement(lost_s))
    assert brain.target is None
    pose = (30.0, 0.0, 0.0)
    ghost = dataclasses.replace(seen_cylinder(9, pose, centre, radius, kind=ObstacleKind.WALL),
                                wall_relative_heading_rad=D(-60.0))
    assert choose_side(ghost) == -1
    out = brain.step(state(2.0, n=30.0), Measurement(2.0, (ghost,)))
    # THEN it is taken on the right: the brain put the cylinder's centre there (its bearing
    # from here is inside the ghost's extent), and passing it on the left would cross it
    assert out.target_id == 9 and brain.target.side == 1 and out.mode is Mode.FOLLOW_WALL
    assert any("the side obstacle 3, there, was passed on" in e for e in out.events)
    # AND once side_memory_s has passed since it was last the target, the ghost's own side holds
    brain = Brain(config())
    brain.step(state(0.0), Measurement(0.0, (seen_cylinder(3, (0, 0, 0), centre, radius),)))
    later = brain.config.navigation.side_memory_s + 0.5
    brain.step(state(lost_s, n=10.0), Measurement(lost_s))
    brain.step(state(later, n=30.0), Measurement(later, (ghost,)))
    assert brain.target is not None and brain.target.side == -1


def test_the_side_memory_places_a_cylinder_at_its_centre_and_sees_it_from_the_aircraft():
    # GIVEN a cylinder R = 20 m whose centre is 100 m dead ahead: h = asin(0.2), rho - R = 80 m
    ob = seen_cylinder(1, (0, 0, 0), (100.0, 0.0), 20.0)
    bearing, rng = obstacle_point(ob, 1)
    # THEN the point is the centre: rho = (rho - R) / (1 - sin h)
    assert bearing == pytest.approx(0.0, abs=1e-12) and rng == pytest.approx(100.0)
    # AND from the geometric sensor's tangent range t = sqrt(rho^2 - R^2): rho = t / cos h
    exact = dataclasses.replace(ob, range_m=None, range_sigma_m=None, left_range_m=math.sqrt(100.0**2 - 400.0),
                                right_range_m=math.sqrt(100.0**2 - 400.0))
    assert obstacle_point(exact, -1)[1] == pytest.approx(100.0)
    # AND with no range, or clipped with no edge range, there is no point
    assert obstacle_point(cyl(1, -5, 5), 1) is None
    assert obstacle_point(cyl(1, -45, 5, left_clipped=True, range_m=30.0, range_sigma_m=1.0), 1) is None
    # WHEN remembered, seen from (20, 30) heading north: the centre at atan2(-30, 80) and
    # hypot(80, 30); behind the beam or beyond r_det: no bearing
    memory = SideMemory(config())
    memory.note(state(0.0), Target(1, ObstacleKind.CYLINDER, 1, 0.0), ob, None)
    (seen,) = memory.seen_from(state(1.0, n=20.0, e=30.0))
    assert seen.bearing_rad == pytest.approx(math.atan2(-30.0, 80.0)) and seen.range_m == pytest.approx(
        math.hypot(80.0, 30.0))
    assert seen.track_id == 1 and seen.side == 1
    assert memory.seen_from(state(1.0, n=150.0))[0].bearing_rad is None  # passed: behind
    assert memory.seen_from(state(1.0, n=-10.0))[0].bearing_rad is None  # 110 m > r_det 100 m
    assert memory.seen_from(state(NAV.side_memory_s + 0.1)) == ()  # forgotten


def test_a_wall_is_placed_from_its_guided_edge_only_when_that_edge_is_not_the_image_border():
    # GIVEN a wall on the left (side -1, guided on its right edge at +10 deg) whose foot line
    # lies 40 m off with its nearest point at -60 deg: at +10 deg it is 40 / cos(70 deg) away
    foot = Foot(60.0, 1.0, D(-60), 40.0)
    ob = wall(1, -45, 10, 0, left_clipped=True, foot=foot)
    # THEN the remembered point is the foot line's at that edge
    bearing, rng = obstacle_point(ob, -1)
    assert bearing == pytest.approx(D(10)) and rng == pytest.approx(40.0 / math.cos(D(70)))
    # AND with that edge the image border there is none, foot line or edge range notwithstanding:
    # the border moves with the view, not with the wall
    clipped = dataclasses.replace(ob, right_clipped=True, right_range_m=50.0, right_range_sigma_m=1.0)
    assert obstacle_point(clipped, -1) is None


def test_an_unranged_wall_taking_over_from_an_unseen_wall_target_takes_its_side():
    # GIVEN wall 1 followed on the left (side -1), out of view for less than target_lost_s,
    # and wall 5, unranged, no placed point covering it, across the nose, its chord right
    # of the vanishing bearing -rel = -60 deg: by itself it would be taken on the right
    target = Target(1, ObstacleKind.WALL, -1, 0.0)
    phantom = wall(5, -20, 30, 60)
    assert choose_side(phantom) == 1
    t = 0.5 * NAV.target_lost_s
    # WHEN it threatens
    out = transition(Mode.FOLLOW_WALL, target, (phantom,), t, (0.0,), (0.0,), False, NAV)
    # THEN it is taken on the left, the unseen target's side (nothing says it is another wall)
    assert out.target == Target(5, ObstacleKind.WALL, -1, t)
    assert any("(the side of obstacle 1, unseen)" in e for e in out.events)
    # AND a ranged one, or one once the target is lost, is taken on its own side
    ranged = dataclasses.replace(phantom, range_m=60.0, range_sigma_m=1.0)
    out = transition(Mode.FOLLOW_WALL, target, (ranged,), t, (0.0,), (0.0,), False, NAV)
    assert out.target is not None and out.target.side == 1
    late = NAV.target_lost_s + 0.1
    out = transition(Mode.FOLLOW_WALL, target, (phantom,), late, (0.0,), (0.0,), False, NAV)
    assert out.target is not None and out.target.side == 1


@pytest.mark.parametrize("side", [1, -1])
def test_a_target_whose_kind_flips_keeps_its_side_and_the_kind_it_was_taken_with(side):
    # GIVEN cylinder 7 avoided on the side its edge nearer the nose gives
    brain = Brain(config())
    first = brain.step(state(0.0), Measurement(0.0, (cyl(7, -5, 20) if side > 0 else cyl(7, -20, 5),)))
    assert brain.target is not None and brain.target.side == side
    assert first.mode is Mode.AVOID_CYLINDER
    # WHEN the same track is reported a wall, whose vanishing point alone would give the other side
    flipped = wall(7, -5, 20, -60 * side) if side > 0 else wall(7, -20, 5, -60 * side)
    assert choose_side(flipped) == -side
    out = brain.step(state(0.1), Measurement(0.1, (flipped,)))
    # THEN it is still avoided as the cylinder it was taken for (a wall mode would round its
    # silhouette edge as a real end, a circle reaching into the cylinder), on the same side,
    # with the cylinder's eta_d
    assert out.mode is Mode.AVOID_CYLINDER and out.target_id == 7
    assert brain.target is not None and brain.target.side == side
    assert out.eta_d_rad == pytest.approx(side * brain.config.guidance.eta_d_cylinder_rad) == first.eta_d_rad


def test_an_obstacle_avoided_before_the_target_and_back_in_the_way_takes_over_again():
    # GIVEN cylinder 11 avoided from t = 0 keeping it on the left, left for wall 10 at
    # t = 5 (taken on the right: guided on its left edge, so the aircraft turns left),
    # and 11, clipped at the border with no range, now back across the nose
    back = cyl(11, -45, -8, left_clipped=True)
    followed = wall(10, -20, 50, 0)
    target = Target(10, ObstacleKind.WALL, 1, 5.0)
    passed = (Passed(11, -1, 0.0, None, None), Passed(10, 1, 5.0, None, None))
    # (by width alone it would not: 37 deg against the wall's 70)
    assert transition(Mode.FOLLOW_WALL, target, (back, followed), 6.0, (0.0,), (0.0,), False, NAV).target == (
        Target(10, ObstacleKind.WALL, 1, 6.0))
    out = transition(Mode.FOLLOW_WALL, target, (back, followed), 6.0, (0.0,), (0.0,), False, NAV, passed=passed)
    # THEN it is the target again, on the left, as it was passed
    assert out.target == Target(11, ObstacleKind.CYLINDER, -1, 6.0) and out.mode is Mode.AVOID_CYLINDER
    # AND the wall, avoided after it, does not take over back while 11 is in the way (no
    # chatter), however wide, unless credibly nearer by range
    target = out.target
    out = transition(Mode.AVOID_CYLINDER, target, (back, followed), 6.1, (0.0,), (0.0,), False, NAV, passed=passed)
    assert out.target is not None and out.target.track_id == 11
    # BUT an obstacle avoided before, now ranged, never takes over from an unranged target
    # (the demo's far wall, its foot misread at 89 m, against the near cylinder being passed)
    far = wall(14, -4, 29, 60, range_m=89.0, range_sigma_m=1.0)
    near = cyl(13, -48, -39, left_clipped=True)
    passed = (Passed(14, 1, 0.0, None, None), Passed(13, -1, 5.0, None, None))
    out = transition(Mode.AVOID_CYLINDER, Target(13, ObstacleKind.CYLINDER, -1, 5.0), (near, far), 6.0, (0.0,),
                     (D(-30),), False, NAV, passed=passed)
    assert out.target is not None and out.target.track_id == 13


def test_a_near_threat_is_weighed_against_the_target_as_seen_not_its_end_circle():
    # GIVEN wall 22 followed while its real end, placed 81 m away, is rounded: the mode
    # manager sees the circle of R_e about it, 60 deg wide, while the wall itself, as seen,
    # spans 9 deg; and a cylinder 43 deg wide, clipped at the border, unranged, in the way
    rounded = wall(22, -30, 30, 0)
    as_seen = wall(22, 26, 35, 0)
    near = cyl(28, 1, 44, right_clipped=True)
    target = Target(22, ObstacleKind.WALL, -1, 0.0)
    # WHEN the mode manager weighs them THEN the cylinder takes over: 43 > 1.5 x 9 deg
    out = transition(Mode.FOLLOW_WALL, target, (rounded, near), 0.1, (0.0,), (0.0,), False, NAV,
                     target_seen=as_seen, rounding=True)
    assert out.target is not None and out.target.track_id == 28
    # AND against the circle (60 deg) it would not have
    out = transition(Mode.FOLLOW_WALL, target, (rounded, near), 0.1, (0.0,), (0.0,), False, NAV)
    assert out.target is not None and out.target.track_id == 22
    # AND with the wall out of view while its end is rounded, the target counts as unseen:
    # any threat takes over (here one 10 deg wide), and the circle alone never re-takes it
    out = transition(Mode.FOLLOW_WALL, target, (rounded, cyl(28, -2, 8)), 0.1, (0.0,), (0.0,), False, NAV,
                     rounding=True)
    assert out.target is not None and out.target.track_id == 28 and "obstacle 22 (unseen)" in out.events[0]
    out = transition(Mode.FOLLOW_WALL, target, (rounded,), 0.1, (0.0,), (0.0,), False, NAV, rounding=True)
    assert out.target == Target(22, ObstacleKind.WALL, -1, 0.1) and not out.events
