"""Altitude and airspeed hold through pitch and thrust: a total-energy-style P law.

The paper's guidance commands roll only; altitude and airspeed must be held by
someone. ArduPlane holds them itself (its TECS), so against it the companion sends
roll-only targets. PX4's fixed-wing OFFBOARD attitude mode has no such hold: the
companion must send pitch and thrust with the roll (DESIGN.md, MAVLink). This is that
hold, and the simulated autopilot's own hold as well (one law, two users).

Model it is designed against (sitl.dynamics, longitudinal part): flight-path angle
equal to pitch, gamma = theta, and

    h_dot = V sin(theta)
    V_dot = a_T (delta - delta_trim (V / V_trim)^2) - g sin(theta)

with thrust acceleration a_T at full throttle and delta the throttle in [0, 1]. The law:

    h_dot_c = clamp(k_h (h_ref - h), +-h_dot_max)            climb-rate demand
    theta_c = clamp(asin(h_dot_c / V), +-theta_max)            gamma = theta
    delta_c = clamp(delta_trim + k_V (V_ref - V) + (g / a_T) sin(theta_c), 0, 1)

The last term feeds forward the gravity component along the path, so that with the
pitch settled V_dot = a_T k_V (V_ref - V) near V_trim: airspeed converges with time
constant 1 / (a_T k_V) and altitude with time constant 1 / k_h (inside the clamps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.guidance import GRAVITY_M_S2


@dataclass(frozen=True, slots=True)
class HoldGains:
    """Gains and limits of the hold (see the module docstring for the symbols). The
    companion's come from the config's ``altitude_hold`` section; these defaults are the
    simulated autopilot's own hold (sitl.autopilot)."""

    altitude_gain_per_s: float = 0.3
    """k_h: climb-rate demand per metre of altitude error, 1/s."""
    max_climb_rate_m_s: float = 3.0
    """h_dot_max."""
    pitch_limit_rad: float = math.radians(20.0)
    """theta_max, applied symmetrically."""
    airspeed_gain_s_per_m: float = 0.15
    """k_V: throttle per m/s of airspeed error, s/m."""
    trim_throttle: float = 0.5
    """delta_trim: throttle of level flight at the trim airspeed, in [0, 1]."""
    full_throttle_accel_m_s2: float = 4.0
    """a_T: acceleration along the path from full throttle, m/s^2."""


@dataclass(frozen=True, slots=True)
class PitchThrust:
    """The hold's output: what to command besides roll."""

    pitch_rad: float
    throttle: float
    """In [0, 1]."""


def hold_pitch_thrust(
    altitude_m: float, airspeed_m_s: float, altitude_ref_m: float, airspeed_ref_m_s: float, gains: HoldGains
) -> PitchThrust:
    """Pitch and throttle that bring (h, V) to (h_ref, V_ref). Non-finite input gives
    level pitch at trim throttle (the safe default of an autopilot without data)."""
    if not (
        math.isfinite(altitude_m) and math.isfinite(airspeed_m_s) and math.isfinite(altitude_ref_m)
        and math.isfinite(airspeed_ref_m_s)
    ):
        return PitchThrust(0.0, gains.trim_throttle)
    climb = gains.altitude_gain_per_s * (altitude_ref_m - altitude_m)
    climb = max(-gains.max_climb_rate_m_s, min(gains.max_climb_rate_m_s, climb))
    v = max(airspeed_m_s, 1.0)
    pitch = math.asin(max(-1.0, min(1.0, climb / v)))
    pitch = max(-gains.pitch_limit_rad, min(gains.pitch_limit_rad, pitch))
    throttle = (
        gains.trim_throttle
        + gains.airspeed_gain_s_per_m * (airspeed_ref_m_s - airspeed_m_s)
        + GRAVITY_M_S2 / gains.full_throttle_accel_m_s2 * math.sin(pitch)
    )
    return PitchThrust(pitch, max(0.0, min(1.0, throttle)))
