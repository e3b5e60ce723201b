"""Obstacle detection from one camera frame: Canny edges -> bearings.

What is measured (companion.messages, DESIGN.md): the horizontal bearings of the
silhouette edges of cylinders (eqs (4)-(5)) and of the visible ends of walls (the
virtual obstacle of section 2.2), plus a wall's relative orientation psi - psi_w.

Method, per frame (all vectorised over edge pixels; no per-pixel Python):

1. Canny on the grey image; the edge pixels' rays (exact for a pinhole, from the ray
   table with distortion) are de-rotated into the level frame with the roll and pitch
   at capture time, giving each pixel a bearing eta and an elevation (tan_el =
   tan(elevation)).
2. Vertical world edges. The image of the world vertical through a pixel has
   direction t = (d_x - x d_z, d_y - y d_z) (d: world down in camera axes, (x, y) the
   pixel's normalised coordinates). A pixel whose intensity gradient is perpendicular to
   t (within ``vertical_tolerance_deg``) lies on a vertical edge, and after
   de-rotation every pixel of one vertical world edge has the same bearing. So the
   vertical edges are the peaks of a histogram of the bearings of those pixels within
   ``edge_band_deg`` of the horizon (bins uniform in tan(eta), ``bin_px`` pixels wide:
   nearly uniform in pixels across the image): runs of occupied bins holding at least
   ``min_edge_px`` pixels, split where a deep valley separates two peaks (a wall seen
   nearly end-on fills the bins between its two ends sparsely).
3. Sub-pixel bearing. Each edge pixel is re-located along its image row (or column,
   for edges nearer horizontal than 45 deg in the image) at the centroid of the
   intensity differences of one sign in a 7-pixel window: for an anti-aliased or
   blurred step, the derivative's centroid is the step position whatever the blur. The
   edge's bearing is the mean of its re-located pixels' bearings, re-taken over those
   within 1.5 px and then 0.5 px of it.
4. Obstacles. A collidable obstacle is taller than the aircraft flies, so it hides the
   horizon (elevation 0, known from the attitude) over its bearings, and its
   silhouette edges cross the horizon. The bearings along the horizon, from where it
   enters the image to where it leaves it, are cut at the vertical edges that cross it;
   an interval over which the sky does not come down to the horizon (no sky step,
   :meth:`EdgeDetector.sky_steps`, on it or up to ``terrain_max_deg`` above it: a hazy
   horizon has no Canny edge, a treeline or hills sit on it) is an obstacle, bounded by
   its two edges (or by the image border: a clipped edge). Adjacent such intervals are
   one obstacle (a textured surface's own vertical edges: bark, panel joints, windows). Obstacles lower than the
   aircraft do not reach the horizon and are flown over: they are not reported, as the
   geometric sensor does not report them. A frame without a single edge has no
   horizon either: an obstacle fills the view (both edges clipped).
5. Cylinder or wall, from the obstacle's top and bottom outlines (edge pixels inside
   the interval off the horizon). A wall's top (or foot) is a horizontal line: the
   level-frame points at height z below the camera on the line x sin(a) - y cos(a) = D
   satisfy tan_el = (z/D) sin(a - eta), a linear model tan_el = A cos(eta) + B sin(eta).
   A cylinder's outline is the near arc of its top (or base) circle: with the
   silhouette's centre eta_c and half-width beta (from its two edges), the near surface
   lies at d(eta) = rho [cos(delta) - sqrt(sin^2 beta - sin^2 delta)], delta = eta -
   eta_c, so tan_el = k / [cos(delta) - sqrt(sin^2 beta - sin^2 delta)] (one edge
   clipped: beta searched too). Both models are fitted by linear least squares near
   the obstacle's guidance end (the unclipped end nearer the nose; ``fit_window_deg``,
   so a curved wall is judged on its local curvature), or over the whole extent when
   that part of the outline is out of the image, and compared by their RMS residuals
   in pixels.
   Without enough outline (the obstacle fills the image height) the evidence is
   "unknown" and the tracker keeps the kind it had.
6. Wall orientation from the vanishing point. The de-rotated top and foot lines of a
   wall meet the horizon at the bearing of their vanishing point, which is the wall's
   direction a = psi_w - psi (tan_el = 0 at eta = a). Each fitted line gives a =
   atan2(A, -B) (mod pi); top and foot are combined weighted by their Fisher
   information, and ``wall_relative_heading_rad`` = psi - psi_w = -a, taken into
   (-pi/2, pi/2].

7. Range from the foot (when the camera's height h above flat ground is given). The
   foot of an obstacle seen at depression delta below the horizon is at horizontal
   range h / tan(delta) (DESIGN.md). The foot is an outline below the horizon, but so
   are a textured wall's rows of windows (above it in the image) and the ground's own
   lines in front (below it): the outline pixels inside the interval are binned by the
   elevation each gives at a reference bearing under the obstacle's model (a wall's
   line with the vanishing bearing of 6, so every line of the wall, foot or window row,
   is one bin; a cylinder's base arc from its two edges), and the foot is the lowest
   bin pair holding ``min_outline_px`` pixels over ``foot_min_cover`` of the obstacle's
   width (a wall's rows are above it; ground lines seldom follow the model that far).
   It is refitted by least squares on the pixels within ``horizon_fit_tol_px``: a
   cylinder's k in tan_el = k / [cos(delta) - sqrt(sin^2 beta - sin^2 delta)], k =
   -h / rho, nearest surface point at rho (1 - sin beta); a wall's line (A, B), its
   nearest point D = h / sqrt(A^2 + B^2) at the bearing of the line's normal, the foot
   at bearing eta at range D / cos(eta - eta_n) (:class:`companion.messages.Foot`).
   1-sigma: the fit's RMS over sqrt(n) with a floor ``foot_floor_px``, through
   d(range) = range^2 / h (1 + tan^2 delta) d(delta). A cylinder with one edge clipped
   (half-width unknown) or a foot below the image gives no range. A cylinder's foot is
   checked against where its silhouette edges end below (:meth:`EdgeDetector._foot`).

Needs the horizon in view (|pitch| below the vertical half field of view): a frame
without it gives no measurement (None). Occlusion: an obstacle in front of another
cuts it where their shades differ enough for an edge, and each visible part is
reported; of like shade, they merge into one extent bounded by the outer edges.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from itertools import pairwise

import cv2
import numpy as np

from companion.guidance import wrap_half_pi
from companion.messages import Foot, ObstacleKind
from companion.vision.camera_model import _CAMERA_FROM_BODY_AXES as _CAMERA_AXES_IN_BODY
from companion.vision.camera_model import CameraModel
from companion.vision.outline import family_candidates, line_coefficients, ransac_line

_WINDOW = np.arange(-3, 4)
_MAX_HALF_WIDTH_RAD = math.radians(80.0)
_N_BETA = 16
MAX_BEARING_DEG = 80.0
"""Edge pixels at larger bearings are ignored (beyond any field of view this code serves)."""
VALLEY_RATIO = 0.3
"""A histogram valley below this fraction of the lower neighbouring peak splits two edges."""
_RING_STEP = 4
"""Border pixels sampled to find the horizon (linear interpolation in between)."""
_SKY_COLUMN_PX = 2.0
"""The sky-step grid's columns are this far apart along the horizon (at the image centre)."""
_SKY_STEPS_PER_COLUMN = 2
"""Sky steps kept per grid column, from the top."""
_SKY_ABOVE_RAD = math.radians(1.0)
"""The sky-step grid reaches this far above the search band (room for the sky test)."""
_MIN_VISIBLE = 0.2
"""A foot candidate in view over less than this fraction of the obstacle's bearings is not judged."""
_COVER_TIE = 0.05
"""Outline coverages this close are a tie (the curve with more pixels is the outline)."""
_SAME_VANISHING_RAD = math.radians(5.0)
"""A wall's top and foot lines whose vanishing points are this close are the same wall's."""
_DIFF_POS = np.arange(-2.5, 3.0, 1.0)
_ONES = np.ones(6)


