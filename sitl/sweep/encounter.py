"""One encounter: its mission drawn from the sweep file, flown in process, as one row.

Geometry (the aircraft starts at home heading north at the base mission's airspeed and
altitude; r_det is the detection range, ``lead`` = V x ``lead_s``):

* ``head_on`` / ``offset``: one cylinder of radius R whose surface is r_det + lead ahead,
  its centre ``offset_ratio`` x R east of the path (0 for head_on).
* ``field``: ``field_count`` cylinders of radius R, centres uniform in a box
  ``field_length_m`` long and ``field_width_m`` wide starting r_det + lead + R ahead,
  at least 2 R + ``field_gap_m`` apart (a cylinder that finds no place in 100 draws is
  left out: ``field_count`` records those placed).
* ``wall``: a straight wall at ``wall_angle_deg`` to the path (90: across it) whose
  nearest point on the path's line is r_det + lead away; it runs ``wall_length_m`` on
  the left of the path and ends ``wall_end_m`` past it on the right (negative: the
  wall stops short of the path, and the encounter is a wall end passed on the left).

One waypoint lies on the path past the obstacles (2 turn radii + the orbit or the
detection range beyond them, where the way back to the path is clear); the flight ends
``after_passed_s`` after the brain sequences it, or at a cap of three times the
straight-line flight time (+ 60 s): short flights, so a sweep is fast.

The detection range is ``detection_range_ratio`` x the envelope's minimum
(:class:`companion.envelope.Envelope`: the largest cylinder's, or the wall's) with the
encounter's V, roll limit and rates, when the sweep gives the ratio.

The row: the drawn parameters, the summary.json fields (:func:`sitl.report.summary`),
the outcome (avoided, collided, error, timeout) and the envelope's verdict. The verdict
is :func:`companion.envelope.check` restricted to the checks that apply to an
in-process flight: the link-latency check (c) does not (there is no link in process),
and the horizon checks (a) apply only to the camera. ``envelope_warnings`` keeps all.
"""

from __future__ import annotations

import copy
import json
import math
import time
import traceback

import numpy as np

from companion import config as cfg
from companion import envelope
from companion import guidance as gd
from sitl.sweep.spec import ENCOUNTER_COLUMNS, SweepSpec

SUMMARY_COLUMNS = ["mission_complete", "collided", "min_clearance_m", "waypoints_reached", "waypoints_total",
                   "sim_time_s", "wall_time_s", "law", "sensor"]
"""summary.json fields in a row (time_in_mode_s is flattened to time_<mode>_s)."""
ENVELOPE_COLUMNS = ["envelope_inside", "envelope_kinds", "envelope_warnings", "detection_range_m",
                    "min_detection_range_m", "range_margin_m", "orbit_roll_margin_deg", "capture_out_of_view_s",
                    "target_lost_s"]
MODES = ("waypoint", "avoid_cylinder", "follow_wall", "orbit")


class EncounterTimeout(Exception):
    """The encounter took longer than the sweep's timeout_s of wall time."""


def _rng(spec: SweepSpec, row_id: int) -> np.random.Generator:
    return np.random.default_rng([spec.seed, row_id])


def draw(spec: SweepSpec, row_id: int) -> tuple[dict, dict, np.random.Generator]:
    """(encounter values, parameter values, the generator for what follows), drawn in
    a fixed order from (seed, row_id) alone."""
    rng = _rng(spec, row_id)
    enc = {}
    for name in ENCOUNTER_COLUMNS:
        dist = getattr(spec.encounter, name)
        enc[name] = None if dist is None else dist.draw(rng)
    params = {path: dist.draw(rng) for path, dist in spec.parameters.items()}
    return enc, params, rng


def _set(data: dict, dotted: str, value: object) -> None:
    cfg._apply_overrides(data, {dotted: value})


