"""The textured scene of the SITL camera (camera.scene: textured, sitl.scenery) and the
camera's mount pitch.

Expected values from the pinhole of DESIGN.md (fx = (W/2) / tan(fov/2), cx = (W-1)/2)
and from Koschmieder's law as the config states it: a surface at distance d is seen as
t c + (1 - t) A with t = exp(-3.912 d / visibility), A the airlight.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import config as cfg
from sitl import scenery
from sitl.camera import CameraPose, Renderer
from sitl.world import World

W, H, FOV_DEG = 640, 480, 90.0
FX = (W / 2) / math.tan(math.radians(FOV_DEG) / 2)
CX, CY = (W - 1) / 2, (H - 1) / 2
ALT = 50.0
GREY = np.array([0.114, 0.587, 0.299])


def _renderer(obstacles, camera=None, sensor=None) -> Renderer:
    world = World.from_config(cfg.World.model_validate({"obstacles": obstacles}), ALT)
    return Renderer(cfg.Camera(**{"scene": "textured", **(camera or {})}), cfg.Sensor(**(sensor or {})), world)


def _pose(roll_deg=0.0, pitch_deg=0.0, heading_deg=0.0, north=0.0, east=0.0) -> CameraPose:
    return CameraPose(north, east, ALT, math.radians(heading_deg), math.radians(roll_deg), math.radians(pitch_deg))


def _column(eta_rad: float) -> int:
    return int(round(CX + FX * math.tan(eta_rad)))


WALL = {"type": "wall", "points_ne_m": [[-300, 40], [300, 40]], "height_m": 120}


def test_textured_frames_are_deterministic_for_a_seed_and_differ_between_seeds():
    obstacles = [{"type": "cylinder", "center_ne_m": [60, 8], "radius_m": 4}, WALL]
    poses = [_pose(roll_deg=10.0 * k, heading_deg=5.0 * k, north=20.0 * k) for k in range(3)]
    cam = {"noise_sigma": 2.0, "exposure_jitter": 0.1}
    a = [_renderer(obstacles, cam, {"seed": 3}).render(p) for p in poses]
    b = [_renderer(obstacles, cam, {"seed": 3}).render(p) for p in poses]
    other = [_renderer(obstacles, {**cam, "scenery_seed": 1}, {"seed": 3}).render(p) for p in poses]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not any(np.array_equal(x, y) for x, y in zip(a, other, strict=True))


def test_textured_ground_has_texture_and_flat_ground_has_none():
    # GIVEN no obstacles, the same pose
    flat = Renderer(cfg.Camera(), cfg.Sensor(), World.from_config(cfg.World(), ALT)).render(_pose())
    tex = _renderer([]).render(_pose())
    # THEN below the horizon the flat scene is one colour and the textured one varies
    patch = slice(int(CY) + 60, H - 10)
    assert (flat[patch] @ GREY).std() < 0.5
    assert (tex[patch] @ GREY).std() > 8.0
    # AND the sky is brighter towards the horizon than at the top (gradient), haze near it
    sky = tex[: int(CY) - 5].astype(float) @ GREY
    assert np.median(sky[-20:]) > np.median(sky[:20])


def _wall_face_grey(renderer: Renderer, distance_m: float) -> float:
    """Mean grey of a broad patch of a wall facing the camera, at ``distance_m``."""
    img = renderer.render(_pose()).astype(float) @ GREY
    half = 60
    return float(img[int(CY) - 100:int(CY) - 20, int(CX) - half:int(CX) + half].mean())


@pytest.mark.parametrize("visibility_m", [1500.0, 4000.0])
def test_haze_lowers_contrast_with_range_as_configured(visibility_m):
    # GIVEN the same wall (facing the camera, lit alike) at two ranges
    near_m, far_m = 150.0, 450.0
    grey = {}
    for d in (near_m, far_m):
        wall = {"type": "wall", "points_ne_m": [[d, -2000], [d, 2000]], "height_m": 400}
        grey[d] = _wall_face_grey(_renderer([wall], {"visibility_m": visibility_m, "cloud_cover": 0.0}), d)
    airlight = float(scenery.AIRLIGHT_BGR @ GREY)
    # THEN its contrast against the airlight falls as exp(-3.912 (d2 - d1) / V)
    expected = math.exp(-scenery.KOSCHMIEDER * (far_m - near_m) / visibility_m)
    assert (grey[far_m] - airlight) / (grey[near_m] - airlight) == pytest.approx(expected, rel=0.06)


def test_a_wall_is_drawn_past_the_detection_range_in_textured_mode_and_cut_in_flat_mode():
    # GIVEN a long wall parallel to the heading, 40 m right, detection range 80 m: the
    # flat scene cuts it where it leaves the detection circle, at bearing 30 deg
    r_det = 80.0
    world = World.from_config(cfg.World.model_validate({"obstacles": [WALL]}), ALT)
    empty = World.from_config(cfg.World(), ALT)
    sensor = cfg.Sensor(detection_range_m=r_det)
    row = int(CY) - 20  # above the horizon: the wall against the sky
    cut = math.atan2(40.0, math.sqrt(r_det**2 - 40.0**2))
    beyond = [_column(cut - math.radians(d)) for d in (4.0, 8.0, 12.0)]  # farther along the wall
    for scene in ("flat", "textured"):
        cam = cfg.Camera(scene=scene, cloud_cover=0.0)
        with_wall = Renderer(cam, sensor, world).render(_pose())[row].astype(float) @ GREY
        sky = Renderer(cam, sensor, empty).render(_pose())[row].astype(float) @ GREY
        differs = [abs(with_wall[u] - sky[u]) > 20.0 for u in beyond]
        # THEN flat shows sky there and textured shows the wall
        assert differs == ([False] * 3 if scene == "flat" else [True] * 3), scene


def test_an_obstacle_beyond_the_detection_range_is_drawn_in_textured_mode_until_haze_hides_it():
    # GIVEN a cylinder 400 m ahead (detection range 100 m) and one beyond the haze limit
    cyl = {"type": "cylinder", "center_ne_m": [400, 0], "radius_m": 10, "height_m": 150}
    hidden_at = scenery.invisible_range_m(2000.0)
    far = {"type": "cylinder", "center_ne_m": [hidden_at + 50, 0], "radius_m": 10, "height_m": 150}
    cam = {"visibility_m": 2000.0, "cloud_cover": 0.0}
    empty = _renderer([], cam).render(_pose())
    seen = _renderer([cyl], cam).render(_pose())
    gone = _renderer([far], cam).render(_pose())
    flat = Renderer(cfg.Camera(), cfg.Sensor(), World.from_config(cfg.World.model_validate({"obstacles": [cyl]}), ALT))
    flat_empty = Renderer(cfg.Camera(), cfg.Sensor(), World.from_config(cfg.World(), ALT))
    # THEN textured draws the first and not the second; flat draws neither
    assert not np.array_equal(seen, empty)
    assert np.array_equal(gone, empty)
    assert np.array_equal(flat.render(_pose()), flat_empty.render(_pose()))


def test_textured_silhouette_edge_stays_where_the_geometry_puts_it():
    # GIVEN a tall cylinder 60 m ahead, 1.3 m right (as the flat scene's edge test)
    rho_n, rho_e, r = 60.0, 1.3, 6.0
    img = _renderer([{"type": "cylinder", "center_ne_m": [rho_n, rho_e], "radius_m": r, "height_m": 200}],
                    {"cloud_cover": 0.0}).render(_pose()).astype(float) @ GREY
    rho, eta = math.hypot(rho_n, rho_e), math.atan2(rho_e, rho_n)
    row = img[int(CY) - 40]
    for edge, inward in ((eta - math.asin(r / rho), 1), (eta + math.asin(r / rho), -1)):
        u = CX + FX * math.tan(edge)
        outside, inside = row[int(u) - 4 * inward], row[int(u) + 4 * inward]
        # THEN the step from sky to obstacle lies at the tangent bearing, to a pixel
        # (the textured interior keeps a margin, so the edge pixels keep their coverage)
        i0 = int(u) - 4
        window = row[i0:i0 + 9]
        a, b = (outside, inside) if inward > 0 else (inside, outside)
        frac = np.clip((window - a) / (b - a), 0.0, 1.0)
        assert i0 - 0.5 + float(np.sum(1.0 - frac)) == pytest.approx(u, abs=1.0)


@pytest.mark.parametrize("scene", ["flat", "textured"])
@pytest.mark.parametrize("pitch_deg,mount_deg", [(0.0, 10.0), (5.0, -15.0)])
def test_mount_pitch_moves_the_horizon_by_fy_tan_of_pitch_plus_mount(scene, pitch_deg, mount_deg):
    # GIVEN wings level and a camera tilted up by the mount pitch
    cam = cfg.Camera(scene=scene, mount_pitch_deg=mount_deg, cloud_cover=0.0, visibility_m=100000.0)
    img = Renderer(cam, cfg.Sensor(), World.from_config(cfg.World(), ALT)).render(_pose(pitch_deg=pitch_deg))
    col = img[:, W // 2].astype(float) @ GREY
    # THEN the sky/ground boundary at the centre column is at cy + fy tan(pitch + mount)
    expected = CY + FX * math.tan(math.radians(pitch_deg + mount_deg))
    sky, ground = col[int(expected) - 12], col[int(expected) + 12]
    step = np.abs(np.diff(col[int(expected) - 10:int(expected) + 10]))
    if scene == "flat":
        v0 = int(expected) - 4
        frac = np.clip((col[v0:v0 + 9] - sky) / (ground - sky), 0.0, 1.0)
        assert v0 - 0.5 + float(np.sum(1.0 - frac)) == pytest.approx(expected, abs=0.35)
    else:  # the textured horizon: the largest step within 2 px of it
        assert int(expected) - 10 + int(np.argmax(step)) + 0.5 == pytest.approx(expected, abs=2.0)


def test_treeline_hides_the_ground_beyond_it_and_hills_rise_above_the_horizon():
    # GIVEN hills higher than the aircraft flies, 3 km away
    cam = {"horizon": "hills", "horizon_distance_m": 3000.0, "horizon_height_m": 200.0, "cloud_cover": 0.0,
           "visibility_m": 20000.0}
    hills = _renderer([], cam).render(_pose()).astype(float) @ GREY
    plain = _renderer([], {**cam, "horizon": "none"}).render(_pose()).astype(float) @ GREY
    # THEN above the true horizon (sky in the plain view) some columns show terrain
    above = slice(int(CY) - 6, int(CY) - 2)
    assert (np.abs(hills[above] - plain[above]) > 15.0).any(axis=0).mean() > 0.3
    # AND below the hills' foot (depression atan(alt / 3 km)) the ground is unchanged
    foot = int(CY + FX * ALT / 3000.0) + 3
    assert np.array_equal(hills[foot + 20:], plain[foot + 20:])
