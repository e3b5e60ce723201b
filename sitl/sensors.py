"""Geometric bearing sensor: the ideal camera of the paper's own simulations.

Bearings come from truth plus Gaussian noise, limited by the field of view and the
detection range, in the conventions of :mod:`companion.messages`: horizontal, from the
nose, positive right, eta = wrap_pi(atan2(dE, dN) - psi). What is seen (only collidable
obstacles: lower ones are flown over, see :mod:`sitl.world`):

Cylinder (centre at range rho, bearing eta, radius R), eqs (4)-(5): visible iff its
nearest surface point is within the detection range (rho - R <= r_det) and its
silhouette [eta - asin(R/rho), eta + asin(R/rho)] overlaps the field of view
|eta| <= eta_bar. Both edge ranges are the tangent range sqrt(rho^2 - R^2), also for an
edge clipped to the FOV border. With the aircraft inside the cylinder nothing is
reported: it has collided (``World.collided`` says so).

Wall (a polyline): the polyline is cut into *pieces*, the maximal connected runs of it
inside the closed detection disc of radius r_det about the aircraft. A piece ends at a
circle crossing (range r_det: the paper's virtual obstacle, which slides along the wall
with the MAV, DESIGN.md) or at a real wall end (range < r_det). Walking a piece, its
bearing is unwrapped continuously; its angular extent is [min, max] of that bearing.
Where the extent overlaps the FOV (modulo 2 pi) it is clipped to the FOV border, with
the ``*_clipped`` flag on a clipped edge. Choices where the brief is silent:

* Several pieces (or a piece wrapping round into the FOV more than once): the one whose
  clipped extent is nearest the nose (containing it, else the smaller |edge|) is reported.
* The edges are the extreme bearings of the piece (for a straight wall its two ends; for
  a curved one an extreme may be a silhouette point inside). ``left_range_m`` /
  ``right_range_m`` are the true ranges of the piece's two *ends*, the left one being the
  end of smaller unwrapped bearing, clipped or not (as a cylinder's clipped edge keeps
  its tangent range).
* ``left_real_end`` / ``right_real_end``: the edge is the piece's end and that end lies
  inside the disc (range < r_det): the polyline's own end, a fixed point, not the virtual
  obstacle on the circle. Decided on truth; never on a clipped edge. A convex corner's
  vertex (a silhouette point inside a piece) is not flagged.
* ``wall_relative_heading_rad`` = psi - psi_w, psi_w the direction of the segment at the
  piece's end nearer the nose (smaller |true bearing|), taken mod pi into (-pi/2, pi/2].

No occlusion is modelled: an obstacle behind another is still reported, as in the
paper's simulations (the rendered camera sees occlusion, this sensor does not).

Noise: independent N(0, sigma^2) on each edge bearing that is not clipped (the image
border is known exactly) and on the wall relative heading; an edge pushed past the FOV
border by noise is clipped and flagged; if noise crosses the two edges they are both
set to their mean, so ``left <= right`` always. Visibility is decided on truth.
Dropouts: a frame is lost with ``dropout_probability``. Dropouts and noise come from two
``numpy.random.Generator`` streams spawned from ``SeedSequence(sensor.seed)``, so the
dropout pattern depends only on the seed and the call count, not on the scene.

Speed: plain floats; a long wall is searched through its capsule hierarchy
(:class:`sitl.world.Polyline`): runs wholly outside the disc are skipped, runs wholly
inside it with the aircraft outside their capsule are stepped over in one go (their
bearing sweep is < pi, so the unwrap is exact from their end vertices), and are opened
later only if their bearing bound could move an extreme that lands inside the FOV.
The top of each wall's hierarchy is pre-cut once per 4 m cell of aircraft position
(:func:`_cut`) and cached, so a frame starts from the few nodes near the disc's edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion import config as cfg
from companion.guidance import cylinder_edge, wrap_half_pi, wrap_pi
from companion.messages import Measurement, ObstacleKind, ObstacleObservation
from sitl.dynamics import AircraftState
from sitl.world import CapsuleNode, Polyline, World, capsule_gap_m

_TWO_PI = 2.0 * math.pi
_PI = math.pi
_atan2 = math.atan2
_asin = math.asin
_hypot = math.hypot
_sqrt = math.sqrt
_ceil = math.ceil
_floor = math.floor
_isfinite = math.isfinite

_REAL_END_TOLERANCE = 1e-6
"""A piece's end nearer than r_det (1 - this) is a real wall end; one on the circle (a
crossing, computed to ~1e-12 relative) is the virtual obstacle."""
_NOISE_BATCH = 4096
"""Standard normals drawn from the generator at a time (one numpy call, not one per edge)."""


@dataclass(frozen=True, slots=True)
class _SensedCylinder:
    """A collidable cylinder as the sensor holds it."""

    obstacle_index: int
    north_m: float
    east_m: float
    radius_m: float


@dataclass(frozen=True, slots=True)
class _SensedWall:
    """A collidable wall as the sensor holds it, with its cache of cuts (:func:`_cut`)."""

    obstacle_index: int
    polyline: Polyline
    cuts: dict[tuple[int, int], tuple[CapsuleNode, ...]]
    """Cell (north, east index) -> the pre-cut hierarchy for aircraft positions in it."""


@dataclass(slots=True)
class _Piece:
    """A maximal run of a wall inside the detection disc. Bearings are world bearings
    atan2(dE, dN), unwrapped along the piece."""

    lo_rad: float
    hi_rad: float
    """Extent: smallest and largest unwrapped bearing along the piece."""
    start_u_rad: float
    start_range_m: float
    start_segment: int
    """Unwrapped bearing and range of the piece's start, and the segment it lies on."""
    end_u_rad: float
    end_range_m: float
    end_segment: int
    """The same for the piece's end."""


