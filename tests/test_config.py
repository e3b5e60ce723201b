"""Tests of companion.config: the YAML mission file, validated once at load.

Each bad file must give one ConfigError whose message starts with the file path and
names the field path and the problem; the exact wording is asserted so that a change a
user would see is a deliberate one.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from companion.config import (
    MAX_DISTANCE_M,
    MAX_FILE_BYTES,
    MAX_NESTING,
    MAX_PROBLEMS_SHOWN,
    ConfigError,
    load_config,
)

MINIMAL = "scenario: demo\nmission:\n  waypoints_ne_m: [[0, 0], [200, 0]]\n"
REPO_CONFIGS = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.yaml"))


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "mission.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def load_error(path: Path) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(path)
    return str(info.value)


# --- valid files --------------------------------------------------------------------


def test_minimal_config_loads_with_the_papers_simulation_parameters(tmp_path):
    # GIVEN only a scenario name and waypoints
    config = load_config(write(tmp_path, MINIMAL))
    # THEN it loads, and the defaults are the paper's section 4 values:
    # V = 15 m/s, k = 0.5, beta0 = 0.5, rho_hat_min = 1 m
    assert config.scenario == "demo"
    assert config.mission.waypoints_ne_m == [(0.0, 0.0), (200.0, 0.0)]
    assert config.vehicle.airspeed_m_s == 15.0
    assert (config.guidance.k_per_s, config.guidance.beta0_rad_s, config.guidance.rho_hat_min_m) == (0.5, 0.5, 1.0)
    assert config.world.obstacles == []


def test_degrees_in_the_file_are_radians_through_the_rad_properties(tmp_path):
    # GIVEN angles in degrees, chosen so that the radians are known fractions of pi
    text = MINIMAL + (
        "vehicle: {initial: {heading_deg: 90}}\n"
        "autopilot: {roll_limit_deg: 30, roll_rate_limit_deg_s: 180}\n"
        "guidance: {epsilon_cylinder_deg: 3, epsilon_wall_deg: 6, eta_d_cylinder_deg: 36, eta_d_wall_deg: 45}\n"
        "navigation: {approach_angle_deg: 60, avoid_enter_margin_deg: 18, avoid_exit_margin_deg: 20}\n"
        "sensor: {fov_deg: 120, bearing_noise_deg: 1}\n"
        "world:\n  obstacles:\n"
        "    - {type: sine_wall, start_ne_m: [0, 50], direction_deg: 45, length_m: 300,"
        " amplitude_m: 10, wavelength_m: 100}\n"
    )
    config = load_config(write(tmp_path, text))
    # THEN every *_rad property is the same angle in radians
    assert config.vehicle.initial.heading_rad == pytest.approx(math.pi / 2)
    assert config.autopilot.roll_limit_rad == pytest.approx(math.pi / 6)
    assert config.autopilot.roll_rate_limit_rad_s == pytest.approx(math.pi)
    assert config.guidance.epsilon_cylinder_rad == pytest.approx(math.pi / 60)
    assert config.guidance.epsilon_wall_rad == pytest.approx(math.pi / 30)
    assert config.guidance.eta_d_cylinder_rad == pytest.approx(math.pi / 5)
    assert config.guidance.eta_d_wall_rad == pytest.approx(math.pi / 4)
    assert config.navigation.approach_angle_rad == pytest.approx(math.pi / 3)
    assert config.navigation.avoid_enter_margin_rad == pytest.approx(math.pi / 10)
    assert config.navigation.avoid_exit_margin_rad == pytest.approx(math.pi / 9)
    # half of a 120 deg field of view is 60 deg
    assert config.sensor.fov_half_rad == pytest.approx(math.pi / 3)
    assert config.sensor.bearing_noise_rad == pytest.approx(math.pi / 180)
    assert config.world.obstacles[0].direction_rad == pytest.approx(math.pi / 4)


@pytest.mark.parametrize("path", REPO_CONFIGS, ids=lambda p: p.name)
def test_every_shipped_config_loads(path):
    # GIVEN a mission file shipped in configs/ THEN it passes validation
    config = load_config(path)
    assert config.scenario


# --- bad files: one ConfigError, exact message --------------------------------------


@pytest.mark.parametrize(
    "text, problem",
    [
        (MINIMAL + "guidance: {k_per_sec: 1.0}\n",
         "guidance.k_per_sec: unknown key (check spelling; see configs/ for the schema)"),
        (MINIMAL + "missions: {}\n",
         "missions: unknown key (check spelling; see configs/ for the schema)"),
        (MINIMAL + "world: {obstacles: [{type: cylinder, center_ne_m: [100, 0], radius_m: 20, colour: red}]}\n",
         "world.obstacles[0].cylinder.colour: unknown key (check spelling; see configs/ for the schema)"),
    ],
    ids=["section-field", "top-level", "obstacle-field"],
)
def test_unknown_key_is_named_by_its_dotted_path(tmp_path, text, problem):
    path = write(tmp_path, text)
    assert load_error(path) == f"{path}: {problem}"


def test_a_field_that_moved_says_where_it_went(tmp_path):
    # GIVEN a pre-move file with the companion's setpoint rate in the simulator section
    path = write(tmp_path, MINIMAL + "sim: {control_rate_hz: 100}\n")
    # THEN one line names the new place, not "unknown key"
    assert load_error(path) == (
        f"{path}: sim: control_rate_hz has moved to guidance.control_rate_hz (the companion's "
        "setpoint rate is flight configuration, not the simulator's)"
    )


def test_wrong_type_names_field_and_value(tmp_path):
    path = write(tmp_path, MINIMAL + "vehicle: {airspeed_m_s: fast}\n")
    assert load_error(path) == (
        f"{path}: vehicle.airspeed_m_s: Input should be a valid number, unable to parse string as a number "
        "(got 'fast')"
    )


@pytest.mark.parametrize(
    "text, problem",
    [
        (MINIMAL + "vehicle: {airspeed_m_s: -3}\n", "vehicle.airspeed_m_s: Input should be greater than 0 (got -3)"),
        (MINIMAL + "autopilot: {roll_limit_deg: 95}\n",
         "autopilot.roll_limit_deg: Input should be less than 89 (got 95)"),
        (MINIMAL + "world: {obstacles: [{type: cylinder, center_ne_m: [100, 0], radius_m: 0}]}\n",
         "world.obstacles[0].cylinder.radius_m: Input should be greater than 0 (got 0)"),
    ],
    ids=["below", "above", "in-obstacle"],
)
def test_out_of_range_value_names_path_and_value(tmp_path, text, problem):
    path = write(tmp_path, text)
    assert load_error(path) == f"{path}: {problem}"


@pytest.mark.parametrize(
    "yaml_value, shown",
    [(".nan", "nan"), (".inf", "inf"), ("-.inf", "-inf")],
)
def test_nan_and_inf_are_rejected_even_where_there_is_no_bound(tmp_path, yaml_value, shown):
    # GIVEN a waypoint coordinate (no bounds at all) that is not a finite number
    path = write(tmp_path, f"scenario: demo\nmission: {{waypoints_ne_m: [[0, {yaml_value}]]}}\n")
    assert load_error(path) == f"{path}: mission.waypoints_ne_m[0][1]: Input should be a finite number (got {shown})"


def test_missing_mission_section(tmp_path):
    path = write(tmp_path, "scenario: demo\n")
    assert load_error(path) == f"{path}: mission: Field required"


def test_section_that_is_not_a_mapping(tmp_path):
    path = write(tmp_path, MINIMAL + "vehicle: 15\n")
    assert load_error(path) == f"{path}: vehicle: Input should be a mapping of keys to values (got 15)"


def test_obstacle_with_unknown_type_lists_the_known_ones(tmp_path):
    path = write(tmp_path, MINIMAL + "world: {obstacles: [{type: tree, center_ne_m: [100, 0], radius_m: 20}]}\n")
    assert load_error(path) == (
        f"{path}: world.obstacles[0].type: unknown value 'tree'; expected one of 'cylinder', 'wall', 'sine_wall'"
    )


def test_obstacle_without_type(tmp_path):
    path = write(tmp_path, MINIMAL + "world: {obstacles: [{center_ne_m: [100, 0], radius_m: 20}]}\n")
    assert load_error(path) == f"{path}: world.obstacles[0].type: Field required"


def test_wall_with_a_repeated_point(tmp_path):
    path = write(tmp_path,
                 MINIMAL + "world: {obstacles: [{type: wall, points_ne_m: [[0, 50], [100, 50], [100, 50]]}]}\n")
    assert load_error(path) == f"{path}: world.obstacles[0].wall: points_ne_m[1] and points_ne_m[2] are the same point"


@pytest.mark.parametrize(
    "sensor, guidance, name, value, half",
    [("fov_deg: 60", "{}", "eta_d_cylinder_deg", "35", "30"),
     ("fov_deg: 80", "{eta_d_wall_deg: 40}", "eta_d_wall_deg", "40", "40")],
)
def test_eta_d_must_lie_inside_half_the_field_of_view(tmp_path, sensor, guidance, name, value, half):
    # GIVEN an edge bearing at or beyond the image border (paper: |eta_d| < eta_bar)
    path = write(tmp_path, MINIMAL + f"sensor: {{{sensor}}}\nguidance: {guidance}\n")
    assert load_error(path) == (
        f"{path}: guidance.{name} ({value}) must be less than half the sensor field of view ({half} deg), "
        "or the guided edge leaves the image (paper: |eta_d| < eta_bar)"
    )


def test_exit_margin_below_enter_margin(tmp_path):
    path = write(tmp_path, MINIMAL + "navigation: {avoid_enter_margin_deg: 30, avoid_exit_margin_deg: 20}\n")
    assert load_error(path) == (
        f"{path}: navigation: avoid_exit_margin_deg (20) must be at least avoid_enter_margin_deg (30), "
        "or modes would chatter"
    )


def test_all_problems_of_a_file_come_in_one_error(tmp_path):
    path = write(tmp_path, MINIMAL + "vehicle: {airspeed_m_s: fast, altitude_m: -1}\n")
    assert load_error(path).splitlines() == [
        f"{path}: vehicle.airspeed_m_s: Input should be a valid number, "
        "unable to parse string as a number (got 'fast')",
        f"{path}: vehicle.altitude_m: Input should be greater than 0 (got -1)",
    ]


@pytest.mark.parametrize(
    "text, problem",
    [
        ("scenario: demo\nvehicle:\n  airspeed_m_s: 15\n   altitude_m: 50\n",
         "line 4, column 14: invalid YAML: mapping values are not allowed here"),
        ("scenario: demo\nmission:\n  waypoints_ne_m: [[0, 0], [100, 0]\nsim: {dt_s: 0.01}\n",
         "line 4, column 1: invalid YAML: expected ',' or ']', but got '<scalar>'"),
    ],
    ids=["bad-indent", "unclosed-list"],
)
def test_yaml_syntax_error_gives_line_and_column(tmp_path, text, problem):
    path = write(tmp_path, text)
    assert load_error(path) == f"{path}: {problem}"


@pytest.mark.parametrize("text", ["", "# nothing but a comment\n"])
def test_empty_file(tmp_path, text):
    path = write(tmp_path, text)
    assert load_error(path) == f"{path}: the file is empty"


def test_top_level_list(tmp_path):
    path = write(tmp_path, "- scenario: demo\n- mission: {}\n")
    assert load_error(path) == f"{path}: the top level must be a mapping of sections, not list"


def test_missing_file(tmp_path):
    path = tmp_path / "no_such_mission.yaml"
    assert load_error(path) == f"{path}: no such file"


@pytest.mark.parametrize(
    "field, yaml_value",
    [("vehicle.airspeed_m_s", "true"), ("sensor.bearing_noise_deg", "yes"), ("sensor.dropout_probability", "off")],
)
def test_boolean_is_not_a_number(tmp_path, field, yaml_value):
    # GIVEN a YAML boolean where a number belongs (each would load as a valid 1.0 or 0.0)
    section, key = field.split(".")
    path = write(tmp_path, MINIMAL + f"{section}: {{{key}: {yaml_value}}}\n")
    # THEN the one error names the field and says what is wrong
    with pytest.raises(ConfigError) as err:
        load_config(path)
    word = {"true": "true", "yes": "true", "off": "false"}[yaml_value]
    assert str(err.value) == f"{path}: {field}: expected a number, got the boolean {word} (got {word.title()})"


@pytest.mark.parametrize(("amplitude_m", "wavelength_m"), [(40.0, 400.0), (5.0, 100.0), (100.0, 300.0)])
def test_sine_wall_tightest_radius_of_curvature_is_that_of_its_crests(amplitude_m, wavelength_m):
    # GIVEN the trace y(s) = A sin(2 pi s / lambda), sampled finely over one wavelength
    import numpy as np

    from companion.config import SineWall

    wall = SineWall(type="sine_wall", start_ne_m=(0.0, 0.0), direction_deg=0.0, length_m=wavelength_m,
                    amplitude_m=amplitude_m, wavelength_m=wavelength_m)
    s = np.linspace(0.0, wavelength_m, 200001)
    y = amplitude_m * np.sin(2.0 * np.pi * s / wavelength_m)
    d1, d2 = np.gradient(y, s), np.gradient(np.gradient(y, s), s)
    radius = (1.0 + d1**2) ** 1.5 / np.maximum(np.abs(d2), 1e-300)
    # THEN the smallest radius of curvature of the curve is the property (lambda^2 / (4 pi^2 A))
    assert wall.min_curvature_radius_m == pytest.approx(radius[1:-1].min(), rel=1e-4)
    # AND a straight wall (A = 0) has none
    flat = SineWall(type="sine_wall", start_ne_m=(0.0, 0.0), direction_deg=0.0, length_m=100.0,
                    amplitude_m=0.0, wavelength_m=100.0)
    assert flat.min_curvature_radius_m == math.inf


# --- what no mission file needs: refused by the reader, with the place in the file ------


def test_nesting_deeper_than_the_limit_is_refused_before_it_overflows_the_stack(tmp_path):
    # GIVEN a description nested 1000 deep (PyYAML composes recursively: a RecursionError before)
    path = write(tmp_path, MINIMAL + "description: " + "[" * 1000 + "]" * 1000 + "\n")
    # THEN the 16th "[" (the top-level mapping is the first level) is where it is refused
    assert load_error(path) == f"{path}: line 4, column {13 + MAX_NESTING}: invalid YAML: nested deeper than 16 levels"


def test_aliases_that_nest_deeper_than_the_limit_are_refused(tmp_path):
    # GIVEN anchors each nesting the previous one 3 deeper: 5 x 3 = 15 levels under the file's own 2
    anchors = "x: [&a0 [[[1]]]" + "".join(f", &a{i} [[[*a{i - 1}]]]" for i in range(1, 5)) + "]\n"
    path = write(tmp_path, anchors + MINIMAL + "description: *a4\n")
    # THEN refused at the anchored node whose use goes past 16 levels: a3 (12 levels) inside a4,
    # itself 2 deep, under 3 levels of its own
    column = anchors.index("&a3") + 1
    assert load_error(path) == (
        f"{path}: line 1, column {column}: invalid YAML: nested deeper than 16 levels (through aliases)"
    )


def test_aliases_that_expand_past_the_limit_are_refused(tmp_path):
    # GIVEN the "billion laughs": each anchor is 8 of the previous one, 8^8 = 16.8 million values
    anchors = "x: [&a0 [1, 1, 1, 1, 1, 1, 1, 1]" + "".join(
        f", &a{i} [{', '.join([f'*a{i - 1}'] * 8)}]" for i in range(1, 8)) + "]\n"
    path = write(tmp_path, anchors + MINIMAL)
    # THEN refused at the first anchored node whose expansion passes 200000 values: a5 (8^6 = 262144)
    column = anchors.index("&a5") + 1
    assert load_error(path) == (
        f"{path}: line 1, column {column}: invalid YAML: the document expands to more than 200000 values "
        "(through aliases)"
    )


def test_an_integer_of_thousands_of_digits_is_refused_where_it_stands(tmp_path):
    # GIVEN a 5000-digit seed (Python refuses to convert over 4300 digits: a ValueError before)
    path = write(tmp_path, MINIMAL + "sensor: {seed: " + "7" * 5000 + "}\n")
    assert load_error(path) == f"{path}: line 4, column 16: invalid YAML: an integer of 5000 characters (at most 30)"


def test_a_file_over_the_size_limit_is_refused_unread(tmp_path):
    path = write(tmp_path, MINIMAL + "#" * MAX_FILE_BYTES + "\n")
    assert load_error(path) == f"{path}: the file is larger than 1 MiB; refused unread"


@pytest.mark.parametrize(
    "text, problem",
    [
        ("vehicle: {initial: {position_ne_m: [1.0e+308, 0]}}\n",
         "vehicle.initial.position_ne_m[0]: Input should be less than or equal to 100000 (got 1e+308)"),
        ("world: {obstacles: [{type: sine_wall, start_ne_m: [0, 0], direction_deg: 0, length_m: 1.0e+308,"
         " amplitude_m: 20, wavelength_m: 300}]}\n",
         "world.obstacles[0].sine_wall.length_m: Input should be less than or equal to 100000 (got 1e+308)"),
        ("sensor: {seed: 4294967296}\n",
         "sensor.seed: Input should be less than or equal to 4294967295 (got 4294967296)"),
        ("home: {lat_deg: 90}\n", "home.lat_deg: Input should be less than or equal to 85 (got 90)"),
    ],
    ids=["start-position", "sine-wall-length", "seed", "home-at-the-pole"],
)
def test_physical_fields_have_physical_bounds(tmp_path, text, problem):
    path = write(tmp_path, MINIMAL + text)
    assert load_error(path) == f"{path}: {problem}"


def test_a_bound_is_inclusive_at_the_edge_of_the_frame(tmp_path):
    # GIVEN a waypoint exactly MAX_DISTANCE_M north THEN it loads (the bound itself is allowed)
    config = load_config(write(tmp_path, f"scenario: edge\nmission: {{waypoints_ne_m: [[{MAX_DISTANCE_M}, 0]]}}\n"))
    assert config.mission.waypoints_ne_m == [(MAX_DISTANCE_M, 0.0)]


def test_a_sine_wall_bending_tighter_than_a_metre_is_refused(tmp_path):
    # GIVEN A = 10 m, lambda = 6 m: the tightest bend lambda^2 / (4 pi^2 A) = 0.0912 m
    path = write(tmp_path, MINIMAL + "world: {obstacles: [{type: sine_wall, start_ne_m: [0, 0], direction_deg: 0,"
                 " length_m: 100, amplitude_m: 10, wavelength_m: 6}]}\n")
    assert load_error(path) == (
        f"{path}: world.obstacles[0].sine_wall: the wall bends at a radius of 0.0912 m "
        "(wavelength_m^2 / (4 pi^2 amplitude_m)); it must be at least 1 m"
    )


def test_many_problems_list_the_first_ones_and_count_the_rest(tmp_path):
    # GIVEN 25 waypoints that are all strings
    path = write(tmp_path, "scenario: demo\nmission: {waypoints_ne_m: [" + ", ".join(["x"] * 25) + "]}\n")
    lines = load_error(path).splitlines()
    assert len(lines) == MAX_PROBLEMS_SHOWN + 1
    assert lines[0] == f"{path}: mission.waypoints_ne_m[0]: Input should be a valid tuple (got 'x')"
    assert lines[-1] == f"{path}: ... and 15 more problems"


def test_a_huge_value_is_quoted_short(tmp_path):
    # GIVEN a 100 kB string where a number belongs THEN the message quotes 60 characters of it
    path = write(tmp_path, MINIMAL + "vehicle: {airspeed_m_s: '" + "z" * 100_000 + "'}\n")
    message = load_error(path)
    assert len(message) < len(str(path)) + 200 and "..." in message


def test_the_calibration_loader_reports_yaml_problems_as_the_mission_loader_does(tmp_path):
    # GIVEN the same over-deep YAML as a mission file and as a calibration file
    from companion.vision.camera_model import CameraModelError, load_calibration

    text = "image_width: 640\nimage_height: " + "[" * 40 + "]" * 40 + "\n"
    mission, calibration = tmp_path / "m.yaml", tmp_path / "c.yaml"
    mission.write_text(text)
    calibration.write_text(text)
    with pytest.raises(CameraModelError) as err:
        load_calibration(calibration)
    # THEN one function formats both: the same message but for the file name
    assert str(err.value) == load_error(mission).replace(str(mission), str(calibration))
