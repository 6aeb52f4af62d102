"""Configuration-space geometry: C-obstacles, free space and C-surfaces.

docs/DESIGN.md §4.1.  For a translating polygonal robot A among polygonal obstacles
B_i the C-obstacles are ``B_i ⊕ (−A)``; non-convex parts are split into convex
pieces (constrained Delaunay triangles) whose pairwise Minkowski sums are the
convex hulls of vertex sums.  Free space F is the workspace box minus the
union of C-obstacles; it is closed (contact points belong to F).

Every boundary edge of F is either a *C-surface* (it lies on a C-obstacle,
carries an inward unit normal into F and a friction coefficient) or a piece of
the workspace box (reaching it is failure, it is not a wall).

Limits: coordinates are snapped to ``SNAP_GRID`` to keep the arrangement
robust; features smaller than the grid are lost.  Friction of a C-surface
produced by a Minkowski sum is the friction of the obstacle whose edge (or
vertex) generated it; where C-obstacles of different friction touch, the
larger coefficient is used (over-approximates sticking).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import numpy as np
import shapely
from shapely.geometry import LineString, Point as ShPoint, Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from .task import Point, Task

# F's snapping grid, the edge-classification distance (frame units) and the
# convexity test's slack (finemotion/core/tolerances.py says why).
from .tolerances import CONVEX_AREA_TOL_REL, GEOM_TOL, SNAP_GRID


@dataclass(frozen=True)
class CSurface:
    """A C-surface: one boundary edge of F lying on a C-obstacle.

    F lies to the left of ``a -> b``; ``normal`` is the unit inward normal
    (pointing into F); ``friction`` is the nominal μ (friction angle
    φ = atan μ).  In the actual world μ lies in [``mu_lo``, ``mu_hi``] and
    the contact normal within ``normal_tilt`` of ``normal``
    (docs/DESIGN.md §3.2); by default both are exact.
    """

    a: Point
    b: Point
    normal: Point
    friction: float
    friction_min: Optional[float] = None
    friction_max: Optional[float] = None
    normal_tilt: float = 0.0

    @property
    def mu_lo(self) -> float:
        return self.friction if self.friction_min is None else self.friction_min

    @property
    def mu_hi(self) -> float:
        return self.friction if self.friction_max is None else self.friction_max

    @property
    def tangent(self) -> Point:
        """Unit vector from ``a`` to ``b``."""
        dx, dy = self.b[0] - self.a[0], self.b[1] - self.a[1]
        n = math.hypot(dx, dy)
        return (dx / n, dy / n)

    @property
    def length(self) -> float:
        return math.hypot(self.b[0] - self.a[0], self.b[1] - self.a[1])


@dataclass(frozen=True)
class BoundaryEdge:
    """One edge of a boundary ring of F (F to its left).

    ``surface`` indexes ``FreeSpace.surfaces`` for a C-surface, or is ``None``
    for a piece of the workspace box.
    """

    a: Point
    b: Point
    surface: Optional[int]


@dataclass
class FreeSpace:
    """Free space F of a task (docs/DESIGN.md §1, §4.1).

    Attributes
    ----------
    region : shapely Polygon or MultiPolygon
        F, closed.
    workspace : (xmin, ymin, xmax, ymax)
        The box bounding the reference point.
    c_obstacles : list of Polygon
        The C-obstacles (one per task obstacle, possibly MultiPolygon-split).
    surfaces : tuple of CSurface
        Every C-surface edge of F.
    rings : list of list of BoundaryEdge
        The boundary rings of F, each a closed cycle with F on the left.
    """

    region: BaseGeometry
    workspace: Tuple[float, float, float, float]
    c_obstacles: List[BaseGeometry]
    surfaces: Tuple[CSurface, ...]
    rings: List[List[BoundaryEdge]] = field(default_factory=list)


# ---------------------------------------------------------------------------
# Construction
# ---------------------------------------------------------------------------


def convex_pieces(ring: Sequence[Point], *, tol: float = CONVEX_AREA_TOL_REL) -> List[np.ndarray]:
    """Split a simple polygon into convex pieces.

    Convex input (its hull's area exceeds its own by at most ``tol`` ×
    max(1, hull area)) is returned whole; otherwise the constrained Delaunay
    triangulation is used (every triangle is convex).

    Examples
    --------
    >>> len(convex_pieces([(0, 0), (2, 0), (2, 2), (0, 2)]))
    1
    >>> len(convex_pieces([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)])) >= 2
    True
    """
    poly = Polygon(ring)
    hull = poly.convex_hull
    if abs(hull.area - poly.area) <= tol * max(1.0, hull.area):
        return [np.asarray(poly.exterior.coords[:-1], dtype=float)]
    tris = shapely.constrained_delaunay_triangles(poly)
    return [np.asarray(t.exterior.coords[:-1], dtype=float) for t in tris.geoms if t.area > 0]


def minkowski_convex(p: np.ndarray, q: np.ndarray) -> Polygon:
    """Minkowski sum of two convex point sets: the hull of all vertex sums."""
    sums = (p[:, None, :] + q[None, :, :]).reshape(-1, 2)
    return shapely.MultiPoint(sums).convex_hull


def _snap(ring: Sequence[Point]) -> List[Point]:
    """Coordinates rounded to ``SNAP_GRID``."""
    arr = np.round(np.asarray(ring, dtype=float) / SNAP_GRID) * SNAP_GRID + 0.0
    return [(float(x), float(y)) for x, y in arr]


def c_obstacle(obstacle: Sequence[Point], robot: Optional[Sequence[Point]]) -> BaseGeometry:
    """C-obstacle ``B ⊕ (−A)`` of obstacle B for a translating robot A.

    The robot at reference position c overlaps B iff some a in A has
    c + a in B, i.e. c in B − A.  With ``robot=None`` (a point robot) the
    obstacle is returned unchanged.  Otherwise both polygons are first
    snapped to ``SNAP_GRID``: convex hulls of vertex sums are not robust for
    coordinates of extreme dynamic range (e.g. 1e-261 next to 1).

    Examples
    --------
    >>> c = c_obstacle([(0, 0), (1, 0), (1, 1), (0, 1)], [(0, 0), (1, 0), (1, 1), (0, 1)])
    >>> round(c.area, 9), c.bounds
    (4.0, (-1.0, -1.0, 1.0, 1.0))
    """
    if robot is None:
        return Polygon(obstacle)
    obstacle = _snap(obstacle)
    neg_robot = _snap([(-x, -y) for x, y in robot])
    pieces_b = convex_pieces(obstacle)
    pieces_a = convex_pieces(neg_robot)
    sums = [minkowski_convex(pb, pa) for pb in pieces_b for pa in pieces_a]
    return unary_union(sums)


def _polygons(geom) -> List[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon) and not g.is_empty]


def _ring_edges(coords) -> List[Tuple[Point, Point]]:
    pts = [(float(x), float(y)) for x, y in coords]
    if pts[0] == pts[-1]:
        pts = pts[:-1]
    return [(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))]


def build_free_space(task: Task, *, tol: float = GEOM_TOL) -> FreeSpace:
    """Free space F of ``task`` with its C-surfaces (docs/DESIGN.md §4.1).

    ``tol`` (frame units, × max(1, the workspace's larger side)) is how close
    a boundary edge of F must lie to a C-obstacle's boundary to be a
    C-surface of it, and how close a C-obstacle vertex must lie to an edge
    to split it.

    Examples
    --------
    >>> from finemotion.core.task import Task, Obstacle
    >>> t = Task("t", None, (Obstacle(((-5, -1), (5, -1), (5, 0), (-5, 0)), 0.3),),
    ...          (-5, -1, 5, 5), ((0, 1), (1, 1), (1, 2)), ((0, 0), (1, 0), (1, 1)), 0.1, 0.1, 0.3)
    >>> fs = build_free_space(t)
    >>> [(s.a, s.b, s.normal) for s in fs.surfaces]  # F lies left of a -> b
    [((-5.0, 0.0), (5.0, 0.0), (0.0, 1.0))]
    """
    region, cobs, frictions = _free_region(task)
    xmin, ymin, xmax, ymax = task.workspace
    edges = _EdgeClassifier(cobs, frictions, tol * max(1.0, xmax - xmin, ymax - ymin))
    surfaces, rings = _surfaces_and_rings(region, edges, task.tolerances.orientation)
    return FreeSpace(region=region, workspace=task.workspace, c_obstacles=cobs, surfaces=tuple(surfaces), rings=rings)


def _free_region(task: Task) -> Tuple[BaseGeometry, List[BaseGeometry], List[Tuple[float, float, float]]]:
    """F = workspace box minus the union of the C-obstacles, on the snap grid,
    without collinear vertices (so each C-surface is one edge), counter-clockwise
    exteriors; with the C-obstacles and their frictions (nominal, lowest, highest)."""
    xmin, ymin, xmax, ymax = task.workspace
    ws_box = box(xmin, ymin, xmax, ymax)
    cobs = [c_obstacle(ob.points, task.robot) for ob in task.obstacles]
    frictions = [(ob.friction, ob.mu_min, ob.mu_max) for ob in task.obstacles]
    region = ws_box.difference(unary_union(cobs)) if cobs else ws_box
    region = shapely.set_precision(region, SNAP_GRID)
    region = shapely.simplify(region, 0.0)
    region = shapely.orient_polygons(region, exterior_cw=False)
    return region, cobs, frictions


class _EdgeClassifier:
    """What lies behind a boundary edge of F: an obstacle of some friction, or
    nothing (the open workspace side).

    That can change in the middle of an edge that the union merged, e.g. two
    collinear floors of different friction, or an obstacle outside the box
    touching part of one of its sides.  :meth:`pieces` splits an edge at the
    C-obstacle vertices lying on it (within ``near_tol``), classifies each
    piece by its midpoint, and merges consecutive pieces that classify alike.
    """

    def __init__(self, cobs: Sequence[BaseGeometry], frictions: Sequence[Tuple[float, float, float]], near_tol: float):
        bounds = [c.boundary for c in cobs]
        self.frictions = list(frictions)
        self.near_tol = near_tol
        self.vertices = (
            np.concatenate([np.asarray(shapely.get_coordinates(bd), float) for bd in bounds])
            if bounds
            else np.empty((0, 2))
        )
        self.vertex_tree = shapely.STRtree(shapely.points(self.vertices))
        self.bound_tree = shapely.STRtree(bounds)

    def classify(self, p: Point, q: Point) -> Optional[Tuple[float, float, float]]:
        """Of the C-obstacles touching the midpoint of p–q: the largest nominal
        friction, the lowest and the highest possible one; None for none."""
        mid = ShPoint((p[0] + q[0]) / 2, (p[1] + q[1]) / 2)
        touching = [self.frictions[i] for i in self.bound_tree.query(mid, predicate="dwithin", distance=self.near_tol)]
        if not touching:
            return None
        return (max(t[0] for t in touching), min(t[1] for t in touching), max(t[2] for t in touching))

    def pieces(self, a: Point, b: Point) -> List[Tuple[Point, Point, Optional[Tuple[float, float, float]]]]:
        """Edge a–b as maximal consecutive pieces (p, q, friction or None) that classify alike."""
        d = np.array([b[0] - a[0], b[1] - a[1]])
        L2 = float(d @ d)
        near = self.vertex_tree.query(LineString([a, b]), predicate="dwithin", distance=self.near_tol)
        us = sorted({float((self.vertices[k] - a) @ d) / L2 for k in near})
        cuts = (
            [a]
            + [
                (float(a[0] + u * d[0]), float(a[1] + u * d[1]))
                for u in us
                if self.near_tol < u * math.sqrt(L2) < math.sqrt(L2) - self.near_tol
            ]
            + [b]
        )
        out: List[Tuple[Point, Point, Optional[Tuple[float, float, float]]]] = []
        for p, q in zip(cuts[:-1], cuts[1:]):
            f = self.classify(p, q)
            if out and out[-1][2] == f:
                out[-1] = (out[-1][0], q, f)
            else:
                out.append((p, q, f))
        return out


def _surfaces_and_rings(
    region: BaseGeometry, edges: _EdgeClassifier, normal_tilt: float = 0.0
) -> Tuple[List[CSurface], List[List[BoundaryEdge]]]:
    """The C-surfaces of F (pieces of its boundary with an obstacle behind, F on
    their left) and every boundary ring as edges that name their C-surface or None."""
    surfaces: List[CSurface] = []
    rings: List[List[BoundaryEdge]] = []
    for poly in _polygons(region):
        for ring in [poly.exterior, *poly.interiors]:
            out = []
            for a0, b0 in _ring_edges(ring.coords):
                for a, b, friction in edges.pieces(a0, b0):
                    if friction is None:
                        out.append(BoundaryEdge(a, b, None))
                        continue
                    dx, dy = b[0] - a[0], b[1] - a[1]
                    n = math.hypot(dx, dy)
                    mu, lo, hi = friction
                    surfaces.append(CSurface(a, b, (-dy / n + 0.0, dx / n + 0.0), mu, lo, hi, normal_tilt))
                    out.append(BoundaryEdge(a, b, len(surfaces) - 1))
            rings.append(out)
    return surfaces, rings
