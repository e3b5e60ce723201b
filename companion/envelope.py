"""The guarantee envelope: when the paper's avoidance guarantee holds for a real aircraft.

The laws guarantee avoidance of an obstacle they can see and turn away from in time.
With a roll limit phi_max the tightest turn has radius r_t = V^2 / (g tan phi_max), and
the inner loop and the sensor add a response delay t_d (straight flight before the
full-rate turn starts), taken conservatively as

    t_d = tau + phi_max / p_max + 1 / f_sensor + 1 / f_control

(roll lag, roll-rate ramp to the limit, one frame and one control period of latency).

Cylinder of radius R, detected dead ahead when its surface enters the detection range
r_det (centre at range r_det + R). After t_d the aircraft turns on a circle of radius
r_t whose centre is r_t abeam; that circle's closest approach to the obstacle centre is
sqrt(D^2 + r_t^2) - r_t for a centre at range D, which exceeds R iff
D > sqrt(R^2 + 2 R r_t). Hence

    r_det_min(cylinder) = sqrt(R^2 + 2 R r_t) - R + V t_d.

Once the guided edge reaches eta_d the law holds it there and, by eq (7), the edge range
settles at rho_hat = R tan(eta_d): the orbit R / cos(eta_d) > R, which the roll limit
must be able to fly: tan(phi_max) >= V^2 cos(eta_d) / (g R).

Wall, approached head-on (the worst case), detected when it enters the detection
range: the aircraft needs r_t of room to turn parallel after t_d, so

    r_det_min(wall) = r_t + V t_d,

and a curved wall can be followed only where its radius of curvature on the aircraft's
side, less the standoff r_det sin(eta_d), is at least r_t (a sine wall's tightest
radius is lambda^2 / (4 pi^2 A), :attr:`companion.config.SineWall.min_curvature_radius_m`).

Wall end. A wall's real end is rounded as a cylinder of radius R_e = r_det |sin
eta_d_wall| cos(eta_d_cyl) centred on it (companion.navigation): its orbit R_e /
cos(eta_d_cyl) is the wall standoff, which the roll limit must fly (as any cylinder's
orbit), and the end is known from when it comes within r_det, its circle's surface then
r_det - R_e away. Met head-on that is the cylinder case with the surface at r_det - R_e:

    r_det >= sqrt(R_e^2 + 2 R_e r_t) + V t_d.

Where the law holds the edge (the bearing-only law, eq (17)/(22))
-----------------------------------------------------------------
Inside its boundary layer the sliding law is proportional: tan(phi) = V/g G(eta_hat)
s / epsilon with s = eta_hat - eta_d and G = (V |sin eta_hat| + |V_w| |sin(psi - psi_w +
eta_hat)|) / rho_hat_min + beta0. So a roll phi is commanded with the edge at the
bearing eta(phi) solving

    V/g G(eta) sat((eta - eta_d) / epsilon) = tan(phi),   eta in [eta_d, pi/2]   (H1)

(the left side grows with eta: one root, by bisection; none when even sat = 1 at
eta = pi/2 cannot command phi: the law's gain cannot fly that roll). The steady orbit
holds the edge at eta(phi_orbit) (a fraction of a degree past eta_d with the paper's
rho_hat_min = 1 m; 4.7 deg with rho_hat_min = 10 m, as flown), and the law commands the
roll limit with the edge at eta(phi_max). A cylinder is held with V_w = 0; a wall is
followed with psi = psi_w, so V_w = V and G = 2 V |sin eta| / rho_hat_min + beta0.
The range-and-bearing law (14)/(19) holds the edge at eta_d exactly, but flies only on
the geometric sensor (the config refuses it with the camera), so the camera checks
below are for the bearing-only law.

(a) The horizon near the guided edge
------------------------------------
The detector measures a vertical edge only where it crosses the horizon
(companion.vision.detector): it needs the horizon in the usable image (``border_px``
inside the border) and edge pixels beyond ``horizon_band_px`` above and below it. In
camera axes (companion.vision.camera_model) a level-frame direction (cos eta, sin eta,
-t) (t = tan(elevation)) seen at roll phi, camera pitch 0, lies at

    u - cx = fx (cos(phi) tan(eta) - sin(phi) t / cos(eta)),
    v - cy = -fy (sin(phi) tan(eta) + cos(phi) t / cos(eta)),

so the horizon point (t = 0) of bearing eta is fy tan(eta) sin(phi) above the centre
for eta and phi of one sign (the orbit banks toward the obstacle, so the guided edge
and the roll always share a sign), and the band crossing adds horizon_band_px
cos(phi) / cos(eta) pixels. With the usable half-height (H - 1)/2 - border_px, the
edge is measurable up to

    tan(eta_vis) = ((H - 1)/2 - border_px - horizon_band_px cos(phi) / cos(eta_vis)) / (fy sin(phi))

or the horizontal border, fx cos(phi) tan(eta) <= (W - 1)/2 - border_px, whichever is
nearer (both found by bisection on the projection, which also takes a camera mount
pitch). A 640 x 480 camera with a 90 deg horizontal FOV (fx = fy = 320 px) at 65.8 deg
of bank sees the horizon to 38.9 deg (border only) and measures an edge to 38.7 deg;
rendered frames agree (edges detected to 38.75 deg, lost from 39.0 deg; 55, 60, 70 deg
of bank likewise within 0.25 deg). The check: at the orbit roll, eta(phi_orbit) <=
eta_vis(phi_orbit) for every cylinder (and at a sine wall's tightest bend for walls);
and the bank phi_h at which eta(phi) reaches eta_vis(phi), the bank where the horizon
leaves the image near the guided edge, is compared with the roll limit, which the law
commands in every capture and chatter.

(b) The capture transient
-------------------------
The edge enters the boundary layer (s = eta_hat - eta_d = -epsilon) with the law
saturated at phi_top = min(phi_max, atan(V/g G(eta_d))), turning away (sign opposite to
eta_d), just after the step into that turn (so the achieved roll is (1 + kappa) phi_top
for an autopilot whose roll overshoots a step by the fraction kappa), the edge moving
outward at omega_0 = f + g/V tan((1 + kappa) phi_top). From there the model is eq (6),
e_dot = f - g/V tan(phi) for the excursion e = s, with f = V |sin eta_d| / rho taken at
the capture range rho = r_det (the edge is captured near where it is first seen: in
figs 4, 5 and the demo at 86-99 m for r_det = 90-100 m; a nearer capture swings
further); the law (17) with V_w = 0 acting on the bearing t_s = 1/(2 f_sensor) + 1/(2
f_control) old (half a frame and half a control period, sampled and held, on average)
plus any link delay; and the autopilot loop phi_dot = clamp((phi_c - phi) / tau,
+-p_max). It is integrated in 1 ms steps. With a high gain the law is a step at s = 0
and, while the rate limit binds (phi_c - phi > p_max tau), phi = -phi_0 + p_max t, so
the overshoot is closed-form:

    e_peak = omega_0 t_s + [f (phi_0 + phi_f) + g/V ln(cos(phi_f) / cos(phi_0))] / p_max,
    tan(phi_f) = V f / g   (where the edge stops).

Flown with a 178 deg FOV so that the edge is never lost: fig 4 13.9 deg past eta_d
(predicted 13.7), 0.71 s beyond the 90 deg camera's half FOV (0.70 s); the demo 14.4
deg (14.1), 0.75 s (0.73 s). Walls: conservative (fig 6 8.0 deg flown, 12.7
predicted), and so are low gains (rho_hat_min 10 m on the steep orbit below: 16.8 deg
flown, 22.5 predicted). The edge stays in view while e < eta_bar - eta_d (half FOV).
The paper configs do not keep it in view (figs 4 and 5 and the demo: about 14 deg past
eta_d against a 10 deg margin, 0.7 s out of view): the brain holds the last command,
which is the one that brings the edge back, for ``navigation.target_lost_s``. The check is
therefore that the time beyond the half FOV stays below navigation.target_lost_s (else the target
is dropped in mid avoidance); the overshoot and that time are reported either way
(:func:`figures`).

(c) The latency budget
----------------------
A delay d of every bearing (link latency plus frame age, both in vehicle time) starts
each reaction d later: the aircraft flies V d into the obstacle, which the
detection-range margin must cover, d <= (r_det - r_det_min) / V for every obstacle;
the companion flies on telemetry up to link.max_telemetry_age_ms and frames up to
link.max_frame_age_ms old, so their sum must be inside that. The same delay adds
omega_0 d to the capture overshoot; the delay at which the edge is out of view for
navigation.target_lost_s is reported as the transient's budget (far below the range margin).
De-rotation: a frame de-rotated with an attitude t away from its capture time is off by
up to p_max t of roll; the detector tolerates link.max_derotation_error_deg, so the
alignment bound link.max_extrapolation_ms must be within that error / p_max.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from companion import guidance as gd
from companion.config import Cylinder, MissionConfig, SineWall
from companion.vision.camera_model import Intrinsics
from companion.vision.detector import DetectionParams

_DETECTOR = DetectionParams()
"""The detector's tuning whose margins the horizon check uses (border_px, horizon_band_px)."""
_TRANSIENT_DT_S = 1e-3
_TRANSIENT_MAX_S = 20.0
_BISECT_STEPS = 60