_Deferred = tuple[CapsuleNode, float, float, float, float, float, float, float, float]
"""A run stepped over whole (module docstring), to be opened by :meth:`_PieceExtent._refine`
if its bearing bound could move an extreme in the FOV: (node, u0, raw0, rho0, u1, raw1,
rho1, lo_bound, hi_bound), the unwrapped bearing, the bearing as atan2 gives it and the
range of the run's first vertex, the same for its last vertex, and bounds on the
unwrapped bearing of any point of the run. A plain tuple, built in the hot loop and
unpacked whole in one place: a record costs about four times as much to build, which
made ``measure`` 10 % slower on the sine-wall scenes of ``scripts/bench_geometry.py``."""


class _PieceExtent:
    """The pieces of one polyline as :func:`_walk_wall` finds them: the open piece's
    unwrapped bearing and extent as the walk moves along it, the runs it stepped over,
    opened when the piece closes if they could move an extreme in the FOV, and the closed
    pieces (module docstring)."""

    __slots__ = ("poly", "mn", "me", "psi", "fov", "pieces", "in_piece", "raw", "u", "lo", "hi", "start", "deferred")

    def __init__(self, poly: Polyline, mn: float, me: float, psi: float, fov: float) -> None:
        self.poly, self.mn, self.me, self.psi, self.fov = poly, mn, me, psi, fov
        self.pieces: list[_Piece] = []
        self.in_piece = False
        self.raw = self.u = self.lo = self.hi = 0.0
        self.start: tuple[float, float, int] = (0.0, 0.0, 0)
        """(unwrapped bearing, range, segment) of the open piece's start."""
        self.deferred: list[_Deferred] = []

    def begin(self, pn: float, pe: float, seg: int) -> None:
        raw = _atan2(pe, pn)
        self.raw = self.u = self.lo = self.hi = raw
        self.start = (raw, _hypot(pn, pe), seg)
        self.deferred = []
        self.in_piece = True

    def extend(self, pn: float, pe: float) -> None:
        """Walk on to the point (relative to the aircraft) along a sweep shorter than pi."""
        raw = _atan2(pe, pn)
        d = raw - self.raw
        if d > _PI:
            d -= _TWO_PI
        elif d < -_PI:
            d += _TWO_PI
        u = self.u + d
        if u < self.lo:
            self.lo = u
        elif u > self.hi:
            self.hi = u
        self.raw = raw
        self.u = u

    def end(self, pn: float, pe: float, seg: int) -> None:
        """Close the piece at the point already walked to."""
        self._refine()
        s_u, s_rho, s_seg = self.start
        self.pieces.append(_Piece(self.lo, self.hi, s_u, s_rho, s_seg, self.u, _hypot(pn, pe), seg))
        self.in_piece = False

    def _hits_fov(self, a: float, b: float) -> bool:
        """Does the world-bearing interval [a, b] meet the FOV modulo 2 pi?"""
        fov = self.fov
        k = _ceil((a - self.psi - fov) / _TWO_PI)
        return _TWO_PI * k - fov <= b - self.psi

    def _refine(self) -> None:
        """Open stepped-over runs whose bearing bound could move lo or hi within the FOV."""
        north, east, mn, me = self.poly.north, self.poly.east, self.mn, self.me
        stack = self.deferred
        while stack:
            node, u0, raw0, rho0, u1, raw1, rho1, blo, bhi = stack.pop()
            if not ((blo < self.lo and self._hits_fov(blo, self.lo))
                    or (bhi > self.hi and self._hits_fov(self.hi, bhi))):
                continue
            left, right = node.left, node.right
            if left is None or right is None:
                for i in range(node.i0 + 1, node.i1):
                    d = _atan2(east[i] - me, north[i] - mn) - raw0
                    if d > _PI:
                        d -= _TWO_PI
                    elif d < -_PI:
                        d += _TWO_PI
                    u = u0 + d
                    if u < self.lo:
                        self.lo = u
                    elif u > self.hi:
                        self.hi = u
                continue
            im = left.i1
            pn, pe = north[im] - mn, east[im] - me
            raw_m = _atan2(pe, pn)
            d = raw_m - raw0
            if d > _PI:
                d -= _TWO_PI
            elif d < -_PI:
                d += _TWO_PI
            u_m = u0 + d
            rho_m = _hypot(pn, pe)
            if u_m < self.lo:
                self.lo = u_m
            elif u_m > self.hi:
                self.hi = u_m
            for child, ua, rawa, rhoa, ub, rawb, rhob in (
                (left, u0, raw0, rho0, u_m, raw_m, rho_m),
                (right, u_m, raw_m, rho_m, u1, raw1, rho1),
            ):
                inflation = child.inflation_m
                if inflation == 0.0:
                    continue  # a straight run: its extreme bearings are its ends, known
                if capsule_gap_m(child, mn, me) > inflation:
                    aa, ab = _asin(inflation / rhoa), _asin(inflation / rhob)
                    clo, chi = min(ua - aa, ub - ab), max(ua + aa, ub + ab)
                else:
                    clo, chi = blo, bhi  # aircraft inside the child's capsule: keep the parent's bound
                stack.append((child, ua, rawa, rhoa, ub, rawb, rhob, clo, chi))


