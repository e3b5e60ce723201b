"""AUTO / MISSION flies the stored mission items, and the guided commands (sitl.autopilot
with sitl.mission), in process: the same autopilot ``sitl serve`` runs, stepped directly."""

from __future__ import annotations

import math

import pytest

from companion.geo import ned_to_global
from sitl import autopilot as ap
from sitl.mission import home_item
from sitl.mission_protocol import MAV, MissionItem
from sitl.profiles import ARDUPILOT, PROFILES, Nav, Result
from tests.mavlink_support import small_config

HOME = {"lat_deg": 40.0, "lon_deg": -111.0, "alt_amsl_m": 1400.0}
REL = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def make(profile: str, **sections) -> ap.SimAutopilot:
    cfg = small_config(home=HOME, autopilot={"loiter_radius_m": 60.0}, **sections)
    return ap.SimAutopilot(cfg, PROFILES[profile])


def at(seq: int, command: int, north_m: float, east_m: float, alt_m: float = 50.0, p1=0.0, p2=0.0, p3=0.0):
    lat, lon = ned_to_global(north_m, east_m, HOME["lat_deg"], HOME["lon_deg"])
    return MissionItem(seq, REL, command, 0, 1, p1, p2, p3, 0.0, int(round(lat * 1e7)), int(round(lon * 1e7)), alt_m)


def do(seq: int, command: int, p1=0.0, p2=0.0, p3=0.0):
    return MissionItem(seq, MAV.MAV_FRAME_MISSION, command, 0, 1, p1, p2, p3, 0.0, 0, 0, 0.0)


def upload(a: ap.SimAutopilot, items: list[MissionItem]) -> None:
    """As a completed upload stores it (ArduPilot: home first)."""
    if a.profile is ARDUPILOT:
        items = [home_item(a.config.home), *[MissionItem(i.seq + 1, *[getattr(i, f) for f in MissionItem.__slots__[1:]])
                                              for i in items]]
    a.auto.store_mission(items)


def fly(a: ap.SimAutopilot, seconds: float, until=lambda a: False, log: list | None = None) -> None:
    dt = a.config.sim.dt_s
    for _ in range(int(round(seconds / dt))):  # bounded by vehicle time
        a.step(dt)
        if log is not None:
            log.extend((round(a.time_s, 2), seq) for seq in a.auto.reached)
        a.auto.reached.clear()
        if until(a):
            return


def distance(a: ap.SimAutopilot, ne: tuple[float, float]) -> float:
    return math.hypot(a.truth.north_m - ne[0], a.truth.east_m - ne[1])


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
def test_auto_flies_waypoints_then_loiters_unlimited_at_the_items_radius(profile):
    a = make(profile)
    # GIVEN a mission: two waypoints, then LOITER_UNLIM 100 m radius at the second
    upload(a, [at(0, MAV.MAV_CMD_NAV_WAYPOINT, 400.0, 0.0), at(1, MAV.MAV_CMD_NAV_WAYPOINT, 400.0, 400.0),
               at(2, MAV.MAV_CMD_NAV_LOITER_UNLIM, 400.0, 400.0, p3=100.0)])
    first = 1 if profile == "ardupilot" else 0
    reached: list = []
    fly(a, 200.0, log=reached)
    # THEN both waypoints are reached in order (MISSION_ITEM_REACHED), 400 m apart at 15 m/s
    # (the turn cut at the bisector), and the loiter is current, in AUTO still
    assert [seq for _, seq in reached] == [first, first + 1]
    assert reached[1][0] - reached[0][0] == pytest.approx(400.0 / 15.0, rel=0.2)
    assert a.mission.current == first + 2 and a.mode.nav is Nav.MISSION
    # AND it circles the loiter point at the item's 100 m, not the 60 m parameter
    d = []
    fly(a, 60.0, until=lambda a: d.append(distance(a, (400.0, 400.0))) and False)
    assert min(d) == pytest.approx(100.0, rel=0.08) and max(d) == pytest.approx(100.0, rel=0.08)
    assert a.snapshot().mission_state == MAV.MISSION_STATE_ACTIVE


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
def test_return_to_launch_item_switches_to_rtl_and_circles_home(profile):
    a = make(profile)
    upload(a, [at(0, MAV.MAV_CMD_NAV_WAYPOINT, 300.0, 0.0), do(1, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH)])
    fly(a, 60.0, until=lambda a: a.mode.name == "RTL")
    assert a.mode.name == "RTL"
    d = []
    fly(a, 90.0, until=lambda a: d.append(distance(a, (0.0, 0.0))) and False)
    assert d[-1] == pytest.approx(60.0, rel=0.1)


