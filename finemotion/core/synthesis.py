"""Multi-motion strategy synthesis: the LMT fixed point R = P_R(G) in Z3.

DESIGN §4.5–4.6, LMT §3.2–3.5 (Figs. 15–18).

* **Cells.**  Below the top level the robot is at rest at the start of every
  motion, so subgoals are made of *terminal places*: C-surface intervals and
  vertices of F, split at the same points for every direction (goal
  crossings and a length bound).  The top level's cells are pieces of the
  start region.
* **Out(c, θ)** is the forward projection of cell c under command θ
  (:func:`finemotion.core.projection.forward_project`) mapped to terminal cells, or
  FAIL when the motion may leave the workspace, never stop, or meet a
  contact state outside the model.
* **Observation-consistent sets.**  An observation c* is consistent with
  cell c when c meets the ball B(c*, ε_c).  Balls are circumscribed regular
  polygons (they *contain* the disk), so consistency is over-approximated.
  The faces of the arrangement of the dilated cells are the places where the
  consistent set is constant; one policy choice per maximal set suffices.
* **Encoding.**  Booleans ``in[l][c]`` (c ∈ R^l), ``x[l][M][k]`` (the policy
  for consistent set M at level l uses direction class k), ``done[l][M]``.
  ``x ∧ in[l][c] ⇒ in[l−1][c']`` for every c' ∈ Out(c, k) (LMT's condition
  that B(c*) ∩ R admits one command whose pre-image contains it); every set
  that meets R^l needs a choice; ``in[0]`` is the goal; the start pieces are
  all in R^L.  The encoding is emitted as SMT-LIB text (building terms through
  the Python API is an order of magnitude slower, DESIGN §4.7) and solved in
  a fresh ``z3.Context`` with a time limit and an interrupt wired to the
  cancellation event.  Iterative deepening on L gives the fewest motions.

Limits: INFEASIBLE means *no strategy of this class* — commands from the
candidate set, subgoals made of these cells, sticking termination — within
``maxMotions``.  The answer is exact for that class; a finer subdivision or
more directions can only find more.
"""

from __future__ import annotations

import enum
import math
import re
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, FrozenSet, List, Optional, Sequence, Tuple

import numpy as np
import shapely
from shapely.geometry import LineString, Point as ShPoint, Polygon, box
from shapely.ops import unary_union

import z3

from . import certify as checker
from . import mechanics as mech
from . import tolerances
from .certify import Q, c_obstacle_pieces, convex_ccw, cross, dot, qv, sub
from .frame import Frame
from .geometry import FreeSpace, GEOM_TOL, build_free_space
from .projection import DEFAULT_ETA, FACE, build_complex, point_key, reach_summary
from .task import Task, task_hash
from .witness import PlaceSnapper, attach_witnesses

FORMAT_VERSION = "1"
#: Sides of the circumscribed polygon standing in for the sensing disk.
BALL_SIDES = 16
#: Most candidate directions examined, whatever the critical angles.
MAX_CANDIDATES = 360
#: Interval length is at least total C-surface length / this, so the number of
#: terminal intervals stays near it (every C-surface keeps at least one
#: interval and every corner adds a cell, so many-edged tasks exceed it).
MAX_TERMINAL_CELLS = 600
MAX_START_PIECES = 160
#: A start piece touches the contact cells of a direction's complex (built on
#: the rounded F) that lie within this distance of it.
START_CONTACT_TOL = tolerances.START_CONTACT_TOL

FAIL = None


class Status(enum.Enum):
    """Planner outcome (OMPL-style)."""

    EXACT_SOLUTION = "EXACT_SOLUTION"
    INFEASIBLE = "INFEASIBLE"
    TIMEOUT = "TIMEOUT"
    ABORTED = "ABORTED"
    #: A strategy was found, but the checker did not prove every obligation.
    UNCERTIFIED = "UNCERTIFIED"


@dataclass
class Progress:
    """One progress report: phase, level, sizes and elapsed time."""

    phase: str
    level: int = 0
    cells: int = 0
    directions: int = 0
    elapsed: float = 0.0
    solver_time: float = 0.0
    message: str = ""


@dataclass
class SynthesisResult:
    status: Status
    strategy: Optional[dict] = None
    motions: int = 0
    reason: str = ""
    infeasible_motions: List[int] = field(default_factory=list)
    stats: Dict[str, float] = field(default_factory=dict)
    #: The independent checker's certificate (proto JSON of Certificate).
    certificate: Optional[dict] = None
    #: For INFEASIBLE: how fine the abstraction was against the task's smallest feature.
    abstraction: str = ""

    @property
    def certified(self) -> bool:
        """True only when the checker proved every obligation."""
        return bool(self.certificate and self.certificate.get("certified"))


class _Stop(Exception):
    def __init__(self, status: Status, reason: str):
        super().__init__(reason)
        self.status = status
        self.reason = reason


@dataclass
class Cell:
    """A terminal place or a start piece."""

    kind: str  # "interval", "corner" or "area"
    geom: object
    in_goal: bool


# ---------------------------------------------------------------------------
# Cells
# ---------------------------------------------------------------------------

def _ring_edges(space: FreeSpace):
    out = []
    for ring in space.rings:
        out.extend(ring)
    return out


def terminal_cells(space: FreeSpace, goal: Polygon, h: float):
    """Terminal places common to all directions, and the edge splits they need.

    Returns ``(cells, splits)`` where ``splits`` maps boundary-edge index to
    the cut parameters so that per-direction 1-D cells nest inside these.
    """
    edges = _ring_edges(space)
    goal_b = goal.boundary
    goal_cover = goal.buffer(GEOM_TOL)
    shapely.prepare(goal_cover)
    cells: List[Cell] = []
    splits: Dict[int, List[float]] = {}
    for e, be in enumerate(edges):
        if be.surface is None:
            continue
        a, b = np.array(be.a), np.array(be.b)
        d = b - a
        length = float(np.hypot(*d))
        us = {0.0, 1.0}
        seg = LineString([be.a, be.b])
        inter = seg.intersection(goal_b)
        for g in getattr(inter, "geoms", [inter]):
            for x, y in getattr(g, "coords", []):
                us.add(min(1.0, max(0.0, float(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / (length ** 2)))))
        ordered = sorted(us)
        fine = [0.0]
        for u0, u1 in zip(ordered[:-1], ordered[1:]):
            k = max(1, int(math.ceil((u1 - u0) * length / h - 1e-9)))
            fine.extend(u0 + (u1 - u0) * j / k for j in range(1, k + 1))
        fine = [u for i, u in enumerate(fine) if i == 0 or u - fine[i - 1] > 1e-12]
        splits[e] = [u for u in fine if 0.0 < u < 1.0]
        # The ends are the edge's own vertices: a + 1.0 * (b - a) can miss b by
        # an ulp, and then the last interval no longer touches the vertex of F,
        # so its Out(c, θ) misses the corner's motion (the closed cell, which
        # the checker proves, includes it).  Inner points use the complex's
        # formula (projection._split_boundary), so they are its vertices too.
        pts = [tuple(be.a)] + [tuple(a + u * d) for u in fine[1:-1]] + [tuple(be.b)]
        for p, q in zip(pts[:-1], pts[1:]):
            g = LineString([p, q])
            cells.append(Cell("interval", g, goal_cover.covers(g)))
    for ring in space.rings:
        m = len(ring)
        for k in range(m):
            if ring[k].surface is None or ring[(k - 1) % m].surface is None:
                continue
            p = ShPoint(ring[k].a)
            cells.append(Cell("corner", p, goal_cover.covers(p)))
    return cells, splits


