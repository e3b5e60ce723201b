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
``evidence_decay`` per frame; the track is a wall while its score exceeds
``wall_score_px``. So a single unclear frame cannot flip a kind that many frames
established, nor can one weak frame make a wall; an obstacle first seen too close to
show its outline is a cylinder (score 0: passed by its edge, the conservative
reaction) until its outline says otherwise; a wall whose evidence has decayed away
(fig 5: a far cylinder's score from 3 weak frames, still 1e-3 and so a wall 50 s
later) is a cylinder again; and a wall's orientation is reported only while it is a
wall. Two rules over frames weigh the outline against physics:

* the ranges judge too: where the track's foot range and both its edges' ranges as
  static points (motion parallax, below) fit a cylinder (equal tangent lengths T, the
  nearest point at T (1 - sin beta) / cos beta) and not a wall (the nearest point of
  the segment between its ends), or the reverse, the frame adds
  ``range_kind_evidence_px`` for that kind (companion.vision.kind.ranged_kind), when
  the other model fits them worse by a chi-square of ``range_agree_sigma`` squared (a
  thin far obstacle, whose two models' nearest points lie within the errors, or one
  with an edge ranged on another obstacle behind it, adds nothing). A ground line in
  front of a cylinder's base can make its outline a line for a few frames; its ranges
  still say cylinder;
* a detection with both edges clipped (the obstacle fills the view) shows no
  silhouette edge, so no cylinder can be fitted to its outline and a near cylinder's
  base arc over part of the view passes for a wall's line: its outline evidence does
  not count against a track that is a cylinder (it still counts for a track that is a
  wall or undecided).

Range: two filters per track, fused for the report (and so for the pipeline's gate at
the detection range). Each is a constant-velocity Kalman filter on (range, range rate) of
the nearest point with white acceleration of ``range_accel_m_s2``:

* the foot filter: each detection's foot range (companion.vision.detector, 7). A foot
  farther than ``range_agree_sigma`` of the innovation's 1-sigma from the filter's
  prediction is an outlier and not filtered (one frame's ground line, or a piece of the
  obstacle matched in its place); after ``foot_outlier_frames`` consecutive outliers the
  filter starts again from the newest foot (the lasting disagreement is the filter's);
* the motion filter, from the bearings over time and the airspeed
  (companion.vision.ranging), when both are given: each track keeps the last
  ``ranging_window_s`` of its unclipped edges' and centre's world line-of-sight angles
  (psi + eta) and of its angular width, and a cylinder's centre is ranged by motion
  parallax and by time to contact (the growth of its width), both turned into its
  nearest surface point; a wall whose two edges are both ranged as static points (below)
  has its nearest point on the segment between them
  (:func:`companion.vision.ranging.segment_range`; unless the ranges say wall,
  companion.vision.kind.ranged_kind, the nearer of that and the nearest point of a
  cylinder with those two tangent points: the edges may be a cylinder's taken for a
  wall's, and its nearest point is nearer than the chord's), from which the filter starts again
  each frame with a static point's range rate (the ends' filters carry the frames'
  information) and coasts, as every filter does, for :data:`RANGE_COAST_S` once an end
  leaves the view.

The reported ``range_m`` / ``range_sigma_m``: :func:`companion.vision.ranging.fuse_ranges`
of the two filters' ranges (either one alone; both agreeing within
``range_agree_sigma``: their inverse-variance mean; apart: the motion range). So where
the motion cues have a range, a foot that disagrees with it cannot bring a far obstacle
within the detection range, and a motion range nearer than the foot is reported near.
A foot filter the motion range disagreed with stays refuted when the motion range lapses
(its edges clipped or lost for :data:`RANGE_COAST_S`): the track then has no range, and is
reported as near, until a new foot filter starts (a textured cylinder field: a cylinder
24 m off, ranged 35 m by parallax while its foot read 255-285 m on a ground line, took that
foot the frame its parallax lapsed, was gated out as beyond r_det and was flown into).
Without the airspeed, or before a track's motion cues have passed the static-point test
(about ``ranging_window_s`` after it is first seen), the foot alone ranges it.