@dataclass(frozen=True)
class DetectionParams:
    """Tuning of the edge detector. Pixel quantities are at the image centre."""

    canny_low: float = 40.0
    """Canny hysteresis low threshold on the L1 Sobel magnitude (8-bit image)."""
    canny_high: float = 90.0
    """Canny high threshold: a 1-level step gives ~4, so ~25 grey levels of contrast."""
    vertical_tolerance_deg: float = 20.0
    """How far an edge pixel's direction may be from the image of the world vertical."""
    bin_px: float = 0.75
    """Bearing histogram bin width, px."""
    edge_band_deg: float = 15.0
    """Vertical edges are measured on their pixels within this elevation of the horizon."""
    min_edge_px: int = 25
    """Pixels (within the band) a vertical edge needs; a collidable obstacle's edge crosses
    the whole band (2 x 15 deg = 170 px at the image centre)."""
    horizon_band_px: float = 2.5
    """Half-height of the band around the computed horizon where its edge is looked for."""
    horizon_cover: float = 0.5
    """An interval is background when the horizon edge covers at least this fraction."""
    border_px: int = 4
    """Edge pixels this close to the image border are ignored (sub-pixel window)."""
    end_margin_px: float = 3.0
    """Outline pixels this close to an obstacle's edges are left out of the outline fits."""
    fit_window_deg: float = 25.0
    """Outline fits use the part of the obstacle within this bearing of its guidance end."""
    min_outline_px: int = 8
    """Outline pixels needed for a fit."""
    min_outline_span_px: float = 6.0
    """Bearing span an outline must cover for a fit, px."""
    outline_min_cover: float = 0.5
    """An outline (a wall's line or a cylinder's arc through the obstacle's edge pixels,
    companion.vision.outline) decides the kind only where it covers this fraction of the
    obstacle's bearings."""
    outline_cover_bin_px: float = 2.0
    """Bearing bins of an outline's coverage, px."""
    max_wall_residual_px: float = 0.8
    """A straight-line outline fits a wall at least this well (RMS, px)."""
    min_model_gap_px: float = 0.3
    """With both edges visible, the better model must win by this much (RMS, px)."""
    horizon_fit_tol_px: float = 1.0
    """The image's horizon line: edge pixels within this of a candidate line support it."""
    horizon_fit_min_px: int = 40
    """Pixels the image's horizon line needs (else the frame's attitude goes unchecked)."""
    horizon_fit_min_span_px: float = 80.0
    """Length along the line its supporting pixels must span, px (the roll from a shorter
    piece is too uncertain: 0.3 px of noise over 80 px is 0.2 deg)."""
    horizon_offset_min_px: int = 8
    """Pixels a horizon piece too short for a line needs to give the pitch alone."""
    horizon_fit_max_px: int = 160
    """At most this many candidate pixels (every k-th) are re-located and fitted: the cost
    bound of the horizon fit; pixel counts are scaled back by k."""
    foot_bin_px: float = 1.0
    """Foot search: outline pixels are binned by the depression they give at the obstacle's
    reference bearing, in bins this wide, px."""
    foot_min_cover: float = 0.4
    """A foot candidate's pixels must cover this fraction of the obstacle's bearings (in bins
    ``outline_cover_bin_px`` wide): a ground line in front crosses the model's curves, it
    does not follow one."""
    foot_floor_px: float = 0.3
    """Error of a fitted foot that more pixels do not reduce (anti-aliasing of near-horizontal
    edges, the horizon fit's pitch), px: the floor of the foot's 1-sigma."""
    foot_edge_gap_px: float = 12.0
    """A silhouette edge followed down from the horizon ends at the first gap this long in its
    pixels: there it meets the ground (its foot), px."""
    foot_edge_tol_px: float = 3.0
    """Twice the 1-sigma of where a silhouette edge ends, px."""
    foot_agree: float = 0.15
    """A cylinder's outline foot and its edges' ends confirm each other when their ranges
    differ by at most this fraction."""
    foot_unconfirmed_sigma: float = 0.25
    """A foot range from one cue alone (the outline or the edges' ends) has a 1-sigma of at
    least this fraction of it: it is gated beyond the detection range only when far beyond."""
    sky_step_min: float = 4.0
    """A sky boundary (the horizon, a treeline's or an obstacle's top) is a brightening upwards
    along the world vertical of at least this many grey levels over 2 px, after smoothing
    along the horizon (a hazy horizon: the sky 10-13 levels above the airlight)."""
    sky_step_smooth_px: int = 7
    """Smoothing along the horizon before the sky-step search, px (noise falls as its root)."""
    sky_ratio: float = 0.8
    """Above a sky step the image must be at least this fraction of the sky's brightness (the
    frame's 95th percentile above the predicted horizon): sky, not the lit side of a
    darker surface (an obstacle's window rows, a field beyond a hedge)."""
    terrain_max_deg: float = 1.5
    """A sky boundary up to this elevation above the horizon is terrain (a treeline or hills
    on the horizon): the horizon counts as present there. An obstacle whose top is lower
    is taken for terrain."""

    def __post_init__(self) -> None:
        positive = ("canny_low", "canny_high", "bin_px", "horizon_band_px", "end_margin_px", "fit_window_deg",
                    "min_outline_span_px", "outline_cover_bin_px",
                    "max_wall_residual_px", "horizon_fit_tol_px", "horizon_fit_min_span_px",
                    "foot_bin_px", "foot_floor_px", "foot_edge_gap_px", "foot_edge_tol_px", "foot_agree",
                    "foot_unconfirmed_sigma")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"DetectionParams.{name} must be a positive number, got {value!r}")
        if self.canny_low > self.canny_high:
            raise ValueError(f"DetectionParams: canny_low ({self.canny_low:g}) must not exceed canny_high "
                             f"({self.canny_high:g})")
        if not 0.0 < self.vertical_tolerance_deg < 45.0:
            raise ValueError("DetectionParams.vertical_tolerance_deg must be in (0, 45), "
                             f"got {self.vertical_tolerance_deg!r}")
        if not 0.0 < self.edge_band_deg < 90.0:
            raise ValueError(f"DetectionParams.edge_band_deg must be in (0, 90), got {self.edge_band_deg!r}")
        if not 0.0 < self.horizon_cover <= 1.0:
            raise ValueError(f"DetectionParams.horizon_cover must be in (0, 1], got {self.horizon_cover!r}")
        for name in ("min_edge_px", "min_outline_px", "horizon_fit_min_px", "horizon_offset_min_px",
                     "horizon_fit_max_px"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"DetectionParams.{name} must be an integer >= 1, got {value!r}")
        if not (isinstance(self.border_px, int) and self.border_px >= 4):
            raise ValueError(f"DetectionParams.border_px must be an integer >= 4 (the sub-pixel window reaches "
                             f"4 px from an edge pixel), got {self.border_px!r}")
        if not 0.0 < self.outline_min_cover <= 1.0:
            raise ValueError(f"DetectionParams.outline_min_cover must be in (0, 1], got {self.outline_min_cover!r}")
        if not 0.0 < self.foot_min_cover <= 1.0:
            raise ValueError(f"DetectionParams.foot_min_cover must be in (0, 1], got {self.foot_min_cover!r}")
        if not (isinstance(self.sky_step_smooth_px, int) and self.sky_step_smooth_px >= 1):
            raise ValueError("DetectionParams.sky_step_smooth_px must be an integer >= 1, "
                             f"got {self.sky_step_smooth_px!r}")
        if not (isinstance(self.sky_step_min, (int, float)) and self.sky_step_min > 0.0):
            raise ValueError(f"DetectionParams.sky_step_min must be a positive number, got {self.sky_step_min!r}")
        if not 0.0 < self.sky_ratio <= 1.0:
            raise ValueError(f"DetectionParams.sky_ratio must be in (0, 1], got {self.sky_ratio!r}")
        if not 0.0 <= self.terrain_max_deg < 10.0:
            raise ValueError(f"DetectionParams.terrain_max_deg must be in [0, 10), got {self.terrain_max_deg!r}")
        if self.min_model_gap_px < 0.0:
            raise ValueError(f"DetectionParams.min_model_gap_px must be >= 0, got {self.min_model_gap_px!r}")


@dataclass(frozen=True)
class Detection:
    """One obstacle found in one frame, before tracking (bearings in radians)."""

    left_bearing_rad: float
    right_bearing_rad: float
    left_clipped: bool
    right_clipped: bool
    kind_evidence: ObstacleKind | None
    """What the outline says, or None when the frame shows too little of it."""
    evidence_px: float
    """How clearly: the residual gap between the models (or to the wall threshold), px."""
    wall_relative_heading_rad: float | None
    """psi - psi_w if the outline fits a wall, in (-pi/2, pi/2], else None."""
    foot: Foot | None = None
    """The obstacle's foot measured over flat ground (docstring, 7); None when the height
    is unknown or the foot is out of view."""


@dataclass(frozen=True)
class FrameDetections:
    """Everything the detector found in one frame, for tracking and for overlays."""

    detections: tuple[Detection, ...]
    edges: np.ndarray
    """The Canny edge image (uint8, 255 on edges)."""
    edge_bearings_rad: tuple[float, ...]
    """Sub-pixel bearing of every vertical edge crossing the horizon."""
    horizon_bearings_rad: tuple[float, float]
    """Bearings where the horizon enters and leaves the image."""


@dataclass(frozen=True, eq=False)
class FrameEdges:
    """The Canny edge pixels of one grey frame, before any attitude is applied."""

    gray: np.ndarray
    edges: np.ndarray
    """The Canny edge image (uint8, 255 on edges; the ignored border cleared)."""
    x: np.ndarray
    y: np.ndarray
    gx: np.ndarray
    """Central-difference intensity gradient at each edge pixel (x, y: column, row)."""
    gy: np.ndarray
    xn: np.ndarray
    """Normalised (undistorted) coordinates x/z, y/z of each edge pixel's ray."""
    yn: np.ndarray

    @property
    def count(self) -> int:
        return len(self.x)


@dataclass(frozen=True)
class HorizonFit:
    """The horizon line found in the image, as the roll and pitch that put it there."""

    roll_rad: float
    pitch_rad: float
    pixels: int
    """Edge pixels on the line."""
    span_px: float
    """Length of the line they cover."""
    rms_px: float
    """Their RMS distance from the line."""
    roll_checked: bool = True
    """False when the visible horizon was too short for its slope: only the pitch was
    fitted (the line's offset), the roll is the one given."""


@dataclass(frozen=True, eq=False)
class SkySteps:
    """Sky boundaries near the predicted horizon (:meth:`EdgeDetector.sky_steps`): where the
    image brightens upwards along the world vertical with sky above it."""

    xn: np.ndarray
    """Normalised (undistorted) image coordinates of each step, so any attitude can
    de-rotate them."""
    yn: np.ndarray
    tan_el: np.ndarray
    """tan(elevation) of each step at the attitude it was looked for with."""
    sky_level: float
    """The sky's brightness the steps were judged against, grey levels."""

    @property
    def count(self) -> int:
        return len(self.xn)


@dataclass(frozen=True, eq=False)
class _ViewFloor:
    """The lowest elevation the usable image shows at each bearing (level frame): its border
    de-rotated, binned by bearing."""

    tan_eta: np.ndarray
    """Bin edges' tan(bearing), increasing."""
    min_tan_el: np.ndarray
    """Per bin: the lowest tan(elevation) of the border in it (+inf: the border not there)."""

    @classmethod
    def of(cls, level: tuple[np.ndarray, np.ndarray]) -> _ViewFloor:
        tan_eta, tan_el = level
        edges = np.linspace(float(tan_eta.min()), float(tan_eta.max()), 257)
        idx = np.clip(np.searchsorted(edges, tan_eta) - 1, 0, 255)
        low = np.full(256, np.inf)
        np.minimum.at(low, idx, tan_el)
        return cls(edges, low)

    def visible(self, eta: np.ndarray, tan_el: np.ndarray) -> np.ndarray:
        """Whether the directions (eta, tan_el) lie above the image's bottom border."""
        te = np.tan(eta)
        idx = np.searchsorted(self.tan_eta, te) - 1
        inside = (idx >= 0) & (idx < len(self.min_tan_el))
        low = np.where(inside, self.min_tan_el[np.clip(idx, 0, len(self.min_tan_el) - 1)], np.inf)
        return inside & (tan_el > low)