def start_region_of(task: Task, space: FreeSpace):
    """start ∩ F on the task's own C-obstacles, not on the planner's F.

    The planner's F is rounded to ``geometry.SNAP_GRID``; carving the start
    pieces from it puts their vertices and edges up to ~5e-10 off the walls
    the checker sees: a rounded wall above the exact one leaves a sliver of
    start ∩ F outside every piece (coverage fails), and a rounded corner
    becomes a start-cell vertex next to the exact corner.  Here the
    C-obstacles are the checker's exact convex pieces rounded once to doubles
    (for a point robot: the task's own polygons), so the pieces' vertices are
    the task's vertices or float intersections of its edges.
    """
    ws = box(*task.workspace)
    if task.robot is None:
        cobs = [Polygon(o.points) for o in task.obstacles]
    else:
        try:
            cobs = [Polygon([(float(x), float(y)) for x, y in poly]) for poly, _ in c_obstacle_pieces(task)]
        except ValueError:  # an obstacle the checker cannot split either: the planner's own sums
            cobs = list(space.c_obstacles)
    region = Polygon(task.start).intersection(ws)
    return region.difference(unary_union(cobs)) if cobs else region


def start_pieces(start_region, goal: Polygon, h: float) -> List[Cell]:
    """The start region cut by a square grid of side ``h``."""
    xmin, ymin, xmax, ymax = start_region.bounds
    goal_cover = goal.buffer(GEOM_TOL)
    nx = max(1, int(math.ceil((xmax - xmin) / h)))
    ny = max(1, int(math.ceil((ymax - ymin) / h)))
    # The outer cuts are the region's own bounds: xmin + (xmax - xmin) * nx / nx
    # can round past xmax and shave an ulp off the start region.
    xs = [xmin] + [xmin + (xmax - xmin) * i / nx for i in range(1, nx)] + [xmax]
    ys = [ymin] + [ymin + (ymax - ymin) * j / ny for j in range(1, ny)] + [ymax]
    cells = []
    for i in range(nx):
        for j in range(ny):
            sq = box(xs[i], ys[j], xs[i + 1], ys[j + 1])
            piece = start_region.intersection(sq)
            if piece.is_empty or piece.area <= 0:
                continue
            cells.append(Cell("area", piece, goal_cover.covers(piece)))
    return cells


def ball(radius: float, sides: int = BALL_SIDES) -> Polygon:
    """Regular polygon circumscribing the disk of ``radius`` (it contains it).

    >>> b = ball(1.0)
    >>> b.contains(ShPoint(0.999, 0)) and b.contains(ShPoint(0, -0.999))
    True
    """
    # 1e-5 larger than the checker's ball, so policy regions cover what it checks.
    r = radius / math.cos(math.pi / sides) * (1 + 1e-5) + 1e-12
    return Polygon([(r * math.cos(2 * math.pi * (k + 0.5) / sides),
                     r * math.sin(2 * math.pi * (k + 0.5) / sides)) for k in range(sides)])


def dilate(geom, radius: float) -> Polygon:
    """``geom ⊕ ball(radius)`` for a point, a segment or a polygon."""
    b = np.asarray(ball(radius).exterior.coords[:-1])
    if geom.geom_type == "Polygon":
        pieces = [shapely.MultiPoint(np.asarray(t.exterior.coords[:-1])[:, None, :].__add__(b[None]).reshape(-1, 2)).convex_hull
                  for t in shapely.constrained_delaunay_triangles(geom).geoms] if not _is_convex(geom) else \
            [shapely.MultiPoint((np.asarray(geom.exterior.coords[:-1])[:, None, :] + b[None]).reshape(-1, 2)).convex_hull]
        return unary_union(pieces)
    pts = np.asarray(geom.coords)
    return shapely.MultiPoint((pts[:, None, :] + b[None]).reshape(-1, 2)).convex_hull


def _is_convex(poly: Polygon) -> bool:
    return abs(poly.convex_hull.area - poly.area) <= 1e-12 * max(1.0, poly.area)


@dataclass
class Observation:
    """The observation arrangement of one cell set (LMT §3.5)."""

    dilated: List[Polygon]
    faces: List[Polygon]
    face_sets: List[FrozenSet[int]]
    maximal: List[FrozenSet[int]]
    face_owner: List[int]  # index into maximal for every face


def observation_sets(cells: Sequence[Cell], eps_c: float) -> Observation:
    """Faces of the arrangement of ε_c-dilated cells and their consistent sets."""
    radius = max(eps_c, 1e-9)
    dil = [dilate(c.geom, radius) for c in cells]
    lines = unary_union([d.exterior for d in dil])
    faces = _valid_faces(shapely.get_parts(shapely.polygonize([lines])))
    tree = shapely.STRtree(dil)
    members: List[List[int]] = [[] for _ in faces]
    if faces:
        reps = shapely.point_on_surface(np.array(faces, dtype=object))
        # Every dilation within a hair of the face's interior point: a
        # superset of the cells the face is consistent with (which is the
        # safe side), robust to sliver faces and to interior points that sit
        # on a boundary where collinear dilation edges meet.
        hair = 1e-9 * max(1.0, radius)
        for f, h in zip(*tree.query(reps, predicate="dwithin", distance=hair).tolist()):
            members[f].append(h)
    sets = [frozenset(m) for m in members]
    keep = [i for i, s in enumerate(sets) if s]
    faces = [faces[i] for i in keep]
    sets = [sets[i] for i in keep]
    distinct = sorted(set(sets), key=lambda s: (-len(s), sorted(s)))
    maximal: List[FrozenSet[int]] = []
    for s in distinct:
        if not any(s <= m for m in maximal):
            maximal.append(s)
    # Every cell must be in some set: a cell whose dilation is covered by a
    # single face still appears (its own face).
    owner = []
    for s in sets:
        owner.append(next(i for i, m in enumerate(maximal) if s <= m))
    return Observation(dil, faces, sets, maximal, owner)


