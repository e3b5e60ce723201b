"""The YAML mission file, validated once at load and typed everywhere after.

Units: every physical quantity carries its unit in its name. Angles are degrees in the
YAML (``*_deg``) and this module is the one place they become radians (the ``*_rad``
properties). Positions are ``[north_m, east_m]`` pairs relative to home (``*_ne_m``).

Bounds: every physical field has one, from what the product supports: positions and
horizontal lengths within :data:`MAX_DISTANCE_M` of home (the flat-earth frame), heights
within :data:`MAX_HEIGHT_M`, seeds 32-bit. So any file that loads can be flown.

Unknown keys are rejected. :func:`load_config` turns every problem (missing file, YAML
syntax, wrong type, out-of-range value, inconsistent values) into one
:class:`ConfigError` whose message names the file, the field path and the problem. The
reader refuses what no mission file needs and Python cannot take (:func:`read_yaml`): a
file over :data:`MAX_FILE_BYTES`, nesting deeper than :data:`MAX_NESTING`, an integer of
more than :data:`MAX_INT_CHARS` characters, aliases that expand past
:data:`MAX_VALUES` values. The calibration loader (companion.vision.camera_model)
reads its files with the same function.
"""

from __future__ import annotations

import math
import reprlib
from itertools import pairwise
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

from companion.longitudinal import HoldGains


def _not_bool(value: object) -> object:
    # YAML reads true/yes/on as booleans and pydantic would take them as 1 / 0.
    if isinstance(value, bool):
        raise ValueError(f"expected a number, got the boolean {str(value).lower()}")
    return value


Num = Annotated[float, BeforeValidator(_not_bool)]
"""A float field that refuses YAML booleans."""
Int = Annotated[int, BeforeValidator(_not_bool)]
"""An int field that refuses YAML booleans."""
Scene = Literal["flat", "textured"]
"""camera.scene's values: what the SITL renderer draws."""

MAX_DISTANCE_M = 100_000.0
"""Largest |north| or |east| of a position, and largest horizontal length or radius, in a
mission file: 100 km. Positions are a flat-earth frame about home, and the companion
stops believing local positions 1000 km from home (``companion.link.history.MAX_POSITION_M``,
where that frame means nothing); a micro air vehicle's mission spans a few km. 100 km
keeps every position, plus any radius or length flown about it, ten times inside the
frame, and GLOBAL_POSITION_INT's latitude/longitude (int32, 1e-7 deg) in range."""
MAX_HEIGHT_M = 10_000.0
"""Tallest obstacle: above any terrain or structure (the aircraft flies at most 1 km up)."""
MAX_DURATION_S = 36_000.0
"""Longest simulated time, s (10 h)."""

Distance = Annotated[Num, Field(ge=-MAX_DISTANCE_M, le=MAX_DISTANCE_M)]
"""A north or east coordinate relative to home, m, within the flat-earth frame."""
NE = tuple[Distance, Distance]
"""A horizontal position [north_m, east_m] relative to home, each within +-MAX_DISTANCE_M."""


class ConfigError(Exception):
    """A mission file could not be used. ``str()`` is the whole user-facing message."""


class _Model(BaseModel):
    # NaN and inf are never meaningful in a mission file (YAML .nan/.inf): reject them.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class InitialState(_Model):
    """Where the aircraft starts, wings level at cruise airspeed."""

    position_ne_m: NE = Field((0.0, 0.0), description="Start position [north, east], m")
    heading_deg: Num = Field(0.0, ge=-360.0, le=360.0, description="Start heading psi, deg")

    @property
    def heading_rad(self) -> float:
        return math.radians(self.heading_deg)


class Vehicle(_Model):
    airspeed_m_s: Num = Field(15.0, gt=0.0, le=60.0, description="Airspeed V, held by the autopilot, m/s")
    altitude_m: Num = Field(50.0, gt=0.0, le=1000.0, description="Flight altitude above home, m")
    initial: InitialState = InitialState()


class Autopilot(_Model):
    """The inner loop the companion flies through (real or simulated autopilot)."""

    profile: Literal["ardupilot", "px4"] = Field("ardupilot", description="Which autopilot the SITL mimics")
    roll_limit_deg: Num = Field(
        45.0, gt=0.0, lt=89.0, description="Roll limit, deg (ArduPlane ROLL_LIMIT_DEG, default 45)"
    )
    roll_time_constant_s: Num = Field(
        0.3, gt=0.0, le=5.0, description="First-order lag of achieved roll behind commanded roll, s"
    )
    roll_rate_limit_deg_s: Num = Field(90.0, gt=0.0, le=720.0, description="Roll rate limit, deg/s")
    roll_response: Literal["first_order", "second_order"] = Field(
        "first_order",
        description="How achieved roll follows the command: first_order (lag roll_time_constant_s, no "
        "overshoot) or second_order (roll_natural_frequency_rad_s, roll_damping_ratio: lag and overshoot, "
        "as a real airframe under its roll controller); rate and roll limits apply to both",
    )
    roll_natural_frequency_rad_s: Num = Field(
        1.85, gt=0.0, le=50.0,
        description="omega_n of the second-order roll response, rad/s. Default with roll_damping_ratio 0.6: "
        "like ArduPlane in issue 7 (2 zeta / omega_n = 0.65 s effective lag, 9.5 % overshoot)",
    )
    roll_damping_ratio: Num = Field(
        0.6, ge=0.1, le=2.0,
        description="zeta of the second-order roll response, dimensionless (< 1 overshoots a step by "
        "exp(-pi zeta / sqrt(1 - zeta^2)))",
    )
    loop_rate_hz: Num = Field(
        50.0, ge=50.0, le=400.0,
        description="ArduPilot SCHED_LOOP_RATE, Hz (ArduPlane's default 50; range 50-400). ArduPilot refuses a "
        "SET_MESSAGE_INTERVAL faster than 0.8 x this, in whole ms (at 50 Hz: faster than 40 Hz; at 400: 333 Hz). "
        "PX4 has no such limit",
    )
    guided_timeout_s: Num = Field(
        3.0, gt=0.0, le=120.0, description="Hold the last target this long after targets stop (GUIDED_TIMEOUT), s"
    )
    loiter_radius_m: Num = Field(
        60.0, gt=0.0, le=32767.0, description="Autopilot's own loiter radius, m (ArduPlane WP_LOITER_RAD, an int16)"
    )

    @property
    def roll_limit_rad(self) -> float:
        return math.radians(self.roll_limit_deg)

    @property
    def roll_rate_limit_rad_s(self) -> float:
        return math.radians(self.roll_rate_limit_deg_s)

    @property
    def roll_effective_lag_s(self) -> float:
        """How late achieved roll follows a commanded ramp, whatever the response model:
        tau for the first order, 2 zeta / omega_n (its first-order equivalent) for the second."""
        if self.roll_response == "second_order":
            return 2.0 * self.roll_damping_ratio / self.roll_natural_frequency_rad_s
        return self.roll_time_constant_s

    @property
    def roll_overshoot_fraction(self) -> float:
        """Peak overshoot of a roll step (below the rate and roll limits), as a fraction of the
        step: 0 for the first order, exp(-pi zeta / sqrt(1 - zeta^2)) for an underdamped second."""
        zeta = self.roll_damping_ratio
        if self.roll_response == "first_order" or zeta >= 1.0:
            return 0.0
        return math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))


