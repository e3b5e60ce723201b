"""sitl serve as an ordinary MAVLink vehicle, seen by a plain pymavlink client.

Expected values come from the MAVLink spec, the autopilots' documented behaviour
(ArduPlane mode numbers, PX4 custom_mode encoding), the config, and the physics of the
model (a first-order roll lag, h_dot = V sin(theta)); never from the code under test.

The vehicle runs in a thread, in lockstep with the test (mavlink_support.Lockstep): it
advances one 10 ms step at a time, only while the test waits for a message, so every
time here is vehicle time (time_boot_ms) and a slow machine changes nothing: targets
stream every 40 ms of vehicle time however long the test takes to send them. In
lockstep the vehicle ends every step with an ATTITUDE (the lockstep marker: every
message stamped up to the pause has been sent), so message rates are measured on
GLOBAL_POSITION_INT, to which the rate rules apply as to any message.
"""

from __future__ import annotations

import math
import time

import pytest

from companion.link.quaternion import euler_to_quaternion
from tests.mavlink_support import (
    HANG_S,
    MAV,
    client_for,
    command,
    count_target,
    drain,
    recv,
    running_vehicle,
    small_config,
    statustexts_until,
    wait_for,
)

ARDUPLANE_MODES = {"AUTO": 10, "RTL": 11, "LOITER": 12, "GUIDED": 15}
ROLL_ONLY = 198  # ignore attitude (128) + throttle (64) + pitch/yaw rates (2, 4): roll from q
TARGET_PERIOD_MS = 40
"""One target per 40 ms of vehicle time (25 Hz; MAVSDK's offboard plugin resends at 20 Hz)."""
RATE_MSG = "GLOBAL_POSITION_INT"
RATE_ID = MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
"""The message whose rate the stream tests set and measure (module docstring)."""


def send_target(conn, roll_deg=0.0, pitch_deg=0.0, type_mask=ROLL_ONLY, thrust=0.5, q=None):
    q = q if q is not None else euler_to_quaternion(math.radians(roll_deg), math.radians(pitch_deg), 0.0)
    conn.mav.set_attitude_target_send(0, 1, 1, type_mask, q, 0.0, 0.0, 0.0, thrust)
    count_target(conn)


def stream_targets(conn, seconds: float, also: tuple[str, ...] = (), **target):
    """Send a target every TARGET_PERIOD_MS of vehicle time for ``seconds`` of vehicle
    time, the first at once; returns the ATTITUDE messages seen meanwhile, and those
    of the kinds ``also`` names, in order."""
    first = recv(conn, "ATTITUDE")
    seen = [first]
    now_ms = next_ms = first.time_boot_ms
    while now_ms - first.time_boot_ms < seconds * 1000:
        if now_ms >= next_ms:
            send_target(conn, **target)
            next_ms += TARGET_PERIOD_MS
        seen.append(recv(conn, ["ATTITUDE", *also]))
        if seen[-1].get_type() == "ATTITUDE":
            now_ms = seen[-1].time_boot_ms
    return seen


def set_mode(conn, custom_mode: int, base=MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, sub=0.0):
    return command(conn, MAV.MAV_CMD_DO_SET_MODE, base, custom_mode, sub)


def next_heartbeat(conn):
    conn.recv_match(type="HEARTBEAT", blocking=False)  # drop a stale one, if any
    return recv(conn, "HEARTBEAT")


# --------------------------------------------------------------------------- identity and modes


def test_ardupilot_profile_looks_like_arduplane_to_pymavlink():
    # GIVEN the ardupilot profile WHEN a client hears its heartbeat
    with running_vehicle(small_config(), lockstep=True) as server:
        conn = client_for(server)
        hb = recv(conn, "HEARTBEAT")
        # THEN it is a fixed wing ArduPilot, and pymavlink names its modes with ArduPlane's numbers
        assert hb.type == MAV.MAV_TYPE_FIXED_WING
        assert hb.autopilot == MAV.MAV_AUTOPILOT_ARDUPILOTMEGA
        mapping = conn.mode_mapping()
        for name, number in ARDUPLANE_MODES.items():
            assert mapping[name] == number
        assert conn.flightmode == "AUTO"