@dataclass(frozen=True, slots=True)
class Envelope:
    """The vehicle-side figures the envelope is built from."""

    turn_radius_m: float
    response_delay_s: float
    airspeed_m_s: float
    roll_limit_rad: float

    @classmethod
    def from_config(cls, config: MissionConfig) -> Envelope:
        ap, v = config.autopilot, config.vehicle.airspeed_m_s
        delay = (
            ap.roll_effective_lag_s
            + ap.roll_limit_rad / ap.roll_rate_limit_rad_s
            + 1.0 / config.measurement_rate_hz
            + 1.0 / config.guidance.control_rate_hz
        )
        return cls(gd.turn_radius_m(v, ap.roll_limit_rad), delay, v, ap.roll_limit_rad)

    def min_detection_range_cylinder_m(self, radius_m: float) -> float:
        r, rt = radius_m, self.turn_radius_m
        return math.sqrt(r * r + 2.0 * r * rt) - r + self.airspeed_m_s * self.response_delay_s

    def min_detection_range_wall_m(self) -> float:
        return self.turn_radius_m + self.airspeed_m_s * self.response_delay_s

    def min_detection_range_wall_end_m(self, end_radius_m: float) -> float:
        """r_det that rounds a wall end met head-on: its circle R_e seen at r_det - R_e."""
        return self.min_detection_range_cylinder_m(end_radius_m) + end_radius_m

    def orbit_flyable(self, radius_m: float, eta_d_rad: float) -> bool:
        """Is the roll that holds the orbit R / cos(eta_d) within the roll limit?"""
        return abs(gd.orbit_roll_rad(radius_m, eta_d_rad, self.airspeed_m_s)) <= self.roll_limit_rad


