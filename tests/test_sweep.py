"""sitl sweep (issue 11): sweep files, encounters, Dask runs (LocalCluster and a scheduler
and worker started with the `dask` command line), resume, error rows, statistics."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from companion import envelope
from companion.config import ConfigError, parse_config
from sitl import cli
from sitl.sweep import encounter, engine
from sitl.sweep.spec import load_spec, parse_spec
from sitl.sweep.stats import binomial_cdf, clopper_pearson_upper, wilson
from tests.mavlink_support import wait_for

ROOT = Path(__file__).resolve().parent.parent
BASE = ROOT / "configs" / "paper_fig4_cylinder.yaml"

SMALL = f"""
name: small
base: {BASE}
encounters: 12
seed: 3
chunk_size: 3
encounter:
  geometry: {{choice: [head_on, offset]}}
  radius_m: {{uniform: [18, 25]}}
  detection_range_ratio: {{choice: [0.3, 3.0]}}
parameters:
  vehicle.airspeed_m_s: {{uniform: [10, 13]}}  # orbits R/cos(eta_d) within the roll limit
  guidance.law: lyapunov
  guidance.eta_d_cylinder_deg: {{choice: [30, 30, 30, 60]}}  # 60 >= half the 90 deg FOV: a config error
  sensor.rate_hz: 30
  guidance.control_rate_hz: 50
