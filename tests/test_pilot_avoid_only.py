"""The avoid-only pilot (companion.pilot, ``link.control: avoid_only``) in process: a
scripted vehicle link and a scripted brain, so each hand-over rule is checked alone:
arming only in AUTO, taking GUIDED on a threat, handing back at the right item, a
refused hand-back retried, a detour past the last waypoint."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

from companion.config import parse_config
from companion.control import ControlState, Health
from companion.link.base import LinkError, VehicleLink
from companion.messages import RollSetpoint
from companion.mission import AutopilotMission
from companion.navigation import BrainOutput, Mode
from companion.pilot import RETAKE_RETRY_S, Pilot

OK = Health(None, link_alive=True)
MISSION = AutopilotMission(((500.0, 0.0), (500.0, 500.0), (0.0, 500.0)), (1, 2, 3), 4, "ardupilot")
"""Home, then three waypoints at items 1, 2, 3 (nothing after the last)."""


class Link(VehicleLink):
    """The vehicle as the pilot sees it: its mode, its current item, and the answers."""

    def __init__(self, mode: str = "AUTO") -> None:
        super().__init__()
        self.telemetry.mode = mode
        self.telemetry.mission_seq = 1
        self.refuse: set[str] = set()
        self.asked: list[str] = []
        """Each mode asked, and each MISSION_SET_CURRENT as "SET <seq>"."""

    async def set_mode(self, mode: str, timeout_s: float) -> tuple[bool, str]:
        self.asked.append(mode)
        if mode in self.refuse:
            return False, "DENIED"
        self.telemetry.mode = mode
        return True, ""

    async def set_mission_current(self, seq: int, timeout_s: float, attempts: int) -> bool:
        self.asked.append(f"SET {seq}")
        self.telemetry.mission_seq = seq
        return True

    async def run(self) -> None: ...
    def catch_up(self) -> None: ...
    async def wait_vehicle(self, timeout_s: float) -> str: raise LinkError("scripted")
    async def send_heartbeat(self) -> None: ...
    async def send_statustext(self, severity: int, text: str, text_id: int, chunk_seq: int) -> None: ...
    async def send_named_float(self, time_s: float, name: str, value: float) -> None: ...
    async def send_timesync(self) -> None: ...
    async def request_rate(self, name: str, rate_hz: float, timeout_s: float) -> str | None: return None
    async def read_param(self, name: str, timeout_s: float) -> float | None: return None
    async def send_target(self, target) -> None: self.targets_sent += 1
    async def close(self) -> None: ...


@dataclass
class Brain:
    waypoint_index: int = 0

    @property
    def mission_complete(self) -> bool:
        return self.waypoint_index >= len(MISSION.seqs)


@dataclass
class Flight:
    """Steps a scripted brain: each step pops the next (mode, waypoint index, events)."""

    script: list[tuple[Mode, int, tuple[str, ...]]]
    autopilot: str = "ardupilot"
    mission: AutopilotMission = MISSION
    brain: Brain = field(default_factory=Brain)
    next_tick_s: float | None = None
    commanded: list[bool] = field(default_factory=list)

    async def step(self, now_s: float, command: bool = True) -> BrainOutput | None:
        mode, index, events = self.script.pop(0) if self.script else (Mode.WAYPOINT, self.brain.waypoint_index, ())
        self.brain.waypoint_index = index
        self.commanded.append(command)
        return BrainOutput(RollSetpoint(now_s, 0.0), mode, events, self.brain.mission_complete, index, 0.0)


def pilot_for(script, mode: str = "AUTO", end_action: str = "loiter", switch_channel: int = 0):
    config = parse_config({"scenario": "pilot", "mission": {"source": "autopilot", "end_action": end_action},
                           "link": {"control": "avoid_only", "avoidance_switch_channel": switch_channel}})
    link, flight, said = Link(mode), Flight(list(script)), []
    pilot = Pilot(config, link, flight, lambda severity, text: said.append(text))  # a scripted Flight
    pilot.found(0.0)
    return pilot, link, flight, said


def run(pilot: Pilot, times) -> None:
    async def go():
        for t in times:
            await pilot.control(t, OK, True)
    asyncio.run(go())


def threat(index: int = 0):
    return Mode.AVOID_CYLINDER, index, ("WAYPOINT -> AVOID_CYLINDER: obstacle 1 (cylinder) threatens, keeping it "
                                        "on the left",)


def clear(index: int = 0):
    return Mode.WAYPOINT, index, ("AVOID_CYLINDER -> WAYPOINT: way clear of obstacle 1",)


THREAT, CLEAR = threat(), clear()
AVOIDING = (Mode.AVOID_CYLINDER, 0, ())
"""The step taken at once in GUIDED (the first target, with the mode change)."""


def test_it_watches_only_while_the_vehicle_flies_auto():
    # GIVEN a vehicle in LOITER THEN the companion waits (said once) and never commands
    pilot, link, flight, said = pilot_for([], mode="LOITER")
    run(pilot, [0.0, 0.1, 0.2])
    assert pilot.state is ControlState.WAITING and link.asked == [] and flight.commanded == []
    assert said == ["waiting: avoidance arms when the vehicle flies AUTO (now LOITER)"]
    # WHEN the pilot selects AUTO THEN it watches: the brain stepped without commanding
    link.telemetry.mode = "AUTO"
    run(pilot, [0.3, 0.4, 0.5])
    assert pilot.state is ControlState.WATCHING and set(flight.commanded) == {False} and link.targets_sent == 0


def test_a_threat_takes_guided_and_clear_hands_back_to_auto_at_the_same_item():
    # GIVEN watching; WHEN the brain leaves waypoint tracking THEN GUIDED, with the threat said
    pilot, link, flight, said = pilot_for([(Mode.WAYPOINT, 0, ()), THREAT, AVOIDING, AVOIDING, CLEAR,
                                          (Mode.WAYPOINT, 0, ())])
    run(pilot, [0.0, 0.1, 0.2])
    assert pilot.state is ControlState.IN_CONTROL and link.asked == ["GUIDED"]
    assert said[-1] == f"in control: took control in GUIDED: {THREAT[2][0]}"
    assert flight.commanded[-2:] == [False, True]  # the threat seen watching, the first target sent at once
    # WHEN the brain tracks waypoints again for two steps THEN AUTO, with no MISSION_SET_CURRENT:
    # the detour passed no waypoint (item 1 is still the current one)
    run(pilot, [0.3, 0.4])
    assert pilot.state is ControlState.IN_CONTROL  # one clear step: the brain has not sequenced yet
    run(pilot, [0.5])
    assert link.asked == ["GUIDED", "AUTO"] and pilot.state is ControlState.WATCHING
    assert said[-1] == "watching: handed back to AUTO at mission item #1: AVOID_CYLINDER -> WAYPOINT: way clear " \
                       "of obstacle 1"


def test_a_detour_that_passed_a_waypoint_makes_the_next_item_current_first():
    passed = (Mode.WAYPOINT, 1, ("waypoint 0 reached",))
    pilot, link, _, said = pilot_for([(Mode.WAYPOINT, 0, ()), THREAT, AVOIDING, CLEAR, passed])
    run(pilot, [0.0, 0.1, 0.2, 0.3, 0.4])
    # THEN MISSION_SET_CURRENT 2 (waypoint 1's item), then AUTO, and the text says what the detour passed
    assert link.asked == ["GUIDED", "SET 2", "AUTO"]
    assert said[-1].endswith("; in the detour: waypoint 0 reached") and "item #2" in said[-1]


def test_a_refused_hand_back_keeps_control_and_is_asked_again_after_the_retry_time():
    pilot, link, flight, said = pilot_for([(Mode.WAYPOINT, 0, ()), THREAT, AVOIDING, CLEAR])
    link.refuse = {"AUTO"}
    run(pilot, [0.0, 0.1, 0.2, 0.3, 0.4])
    assert link.asked == ["GUIDED", "AUTO"] and pilot.state is ControlState.IN_CONTROL
    assert "refused AUTO (DENIED); still in control" in said[-1]
    # WHEN the vehicle is asked again THEN only after RETAKE_RETRY_S, and it keeps commanding meanwhile
    run(pilot, [0.4 + k * 0.1 for k in range(1, 10)])
    assert link.asked == ["GUIDED", "AUTO"] and flight.commanded[-1] is True
    link.refuse = set()
    run(pilot, [0.4 + RETAKE_RETRY_S + 0.01])
    assert link.asked == ["GUIDED", "AUTO", "AUTO"] and pilot.state is ControlState.WATCHING


def test_a_detour_past_the_last_waypoint_ends_the_mission_as_end_action_says():
    # GIVEN the last waypoint passed in the detour, and no item after it (nothing for AUTO to resume)
    done = (Mode.ORBIT, 3, ("waypoint 2 reached", "mission complete: last waypoint reached"))
    pilot, link, _, said = pilot_for([(Mode.WAYPOINT, 2, ()), threat(2), (Mode.AVOID_CYLINDER, 2, ()), clear(2),
                                      done], end_action="loiter")
    run(pilot, [0.0, 0.1, 0.2, 0.3, 0.4])
    # THEN it hands back to LOITER (mission.end_action), not to AUTO
    assert link.asked == ["GUIDED", "LOITER"]
    assert pilot.state is ControlState.HANDED_BACK
    assert said[-1] == "handed back: mission complete (end_action loiter): the autopilot flies LOITER"


def test_the_avoidance_switch_disarms_a_watching_companion_and_arming_it_watches_again():
    # GIVEN an avoidance switch on channel 7, up (armed), and the companion watching AUTO
    pilot, link, flight, said = pilot_for([], switch_channel=7)
    tel = link.telemetry

    def switch(t: float, pulse_us: int) -> None:
        tel.on_rc_channels(t, (1500,) * 6 + (pulse_us,))

    for k in range(3):
        switch(0.1 * k, 1900)
        run(pilot, [0.1 * k])
    assert pilot.state is ControlState.WATCHING
    # WHEN the pilot puts it down THEN it stands by, and the brain is no longer stepped
    switch(0.3, 1100)
    steps = len(flight.commanded)
    run(pilot, [0.3])
    assert pilot.state is ControlState.STANDBY and said[-1].startswith("standby: avoidance disarmed")
    switch(0.4, 1100)
    run(pilot, [0.4])
    assert len(flight.commanded) == steps and link.asked == []
    # WHEN it is put up again THEN it waits, then watches AUTO again
    for k in range(5, 8):
        switch(0.1 * k, 1900)
        run(pilot, [0.1 * k])
    assert pilot.state is ControlState.WATCHING and link.asked == []


def test_disarming_mid_detour_hands_back_at_the_item_the_detour_got_to():
    # GIVEN a detour in GUIDED that has passed waypoint 0 (the brain flies to waypoint 1, item 2)
    passing = (Mode.AVOID_CYLINDER, 1, ("waypoint 0 unreachable",))
    pilot, link, _, said = pilot_for([(Mode.WAYPOINT, 0, ()), THREAT, AVOIDING, passing], switch_channel=7)
    for k in range(4):
        link.telemetry.on_rc_channels(0.1 * k, (1500,) * 6 + (1900,))
        run(pilot, [0.1 * k])
    assert pilot.state is ControlState.IN_CONTROL and link.asked == ["GUIDED"]
    # WHEN the pilot disarms avoidance THEN item 2 is made current before AUTO, and it stands by
    link.telemetry.on_rc_channels(0.4, (1500,) * 6 + (1100,))
    run(pilot, [0.4])
    assert link.asked == ["GUIDED", "SET 2", "AUTO"] and pilot.state is ControlState.STANDBY
    assert said[-1] == "standby: avoidance disarmed (RC channel 7 at 1100 us, below 1700 us): the autopilot flies AUTO"
