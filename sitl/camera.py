"""The SITL's camera: renders what a strapdown camera on the aircraft sees, from truth.

Geometry (frames as companion.vision.camera_model): the camera looks along body x, so
the image rolls and pitches with the aircraft; NED -> body is 3-2-1 yaw/pitch/roll;
camera x right (body y), y down (body z), z forward (body x); an ideal pinhole
``u = fx X/Z + cx, v = fy Y/Z + cy`` with the intrinsics of the configured camera (FOV
and resolution, or a calibration file's fx, fy, cx, cy: the renderer draws straight
lines, so it ignores a calibration's distortion, and the vision sensor below is told
so).

Scene (``camera.scene: flat``, the default; ``textured`` is sitl.scenery's, below): sky
above and an infinite flat ground below the horizon; vertical cylinders of
finite height, Lambert-shaded in vertical strips, with a lit top face when seen from
above; walls as vertical planes of finite height, one flat shade per wall. Visibility
follows the geometric sensor: a cylinder is drawn iff its nearest surface point lies
within ``sensor.detection_range_m``; a wall only for its part inside the detection
circle, so its visible end, where it leaves the circle, is the paper's virtual
obstacle. Obstacles are drawn far to near (painter's order; walls in pieces of at most
:data:`WALL_PIECE_M` so that a wall and a cylinder in front of it are ordered locally).

Textured scene: sky, clouds, ground, horizon terrain and haze come from
:class:`sitl.scenery.Background`; obstacles are drawn as above, to the range where haze
hides them (walls whole), each polygon's colour hazed by its distance, and then a texture
(bark, concrete, brick with windows) is warped onto each planar facet inside its
silhouette, stopping :data:`sitl.scenery.TEXTURE_MARGIN_PX` short of silhouette edges so
their anti-aliased coverage, and so the bearings measured on them, stay as exact as in
the flat scene. The exposure gain then scales the finished frame.

Rendering is OpenCV polygon fills with anti-aliasing and 1/256-pixel vertex precision.
OpenCV's anti-aliased fill covers the polygon grown by about :data:`AA_GROWTH_PX` on
every side (measured perpendicular to the edge: 0.60-0.70 px for edges up to 60 deg
from vertical, 0.68-0.96 px for horizontal ones, depending on the sub-pixel offset),
so every silhouette edge is moved inward by that much before filling: the rendered
coverage then puts each edge where the geometry says, to ~0.05 px for edges within 60
deg of vertical (the obstacle edges bearings are measured on); near-horizontal ones
(horizon, tops and feet) to ~0.3 px, OpenCV's anti-aliasing quantising them by scanline.
Edges shared by two polygons of one object (shading strips) are not moved, so the
later polygon overlaps the earlier one and no background shows through the seam.

Optional image effects (companion.config.Camera): exposure (a gain on every colour,
with an optional per-frame random change), Gaussian blur, and additive per-channel
Gaussian noise. Noise is drawn from a bank precomputed for the configured sigma and
read at a random offset each frame, so a frame costs two saturating adds instead of
a million random draws; the bank is kept per (seed, sigma, frame size), so renderers of
one seed share it. Everything random comes from the ``rng`` passed to
:meth:`Renderer.render` (default: one seeded with ``sensor.seed``): same seed, same
frames.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from companion import config as cfg
from companion.messages import Frame, Measurement
from companion.vision.camera_model import CameraModel, Intrinsics, mount_from_level
from companion.vision.overlay import draw_overlay
from companion.vision.pipeline import FrameOverlay, VisionPipeline
from companion.vision.tracker import Tracker
from sitl import scenery

AA_GROWTH_PX = 0.65
"""How far OpenCV's LINE_AA polygon fill reaches beyond the true edge, px (see docstring)."""
NEAR_PLANE_M = 0.2
"""Geometry nearer than this in front of the camera is clipped away."""
CYLINDER_STRIPS = 5
"""Shading strips of a cylinder at least MIN_STRIPED_PX wide (equal bearing widths). With
the lighting below the Lambert step between strips is at most ~6 grey levels (any view,
exposure gain 1.3), a Sobel response near 25, below the detector's Canny thresholds.
Narrower cylinders are drawn in one flat shade."""
MIN_STRIPED_PX = 24.0
GUARD_PX = 1500.0
"""Polygons reaching further than this outside the image are clipped there before filling
(OpenCV's fill time grows with a polygon's extent: +0.004 us per pixel of it)."""
WALL_PIECE_M = 25.0
"""Walls are drawn in pieces at most this long, each ordered by its own distance."""
WALL_SIMPLIFY_M = 0.01
"""Tolerance of the Douglas-Peucker simplification of a wall's polyline before drawing."""

_SHIFT = 8
_SCALE = float(1 << _SHIFT)

SKY_BGR = (230.0, 200.0, 160.0)
GROUND_BGR = (80.0, 130.0, 110.0)
CYLINDER_BGR = (50.0, 62.0, 80.0)
WALL_BGR = (48.0, 60.0, 95.0)
ALBEDO_VARIATION = (1.0, 0.82, 1.12, 0.9, 1.06)
"""Brightness factors cycled over obstacles (by config index), so neighbours differ."""
AMBIENT = 0.6
DIFFUSE = 0.25
TEXTURED_AMBIENT = 0.55
TEXTURED_DIFFUSE = 0.6
"""Lighting of textured surfaces (the textures carry their own albedo)."""
TEXTURED_PIECE_GROWTH = 0.3
"""Textured scene (walls drawn whole, to any range): a wall piece may be this fraction of
its distance long (at least WALL_PIECE_M)."""
MAX_TEXTURED_SEGMENTS = 6
"""Textured scene: a wall piece of more segments than this (a curved wall) is drawn in
its flat colour only (one texture warp per segment would cost too much)."""
TEXTURE_NEAR_M = 1.0
"""Texture warps are drawn only on the part of a surface at least this far in front."""
MASK_INSET_PX = 0.7
"""OpenCV's plain polygon fill takes pixels whose centre is up to 0.69 px outside the
polygon (measured); a texture's mask is such a fill, so its quad keeps this much more
than scenery.TEXTURE_MARGIN_PX from silhouette edges."""
_CAMERA_FROM_BODY = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""Rows: camera x, y, z in body axes (camera x = body y, y = body z, z = body x)."""

_SILHOUETTE, _SHARED = True, False


@dataclass(frozen=True, slots=True)
class CameraPose:
    """Where the camera is and how the aircraft is oriented (NED, altitude positive up)."""

    north_m: float
    east_m: float
    altitude_m: float
    heading_rad: float
    roll_rad: float
    pitch_rad: float


def renderer_intrinsics(camera_cfg: cfg.Camera, sensor_cfg: cfg.Sensor) -> Intrinsics:
    """The pinhole the renderer draws: the configured camera without lens distortion."""
    return Intrinsics.from_config(camera_cfg, sensor_cfg).without_distortion()


def _sun_ned(camera_cfg: cfg.Camera) -> np.ndarray:
    az, el = camera_cfg.sun_azimuth_rad, camera_cfg.sun_elevation_rad
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)])


def _offset_polygons(pts: np.ndarray, inward_px: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Move each polygon edge inward by ``inward_px`` (one value per edge, edge i running
    from vertex i to the next vertex of its polygon); new vertices at the intersections
    of consecutive moved edges (a parallel pair just shifts). ``pts`` holds the polygons'
    vertices back to back, polygon k starting at ``starts[k]``. Vectorised over all."""
    n_pts = len(pts)
    ends = np.empty_like(starts)
    ends[:-1] = starts[1:]
    ends[-1] = n_pts
    poly = np.repeat(np.arange(len(starts)), ends - starts)
    nxt = np.arange(1, n_pts + 1)
    nxt[ends - 1] = starts
    prv = np.arange(-1, n_pts - 1)
    prv[starts] = ends - 1
    x0, y0 = pts[:, 0], pts[:, 1]
    x1, y1 = x0[nxt], y0[nxt]
    dx, dy = x1 - x0, y1 - y0
    length = np.hypot(dx, dy)
    length[length == 0.0] = 1.0
    area2 = np.add.reduceat(x0 * y1 - x1 * y0, starts)
    # Inward normal (nx, ny): the edge direction turned towards the interior (its left
    # for a polygon of positive signed area).
    sign = np.where(area2 > 0.0, 1.0, -1.0)[poly] / length
    nx, ny = -dy * sign, dx * sign
    c = nx * x0 + ny * y0 + inward_px  # moved line i: n_i . x = c_i
    nx_p, ny_p, c_p = nx[prv], ny[prv], c[prv]
    det = nx_p * ny - ny_p * nx
    ok = np.abs(det) > 1e-6
    safe = np.where(ok, det, 1.0)
    x = (c_p * ny - c * ny_p) / safe
    y = (nx_p * c - nx * c_p) / safe
    shift = np.abs(inward_px) + np.abs(inward_px[prv])
    # A near-reversal (spike) would send the intersection far away: just shift instead.
    ok &= np.hypot(x - x0, y - y0) <= 4.0 * shift + 1e-9
    out = np.empty_like(pts)
    out[:, 0] = np.where(ok, x, x0 + nx * inward_px)
    out[:, 1] = np.where(ok, y, y0 + ny * inward_px)
    return out


