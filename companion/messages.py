"""The data that crosses the companion's boundaries, one frozen dataclass each.

Read these like message definitions. Conventions (DESIGN.md, written once here):

* World frame NED: ``north_m``, ``east_m``; altitude positive up (``altitude_m``).
* Heading ``psi`` clockwise from north, radians, wrapped to (-pi, pi].
* Roll ``phi`` positive = right wing down = right turn: psi_dot = g/V tan(phi), eq (1).
* Bearing ``eta`` from the nose in the horizontal plane, positive to the right, so
  eq (3) holds as printed: eta_dot = V/rho sin(eta) - g/V tan(phi).
* Angles in radians and lengths in metres everywhere inside; degrees exist only in
  YAML, plots and at the MAVLink edge.
* A field that may be unknown is ``None`` and its docstring says what the consumer
  does instead (STYLE.md rule 7).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np


class ObstacleKind(enum.Enum):
    """What an obstacle was classified as, from sensor evidence only."""

    CYLINDER = "cylinder"
    WALL = "wall"


@dataclass(frozen=True, slots=True)
class Foot:
    """Where an obstacle meets flat ground, from the foot's depression below the horizon at
    a known height: range = h / tan(depression) (companion.vision.detector, 7). Bearings
    in the level frame, from the nose."""

    range_m: float
    """Horizontal range to the nearest point of the foot in the obstacle's extent: a
    cylinder's nearest surface point (rho - R), a wall's nearest foot point."""
    range_sigma_m: float
    """1-sigma of ``range_m``, from the fit's residuals and a floor (the detector's ``foot_floor_px``)."""
    line_normal_bearing_rad: float | None = None
    """A wall's foot line (walls only, else None): the bearing of its nearest point
    (the foot of the perpendicular from the aircraft)..."""
    line_distance_m: float | None = None
    """... and its distance; the foot point at bearing eta is at range D / cos(eta - eta_n)."""
    edge_feet_m: tuple[tuple[float, float] | None, tuple[float, float] | None] = (None, None)
    """A wall's left and right silhouette edges' own feet: (range, 1-sigma) where each edge,
    followed down, meets the ground (inf: it ends at the horizon); None for an edge clipped,
    running below the view or not followed, and on a held line. A real end stands on the
    foot line; the far silhouette of a wall running on out of range ends near the horizon
    whatever line the foot fit found in front (companion.vision.pipeline: no real end)."""
    held: bool = False
    """A wall's line not seen in this frame but held from its track's last one, moved by the
    flight since (companion.vision.pipeline): it places the virtual point, flags no real end."""

    def range_at(self, bearing_rad: float) -> float | None:
        """Range of the wall's foot line at this bearing; None for a cylinder or a bearing
        at which the line is not in front (|eta - eta_n| >= 90 deg)."""
        if self.line_normal_bearing_rad is None or self.line_distance_m is None:
            return None
        c = math.cos(bearing_rad - self.line_normal_bearing_rad)
        return self.line_distance_m / c if c > 1e-9 else None


@dataclass(frozen=True, slots=True)
class ObstacleObservation:
    """One obstacle seen in one frame: the angular extent of its visible part.

    The visible part is what lies inside both the field of view and the detection range
    (a wall is seen as the chord of it inside the detection circle). ``left`` and
    ``right`` are the silhouette edges: for a cylinder the two tangent bearings
    eta -/+ asin(R/rho), eqs (4)-(5); for a wall the two ends of the visible chord.
    ``left_bearing_rad <= right_bearing_rad`` always.
    """

    track_id: int
    """Identity kept across frames by the sensor/tracker; new obstacle -> new id."""
    kind: ObstacleKind
    left_bearing_rad: float
    right_bearing_rad: float
    left_clipped: bool = False
    """True when the left edge is the field-of-view border: the real edge is further left
    and ``left_bearing_rad`` is only a bound. (A rolled camera's image border can lie
    beyond half the nominal horizontal FOV: its corners look further sideways.)"""
    right_clipped: bool = False
    """As ``left_clipped``, for the right edge."""
    left_real_end: bool = False
    """A wall's left edge is the wall's real end: its measured range is nearer than the
    detection range, so it is a fixed point of the wall, not the paper's virtual obstacle
    at r_det that slides along the wall with the aircraft. False for a cylinder, a clipped
    edge, the virtual obstacle, or when the sensor cannot tell (no range). The brain rounds
    a real end as a point obstacle (companion.navigation), taking its range from the
    exact ``left_range_m``, else from a camera's ``foot`` line at the edge's bearing, else
    from the camera's ``left_range_m`` with its 1-sigma."""
    right_real_end: bool = False
    """As ``left_real_end``, for the right edge."""
    wall_relative_heading_rad: float | None = None
    """psi - psi_w for a wall, psi_w being the wall direction nearer the aircraft heading,
    so the value lies in (-pi/2, pi/2]. For a curved wall, the tangent at the guidance
    end of the chord. None for cylinders, or when the image gave no orientation
    (the wall law then uses 0: the aircraft assumed parallel to the wall)."""
    left_range_m: float | None = None
    """Range to the left edge point (tangent point / chord end). The geometric sensor
    knows it from truth (exact: ``left_range_sigma_m`` None), for the range-and-bearing
    laws (14)/(19) that the paper compares against and for a real end. A camera gives it
    only for a wall's unclipped edge, as the range of a static point by motion parallax
    (companion.vision.ranging, tracked), with its 1-sigma: right for a real end; the
    paper's virtual obstacle is not static and reads far or None. None otherwise."""
    right_range_m: float | None = None
    """As ``left_range_m``, for the right edge."""
    left_range_sigma_m: float | None = None
    """1-sigma of ``left_range_m``; None when that is exact (the geometric sensor) or None."""
    right_range_sigma_m: float | None = None
    """As ``left_range_sigma_m``, for the right edge."""
    range_m: float | None = None
    """Range to the obstacle's nearest point, measured from the camera: over flat ground
    from its foot's depression at the known height (:class:`Foot`), and for a cylinder
    also by motion parallax and time to contact with the airspeed (companion.vision.ranging),
    tracked. None when neither gave one (a wall's foot out of view, the height and the
    airspeed unknown), or from the geometric sensor (which gives the edge ranges above
    instead). The pipeline's detection-range policy treats None as near
    (companion.vision.pipeline); the brain does not read it."""
    range_sigma_m: float | None = None
    """1-sigma of ``range_m`` (None with it)."""
    foot: Foot | None = None
    """This frame's foot measurement (a wall's foot line with it), None as ``range_m``."""


