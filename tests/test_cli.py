"""The `sitl sim` / `sitl paper` commands as a user runs them: outputs, contract, errors."""

import csv
import json
from pathlib import Path

import cv2
import pytest

from sitl import cli
from sitl.sim import LOG_COLUMNS

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
SUMMARY_KEYS = {  # DESIGN.md's contract, plus the scenario metrics
    "scenario", "mission_complete", "collided", "min_clearance_m", "waypoints_reached", "waypoints_total",
    "sim_time_s", "wall_time_s", "time_in_mode_s", "law", "sensor", "scene", "envelope_warnings",
    "steady",
}


def test_sim_writes_every_output_with_the_summary_contract(tmp_path, capsys):
    out = tmp_path / "fig5"
    # WHEN a user flies fig 5 from the command line
    assert cli.main(["sim", str(CONFIGS / "paper_fig5_waypoints.yaml"), "--out", str(out)]) == 0
    # THEN summary.json has exactly the contract's keys and the mission's outcome
    s = json.loads((out / "summary.json").read_text())
    assert set(s) == SUMMARY_KEYS
    assert set(s["time_in_mode_s"]) == {"waypoint", "avoid_cylinder", "follow_wall", "orbit"}
    assert s["mission_complete"] and not s["collided"] and s["waypoints_reached"] == s["waypoints_total"] == 3
    assert s["sim_time_s"] == pytest.approx(sum(s["time_in_mode_s"].values()), abs=0.05)
    # AND the time series has the documented columns, one row per control step
    with (out / "timeseries.csv").open() as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == LOG_COLUMNS
    assert len(rows) - 1 == pytest.approx(s["sim_time_s"] * 100, abs=2)  # control_rate_hz: 100
    for name in ("trajectory.png", "states.png"):
        assert cv2.imread(str(out / name)) is not None
    assert "outputs in" in capsys.readouterr().out


def test_sim_override_of_the_law_is_validated_like_the_file(tmp_path, capsys):
    # GIVEN a vision config WHEN the user asks for the range-and-bearing law
    code = cli.main(["sim", str(CONFIGS / "demo_mission.yaml"), "--law", "lyapunov", "--out", str(tmp_path)])
    # THEN one clear error, exit status 2, and nothing flown
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {CONFIGS / 'demo_mission.yaml'}: guidance.law 'lyapunov' needs the range")
    assert not (tmp_path / "summary.json").exists()


def test_sim_warns_when_the_config_is_outside_the_envelope(tmp_path, capsys):
    config = tmp_path / "late.yaml"
    config.write_text(
        "scenario: late\n"
        "vehicle: {initial: {position_ne_m: [-150, 0]}}\n"
        "sensor: {detection_range_m: 10}\n"
        "world: {obstacles: [{type: cylinder, center_ne_m: [0, 0], radius_m: 20}]}\n"
        "mission: {waypoints_ne_m: [[300, 0]]}\n"
        "sim: {duration_s: 20}\n"
    )
    assert cli.main(["sim", str(config), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "warning: outside the guarantee envelope: world.obstacles[0] (cylinder): detection range 10.0 m" in err
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["envelope_warnings"]


def test_vision_sim_writes_camera_mp4(tmp_path):
    config = tmp_path / "short.yaml"
    config.write_text(
        "scenario: short\n"
        "sensor: {kind: vision}\n"
        "world: {obstacles: [{type: cylinder, center_ne_m: [120, 5], radius_m: 15}]}\n"
        "mission: {waypoints_ne_m: [[400, 0]]}\n"
        "sim: {duration_s: 4}\n"
    )
    assert cli.main(["sim", str(config), "--out", str(tmp_path / "out")]) == 0
    video = cv2.VideoCapture(str(tmp_path / "out" / "camera.mp4"))
    frames = int(video.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = video.read()
    video.release()
    # 4 s at the camera's 30 fps, 640x480
    assert ok and frame.shape == (480, 640, 3)
    assert frames == pytest.approx(120, abs=2)


def test_paper_without_its_configs_is_one_error(tmp_path, capsys):
    assert cli.main(["paper", "--out", str(tmp_path), "--configs", str(tmp_path / "none")]) == 2
    assert "paper_fig4_cylinder.yaml: no such file" in capsys.readouterr().err


def test_sim_scene_overrides_the_camera_scene_and_refuses_an_unknown_one(capsys):
    # GIVEN the paper's fig 6 file, whose camera draws the flat scene
    path = str(CONFIGS / "paper_fig6_straight_wall.yaml")
    args = cli.build_parser().parse_args(["sim", path, "--out", "x", "--sensor", "vision", "--scene", "textured"])
    # WHEN it is loaded with --scene textured
    config = cli._load(args.config, args.law, args.sensor, args.scene)
    # THEN the camera draws the textured scene, the rest of the file unchanged
    assert config.camera.scene == "textured" and config.sensor.kind == "vision"
    assert cli._load(path, None, None).camera.scene == "flat"
    # AND sitl serve and sitl fly (whose SITL draws the frames) take the same option,
    # and an unknown scene is one usage error, exit status 2, on all three
    for command in (["sim", path, "--out", "x"], ["serve", path], ["fly", path, "--out", "x"]):
        assert cli.build_parser().parse_args([*command, "--scene", "textured"]).scene == "textured"
        with pytest.raises(SystemExit) as e:
            cli.build_parser().parse_args([*command, "--scene", "photo"])
        assert e.value.code == 2 and "invalid choice: 'photo'" in capsys.readouterr().err
