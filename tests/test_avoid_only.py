"""The companion flying the autopilot's mission, avoiding only (issue 10 part 2), end to end.

``sitl fly --mission-source autopilot --control avoid_only``: two OS processes in
lockstep on 127.0.0.1; the companion's config has no waypoints (it downloads the
vehicle's mission over MAVLink); the vehicle flies AUTO and the companion takes GUIDED
for each detour and hands back to AUTO. Each flight is flown once per module and read
from several sides: the SITL's truth, the companion's events and the vehicle's tlog.
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import pytest
import yaml
from pymavlink import mavutil

from companion.config import load_config
from sitl import sim
from sitl.world import World
from tests.flights import fly

MAV = mavutil.mavlink
ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"
DEMO = ROOT / "configs" / "demo_mission.yaml"
AVOID_ONLY = {"mission.source": "autopilot", "link.control": "avoid_only"}
FLIGHT_TIMEOUT_S = 600.0  # a hang bound, as in test_fly_missions: the fig 5 flight takes 50 s on 2 idle cores
HOOK_WAIT_S = 120.0
"""Wall-clock bound of a wait for the companion's log (a hung process, not a timing)."""


def fly_avoid_only(config: Path, out: Path, **kwargs) -> dict:
    return fly(config, out, timeout_s=FLIGHT_TIMEOUT_S, companion_overrides=AVOID_ONLY, **kwargs)