# --------------------------------------------------------------------------- (H1)


@dataclass(frozen=True, slots=True)
class SlidingLaw:
    """The bearing-only law's constants for one obstacle kind (module docstring, (H1))."""

    airspeed_m_s: float
    eta_d_rad: float
    """|eta_d|."""
    epsilon_rad: float
    rho_hat_min_m: float
    beta0_rad_s: float
    wall: bool
    """Following a wall (V_w = V, psi = psi_w) rather than holding a cylinder (V_w = 0)."""

    @classmethod
    def from_config(cls, config: MissionConfig, wall: bool) -> SlidingLaw:
        g = config.guidance
        return cls(config.vehicle.airspeed_m_s, g.eta_d_wall_rad if wall else g.eta_d_cylinder_rad,
                   g.epsilon_wall_rad if wall else g.epsilon_cylinder_rad, g.rho_hat_min_m, g.beta0_rad_s, wall)

    def gain_rad_s(self, eta_rad: float, wall_speed: bool | None = None) -> float:
        """G(eta) of (H1); ``wall_speed`` False drops the V_w term (a wall met head-on)."""
        v = self.airspeed_m_s
        terms = 2.0 if (self.wall if wall_speed is None else wall_speed) else 1.0
        return terms * v * abs(math.sin(eta_rad)) / self.rho_hat_min_m + self.beta0_rad_s

    def tan_roll(self, eta_rad: float) -> float:
        """tan of the roll commanded with the edge at eta (>= eta_d), inside or past the layer."""
        return self.airspeed_m_s / gd.GRAVITY_M_S2 * self.gain_rad_s(eta_rad) * gd.sat(
            (eta_rad - self.eta_d_rad) / self.epsilon_rad)

    def held_bearing_rad(self, roll_rad: float) -> float:
        """(H1): the edge bearing at which the law commands |roll|; NaN if it never does."""
        target = math.tan(abs(roll_rad))
        lo, hi = self.eta_d_rad, 0.5 * math.pi
        if self.tan_roll(hi) < target:
            return math.nan
        for _ in range(_BISECT_STEPS):
            mid = 0.5 * (lo + hi)
            if self.tan_roll(mid) < target:
                lo = mid
            else:
                hi = mid
        return hi


