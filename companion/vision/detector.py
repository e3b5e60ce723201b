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
   in pixels. With both silhouette edges in view, the outline is looked for only between
   where they end above and below (followed up and down from the horizon,
   :meth:`companion.vision.edges.VerticalEdges.tops` and ``bottoms``), widened by the
   farthest a cylinder's arc or a wall's line between them can reach
   (:func:`companion.vision.kind.outline_bound`): above lie clouds, whose edges a far
   cylinder's narrow interval holds more of than of its top (a straight cloud edge took
   fig 5's cylinders 570-1030 m away for walls), below lie the roads in front.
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
   checked against where its silhouette edges end below (:meth:`companion.vision.foot.FootFinder.foot`),
   and has none when the surface between its edges runs on out of the view, colour and
   shade, below where they end (they faded against the ground behind:
   :class:`companion.vision.foot.SurfaceEnd`).

Parts (each its own class, about 150 lines or less): the horizon
(companion.vision.horizon: sky steps, the horizon line), the vertical edges
(companion.vision.edges: 2, 3 and where they end), the kind (companion.vision.kind: 5,
6), the foot (companion.vision.foot: 7), the robust outline fits both use
(companion.vision.outline) and the tuning (companion.vision.params).

Needs the horizon in view (|pitch| below the vertical half field of view): a frame
without it gives no measurement (None). Occlusion: an obstacle in front of another
cuts it where their shades differ enough for an edge, and each visible part is
reported; of like shade, they merge into one extent bounded by the outer edges.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np

from companion.messages import Foot, ObstacleKind
from companion.vision.camera_model import CameraModel
from companion.vision.edges import VerticalEdges
from companion.vision.foot import FootFinder, SurfaceEnd, ViewFloor
from companion.vision.horizon import SKY_ABOVE_RAD, SKY_COLUMN_PX, HorizonFit, HorizonFitter, SkyStepFinder, SkySteps
from companion.vision.kind import KindJudge
from companion.vision.params import DEFAULT_PARAMS, DetectionParams, ImagePart

__all__ = ["Detection", "DetectionParams", "EdgeDetector", "FrameDetections", "FrameEdges", "HorizonFit", "SkySteps"]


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
    edge_feet_m: tuple[tuple[float, float] | None, tuple[float, float] | None] = (None, None)
    """Its edges' own feet, with or without a foot (``Foot.edge_feet_m``): the tracker reports
    no static-point range of an edge whose own foot is clearly farther (companion.vision.tracker)."""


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
    colour: np.ndarray | None = None
    """The BGR frame the grey one was made from (None: a grey frame), for the surface's
    colour (companion.vision.foot.SurfaceEnd)."""

    @property
    def count(self) -> int:
        return len(self.x)


