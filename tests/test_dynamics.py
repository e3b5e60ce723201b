"""The roll loop of sitl.dynamics against the closed-form responses of its two models.

First order (tau): a step is followed as 1 - exp(-t/tau), never overshot; a ramp is
followed tau late. Second order (omega_n, zeta): a step overshoots by
exp(-pi zeta / sqrt(1 - zeta^2)) at the peak time pi / (omega_n sqrt(1 - zeta^2)); a ramp
is followed 2 zeta / omega_n late. The config's roll_effective_lag_s and
roll_overshoot_fraction must say the same, whichever model is chosen.
"""

import math
from itertools import pairwise

import pytest

from companion.config import ConfigError, parse_config
from companion.link.quaternion import euler_to_quaternion
from sitl import autopilot as ap
from sitl import dynamics, profiles, sim

DT = 0.01
DEG = math.pi / 180.0


def config(**autopilot):
    return parse_config({"scenario": "roll", "mission": {"waypoints_ne_m": [[1000.0, 0.0]]},
                         "autopilot": {"roll_limit_deg": 60.0, **autopilot}})


def fly(loop, command_at, seconds, state=None):
    """Roll and roll rate after each step of DT under ``command_at(t)`` (held over the step)."""
    state = state or dynamics.AircraftState(0.0, 0.0, 0.0, 0.0)
    out = []
    for k in range(int(round(seconds / DT))):
        state = dynamics.step(state, command_at((k + 0.5) * DT), loop, DT)
        out.append(state)
    return out


def ramp_lag_s(loop, rate_rad_s=5 * DEG, seconds=6.0):
    """How late the roll follows a ramp once settled: T - phi(T) / rate."""
    end = fly(loop, lambda t: rate_rad_s * t, seconds)[-1]
    return seconds - end.roll_rad / rate_rad_s


ARDUPLANE_LIKE = {"roll_response": "second_order", "roll_natural_frequency_rad_s": 1.85, "roll_damping_ratio": 0.6}
"""The preset in companion.config / README (issue 7: about 0.6-0.7 s late, overshoot)."""


def test_first_order_is_the_default_and_follows_1_minus_exp():
    # GIVEN a config that says nothing about the roll response (as every existing config)
    cfg = config(roll_time_constant_s=0.3)
    loop = sim.roll_loop(cfg)
    assert cfg.autopilot.roll_response == "first_order" and not loop.second_order
    # WHEN a 10 deg step is commanded THEN phi(t) = 10 (1 - exp(-t / tau)), no overshoot
    states = fly(loop, lambda t: 10 * DEG, 3.0)
    for k in (9, 29, 99, 299):
        t = (k + 1) * DT
        assert states[k].roll_rad == pytest.approx(10 * DEG * (1 - math.exp(-t / 0.3)), abs=1e-6)
    assert max(s.roll_rad for s in states) <= 10 * DEG
    # AND the config's figures are tau and 0, the ramp lag is tau
    assert cfg.autopilot.roll_effective_lag_s == 0.3
    assert cfg.autopilot.roll_overshoot_fraction == 0.0
    assert ramp_lag_s(loop) == pytest.approx(0.3, abs=0.005)


@pytest.mark.parametrize(("omega_n", "zeta"), [(1.85, 0.6), (4.0, 0.4), (2.5, 0.8)])
def test_second_order_step_overshoot_and_peak_time_are_the_closed_form(omega_n, zeta):
    # GIVEN the second-order loop (a step small enough to stay below the 90 deg/s rate limit)
    cfg = config(roll_response="second_order", roll_natural_frequency_rad_s=omega_n, roll_damping_ratio=zeta)
    loop = sim.roll_loop(cfg)
    step = 10 * DEG
    # WHEN a step is commanded
    states = fly(loop, lambda t: step, 8.0)
    rolls = [s.roll_rad for s in states]
    peak = max(range(len(rolls)), key=rolls.__getitem__)
    # THEN it overshoots by exp(-pi zeta / sqrt(1 - zeta^2)) at t = pi / (omega_n sqrt(1 - zeta^2))
    expected = math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta))
    assert rolls[peak] / step - 1.0 == pytest.approx(expected, abs=0.002)
    assert (peak + 1) * DT == pytest.approx(math.pi / (omega_n * math.sqrt(1 - zeta * zeta)), abs=DT)
    # AND settles on the command; the config reports the same overshoot
    assert rolls[-1] == pytest.approx(step, abs=0.01 * step)
    assert cfg.autopilot.roll_overshoot_fraction == pytest.approx(expected, rel=1e-12)
    # AND a ramp is followed 2 zeta / omega_n late, the config's effective lag
    assert cfg.autopilot.roll_effective_lag_s == pytest.approx(2 * zeta / omega_n, rel=1e-12)
    assert ramp_lag_s(loop) == pytest.approx(2 * zeta / omega_n, abs=0.005)


