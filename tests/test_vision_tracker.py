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
    def by_side(obs):
        return {("left" if o.left_bearing_rad < 0 else "right"): o.track_id for o in obs}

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


def _turn_then_reverse(t):
    """Heading (deg) of a left turn at 60 deg/s that reverses its roll: the turn rate
    ramps from -60 to +60 deg/s over 1.4 s from t = 0.5 s (a bang-bang roll reversal)."""
    if t <= 0.5:
        return -60.0 * t
    if t <= 1.9:
        u = t - 0.5
        return -30.0 - 60.0 * u + 60.0 * u * u / 1.4  # psi_dot = -60 + 120 u / 1.4
    return -30.0 + 60.0 * (t - 1.9)


def _border_pass(tracker, use_heading):
    """A distant static cylinder (half-width 3 deg, world bearing 0: no parallax) seen
    through a 40 deg half-FOV during that turn, at 30 frames/s. Returns the ids seen and
    the longest gap it was out of view."""
    ids, last_seen, gap = [], None, 0.0
    for k in range(90):
        t = k / 30.0
        psi = _turn_then_reverse(t)
        centre = -psi  # bearing of a static obstacle at world bearing 0
        left, right = centre - 3.0, centre + 3.0
        dets = ()
        if left < 40.0 and right > -40.0:
            dets = (_det(max(left, -40.0), min(right, 40.0), left_clipped=left < -40.0, right_clipped=right > 40.0),)
            if last_seen is not None:
                gap = max(gap, t - last_seen)
            last_seen = t
        obs = tracker.update(t, dets, psi * DEG if use_heading else None)
        ids.extend(o.track_id for o in obs)
    return ids, gap


def test_an_obstacle_leaving_across_the_border_in_a_turn_returns_with_its_id():
    # GIVEN a static obstacle carried out of the right border by a left turn, unseen while
    # the roll reverses, then swept back in across that border and on across the image
    # WHEN the tracker is given the heading at each frame
    ids, gap = _border_pass(Tracker(), use_heading=True)
    # THEN it left the view for a while (longer than the gate alone allows at its rate)
    assert gap > 0.4
    # AND it kept one id: its bearing moved by exactly -(psi_now - psi_then)
    assert len(set(ids)) == 1


# Frames recorded in a flight through a cylinder field (issue 7: six cylinders, V = 15
# m/s, roll limit 70 deg): (time s, heading deg, left deg, right deg), the right edge at
# the border. The cylinder drifts right while the roll reverses, vanishes for 0.3 s
# while the heading swings 13 deg right, and comes back 9 deg further left.
_FLOWN = ((49.70, 59.1, 42.8, 48.7), (49.74, 58.3, 44.0, 47.7), (49.77, 57.8, 44.8, 47.1),
          (49.80, 57.3, 45.6, 46.5), (50.44, 61.0, 49.7, 50.9), (50.74, 74.0, 40.3, 41.1),
          (50.77, 75.9, 38.8, 40.7), (50.80, 77.7, 37.3, 40.4))


@pytest.mark.parametrize("use_heading", [True, False])
def test_a_recorded_return_after_a_heading_swing_keeps_its_id_only_with_the_heading(use_heading):
    tr = Tracker()
    ids = set()
    for t, psi, left, right in _FLOWN:
        ids.update(o.track_id for o in tr.update(t, (_det(left, right, right_clipped=True),),
                                                 psi * DEG if use_heading else None))
    # THEN with the heading the prediction 49.7 - 13 = 36.7 deg is 3.6 deg from the return;
    # without it the edge rate predicts ~52 deg, outside the 11 deg gate after 0.3 s
    assert len(ids) == (1 if use_heading else 2)


def test_the_heading_prediction_wraps_at_180_deg():
    # GIVEN a track seen at heading +179 deg, then the aircraft at -179 deg (2 deg right)
    tr = Tracker()
    a = tr.update(0.0, (_det(10, 14),), heading_rad=179 * DEG)[0].track_id
    # THEN the obstacle, now 2 deg further left, is the same track
    b = tr.update(0.1, (_det(8, 12),), heading_rad=-179 * DEG)[0].track_id
    assert a == b
