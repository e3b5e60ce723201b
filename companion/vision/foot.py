"""An obstacle's foot over flat ground and its range (companion.vision.detector, 7).

:class:`FootFinder` weighs the cues (the outline, where the silhouette edges end, where
the surface between them ends); :class:`OutlineFoot` finds the foot among the outline's
curves of the obstacle's model; :class:`SurfaceEnd` follows the surface down.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np

from companion.messages import Foot, ObstacleKind
from companion.vision.camera_model import CameraModel
from companion.vision.outline import cylinder_shape, family_candidates, line_coefficients
from companion.vision.params import COVER_TIE, MAX_HALF_WIDTH_RAD, N_BETA, DetectionParams, ImagePart

_VIEW_BINS = 128
"""Bearing bins of :class:`ViewFloor`: wider than the ring's sample spacing
(companion.vision.horizon), so that each holds samples of both the top and the bottom border."""
_MIN_VISIBLE = 0.2
"""A foot candidate in view over less than this fraction of the obstacle's bearings is not judged."""
_SURFACE_COLUMNS = 16
"""At most this many columns of an obstacle's surface are followed down (:class:`SurfaceEnd`)."""
_SURFACE_MIN_COLUMNS = 3
"""An obstacle narrower (between its edges, inset) shows too little surface to follow."""
_SURFACE_REF_PX = 8
"""Rows whose mean is a row's reference shade (and rows above where the edges end needed), px."""
_SURFACE_DEEPEST_RAD = math.radians(80.0)
"""A surface is followed down to this depression at the most."""
_SURFACE_GAP_PX = 4
"""Rows between a row and the rows above it that give its reference shade, px."""
_SURFACE_RUN_PX = 3
"""Rows in a row off the reference that end a column's surface, px."""


@dataclass(frozen=True, eq=False)
class ViewFloor:
    """The lowest elevation the usable image shows at each bearing (level frame): its border
    de-rotated, binned by bearing."""

    tan_eta: np.ndarray
    """Bin edges' tan(bearing), increasing."""
    min_tan_el: np.ndarray
    """Per bin: the lowest tan(elevation) of the border in it (+inf: the border not there)."""
    max_tan_el: np.ndarray
    """Per bin: the highest tan(elevation) of the border in it (-inf: the border not there)."""

    @classmethod
    def of(cls, level: tuple[np.ndarray, np.ndarray]) -> ViewFloor:
        tan_eta, tan_el = level
        edges = np.linspace(float(tan_eta.min()), float(tan_eta.max()), _VIEW_BINS + 1)
        idx = np.clip(np.searchsorted(edges, tan_eta) - 1, 0, _VIEW_BINS - 1)
        low = np.full(_VIEW_BINS, np.inf)
        np.minimum.at(low, idx, tan_el)
        high = np.full(_VIEW_BINS, -np.inf)
        np.maximum.at(high, idx, tan_el)
        # A bin the ring's samples missed takes its neighbours'.
        centre = np.arange(_VIEW_BINS)
        for bound in (low, high):
            seen = np.isfinite(bound)
            if seen.any() and not seen.all():
                bound[~seen] = np.interp(centre[~seen], centre[seen], bound[seen])
        return cls(edges, low, high)

    def below_top(self, eta: np.ndarray, tan_el: np.ndarray) -> np.ndarray:
        """Whether the directions (eta, tan_el) lie below the image's top border."""
        te = np.tan(eta)
        idx = np.searchsorted(self.tan_eta, te) - 1
        inside = (idx >= 0) & (idx < len(self.max_tan_el))
        high = np.where(inside, np.take(self.max_tan_el, idx, mode="clip"), -np.inf)
        return inside & (tan_el < high)

    def visible(self, eta: np.ndarray, tan_el: np.ndarray) -> np.ndarray:
        """Whether the directions (eta, tan_el) lie above the image's bottom border."""
        te = np.tan(eta)
        idx = np.searchsorted(self.tan_eta, te) - 1
        inside = (idx >= 0) & (idx < len(self.min_tan_el))
        low = np.where(inside, np.take(self.min_tan_el, idx, mode="clip"), np.inf)
        return inside & (tan_el > low)


