"""The vision sensor of the companion: frame + attitude in, Measurement out.

:class:`VisionPipeline` chains the edge detector (companion.vision.detector) and the
tracker (companion.vision.tracker) and produces the same
:class:`companion.messages.Measurement` the geometric sensor does: edge bearings
left <= right, clipped flags at the image border, ``wall_relative_heading_rad`` for
walls, and no ranges (a camera has none). The roll and pitch must be the attitude at
the frame's capture time (telemetry interpolated to ``time_s``).

Every frame is checked before it is measured, and :attr:`VisionPipeline.last_status`
says what came of it (:class:`VisionStatus`):

1. **Camera health** (``UNHEALTHY``). More than ``vision.max_saturated_fraction`` of the
   pixels at full white (>= 254) or full black (<= 1): saturated exposure. Fewer than
   ``vision.min_edge_px`` edge pixels: a capped lens or a blank image. Neither is a
   view of the world, so neither is read as "an obstacle fills the view".
2. **Horizon in view** (``NO_HORIZON``): the detector needs the horizon across the
   image (|pitch| below the vertical half field of view, roll not too steep for it).
3. **Attitude against the horizon** (``ATTITUDE_MISMATCH``). The obstacle cue is the
   sky not coming down to the horizon over an interval, so the horizon the attitude
   predicts must lie on the image's horizon to the pixel: 1 deg of pitch is 5.6 px at
   640 px and 90 deg, and turns an empty frame into a wall. The detector fits the
   horizon line through the image's sky steps (:meth:`EdgeDetector.sky_steps`; a hazy
   horizon has no Canny edge) near the predicted one (:meth:`EdgeDetector.fit_horizon`: first within
   ``vision.attitude_mismatch_max_deg`` + 1 deg of elevation, so that a long line
   farther off, such as a wall's top, cannot outvote a horizon the attitude is right
   about; then, if none, within ``vision.horizon_search_deg``); the line gives a roll
   and a pitch. Where either
   differs from the given one by more than ``vision.attitude_mismatch_max_deg``, the
   frame trusts neither and gives no measurement. Within the bound the frame is
   de-rotated with the image's roll and pitch: the cue is defined by the horizon the
   image shows, so aligning with it is exact for the cue, and a line fitted through
   hundreds of sub-pixel horizon pixels is good to ~0.05 deg, better than telemetry
   interpolated across a link. What the image's horizon is not: the true level. On a
   real earth the visible horizon lies below the level by the dip, acos(R/(R+h)) (0.23
   deg at 50 m, 0.35 deg at 120 m), and a treeline or hills raise it; the corrected
   pitch carries that offset, which moves edge bearings only through tan(elevation)
   away from the horizon (nothing at it). When the horizon is too hidden to fit
   (``horizon_fit_min_px``/``horizon_fit_min_span_px``: an obstacle across most of the
   view) the given attitude is used unchecked (status OK with no disagreement), so a
   wall filling the view is still a wall.

A frame that fails a check does not reach the tracker (its tracks age as for a lost
frame).

Range and the detection range as policy. Given the camera's height above flat ground
(``height_m``: telemetry's altitude above home), the detector ranges each obstacle's
foot (companion.vision.detector, 7) and the tracker filters it (``range_m``,
``range_sigma_m``). The paper's detection range r_det (``detection_range_m``) is then
the companion's own policy, not a property of the picture (DESIGN.md):

* An obstacle whose ranged nearest point is beyond r_det by ``vision.range_gate_sigma``
  of its 1-sigma is tracked but not reported: not a threat yet. A distant treeline or
  hill is such an obstacle. One without a range (foot out of view or not found) is
  reported: a foot below the image is near. The range is the tracker's fusion of all
  the track's range information (companion.vision.tracker): its filtered foot and, where
  the motion cues (parallax, time to contact, a wall's two ranged ends) have a range, that
  too; where the two disagree beyond ``tracker.range_agree_sigma`` the motion range is
  taken with its own 1-sigma, so one frame's foot on a ground line in front of a far
  obstacle does not bring it within r_det, and a motion range nearer than the foot is
  reported near. A track's first frames (before its motion cues pass the static-point
  test, about ``tracker.ranging_window_s``) are gated on the foot alone. A wall whose foot
  in this frame is within r_det (for a wall clipped by the view's border, its foot line's
  distance: it runs on out of view) is reported whatever its track's range says (errs near:
  fig 6 through the textured camera lost the wall it followed, the foot of the sliver of it
  left in the view's corner reading 80-465 m, and its track with it, while its foot line
  was 56-70 m off).
* A wall's measured foot line gives the paper's virtual obstacle: the point of the
  line at range r_det, bearing eta_n +- acos(D / r_det). An edge of the wall (a real
  end, or the image border) whose foot is beyond r_det by the same margin is moved to
  that point and is no longer clipped; an end nearer than r_det by the same margin (and
  by ``vision.real_end_margin_fraction`` of r_det: a curved wall's foot bends off the
  fitted line) stays and is flagged a real end (``ObstacleObservation.left_real_end``),
  unless the edge's own foot (where it meets the ground followed down,
  ``Foot.edge_feet_m``) is beyond r_det by the same margin: a real end stands on its foot
  line. (Fig 7 through the textured camera: every false real end, 11 a flight, was the far
  silhouette of the sine wall running on out of range, its edge ending 2-3 deg below the
  horizon, 600-2000 m off, where the foot line fitted in front of it read 57-78 m.) So the
  wall law holds on frames that show walls whole, and on frames cut at r_det
  (the flat scene) nothing moves.
* A wall whose foot line in this frame lies off its tracked range, farther or nearer, by
  ``tracker.range_agree_sigma`` and by ``vision.foot_track_margin_fraction`` of that range
  (the line a ground line in front, a furrow or a row of windows; the range the track's
  filtered feet, or its ends' parallax) is not cut by that line: it is treated as one
  without (next), and the line is not reported, so that the brain does not place the
  wall's ends on it (farther: an end flagged by its edge range then placed kilometres off
  on the line; nearer: the wall's edge toward its vanishing point flagged a real end
  60-70 m off, fig 6 on another scenery). One frame's line is no lasting disagreement: the
  tracker's foot filter starts again from the newest foot after
  ``tracker.foot_outlier_frames`` outliers, and the track's range with it. (The margin: the
  nearest foot point in view of a wall clipped by the view's border moves with the border
  as the aircraft rolls, and the track's filter, whose 1-sigma is a tenth of a metre, lags
  it by a few percent.)
* A wall tracked with a foot line whose frame has none (the foot below the view as the
  aircraft rolls, not found against the ground, or set aside as above) is cut at its
  track's last line, moved by the aircraft's own flight since (the heading and the
  airspeed, static wall, no wind, reckoned frame by frame), for up to ``vision.foot_hold_s``;
  a held line moves edges to the virtual point only: it drops no wall (all of it beyond
  r_det on the held line: reported as one without a line) and flags no real end (an edge
  it leaves in place still may be one by its parallax range). Uncut, such a frame
  reported the wall's edge toward its vanishing point, tens of degrees from the virtual
  point, and the wall law turned away from the wall on it (fig 6 through the textured
  camera: one frame in six while converging on the wall and rolling, until the wall was
  lost beyond r_det).
* A wall without a measured foot line (its foot out of view) has no virtual point from
  ranging, but an unclipped edge the tracker ranges as a static point by motion parallax
  (``left_range_m``, given the airspeed; companion.vision.tracker) nearer than r_det by
  the same margins is flagged a real end all the same (:func:`_flag_ranged_ends`). The
  parallax measures the inverse range, so "nearer by ``gate`` sigmas" is taken on the
  rate: rho / (1 - gate sigma / rho) within r_det (a range coasting with a 1-sigma near
  itself, 24 +- 21 m, flagged the far silhouette of fig 7's wall, 1500 m off).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from companion import config as cfg
from companion.guidance import wrap_pi
from companion.messages import Foot, Measurement, ObstacleKind, ObstacleObservation
from companion.vision.camera_model import CameraModel
from companion.vision.detector import DetectionParams, EdgeDetector, FrameDetections
from companion.vision.foot import line_nearest_m
from companion.vision.tracker import Tracker

_SATURATED_WHITE, _SATURATED_BLACK = 254, 1
_SATURATION_STRIDE = 4
_NEAR_MARGIN_RAD = math.radians(1.0)
"""The horizon is looked for first within the mismatch bound + this of the predicted one."""
"""The saturated fraction is counted on every 4th pixel of every 4th row."""


class VisionStatusKind(enum.Enum):
    OK = "ok"
    """A measurement was given."""
    NO_HORIZON = "no_horizon"
    """The given attitude puts the horizon outside the image: nothing can be measured."""
    ATTITUDE_MISMATCH = "attitude_mismatch"
    """The image's horizon and the given roll or pitch disagree beyond the bound."""
    UNHEALTHY = "unhealthy"
    """The frame is not a view of the world (no edges, saturated): the camera is unhealthy."""