def build(spec: SweepSpec, base: dict, row_id: int) -> tuple[dict, dict]:
    """(row parameters, mission YAML data) of encounter ``row_id``. Raises ConfigError."""
    enc, params, rng = draw(spec, row_id)
    data = copy.deepcopy(base)
    data.pop("world", None)
    for path, value in params.items():
        _set(data, path, value)
    _set(data, "sensor.seed", int(rng.integers(0, 2**32)))
    _set(data, "sim.after_mission_s", spec.encounter.after_passed_s)
    _set(data, "vehicle.initial", {"position_ne_m": [0.0, 0.0], "heading_deg": 0.0})
    data["mission"] = dict(data.get("mission") or {}, waypoints_ne_m=[[1000.0, 0.0]])
    where = f"encounter {row_id}"
    vehicle_side = cfg.parse_config(data, where)  # V, roll limit, rates: what the envelope needs
    env = envelope.Envelope.from_config(vehicle_side)
    v = vehicle_side.vehicle.airspeed_m_s
    geometry, radius = enc["geometry"], float(enc["radius_m"])
    if geometry == "wall":
        needed = env.min_detection_range_wall_m()
        enc["radius_m"] = enc["offset_ratio"] = enc["field_count"] = None
    else:
        needed = env.min_detection_range_cylinder_m(radius)
    if enc["detection_range_ratio"] is not None:
        r_det = enc["detection_range_ratio"] * needed
        _set(data, "sensor.detection_range_m", r_det)
    else:
        r_det = vehicle_side.sensor.detection_range_m
        enc["detection_range_ratio"] = r_det / needed
    lead = v * spec.encounter.lead_s + r_det
    r_t = env.turn_radius_m
    if geometry == "wall":
        obstacles, far = _wall(enc, lead)
        beyond = far + 2.0 * r_t + r_det
    else:
        if geometry == "field":
            centres = _field(enc, radius, lead + radius, rng)
            enc["field_count"] = len(centres)
        else:
            enc["offset_ratio"] = 0.0 if geometry == "head_on" else enc["offset_ratio"]
            centres = [(lead + radius, enc["offset_ratio"] * radius)]
        obstacles = [{"type": "cylinder", "center_ne_m": list(c), "radius_m": radius} for c in centres]
        orbit = radius / max(math.cos(math.radians(vehicle_side.guidance.eta_d_cylinder_deg)), 1e-3)
        beyond = max(c[0] for c in centres) + orbit + 2.0 * r_t + radius
    if geometry != "field":
        enc["field_count"] = enc["field_length_m"] = enc["field_width_m"] = enc["field_gap_m"] = None
    if geometry != "wall":
        enc["wall_angle_deg"] = enc["wall_end_m"] = enc["wall_length_m"] = None
    for ob in obstacles:
        ob["height_m"] = 10.0 * vehicle_side.vehicle.altitude_m
    data["world"] = {"obstacles": obstacles}
    data["mission"]["waypoints_ne_m"] = [[beyond, 0.0]]
    straight_s = beyond / v + (enc["wall_length_m"] or 0.0) / v
    _set(data, "sim.duration_s", min(3.0 * straight_s + 60.0, cfg.MAX_DURATION_S))
    data["scenario"] = f"{spec.name} #{row_id}"
    cfg.parse_config(data, where)
    return enc | params, data


def _field(enc: dict, radius: float, start_m: float, rng: np.random.Generator) -> list[tuple[float, float]]:
    spacing = 2.0 * radius + enc["field_gap_m"]
    out: list[tuple[float, float]] = []
    for _ in range(enc["field_count"]):
        for _attempt in range(100):
            c = (start_m + rng.uniform(0.0, enc["field_length_m"]),
                 rng.uniform(-0.5, 0.5) * enc["field_width_m"])
            if all(math.hypot(c[0] - o[0], c[1] - o[1]) >= spacing for o in out):
                out.append(c)
                break
    return out


def _wall(enc: dict, distance_m: float) -> tuple[list[dict], float]:
    """The wall (module docstring) and the northmost north coordinate it reaches."""
    theta = math.radians(enc["wall_angle_deg"])
    cross = distance_m / math.sin(theta)  # where the wall's line meets the path
    u = (math.cos(theta), math.sin(theta))  # along the wall, toward the east (right of the path)
    a = (cross - enc["wall_length_m"] * u[0], -enc["wall_length_m"] * u[1])
    b = (cross + enc["wall_end_m"] * u[0], enc["wall_end_m"] * u[1])
    return [{"type": "wall", "points_ne_m": [list(a), list(b)]}], max(a[0], b[0], cross)


