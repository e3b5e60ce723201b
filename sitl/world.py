"""The simulated world: cylinders and walls, with clearance and collision from truth.

Every wall, straight, polyline or sinusoidal, is held as a polyline in the horizontal
plane (a sine wall sampled finely enough that the polyline is within a few cm of the
curve). Walls are zero-thickness vertical planes. Obstacles stand on the ground and the
aircraft flies at constant altitude, so clearance and collision are 2-D.

Obstacles lower than the flight altitude (``World.from_config(..., flight_altitude_m)``)
stay in the world, because the camera still renders them, but are flagged
``collidable=False``: they are flown over, so they never count for clearance or
collision and the geometric sensor does not report them. An obstacle exactly as tall as
the flight altitude is collidable.

Speed. The in-process simulation calls :meth:`World.clearance_m` and
:meth:`World.collided` at 100 Hz, so both are plain-float Python. Cylinders and the
segments of short walls are looped over directly. Each wall also carries a
:class:`Polyline`, a binary bounding-volume hierarchy over its segments whose nodes are
capsules (the chord between a run's first and last vertex, inflated by the largest
distance of the run's vertices from that chord). A capsule contains its whole run (each
segment lies in the convex hull of its end vertices), so ``dist(p, chord) - inflation``
is a lower bound on the distance from p to the run: a far wall is dismissed at the
root, and a query near a long sine wall opens only the few nodes near its nearest point.
The distance search starts not from the root but from a per-cell frontier (the leaves
that can hold the nearest point of any position in a 4 m grid cell), computed the first
time a cell is queried and cached. Results are exact (to rounding); the hierarchy and
the cache only prune. ``scripts/bench_geometry.py`` prints the timings.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from companion import config as cfg

_sqrt = math.sqrt
_floor = math.floor
_hypot = math.hypot
_isfinite = math.isfinite


@dataclass(frozen=True)
class CylinderObstacle:
    index: int
    """Position in the config's obstacle list: the obstacle's identity in truth."""
    north_m: float
    east_m: float
    radius_m: float
    height_m: float
    collidable: bool = True
    """False when the obstacle is lower than the flight altitude: rendered, but flown
    over, so never hit, never counted for clearance and not sensed."""

    def __post_init__(self) -> None:
        if not (_isfinite(self.north_m) and _isfinite(self.east_m)):
            raise ValueError(f"cylinder {self.index}: centre must be finite, got ({self.north_m}, {self.east_m})")
        if not (_isfinite(self.radius_m) and self.radius_m > 0.0):
            raise ValueError(f"cylinder {self.index}: radius_m must be finite and > 0, got {self.radius_m}")


Segment = tuple[float, float, float, float, float]
"""One wall segment, ``(a_n, a_e, d_n, d_e, inv_len2)``: from vertex k (a) to vertex
k + 1 (a + d), inv_len2 = 1 / |d|^2 (a wall has no zero-length segment). A plain tuple,
always unpacked whole by these names: the distance and crossing loops unpack one per
segment they examine, and a NamedTuple unpacks slower than a tuple (measured: warm
clearance about 5 % slower in ``scripts/bench_geometry.py``)."""


@dataclass(frozen=True, slots=True)
class CapsuleNode:
    """A node of a :class:`Polyline`'s hierarchy: the capsule about the chord of a run of
    vertices (module docstring). Slotted, because the searches read a few fields of many
    nodes (a slot read is as fast as a tuple index)."""

    a_n: float
    a_e: float
    """Start of the chord: vertex ``i0``."""
    d_n: float
    d_e: float
    """Chord from vertex ``i0`` to vertex ``i1``."""
    inv_len2: float
    """1 / |d|^2, 0 for a closed run whose chord has no length."""
    inflation_m: float
    """Largest distance of the run's vertices from the chord."""
    i0: int
    i1: int
    """The run is vertices i0..i1 (segments i0..i1-1)."""
    left: CapsuleNode | None
    right: CapsuleNode | None
    """The two halves of the run; both None for a leaf."""


