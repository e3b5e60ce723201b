"""Range without the foot (companion.vision.ranging and its use in the tracker, the
pipeline and the brain): motion parallax of a static point, time to contact from a
cylinder's angular width, the static-point test that tells a wall's real end from the
paper's sliding virtual obstacle.

Expected values come from the geometry: a static point at range rho and bearing eta
from the nose has lambda = psi + eta with lambda_dot = V sin(eta) / rho (eq (3)); a
cylinder of radius R at centre range rho looks w = 2 asin(R / rho) wide and closes at
rho_dot = -V cos(eta_c) (eq (2)).
"""

from __future__ import annotations

import math
import random

import pytest

from companion.config import TrackerConfig
from companion.messages import Foot, ObstacleKind, ObstacleObservation
from companion.navigation import real_end_fix
from companion.vision import Detection, Tracker
from companion.vision.pipeline import _flag_ranged_ends
from companion.vision.ranging import (
    RangeEstimate,
    fit_slope,
    nearest_surface,
    parallax_range,
    width_growth_range,
)
from companion.vision.tracker import _standing

D = math.radians
V = 15.0
FPS = 30.0
MIN_SIN = math.sin(D(5.0))


def _los(n: float, e: float, point_ne: tuple[float, float]) -> float:
    return math.atan2(point_ne[1] - e, point_ne[0] - n)


# ----------------------------------------------------------------------------- the pure functions


def test_fit_slope_is_least_squares_with_the_noise_floor_or_the_residual():
    # GIVEN samples on an exact line v = 2 + 0.5 t at t = 0, 0.1, ..., 0.9
    t = [0.1 * k for k in range(10)]
    fit = fit_slope(t, [2.0 + 0.5 * x for x in t], noise_floor=0.01)
    # THEN the slope is exact, its 1-sigma the floor over sqrt(sum (t - t_mean)^2) = sqrt(0.825)
    assert fit is not None and fit.rate_per_s == pytest.approx(0.5)
    assert fit.sigma_per_s == pytest.approx(0.01 / math.sqrt(0.825))
    assert fit.mean_time_s == pytest.approx(0.45) and fit.mean_value == pytest.approx(2.225)
    # GIVEN alternating +-0.1 errors on it THEN the residual (larger than the floor) sets the sigma
    noisy = fit_slope(t, [2.0 + 0.5 * x + (0.1 if k % 2 else -0.1) for k, x in enumerate(t)], noise_floor=0.01)
    assert noisy is not None and noisy.sigma_per_s > 5.0 * fit.sigma_per_s
    # Degenerate: fewer than 3 samples, all at one time, or lengths that differ
    assert fit_slope([0.0, 1.0], [0.0, 1.0], 0.01) is None
    assert fit_slope([1.0, 1.0, 1.0], [0.0, 1.0, 2.0], 0.01) is None
    with pytest.raises(ValueError, match="3 times but 2 values"):
        fit_slope([0.0, 1.0, 2.0], [0.0, 1.0], 0.01)


def test_parallax_range_of_a_static_point_is_v_sin_eta_over_the_los_rate():
    # GIVEN a static point at (60, 40) m, the aircraft at the origin flying north at 15 m/s:
    # rho = 72.1 m, eta = atan2(40, 60) = 33.7 deg
    point = (60.0, 40.0)
    rho, eta = math.hypot(*point), math.atan2(point[1], point[0])
    # WHEN its line-of-sight rate is taken from the geometry (central difference)
    h = 1e-3
    rate = (_los(V * h, 0.0, point) - _los(-V * h, 0.0, point)) / (2 * h)
    est = parallax_range(eta, rate, 1e-3, V, MIN_SIN, 0.3)
    # THEN the range is rho, and its 1-sigma rho sigma_rate / rate = rho^2 sigma_rate / (V sin eta)
    assert est is not None and est.range_m == pytest.approx(rho, rel=1e-5)
    assert est.sigma_m == pytest.approx(rho**2 * 1e-3 / (V * math.sin(eta)), rel=1e-5)
    # AND mirrored (the point on the left, rate negative) the same range
    mirror = parallax_range(-eta, -rate, 1e-3, V, MIN_SIN, 0.3)
    assert mirror is not None and mirror.range_m == pytest.approx(rho, rel=1e-5)