def test_do_set_mode_shows_in_the_next_heartbeat_and_impossible_modes_fail():
    with running_vehicle(small_config(), lockstep=True) as server:
        conn = client_for(server)
        # WHEN GUIDED is asked for THEN it is accepted and the next heartbeat carries it
        assert set_mode(conn, ARDUPLANE_MODES["GUIDED"]).result == MAV.MAV_RESULT_ACCEPTED
        assert next_heartbeat(conn).custom_mode == 15
        assert conn.flightmode == "GUIDED"
        # WHEN a mode number no ArduPlane has is asked for THEN FAILED, mode unchanged
        assert set_mode(conn, 99).result == MAV.MAV_RESULT_FAILED
        # WHEN a real ArduPlane mode this SITL cannot fly (MANUAL = 0) THEN FAILED with a reason
        assert set_mode(conn, 0).result == MAV.MAV_RESULT_FAILED
        assert any("not simulated" in t for t in statustexts_until(conn, "MANUAL"))
        assert next_heartbeat(conn).custom_mode == 15
        # WHEN the legacy SET_MODE message asks for LOITER THEN it is acknowledged as ArduPilot does (command 11)
        conn.mav.set_mode_send(1, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPLANE_MODES["LOITER"])
        ack = recv(conn, "COMMAND_ACK", where=lambda m: m.command == MAV.MAVLINK_MSG_ID_SET_MODE)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        assert next_heartbeat(conn).custom_mode == 12
        # WHEN DO_SET_MODE comes without the custom-mode flag THEN it is refused, not guessed
        assert set_mode(conn, 15, base=0).result == MAV.MAV_RESULT_FAILED


# --------------------------------------------------------------------------- streams and requests


def get_interval_us(conn, msg_id: int) -> int:
    conn.mav.command_long_send(1, 1, MAV.MAV_CMD_GET_MESSAGE_INTERVAL, 0, msg_id, 0, 0, 0, 0, 0, 0)
    return recv(conn, "MESSAGE_INTERVAL", where=lambda m: m.message_id == msg_id).interval_us


def measured_rate_hz(conn, kind: str = RATE_MSG, n: int = 41) -> float:
    """Rate of ``kind`` over ``n`` messages, on the vehicle clock (time_boot_ms)."""
    stamps = [recv(conn, kind).time_boot_ms for _ in range(n)]
    return (n - 1) / ((stamps[-1] - stamps[0]) / 1000.0)


def test_message_interval_is_honoured_reported_and_measured_on_the_vehicle_clock():
    with running_vehicle(small_config(), lockstep=True) as server:
        conn = client_for(server)
        # WHEN the rate message is set to 25 000 us (40 Hz, the fastest ArduPlane's default 50 Hz loop gives)
        ack = command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, RATE_ID, 25000)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        # THEN GET_MESSAGE_INTERVAL reports it
        assert get_interval_us(conn, RATE_ID) == 25000
        # AND so does REQUEST_MESSAGE(MESSAGE_INTERVAL, id), the current form of the GET
        ack = command(conn, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_MESSAGE_INTERVAL, RATE_ID)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        assert recv(conn, "MESSAGE_INTERVAL").interval_us == 25000
        # AND the measured rate over 2.5 s of vehicle time is 40 Hz
        recv(conn, RATE_MSG)
        assert measured_rate_hz(conn, n=101) == pytest.approx(40.0, rel=0.02)
        # WHEN it is disabled (-1) THEN none arrives over 1 s of vehicle time
        command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, RATE_ID, -1)
        start = recv(conn, "LOCAL_POSITION_NED").time_boot_ms
        count = 0
        while True:
            msg = recv(conn, [RATE_MSG, "LOCAL_POSITION_NED"])
            if msg.get_type() == RATE_MSG:
                count += 1
            elif msg.time_boot_ms - start >= 1000:
                break
        assert count == 0
        # WHEN 0 is asked THEN the default 10 Hz is back
        command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, RATE_ID, 0)
        assert get_interval_us(conn, RATE_ID) == 100000
        # WHEN a message the vehicle does not stream is asked for THEN UNSUPPORTED
        ack = command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_RAW_IMU, 100000)
        assert ack.result == MAV.MAV_RESULT_UNSUPPORTED