def _inner_quad(uv: list, inward_px: list) -> list | None:
    """A quadrilateral with edge i (vertex i to i+1) moved inward by inward_px[i]: the
    intersections of consecutive moved edges (plain floats: four vertices are cheaper
    without numpy). None if it is degenerate."""
    area2 = sum(uv[i][0] * uv[(i + 1) % 4][1] - uv[(i + 1) % 4][0] * uv[i][1] for i in range(4))
    if abs(area2) < 1e-9:
        return None
    sign = 1.0 if area2 > 0.0 else -1.0
    lines = []
    for i in range(4):
        (x0, y0), (x1, y1) = uv[i], uv[(i + 1) % 4]
        dx, dy = x1 - x0, y1 - y0
        length = math.hypot(dx, dy)
        if length < 1e-9:
            return None
        nx, ny = -dy * sign / length, dx * sign / length
        lines.append((nx, ny, nx * x0 + ny * y0 + inward_px[i]))
    out = []
    for i in range(4):
        (n0x, n0y, c0), (n1x, n1y, c1) = lines[i - 1], lines[i]
        det = n0x * n1y - n0y * n1x
        if abs(det) < 1e-9:
            return None
        out.append(((c0 * n1y - c1 * n0y) / det, (n0x * c1 - n1x * c0) / det))
    return out


def _clip_to_rect(poly: list, x0: float, y0: float, x1: float, y1: float) -> list:
    """Sutherland-Hodgman clip of a small convex polygon (plain floats) to a rectangle."""
    for axis, bound, keep_above in ((0, x0, True), (0, x1, False), (1, y0, True), (1, y1, False)):
        out = []
        n = len(poly)
        for i in range(n):
            p, q = poly[i], poly[(i + 1) % n]
            dp = (p[axis] - bound) if keep_above else (bound - p[axis])
            dq = (q[axis] - bound) if keep_above else (bound - q[axis])
            if dp >= 0.0:
                out.append(p)
            if (dp >= 0.0) != (dq >= 0.0):
                t = dp / (dp - dq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
        poly = out
        if not poly:
            return poly
    return poly


def _texture_from_image(quad: list, c0: float, c1: float, rz: float) -> tuple | None:
    """The homography (rows of plain floats) taking the image quad ``quad`` (vertices for
    texture points (c0, 0), (c1, 0), (c1, rz), (c0, rz)) to texture coordinates; None if
    the quad is degenerate. Heckbert's closed form of the square-to-quad map, inverted
    by its adjugate (an 8x8 solve, as cv2.getPerspectiveTransform does, costs 20x more)."""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = quad
    dx1, dx2, dx3 = x1 - x2, x3 - x2, x0 - x1 + x2 - x3
    dy1, dy2, dy3 = y1 - y2, y3 - y2, y0 - y1 + y2 - y3
    det = dx1 * dy2 - dx2 * dy1
    if det == 0.0:
        return None
    g = (dx3 * dy2 - dx2 * dy3) / det
    h = (dx1 * dy3 - dx3 * dy1) / det
    a, b, c = x1 - x0 + g * x1, x3 - x0 + h * x3, x0
    d, e, f = y1 - y0 + g * y1, y3 - y0 + h * y3, y0
    # Square -> image is [[a, b, c], [d, e, f], [g, h, 1]]; its adjugate is image -> square.
    s0, s1, s2 = e - f * h, c * h - b, b * f - c * e
    t0, t1, t2 = f * g - d, a - c * g, c * d - a * f
    w0, w1, w2 = d * h - e * g, b * g - a * h, a * e - b * d
    if w0 == 0.0 and w1 == 0.0 and w2 == 0.0:
        return None
    # Square (s, t) -> texture (c0 + (c1 - c0) s, rz t).
    sc = c1 - c0
    return ((sc * s0 + c0 * w0, sc * s1 + c0 * w1, sc * s2 + c0 * w2), (rz * t0, rz * t1, rz * t2), (w0, w1, w2))


def _drop_degenerate(pts: np.ndarray, flags: np.ndarray, poly: np.ndarray):
    """Remove polygons left with fewer than 3 vertices by clipping."""
    if not len(pts):
        return pts, flags, poly
    count = np.bincount(poly)
    keep = count[poly] >= 3
    if keep.all():
        return pts, flags, poly
    return pts[keep], flags[keep], poly[keep]


def _clip_polygons(pts: np.ndarray, flags: np.ndarray, poly: np.ndarray, dist: np.ndarray):
    """Sutherland-Hodgman clip of many polygons to the half-space ``dist >= 0``, at once.

    ``pts`` (N, d) holds the polygons' vertices back to back, ``poly`` (N,) the polygon
    of each (non-decreasing), ``dist`` (N,) each vertex's signed distance to the plane.
    ``flags[i]`` marks edge i (vertex i to the next vertex of its polygon) a silhouette;
    an output edge keeps the flag of the input edge it lies on, and a new edge along
    the plane is not a silhouette. Returns the clipped (pts, flags, poly).
    """
    n = len(pts)
    first = np.empty(n, dtype=bool)
    first[0] = True
    np.not_equal(poly[1:], poly[:-1], out=first[1:])
    starts = np.flatnonzero(first)
    nxt = np.arange(1, n + 1)
    nxt[starts[1:] - 1] = starts[:-1]  # each polygon's last vertex is followed by its first
    nxt[n - 1] = starts[-1]
    inside = dist >= 0.0
    cross = inside != inside[nxt]
    hit = pts.copy()
    c = np.flatnonzero(cross)
    if len(c):  # the crossing on each edge that crosses (its ends on either side: no 0/0)
        d_c, c_next = dist[c], nxt[c]
        t = d_c / (d_c - dist[c_next])
        hit[c] = pts[c] + t[:, None] * (pts[c_next] - pts[c])
    # Per input vertex i: the vertex itself if inside, then the crossing on edge i if
    # any. Leaving through the plane, the edge that follows runs along it. (Filled in
    # place: np.stack costs more than the clip's arithmetic on a few dozen vertices.)
    out_pts = np.empty((2 * n, pts.shape[1]))
    out_pts[0::2] = pts
    out_pts[1::2] = hit
    out_flags = np.empty(2 * n, dtype=bool)
    out_flags[0::2] = flags
    out_flags[1::2] = flags & ~inside
    keep = np.empty(2 * n, dtype=bool)
    keep[0::2] = inside
    keep[1::2] = cross
    return out_pts[keep], out_flags[keep], np.repeat(poly, 2)[keep]


@dataclass(frozen=True, eq=False)
class _WallChunks:
    """A wall's segments grouped in chunks with bounding circles, for fast culling."""

    a: np.ndarray  # (M, 2) segment starts
    b: np.ndarray  # (M, 2) segment ends
    s0_m: np.ndarray  # (M,) distance along the wall of each segment start
    chunk_center: np.ndarray  # (K, 2)
    chunk_radius: np.ndarray  # (K,)
    chunk: int
    height_m: float
    index: int
    normal_ne: np.ndarray  # unit normal of the wall's overall direction


_WALL_CHUNK = 64


def _wall_chunks(wall) -> _WallChunks:
    pts = np.asarray(wall.points_ne_m, dtype=np.float64)
    a, b = pts[:-1], pts[1:]
    k = int(math.ceil(len(a) / _WALL_CHUNK))
    centers, radii = [], []
    for i in range(k):
        seg = pts[i * _WALL_CHUNK: min(len(pts), (i + 1) * _WALL_CHUNK + 1)]
        c = 0.5 * (seg.min(axis=0) + seg.max(axis=0))
        centers.append(c)
        radii.append(float(np.max(np.hypot(*(seg - c).T))))
    axis = pts[-1] - pts[0]
    if not np.any(axis):
        axis = pts[1] - pts[0]
    axis = axis / np.hypot(*axis)
    s0 = np.concatenate([[0.0], np.cumsum(np.hypot(*(b - a).T))[:-1]])
    return _WallChunks(a, b, s0, np.array(centers), np.array(radii), _WALL_CHUNK, wall.height_m, wall.index,
                       np.array([-axis[1], axis[0]]))


@dataclass(frozen=True, eq=False)
class _Surface:
    """A planar textured quad drawn after its polygon's flat fill (textured scene)."""

    texture: scenery.SurfaceTexture
    corners_cam: tuple[Vec3, Vec3, Vec3, Vec3]  # bottom at s0, bottom at s1, top at s1, top at s0
    s0_m: float
    s1_m: float
    height_m: float
    silhouette: tuple[bool, bool, bool, bool]  # bottom, s1 side, top, s0 side
    shade: tuple[float, float]  # (brightness factor, haze transmittance)


Vec3 = list[float]
"""A camera-frame point as plain floats (four corners are cheaper without numpy)."""


def _surface_quad(texture: scenery.SurfaceTexture, bottom0: Vec3, bottom1: Vec3, top1: Vec3, top0: Vec3,
                  s0_m: float, s1_m: float, height_m: float, silhouette: tuple[bool, bool, bool, bool],
                  shade: tuple[float, float]) -> _Surface | None:
    """The textured quad of a planar patch, cut to its part TEXTURE_NEAR_M or more in
    front of the camera (depth is linear along the patch); None if nothing is left."""
    lo, hi = 0.0, 1.0
    for za, zb in ((bottom0[2], bottom1[2]), (top0[2], top1[2])):
        if za < TEXTURE_NEAR_M and zb < TEXTURE_NEAR_M:
            return None
        if za < TEXTURE_NEAR_M:
            lo = max(lo, (TEXTURE_NEAR_M - za) / (zb - za))
        elif zb < TEXTURE_NEAR_M:
            hi = min(hi, (TEXTURE_NEAR_M - za) / (zb - za))
    if hi - lo < 1e-6:
        return None
    if lo > 0.0 or hi < 1.0:
        def at(p: Vec3, q: Vec3, f: float) -> Vec3:
            return [p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1]), p[2] + f * (q[2] - p[2])]

        bottom0, bottom1 = at(bottom0, bottom1, lo), at(bottom0, bottom1, hi)
        top0, top1 = at(top0, top1, lo), at(top0, top1, hi)
        s0_m, s1_m = s0_m + lo * (s1_m - s0_m), s0_m + hi * (s1_m - s0_m)
        silhouette = (silhouette[0], silhouette[1] and hi == 1.0, silhouette[2], silhouette[3] and lo == 0.0)
    return _Surface(texture, (bottom0, bottom1, top1, top0), s0_m, s1_m, height_m, silhouette, shade)