@pytest.mark.parametrize(("eta_deg", "rate", "why"), [
    (2.0, 0.05, "head-on: sin(eta) below the 5 deg bound"),
    (-178.0, 0.05, "tail-on"),
    (30.0, 0.0, "no parallax: infinitely far, or sliding with the aircraft"),
    (30.0, -0.05, "rate of the other sign: a negative range"),
    (-30.0, 0.05, "the mirror of the last"),
    (30.0, 0.002, "rate within the noise: relative sigma 0.5 > 0.3"),
])
def test_parallax_gives_no_estimate_when_ill_posed(eta_deg, rate, why):
    assert parallax_range(D(eta_deg), rate, 1e-3, V, MIN_SIN, 0.3) is None, why


def test_parallax_needs_the_aircraft_to_move():
    assert parallax_range(D(30.0), 0.05, 1e-3, 0.0, MIN_SIN, 0.3) is None


@pytest.mark.parametrize("eta_c_deg", [0.0, 30.0])
def test_width_growth_gives_the_centre_range_exactly_for_a_cylinder(eta_c_deg):
    # GIVEN a cylinder of R = 10 m whose centre is 100 m away at bearing eta_c, closing at
    # V cos(eta_c) (eq (2)): w = 2 asin(R / rho)
    radius, rho, eta_c = 10.0, 100.0, D(eta_c_deg)
    rho_dot = -V * math.cos(eta_c)
    h = 1e-4
    w = 2.0 * math.asin(radius / rho)
    w_dot = (2.0 * math.asin(radius / (rho + rho_dot * h)) - 2.0 * math.asin(radius / (rho - rho_dot * h))) / (2 * h)
    # WHEN ranged from w and w_dot alone (R unknown)
    est = width_growth_range(w, w_dot, 1e-4, eta_c, V, math.cos(D(60.0)), 0.3)
    # THEN the centre range is rho, its sigma rho sigma_wdot / w_dot
    assert est is not None and est.range_m == pytest.approx(rho, rel=1e-6)
    assert est.sigma_m == pytest.approx(rho * 1e-4 / w_dot, rel=1e-6)
    # AND the nearest surface point is rho - R
    near = nearest_surface(est, w)
    assert near.range_m == pytest.approx(rho - radius, rel=1e-6)
    assert near.sigma_m == pytest.approx(est.sigma_m * (rho - radius) / rho, rel=1e-6)
    # AND the small-angle form V cos(eta) w / w_dot falls short by w / (2 tan(w/2)) - 1 ~
    # -(w/2)^2 / 3 = -0.33 % at this width (11.5 deg)
    assert V * math.cos(eta_c) * w / w_dot / rho - 1.0 == pytest.approx(-(w / 2) ** 2 / 3, abs=2e-5)


@pytest.mark.parametrize(("w_deg", "w_dot", "eta_deg", "why"), [
    (10.0, 0.0, 0.0, "zero growth: not closing (or infinitely far)"),
    (10.0, -0.01, 0.0, "shrinking: moving away, a negative range"),
    (10.0, 0.01, 70.0, "nearly broadside: cos(eta_c) below cos 60 deg"),
    (10.0, 0.01, 180.0, "behind"),
    (0.0, 0.01, 0.0, "no width"),
    (180.0, 0.01, 0.0, "the view filled"),
    (10.0, 0.0002, 0.0, "growth within the noise"),
])
def test_width_growth_gives_no_estimate_when_ill_posed(w_deg, w_dot, eta_deg, why):
    assert width_growth_range(D(w_deg), w_dot, 1e-4, D(eta_deg), V, math.cos(D(60.0)), 0.3) is None, why


# ----------------------------------------------------------------------------- in the tracker


def _wall_det(left_rad: float, right_rad: float, left_clipped: bool = False,
              right_clipped: bool = False) -> Detection:
    return Detection(left_rad, right_rad, left_clipped, right_clipped, ObstacleKind.WALL, 5.0, 0.0)


