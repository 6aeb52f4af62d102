"""Forward projections and strong/weak backprojections for one command.

docs/DESIGN.md §4.3–4.4 (LMT §2, Figs. 6–10; Erdmann's backprojections).  For a
commanded direction θ with control error ε_v (time-varying inside the cone)
free space is cut by the lines through every vertex of F (and every point
where the goal's boundary crosses a C-surface) parallel to the two extreme
directions of the cone *widened* by ``eta``.  Inside a 2-D cell of
that complex the flow is uniform, and a cell face lying on such a line is
crossed one way or not at all.  C-surfaces are split where rays land and
where the goal boundary crosses them (1-D cells); vertices of F are 0-D cells.

The *transition graph* over those cells over-approximates every trajectory:
a cell's successors are every cell the widened cone may carry the part into,
with the contact rules of :mod:`finemotion.core.mechanics`.  Then

* strong backprojection = least fixed point: a cell joins when it cannot
  end outside the goal, cannot reach the workspace boundary, and all its
  successors have joined.  Cycles never join unless they are *transient*
  (every velocity in them makes progress along θ, so the part leaves them
  in finite time);
* weak backprojection = cells with some path to a place where the motion
  may end inside the goal;
* forward projection of a set = the cells reachable from it, with the
  places where the motion may end and the failure modes reachable.

Termination here is by the motion ending (sticking, or sliding slower than
the stop threshold).  Because both directions use the same graph,
``c ∈ strong(G) ⇔ forward(c) ends only in G`` holds by construction; the
simulator (:mod:`finemotion.core.simulate`) is the independent check.

Termination by position (LMT §2.5 (1)): built with ``absorb=K``, the core
of the goal where a POSITION predicate is sure to fire (:func:`absorbing_core`),
the complex is also cut along K's boundary and the cells inside K are
*absorbing*: no successors, and reaching one is success (the motion ends
there).  Without it, motion *through* the goal without stopping does not
count as reaching it.

Termination by velocity (LMT §2.5 (2)): built with ``velocity=`` a
:class:`VelocityMark`, the cells where the predicate may fire outside the
goal are bad (the motion could end there), and the wall cells in the goal
where it must fire, with room for the travel before it does, are
absorbing (docs/DESIGN.md §3.8).

Limits (stated, not hidden): the abstraction is conservative, so near the
boundaries of the true pre-image it may leave out points that would succeed
(never the reverse).
"""

from __future__ import annotations

import functools
import gc
import itertools
import math
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
import shapely
from shapely.geometry import LineString, Point as ShPoint, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from . import mechanics as mech
from . import tolerances
from .geometry import FreeSpace, GEOM_TOL
from .task import DEFAULT_STOP_SPEED_FRACTION, Point

#: Default widening of the control cone (radians).  Rays are cast along the
#: widened cone's edges and behaviour is tested with the widened cone, which
#: keeps ray faces one-way and only ever adds behaviours.
DEFAULT_ETA = tolerances.DEFAULT_ETA

#: Chords per quarter circle of the round joins of the absorbing core's
#: erosion (:func:`absorbing_core`, which divides the erosion radius by
#: cos(π / (4 × this)) since GEOS's chords lie inside the arcs): a count,
#: few vertices at a non-convex goal's reflex corners, each a ray source.
ABSORB_QUAD_SEGS = 8

#: The long loops of :func:`build_complex` call its ``check`` once per this
#: many items (faces, sides, components): often enough that a complex of
#: 10^5 cells stops well within a second of its termination condition, rarely
#: enough to cost nothing measurable.
CHECK_EVERY = 512

FACE, EDGE, VERTEX = 0, 1, 2


def _no_check() -> None:
    """The default ``check``: never stops."""


def _check_before_block(check: Callable[[], None], seconds: float) -> None:
    """Call ``check`` before a step of about ``seconds`` that cannot be interrupted: its
    ``before_block(seconds)`` when it has one (it may stop early rather than overrun a
    deadline; :meth:`finemotion.core.termination.Termination.check`), else ``check()``."""
    hook = getattr(check, "before_block", None)
    if hook is not None:
        hook(seconds)
    else:
        check()


#: The estimate of a polygonization's seconds (:func:`_arrangement_faces`): this
#: many times the noding's, which ran just before under the same load, plus
#: this many seconds per noded vertex.  Measured on the 2-core machine: 0.3-1.5
#: times the noding and 5-10 µs per vertex on complexes of 10^4-10^5 vertices
#: (27 µs on a few hundred, where it takes milliseconds).
POLYGONIZE_PER_NODING = 2.0
POLYGONIZE_PER_VERTEX = 1e-5


#: How often :func:`_polled` looks at ``check`` while a native call runs (seconds).
POLL_SECONDS = 0.05


def _polled(check: Callable[[], None], fn: Callable, *args):
    """``fn(*args)``, a GEOS call that releases the GIL (``shapely.union_all``), in a
    helper thread while this one calls ``check`` every :data:`POLL_SECONDS`.

    When ``check`` raises, the exception propagates at once; the helper
    finishes the call on its own and its result is dropped (it touches
    nothing shared).  Without a ``check`` the call is made directly.
    """
    if check is _no_check:
        return fn(*args)
    out: list = []
    done = threading.Event()

    def run() -> None:
        try:
            out.append((True, fn(*args)))
        except BaseException as e:  # noqa: BLE001 - handed to the caller
            out.append((False, e))
        finally:
            done.set()

    threading.Thread(target=run, daemon=True, name="finemotion-geos").start()
    while not done.wait(POLL_SECONDS):
        check()
    ok, value = out[0]
    if not ok:
        raise value
    return value


KIND_NAMES = {FACE: "face", EDGE: "edge", VERTEX: "vertex"}


@dataclass
class Cell:
    """One cell of the per-direction complex."""

    kind: int
    geom: BaseGeometry  # Polygon (FACE), LineString (EDGE) or Point (VERTEX)
    surface: Optional[int] = None  # C-surface index for EDGE cells
    may_stop: bool = False
    in_goal: bool = False
    bad: bool = False  # may reach the workspace boundary or has an unmodelled behaviour
    reason: str = ""
    succ: List[int] = field(default_factory=list)
    #: For an EDGE cell: the FACE cell beside it, which a part leaving the
    #: C-surface enters (None for the other kinds).
    leave_face: Optional[int] = None
    #: Inside the absorbing core K (``build_complex(absorb=K)``): a POSITION
    #: predicate is sure to fire here, so the motion ends in this cell.  It
    #: has no successors and counts as success, never as a rest place or a
    #: failure (unless it is also ``bad``).
    absorbing: bool = False


@dataclass
class Complex:
    """The cell complex and transition graph for one commanded direction."""

    theta: float
    eps_v: float
    eta: float
    cells: List[Cell]
    tree: shapely.STRtree  # over the cells' geometries, in order
    transient_scc: List[bool] = field(default_factory=list)
    scc_of: List[int] = field(default_factory=list)
    #: Strongly connected components, successors' components first.
    components: List[List[int]] = field(default_factory=list)

    def locate(self, geom, *, tol: float = tolerances.LOCATE_TOL) -> List[int]:
        """Indices of the cells whose closure meets ``geom`` (else those within ``tol``)."""
        hits = self.tree.query(geom, predicate="intersects")
        if len(hits) == 0:
            # Points rounded just off a cell boundary: fall back to a tolerance.
            hits = self.tree.query(geom.buffer(tol), predicate="intersects")
        return sorted(int(h) for h in hits)


@dataclass
class Preimage:
    """Strong and weak backprojection of a goal for one command."""

    complex: Complex
    strong: List[bool]
    weak: List[bool]

    def _region(self, flags) -> BaseGeometry:
        faces = [c.geom for c, f in zip(self.complex.cells, flags) if f and c.kind == FACE]
        return unary_union(faces) if faces else Polygon()

    @functools.cached_property
    def strong_region(self):
        """Union of the strong pre-image's 2-D cells (a shapely geometry)."""
        return self._region(self.strong)

    @functools.cached_property
    def weak_region(self):
        return self._region(self.weak)

    def strong_contains(self, geom) -> bool:
        """Every cell whose closure meets ``geom`` is in the strong pre-image.

        This is the conservative membership test: a point on the border of
        two cells is inside only if both are.
        """
        idx = self.complex.locate(geom)
        return bool(idx) and all(self.strong[i] for i in idx)

    def weak_contains(self, geom) -> bool:
        idx = self.complex.locate(geom)
        return any(self.weak[i] for i in idx)


@dataclass
class ForwardProjection:
    """Where a command may take the part from a set (docs/DESIGN.md §1)."""

    rest: List[BaseGeometry]  # geometries of places where the motion may end
    rest_cells: List[int]
    may_escape: bool
    may_not_stop: bool
    unmodelled: bool
    reached: List[int]
    #: Some trajectory reaches an absorbing cell (ends there by position).
    absorbed: bool = False

    def ends_only_in(self, goal_cells_flags) -> bool:
        return (
            not self.may_escape
            and not self.may_not_stop
            and not self.unmodelled
            and all(goal_cells_flags[i] for i in self.rest_cells)
        )


# ---------------------------------------------------------------------------
# Building the complex
# ---------------------------------------------------------------------------
#
# build_complex runs these steps in order (docs/DESIGN.md §4.3; LMT §2, Figs. 6-10):
#   1. the widened control cone and the four ray directions (_widened_cone);
#   2. the ray sources: vertices of F, goal crossings of C-surfaces, and extra
#      points (_ray_sources);
#   3. rays cast from them, clipped at the first boundary hit (_cast_rays);
#   4. F's boundary cut at ray feet and crossings (_boundary_cuts, _split_boundary);
#   5. the arrangement's 2-D cells (_arrangement_faces);
#   6. 0-D cells at F's vertices (_vertex_cells);
#   7. each face's sides matched to the boundary pieces (_match_face_sides);
#   8. 2-D and 1-D cells, free flight across sides (_face_cells, _ray_face_crossings);
#   9. contact behaviour of 1-D and 0-D cells (_add_contact_behaviour);
#  10. with an absorbing core K: its boundary joins steps 2-5 (_absorb_lines),
#      free flight passes through the interior ray sources (_point_passages),
#      and the cells inside K lose their successors (_mark_absorbing).


