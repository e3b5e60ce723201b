"""A followed wall keeps its virtual point across frames (companion.vision.pipeline): the
foot line that cuts it at r_det is not set aside for the lag of the track's filter behind
a rolling aircraft, and a frame without a foot line is cut at the track's last one, moved
by the aircraft's motion (``vision.foot_hold_s``).

Fig 6 through the textured camera (the cause this guards against): converging on the
wall 57-66 m off and rolling +-35 deg, the foot line was missing (the foot below the view)
or set aside (its nearest point in view 1-3 % from the track's, whose 1-sigma was 0.1 m)
in one frame of six; those frames reported the wall uncut, its edge toward the vanishing
point some 40 deg right of the virtual point, the guidance turned away from the wall, and
the wall was lost beyond r_det.

Expected values are geometry: the virtual point of a straight wall D off whose normal is
at bearing eta_n is the point of it at range r_det, bearing eta_n + acos(D / r_det) (on
the nose's side); flown for dt at V, D shrinks by V dt cos(course - normal).
"""

from __future__ import annotations

import math

import pytest

from companion import config as cfg
from companion.messages import Foot, ObstacleKind, ObstacleObservation
from companion.vision import CameraModel, Tracker, VisionPipeline
from sitl.camera import CameraPose, Renderer
from sitl.world import World

DEG = math.pi / 180.0
ALT = 50.0
V = 15.0
FPS = 30.0
R_DET = 80.0
FIG6_WALL = {"type": "wall", "points_ne_m": [[-150.0, -519.6], [1150.0, 1732.1]], "height_m": 120.0}
"""Fig 6's wall (configs/paper_fig6_straight_wall.yaml): through (150, 0) at psi_w = 60 deg."""
PSI_W = math.atan2(1732.1 + 519.6, 1150.0 + 150.0)


def _pipeline(**vision) -> VisionPipeline:
    return VisionPipeline(CameraModel.from_config(cfg.Camera(), cfg.Sensor()), tracker=Tracker(cfg.TrackerConfig()),
                          checks=cfg.Vision(**vision), detection_range_m=R_DET)


def test_a_wall_followed_rolling_is_cut_at_its_virtual_point_in_every_frame():
    # GIVEN fig 6's textured wall on the left, the aircraft 62 m from it and converging
    # (heading psi_w - 20 deg, turning back 10 deg over the run) while it rolls +-35 deg
    # once every 1.2 s, as fig 6 flew it before reaching the standoff; 1.5 s at 30 fps with
    # the heading and the airspeed
    world = World.from_config(cfg.World.model_validate({"obstacles": [FIG6_WALL]}), ALT)
    renderer = Renderer(cfg.Camera(scene="textured"), cfg.Sensor(), world)
    pipeline = _pipeline()
    u = (math.cos(PSI_W), math.sin(PSI_W))
    standoff_m = 62.0
    north, east = 150.0 + 300.0 * u[0] - standoff_m * u[1], 300.0 * u[1] + standoff_m * u[0]
    errors_deg = []
    for k in range(45):
        t = k / FPS
        psi = PSI_W - 20.0 * DEG + 10.0 * DEG * t / 1.5
        roll = 35.0 * DEG * math.sin(2.0 * math.pi * t / 1.2)
        img = renderer.render(CameraPose(north, east, ALT, psi, roll, 0.0))
        # WHEN each frame is measured
        m = pipeline.process(img, t, roll, 0.0, psi, ALT, V)
        d = (north - 150.0) * -u[1] + east * u[0]  # the distance to the wall
        virtual = -(90.0 * DEG + (psi - PSI_W)) + math.acos(d / R_DET)
        assert m is not None and len(m.obstacles) == 1, (t, m)
        ob = m.obstacles[0]
        assert ob.kind is ObstacleKind.WALL and not ob.right_real_end
        errors_deg.append(abs(ob.right_bearing_rad - virtual) / DEG)
        north, east = north + V / FPS * math.cos(psi), east + V / FPS * math.sin(psi)
    # THEN every frame's guided edge is the virtual point within 2 deg (main: 11 of the 45
    # frames gave the wall uncut, its edge 10-16 deg right of the nose, 40-50 deg off)
    assert max(errors_deg) < 2.0, [round(e, 1) for e in errors_deg]