@pytest.fixture(scope="module")
def fig5(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig5_avoid_only")
    result = fly_avoid_only(FIG5, out)
    return out, result, read_tlog(out / "flight.tlog")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo_avoid_only")
    result = fly_avoid_only(DEMO, out)
    return out, result, read_tlog(out / "flight.tlog")


def closest_per_obstacle(config, positions) -> list[float]:
    """Each obstacle's closest approach (m) over ``positions`` [(north, east)]."""
    world = World.from_config(config.world, config.vehicle.altitude_m)
    singles = [World((c,), ()) for c in world.cylinders] + [World((), (w,)) for w in world.walls]
    return [min(one.clearance_m(n, e) for n, e in positions) for one in singles]


def truth_rows(out: Path) -> list[tuple[float, float, float, str]]:
    """(time, north, east, the vehicle's mode) of every simulation step."""
    with (out / "sitl" / "truth.csv").open(newline="") as f:
        return [(float(r["time_s"]), float(r["north_m"]), float(r["east_m"]), r["mode"]) for r in csv.DictReader(f)]


def truth_positions(out: Path) -> list[tuple[float, float]]:
    return [(n, e) for _, n, e, _ in truth_rows(out)]


def intervals(rows, mode: str) -> list[tuple[int, int]]:
    """(first, last) row index of each stretch flown in ``mode``."""
    spans, start = [], None
    for k, row in enumerate(rows):
        if row[3] == mode and start is None:
            start = k
        elif row[3] != mode and start is not None:
            spans.append((start, k - 1))
            start = None
    return spans + ([(start, len(rows) - 1)] if start is not None else [])


def read_tlog(path: Path) -> dict:
    """From the vehicle's tlog: its mode after each change with the vehicle time
    (HEARTBEAT, timed by the position stream), its LOCAL_POSITION_NEDs, the
    MISSION_CURRENT seqs as they change, the MISSION_SET_CURRENTs it received, the
    companion's STATUSTEXTs and the vehicle time of each SET_ATTITUDE_TARGET."""
    conn = mavutil.mavlink_connection(str(path))
    names = mavutil.mode_mapping_bynumber(MAV.MAV_TYPE_FIXED_WING)
    log: dict = {"modes": [], "positions": [], "mission_current": [], "set_current": [], "texts": [], "targets": []}
    t_s = 0.0
    parts: dict[int, str] = {}
    while (msg := conn.recv_match()) is not None:
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            t_s = msg.time_boot_ms / 1000.0
            log["positions"].append((t_s, msg.x, msg.y))
        elif kind == "HEARTBEAT" and msg.autopilot == MAV.MAV_AUTOPILOT_ARDUPILOTMEGA:
            mode = names[msg.custom_mode]
            if not log["modes"] or log["modes"][-1][1] != mode:
                log["modes"].append((t_s, mode))
        elif kind == "MISSION_CURRENT" and (not log["mission_current"] or log["mission_current"][-1] != msg.seq):
            log["mission_current"].append(msg.seq)
        elif kind == "MISSION_SET_CURRENT":
            log["set_current"].append(msg.seq)
        elif kind == "STATUSTEXT" and msg.get_srcComponent() == MAV.MAV_COMP_ID_ONBOARD_COMPUTER:
            if msg.id == 0:
                log["texts"].append(msg.text)
                continue
            parts[msg.id] = parts.get(msg.id, "") + msg.text  # MAVLink 2 chunks, joined as a ground station does
            if len(msg.text) < 50:
                log["texts"].append(parts.pop(msg.id))
        elif kind == "SET_ATTITUDE_TARGET":
            log["targets"].append(t_s)
    return log


def check_avoid_only_flight(out: Path, result: dict, log: dict, config_path: Path) -> None:
    """What every avoid-only flight of a shipped mission must show (``log``: its tlog read)."""
    s = result["summary"]
    config = load_config(config_path)
    n_obstacles = len(config.world.obstacles)
    assert result["problems"] == []
    # GIVEN the companion's own config: no waypoints, the autopilot's mission, avoiding only
    own = yaml.safe_load((out / "companion.yaml").read_text())
    assert own["mission"]["source"] == "autopilot" and "waypoints_ne_m" not in own["mission"]
    assert own["link"]["control"] == "avoid_only"
    events = (out / "companion" / "events.log").read_text()
    listed = ", ".join(f"#{k + 1} [{n:.0f}, {e:.0f}]" for k, (n, e) in enumerate(config.mission.waypoints_ne_m))
    assert f"mission: downloaded from the autopilot: 4 items, 3 waypoints: {listed}" in events
    # THEN the outcome of today's always-in-control flight: no collision, every waypoint reached,
    # the brain's mission sequenced to its end
    assert not s["collided"]
    assert s["waypoints_reached"] == s["waypoints_total"] == 3
    assert s["mission_complete"]
    # AND the tlog: AUTO, then GUIDED and back to AUTO once per obstacle, then the autopilot's
    # own RTL at the end of its mission
    modes = [m for _, m in log["modes"]]
    assert modes == ["AUTO"] + ["GUIDED", "AUTO"] * n_obstacles + ["RTL"]
    # AND (truth, every step) the i-th GUIDED stretch is the detour round obstacle i: taken while it
    # was still beyond 50 m (seen at the detection range), and flown until the aircraft was nearly
    # as close as it came (within 1.5 times its closest approach: the brain hands back once the way
    # is clear, near abeam, and AUTO flies the rest of the pass as the brain would)
    rows = truth_rows(out)
    world = World.from_config(config.world, None)
    singles = [World(tuple(c for c in world.cylinders if c.index == i), tuple(w for w in world.walls if w.index == i))
               for i in range(n_obstacles)]
    closest = [min(one.clearance_m(n, e) for _, n, e, _ in rows) for one in singles]
    guided_steps = intervals(rows, "GUIDED")
    assert len(guided_steps) == n_obstacles
    for i, (first, last) in enumerate(guided_steps):
        span = rows[first:last + 1]
        at_start = singles[i].clearance_m(span[0][1], span[0][2])
        assert 50.0 < at_start <= config.sensor.detection_range_m + 10.0, f"obstacle {i}: taken at {at_start:.1f} m"
        nearest_in_guided = min(singles[i].clearance_m(n, e) for _, n, e, _ in span)
        assert nearest_in_guided <= 1.5 * closest[i], f"obstacle {i}: {nearest_in_guided:.1f} m in GUIDED"
        assert all(min(range(n_obstacles), key=lambda j: singles[j].clearance_m(n, e)) == i for _, n, e, _ in span)
    # AND the companion commanded only in GUIDED: no attitude target while the vehicle flew AUTO
    # (heartbeats come once a second: a mode shows in the tlog up to 1 s after it began)
    guided = [(t0, t1) for (t0, m), (t1, _) in zip(log["modes"], log["modes"][1:], strict=False) if m == "GUIDED"]
    assert log["targets"] and all(any(t0 - 1.0 <= t <= t1 for t0, t1 in guided) for t in log["targets"])
    # AND MISSION_CURRENT never went backwards and skipped nothing (no detour passed a waypoint:
    # no MISSION_SET_CURRENT was needed)
    assert log["mission_current"] == [1, 2, 3]
    assert log["set_current"] == []
    # AND each hand-over was told to the ground station, with its reason
    took = [t for t in log["texts"] if t.startswith("avoid: in control: took control in GUIDED")]
    back = [t for t in log["texts"] if t.startswith("avoid: watching: handed back to AUTO")]
    assert len(took) == len(back) == n_obstacles
    assert all("threatens" in t for t in took)


def test_fig5_avoiding_only_flies_auto_and_takes_guided_round_each_cylinder(fig5):
    check_avoid_only_flight(*fig5, FIG5)


def test_demo_avoiding_only_flies_auto_and_takes_guided_round_each_obstacle(demo):
    check_avoid_only_flight(*demo, DEMO)


def test_fig5_closest_approaches_are_those_of_the_companion_flying_the_whole_mission(fig5):
    check_closest_approaches(fig5[0], FIG5)


def test_demo_closest_approaches_are_those_of_the_companion_flying_the_whole_mission(demo):
    check_closest_approaches(demo[0], DEMO)


def check_closest_approaches(out: Path, path: Path) -> None:
    # GIVEN the avoid-only flight, and the same mission flown by the brain in control all the way
    # (in process, geometric bearings: the paper's reference run, 1000x real time)
    config = load_config(path)
    reference = sim.run(load_config(path, {"sensor.kind": "geometric"}))
    flown = closest_per_obstacle(config, truth_positions(out))
    expected = closest_per_obstacle(config, [(row[1], row[2]) for row in reference.log.rows])
    # THEN every cylinder is passed as closely: the same law flies the detour; avoiding only
    # starts it from the autopilot's path, measured 0-3 m wider (camera bearings: a few m either way)
    walls = {i for i, ob in enumerate(config.world.obstacles) if ob.type != "cylinder"}
    assert len(flown) == len(config.world.obstacles)
    for i, (got, ref) in enumerate(zip(flown, expected, strict=True)):
        if i in walls:  # the wall: the camera flags its real end later than truth (README "Wall ends")
            standoff = config.sensor.detection_range_m * math.sin(config.guidance.eta_d_wall_rad)
            assert got >= 0.8 * standoff, f"wall {i}: {got:.1f} m"
        else:
            assert ref - 3.0 <= got <= ref + 5.0, f"cylinder {i}: {got:.1f} m against {ref:.1f} m"


# ------------------------------------------------- a changed mission, a detour past a waypoint, a pilot


def gcs_for(ready: dict):
    """A pymavlink ground station on the vehicle's MAVLink port (system 255)."""
    host_port = ready["mavlink"][0].split(":", 1)[1]
    conn = mavutil.mavlink_connection("udpout:" + host_port, source_system=255, source_component=190)
    conn.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert conn.wait_heartbeat(timeout=HOOK_WAIT_S) is not None
    return conn


def drain(conn) -> None:
    """Drop what the ground station received while nobody read it: a full socket buffer
    would drop the answer it waits for next."""
    while conn.recv_match(blocking=False) is not None:
        pass


def wait_log(path: Path, needle: str, count: int = 1) -> None:
    deadline = time.monotonic() + HOOK_WAIT_S
    while time.monotonic() < deadline:
        if path.exists() and path.read_text().count(needle) >= count:
            return
        time.sleep(0.02)
    raise AssertionError(f"{needle!r} x{count} never in {path}")


def upload(conn, home, waypoints_ne_m, altitude_m: float) -> int:
    """Upload home + NAV_WAYPOINTs as a ground station does; the MISSION_ACK's type."""
    from companion.geo import ned_to_global

    items = [(MAV.MAV_FRAME_GLOBAL, home.lat_deg, home.lon_deg, home.alt_amsl_m)]
    items += [(MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, *ned_to_global(n, e, home.lat_deg, home.lon_deg), altitude_m)
              for n, e in waypoints_ne_m]
    conn.mav.mission_count_send(1, 1, len(items), MAV.MAV_MISSION_TYPE_MISSION)
    deadline = time.monotonic() + HOOK_WAIT_S
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True,
                              timeout=1.0)
        if msg is None or msg.get_srcComponent() != 1 or msg.target_system != 255:
            continue
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        frame, lat, lon, alt = items[msg.seq]
        conn.mav.mission_item_int_send(1, 1, msg.seq, frame, MAV.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                       int(round(lat * 1e7)), int(round(lon * 1e7)), alt, MAV.MAV_MISSION_TYPE_MISSION)
    raise AssertionError("the upload never ended")