class AltitudeHold(_Model):
    """The companion's own altitude and airspeed hold through pitch and thrust
    (companion.longitudinal), flown only against PX4, whose OFFBOARD attitude mode holds
    neither; ArduPlane holds both itself and this section is unused there."""

    altitude_gain_per_s: Num = Field(
        0.3, gt=0.0, le=5.0, description="k_h: climb-rate demand per metre of altitude error, 1/s"
    )
    max_climb_rate_m_s: Num = Field(3.0, gt=0.0, le=30.0, description="Largest climb or sink rate demanded, m/s")
    pitch_limit_deg: Num = Field(20.0, gt=0.0, le=45.0, description="Pitch limit, applied symmetrically, deg")
    airspeed_gain_s_per_m: Num = Field(
        0.15, ge=0.0, le=5.0, description="k_V: throttle per m/s of airspeed error, s/m"
    )
    trim_throttle: Num = Field(
        0.5, ge=0.0, le=1.0, description="Throttle of level flight at the trim airspeed, in [0, 1] (PX4 FW_THR_TRIM)"
    )
    full_throttle_accel_m_s2: Num = Field(
        4.0, gt=0.0, le=50.0, description="a_T: acceleration along the path from full throttle, m/s^2"
    )

    def gains(self) -> HoldGains:
        return HoldGains(
            altitude_gain_per_s=self.altitude_gain_per_s,
            max_climb_rate_m_s=self.max_climb_rate_m_s,
            pitch_limit_rad=math.radians(self.pitch_limit_deg),
            airspeed_gain_s_per_m=self.airspeed_gain_s_per_m,
            trim_throttle=self.trim_throttle,
            full_throttle_accel_m_s2=self.full_throttle_accel_m_s2,
        )


class Guidance(_Model):
    """The paper's bearing-only laws, section 3. Symbols follow the paper."""

    law: Literal["sliding", "lyapunov"] = Field(
        "sliding",
        description="sliding: bearing-only eqs (17)/(22); lyapunov: range-and-bearing eqs (14)/(19)",
    )
    k_per_s: Num = Field(0.5, gt=0.0, le=20.0, description="Gain k of eqs (14)/(19), 1/s")
    beta0_rad_s: Num = Field(0.5, gt=0.0, le=20.0, description="beta0 of eqs (17)/(22), rad/s")
    rho_hat_min_m: Num = Field(
        1.0, gt=0.0, le=MAX_DISTANCE_M, description="rho_hat_min, lower bound on edge range, m"
    )
    epsilon_cylinder_deg: Num = Field(
        5.0, gt=0.0, le=30.0, description="Boundary-layer half-width epsilon of sat() in eq (17), deg"
    )
    epsilon_wall_deg: Num = Field(
        25.0, gt=0.0, le=45.0,
        description="Boundary-layer half-width epsilon of sat() in eq (22), deg; wider than for cylinders "
        "because (22)'s gain bound adds the |V_w| term (at 30 Hz, 10 deg chatters +-5 deg in heading)",
    )
    eta_d_cylinder_deg: Num = Field(
        35.0, gt=0.0, lt=90.0, description="|eta_d| for cylinders (sign from the side passed), deg"
    )
    eta_d_wall_deg: Num = Field(
        35.0, gt=0.0, lt=90.0, description="|eta_d| for walls (sign from the side followed), deg"
    )
    control_rate_hz: Num = Field(
        50.0, gt=0.0, le=200.0,
        description="Rate the brain runs and sends its attitude target, Hz (vehicle time; the sliding laws' "
        "boundary layer wants it at least the bearing rate)",
    )

    @property
    def epsilon_cylinder_rad(self) -> float:
        return math.radians(self.epsilon_cylinder_deg)

    @property
    def epsilon_wall_rad(self) -> float:
        return math.radians(self.epsilon_wall_deg)

    @property
    def eta_d_cylinder_rad(self) -> float:
        return math.radians(self.eta_d_cylinder_deg)

    @property
    def eta_d_wall_rad(self) -> float:
        return math.radians(self.eta_d_wall_deg)


class Navigation(_Model):
    """Waypoint following (Beard & McLain straight-line law) and the mode manager."""

    path_gain_per_m: Num = Field(0.02, gt=0.0, le=1.0, description="k_path of the straight-line law, 1/m")
    approach_angle_deg: Num = Field(
        60.0, gt=0.0, le=90.0, description="chi_inf: course offset commanded far from the path, deg"
    )
    course_gain_per_s: Num = Field(
        0.8, gt=0.0, le=10.0, description="Course loop gain: psi_dot = k (chi_c - chi), 1/s"
    )
    avoid_enter_margin_deg: Num = Field(
        10.0, ge=0.0, le=90.0,
        description="Enter avoidance when the nose or the desired course is within this of an obstacle's extent, deg",
    )
    avoid_exit_margin_deg: Num = Field(
        20.0, ge=0.0, le=120.0,
        description="Leave avoidance when the waypoint and desired course are clear of the extent by this, deg",
    )
    orbit_radius_m: Num = Field(
        60.0, gt=0.0, le=MAX_DISTANCE_M, description="Terminal orbit radius about the last waypoint, m"
    )
    orbit_gain: Num = Field(
        2.0, gt=0.0, le=20.0,
        description="k_orbit of the orbit law chi_c = gamma + pi/2 + atan(k_orbit (d - r) / r), dimensionless",
    )
    target_lost_s: Num = Field(
        1.5, gt=0.0, le=10.0,
        description="An avoidance target unseen this long is dropped; until then the brain keeps it (and its "
        "side) and steers on its edge bearing dead-reckoned from the heading change, s",
    )
    preempt_width_ratio: Num = Field(
        1.5, ge=1.0, le=10.0,
        description="Without ranges (neither the new threat nor the visible target has a nearest-point range, "
        "or only the target has one) a new threat takes over only if it looks this many times wider (an "
        "unseen target yields to any threat), dimensionless",
    )
    preempt_range_sigma: Num = Field(
        2.0, ge=0.0, le=10.0,
        description="With both ranged, a new threat takes over from a visible target only if its range plus "
        "this many 1-sigmas (and preempt_range_margin_m) is below the target's range minus as many: "
        "credibly nearer, dimensionless",
    )
    preempt_range_margin_m: Num = Field(
        10.0, ge=0.0, le=1000.0,
        description="How much nearer than the target (beyond the sigmas) a ranged threat must be to take over; "
        "also keeps two obstacles at about the same range from trading places every frame, m",
    )
    side_memory_s: Num = Field(
        10.0, gt=0.0, le=600.0,
        description="An obstacle avoided is remembered with the side it was kept on for this long after it was "
        "last the target: no transition takes it (by track id, or by the place the brain put it in the "
        "world) on the other side meanwhile, s",
    )
    side_memory_gate_deg: Num = Field(
        5.0, ge=0.0, le=45.0,
        description="A remembered obstacle's place counts as inside another observation when its bearing is "
        "within the observation's extent widened by this (placement error), deg",
    )

    wall_corner_gap_deg: Num = Field(
        3.0, ge=0.0, le=20.0,
        description="Another wall whose extent reaches within this of the followed wall's guided edge and "
        "runs on past it continues that wall (a concave corner, or the same wall under a new track id): "
        "the brain follows it on the same side, deg",
    )

    @model_validator(mode="after")
    def _hysteresis(self) -> Navigation:
        if self.avoid_exit_margin_deg < self.avoid_enter_margin_deg:
            raise ValueError(
                f"avoid_exit_margin_deg ({self.avoid_exit_margin_deg:g}) must be at least "
                f"avoid_enter_margin_deg ({self.avoid_enter_margin_deg:g}), or modes would chatter"
            )
        return self

    @property
    def approach_angle_rad(self) -> float:
        return math.radians(self.approach_angle_deg)

    @property
    def avoid_enter_margin_rad(self) -> float:
        return math.radians(self.avoid_enter_margin_deg)

    @property
    def avoid_exit_margin_rad(self) -> float:
        return math.radians(self.avoid_exit_margin_deg)

    @property
    def wall_corner_gap_rad(self) -> float:
        return math.radians(self.wall_corner_gap_deg)

    @property
    def side_memory_gate_rad(self) -> float:
        return math.radians(self.side_memory_gate_deg)


