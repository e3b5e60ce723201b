"""Frame-to-frame tracking: an obstacle keeps its ``track_id`` and its kind.

Each track remembers its last extent, the aircraft heading then, the bearing rate of
each unclipped edge and a kind score. A new frame's detections are matched to the
tracks' predicted extents greedily by cost, the cost being the mean bearing difference
of the edges unclipped in both (or of the centres when no edge is).

Prediction. The obstacles are static, so a bearing changes for two reasons: the
aircraft turns (the bearing shifts by -(psi_now - psi_then), exactly) and it flies on
(parallax, slow: at most V / rho). With the heading given, an edge is predicted as
``last - (psi_now - psi_then) + parallax rate x elapsed``, the parallax rate being what
is left of the measured edge rate once the turn is taken out; without it, as ``last +
edge rate x elapsed``. The rate is applied over at most :data:`PREDICT_HORIZON_S` (the
turn term over the whole gap). So an obstacle that leaves the image across a border
while the aircraft turns, and comes back after the bank reverses, is found where the
heading says it must be, and keeps its id.

A match needs the cost, and the gap between the two extents, within a gate that widens
the longer the track has gone unseen (``gate_rad`` + ``gate_growth_rad_s`` x unseen
time). Unmatched detections start new tracks (ids count up from 1 and are never
reused); a track unseen for ``max_age_s`` is dropped. The age outlives the brain's
target-lost time (checked at config load), so a target that briefly leaves the view is
recognised when it returns.

Kind: a detection's outline evidence (px, companion.vision.detector) adds to the
score, + for a wall and - for a cylinder, after the old score decays by
``evidence_decay`` per frame; the track is a wall while its score is positive. So a
single unclear frame cannot flip a kind that many frames established, an obstacle
first seen too close to show its outline is a cylinder (score 0: passed by its edge,
the conservative reaction) until its outline says otherwise, and a wall's orientation
is reported only while it is a wall.

Range: a detection's foot range (companion.vision.detector, 7) is filtered per track by a
constant-velocity Kalman filter on (range, range rate) with white acceleration of
``range_accel_m_s2``; the observation reports the filtered range and its 1-sigma. A
detection without a foot leaves the filter to predict (its 1-sigma grows) for up to
:data:`RANGE_COAST_S`; after that the track has no range until the foot is seen again.

Settings: :class:`companion.config.TrackerConfig` (the mission file's ``tracker:``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.config import TrackerConfig
from companion.guidance import wrap_pi
from companion.messages import ObstacleKind, ObstacleObservation
from companion.vision.detector import Detection

PREDICT_HORIZON_S = 0.2
"""Edge rates extrapolate a track's extent over at most this long."""
EVIDENCE_CAP_PX = 20.0
"""Upper bound of the kind score's magnitude, px: keeps a kind revisable."""
RANGE_COAST_S = 1.0
"""A track's range is predicted without a foot for at most this long, s."""


@dataclass
class _RangeFilter:
    """Constant-velocity Kalman filter of one track's range (module docstring)."""

    range_m: float
    rate_m_s: float
    p_rr: float
    p_rv: float
    p_vv: float
    time_s: float
    """Time of the newest foot."""

    @classmethod
    def start(cls, range_m: float, sigma_m: float, time_s: float) -> _RangeFilter:
        return cls(range_m, 0.0, sigma_m * sigma_m, 0.0, 400.0, time_s)  # rate unknown: 20 m/s 1-sigma

    def propagated(self, dt: float, accel_m_s2: float) -> tuple[float, float, float, float]:
        """(range, range variance, covariance, rate variance) ``dt`` after the newest foot."""
        q = accel_m_s2 * accel_m_s2
        return (self.range_m + self.rate_m_s * dt,
                self.p_rr + dt * (2.0 * self.p_rv + dt * self.p_vv) + q * dt ** 4 / 4.0,
                self.p_rv + dt * self.p_vv + q * dt ** 3 / 2.0,
                self.p_vv + q * dt * dt)

    def predict(self, dt: float, accel_m_s2: float) -> None:
        self.range_m, self.p_rr, self.p_rv, self.p_vv = self.propagated(dt, accel_m_s2)

    def correct(self, range_m: float, sigma_m: float, time_s: float) -> None:
        s = self.p_rr + sigma_m * sigma_m
        k_r, k_v = self.p_rr / s, self.p_rv / s
        innovation = range_m - self.range_m
        self.range_m += k_r * innovation
        self.rate_m_s += k_v * innovation
        self.p_rr, self.p_rv, self.p_vv = ((1.0 - k_r) * self.p_rr, (1.0 - k_r) * self.p_rv,
                                           self.p_vv - k_v * self.p_rv)
        self.time_s = time_s