class EdgeDetector:
    """Canny + vertical-edge histogram + horizon occlusion (module docstring)."""

    def __init__(self, camera: CameraModel, params: DetectionParams = DetectionParams()):
        self.camera = camera
        self.params = params
        k = camera.intrinsics
        self._w, self._h = k.width_px, k.height_px
        self._f = k.fx
        self._bin = params.bin_px / k.fx  # in tan(eta)
        self._tan_max = math.tan(math.radians(MAX_BEARING_DEG))
        self._inv_bin = 1.0 / self._bin
        self._n_bins = int(math.ceil(2.0 * self._tan_max / self._bin)) + 2
        self._tan_band = math.tan(math.radians(params.edge_band_deg))
        self._sin2_tol = math.sin(math.radians(params.vertical_tolerance_deg)) ** 2
        self._cos2_horizon = math.cos(math.radians(30.0)) ** 2
        # The ring of pixels just inside the ignored border, in order round the image: where
        # the horizon enters and leaves the usable image, and the lowest elevation in view.
        b = params.border_px
        top = [(u, b) for u in range(b, self._w - b)]
        right = [(self._w - 1 - b, v) for v in range(b, self._h - b)]
        bottom = [(u, self._h - 1 - b) for u in range(self._w - 1 - b, b - 1, -1)]
        left = [(b, v) for v in range(self._h - 1 - b, b - 1, -1)]
        ring = np.array(top + right + bottom + left, dtype=np.float64)[::_RING_STEP]
        self._ring_xn, self._ring_yn = camera.normalized(ring[:, 0], ring[:, 1])
        self._border_xn, self._border_yn = self._ring_xn, self._ring_yn

    # ------------------------------------------------------------------ frame

    def edge_pixels(self, gray: np.ndarray) -> FrameEdges:
        """Canny edges of a grey frame, their gradients and their rays (camera frame)."""
        p = self.params
        w, h = self._w, self._h
        edges = cv2.Canny(gray, p.canny_low, p.canny_high)
        b = p.border_px
        edges[:b] = 0
        edges[h - b:] = 0
        edges[:, :b] = 0
        edges[:, w - b:] = 0
        nz = cv2.findNonZero(edges)
        xy = nz.reshape(-1, 2) if nz is not None else np.empty((0, 2), dtype=np.int32)
        x, y = xy[:, 0].astype(np.int64), xy[:, 1].astype(np.int64)
        idx = y * w + x
        g = gray.ravel()
        gx = g[idx + 1].astype(np.float64) - g[idx - 1]
        gy = g[idx + w].astype(np.float64) - g[idx - w]
        k = self.camera.intrinsics
        if k.has_distortion:
            assert self.camera.ray_x is not None and self.camera.ray_y is not None, \
                "a distorted camera has its ray table"
            xn, yn = np.take(self.camera.ray_x, idx), np.take(self.camera.ray_y, idx)
        else:  # the ray table is linear: compute it (no scattered reads of a large table)
            xn, yn = (x - k.cx) * (1.0 / k.fx), (y - k.cy) * (1.0 / k.fy)
        return FrameEdges(gray, edges, x, y, gx, gy, xn, yn)

    def horizon_in_view(self, roll_rad: float, pitch_rad: float) -> bool:
        """Whether this roll and pitch put the horizon across the usable image."""
        return self._horizon_span(self.camera.level_from_camera(roll_rad, pitch_rad)) is not None

    def sky_steps(self, gray: np.ndarray, roll_rad: float, pitch_rad: float, search_rad: float) -> SkySteps | None:
        """The sky boundaries within ``search_rad`` of elevation of where this roll and pitch
        put the horizon; None when they put it outside the image.

        The image is sampled on a de-rotated grid (columns 2 px apart along the horizon,
        uniform in tan(bearing); rows 1 px apart in elevation, from ``search_rad`` + 1 deg
        down to -``search_rad``; ``cv2.remap``), smoothed along the horizon over
        ``sky_step_smooth_px``; a step is a local maximum down a column of the brightening
        upwards over 2 px (the above-minus-below difference) of at least ``sky_step_min``
        levels, located to sub-pixel by a parabola, with the mean of the 5 px above it at
        least ``sky_ratio`` of the sky's brightness (sky above it); the highest two in each
        column are kept. A hazy horizon (sky a
        few per cent above the airlight, no Canny edge), a sharp one, a treeline's or
        hill's top and an obstacle's top are all such steps; ground texture (ground above
        the step) and the sky's own gradient (darker upwards) are not.
        """
        p = self.params
        m = self.camera.level_from_camera(roll_rad, pitch_rad)
        span = self._horizon_span(m)
        if span is None:
            return None
        f = self._f
        tan_eta = np.arange(math.tan(span[0]), math.tan(span[1]), _SKY_COLUMN_PX / f)
        top = math.tan(search_rad + _SKY_ABOVE_RAD)
        tan_el = top - np.arange(int((top + math.tan(search_rad)) * f) + 1) / f
        cam = self._grid_rays(m, tan_eta, tan_el)
        k_ = self.camera.intrinsics
        if k_.has_distortion:
            u, v = self.camera.project_camera_points(cam)
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                inv_z = np.where(cam[..., 2] > 0.0, 1.0 / cam[..., 2], np.nan)
            u, v = k_.fx * cam[..., 0] * inv_z + k_.cx, k_.fy * cam[..., 1] * inv_z + k_.cy
        b = p.border_px
        with np.errstate(invalid="ignore"):
            valid = (u >= b) & (u <= self._w - 1 - b) & (v >= b) & (v <= self._h - 1 - b)
        u = np.where(valid, u, -1.0).astype(np.float32)
        v = np.where(valid, v, -1.0).astype(np.float32)
        strip = cv2.remap(gray, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT).astype(np.float32)
        k = max(1, round(p.sky_step_smooth_px / _SKY_COLUMN_PX))
        smooth = cv2.blur(strip, (k, 1), borderType=cv2.BORDER_REPLICATE)
        # Rows i-6 .. i+1 and the smoothing window must lie inside the image.
        ok = cv2.erode(valid.astype(np.uint8), np.ones((15, k + 2), np.uint8), borderType=cv2.BORDER_CONSTANT,
                       borderValue=0).astype(bool)
        upper = smooth[(tan_el > 0.0)[:, None] & ok] if ok.any() else smooth[valid]
        if upper.size == 0:
            return None
        sample = upper[::3]
        sky_level = float(np.partition(sample, int(0.95 * (len(sample) - 1)))[int(0.95 * (len(sample) - 1))])
        d = smooth[:-2] - smooth[2:]  # d[i - 1]: row i's upper minus lower neighbour
        rows = len(tan_el)
        if rows < 10:
            return None
        box = cv2.blur(smooth, (1, 5), borderType=cv2.BORDER_REPLICATE)  # box[j]: mean of rows j-2 .. j+2
        di = d[6:rows - 3]  # rows i = 7 .. rows - 3
        peak = (di >= d[5:rows - 4]) & (di > d[7:rows - 2]) & (di >= p.sky_step_min) & ok[7:rows - 2]
        peak &= box[3:rows - 6] >= p.sky_ratio * sky_level  # the 5 rows i-6 .. i-2 above the step
        i = np.arange(7, rows - 2)
        # The sky's boundary is a column's highest step (or the next, under a cloud's base):
        # the hazy ground below the horizon is nearly as bright as the sky, and its field
        # edges are steps too, but never above the horizon.
        peak &= np.cumsum(peak, axis=0, dtype=np.uint8) <= _SKY_STEPS_PER_COLUMN
        r, c = np.nonzero(peak)
        if len(r) == 0:
            return SkySteps(np.empty(0), np.empty(0), np.empty(0), sky_level)
        row = i[r]
        d0, d1, d2 = d[row - 2, c], d[row - 1, c], d[row, c]
        curv = d0 - 2.0 * d1 + d2
        frac = np.where(curv < 0.0, 0.5 * (d0 - d2) / np.where(curv < 0.0, curv, -1.0), 0.0)
        t_el = tan_el[0] - (row + np.clip(frac, -0.5, 0.5)) / f
        t_eta = tan_eta[c]
        ce = np.sqrt(1.0 + t_eta * t_eta)
        ray = m[0][:, None] + m[1][:, None] * t_eta[None, :] - m[2][:, None] * (t_el * ce)[None, :]
        return SkySteps(ray[0] / ray[2], ray[1] / ray[2], t_el, sky_level)

    def _grid_rays(self, m: np.ndarray, tan_eta: np.ndarray, tan_el: np.ndarray) -> np.ndarray:
        """(rows, cols, 3) camera-frame rays of the level directions at bearings tan_eta
        (columns) and elevations tan_el (rows): (1, t, -s sqrt(1 + t^2)) turned by m^T."""
        ce = np.sqrt(1.0 + tan_eta * tan_eta)
        a = m[0][None, :] + tan_eta[:, None] * m[1][None, :]          # (cols, 3)
        b = ce[:, None] * m[2][None, :]                                # (cols, 3)
        return a[None, :, :] - tan_el[:, None, None] * b[None, :, :]

    def fit_horizon(self, steps: SkySteps, roll_rad: float, pitch_rad: float,
                    search_rad: float) -> HorizonFit | None:
        """The horizon line in the image, from the sky steps (:meth:`sky_steps`, found at this
        roll and pitch) within ``search_rad`` of elevation of where this roll and pitch put
        it; None when too little of it shows.

        The horizon is the image of the level plane's directions, the line
        d . (x_n, y_n, 1) = 0 with d the world down in camera axes,
        d = (sin(phi) cos(theta), cos(phi) cos(theta), -sin(theta)): a line fitted
        through its steps gives roll and pitch. A RANSAC over pairs far apart along the
        predicted line (deterministic: evenly spaced pairs at three separations) keeps
        the line with most steps within ``horizon_fit_tol_px``, refined by total least
        squares on them, then on those within half of it. Obstacle tops, a treeline's
        crowns and cloud bases are outliers to it. A horizon shorter than
        ``horizon_fit_min_span_px`` (obstacles across most of the view) gives its offset
        only: the pitch, with the roll as given (``roll_checked`` False).
        """
        p = self.params
        m = self.camera.level_from_camera(roll_rad, pitch_rad)
        d0, d1, d2 = m[2]
        sel = np.flatnonzero(np.abs(steps.tan_el) < math.tan(search_rad))
        if len(sel) < p.horizon_offset_min_px:
            return None
        stride = -(-len(sel) // p.horizon_fit_max_px)
        sel = sel[::stride]
        px, py = steps.xn[sel], steps.yn[sel]
        tol = p.horizon_fit_tol_px / self._f
        line = self._fit_line(px, py, d0, d1, tol, stride) if len(px) * stride >= p.horizon_fit_min_px else None
        if line is not None:
            a, b_, c_, inliers = line
            along = px[inliers] * -b_ + py[inliers] * a
            span_px = float(along.max() - along.min()) * self._f
            if span_px >= p.horizon_fit_min_span_px:
                rms_px = float(np.sqrt(np.mean((a * px[inliers] + b_ * py[inliers] + c_) ** 2))) * self._f
                if a * d0 + b_ * d1 + c_ * d2 < 0.0:  # the line's normal has either sign: take the down side
                    a, b_, c_ = -a, -b_, -c_
                roll_fit, pitch_fit = self._body_attitude(a, b_, c_)
                return HorizonFit(roll_fit, pitch_fit, int(np.count_nonzero(inliers)) * stride, span_px, rms_px)
        # Too little horizon for its slope: its offset from the predicted line (the
        # densest 1-px band of distances) gives the pitch, the roll kept as given.
        hd = math.hypot(d0, d1)
        dist = (d0 * px + d1 * py + d2) / hd
        lo = float(dist.min())
        counts = np.bincount(((dist - lo) / tol).astype(np.int64))
        pair = counts[:-1] + counts[1:] if len(counts) > 1 else counts
        k = int(np.argmax(pair))
        sel = (dist >= lo + k * tol) & (dist < lo + (k + 2) * tol)
        for t in (tol, 0.5 * tol):
            offset = float(np.median(dist[sel]))
            sel = np.abs(dist - offset) < t
            if np.count_nonzero(sel) * stride < p.horizon_offset_min_px:
                return None
        offset = float(dist[sel].mean())
        along = (px[sel] * -d1 + py[sel] * d0) / hd
        rms_px = float(np.sqrt(np.mean((dist[sel] - offset) ** 2))) * self._f
        c_ = d2 - offset * hd  # the predicted line moved by the offset: d0 x + d1 y + c_ = 0
        return HorizonFit(roll_rad, self._body_attitude(d0, d1, c_)[1], int(np.count_nonzero(sel)) * stride,
                          float(along.max() - along.min()) * self._f, rms_px, roll_checked=False)

    def _body_attitude(self, a: float, b: float, c: float) -> tuple[float, float]:
        """(roll, pitch) of the aircraft whose camera sees the horizon a x + b y + c = 0
        (normalised image coordinates, (a, b, c) the world down in camera axes, up to
        scale): into the mount's body-like axes, then the mount pitch taken out."""
        d_cam = np.array([a, b, c]) / math.sqrt(a * a + b * b + c * c)
        d_body = self.camera.body_from_mount @ (_CAMERA_AXES_IN_BODY @ d_cam)
        return math.atan2(d_body[1], d_body[2]), math.asin(max(-1.0, min(1.0, -d_body[0])))

    def _fit_line(self, px, py, d0, d1, tol, stride):
        """RANSAC + total least squares line (a, b, c, inliers) through the candidates, or
        None with fewer than ``horizon_fit_min_px`` on it (:meth:`fit_horizon`)."""
        p = self.params
        # Pairs far apart along the predicted line: its direction in the image is (-d1, d0).
        order = np.argsort(px * -d1 + py * d0)
        px, py = px[order], py[order]
        n = len(px)
        i_list, j_list = [], []
        for sep in (n // 2, n // 4, n // 8):
            if sep >= 1:
                i = np.linspace(0, n - 1 - sep, 16).astype(np.int64)
                i_list.append(i)
                j_list.append(i + sep)
        i, j = np.concatenate(i_list), np.concatenate(j_list)
        nx, ny = -(py[j] - py[i]), px[j] - px[i]
        length = np.hypot(nx, ny)
        ok = length > 0.0
        if not ok.any():
            return None
        nx, ny = nx[ok] / length[ok], ny[ok] / length[ok]
        c = -(nx * px[i[ok]] + ny * py[i[ok]])
        res = np.abs(nx[:, None] * px[None, :] + ny[:, None] * py[None, :] + c[:, None])
        best = int(np.argmax(np.count_nonzero(res < tol, axis=1)))
        inliers = res[best] < tol
        line = None
        for t in (tol, 0.5 * tol):
            if line is not None:
                inliers = np.abs(line[0] * px + line[1] * py + line[2]) < t
            if np.count_nonzero(inliers) * stride < p.horizon_fit_min_px or np.count_nonzero(inliers) < 2:
                return None
            line = _total_least_squares_line(px[inliers], py[inliers])
        inliers_in_order = np.empty(n, dtype=bool)
        inliers_in_order[order] = inliers
        return line + (inliers_in_order,)

    def detect(self, frame: FrameEdges, roll_rad: float, pitch_rad: float,
               height_m: float | None = None, steps: SkySteps | None = None) -> FrameDetections | None:
        """Obstacles in a frame's edges, de-rotated with this roll and pitch; None without a
        horizon in view. ``height_m``: the camera's height above flat ground, for ranging
        the obstacles' feet (docstring, 7); None: no ranges. ``steps``: the frame's sky
        steps (:meth:`sky_steps`, at any attitude near this one); None: found here."""
        p = self.params
        m = self.camera.level_from_camera(roll_rad, pitch_rad)
        horizon = self._horizon_span(m)
        if horizon is None:
            return None
        if steps is None:
            steps = self.sky_steps(frame.gray, roll_rad, pitch_rad, math.radians(p.terrain_max_deg) + _SKY_ABOVE_RAD)
        # Few or no edges still mean something here (the horizon hidden: an obstacle fills
        # the view); telling that from a blind camera is the pipeline's health check.
        gray, x, y, gx, gy, xn, yn = frame.gray, frame.x, frame.y, frame.gx, frame.gy, frame.xn, frame.yn
        lx = m[0, 0] * xn + m[0, 1] * yn + m[0, 2]
        ly = m[1, 0] * xn + m[1, 1] * yn + m[1, 2]
        lz = m[2, 0] * xn + m[2, 1] * yn + m[2, 2]
        # Image direction of the world vertical at each pixel (normalised coordinates):
        # t = d_xy - (x, y) d_z, d = world down in camera axes = m's last row.
        dz = m[2, 2]
        tx = m[2, 0] - xn * dz
        ty = m[2, 1] - yn * dz
        g_dot_t = gx * tx + gy * ty
        g_dot_t *= g_dot_t
        g2t2 = (gx * gx + gy * gy) * (tx * tx + ty * ty)
        # Bins are uniform in tan(eta), i.e. nearly uniform in pixels across the image.
        with np.errstate(divide="ignore", invalid="ignore"):
            tan_eta = ly / lx
            tan_el = -lz / np.sqrt(lx * lx + ly * ly)
        bins = ((tan_eta + self._tan_max) * self._inv_bin).astype(np.int64)
        ahead = (lx > 0.0) & (bins >= 1) & (bins < self._n_bins - 1)
        # Work on the bins this frame uses only (its edge pixels and its horizon).
        h_lo, h_hi = (int((math.tan(e) + self._tan_max) * self._inv_bin) for e in horizon)
        used = bins[ahead]
        offset = min(int(used.min()) if len(used) else h_lo, h_lo) - 1
        bins -= offset
        n_bins = max(int(used.max()) - offset if len(used) else 0, h_hi - offset) + 2
        near_horizon = ahead & (np.abs(tan_el) < self._tan_band)
        vertical = g_dot_t <= self._sin2_tol * g2t2
        band = p.horizon_band_px / self._f
        on_horizon = near_horizon & (g_dot_t >= self._cos2_horizon * g2t2) & (np.abs(tan_el) < band)
        cover = self._sky_cover(steps, m, offset, n_bins, band)

        v = near_horizon & vertical
        edge_list = self._vertical_edges(gray, x[v], y[v], gx[v], gy[v], bins[v], n_bins, tan_el[v], m, band)
        outline = ahead & ~vertical & ~on_horizon
        eta_o = np.arctan(tan_eta[outline])

        def bottoms(bearings: list[float]) -> dict[float, float | None]:
            return self._edge_bottoms(bearings, tan_eta, tan_el, ahead & vertical, m, bins, offset, n_bins)

        floor = _ViewFloor.of(self._ring_level(m)) if height_m is not None else None
        detections = self._obstacles(edge_list, horizon, cover, offset, eta_o, tan_el[outline], height_m, bottoms,
                                     floor)
        return FrameDetections(tuple(detections), frame.edges, tuple(e[0] for e in edge_list), horizon)

    def _sky_cover(self, steps: SkySteps | None, m: np.ndarray, offset: int, n_bins: int, band: float) -> np.ndarray:
        """Bins where the sky comes down to the horizon, or to terrain at most
        ``terrain_max_deg`` above it: a sky step (:meth:`sky_steps`) within ``band`` below
        the horizon up to that elevation, dilated over the gaps between the steps' columns."""
        cover = np.zeros(n_bins, dtype=bool)
        if steps is None or steps.count == 0:
            return cover
        lx = m[0, 0] * steps.xn + m[0, 1] * steps.yn + m[0, 2]
        ly = m[1, 0] * steps.xn + m[1, 1] * steps.yn + m[1, 2]
        lz = m[2, 0] * steps.xn + m[2, 1] * steps.yn + m[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            tan_el = -lz / np.sqrt(lx * lx + ly * ly)
            bins = ((ly / lx + self._tan_max) * self._inv_bin).astype(np.int64) - offset
        near = (lx > 0.0) & (tan_el > -band) & (tan_el < math.tan(math.radians(self.params.terrain_max_deg)) + band)
        near &= (bins >= 0) & (bins < n_bins)
        cover[bins[near]] = True
        # Steps are _SKY_COLUMN_PX apart: dilate over the bins between them.
        for _ in range(int(math.ceil(_SKY_COLUMN_PX / self.params.bin_px / 2.0))):
            cover[1:-1] |= cover[:-2] | cover[2:]
        return cover

    def _bin_of(self, eta_rad: float, offset: int, n_bins: int) -> int:
        """The (offset) bin of a bearing, clamped to the frame's bins."""
        b = int(math.floor((math.tan(eta_rad) + self._tan_max) * self._inv_bin)) - offset
        return min(max(b, 0), n_bins)

    # ------------------------------------------------------------------ parts

    def _ring_level(self, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tan bearing, tan elevation) of the usable image's border, in front of the camera."""
        xn, yn = self._border_xn, self._border_yn
        lx = m[0, 0] * xn + m[0, 1] * yn + m[0, 2]
        ly = m[1, 0] * xn + m[1, 1] * yn + m[1, 2]
        lz = m[2, 0] * xn + m[2, 1] * yn + m[2, 2]
        ahead = lx > 1e-6
        lx, ly, lz = lx[ahead], ly[ahead], lz[ahead]
        return ly / lx, -lz / np.sqrt(lx * lx + ly * ly)

    def _horizon_span(self, m: np.ndarray) -> tuple[float, float] | None:
        """Bearings (left, right) where the horizon crosses the usable image border.

        The horizon is where a ray's level-frame z is 0. Undistorted camera: the line
        lz(u, v) = 0 is straight, met with the rectangle's sides; else the border ring
        of the ray table is searched for the sign changes of lz.
        """
        k = self.camera.intrinsics
        if k.has_distortion:
            xn, yn = self._ring_xn, self._ring_yn
            lz = m[2, 0] * xn + m[2, 1] * yn + m[2, 2]
            s = lz > 0.0
            flips = np.flatnonzero(s != np.roll(s, -1))
            if len(flips) != 2:
                return None
            points = []
            for i in flips:
                j = (i + 1) % len(xn)
                t = lz[i] / (lz[i] - lz[j])
                points.append((xn[i] + t * (xn[j] - xn[i]), yn[i] + t * (yn[j] - yn[i])))
        else:
            b = self.params.border_px
            x0, x1 = (b - k.cx) / k.fx, (self._w - 1 - b - k.cx) / k.fx
            y0, y1 = (b - k.cy) / k.fy, (self._h - 1 - b - k.cy) / k.fy
            a_, b_, c_ = m[2, 0], m[2, 1], m[2, 2]  # lz = a x + b y + c
            points = []
            if abs(b_) > 1e-12:
                for x in (x0, x1):
                    y = -(a_ * x + c_) / b_
                    if y0 <= y <= y1:
                        points.append((x, y))
            if abs(a_) > 1e-12:
                for y in (y0, y1):
                    x = -(b_ * y + c_) / a_
                    if x0 < x < x1:
                        points.append((x, y))
            if len(points) != 2:
                return None
        etas = []
        for px, py in points:
            v = m @ np.array([px, py, 1.0])
            etas.append(math.atan2(v[1], v[0]))
        lo, hi = min(etas), max(etas)
        if (hi - lo) * self._f < 4.0 * self.params.min_outline_span_px:
            return None
        return lo, hi

    def _vertical_edges(self, gray, x, y, gx, gy, bins, n_bins, tan_el, m, band) -> list[tuple[float, int]]:
        """(bearing, pixel count) of each vertical edge that crosses the horizon."""
        p = self.params
        if len(bins) < p.min_edge_px:
            return []
        counts = np.bincount(bins, minlength=n_bins)
        solid = np.concatenate([[0], (counts >= 2).astype(np.int8), [0]])
        change = np.diff(solid)
        starts, ends = np.flatnonzero(change == 1), np.flatnonzero(change == -1)
        csum = np.concatenate([[0], np.cumsum(counts)])
        keep = csum[ends] - csum[starts] >= p.min_edge_px
        starts, ends = _split_runs(counts, starts[keep], ends[keep], p.min_edge_px)
        if len(starts) == 0:
            return []
        n_runs = len(starts)
        step = np.zeros(n_bins + 1, dtype=np.int64)
        step[starts] += 1
        step[ends] -= 1
        first = np.zeros(n_bins, dtype=np.int64)
        first[starts] = 1
        run_of_bin = np.where(np.cumsum(step)[:-1] > 0, np.cumsum(first) - 1, -1)
        run = run_of_bin[bins]
        sel = run >= 0
        x, y, gx, gy, run, tan_el = x[sel], y[sel], gx[sel], gy[sel], run[sel], tan_el[sel]
        eta_sub = self._subpixel_bearing(gray, x, y, gx, gy, m)
        count = np.bincount(run, minlength=n_runs)
        below = np.bincount(run[tan_el < -band], minlength=n_runs) > 0
        above = np.bincount(run[tan_el > band], minlength=n_runs) > 0
        # Robust mean per run: the mean, then the mean of the pixels close to it.
        ref = np.bincount(run, weights=eta_sub, minlength=n_runs) / count
        for tol_px in (1.5, 0.5):
            close = np.abs(eta_sub - ref[run]) <= tol_px / self._f
            n_close = np.bincount(run[close], minlength=n_runs)
            ref = np.where(n_close > 0,
                           np.bincount(run[close], weights=eta_sub[close], minlength=n_runs) / np.maximum(n_close, 1),
                           ref)
        # An edge must cross the horizon; one that does not belongs to a low obstacle,
        # flown over.
        crosses = below & above
        return [(float(e), int(n)) for e, n in zip(ref[crosses], count[crosses], strict=True)]

    def _subpixel_bearing(self, gray, x, y, gx, gy, m) -> np.ndarray:
        """Bearing of each edge pixel re-located to sub-pixel precision (docstring, 3)."""
        u, v = self._subpixel_position(gray, x, y, gx, gy)
        xn, yn = self.camera.normalized(u, v)
        lx = m[0, 0] * xn + m[0, 1] * yn + m[0, 2]
        ly = m[1, 0] * xn + m[1, 1] * yn + m[1, 2]
        return np.arctan2(ly, lx)

    def _subpixel_position(self, gray, x, y, gx, gy) -> tuple[np.ndarray, np.ndarray]:
        """Edge pixels re-located along their row (or column, for edges nearer horizontal)
        at the centroid of the intensity differences of the gradient's sign (docstring, 3)."""
        w = self._w
        g = gray.ravel()
        along_row = np.abs(gx) >= np.abs(gy)
        step = np.where(along_row, 1, w)
        idx = y * w + x
        window = g[idx[:, None] + step[:, None] * _WINDOW[None, :]].astype(np.int16)
        diffs = window[:, 1:] - window[:, :-1]
        sign = np.where(along_row, gx, gy) < 0
        diffs[sign] *= -1
        np.maximum(diffs, 0, out=diffs)
        weights = diffs.astype(np.float64)
        offset = (weights @ _DIFF_POS) / np.maximum(weights @ _ONES, 1.0)
        return x + np.where(along_row, offset, 0.0), y + np.where(along_row, 0.0, offset)

    def _edge_bottoms(self, bearings: list[float], tan_eta: np.ndarray, tan_el: np.ndarray, cand: np.ndarray,
                      m: np.ndarray, bins: np.ndarray, offset: int, n_bins: int) -> dict[float, float | None]:
        """Where each vertical edge, followed down from the horizon, ends: tan(elevation) of
        its lowest pixel before a gap of ``foot_edge_gap_px``, or None when it runs out of
        the image (the foot below the view). A silhouette edge ends at the obstacle's foot
        (against the ground it keeps an edge while the shades differ)."""
        p = self.params
        f = self._f
        out: dict[float, float | None] = {}
        if not bearings:
            return out
        # Only the pixels in the bins around an edge's bearing (a lookup, not a search).
        near_edge = np.zeros(n_bins, dtype=bool)
        reach = int(math.ceil(2.0 / p.bin_px)) + 1
        for e in bearings:
            k = self._bin_of(e, offset, n_bins)
            near_edge[max(0, k - reach): k + reach + 1] = True
        in_bins = (bins >= 0) & (bins < n_bins)
        keep = cand & in_bins
        keep[keep] = near_edge[bins[keep]]
        keep &= tan_el < p.horizon_band_px / f
        te, tl = tan_eta[keep], tan_el[keep]
        order = np.argsort(te)
        te, tl = te[order], tl[order]
        found_e, found_b = [], []
        for e in bearings:
            t = math.tan(e)
            i0, i1 = np.searchsorted(te, (t - 2.0 / f, t + 2.0 / f))
            if i1 <= i0:
                continue
            z = np.sort(tl[i0:i1])[::-1]  # down from the horizon
            step = -np.diff(z) * f / (1.0 + z[1:] * z[1:])  # gaps in px of elevation
            gaps = np.flatnonzero(step > p.foot_edge_gap_px)
            found_e.append(e)
            found_b.append(float(z[gaps[0]] if len(gaps) else z[-1]))
        if not found_e:
            return out
        # Below the view? The point a gap below each bottom, inside the usable image or not.
        eta = np.array(found_e)
        el = np.arctan(np.array(found_b)) - (p.foot_edge_gap_px + 1.0) / f
        ce = np.cos(el)
        rays = np.stack([ce * np.cos(eta), ce * np.sin(eta), -np.sin(el)], axis=1) @ m
        u, v = self.camera.project_camera_points(rays)
        b = p.border_px
        with np.errstate(invalid="ignore"):
            inside = (u >= b) & (u <= self._w - 1 - b) & (v >= b) & (v <= self._h - 1 - b)
        for e, bottom, ok in zip(found_e, found_b, inside.tolist(), strict=True):
            out[e] = bottom if ok else None
        return out

    def _obstacles(self, edges, horizon, cover, offset, eta_o, tan_o, height_m: float | None,
                   bottoms_of: Callable[[list[float]], dict[float, float | None]] | None = None,
                   floor: _ViewFloor | None = None) -> list[Detection]:
        """Cut the horizon at the edges; intervals without horizon are obstacles."""
        lo, hi = horizon
        bearings = [lo] + [e for e, _ in edges if lo < e < hi] + [hi]
        margin = self.params.end_margin_px / self._f
        found: list[tuple[float, float, bool, bool]] = []
        for i in range(len(bearings) - 1):
            a, b = bearings[i], bearings[i + 1]
            if (i == 0 or i == len(bearings) - 2) and len(bearings) > 2 and math.tan(b) - math.tan(a) < margin:
                continue  # a sliver (px ~ f tan) between an edge and the image border: too narrow to show its horizon
            n = len(cover)
            ia, ib = self._bin_of(a + margin, offset, n), self._bin_of(b - margin, offset, n)
            if ib <= ia:
                ia, ib = self._bin_of(a, offset, n) + 1, self._bin_of(b, offset, n)
                if ib <= ia:
                    continue
            if cover[ia:ib].mean() >= self.params.horizon_cover:
                continue
            if found and found[-1][1] == a:
                # Two obstacle intervals meeting at an edge are one obstacle: the edge is its
                # surface's texture (bark, panel joints, windows), or two obstacles overlapping
                # in view, reported as one extent.
                found[-1] = (found[-1][0], b, found[-1][2], i == len(bearings) - 2)
            else:
                found.append((a, b, i == 0, i == len(bearings) - 2))
        out = []
        bottoms: dict[float, float | None] = {}
        if height_m is not None and bottoms_of is not None:  # the obstacles' unclipped edges only
            bottoms = bottoms_of([e for a, b, lc, rc in found for e, c in ((a, lc), (b, rc)) if not c])
        for a, b, left_clipped, right_clipped in found:
            kind, evidence, rel = self._classify(a, b, left_clipped, right_clipped, eta_o, tan_o)
            foot = None
            if height_m is not None:
                ends = {e: bottoms.get(e, math.nan) for e, clipped in ((a, left_clipped), (b, right_clipped))
                        if not clipped}
                foot = self._foot(a, b, left_clipped, right_clipped, kind, rel, eta_o, tan_o, height_m, ends, floor)
            out.append(Detection(a, b, left_clipped, right_clipped, kind, evidence, rel, foot))
        return out

    def _foot(self, a: float, b: float, left_clipped: bool, right_clipped: bool, kind: ObstacleKind | None,
              rel: float | None, eta_o: np.ndarray, tan_o: np.ndarray, height_m: float,
              ends: dict[float, float | None] | None = None, floor: _ViewFloor | None = None) -> Foot | None:
        """The obstacle's foot between bearings a and b, at height ``height_m`` (docstring, 7).
        ``ends``: tan(elevation) where its unclipped edges end below (None: below the view,
        NaN: not followed), from :meth:`_edge_bottoms`. A cylinder whose base outline is
        too small or hidden (a pole) is ranged from where its edges end: the lower of the
        two is the base's tangent point, the nearest point lower by its base arc."""
        if kind is not ObstacleKind.WALL and any(v is None for v in (ends or {}).values()):
            # An edge runs out of the bottom of the image: so does the base (a cylinder's
            # lowest outline in view is then a panel joint or a ring of bark, a line of the
            # same model higher up, which would put it too far).
            return None
        if kind is ObstacleKind.WALL or (left_clipped and right_clipped):
            # A wall's foot is its line (the edges' ends are its ends, not its nearest point).
            return self._outline_foot(a, b, left_clipped, right_clipped, kind, rel, eta_o, tan_o, height_m, floor)
        if left_clipped or right_clipped:
            return self._clipped_cylinder_foot(a, b, left_clipped, eta_o, tan_o, height_m, ends or {})
        found = self._edge_foot(a, b, left_clipped, right_clipped, height_m, ends or {})
        if found is None:
            # The edges were not followed below the horizon: nothing says an outline is the
            # base and not a line higher up it (which would put it too far).
            return None
        edge, _ = found
        agree = self.params.foot_agree
        # The lowest outline is often a ground line in front of the base: the outline nearest
        # where the edges end, if it confirms them, is the base (its fit the more precise).
        near_edges = self._outline_foot(a, b, left_clipped, right_clipped, kind, rel, eta_o, tan_o, height_m,
                                        floor, -math.atan(height_m / edge.range_m))
        if near_edges is not None and abs(near_edges.range_m - edge.range_m) <= agree * max(near_edges.range_m,
                                                                                           edge.range_m):
            return near_edges
        foot = self._outline_foot(a, b, left_clipped, right_clipped, kind, rel, eta_o, tan_o, height_m, floor)
        if foot is None:
            # The edges alone, disagreeing (a pole, too thin for an outline): trusted to
            # foot_unconfirmed_sigma of its range at the least.
            sigma = max(edge.range_sigma_m, self.params.foot_unconfirmed_sigma * edge.range_m)
            return replace(edge, range_sigma_m=sigma)
        # They disagree (a ground line below the base, or an edge continued by the ground's):
        # the nearer, with the disagreement as its uncertainty.
        near = min(foot, edge, key=lambda x: x.range_m)
        return replace(near, range_sigma_m=max(near.range_sigma_m, abs(foot.range_m - edge.range_m)))

    def _clipped_cylinder_foot(self, a: float, b: float, left_clipped: bool, eta_o: np.ndarray, tan_o: np.ndarray,
                               height_m: float, ends: dict[float, float | None]) -> Foot | None:
        """The foot of a cylinder with one edge clipped by the image border: its half-width
        beta is unknown, but its base arc passes through where its visible edge ends (the
        tangent point, tan_el = k / cos(beta)); of the arcs so drawn over a grid of beta,
        the one the foot's outline pixels cover most (at least ``foot_min_cover``) is the
        base, k refitted on its pixels; its 1-sigma covers the arcs covering nearly as
        much. None without the edge's end or such an arc."""
        p = self.params
        f = self._f
        edge_bearing = b if left_clipped else a
        v = ends.get(edge_bearing, math.nan)
        if v is None or not v < 0.0:
            return None
        margin = p.end_margin_px / f
        lo, hi = a + margin, b - margin
        sel = (eta_o > lo) & (eta_o < hi) & (tan_o < 0.0)
        if np.count_nonzero(sel) < p.min_outline_px or hi <= lo:
            return None
        eta, t = eta_o[sel], tan_o[sel]
        to_px = f / (1.0 + t * t)
        bins = np.clip(((eta - lo) * f / p.outline_cover_bin_px).astype(np.int64), 0, None)
        n_bins = max(1, int(math.ceil((hi - lo) * f / p.outline_cover_bin_px)))
        results = []
        for beta in np.geomspace(0.5 * (b - a) + 1e-6, max(0.5 * (b - a), _MAX_HALF_WIDTH_RAD) + 2e-6,
                                 _N_BETA).tolist():
            centre = b - beta if left_clipped else a + beta
            shape = _cylinder_shape(eta - centre, math.sin(beta))
            k = v * math.cos(beta)
            close = np.abs((t - k / shape) * to_px) <= p.horizon_fit_tol_px
            if np.count_nonzero(close) < p.min_outline_px:
                continue
            cover = np.count_nonzero(np.bincount(np.minimum(bins[close], n_bins - 1), minlength=n_bins)) / n_bins
            fit = _foot_fit(eta[close], t[close], shape[close], False, f)
            if fit is None or not fit[0][0] < 0.0:
                continue
            k_fit = fit[0][0]
            rms_px = float(np.sqrt(np.mean(fit[1] ** 2)))
            results.append((cover, -height_m / k_fit * (1.0 - math.sin(beta)), rms_px, int(np.count_nonzero(close))))
        if not results:
            return None
        best = max(results, key=lambda r: r[0])
        if best[0] < p.foot_min_cover:
            return None
        nearest = best[1]
        t_near = height_m / nearest
        sigma_px = math.sqrt(best[2] ** 2 / best[3] + p.foot_floor_px ** 2)
        sigma = nearest * nearest / height_m * (1.0 + t_near * t_near) * sigma_px / f
        spread = max(abs(r[1] - nearest) for r in results if r[0] >= best[0] - _COVER_TIE)
        return Foot(nearest, max(sigma, spread), None, None)

    def _edge_foot(self, a: float, b: float, left_clipped: bool, right_clipped: bool, height_m: float,
                   ends: dict[float, float | None]) -> tuple[Foot, bool] | None:
        """A cylinder's foot from where its edges end (:meth:`_edge_bottoms`): each end is a
        tangent point of its base, at the same range for both edges, the nearest point lower
        by the base arc. None with an edge clipped, below the view, not followed below the
        horizon; when the two ends disagree by more than ``foot_agree`` (a wall taken for a
        cylinder, or an edge lost against the ground), the nearer, with the disagreement as
        its 1-sigma. With the foot, whether the two ends agreed."""
        if left_clipped or right_clipped:
            return None
        values = [ends.get(a, math.nan), ends.get(b, math.nan)]
        if any(v is None or not v < 0.0 for v in values):
            return None
        beta = 0.5 * (b - a)
        f = self._f
        feet = []
        for v in values:
            assert v is not None
            t_near = -v * math.cos(beta) / (1.0 - math.sin(beta))
            nearest = height_m / t_near
            sigma = nearest * nearest / height_m * (1.0 + t_near * t_near) * 0.5 * self.params.foot_edge_tol_px / f
            feet.append(Foot(nearest, sigma, None, None))
        near, far = sorted(feet, key=lambda x: x.range_m)
        if far.range_m - near.range_m > self.params.foot_agree * far.range_m:
            return replace(near, range_sigma_m=max(near.range_sigma_m, far.range_m - near.range_m)), False
        return near, True

    def _outline_foot(self, a: float, b: float, left_clipped: bool, right_clipped: bool, kind: ObstacleKind | None,
                      rel: float | None, eta_o: np.ndarray, tan_o: np.ndarray, height_m: float,
                      floor: _ViewFloor | None = None, target_rad: float | None = None) -> Foot | None:
        """The foot from the obstacle's outline (docstring, 7); with ``target_rad``, the
        outline nearest that elevation at the reference bearing rather than the lowest."""
        p = self.params
        f = self._f
        margin = p.end_margin_px / f
        sel = (eta_o > a + margin) & (eta_o < b - margin) & (tan_o < 0.0)
        if np.count_nonzero(sel) < p.min_outline_px:
            return None
        eta, t = eta_o[sel], tan_o[sel]
        wall = kind is ObstacleKind.WALL or (left_clipped and right_clipped)
        if wall:
            if rel is not None:
                a_dir = -rel
            else:
                line = line_coefficients(eta, t)
                if line is None:
                    return None
                a_dir = math.atan2(line[0], -line[1])
            shape = np.sin(a_dir - eta)
            steady = np.abs(shape) > 0.05  # far from the vanishing point, where the scale is defined
            eta, t, shape = eta[steady], t[steady], shape[steady]
            if len(eta) < p.min_outline_px:
                return None
            ref = float(np.sin(a_dir - float(np.mean(eta))))
            t_ref = t / shape * ref

            def curve_t(el: float, e: np.ndarray) -> np.ndarray:
                return math.tan(el) / ref * np.sin(a_dir - e)
        elif left_clipped or right_clipped:
            return None  # a cylinder's half-width is unknown with one edge: no foot model
        else:
            beta, centre = 0.5 * (b - a), 0.5 * (a + b)
            shape = _cylinder_shape(eta - centre, math.sin(beta))
            t_ref = t * shape / (1.0 - math.sin(beta))  # tan elevation at the centre bearing

            def curve_t(el: float, e: np.ndarray) -> np.ndarray:
                return math.tan(el) * (1.0 - math.sin(beta)) / _cylinder_shape(e - centre, math.sin(beta))
        el_ref = np.arctan(t_ref)
        peak = self._lowest_line(eta, el_ref, a + margin, b - margin, curve_t, floor, target_rad)
        if peak is None:
            return None
        eta, t, shape = eta[peak], t[peak], shape[peak]
        tol = p.horizon_fit_tol_px / f
        fit = _foot_fit(eta, t, shape, wall, f)
        for _ in range(2):  # refit on the pixels within tolerance of the fit
            if fit is None:
                return None
            close = np.abs(fit[1]) <= tol * f
            if np.count_nonzero(close) < p.min_outline_px or close.all():
                break
            eta, t, shape = eta[close], t[close], shape[close]
            fit = _foot_fit(eta, t, shape, wall, f)
        if fit is None:
            return None
        coef, residual_px = fit
        rms_px = float(np.sqrt(np.mean(residual_px ** 2)))
        sigma_px = math.sqrt(rms_px * rms_px / len(t) + p.foot_floor_px ** 2)
        if wall:
            c = math.hypot(coef[0], coef[1])
            if c <= 1e-9:
                return None
            eta_n = math.atan2(coef[1], coef[0]) + math.pi  # A cos + B sin = -C cos(eta - eta_n)
            eta_n = math.atan2(math.sin(eta_n), math.cos(eta_n))
            distance = height_m / c
            nearest = distance if a <= eta_n <= b else min(
                (distance / math.cos(e - eta_n) for e in (a, b) if math.cos(e - eta_n) > 1e-6), default=math.inf)
            foot_kind: tuple[float | None, float | None] = (eta_n, distance)
        else:
            k = coef[0]
            if k >= 0.0:
                return None  # not below the horizon: no foot
            nearest = -height_m / k * (1.0 - math.sin(beta))
            foot_kind = (None, None)
        if not (math.isfinite(nearest) and nearest > 0.0):
            return None
        t_near = height_m / nearest
        sigma = nearest * nearest / height_m * (1.0 + t_near * t_near) * sigma_px / f
        return Foot(nearest, sigma, *foot_kind)

    def _lowest_line(self, eta: np.ndarray, el_ref: np.ndarray, lo: float, hi: float,
                     curve_t: Callable[[float, np.ndarray], np.ndarray], floor: _ViewFloor | None,
                     target_rad: float | None = None) -> np.ndarray | None:
        """Mask of the pixels of the lowest outline of the obstacle's model that covers
        ``foot_min_cover`` of the bearings lo..hi where it is in view (companion.vision.
        outline): the pixels binned by the elevation they give at the reference bearing (a
        curve of the model is one bin, ``curve_t(el_ref, eta)`` its tan elevation at the
        bearings eta); with ``target_rad``, the such curve nearest that elevation instead."""
        p = self.params
        f = self._f
        bin_rad = p.outline_cover_bin_px / f
        centres = lo + (np.arange(max(1, int(math.ceil((hi - lo) / bin_rad)))) + 0.5) * bin_rad
        cands = []
        for c, o in family_candidates(eta, el_ref * f, f, lo, hi, p.foot_bin_px, p.outline_cover_bin_px,
                                      p.min_outline_px):
            cover = o.coverage
            if floor is not None:  # of the bearings where the curve is in view
                visible = floor.visible(centres, curve_t(c / f, centres))
                n_visible = int(np.count_nonzero(visible))
                if n_visible < _MIN_VISIBLE * len(centres):
                    continue  # mostly below the view: too little of it to judge
                cover = cover * len(centres) / n_visible
            if cover >= p.foot_min_cover:
                cands.append((c, o))
        if not cands:
            return None
        if target_rad is not None:
            return min(cands, key=lambda co: abs(co[0] - target_rad * f))[1].inliers
        return cands[0][1].inliers

    def _outline_fits(self, eta_o, tan_o, lo, hi) -> list[tuple]:
        """Wall-line fits of the top (tan_el > 0) and foot outlines between bearings lo
        and hi: (RMS px, vanishing-point bearing, its information, eta, tan_el) each."""
        p = self.params
        inside = (eta_o > lo) & (eta_o < hi)
        if not inside.any():
            return []
        e_in, t_in = eta_o[inside], tan_o[inside]
        fits = []
        for part in (t_in > 0.0, t_in < 0.0):
            if np.count_nonzero(part) < p.min_outline_px:
                continue
            e, t = e_in[part], t_in[part]
            if (e.max() - e.min()) * self._f < p.min_outline_span_px:
                continue
            fits.append(_fit_wall(e, t, self._f) + (e, t))
        return fits

    def _decide(self, e, t, a, b, left_clipped, right_clipped, r_wall):
        """(kind, evidence px, winner's RMS px) of one outline by the two models' residuals
        (docstring, 5); kind None when neither wins by ``min_model_gap_px``."""
        p = self.params
        gap = p.min_model_gap_px
        if left_clipped and right_clipped:
            r_cyl = None  # spans the image: no cylinder edge to fit
        else:
            r_cyl = _fit_cylinder(e, t, self._f, a, b, left_clipped, right_clipped)
        if r_cyl is None:
            if r_wall <= p.max_wall_residual_px:
                return ObstacleKind.WALL, p.max_wall_residual_px - r_wall, r_wall
            return ObstacleKind.CYLINDER, r_wall - p.max_wall_residual_px, r_wall
        if r_wall + gap < r_cyl and r_wall <= p.max_wall_residual_px:
            return ObstacleKind.WALL, r_cyl - r_wall, r_wall
        if r_cyl + gap < r_wall:
            return ObstacleKind.CYLINDER, r_wall - r_cyl, r_cyl
        return None, 0.0, math.inf

    def _wall_direction(self, fits, a_dir: float) -> float | None:
        """psi - psi_w from the vanishing points of the fitted lines (RMS, a, information,
        ...) that fit a wall and agree with ``a_dir``, combined on 2a by information."""
        s2 = c2 = 0.0
        for r_w, a_w, info, *_ in fits:
            if r_w <= self.params.max_wall_residual_px and abs(wrap_half_pi(a_w - a_dir)) < _SAME_VANISHING_RAD:
                s2 += info * math.sin(2.0 * a_w)
                c2 += info * math.cos(2.0 * a_w)
        return wrap_half_pi(-0.5 * math.atan2(s2, c2)) if s2 or c2 else None

    def _part_outline(self, e: np.ndarray, t: np.ndarray, lo: float, hi: float, a: float, b: float,
                      left_clipped: bool, right_clipped: bool, top: bool):
        """The outline of one part (top: above the horizon; else the foot) between bearings lo
        and hi: the wall line or the cylinder arc that covers most of it (companion.vision.
        outline), as (the pixels of either that covers enough: eta, t; the line's (A, B) or
        None; its coverage); None when
        neither covers ``outline_min_cover``, or, below the horizon, when both do with
        different pixels (a straight ground line in front of a cylinder's base)."""
        p = self.params
        f = self._f
        tol, cover_px = p.horizon_fit_tol_px, p.outline_cover_bin_px
        found = ransac_line(e, t, f, lo, hi, tol, cover_px)
        line, coef = (found[0], found[1]) if found is not None else (None, None)
        arc = None
        if not (left_clipped and right_clipped):
            if left_clipped or right_clipped:
                beta = np.geomspace(0.5 * (b - a) + 1e-6, max(0.5 * (b - a), _MAX_HALF_WIDTH_RAD) + 2e-6, _N_BETA)
                centre = a + beta if right_clipped else b - beta
            else:
                beta, centre = np.array([0.5 * (b - a)]), np.array([0.5 * (a + b)])
            for be, ce in zip(beta.tolist(), centre.tolist(), strict=True):
                shape = _cylinder_shape(e - ce, math.sin(be))
                param_px = np.arctan(t * shape / (1.0 - math.sin(be))) * f
                for _, cand in family_candidates(e, param_px, f, lo, hi, tol, cover_px, p.min_outline_px):
                    if arc is None or cand.coverage > arc.coverage:
                        arc = cand
        cover = p.outline_min_cover
        line_ok = line is not None and line.coverage >= cover
        arc_ok = arc is not None and arc.coverage >= cover
        if not top and line_ok and arc_ok and line is not None and arc is not None:
            shared = np.count_nonzero(line.inliers & arc.inliers)
            if shared < 0.5 * min(np.count_nonzero(line.inliers), np.count_nonzero(arc.inliers)):
                return None
        if not (line_ok or arc_ok):
            return None
        # The outline: the curve that covers more (nearly equal covers: the one with more
        # pixels), on whose pixels the two models are then compared.
        ok = [m for m, good in ((line, line_ok), (arc, arc_ok)) if good and m is not None]
        best = max(ok, key=lambda m: (round(m.coverage / _COVER_TIE), int(np.count_nonzero(m.inliers))))
        if np.count_nonzero(best.inliers) < p.min_outline_px:
            return None
        return e[best.inliers], t[best.inliers], coef if best is line else None, best.coverage

    def _classify(self, a, b, left_clipped, right_clipped, eta_o, tan_o):
        """Cylinder or wall from the outline near the guidance end (docstring, 5 and 6): all
        the edge pixels of a part when they fit a model, else the robust outline (top or
        foot) that covers most of the obstacle's bearings."""
        p = self.params
        f = self._f
        margin = p.end_margin_px / f
        window = math.radians(p.fit_window_deg)
        # Guidance end: the unclipped end nearer the nose.
        if left_clipped and right_clipped:
            lo, hi = a, b
        elif right_clipped or (not left_clipped and abs(a) <= abs(b)):
            lo, hi = a, min(b, a + window)
        else:
            lo, hi = max(a, b - window), b
        # Clean outlines (the flat scene): all the edge pixels of a part fit one model.
        for lo_, hi_ in ((max(lo, a + margin), min(hi, b - margin)), (a + margin, b - margin)):
            fits = self._outline_fits(eta_o, tan_o, lo_, hi_)
            if fits or (lo, hi) == (a, b):
                break  # nothing near the guidance end (out of the image height): use all of it
        if fits:
            r_wall, a_dir, _, e, t = min(fits, key=lambda fit: fit[0])
            kind, evidence, r_win = self._decide(e, t, a, b, left_clipped, right_clipped, r_wall)
            # A cylinder's arc with an edge clipped has its half-width free as well: it can
            # follow a mixture of lines (a wall's top and a texture's boundary) better than
            # one line does, so only a cylinder with both edges in view is decided here.
            clean_cylinder = kind is ObstacleKind.CYLINDER and not (left_clipped or right_clipped)
            if (kind is ObstacleKind.WALL or clean_cylinder) and r_win <= p.max_wall_residual_px:
                return kind, evidence, self._wall_direction(fits, a_dir) if kind is ObstacleKind.WALL else None
        # Else (textured: clouds above a top, windows and ground lines about a foot) the
        # robust outline of each part (companion.vision.outline); the top's decides.
        parts = []
        for lo_, hi_ in ((max(lo, a + margin), min(hi, b - margin)), (a + margin, b - margin)):
            if hi_ <= lo_:
                continue
            inside = (eta_o > lo_) & (eta_o < hi_)
            e_in, t_in = eta_o[inside], tan_o[inside]
            for top in (True, False):
                sel = t_in > 0.0 if top else t_in < 0.0
                if np.count_nonzero(sel) < p.min_outline_px:
                    continue
                e, t = e_in[sel], t_in[sel]
                if (e.max() - e.min()) * f < p.min_outline_span_px:
                    continue
                found = self._part_outline(e, t, lo_, hi_, a, b, left_clipped, right_clipped, top)
                if found is not None:
                    parts.append(found)
            if parts or (lo, hi) == (a, b):
                break
        if not parts:
            return None, 0.0, None
        parts.sort(key=lambda part: -part[3])  # the outline covering most decides
        e, t, _, _ = parts[0]
        r_wall, a_dir, _ = _fit_wall(e, t, f)
        kind, evidence, _ = self._decide(e, t, a, b, left_clipped, right_clipped, r_wall)
        if kind is not ObstacleKind.WALL:
            return kind, evidence, None
        lines = [_fit_wall(e_, t_, f) for i, (e_, t_, coef_, _) in enumerate(parts) if i == 0 or coef_ is not None]
        return kind, evidence, self._wall_direction(lines, a_dir)


def _split_runs(counts: np.ndarray, starts: np.ndarray, ends: np.ndarray, min_px: int):
    """Split runs of occupied bearing bins that hold several peaks.

    A slanting outline (a wall seen nearly end-on) fills the bins between two vertical
    edges sparsely; the edges are the peaks. Peaks are local maxima of the 3-bin sum
    holding at least ``min_px``; two neighbours are split at the valley between them
    when it falls below ``VALLEY_RATIO`` of the lower peak.
    """
    out_s, out_e = [], []
    for s0, s1 in zip(starts.tolist(), ends.tolist(), strict=True):
        if s1 - s0 <= 4:
            out_s.append(s0)
            out_e.append(s1)
            continue
        c = counts[s0 - 1: s1 + 1]
        c3 = c[:-2] + c[1:-1] + c[2:]  # c3[i]: bins s0+i-1 .. s0+i+1, centred on bin s0+i
        inner = c3[1:-1]
        candidates = np.flatnonzero((inner >= c3[:-2]) & (inner > c3[2:]) & (inner >= min_px)) + 1
        # Keep peaks from the highest down; a lower one only if a deep enough valley
        # separates it from every peak kept (its prominence).
        kept: list[int] = []
        for i in sorted(candidates.tolist(), key=lambda i: -c3[i]):
            if all(c3[min(i, j): max(i, j) + 1].min() < VALLEY_RATIO * c3[i] for j in kept):
                kept.append(i)
        kept.sort()
        cut = s0
        for p0, p1 in pairwise(kept):
            valley = p0 + int(np.argmin(c3[p0:p1 + 1]))
            out_s.append(cut)
            out_e.append(s0 + valley)
            cut = s0 + valley
        out_s.append(cut)
        out_e.append(s1)
    return np.array(out_s, dtype=np.int64), np.array(out_e, dtype=np.int64)


def _total_least_squares_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """The line a x + b y + c = 0 (a^2 + b^2 = 1) nearest the points (orthogonal distances)."""
    mx, my = float(x.mean()), float(y.mean())
    dx, dy = x - mx, y - my
    sxx, sxy, syy = float(dx @ dx), float(dx @ dy), float(dy @ dy)
    # The normal is the direction of least spread: the minor axis of the scatter.
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy) + 0.5 * math.pi
    a, b = math.cos(angle), math.sin(angle)
    return a, b, -(a * mx + b * my)


def _fit_wall(eta: np.ndarray, t: np.ndarray, f: float) -> tuple[float, float, float]:
    """Fit an outline (tan elevation t vs bearing eta) as a wall's top or foot line,
    t = A cos(eta) + B sin(eta) (module docstring, 5).

    Returns (RMS residual px, vanishing-point bearing a = psi_w - psi, Fisher
    information of a up to the noise variance).
    """
    coef = line_coefficients(eta, t)
    if coef is None:
        return math.inf, 0.0, 0.0
    coef_a, coef_b = coef
    c, s = np.cos(eta), np.sin(eta)
    to_px = f / (1.0 + t * t)  # d(elevation) = d(tan) / (1 + tan^2)
    r_wall = float(np.sqrt(np.mean(((t - coef_a * c - coef_b * s) * to_px) ** 2)))
    # t = scale * sin(a - eta): coef_a = scale sin(a), coef_b = -scale cos(a).
    a_dir = math.atan2(coef_a, -coef_b)
    scale2 = coef_a * coef_a + coef_b * coef_b
    info = scale2 * float(np.sum((np.cos(a_dir - eta) * to_px) ** 2))
    return r_wall, a_dir, info


def _cylinder_shape(delta: np.ndarray, sin_beta) -> np.ndarray:
    """cos(delta) - sqrt(sin^2 beta - sin^2 delta): a cylinder's near outline, as the
    distance to it over the centre's range (module docstring, 5); ``sin_beta`` a number
    or an array broadcasting against ``delta``."""
    return np.cos(delta) - np.sqrt(np.maximum(sin_beta * sin_beta - np.sin(delta) ** 2, 0.0))


def _foot_fit(eta: np.ndarray, t: np.ndarray, shape: np.ndarray, wall: bool,
              f: float) -> tuple[tuple[float, ...], np.ndarray] | None:
    """Least-squares foot through outline pixels: a wall's line (A, B) or a cylinder's
    base arc (k,), t = k / shape; with each pixel's residual in px."""
    coef: tuple[float, ...]
    if wall:
        line = line_coefficients(eta, t)
        if line is None:
            return None
        coef = line
        model = coef[0] * np.cos(eta) + coef[1] * np.sin(eta)
    else:
        inv = 1.0 / shape
        coef = (float(inv @ t) / float(inv @ inv),)
        model = coef[0] * inv
    return coef, (t - model) * f / (1.0 + t * t)


def _fit_cylinder(eta: np.ndarray, t: np.ndarray, f: float, a: float, b: float, left_clipped: bool,
                  right_clipped: bool) -> float:
    """RMS residual (px) of an outline fitted as a cylinder's near top or base arc,
    t = k / [cos(delta) - sqrt(sin^2 beta - sin^2 delta)] (module docstring, 5).

    Both edges seen: beta and the centre are known, k is fitted. One edge seen: the
    half-width is searched too (the silhouette must contain what is visible).
    """
    if left_clipped or right_clipped:
        beta = np.geomspace(0.5 * (b - a) + 1e-6, max(0.5 * (b - a), _MAX_HALF_WIDTH_RAD) + 2e-6, _N_BETA)
        centre = a + beta if right_clipped else b - beta
    else:
        beta = np.array([0.5 * (b - a)])
        centre = np.array([0.5 * (a + b)])
    inv = 1.0 / _cylinder_shape(eta[None, :] - centre[:, None], np.sin(beta)[:, None])
    k = (inv @ t) / np.einsum("ij,ij->i", inv, inv)
    to_px = f / (1.0 + t * t)
    return float(np.sqrt(np.min(np.mean(((t[None, :] - k[:, None] * inv) * to_px[None, :]) ** 2, axis=1))))
