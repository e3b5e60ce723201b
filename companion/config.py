"""The YAML mission file, validated once at load and typed everywhere after.

Units: every physical quantity carries its unit in its name. Angles are degrees in the
YAML (``*_deg``) and this module is the one place they become radians (the ``*_rad``
properties). Positions are ``[north_m, east_m]`` pairs relative to home (``*_ne_m``).

Unknown keys are rejected. :func:`load_config` turns every problem (missing file, YAML
syntax, wrong type, out-of-range value, inconsistent values) into one
:class:`ConfigError` whose message names the file, the field path and the problem.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal, Union

import yaml
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

def _not_bool(value: object) -> object:
    # YAML reads true/yes/on as booleans and pydantic would take them as 1 / 0.
    if isinstance(value, bool):
        raise ValueError(f"expected a number, got the boolean {str(value).lower()}")
    return value


Num = Annotated[float, BeforeValidator(_not_bool)]
"""A float field that refuses YAML booleans."""
Int = Annotated[int, BeforeValidator(_not_bool)]
"""An int field that refuses YAML booleans."""
NE = tuple[Num, Num]
"""A horizontal position [north_m, east_m] relative to home."""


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
    guided_timeout_s: Num = Field(
        3.0, gt=0.0, le=120.0, description="Hold the last target this long after targets stop (GUIDED_TIMEOUT), s"
    )
    loiter_radius_m: Num = Field(60.0, gt=0.0, description="Autopilot's own loiter radius, m")

    @property
    def roll_limit_rad(self) -> float:
        return math.radians(self.roll_limit_deg)

    @property
    def roll_rate_limit_rad_s(self) -> float:
        return math.radians(self.roll_rate_limit_deg_s)


class Guidance(_Model):
    """The paper's bearing-only laws, section 3. Symbols follow the paper."""

    law: Literal["sliding", "lyapunov"] = Field(
        "sliding",
        description="sliding: bearing-only eqs (17)/(22); lyapunov: range-and-bearing eqs (14)/(19)",
    )
    k_per_s: Num = Field(0.5, gt=0.0, le=20.0, description="Gain k of eqs (14)/(19), 1/s")
    beta0_rad_s: Num = Field(0.5, gt=0.0, le=20.0, description="beta0 of eqs (17)/(22), rad/s")
    rho_hat_min_m: Num = Field(1.0, gt=0.0, description="rho_hat_min, lower bound on edge range, m")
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
    orbit_radius_m: Num = Field(60.0, gt=0.0, description="Terminal orbit radius about the last waypoint, m")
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
        description="A new threat takes over from a visible target only if it looks this many times wider "
        "(an unseen target yields to any threat), dimensionless",
    )

    @model_validator(mode="after")
    def _hysteresis(self) -> "Navigation":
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


class Sensor(_Model):
    """The bearing sensor: geometric (truth + noise, as in the paper) or a camera."""

    kind: Literal["geometric", "vision"] = Field("geometric", description="Where bearings come from")
    fov_deg: Num = Field(90.0, gt=0.0, lt=180.0, description="Horizontal field of view, full angle, deg")
    detection_range_m: Num = Field(100.0, gt=0.0, description="Obstacles farther than this are not seen, m")
    rate_hz: Num = Field(30.0, gt=0.0, le=200.0, description="Geometric sensor measurement rate, Hz")
    bearing_noise_deg: Num = Field(0.0, ge=0.0, le=10.0, description="1-sigma bearing noise (geometric), deg")
    dropout_probability: Num = Field(0.0, ge=0.0, lt=1.0, description="Chance a frame is lost")
    seed: Int = Field(0, ge=0, description="Random seed for noise and dropouts")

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

    @property
    def gate_rad(self) -> float:
        return math.radians(self.gate_deg)

    @property
    def gate_growth_rad_s(self) -> float:
        return math.radians(self.gate_growth_deg_s)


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

    @property
    def attitude_mismatch_max_rad(self) -> float:
        return math.radians(self.attitude_mismatch_max_deg)

    @property
    def horizon_search_rad(self) -> float:
        return math.radians(self.horizon_search_deg)

    @model_validator(mode="after")
    def _search_beyond_the_bound(self) -> "Vision":
        if self.horizon_search_deg <= self.attitude_mismatch_max_deg:
            raise ValueError(
                f"horizon_search_deg ({self.horizon_search_deg:g}) must exceed attitude_mismatch_max_deg "
                f"({self.attitude_mismatch_max_deg:g}): a horizon beyond the bound must be found to be refused"
            )
        return self


class Cylinder(_Model):
    type: Literal["cylinder"]
    center_ne_m: NE
    radius_m: Num = Field(gt=0.0)
    height_m: Num = Field(100.0, gt=0.0)