def test_a_wall_end_flown_past_is_ranged_by_parallax_and_the_virtual_obstacle_is_not():
    # GIVEN a wall along east = 40 m from north = 0 to its real end at north = 150 m, the
    # aircraft flying north at 15 m/s along east = 0 from north = 30 m, 30 fps; the frame
    # shows the end (unclipped left edge) and runs out at the right border (clipped)
    end = (150.0, 40.0)
    tracker = Tracker()
    cfg = tracker.config
    seen = []
    for k in range(int(2.0 * FPS)):
        t = k / FPS
        n = 30.0 + V * t
        ob = tracker.update(t, (_wall_det(_los(n, 0.0, end), D(45.0), right_clipped=True),), 0.0, V)[0]
        seen.append((t, math.hypot(end[0] - n, end[1]), ob))
    # THEN no range before the first fit and half a window more (two fits half a window
    # apart must agree, the first needing ranging_min_samples frames)
    first_s = (cfg.ranging_min_samples - 1) / FPS + 0.5 * cfg.ranging_window_s
    assert all(ob.left_range_m is None for t, _, ob in seen if t < first_s - 1e-9)
    # AND after a window more, the left edge's range is the end's within 1 %, its 1-sigma
    # covering the error
    ranged = [(truth, ob) for t, truth, ob in seen if t >= first_s + cfg.ranging_window_s]
    assert ranged and all(ob.left_range_m is not None for _, ob in ranged)
    for truth, ob in ranged:
        assert ob.left_range_m == pytest.approx(truth, rel=0.01)
        assert abs(ob.left_range_m - truth) <= 2.0 * ob.left_range_sigma_m
    # AND the clipped right edge has none, nor has the obstacle's nearest point (a wall's
    # nearest point is not the end: only the foot ranges it)
    assert all(ob.right_range_m is None and ob.range_m is None for _, ob in ranged)

    # GIVEN the same flight with the frame cut at r_det = 100 m (the flat scene): the left
    # edge is the virtual obstacle, at asin(40 / 100) from the nose whatever the position
    tracker = Tracker()
    cut = D(math.degrees(math.asin(40.0 / 100.0)))
    obs = [tracker.update(k / FPS, (_wall_det(cut, D(45.0), right_clipped=True),), 0.0, V)[0] for k in range(60)]
    # THEN it is never ranged: it slides with the aircraft, lambda_dot = 0
    assert all(ob.left_range_m is None for ob in obs)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_noisy_wall_end_is_ranged_within_its_one_sigma(seed):
    # GIVEN the end of the last test seen with Gaussian bearing errors of 0.05 deg (2.5 times
    # the tracker's noise floor: the fits' residuals set the sigma)
    rng = random.Random(seed)
    end = (150.0, 40.0)
    tracker = Tracker()
    errors = []
    for k in range(int(2.0 * FPS)):
        t = k / FPS
        n = 30.0 + V * t
        det = _wall_det(_los(n, 0.0, end) + D(rng.gauss(0.0, 0.05)), D(45.0), right_clipped=True)
        ob = tracker.update(t, (det,), 0.0, V)[0]
        if t >= 1.0:
            truth = math.hypot(end[0] - n, end[1])
            assert ob.left_range_m is not None and ob.left_range_sigma_m is not None
            errors.append((ob.left_range_m - truth, ob.left_range_sigma_m, truth))
    # THEN every frame after the first second has a range, within 2 sigma and 5 % of the truth
    assert all(abs(e) <= 2.0 * sigma and abs(e) <= 0.05 * truth for e, sigma, truth in errors)


