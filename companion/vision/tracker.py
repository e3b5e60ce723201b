"""Frame-to-frame tracking: an obstacle keeps its ``track_id`` and its kind.

Each track remembers its last extent, the bearing rate of each unclipped edge and a
kind score. A new frame's detections are matched to the tracks' predicted extents
(last extent + rate x elapsed time, the rate applied over at most
:data:`PREDICT_HORIZON_S`) greedily by cost, the cost being the mean bearing
difference of the edges unclipped in both (or of the centres when no edge is). A
match needs the cost, and the gap between the two extents, within a gate that widens
the longer the track has gone unseen (``gate_rad`` + ``gate_growth_rad_s`` x unseen
time): an obstacle that leaves the image across a border while the aircraft turns,
and comes back across it, keeps its id. Unmatched detections start new tracks (ids
count up from 1 and are never reused); a track unseen for ``max_age_s`` is dropped.
The default age outlives the brain's target-lost time (companion.navigation), so a
target that briefly leaves the view is recognised when it returns.

Kind: a detection's outline evidence (px, companion.vision.detector) adds to the
score, + for a wall and - for a cylinder, after the old score decays by
``evidence_decay`` per frame; the track is a wall while its score is positive. So a
single unclear frame cannot flip a kind that many frames established, an obstacle
first seen too close to show its outline is a cylinder (score 0: passed by its edge,
the conservative reaction) until its outline says otherwise, and a wall's orientation
is reported only while it is a wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.messages import ObstacleKind, ObstacleObservation
from companion.vision.detector import Detection

PREDICT_HORIZON_S = 0.2
"""Edge rates extrapolate a track's extent over at most this long."""
EVIDENCE_CAP_PX = 20.0
"""Upper bound of the kind score's magnitude, px: keeps a kind revisable."""


@dataclass
class _Track:
    track_id: int
    detection: Detection
    time_s: float
    left_rate_rad_s: float = 0.0
    right_rate_rad_s: float = 0.0
    kind_score: float = 0.0

    def predicted(self, time_s: float) -> tuple[float, float]:
        dt = min(time_s - self.time_s, PREDICT_HORIZON_S)
        d = self.detection
        return d.left_bearing_rad + self.left_rate_rad_s * dt, d.right_bearing_rad + self.right_rate_rad_s * dt


class Tracker:
    """Assigns track ids and kinds to per-frame detections (module docstring)."""

    def __init__(self, gate_rad: float = math.radians(5.0), max_age_s: float = 2.0, evidence_decay: float = 0.95,
                 gate_growth_rad_s: float = math.radians(20.0)):
        if not gate_rad > 0.0:
            raise ValueError(f"gate_rad must be positive, got {gate_rad}")
        if not gate_growth_rad_s >= 0.0:
            raise ValueError(f"gate_growth_rad_s must be >= 0, got {gate_growth_rad_s}")
        if not max_age_s > 0.0:
            raise ValueError(f"max_age_s must be positive, got {max_age_s}")
        if not 0.0 < evidence_decay <= 1.0:
            raise ValueError(f"evidence_decay must be in (0, 1], got {evidence_decay}")
        self.gate_rad = gate_rad
        self.max_age_s = max_age_s
        self.evidence_decay = evidence_decay
        self.gate_growth_rad_s = gate_growth_rad_s
        self._tracks: list[_Track] = []
        self._next_id = 1
        self._last_time_s: float | None = None

    def reset(self) -> None:
        self._tracks.clear()
        self._last_time_s = None

    def update(self, time_s: float, detections: tuple[Detection, ...]) -> tuple[ObstacleObservation, ...]:
        """Match, update and report; observations are ordered left to right."""
        if not math.isfinite(time_s):
            raise ValueError(f"tracker: time must be finite, got {time_s}")
        if self._last_time_s is not None and time_s < self._last_time_s:
            self.reset()  # the clock went back (a new run or a replayed file): start afresh
        self._last_time_s = time_s
        self._tracks = [t for t in self._tracks if time_s - t.time_s <= self.max_age_s]
        pairs = []
        for ti, track in enumerate(self._tracks):
            pl, pr = track.predicted(time_s)
            gate = self.gate_rad + self.gate_growth_rad_s * (time_s - track.time_s)
            for di, det in enumerate(detections):
                cost = _match_cost(track.detection, pl, pr, det, gate)
                if cost <= gate:
                    pairs.append((cost, ti, di))
        pairs.sort()
        track_of: dict[int, _Track] = {}
        used_tracks: set[int] = set()
        for _, ti, di in pairs:
            if ti in used_tracks or di in track_of:
                continue
            used_tracks.add(ti)
            track_of[di] = self._tracks[ti]
        out = []
        for di, det in enumerate(detections):
            track = track_of.get(di)
            if track is None:
                track = _Track(self._next_id, det, time_s)
                self._next_id += 1
                self._tracks.append(track)
            else:
                self._advance(track, det, time_s)
            track.kind_score = _score(track.kind_score, det, self.evidence_decay)
            kind = ObstacleKind.WALL if track.kind_score > 0.0 else ObstacleKind.CYLINDER
            out.append(ObstacleObservation(
                track_id=track.track_id,
                kind=kind,
                left_bearing_rad=det.left_bearing_rad,
                right_bearing_rad=det.right_bearing_rad,
                left_clipped=det.left_clipped,
                right_clipped=det.right_clipped,
                wall_relative_heading_rad=det.wall_relative_heading_rad if kind is ObstacleKind.WALL else None,
            ))
        out.sort(key=lambda ob: ob.left_bearing_rad)
        return tuple(out)

    @staticmethod
    def _advance(track: _Track, det: Detection, time_s: float) -> None:
        dt = time_s - track.time_s
        old = track.detection
        if dt > 0.0:
            if not (old.left_clipped or det.left_clipped):
                track.left_rate_rad_s = 0.5 * (track.left_rate_rad_s + (det.left_bearing_rad - old.left_bearing_rad) / dt)
            if not (old.right_clipped or det.right_clipped):
                track.right_rate_rad_s = 0.5 * (
                    track.right_rate_rad_s + (det.right_bearing_rad - old.right_bearing_rad) / dt
                )
        track.detection = det
        track.time_s = time_s


def _match_cost(old: Detection, pred_left: float, pred_right: float, det: Detection, gate: float) -> float:
    """Mean bearing difference of the edges both see; inf unless the extents overlap
    once the predicted one is widened by the gate."""
    if det.right_bearing_rad < pred_left - gate or det.left_bearing_rad > pred_right + gate:
        return math.inf
    diffs = []
    if not (old.left_clipped or det.left_clipped):
        diffs.append(abs(det.left_bearing_rad - pred_left))
    if not (old.right_clipped or det.right_clipped):
        diffs.append(abs(det.right_bearing_rad - pred_right))
    if not diffs:
        return 0.5 * abs(det.left_bearing_rad + det.right_bearing_rad - pred_left - pred_right)
    return sum(diffs) / len(diffs)


def _score(score: float, det: Detection, decay: float) -> float:
    score *= decay
    if det.kind_evidence is ObstacleKind.WALL:
        score += det.evidence_px
    elif det.kind_evidence is ObstacleKind.CYLINDER:
        score -= det.evidence_px
    return max(-EVIDENCE_CAP_PX, min(EVIDENCE_CAP_PX, score))