def _unit(a: float) -> np.ndarray:
    return np.array([math.cos(a), math.sin(a)])


def _boundary_arrays(space: FreeSpace):
    """Segments of F's boundary as arrays, with ring structure."""
    A, B, surf = [], [], []
    for ring in space.rings:
        for e in ring:
            A.append(e.a)
            B.append(e.b)
            surf.append(-1 if e.surface is None else e.surface)
    return np.asarray(A, float), np.asarray(B, float), np.asarray(surf, int)


def _widened_cone(theta: float, eps_v: float, eta: float):
    """The behaviour cone and the four ray directions for command θ.

    Invariant (docs/DESIGN.md §4.7, "widen, never narrow"): rays follow the control
    cone K(θ) widened by ``eta``, behaviour is tested with K(θ) widened by
    ``eta / 2``, so a sector bounded by rays is entered only if the widened
    cone really points into it, and the abstraction only ever adds
    behaviours.  Returns ``(cone, dirs)``: ``cone = (θ, ε_v + η/2)`` as a
    (centre, half-width) arc; ``dirs`` are the widened cone's two edges and
    their opposites (the rays go both ways from a source).
    """
    half = eps_v + eta
    cone = (theta, eps_v + eta / 2)
    dirs = [theta + half, theta - half, theta + half + math.pi, theta - half + math.pi]
    return cone, dirs


def _workspace_scale(space: FreeSpace) -> float:
    """The workspace's larger side (at least 1): lengths relative to the task's size."""
    xmin, ymin, xmax, ymax = space.workspace
    return max(xmax - xmin, ymax - ymin, 1.0)


def _ray_sources(
    space: FreeSpace,
    A,
    B,
    goal,
    point_sources,
    scale: float,
    *,
    tol: float = GEOM_TOL,
    param_tol: float = tolerances.EDGE_PARAM_TOL,
):
    """Ray sources other than F's vertices, and the cuts they put on F's boundary.

    Returns ``(cuts, edge_sources, inner)``: ``cuts`` maps a boundary edge to
    the parameters where the goal's boundary crosses it, or where a point of
    ``point_sources`` lies on it; ``edge_sources`` are those cuts strictly
    inside their edges, as (edge, parameter) pairs; ``inner`` are the points
    of ``point_sources`` in F's interior.  Every 1-D cell then lies inside or
    outside the goal (LMT §2: the goal's boundary is where a backprojection
    changes).
    """
    cuts = _goal_splits(A, B, goal)
    inner, on_edge = _classify_sources(space, A, B, point_sources, scale, tol=tol, param_tol=param_tol)
    for e, u in on_edge:
        cuts.setdefault(e, []).append(u)
    edge_sources = [(e, u) for e, us in cuts.items() for u in us if param_tol < u < 1 - param_tol]
    return cuts, edge_sources, inner


def _vertex_ray_sources(
    space: FreeSpace, A: np.ndarray, D: np.ndarray, dirs: Sequence[float], *, tol: float = tolerances.RAY_ANGLE_TOL
):
    """Rays from the vertices of F into F: (start, direction angle, edges to skip).

    Precondition: ``A`` and ``D = B - A`` are the boundary edges in
    ``space.rings`` order (F on the left of each edge).  A ray leaves a
    vertex only into the vertex's free wedge, from the outgoing edge's
    direction counter-clockwise to the reversed incoming edge, more than
    ``tol`` radians inside it: a ray along an incident edge would be that
    edge, and one into the obstacle is not in F.  The two incident edges
    are skipped when the ray's first hit is looked for.
    """
    out = []
    ring_start = 0
    d_list = np.asarray(D, float).tolist()
    for ring in space.rings:
        m = len(ring)
        for k in range(m):
            i_out = ring_start + k
            i_in = ring_start + (k - 1) % m
            t_in = math.atan2(d_list[i_in][1], d_list[i_in][0])
            t_out = math.atan2(d_list[i_out][1], d_list[i_out][0])
            wedge = (t_in + math.pi - t_out) % mech.TWO_PI
            for a in dirs:
                off = (a - t_out) % mech.TWO_PI
                if tol < off < wedge - tol:
                    out.append((A[i_out], a, (i_in, i_out)))
        ring_start += m
    return out


def _edge_ray_sources(
    A: np.ndarray,
    D: np.ndarray,
    edge_sources: Sequence[Tuple[int, float]],
    dirs: Sequence[float],
    *,
    tol: float = tolerances.RAY_ANGLE_TOL,
):
    """Rays from points inside boundary edges: (start, direction angle, edges to skip).

    A point at parameter u of edge e sends the rays that point into the open
    half-plane on F's side of e (more than ``tol`` radians off the edge's
    line); the edge itself is skipped when the first hit is looked for.
    """
    out = []
    for e, u in edge_sources:
        t_e = math.atan2(*(D[e][::-1]))
        for a in dirs:
            off = (a - t_e) % mech.TWO_PI
            if tol < off < math.pi - tol:
                out.append((A[e] + u * D[e], a, (e, e)))
    return out


def _cast_rays(
    space: FreeSpace,
    A: np.ndarray,
    B: np.ndarray,
    dirs: Sequence[float],
    scale: float,
    extra_sources: Sequence[Tuple[int, float]] = (),
    point_sources: Sequence[Point] = (),
    *,
    angle_tol: float = tolerances.RAY_ANGLE_TOL,
    tol: float = tolerances.RAY_MIN_T_REL,
):
    """Rays from every F vertex along ``dirs`` into F, clipped at the first hit.

    Sources are F's vertices (:func:`_vertex_ray_sources`), the points
    ``extra_sources`` inside boundary edges (:func:`_edge_ray_sources`) and
    the interior points ``point_sources`` (every direction).  These are the
    lines of LMT's backprojection construction (§2, Figs. 6-10): through
    every vertex, parallel to the edges of the cone.  Returns a list of
    (start, end, edge_index, t_on_edge) for rays that enter F's interior
    and hit its boundary; a hit closer to the source than ``tol`` × ``scale``
    is the source itself.
    """
    if len(A) == 0:
        return []
    D = B - A
    sources = _vertex_ray_sources(space, A, D, dirs, tol=angle_tol)
    sources += _edge_ray_sources(A, D, extra_sources, dirs, tol=angle_tol)
    sources += [(np.asarray(p, float), a, (-1, -1)) for p in point_sources for a in dirs]
    if not sources:
        return []
    P = np.asarray([s for s, _, _ in sources])
    R = np.asarray([_unit(a) for _, a, _ in sources])
    skip = np.asarray([k for _, _, k in sources], dtype=int)
    best_e, best_u = _first_hits(A, B, P, R, skip, scale, tol * scale)
    rays = []
    for r in range(len(P)):
        e = int(best_e[r])
        if e < 0:
            continue
        uu = min(1.0, max(0.0, float(best_u[r])))
        end = A[e] + uu * D[e]
        rays.append((tuple(P[r]), (float(end[0]), float(end[1])), e, uu))
    return rays


def _first_hits(A, B, P, R, skip, scale: float, eps_t: float):
    """For each ray (source ``P``, unit direction ``R``) the first boundary edge
    it hits and the parameter on that edge: ``(edge, u)`` arrays, edge -1 for
    none.

    Most rays stop near their source: a short probe first, then the full
    length (3 × ``scale``, beyond the workspace's diagonal) for the rays it
    did not stop.  A valid hit within the probe is the first hit of the
    whole ray, so the result is that of one pass at full length.
    """
    D = B - A
    tree = shapely.STRtree(shapely.linestrings(np.stack([A, B], axis=1)))
    best_t = np.full(len(P), np.inf)
    best_e = np.full(len(P), -1)
    best_u = np.zeros(len(P))
    todo = np.arange(len(P))
    for length in (0.05 * scale, 3.0 * scale):
        if not len(todo):
            break
        t, u, ri, ei = _ray_hits(tree, P, R, A, D, skip, todo, length, eps_t)
        np.minimum.at(best_t, ri, t)
        hit = np.isfinite(t) & (t == best_t[ri])
        best_e[ri[hit]] = ei[hit]
        best_u[ri[hit]] = u[hit]
        todo = todo[~np.isfinite(best_t[todo])]
    return best_e, best_u


def _ray_hits(
    tree,
    P,
    R,
    A,
    D,
    skip,
    todo,
    length: float,
    eps_t: float,
    *,
    parallel_tol: float = tolerances.RAY_PARALLEL_TOL,
    param_tol: float = tolerances.EDGE_PARAM_TOL,
):
    """Valid (ray, edge) hits of rays ``todo`` cut at ``length``: t (inf when not valid), u, ray, edge.

    A hit is valid when the ray is not parallel to the edge (``parallel_tol``),
    lies beyond ``eps_t`` from the source and within ``length``, falls on
    the closed edge up to ``param_tol``, and the edge is not one the source
    lies on.
    """
    lines = shapely.linestrings(np.stack([P[todo], P[todo] + R[todo] * length], axis=1))
    qi, ei = tree.query(lines, predicate="intersects")
    ri = todo[qi]
    Rr, Pr, Ae, De = R[ri], P[ri], A[ei], D[ei]
    denom = Rr[:, 0] * De[:, 1] - Rr[:, 1] * De[:, 0]
    diff = Ae - Pr
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (diff[:, 0] * De[:, 1] - diff[:, 1] * De[:, 0]) / denom
        u = (diff[:, 0] * Rr[:, 1] - diff[:, 1] * Rr[:, 0]) / denom
    # t <= length: a hit GEOS reports just past the probe's end is left to
    # the longer pass, which also sees every edge before it.
    ok = (np.abs(denom) > parallel_tol) & (t > eps_t) & (t <= length) & (u >= -param_tol) & (u <= 1 + param_tol)
    ok &= (ei != skip[ri, 0]) & (ei != skip[ri, 1])
    return np.where(ok, t, np.inf), u, ri, ei


