"""Aircraft dynamics: eq (1) of the paper plus the autopilot's inner roll loop.

    north_dot = V cos(psi)
    east_dot  = V sin(psi)
    psi_dot   = g/V tan(phi)                                          (eq 1)

and one of two roll loops between the companion's roll command phi_c and the achieved
roll phi (``RollLoop.second_order``), both with the command limited to the roll limit
phi_max (ROLL_LIMIT_DEG), the roll rate limited to p_max and the achieved roll kept
within +-phi_max:

    first order:   phi_dot  = clamp((clamp(phi_c, +-phi_max) - phi) / tau, +-p_max)
    second order:  phi_ddot = omega_n^2 (clamp(phi_c, +-phi_max) - phi) - 2 zeta omega_n phi_dot,
                   |phi_dot| <= p_max (the rate state saturates: no acceleration past it)

The first order follows a ramp tau late and never overshoots a step. The second order
(natural frequency omega_n, damping ratio zeta < 1) follows a ramp 2 zeta / omega_n
late (its first-order equivalent lag) and overshoots a step by
exp(-pi zeta / sqrt(1 - zeta^2)) of the step, as a real autopilot's roll controller on
a real airframe does (issue 7 measured ArduPlane about 0.6-0.7 s late with ~5 deg of
overshoot; see companion.config.Autopilot for the preset). With either loop the roll
never exceeds phi_max: a command at the limit settles there without overshoot.
Defaults (companion.config.Autopilot): phi_max 45 deg (ArduPlane's default), first
order with tau 0.3 s, p_max 90 deg/s: typical of a small fixed wing. Airspeed and
altitude are held by the autopilot (constant here).

The state carries the roll rate (the second order integrates it; the first order
reports its value at the end of the step), so telemetry can report instantaneous body
rates (companion.attitude) as a gyro does.

Integration is fixed-step RK4 on plain floats (no numpy: at this size it is slower).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.guidance import GRAVITY_M_S2, wrap_pi


@dataclass(frozen=True, slots=True)
class AircraftState:
    """True state of the simulated aircraft."""

    north_m: float
    east_m: float
    heading_rad: float
    roll_rad: float
    roll_rate_rad_s: float = 0.0
    """phi_dot: the second-order loop's rate state; the first order's rate at the end of the step."""


@dataclass(frozen=True, slots=True)
class RollLoop:
    """Inner-loop parameters (see module docstring)."""

    airspeed_m_s: float
    roll_limit_rad: float
    roll_time_constant_s: float
    """tau of the first-order loop."""
    roll_rate_limit_rad_s: float
    second_order: bool = False
    """False: the first-order loop (tau); True: the second-order loop (omega_n, zeta)."""
    natural_frequency_rad_s: float = 1.0
    """omega_n of the second-order loop."""
    damping_ratio: float = 1.0
    """zeta of the second-order loop."""


def turn_rate_rad_s(airspeed_m_s: float, roll_rad: float) -> float:
    """psi_dot = g/V tan(phi), eq (1): the coordinated turn at this bank."""
    return GRAVITY_M_S2 / airspeed_m_s * math.tan(roll_rad)


def _clamp(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


def _first_order_rate(loop: RollLoop, roll: float, roll_cmd: float) -> float:
    return _clamp((roll_cmd - roll) / loop.roll_time_constant_s, loop.roll_rate_limit_rad_s)


def _second_order_accel(loop: RollLoop, roll: float, rate: float, roll_cmd: float) -> float:
    wn = loop.natural_frequency_rad_s
    accel = wn * (wn * (roll_cmd - roll) - 2.0 * loop.damping_ratio * rate)
    p_max = loop.roll_rate_limit_rad_s
    if (rate >= p_max and accel > 0.0) or (rate <= -p_max and accel < 0.0):
        return 0.0  # the rate limit: no acceleration past it
    return accel


def step(state: AircraftState, roll_cmd_rad: float, loop: RollLoop, dt_s: float) -> AircraftState:
    """Advance the true state by ``dt_s`` with one RK4 step, holding the roll command.

    A non-finite command is treated as wings level (0): an autopilot never passes NaN
    to its servos.
    """
    lim, p_max = loop.roll_limit_rad, loop.roll_rate_limit_rad_s
    cmd = _clamp(roll_cmd_rad if math.isfinite(roll_cmd_rad) else 0.0, lim)
    psi, phi, v = state.heading_rad, state.roll_rad, loop.airspeed_m_s
    h = dt_s
    if loop.second_order:
        # stages: (phi, p) -> (phi_dot, p_dot) with phi_dot = clamp(p, +-p_max)
        p1 = _clamp(state.roll_rate_rad_s, p_max)
        a1 = _second_order_accel(loop, phi, p1, cmd)
        p2 = _clamp(p1 + 0.5 * h * a1, p_max)
        a2 = _second_order_accel(loop, phi + 0.5 * h * p1, p2, cmd)
        p3 = _clamp(p1 + 0.5 * h * a2, p_max)
        a3 = _second_order_accel(loop, phi + 0.5 * h * p2, p3, cmd)
        p4 = _clamp(p1 + h * a3, p_max)
        a4 = _second_order_accel(loop, phi + h * p3, p4, cmd)
        rate = _clamp(p1 + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4), p_max)
    else:
        p1 = _first_order_rate(loop, phi, cmd)
        p2 = _first_order_rate(loop, phi + 0.5 * h * p1, cmd)
        p3 = _first_order_rate(loop, phi + 0.5 * h * p2, cmd)
        p4 = _first_order_rate(loop, phi + h * p3, cmd)
        rate = 0.0  # set below, at the new roll
    # eq (1) (turn_rate_rad_s, inlined in this hot loop): psi_dot depends on the roll
    # only, north/east on the heading
    g_v = GRAVITY_M_S2 / v
    r1 = g_v * math.tan(phi)
    r2 = g_v * math.tan(phi + 0.5 * h * p1)
    r3 = g_v * math.tan(phi + 0.5 * h * p2)
    r4 = g_v * math.tan(phi + h * p3)
    psi2, psi3, psi4 = psi + 0.5 * h * r1, psi + 0.5 * h * r2, psi + h * r3
    s = h / 6.0
    roll = phi + s * (p1 + 2.0 * p2 + 2.0 * p3 + p4)
    if roll > lim or roll < -lim:  # the roll limit bounds the achieved roll too
        roll = _clamp(roll, lim)
        if roll * rate > 0.0:
            rate = 0.0
    if not loop.second_order:
        rate = _first_order_rate(loop, roll, cmd)
    north = math.cos(psi) + 2.0 * math.cos(psi2) + 2.0 * math.cos(psi3) + math.cos(psi4)
    east = math.sin(psi) + 2.0 * math.sin(psi2) + 2.0 * math.sin(psi3) + math.sin(psi4)
    return AircraftState(
        north_m=state.north_m + s * v * north,
        east_m=state.east_m + s * v * east,
        heading_rad=wrap_pi(psi + s * (r1 + 2.0 * r2 + 2.0 * r3 + r4)),
        roll_rad=roll,
        roll_rate_rad_s=rate,
    )


# --------------------------------------------------------------------------- longitudinal
#
# Added for the autopilot profiles of sitl.autopilot. The functions above are unchanged:
# the in-process loop flies them with airspeed and altitude held constant, which is
# what an autopilot's own altitude/airspeed hold gives at trim (ArduPlane's TECS).
# When something commands pitch and thrust instead (PX4 OFFBOARD attitude targets,
# or ArduPlane GUIDED with the pitch or throttle bits of SET_ATTITUDE_TARGET clear),
# the vehicle integrates this point-mass model alongside and passes the current
# airspeed to the roll loop (psi_dot = g/V tan(phi) with the V it actually has):
#
#     theta_dot = (clamp(theta_c, +-theta_max) - theta) / tau_theta   inner pitch loop
#     h_dot     = V sin(theta)                                         gamma = theta
#     V_dot     = a_T (delta - delta_trim (V / V_trim)^2) - g sin(theta)
#
# Flight-path angle equals pitch (the trim angle of attack is absorbed), drag is
# quadratic in V and sized so that delta_trim holds V_trim level, and the horizontal
# kinematics keep eq (1) with V (the cos(theta) < 1 of a climb is neglected, like
# eq (1) itself does). V is kept >= MIN_AIRSPEED_M_S: no stall model.


MIN_AIRSPEED_M_S = 1.0
"""Floor on the modelled airspeed, so that g/V stays finite (there is no stall model)."""


@dataclass(frozen=True, slots=True)
class LongitudinalState:
    """True altitude, airspeed and pitch of the simulated aircraft."""

    altitude_m: float
    """Height above home, positive up."""
    airspeed_m_s: float
    pitch_rad: float
    pitch_rate_rad_s: float = 0.0
    """theta_dot at the end of the last step (the inner pitch loop's rate)."""


@dataclass(frozen=True, slots=True)
class Airframe:
    """Longitudinal parameters of the model above."""

    trim_airspeed_m_s: float
    """V_trim: level flight at trim throttle settles here."""
    trim_throttle: float = 0.5
    """delta_trim, in (0, 1]."""
    full_throttle_accel_m_s2: float = 4.0
    """a_T: along-path acceleration of full throttle at V_trim, m/s^2."""
    pitch_time_constant_s: float = 0.4
    """tau_theta: lag of achieved pitch behind commanded pitch."""
    pitch_limit_rad: float = math.radians(25.0)
    """theta_max, symmetric."""


def _longitudinal_derivatives(frame: Airframe, v: float, theta: float, theta_cmd: float, throttle: float):
    sin_t = math.sin(theta)
    drag = frame.trim_throttle * (v / frame.trim_airspeed_m_s) ** 2
    return (
        v * sin_t,
        frame.full_throttle_accel_m_s2 * (throttle - drag) - GRAVITY_M_S2 * sin_t,
        (theta_cmd - theta) / frame.pitch_time_constant_s,
    )


def step_longitudinal(
    state: LongitudinalState, pitch_cmd_rad: float, throttle: float, frame: Airframe, dt_s: float
) -> LongitudinalState:
    """Advance altitude, airspeed and pitch by ``dt_s`` (RK4), holding the commands.

    Non-finite commands are treated as level pitch and trim throttle; the pitch command
    is clamped to the pitch limit and the throttle to [0, 1], as an autopilot would.
    """
    lim = frame.pitch_limit_rad
    cmd = pitch_cmd_rad if math.isfinite(pitch_cmd_rad) else 0.0
    cmd = lim if cmd > lim else (-lim if cmd < -lim else cmd)
    thr = throttle if math.isfinite(throttle) else frame.trim_throttle
    thr = 1.0 if thr > 1.0 else (0.0 if thr < 0.0 else thr)
    h, v, theta = state.altitude_m, state.airspeed_m_s, state.pitch_rad
    k1 = _longitudinal_derivatives(frame, v, theta, cmd, thr)
    k2 = _longitudinal_derivatives(frame, v + 0.5 * dt_s * k1[1], theta + 0.5 * dt_s * k1[2], cmd, thr)
    k3 = _longitudinal_derivatives(frame, v + 0.5 * dt_s * k2[1], theta + 0.5 * dt_s * k2[2], cmd, thr)
    k4 = _longitudinal_derivatives(frame, v + dt_s * k3[1], theta + dt_s * k3[2], cmd, thr)
    s = dt_s / 6.0
    pitch = theta + s * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    return LongitudinalState(
        altitude_m=h + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        airspeed_m_s=max(MIN_AIRSPEED_M_S, v + s * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])),
        pitch_rad=pitch,
        pitch_rate_rad_s=(cmd - pitch) / frame.pitch_time_constant_s,
    )