Each unclipped edge is ranged by motion parallax as a static point, in a filter of its
own; a wall's are reported as ``left_range_m`` / ``right_range_m`` with their 1-sigma (a
cylinder's edges are its tangent points: they judge its kind only, above). A wall's
real end is such a point (the pipeline flags it a real end when it is nearer than the
detection range, companion.vision.pipeline); the paper's virtual obstacle is not (it
reads far, or gives no estimate).

A wall's edge is reported without its static-point range in a frame where the edge's own
foot (where it meets the ground, followed down: ``Detection.edge_feet_m``) is farther than
that range by ``range_agree_sigma``: a curved wall's far silhouette slides along the wall as
the aircraft flies and can pass the static-point test at any range (fig 7 over MAVLink: 23 +-
3 m and 48 +- 7 m for silhouettes whose feet were 930 and 670 m off, flagged real ends).

A rate fitted over the window is the rate at the window's mean time, so its range is
carried to the frame's time along rho_dot = -V cos(eta) (eq (2)). The static-point test:
an estimate is used only while it agrees (``ranging_consistency_sigma``) with the one half
a window earlier carried along the same rho_dot; a point that slides (the virtual
obstacle, which keeps its range r_det while its parallax range wanders) fails it, and an
edge needs ``ranging_min_samples`` frames and half a window more unclipped before its
first range. (The two fits share half their samples at most: the test is the stricter
the longer that lag, and the later.) A filter started from these cues starts with a
static point's range rate, -V cos(eta). Consecutive frames'
windows share their samples, so each estimate enters its filter with its variance times
the number of samples (n frames then carry one window's information, not n windows').
A filter with no measurement predicts (its 1-sigma grows) for up to :data:`RANGE_COAST_S`;
after that the track (or edge) has no range until it is measured again.

