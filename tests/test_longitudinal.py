"""Tests of the companion's altitude and airspeed hold (companion.longitudinal) as the
config's ``altitude_hold`` section tunes it.

Expected values come from the law in the module docstring, written out here:
h_dot_c = clamp(k_h (h_ref - h), +-h_dot_max), theta_c = clamp(asin(h_dot_c / V), +-theta_max),
delta_c = clamp(delta_trim + k_V (V_ref - V) + (g / a_T) sin(theta_c), 0, 1).
"""

from __future__ import annotations

import math

import pytest

from companion.config import ConfigError, parse_config
from companion.longitudinal import hold_pitch_thrust

G = 9.80665
BASE = {"scenario": "hold", "mission": {"waypoints_ne_m": [[0, 0], [200, 0]]}}


def config(**hold):
    return parse_config({**BASE, "altitude_hold": hold})


def test_on_the_reference_the_hold_flies_level_at_the_configured_trim_throttle():
    # GIVEN a trim throttle of 0.62 WHEN at the reference altitude and airspeed
    gains = config(trim_throttle=0.62).altitude_hold.gains()
    out = hold_pitch_thrust(50.0, 15.0, 50.0, 15.0, gains)
    # THEN level pitch and exactly the trim throttle
    assert out.pitch_rad == 0.0
    assert out.throttle == pytest.approx(0.62)


def test_a_large_climb_demand_is_limited_by_the_configured_climb_rate():
    # GIVEN h_dot_max 2 m/s and a generous pitch limit, 100 m below the reference at 15 m/s
    gains = config(max_climb_rate_m_s=2.0, pitch_limit_deg=40.0).altitude_hold.gains()
    out = hold_pitch_thrust(0.0, 15.0, 100.0, 15.0, gains)
    # THEN pitch is the flight-path angle of a 2 m/s climb: asin(2 / 15)
    assert out.pitch_rad == pytest.approx(math.asin(2.0 / 15.0))


def test_the_configured_pitch_limit_caps_the_climb_in_degrees():
    # GIVEN a 3 deg pitch limit below asin(h_dot_max / V) = asin(3 / 15) = 11.5 deg
    gains = config(pitch_limit_deg=3.0).altitude_hold.gains()
    up = hold_pitch_thrust(0.0, 15.0, 100.0, 15.0, gains)
    down = hold_pitch_thrust(200.0, 15.0, 100.0, 15.0, gains)
    # THEN pitch saturates at +-3 deg, symmetrically
    assert up.pitch_rad == pytest.approx(math.radians(3.0))
    assert down.pitch_rad == pytest.approx(-math.radians(3.0))


def test_throttle_feeds_forward_gravity_with_the_configured_thrust_acceleration():
    # GIVEN a_T = 8 m/s^2, k_V = 0.1 s/m, trim 0.5, a climb demand within the limits
    gains = config(full_throttle_accel_m_s2=8.0, airspeed_gain_s_per_m=0.1, altitude_gain_per_s=0.1,
                   max_climb_rate_m_s=5.0).altitude_hold.gains()
    # WHEN 10 m low (h_dot_c = 1 m/s) and 1 m/s slow at V = 14 m/s
    out = hold_pitch_thrust(40.0, 14.0, 50.0, 15.0, gains)
    theta = math.asin(1.0 / 14.0)
    # THEN delta = 0.5 + 0.1 * 1 + g / 8 * sin(theta)
    assert out.pitch_rad == pytest.approx(theta)
    assert out.throttle == pytest.approx(0.5 + 0.1 + G / 8.0 * math.sin(theta), rel=1e-4)


@pytest.mark.parametrize(("field", "value"), [("pitch_limit_deg", 0), ("trim_throttle", 1.5),
                                              ("full_throttle_accel_m_s2", -1), ("altitude_gain_per_s", "fast")])
def test_bad_hold_values_are_one_clear_config_error(field, value):
    with pytest.raises(ConfigError, match=rf"altitude_hold\.{field}"):
        config(**{field: value})
