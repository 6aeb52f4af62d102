"""The certificate checker: proves or refutes every obligation of a strategy.

docs/DESIGN.md §3.  This module decides the obligations from the task and the
strategy (with its witness) alone.  It imports neither the synthesis nor the
projection code and trusts none of their tables: every fact is re-derived
here with exact rational arithmetic (GMP rationals, ``gmpy2.mpq``) or Z3 on linear
real arithmetic, and a witness is only ever *checked*.

What is proved, per level l and policy region Q with command θ:

* **coverage** (top level): start ∩ F ⊆ R^L — Z3 (LRA).
* **policy totality**: every observation c* with |c* − c| ≤ ε_c, c ∈ R^l,
  lies in some policy region — Z3 (LRA), with the disk replaced by a
  rational polygon that contains it.
* **recognition**: every cell of R^l within ε_c of Q is among Q's
  consistent cells, so the region's motion was checked from every state the
  observation allows — Z3 (LRA).
* **pre-image**: the witness's ranked pieces cover Q's consistent cells and
  pass these local checks (exact rational arithmetic):
  an area piece is convex, inside the workspace, disjoint from every
  C-obstacle, and every edge or vertex through which the cone can leave it
  leads only into pieces of lower rank; a C-surface interval lies on a real
  wall (verified against the C-obstacles), has no two-way sliding, may stop
  only inside R^(l−1), and its slides and departures lead to lower ranks; a
  free-space vertex is a single-wedge corner with the same rules.  Ranks
  strictly decrease along every possible transition and free flight in a
  convex piece ends in finite time, so every motion stops, and only in
  R^(l−1), and never reaches the workspace boundary.
* **termination**: for STICK predicates this is the stop part of the
  pre-image check; a POSITION predicate (last motion only) must have its
  polygon inside the goal and a ball of at least ε_c + δ, and its witness
  may mark pieces absorbing: grown by ε_c + δ, the ball and one control
  period of travel, they lie inside the polygon, so the predicate is sure to
  fire there and the motion needs no exits (docs/DESIGN.md §3.6); a "done"
  region must have all its consistent cells in the goal.

Before any obligation the strategy is read into the typed model
(``finemotion.model.Strategy``: a dict strictly as proto3 JSON, lowerCamelCase
names only) and ``validate_strategy`` checks every value the
strategy supplies against the task (finite doubles, directions within ±4π,
the cone widening, STICK or (last motion) POSITION predicates with thresholds in (0, 1) and
settle times within the task's, no duration bound, exact numbers of bounded
length that agree with their doubles, indices and counts in range, the
format version); anything out of bounds makes every obligation UNKNOWN,
naming the field.  The trusted base is written down in docs/checker.md.

Model assumptions the checker relies on (and nothing else):
1. The generalized-damper contact rules of docs/DESIGN.md §1 at surfaces, convex
   vertices and concave corners (the same rules as finemotion.core.mechanics), with
   sticking over-approximated by the stop angle φ + asin(s cos φ) and slides
   starting at the friction angle φ.  The stop angle's tangent is bounded
   from above in exact arithmetic (then raised by a relative 1e-9).  With
   task tolerances (docs/DESIGN.md §3.2) every admissible world: sensing
   ε_c + δ, the stop angle of μ_max and the slide angle of μ_min, both
   moved by ε_θ (tilted_tangents), slide and leave arcs past the tangent.
2. The control error lies in the cone of half-width ε_v around the command
   the executor issues, (cos θ, sin θ) for the strategy's double θ.  The
   checker's rational cone is verified exactly to contain every direction
   within ε_v + η/4 of that command (η ≥ MIN_WIDENING the strategy's cone
   widening): floats only propose its edge vectors (cone_of).
3. Free-space motion follows the commanded cone (progress along θ), so a
   bounded convex piece is left in finite time.
4. The C-obstacles are the Minkowski sums of the task polygons with the
   reflected robot (computed here exactly from the task's numbers).
5. The executor picks the first policy region holding the observation, with
   a boundary tolerance of 1e-8 × the strategy's ε_c (at most the task's),
   which recognition covers.

Limits: C-surfaces on which the cone may both leave and push back (θ nearly
parallel to a wall) and pieces where two-way sliding is possible are not
certified (UNKNOWN), even when the motion would in fact succeed.  The
checker is meant to be read in one sitting: every check is a few lines.

Speed-ups (exact bounding-box tests before clipping, quick containment
exits, memoized free-space geometry, segments grouped by their line) only
skip work whose exact outcome is already known; floating point is used only
by the padded-box candidate index (_BoxIndex), to choose which exact
shortcut to try and to propose rationals that are then verified exactly
(cone edges, the sensing polygon, square roots), never to decide anything.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import time
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import shapely
import z3
from gmpy2 import mpq as Q
from shapely.geometry import Polygon

from .. import model
from .frame import length_unit
from .task import ACCELERATION_MARGIN, Task, may_end_speed, threshold_time

CHECKER_VERSION = "1.0"
FORMAT_VERSION = "1"

#: An obligation's verdict and how it was reached: the model's enums, whose
#: values are the proto3 JSON names (``Verdict.PROVED.value == "VERDICT_PROVED"``).
Verdict = model.Verdict
Method = model.Method
Kind = model.ObligationKind

#: Sides of the rational polygon that contains the sensing disk.
BALL_SIDES = 16
#: Least cone widening (radians) the checker applies, whatever the strategy says.
MIN_WIDENING = 1e-6
#: Cone widening (radians) used when the strategy states none.
DEFAULT_WIDENING = 1e-4
#: Shortest time limit of one Z3 query (seconds), however near the deadline:
#: a query cut shorter only turns into UNKNOWN.
MIN_QUERY_SECONDS = 0.1
#: The sensing polygon's circumradius is ε_c / cos(π/BALL_SIDES) enlarged by
#: this relative amount (docs/DESIGN.md §3.1): its vertices come from float cos and
#: sin, and the margin lets the exact containment check (disk_inside) pass.
BALL_ENLARGEMENT = 1e-6
#: tan_upper rounds its angle up to a multiple of 2^-48 rad: a short
#: denominator keeps the Taylor sums small; tan grows, so the bound holds.
TAN_ANGLE_GRID = 2**48
#: The stop angle's tangent bound is raised by this relative amount: a push at
#: the stop angle itself, which the executor's floating-point speed test may
#: see on either side of the threshold, counts as one that may stop (a wider
#: stop arc only adds places where a motion may end).
STOP_TANGENT_RAISE = Q(1, 10**9)
#: A stop-angle tangent above this (an angle within about 1e-9 rad of a right
#: angle) counts as "every push may stop".
STOP_TANGENT_MAX = 10**9

V = Tuple[Q, Q]
#: A cell of a region (:func:`region_cells`): ("interval", (p, q)),
#: ("corner", p) or ("area", [points]).  The geometry is Any because which
#: of the three it is follows from the tag, a correlation between two tuple
#: items that a type checker does not track.
RegionCell = Tuple[str, Any]


# ---------------------------------------------------------------------------
# Exact vectors, pseudo-angles and arcs of directions
# ---------------------------------------------------------------------------


def qv(p) -> V:
    """Exact point from floats, ints, strings, a ``model.Vec2`` or ``model.ExactPoint``, or a dict with x/y."""
    if isinstance(p, (model.Vec2, model.ExactPoint)):
        return (Q(p.x), Q(p.y))
    if isinstance(p, dict):
        p = (p.get("x", 0), p.get("y", 0))
    return (Q(p[0]) if not isinstance(p[0], str) else Q(p[0]), Q(p[1]) if not isinstance(p[1], str) else Q(p[1]))


def sub(a: V, b: V) -> V:
    return (a[0] - b[0], a[1] - b[1])


def add(a: V, b: V) -> V:
    return (a[0] + b[0], a[1] + b[1])


def scale(a: V, k: Q) -> V:
    return (a[0] * k, a[1] * k)


def cross(a: V, b: V) -> Q:
    return a[0] * b[1] - a[1] * b[0]


def dot(a: V, b: V) -> Q:
    return a[0] * b[0] + a[1] * b[1]


def neg(a: V) -> V:
    return (-a[0], -a[1])


def left(a: V) -> V:
    """``a`` rotated by +90°."""
    return (-a[1], a[0])


def pang(v: V) -> Q:
    """Pseudo-angle in [0, 4): exact, strictly increasing with the true angle."""
    x, y = v
    if x == 0 and y == 0:
        raise ValueError("zero vector has no direction")
    if y >= 0:
        return y / (x + y) if x > 0 else 1 + (-x) / (-x + y)
    return 2 + (-y) / (-x - y) if x < 0 else 3 + x / (x - y)


PseudoArc = Tuple[Q, Q]  # (start pseudo-angle, counter-clockwise width in [0, 4])
FULL: PseudoArc = (Q(0), Q(4))


def arc(a: V, b: V) -> PseudoArc:
    """Closed arc swept counter-clockwise from direction a to direction b."""
    s = pang(a)
    return (s, (pang(b) - s) % 4)


def in_arc(x: Q, r: PseudoArc) -> bool:
    return (x - r[0]) % 4 <= r[1] or r[1] >= 4


def arcs_meet(r1: PseudoArc, r2: PseudoArc) -> bool:
    return in_arc(r1[0], r2) or in_arc(r2[0], r1)


def pseudo_arc_within(r1: PseudoArc, r2: PseudoArc) -> bool:
    if r2[1] >= 4:
        return True
    if r1[1] >= 4:
        return False
    d = (r1[0] - r2[0]) % 4
    return d + r1[1] <= r2[1]


def pseudo_arcs_cover(target: PseudoArc, arcs: Iterable[PseudoArc]) -> bool:
    """The union of closed arcs covers ``target``."""
    spans = []
    for s, w in arcs:
        if w >= 4:
            return True
        d = (s - target[0]) % 4
        spans.extend([(d, d + w), (d - 4, d - 4 + w)])
    spans.sort()
    reach = Q(0)
    for a, b in spans:
        if a > reach:
            break
        reach = max(reach, b)
    return reach >= target[1]


def union_runs(arcs: Sequence[PseudoArc]) -> Optional[List[PseudoArc]]:
    """Disjoint maximal runs of the union of arcs (None: the whole circle)."""
    if any(w >= 4 for _, w in arcs):
        return None
    if not arcs:
        return []
    pts = sorted((s % 4, w) for s, w in arcs)
    runs: List[List[Q]] = []
    for s, w in pts:
        if runs and s <= runs[-1][1]:
            runs[-1][1] = max(runs[-1][1], s + w)
        else:
            runs.append([s, s + w])
    if len(runs) > 1 and runs[-1][1] >= runs[0][0] + 4:
        runs[0][0] = runs[-1][0] - 4
        runs[0][1] = max(runs[0][1], runs[-1][1] - 4)
        runs.pop()
    if runs and runs[0][1] - runs[0][0] >= 4:
        return None
    return [(a % 4, b - a) for a, b in runs]


def dir_of(p: Q) -> V:
    """A direction vector with pseudo-angle p."""
    p = p % 4
    k = int(p)
    f = p - k
    return [(1 - f, f), (-f, 1 - f), (-(1 - f), -f), (f, -(1 - f))][k]


# ---------------------------------------------------------------------------
# Exact task geometry: convex C-obstacle pieces
# ---------------------------------------------------------------------------


def area2(poly: Sequence[V]) -> Q:
    s = Q(0)
    if poly:
        px, py = poly[-1]
        for x, y in poly:  # cross(poly[i - 1], poly[i]), summed
            s += px * y - py * x
            px, py = x, y
    return s


def convex_ccw(poly: Sequence[V]) -> bool:
    """A simple convex polygon, counter-clockwise (repeated vertices allowed).

    Left turns alone also admit stars such as a pentagram, which wind twice:
    the edge directions must go round exactly once, with no reversal.
    """
    n = len(poly)
    if n < 3 or area2(poly) <= 0:
        return False
    dirs = [e for e in (sub(poly[(i + 1) % n], poly[i]) for i in range(n)) if e != (0, 0)]
    m = len(dirs)
    for i in range(m):
        e, f = dirs[i], dirs[(i + 1) % m]
        c = cross(e, f)
        if c < 0 or (c == 0 and dot(e, f) < 0):
            return False
    angles = [pang(e) for e in dirs]
    return sum(1 for i in range(m) if angles[(i + 1) % m] < angles[i]) == 1


def hull(points: Iterable[V]) -> List[V]:
    """Exact convex hull, counter-clockwise, collinear points dropped."""
    pts = sorted(set(points))
    if len(pts) <= 2:
        return pts

    def chain(seq):
        out: List[V] = []
        for p in seq:
            px, py = p
            # pop while cross(out[-1] - out[-2], p - out[-2]) <= 0
            while len(out) >= 2:
                (ax, ay), (bx, by) = out[-2], out[-1]
                if (bx - ax) * (py - ay) - (by - ay) * (px - ax) > 0:
                    break
                out.pop()
            out.append(p)
        return out

    return chain(pts)[:-1] + chain(reversed(pts))[:-1]


def _proper_cross(a: V, b: V, c: V, d: V) -> bool:
    d1, d2 = cross(sub(b, a), sub(c, a)), cross(sub(b, a), sub(d, a))
    d3, d4 = cross(sub(d, c), sub(a, c)), cross(sub(d, c), sub(b, c))
    return d1 * d2 < 0 and d3 * d4 < 0


def in_simple(p: V, ring: Sequence[V]) -> bool:
    """Exact point in (closed) simple polygon."""
    inside = False
    n = len(ring)
    for i in range(n):
        a, b = ring[i], ring[(i + 1) % n]
        # The box test first: it is cheaper, and decides most edges.
        if (
            min(a[0], b[0]) <= p[0] <= max(a[0], b[0])
            and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])
            and cross(sub(b, a), sub(p, a)) == 0
        ):
            return True
        if (a[1] > p[1]) != (b[1] > p[1]):
            if a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]) > p[0]:
                inside = not inside
    return inside


def convex_parts(ring: Sequence) -> List[List[V]]:
    """Convex pieces of a simple polygon, verified exactly to tile it.

    A convex ring is returned as is; otherwise shapely's constrained
    triangulation is used (its vertices are the ring's own) and checked:
    every triangle is inside the ring (no proper crossing with a ring edge,
    centroid inside) and the triangles' areas add up to the ring's area, so
    with disjoint interiors they tile it.
    """
    pts = [qv(p) for p in ring]
    if area2(pts) < 0:
        pts.reverse()
    if convex_ccw(pts):
        return [pts]
    tris = shapely.constrained_delaunay_triangles(Polygon([(float(x), float(y)) for x, y in pts]))
    out = []
    for t in tris.geoms:
        tri = [qv(c) for c in list(t.exterior.coords)[:-1]]
        if area2(tri) < 0:
            tri.reverse()
        out.append(tri)
    vertex_set = set(pts)
    n = len(pts)
    edges = [(pts[j], pts[(j + 1) % n]) for j in range(n)]
    # Only ring edges whose (padded) boxes meet a triangle side can cross it properly.
    near = _BoxIndex(edges)
    for tri in out:
        if not all(v in vertex_set for v in tri):
            raise ValueError("triangulation introduced a vertex")
        for i in range(3):
            a, b = tri[i], tri[(i + 1) % 3]
            if any(_proper_cross(a, b, *edges[j]) for j in near.near_box((a, b))):
                raise ValueError("triangle crosses the polygon boundary")
        if not in_simple(scale(add(add(tri[0], tri[1]), tri[2]), Q(1, 3)), pts):
            raise ValueError("triangle outside the polygon")
    if sum(area2(t) for t in out) != area2(pts):
        raise ValueError("triangles do not tile the polygon")
    return out


def c_obstacle_pieces(task: Task) -> List[Tuple[List[V], Tuple[Q, Q]]]:
    """Convex pieces of every C-obstacle, with the obstacle's friction range
    (μ_min, μ_max): its friction where the task states no range."""
    pieces = []
    neg_robot = None
    if task.robot is not None:
        neg_robot = convex_parts([(-Q(x), -Q(y)) for x, y in task.robot])
    for ob in task.obstacles:
        mu = (Q(ob.mu_min), Q(ob.mu_max))
        for part in convex_parts(ob.points):
            if neg_robot is None:
                pieces.append((part, mu))
            else:
                for r in neg_robot:
                    pieces.append((hull(add(a, b) for a in part for b in r), mu))
    return pieces


def locate_convex(p: V, poly: Sequence[V]) -> Optional[str]:
    """'in' (interior), 'edge', 'vertex' or None (outside) for a CCW convex polygon."""
    px, py = p
    zero = 0
    if not poly:
        return "in"
    ax, ay = poly[-1]
    for bx, by in poly:  # every edge a→b (from the closing one on)
        c = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
        if c < 0:
            return None
        if c == 0:
            zero += 1
        ax, ay = bx, by
    return "in" if zero == 0 else ("edge" if zero == 1 else "vertex")


def tangent_cone(p: V, poly: Sequence[V]) -> Optional[PseudoArc]:
    """Directions from p into the closed convex polygon (None: p outside)."""
    where = locate_convex(p, poly)
    if where is None:
        return None
    if where == "in":
        return FULL
    n = len(poly)
    for i in range(n):
        if poly[i] == p:
            return arc(sub(poly[(i + 1) % n], p), sub(poly[i - 1], p))
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        if cross(sub(b, a), sub(p, a)) == 0:
            return arc(sub(b, a), sub(a, b))
    return None


def _separating_edge(p: Sequence[V], q: Sequence[V], strict: bool) -> bool:
    """Some edge line of one CCW convex polygon has the other on its outer
    side (strictly, or allowing contact).  A repeated vertex (which
    ``convex_ccw`` accepts) makes a zero-length edge: it has no line, and
    every point would lie "on" it, so it separates nothing."""
    for poly, other in ((p, q), (q, p)):
        n = len(poly)
        for i in range(n):
            (ax, ay), (bx, by) = poly[i], poly[(i + 1) % n]
            tx, ty = bx - ax, by - ay
            if tx == 0 and ty == 0:
                continue
            # all(cross(b - a, v - a) < 0 (or <= 0) for v in other)
            for vx, vy in other:
                c = tx * (vy - ay) - ty * (vx - ax)
                if c > 0 or (strict and c == 0):
                    break
            else:
                return True
    return False


def interiors_disjoint(p: Sequence[V], q: Sequence[V]) -> bool:
    """Separating-axis test for two CCW convex polygons (touching allowed)."""
    return _separating_edge(p, q, strict=False)


def clip_half(poly: Sequence[V], a: V, b: V, keep_left: bool) -> List[V]:
    """Convex polygon ∩ closed half-plane left (or right) of line a→b."""
    ax, ay = a
    tx, ty = b[0] - ax, b[1] - ay
    # Side of each vertex: cross(b - a, p - a), once per vertex.
    if keep_left:
        s = [tx * (y - ay) - ty * (x - ax) for x, y in poly]
    else:
        s = [ty * (x - ax) - tx * (y - ay) for x, y in poly]
    if min(s, default=0) >= 0:
        return list(poly)  # no vertex outside: nothing is cut off
    if max(s) < 0:
        return []
    out: List[V] = []
    n = len(poly)
    for i in range(n):
        p, sp = poly[i], s[i]
        j = i + 1 if i + 1 < n else 0
        sq = s[j]
        if sp >= 0:
            out.append(p)
        if (sp > 0 and sq < 0) or (sp < 0 and sq > 0):
            q = poly[j]
            k = sp / (sp - sq)
            out.append((p[0] + (q[0] - p[0]) * k, p[1] + (q[1] - p[1]) * k))
    return out


def convex_minus(r: Sequence[V], p: Sequence[V], positive: bool = False) -> List[List[V]]:
    """Positive-area convex pieces covering r minus the convex polygon p.

    ``positive``: the caller knows r has at least 3 vertices and positive area.
    """
    out: List[List[V]] = []
    rest = list(r)
    if not positive and (len(rest) < 3 or area2(rest) == 0):
        return out  # nothing of positive area to subtract from
    box = exact_box(rest)
    n = len(p)
    for i in range(n):
        a, b = p[i], p[(i + 1) % n]
        if box_left(box, a, b):
            continue  # rest lies left of a→b: nothing outside, rest unchanged
        outside = clip_half(rest, a, b, keep_left=False)
        if len(outside) >= 3 and area2(outside) > 0:
            out.append(outside)
        rest = clip_half(rest, a, b, keep_left=True)
        if len(rest) < 3 or area2(rest) == 0:
            break
        box = exact_box(rest)
    return out


def exact_box(pts: Sequence[V]) -> Tuple[Q, Q, Q, Q]:
    """Exact bounding box (xmin, ymin, xmax, ymax) of a non-empty point list."""
    xs = [x for x, _ in pts]
    ys = [y for _, y in pts]
    return (min(xs), min(ys), max(xs), max(ys))


def box_left(box: Tuple[Q, Q, Q, Q], a: V, b: V) -> bool:
    """The whole (exact) box lies in the closed half-plane left of a→b (a ≠ b).

    cross(b − a, v − a) is linear in v, so its least value over the box is
    at the corner picked by the signs of b − a; that one corner is tested.
    """
    x0, y0, x1, y1 = box
    ax, ay = a
    tx, ty = b[0] - ax, b[1] - ay
    if tx == 0 and ty == 0:
        return False  # no line (a == b): let the caller clip as usual
    return tx * ((y0 if tx >= 0 else y1) - ay) - ty * ((x1 if ty >= 0 else x0) - ax) >= 0


def closed_meet(p: Sequence[V], q: Sequence[V]) -> bool:
    """Two convex CCW polygons (closed) share a point: no strictly separating edge line."""
    return not _separating_edge(p, q, strict=True)


def uncovered(
    pieces: Sequence[Sequence[V]], covers: Sequence[Sequence[V]], index: Optional["_BoxIndex"] = None
) -> Optional[List[V]]:
    """A positive-area part of the union of ``pieces`` outside every cover, or None.

    Exact clipping.  Covers are closed, so covering all but a null set
    covers everything.  ``index``: a ``_BoxIndex`` of ``covers``, if at hand.
    """
    if index is None:
        index = _BoxIndex(covers)
    for g in pieces:
        # Each remaining piece with its exact box and whether it is known to
        # have positive area (pieces made by convex_minus are).
        remaining = [(list(g), exact_box(g) if g else None, False)]
        mid = _centroid(g)
        # Subtract the covers that hold the piece's centroid first: usually
        # one of them swallows the piece whole.
        cand = sorted(index.near_box(g), key=lambda i: (locate_convex(mid, covers[i]) is None, i))
        for i in cand:
            nxt = []
            cb = index.exact_box(i)
            for item in remaining:
                r, rb, pos = item
                if rb is not None and _boxes_apart(rb, cb):
                    nxt.append(item)
                else:
                    nxt.extend((piece, exact_box(piece), True) for piece in convex_minus(r, covers[i], pos))
            remaining = nxt
            if not remaining:
                break
        if remaining:
            return remaining[0][0]
    return None


def intersection_area2(p: Sequence[V], q: Sequence[V]) -> Q:
    """Twice the area of the intersection of two convex CCW polygons (exact)."""
    r = list(p)
    if len(r) < 3:
        return Q(0) if q else area2(r)
    box = exact_box(r)
    n = len(q)
    for i in range(n):
        a, b = q[i], q[(i + 1) % n]
        if box_left(box, a, b):
            continue  # r lies left of a→b: clipping would keep it as is
        r = clip_half(r, a, b, keep_left=True)
        if len(r) < 3:
            return Q(0)
        box = exact_box(r)
    return area2(r)


def disjoint_parts(polys: Sequence[Sequence[V]], index: "_BoxIndex") -> Tuple[List[List[V]], "_BoxIndex"]:
    """Convex CCW pieces with pairwise disjoint interiors and the same union as ``polys``,
    with their box index: each polygon minus the earlier ones whose interiors it overlaps
    (exact clipping).  ``polys`` and ``index`` themselves when none overlap."""
    out: List[List[V]] = []
    changed = False
    for j, p in enumerate(polys):
        pieces = [list(p)]
        for i in index.near_box(p):
            if (
                i < j
                and not _boxes_apart(index.exact_box(i), index.exact_box(j))
                and not interiors_disjoint(p, polys[i])
            ):
                pieces = [r for q in pieces for r in convex_minus(q, polys[i])]
                changed = True
        out.extend(pieces)
    if not changed:
        return [list(p) for p in polys], index
    return out, _BoxIndex(out)


def covered_by_partition(g: Sequence[V], parts: Sequence[Sequence[V]], index: "_BoxIndex") -> bool:
    """g lies in the union of ``parts`` (pairwise interior-disjoint: :func:`disjoint_parts`).

    With disjoint interiors the areas of the pieces of g add up to g's area
    exactly when the closed parts cover g.
    """
    gb = exact_box(g)
    cands = [i for i in index.near_box(g) if not _boxes_apart(gb, index.exact_box(i))]
    # The float boxes below only choose which exact shortcut to try: a
    # shortcut not tried leaves the exact computation, which gives the same.
    gx0, gy0, gx1, gy1 = _padded_box(g)
    boxes = index.boxes
    # Quick exit: g inside a single (closed, convex) part (exact vertex tests).
    for i in cands:
        x0, y0, x1, y1 = boxes[i]
        if x0 <= gx0 and y0 <= gy0 and gx1 <= x1 and gy1 <= y1 and convex_within(g, parts[i]):
            return True
    total = area2(g)
    got = Q(0)
    for i in cands:
        p = parts[i]
        x0, y0, x1, y1 = boxes[i]
        # A part inside g meets it in the whole part (exact vertex tests).
        inside = gx0 <= x0 and gy0 <= y0 and x1 <= gx1 and y1 <= gy1 and convex_within(p, g)
        got += area2(p) if inside else intersection_area2(g, p)
        if got >= total:
            return True
    return got >= total


def convex_within(a: Sequence[V], b: Sequence[V]) -> bool:
    """Every vertex of ``a`` lies in the closed convex CCW polygon ``b`` (so a ⊆ b if a is convex)."""
    n = len(b)
    if n < 3 or not a:
        return False
    box = exact_box(a)
    for i in range(n):
        e, f = b[i], b[i + 1 if i + 1 < n else 0]
        if box_left(box, e, f):
            continue  # a's whole bounding box is inside this edge's half-plane
        ex, ey = e
        tx, ty = f[0] - ex, f[1] - ey
        for x, y in a:
            if tx * (y - ey) - ty * (x - ex) < 0:
                return False
    return True


def _boxes_apart(a: Tuple[Q, Q, Q, Q], b: Tuple[Q, Q, Q, Q]) -> bool:
    """Two exact boxes (``exact_box``) meet at most on their boundary: the
    polygons in them have disjoint interiors."""
    return a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1]


class Geometry:
    """Exact C-obstacles of a task and local questions about free space."""

    def __init__(self, task: Task, pieces: Optional[List[Tuple[List[V], Q]]] = None):
        # ``pieces``: a subset of c_obstacle_pieces(task), for callers that
        # only ask about places those pieces alone decide (not the checker).
        self.task = task
        self.pieces = c_obstacle_pieces(task) if pieces is None else pieces
        self.piece_boxes = [_padded_box(c) for c, _ in self.pieces]
        self.piece_exact = [exact_box(c) if c else None for c, _ in self.pieces]
        xmin, ymin, xmax, ymax = (Q(v) for v in task.workspace)
        self.box = (xmin, ymin, xmax, ymax)
        #: An upper bound on tan ε_θ, the contact normals' tilt (docs/DESIGN.md §3.2);
        #: validation keeps ε_θ <= 0.2, where tan_upper always answers.
        tilt = tan_upper(Q(task.tolerances.orientation))
        if tilt is None:
            raise ValueError("tolerances.orientation out of range")
        self.tilt = tilt
        # blocked, wall and corner depend on their point(s) alone: memoized.
        self._blocked: Dict[V, Tuple[List[PseudoArc], List[Tuple[Q, Q]]]] = {}
        self._wall: Dict[Tuple[V, V], Optional[Tuple[Q, Q]]] = {}
        self._corner: Dict[V, Optional[Tuple[V, V, Q, Q]]] = {}

    def blocked(self, p: V) -> Tuple[List[PseudoArc], List[Tuple[Q, Q]]]:
        """Directions into C-obstacles at p, and the friction ranges met there."""
        hit = self._blocked.get(p)
        if hit is None:
            arcs, mus = [], []
            for poly, mu in self.pieces:
                c = tangent_cone(p, poly)
                if c is not None:
                    arcs.append(c)
                    mus.append(mu)
            hit = self._blocked[p] = (arcs, mus)
        return list(hit[0]), list(hit[1])

    def wall(self, p: V, q: V) -> Optional[Tuple[Q, Q]]:
        """(μ_min, μ_max) if segment p→q is a C-surface with free space on its left."""
        if (p, q) not in self._wall:
            self._wall[(p, q)] = self._wall_uncached(p, q)
        return self._wall[(p, q)]

    def _wall_uncached(self, p: V, q: V) -> Optional[Tuple[Q, Q]]:
        t = sub(q, p)
        half = arc(neg(t), t)  # blocked side: to the right of p → q
        cut_set = {Q(0), Q(1)}
        tx, ty = t
        px, py = p
        L2 = tx * tx + ty * ty
        for poly, _ in self.pieces:
            n = len(poly)
            for i in range(n):
                # Vertices on the line p→q, and where the edge a→b's line
                # crosses it (parameters along p→q); arithmetic written out.
                a, b = poly[i], poly[(i + 1) % n]
                ax, ay = a[0] - px, a[1] - py
                for vx, vy in ((ax, ay), (b[0] - px, b[1] - py)):
                    if tx * vy - ty * vx == 0:
                        cut_set.add((vx * tx + vy * ty) / L2)
                ex, ey = b[0] - a[0], b[1] - a[1]
                den = tx * ey - ty * ex
                if den != 0:
                    cut_set.add((ax * ey - ay * ex) / den)
        cuts = sorted(u for u in cut_set if 0 <= u <= 1)
        samples = [(u0 + u1) / 2 for u0, u1 in zip(cuts, cuts[1:])] + [u for u in cuts if 0 < u < 1]
        mus: List[Tuple[Q, Q]] = []
        for u in samples:
            x = add(p, scale(t, u))
            arcs, m = self.blocked(x)
            if not arcs or not pseudo_arcs_cover(half, arcs) or not all(pseudo_arc_within(a, half) for a in arcs):
                return None
            mus.extend(m)
        return (min(lo for lo, _ in mus), max(hi for _, hi in mus)) if mus else None

    def corner(self, p: V) -> Optional[Tuple[V, V, Q, Q]]:
        """(t_in, t_out, μ_min, μ_max) if p is a vertex of F with one free wedge."""
        if p not in self._corner:
            self._corner[p] = self._corner_uncached(p)
        return self._corner[p]

    def _corner_uncached(self, p: V) -> Optional[Tuple[V, V, Q, Q]]:
        arcs, mus = self.blocked(p)
        runs = union_runs(arcs)
        if runs is None or len(runs) != 1:
            return None
        s, w = runs[0]
        if w <= 0:
            return None
        # Free wedge from the end of the blocked run round to its start.
        w1, w2 = dir_of(s + w), dir_of(s)
        if cross(w1, w2) == 0 and dot(w1, w2) < 0:
            return None  # a point inside a straight wall, not a vertex
        return (neg(w2), w1, min(lo for lo, _ in mus), max(hi for _, hi in mus))

    def in_box(self, poly: Sequence[V]) -> bool:
        xmin, ymin, xmax, ymax = self.box
        return all(xmin <= x <= xmax and ymin <= y <= ymax for x, y in poly)

    def free_polygon(self, poly: Sequence[V]) -> bool:
        if not self.in_box(poly):
            return False
        box = exact_box(poly) if poly else None
        # Apart bounding boxes (touching allowed) already separate the interiors.
        return all(
            (box is not None and cb is not None and _boxes_apart(box, cb)) or interiors_disjoint(poly, c)
            for (c, _), cb in zip(self.pieces, self.piece_exact)
        )


# ---------------------------------------------------------------------------
# The control cone, with exact containment
# ---------------------------------------------------------------------------

#: Largest |direction| (radians) the checker accepts: cos and sin of a double
#: this small are computed by every libm to within a few ulps, so the robot's
#: command vector is the one checked here up to far less than η/4.
MAX_DIRECTION = 4 * math.pi
#: Largest cone widening (radians) a strategy may ask for.  Any widening is
#: conservative (the cone only grows) as long as the cone stays narrower
#: than a half-plane, which cone_of verifies exactly.
MAX_WIDENING = 0.1


def _sin_upper(x: Q) -> Q:
    """Rational s >= sin(x) for x >= 0: a Taylor partial sum ending on a + term.

    For x >= 0 the partial sums of the series of sin and cos alternate
    around the function (integrate cos t <= 1 repeatedly), so a sum ending
    on a + term bounds it from above and one ending on a − term from below.
    """
    term = total = x
    for i in range(1, 25):  # term i has sign (-1)^i; 24 is even
        term = -term * x * x / ((2 * i) * (2 * i + 1))
        total += term
    return total


def _cos_lower(x: Q) -> Q:
    """Rational c <= cos(x) for x >= 0: a Taylor partial sum ending on a − term."""
    term = total = Q(1)
    for i in range(1, 26):  # term i has sign (-1)^i; 25 is odd
        term = -term * x * x / ((2 * i - 1) * (2 * i))
        total += term
    return total


def tan_upper(a: Q) -> Optional[Q]:
    """A rational T >= tan(a) for 0 <= a < π/2, or None when none is found."""
    if a < 0 or a > 2:
        return None
    a = Q(math.ceil(a * TAN_ANGLE_GRID), TAN_ANGLE_GRID)  # a' >= a with a short denominator; tan grows
    c = _cos_lower(a)
    if c <= 0:
        return None
    return _sin_upper(a) / c


def turns_at_least(u: V, v: V, a: Q, t_a: Optional[Q]) -> bool:
    """The counter-clockwise angle from u to v lies in [a, π) (exact; t_a >= tan(a), a < π/2)."""
    c, d = cross(u, v), dot(u, v)
    if c <= 0:
        return False  # angle 0 or >= π
    if d <= 0:
        return True  # angle >= π/2 > a
    return t_a is not None and c >= t_a * d  # tan(angle) = c/d >= tan(a)


def command_vector(theta: float) -> V:
    """The unit command the executor issues for ``theta`` (its cos and sin, as exact rationals)."""
    return (Q(math.cos(theta)), Q(math.sin(theta)))


def cone_of(theta: float, eps_v: float, eta: float) -> PseudoArc:
    """Rational arc that contains every direction within ε_v of the command.

    The command is the executor's vector (cos θ, sin θ) (``command_vector``);
    η is raised to at least MIN_WIDENING.  The arc's edge vectors are computed in floating point at ±(ε_v + η/2)
    from the reduced angle atan2(sin θ, cos θ) ∈ (−π, π]; then it is
    verified exactly that each edge turns away from the command by at least
    ε_v + η/4 (cross and dot products against a rational upper bound of
    tan(ε_v + η/4) from Taylor partial sums), and that the arc is narrower
    than a half-plane.  So no rounding can shrink the cone below K(θ): the
    η/4 left over absorbs any libm's rounding of the executor's own cos and
    sin.  Raises ValueError when θ is not finite or |θ| > MAX_DIRECTION,
    ArithmeticError when the containment cannot be verified.
    """
    if not math.isfinite(theta) or abs(theta) > MAX_DIRECTION:
        raise ValueError(f"direction {theta!r} is not a finite angle within ±4π")
    if not (math.isfinite(eta) and 0 <= eta <= MAX_WIDENING):
        raise ValueError(f"cone widening {eta!r} is outside [0, {MAX_WIDENING}]")
    eta = max(eta, MIN_WIDENING)
    c = command_vector(theta)
    base = math.atan2(math.sin(theta), math.cos(theta))
    h = eps_v + eta / 2
    lo = (Q(math.cos(base - h)), Q(math.sin(base - h)))
    hi = (Q(math.cos(base + h)), Q(math.sin(base + h)))
    need = Q(eps_v) + Q(eta) / 4
    t_need = tan_upper(need)
    if not (turns_at_least(lo, c, need, t_need) and turns_at_least(c, hi, need, t_need) and cross(lo, hi) > 0):
        raise ArithmeticError(
            f"the rational cone for direction {theta!r} could not be verified to contain the control cone"
        )
    return arc(lo, hi)


# ---------------------------------------------------------------------------
# Exact mechanics (docs/DESIGN.md §1), for a rational cone
# ---------------------------------------------------------------------------


def _sqrt_lower(d: Q) -> Q:
    """A rational r with 0 <= r <= sqrt(d) (d >= 0), within about 1e-12 relative of it."""
    if d <= 0:
        return Q(0)
    # The float root (within an ulp, ~1e-16 relative) is only a guess: shrunk by
    # a relative 1e-12 it almost always passes the exact test; if not, by 1e-6 more
    # until it does.
    r = Q(math.sqrt(float(d))) * (1 - Q(1, 10**12))
    while r * r > d:
        r = r * (1 - Q(1, 10**6))
    return r


def stop_tangent(mu: Q, s: float) -> Optional[Q]:
    """Upper bound on tan(stop angle); None when every push may stop.

    The stop angle is φ + asin(s cos φ) with tan φ = μ.  Exactly:
    tan(asin(s cos φ)) = s / sqrt(1 + μ² − s²) =: t, and
    tan(φ + asin(·)) = (μ + t) / (1 − μ t) while μ t < 1, increasing in t.
    So a rational upper bound of t (a rational lower bound of the square
    root, verified by squaring) gives one of the tangent; it is then raised
    by a relative 1e-9 more.  Angles within about 1e-9 of a right angle
    (tangent above 1e9) count as every push may stop.
    """
    if s <= 0:
        return mu
    sq = Q(s)
    d = 1 + mu * mu - sq * sq
    if d <= 0:
        return None
    r = _sqrt_lower(d)
    if r <= 0:
        return None
    t = sq / r
    den = 1 - mu * t
    if den <= 0:
        return None
    up = (mu + t) / den * (1 + STOP_TANGENT_RAISE)
    return None if up > STOP_TANGENT_MAX else max(mu, up)


def tilted_tangents(mu_lo: Q, mu_stop: Optional[Q], tilt: Q) -> Tuple[Q, Optional[Q]]:
    """(slide, stop) tangents with the contact normal uncertain by an angle of
    tangent at most ``tilt``: the slide angle's tangent bounded from below,
    the stop angle's from above (None: every push may stop).

    tan(a − e) = (μ − T) / (1 + μT) decreases and tan(a + e) = (m + T) / (1 − mT)
    increases in T ≥ tan e, so the bound T gives sound bounds exactly.
    """
    if tilt == 0:
        return mu_lo, mu_stop
    # Negative when μ_lo < tan ε_θ: a push a little behind the nominal
    # normal may slide forward on a tilted, nearly frictionless wall.
    lo = (mu_lo - tilt) / (1 + mu_lo * tilt)
    if mu_stop is None or mu_stop * tilt >= 1:
        return lo, None
    up = (mu_stop + tilt) / (1 - mu_stop * tilt)
    return lo, None if up > STOP_TANGENT_MAX else up


def _turned(t: V, tilt: Q) -> V:
    """``t`` turned counter-clockwise by the angle of tangent ``tilt``."""
    return add(t, scale(left(t), tilt)) if tilt else t


def _stop_arc(t: V, mu_stop: Optional[Q]) -> PseudoArc:
    dn = neg(left(t))
    if mu_stop is None:
        return arc(neg(t), t)
    return arc(sub(dn, scale(t, mu_stop)), add(dn, scale(t, mu_stop)))


def surface_arcs(t: V, mu_lo: Q, mu_stop: Optional[Q], tilt: Q = Q(0)):
    """(stop, slide toward +t, slide toward −t, leave) for a wall along t.

    ``mu_lo`` and ``mu_stop`` are the nominal normal's slide and stop
    tangents.  With the normal uncertain by ``tilt`` (tangent of the angle)
    they are moved by :func:`tilted_tangents`, and the slide and leave arcs
    reach past the tangent by that angle.
    """
    mu_lo, mu_stop = tilted_tangents(mu_lo, mu_stop, tilt)
    dn = neg(left(t))
    return (
        _stop_arc(t, mu_stop),
        arc(add(dn, scale(t, mu_lo)), _turned(t, tilt)),
        arc(_turned(neg(t), -tilt), sub(dn, scale(t, mu_lo))),
        arc(_turned(t, -tilt), _turned(neg(t), tilt)),
    )


def corner_arcs(t1: V, t2: V, mu_lo: Q, mu_stop: Optional[Q], tilt: Q = Q(0)):
    """(stops, slide back along t1, slide on along t2, free) at a vertex
    (the tangents and ``tilt`` as in :func:`surface_arcs`)."""
    mu_lo, mu_stop = tilted_tangents(mu_lo, mu_stop, tilt)
    dn1, dn2 = neg(left(t1)), neg(left(t2))
    concave = cross(t1, t2) > 0
    between = arc(dn1, dn2) if concave else arc(dn2, dn1)
    stops = [_stop_arc(t1, mu_stop), _stop_arc(t2, mu_stop), between]
    # The cone the two stop cones span, from cone 1's far edge round to cone 2's:
    # a pseudo-angle width of 2 or more is a half-turn or more.
    if concave and (mu_stop is None or arc(sub(dn1, scale(t1, mu_stop)), add(dn2, scale(t2, mu_stop)))[1] >= 2):
        # The stop cones span the whole plane (DESIGN §1: a wedge): every push
        # that does not leave into the free wedge, shrunk by the tilt, may stick.
        shrunk = arc(_turned(t2, tilt), _turned(neg(t1), -tilt))
        if pseudo_arc_within(shrunk, arc(t2, neg(t1))):
            stops.append(arc(_turned(neg(t1), -tilt), _turned(t2, tilt)))
        else:  # a tilted wedge may have no free directions left
            stops.append((Q(0), Q(4)))
    back = arc(_turned(neg(t1), -tilt), sub(dn1, scale(t1, mu_lo)))
    fwd = arc(add(dn2, scale(t2, mu_lo)), _turned(t2, tilt))
    if concave:
        free = [arc(_turned(t2, -tilt), _turned(neg(t1), tilt))]
    else:
        free = [arc(_turned(t, -tilt), _turned(neg(t), tilt)) for t in (t1, t2)]
    return stops, back, fwd, free


# ---------------------------------------------------------------------------
# Z3 (linear real arithmetic)
# ---------------------------------------------------------------------------


class LRA:
    """A fresh Z3 context per check, with a time limit; answers kept verbatim."""

    def __init__(self, timeout_s: float = 30.0):
        self.z3 = z3
        self.ctx = z3.Context()
        self.s = z3.Solver(ctx=self.ctx)
        self.s.set("timeout", int(timeout_s * 1000))

    def real(self, name):
        return self.z3.Real(name, self.ctx)

    def val(self, q: Q):
        return self.z3.RealVal(f"{q.numerator}/{q.denominator}", self.ctx)

    def inside(self, p, poly: Sequence[V], strict: bool = False):
        """p in the closed (or open) convex CCW polygon."""
        cs = []
        n = len(poly)
        for i in range(n):
            a, b = poly[i], poly[(i + 1) % n]
            e = sub(b, a)
            lhs = self.val(e[0]) * (p[1] - self.val(a[1])) - self.val(e[1]) * (p[0] - self.val(a[0]))
            cs.append(lhs > 0 if strict else lhs >= 0)
        return self.z3.And(*cs)

    def on_segment(self, p, a: V, b: V, name: str):
        u = self.real(name)
        return self.z3.And(
            u >= 0,
            u <= 1,
            p[0] == self.val(a[0]) + u * self.val(b[0] - a[0]),
            p[1] == self.val(a[1]) + u * self.val(b[1] - a[1]),
        )

    def in_cell(self, p, cell, name: str):
        kind, geom = cell
        if kind == "corner":
            return self.z3.And(p[0] == self.val(geom[0]), p[1] == self.val(geom[1]))
        if kind == "interval":
            return self.on_segment(p, geom[0], geom[1], name)
        return self.inside(p, geom)

    def check(self):
        r = self.s.check()
        if r == self.z3.sat:
            m = self.s.model()
            return "sat", m
        if r == self.z3.unsat:
            return "unsat", None
        return "unknown", self.s.reason_unknown()

    def value(self, m, v) -> Q:
        x = m.eval(v, model_completion=True)
        return Q(x.numerator_as_long(), x.denominator_as_long())


def ball_polygon(eps: Q) -> List[V]:
    """Rational polygon containing the disk of radius eps (verified exactly)."""
    if eps == 0:
        return [(Q(0), Q(0))]
    r = float(eps) / math.cos(math.pi / BALL_SIDES) * (1 + BALL_ENLARGEMENT)
    pts = [
        (Q(r * math.cos(2 * math.pi * (k + 0.5) / BALL_SIDES)), Q(r * math.sin(2 * math.pi * (k + 0.5) / BALL_SIDES)))
        for k in range(BALL_SIDES)
    ]
    if not disk_inside(pts, eps):
        raise ArithmeticError("ball polygon does not contain the disk")
    return pts


def disk_inside(pts: Sequence[V], radius: Q) -> bool:
    """The disk of ``radius`` about the origin lies in the CCW polygon ``pts`` (exact)."""
    n = len(pts)
    if n < 3:
        return radius == 0 and n >= 1 and all(p == (0, 0) for p in pts)
    for i in range(n):
        a, b = pts[i], pts[(i + 1) % n]
        e = sub(b, a)
        c = cross(e, neg(a))  # |e| × the distance of the origin left of a→b
        if c < 0 or c * c < radius * radius * dot(e, e):
            return False
    return True


#: The executor counts an observation within REL × the strategy's
#: ``assumptions.positionUncertainty`` (validated to be at most the task's ε_c)
#: plus ULP × M (M the largest coordinate magnitude of the strategy's
#: observation regions) of a policy region as inside it
#: (finemotion.executor.boundary_tolerance); recognition covers twice that
#: beyond ε_c, so neither that tolerance nor the float rounding of its
#: point-in-polygon test (a few units of 2^-53 M) can pick a region whose
#: consistent cells miss the true state.
EXECUTOR_BOUNDARY_TOL_REL = 1e-8
EXECUTOR_BOUNDARY_TOL_ULP = Q(1, 2**44)


def observation_magnitude(strategy) -> Q:
    """M: the largest |coordinate| of the strategy's observation regions (exact).

    ``strategy``: a ``model.Strategy`` or its proto3 JSON dict.
    """
    m = Q(0)
    for level in model.Strategy.coerce(strategy).levels:
        for region in level.policy:
            for area in region.observation:
                for ring in ([area.exterior] if area.exterior is not None else []) + list(area.holes):
                    for p in ring.points:
                        m = max(m, abs(Q(p.x)), abs(Q(p.y)))
    return m


def recognition_ball(eps: Q, ball: List[V], magnitude: Q = Q(0)) -> List[V]:
    """The sensing ball for recognition: ``ball`` if it contains the disk of
    radius ε_c + 2·(REL·ε_c + ULP·M) (verified exactly), else a polygon that
    does (for ε_c = 0, or coordinates far from the origin)."""
    pad = 2 * (Q(EXECUTOR_BOUNDARY_TOL_REL) * eps + EXECUTOR_BOUNDARY_TOL_ULP * magnitude)
    if disk_inside(ball, eps + pad):
        return ball
    return ball_polygon(eps + pad)


# ---------------------------------------------------------------------------
# Strategy content
# ---------------------------------------------------------------------------

#: An absent point or region message reads as its default: the origin, nothing.
_ORIGIN = model.Vec2()
_NO_REGION = model.Region()


def region_cells(region) -> List[RegionCell]:
    """Cells of a Region message: ("interval", (p, q)), ("corner", p), ("area", [pts]).

    ``region``: a ``model.Region`` or its proto3 JSON dict.  Exact endpoints
    and corners (``exactA``/``exactB``, ``exactCorners``) take the place of
    the doubles when present.  Subgoals only link the obligations of
    adjacent levels, and every obligation reads a level's cells through this
    one function, so whichever points are stated, the proof is about the
    same sets.
    """
    region = model.Region.coerce(region)
    out: List[RegionCell] = []
    for s in region.intervals:
        if s.exact_a is not None and s.exact_b is not None:
            out.append(("interval", (qv(s.exact_a), qv(s.exact_b))))
        else:
            out.append(("interval", (qv(s.a or _ORIGIN), qv(s.b or _ORIGIN))))
    corners, exact = region.corners, region.exact_corners
    if exact and len(exact) != len(corners):
        raise ValueError(f"region has {len(corners)} corners but {len(exact)} exactCorners")
    for c in exact or corners:
        out.append(("corner", qv(c)))
    for pts in _areas(region.areas):
        out.append(("area", pts))
    return out


def _areas(entries: Sequence[model.Area]) -> List[List[V]]:
    """Exact areas; one with holes is returned empty, which no check accepts."""
    out = []
    for a in entries:
        pts = [] if a.holes or a.exterior is None else [qv(p) for p in a.exterior.points]
        if area2(pts) < 0:
            pts.reverse()
        out.append(pts)
    return out


def _collinear(a: V, b: V, p: V, q: V) -> bool:
    t = sub(b, a)
    return cross(t, sub(p, a)) == 0 and cross(t, sub(q, a)) == 0


def line_key(a: V, b: V):
    """Exact key of the line through a and b (None if a == b): y = s·x + c or x = c."""
    tx, ty = b[0] - a[0], b[1] - a[1]
    if tx != 0:
        s = ty / tx
        return (0, s, a[1] - s * a[0])
    if ty != 0:
        return (1, a[0])
    return None


class _LineIndex:
    """Segments grouped by the line through them: a superset of those collinear with a→b.

    Two non-degenerate segments are collinear exactly when their line_keys
    are equal; a degenerate segment (a point) may be collinear with any line,
    so it is a candidate for every line.  Callers still test collinearity
    exactly; this only skips segments that cannot pass that test.
    """

    def __init__(self, segments: Iterable[Tuple[V, V]]):
        self.groups: Dict[object, List[int]] = {}
        self.points: List[int] = []
        self.n = 0
        for j, (a, b) in enumerate(segments):
            k = line_key(a, b)
            if k is None:
                self.points.append(j)
            else:
                self.groups.setdefault(k, []).append(j)
            self.n = j + 1
        for k in self.groups:
            self.groups[k] = sorted(self.groups[k] + self.points)

    def candidates(self, a: V, b: V) -> Sequence[int]:
        """Indices, in order, of the segments that may be collinear with a→b."""
        k = line_key(a, b)
        if k is None:
            return range(self.n)  # a == b: every segment passes _collinear
        return self.groups.get(k, self.points)


def interval_covered(p: V, q: V, segments: Iterable[Tuple[V, V]]) -> bool:
    """Closed segment p→q lies in the union of the given closed segments."""
    px, py = p
    tx, ty = q[0] - px, q[1] - py
    L2 = tx * tx + ty * ty
    if L2 == 0:  # p == q: every segment counts as collinear, and u = ·/0
        if any(True for _ in segments):
            raise ZeroDivisionError("division or modulo by zero")
        return False
    # Positions along p→q in units of 1/L2 (u·L2, L2 > 0): no division needed.
    spans = []
    for a, b in segments:
        # _collinear(p, q, a, b) and the two dot products, written out.
        ax, ay = a[0] - px, a[1] - py
        if tx * ay - ty * ax != 0:
            continue
        bx, by = b[0] - px, b[1] - py
        if tx * by - ty * bx != 0:
            continue
        u0, u1 = ax * tx + ay * ty, bx * tx + by * ty
        spans.append((u0, u1) if u0 <= u1 else (u1, u0))
    spans.sort()
    reach = Q(0)
    for u0, u1 in spans:
        if u0 > reach:
            break
        if u1 > reach:
            reach = u1
    return reach >= L2 if spans and spans[0][0] <= 0 else False


def point_on(p: V, a: V, b: V) -> bool:
    """p lies on the closed segment a-b."""
    px, py = p
    ux, uy = px - a[0], py - a[1]
    if (b[0] - a[0]) * uy - (b[1] - a[1]) * ux != 0:
        return False
    return ux * (px - b[0]) + uy * (py - b[1]) <= 0


# ---------------------------------------------------------------------------
# The pre-image witness check
# ---------------------------------------------------------------------------

#: What a wall piece's motion may do (:meth:`WitnessCheck.seg_motion`):
#: (μ_min, μ_max) of its wall, then may_stop, slide_forward, slide_back,
#: leave, progressive.
_SegMotion = Tuple[Tuple[Q, Q], bool, bool, bool, bool, bool]


#: The rank an absorbing witness piece counts as: below every rank a strategy
#: can state (int32), so any piece may flow into it (the motion ends there).
ABSORBED_RANK = -(2**40)
#: A POSITION predicate's ball must exceed ε_c + δ by this relative amount
#: (plus ULPs of its polygon's coordinates): the executor's float test of
#: "ball inside the polygon" may then err only where the true position is
#: still inside it.
POSITION_BALL_SLACK_REL = 1e-6
#: The executor's control period when ``assumptions.controlPeriod`` is 0 or
#: absent (finemotion.executor.DEFAULT_CONTROL_PERIOD; a test keeps them equal).
EXECUTOR_CONTROL_PERIOD = 0.01
#: Longest control period accepted (seconds).
MAX_CONTROL_PERIOD = 1.0


class Absorb:
    """Where a region's POSITION predicate is sure to fire (docs/DESIGN.md §3.6).

    ``parts``: the convex parts of the predicate's polygon P; ``ball``: a
    rational polygon containing the disk of radius r = ε + ρ + d (sensing
    bound, the predicate's ball radius, the travel in one control period),
    enlarged.  A part at x moves at most d before the executor's next step,
    whose observation lies within ε of where it then is, so the ball of ρ
    about it lies in P whenever x ⊕ ball ⊆ P.
    """

    def __init__(self, parts: List[List[V]], ball: List[V]):
        self.parts, self.ball = parts, ball
        self.index = _BoxIndex(parts)

    def holds(self, convex: Sequence[V]) -> bool:
        """The convex polygon lies in P (exact)."""
        return covered_by_partition(convex, self.parts, self.index)


#: Largest |velocityMin|, |velocityMax| accepted (fractions of the nominal speed).
MAX_VELOCITY_BOUND = 4.0
#: Absolute slack (fractions of the nominal speed) for the executor's float
#: evaluation of u · v* / nominal speed and its libm's cos and sin of the
#: axis: far above their rounding (about 1e-15), far below any sensing bound.
VELOCITY_EVAL_SLACK = Q(1, 10**12)


def _sqrt_upper(d: Q) -> Q:
    """A rational r >= sqrt(d) (d >= 0): d / a lower bound of the root."""
    if d <= 0:
        return Q(0)
    return d / _sqrt_lower(d)


class VelocityRule:
    """Where a region's VELOCITY predicate may fire and where it is sure to (docs/DESIGN.md §3.8).

    The predicate tests c = u · v* (v* the observed velocity over the
    nominal speed, u = (cos α, sin α) for the strategy's double α, as the
    executor computes it) against [lo, hi].  With ‖v* − v‖ ≤ ε_s (the task's
    velocity sensing), c lies within ε' = ε_s ‖u‖ + slack of u · v, so the
    predicate *may* fire where some actual velocity v has u · v in
    W = [lo − ε', hi + ε'] and *must* fire (once armed) where every actual
    velocity has it in M = [lo + ε', hi − ε'].  Actual velocities
    (massless generalized damper, docs/DESIGN.md §3.8), over-approximated:
    in free flight the unit vectors of the cone; on a wall along t the
    vectors s t̂ with |s| ≤ 1 (slides, creeping, rest), and the cone's
    too if the part may leave the wall; at a vertex of F both walls'
    and the cone's.  ``travel``: how far the part may move between
    reaching a place where the predicate must fire and the executor's
    step at which it does (the acceleration time, before which it may not
    be armed, plus one control period, at the nominal speed).
    """

    def __init__(self, pred: model.TerminationPredicate, eps_s: Q, travel: Q):
        self.u: V = (Q(math.cos(pred.velocity_axis)), Q(math.sin(pred.velocity_axis)))
        n2 = dot(self.u, self.u)
        self.u_norm = max(Q(1), n2)  # >= ‖u‖, since sqrt(x) <= max(1, x)
        e = eps_s * self.u_norm + VELOCITY_EVAL_SLACK
        lo, hi = Q(pred.velocity_min), Q(pred.velocity_max)
        self.w = (lo - e, hi + e)
        self.m = (lo + e, hi - e)
        self.travel = travel

    def _unit_component(self, e: V) -> Tuple[Q, Q]:
        """Bounds of u · e/‖e‖ (exact rationals)."""
        d2 = dot(e, e)
        n_lo, n_hi = _sqrt_lower(d2), _sqrt_upper(d2)
        c = dot(self.u, e)
        if n_lo <= 0:
            return (-self.u_norm, self.u_norm)
        return (c / n_hi, c / n_lo) if c >= 0 else (c / n_lo, c / n_hi)

    def free_range(self, cone: PseudoArc) -> Tuple[Q, Q]:
        """Bounds of u · v over the cone's unit vectors v (u · v is monotone between its extremes ±‖u‖)."""
        s_, w_ = cone
        a = self._unit_component(dir_of(s_))
        b = self._unit_component(dir_of(s_ + w_))
        lo, hi = min(a[0], b[0]), max(a[1], b[1])
        if in_arc(pang(self.u), cone):
            hi = self.u_norm
        if in_arc(pang(neg(self.u)), cone):
            lo = -self.u_norm
        return lo, hi

    def free_may_fire(self, cone: PseudoArc) -> bool:
        lo, hi = self.free_range(cone)
        return not (hi < self.w[0] or lo > self.w[1])

    def _a2(self, t: V) -> Q:
        """(u · t̂)², exact."""
        c = dot(self.u, t)
        return c * c / dot(t, t)

    def speeds_may_fire(self, t: V, spans: Sequence[Tuple[Q, Q]]) -> bool:
        """Some σ t̂ with σ in one of the ``spans`` (signed speeds along t̂, fractions of the
        nominal speed) has u · (σ t̂) in W.  The products σ (u · t̂) of a span with the
        exact bounds of u · t̂ (:meth:`_unit_component`) span an interval that holds
        every such component (bilinear: its extremes lie at the corners)."""
        a_lo, a_hi = self._unit_component(t)
        w_lo, w_hi = self.w
        for s_lo, s_hi in spans:
            prods = [s_lo * a_lo, s_lo * a_hi, s_hi * a_lo, s_hi * a_hi]
            if max(prods) >= w_lo and min(prods) <= w_hi:
                return True
        return False

    @staticmethod
    def wall_speeds(stop: bool, forward: bool, back: bool, s: Q) -> List[Tuple[Q, Q]]:
        """The signed speeds along a wall (docs/DESIGN.md §3.8): up to ``s`` either way where
        the cone meets the stop arc (rest, sticking, a creep slower than the stop rule's
        speed ``s``), and from ``s`` to the nominal speed along each way it may slide, since
        outside the stop arc every slide is faster than ``s`` (what the stop rule's proof
        rests on, §3.1)."""
        s = min(s, Q(1))
        spans = []
        if stop:
            spans.append((-s, s))
        if forward:
            spans.append((s, Q(1)))
        if back:
            spans.append((Q(-1), -s))
        return spans

    def wall_must_fire(self, t: V) -> bool:
        """Every s t̂, |s| <= 1, has u · (s t̂) in M: [−A, A] ⊆ M."""
        a2 = self._a2(t)
        m_lo, m_hi = self.m
        return m_lo <= 0 <= m_hi and a2 <= m_lo * m_lo and a2 <= m_hi * m_hi


class WitnessCheck:
    """Local checks of one policy region's ranked witness (see module docstring)."""

    def __init__(
        self,
        geo: Geometry,
        cone: PseudoArc,
        target: List[RegionCell],
        target_goal: Optional[List[List[V]]],
        pieces: Sequence[model.WitnessPiece],
        stop_speed: float,
        absorb: Optional["Absorb"] = None,
        velocity: Optional[VelocityRule] = None,
    ):
        self.geo, self.cone, self.s = geo, cone, stop_speed
        #: The stop rule's speed as an exact rational: outside the stop arc every slide is faster.
        self.s_q = Q(stop_speed)
        self.target = target
        self.goal = target_goal
        self.absorb = absorb
        #: A VELOCITY predicate's rule: its wall intervals may be absorbing, and
        #: no piece outside the goal may have a velocity on which it can fire.
        self.velocity = velocity
        self._free_fires = velocity is not None and velocity.free_may_fire(cone)
        self._goal_index: Optional[_BoxIndex] = None
        self.areas: List[Tuple[List[V], int]] = []
        self.segs: List[Tuple[V, V, int]] = []
        self.corners: List[Tuple[V, int]] = []
        #: Indices (per kind) of the pieces marked absorbing; their rank is
        #: ABSORBED_RANK, below every other, since the motion ends in them.
        self.absorbing: Dict[str, set] = {"area": set(), "interval": set(), "corner": set()}
        for p in pieces:
            pts = [qv(x) for x in p.points]
            r = ABSORBED_RANK if p.absorbing else p.rank
            if p.absorbing:
                kind, n = (
                    ("corner", len(self.corners))
                    if len(pts) == 1
                    else ("interval", len(self.segs))
                    if len(pts) == 2
                    else ("area", len(self.areas))
                )
                self.absorbing[kind].add(n)
            if len(pts) == 1:
                self.corners.append((pts[0], r))
            elif len(pts) == 2:
                self.segs.append((pts[0], pts[1], r))
            else:
                self.areas.append((pts, r))
        self.edge_owner: Dict[Tuple[V, V], int] = {}
        for i, (pts, _) in enumerate(self.areas):
            for k in range(len(pts)):
                self.edge_owner[(pts[k], pts[(k + 1) % len(pts)])] = i
        self.problems: List[str] = []
        #: Set by :func:`_motion_witness_check`: the witness covers the cells and passed.
        self.holds = False
        s_, w_ = cone
        self._cone_edges = (dir_of(s_), dir_of(s_ + w_))
        self.bisector = add(*self._cone_edges)
        self._walls: Dict[int, Optional[_SegMotion]] = {}
        self.start_areas: List[List[V]] = []
        self._start_index: Optional[_BoxIndex] = None
        self._index = _BoxIndex([pts for pts, _ in self.areas])
        self._covers: List[List[V]] = []
        self._seg_lines: Optional[_LineIndex] = None
        self._edge_lines: Optional[_LineIndex] = None
        self._edges = [
            (i, pts[k], pts[(k + 1) % len(pts)]) for i, (pts, _) in enumerate(self.areas) for k in range(len(pts))
        ]
        self._seg_index: Optional[_BoxIndex] = None
        self._cover_index: Optional[_BoxIndex] = None

    # -- helpers -------------------------------------------------------------

    def seg_motion(self, j: int) -> Optional[_SegMotion]:
        """(wall, may_stop, slide_forward, slide_back, leave, progressive) of wall piece j."""
        if j not in self._walls:
            p, q, _ = self.segs[j]
            wall = self.geo.wall(p, q)
            if wall is None:
                self._walls[j] = None
            else:
                t = sub(q, p)
                arcs_ = surface_arcs(t, wall[0], stop_tangent(wall[1], self.s), self.geo.tilt)
                st, f, b, lv = (arcs_meet(self.cone, a) for a in arcs_)
                prog = (
                    not (f and b) and (not f or dot(t, self.bisector) > 0) and (not b or dot(neg(t), self.bisector) > 0)
                )
                self._walls[j] = (wall, st, f, b, lv, prog)
        return self._walls[j]

    def _walls_below(self, r: int, a: V, b: V) -> List[Tuple[V, V]]:
        """Wall pieces an area piece of rank r may flow into, among those that
        can be collinear with a→b (all others are ignored by interval_covered)."""
        cands = self.seg_lines().candidates(a, b)
        return [self.segs[jj][:2] for jj in cands if self.step_ok(r, True, self.segs[jj][2], self.seg_prog(jj))]

    def seg_lines(self) -> "_LineIndex":
        if self._seg_lines is None:
            self._seg_lines = _LineIndex((p, q) for p, q, _ in self.segs)
        return self._seg_lines

    def segs_at(self, x: V) -> List[int]:
        """Indices, in order, of the wall pieces through x (exact; box index prefilter)."""
        if self._seg_index is None:
            self._seg_index = _BoxIndex([(p, q) for p, q, _ in self.segs])
        return sorted(j for j in self._seg_index.near(x) if point_on(x, self.segs[j][0], self.segs[j][1]))

    def seg_prog(self, j: int) -> bool:
        m = self.seg_motion(j)
        return m is not None and m[5]

    @staticmethod
    def step_ok(r_from: int, prog_from: bool, r_to: int, prog_to: bool) -> bool:
        """Ranks decrease, or stay equal between pieces where all motion progresses along θ."""
        return r_to < r_from or (r_to == r_from and prog_from and prog_to)

    def exits(self, m: V) -> bool:
        """Some cone direction v has v·m > 0."""
        (ax, ay), (bx, by) = self._cone_edges
        return ax * m[0] + ay * m[1] > 0 or bx * m[0] + by * m[1] > 0

    def fail(self, msg: str) -> bool:
        self.problems.append(msg)
        return False

    def absorbed(self, pts: Sequence[V], what: str) -> bool:
        """The region's POSITION predicate is sure to fire once the part is at any point of ``pts``' hull."""
        if self.velocity is not None:
            if len(pts) != 2:
                return self.fail(f"{what} is marked absorbing, but a VELOCITY predicate absorbs on wall intervals only")
            return self.velocity_absorbed(pts[0], pts[1], what)
        if self.absorb is None:
            return self.fail(f"{what} is marked absorbing, but the region's predicate is not POSITION")
        grown = hull(add(p, b) for p in pts for b in self.absorb.ball)
        if not self.geo.in_box(grown):
            return self.fail(f"{what}: the travel before the predicate fires may reach the workspace boundary")
        if not self.absorb.holds(grown):
            return self.fail(
                f"{what} is marked absorbing, but not every observation there puts the predicate's ball inside its goal"
            )
        return True

    def velocity_absorbed(self, p: V, q: V, what: str) -> bool:
        """The VELOCITY predicate is sure to fire, in the goal, once the part is on wall interval p-q.

        The interval grown along its line by the travel before the predicate
        fires (:class:`VelocityRule`) must be a wall (free space on its
        left) inside the workspace and the goal, from which the cone cannot
        leave, and every velocity along it must satisfy the predicate: the
        part then stays on that wall, in the goal, until the executor's step
        at which it fires (or it sticks there, where the stick rule fires).
        """
        v = self.velocity
        assert v is not None
        t = sub(q, p)
        k = v.travel / _sqrt_lower(dot(t, t))  # k ‖t‖ >= travel
        p2, q2 = sub(p, scale(t, k)), add(q, scale(t, k))
        if not self.geo.in_box([p2, q2]):
            return self.fail(f"{what}: the travel before the velocity predicate fires may reach the workspace boundary")
        wall = self.geo.wall(p2, q2)
        if wall is None:
            return self.fail(f"{what}: the wall does not go on straight for the travel before the predicate fires")
        leave = surface_arcs(t, wall[0], stop_tangent(wall[1], self.s), self.geo.tilt)[3]
        if arcs_meet(self.cone, leave):
            return self.fail(f"{what} is marked absorbing, but the part may leave the wall there")
        if not v.wall_must_fire(t):
            return self.fail(f"{what} is marked absorbing, but some velocity along it may not satisfy the predicate")
        if not self.in_target("interval", (p2, q2)):
            return self.fail(f"{what}: the travel before the velocity predicate fires may leave the goal")
        return True

    def _area_in_goal(self, pts: Sequence[V]) -> bool:
        if not self.goal:
            return False
        if self._goal_index is None:
            self._goal_index = _BoxIndex(self.goal)
        return covered_by_partition(pts, self.goal, self._goal_index)

    def velocity_recognized(self, kind: str, geom, what: str) -> bool:
        """Recognition for a VELOCITY predicate: where it may fire, the piece lies in the goal."""
        v = self.velocity
        if v is None:
            return True
        if kind == "area":
            fires = self._free_fires
            inside = fires and self._area_in_goal(geom)
        elif kind == "interval":
            p, q, (stop, forward, back, leaves) = geom
            t = sub(q, p)
            fires = v.speeds_may_fire(t, v.wall_speeds(stop, forward, back, self.s_q)) or (leaves and self._free_fires)
            inside = fires and self.in_target("interval", (p, q))
        else:
            c = self.geo.corner(geom)
            fires = c is None or self._corner_may_fire(c)
            inside = fires and self.in_target("corner", geom)
        if fires and not inside:
            return self.fail(f"the velocity predicate may fire on {what}, which is not inside the goal")
        return True

    def _corner_may_fire(self, c: Tuple[V, V, Q, Q]) -> bool:
        """Some velocity the part may have at vertex ``c`` (``Geometry.corner``) satisfies the
        VELOCITY predicate.  Over-approximated: a creep either way along both walls where it
        may stop; the speeds of each wall as the part slides onto or off it (each wall's own
        arcs, with the corner's friction range); free flight where it may leave."""
        v = self.velocity
        assert v is not None
        t1, t2, mu_lo, mu_hi = c
        stops, back, fwd, free = self.corner_motion(c)
        mu_stop = stop_tangent(mu_hi, self.s)
        leaves = any(arcs_meet(self.cone, f) for f in free)
        slow = [(-self.s_q, self.s_q)] if any(arcs_meet(self.cone, a) for a in stops) else []
        # Sliding back off the vertex runs along −t1, sliding on along +t2.
        for t, back_off, on in ((t1, arcs_meet(self.cone, back), False), (t2, False, arcs_meet(self.cone, fwd))):
            st, f, b, lv = (arcs_meet(self.cone, a) for a in surface_arcs(t, mu_lo, mu_stop, self.geo.tilt))
            leaves = leaves or lv
            if v.speeds_may_fire(t, slow + v.wall_speeds(st, f or on, b or back_off, self.s_q)):
                return True
        return leaves and self._free_fires

    def in_target(self, kind: str, geom) -> bool:
        if self.goal is not None:
            pts = [geom[0], geom[1]] if kind == "interval" else [geom]
            if any(all(locate_convex(p, g) is not None for p in pts) for g in self.goal):
                return True
        segs = [g for k, g in self.target if k == "interval"]
        if kind == "interval":
            return interval_covered(geom[0], geom[1], segs)
        return any(g == geom for k, g in self.target if k == "corner") or any(point_on(geom, a, b) for a, b in segs)

    def lower_at(self, x: V, r: int, own: int) -> bool:
        """Leaving area piece ``own`` (rank r) at its vertex x leads only to lower ranks.

        Free directions must enter area pieces of rank < r (their tangent
        cones at x must cover them); if the cone can hit an obstacle at x the
        contact state there (the corner piece at a vertex of F, or the wall
        pieces through x) must have rank < r.
        """
        cones = []
        for i in self._index.near(x):
            pts, rr = self.areas[i]
            c = tangent_cone(x, pts)
            if c is None:
                continue
            cones.append(c)
            if i != own and not self.step_ok(r, True, rr, True) and arcs_meet(c, self.cone):
                return self.fail(f"at {fmt(x)} the cone can enter area piece {i} of rank {rr} >= {r}")
        blocked, _ = self.geo.blocked(x)
        if any(arcs_meet(self.cone, b) for b in blocked):
            if self.geo.corner(x) is not None:
                if not any(c == x and self.step_ok(r, True, rr, True) for c, rr in self.corners):
                    return self.fail(f"at {fmt(x)} the part may hit a vertex with no corner piece of rank < {r}")
            elif not self.contact_at(x, r, True):
                return False
        if not pseudo_arcs_cover(self.cone, cones + blocked):
            return self.fail(f"at {fmt(x)} some cone direction leads outside the witness")
        return True

    def contact_at(self, x: V, r: int, prog: bool) -> bool:
        """Hitting a wall at its interior point x leads only into lower ranks."""
        here = self.segs_at(x)
        if not here:
            return self.fail(f"at {fmt(x)} the part may hit a wall with no wall piece")
        m = self.seg_motion(here[0])
        if m is None:
            p, q, _ = self.segs[here[0]]
            return self.fail(f"interval {fmt(p)}-{fmt(q)} is not a C-surface")
        _, st, f, b, _, _ = m
        if st and not self.in_target("corner", x):
            return self.fail(f"at {fmt(x)} the part may stop outside the subgoal it must end in")
        for go, ahead in ((f, True), (b, False)):
            if go and not any(
                self.step_ok(r, prog, self.segs[j][2], self.seg_prog(j))
                and (self.segs[j][1] != x if ahead else self.segs[j][0] != x)
                for j in here
            ):
                return self.fail(f"at {fmt(x)} a slide enters no wall piece of rank < {r}")
        return True

    # -- the three kinds of pieces --------------------------------------------

    def check_area(self, i: int) -> bool:
        pts, r = self.areas[i]
        if not convex_ccw(pts):
            return self.fail(f"area piece {i} is not a convex counter-clockwise polygon")
        if not self.geo.free_polygon(pts):
            return self.fail(f"area piece {i} is not in free space")
        if i in self.absorbing["area"]:
            return self.absorbed(pts, f"area piece {i}")  # the motion ends here: no exits to check
        if not self.velocity_recognized("area", pts, f"area piece {i}"):
            return False
        n = len(pts)
        for k in range(n):
            a, b = pts[k], pts[(k + 1) % n]
            m = (b[1] - a[1], a[0] - b[0])  # outward normal
            if not self.exits(m):
                continue
            j = self.edge_owner.get((b, a))
            if j is not None:
                if not self.step_ok(r, True, self.areas[j][1], True):
                    return self.fail(f"area piece {i} (rank {r}) flows into piece {j} of rank {self.areas[j][1]}")
                continue
            walls = self._walls_below(r, a, b)
            if interval_covered(b, a, walls) or interval_covered(a, b, walls):
                continue
            return self.fail(f"area piece {i} may leave through edge {fmt(a)}-{fmt(b)} into nothing of lower rank")
        back_cone = ((self.cone[0] + 2) % 4, self.cone[1])
        for k in range(n):
            x = pts[k]
            own = tangent_cone(x, pts)
            if own is not None and pseudo_arc_within(self.cone, own):
                continue
            # The part reaches x from inside the piece only moving toward it.
            if own is None or arcs_meet(back_cone, own):
                if not self.lower_at(x, r, i):
                    return False
            elif self.start_at(x) and not self.start_state_at(x):
                return False
        return True

    def start_state_at(self, x: V) -> bool:
        """A start state resting at x is itself a state of the witness.

        It starts the motion there, so ranks do not matter; its contact state
        must have a piece (the corner at a vertex of F, the wall pieces on a
        wall) and every free direction must enter some area piece.
        """
        blocked, _ = self.geo.blocked(x)
        if any(arcs_meet(self.cone, b) for b in blocked):
            if self.geo.corner(x) is not None:
                if not any(c == x for c, _ in self.corners):
                    return self.fail(f"start state at the vertex {fmt(x)} has no corner piece")
            elif not self.segs_at(x):
                return self.fail(f"start state on a wall at {fmt(x)} has no wall piece")
        cones = [tangent_cone(x, self.areas[i][0]) for i in self._index.near(x)]
        if not pseudo_arcs_cover(self.cone, [c for c in cones if c is not None] + blocked):
            return self.fail(f"start state at {fmt(x)}: some cone direction leads outside the witness")
        return True

    def start_at(self, x: V) -> bool:
        if self._start_index is None:
            self._start_index = _BoxIndex(self.start_areas)
        return any(locate_convex(x, self.start_areas[i]) is not None for i in self._start_index.near(x))

    def check_segment(self, j: int) -> bool:
        p, q, r = self.segs[j]
        if not self.geo.in_box([p, q]):
            # Reaching the workspace box is failure: walls count only inside it.
            return self.fail(f"interval {fmt(p)}-{fmt(q)} leaves the workspace")
        m = self.seg_motion(j)
        if m is None:
            return self.fail(f"interval {fmt(p)}-{fmt(q)} is not a C-surface with free space on its left")
        if j in self.absorbing["interval"]:
            return self.absorbed([p, q], f"interval {fmt(p)}-{fmt(q)}")
        _, may_stop, f, b, lv, prog = m
        if not self.velocity_recognized("interval", (p, q, (may_stop, f, b, lv)), f"interval {fmt(p)}-{fmt(q)}"):
            return False
        if f and b:
            return self.fail(f"interval {fmt(p)}-{fmt(q)}: sliding both ways is possible")
        if may_stop and not self.in_target("interval", (p, q)):
            return self.fail(f"interval {fmt(p)}-{fmt(q)} may stop outside the subgoal it must end in")
        for end, go in ((q, f), (p, b)):
            if go and not self._continues(end, j):
                return False
        if lv:
            # Area edges that may be collinear with p→q (interval_covered ignores the rest).
            if self._edge_lines is None:
                self._edge_lines = _LineIndex((a, b) for _, a, b in self._edges)
            edges = [
                (a, b)
                for a, b, rr in (
                    (self._edges[e][1], self._edges[e][2], self.areas[self._edges[e][0]][1])
                    for e in self._edge_lines.candidates(p, q)
                )
                if self.step_ok(r, prog, rr, True)
            ]
            if not interval_covered(p, q, edges):
                return self.fail(f"interval {fmt(p)}-{fmt(q)}: leaving it enters nothing of lower rank")
        return True

    def _continues(self, end: V, j: int) -> bool:
        """A slide along wall piece j reaching ``end`` goes on into a lower-rank piece."""
        p, q, r = self.segs[j]
        prog = self.seg_prog(j)
        if self.geo.corner(end) is not None:
            if any(c == end and self.step_ok(r, prog, rr, True) for c, rr in self.corners):
                return True
            return self.fail(f"slide reaches the vertex {fmt(end)} with no corner piece of lower rank")
        # Not a vertex of F with one free wedge: the slide goes on straight only
        # if the wall itself does, i.e. the blocked directions at ``end`` are
        # exactly the half-plane behind the wall (where two obstacles merely
        # touch, free space opens below and the part leaves).
        arcs, _ = self.geo.blocked(end)
        behind = arc(neg(sub(q, p)), sub(q, p))
        if not arcs or not pseudo_arcs_cover(behind, arcs) or not all(pseudo_arc_within(a, behind) for a in arcs):
            return self.fail(f"slide reaches {fmt(end)}, where the wall does not go on straight")
        # The slide's direction at ``end``: the piece it goes on along must
        # start at ``end`` and lie beyond it (not overlap the piece behind).
        d = sub(q, p) if end == q else sub(p, q)
        for k in self.seg_lines().candidates(p, q):  # only those that may be collinear with p→q
            a, b, rr = self.segs[k]
            if (
                k != j
                and self.step_ok(r, prog, rr, self.seg_prog(k))
                and _collinear(p, q, a, b)
                and ((a == end and dot(sub(b, a), d) > 0) or (b == end and dot(sub(a, b), d) > 0))
            ):
                return True
        return self.fail(f"slide reaches {fmt(end)} with no wall piece of lower rank beyond it")

    def check_corner(self, k: int) -> bool:
        x, r = self.corners[k]
        if not self.geo.in_box([x]):
            return self.fail(f"corner {fmt(x)} lies outside the workspace")
        if k in self.absorbing["corner"]:
            return self.absorbed([x], f"corner {fmt(x)}")
        if not self.velocity_recognized("corner", x, f"corner {fmt(x)}"):
            return False
        c = self.geo.corner(x)
        if c is None:
            return self.fail(f"corner {fmt(x)} is not a vertex of free space with one free wedge")
        t1, t2, _, _ = c
        stops, back, fwd, free = self.corner_motion(c)
        if any(arcs_meet(self.cone, a) for a in stops) and not self.in_target("corner", x):
            return self.fail(f"corner {fmt(x)} may stop outside the subgoal it must end in")
        for go, direction in ((arcs_meet(self.cone, back), neg(t1)), (arcs_meet(self.cone, fwd), t2)):
            if go and not any(
                self.step_ok(r, True, rr, self.seg_prog(jj))
                and (
                    (a == x and cross(sub(b, a), direction) == 0 and dot(sub(b, a), direction) > 0)
                    or (b == x and cross(sub(a, b), direction) == 0 and dot(sub(a, b), direction) > 0)
                )
                for jj, (a, b, rr) in enumerate(self.segs)
            ):
                return self.fail(f"corner {fmt(x)}: a slide leads onto no wall piece of lower rank")
        if any(arcs_meet(self.cone, f) for f in free):
            near = [self.areas[i] for i in self._index.near(x)]
            for pts, rr in near:
                tc = tangent_cone(x, pts)
                if tc is not None and not self.step_ok(r, True, rr, True) and arcs_meet(tc, self.cone):
                    return self.fail(f"corner {fmt(x)}: leaving enters a piece of rank {rr} >= {r}")
            cones = [tangent_cone(x, pts) for pts, _ in near]
            blocked, _ = self.geo.blocked(x)
            if not pseudo_arcs_cover(self.cone, [c for c in cones if c is not None] + blocked):
                return self.fail(f"corner {fmt(x)}: some departure leads outside the witness")
        return True

    def corner_motion(self, corner: Tuple[V, V, Q, Q]):
        """(stops, slide back, slide on, free) arcs at a vertex of F (``Geometry.corner``), for this cone's stop speed."""
        t1, t2, mu_lo, mu_hi = corner
        return corner_arcs(t1, t2, mu_lo, stop_tangent(mu_hi, self.s), self.geo.tilt)

    def travel_bound(self) -> Tuple[Optional[Q], str]:
        """An upper bound on how far the part travels before the motion ends, in length units
        per unit nominal speed (so the time is at most this / V plus the stop rule's delays),
        or None with the reason.  Meaningful once :meth:`run` has held.

        φ(x) = b·x, b the cone's bisector, grows along every motion that is not over:
        in free flight at least min over the cone's edges e of b·e / |e| per unit speed;
        on a wall piece where the cone meets no stop arc the part slides at least k × s
        of the speed (that is what the stop arc leaves out), so at least k s b·t / |t| along
        its direction t, if b·t > 0; at a vertex it spends no time.  Where the cone
        meets both a stop arc and a slide or leave arc the part may creep, stopped and
        going by turns under a time-varying error, without the stop rule ever firing:
        no bound exists in the model (None).  Pieces where it surely sticks, and the
        absorbing ones, end the motion.  The states stay in the pieces, so the travel
        is at most (max φ − min φ over them) / (least rate).
        """
        b = self.bisector
        rates: List[Q] = []
        if any(i not in self.absorbing["area"] for i in range(len(self.areas))):
            rates.extend(dot(b, e) / _sqrt_upper(dot(e, e)) for e in self._cone_edges)
        for j, (p, q, _) in enumerate(self.segs):
            if j in self.absorbing["interval"]:
                continue
            m = self.seg_motion(j)
            if m is None:
                return None, f"the interval {fmt(p)}-{fmt(q)} is not a wall"
            wall, may_stop, fwd, back, leave, _ = m
            if may_stop and (fwd or back or leave):
                return None, (
                    f"on the wall at {fmt(p)}-{fmt(q)} the part may creep (stop and slide slowly by turns), "
                    "which a time-varying control error can keep up without the stop rule firing"
                )
            for go, t in ((fwd, sub(q, p)), (back, sub(p, q))):
                if not go:
                    continue
                bt = dot(b, t)
                if bt <= 0:
                    return None, f"a slide along {fmt(p)}-{fmt(q)} does not advance along the command"
                rates.append(self._slide_speed(t, sub(q, p), wall[1]) * bt / _sqrt_upper(dot(t, t)))
        for k, (x, _) in enumerate(self.corners):
            c = self.geo.corner(x)
            if k in self.absorbing["corner"] or c is None:
                continue
            stops, back_arc, fwd_arc, free = self.corner_motion(c)
            sticks = any(arcs_meet(self.cone, a) for a in stops)
            moves = (
                arcs_meet(self.cone, back_arc)
                or arcs_meet(self.cone, fwd_arc)
                or any(arcs_meet(self.cone, a) for a in free)
            )
            if sticks and moves:
                return None, f"at the vertex {fmt(x)} the part may creep (stop and slide slowly by turns)"
        if not rates:
            return Q(0), "the part does not move before it sticks"
        rate = min(rates)
        if not rate > 0:
            return None, "the part may not advance along the command"
        phis = (
            [dot(b, v) for pts, _ in self.areas for v in pts]
            + [dot(b, v) for p, q, _ in self.segs for v in (p, q)]
            + [dot(b, x) for x, _ in self.corners]
        )
        return (max(phis) - min(phis)) / rate, "every motion advances along the command until it ends"

    def _slide_speed(self, t: V, along: V, mu_hi: Q) -> Q:
        """A lower bound on the speed (per unit nominal speed) of a slide in direction ``t``
        on the wall ``along`` (free space on its left), where the cone meets no stop arc.

        Without tilt it is |u·t̂| − μ_max (−u·n̂) at the cone edge that pushes in deepest
        (a linear function's least value over an arc is at an end, and the part of the
        cone pushing in ends at an edge or at the tangent, where the speed is 1); at
        least k × s, which is what the stop arc leaves out; k × s alone with tilt.
        """
        floor = Q(self.s)
        if self.geo.tilt:
            return floor
        n = left(along)
        best: Optional[Q] = None
        for e in self._cone_edges:
            into = -dot(e, n)
            if into <= 0:
                continue  # this edge leaves the wall: the slide part ends at the tangent
            num = dot(e, t) - mu_hi * into
            if num <= 0:
                return floor
            lb = num / (_sqrt_upper(dot(e, e)) * _sqrt_upper(dot(t, t)))
            best = lb if best is None else min(best, lb)
        return floor if best is None else max(floor, best)

    def run(self, interrupt=None) -> bool:
        tick = interrupt or (lambda: None)

        def each(fn, n):
            for k in range(n):
                if k % 16 == 0:
                    tick()
                if not fn(k):
                    return False
            return True

        return (
            each(self.check_area, len(self.areas))
            and each(self.check_segment, len(self.segs))
            and each(self.check_corner, len(self.corners))
        )

    def _area_covered(self, g: List[V]) -> bool:
        """Free points of convex cell g lie in the area pieces (exact clipping).

        C-obstacle pieces and witness pieces are subtracted from g; what is
        left must have zero area.  That suffices: the pieces are closed, so
        their union covers the closure of g ∩ int(F), which is g ∩ F.
        """
        if self._cover_index is None:
            self._covers = [c for c, _ in self.geo.pieces] + [pts for pts, _ in self.areas]
            index = _BoxIndex(self._covers, self.geo.piece_boxes + self._index.boxes)
            # Snapped pieces overlap their neighbours (and obstacles) by slivers: made disjoint once.
            self._covers, self._cover_index = disjoint_parts(self._covers, index)
        if covered_by_partition(g, self._covers, self._cover_index):
            return True
        left_over = uncovered([g], self._covers, self._cover_index)
        if left_over is None:
            return True
        return self.fail(f"start cell region near {fmt(left_over[0])} is not covered by the witness")

    def covers(self, cells: Sequence[RegionCell], lra_timeout: float) -> bool:
        """Every consistent cell lies in the witness."""
        seg_list = [(a, b) for a, b, _ in self.segs]
        self.start_areas = [g for kind, g in cells if kind == "area"]
        for kind, g in cells:
            if kind == "corner":
                if not any(c == g for c, _ in self.corners) and not self.segs_at(g):
                    return self.fail(f"cell {fmt(g)} is not covered by the witness")
            elif kind == "interval":
                if not interval_covered(g[0], g[1], seg_list):
                    return self.fail(f"cell {fmt(g[0])}-{fmt(g[1])} is not covered by the witness")
                for end in g:
                    if self.geo.corner(end) is not None and not any(c == end for c, _ in self.corners):
                        return self.fail(f"the vertex {fmt(end)} of a cell has no corner piece")
            elif not self._area_covered(g):
                return False
        return True


#: Padding of the float candidate boxes, relative to the coordinates' magnitude
#: (plus one task length unit, for boxes at the origin): far beyond float
#: rounding (2^-53 relative), so no candidate of an exact test is left out.
BOX_PAD = 1e-9


def _padded_box(pts: Sequence[V]) -> Tuple[float, float, float, float]:
    """Float bounding box of a polygon, padded far beyond float rounding."""
    xs = [float(x) for x, _ in pts]
    ys = [float(y) for _, y in pts]
    pad = BOX_PAD * (1.0 + max(map(abs, xs + ys)))
    return (min(xs) - pad, min(ys) - pad, max(xs) + pad, max(ys) + pad)


class _BoxIndex:
    """Candidate polygons near a point: a float grid over padded bounding boxes.

    Only a filter: every candidate is then tested exactly, and the padding
    (far above float rounding) keeps every polygon containing the point
    among the candidates.
    """

    #: The grid has at most this many cells a side over all the boxes, and a box
    #: covering more than LARGE cells is kept apart and offered to every query,
    #: so that memory and time stay linear in the number of polygons whatever
    #: their sizes (a relative bound: no absolute length).
    SIDE = 2048
    LARGE = 256

    def __init__(self, polys: Sequence[Sequence[V]], boxes: Optional[List[tuple]] = None):
        # ``boxes``: the polygons' ``_padded_box``es, when the caller has them.
        self.boxes = [_padded_box(pts) for pts in polys] if boxes is None else boxes
        self.polys = polys
        self._exact: Dict[int, Tuple[Q, Q, Q, Q]] = {}
        self.h = 1.0
        if self.boxes:
            spans = sorted(max(b[2] - b[0], b[3] - b[1]) for b in self.boxes)
            extent = max(
                max(b[2] for b in self.boxes) - min(b[0] for b in self.boxes),
                max(b[3] for b in self.boxes) - min(b[1] for b in self.boxes),
            )
            self.h = max(spans[len(spans) // 2], extent / self.SIDE) or 1.0
        self.grid: Dict[Tuple[int, int], List[int]] = {}
        self.large: List[int] = []
        for i, b in enumerate(self.boxes):
            gx0, gy0, gx1, gy1 = self._cells(b)
            if (gx1 - gx0 + 1) * (gy1 - gy0 + 1) > self.LARGE:
                self.large.append(i)
                continue
            for gx in range(gx0, gx1 + 1):
                for gy in range(gy0, gy1 + 1):
                    self.grid.setdefault((gx, gy), []).append(i)

    def _cells(self, b) -> Tuple[int, int, int, int]:
        x0, y0, x1, y1 = b
        return (math.floor(x0 / self.h), math.floor(y0 / self.h), math.floor(x1 / self.h), math.floor(y1 / self.h))

    def near_box(self, pts: Sequence[V]) -> List[int]:
        xs = [float(x) for x, _ in pts]
        ys = [float(y) for _, y in pts]
        x0, y0, x1, y1 = min(xs), min(ys), max(xs), max(ys)
        gx0, gy0, gx1, gy1 = self._cells((x0, y0, x1, y1))
        out = set(self.large)
        if (gx1 - gx0 + 1) * (gy1 - gy0 + 1) > 4 * len(self.boxes):
            out.update(range(len(self.boxes)))
        else:
            for gx in range(gx0, gx1 + 1):
                for gy in range(gy0, gy1 + 1):
                    out.update(self.grid.get((gx, gy), []))
        return [
            i
            for i in out
            if not (self.boxes[i][2] < x0 or self.boxes[i][0] > x1 or self.boxes[i][3] < y0 or self.boxes[i][1] > y1)
        ]

    def exact_box(self, i: int) -> Tuple[Q, Q, Q, Q]:
        """Exact bounding box of polygon i (computed once)."""
        box = self._exact.get(i)
        if box is None:
            box = self._exact[i] = exact_box(self.polys[i])
        return box

    def near(self, p: V) -> List[int]:
        x, y = float(p[0]), float(p[1])
        cands = self.grid.get((math.floor(x / self.h), math.floor(y / self.h)), []) + self.large
        return [
            i for i in cands if self.boxes[i][0] <= x <= self.boxes[i][2] and self.boxes[i][1] <= y <= self.boxes[i][3]
        ]


def fmt(p: V) -> str:
    return f"({float(p[0]):.6g}, {float(p[1]):.6g})"


# ---------------------------------------------------------------------------
# Reading and validating the strategy, before any obligation
# ---------------------------------------------------------------------------

#: Strategy format versions the checker implements (absent or "" counts as "1").
FORMAT_VERSIONS = ("", "1")
#: Predicate kinds the checker implements: STICK, and UNSPECIFIED, which is how
#: proto3 reads an absent kind (absent counts as STICK, as for the executor).
STICK_KINDS = (model.PredicateKind.UNSPECIFIED, model.PredicateKind.STICK)
#: What the executor uses when a STICK predicate omits its numbers (or gives
#: 0, which proto3 cannot tell from absent)
#: (finemotion.executor.DEFAULT_SPEED_THRESHOLD / DEFAULT_SETTLE_TIME; a test keeps them equal).
EXECUTOR_SPEED_THRESHOLD = 0.05
EXECUTOR_SETTLE_TIME = 0.2
#: The executor's acceleration time when ``assumptions.accelerationTime`` is 0
#: or absent (finemotion.executor.DEFAULT_ACCELERATION_TIME; a test keeps them equal).
EXECUTOR_ACCELERATION_TIME = 0.1
#: Shortest settle time accepted: the executor ends a motion once the low
#: speed has lasted settle − 1e-12 s, so a shorter one fires at any speed.
MIN_SETTLE_TIME = 1e-9
#: Longest exact-number string ("p/q" or decimal) accepted, in characters.
MAX_RATIONAL_CHARS = 4000
#: Longest list accepted anywhere in a strategy (a sanity bound of the checker's own).
MAX_LIST = 200_000
#: Coordinates must lie within this factor of the task's extent.
MAX_COORD_FACTOR = 1e6
#: Longest ``failure`` text of a failed region (characters).
MAX_FAILURE_TEXT = 1000
#: Invalid fields listed in a certificate (the rest are counted).
MAX_LISTED_PROBLEMS = 20

#: An exact number: an integer, a decimal or "p/q" with q > 0 (no exponents, signs or spaces elsewhere).
_EXACT_RE = re.compile(r"-?[0-9]+(?:/[0-9]*[1-9][0-9]*|\.[0-9]+)?")

_NO_ASSUMPTIONS = model.ModelAssumptions()
_NO_PREDICATE = model.TerminationPredicate()


def _or_default(x: float, default: float) -> float:
    """``x``, or ``default`` where x is proto3's default +0.0 (absent from the canonical JSON).

    -0.0 is written out by protobuf, so it is a value, not an absence.
    """
    return default if x == 0 and math.copysign(1.0, x) > 0 else x


def speed_threshold(pred: Optional[model.TerminationPredicate]) -> float:
    """A STICK predicate's speed threshold as the executor reads it (0 or absent: its default)."""
    return _or_default((pred or _NO_PREDICATE).speed_threshold, EXECUTOR_SPEED_THRESHOLD)


def settle_time(pred: Optional[model.TerminationPredicate]) -> float:
    """A STICK predicate's settle time as the executor reads it (0 or absent: its default)."""
    return _or_default((pred or _NO_PREDICATE).settle_time, EXECUTOR_SETTLE_TIME)


def cone_widening(assumptions: Optional[model.ModelAssumptions]) -> float:
    """The strategy's stated cone widening η (radians; 0 or absent: ``DEFAULT_WIDENING``)."""
    return _or_default((assumptions or _NO_ASSUMPTIONS).cone_widening, DEFAULT_WIDENING)


def level_number(level: model.Level, index: int, n_levels: int) -> int:
    """The label of the level at ``index`` of ``n_levels``: its ``level`` number, or,
    when that is 0 (absent), its place in the order L … 1 (levels are read in order)."""
    return level.level or n_levels - index


def _path(field: str) -> str:
    """A model error's field path in the checker's style (``levels[0].direction``, not ``strategy.levels…``)."""
    return field[len("strategy.") :] if field.startswith("strategy.") else field


def _read(strategy) -> Tuple[Optional[model.Strategy], List[Tuple[str, str]]]:
    """The typed strategy to decide, read strictly, or the (field path, reason) that stops it.

    A dict is read with ``model.Strategy.from_dict`` (proto3 JSON: every
    type checked, the field named).  Its keys must be the lowerCamelCase
    JSON names: protobuf and finemotion.model also accept the proto names,
    but a robot-side reader of the raw JSON that knows only the JSON names
    would run other numbers than the ones proved.  A ``model.Strategy`` was
    built in-process, where nothing checks the types of a dataclass's
    fields, so it is re-read from its canonical JSON.
    """
    built = isinstance(strategy, model.Strategy)
    try:
        raw = strategy.to_dict() if built else strategy
    except (TypeError, ValueError, AttributeError) as err:  # a field of the wrong type
        return None, [("strategy", f"not a well-formed model.Strategy: {type(err).__name__}: {err}")]
    try:
        typed = model.Strategy.from_dict(raw)
    except model.ModelError as err:
        return None, [(_path(err.field), err.reason)]
    alias = "" if built else model.proto_name_field(raw)  # to_dict writes lowerCamelCase only
    if alias:
        return None, [
            (alias, "field names must be proto3 JSON's lowerCamelCase (a reader of the raw JSON may know only those)")
        ]
    return typed, []


class _Validator:
    """Collects (field path, reason) for every value of a typed strategy the checker may not use.

    The model has checked every type (messages, lists, numbers, booleans,
    strings, int32 ranges, enum names); what is left are the values, against
    the task.  Like proto3, a number 0 is the same as absent.
    """

    def __init__(self, task: Task):
        self.task = task
        self.problems: List[Tuple[str, str]] = []
        ext = max([abs(float(v)) for v in task.workspace] + [1.0, float(task.sensing_bound)])
        self.max_coord = MAX_COORD_FACTOR * ext
        # With a declared time constant: the longest acceleration time any predicate's threshold needs, and where.
        self.accel_need: Tuple[float, str] = (0.0, "")

    def bad(self, path: str, reason: str) -> None:
        self.problems.append((path, reason))

    def entries(self, items: Sequence, path: str) -> Sequence:
        """A repeated field, or nothing when it is longer than MAX_LIST (named)."""
        if len(items) > MAX_LIST:
            self.bad(path, f"has {len(items)} entries, more than the checker's limit {MAX_LIST}")
            return ()
        return items

    def finite(self, x: float, path: str) -> Optional[float]:
        if not math.isfinite(x):
            self.bad(path, f"must be a finite number, got {x!r}")
            return None
        return x

    def within(self, x: float, path: str, ok: bool, reason: str) -> None:
        """A finite ``x`` must satisfy ``ok``; ``reason`` says what the range is."""
        if self.finite(x, path) is not None and not ok:
            self.bad(path, f"{reason}, got {x!r}")

    def coord(self, x: float, path: str) -> Optional[float]:
        v = self.finite(x, path)
        if v is not None and abs(v) > self.max_coord:
            self.bad(path, f"{v!r} is beyond the task's extent × {MAX_COORD_FACTOR:g}")
            return None
        return v

    def vec(self, v: Optional[model.Vec2], path: str) -> Optional[Tuple[float, float]]:
        v = v or _ORIGIN
        x, y = self.coord(v.x, f"{path}.x"), self.coord(v.y, f"{path}.y")
        return None if x is None or y is None else (x, y)

    def exact(self, e: model.ExactPoint, path: str) -> Optional[V]:
        """An ExactPoint: both coordinates decimal or "p/q" strings of bounded length."""
        out = []
        for k, s in (("x", e.x), ("y", e.y)):
            p = f"{path}.{k}"
            if not s:
                self.bad(p, 'required: an exact number as a string (decimal or "p/q")')
                return None
            if len(s) > MAX_RATIONAL_CHARS:
                self.bad(p, f"exact number of {len(s)} characters, more than {MAX_RATIONAL_CHARS}")
                return None
            if not _EXACT_RE.fullmatch(s):
                self.bad(p, f'not a decimal or "p/q" number: {s[:40]!r}')
                return None
            q = Q(s)
            if abs(q) > self.max_coord:
                self.bad(p, f"{float(q):.6g} is beyond the task's extent × {MAX_COORD_FACTOR:g}")
                return None
            out.append(q)
        return (out[0], out[1])

    def agrees(self, exact: Optional[V], double: Optional[Tuple[float, float]], path: str) -> None:
        """An exact point and the double stated for it differ by at most an ulp per coordinate."""
        if exact is None or double is None:
            return
        for q, d, k in zip(exact, double, "xy"):
            if abs(q - Q(d)) > Q(math.ulp(d)):
                self.bad(
                    f"{path}.{k}", f"exact value {float(q)!r} disagrees with its double {d!r} by more than rounding"
                )

    def polygon(self, poly: Optional[model.Polygon], path: str) -> None:
        pts = self.entries(poly.points if poly is not None else (), f"{path}.points")
        if len(pts) < 3:
            self.bad(f"{path}.points", f"a polygon needs at least 3 points, got {len(pts)}")
        for i, p in enumerate(pts):
            self.vec(p, f"{path}.points[{i}]")

    def area(self, a: model.Area, path: str) -> None:
        self.polygon(a.exterior, f"{path}.exterior")
        for i, h in enumerate(self.entries(a.holes, f"{path}.holes")):
            self.polygon(h, f"{path}.holes[{i}]")

    def region(self, r: Optional[model.Region], path: str) -> int:
        """A Region message; returns its number of pieces (as region_cells reads them)."""
        r = r or _NO_REGION
        intervals = self.entries(r.intervals, f"{path}.intervals")
        for i, s in enumerate(intervals):
            sp = f"{path}.intervals[{i}]"
            a, b = self.vec(s.a, f"{sp}.a"), self.vec(s.b, f"{sp}.b")
            if (s.exact_a is None) != (s.exact_b is None):
                self.bad(sp, "exactA and exactB must be given together")
            elif s.exact_a is not None:
                self.agrees(self.exact(s.exact_a, f"{sp}.exactA"), a, f"{sp}.exactA")
                self.agrees(self.exact(s.exact_b, f"{sp}.exactB"), b, f"{sp}.exactB")
        corners = self.entries(r.corners, f"{path}.corners")
        doubles = [self.vec(c, f"{path}.corners[{i}]") for i, c in enumerate(corners)]
        exact = self.entries(r.exact_corners, f"{path}.exactCorners")
        if exact and len(exact) != len(corners):
            self.bad(f"{path}.exactCorners", f"{len(exact)} exact corners for {len(corners)} corners")
        elif exact:
            for i, (e, d) in enumerate(zip(exact, doubles)):
                self.agrees(self.exact(e, f"{path}.exactCorners[{i}]"), d, f"{path}.exactCorners[{i}]")
        areas = self.entries(r.areas, f"{path}.areas")
        for i, a in enumerate(areas):
            self.area(a, f"{path}.areas[{i}]")
        return len(intervals) + len(corners) + len(areas)

    def predicate(self, p: Optional[model.TerminationPredicate], path: str, last: bool = True) -> None:
        p = p or _NO_PREDICATE
        if p.kind is model.PredicateKind.POSITION:
            self.position(p, path, last)
        elif p.kind is model.PredicateKind.VELOCITY:
            self.velocity(p, path, last)
        elif p.kind is model.PredicateKind.TIME:
            self.time(p, path, last)
        elif p.kind not in STICK_KINDS:
            self.bad(
                f"{path}.kind",
                f"predicate kind {p.kind.value!r} is not implemented by the checker (STICK, POSITION, VELOCITY "
                "and TIME)",
            )
        s = speed_threshold(p)
        self.free_flight_moves(s, f"{path}.speedThreshold")
        eps_s = self.task.eps_s
        if eps_s is not None and 0 < s < 1:
            k = self.task.options.stop_speed_margin
            self.within(
                s,
                f"{path}.speedThreshold",
                eps_s < s and eps_s <= (k - 1) * s,
                f"must exceed the task's velocity sensing error {eps_s!r} and be at least it / (stopSpeedMargin - 1) "
                "(the stop rule reads the observed speed: it must fire at rest and never on a slide faster than "
                "stopSpeedMargin x the threshold)",
            )
        self.within(
            s,
            f"{path}.speedThreshold",
            0 < s < 1,
            "must lie strictly between 0 and 1 (a fraction of the nominal speed; 0 or absent: "
            f"the executor's {EXECUTOR_SPEED_THRESHOLD})",
        )
        t, most = settle_time(p), self.task.options.settle_time
        need = self.dynamics_need(s) if 0 < s < 1 else 0.0
        self.within(
            t,
            f"{path}.settleTime",
            max(MIN_SETTLE_TIME, need) <= t <= most,
            f"must lie in [{max(MIN_SETTLE_TIME, need):g}, {most!r}] (at most the task's settleTime"
            + (f"; at least {ACCELERATION_MARGIN:g} t_s for the task's timeConstant" if need else "")
            + f"; 0 or absent: the executor's {EXECUTOR_SETTLE_TIME})",
        )
        if need > self.accel_need[0]:
            self.accel_need = (need, path)
        d = self.finite(p.max_duration, f"{path}.maxDuration")
        if d and p.kind is not model.PredicateKind.TIME:
            self.bad(f"{path}.maxDuration", f"only a TIME predicate has a duration (got {d!r}; 0 or absent)")
        if p.goal is not None and p.kind not in (model.PredicateKind.POSITION, model.PredicateKind.TIME):
            self.polygon(p.goal, f"{path}.goal")

    def velocity(self, p: model.TerminationPredicate, path: str, last: bool) -> None:
        """A VELOCITY predicate: on any motion (it ends in the next level's cells or the goal
        like any other), a task that declares velocity sensing and no time constant, a finite
        axis within ±4π and a finite interval (docs/DESIGN.md §3.8)."""
        if self.task.eps_s is None:
            self.bad(
                f"{path}.kind",
                "a VELOCITY predicate needs the task's uncertainty.velocitySensing (the observed velocity's error)",
            )
        if self.task.options.time_constant:
            self.bad(
                f"{path}.kind",
                "a VELOCITY predicate is not checked under a declared timeConstant (the velocity transients of a "
                "part with mass are outside the model)",
            )
        if self.task.speed_floor < 1:
            self.bad(f"{path}.kind", "a VELOCITY predicate is not checked with a speed error (uncertainty.speedMin)")
        ax = self.finite(p.velocity_axis, f"{path}.velocityAxis")
        if ax is not None and abs(ax) > MAX_DIRECTION:
            self.bad(f"{path}.velocityAxis", f"{ax!r} lies beyond ±4π")
        lo = self.finite(p.velocity_min, f"{path}.velocityMin")
        hi = self.finite(p.velocity_max, f"{path}.velocityMax")
        for x, name in ((lo, "velocityMin"), (hi, "velocityMax")):
            if x is not None and abs(x) > MAX_VELOCITY_BOUND:
                self.bad(f"{path}.{name}", f"{x!r} lies beyond ±{MAX_VELOCITY_BOUND} (fractions of the nominal speed)")
        if lo is not None and hi is not None and not lo <= hi:
            self.bad(f"{path}.velocityMax", f"must not be below velocityMin ({lo!r}), got {hi!r}")
        if p.goal is not None or p.ball_radius:
            self.bad(f"{path}.goal", "a VELOCITY predicate has no polygon or ball radius")

    def free_flight_moves(self, s: float, path: str) -> None:
        """With a speed error (speedMin σ), a stop threshold s must leave free flight at σ × the
        nominal speed faster than k × s (k the stop margin), as the task's own must
        (docs/DESIGN.md §3.11): else the stop rule may end a motion in mid-air."""
        sigma = self.task.speed_min
        if sigma is None or not 0 < s < 1:
            return
        k = max(self.task.options.stop_speed_margin, 1.0)
        self.within(
            s,
            path,
            may_end_speed(s, k) <= sigma,
            f"must be at most speedMin / stopSpeedMargin = {sigma / k:g} (free flight at speedMin x the nominal "
            "speed must not read as stopped)",
        )

    def time(self, p: model.TerminationPredicate, path: str, last: bool) -> None:
        """A TIME predicate (docs/DESIGN.md §3.11): on the last motion, a task that declares its
        speed error (speedMin) and no time constant, a duration in (0, MAX_TIME_DURATION] s."""
        if not last:
            self.bad(
                f"{path}.kind",
                "a TIME predicate is checked only on the last motion (where the place it fires must lie in the goal)",
            )
        if self.task.speed_min is None:
            self.bad(f"{path}.kind", "a TIME predicate needs the task's uncertainty.speedMin (how well speed is held)")
        if self.task.options.time_constant:
            self.bad(
                f"{path}.kind",
                "a TIME predicate is not checked under a declared timeConstant (a part with mass lags and coasts)",
            )
        d = self.finite(p.max_duration, f"{path}.maxDuration")
        if d is not None and not 0 < d <= MAX_TIME_DURATION:
            self.bad(f"{path}.maxDuration", f"must lie in (0, {MAX_TIME_DURATION:g}] seconds, got {d!r}")
        if p.goal is not None or p.ball_radius:
            self.bad(f"{path}.goal", "a TIME predicate has no polygon or ball radius")

    def position(self, p: model.TerminationPredicate, path: str, last: bool) -> None:
        """A POSITION predicate: on the last motion, a simple polygon, a ball of at least the sensing bound."""
        if not last:
            self.bad(
                f"{path}.kind",
                "a POSITION predicate is checked only on the last motion (where its polygon must lie in the goal)",
            )
        if p.goal is None:
            self.bad(f"{path}.goal.points", "a POSITION predicate needs its polygon (at least 3 points)")
            return
        self.polygon(p.goal, f"{path}.goal")
        n_bad = len(self.problems)
        pts = [(Q(q.x), Q(q.y)) for q in p.goal.points if math.isfinite(q.x) and math.isfinite(q.y)]
        if len(self.problems) == n_bad and len(pts) >= 3:
            try:
                if area2(pts) == 0:
                    raise ValueError("it has no area")
                # Simple as the task's polygons must be (no crossing, touching or spike);
                # shapely's triangulation may also not return on a tangled ring.
                ring = Polygon([(float(x), float(y)) for x, y in pts])
                if not ring.is_valid:
                    raise ValueError(shapely.is_valid_reason(ring))
                convex_parts(pts)
            except (
                Exception
            ) as err:  # shapely's GEOSException on a self-crossing ring, ValueError from the tiling check
                self.bad(f"{path}.goal", f"must be a simple polygon: {err}"[:200])
        rho = self.finite(p.ball_radius, f"{path}.ballRadius")
        if rho is not None and len(pts) == len(p.goal.points):
            need = position_ball_need(self.task, pts)
            self.within(
                rho,
                f"{path}.ballRadius",
                Q(rho) >= need and rho <= self.max_coord,
                f"must be at least {float(need):.9g} (the task's ε_c + tolerances.geometry, plus timeConstant × "
                f"the nominal speed for coasting, enlarged by a "
                f"relative {POSITION_BALL_SLACK_REL:g}, so that the predicate fires only inside its polygon)",
            )

    def dynamics_need(self, s: float) -> float:
        """``ACCELERATION_MARGIN`` × t_s for stop threshold ``s`` under the task's time constant (0: none declared)."""
        return ACCELERATION_MARGIN * threshold_time(self.task.options.time_constant, s)

    def acceleration(self, a: Optional[model.ModelAssumptions], path: str) -> None:
        """The strategy's acceleration time against the task's and every predicate's threshold.

        The executor arms a STICK predicate by time this long after the
        command.  It must be the task's: not shorter, which validation keeps
        at least 2 t_s for the task's threshold, and not longer, since a
        motion that sticks at once ends only after it and the settle time
        (as the settle time is at most the task's).  Under a declared time
        constant it must also be at least 2 t_s for the largest threshold
        any predicate uses.
        """
        x = _or_default((a or _NO_ASSUMPTIONS).acceleration_time, EXECUTOR_ACCELERATION_TIME)
        task_time = self.task.options.acceleration_time
        need, where = self.accel_need
        self.within(
            x,
            f"{path}.accelerationTime",
            x == task_time and need <= x,
            f"must be the task's accelerationTime {task_time!r}"
            + (
                f", which is shorter than {need:.6g} s ({ACCELERATION_MARGIN:g} t_s for the threshold of {where})"
                if need > task_time
                else ""
            )
            + f" (0 or absent: the executor's {EXECUTOR_ACCELERATION_TIME})",
        )

    def assumptions(self, a: Optional[model.ModelAssumptions], path: str) -> None:
        a = a or _NO_ASSUMPTIONS
        task = self.task
        w = cone_widening(a)
        self.within(w, f"{path}.coneWidening", 0 <= w <= MAX_WIDENING, f"must lie in [0, {MAX_WIDENING}]")
        s = a.stop_speed_fraction
        self.within(s, f"{path}.stopSpeedFraction", 0 <= s < 1, "must lie in [0, 1)")
        if s:
            self.free_flight_moves(s, f"{path}.stopSpeedFraction")
        margin = a.stop_speed_margin
        self.within(
            margin, f"{path}.stopSpeedMargin", margin == 0 or 1 <= margin <= 10, "must be 0 (absent) or lie in [1, 10]"
        )
        t = a.settle_time
        need = self.dynamics_need(max(s, task.options.stop_speed_fraction)) if 0 <= s < 1 else 0.0
        self.within(
            t,
            f"{path}.settleTime",
            t == 0 or need <= t <= task.options.settle_time,
            f"must be 0 or lie in [{need:g}, {task.options.settle_time!r}] (at most the task's settleTime"
            + (f"; at least {ACCELERATION_MARGIN:g} t_s for the task's timeConstant" if need else "")
            + ")",
        )
        # The speed the strategy is simulated at: one length unit per second
        # (docs/DESIGN.md §2.1).  No obligation depends on it (the model is
        # massless and the executor's threshold is a fraction of the robot's own
        # speed), but a strategy may not change what it means.
        unit = length_unit(task.workspace)
        n = _or_default(a.nominal_speed, unit)
        self.within(
            n, f"{path}.nominalSpeed", n == unit, f"must be the task's length unit per second, {unit!r}, or absent"
        )
        # The executor's boundary tolerance is a fraction of this one (recognition_ball).
        e = a.position_uncertainty
        self.within(
            e,
            f"{path}.positionUncertainty",
            0 <= e <= task.sensing_bound,
            f"must lie in [0, {task.sensing_bound!r}] (at most the task's ε_c + tolerances.geometry)",
        )
        # Records only (the checker uses the task's ε_v, μ and its own ball).
        for k, x in (("velocityAngle", a.velocity_angle), ("friction", a.friction)):
            self.within(x, f"{path}.{k}", x >= 0, "must not be negative")
        if not 0 <= a.ball_sides <= 1 << 20:
            self.bad(f"{path}.ballSides", f"must lie in [0, {1 << 20}], got {a.ball_sides}")
        cp = a.control_period
        self.within(
            cp,
            f"{path}.controlPeriod",
            0 <= cp <= MAX_CONTROL_PERIOD,
            f"must lie in [0, {MAX_CONTROL_PERIOD:g}] seconds (0 or absent: the executor's {EXECUTOR_CONTROL_PERIOD})",
        )

    def policy_region(self, pol: model.PolicyRegion, path: str, n_cells: int, below: int = 0) -> None:
        """``below``: how many levels follow this region's in the strategy."""
        skip = pol.skip_levels
        self.within(
            skip,
            f"{path}.skipLevels",
            0 <= skip <= below,
            f"must lie from 0 to {below} (the levels below this one)",
        )
        if skip and (pol.done or pol.failed):
            self.bad(f"{path}.skipLevels", "a done or failed region issues no motion to skip with")
        # POSITION and VELOCITY are proved against the goal: only a motion that ends in it may use them.
        last = skip >= below
        obs = self.entries(pol.observation, f"{path}.observation")
        if not obs:
            self.bad(f"{path}.observation", "a policy region needs at least one observation area")
        for i, a in enumerate(obs):
            self.area(a, f"{path}.observation[{i}]")
        th = self.finite(pol.direction, f"{path}.direction")
        if th is not None and abs(th) > MAX_DIRECTION:
            self.bad(
                f"{path}.direction",
                f"{th!r} lies beyond ±4π (the checker reduces directions only within ±{MAX_DIRECTION:.6f})",
            )
        si = pol.safe_interval or model.SafeInterval()
        self.finite(si.lo, f"{path}.safeInterval.lo")
        self.finite(si.hi, f"{path}.safeInterval.hi")
        self.within(pol.margin, f"{path}.margin", pol.margin >= 0, "must not be negative")
        if pol.done and pol.failed:
            self.bad(f"{path}.failed", "a region is done or failed, not both")
        if len(pol.failure) > MAX_FAILURE_TEXT:
            self.bad(f"{path}.failure", f"at most {MAX_FAILURE_TEXT} characters, got {len(pol.failure)}")
        if pol.failure and not pol.failed:
            self.bad(f"{path}.failure", "only a failed region says what failure it recognized")
        if not pol.done and not pol.failed:
            self.predicate(pol.predicate, f"{path}.predicate", last)
        position = (
            not pol.done
            and not pol.failed
            and (pol.predicate or _NO_PREDICATE).kind in (model.PredicateKind.POSITION, model.PredicateKind.VELOCITY)
        )
        seen = set()
        for i, c in enumerate(self.entries(pol.consistent_cells, f"{path}.consistentCells")):
            cp = f"{path}.consistentCells[{i}]"
            if not 0 <= c < n_cells:
                self.bad(cp, f"index {c} is outside the level's {n_cells} cells")
            elif c in seen:
                self.bad(cp, f"cell {c} is listed twice")
            else:
                seen.add(c)
        pieces = pol.witness.pieces if pol.witness is not None else ()
        for i, piece in enumerate(self.entries(pieces, f"{path}.witness.pieces")):
            pp = f"{path}.witness.pieces[{i}]"
            pts = self.entries(piece.points, f"{pp}.points")
            if not pts:
                self.bad(f"{pp}.points", "a witness piece needs at least one point")
            for j, q in enumerate(pts):
                self.exact(q, f"{pp}.points[{j}]")
            if piece.absorbing and not position:
                self.bad(
                    f"{pp}.absorbing",
                    "only the witness of a POSITION or VELOCITY predicate can have absorbing pieces",
                )

    def strategy(self, s: model.Strategy) -> None:
        if s.format_version not in FORMAT_VERSIONS:
            self.bad(
                "formatVersion",
                f"format version {s.format_version!r} is not implemented by the checker "
                f"(it implements {FORMAT_VERSION!r})"[:200],
            )
        self.assumptions(s.assumptions, "assumptions")
        levels = self.entries(s.levels, "levels")
        if not levels:
            self.bad("levels", "a strategy needs at least one level")
        limit = self.task.options.max_motions
        # A level whose regions are all done or failed issues no motion (error detection's verdict).
        motions = sum(1 for lv in levels if any(not p.done and not p.failed for p in lv.policy))
        if limit > 0 and motions > limit:
            self.bad("levels", f"{motions} levels with motions, more than the task's maxMotions {limit}")
        for li, lv in enumerate(levels):
            lp = f"levels[{li}]"
            # The level number is a label (checker and executor read levels in order).
            n_sub = self.region(lv.subgoal, f"{lp}.subgoal")
            cells = self.entries(lv.cells, f"{lp}.cells")
            for ci, c in enumerate(cells):
                if self.region(c, f"{lp}.cells[{ci}]") == 0:
                    # An empty cell would make the level's obligations vacuous.
                    self.bad(f"{lp}.cells[{ci}]", "a cell must hold at least one place (interval, corner or area)")
            policy = self.entries(lv.policy, f"{lp}.policy")
            if not policy:
                self.bad(f"{lp}.policy", "a level needs at least one policy region")
            for ri, pol in enumerate(policy):
                self.policy_region(pol, f"{lp}.policy[{ri}]", len(cells) if cells else n_sub, len(levels) - li - 1)
            for name, x in (
                ("worstCaseSeconds", lv.worst_case_seconds),
                ("worstCaseToGoalSeconds", lv.worst_case_to_goal_seconds),
            ):
                self.within(x, f"{lp}.{name}", x >= 0, "must not be negative (0: not stated)")
        if s.goal is not None:
            self.region(s.goal, "goal")
        self.acceleration(s.assumptions, "assumptions")


def _read_and_validate(task: Task, strategy) -> Tuple[Optional[model.Strategy], List[Tuple[str, str]]]:
    """The typed strategy and every problem with it (no strategy when it cannot be read); never raises."""
    typed = None
    try:
        typed, problems = _read(strategy)
        if typed is not None:
            v = _Validator(task)
            v.strategy(typed)
            problems = v.problems
    except Exception as err:  # a validator bug must not let anything through
        problems = [("strategy", f"validation error: {type(err).__name__}: {err}")]
    return typed, problems


def validate_strategy(task: Task, strategy) -> List[Tuple[str, str]]:
    """Every strategy value the checker may not use, as (field path, reason).

    Run by :func:`check` before any obligation; a non-empty answer makes
    every obligation UNKNOWN.  ``strategy`` is a ``model.Strategy`` or its
    proto3 JSON dict, which is read with ``model.Strategy.from_dict`` (an
    unknown field, a wrong type or an int32 out of range is named; keys must
    be the lowerCamelCase names).  The checker trusts no number it is
    handed: doubles must be finite (coordinates within ``MAX_COORD_FACTOR``
    × the task's extent), directions within ±``MAX_DIRECTION``, the cone
    widening within [0, ``MAX_WIDENING``], exact numbers decimal or "p/q"
    strings of at most ``MAX_RATIONAL_CHARS`` characters that agree with
    the doubles stated for them to within an ulp, counts and indices within
    range (consistent cells: no duplicates), lists at most ``MAX_LIST``
    long, polygons with at least 3 points, witness pieces with at least one.
    The stop rule may be stricter than the task's options, never looser:
    STICK predicates only, speed thresholds in (0, 1) (the analysis uses the
    largest of them, the strategy's record and the task's), settle times in
    [``MIN_SETTLE_TIME``, the task's settleTime] (with a declared
    timeConstant, at least 2 t_s for their threshold), the acceleration
    time the task's (and at least 2 t_s for every threshold), no duration bound; at most
    the task's maxMotions levels; the format version implemented ("1";
    absent counts as "1").  As in proto3, a number 0 is the same as absent,
    and absent fields read as the executor reads them (a 0 threshold or
    settle time is the executor's default).  Never raises.
    """
    return _read_and_validate(task, strategy)[1]


def _problem_entry(path: str, reason: str, levels_n: int, t0: float) -> model.Obligation:
    """An UNKNOWN obligation for one invalid field, placed at the obligation it undermines."""
    m = re.match(r"levels\[(\d+)\](?:\.policy\[(\d+)\])?", path)
    level = levels_n - int(m.group(1)) if m else 0
    region = int(m.group(2)) if m and m.group(2) is not None else -1
    if ".predicate" in path:
        kind = Kind.TERMINATION
    elif ".direction" in path or ".witness" in path:
        kind = Kind.PRE_IMAGE
    elif ".consistentCells" in path:
        kind = Kind.RECOGNITION
    elif ".observation" in path or ".policy" in path:
        kind = Kind.POLICY_TOTALITY
    else:
        kind = Kind.COVERAGE
    return _entry(
        kind,
        level,
        region,
        Verdict.UNKNOWN,
        Method.EXACT_RATIONAL,
        t0,
        f"invalid strategy, no obligation decided: {path}: {reason}",
    )


def _invalid(
    strategy, typed: Optional[model.Strategy], problems: List[Tuple[str, str]], t0: float
) -> List[model.Obligation]:
    """The obligations of a strategy that did not validate: one UNKNOWN per invalid field (at most
    MAX_LISTED_PROBLEMS, the rest counted); nothing is decided."""
    if typed is not None:
        n_levels = len(typed.levels)
    else:  # unreadable: its levels list, if it has one, still places the problem
        raw = strategy.get("levels") if isinstance(strategy, dict) else None
        n_levels = len(raw) if isinstance(raw, list) else 0
    out = [_problem_entry(path, reason, n_levels, t0) for path, reason in problems[:MAX_LISTED_PROBLEMS]]
    if len(problems) > MAX_LISTED_PROBLEMS:
        out.append(
            _entry(
                Kind.COVERAGE,
                0,
                -1,
                Verdict.UNKNOWN,
                Method.EXACT_RATIONAL,
                t0,
                f"invalid strategy: {len(problems) - MAX_LISTED_PROBLEMS} more invalid fields not listed",
            )
        )
    return out


# ---------------------------------------------------------------------------
# Obligations
# ---------------------------------------------------------------------------


def _entry(
    kind: model.ObligationKind,
    level: int,
    region: int,
    verdict: model.Verdict,
    method: model.Method,
    t0: float,
    detail: str,
    counterexample: Optional[model.Counterexample] = None,
) -> model.Obligation:
    return model.Obligation(
        kind=kind,
        level=level,
        region=region,
        verdict=verdict,
        method=method,
        seconds=time.monotonic() - t0,
        detail=detail,
        counterexample=counterexample,
    )


def _z3_outside(
    geo: Geometry, cells, covers: List[List[V]], *, ball: Optional[List[V]], free_only: bool, timeout: float
):
    """Find a point of some cell (moved by a ball vector) outside every cover piece.

    Returns ("unsat", None) when none exists, ("sat", (cell, point, moved)) or
    ("unknown", reason).
    """
    z = LRA(timeout)
    p = (z.real("px"), z.real("py"))
    o = (z.real("ox"), z.real("oy"))
    choices = []
    for k, cell in enumerate(cells):
        choices.append(z.in_cell(p, cell, f"u{k}"))
    z.s.add(z.z3.Or(*choices) if choices else z.z3.BoolVal(False, z.ctx))
    if free_only:
        xmin, ymin, xmax, ymax = geo.box
        z.s.add(p[0] >= z.val(xmin), p[0] <= z.val(xmax), p[1] >= z.val(ymin), p[1] <= z.val(ymax))
        for poly, _ in geo.pieces:
            z.s.add(z.z3.Not(z.inside(p, poly, strict=True)))
    if ball is None:
        z.s.add(o[0] == p[0], o[1] == p[1])
    else:
        b = (z.real("bx"), z.real("by"))
        z.s.add(z.inside(b, ball) if len(ball) >= 3 else z.z3.And(b[0] == 0, b[1] == 0))
        z.s.add(o[0] == p[0] + b[0], o[1] == p[1] + b[1])
    for poly in covers:
        z.s.add(z.z3.Not(z.inside(o, poly)))
    res, m = z.check()
    if res == "sat":
        pt = (z.value(m, p[0]), z.value(m, p[1]))
        ob = (z.value(m, o[0]), z.value(m, o[1]))
        return "sat", (pt, ob)
    return res, m


def _cx(point: V, obs: Optional[V], failure: str) -> model.Counterexample:
    """The checker's own counterexample: the state (and observation) a failed check points at."""
    return model.Counterexample(
        start=model.Vec2(float(point[0]), float(point[1])),
        failure=failure,
        observations=() if obs is None else (model.Vec2(float(obs[0]), float(obs[1])),),
    )


class _Interrupted(Exception):
    pass


class _Context:
    """What every obligation of one check reads, and where its verdict goes.

    The task's exact geometry (C-obstacles, the rational sensing ball, the
    goal's convex parts), the analysis numbers the strategy may only make
    more conservative, the Z3 time limit, and the obligations decided so far.
    """

    def __init__(
        self,
        task: Task,
        strategy: model.Strategy,
        *,
        replay,
        timeout: float,
        termination,
        obligations: List[model.Obligation],
        margins: List[model.RegionMargin],
    ):
        self.task, self.replay, self._timeout = task, replay, timeout
        self.strategy = strategy
        self.termination = termination
        self.obligations = obligations
        #: Each commanded region's stated margin, proved or not (Certificate.margins).
        self.margins = margins
        #: (level, region) -> the proved motion's travel bound or None, and why (WitnessCheck.travel_bound).
        self.travel: Dict[Tuple[int, int], Tuple[Optional[Q], str]] = {}
        self.geo = Geometry(task)
        #: ε_c + δ: the placement tolerance δ displaces the whole fixture, which
        #: to the robot is a sensing bias (docs/DESIGN.md §3.2).
        self.sensing = Q(task.eps_c) + Q(task.tolerances.geometry)
        self.ball = ball_polygon(self.sensing)
        self.goal = convex_parts(task.goal)
        # Recognition also covers the executor's boundary tolerance (see recognition_ball).
        self.magnitude = observation_magnitude(strategy)
        self.rec_ball = recognition_ball(self.sensing, self.ball, self.magnitude)
        # The strategy's own numbers (validated) may only make the analysis
        # more conservative: the cone is widened by at least MIN_WIDENING, and
        # the stop threshold is the largest of the recorded one, the task's and
        # each region's predicate (what the executor will actually use).
        a = strategy.assumptions or _NO_ASSUMPTIONS
        self.eta = max(cone_widening(a), MIN_WIDENING)
        self.stop_speed = max(a.stop_speed_fraction, task.options.stop_speed_fraction)
        #: The stop rule's margin factor k: slides slower than k × the threshold
        #: may end a motion (the larger of the recorded one and the task's).
        self.stop_margin = max(a.stop_speed_margin, task.options.stop_speed_margin)

    def add(
        self,
        kind: model.ObligationKind,
        level: int,
        region: int,
        verdict: model.Verdict,
        method: model.Method,
        t0: float,
        detail: str,
    ) -> None:
        self.obligations.append(_entry(kind, level, region, verdict, method, t0, detail))

    def margin(self, level: int, region: int, margin: float, verdict: model.Verdict, detail: str) -> None:
        """Record whether a region's stated margin was proved (Certificate.margins)."""
        self.margins.append(
            model.RegionMargin(level=level, region=region, margin=margin, verdict=verdict, detail=detail)
        )

    def proved(
        self, kind: model.ObligationKind, level: int, region: int, method: model.Method, t0: float, detail: str
    ) -> None:
        self.add(kind, level, region, Verdict.PROVED, method, t0, detail)

    def failed(
        self,
        kind: model.ObligationKind,
        level: int,
        region: int,
        point: Optional[V],
        obs: Optional[V],
        why: str,
        t0: float,
        method: model.Method,
    ) -> None:
        """A check that did not prove its obligation: REFUTED if the replay turns the
        point into a failing execution, else UNKNOWN (with the point, if any)."""
        if self.replay is not None and point is not None:
            cex = self.replay(kind.name, level, region, point, obs)
            if cex:
                self.obligations.append(
                    _entry(
                        kind,
                        level,
                        region,
                        Verdict.REFUTED,
                        Method.SIMULATION,
                        t0,
                        why,
                        model.Counterexample.coerce(cex),
                    )
                )
                return
        self.obligations.append(
            _entry(
                kind,
                level,
                region,
                Verdict.UNKNOWN,
                method,
                t0,
                why,
                _cx(point, obs, why) if point is not None else None,
            )
        )

    @property
    def timeout(self) -> float:
        """The time limit of the next Z3 query: the per-query limit, or less when the
        termination condition's deadline is nearer (at least MIN_QUERY_SECONDS)."""
        if self.termination is None:
            return self._timeout
        return max(MIN_QUERY_SECONDS, min(self._timeout, self.termination.time_left()))

    def interrupt(self) -> None:
        """Stop between obligations once the termination condition holds."""
        if self.termination is not None and self.termination.should_stop():
            raise _Interrupted(self.termination.reason())


def check(
    task: Task, strategy, *, replay=None, timeout: float = 60.0, termination=None, robustness: bool = False
) -> model.Certificate:
    """Decide every obligation of docs/DESIGN.md §3 for ``strategy`` on ``task``.

    Every value the strategy supplies is read and validated against the task
    first (:func:`validate_strategy`); if anything is wrong no obligation is
    decided: each problem is an UNKNOWN obligation naming the field.
    ``termination`` (a :class:`finemotion.core.termination.Termination`: a
    deadline, a cancel) stops the check between obligations and bounds every
    Z3 query by the time left; whatever was not decided is UNKNOWN and the
    strategy is not certified.  An internal error in a check is recorded
    as UNKNOWN with its message, never raised, never certified.

    Parameters
    ----------
    task : finemotion.core.task.Task
    strategy : finemotion.model.Strategy or dict
        The strategy, or its proto3 JSON form (``finemotion.v1.Strategy``).
    replay : callable, optional
        ``replay(kind, level, region, point, observation) -> dict or None``:
        tries to turn a failed check into a concrete failing execution
        (a Counterexample dict).  Without a replay a failed check is UNKNOWN,
        never REFUTED.
    timeout : float
        Time limit for each Z3 query (seconds).
    termination : finemotion.core.termination.Termination, optional
        When to stop (never without one).
    robustness : bool
        Once certified, also find each level's robustness radius
        (:func:`robustness_radii`) and record it.

    Returns
    -------
    finemotion.model.Certificate
        ``finemotion.v1.Certificate``; its ``to_dict()`` is the proto3 JSON.
    """
    t_all = time.monotonic()
    typed, problems = _read_and_validate(task, strategy)
    if problems:
        return _certificate(task, typed, _invalid(strategy, typed, problems, t_all), t_all)
    assert typed is not None  # _read_and_validate names a problem whenever it has no strategy
    obligations: List[model.Obligation] = []
    margins: List[model.RegionMargin] = []
    if not typed.levels:  # refused by the validator; kept so that no strategy certifies vacuously
        obligations.append(
            _entry(Kind.COVERAGE, 0, -1, Verdict.UNKNOWN, Method.EXACT_RATIONAL, t_all, "strategy has no levels")
        )
    try:
        ctx = _Context(
            task,
            typed,
            replay=replay,
            timeout=timeout,
            termination=termination,
            obligations=obligations,
            margins=margins,
        )
        _check_levels(ctx, typed.levels)
    except _Interrupted as stop:
        obligations.append(
            _entry(
                Kind.COVERAGE,
                0,
                -1,
                Verdict.UNKNOWN,
                Method.EXACT_RATIONAL,
                t_all,
                f"check stopped ({stop}); remaining obligations not decided",
            )
        )
    except Exception as err:  # a malformed witness or strategy must never crash the caller
        obligations.append(
            _entry(
                Kind.COVERAGE,
                0,
                -1,
                Verdict.UNKNOWN,
                Method.EXACT_RATIONAL,
                t_all,
                f"checker error: {type(err).__name__}: {err}",
            )
        )
    cert = dataclasses.replace(_certificate(task, typed, obligations, t_all), margins=tuple(margins))
    if cert.certified:
        cert = dataclasses.replace(cert, execution=tuple(execution_bounds(ctx, typed)))
    if robustness and cert.certified:
        try:
            radii = robustness_radii(ctx, typed.levels)
        except _Interrupted:
            radii = []
        found = tuple(model.LevelRobustness(level=lv, radius=float(r)) for lv, r in radii)
        cert = dataclasses.replace(cert, robustness=found, seconds=time.monotonic() - t_all)
    return cert


def execution_bounds(ctx: _Context, strategy: model.Strategy) -> List[model.LevelTime]:
    """Per level (highest first), the worst-case execution time, proved or UNKNOWN (docs/checker.md §1).

    A commanded region's motion takes at most travel / V + accelerationTime +
    settleTime + one control period: V the strategy's nominal speed (the task's
    length unit per second),
    travel its witness's bound (:meth:`WitnessCheck.travel_bound`), then the
    stop rule arms at the latest after the acceleration time and fires a
    settle time after the part is at rest, seen within a control period.
    A level's bound is its slowest region's; from a level to the goal, the
    slowest region's plus the bound of the level its motion ends in (with
    skips).  The model's part is massless: with a declared timeConstant no
    bound is given.  Assumed: the executor is stepped at least every
    max(controlPeriod, 0.01 s) (it enforces controlPeriod only for POSITION
    and VELOCITY motions).
    """
    levels = strategy.levels
    n = len(levels)
    a = strategy.assumptions or _NO_ASSUMPTIONS
    # One length unit per second (docs/DESIGN.md §2.1), as the validator requires.
    speed = a.nominal_speed or length_unit(ctx.task.workspace)
    # A speed error (speedMin) lets the part move that much slower (docs/DESIGN.md §3.11).
    slowest = speed * ctx.task.speed_floor
    # The stop rule is seen at the executor's steps: at least every control period
    # (and every default period, which is what STICK motions are stepped at).
    step = max(a.control_period or EXECUTOR_CONTROL_PERIOD, EXECUTOR_CONTROL_PERIOD)
    fixed = (a.acceleration_time or EXECUTOR_ACCELERATION_TIME) + step
    massive = ctx.task.options.time_constant > 0
    own: List[Tuple[Optional[float], str]] = []
    for li, lv in enumerate(levels):
        level, why = level_number(lv, li, n), ""
        worst: Optional[float] = 0.0
        for ri, pol in enumerate(lv.policy):
            if pol.done or pol.failed:
                continue
            if (pol.predicate or _NO_PREDICATE).kind is model.PredicateKind.TIME and (level, ri) in ctx.travel:
                # Proved to end by its duration, at the first step after it (or sooner, stuck).
                worst = max(worst or 0.0, (pol.predicate or _NO_PREDICATE).max_duration + step)
                continue
            travel, reason = (
                (None, "a part with mass (timeConstant) is outside the bound's massless model")
                if massive
                else ctx.travel.get((level, ri), (None, "the motion was not proved"))
            )
            if travel is None:
                worst, why = None, f"region {ri}: {reason}"
                break
            worst = max(worst or 0.0, float(travel) / slowest + fixed + settle_time(pol.predicate))
        own.append((worst, why))
    to_goal: List[Optional[float]] = [None] * n
    for li in range(n - 1, -1, -1):
        total: Optional[float] = 0.0
        for pol in levels[li].policy:
            if pol.done or pol.failed:
                continue
            nxt = li + 1 + max(0, pol.skip_levels)
            rest = to_goal[nxt] if nxt < n else 0.0
            mine = own[li][0]
            if mine is None or rest is None or total is None:
                total = None
                break
            total = max(total, mine + rest)
        to_goal[li] = total
    out = []
    for li, lv in enumerate(levels):
        sec, why = own[li]
        proved = sec is not None and to_goal[li] is not None
        detail = (
            f"at most {sec:.4g} s for this level's motion, {to_goal[li]:.4g} s to the goal"
            if proved
            else why or "a level it leads to has no bound"
        )
        stated, note = stated_times(lv, sec if proved else None, to_goal[li] if proved else None)
        out.append(
            model.LevelTime(
                level=level_number(lv, li, n),
                seconds=sec or 0.0,
                to_goal_seconds=to_goal[li] or 0.0,
                nominal_speed=speed,
                verdict=Verdict.PROVED if proved else Verdict.UNKNOWN,
                detail=detail + note,
                stated_seconds=lv.worst_case_seconds,
                stated_to_goal_seconds=lv.worst_case_to_goal_seconds,
                stated=stated,
            )
        )
    return out


def stated_times(lv: model.Level, seconds: Optional[float], to_goal: Optional[float]) -> Tuple[Verdict, str]:
    """Whether the times a level states are backed by the proved ones (None: none proved).

    A stated time is an upper bound the strategy claims; it is proved when
    the checker's own upper bound is no longer.  A shorter one may still be
    true, so it is UNKNOWN, never REFUTED; no statement is UNSPECIFIED.
    """
    claims = [
        (what, stated, bound)
        for what, stated, bound in (
            ("this level's motion", lv.worst_case_seconds, seconds),
            ("the goal", lv.worst_case_to_goal_seconds, to_goal),
        )
        if stated > 0
    ]
    if not claims:
        return Verdict.UNSPECIFIED, ""
    short = [
        f"{stated:.6g} s for {what}, " + ("no bound proved" if bound is None else f"proved only {bound:.6g} s")
        for what, stated, bound in claims
        if bound is None or stated < bound
    ]
    if short:
        return Verdict.UNKNOWN, "; the strategy states " + " and ".join(short) + ": not backed"
    return Verdict.PROVED, "; the times the strategy states are backed"


#: The robustness radius is found to this fraction of itself (or of ε_c + δ).
ROBUSTNESS_PRECISION = Q(1, 20)
#: At most this many trials per level (doubling, then bisection).
ROBUSTNESS_TRIALS = 12


def _observation_checks_hold(ctx: _Context, levels: Sequence[model.Level], li: int, extra: Q) -> bool:
    """Level ``li``'s totality and recognition, decided again with the sensing ball
    of radius ε_c + δ + ``extra``: whether the level's policy regions also
    take observations that far off (its motions do not depend on the ball)."""
    saved = (ctx.sensing, ctx.ball, ctx.rec_ball, ctx.obligations, ctx.replay)
    try:
        ctx.sensing = saved[0] + extra
        ctx.ball = ball_polygon(ctx.sensing)
        ctx.rec_ball = recognition_ball(ctx.sensing, ctx.ball, ctx.magnitude)
        ctx.obligations, ctx.replay = [], None
        lv = levels[li]
        level = level_number(lv, li, len(levels))
        grouped = level_cells(lv)
        cells = [c for g in grouped for c in g]
        region_polys = [_areas(p.observation) for p in lv.policy]
        dil, rec_dil = _dilations(ctx, cells)
        _check_totality(ctx, level, cells, dil, [a for ps in region_polys for a in ps])
        for ri, pol in enumerate(lv.policy):
            mine, others = _consistent_split(pol, grouped)
            _check_recognition(ctx, level, ri, cells, mine, others, rec_dil, region_polys[ri])
        return all(o.verdict is Verdict.PROVED for o in ctx.obligations)
    finally:
        ctx.sensing, ctx.ball, ctx.rec_ball, ctx.obligations, ctx.replay = saved


def robustness_radii(ctx: _Context, levels: Sequence[model.Level]) -> List[Tuple[int, Q]]:
    """Per level, how much position error beyond ε_c + δ its policy regions tolerate.

    The radius r of level l is proved: with every observation of that level
    off by up to ε_c + δ + r, totality and recognition still hold exactly
    (the level's motions and the other levels are as certified).  Found by
    doubling from ε_c + δ (after one trial at a thousandth of it, which
    settles the common radius 0 at once), then bisection to
    :data:`ROBUSTNESS_PRECISION`, at most :data:`ROBUSTNESS_TRIALS` trials;
    the proved lower end is kept.
    """
    out = []
    xmin, ymin, xmax, ymax = ctx.geo.box
    side = max(xmax - xmin, ymax - ymin)
    for li, lv in enumerate(levels):
        ctx.interrupt()
        lo, hi = Q(0), None
        step = ctx.sensing if ctx.sensing > 0 else side / 1024
        # Where two regions meet at the edge of R ⊕ B no extra error is
        # tolerated at all: one trial at a thousandth of the step says so.
        if not _observation_checks_hold(ctx, levels, li, step / 1000):
            out.append((level_number(lv, li, len(levels)), Q(0)))
            continue
        trials = 1
        while trials < ROBUSTNESS_TRIALS:
            trials += 1
            r = step if hi is None else (lo + hi) / 2
            if _observation_checks_hold(ctx, levels, li, r):
                lo = r
                if hi is None:
                    if lo >= side:
                        break
                    step *= 2
            else:
                hi = r
            if hi is not None and hi - lo <= ROBUSTNESS_PRECISION * max(lo, ctx.sensing, side / 1024):
                break
        out.append((level_number(lv, li, len(levels)), lo))
    return out


def covered_tolerances(task: Task) -> Optional[model.CertifiedTolerances]:
    """The tolerance set the obligations were decided for, None for the nominal world."""
    if not task.has_tolerances:
        return None
    return model.CertifiedTolerances(
        geometry=task.tolerances.geometry,
        orientation=task.tolerances.orientation,
        friction=tuple(model.FrictionRange(min=o.mu_min, max=o.mu_max) for o in task.obstacles),
    )


def _certificate(
    task: Task, strategy: Optional[model.Strategy], obligations: List[model.Obligation], t_all: float
) -> model.Certificate:
    """The certificate: certified only when there are obligations and every one is PROVED."""
    return model.Certificate(
        format_version=FORMAT_VERSION,
        task_hash=strategy.task_hash if strategy is not None else "",
        strategy_hash=strategy_hash(strategy) if strategy is not None else "",
        checker_version=CHECKER_VERSION,
        z3_version=z3.get_version_string(),
        obligations=tuple(obligations),
        certified=bool(obligations) and all(o.verdict is Verdict.PROVED for o in obligations),
        seconds=time.monotonic() - t_all,
        tolerances=covered_tolerances(task),
        claim=strategy_claim(strategy),
    )


def strategy_claim(strategy: Optional[model.Strategy]) -> model.Claim:
    """What the obligations of ``strategy`` prove: the goal, or (with any failed
    region: error detection) the goal or a recognized failure (docs/DESIGN.md §3.7)."""
    failed = strategy is not None and any(pol.failed for lv in strategy.levels for pol in lv.policy)
    return model.Claim.GOAL_OR_RECOGNIZED_FAILURE if failed else model.Claim.GOAL


def level_cells(lv) -> List[List[RegionCell]]:
    """A level's cells, grouped as ``consistentCells`` indexes them: its
    ``cells`` when it lists any place, else one group per place of its
    subgoal.  The one reading of R^l, for the level itself and the level above.

    ``lv``: a ``model.Level`` or its proto3 JSON dict.
    """
    lv = model.Level.coerce(lv)
    grouped = [region_cells(r) for r in lv.cells]
    if any(grouped):
        return grouped
    return [[c] for c in region_cells(lv.subgoal or _NO_REGION)]


def _convex_areas(lv: model.Level, cells, region_polys: List[List[List[V]]]) -> bool:
    """Every area the level states (observation polygons, its cells' areas) is a convex
    counter-clockwise polygon without holes: the only areas the exact checks handle."""
    areas = (
        [a for ps in region_polys for a in ps]
        + _areas([x for r in lv.cells for x in r.areas])
        + [g for k, g in cells if k == "area"]
    )
    return all(convex_ccw(a) for a in areas)


def _check_levels(ctx: _Context, levels: Sequence[model.Level]) -> None:
    """Decide the obligations of every level, top (l = L) first (docs/DESIGN.md §3.1–§3.5)."""
    for li, lv in enumerate(levels):
        ctx.interrupt()
        t0 = time.monotonic()
        level = level_number(lv, li, len(levels))
        grouped = level_cells(lv)
        cells = [c for g in grouped for c in g]
        region_polys = [_areas(p.observation) for p in lv.policy]
        if not _convex_areas(lv, cells, region_polys):
            ctx.add(
                Kind.POLICY_TOTALITY,
                level,
                -1,
                Verdict.UNKNOWN,
                Method.EXACT_RATIONAL,
                t0,
                "areas must be convex counter-clockwise polygons",
            )
            continue
        dil, rec_dil = _dilations(ctx, cells)
        if li == 0:
            _check_coverage(ctx, level, cells)
        _check_totality(ctx, level, cells, dil, [a for ps in region_polys for a in ps])
        for ri, pol in enumerate(lv.policy):
            ctx.interrupt()
            target, target_goal = motion_target(levels, li, pol, ctx.goal)
            mine, others = _consistent_split(pol, grouped)
            _check_recognition(ctx, level, ri, cells, mine, others, rec_dil, region_polys[ri])
            if pol.done:
                _check_done(ctx, level, ri, mine)
            elif pol.failed:
                ctx.proved(
                    Kind.TERMINATION,
                    level,
                    ri,
                    Method.EXACT_RATIONAL,
                    time.monotonic(),
                    "failed region: the executor stops here and reports a recognized failure "
                    "(claim: goal or recognized failure)",
                )
            else:
                _check_motion(ctx, level, ri, pol, mine, target, target_goal)


def _target_words(pol: model.PolicyRegion) -> str:
    """Where the region's motion must end, in words (obligation details)."""
    k = pol.skip_levels
    return "the next subgoal" if k <= 0 else f"the subgoal {k} level{'s' * (k != 1)} further down (it skips)"


def motion_target(levels: Sequence[model.Level], li: int, pol: model.PolicyRegion, goal):
    """Where the motion of policy region ``pol`` of ``levels[li]`` must end: ``(cells, None)``,
    the cells of the level its motion ends in (the next one's, or with ``skipLevels``
    = k the one k levels further down), or ``([], goal)`` after the last.

    The one reading of a region's target, for the checker and the witness builder.
    """
    nxt = li + 1 + max(0, pol.skip_levels)
    if nxt < len(levels):
        return [c for g in level_cells(levels[nxt]) for c in g], None
    return [], goal


def _dilations(ctx: _Context, cells) -> Tuple[List[List[V]], List[List[V]]]:
    """The cells dilated by the sensing ball and by the recognition ball (none at ε_c + δ = 0)."""
    if not ctx.sensing > 0:
        return [], []
    dil = [dilated(c, ctx.ball) for c in cells]
    return dil, dil if ctx.rec_ball is ctx.ball else [dilated(c, ctx.rec_ball) for c in cells]


def _consistent_split(pol: model.PolicyRegion, grouped) -> Tuple[list, list]:
    """A region's consistent cells, and the level's other cells."""
    listed = set(pol.consistent_cells)
    mine = [c for i in sorted(listed) if 0 <= i < len(grouped) for c in grouped[i]]
    others = [c for i, g in enumerate(grouped) if i not in listed for c in g]
    return mine, others


def _check_coverage(ctx: _Context, level: int, cells) -> None:
    """Coverage (docs/DESIGN.md §3.1): start ∩ F ⊆ R^L, by exact clipping (start minus the
    C-obstacles minus the top level's areas leaves nothing of positive area)."""
    t0 = time.monotonic()
    rest = uncovered(
        convex_parts(ctx.task.start), [c for c, _ in ctx.geo.pieces] + [g for k, g in cells if k == "area"]
    )
    if rest is None:
        ctx.proved(Kind.COVERAGE, level, -1, Method.EXACT_RATIONAL, t0, "start ∩ F lies in the top subgoal")
    else:
        pt = _centroid(rest)
        ctx.failed(
            Kind.COVERAGE,
            level,
            -1,
            pt,
            pt,
            f"start point {fmt(pt)} lies outside the top subgoal",
            t0,
            Method.EXACT_RATIONAL,
        )


def _check_totality(ctx: _Context, level: int, cells, dil: List[List[V]], policy: List[List[V]]) -> None:
    """Policy totality (docs/DESIGN.md §3.2): every observation of a state of R^l, R^l ⊕ B(ε_c),
    lies in some policy region of the level.

    With ε_c > 0 each dilated cell is clipped exactly against the regions
    (or, when the regions do not overlap, their areas inside it add up to
    its own); at ε_c = 0 Z3 looks for a point of R^l outside every region.
    """
    t0 = time.monotonic()
    res: str
    info: Any  # "sat": (state, observation); "unknown": Z3's reason
    if ctx.sensing > 0:
        gap = None
        # Rounded region outlines overlap by slivers: made disjoint once, the areas add up.
        parts, index = disjoint_parts(policy, _BoxIndex(policy))
        for k, (c, d) in enumerate(zip(cells, dil)):
            if k % 8 == 0:
                ctx.interrupt()
            if covered_by_partition(d, parts, index):
                continue
            rest = uncovered([d], parts, index)
            if rest is not None:
                gap = (_sample_point([c]), _centroid(rest))
                break
        res, info = ("unsat", None) if gap is None else ("sat", gap)
        method = Method.EXACT_RATIONAL
    else:
        res, info = _z3_outside(ctx.geo, cells, policy, ball=ctx.ball, free_only=False, timeout=ctx.timeout)
        method = Method.Z3_LRA
    if res == "unsat":
        ctx.proved(Kind.POLICY_TOTALITY, level, -1, method, t0, f"R^{level} ⊕ B(ε_c) lies in the policy regions")
    elif res == "sat":
        ctx.failed(
            Kind.POLICY_TOTALITY,
            level,
            -1,
            info[0],
            info[1],
            f"an observation near {fmt(info[1])} of a state near {fmt(info[0])} is in no policy region",
            t0,
            method,
        )
    else:
        ctx.add(Kind.POLICY_TOTALITY, level, -1, Verdict.UNKNOWN, method, t0, f"z3: {info}")


def _check_recognition(
    ctx: _Context, level: int, ri: int, cells, mine, others, rec_dil: List[List[V]], observation: List[List[V]]
) -> None:
    """Recognition (docs/DESIGN.md §3.5): no cell of R^l outside policy region ``ri``'s consistent
    cells can be observed in the region, so its motion was checked from every state its
    observation allows.

    The sensing ball is ``recognition_ball``'s, which also covers the
    executor's boundary tolerance.  With ε_c > 0: no such dilated cell meets
    an observation polygon (exact); at ε_c = 0, Z3.
    """
    t0 = time.monotonic()
    res: str
    info: Any  # "sat": (state, observation or None); "unknown": Z3's reason
    exact = ctx.sensing > 0
    if exact:
        others_i = [i for i in range(len(cells)) if cells[i] not in mine]
        near = _BoxIndex([rec_dil[i] for i in others_i])
        hit = next(
            (cells[others_i[k]] for a in observation for k in near.near_box(a) if closed_meet(rec_dil[others_i[k]], a)),
            None,
        )
        res, info = ("unsat", None) if hit is None else ("sat", (_sample_point([hit]), None))
    else:
        res, info = _z3_inside_any(ctx.geo, others, observation, ctx.rec_ball, ctx.timeout)
    method = Method.EXACT_RATIONAL if exact else Method.Z3_LRA
    if res == "unsat":
        ctx.proved(Kind.RECOGNITION, level, ri, method, t0, "every cell the observation allows was checked")
    elif res == "sat":
        ctx.failed(
            Kind.RECOGNITION,
            level,
            ri,
            info[0],
            info[1],
            f"a state near {fmt(info[0])} can be observed in this region but was not checked",
            t0,
            method,
        )
    else:
        ctx.add(Kind.RECOGNITION, level, ri, Verdict.UNKNOWN, Method.Z3_LRA, t0, f"z3: {info}")


def _check_done(ctx: _Context, level: int, ri: int, mine) -> None:
    """Termination of a "done" region (docs/DESIGN.md §3.4): every free point of its consistent
    cells lies in the goal — Z3."""
    t0 = time.monotonic()
    res, info = _z3_outside(ctx.geo, mine, ctx.goal, ball=None, free_only=True, timeout=ctx.timeout)
    if res == "unsat":
        ctx.proved(Kind.TERMINATION, level, ri, Method.Z3_LRA, t0, "every consistent cell lies in the goal")
        return
    why = f"{fmt(info[0])} is consistent but not in the goal" if res == "sat" else f"z3: {info}"
    ctx.failed(Kind.TERMINATION, level, ri, info[0] if res == "sat" else None, None, why, t0, Method.Z3_LRA)


def _check_motion(
    ctx: _Context, level: int, ri: int, pol: model.PolicyRegion, mine, target, target_goal: Optional[List[List[V]]]
) -> None:
    """Pre-image and termination of a commanded region (docs/DESIGN.md §3.3, §3.4).

    The region's ranked witness must cover its consistent cells and pass the
    local checks of :class:`WitnessCheck` for the rational cone that contains
    K(θ) (``cone_of``) and the largest stop threshold the executor may use:
    then every motion from those cells stops, only in R^(l−1) (or the goal),
    and the STICK predicate fires there.  Termination depends on the
    pre-image: it is PROVED with it, UNKNOWN otherwise.
    """
    t0 = time.monotonic()
    pred = pol.predicate or _NO_PREDICATE
    position = pred.kind is model.PredicateKind.POSITION
    by_velocity = pred.kind is model.PredicateKind.VELOCITY
    if pred.kind is model.PredicateKind.TIME:
        _check_time_motion(ctx, level, ri, pol, mine, target_goal)
        return
    if pred.kind not in STICK_KINDS and not position and not by_velocity:  # refused by the validator
        ctx.add(
            Kind.TERMINATION,
            level,
            ri,
            Verdict.UNKNOWN,
            Method.EXACT_RATIONAL,
            t0,
            f"predicate {pred.kind.value} is not supported by the checker",
        )
        return
    depends = "depends on the pre-image obligation"
    try:
        cone = cone_of(pol.direction, ctx.task.eps_v, ctx.eta)
    except (ValueError, ArithmeticError) as err:
        ctx.add(Kind.PRE_IMAGE, level, ri, Verdict.UNKNOWN, Method.EXACT_RATIONAL, t0, str(err))
        ctx.add(Kind.TERMINATION, level, ri, Verdict.UNKNOWN, Method.EXACT_RATIONAL, t0, depends)
        return
    fires_in_goal = _fires_in_goal(ctx, pred) if position else True
    wc, widened = _motion_check(ctx, level, ri, pol, cone, mine, target, target_goal)
    if wc.holds:
        # Proved for the widened cone, the motion of the command itself stays in the same
        # pieces; its own, narrower cone moves it faster along its own bisector.
        own = _witness_check(ctx, pol, cone, pol.witness, target, target_goal) if widened else wc
        ctx.travel[(level, ri)] = own.travel_bound()
        n_abs = sum(len(v) for v in wc.absorbing.values())
        absorbing = (
            f" ({n_abs} absorbing, where the {'position' if position else 'velocity'} predicate is sure to fire)"
            if position or by_velocity
            else ""
        )
        ctx.proved(
            Kind.PRE_IMAGE,
            level,
            ri,
            Method.EXACT_RATIONAL,
            t0,
            f"{len(wc.areas)} areas, {len(wc.segs)} wall intervals, {len(wc.corners)} corners{absorbing}; "
            "ranks decrease" + (f"; for every command within the margin {pol.margin:.6g} rad" if widened else ""),
        )
        if not fires_in_goal:
            outside = _outside_goal_hint(ctx, pred)
            ctx.failed(
                Kind.TERMINATION,
                level,
                ri,
                outside,
                outside,
                "the position predicate's polygon is not inside the goal: it may fire outside the goal",
                t0,
                Method.EXACT_RATIONAL,
            )
        else:
            why = (
                "the motion reaches an absorbing piece, where the position predicate fires within one control "
                "period, or stops in the goal (the stick rule then fires); the predicate fires only in the goal "
                "(its polygon lies in the goal, its ball covers the sensing error)"
                if position
                else "the motion reaches an absorbing wall interval, where every observed velocity satisfies the "
                "velocity predicate, which fires within the acceleration time and one control period, still on "
                "that wall in the goal, or stops in the goal (the stick rule then fires); every piece outside the "
                "goal has only velocities whose observations cannot satisfy it"
                if by_velocity
                else f"the motion stops (ranks), only in {_target_words(pol)}; the stick predicate then fires "
                "(settle time within the task's)"
            )
            ctx.proved(Kind.TERMINATION, level, ri, Method.EXACT_RATIONAL, t0, why)
    else:
        why = "; ".join(wc.problems[:3]) if wc.problems else "strategy carries no witness"
        ctx.failed(Kind.PRE_IMAGE, level, ri, _sample_point(mine), None, why, t0, Method.EXACT_RATIONAL)
        ctx.add(Kind.TERMINATION, level, ri, Verdict.UNKNOWN, Method.EXACT_RATIONAL, t0, depends)


#: Longest TIME duration accepted (seconds), as the executor's.
MAX_TIME_DURATION = 3600.0
#: How much earlier than its duration, and the relative amount later than one control period after
#: it, the executor may fire a TIME predicate (its float tolerances, 1e-12 s and 1e-9, covered).
TIME_FIRE_SLACK = Q(1, 10**9)


def _clip_dot(poly: Sequence[V], m: V, c: Q) -> List[V]:
    """Convex polygon ∩ the closed half-plane {x : x · m >= c} (exact)."""
    s = [dot(p, m) - c for p in poly]
    if min(s, default=0) >= 0:
        return list(poly)
    if max(s) < 0:
        return []
    out: List[V] = []
    n = len(poly)
    for i in range(n):
        j = (i + 1) % n
        if s[i] >= 0:
            out.append(poly[i])
        if (s[i] > 0 > s[j]) or (s[i] < 0 < s[j]):
            k = s[i] / (s[i] - s[j])
            out.append(add(poly[i], scale(sub(poly[j], poly[i]), k)))
    return out


def minkowski(a: Sequence[V], b: Sequence[V]) -> List[V]:
    """The convex hull of the Minkowski sum of two point sets (exact)."""
    return hull(add(p, q) for p in a for q in b)


def speed_sets(cone: PseudoArc, speed: Q, floor: Q) -> Tuple[List[V], List[V]]:
    """Rational convex polygons ``(C0, C1)`` holding the part's velocity in free flight
    (docs/DESIGN.md §3.11): C0 ⊇ {σ u : u a unit vector of the cone, 0 <= σ <= V} (and 0),
    C1 ⊇ the same with σ >= ``floor`` × V, V = ``speed``.

    C0 is the cone's wedge clipped from a rational polygon holding the disk of
    radius V; C1 is C0 beyond the line x · m = floor V L, m = e1 + e2 the sum of
    the cone's edge vectors and L <= min over the cone's unit vectors u of u · m
    (the minimum lies at an edge), by exact square-root bounds.

    >>> c0, c1 = speed_sets(arc((Q(1), Q(-1, 10)), (Q(1), Q(1, 10))), Q(1), Q(1, 2))
    >>> max(x for x, _ in c0) >= 1 and min(x for x, _ in c1) >= Q(49, 100)
    True
    """
    e1, e2 = dir_of(cone[0]), dir_of(cone[0] + cone[1])
    o = (Q(0), Q(0))
    wedge = clip_half(clip_half(ball_polygon(speed), o, e1, True), o, e2, False)
    c0 = hull(list(wedge) + [o])
    m = add(e1, e2)
    # x · m over the velocities: σ' (u · m), σ' in [floor V, V]; u · m is least at an edge, and
    # where it is negative (an edge more than 90° from m, in a wide cone) the fastest is least.
    low = []
    for e in (e1, e2):
        num, d2 = dot(e, m), dot(e, e)
        lo = num / (_sqrt_upper(d2) if num >= 0 else _sqrt_lower(d2))
        low.append(floor * speed * lo if lo >= 0 else speed * lo)
    c1 = hull(_clip_dot(c0, m, min(low)))
    return c0, c1


def _cell_points(kind: str, geom) -> List[V]:
    return [geom] if kind == "corner" else list(geom) if kind == "interval" else list(geom)


def _in_cell(x: V, kind: str, geom) -> bool:
    if kind == "corner":
        return x == geom
    if kind == "interval":
        return point_on(x, geom[0], geom[1])
    return locate_convex(x, geom) is not None


def time_motion_problem(
    geo: Geometry, goal_parts, goal_index, cone: PseudoArc, cells, duration: Q, speed: Q, floor: Q, accel: Q, step: Q
) -> Optional[str]:
    """Why a TIME motion from ``cells`` may not end in the goal (None: it always does).

    The part leaves its cell in free flight and the predicate ends the motion at
    the first executor step once ``duration`` T has elapsed, at most ``step``
    later (docs/DESIGN.md §3.11).  Its displacement after t seconds lies in
    min(t, t_a) C0 ⊕ max(0, t − t_a) C1 (:func:`speed_sets`; during the
    acceleration time t_a = ``accel`` it may move at any speed up to V, after it
    at least ``floor`` × V), so up to T + step it stays in S ⊕ (T + step) C0 (S
    the cell) and it ends in S ⊕ min(T, t_a) C0 ⊕ max(0, T − t_a) C1 ⊕ step C0.
    Obligations: the first set inside the workspace and meeting every C-obstacle
    piece only within S (no contact after the start, so the motion is free
    flight throughout), the second inside the goal.
    """
    c0, c1 = speed_sets(cone, speed, floor)
    # The executor fires once elapsed + 1e-12 >= T and accepts steps up to d (1 + 1e-9): the
    # firing time lies in [T − 1e-9, T + d (1 + 1e-9)].
    early = max(Q(0), duration - TIME_FIRE_SLACK)
    late = step * (1 + TIME_FIRE_SLACK) + (duration - early)
    sweep = [scale(p, early + late) for p in c0]
    pre = minkowski([scale(p, min(early, accel)) for p in c0], [scale(p, max(Q(0), early - accel)) for p in c1])
    end = minkowski(pre, [scale(p, late) for p in c0])
    for kind, geom in cells:
        s = _cell_points(kind, geom)
        reach = minkowski(s, sweep)
        if not geo.in_box(reach):
            return f"from {fmt(s[0])} the motion may reach the workspace boundary before it ends"
        for piece, _ in geo.pieces:
            meet = reach
            ccw = area2(piece) > 0
            for i in range(len(piece)):
                meet = clip_half(meet, piece[i], piece[(i + 1) % len(piece)], ccw)
                if not meet:
                    break
            if meet and not all(_in_cell(x, kind, geom) for x in meet):
                bad = next(x for x in meet if not _in_cell(x, kind, geom))
                return f"from {fmt(s[0])} the motion may touch an obstacle at {fmt(bad)} before it ends"
        final = minkowski(s, end)
        if not covered_by_partition(final, goal_parts, goal_index):
            return f"from {fmt(s[0])} the motion may end outside the goal (after {float(duration):g} s)"
    return None


def _check_time_motion(ctx: _Context, level: int, ri: int, pol: model.PolicyRegion, mine, target_goal) -> None:
    """Pre-image and termination of a TIME region (LMT §2.5 (3), docs/DESIGN.md §3.11), from its
    consistent cells directly (no witness): :func:`time_motion_problem`, for the cone of the
    command and, for the margin, the cone widened by it."""
    t0 = time.monotonic()
    pred = pol.predicate or _NO_PREDICATE
    a = ctx.strategy.assumptions or _NO_ASSUMPTIONS
    depends = "depends on the pre-image obligation"
    floor = Q(ctx.task.speed_floor)
    accel = max(Q(ctx.task.options.acceleration_time), Q(a.acceleration_time or EXECUTOR_ACCELERATION_TIME))
    why = None
    if not floor > Q(speed_threshold(pred)):
        why = "the slowest free flight (speedMin) is not faster than the stop threshold: the stick rule may fire"
    elif not Q(settle_time(pred)) > accel:
        why = "the settle time does not exceed the acceleration time: the stick rule may fire while the part speeds up"
    elif target_goal is None:
        why = "a TIME motion must end in the goal"
    if why is not None:
        ctx.failed(Kind.PRE_IMAGE, level, ri, _sample_point(mine), None, why, t0, Method.EXACT_RATIONAL)
        ctx.add(Kind.TERMINATION, level, ri, Verdict.UNKNOWN, Method.EXACT_RATIONAL, t0, depends)
        return
    args = (
        Q(pred.max_duration),
        Q(a.nominal_speed or length_unit(ctx.task.workspace)),
        floor,
        accel,
        Q(a.control_period or EXECUTOR_CONTROL_PERIOD),
    )
    index = _BoxIndex(target_goal)

    def problem(widen: float) -> Optional[str]:
        try:
            cone = cone_of(pol.direction, ctx.task.eps_v + widen, ctx.eta)
        except (ValueError, ArithmeticError) as err:
            return str(err)
        return time_motion_problem(ctx.geo, target_goal, index, cone, mine, *args)

    why = problem(0.0) if mine else "the region has no consistent cells"
    if why is not None:
        ctx.failed(Kind.PRE_IMAGE, level, ri, _sample_point(mine), None, why, t0, Method.EXACT_RATIONAL)
        ctx.add(Kind.TERMINATION, level, ri, Verdict.UNKNOWN, Method.EXACT_RATIONAL, t0, depends)
        return
    ctx.travel[(level, ri)] = (Q(0), "")
    ctx.proved(
        Kind.PRE_IMAGE,
        level,
        ri,
        Method.EXACT_RATIONAL,
        t0,
        f"from {len(mine)} cells the motion is free flight until it ends, in the goal, "
        f"{float(pred.max_duration):g} s after its command",
    )
    ctx.proved(
        Kind.TERMINATION,
        level,
        ri,
        Method.EXACT_RATIONAL,
        t0,
        "the time predicate fires at the first step after its duration (the executor steps every control period); "
        "the stick rule cannot fire first (free flight after the acceleration time is faster than its threshold, "
        "and its settle time exceeds the acceleration time)",
    )
    if pol.margin > 0:
        wide = problem(pol.margin)
        ctx.margin(
            level,
            ri,
            pol.margin,
            Verdict.PROVED if wide is None else Verdict.UNKNOWN,
            f"every command within {pol.margin:.6g} rad is safe" if wide is None else wide,
        )


def _motion_check(
    ctx: _Context, level: int, ri: int, pol: model.PolicyRegion, cone: PseudoArc, mine, target, target_goal
) -> Tuple[WitnessCheck, bool]:
    """The region's witness checked for the cone widened by its margin m, and whether that held.

    Every command within m of θ has its velocities in the widened cone, so a
    proof for it proves the region's margin as well as its motion (the
    analysis only over-approximates, so a wider cone is only more
    conservative).  Where it does not hold, or m = 0, the witness is checked
    for the nominal cone; a stated margin is then recorded as not proved.
    """
    if not pol.margin > 0:
        return _motion_witness_check(ctx, pol, cone, pol.witness, mine, target, target_goal), False
    try:
        wide = cone_of(pol.direction, ctx.task.eps_v + pol.margin, ctx.eta)
    except (ValueError, ArithmeticError) as err:
        why = str(err)
    else:
        wc = _motion_witness_check(ctx, pol, wide, pol.witness, mine, target, target_goal)
        if wc.holds:
            ctx.margin(level, ri, pol.margin, Verdict.PROVED, f"every command within {pol.margin:.6g} rad is safe")
            return wc, True
        why = "; ".join(wc.problems[:3]) or "the witness does not cover the consistent cells"
    ctx.margin(level, ri, pol.margin, Verdict.UNKNOWN, f"not proved for the cone widened by the margin: {why}")
    return _motion_witness_check(ctx, pol, cone, pol.witness, mine, target, target_goal), False


def _witness_check(ctx: _Context, pol: model.PolicyRegion, cone: PseudoArc, witness, target, target_goal):
    """The :class:`WitnessCheck` of ``witness`` for the motion of ``pol`` under ``cone`` (not run)."""
    pred = pol.predicate or _NO_PREDICATE
    position = pred.kind is model.PredicateKind.POSITION
    # The executor's threshold (its default when absent) counts if it is the largest.
    # With a speed error every slide may be slower by the factor speedMin (docs/DESIGN.md §3.11).
    region_stop = min(
        1.0, may_end_speed(max(ctx.stop_speed, speed_threshold(pred)), ctx.stop_margin) / ctx.task.speed_floor
    )
    absorb = _position_absorb(ctx, pred) if position else None
    velocity = _velocity_rule(ctx, pred) if pred.kind is model.PredicateKind.VELOCITY else None
    return WitnessCheck(
        ctx.geo, cone, target, target_goal, witness.pieces if witness else (), region_stop, absorb, velocity
    )


def _motion_witness_check(
    ctx: _Context, pol: model.PolicyRegion, cone: PseudoArc, witness, mine, target, target_goal
) -> WitnessCheck:
    """The local checks of ``witness`` for the motion of ``pol`` under ``cone``, run;
    ``holds`` says whether it covers the consistent cells ``mine`` and every check passed."""
    wc = _witness_check(ctx, pol, cone, witness, target, target_goal)
    wc.holds = bool(wc.areas or wc.segs or wc.corners) and wc.covers(mine, ctx.timeout) and wc.run(ctx.interrupt)
    return wc


def position_ball_need(task: Task, pts: Sequence[V]) -> Q:
    """The smallest ball radius a POSITION predicate on polygon ``pts`` may have (exact):
    the sensing bound ε_c + δ, plus the coasting τ × nominal speed of a part with the
    task's declared time constant τ (it moves at up to the nominal speed when the
    predicate fires), enlarged by POSITION_BALL_SLACK_REL and ULPs of the coordinates."""
    eps = Q(task.eps_c) + Q(task.tolerances.geometry)
    coast = Q(task.options.time_constant) * Q(length_unit(task.workspace))
    mag = max([abs(c) for p in pts for c in p] + [Q(0)])
    return (eps + coast) * (1 + Q(POSITION_BALL_SLACK_REL)) + 4 * EXECUTOR_BOUNDARY_TOL_ULP * mag


def _position_polygon(pred: model.TerminationPredicate) -> List[V]:
    assert pred.goal is not None  # the validator requires it
    return [(Q(p.x), Q(p.y)) for p in pred.goal.points]


def _position_absorb(ctx: "_Context", pred: model.TerminationPredicate) -> Absorb:
    """Where ``pred`` (POSITION, validated) is sure to fire at the executor's next step."""
    pts = _position_polygon(pred)
    cp = _or_default((ctx.strategy.assumptions or _NO_ASSUMPTIONS).control_period, EXECUTOR_CONTROL_PERIOD)
    travel = Q(cp) * Q(length_unit(ctx.task.workspace))  # at the nominal speed, one length unit per second
    radius = (ctx.sensing + Q(pred.ball_radius) + travel) * (1 + Q(POSITION_BALL_SLACK_REL))
    mag = max(abs(c) for p in pts for c in p)
    return Absorb(convex_parts(pts), ball_polygon(radius + 4 * EXECUTOR_BOUNDARY_TOL_ULP * mag))


def _velocity_rule(ctx: "_Context", pred: model.TerminationPredicate) -> VelocityRule:
    """The rule of ``pred`` (VELOCITY, validated) on the task: its sensing error ε_s, and the travel
    (acceleration time + control period, at one length unit per second) before it fires."""
    a = ctx.strategy.assumptions or _NO_ASSUMPTIONS
    cp = _or_default(a.control_period, EXECUTOR_CONTROL_PERIOD)
    at = _or_default(a.acceleration_time, EXECUTOR_ACCELERATION_TIME)
    travel = (Q(cp) + Q(at)) * Q(length_unit(ctx.task.workspace)) * (1 + Q(POSITION_BALL_SLACK_REL))
    assert ctx.task.eps_s is not None  # the validator requires it
    return VelocityRule(pred, Q(ctx.task.eps_s), travel)


def _outside_goal_hint(ctx: "_Context", pred: model.TerminationPredicate) -> Optional[V]:
    """A point of the predicate's polygon outside the goal, in floats: where the counterexample
    search starts looking (a hint only: a refutation is an execution it re-ran), or None."""
    try:
        rest = Polygon([(float(x), float(y)) for x, y in _position_polygon(pred)]).difference(Polygon(ctx.task.goal))
    except (ValueError, shapely.errors.GEOSException):
        return None
    if rest.is_empty:
        return None
    q = rest.representative_point()
    return (float(q.x), float(q.y))


def _fires_in_goal(ctx: "_Context", pred: model.TerminationPredicate) -> bool:
    """The predicate's polygon lies in the goal, so (its ball covering the sensing
    error, by validation) it fires only where the part is in the goal (exact)."""
    index = _BoxIndex(ctx.goal)
    return all(covered_by_partition(part, ctx.goal, index) for part in convex_parts(_position_polygon(pred)))


def _z3_inside_any(geo, cells, polys, ball, timeout):
    """A point of some cell whose observation can fall in one of ``polys``."""
    if not cells or not polys:
        return "unsat", None
    z = LRA(timeout)
    p = (z.real("px"), z.real("py"))
    b = (z.real("bx"), z.real("by"))
    z.s.add(z.z3.Or(*[z.in_cell(p, c, f"u{k}") for k, c in enumerate(cells)]))
    z.s.add(z.inside(b, ball) if len(ball) >= 3 else z.z3.And(b[0] == 0, b[1] == 0))
    o = (p[0] + b[0], p[1] + b[1])
    z.s.add(z.z3.Or(*[z.inside(o, poly) for poly in polys]))
    res, m = z.check()
    if res == "sat":
        return "sat", (
            (z.value(m, p[0]), z.value(m, p[1])),
            (z.value(m, p[0]) + z.value(m, b[0]), z.value(m, p[1]) + z.value(m, b[1])),
        )
    return res, m


def dilated(cell, ball: List[V]) -> List[V]:
    """cell ⊕ ball, exactly (a convex polygon)."""
    kind, g = cell
    pts = [g] if kind == "corner" else list(g)
    return hull(add(p, b) for p in pts for b in ball)


def _centroid(pts: Sequence[V]) -> V:
    return scale(sum_points(pts), Q(1, len(pts)))


def sum_points(pts: Sequence[V]) -> V:
    out = (Q(0), Q(0))
    for p in pts:
        out = add(out, p)
    return out


def _sample_point(cells) -> Optional[V]:
    for kind, g in cells:
        if kind == "corner":
            return g
        if kind == "interval":
            return scale(add(g[0], g[1]), Q(1, 2))
        return scale(add(g[0], g[1 if len(g) < 3 else 2]), Q(1, 2))
    return None


def strategy_hash(strategy) -> str:
    """SHA-256 of the strategy's canonical proto3 JSON, witnesses included.

    The canonical JSON is ``model.Strategy.to_dict()`` (fields at their
    default left out, as ``MessageToDict`` writes them), keys sorted, no
    spaces: one strategy has one hash, whether it is handed over as the
    model, as a dict with explicit zeros or as protobuf's JSON.
    ``strategy``: a ``model.Strategy`` or its proto3 JSON dict.
    """
    canonical = model.Strategy.coerce(strategy).to_dict()
    return hashlib.sha256(json.dumps(canonical, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