def _valid_faces(faces) -> List[Polygon]:
    """Positive-area faces; an invalid one (a ring with a spike, from collinear
    overlapping edges) is replaced by the polygons of its valid form."""
    out: List[Polygon] = []
    for f, ok in zip(faces, shapely.is_valid(faces).tolist()):
        parts = [f] if ok else [g for g in shapely.get_parts(shapely.make_valid(f)) if g.geom_type == "Polygon"]
        out.extend(g for g in parts if g.area > 0)
    return out


# ---------------------------------------------------------------------------
# Directions
# ---------------------------------------------------------------------------

def candidate_directions(space: FreeSpace, eps_v: float, n: int, stop_speed_fraction: float,
                         max_candidates: int = MAX_CANDIDATES) -> List[float]:
    """Uniform grid of ``n`` angles plus a representative between critical angles.

    Critical angles (DESIGN §4.2) are where the cone's edge crosses a stick-arc
    or tangent boundary of some C-surface: −n ± (α_stop + ε_v) and the surface
    directions ± ε_v.  Sorted in [−π, π).
    """
    grid = [-math.pi + 2 * math.pi * k / n for k in range(n)]
    crit = set()
    for s in space.surfaces:
        nu = mech.angle_of(s.normal)
        a = mech.stop_angle(s.friction, stop_speed_fraction)
        for base in (nu + math.pi + a, nu + math.pi - a, nu + math.pi / 2, nu - math.pi / 2):
            for sgn in (1, -1):
                crit.add(round(mech.wrap(base + sgn * eps_v), 12))
    crit = sorted(crit)
    reps = []
    for i, c in enumerate(crit):
        nxt = crit[(i + 1) % len(crit)] + (2 * math.pi if i + 1 == len(crit) else 0.0)
        width = nxt - c
        if width > 1e-6:
            reps.append((width, mech.wrap(c + width / 2)))
    reps.sort(reverse=True)
    room = max(0, max_candidates - n)
    chosen = grid + [r for _, r in reps[:room]]
    out = []
    for a in sorted(mech.wrap(x) for x in chosen):
        if not out or a - out[-1] > 1e-6:
            out.append(a)
    return out


# ---------------------------------------------------------------------------
# Out(c, θ)
# ---------------------------------------------------------------------------

class _CellIndex:
    """Maps per-direction rest cells back to terminal cells."""

    def __init__(self, cells: Sequence[Cell]):
        self.cells = cells
        self.intervals = np.array([i for i, c in enumerate(cells) if c.kind == "interval"], dtype=int)
        self.tree = shapely.STRtree([cells[i].geom for i in self.intervals])
        self.corner_of = {}
        for i, c in enumerate(cells):
            if c.kind == "corner":
                self.corner_of[point_key(c.geom.coords[0])] = i

    def of_rest(self, geoms: Sequence) -> List[Optional[int]]:
        """The terminal cell holding each rest cell (a corner point, or the
        interval nearest a segment's midpoint within 1e-8), else None."""
        out: List[Optional[int]] = [None] * len(geoms)
        segs = []
        for k, g in enumerate(geoms):
            if g.geom_type == "Point":
                out[k] = self.corner_of.get(point_key(g.coords[0]))
            else:
                segs.append(k)
        if segs and len(self.intervals):
            mids = shapely.line_interpolate_point(np.array([geoms[k] for k in segs], dtype=object), 0.5,
                                                  normalized=True)
            near = self.tree.query_nearest(mids, max_distance=GEOM_TOL * 10, all_matches=False)
            for q, t in zip(near[0].tolist(), near[1].tolist()):
                out[segs[q]] = int(self.intervals[t])
        return out


def _bits(m: int):
    while m:
        b = m & -m
        yield b.bit_length() - 1
        m ^= b


def _sweeps(pieces, theta: float, half: float, length: float) -> List[Polygon]:
    """Convex region swept by each piece under the cone, ignoring obstacles.

    With time-varying error a free flight from p stays in p + cone, so every
    first contact of a motion from a piece lies in the hull of the piece and
    its translates along the cone's two edges (an over-approximation:
    shadows of obstacles are ignored).  ``pieces`` is a list of cells or a
    :class:`_Stacked` set of hull coordinates.
    """
    if not isinstance(pieces, _Stacked):
        if not pieces:
            return []
        pieces = _Stacked([np.asarray(c.geom.convex_hull.exterior.coords) for c in pieces])
    if not pieces.count:
        return []
    d1 = np.array([math.cos(theta + half), math.sin(theta + half)]) * length
    d2 = np.array([math.cos(theta - half), math.sin(theta - half)]) * length
    H = pieces.coords
    coords = np.concatenate([H, H + d1, H + d2])[pieces.order]
    return list(shapely.convex_hull(shapely.multipoints(coords, indices=pieces.index3)))


class _Stacked:
    """Hull coordinates of many pieces in one array, for :func:`_sweeps`."""

    def __init__(self, hulls: Sequence[np.ndarray]):
        self.count = len(hulls)
        self.coords = np.vstack(hulls) if hulls else np.zeros((0, 2))
        index = np.repeat(np.arange(len(hulls)), [len(h) for h in hulls])
        # multipoints() wants its indices in increasing order.
        index3 = np.concatenate([index, index, index])
        self.order = np.argsort(index3, kind="stable")
        self.index3 = index3[self.order]


