"""Accuracy of ranging from pixels against truth: the foot over flat ground
(:func:`evaluate_ranges`, single frames) and, without the foot, motion parallax and time
to contact over short flights (:func:`evaluate_motion_ranges`).

A scene: the aircraft at the origin at ``altitude_m``, heading 0, roll uniform in
+-``max_roll_deg``, pitch in +-``max_pitch_deg``; one obstacle, a cylinder (radius
2-15 m) or a straight wall (20-150 m long, any orientation), taller than the flight,
its nearest point at a range uniform in [``min_range_m``, ``max_range_m``] and at a
bearing within +-35 deg; image effects from :data:`sitl.vision_eval.EFFECTS`. The frame
goes through the companion's pipeline (a fresh tracker each frame: single-frame
figures) with the true height and no detection-range policy.

Scored: the obstacle the pipeline reports over the truth's centre bearing, its
``range_m`` against the true nearest range (cylinder: rho - R; wall: the nearest point
of the wall inside the pipeline's extent, which is where its foot is measured). A frame
whose foot the geometry puts outside the image (below its usable part) is counted as
"foot out of view", apart from the frames where it is in view and no range was given
("missed").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion import config as cfg
from companion.guidance import wrap_pi
from companion.vision import CameraModel, Tracker, VisionPipeline
from sitl.camera import CameraPose, Renderer
from sitl.vision_eval import EFFECTS, moved_scene, textured_camera
from sitl.world import World


@dataclass
class RangeResult:
    frames: int = 0
    foot_out_of_view: int = 0
    no_measurement: int = 0
    missed: int = 0
    relative_errors: list[float] = field(default_factory=list)
    normalised_errors: list[float] = field(default_factory=list)
    """(measured - truth) / sigma."""

    def summary(self) -> dict[str, float]:
        e = np.abs(self.relative_errors) if self.relative_errors else np.array([np.nan])
        z = np.abs(self.normalised_errors) if self.normalised_errors else np.array([np.nan])
        in_view = self.frames - self.foot_out_of_view
        return {
            "frames": self.frames,
            "foot_in_view": in_view,
            "ranged": len(self.relative_errors),
            "ranged_fraction_in_view": len(self.relative_errors) / max(1, in_view),
            "no_measurement": self.no_measurement,
            "relative_error_median": float(np.median(e)),
            "relative_error_p95": float(np.percentile(e, 95)),
            "within_2_sigma": float(np.mean(z <= 2.0)),
        }


def _nearest_on_segment(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    t = float(np.clip(-(a @ d) / (d @ d), 0.0, 1.0))
    return a + t * d


def _foot_in_view(camera: CameraModel, point_ne: np.ndarray, alt: float, roll: float, pitch: float,
                  margin_px: float) -> bool:
    eta = math.atan2(point_ne[1], point_ne[0])
    el = -math.atan2(alt, float(np.hypot(*point_ne)))
    u, v = camera.bearing_to_pixel(np.array([eta]), np.array([el]), roll, pitch)
    return bool(margin_px <= u[0] <= camera.width_px - 1 - margin_px and
                margin_px <= v[0] <= camera.height_px - 1 - margin_px)


def evaluate_ranges(config: cfg.MissionConfig, frames: int, seed: int = 1, altitude_m: float = 50.0,
                    min_range_m: float = 20.0, max_range_m: float = 150.0, max_roll_deg: float = 30.0,
                    max_pitch_deg: float = 10.0, detector_only: bool = False) -> RangeResult:
    """Render and score ``frames`` scenes (module docstring). ``detector_only``: measure
    with the detector at the true attitude, without the pipeline's horizon check and
    tracker (isolates the ranging from the attitude check, which refuses many textured
    frames).

    Textured scenes (``config.camera.scene``) get a random look per frame
    (:func:`sitl.vision_eval.textured_camera`: sun, clouds, haze, a treeline or hills in
    half of them) and are flown anywhere over the ground on any heading (the scene turned
    with the aircraft), drawn apart from the scenes so the obstacles are those of flat."""
    rng = np.random.default_rng(seed)
    look_rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    textured = config.camera.scene == "textured"
    camera = CameraModel.from_config(config.camera, config.sensor)
    pipeline = VisionPipeline(camera, checks=config.vision)
    sensor_cfg = config.sensor.model_copy(update={"detection_range_m": 2.0 * max_range_m + 200.0})
    res = RangeResult()
    for k in range(frames):
        bearing = float(rng.uniform(-math.radians(35.0), math.radians(35.0)))
        near = float(rng.uniform(min_range_m, max_range_m))
        height = float(rng.uniform(altitude_m + 20.0, altitude_m + 100.0))
        u = np.array([math.cos(bearing), math.sin(bearing)])
        if rng.random() < 0.6:
            radius = float(rng.uniform(2.0, 15.0))
            centre = u * (near + radius)
            obstacle = {"type": "cylinder", "center_ne_m": centre.tolist(), "radius_m": radius, "height_m": height}
            wall = None
        else:  # a wall whose nearest point (the foot of the perpendicular, or an end) is at `near`
            direction = float(rng.uniform(0.0, math.pi))
            d = np.array([math.cos(direction), math.sin(direction)])
            length = float(rng.uniform(20.0, 150.0))
            s0 = float(rng.uniform(-length, 0.0))
            p = u * near
            wall = (p + s0 * d, p + (s0 + length) * d)
            obstacle = {"type": "wall", "points_ne_m": [wall[0].tolist(), wall[1].tolist()], "height_m": height}
        roll = math.radians(float(rng.uniform(-max_roll_deg, max_roll_deg)))
        pitch = math.radians(float(rng.uniform(-max_pitch_deg, max_pitch_deg)))
        effects = EFFECTS[int(rng.integers(len(EFFECTS)))]
        world_cfg = cfg.World.model_validate({"obstacles": [obstacle]})
        camera_cfg = config.camera.model_copy(update=effects)
        heading = north = east = 0.0
        if textured:
            camera_cfg = textured_camera(look_rng, camera_cfg)
            heading = float(look_rng.uniform(-math.pi, math.pi))
            north, east = (float(x) for x in look_rng.uniform(-2000.0, 2000.0, 2))
            world_cfg = moved_scene(world_cfg, heading, north, east)
        world = World.from_config(world_cfg, altitude_m)
        renderer = Renderer(camera_cfg, sensor_cfg.model_copy(update={"seed": k}), world)
        image = renderer.render(CameraPose(north, east, altitude_m, heading, roll, pitch))
        res.frames += 1
        truth_point = u * near if wall is None else _nearest_on_segment(*wall)
        if not _foot_in_view(camera, truth_point, altitude_m, roll, pitch, 8.0):
            res.foot_out_of_view += 1
            continue
        if detector_only:
            found = pipeline.detector.detect(pipeline.detector.edge_pixels(pipeline._gray(image)), roll, pitch,
                                             altitude_m)
            obstacles = [] if found is None else [
                (d.left_bearing_rad, d.right_bearing_rad, d.foot.range_m if d.foot else None,
                 d.foot.range_sigma_m if d.foot else None) for d in found.detections]
            measured = found is not None
        else:
            pipeline.tracker.reset()
            seen = pipeline.process(image, 0.0, roll, pitch, 0.0, altitude_m)
            obstacles = [] if seen is None else [(o.left_bearing_rad, o.right_bearing_rad, o.range_m, o.range_sigma_m)
                                                 for o in seen.obstacles]
            measured = seen is not None
        if not measured:
            res.no_measurement += 1
            continue
        ob = next((o for o in obstacles if o[0] <= bearing <= o[1]), None)
        if ob is None:
            res.missed += 1
            continue
        left, right, range_m, sigma_m = ob
        if range_m is None or sigma_m is None:
            res.missed += 1
            continue
        truth = near
        if wall is not None:  # the nearest point of the wall inside the measured extent
            ts = np.linspace(0.0, 1.0, 2001)
            pts = wall[0][None, :] + ts[:, None] * (wall[1] - wall[0])[None, :]
            etas = np.arctan2(pts[:, 1], pts[:, 0])
            inside = (etas >= left) & (etas <= right)
            if inside.any():
                truth = float(np.hypot(pts[inside, 0], pts[inside, 1]).min())
        res.relative_errors.append((range_m - truth) / truth)
        res.normalised_errors.append((range_m - truth) / sigma_m)
    return res


# ----------------------------------------------------------------------------- range without the foot


@dataclass
class MotionRangeResult:
    """Scores of :func:`evaluate_motion_ranges`, per cue (``cylinder``: time to contact and
    parallax of a cylinder; ``wall_end``: parallax of a wall's end)."""

    encounters: dict[str, int] = field(default_factory=lambda: {"cylinder": 0, "wall_end": 0})
    in_view: dict[str, int] = field(default_factory=lambda: {"cylinder": 0, "wall_end": 0})
    """Scored frames with the cue inside the view (and a wall's end off the nose)."""
    relative_errors: dict[str, list[float]] = field(default_factory=lambda: {"cylinder": [], "wall_end": []})
    normalised_errors: dict[str, list[float]] = field(default_factory=lambda: {"cylinder": [], "wall_end": []})

    def summary(self, cue: str) -> dict[str, float]:
        e = np.abs(self.relative_errors[cue]) if self.relative_errors[cue] else np.array([np.nan])
        z = np.abs(self.normalised_errors[cue]) if self.normalised_errors[cue] else np.array([np.nan])
        return {
            "encounters": self.encounters[cue],
            "frames_in_view": self.in_view[cue],
            "ranged_fraction_in_view": len(self.relative_errors[cue]) / max(1, self.in_view[cue]),
            "relative_error_median": float(np.median(e)),
            "relative_error_p95": float(np.percentile(e, 95)),
            "within_2_sigma": float(np.mean(z <= 2.0)),
        }


def evaluate_motion_ranges(config: cfg.MissionConfig, encounters: int, seed: int = 1, altitude_m: float = 50.0,
                           min_range_m: float = 40.0, max_range_m: float = 150.0, duration_s: float = 1.5,
                           scored_s: float = 0.5, max_roll_deg: float = 10.0) -> MotionRangeResult:
    """Range without the foot (companion.vision.ranging) over randomised short flights.

    Each encounter: the aircraft flies from the origin, heading 0, at an airspeed uniform
    in 10-25 m/s, in a steady coordinated turn (roll uniform in +-``max_roll_deg``:
    psi_dot = g/V tan(phi), eq (1)), for ``duration_s`` at the camera's frame rate, toward
    either a cylinder (radius 2-15 m, centre bearing within +-35 deg) or a wall's end (at a
    bearing 8-35 deg either side, the wall running from it at 30-150 deg to the line of
    sight, outward, so the end is the wall's inner edge and the wall passes the aircraft
    at half the end's range at least), the nearest
    point (cylinder) or the end at a range uniform in [``min_range_m``, ``max_range_m``]
    at the start. Frames are rendered (image effects from :data:`sitl.vision_eval.EFFECTS`)
    and go through one pipeline (tracked) with the true attitude, heading and airspeed, and
    no height: no foot, so only the motion cues range. Scored over the last ``scored_s``:
    the cylinder's ``range_m`` against rho - R; the wall's inner edge's range
    (``left_range_m`` / ``right_range_m``) against the end's. Only frames where the cue
    is inside the view by 2 deg (the cylinder's both edges; the end, and off the nose by
    ``tracker.parallax_min_bearing_deg``: a turn can carry it out of view or across the
    nose) are scored; ``ranged_fraction_in_view`` is how many of those had a range."""
    rng = np.random.default_rng(seed)
    camera = CameraModel.from_config(config.camera, config.sensor)
    sensor_cfg = config.sensor.model_copy(update={"detection_range_m": 2.0 * max_range_m + 200.0})
    fps = config.camera.frame_rate_hz
    n_frames = int(round(duration_s * fps))
    n_scored = int(round(scored_s * fps))
    inside = math.radians(0.5 * config.sensor.fov_deg - 2.0)
    off_nose = math.radians(config.tracker.parallax_min_bearing_deg)
    res = MotionRangeResult()
    for k in range(encounters):
        airspeed = float(rng.uniform(10.0, 25.0))
        roll = math.radians(float(rng.uniform(-max_roll_deg, max_roll_deg)))
        psi_dot = 9.80665 / airspeed * math.tan(roll)
        height = float(rng.uniform(altitude_m + 20.0, altitude_m + 100.0))
        near = float(rng.uniform(min_range_m, max_range_m))
        if rng.random() < 0.5:
            cue = "cylinder"
            bearing = float(rng.uniform(-math.radians(35.0), math.radians(35.0)))
            radius = float(rng.uniform(2.0, 15.0))
            point = np.array([math.cos(bearing), math.sin(bearing)]) * (near + radius)
            obstacle = {"type": "cylinder", "center_ne_m": point.tolist(), "radius_m": radius, "height_m": height}
        else:
            cue = "wall_end"
            side = 1.0 if rng.random() < 0.5 else -1.0
            bearing = side * float(rng.uniform(math.radians(8.0), math.radians(35.0)))
            radius = 0.0
            point = np.array([math.cos(bearing), math.sin(bearing)]) * near
            direction = bearing + side * float(rng.uniform(math.radians(30.0), math.radians(150.0)))
            far = point + 400.0 * np.array([math.cos(direction), math.sin(direction)])
            obstacle = {"type": "wall", "points_ne_m": [point.tolist(), far.tolist()], "height_m": height}
        world = World.from_config(cfg.World.model_validate({"obstacles": [obstacle]}), altitude_m)
        camera_cfg = config.camera.model_copy(update=EFFECTS[int(rng.integers(len(EFFECTS)))])
        renderer = Renderer(camera_cfg, sensor_cfg.model_copy(update={"seed": k}), world)
        pipeline = VisionPipeline(camera, tracker=Tracker(config.tracker), checks=config.vision)
        res.encounters[cue] += 1
        north = east = psi = 0.0
        for i in range(n_frames):
            t = i / fps
            image = renderer.render(CameraPose(north, east, altitude_m, psi, roll, 0.0))
            seen = pipeline.process(image, t, roll, 0.0, psi, None, airspeed)
            truth_range = float(np.hypot(point[0] - north, point[1] - east)) - radius
            eta = wrap_pi(math.atan2(point[1] - east, point[0] - north) - psi)
            half = math.asin(radius / (truth_range + radius))
            in_view = abs(eta) + half < inside and (cue == "cylinder" or abs(eta) >= off_nose)
            if i >= n_frames - n_scored and in_view:
                res.in_view[cue] += 1
                got = _motion_range(seen, cue, eta)
                if got is not None:
                    res.relative_errors[cue].append((got[0] - truth_range) / truth_range)
                    res.normalised_errors[cue].append((got[0] - truth_range) / got[1])
            psi += psi_dot / fps
            north += airspeed * math.cos(psi) / fps
            east += airspeed * math.sin(psi) / fps
    return res


def _motion_range(seen, cue: str, eta: float) -> tuple[float, float] | None:
    """(range, 1-sigma) the pipeline gave the scored cue: the cylinder over its true centre
    bearing, or the wall edge nearest the end's bearing."""
    if seen is None:
        return None
    for ob in seen.obstacles:
        if cue == "cylinder":
            if ob.left_bearing_rad <= eta <= ob.right_bearing_rad and ob.range_m is not None:
                return ob.range_m, ob.range_sigma_m
            continue
        for bearing, r, s in ((ob.left_bearing_rad, ob.left_range_m, ob.left_range_sigma_m),
                              (ob.right_bearing_rad, ob.right_range_m, ob.right_range_sigma_m)):
            if abs(bearing - eta) < math.radians(1.0) and r is not None and s is not None:
                return r, s
    return None


# ----------------------------------------------------------------------------- the detection-range gate


@dataclass
class GateResult:
    """Scores of :func:`evaluate_range_gate` over the scored frames."""

    encounters: int = 0
    far_frames: int = 0
    """Scored frames whose obstacle's nearest point is beyond 1.1 r_det."""
    far_reported: int = 0
    """Of those, frames that report an obstacle (there is one obstacle: any report is wrong)."""
    near_frames: int = 0
    """Scored frames whose obstacle's nearest point is within r_det and in view."""
    near_reported: int = 0
    far_encounters_reported: int = 0
    """Encounters with the obstacle far throughout the scored frames and reported in any."""
    far_encounters: int = 0

    def summary(self) -> dict[str, float]:
        return {
            "encounters": self.encounters,
            "far_frames": self.far_frames,
            "far_reported_fraction": self.far_reported / max(1, self.far_frames),
            "far_encounters": self.far_encounters,
            "far_encounters_reported": self.far_encounters_reported,
            "near_frames": self.near_frames,
            "near_recall": self.near_reported / max(1, self.near_frames),
        }


def evaluate_range_gate(config: cfg.MissionConfig, encounters: int, seed: int = 1, altitude_m: float = 50.0,
                        min_range_m: float = 20.0, max_range_m: float = 300.0, duration_s: float = 1.5,
                        scored_s: float = 0.5, max_roll_deg: float = 10.0) -> GateResult:
    """The detection-range policy on tracked short flights, with every cue: the foot (the
    height given), motion parallax and time to contact (the heading and airspeed given).

    Each encounter as :func:`evaluate_motion_ranges` (airspeed 10-25 m/s, a steady turn at
    roll +-``max_roll_deg``) with one obstacle (:func:`_gate_obstacle`), taller than the
    flight, its nearest point at a range uniform in [``min_range_m``, ``max_range_m``] at the
    start and a bearing within +-35 deg; on the textured scene a random look per
    encounter (:func:`sitl.vision_eval.textured_camera`: a treeline or hills in half)
    anywhere over the ground. The pipeline has r_det = ``sensor.detection_range_m``.
    Scored over the last ``scored_s``: a frame whose obstacle is beyond 1.1 r_det must
    report nothing (``far_reported``: it reported something); one whose obstacle is within
    r_det, its nearest point inside the view by 2 deg, must report something
    (``near_recall``)."""
    rng = np.random.default_rng(seed)
    camera = CameraModel.from_config(config.camera, config.sensor)
    r_det = config.sensor.detection_range_m
    fps = config.camera.frame_rate_hz
    n_frames = int(round(duration_s * fps))
    n_scored = int(round(scored_s * fps))
    inside = math.radians(0.5 * config.sensor.fov_deg - 2.0)
    textured = config.camera.scene == "textured"
    res = GateResult()
    for k in range(encounters):
        airspeed = float(rng.uniform(10.0, 25.0))
        roll = math.radians(float(rng.uniform(-max_roll_deg, max_roll_deg)))
        psi_dot = 9.80665 / airspeed * math.tan(roll)
        near0 = float(rng.uniform(min_range_m, max_range_m))
        bearing = float(rng.uniform(-math.radians(35.0), math.radians(35.0)))
        obstacle = _gate_obstacle(rng, near0, bearing, float(rng.uniform(altitude_m + 10.0, altitude_m + 100.0)))
        camera_cfg = config.camera.model_copy(update=EFFECTS[int(rng.integers(len(EFFECTS)))])
        h0, n0, e0 = 0.0, 0.0, 0.0
        world_cfg = cfg.World.model_validate({"obstacles": [obstacle]})
        if textured:
            camera_cfg = textured_camera(rng, camera_cfg)
            h0 = float(rng.uniform(-math.pi, math.pi))
            n0, e0 = (float(x) for x in rng.uniform(-2000.0, 2000.0, 2))
            world_cfg = moved_scene(world_cfg, h0, n0, e0)
        world = World.from_config(world_cfg, altitude_m)
        renderer = Renderer(camera_cfg, config.sensor.model_copy(update={"seed": k}), world)
        pipeline = VisionPipeline(camera, tracker=Tracker(config.tracker), checks=config.vision,
                                  detection_range_m=r_det)
        res.encounters += 1
        north = east = psi = 0.0
        far_throughout, reported_far = True, False
        c0, s0 = math.cos(h0), math.sin(h0)
        for i in range(n_frames):
            t = i / fps
            pose = CameraPose(n0 + c0 * north - s0 * east, e0 + s0 * north + c0 * east, altitude_m, h0 + psi, roll, 0.0)
            image = renderer.render(pose)
            seen = pipeline.process(image, t, roll, 0.0, h0 + psi, altitude_m, airspeed)
            if i >= n_frames - n_scored:
                truth, eta = _nearest_from(obstacle, north, east, psi)
                reported = seen is not None and len(seen.obstacles) > 0
                if truth > 1.1 * r_det:
                    res.far_frames += 1
                    res.far_reported += reported
                    reported_far |= reported
                else:
                    far_throughout = False
                    if truth <= r_det and abs(eta) < inside:
                        res.near_frames += 1
                        res.near_reported += reported
            psi += psi_dot / fps
            north += airspeed * math.cos(psi) / fps
            east += airspeed * math.sin(psi) / fps
        if far_throughout:
            res.far_encounters += 1
            res.far_encounters_reported += reported_far
    return res


def _gate_obstacle(rng: np.random.Generator, near_m: float, bearing_rad: float, height_m: float) -> dict:
    """A cylinder (radius 1-20 m) or a wall (10-150 m long) whose nearest point is ``near_m``
    away at ``bearing_rad``: a wall across the line of sight there (that point inside it), or
    one ending there and running away at up to 80 deg off the line of sight."""
    u = np.array([math.cos(bearing_rad), math.sin(bearing_rad)])
    q = u * near_m
    if rng.random() < 0.7:
        radius = float(rng.uniform(1.0, 20.0))
        return {"type": "cylinder", "center_ne_m": (u * (near_m + radius)).tolist(), "radius_m": radius,
                "height_m": height_m}
    length = float(rng.uniform(10.0, 150.0))
    if rng.random() < 0.5:
        d = np.array([-u[1], u[0]])
        s0 = float(rng.uniform(-length, 0.0))
        a, b = q + s0 * d, q + (s0 + length) * d
    else:
        turn = float(rng.uniform(-math.radians(80.0), math.radians(80.0)))
        d = np.array([math.cos(bearing_rad + turn), math.sin(bearing_rad + turn)])
        a, b = q, q + length * d
    return {"type": "wall", "points_ne_m": [a.tolist(), b.tolist()], "height_m": height_m}


def _nearest_from(obstacle: dict, north: float, east: float, psi: float) -> tuple[float, float]:
    """(range, bearing from the nose) of the obstacle's nearest point from (north, east)."""
    p = np.array([north, east])
    if obstacle["type"] == "cylinder":
        c = np.asarray(obstacle["center_ne_m"], dtype=np.float64)
        d = c - p
        rho = float(np.hypot(*d))
        return rho - float(obstacle["radius_m"]), wrap_pi(math.atan2(d[1], d[0]) - psi)
    a, b = (np.asarray(x, dtype=np.float64) - p for x in obstacle["points_ne_m"])
    q = _nearest_on_segment(a, b)
    return float(np.hypot(*q)), wrap_pi(math.atan2(q[1], q[0]) - psi)