@dataclass(frozen=True)
class VisionStatus:
    """What came of one frame (module docstring). ``reason`` is one human-readable line.

    ``roll_disagreement_rad`` / ``pitch_disagreement_rad``: the image's horizon's roll
    and pitch minus the given ones, when the horizon was fitted (OK: the correction
    applied; ATTITUDE_MISMATCH: the disagreement that refused the frame); None when it
    was not (OK with the horizon too hidden to check, and the other kinds).
    """

    kind: VisionStatusKind
    reason: str = ""
    roll_disagreement_rad: float | None = None
    pitch_disagreement_rad: float | None = None

    @property
    def ok(self) -> bool:
        return self.kind is VisionStatusKind.OK


@dataclass(frozen=True)
class FrameOverlay:
    """What one processed frame showed, for drawing (companion.vision.overlay)."""

    time_s: float
    roll_rad: float
    """The roll and pitch the frame was de-rotated with (the image's, when corrected)."""
    pitch_rad: float
    detections: FrameDetections | None
    """None when the frame gave no measurement (see ``status``)."""
    measurement: Measurement | None
    status: VisionStatus | None = None


class VisionPipeline:
    """Camera frames -> tracked obstacle bearings (module docstring).

    Its size (about 235 lines): the frame's checks, the detector, the tracker and the
    range gate in their order (the gate's rules: :meth:`_within_detection_range`, its
    method and the module's functions), and the walls' held foot lines with the dead
    reckoning that moves them (:meth:`_wall_foot`, :meth:`_fly`), which share the gate's
    per-frame state. A held-line class of its own is the next split.
    """

    def __init__(self, camera: CameraModel, params: DetectionParams = DetectionParams(),
                 tracker: Tracker | None = None, checks: cfg.Vision = cfg.Vision(),
                 detection_range_m: float | None = None):
        """``detection_range_m``: the policy range r_det (module docstring); None reports
        every obstacle, ranged or not, with its whole extent."""
        if detection_range_m is not None and not (math.isfinite(detection_range_m) and detection_range_m > 0.0):
            raise ValueError(
                f"vision: the detection range must be a positive number of metres, got {detection_range_m}"
            )
        self.detection_range_m = detection_range_m
        self.camera = camera
        self.detector = EdgeDetector(camera, params)
        self.tracker = tracker if tracker is not None else Tracker()
        self.checks = checks
        self.last_overlay: FrameOverlay | None = None
        self._held: dict[int, _HeldLine] = {}
        """Each wall track's last foot line used (:meth:`_wall_foot`)."""
        self._ne_m: tuple[float, float] | None = None
        """The aircraft's position dead-reckoned over the frames (:meth:`_fly`), m."""
        self._last_fly: tuple[float, float] | None = None
        """(time, heading) of the frame it was reckoned to."""
        self.last_status: VisionStatus | None = None
        """What came of the newest frame given to :meth:`process`; None before the first."""

    def process(self, frame: np.ndarray, time_s: float, roll_rad: float, pitch_rad: float,
                heading_rad: float | None = None, height_m: float | None = None,
                airspeed_m_s: float | None = None) -> Measurement | None:
        """Measure one frame (BGR (H, W, 3) or grey (H, W), uint8) taken at ``time_s``
        with this roll and pitch. None when the frame fails a check; :attr:`last_status`
        says which (module docstring). ``heading_rad`` (psi at capture, None if unknown)
        lets the tracker predict where a static obstacle's bearings move as the aircraft
        turns (companion.vision.tracker). ``height_m`` (the camera's height above flat
        ground, None if unknown) lets it range the obstacles (module docstring);
        ``airspeed_m_s`` (None if unknown) lets the tracker range them without the foot.

        Raises ValueError for a frame of the wrong size or type, or a non-finite time,
        attitude or height, or a height not above the ground.
        """
        gray = self._gray(frame)
        if not (math.isfinite(time_s) and math.isfinite(roll_rad) and math.isfinite(pitch_rad)):
            raise ValueError(
                f"vision: time and attitude must be finite, got t={time_s}, roll={roll_rad}, pitch={pitch_rad}"
            )
        if height_m is not None and not (math.isfinite(height_m) and height_m > 0.0):
            raise ValueError(f"vision: the height above the ground must be a positive number of metres, got {height_m}")
        if airspeed_m_s is not None and not (math.isfinite(airspeed_m_s) and airspeed_m_s >= 0.0):
            raise ValueError(f"vision: the airspeed must be a finite number of m/s >= 0, got {airspeed_m_s}")
        colour = frame if frame.ndim == 3 else None
        status, found, roll_rad, pitch_rad = self._check_and_detect(gray, roll_rad, pitch_rad, height_m, colour)
        measurement = None
        if found is not None:
            tracked = self.tracker.update(time_s, found.detections, heading_rad, airspeed_m_s)
            measurement = Measurement(time_s, self._within_detection_range(tracked, time_s, heading_rad,
                                                                           airspeed_m_s))
        self.last_status = status
        self.last_overlay = FrameOverlay(time_s, roll_rad, pitch_rad, found, measurement, status)
        return measurement

    def _within_detection_range(self, tracked: tuple[ObstacleObservation, ...], time_s: float | None = None,
                                heading_rad: float | None = None, airspeed_m_s: float | None = None
                                ) -> tuple[ObstacleObservation, ...]:
        """The detection-range policy on tracked obstacles (module docstring); with the
        frame's time, heading and airspeed, a wall without a foot line in it is cut at its
        track's last one (:meth:`_wall_foot`)."""
        r_det = self.detection_range_m
        if r_det is None:
            return tracked
        gate = self.checks.range_gate_sigma
        end_margin_m = self.checks.real_end_margin_fraction * r_det
        self._fly(time_s, heading_rad, airspeed_m_s)
        out = []
        for seen in tracked:
            ob, held = self._wall_foot(seen, time_s, heading_rad) if seen.kind is ObstacleKind.WALL else (seen, False)
            beyond = (ob.range_m is not None and ob.range_sigma_m is not None
                      and ob.range_m - gate * ob.range_sigma_m > r_det)
            if beyond and not (_foot_within(seen, r_det, gate) or _foot_within(ob, r_det, gate)):
                continue  # tracked, not reported: beyond the detection range
            if ob.kind is not ObstacleKind.WALL:
                out.append(ob)
                continue
            if ob.foot is not None and ob.foot.line_distance_m is not None:
                cut = _cut_wall(ob, r_det, gate, end_margin_m, flag_ends=not held)
                if held:
                    # A held line is older than the frame: it places the virtual point but drops
                    # no wall (one filling the view was dropped on a line held from a ground line
                    # beyond it, fig 7) and flags no real end; an edge it leaves in place may be
                    # one by its parallax range.
                    kept = replace(ob, foot=None) if cut is None else replace(
                        cut, left_range_m=cut.left_range_m if cut.left_bearing_rad == ob.left_bearing_rad else None,
                        right_range_m=cut.right_range_m if cut.right_bearing_rad == ob.right_bearing_rad else None)
                    cut = _flag_ranged_ends(kept, r_det, gate, end_margin_m)
                if cut is None:
                    continue
                ob = cut
            else:
                ob = _flag_ranged_ends(ob, r_det, gate, end_margin_m)
            out.append(ob)
        return tuple(out)

    def _wall_foot(self, ob: ObstacleObservation, time_s: float | None,
                   heading_rad: float | None) -> tuple[ObstacleObservation, bool]:
        """The wall with the foot line it is cut by (module docstring), and whether that
        line is held: this frame's, unless it lies off the track (:meth:`_foot_off_track`:
        not passed on either, or the brain would range the wall's ends on it); else its
        track's last line seen from where the aircraft has flown since (:meth:`_fly`), for
        ``vision.foot_hold_s``; else none."""
        foot = ob.foot
        if foot is not None and foot.line_distance_m is not None and self._foot_off_track(ob):
            foot = None
        if foot is not None and foot.line_distance_m is not None:
            if self._ne_m is not None and time_s is not None and heading_rad is not None:
                self._held[ob.track_id] = _HeldLine.of(time_s, heading_rad, self._ne_m, foot)
            return (ob if foot is ob.foot else replace(ob, foot=foot)), False
        held = self._held.get(ob.track_id)
        if held is None or self._ne_m is None or heading_rad is None:
            return (ob if foot is ob.foot else replace(ob, foot=foot)), False
        seen = held.seen_from(heading_rad, self._ne_m, ob.left_bearing_rad, ob.right_bearing_rad)
        return replace(ob, foot=seen), seen is not None

    def _fly(self, time_s: float | None, heading_rad: float | None, airspeed_m_s: float | None) -> None:
        """Dead-reckon the aircraft from the last frame to this one (at the airspeed along the
        mean of the two headings: static obstacles, no wind, companion.vision.ranging), and
        drop the held lines older than ``vision.foot_hold_s``. Without the time, heading or
        airspeed, or after a gap longer than the hold (or the clock going back), the held
        lines are dropped and the reckoning starts again."""
        hold = self.checks.foot_hold_s
        if time_s is None or heading_rad is None or airspeed_m_s is None:
            self._ne_m, self._last_fly, self._held = None, None, {}
            return
        last = self._last_fly
        if self._ne_m is None or last is None or not 0.0 <= time_s - last[0] <= hold:
            self._ne_m, self._held = (0.0, 0.0), {}
        else:
            course = last[1] + 0.5 * wrap_pi(heading_rad - last[1])
            step = airspeed_m_s * (time_s - last[0])
            self._ne_m = (self._ne_m[0] + step * math.cos(course), self._ne_m[1] + step * math.sin(course))
        self._last_fly = (time_s, heading_rad)
        self._held = {k: h for k, h in self._held.items() if time_s - h.time_s <= hold}

    def _foot_off_track(self, ob: ObstacleObservation) -> bool:
        """Whether this frame's foot lies off the track's range (companion.vision.tracker: the
        fused foot and motion ranges) by ``tracker.range_agree_sigma`` and by
        ``vision.foot_track_margin_fraction`` of it, either way (module docstring)."""
        foot = ob.foot
        if foot is None or ob.range_m is None or ob.range_sigma_m is None:
            return False
        k = self.tracker.config.range_agree_sigma
        margin_m = self.checks.foot_track_margin_fraction * ob.range_m
        return abs(foot.range_m - ob.range_m) > max(k * math.hypot(foot.range_sigma_m, ob.range_sigma_m), margin_m)

    def _check_and_detect(self, gray: np.ndarray, roll_rad: float, pitch_rad: float, height_m: float | None,
                          colour: np.ndarray | None = None):
        """(status, detections or None, roll and pitch used) of one grey frame (made from the
        BGR frame ``colour``, if any)."""
        checks = self.checks
        sample = gray[::_SATURATION_STRIDE, ::_SATURATION_STRIDE]
        n = sample.size
        white = np.count_nonzero(sample >= _SATURATED_WHITE) / n
        black = np.count_nonzero(sample <= _SATURATED_BLACK) / n
        if max(white, black) > checks.max_saturated_fraction:
            which = "white" if white >= black else "black"
            reason = (f"saturated exposure: {100 * max(white, black):.0f} % of the pixels at full {which} "
                      f"(vision.max_saturated_fraction {checks.max_saturated_fraction:g})")
            return VisionStatus(VisionStatusKind.UNHEALTHY, reason), None, roll_rad, pitch_rad
        edges = self.detector.edge_pixels(gray, colour)
        if edges.count < checks.min_edge_px:
            reason = (f"no edges: {edges.count} edge pixels (vision.min_edge_px {checks.min_edge_px}): "
                      "a capped lens or a blank image")
            return VisionStatus(VisionStatusKind.UNHEALTHY, reason), None, roll_rad, pitch_rad
        if not self.detector.horizon_in_view(roll_rad, pitch_rad):
            reason = (f"the attitude (roll {math.degrees(roll_rad):+.1f} deg, pitch {math.degrees(pitch_rad):+.1f} "
                      "deg) puts the horizon outside the image")
            return VisionStatus(VisionStatusKind.NO_HORIZON, reason), None, roll_rad, pitch_rad
        # Near the predicted horizon first, so that a long line farther off (a wall's top)
        # does not outvote a horizon the attitude is right about; farther only if none.
        near_rad = min(checks.attitude_mismatch_max_rad + _NEAR_MARGIN_RAD, checks.horizon_search_rad)
        steps = self.detector.sky_steps(gray, roll_rad, pitch_rad, near_rad)
        fit = None
        if steps is not None:
            fit = self.detector.fit_horizon(steps, roll_rad, pitch_rad, near_rad)
            if fit is None:
                wide = self.detector.sky_steps(gray, roll_rad, pitch_rad, checks.horizon_search_rad)
                if wide is not None:
                    steps = wide
                    fit = self.detector.fit_horizon(steps, roll_rad, pitch_rad, checks.horizon_search_rad)
                    if fit is not None and not fit.roll_checked:
                        # Far off and too short for its slope: as likely a near wall's top or foot
                        # line as the horizon, which the obstacles then hide (used as given).
                        fit = None
        d_roll = d_pitch = None
        if fit is not None:
            d_roll = fit.roll_rad - roll_rad if fit.roll_checked else None
            d_pitch = fit.pitch_rad - pitch_rad
            if max(abs(d_roll or 0.0), abs(d_pitch)) > checks.attitude_mismatch_max_rad:
                roll_text = f"roll {math.degrees(d_roll):+.2f} deg, " if d_roll is not None else ""
                reason = (f"the horizon in the image says {roll_text}pitch "
                          f"{math.degrees(d_pitch):+.2f} deg from the given attitude "
                          f"(vision.attitude_mismatch_max_deg {checks.attitude_mismatch_max_deg:g})")
                return VisionStatus(VisionStatusKind.ATTITUDE_MISMATCH, reason, d_roll, d_pitch), None, \
                    roll_rad, pitch_rad
            roll_rad, pitch_rad = fit.roll_rad, fit.pitch_rad
        found = self.detector.detect(edges, roll_rad, pitch_rad, height_m, steps)
        if found is None:  # the corrected attitude puts the horizon just outside the image
            reason = "the horizon found in the image lies outside its usable part"
            return VisionStatus(VisionStatusKind.NO_HORIZON, reason, d_roll, d_pitch), None, roll_rad, pitch_rad
        if fit is None:
            reason = "horizon too hidden to check the attitude: used as given"
        elif fit.roll_checked:
            reason = "roll and pitch checked against the horizon"
        else:
            reason = "pitch checked against a short piece of horizon, roll used as given"
        return VisionStatus(VisionStatusKind.OK, reason, d_roll, d_pitch), found, roll_rad, pitch_rad

    def _gray(self, frame: np.ndarray) -> np.ndarray:
        w, h = self.camera.width_px, self.camera.height_px
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
            raise ValueError(f"vision: the frame must be a uint8 numpy image, got {type(frame).__name__}"
                             f"{'' if not isinstance(frame, np.ndarray) else ' of ' + str(frame.dtype)}")
        if frame.ndim == 3 and frame.shape[2] == 3:
            gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        elif frame.ndim == 2:
            gray = np.ascontiguousarray(frame)
        else:
            raise ValueError(f"vision: the frame must be BGR (H, W, 3) or grey (H, W), got shape {frame.shape}")
        if gray.shape != (h, w):
            raise ValueError(
                f"vision: the frame is {gray.shape[1]} x {gray.shape[0]} but the camera model is {w} x {h} "
                "(camera.width_px/height_px or the calibration file)"
            )
        return gray