# --------------------------------------------------------------------------- (a)


def _camera_pixel(k: Intrinsics, eta: float, tan_el: float, roll: float, mount_pitch: float):
    """(u, v) of the level direction (cos eta, sin eta, -tan_el) at this roll (aircraft
    pitch 0) for a camera pitched up by ``mount_pitch`` on the body; None behind it."""
    lx, ly, lz = math.cos(eta), math.sin(eta), -tan_el
    cr, sr = math.cos(roll), math.sin(roll)
    bx, by, bz = lx, cr * ly + sr * lz, -sr * ly + cr * lz  # R_x(phi): level -> body
    cp, sp = math.cos(mount_pitch), math.sin(mount_pitch)
    fwd, down = cp * bx - sp * bz, sp * bx + cp * bz  # the camera's axis tilted up by the mount
    if fwd <= 0.0:
        return None
    return k.fx * by / fwd + k.cx, k.fy * down / fwd + k.cy


def edge_in_view(k: Intrinsics, eta_rad: float, roll_rad: float, mount_pitch_rad: float = 0.0,
                 params: DetectionParams = _DETECTOR) -> bool:
    """Would the detector measure a vertical edge at bearing eta, banked at roll? Its
    horizon point and its pixels beyond the horizon band on both sides must lie in the
    usable image (module docstring, (a)); undistorted pinhole."""
    b = params.border_px
    band = (params.horizon_band_px + 1e-6) / k.fx  # the detector's band, in tan(elevation)
    for t in (0.0, band, -band):
        px = _camera_pixel(k, eta_rad, t, roll_rad, mount_pitch_rad)
        if px is None or not (b <= px[0] <= k.width_px - 1 - b and b <= px[1] <= k.height_px - 1 - b):
            return False
    return True


def horizon_limit_rad(k: Intrinsics, roll_rad: float, mount_pitch_rad: float = 0.0,
                      params: DetectionParams = _DETECTOR) -> float:
    """eta_vis: the largest bearing (same sign as the roll; returned >= 0) at which the
    detector measures an edge through the horizon at this bank; 0 if none."""
    roll = abs(roll_rad)
    if not edge_in_view(k, 0.0, roll, mount_pitch_rad, params):
        return 0.0
    lo, hi = 0.0, 0.5 * math.pi - 1e-9
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        if edge_in_view(k, mid, roll, mount_pitch_rad, params):
            lo = mid
        else:
            hi = mid
    return lo


