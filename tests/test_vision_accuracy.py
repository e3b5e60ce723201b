"""Accuracy of the vision sensor on randomised rendered frames (fewer frames and looser
bounds than scripts/vision_accuracy, which prints the figures over 1000+ frames).

Truth is the geometric sensor without noise (sitl.vision_eval); the bounds are the
issue's targets, loosened for the smaller sample.
"""

from __future__ import annotations

import pytest

from companion import config as cfg
from sitl.vision_eval import evaluate


@pytest.fixture(scope="module")
def summary():
    config = cfg.MissionConfig(scenario="vision_accuracy_test", mission={"waypoints_ne_m": [[0.0, 0.0]]})
    return evaluate(config, frames=250, empty_frames=100, seed=7).summary()


def test_cylinder_edge_bearings_are_sub_pixel(summary):
    # 0.18 deg per pixel at the image centre: sub-pixel localisation is needed
    assert summary["cylinder_edges"] >= 300
    assert summary["cylinder_edge_median_deg"] <= 0.15
    assert summary["cylinder_edge_p95_deg"] <= 0.5


def test_wall_orientation_from_the_vanishing_point(summary):
    assert summary["walls_with_heading"] >= 30
    assert summary["wall_heading_p95_deg"] <= 3.0


def test_recall_of_visible_obstacles(summary):
    assert summary["recall_total"] >= 300
    assert summary["recall"] >= 0.98


def test_obstacle_free_frames_stay_empty(summary):
    assert summary["empty_frames"] == 100
    assert summary["empty_false_frame_rate"] <= 0.02
    assert summary["false_obstacle_frame_rate"] <= 0.02


def test_decided_kinds_are_right(summary):
    assert summary["kind_wrong_when_decided"] <= 0.05


@pytest.mark.parametrize("roll_error_deg,pitch_error_deg", [(1.0, 0.0), (0.0, 1.0)])
def test_no_phantom_obstacle_at_1_deg_of_attitude_error(roll_error_deg, pitch_error_deg):
    # GIVEN randomised frames rendered at the true attitude, measured 1 deg off (random
    # sign): on main, 1 deg of pitch gave a phantom in every obstacle-free frame
    config = cfg.MissionConfig(scenario="vision_attitude_test", mission={"waypoints_ne_m": [[0.0, 0.0]]})
    s = evaluate(config, frames=60, empty_frames=40, seed=11, roll_error_deg=roll_error_deg,
                 pitch_error_deg=pitch_error_deg).summary()
    # THEN no phantom; no frame refused for its attitude (one frame, a flat-shaded wall
    # filling the view, has no edges: UNHEALTHY at any attitude); edges as accurate as at
    # the true attitude
    assert s["phantoms_per_frame"] == 0.0
    assert s["statuses"].get("OK", 0) >= 98 and set(s["statuses"]) <= {"OK", "UNHEALTHY"}
    assert s["recall"] >= 0.98
    assert s["cylinder_edge_p95_deg"] <= 0.1