class Wall(_Model):
    """A straight wall (two points) or a polyline wall (more), a vertical plane."""

    type: Literal["wall"]
    points_ne_m: list[NE] = Field(min_length=2)
    height_m: Num = Field(100.0, gt=0.0)

    @model_validator(mode="after")
    def _no_zero_segments(self) -> "Wall":
        for i, (a, b) in enumerate(zip(self.points_ne_m, self.points_ne_m[1:])):
            if a == b:
                raise ValueError(f"points_ne_m[{i}] and points_ne_m[{i + 1}] are the same point")
        return self


class SineWall(_Model):
    """A wall whose trace is start + s*d + A sin(2 pi s / lambda)*n, s in [0, length]."""

    type: Literal["sine_wall"]
    start_ne_m: NE
    direction_deg: Num = Field(ge=-360.0, le=360.0, description="Direction d of the wall's axis, deg from north")
    length_m: Num = Field(gt=0.0)
    amplitude_m: Num = Field(ge=0.0)
    wavelength_m: Num = Field(gt=0.0)
    height_m: Num = Field(100.0, gt=0.0)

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


Obstacle = Annotated[Union[Cylinder, Wall, SineWall], Field(discriminator="type")]


class World(_Model):
    obstacles: list[Obstacle] = []


class Mission(_Model):
    waypoints_ne_m: list[NE] = Field(min_length=1, description="Waypoints [north, east], m from home")
    waypoint_radius_m: Num = Field(
        30.0, gt=0.0,
        description="A waypoint counts as reached only if the aircraft passes this close to it (the brain's "
        "acceptance radius, and the SITL's score), m",
    )
    end_action: Literal["orbit", "loiter", "rtl"] = Field(
        "orbit",
        description="At mission end: orbit the last waypoint under companion control, "
        "or hand control back to the autopilot in LOITER or RTL",
    )


class Sim(_Model):
    dt_s: Num = Field(0.01, gt=0.0, le=0.1, description="Dynamics step (fixed-step RK4), s")
    duration_s: Num = Field(300.0, gt=0.0, le=36000.0, description="Longest simulated time, s")
    after_mission_s: Num = Field(10.0, ge=0.0, description="Keep flying this long after mission end, s")
    control_rate_hz: Num = Field(50.0, gt=0.0, le=200.0, description="Brain / setpoint rate, Hz")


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
        50.0, gt=0.0, le=400.0, description="ATTITUDE rate asked of the autopilot (ArduPlane: at most its loop rate), Hz"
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
    stand_down_s: Num = Field(
        10.0, gt=0.0, le=600.0,
        description="Unable to fly safely this long while the vehicle still answers: hand control back "
        "(LOITER, or RTL with end_action rtl) and stand by, s",
    )

    @model_validator(mode="after")
    def _camera_timeout_beyond_frame_age(self) -> "Link":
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
    lat_deg: Num = Field(40.2469, ge=-90.0, le=90.0)
    lon_deg: Num = Field(-111.6492, ge=-180.0, le=180.0)
    alt_amsl_m: Num = Field(1400.0)


class MissionConfig(_Model):
    """A whole mission file."""

    scenario: str = Field(min_length=1)
    description: str = ""
    vehicle: Vehicle = Vehicle()
    autopilot: Autopilot = Autopilot()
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
    def _edges_stay_in_view(self) -> "MissionConfig":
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
        if self.guidance.law == "lyapunov" and self.sensor.kind != "geometric":
            raise ValueError(
                "guidance.law 'lyapunov' needs the range to the obstacle edge, which only the geometric "
                "sensor provides; use law 'sliding' (bearing only) with sensor.kind 'vision'"
            )
        return self


def _format_location(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _format_validation(path: Path, err: ValidationError) -> str:
    lines = []
    for e in err.errors(include_url=False):
        # Discriminated unions add the tag to the location ('cylinder'): keep it, it
        # tells the user which obstacle type the field belongs to.
        loc = _format_location(tuple(e["loc"]))
        msg = e["msg"].removeprefix("Value error, ")
        got = ""
        if e["type"] not in ("missing", "extra_forbidden") and "input" in e and not isinstance(e["input"], dict):
            got = f" (got {e['input']!r})"
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check spelling; see configs/ for the schema)"
        if e["type"] in ("union_tag_invalid", "union_tag_not_found"):
            # pydantic's "Input tag 'x' found using 'type' does not match..." -> name the key.
            key = e["ctx"]["discriminator"].strip("'")
            loc = f"{loc}.{key}"
            if e["type"] == "union_tag_invalid":
                msg = f"unknown value {e['input'][key]!r}; expected one of {e['ctx']['expected_tags']}"
            else:
                msg = "Field required"
        if e["type"] in ("model_type", "model_attributes_type"):
            # not "...valid dictionary or instance of Guidance" (a Python class name)
            msg = "Input should be a mapping of keys to values"
        where = f"{loc}: " if loc else ""
        lines.append(f"{path}: {where}{msg}{got}")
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
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read: {err}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(err, "problem", None) or str(err)
        raise ConfigError(f"{path}: {where}invalid YAML: {problem}") from None
    _apply_overrides(data, overrides or {})
    return parse_config(data, path)