def out_table(space, terminals, starts, splits, directions, eps_v, goal, *, eta, stop_speed_fraction,
              check: Callable[[], None], progress: Callable[[Progress], None], t0: float):
    """Out(c, θ) for every terminal cell and start piece and every direction.

    Uses :func:`finemotion.core.projection.reach_summary`, i.e. the forward projection
    of each cell read off the condensation of the direction's graph.  A start
    piece (in free space, or resting in contact) enters the graph at the
    contact cells it touches or that its sweep meets, which is tighter than
    entering at every free cell it overlaps.
    """
    index = _CellIndex(terminals)
    xmin, ymin, xmax, ymax = space.workspace
    scale = 2.0 * math.hypot(xmax - xmin, ymax - ymin)
    box_edges = [LineString([e.a, e.b]) for ring in space.rings for e in ring if e.surface is None]
    box_lines = shapely.MultiLineString(box_edges) if box_edges else None
    if box_lines is not None:
        shapely.prepare(box_lines)
    start_hulls = _Stacked([np.asarray(c.geom.convex_hull.exterior.coords) for c in starts])
    t_geoms = np.array([c.geom for c in terminals], dtype=object)
    s_geoms = np.array([c.geom for c in starts], dtype=object)
    out_t: List[List[Optional[FrozenSet[int]]]] = []
    out_s: List[List[Optional[FrozenSet[int]]]] = []
    for j, theta in enumerate(directions):
        check()
        cx = build_complex(space, theta, eps_v, goal, eta=eta,
                           stop_speed_fraction=stop_speed_fraction, splits=splits)
        mask, fail = reach_summary(cx)
        rest = [v for v, c in enumerate(cx.cells) if c.may_stop and not c.bad]
        term_of = dict(zip(rest, index.of_rest([cx.cells[v].geom for v in rest])))
        rows = []
        contact = {w for c in cx.cells if c.kind == FACE for w in c.succ if cx.cells[w].kind != FACE}
        # Only edge and vertex cells matter below: a tree of those alone.
        contact_of = np.array([v for v, c in enumerate(cx.cells) if c.kind != FACE], dtype=int)
        ctree = shapely.STRtree([cx.cells[v].geom for v in contact_of])
        sweeps = _sweeps(start_hulls, theta, eps_v + eta / 2, scale)
        escape = shapely.intersects(np.array(sweeps, dtype=object), box_lines).tolist() \
            if box_lines is not None and sweeps else [False] * len(sweeps)
        for geoms, resting in ((t_geoms, True), (s_geoms, False)):
            hit_mask = [0] * len(geoms)
            hit_fail = [False] * len(geoms)
            hit_any = [False] * len(geoms)
            pairs = []
            if len(geoms):
                # Start pieces lie on the task's own walls, the complex on the
                # rounded F (up to ~5e-10 apart): a resting piece must not
                # lose its wall cells through that gap (more contacts only
                # add outcomes).
                src, dst = ctree.query(geoms, predicate="intersects") if resting else \
                    ctree.query(geoms, predicate="dwithin", distance=START_CONTACT_TOL)
                pairs.extend(zip(src.tolist(), contact_of[dst].tolist()))
                if not resting:
                    # First contacts of free flight lie in the piece's sweep.
                    src, dst = ctree.query(np.array(sweeps, dtype=object), predicate="intersects")
                    pairs.extend((a, v) for a, v in zip(src.tolist(), contact_of[dst].tolist()) if v in contact)
                    for a in range(len(geoms)):
                        hit_fail[a] = escape[a]
            for a, v in pairs:
                hit_any[a] = True
                hit_mask[a] |= mask[v]
                hit_fail[a] = hit_fail[a] or fail[v]
            row = []
            for a in range(len(geoms)):
                if hit_fail[a] or not hit_any[a]:
                    row.append(FAIL)
                    continue
                dest = set()
                for v in _bits(hit_mask[a]):
                    k = term_of.get(v)
                    if k is None:
                        dest = None
                        break
                    dest.add(k)
                row.append(frozenset(dest) if dest is not None else FAIL)
            rows.append(row)
        out_t.append(rows[0])
        out_s.append(rows[1])
        if j % 8 == 0 or j == len(directions) - 1:
            progress(Progress("projection", cells=len(terminals) + len(starts), directions=j + 1,
                              elapsed=time.monotonic() - t0))
    return out_t, out_s


# ---------------------------------------------------------------------------
# Encoding
# ---------------------------------------------------------------------------

def widen_for_margin(table, directions: Sequence[float], margin: float):
    """Out'(c, θ) = everything Out(c, θ') may do for θ' within ``margin`` of θ.

    Planning with Out' makes every chosen command keep at least ``margin``
    (at the sampling resolution) to the nearest sampled direction that fails.
    """
    n = len(directions)
    out = []
    for j in range(n):
        near = [k for k in range(n) if mech.angular_distance(directions[j], directions[k]) <= margin + 1e-12]
        row = []
        for c in range(len(table[j])):
            dest = set()
            for k in near:
                d = table[k][c]
                if d is FAIL:
                    dest = FAIL
                    break
                dest |= d
            row.append(FAIL if dest is FAIL else frozenset(dest))
        out.append(row)
    return out


def _classes(out_t, out_s) -> Tuple[List[int], List[List[int]]]:
    """Direction classes: directions with identical Out for every cell."""
    sig_to_class: Dict[Tuple, int] = {}
    class_of, members = [], []
    for j in range(len(out_t)):
        sig = (tuple(out_t[j]), tuple(out_s[j]))
        k = sig_to_class.setdefault(sig, len(members))
        if k == len(members):
            members.append([])
        members[k].append(j)
        class_of.append(k)
    return class_of, members


def possible_subgoals(L: int, terminals, out_t, members) -> Dict[int, set]:
    """Cells that can belong to R^l at all: an over-approximation by levels.

    ``possible[0]`` is the goal; a cell is possible at level l if it is in the
    goal or some direction class takes it into ``possible[l−1]``.  Cells
    outside are fixed to false, which shrinks the encoding without changing
    its models.
    """
    reps = [m[0] for m in members]
    possible = {0: {c for c, cell in enumerate(terminals) if cell.in_goal}}
    for level in range(1, L):
        prev = possible[level - 1]
        cur = set(prev)
        for c in range(len(terminals)):
            if c in cur:
                continue
            for j in reps:
                dest = out_t[j][c]
                if dest is not FAIL and dest <= prev:
                    cur.add(c)
                    break
        possible[level] = cur
    return possible


