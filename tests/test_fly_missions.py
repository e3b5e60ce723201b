"""sitl fly end to end: two OS processes, real UDP MAVLink, the TCP frame stream, the
vision pipeline, in lockstep. Outcomes are scored by the SITL from truth.

These are the slowest tests of the suite (a few seconds of wall time per flight): each
mission is flown once per module and its outputs checked from several sides.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml

from companion.config import load_config
from companion.link import framing
from sitl import fly as fly_module
from sitl import report
from sitl.faults import CameraFaults, Faults, FrameStreamFaultProxy
from tests.flights import FIG5_FIRST_S, fly, fly_fig5_first_seconds, paper_flight
from tests.mavlink_support import HANG_S

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"
WALL = Path(__file__).resolve().parent / "missions" / "wall_crossing.yaml"
FLIGHT_TIMEOUT_S = 600.0
"""A hang bound, not a speed check: a lockstep flight's wall time is its CPU time over its share
of the cores (fig 5 ran past 180 s at load 19)."""


def variant(path: Path, tmp_path: Path, **sections) -> Path:
    """A copy of a mission file with some sections' keys replaced."""
    data = yaml.safe_load(path.read_text())
    for section, values in sections.items():
        data.setdefault(section, {}).update(values)
    out = tmp_path / path.name
    out.write_text(yaml.safe_dump(data))
    return out


