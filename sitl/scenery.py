"""The textured scene of the SITL camera (``camera.scene: textured``): what an aircraft's
camera sees, drawn fast enough to fly on (the target: one core, >= 200 frames/s at
640x480; the README says what it reaches).

Textures are generated procedurally from ``camera.scenery_seed`` (numpy + OpenCV, no
files, nothing downloaded) and cached per process; the same seed gives the same world.

* Ground: a periodic tile of 1024 m x 1024 m at 0.5 m per texel (farm fields of 60-180 m
  with crop colours and ploughing stripes, woods, hedgerows, asphalt roads and dirt
  tracks, brightness patches at about 130 m, 16 m and 2 m, and grain), fixed to the world
  (it moves under the aircraft as it flies). Perspective-correct: the ground plane is a
  homography of the image, drawn with ``cv2.warpPerspective`` from a texture pyramid in
  bands of distance, each band from the level whose texel matches the pixel footprint
  there (mip-mapping by hand, so the far field does not alias).
* Sky: a gradient from a pale horizon to a blue zenith by elevation, and a cloud layer
  (``camera.cloud_cover``) on a plane :data:`CLOUD_BASE_M` above the ground, fixed to the
  world, fading with distance.
* Horizon (``camera.horizon``): a treeline or a hill ridge on a ring at
  ``camera.horizon_distance_m`` round the aircraft (it moves with the aircraft: no
  parallax), heights varying with azimuth about ``camera.horizon_height_m``; it hides the
  ground beyond it and, when higher than the aircraft flies, the true horizon.
* Haze (``camera.visibility_m``, Koschmieder): a surface at distance d is seen with
  transmittance t = exp(-3.912 d / V) against the airlight, colour = t * surface +
  (1 - t) * airlight, so its contrast against the sky falls to 2 % at the visibility V.
  Beyond :func:`invisible_range_m` (t < 0.5 / 255) nothing is drawn.
* Surfaces of obstacles: bark (cylinders of radius up to :data:`BARK_MAX_RADIUS_M`),
  concrete panels (wider cylinders, their tops), brick with windows (walls), mapped in
  metres along and up the surface (fixed to the obstacle), in pyramids like the ground.

How a frame is drawn (:class:`Background`): sky, ground, terrain and haze go into a
"canvas" (:class:`Canvas`), a virtual pinhole with the real camera's optical axis but no
roll, where every image row is one horizontal line on the ground (so distance, texture
level and haze are functions of the row); one ``cv2.warpAffine`` then turns the canvas
about the optical axis into the frame. A rolled frame's canvas is its bounding box:
only the part the final warp reads is drawn (:meth:`Canvas.columns`). :class:`Sky`,
:class:`Ground` and :class:`Terrain` draw their parts, the ground and cloud textures
through :class:`PlaneTexture`. Obstacles are drawn afterwards straight into the frame by
:class:`sitl.camera.Renderer` (exact anti-aliased silhouettes), with their textures
warped inside each silhouette (``sitl.camera._SurfaceTexturer``).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import cv2
import numpy as np

from companion.vision.camera_model import body_from_level

KOSCHMIEDER = 3.912
"""-ln(0.02): contrast falls to 2 % at the meteorological visibility."""
GROUND_TEXEL_M = 0.5
GROUND_TILE_TEXELS = 2048
GROUND_LEVELS = 9
GROUND_PAD_TEXELS = (768, 512)
"""Ground pyramid level 0 is stored wrap-padded by 768 texels, the others by 512, so a
band's footprint can be read without BORDER_WRAP (2x slower in OpenCV); larger
footprints are split."""
CANVAS_SCALE = 0.6
"""The canvas (sky, ground, terrain) is drawn at this fraction of the frame's focal
length and magnified by the final warp: half the pixels to texture and haze; the
obstacles, drawn afterwards at full resolution, keep their exact edges."""
HAZE_CHUNK_ROWS = 48
"""Sky, clouds and haze are drawn in chunks of rows, each only as wide as the frame reads
there: at least this many rows, more the less the frame is rolled (CHUNK_COST_PX)."""
CHUNK_COST_PX = 6000.0
"""The calls of one chunk cost about as much as the work on this many canvas pixels: a
chunk of h rows of a frame rolled by theta reads about h^2 |tan theta| pixels it need not
(its slanted ends), so chunks are sqrt(CHUNK_COST_PX / |tan theta|) rows high."""
MIN_BAND_ROWS = 6
"""Distance bands thinner than this take the next coarser pyramid level."""
CLOUD_BASE_M = 1200.0
"""Height of the cloud layer above the ground, m."""
CLOUD_TEXEL_M = 8.0
CLOUD_TILE_TEXELS = 512
CLOUD_LEVELS = 5
CLOUD_VISIBILITY_FACTOR = 4.0
"""Clouds fade with distance as haze of this many times the visibility (haze is a
boundary layer: looking up, the path through it is shorter than along the ground)."""
SURFACE_TEXEL_M = 0.1
SURFACE_PERIOD_M = 24.0
"""Obstacle textures repeat along the surface with this period (a multiple of the
coarsest texel, so every pyramid level tiles exactly)."""
SURFACE_LEVELS = 5
SURFACE_HEIGHT_M = 204.8
"""Textures reach this high up a surface; above it a surface shows its mean colour."""
SURFACE_SPAN_M = 26.0
"""Longest piece of surface one texture warp can cover at level 0 (sitl.camera.WALL_PIECE_M
+ 1); level k covers 2^k times as much (farther pieces are longer)."""
BARK_MAX_RADIUS_M = 6.0
TEXTURE_MIN_PX = 6.0
"""Surfaces narrower or lower than this on screen are drawn in their mean colour."""
TEXTURE_MARGIN_PX = 1.3
"""A texture stops this far inside a silhouette edge, so the anti-aliased edge pixels
keep the exact coverage the flat fill gave them (bearings are measured on those)."""

SKY_HORIZON_BGR = np.array([222.0, 212.0, 200.0])
SKY_ZENITH_BGR = np.array([200.0, 140.0, 85.0])
AIRLIGHT_BGR = np.array([205.0, 198.0, 190.0])
"""Colour of haze in front of distant ground (a little darker than the horizon sky)."""
CLOUD_BGR = np.array([236.0, 236.0, 238.0])
TREELINE_BGR = np.array([48.0, 72.0, 52.0])
HILLS_BGR = np.array([70.0, 98.0, 84.0])

_CAMERA_FROM_BODY = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def extinction_per_m(visibility_m: float) -> float:
    return KOSCHMIEDER / visibility_m


def invisible_range_m(visibility_m: float) -> float:
    """Range beyond which haze leaves less than half a grey level of any surface."""
    return math.log(2.0 * 255.0) / extinction_per_m(visibility_m)


# ----------------------------------------------------------------------- textures


def _periodic_noise(rng: np.random.Generator, height: int, width: int, cells_y: int, cells_x: int) -> np.ndarray:
    """Smooth value noise in [0, 1] of the given size, periodic over the image in both
    axes, with about ``cells`` features along each (cubic interpolation of a wrapped grid)."""
    grid = rng.random((cells_y, cells_x)).astype(np.float32)
    pad = 2
    g = np.pad(grid, pad, mode="wrap")
    sy, sx = height / cells_y, width / cells_x
    big = cv2.resize(g, (int(round((cells_x + 2 * pad) * sx)), int(round((cells_y + 2 * pad) * sy))),
                     interpolation=cv2.INTER_CUBIC)
    oy, ox = int(round(pad * sy)), int(round(pad * sx))
    return np.clip(big[oy:oy + height, ox:ox + width], 0.0, 1.0)


def _pyramid(image: np.ndarray, levels: int, border=cv2.BORDER_REFLECT101) -> list[np.ndarray]:
    out = [image]
    for _ in range(levels - 1):
        out.append(cv2.pyrDown(out[-1], borderType=border))
    return out


def _to_u8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


_CROPS_BGR = np.array([
    [62, 128, 88],    # pasture
    [48, 112, 70],    # dark grass
    [80, 150, 150],   # young wheat
    [96, 168, 190],   # ripe wheat
    [72, 98, 122],    # ploughed soil
    [110, 150, 168],  # stubble
    [60, 140, 110],   # vegetables
], dtype=np.float32)
_WOOD_BGR = np.array([40, 70, 46], dtype=np.float32)
_ROAD_BGR = (104.0, 108.0, 112.0)
_TRACK_BGR = (118.0, 150.0, 168.0)


@lru_cache(maxsize=2)
def ground_pyramid(seed: int) -> tuple[np.ndarray, ...]:
    """The ground tile's pyramid, level k of (2048 / 2^k)^2 texels at 0.5 * 2^k m,
    each wrap-padded by GROUND_PAD_TEXELS at its high ends (row = north, column = east)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    n = GROUND_TILE_TEXELS
    px = lambda metres: int(round(metres / GROUND_TEXEL_M))  # noqa: E731
    base = np.empty((n, n, 3), np.float32)
    stripes = np.ones((n, n), np.float32)
    # Fields: columns of random widths, each cut into fields of random lengths.
    xs = [0]
    while xs[-1] < n - px(80):
        xs.append(min(n, xs[-1] + px(rng.uniform(60.0, 180.0))))
    xs[-1] = n
    boundaries_x, boundaries_y = xs[1:-1], []
    for x0, x1 in itertools.pairwise(xs):
        ys = [0]
        while ys[-1] < n - px(60):
            ys.append(min(n, ys[-1] + px(rng.uniform(40.0, 200.0))))
        ys[-1] = n
        for y0, y1 in itertools.pairwise(ys):
            boundaries_y.append((x0, x1, y1))
            if rng.random() < 0.12:
                base[y0:y1, x0:x1] = _WOOD_BGR * rng.uniform(0.85, 1.1)
                continue
            base[y0:y1, x0:x1] = _CROPS_BGR[rng.integers(len(_CROPS_BGR))] * rng.uniform(0.88, 1.1)
            period = px(rng.uniform(1.5, 4.0))
            amp = rng.uniform(0.03, 0.1)
            if rng.random() < 0.5:
                stripes[y0:y1, x0:x1] = 1.0 + amp * np.sin(2 * np.pi * np.arange(x0, x1) / period)[None, :]
            else:
                stripes[y0:y1, x0:x1] = 1.0 + amp * np.sin(2 * np.pi * np.arange(y0, y1) / period)[:, None]
    woods = np.all(np.abs(base - _WOOD_BGR[None, None, :]) < 12.0, axis=2)
    mod = stripes
    mod += 0.24 * (_periodic_noise(rng, n, n, 8, 8) - 0.5)      # ~130 m patches
    mod += 0.14 * (_periodic_noise(rng, n, n, 64, 64) - 0.5)    # ~16 m
    mod += 0.08 * (_periodic_noise(rng, n, n, 512, 512) - 0.5)  # ~2 m
    crowns = _periodic_noise(rng, n, n, 256, 256)                 # ~4 m tree crowns
    mod[woods] += 0.45 * (crowns[woods] - 0.5)
    mod += rng.normal(0.0, 0.025, (n, n)).astype(np.float32)   # grain
    img = base * mod[:, :, None]
    img = _to_u8(img)
    # Hedgerows along some field edges, then roads and tracks on top.
    for (x0, x1, y) in boundaries_y:
        if y < n and rng.random() < 0.3:
            cv2.rectangle(img, (x0, y - px(1.5)), (x1 - 1, y + px(1.5)), tuple(float(c) for c in _WOOD_BGR), -1)
    for x in boundaries_x:
        kind = rng.random()
        if kind < 0.35:
            _road_lines(img, [((x, -n), (x, 2 * n))], px(6.0), _ROAD_BGR)
        elif kind < 0.6:
            _road_lines(img, [((x, -n), (x, 2 * n))], px(3.0), _TRACK_BGR)
    y_road = int(rng.integers(n))
    _road_lines(img, [((-n, y_road), (2 * n, y_road))], px(7.0), _ROAD_BGR)
    y0 = int(rng.integers(n))
    _road_lines(img, [((-n, y0 - n), (2 * n, y0 + 2 * n))], px(6.0), _ROAD_BGR)  # slope 1 wraps onto itself
    grain = rng.normal(0.0, 4.0, (n, n, 1)).astype(np.float32)
    img = _to_u8(img.astype(np.float32) + grain)
    levels = _pyramid(img, GROUND_LEVELS, cv2.BORDER_WRAP)
    pads = [GROUND_PAD_TEXELS[min(i, 1)] for i in range(len(levels))]
    return tuple(np.ascontiguousarray(np.pad(lv, ((0, p), (0, p), (0, 0)), mode="wrap"))
                 for lv, p in zip(levels, pads, strict=True))