def _wall(track_id: int, foot: Foot | None, range_m: float = 90.0, sigma_m: float = 0.2) -> ObstacleObservation:
    """A wall on the left, clipped at the view's left border, its right edge toward the
    vanishing point 10 deg right of the nose (the wall running on far ahead)."""
    return ObstacleObservation(
        track_id=track_id, kind=ObstacleKind.WALL, left_bearing_rad=-45.0 * DEG, right_bearing_rad=10.0 * DEG,
        left_clipped=True, wall_relative_heading_rad=0.0, range_m=range_m, range_sigma_m=sigma_m, foot=foot)


@pytest.mark.parametrize("heading_deg", [0.0, -30.0])
def test_a_frame_without_a_foot_line_is_cut_at_the_tracks_last_one_moved_by_the_flight(heading_deg):
    # GIVEN a wall 50 m off abeam on the left (its foot line's normal at -90 deg), heading
    # 0, cut at its virtual point in one frame; the aircraft then flies 0.2 s at 15 m/s on
    # this heading (parallel, or converging at 30 deg) and the next frame shows no foot line
    pipeline = _pipeline()
    line = Foot(range_m=50.0 / math.cos(45.0 * DEG), range_sigma_m=0.5, line_normal_bearing_rad=-90.0 * DEG,
                line_distance_m=50.0)
    (first,) = pipeline._within_detection_range((_wall(3, line, range_m=line.range_m),), 10.0, 0.0, V)
    assert first.right_bearing_rad == pytest.approx(-90.0 * DEG + math.acos(50.0 / R_DET))
    psi = heading_deg * DEG
    # WHEN the next frame's wall is given the pipeline's detection-range policy
    (cut,) = pipeline._within_detection_range((_wall(3, None),), 10.2, psi, V)
    # THEN it is cut at the virtual point of the line moved by the flight: the course is the
    # mean heading psi / 2, the normal's azimuth -90 deg, so D = 50 - 3 cos(psi / 2 + 90 deg),
    # its normal at -90 deg - psi from the new nose
    d = 50.0 - V * 0.2 * math.cos(0.5 * psi + 90.0 * DEG)
    eta_n = -90.0 * DEG - psi
    assert cut.foot is not None and cut.foot.line_distance_m == pytest.approx(d)
    assert cut.foot.line_normal_bearing_rad == pytest.approx(eta_n)
    assert cut.right_bearing_rad == pytest.approx(eta_n + math.acos(d / R_DET))
    assert not cut.right_clipped and not cut.right_real_end
    # AND the measurement says the line is held, where the first frame's was seen
    assert cut.foot.held and first.foot is not None and not first.foot.held


def test_a_held_foot_line_lapses_and_is_kept_per_track():
    # GIVEN a wall's foot line 50 m off in a frame at t = 10 s (vision.foot_hold_s 5 s)
    pipeline = _pipeline()
    line = Foot(range_m=70.7, range_sigma_m=0.5, line_normal_bearing_rad=-90.0 * DEG, line_distance_m=50.0)
    pipeline._within_detection_range((_wall(3, line, range_m=line.range_m),), 10.0, 0.0, V)
    # WHEN frames without one follow: another track at 10.1 s, this one at 15.1 s
    (other,) = pipeline._within_detection_range((_wall(4, None, range_m=60.0),), 10.1, 0.0, V)
    (late,) = pipeline._within_detection_range((_wall(3, None, range_m=60.0),), 15.1, 0.0, V)
    # THEN neither is cut by it (another wall's line is not this one's; 5.1 s is past the
    # hold): both keep their edge toward the vanishing point, with no foot line
    assert other.foot is None and other.right_bearing_rad == pytest.approx(10.0 * DEG)
    assert late.foot is None and late.right_bearing_rad == pytest.approx(10.0 * DEG)
    # AND with no hold (foot_hold_s 0) or without the heading, a frame 1/30 s later is not cut either
    for pipe, heading in ((_pipeline(foot_hold_s=0.0), 0.0), (_pipeline(), None)):
        pipe._within_detection_range((_wall(3, line, range_m=line.range_m),), 10.0, 0.0, V)
        (ob,) = pipe._within_detection_range((_wall(3, None, range_m=60.0),), 10.0 + 1.0 / FPS, heading, V)
        assert ob.foot is None