@dataclass
class _Track:
    track_id: int
    detection: Detection
    time_s: float
    heading_rad: float | None
    left_rate_rad_s: float = 0.0
    right_rate_rad_s: float = 0.0
    kind_score: float = 0.0
    range_filter: _RangeFilter | None = None

    def turn_rad(self, heading_rad: float | None) -> float:
        """Heading change since the track was last seen; 0 when either heading is unknown."""
        if heading_rad is None or self.heading_rad is None:
            return 0.0
        return wrap_pi(heading_rad - self.heading_rad)

    def predicted(self, time_s: float, heading_rad: float | None) -> tuple[float, float]:
        dt = min(time_s - self.time_s, PREDICT_HORIZON_S)
        turn = self.turn_rad(heading_rad)
        d = self.detection
        return (d.left_bearing_rad + self.left_rate_rad_s * dt - turn,
                d.right_bearing_rad + self.right_rate_rad_s * dt - turn)


class Tracker:
    """Assigns track ids and kinds to per-frame detections (module docstring)."""

    def __init__(self, config: TrackerConfig = TrackerConfig()):
        self.config = config
        self._tracks: list[_Track] = []
        self._next_id = 1
        self._last_time_s: float | None = None

    def reset(self) -> None:
        self._tracks.clear()
        self._last_time_s = None

    def update(self, time_s: float, detections: tuple[Detection, ...],
               heading_rad: float | None = None) -> tuple[ObstacleObservation, ...]:
        """Match, update and report; observations are ordered left to right.

        ``heading_rad`` is the aircraft heading psi at the frame's capture time (None if
        unknown: the prediction then uses the measured edge rates only).
        """
        if not math.isfinite(time_s):
            raise ValueError(f"tracker: time must be finite, got {time_s}")
        if heading_rad is not None and not math.isfinite(heading_rad):
            raise ValueError(f"tracker: the heading must be finite or None, got {heading_rad}")
        if self._last_time_s is not None and time_s < self._last_time_s:
            self.reset()  # the clock went back (a new run or a replayed file): start afresh
        self._last_time_s = time_s
        cfg = self.config
        self._tracks = [t for t in self._tracks if time_s - t.time_s <= cfg.max_age_s]
        pairs = []
        for ti, track in enumerate(self._tracks):
            pl, pr = track.predicted(time_s, heading_rad)
            gate = cfg.gate_rad + cfg.gate_growth_rad_s * (time_s - track.time_s)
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
            found = track_of.get(di)
            if found is None:
                track = _Track(self._next_id, det, time_s, heading_rad)
                self._next_id += 1
                self._tracks.append(track)
            else:
                track = found
                _advance(track, det, time_s, heading_rad)
            track.kind_score = _score(track.kind_score, det, cfg.evidence_decay)
            kind = ObstacleKind.WALL if track.kind_score > 0.0 else ObstacleKind.CYLINDER
            range_m, range_sigma_m = _range(track, det, time_s, cfg.range_accel_m_s2)
            out.append(ObstacleObservation(
                track_id=track.track_id,
                kind=kind,
                left_bearing_rad=det.left_bearing_rad,
                right_bearing_rad=det.right_bearing_rad,
                left_clipped=det.left_clipped,
                right_clipped=det.right_clipped,
                wall_relative_heading_rad=det.wall_relative_heading_rad if kind is ObstacleKind.WALL else None,
                range_m=range_m,
                range_sigma_m=range_sigma_m,
                foot=det.foot,
            ))
        out.sort(key=lambda ob: ob.left_bearing_rad)
        return tuple(out)


def _range(track: _Track, det: Detection, time_s: float, accel_m_s2: float) -> tuple[float | None, float | None]:
    """Filter the track's range with this detection's foot (module docstring): the range
    and its 1-sigma, or (None, None)."""
    rf, foot = track.range_filter, det.foot
    if rf is not None and time_s - rf.time_s > RANGE_COAST_S:
        rf = track.range_filter = None
    if foot is not None:
        if rf is None:
            rf = track.range_filter = _RangeFilter.start(foot.range_m, foot.range_sigma_m, time_s)
        else:
            rf.predict(time_s - rf.time_s, accel_m_s2)
            rf.correct(foot.range_m, foot.range_sigma_m, time_s)
        return rf.range_m, math.sqrt(max(rf.p_rr, 0.0))
    if rf is None:
        return None, None
    # No foot in this frame: report the prediction from the newest foot (the filter keeps its state).
    range_m, p_rr, _, _ = rf.propagated(time_s - rf.time_s, accel_m_s2)
    return range_m, math.sqrt(max(p_rr, 0.0))


def _advance(track: _Track, det: Detection, time_s: float, heading_rad: float | None) -> None:
    """Update a matched track; its edge rates are the bearing rates less the turn rate
    (the parallax) when the headings are known."""
    dt = time_s - track.time_s
    old = track.detection
    turn = track.turn_rad(heading_rad)
    if dt > 0.0:
        if not (old.left_clipped or det.left_clipped):
            rate = (det.left_bearing_rad - old.left_bearing_rad + turn) / dt
            track.left_rate_rad_s = 0.5 * (track.left_rate_rad_s + rate)
        if not (old.right_clipped or det.right_clipped):
            rate = (det.right_bearing_rad - old.right_bearing_rad + turn) / dt
            track.right_rate_rad_s = 0.5 * (track.right_rate_rad_s + rate)
    track.detection = det
    track.time_s = time_s
    track.heading_rad = heading_rad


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