def test_the_virtual_obstacle_met_converging_fails_the_static_point_test():
    # GIVEN a wall along east = 0 approached at 70 deg from east = -78 m (psi = 70 deg,
    # heading into it), the frame cut at r_det = 80 m: the left edge is the cut north of the
    # aircraft, at north + sqrt(r_det^2 - D^2), sliding north as D shrinks
    psi, r_det = D(70.0), 80.0
    tracker = Tracker()
    raw_ranges, reported = [], []
    for k in range(int(3.0 * FPS)):
        t = k / FPS
        n, e = V * math.cos(psi) * t, -78.0 + V * math.sin(psi) * t
        cut_n = n + math.sqrt(r_det**2 - e * e)
        left = _los(n, e, (cut_n, 0.0)) - psi
        ob = tracker.update(t, (_wall_det(left, D(45.0), right_clipped=True),), psi, V)[0]
        reported.append(ob.left_range_m)
        # its line-of-sight rate as a static point's would give a range nearer than r_det ...
        h = 1e-3
        n2, e2 = n + V * math.cos(psi) * h, e + V * math.sin(psi) * h
        rate = (_los(n2, e2, (n2 + math.sqrt(r_det**2 - e2 * e2), 0.0)) - _los(n, e, (cut_n, 0.0))) / h
        est = parallax_range(left, rate, 1e-4, V, MIN_SIN, 0.3)
        if est is not None:
            raw_ranges.append(est.range_m)
    assert raw_ranges and max(raw_ranges) < r_det
    # THEN the tracker never gives it one: its parallax range grows while a static point's
    # would shrink at V cos(eta)
    assert all(r is None for r in reported)


def _cylinder_det(n: float, e: float, psi: float, centre: tuple[float, float], radius: float) -> Detection:
    rho = math.hypot(centre[0] - n, centre[1] - e)
    eta = _los(n, e, centre) - psi
    half = math.asin(radius / rho)
    return Detection(eta - half, eta + half, False, False, ObstacleKind.CYLINDER, 5.0, None)


@pytest.mark.parametrize(("heading_known", "eta_deg"), [(True, 0.0), (True, 35.0), (False, 0.0)])
def test_a_cylinder_is_ranged_by_time_to_contact_and_parallax_without_its_foot(heading_known, eta_deg):
    # GIVEN a cylinder of R = 8 m whose centre starts 150 m away at bearing eta, the
    # aircraft flying north at 15 m/s, no foot in any frame
    radius = 8.0
    centre = (150.0 * math.cos(D(eta_deg)), 150.0 * math.sin(D(eta_deg)))
    tracker = Tracker()
    out = []
    for k in range(int(2.0 * FPS)):
        t = k / FPS
        n = V * t
        ob = tracker.update(t, (_cylinder_det(n, 0.0, 0.0, centre, radius),), 0.0 if heading_known else None, V)[0]
        out.append((t, math.hypot(centre[0] - n, centre[1]) - radius, ob))
    # THEN (head-on: time to contact alone; at 35 deg: parallax too; heading unknown: time
    # to contact, which needs no heading) the nearest-surface range is rho - R within 1 %
    late = [(truth, ob) for t, truth, ob in out if t >= 1.0]
    for truth, ob in late:
        assert ob.range_m is not None and ob.range_m == pytest.approx(truth, rel=0.01)
        assert abs(ob.range_m - truth) <= 2.0 * ob.range_sigma_m
    # AND a cylinder's edges are tangent points, not static: no edge ranges
    assert all(ob.left_range_m is None and ob.right_range_m is None for _, ob in late)


def test_without_the_airspeed_nothing_is_ranged_without_the_foot():
    tracker = Tracker()
    obs = [tracker.update(k / FPS, (_cylinder_det(V * k / FPS, 0.0, 0.0, (150.0, 0.0), 8.0),), 0.0)[0]
           for k in range(60)]
    assert all(ob.range_m is None for ob in obs)


@pytest.mark.parametrize("bad", [math.nan, -1.0, math.inf])
def test_a_bad_airspeed_is_refused(bad):
    with pytest.raises(ValueError, match="airspeed"):
        Tracker().update(0.0, (), 0.0, bad)


def test_the_ranging_settings_are_validated():
    with pytest.raises(ValueError, match="ranging_min_samples"):
        TrackerConfig(ranging_min_samples=2)
    with pytest.raises(ValueError, match="ttc_max_bearing_deg"):
        TrackerConfig(ttc_max_bearing_deg=90.0)


# ----------------------------------------------------------------------------- the flag and the fix