Polygon = tuple[np.ndarray, np.ndarray, tuple[float, ...], tuple[_Surface, ...]]
"""One polygon to fill: camera-frame vertices (N, 3), the silhouette flag of each edge
(edge i from vertex i to the next), its colour, and the surfaces to texture inside it."""


class _Shading:
    """The colour of an obstacle's surface: Lambert shading under the sun; in the
    textured scene its material's texture and the haze over its distance."""

    def __init__(self, camera_cfg: cfg.Camera, atmosphere: scenery.Atmosphere | None):
        self.atmosphere = atmosphere
        self.textured = atmosphere is not None
        self._sun = _sun_ned(camera_cfg)
        self._seed = camera_cfg.scenery_seed
        self._ambient, self._diffuse = (TEXTURED_AMBIENT, TEXTURED_DIFFUSE) if self.textured else (AMBIENT, DIFFUSE)

    def texture(self, material: str) -> scenery.SurfaceTexture:
        return scenery.surface_texture(material, self._seed)

    def cylinder_texture(self, radius_m: float) -> scenery.SurfaceTexture:
        return self.texture(scenery.surface_material("cylinder", radius_m))

    def lambert(self, normal_ned: np.ndarray) -> float:
        return self._ambient + self._diffuse * max(0.0, float(normal_ned @ self._sun))

    def shade(self, flat_bgr: tuple[float, float, float], texture: scenery.SurfaceTexture | None, factor: float,
              distance_m: float) -> tuple[tuple[float, ...], tuple[float, float] | None]:
        """Colour of a surface patch and, textured, its (brightness factor, haze transmittance)."""
        if self.atmosphere is None or texture is None:
            return _colour(flat_bgr, factor), None
        atm = self.atmosphere
        t = math.exp(-atm.sigma_per_m * max(distance_m, 0.0))
        colour = t * factor * texture.mean_bgr + (1.0 - t) * atm.airlight_bgr
        return tuple(float(min(255.0, c)) for c in colour), (factor, t)


class _FlatBackground:
    """The flat scene's sky and ground: one colour each, the horizon anti-aliased."""

    def __init__(self, intrinsics: Intrinsics):
        self.intrinsics = intrinsics
        self._row = np.empty((1, intrinsics.width_px, 3), np.uint8)

    def draw(self, img: np.ndarray, rot: np.ndarray, gain: float) -> None:
        self._row[:] = _colour(SKY_BGR, gain)
        np.copyto(img, self._row)
        colour = _colour(GROUND_BGR, gain)
        # The ground: the half-plane of pixels whose ray points below the horizontal.
        k = self.intrinsics
        down = rot[:, 2]  # NED down in camera axes: ray . down > 0 looks at the ground
        a, b = down[0] / k.fx, down[1] / k.fy
        c = down[2] - a * k.cx - b * k.cy
        norm = math.hypot(a, b)
        if norm < 1e-12:
            if c > 0.0:
                img[:] = colour
            return
        c -= AA_GROWTH_PX * norm
        w, h = k.width_px, k.height_px
        rect = np.array([[-2.0, -2.0], [w + 1.0, -2.0], [w + 1.0, h + 1.0], [-2.0, h + 1.0]])
        s = rect @ np.array([a, b]) + c
        poly = []
        for i in range(4):
            j = (i + 1) % 4
            if s[i] >= 0.0:
                poly.append(rect[i])
            if (s[i] >= 0.0) != (s[j] >= 0.0):
                t = s[i] / (s[i] - s[j])
                poly.append(rect[i] + t * (rect[j] - rect[i]))
        if len(poly) >= 3:
            cv2.fillConvexPoly(img, np.rint(np.array(poly) * _SCALE).astype(np.int32), colour, cv2.LINE_AA, _SHIFT)


