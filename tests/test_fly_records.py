"""`sitl fly` reads the two processes' records whatever they quote: a vehicle STATUSTEXT
with a newline in it, a line from an older companion that wrote it raw, a control row cut
short by a killed companion. Each still ends in a summary.json, and events.log keeps one
line per event.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import pytest
import yaml

from companion.config import load_config
from companion.recorder import CONTROL_COLUMNS
from sitl.fly import write_outputs
from tests.flights import fly

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"
TEXT = "GPS glitch\nEKF3 lane switch"
"""A STATUSTEXT with a newline in it (MAVLink allows any bytes in the 50 characters)."""


def _control_row(time_s: float) -> str:
    values = {"time_s": f"{time_s:g}", "mode": "waypoint", "waypoint_index": "0", "target_id": "",
              "eta_hat_rad": "", "eta_d_rad": "", "roll_cmd_rad": "0", "pitch_cmd_rad": "0", "thrust": "0.5",
              "mission_complete": "False", "measurement": "True"}
    return ",".join(values[c] for c in CONTROL_COLUMNS) + "\n"


def test_a_raw_newline_and_a_cut_row_in_the_records_still_give_a_summary(tmp_path):
    # GIVEN the records of a run: an events.log an older companion wrote with the STATUSTEXT's
    # newline raw (its second half on a line of its own, no time in front), a sitl event with a
    # newline (sitl.json keeps it, JSON-escaped), and a control.csv with a row stamped nan and a
    # last row cut short
    config = load_config(FIG5)
    (tmp_path / "companion").mkdir()
    (tmp_path / "sitl").mkdir()
    (tmp_path / "companion" / "events.log").write_text(
        f"     1.00  state: flying\n     2.00  vehicle: {TEXT}\n     3.00  brain: waypoint 1\n")
    (tmp_path / "companion" / "control.csv").write_text(
        ",".join(CONTROL_COLUMNS) + "\n" + _control_row(1.0) + _control_row(1.02) + _control_row(math.nan)
        + "1.04,waypo")
    (tmp_path / "sitl" / "sitl.json").write_text(json.dumps(
        {"events": [[2.5, "camera: frame not rendered (error:\n  details)"]], "sim_time_s": 3.0,
         "min_clearance_m": 12.0, "waypoints_reached": 0}))
    problems: list[str] = []
    # WHEN sitl fly joins them
    summary = write_outputs(config, tmp_path, 1.0, lockstep=True, speedup=1.0, companion_status=0,
                            problems=problems, plots=False)
    # THEN summary.json is written, from the two rows that parse, and the other two are reported
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    assert summary["sim_time_s"] == 3.0
    # (each parsed row's mode until the next, the last until the end of the run: 3.0 - 1.0 s)
    assert summary["time_in_mode_s"]["waypoint"] == pytest.approx(2.0)
    assert problems == ["2 of 4 rows of companion/control.csv did not parse and were left out"]
    # AND events.log has one line per event, in time order, the newlines escaped
    assert (tmp_path / "events.log").read_text().splitlines() == [
        "     1.00  companion: state: flying",
        "     2.00  companion: vehicle: GPS glitch\\nEKF3 lane switch",
        "     2.50  sitl: camera: frame not rendered (error:\\n  details)",
        "     3.00  companion: brain: waypoint 1",
    ]


def _udp_port_of(pid: int) -> int:
    """The local port of the one UDP socket of process ``pid`` (Linux /proc)."""
    inodes = {os.readlink(f"/proc/{pid}/fd/{fd}")[8:-1] for fd in os.listdir(f"/proc/{pid}/fd")
              if os.readlink(f"/proc/{pid}/fd/{fd}").startswith("socket:[")}
    ports = [int(fields[1].split(":")[1], 16) for fields in
             (line.split() for line in Path("/proc/net/udp").read_text().splitlines()[1:]) if fields[9] in inodes]
    assert len(ports) == 1, ports
    return ports[0]


@pytest.mark.skipif(not Path("/proc/net/udp").exists(), reason="finds the companion's port through Linux /proc")
def test_a_vehicle_statustext_with_a_newline_ends_in_a_summary(tmp_path):
    # GIVEN fig 5 flown for 8 s over MAVLink, and once the companion flies, a STATUSTEXT with a
    # newline in it sent to the companion from the vehicle's system and component ids
    from pymavlink.dialects.v20 import common as mavlink

    data = yaml.safe_load(FIG5.read_text())
    data["sim"]["duration_s"] = 8.0
    mission = tmp_path / "fig5.yaml"
    mission.write_text(yaml.safe_dump(data))
    sent = {}

    def send_statustext(sitl_proc, companion_proc, ready):
        import socket

        control = tmp_path / "out" / "companion" / "control.csv"  # rows once it commands the vehicle
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and (not control.exists() or len(control.read_text().splitlines()) < 3):
            time.sleep(0.02)
        port = _udp_port_of(companion_proc.pid)
        vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        msg = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, TEXT.encode(), 0, 0)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.sendto(msg.pack(vehicle), ("127.0.0.1", port))
        sent["port"] = port

    # WHEN sitl fly runs to the end
    result = fly(mission, tmp_path / "out", timeout_s=180.0, on_started=send_statustext)
    assert "port" in sent
    # THEN the companion logged the text on one line, escaped, and the run ends in a summary.json
    companion_events = (tmp_path / "out" / "companion" / "events.log").read_text()
    assert "vehicle: GPS glitch\\nEKF3 lane switch\n" in companion_events
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary == result["summary"] and summary["sim_time_s"] == pytest.approx(8.0, abs=0.1)
    merged = (tmp_path / "out" / "events.log").read_text().splitlines()
    assert sum("companion: vehicle: GPS glitch\\nEKF3 lane switch" in line for line in merged) == 1
