"""The in-process vision sensor (sitl.camera.VisionSensor) and camera.mp4 (CameraVideo):
the same call and the same Measurement as the geometric sensor."""

from __future__ import annotations

import math

import cv2
import pytest

from companion import config as cfg
from companion.messages import ObstacleKind
from sitl.camera import CameraVideo, VisionSensor
from sitl.dynamics import AircraftState
from sitl.sensors import GeometricSensor
from sitl.world import World

DEG = math.pi / 180.0


def _config(**sensor) -> cfg.MissionConfig:
    return cfg.MissionConfig.model_validate({
        "scenario": "vision_sensor",
        "sensor": {"kind": "vision", **sensor},
        "world": {"obstacles": [
            {"type": "cylinder", "center_ne_m": [80, -20], "radius_m": 6, "height_m": 100},
            {"type": "cylinder", "center_ne_m": [70, 25], "radius_m": 4, "height_m": 100},
            {"type": "cylinder", "center_ne_m": [40, 0], "radius_m": 3, "height_m": 20},  # flown over
        ]},
        "mission": {"waypoints_ne_m": [[500, 0]]},
    })


def _world(config):
    return World.from_config(config.world, config.vehicle.altitude_m)


@pytest.mark.parametrize("roll_deg", [0.0, 30.0, -40.0])
def test_vision_and_geometric_sensors_report_alike(roll_deg):
    # GIVEN the same world and aircraft state for both sensors
    config = _config()
    world = _world(config)
    state = AircraftState(0.0, 0.0, 3.0 * DEG, roll_deg * DEG)
    vision = VisionSensor(config, world).measure(2.0, state)
    truth = GeometricSensor(config.sensor, world).measure(2.0, state)
    # THEN the same obstacles, kinds and edges (to 0.1 deg); the camera gives no ranges
    assert vision.time_s == truth.time_s == 2.0
    assert len(vision.obstacles) == len(truth.obstacles) == 2
    for v, t in zip(vision.obstacles, sorted(truth.obstacles, key=lambda o: o.left_bearing_rad)):
        assert v.kind is t.kind is ObstacleKind.CYLINDER
        assert v.left_bearing_rad == pytest.approx(t.left_bearing_rad, abs=0.1 * DEG)
        assert v.right_bearing_rad == pytest.approx(t.right_bearing_rad, abs=0.1 * DEG)
        assert (v.left_clipped, v.right_clipped) == (t.left_clipped, t.right_clipped)
        assert v.left_range_m is None and v.right_range_m is None


def test_dropouts_follow_the_configured_probability_and_seed():
    config = _config(dropout_probability=0.5, seed=3)
    state = AircraftState(0.0, 0.0, 0.0, 0.0)
    runs = []
    for _ in range(2):
        sensor = VisionSensor(config, _world(config))
        runs.append([sensor.measure(k / 30.0, state) is None for k in range(60)])
    assert runs[0] == runs[1]
    assert 15 <= sum(runs[0]) <= 45


def test_non_finite_state_is_rejected():
    sensor = VisionSensor(_config(), _world(_config()))
    with pytest.raises(ValueError, match="finite"):
        sensor.measure(0.0, AircraftState(math.nan, 0.0, 0.0, 0.0))


def test_camera_video_holds_one_frame_per_camera_frame(tmp_path):
    # GIVEN a vision sensor measuring 5 frames, each offered twice to the video
    config = _config()
    sensor = VisionSensor(config, _world(config))
    path = tmp_path / "camera.mp4"
    with CameraVideo(path, sensor.camera, fps=30.0) as video:
        for k in range(5):
            sensor.measure(k / 30.0, AircraftState(0.0, 0.0, 0.0, (10.0 * k) * DEG))
            assert video.add_newest(sensor, mode="waypoint", eta_d_rad=35.0 * DEG, target_id=1)
            assert not video.add_newest(sensor, mode="waypoint")
    # THEN the file has the 5 frames at the camera's size
    cap = cv2.VideoCapture(str(path))
    count = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        assert img.shape == (480, 640, 3)
        count += 1
    assert count == 5


def test_camera_video_in_a_missing_directory_is_a_clear_error(tmp_path):
    config = _config()
    sensor = VisionSensor(config, _world(config))
    with pytest.raises(OSError, match="cannot open"):
        CameraVideo(tmp_path / "no" / "such" / "camera.mp4", sensor.camera, fps=30.0)