Settings: :class:`companion.config.TrackerConfig` (the mission file's ``tracker:``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from companion.config import TrackerConfig
from companion.guidance import wrap_pi
from companion.messages import ObstacleKind, ObstacleObservation
from companion.vision import ranging
from companion.vision.detector import Detection
from companion.vision.kind import ranged_kind

PREDICT_HORIZON_S = 0.2
"""Edge rates extrapolate a track's extent over at most this long."""
EVIDENCE_CAP_PX = 20.0
"""Upper bound of the kind score's magnitude, px: keeps a kind revisable."""
RANGE_COAST_S = 1.0
"""A track's (or an edge's) range is predicted without a measurement for at most this long, s."""
_EdgeRanges = tuple[ranging.RangeEstimate | None, ranging.RangeEstimate | None]
"""A track's left and right edges' ranges as static points in one frame (None: not ranged)."""
STATIC_RATE_SIGMA_M_S = 2.0
"""1-sigma of a static point's range rate -V cos(eta) when a filter starts from parallax or
time to contact (the bearing's error over the window and the turn within it), m/s."""


@dataclass
class _RangeFilter:
    """Constant-velocity Kalman filter of one track's range (module docstring)."""

    range_m: float
    rate_m_s: float
    p_rr: float
    p_rv: float
    p_vv: float
    time_s: float
    """Time of the newest measurement."""
    refuted: bool = False
    """A foot filter only: the track's motion range disagreed with it (module docstring)."""

    @classmethod
    def start(cls, range_m: float, sigma_m: float, time_s: float, rate_m_s: float | None = None) -> _RangeFilter:
        """From a first measurement; ``rate_m_s``: a static point's range rate -V cos(eta)
        when the measurement is of one (else the rate is unknown: 0, 20 m/s 1-sigma)."""
        if rate_m_s is None:
            return cls(range_m, 0.0, sigma_m * sigma_m, 0.0, 400.0, time_s)
        return cls(range_m, rate_m_s, sigma_m * sigma_m, 0.0, STATIC_RATE_SIGMA_M_S ** 2, time_s)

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
class _Samples:
    """A track's recent samples of one angle for the rate fits (module docstring): times,
    the angle (unwrapped), and the bearing from the nose then."""

    times: deque[float] = field(default_factory=deque)
    values: deque[float] = field(default_factory=deque)
    bearings: deque[float] = field(default_factory=deque)

    def add(self, time_s: float, value: float, bearing_rad: float, window_s: float) -> None:
        if self.values:
            value = self.values[-1] + wrap_pi(value - self.values[-1])
        self.times.append(time_s)
        self.values.append(value)
        self.bearings.append(bearing_rad)
        while time_s - self.times[0] > window_s:
            for q in (self.times, self.values, self.bearings):
                q.popleft()

    def clear(self) -> None:
        for q in (self.times, self.values, self.bearings):
            q.clear()


@dataclass
class _Track:
    track_id: int
    detection: Detection
    time_s: float
    heading_rad: float | None
    left_rate_rad_s: float = 0.0
    right_rate_rad_s: float = 0.0
    kind_score: float = 0.0
    foot_filter: _RangeFilter | None = None
    """The nearest point's range from the feet (module docstring)."""
    foot_outliers: int = 0
    """Consecutive frames whose foot was an outlier of ``foot_filter``."""
    motion_filter: _RangeFilter | None = None
    """The nearest point's range from parallax and time to contact (module docstring)."""
    left_los: _Samples = field(default_factory=lambda: _Samples())
    """World line-of-sight angle psi + eta of the left edge while unclipped (ranging)."""
    right_los: _Samples = field(default_factory=lambda: _Samples())
    centre_los: _Samples = field(default_factory=lambda: _Samples())
    """The centre's, while both edges are unclipped."""
    width: _Samples = field(default_factory=lambda: _Samples())
    """The angular width (and the centre's bearing), while both edges are unclipped."""
    left_static: _Static = field(default_factory=lambda: _Static())
    right_static: _Static = field(default_factory=lambda: _Static())
    centre_static: _Static = field(default_factory=lambda: _Static())
    width_static: _Static = field(default_factory=lambda: _Static())
    left_range: _RangeFilter | None = None
    """The left edge's range as a static point (walls: a real end, by parallax)."""
    right_range: _RangeFilter | None = None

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
               heading_rad: float | None = None, airspeed_m_s: float | None = None
               ) -> tuple[ObstacleObservation, ...]:
        """Match, update and report; observations are ordered left to right.

        ``heading_rad`` is the aircraft heading psi at the frame's capture time (None if
        unknown: the prediction then uses the measured edge rates only, and there is no
        parallax). ``airspeed_m_s`` is the airspeed then (None if unknown: no range without
        the foot).
        """
        if not math.isfinite(time_s):
            raise ValueError(f"tracker: time must be finite, got {time_s}")
        if heading_rad is not None and not math.isfinite(heading_rad):
            raise ValueError(f"tracker: the heading must be finite or None, got {heading_rad}")
        if airspeed_m_s is not None and not (math.isfinite(airspeed_m_s) and airspeed_m_s >= 0.0):
            raise ValueError(f"tracker: the airspeed must be a finite number >= 0 or None, got {airspeed_m_s}")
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
            _sample(track, det, time_s, heading_rad, cfg.ranging_window_s)
            cues = _Cues(cfg, time_s, airspeed_m_s) if airspeed_m_s else None
            # Every unclipped edge is ranged as a static point: a wall's are its ends (reported),
            # a cylinder's its tangent points (used for the kind only, below).
            edges = (_estimate(_edge_range(track, True, det.left_clipped, time_s, cfg.range_accel_m_s2, cues)),
                     _estimate(_edge_range(track, False, det.right_clipped, time_s, cfg.range_accel_m_s2, cues)))
            foot = _foot_range(track, det, time_s, cfg)
            track.kind_score = _ranged_score(track.kind_score, det, foot, edges, cfg)
            kind = ObstacleKind.WALL if track.kind_score > cfg.wall_score_px else ObstacleKind.CYLINDER
            left: tuple[float | None, float | None] = (None, None)
            right = left
            if kind is ObstacleKind.WALL:
                left, right = (_pair(_standing(e, own, cfg.range_agree_sigma)) for e, own in zip(edges, det.edge_feet_m,
                                                                                              strict=True))
            range_m, range_sigma_m = _range(track, det, kind, time_s, cfg, cues, foot, edges)
            out.append(ObstacleObservation(
                track_id=track.track_id,
                kind=kind,
                left_bearing_rad=det.left_bearing_rad,
                right_bearing_rad=det.right_bearing_rad,
                left_clipped=det.left_clipped,
                right_clipped=det.right_clipped,
                wall_relative_heading_rad=det.wall_relative_heading_rad if kind is ObstacleKind.WALL else None,
                left_range_m=left[0],
                left_range_sigma_m=left[1],
                right_range_m=right[0],
                right_range_sigma_m=right[1],
                range_m=range_m,
                range_sigma_m=range_sigma_m,
                foot=det.foot,
            ))
        out.sort(key=lambda ob: ob.left_bearing_rad)
        return tuple(out)