def _wall(**kw) -> ObstacleObservation:
    return ObstacleObservation(1, ObstacleKind.WALL, D(30.0), D(45.0), right_clipped=True, **kw)


def test_a_wall_edge_ranged_nearer_than_r_det_without_a_foot_line_is_a_real_end():
    # GIVEN r_det 80 m, gate 2 sigma, margin 4 m (0.05 r_det)
    def flagged(ob: ObstacleObservation) -> bool:
        return _flag_ranged_ends(ob, 80.0, 2.0, 4.0).left_real_end

    # THEN an edge ranged 70 +- 2 m is an end: parallax measures the inverse range, and its
    # rate 2 sigma slower puts it at 70 / (1 - 4 / 70) = 74.2 m, + 4 < 80
    assert flagged(_wall(left_range_m=70.0, left_range_sigma_m=2.0))
    # AND 73 +- 2 m is not (73 / (1 - 4 / 73) + 4 = 81.2), nor one without a sigma, nor one unranged
    assert not flagged(_wall(left_range_m=73.0, left_range_sigma_m=2.0))
    # AND nor is a range whose 2 sigma exceed it (fig 7 through the textured camera: 24 +- 21 m
    # coasting, the far silhouette of the wall 1500 m off; 24 + 4 + 42 = 70 < 80 called it near)
    assert not flagged(_wall(left_range_m=24.0, left_range_sigma_m=21.0))
    assert not flagged(_wall(left_range_m=60.0))
    assert not flagged(_wall())
    # AND a clipped edge (the image border) never is, whatever its range
    clipped = _flag_ranged_ends(_wall(right_range_m=50.0, right_range_sigma_m=1.0), 80.0, 2.0, 4.0)
    assert not clipped.right_real_end


def test_a_wall_edge_whose_own_foot_is_far_has_no_static_point_range():
    # GIVEN an edge ranged 23.8 +- 3.0 m by parallax, agree at 3 sigma (tracker.range_agree_sigma)
    par = RangeEstimate(23.8, 3.0)
    # WHEN the edge, followed down, meets the ground 928 +- 60 m off (fig 7 over MAVLink: the
    # sine wall's far silhouette sliding along the wall, truth 952 m) THEN it has no range
    assert _standing(par, (928.0, 60.0), 3.0) is None
    # AND nor when the edge ends at the horizon
    assert _standing(par, (math.inf, math.inf), 3.0) is None
    # AND it keeps it where its own foot agrees (a real end stands on it), lies nearer (a
    # ground line continuing the edge), or was not seen (None: clipped, below the view)
    assert _standing(par, (26.0, 0.2), 3.0) == par
    assert _standing(par, (12.0, 0.1), 3.0) == par
    assert _standing(par, None, 3.0) == par


def test_the_brain_takes_the_foot_line_first_then_the_parallax_range():
    # GIVEN a flagged left edge at 30 deg ranged 70 +- 2 m by parallax
    ob = _wall(left_real_end=True, left_range_m=70.0, left_range_sigma_m=2.0)
    # THEN without a foot line the fix is the parallax range with its sigma
    assert real_end_fix(ob, 1) == (70.0, 2.0)
    # AND with a foot line (50 m away, normal at 0 deg, sigma 1 m) the line at 30 deg:
    # 50 / cos 30 m, sigma (r / 50)^2
    footed = _wall(left_real_end=True, left_range_m=70.0, left_range_sigma_m=2.0, foot=Foot(50.0, 1.0, 0.0, 50.0))
    r, sigma = real_end_fix(footed, 1)
    assert r == pytest.approx(50.0 / math.cos(D(30.0))) and sigma == pytest.approx((r / 50.0) ** 2)
    # AND the geometric sensor's exact range (no sigma) comes first
    exact = _wall(left_real_end=True, left_range_m=70.0, foot=Foot(50.0, 1.0, 0.0, 50.0))
    assert real_end_fix(exact, 1) == (70.0, None)
    # AND a non-finite parallax range is no fix
    assert real_end_fix(_wall(left_real_end=True, left_range_m=70.0, left_range_sigma_m=math.inf), 1) is None