def test_do_change_speed_runs_with_the_waypoint_before_it_on_ardupilot_and_after_it_on_px4():
    # GIVEN WP1 300 m ahead, DO_CHANGE_SPEED airspeed 20 m/s, WP2
    items = [at(0, MAV.MAV_CMD_NAV_WAYPOINT, 300.0, 0.0), do(1, MAV.MAV_CMD_DO_CHANGE_SPEED, 0.0, 20.0, -1.0),
             at(2, MAV.MAV_CMD_NAV_WAYPOINT, 1500.0, 0.0)]
    for profile, before_wp1 in (("ardupilot", True), ("px4", False)):
        a = make(profile)
        reference = make(profile)  # the same aircraft told 20 m/s through its cruise parameter
        reference.set_param(reference.profile.airspeed_param, 20.0)
        upload(a, items)
        # WHEN it flies 10 s (WP1 is 20 s away at 15 m/s)
        fly(a, 10.0)
        # THEN ArduPilot already holds 20 m/s (the DO item loads with WP1); PX4 still 15
        assert (a.guided.airspeed_target() == 20.0) is before_wp1, profile
        fly(a, 50.0)
        fly(reference, 60.0)
        # AND then it flies as the autopilot holds a cruise airspeed of 20 m/s
        assert a.guided.airspeed_target() == 20.0
        assert a.longitudinal.airspeed_m_s == pytest.approx(reference.longitudinal.airspeed_m_s, abs=0.05)
        assert a.longitudinal.airspeed_m_s > 18.0


def test_set_current_jumps_ahead_and_unsimulated_items_are_skipped_with_a_note():
    a = make("px4")
    upload(a, [at(0, MAV.MAV_CMD_NAV_WAYPOINT, 300.0, 0.0), at(1, MAV.MAV_CMD_NAV_LAND, 0.0, 0.0),
               at(2, MAV.MAV_CMD_NAV_WAYPOINT, 300.0, 600.0)])
    a.texts.clear()
    assert a.auto.set_mission_current(1)
    # THEN the LAND is skipped (said so) and waypoint 2 is current
    assert a.mission.current == 2
    assert any("command 21 not simulated" in t for _, t in a.texts)
    reached: list = []
    fly(a, 120.0, log=reached, until=lambda a: bool(reached))
    assert reached[0][1] == 2


def test_reposition_on_ardupilot_needs_guided_or_the_change_mode_flag_and_loiters_at_the_point():
    a = make("ardupilot")
    lat, lon = ned_to_global(500.0, 300.0, HOME["lat_deg"], HOME["lon_deg"])
    lat_e7, lon_e7 = int(round(lat * 1e7)), int(round(lon * 1e7))
    # WHEN DO_REPOSITION comes in AUTO without MAV_DO_REPOSITION_FLAGS_CHANGE_MODE THEN FAILED
    assert a.guided.reposition(lat_e7, lon_e7, 70.0, change_mode=False) == Result.FAILED
    assert a.mode.name == "AUTO"
    # WHEN with the flag THEN GUIDED, loitering about the point at WP_LOITER_RAD, at 70 m
    assert a.guided.reposition(lat_e7, lon_e7, 70.0, change_mode=True) == Result.ACCEPTED
    assert a.mode.name == "GUIDED"
    fly(a, 120.0)
    d = []
    fly(a, 40.0, until=lambda a: d.append(distance(a, (500.0, 300.0))) and False)
    assert min(d) == pytest.approx(60.0, rel=0.1) and max(d) == pytest.approx(60.0, rel=0.1)
    assert a.longitudinal.altitude_m == pytest.approx(70.0, abs=1.0)
    # AND a latitude outside +-90 deg is DENIED
    assert a.guided.reposition(910_000_000, 0, None, change_mode=True) == Result.DENIED
    # AND so is 0, 0 (an unset location, refused by ArduPlane): the guided point stays
    centre = a.nav.orbit_center
    assert a.guided.reposition(0, 0, None, change_mode=True) == Result.DENIED
    assert a.nav.orbit_center == centre


def test_px4_reposition_holds_about_the_point():
    a = make("px4")
    lat, lon = ned_to_global(-200.0, 0.0, HOME["lat_deg"], HOME["lon_deg"])
    assert a.guided.reposition(int(round(lat * 1e7)), int(round(lon * 1e7)), None, change_mode=True) == Result.ACCEPTED
    assert a.mode.name == "LOITER" and a.nav.orbit_center == pytest.approx((-200.0, 0.0), abs=0.01)


def test_change_speed_rules():
    a = make("ardupilot")
    cruise = a.guided.airspeed_target()
    # airspeed outside the cruise parameter's range: nothing changes
    assert not a.guided.change_speed(0, 90.0, -1)
    assert a.guided.airspeed_target() == cruise
    # ground speed 22 m/s raises the airspeed held (no wind), then -2 resets an airspeed
    assert a.guided.change_speed(1, 22.0, -1)
    assert a.guided.airspeed_target() == 22.0
    assert a.guided.change_speed(0, 18.0, -1) and a.guided.airspeed_target() == 22.0
    a.guided.min_groundspeed_m_s = 0.0
    assert a.guided.airspeed_target() == 18.0
    assert a.guided.change_speed(0, -2.0, -1) and a.guided.airspeed_target() == cruise


def test_altitude_commands_in_guided_only():
    a = make("ardupilot")
    assert a.guided.change_altitude(80.0) == Result.FAILED
    assert not a.guided.position_target(0b11, 0, 0, 80.0)
    assert "honoured in GUIDED only" in a.texts[-1][1]
    a.request_mode("GUIDED")
    assert a.guided.change_altitude(80.0) == Result.ACCEPTED
    # SET_POSITION_TARGET_GLOBAL_INT: position bits set (ignored), altitude 65 m
    assert a.guided.position_target(0b11, 0, 0, 65.0)
    fly(a, 60.0)
    assert a.longitudinal.altitude_m == pytest.approx(65.0, abs=1.0)
    assert a.nav.orbit_center == pytest.approx((0.0, 0.0), abs=200.0)
