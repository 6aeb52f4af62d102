"""Time termination for the planner (LMT §2.5 (3), docs/DESIGN.md §3.11): dead reckoning from a vertex.

A TIME motion ends a fixed duration T after its command.  It is planned only
from the vertices of F, where a STICK motion before it leaves the part at a
known place whatever the sensing error, and only as free flight: the part
leaves the vertex, touches nothing, and is in the goal T later for every
direction within the cone, every speed in [speedMin, 1] × nominal after the
acceleration time (any speed up to nominal before it) and a firing up to one
control period late.  The sets are over-approximated here a little more than
the checker does (:func:`finemotion.core.certify.time_motion_problem`
decides), so that what the planner finds the checker proves.

Durations are taken from one grid per task (multiples of ``step``), so that
the cells of one observation-consistent set can share one duration.

The planning frame's nominal speed is one frame unit per second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Dict, List, Sequence, Tuple

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPoint, Point as ShPoint, Polygon, box

from .. import model
from .geometry import FreeSpace

#: The planner's outer speed bound over the checker's (its disk polygon is at most 2 % out).
OUTER = 1.03
#: Durations tried per vertex and direction, spread over the window where the ray meets the goal.
MAX_TRIES = 24


@dataclass(frozen=True)
class Timed:
    """The TIME predicate the last motion may end with, in the planning frame.

    ``feasible[(c, j)]``: the grid indices k (duration k × ``grid``) for which a
    TIME motion from vertex cell c along direction j is sure to end in the goal
    (:func:`holds`, for the cone of half-angle ``half``).  ``inner`` is the goal
    shrunk by ``tol``, ``blocked`` the workspace box outside F, ``box`` the box.
    """

    floor: float
    accel: float
    control_period: float
    grid: float
    half: float
    tol: float
    inner: Polygon
    blocked: object
    box: Polygon
    feasible: Dict[Tuple[int, int], frozenset] = field(default_factory=dict)
    kind: ClassVar[model.PredicateKind] = model.PredicateKind.TIME

    def duration(self, k: int) -> float:
        return k * self.grid

    def holds(self, p, theta: float, k: int, extra: float = 0.0) -> bool:
        """From point p along θ (cone half-angle ``half`` + ``extra``) for duration k × grid:
        the end inside the shrunk goal, the sweep inside the box and off the obstacles
        except within ``tol`` of p."""
        end, sweep = final_and_sweep(
            p, theta, self.half + extra, self.duration(k), self.floor, self.accel, self.control_period
        )
        if not self.inner.covers(end) or not self.box.covers(sweep):
            return False
        return not sweep.difference(ShPoint(p).buffer(self.tol)).intersects(self.blocked)


def sector_sets(theta: float, half: float, floor: float) -> Tuple[np.ndarray, np.ndarray]:
    """Polygons holding the velocity per unit nominal speed: (C0: speeds up to 1, C1: from ``floor``)."""
    h = half
    r = OUTER / math.cos(h)
    e1 = np.array([math.cos(theta - h), math.sin(theta - h)])
    e2 = np.array([math.cos(theta + h), math.sin(theta + h)])
    c0 = np.array([[0.0, 0.0], r * e1, r * e2])
    c1 = np.array([floor * e1, r * e1, r * e2, floor * e2])
    return c0, c1


def _msum(*polys: np.ndarray) -> np.ndarray:
    out = np.zeros((1, 2))
    for p in polys:
        out = (out[:, None, :] + p[None, :, :]).reshape(-1, 2)
    return out


def final_and_sweep(p, theta: float, half: float, t: float, floor: float, accel: float, step: float):
    """(where the motion may end, where it may pass) from point ``p`` after ``t`` s (shapely)."""
    c0, c1 = sector_sets(theta, half, floor)
    a = min(t, accel)
    end = _msum(np.asarray([p], float), a * c0, max(0.0, t - a) * c1, step * c0)
    sweep = _msum(np.asarray([p], float), (t + step) * c0)
    return MultiPoint(end).convex_hull, MultiPoint(sweep).convex_hull


def build_timed(
    space: FreeSpace,
    goal: Polygon,
    points: Sequence[Tuple[int, Tuple[float, float]]],
    directions: Sequence[float],
    half: float,
    floor: float,
    accel: float,
    step: float,
    *,
    tol: float,
) -> Timed:
    """The :class:`Timed` of the vertex cells ``points`` ((cell index, point)): along each
    direction whose ray from the vertex meets the goal, the grid durations between the
    shortest and longest travel that may reach it (at most ``MAX_TRIES`` of them) that hold.

    ``tol`` (frame units) shrinks the goal and keeps the sweep off the obstacles
    away from the vertex.  The grid is an eighth of the goal's inradius at the
    nominal speed.
    """
    xmin, ymin, xmax, ymax = space.workspace
    whole = box(xmin, ymin, xmax, ymax)
    blocked = whole.difference(space.region)
    inner = goal.buffer(-tol)
    shapely.prepare(blocked)
    shapely.prepare(inner)
    grid = max(_inradius(goal) / 8.0, 1e-9)
    timed = Timed(floor, accel, step, grid, half, tol, inner, blocked, whole)
    if inner.is_empty:
        return timed
    far = 2.0 * math.hypot(xmax - xmin, ymax - ymin)
    for c, p in points:
        for j, theta in enumerate(directions):
            ray = LineString([p, (p[0] + far * math.cos(theta), p[1] + far * math.sin(theta))])
            hit = ray.intersection(goal)
            if hit.is_empty:
                continue
            d = [math.hypot(x - p[0], y - p[1]) for x, y in shapely.get_coordinates(hit).tolist()]
            # The part travels between floor × (t − accel) and OUTER × (t + step) along the ray.
            k_lo = max(1, math.floor((min(d) / OUTER - step) / grid))
            k_hi = math.ceil((max(d) / floor + accel) / grid)
            ks = list(range(k_lo, k_hi + 1))
            if len(ks) > MAX_TRIES:
                ks = sorted({k_lo + round(i * (k_hi - k_lo) / (MAX_TRIES - 1)) for i in range(MAX_TRIES)})
            good = frozenset(k for k in ks if timed.holds(p, theta, k))
            if good:
                timed.feasible[c, j] = good
    return timed


def _inradius(poly: Polygon) -> float:
    """A lower bound of the radius of the largest disk in ``poly`` (half its narrowest width, roughly)."""
    rep = poly.representative_point()
    return float(poly.exterior.distance(rep))


def common_duration(feasible: Dict[Tuple[int, int], frozenset], cells: Sequence[int], j: int) -> Tuple[int, List[int]]:
    """The grid index shared by most of ``cells`` along direction j, and those cells (ties: the shortest)."""
    count: Dict[int, int] = {}
    for c in cells:
        for k in feasible.get((c, j), ()):
            count[k] = count.get(k, 0) + 1
    if not count:
        return 0, []
    k = min(count, key=lambda x: (-count[x], x))
    return k, [c for c in cells if k in feasible.get((c, j), ())]