def _walk_wall(piece: _PieceExtent, cut: tuple[CapsuleNode, ...], r_det: float) -> list[_Piece]:
    """Cut ``piece.poly`` into :class:`_Piece` s inside the detection disc (module
    docstring): descend its capsule hierarchy from ``cut`` (see :func:`_cut`) in polyline
    order and find where it enters and leaves the disc; ``piece`` keeps the bearings along
    each piece. (A function, not a second object per wall per frame: that cost 4 % on
    the scenes of straight walls in ``scripts/bench_geometry.py``.)"""
    poly, mn, me = piece.poly, piece.mn, piece.me
    north, east, segments = poly.north, poly.east, poly.segments
    r2 = r_det * r_det
    pn, pe = north[0] - mn, east[0] - me
    if _hypot(pn, pe) <= r_det:
        piece.begin(pn, pe, 0)  # a real wall end inside the disc
    stack = list(reversed(cut))
    while stack:
        node = stack.pop()
        inflation = node.inflation_m
        dn = node.d_n
        de = node.d_e
        wn = mn - node.a_n
        we = me - node.a_e
        t = (wn * dn + we * de) * node.inv_len2
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        qn = wn - t * dn
        qe = we - t * de
        gap = _sqrt(qn * qn + qe * qe)  # distance to the chord
        if not piece.in_piece:
            if gap - inflation > r_det:
                continue  # wholly outside the disc
        elif gap > inflation:
            rho_a = _hypot(wn, we)
            bn, be = north[node.i1] - mn, east[node.i1] - me
            rho_b = _hypot(bn, be)
            if (rho_a if rho_a > rho_b else rho_b) + inflation <= r_det:
                # Wholly inside, aircraft outside the capsule: step over the run.
                u0, raw0 = piece.u, piece.raw
                piece.extend(bn, be)
                if inflation > 0.0:
                    aa, ab = _asin(inflation / rho_a), _asin(inflation / rho_b)
                    u1 = piece.u
                    blo = u0 - aa if u0 - aa < u1 - ab else u1 - ab
                    bhi = u0 + aa if u0 + aa > u1 + ab else u1 + ab
                    if blo < piece.lo or bhi > piece.hi:
                        piece.deferred.append((node, u0, raw0, rho_a, u1, piece.raw, rho_b, blo, bhi))
                continue
        if node.left is not None and node.right is not None:
            stack.append(node.right)
            stack.append(node.left)
            continue
        for k in range(node.i0, node.i1):
            # Segment k against the circle |a + t d - M| = r_det, t in [0, 1].
            an, ae, dn, de, inv = segments[k]
            fn = an - mn
            fe = ae - me
            b = fn * dn + fe * de
            c = fn * fn + fe * fe - r2
            if piece.in_piece:
                bn, be = fn + dn, fe + de
                if bn * bn + be * be <= r2:
                    piece.extend(bn, be)  # still inside at the segment's end
                    continue
                a = dn * dn + de * de
                disc = b * b - a * c
                t = (-b + _sqrt(disc)) / a if disc > 0.0 else 0.0
                t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                pn, pe = fn + t * dn, fe + t * de
                piece.extend(pn, pe)
                piece.end(pn, pe, k)  # leaves through the circle
                continue
            if b >= 0.0 and c > 0.0:
                continue  # starts outside and moves away: cannot enter
            a = dn * dn + de * de
            disc = b * b - a * c
            if disc < 0.0:
                continue
            sq = _sqrt(disc)
            t1 = (-b - sq) / a
            t2 = (-b + sq) / a
            if t1 > 1.0 or t2 < 0.0:
                continue
            t = t1 if t1 > 0.0 else 0.0
            piece.begin(fn + t * dn, fe + t * de, k)  # enters through the circle
            if t2 >= 1.0:
                piece.extend(fn + dn, fe + de)
            else:
                pn, pe = fn + t2 * dn, fe + t2 * de
                piece.extend(pn, pe)
                piece.end(pn, pe, k)
    if piece.in_piece:
        piece.end(north[-1] - mn, east[-1] - me, len(segments) - 1)  # a real wall end
    return piece.pieces


