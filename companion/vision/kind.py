"""Cylinder or wall, from an obstacle's top and foot outlines, and a wall's orientation
from their vanishing point (companion.vision.detector, 5 and 6); and, over frames, from
its ranges (:func:`ranged_kind`).

**Kind from ranges.** An obstacle with both silhouette edges in view, its nearest point
ranged (the foot) and each edge ranged as a static point by motion parallax
(companion.vision.tracker) is measured three times, and the two models say different
things of the three. A cylinder's edges are its tangent points: a tangent point at
bearing eta_c +- beta (beta = asin(R / rho), the half-width) has lambda_dot = V sin(eta_c
+- beta) / (rho cos(beta)) (eq (3) for the centre plus the half-width's growth), so its
parallax range, V sin(eta) / lambda_dot, is the tangent length T = rho cos(beta),
the same for both edges, and the nearest point is at rho - R = T (1 - sin(beta)) /
cos(beta). A wall's edges are its ends, static points at ranges of their own, and its
nearest point is the nearest point of the segment between them
(:func:`companion.vision.ranging.segment_range`; seen broadside at T cos(beta)). The two
differ by T sin(beta) (1 - sin(beta)) / cos(beta) (11 % of T at beta = 7 deg), many
times a foot's 1-sigma (0.5 %) and a parallax range's (5 %) once the obstacle is a few
degrees wide; a thin far obstacle fits both and is left to its outline. A model is
taken only where it fits and the other fits worse by a chi-square of ``agree_sigma``
squared: a foot misread by a few sigmas fits neither (fig 5's cylinder 660 m away, its
foot read 30 % far: the wall's nearest point 2.9 sigma off, the cylinder's 3.4, and the
track turned wall), nor does a cylinder with an edge ranged on another obstacle behind
it, merged in its extent, whose foot still fits the cylinder.
"""

from __future__ import annotations

import math

import numpy as np

from companion.guidance import wrap_half_pi
from companion.messages import ObstacleKind
from companion.vision import ranging
from companion.vision.foot import ViewFloor
from companion.vision.outline import Outline, best_family_candidate, cylinder_shape, line_coefficients, ransac_line
from companion.vision.params import COVER_TIE, MAX_HALF_WIDTH_RAD, N_BETA, ImagePart

_MIN_IN_VIEW = 0.2
"""A line in view over less of an obstacle's bearings keeps its coverage of all of them."""
_SAME_VANISHING_RAD = math.radians(5.0)
"""A wall's top and foot lines whose vanishing points are this close are the same wall's."""


