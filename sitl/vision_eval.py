"""Accuracy of the vision sensor against truth, on randomised frames.

Truth is the geometric sensor with no noise and no dropouts (sitl.sensors), the same
geometry the paper's simulations used; the frames come from the renderer
(sitl.camera) and go through the companion's vision pipeline with a fresh tracker per
frame, so every figure is a single-frame figure.

A scene: the aircraft at the origin at the configured altitude, random heading, roll
uniform in +-``max_roll_deg``, pitch uniform in +-``max_pitch_deg``; 1 to 4 obstacles,
each a cylinder (radius 1-20 m) or a straight wall (10-150 m long, any orientation),
at bearings within +-50 deg and nearest-surface ranges up to the detection range,
taller than the flight altitude; with probability ``p_low`` one extra obstacle lower
than the flight altitude (rendered, flown over: it must not be reported). Extents are
kept 1.5 deg apart at the horizon (with the renderer's visibility), so that each truth
obstacle has one visible image; image effects are drawn per scene from
:data:`EFFECTS` (the noise from one bank per profile for the whole evaluation, read at
each frame's own random offset, as a flight reads its camera's one bank).
Obstacle-free scenes have only sky, ground and the horizon.

Scoring: a vision obstacle matches the truth obstacle its extent overlaps most.

* Edge error: for each truth edge not clipped by the field of view, inside the image
  by ``edge_margin_px`` at the horizon, matched by an unclipped vision edge.
* Wall orientation error: psi - psi_w of matched walls the vision called walls, mod pi.
* Recall: truth obstacles wider than 4 px in the image (along the horizon) and inside
  the detection range that some vision obstacle overlaps.
* False obstacles: vision obstacles overlapping no truth obstacle; a frame with one is
  a frame with a false obstacle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np

from companion import config as cfg
from companion.guidance import wrap_half_pi
from companion.vision import CameraModel, VisionPipeline
from sitl.camera import CameraPose, Renderer
from sitl.dynamics import AircraftState
from sitl.sensors import GeometricSensor
from sitl.world import World

EFFECTS: tuple[dict[str, float], ...] = (
    {},
    {"noise_sigma": 2.0, "exposure_gain": 0.8},
    {"noise_sigma": 3.0, "blur_px": 0.7, "exposure_gain": 1.2, "exposure_jitter": 0.1},
    {"noise_sigma": 1.5, "blur_px": 0.5, "exposure_gain": 0.7},
)
"""Image-effect profiles (companion.config.Camera fields) scenes are rendered with."""
SEPARATION_DEG = 1.5
EDGE_MARGIN_PX = 8.0
MIN_WIDTH_PX = 4.0


@dataclass
class AccuracyResult:
    frames: int = 0
    edge_errors_rad: list[float] = field(default_factory=list)
    wall_edge_errors_rad: list[float] = field(default_factory=list)
    wall_heading_errors_rad: list[float] = field(default_factory=list)
    walls_matched: int = 0
    walls_with_heading: int = 0
    kind_total: int = 0
    kind_correct: int = 0
    kind_undecided: int = 0
    """Matched obstacles whose frame showed too little outline (reported as cylinders)."""
    kind_wrong_decided: int = 0
    """Matched obstacles the outline classified, wrongly."""
    recall_total: int = 0
    recall_found: int = 0
    false_frames: int = 0
    false_obstacles: int = 0
    empty_frames: int = 0
    empty_false_frames: int = 0
    empty_false_obstacles: int = 0
    no_measurement_frames: int = 0
    beyond_frames: int = 0
    """Frames reporting an obstacle whose nearest point is beyond 1.1 r_det (textured scene)."""
    terrain_frames: int = 0
    """Frames with a treeline or hills on the horizon."""
    terrain_false_frames: int = 0
    """Of those, frames with a false obstacle (one on the terrain, or anywhere)."""
    far_frames: int = 0
    """Frames with an obstacle drawn beyond 1.1 r_det."""
    statuses: dict[str, int] = field(default_factory=dict)
    """Frames by the pipeline's status (companion.vision.pipeline), when it reports one."""
    misses: list[dict[str, Any]] = field(default_factory=list)
    """Recall misses, one per truth obstacle counted for recall and not found (a refused
    frame's such obstacles too, with its status): the truth (kind, bearings, nearest
    range) and what re-renders the frame (its scene, camera, pose and render seed)."""

    def summary(self) -> dict[str, Any]:
        e = np.degrees(np.abs(self.edge_errors_rad)) if self.edge_errors_rad else np.array([np.nan])
        we = np.degrees(np.abs(self.wall_edge_errors_rad)) if self.wall_edge_errors_rad else np.array([np.nan])
        wh = np.degrees(np.abs(self.wall_heading_errors_rad)) if self.wall_heading_errors_rad else np.array([np.nan])
        return {
            "frames": self.frames,
            "cylinder_edges": len(self.edge_errors_rad),
            "cylinder_edge_median_deg": float(np.median(e)),
            "cylinder_edge_p95_deg": float(np.percentile(e, 95)),
            "cylinder_edge_max_deg": float(np.max(e)),
            "wall_edges": len(self.wall_edge_errors_rad),
            "wall_edge_median_deg": float(np.median(we)),
            "wall_edge_p95_deg": float(np.percentile(we, 95)),
            "walls_matched": self.walls_matched,
            "walls_with_heading": self.walls_with_heading,
            "wall_heading_median_deg": float(np.median(wh)),
            "wall_heading_p95_deg": float(np.percentile(wh, 95)),
            "kind_accuracy": self.kind_correct / max(1, self.kind_total),
            "kind_undecided_fraction": self.kind_undecided / max(1, self.kind_total),
            "kind_wrong_when_decided": self.kind_wrong_decided / max(1, self.kind_total - self.kind_undecided),
            "recall": self.recall_found / max(1, self.recall_total),
            "recall_total": self.recall_total,
            "false_obstacle_frame_rate": self.false_frames / max(1, self.frames),
            "empty_frames": self.empty_frames,
            "empty_false_frame_rate": self.empty_false_frames / max(1, self.empty_frames),
            "no_measurement_frames": self.no_measurement_frames,
            "phantoms_per_frame": self.false_obstacles / max(1, self.frames + self.empty_frames),
            "empty_phantoms_per_frame": self.empty_false_obstacles / max(1, self.empty_frames),
            "obstacle_phantoms_per_frame": (self.false_obstacles - self.empty_false_obstacles) / max(1, self.frames),
            "beyond_frames": self.beyond_frames,
            "far_frames": self.far_frames,
            "terrain_frames": self.terrain_frames,
            "terrain_false_frames": self.terrain_false_frames,
            "beyond_or_terrain_frame_rate": (self.beyond_frames + self.terrain_false_frames)
            / max(1, self.frames + self.empty_frames),
            "statuses": dict(self.statuses),
        }


