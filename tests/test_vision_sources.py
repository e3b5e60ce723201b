"""Camera sources: cv2.VideoCapture (on a video written from the renderer) and the
in-process renderer adapter, behind one read()/close() interface."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from companion import config as cfg
from companion.vision import CameraModel, CameraSourceError, VideoCaptureSource, VisionPipeline
from companion.vision.sources import parse_capture_spec
from sitl.camera import CameraPose, Renderer, RendererSource
from sitl.world import World

DEG = math.pi / 180.0
CYL = (60.0, 8.0, 5.0)  # north, east, radius


def _renderer() -> Renderer:
    n, e, r = CYL
    world = World.from_config(cfg.World.model_validate(
        {"obstacles": [{"type": "cylinder", "center_ne_m": [n, e], "radius_m": r}]}), 50.0)
    return Renderer(cfg.Camera(), cfg.Sensor(), world)


def _poses(n: int):
    return [(k / 30.0, CameraPose(0.0, 0.0, 50.0, 0.0, (-20.0 + 4.0 * k) * DEG, 0.0)) for k in range(n)]


def test_video_file_written_from_the_renderer_reads_back_through_videocapture(tmp_path):
    # GIVEN 10 rendered frames (roll sweeping -20 to +16 deg) in an mp4v file at 30 fps
    path = tmp_path / "cam.mp4"
    rend, poses = _renderer(), _poses(10)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (640, 480))
    for _, pose in poses:
        writer.write(rend.render(pose))
    writer.release()
    # WHEN read back as a camera and measured with each frame's roll
    pipeline = VisionPipeline(CameraModel.from_config(cfg.Camera(), cfg.Sensor()))
    n, e, r = CYL
    half = math.asin(r / math.hypot(n, e))
    eta = math.atan2(e, n)
    with VideoCaptureSource(str(path)) as source:
        frames = []
        while (frame := source.read()) is not None:
            frames.append(frame)
    # THEN every frame arrives in order with its stream time k / 30 s
    assert [f.seq for f in frames] == list(range(10))
    assert [f.time_s for f in frames] == pytest.approx([k / 30.0 for k in range(10)], abs=1e-6)
    # AND the compressed frames still give the tangent bearings (to 0.2 deg)
    for frame, (_, pose) in zip(frames, poses, strict=True):
        (ob,) = pipeline.process(frame.image, frame.time_s, pose.roll_rad, pose.pitch_rad).obstacles
        assert ob.left_bearing_rad == pytest.approx(eta - half, abs=0.2 * DEG)
        assert ob.right_bearing_rad == pytest.approx(eta + half, abs=0.2 * DEG)


def test_capture_times_can_come_from_the_vehicle_clock(tmp_path):
    path = tmp_path / "cam.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    for _ in range(3):
        writer.write(np.full((480, 640, 3), 128, np.uint8))
    writer.release()
    clock = iter([100.0, 100.05, 100.1])
    with VideoCaptureSource(str(path), clock=lambda: next(clock)) as source:
        times = [source.read().time_s for _ in range(3)]
        assert source.read() is None
    assert times == [100.0, 100.05, 100.1]


def test_renderer_source_yields_the_rendered_frames_then_ends():
    rend, poses = _renderer(), _poses(3)
    source = RendererSource(rend, poses)
    for k, (t, pose) in enumerate(poses):
        frame = source.read()
        assert frame.seq == k and frame.time_s == t
        assert np.array_equal(frame.image, rend.render(pose))
    assert source.read() is None
    source.close()
    assert source.read() is None


def test_unopenable_source_is_a_clear_error(tmp_path):
    missing = tmp_path / "nope.mp4"
    with pytest.raises(CameraSourceError, match="nope.mp4"):
        VideoCaptureSource(str(missing))


@pytest.mark.parametrize("spec,expected", [(0, 0), ("2", 2), (" 1 ", 1), ("rtsp://127.0.0.1:8554/cam", "rtsp://127.0.0.1:8554/cam"),
                                           ("flight.mp4", "flight.mp4")])
def test_capture_specs(spec, expected):
    assert parse_capture_spec(spec) == expected


@pytest.mark.parametrize("spec,match", [("", "empty"), (-1, ">= 0"), (True, "device index")])
def test_bad_capture_specs(spec, match):
    with pytest.raises(CameraSourceError, match=match):
        parse_capture_spec(spec)