def horizon_bank_limit_rad(k: Intrinsics, law: SlidingLaw, roll_limit_rad: float,
                           mount_pitch_rad: float = 0.0) -> float:
    """phi_h: the bank above which the horizon leaves the image near the guided edge held
    by the law ((H1) vs eta_vis), searched up to the roll limit (returned if never)."""

    def seen(roll: float) -> bool:
        eta = law.held_bearing_rad(roll)
        return math.isfinite(eta) and eta <= horizon_limit_rad(k, roll, mount_pitch_rad)

    step = math.radians(0.5)
    roll = 0.0
    while roll < roll_limit_rad:
        nxt = min(roll + step, roll_limit_rad)
        if not seen(nxt):
            lo, hi = roll, nxt
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if seen(mid) else (lo, mid)
            return lo
        roll = nxt
    return roll_limit_rad


# --------------------------------------------------------------------------- (b)


@dataclass(frozen=True, slots=True)
class Transient:
    """The capture transient of the guided edge (module docstring, (b))."""

    overshoot_rad: float
    """e_peak: how far past eta_d the edge swings."""
    out_of_view_s: float
    """How long it stays beyond the half field of view."""
    edge_rate_rad_s: float
    """omega_0, the edge's rate at capture."""


def roll_response(config: MissionConfig) -> tuple[float, float]:
    """(lag tau, overshoot fraction kappa) of the autopilot's roll loop, for (b)."""
    ap = config.autopilot
    return ap.roll_effective_lag_s, ap.roll_overshoot_fraction


def capture_transient(law: SlidingLaw, roll_limit_rad: float, lag_s: float, overshoot_fraction: float,
                      roll_rate_limit_rad_s: float, delay_s: float, capture_range_m: float,
                      margin_rad: float) -> Transient:
    """Integrate the capture model of the module docstring, (b), in steps of 1 ms: the
    edge excursion e = eta_hat - eta_d from the boundary layer's entry (e = -epsilon)
    until it is on its way back after its peak (or 20 s)."""
    v, c = law.airspeed_m_s, gd.GRAVITY_M_S2 / law.airspeed_m_s
    phi_top = min(roll_limit_rad, math.atan(law.gain_rad_s(law.eta_d_rad, wall_speed=False) / c))
    f = v * abs(math.sin(law.eta_d_rad)) / capture_range_m
    phi = -min((1.0 + overshoot_fraction) * phi_top, math.radians(89.0))
    omega0 = f - c * math.tan(phi)
    dt = _TRANSIENT_DT_S
    lag_steps = max(0, int(round(delay_s / dt)))
    e = -law.epsilon_rad
    # e(t - delay) ... e(t): before the entry the edge came in at omega_0
    history = deque((e - omega0 * dt * (lag_steps - i) for i in range(lag_steps + 1)), maxlen=lag_steps + 1)
    peak, out, t = e, 0.0, 0.0
    while t < _TRANSIENT_MAX_S:
        seen = history[0]
        sign = 1.0 if seen >= 0.0 else -1.0
        # The law (eq (17) with V_w = 0 at capture) on the delayed bearing, then the roll limit.
        cmd = sign * min(roll_limit_rad, math.atan(
            law.gain_rad_s(law.eta_d_rad + seen, wall_speed=False) / c * abs(gd.sat(seen / law.epsilon_rad))))
        rate = max(-roll_rate_limit_rad_s, min(roll_rate_limit_rad_s, (cmd - phi) / lag_s))
        e += (f - c * math.tan(phi + 0.5 * rate * dt)) * dt  # eq (6), midpoint in the roll
        phi += rate * dt
        t += dt
        history.append(e)
        peak = max(peak, e)
        if e > margin_rad:
            out += dt
        if peak > 0.0 and e < 0.5 * min(peak, margin_rad):
            break  # on its way back: neither the peak nor the time out of view can grow
    return Transient(peak, out, omega0)