def test_the_arduplane_preset_is_about_0_65_s_late_with_overshoot():
    # GIVEN the documented preset WHEN its figures are read THEN they are issue 7's measurement:
    # about 0.6-0.7 s late, with overshoot (9.5 %: 4.3 deg on a 45 deg step)
    ap_cfg = config(**ARDUPLANE_LIKE).autopilot
    assert 0.6 <= ap_cfg.roll_effective_lag_s <= 0.7
    assert ap_cfg.roll_overshoot_fraction * 45.0 == pytest.approx(4.3, abs=0.1)
    # AND selecting second_order alone gives the preset (the defaults are the preset)
    defaults = config(roll_response="second_order").autopilot
    assert (defaults.roll_natural_frequency_rad_s, defaults.roll_damping_ratio) == (1.85, 0.6)


def test_critically_damped_and_overdamped_do_not_overshoot():
    for zeta in (1.0, 1.5):
        cfg = config(roll_response="second_order", roll_natural_frequency_rad_s=3.0, roll_damping_ratio=zeta)
        states = fly(sim.roll_loop(cfg), lambda t: 10 * DEG, 6.0)
        assert max(s.roll_rad for s in states) <= 10 * DEG + 1e-9
        assert cfg.autopilot.roll_overshoot_fraction == 0.0
        assert ramp_lag_s(sim.roll_loop(cfg)) == pytest.approx(2 * zeta / 3.0, abs=0.005)


@pytest.mark.parametrize("response", ["first_order", "second_order"])
def test_rate_and_roll_limits_hold_for_both_models(response):
    # GIVEN a fast loop (high omega_n, small tau) behind a 90 deg/s rate limit and a 45 deg roll limit
    cfg = config(roll_limit_deg=45.0, roll_rate_limit_deg_s=90.0, roll_time_constant_s=0.05,
                 roll_response=response, roll_natural_frequency_rad_s=20.0, roll_damping_ratio=0.3)
    loop = sim.roll_loop(cfg)
    # WHEN the command reverses from -45 to +45 deg (the bang-bang of the sliding law) and beyond
    start = dynamics.AircraftState(0.0, 0.0, 0.0, -45 * DEG)
    states = fly(loop, lambda t: 80 * DEG, 3.0, state=start)
    rates = [(b.roll_rad - a.roll_rad) / DT for a, b in pairwise([start, *states])]
    # THEN the roll never turns faster than 90 deg/s (and does reach it), never passes 45 deg
    assert max(rates) <= 90 * DEG * (1 + 1e-9)
    assert max(rates) == pytest.approx(90 * DEG, rel=1e-6)
    assert max(s.roll_rad for s in states) <= 45 * DEG + 1e-12
    assert states[-1].roll_rad == pytest.approx(45 * DEG, abs=1e-9)
    # AND the reversal takes at least 90 deg / 90 deg/s = 1 s
    first_at_limit = next(i for i, s in enumerate(states) if s.roll_rad >= 45 * DEG - 1e-9)
    assert (first_at_limit + 1) * DT >= 1.0 - 1e-9
    # AND the reported rate is the rate state, at the limit zero
    assert states[-1].roll_rate_rad_s == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("response", ["first_order", "second_order"])
def test_a_non_finite_command_flies_wings_level(response):
    loop = sim.roll_loop(config(roll_response=response))
    states = fly(loop, lambda t: math.nan, 15.0, state=dynamics.AircraftState(0.0, 0.0, 0.0, 30 * DEG))
    assert all(math.isfinite(s.roll_rad) and math.isfinite(s.north_m) for s in states)
    assert states[-1].roll_rad == pytest.approx(0.0, abs=1e-4)


def test_the_simulated_autopilot_flies_the_configured_second_order_response():
    # GIVEN the SITL's autopilot (no sockets) configured with the ArduPlane-like preset, in GUIDED
    cfg = config(**ARDUPLANE_LIKE)
    pilot = ap.SimAutopilot(cfg, profiles.ARDUPILOT)
    pilot.request_mode("GUIDED")
    q = euler_to_quaternion(20 * DEG, 0.0, 0.0)
    peak = 0.0
    # WHEN a 20 deg roll target streams at 50 Hz for 6 s
    for k in range(600):
        if k % 2 == 0:
            pilot.control.attitude_target(198, q, 0.5)
        pilot.step(DT)
        peak = max(peak, pilot.truth.roll_rad)
    # THEN the roll overshoots by the config's fraction and settles on 20 deg
    assert peak / (20 * DEG) - 1.0 == pytest.approx(cfg.autopilot.roll_overshoot_fraction, abs=0.003)
    assert pilot.truth.roll_rad == pytest.approx(20 * DEG, abs=0.05 * DEG)


@pytest.mark.parametrize(("autopilot", "message"), [
    ({"roll_response": "third_order"}, "autopilot.roll_response: Input should be 'first_order' or 'second_order'"),
    ({"roll_damping_ratio": 0.0}, "autopilot.roll_damping_ratio: Input should be greater than or equal to 0.1"),
    ({"roll_natural_frequency_rad_s": -1.0}, "autopilot.roll_natural_frequency_rad_s: Input should be greater than 0"),
    ({"loop_rate_hz": 25}, "autopilot.loop_rate_hz: Input should be greater than or equal to 50"),
])
def test_bad_roll_response_and_loop_rate_values_are_one_clear_config_error(autopilot, message):
    with pytest.raises(ConfigError) as err:
        config(**autopilot)
    assert message in str(err.value)
