"""An obstacle's outlines in a frame: robust fits of its top and foot lines.

Pure functions on the outline pixels of one obstacle (bearing eta and tan(elevation) t in
the level frame, companion.vision.detector, 5-7). Two families of curves:

* a wall's line, t = A cos(eta) + B sin(eta): every straight horizontal line in the
  world (a wall's top or foot, a row of windows, but also a straight road in front);
* a cylinder's arc, t = k / [cos(delta) - sqrt(sin^2 beta - sin^2 delta)], delta =
  eta - eta_c: the near arc of a horizontal circle on the cylinder (its top, its base,
  a ring of bark), with the silhouette's half-width beta.

On a textured frame the pixels inside an obstacle's bearings are the outline and much
else (cloud edges above a top, window rows above a foot, ground lines below it), so an
outline is not a least-squares fit of them all but the curve of a family that the
pixels *cover*: the fraction of the obstacle's bearings (in bins ``cover_bin_px``
wide) holding a pixel within ``tol_px`` of it. Lines are found by RANSAC (pairs of
pixels far apart in bearing, a fixed seed: the same frame, the same result), then
refitted by least squares on their inliers; one-parameter curves (arcs with known
edges, the lines through a known vanishing point) by a histogram of the parameter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_N_HYPOTHESES = 384
"""RANSAC pairs tried per outline."""
_MAX_COARSE_PX = 160
"""At most this many pixels (every k-th in bearing) rank the RANSAC hypotheses."""
_N_REFINED = 12
"""The best-ranked hypotheses re-scored on up to _MAX_SCORED_PX pixels."""
_MAX_SCORED_PX = 1200
"""At most this many pixels (every k-th in bearing) score the best-ranked hypotheses."""
_SEED = np.random.SeedSequence(20260)
"""The RANSAC generator's fixed seed (its sequence made once: seeding costs more than the draws)."""


@dataclass(frozen=True, eq=False)
class Outline:
    """A curve of one family through outline pixels: its inliers and how much of the
    obstacle's bearings they cover."""

    inliers: np.ndarray
    """Mask over the pixels given."""
    coverage: float
    """Fraction of the bearing bins between lo and hi holding an inlier, 0..1."""


def line_coefficients(eta: np.ndarray, t: np.ndarray) -> tuple[float, float] | None:
    """Least-squares (A, B) of t = A cos(eta) + B sin(eta), a wall's top or foot line."""
    c, s = np.cos(eta), np.sin(eta)
    scc, scs, sss = float(c @ c), float(c @ s), float(s @ s)
    stc, sts = float(t @ c), float(t @ s)
    det = scc * sss - scs * scs
    if det <= 1e-18:
        return None
    return (stc * sss - sts * scs) / det, (sts * scc - stc * scs) / det


def _bins(eta: np.ndarray, lo: float, hi: float, bin_rad: float) -> tuple[np.ndarray, int]:
    n = max(1, int(np.ceil((hi - lo) / bin_rad)))
    bins = np.maximum(((eta - lo) / bin_rad).astype(np.int64), 0)
    return np.minimum(bins, n - 1, out=bins), n  # np.clip, which is slower on small arrays


def _coverage(bins: np.ndarray, n_bins: int, mask: np.ndarray) -> float:
    return np.count_nonzero(np.bincount(bins[mask], minlength=n_bins)) / n_bins


def _line_scores(coef_a: np.ndarray, coef_b: np.ndarray, eta: np.ndarray, t: np.ndarray, f: float, lo: float,
                 hi: float, tol_px: float, bin_px: float) -> np.ndarray:
    """Score of each line hypothesis on pixels in bearing order: bins covered x (n + 1) +
    inliers (more cover wins, then more pixels)."""
    n = len(eta)
    bins, _ = _bins(eta, lo, hi, bin_px / f)
    # |A cos + B sin - t| against the tolerance in tan(elevation) (tol_px / f (1 + t^2)), in
    # single precision (the pixels x the hypotheses: the cost of the fit), a pixel a row.
    res = np.multiply.outer(np.cos(eta).astype(np.float32), coef_a.astype(np.float32))
    res += np.multiply.outer(np.sin(eta).astype(np.float32), coef_b.astype(np.float32))
    res -= t.astype(np.float32)[:, None]
    np.abs(res, out=res)
    inl = res <= (tol_px / f * (1.0 + t * t)).astype(np.float32)[:, None]
    # The pixels are in bearing order, so each bin is one run of rows: a hypothesis covers
    # a bin when any of its run is an inlier (OR over the run, the hypotheses packed 8 a byte).
    starts = np.flatnonzero(np.concatenate([[True], bins[1:] != bins[:-1]]))
    packed = np.bitwise_or.reduceat(np.packbits(inl, axis=1), starts, axis=0)
    covered = np.unpackbits(packed, axis=1, count=inl.shape[1]).sum(axis=0, dtype=np.int64)
    return covered * (n + 1) + np.count_nonzero(inl, axis=0)


