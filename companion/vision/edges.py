"""The vertical edges of one frame: silhouette edges crossing the horizon, their
sub-pixel bearings, and where each ends below (companion.vision.detector, 2, 3 and 7).
"""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np

from companion.vision.params import ImagePart

_WINDOW = np.arange(-3, 4)
VALLEY_RATIO = 0.3
"""A histogram valley below this fraction of the lower neighbouring peak splits two edges."""
_DIFF_POS = np.arange(-2.5, 3.0, 1.0)
_ONES = np.ones(6)


class VerticalEdges(ImagePart):
    """Vertical world edges from the bearing histogram of their pixels."""

    def find(self, gray, x, y, gx, gy, bins, n_bins, tan_el, m, band) -> list[tuple[float, int]]:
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

    def bottoms(self, bearings: list[float], tan_eta: np.ndarray, tan_el: np.ndarray, cand: np.ndarray,
                      m: np.ndarray, bins: np.ndarray, offset: int, n_bins: int) -> dict[float, float | None]:
        """Where each vertical edge, followed down from the horizon, ends: tan(elevation) of
        its lowest pixel before a gap of ``foot_edge_gap_px``, or None when it runs out of
        the image (the foot below the view). A silhouette edge ends at the obstacle's foot
        (against the ground it keeps an edge while the shades differ)."""
        return self._ends(bearings, tan_eta, tan_el, cand, m, bins, offset, n_bins, False)

    def tops(self, bearings: list[float], tan_eta: np.ndarray, tan_el: np.ndarray, cand: np.ndarray,
             m: np.ndarray, bins: np.ndarray, offset: int, n_bins: int) -> dict[float, float | None]:
        """Where each vertical edge, followed up from the horizon, ends (as :meth:`bottoms`):
        a silhouette edge ends at the obstacle's top, against the sky (None: the top above
        the view). Bounds the top outline (companion.vision.kind: clouds lie above it)."""
        return self._ends(bearings, tan_eta, tan_el, cand, m, bins, offset, n_bins, True)

    def _ends(self, bearings: list[float], tan_eta: np.ndarray, tan_el: np.ndarray, cand: np.ndarray,
              m: np.ndarray, bins: np.ndarray, offset: int, n_bins: int, up: bool) -> dict[float, float | None]:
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
        sign = -1.0 if up else 1.0  # followed down: tan_el falling; up: -tan_el falling
        keep &= sign * tan_el < p.horizon_band_px / f
        te, tl = tan_eta[keep], sign * tan_el[keep]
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
            found_b.append(sign * float(z[gaps[0]] if len(gaps) else z[-1]))
        if not found_e:
            return out
        # Out of the view? The point a gap beyond each end, inside the usable image or not.
        eta = np.array(found_e)
        el = np.arctan(np.array(found_b)) - sign * (p.foot_edge_gap_px + 1.0) / f
        ce = np.cos(el)
        rays = np.stack([ce * np.cos(eta), ce * np.sin(eta), -np.sin(el)], axis=1) @ m
        u, v = self.camera.project_camera_points(rays)
        b = p.border_px
        with np.errstate(invalid="ignore"):
            inside = (u >= b) & (u <= self._w - 1 - b) & (v >= b) & (v <= self._h - 1 - b)
        for e, bottom, ok in zip(found_e, found_b, inside.tolist(), strict=True):
            out[e] = bottom if ok else None
        return out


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
