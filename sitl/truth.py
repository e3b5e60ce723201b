"""What ``sitl serve`` keeps of the truth, in bounded memory for flights of hours.

* ``truth.csv`` (:data:`TRUTH_COLUMNS`): one row per simulation step, streamed to disk
  as it flies (nothing of it stays in memory);
* the scoring for the summary (:class:`sitl.sim.TruthScore`: collision, clearance,
  waypoints: a few numbers);
* the events (notes, STATUSTEXTs), kept for ``sitl.json`` up to :data:`MAX_EVENTS_KEPT`
  and counted beyond (every one is also in the process's log).

Without a record directory only the scores and events are kept.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from companion.config import MissionConfig
from sitl.sim import TruthScore
from sitl.world import World

if TYPE_CHECKING:
    from sitl.autopilot import SimAutopilot

TRUTH_COLUMNS = ("time_s", "north_m", "east_m", "altitude_m", "heading_rad", "roll_rad", "pitch_rad",
                 "airspeed_m_s", "roll_cmd_rad", "mode", "clearance_m")
"""Columns of truth.csv, one row per simulation step (after the step)."""
MAX_EVENTS_KEPT = 5000
"""Events kept for sitl.json; later ones are only counted (and in the log)."""


class TruthRecorder:
    """Scores each step from truth and streams truth.csv to ``record_dir`` (None: no file)."""

    def __init__(self, config: MissionConfig, world: World, north_m: float, east_m: float,
                 record_dir: Path | None):
        self.score = TruthScore(config, world, north_m, east_m)
        self.events: list[tuple[float, str]] = []
        self.events_not_kept = 0
        self._dir = record_dir
        self._file: IO[str] | None = None
        self._csv: Any = None
        if record_dir is not None:
            record_dir.mkdir(parents=True, exist_ok=True)
            self._file = (record_dir / "truth.csv").open("w", newline="")
            self._csv = csv.writer(self._file)
            self._csv.writerow(TRUTH_COLUMNS)

    def event(self, time_s: float, text: str) -> None:
        if len(self.events) < MAX_EVENTS_KEPT:
            self.events.append((time_s, text))
        else:
            self.events_not_kept += 1

    def step(self, north0_m: float, east0_m: float, autopilot: SimAutopilot) -> list[str]:
        """Score the step the autopilot has just flown from (north0, east0) and write its
        row (:data:`TRUTH_COLUMNS`); returns the step's events (collision, waypoints)."""
        s, lon = autopilot.truth, autopilot.longitudinal
        row = (autopilot.time_s, s.north_m, s.east_m, lon.altitude_m, s.heading_rad, s.roll_rad,
               lon.pitch_rad, lon.airspeed_m_s, autopilot.roll_cmd_rad, autopilot.mode.name)
        events = self.score.step(north0_m, east0_m, s.north_m, s.east_m)
        if self._csv is not None:
            self._csv.writerow([f"{x:.6f}" if isinstance(x, float) else x
                                for x in (*row, self.score.clearance_m)])
        return events

    def write(self, record: dict) -> None:
        """Flush truth.csv and write sitl.json: ``record`` plus the scores and the events."""
        if self._dir is None:
            return
        if self._file is not None:
            self._file.flush()
        s = self.score
        record = record | {
            "collided": s.collided,
            "min_clearance_m": s.min_clearance_m,
            "waypoints_reached": s.waypoints.reached,
            "events": [[round(t, 3), text] for t, text in self.events],
            "events_not_kept": self.events_not_kept,
        }
        tmp = self._dir / "sitl.json.tmp"  # whole or absent: sitl fly waits for it
        tmp.write_text(json.dumps(record, indent=2) + "\n")
        tmp.replace(self._dir / "sitl.json")

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = self._csv = None