def encode(L: int, obs_t: Observation, obs_s: Observation, terminals, starts,
           out_t, out_s, members) -> str:
    """SMT-LIB text of the L-motion problem (see module docstring)."""
    decl, asserts = [], []
    possible = possible_subgoals(L, terminals, out_t, members)

    def in_var(level: int, c: int):
        """in[level][c]: a variable name, or a constant bool."""
        if level == 0 or c not in possible[level]:
            return c in possible[0] if level == 0 else False
        return f"i{level}_{c}"

    lit_in = in_var

    for level in range(1, L):
        for c in sorted(possible[level]):
            decl.append(f"(declare-const i{level}_{c} Bool)")
    reps = [m[0] for m in members]
    for level in range(L, 0, -1):
        top = level == L
        obs = obs_s if top else obs_t
        table = out_s if top else out_t
        for mi, M in enumerate(obs.maximal):
            choice = []
            for k, j in enumerate(reps):
                x = f"x{level}_{mi}_{k}"
                clauses = []
                feasible = True
                for c in M:
                    guard = None if top else in_var(level, c)
                    if guard is False:
                        continue
                    dest = table[j][c]
                    if dest is FAIL:
                        if guard is None:
                            feasible = False
                            break
                        clauses.append(f"(or (not {x}) (not {guard}))")
                        continue
                    for d in dest:
                        tgt = lit_in(level - 1, d)
                        if tgt is True:
                            continue
                        if tgt is False:
                            if guard is None:
                                feasible = False
                                break
                            clauses.append(f"(or (not {x}) (not {guard}))")
                            break
                        clauses.append(f"(or (not {x}) {tgt})" if guard is None
                                       else f"(or (not {x}) (not {guard}) {tgt})")
                    if not feasible:
                        break
                if not feasible:
                    continue
                decl.append(f"(declare-const {x} Bool)")
                asserts.extend(dict.fromkeys(clauses))
                choice.append(x)
            # done: the goal is recognized from this observation.
            goal_here = starts if top else terminals
            if all(goal_here[c].in_goal for c in M) or not top:
                dn = f"d{level}_{mi}"
                decl.append(f"(declare-const {dn} Bool)")
                for c in M:
                    if not goal_here[c].in_goal:
                        if top:
                            break
                        g = in_var(level, c)
                        if g is not False:
                            asserts.append(f"(or (not {dn}) (not {g}))")
                choice.append(dn)
            body = " ".join(choice) if choice else "false"
            if top:
                asserts.append(f"(or {body} false)")
            else:
                guards = " ".join(g for g in (in_var(level, c) for c in M) if g is not False)
                if guards:
                    asserts.append(f"(or (not (or {guards} false)) {body} false)")
    lines = decl + [f"(assert {a})" for a in asserts]
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# Solving
# ---------------------------------------------------------------------------

_TRUE_DEF = re.compile(r"\(define-fun (\S+) \(\) Bool\s+true\)")


def _enlarge(z3, ctx, solver, text: str, true_names: set, prefix: str, rounds: int = 6) -> set:
    """Prefer a larger subgoal R^(L-1): a bigger subgoal leaves the first
    motion more room, so its commands get wider safe intervals.  Greedy:
    assume every such cell is in, drop the cells of each unsat core, retry.
    Any model is a valid strategy; this only picks a better one.
    """
    names = sorted(set(re.findall(r"\(declare-const (" + re.escape(prefix) + r"\d+) Bool\)", text)))
    want = {n: z3.Bool(n, ctx) for n in names if n not in true_names}
    for _ in range(rounds):
        if not want:
            break
        res = solver.check(*want.values())
        if res == z3.sat:
            return set(_TRUE_DEF.findall(solver.model().sexpr()))
        if res != z3.unsat:
            break
        core = {str(c) for c in solver.unsat_core()}
        if not core:
            break
        for n in core:
            want.pop(n, None)
    res = solver.check(*want.values()) if want else z3.unknown
    return set(_TRUE_DEF.findall(solver.model().sexpr())) if res == z3.sat else true_names


def _solve(text: str, time_left: float, cancel: Optional[threading.Event], seed: int,
           enlarge_prefix: str = ""):
    ctx = z3.Context()
    solver = z3.Solver(ctx=ctx)
    solver.set("timeout", max(1, int(time_left * 1000)))
    solver.set("random_seed", seed)
    solver.from_string(text)
    done = threading.Event()
    watcher = None
    if cancel is not None:
        def watch():
            while not done.is_set():
                if cancel.wait(0.05):
                    ctx.interrupt()
                    return
        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
    try:
        res = solver.check()
        if res == z3.sat:
            # Reading the model's text is far cheaper than one API call per variable.
            true_names = set(_TRUE_DEF.findall(solver.model().sexpr()))
            if enlarge_prefix:
                true_names = _enlarge(z3, ctx, solver, text, true_names, enlarge_prefix)
            return "sat", true_names, ""
        if res == z3.unsat:
            return "unsat", set(), ""
        return "unknown", set(), solver.reason_unknown()
    finally:
        done.set()


# ---------------------------------------------------------------------------
# Extraction
# ---------------------------------------------------------------------------

def _runs(ok: List[bool]) -> List[Tuple[int, int]]:
    """Maximal circular runs of True as (first, last) index pairs."""
    n = len(ok)
    if all(ok):
        return [(0, n - 1)]
    runs = []
    start = next(i for i in range(n) if not ok[i])
    cur = None
    for step in range(n):
        j = (start + 1 + step) % n
        if ok[j]:
            if cur is None:
                cur = j
        elif cur is not None:
            runs.append((cur, (j - 1) % n))
            cur = None
    if cur is not None:
        runs.append((cur, start - 1 if start > 0 else n - 1))
    return runs


def _choose_direction(directions, safe: List[bool], preferred: set):
    """Middle of the widest safe run containing a preferred sample.

    Returns (direction, lo, hi, margin) where margin is the angular distance
    from the direction to the nearest unsafe sample.
    """
    n = len(directions)
    best = None
    for a, b in _runs(safe):
        idx = [(a + k) % n for k in range(((b - a) % n) + 1)]
        if not any(i in preferred for i in idx):
            continue
        lo = directions[a]
        hi = directions[b] + (2 * math.pi if b < a else 0.0)
        if best is None or hi - lo > best[2] - best[1]:
            best = (idx, lo, hi)
    idx, lo, hi = best
    mid = (lo + hi) / 2
    pick = min(idx, key=lambda i: mech.angular_distance(directions[i], mid))
    theta = directions[pick]
    # Proven at the sampling resolution: every sample from lo to hi is safe.
    t_un = lo + ((theta - lo) % (2 * math.pi))
    margin = min(t_un - lo, hi - t_un) if not all(safe) else math.pi
    return theta, lo, hi, margin


def _safe_samples(live, table, target, n) -> List[bool]:
    """Which sampled directions take every cell of ``live`` into ``target``."""
    safe = []
    for j in range(n):
        ok = True
        for c in live:
            dest = table[j][c]
            if dest is FAIL or not dest <= target:
                ok = False
                break
        safe.append(ok)
    return safe