class EdgeDetector(ImagePart):
    """Canny + vertical-edge histogram + horizon occlusion (module docstring), its parts:
    the horizon (:class:`SkyStepFinder`, :class:`HorizonFitter`), the vertical edges
    (:class:`VerticalEdges`), the kind (:class:`KindJudge`) and the foot (:class:`FootFinder`).

    Its size (about 195 lines): the frame's sequence through those parts and the cut of
    the horizon into obstacles (:meth:`_obstacles`), whose rules (slivers, joins, clipping)
    read best in one loop."""

    def __init__(self, camera: CameraModel, params: DetectionParams = DEFAULT_PARAMS):
        super().__init__(camera, params)
        self._tan_band = math.tan(math.radians(params.edge_band_deg))
        self._sin2_tol = math.sin(math.radians(params.vertical_tolerance_deg)) ** 2
        self._cos2_horizon = math.cos(math.radians(30.0)) ** 2
        self._sky = SkyStepFinder(camera, params)
        self._horizon = HorizonFitter(camera, params)
        self._edges = VerticalEdges(camera, params)
        self._kind = KindJudge(camera, params)
        self._feet = FootFinder(camera, params)
        self._surface = SurfaceEnd(camera, params)

    def edge_pixels(self, gray: np.ndarray, colour: np.ndarray | None = None) -> FrameEdges:
        """Canny edges of a grey frame, their gradients and their rays (camera frame);
        ``colour``: the BGR frame it was made from, if any."""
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
        return FrameEdges(gray, edges, x, y, gx, gy, xn, yn, colour)

    def horizon_in_view(self, roll_rad: float, pitch_rad: float) -> bool:
        """Whether this roll and pitch put the horizon across the usable image."""
        return self._sky.horizon_span(self.camera.level_from_camera(roll_rad, pitch_rad)) is not None

    def sky_steps(self, gray: np.ndarray, roll_rad: float, pitch_rad: float, search_rad: float) -> SkySteps | None:
        """The sky boundaries near the predicted horizon (:meth:`SkyStepFinder.sky_steps`)."""
        return self._sky.sky_steps(gray, roll_rad, pitch_rad, search_rad)

    def fit_horizon(self, steps: SkySteps, roll_rad: float, pitch_rad: float,
                    search_rad: float) -> HorizonFit | None:
        """The horizon line through the sky steps (:meth:`HorizonFitter.fit_horizon`)."""
        return self._horizon.fit_horizon(steps, roll_rad, pitch_rad, search_rad)

    def detect(self, frame: FrameEdges, roll_rad: float, pitch_rad: float,
               height_m: float | None = None, steps: SkySteps | None = None) -> FrameDetections | None:
        """Obstacles in a frame's edges, de-rotated with this roll and pitch; None without a
        horizon in view. ``height_m``: the camera's height above flat ground, for ranging
        the obstacles' feet (docstring, 7); None: no ranges. ``steps``: the frame's sky
        steps (:meth:`sky_steps`, at any attitude near this one); None: found here."""
        p = self.params
        m = self.camera.level_from_camera(roll_rad, pitch_rad)
        horizon = self._sky.horizon_span(m)
        if horizon is None:
            return None
        if steps is None:
            steps = self.sky_steps(frame.gray, roll_rad, pitch_rad, math.radians(p.terrain_max_deg) + SKY_ABOVE_RAD)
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
        edge_list = self._edges.find(gray, x[v], y[v], gx[v], gy[v], bins[v], n_bins, tan_el[v], m, band)
        outline = ahead & ~vertical & ~on_horizon
        eta_o = np.arctan(tan_eta[outline])

        def ends(bearings: list[float], up: bool) -> dict[float, float | None]:
            find = self._edges.tops if up else self._edges.bottoms
            return find(bearings, tan_eta, tan_el, ahead & vertical, m, bins, offset, n_bins)

        floor = ViewFloor.of(self._sky.ring_level(m))

        image = frame.colour if frame.colour is not None else gray

        def surface_runs_out(a: float, b: float, end_tan_el: float, both_edges: bool) -> bool:
            return self._surface.runs_out_of_view(image, m, a, b, end_tan_el, floor, both_edges)

        detections = self._obstacles(edge_list, horizon, cover, offset, eta_o, tan_el[outline], height_m, ends,
                                     floor, surface_runs_out)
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
        # Steps are SKY_COLUMN_PX apart: dilate over the bins between them.
        for _ in range(int(math.ceil(SKY_COLUMN_PX / self.params.bin_px / 2.0))):
            cover[1:-1] |= cover[:-2] | cover[2:]
        return cover

    def _obstacles(self, edges, horizon, cover, offset, eta_o, tan_o, height_m: float | None,
                   ends_of: Callable[[list[float], bool], dict[float, float | None]] | None = None,
                   floor: ViewFloor | None = None,
                   surface_runs_out: Callable[[float, float, float, bool], bool] | None = None
                   ) -> list[Detection]:
        """Cut the horizon at the edges; intervals without horizon are obstacles. ``ends_of``
        (bearings, up): where the vertical edges at those bearings end below (up: above);
        ``surface_runs_out`` (a, b, where the edges end, both in view): whether the surface
        between them runs on out of the view (:class:`SurfaceEnd`)."""
        lo, hi = horizon
        bearings = [lo] + [e for e, _ in edges if lo < e < hi] + [hi]
        margin = self.params.end_margin_px / self._f
        found: list[tuple[float, float, bool, bool]] = []
        border_sliver = False
        for i in range(len(bearings) - 1):
            a, b = bearings[i], bearings[i + 1]
            if (i == 0 or i == len(bearings) - 2) and len(bearings) > 2 and math.tan(b) - math.tan(a) < margin:
                # A sliver (px ~ f tan) between an edge and the image border, too narrow to show
                # its horizon: it belongs to the obstacle it touches, clipped there (the edge
                # may be its surface's texture; its silhouette edge, if it is one, within a
                # few pixels of the border).
                if i == 0:
                    border_sliver = True
                elif found and found[-1][1] == a:
                    found[-1] = (found[-1][0], b, found[-1][2], True)
                continue
            n = len(cover)
            ia, ib = self._bin_of(a + margin, offset, n), self._bin_of(b - margin, offset, n)
            if ib <= ia:
                ia, ib = self._bin_of(a, offset, n) + 1, self._bin_of(b, offset, n)
                if ib <= ia:
                    # Two edges a pixel or so apart (a texture boundary beside a silhouette
                    # edge, or one edge found twice): no horizon between them to judge; the
                    # sliver belongs to the obstacle it touches, which may go on beyond it.
                    if found and found[-1][1] == a:
                        found[-1] = (found[-1][0], b, found[-1][2], i == len(bearings) - 2)
                    continue
            if cover[ia:ib].mean() >= self.params.horizon_cover:
                continue
            if found and found[-1][1] == a:
                # Two obstacle intervals meeting at an edge are one obstacle: the edge is its
                # surface's texture (bark, panel joints, windows), or two obstacles overlapping
                # in view, reported as one extent.
                found[-1] = (found[-1][0], b, found[-1][2], i == len(bearings) - 2)
            elif border_sliver and i == 1:
                found.append((bearings[0], b, True, i == len(bearings) - 2))
            else:
                found.append((a, b, i == 0, i == len(bearings) - 2))
        out = []
        bottoms: dict[float, float | None] = {}
        tops: dict[float, float | None] = {}
        if ends_of is not None:  # the obstacles' unclipped edges only (tops: both edges in view)
            bottoms = ends_of([e for a, b, lc, rc in found for e, c in ((a, lc), (b, rc)) if not c], False)
            tops = ends_of([e for a, b, lc, rc in found if not (lc or rc) for e in (a, b)], True)
        for a, b, left_clipped, right_clipped in found:
            kind, evidence, rel = self._kind.classify(a, b, left_clipped, right_clipped, eta_o, tan_o, floor,
                                                      (tops.get(a), tops.get(b)), (bottoms.get(a), bottoms.get(b)))
            foot = None
            edge_feet: tuple[tuple[float, float] | None, tuple[float, float] | None] = (None, None)
            if height_m is not None:
                ends = {e: bottoms.get(e, math.nan) for e, clipped in ((a, left_clipped), (b, right_clipped))
                        if not clipped}
                foot = self._feet.foot(a, b, left_clipped, right_clipped, kind, rel, eta_o, tan_o, height_m, ends,
                                       floor, surface_runs_out)
                edge_feet = self._feet.edge_feet(a, b, height_m, ends)
                if foot is not None and foot.line_distance_m is not None and edge_feet != (None, None):
                    foot = replace(foot, edge_feet_m=edge_feet)
            out.append(Detection(a, b, left_clipped, right_clipped, kind, evidence, rel, foot, edge_feet))
        return out
