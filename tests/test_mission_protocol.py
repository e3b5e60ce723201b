"""The SITL's mission protocol state machine (sitl.mission_protocol), without sockets.

The host is the real simulated autopilot (sitl.autopilot.SimAutopilot), so uploads
land in the mission AUTO flies. Each expected MISSION_ACK result is what the real
autopilot's source answers (ArduPilot MissionItemProtocol.cpp, PX4
mavlink_mission.cpp), cited in sitl/mission_protocol.py.
"""

from __future__ import annotations

import math

import pytest

from sitl import autopilot as ap
from sitl import profiles
from sitl.mission import home_item, waypoint_item
from sitl.mission_protocol import (
    ARDUPILOT_RETRY_S,
    ARDUPILOT_UPLOAD_TIMEOUT_S,
    MAV,
    PX4_RETRY_S,
    PX4_TIMEOUT_S,
    MissionItem,
    MissionProtocol,
    Sender,
)
from tests.mavlink_support import small_config

GCS = Sender("link-a", 255, 190)
OTHER = Sender("link-b", 254, 1)
HOME = {"lat_deg": 40.0, "lon_deg": -111.0, "alt_amsl_m": 1400.0}


def setup(profile: str):
    cfg = small_config(home=HOME, mission={"waypoints_ne_m": [[500.0, 0.0], [500.0, 500.0]]})
    autopilot = ap.SimAutopilot(cfg, profiles.PROFILES[profile])
    return autopilot, MissionProtocol(profile, autopilot.auto)


def wps(n: int, first_seq: int) -> list[MissionItem]:
    """n waypoints 0.001 deg apart north of home at 60 m, seq from first_seq."""
    return [waypoint_item(first_seq + i, 40.0 + 0.001 * (i + 1), -111.0, 60.0) for i in range(n)]


def mission_for(profile: str, n: int) -> list[MissionItem]:
    """What a ground station uploads: ArduPilot wants home first."""
    if profile == "ardupilot":
        return [home_item(small_config(home=HOME).home), *wps(n, 1)]
    return wps(n, 0)


def types(replies) -> list[str]:
    return [m.get_type() for _, m in replies.messages]


def only(replies, kind: str):
    found = [m for _, m in replies.messages if m.get_type() == kind]
    assert len(found) == 1, types(replies)
    return found[0]


def count_msg(n: int, mission_type: int = 0):
    return MAV.MAVLink_mission_count_message(1, 1, n, mission_type)


def item_msg(item: MissionItem):
    return item.to_message(1, 1)


def request_msg(profile: str):
    return "MISSION_REQUEST" if profile == "ardupilot" else "MISSION_REQUEST_INT"


def upload(proto: MissionProtocol, items: list[MissionItem], t: float = 0.0, sender: Sender = GCS):
    """Answer every request in order; returns the last replies."""
    out = proto.handle(count_msg(len(items)), sender, t)
    for item in items:
        req = only(out, request_msg("ardupilot" if proto.ardupilot else "px4"))
        assert req.seq == item.seq
        out = proto.handle(item_msg(item), sender, t)
    return out


def download(proto: MissionProtocol, t: float = 0.0) -> list[MissionItem]:
    out = proto.handle(MAV.MAVLink_mission_request_list_message(1, 1, 0), GCS, t)
    n = only(out, "MISSION_COUNT").count
    items = []
    for seq in range(n):
        out = proto.handle(MAV.MAVLink_mission_request_int_message(1, 1, seq, 0), GCS, t)
        items.append(MissionItem.from_message(only(out, "MISSION_ITEM_INT")))
    proto.handle(MAV.MAVLink_mission_ack_message(1, 1, MAV.MAV_MISSION_ACCEPTED, 0), GCS, t)
    return items


def same_but_flags(a: MissionItem, b: MissionItem) -> bool:
    return (a.seq, a.frame, a.command, a.param1, a.param2, a.param3, a.param4, a.x, a.y, a.z) == (
        b.seq, b.frame, b.command, b.param1, b.param2, b.param3, b.param4, b.x, b.y, b.z)