def _classify_sources(
    space: FreeSpace, A, B, points, scale: float, *, tol: float = GEOM_TOL, param_tol: float = tolerances.EDGE_PARAM_TOL
):
    """Split extra ray sources into interior points and (edge, parameter) pairs.

    A point within ``tol`` × ``scale`` of F's boundary is on its nearest
    edge (kept only strictly inside it, by ``param_tol``: at an edge's end it
    is a vertex of F, already a source); a point farther away is kept when
    it lies in F's interior, and dropped otherwise.
    """
    inner: List[Point] = []
    on_edge: List[Tuple[int, float]] = []
    if not len(points):
        return inner, on_edge
    region = space.region
    D = B - A
    L2 = np.einsum("ij,ij->i", D, D)
    for p in points:
        p = np.asarray(p, float)
        u = np.clip(np.einsum("ij,ij->i", p - A, D) / L2, 0.0, 1.0)
        dist = np.hypot(*(A + u[:, None] * D - p).T)
        e = int(np.argmin(dist))
        if dist[e] <= tol * scale:
            if param_tol < u[e] < 1 - param_tol:
                on_edge.append((e, float(u[e])))
        elif region.contains(ShPoint(p)):
            inner.append(tuple(p))
    return inner, on_edge


def _boundary_cuts(
    rays, goal_cuts: Dict[int, List[float]], extra: Optional[Dict[int, List[float]]]
) -> Dict[int, List[float]]:
    """Every cut on F's boundary: ray feet, then goal crossings, then the caller's ``extra``."""
    cuts: Dict[int, List[float]] = {}
    for _, _, e, u in rays:
        cuts.setdefault(e, []).append(u)
    for e, us in goal_cuts.items():
        cuts.setdefault(e, []).extend(us)
    for e, us in (extra or {}).items():
        cuts.setdefault(e, []).extend(us)
    return cuts


def _split_boundary(A, B, splits: Dict[int, List[float]], *, tol: float = tolerances.EDGE_PARAM_TOL):
    """Boundary edges split at the given parameters, as coordinate pairs.

    Parameters within ``tol`` of an edge's ends are its ends; each cut point
    is ``A + u (B − A)``, the formula the rays' feet use, so a foot and its
    cut are the same double.  Returns ``(segments, owner edge of each)``.
    """
    segs, owner = [], []
    # Python floats, the same operations as numpy's A + u (B − A) (and the rays' feet).
    a_list, b_list = np.asarray(A, float).tolist(), np.asarray(B, float).tolist()
    for e, ((ax, ay), (bx, by)) in enumerate(zip(a_list, b_list)):
        us = sorted(set(u for u in splits.get(e, []) if tol < u < 1 - tol))
        dx, dy = bx - ax, by - ay
        pts = [(ax, ay)] + [(ax + u * dx, ay + u * dy) for u in us] + [(bx, by)]
        for p, q in zip(pts[:-1], pts[1:]):
            if p != q:
                segs.append((p, q))
                owner.append(e)
    return segs, owner


def _goal_splits(A, B, goal) -> Dict[int, List[float]]:
    """Parameters where the goal's boundary crosses each boundary edge."""
    out: Dict[int, List[float]] = {}
    if goal is None or goal.is_empty:
        return out
    gb = goal.boundary
    if not len(A):
        return out
    segs = shapely.linestrings(np.stack([np.asarray(A, float), np.asarray(B, float)], axis=1))
    for e in np.flatnonzero(shapely.intersects(segs, gb)).tolist():
        inter = segs[e].intersection(gb)
        d = B[e] - A[e]
        L2 = float(d @ d)
        pts = []
        for g in getattr(inter, "geoms", [inter]):
            pts.extend(g.coords)
        for x, y in pts:
            out.setdefault(e, []).append(float(((x - A[e][0]) * d[0] + (y - A[e][1]) * d[1]) / L2))
    return out


def absorbing_radius(sensing: float, ball_radius: float, travel: float, ball_sides: int) -> float:
    """How far the goal is eroded to make a POSITION predicate's absorbing core.

    At x with B(x, r_K) ⊆ P, r_K = ``sensing`` + ``ball_radius`` + ``travel``
    (the sensing bound ε, the predicate's ball radius ρ and the farthest the
    part moves between two executor steps), the predicate fires at the next
    step: the part is then within ``travel`` of x and every observation
    ball within ε + ρ of it.  The checker tests that with a polygon of
    ``ball_sides`` sides circumscribing the disk of radius r_K (1 + 1e-6);
    this returns that polygon's circumradius, enlarged by
    ``tolerances.ABSORB_EROSION_REL``.
    """
    r_k = sensing + ball_radius + travel
    return r_k / math.cos(math.pi / ball_sides) * (1 + tolerances.ABSORB_EROSION_REL)


def absorbing_core(goal, radius: float, *, box=None, quad_segs: int = ABSORB_QUAD_SEGS):
    """The points x with B(x, ``radius``) ⊆ ``goal`` (∩ ``box``): ``goal`` eroded.

    GEOS draws the round joins of an erosion (at the goal's reflex corners)
    with chords inscribed in the arcs, which leaves the result up to
    ``radius`` × (1 − cos(π / (4 ``quad_segs``))) too large there; the
    erosion radius is divided by that cosine, so the result lies inside the
    true erosion.  ``box`` (xmin, ymin, xmax, ymax), optional, is intersected
    with the goal first (a part within ``radius`` of the workspace box is
    not safe from it).  Returns a Polygon or MultiPolygon, possibly empty.

    >>> core = absorbing_core(Polygon([(0, 0), (4, 0), (4, 3), (0, 3)]), 1.0)
    >>> [round(v, 6) for v in core.bounds]
    [1.004839, 1.004839, 2.995161, 1.995161]
    """
    if goal is None or goal.is_empty or radius < 0:
        return Polygon()
    if box is not None:
        goal = goal.intersection(shapely.box(*box))
    grown = radius / math.cos(math.pi / (4 * quad_segs))
    core = goal.buffer(-grown, quad_segs=quad_segs)
    return core if not core.is_empty and core.area > 0 else Polygon()


def _absorb_lines(
    space: FreeSpace,
    A: np.ndarray,
    B: np.ndarray,
    absorb,
    scale: float,
    *,
    tol: float = GEOM_TOL,
    param_tol: float = tolerances.EDGE_PARAM_TOL,
):
    """The absorbing core's boundary inside F, and the ray sources it adds.

    Returns ``(segments, inner, on_edge)``: ``segments`` are the pieces of
    K's boundary that lie in F and not along F's boundary, as point pairs;
    ``inner`` their ends in F's interior (K's vertices: ray sources in
    every direction); ``on_edge`` the (edge, parameter) pairs of the ends
    within ``tol`` × ``scale`` of F's boundary (where K's boundary crosses a
    C-surface, a cut and a ray source, as goal crossings are).  An end on
    F's boundary is moved to ``A + u (B − A)``, the formula of the boundary
    cuts (:func:`_split_boundary`), or onto the vertex of F it is at, so that
    the arrangement nodes it with the boundary piece's end.
    """
    region = space.region
    lines = shapely.intersection(absorb.boundary, region)
    pieces: List[Tuple[Point, Point]] = []
    for g in shapely.get_parts(shapely.get_parts(lines)):
        if g.geom_type != "LineString":
            continue  # a point where K touches F from outside adds no side
        c = list(g.coords)
        pieces.extend(((c[i][0], c[i][1]), (c[i + 1][0], c[i + 1][1])) for i in range(len(c) - 1) if c[i] != c[i + 1])
    if not pieces or len(A) == 0:
        return [], [], []
    D = B - A
    L2 = np.einsum("ij,ij->i", D, D)
    rb = region.boundary
    snapped: Dict[Tuple[float, float], Tuple[float, float]] = {}
    inner: List[Point] = []
    on_edge: List[Tuple[int, float]] = []

    def snap(p):
        if p in snapped:
            return snapped[p]
        q = np.asarray(p, float)
        u = np.clip(np.einsum("ij,ij->i", q - A, D) / L2, 0.0, 1.0)
        dist = np.hypot(*(A + u[:, None] * D - q).T)
        e = int(np.argmin(dist))
        if dist[e] <= tol * scale:
            ue = float(u[e])
            if param_tol < ue < 1 - param_tol:
                on_edge.append((e, ue))
                x, y = A[e] + ue * D[e]
            else:
                x, y = A[e] if ue <= param_tol else B[e]
            out = (float(x), float(y))
        else:
            inner.append(p)
            out = p
        snapped[p] = out
        return out

    segs = []
    for p, q in pieces:
        mid = ShPoint((p[0] + q[0]) / 2, (p[1] + q[1]) / 2)
        if rb.distance(mid) <= tol * scale:
            continue  # along F's boundary: the wall itself separates the two sides
        a, b = snap(p), snap(q)
        if a != b:
            segs.append((a, b))
    for p, q in pieces:  # ends of pieces along F's boundary are sources too
        snap(p), snap(q)
    return segs, inner, on_edge


def _mark_absorbing(cells: List[Cell], absorb, tol: float = GEOM_TOL) -> None:
    """Cells the absorbing core grown by ``tol`` covers: absorbing, without successors.

    Precondition: K's boundary is in the arrangement (:func:`_absorb_lines`)
    and cuts the C-surfaces, so every cell lies inside or outside K; ``tol``
    only absorbs rounding.  Runs after every cell's successors are known:
    transitions *into* an absorbing cell stay, those out of it go.
    """
    cover = _goal_cover(absorb, tol)
    if cover is None or not cells:
        return
    inside = shapely.covers(cover, np.array([c.geom for c in cells], dtype=object))
    for c, k in zip(cells, inside.tolist()):
        if k:
            c.absorbing = True
            c.succ = []


