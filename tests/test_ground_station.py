"""What a ground station sees of the companion (issue 10 part 3; companion.ground).

The pure parts (STATUSTEXT chunks, the rate limit, the values' schedule) are checked
without sockets. Then a real `sitl serve` (lockstep) and a real `companion run` fly one
cylinder, with a pymavlink ground station listening on the vehicle's second port: the
vehicle forwards what the companion broadcasts, as ArduPilot's MAVLink routing does.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import time
from pathlib import Path

import pytest
import yaml

from companion.control import ControlState
from companion.ground import (
    CONTROL_STATE_NUMBERS,
    MAX_CHUNKS,
    NAV_MODE_NUMBERS,
    PREFIX,
    SEVERITY_NOTICE,
    STATUSTEXT_CHARS,
    VALUE_NAMES,
    GroundReport,
    GroundValues,
    TextLimiter,
    statustext_chunks,
)
from companion.link.base import LinkError
from companion.messages import Measurement, ObstacleKind, ObstacleObservation, RollSetpoint
from companion.navigation import BrainOutput, Mode
from tests.mavlink_support import MAV, served_with_ground_station

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"
ENV = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
COMPANION = (1, MAV.MAV_COMP_ID_ONBOARD_COMPUTER)


# --------------------------------------------------------------------------- pure parts


def test_a_text_that_fits_is_one_statustext_and_a_longer_one_is_full_chunks_then_a_short_one():
    assert statustext_chunks("in control: took control in GUIDED") == ["in control: took control in GUIDED"]
    assert statustext_chunks("x" * STATUSTEXT_CHARS) == ["x" * STATUSTEXT_CHARS]
    text = "".join(chr(ord("a") + i % 26) for i in range(120))
    chunks = statustext_chunks(text)
    assert [len(c) for c in chunks] == [50, 50, 20] and "".join(chunks) == text
    # a text filling its chunks exactly ends with an empty chunk: receivers wait for a short one
    assert statustext_chunks("y" * 100) == ["y" * 50, "y" * 50, ""]
    # beyond MAX_CHUNKS the text is cut, said with "...", and the last chunk is still short
    long = statustext_chunks("z" * 1000)
    assert len(long) == MAX_CHUNKS and len(long[-1]) < STATUSTEXT_CHARS and "".join(long).endswith("...")


def test_the_text_limit_passes_a_burst_then_the_sustained_rate_and_counts_the_rest():
    limiter = TextLimiter(rate_hz=2.0, burst=3)
    assert [limiter.allow(10.0) for _ in range(4)] == [True, True, True, False]
    assert limiter.skipped == 1
    assert limiter.allow(10.2) is False  # 0.4 of a token back
    assert limiter.allow(10.5) is True   # one token back after 1 / rate_hz
    assert limiter.skipped == 2
    assert [limiter.allow(100.0) for _ in range(4)] == [True, True, True, False]  # the bucket refills to the burst only


class Link:
    """Records what the report sends."""

    def __init__(self) -> None:
        self.texts: list[tuple[int, str, int, int]] = []
        self.values: list[tuple[float, str, float]] = []

    async def send_statustext(self, severity: int, text: str, text_id: int, chunk_seq: int) -> None:
        self.texts.append((severity, text, text_id, chunk_seq))

    async def send_named_float(self, time_s: float, name: str, value: float) -> None:
        self.values.append((time_s, name, value))


def test_the_report_sends_what_the_limit_lets_through_says_what_it_held_back_and_numbers_long_texts():
    link = Link()
    said: list[str] = []
    report = GroundReport(link, rate_hz=1.0, burst=2, values=GroundValues(0.0, 1.0),  # type: ignore[arg-type]
                          event=said.append)
    # WHEN four texts come at once, then a long one a second later
    for k in range(4):
        report.say(10.0, SEVERITY_NOTICE, f"text {k}")
    report.say(11.0, SEVERITY_NOTICE, "brain: WAYPOINT -> AVOID_CYLINDER: obstacle 1 (cylinder) threatens, "
                                      "keeping it on the right")
    report.say(11.0, SEVERITY_NOTICE, "short again, one chunk")  # no token left: held back
    asyncio.run(report.send(11.0, ControlState.IN_CONTROL))
    # THEN the burst goes, then the long text in chunks of one id, carrying the count held back
    assert [t[1] for t in link.texts[:2]] == [PREFIX + "text 0", PREFIX + "text 1"]
    assert all(t[2] == 0 and t[3] == 0 for t in link.texts[:2])
    chunks = link.texts[2:]
    assert len({t[2] for t in chunks}) == 1 and chunks[0][2] != 0
    assert [t[3] for t in chunks] == list(range(len(chunks)))
    assert "".join(t[1] for t in chunks) == (PREFIX + "brain: WAYPOINT -> AVOID_CYLINDER: obstacle 1 (cylinder) "
                                             "threatens, keeping it on the right (2 earlier texts not sent: "
                                             "rate limit)")
    assert all(len(t[1]) <= STATUSTEXT_CHARS for t in link.texts)
    assert link.values == []  # ground_values_rate_hz 0
    assert said == []  # nothing failed


class DeadLink(Link):
    async def send_statustext(self, severity: int, text: str, text_id: int, chunk_seq: int) -> None:
        raise LinkError("MAVSDK did not send STATUSTEXT: CONNECTION_ERROR")


def test_a_message_the_backend_cannot_send_is_counted_and_said_once_never_raised():
    said: list[str] = []
    report = GroundReport(DeadLink(), rate_hz=10.0, burst=10, values=GroundValues(0.0, 1.0),  # type: ignore[arg-type]
                          event=said.append)
    for k in range(3):
        report.say(float(k), SEVERITY_NOTICE, f"text {k}")
        asyncio.run(report.send(float(k), ControlState.IN_CONTROL))
    assert report.failures == 3
    assert said == ["ground station: MAVSDK did not send STATUSTEXT: CONNECTION_ERROR (1 so far; the rest of "
                    "this batch dropped)"]


def _out(mode, target_id=None, eta_hat=None, eta_d=None):
    return BrainOutput(RollSetpoint(0.0, 0.0), mode, (), False, 0, 0.0, target_id, eta_hat, eta_d)


def test_values_are_due_at_their_rate_of_vehicle_time_and_brain_values_only_while_flying():
    values = GroundValues(rate_hz=4.0, max_age_s=1.0)
    sent = []
    for k in range(1000):  # 10 s of 100 Hz control steps
        t = 5.0 + 0.01 * k
        sent += [(t, name, v) for name, v in values.due(t, ControlState.WAITING)]
    assert len(sent) == 40  # 4 Hz for 10 s
    assert {name for _, name, _ in sent} == {"ctl_state"}
    assert {v for _, _, v in sent} == {CONTROL_STATE_NUMBERS[ControlState.WAITING]}
    # WHEN the brain avoids obstacle 3, seen at 80 m with the edge at 30 deg, aiming at 35 deg
    ob = ObstacleObservation(3, ObstacleKind.CYLINDER, -0.2, math.radians(30.0), range_m=80.0)
    values.on_step(20.0, _out(Mode.AVOID_CYLINDER, 3, math.radians(30.0), math.radians(35.0)),
                   Measurement(20.0, (ob,)))
    got = dict(values.due(20.0, ControlState.IN_CONTROL))
    assert got == pytest.approx({"etahat_deg": 30.0, "eta_d_deg": 35.0, "range_m": 80.0,
                                 "nav_mode": NAV_MODE_NUMBERS[Mode.AVOID_CYLINDER],
                                 "ctl_state": CONTROL_STATE_NUMBERS[ControlState.IN_CONTROL]})
    # THEN a bearing and a range older than max_age_s are not sent; eta_d is the brain's own
    values.on_step(21.5, _out(Mode.AVOID_CYLINDER, 3, None, math.radians(35.0)), None)
    assert set(dict(values.due(21.5, ControlState.IN_CONTROL))) == {"eta_d_deg", "nav_mode", "ctl_state"}
    # AND outside avoidance, or not flying, no brain values at all
    values.on_step(22.0, _out(Mode.WAYPOINT), None)
    assert set(dict(values.due(22.0, ControlState.IN_CONTROL))) == {"nav_mode", "ctl_state"}
    assert set(dict(values.due(23.0, ControlState.STOOD_DOWN))) == {"ctl_state"}
    assert all(len(name) <= 10 for name in VALUE_NAMES)


def test_a_zero_rate_sends_no_values():
    values = GroundValues(rate_hz=0.0, max_age_s=1.0)
    assert all(values.due(0.1 * k, ControlState.IN_CONTROL) == [] for k in range(100))


# --------------------------------------------------------------------------- a ground station on the vehicle


def _mission(tmp_path: Path) -> Path:
    """Fig 5's first cylinder, 150 m ahead, on the way to one waypoint 350 m ahead; loiter at the end."""
    data = yaml.safe_load(FIG5.read_text())
    data["world"]["obstacles"] = data["world"]["obstacles"][:1]
    data["vehicle"]["initial"]["position_ne_m"] = [100, 0]
    data["mission"].update(waypoints_ne_m=[[450, 0]], end_action="loiter")
    data["sim"] = {"duration_s": 50, "after_mission_s": 2}
    data["link"] = {"ground_values_rate_hz": 4}
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_ground_station_sees_the_companions_heartbeat_texts_and_values(tmp_path):
    mission = _mission(tmp_path)
    config = yaml.safe_load(mission.read_text())
    logs = tmp_path / "companion"
    with served_with_ground_station(tmp_path, mission, "--duration", "50", "--stop-after-mission",
                                    str(logs / "events.log"), "--record", str(tmp_path / "sitl")) as served:
        gcs, sitl = served.gcs, served.sitl
        served.start_companion()
        # WHEN the ground station listens until the vehicle ends the run (vehicle time: --duration,
        # or sim.after_mission_s after the mission; the wall-clock deadline only guards a hang)
        heartbeats, texts, values, vehicle_heartbeats = [], [], [], 0
        partial: dict[int, str] = {}
        deadline = time.monotonic() + 240.0
        while sitl.poll() is None and time.monotonic() < deadline:
            msg = gcs.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            kind = msg.get_type()
            if kind == "HEARTBEAT" and src == (1, 1):
                vehicle_heartbeats += 1
                assert msg.type == MAV.MAV_TYPE_FIXED_WING
            if src != COMPANION:
                continue
            if kind == "HEARTBEAT":
                heartbeats.append(msg)
            elif kind == "STATUSTEXT":
                assert len(msg.text) <= STATUSTEXT_CHARS
                if msg.id:
                    partial[msg.id] = partial.get(msg.id, "") + msg.text
                    if len(msg.text) == STATUSTEXT_CHARS:
                        continue
                    texts.append(partial.pop(msg.id))
                else:
                    texts.append(msg.text)
            elif kind == "NAMED_VALUE_FLOAT":
                values.append((msg.time_boot_ms / 1000.0, msg.name, msg.value))
        assert sitl.wait(30.0) == 0
    summary = json.loads((tmp_path / "sitl" / "sitl.json").read_text())
    assert summary.get("collided") is False
    # THEN the companion's HEARTBEAT: an onboard controller, no autopilot, from MAV_COMP_ID_ONBOARD_COMPUTER,
    # which pymavlink (and MAVProxy through it) does not take for the vehicle
    assert len(heartbeats) >= 2 and vehicle_heartbeats >= 2
    assert {(h.type, h.autopilot) for h in heartbeats} == {(MAV.MAV_TYPE_ONBOARD_CONTROLLER, MAV.MAV_AUTOPILOT_INVALID)}
    assert not gcs.probably_vehicle_heartbeat(heartbeats[0])
    # AND every state change and brain event of events.log as a STATUSTEXT, in order, with its reason
    events = [line[11:] for line in (logs / "events.log").read_text().splitlines()]  # "%9.2f  text"
    said = [e for e in events if e.startswith(("brain: ", "handed back: ", "standing down: ", "mission complete: "))
            or any(e.startswith(s.value + ": ") for s in ControlState)]
    assert [t.removeprefix(PREFIX) for t in texts] == said
    assert any("in control: took control in GUIDED" in t for t in texts)
    assert any("WAYPOINT -> AVOID_CYLINDER" in t for t in texts)
    assert any("AVOID_CYLINDER -> WAYPOINT" in t for t in texts)
    assert texts[-1] == PREFIX + "handed back: mission complete (end_action loiter): the autopilot flies LOITER"
    # AND the values at link.ground_values_rate_hz of vehicle time, with names a ground station graphs
    assert {name for _, name, _ in values} <= set(VALUE_NAMES)
    states = [(t, v) for t, name, v in values if name == "ctl_state"]
    span_s = states[-1][0] - states[0][0]
    assert len(states) == pytest.approx(span_s * 4 + 1, abs=2)
    assert {v for _, v in states} >= {CONTROL_STATE_NUMBERS[ControlState.IN_CONTROL],
                                      CONTROL_STATE_NUMBERS[ControlState.HANDED_BACK]}
    modes = {v for _, name, v in values if name == "nav_mode"}
    assert modes >= {NAV_MODE_NUMBERS[Mode.WAYPOINT], NAV_MODE_NUMBERS[Mode.AVOID_CYLINDER]}
    # eta_d is the configured avoidance bearing (either side); eta_hat and range come with it
    eta_d = {round(abs(v), 3) for _, name, v in values if name == "eta_d_deg"}
    assert eta_d == {float(config["guidance"]["eta_d_cylinder_deg"])}
    assert any(name == "etahat_deg" for _, name, _ in values)
    # the range estimate, where the camera gave one, is the distance to the cylinder's surface (truth; 5 % seen)
    truth = {round(float(r["time_s"]), 2): r for r in _csv(tmp_path / "sitl" / "truth.csv")}
    (cn, ce), radius = config["world"]["obstacles"][0]["center_ne_m"], config["world"]["obstacles"][0]["radius_m"]
    ranges = [(t, v) for t, name, v in values if name == "range_m"]
    assert ranges
    for t, v in ranges:
        row = truth[min(truth, key=lambda k: abs(k - t))]
        true_m = math.hypot(float(row["north_m"]) - cn, float(row["east_m"]) - ce) - radius
        assert v == pytest.approx(true_m, rel=0.1)


def _csv(path: Path) -> list[dict]:
    import csv

    with path.open() as f:
        return list(csv.DictReader(f))