class FootFinder(ImagePart):
    """The foot of one obstacle from all its cues."""

    def __init__(self, camera: CameraModel, params: DetectionParams):
        super().__init__(camera, params)
        self._outline = OutlineFoot(camera, params)

    def foot(self, a: float, b: float, left_clipped: bool, right_clipped: bool, kind: ObstacleKind | None,
              rel: float | None, eta_o: np.ndarray, tan_o: np.ndarray, height_m: float,
              ends: dict[float, float | None] | None = None, floor: ViewFloor | None = None,
              surface_runs_out: Callable[[float, float, float, bool], bool] | None = None) -> Foot | None:
        """The obstacle's foot between bearings a and b, at height ``height_m`` (docstring, 7).
        ``ends``: tan(elevation) where its unclipped edges end below (None: below the view,
        NaN: not followed), from :meth:`companion.vision.edges.VerticalEdges.bottoms`. A cylinder whose base outline is
        too small or hidden (a pole) is ranged from where its edges end: the lower of the
        two is the base's tangent point, the nearest point lower by its base arc.
        ``surface_runs_out`` (a, b, tan(elevation) where the edges end, both edges in view):
        whether the surface between them runs on out of the view (:meth:`SurfaceEnd.
        runs_out_of_view`): then so does the base, and a cylinder has no foot in view."""
        if kind is not ObstacleKind.WALL and any(v is None for v in (ends or {}).values()):
            # An edge runs out of the bottom of the image: so does the base (a cylinder's
            # lowest outline in view is then a panel joint or a ring of bark, a line of the
            # same model higher up, which would put it too far).
            return None
        if kind is ObstacleKind.WALL or (left_clipped and right_clipped):
            # A wall's foot is its line (the edges' ends are its ends, not its nearest point).
            return self._outline.outline_foot(a, b, left_clipped, right_clipped, kind, rel, eta_o, tan_o, height_m,
                                              floor)
        if left_clipped or right_clipped:
            end = (ends or {}).get(b if left_clipped else a)
            if surface_runs_out is not None and end is not None and end < 0.0 and surface_runs_out(a, b, end, False):
                return None  # as below, with the visible edge alone
            return self._clipped_cylinder_foot(a, b, left_clipped, eta_o, tan_o, height_m, ends or {})
        found = self._edge_foot(a, b, left_clipped, right_clipped, height_m, ends or {})
        if found is None:
            # The edges were not followed below the horizon: nothing says an outline is the
            # base and not a line higher up it (which would put it too far).
            return None
        end_tan_el = max(v for v in (ends or {}).values() if v is not None)
        if surface_runs_out is not None and surface_runs_out(a, b, end_tan_el, True):
            # The surface between the edges runs on out of the view: so does the base (the
            # edges faded against the ground behind, and every outline in view is higher up).
            return None
        return self._weighed(found[0], a, b, kind, rel, eta_o, tan_o, height_m, ends or {}, floor)

    def _weighed(self, edge: Foot, a: float, b: float, kind: ObstacleKind | None, rel: float | None,
                 eta_o: np.ndarray, tan_o: np.ndarray, height_m: float, ends: dict[float, float | None],
                 floor: ViewFloor | None) -> Foot | None:
        """A cylinder's foot from its edges' ends (``edge``, :meth:`_edge_foot`) and its outline."""
        agree = self.params.foot_agree
        # The lowest outline is often a ground line in front of the base: the outline nearest
        # where the edges end, if it confirms them, is the base (its fit the more precise).
        near_edges = self._outline.outline_foot(a, b, False, False, kind, rel, eta_o, tan_o, height_m, floor,
                                                -math.atan(height_m / edge.range_m))
        if near_edges is not None and abs(near_edges.range_m - edge.range_m) <= agree * max(near_edges.range_m,
                                                                                           edge.range_m):
            return near_edges
        foot = self._outline.outline_foot(a, b, False, False, kind, rel, eta_o, tan_o, height_m, floor)
        if foot is None:
            if self._background_line(a, b, ends, eta_o, tan_o):
                # Where both edges end, a line on the ground behind runs on past them: they
                # faded where the ground behind turned the obstacle's shade, not at its base.
                return None
            # The edges alone, disagreeing (a pole, too thin for an outline): trusted to
            # foot_unconfirmed_sigma of its range at the least.
            sigma = max(edge.range_sigma_m, self.params.foot_unconfirmed_sigma * edge.range_m)
            return replace(edge, range_sigma_m=sigma)
        if foot.range_m < edge.range_m:
            # The edges end above the outline: they lost contrast against the ground behind
            # (the base is then the outline), or the outline is a ground line in front (too
            # near: the safe side). The outline, trusted to foot_outline_sigma of its range (the
            # disagreement as its 1-sigma kept every far cylinder whose edges fade within
            # r_det + 2 sigma).
            return replace(foot, range_sigma_m=max(foot.range_sigma_m, self.params.foot_outline_sigma * foot.range_m))
        # The edges end below the outline (an edge continued by the ground's, or the outline a
        # line up the obstacle): the edges, with the disagreement as their uncertainty.
        return replace(edge, range_sigma_m=max(edge.range_sigma_m, foot.range_m - edge.range_m))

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
        for beta in np.geomspace(0.5 * (b - a) + 1e-6, max(0.5 * (b - a), MAX_HALF_WIDTH_RAD) + 2e-6,
                                 N_BETA).tolist():
            centre = b - beta if left_clipped else a + beta
            shape = cylinder_shape(eta - centre, math.sin(beta))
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
        spread = max(abs(r[1] - nearest) for r in results if r[0] >= best[0] - COVER_TIE)
        return Foot(nearest, max(sigma, spread), None, None)

    def _background_line(self, a: float, b: float, ends: dict[float, float | None], eta_o: np.ndarray,
                         tan_o: np.ndarray) -> bool:
        """Whether the straight ground line through where the two edges end (t = A cos(eta) +
        B sin(eta), the wall-line family) has outline pixels within ``foot_edge_tol_px`` of it
        over ``foot_min_cover`` of ``foot_background_span_px`` (at least the silhouette's
        width) outside each edge: a boundary of the ground behind the obstacle, where the
        edges fade, rather than the base's tangent points (a base's line runs on to one side
        at most, along its shadow)."""
        p = self.params
        f = self._f
        va, vb = ends.get(a), ends.get(b)
        if va is None or vb is None or not (math.isfinite(va) and math.isfinite(vb)):
            return False
        d = math.sin(b - a)
        if d <= 0.0:
            return False
        coef_a = (va * math.sin(b) - vb * math.sin(a)) / d
        coef_b = (vb * math.cos(a) - va * math.cos(b)) / d
        span = max(p.foot_background_span_px / f, b - a)
        margin = p.end_margin_px / f
        bin_rad = p.outline_cover_bin_px / f
        for lo, hi in ((a - margin - span, a - margin), (b + margin, b + margin + span)):
            sel = (eta_o > lo) & (eta_o < hi)
            eta, t = eta_o[sel], tan_o[sel]
            model = coef_a * np.cos(eta) + coef_b * np.sin(eta)
            close = np.abs((t - model) * f / (1.0 + t * t)) <= p.foot_edge_tol_px
            n_bins = max(1, int(math.ceil((hi - lo) / bin_rad)))
            covered = np.unique(np.minimum(((eta[close] - lo) / bin_rad).astype(np.int64), n_bins - 1))
            if len(covered) < p.foot_min_cover * n_bins:
                return False
        return True

    def edge_feet(self, a: float, b: float, height_m: float,
                  ends: dict[float, float | None]) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
        """The edges' own feet (``Foot.edge_feet_m``, ``Detection.edge_feet_m``): where each
        unclipped edge a, b ends below (``ends``, as for :meth:`foot`), a wall's end standing
        straight above its foot point: (range h / tan(depression), 1-sigma), inf at or above
        the horizon; None where not seen."""
        def own(v: float | None) -> tuple[float, float] | None:
            if v is None or not math.isfinite(v):
                return None  # below the view, or not followed
            if v >= 0.0:
                return math.inf, math.inf
            r = -height_m / v
            return r, self._edge_end_sigma_m(r, height_m)

        return own(ends.get(a)), own(ends.get(b))

    def _edge_end_sigma_m(self, range_m: float, height_m: float) -> float:
        """1-sigma of a ground range from where a silhouette edge ends (half
        ``foot_edge_tol_px``): d(h / t) = h / t^2 dt, dt = (1 + t^2) d(angle)."""
        t = height_m / range_m
        return range_m * range_m / height_m * (1.0 + t * t) * 0.5 * self.params.foot_edge_tol_px / self._f

    def _edge_foot(self, a: float, b: float, left_clipped: bool, right_clipped: bool, height_m: float,
                   ends: dict[float, float | None]) -> tuple[Foot, bool] | None:
        """A cylinder's foot from where its edges end (``VerticalEdges.bottoms``): each end is a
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
        feet = []
        for v in values:
            assert v is not None
            t_near = -v * math.cos(beta) / (1.0 - math.sin(beta))
            nearest = height_m / t_near
            feet.append(Foot(nearest, self._edge_end_sigma_m(nearest, height_m), None, None))
        near, far = sorted(feet, key=lambda x: x.range_m)
        if far.range_m - near.range_m > self.params.foot_agree * far.range_m:
            return replace(near, range_sigma_m=max(near.range_sigma_m, far.range_m - near.range_m)), False
        return near, True


class SurfaceEnd(ImagePart):
    """Whether the surface between a cylinder's two silhouette edges runs on out of the view.

    A silhouette edge ends where the obstacle meets the ground, but also where the ground
    behind it turns the obstacle's shade: the edge fades there while the obstacle goes on,
    often down to the bottom of the image (a near cylinder). The surface between the edges
    tells them apart: down the obstacle its shade changes only slowly (the sun's Lambert
    shading and the haze do not change down a vertical surface; its texture's blotches
    drift), and at its base the ground in front begins, a step along the whole base.

    The image is sampled between the edges (inset by ``end_margin_px``; columns 1 px
    apart, at most ``_SURFACE_COLUMNS``) along the cylinder's base arcs (each row one arc,
    tan_el = k / shape as in :meth:`OutlineFoot.outline_foot`, 1 px of elevation apart at
    the centre bearing; 3-row means), from twice ``horizon_band_px`` above the horizon
    (the obstacle hides it and rises above it) down; with one edge clipped by the image
    border (the base arc unknown), along level rows, which the base's step still crosses
    across most of the columns on a flat arc (a far cylinder's). A row is off the surface where the
    columns' median distance from their mean over the ``_SURFACE_REF_PX`` rows from
    ``_SURFACE_GAP_PX`` above it exceeds ``surface_step_min`` grey levels or three times
    that median over the rows above where the edges end (the surface's texture and the
    noise), whichever is more: the base's step moves every column at once, a texture's a
    few. The surface runs out of the view when no ``_SURFACE_RUN_PX`` rows in a row below
    where the edges end are off it before most columns leave the view.
    """

    def runs_out_of_view(self, image: np.ndarray, m: np.ndarray, a: float, b: float, end_tan_el: float,
                         floor: ViewFloor | None, arc: bool = True) -> bool:
        """Whether the surface between the edges at bearings a < b, which end at ``end_tan_el``
        (the higher of the two), runs on out of the view; False when it cannot tell (too
        narrow, too little of it above where the edges end). Not ``arc``: one of a, b is the
        image border (the half-width unknown), the rows are level."""
        p = self.params
        f = self._f
        margin = p.end_margin_px / f
        lo, hi = a + margin, b - margin
        n_cols = min(_SURFACE_COLUMNS, int((hi - lo) * f) + 1)
        if n_cols < _SURFACE_MIN_COLUMNS:
            return False
        eta = np.linspace(lo, hi, n_cols)
        if arc:
            beta, centre = 0.5 * (b - a), 0.5 * (a + b)
            scale = (1.0 - math.sin(beta)) / cylinder_shape(eta - centre, math.sin(beta))  # tan_el / centre's
            deepest = end_tan_el * math.cos(beta) / (1.0 - math.sin(beta))  # the arc through the tangent points
        else:
            scale, deepest = np.ones(n_cols), end_tan_el
        el_top = 2.0 * p.horizon_band_px / f
        n_ref = int((el_top - math.atan(deepest)) * f) - 1  # rows above where the edges end
        if n_ref < _SURFACE_REF_PX:
            return False
        el_bottom = max(float(np.arctan(np.min(floor.min_tan_el))) if floor is not None else -math.inf,
                        -_SURFACE_DEEPEST_RAD)
        el = el_top - np.arange(max(0, int((el_top - el_bottom) * f)) + 1) / f
        if len(el) <= n_ref:
            return True  # the view ends above where the edges end
        tan_el = np.tan(el)[:, None] * scale[None, :]
        cos_el = 1.0 / np.sqrt(1.0 + tan_el * tan_el)
        rays = np.stack([cos_el * np.cos(eta)[None, :], cos_el * np.sin(eta)[None, :], -tan_el * cos_el],
                        axis=-1) @ m
        u, v = self.camera.project_camera_points(rays)
        bp = p.border_px
        with np.errstate(invalid="ignore"):
            inside = (u >= bp) & (u <= self._w - 1 - bp) & (v >= bp) & (v <= self._h - 1 - bp)
        inside = cv2.erode(inside.astype(np.uint8), np.ones((3, 1), np.uint8),
                           borderType=cv2.BORDER_REPLICATE).astype(bool)  # with the 3-row means
        if not inside[:n_ref].all():
            return False
        in_view = np.count_nonzero(inside, axis=1) >= 0.5 * n_cols
        seen = int(np.argmin(in_view)) if not in_view.all() else len(el)  # most columns in view above this row
        if seen <= n_ref:
            return True
        u = np.where(inside[:seen], u[:seen], -1.0).astype(np.float32)
        v = np.where(inside[:seen], v[:seen], -1.0).astype(np.float32)
        sampled = cv2.remap(image, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT).astype(np.float32)
        strip = cv2.blur(sampled, (1, 3), borderType=cv2.BORDER_REPLICATE).reshape(seen, n_cols, -1)  # 3-row means
        csum = np.concatenate([np.zeros((1,) + strip.shape[1:], np.float32), np.cumsum(strip, axis=0)])
        rows = np.arange(seen)
        top = np.maximum(rows - _SURFACE_GAP_PX - _SURFACE_REF_PX, 0)
        bottom = np.maximum(rows - _SURFACE_GAP_PX, top + 1)
        ref = (csum[bottom] - csum[top]) / (bottom - top).astype(np.float32)[:, None, None]
        dist = np.max(np.abs(strip - ref), axis=2)  # the colour channel that moved most
        # Each row's median over its columns in view (the others sorted last, as inf).
        dist = np.sort(np.where(inside[:seen], dist, np.float32(np.inf)), axis=1)
        n_in = np.count_nonzero(inside[:seen], axis=1)
        row_dist = dist[rows, n_in // 2]
        texture = float(np.median(row_dist[_SURFACE_GAP_PX + 1:n_ref])) if n_ref > _SURFACE_GAP_PX + 1 else 0.0
        off = row_dist[n_ref:] > max(p.surface_step_min, 3.0 * texture)
        runs = np.convolve(off.astype(np.int64), np.ones(_SURFACE_RUN_PX, np.int64), mode="valid")
        return not bool(np.any(runs >= _SURFACE_RUN_PX))


class OutlineFoot(ImagePart):
    """The foot among the outline's curves of the obstacle's model."""

    def outline_foot(self, a: float, b: float, left_clipped: bool, right_clipped: bool, kind: ObstacleKind | None,
                      rel: float | None, eta_o: np.ndarray, tan_o: np.ndarray, height_m: float,
                      floor: ViewFloor | None = None, target_rad: float | None = None) -> Foot | None:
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
            shape = cylinder_shape(eta - centre, math.sin(beta))
            t_ref = t * shape / (1.0 - math.sin(beta))  # tan elevation at the centre bearing

            def curve_t(el: float, e: np.ndarray) -> np.ndarray:
                return math.tan(el) * (1.0 - math.sin(beta)) / cylinder_shape(e - centre, math.sin(beta))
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
            nearest = line_nearest_m(distance, eta_n, a, b)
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
                     curve_t: Callable[[float, np.ndarray], np.ndarray], floor: ViewFloor | None,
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
        min_run = max(1, math.ceil(p.foot_min_run_px / p.outline_cover_bin_px))
        for c, o in family_candidates(eta, el_ref * f, f, lo, hi, p.foot_bin_px, p.outline_cover_bin_px,
                                      p.min_outline_px, min_run):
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
        # Texture below the foot, mostly out of view, can cover enough of its little visible
        # part: a candidate must also cover a good part of what the best covers.
        most = max(o.coverage for _, o in cands)
        cands = [(c, o) for c, o in cands if o.coverage >= p.foot_relative_cover * most]
        if target_rad is not None:
            return min(cands, key=lambda co: abs(co[0] - target_rad * f))[1].inliers
        return cands[0][1].inliers


def line_nearest_m(distance_m: float, normal_bearing_rad: float, a: float, b: float) -> float:
    """Range of the nearest point between bearings a <= b of a wall's foot line at this
    distance, its nearest point at this bearing: the line's own distance when its normal
    lies between them, else the nearer end's D / cos(eta - eta_n) (inf: neither in front)."""
    if a <= normal_bearing_rad <= b:
        return distance_m
    return min((distance_m / math.cos(e - normal_bearing_rad) for e in (a, b)
                if math.cos(e - normal_bearing_rad) > 1e-6), default=math.inf)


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