class _SurfaceTexturer:
    """Warps a surface's texture onto its quad in the frame (textured scene)."""

    def __init__(self, intrinsics: Intrinsics, airlight_bgr: np.ndarray):
        self.intrinsics = intrinsics
        self.width_px, self.height_px = intrinsics.width_px, intrinsics.height_px
        self._airlight_bgr = tuple(float(c) for c in airlight_bgr)
        self._bufs = [np.empty(0, np.uint8), np.empty(0, np.uint8)]
        self._mask_buf = np.empty(0, np.uint8)

    def draw(self, img: np.ndarray, surf: _Surface) -> None:
        """sitl.scenery: the texture's columns run along the surface from s0 to s1 metres,
        its rows up to the height. Silhouette edges keep scenery.TEXTURE_MARGIN_PX of the
        flat fill (its exact anti-aliased coverage); shared edges overlap by a pixel.
        Small-matrix work is in plain floats (four vertices are cheaper without numpy)."""
        k = self.intrinsics
        fx, fy, cx, cy = float(k.fx), float(k.fy), float(k.cx), float(k.cy)
        corners = surf.corners_cam
        quad = [(fx * x / z + cx, fy * y / z + cy) for x, y, z in corners]
        us, vs = [p[0] for p in quad], [p[1] for p in quad]
        if min(max(us) - min(us), max(vs) - min(vs)) < scenery.TEXTURE_MIN_PX or max(us) < 0 or max(vs) < 0 or \
                min(us) > self.width_px or min(vs) > self.height_px:
            return
        z_min = min(c[2] for c in corners)
        level = int(math.floor(math.log2(max(z_min / k.fx / scenery.SURFACE_TEXEL_M, 1e-9)) + 0.5))
        if level >= scenery.SURFACE_LEVELS:
            return
        level = max(level, 0)
        tex = surf.texture.levels[level]
        texel = scenery.SURFACE_TEXEL_M * 2 ** level
        c0 = (surf.s0_m % scenery.SURFACE_PERIOD_M) / texel
        c1 = c0 + (surf.s1_m - surf.s0_m) / texel
        while c1 > tex.shape[1] - 1 and level + 1 < scenery.SURFACE_LEVELS:  # a long piece: coarser
            level += 1
            tex = surf.texture.levels[level]
            texel *= 2.0
            c0, c1 = 0.5 * c0, 0.5 * c1
        if c1 > tex.shape[1] - 1:
            return
        rz = surf.height_m / texel  # may pass the texture's top: the crop below stops there
        inv = _texture_from_image(quad, c0, c1, rz)
        if inv is None:
            return
        # The quad with silhouette edges moved in (the margin, and the mask's reach beyond
        # its quad) and shared ones out, back in texture coordinates: the texture rectangle
        # inside it; and of that only what the image shows (the quad clipped to the image,
        # back in texture coordinates).
        margin = scenery.TEXTURE_MARGIN_PX + MASK_INSET_PX
        inner = _inner_quad(quad, [margin if f else -1.0 for f in surf.silhouette])
        seen = _clip_to_rect(quad, -1.0, -1.0, float(self.width_px), float(self.height_px))
        if inner is None or len(seen) < 3:
            return
        (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = inv

        def back(p: tuple[float, float]) -> tuple[float, float]:
            w = h20 * p[0] + h21 * p[1] + h22
            return (h00 * p[0] + h01 * p[1] + h02) / w, (h10 * p[0] + h11 * p[1] + h12) / w

        b_in = [back(p) for p in inner]
        b_seen = [back(p) for p in seen]
        vis_j = [p[0] for p in b_seen]
        vis_i = [p[1] for p in b_seen]
        j0 = max(0, math.ceil(max(b_in[0][0], b_in[3][0], min(vis_j) - 1.0)))
        j1 = min(tex.shape[1] - 1, math.floor(min(b_in[1][0], b_in[2][0], max(vis_j) + 1.0)))
        i0 = max(0, math.ceil(max(b_in[0][1], b_in[1][1], min(vis_i) - 1.0)))
        i1 = min(tex.shape[0] - 1, math.floor(min(b_in[2][1], b_in[3][1], max(vis_i) + 1.0)))
        if j1 - j0 < 2 or i1 - i0 < 2:
            return
        # Where the texture rectangle [j0, j1] x [i0, i1] lands in the image (the forward
        # map, texture -> image, is the adjugate of inv): the pixels to write.
        f00, f01, f02 = h11 * h22 - h12 * h21, h02 * h21 - h01 * h22, h01 * h12 - h02 * h11
        f10, f11, f12 = h12 * h20 - h10 * h22, h00 * h22 - h02 * h20, h02 * h10 - h00 * h12
        f20, f21, f22 = h10 * h21 - h11 * h20, h01 * h20 - h00 * h21, h00 * h11 - h01 * h10
        rect = []
        for tj, ti in ((j0, i0), (j1, i0), (j1, i1), (j0, i1)):
            w = f20 * tj + f21 * ti + f22
            if abs(w) < 1e-12:
                return
            rect.append(((f00 * tj + f01 * ti + f02) / w, (f10 * tj + f11 * ti + f12) / w))
        xs, ys = [p[0] for p in rect], [p[1] for p in rect]
        bx0, by0 = max(0, int(math.floor(min(xs)))), max(0, int(math.floor(min(ys))))
        bx1 = min(self.width_px, int(math.ceil(max(xs))) + 1)
        by1 = min(self.height_px, int(math.ceil(max(ys))) + 1)
        if bx1 - bx0 < 2 or by1 - by0 < 2:
            return
        # The crop: the rectangle and a texel round it where the texture has one; the mask's
        # pixels beyond that blend in the border, the surface's flat colour (BORDER_CONSTANT:
        # what maps outside the crop costs next to nothing, where REPLICATE is 20x slower).
        ci0, ci1 = max(0, i0 - 1), min(tex.shape[0] - 1, i1 + 1)
        cj0, cj1 = max(0, j0 - 1), min(tex.shape[1] - 1, j1 + 1)
        # Shading and haze, out = texel * factor * t + (1 - t) * airlight: the gain on the
        # crop, the offset (integers: a fractional one makes cv2.add 60x slower) on its warp.
        factor, t = surf.shade
        gain = factor * t
        crop = self._scratch(0, ci1 - ci0 + 1, cj1 - cj0 + 1)
        cv2.convertScaleAbs(tex[ci0:ci1 + 1, cj0:cj1 + 1], dst=crop, alpha=gain)
        mean_b, mean_g, mean_r = (min(255.0, gain * c) for c in surf.texture.mean_bgr.tolist())
        flat = (mean_b, mean_g, mean_r, 0.0)
        off_b, off_g, off_r = (round((1.0 - t) * c) for c in self._airlight_bgr)
        # ROI pixel -> image pixel -> texture -> crop pixel.
        a0, a1, a2 = h00 - cj0 * h20, h01 - cj0 * h21, h02 - cj0 * h22
        b0, b1, b2 = h10 - ci0 * h20, h11 - ci0 * h21, h12 - ci0 * h22
        m = np.array([[a0, a1, a0 * bx0 + a1 * by0 + a2], [b0, b1, b0 * bx0 + b1 * by0 + b2],
                      [h20, h21, h20 * bx0 + h21 * by0 + h22]])
        bw, bh = bx1 - bx0, by1 - by0
        warped = self._scratch(1, bh, bw)
        cv2.warpPerspective(crop, m, (bw, bh), dst=warped, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=flat)
        cv2.add(warped, (off_b, off_g, off_r, 0), dst=warped)
        # Written through a mask of that quad (BORDER_TRANSPARENT, which writes only
        # the pixels that map into the crop, is 2x slower for three channels).
        mask = self._mask_scratch(bh, bw)
        mask[:] = 0
        fixed = np.array([(round((x - bx0) * _SCALE), round((y - by0) * _SCALE)) for x, y in rect], np.int32)
        cv2.fillConvexPoly(mask, fixed, 255, cv2.LINE_8, _SHIFT)
        cv2.copyTo(warped, mask, img[by0:by1, bx0:bx1])

    def _scratch(self, which: int, h: int, w: int) -> np.ndarray:
        """A contiguous (h, w, 3) view of reused buffer ``which`` (0: the texture crop, 1:
        its warp; OpenCV's arithmetic on a contiguous array is up to 10x faster)."""
        n = h * w * 3
        if len(self._bufs[which]) < n:
            self._bufs[which] = np.empty(2 * n, np.uint8)
        return self._bufs[which][:n].reshape(h, w, 3)

    def _mask_scratch(self, h: int, w: int) -> np.ndarray:
        if len(self._mask_buf) < h * w:
            self._mask_buf = np.empty(2 * h * w, np.uint8)
        return self._mask_buf[:h * w].reshape(h, w)


class _PolygonFiller:
    """Fills obstacle polygons into the frame, in order, with exact anti-aliased edges
    (module docstring), each textured straight after its fill."""

    def __init__(self, intrinsics: Intrinsics, texturer: _SurfaceTexturer | None):
        self.intrinsics = intrinsics
        self.width_px, self.height_px = intrinsics.width_px, intrinsics.height_px
        self.texturer = texturer

    def fill(self, img: np.ndarray, polys: list[Polygon]) -> None:
        """Clip to the near plane, project, move silhouette edges in (AA_GROWTH_PX),
        clip to just outside the image (OpenCV's fill time grows with the polygon's
        extent, even off-image) and fill, in order; a textured polygon's texture is
        warped inside its fill straight after it."""
        if not polys:
            return
        k = self.intrinsics
        pts = np.concatenate([p[0] for p in polys])
        flags = np.concatenate([p[1] for p in polys])
        poly = np.repeat(np.arange(len(polys)), [len(p[0]) for p in polys])
        if pts[:, 2].min() < NEAR_PLANE_M:
            pts, flags, poly = _clip_polygons(pts, flags, poly, pts[:, 2] - NEAR_PLANE_M)
        pts, flags, poly = _drop_degenerate(pts, flags, poly)
        if not len(pts):
            return
        z = pts[:, 2]
        uv = np.stack([k.fx * pts[:, 0] / z + k.cx, k.fy * pts[:, 1] / z + k.cy], axis=1)
        np.clip(uv, -1.0e7, 1.0e7, out=uv)
        starts = np.flatnonzero(np.concatenate([[True], poly[1:] != poly[:-1]]))
        uv = _offset_polygons(uv, np.where(flags, AA_GROWTH_PX, 0.0), starts)
        g = GUARD_PX
        for axis, limit in ((0, self.width_px - 1.0), (1, self.height_px - 1.0)):
            if len(uv) and uv[:, axis].min() < -g:
                uv, flags, poly = _clip_polygons(uv, flags, poly, uv[:, axis] + g)
            if len(uv) and uv[:, axis].max() > limit + g:
                uv, flags, poly = _clip_polygons(uv, flags, poly, limit + g - uv[:, axis])
        uv, flags, poly = _drop_degenerate(uv, flags, poly)
        if not len(uv):
            return
        fixed = np.rint(uv * _SCALE).astype(np.int32)
        starts = np.flatnonzero(np.concatenate([[True], poly[1:] != poly[:-1]]))
        for s0, s1 in zip(starts, np.append(starts[1:], len(fixed)), strict=True):
            item = polys[poly[s0]]
            cv2.fillPoly(img, [fixed[s0:s1]], item[2], cv2.LINE_AA, _SHIFT)
            if self.texturer is not None:
                for surf in item[3]:
                    self.texturer.draw(img, surf)


class _CylinderPolygons:
    """A cylinder's polygons: Lambert-shaded vertical strips of its near side (each with
    its textured quad) and its top face when seen from above."""

    def __init__(self, intrinsics: Intrinsics, shading: _Shading, range_m: float):
        self.fx = float(intrinsics.fx)
        self.shading = shading
        self.range_m = range_m

    def add(self, cyl, pose: CameraPose, rot: np.ndarray, origin: np.ndarray, gain: float,
            items: list[tuple[float, list[Polygon]]]) -> None:
        """Append (distance, polygons) for ``cyl`` if it can be in view."""
        dn, de = cyl.north_m - pose.north_m, cyl.east_m - pose.east_m
        rho, r = math.hypot(dn, de), cyl.radius_m
        if rho - r > self.range_m:
            return
        lam = math.atan2(de, dn)
        beta = math.asin(min(1.0, r / rho))
        rel = math.remainder(lam - pose.heading_rad, math.tau)
        if abs(rel) - beta > 0.5 * math.pi:
            return  # wholly behind: no part can be within the field of view
        width_px = 2.0 * beta * self.fx
        n_arc = int(min(48, max(8, width_px / 3.0)))
        delta = np.linspace(-beta, beta, n_arc + 1)
        d = rho * np.cos(delta) - np.sqrt(np.maximum(r * r - (rho * np.sin(delta)) ** 2, 0.0))
        ang = lam + delta
        near_n = pose.north_m + d * np.cos(ang)
        near_e = pose.east_m + d * np.sin(ang)
        h = cyl.height_m
        albedo = gain * ALBEDO_VARIATION[cyl.index % len(ALBEDO_VARIATION)]
        cam_bottom = (np.stack([near_n, near_e, np.zeros_like(near_n)], axis=1) - origin) @ rot.T
        cam_top = cam_bottom + rot[:, 2] * (-h)
        above_top = pose.altitude_m > h
        n_strips = 1 if width_px < MIN_STRIPED_PX else CYLINDER_STRIPS
        bounds = np.linspace(0, n_arc, n_strips + 1).round().astype(int)
        textured = self.shading.textured
        texture = self.shading.cylinder_texture(r) if textured else None
        # Distance round the surface, increasing left to right in the image (for the texture).
        s_arc = (-r * np.unwrap(np.arctan2(near_e - cyl.east_m, near_n - cyl.north_m))).tolist() if textured else None
        bottom_l, top_l = (cam_bottom.tolist(), cam_top.tolist()) if textured else ([], [])
        polys: list[Polygon] = []
        for s in range(n_strips):
            i0, i1 = bounds[s], bounds[s + 1]
            m = n_arc // 2 if n_strips == 1 else (i0 + i1) // 2
            normal = np.array([near_n[m] - cyl.north_m, near_e[m] - cyl.east_m, 0.0]) / r
            colour, shade = self.shading.shade(CYLINDER_BGR, texture, albedo * self.shading.lambert(normal),
                                               float(d[m]))
            bottom = cam_bottom[i0:i1 + 1]
            top = cam_top[i0:i1 + 1][::-1]
            pts = np.concatenate([bottom, top])
            nb = len(bottom)
            flags = np.empty(len(pts), dtype=bool)
            flags[: nb - 1] = _SILHOUETTE  # bottom arc
            flags[nb - 1] = _SILHOUETTE if s == n_strips - 1 else _SHARED  # side at the arc's end
            flags[nb: len(pts) - 1] = not above_top  # top arc; under the top face if seen from above
            flags[len(pts) - 1] = _SILHOUETTE if s == 0 else _SHARED  # side at the arc's start
            surf = None
            if shade is not None and texture is not None and s_arc is not None:
                surf = _surface_quad(texture, bottom_l[i0], bottom_l[i1], top_l[i1], top_l[i0], s_arc[i0], s_arc[i1], h,
                                     (True, s == n_strips - 1, not above_top, s == 0), shade)
            polys.append((pts, flags, colour, () if surf is None else (surf,)))
        if above_top:
            th = np.linspace(0.0, math.tau, 49)[:-1]
            disk = np.stack([cyl.north_m + r * np.cos(th), cyl.east_m + r * np.sin(th), np.full_like(th, -h)], axis=1)
            top_texture = self.shading.texture("concrete") if textured else None
            lit = albedo * self.shading.lambert(np.array([0.0, 0.0, -1.0]))
            colour, _ = self.shading.shade(CYLINDER_BGR, top_texture, lit, math.hypot(rho, pose.altitude_m - h))
            polys.append(((disk - origin) @ rot.T, np.ones(len(th), dtype=bool), colour, ()))
        items.append((rho - r, polys))


class _WallPolygons:
    """A wall's polygons: its part within range cut in pieces (painter's order), each one
    flat shade with a textured quad per segment."""

    def __init__(self, shading: _Shading, range_m: float):
        self.shading = shading
        self.range_m = range_m
        self.growth = TEXTURED_PIECE_GROWTH if shading.textured else 0.0

    def add(self, wall: _WallChunks, pose: CameraPose, rot: np.ndarray, origin: np.ndarray, gain: float,
            items: list[tuple[float, list[Polygon]]]) -> None:
        """Append (distance, polygons) for each piece of ``wall`` that can be in view."""
        cam = np.array([pose.north_m, pose.east_m])
        r = self.range_m
        near = np.hypot(*(wall.chunk_center - cam).T) <= wall.chunk_radius + r
        if not near.any():
            return
        idx = np.concatenate([np.arange(i * wall.chunk, min(len(wall.a), (i + 1) * wall.chunk))
                              for i in np.flatnonzero(near).tolist()])
        a, b = wall.a[idx] - cam, wall.b[idx] - cam
        d = b - a
        qa = np.einsum("ij,ij->i", d, d)
        qb = 2.0 * np.einsum("ij,ij->i", d, a)
        qc = np.einsum("ij,ij->i", a, a) - r * r
        disc = qb * qb - 4.0 * qa * qc
        hit = disc > 0.0
        sq = np.sqrt(np.where(hit, disc, 0.0))
        t_lo = np.maximum((-qb - sq) / (2.0 * qa), 0.0)
        t_hi = np.minimum((-qb + sq) / (2.0 * qa), 1.0)
        keep = hit & (t_lo < t_hi)
        if not keep.any():
            return
        seg = np.flatnonzero(keep)
        # Runs of segments joined end to end inside the circle.
        joined = (np.diff(idx[seg]) == 1) & (t_hi[seg[:-1]] >= 1.0) & (t_lo[seg[1:]] <= 0.0)
        starts = np.concatenate([[0], np.flatnonzero(~joined) + 1])
        ends = np.concatenate([starts[1:], [len(seg)]])
        albedo = gain * ALBEDO_VARIATION[wall.index % len(ALBEDO_VARIATION)]
        forward = np.array([math.cos(pose.heading_rad), math.sin(pose.heading_rad)])
        up = rot[:, 2] * (-wall.height_m)  # the wall's height as a camera-frame vector
        texture = self.shading.texture(scenery.surface_material("wall")) if self.shading.textured else None
        for s0, s1 in zip(starts, ends, strict=True):
            run = seg[s0:s1]
            pts = np.concatenate([
                (a[run[0]] + t_lo[run[0]] * d[run[0]])[None],
                b[run[:-1]],
                (a[run[-1]] + t_hi[run[-1]] * d[run[-1]])[None],
            ])
            if len(pts) > 2:
                pts = cv2.approxPolyDP(pts.astype(np.float32).reshape(-1, 1, 2), WALL_SIMPLIFY_M, False)
                pts = pts.reshape(-1, 2).astype(np.float64)
            pts, bounds, cut = _wall_pieces(pts, self.growth)
            ahead = pts @ forward > 0.0
            bottom = (np.column_stack([pts + cam, np.zeros(len(pts))]) - origin) @ rot.T
            top = bottom + up
            s_along = None
            bottom_l, top_l = [], []
            if texture is not None:  # distance along the wall of each vertex
                run_s0 = wall.s0_m[idx[run[0]]] + t_lo[run[0]] * math.sqrt(qa[run[0]])
                s_along = (run_s0 + np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])).tolist()
                bottom_l, top_l = bottom.tolist(), top.tolist()
            for (i0, i1), start_cut, end_cut in zip(bounds, cut[:-1], cut[1:], strict=True):
                if not ahead[i0:i1 + 1].any():
                    continue  # wholly behind the aircraft: outside any field of view < 180 deg
                mid = pts[(i0 + i1) // 2] if i1 - i0 > 1 else 0.5 * (pts[i0] + pts[i1])
                normal = wall.normal_ne if float(wall.normal_ne @ -mid) > 0.0 else -wall.normal_ne
                dist = math.hypot(mid[0], mid[1])
                lit = albedo * self.shading.lambert(np.array([normal[0], normal[1], 0.0]))
                colour, shade = self.shading.shade(WALL_BGR, texture, lit, dist)
                m = i1 - i0 + 1
                # Outline: top edge along the piece, down its end, bottom edge back, up its start.
                outline = np.concatenate([top[i0:i1 + 1], bottom[i0:i1 + 1][::-1]])
                flags = np.ones(2 * m, dtype=bool)
                flags[m - 1] = not end_cut
                flags[2 * m - 1] = not start_cut
                surfs = []
                if shade is not None and texture is not None and s_along is not None and \
                        i1 - i0 <= MAX_TEXTURED_SEGMENTS:
                    for j in range(i0, i1):
                        surf = _surface_quad(texture, bottom_l[j], bottom_l[j + 1], top_l[j + 1], top_l[j],
                                             s_along[j], s_along[j + 1], wall.height_m,
                                             (True, j + 1 == i1 and not end_cut, True, j == i0 and not start_cut),
                                             shade)
                        if surf is not None:
                            surfs.append(surf)
                items.append((dist, [(outline, flags, colour, tuple(surfs))]))


NOISE_PAD_PX = 64
"""The noise bank is this much larger than the frame both ways: a frame reads it at a
random offset in [0, NOISE_PAD_PX) along each axis."""


@lru_cache(maxsize=8)
def _noise_bank(seed: int, sigma: float, height_px: int, width_px: int) -> tuple[np.ndarray, np.ndarray, int]:
    """The noise bank of one camera (module docstring): its positive and negative parts as
    uint8 images (read-only) and the pad. Drawing it costs about 20 ms a camera, so it is
    kept per (seed, sigma, size): renderers of the same seed and camera share it."""
    bank_rng = np.random.default_rng(seed)
    shape = (height_px + NOISE_PAD_PX, width_px + NOISE_PAD_PX, 3)
    noise = np.rint(bank_rng.normal(0.0, sigma, shape))
    noise = np.clip(noise, -255, 255)
    pos, neg = np.maximum(noise, 0).astype(np.uint8), np.maximum(-noise, 0).astype(np.uint8)
    pos.flags.writeable = neg.flags.writeable = False
    return pos, neg, NOISE_PAD_PX


class _ImageEffects:
    """Exposure (with its per-frame random change), blur and sensor noise (module docstring)."""

    def __init__(self, camera_cfg: cfg.Camera, sensor_cfg: cfg.Sensor, intrinsics: Intrinsics):
        self._gain = camera_cfg.exposure_gain
        self._jitter = camera_cfg.exposure_jitter
        self._blur_px = camera_cfg.blur_px
        self.height_px, self.width_px = intrinsics.height_px, intrinsics.width_px
        self._noise = None
        if camera_cfg.noise_sigma > 0.0:
            self._noise = _noise_bank(sensor_cfg.seed + 7919, float(camera_cfg.noise_sigma), self.height_px,
                                      self.width_px)

    def gain(self, rng: np.random.Generator) -> float:
        """This frame's exposure gain (drawn first, before anything else of the frame)."""
        return self._gain * (1.0 + self._jitter * rng.uniform(-1.0, 1.0)) if self._jitter > 0.0 else self._gain

    def apply(self, img: np.ndarray, gain: float, rng: np.random.Generator) -> None:
        """Scale ``img`` by ``gain`` (1 to leave it), then blur, then add noise, in place."""
        if gain != 1.0:
            cv2.convertScaleAbs(img, dst=img, alpha=gain)
        if self._blur_px > 0.0:
            cv2.GaussianBlur(img, (0, 0), self._blur_px, dst=img)
        if self._noise is not None:
            pos, neg, pad = self._noise
            dy, dx = rng.integers(0, pad, size=2)
            h, w = self.height_px, self.width_px
            cv2.add(img, pos[dy:dy + h, dx:dx + w], dst=img)
            cv2.subtract(img, neg[dy:dy + h, dx:dx + w], dst=img)


class Renderer:
    """Draws (H, W, 3) uint8 BGR frames of ``world`` from a :class:`CameraPose`.

    ``camera.scene`` selects the look: ``flat`` (module docstring) or ``textured``
    (sitl.scenery: haze, textured ground, sky and clouds, horizon terrain, textured
    surfaces; every obstacle drawn up to where haze hides it, walls whole). The parts:
    the background (:class:`sitl.scenery.Background` or the flat one), the obstacles'
    polygons (cylinders, walls) in painter's order, the polygon fill with its surface
    textures, and the image effects.
    """

    def __init__(self, camera_cfg: cfg.Camera, sensor_cfg: cfg.Sensor, world):
        self.intrinsics = renderer_intrinsics(camera_cfg, sensor_cfg)
        k = self.intrinsics
        self.width_px, self.height_px = k.width_px, k.height_px
        self.mount_pitch_rad = camera_cfg.mount_pitch_rad
        self.textured = camera_cfg.scene == "textured"
        self._background = scenery.Background(camera_cfg, k) if self.textured else None
        self._flat = _FlatBackground(k) if self._background is None else None
        if self._background is not None:
            range_m = self._background.ground_limit_m
            atmosphere: scenery.Atmosphere | None = self._background.atmosphere
            texturer: _SurfaceTexturer | None = _SurfaceTexturer(k, self._background.atmosphere.airlight_bgr)
        else:
            range_m, atmosphere, texturer = sensor_cfg.detection_range_m, None, None
        self._shading = _Shading(camera_cfg, atmosphere)
        self._cylinder_polygons = _CylinderPolygons(k, self._shading, range_m)
        self._wall_polygons = _WallPolygons(self._shading, range_m)
        self._filler = _PolygonFiller(k, texturer)
        self._effects = _ImageEffects(camera_cfg, sensor_cfg, k)
        self._cylinders = tuple(world.cylinders)
        self._walls = tuple(_wall_chunks(w) for w in world.walls)
        self._rng = np.random.default_rng(sensor_cfg.seed)

    def camera_from_ned(self, pose: CameraPose) -> np.ndarray:
        """3x3 rotation taking an NED vector to camera axes at this pose (with the mount pitch)."""
        c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
        r_z = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        return _CAMERA_FROM_BODY @ mount_from_level(pose.roll_rad, pose.pitch_rad, self.mount_pitch_rad) @ r_z

    def render(self, pose: CameraPose, rng: np.random.Generator | None = None) -> np.ndarray:
        """One frame at ``pose``. Returns a new array (the renderer keeps no reference).

        Raises ValueError for a non-finite pose or one not above the ground.
        """
        values = (pose.north_m, pose.east_m, pose.altitude_m, pose.heading_rad, pose.roll_rad, pose.pitch_rad)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"render: the camera pose must be finite, got {pose}")
        if pose.altitude_m <= 0.0:
            raise ValueError(f"render: the camera must be above the ground, got altitude {pose.altitude_m} m")
        rng = self._rng if rng is None else rng
        gain = self._effects.gain(rng)
        # The background (flat: the sky; textured: the canvas's warp) covers every pixel
        # before anything else is drawn, so the frame is drawn into a new array (cheaper
        # than copying a kept one out at the end).
        img = np.empty((self.height_px, self.width_px, 3), np.uint8)
        rot = self.camera_from_ned(pose)
        origin = np.array([pose.north_m, pose.east_m, -pose.altitude_m])
        # Flat: the exposure gain scales every colour; textured: the finished frame.
        colour_gain = 1.0 if self.textured else gain
        if self._background is not None:
            self._background.draw(img, rot, pose.north_m, pose.east_m, pose.altitude_m)
        elif self._flat is not None:
            self._flat.draw(img, rot, gain)
        inside = self._inside_cylinder(pose)
        if inside is not None:
            shade = ALBEDO_VARIATION[inside.index % len(ALBEDO_VARIATION)]
            if self.textured:
                base = self._shading.cylinder_texture(inside.radius_m).mean_bgr
                img[:] = tuple(float(min(255.0, c * shade * TEXTURED_AMBIENT)) for c in base)
            else:
                img[:] = _colour(CYLINDER_BGR, colour_gain * shade * AMBIENT)
        else:
            items: list[tuple[float, list[Polygon]]] = []
            for cyl in self._cylinders:
                self._cylinder_polygons.add(cyl, pose, rot, origin, colour_gain, items)
            for wall in self._walls:
                self._wall_polygons.add(wall, pose, rot, origin, colour_gain, items)
            items.sort(key=lambda it: -it[0])
            self._filler.fill(img, [p for _, polys in items for p in polys])
        self._effects.apply(img, gain if self.textured else 1.0, rng)
        return img

    def _inside_cylinder(self, pose: CameraPose):
        for cyl in self._cylinders:
            if math.hypot(cyl.north_m - pose.north_m, cyl.east_m - pose.east_m) <= cyl.radius_m and \
                    pose.altitude_m <= cyl.height_m:
                return cyl
        return None