NEW_MISSION_NE_M = [[250.0, 5.0], [900.0, 0.0]]
"""A ground station's new mission: its first waypoint is the first cylinder's centre
(unreachable: the detour passes it, as fig 4's), then beyond the second cylinder."""


@pytest.fixture(scope="module")
def takeover(tmp_path_factory):
    """Fig 5's first two cylinders, avoiding only. A ground station uploads a new mission
    once the companion watches; in the second avoidance a pilot switches to LOITER."""
    tmp = tmp_path_factory.mktemp("takeover")
    data = yaml.safe_load(FIG5.read_text())
    data["world"]["obstacles"] = data["world"]["obstacles"][:2]
    data["sim"]["duration_s"] = 66.0  # the LOITER comes at about 58 s
    mission = tmp / "takeover.yaml"
    mission.write_text(yaml.safe_dump(data))
    config = load_config(mission)
    out = tmp / "out"
    log = out / "companion" / "events.log"
    seen: dict = {}

    def ground_station(sitl_proc, companion, ready):
        gcs = gcs_for(ready)
        wait_log(log, "watching: the vehicle flies AUTO")
        drain(gcs)
        seen["upload"] = upload(gcs, config.home, NEW_MISSION_NE_M, config.vehicle.altitude_m)
        wait_log(log, "in control: took control in GUIDED", count=2)  # the second cylinder
        drain(gcs)
        gcs.mav.command_long_send(1, 1, MAV.MAV_CMD_DO_SET_MODE, 0, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                  mavutil.mode_mapping_byname(MAV.MAV_TYPE_FIXED_WING)["LOITER"], 0, 0, 0, 0, 0)
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=HOOK_WAIT_S,
                             condition=f"COMMAND_ACK.command == {MAV.MAV_CMD_DO_SET_MODE}")
        seen["loiter"] = None if ack is None else ack.result
        gcs.close()

    result = fly_avoid_only(mission, out, on_started=ground_station)
    return out, result, seen, read_tlog(out / "flight.tlog")


