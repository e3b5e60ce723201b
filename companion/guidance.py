"""Bearing-only guidance laws of Sharma, Saunders & Beard: pure functions, no I/O.

Implements eqs (4)-(5) (edge geometry), (14) and (17) (cylinder), (19) and (22)
(wall), ``sat``, the steady orbit radius R sqrt(1 + tan^2 eta_d) and the wall standoff.
Symbols follow the paper: ``eta_hat`` bearing of the guided edge, ``rho_hat`` range to
it, ``eta_d`` desired edge bearing, ``k``, ``beta0``, ``rho_hat_min``, ``epsilon``.

Conventions (companion.messages): bearing positive to the right of the nose, roll
positive right wing down, psi_dot = g/V tan(phi). With these, eq (3) holds as printed.

Side-agnostic form
------------------
The guided edge is the silhouette edge nearer the nose. Obstacle to the right: the
left edge, eta_hat = eta - asin(R/rho), and eta_d > 0; obstacle to the left: the right
edge, eta_hat = eta + asin(R/rho), eta_d < 0. Differentiating (4)-(5) with (2)-(3)
gives eq (6), eta_hat_dot = V/rho_hat sin(eta_hat) - g/V tan(phi), for either edge, so
one law serves both sides: only the sign of eta_d changes.

Wall kinematics, derived in this convention
-------------------------------------------
The paper's wall section mixes signs (eq (12) has +g/V tan(phi) where eq (6) has -;
(19) with V_w = 0 is the negative of (14) although Remark 3.1 says they coincide).
Re-derived here. Let P be a point moving along the wall direction psi_w at speed V_w,
M the aircraft at speed V on heading psi, rho = |P - M| and lambda = psi + eta the
line-of-sight angle, clockwise from north. With n = (-sin lambda, cos lambda) the
unit vector perpendicular to the line of sight (clockwise side),

    lambda_dot = (v_P - v_M) . n / rho
    v_M . n   = V (-cos psi sin lambda + sin psi cos lambda)     = -V sin(eta)
    v_P . n   = V_w sin(psi_w - lambda)                         = -V_w sin(psi - psi_w + eta)

so

    eta_dot = lambda_dot - psi_dot
            = [V sin(eta) - V_w sin(psi - psi_w + eta)] / rho - g/V tan(phi).      (W1)

For the wall the guided point is the virtual obstacle itself (the chord end where the
wall leaves the detection range), so eta_hat = eta and rho_hat = rho, and with eq (8)
V_w = V cos(psi - psi_w). Writing f = [V sin(eta_hat) - V_w sin(psi - psi_w + eta_hat)]
/ rho_hat, (W1) is eta_hat_dot = f - g/V tan(phi); with V_w = 0 it is eq (6) again, so
Remark 3.1 holds in this convention: the cylinder laws are the wall laws with V_w = 0.

* Range and bearing, (14)/(19) corrected: tan(phi) = V/g [f + k (eta_hat - eta_d)]
  gives eta_hat_dot = -k (eta_hat - eta_d), so W = 1/2 (eta_hat - eta_d)^2 has
  W_dot = -k (eta_hat - eta_d)^2.
* Bearing only, (17)/(22): with s = eta_hat - eta_d and
  tan(phi) = V/g [(|V sin eta_hat| + |V_w| |sin(psi - psi_w + eta_hat)|) / rho_hat_min
  + beta0] sat(s / epsilon), for |s| > epsilon and rho_hat >= rho_hat_min,
  s s_dot <= |s| |f| - |s| (|f| rho_hat / rho_hat_min + beta0) <= -beta0 |s|   (eq 23).

The straight-wall equilibrium psi = psi_w, eta_hat = eta_d puts the chord end at range
r_det, so the standoff is r_det |sin eta_d| (:func:`wall_standoff_m`).

Non-finite inputs: every law returns NaN ("no command") if any input is NaN or
infinite; the caller must fall back (the mode manager does). A non-positive rho_hat in
the range laws is taken as 1e-9 m: the command then saturates toward the side that
moves the edge away, which is the limit of the law as rho_hat -> 0+.
"""

from __future__ import annotations

import math

GRAVITY_M_S2 = 9.80665
"""Standard gravity, the g of eq (1)."""

_TINY_RANGE_M = 1e-9
_isfinite = math.isfinite


