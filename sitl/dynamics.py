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
