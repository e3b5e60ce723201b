"""A pilot's RC switches against a flying companion, with real processes (issue 10, must show).

A real ``sitl serve`` (lockstep) and a real ``companion run`` fly towards fig 5's first
cylinder; a pymavlink ground station (system 255, ArduPlane's SYSID_MYGCS) on the
vehicle's second port holds the pilot's switches with RC_CHANNELS_OVERRIDE, resent
every 0.2 s of vehicle time (the override lasts RC_OVERRIDE_TIME, 3 s). Channel 7 arms
and disarms avoidance (``link.avoidance_switch_channel``); channel 8 is ArduPlane's
flight-mode switch (FLTMODE_CH 8), position 6 (>= 1750 us) set to LOITER. Every phase
waits on the vehicle clock (the time_boot_ms of the vehicle's messages); the wall
clock only bounds a hang.
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import time
from pathlib import Path

import yaml

from companion.control import ControlState, Health
from companion.link.base import VehicleTelemetry
from companion.pilot import Pilot as CompanionPilot
from tests.mavlink_support import MAV, served_with_ground_station, small_config

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "configs" / "paper_fig5_waypoints.yaml"
ENV = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
COMPANION = (1, MAV.MAV_COMP_ID_ONBOARD_COMPUTER)
AUTO, LOITER, GUIDED = 10, 12, 15
ARMED_US, DISARMED_US, MODE6_US = 1900, 1100, 1900
RESEND_S = 0.2
HANG_S = 240.0


# --------------------------------------------------------------------------- the companion's side, in process


class _Flight:
    autopilot = "ardupilot"
    next_tick_s = None

    async def step(self, now_s: float):
        return None


class _Link:
    def __init__(self) -> None:
        self.telemetry = VehicleTelemetry()
        self.modes: list[str] = []

    async def set_mode(self, mode: str, timeout_s: float) -> tuple[bool, str]:
        self.modes.append(mode)
        self.telemetry.mode = mode
        return True, ""


def test_the_switch_waits_for_rc_then_arms_disarms_and_never_ends_a_pilots_standby():
    async def scenario():
        link, said = _Link(), []
        pilot = CompanionPilot(small_config(link={"avoidance_switch_channel": 7}), link, _Flight(),  # type: ignore[arg-type]
                               lambda severity, text: said.append(text))
        link.telemetry.on_heartbeat("AUTO")
        ok = Health(None, link_alive=True)

        async def at(t: float, ch7_us: int | None = None) -> None:
            if ch7_us is not None:
                link.telemetry.on_rc_channels(t, (1500,) * 6 + (ch7_us,) + (1500,) * 9)
            await pilot.control(t, ok, may_take=True)

        # GIVEN no RC_CHANNELS yet: not armed, nothing said, for link.link_timeout_s (3 s)
        await at(0.0)
        await at(2.9)
        assert pilot.state is ControlState.WAITING and said == [] and link.modes == []
        # THEN it stands by, saying why
        await at(3.0)
        assert pilot.state is ControlState.STANDBY
        assert said[-1] == "standby: avoidance disarmed (no RC_CHANNELS from the vehicle in 3 s): not taking control"
        # WHEN the switch reads on THEN it watches, and takes control
        await at(3.1, 1900)
        assert said[-2:] == ["waiting: avoidance armed (RC channel 7 at 1900 us): watching",
                             "in control: took control in GUIDED"]
        # WHEN off THEN back to the mission (AUTO), standing by
        await at(3.2, 1699)
        assert pilot.state is ControlState.STANDBY and link.modes[-1] == "AUTO"
        assert said[-1] == ("standby: avoidance disarmed (RC channel 7 at 1699 us, below 1700 us): the autopilot "
                            "flies AUTO")
        # WHEN on, then the channel no longer reported for 3 s THEN disarmed again
        await at(3.3, 1700)
        assert pilot.state is ControlState.IN_CONTROL
        await at(6.4)
        assert pilot.state is ControlState.STANDBY and "RC channel 7 not reported for 3 s" in said[-1]
        # WHEN a pilot then changes the mode while the companion flies THEN the switch does not end that standby
        await at(6.5, 1900)
        assert pilot.state is ControlState.IN_CONTROL
        link.telemetry.on_heartbeat("LOITER")
        await at(6.6, 1900)
        assert pilot.state is ControlState.STANDBY and "left GUIDED (now LOITER)" in said[-1]
        await at(6.7, 1100)
        await at(6.8, 1900)
        assert pilot.state is ControlState.STANDBY and link.modes[-1] == "GUIDED"  # no AUTO, no new GUIDED
        assert said[-2:] == ["avoidance disarmed (RC channel 7 at 1100 us, below 1700 us); standby already",
                             "avoidance armed (RC channel 7 at 1900 us)"]

    asyncio.run(scenario())


# --------------------------------------------------------------------------- real processes


def _mission(tmp_path: Path) -> Path:
    """Fig 5's first cylinder 210 m ahead, on the way to a waypoint beyond it; switch on channel 7."""
    data = yaml.safe_load(FIG5.read_text())
    data["world"]["obstacles"] = data["world"]["obstacles"][:1]
    data["vehicle"]["initial"]["position_ne_m"] = [40, 0]
    data["mission"].update(waypoints_ne_m=[[450, 0]], end_action="loiter")
    data["sim"] = {"duration_s": 80, "after_mission_s": 2}
    data["link"] = {"avoidance_switch_channel": 7, "avoidance_switch_threshold_us": 1700}
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