# --------------------------------------------------------------------------- upload / download


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
def test_upload_then_download_gives_the_mission_back_and_auto_flies_it(profile):
    autopilot, proto = setup(profile)
    items = mission_for(profile, 3)
    # WHEN a ground station uploads 3 waypoints (plus home on ArduPilot)
    out = upload(proto, items)
    # THEN the last item is answered by MISSION_ACK ACCEPTED, to the uploader
    ack = only(out, "MISSION_ACK")
    assert ack.type == MAV.MAV_MISSION_ACCEPTED and (ack.target_system, ack.target_component) == (255, 190)
    assert out.messages[-1][0] == "link-a"
    # AND a download returns the same items
    back = download(proto)
    assert len(back) == len(items)
    assert all(same_but_flags(a, b) for a, b in zip(back, items, strict=True))
    # AND the autopilot's mission is the upload: its current leg is the first waypoint, 0.001 deg
    # (111.3 m on the WGS-84 equatorial radius) north of home at 60 m
    leg = autopilot.mission.leg()
    assert leg.seq == (1 if profile == "ardupilot" else 0)
    assert leg.target_ne_m[0] == pytest.approx(math.radians(0.001) * 6378137.0, abs=0.01)
    assert leg.altitude_m == 60.0


def test_ardupilot_download_item_0_is_home_whatever_was_uploaded_there():
    autopilot, proto = setup("ardupilot")
    # GIVEN an upload whose item 0 is not home
    wrong_home = waypoint_item(0, 10.0, 10.0, 5.0)
    upload(proto, [wrong_home, *wps(2, 1)])
    # WHEN it is downloaded THEN item 0 is the config's home, absolute altitude
    item0 = download(proto)[0]
    assert (item0.x, item0.y, item0.z, item0.frame) == (400000000, -1110000000, 1400.0, MAV.MAV_FRAME_GLOBAL)


def test_px4_download_flags_the_current_item_and_ardupilot_sets_autocontinue():
    _, proto = setup("px4")
    items = wps(3, 0)
    items[1] = MissionItem(1, items[1].frame, items[1].command, 1, 0, 0, 0, 0, 0, items[1].x, items[1].y, 60.0)
    upload(proto, items)
    # THEN PX4's current is the item flagged current in the upload, and it keeps autocontinue
    back = download(proto)
    assert [b.current for b in back] == [0, 1, 0]
    assert back[1].autocontinue == 0


def test_ardupilot_answers_the_legacy_mission_request_with_mission_item_and_a_warning_once():
    _, proto = setup("ardupilot")
    # WHEN a client asks item 1 twice with the legacy MISSION_REQUEST
    out1 = proto.handle(MAV.MAVLink_mission_request_message(1, 1, 1, 0), GCS, 0.0)
    out2 = proto.handle(MAV.MAVLink_mission_request_message(1, 1, 1, 0), GCS, 0.0)
    # THEN each is answered by MISSION_ITEM in float degrees (as ArduPilot's handle_mission_request)
    item = only(out1, "MISSION_ITEM")
    assert item.x == pytest.approx(40.0 + math.degrees(500.0 / 6378137.0), abs=1e-6)
    assert types(out2) == ["MISSION_ITEM"]
    # AND the warning comes once
    assert out1.texts == [(MAV.MAV_SEVERITY_WARNING, "got MISSION_REQUEST; use MISSION_REQUEST_INT!")]
    assert out2.texts == []


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
def test_count_zero_clears_and_fence_and_rally_are_empty(profile):
    autopilot, proto = setup(profile)
    out = proto.handle(count_msg(0), GCS, 0.0)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_ACCEPTED
    assert len(autopilot.mission.items) == 0
    # fence: an empty list to download, an upload UNSUPPORTED
    out = proto.handle(MAV.MAVLink_mission_request_list_message(1, 1, MAV.MAV_MISSION_TYPE_FENCE), GCS, 0.0)
    assert only(out, "MISSION_COUNT").count == 0
    out = proto.handle(count_msg(3, MAV.MAV_MISSION_TYPE_RALLY), GCS, 0.0)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_UNSUPPORTED


# --------------------------------------------------------------------------- retries and timeouts


