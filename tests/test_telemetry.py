"""VehicleTelemetry and the vehicle clock without sockets: interpolation at a frame's
capture time, no extrapolation past a few ms, ages against the vehicle time now,
staleness, clock jumps; and the pure control-state and frame decisions of the app."""

from __future__ import annotations

import math

import pytest

from companion.attitude import body_rates_from_euler
from companion.control import ControlState, Decision, FrameVerdict, Health, control_transition, frame_verdict
from companion.guidance import GRAVITY_M_S2
from companion.link.base import AttitudeSample, PositionSample, Stale, VehicleTelemetry
from companion.link.clock import VehicleClock
from companion.recorder import escape

V = 15.0
PHI = math.radians(30.0)
PSI_DOT = GRAVITY_M_S2 / V * math.tan(PHI)


def turning(tel: VehicleTelemetry, t0: float, t1: float, rate_hz: float, roll_rad: float = PHI) -> None:
    """Feed a steady coordinated right turn: yaw = PSI_DOT t, body rates as a gyro sees them."""
    p, q, r = body_rates_from_euler(roll_rad, 0.0, 0.0, 0.0, PSI_DOT)
    n = int(round((t1 - t0) * rate_hz))
    for i in range(n + 1):
        t = t0 + i / rate_hz
        yaw = math.remainder(PSI_DOT * t, 2 * math.pi)
        tel.on_attitude(AttitudeSample(t, roll_rad, 0.0, yaw, p, q, r))
        tel.on_position(PositionSample(t, V * t, 0.0, 50.0, V, 0.0))
    tel.on_airspeed(V)


def test_attitude_is_interpolated_between_the_samples_around_a_frame():
    tel = VehicleTelemetry()
    tel.on_attitude(AttitudeSample(1.00, 0.10, 0.00, 3.10, 0.0, 0.0, 0.0))
    tel.on_attitude(AttitudeSample(1.02, 0.14, 0.02, -3.10, 0.0, 0.0, 0.0))  # yaw wraps through pi
    a = tel.attitude_at(1.005, max_extrapolation_s=0.005, max_gap_s=0.1)
    assert a is not None
    assert a.roll_rad == pytest.approx(0.11)
    assert a.pitch_rad == pytest.approx(0.005)
    # the short way round: 3.10 -> -3.10 is +0.083 rad, a quarter of it past 3.10
    assert a.yaw_rad == pytest.approx(math.remainder(3.10 + 0.25 * (2 * math.pi - 6.20), 2 * math.pi))


def test_attitude_is_never_extrapolated_beyond_the_bound():
    # GIVEN samples up to t = 1.00 s in a steady 30 deg turn
    tel = VehicleTelemetry()
    turning(tel, 0.0, 1.0, 50.0)
    # WHEN a frame was captured 4 ms after the newest sample THEN it is propagated with the
    # Euler rates from the body rates: pitch stays 0 although q = psi_dot sin(phi) != 0
    a = tel.attitude_at(1.004, max_extrapolation_s=0.005, max_gap_s=0.1)
    assert a is not None
    assert a.pitch_rad == pytest.approx(0.0, abs=1e-12)
    assert a.roll_rad == pytest.approx(PHI)
    assert a.yaw_rad == pytest.approx(math.remainder(PSI_DOT * 1.004, 2 * math.pi))
    # AND 40 ms after it there is no attitude: the caller must wait or drop the frame
    assert tel.attitude_at(1.040, max_extrapolation_s=0.005, max_gap_s=0.1) is None
    # AND before the history there is none either
    assert tel.attitude_at(-0.5, 0.005, 0.1) is None