def ransac_line(eta: np.ndarray, t: np.ndarray, f: float, lo: float, hi: float, tol_px: float,
                bin_px: float) -> tuple[Outline, tuple[float, float]] | None:
    """The wall line covering most of [lo, hi] (module docstring) and its (A, B); None with
    fewer than two pixels. Coarse to fine: the hypotheses are ranked on a sparse sample of
    the pixels, the best few re-scored on a denser one (a wall's top may be a tenth of the
    pixels among clouds: a pair on it is drawn about once in a hundred)."""
    n = len(eta)
    if n < 2:
        return None
    order = np.argsort(eta)
    e_s, t_s = eta[order], t[order]
    rng = np.random.Generator(np.random.PCG64(_SEED))
    half = n // 2
    i = rng.integers(0, max(1, half), _N_HYPOTHESES)
    j = rng.integers(half, n, _N_HYPOTHESES)
    ci, si, cj, sj = np.cos(e_s[i]), np.sin(e_s[i]), np.cos(e_s[j]), np.sin(e_s[j])
    det = ci * sj - si * cj
    ok = np.abs(det) > 1e-12
    if not ok.any():
        return None
    det = det[ok]
    i, j, ci, si, cj, sj = i[ok], j[ok], ci[ok], si[ok], cj[ok], sj[ok]
    coef_a = (t_s[i] * sj - t_s[j] * si) / det
    coef_b = (t_s[j] * ci - t_s[i] * cj) / det
    coarse = -(-n // _MAX_COARSE_PX)
    score = _line_scores(coef_a, coef_b, e_s[::coarse], t_s[::coarse], f, lo, hi, tol_px, bin_px)
    if len(score) > _N_REFINED:
        keep = np.argpartition(-score, _N_REFINED)[:_N_REFINED]
        coef_a, coef_b = coef_a[keep], coef_b[keep]
    stride = -(-n // _MAX_SCORED_PX)
    best = int(np.argmax(_line_scores(coef_a, coef_b, e_s[::stride], t_s[::stride], f, lo, hi, tol_px, bin_px)))
    coef = (float(coef_a[best]), float(coef_b[best]))
    bins_all, n_bins = _bins(eta, lo, hi, bin_px / f)
    to_px_all = f / (1.0 + t * t)
    c_all, s_all = np.cos(eta), np.sin(eta)
    inliers = np.abs((t - coef[0] * c_all - coef[1] * s_all) * to_px_all) <= tol_px
    for _ in range(2):  # least squares on the inliers, then its own inliers
        if np.count_nonzero(inliers) < 2:
            break
        refit = line_coefficients(eta[inliers], t[inliers])
        if refit is None:
            break
        again = np.abs((t - refit[0] * c_all - refit[1] * s_all) * to_px_all) <= tol_px
        if np.count_nonzero(again) < np.count_nonzero(inliers):
            break
        coef, inliers = refit, again
    return Outline(inliers, _coverage(bins_all, n_bins, inliers)), coef


def run_cover(occupied: np.ndarray, min_run: int) -> np.ndarray:
    """Per row of a (curves x bearing bins) occupancy, the fraction of the bins in runs of
    at least ``min_run`` occupied bins (one-bin gaps bridged): a curve's own edge is one
    run, texture crossing its band only touches it here and there."""
    occ = occupied.copy()
    occ[:, 1:-1] |= occupied[:, :-2] & occupied[:, 2:]
    pad = np.zeros((len(occ), 1), dtype=np.int8)
    change = np.diff(np.concatenate([pad, occ.astype(np.int8), pad], axis=1), axis=1)
    r0, c0 = np.nonzero(change == 1)
    _, c1 = np.nonzero(change == -1)  # ends in the same (row-major) order as the starts
    length = c1 - c0
    long_run = length >= min_run
    return np.bincount(r0[long_run], weights=length[long_run], minlength=len(occ)) / occ.shape[1]


def _family_covers(eta: np.ndarray, param_px: np.ndarray, f: float, lo: float, hi: float, tol_px: float,
                   bin_px: float, min_px: int,
                   min_run: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The curves of :func:`family_candidates` before merging, for each row of
    ``param_px`` (a family each, over the same pixels) at once: each pixel's half-width
    bin per row, each row's lowest parameter, and of the curves (in row order, then by
    increasing parameter) the row, the first bin k and the cover; None without a curve."""
    rows, n = param_px.shape
    if n == 0:
        return None
    lo_p = param_px.min(axis=1, keepdims=True)
    idx = ((param_px - lo_p) / tol_px).astype(np.int64)  # half-width bins; a curve is two of them
    size = idx.max(axis=1) + 1
    # The rows' bins one after the other, each followed by an empty one (no pair across rows).
    offset = np.concatenate([[0], np.cumsum(size + 1)[:-1]])
    flat = idx + offset[:, None]
    total = int(offset[-1] + size[-1] + 1)
    counts = np.bincount(flat.ravel(), minlength=total)
    row_of = np.repeat(np.arange(rows), size + 1)[:-1]
    local = np.arange(total - 1) - offset[row_of]
    # A curve's two bins both in its row (a row of one bin: that bin alone).
    pair_ok = local < np.maximum(size - 1, 1)[row_of]
    ks = np.flatnonzero(pair_ok & (counts[:-1] + counts[1:] >= min_px))
    if len(ks) == 0:
        return None
    bins, n_bins = _bins(eta, lo, hi, bin_px / f)
    occupied = np.zeros((total, n_bins), dtype=bool)
    occupied[flat, bins[None, :]] = True
    occ = occupied[ks] | occupied[ks + 1]
    cover = np.count_nonzero(occ, axis=1) / n_bins if min_run <= 1 else run_cover(occ, min_run)
    return idx, lo_p[:, 0], row_of[ks], local[ks], cover


def family_candidates(eta: np.ndarray, param_px: np.ndarray, f: float, lo: float, hi: float, tol_px: float,
                      bin_px: float, min_px: int, min_run: int = 1) -> list[tuple[float, Outline]]:
    """The curves of a one-parameter family through the pixels, each pixel's parameter
    given in px (its elevation at a reference bearing): bins 2 ``tol_px`` wide, each
    curve the pixels within ``tol_px`` of a bin's centre; (parameter px, outline) of each
    with at least ``min_px`` pixels, lowest parameter first, overlapping curves merged
    into the one covering most. ``min_run`` > 1: a curve covers only the bins in runs of
    at least that many (:func:`run_cover`)."""
    found = _family_covers(eta, param_px[None, :], f, lo, hi, tol_px, bin_px, min_px, min_run)
    if found is None:
        return []
    idx, lo_p, _, ks, cover = found
    # Runs of overlapping candidates (consecutive k): the one covering most of each.
    run_start = np.concatenate([[True], np.diff(ks) > 1])
    run_id = np.cumsum(run_start) - 1
    out: list[tuple[float, Outline]] = []
    for r in range(int(run_id[-1]) + 1):
        members = np.flatnonzero(run_id == r)
        best = int(members[np.argmax(cover[members])])
        k = int(ks[best])
        out.append((float(lo_p[0]) + (k + 1) * tol_px, Outline((idx[0] >= k) & (idx[0] <= k + 1),
                                                               float(cover[best]))))
    return out


def best_family_candidate(eta: np.ndarray, param_px: np.ndarray, f: float, lo: float, hi: float, tol_px: float,
                          bin_px: float, min_px: int) -> Outline | None:
    """Of the :func:`family_candidates` of each row of ``param_px`` (members of a family
    of families, e.g. a cylinder's arcs over a grid of half-widths, over the same
    pixels), the first covering most, rows in order; None without a curve."""
    found = _family_covers(eta, param_px, f, lo, hi, tol_px, bin_px, min_px)
    if found is None:
        return None
    idx, _, row, ks, cover = found
    best = int(np.argmax(cover))  # the first maximum: the first row's lowest run's best
    k, r = int(ks[best]), int(row[best])
    return Outline((idx[r] >= k) & (idx[r] <= k + 1), float(cover[best]))


def cylinder_shape(delta: np.ndarray, sin_beta) -> np.ndarray:
    """cos(delta) - sqrt(sin^2 beta - sin^2 delta): a cylinder's near outline, as the
    distance to it over the centre's range (module docstring); ``sin_beta`` a number or an
    array broadcasting against ``delta``."""
    return np.cos(delta) - np.sqrt(np.maximum(sin_beta * sin_beta - np.sin(delta) ** 2, 0.0))