def test_ardupilot_re_requests_every_second_then_cancels_after_8_s_of_silence():
    _, proto = setup("ardupilot")
    out = proto.handle(count_msg(3), GCS, 10.0)
    assert only(out, "MISSION_REQUEST").seq == 0
    # WHEN nothing comes: no re-request before 1 s, one just after
    assert proto.tick(10.0 + ARDUPILOT_RETRY_S - 0.01).messages == []
    again = proto.tick(10.0 + ARDUPILOT_RETRY_S + 0.01)
    assert only(again, "MISSION_REQUEST").seq == 0
    # AND an item resets the silence clock: 7.9 s after it the upload still runs
    proto.handle(item_msg(mission_for("ardupilot", 2)[0]), GCS, 12.0)
    assert only(proto.tick(12.0 + ARDUPILOT_UPLOAD_TIMEOUT_S - 0.1), "MISSION_REQUEST").seq == 1
    # THEN past 8 s it is cancelled with OPERATION_CANCELLED to the uploader and a STATUSTEXT
    out = proto.tick(12.0 + ARDUPILOT_UPLOAD_TIMEOUT_S + 0.01)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_OPERATION_CANCELLED
    assert out.texts == [(MAV.MAV_SEVERITY_WARNING, "Mission upload timeout")]
    assert not proto.uploading
    assert proto.tick(30.0).messages == []


def test_px4_re_requests_every_250_ms_and_gives_up_after_5_s_without_an_ack():
    _, proto = setup("px4")
    proto.handle(count_msg(2), GCS, 0.0)
    t, requests = 0.0, 0
    while t < PX4_TIMEOUT_S - 0.05:  # bounded: 5 s of 10 ms ticks
        t += 0.01
        requests += len(proto.tick(t).messages)
    # THEN one re-request per 250 ms (19 in 4.95 s: each after more than 250 ms)
    assert requests == int((PX4_TIMEOUT_S - 0.05) / (PX4_RETRY_S + 0.01))
    out = proto.tick(PX4_TIMEOUT_S + 0.01)
    assert out.messages == [] and out.texts == [(MAV.MAV_SEVERITY_CRITICAL, "Operation timeout")]
    assert not proto.uploading


def test_px4_download_times_out_and_a_new_one_can_start():
    _, proto = setup("px4")
    proto.handle(MAV.MAVLink_mission_request_list_message(1, 1, 0), GCS, 0.0)
    # another client is ignored while the download runs
    out = proto.handle(MAV.MAVLink_mission_request_list_message(1, 1, 0), OTHER, 1.0)
    assert out.messages == [] and "already active" in out.texts[0][1]
    assert proto.tick(PX4_TIMEOUT_S + 0.01).texts == [(MAV.MAV_SEVERITY_CRITICAL, "Operation timeout")]
    out = proto.handle(MAV.MAVLink_mission_request_list_message(1, 1, 0), OTHER, 6.0)
    assert only(out, "MISSION_COUNT").count == 2


# --------------------------------------------------------------------------- sequence and count errors


def test_ardupilot_out_of_sequence_item_is_invalid_sequence_and_the_upload_goes_on():
    autopilot, proto = setup("ardupilot")
    items = mission_for("ardupilot", 2)
    proto.handle(count_msg(3), GCS, 0.0)
    # WHEN item 2 comes when 0 was asked
    out = proto.handle(item_msg(items[2]), GCS, 0.0)
    # THEN INVALID_SEQUENCE, and the upload still asks for 0 and completes
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_INVALID_SEQUENCE
    assert proto.uploading
    out = upload(proto, items)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_ACCEPTED
    assert len(autopilot.mission.items) == 3


def test_px4_ignores_an_out_of_sequence_item_and_re_requests_the_expected_one():
    _, proto = setup("px4")
    items = wps(2, 0)
    proto.handle(count_msg(2), GCS, 0.0)
    out = proto.handle(item_msg(items[1]), GCS, 0.1)
    assert out.messages == []
    assert only(proto.tick(0.1 + PX4_RETRY_S + 0.01), "MISSION_REQUEST_INT").seq == 0