class Sensor(_Model):
    """The bearing sensor: geometric (truth + noise, as in the paper) or a camera."""

    kind: Literal["geometric", "vision"] = Field("geometric", description="Where bearings come from")
    fov_deg: Num = Field(90.0, gt=0.0, lt=180.0, description="Horizontal field of view, full angle, deg")
    detection_range_m: Num = Field(
        100.0, gt=0.0, le=10_000.0,
        description="Obstacles farther than this are not seen, m (at most 10 km: a 20 m obstacle there spans "
        "0.6 px of a 640 px, 90 deg camera)",
    )
    rate_hz: Num = Field(30.0, gt=0.0, le=200.0, description="Geometric sensor measurement rate, Hz")
    bearing_noise_deg: Num = Field(0.0, ge=0.0, le=10.0, description="1-sigma bearing noise (geometric), deg")
    dropout_probability: Num = Field(0.0, ge=0.0, lt=1.0, description="Chance a frame is lost")
    seed: Int = Field(0, ge=0, le=2**32 - 1, description="Random seed for noise and dropouts, 32-bit unsigned")

    @property
    def fov_half_rad(self) -> float:
        return math.radians(self.fov_deg) / 2.0

    @property
    def bearing_noise_rad(self) -> float:
        return math.radians(self.bearing_noise_deg)


class TrackerConfig(_Model):
    """Frame-to-frame association of camera detections (companion.vision.tracker)."""

    gate_deg: Num = Field(
        5.0, gt=0.0, le=45.0,
        description="A detection matches a track if its edges are within this of the track's predicted edges, deg",
    )
    gate_growth_deg_s: Num = Field(
        20.0, ge=0.0, le=360.0,
        description="The gate widens by this per second a track goes unseen (the prediction grows uncertain), deg/s",
    )
    max_age_s: Num = Field(
        2.0, gt=0.0, le=60.0,
        description="A track unseen this long is dropped; must outlive navigation.target_lost_s, s",
    )
    evidence_decay: Num = Field(
        0.95, gt=0.0, le=1.0,
        description="Per-frame decay of a track's wall/cylinder outline score (1: never forget), dimensionless",
    )
    wall_score_px: Num = Field(
        0.5, ge=0.0, le=20.0,
        description="A track is a wall while its kind score exceeds this (0: any positive score): one weak frame "
        "(0.3-0.5 px: clouds or ground lines about a cylinder) does not make a wall, one clear frame does (a "
        "wall filling the view gives 0.6 px and more), and a wall whose score has decayed this low without new "
        "evidence is a cylinder again, px",
    )
    range_accel_m_s2: Num = Field(
        5.0, gt=0.0, le=100.0,
        description="Process noise of a track's range filters (range and range rate from the foot, parallax and "
        "time to contact): the range acceleration a turning aircraft gives a static obstacle, about V x turn "
        "rate, m/s^2",
    )
    # Range without the foot (companion.vision.ranging): motion parallax and time to contact.
    ranging_window_s: Num = Field(
        0.5, gt=0.0, le=5.0,
        description="Parallax and time to contact fit the bearing rates over a track's last this long of "
        "frames: longer is less noisy but lags (the range changes by V x window / 2), s",
    )
    ranging_min_samples: Int = Field(
        6, ge=3, le=1000,
        description="Frames a rate fit needs within ranging_window_s before it gives a range",
    )
    ranging_bearing_sigma_deg: Num = Field(
        0.02, gt=0.0, le=5.0,
        description="Floor of an edge bearing's per-frame noise in the rate fits (the fit's own residual is "
        "used when larger; scripts/vision_accuracy measures flat-scene edges at 0.008 deg median, 0.03 deg "
        "p95), deg",
    )
    parallax_min_bearing_deg: Num = Field(
        5.0, gt=0.0, le=60.0,
        description="Motion parallax ranges a point only this far from the nose or tail: rho = V sin(eta) / "
        "lambda_dot is ill-posed head-on, deg",
    )
    ttc_max_bearing_deg: Num = Field(
        60.0, gt=0.0, le=89.0,
        description="Time to contact ranges a cylinder only while its centre is within this of the nose: it "
        "closes at V cos(eta), deg",
    )
    ranging_consistency_sigma: Num = Field(
        3.0, gt=0.0, le=10.0,
        description="A parallax or time-to-contact range is used only while it agrees, within this many of "
        "the combined 1-sigma, with the range half a window before carried along rho_dot = -V cos(eta): a "
        "static point's (the virtual obstacle where a wall leaves the detection range slides and fails), sigmas",
    )
    range_agree_sigma: Num = Field(
        3.0, gt=0.0, le=10.0,
        description="A track's foot and motion ranges agree within this many of their combined 1-sigma and are "
        "then combined; apart, the motion range is taken (a foot nearer than it does not bring a far obstacle "
        "within the detection range). Also the gate of a foot against the track's foot filter: one farther off "
        "is an outlier, sigmas",
    )
    range_kind_evidence_px: Num = Field(
        2.0, ge=0.0, le=20.0,
        description="Kind score a frame adds when a track's foot and its two edges' parallax ranges fit a cylinder "
        "(one tangent length, the nearest point at T (1 - sin beta) / cos beta) and not a wall (the segment "
        "between its ends), or the reverse (companion.vision.kind.ranged_kind): as much as a clear outline gives "
        "on textured frames (0.5-5 px); 0: ranges do not judge the kind, px",
    )
    foot_outlier_frames: Int = Field(
        3, ge=1, le=100,
        description="Consecutive frames of foot outliers (range_agree_sigma) after which a track's foot filter "
        "starts again from the newest foot: a lasting disagreement is the foot's, not one frame's (1: every foot "
        "restarts an outlying filter at once)",
    )
    ranging_max_relative_sigma: Num = Field(
        0.3, gt=0.0, le=1.0,
        description="A parallax or time-to-contact range whose 1-sigma exceeds this fraction of it is no "
        "estimate (too far, or the rate too small to tell), dimensionless",
    )

    @property
    def gate_rad(self) -> float:
        return math.radians(self.gate_deg)

    @property
    def gate_growth_rad_s(self) -> float:
        return math.radians(self.gate_growth_deg_s)

    @property
    def ranging_bearing_sigma_rad(self) -> float:
        return math.radians(self.ranging_bearing_sigma_deg)

    @property
    def parallax_min_abs_sin(self) -> float:
        return math.sin(math.radians(self.parallax_min_bearing_deg))

    @property
    def ttc_min_cos(self) -> float:
        return math.cos(math.radians(self.ttc_max_bearing_deg))