def _wall_pieces(pts: np.ndarray, growth: float = 0.0) -> tuple[np.ndarray, list[tuple[int, int]], list[bool]]:
    """Cut a camera-relative polyline into pieces: where its bearing reverses (so each
    piece's outline is a simple polygon) and so that none is longer than WALL_PIECE_M,
    or, with ``growth`` > 0, than max(WALL_PIECE_M, growth x its distance from the camera)
    (far pieces need less painter's-order resolution).

    Returns the polyline with the cut points inserted, each piece's first and last
    vertex index, and for each piece boundary (len(pieces) + 1 of them) whether it is a
    length cut: a split made only for painter's order, an edge shared with the
    neighbouring piece, not a silhouette (the polyline's own ends and the bearing
    reversals are silhouettes).
    """
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    cross = pts[:-1, 0] * pts[1:, 1] - pts[:-1, 1] * pts[1:, 0]
    turn_s = set(s[np.flatnonzero(np.sign(cross[1:]) * np.sign(cross[:-1]) < 0) + 1].tolist())
    length = float(s[-1])
    if growth > 0.0:
        dist = np.hypot(pts[:, 0], pts[:, 1])
        cut_at: list[float] = []
        at = 0.0
        while True:
            at += max(WALL_PIECE_M, growth * float(np.interp(at, s, dist)))
            if at >= length - 1e-9:
                break
            cut_at.append(at)
        cut_s = set(cut_at)
    else:
        n_cut = int(math.ceil(length / WALL_PIECE_M))
        cut_s = set(np.linspace(0.0, length, n_cut + 1)[1:-1].tolist()) if n_cut > 1 else set()
    # Sorted sets of plain floats: np.union1d and np.isin cost more on a few dozen values.
    new_s = np.array(sorted(cut_s.union(s.tolist())))
    out = np.column_stack([np.interp(new_s, s, pts[:, 0]), np.interp(new_s, s, pts[:, 1])])
    marks = sorted(turn_s.union(cut_s, (0.0, length)))
    idx = np.searchsorted(new_s, marks).tolist()
    is_cut = [m in cut_s and m not in turn_s for m in marks]
    bounds: list[tuple[int, int]] = []
    cuts = [is_cut[0]]
    for k, (i0, i1) in enumerate(itertools.pairwise(idx)):
        if i1 > i0:
            bounds.append((i0, i1))
            cuts.append(is_cut[k + 1])
    return out, bounds, cuts