def _random_obstacle(rng: np.random.Generator, r_det: float, alt: float, low: bool) -> dict:
    """One obstacle whose nearest surface is within ``r_det`` (8-15 m at the least)."""
    height = float(rng.uniform(5.0, alt - 5.0)) if low else float(rng.uniform(alt + 10.0, alt + 100.0))
    bearing = rng.uniform(-math.radians(50.0), math.radians(50.0))
    if rng.random() < 0.7:
        radius = float(rng.uniform(1.0, 20.0))
        rng_surface = float(rng.uniform(8.0, r_det))
        rho = rng_surface + radius
        return {"type": "cylinder", "center_ne_m": [rho * math.cos(bearing), rho * math.sin(bearing)],
                "radius_m": radius, "height_m": height}
    dist = float(rng.uniform(15.0, r_det))
    p = np.array([dist * math.cos(bearing), dist * math.sin(bearing)])
    direction = rng.uniform(0.0, math.pi)
    d = np.array([math.cos(direction), math.sin(direction)])
    length = float(rng.uniform(10.0, 150.0))
    s0 = float(rng.uniform(-length, 0.0))
    a, b = p + s0 * d, p + (s0 + length) * d
    if min(np.hypot(*a), np.hypot(*b), _segment_distance(a, b)) < 8.0:
        a, b = p, p + length * d
    return {"type": "wall", "points_ne_m": [a.tolist(), b.tolist()], "height_m": height}