def rows(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def fig5(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig5")
    return out, fly(FIG5, out, timeout_s=FLIGHT_TIMEOUT_S, plots=True)  # the outputs, plots too, are checked


def test_fig5_mission_flies_over_mavlink_without_collision_reaching_every_waypoint(fig5):
    out, result = fig5
    s = result["summary"]
    assert result["problems"] == []
    # GIVEN the paper's fig-5 mission, flown by the companion process through MAVLink on camera frames
    assert (s["transport"], s["lockstep"], s["sensor"]) == ("mavlink", True, "vision")
    # THEN no collision, every waypoint reached (truth), and the brain sequenced the whole mission
    assert not s["collided"]
    assert s["min_clearance_m"] > 0.0
    assert s["waypoints_reached"] == s["waypoints_total"] == 3
    assert s["mission_complete"]
    # AND it got there by avoiding obstacles, not by luck
    assert s["time_in_mode_s"]["avoid_cylinder"] > 5.0
    # AND the companion handed control back when it was stopped, to a vehicle that confirmed it
    assert s["companion_final_state"] == "handed back"
    assert "the autopilot flies LOITER" in (out / "companion.log").read_text()
    # AND the outputs of sitl sim are all there
    assert json.loads((out / "summary.json").read_text()) == s
    for name in ("trajectory.png", "states.png", "timeseries.csv", "events.log", "sitl.log", "companion.log"):
        assert (out / name).stat().st_size > 0


def test_fig5_flight_leaves_a_tlog_that_mavlogdump_reads(fig5):
    out, _ = fig5
    env = dict(os.environ, MAVLINK20="1")
    dump = subprocess.run(
        [sys.executable, str(Path(sys.executable).parent / "mavlogdump.py"), "--types",
         "HEARTBEAT,SET_ATTITUDE_TARGET", str(out / "flight.tlog")],
        capture_output=True, text=True, timeout=120, env=env, check=True,
    ).stdout.splitlines()
    heartbeats = [line for line in dump if "HEARTBEAT" in line and "autopilot : 3" in line]
    targets = [line for line in dump if "SET_ATTITUDE_TARGET" in line]
    # THEN the vehicle's heartbeats show GUIDED (15) and the companion's roll-only targets (198) are there
    assert any("custom_mode : 15" in line for line in heartbeats)
    assert len(targets) > 1000
    assert all("type_mask : 198" in line for line in targets)


@pytest.fixture(scope="module")
def fig5_in_process():
    """The same mission flown in process with the same vision pipeline (sitl sim --sensor vision);
    test_vision_closed_loop checks the same flight (tests/flights.py)."""
    return paper_flight("paper_fig5_waypoints", "vision")


@pytest.mark.shared_flight("paper_fig5_waypoints.vision")
def test_the_mavlink_flight_reaches_the_in_process_outcome(fig5, fig5_in_process):
    # GIVEN the same mission flown in process with the same vision pipeline (sitl sim --sensor vision)
    _, result = fig5
    s = result["summary"]
    in_process = fig5_in_process
    # THEN the outcome is the same and the closest approach within a couple of metres:
    # what CI proves in process is what flies over MAVLink
    assert (s["collided"], s["waypoints_reached"]) == (in_process.collided, in_process.waypoints_reached)
    assert s["min_clearance_m"] == pytest.approx(in_process.min_clearance_m, abs=2.0)


@pytest.mark.shared_flight("paper_fig5_waypoints.vision")
def test_sitl_sim_and_sitl_fly_summaries_mean_the_same(fig5, fig5_in_process, tmp_path):
    # GIVEN fig 5 flown both ways: over MAVLink (sitl fly) and in process (sitl sim, vision)
    out, result = fig5
    fly_s = result["summary"]
    report.write_outputs(fig5_in_process, tmp_path, plots=False)
    sim_s = json.loads((tmp_path / "summary.json").read_text())
    config = load_config(FIG5)
    # THEN sitl fly's summary has every key of sitl sim's, and the outcome fields agree
    assert set(sim_s) <= set(fly_s)
    for key in ("mission_complete", "collided", "waypoints_reached", "waypoints_total"):
        assert fly_s[key] == sim_s[key], key
    assert fly_s["mission_complete"]
    # AND both runs end sim.after_mission_s after the brain sequenced the last waypoint (its event,
    # stamped to 10 ms), not after truth alone entered the waypoint's radius
    for summary, events in ((fly_s, (out / "events.log").read_text()),
                            (sim_s, (tmp_path / "events.log").read_text())):
        done = [float(line.split()[0]) for line in events.splitlines() if "mission complete: last waypoint" in line]
        assert len(done) == 1
        assert summary["sim_time_s"] == pytest.approx(done[0] + config.sim.after_mission_s, abs=0.03)
    # AND the SITL heard the companion's mission complete once, and said when the run would end
    assert (out / "events.log").read_text().count("sitl: companion: mission complete at t=") == 1
    # AND the two flights end within a second of each other (MAVLink delays the brain a little)
    assert fly_s["sim_time_s"] == pytest.approx(sim_s["sim_time_s"], abs=1.0)
    # AND time_in_mode_s means the same: each control row's mode until the next, the last until
    # the end of the run, so the modes add up to the run from the first control row on
    for summary, series in ((fly_s, out / "timeseries.csv"), (sim_s, tmp_path / "timeseries.csv")):
        first_row_s = float(rows(series)[0]["time_s"])
        assert sum(summary["time_in_mode_s"].values()) == pytest.approx(summary["sim_time_s"] - first_row_s,
                                                                        abs=0.01)
    for mode, seconds in sim_s["time_in_mode_s"].items():
        assert fly_s["time_in_mode_s"][mode] == pytest.approx(seconds, abs=3.0), mode


def test_wall_mission_flies_over_mavlink_following_the_wall(tmp_path):
    # GIVEN a straight wall across the leg to the only waypoint
    result = fly(WALL, tmp_path, timeout_s=FLIGHT_TIMEOUT_S)
    s = result["summary"]
    assert result["problems"] == []
    # THEN the wall is followed (law (22)) and passed without collision, and the waypoint reached
    assert s["time_in_mode_s"]["follow_wall"] > 2.0
    assert not s["collided"]
    assert s["waypoints_reached"] == s["waypoints_total"] == 1
    assert s["mission_complete"]


def test_lockstep_flights_are_identical_run_to_run(fig5_first_seconds_flight, tmp_path):
    # GIVEN the first 20 s of fig 5 (into the first avoidance), flown twice in lockstep (the
    # first flight is the suite's shared one, tests/conftest.py)
    a_out, a = fig5_first_seconds_flight
    b_out = tmp_path / "b"
    b = fly_fig5_first_seconds(b_out)
    assert a["problems"] == b["problems"] == []
    assert a["summary"]["sim_time_s"] == b["summary"]["sim_time_s"] == FIG5_FIRST_S
    # THEN the true trajectory and every companion command are the same, to the last digit
    assert (a_out / "sitl" / "truth.csv").read_bytes() == (b_out / "sitl" / "truth.csv").read_bytes()
    assert (a_out / "companion" / "control.csv").read_bytes() == (b_out / "companion" / "control.csv").read_bytes()


class KillAtFrame(FrameStreamFaultProxy):
    """The frame stream through a proxy that crashes the companion (SIGKILL: no hand-back)
    when the SITL sends its first frame captured at or after ``kill_at_s``, before that
    frame reaches it. A lockstep SITL pauses at every frame until the companion answers,
    so the vehicle stands at that frame's time while the companion dies: the kill moment
    is a vehicle time, whatever the machine's load. Then the proxy closes the stream."""

    def __init__(self, upstream: tuple[str, int], kill_at_s: float):
        super().__init__(upstream, CameraFaults())
        self.kill_at_s = kill_at_s
        self.companion: subprocess.Popen | None = None
        self.started = threading.Event()
        """Set once the companion's process is known (on_started)."""
        self.killed_at_s: float | None = None

    def _keep(self, header: framing.Header) -> tuple[bool, int]:
        t = header.time_us * 1e-6
        if self.killed_at_s is None and t >= self.kill_at_s - 1e-9:
            assert self.started.wait(HANG_S) and self.companion is not None
            self.companion.send_signal(signal.SIGKILL)
            self.companion.wait(HANG_S)
            self.killed_at_s = t
            raise OSError("the companion is gone")  # _down ends: the stream is closed both ways
        return super()._keep(header)


def test_killing_the_companion_mid_avoidance_holds_then_loiters_and_says_so(fig5_first_seconds_flight, tmp_path):
    # GIVEN fig 5 with GUIDED_TIMEOUT 3 s and a 60 m loiter radius, flown in lockstep; once the
    # companion is gone the SITL runs free at 10x
    mission = variant(FIG5, tmp_path, sim={"duration_s": 66.0}, autopilot={"guided_timeout_s": 3.0,
                                                                            "loiter_radius_m": 60.0})
    # AND the companion killed at the first frame after its hardest turn of the first avoidance,
    # found in the same lockstep flight flown to 20 s (tests/conftest.py): mid-avoidance by the
    # flight's own record, in vehicle time
    ref_out, _ = fig5_first_seconds_flight
    avoiding = [r for r in rows(ref_out / "companion" / "control.csv") if r["mode"] == "avoid_cylinder"]
    assert avoiding, "the reference flight never avoided"
    turn = max(avoiding, key=lambda r: abs(float(r["roll_cmd_rad"])))
    kill_at_s = float(turn["time_s"]) + 1e-3
    assert kill_at_s < FIG5_FIRST_S
    proxies: list[KillAtFrame] = []

    def start_killer(faults, ready, speedup, injectors, connect, camera):
        proxy = KillAtFrame(fly_module._host_port(ready["camera"]), kill_at_s)
        proxies.append(proxy)
        injectors["camera"] = proxy.start()
        return connect, f"tcp://127.0.0.1:{proxy.port}"

    def started(sitl_proc, companion, ready):
        proxies[0].companion = companion
        proxies[0].started.set()

    result = fly(mission, tmp_path / "out", speedup=10.0, timeout_s=FLIGHT_TIMEOUT_S, on_started=started,
                 faults=Faults(), injector_factory=start_killer)
    killed_at_s = proxies[0].killed_at_s
    assert killed_at_s is not None and kill_at_s <= killed_at_s < kill_at_s + 0.1
    record = json.loads((tmp_path / "out" / "sitl" / "sitl.json").read_text())
    events = record["events"]
    gone = next(t for t, text in events if "companion gone" in text)
    loiter = next(t for t, text in events if "loitering at the guided point" in text)
    assert gone == pytest.approx(killed_at_s, abs=0.02)
    # THEN up to the kill it is the reference flight, to the last digit (lockstep)
    truth = rows(tmp_path / "out" / "sitl" / "truth.csv")
    before = [r for r in truth if float(r["time_s"]) < killed_at_s]
    ref_truth = rows(ref_out / "sitl" / "truth.csv")
    assert before == ref_truth[:len(before)]
    # AND it holds the last target for GUIDED_TIMEOUT and then says it loiters
    assert loiter - gone == pytest.approx(3.0, abs=0.05)
    held = [float(r["roll_cmd_rad"]) for r in truth if gone + 0.02 < float(r["time_s"]) < loiter - 0.02]
    assert held and max(held) == min(held)
    # AND the roll it holds is the companion's last command, given mid-turn
    assert held[0] == float(before[-1]["roll_cmd_rad"])
    assert abs(held[0]) > math.radians(5.0)
    # AND it never leaves GUIDED (no resume of AUTO), AND it circles the guided point, where the
    # companion switched to GUIDED: the start, (-100, 0) m
    assert {r["mode"] for r in truth if float(r["time_s"]) > gone} == {"GUIDED"}
    late = [math.hypot(float(r["north_m"]) + 100.0, float(r["east_m"])) for r in truth
            if float(r["time_s"]) > 52.0]
    assert min(late) == pytest.approx(60.0, rel=0.1)
    assert max(late) == pytest.approx(60.0, rel=0.1)
    assert not result["summary"]["collided"]


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_px4_profile_flies_offboard_with_the_companion_holding_altitude_and_airspeed(tmp_path, backend):
    # GIVEN the first 25 s of fig 5 against the px4 profile: OFFBOARD attitude + thrust,
    # no autopilot altitude hold, so the companion holds 50 m and 15 m/s through pitch and thrust;
    # and an airframe that is not the one the companion's hold assumes (its altitude_hold
    # section: trim throttle 0.5, 4 m/s^2 at full throttle): trim throttle 0.55, 5 m/s^2, so
    # the hold passes only by feedback, not by knowing the plant
    plant_trim = 0.55
    short = variant(FIG5, tmp_path, sim={"duration_s": 25.0, "airframe_trim_throttle": plant_trim,
                                         "airframe_full_throttle_accel_m_s2": 5.0})
    hold = load_config(short).altitude_hold
    assert (hold.trim_throttle, hold.full_throttle_accel_m_s2) == (0.5, 4.0)
    result = fly(short, tmp_path / "out", profile="px4", backend=backend, timeout_s=FLIGHT_TIMEOUT_S)
    assert result["problems"] == []
    events = json.loads((tmp_path / "out" / "sitl" / "sitl.json").read_text())["events"]
    assert any("Mode OFFBOARD" in text for _, text in events)
    truth = rows(tmp_path / "out" / "sitl" / "truth.csv")
    offboard = [r for r in truth if r["mode"] == "OFFBOARD"]
    # THEN it flies OFFBOARD from the first second on, through the first avoidance, without collision
    assert len(offboard) > 0.9 * len(truth)
    assert "-> AVOID_CYLINDER" in (tmp_path / "out" / "companion.log").read_text()
    assert not result["summary"]["collided"]
    # AND altitude and airspeed stay where the companion holds them (50 m, 15 m/s): in OFFBOARD
    # the autopilot holds neither, so a wrong pitch or thrust from the companion would show here.
    # Level, the plant balances at throttle 0.55 (V/15)^2 and the hold's proportional airspeed
    # loop gives delta_trim + k_V (15 - V): it settles e = 15 - V with
    # 0.5 + 0.15 e = 0.55 (1 - e/15)^2, e = 0.22 m/s slow; the altitude loop has no such
    # offset (h_dot = V sin(theta) exactly)
    e = next(x / 1000.0 for x in range(1000) if hold.trim_throttle + hold.airspeed_gain_s_per_m * x / 1000.0
             >= plant_trim * (1.0 - x / 15000.0) ** 2)
    assert e == pytest.approx(0.224, abs=0.002)
    assert max(abs(float(r["altitude_m"]) - 50.0) for r in offboard) < 1.0
    assert max(abs(float(r["airspeed_m_s"]) - 15.0) for r in offboard) < 0.5
    late = offboard[-200:]  # the last 2 s
    assert sum(float(r["airspeed_m_s"]) for r in late) / len(late) == pytest.approx(15.0 - e, abs=0.1)
    # AND through either backend the companion is visible on the link (the tlog holds what the
    # vehicle received): its heartbeat from MAV_COMP_ID_ONBOARD_COMPUTER, its texts and values
    from pymavlink import mavutil

    tlog = mavutil.mavlink_connection(str(tmp_path / "out" / "flight.tlog"))
    seen: dict[str, list] = {"HEARTBEAT": [], "STATUSTEXT": [], "NAMED_VALUE_FLOAT": []}
    while (msg := tlog.recv_match(type=list(seen))) is not None:
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (1, mavutil.mavlink.MAV_COMP_ID_ONBOARD_COMPUTER):
            seen[msg.get_type()].append(msg)
    assert {(m.type, m.autopilot) for m in seen["HEARTBEAT"]} == {
        (mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavutil.mavlink.MAV_AUTOPILOT_INVALID)}
    assert "avoid: in control: took control in OFFBOARD" in [m.text for m in seen["STATUSTEXT"]]
    assert {"ctl_state", "nav_mode", "eta_d_deg"} <= {m.name for m in seen["NAMED_VALUE_FLOAT"]}