class KindJudge(ImagePart):
    """The kind evidence of one obstacle from its outline pixels.

    Its size (about 170 lines): one decision, whose steps (the model fit of a part, the
    robust top and foot outlines, their cover in view, the wall's direction) are its
    methods; the families themselves are companion.vision.outline."""

    def classify(self, a, b, left_clipped, right_clipped, eta_o, tan_o, view: ViewFloor | None = None,
                 tops: tuple[float | None, float | None] = (None, None),
                 bottoms: tuple[float | None, float | None] = (None, None)):
        """Cylinder or wall from the outline near the guidance end (docstring, 5 and 6): all
        the edge pixels of a part when they fit a model, else the robust outline (top or
        foot) that covers most of the obstacle's bearings (``view``: the image's borders; an
        obstacle filling the view's width is judged where its outline is in view).

        ``tops`` and ``bottoms``: tan(elevation) where the left and right silhouette edges
        end above and below (None: not found, or out of the view). With both edges in view
        and both their ends, the outline is looked for within :func:`outline_bound` of them
        only: above it lie clouds, below it the ground in front."""
        p = self.params
        f = self._f
        if not (left_clipped or right_clipped):
            keep = (eta_o > a) & (eta_o < b)
            tol = p.foot_edge_tol_px / f
            top_l, top_r = tops
            if top_l is not None and top_r is not None and max(top_l, top_r) > 0.0:
                keep &= tan_o <= outline_bound(max(top_l, top_r), 0.5 * (b - a), tol)
            bottom_l, bottom_r = bottoms
            if bottom_l is not None and bottom_r is not None and min(bottom_l, bottom_r) < 0.0:
                keep &= tan_o >= outline_bound(min(bottom_l, bottom_r), 0.5 * (b - a), tol)
            eta_o, tan_o = eta_o[keep], tan_o[keep]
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
        # robust outline of each part (companion.vision.outline); the top's decides (the
        # ground's roads and field edges are straight lines too, clouds seldom are).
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
                found = self._part_outline(e, t, lo_, hi_, a, b, left_clipped, right_clipped, top, view)
                if found is not None:
                    parts.append(found + (top,))
            if parts or (lo, hi) == (a, b):
                break
        if not parts:
            return None, 0.0, None
        parts.sort(key=lambda part: (not part[4], -part[3]))  # the top, else the outline covering most
        e, t, _, _, _ = parts[0]
        r_wall, a_dir, _ = fit_wall(e, t, f)
        kind, evidence, _ = self._decide(e, t, a, b, left_clipped, right_clipped, r_wall)
        if kind is not ObstacleKind.WALL:
            return kind, evidence, None
        lines = [fit_wall(e_, t_, f) for i, (e_, t_, coef_, _, _) in enumerate(parts) if i == 0 or coef_ is not None]
        return kind, evidence, self._wall_direction(lines, a_dir)

    def _decide(self, e, t, a, b, left_clipped, right_clipped, r_wall):
        """(kind, evidence px, winner's RMS px) of one outline by the two models' residuals
        (docstring, 5); kind None when neither wins by ``min_model_gap_px``."""
        p = self.params
        gap = p.min_model_gap_px
        if left_clipped and right_clipped:
            r_cyl = None  # spans the image: no cylinder edge to fit
        else:
            r_cyl = fit_cylinder(e, t, self._f, a, b, left_clipped, right_clipped)
        if r_cyl is None:
            if r_wall <= p.max_wall_residual_px:
                return ObstacleKind.WALL, p.max_wall_residual_px - r_wall, r_wall
            return ObstacleKind.CYLINDER, r_wall - p.max_wall_residual_px, r_wall
        if r_wall + gap < r_cyl and r_wall <= p.max_wall_residual_px:
            return ObstacleKind.WALL, r_cyl - r_wall, r_wall
        if r_cyl + gap < r_wall:
            return ObstacleKind.CYLINDER, r_wall - r_cyl, r_cyl
        return None, 0.0, math.inf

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
            fits.append(fit_wall(e, t, self._f) + (e, t))
        return fits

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
                      left_clipped: bool, right_clipped: bool, top: bool, view: ViewFloor | None = None):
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
        if left_clipped and right_clipped:
            if line is not None and coef is not None and view is not None:
                line = self._cover_in_view(line, coef, lo, hi, top, view)
        else:
            if left_clipped or right_clipped:
                beta = np.geomspace(0.5 * (b - a) + 1e-6, max(0.5 * (b - a), MAX_HALF_WIDTH_RAD) + 2e-6, N_BETA)
                centre = a + beta if right_clipped else b - beta
            else:
                beta, centre = np.array([0.5 * (b - a)]), np.array([0.5 * (a + b)])
            sin_beta = np.sin(beta)[:, None]
            shape = cylinder_shape(e[None, :] - centre[:, None], sin_beta)
            param_px = np.arctan(t * shape / (1.0 - sin_beta)) * f
            arc = best_family_candidate(e, param_px, f, lo, hi, tol, cover_px, p.min_outline_px)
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
        best = max(ok, key=lambda m: (round(m.coverage / COVER_TIE), int(np.count_nonzero(m.inliers))))
        if np.count_nonzero(best.inliers) < p.min_outline_px:
            return None
        return e[best.inliers], t[best.inliers], coef if best is line else None, best.coverage


    def _cover_in_view(self, line: Outline, coef: tuple[float, float], lo: float, hi: float, top: bool,
                       view: ViewFloor) -> Outline:
        """The line's coverage of the bearings where it is in view (a near wall filling the
        view shows its top, or foot, over a part of the image's width only); as it was when
        in view over less than ``_MIN_IN_VIEW`` of them."""
        bin_rad = self.params.outline_cover_bin_px / self._f
        centres = lo + (np.arange(max(1, int(math.ceil((hi - lo) / bin_rad)))) + 0.5) * bin_rad
        curve = coef[0] * np.cos(centres) + coef[1] * np.sin(centres)
        seen = view.below_top(centres, curve) if top else view.visible(centres, curve)
        n_seen = int(np.count_nonzero(seen))
        if n_seen < _MIN_IN_VIEW * len(centres):
            return line
        return Outline(line.inliers, min(1.0, line.coverage * len(centres) / n_seen))


def outline_bound(t_edge: float, half_width_rad: float, tol_rad: float) -> float:
    """How far from the horizon (tan elevation, the sign of ``t_edge``) an obstacle's top
    (or foot) can reach between its two silhouette edges, the farther of whose ends is at
    ``t_edge``, with ``tol_rad`` (the ends' error, rad of elevation) added.

    A cylinder's top (or base) arc, t = k / [cos(delta) - sqrt(sin^2 beta - sin^2 delta)],
    is k / cos(beta) at its edges and farthest from the horizon at its centre, k / (1 -
    sin(beta)): cos(beta) / (1 - sin(beta)) times its edges'. A wall's line between its
    ends, t = (z / D) cos(eta - eta_n), is farthest at its normal, within beta of the
    nearer end: at most 1 / cos(beta) times that end's, which is less (cos^2 beta >= 1 -
    sin beta). So nothing of the obstacle's outline lies beyond the bound: what does is
    sky (a cloud's edge above a top) or ground (a road in front of a foot)."""
    k = math.cos(half_width_rad) / max(1.0 - math.sin(half_width_rad), 1e-9)
    el = min(math.atan(abs(t_edge) * k) + tol_rad, 0.5 * math.pi - 1e-6)
    return math.copysign(math.tan(el), t_edge)


