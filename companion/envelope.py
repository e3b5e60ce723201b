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
radius is lambda^2 / (4 pi^2 A)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion import guidance as gd
from companion.config import Cylinder, MissionConfig, SineWall


@dataclass(frozen=True, slots=True)
class Envelope:
    """The vehicle-side figures the envelope is built from."""

    turn_radius_m: float
    response_delay_s: float
    airspeed_m_s: float
    roll_limit_rad: float

    @classmethod
    def from_config(cls, config: MissionConfig) -> "Envelope":
        ap, v = config.autopilot, config.vehicle.airspeed_m_s
        delay = (
            ap.roll_time_constant_s
            + ap.roll_limit_rad / ap.roll_rate_limit_rad_s
            + 1.0 / config.measurement_rate_hz
            + 1.0 / config.sim.control_rate_hz
        )
        return cls(gd.turn_radius_m(v, ap.roll_limit_rad), delay, v, ap.roll_limit_rad)

    def min_detection_range_cylinder_m(self, radius_m: float) -> float:
        r, rt = radius_m, self.turn_radius_m
        return math.sqrt(r * r + 2.0 * r * rt) - r + self.airspeed_m_s * self.response_delay_s

    def min_detection_range_wall_m(self) -> float:
        return self.turn_radius_m + self.airspeed_m_s * self.response_delay_s

    def orbit_flyable(self, radius_m: float, eta_d_rad: float) -> bool:
        """Is the roll that holds the orbit R / cos(eta_d) within the roll limit?"""
        return abs(gd.orbit_roll_rad(radius_m, eta_d_rad, self.airspeed_m_s)) <= self.roll_limit_rad


def check(config: MissionConfig) -> list[str]:
    """Warnings, one per obstacle outside the envelope (empty when all are inside)."""
    env = Envelope.from_config(config)
    r_det = config.sensor.detection_range_m
    eta_d_cyl, eta_d_wall = config.guidance.eta_d_cylinder_rad, config.guidance.eta_d_wall_rad
    warnings: list[str] = []
    wall_needed = env.min_detection_range_wall_m()
    for i, ob in enumerate(config.world.obstacles):
        name = f"world.obstacles[{i}] ({ob.type})"
        if isinstance(ob, Cylinder):
            needed = env.min_detection_range_cylinder_m(ob.radius_m)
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
        if r_det < wall_needed:
            warnings.append(
                f"{name}: detection range {r_det:.1f} m is below the {wall_needed:.1f} m needed to turn "
                f"parallel to a wall met head-on"
            )
        if isinstance(ob, SineWall) and ob.amplitude_m > 0.0:
            tightest = ob.min_curvature_radius_m
            room = tightest - gd.wall_standoff_m(r_det, eta_d_wall)
            if room < env.turn_radius_m:
                warnings.append(
                    f"{name}: the wall's tightest bend ({tightest:.1f} m radius) less the standoff leaves "
                    f"{room:.1f} m, below the {env.turn_radius_m:.1f} m turn radius"
                )
    return warnings