def test_a_mission_uploaded_mid_flight_is_downloaded_again_and_flown(takeover):
    out, _, seen, _ = takeover
    events = (out / "companion" / "events.log").read_text()
    # GIVEN a ground station's upload of a 3-item mission (home + 2) over the 4-item one flown
    assert seen["upload"] == MAV.MAV_MISSION_ACCEPTED
    # THEN the companion saw MISSION_CURRENT's total change, downloaded again and flies the new one
    assert "mission: changed on the vehicle (2 items, was 3); downloading it again" in events
    assert "mission: downloaded from the autopilot: 3 items, 2 waypoints: #1 [250, 5], #2 [900, 0]" in events


def test_a_detour_past_an_unreachable_waypoint_resumes_auto_at_the_next_item(takeover):
    out, _, _, log = takeover
    events = (out / "companion" / "events.log").read_text()
    # GIVEN the new mission's first waypoint at the first cylinder's centre, orbited in GUIDED
    assert "waypoint 0 unreachable" in events
    # THEN the companion made item #2 current before handing back (MISSION_SET_CURRENT 2), the
    # one waypoint skipped is the one the detour passed, and MISSION_CURRENT never went back
    assert log["set_current"] == [2]
    assert log["mission_current"] == [1, 2]
    assert any(t.startswith("avoid: watching: handed back to AUTO at mission item #2") for t in log["texts"])
    assert "in the detour: waypoint 0 unreachable" in events


def test_a_pilots_mode_change_mid_avoidance_leaves_the_companion_standing_by(takeover):
    out, result, seen, log = takeover
    # GIVEN a pilot's LOITER (DO_SET_MODE from a ground station) while the companion avoids in GUIDED
    assert seen["loiter"] == MAV.MAV_RESULT_ACCEPTED
    rows = truth_rows(out)
    changes = [r[3] for k, r in enumerate(rows) if k == 0 or r[3] != rows[k - 1][3]]
    assert changes == ["AUTO", "GUIDED", "AUTO", "GUIDED", "LOITER"]
    # THEN the companion stands by and says why, and never commands again: no target after the
    # LOITER heartbeat's second, the vehicle in LOITER to the end
    standby = [t for t in log["texts"] if t.startswith("avoid: standby: the vehicle left GUIDED (now LOITER)")]
    assert len(standby) == 1
    loiter_s = log["modes"][-1][0]
    assert log["targets"] and max(log["targets"]) <= loiter_s
    assert result["summary"]["companion_final_state"] == "standby"
    assert not result["summary"]["collided"]