@dataclass(frozen=True)
class _HeldLine:
    """A wall track's foot line as last measured, in the pipeline's dead-reckoned frame
    (north and east from where it started, companion.vision.pipeline's ``_ne_m``): the
    line p . n = offset, n the unit normal at world azimuth ``normal_rad``."""

    time_s: float
    normal_rad: float
    offset_m: float
    sigma_m: float
    """The foot's 1-sigma at ``range_m``..."""
    range_m: float
    """... its nearest point's range when measured."""

    @classmethod
    def of(cls, time_s: float, heading_rad: float, ne_m: tuple[float, float], foot: Foot) -> _HeldLine:
        assert foot.line_distance_m is not None and foot.line_normal_bearing_rad is not None
        normal = heading_rad + foot.line_normal_bearing_rad
        offset = foot.line_distance_m + ne_m[0] * math.cos(normal) + ne_m[1] * math.sin(normal)
        return cls(time_s, normal, offset, foot.range_sigma_m, foot.range_m)

    def seen_from(self, heading_rad: float, ne_m: tuple[float, float], left_rad: float,
                  right_rad: float) -> Foot | None:
        """The line seen from ``ne_m`` with this heading: its nearest point between the
        bearings left..right, its 1-sigma grown as range^2 (the foot's error, companion.
        vision.detector, 7). None when the aircraft has crossed it or it is not in front."""
        distance = self.offset_m - ne_m[0] * math.cos(self.normal_rad) - ne_m[1] * math.sin(self.normal_rad)
        if not distance > 0.0:
            return None
        eta_n = wrap_pi(self.normal_rad - heading_rad)
        nearest = line_nearest_m(distance, eta_n, left_rad, right_rad)
        if not math.isfinite(nearest):
            return None
        return Foot(nearest, self.sigma_m * (nearest / self.range_m) ** 2, eta_n, distance, held=True)