@dataclass(frozen=True)
class VelocityMark:
    """A VELOCITY predicate as the planner marks a complex with it (docs/DESIGN.md §3.8).

    The predicate tests u · v* ∈ [``lo``, ``hi``], u at angle ``axis``, v* the
    observed velocity over the nominal speed, within ``eps`` of the actual
    one (the task's ε_s, enlarged: the planner stays inside what the
    checker accepts).  ``travel`` (frame units): how far the part may move
    once on a wall where the predicate must fire before it does (the
    acceleration time plus one control period at the nominal speed, enlarged).
    Velocities as the checker over-approximates them: the cone's unit vectors
    in free flight; on a wall along t̂ the speeds σ t̂ with |σ| up to the stop
    rule's speed s where the cone may stop there and from s to 1 each way it
    may slide (and the cone's if the part may leave it); at a vertex a creep
    along both walls where it may stop, and both walls' own speeds.

    ``terminal``: the motion is not the last one.  Its subgoal is made of
    terminal places, so a wall or vertex cell where the predicate may fire is
    a place the motion may end (as where it may stick), and a free cell where
    it may fire makes the motion unplannable; no cell absorbs (the motion's
    end is proved by the STICK rules).  Otherwise (the last motion) a cell
    where it may fire outside the goal is bad and wall cells in the goal
    where it must fire absorb.
    """

    axis: float
    lo: float
    hi: float
    eps: float
    travel: float
    terminal: bool = False

    def component_range(self, centre: float, half: float) -> Tuple[float, float]:
        """[min, max] of cos(φ − axis) over φ ∈ [centre − half, centre + half] (half < π)."""
        a, b = centre - half - self.axis, centre + half - self.axis
        vals = [math.cos(a), math.cos(b)]
        lo, hi = min(vals), max(vals)
        if math.floor(b / (2 * math.pi)) >= math.ceil(a / (2 * math.pi)):
            hi = 1.0  # a multiple of 2π lies in [a, b]
        if math.floor((b - math.pi) / (2 * math.pi)) >= math.ceil((a - math.pi) / (2 * math.pi)):
            lo = -1.0
        return lo, hi

    def free_may_fire(self, cone) -> bool:
        lo, hi = self.component_range(cone[0], cone[1] + 1e-6)
        return not (hi < self.lo - self.eps or lo > self.hi + self.eps)

    def speeds_may_fire(self, t, spans: Sequence[Tuple[float, float]]) -> bool:
        """Some σ t̂, σ in one of ``spans``, has a component u · (σ t̂) the predicate may accept
        (with a hair more slack than the checker's)."""
        a = math.cos(mech.angle_of(t) - self.axis)
        w_lo, w_hi = self.lo - self.eps - MARK_SLACK, self.hi + self.eps + MARK_SLACK
        return any(max(s0 * a, s1 * a) >= w_lo and min(s0 * a, s1 * a) <= w_hi for s0, s1 in spans)

    @staticmethod
    def wall_speeds(beh: mech.Behaviour, s: float) -> List[Tuple[float, float]]:
        """Signed speeds along a wall (``beh`` its :func:`mechanics.edge_behaviour`), as
        ``certify.VelocityRule.wall_speeds``; the fast slides start a hair below ``s``."""
        s = min(s, 1.0)
        fast = s * (1 - MARK_SLACK_REL)
        spans = [(-s, s)] if beh.may_stop else []
        if beh.slide_forward:
            spans.append((fast, 1.0))
        if beh.slide_back:
            spans.append((-1.0, -fast))
        return spans

    def wall_must_fire(self, t) -> bool:
        a = abs(math.cos(mech.angle_of(t) - self.axis))
        return a + self.eps <= min(self.hi, -self.lo)


#: Absolute slack (fractions of the nominal speed) of the planner's VELOCITY tests over the checker's.
MARK_SLACK = 1e-9
#: Relative slack of the planner's slowest slide below the stop rule's speed.
MARK_SLACK_REL = 1e-6


def _vertex_velocity_fires(mark: VelocityMark, beh, beh_in, beh_out, t_in, t_out, s: float, free_fires: bool) -> bool:
    """Some velocity of the part at a vertex of F may satisfy ``mark``: a creep along either
    wall where it may stop there, each wall's own speeds (sliding onto or off the vertex;
    slides off it count as slides of that wall), free flight where it may leave."""
    slow = [(-s, s)] if beh.may_stop else []
    spans_in = slow + mark.wall_speeds(replace(beh_in, slide_back=beh_in.slide_back or beh.slide_back), s)
    spans_out = slow + mark.wall_speeds(replace(beh_out, slide_forward=beh_out.slide_forward or beh.slide_forward), s)
    if mark.speeds_may_fire(t_in, spans_in) or mark.speeds_may_fire(t_out, spans_out):
        return True
    return (beh.may_leave or beh_in.may_leave or beh_out.may_leave) and free_fires


def _mark_velocity(
    space: FreeSpace, parts: "_Parts", cone, goal, mark: VelocityMark, tol: float, stop_speed_fraction: float, surf
) -> None:
    """Mark a complex with a VELOCITY predicate (``mark``; its ``terminal`` says how).

    Runs after every cell's successors are known.  Last motion: a cell
    where the predicate may fire outside the goal is bad, and a wall cell
    is absorbing when it lies in the goal, the cone cannot leave its
    C-surface, every velocity on it satisfies the predicate and the cell
    grown by ``travel`` along its surface stays on that surface and in the
    goal.  An earlier motion (``terminal``): a wall or vertex cell where it
    may fire is a place the motion may end (``may_stop``), a free cell where
    it may fire is bad.
    """
    cover = None if mark.terminal else _goal_cover(goal, tol)
    free_fires = mark.free_may_fire(cone)
    surfaces = space.surfaces
    damper = _Damper.of(surfaces, stop_speed_fraction)
    s = stop_speed_fraction
    behs: Dict[int, mech.Behaviour] = {}

    def edge_beh(i: int) -> mech.Behaviour:
        if i not in behs:
            behs[i] = damper.edge(cone, i)
        return behs[i]

    def tangent(i: int):
        srf = surfaces[i]
        return (srf.b[0] - srf.a[0], srf.b[1] - srf.a[1])

    for vc, c in enumerate(parts.cells):
        if c.bad:
            continue
        inside = mark.terminal or (cover is not None and bool(cover.covers(c.geom)))
        if c.kind == FACE:
            if free_fires and not (inside and not mark.terminal):
                c.bad, c.reason = (
                    True,
                    "the velocity predicate may fire here, "
                    + ("in free flight" if mark.terminal else "outside the goal"),
                )
            continue
        if c.kind == VERTEX:
            edges = parts.vertex_edges.get(vc)
            fires = True
            if edges is not None and int(surf[edges[0]]) >= 0 and int(surf[edges[1]]) >= 0:
                s_in, s_out = int(surf[edges[0]]), int(surf[edges[1]])
                d_in, d_out = tangent(s_in), tangent(s_out)
                beh = damper.vertex(cone, s_in, s_out, d_in, d_out)
                fires = _vertex_velocity_fires(mark, beh, edge_beh(s_in), edge_beh(s_out), d_in, d_out, s, free_fires)
            if fires and mark.terminal:
                c.may_stop = True
            elif fires and not inside:
                c.bad, c.reason = True, "the velocity predicate may fire here, outside the goal"
            continue
        assert c.surface is not None
        srf = surfaces[c.surface]
        t = tangent(c.surface)
        beh = edge_beh(c.surface)
        leave = beh.may_leave
        if mark.speeds_may_fire(t, mark.wall_speeds(beh, s)) or (leave and free_fires):
            if mark.terminal:
                c.may_stop = True
                continue
            if not inside:
                c.bad, c.reason = True, "the velocity predicate may fire here, outside the goal"
                continue
        if mark.terminal or leave or not inside or not mark.wall_must_fire(t):
            continue
        (px, py), (qx, qy) = c.geom.coords
        length = math.hypot(t[0], t[1])
        ux, uy = t[0] / length, t[1] / length
        d = mark.travel
        ext = (
            LineString([(px - d * ux, py - d * uy), (qx + d * ux, qy + d * uy)])
            if ux * (qx - px) + uy * (qy - py) >= 0
            else LineString([(px + d * ux, py + d * uy), (qx - d * ux, qy - d * uy)])
        )
        e0, e1 = ext.coords
        u0 = ((e0[0] - srf.a[0]) * ux + (e0[1] - srf.a[1]) * uy) / length
        u1 = ((e1[0] - srf.a[0]) * ux + (e1[1] - srf.a[1]) * uy) / length
        if min(u0, u1) < 0 or max(u0, u1) > 1:
            continue  # the wall may end (or turn) within the travel
        if cover is not None and cover.covers(ext):
            c.absorbing = True
            c.succ = []


#: 10 ** POINT_KEY_DIGITS: point keys are multiples of its inverse.
_KEY_SCALE = 10.0**tolerances.POINT_KEY_DIGITS


def point_key(p) -> Tuple[float, float]:
    """A point rounded to 1e-9 (``tolerances.POINT_KEY_DIGITS``): how cells of
    one complex find shared vertices.

    Each coordinate is ``round(x × 10⁹) / 10⁹`` in doubles, which
    :func:`point_keys` computes for many points at once with the same result
    (a scaled round-half-even, not Python's decimal ``round(x, 9)``, which is
    several times slower).

    Examples
    --------
    >>> point_key((0.1 + 0.2, 1.0000000004))
    (0.3, 1.0)
    """
    return (round(p[0] * _KEY_SCALE) / _KEY_SCALE, round(p[1] * _KEY_SCALE) / _KEY_SCALE)


def point_keys(coords: np.ndarray) -> List[Tuple[float, float]]:
    """:func:`point_key` of every row of an (n, 2) array, in one pass.

    Examples
    --------
    >>> pts = np.array([[0.1 + 0.2, 2.5e-10], [-3.0000000006, 7.0]])
    >>> point_keys(pts) == [point_key(p) for p in pts.tolist()]
    True
    """
    if not len(coords):
        return []
    return list(map(tuple, (np.rint(np.asarray(coords, float) * _KEY_SCALE) / _KEY_SCALE).tolist()))