@dataclass
class _Static:
    """One ranging cue's recent estimates (time, range, 1-sigma, bearing) for the
    static-point test (module docstring)."""

    past: deque[tuple[float, float, float, float]] = field(default_factory=deque)

    def consistent(self, time_s: float, est: ranging.RangeEstimate, eta: float, cues: _Cues) -> bool:
        """Add this frame's estimate; is it what the estimate half a window before predicts
        for a static point (rho_dot = -V cos(eta), eq (2)), within the gate?"""
        window = cues.config.ranging_window_s
        past = self.past
        past.append((time_s, est.range_m, est.sigma_m, eta))
        while time_s - past[0][0] > 2.0 * window:
            past.popleft()
        prior = None
        for entry in past:
            if time_s - entry[0] < 0.5 * window:
                break
            prior = entry
        if prior is None:
            return False
        t0, r0, s0, eta0 = prior
        predicted = r0 - cues.airspeed_m_s * math.cos(0.5 * (eta0 + eta)) * (time_s - t0)
        return ranging.ranges_agree(est, ranging.RangeEstimate(predicted, s0), cues.config.ranging_consistency_sigma)


@dataclass(frozen=True)
class _Fix:
    """A ranging cue's estimate carried to the frame's time, its bearing and sample count."""

    estimate: ranging.RangeEstimate
    bearing_rad: float
    samples: int

    def measurement(self, first: bool) -> ranging.RangeEstimate:
        """As a filter measurement: the variance times the samples the next frames' fits
        share (module docstring), except for a filter's ``first``, which shares none."""
        return self.estimate if first else ranging.RangeEstimate(
            self.estimate.range_m, self.estimate.sigma_m * math.sqrt(self.samples))


