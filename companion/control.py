"""Who flies the aircraft: the companion's control state, as pure transitions.

The I/O (companion.pilot, companion.alignment) carries them out; the decisions are
here, as functions of data that return data (STYLE.md rules 1 and 6), so they are
tested without sockets.

Control states::

    WAITING --healthy--> TAKING --mode accepted--> IN_CONTROL --mission end--> HANDED_BACK
       |                                           |     ^       (end_action loiter/rtl)
       |                                 unhealthy v     | healthy again
       |                                          PAUSED
       |                                             | unhealthy for link.stand_down_s, link alive
       +--- unhealthy for link.stand_down_s, -----> STOOD_DOWN (the autopilot asked to LOITER/RTL)
            link alive
    IN_CONTROL / PAUSED --vehicle left the control mode--> STANDBY (never retakes it)

With ``link.control: avoid_only`` the autopilot flies its mission (AUTO) and the
companion steps in only for a detour::

    WAITING --healthy, vehicle in AUTO--> WATCHING --the brain leaves waypoint tracking--> TAKING / IN_CONTROL
                                           ^   |                                            |
                                           |   +--vehicle left AUTO--> STANDBY              |
                                           +------ the brain tracks waypoints again: MISSION_SET_CURRENT, AUTO

WATCHING steps the brain on every frame without commanding (its waypoint follows the
autopilot's MISSION_CURRENT). A mode the companion did not ask for (a pilot's, a ground
station's, the autopilot's own RTL at the mission's end) while it watches or flies puts
it in STANDBY.

A pilot's (or ground station's) mode change always wins: the companion stands by. A
companion that cannot fly safely (stale telemetry, unusable frames) for
``link.stand_down_s`` while the vehicle still answers stops waiting for better times:
it asks the autopilot to loiter (or RTL) and says why; it does not retake control on
its own afterwards. While the link itself is down no mode change could get through, so
it only pauses, and the autopilot's own timeout applies (ArduPlane GUIDED: hold 3 s,
then loiter about the guided point; PX4: COM_OF_LOSS_T then Hold).

Frames (:func:`frame_verdict`): a frame is de-rotated only with the attitude at its
capture time, so it waits for the telemetry that brackets that time, bounded by
``link.max_frame_age_ms``; a frame that cannot be aligned in time, or whose stamp is
in the future of the vehicle clock, or that is older than one already used, is dropped
and counted by reason.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class ControlState(enum.Enum):
    WAITING = "waiting"
    WATCHING = "watching"
    """avoid_only: the autopilot flies its mission; the companion's brain watches for threats."""
    TAKING = "taking control"
    IN_CONTROL = "in control"
    PAUSED = "paused"
    STANDBY = "standby"
    STOOD_DOWN = "stood down"
    HANDED_BACK = "handed back"


COMMANDING = (ControlState.IN_CONTROL, ControlState.PAUSED, ControlState.TAKING)
"""States in which the companion holds (or is taking) control and must hand it back."""


@dataclass(frozen=True, slots=True)
class Health:
    """Can the companion fly now? ``problem`` is None when it can, else the reason."""

    problem: str | None
    link_alive: bool
    """The vehicle still answers (a mode change would get through)."""
    kind: str = ""
    """What is wrong, in one word ("link", "heartbeat", "telemetry", "camera"), for logging
    a change of cause while paused."""


@dataclass(frozen=True, slots=True)
class Decision:
    """What :func:`control_transition` decided: the new state and, when it changed, why."""

    state: ControlState
    reason: str | None = None
    stand_down: bool = False
    """Ask the autopilot to loiter (or RTL) now."""


def control_transition(
    state: ControlState,
    health: Health,
    vehicle_mode: str | None,
    control_mode: str,
    unhealthy_for_s: float,
    stand_down_s: float,
    previous_kind: str = "",
    watch_mode: str | None = None,
    mission_over: bool = False,
) -> Decision:
    """The companion's control-state transition (module docstring), except taking
    control (WAITING -> TAKING -> IN_CONTROL) and handing back at mission end, which
    need answers from the vehicle and are companion.pilot's.

    ``unhealthy_for_s``: vehicle time since health was last good (0 when healthy);
    ``previous_kind``: the kind of problem last reported (a new cause while paused is said);
    ``watch_mode``: the autopilot's mission mode with ``link.control: avoid_only`` (None otherwise);
    ``mission_over``: the brain has sequenced the mission's last waypoint (a mode change is
    then the autopilot's own end of mission).
    """
    if state is ControlState.WATCHING:
        if vehicle_mode != watch_mode and mission_over:
            return Decision(ControlState.STANDBY, f"the autopilot ended its mission in {vehicle_mode}; not watching")
        if vehicle_mode != watch_mode:
            return Decision(ControlState.STANDBY, f"the vehicle left {watch_mode} (now {vehicle_mode}): someone "
                                                  "else flies it; not watching")
        if health.problem is not None:
            return Decision(ControlState.WAITING, f"not watching: {health.problem}")
        return Decision(state)
    if state in (ControlState.IN_CONTROL, ControlState.PAUSED) and vehicle_mode != control_mode:
        return Decision(ControlState.STANDBY, f"the vehicle left {control_mode} (now {vehicle_mode}): someone else "
                                              "flies it; not commanding")
    if state in (ControlState.WAITING, ControlState.PAUSED, ControlState.TAKING) and (
            health.problem is not None and health.link_alive and unhealthy_for_s >= stand_down_s):
        return Decision(ControlState.STOOD_DOWN, f"cannot fly safely for {unhealthy_for_s:.1f} s: {health.problem}",
                        stand_down=True)
    if state is ControlState.IN_CONTROL and health.problem is not None:
        return Decision(ControlState.PAUSED, f"stopped commanding: {health.problem}")
    if state is ControlState.PAUSED and health.problem is not None and health.kind != previous_kind:
        return Decision(ControlState.PAUSED, f"still not commanding: {health.problem}")
    if state is ControlState.PAUSED and health.problem is None:
        return Decision(ControlState.IN_CONTROL, "healthy again: commanding")
    if state is ControlState.TAKING and health.problem is not None:
        return Decision(ControlState.WAITING, f"not taking control: {health.problem}")
    return Decision(state)


class FrameVerdict(enum.Enum):
    PROCESS = "process"
    WAIT = "wait for telemetry"
    TOO_OLD = "older than link.max_frame_age_ms (late frame, or telemetry never caught up)"
    FUTURE = "stamped in the future of the vehicle clock"
    OUT_OF_ORDER = "older than a frame already used"


def frame_verdict(
    frame_time_s: float,
    now_s: float,
    aligned: bool,
    newest_used_s: float | None,
    max_frame_age_s: float,
    future_tolerance_s: float,
) -> FrameVerdict:
    """What to do with a frame captured at ``frame_time_s`` at vehicle time ``now_s``,
    ``aligned`` telling whether the attitude at its capture time is known."""
    if frame_time_s > now_s + future_tolerance_s:
        return FrameVerdict.FUTURE
    if newest_used_s is not None and frame_time_s <= newest_used_s:
        return FrameVerdict.OUT_OF_ORDER
    if now_s - frame_time_s > max_frame_age_s:
        return FrameVerdict.TOO_OLD
    return FrameVerdict.PROCESS if aligned else FrameVerdict.WAIT