def _road_lines(img: np.ndarray, lines, width_px: int, colour) -> None:
    """Draw lines on the torus (each with its copies one tile over in every direction)."""
    n = img.shape[0]
    for (x0, y0), (x1, y1) in lines:
        for dx in (-n, 0, n):
            for dy in (-n, 0, n):
                cv2.line(img, (x0 + dx, y0 + dy), (x1 + dx, y1 + dy), colour, max(1, width_px), cv2.LINE_AA)


@lru_cache(maxsize=4)
def cloud_pyramid(seed: int, cover: float) -> tuple[np.ndarray, ...]:
    """Cloud opacity (0-255, one channel) on the cloud plane, periodic, padded."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 2]))
    n = CLOUD_TILE_TEXELS
    noise = (0.55 * _periodic_noise(rng, n, n, 6, 6) + 0.3 * _periodic_noise(rng, n, n, 24, 24)
             + 0.15 * _periodic_noise(rng, n, n, 96, 96))
    if cover <= 0.0:
        alpha = np.zeros_like(noise)
    else:
        threshold = float(np.quantile(noise, 1.0 - cover)) if cover < 1.0 else float(noise.min()) - 0.1
        alpha = np.clip((noise - threshold) / 0.08, 0.0, 1.0) * 0.92
    a = _to_u8(255.0 * alpha)
    pad = CLOUD_TILE_TEXELS // 2
    return tuple(np.ascontiguousarray(np.pad(lv, ((0, pad), (0, pad)), mode="wrap"))
                 for lv in _pyramid(a, CLOUD_LEVELS, cv2.BORDER_WRAP))


MATERIALS = ("bark", "concrete", "brick")


@dataclass(frozen=True, eq=False)
class SurfaceTexture:
    levels: tuple[np.ndarray, ...]
    """Pyramid, level k at SURFACE_TEXEL_M * 2^k per texel (see :func:`surface_texture`)."""
    mean_bgr: np.ndarray
    """Mean colour: what the surface looks like where it is too small to texture."""


@lru_cache(maxsize=8)
def surface_texture(material: str, seed: int) -> SurfaceTexture:
    """An obstacle surface's texture: row i at height (i + 0.5) * texel above the ground,
    column j at (j + 0.5) * texel along the surface; SURFACE_PERIOD_M + SURFACE_SPAN_M wide
    at level 0 (so any piece up to SURFACE_SPAN_M starts inside one period), the same
    number of texels more at each coarser level. Mean brightness 1 times
    the material's colour; shading and haze are applied when drawn."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 3, MATERIALS.index(material)]))
    height_m = SURFACE_HEIGHT_M
    h = int(round(height_m / SURFACE_TEXEL_M))
    p = int(round(SURFACE_PERIOD_M / SURFACE_TEXEL_M))
    z = (np.arange(h, dtype=np.float32) + 0.5) * SURFACE_TEXEL_M
    s = (np.arange(p, dtype=np.float32) + 0.5) * SURFACE_TEXEL_M
    cells_z = max(1, int(round(height_m / 3.0)))
    if material == "bark":
        colour = np.array([62.0, 78.0, 92.0], np.float32)
        furrows = _periodic_noise(rng, h, p, max(1, int(height_m / 1.5)), int(SURFACE_PERIOD_M / 0.35))
        mod = 1.0 + 0.5 * (furrows - 0.5) + 0.2 * (_periodic_noise(rng, h, p, cells_z, 8) - 0.5)
    elif material == "concrete":
        colour = np.array([150.0, 152.0, 150.0], np.float32)
        mod = 1.0 + 0.16 * (_periodic_noise(rng, h, p, cells_z, 8) - 0.5)
        mod += 0.08 * (_periodic_noise(rng, h, p, max(1, int(height_m / 0.5)), 48) - 0.5)
        mod[(np.mod(z, 3.0) < SURFACE_TEXEL_M)[:, None] | (np.mod(s, 6.0) < SURFACE_TEXEL_M)[None, :]] *= 0.9
    else:  # brick with windows
        colour = np.array([58.0, 74.0, 132.0], np.float32)
        mod = 1.0 + 0.12 * (_periodic_noise(rng, h, p, cells_z, 8) - 0.5)
        mod[(np.mod(z, 0.3) < SURFACE_TEXEL_M)] *= 1.12  # mortar courses
        floor_z, sill_z, win_h = 3.5, 0.9, 1.6
        win_w, pitch = 1.4, 3.0
        in_z = (np.mod(z, floor_z) >= sill_z) & (np.mod(z, floor_z) < sill_z + win_h) & (z > floor_z)
        s_in = np.mod(s, pitch)
        in_s = (s_in >= 0.5 * (pitch - win_w)) & (s_in < 0.5 * (pitch + win_w))
        frame_z = in_z & ((np.mod(z, floor_z) < sill_z + 0.1) | (np.mod(z, floor_z) >= sill_z + win_h - 0.1))
        frame_s = in_s & ((s_in < 0.5 * (pitch - win_w) + 0.1) | (s_in >= 0.5 * (pitch + win_w) - 0.1))
        window = in_z[:, None] & in_s[None, :]
        glass = np.array([92.0, 80.0, 72.0], np.float32) / colour
        shade = rng.uniform(0.75, 1.3, (int(math.ceil(height_m / floor_z)) + 1, int(SURFACE_PERIOD_M / pitch)))
        gz = (z // floor_z).astype(int)
        gs = (s // pitch).astype(int)
        per_window = shade[gz][:, gs]
        img = colour[None, None, :] * mod[:, :, None]
        img[window] = (colour * glass)[None, :] * per_window[window][:, None]
        img[window & (frame_z[:, None] | frame_s[None, :])] = np.array([170.0, 176.0, 182.0], np.float32)
        mod = None
    if mod is not None:
        img = colour[None, None, :] * mod[:, :, None]
    img += rng.normal(0.0, 3.0, img.shape[:2] + (1,)).astype(np.float32)
    tile = _to_u8(img)
    levels = []
    for k in range(SURFACE_LEVELS):
        if k:  # halve the periodic tile: wrap-pad along the surface, reflect at its foot and top
            padded = cv2.pyrDown(np.concatenate([tile[:, -8:], tile, tile[:, :8]], axis=1))
            tile = padded[:, 4:-4]
        width = tile.shape[1] + int(round(SURFACE_SPAN_M / SURFACE_TEXEL_M)) + 1
        levels.append(np.ascontiguousarray(np.tile(tile, (1, int(math.ceil(width / tile.shape[1])), 1))[:, :width]))
    return SurfaceTexture(tuple(levels), levels[0].reshape(-1, 3).mean(axis=0))


def surface_material(kind: str, radius_m: float = 0.0) -> str:
    if kind == "wall":
        return "brick"
    return "bark" if radius_m <= BARK_MAX_RADIUS_M else "concrete"


@lru_cache(maxsize=4)
def horizon_profile(kind: str, seed: int) -> np.ndarray:
    """Heights (fraction of camera.horizon_height_m) round the horizon, 8192 samples over
    azimuth 0..2 pi (periodic): a treeline's crowns or a hill ridge."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 4, 0 if kind == "treeline" else 1]))
    n = 8192

    def wave(cells: int) -> np.ndarray:
        return _periodic_noise(rng, 1, n, 1, cells)[0] - 0.5

    if kind == "treeline":
        gaps = np.clip((wave(40) + 0.5) * 3.0 - 0.3, 0.15, 1.0)  # clearings and copses
        crowns = np.abs(wave(3000)) * 2.0                            # individual crowns
        prof = gaps * (0.75 + 0.35 * crowns) + 0.15 * wave(200)
    else:
        prof = 1.0 + 1.1 * wave(7) + 0.5 * wave(23) + 0.12 * wave(400) + 0.05 * np.abs(wave(3000))
    return np.maximum(prof, 0.05).astype(np.float64)


# ----------------------------------------------------------------------- background


@dataclass(frozen=True)
class Atmosphere:
    visibility_m: float
    airlight_bgr: np.ndarray

    @property
    def sigma_per_m(self) -> float:
        return extinction_per_m(self.visibility_m)

    def haze(self, colour_bgr, distance_m: float) -> tuple[float, float, float]:
        t = math.exp(-self.sigma_per_m * distance_m)
        b, g, r = (float(min(255.0, max(0.0, v)))
                   for v in t * np.asarray(colour_bgr, dtype=np.float64) + (1.0 - t) * self.airlight_bgr)
        return b, g, r


@dataclass(frozen=True, eq=False)
class Canvas:
    """One frame's canvas (module docstring): the image, its geometry, and what of it the
    final warp reads."""

    image: np.ndarray
    """(ch, cw, 3) uint8, a view of a reused buffer."""
    f: float
    """Focal length, px (the frame's times CANVAS_SCALE)."""
    cx: float
    cy: float
    ned_from_pix: np.ndarray
    """3x3: canvas pixel (u, v, 1) -> NED ray."""
    down: np.ndarray
    """(ch,) NED down component of each row's rays (the same in every column)."""
    horizon_v: float
    """The row where down = 0 (+-inf if no row is level)."""
    footprint: tuple[tuple[float, float], ...]
    """The frame's corners, a pixel out, in canvas pixels (a convex quad)."""
    chunk_rows: int
    """Height of the chunks of rows sky, clouds and haze are drawn in (CHUNK_COST_PX)."""

    @cached_property
    def edges(self) -> tuple[tuple[float, float, float, float], ...]:
        """The footprint's edges as (y_low, y_high, x at y_low, dx/dy), for :meth:`columns`."""
        out = []
        poly = self.footprint
        for i in range(len(poly)):
            (ax, ay), (bx, by) = poly[i], poly[(i + 1) % len(poly)]
            if ay > by:
                ax, ay, bx, by = bx, by, ax, ay
            out.append((ay, by, ax, 0.0 if by == ay else (bx - ax) / (by - ay)))
        return tuple(out)

    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    def columns(self, r0: int, r1: int) -> tuple[int, int]:
        """The columns [c0, c1) of rows [r0, r1) the final warp can read (the footprint
        with a 2-pixel margin): a rolled frame's canvas is its bounding box, and only this
        part of it is drawn. (Comparisons, not min/max calls: this runs for every chunk.)"""
        lo, hi = math.inf, -math.inf
        y0, y1 = r0 - 1.0, float(r1)
        for ya, yb, xa, slope in self.edges:
            a = ya if ya > y0 else y0
            b = yb if yb < y1 else y1
            if a > b:
                continue  # the edge does not reach these rows
            xa_, xb_ = xa + (a - ya) * slope, xa + (b - ya) * slope
            if xa_ > xb_:
                xa_, xb_ = xb_, xa_
            if xa_ < lo:
                lo = xa_
            if xb_ > hi:
                hi = xb_
        if lo > hi:
            return 0, 0
        return max(0, math.floor(lo) - 2), min(self.width, math.ceil(hi) + 3)

    def centre_rays(self, n: int) -> np.ndarray:
        """(3, n) NED rays of the first n rows at the principal column."""
        return self.ned_from_pix @ np.stack([np.full(n, self.cx), np.arange(n, dtype=np.float64), np.ones(n)])


class PlaneTexture:
    """A horizontal plane's texture pyramid (ground or clouds) warped into canvas rows in
    bands of distance, each from the level whose texel matches the pixel footprint there
    (module docstring)."""

    def __init__(self, pyramid: tuple[np.ndarray, ...], texel_m: float, tile: int, pad: int | tuple[int, ...],
                 interpolation: int = cv2.INTER_LINEAR):
        self.pyramid, self.texel_m, self.tile = pyramid, texel_m, tile
        self.pad = pad if isinstance(pad, tuple) else (pad,)
        self.interpolation = interpolation

    def draw(self, canvas: Canvas, hom: np.ndarray, v_start: int, v_end: int, height_m: float,
             dst_img: np.ndarray) -> None:
        """Warp into ``dst_img`` (canvas-sized) rows [v_start, v_end). ``hom`` maps a canvas
        pixel to plane (north, east) metres (homogeneous); ``height_m`` is the camera's
        height above/below the plane."""
        rows = np.arange(v_start, v_end)
        d = np.abs(canvas.down[v_start:v_end])
        good = d > 1e-12
        # Pixel footprint on the plane at the row (geometric mean of along and across).
        inv = 1.0 / np.maximum(d, 1e-12)
        across = height_m * inv / canvas.f  # metres per pixel along the row
        if len(inv) > 1:  # per row, forward (np.gradient written out: 4x cheaper)
            step = np.empty_like(inv)
            step[1:-1] = 0.5 * (inv[2:] - inv[:-2])
            step[0], step[-1] = inv[1] - inv[0], inv[-1] - inv[-2]
            along = height_m * np.abs(step)
        else:
            along = across
        foot = np.where(good, np.sqrt(across * np.maximum(along, across)), np.inf)
        n_levels = len(self.pyramid)
        level = np.clip(np.floor(np.log2(np.maximum(foot / self.texel_m, 1e-9)) + 0.3), 0, n_levels - 1).astype(int)
        starts = np.flatnonzero(np.concatenate([[True], level[1:] != level[:-1]]))
        ends = np.append(starts[1:], len(rows))
        bands: list[tuple[int, int, int]] = []
        for start, end in zip(starts.tolist(), ends.tolist(), strict=True):
            lv = int(level[start])
            if bands and (end - start < MIN_BAND_ROWS or bands[-1][2] - bands[-1][1] < MIN_BAND_ROWS):
                prev = bands.pop()  # merge thin bands, at the coarser level
                bands.append((max(prev[0], lv), prev[1], end))
            else:
                bands.append((lv, start, end))
        hom_rows = hom.tolist()
        for lv, s0, s1 in bands:
            scale = 1.0 / (self.texel_m * 2 ** lv)
            pad_lv = self.pad[min(lv, len(self.pad) - 1)]
            r0, r1 = int(rows[s0]), int(rows[s1 - 1]) + 1
            c0, c1 = canvas.columns(r0, r1)
            if c1 > c0:
                self._warp_band(self.pyramid[lv], self.tile >> lv, pad_lv, hom_rows, scale, r0, r1, c0, c1, dst_img)

    def _warp_band(self, tex: np.ndarray, tile: int, pad: int, hom: list, scale: float, r0: int, r1: int, c0: int,
                   c1: int, dst_img: np.ndarray, depth: int = 0) -> None:
        """Warp canvas rows [r0, r1), columns [c0, c1) from one pyramid level, split until
        the footprint fits the padded texture. ``hom``: rows of plain floats (four corner
        points and a 3x3 product are cheaper without numpy)."""
        (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = hom
        xs, ys = [], []
        for u, v in ((c0, r0), (c1 - 1, r0), (c0, r1 - 1), (c1 - 1, r1 - 1)):
            w = h20 * u + h21 * v + h22
            if w == 0.0:
                return
            y, x = (h00 * u + h01 * v + h02) / w * scale, (h10 * u + h11 * v + h12) / w * scale
            if not (math.isfinite(x) and math.isfinite(y)):
                return
            xs.append(x)
            ys.append(y)
        sx, sy = math.floor(min(xs) / tile) * tile, math.floor(min(ys) / tile) * tile
        fits = max(xs) - sx < tile + pad - 2 and max(ys) - sy < tile + pad - 2
        if not fits and depth < 8:
            if c1 - c0 >= r1 - r0 and c1 - c0 > 8:
                mid = (c0 + c1) // 2
                self._warp_band(tex, tile, pad, hom, scale, r0, r1, c0, mid, dst_img, depth + 1)
                self._warp_band(tex, tile, pad, hom, scale, r0, r1, mid, c1, dst_img, depth + 1)
                return
            if r1 - r0 > 1:
                mid = (r0 + r1) // 2
                self._warp_band(tex, tile, pad, hom, scale, r0, mid, c0, c1, dst_img, depth + 1)
                self._warp_band(tex, tile, pad, hom, scale, mid, r1, c0, c1, dst_img, depth + 1)
                return
        # dst pixel (x, y) -> canvas pixel (x + c0, y + r0) -> plane -> texel: column =
        # east * scale - sx, row = north * scale - sy (hom rows give north, east, w).
        # The footprint lies inside the padded texture, so no border is read (and OpenCV's
        # BORDER_CONSTANT keeps its fast path; REPLICATE and WRAP are 2x slower).
        e0, e1, e2 = scale * h10 - sx * h20, scale * h11 - sx * h21, scale * h12 - sx * h22
        n0, n1, n2 = scale * h00 - sy * h20, scale * h01 - sy * h21, scale * h02 - sy * h22
        m = np.array([[e0, e1, e0 * c0 + e1 * r0 + e2], [n0, n1, n0 * c0 + n1 * r0 + n2],
                      [h20, h21, h20 * c0 + h21 * r0 + h22]])
        cv2.warpPerspective(tex, m, (c1 - c0, r1 - r0), dst=dst_img[r0:r1, c0:c1],
                            flags=self.interpolation | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT)


class Sky:
    """The sky of the canvas: a gradient by elevation and the cloud layer (module docstring)."""

    def __init__(self, clouds: tuple[np.ndarray, ...] | None, visibility_m: float):
        # The clouds are soft: nearest-texel interpolation is enough.
        self.clouds = None if clouds is None else PlaneTexture(
            clouds, CLOUD_TEXEL_M, CLOUD_TILE_TEXELS, CLOUD_TILE_TEXELS // 2, cv2.INTER_NEAREST)
        self.visibility_m = visibility_m

    def draw(self, canvas: Canvas, altitude_m: float, north_m: float, east_m: float, tmp: np.ndarray,
             tmp2: np.ndarray, grey: np.ndarray) -> None:
        """The rows above the horizon; ``tmp``, ``tmp2``: canvas-sized scratch images,
        ``grey`` a one-channel one (the opacity is warped in one channel: 40 % cheaper)."""
        ch, down, horizon_v = canvas.height, canvas.down, canvas.horizon_v
        v1 = int(min(ch, max(0, math.ceil(horizon_v)))) if math.isfinite(horizon_v) else (ch if down[0] < 0 else 0)
        if v1 <= 0:
            return
        # Elevation of each row at the centre column (the canvas has no roll).
        centre = canvas.centre_rays(v1)
        elev = np.arctan2(-centre[2], np.hypot(centre[0], centre[1]))
        w = 1.0 - np.exp(-np.maximum(elev, 0.0) / 0.32)
        grad = (1.0 - w)[:, None] * SKY_HORIZON_BGR[None, :] + w[:, None] * SKY_ZENITH_BGR[None, :]
        sky = canvas.image[:v1]
        grad_u8 = _to_u8(grad)[:, None, :]
        step = canvas.chunk_rows
        for r0 in range(0, v1, step):  # each row one colour, only where the frame reads it
            r1 = min(v1, r0 + step)
            c0, c1 = canvas.columns(r0, r1)
            if c1 > c0:
                cv2.resize(grad_u8[r0:r1], (c1 - c0, r1 - r0), dst=sky[r0:r1, c0:c1], interpolation=cv2.INTER_NEAREST)
        if self.clouds is None:
            return
        # Cloud plane z = -CLOUD_BASE_M: ray parameter t = (alt - base) / down (down < 0).
        rise = CLOUD_BASE_M - altitude_m
        if rise <= 0.0:
            return
        slant = rise * np.sqrt(1.0 + (np.hypot(centre[0], centre[1]) / np.maximum(-centre[2], 1e-9)) ** 2)
        fade = np.exp(-KOSCHMIEDER * slant / (CLOUD_VISIBILITY_FACTOR * self.visibility_m))
        fade[elev <= 0.0] = 0.0
        visible = np.flatnonzero(fade > 0.01)
        if not len(visible):
            return
        vb = int(visible.max()) + 1
        delta = _to_u8(np.clip((CLOUD_BGR[None, :] - grad[:vb]) * fade[:vb, None], 0.0, 255.0))
        # Plane point of pixel p: (north, east) + rise / (-down) * (ray_n, ray_e).
        ned_from_pix = canvas.ned_from_pix
        hom = np.array([
            rise * ned_from_pix[0] - north_m * ned_from_pix[2],
            rise * ned_from_pix[1] - east_m * ned_from_pix[2],
            -ned_from_pix[2],
        ])
        self.clouds.draw(canvas, hom, 0, vb, rise, grey)
        for r0 in range(0, vb, step):  # the cloud opacity times (cloud - sky), added
            r1 = min(vb, r0 + step)
            c0, c1 = canvas.columns(r0, r1)
            if c1 <= c0:
                continue
            opacity, rows = tmp[r0:r1, c0:c1], tmp2[r0:r1, c0:c1]
            cv2.cvtColor(grey[r0:r1, c0:c1], cv2.COLOR_GRAY2BGR, dst=opacity)
            cv2.resize(delta[r0:r1, None, :], (c1 - c0, r1 - r0), dst=rows, interpolation=cv2.INTER_NEAREST)
            cv2.multiply(opacity, rows, dst=opacity, scale=1.0 / 255.0)
            cv2.add(sky[r0:r1, c0:c1], opacity, dst=sky[r0:r1, c0:c1])


class Ground:
    """The ground of the canvas: the textured plane up to the ground limit, airlight
    beyond, haze over it all (module docstring)."""

    def __init__(self, pyramid: tuple[np.ndarray, ...], atmosphere: Atmosphere, limit_m: float):
        self.texture = PlaneTexture(pyramid, GROUND_TEXEL_M, GROUND_TILE_TEXELS, GROUND_PAD_TEXELS)
        self.atmosphere = atmosphere
        self.limit_m = limit_m

    def draw(self, canvas: Canvas, altitude_m: float, north_m: float, east_m: float, air: np.ndarray) -> None:
        """The rows below the horizon; ``air``: a canvas-sized image of the airlight."""
        img, ch, cw, down = canvas.image, canvas.height, canvas.width, canvas.down
        if math.isfinite(canvas.horizon_v):
            v0 = int(max(0, math.ceil(canvas.horizon_v)))
        else:
            v0 = 0 if down[0] > 0 else ch
        if v0 >= ch:
            return
        # Rows whose centre-column ground point is within the ground limit.
        centre = canvas.centre_rays(ch)
        with np.errstate(divide="ignore", invalid="ignore"):
            horiz = altitude_m * np.hypot(centre[0], centre[1]) / down  # forward ground distance
        near_rows = np.flatnonzero((down > 1e-12) & (horiz < self.limit_m))
        np.copyto(img[v0:], air[:ch - v0, :cw])
        if not len(near_rows):
            return
        va = max(v0, int(near_rows.min()))
        ned_from_pix = canvas.ned_from_pix
        hom = np.array([
            altitude_m * ned_from_pix[0] + north_m * ned_from_pix[2],
            altitude_m * ned_from_pix[1] + east_m * ned_from_pix[2],
            ned_from_pix[2],
        ])
        self.texture.draw(canvas, hom, va, ch, altitude_m, img)
        # Haze: slant distance alt |r| / down of every pixel; computed on every 8th column
        # (it varies slowly along a row) and interpolated; blended in chunks of rows, each
        # only where the frame reads the canvas.
        step = 8
        us = np.arange(0.5 * (step - 1), cw + step, step, dtype=np.float64)  # centres of 8-column blocks
        vv = np.arange(va, ch, dtype=np.float64)
        xn = (us - canvas.cx) / canvas.f
        yn = (vv - canvas.cy) / canvas.f
        norm = np.sqrt(1.0 + xn[None, :] ** 2 + yn[:, None] ** 2)
        t_small = np.exp(-self.atmosphere.sigma_per_m * altitude_m * norm / down[va:, None]).astype(np.float32)
        t_map = cv2.resize(t_small, (len(us) * step, ch - va), interpolation=cv2.INTER_LINEAR)
        for r0 in range(va, ch, canvas.chunk_rows):
            r1 = min(ch, r0 + canvas.chunk_rows)
            c0, c1 = canvas.columns(r0, r1)
            if c1 <= c0:
                continue
            t = t_map[r0 - va:r1 - va, c0:c1]
            rows = img[r0:r1, c0:c1]
            cv2.blendLinear(rows, air[:r1 - r0, c0:c1], t, 1.0 - t, dst=rows)


class Terrain:
    """A treeline or hills on a ring round the aircraft (module docstring)."""

    def __init__(self, kind: str, seed: int, distance_m: float, height_m: float, atmosphere: Atmosphere):
        self.profile = horizon_profile(kind, seed)
        self.distance_m, self.height_m = distance_m, height_m
        self.colour = atmosphere.haze(TREELINE_BGR if kind == "treeline" else HILLS_BGR, distance_m)

    def draw(self, canvas: Canvas, rc: np.ndarray, yaw: float, altitude_m: float) -> None:
        """Fill the terrain into the canvas (camera rotation ``rc``, NED -> canvas axes)."""
        cw, cx_c, cy_c, f = canvas.width, canvas.cx, canvas.cy, canvas.f
        d = self.distance_m
        half = math.atan2(max(cx_c, cw - cx_c), f) + 0.05
        n = max(16, int(cw / 3))
        az = yaw + np.linspace(-half, half, n)
        prof = self.profile
        idx = np.mod(az / math.tau * len(prof), len(prof))
        height = self.height_m * np.interp(idx, np.arange(len(prof) + 1), np.append(prof, prof[0]))
        ring = np.stack([d * np.cos(az), d * np.sin(az)], axis=1)
        top = np.column_stack([ring, altitude_m - height])   # NED relative to the camera (down positive)
        foot = np.column_stack([ring, np.full(n, altitude_m)])
        pts = np.concatenate([top, foot[::-1]]) @ rc.T
        if (pts[:, 2] <= 1.0).any():
            keep = pts[:, 2] > 1.0
            if keep.sum() < 3:
                return
            pts = pts[keep]
        uv = np.stack([f * pts[:, 0] / pts[:, 2] + cx_c, f * pts[:, 1] / pts[:, 2] + cy_c], axis=1)
        cv2.fillPoly(canvas.image, [np.rint(np.clip(uv, -1e5, 1e5) * 256).astype(np.int32)], self.colour,
                     cv2.LINE_AA, 8)


class Background:
    """Sky, clouds, ground, horizon terrain and haze of one camera (module docstring): lays
    out the canvas of each frame, has :class:`Sky`, :class:`Ground` and :class:`Terrain`
    draw into it, and turns it into the frame."""

    def __init__(self, camera_cfg, intrinsics):
        self.k = intrinsics
        self.f = CANVAS_SCALE * float(intrinsics.fx)
        self.atmosphere = Atmosphere(camera_cfg.visibility_m, AIRLIGHT_BGR)
        far_m = invisible_range_m(camera_cfg.visibility_m)
        seed = camera_cfg.scenery_seed
        self.terrain = None if camera_cfg.horizon == "none" else Terrain(
            camera_cfg.horizon, seed, camera_cfg.horizon_distance_m, camera_cfg.horizon_height_m, self.atmosphere)
        self.ground_limit_m = far_m if self.terrain is None else min(far_m, camera_cfg.horizon_distance_m)
        """Nothing on the ground farther than this is seen (haze, or the horizon terrain)."""
        clouds = cloud_pyramid(seed, round(camera_cfg.cloud_cover, 3)) if camera_cfg.cloud_cover > 0.0 else None
        self.sky = Sky(clouds, camera_cfg.visibility_m)
        self.ground = Ground(ground_pyramid(seed), self.atmosphere, self.ground_limit_m)
        w, h = intrinsics.width_px, intrinsics.height_px
        self._max_w, self._max_h = 4 * w, 4 * h
        self._shape = (0, 0)
        self._kf_inv = np.linalg.inv(intrinsics.camera_matrix)
        self._canvas = self._tmp = self._tmp2 = self._air = np.empty((0, 0, 3), np.uint8)
        self._grey = np.empty((0, 0), np.uint8)

    def draw(self, img: np.ndarray, rot: np.ndarray, north_m: float, east_m: float, altitude_m: float) -> None:
        """Fill ``img`` with the background seen with camera rotation ``rot`` (NED ->
        camera axes) from (north, east, altitude)."""
        axis = rot[2]  # optical axis in NED
        yaw = math.atan2(axis[1], axis[0]) if math.hypot(axis[0], axis[1]) > 1e-9 else 0.0
        pitch = math.atan2(-axis[2], math.hypot(axis[0], axis[1]))
        c, s = math.cos(yaw), math.sin(yaw)
        r_z = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        rc = _CAMERA_FROM_BODY @ body_from_level(0.0, pitch) @ r_z  # canvas camera: no roll
        q = rot @ rc.T  # canvas -> camera, a turn about the optical axis
        f = self.f
        # Final pixel -> canvas ray (pixel coordinates about the canvas principal point).
        m = np.diag([f, f, 1.0]) @ q.T @ self._kf_inv
        w, h = self.k.width_px, self.k.height_px
        corners = np.array([[-1.0, -1.0, 1.0], [w, -1.0, 1.0], [w, h, 1.0], [-1.0, h, 1.0]])
        cc = corners @ m.T
        cc = cc[:, :2] / cc[:, 2:3]
        x0, y0 = math.floor(cc[:, 0].min()) - 1, math.floor(cc[:, 1].min()) - 1
        cw = min(self._max_w, math.ceil(cc[:, 0].max()) + 2 - x0)
        ch = min(self._max_h, math.ceil(cc[:, 1].max()) + 2 - y0)
        cx_c, cy_c = -float(x0), -float(y0)
        self._scratch(ch, cw)
        k_c_inv = np.array([[1.0 / f, 0.0, -cx_c / f], [0.0, 1.0 / f, -cy_c / f], [0.0, 0.0, 1.0]])
        ned_from_pix = rc.T @ k_c_inv  # canvas pixel -> NED ray
        # Row v of the canvas: the NED down component of its rays is a + b v (any column).
        a_d, b_d = ned_from_pix[2, 2], ned_from_pix[2, 1]
        down = a_d + b_d * np.arange(ch, dtype=np.float64)
        # The horizon: down = 0. Sky above (down < 0), ground below.
        horizon_v = -a_d / b_d if abs(b_d) > 1e-12 else (math.inf if a_d < 0 else -math.inf)
        footprint = tuple((float(u) - x0, float(v) - y0) for u, v in cc.tolist())
        (ax, ay), (bx, by) = footprint[0], footprint[1]  # the frame's top edge
        slant = min(abs(by - ay), abs(bx - ax)) / max(abs(by - ay), abs(bx - ax), 1e-9)  # |tan| of the roll
        chunk = ch if slant < 1e-9 else max(HAZE_CHUNK_ROWS, min(ch, int(math.sqrt(CHUNK_COST_PX / slant))))
        canvas = Canvas(self._canvas[:ch, :cw], f, cx_c, cy_c, ned_from_pix, down, horizon_v, footprint, chunk)
        self.sky.draw(canvas, altitude_m, north_m, east_m, self._tmp, self._tmp2, self._grey)
        self.ground.draw(canvas, altitude_m, north_m, east_m, self._air)
        if self.terrain is not None:
            self.terrain.draw(canvas, rc, yaw, altitude_m)
        # Canvas -> frame: the turn about the optical axis.
        a = np.diag([f, f, 1.0]) @ q.T @ self._kf_inv
        a = np.array([[1.0, 0.0, cx_c], [0.0, 1.0, cy_c], [0.0, 0.0, 1.0]]) @ a
        a = a / a[2, 2]
        cv2.warpAffine(canvas.image, a[:2], (w, h), dst=img, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                       borderMode=cv2.BORDER_CONSTANT)  # the canvas covers the frame: no border is read

    def _scratch(self, ch: int, cw: int) -> None:
        """Canvas-sized work images, grown when a frame needs a larger canvas."""
        if ch <= self._shape[0] and cw <= self._shape[1]:
            return
        shape = (max(ch, self._shape[0]), max(cw, self._shape[1]), 3)
        self._canvas, self._tmp, self._tmp2 = (np.empty(shape, np.uint8) for _ in range(3))
        self._grey = np.empty(shape[:2], np.uint8)
        self._air = np.empty(shape, np.uint8)
        self._air[:] = _to_u8(AIRLIGHT_BGR)
        self._shape = shape[:2]