@dataclass(frozen=True)
class _Cues:
    """What the rate fits of one frame need (module docstring)."""

    config: TrackerConfig
    time_s: float
    airspeed_m_s: float

    def parallax(self, los: _Samples) -> _Fix | None:
        """A static point's range now from its line-of-sight samples (module docstring)."""
        found = self._fit(los, self.config.ranging_bearing_sigma_rad)
        if found is None:
            return None
        fit, eta, n = found
        c = self.config
        est = ranging.parallax_range(eta, fit.rate_per_s, fit.sigma_per_s, self.airspeed_m_s,
                                     c.parallax_min_abs_sin, c.ranging_max_relative_sigma)
        return None if est is None else self._now(est, eta, fit.mean_time_s, n)

    def width_growth(self, width: _Samples) -> _Fix | None:
        """A cylinder centre's range now from its width's growth (module docstring); the
        width's noise is two edges', sqrt(2) times one's."""
        found = self._fit(width, math.sqrt(2.0) * self.config.ranging_bearing_sigma_rad)
        if found is None:
            return None
        fit, eta, n = found
        c = self.config
        est = ranging.width_growth_range(fit.mean_value, fit.rate_per_s, fit.sigma_per_s, eta, self.airspeed_m_s,
                                         c.ttc_min_cos, c.ranging_max_relative_sigma)
        return None if est is None else self._now(est, eta, fit.mean_time_s, n)

    def _fit(self, samples: _Samples, noise_floor: float) -> tuple[ranging.Slope, float, int] | None:
        """(slope, mean bearing, samples used) over the window, or over its newest half when
        that is the more precise: the older half then disagrees (the point changed, such as
        a wall's end taking over from the virtual obstacle), and the residual says so."""
        n_min = self.config.ranging_min_samples
        n = len(samples.times)
        if n < n_min:
            return None
        fit = ranging.fit_slope(samples.times, samples.values, noise_floor)
        if fit is None:
            return None
        best = fit, math.fsum(samples.bearings) / n, n
        # Half the samples over half the span have 1/8 of sum (t - t_mean)^2: the half can
        # be the more precise only if the whole's noise exceeds sqrt(8) times the floor.
        k = n // 2
        if k >= n_min and fit.noise > math.sqrt(8.0) * noise_floor:
            half = ranging.fit_slope(list(samples.times)[n - k:], list(samples.values)[n - k:], noise_floor)
            if half is not None and half.sigma_per_s < fit.sigma_per_s:
                best = half, math.fsum(list(samples.bearings)[n - k:]) / k, k
        return best

    def _now(self, est: ranging.RangeEstimate, eta: float, then_s: float, n: int) -> _Fix | None:
        """Carried from the fit's mean time to now (rho_dot = -V cos(eta), eq (2))."""
        range_m = est.range_m - self.airspeed_m_s * math.cos(eta) * (self.time_s - then_s)
        if range_m <= 0.0:
            return None
        return _Fix(ranging.RangeEstimate(range_m, est.sigma_m), eta, n)

    def confirmed(self, fix: _Fix | None, static: _Static, rf: _RangeFilter | None
                  ) -> tuple[ranging.RangeEstimate, float] | None:
        """The fix as a measurement of the filter ``rf`` (None: none yet) with a static
        point's range rate -V cos(eta), if it passes the static-point test, else None."""
        if fix is None or not static.consistent(self.time_s, fix.estimate, fix.bearing_rad, self):
            return None
        first = rf is None or self.time_s - rf.time_s > RANGE_COAST_S
        return fix.measurement(first), -self.airspeed_m_s * math.cos(fix.bearing_rad)


def _sample(track: _Track, det: Detection, time_s: float, heading_rad: float | None, window_s: float) -> None:
    """Add this frame's angles to the track's samples; a clipped edge (its bearing only a
    bound) clears its own."""
    eta_c = 0.5 * (det.left_bearing_rad + det.right_bearing_rad)
    either = det.left_clipped or det.right_clipped
    for los, static, bearing, clipped in (
            (track.left_los, track.left_static, det.left_bearing_rad, det.left_clipped),
            (track.right_los, track.right_static, det.right_bearing_rad, det.right_clipped),
            (track.centre_los, track.centre_static, eta_c, either)):
        if clipped or heading_rad is None:  # no parallax without the heading: the turn stays in
            los.clear()
            static.past.clear()
        else:
            los.add(time_s, heading_rad + bearing, bearing, window_s)
    if either:
        track.width.clear()
        track.width_static.past.clear()
    else:
        track.width.add(time_s, det.right_bearing_rad - det.left_bearing_rad, eta_c, window_s)