_LEAF_SEGMENTS = 8
"""Segments per leaf of the hierarchy: small enough to prune, large enough to keep it shallow."""


def _build_node(north: np.ndarray, east: np.ndarray, i0: int, i1: int) -> CapsuleNode:
    an, ae = float(north[i0]), float(east[i0])
    dn, de = float(north[i1]) - an, float(east[i1]) - ae
    len2 = dn * dn + de * de
    inv = 1.0 / len2 if len2 > 0.0 else 0.0
    wn, we = north[i0 : i1 + 1] - an, east[i0 : i1 + 1] - ae
    t = np.clip((wn * dn + we * de) * inv, 0.0, 1.0)
    inflation = float(np.max(np.hypot(wn - t * dn, we - t * de)))
    if i1 - i0 <= _LEAF_SEGMENTS:
        return CapsuleNode(an, ae, dn, de, inv, inflation, i0, i1, None, None)
    mid = (i0 + i1) // 2
    return CapsuleNode(an, ae, dn, de, inv, inflation, i0, i1,
                       _build_node(north, east, i0, mid), _build_node(north, east, mid, i1))


FRONTIER_CELL_M = 4.0
"""Side of the grid cells for which a wall's distance search frontier is cached."""
FRONTIER_CACHE_CELLS = 200_000
"""Cells remembered per wall before the cache is cleared (bounds memory on long flights)."""


def capsule_gap_m(node: CapsuleNode, north_m: float, east_m: float) -> float:
    """Distance from the point to a node's chord (not yet minus its inflation)."""
    dn = node.d_n
    de = node.d_e
    wn = north_m - node.a_n
    we = east_m - node.a_e
    t = (wn * dn + we * de) * node.inv_len2
    if t < 0.0:
        t = 0.0
    elif t > 1.0:
        t = 1.0
    qn = wn - t * dn
    qe = we - t * de
    return _sqrt(qn * qn + qe * qe)