def transient_for(config: MissionConfig, wall: bool, extra_delay_s: float = 0.0) -> Transient:
    ap = config.autopilot
    lag, kappa = roll_response(config)
    law = SlidingLaw.from_config(config, wall)
    delay = 0.5 / config.measurement_rate_hz + 0.5 / config.guidance.control_rate_hz + extra_delay_s
    return capture_transient(law, ap.roll_limit_rad, lag, kappa, ap.roll_rate_limit_rad_s, delay,
                             config.sensor.detection_range_m, config.sensor.fov_half_rad - law.eta_d_rad)


def transient_delay_budget_s(config: MissionConfig, wall: bool) -> float:
    """(c): the extra delay at which the capture keeps the edge out of view navigation.target_lost_s."""
    lost_s = config.navigation.target_lost_s
    if transient_for(config, wall).out_of_view_s >= lost_s:
        return 0.0
    lo, hi = 0.0, 2.0
    if transient_for(config, wall, hi).out_of_view_s < lost_s:
        return hi
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if transient_for(config, wall, mid).out_of_view_s < lost_s else (lo, mid)
    return lo


# --------------------------------------------------------------------------- figures and checks


def _camera(config: MissionConfig) -> Intrinsics:
    return Intrinsics.from_config(config.camera, config.sensor)


def _mount_pitch_rad(config: MissionConfig) -> float:
    return 0.0  # -> config.camera.mount_pitch_rad once the camera has a mount pitch


def _hold_rolls(config: MissionConfig) -> list[tuple[str, bool, float]]:
    """(name, is_wall, steady roll) for each obstacle: a cylinder's orbit roll, a wall's
    roll at its tightest bend (0 for a straight wall)."""
    v, eta_d_wall = config.vehicle.airspeed_m_s, config.guidance.eta_d_wall_rad
    out = []
    for i, ob in enumerate(config.world.obstacles):
        name = f"world.obstacles[{i}] ({ob.type})"
        if isinstance(ob, Cylinder):
            out.append((name, False, abs(gd.orbit_roll_rad(ob.radius_m, config.guidance.eta_d_cylinder_rad, v))))
        elif isinstance(ob, SineWall) and ob.amplitude_m > 0.0:
            room = ob.min_curvature_radius_m - gd.wall_standoff_m(config.sensor.detection_range_m, eta_d_wall)
            out.append((name, True, gd.turn_roll_rad(v, room) if room > 0.0 else 0.5 * math.pi))
        else:
            out.append((name, True, 0.0))
    return out


def figures(config: MissionConfig) -> dict:
    """The envelope's numbers for this config (degrees, metres, milliseconds, seconds),
    for the README and for users: what each check compares."""
    env = Envelope.from_config(config)
    v, r_det = config.vehicle.airspeed_m_s, config.sensor.detection_range_m
    margins = []
    for ob in config.world.obstacles:
        needed = (env.min_detection_range_cylinder_m(ob.radius_m) if isinstance(ob, Cylinder)
                  else env.min_detection_range_wall_m())
        margins.append((r_det - needed) / v)
    out: dict = {
        "range_delay_budget_ms": round(1000.0 * min(margins), 1) if margins else None,
        "accepted_delay_ms": config.link.max_telemetry_age_ms + config.link.max_frame_age_ms,
        "derotation_alignment_budget_ms": round(
            1000.0 * config.link.max_derotation_error_rad / config.autopilot.roll_rate_limit_rad_s, 1),
    }
    if config.guidance.law != "sliding":
        return out
    k, pitch = _camera(config), _mount_pitch_rad(config)
    kinds = sorted({wall for _, wall, _ in _hold_rolls(config)})
    for wall in kinds:
        key = "wall" if wall else "cylinder"
        law = SlidingLaw.from_config(config, wall)
        tr = transient_for(config, wall)
        out[key] = {
            "horizon_bank_limit_deg": round(math.degrees(
                horizon_bank_limit_rad(k, law, math.radians(89.0), pitch)), 1),
            "horizon_at_roll_limit_deg": round(math.degrees(
                horizon_limit_rad(k, config.autopilot.roll_limit_rad, pitch)), 1),
            "capture_overshoot_deg": round(math.degrees(tr.overshoot_rad), 1),
            "fov_margin_deg": round(math.degrees(config.sensor.fov_half_rad - law.eta_d_rad), 1),
            "capture_out_of_view_s": round(tr.out_of_view_s, 2),
            "transient_delay_budget_ms": round(1000.0 * transient_delay_budget_s(config, wall), 0),
        }
    return out