def fit_wall(eta: np.ndarray, t: np.ndarray, f: float) -> tuple[float, float, float]:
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


def fit_cylinder(eta: np.ndarray, t: np.ndarray, f: float, a: float, b: float, left_clipped: bool,
                  right_clipped: bool) -> float:
    """RMS residual (px) of an outline fitted as a cylinder's near top or base arc,
    t = k / [cos(delta) - sqrt(sin^2 beta - sin^2 delta)] (module docstring, 5).

    Both edges seen: beta and the centre are known, k is fitted. One edge seen: the
    half-width is searched too (the silhouette must contain what is visible).
    """
    if left_clipped or right_clipped:
        beta = np.geomspace(0.5 * (b - a) + 1e-6, max(0.5 * (b - a), MAX_HALF_WIDTH_RAD) + 2e-6, N_BETA)
        centre = a + beta if right_clipped else b - beta
    else:
        beta = np.array([0.5 * (b - a)])
        centre = np.array([0.5 * (a + b)])
    inv = 1.0 / cylinder_shape(eta[None, :] - centre[:, None], np.sin(beta)[:, None])
    k = (inv @ t) / np.einsum("ij,ij->i", inv, inv)
    to_px = f / (1.0 + t * t)
    return float(np.sqrt(np.min(np.mean(((t[None, :] - k[:, None] * inv) * to_px[None, :]) ** 2, axis=1))))


def ranged_kind(nearest: ranging.RangeEstimate, left: ranging.RangeEstimate, left_bearing_rad: float,
                right: ranging.RangeEstimate, right_bearing_rad: float, agree_sigma: float) -> ObstacleKind | None:
    """Cylinder or wall from the nearest point's range and the two edges' static-point
    ranges (module docstring): the model that fits them within ``agree_sigma`` of the
    combined 1-sigma, when every other fits them worse by a chi-square of at least
    ``agree_sigma`` squared (a likelihood ratio of exp(-agree_sigma^2 / 2)); else None.

    The cylinder's misfit is its two residuals' (the tangent lengths' difference, the
    nearest point's), the wall's its one (the nearest point of the segment). Where the two
    models' nearest points lie within the errors of each other (a thin or far obstacle), a
    nearest point misread by a few sigmas fits neither, one a little worse than the other:
    no evidence either way. Edges at two ranges are a wall's, or a cylinder's with one edge
    ranged on another obstacle (behind it, merged in the same extent): the cylinder tangent
    to the other edge alone, its nearest point at that edge's T (1 - sin beta) / cos beta,
    must fit worse too (its one residual) for a wall."""
    beta = 0.5 * (right_bearing_rad - left_bearing_rad)
    if not 0.0 < beta < 0.5 * math.pi:
        return None
    # A cylinder: one tangent length T for both edges, the nearest point at T (1 - sin b) / cos b.
    z_apart = (left.range_m - right.range_m) / math.hypot(left.sigma_m, right.sigma_m)
    near = ranging.tangent_nearest(left, right, 2.0 * beta)
    z_near = (nearest.range_m - near.range_m) / math.hypot(nearest.sigma_m, near.sigma_m)
    cylinder = abs(z_apart) <= agree_sigma and abs(z_near) <= agree_sigma
    chi2_cylinder = z_apart * z_apart + z_near * z_near
    # A wall: the nearest point on the segment between its ends.
    segment, _ = ranging.segment_range(left, left_bearing_rad, right, right_bearing_rad)
    z_segment = (nearest.range_m - segment.range_m) / math.hypot(nearest.sigma_m, segment.sigma_m)
    chi2_wall = z_segment * z_segment
    # A cylinder with one edge on another obstacle: tangent to the other edge alone.
    k = (1.0 - math.sin(beta)) / math.cos(beta)
    chi2_one_edge = min(((nearest.range_m - k * e.range_m) / math.hypot(nearest.sigma_m, k * e.sigma_m)) ** 2
                        for e in (left, right))
    least = agree_sigma * agree_sigma
    if cylinder and chi2_wall - chi2_cylinder >= least:
        return ObstacleKind.CYLINDER
    if abs(z_segment) <= agree_sigma and min(chi2_cylinder, chi2_one_edge) - chi2_wall >= least:
        return ObstacleKind.WALL
    return None