def _segment_distance(a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    t = float(np.clip(-(a @ d) / (d @ d), 0.0, 1.0))
    return float(np.hypot(*(a + t * d)))


TRUTH_FOV_DEG = 170.0
"""Field of view of the truth sensor: wider than any rolled image, so nothing the camera
can see is missing from truth; the image border is scored in pixels instead."""


def truth_sensor_config(config: cfg.MissionConfig) -> cfg.Sensor:
    return config.sensor.model_copy(update={"fov_deg": TRUTH_FOV_DEG, "bearing_noise_deg": 0.0,
                                            "dropout_probability": 0.0})


def _extents(config: cfg.MissionConfig, world_cfg: cfg.World, heading: float):
    """Truth observations of every obstacle, collidable or not (the low ones too)."""
    everything = World.from_config(world_cfg, None)
    sensor = GeometricSensor(truth_sensor_config(config), everything)
    m = sensor.measure(0.0, AircraftState(0.0, 0.0, heading, 0.0))
    assert m is not None, "the truth sensor has no dropout"
    return m.obstacles


def random_scene(rng: np.random.Generator, config: cfg.MissionConfig, p_low: float = 0.2,
                 n_obstacles: int | None = None, max_range_m: float | None = None) -> tuple[cfg.World, float]:
    """A world and a heading whose obstacles' extents are SEPARATION_DEG apart, their
    nearest surfaces within ``max_range_m`` (default: the detection range)."""
    r_det, alt = config.sensor.detection_range_m, config.vehicle.altitude_m
    reach = r_det if max_range_m is None else max_range_m
    seen_cfg = config if max_range_m is None else _reaching(config, reach)
    sep = math.radians(SEPARATION_DEG)
    for _ in range(200):
        n = int(rng.integers(1, 5)) if n_obstacles is None else n_obstacles
        obs = [_random_obstacle(rng, reach, alt, False) for _ in range(n)]
        if n_obstacles is None and rng.random() < p_low:
            obs.append(_random_obstacle(rng, reach, alt, True))
        heading = 0.0
        world_cfg = cfg.World.model_validate({"obstacles": obs})
        ext = sorted(_extents(seen_cfg, world_cfg, heading), key=lambda o: o.left_bearing_rad)
        if len(ext) != len(obs):
            continue  # one is wholly behind: draw again
        if all(b.left_bearing_rad - a.right_bearing_rad >= sep for a, b in pairwise(ext)):
            return world_cfg, heading
    raise RuntimeError("could not place separated obstacles in 200 tries")


def _reaching(config: cfg.MissionConfig, range_m: float) -> cfg.MissionConfig:
    """The configuration with a geometric detection range reaching ``range_m`` (+ 50 %, so
    that walls are whole)."""
    return config.model_copy(update={"sensor": config.sensor.model_copy(update={"detection_range_m": 1.5 * range_m
                                                                                 + 200.0})})


def nearest_range_m(obstacle: dict) -> float:
    """Horizontal distance from the origin to an obstacle's nearest point, m."""
    if obstacle["type"] == "cylinder":
        return float(np.hypot(*obstacle["center_ne_m"])) - float(obstacle["radius_m"])
    pts = [np.asarray(p, dtype=np.float64) for p in obstacle["points_ne_m"]]
    return min(_segment_distance(a, b) for a, b in pairwise(pts))


TEXTURED_MAX_RANGE_M = 300.0
"""Textured scenes place obstacles up to this range (every one is drawn; those beyond the
detection range must be tracked, not reported)."""
TEXTURED_MIN_RANGE_M = 10.0


def textured_camera(rng: np.random.Generator, camera_cfg: cfg.Camera) -> cfg.Camera:
    """A random textured look: scenery seed, sun, clouds, haze and, in half the scenes, a
    treeline or hills on the horizon below the flight altitude (0.3-1.5 km away, 10-40 m
    high, hills 10-25 m: their highest crests stay below a 50 m flight altitude)."""
    horizon = ("none", "none", "treeline", "hills")[int(rng.integers(4))]
    return camera_cfg.model_copy(update={
        "scene": "textured",
        # Two sceneries and two cloud covers: the renderer caches that many textures.
        "scenery_seed": int(rng.integers(2)),
        "sun_azimuth_deg": float(rng.uniform(0.0, 360.0)),
        "sun_elevation_deg": float(rng.uniform(15.0, 70.0)),
        "cloud_cover": (0.25, 0.6)[int(rng.integers(2))],
        "visibility_m": float(rng.uniform(2000.0, 20000.0)),
        "horizon": horizon,
        "horizon_distance_m": float(rng.uniform(300.0, 1500.0)),
        "horizon_height_m": float(rng.uniform(10.0, 40.0 if horizon == "treeline" else 25.0)),
    })


def _horizon_px(camera: CameraModel, eta: float, roll: float, pitch: float) -> tuple[float, float]:
    u, v = camera.bearing_to_pixel(np.array([eta]), np.array([0.0]), roll, pitch)
    return float(u[0]), float(v[0])


def _inside(camera: CameraModel, u: float, v: float, margin: float) -> bool:
    return margin <= u <= camera.width_px - 1 - margin and margin <= v <= camera.height_px - 1 - margin


def _visible_width_px(camera: CameraModel, left: float, right: float, roll: float, pitch: float) -> float:
    """Pixel length along the horizon of the part of [left, right] inside the image."""
    etas = np.linspace(left, right, 64)
    u, v = camera.bearing_to_pixel(etas, np.zeros_like(etas), roll, pitch)
    ok = (u >= 0) & (u <= camera.width_px - 1) & (v >= 0) & (v <= camera.height_px - 1)
    if ok.sum() < 2:
        return 0.0
    uu, vv = u[ok], v[ok]
    return float(np.sum(np.hypot(np.diff(uu), np.diff(vv))))


def evaluate(config: cfg.MissionConfig, frames: int, empty_frames: int, seed: int = 1,
             max_roll_deg: float = 45.0, max_pitch_deg: float = 10.0, roll_error_deg: float = 0.0,
             pitch_error_deg: float = 0.0, scene: str = "flat") -> AccuracyResult:
    """Render, measure and score ``frames`` obstacle scenes and ``empty_frames`` empty ones.

    Attitude error: each frame is rendered at the true attitude and measured with the
    roll and pitch given to the pipeline off by ``roll_error_deg`` and
    ``pitch_error_deg``, each with a random sign per frame (drawn apart from the scenes,
    so every error sees the same scenes). Truth is scored at the true attitude.

    ``scene``: ``flat`` (obstacles within the detection range, the pipeline without
    ranging, as the flat renderer cuts the world at r_det) or ``textured`` (obstacles
    from TEXTURED_MIN_RANGE_M to TEXTURED_MAX_RANGE_M, a random look per scene from
    :func:`textured_camera`, and the pipeline given the height and r_det, so that it
    ranges what it sees and reports only what is within r_det). Truth is the geometric
    sensor at r_det either way; an obstacle reported where truth has none beyond 1.1
    r_det counts in ``beyond_frames``, one between r_det and 1.1 r_det is tolerated.
    """
    if scene not in ("flat", "textured"):
        raise ValueError(f"scene must be flat or textured, got {scene!r}")
    textured = scene == "textured"
    rng = np.random.default_rng(seed)
    sign_rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    roll_error, pitch_error = math.radians(roll_error_deg), math.radians(pitch_error_deg)
    camera = CameraModel.from_config(config.camera, config.sensor)
    r_det = config.sensor.detection_range_m
    pipeline = VisionPipeline(camera, checks=config.vision, detection_range_m=r_det) if textured else \
        VisionPipeline(camera)
    truth_sensor_cfg = truth_sensor_config(config)
    noise_sensor_cfg = config.sensor.model_copy(update={"seed": seed})
    res = AccuracyResult()
    alt = config.vehicle.altitude_m
    for k in range(frames + empty_frames):
        empty = k >= frames
        if empty:
            world_cfg, heading = cfg.World(obstacles=[]), float(rng.uniform(-math.pi, math.pi))
        else:
            world_cfg, heading = random_scene(rng, config, max_range_m=TEXTURED_MAX_RANGE_M if textured else None)
        effects = EFFECTS[int(rng.integers(len(EFFECTS)))]
        camera_cfg = config.camera.model_copy(update=effects)
        if textured:
            camera_cfg = textured_camera(rng, camera_cfg)
        roll = math.radians(float(rng.uniform(-max_roll_deg, max_roll_deg)))
        pitch = math.radians(float(rng.uniform(-max_pitch_deg, max_pitch_deg)))
        north = east = 0.0
        scene_cfg = world_cfg
        if textured:  # anywhere over the ground, on any heading (the scene turned with it)
            h = float(rng.uniform(-math.pi, math.pi))
            north, east = (float(x) for x in rng.uniform(-2000.0, 2000.0, 2))
            scene_cfg = moved_scene(world_cfg, h - heading, north, east)
            heading = h
        world = World.from_config(scene_cfg, alt)
        # One noise bank per image-effect profile for the whole evaluation (sensor seed =
        # ``seed``), read at a random offset per frame, as a flight reads its one bank
        # (sitl.camera); the offset and the exposure change come from the frame's own rng.
        renderer = Renderer(camera_cfg, noise_sensor_cfg, world)
        image = renderer.render(CameraPose(north, east, alt, heading, roll, pitch), np.random.default_rng(k))
        truth = GeometricSensor(truth_sensor_cfg, world).measure(0.0, AircraftState(north, east, heading, roll))
        assert truth is not None, "the truth sensor has no dropout"
        pipeline.tracker.reset()
        signs = sign_rng.choice((-1.0, 1.0), size=2)
        given_roll, given_pitch = roll + signs[0] * roll_error, pitch + signs[1] * pitch_error
        if textured:
            seen = pipeline.process(image, 0.0, given_roll, given_pitch, heading, alt)
        else:
            seen = pipeline.process(image, 0.0, given_roll, given_pitch)
        res.frames += not empty
        res.empty_frames += empty
        terrain = textured and camera_cfg.horizon != "none"
        res.terrain_frames += terrain
        far = _far_extents(config, world_cfg, 0.0, 1.1 * r_det) if textured else []
        res.far_frames += bool(far)
        status = getattr(pipeline, "last_status", None)
        if status is not None:
            key = status.kind.name
            res.statuses[key] = res.statuses.get(key, 0) + 1
        missed: list = []
        if seen is None:
            res.no_measurement_frames += 1
            if not empty:
                missed = [t for t in truth.obstacles if _visible_width_px(
                    camera, t.left_bearing_rad, t.right_bearing_rad, roll, pitch) > MIN_WIDTH_PX]
        else:
            overlay = pipeline.last_overlay
            assert overlay is not None and overlay.detections is not None, "a measurement comes with its detections"
            evidence = {(d.left_bearing_rad, d.right_bearing_rad): d.kind_evidence
                        for d in overlay.detections.detections}
            near = _far_extents(config, world_cfg, 0.0, r_det) if textured else []  # everything beyond r_det
            unmatched = _score(res, camera, truth.obstacles, seen.obstacles, roll, pitch, empty, evidence, near,
                               missed)
            if textured:
                res.beyond_frames += any(_overlap(f, s) >= 0.0 for s in unmatched for f in far)
                phantoms = [s for s in unmatched if not any(_overlap(f, s) >= 0.0 for f in near)]
                res.terrain_false_frames += terrain and bool(phantoms)
        res.misses += [{
            "frame": k, "status": None if status is None else status.kind.name, "kind": t.kind.name,
            "left_deg": math.degrees(t.left_bearing_rad), "right_deg": math.degrees(t.right_bearing_rad),
            "range_m": nearest_range_m(world_cfg.obstacles[t.track_id].model_dump()),
            "pose": [north, east, alt, heading, roll, pitch], "render_seed": k,
            "world": scene_cfg.model_dump(), "camera": camera_cfg.model_dump()} for t in missed]
    return res


def moved_scene(world_cfg: cfg.World, heading_rad: float, north_m: float, east_m: float) -> cfg.World:
    """The scene turned by ``heading_rad`` about the origin and moved by (north, east): the
    same view for an aircraft there on that heading, over another piece of ground."""
    c, s_ = math.cos(heading_rad), math.sin(heading_rad)

    def move(p: list[float]) -> list[float]:
        return [north_m + c * p[0] - s_ * p[1], east_m + s_ * p[0] + c * p[1]]

    out = []
    for o in world_cfg.obstacles:
        d = o.model_dump()
        if d["type"] == "cylinder":
            d["center_ne_m"] = move(d["center_ne_m"])
        else:
            d["points_ne_m"] = [move(p) for p in d["points_ne_m"]]
        out.append(d)
    return cfg.World.model_validate({"obstacles": out})


def _far_extents(config: cfg.MissionConfig, world_cfg: cfg.World, heading: float, beyond_m: float) -> list:
    """Truth extents (whole, any range) of the obstacles whose nearest point is beyond ``beyond_m``."""
    far = [o for o in world_cfg.obstacles if nearest_range_m(o.model_dump()) > beyond_m]
    if not far:
        return []
    return list(_extents(_reaching(config, TEXTURED_MAX_RANGE_M), cfg.World(obstacles=far), heading))


def _overlap(a, b) -> float:
    return min(a.right_bearing_rad, b.right_bearing_rad) - max(a.left_bearing_rad, b.left_bearing_rad)


def _score(res: AccuracyResult, camera: CameraModel, truth, seen, roll: float, pitch: float, empty: bool,
           evidence: dict, real_beyond: Sequence = (), missed: list | None = None) -> list:
    """Score one frame into ``res``; the vision obstacles that matched no truth obstacle.
    Those overlapping an obstacle of ``real_beyond`` (truth beyond r_det) are not false.
    The truth obstacles counted for recall and not found are appended to ``missed``."""
    from companion.messages import ObstacleKind

    missed = [] if missed is None else missed
    matched_seen = set()
    for t in truth:
        best = max(seen, key=lambda s: _overlap(t, s), default=None)
        found = best is not None and _overlap(t, best) >= 0.0
        if found:
            matched_seen.add(id(best))
        if _visible_width_px(camera, t.left_bearing_rad, t.right_bearing_rad, roll, pitch) > MIN_WIDTH_PX:
            res.recall_total += 1
            res.recall_found += found
            if not found:
                missed.append(t)
        if best is None or not found:
            continue
        res.kind_total += 1
        res.kind_correct += best.kind is t.kind
        decided = evidence.get((best.left_bearing_rad, best.right_bearing_rad)) is not None
        res.kind_undecided += not decided
        res.kind_wrong_decided += decided and best.kind is not t.kind
        errors = res.edge_errors_rad if t.kind is ObstacleKind.CYLINDER else res.wall_edge_errors_rad
        for eta_t, clip_t, eta_v, clip_v in (
            (t.left_bearing_rad, t.left_clipped, best.left_bearing_rad, best.left_clipped),
            (t.right_bearing_rad, t.right_clipped, best.right_bearing_rad, best.right_clipped),
        ):
            if clip_t or clip_v:
                continue
            if _inside(camera, *_horizon_px(camera, eta_t, roll, pitch), EDGE_MARGIN_PX):
                errors.append(eta_v - eta_t)
        if t.kind is ObstacleKind.WALL:
            res.walls_matched += 1
            if (best.kind is ObstacleKind.WALL and best.wall_relative_heading_rad is not None
                    and t.wall_relative_heading_rad is not None):
                res.walls_with_heading += 1
                res.wall_heading_errors_rad.append(
                    wrap_half_pi(best.wall_relative_heading_rad - t.wall_relative_heading_rad))
    unmatched = [s for s in seen if id(s) not in matched_seen]
    false = sum(1 for s in unmatched if not any(_overlap(f, s) >= 0.0 for f in real_beyond))
    res.false_obstacles += false
    if empty:
        res.empty_false_frames += false > 0
        res.empty_false_obstacles += false
    else:
        res.false_frames += false > 0
    return unmatched
