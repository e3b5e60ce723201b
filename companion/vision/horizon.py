"""The horizon in one frame: sky steps near where the attitude puts it, and the line
through them (companion.vision.detector, 4; companion.vision.pipeline, 3).

:class:`SkyStepFinder` samples the image on a de-rotated grid near the predicted horizon
and finds the sky's boundaries (the horizon, hazy or sharp, a treeline's or an obstacle's
top); :class:`HorizonFitter` fits the horizon line through them and gives the roll and
pitch that put it there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from companion.vision.camera_model import _CAMERA_FROM_BODY_AXES as _CAMERA_AXES_IN_BODY
from companion.vision.camera_model import CameraModel
from companion.vision.params import DetectionParams, ImagePart

_RING_STEP = 4
"""Border pixels sampled to find the horizon (linear interpolation in between)."""
SKY_COLUMN_PX = 2.0
"""The sky-step grid's columns are this far apart along the horizon (at the image centre)."""
_SKY_STEPS_PER_COLUMN = 2
"""Sky steps kept per grid column, from the top."""
_FRAME_SKY_FRACTION = 0.85
"""The sky is at least this fraction of the frame's 99th-percentile brightness (clouds, lit sky)."""
SKY_ABOVE_RAD = math.radians(1.0)
"""The sky-step grid reaches this far above the search band (room for the sky test)."""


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