def _colour(bgr: tuple[float, float, float], factor: float) -> tuple[float, float, float]:
    b, g, r = (min(255.0, max(0.0, c * factor)) for c in bgr)
    return b, g, r


# ----------------------------------------------------------------------- vision sensor


class VisionSensor:
    """The in-process vision sensor: renders the true pose, runs the companion's
    vision pipeline, returns its Measurement (same call as sitl.sensors.GeometricSensor).

    The camera is where the aircraft is, with its heading, roll and pitch: ``state`` is
    any aircraft state with ``north_m, east_m, heading_rad, roll_rad``; its
    ``pitch_rad``, ``altitude_m`` and ``airspeed_m_s`` are used when it has them
    (sitl.dynamics' in-process AircraftState has none: the autopilot holds the altitude,
    ``vehicle.altitude_m``, and the airspeed, ``vehicle.airspeed_m_s``, and the aircraft
    flies level, pitch 0). The camera's mount
    pitch is ``camera.mount_pitch_deg`` in the renderer and in the pipeline's camera
    model alike.

    The attitude handed to the pipeline with a frame is the one a companion would have,
    not the truth: the true roll and pitch ``camera.attitude_delay_ms`` before capture
    (interpolated between the states seen at earlier frames: a residual time-alignment
    error), plus Gaussian errors of ``camera.attitude_noise_deg`` (1 sigma, independent
    per frame and per angle). Both 0 by default: the exact attitude.

    The pipeline is told the renderer's pinhole (a calibration file's fx, fy, cx, cy
    without distortion: the rendered frames are undistorted). Frames are lost with
    ``sensor.dropout_probability`` (no frame is rendered then); the dropout and the
    attitude-error streams are seeded from ``sensor.seed`` apart from the image noise.
    :attr:`last_frame` and :attr:`last_overlay` hold the newest frame and what the
    pipeline saw in it, for camera.mp4 (:class:`CameraVideo`).
    """

    HISTORY_S = 1.0
    """How much attitude history is kept for the delay model, s (attitude_delay_ms <= 500)."""

    def __init__(self, config: cfg.MissionConfig, world):
        self.renderer = Renderer(config.camera, config.sensor, world)
        self.camera = CameraModel(self.renderer.intrinsics, config.camera.mount_pitch_rad)
        self.pipeline = VisionPipeline(self.camera, tracker=Tracker(config.tracker), checks=config.vision,
                                       detection_range_m=config.sensor.detection_range_m)
        self._altitude_m = config.vehicle.altitude_m
        self._airspeed_m_s = config.vehicle.airspeed_m_s
        self._p_drop = config.sensor.dropout_probability
        drop_seq, att_seq = np.random.SeedSequence(config.sensor.seed).spawn(2)
        self._drop_rng = np.random.default_rng(drop_seq)
        self._att_rng = np.random.default_rng(att_seq)
        self._delay_s = config.camera.attitude_delay_ms / 1000.0
        self._att_sigma_rad = config.camera.attitude_noise_rad
        self._history: list[tuple[float, float, float]] = []  # (time, roll, pitch), oldest first
        self.last_frame: np.ndarray | None = None

    @property
    def last_overlay(self) -> FrameOverlay | None:
        return self.pipeline.last_overlay

    def measure(self, time_s: float, state) -> Measurement | None:
        """Render and measure one frame at ``time_s``; None for a lost frame or no horizon."""
        pitch = getattr(state, "pitch_rad", 0.0)
        altitude = getattr(state, "altitude_m", self._altitude_m)
        if not (math.isfinite(time_s) and math.isfinite(state.north_m) and math.isfinite(state.east_m)
                and math.isfinite(state.heading_rad) and math.isfinite(state.roll_rad) and math.isfinite(pitch)
                and math.isfinite(altitude)):
            raise ValueError(f"measure: time and aircraft state must be finite, got t={time_s}, state={state}")
        self._remember(time_s, state.roll_rad, pitch)
        if self._p_drop > 0.0 and self._drop_rng.random() < self._p_drop:
            return None
        pose = CameraPose(state.north_m, state.east_m, altitude, state.heading_rad, state.roll_rad, pitch)
        self.last_frame = self.renderer.render(pose)
        roll_c, pitch_c = self.companion_attitude(time_s)
        airspeed = getattr(state, "airspeed_m_s", self._airspeed_m_s)
        return self.pipeline.process(self.last_frame, time_s, roll_c, pitch_c, state.heading_rad, altitude, airspeed)

    def _remember(self, time_s: float, roll_rad: float, pitch_rad: float) -> None:
        hist = self._history
        if hist and time_s <= hist[-1][0]:
            hist.clear()  # time went back: a new flight
        hist.append((time_s, roll_rad, pitch_rad))
        while len(hist) > 2 and hist[1][0] < time_s - self.HISTORY_S:
            hist.pop(0)

    def companion_attitude(self, time_s: float) -> tuple[float, float]:
        """(roll, pitch) paired with the frame captured at ``time_s`` (class docstring)."""
        hist = self._history
        roll, pitch = hist[-1][1], hist[-1][2]
        if self._delay_s > 0.0:
            t = time_s - self._delay_s
            if t <= hist[0][0]:
                roll, pitch = hist[0][1], hist[0][2]
            else:
                for (t0, r0, p0), (t1, r1, p1) in zip(hist[-2::-1], hist[:0:-1], strict=True):
                    if t0 <= t:
                        w = (t - t0) / (t1 - t0)
                        roll, pitch = r0 + w * (r1 - r0), p0 + w * (p1 - p0)
                        break
        if self._att_sigma_rad > 0.0:
            e_roll, e_pitch = self._att_rng.normal(0.0, self._att_sigma_rad, 2)
            roll, pitch = roll + float(e_roll), pitch + float(e_pitch)
        return roll, pitch


