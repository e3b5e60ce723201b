"""The simulated world: cylinders and walls, with clearance and collision from truth.

Every wall, straight, polyline or sinusoidal, is held as a polyline in the horizontal
plane (a sine wall sampled finely enough that the polyline is within a few cm of the
curve). Obstacles are vertical and stand on the ground; the aircraft flies at constant
altitude, so clearance and collision are 2-D, counted only against obstacles at least
as tall as the flight altitude (lower ones are flown over).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion import config as cfg


@dataclass(frozen=True)
class CylinderObstacle:
    index: int
    """Position in the config's obstacle list: the obstacle's identity in truth."""
    north_m: float
    east_m: float
    radius_m: float
    height_m: float


@dataclass(frozen=True, eq=False)
class WallObstacle:
    index: int
    """Position in the config's obstacle list."""
    points_ne_m: np.ndarray
    """(N, 2) float array of [north, east] vertices, N >= 2."""
    height_m: float


SINE_WALL_STEP_M = 0.5
"""Sampling step of a sine wall's polyline; chord error <= A (2 pi / lambda)^2 step^2 / 8."""


def sine_wall_points(wall: cfg.SineWall, step_m: float = SINE_WALL_STEP_M) -> np.ndarray:
    """start + s d + A sin(2 pi s / lambda) n for s in [0, length], n = d rotated +90 deg."""
    n = max(2, int(math.ceil(wall.length_m / step_m)) + 1)
    s = np.linspace(0.0, wall.length_m, n)
    d = np.array([math.cos(wall.direction_rad), math.sin(wall.direction_rad)])
    normal = np.array([-d[1], d[0]])
    offset = wall.amplitude_m * np.sin(2.0 * math.pi * s / wall.wavelength_m)
    return np.asarray(wall.start_ne_m, dtype=float) + s[:, None] * d + offset[:, None] * normal


@dataclass(frozen=True, eq=False)
class World:
    cylinders: tuple[CylinderObstacle, ...]
    walls: tuple[WallObstacle, ...]

    @classmethod
    def from_config(cls, world: cfg.World) -> "World":
        cylinders: list[CylinderObstacle] = []
        walls: list[WallObstacle] = []
        for i, ob in enumerate(world.obstacles):
            if isinstance(ob, cfg.Cylinder):
                cylinders.append(CylinderObstacle(i, ob.center_ne_m[0], ob.center_ne_m[1], ob.radius_m, ob.height_m))
            elif isinstance(ob, cfg.Wall):
                walls.append(WallObstacle(i, np.asarray(ob.points_ne_m, dtype=float), ob.height_m))
            else:
                walls.append(WallObstacle(i, sine_wall_points(ob), ob.height_m))
        return cls(tuple(cylinders), tuple(walls))