class Polyline:
    """A wall trace with its capsule hierarchy (module docstring): exact distance and
    step-crossing queries that examine only segments near the query.

    ``north``/``east`` are the vertices as Python float lists; ``segments[k]`` is the
    :data:`Segment` from vertex k to k+1.
    """

    __slots__ = ("north", "east", "segments", "root", "_frontiers")

    def __init__(self, points_ne_m: np.ndarray) -> None:
        north, east = points_ne_m[:, 0], points_ne_m[:, 1]
        self.north: list[float] = north.tolist()
        self.east: list[float] = east.tolist()
        self.segments: list[Segment] = []
        for k in range(len(self.north) - 1):
            an, ae = self.north[k], self.east[k]
            dn, de = self.north[k + 1] - an, self.east[k + 1] - ae
            self.segments.append((an, ae, dn, de, 1.0 / (dn * dn + de * de)))
        self.root = _build_node(north, east, 0, len(self.north) - 1)
        self._frontiers: dict[tuple[int, int], list[tuple[float, CapsuleNode]]] = {}

    def distance_below_m(self, north_m: float, east_m: float, upper_m: float = math.inf) -> float:
        """min(upper_m, distance from the point to the polyline).

        Branch and bound: a node is opened only if its capsule could hold a point nearer
        than the best found so far (or ``upper_m``), nearer child first. The search
        starts from the frontier of the point's grid cell (:meth:`_frontier`), not from
        the root.
        """
        key = (_floor(north_m / FRONTIER_CELL_M), _floor(east_m / FRONTIER_CELL_M))
        frontier = self._frontiers.get(key)
        if frontier is None:
            if len(self._frontiers) >= FRONTIER_CACHE_CELLS:
                self._frontiers.clear()
            frontier = self._frontiers[key] = self._frontier(key)
        return self._search(north_m, east_m, upper_m, frontier[:])

    def _frontier(self, key: tuple[int, int]) -> list[tuple[float, CapsuleNode]]:
        """The nodes from which to search for any point of one grid cell.

        With c the cell centre, h its half-diagonal and u the distance from c, every
        point p of the cell has a distance within [u - h, u + h], and a node's lower
        bound at p is within h of its bound at c. Nodes whose bound at c exceeds u + 2h
        can never hold the nearest point and are dropped; the others are opened down to
        their leaves. Those leaves, each with ``bound at c - h`` (a lower bound for the
        whole cell), are the frontier, nearest last (popped first).
        """
        h = FRONTIER_CELL_M * math.sqrt(0.5)
        cn, ce = (key[0] + 0.5) * FRONTIER_CELL_M, (key[1] + 0.5) * FRONTIER_CELL_M
        root = self.root
        u = self._search(cn, ce, math.inf, [(capsule_gap_m(root, cn, ce) - root.inflation_m, root)])
        frontier = []
        stack = [root]
        while stack:
            node = stack.pop()
            bound = capsule_gap_m(node, cn, ce) - node.inflation_m
            if bound - h > u + h:
                continue
            if node.left is not None and node.right is not None:
                stack.append(node.left)
                stack.append(node.right)
                continue
            frontier.append((bound - h, node))
        frontier.sort(key=lambda entry: -entry[0])
        return frontier

    def _search(self, north_m: float, east_m: float, upper_m: float,
                stack: list[tuple[float, CapsuleNode]]) -> float:
        """Branch and bound from ``stack`` of (lower bound, node), nearest last."""
        best = upper_m
        segments = self.segments
        while stack:
            bound, node = stack.pop()
            if bound >= best:
                continue
            left = node.left
            right = node.right
            if left is None or right is None:
                if capsule_gap_m(node, north_m, east_m) - node.inflation_m >= best:
                    continue  # (a frontier leaf comes with the cell's bound only)
                best_sq = best * best
                for k in range(node.i0, node.i1):
                    # capsule_gap_m inlined, squared: this loop is the clearance hot path
                    an, ae, dn, de, inv = segments[k]
                    wn = north_m - an
                    we = east_m - ae
                    t = (wn * dn + we * de) * inv
                    if t < 0.0:
                        t = 0.0
                    elif t > 1.0:
                        t = 1.0
                    qn = wn - t * dn
                    qe = we - t * de
                    q = qn * qn + qe * qe
                    if q < best_sq:
                        best_sq = q
                best = _sqrt(best_sq) if best_sq < best * best else best
                continue
            bl = capsule_gap_m(left, north_m, east_m) - left.inflation_m
            br = capsule_gap_m(right, north_m, east_m) - right.inflation_m
            if bl <= br:
                if br < best:
                    stack.append((br, right))
                if bl < best:
                    stack.append((bl, left))
            else:
                if bl < best:
                    stack.append((bl, left))
                if br < best:
                    stack.append((br, right))
        return best

    def crossed_by_step(self, n0: float, e0: float, n1: float, e1: float) -> bool:
        """True if the segment (n0, e0)->(n1, e1) crosses or touches the polyline."""
        sn = n1 - n0
        se = e1 - e0
        step_m = _sqrt(sn * sn + se * se)
        segments = self.segments
        stack = [self.root]
        while stack:
            node = stack.pop()
            if capsule_gap_m(node, n0, e0) - node.inflation_m > step_m:
                continue  # every point of the step is nearer p0 than this run is
            if node.left is not None and node.right is not None:
                stack.append(node.right)
                stack.append(node.left)
                continue
            for k in range(node.i0, node.i1):
                an, ae, dn, de, inv = segments[k]
                # Orientation of the wall segment's ends about the step line, and of
                # the step's ends about the wall segment's line: opposite signs (or a
                # zero) on both sides means the two segments meet.
                o1 = sn * (ae - e0) - se * (an - n0)
                o2 = sn * (ae + de - e0) - se * (an + dn - n0)
                if o1 * o2 > 0.0:
                    continue
                o3 = dn * (e0 - ae) - de * (n0 - an)
                o4 = dn * (e1 - ae) - de * (n1 - an)
                if o3 * o4 > 0.0:
                    continue
                if o1 != 0.0 or o2 != 0.0:
                    return True
                # Collinear (or a zero-length step on the wall's line): do the
                # parameter ranges along the wall segment overlap?
                t0 = ((n0 - an) * dn + (e0 - ae) * de) * inv
                t1 = ((n1 - an) * dn + (e1 - ae) * de) * inv
                if max(t0, t1) >= 0.0 and min(t0, t1) <= 1.0:
                    return True
        return False