def test_a_gap_wider_than_allowed_is_not_interpolated_across():
    tel = VehicleTelemetry()
    tel.on_attitude(AttitudeSample(1.00, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    tel.on_attitude(AttitudeSample(1.25, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0))  # 4 Hz: a ground station's rate
    assert tel.attitude_at(1.1, 0.005, max_gap_s=0.1) is None
    assert tel.attitude_at(1.1, 0.005, max_gap_s=0.3) is not None


def test_state_ages_and_staleness_name_the_part():
    tel = VehicleTelemetry()
    turning(tel, 0.0, 2.0, 50.0)
    fresh = tel.state(now_s=2.1, max_age_s=0.3)
    assert not isinstance(fresh, Stale)
    assert fresh.time_s == pytest.approx(2.0) and fresh.north_m == pytest.approx(30.0)
    # GIVEN attitude keeps coming but the position stopped at t = 2 s (a 12 s old position)
    p, q, r = body_rates_from_euler(PHI, 0.0, 0.0, 0.0, PSI_DOT)
    for i in range(1, 601):
        tel.on_attitude(AttitudeSample(2.0 + i * 0.02, PHI, 0.0, 0.0, p, q, r))
    tel.on_airspeed(V)
    # THEN the state is refused, and the reason names the position and its age
    stale = tel.state(now_s=14.0, max_age_s=0.3)
    assert isinstance(stale, Stale)
    assert "position 12000 ms old" in stale.reason and "attitude" not in stale.reason


def test_state_at_a_capture_time_carries_position_with_velocity():
    tel = VehicleTelemetry()
    turning(tel, 0.0, 1.0, 10.0)  # position every 100 ms
    s = tel.state_at(0.95, max_extrapolation_s=0.005, max_age_s=0.3)
    assert s is not None
    assert s.north_m == pytest.approx(V * 0.95)
    assert s.heading_rad == pytest.approx(PSI_DOT * 0.95)


def test_implausible_out_of_order_and_duplicate_samples_are_counted_not_used():
    tel = VehicleTelemetry()
    assert tel.on_attitude(AttitudeSample(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert not tel.on_attitude(AttitudeSample(1.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))  # duplicate
    assert not tel.on_attitude(AttitudeSample(0.9, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))  # reordered
    assert not tel.on_attitude(AttitudeSample(1.1, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert not tel.on_position(PositionSample(1.1, 1e9, 0.0, 50.0))
    assert tel.rejected_samples == 4


def test_a_vehicle_reboot_is_believed_after_consistent_samples_and_starts_over():
    tel = VehicleTelemetry()
    turning(tel, 100.0, 101.0, 10.0)
    for i in range(5):  # the vehicle came back with a fresh clock
        tel.on_attitude(AttitudeSample(0.1 * (i + 1), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert tel.time_s == pytest.approx(0.5)
    assert tel.attitude_at(100.5, 0.005, 0.1) is None  # the old history is gone


def test_one_stamp_from_a_wrong_clock_is_refused_and_the_history_kept():
    # GIVEN a steady turn up to t = 10 s
    tel = VehicleTelemetry()
    turning(tel, 9.0, 10.0, 50.0)
    rejected = tel.rejected_samples
    # WHEN one sample claims t = 1000 s (a corrupt or foreign stamp), then the vehicle goes on
    assert not tel.on_attitude(AttitudeSample(1000.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert tel.on_attitude(AttitudeSample(10.02, PHI, 0.0, math.remainder(PSI_DOT * 10.02, 2 * math.pi), 0.0, 0.0,
                                          0.0))
    # THEN it was counted, the clock did not move, and the history around 9.5 s is still there
    assert tel.rejected_samples == rejected + 1
    assert tel.time_s == pytest.approx(10.02)
    assert tel.attitude_at(9.5, 0.005, 0.1).roll_rad == pytest.approx(PHI)


def test_stamps_that_disagree_with_each_other_never_reset_the_clock():
    # GIVEN a vehicle at t = 100 s WHEN five far-away stamps arrive that do not agree among
    # themselves (spread wider than the jump bound: noise, not a new clock)
    tel = VehicleTelemetry()
    turning(tel, 99.0, 100.0, 10.0)
    for t in (500.0, 900.0, 1300.0, 1700.0, 2100.0):
        assert not tel.on_attitude(AttitudeSample(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    # THEN the old clock and history stand
    assert tel.time_s == pytest.approx(100.0)
    assert tel.attitude_at(99.5, 0.005, 0.2) is not None


def test_a_forward_step_within_the_jump_bound_is_a_gap_not_a_new_clock():
    # GIVEN samples up to 10 s WHEN the next comes 4 s later (a lost link that came back)
    tel = VehicleTelemetry()
    turning(tel, 9.0, 10.0, 50.0)
    assert tel.on_attitude(AttitudeSample(14.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    # THEN it is taken as is, and the gap is not interpolated across
    assert tel.time_s == pytest.approx(14.0)
    assert tel.attitude_at(12.0, 0.005, 0.1) is None


def test_position_is_interpolated_between_samples_and_carried_by_velocity_past_the_newest():
    # GIVEN positions whose reported velocity (10 m/s east) is not their difference (north):
    # between samples the track is interpolated, past the newest it is carried by velocity
    tel = VehicleTelemetry()
    for i in range(3):
        t = 1.0 + 0.1 * i
        tel.on_attitude(AttitudeSample(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        tel.on_position(PositionSample(t, 20.0 * i, 0.0, 50.0 + i, 0.0, 10.0))
    tel.on_airspeed(V)
    tel.on_attitude(AttitudeSample(1.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    between = tel.state_at(1.05, max_extrapolation_s=0.005, max_age_s=0.3)
    assert (between.north_m, between.east_m, between.altitude_m) == pytest.approx((10.0, 0.0, 50.5))
    # WHEN asked 0.1 s past the newest position (1.2 s) THEN north stays, east moves 1 m
    past = tel.state_at(1.3, max_extrapolation_s=0.005, max_age_s=0.3)
    assert (past.north_m, past.east_m, past.altitude_m) == pytest.approx((40.0, 1.0, 52.0))
    # AND further than max_age_s past it there is no state
    assert tel.state_at(1.3, max_extrapolation_s=0.005, max_age_s=0.05) is None


def test_airspeed_has_its_own_age_and_needs_a_vehicle_time_first():
    tel = VehicleTelemetry()
    # GIVEN no stamped message yet WHEN an airspeed arrives THEN it cannot be dated: refused
    assert not tel.on_airspeed(V)
    # GIVEN attitude and position up to 3 s, airspeed last at 2 s (VFR_HUD stopped)
    turning(tel, 0.0, 2.0, 50.0)
    p, q, r = body_rates_from_euler(PHI, 0.0, 0.0, 0.0, PSI_DOT)
    for i in range(1, 51):
        t = 2.0 + i * 0.02
        tel.on_attitude(AttitudeSample(t, PHI, 0.0, math.remainder(PSI_DOT * t, 2 * math.pi), p, q, r))
        tel.on_position(PositionSample(t, V * t, 0.0, 50.0, V, 0.0))
    # THEN at 3.05 s it is stale by the shared limit, naming airspeed only, but not by a wider airspeed limit
    stale = tel.state(now_s=3.05, max_age_s=0.3)
    assert isinstance(stale, Stale)
    assert "airspeed 1050 ms old" in stale.reason and "attitude" not in stale.reason
    assert not isinstance(tel.state(now_s=3.05, max_age_s=0.3, max_airspeed_age_s=1.5), Stale)
    # AND a part never received is named as such
    assert "no airspeed yet" in VehicleTelemetry().state(now_s=0.0, max_age_s=0.3).reason


def test_propagation_past_the_newest_sample_wraps_yaw_through_pi():
    # GIVEN heading 179.98 deg turning right at 10 deg/s (level, so r is the yaw rate)
    tel = VehicleTelemetry()
    yaw_rate = math.radians(10.0)
    tel.on_attitude(AttitudeSample(1.0, 0.0, 0.0, math.radians(179.98), 0.0, 0.0, yaw_rate))
    # WHEN propagated 5 ms (0.05 deg) past it THEN yaw is -179.97 deg, not 180.03
    a = tel.attitude_at(1.005, max_extrapolation_s=0.005, max_gap_s=0.1)
    assert math.degrees(a.yaw_rad) == pytest.approx(-179.97, abs=1e-9)


def test_measured_rate_is_samples_per_vehicle_second():
    tel = VehicleTelemetry()
    turning(tel, 0.0, 3.0, 50.0)
    assert tel.measured_rate_hz("ATTITUDE") == pytest.approx(50.0, abs=1.0)
    assert tel.measured_rate_hz("MISSING") == 0.0


# --------------------------------------------------------------------------- the clock


def test_clock_estimates_rate_delay_and_now_from_round_trips():
    # GIVEN a SITL running 5x real time behind a link that delays each way by 40 ms wall
    rate, delay_wall = 5.0, 0.040
    clock = VehicleClock()
    for k in range(12):
        sent = 10.0 + 0.25 * k
        vehicle_at_reply = rate * (sent + delay_wall)  # the vehicle read its clock on arrival
        clock.on_round_trip(sent, sent + 2 * delay_wall, vehicle_at_reply)
    # a telemetry stamp read by the vehicle at its time v arrives delay_wall later
    arrival = 13.5
    clock.on_stamp(arrival, rate * (arrival - delay_wall))
    # THEN the rate, the one-way delay in vehicle time and the vehicle time now are known
    assert clock.rate == pytest.approx(rate, rel=1e-6)
    assert clock.link_delay_s() == pytest.approx(rate * delay_wall)
    assert clock.now_s(arrival + 0.01) == pytest.approx(rate * (arrival + 0.01), abs=1e-6)


def test_a_stopped_vehicle_clock_is_not_run_on_with_the_companions():
    # GIVEN a vehicle whose clock stands at 0 (held until its camera client connects): one greeting
    # stamped 0, then TIMESYNC answers every 0.25 s of companion time, each saying 0, 40 ms round trips
    clock = VehicleClock()
    clock.on_stamp(10.0, 0.0)
    for k in range(1, 41):
        sent = 10.0 + 0.25 * k
        clock.on_round_trip(sent, sent + 0.04, 0.0)
    # WHEN 10 s of companion time have passed
    # THEN vehicle time is what the answers say plus at most the time since the newest and the
    # one-way delay, not 10 s; the rate is not fitted from a clock that does not move
    last_answer = 10.0 + 0.25 * 40 + 0.04
    assert clock.now_s(last_answer + 0.1) == pytest.approx(0.1 + 0.02)
    assert clock.rate == 1.0
    # AND once it runs, its stamps carry vehicle time on as before
    clock.on_stamp(last_answer + 0.2, 0.01)
    assert clock.now_s(last_answer + 0.3) == pytest.approx(0.01 + 0.1 + 0.02)


def test_clock_without_round_trips_counts_from_the_newest_stamp():
    clock = VehicleClock()
    assert clock.now_s(1.0) is None
    clock.on_stamp(1.0, 7.0)
    assert clock.now_s(1.5) == pytest.approx(7.5)
    assert clock.link_delay_s() is None


# --------------------------------------------------------------------------- decisions


OK = Health(None, link_alive=True)
STALE = Health("stale telemetry: attitude 520 ms old", link_alive=True, kind="telemetry")
DEAD = Health("lost the vehicle link", link_alive=False, kind="link")


def test_unhealthy_in_control_pauses_and_recovers():
    d = control_transition(ControlState.IN_CONTROL, STALE, "GUIDED", "GUIDED", 0.2, 10.0)
    assert d.state is ControlState.PAUSED and "attitude 520 ms old" in d.reason
    d = control_transition(ControlState.PAUSED, OK, "GUIDED", "GUIDED", 0.0, 10.0)
    assert d.state is ControlState.IN_CONTROL


def test_long_unhealthy_with_a_live_link_stands_down_but_a_dead_link_only_pauses():
    d = control_transition(ControlState.PAUSED, STALE, "GUIDED", "GUIDED", 10.0, 10.0, "telemetry")
    assert d.state is ControlState.STOOD_DOWN and d.stand_down
    d = control_transition(ControlState.WAITING, STALE, "AUTO", "GUIDED", 12.0, 10.0)
    assert d.state is ControlState.STOOD_DOWN
    d = control_transition(ControlState.PAUSED, DEAD, "GUIDED", "GUIDED", 60.0, 10.0, "link")
    assert d.state is ControlState.PAUSED and not d.stand_down


def test_a_pilot_mode_change_always_wins():
    for state in (ControlState.IN_CONTROL, ControlState.PAUSED):
        d = control_transition(state, OK, "FBWA", "GUIDED", 0.0, 10.0)
        assert d.state is ControlState.STANDBY and "FBWA" in d.reason
    # and the standby is never left
    assert control_transition(ControlState.STANDBY, OK, "GUIDED", "GUIDED", 0.0, 10.0).state is ControlState.STANDBY


def test_taking_control_falls_back_to_waiting_when_health_goes_and_stands_down_when_it_stays_gone():
    # GIVEN the companion asking for the control mode WHEN telemetry goes stale
    d = control_transition(ControlState.TAKING, STALE, "AUTO", "GUIDED", 0.5, 10.0)
    # THEN it stops taking control and says why
    assert d.state is ControlState.WAITING and "not taking control" in d.reason and not d.stand_down
    # AND after stand_down_s of it, with the vehicle answering, it stands down
    d = control_transition(ControlState.TAKING, STALE, "AUTO", "GUIDED", 10.0, 10.0)
    assert d.state is ControlState.STOOD_DOWN and d.stand_down


def test_stand_down_starts_at_exactly_stand_down_s():
    just_before = control_transition(ControlState.PAUSED, STALE, "GUIDED", "GUIDED", 9.99, 10.0, "telemetry")
    at = control_transition(ControlState.PAUSED, STALE, "GUIDED", "GUIDED", 10.0, 10.0, "telemetry")
    assert just_before.state is ControlState.PAUSED and not just_before.stand_down
    assert at.state is ControlState.STOOD_DOWN and "10.0 s" in at.reason


def test_steady_states_say_nothing_and_the_end_states_are_never_left():
    # GIVEN healthy in control, or waiting (taking control is the app's, on the vehicle's answers)
    for state in (ControlState.IN_CONTROL, ControlState.WAITING):
        assert control_transition(state, OK, "GUIDED", "GUIDED", 0.0, 10.0) == Decision(state)
    # AND waiting with a dead link, however long: nothing to stand down through
    assert control_transition(ControlState.WAITING, DEAD, "AUTO", "GUIDED", 100.0, 10.0).state is ControlState.WAITING
    # AND a mode change before the companion holds control is not a pilot taking over
    assert control_transition(ControlState.WAITING, OK, "FBWA", "GUIDED", 0.0, 10.0).state is ControlState.WAITING
    # WHEN stood down or handed back THEN whatever happens, it stays so and says nothing
    for state in (ControlState.STOOD_DOWN, ControlState.HANDED_BACK):
        for health, mode in ((OK, "GUIDED"), (STALE, "LOITER"), (DEAD, None)):
            assert control_transition(state, health, mode, "GUIDED", 100.0, 10.0) == Decision(state)


def test_a_new_cause_while_paused_is_said_once():
    d = control_transition(ControlState.PAUSED, DEAD, "GUIDED", "GUIDED", 1.0, 10.0, "telemetry")
    assert d.state is ControlState.PAUSED and "lost the vehicle link" in d.reason
    assert control_transition(ControlState.PAUSED, DEAD, "GUIDED", "GUIDED", 1.1, 10.0, "link").reason is None


@pytest.mark.parametrize(("frame_t", "aligned", "newest", "verdict"), [
    (10.00, True, None, FrameVerdict.PROCESS),
    (10.00, False, None, FrameVerdict.WAIT),          # telemetry for 10.00 s not here yet
    (9.60, False, None, FrameVerdict.TOO_OLD),        # 0.4 s old, limit 0.3 s
    (9.60, True, None, FrameVerdict.TOO_OLD),         # aligned, but too late to fly on
    (1010.0, True, None, FrameVerdict.FUTURE),        # a stamp 1000 s ahead never counts as fresh
    (9.95, True, 9.97, FrameVerdict.OUT_OF_ORDER),
])
def test_frame_verdicts(frame_t, aligned, newest, verdict):
    assert frame_verdict(frame_t, 10.0, aligned, newest, 0.3, 0.3) is verdict


def test_log_lines_escape_what_they_quote():
    assert escape("GPS glitch\nrestarting\t1") == "GPS glitch\\nrestarting\\t1"
