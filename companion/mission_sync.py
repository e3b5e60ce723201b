"""The autopilot's mission kept in step with the vehicle (``mission.source: autopilot``), as I/O.

Downloaded at start (without it there is nothing to fly: the run ends with a
:class:`LinkError` that says why) and again when MISSION_CURRENT says it changed
(companion.mission: :meth:`AutopilotMission.total_changed`); a download that fails
then keeps the mission flown and is tried again at the next change.
"""

from __future__ import annotations

from collections.abc import Callable

from companion.config import MAX_DISTANCE_M, MissionConfig
from companion.flight import Flight
from companion.ground import SEVERITY_INFO, SEVERITY_WARNING
from companion.link.base import LinkError, VehicleLink
from companion.mission import AutopilotMission, MissionError, from_items


class MissionSync:
    """Downloads of the vehicle's mission into the flight (module docstring)."""

    def __init__(self, config: MissionConfig, link: VehicleLink, flight: Flight,
                 say: Callable[[int, str], None], event: Callable[[str], None]) -> None:
        self.config = config
        self._link = link
        self._flight = flight
        self._say = say
        self._event = event
        self._tried_total: int | None = None
        """The vehicle's item count last downloaded for (once per change)."""

    async def start(self) -> None:
        """The first download (:class:`LinkError` if there is no mission to fly)."""
        try:
            self._flight.set_mission(await self._download())
        except MissionError as err:
            raise LinkError(f"mission.source autopilot: {err}") from None

    async def check(self) -> None:
        """Download the mission again if the vehicle's MISSION_CURRENT says it changed."""
        mission, total = self._flight.mission, self._link.telemetry.mission_total
        if mission is None or total is None or not mission.total_changed(total) or total == self._tried_total:
            return
        self._tried_total = total  # once per change: a total the download does not explain is not asked again
        self._say(SEVERITY_INFO, f"mission: changed on the vehicle ({total} items, was {mission.expected_total}); "
                                 "downloading it again")
        try:
            self._flight.set_mission(await self._download())
        except (LinkError, MissionError) as err:
            self._say(SEVERITY_WARNING, f"mission: {err}; still flying the mission downloaded before")

    async def _download(self) -> AutopilotMission:
        """The vehicle's mission, downloaded and placed (:class:`LinkError`, :class:`MissionError`)."""
        md = self.config.mission
        items, home = await self._link.download_mission(md.download_timeout_s, md.download_attempts)
        mission = from_items(items, home, self._flight.autopilot, MAX_DISTANCE_M)
        self._say(SEVERITY_INFO, f"mission: downloaded from the autopilot: {mission.describe()}")
        for text in mission.skipped:
            self._event(f"mission: not on the companion's path: {text}")
        return mission