def test_ardupilot_refuses_message_rates_above_its_loop_rate_as_arduplane_does():
    # GIVEN the ardupilot profile at ArduPlane's default SCHED_LOOP_RATE (50 Hz), streaming
    # GLOBAL_POSITION_INT at its default 10 Hz. ArduPilot's rule (GCS_Common.cpp cap_message_interval):
    # no message faster than 0.8 x the loop rate, i.e. an interval of at least
    # 1e6 / 50 / 800 = 25 ms.
    with running_vehicle(small_config(), lockstep=True) as server:
        conn = client_for(server)
        conn.mav.param_request_read_send(1, 1, b"SCHED_LOOP_RATE", -1)
        assert recv(conn, "PARAM_VALUE", where=lambda m: m.param_id == "SCHED_LOOP_RATE").param_value == 50.0
        for hz in (100.0, 50.0, 41.0):
            # WHEN a faster rate is asked THEN DENIED, with ArduPlane's own words
            ack = command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, RATE_ID, 1e6 / hz)
            assert ack.result == MAV.MAV_RESULT_DENIED, hz
            assert statustexts_until(conn, "too fast")[-1] == (
                f"Requested rate for message ID {RATE_ID} too fast. Increase SCHED_LOOP_RATE")
            # AND the rate in force is left as it was: 10 Hz, reported and measured
            assert get_interval_us(conn, RATE_ID) == 100000
        assert measured_rate_hz(conn, n=21) == pytest.approx(10.0, rel=0.02)
        # WHEN SCHED_LOOP_RATE is raised by PARAM_SET THEN it is stored but waits for a reboot
        conn.mav.param_set_send(1, 1, b"SCHED_LOOP_RATE", 400.0, MAV.MAV_PARAM_TYPE_REAL32)
        assert recv(conn, "PARAM_VALUE", where=lambda m: m.param_id == "SCHED_LOOP_RATE").param_value == 400.0
        assert "after a reboot" in statustexts_until(conn, "after a reboot")[-1]
        ack = command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, RATE_ID, 1e6 / 100.0)
        assert ack.result == MAV.MAV_RESULT_DENIED


def test_a_faster_loop_rate_allows_faster_messages_down_to_the_simulation_step():
    # GIVEN SCHED_LOOP_RATE 400 (floor int(2500 us / 800) = 3 ms, 333 Hz) and a 10 ms step
    with running_vehicle(small_config(autopilot={"loop_rate_hz": 400}), lockstep=True) as server:
        conn = client_for(server)
        # WHEN 100 Hz is asked THEN ACCEPTED and measured
        ack = command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, RATE_ID, 10000)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        recv(conn, RATE_MSG)
        assert measured_rate_hz(conn, n=101) == pytest.approx(100.0, rel=0.02)
        # WHEN 2 ms is asked THEN DENIED (below the 3 ms floor); 3 ms is ACCEPTED by the
        # autopilot's rule, and the SITL, which cannot send faster than its step, says so
        ack = command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, RATE_ID, 2000)
        assert ack.result == MAV.MAV_RESULT_DENIED
        ack = command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, RATE_ID, 3000)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        assert "clamped to 10 ms" in statustexts_until(conn, "clamped")[-1]
        assert get_interval_us(conn, RATE_ID) == 10000


def test_px4_accepts_any_message_rate_and_ignores_request_data_stream():
    # GIVEN the px4 profile (MavlinkReceiver::set_message_interval has no loop-rate refusal)
    with running_vehicle(small_config(autopilot={"profile": "px4"}), lockstep=True) as server:
        conn = client_for(server)
        # WHEN 100 Hz is asked THEN ACCEPTED and measured at 100 Hz
        ack = command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, RATE_ID, 10000)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        recv(conn, RATE_MSG)
        assert measured_rate_hz(conn, n=101) == pytest.approx(100.0, rel=0.02)
        # WHEN a legacy REQUEST_DATA_STREAM asks for everything at 4 Hz THEN nothing changes
        conn.mav.request_data_stream_send(1, 1, MAV.MAV_DATA_STREAM_ALL, 4, 1)
        assert "REQUEST_DATA_STREAM ignored" in statustexts_until(conn, "REQUEST_DATA_STREAM")[-1]
        assert measured_rate_hz(conn, n=101) == pytest.approx(100.0, rel=0.02)
        # WHEN 1 kHz is asked THEN ACCEPTED too, and the SITL sends once per 10 ms step and says so
        ack = command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, RATE_ID, 1000)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        assert "clamped to 10 ms" in statustexts_until(conn, "clamped")[-1]
        # AND the HEARTBEAT rate cannot be set (PX4 answers FAILED)
        ack = command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_HEARTBEAT, 100000)
        assert ack.result == MAV.MAV_RESULT_FAILED