class Pilot:
    """The ground station: reads the vehicle and the companion, holds the switches."""

    def __init__(self, conn, sitl: subprocess.Popen):
        self.conn = conn
        self.sitl = sitl
        self.switch7_us: int | None = None
        self.switch8_us: int | None = None
        self.vehicle_ms = 0
        self._sent_ms = -10_000
        self.mode: int | None = None
        self.texts: list[tuple[int, str]] = []
        """(vehicle ms, text) of the companion's STATUSTEXTs."""
        self._partial: dict[int, str] = {}
        self.switched_ms: int | None = None
        """Vehicle time of the vehicle's "RC mode switch" text."""
        self.deadline = time.monotonic() + HANG_S

    def pump(self) -> None:
        assert self.sitl.poll() is None, "the vehicle stopped"
        assert time.monotonic() < self.deadline, "hung (wall-clock guard)"
        msg = self.conn.recv_match(blocking=True, timeout=0.2)
        if msg is None:
            return
        src, kind = (msg.get_srcSystem(), msg.get_srcComponent()), msg.get_type()
        if src == (1, 1) and kind == "ATTITUDE":
            self.vehicle_ms = max(self.vehicle_ms, msg.time_boot_ms)
            if self.switch7_us is not None and self.vehicle_ms - self._sent_ms >= RESEND_S * 1000:
                self._sent_ms = self.vehicle_ms
                chans = [0xFFFF] * 6 + [self.switch7_us, self.switch8_us or 0xFFFF]
                self.conn.mav.rc_channels_override_send(1, 1, *chans)
        elif src == (1, 1) and kind == "HEARTBEAT":
            self.mode = msg.custom_mode
        elif src == (1, 1) and kind == "STATUSTEXT" and msg.text.startswith("RC mode switch"):
            self.switched_ms = self.vehicle_ms
        elif src == COMPANION and kind == "STATUSTEXT":
            text = msg.text
            if msg.id:
                self._partial[msg.id] = self._partial.get(msg.id, "") + text
                if len(text) == 50:
                    return
                text = self._partial.pop(msg.id)
            self.texts.append((self.vehicle_ms, text))

    def until_text(self, needle: str, within_s: float) -> int:
        """Pump until the companion says ``needle``, within ``within_s`` of vehicle time; its time, ms."""
        start, seen = self.vehicle_ms, len(self.texts)
        while True:
            for t, text in self.texts[seen:]:
                if needle in text:
                    return t
            seen = len(self.texts)
            assert self.vehicle_ms - start <= within_s * 1000, (
                f"no companion text with {needle!r} within {within_s} s of vehicle time; got {self.texts}")
            self.pump()

    def until_mode(self, mode: int, within_s: float) -> None:
        start = self.vehicle_ms
        while self.mode != mode:
            assert self.vehicle_ms - start <= within_s * 1000, f"mode {self.mode}, not {mode}, after {within_s} s"
            self.pump()

    def hold_for(self, seconds: float) -> None:
        end = self.vehicle_ms + seconds * 1000
        while self.vehicle_ms < end:
            self.pump()