def _policy_groups(obs, members_here, cells, table, target, directions, is_done, is_chosen,
                   true_table=None):
    """Group consistent sets under shared commands (fewer, larger policy regions).

    Each set keeps a command that is safe for it; a group's command is safe
    for every set in the group (the intersection of their safe samples), and
    is the middle of the widest such run.  Greedy: the direction safe for the
    most remaining sets first.  ``true_table`` (the Out table before widening
    for a minimum margin) is what the reported margin is measured against.
    """
    true_table = table if true_table is None else true_table
    n = len(directions)
    todo, done_sets, safes = [], [], {}
    for mi, M in enumerate(obs.maximal):
        live = [c for c in M if c in members_here]
        if not live:
            continue
        if is_done(mi) and all(cells[c].in_goal for c in live):
            done_sets.append(mi)
            continue
        safes[mi] = _safe_samples(live, table, target, n)
        todo.append(mi)
    groups = []
    if done_sets:
        groups.append({"sets": set(done_sets), "done": True})
    while todo:
        counts = [sum(safes[mi][j] for mi in todo) for j in range(n)]
        top = max(counts)
        if top == 0:
            raise RuntimeError("internal: a consistent set has no safe direction in the model")

        def margin_of(j):
            grp = [mi for mi in todo if safes[mi][j]]
            return _run_margin(directions, [all(safes[mi][k] for mi in grp) for k in range(n)], directions[j])

        # Among the directions safe for the most sets, the one with the widest margin.
        best = max((j for j in range(n) if counts[j] == top), key=margin_of)
        group = [mi for mi in todo if safes[mi][best]]
        common = [all(safes[mi][j] for mi in group) for j in range(n)]
        theta, lo, hi, margin = _choose_direction(directions, common, {best})
        if true_table is not table:
            true_common = [all(s_ for s_ in (_safe_samples([c for c in obs.maximal[mi] if c in members_here],
                                                            true_table, target, n)[j] for mi in group))
                           for j in range(n)]
            margin = _run_margin(directions, true_common, theta)
        groups.append({"sets": set(group), "done": False, "direction": theta,
                       "lo": lo, "hi": hi, "margin": margin})
        todo = [mi for mi in todo if mi not in group]
    return groups


def _run_margin(directions, safe, theta: float) -> float:
    """Distance from θ to the edges of the run of safe samples containing it."""
    n = len(directions)
    if all(safe):
        return math.pi
    k = directions.index(theta)
    lo = hi = k
    while safe[(lo - 1) % n] and (lo - 1) % n != k:
        lo -= 1
    while safe[(hi + 1) % n] and (hi + 1) % n != k:
        hi += 1
    return min(mech.angular_distance(theta, directions[lo % n]), mech.angular_distance(theta, directions[hi % n]))


def _vec(p) -> dict:
    return {"x": float(p[0]), "y": float(p[1])}


def _poly_json(poly: Polygon) -> dict:
    return {"points": [_vec(p) for p in list(poly.exterior.coords)[:-1]]}


def _area_json(poly: Polygon) -> dict:
    out = {"exterior": _poly_json(poly)}
    if poly.interiors:
        out["holes"] = [{"points": [_vec(p) for p in list(r.coords)[:-1]]} for r in poly.interiors]
    return out


def convex_polygons(geom) -> List[Polygon]:
    """Convex pieces of a polygonal geometry: convex parts as they are, the
    rest as constrained Delaunay triangles (whose vertices are the input's)."""
    polys = [geom] if geom.geom_type == "Polygon" else [g for g in getattr(geom, "geoms", []) if g.geom_type == "Polygon"]
    out = []
    for p in polys:
        if p.area <= 0:
            continue
        p = shapely.orient_polygons(p, exterior_cw=False)
        if not p.interiors and _exactly_convex(p):
            out.append(p)
        else:
            tris = [shapely.orient_polygons(t, exterior_cw=False)
                    for t in shapely.constrained_delaunay_triangles(p).geoms if t.area > 0]
            out.extend(Polygon(r) for r in _merge_convex([list(t.exterior.coords)[:-1] for t in tris]))
    return [shapely.orient_polygons(p, exterior_cw=False) for p in out]


def _merge_convex(rings: List[List[Tuple[float, float]]]) -> List[List[Tuple[float, float]]]:
    """Greedy Hertel–Mehlhorn: join CCW pieces across shared edges while the
    union stays convex in exact arithmetic (the checker's own test), so a
    region needs far fewer convex pieces than triangles.  The vertices stay
    the input's, so shared boundaries with other regions are untouched."""
    alive = {i: r for i, r in enumerate(rings)}
    changed = True
    while changed:
        changed = False
        owner: Dict[Tuple, int] = {}
        for i, r in alive.items():
            for k in range(len(r)):
                owner[(r[k], r[(k + 1) % len(r)])] = i
        used = set()
        for (u, v), i in list(owner.items()):
            j = owner.get((v, u))
            if j is None or i == j or i in used or j in used or i not in alive or j not in alive:
                continue
            a, b = alive[i], alive[j]
            ia, jb = a.index(u), b.index(v)
            a_rot = a[ia + 1:] + a[:ia + 1]  # v ... u
            b_rot = b[jb + 1:] + b[:jb + 1]  # u ... v
            merged = a_rot + b_rot[1:-1]
            # Two convex pieces glued along an edge: only the turns at its
            # ends can fail (exact test there; the checker re-tests it all).
            if _left_turn(a_rot[-2], u, b_rot[1]) and _left_turn(b_rot[-2], v, a_rot[1]) \
                    and len(set(merged)) == len(merged):
                alive[i] = merged
                del alive[j]
                used.update((i, j))
                changed = True
    return list(alive.values())


def _left_turn(a, b, c) -> bool:
    """a → b → c turns left or goes straight on (exact on the doubles)."""
    e, f = sub(qv(b), qv(a)), sub(qv(c), qv(b))
    cr = cross(e, f)
    return cr > 0 or (cr == 0 and dot(e, f) > 0)


def _exactly_convex(p: Polygon) -> bool:
    """Convex in exact arithmetic on the float coordinates: the checker's own test."""
    return convex_ccw([qv(q) for q in list(p.exterior.coords)[:-1]])


def _areas(geom) -> List[dict]:
    """Areas in the strategy are convex (the checker and executor rely on it)."""
    return [_area_json(p) for p in convex_polygons(geom)]