def sat(x: float) -> float:
    """The unit saturation of eqs (17)/(22): x clipped to [-1, 1]; NaN stays NaN."""
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x  # also returns NaN unchanged: both comparisons are False


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to (-pi, pi]; NaN for a non-finite angle (math.fmod would raise)."""
    if not _isfinite(angle_rad):
        return math.nan
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def wrap_half_pi(angle_rad: float) -> float:
    """A direction taken mod pi, in (-pi/2, pi/2]: of the two senses of a line (a wall's
    direction), the one nearer zero. NaN for a non-finite angle (math.fmod would raise)."""
    if not _isfinite(angle_rad):
        return math.nan
    a = math.fmod(angle_rad, math.pi)
    if a > 0.5 * math.pi:
        a -= math.pi
    elif a <= -0.5 * math.pi:
        a += math.pi
    return a


def cylinder_edge(rho_m: float, eta_rad: float, radius_m: float, side: int) -> tuple[float, float]:
    """Eqs (4)-(5): bearing and range of the guided edge of a cylinder.

    ``side`` = +1 when the obstacle is passed with it on the right (guided edge = left
    edge, eta_hat = eta - asin(R/rho)); -1 for the mirror case. Returns
    ``(eta_hat, rho_hat)``; (NaN, NaN) if the aircraft is inside the cylinder or an
    input is not finite. Any other ``side`` (e.g. 0 from sign(0)) raises ValueError.
    """
    if side not in (1, -1):
        raise ValueError(f"side must be +1 or -1 (which edge is guided), got {side!r}")
    if not (_isfinite(rho_m) and _isfinite(eta_rad) and _isfinite(radius_m)) or rho_m <= radius_m:
        return math.nan, math.nan
    half_width = math.asin(radius_m / rho_m)
    eta_hat = eta_rad - side * half_width
    return eta_hat, rho_m * math.cos(eta_rad - eta_hat)


def orbit_radius_m(radius_m: float, eta_d_rad: float) -> float:
    """Steady orbit radius with the edge held at eta_d: R / cos(eta_d) = R sqrt(1 + tan^2 eta_d)."""
    return radius_m / math.cos(eta_d_rad)


def orbit_roll_rad(radius_m: float, eta_d_rad: float, airspeed_m_s: float) -> float:
    """Roll that holds that orbit: tan(phi) = V^2 / (g r), signed like eta_d."""
    return math.copysign(turn_roll_rad(airspeed_m_s, orbit_radius_m(radius_m, abs(eta_d_rad))), eta_d_rad)


def wall_standoff_m(detection_range_m: float, eta_d_rad: float) -> float:
    """Steady distance to a straight wall: r_det |sin eta_d| (see the module docstring)."""
    return detection_range_m * abs(math.sin(eta_d_rad))


def curved_wall_bound_m(detection_range_m: float, eta_d_rad: float, min_curvature_radius_m: float) -> float:
    """Lower bound on the distance to a wall whose radius of curvature is >= rc everywhere.

    With the chord end P held at (r_det, eta_d) and the heading along the wall's tangent
    at P (the wall law's equilibrium), a straight wall would be r_det |sin eta_d| away,
    its nearest point x = r_det cos(eta_d) behind P along the tangent. A wall of
    curvature <= 1/rc cannot bend toward the aircraft over that distance more than a
    circle of radius rc tangent at P, which departs from the tangent by
    rc - sqrt(rc^2 - x^2). Hence the bound r_det |sin eta_d| - (rc - sqrt(rc^2 - x^2));
    -inf when x >= rc (no bound: the wall may wrap round the aircraft). A straight wall
    (rc = inf) gives the steady standoff itself.
    """
    x = detection_range_m * math.cos(eta_d_rad)
    if x >= min_curvature_radius_m:
        return -math.inf
    rc = min_curvature_radius_m
    sag = 0.0 if math.isinf(rc) else rc - math.sqrt(rc * rc - x * x)
    return wall_standoff_m(detection_range_m, eta_d_rad) - sag


def wall_point_speed_m_s(airspeed_m_s: float, rel_heading_rad: float) -> float:
    """Eq (8): V_w = V cos(psi - psi_w), the speed of the virtual obstacle along the wall.

    NaN for a non-finite relative heading (math.cos would raise on inf), so the wall laws
    then return their documented "no command".
    """
    if not _isfinite(rel_heading_rad):
        return math.nan
    return airspeed_m_s * math.cos(rel_heading_rad)


def edge_drift_rad_s(
    eta_hat: float, rho_hat_m: float, airspeed_m_s: float, wall_speed_m_s: float = 0.0, rel_heading_rad: float = 0.0
) -> float:
    """f = [V sin(eta_hat) - V_w sin(psi - psi_w + eta_hat)] / rho_hat: eta_hat_dot at zero roll, eq (W1)."""
    return (
        airspeed_m_s * math.sin(eta_hat) - wall_speed_m_s * math.sin(rel_heading_rad + eta_hat)
    ) / max(rho_hat_m, _TINY_RANGE_M)


def roll_lyapunov(
    eta_hat: float,
    eta_d: float,
    rho_hat_m: float,
    airspeed_m_s: float,
    k_per_s: float,
    wall_speed_m_s: float = 0.0,
    rel_heading_rad: float = 0.0,
) -> float:
    """Range-and-bearing law: eq (14) for a cylinder (V_w = 0), eq (19) corrected for a wall.

    tan(phi) = V/g [f + k (eta_hat - eta_d)], f from :func:`edge_drift_rad_s`. Returns
    roll in (-pi/2, pi/2), before the autopilot roll limit; NaN on non-finite input.
    """
    if not (
        _isfinite(eta_hat) and _isfinite(eta_d) and _isfinite(rho_hat_m) and _isfinite(airspeed_m_s)
        and _isfinite(k_per_s) and _isfinite(wall_speed_m_s) and _isfinite(rel_heading_rad)
    ):
        return math.nan
    f = edge_drift_rad_s(eta_hat, rho_hat_m, airspeed_m_s, wall_speed_m_s, rel_heading_rad)
    return math.atan(airspeed_m_s / GRAVITY_M_S2 * (f + k_per_s * (eta_hat - eta_d)))


def roll_sliding(
    eta_hat: float,
    eta_d: float,
    airspeed_m_s: float,
    rho_hat_min_m: float,
    beta0_rad_s: float,
    epsilon_rad: float,
    wall_speed_m_s: float = 0.0,
    rel_heading_rad: float = 0.0,
) -> float:
    """Bearing-only sliding-mode law: eq (17) for a cylinder (V_w = 0), eq (22) for a wall.

    tan(phi) = V/g [(|V sin eta_hat| + |V_w| |sin(psi - psi_w + eta_hat)|) / rho_hat_min
    + beta0] sat((eta_hat - eta_d) / epsilon). No range needed. Returns roll in
    (-pi/2, pi/2) before the roll limit; NaN on non-finite input.
    """
    if not (
        _isfinite(eta_hat) and _isfinite(eta_d) and _isfinite(airspeed_m_s) and _isfinite(rho_hat_min_m)
        and _isfinite(beta0_rad_s) and _isfinite(epsilon_rad) and _isfinite(wall_speed_m_s)
        and _isfinite(rel_heading_rad)
    ):
        return math.nan
    bound = (
        abs(airspeed_m_s * math.sin(eta_hat)) + abs(wall_speed_m_s) * abs(math.sin(rel_heading_rad + eta_hat))
    ) / rho_hat_min_m
    return math.atan(airspeed_m_s / GRAVITY_M_S2 * (bound + beta0_rad_s) * sat((eta_hat - eta_d) / epsilon_rad))


def limit_roll(roll_rad: float, roll_limit_rad: float) -> float:
    """Clamp a roll command to +-roll_limit (the autopilot's ROLL_LIMIT_DEG). NaN stays NaN."""
    if roll_rad > roll_limit_rad:
        return roll_limit_rad
    if roll_rad < -roll_limit_rad:
        return -roll_limit_rad
    return roll_rad


def turn_roll_rad(airspeed_m_s: float, radius_m: float) -> float:
    """Roll of a coordinated turn of this radius, atan(V^2 / (g r)) >= 0 (eq (1) with
    psi_dot = V / r): the inverse of :func:`turn_radius_m`, and the feed-forward roll of
    every circle flown (the cylinder orbit, the terminal orbit, the autopilot's loiter)."""
    return math.atan(airspeed_m_s**2 / (GRAVITY_M_S2 * radius_m))


def turn_radius_m(airspeed_m_s: float, roll_rad: float) -> float:
    """Coordinated-turn radius V^2 / (g tan|phi|); inf when wings level."""
    t = math.tan(abs(roll_rad))
    return math.inf if t == 0.0 else airspeed_m_s**2 / (GRAVITY_M_S2 * t)
