"""The autopilot's mission as the companion reads it (``mission.source: autopilot``):
the pure conversion (companion.mission), the config rules, the avoid-only control
transitions, and the download over real UDP against ``sitl serve`` in a thread."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml
from pymavlink import mavutil

from companion.config import MAX_DISTANCE_M, ConfigError, parse_config
from companion.control import ControlState, Health, control_transition
from companion.geo import ned_to_global
from companion.link.base import LinkError
from companion.link.mavlink import PymavlinkLink
from companion.mission import Home, Item, MissionError, from_items
from tests.mavlink_support import HANG_S, MAV, client_for, free_port, recv, running_vehicle, small_config

HOME = Home(40.0, -111.0)
WAYPOINTS = [(500.0, 0.0), (500.0, 500.0), (0.0, 500.0)]
REL = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
ANSWER_S = 5.0
"""The companion's wait for each answer of the mission protocol, wall time, against a real
vehicle at 1x: not what these tests check (a lost answer is retried), so generous for a
busy machine (mission.download_timeout_ms defaults to 1 s)."""


def waypoint(seq: int, north_m: float, east_m: float, command: int = MAV.MAV_CMD_NAV_WAYPOINT,
             frame: int = REL) -> Item:
    lat, lon = ned_to_global(north_m, east_m, HOME.lat_deg, HOME.lon_deg)
    return Item(seq, frame, command, int(round(lat * 1e7)), int(round(lon * 1e7)), 50.0)


def ardupilot_items() -> list[Item]:
    """Home, the three waypoints, a DO_CHANGE_SPEED between them and an RTL at the end."""
    home = Item(0, MAV.MAV_FRAME_GLOBAL, MAV.MAV_CMD_NAV_WAYPOINT, 400000000, -1110000000, 1400.0)
    speed = Item(2, MAV.MAV_FRAME_MISSION, MAV.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 0.0)
    rtl = Item(5, MAV.MAV_FRAME_MISSION, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0.0)
    return [home, waypoint(1, *WAYPOINTS[0]), speed, waypoint(3, *WAYPOINTS[1]), waypoint(4, *WAYPOINTS[2]), rtl]


# ------------------------------------------------------------------ companion.mission, pure


def test_nav_waypoints_become_the_brains_waypoints_about_home():
    # GIVEN ArduPilot's download: home at 0, a DO command and an RTL among the waypoints
    mission = from_items(ardupilot_items(), HOME, "ardupilot", MAX_DISTANCE_M)
    # THEN only the NAV_WAYPOINTs are on the path, at their places to the 1e-7 deg of the
    # message (1.1 cm of latitude), with their seqs
    assert mission.seqs == (1, 3, 4)
    for got, want in zip(mission.waypoints_ne_m, WAYPOINTS, strict=True):
        assert got == pytest.approx(want, abs=0.02)
    assert len(mission.skipped) == 2 and "DO_CHANGE_SPEED" in mission.skipped[0]
    # AND ArduPilot's MISSION_CURRENT.total leaves home out
    assert mission.expected_total == 5
    assert not mission.total_changed(5) and mission.total_changed(4) and not mission.total_changed(0)


def test_home_position_local_offset_moves_the_waypoints_into_the_local_frame():
    # GIVEN home 30 m north and 40 m east of the local (LOCAL_POSITION_NED) origin
    mission = from_items(ardupilot_items(), Home(HOME.lat_deg, HOME.lon_deg, 30.0, 40.0), "ardupilot",
                         MAX_DISTANCE_M)
    # THEN every waypoint is shifted by that much
    assert mission.waypoints_ne_m[0] == pytest.approx((530.0, 40.0), abs=0.02)


def test_the_current_item_and_the_brains_waypoint_map_both_ways():
    mission = from_items(ardupilot_items(), HOME, "ardupilot", MAX_DISTANCE_M)
    # THEN the current item's waypoint is the first at or after it (the DO item 2 flies to item 3)
    assert [mission.index_of_seq(s) for s in range(6)] == [0, 0, 1, 1, 2, 3]
    # AND the brain's waypoint resumes at its item; past the last one at the item after (the RTL)
    assert [mission.seq_to_resume(i) for i in range(4)] == [1, 3, 4, 5]
    # AND with no item after the last waypoint the mission is over: nothing to resume
    assert from_items(ardupilot_items()[:5], HOME, "ardupilot", MAX_DISTANCE_M).seq_to_resume(3) is None


def test_px4_has_no_home_item():
    items = [waypoint(k, *wp) for k, wp in enumerate(WAYPOINTS)]
    mission = from_items(items, HOME, "px4", MAX_DISTANCE_M)
    assert mission.seqs == (0, 1, 2) and mission.expected_total == 3
    assert not mission.total_changed(3) and mission.total_changed(65535)


def test_items_that_cannot_be_flown_are_left_out_and_a_mission_without_any_is_refused():
    # GIVEN a waypoint in a local frame and one at 0, 0 ("here", as ArduPilot reads it)
    local = waypoint(1, 100.0, 0.0, frame=MAV.MAV_FRAME_LOCAL_NED)
    here = Item(2, REL, MAV.MAV_CMD_NAV_WAYPOINT, 0, 0, 50.0)
    home = ardupilot_items()[0]
    # THEN alone they are no mission, and each degenerate download says why
    with pytest.raises(MissionError, match="has no NAV_WAYPOINT with a latitude and longitude"):
        from_items([home, local, here], HOME, "ardupilot", MAX_DISTANCE_M)
    with pytest.raises(MissionError, match="has no mission"):
        from_items([], HOME, "px4", MAX_DISTANCE_M)
    with pytest.raises(MissionError, match="has no NAV_WAYPOINT"):
        from_items([home], HOME, "ardupilot", MAX_DISTANCE_M)  # ArduPilot with nothing uploaded: home only
    far = waypoint(1, 150_000.0, 0.0)
    with pytest.raises(MissionError, match="150 km from home"):
        from_items([home, far], HOME, "ardupilot", MAX_DISTANCE_M)


# ------------------------------------------------------------------ the config


def test_the_source_and_the_waypoints_must_agree():
    base = {"scenario": "x"}
    assert parse_config(base | {"mission": {"source": "autopilot"}}).mission.waypoints_ne_m == []
    with pytest.raises(ConfigError, match="at least one waypoint is needed with source config"):
        parse_config(base | {"mission": {}})
    with pytest.raises(ConfigError, match="given together with source autopilot"):
        parse_config(base | {"mission": {"source": "autopilot", "waypoints_ne_m": [[100, 0]]}})
    with pytest.raises(ConfigError, match="avoid_only needs mission.source autopilot"):
        parse_config(base | {"mission": {"waypoints_ne_m": [[100, 0]]}, "link": {"control": "avoid_only"}})
    with pytest.raises(ConfigError, match="link.control: Input should be 'always' or 'avoid_only'"):
        parse_config(base | {"mission": {"source": "autopilot"}, "link": {"control": "sometimes"}})


# ------------------------------------------------------------------ the avoid-only transitions

OK = Health(None, link_alive=True)


def test_watching_ends_when_anyone_else_changes_the_mode():
    # GIVEN the companion watching the vehicle fly AUTO
    def decide(mode, health=OK, over=False):
        return control_transition(ControlState.WATCHING, health, mode, "GUIDED", 0.0, 5.0, "", "AUTO", over)

    assert decide("AUTO").state is ControlState.WATCHING
    # WHEN a pilot (or a ground station) selects any other mode, GUIDED included THEN it stands by
    for mode in ("LOITER", "GUIDED", "RTL"):
        d = decide(mode)
        assert d.state is ControlState.STANDBY and f"left AUTO (now {mode})" in d.reason
    # AND the autopilot's own RTL after the last waypoint is said as the end of its mission
    assert "ended its mission in RTL" in decide("RTL", over=True).reason
    # AND blind (stale telemetry) it stops watching: the stand-down rules of WAITING apply
    stale = Health("stale telemetry: attitude 520 ms old", link_alive=True, kind="telemetry")
    d = decide("AUTO", stale)
    assert d.state is ControlState.WAITING and "attitude 520 ms old" in d.reason


# ------------------------------------------------------------------ the download over UDP


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
def test_the_companion_downloads_the_vehicles_mission_and_sets_its_current_item(profile):
    cfg = small_config(home={"lat_deg": HOME.lat_deg, "lon_deg": HOME.lon_deg}, autopilot={"profile": profile},
                       mission={"waypoints_ne_m": [list(w) for w in WAYPOINTS]})

    async def scenario(url):
        link = PymavlinkLink(url)
        task = asyncio.create_task(link.run())
        try:
            await link.send_heartbeat()  # a udpin vehicle answers once it has heard from the client
            autopilot = await link.wait_vehicle(30.0)
            items, home = await link.download_mission(ANSWER_S, 3)
            mission = from_items(items, home, autopilot, MAX_DISTANCE_M)
            moved = await link.set_mission_current(mission.seqs[2], ANSWER_S, 3)
            return mission, moved, link.telemetry.mission_seq
        finally:
            task.cancel()
            await link.close()

    with running_vehicle(cfg, speedup=1.0) as server:
        url = "udpout:" + server.links[0].address.split(":", 1)[1]
        mission, moved, current = asyncio.run(asyncio.wait_for(scenario(url), 60.0))
    # THEN the brain's waypoints are the file's (the vehicle's mission at start), to 2 cm
    for got, want in zip(mission.waypoints_ne_m, WAYPOINTS, strict=True):
        assert got == pytest.approx(want, abs=0.02)
    assert mission.seqs == ((1, 2, 3) if profile == "ardupilot" else (0, 1, 2))
    # AND MISSION_SET_CURRENT was confirmed by MISSION_CURRENT
    assert moved and current == mission.seqs[2]


def test_the_mavsdk_backend_downloads_the_same_mission():
    # GIVEN a PX4 vehicle pushing MAVLink to the companion's MAVSDK (udpin)
    from companion.link.mavsdk_backend import MavsdkLink

    port = free_port()
    cfg = small_config(home={"lat_deg": HOME.lat_deg, "lon_deg": HOME.lon_deg}, autopilot={"profile": "px4"},
                       mission={"waypoints_ne_m": [list(w) for w in WAYPOINTS]})

    async def scenario():
        link = MavsdkLink(f"udpin:127.0.0.1:{port}")
        autopilot = await link.wait_vehicle(30.0)
        task = asyncio.create_task(link.run())
        try:
            items, home = await link.download_mission(ANSWER_S, 3)
            mission = from_items(items, home, autopilot, MAX_DISTANCE_M)
            moved = await link.set_mission_current(2, ANSWER_S, 3)
            for _ in range(int(HANG_S / 0.1)):  # MAVSDK's mission progress follows (its own thread; a hang bound)
                if link.telemetry.mission_seq == 2:
                    break
                await asyncio.sleep(0.1)
            return mission, moved, link.telemetry.mission_seq, link.telemetry.mission_total
        finally:
            task.cancel()
            await link.close()

    with running_vehicle(cfg, extra_links=[f"udpout:127.0.0.1:{port}"], speedup=1.0):
        mission, moved, current, total = asyncio.run(asyncio.wait_for(scenario(), 60.0))
    # THEN the waypoints and seqs of the pymavlink download, and the current item set
    for got, want in zip(mission.waypoints_ne_m, WAYPOINTS, strict=True):
        assert got == pytest.approx(want, abs=0.02)
    assert mission.seqs == (0, 1, 2)
    assert moved and current == 2 and not mission.total_changed(total)


def test_a_vehicle_that_does_not_answer_the_mission_protocol_is_one_clear_error():
    # GIVEN an "autopilot" that sends HEARTBEATs and nothing else
    fake = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
    port = fake.port.getsockname()[1]
    stop = threading.Event()

    def beat():
        while not stop.is_set():
            while fake.recv_msg() is not None:
                pass
            fake.mav.heartbeat_send(MAV.MAV_TYPE_FIXED_WING, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 10, 4)
            fake.mav.home_position_send(400000000, -1110000000, 1400000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
            stop.wait(0.05)

    async def scenario():
        link = PymavlinkLink(f"udpout:127.0.0.1:{port}")
        task = asyncio.create_task(link.run())
        try:
            await link.send_heartbeat()
            await link.wait_vehicle(10.0)
            with pytest.raises(LinkError, match=r"no MISSION_COUNT for 2 MISSION_REQUEST_LIST \(0.1 s each\)"):
                await link.download_mission(0.1, 2)
        finally:
            task.cancel()
            await link.close()

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        asyncio.run(asyncio.wait_for(scenario(), 30.0))
    finally:
        stop.set()
        thread.join(5.0)
        fake.close()


def test_companion_run_against_a_vehicle_without_a_mission_says_so_and_exits_1(tmp_path):
    # GIVEN a PX4 vehicle whose mission a ground station cleared, and a companion file without
    # waypoints (mission.source autopilot)
    own = tmp_path / "own.yaml"
    own.write_text(yaml.safe_dump({"scenario": "no_mission", "mission": {"source": "autopilot"},
                                   "link": {"control": "avoid_only"}}))
    cfg = small_config(autopilot={"profile": "px4"})
    with running_vehicle(cfg, speedup=1.0, camera_port=0) as server:
        gcs = client_for(server)
        gcs.mav.mission_clear_all_send(1, 1, MAV.MAV_MISSION_TYPE_MISSION)
        assert recv(gcs, "MISSION_ACK").type == MAV.MAV_MISSION_ACCEPTED
        url = "udpout:" + server.links[0].address.split(":", 1)[1]
        run = subprocess.run(
            [sys.executable, "-m", "companion.cli", "run", str(own), "--connect", url,
             "--camera", f"tcp://127.0.0.1:{server.frames.port}", "--wait-vehicle", "10"],
            capture_output=True, text=True, timeout=60)
    # THEN one error line that says what is missing, and exit status 1 (no vehicle to fly with)
    assert run.returncode == 1
    errors = [line for line in run.stderr.splitlines() if line.startswith("error:")]
    assert errors == ["error: mission.source autopilot: the vehicle has no mission (MISSION_COUNT 0): upload one "
                      "from a ground station, or fly the file's waypoints (mission.source config)"]
    assert "Traceback" not in run.stderr


def test_the_sitl_needs_the_waypoints_and_sitl_fly_gives_the_companion_a_file_without_them(tmp_path):
    from sitl.cli import main as sitl_main
    from sitl.fly import companion_config

    own = tmp_path / "own.yaml"
    own.write_text(yaml.safe_dump({"scenario": "no_waypoints", "mission": {"source": "autopilot"}}))
    # GIVEN a companion's file without waypoints THEN sitl sim refuses it in one line (exit 2):
    # the simulated autopilot has no mission to fly or score
    assert sitl_main(["sim", str(own), "--out", str(tmp_path / "x")]) == 2
    # AND sitl fly's companion file for fig 5, avoiding only, is fig 5 without its waypoints
    fig5 = Path(__file__).resolve().parent.parent / "configs" / "paper_fig5_waypoints.yaml"
    config = parse_config(yaml.safe_load(fig5.read_text()))
    data, derived = companion_config(fig5, config, {"mission.source": "autopilot", "link.control": "avoid_only"})
    assert "waypoints_ne_m" not in data["mission"] and derived.mission.waypoints_ne_m == []
    assert (derived.link.control, derived.mission.source) == ("avoid_only", "autopilot")
    assert derived.world == config.world and derived.guidance == config.guidance
    # AND avoid_only alone, with the file's waypoints, is refused as the config would be
    with pytest.raises(ConfigError, match="avoid_only needs mission.source autopilot"):
        companion_config(fig5, config, {"link.control": "avoid_only"})