def test_a_ground_station_on_the_companions_port_replaces_its_rates_on_that_link_only():
    # GIVEN two clients of the same udpin port (a companion and a ground station joining
    # it, as the README suggests) and a third client on a second port of the vehicle
    with running_vehicle(small_config(), extra_links=["udpin:127.0.0.1:0"], lockstep=True) as server:
        companion = client_for(server, source_system=1)
        gcs = client_for(server, source_system=255)
        other = client_for(server, source_system=254, link=1)
        # WHEN the companion asks the rate message at 40 Hz THEN it gets 40 Hz, and so does the ground station
        ack = command(companion, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, RATE_ID, 25000)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        recv(companion, RATE_MSG)
        assert measured_rate_hz(companion) == pytest.approx(40.0, rel=0.03)
        # WHEN the ground station re-requests all streams at 4 Hz, as MAVProxy does
        gcs.mav.request_data_stream_send(1, 1, MAV.MAV_DATA_STREAM_ALL, 4, 1)
        # THEN the companion's stream falls to 4 Hz (ArduPilot's rates are per link)
        wait_for(lambda: measured_rate_hz(companion, n=2) < 10.0, HANG_S, "4 Hz")
        assert measured_rate_hz(companion, n=9) == pytest.approx(4.0, rel=0.02)
        assert get_interval_us(companion, RATE_ID) == 250000
        # AND the client of the other port keeps its default 10 Hz
        drain(other)
        assert measured_rate_hz(other, n=21) == pytest.approx(10.0, rel=0.03)
        drain(companion)
        # WHEN a stream group is asked faster than the loop allows THEN it is capped at the
        # loop's floor (25 ms), not refused (ArduPilot's stream rates are silently capped)
        gcs.mav.request_data_stream_send(1, 1, MAV.MAV_DATA_STREAM_POSITION, 100, 1)
        wait_for(lambda: get_interval_us(companion, RATE_ID) == 25000, HANG_S, "capped")
        # AND a stopped group stops
        gcs.mav.request_data_stream_send(1, 1, MAV.MAV_DATA_STREAM_POSITION, 0, 0)
        wait_for(lambda: get_interval_us(companion, RATE_ID) == -1, HANG_S, "stopped")