_CUT_CELL_M = 4.0
"""Side of the square cells for which a wall's hierarchy is pre-cut (:func:`_cut`)."""
_CUT_CACHE_CELLS = 200_000
"""Cells remembered per wall before the cache is cleared (bounds memory on long flights)."""


def _cut(poly: Polyline, cell_n: int, cell_e: int, r_det: float) -> tuple[CapsuleNode, ...]:
    """The hierarchy pre-classified for every aircraft position in one cell.

    Descends from the root, in polyline order, dropping nodes that are outside the
    detection disc for every position in the cell, keeping whole the nodes that are
    inside it (aircraft outside their capsule) for every position, and descending the
    rest down to leaves. The walk from this cut does exactly what the walk from the
    root would, minus the top of the tree (the disc moves by at most the cell's
    half-diagonal ``h``, so each test is the point test with ``h`` of margin).
    """
    north, east = poly.north, poly.east
    cn, ce = (cell_n + 0.5) * _CUT_CELL_M, (cell_e + 0.5) * _CUT_CELL_M
    h = _CUT_CELL_M * math.sqrt(0.5)
    out = []
    stack = [poly.root]
    while stack:
        node = stack.pop()
        gap = capsule_gap_m(node, cn, ce)
        inflation = node.inflation_m
        if gap - inflation - h > r_det:
            continue
        if gap - h > inflation:
            rho_a = _hypot(north[node.i0] - cn, east[node.i0] - ce)
            rho_b = _hypot(north[node.i1] - cn, east[node.i1] - ce)
            if max(rho_a, rho_b) + h + inflation <= r_det:
                out.append(node)
                continue
        if node.left is None or node.right is None:
            out.append(node)
            continue
        stack.append(node.right)
        stack.append(node.left)
    return tuple(out)