def _arrangement_faces(
    space: FreeSpace,
    bsegs,
    rays,
    extra: Sequence[Tuple[Point, Point]] = (),
    check: Callable[[], None] = _no_check,
):
    """The 2-D cells: faces of F's split boundary and the ray segments, noded.

    Precondition: ray ends coincide with split points (same formula,
    :func:`_split_boundary`), so each foot is a shared vertex after
    noding; so do the ends of the ``extra`` segments inside F (the
    absorbing core's boundary, :func:`_absorb_lines`) that lie on F's
    boundary.  Only positive-area faces whose interior point lies in F are
    kept (docs/DESIGN.md §4.7), oriented counter-clockwise (F's interior on the left
    of every exterior side).  Returns ``(faces, boundary segment geometries)``.
    ``check`` is polled while the segments are noded (:func:`_polled`); the
    polygonization holds the interpreter and is the one step it cannot stop,
    so ``check`` is told its estimated length first (:func:`_check_before_block`).
    """
    ray_segs = [(s, e) for s, e, _, _ in rays if s != e] + [(p, q) for p, q in extra if p != q]
    bseg_geoms = shapely.linestrings(np.asarray(bsegs, float).reshape(-1, 2, 2))
    all_lines = bseg_geoms
    if ray_segs:
        all_lines = np.concatenate([bseg_geoms, shapely.linestrings(np.asarray(ray_segs, float))])
    t0 = time.perf_counter()
    noded = _polled(check, shapely.union_all, all_lines)
    noding = time.perf_counter() - t0
    # The polygonization holds the interpreter: nothing can stop it once it runs.
    estimate = POLYGONIZE_PER_NODING * noding + POLYGONIZE_PER_VERTEX * shapely.get_num_coordinates(noded)
    _check_before_block(check, estimate)
    raw_faces = shapely.get_parts(shapely.polygonize([noded]))
    check()
    region = space.region
    shapely.prepare(region)
    keep = np.zeros(len(raw_faces), bool)
    if len(raw_faces):
        keep = (shapely.area(raw_faces) > 0) & shapely.contains(region, shapely.point_on_surface(raw_faces))
    return list(shapely.orient_polygons(raw_faces[keep], exterior_cw=False)), bseg_geoms


def _face_rings(faces, check: Callable[[], None] = _no_check):
    """Per face, its rings (exterior first) as open lists of (x, y) tuples and the same as
    point keys (:func:`point_keys`, computed for every coordinate at once); then every
    side, in face / ring / side order, as its start and end points (two (n, 2) arrays)
    and its pair of end keys."""
    if not faces:
        return [], [], np.zeros((0, 2)), np.zeros((0, 2)), []
    rings, owner = shapely.get_rings(np.asarray(faces, dtype=object), return_index=True)
    coords, ring_of = shapely.get_coordinates(rings, return_index=True)
    check()
    bounds = [0, *(np.flatnonzero(np.diff(ring_of)) + 1).tolist(), len(coords)]
    pts = list(map(tuple, coords.tolist()))
    keys = point_keys(coords)
    check()
    out: List[List[List[Tuple[float, float]]]] = [[] for _ in faces]
    out_keys: List[List[List[Tuple[float, float]]]] = [[] for _ in faces]
    for n, (f, lo, hi) in enumerate(zip(owner.tolist(), bounds[:-1], bounds[1:])):
        if n % CHECK_EVERY == 0:
            check()
        out[f].append(pts[lo : hi - 1])  # rings are closed: drop the repeated point
        out_keys[f].append(keys[lo : hi - 1])
    # A ring's sides run from each point to the next; its last point repeats the first.
    starts = np.ones(len(coords), bool)
    starts[np.asarray(bounds[1:]) - 1] = False
    side_keys = list(itertools.compress(zip(keys, keys[1:]), starts[:-1].tolist()))
    first = np.flatnonzero(starts)
    return out, out_keys, coords[first], coords[first + 1], side_keys


@dataclass
class _Parts:
    """The cells of one complex while they are made, and the indices the steps share."""

    cells: List[Cell]
    #: point_key of an F vertex -> its VERTEX cell.
    vertex_index: Dict[Tuple[float, float], int]
    #: VERTEX cell -> (incoming, outgoing) boundary edge index.
    vertex_edges: Dict[int, Tuple[int, int]]
    #: Key of a boundary piece (its sorted end keys) -> its EDGE cell.
    edge_cells: Dict[Tuple, int] = field(default_factory=dict)
    #: EDGE cell -> its ends, as the first face found it.
    edge_ends: Dict[int, Tuple[Tuple[float, float], Tuple[float, float]]] = field(default_factory=dict)
    #: Key of a side inside F (a ray segment) -> (face, outward normal angle) of the faces along it.
    seg_faces: Dict[Tuple, List[Tuple[int, float]]] = field(default_factory=dict)
    #: (face cell, vertex cell, from, to): the face's angular sector at an F vertex.
    face_vertex_sectors: List[Tuple[int, int, float, float]] = field(default_factory=list)
    #: point_key of the interior ray sources whose faces pass motion through them
    #: (:func:`_point_passages`), and (face, key, from, to): each face's sector there.
    passage_keys: set = field(default_factory=set)
    passage_sectors: List[Tuple[int, Tuple[float, float], float, float]] = field(default_factory=list)


def _vertex_cells(space: FreeSpace, A: np.ndarray) -> _Parts:
    """One VERTEX cell per vertex of F, in ``space.rings`` order (cell i is A[i])."""
    cells: List[Cell] = []
    vertex_index: Dict[Tuple[float, float], int] = {}
    vertex_edges: Dict[int, Tuple[int, int]] = {}
    ring_start = 0
    keys = point_keys(A[: sum(len(ring) for ring in space.rings)])
    for ring in space.rings:
        m = len(ring)
        for k in range(m):
            i_out = ring_start + k
            vertex_index[keys[i_out]] = len(cells)
            vertex_edges[len(cells)] = (ring_start + (k - 1) % m, i_out)
            cells.append(Cell(VERTEX, None))
        ring_start += m
    if cells:  # the vertex points, made in one batch
        for c, g in zip(cells, shapely.points(A[: len(cells)])):
            c.geom = g
    return _Parts(cells, vertex_index, vertex_edges)


def _side_key(kp, kq) -> Tuple:
    """A side's key: its two end keys, in order (either direction gives the same key)."""
    return (kp, kq) if kp < kq else (kq, kp)


@dataclass
class _FaceSides:
    """Every face's sides, and the boundary piece each lies on."""

    #: Per face, its rings (exterior first) as open lists of points.
    rings: List[List[List[Tuple[float, float]]]]
    #: The same, as point keys.
    keys: List[List[List[Tuple[float, float]]]]
    #: For every side, in face / ring / side order: the nearest boundary piece
    #: (index into the split boundary) and its distance (inf: none near).
    nearest: np.ndarray
    dist: np.ndarray
    #: Every side's key (:func:`_side_key`) and outward normal angle (F's
    #: interior, the face, on its left), in the same order.
    side_key: List[Tuple]
    out_angle: np.ndarray


def _match_face_sides(
    faces, bsegs, bseg_geoms, max_distance: float, check: Callable[[], None] = _no_check
) -> _FaceSides:
    """Which split boundary piece each face side lies on.

    A side whose end keys are those of exactly one boundary piece is that
    piece (distance 0).  The rest (ray segments, tiny pieces with equal end
    keys, pieces GEOS noded differently) go to one nearest-piece query by
    midpoint, up to ``max_distance``; beyond it a side is inside F.
    """
    piece_of_key: Dict[Tuple, int] = {}
    ends = point_keys(np.asarray(bsegs, float).reshape(-1, 2)) if len(bsegs) else []
    for k in range(len(bsegs)):
        if k % CHECK_EVERY == 0:
            check()
        kp, kq = ends[2 * k], ends[2 * k + 1]
        kk = _side_key(kp, kq)
        # Keys shared by two segments, or by both ends of a tiny one, are
        # ambiguous: those go to the nearest-segment query.
        piece_of_key[kk] = -1 if (kk in piece_of_key or kp == kq) else k
    rings_of, keys_of, p, q, all_keys = _face_rings(faces, check)
    check()
    side_key = [_side_key(kp, kq) for kp, kq in all_keys]
    pieces = [piece_of_key.get(k, -1) for k in side_key]
    nearest = np.asarray(pieces, int) if pieces else np.full(0, -1)
    dist = np.where(nearest >= 0, 0.0, np.inf)
    check()
    miss = np.flatnonzero(nearest < 0)
    if len(miss):
        mids = (p[miss] + q[miss]) / 2
        near, d = shapely.STRtree(bseg_geoms).query_nearest(
            shapely.points(mids), max_distance=max_distance, return_distance=True, all_matches=False
        )
        nearest[miss[near[0]]] = near[1]
        dist[miss[near[0]]] = d
    return _FaceSides(rings_of, keys_of, nearest, dist, side_key, _out_angles(p, q))