def _cut_wall(ob: ObstacleObservation, r_det: float, gate: float, end_margin_m: float = 0.0,
              flag_ends: bool = True) -> ObstacleObservation | None:
    """The wall's extent within the detection range along its measured foot line: each
    edge whose foot lies clearly beyond r_det moved to the line's point at r_det (the
    virtual obstacle), each nearer by ``gate`` sigmas and ``end_margin_m`` flagged a real
    end (unless not ``flag_ends``, or its own foot is clearly beyond r_det); None when no
    part of it is within r_det (module docstring)."""
    foot = ob.foot
    assert foot is not None and foot.line_distance_m is not None and foot.line_normal_bearing_rad is not None
    distance, eta_n = foot.line_distance_m, foot.line_normal_bearing_rad
    if distance >= r_det:
        return None
    half = math.acos(distance / r_det)
    lo, hi = eta_n - half, eta_n + half  # the line's bearings within r_det

    def offset(bearing_rad: float, margin_m: float = 0.0) -> float:
        """The foot's range at this bearing less r_det (and ``margin_m`` more), in sigmas
        (+inf: not in front, far)."""
        r = foot.range_at(bearing_rad)
        if r is None:
            return math.inf
        sigma = foot.range_sigma_m * (r / foot.range_m) ** 2  # the foot's error grows as range^2
        r += margin_m
        if sigma > 0.0:
            return (r - r_det) / sigma
        return 0.0 if r == r_det else math.copysign(math.inf, r - r_det)

    def stands_beyond(own: tuple[float, float] | None) -> bool:
        """Whether the edge's own foot (``Foot.edge_feet_m``) is clearly beyond r_det."""
        return own is not None and (math.isinf(own[0]) or own[0] - gate * own[1] > r_det)

    left, right = ob.left_bearing_rad, ob.right_bearing_rad
    left_clipped, right_clipped = ob.left_clipped, ob.right_clipped
    if left < lo and offset(left) > gate:
        left, left_clipped = lo, False
    if right > hi and offset(right) > gate:
        right, right_clipped = hi, False
    if left > right:
        return None
    # An unclipped edge clearly nearer than r_det, standing on the line, is the wall's real end (a fixed point).
    left_end = (flag_ends and not left_clipped and left == ob.left_bearing_rad and offset(left, end_margin_m) < -gate
                and not stands_beyond(foot.edge_feet_m[0]))
    right_end = (flag_ends and not right_clipped and right == ob.right_bearing_rad
                 and offset(right, end_margin_m) < -gate and not stands_beyond(foot.edge_feet_m[1]))
    if (left, right, left_end, right_end) == (ob.left_bearing_rad, ob.right_bearing_rad, False, False):
        return ob
    return replace(ob, left_bearing_rad=left, right_bearing_rad=right, left_clipped=left_clipped,
                   right_clipped=right_clipped, left_real_end=left_end, right_real_end=right_end)