def warning_kind(text: str) -> str:
    """Which of companion.envelope.check's checks a warning comes from: range, orbit,
    bend, gain, horizon, transient or link (by its wording there)."""
    if text.startswith("link:"):
        return "link"
    if "horizon" in text:
        return "horizon"
    if "capturing the edge" in text:
        return "transient"
    if "detection range" in text:
        return "range"
    if "orbit" in text:
        return "orbit"
    if "tightest bend" in text:
        return "bend"
    return "gain"


def verdict(config: cfg.MissionConfig, warnings: list[str]) -> dict:
    """The envelope's verdict and margins for an in-process flight (module docstring)."""
    env = envelope.Envelope.from_config(config)
    kinds = [warning_kind(w) for w in warnings]
    ignored = {"link"} | (set() if config.sensor.kind == "vision" else {"horizon"})
    cylinders = [ob for ob in config.world.obstacles if isinstance(ob, cfg.Cylinder)]
    if cylinders:
        needed = max(env.min_detection_range_cylinder_m(c.radius_m) for c in cylinders)
        orbit_roll = max(abs(gd.orbit_roll_rad(c.radius_m, config.guidance.eta_d_cylinder_rad,
                                               env.airspeed_m_s)) for c in cylinders)
        roll_margin = math.degrees(env.roll_limit_rad - orbit_roll)
    else:
        needed, roll_margin = env.min_detection_range_wall_m(), math.nan
    out_of_view = math.nan
    if config.guidance.law == "sliding":
        out_of_view = envelope.transient_for(config, wall=not cylinders).out_of_view_s
    r_det = config.sensor.detection_range_m
    return {
        "envelope_inside": not any(k not in ignored for k in kinds),
        "envelope_kinds": ",".join(sorted(set(kinds))),
        "envelope_warnings": json.dumps(warnings),
        "detection_range_m": r_det,
        "min_detection_range_m": needed,
        "range_margin_m": r_det - needed,
        "orbit_roll_margin_deg": roll_margin,
        "capture_out_of_view_s": out_of_view,
        "target_lost_s": config.navigation.target_lost_s,
    }


def fly(spec: SweepSpec, base: dict, row_id: int) -> dict:
    """Build and fly encounter ``row_id``; always a row (an error or a timeout too)."""
    from sitl import report, sim

    row: dict = {"row_id": row_id, "outcome": "error", "error": None}
    t0 = time.perf_counter()
    try:
        enc, params, _ = draw(spec, row_id)
        row |= enc | params  # as drawn, so that an error row says what it was drawn with
        params, data = build(spec, base, row_id)
        row |= params  # as flown
        config = cfg.parse_config(data, f"encounter {row_id}")
        row["sensor_seed"] = config.sensor.seed
        world = sim.World.from_config(config.world, config.vehicle.altitude_m)
        sensor = sim.make_sensor(config, world)
        deadline = t0 + spec.timeout_s

        def watchdog(t, truth, output):
            if time.perf_counter() > deadline:
                raise EncounterTimeout(f"timed out: over {spec.timeout_s:g} s of wall time at {t:.1f} s of flight")

        result = sim.run(config, sensor=sensor, on_control=watchdog)
        s = report.summary(result)
        row |= {k: s[k] for k in SUMMARY_COLUMNS}
        row |= {f"time_{m}_s": s["time_in_mode_s"].get(m, 0.0) for m in MODES}
        row |= verdict(config, s["envelope_warnings"])
        row["outcome"] = "collided" if s["collided"] else "avoided"
    except EncounterTimeout as err:
        row |= {"outcome": "timeout", "error": str(err)}
    except cfg.ConfigError as err:
        row["error"] = f"ConfigError: {err}"
    except Exception as err:  # noqa: BLE001 - any failure of one encounter is its row, never a lost sweep
        row["error"] = f"{type(err).__name__}: {err}\n" + "".join(traceback.format_exc(limit=-3))
    row["wall_time_s"] = time.perf_counter() - t0
    return row


def fly_chunk(spec: SweepSpec, base: dict, row_ids: list[int]) -> list[dict]:
    """The Dask task: fly these encounters one after the other."""
    if spec.parameters.get("sensor.kind") is not None or base.get("sensor", {}).get("kind") == "vision":
        import cv2

        cv2.setNumThreads(1)  # one core per worker; OpenCV's own pool only contends
    return [fly(spec, base, i) for i in row_ids]
