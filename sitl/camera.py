"""The SITL's camera: renders what a strapdown camera on the aircraft sees, from truth.

Geometry (frames as companion.vision.camera_model): the camera looks along body x, so
the image rolls and pitches with the aircraft; NED -> body is 3-2-1 yaw/pitch/roll;
camera x right (body y), y down (body z), z forward (body x); an ideal pinhole
``u = fx X/Z + cx, v = fy Y/Z + cy`` with the intrinsics of the configured camera (FOV
and resolution, or a calibration file's fx, fy, cx, cy: the renderer draws straight
lines, so it ignores a calibration's distortion, and the vision sensor below is told
so).

Scene: sky above and an infinite flat ground below the horizon; vertical cylinders of
finite height, Lambert-shaded in vertical strips, with a lit top face when seen from
above; walls as vertical planes of finite height, one flat shade per wall. Visibility
follows the geometric sensor: a cylinder is drawn iff its nearest surface point lies
within ``sensor.detection_range_m``; a wall only for its part inside the detection
circle, so its visible end, where it leaves the circle, is the paper's virtual
obstacle. Obstacles are drawn far to near (painter's order; walls in pieces of at most
:data:`WALL_PIECE_M` so that a wall and a cylinder in front of it are ordered locally).

Rendering is OpenCV polygon fills with anti-aliasing and 1/256-pixel vertex precision.
OpenCV's anti-aliased fill covers the polygon grown by about :data:`AA_GROWTH_PX` on
every side (measured: 0.60-0.70 px perpendicular to the edge, for any edge direction),
so every silhouette edge is moved inward by that much before filling: the rendered
coverage then puts each edge where the geometry says, to a few hundredths of a pixel.
Edges shared by two polygons of one object (shading strips) are not moved, so the
later polygon overlaps the earlier one and no background shows through the seam.

Optional image effects (companion.config.Camera): exposure (a gain on every colour,
with an optional per-frame random change), Gaussian blur, and additive per-channel
Gaussian noise. Noise is drawn from a bank precomputed for the configured sigma and
read at a random offset each frame, so a frame costs two saturating adds instead of
a million random draws. Everything random comes from the ``rng`` passed to
:meth:`Renderer.render` (default: one seeded with ``sensor.seed``): same seed, same
frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion import config as cfg
from companion.vision.camera_model import CameraModel, Intrinsics, body_from_level

AA_GROWTH_PX = 0.65
"""How far OpenCV's LINE_AA polygon fill reaches beyond the true edge, px (see docstring)."""
NEAR_PLANE_M = 0.2
"""Geometry nearer than this in front of the camera is clipped away."""
CYLINDER_STRIPS = 8
"""Shading strips of a cylinder at least MIN_STRIPED_PX wide: the surface normal turns by
at most 180/8 deg per strip, so the Lambert step between strips is under 5 grey levels,
far below any edge threshold. Narrower cylinders are drawn in one flat shade."""
MIN_STRIPED_PX = 24.0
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
SUN_AZIMUTH_RAD = math.radians(135.0)
SUN_ELEVATION_RAD = math.radians(50.0)
AMBIENT = 0.6
DIFFUSE = 0.3

_SUN_NED = np.array([
    math.cos(SUN_ELEVATION_RAD) * math.cos(SUN_AZIMUTH_RAD),
    math.cos(SUN_ELEVATION_RAD) * math.sin(SUN_AZIMUTH_RAD),
    -math.sin(SUN_ELEVATION_RAD),
])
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
    return CameraModel.from_config(camera_cfg, sensor_cfg).intrinsics.without_distortion()


def _lambert(normal_ned: np.ndarray) -> float:
    return AMBIENT + DIFFUSE * max(0.0, float(normal_ned @ _SUN_NED))