@dataclass(frozen=True, eq=False)
class WallObstacle:
    index: int
    """Position in the config's obstacle list."""
    points_ne_m: np.ndarray
    """(N, 2) float array of [north, east] vertices, N >= 2 (stored read-only)."""
    height_m: float
    collidable: bool = True
    """As :attr:`CylinderObstacle.collidable`."""
    polyline: Polyline = field(init=False, repr=False)
    """The trace with its search hierarchy, built from ``points_ne_m``."""

    def __post_init__(self) -> None:
        pts = np.array(self.points_ne_m, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(
                f"wall {self.index}: points_ne_m must be an (N, 2) array with N >= 2, got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError(f"wall {self.index}: points_ne_m must be finite")
        seg_len = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(seg_len == 0.0):
            k = int(np.argmax(seg_len == 0.0))
            raise ValueError(f"wall {self.index}: points {k} and {k + 1} are the same point")
        pts.setflags(write=False)
        object.__setattr__(self, "points_ne_m", pts)
        object.__setattr__(self, "polyline", Polyline(pts))


SINE_WALL_CHORD_ERROR_M = 0.0025
"""Largest gap between a sine wall and its polyline. The chord error of a step h on a
curve of curvature kappa is kappa h^2 / 8, and a sine wall's largest curvature is
A (2 pi / lambda)^2, so h = sqrt(8 e / kappa_max) (capped at 5 m)."""


def sine_wall_step_m(wall: cfg.SineWall) -> float:
    kappa = 1.0 / wall.min_curvature_radius_m  # 0 for a straight wall
    return 5.0 if kappa == 0.0 else min(5.0, math.sqrt(8.0 * SINE_WALL_CHORD_ERROR_M / kappa))


def sine_wall_points(wall: cfg.SineWall) -> np.ndarray:
    """start + s d + A sin(2 pi s / lambda) n for s in [0, length], n = d rotated +90 deg."""
    step_m = sine_wall_step_m(wall)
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
    _cylinders_fast: tuple[tuple[float, float, float, float], ...] = field(init=False, repr=False)
    """(north, east, R, R^2) of each collidable cylinder."""
    _polylines: tuple[Polyline, ...] = field(init=False, repr=False)
    """The polyline of each collidable wall."""

    def __post_init__(self) -> None:
        fast = tuple((c.north_m, c.east_m, c.radius_m, c.radius_m**2) for c in self.cylinders if c.collidable)
        object.__setattr__(self, "_cylinders_fast", fast)
        object.__setattr__(self, "_polylines", tuple(w.polyline for w in self.walls if w.collidable))

    @classmethod
    def from_config(cls, world: cfg.World, flight_altitude_m: float | None = None) -> World:
        """Build the world; obstacles lower than ``flight_altitude_m`` are kept but not
        collidable (module docstring). None: every obstacle is collidable."""
        if flight_altitude_m is not None:
            if isinstance(flight_altitude_m, bool) or not isinstance(flight_altitude_m, (int, float)):
                raise ValueError(f"flight_altitude_m must be a number of metres or None, got {flight_altitude_m!r}")
            if not (_isfinite(flight_altitude_m) and flight_altitude_m >= 0.0):
                raise ValueError(f"flight_altitude_m must be finite and >= 0, got {flight_altitude_m}")

        def collidable(height_m: float) -> bool:
            return flight_altitude_m is None or height_m >= flight_altitude_m

        cylinders: list[CylinderObstacle] = []
        walls: list[WallObstacle] = []
        for i, ob in enumerate(world.obstacles):
            if isinstance(ob, cfg.Cylinder):
                cylinders.append(
                    CylinderObstacle(i, ob.center_ne_m[0], ob.center_ne_m[1], ob.radius_m, ob.height_m,
                                     collidable(ob.height_m))
                )
            elif isinstance(ob, cfg.Wall):
                points = np.asarray(ob.points_ne_m, dtype=float)
                walls.append(WallObstacle(i, points, ob.height_m, collidable(ob.height_m)))
            else:
                walls.append(WallObstacle(i, sine_wall_points(ob), ob.height_m, collidable(ob.height_m)))
        return cls(tuple(cylinders), tuple(walls))

    def clearance_m(self, north_m: float, east_m: float) -> float:
        """Smallest horizontal distance from the point to a collidable obstacle's surface.

        Cylinder: distance to the centre minus the radius (negative inside). Wall:
        distance to the polyline (zero-thickness planes, never negative). ``math.inf``
        with no collidable obstacle. Raises ValueError for a non-finite point.
        """
        if not (_isfinite(north_m) and _isfinite(east_m)):
            raise ValueError(f"clearance_m: position must be finite, got ({north_m}, {east_m})")
        best = math.inf
        for cn, ce, r, _ in self._cylinders_fast:
            d = _hypot(north_m - cn, east_m - ce) - r
            if d < best:
                best = d
        if best <= 0.0:
            return best  # inside a cylinder: no wall distance can be smaller
        for poly in self._polylines:
            best = poly.distance_below_m(north_m, east_m, best)
        return best

    def collided(self, p0_ne: Sequence[float], p1_ne: Sequence[float]) -> bool:
        """True if the straight step p0 -> p1 ([north, east], m) enters or touches a
        collidable cylinder, or crosses or touches a collidable wall segment.

        Testing the whole step, not its end points, means a thin wall cannot be jumped
        through between two samples. A zero-length step tests the point. Raises
        ValueError for a non-finite point.
        """
        n0, e0 = p0_ne
        n1, e1 = p1_ne
        if not (_isfinite(n0) and _isfinite(e0) and _isfinite(n1) and _isfinite(e1)):
            raise ValueError(f"collided: step end points must be finite, got {tuple(p0_ne)} -> {tuple(p1_ne)}")
        sn = n1 - n0
        se = e1 - e0
        len2 = sn * sn + se * se
        inv = 1.0 / len2 if len2 > 0.0 else 0.0
        for cn, ce, _, r2 in self._cylinders_fast:
            # the point-to-segment projection inlined (as in Polyline.distance_below_m):
            # this loop runs every simulation step
            wn = cn - n0
            we = ce - e0
            t = (wn * sn + we * se) * inv
            if t < 0.0:
                t = 0.0
            elif t > 1.0:
                t = 1.0
            qn = wn - t * sn
            qe = we - t * se
            if qn * qn + qe * qe <= r2:
                return True
        for poly in self._polylines:
            if poly.crossed_by_step(n0, e0, n1, e1):
                return True
        return False

    def bounds_ne_m(self) -> tuple[float, float, float, float]:
        """(n_min, n_max, e_min, e_max) enclosing every obstacle, collidable or not
        (for plots and rendering). An empty world gives the empty box
        (inf, -inf, inf, -inf), the identity of a union with other bounds."""
        n_min = e_min = math.inf
        n_max = e_max = -math.inf
        for c in self.cylinders:
            n_min = min(n_min, c.north_m - c.radius_m)
            n_max = max(n_max, c.north_m + c.radius_m)
            e_min = min(e_min, c.east_m - c.radius_m)
            e_max = max(e_max, c.east_m + c.radius_m)
        for w in self.walls:
            lo = w.points_ne_m.min(axis=0)
            hi = w.points_ne_m.max(axis=0)
            n_min, e_min = min(n_min, float(lo[0])), min(e_min, float(lo[1]))
            n_max, e_max = max(n_max, float(hi[0])), max(e_max, float(hi[1]))
        return n_min, n_max, e_min, e_max
