"""What a companion run leaves behind, written as it flies (bounded memory for flights of hours).

``--log-dir DIR`` receives:

* ``control.csv``: one row per brain step whose target was sent (:data:`CONTROL_COLUMNS`),
  appended as it happens;
* ``events.log``: every state change and brain event, ``time_s  text`` per line, text
  with control characters escaped (a vehicle STATUSTEXT can hold anything);
* ``latency.json`` at the end: frame-to-target latency percentiles (from a bounded,
  seeded reservoir sample), frame counts, dropped frames by reason, the final state,
  the messages a signed MAVLink link refused by reason (``signing_refused``, null unsigned).

Without a log directory only the figures are kept.
"""

from __future__ import annotations

import collections
import csv
import json
import math
import random
from pathlib import Path

CONTROL_COLUMNS = (
    "time_s", "mode", "waypoint_index", "target_id", "eta_hat_rad", "eta_d_rad", "roll_cmd_rad",
    "pitch_cmd_rad", "thrust", "mission_complete", "measurement",
)
"""Columns of control.csv: one row per brain step whose target was sent."""
LATENCY_RESERVOIR = 20000
"""Latency samples kept for the percentiles (reservoir sampling beyond that)."""


def escape(text: str) -> str:
    """One log line: newlines, tabs and other control characters as escapes."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)


class Recorder:
    """Streams the run's records to ``log_dir`` (None: keep figures only)."""

    def __init__(self, log_dir: Path | None) -> None:
        self.frames = 0
        self.measurements = 0
        self.dropped: collections.Counter[str] = collections.Counter()
        """Frames not flown on, by reason."""
        self._latencies: list[float] = []
        self._latency_count = 0
        self._rng = random.Random(0)
        self._dir = log_dir
        self._csv_file = self._events_file = None
        self._csv = None
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
            self._csv_file = (log_dir / "control.csv").open("w", newline="")
            self._csv = csv.writer(self._csv_file)
            self._csv.writerow(CONTROL_COLUMNS)
            self._events_file = (log_dir / "events.log").open("w")

    def event(self, time_s: float, text: str) -> None:
        if self._events_file is not None:
            self._events_file.write(f"{time_s:9.2f}  {escape(text)}\n")
            self._events_file.flush()

    def row(self, values: tuple) -> None:
        if self._csv is not None:
            self._csv.writerow(["" if x is None else (f"{x:.6g}" if isinstance(x, float) else x) for x in values])

    def latency(self, ms: float) -> None:
        self._latency_count += 1
        if len(self._latencies) < LATENCY_RESERVOIR:
            self._latencies.append(ms)
            return
        k = self._rng.randrange(self._latency_count)
        if k < LATENCY_RESERVOIR:
            self._latencies[k] = ms

    def figures(self, lockstep: bool, final_state: str, signing_refused: dict[str, int] | None = None) -> dict:
        lat = sorted(self._latencies)
        return {
            "frames": self.frames,
            "measurements": self.measurements,
            "frames_dropped": dict(self.dropped),
            "latency_samples": self._latency_count,
            "latency_p50_ms": _percentile(lat, 50),
            "latency_p99_ms": _percentile(lat, 99),
            "latency_max_ms": lat[-1] if lat else None,
            "lockstep": lockstep,
            "final_state": final_state,
            "signing_refused": signing_refused,
        }

    def close(self, lockstep: bool, final_state: str, signing_refused: dict[str, int] | None = None) -> dict:
        """Write latency.json, close the files; returns the figures. ``signing_refused``:
        the messages a signed link refused, by reason (None: the link is not signed)."""
        figures = self.figures(lockstep, final_state, signing_refused)
        for f in (self._csv_file, self._events_file):
            if f is not None:
                f.close()
        self._csv_file = self._events_file = self._csv = None
        if self._dir is not None:
            (self._dir / "latency.json").write_text(json.dumps(figures, indent=1) + "\n")
        return figures


def _percentile(sorted_values: list[float], q: float) -> float | None:
    if not sorted_values:
        return None
    k = (len(sorted_values) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (k - lo)