class GeometricSensor:
    """Bearings of the obstacles in view, from truth + noise (module docstring)."""

    def __init__(self, sensor: cfg.Sensor, world: World) -> None:
        if not isinstance(sensor, cfg.Sensor):
            raise TypeError(f"GeometricSensor: sensor must be a companion.config.Sensor, got {type(sensor).__name__}")
        if not isinstance(world, World):
            raise TypeError(f"GeometricSensor: world must be a sitl.world.World, got {type(world).__name__}")
        self._fov_half = sensor.fov_half_rad
        self._r_det = sensor.detection_range_m
        self._sigma = sensor.bearing_noise_rad
        self._p_drop = sensor.dropout_probability
        dropout_seed, noise_seed = np.random.SeedSequence(sensor.seed).spawn(2)
        self._dropout_rng = np.random.default_rng(dropout_seed)
        self._noise_rng = np.random.default_rng(noise_seed)
        self._normals: list[float] = []
        obstacles: list[_SensedCylinder | _SensedWall] = [
            _SensedCylinder(c.index, c.north_m, c.east_m, c.radius_m) for c in world.cylinders if c.collidable]
        obstacles += [_SensedWall(w.index, w.polyline, {}) for w in world.walls if w.collidable]
        self._obstacles = tuple(sorted(obstacles, key=lambda ob: ob.obstacle_index))

    def measure(self, time_s: float, state: AircraftState) -> Measurement | None:
        """What the sensor reports at ``time_s`` from ``state``; None for a dropped frame.

        Observations are in obstacle-index order. Raises ValueError for a non-finite
        time or state.
        """
        mn, me, psi = state.north_m, state.east_m, state.heading_rad
        if not (_isfinite(time_s) and _isfinite(mn) and _isfinite(me) and _isfinite(psi)):
            raise ValueError(f"measure: time and aircraft state must be finite, got t={time_s}, state={state}")
        if self._p_drop > 0.0 and self._dropout_rng.random() < self._p_drop:
            return None
        seen = []
        for ob in self._obstacles:
            if isinstance(ob, _SensedCylinder):
                o = self._see_cylinder(ob, mn, me, psi)
            else:
                o = self._see_wall(ob, mn, me, psi)
            if o is not None:
                seen.append(o)
        return Measurement(time_s, tuple(seen))

    def _see_cylinder(self, ob: _SensedCylinder, mn: float, me: float, psi: float) -> ObstacleObservation | None:
        radius = ob.radius_m
        dn, de = ob.north_m - mn, ob.east_m - me
        rho = _hypot(dn, de)
        if rho <= radius or rho - radius > self._r_det:
            return None
        eta = wrap_pi(_atan2(de, dn) - psi)
        left, tangent_m = cylinder_edge(rho, eta, radius, 1)  # eqs (4)-(5), both tangents
        right, _ = cylinder_edge(rho, eta, radius, -1)
        fov = self._fov_half
        if left > fov or right < -fov:
            return None
        return self._observation(ob.obstacle_index, ObstacleKind.CYLINDER, left, right, tangent_m, tangent_m, None)

    def _see_wall(self, ob: _SensedWall, mn: float, me: float, psi: float) -> ObstacleObservation | None:
        poly, cuts = ob.polyline, ob.cuts
        fov = self._fov_half
        key = (_floor(mn / _CUT_CELL_M), _floor(me / _CUT_CELL_M))
        cut = cuts.get(key)
        if cut is None:
            if len(cuts) >= _CUT_CACHE_CELLS:
                cuts.clear()
            cut = cuts[key] = _cut(poly, key[0], key[1], self._r_det)
        best = None
        best_nose = math.inf
        for piece in _walk_wall(_PieceExtent(poly, mn, me, psi, fov), cut, self._r_det):
            lo, hi = piece.lo_rad - psi, piece.hi_rad - psi
            for k in range(_ceil((lo - fov) / _TWO_PI), _floor((hi + fov) / _TWO_PI) + 1):
                off = _TWO_PI * k
                left = lo - off if lo - off > -fov else -fov
                right = hi - off if hi - off < fov else fov
                nose = 0.0 if left <= 0.0 <= right else min(abs(left), abs(right))
                if nose < best_nose:
                    best_nose, best = nose, (piece, off, left, right)
        if best is None:
            return None
        p, off, left, right = best
        start_first = p.start_u_rad <= p.end_u_rad
        left_range, right_range = (
            (p.start_range_m, p.end_range_m) if start_first else (p.end_range_m, p.start_range_m))
        left_u, right_u = (p.start_u_rad, p.end_u_rad) if start_first else (p.end_u_rad, p.start_u_rad)
        start_nearer = abs(p.start_u_rad - psi - off) <= abs(p.end_u_rad - psi - off)
        _, _, seg_dn, seg_de, _ = poly.segments[p.start_segment if start_nearer else p.end_segment]
        rel = wrap_half_pi(psi - _atan2(seg_de, seg_dn))
        # An edge is the wall's real end when it is the piece's end (not a silhouette point
        # inside it) and that end lies inside the disc rather than on its circle.
        real = self._r_det * (1.0 - _REAL_END_TOLERANCE)
        return self._observation(ob.obstacle_index, ObstacleKind.WALL, p.lo_rad - psi - off, p.hi_rad - psi - off,
                                 left_range, right_range, rel,
                                 p.lo_rad >= left_u and left_range < real, p.hi_rad <= right_u and right_range < real)

    def _normal(self) -> float:
        if not self._normals:
            self._normals = self._noise_rng.standard_normal(_NOISE_BATCH).tolist()
        return self._normals.pop()

    def _observation(
        self, track_id: int, kind: ObstacleKind, left: float, right: float,
        left_range_m: float, right_range_m: float, rel_heading: float | None,
        left_real_end: bool = False, right_real_end: bool = False,
    ) -> ObstacleObservation:
        """Clip true edges to the FOV, add noise to the unclipped ones, keep left <= right.
        A clipped edge is the image border, never a real end."""
        fov = self._fov_half
        left_clipped = left < -fov
        right_clipped = right > fov
        if left_clipped:
            left = -fov
        if right_clipped:
            right = fov
        sigma = self._sigma
        if sigma > 0.0:
            if not left_clipped:
                left += sigma * self._normal()
            if not right_clipped:
                right += sigma * self._normal()
            if rel_heading is not None:
                rel_heading = wrap_half_pi(rel_heading + sigma * self._normal())
            if left > right:
                left = right = 0.5 * (left + right)
            if left < -fov:
                left, left_clipped = -fov, True
            elif left > fov:
                left = fov
            if right > fov:
                right, right_clipped = fov, True
            elif right < -fov:
                right = -fov
        return ObstacleObservation(
            track_id=track_id,
            kind=kind,
            left_bearing_rad=left,
            right_bearing_rad=right,
            left_clipped=left_clipped,
            right_clipped=right_clipped,
            left_real_end=left_real_end and not left_clipped,
            right_real_end=right_real_end and not right_clipped,
            wall_relative_heading_rad=rel_heading,
            left_range_m=left_range_m,
            right_range_m=right_range_m,
        )