def test_a_foot_line_a_few_percent_off_the_tracks_filter_still_cuts_the_wall():
    # GIVEN a wall whose track (its foot filter) puts it at 66.0 +- 0.1 m and whose foot in
    # this frame, its nearest point in view at the border, reads 68.0 +- 0.1 m (3 % farther,
    # 14 combined sigmas: the border moved as the aircraft rolled), its line 57 m off
    pipeline = _pipeline()
    line = Foot(range_m=68.0, range_sigma_m=0.1, line_normal_bearing_rad=-80.0 * DEG, line_distance_m=57.0)
    # WHEN the detection-range policy reports it
    (ob,) = pipeline._within_detection_range((_wall(1, line, range_m=66.0, sigma_m=0.1),))
    # THEN the line is kept and cuts the wall at its virtual point (vision.
    # foot_track_margin_fraction 10 %: main set it aside and reported the wall uncut)
    assert ob.foot is line
    assert ob.right_bearing_rad == pytest.approx(-80.0 * DEG + math.acos(57.0 / R_DET))


def test_one_frames_foot_line_far_nearer_than_the_track_flags_no_real_end():
    # GIVEN a wall 120 m off (r_det 80 m), converging at 20 deg: its foot line's normal at
    # -70 deg, its edge toward the vanishing point at +16 deg (the wall running on); the
    # frame before showed that line, the track agreeing with it (its nearest point in view
    # 128 m); this frame's foot reads a ground line in front, 67 m off, its normal at -5 deg
    # (fig 6 on another scenery, t = 5.27 s: main flagged the edge at +16 deg a real end on
    # it, 67 / cos(21 deg) = 72 m away, and the brain rounded it)
    pipeline = _pipeline()
    far = Foot(range_m=128.0, range_sigma_m=0.3, line_normal_bearing_rad=-70.0 * DEG, line_distance_m=120.0)
    ground = Foot(range_m=67.0, range_sigma_m=0.1, line_normal_bearing_rad=-5.0 * DEG, line_distance_m=67.0)

    def wall(foot: Foot) -> ObstacleObservation:
        return ObstacleObservation(
            track_id=4, kind=ObstacleKind.WALL, left_bearing_rad=-45.0 * DEG, right_bearing_rad=16.0 * DEG,
            left_clipped=True, wall_relative_heading_rad=-20.0 * DEG, range_m=128.0, range_sigma_m=0.3, foot=foot)

    assert pipeline._within_detection_range((wall(far),), 5.24, 0.0, V) == ()
    # WHEN this frame is given the detection-range policy
    (ob,) = pipeline._within_detection_range((wall(ground),), 5.27, 0.0, V)
    # THEN it is reported (its foot in this frame within r_det: errs near), but the ground
    # line is set aside (48 % nearer than the track) and the track's held line, all beyond
    # r_det, drops no wall: it is reported as one without a line, uncut, and no edge is
    # flagged a real end (no line the track agrees with places one)
    assert ob.foot is None and ob.right_bearing_rad == pytest.approx(16.0 * DEG)
    assert not (ob.left_real_end or ob.right_real_end)
    # AND so it is for a track without a held line
    (fresh,) = _pipeline()._within_detection_range((wall(ground),), 5.27, 0.0, V)
    assert fresh == ob