"""
"""Lyapunov law (the envelope's camera checks do not apply: fast rows); one draw in four
of eta_d is refused by the mission schema, so some encounters raise."""


def _spec(tmp_path: Path, text: str = SMALL, name: str = "spec.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _stable(rows: list[dict]) -> list[dict]:
    """Rows without what depends on the machine (wall time), NaN as None (NaN != NaN)."""
    return [{k: None if isinstance(v, float) and math.isnan(v) else v for k, v in r.items() if k != "wall_time_s"}
            for r in rows]


def _env(extra: dict | None = None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MAVLINK20="1")
    return env | (extra or {})


def test_encounter_is_a_function_of_seed_and_row_only(tmp_path):
    # GIVEN the same spec with 12 and with 500 encounters
    spec, base = load_spec(_spec(tmp_path))
    big = spec.model_copy(update={"encounters": 500})
    # WHEN encounter 7 is built from each, twice
    # THEN its parameters and mission are the same: a row depends on (seed, row id) alone
    assert encounter.build(spec, base, 7) == encounter.build(big, base, 7) == encounter.build(spec, base, 7)
    assert encounter.build(spec, base, 7) != encounter.build(spec, base, 8)
    other_seed = spec.model_copy(update={"seed": 4})
    assert encounter.build(other_seed, base, 7) != encounter.build(spec, base, 7)


def test_head_on_geometry_and_detection_range_from_the_envelope(tmp_path):
    # GIVEN a head-on encounter whose detection range is 3x the envelope's minimum
    spec, base = load_spec(_spec(tmp_path))
    for row_id in range(40):
        params, _ = encounter.draw(spec, row_id)[:2]
        if params["geometry"] == "head_on" and encounter.draw(spec, row_id)[1]["guidance.eta_d_cylinder_deg"] == 30:
            params, data = encounter.build(spec, base, row_id)
            break
    config = parse_config(data)
    (cyl,) = config.world.obstacles
    env = envelope.Envelope.from_config(config)
    # THEN r_det = ratio x sqrt(R^2 + 2 R r_t) - R + V t_d, the cylinder on the path, its
    # surface r_det + V lead_s ahead, and the waypoint past it on the path
    needed = env.min_detection_range_cylinder_m(cyl.radius_m)
    assert config.sensor.detection_range_m == pytest.approx(params["detection_range_ratio"] * needed)
    assert cyl.center_ne_m[1] == 0.0
    assert cyl.center_ne_m[0] - cyl.radius_m == pytest.approx(
        config.sensor.detection_range_m + config.vehicle.airspeed_m_s * spec.encounter.lead_s)
    (wp,) = config.mission.waypoints_ne_m
    assert wp[1] == 0.0 and wp[0] > cyl.center_ne_m[0] + cyl.radius_m


def test_wall_geometry(tmp_path):
    # GIVEN a wall at 60 deg to the path ending 30 m past it
    text = SMALL.replace("geometry: {choice: [head_on, offset]}",
                         "geometry: wall\n  wall_angle_deg: 60\n  wall_end_m: 30\n  wall_length_m: 200")
    spec, base = load_spec(_spec(tmp_path, text.replace("{choice: [30, 30, 30, 60]}", "30")))
    params, data = encounter.build(spec, base, 0)
    config = parse_config(data)
    (wall,) = config.world.obstacles
    (an, ae), (bn, be) = wall.points_ne_m
    # THEN its line passes r_det + V lead_s from the start, at 60 deg to north, and its
    # ends are 200 m left and 30 m right of the path
    dn, de = bn - an, be - ae
    length = math.hypot(dn, de)
    assert math.degrees(math.atan2(de, dn)) == pytest.approx(60.0)
    assert abs(an * de - ae * dn) / length == pytest.approx(
        config.sensor.detection_range_m + config.vehicle.airspeed_m_s * spec.encounter.lead_s)
    assert length == pytest.approx(230.0)
    assert be == pytest.approx(30.0 * math.sin(math.radians(60.0)))
    needed = envelope.Envelope.from_config(config).min_detection_range_wall_m()
    assert config.sensor.detection_range_m == pytest.approx(params["detection_range_ratio"] * needed)


def test_an_encounter_that_raises_or_times_out_is_a_row(tmp_path):
    spec, base = load_spec(_spec(tmp_path))
    rows = [encounter.fly(spec, base, i) for i in range(spec.encounters)]
    bad = [r for r in rows if r["guidance.eta_d_cylinder_deg"] == 60]
    # GIVEN draws of eta_d = 60 deg with a 90 deg camera
    assert bad, "the seed must draw the refused value at least once in 12"
    # THEN each is an error row saying why, and the others flew
    for r in bad:
        assert r["outcome"] == "error" and "eta_d_cylinder_deg" in r["error"] and "ConfigError" in r["error"]
    assert all(r["outcome"] in ("avoided", "collided") for r in rows if r not in bad)
    # AND an encounter over its wall-time budget is a timeout row, not a lost one
    hurried = spec.model_copy(update={"timeout_s": 1e-6})
    good = next(r["row_id"] for r in rows if r not in bad)
    row = encounter.fly(hurried, base, good)
    assert row["outcome"] == "timeout" and "timed out" in row["error"]


def test_small_sweep_on_a_local_cluster_of_two_workers(tmp_path):
    # GIVEN the small sweep
    spec_path = _spec(tmp_path)
    out = tmp_path / "out"
    # WHEN it runs through the command on a LocalCluster of 2 workers
    assert cli.main(["sweep", str(spec_path), "--out", str(out), "--workers", "2", "--csv", "--no-progress"]) == 0
    table = pq.read_table(out / "results.parquet").to_pylist()
    # THEN every encounter is one row, the same as flying each alone
    spec, base = load_spec(spec_path)
    assert [r["row_id"] for r in table] == list(range(12))
    direct = [engine.rows_to_table([encounter.fly(spec, base, i)], engine.schema(spec)).to_pylist()[0]
              for i in range(12)]
    assert _stable(table) == _stable(direct)
    # AND the envelope's verdict follows the detection range: 3x the minimum is inside
    # and avoided (the guarantee), 0.3x is outside on the range check
    flown = [r for r in table if r["outcome"] != "error"]
    ratios = {r["detection_range_ratio"] for r in flown}
    assert 3.0 in ratios and 0.3 in ratios
    for r in flown:
        if r["detection_range_ratio"] == 3.0:
            assert r["envelope_inside"] and not r["collided"] and r["range_margin_m"] > 0
        else:
            assert not r["envelope_inside"] and "range" in r["envelope_kinds"]
    assert (out / "results.csv").read_text().count("\n") == 13
    report = (out / "report.md").read_text()
    assert "Wilson" in report and "95 % upper bound" in report
    for plot in ("success_vs_detection_ratio.png", "min_clearance_hist.png", "heatmap.png", "envelope_vs_outcome.png"):
        assert (out / plot).stat().st_size > 1000
    # AND a second run into the same directory is refused unless it resumes
    assert cli.main(["sweep", str(spec_path), "--out", str(out), "--no-progress"]) == 2


def test_sweep_on_a_scheduler_and_worker_started_with_the_dask_command(tmp_path):
    dask = Path(sys.executable).parent / "dask"
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        # GIVEN `dask scheduler` and `dask worker` as their own processes on 127.0.0.1
        procs.append(subprocess.Popen(
            [str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(sched_file)], env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        wait_for(lambda: sched_file.exists() and sched_file.stat().st_size > 0, 60, "the scheduler file")
        import json

        address = wait_for(lambda: json.loads(sched_file.read_text()).get("address"), 30, "the scheduler address")
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen(
            [str(dask), "worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
            env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        spec_path = _spec(tmp_path)
        out = tmp_path / "out"
        # WHEN the sweep runs against that scheduler (waiting for its one worker)
        assert cli.main(["sweep", str(spec_path), "--out", str(out), "--scheduler", address, "--workers", "1",
                         "--no-progress"]) == 0
        # THEN the table is the one flying each encounter alone gives
        spec, base = load_spec(spec_path)
        table = pq.read_table(out / "results.parquet").to_pylist()
        direct = engine.rows_to_table([encounter.fly(spec, base, i) for i in range(12)], engine.schema(spec))
        assert _stable(table) == _stable(direct.to_pylist())
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def test_resume_after_an_interruption(tmp_path, monkeypatch, capsys):
    # GIVEN a sweep of 160 quick encounters (one worker, 4 per part) interrupted by Ctrl-C
    # (KeyboardInterrupt, what SIGINT raises) once its first two parts are on disk. Raised
    # at that point, not sent from outside: a part takes milliseconds on an idle machine,
    # and a SIGINT sent when the first parts appeared landed after the last.
    text = (SMALL.replace("encounters: 12", "encounters: 160").replace("chunk_size: 3", "chunk_size: 4")
            .replace("{choice: [30, 30, 30, 60]}", "30"))
    spec_path = _spec(tmp_path, text)
    out = tmp_path / "out"
    write_part = engine._write_part
    written = []

    def write_then_interrupt(*args):
        if len(written) == 2:
            raise KeyboardInterrupt
        write_part(*args)
        written.append(args)

    with monkeypatch.context() as m:
        m.setattr(engine, "_write_part", write_then_interrupt)
        # THEN the command ends with Ctrl-C's exit status
        assert cli.main(["sweep", str(spec_path), "--out", str(out), "--workers", "1", "--no-progress"]) == 130
    spec, base = load_spec(spec_path)
    before = engine.read_parts(out, engine.schema(spec)).column("row_id").to_pylist()
    assert len(before) == 8, "the two parts written before the interruption"
    # AND it says what is on disk and how to finish
    said = capsys.readouterr().err
    assert f"interrupted with 8 of 160 encounters on disk in {out}/parts" in said
    assert f"--out {out} --resume` flies the rest" in said
    # WHEN it is resumed
    figures = engine.run(spec, base, out, workers=2, resume=True, progress=False, log=lambda s: None)
    # THEN only the missing encounters are flown, and the table holds each exactly once
    assert figures["skipped"] == len(before) and figures["flown"] == 160 - len(before)
    table = engine.finish(spec, out, csv=False)
    assert table.column("row_id").to_pylist() == list(range(160))
    # AND the rows written before the interruption are the ones an uninterrupted run gives
    rows = {r["row_id"]: r for r in table.to_pylist()}
    for i in before[:5] + before[-3:]:
        fresh = engine.rows_to_table([encounter.fly(spec, base, i)], engine.schema(spec)).to_pylist()[0]
        assert _stable([rows[i]]) == _stable([fresh])
    # AND resuming with another spec is refused
    other = _spec(tmp_path, text.replace("seed: 3", "seed: 9"), "other.yaml")
    assert cli.main(["sweep", str(other), "--out", str(out), "--resume", "--no-progress"]) == 2


@pytest.mark.parametrize("change, message", [
    (("guidance.law: lyapunov", "link.max_telemetry_age_ms: 200"), "in-process simulator has no link"),
    (("guidance.law: lyapunov", "guidance.lawz: lyapunov"), "no field 'lawz' in guidance"),
    (("guidance.law: lyapunov", "sensor.seed: 5"), "set by the encounter itself"),
    (("guidance.law: lyapunov", "guidance.law: {uniformly: [1, 2]}"), "not a distribution"),
    (("guidance.law: lyapunov", "guidance.k_per_s: {uniform: [1]}"), "guidance.k_per_s: uniform[1]: Field required"),
    (("{choice: [head_on, offset]}", "{choice: [head_on, spiral]}"), "encounter.geometry: 'spiral' is not one of"),
    (("{uniform: [18, 25]}", "{uniform: [25, 18]}"), "low end 25 is above the high end 18"),
    (("encounters: 12", "encounters: -1"), "encounters: Input should be greater than 0"),
])
def test_bad_sweep_files_are_one_clear_message(tmp_path, capsys, change, message):
    # GIVEN a sweep file with one mistake
    path = _spec(tmp_path, SMALL.replace(*change))
    # WHEN it is run THEN exit status 2 and one message naming the file and the field, no traceback
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and str(path) in err and "Traceback" not in err


def test_a_base_mission_that_does_not_load_is_named(tmp_path):
    with pytest.raises(ConfigError, match="nope.yaml: no such base mission file"):
        load_spec(_spec(tmp_path, SMALL.replace(str(BASE), "nope.yaml")))
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        parse_spec([1, 2], Path("x.yaml"))


def test_replay_flies_the_row_again(tmp_path, capsys):
    # GIVEN a sweep's row flown in the sweep
    spec, base = load_spec(_spec(tmp_path))
    out = tmp_path / "sweep"
    engine.prepare(spec, base, out, resume=False)
    row = next(r for r in (encounter.fly(spec, base, i) for i in range(12)) if r["outcome"] != "error")
    # WHEN it is replayed
    assert cli.main(["sweep", "replay", str(out), str(row["row_id"]), "--out", str(tmp_path / "r")]) == 0
    # THEN the full outputs are written and the flight is the same one
    import json

    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["min_clearance_m"] == pytest.approx(row["min_clearance_m"]) and s["collided"] == row["collided"]
    for name in ("config.yaml", "timeseries.csv", "trajectory.png", "states.png", "events.log"):
        assert (tmp_path / "r" / name).exists()
    assert cli.main(["sweep", "replay", str(out), "99", "--out", str(tmp_path / "r2")]) == 2
    assert "ROW_ID must be in [0, 12)" in capsys.readouterr().err
    # AND an error row replays to its error, one message
    bad = next(i for i in range(12) if encounter.fly(spec, base, i)["outcome"] == "error")
    assert cli.main(["sweep", "replay", str(out), str(bad), "--out", str(tmp_path / "r3")]) == 2
    assert "eta_d_cylinder_deg" in capsys.readouterr().err


def test_replay_of_an_unreadable_or_outdated_record_is_one_clear_error(tmp_path, capsys):
    # GIVEN a sweep directory recorded with a parameter at its pre-move place, and one corrupt
    spec, base = load_spec(_spec(tmp_path))
    out = tmp_path / "sweep"
    engine.prepare(spec, base, out, resume=False)
    record = out / engine.SWEEP_FILE
    record.write_text(record.read_text().replace("guidance.control_rate_hz", "sim.control_rate_hz"))
    # WHEN either is replayed THEN exit status 2 and one line naming the file and the field
    assert cli.main(["sweep", "replay", str(out), "0", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert f"{record}: " in err and "sim.control_rate_hz" in err and "Traceback" not in err
    record.write_text("{not json")
    assert cli.main(["sweep", "replay", str(out), "0", "--out", str(tmp_path / "r")]) == 2
    assert "not a readable sweep record" in capsys.readouterr().err


def test_wilson_and_clopper_pearson():
    # Wilson with k = 0: the upper end is z^2 / (n + z^2)
    z2 = 1.959963984540054**2
    assert wilson(0, 50) == (0.0, pytest.approx(z2 / (50 + z2)))
    lo, hi = wilson(50, 100)
    assert lo == pytest.approx(1 - hi) and hi - 0.5 == pytest.approx(0.0962, abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)
    # Clopper-Pearson one-sided 95 %: 0 of n -> 1 - 0.05^(1/n) (~3/n); else P(X <= k) = 0.05 there
    assert clopper_pearson_upper(0, 10_000) == pytest.approx(1 - 0.05 ** 1e-4)
    assert clopper_pearson_upper(0, 10_000) == pytest.approx(3.0 / 10_000, rel=0.01)
    up = clopper_pearson_upper(1, 10)
    assert up == pytest.approx(0.3942, abs=1e-4) and binomial_cdf(1, 10, up) == pytest.approx(0.05, abs=1e-6)
    assert clopper_pearson_upper(5, 5) == 1.0 and clopper_pearson_upper(0, 0) == 1.0


def test_warning_kinds_name_each_check():
    # GIVEN the envelope's own warnings for configs outside it on each check
    import yaml

    data = yaml.safe_load(BASE.read_text())
    data["sensor"]["detection_range_m"] = 5.0  # below the cylinder minimum
    data["world"]["obstacles"][0]["radius_m"] = 3.0  # the orbit too tight at the roll limit
    kinds = {encounter.warning_kind(w) for w in envelope.check(parse_config(data))}
    # AND a detection range 5 m above the minimum: inside, but its margin is less than the
    # 800 ms of delay the link section accepts at 15 m/s
    near = yaml.safe_load(BASE.read_text())
    config = parse_config(near)
    minimum_m = envelope.Envelope.from_config(config).min_detection_range_cylinder_m(20.0)
    near["sensor"]["detection_range_m"] = 5.0 + minimum_m
    near_kinds = [encounter.warning_kind(w) for w in envelope.check(parse_config(near))]
    # THEN each is told apart: range, orbit, the capture transient; and the link budget,
    # which an in-process flight (no link) does not count
    assert kinds == {"range", "orbit", "transient"}
    assert near_kinds == ["link"]
    verdict = encounter.verdict(parse_config(near), envelope.check(parse_config(near)))
    assert verdict["envelope_inside"] and verdict["range_margin_m"] == pytest.approx(5.0)
