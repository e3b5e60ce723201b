"""Wall ends and corners (issue 8 part 4): a real end is rounded at the wall standoff,
a concave corner is followed into the next face, the side survives a new track id.

The wall law holds the virtual obstacle (where the wall leaves the detection range r_det)
at eta_d, which puts the aircraft at the standoff d = r_det |sin eta_d| (paper fig 6). A
real end nearer than r_det is a fixed point, and holding a fixed point at |eta_d| < 90 deg
spirals into it (rho_dot = -V cos eta_d, eq (2)): on main the aircraft passed such ends at
about 4 m. The bar here is the issue's: closest approach >= 0.8 d, no collision, every
waypoint. d comes from each mission's own r_det and eta_d_wall.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path

import pytest

from companion import config as cfg
from companion import envelope
from companion.config import load_config, parse_config, parse_yaml, read_text
from companion.guidance import wall_standoff_m
from companion.messages import Foot, Measurement, ObstacleKind, ObstacleObservation, VehicleState
from companion.navigation import (
    Brain,
    Mode,
    Target,
    choose_side,
    continuing_wall,
    end_tangent,
    real_end_fix,
    transition,
)
from companion.vision.pipeline import _cut_wall
from sitl import sim
from sitl.dynamics import AircraftState
from sitl.sensors import GeometricSensor
from sitl.world import World

MISSIONS = Path(__file__).resolve().parent / "missions"
D = math.radians
R_DET = 100.0


# ----------------------------------------------------------------------------- the flag


def _sensor(*walls: list[tuple[float, float]]) -> GeometricSensor:
    world = World.from_config(cfg.World.model_validate(
        {"obstacles": [{"type": "wall", "points_ne_m": [list(p) for p in w], "height_m": 100.0} for w in walls]}))
    return GeometricSensor(cfg.Sensor(fov_deg=90.0, detection_range_m=R_DET), world)


def _one(s: GeometricSensor, n: float = 0.0, e: float = 0.0, heading_deg: float = 0.0) -> ObstacleObservation:
    m = s.measure(0.0, AircraftState(n, e, D(heading_deg), 0.0))
    assert m is not None and len(m.obstacles) == 1
    return m.obstacles[0]


def test_geometric_sensor_flags_a_wall_end_inside_the_range_and_not_the_virtual_obstacle():
    # GIVEN a wall from (60, 10) running east far past the detection circle
    o = _one(_sensor([(60.0, 10.0), (60.0, 500.0)]))
    # THEN its left edge is its real end (range hypot(60, 10) < r_det) and is flagged;
    # the right edge is the crossing with the circle (the virtual obstacle), clipped: not
    assert o.left_real_end and o.left_range_m == pytest.approx(math.hypot(60.0, 10.0))
    assert not o.right_real_end and o.right_clipped


def test_geometric_sensor_flags_both_ends_of_a_short_wall_and_neither_of_a_long_one():
    # GIVEN a 30 m wall wholly inside the circle, 50 m ahead: both edges are real ends
    o = _one(_sensor([(50.0, -15.0), (50.0, 15.0)]))
    assert o.left_real_end and o.right_real_end
    # GIVEN a long wall 60 m ahead across the path: both edges on the circle, at
    # -/+ acos(60 / r_det) = 53 deg, i.e. clipped at the 45 deg border: neither is an end
    o = _one(_sensor([(60.0, -500.0), (60.0, 500.0)]))
    assert not o.left_real_end and not o.right_real_end


def test_a_real_end_clipped_by_the_field_of_view_is_not_flagged():
    # GIVEN a wall whose real end at (20, -40) lies 63 deg left, beyond the 45 deg border
    o = _one(_sensor([(20.0, -40.0), (20.0, 500.0)]))
    # THEN the left edge is the border, not the end
    assert o.left_clipped and not o.left_real_end


def _foot_wall(left_deg: float, right_deg: float, distance_m: float, normal_deg: float, sigma_m: float = 1.0,
               **kw) -> ObstacleObservation:
    foot = Foot(distance_m, sigma_m, D(normal_deg), distance_m)  # nearest foot point = the line's
    return ObstacleObservation(1, ObstacleKind.WALL, D(left_deg), D(right_deg), foot=foot,
                               wall_relative_heading_rad=0.0, **kw)


def test_the_pipeline_cut_flags_an_end_whose_foot_is_clearly_nearer_than_r_det():
    # GIVEN a foot line 50 m away, perpendicular at bearing 0, sigma 1 m at 50 m (so
    # sigma(r) = (r / 50)^2 m), gate 2 sigma, r_det 100 m: the line is within r_det for
    # |eta| < acos(50 / 100) = 60 deg
    # WHEN the left edge is at -30 deg (foot at 50 / cos 30 = 57.7 m) THEN it is a real end;
    # the right edge at +59.5 deg (foot 98.5 m, within 2 sigma = 7.8 m of r_det) is not
    ob = _cut_wall(_foot_wall(-30.0, 59.5, 50.0, 0.0), R_DET, 2.0)
    assert ob is not None and ob.left_real_end and not ob.right_real_end
    # AND an edge whose foot lies far beyond r_det is moved to the virtual point and is not an end
    ob = _cut_wall(_foot_wall(-30.0, 80.0, 50.0, 0.0), R_DET, 2.0)
    assert ob is not None and ob.right_bearing_rad == pytest.approx(D(60.0)) and not ob.right_real_end
    # AND a clipped edge (the image border) is never an end
    ob = _cut_wall(_foot_wall(-30.0, 20.0, 50.0, 0.0, left_clipped=True), R_DET, 2.0)
    assert ob is not None and not ob.left_real_end and ob.right_real_end
    # AND with a 5 m margin (vision.real_end_margin_fraction 0.05 of r_det) an edge whose
    # foot is 96.5 m away (50 / cos 58.8 deg; sigma 0.1 m at 50 m, so 2 sigma = 0.74 m there)
    # is an end without the margin, not with it (96.5 + 5 > 100)
    near_cut = _foot_wall(-30.0, 58.8, 50.0, 0.0, sigma_m=0.1)
    assert _cut_wall(near_cut, R_DET, 2.0).right_real_end
    assert not _cut_wall(near_cut, R_DET, 2.0, 5.0).right_real_end


def test_an_edge_not_standing_on_its_foot_line_is_no_real_end():
    # GIVEN the line above (50 m, perpendicular at 0 deg, sigma 1 m at 50 m), the left edge at
    # -30 deg where the line is 57.7 m off
    def left_end(own: tuple[float, float] | None) -> bool:
        ob = _foot_wall(-30.0, 20.0, 50.0, 0.0)
        assert ob.foot is not None
        ob = dataclasses.replace(ob, foot=dataclasses.replace(ob.foot, edge_feet_m=(own, None)))
        cut = _cut_wall(ob, R_DET, 2.0)
        assert cut is not None
        return cut.left_real_end

    # WHEN the edge, followed down, meets the ground there (57 +- 0.5 m) THEN it is a real end
    assert left_end((57.0, 0.5))
    # AND when it ends near the horizon, 900 +- 70 m off (fig 7 through the textured camera: the
    # sine wall's far silhouette over a foot line fitted in front of it), it is not
    assert not left_end((900.0, 70.0))
    # AND nor at the horizon; but an edge whose own foot is within gate sigmas of r_det still
    # is (errs near), as is one whose foot was not seen (None: below the view, not followed)
    assert not left_end((math.inf, math.inf))
    assert left_end((110.0, 6.0))
    assert left_end(None)


# ----------------------------------------------------------------------------- pure helpers


def test_end_tangent_is_eqs_4_and_5_and_unwraps_to_the_passing_side():
    # GIVEN an end 100 m dead ahead and a circle of 30 m about it
    t = end_tangent(0.0, 0.0, 0.0, (100.0, 0.0), 30.0, 1)
    assert t.eta_end_rad == pytest.approx(0.0)
    assert t.half_width_rad == pytest.approx(math.asin(0.3))
    assert t.tangent_range_m == pytest.approx(math.sqrt(100.0**2 - 30.0**2))
    # GIVEN an end behind, 170 deg to the left (wrap_pi gives -170 deg): passed on the
    # right (side +1) it is kept on the right: 190 deg; passed on the left it stays -170
    end = (-100.0 * math.cos(D(10.0)), -100.0 * math.sin(D(10.0)))
    assert math.degrees(end_tangent(0.0, 0.0, 0.0, end, 30.0, 1).eta_end_rad) == pytest.approx(190.0)
    assert math.degrees(end_tangent(0.0, 0.0, 0.0, end, 30.0, -1).eta_end_rad) == pytest.approx(-170.0)
    # GIVEN the aircraft inside the circle THEN the half-width is a quarter turn, no tangent
    inside = end_tangent(0.0, 0.0, 0.0, (10.0, 0.0), 30.0, 1)
    assert inside.half_width_rad == pytest.approx(math.pi / 2) and inside.tangent_range_m == 0.0


def test_real_end_fix_takes_the_edge_range_else_the_foot_line():
    flagged = ObstacleObservation(1, ObstacleKind.WALL, D(10.0), D(40.0), left_real_end=True, left_range_m=70.0)
    assert real_end_fix(flagged, 1) == (70.0, None)  # exact
    assert real_end_fix(flagged, -1) is None  # the right edge is not an end
    # GIVEN a camera's foot line 50 m away at bearing 0 (sigma 1 m there) and the flagged
    # left edge at -30 deg THEN the range is 50 / cos 30 with sigma (r / 50)^2
    cam = _foot_wall(-30.0, 20.0, 50.0, 0.0, left_real_end=True)
    r, sigma = real_end_fix(cam, 1)
    assert r == pytest.approx(50.0 / math.cos(D(30.0)))
    assert sigma == pytest.approx((r / 50.0) ** 2)
    assert real_end_fix(dataclasses.replace(cam, left_real_end=False), 1) is None
    cylinder = ObstacleObservation(2, ObstacleKind.CYLINDER, 0.0, 0.1, left_real_end=True, left_range_m=50.0)
    assert real_end_fix(cylinder, 1) is None


def _wall(track: int, left_deg: float, right_deg: float, rel_deg: float = 0.0) -> ObstacleObservation:
    return ObstacleObservation(track, ObstacleKind.WALL, D(left_deg), D(right_deg),
                               wall_relative_heading_rad=D(rel_deg))


NAV = cfg.Navigation()


@pytest.mark.parametrize("side", [1, -1])
def test_continuing_wall_takes_the_next_face_on_the_passing_side_only(side):
    # Bearings written for side +1 (the followed wall on the right, guided on its left edge
    # at +30 deg); mirrored for side -1.
    def w(track, lo, hi):
        return _wall(track, lo, hi) if side > 0 else _wall(track, -hi, -lo)

    target = Target(0, ObstacleKind.WALL, side, 0.0)
    edge = D(30.0) * side
    threat = (0.0,)
    # A face meeting the edge and running on past it (a corner): continues
    assert continuing_wall((w(1, -40.0, 30.0),), target, edge, NAV.wall_corner_gap_rad, threat, 0.0).track_id == 1
    # A face wholly past the edge that threatens (ahead, across the nose): continues
    assert continuing_wall((w(1, -20.0, 10.0),), target, edge, NAV.wall_corner_gap_rad, threat, 0.0).track_id == 1
    # ... but not if it is out of the way (far on the passing side, nose and course clear)
    assert continuing_wall((w(1, -40.0, -20.0),), target, edge, NAV.wall_corner_gap_rad, threat, 0.0) is None
    # The same wall under a new id, its near edge within the 3 deg gap of the edge: continues
    assert continuing_wall((w(1, 32.0, 45.0),), target, edge, NAV.wall_corner_gap_rad, threat, 0.0).track_id == 1
    # A wall behind the followed edge by more than the gap (on the followed wall's own
    # side): not a continuation
    assert continuing_wall((w(1, 34.0, 45.0),), target, edge, NAV.wall_corner_gap_rad, threat, 0.0) is None
    # The target itself and cylinders never count
    assert continuing_wall((w(0, -40.0, 30.0),), target, edge, NAV.wall_corner_gap_rad, threat, 0.0) is None
    cyl = dataclasses.replace(w(1, -40.0, 30.0), kind=ObstacleKind.CYLINDER)
    assert continuing_wall((cyl,), target, edge, NAV.wall_corner_gap_rad, threat, 0.0) is None


def test_a_wider_next_face_does_not_flip_the_side_at_a_concave_corner():
    # GIVEN a wall followed on the right (guided edge +30 deg) and the next face of a
    # concave corner ahead, three times wider, whose own vanishing point would put it on
    # the left (choose_side: its chord lies left of -rel = +80 deg: side -1)
    followed = _wall(0, 30.0, 45.0, rel_deg=0.0)
    face = _wall(1, -40.0, 12.0, rel_deg=-80.0)
    target = Target(0, ObstacleKind.WALL, 1, 0.0)
    # WHEN the mode manager sees both
    out = transition(Mode.FOLLOW_WALL, target, (followed, face), 0.1, (0.0,), (0.0,), False, NAV, D(30.0))
    # THEN the face is followed on the same side, not taken over by width with a new side
    assert out.target == Target(1, ObstacleKind.WALL, 1, 0.1) and out.mode is Mode.FOLLOW_WALL
    # AND without the followed edge (as on main) the width preemption flips it to the left
    old = transition(Mode.FOLLOW_WALL, target, (followed, face), 0.1, (0.0,), (0.0,), False, NAV)
    assert old.target is not None and old.target.track_id == 1 and old.target.side == -1


# ----------------------------------------------------------------------------- the brain, step by step


def _brain(waypoint_ne: tuple[float, float] = (1000.0, 100.0)) -> Brain:
    return Brain(parse_config({
        "scenario": "t", "sensor": {"detection_range_m": 80.0},
        "guidance": {"eta_d_wall_deg": 30.0, "eta_d_cylinder_deg": 35.0},
        "mission": {"waypoints_ne_m": [list(waypoint_ne)]},
    }))


def _state(t: float, n: float = 0.0, e: float = 0.0, psi: float = 0.0) -> VehicleState:
    return VehicleState(t, n, e, 30.0, psi, 15.0, 0.0)


def test_the_brain_rounds_a_real_end_as_a_point_obstacle_at_the_standoff_and_keeps_it_out_of_view():
    brain = _brain()
    g = brain.config.guidance
    standoff = wall_standoff_m(80.0, g.eta_d_wall_rad)  # 40 m
    radius = standoff * math.cos(g.eta_d_cylinder_rad)  # R_e: orbit R_e / cos(eta_d_cyl) = standoff
    # GIVEN a wall across the path 60 m ahead, running toward its real end 10 deg left of
    # the nose at 60 / cos 10 m (psi - psi_w = +80 deg: its vanishing point is far left of
    # the chord, so it is passed on the right, guided on that end)
    rng = 60.0 / math.cos(D(10.0))
    ob = ObstacleObservation(0, ObstacleKind.WALL, D(-10.0), D(45.0), right_clipped=True, left_real_end=True,
                             left_range_m=rng, wall_relative_heading_rad=D(80.0))
    out = brain.step(_state(0.0), Measurement(0.0, (ob,)))
    assert out.mode is Mode.FOLLOW_WALL and brain.target is not None and brain.target.side == 1
    # THEN the brain says it rounds the end, steers on the circle's tangent with the
    # cylinder's eta_d: eta_hat = eta_end - asin(R_e / rho)
    assert any("real end" in e and f"{standoff:.1f} m" in e for e in out.events)
    assert out.eta_d_rad == pytest.approx(g.eta_d_cylinder_rad)
    assert out.eta_hat_rad == pytest.approx(D(-10.0) - math.asin(radius / rng))
    # AND with the nose inside the circle's extent it turns away (left) at the limit
    assert out.setpoint.roll_rad == pytest.approx(-brain.config.autopilot.roll_limit_rad)
    # WHEN the wall is not seen for twice target_lost_s THEN the target is kept: the end
    # is a known point; its tangent moves with the aircraft's position, not dead reckoning
    t = 2.0 * brain.config.navigation.target_lost_s
    out = brain.step(_state(t, 0.0, -30.0), Measurement(t, ()))
    assert out.mode is Mode.FOLLOW_WALL and out.target_id == 0
    end_n, end_e = rng * math.cos(D(-10.0)), rng * math.sin(D(-10.0))
    rho = math.hypot(end_n, end_e + 30.0)
    assert out.eta_hat_rad == pytest.approx(math.atan2(end_e + 30.0, end_n) - math.asin(radius / rho))


def test_the_tangent_between_the_nose_and_eta_d_gives_no_turn_away_from_the_end():
    brain = _brain((0.0, 1000.0))  # the waypoint abeam on the right, behind the wall
    # GIVEN a wall followed on the right whose real end is 30 deg right at 79 m (met
    # along the wall at the standoff): its circle's tangent is 30 - asin(R_e / 79) = +5.5
    # deg, between the nose and eta_d = 35 deg: the straight line misses the circle
    ob = ObstacleObservation(0, ObstacleKind.WALL, D(30.0), D(45.0), right_clipped=True, left_real_end=True,
                             left_range_m=79.0, wall_relative_heading_rad=0.0)
    brain.target = Target(0, ObstacleKind.WALL, 1, 0.0)
    brain.mode = Mode.FOLLOW_WALL
    out = brain.step(_state(0.0), Measurement(0.0, (ob,)))
    assert 0.0 < out.eta_hat_rad < out.eta_d_rad
    # THEN the command does not turn away (eq (17) alone would roll left at the limit,
    # since eta_hat - eta_d = -29.5 deg is far outside the 5 deg boundary layer)
    assert out.setpoint.roll_rad == 0.0


# ----------------------------------------------------------------------------- closed loop


def _standoff(config: cfg.MissionConfig) -> float:
    return wall_standoff_m(config.sensor.detection_range_m, config.guidance.eta_d_wall_rad)


class _NoEndFlags:
    """The geometric sensor with the real-end flags cleared: what the brain saw on main."""

    def __init__(self, config: cfg.MissionConfig):
        world = World.from_config(config.world, config.vehicle.altitude_m)
        self._inner = GeometricSensor(config.sensor, world)

    def measure(self, time_s: float, state: AircraftState) -> Measurement | None:
        m = self._inner.measure(time_s, state)
        if m is None:
            return None
        return Measurement(m.time_s, tuple(
            dataclasses.replace(ob, left_real_end=False, right_real_end=False) for ob in m.obstacles))


def _assert_rounded_safely(result: sim.SimResult) -> None:
    bound = 0.8 * _standoff(result.config)
    assert not result.collided
    assert result.min_clearance_m >= bound, (result.min_clearance_m, bound)
    assert result.waypoints_reached == len(result.config.mission.waypoints_ne_m)
    assert result.mission_complete
    assert any("real end" in text for _, text in result.log.events)


@pytest.mark.parametrize("mission", ["wall_end_uturn", "wall_end_45", "wall_l_shape"])
def test_wall_ends_are_rounded_at_the_standoff_geometric(mission):
    # GIVEN a U-turn round a wall's end, an end met at 45 deg, an L-shaped wall (concave
    # corner, then a free end), geometric sensor at 30 Hz, sliding law
    # WHEN flown in process THEN closest approach >= 0.8 r_det sin(eta_d), no collision,
    # every waypoint, and the brain said it rounded a real end
    _assert_rounded_safely(sim.run(load_config(MISSIONS / f"{mission}.yaml")))


def test_without_the_real_end_flag_the_u_turn_passes_the_end_close():
    # GIVEN the U-turn with the flags cleared (the brain sees only the virtual obstacle)
    config = load_config(MISSIONS / "wall_end_uturn.yaml")
    result = sim.run(config, _NoEndFlags(config))
    # THEN the wall law spirals toward the fixed end: far inside the bar (4.2 m measured)
    assert result.min_clearance_m < 0.8 * _standoff(config)


def test_an_l_wall_drawn_as_two_walls_keeps_its_side_at_the_corner():
    # GIVEN the L-shaped wall as two separate walls meeting at the corner (300, 0), as a
    # camera's tracker may split it: face 1's end at the corner is a real end, face 2 is
    # another obstacle, wider, whose vanishing point alone would put it on the left
    path = MISSIONS / "wall_l_shape.yaml"
    data = copy.deepcopy(parse_yaml(path, read_text(path)))
    (a, corner, b), = [o["points_ne_m"] for o in data["world"]["obstacles"]]
    data["world"]["obstacles"] = [{"type": "wall", "points_ne_m": [a, corner], "height_m": 120},
                                  {"type": "wall", "points_ne_m": [corner, b], "height_m": 120}]
    result = sim.run(parse_config(data, path))
    # THEN face 2 is followed on the right, as face 1 was, never taken on the left
    events = [text for _, text in result.log.events]
    assert any("obstacle 0 -> obstacle 1" in e and "keeping it on the right" in e for e in events), events
    assert not any("keeping it on the left" in e for e in events), events
    _assert_rounded_safely(result)


@pytest.mark.parametrize("mission", ["wall_end_uturn", "wall_end_45", "wall_l_shape"])
def test_wall_ends_are_rounded_at_the_standoff_through_the_textured_camera(mission):
    # GIVEN the three wall-end missions through the textured camera (camera.scene:
    # textured: the walls drawn whole, to their real ends and beyond r_det, brick with
    # windows over textured fields, haze, clouds) and the OpenCV pipeline, which finds the
    # virtual point and the real ends from the walls' feet and parallax, 30 m up
    config = load_config(MISSIONS / f"{mission}.yaml", {"sensor.kind": "vision", "camera.scene": "textured"})
    result = sim.run(config)
    # THEN the same bar as with the geometric sensor (measured: 37.4, 40.6 and 35.3 m
    # against 32 m), and the L-shaped wall's second face is followed on the first's side
    _assert_rounded_safely(result)
    if mission == "wall_l_shape":
        assert not any("keeping it on the left" in text for _, text in result.log.events)


class _FlagSources:
    """The in-process vision sensor, counting the real-end flags with and without a foot
    line (the foot's range, or the edge's parallax range, companion.vision.pipeline)."""

    def __init__(self, config: cfg.MissionConfig):
        from sitl.camera import VisionSensor

        self._inner = VisionSensor(config, World.from_config(config.world, config.vehicle.altitude_m))
        self.by_foot = self.by_parallax = 0

    def measure(self, time_s: float, state: AircraftState) -> Measurement | None:
        m = self._inner.measure(time_s, state)
        for ob in () if m is None else m.obstacles:
            if ob.left_real_end or ob.right_real_end:
                if ob.foot is not None and ob.foot.line_distance_m is not None and not ob.foot.held:
                    self.by_foot += 1  # a held line (not seen in this frame) flags no end
                else:
                    self.by_parallax += 1
        return m


@pytest.mark.parametrize("altitude_m", [30.0, 50.0])
def test_a_u_turn_round_a_wall_end_through_the_flat_camera_at_30_and_50_m(altitude_m):
    # GIVEN the U-turn through the rendered flat camera and the OpenCV pipeline, 30 or 50 m
    # above flat ground. A level 640x480, 90 deg camera sees the ground beyond h / tan(36.9
    # deg) = 1.33 h ahead (less off the axis): at 50 m the end's foot is out of view once
    # it is within r_det, so the end is ranged by motion parallax (on main it was not
    # ranged at 50 m and was passed at 4.1 m)
    config = load_config(MISSIONS / "wall_end_uturn.yaml", {"sensor.kind": "vision", "vehicle.altitude_m": altitude_m})
    sensor = _FlagSources(config)
    result = sim.run(config, sensor)
    # THEN closest approach >= 0.8 r_det sin(eta_d), no collision, every waypoint
    _assert_rounded_safely(result)
    # AND at 50 m the end was flagged from its parallax range only (no foot line in those frames)
    if altitude_m == 50.0:
        assert sensor.by_parallax > 0 and sensor.by_foot == 0, (sensor.by_foot, sensor.by_parallax)
    else:
        assert sensor.by_foot > 0


# ----------------------------------------------------------------------------- the envelope


def _end_warnings(r_det_m: float) -> list[str]:
    config = load_config(MISSIONS / "wall_end_uturn.yaml", {"sensor.detection_range_m": r_det_m})
    return [w for w in envelope.check(config) if "wall's end" in w]


def test_the_envelope_flags_a_wall_end_the_detection_range_cannot_round():
    # GIVEN the U-turn mission: V = 15 m/s, roll limit 50 deg, so r_t = V^2 / (g tan 50) =
    # 19.25 m (19.3 printed); t_d = 0.3 + 50/90 + 1/30 + 1/50 = 0.909 s, V t_d = 13.6 m; eta_d_wall 30,
    # eta_d_cyl 35 deg: R_e = r_det sin 30 cos 35 = 0.41 r_det
    # WHEN r_det = 40 m: R_e = 16.4 m, and sqrt(R_e^2 + 2 R_e r_t) + V t_d = 43.6 m > 40 m
    # (the head-on wall minimum r_t + V t_d = 32.9 m is met: only the end check fails)
    config = load_config(MISSIONS / "wall_end_uturn.yaml", {"sensor.detection_range_m": 40.0})
    assert config.sensor.detection_range_m > envelope.Envelope.from_config(config).min_detection_range_wall_m()
    (warning,) = _end_warnings(40.0)
    assert "43.6 m" in warning and "16.4 m circle" in warning
    # WHEN r_det = 50 m: R_e = 20.5 m, the bound 48.4 m: inside
    assert _end_warnings(50.0) == []
    # WHEN r_det = 35 m the standoff 17.5 m is also below r_t: that orbit is not flyable
    assert any("tighter than the 19.3 m turn radius" in w for w in _end_warnings(35.0))


def test_a_followed_edge_behind_the_beam_is_continued_by_nothing():
    # GIVEN a rounded end left behind on the right (its tangent at 120 deg) and a wall
    # ahead across the nose THEN that wall is a new threat, not a continuation
    target = Target(0, ObstacleKind.WALL, 1, 0.0)
    ahead = _wall(1, -20.0, 10.0)
    assert continuing_wall((ahead,), target, D(120.0), NAV.wall_corner_gap_rad, (0.0,), 0.0) is None


# ----------------------------------------------------------------------------- side and handover


def test_a_wall_with_one_ranged_real_end_is_passed_round_that_end():
    # GIVEN a wall whose right edge is its real end 12 m left of the path, the wall running
    # away west (psi - psi_w = 80 deg: vanishing bearing -80 deg, left of the chord, so the
    # vanishing-point test alone would keep it on the right and follow it west)
    ob = ObstacleObservation(0, ObstacleKind.WALL, D(-60.0), D(-25.0), right_real_end=True, right_range_m=27.0,
                             wall_relative_heading_rad=D(80.0))
    assert choose_side(dataclasses.replace(ob, right_real_end=False)) == 1
    # THEN it is passed with the end on the left (side -1: guided on that end)
    assert choose_side(ob, 9.0) == -1
    # AND the mirror: the end as the left edge is kept on the right
    mirror = ObstacleObservation(0, ObstacleKind.WALL, D(25.0), D(60.0), left_real_end=True, left_range_m=27.0,
                                 wall_relative_heading_rad=D(-80.0))
    assert choose_side(mirror, 9.0) == 1


def test_a_short_wall_with_both_ends_in_range_is_passed_like_a_cylinder():
    # GIVEN a 30 m wall wholly inside r_det, its ends at -5 deg (50 m) and +20 deg (60 m),
    # circles of 10 m: widened by asin(10/50) = 11.5 deg and asin(10/60) = 9.6 deg
    ob = ObstacleObservation(0, ObstacleKind.WALL, D(-5.0), D(20.0), left_real_end=True, right_real_end=True,
                             left_range_m=50.0, right_range_m=60.0, wall_relative_heading_rad=D(-60.0))
    # THEN the nearer widened edge to the nose is the left one (16.5 deg against 29.6 deg):
    # passed with the wall on the right
    assert choose_side(ob, 10.0) == 1


def test_the_wall_law_resumes_when_the_wall_is_seen_past_the_rounded_ends_circle():
    brain = _brain((0.0, -1000.0))  # the waypoint far left, behind the wall's far face
    g = brain.config.guidance
    radius = wall_standoff_m(80.0, g.eta_d_wall_rad) * math.cos(g.eta_d_cylinder_rad)
    # GIVEN a wall followed on the right whose end, 30 deg right at 79 m, is being rounded
    brain.target = Target(0, ObstacleKind.WALL, 1, 0.0)
    brain.mode = Mode.FOLLOW_WALL
    end = ObstacleObservation(0, ObstacleKind.WALL, D(30.0), D(45.0), right_clipped=True, left_real_end=True,
                              left_range_m=79.0, wall_relative_heading_rad=0.0)
    brain.step(_state(0.0), Measurement(0.0, (end,)))
    tangent = D(30.0) - math.asin(radius / 79.0)
    # WHEN the wall is seen with its guided edge the virtual obstacle inside the tangent
    # (right of it): still rounding
    inside = dataclasses.replace(end, left_bearing_rad=tangent + D(5.0), left_real_end=False, left_range_m=80.0)
    out = brain.step(_state(0.02), Measurement(0.02, (inside,)))
    assert out.eta_d_rad == pytest.approx(g.eta_d_cylinder_rad)
    # WHEN it is seen past the tangent on the passing side (left of it) THEN the wall law
    # resumes on that virtual obstacle, with the wall's eta_d, and says so
    beyond = dataclasses.replace(inside, left_bearing_rad=tangent - D(5.0))
    out = brain.step(_state(0.04), Measurement(0.04, (beyond,)))
    assert any("runs on past its end's circle" in e for e in out.events)
    assert out.eta_d_rad == pytest.approx(g.eta_d_wall_rad)
    assert out.eta_hat_rad == pytest.approx(tangent - D(5.0))
