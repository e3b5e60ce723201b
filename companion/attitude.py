"""Body rates and Euler-angle rates, written once (ZYX yaw-pitch-roll Euler angles).

MAVLink ATTITUDE carries rollspeed/pitchspeed/yawspeed as the body rates p, q, r
(ArduPilot fills them from the gyros), not as the Euler angle rates. Wherever angles
are propagated in time the rates must be converted (Beard & McLain, *Small Unmanned
Aircraft*, eq. 3.3):

    phi_dot   = p + (q sin(phi) + r cos(phi)) tan(theta)
    theta_dot = q cos(phi) - r sin(phi)
    psi_dot   = (q sin(phi) + r cos(phi)) / cos(theta)

In a steady coordinated turn (phi constant, theta = 0, psi_dot = g/V tan(phi)) the
body rates are p = 0, q = psi_dot sin(phi), r = psi_dot cos(phi): extrapolating the
pitch with q as if it were theta_dot would tilt the horizon by psi_dot sin(phi) per
second (0.85 deg rms over 40 ms in a 30 deg bank, measured in issue 7).
"""

from __future__ import annotations

import math


def euler_rates_from_body(
    roll_rad: float, pitch_rad: float, p_rad_s: float, q_rad_s: float, r_rad_s: float
) -> tuple[float, float, float]:
    """(phi_dot, theta_dot, psi_dot) from the body rates; singular at pitch +-90 deg."""
    s, c = math.sin(roll_rad), math.cos(roll_rad)
    qr = q_rad_s * s + r_rad_s * c
    return (p_rad_s + qr * math.tan(pitch_rad), q_rad_s * c - r_rad_s * s, qr / math.cos(pitch_rad))


def body_rates_from_euler(
    roll_rad: float, pitch_rad: float, roll_dot_rad_s: float, pitch_dot_rad_s: float, yaw_dot_rad_s: float
) -> tuple[float, float, float]:
    """(p, q, r) from the Euler angle rates: the inverse of :func:`euler_rates_from_body`."""
    s, c = math.sin(roll_rad), math.cos(roll_rad)
    st, ct = math.sin(pitch_rad), math.cos(pitch_rad)
    return (
        roll_dot_rad_s - yaw_dot_rad_s * st,
        pitch_dot_rad_s * c + yaw_dot_rad_s * s * ct,
        -pitch_dot_rad_s * s + yaw_dot_rad_s * c * ct,
    )