def _filtered(rf: _RangeFilter | None, measurements: list[tuple[ranging.RangeEstimate, float | None]],
              time_s: float, accel_m_s2: float) -> tuple[_RangeFilter | None, float | None, float | None]:
    """The filter after this frame's measurements (each with the range rate to start from,
    :meth:`_RangeFilter.start`): (filter, range, 1-sigma); a filter with no measurement for
    RANGE_COAST_S is dropped, one with none this frame reports its prediction."""
    if rf is not None and time_s - rf.time_s > RANGE_COAST_S:
        rf = None
    for m, rate_m_s in measurements:
        if rf is None:
            rf = _RangeFilter.start(m.range_m, m.sigma_m, time_s, rate_m_s)
        else:
            rf.predict(time_s - rf.time_s, accel_m_s2)
            rf.correct(m.range_m, m.sigma_m, time_s)
    if rf is None:
        return None, None, None
    if measurements:
        return rf, rf.range_m, math.sqrt(max(rf.p_rr, 0.0))
    range_m, p_rr, _, _ = rf.propagated(time_s - rf.time_s, accel_m_s2)  # the filter keeps its state
    return rf, range_m, math.sqrt(max(p_rr, 0.0))


def _range(track: _Track, det: Detection, kind: ObstacleKind, time_s: float, cfg: TrackerConfig,
           cues: _Cues | None, foot: ranging.RangeEstimate | None,
           edges: _EdgeRanges) -> tuple[float | None, float | None]:
    """The track's nearest-point range and its 1-sigma from its foot filter's ``foot`` and
    its motion filter (module docstring; ``edges``: its edges' ranges as static points this
    frame), or (None, None)."""
    motion: list[tuple[ranging.RangeEstimate, float | None]] = []
    if cues is not None and kind is ObstacleKind.CYLINDER and track.width.times:
        width = track.width.values[-1]
        for fix, static in ((cues.parallax(track.centre_los), track.centre_static),
                            (cues.width_growth(track.width), track.width_static)):
            est = cues.confirmed(fix, static, track.motion_filter)
            if est is not None:
                motion.append((ranging.nearest_surface(est[0], width), est[1]))
    left, right = edges
    if kind is ObstacleKind.WALL and left is not None and right is not None and cues is not None:
        # Both ends static points: the wall's nearest point lies on the segment between them,
        # closing as a static point's (eq (2)); the filter restarts from it each frame (the
        # ends' filters already carry the frames' information) and coasts when an end leaves.
        segment, eta_n = ranging.segment_range(left, det.left_bearing_rad, right, det.right_bearing_rad)
        if foot is None or ranged_kind(foot, left, det.left_bearing_rad, right, det.right_bearing_rad,
                                       cfg.range_agree_sigma) is not ObstacleKind.WALL:
            # Unless its ranges say wall, the two edges may be a cylinder's tangent points, whose
            # nearest point is nearer than the chord's: the nearer of the two (errs near).
            segment = min(segment, ranging.tangent_nearest(left, right, det.right_bearing_rad - det.left_bearing_rad),
                          key=lambda e: e.range_m)
        track.motion_filter = _RangeFilter.start(segment.range_m, segment.sigma_m, time_s,
                                                 -cues.airspeed_m_s * math.cos(eta_n))
    track.motion_filter, motion_m, motion_sigma_m = _filtered(track.motion_filter, motion, time_s,
                                                              cfg.range_accel_m_s2)
    motion_range = _estimate((motion_m, motion_sigma_m))
    if foot is not None and track.foot_filter is not None:
        if motion_range is not None:
            track.foot_filter.refuted = not ranging.ranges_agree(foot, motion_range, cfg.range_agree_sigma)
        elif track.foot_filter.refuted:
            foot = None  # refuted by the motion range, which has lapsed: no range (near) until a new foot filter
    fused = ranging.fuse_ranges(foot, motion_range, cfg.range_agree_sigma)
    return (None, None) if fused is None else (fused.range_m, fused.sigma_m)


def _estimate(pair: tuple[float | None, float | None]) -> ranging.RangeEstimate | None:
    return None if pair[0] is None or pair[1] is None else ranging.RangeEstimate(pair[0], pair[1])


def _standing(est: ranging.RangeEstimate | None, own: tuple[float, float] | None,
              agree_sigma: float) -> ranging.RangeEstimate | None:
    """A wall edge's static-point range, unless the edge's own foot in this frame
    (``Detection.edge_feet_m``) is farther by ``agree_sigma`` of their combined 1-sigma: the
    silhouette is then no static point there (module docstring)."""
    if est is None or own is None:
        return est
    if math.isinf(own[0]) or own[0] - est.range_m > agree_sigma * math.hypot(own[1], est.sigma_m):
        return None
    return est