class Camera(_Model):
    """The camera behind the vision sensor. Its horizontal FOV is ``sensor.fov_deg``."""

    width_px: Int = Field(640, ge=64, le=4096)
    height_px: Int = Field(480, ge=48, le=4096)
    frame_rate_hz: Num = Field(30.0, gt=0.0, le=240.0, description="Frame rate of the vision sensor, Hz")
    calibration_file: Path | None = Field(
        None, description="OpenCV calibration (fx, fy, cx, cy, distortion); overrides FOV-derived intrinsics"
    )
    # Image effects of the SITL renderer (sitl.camera); a real camera ignores them.
    noise_sigma: Num = Field(
        0.0, ge=0.0, le=50.0, description="1-sigma additive Gaussian pixel noise per colour channel, 8-bit levels"
    )
    blur_px: Num = Field(0.0, ge=0.0, le=10.0, description="Gaussian blur sigma (defocus, motion), px")
    exposure_gain: Num = Field(
        1.0, ge=0.25, le=4.0, description="Scene brightness multiplier (1 = nominal exposure), dimensionless"
    )
    exposure_jitter: Num = Field(
        0.0, ge=0.0, le=0.5,
        description="Per-frame random exposure change: the gain varies uniformly by +-this fraction",
    )
    mount_pitch_deg: Num = Field(
        0.0, ge=-45.0, le=45.0,
        description="Camera tilt relative to the body x axis, positive up (nose-up mount), deg. The renderer "
                    "draws with it and the companion's camera model de-rotates by roll, pitch and this",
    )
    # What the SITL renderer draws (sitl.camera, sitl.scenery); a real camera ignores these.
    scene: Scene = Field(
        "flat",
        description="flat: uniform sky and ground, one shade per surface, obstacles drawn only within "
                    "sensor.detection_range_m and walls cut where they leave it (the paper's measurement model). "
                    "textured: every obstacle in view at any range, walls whole, haze, textured ground, sky with "
                    "clouds, textured surfaces. The default stays flat until the detector is proven on textured "
                    "frames",
    )
    visibility_m: Num = Field(
        5000.0, ge=100.0, le=100000.0,
        description="Meteorological visibility (textured scene): contrast falls as exp(-3.912 d / visibility), "
                    "to 2 % at this range, m",
    )
    cloud_cover: Num = Field(0.3, ge=0.0, le=1.0, description="Fraction of the sky covered by clouds (textured scene)")
    horizon: Literal["none", "treeline", "hills"] = Field(
        "none", description="Distant terrain on the horizon (textured scene): none, a treeline or hills"
    )
    horizon_distance_m: Num = Field(
        1500.0, ge=200.0, le=20000.0, description="Distance of the horizon treeline or hills (textured scene), m"
    )
    horizon_height_m: Num = Field(
        30.0, gt=0.0, le=1000.0,
        description="Mean height above the ground of the treeline or hill ridge (textured scene); above the "
                    "flight altitude it hides the true horizon, m",
    )
    scenery_seed: Int = Field(
        0, ge=0, description="Seed of the procedurally generated ground, sky and surface textures (textured scene)"
    )
    sun_azimuth_deg: Num = Field(135.0, ge=-360.0, le=360.0, description="Sun azimuth, clockwise from north, deg")
    sun_elevation_deg: Num = Field(50.0, ge=0.0, le=90.0, description="Sun elevation above the horizon, deg")
    # The in-process vision sensor (sitl.camera.VisionSensor): the attitude it gives the
    # pipeline with each frame, as a companion would have it, not the truth.
    attitude_delay_ms: Num = Field(
        0.0, ge=0.0, le=500.0,
        description="In-process vision: the attitude paired with a frame is the true one this long before "
                    "capture (a residual time-alignment error), ms",
    )
    attitude_noise_deg: Num = Field(
        0.0, ge=0.0, le=10.0,
        description="In-process vision: 1-sigma error added to the roll and to the pitch paired with a frame, deg",
    )

    @property
    def mount_pitch_rad(self) -> float:
        return math.radians(self.mount_pitch_deg)

    @property
    def sun_azimuth_rad(self) -> float:
        return math.radians(self.sun_azimuth_deg)

    @property
    def sun_elevation_rad(self) -> float:
        return math.radians(self.sun_elevation_deg)

    @property
    def attitude_noise_rad(self) -> float:
        return math.radians(self.attitude_noise_deg)


