"""The paper's figures in closed loop (in process, geometric sensor), and the envelope.

Each expectation is derived from the paper or from geometry: the orbit R / cos(eta_d),
the wall standoff r_det sin(eta_d), psi -> psi_w, the curved-wall bound.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from companion import envelope
from companion.config import load_config, parse_config
from companion.navigation import Mode
from sitl import sim

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
WINDOW_S = 20.0  # settled figures over the last 20 s


@pytest.fixture(scope="module")
def flights():
    cache = {}

    def fly(name, law):
        key = (name, law)
        if key not in cache:
            cache[key] = sim.run(load_config(CONFIGS / name, {"guidance.law": law}))
        return cache[key]

    return fly


def settled(result, column):
    t = result.log.array("time_s")
    return result.log.array(column)[t >= t[-1] - WINDOW_S]


@pytest.mark.parametrize("law", ["sliding", "lyapunov"])
def test_fig4_both_laws_settle_on_the_orbit_r_over_cos_eta_d(flights, law):
    # GIVEN the fig-4 cylinder (R = 20 m) and eta_d from the config
    result = flights("paper_fig4_cylinder.yaml", law)
    cyl = result.config.world.obstacles[0]
    eta_d = result.config.guidance.eta_d_cylinder_rad
    predicted = cyl.radius_m / math.cos(eta_d)
    # WHEN settled THEN every sample of the range to the centre is within 1 % of R/cos(eta_d)
    rho = settled(result, "cylinder_range_m")
    assert np.all(np.abs(rho - predicted) <= 0.01 * predicted), (rho.min(), rho.max(), predicted)
    # AND eta_hat is within 1 deg of eta_d (|eta_d|: the side is the aircraft's choice)
    eta_hat = settled(result, "eta_hat_rad")
    eta_hat = eta_hat[~np.isnan(eta_hat)]
    assert np.all(np.abs(np.abs(eta_hat) - eta_d) <= math.radians(1.0))
    # AND the clearance was positive all along
    assert not result.collided and result.min_clearance_m > 0.0
    assert set(settled(result, "mode")) == {Mode.AVOID_CYLINDER.value}


def cross_track_m(n, e, a, b):
    chi = math.atan2(b[1] - a[1], b[0] - a[0])
    return -math.sin(chi) * (n - a[0]) + math.cos(chi) * (e - a[1])


def test_fig5_every_waypoint_no_collision_and_rejoins_after_each_obstacle(flights):
    result = flights("paper_fig5_waypoints.yaml", "sliding")
    assert not result.collided and result.min_clearance_m > 0.0
    assert result.waypoints_reached == len(result.config.mission.waypoints_ne_m)
    assert result.mission_complete
    # every obstacle on the path was avoided at least once
    log = result.log
    modes, t = log.array("mode"), log.array("time_s")
    episodes = []  # (start index, end index) of each avoidance
    start = None
    for i, m in enumerate(modes):
        if m == Mode.AVOID_CYLINDER.value and start is None:
            start = i
        elif m != Mode.AVOID_CYLINDER.value and start is not None:
            episodes.append((start, i))
            start = None
    avoided = {int(x) for x in log.array("target_id") if not math.isnan(x)}
    assert avoided == {0, 1, 2, 3}
    # AND after each avoidance the aircraft comes back within 3 m of its leg before the
    # next avoidance starts or the mission ends
    wps = [tuple(result.config.vehicle.initial.position_ne_m),
           *(tuple(w) for w in result.config.mission.waypoints_ne_m)]
    north, east, wp_index = log.array("north_m"), log.array("east_m"), log.array("waypoint_index")
    for k, (_, end) in enumerate(episodes):
        stop = episodes[k + 1][0] if k + 1 < len(episodes) else len(t)
        errors = [
            abs(cross_track_m(north[i], east[i], wps[int(wp_index[i])], wps[int(wp_index[i]) + 1]))
            for i in range(end, stop) if wp_index[i] < len(wps) - 1
        ]
        assert errors and min(errors) < 3.0, f"no rejoin after avoidance {k} (t={t[end]:.1f} s)"


@pytest.mark.parametrize("law", ["sliding", "lyapunov"])
def test_fig6_heading_bearing_and_standoff_on_a_straight_wall(flights, law):
    result = flights("paper_fig6_straight_wall.yaml", law)
    cfg = result.config
    (a, b) = cfg.world.obstacles[0].points_ne_m[0], cfg.world.obstacles[0].points_ne_m[-1]
    psi_w = math.atan2(b[1] - a[1], b[0] - a[0])
    assert math.degrees(psi_w) == pytest.approx(60.0, abs=0.01)  # the paper's wall
    heading = settled(result, "heading_rad")
    assert np.all(np.abs(np.degrees(heading - psi_w)) <= 1.0)
    eta_d = cfg.guidance.eta_d_wall_rad
    eta_hat = settled(result, "eta_hat_rad")
    eta_hat = eta_hat[~np.isnan(eta_hat)]
    assert np.all(np.abs(np.abs(eta_hat) - eta_d) <= math.radians(1.0))
    standoff = settled(result, "clearance_m")
    predicted = cfg.sensor.detection_range_m * math.sin(eta_d)
    assert np.mean(standoff) == pytest.approx(predicted, rel=0.02)
    assert np.all(np.abs(standoff - predicted) <= 0.02 * predicted)
    assert not result.collided


@pytest.mark.parametrize("law", ["sliding", "lyapunov"])
def test_fig7_sine_wall_followed_never_closer_than_the_bound(flights, law):
    result = flights("paper_fig7_sine_wall.yaml", law)
    cfg = result.config
    wall = cfg.world.obstacles[0]
    rc = wall.min_curvature_radius_m  # pinned in tests/test_config.py
    r_det, eta_d = cfg.sensor.detection_range_m, cfg.guidance.eta_d_wall_rad
    x = r_det * math.cos(eta_d)
    bound = r_det * math.sin(eta_d) - (rc - math.sqrt(rc**2 - x**2))
    assert bound > 0.0
    assert not result.collided
    modes = result.log.array("mode")
    following = modes == Mode.FOLLOW_WALL.value
    assert following.mean() > 0.8  # it spent the flight following the wall
    clear = result.log.array("clearance_m")
    # once following has begun, never closer than the bound
    first = int(np.argmax(following))
    assert clear[first:].min() >= bound


# ----------------------------------------------------------------------------- envelope


def head_on(detection_range_m):
    """A 20 m cylinder dead ahead on the path, waypoint beyond it."""
    return parse_config({
        "scenario": "envelope",
        "vehicle": {"airspeed_m_s": 15, "initial": {"position_ne_m": [-400, 0], "heading_deg": 0}},
        "autopilot": {"roll_limit_deg": 50, "roll_time_constant_s": 0.3, "roll_rate_limit_deg_s": 90},
        "guidance": {"control_rate_hz": 100},
        "sensor": {"fov_deg": 90, "detection_range_m": detection_range_m, "rate_hz": 100},
        "world": {"obstacles": [{"type": "cylinder", "center_ne_m": [0, 0], "radius_m": 20}]},
        "mission": {"waypoints_ne_m": [[400, 0]]},
        "sim": {"duration_s": 60},
    })


def test_envelope_minimum_detection_range_from_the_turn_geometry():
    cfg = head_on(100)
    env = envelope.Envelope.from_config(cfg)
    r_t = 15.0**2 / (9.80665 * math.tan(math.radians(50)))
    delay = 0.3 + 50 / 90 + 1 / 100 + 1 / 100
    assert env.turn_radius_m == pytest.approx(r_t)
    assert env.response_delay_s == pytest.approx(delay)
    assert env.min_detection_range_cylinder_m(20) == pytest.approx(math.sqrt(400 + 40 * r_t) - 20 + 15 * delay)


def test_just_inside_the_envelope_the_cylinder_is_avoided():
    needed = envelope.Envelope.from_config(head_on(100)).min_detection_range_cylinder_m(20)
    cfg = head_on(1.05 * needed)
    warnings = envelope.check(cfg)
    assert not any("detection range" in w for w in warnings)
    # Only just inside: the range margin covers 91 ms of delay, less than the link section
    # accepts, which is said; the capture swings the edge out of view for a while, and the
    # brain dead-reckons the unseen edge meanwhile: the cylinder is avoided
    assert "link" in [w.split(":")[0] for w in warnings]
    result = sim.run(cfg)
    assert not result.collided and result.min_clearance_m > 0.0


def test_well_outside_the_envelope_a_head_on_cylinder_is_hit():
    # GIVEN a detection range of a third of the guaranteed minimum
    needed = envelope.Envelope.from_config(head_on(100)).min_detection_range_cylinder_m(20)
    cfg = head_on(needed / 3)
    # THEN the config is flagged, and the aircraft, seeing the cylinder too late, hits it
    assert any("below" in w for w in envelope.check(cfg))
    result = sim.run(cfg)
    assert result.collided
    # AND, having flown on through it to the waypoint, which truth and the brain both count,
    # the mission is not complete: a mission that hit an obstacle was not accomplished
    events = [text for _, text in result.log.events]
    assert result.waypoints_reached == 1 and "mission complete: last waypoint reached" in events
    assert not result.mission_complete