def check(config: MissionConfig) -> list[str]:
    """Warnings, one per obstacle or setting outside the envelope (empty when all are inside)."""
    env = Envelope.from_config(config)
    r_det = config.sensor.detection_range_m
    eta_d_cyl, eta_d_wall = config.guidance.eta_d_cylinder_rad, config.guidance.eta_d_wall_rad
    warnings: list[str] = []
    wall_needed = env.min_detection_range_wall_m()
    margins_s: list[float] = []
    for i, ob in enumerate(config.world.obstacles):
        name = f"world.obstacles[{i}] ({ob.type})"
        if isinstance(ob, Cylinder):
            needed = env.min_detection_range_cylinder_m(ob.radius_m)
            margins_s.append((r_det - needed) / env.airspeed_m_s)
            if r_det < needed:
                warnings.append(
                    f"{name}: detection range {r_det:.1f} m is below the {needed:.1f} m that guarantees "
                    f"avoiding a {ob.radius_m:g} m cylinder (turn radius {env.turn_radius_m:.1f} m, "
                    f"response delay {env.response_delay_s:.2f} s)"
                )
            if not env.orbit_flyable(ob.radius_m, eta_d_cyl):
                warnings.append(
                    f"{name}: the orbit R/cos(eta_d) = {gd.orbit_radius_m(ob.radius_m, eta_d_cyl):.1f} m is "
                    f"tighter than the {env.turn_radius_m:.1f} m turn radius at the roll limit"
                )
            continue
        margins_s.append((r_det - wall_needed) / env.airspeed_m_s)
        if r_det < wall_needed:
            warnings.append(
                f"{name}: detection range {r_det:.1f} m is below the {wall_needed:.1f} m needed to turn "
                f"parallel to a wall met head-on"
            )
        end_radius = gd.wall_standoff_m(r_det, eta_d_wall) * math.cos(eta_d_cyl)
        end_needed = env.min_detection_range_wall_end_m(end_radius)
        if r_det < end_needed:
            warnings.append(
                f"{name}: detection range {r_det:.1f} m is below the {end_needed:.1f} m that guarantees "
                f"rounding the wall's end (as a {end_radius:.1f} m circle: turn radius "
                f"{env.turn_radius_m:.1f} m, response delay {env.response_delay_s:.2f} s)"
            )
        if not env.orbit_flyable(end_radius, eta_d_cyl):
            warnings.append(
                f"{name}: the orbit that rounds the wall's end at the standoff "
                f"{gd.wall_standoff_m(r_det, eta_d_wall):.1f} m is tighter than the {env.turn_radius_m:.1f} m "
                "turn radius at the roll limit"
            )
        if isinstance(ob, SineWall) and ob.amplitude_m > 0.0:
            tightest = ob.min_curvature_radius_m
            room = tightest - gd.wall_standoff_m(r_det, eta_d_wall)
            if room < env.turn_radius_m:
                warnings.append(
                    f"{name}: the wall's tightest bend ({tightest:.1f} m radius) less the standoff leaves "
                    f"{room:.1f} m, below the {env.turn_radius_m:.1f} m turn radius"
                )
    if config.guidance.law == "sliding":
        warnings += _camera_warnings(config, env)
    warnings += _latency_warnings(config, margins_s)
    return warnings


