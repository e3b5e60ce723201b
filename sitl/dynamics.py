"""Aircraft dynamics: eq (1) of the paper plus the autopilot's inner roll loop.

    north_dot = V cos(psi)
    east_dot  = V sin(psi)
    psi_dot   = g/V tan(phi)                                          (eq 1)
    phi_dot   = clamp((clamp(phi_c, +-phi_max) - phi) / tau, +-p_max) (inner loop)

The roll loop is what a real autopilot adds between the companion's roll command and
the airframe: the command is limited to the roll limit phi_max (ROLL_LIMIT_DEG), the
achieved roll follows it as a first-order lag of time constant tau, and the roll rate
is limited to p_max. Defaults (companion.config.Autopilot): phi_max 45 deg (ArduPlane's
default), tau 0.3 s, p_max 90 deg/s: typical of a small fixed wing under ArduPlane's
roll controller. Airspeed and altitude are held by the autopilot (constant here).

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


@dataclass(frozen=True, slots=True)
class RollLoop:
    """Inner-loop parameters (see module docstring)."""

    airspeed_m_s: float
    roll_limit_rad: float
    roll_time_constant_s: float
    roll_rate_limit_rad_s: float


def _derivatives(loop: RollLoop, heading: float, roll: float, roll_cmd: float) -> tuple[float, float, float, float]:
    v = loop.airspeed_m_s
    roll_rate = (roll_cmd - roll) / loop.roll_time_constant_s
    p_max = loop.roll_rate_limit_rad_s
    if roll_rate > p_max:
        roll_rate = p_max
    elif roll_rate < -p_max:
        roll_rate = -p_max
    return v * math.cos(heading), v * math.sin(heading), GRAVITY_M_S2 / v * math.tan(roll), roll_rate


def step(state: AircraftState, roll_cmd_rad: float, loop: RollLoop, dt_s: float) -> AircraftState:
    """Advance the true state by ``dt_s`` with one RK4 step, holding the roll command.

    A non-finite command is treated as wings level (0): an autopilot never passes NaN
    to its servos.
    """
    lim = loop.roll_limit_rad
    cmd = roll_cmd_rad if math.isfinite(roll_cmd_rad) else 0.0
    cmd = lim if cmd > lim else (-lim if cmd < -lim else cmd)
    psi, phi = state.heading_rad, state.roll_rad
    h = dt_s
    k1 = _derivatives(loop, psi, phi, cmd)
    k2 = _derivatives(loop, psi + 0.5 * h * k1[2], phi + 0.5 * h * k1[3], cmd)
    k3 = _derivatives(loop, psi + 0.5 * h * k2[2], phi + 0.5 * h * k2[3], cmd)
    k4 = _derivatives(loop, psi + h * k3[2], phi + h * k3[3], cmd)
    s = h / 6.0
    roll = phi + s * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
    roll = lim if roll > lim else (-lim if roll < -lim else roll)
    return AircraftState(
        north_m=state.north_m + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        east_m=state.east_m + s * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        heading_rad=wrap_pi(psi + s * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])),
        roll_rad=roll,
    )


# --------------------------------------------------------------------------- longitudinal
#
# Added for the autopilot profiles of sitl.vehicle. The functions above are unchanged:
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
    return LongitudinalState(
        altitude_m=h + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        airspeed_m_s=max(MIN_AIRSPEED_M_S, v + s * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])),
        pitch_rad=theta + s * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
    )