def _out_angles(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The outward normal angle of each side p -> q (rows; its left is inside): atan2(−dx, dy)
    of the unit direction (a zero-length side: of (−0, 0))."""
    if not len(p):
        return np.zeros(0)
    dx, dy = q[:, 0] - p[:, 0], q[:, 1] - p[:, 1]
    ln = np.hypot(dx, dy)
    ln[ln == 0] = 1e-300  # no tolerance: only guards a zero-length side
    return np.arctan2(-dx / ln, dy / ln)


def _cone_crosses(cone, out_angle: np.ndarray) -> np.ndarray:
    """:func:`_crosses` for many angles: the arc test of ``mechanics.arcs_intersect``
    (centred distance within the half-widths plus its slack) against each side's
    half-plane of outward directions, in arrays."""
    if cone[1] < 0:
        return np.zeros(len(out_angle), bool)
    return np.abs(_wrap(cone[0] - out_angle)) <= cone[1] + math.pi / 2 + mech.ANGLE_TOL


def _crosses(cone, out_angle: float) -> bool:
    """Some velocity of the cone has a positive component along ``out_angle`` (:func:`_cone_crosses`
    of one angle)."""
    return bool(_cone_crosses(cone, np.asarray([out_angle], float))[0])


def _face_sectors(parts: _Parts, fid: int, coords, keys) -> None:
    """The angular sector of face ``fid`` at each F vertex on one of its rings.

    Precondition: ``coords`` is a ring of the face oriented with the face on
    its left, so at a vertex the face spans from the next side's direction
    counter-clockwise to the previous side's.
    """
    m = len(coords)
    for i in range(m):
        vc = parts.vertex_index.get(keys[i])
        passage = keys[i] in parts.passage_keys
        if vc is None and not passage:
            continue
        prev_p, nxt_p = coords[(i - 1) % m], coords[(i + 1) % m]
        a_from = math.atan2(nxt_p[1] - coords[i][1], nxt_p[0] - coords[i][0])
        a_to = math.atan2(prev_p[1] - coords[i][1], prev_p[0] - coords[i][0])
        if vc is not None:
            parts.face_vertex_sectors.append((fid, vc, a_from, a_to))
        else:
            parts.passage_sectors.append((fid, keys[i], a_from, a_to))


def _face_cells(
    parts: _Parts,
    faces,
    sides: _FaceSides,
    bowner,
    surf,
    cone,
    boundary_tol: float,
    check: Callable[[], None] = _no_check,
) -> None:
    """A FACE cell per face, after the vertex cells; EDGE cells as their sides meet C-surfaces.

    A side lies on a boundary piece when its matched piece is within
    ``boundary_tol`` (frame units); otherwise it is inside F, a ray segment,
    recorded for :func:`_ray_face_crossings` with its outward normal.  On
    the workspace box the face is bad when the cone may cross the side
    (reaching the box is failure).  On a C-surface the side is an EDGE cell
    (one per piece, shared by key); the cone may carry the part from the
    face onto it, and a part leaving the C-surface enters this face.
    """
    on = sides.dist <= boundary_tol
    owner = np.full(len(on), -1)
    if on.any():
        owner[on] = np.asarray(bowner)[sides.nearest[on]]
    # The C-surface of the boundary edge each side lies on (negative: the box), None inside F.
    surface_of = [int(surf[e]) if e >= 0 else None for e in owner.tolist()]
    angles = sides.out_angle.tolist()
    crossing = _cone_crosses(cone, sides.out_angle).tolist()
    cells, seg_faces, edge_cells, edge_ends = parts.cells, parts.seg_faces, parts.edge_cells, parts.edge_ends
    j = 0
    for n, (f, rings, ring_keys) in enumerate(zip(faces, sides.rings, sides.keys)):
        if n % CHECK_EVERY == 0:
            check()
        fid = len(cells)
        face = Cell(FACE, f)
        cells.append(face)
        for coords, keys in zip(rings, ring_keys):
            for p, q in zip(coords, coords[1:] + coords[:1]):
                s, key = surface_of[j], sides.side_key[j]
                if s is None:
                    seg_faces.setdefault(key, []).append((fid, angles[j]))
                elif s < 0:
                    if crossing[j]:
                        face.bad, face.reason = True, "may leave the workspace"
                else:
                    ec = edge_cells.get(key)
                    if ec is None:
                        ec = edge_cells[key] = len(cells)
                        # Geometry made in one batch by _add_contact_behaviour.
                        cells.append(Cell(EDGE, None, surface=s))
                        edge_ends[ec] = (p, q)
                    cells[ec].leave_face = fid
                    if crossing[j]:
                        face.succ.append(ec)
                j += 1
            _face_sectors(parts, fid, coords, keys)


def _point_passages(parts: _Parts, cone) -> None:
    """Free flight through an interior ray source: face to the faces across the point.

    At a ray source x inside F (an absorbing core's vertex, a caller's point
    source) faces may meet at x alone: the wedge between the two reversed
    rays from x leads into the wedge between the forward ones only through
    x.  A face whose sector at x some velocity of the cone leaves towards x
    gets as successors the other faces at x whose sectors the cone points
    into (motion through a point takes no time and changes nothing else).
    Ends with the successors it touched sorted and without repeats.
    """
    at: Dict[Tuple[float, float], List[Tuple[int, float, float]]] = {}
    for fid, key, a_from, a_to in parts.passage_sectors:
        at.setdefault(key, []).append((fid, a_from, a_to))
    back_cone = (cone[0] + math.pi, cone[1])
    cells = parts.cells
    for lst in at.values():
        into = [g for g, a, b in lst if mech.arcs_intersect(cone, mech.arc_from_to(a, b))]
        for fid, a, b in lst:
            if mech.arcs_intersect(back_cone, mech.arc_from_to(a, b)):
                cells[fid].succ = sorted(set(cells[fid].succ) | {g for g in into if g != fid})


def _ray_face_crossings(parts: _Parts, cone, check: Callable[[], None] = _no_check) -> None:
    """Free flight across ray segments: face to the faces beside it.

    One-way by construction (:func:`_widened_cone`): a ray segment is
    parallel to an edge of the widened cone, so the behaviour cone crosses
    it from one side only.
    """
    cells = parts.cells
    lists = list(parts.seg_faces.values())
    hits = iter(_cone_crosses(cone, np.asarray([a for lst in lists for _, a in lst], float)).tolist())
    for n, lst in enumerate(lists):
        if n % CHECK_EVERY == 0:
            check()
        for fid, _ in lst:
            if next(hits):
                for gid, _ in lst:
                    if gid != fid:
                        cells[fid].succ.append(gid)


def _collector_paused(fn):
    """``fn`` with Python's cyclic garbage collector off while it runs (as it was, after).

    A complex allocates tens of thousands of small lists and tuples, which
    sets off full collections over everything the process holds (about a
    tenth of the time on 1,000 edges); building one makes no reference
    cycles that need collecting meanwhile.
    """

    @functools.wraps(fn)
    def paused(*args, **kwargs):
        was = gc.isenabled()
        gc.disable()
        try:
            return fn(*args, **kwargs)
        finally:
            if was:
                gc.enable()

    return paused


@_collector_paused
def build_complex(
    space: FreeSpace,
    theta: float,
    eps_v: float,
    goal=None,
    *,
    eta: float = DEFAULT_ETA,
    stop_speed_fraction: float = DEFAULT_STOP_SPEED_FRACTION,
    splits: Optional[Dict[int, List[float]]] = None,
    point_sources: Sequence[Point] = (),
    tol: float = GEOM_TOL,
    absorb=None,
    check: Callable[[], None] = _no_check,
    velocity: Optional[VelocityMark] = None,
) -> Complex:
    """Cell complex and transition graph for command θ (docs/DESIGN.md §4.3–4.4).

    Parameters
    ----------
    space : FreeSpace
    theta : commanded direction (radians)
    eps_v : control error half-angle (radians), ``0 <= eps_v < pi/2``
    goal : shapely Polygon or None
        C-surfaces are split where its boundary crosses them so that every
        1-D cell is inside or outside it.
    eta : widening of the cone (radians), > 0
    stop_speed_fraction : the executor's stop threshold (fraction of the
        nominal speed); slides slower than this count as stopping.
    splits : {boundary edge index: [parameters in (0, 1)]}, optional
        Extra cut points on F's boundary edges (edge order as in
        ``space.rings``), so that 1-D cells nest inside caller-defined
        intervals.
    point_sources : points of F's interior, optional
        Extra ray sources (rays in all four directions), e.g. the corners of
        a start piece, so that free cells split along its shadow.
    tol : frame units, relative to the workspace's size
        A face side this close to F's boundary (× the workspace's larger
        side) lies on it, and a point this close is on it.
    absorb : shapely Polygon or MultiPolygon, optional
        The absorbing core K of a POSITION predicate (:func:`absorbing_core`):
        where the part, once there, is sure to be stopped by the predicate
        at the executor's next step.  K's boundary inside F joins the
        arrangement as segments that block nothing, its vertices are ray
        sources and its crossings with C-surfaces cut them, so every cell
        lies inside or outside K; the cells inside are ``absorbing`` (no
        successors, success).  Absorbing cells only cut motions short, so
        the rest places reachable with K are among those without it.  None
        (or empty): no absorption, the complex of today exactly.
    check : callable, optional
        Called between the steps and every :data:`CHECK_EVERY` items of the
        long loops; it stops the construction by raising (e.g. a
        :class:`finemotion.core.termination.Termination`'s ``check``), so
        that a complex of many cells does not outlive a time limit.
    velocity : VelocityMark, optional
        A VELOCITY predicate (:func:`_mark_velocity`): cells where it may
        fire outside ``goal`` are bad, wall cells in the goal where it must
        fire are absorbing.
    """
    cone, dirs = _widened_cone(theta, eps_v, eta)
    scale = _workspace_scale(space)
    A, B, surf = _boundary_arrays(space)
    goal_cuts, edge_sources, inner = _ray_sources(space, A, B, goal, point_sources, scale, tol=tol)
    k_segs: List[Tuple[Point, Point]] = []
    if absorb is not None and not absorb.is_empty:
        k_segs, k_inner, k_on_edge = _absorb_lines(space, A, B, absorb, scale, tol=tol)
        inner = list(inner) + k_inner
        for e, u in k_on_edge:
            goal_cuts.setdefault(e, []).append(u)
            edge_sources.append((e, u))
    else:
        absorb = None
    check()
    rays = _cast_rays(space, A, B, dirs, scale, edge_sources, inner)
    check()
    bsegs, bowner = _split_boundary(A, B, _boundary_cuts(rays, goal_cuts, splits))
    faces, bseg_geoms = _arrangement_faces(space, bsegs, rays, k_segs, check)
    check()
    parts = _vertex_cells(space, A)
    if absorb is not None:
        parts.passage_keys = {point_key(p) for p in inner} - set(parts.vertex_index)
    sides = _match_face_sides(faces, bsegs, bseg_geoms, 2 * tol * scale, check)
    _face_cells(parts, faces, sides, bowner, surf, cone, tol * scale, check)
    _ray_face_crossings(parts, cone, check)
    check()
    _add_contact_behaviour(space, parts, A, B, surf, cone, goal, stop_speed_fraction)
    if absorb is not None:
        _point_passages(parts, cone)
        _mark_absorbing(parts.cells, absorb)
    if velocity is not None:
        _mark_velocity(space, parts, cone, goal, velocity, tol, stop_speed_fraction, surf)
    check()
    tree = shapely.STRtree([c.geom for c in parts.cells])
    cx = Complex(theta=theta, eps_v=eps_v, eta=eta, cells=parts.cells, tree=tree)
    _mark_sccs(cx, check)
    return cx


# ---------------------------------------------------------------------------
# Contact behaviour (LMT's generalized damper, docs/DESIGN.md §1; mechanics.py)
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Damper:
    """Per C-surface: stop angle, friction angle φ = atan μ and inward normal's angle,
    over every admissible world (mechanics.surface_angles), and the normals' tilt."""

    stop: List[float]
    phi: List[float]
    normal: List[float]
    tilt: float = 0.0

    @classmethod
    def of(cls, surfaces, stop_speed_fraction: float) -> "_Damper":
        angles = [mech.surface_angles(s.mu_lo, s.mu_hi, stop_speed_fraction, s.normal_tilt) for s in surfaces]
        return cls(
            [a for a, _ in angles],
            [p for _, p in angles],
            [mech.angle_of(s.normal) for s in surfaces],
            max((s.normal_tilt for s in surfaces), default=0.0),
        )

    def vertex(self, cone, s_in: int, s_out: int, d_in, d_out) -> mech.Behaviour:
        """The cone's behaviour at the vertex where C-surface ``s_in`` (direction ``d_in``) meets ``s_out``."""
        turn = mech.wrap(math.atan2(d_out[1], d_out[0]) - math.atan2(d_in[1], d_in[0]))
        return _vertex_behaviour(
            cone,
            self.normal[s_in],
            self.normal[s_out],
            self.stop[s_in],
            self.stop[s_out],
            turn,
            self.phi[s_in],
            self.phi[s_out],
            self.tilt,
        )

    def edge(self, cone, s_idx: int) -> mech.Behaviour:
        """The cone's behaviour on C-surface ``s_idx``."""
        return _edge_behaviour(cone, self.normal[s_idx], self.stop[s_idx], self.phi[s_idx], self.tilt)


# The contact rules are pure functions of their angles, which the walls and vertices of one
# shape repeat (a complex asks for thousands): each distinct question is answered once.
_vertex_behaviour = functools.lru_cache(maxsize=1 << 14)(mech.vertex_behaviour)
_edge_behaviour = functools.lru_cache(maxsize=1 << 14)(mech.edge_behaviour)


def _goal_cover(goal, tol: float):
    """The goal grown by ``tol`` (prepared), or None: a 1-D or 0-D cell it covers is in the goal."""
    if goal is None or goal.is_empty:
        return None
    cover = goal.buffer(tol)
    shapely.prepare(cover)
    return cover


def _edge_pieces(parts: _Parts, surfaces) -> Tuple[Dict[int, List[Tuple[float, int]]], List[int], List]:
    """EDGE cells ordered along their C-surfaces, to find slide neighbours.

    Returns ``(pieces_on, order, ends)``: ``pieces_on[s]`` lists (parameter
    of the first end on surface s, EDGE cell), sorted along the surface;
    ``order`` the EDGE cells in creation order and ``ends`` their ends
    oriented like their C-surface (F on the left of a -> b).
    """
    pieces_on: Dict[int, List[Tuple[float, int]]] = {}
    order = list(parts.edge_cells.values())
    ends = []
    for ec in order:
        c = parts.cells[ec]
        assert c.surface is not None  # an EDGE cell lies on a C-surface
        p, q = parts.edge_ends[ec]
        s = surfaces[c.surface]
        tx, ty = s.b[0] - s.a[0], s.b[1] - s.a[1]
        if (q[0] - p[0]) * tx + (q[1] - p[1]) * ty < 0:
            p, q = q, p
        ends.append((p, q))
        u0 = ((p[0] - s.a[0]) * tx + (p[1] - s.a[1]) * ty) / (tx * tx + ty * ty)
        pieces_on.setdefault(c.surface, []).append((u0, ec))
    for lst in pieces_on.values():
        lst.sort()
    return pieces_on, order, ends


def _edge_geometry(cells: List[Cell], order: List[int], ends, goal_cover) -> None:
    """The EDGE cells' segments (oriented ends, one batch) and whether the goal covers each."""
    if not order:
        return
    geoms = shapely.linestrings(np.asarray(ends, float))
    in_goal = shapely.covers(goal_cover, geoms) if goal_cover is not None else np.zeros(len(order), bool)
    for ec, g, ig in zip(order, geoms, in_goal.tolist()):
        cells[ec].geom = g
        cells[ec].in_goal = ig


def _edge_successors(parts: _Parts, pieces_on, surfaces, damper: _Damper, cone) -> None:
    """Successors of EDGE cells: leave into the face, slide to a neighbour, stick.

    Precondition: ``pieces_on`` from :func:`_edge_pieces`.  A slide goes to
    the next piece along the surface, or at its end to the vertex cell of
    the surface's end; a behaviour :mod:`mechanics` does not cover, or a
    slide with nowhere to go, makes the cell bad.
    """
    cells = parts.cells
    for s_idx, lst in pieces_on.items():
        s = surfaces[s_idx]
        beh = damper.edge(cone, s_idx)
        va = parts.vertex_index.get(point_key(s.a))
        vb = parts.vertex_index.get(point_key(s.b))
        for j, (_, ec) in enumerate(lst):
            c = cells[ec]
            c.succ = []
            if beh.may_leave and c.leave_face is not None:
                c.succ.append(c.leave_face)
            if beh.slide_forward:
                c.succ.append(lst[j + 1][1] if j + 1 < len(lst) else vb)
            if beh.slide_back:
                c.succ.append(lst[j - 1][1] if j > 0 else va)
            c.may_stop = beh.may_stop
            if not beh.covered or any(x is None for x in c.succ):
                c.bad, c.reason = True, "unmodelled contact behaviour"


def _face_vertex_entries(parts: _Parts, cone) -> Dict[int, List[Tuple[int, float, float]]]:
    """Face -> vertex transitions, and each vertex's face sectors.

    A face reaches an F vertex on its boundary when some velocity of the
    cone points from inside the face's sector at the vertex towards it.
    Returns, per VERTEX cell, its (face, from, to) sectors.
    """
    sectors_at: Dict[int, List[Tuple[int, float, float]]] = {}
    back_cone = (cone[0] + math.pi, cone[1])
    enters = _cone_meets_sectors(back_cone, parts.face_vertex_sectors)
    for (fid, vc, a_from, a_to), hit in zip(parts.face_vertex_sectors, enters):
        sectors_at.setdefault(vc, []).append((fid, a_from, a_to))
        if hit:
            parts.cells[fid].succ.append(vc)
    return sectors_at


def _cone_meets_sectors(cone, sectors: Sequence[Tuple[int, int, float, float]]) -> List[bool]:
    """``mechanics.arcs_intersect(cone, mechanics.arc_from_to(a_from, a_to))`` for every
    (face, vertex, a_from, a_to) of ``sectors``, in arrays (the same operations)."""
    if not sectors or cone[1] < 0:
        return [False] * len(sectors)
    ang = np.asarray([(a, b) for _, _, a, b in sectors], float)
    half = np.mod(ang[:, 1] - ang[:, 0], mech.TWO_PI) / 2.0
    centre = _wrap(ang[:, 0] + half)
    return (np.abs(_wrap(cone[0] - centre)) <= cone[1] + half + mech.ANGLE_TOL).tolist()


def _wrap(a: np.ndarray) -> np.ndarray:
    """``mechanics.wrap`` of every angle: into (−π, π]."""
    a = np.fmod(a + math.pi, mech.TWO_PI)
    return np.where(a <= 0.0, a + mech.TWO_PI, a) - math.pi


def _vertex_successors(parts: _Parts, pieces_on, sectors_at, A, B, surf, damper: _Damper, cone, goal_cover) -> None:
    """Successors of VERTEX cells: slide onto an incident piece, leave into a face, stick.

    A vertex on the workspace box is bad (and may stop there).  Otherwise
    :func:`mechanics.vertex_behaviour` of the two incident C-surfaces
    decides: a slide back goes to the last piece of the incoming surface, a
    slide forward to the first piece of the outgoing one, leaving to every
    face sector the cone points into.
    """
    cells = parts.cells
    order = list(parts.vertex_edges)
    covered = (
        shapely.covers(goal_cover, [cells[vc].geom for vc in order]).tolist()
        if goal_cover is not None and order
        else [False] * len(order)
    )
    for vc, in_goal in zip(order, covered):
        i_in, i_out = parts.vertex_edges[vc]
        c = cells[vc]
        s_in, s_out = int(surf[i_in]), int(surf[i_out])
        if s_in < 0 or s_out < 0:
            c.bad, c.reason = True, "on the workspace boundary"
            c.may_stop = True
            continue
        beh = damper.vertex(cone, s_in, s_out, B[i_in] - A[i_in], B[i_out] - A[i_out])
        c.may_stop = beh.may_stop
        c.in_goal = bool(in_goal)
        lst_in, lst_out = pieces_on.get(s_in, []), pieces_on.get(s_out, [])
        if beh.slide_back and lst_in:
            c.succ.append(lst_in[-1][1])
        if beh.slide_forward and lst_out:
            c.succ.append(lst_out[0][1])
        if beh.may_leave:
            for fid, a_from, a_to in sectors_at.get(vc, []):
                if mech.arcs_intersect(cone, mech.arc_from_to(a_from, a_to)):
                    c.succ.append(fid)
        if not beh.covered:
            c.bad, c.reason = True, "unmodelled contact behaviour"


def _add_contact_behaviour(
    space: FreeSpace, parts: _Parts, A, B, surf, cone, goal, stop_speed_fraction, *, tol: float = GEOM_TOL
) -> None:
    """Successors of edge and vertex cells, and face-to-vertex transitions.

    Runs after every face, edge and vertex cell exists; ends with every
    cell's successors sorted and without repeats.  A 1-D or 0-D cell is in
    the goal when the goal grown by ``tol`` covers it.
    """
    surfaces = space.surfaces
    damper = _Damper.of(surfaces, stop_speed_fraction)
    goal_cover = _goal_cover(goal, tol)
    pieces_on, order, ends = _edge_pieces(parts, surfaces)
    _edge_geometry(parts.cells, order, ends, goal_cover)
    _edge_successors(parts, pieces_on, surfaces, damper, cone)
    sectors_at = _face_vertex_entries(parts, cone)
    _vertex_successors(parts, pieces_on, sectors_at, A, B, surf, damper, cone, goal_cover)
    for c in parts.cells:
        c.succ = sorted(set(c.succ))


# ---------------------------------------------------------------------------
# Graph analysis
# ---------------------------------------------------------------------------


def _tarjan(succ: List[List[int]], check: Callable[[], None] = _no_check) -> List[List[int]]:
    """Strongly connected components in reverse topological order (iterative);
    ``check`` is called every :data:`CHECK_EVERY` roots."""
    n = len(succ)
    index = [-1] * n
    low = [0] * n
    on = [False] * n
    stack: List[int] = []
    comps: List[List[int]] = []
    counter = 0
    for root in range(n):
        if root % CHECK_EVERY == 0:
            check()
        if index[root] >= 0:
            continue
        work = [(root, 0)]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on[root] = True
        while work:
            v, i = work[-1]
            if i < len(succ[v]):
                work[-1] = (v, i + 1)
                w = succ[v][i]
                if index[w] < 0:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on[w] = True
                    work.append((w, 0))
                elif on[w]:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    u = work[-1][0]
                    low[u] = min(low[u], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on[w] = False
                        comp.append(w)
                        if w == v:
                            break
                    comps.append(comp)
    return comps


def _progressive(cx: Complex, i: int, *, tol: float = tolerances.PROGRESS_TOL) -> bool:
    """Every velocity the part may have in cell ``i`` has positive θ-progress.

    Positive means the cosine of the slide's angle to θ exceeds ``tol``.
    """
    c = cx.cells[i]
    if c.kind == FACE:
        return True
    if c.kind == VERTEX:
        return True  # a point: time spent there is zero unless the part stops
    p, q = (np.array(x) for x in c.geom.coords)
    t = q - p
    t /= np.linalg.norm(t)
    th = _unit(cx.theta)
    for nxt in c.succ:
        nc = cx.cells[nxt]
        if nc.kind == FACE:
            continue
        direction = t if _is_forward(cx, i, nxt, t) else -t
        if float(direction @ th) <= tol:
            return False
    return True


def _is_forward(cx: Complex, i: int, j: int, t: np.ndarray) -> bool:
    pi = np.array(cx.cells[i].geom.centroid.coords[0])
    pj = np.array(cx.cells[j].geom.centroid.coords[0])
    return float((pj - pi) @ t) > 0


def _mark_sccs(cx: Complex, check: Callable[[], None] = _no_check) -> None:
    succ = [c.succ for c in cx.cells]
    comps = _tarjan(succ, check)
    cx.scc_of = [0] * len(cx.cells)
    cx.transient_scc = []
    cx.components = comps
    for k, comp in enumerate(comps):
        for v in comp:
            cx.scc_of[v] = k
        if len(comp) == 1:
            v = comp[0]
            cx.transient_scc.append(v not in cx.cells[v].succ)
        else:
            cx.transient_scc.append(all(_progressive(cx, v) for v in comp))


def backproject(cx: Complex) -> Preimage:
    """Strong and weak backprojections of the goal the complex was built with.

    Strong: the least fixed point described in the module docstring.
    Weak: cells with a path to a goal cell where the motion may end.
    Absorbing cells (``build_complex(absorb=K)``) are in both: the motion
    ends there, by position, in the goal.
    """
    cells = cx.cells
    comps = cx.components
    strong = [False] * len(cells)
    for k, comp in enumerate(comps):  # reverse topological: successors first
        members = set(comp)
        ok = cx.transient_scc[k]
        for v in comp:
            c = cells[v]
            if not ok:
                break
            if c.absorbing and not c.bad:
                continue  # the motion ends here by position: success
            if c.bad or (c.may_stop and not c.in_goal) or (not c.succ and not c.may_stop):
                ok = False
                break
            for w in c.succ:
                if w not in members and not strong[w]:
                    ok = False
                    break
        if ok:
            for v in comp:
                strong[v] = True
    # Weak: reverse reachability from goal places where the motion may end.
    pred: List[List[int]] = [[] for _ in cells]
    for v, c in enumerate(cells):
        for w in c.succ:
            pred[w].append(v)
    weak = [False] * len(cells)
    frontier = [v for v, c in enumerate(cells) if (c.absorbing or (c.may_stop and c.in_goal)) and not c.bad]
    for v in frontier:
        weak[v] = True
    while frontier:
        v = frontier.pop()
        for u in pred[v]:
            if not weak[u]:
                weak[u] = True
                frontier.append(u)
    return Preimage(complex=cx, strong=strong, weak=weak)


def reachable(cx: Complex, start: Iterable[int]) -> List[int]:
    """Cells reachable from ``start`` in the transition graph (``start``
    included), sorted."""
    seen = set(start)
    todo = list(seen)
    while todo:
        v = todo.pop()
        for w in cx.cells[v].succ:
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return sorted(seen)


def forward_project(cx: Complex, geom, *, at_rest_on_boundary: bool = False) -> ForwardProjection:
    """Forward projection of a point, segment or polygon under the command.

    Returns where the motion may end (terminal places), and whether the part
    may reach the workspace boundary, may never stop (a non-transient cycle),
    or meets a contact state the model does not cover; absorbing cells
    (motions ended by position) are none of these, ``absorbed`` says
    whether some trajectory reaches one.

    With ``at_rest_on_boundary`` the part is known to rest in contact on
    ``geom`` (a C-surface interval or vertex), so the motion starts from the
    1-D and 0-D cells only, not from the free cells beside them.
    """
    start = cx.locate(geom)
    if at_rest_on_boundary:
        start = [i for i in start if cx.cells[i].kind != FACE]
    reached = reachable(cx, start)
    cells = cx.cells
    rest = [v for v in reached if cells[v].may_stop and not cells[v].bad and not cells[v].absorbing]
    escape = any(cells[v].bad and "workspace" in cells[v].reason for v in reached)
    unmodelled = any(cells[v].bad and "unmodelled" in cells[v].reason for v in reached)
    not_stop = any(not cx.transient_scc[cx.scc_of[v]] for v in reached)
    not_stop = not_stop or any(not cells[v].succ and not cells[v].may_stop and not cells[v].absorbing for v in reached)
    return ForwardProjection(
        rest=[cells[v].geom for v in rest],
        rest_cells=rest,
        may_escape=escape,
        may_not_stop=not_stop,
        unmodelled=unmodelled,
        reached=reached,
        absorbed=any(cells[v].absorbing and not cells[v].bad for v in reached),
    )


def preimage(
    space: FreeSpace,
    goal,
    theta: float,
    eps_v: float,
    *,
    eta: float = DEFAULT_ETA,
    stop_speed_fraction: float = DEFAULT_STOP_SPEED_FRACTION,
) -> Preimage:
    """Strong and weak pre-images of ``goal`` (a shapely Polygon) under θ.

    Examples
    --------
    >>> from finemotion.core.task import Task, Obstacle
    >>> from finemotion.core.geometry import build_free_space
    >>> floor = Obstacle(((-5, -1), (5, -1), (5, 0), (-5, 0)), 0.25)
    >>> t = Task("floor", None, (floor,), (-5, -1, 5, 5), ((0, 1), (1, 1), (1, 2)),
    ...          ((-1, 0), (1, 0), (1, 0.1), (-1, 0.1)), 0.1, 0.05, 0.25)
    >>> pre = preimage(build_free_space(t), Polygon(t.goal), -math.pi / 2, 0.05)
    >>> pre.strong_contains(ShPoint(0, 2)), pre.strong_contains(ShPoint(3, 2))
    (True, False)
    """
    cx = build_complex(space, theta, eps_v, goal, eta=eta, stop_speed_fraction=stop_speed_fraction)
    return backproject(cx)


def reach_summary(cx: Complex) -> Tuple[List[int], List[bool]]:
    """For every cell: the bitmask of rest cells reachable, and whether failure is.

    Failure means the motion may reach the workspace boundary, may never stop
    (a non-transient cycle, or a cell with no way on that cannot stop), or
    meets an unmodelled contact state.  An absorbing cell is neither: the
    motion ends there by position, so a cell whose motions all end in
    absorbing cells has an empty mask and no failure.  Computed once per complex over the
    condensation (successor components first), so that the forward
    projection of many sets costs one lookup each; it must agree with
    :func:`forward_project`.
    """
    cells = cx.cells
    comps = cx.components
    mask = [0] * len(cells)
    fail = [False] * len(cells)
    for k, comp in enumerate(comps):
        members = set(comp)
        m, f = 0, not cx.transient_scc[k]
        for v in comp:
            c = cells[v]
            if c.absorbing and not c.bad:
                pass  # ends here by position: neither a rest place nor a failure
            elif c.bad or (not c.succ and not c.may_stop):
                f = True
            elif c.may_stop:
                m |= 1 << v
            for w in c.succ:
                if w not in members:
                    m |= mask[w]
                    f = f or fail[w]
        for v in comp:
            mask[v] = m
            fail[v] = f
    return mask, fail
