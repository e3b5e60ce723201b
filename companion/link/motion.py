"""The vehicle's motion as the app flies on it: a :class:`VehicleState` from the attitude
and position histories (companion.link.history) and the newest airspeed, now or at a
frame's capture time, with each part's age and the staleness rule
(companion.link.freshness). Pure: the samples come already judged plausible, on one
vehicle clock (companion.link.telemetry does both).
"""

from __future__ import annotations

from companion.link.freshness import Stale, staleness
from companion.link.history import Attitude, AttitudeHistory, AttitudeSample, PositionHistory, PositionSample
from companion.messages import VehicleState


class MotionState:
    """Attitude and position histories and the newest airspeed (VFR_HUD has no stamp:
    it is stamped with the newest vehicle time when it arrives)."""

    def __init__(self) -> None:
        self._attitude = AttitudeHistory()
        self._position = PositionHistory()
        self._airspeed: tuple[float, float] | None = None
        """(vehicle time, m/s) of the newest airspeed."""

    def add_attitude(self, sample: AttitudeSample) -> bool:
        """False for a duplicate or a late, reordered sample."""
        return self._attitude.add(sample)

    def add_position(self, sample: PositionSample) -> bool:
        return self._position.add(sample)

    def set_airspeed(self, time_s: float, airspeed_m_s: float) -> None:
        self._airspeed = (time_s, airspeed_m_s)

    def clear(self) -> None:
        """Forget everything (a new vehicle clock)."""
        self._attitude.clear()
        self._position.clear()
        self._airspeed = None

    def newest_attitude_s(self) -> float | None:
        newest = self._attitude.newest
        return newest.time_s if newest else None

    def ages_s(self, now_s: float) -> dict[str, float | None]:
        """Age of each part of the state at vehicle time ``now_s`` (None: never received)."""
        att, pos = self._attitude.newest, self._position.newest
        return {"attitude": now_s - att.time_s if att else None, "position": now_s - pos.time_s if pos else None,
                "airspeed": now_s - self._airspeed[0] if self._airspeed else None}

    def state(self, now_s: float, max_age_s: float, max_airspeed_age_s: float | None = None) -> VehicleState | Stale:
        """The newest state, or :class:`Stale` naming each part older than its limit at
        vehicle time ``now_s`` (or never received): ``max_age_s`` for attitude and
        position, ``max_airspeed_age_s`` (default the same) for airspeed. Position is
        carried to the attitude's time with its velocity."""
        limits = {"attitude": max_age_s, "position": max_age_s,
                  "airspeed": max_age_s if max_airspeed_age_s is None else max_airspeed_age_s}
        stale = staleness(self.ages_s(now_s), limits)
        if stale is not None:
            return stale
        a = self._attitude.newest
        assert a is not None  # ages_s found it
        state = self._state(Attitude(a.time_s, a.roll_rad, a.pitch_rad, a.yaw_rad), max_age_s)
        return state if state is not None else Stale("stale telemetry: no position near the attitude's time")

    def state_at(self, time_s: float, max_extrapolation_s: float, max_age_s: float) -> VehicleState | None:
        """The state at ``time_s`` (a frame's capture time): attitude as
        :meth:`attitude_at`, position interpolated (or carried by its velocity at most
        ``max_age_s``); None when either is not known at that time."""
        attitude = self.attitude_at(time_s, max_extrapolation_s, max_age_s)
        return None if attitude is None else self._state(attitude, max_age_s)

    def attitude_at(self, time_s: float, max_extrapolation_s: float, max_gap_s: float) -> Attitude | None:
        """:meth:`companion.link.history.AttitudeHistory.at`."""
        return self._attitude.at(time_s, max_extrapolation_s, max_gap_s)

    def _state(self, attitude: Attitude, max_age_s: float) -> VehicleState | None:
        position = self._position.at(attitude.time_s, max_age_s)
        if position is None or self._airspeed is None:
            return None
        north, east, alt = position
        return VehicleState(time_s=attitude.time_s, north_m=north, east_m=east, altitude_m=alt,
                            heading_rad=attitude.yaw_rad, airspeed_m_s=self._airspeed[1], roll_rad=attitude.roll_rad,
                            pitch_rad=attitude.pitch_rad)