def test_request_message_answers_autopilot_version_and_home_position():
    cfg = small_config(home={"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0})
    with running_vehicle(cfg, lockstep=True) as server:
        conn = client_for(server)
        ack = command(conn, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        version = recv(conn, "AUTOPILOT_VERSION")
        assert version.capabilities & MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert version.capabilities & MAV.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        ack = command(conn, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        home = recv(conn, "HOME_POSITION")
        assert (home.latitude, home.longitude, home.altitude) == (473977420, 85455940, 488000)
        # a message it does not have is UNSUPPORTED, not silence
        ack = command(conn, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_RAW_IMU)
        assert ack.result == MAV.MAV_RESULT_UNSUPPORTED


def test_global_position_is_the_local_position_offset_from_the_configured_home():
    # GIVEN a home lat/lon and a start 100 m south of home, at 50 m
    cfg = small_config(home={"lat_deg": 40.0, "lon_deg": -111.0, "alt_amsl_m": 1400.0},
                       vehicle={"altitude_m": 50.0, "initial": {"position_ne_m": [-100.0, 30.0], "heading_deg": 90}})
    with running_vehicle(cfg, lockstep=True) as server:
        conn = client_for(server)
        local = recv(conn, "LOCAL_POSITION_NED")
        glob = recv(conn, "GLOBAL_POSITION_INT", where=lambda m: m.time_boot_ms == local.time_boot_ms)
        # THEN lat/lon differ from home by north/R and east/(R cos lat) (flat earth, R = 6378137 m)
        r = 6378137.0
        assert glob.lat / 1e7 == pytest.approx(40.0 + math.degrees(local.x / r), abs=2e-7)
        assert glob.lon / 1e7 == pytest.approx(-111.0 + math.degrees(local.y / (r * math.cos(math.radians(40.0)))),
                                               abs=2e-7)
        assert glob.relative_alt == pytest.approx(-local.z * 1000.0, abs=1.0)
        assert glob.alt == pytest.approx(1400_000 + glob.relative_alt, abs=1.0)
        # AND the aircraft is where the config put it, flying east at the configured airspeed
        assert local.x == pytest.approx(-100.0, abs=1.0)
        assert local.vy == pytest.approx(15.0, abs=0.1)


def test_system_time_streams_and_timesync_is_answered_on_the_vehicle_clock():
    with running_vehicle(small_config(), lockstep=True) as server:
        conn = client_for(server)
        a = recv(conn, "SYSTEM_TIME")
        b = recv(conn, "SYSTEM_TIME")
        assert b.time_boot_ms > a.time_boot_ms
        assert abs(a.time_unix_usec / 1e6 - time.time()) < 86400.0
        conn.mav.timesync_send(0, 123456789)
        reply = recv(conn, "TIMESYNC", where=lambda m: m.ts1 == 123456789)
        assert reply.tc1 > 0
        later = recv(conn, "ATTITUDE")
        assert reply.tc1 <= later.time_boot_ms * 1_000_000


# --------------------------------------------------------------------------- parameters


def test_params_are_listed_read_set_echoed_and_the_roll_limit_takes_effect():
    cfg = small_config(autopilot={"roll_limit_deg": 45.0, "guided_timeout_s": 3.0})
    with running_vehicle(cfg, lockstep=True) as server:
        conn = client_for(server)
        # WHEN the list is requested THEN every parameter comes, with the config's limits
        conn.mav.param_request_list_send(1, 1)
        first = recv(conn, "PARAM_VALUE")
        values = {first.param_id: first.param_value}
        while len(values) < first.param_count:
            p = recv(conn, "PARAM_VALUE")
            values[p.param_id] = p.param_value
        assert values["ROLL_LIMIT_DEG"] == 45.0
        assert values["GUIDED_TIMEOUT"] == 3.0
        # WHEN ROLL_LIMIT_DEG is set to 20 THEN PARAM_VALUE echoes 20
        conn.mav.param_set_send(1, 1, b"ROLL_LIMIT_DEG", 20.0, MAV.MAV_PARAM_TYPE_REAL32)
        assert recv(conn, "PARAM_VALUE", where=lambda m: m.param_id == "ROLL_LIMIT_DEG").param_value == 20.0
        # AND a 40 deg roll target in GUIDED only reaches 20 deg
        set_mode(conn, ARDUPLANE_MODES["GUIDED"])
        rolls = [math.degrees(m.roll) for m in stream_targets(conn, 3.0, roll_deg=40.0)]
        assert max(rolls) == pytest.approx(20.0, abs=0.05)
        # WHEN an out-of-range value is set THEN it is refused, explained and the value kept
        conn.mav.param_set_send(1, 1, b"ROLL_LIMIT_DEG", 200.0, MAV.MAV_PARAM_TYPE_REAL32)
        assert recv(conn, "PARAM_VALUE", where=lambda m: m.param_id == "ROLL_LIMIT_DEG").param_value == 20.0
        assert "ROLL_LIMIT_DEG" in statustexts_until(conn, "refused")[-1]
        # WHEN an unknown parameter is read THEN a STATUSTEXT names it
        conn.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
        statustexts_until(conn, "NO_SUCH_PARAM")
        # AND reading by index works
        conn.mav.param_request_read_send(1, 1, b"", 1)
        assert recv(conn, "PARAM_VALUE", where=lambda m: m.param_index == 1).param_id == "GUIDED_TIMEOUT"


# --------------------------------------------------------------------------- attitude targets


def test_roll_only_target_flies_in_guided_with_the_autopilot_holding_altitude_and_airspeed():
    cfg = small_config(autopilot={"roll_limit_deg": 45.0, "roll_time_constant_s": 0.3})
    with running_vehicle(cfg, lockstep=True) as server:
        conn = client_for(server)
        # GIVEN AUTO WHEN a roll target arrives THEN it is refused and the refusal said
        send_target(conn, roll_deg=30.0)
        assert "GUIDED only" in statustexts_until(conn, "GUIDED only")[-1]
        # GIVEN GUIDED WHEN 30 deg roll-only targets stream for 3 s (10 time constants)
        set_mode(conn, ARDUPLANE_MODES["GUIDED"])
        seen = stream_targets(conn, 3.0, roll_deg=30.0)
        # THEN roll settles at 30 deg
        assert math.degrees(seen[-1].roll) == pytest.approx(30.0, abs=0.2)
        # AND the heading turns at g/V tan(30 deg) (eq 1), measured from the yaw angles over the last second
        b = seen[-1]
        a = next(m for m in seen if m.time_boot_ms >= b.time_boot_ms - 1000)
        psi_dot = 9.80665 / 15.0 * math.tan(math.radians(30.0))
        measured = math.remainder(b.yaw - a.yaw, math.tau) / ((b.time_boot_ms - a.time_boot_ms) / 1000.0)
        assert measured == pytest.approx(psi_dot, rel=0.01)
        # AND rollspeed/pitchspeed/yawspeed are the body rates a gyro reads in a level turn,
        # as on ArduPilot and PX4: p = 0, q = psi_dot sin(phi), r = psi_dot cos(phi) (not the
        # Euler rates 0, 0, psi_dot), though the pitch angle does not change
        phi = b.roll
        assert b.rollspeed == pytest.approx(0.0, abs=1e-3)
        assert b.pitchspeed == pytest.approx(psi_dot * math.sin(phi), rel=0.01)
        assert b.yawspeed == pytest.approx(psi_dot * math.cos(phi), rel=0.01)
        assert b.pitch == pytest.approx(a.pitch, abs=1e-4)
        # AND the autopilot's own hold keeps 50 m and 15 m/s
        hud = recv(conn, "VFR_HUD")
        glob = recv(conn, "GLOBAL_POSITION_INT")
        assert hud.airspeed == pytest.approx(15.0, abs=0.05)
        assert glob.relative_alt / 1000.0 == pytest.approx(50.0, abs=0.1)
        # AND 254 (thrust-body bit too) is roll only as well
        seen = stream_targets(conn, 2.0, roll_deg=-10.0, type_mask=254)
        assert math.degrees(seen[-1].roll) == pytest.approx(-10.0, abs=0.2)


@pytest.mark.parametrize(
    ("target", "reason"),
    [
        ({"q": (math.nan, 0.0, 0.0, 0.0)}, "not finite"),
        ({"q": (0.5, 0.0, 0.0, 0.0)}, "malformed quaternion"),
        ({"q": (0.0, 0.0, 0.0, 0.0)}, "malformed quaternion"),
        ({"type_mask": 199}, "selects no"),
        ({"roll_deg": 170.0}, "inverted"),
        ({"type_mask": 7, "thrust": 5.0}, "outside [0, 1]"),
        ({"type_mask": 7, "thrust": math.nan}, "thrust nan"),
    ],
)
def test_every_rejected_target_is_reported_and_the_last_good_one_kept(target, reason):
    with running_vehicle(small_config(), lockstep=True) as server:
        conn = client_for(server)
        set_mode(conn, ARDUPLANE_MODES["GUIDED"])
        stream_targets(conn, 1.5, roll_deg=20.0)
        # WHEN a bad target arrives THEN a STATUSTEXT says why
        send_target(conn, **target)
        assert reason in statustexts_until(conn, reason)[-1]
        # AND the aircraft still flies the last good roll
        assert math.degrees(recv(conn, "ATTITUDE").roll) == pytest.approx(20.0, abs=0.3)


def test_guided_timeout_holds_the_last_roll_then_loiters_about_the_guided_point():
    cfg = small_config(autopilot={"guided_timeout_s": 3.0, "loiter_radius_m": 60.0})
    with running_vehicle(cfg, lockstep=True) as server:
        conn = client_for(server)
        entry = recv(conn, "LOCAL_POSITION_NED")
        set_mode(conn, ARDUPLANE_MODES["GUIDED"])
        guided_point = recv(conn, "LOCAL_POSITION_NED")
        last = stream_targets(conn, 1.0, roll_deg=10.0)[-1]
        # WHEN targets stop THEN the roll is held for GUIDED_TIMEOUT
        texts = []
        att = last  # an ATTITUDE-stamped message, in case a STATUSTEXT comes first
        while True:
            msg = recv(conn, ["ATTITUDE", "STATUSTEXT"])
            if msg.get_type() == "STATUSTEXT":
                texts.append((msg.text, att.time_boot_ms))
                if "loitering" in msg.text:
                    break
                continue
            att = msg
            if att.time_boot_ms - last.time_boot_ms < 2900:
                assert math.degrees(att.roll) == pytest.approx(10.0, abs=0.2)
        # AND then the vehicle says it loiters, about 3 s after the last target
        text, at_ms = texts[-1]
        assert (at_ms - last.time_boot_ms) / 1000.0 == pytest.approx(3.0, abs=0.1)
        # AND it stays in GUIDED (it does not resume AUTO) and circles the guided point
        assert next_heartbeat(conn).custom_mode == 15
        start = recv(conn, "LOCAL_POSITION_NED").time_boot_ms
        distances = []
        while True:
            pos = recv(conn, "LOCAL_POSITION_NED")
            if pos.time_boot_ms - start > 80_000:
                break
            if pos.time_boot_ms - start > 50_000:
                distances.append(math.hypot(pos.x - guided_point.x, pos.y - guided_point.y))
        assert min(distances) == pytest.approx(60.0, rel=0.1)
        assert max(distances) == pytest.approx(60.0, rel=0.1)
        assert abs(entry.x - guided_point.x) < 5.0  # the guided point is where GUIDED was entered


# --------------------------------------------------------------------------- the px4 profile


PX4_OFFBOARD = 6 << 16
PX4_LOITER = (4 << 16) | (3 << 24)


def px4_config(**sections):
    return small_config(autopilot={"profile": "px4", "guided_timeout_s": 1.0}, **sections)


def test_px4_profile_offboard_needs_the_stream_and_falls_back_to_loiter_when_it_stops():
    with running_vehicle(px4_config(), lockstep=True) as server:
        conn = client_for(server)
        hb = recv(conn, "HEARTBEAT")
        assert hb.autopilot == MAV.MAV_AUTOPILOT_PX4
        assert conn.flightmode == "MISSION"
        # WHEN OFFBOARD is asked for with no setpoint stream THEN it is rejected for now
        ack = set_mode(conn, 6, base=MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        assert ack.result == MAV.MAV_RESULT_TEMPORARILY_REJECTED
        # WHEN attitude + thrust targets (type_mask 7) stream first THEN OFFBOARD is accepted
        stream_targets(conn, 0.5, roll_deg=15.0, type_mask=7, thrust=0.5)
        send_target(conn, roll_deg=15.0, type_mask=7, thrust=0.5)
        assert set_mode(conn, 6).result == MAV.MAV_RESULT_ACCEPTED
        assert next_heartbeat(conn).custom_mode == PX4_OFFBOARD
        assert conn.flightmode == "OFFBOARD"
        seen = stream_targets(conn, 2.0, roll_deg=15.0, type_mask=7, thrust=0.5)
        assert math.degrees(seen[-1].roll) == pytest.approx(15.0, abs=0.3)
        # AND roll-only 198 is a body-rate setpoint to PX4: refused here, with the reason
        send_target(conn, roll_deg=15.0, type_mask=ROLL_ONLY)
        statustexts_until(conn, "body-rate")
        # WHEN the stream stops THEN after COM_OF_LOSS_T (1 s) it holds: LOITER, and says so
        statustexts_until(conn, "offboard signal lost")
        assert next_heartbeat(conn).custom_mode == PX4_LOITER
        assert conn.flightmode == "LOITER"


def test_px4_altitude_and_airspeed_follow_commanded_pitch_and_thrust():
    # GIVEN the px4 profile (OFFBOARD: no autopilot hold) on an airframe of the test's own:
    # trim throttle 0.6 holds 15 m/s level, full throttle adds 6 m/s^2 (sitl.dynamics' model)
    trim_throttle, accel_m_s2, trim_m_s = 0.6, 6.0, 15.0
    cfg = px4_config(sim={"airframe_trim_throttle": trim_throttle, "airframe_full_throttle_accel_m_s2": accel_m_s2})
    with running_vehicle(cfg, lockstep=True) as server:
        conn = client_for(server)
        stream_targets(conn, 0.3, pitch_deg=8.0, type_mask=7, thrust=1.0)
        assert set_mode(conn, 6).result == MAV.MAV_RESULT_ACCEPTED
        # WHEN pitch 8 deg at full thrust for 3 s (pitch settled) THEN it climbs at h_dot = V sin(8 deg)
        seen = stream_targets(conn, 3.0, also=("VFR_HUD",), pitch_deg=8.0, type_mask=7, thrust=1.0)
        hud = [m for m in seen if m.get_type() == "VFR_HUD"][-1]
        assert hud.climb == pytest.approx(hud.airspeed * math.sin(math.radians(8.0)), rel=0.01)
        # WHEN level at zero thrust THEN drag alone slows it, V_dot = -k V^2 with
        # k = a_T delta_trim / V_trim^2, so V(t + T) = V(t) / (1 + k V(t) T), and altitude stays
        seen = stream_targets(conn, 4.0, also=("VFR_HUD",), pitch_deg=0.0, type_mask=7, thrust=0.0)
        huds = [m for m in seen if m.get_type() == "VFR_HUD"][-5:]  # 4 Hz: the last 1 s, pitch level by then
        k = accel_m_s2 * trim_throttle / trim_m_s**2
        v1 = huds[0].airspeed
        assert huds[-1].airspeed == pytest.approx(v1 / (1.0 + k * v1 * 1.0), rel=0.005)
        # AND from the climb's V0 it slowed at least as drag alone would over the 2.75 s
        # (or more) before the last second: the settling pitch only adds g sin(theta)
        v0 = hud.airspeed
        assert v1 < v0 / (1.0 + k * v0 * 2.75)
        assert abs(huds[-1].climb) < 0.05


@pytest.mark.parametrize("scene", ["flat", "textured"])
def test_mjpeg_view_serves_the_camera_to_a_browser(scene):
    import urllib.error
    import urllib.request

    import cv2
    import numpy as np

    def still() -> bytes | None:
        try:
            return urllib.request.urlopen(base + "/frame.jpg", timeout=HANG_S).read()
        except urllib.error.HTTPError as err:  # 503 until the first frame is drawn
            assert err.code == 503
            return None

    # GIVEN the vehicle with its MJPEG view on a free port (640 x 480 camera), flying
    # level at 50 m (the horizon across the middle of the view) over the chosen scene
    config = small_config(camera={"width_px": 640, "height_px": 480, "scene": scene})
    with running_vehicle(config, speedup=1, mjpeg_port=0) as server:
        base = f"http://127.0.0.1:{server.mjpeg.port}"
        # THEN the page embeds the stream, a still is a 640 x 480 JPEG, and the stream is multipart JPEG
        page = urllib.request.urlopen(base + "/", timeout=HANG_S).read()
        assert b"/stream.mjpg" in page
        image = cv2.imdecode(np.frombuffer(wait_for(still, HANG_S, "a still"), np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (480, 640, 3)
        # AND it shows the scene: the ground (the bottom 200 rows) one shade when flat,
        # fields and roads when textured
        ground_spread = float(image[280:].reshape(-1, 3).std(axis=0).max())  # per colour channel
        assert ground_spread < 1.0 if scene == "flat" else ground_spread > 5.0
        with urllib.request.urlopen(base + "/stream.mjpg", timeout=HANG_S) as stream:
            assert "multipart/x-mixed-replace" in stream.headers["Content-Type"]
            head = stream.read(200)
        assert b"--frame" in head and b"Content-Type: image/jpeg" in head
        # AND an unknown path is a 404 that says what exists
        try:
            urllib.request.urlopen(base + "/nope", timeout=HANG_S)
            raise AssertionError("expected a 404")
        except urllib.error.HTTPError as err:
            assert err.code == 404
