"""The simulated RC input and battery (pure): ArduPilot's override and mode-switch rules, charge drawn.

Expected values are ArduPilot's (RC_Channel::read_mode_switch bands and debounce,
GCS_MAVLINK::handle_rc_channels_override, RC_Channel::has_override) and the battery's
own physics (charge = integral of current, energy = integral of V I).
"""

from __future__ import annotations

import pytest

from sitl import rc
from sitl.battery import CELL_FULL_V, CELL_RESISTANCE_OHM, Battery


def test_radio_defaults_are_trim_with_throttle_low():
    values = rc.RcInput().values(0.0, 3.0)
    assert len(values) == 16
    assert values[2] == 1000 and all(v == 1500 for i, v in enumerate(values) if i != 2)


@pytest.mark.parametrize(("pwm", "position"), [
    (901, 0), (1230, 0), (1231, 1), (1360, 1), (1361, 2), (1490, 2), (1491, 3), (1620, 3), (1621, 4),
    (1749, 4), (1750, 5), (2199, 5), (900, None), (2200, None), (0, None),
])
def test_mode_switch_bands_are_arduplanes(pwm, position):
    assert rc.mode_switch_position(pwm) == position


def test_override_no_change_release_and_high_channel_rules():
    radio = rc.RcInput()
    # GIVEN channel 1 overridden to 1600, channel 9 to 1700
    radio.override([1600] + [rc.NO_CHANGE] * 7 + [1700], 0.0)
    assert radio.values(0.1, 3.0)[0] == 1600 and radio.values(0.1, 3.0)[8] == 1700
    # WHEN UINT16_MAX on 1-8 and 0 on 9-16 THEN nothing changes (0 is "ignore" above channel 8)
    radio.override([rc.NO_CHANGE] * 8 + [0], 0.2)
    assert radio.values(0.3, 3.0)[0] == 1600 and radio.values(0.3, 3.0)[8] == 1700
    # WHEN 0 on channel 1 and UINT16_MAX - 1 on channel 9 THEN both go back to the radio
    radio.override([0] + [rc.NO_CHANGE] * 7 + [rc.RELEASE_HIGH], 0.4)
    assert radio.values(0.5, 3.0)[0] == 1500 and radio.values(0.5, 3.0)[8] == 1500
    assert radio.overridden(0.5, 3.0) == 0


def test_override_lasts_rc_override_time_from_the_last_one():
    radio = rc.RcInput()
    radio.override([1600], 10.0)
    # THEN held for RC_OVERRIDE_TIME (3 s) after it was set, then the radio's value again
    assert radio.values(12.99, 3.0)[0] == 1600
    assert radio.values(13.0, 3.0)[0] == 1500
    # AND a negative time never runs out, 0 disables overrides altogether
    assert radio.values(1000.0, -1.0)[0] == 1600
    assert radio.values(10.5, 0.0)[0] == 1500


def test_mode_switch_changes_on_a_new_band_held_for_the_debounce_time():
    radio = rc.RcInput()
    # GIVEN the radio's channel 8 at 1500 (position 3) at start: latched, no mode change
    assert radio.mode_switch(8, 0.0, 3.0) is None
    # WHEN it is overridden to 1900 (position 5)
    radio.override([rc.NO_CHANGE] * 7 + [1900], 1.0)
    # THEN nothing until it has held 0.2 s, then position 5 once
    assert radio.mode_switch(8, 1.0, 3.0) is None
    assert radio.mode_switch(8, 1.19, 3.0) is None
    assert radio.mode_switch(8, 1.2, 3.0) == 5
    assert radio.mode_switch(8, 1.3, 3.0) is None
    # AND when the override lapses the radio's band is a new position again
    assert radio.mode_switch(8, 4.0, 3.0) is None
    assert radio.mode_switch(8, 4.2, 3.0) == 3


def test_an_override_before_the_first_read_is_a_switch_change_all_the_same():
    # GIVEN a ground station's override on channel 8 before the autopilot first reads its switch
    radio = rc.RcInput()
    radio.override([rc.NO_CHANGE] * 7 + [1900], 0.0)
    # THEN the radio's own position (3) is the one latched, and position 5 comes after the debounce
    assert radio.mode_switch(8, 0.0, 3.0) is None
    assert radio.mode_switch(8, 0.2, 3.0) == 5


def test_mode_switch_ignores_invalid_pulses_and_no_channel():
    radio = rc.RcInput()
    assert radio.mode_switch(8, 0.0, 3.0) is None
    radio.override([rc.NO_CHANGE] * 7 + [2300], 0.0)
    assert radio.mode_switch(8, 0.0, 3.0) is None and radio.mode_switch(8, 1.0, 3.0) is None
    assert radio.mode_switch(0, 1.0, 3.0) is None and radio.mode_switch(17, 1.0, 3.0) is None


def test_battery_charge_and_energy_are_the_integrals_of_the_current():
    battery = Battery(5000.0, 3)
    # GIVEN half throttle for 600 s in 0.01 s steps
    for _ in range(60000):
        battery.step(0.5, 0.01)
    s = battery.state()
    # THEN charge drawn = I t (constant current), remaining = 1 - drawn / capacity
    assert s.consumed_mah == pytest.approx(s.current_a * 600.0 / 3.6, rel=1e-6)
    assert s.remaining_fraction == pytest.approx(1.0 - s.consumed_mah / 5000.0, rel=1e-9)
    # AND the energy lies between I t times the voltages at the end and at the start
    v_start = 3 * (CELL_FULL_V - s.current_a * CELL_RESISTANCE_OHM)
    assert s.voltage_v * s.current_a * 600.0 < s.energy_j < v_start * s.current_a * 600.0
    # AND the time remaining at this current empties what is left
    assert s.time_remaining_s == pytest.approx(5000.0 * s.remaining_fraction / (s.current_a * 1000.0) * 3600.0)


def test_battery_never_below_empty_or_above_full():
    battery = Battery(10.0, 1)
    for _ in range(10000):
        battery.step(2.0, 0.1)  # throttle beyond 1 counts as full
    assert battery.state().remaining_fraction == 0.0
    assert Battery(10.0, 1).state().remaining_fraction == 1.0


def test_the_avoidance_switch_is_validated_with_clear_errors(tmp_path, capsys):
    from companion import cli as companion_cli
    from companion.config import ConfigError, load_config

    base = "scenario: t\nmission:\n  waypoints_ne_m: [[0, 0], [200, 0]]\n"
    bad = tmp_path / "bad.yaml"
    bad.write_text(base + "link: {avoidance_switch_channel: 19, avoidance_switch_threshold_us: 2500}\n")
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    text = str(err.value)
    assert "avoidance_switch_channel" in text and "18" in text
    assert "avoidance_switch_threshold_us" in text and "2000" in text
    # AND with the MAVSDK backend (no RC channel values in MAVSDK-Python) companion run refuses it, status 2
    good = tmp_path / "good.yaml"
    good.write_text(base + "link: {avoidance_switch_channel: 7}\n")
    assert companion_cli.main(["run", str(good), "--backend", "mavsdk"]) == 2
    assert "link.avoidance_switch_channel needs --backend pymavlink" in capsys.readouterr().err
