"""The simulated autopilot's parameters: names, limits, units, integer widths (PARAM_VALUE order).

What PARAM_SET may change and within which limits (sitl.mav.params puts them on the
wire); the names are the profile's (sitl.profiles), the values the config's; and the
loops they set (:func:`roll_loop`, :func:`hold_gains`), read at each step so that a
PARAM_SET takes effect at once.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from companion.config import MissionConfig
from companion.longitudinal import HoldGains
from sitl import dynamics
from sitl.mav.link import SYSTEM_ID
from sitl.profiles import ARDUPILOT, Profile


@dataclass(slots=True)
class Param:
    name: str
    value: float
    min_value: float
    max_value: float
    unit: str
    description: str
    reboot_required: bool = False
    """A new value is stored (and reported) but takes effect only after a reboot."""
    int_bits: int = 0
    """0: a float (MAV_PARAM_TYPE_REAL32); 8, 16 or 32: a signed integer of that width,
    whose values are whole numbers."""


class Parameters:
    """The vehicle's parameters, in a fixed order (PARAM_VALUE indices)."""

    def __init__(self, params: list[Param]):
        self._list = params
        self._by_name = {p.name: p for p in params}

    def __len__(self) -> int:
        return len(self._list)

    def __iter__(self):
        return iter(self._list)

    def index(self, name: str) -> int:
        return next(i for i, p in enumerate(self._list) if p.name == name)

    def get(self, name: str) -> Param | None:
        return self._by_name.get(name)

    def by_index(self, index: int) -> Param | None:
        return self._list[index] if 0 <= index < len(self._list) else None

    def value(self, name: str) -> float:
        return self._by_name[name].value

    def set(self, name: str, value: float) -> str | None:
        """Set a parameter; returns None, or why the value was refused (left unchanged)."""
        p = self._by_name.get(name)
        if p is None:
            return f"no parameter {name!r}"
        if not math.isfinite(value):
            return f"{name}: {value} is not a number"
        if not p.min_value <= value <= p.max_value:
            return f"{name}: {value:g} outside [{p.min_value:g}, {p.max_value:g}] {p.unit}".rstrip()
        if p.int_bits and value != int(value):
            return f"{name}: {value:g} is not a whole number (an integer parameter)"
        p.value = float(value)
        return None


def make_parameters(profile: Profile, config: MissionConfig) -> Parameters:
    ap, v = config.autopilot, config.vehicle
    return Parameters([
        Param(profile.roll_limit_param, ap.roll_limit_deg, 5.0, 85.0, "deg", "Roll limit"),
        Param(profile.timeout_param, ap.guided_timeout_s, 0.1, 120.0, "s",
              "Hold the last target this long after targets stop, then loiter"),
        Param(profile.loiter_radius_param, ap.loiter_radius_m, 10.0, 1000.0, "m", "Loiter radius"),
        Param(profile.airspeed_param, v.airspeed_m_s, 5.0, 60.0, "m/s", "Cruise airspeed held by the autopilot"),
        Param("ROLL_TCONST_S", ap.roll_time_constant_s, 0.01, 5.0, "s", "Roll response time constant (SITL)"),
        Param("ROLL_RATE_MAX", ap.roll_rate_limit_deg_s, 5.0, 720.0, "deg/s", "Roll rate limit (SITL)"),
        Param("TRIM_THROTTLE", config.sim.airframe_trim_throttle * 100.0, 0.0, 100.0, "%",
              "Throttle of level flight at trim"),
        Param("ROLL_NATFREQ", ap.roll_natural_frequency_rad_s, 0.1, 50.0, "rad/s",
              "Second-order roll response natural frequency (SITL; used when autopilot.roll_response is second_order)"),
        Param("ROLL_DAMPING", ap.roll_damping_ratio, 0.1, 2.0, "",
              "Second-order roll response damping ratio (SITL; used when autopilot.roll_response is second_order)"),
        *([Param("SCHED_LOOP_RATE", ap.loop_rate_hz, 50.0, 400.0, "Hz",
                 "Main loop rate; message rates above 0.8 x this are refused", reboot_required=True)]
          if profile is ARDUPILOT else []),
        Param(profile.sysid_param, SYSTEM_ID, 1.0, 255.0, "", "MAVLink system id of this vehicle",
              reboot_required=True, int_bits=profile.sysid_bits),
        *(_rc_parameters() if profile is ARDUPILOT else []),
    ])


ARDUPLANE_FLTMODES = (11, 11, 5, 5, 0, 0)
"""FLTMODE1..6 defaults of ArduPlane (config.h FLIGHT_MODE_1..6): RTL, RTL, FBWA, FBWA,
MANUAL, MANUAL; of these the SITL flies RTL only (the others are FAILED, as any mode it
does not fly): set them (PARAM_SET) to the modes a pilot's switch should select."""


def _rc_parameters() -> list[Param]:
    """ArduPlane's RC input parameters (sitl.rc)."""
    return [
        Param("SYSID_MYGCS", 255, 1.0, 255.0, "", "The ground station whose RC_CHANNELS_OVERRIDE is obeyed",
              int_bits=16),
        Param("RC_OVERRIDE_TIME", 3.0, -1.0, 120.0, "s",
              "An RC override lasts this long after the last one (negative: for ever; 0: overrides disabled)"),
        Param("FLTMODE_CH", 8, 0.0, 16.0, "", "RC channel of the flight-mode switch (0: none)", int_bits=8),
        *(Param(f"FLTMODE{i + 1}", mode, 0.0, 26.0, "", f"Flight mode of switch position {i + 1} (mode number)",
                int_bits=8) for i, mode in enumerate(ARDUPLANE_FLTMODES)),
    ]



def roll_loop(params: Parameters, profile: Profile, config: MissionConfig, airspeed_m_s: float) -> dynamics.RollLoop:
    """The inner roll loop the parameters set, at ``airspeed_m_s``."""
    return dynamics.RollLoop(
        airspeed_m_s=airspeed_m_s,
        roll_limit_rad=math.radians(params.value(profile.roll_limit_param)),
        roll_time_constant_s=params.value("ROLL_TCONST_S"),
        roll_rate_limit_rad_s=math.radians(params.value("ROLL_RATE_MAX")),
        second_order=config.autopilot.roll_response == "second_order",
        natural_frequency_rad_s=params.value("ROLL_NATFREQ"),
        damping_ratio=params.value("ROLL_DAMPING"),
    )


def hold_gains(params: Parameters, airframe: dynamics.Airframe) -> HoldGains:
    """The altitude and airspeed hold's gains, its trim throttle the TRIM_THROTTLE parameter."""
    return dataclasses.replace(
        HoldGains(), trim_throttle=params.value("TRIM_THROTTLE") / 100.0,
        full_throttle_accel_m_s2=airframe.full_throttle_accel_m_s2,
        pitch_limit_rad=airframe.pitch_limit_rad,
    )