def _foot_within(ob: ObstacleObservation, r_det: float, gate: float) -> bool:
    """A wall whose foot in this frame is within r_det (module docstring; clipped by the
    view's border, its foot line's distance): reported whatever its track's range says. The
    track's range of a wall is its nearest foot point in view, or its two ranged edges'
    segment: for a wall clipped by the border, or one whose edge taken for a static point
    is not one, either can put a wall the aircraft is following far off."""
    foot = ob.foot
    if ob.kind is not ObstacleKind.WALL or foot is None:
        return False
    nearest = foot.range_m
    if (ob.left_clipped or ob.right_clipped) and foot.line_distance_m is not None:
        # It runs on out of view: as near as its foot line comes (errs near).
        nearest = min(nearest, foot.line_distance_m)
    return nearest - gate * foot.range_sigma_m <= r_det


def _flag_ranged_ends(ob: ObstacleObservation, r_det: float, gate: float, end_margin_m: float) -> ObstacleObservation:
    """A wall without a foot line with each unclipped edge whose tracked range (motion
    parallax) is nearer than r_det by ``gate`` sigmas of its rate and ``end_margin_m``
    flagged a real end (module docstring)."""
    def near(range_m: float | None, sigma_m: float | None, clipped: bool) -> bool:
        # Parallax measures the inverse range (rho = V sin(eta) / lambda_dot): the rate at gate
        # sigmas below its estimate puts the point at rho / (1 - gate sigma / rho), not rho + gate sigma.
        if clipped or range_m is None or sigma_m is None or not gate * sigma_m < range_m:
            return False
        return range_m / (1.0 - gate * sigma_m / range_m) + end_margin_m < r_det

    left = ob.left_real_end or near(ob.left_range_m, ob.left_range_sigma_m, ob.left_clipped)
    right = ob.right_real_end or near(ob.right_range_m, ob.right_range_sigma_m, ob.right_clipped)
    if (left, right) == (ob.left_real_end, ob.right_real_end):
        return ob
    return replace(ob, left_real_end=left, right_real_end=right)
