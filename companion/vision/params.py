"""The edge detector's tuning (companion.vision.detector) and what its parts share.

:class:`DetectionParams` holds every tuning value with its unit; :class:`ImagePart` is
what each part of the detector knows (the camera, the tuning, the focal length and the
bearing histogram's bins, uniform in tan(bearing): companion.vision.detector, 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.vision.camera_model import CameraModel

MAX_BEARING_DEG = 80.0
"""Edge pixels at larger bearings are ignored (beyond any field of view this code serves)."""
MAX_HALF_WIDTH_RAD = math.radians(80.0)
"""The widest cylinder silhouette a half-width search tries (one edge clipped)."""
N_BETA = 16
"""Half-widths tried by that search."""
COVER_TIE = 0.05
"""Outline coverages this close are a tie (companion.vision.outline)."""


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
    foot_min_run_px: float = 8.0
    """A foot candidate covers only the bearings in unbroken runs at least this long (gaps of
    one bin bridged): the foot is one edge along the obstacle, ground texture below it
    crosses the candidate's band in short pieces, px."""
    foot_relative_cover: float = 0.5
    """A foot candidate must cover at least this fraction of the bearings the best-covering
    candidate covers (ground texture mostly below the view can cover its small visible part)."""
    foot_floor_px: float = 0.3
    """Error of a fitted foot that more pixels do not reduce (anti-aliasing of near-horizontal
    edges, the horizon fit's pitch), px: the floor of the foot's 1-sigma."""
    foot_edge_gap_px: float = 12.0
    """A silhouette edge followed down from the horizon ends at the first gap this long in its
    pixels: there it meets the ground (its foot), px. Followed up, the same: there it meets
    the sky (its top)."""
    foot_edge_tol_px: float = 3.0
    """Twice the 1-sigma of where a silhouette edge ends (below or above), px."""
    foot_agree: float = 0.15
    """A cylinder's outline foot and its edges' ends confirm each other when their ranges
    differ by at most this fraction."""
    foot_unconfirmed_sigma: float = 0.25
    """A foot range from one cue alone (the outline or the edges' ends) has a 1-sigma of at
    least this fraction of it: it is gated beyond the detection range only when far beyond."""
    foot_background_span_px: float = 16.0
    """Where a cylinder's two edges end with no outline, a ground line through both ends that
    runs on this far (at least the silhouette's width) outside each edge is the ground behind
    turning the obstacle's shade, not its base: no range, px."""
    foot_outline_sigma: float = 0.1
    """A cylinder's base outline nearer than where its silhouette edges end (they faded against
    the ground behind) has a 1-sigma of at least this fraction of its range. Its error on the
    far side is a ring of the obstacle's surface z above the ground taken for the base, which
    reads h / (h - z) too far: gated at 2 sigmas, one at r_det stays reported for z up to
    2 x this x h (10 m at 50 m height)."""
    surface_step_min: float = 8.0
    """Down an obstacle's surface its colour changes only slowly: a row along a cylinder's
    base arc leaves the surface (the ground in front begins) where its columns' colour (the
    median over them) moves off their mean a few rows above by more than this many grey
    levels, or three times as much as it does up the surface, whichever is more
    (companion.vision.foot.SurfaceEnd)."""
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
                    "foot_bin_px", "foot_min_run_px", "foot_floor_px", "foot_edge_gap_px", "foot_edge_tol_px",
                    "foot_agree",
                    "foot_unconfirmed_sigma", "foot_outline_sigma", "foot_background_span_px", "surface_step_min")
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
        if not 0.0 <= self.foot_relative_cover <= 1.0:
            raise ValueError(f"DetectionParams.foot_relative_cover must be in [0, 1], got {self.foot_relative_cover!r}")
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


DEFAULT_PARAMS = DetectionParams()
"""The detector's default tuning."""


class ImagePart:
    """What each part of the detector knows: the camera, the tuning, the focal length in
    px, the image size and the bearing histogram's bins."""

    def __init__(self, camera: CameraModel, params: DetectionParams):
        self.camera = camera
        self.params = params
        k = camera.intrinsics
        self._w, self._h = k.width_px, k.height_px
        self._f = k.fx
        self._tan_max = math.tan(math.radians(MAX_BEARING_DEG))
        self._inv_bin = k.fx / params.bin_px  # bins per unit of tan(eta)
        self._n_bins = int(math.ceil(2.0 * self._tan_max * self._inv_bin)) + 2

    def _bin_of(self, eta_rad: float, offset: int, n_bins: int) -> int:
        """The (offset) bin of a bearing, clamped to the frame's bins."""
        b = int(math.floor((math.tan(eta_rad) + self._tan_max) * self._inv_bin)) - offset
        return min(max(b, 0), n_bins)