def _offset_polygons(pts: np.ndarray, inward_px: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Move each polygon edge inward by ``inward_px`` (one value per edge, edge i running
    from vertex i to the next vertex of its polygon); new vertices at the intersections
    of consecutive moved edges (a parallel pair just shifts). ``pts`` holds the polygons'
    vertices back to back, polygon k starting at ``starts[k]``. Vectorised over all."""
    n_pts = len(pts)
    ends = np.append(starts[1:], n_pts)
    idx = np.arange(n_pts)
    poly = np.repeat(np.arange(len(starts)), ends - starts)
    nxt = idx + 1
    nxt[ends - 1] = starts
    prv = idx - 1
    prv[starts] = ends - 1
    q = pts[nxt]
    d = q - pts
    length = np.hypot(d[:, 0], d[:, 1])
    length[length == 0.0] = 1.0
    area2 = np.add.reduceat(pts[:, 0] * q[:, 1] - q[:, 0] * pts[:, 1], starts)
    # Inward normal: the edge direction turned towards the interior (its left for a
    # polygon of positive signed area).
    sign = np.where(area2 > 0.0, 1.0, -1.0)[poly] / length
    n = np.stack([-d[:, 1] * sign, d[:, 0] * sign], axis=1)
    c = n[:, 0] * pts[:, 0] + n[:, 1] * pts[:, 1] + inward_px  # moved line i: n_i . x = c_i
    n_prev, c_prev, in_prev = n[prv], c[prv], inward_px[prv]
    det = n_prev[:, 0] * n[:, 1] - n_prev[:, 1] * n[:, 0]
    ok = np.abs(det) > 1e-6
    safe = np.where(ok, det, 1.0)
    x = (c_prev * n[:, 1] - c * n_prev[:, 1]) / safe
    y = (n_prev[:, 0] * c - n[:, 0] * c_prev) / safe
    shift = np.abs(inward_px) + np.abs(in_prev)
    # A near-reversal (spike) would send the intersection far away: just shift instead.
    ok &= np.hypot(x - pts[:, 0], y - pts[:, 1]) <= 4.0 * shift + 1e-9
    out = pts + n * inward_px[:, None]
    out[ok, 0] = x[ok]
    out[ok, 1] = y[ok]
    return out


def _clip_near(pts: np.ndarray, silhouette: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sutherland-Hodgman clip of a camera-frame polygon to z >= NEAR_PLANE_M.

    ``silhouette[i]`` flags edge i (pts[i] -> pts[i+1]); each output edge keeps the flag
    of the input edge it lies on, and the new edge along the near plane is not a
    silhouette (it projects far outside the image).
    """
    z = pts[:, 2]
    inside = z >= NEAR_PLANE_M
    if inside.all():
        return pts, silhouette
    if not inside.any():
        return pts[:0], silhouette[:0]
    out_pts, out_flags = [], []
    n = len(pts)
    for i in range(n):
        j = (i + 1) % n
        if inside[i] or inside[j]:
            if inside[i]:
                out_pts.append(pts[i])
                out_flags.append(silhouette[i])  # edge i, or its part up to the exit point
            if inside[i] != inside[j]:
                t = (NEAR_PLANE_M - z[i]) / (z[j] - z[i])
                out_pts.append(pts[i] + t * (pts[j] - pts[i]))
                # Exit point: the edge that follows runs along the near plane. Entry
                # point: the edge that follows is the rest of edge i.
                out_flags.append(_SHARED if inside[i] else silhouette[i])
    return np.array(out_pts), np.array(out_flags, dtype=bool)


@dataclass(frozen=True, eq=False)
class _WallChunks:
    """A wall's segments grouped in chunks with bounding circles, for fast culling."""

    a: np.ndarray  # (M, 2) segment starts
    b: np.ndarray  # (M, 2) segment ends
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
    return _WallChunks(a, b, np.array(centers), np.array(radii), _WALL_CHUNK, wall.height_m, wall.index,
                       np.array([-axis[1], axis[0]]))


class Renderer:
    """Draws (H, W, 3) uint8 BGR frames of ``world`` from a :class:`CameraPose`."""

    def __init__(self, camera_cfg: cfg.Camera, sensor_cfg: cfg.Sensor, world):
        self.intrinsics = renderer_intrinsics(camera_cfg, sensor_cfg)
        k = self.intrinsics
        self.width_px, self.height_px = k.width_px, k.height_px
        self._range_m = sensor_cfg.detection_range_m
        self._cylinders = tuple(world.cylinders)
        self._walls = tuple(_wall_chunks(w) for w in world.walls)
        self._gain = camera_cfg.exposure_gain
        self._jitter = camera_cfg.exposure_jitter
        self._blur_px = camera_cfg.blur_px
        self._rng = np.random.default_rng(sensor_cfg.seed)
        self._image = np.empty((k.height_px, k.width_px, 3), np.uint8)
        self._row = np.empty((1, k.width_px, 3), np.uint8)
        self._noise = None
        if camera_cfg.noise_sigma > 0.0:
            bank_rng = np.random.default_rng(sensor_cfg.seed + 7919)
            pad = 64
            noise = np.rint(bank_rng.normal(0.0, camera_cfg.noise_sigma, (k.height_px + pad, k.width_px + pad, 3)))
            noise = np.clip(noise, -255, 255)
            self._noise = (np.maximum(noise, 0).astype(np.uint8), np.maximum(-noise, 0).astype(np.uint8), pad)

    # ------------------------------------------------------------------ frame

    def camera_from_ned(self, pose: CameraPose) -> np.ndarray:
        """3x3 rotation taking an NED vector to camera axes at this pose."""
        c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
        r_z = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        return _CAMERA_FROM_BODY @ body_from_level(pose.roll_rad, pose.pitch_rad) @ r_z

    def render(self, pose: CameraPose, rng: np.random.Generator | None = None) -> np.ndarray:
        """One frame at ``pose``. Returns a new array (the renderer keeps no reference)."""
        rng = self._rng if rng is None else rng
        gain = self._gain * (1.0 + self._jitter * rng.uniform(-1.0, 1.0)) if self._jitter > 0.0 else self._gain
        img = self._image
        rot = self.camera_from_ned(pose)
        origin = np.array([pose.north_m, pose.east_m, -pose.altitude_m])

        self._row[:] = _colour(SKY_BGR, gain)
        np.copyto(img, self._row)
        self._draw_ground(img, rot, _colour(GROUND_BGR, gain))

        inside = self._inside_cylinder(pose)
        if inside is not None:
            img[:] = _colour(CYLINDER_BGR, gain * ALBEDO_VARIATION[inside.index % len(ALBEDO_VARIATION)] * AMBIENT)
        else:
            items: list[tuple[float, list]] = []
            for cyl in self._cylinders:
                self._cylinder_items(cyl, pose, rot, origin, gain, items)
            for wall in self._walls:
                self._wall_items(wall, pose, rot, origin, gain, items)
            items.sort(key=lambda it: -it[0])
            self._fill_all(img, [p for _, polys in items for p in polys])

        if self._blur_px > 0.0:
            cv2.GaussianBlur(img, (0, 0), self._blur_px, dst=img)
        if self._noise is not None:
            pos, neg, pad = self._noise
            dy, dx = rng.integers(0, pad, size=2)
            h, w = self.height_px, self.width_px
            cv2.add(img, pos[dy:dy + h, dx:dx + w], dst=img)
            cv2.subtract(img, neg[dy:dy + h, dx:dx + w], dst=img)
        return img.copy()

    # ------------------------------------------------------------------ parts

    def _inside_cylinder(self, pose: CameraPose):
        for cyl in self._cylinders:
            if math.hypot(cyl.north_m - pose.north_m, cyl.east_m - pose.east_m) <= cyl.radius_m and \
                    pose.altitude_m <= cyl.height_m:
                return cyl
        return None

    def _draw_ground(self, img: np.ndarray, rot: np.ndarray, colour: tuple) -> None:
        """Fill the half-plane of pixels whose ray points below the horizontal."""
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
        w, h = self.width_px, self.height_px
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

    def _fill_all(self, img: np.ndarray, polys: list[tuple[np.ndarray, np.ndarray, tuple]]) -> None:
        """Clip, project, move silhouette edges in (AA_GROWTH_PX) and fill, in order."""
        clipped = []
        for pts_cam, flags, colour in polys:
            if pts_cam[:, 2].min() < NEAR_PLANE_M:
                pts_cam, flags = _clip_near(pts_cam, flags)
                if len(pts_cam) < 3:
                    continue
            clipped.append((pts_cam, flags, colour))
        if not clipped:
            return
        k = self.intrinsics
        pts = np.concatenate([p for p, _, _ in clipped])
        flags = np.concatenate([f for _, f, _ in clipped])
        sizes = np.array([len(p) for p, _, _ in clipped])
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        z = pts[:, 2]
        uv = np.stack([k.fx * pts[:, 0] / z + k.cx, k.fy * pts[:, 1] / z + k.cy], axis=1)
        np.clip(uv, -1.0e6, 1.0e6, out=uv)  # keeps int32 fixed point in range; such vertices are far off-image
        uv = _offset_polygons(uv, np.where(flags, AA_GROWTH_PX, 0.0), starts)
        fixed = np.rint(uv * _SCALE).astype(np.int32)
        for (_, _, colour), s0, n in zip(clipped, starts, sizes):
            cv2.fillPoly(img, [fixed[s0:s0 + n]], colour, cv2.LINE_AA, _SHIFT)

    def _cylinder_items(self, cyl, pose: CameraPose, rot, origin, gain: float, items: list) -> None:
        dn, de = cyl.north_m - pose.north_m, cyl.east_m - pose.east_m
        rho, r = math.hypot(dn, de), cyl.radius_m
        if rho - r > self._range_m:
            return
        lam = math.atan2(de, dn)
        beta = math.asin(min(1.0, r / rho))
        rel = math.remainder(lam - pose.heading_rad, math.tau)
        if abs(rel) - beta > 0.5 * math.pi:
            return  # wholly behind: no part can be within the field of view
        k = self.intrinsics
        width_px = 2.0 * beta * k.fx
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
        polys = []
        for s in range(n_strips):
            i0, i1 = bounds[s], bounds[s + 1]
            m = n_arc // 2 if n_strips == 1 else (i0 + i1) // 2
            normal = np.array([near_n[m] - cyl.north_m, near_e[m] - cyl.east_m, 0.0]) / r
            colour = _colour(CYLINDER_BGR, albedo * _lambert(normal))
            bottom = cam_bottom[i0:i1 + 1]
            top = cam_top[i0:i1 + 1][::-1]
            pts = np.concatenate([bottom, top])
            nb = len(bottom)
            flags = np.empty(len(pts), dtype=bool)
            flags[: nb - 1] = _SILHOUETTE  # bottom arc
            flags[nb - 1] = _SILHOUETTE if s == n_strips - 1 else _SHARED  # side at the arc's end
            flags[nb: len(pts) - 1] = not above_top  # top arc; under the top face if seen from above
            flags[len(pts) - 1] = _SILHOUETTE if s == 0 else _SHARED  # side at the arc's start
            polys.append((pts, flags, colour))
        if above_top:
            th = np.linspace(0.0, math.tau, 49)[:-1]
            disk = np.stack([cyl.north_m + r * np.cos(th), cyl.east_m + r * np.sin(th), np.full_like(th, -h)], axis=1)
            colour = _colour(CYLINDER_BGR, albedo * _lambert(np.array([0.0, 0.0, -1.0])))
            polys.append(((disk - origin) @ rot.T, np.ones(len(th), dtype=bool), colour))
        items.append((rho - r, polys))

    def _wall_items(self, wall: _WallChunks, pose: CameraPose, rot, origin, gain: float, items: list) -> None:
        cam = np.array([pose.north_m, pose.east_m])
        r = self._range_m
        near = np.hypot(*(wall.chunk_center - cam).T) <= wall.chunk_radius + r
        if not near.any():
            return
        idx = np.concatenate([np.arange(i * wall.chunk, min(len(wall.a), (i + 1) * wall.chunk))
                              for i in np.flatnonzero(near)])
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
        for s0, s1 in zip(starts, ends):
            run = seg[s0:s1]
            pts = np.concatenate([
                (a[run[0]] + t_lo[run[0]] * d[run[0]])[None],
                b[run[:-1]],
                (a[run[-1]] + t_hi[run[-1]] * d[run[-1]])[None],
            ])
            if len(pts) > 2:
                pts = cv2.approxPolyDP(pts.astype(np.float32).reshape(-1, 1, 2), WALL_SIMPLIFY_M, False)
                pts = pts.reshape(-1, 2).astype(np.float64)
            for piece, start_cut, end_cut in _wall_pieces(pts):
                ang = np.arctan2(piece[:, 1], piece[:, 0]) - pose.heading_rad
                if np.all(np.cos(ang) < 0.0):
                    continue  # wholly behind the aircraft: outside any field of view < 180 deg
                mid = piece[len(piece) // 2] if len(piece) > 2 else 0.5 * (piece[0] + piece[-1])
                normal = wall.normal_ne if float(wall.normal_ne @ -mid) > 0.0 else -wall.normal_ne
                colour = _colour(WALL_BGR, albedo * _lambert(np.array([normal[0], normal[1], 0.0])))
                m = len(piece)
                ned_bottom = np.column_stack([piece + cam, np.zeros(m)])
                # Outline: top edge along the piece, down its end, bottom edge back, up its start.
                ned = np.concatenate([ned_bottom + np.array([0.0, 0.0, -wall.height_m]), ned_bottom[::-1]])
                flags = np.ones(2 * m, dtype=bool)
                flags[m - 1] = not end_cut
                flags[2 * m - 1] = not start_cut
                items.append((float(np.hypot(*mid)), [((ned - origin) @ rot.T, flags, colour)]))


def _wall_pieces(pts: np.ndarray) -> list[tuple[np.ndarray, bool, bool]]:
    """Split a camera-relative polyline where its bearing reverses (so each piece's
    outline is a simple polygon) and into pieces at most WALL_PIECE_M long.

    Returns (points, start_is_cut, end_is_cut): a cut is a split made here only for
    painter's order, an edge shared with the neighbouring piece, not a silhouette.
    """
    cross = pts[:-1, 0] * pts[1:, 1] - pts[:-1, 1] * pts[1:, 0]
    turn = np.flatnonzero(np.sign(cross[1:]) * np.sign(cross[:-1]) < 0) + 1
    pieces = []
    for lo, hi in zip(np.concatenate([[0], turn]), np.concatenate([turn, [len(pts) - 1]])):
        run = pts[lo: hi + 1]
        if len(run) < 2:
            continue
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(run, axis=0).T))])
        n_piece = max(1, int(math.ceil(s[-1] / WALL_PIECE_M)))
        if n_piece == 1:
            pieces.append((run, False, False))
            continue
        cuts = np.linspace(0.0, s[-1], n_piece + 1)
        for i, (c0, c1) in enumerate(zip(cuts[:-1], cuts[1:])):
            inner = (s > c0) & (s < c1)
            p0 = np.array([np.interp(c0, s, run[:, 0]), np.interp(c0, s, run[:, 1])])
            p1 = np.array([np.interp(c1, s, run[:, 0]), np.interp(c1, s, run[:, 1])])
            pieces.append((np.concatenate([p0[None], run[inner], p1[None]]), i > 0, i < n_piece - 1))
    return pieces


def _colour(bgr: tuple[float, float, float], factor: float) -> tuple[float, float, float]:
    return tuple(min(255.0, max(0.0, c * factor)) for c in bgr)
