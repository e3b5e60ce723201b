"""The sweep file: a base mission and the distributions an encounter is drawn from.

A sweep file is YAML, validated by pydantic like the mission files (unknown keys
refused, every problem one message naming the file and the field)::

    name: single_cylinder
    base: ../paper_fig4_cylinder.yaml     # any mission file, relative to this one
    encounters: 10000
    seed: 1                               # encounter i is drawn from (seed, i) alone
    encounter:                            # the geometry (sitl.sweep.encounter)
      geometry: {choice: [head_on, offset]}
      radius_m: {uniform: [5, 40]}
      detection_range_ratio: {uniform: [0.3, 3.0]}   # x the envelope's minimum
    parameters:                           # any mission field, by its dotted path
      vehicle.airspeed_m_s: {uniform: [10, 25]}
      guidance.eta_d_cylinder_deg: {uniform: [20, 40]}
      guidance.law: {choice: [sliding, lyapunov]}
    report:
      cells: [law, geometry]
      heatmap: [detection_range_ratio, vehicle.airspeed_m_s]

A distribution is a bare value (fixed), ``{uniform: [lo, hi]}``, ``{log_uniform: [lo,
hi]}``, ``{int_uniform: [lo, hi]}`` (both ends included) or ``{choice: [a, b, ...]}``.
Every distribution is drawn for every encounter, in a fixed order, from
``numpy.random.default_rng([seed, row_id])``: an encounter depends on the spec and its
own id only, so the same spec gives the same table however it is split or resumed.

The in-process simulator has no link: ``link.*`` fields are refused here (latency,
loss and the other link faults exist only over MAVLink, ``sitl fly``). The world,
the mission, the start and the sensor seed belong to the encounter and are refused too.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, get_args, get_origin

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

from companion import config as cfg

GEOMETRIES = ("head_on", "offset", "field", "wall")
"""head_on: one cylinder on the path; offset: one cylinder offset_ratio x R beside it;
field: field_count cylinders scattered ahead; wall: a straight wall crossing the path
at wall_angle_deg, its near end wall_end_m past the path (negative: short of it)."""

Scalar = float | int | str | bool


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Uniform(_Strict):
    uniform: tuple[float, float]

    def draw(self, rng: np.random.Generator):
        return float(rng.uniform(*self.uniform))

    def values(self) -> list:
        return list(self.uniform)

    @model_validator(mode="after")
    def _ordered(self):
        if self.uniform[0] > self.uniform[1]:
            raise ValueError(f"uniform: the low end {self.uniform[0]:g} is above the high end {self.uniform[1]:g}")
        return self


class LogUniform(_Strict):
    log_uniform: tuple[float, float]

    def draw(self, rng: np.random.Generator):
        lo, hi = self.log_uniform
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))

    def values(self) -> list:
        return list(self.log_uniform)

    @model_validator(mode="after")
    def _positive(self):
        lo, hi = self.log_uniform
        if not 0.0 < lo <= hi:
            raise ValueError(f"log_uniform: needs 0 < low <= high, got [{lo:g}, {hi:g}]")
        return self


class IntUniform(_Strict):
    int_uniform: tuple[int, int]

    def draw(self, rng: np.random.Generator):
        return int(rng.integers(self.int_uniform[0], self.int_uniform[1] + 1))

    def values(self) -> list:
        return list(self.int_uniform)

    @model_validator(mode="after")
    def _ordered(self):
        if self.int_uniform[0] > self.int_uniform[1]:
            raise ValueError(
                f"int_uniform: the low end {self.int_uniform[0]} is above the high end {self.int_uniform[1]}")
        return self


class Choice(_Strict):
    choice: list[Scalar] = Field(min_length=1)

    def draw(self, rng: np.random.Generator):
        return self.choice[int(rng.integers(len(self.choice)))]

    def values(self) -> list:
        return list(self.choice)


class Fixed(_Strict):
    value: Scalar

    def draw(self, rng: np.random.Generator):
        rng.random()  # one draw, so that fixing a parameter does not move the others
        return self.value

    def values(self) -> list:
        return [self.value]


_Kind = Uniform | LogUniform | IntUniform | Choice | Fixed
KINDS: dict[str, type[_Kind]] = {
    "uniform": Uniform, "log_uniform": LogUniform, "int_uniform": IntUniform, "choice": Choice, "value": Fixed}


def _as_distribution(value: object) -> object:
    """A bare value or a one-key mapping, as its distribution; one clear message if neither."""
    if isinstance(value, _Kind):
        return value
    if not isinstance(value, dict):
        value = {"value": value}
    if len(value) != 1 or next(iter(value)) not in KINDS:
        raise ValueError(f"not a distribution: {cfg._shown(value)}; expected a value, {{uniform: [lo, hi]}}, "
                         "{log_uniform: [lo, hi]}, {int_uniform: [lo, hi]} or {choice: [a, b, ...]}")
    try:
        return KINDS[next(iter(value))].model_validate(value)
    except ValidationError as err:
        e = err.errors(include_url=False)[0]
        got = f" (got {cfg._shown(e['input'])})" if "input" in e and not isinstance(e["input"], dict) else ""
        where = cfg._format_location(tuple(e["loc"]))
        raise ValueError(f"{where + ': ' if where else ''}{e['msg'].removeprefix('Value error, ')}{got}") from None


Distribution = Annotated[_Kind, BeforeValidator(_as_distribution)]


def _dist(default: object):
    return Field(default_factory=lambda: _as_distribution(default))


class Encounter(_Strict):
    """The encounter's geometry. The aircraft starts at home heading north and meets the
    obstacles after ``lead_s`` of straight flight beyond the detection range."""

    geometry: Distribution = _dist("head_on")
    radius_m: Distribution = _dist(20.0)
    offset_ratio: Distribution = _dist({"uniform": [-1.0, 1.0]})
    detection_range_ratio: Distribution | None = Field(
        None, description="Detection range as a multiple of the envelope's minimum for this encounter "
        "(companion.envelope); None: the base mission's sensor.detection_range_m (or a parameter)")
    field_count: Distribution = _dist(5)
    field_length_m: Distribution = _dist(300.0)
    field_width_m: Distribution = _dist(200.0)
    field_gap_m: Distribution = _dist(20.0)
    wall_angle_deg: Distribution = _dist(90.0)
    wall_end_m: Distribution = _dist(50.0)
    wall_length_m: Distribution = _dist(400.0)
    lead_s: float = Field(1.0, ge=0.0, le=60.0, description="Straight flight before the first detection, s")
    after_passed_s: float = Field(
        1.0, ge=0.0, le=60.0, description="Flight kept after the waypoint past the obstacles is passed, s")

    @model_validator(mode="after")
    def _ranges(self):
        checks = {
            "geometry": lambda v: v in GEOMETRIES,
            "radius_m": lambda v: _num(v) and 0.0 < v <= cfg.MAX_DISTANCE_M,
            "offset_ratio": lambda v: _num(v) and abs(v) <= 100.0,
            "detection_range_ratio": lambda v: _num(v) and 0.0 < v <= 100.0,
            "field_count": lambda v: isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 100,
            "field_length_m": lambda v: _num(v) and 0.0 <= v <= 10_000.0,
            "field_width_m": lambda v: _num(v) and 0.0 <= v <= 10_000.0,
            "field_gap_m": lambda v: _num(v) and 0.0 <= v <= 1000.0,
            "wall_angle_deg": lambda v: _num(v) and 10.0 <= v <= 170.0,
            "wall_end_m": lambda v: _num(v) and abs(v) <= 10_000.0,
            "wall_length_m": lambda v: _num(v) and 1.0 <= v <= 10_000.0,
        }
        limits = {
            "geometry": f"one of {', '.join(GEOMETRIES)}", "radius_m": "in (0, 100000] m",
            "offset_ratio": "in [-100, 100]", "detection_range_ratio": "in (0, 100]",
            "field_count": "an integer in [1, 100]", "field_length_m": "in [0, 10000] m",
            "field_width_m": "in [0, 10000] m", "field_gap_m": "in [0, 1000] m",
            "wall_angle_deg": "in [10, 170] deg (90: across the path)", "wall_end_m": "in [-10000, 10000] m",
            "wall_length_m": "in [1, 10000] m",
        }
        for name, ok in checks.items():
            dist = getattr(self, name)
            if dist is None:
                continue
            for v in dist.values():
                if not ok(v):
                    raise ValueError(f"encounter.{name}: {v!r} is not {limits[name]}")
        return self


def _num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class Report(_Strict):
    cells: list[str] = Field(
        default_factory=lambda: ["geometry", "law"],
        description="Columns whose combinations are the report's cells (success rate and 95 % CI each)")
    heatmap: tuple[str, str] = Field(
        ("detection_range_ratio", "vehicle.airspeed_m_s"),
        description="Two parameter columns for the success-rate heat map (numeric: binned)")
    bins: int = Field(8, ge=2, le=50, description="Bins per numeric axis in plots and cells")


OWNED = ("world", "mission", "vehicle.initial", "sensor.seed", "sim.after_mission_s")
"""Config fields the encounter sets itself (a parameter on them is refused)."""


class SweepSpec(_Strict):
    name: str = Field(min_length=1, max_length=200)
    base: Path = Field(description="The base mission file, relative to the sweep file")
    encounters: int = Field(gt=0, le=10_000_000)
    seed: int = Field(0, ge=0, le=2**32 - 1)
    timeout_s: float = Field(120.0, gt=0.0, le=86_400.0, description="Wall time one encounter may take, s")
    chunk_size: int = Field(25, ge=1, le=10_000, description="Encounters per Dask task and per part file")
    encounter: Encounter = Encounter()
    parameters: dict[str, Distribution] = {}
    report: Report = Report()

    @model_validator(mode="after")
    def _paths(self):
        for path in self.parameters:
            if path == "link" or path.startswith("link."):
                raise ValueError(
                    f"parameters.{path}: the in-process simulator has no link, so link latency, loss and the "
                    "other link faults cannot be swept here (they exist only over MAVLink: sitl fly --link-*)")
            for owned in OWNED:
                if path == owned or path.startswith(owned + "."):
                    raise ValueError(f"parameters.{path}: set by the encounter itself ({owned}); "
                                     "use the encounter: section")
            problem = _field_problem(path)
            if problem:
                raise ValueError(f"parameters.{path}: {problem}")
        if self.encounter.detection_range_ratio is not None and "sensor.detection_range_m" in self.parameters:
            raise ValueError("give either encounter.detection_range_ratio or parameters.sensor.detection_range_m, "
                             "not both")
        return self

    def columns(self) -> list[str]:
        """Names of the parameter columns, in draw order."""
        return ENCOUNTER_COLUMNS + list(self.parameters)


ENCOUNTER_COLUMNS = ["geometry", "radius_m", "offset_ratio", "field_count", "field_length_m", "field_width_m",
                     "field_gap_m", "wall_angle_deg", "wall_end_m", "wall_length_m", "detection_range_ratio"]


def _field_problem(path: str) -> str | None:
    """Why ``path`` is not a leaf field of the mission file (None if it is)."""
    model: type[BaseModel] = cfg.MissionConfig
    parts = path.split(".")
    for i, part in enumerate(parts):
        fields = model.model_fields
        if part not in fields:
            where = ".".join(parts[:i]) or "the mission file"
            return f"no field {part!r} in {where} (see companion/config.py)"
        ann = fields[part].annotation
        sub = _model_of(ann)
        if i < len(parts) - 1:
            if sub is None:
                return f"{'.'.join(parts[:i + 1])} is a value, not a section"
            model = sub
        elif sub is not None:
            return "is a section: name one of its fields"
    return None


def _model_of(annotation) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if get_origin(annotation) is Annotated:
        return _model_of(get_args(annotation)[0])
    return None


def parse_spec(data: object, path: Path) -> SweepSpec:
    if data is None:
        raise cfg.ConfigError(f"{path}: the file is empty")
    if not isinstance(data, dict):
        raise cfg.ConfigError(f"{path}: the top level must be a mapping, not {type(data).__name__}")
    try:
        return SweepSpec.model_validate(data)
    except ValidationError as err:
        raise cfg.ConfigError(cfg._format_validation(path, err)) from None


def load_spec(path: Path | str) -> tuple[SweepSpec, dict]:
    """The sweep file and its base mission's YAML data. Raises ConfigError: a bad sweep
    file, a base mission that does not load, or an encounter 0 that cannot be built."""
    from sitl.sweep import encounter  # the builder checks the spec against the base

    path = Path(path)
    spec = parse_spec(cfg.parse_yaml(path, cfg.read_text(path, "sweep file")), path)
    base_path = spec.base if spec.base.is_absolute() else path.parent / spec.base
    base = cfg.parse_yaml(base_path, cfg.read_text(base_path, "base mission file"))
    cfg.parse_config(base, base_path)  # the base must load on its own: a mapping, or ConfigError
    assert isinstance(base, dict)  # for mypy: parse_config refused anything else
    spec = spec.model_copy(update={"base": base_path.resolve()})
    try:
        encounter.build(spec, base, 0)
    except cfg.ConfigError as err:
        raise cfg.ConfigError(f"{path}: encounter 0 cannot be built: {err}") from None
    return spec, base