def _camera_warnings(config: MissionConfig, env: Envelope) -> list[str]:
    """(a) and (b): the horizon near the held edge, and the capture transient."""
    k, pitch = _camera(config), _mount_pitch_rad(config)
    cam = (f"{k.width_px}x{k.height_px} camera, {config.sensor.fov_deg:g} deg horizontal / "
           f"{math.degrees(2.0 * math.atan(0.5 * k.height_px / k.fy)):.1f} deg vertical FOV")
    out: list[str] = []
    laws = {wall: SlidingLaw.from_config(config, wall) for wall in (False, True)}
    for name, wall, roll in _hold_rolls(config):
        if roll > env.roll_limit_rad:
            continue  # already reported: the hold is not flyable at all
        law = laws[wall]
        held = law.held_bearing_rad(roll)
        if not math.isfinite(held):
            out.append(
                f"{name}: the bearing-only law cannot command the {math.degrees(roll):.1f} deg roll that holds it "
                f"(gain rho_hat_min {law.rho_hat_min_m:g} m, beta0 {law.beta0_rad_s:g} rad/s is too low)")
            continue
        seen = horizon_limit_rad(k, roll, pitch)
        if held > seen:
            out.append(
                f"{name}: at its {math.degrees(roll):.1f} deg holding roll the horizon is measurable only to "
                f"+-{math.degrees(seen):.1f} deg ({cam}), but the law holds the guided edge at "
                f"{math.degrees(held):.1f} deg (eta_d {math.degrees(law.eta_d_rad):g} deg): the detector loses it")
    present = {wall for _, wall, _ in _hold_rolls(config)}
    for wall in sorted(present):
        law, kind = laws[wall], ("wall" if wall else "cylinder")
        bank = horizon_bank_limit_rad(k, law, env.roll_limit_rad, pitch)
        if bank < env.roll_limit_rad:
            out.append(
                f"guidance ({kind}s): above {math.degrees(bank):.1f} deg of bank the horizon leaves the image near "
                f"the guided edge ({cam}: measurable to +-{math.degrees(horizon_limit_rad(k, bank, pitch)):.1f} deg), "
                f"but the roll limit is {math.degrees(env.roll_limit_rad):g} deg and the law commands it")
        tr = transient_for(config, wall)
        margin = config.sensor.fov_half_rad - law.eta_d_rad
        if tr.out_of_view_s >= config.navigation.target_lost_s:
            out.append(
                f"guidance ({kind}s): capturing the edge, it swings {math.degrees(tr.overshoot_rad):.1f} deg past "
                f"eta_d (roll lag, rate limit and the law's gain), beyond the {math.degrees(margin):.1f} deg to the "
                f"edge of the field of view for {tr.out_of_view_s:.2f} s: longer than the "
                f"{config.navigation.target_lost_s:g} s after which an unseen target is dropped "
                "(the brain dead-reckons the edge meanwhile, so this is conservative)")
    return out


def _latency_warnings(config: MissionConfig, margins_s: list[float]) -> list[str]:
    """(c): the delay the detection-range margin covers, and the de-rotation alignment."""
    link, out = config.link, []
    accepted_ms = link.max_telemetry_age_ms + link.max_frame_age_ms
    if margins_s and 0.0 <= min(margins_s) < accepted_ms / 1000.0:
        out.append(
            f"link: the companion flies on telemetry up to {link.max_telemetry_age_ms:g} ms and frames up to "
            f"{link.max_frame_age_ms:g} ms old ({accepted_ms:g} ms in all), but the detection-range margin "
            f"covers only {1000.0 * min(margins_s):.0f} ms of delay")
    align_ms = 1000.0 * link.max_derotation_error_rad / config.autopilot.roll_rate_limit_rad_s
    if link.max_extrapolation_ms > align_ms:
        out.append(
            f"link: max_extrapolation_ms {link.max_extrapolation_ms:g} ms at the "
            f"{config.autopilot.roll_rate_limit_deg_s:g} deg/s roll rate limit de-rotates frames with up to "
            f"{link.max_extrapolation_ms / 1000.0 * config.autopilot.roll_rate_limit_deg_s:.2f} deg of roll error, "
            f"beyond the {link.max_derotation_error_deg:g} deg the detector tolerates ({align_ms:.1f} ms)")
    return out
