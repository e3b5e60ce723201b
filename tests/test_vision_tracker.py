"""Frame-to-frame tracking of detections (companion.vision.tracker)."""

from __future__ import annotations

import math

import pytest

from companion.config import TrackerConfig
from companion.messages import ObstacleKind
from companion.vision import Detection, Tracker

DEG = math.pi / 180.0


def _det(left_deg, right_deg, kind=None, evidence=0.0, rel_deg=None, left_clipped=False, right_clipped=False):
    return Detection(left_deg * DEG, right_deg * DEG, left_clipped, right_clipped, kind, evidence,
                     None if rel_deg is None else rel_deg * DEG)


def test_an_obstacle_drifting_across_the_image_keeps_its_id():
    # GIVEN an obstacle whose edges drift 1 deg per frame (a 30 deg/s turn at 30 fps)
    tr = Tracker()
    ids = {tr.update(k / 30.0, (_det(-10 + k, -4 + k),))[0].track_id for k in range(40)}
    # THEN one id throughout
    assert len(ids) == 1


def test_two_obstacles_keep_their_ids_whatever_the_detection_order():
    tr = Tracker()
    first = tr.update(0.0, (_det(-20, -15), _det(10, 14)))
    second = tr.update(1 / 30, (_det(10.3, 14.2), _det(-19.8, -14.9)))
    by_side = lambda obs: {("left" if o.left_bearing_rad < 0 else "right"): o.track_id for o in obs}
    assert by_side(first) == by_side(second)
    assert first[0].track_id != first[1].track_id
    # AND observations come out ordered left to right
    assert second[0].left_bearing_rad < second[1].left_bearing_rad


def test_a_new_obstacle_gets_a_new_id_and_ids_are_never_reused():
    tr = Tracker(TrackerConfig(max_age_s=0.5))
    a = tr.update(0.0, (_det(-5, 5),))[0].track_id
    b = tr.update(0.1, (_det(-5, 5), _det(30, 35)))
    assert {o.track_id for o in b} == {a, a + 1}
    # WHEN both vanish for longer than max_age and something appears where one was
    c = tr.update(1.0, (_det(-5, 5),))[0].track_id
    # THEN it is a new track
    assert c == a + 2


def test_an_obstacle_leaving_and_reentering_across_a_border_keeps_its_id():
    # GIVEN an obstacle at the left border while the aircraft turns, unseen for 0.6 s,
    # then back across the same border (clipped there)
    tr = Tracker()
    a = tr.update(0.0, (_det(-45, -40, left_clipped=True),))[0].track_id
    tr.update(0.1, ())
    b = tr.update(0.6, (_det(-45, -43, left_clipped=True),))[0].track_id
    assert a == b


def test_a_jump_beyond_the_gate_is_another_obstacle():
    tr = Tracker()
    a = tr.update(0.0, (_det(-30, -25),))[0].track_id
    b = tr.update(1 / 30, (_det(20, 25),))[0].track_id
    assert a != b


def test_kind_needs_sustained_evidence_to_change():
    tr = Tracker(TrackerConfig(evidence_decay=0.95))
    # GIVEN a track established as a wall by clear outline evidence
    for k in range(10):
        ob = tr.update(k / 30, (_det(-10, 20, ObstacleKind.WALL, 2.0, rel_deg=15.0),))[0]
    assert ob.kind is ObstacleKind.WALL and ob.wall_relative_heading_rad == pytest.approx(15.0 * DEG)
    # WHEN one frame says cylinder, weakly
    ob = tr.update(10 / 30, (_det(-10, 20, ObstacleKind.CYLINDER, 0.5),))[0]
    # THEN it stays a wall (with no orientation this frame)
    assert ob.kind is ObstacleKind.WALL and ob.wall_relative_heading_rad is None
    # AND frames without evidence keep it a wall
    ob = tr.update(11 / 30, (_det(-10, 20),))[0]
    assert ob.kind is ObstacleKind.WALL
    # BUT sustained cylinder evidence turns it into a cylinder, which has no orientation
    for k in range(12, 40):
        ob = tr.update(k / 30, (_det(-10, 20, ObstacleKind.CYLINDER, 2.0, rel_deg=5.0),))[0]
    assert ob.kind is ObstacleKind.CYLINDER and ob.wall_relative_heading_rad is None


def test_a_new_track_without_evidence_is_a_cylinder():
    ob = Tracker().update(0.0, (_det(-3, 3),))[0]
    assert ob.kind is ObstacleKind.CYLINDER
    assert ob.left_range_m is None and ob.right_range_m is None


def test_time_going_back_starts_afresh():
    tr = Tracker()
    a = tr.update(5.0, (_det(-3, 3),))[0].track_id
    b = tr.update(1.0, (_det(-3, 3),))[0].track_id
    assert b != a


def test_non_finite_time_and_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="finite"):
        Tracker().update(math.nan, ())
    with pytest.raises(ValueError, match="finite"):
        Tracker().update(0.0, (), heading_rad=math.inf)
    # the settings are validated where they are parsed (companion.config)
    with pytest.raises(ValueError, match="gate_deg"):
        TrackerConfig(gate_deg=0.0)
    with pytest.raises(ValueError, match="max_age_s"):
        TrackerConfig(max_age_s=-1.0)
    with pytest.raises(ValueError, match="evidence_decay"):
        TrackerConfig(evidence_decay=1.5)
