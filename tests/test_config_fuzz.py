"""No mission file ends in a traceback: random mutations of the shipped configs.

Each mutated file must give either a valid MissionConfig or one ConfigError whose every
line names the file; never another exception. The mutations are the kinds a fuzz of the
three commands found tracebacks with (issue 9): huge, tiny, negative, NaN-string and
wrong-type leaves, nesting 1000 deep, integers of thousands of digits, YAML aliases that
expand exponentially, deleted and unknown keys. The examples are derandomized (the same
every run) and few, so the module takes seconds.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion import cli as companion_cli
from companion.config import (
    MAX_DISTANCE_M,
    MAX_FILE_BYTES,
    MAX_NESTING,
    MAX_PROBLEMS_SHOWN,
    ConfigError,
    MissionConfig,
    load_config,
)
from sitl import cli as sitl_cli

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = {p.name: yaml.safe_load(p.read_text()) for p in sorted((ROOT / "configs").glob("*.yaml"))}
PROPERTY = settings(max_examples=100, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def places(node, path=()):
    """Every key path in a parsed config, containers included."""
    yield path
    if isinstance(node, dict):
        for key, value in node.items():
            yield from places(value, path + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from places(value, path + (i,))


def deep(n: int) -> str:
    return "[" * n + "]" * n


RAW_TEXT = st.one_of(  # values written as raw YAML text, spliced in after dumping
    st.integers(MAX_NESTING + 1, 3000).map(deep),
    st.integers(MAX_NESTING + 1, 3000).map(lambda n: "{a: " * n + "1" + "}" * n),
    st.integers(31, 6000).map(lambda n: "9" * n),
    st.sampled_from([".nan", ".inf", "-.inf", "0x" + "f" * 40, "1:2:3:4:5:6:7:8:9:10:11", "!!binary aGVsbG8="]),
)
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**25), max_value=10**25),
    st.sampled_from([1e308, -1e308, 1e-308, 0, -1, MAX_DISTANCE_M * 1.0001, "nan", "NaN", "inf", "1e400"]),
    st.booleans(), st.none(), st.text(max_size=20),
    st.lists(st.floats(-1e6, 1e6), max_size=4),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
)


@st.composite
def mutated_text(draw, duration_s: float | None = None) -> str:
    """YAML text of a shipped config with one to three mutations (``duration_s``, if
    given, is set first: the mutations may still change it)."""
    data = copy.deepcopy(SHIPPED[draw(st.sampled_from(sorted(SHIPPED)))])
    if duration_s is not None:
        data.setdefault("sim", {})["duration_s"] = duration_s
    raws: list[str] = []
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from([p for p in places(data) if p]))
        parent = data
        for key in where[:-1]:
            parent = parent[key]
        op = draw(st.sampled_from(["replace", "replace", "raw", "delete", "add"]))
        if op == "replace":
            parent[where[-1]] = draw(VALUES)
        elif op == "raw":
            parent[where[-1]] = f"@@RAW{len(raws)}@@"
            raws.append(draw(RAW_TEXT))
        elif op == "delete":
            del parent[where[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=12))] = draw(VALUES)
        else:
            parent.append(draw(VALUES))
    text = yaml.safe_dump(data, sort_keys=False, width=1 << 20)
    for i, raw in enumerate(raws):
        text = text.replace(f"'@@RAW{i}@@'", raw)
    return text


def assert_loads_or_names_the_file(path: Path) -> MissionConfig | None:
    """THEN a MissionConfig, or a ConfigError every line of which starts with the path;
    any other exception fails the test by propagating."""
    try:
        config = load_config(path)
    except ConfigError as err:
        lines = str(err).splitlines()
        assert lines and all(line.startswith(f"{path}: ") for line in lines), str(err)
        assert len(lines) <= MAX_PROBLEMS_SHOWN + 1
        return None
    assert isinstance(config, MissionConfig)
    return config


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@PROPERTY
@given(text=mutated_text())
def test_a_mutated_shipped_config_loads_or_is_one_error_naming_the_file(scratch, text):
    # GIVEN a shipped config with random mutations WHEN it is loaded
    path = scratch / "mutated.yaml"
    path.write_text(text, encoding="utf-8")
    config = assert_loads_or_names_the_file(path)
    # AND what loads is inside the physical bounds (the flat-earth frame), so it can be flown
    if config is not None:
        positions = [config.vehicle.initial.position_ne_m, *config.mission.waypoints_ne_m]
        assert all(math.isfinite(x) and abs(x) <= MAX_DISTANCE_M for p in positions for x in p)


@settings(max_examples=5, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(text=mutated_text(duration_s=1.0))
def test_sitl_sim_on_a_mutated_config_flies_or_exits_2_with_one_error_naming_the_file(scratch, text):
    # GIVEN a mutated config flown briefly (1 s) WHEN `sitl sim` runs it (in process: main(argv))
    data_path = scratch / "sim.yaml"
    data_path.write_text(text, encoding="utf-8")
    out = scratch / "sim-out"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = sitl_cli.main(["sim", str(data_path), "--out", str(out)])
    # THEN it flew (summary.json), or exit status 2 with the error naming the file
    errors = [line for line in err.getvalue().splitlines() if not line.startswith("warning: ")]
    if code == 0:
        assert json.loads((out / "summary.json").read_text())["sim_time_s"] > 0.0
    else:
        assert code == 2
        assert errors[0].startswith(f"error: {data_path}: ")
        assert all(line.startswith(f"{data_path}: ") for line in errors[1:])


# --- the cases the issue measured, through all three commands ------------------------


def _with(name: str, raw: str | None = None, **changes) -> str:
    """A shipped config as YAML text with ``changes`` ({"a.b": value}); a value "RAW" is
    replaced by the YAML text ``raw``."""
    data = copy.deepcopy(SHIPPED[name])
    for dotted, value in changes.items():
        node = data
        *parents, leaf = dotted.split(".")
        for key in parents:
            node = node.setdefault(key, {}) if isinstance(node, dict) else node[int(key)]
        node[int(leaf) if isinstance(node, list) else leaf] = value
    return yaml.safe_dump(data, sort_keys=False, width=1 << 20).replace("RAW", raw or "RAW")


def _case_files(tmp_path: Path) -> dict[str, Path]:
    fig4 = "paper_fig4_cylinder.yaml"
    cases = {
        "start 1e308": _with("paper_fig5_waypoints.yaml", **{"vehicle.initial.position_ne_m": [1e308, 0.0]}),
        "world 1000 deep": _with(fig4, deep(1000), world="RAW"),
        "description 1000 deep": _with(fig4, deep(1000), description="RAW"),
        "5000-digit seed": _with(fig4, "7" * 5000, **{"sensor.seed": "RAW"}),
        "1e308 m sine wall": _with("paper_fig7_sine_wall.yaml", **{"world.obstacles.0.length_m": 1e308}),
        "cylinder at -1e300": _with(fig4, **{"world.obstacles.0.center_ne_m": [-1e300, -1e300]}),
        "aliases expanding 8^12": "a: [&a0 [1, 1, 1, 1, 1, 1, 1, 1], " + ", ".join(
            f"&a{i} [{', '.join([f'*a{i - 1}'] * 8)}]" for i in range(1, 12)) + "]\n" + _with(fig4),
        "over 1 MiB": _with(fig4) + "#" * MAX_FILE_BYTES + "\n",
    }
    paths = {}
    for i, (name, text) in enumerate(cases.items()):
        paths[name] = tmp_path / f"case{i}.yaml"
        paths[name].write_text(text)
    return paths


COMMANDS = {
    "sitl sim": (sitl_cli.main, ["sim", "{path}", "--out", "{out}"]),
    "sitl serve": (sitl_cli.main, ["serve", "{path}", "--mavlink", "udpin:127.0.0.1:0", "--no-camera", "--no-mjpeg"]),
    "companion run": (companion_cli.main, ["run", "{path}", "--wait-vehicle", "0.1"]),
}


@pytest.mark.parametrize("command", COMMANDS)
def test_each_measured_case_is_one_clear_line_and_exit_2_from_every_command(tmp_path, capsys, command):
    main, argv = COMMANDS[command]
    for name, path in _case_files(tmp_path).items():
        # GIVEN one of the files that ended in a traceback WHEN the command reads it
        code = main([a.format(path=path, out=tmp_path / "out") for a in argv])
        err = capsys.readouterr().err
        # THEN exit status 2 and one line on stderr naming the file (two for the two coordinates)
        assert code == 2, (name, err)
        lines = err.splitlines()
        assert lines[0].startswith(f"error: {path}: "), (name, err)
        assert len(lines) <= 2 and all(line.startswith(f"{path}: ") for line in lines[1:]), (name, err)
        assert "Traceback" not in err


def test_the_real_command_line_gives_the_same_one_line_for_nesting_1000_deep(tmp_path):
    # GIVEN the RecursionError case WHEN `python -m sitl.cli sim` reads it (a real process)
    path = _case_files(tmp_path)["description 1000 deep"]
    proc = subprocess.run([sys.executable, "-m", "sitl.cli", "sim", str(path), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    # THEN one line naming the file, the place and the limit, and exit status 2: the file's
    # top-level mapping is the first level, so the MAX_NESTING-th "[" is one too many
    assert proc.returncode == 2
    assert proc.stderr == f"error: {path}: line 2, column {len('description: ') + MAX_NESTING}: " \
                          f"invalid YAML: nested deeper than {MAX_NESTING} levels\n"
