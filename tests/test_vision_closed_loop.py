"""The paper's four scenarios flown through the camera: the renderer, the OpenCV
detector and the tracker in the loop (sitl.sim with sensor.kind vision).

The brain must not be able to tell the vision sensor from the geometric one, so each
scenario is flown with both at the camera's frame rate and compared: the same mode
changes, trajectories within a few metres, no collision, the same waypoints; and the
paper's outcomes from geometry: the orbit R / cos(eta_d) (fig 4), every waypoint
(fig 5), for the straight wall heading psi_w and standoff r_det sin(eta_d) (fig 6), and
for the sine wall a clearance above the curvature bound (companion.guidance, fig 7).

At 30 frames/s the sliding-mode law chatters about its equilibrium (roll +-20 deg,
heading +-5 deg on the straight wall) with either sensor alike, so headings and
radii are judged on their means over the settled flight.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from companion.guidance import curved_wall_bound_m
from sitl import sim
from tests.flights import paper_flight

SCENARIOS = ("paper_fig4_cylinder", "paper_fig5_waypoints", "paper_fig6_straight_wall", "paper_fig7_sine_wall")


def _modes(result: sim.SimResult) -> list[str]:
    # Track ids are the sensor's own numbering: compare what happened, not the numbers.
    return [re.sub(r"obstacle \d+", "obstacle", e) for _, e in result.log.events]


@pytest.fixture(scope="module", params=[
    # fig 5's vision flight is test_fly_missions' in-process reference too (tests/flights.py)
    pytest.param(name, marks=pytest.mark.shared_flight(f"{name}.vision")) for name in SCENARIOS])
def flights(request):
    # Both sensors at the camera's frame rate, so that only the sensor differs.
    return request.param, paper_flight(request.param, "geometric"), paper_flight(request.param, "vision")


def test_vision_flies_like_the_geometric_sensor(flights):
    name, geo, vis = flights
    assert not vis.collided and not geo.collided
    assert vis.waypoints_reached == geo.waypoints_reached
    assert vis.mission_complete == geo.mission_complete
    assert _modes(vis) == _modes(geo)
    n = min(len(geo.log.rows), len(vis.log.rows))
    gap = np.hypot(geo.log.array("north_m")[:n] - vis.log.array("north_m")[:n],
                   geo.log.array("east_m")[:n] - vis.log.array("east_m")[:n])
    assert gap.max() < 3.0, f"{name}: the vision flight strays {gap.max():.2f} m from the geometric one"


def test_paper_outcomes_through_the_camera(flights):
    name, _, vis = flights
    config = vis.config
    t = vis.log.array("time_s")
    settled = t > 60.0
    if name == "paper_fig4_cylinder":
        (cyl,) = config.world.obstacles
        radius = np.hypot(vis.log.array("north_m")[settled] - cyl.center_ne_m[0],
                          vis.log.array("east_m")[settled] - cyl.center_ne_m[1])
        expected = cyl.radius_m / math.cos(config.guidance.eta_d_cylinder_rad)
        assert radius.mean() == pytest.approx(expected, rel=0.02)
        assert np.all(np.abs(radius - expected) <= 0.02 * expected)  # settled, not just on average
    elif name == "paper_fig6_straight_wall":
        (wall,) = config.world.obstacles
        (n0, e0), (n1, e1) = wall.points_ne_m
        psi_w = math.atan2(e1 - e0, n1 - n0)
        heading_error = np.remainder(vis.log.array("heading_rad")[settled] - psi_w + math.pi, 2 * math.pi) - math.pi
        assert abs(math.degrees(heading_error.mean())) < 2.0
        assert np.all(np.abs(np.degrees(heading_error)) < 2.0)  # no limit cycle around psi_w either
        standoff = config.sensor.detection_range_m * math.sin(config.guidance.eta_d_wall_rad)
        assert vis.log.array("clearance_m")[settled].mean() == pytest.approx(standoff, rel=0.02)
    elif name == "paper_fig5_waypoints":
        assert vis.mission_complete
        assert vis.waypoints_reached == len(config.mission.waypoints_ne_m)
    else:  # the sine wall: followed, never nearer than the curvature bound allows
        (wall,) = config.world.obstacles
        min_curvature_radius = wall.min_curvature_radius_m
        bound = curved_wall_bound_m(config.sensor.detection_range_m, config.guidance.eta_d_wall_rad,
                                    min_curvature_radius)
        assert vis.min_clearance_m > bound > 0.0
        assert vis.time_in_mode_s["follow_wall"] > 0.8 * vis.sim_time_s