def _region_json(cells: Sequence[Cell], places=None) -> dict:
    """Region of the cells; ``places`` (a ``witness.PlaceSnapper``) moves
    intervals and corners onto the task's exact C-surfaces, written as doubles
    plus, where those differ, exact rationals for the checker."""
    out = {"intervals": [], "corners": [], "areas": []}
    exact_corners = []
    for c in cells:
        if c.kind == "interval":
            a, b = c.geom.coords
            kind, g = places.interval(a, b) if places is not None else ("interval", (a, b))
            if kind == "interval":
                out["intervals"].append(_exact_segment_json(*g))
            else:
                out["corners"].append(_vec(g))
                exact_corners.append(g)
        elif c.kind == "corner":
            p = c.geom.coords[0]
            g = places.corner(p) if places is not None else p
            out["corners"].append(_vec(g))
            exact_corners.append(g)
        else:
            out["areas"].extend(_areas(c.geom))
    if any(not _is_double(p) for p in exact_corners):
        out["exactCorners"] = [_exact_json(p) for p in exact_corners]
    return {k: v for k, v in out.items() if v}


def _is_double(p) -> bool:
    return all(float(v) == v for v in p)


def _exact_json(p) -> dict:
    """A point as exact "p/q" strings (an ExactPoint)."""
    return {"x": str(Q(p[0])), "y": str(Q(p[1]))}


def _exact_segment_json(a, b) -> dict:
    seg = {"a": _vec(a), "b": _vec(b)}
    if not (_is_double(a) and _is_double(b)):
        seg["exactA"], seg["exactB"] = _exact_json(a), _exact_json(b)
    return seg


def extract(task, L, model, obs_t, obs_s, terminals, starts, out_t, out_s, directions,
            class_of, members, *, eta, true_t=None, true_s=None) -> dict:
    """Strategy dict (proto3 JSON form of finemotion.v1.Strategy) from a model.

    ``task`` is in its planning frame (finemotion.core.frame), where the nominal speed
    is one frame unit per second; scaled back, one task length unit per second.
    """
    opts = task.options
    places = PlaceSnapper(task)
    in_sets = {0: {c for c, cell in enumerate(terminals) if cell.in_goal}}
    for level in range(1, L):
        in_sets[level] = {c for c in range(len(terminals)) if f"i{level}_{c}" in model}
    levels = []
    for level in range(L, 0, -1):
        top = level == L
        obs = obs_s if top else obs_t
        cells = starts if top else terminals
        table = out_s if top else out_t
        members_here = set(range(len(cells))) if top else in_sets[level]
        target = in_sets[level - 1]
        level_cells = sorted(members_here)
        local = {c: i for i, c in enumerate(level_cells)}
        true_table = (true_s if top else true_t) if true_t is not None else None
        groups = _policy_groups(obs, members_here, cells, table, target, directions,
                                 lambda mi: f"d{level}_{mi}" in model,
                                 lambda mi, j: f"x{level}_{mi}_{class_of[j]}" in model,
                                 true_table)
        policy = []
        for g in groups:
            faces = [obs.faces[f] for f in range(len(obs.faces)) if obs.face_owner[f] in g["sets"]
                     and any(c in members_here for c in obs.face_sets[f])]
            # The faces form a coverage: merging them without re-noding keeps
            # every shared boundary identical, so policy regions never overlap.
            region = shapely.coverage_union_all(faces) if faces else Polygon()
            live = sorted({c for mi in g["sets"] for c in obs.maximal[mi] if c in members_here})
            entry = {"observation": _areas(region), "consistentCells": [local[c] for c in live]}
            if g["done"]:
                entry["done"] = True
            else:
                entry.update({
                    "direction": g["direction"],
                    "safeInterval": {"lo": g["lo"], "hi": g["hi"]},
                    "margin": g["margin"],
                    "predicate": {"kind": "PREDICATE_KIND_STICK",
                                  "speedThreshold": opts.stop_speed_fraction,
                                  "settleTime": opts.settle_time},
                })
            policy.append(entry)
        chosen_cells = [cells[c] for c in level_cells]
        levels.append({"level": level, "subgoal": _region_json(chosen_cells, places),
                       "cells": _cells_json(chosen_cells, places), "policy": policy})
    return {
        "formatVersion": FORMAT_VERSION,
        "taskHash": task_hash(task),
        "taskName": task.name,
        "assumptions": {
            "positionUncertainty": task.eps_c, "velocityAngle": task.eps_v,
            "friction": max([o.friction for o in task.obstacles] + [task.friction]),
            "timeVaryingError": True,
            "stopSpeedFraction": opts.stop_speed_fraction, "settleTime": opts.settle_time,
            "coneWidening": eta, "ballSides": BALL_SIDES, "nominalSpeed": 1.0,
        },
        "levels": levels,
        "goal": _region_json([c for c in terminals if c.in_goal], places),
    }


def _cells_json(cells: Sequence[Cell], places=None) -> List[dict]:
    """One Region per cell, in the order consistent-cell indices use."""
    return [_region_json([c], places) for c in cells]


# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------

def _certify(task, strategy, stats, check, report, t0, time_left, cancel) -> dict:
    """The independent check of ``strategy`` on the task as given (not its frame)."""
    check()
    ts = time.monotonic()
    report(Progress("certify", elapsed=ts - t0))
    certificate = checker.check(task, strategy, timeout=time_left, deadline=ts + time_left, cancel=cancel)
    stats["certify_time"] = time.monotonic() - ts
    check()
    return certificate


def default_resolution(task: Task, space: FreeSpace) -> Tuple[float, float]:
    """Interval length for terminal places and grid side for start pieces."""
    total = sum(s.length for s in space.surfaces)
    h_t = max(task.eps_c / 2 if task.eps_c > 0 else 0.5, total / MAX_TERMINAL_CELLS, 1e-3)
    xmin, ymin, xmax, ymax = task.workspace
    h_s = max(task.eps_c if task.eps_c > 0 else 0.5, 1e-3)
    return h_t, h_s


def abstraction_note(space: FreeSpace, h_t: float, h_s: float, unit: float = 1.0) -> str:
    """How fine the abstraction was, against the task's smallest feature.

    An INFEASIBLE answer holds for this class of strategies (DESIGN §4): it
    says so, with the interval and piece sizes in the task's own units and
    the shortest C-surface edge (the smallest feature the cells must resolve).
    """
    feature = min((sf.length for sf in space.surfaces), default=math.inf)
    finer = h_t <= feature
    return (f"abstraction: terminal intervals of at most {h_t * unit:.3g} and start pieces of at most "
            f"{h_s * unit:.3g} (task units), {'finer' if finer else 'coarser'} than the smallest feature "
            f"(the shortest C-surface edge, {feature * unit:.3g}); every C-surface edge is split at its "
            "own ends, so features are resolved exactly, and a finer subdivision or more directions "
            "can only find more")


