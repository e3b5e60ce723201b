"""Range without the foot: time to contact and motion parallax (issue 8, part 2).

Pure functions of bearings over time and the known airspeed V; no I/O, no clock. The
tracker (companion.vision.tracker) keeps each track's recent bearings and calls these.
Static obstacles and no wind are assumed (ground speed = airspeed along the heading).

**Motion parallax of a static point.** A point at range rho and bearing eta from the
nose has world line-of-sight angle lambda = psi + eta, and eq (3) (eta_dot = V sin(eta) /
rho - psi_dot, psi_dot = g/V tan(phi): DESIGN.md's signs) gives

    lambda_dot = eta_dot + psi_dot = V sin(eta) / rho,   so   rho = V sin(eta) / lambda_dot.

Fitting lambda(t) rather than eta(t) takes the turn out exactly, whatever the roll.
Ill-posed head-on (sin(eta) -> 0); a rate of the other sign than sin(eta), or one not
clearly apart from zero, is no estimate (the point is not static and in front, or it
is too far to tell). A wall's real end is such a point; the paper's virtual obstacle
(where a wall leaves the detection range) slides along the wall and is not: flown
parallel to the wall its lambda_dot is 0 (no estimate), converging it has the wrong
sign, and diverging within a +-45 deg view its parallax range exceeds about r_det.

**Time to contact from angular width.** A static cylinder of radius R whose centre is
at range rho and bearing eta_c looks w = 2 asin(R / rho) wide (eqs (4)-(5)), and its
centre closes at rho_dot = -V cos(eta_c) (eq (2)). Differentiating sin(w/2) = R / rho
eliminates R:

    rho = 2 V cos(eta_c) tan(w/2) / w_dot        (~ V cos(eta_c) w / w_dot for small w),

and the nearest surface point is at rho (1 - sin(w/2)). Ill-posed broadside
(cos(eta_c) -> 0); a width that does not grow is no estimate. The two cues complement
each other: parallax is best abeam, time to contact head-on.

**Foot and motion together.** A track can be ranged from its foot (one frame's picture)
and from the motion cues above (its bearings over time) at once: :func:`fuse_ranges`.
Where the two agree within ``agree_sigma`` of their combined 1-sigma they are
independent measurements of one range, combined by inverse variance. Where they do not,
one of them has measured something else, and on textured frames that is the foot: a
ground line in front of a cylinder's base, or an edge that loses contrast against the
ground, is taken for the foot in a single frame, while the motion cues follow the
obstacle's own silhouette edges as static points (or a cylinder's constant radius) over
a window and pass the static-point test (companion.vision.tracker). So the motion range
is taken, with its own 1-sigma, whichever side the foot lies: a foot nearer than it does
not bring a far obstacle within the detection range, and a motion range nearer than the
foot is the nearer one anyway (the reaction errs near).

**Rates and uncertainty.** Rates are least-squares slopes over a short window
(:func:`fit_slope`); their 1-sigma is the per-sample noise over sqrt(sum (t - t_mean)^2),
the noise being the fit's own residual RMS or a given floor, whichever is larger (so an
edge that jumps or slides within the window says so). A range's 1-sigma follows to
first order: sigma_rho = rho sigma_rate / |rate|. An estimate whose relative 1-sigma
exceeds ``max_relative_sigma`` is no estimate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class RangeEstimate:
    """A range with its 1-sigma, metres."""

    range_m: float
    sigma_m: float


@dataclass(frozen=True, slots=True)
class Slope:
    """A least-squares line through samples (t, value)."""

    rate_per_s: float
    """The slope, value units per second."""
    sigma_per_s: float
    """1-sigma of the slope (module docstring)."""
    mean_time_s: float
    """The samples' mean time: where the line's value is best known."""
    mean_value: float
    """The line's value at ``mean_time_s`` (the samples' mean)."""
    noise: float
    """The per-sample noise taken: max(residual RMS, the floor)."""


def fit_slope(times_s: Sequence[float], values: Sequence[float], noise_floor: float) -> Slope | None:
    """Least-squares slope of ``values`` against ``times_s`` with its 1-sigma; the
    per-sample noise is max(residual RMS with n - 2 degrees of freedom, ``noise_floor``).
    None with fewer than 3 samples or all at one time."""
    n = len(times_s)
    if n != len(values):
        raise ValueError(f"fit_slope: {n} times but {len(values)} values")
    if n < 3:
        return None
    t_mean = math.fsum(times_s) / n
    v_mean = math.fsum(values) / n
    sxx = math.fsum((t - t_mean) ** 2 for t in times_s)
    if sxx <= 0.0:
        return None
    sxy = math.fsum((t - t_mean) * (v - v_mean) for t, v in zip(times_s, values, strict=True))
    slope = sxy / sxx
    ss_res = math.fsum((v - v_mean - slope * (t - t_mean)) ** 2 for t, v in zip(times_s, values, strict=True))
    noise = max(math.sqrt(ss_res / (n - 2)), noise_floor)
    return Slope(slope, noise / math.sqrt(sxx), t_mean, v_mean, noise)


def _estimate(range_m: float, rate: float, rate_sigma: float, max_relative_sigma: float) -> RangeEstimate | None:
    sigma = range_m * rate_sigma / abs(rate)
    if not (math.isfinite(range_m) and math.isfinite(sigma)) or sigma > max_relative_sigma * range_m:
        return None
    return RangeEstimate(range_m, sigma)


def parallax_range(bearing_rad: float, los_rate_rad_s: float, los_rate_sigma_rad_s: float, airspeed_m_s: float,
                   min_abs_sin: float, max_relative_sigma: float) -> RangeEstimate | None:
    """Range of a static point from its world line-of-sight rate: rho = V sin(eta) / lambda_dot
    (module docstring). None when |sin(eta)| < ``min_abs_sin`` (near head-on or behind-on),
    when the rate is zero or of the other sign than sin(eta), or when the estimate's relative
    1-sigma exceeds ``max_relative_sigma``."""
    s = math.sin(bearing_rad)
    if abs(s) < min_abs_sin or airspeed_m_s <= 0.0 or los_rate_rad_s * s <= 0.0:
        return None
    return _estimate(airspeed_m_s * s / los_rate_rad_s, los_rate_rad_s, los_rate_sigma_rad_s, max_relative_sigma)


def width_growth_range(width_rad: float, width_rate_rad_s: float, width_rate_sigma_rad_s: float,
                       centre_bearing_rad: float, airspeed_m_s: float, min_cos: float,
                       max_relative_sigma: float) -> RangeEstimate | None:
    """Range of a static cylinder's centre from the growth of its angular width w:
    rho = 2 V cos(eta_c) tan(w/2) / w_dot (module docstring). None when cos(eta_c) <
    ``min_cos`` (not closing fast enough to tell: broadside or behind), the width is not in
    (0, pi), the width does not grow, or the estimate's relative 1-sigma exceeds
    ``max_relative_sigma``."""
    c = math.cos(centre_bearing_rad)
    if c < min_cos or airspeed_m_s <= 0.0 or not 0.0 < width_rad < math.pi or width_rate_rad_s <= 0.0:
        return None
    rho = 2.0 * airspeed_m_s * c * math.tan(0.5 * width_rad) / width_rate_rad_s
    return _estimate(rho, width_rate_rad_s, width_rate_sigma_rad_s, max_relative_sigma)


def nearest_surface(centre: RangeEstimate, width_rad: float) -> RangeEstimate:
    """A cylinder's nearest surface point, rho - R = rho (1 - sin(w/2)), from its centre's
    range (eqs (4)-(5): R = rho sin(w/2)); the 1-sigma scales alike."""
    k = 1.0 - math.sin(0.5 * width_rad)
    return RangeEstimate(centre.range_m * k, centre.sigma_m * k)


def ranges_agree(a: RangeEstimate, b: RangeEstimate, agree_sigma: float) -> bool:
    """Whether two estimates of one range lie within ``agree_sigma`` of their combined 1-sigma."""
    return abs(a.range_m - b.range_m) <= agree_sigma * math.hypot(a.sigma_m, b.sigma_m)


def fuse_ranges(foot: RangeEstimate | None, motion: RangeEstimate | None, agree_sigma: float) -> RangeEstimate | None:
    """One range from a track's foot and motion ranges (module docstring): the one there
    is; both within ``agree_sigma`` of their combined 1-sigma: their inverse-variance
    mean; else the motion range."""
    if foot is None or motion is None:
        return motion if foot is None else foot
    if not ranges_agree(foot, motion, agree_sigma):
        return motion
    if foot.sigma_m <= 0.0 or motion.sigma_m <= 0.0:
        return foot if foot.sigma_m <= motion.sigma_m else motion
    w_f, w_m = 1.0 / foot.sigma_m ** 2, 1.0 / motion.sigma_m ** 2
    return RangeEstimate((w_f * foot.range_m + w_m * motion.range_m) / (w_f + w_m), 1.0 / math.sqrt(w_f + w_m))


def segment_range(left: RangeEstimate, left_bearing_rad: float, right: RangeEstimate,
                  right_bearing_rad: float) -> tuple[RangeEstimate, float]:
    """Horizontal distance d to the nearest point of a straight segment between two static
    points ranged at these bearings (a wall between its two real ends), and the bearing of
    that point. 1-sigma to first
    order: the nearest point P(u) = (1 - u) P_l + u P_r moves along the segment to stay
    nearest, which leaves d unchanged to first order, so d moves by n . dP(u), n the unit
    vector to it: sigma_d^2 = ((1 - u) (n . e_l) sigma_l)^2 + (u (n . e_r) sigma_r)^2,
    e_l and e_r the unit vectors to the ends."""
    cl, sl = math.cos(left_bearing_rad), math.sin(left_bearing_rad)
    cr, sr = math.cos(right_bearing_rad), math.sin(right_bearing_rad)
    ax, ay = left.range_m * cl, left.range_m * sl
    bx, by = right.range_m * cr, right.range_m * sr
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    u = 0.0 if length2 <= 0.0 else min(1.0, max(0.0, -(ax * dx + ay * dy) / length2))
    px, py = ax + u * dx, ay + u * dy
    d = math.hypot(px, py)
    if d <= 0.0:
        return RangeEstimate(0.0, math.hypot(left.sigma_m, right.sigma_m)), 0.5 * (left_bearing_rad + right_bearing_rad)
    nx, ny = px / d, py / d
    sigma = math.hypot((1.0 - u) * (nx * cl + ny * sl) * left.sigma_m, u * (nx * cr + ny * sr) * right.sigma_m)
    return RangeEstimate(d, sigma), math.atan2(ny, nx)


def tangent_nearest(left: RangeEstimate, right: RangeEstimate, width_rad: float) -> RangeEstimate:
    """A cylinder's nearest surface point from the ranges of its two tangent points (both
    the tangent length T: their inverse-variance mean) and its angular width w:
    T (1 - sin(w/2)) / cos(w/2) (companion.vision.kind, "Kind from ranges")."""
    tangent = fuse_ranges(left, right, math.inf)
    assert tangent is not None
    k = (1.0 - math.sin(0.5 * width_rad)) / math.cos(0.5 * width_rad)
    return RangeEstimate(k * tangent.range_m, k * tangent.sigma_m)
