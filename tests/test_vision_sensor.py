"""The in-process vision sensor (sitl.camera.VisionSensor) and camera.mp4 (CameraVideo):
the same call and the same Measurement as the geometric sensor."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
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
    for v, t in zip(vision.obstacles, sorted(truth.obstacles, key=lambda o: o.left_bearing_rad), strict=True):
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


# ------------------------------------------------------------------ attitude as flown and as the companion has it


@dataclass(frozen=True)
class _PitchedState:
    """An aircraft state that carries pitch and altitude (as the MAVLink vehicle's does)."""

    north_m: float
    east_m: float
    heading_rad: float
    roll_rad: float
    pitch_rad: float
    altitude_m: float


def test_vision_sensor_renders_the_states_pitch_and_measures_through_it():
    # GIVEN the aircraft nose-up 8 deg at 60 m (the state carries pitch and altitude)
    config = _config()
    world = _world(config)
    pitched = VisionSensor(config, world)
    m = pitched.measure(1.0, _PitchedState(0.0, 0.0, 3.0 * DEG, 10.0 * DEG, 8.0 * DEG, 60.0))
    level = VisionSensor(config, world)
    m_level = level.measure(1.0, AircraftState(0.0, 0.0, 3.0 * DEG, 10.0 * DEG))
    # THEN the frame shows the horizon lower (nose up) than the level one does
    cam = pitched.camera
    _, v_pitched = cam.bearing_to_pixel([0.0], [0.0], 10.0 * DEG, 8.0 * DEG)
    _, v_level = cam.bearing_to_pixel([0.0], [0.0], 10.0 * DEG, 0.0)
    assert v_pitched[0] > v_level[0] + 40.0
    grey = lambda img, v: float(img[int(v), cam.width_px // 2 + 30].mean())  # noqa: E731
    assert grey(pitched.last_frame, v_level[0] + 20) > grey(level.last_frame, v_level[0] + 20) + 20  # sky there
    # AND the de-rotated bearings agree with the level flight's (the pipeline got the pitch)
    assert len(m.obstacles) == len(m_level.obstacles) == 2
    for a, b in zip(m.obstacles, m_level.obstacles, strict=True):
        assert a.left_bearing_rad == pytest.approx(b.left_bearing_rad, abs=0.3 * DEG)
        assert a.right_bearing_rad == pytest.approx(b.right_bearing_rad, abs=0.3 * DEG)


def test_attitude_delay_gives_the_pipeline_the_attitude_from_before_capture():
    # GIVEN a 50 ms attitude delay and a roll ramp of 60 deg/s sampled at 30 fps
    config = _config().model_copy(update={"camera": cfg.Camera(attitude_delay_ms=50.0)})
    sensor = VisionSensor(config, _world(config))
    rate = 60.0 * DEG
    for k in range(6):
        sensor.measure(k / 30.0, AircraftState(0.0, 0.0, 0.0, rate * k / 30.0))
    # THEN the attitude paired with the newest frame is the roll 50 ms earlier
    roll, pitch = sensor.companion_attitude(5 / 30.0)
    assert roll == pytest.approx(rate * (5 / 30.0 - 0.050), abs=1e-9)
    assert pitch == 0.0
    # AND before the history reaches back that far, the oldest attitude
    fresh = VisionSensor(config, _world(config))
    fresh.measure(0.0, AircraftState(0.0, 0.0, 0.0, 0.2))
    assert fresh.companion_attitude(0.0) == (0.2, 0.0)


def test_attitude_noise_has_the_configured_sigma_and_is_seeded():
    # GIVEN 1 deg attitude noise, a steady attitude
    config = _config().model_copy(update={"camera": cfg.Camera(attitude_noise_deg=1.0)})
    sensor = VisionSensor(config, _world(config))
    sensor._remember(0.0, 0.1, 0.02)
    draws = np.array([sensor.companion_attitude(0.0) for _ in range(4000)])
    # THEN roll and pitch errors are zero-mean with a 1 deg sigma
    errors = draws - np.array([0.1, 0.02])
    assert errors.std(axis=0) == pytest.approx([DEG, DEG], rel=0.05)
    assert np.abs(errors.mean(axis=0)).max() < 0.1 * DEG
    # AND the same seed draws the same errors
    again = VisionSensor(config, _world(config))
    again._remember(0.0, 0.1, 0.02)
    assert again.companion_attitude(0.0) == tuple(draws[0])


def test_renderers_of_one_seed_share_their_noise_bank():
    # GIVEN two renderers of one noisy camera and sensor seed (as sitl.vision_eval builds
    # one per frame), and one of another seed
    from sitl.camera import CameraPose, Renderer

    world = World.from_config(_config().world, 50.0)
    camera = cfg.Camera(noise_sigma=3.0)
    a, b = (Renderer(camera, cfg.Sensor(seed=4), world) for _ in range(2))
    other = Renderer(camera, cfg.Sensor(seed=5), world)
    pose = CameraPose(0.0, 0.0, 50.0, 0.0, 0.1, 0.0)
    # WHEN each renders the same pose with the same per-frame random stream
    frames = [r.render(pose, np.random.default_rng(9)) for r in (a, b, other)]
    # THEN the two of one seed draw the same frame from one bank, drawn once and read-only
    assert np.array_equal(frames[0], frames[1])
    bank_a, bank_b = a._effects._noise, b._effects._noise
    assert bank_a is not None and bank_b is not None and bank_a[0] is bank_b[0]
    assert not bank_a[0].flags.writeable and not bank_a[1].flags.writeable
    # AND another seed's bank is another noise field: the frames differ by about the noise
    diff = frames[0].astype(np.float64) - frames[2]
    assert 0.5 * 3.0 * math.sqrt(2.0) < diff.std() < 1.5 * 3.0 * math.sqrt(2.0)