def test_the_avoidance_switch_and_a_pilots_mode_switch_mid_avoidance(tmp_path):
    mission = _mission(tmp_path)
    logs = tmp_path / "companion"
    with served_with_ground_station(tmp_path, mission, "--duration", "80") as served:
        gcs = served.gcs
        pilot = Pilot(gcs, served.sitl)
        while pilot.mode is None:
            pilot.pump()
        # GIVEN FLTMODE6 = LOITER (ArduPlane's default there is MANUAL) and the avoidance switch on
        gcs.mav.param_set_send(1, 1, b"FLTMODE6", LOITER, MAV.MAV_PARAM_TYPE_INT8)
        pilot.switch7_us = ARMED_US
        served.start_companion()
        pilot.until_text("in control: took control in GUIDED", within_s=10.0)
        # WHEN the pilot turns avoidance off
        pilot.switch7_us = DISARMED_US
        # THEN the companion stands by, handing the aircraft to its mission (AUTO), and says why
        pilot.until_text("standby: avoidance disarmed (RC channel 7 at 1100 us, below 1700 us): the autopilot "
                         "flies AUTO", within_s=3.0)
        pilot.until_mode(AUTO, within_s=3.0)
        # WHEN on again THEN it watches, and takes control
        pilot.switch7_us = ARMED_US
        pilot.until_text("waiting: avoidance armed (RC channel 7 at 1900 us): watching", within_s=3.0)
        pilot.until_text("in control: took control in GUIDED", within_s=3.0)
        # WHEN, in the middle of avoiding the cylinder, the pilot flips the mode switch to position 6
        pilot.until_text("WAYPOINT -> AVOID_CYLINDER", within_s=30.0)
        pilot.hold_for(1.0)
        assert not any("AVOID_CYLINDER -> WAYPOINT" in text for _, text in pilot.texts)
        flipped_ms = pilot.vehicle_ms
        pilot.switch8_us = MODE6_US
        # THEN the vehicle flies LOITER (after ArduPilot's 0.2 s debounce) and the companion stands by, saying so
        pilot.until_mode(LOITER, within_s=3.0)
        said_ms = pilot.until_text("standby: the vehicle left GUIDED (now LOITER)", within_s=3.0)
        assert pilot.switched_ms is not None
        assert pilot.switched_ms - flipped_ms >= 200  # (no upper bound: the pilot reads the vehicle with a lag)
        assert said_ms >= pilot.switched_ms
        # AND it stays so: the pilot's mode holds, the companion does not take control again, even when
        # the avoidance switch is cycled
        pilot.switch7_us = DISARMED_US
        pilot.hold_for(1.0)
        pilot.switch7_us = ARMED_US
        pilot.hold_for(3.0)
        assert pilot.mode == LOITER
        after = [text for t, text in pilot.texts if t >= said_ms]
        assert not any("took control" in text or "waiting:" in text for text in after), after
        assert any("avoidance disarmed" in text and "standby already" in text for text in after), after
    # AND the companion's own log agrees that the takeover came in the middle of the avoidance
    events = (logs / "events.log").read_text()
    took_over = events.index("standby: the vehicle left GUIDED (now LOITER)")
    assert events.rindex("WAYPOINT -> AVOID_CYLINDER", 0, took_over) >= 0
    assert "AVOID_CYLINDER -> WAYPOINT" not in events[:took_over]