class SkyStepFinder(ImagePart):
    """Where the horizon crosses the image, and the sky's boundaries near it.

    Its size (about 160 lines): one search, the sky step along the ring of border pixels
    and down the columns, whose precomputed rings and columns its methods share."""

    def __init__(self, camera: CameraModel, params: DetectionParams):
        super().__init__(camera, params)
        # The ring of pixels just inside the ignored border, in order round the image: where
        # the horizon enters and leaves the usable image, and the lowest elevation in view.
        b = params.border_px
        top = [(u, b) for u in range(b, self._w - b)]
        right = [(self._w - 1 - b, v) for v in range(b, self._h - b)]
        bottom = [(u, self._h - 1 - b) for u in range(self._w - 1 - b, b - 1, -1)]
        left = [(b, v) for v in range(self._h - 1 - b, b - 1, -1)]
        ring = np.array(top + right + bottom + left, dtype=np.float64)[::_RING_STEP]
        self._ring_xn, self._ring_yn = camera.normalized(ring[:, 0], ring[:, 1])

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
        span = self.horizon_span(m)
        if span is None:
            return None
        f = self._f
        tan_eta = np.arange(math.tan(span[0]), math.tan(span[1]), SKY_COLUMN_PX / f)
        top = math.tan(search_rad + SKY_ABOVE_RAD)
        tan_el = top - np.arange(int((top + math.tan(search_rad)) * f) + 1) / f
        cam_x, cam_y, cam_z = self._grid_rays(m, tan_eta, tan_el)
        k_ = self.camera.intrinsics
        b = p.border_px
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if k_.has_distortion:
                u, v = self.camera.project_camera_points(np.stack([cam_x, cam_y, cam_z], axis=-1))
            else:  # in place, as fx x / z + cx (rays behind the camera are invalid below)
                inv_z = np.divide(1.0, cam_z, out=cam_z)
                u = np.multiply(cam_x, k_.fx, out=cam_x)
                u *= inv_z
                u += k_.cx
                v = np.multiply(cam_y, k_.fy, out=cam_y)
                v *= inv_z
                v += k_.cy
            valid = u >= b
            valid &= u <= self._w - 1 - b
            valid &= v >= b
            valid &= v <= self._h - 1 - b
            if not k_.has_distortion:
                valid &= inv_z > 0.0
        invalid = ~valid
        u[invalid] = -1.0
        v[invalid] = -1.0
        u, v = u.astype(np.float32), v.astype(np.float32)
        strip = cv2.remap(gray, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT).astype(np.float32)
        k = max(1, round(p.sky_step_smooth_px / SKY_COLUMN_PX))
        smooth = cv2.blur(strip, (k, 1), borderType=cv2.BORDER_REPLICATE)
        # Rows i-6 .. i+1 and the smoothing window must lie inside the image.
        ok = cv2.erode(valid.astype(np.uint8), np.ones((15, k + 2), np.uint8), borderType=cv2.BORDER_CONSTANT,
                       borderValue=0).astype(bool)
        upper = smooth[(tan_el > 0.0)[:, None] & ok] if ok.any() else smooth[valid]
        if upper.size == 0:
            return None
        sample = upper[::3]
        sky_level = float(np.partition(sample, int(0.95 * (len(sample) - 1)))[int(0.95 * (len(sample) - 1))])
        # Where obstacles fill the band (a near wall), its brightest are their lit parts (rows
        # of windows), not sky: the sky is nearly as bright as the frame's brightest.
        whole = gray[::4, ::4]
        sky_level = max(sky_level, _FRAME_SKY_FRACTION * _percentile_u8(whole, 99.0))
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

    def _grid_rays(self, m: np.ndarray, tan_eta: np.ndarray,
                   tan_el: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Camera-frame x, y and z, each (rows, cols), of the level directions at bearings
        tan_eta (columns) and elevations tan_el (rows): (1, t, -s sqrt(1 + t^2)) turned by
        m^T. (Three planes, not one (rows, cols, 3) array: the projection reads each whole.)"""
        ce = np.sqrt(1.0 + tan_eta * tan_eta)
        out = []
        for j in range(3):
            a = m[0, j] + tan_eta * m[1, j]
            plane = np.multiply.outer(tan_el, ce * m[2, j])
            out.append(np.subtract(a, plane, out=plane))
        return out[0], out[1], out[2]

    def ring_level(self, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tan bearing, tan elevation) of the usable image's border, in front of the camera."""
        xn, yn = self._ring_xn, self._ring_yn
        lx = m[0, 0] * xn + m[0, 1] * yn + m[0, 2]
        ly = m[1, 0] * xn + m[1, 1] * yn + m[1, 2]
        lz = m[2, 0] * xn + m[2, 1] * yn + m[2, 2]
        ahead = lx > 1e-6
        lx, ly, lz = lx[ahead], ly[ahead], lz[ahead]
        return ly / lx, -lz / np.sqrt(lx * lx + ly * ly)

    def horizon_span(self, m: np.ndarray) -> tuple[float, float] | None:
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


class HorizonFitter(ImagePart):
    """The horizon line through the sky steps, as a roll and a pitch."""

    def fit_horizon(self, steps: SkySteps, roll_rad: float, pitch_rad: float,
                    search_rad: float) -> HorizonFit | None:
        """The horizon line in the image, from the sky steps (:meth:`SkyStepFinder.sky_steps`, found at this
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
        i, j = _ransac_pairs(n)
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


@lru_cache(maxsize=512)
def _ransac_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The RANSAC pairs (i, j) of :meth:`HorizonFitter._fit_line` for ``n`` candidates in
    order along the line: 16 evenly spaced pairs at each of the separations n/2, n/4 and
    n/8 (read-only; kept per n, as they depend on nothing else)."""
    i_list, j_list = [], []
    for sep in (n // 2, n // 4, n // 8):
        if sep >= 1:
            i = np.linspace(0, n - 1 - sep, 16).astype(np.int64)
            i_list.append(i)
            j_list.append(i + sep)
    i, j = np.concatenate(i_list), np.concatenate(j_list)
    i.flags.writeable = j.flags.writeable = False
    return i, j


def _percentile_u8(image: np.ndarray, q: float) -> float:
    """``np.percentile(image, q)`` of a uint8 image: from its histogram when the order
    statistics about rank (n - 1) q / 100 are one value (the interpolation between them
    then gives that value exactly, however its weight is rounded), else numpy's own
    (3x cheaper on a frame's 19200 samples when the histogram answers)."""
    below = np.cumsum(np.bincount(image.ravel(), minlength=256))
    k = (image.size - 1) * q / 100.0
    ranks = (max(0, math.floor(k) - 1), min(image.size - 1, math.ceil(k) + 1))
    lo, hi = np.searchsorted(below, ranks, side="right")
    return float(lo) if lo == hi else float(np.percentile(image, q))


def _total_least_squares_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """The line a x + b y + c = 0 (a^2 + b^2 = 1) nearest the points (orthogonal distances)."""
    mx, my = float(x.mean()), float(y.mean())
    dx, dy = x - mx, y - my
    sxx, sxy, syy = float(dx @ dx), float(dx @ dy), float(dy @ dy)
    # The normal is the direction of least spread: the minor axis of the scatter.
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy) + 0.5 * math.pi
    a, b = math.cos(angle), math.sin(angle)
    return a, b, -(a * mx + b * my)