class Vision(_Model):
    """What the vision pipeline trusts in a frame (companion.vision.pipeline): the
    attitude it is given, checked against the horizon in the image, and the camera's
    health. A frame failing a check gives no measurement, and the pipeline says why."""

    attitude_mismatch_max_deg: Num = Field(
        2.5, gt=0.0, le=10.0,
        description="Roll or pitch given with a frame farther than this from the horizon found in the image: "
        "trust neither, no measurement (ATTITUDE_MISMATCH); nearer, the frame is de-rotated with the image's "
        "roll and pitch, deg",
    )
    horizon_search_deg: Num = Field(
        8.0, gt=0.0, le=30.0,
        description="The image's horizon is looked for within this elevation of where the given attitude puts it; "
        "more than attitude_mismatch_max_deg, so that a larger error is seen and refused, deg",
    )
    min_edge_px: Int = Field(
        20, ge=1, le=100000,
        description="A frame with fewer edge pixels is unhealthy: a capped lens or a blank image, not a view, px",
    )
    max_saturated_fraction: Num = Field(
        0.5, gt=0.0, le=1.0,
        description="A frame with more than this fraction of its pixels at full white (or full black) is unhealthy: "
        "saturated exposure",
    )
    range_gate_sigma: Num = Field(
        2.0, ge=0.0, le=10.0,
        description="An obstacle whose ranged foot is farther than sensor.detection_range_m by this many of its "
        "1-sigma is tracked but not reported (not a threat), and a wall's foot line is cut at the detection range "
        "only where its end is that clearly beyond it, sigmas",
    )
    real_end_margin_fraction: Num = Field(
        0.05, ge=0.0, le=0.5,
        description="A wall's edge is flagged its real end only where its foot is nearer than "
        "sensor.detection_range_m by this fraction of it as well as by range_gate_sigma: the foot line is fitted "
        "straight, and a curved wall's cut at the detection range lies off it by about its sag (fig 7's sine wall: "
        "1.4 %), dimensionless",
    )
    foot_track_margin_fraction: Num = Field(
        0.1, ge=0.0, le=1.0,
        description="A wall's foot line in a frame is set aside as disagreeing with its track (a ground line or a "
        "row of windows taken for the foot) only where it is farther than the track's range by this fraction of "
        "that range as well as by tracker.range_agree_sigma: the nearest foot point in view of a wall clipped by "
        "the view's border moves with the border as the aircraft rolls, faster than the track's filter follows "
        "(fig 6 through the textured camera: 2-6 % between frames), dimensionless",
    )
    foot_hold_s: Num = Field(
        5.0, ge=0.0, le=10.0,
        description="A wall tracked with a foot line whose frame shows none (the foot below the view as the "
        "aircraft rolls, lost against a field of like shade, or set aside as disagreeing with its track) is cut "
        "at its track's last line, moved by the aircraft's own motion (heading and airspeed), for up to this "
        "long: uncut, its edge toward the vanishing point is guided on as if it were the virtual obstacle (fig 6 "
        "through the textured camera, at the standoff: no foot line for up to 3.7 s where the field's grey "
        "matches the wall's). Still air is assumed (as by the motion ranges): a wind across the wall moves the "
        "held line by its speed times the time held, s",
    )

    @property
    def attitude_mismatch_max_rad(self) -> float:
        return math.radians(self.attitude_mismatch_max_deg)

    @property
    def horizon_search_rad(self) -> float:
        return math.radians(self.horizon_search_deg)

    @model_validator(mode="after")
    def _search_beyond_the_bound(self) -> Vision:
        if self.horizon_search_deg <= self.attitude_mismatch_max_deg:
            raise ValueError(
                f"horizon_search_deg ({self.horizon_search_deg:g}) must exceed attitude_mismatch_max_deg "
                f"({self.attitude_mismatch_max_deg:g}): a horizon beyond the bound must be found to be refused"
            )
        return self


class Cylinder(_Model):
    type: Literal["cylinder"]
    center_ne_m: NE
    radius_m: Num = Field(gt=0.0, le=MAX_DISTANCE_M, description="Radius R, m")
    height_m: Num = Field(100.0, gt=0.0, le=MAX_HEIGHT_M, description="Height above the ground, m")


class Wall(_Model):
    """A straight wall (two points) or a polyline wall (more), a vertical plane."""

    type: Literal["wall"]
    points_ne_m: list[NE] = Field(min_length=2)
    height_m: Num = Field(100.0, gt=0.0, le=MAX_HEIGHT_M, description="Height above the ground, m")

    @model_validator(mode="after")
    def _no_zero_segments(self) -> Wall:
        for i, (a, b) in enumerate(pairwise(self.points_ne_m)):
            if a == b:
                raise ValueError(f"points_ne_m[{i}] and points_ne_m[{i + 1}] are the same point")
        return self


MIN_WALL_BEND_RADIUS_M = 1.0
"""A sine wall's tightest bend (:attr:`SineWall.min_curvature_radius_m`) must be at least this: a wall
crinkled tighter is a texture, not a course to follow or a silhouette a camera resolves
(and the SITL's polyline of it would need billions of vertices)."""


class SineWall(_Model):
    """A wall whose trace is start + s*d + A sin(2 pi s / lambda)*n, s in [0, length]."""

    type: Literal["sine_wall"]
    start_ne_m: NE
    direction_deg: Num = Field(ge=-360.0, le=360.0, description="Direction d of the wall's axis, deg from north")
    length_m: Num = Field(gt=0.0, le=MAX_DISTANCE_M, description="Length along the axis, m")
    amplitude_m: Num = Field(ge=0.0, le=MAX_DISTANCE_M, description="Amplitude A, m")
    wavelength_m: Num = Field(gt=0.0, le=MAX_DISTANCE_M, description="Wavelength lambda, m")
    height_m: Num = Field(100.0, gt=0.0, le=MAX_HEIGHT_M, description="Height above the ground, m")

    @model_validator(mode="after")
    def _not_crinkled(self) -> SineWall:
        if self.min_curvature_radius_m < MIN_WALL_BEND_RADIUS_M:
            raise ValueError(
                f"the wall bends at a radius of {self.min_curvature_radius_m:.3g} m "
                f"(wavelength_m^2 / (4 pi^2 amplitude_m)); it must be at least {MIN_WALL_BEND_RADIUS_M:g} m"
            )
        return self

    @property
    def direction_rad(self) -> float:
        return math.radians(self.direction_deg)

    @property
    def min_curvature_radius_m(self) -> float:
        """Tightest radius of curvature of the trace, lambda^2 / (4 pi^2 A) (at the crests,
        where |y''| = A (2 pi / lambda)^2 and y' = 0); inf for a straight wall (A = 0)."""
        if self.amplitude_m == 0.0:
            return math.inf
        return self.wavelength_m**2 / (4.0 * math.pi**2 * self.amplitude_m)


Obstacle = Annotated[Cylinder | Wall | SineWall, Field(discriminator="type")]


class World(_Model):
    obstacles: list[Obstacle] = []


class Mission(_Model):
    source: Literal["config", "autopilot"] = Field(
        "config",
        description="Where the waypoints come from: this file's waypoints_ne_m (config), or the autopilot's "
        "stored mission, downloaded over MAVLink at start and again when it changes (autopilot: its "
        "NAV_WAYPOINT items, placed about the vehicle's HOME_POSITION)",
    )
    waypoints_ne_m: list[NE] = Field(
        default_factory=list,
        description="Waypoints [north, east], m from home; at least one with source config, none with source "
        "autopilot (the autopilot's mission is flown)",
    )
    download_timeout_ms: Num = Field(
        1000.0, ge=10.0, le=60_000.0,
        description="Source autopilot: wait this long for each answer of a mission download (MISSION_COUNT, "
        "each MISSION_ITEM_INT) before asking again, ms",
    )
    download_attempts: int = Field(
        3, ge=1, le=20,
        description="Source autopilot: ask for each part of a mission download this many times before giving up",
    )
    waypoint_radius_m: Num = Field(
        30.0, gt=0.0, le=MAX_DISTANCE_M,
        description="A waypoint counts as reached only if the aircraft passes this close to it (the brain's "
        "acceptance radius, and the SITL's score), m",
    )
    end_action: Literal["orbit", "loiter", "rtl"] = Field(
        "orbit",
        description="At mission end: orbit the last waypoint under companion control, "
        "or hand control back to the autopilot in LOITER or RTL",
    )

    @model_validator(mode="after")
    def _waypoints_match_source(self) -> Mission:
        if self.source == "config" and not self.waypoints_ne_m:
            raise ValueError("waypoints_ne_m: at least one waypoint is needed with source config (or set "
                             "source: autopilot to fly the autopilot's mission)")
        if self.source == "autopilot" and self.waypoints_ne_m:
            raise ValueError("waypoints_ne_m: given together with source autopilot; the companion flies the "
                             "mission it downloads from the autopilot: remove the waypoints (or use source config)")
        return self

    @property
    def download_timeout_s(self) -> float:
        return self.download_timeout_ms / 1000.0


