"""Target continuity in closed loop (issue 7, part 3).

Random six-cylinder fields flown through the camera (sitl.sim, sensor kind vision):
V = 15 m/s, roll limit 70 deg, cylinder radii 8-25 m, every surface-to-surface gap
wider than two orbit diameters 2 x 2 R / cos(eta_d) of the larger neighbour, all
inside the guarantee envelope (companion.envelope.check). The sliding law's roll
reversal carries the guided edge out of view in these fields; the brain must keep its
target through that, and take a new threat while it is out of view.

The seeds are three of twelve from this generator; on the code before this change
seed 1 collided (-2.1 m), seed 9 passed at 0.0 m and seed 5 at 2.8 m (the other nine
by 3.4 m or more), so these three are the regression cases. After it, all twelve fly
with no collision and every waypoint, the closest pass 6.5 m.

Through the textured camera (issue 8), the same twelve fields on main at f667dc9: seed
11 collided (-1.1 m; a near cylinder gated out on a ground-line foot once its parallax
lapsed, after a far cylinder's ground-line foot had made it a wall to follow), seed 8
passed at 1.0 m, the other ten by 12 m or more. Seed 11 is the textured regression case.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import envelope
from companion.config import parse_config
from sitl import sim

ETA_D_DEG = 35.0
WAYPOINTS = [(500.0, 0.0), (500.0, 500.0), (1000.0, 500.0)]
START = (0.0, 0.0)


def _seg_distance(p, a, b):
    dn, de = b[0] - a[0], b[1] - a[1]
    t = max(0.0, min(1.0, ((p[0] - a[0]) * dn + (p[1] - a[1]) * de) / (dn * dn + de * de)))
    return math.hypot(p[0] - a[0] - t * dn, p[1] - a[1] - t * de)


def cylinder_field(seed: int, n: int = 6, band_m: float = 40.0) -> dict:
    """A mission dict: ``n`` cylinders grown as a cluster from the path (each within
    ``band_m`` of a leg, next to an earlier one at 0-40 m beyond the minimum gap), none
    within two orbit radii of the start or a waypoint."""
    rng = np.random.default_rng(seed)
    legs = list(zip([START] + WAYPOINTS[:-1], WAYPOINTS, strict=True))
    cos_d = math.cos(math.radians(ETA_D_DEG))
    cyls: list[tuple[float, float, float]] = []
    while len(cyls) < n:
        r = rng.uniform(8.0, 25.0)
        if cyls:
            n0, e0, r0 = cyls[rng.integers(len(cyls))]
            th = rng.uniform(0.0, 2.0 * math.pi)
            d = r0 + r + 4.0 * max(r, r0) / cos_d + rng.uniform(0.0, 40.0)
            c = (n0 + d * math.cos(th), e0 + d * math.sin(th))
        else:
            a, b = legs[rng.integers(len(legs))]
            f, off = rng.uniform(0.1, 0.9), rng.uniform(-band_m, band_m)
            length = math.hypot(b[0] - a[0], b[1] - a[1])
            c = (a[0] + f * (b[0] - a[0]) - off * (b[1] - a[1]) / length,
                 a[1] + f * (b[1] - a[1]) + off * (b[0] - a[0]) / length)
        if not any(_seg_distance(c, a, b) < band_m for a, b in legs):
            continue
        if any(math.hypot(c[0] - p[0], c[1] - p[1]) - r <= 2.0 * r / cos_d for p in [START, *WAYPOINTS]):
            continue
        if any(math.hypot(c[0] - n2, c[1] - e2) - r - r2 <= 4.0 * max(r, r2) / cos_d for n2, e2, r2 in cyls):
            continue
        cyls.append((c[0], c[1], r))
    return {
        "scenario": f"cylinder_field_{seed}",
        "vehicle": {"airspeed_m_s": 15, "altitude_m": 40, "initial": {"position_ne_m": list(START), "heading_deg": 0}},
        "autopilot": {"roll_limit_deg": 70},
        "guidance": {"eta_d_cylinder_deg": ETA_D_DEG, "control_rate_hz": 50},
        "sensor": {"kind": "vision", "detection_range_m": 90},
        "world": {"obstacles": [{"type": "cylinder", "center_ne_m": [cn, ce], "radius_m": r, "height_m": 60}
                                for cn, ce, r in cyls]},
        "mission": {"waypoints_ne_m": [list(w) for w in WAYPOINTS]},
        "sim": {"duration_s": 220},
    }


@pytest.mark.parametrize(("seed", "scene"), [(1, "flat"), (5, "flat"), (9, "flat"), (11, "textured")])
def test_a_random_cylinder_field_is_flown_through_the_camera(seed, scene):
    config = parse_config({**cylinder_field(seed), "camera": {"scene": scene}})
    cyls = config.world.obstacles
    # GIVEN a field as specified, inside the envelope
    assert len(cyls) == 6 and all(8.0 <= c.radius_m <= 25.0 for c in cyls)
    for i, a in enumerate(cyls):
        for b in cyls[i + 1:]:
            gap = math.dist(a.center_ne_m, b.center_ne_m) - a.radius_m - b.radius_m
            assert gap > 2.0 * 2.0 * max(a.radius_m, b.radius_m) / math.cos(config.guidance.eta_d_cylinder_rad)
    # inside every check but the capture transient's, which is conservative for cylinders
    # since the brain dead-reckons an unseen edge (tests/test_envelope.py shows it flown)
    assert [w for w in envelope.check(config) if "capturing the edge" not in w] == []
    # WHEN flown in process through the renderer, the OpenCV pipeline and the tracker
    result = sim.run(config)
    # THEN no collision and every waypoint (passed within its 30 m radius, scored from
    # truth), the brain having sequenced all three and given up none as unreachable
    assert not result.collided and result.min_clearance_m > 0.0
    assert result.waypoints_reached == 3 and result.mission_complete
    events = [e for _, e in result.log.events]
    assert not any("unreachable" in e for e in events)


def test_a_waypoint_inside_a_cylinder_is_unreachable_not_reached():
    # GIVEN waypoint 0 5 m from the centre of a 20 m cylinder (inside it), waypoint 1 beyond
    config = parse_config({
        "scenario": "waypoint_inside", "autopilot": {"roll_limit_deg": 50},
        "world": {"obstacles": [{"type": "cylinder", "center_ne_m": [400, 0], "radius_m": 20}]},
        "mission": {"waypoints_ne_m": [[400, 5], [800, 0]]}, "sim": {"duration_s": 150},
    })
    # WHEN flown (geometric sensor: the brain's rule, not the camera, is under test)
    result = sim.run(config)
    events = [e for _, e in result.log.events]
    # THEN waypoint 0 is reported unreachable once the aircraft has circled the cylinder,
    # never reached, and the mission goes on to reach waypoint 1, with no collision
    assert not any(e == "waypoint 0 reached" for e in events)
    assert any(e.startswith("waypoint 0 unreachable") for e in events)
    assert "waypoint 1 reached" in events and not result.collided
    # AND the orbit before giving up is the law's R / cos(eta_d) (it circled, not strayed)
    assert result.min_clearance_m == pytest.approx(20.0 / math.cos(config.guidance.eta_d_cylinder_rad) - 20.0, abs=2.0)