class CameraVideo:
    """camera.mp4: the vision sensor's frames with overlays (companion.vision.overlay).

    ``add`` draws one frame; call it once per camera frame (:meth:`add_newest` skips a
    frame already written). Written with OpenCV's 'mp4v' codec at ``fps``. Use as a
    context manager, or call :meth:`close`.
    """

    def __init__(self, path, camera: CameraModel, fps: float):
        if not (math.isfinite(fps) and fps > 0.0):
            raise ValueError(f"CameraVideo: fps must be positive, got {fps}")
        self.path = str(path)
        self.camera = camera
        size = (camera.width_px, camera.height_px)
        self._writer = cv2.VideoWriter(self.path, cv2.VideoWriter.fourcc(*"mp4v"), float(fps), size)
        if not self._writer.isOpened():
            raise OSError(f"{self.path}: cannot open an mp4v video writer (check the directory exists and is writable)")
        self.frames = 0
        self._last_time_s: float | None = None

    def add(self, frame_bgr: np.ndarray, overlay: FrameOverlay | None, *, mode: str | None = None,
            eta_d_rad: float | None = None, eta_hat_rad: float | None = None, target_id: int | None = None) -> None:
        self._writer.write(draw_overlay(frame_bgr, self.camera, overlay, mode=mode, eta_d_rad=eta_d_rad,
                                        eta_hat_rad=eta_hat_rad, target_id=target_id))
        self.frames += 1

    def add_newest(self, sensor: VisionSensor, *, mode: str | None = None, eta_d_rad: float | None = None,
                   eta_hat_rad: float | None = None, target_id: int | None = None) -> bool:
        """Write the sensor's newest frame if not written yet; True if one was written."""
        overlay = sensor.last_overlay
        if sensor.last_frame is None or overlay is None or overlay.time_s == self._last_time_s:
            return False
        self._last_time_s = overlay.time_s
        self.add(sensor.last_frame, overlay, mode=mode, eta_d_rad=eta_d_rad, eta_hat_rad=eta_hat_rad,
                 target_id=target_id)
        return True

    def close(self) -> None:
        self._writer.release()

    def __enter__(self) -> CameraVideo:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class RendererSource:
    """The renderer as a camera source (companion.vision.sources.FrameSource): one frame
    per (time_s, pose) of ``poses``, then None. The in-process adapter, in sitl because
    companion never imports sitl."""

    def __init__(self, renderer: Renderer, poses):
        self.renderer = renderer
        self._poses = iter(poses)
        self._seq = 0

    def read(self) -> Frame | None:
        if self._poses is None:
            return None
        try:
            time_s, pose = next(self._poses)
        except StopIteration:
            self._poses = None
            return None
        frame = Frame(image=self.renderer.render(pose), time_s=float(time_s), seq=self._seq,
                      arrival_monotonic=time.perf_counter())
        self._seq += 1
        return frame

    def close(self) -> None:
        self._poses = None