class Sim(_Model):
    dt_s: Num = Field(0.01, gt=0.0, le=0.1, description="Dynamics step (fixed-step RK4), s")
    duration_s: Num = Field(300.0, gt=0.0, le=MAX_DURATION_S, description="Longest simulated time, s")
    after_mission_s: Num = Field(
        10.0, ge=0.0, le=MAX_DURATION_S, description="Keep flying this long after mission end, s"
    )
    airframe_trim_throttle: Num = Field(
        0.5, gt=0.0, le=1.0,
        description="Simulated airframe: throttle that holds level flight at vehicle.airspeed_m_s (the plant's "
        "own, which a companion's hold need not know; the SITL autopilot's TRIM_THROTTLE starts at it)",
    )
    airframe_full_throttle_accel_m_s2: Num = Field(
        4.0, gt=0.0, le=50.0,
        description="Simulated airframe: acceleration along the path from full throttle at the trim airspeed, m/s^2",
    )
    battery_capacity_mah: Num = Field(
        5000.0, gt=0.0, le=100000.0,
        description="Simulated flight battery (sitl.battery): rated capacity, starting full, mAh",
    )
    battery_cells: int = Field(3, ge=1, le=14, description="Simulated flight battery: LiPo cells in series")

    @model_validator(mode="before")
    @classmethod
    def _moved_fields(cls, data: object) -> object:
        if isinstance(data, dict) and "control_rate_hz" in data:
            raise ValueError("control_rate_hz has moved to guidance.control_rate_hz (the companion's setpoint "
                             "rate is flight configuration, not the simulator's)")
        return data


class Link(_Model):
    """The companion's timing policy on a real link (DESIGN.md, "Time, links and what a
    real camera sees"): what it asks of the autopilot and how old data may be before it
    is not flown on. Ages are in vehicle time."""

    max_telemetry_age_ms: Num = Field(
        400.0, ge=10.0, le=5000.0,
        description="Attitude, position or airspeed older than this is stale: the companion stops commanding, ms",
    )
    max_frame_age_ms: Num = Field(
        400.0, ge=10.0, le=5000.0,
        description="A camera frame is waited for (until telemetry brackets its capture time) at most this long "
        "after capture, then dropped and counted; frames this old also count as stale, ms",
    )
    max_extrapolation_ms: Num = Field(
        5.0, ge=0.0, le=50.0,
        description="A frame is de-rotated with attitude propagated past the newest sample by at most this, ms "
        "(at 90 deg/s, 5 ms is 0.45 deg of roll)",
    )
    max_derotation_error_deg: Num = Field(
        1.0, gt=0.0, le=10.0,
        description="Roll/pitch error a frame may be de-rotated with before the detector reads phantom "
        "obstacles (issue 7's target for the detector: none at 1 deg); the envelope turns it into the "
        "timing bound max_extrapolation_ms must respect, deg",
    )
    attitude_rate_hz: Num = Field(
        40.0, gt=0.0, le=400.0,
        description="ATTITUDE rate asked of the autopilot, Hz. ArduPlane refuses intervals shorter than "
        "1 / (0.8 SCHED_LOOP_RATE): 40 Hz at its default 50 Hz loop (a refused rate is retried at half)",
    )
    position_rate_hz: Num = Field(25.0, gt=0.0, le=400.0, description="LOCAL_POSITION_NED rate asked, Hz")
    airspeed_rate_hz: Num = Field(10.0, gt=0.0, le=400.0, description="VFR_HUD rate asked, Hz")
    max_airspeed_age_ms: Num = Field(
        1000.0, ge=10.0, le=10000.0,
        description="Airspeed (VFR_HUD) older than this is stale; it changes slowly and the autopilot holds it, ms",
    )
    max_attitude_gap_ms: Num = Field(
        100.0, ge=5.0, le=1000.0,
        description="Attitude is interpolated to a frame's capture time only between samples at most this far "
        "apart (a wider gap can hide a roll reversal); otherwise the frame is dropped, ms",
    )
    camera_timeout_ms: Num = Field(
        1000.0, ge=10.0, le=10000.0,
        description="No usable frame (one that gave a measurement) captured within this long: the camera is "
        "stale, no commands; more than max_frame_age_ms, since a usable frame may be that old, ms",
    )
    link_timeout_s: Num = Field(
        3.0, gt=0.0, le=60.0,
        description="No message at all from the vehicle for this long (companion clock) is a lost link, s",
    )
    min_rate_fraction: Num = Field(
        0.5, gt=0.0, le=1.0,
        description="A stream arriving below this fraction of the rate the autopilot accepted is asked for again "
        "(a ground station on the link replaced it, or the autopilot rebooted)",
    )
    rate_retry_s: Num = Field(
        1.0, gt=0.0, le=60.0, description="Ask for a stream's rate again at most this often (vehicle time), s"
    )
    control: Literal["always", "avoid_only"] = Field(
        "always",
        description="always: the companion takes control (GUIDED / OFFBOARD) once it can fly and flies the whole "
        "mission; avoid_only: the autopilot flies its AUTO mission, the companion watches and takes GUIDED only "
        "for a detour round a threat, then hands back to AUTO at the right mission item "
        "(needs mission.source autopilot)",
    )
    stand_down_s: Num = Field(
        5.0, gt=0.0, le=600.0,
        description="Unable to fly safely this long (counted from when the vehicle was found) while it "
        "still answers: hand control back (LOITER, or RTL with end_action rtl) and stand by; from AUTO, a "
        "mission flown blind, it loiters too, s",
    )

    ground_values_rate_hz: Num = Field(
        2.0, ge=0.0, le=50.0,
        description="NAMED_VALUE_FLOAT for a ground station to graph (etahat_deg, eta_d_deg, range_m, nav_mode, "
        "ctl_state) this often, vehicle time; 0: none. Each is one ~30-byte message: mind a slow telemetry radio, Hz",
    )
    statustext_rate_hz: Num = Field(
        2.0, gt=0.0, le=50.0,
        description="The companion's STATUSTEXTs (state changes, brain events) at most this often sustained, "
        "vehicle time; texts beyond are counted and the count sent with the next, texts per s",
    )
    avoidance_switch_channel: int = Field(
        0, ge=0, le=18,
        description="RC channel (1-18) whose switch arms avoidance (read from the vehicle's RC_CHANNELS): "
        "below avoidance_switch_threshold_us the companion stands by, and hands a control it holds back to the "
        "autopilot's mission mode; 0: no switch, always armed. pymavlink backend only",
    )
    avoidance_switch_threshold_us: int = Field(
        1700, ge=1000, le=2000,
        description="PWM at or above which the avoidance switch arms avoidance (a 2- or 3-position switch's "
        "top position reads ~1900), us",
    )
    rc_channels_rate_hz: Num = Field(
        5.0, gt=0.0, le=50.0,
        description="RC_CHANNELS rate asked of the autopilot when an avoidance switch is configured, Hz",
    )
    statustext_burst: int = Field(
        6, ge=1, le=50,
        description="STATUSTEXTs the companion may send at once before statustext_rate_hz applies (taking control "
        "is two state changes and a brain event), texts",
    )

    @model_validator(mode="after")
    def _camera_timeout_beyond_frame_age(self) -> Link:
        if self.camera_timeout_ms <= self.max_frame_age_ms:
            raise ValueError(
                f"camera_timeout_ms ({self.camera_timeout_ms:g}) must exceed max_frame_age_ms "
                f"({self.max_frame_age_ms:g}): every usable frame may be that old, so the camera would "
                "always look stale"
            )
        return self

    @property
    def max_telemetry_age_s(self) -> float:
        return self.max_telemetry_age_ms / 1000.0

    @property
    def max_airspeed_age_s(self) -> float:
        return self.max_airspeed_age_ms / 1000.0

    @property
    def max_frame_age_s(self) -> float:
        return self.max_frame_age_ms / 1000.0

    @property
    def max_extrapolation_s(self) -> float:
        return self.max_extrapolation_ms / 1000.0

    @property
    def max_attitude_gap_s(self) -> float:
        return self.max_attitude_gap_ms / 1000.0

    @property
    def camera_timeout_s(self) -> float:
        return self.camera_timeout_ms / 1000.0

    @property
    def max_derotation_error_rad(self) -> float:
        return math.radians(self.max_derotation_error_deg)