@dataclass(frozen=True, slots=True)
class Measurement:
    """Everything the obstacle sensor saw in one frame."""

    time_s: float
    """Capture time on the vehicle clock (time since vehicle boot), never wall time."""
    obstacles: tuple[ObstacleObservation, ...] = ()


@dataclass(frozen=True, slots=True)
class VehicleState:
    """What the companion knows of the aircraft, from telemetry (or SITL truth in-process)."""

    time_s: float
    """Vehicle clock, seconds since boot (MAVLink time_boot_ms / 1000)."""
    north_m: float
    east_m: float
    altitude_m: float
    """Height above home, positive up."""
    heading_rad: float
    """psi; with zero wind also the course."""
    airspeed_m_s: float
    roll_rad: float
    pitch_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class RollSetpoint:
    """The brain's one output in every mode (STYLE.md rule 5): a roll angle to hold.

    The MAVLink stage turns it into SET_ATTITUDE_TARGET without looking at the mode.
    """

    time_s: float
    """Vehicle time of the state this setpoint was computed from."""
    roll_rad: float
    """Commanded roll, finite and already within the autopilot's roll limit."""


@dataclass(frozen=True, slots=True)
class Frame:
    """One camera image with its capture time on the vehicle clock: what every camera
    source yields (companion.vision.sources, companion.link.frame_stream, and the SITL's
    in-process camera)."""

    image: np.ndarray
    """(H, W, 3) uint8 BGR."""
    time_s: float
    """Capture time on the vehicle clock."""
    seq: int
    arrival_monotonic: float
    """time.perf_counter() when the whole frame had been read (for latency figures only)."""