def synthesize(task: Task, *, space: Optional[FreeSpace] = None,
               progress: Optional[Callable[[Progress], None]] = None,
               cancel: Optional[threading.Event] = None,
               time_limit: Optional[float] = None, seed: int = 0,
               eta: float = DEFAULT_ETA, certify: bool = True) -> SynthesisResult:
    """Plan a strategy with the fewest motions up to ``task.options.max_motions``.

    The termination condition is the time limit (default
    ``task.options.time_limit_seconds``) or the ``cancel`` event, checked
    between phases and wired to Z3's interrupt during solving.

    With ``certify`` (the default) the strategy gets inductive witnesses
    (:mod:`finemotion.core.witness`, untrusted) and is handed to the independent
    checker (:func:`finemotion.core.certify.check`); ``result.certified`` is true only
    if every obligation was proved.  A strategy that is not certified is still
    returned, with its certificate, so that the failed obligations can be shown.
    """
    t0 = time.monotonic()
    opts = task.options
    limit = opts.time_limit_seconds if time_limit is None else time_limit
    # Plan in the task's frame (finemotion.core.frame): all tolerances below are stated
    # for that size; the strategy is scaled back exactly before it is checked.
    frame = Frame.of(task)
    given, task = task, frame.task_in(task)
    if not frame.identity:
        space = None
    report = progress or (lambda p: None)
    stats: Dict[str, float] = {}

    def check():
        if cancel is not None and cancel.is_set():
            raise _Stop(Status.ABORTED, "cancelled")
        if time.monotonic() - t0 > limit:
            raise _Stop(Status.TIMEOUT, f"time limit of {limit:g} s reached")

    try:
        space = space or build_free_space(task)
        goal = Polygon(task.goal)
        start_region = start_region_of(task, space)
        h_t, h_s = default_resolution(task, space)
        terminals, splits = terminal_cells(space, goal, h_t)
        start_area = start_region.area
        while True:
            starts = start_pieces(start_region, goal, h_s)
            if len(starts) <= MAX_START_PIECES:
                break
            h_s *= 1.2
        directions = candidate_directions(space, task.eps_v, opts.directions, opts.stop_speed_fraction)
        stats.update(terminal_cells=len(terminals), start_pieces=len(starts),
                     directions=len(directions), start_area=start_area * frame.unit ** 2)
        report(Progress("geometry", cells=len(terminals) + len(starts), directions=len(directions),
                        elapsed=time.monotonic() - t0))
        out_t, out_s = out_table(space, terminals, starts, splits, directions, task.eps_v, goal,
                                 eta=eta, stop_speed_fraction=opts.stop_speed_fraction,
                                 check=check, progress=report, t0=t0)
        stats["projection_time"] = time.monotonic() - t0
        true_tables = (None, None)
        if opts.min_margin > 0:
            true_tables = (out_t, out_s)
            out_t = widen_for_margin(out_t, directions, opts.min_margin)
            out_s = widen_for_margin(out_s, directions, opts.min_margin)
        check()
        obs_t = observation_sets(terminals, task.eps_c)
        obs_s = observation_sets(starts, task.eps_c)
        class_of, members = _classes(out_t, out_s)
        stats.update(direction_classes=len(members), terminal_sets=len(obs_t.maximal),
                     start_sets=len(obs_s.maximal))
        stats["geometry_time"] = time.monotonic() - t0
        infeasible = []
        solver_time = 0.0
        for L in range(1, opts.max_motions + 1):
            check()
            text = encode(L, obs_t, obs_s, terminals, starts, out_t, out_s, members)
            stats[f"clauses_L{L}"] = text.count("(assert")
            stats[f"variables_L{L}"] = text.count("(declare-const")
            ts = time.monotonic()
            status, model, why = _solve(text, limit - (ts - t0), cancel, seed,
                                        enlarge_prefix=f"i{L - 1}_" if L > 1 else "")
            solver_time += time.monotonic() - ts
            stats["solver_time"] = solver_time
            report(Progress("solve", level=L, cells=len(terminals) + len(starts),
                            directions=len(directions), elapsed=time.monotonic() - t0,
                            solver_time=solver_time, message=status))
            if status == "unknown":
                if cancel is not None and cancel.is_set():
                    raise _Stop(Status.ABORTED, f"cancelled ({why})")
                raise _Stop(Status.TIMEOUT, f"solver: {why}")
            if status == "unsat":
                infeasible.append(L)
                continue
            strategy = extract(task, L, model, obs_t, obs_s, terminals, starts, out_t, out_s,
                               directions, class_of, members, eta=eta,
                               true_t=true_tables[0], true_s=true_tables[1])
            if certify:
                check()
                ts = time.monotonic()
                report(Progress("witness", elapsed=ts - t0))
                stats["witness_failures"] = attach_witnesses(task, strategy, space)
                stats["witness_time"] = time.monotonic() - ts
            strategy = frame.strategy_out(strategy)
            strategy.update(taskHash=task_hash(given), taskName=given.name)
            certificate = None
            if certify:
                certificate = _certify(given, strategy, stats, check, report, t0,
                                       max(0.1, limit - (time.monotonic() - t0)), cancel)
            stats["total_time"] = time.monotonic() - t0
            status = Status.EXACT_SOLUTION
            reason = ""
            if certify and not (certificate and certificate.get("certified")):
                status = Status.UNCERTIFIED
                failed = [o for o in (certificate or {}).get("obligations", [])
                          if o.get("verdict") != checker.Verdict.PROVED]
                reason = f"{len(failed)} obligation(s) not proved: " + "; ".join(
                    f"{o['kind'].removeprefix('OBLIGATION_KIND_')} level {o['level']} region {o['region']}: "
                    f"{o['verdict'].removeprefix('VERDICT_')} ({o['detail']})" for o in failed[:3])
            return SynthesisResult(status, strategy, motions=L, reason=reason,
                                   infeasible_motions=infeasible, stats=stats, certificate=certificate)
        stats["total_time"] = time.monotonic() - t0
        note = abstraction_note(space, h_t, h_s, frame.unit)
        return SynthesisResult(Status.INFEASIBLE, None, reason=(
            f"no strategy with at most {opts.max_motions} motion(s) within the limits; {note}"),
            infeasible_motions=infeasible, stats=stats, abstraction=note)
    except _Stop as stop:
        stats["total_time"] = time.monotonic() - t0
        return SynthesisResult(stop.status, None, reason=stop.reason, stats=stats)