class MavlinkHome(_Model):
    """Where home is on the Earth (the SITL's GLOBAL_POSITION_INT is flat earth about it)."""

    lat_deg: Num = Field(
        40.2469, ge=-85.0, le=85.0,
        description="Home latitude, deg; within 85 deg of the equator, where the flat-earth frame's "
        "MAX_DISTANCE_M is at most 10 deg of longitude",
    )
    lon_deg: Num = Field(-111.6492, ge=-180.0, le=180.0, description="Home longitude, deg")
    alt_amsl_m: Num = Field(
        1400.0, ge=-1000.0, le=10_000.0,
        description="Home altitude above mean sea level, m (the Dead Sea shore is at -430 m, Everest 8849 m)",
    )


class MissionConfig(_Model):
    """A whole mission file."""

    scenario: str = Field(min_length=1, max_length=200, description="The run's name, in outputs and plots")
    description: str = ""
    vehicle: Vehicle = Vehicle()
    autopilot: Autopilot = Autopilot()
    altitude_hold: AltitudeHold = AltitudeHold()
    guidance: Guidance = Guidance()
    navigation: Navigation = Navigation()
    sensor: Sensor = Sensor()
    camera: Camera = Camera()
    tracker: TrackerConfig = TrackerConfig()
    vision: Vision = Vision()
    world: World = World()
    mission: Mission
    sim: Sim = Sim()
    link: Link = Link()
    home: MavlinkHome = MavlinkHome()

    @property
    def measurement_rate_hz(self) -> float:
        """Rate of the active bearing sensor: the camera's frame rate, or the geometric rate."""
        return self.camera.frame_rate_hz if self.sensor.kind == "vision" else self.sensor.rate_hz

    @model_validator(mode="after")
    def _edges_stay_in_view(self) -> MissionConfig:
        half = self.sensor.fov_deg / 2.0
        for name in ("eta_d_cylinder_deg", "eta_d_wall_deg"):
            value = getattr(self.guidance, name)
            if value >= half:
                raise ValueError(
                    f"guidance.{name} ({value:g}) must be less than half the sensor field of view "
                    f"({half:g} deg), or the guided edge leaves the image (paper: |eta_d| < eta_bar)"
                )
        for name in ("eta_d_cylinder_deg", "eta_d_wall_deg"):
            value = getattr(self.guidance, name)
            if self.navigation.avoid_enter_margin_deg >= value:
                raise ValueError(
                    f"navigation.avoid_enter_margin_deg ({self.navigation.avoid_enter_margin_deg:g}) must be less "
                    f"than guidance.{name} ({value:g}): with the edge held at eta_d the nose would still "
                    "count as threatened and avoidance could never end"
                )
        if self.tracker.max_age_s <= self.navigation.target_lost_s:
            raise ValueError(
                f"tracker.max_age_s ({self.tracker.max_age_s:g}) must exceed navigation.target_lost_s "
                f"({self.navigation.target_lost_s:g}), or a target that returns to view is a new track "
                "before the brain gives it up"
            )
        if self.link.control == "avoid_only" and self.mission.source != "autopilot":
            raise ValueError(
                "link.control avoid_only needs mission.source autopilot: the autopilot flies its own mission, "
                "and the companion must know that mission to hand back at the right item"
            )
        if self.guidance.law == "lyapunov" and self.sensor.kind != "geometric":
            raise ValueError(
                "guidance.law 'lyapunov' needs the range to the obstacle edge, which only the geometric "
                "sensor provides; use law 'sliding' (bearing only) with sensor.kind 'vision'"
            )
        return self


# --------------------------------------------------------------------- reading YAML

MAX_FILE_BYTES = 1 << 20
"""A mission or calibration file longer than this (1 MiB) is refused unread; the shipped
ones are a few kB, and a waypoint list of thousands fits."""
MAX_NESTING = 16
"""Deepest nesting of mappings and lists (aliases followed). The schema needs 6
(``world.obstacles[i].points_ne_m[j]``); PyYAML composes nodes recursively and would
overflow Python's stack at a few hundred."""
MAX_VALUES = 200_000
"""Most values a file may expand to through YAML aliases (a 1 MiB file holds fewer
without them; nine levels of eight aliases each would be 134 million)."""
MAX_INT_CHARS = 30
"""Longest integer literal: far beyond any field's bound, and short of Python's
4300-digit limit on converting text to int."""
MAX_PROBLEMS_SHOWN = 10
"""A file with more validation problems lists the first ones and counts the rest."""

_short_repr = reprlib.Repr()
_short_repr.maxstring = _short_repr.maxother = 60
_short_repr.maxlong = 40
_short_repr.maxlist = _short_repr.maxtuple = 6
_short_repr.maxlevel = 2
_shown = _short_repr.repr
"""repr of a value quoted in a message: short, and one line (control characters escaped)."""


class BoundedLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses nesting deeper than :data:`MAX_NESTING` (before it
    recurses), integer literals longer than :data:`MAX_INT_CHARS`, and documents whose
    aliases expand past :data:`MAX_VALUES` values or :data:`MAX_NESTING` levels (the
    "billion laughs"), each as a YAML error at the place in the file."""

    def __init__(self, stream) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        if not self.check_event(yaml.SequenceStartEvent, yaml.MappingStartEvent):
            return super().compose_node(parent, index)
        if self._depth >= MAX_NESTING:
            raise yaml.composer.ComposerError(
                None, None, f"nested deeper than {MAX_NESTING} levels", self.peek_event().start_mark
            )
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def get_single_data(self):
        node = self.get_single_node()
        if node is None:
            return None
        _check_expansion(node)
        return self.construct_document(node)

    def construct_yaml_int(self, node):
        if len(node.value) > MAX_INT_CHARS:
            raise yaml.constructor.ConstructorError(
                None, None, f"an integer of {len(node.value)} characters (at most {MAX_INT_CHARS})", node.start_mark
            )
        return super().construct_yaml_int(node)


BoundedLoader.add_constructor("tag:yaml.org,2002:int", BoundedLoader.construct_yaml_int)


def _check_expansion(root: yaml.Node) -> None:
    """Raise a ComposerError if the node graph, aliases followed, holds more than
    MAX_VALUES values or nests deeper than MAX_NESTING (linear time: each node's size and
    height are computed once)."""
    known: dict[int, tuple[int, int]] = {}  # id(node) -> (values, height)

    def walk(node: yaml.Node, depth: int) -> tuple[int, int]:
        done = known.get(id(node))
        if done is None:
            children: list[yaml.Node] = []
            if isinstance(node, yaml.SequenceNode):
                children = node.value
            elif isinstance(node, yaml.MappingNode):
                children = [part for pair in node.value for part in pair]
            if children and depth >= MAX_NESTING:
                raise yaml.composer.ComposerError(
                    None, None, f"nested deeper than {MAX_NESTING} levels (through aliases)", node.start_mark
                )
            values, height = 1, 0
            for child in children:
                n, h = walk(child, depth + 1)
                values += n
                height = max(height, h + 1)
                if values > MAX_VALUES:
                    raise yaml.composer.ComposerError(
                        None, None, f"the document expands to more than {MAX_VALUES} values (through aliases)",
                        node.start_mark,
                    )
            done = known[id(node)] = (values, height)
        if done[1] and depth + done[1] > MAX_NESTING:
            raise yaml.composer.ComposerError(
                None, None, f"nested deeper than {MAX_NESTING} levels (through aliases)", node.start_mark
            )
        return done

    walk(root, 0)


def read_text(path: Path, what: str = "file", error: type[ConfigError] = ConfigError) -> str:
    """The text of a configuration file of at most :data:`MAX_FILE_BYTES`, or ``error``
    naming the file (``what`` says which kind, e.g. "calibration file")."""
    try:
        with path.open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except OSError as err:
        raise error(f"{path}: cannot read the {what}: {err.strerror or err}") from None
    except ValueError as err:  # a NUL byte in the name
        raise error(f"{_shown(str(path))}: not a usable file name ({err})") from None
    if len(data) > MAX_FILE_BYTES:
        raise error(f"{path}: the {what} is larger than {MAX_FILE_BYTES >> 20} MiB; refused unread")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise error(f"{path}: cannot read the {what}: not UTF-8 text (byte {err.start})") from None


def parse_yaml(path: Path, text: str, loader: type[BoundedLoader] = BoundedLoader,
               error: type[ConfigError] = ConfigError) -> object:
    """Parse ``text`` (read from ``path``) with ``loader``; a YAML problem is one
    ``error`` naming the file, the line and the column."""
    try:
        return yaml.load(text, Loader=loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(err, "problem", None) or str(err)
        raise error(f"{path}: {where}invalid YAML: {problem}") from None


# --------------------------------------------------------------------- validation errors


def _format_location(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            part = part if part.isprintable() and len(part) <= 60 else _shown(part)
            out += f".{part}" if out else part
    return out


def _format_validation(path: Path, err: ValidationError) -> str:
    lines = []
    problems = err.errors(include_url=False)
    for e in problems[:MAX_PROBLEMS_SHOWN]:
        # Discriminated unions add the tag to the location ('cylinder'): keep it, it
        # tells the user which obstacle type the field belongs to.
        loc = _format_location(tuple(e["loc"]))
        msg = e["msg"].removeprefix("Value error, ")
        got = ""
        if e["type"] not in ("missing", "extra_forbidden") and "input" in e and not isinstance(e["input"], dict):
            got = f" (got {_shown(e['input'])})"
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check spelling; see configs/ for the schema)"
        if e["type"] in ("union_tag_invalid", "union_tag_not_found"):
            # pydantic's "Input tag 'x' found using 'type' does not match..." -> name the key.
            key = e["ctx"]["discriminator"].strip("'")
            loc = f"{loc}.{key}"
            if e["type"] == "union_tag_invalid":
                msg = f"unknown value {_shown(e['input'][key])}; expected one of {e['ctx']['expected_tags']}"
            else:
                msg = "Field required"
        if e["type"] in ("model_type", "model_attributes_type"):
            # not "...valid dictionary or instance of Guidance" (a Python class name)
            msg = "Input should be a mapping of keys to values"
        where = f"{loc}: " if loc else ""
        lines.append(f"{path}: {where}{msg}{got}")
    if len(problems) > MAX_PROBLEMS_SHOWN:
        lines.append(f"{path}: ... and {len(problems) - MAX_PROBLEMS_SHOWN} more problems")
    return "\n".join(lines)


def parse_config(data: object, path: Path | str = "<config>") -> MissionConfig:
    """Validate already-parsed YAML data. Raises :class:`ConfigError`."""
    path = Path(path)
    if data is None:
        raise ConfigError(f"{path}: the file is empty")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of sections, not {type(data).__name__}")
    try:
        return MissionConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_validation(path, err)) from None


def _apply_overrides(data: object, overrides: dict[str, object]) -> None:
    if not isinstance(data, dict):
        return
    for dotted, value in overrides.items():
        node = data
        *parents, leaf = dotted.split(".")
        for key in parents:
            child = node.get(key)
            if not isinstance(child, dict):
                child = node[key] = {}
            node = child
        node[leaf] = value


def load_config(path: Path | str, overrides: dict[str, object] | None = None) -> MissionConfig:
    """Read and validate a YAML mission file. Raises :class:`ConfigError`.

    ``overrides`` maps dotted field paths to values (e.g. ``{"guidance.law": "lyapunov"}``,
    from command-line options); they are applied before validation, so an override that
    makes the file inconsistent is reported like a bad file.
    """
    path = Path(path)
    data = parse_yaml(path, read_text(path))
    _apply_overrides(data, overrides or {})
    return parse_config(data, path)