@pytest.mark.parametrize(("profile", "result"), [("ardupilot", MAV.MAV_MISSION_DENIED),
                                                   ("px4", MAV.MAV_MISSION_ERROR)])
def test_a_second_uploader_is_refused_while_one_uploads(profile, result):
    _, proto = setup(profile)
    proto.handle(count_msg(3), GCS, 0.0)
    out = proto.handle(count_msg(2), OTHER, 0.1)
    ack = only(out, "MISSION_ACK")
    assert ack.type == result and ack.target_system == OTHER.system
    assert out.messages[0][0] == "link-b"
    assert proto.uploading


def test_ardupilot_refuses_downloads_during_an_upload_and_the_same_sender_may_restart():
    _, proto = setup("ardupilot")
    proto.handle(count_msg(3), GCS, 0.0)
    out = proto.handle(MAV.MAVLink_mission_request_list_message(1, 1, 0), OTHER, 0.0)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_DENIED
    # WHEN the uploader sends a new, smaller count THEN the upload restarts at 0 with it
    out = upload(proto, mission_for("ardupilot", 1))
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_ACCEPTED


def test_px4_repeated_count_before_the_first_item_asks_again_later_is_busy():
    _, proto = setup("px4")
    items = wps(3, 0)
    proto.handle(count_msg(3), GCS, 0.0)
    assert only(proto.handle(count_msg(3), GCS, 0.1), "MISSION_REQUEST_INT").seq == 0
    proto.handle(item_msg(items[0]), GCS, 0.2)
    out = proto.handle(count_msg(3), GCS, 0.3)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_ERROR
    assert out.texts == [(MAV.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: Busy")]


@pytest.mark.parametrize(("profile", "limit"), [("ardupilot", 724), ("px4", 500)])
def test_a_mission_too_big_is_no_space(profile, limit):
    autopilot, proto = setup(profile)
    before = list(autopilot.mission.items)
    out = proto.handle(count_msg(limit + 1), GCS, 0.0)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_NO_SPACE
    assert not proto.uploading and autopilot.mission.items == before
    # the limit itself is accepted: the first item is asked for
    assert only(proto.handle(count_msg(limit), GCS, 0.0), request_msg(profile)).seq == 0


def test_download_past_the_end():
    # ArduPilot: MISSION_COUNT again, then INVALID_SEQUENCE
    _, proto = setup("ardupilot")
    out = proto.handle(MAV.MAVLink_mission_request_int_message(1, 1, 3, 0), GCS, 0.0)
    assert types(out) == ["MISSION_COUNT", "MISSION_ACK"]
    assert out.messages[0][1].count == 3 and out.messages[1][1].type == MAV.MAV_MISSION_INVALID_SEQUENCE
    # PX4: a request out of order ends the download with ERROR
    _, proto = setup("px4")
    proto.handle(MAV.MAVLink_mission_request_list_message(1, 1, 0), GCS, 0.0)
    out = proto.handle(MAV.MAVLink_mission_request_int_message(1, 1, 1, 0), GCS, 0.0)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_ERROR
    assert proto.handle(MAV.MAVLink_mission_request_int_message(1, 1, 0, 0), GCS, 0.0).messages == []


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
def test_bad_items_get_the_autopilots_result_and_end_the_upload(profile):
    autopilot, proto = setup(profile)
    good = mission_for(profile, 1)
    n = len(good) + 1
    cases = [
        (MissionItem(0, 0, 9999, 0, 1, 0, 0, 0, 0, 0, 0, 0), MAV.MAV_MISSION_UNSUPPORTED),
        (MissionItem(0, MAV.MAV_FRAME_LOCAL_NED, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0), MAV.MAV_MISSION_UNSUPPORTED_FRAME),
        (MissionItem(0, 3, 16, 0, 1, 0, 0, 0, 0, 950_000_000, 0, 50), MAV.MAV_MISSION_INVALID_PARAM5_X),
        (MissionItem(0, 3, 16, 0, 1, math.nan, 0, 0, 0, 0, 0, 50), MAV.MAV_MISSION_INVALID_PARAM1),
    ]
    for bad, result in cases:
        # GIVEN a good mission stored; WHEN an upload's last item is bad
        upload(proto, good)
        bad = MissionItem(len(good), *[getattr(bad, f) for f in MissionItem.__slots__[1:]])
        proto.handle(count_msg(n), GCS, 0.0)
        for item in good:
            proto.handle(item_msg(item), GCS, 0.0)
        out = proto.handle(item_msg(bad), GCS, 0.0)
        assert only(out, "MISSION_ACK").type == result
        assert not proto.uploading
        assert len(autopilot.mission.items) == len(good)  # the mission stored before stays


def test_an_item_outside_an_upload_is_error():
    for profile in ("ardupilot", "px4"):
        _, proto = setup(profile)
        out = proto.handle(item_msg(wps(1, 0)[0]), GCS, 0.0)
        assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_ERROR


def test_px4_acks_a_repeated_last_item_after_the_upload():
    _, proto = setup("px4")
    items = wps(2, 0)
    upload(proto, items)
    out = proto.handle(item_msg(items[1]), GCS, 0.5)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_ACCEPTED


# --------------------------------------------------------------------------- clear and current


def test_ardupilot_clear_is_error_while_auto_runs_and_accepted_outside_it():
    autopilot, proto = setup("ardupilot")
    assert autopilot.mode.name == "AUTO"
    out = proto.handle(MAV.MAVLink_mission_clear_all_message(1, 1, 0), GCS, 0.0)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_ERROR
    assert len(autopilot.mission.items) == 3
    autopilot.request_mode("LOITER")
    out = proto.handle(MAV.MAVLink_mission_clear_all_message(1, 1, 0), GCS, 0.0)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_ACCEPTED
    assert only(proto.handle(MAV.MAVLink_mission_request_list_message(1, 1, 0), GCS, 0.0),
                "MISSION_COUNT").count == 0


def test_px4_clear_is_accepted_in_mission_mode():
    autopilot, proto = setup("px4")
    out = proto.handle(MAV.MAVLink_mission_clear_all_message(1, 1, 0), GCS, 0.0)
    assert only(out, "MISSION_ACK").type == MAV.MAV_MISSION_ACCEPTED
    assert autopilot.mission.items == []


def test_set_current():
    # ArduPilot: MISSION_CURRENT echoes the seq; out of range: no answer
    autopilot, proto = setup("ardupilot")
    out = proto.handle(MAV.MAVLink_mission_set_current_message(1, 1, 2), GCS, 0.0)
    assert only(out, "MISSION_CURRENT").seq == 2 and autopilot.mission.current == 2
    assert proto.handle(MAV.MAVLink_mission_set_current_message(1, 1, 3), GCS, 0.0).messages == []
    assert autopilot.mission.current == 2
    # PX4: no reply message (the stream reports the change); out of range says so
    autopilot, proto = setup("px4")
    out = proto.handle(MAV.MAVLink_mission_set_current_message(1, 1, 1), GCS, 0.0)
    assert out.messages == [] and autopilot.mission.current == 1
    out = proto.handle(MAV.MAVLink_mission_set_current_message(1, 1, 5), GCS, 0.0)
    assert out.texts == [(MAV.MAV_SEVERITY_CRITICAL, "WPM: WP CURR CMD: Not in list")]
    assert autopilot.mission.current == 1


def test_ardupilot_guided_goto_item_is_honoured_in_guided_only():
    autopilot, proto = setup("ardupilot")
    goto = MissionItem(0, 3, 16, 2, 0, 0, 0, 0, 0, 400010000, -1110000000, 80.0)
    assert only(proto.handle(item_msg(goto), GCS, 0.0), "MISSION_ACK").type == MAV.MAV_MISSION_ERROR
    autopilot.request_mode("GUIDED")
    assert only(proto.handle(item_msg(goto), GCS, 0.0), "MISSION_ACK").type == MAV.MAV_MISSION_ACCEPTED
    assert autopilot.nav.orbit_center[0] == pytest.approx(math.radians(0.001) * 6378137.0, abs=0.01)
    assert autopilot.altitude_ref_m == 80.0