def _pair(est: ranging.RangeEstimate | None) -> tuple[float | None, float | None]:
    return (None, None) if est is None else (est.range_m, est.sigma_m)


def _ranged_score(score: float, det: Detection, foot: ranging.RangeEstimate | None,
                  edges: _EdgeRanges, cfg: TrackerConfig) -> float:
    """The kind score after this frame's range evidence (module docstring): + for a wall, -
    for a cylinder, ``range_kind_evidence_px`` when the track's foot and its two edges'
    static-point ranges fit one model and not the other (companion.vision.kind.ranged_kind)."""
    left, right = edges
    if foot is None or left is None or right is None:
        return score
    found = ranged_kind(foot, left, det.left_bearing_rad, right, det.right_bearing_rad, cfg.range_agree_sigma)
    if found is None:
        return score
    evidence = cfg.range_kind_evidence_px if found is ObstacleKind.WALL else -cfg.range_kind_evidence_px
    return max(-EVIDENCE_CAP_PX, min(EVIDENCE_CAP_PX, score + evidence))


def _foot_range(track: _Track, det: Detection, time_s: float, cfg: TrackerConfig) -> ranging.RangeEstimate | None:
    """The track's foot filter after this detection's foot, outliers held out (module
    docstring): its range and 1-sigma, or None."""
    rf = track.foot_filter
    feet: list[tuple[ranging.RangeEstimate, float | None]] = []
    if det.foot is not None:
        foot = ranging.RangeEstimate(det.foot.range_m, det.foot.range_sigma_m)
        held_out = False
        if rf is not None and time_s - rf.time_s <= RANGE_COAST_S:
            predicted, p_rr, _, _ = rf.propagated(time_s - rf.time_s, cfg.range_accel_m_s2)
            if abs(foot.range_m - predicted) > cfg.range_agree_sigma * math.sqrt(max(p_rr, 0.0) + foot.sigma_m ** 2):
                track.foot_outliers += 1
                held_out = track.foot_outliers < cfg.foot_outlier_frames  # one frame's: not filtered
                if not held_out:
                    rf = None  # lasting: start again from it
        if not held_out:
            track.foot_outliers = 0
            feet.append((foot, None))
    track.foot_filter, range_m, sigma_m = _filtered(rf, feet, time_s, cfg.range_accel_m_s2)
    return None if range_m is None or sigma_m is None else ranging.RangeEstimate(range_m, sigma_m)


def _edge_range(track: _Track, left: bool, clipped: bool, time_s: float, accel_m_s2: float,
                cues: _Cues | None) -> tuple[float | None, float | None]:
    """An unclipped wall edge's range as a static point, by parallax (module docstring)."""
    los, static = (track.left_los, track.left_static) if left else (track.right_los, track.right_static)
    rf = track.left_range if left else track.right_range
    est = None if cues is None or clipped else cues.confirmed(cues.parallax(los), static, rf)
    rf, range_m, sigma_m = _filtered(rf, [] if est is None else [est], time_s, accel_m_s2)
    if left:
        track.left_range = rf
    else:
        track.right_range = rf
    return (None, None) if clipped else (range_m, sigma_m)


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
    """The kind score after this frame's outline evidence (module docstring)."""
    score *= decay
    if det.left_clipped and det.right_clipped and score < 0.0:
        # Filling the view: no silhouette edge, so no cylinder to fit, and a near cylinder's
        # base arc over part of it can pass for a line: it does not count against a cylinder.
        return score
    if det.kind_evidence is ObstacleKind.WALL:
        score += det.evidence_px
    elif det.kind_evidence is ObstacleKind.CYLINDER:
        score -= det.evidence_px
    return max(-EVIDENCE_CAP_PX, min(EVIDENCE_CAP_PX, score))
