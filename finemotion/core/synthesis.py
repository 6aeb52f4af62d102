"""Multi-motion strategy synthesis: the LMT fixed point R = P_R(G) in Z3.

docs/DESIGN.md §4.5–4.6, LMT §3.2–3.5 (Figs. 15–18).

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
  for consistent set M at level l uses direction class k), ``done[l][M]``,
  named in one place (:class:`SmtVar`).
  ``x ∧ in[l][c] ⇒ in[l−1][c']`` for every c' ∈ Out(c, k) (LMT's condition
  that B(c*) ∩ R admits one command whose pre-image contains it); every set
  that meets R^l needs a choice; ``in[0]`` is the goal; the start pieces are
  all in R^L.  The encoding is emitted as SMT-LIB text (building terms through
  the Python API is an order of magnitude slower, docs/DESIGN.md §4.7) and solved in
  a fresh ``z3.Context`` with a time limit and an interrupt wired to the
  termination condition (:mod:`finemotion.core.termination`).  Iterative
  deepening on L gives the fewest motions.
* **Termination by position** (LMT §2.5 (1)).  Motions end by sticking
  (STICK predicates).  Where that fails for L motions and the goal has a
  core K (:func:`position_option`: the goal eroded by ε + ρ + one control
  period's travel, where a POSITION predicate with ball radius ρ is sure to
  fire), the same L is tried again with the last motion (level 1, whose
  subgoal is the goal) also allowed to end by position: its Out tables are
  recomputed on complexes cut by K, where reaching K is success (the
  pseudo-terminal "goal by position", in R^0), and each of its consistent
  sets may choose a class under either table (``position`` variables).
  Extraction gives a region POSITION only where no STICK command works.
* **Termination by velocity** (LMT §2.5 (2)).  Where neither works and the
  task declares velocity sensing (:func:`velocity_option`), the same L is
  tried once more with the last motion allowed to end by a VELOCITY
  predicate (the observed velocity's component across the goal surface
  near zero): its Out tables are recomputed on complexes marked with it
  (:class:`finemotion.core.projection.VelocityMark`), where a place it may
  fire outside the goal is failure and a wall place in the goal where it
  must fire is success (docs/DESIGN.md §3.8, §4 step 8).  Where that fails
  too, the motions before the last may also end by a VELOCITY predicate
  (:func:`velocity_mid_options`, one surface-normal axis at a time): their
  Out tables are recomputed on complexes where a wall or vertex place it
  may fire on is a place the motion may end (``velocity`` variables); with
  ``options.preferVelocity`` that is tried first, and extraction then
  prefers it where it works (LMT Fig. 11's first motion).

Limits: INFEASIBLE means *no strategy of this class* — commands from the
candidate set, subgoals made of these cells, sticking termination,
position and velocity termination of the last motion, and velocity
termination (on the axes tried) of the earlier ones — within ``maxMotions``.  The
answer is exact for that class; a finer subdivision or more directions can
only find more.
"""

from __future__ import annotations

import contextlib
import functools
import math
import re
import time
from dataclasses import dataclass, replace
from typing import Any, Callable, ClassVar, Dict, FrozenSet, List, Optional, Sequence, Set, Tuple, Union

import numpy as np
import shapely
from shapely.geometry import LineString, Point as ShPoint, Polygon, box  # noqa: F401 - ShPoint: the doctests
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

import z3

from .. import model
from ..model import PlanStatus
from . import mechanics as mech
from . import parallel, pipeline, timing
from . import tolerances
from .certify import Q, c_obstacle_pieces, convex_ccw, cross, dot, qv, sub
from .frame import Frame
from .timing import Timed
from .geometry import FreeSpace, GEOM_TOL, build_free_space
from .projection import (
    CHECK_EVERY,
    DEFAULT_ETA,
    FACE,
    VelocityMark,
    absorbing_core,
    absorbing_radius,
    build_complex,
    point_key,
    reach_summary,
)
from .simulate import DamperWorld, constant, simulate_motion
from .task import Task, task_hash
from .termination import Stopped, Termination
from .witness import PlaceSnapper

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
#: Terminal intervals and start pieces are at least this long (frame units;
#: finemotion/core/tolerances.py).
MIN_CELL_SIZE = tolerances.MIN_CELL_SIZE
#: A start piece touches the contact cells of a direction's complex (built on
#: the rounded F) that lie within this distance of it.
START_CONTACT_TOL = tolerances.START_CONTACT_TOL

#: The executor's control period (seconds at unit nominal speed, so the
#: farthest the part moves between two executor steps, in length units) that
#: POSITION predicates are planned for: the executor's default, recorded in
#: the strategy's ``assumptions.controlPeriod`` when a predicate relies on it.
CONTROL_PERIOD = 0.01

#: A POSITION command's margin is searched by halving the gap between the
#: unsafe samples around its safe run at most this many times
#: (:func:`_exact_command`): a margin below 1/64 of the gap is not sought.
ABSORB_MARGIN_HALVINGS = 6

#: A skipping command's margin is verified for the room to its safe run's ends,
#: halved at most this many times (:func:`_verified_margin`).
SKIP_MARGIN_HALVINGS = 3

FAIL = None


@dataclass(frozen=True)
class Position:
    """The POSITION predicate the last motion may end with (LMT §2.5 (1)), in the planning frame.

    It fires when the ball of ``ball_radius`` ρ around the observation lies
    in ``goal`` P (the task's goal polygon), so only in the goal (ρ ≥ ε, the
    sensing bound); it is sure to fire at the executor's next step once the
    part is in ``core`` K, P eroded by ε + ρ + the travel of one
    ``control_period`` (:func:`finemotion.core.projection.absorbing_radius`).
    """

    goal: Polygon
    ball_radius: float
    control_period: float
    core: BaseGeometry
    kind: ClassVar[model.PredicateKind] = model.PredicateKind.POSITION


#: The half-width of a planned VELOCITY predicate's interval exceeds the task's
#: velocity sensing error ε_s by this relative amount (plus VELOCITY_BAND_ABS),
#: so that it is sure to fire on its wall; the planner's own ε_s is enlarged by
#: VELOCITY_EPS_REL, and the travel before it fires by the same, over the checker's.
VELOCITY_BAND_REL = 0.5
VELOCITY_BAND_ABS = 1e-6
VELOCITY_EPS_REL = 1e-3


@dataclass(frozen=True)
class Velocity:
    """The VELOCITY predicate the last motion may end with (LMT §2.5 (2)), in the planning frame.

    It fires when the component along ``axis`` (the inward normal of the
    C-surface most of which lies in the goal: the goal surface) of the
    observed velocity lies in [``lo``, ``hi``] = ±(ε_s (1 +
    VELOCITY_BAND_REL) + VELOCITY_BAND_ABS): sliding along that surface, or
    along any wall parallel to it, or resting (docs/DESIGN.md §3.8).
    ``mark`` is what the complexes are marked with
    (:class:`finemotion.core.projection.VelocityMark`).
    """

    axis: float
    lo: float
    hi: float
    control_period: float
    mark: VelocityMark
    kind: ClassVar[model.PredicateKind] = model.PredicateKind.VELOCITY


def velocity_option(task: Task, space: FreeSpace, control_period: float = CONTROL_PERIOD) -> Optional[Velocity]:
    """The VELOCITY predicate of ``task`` (in its planning frame), or None.

    None when the task declares no velocity sensing, declares a time
    constant (outside the model the checker proves VELOCITY under), or no
    C-surface runs through the goal.
    """
    eps_s = task.eps_s
    if eps_s is None or task.options.time_constant or task.speed_floor < 1:
        return None
    goal = Polygon(task.goal).buffer(GEOM_TOL)
    best, best_len = None, 0.0
    for srf in space.surfaces:
        inside = LineString([srf.a, srf.b]).intersection(goal).length
        if inside > best_len:
            best, best_len = srf, inside
    if best is None:
        return None
    axis = math.atan2(best.normal[1], best.normal[0])
    band = eps_s * (1 + VELOCITY_BAND_REL) + VELOCITY_BAND_ABS
    travel = (control_period + task.options.acceleration_time) * (1 + VELOCITY_EPS_REL) + VELOCITY_BAND_ABS
    mark = VelocityMark(axis, -band, band, eps_s * (1 + VELOCITY_EPS_REL) + 1e-9, travel)
    return Velocity(axis, -band, band, control_period, mark)


#: How many velocity axes the motions before the last may end with are tried (the
#: normals of the longest C-surface orientations, longest first).
MAX_MID_AXES = 2


def velocity_mid_options(task: Task, space: FreeSpace, control_period: float = CONTROL_PERIOD) -> List[Velocity]:
    """The VELOCITY predicates a motion before the last may end with (LMT §2.5 (2), Fig. 11's
    "until the x component of observed velocity is zero"), in the planning frame.

    Each fires when the observed velocity's component along a C-surface
    normal lies within the band of :func:`velocity_option`: the part slides
    along a wall of that orientation (or rests).  One per orientation (normals
    taken modulo a half-turn, the band being symmetric), longest total length
    first, at most ``MAX_MID_AXES``.  Empty when the task declares no velocity
    sensing or a time constant.
    """
    eps_s = task.eps_s
    if eps_s is None or task.options.time_constant or task.speed_floor < 1:
        return []
    length: Dict[float, float] = {}
    for srf in space.surfaces:
        a = math.atan2(srf.normal[1], srf.normal[0]) % math.pi
        key = round(a, 9) % round(math.pi, 9)
        length[key] = length.get(key, 0.0) + math.hypot(srf.b[0] - srf.a[0], srf.b[1] - srf.a[1])
    band = eps_s * (1 + VELOCITY_BAND_REL) + VELOCITY_BAND_ABS
    travel = (control_period + task.options.acceleration_time) * (1 + VELOCITY_EPS_REL) + VELOCITY_BAND_ABS
    eps = eps_s * (1 + VELOCITY_EPS_REL) + 1e-9
    axes = sorted(length, key=lambda a: (-length[a], a))[:MAX_MID_AXES]
    return [
        Velocity(axis, -band, band, control_period, VelocityMark(axis, -band, band, eps, travel, terminal=True))
        for axis in axes
    ]


def position_ball_radius(sensing: float, goal: Polygon, coast: float = 0.0) -> float:
    """ρ = (ε + c) (1 + ``POSITION_BALL_REL``) + ``POSITION_BALL_MAG_REL`` × the goal's largest
    coordinate magnitude, for the sensing bound ε and the coasting c of a part with mass
    (its time constant × the nominal speed; at least MIN_BALL_RADIUS)."""
    mag = float(np.abs(shapely.get_coordinates(goal)).max()) if not goal.is_empty else 0.0
    rho = (sensing + coast) * (1 + tolerances.POSITION_BALL_REL) + tolerances.POSITION_BALL_MAG_REL * mag
    return max(rho, tolerances.MIN_BALL_RADIUS)


def position_option(task: Task, control_period: float = CONTROL_PERIOD) -> Optional[Position]:
    """The POSITION predicate of ``task`` (in its planning frame), or None when its core is empty.

    The nominal speed is one length unit per second there, so one control
    period's travel is ``control_period`` length units.
    """
    goal = Polygon(task.goal)
    # One length unit per second: a part with time constant τ coasts up to τ units once the predicate fires.
    rho = position_ball_radius(task.sensing_bound, goal, task.options.time_constant)
    radius = absorbing_radius(task.sensing_bound, rho, control_period, BALL_SIDES)
    core = absorbing_core(goal, radius, box=task.workspace)
    if core.is_empty:
        return None
    return Position(goal, rho, control_period, core)


@dataclass
class Progress:
    """One progress report: phase, level, sizes, elapsed time and the phase's count.

    ``done`` of ``total`` is how far the phase is: "geometry" 0 or 1 of 1;
    "projection" the directions projected of all (also for the last
    motion's tables with a POSITION predicate, ``level`` 1 then); "solve"
    and "position" the motion counts decided of ``maxMotions`` (``level``
    is the one being solved); "extract" 0 or 1 of 1; "witness" and
    "certify" 0 or 1 of 1.  ``total`` 0: not known.
    """

    phase: str
    level: int = 0
    cells: int = 0
    directions: int = 0
    elapsed: float = 0.0
    solver_time: float = 0.0
    message: str = ""
    done: int = 0
    total: int = 0


class _Stop(Exception):
    def __init__(self, status: PlanStatus, reason: str):
        super().__init__(reason)
        self.status = status
        self.reason = reason


@dataclass
class Cell:
    """A terminal place or a start piece."""

    kind: str  # "interval", "corner" or "area"
    geom: BaseGeometry
    in_goal: bool


# ---------------------------------------------------------------------------
# Cells
# ---------------------------------------------------------------------------


def _ring_edges(space: FreeSpace):
    out = []
    for ring in space.rings:
        out.extend(ring)
    return out


def terminal_cells(
    space: FreeSpace,
    goal: Polygon,
    h: float,
    *,
    tol: float = GEOM_TOL,
    param_tol: float = tolerances.EDGE_PARAM_TOL,
    check: Callable[[], None] = lambda: None,
):
    """Terminal places common to all directions, and the edge splits they need.

    Returns ``(cells, splits)`` where ``splits`` maps boundary-edge index to
    the cut parameters so that per-direction 1-D cells nest inside these.
    A cell is in the goal when the goal grown by ``tol`` covers it; cut
    parameters closer than ``param_tol`` are one.  ``check`` is called
    every :data:`finemotion.core.projection.CHECK_EVERY` edges.
    """
    edges = _ring_edges(space)
    goal_b = goal.boundary
    goal_cover = goal.buffer(tol)
    shapely.prepare(goal_cover)
    splits: Dict[int, List[float]] = {}
    on_surface = [e for e, be in enumerate(edges) if be.surface is not None]
    # Only the edges the goal's boundary meets are cut there (one vectorized test first).
    segs = shapely.linestrings(np.asarray([(edges[e].a, edges[e].b) for e in on_surface], float).reshape(-1, 2, 2))
    meets = shapely.intersects(segs, goal_b).tolist() if len(on_surface) else []
    ends: List[Tuple[Tuple[float, float], Tuple[float, float]]] = []
    for n, e in enumerate(on_surface):
        if n % CHECK_EVERY == 0:
            check()
        be = edges[e]
        a, b = np.array(be.a), np.array(be.b)
        d = b - a
        length = float(np.hypot(*d))
        us = {0.0, 1.0}
        if meets[n]:
            inter = segs[n].intersection(goal_b)
            for g in getattr(inter, "geoms", [inter]):
                for x, y in getattr(g, "coords", []):
                    us.add(min(1.0, max(0.0, float(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / (length**2)))))
        ordered = sorted(us)
        fine = [0.0]
        for u0, u1 in zip(ordered[:-1], ordered[1:]):
            k = max(1, int(math.ceil((u1 - u0) * length / h - tolerances.INTERVAL_COUNT_SLACK)))
            fine.extend(u0 + (u1 - u0) * j / k for j in range(1, k + 1))
        fine = [u for i, u in enumerate(fine) if i == 0 or u - fine[i - 1] > param_tol]
        splits[e] = [u for u in fine if 0.0 < u < 1.0]
        # The ends are the edge's own vertices: a + 1.0 * (b - a) can miss b by
        # an ulp, and then the last interval no longer touches the vertex of F,
        # so its Out(c, θ) misses the corner's motion (the closed cell, which
        # the checker proves, includes it).  Inner points use the complex's
        # formula (projection._split_boundary), so they are its vertices too.
        pts = [tuple(be.a)] + [tuple(a + u * d) for u in fine[1:-1]] + [tuple(be.b)]
        ends.extend(zip(pts[:-1], pts[1:]))
    check()
    cells: List[Cell] = []
    if ends:
        lines = shapely.linestrings(np.asarray(ends, float))
        covered = shapely.covers(goal_cover, lines).tolist()
        cells.extend(Cell("interval", g, bool(c)) for g, c in zip(lines.tolist(), covered))
    corners = [
        ring[k].a
        for ring in space.rings
        for k in range(len(ring))
        if ring[k].surface is not None and ring[(k - 1) % len(ring)].surface is not None
    ]
    if corners:
        points = shapely.points(np.asarray(corners, float))
        covered = shapely.covers(goal_cover, points).tolist()
        cells.extend(Cell("corner", g, bool(c)) for g, c in zip(points.tolist(), covered))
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


def start_pieces(start_region, goal: Polygon, h: float, *, tol: float = GEOM_TOL) -> List[Cell]:
    """The start region cut by a square grid of side ``h`` (a piece the goal
    grown by ``tol`` covers is in the goal), column by column.  The squares
    are cut in one vectorized call (as many GEOS intersections as one per
    square, without the interpreter's cost per square)."""
    xmin, ymin, xmax, ymax = start_region.bounds
    goal_cover = goal.buffer(tol)
    nx = max(1, int(math.ceil((xmax - xmin) / h)))
    ny = max(1, int(math.ceil((ymax - ymin) / h)))
    # The outer cuts are the region's own bounds: xmin + (xmax - xmin) * nx / nx
    # can round past xmax and shave an ulp off the start region.
    xs = [xmin] + [xmin + (xmax - xmin) * i / nx for i in range(1, nx)] + [xmax]
    ys = [ymin] + [ymin + (ymax - ymin) * j / ny for j in range(1, ny)] + [ymax]
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    x, y = np.asarray(xs), np.asarray(ys)
    squares = shapely.box(x[ii], y[jj], x[ii + 1], y[jj + 1])
    pieces = shapely.intersection(start_region, squares)
    keep = ~shapely.is_empty(pieces) & (shapely.area(pieces) > 0)
    pieces = pieces[keep]
    in_goal = shapely.covers(goal_cover, pieces) if len(pieces) else np.zeros(0, bool)
    return [Cell("area", piece, bool(g)) for piece, g in zip(pieces.tolist(), in_goal.tolist())]


def ball(radius: float, sides: int = BALL_SIDES) -> Polygon:
    """Regular polygon circumscribing the disk of ``radius`` (it contains it).

    >>> b = ball(1.0)
    >>> b.contains(ShPoint(0.999, 0)) and b.contains(ShPoint(0, -0.999))
    True
    """
    # Larger than the checker's ball, so policy regions cover what it checks.
    r = radius / math.cos(math.pi / sides) * (1 + tolerances.BALL_MARGIN_REL) + tolerances.BALL_MARGIN_ABS
    return Polygon(
        [
            (r * math.cos(2 * math.pi * (k + 0.5) / sides), r * math.sin(2 * math.pi * (k + 0.5) / sides))
            for k in range(sides)
        ]
    )


def dilate(geom, radius: float) -> Polygon:
    """``geom ⊕ ball(radius)`` for a point, a segment or a polygon."""
    b = np.asarray(ball(radius).exterior.coords[:-1])
    if geom.geom_type == "Polygon":
        pieces = (
            [
                shapely.MultiPoint(
                    np.asarray(t.exterior.coords[:-1])[:, None, :].__add__(b[None]).reshape(-1, 2)
                ).convex_hull
                for t in shapely.constrained_delaunay_triangles(geom).geoms
            ]
            if not _is_convex(geom)
            else [
                shapely.MultiPoint(
                    (np.asarray(geom.exterior.coords[:-1])[:, None, :] + b[None]).reshape(-1, 2)
                ).convex_hull
            ]
        )
        return unary_union(pieces)
    pts = np.asarray(geom.coords)
    return shapely.MultiPoint((pts[:, None, :] + b[None]).reshape(-1, 2)).convex_hull


def _is_convex(poly: Polygon, *, tol: float = tolerances.CONVEX_AREA_TOL_REL) -> bool:
    """Convex up to ``tol`` × max(1, area) of hull area."""
    return abs(poly.convex_hull.area - poly.area) <= tol * max(1.0, poly.area)


@dataclass
class Observation:
    """The observation arrangement of one cell set (LMT §3.5)."""

    dilated: List[Polygon]
    faces: List[Polygon]
    face_sets: List[FrozenSet[int]]
    maximal: List[FrozenSet[int]]
    face_owner: List[int]  # index into maximal for every face


def observation_sets(cells: Sequence[Cell], eps_c: float, *, tol: float = tolerances.OBSERVATION_HAIR) -> Observation:
    """Faces of the arrangement of ε_c-dilated cells and their consistent sets.

    A face is consistent with every dilation within ``tol`` × max(1, radius)
    of its interior point.
    """
    radius = max(eps_c, tolerances.MIN_BALL_RADIUS)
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
        hair = tol * max(1.0, radius)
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


def critical_angles(space: FreeSpace, eps_v: float, stop_speed_fraction: float) -> List[float]:
    """The critical angles of docs/DESIGN.md §4.2, sorted in [−π, π) and rounded to
    ``tolerances.CRITICAL_ANGLE_DIGITS`` so that equal angles of different C-surfaces merge."""
    angles: Set[float] = set()
    for s in space.surfaces:
        nu = mech.angle_of(s.normal)
        a, phi = mech.surface_angles(s.mu_lo, s.mu_hi, stop_speed_fraction, s.normal_tilt)
        bases = [nu + math.pi + a, nu + math.pi - a, nu + math.pi / 2, nu - math.pi / 2]
        if s.normal_tilt or s.mu_lo != s.mu_hi:
            # Where slides may begin, and the tangents widened by the normal's tilt.
            bases += [nu + math.pi + phi, nu + math.pi - phi]
            t = s.normal_tilt
            bases += [nu + math.pi / 2 + t, nu + math.pi / 2 - t, nu - math.pi / 2 + t, nu - math.pi / 2 - t]
        for base in bases:
            for sgn in (1, -1):
                angles.add(round(mech.wrap(base + sgn * eps_v), tolerances.CRITICAL_ANGLE_DIGITS))
    return sorted(angles)


def candidate_directions(
    space: FreeSpace,
    eps_v: float,
    n: int,
    stop_speed_fraction: float,
    max_candidates: int = MAX_CANDIDATES,
    *,
    tol: float = tolerances.DIRECTION_RESOLUTION,
) -> List[float]:
    """Uniform grid of ``n`` angles plus a representative between critical angles.

    Critical angles (docs/DESIGN.md §4.2) are where the cone's edge crosses a stick-arc
    or tangent boundary of some C-surface: −n ± (α_stop + ε_v) and the surface
    directions ± ε_v.  Sorted in [−π, π); directions closer than ``tol``
    radians are one, and an interval narrower than it gets no representative.
    """
    grid = [-math.pi + 2 * math.pi * k / n for k in range(n)]
    crit = critical_angles(space, eps_v, stop_speed_fraction)
    reps = []
    for i, c in enumerate(crit):
        nxt = crit[(i + 1) % len(crit)] + (2 * math.pi if i + 1 == len(crit) else 0.0)
        width = nxt - c
        if width > tol:
            reps.append((width, mech.wrap(c + width / 2)))
    reps.sort(reverse=True)
    room = max(0, max_candidates - n)
    chosen = grid + [r for _, r in reps[:room]]
    out: List[float] = []
    for a in sorted(mech.wrap(x) for x in chosen):
        if not out or a - out[-1] > tol:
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

    def of_rest(self, geoms: Sequence, *, tol: float = tolerances.LOCATE_TOL) -> List[Optional[int]]:
        """The terminal cell holding each rest cell (a corner point, or the
        interval nearest a segment's midpoint within ``tol``), else None."""
        out: List[Optional[int]] = [None] * len(geoms)
        segs = []
        for k, g in enumerate(geoms):
            if g.geom_type == "Point":
                out[k] = self.corner_of.get(point_key(g.coords[0]))
            else:
                segs.append(k)
        if segs and len(self.intervals):
            mids = shapely.line_interpolate_point(
                np.array([geoms[k] for k in segs], dtype=object), 0.5, normalized=True
            )
            near = self.tree.query_nearest(mids, max_distance=tol, all_matches=False)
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


def _workspace_box_lines(space: FreeSpace):
    """The workspace box's pieces of F's boundary, prepared (None if F never meets the box)."""
    box_edges = [LineString([e.a, e.b]) for ring in space.rings for e in ring if e.surface is None]
    if not box_edges:
        return None
    box_lines = shapely.MultiLineString(box_edges)
    shapely.prepare(box_lines)
    return box_lines


class _ContactIndex:
    """The contact (EDGE and VERTEX) cells of one direction's complex, for entry lookups."""

    def __init__(self, cx):
        #: Contact cells some face may reach in free flight.
        self.reached = {w for c in cx.cells if c.kind == FACE for w in c.succ if cx.cells[w].kind != FACE}
        self.cells = np.array([v for v, c in enumerate(cx.cells) if c.kind != FACE], dtype=int)
        self.tree = shapely.STRtree([cx.cells[v].geom for v in self.cells])
        # The sweeps' first contacts are looked up among the reached cells only (fewer candidates).
        self.reached_cells = np.array(sorted(self.reached), dtype=int)
        self.reached_tree = shapely.STRtree([cx.cells[v].geom for v in self.reached_cells])

    def entries(self, geoms, resting: bool, sweeps, *, tol: float = START_CONTACT_TOL):
        """(piece, contact cell) pairs: where a motion from each piece enters the graph.

        A resting piece (a terminal place) enters at the contact cells it
        meets.  A start piece enters at the contact cells within ``tol`` of
        it (start pieces lie on the task's own walls, the complex on the
        rounded F, up to ~5e-10 apart, and more contacts only add outcomes)
        and at every contact cell that free flight may reach inside its
        sweep: first contacts of free flight lie there (:func:`_sweeps`).
        """
        if not len(geoms):
            return []
        if resting:
            src, dst = self.tree.query(geoms, predicate="intersects")
        else:
            src, dst = self.tree.query(geoms, predicate="dwithin", distance=tol)
        pairs = list(zip(src.tolist(), self.cells[dst].tolist()))
        if not resting and len(self.reached_cells):
            src, dst = self.reached_tree.query(np.array(sweeps, dtype=object), predicate="intersects")
            pairs.extend(zip(src.tolist(), self.reached_cells[dst].tolist()))
        return pairs


def _out_row(n: int, pairs, fail_first: Sequence[bool], mask, fail, term_of) -> List[Optional[FrozenSet[int]]]:
    """Out(c, θ) of ``n`` pieces from their entry cells ``pairs``.

    ``mask``/``fail`` are the direction's :func:`reach_summary`; ``term_of``
    maps a rest cell to its terminal cell.  A piece is FAIL when it enters
    nowhere, when failure is reachable (or ``fail_first`` says it is), or
    when it may rest in a place no terminal cell holds.
    """
    hit_mask = [0] * n
    hit_fail = list(fail_first)
    hit_any = [False] * n
    for a, v in pairs:
        hit_any[a] = True
        hit_mask[a] |= mask[v]
        hit_fail[a] = hit_fail[a] or fail[v]
    row: List[Optional[FrozenSet[int]]] = []
    for a in range(n):
        if hit_fail[a] or not hit_any[a]:
            row.append(FAIL)
            continue
        dest: Set[int] = set()
        for v in _bits(hit_mask[a]):
            k = term_of.get(v)
            if k is None:  # a rest cell that is no terminal cell: the motion may fail
                break
            dest.add(k)
        else:
            row.append(frozenset(dest))
            continue
        row.append(FAIL)
    return row


def _direction_out(cx, index: _CellIndex, t_geoms, s_geoms, sweeps, box_lines, absorbing: bool = False):
    """Out(·, θ) for the terminal cells and the start pieces on one direction's complex.

    A start piece whose sweep meets the workspace box may escape (FAIL).
    On a complex with an absorbing core (``absorbing``) a start piece enters
    the graph at every cell within ``START_CONTACT_TOL`` of it instead
    (:func:`_located_entries`): its free flight may end in the core before
    any contact, which the sweep's first contacts do not see.
    """
    mask, fail = reach_summary(cx)
    rest = [v for v, c in enumerate(cx.cells) if c.may_stop and not c.bad and not c.absorbing]
    term_of = dict(zip(rest, index.of_rest([cx.cells[v].geom for v in rest])))
    contacts = _ContactIndex(cx)
    row_t = _out_row(len(t_geoms), contacts.entries(t_geoms, True, sweeps), [False] * len(t_geoms), mask, fail, term_of)
    if absorbing:
        row_s = _out_row(len(s_geoms), _located_entries(cx, s_geoms), [False] * len(s_geoms), mask, fail, term_of)
        return row_t, row_s
    escape = (
        shapely.intersects(np.array(sweeps, dtype=object), box_lines).tolist()
        if box_lines is not None and sweeps
        else [False] * len(sweeps)
    )
    row_s = _out_row(len(s_geoms), contacts.entries(s_geoms, False, sweeps), escape, mask, fail, term_of)
    return row_t, row_s


def _located_entries(cx, geoms, *, tol: float = START_CONTACT_TOL):
    """(piece, cell) pairs: every cell of the complex within ``tol`` of each piece.

    Every trajectory from a piece starts in a cell whose closure meets it
    (the cells cover F), so the cells reachable from these hold all its
    motions, through free cells, absorbing ones and contacts alike; ``tol``
    covers start pieces cut from the task's own walls while the complex is
    built on the rounded F.
    """
    if not len(geoms):
        return []
    src, dst = cx.tree.query(geoms, predicate="dwithin", distance=tol)
    return list(zip(src.tolist(), dst.tolist()))


def out_table(
    space,
    terminals,
    starts,
    splits,
    directions,
    eps_v,
    goal,
    *,
    eta,
    stop_speed_fraction,
    check: Callable[[], None],
    progress: Callable[[Progress], None],
    t0: float,
    absorb=None,
    level: int = 0,
    velocity=None,
    jobs: int = 1,
):
    """Out(c, θ) for every terminal cell and start piece and every direction.

    Uses :func:`finemotion.core.projection.reach_summary`, i.e. the forward projection
    of each cell read off the condensation of the direction's graph.  A start
    piece (in free space, or resting in contact) enters the graph at the
    contact cells it touches or that its sweep meets, which is tighter than
    entering at every free cell it overlaps.

    With ``absorb`` (the core K of a POSITION predicate) the complexes are
    built with it (:func:`finemotion.core.projection.build_complex`): a
    motion that reaches K ends there, by position, which adds nothing to
    Out (it is success, the pseudo-terminal "goal by position" of R^0), and
    start pieces enter at every cell they meet.  Such tables serve the last
    motion only, whose subgoal is the goal.  So do those with ``velocity``
    (a :class:`finemotion.core.projection.VelocityMark`): reaching a wall
    cell where the predicate must fire is success, reaching a cell where it
    may fire outside the goal failure.

    ``check`` is called before each direction and inside the construction of
    its complex (:func:`finemotion.core.projection.build_complex`); ``progress``
    gets a "projection" report (at ``level``) before the first direction
    (``done`` 0) and after each.  With ``jobs`` > 1 the directions are
    computed in that many forked processes (:func:`finemotion.core.parallel.map_indices`):
    the same tables; ``check`` is then called here while they work.
    """
    index = _CellIndex(terminals)
    xmin, ymin, xmax, ymax = space.workspace
    length = 2.0 * math.hypot(xmax - xmin, ymax - ymin)  # beyond the workspace's diagonal
    box_lines = _workspace_box_lines(space)
    start_hulls = _Stacked([np.asarray(c.geom.convex_hull.exterior.coords) for c in starts])
    t_geoms = np.array([c.geom for c in terminals], dtype=object)
    s_geoms = np.array([c.geom for c in starts], dtype=object)
    cells = len(terminals) + len(starts)
    progress(Progress("projection", level=level, cells=cells, elapsed=time.monotonic() - t0, total=len(directions)))

    def one(j: int, stop: Callable[[], None]):
        theta = directions[j]
        cx = build_complex(
            space,
            theta,
            eps_v,
            goal,
            eta=eta,
            stop_speed_fraction=stop_speed_fraction,
            splits=splits,
            absorb=absorb,
            check=stop,
            velocity=velocity,
        )
        sweeps = _sweeps(start_hulls, theta, eps_v + eta / 2, length)
        row_t, row_s = _direction_out(cx, index, t_geoms, s_geoms, sweeps, box_lines, absorb is not None)
        if velocity is not None and velocity.free_may_fire((theta, eps_v + eta / 2)):
            # The start pieces enter at their sweeps' first contacts, which miss free
            # cells where the predicate may fire: such motions are not planned.
            row_s = [FAIL] * len(row_s)
        return row_t, row_s

    def reported(k: int) -> None:
        progress(
            Progress(
                "projection",
                level=level,
                cells=cells,
                directions=k,
                elapsed=time.monotonic() - t0,
                done=k,
                total=len(directions),
            )
        )

    # Directions are independent: on several cores each process takes every jobs-th one.
    rows = parallel.map_indices(one, len(directions), jobs, check, reported)
    out_t: List[List[Optional[FrozenSet[int]]]] = [r[0] for r in rows]
    out_s: List[List[Optional[FrozenSet[int]]]] = [r[1] for r in rows]
    return out_t, out_s


# ---------------------------------------------------------------------------
# Encoding
# ---------------------------------------------------------------------------


def _classes(*tables) -> Tuple[List[int], List[List[int]]]:
    """Direction classes: directions with identical Out for every cell in every table."""
    sig_to_class: Dict[Tuple, int] = {}
    class_of: List[int] = []
    members: List[List[int]] = []
    for j in range(len(tables[0])):
        sig = tuple(tuple(t[j]) for t in tables)
        k = sig_to_class.setdefault(sig, len(members))
        if k == len(members):
            members.append([])
        members[k].append(j)
        class_of.append(k)
    return class_of, members


class SmtVar:
    """The encoding's Boolean variables: their SMT-LIB names, defined once.

    ``in`` (level, c): cell c is in R^level.  ``choice`` (level, M, k): the
    policy for maximal consistent set M at that level uses direction class k.
    ``position`` (1, M, k): the same for the last motion, ending it by a
    POSITION predicate (Out with absorption).
    ``velocity`` (level, M, k), level >= 2: the same for a motion before the
    last, ending it by a VELOCITY predicate (Out where it may fire).
    ``time`` (1, M, j): the last motion from set M is a TIME motion along
    direction j (sampled direction, not class) from its vertex cells.
    ``done`` (level, M): from set M the goal is recognized (no motion).
    :func:`encode` declares them, :func:`_enlarge` and :func:`extract` read
    them back from the model.

    >>> SmtVar.name("choice", 2, 3, 4)
    'x2_3_4'
    >>> SmtVar.parse("x2_3_4")
    ('choice', 2, (3, 4))
    >>> SmtVar.parse("k1") is None
    True
    """

    #: kind -> (prefix letter, number of indices after the level).
    SPEC = {
        "in": ("i", 1),
        "choice": ("x", 2),
        "position": ("p", 2),
        "velocity": ("v", 2),
        "time": ("t", 2),
        "done": ("d", 1),
    }
    ARITY = {k: a for k, (_, a) in SPEC.items()}
    _FORMAT = {k: p + "{}" + "_{}" * a for k, (p, a) in SPEC.items()}
    _KIND = {p: k for k, (p, _) in SPEC.items()}
    _SYNTAX = re.compile(r"([a-z])(\d+)((?:_\d+)+)")

    @classmethod
    def name(cls, kind: str, level: int, *index: int) -> str:
        """The variable of ``kind`` at ``level`` with indices ``index``."""
        arity = cls.ARITY.get(kind)
        if arity is None:
            raise ValueError(f"SmtVar.name: unknown kind {kind!r} (one of {', '.join(cls.SPEC)})")
        if len(index) != arity:
            raise ValueError(f"SmtVar.name: {kind!r} takes {arity} index(es), got {len(index)}")
        return cls._FORMAT[kind].format(level, *index)

    @classmethod
    def parse(cls, text: str) -> Optional[Tuple[str, int, Tuple[int, ...]]]:
        """``(kind, level, indices)`` of a name :meth:`name` makes, else None."""
        m = cls._SYNTAX.fullmatch(text)
        kind = cls._KIND.get(m.group(1)) if m else None
        if m is None or kind is None:
            return None
        index = tuple(int(i) for i in m.group(3)[1:].split("_"))
        if len(index) != cls.ARITY[kind] or cls.name(kind, int(m.group(2)), *index) != text:
            return None  # e.g. leading zeros: not a name this class makes
        return kind, int(m.group(2)), index


@dataclass(frozen=True)
class Abstraction:
    """The finite abstraction an L-motion problem is posed on (LMT §3.2–3.5).

    Built once per task by :func:`synthesize`; :func:`encode` and
    :func:`extract` read it.  ``out_t[j][c]`` / ``out_s[j][c]`` are Out(c, θ_j)
    of terminal cell / start piece c (FAIL or a frozenset of terminal
    cells), possibly widened for a minimum margin; ``true_t``/``true_s`` are
    the tables before that widening (None when there was none), against
    which margins are reported.  Directions with identical Out for every
    cell form one class: ``class_of[j]`` and ``members[k]``.  ``exact`` (None
    in hand-made abstractions) is what exact safe intervals are computed from.

    ``position`` (None: STICK termination only) is the POSITION predicate
    the last motion (level 1) may use; ``out_t1``/``out_s1`` are then the
    Out tables of that motion, computed with its absorbing core (reaching
    the core is success), and the classes are over all four tables.
    """

    terminals: Sequence[Cell]
    starts: Sequence[Cell]
    obs_t: Observation
    obs_s: Observation
    out_t: Sequence
    out_s: Sequence
    directions: Sequence[float]
    class_of: Sequence[int]
    members: Sequence[Sequence[int]]
    true_t: Optional[Sequence] = None
    true_s: Optional[Sequence] = None
    exact: Optional["_Exact"] = None
    position: Union[Position, Velocity, None] = None
    out_t1: Optional[Sequence] = None
    out_s1: Optional[Sequence] = None
    #: Error detection (Donald 1988; docs/DESIGN.md §3.7): R^0 is every
    #: terminal place, not only the goal's, and the last motion must be able
    #: to reach the goal; extraction then adds a level that tells done from
    #: failed by the observation.
    edr: bool = False
    #: The VELOCITY predicate the motions before the last may end with (None: not
    #: offered), and their Out tables with it: where it may fire is a place the
    #: motion may end (docs/DESIGN.md §3.8).
    mid: Optional[Velocity] = None
    out_tm: Optional[Sequence] = None
    out_sm: Optional[Sequence] = None
    #: The motions before the last end by :attr:`mid` (no STICK choice; it also
    #: ends a motion that sticks), and extraction prefers it.
    prefer_mid: bool = False
    #: The TIME predicate the last motion may end with from a vertex cell (None: not offered).
    timed: Optional[Timed] = None

    def mid_table(self, top: bool):
        """The Out table of a motion before the last ending by :attr:`mid`."""
        return self.out_sm if top else self.out_tm

    def level(self, top: bool, last: bool = False):
        """``(observation, cells, Out table, true Out table or None)`` of a level.

        The top level's cells are the start pieces, every lower level's the
        terminal places (the robot is at rest when each later motion starts).
        The ``last`` motion's (level 1's) tables are those with absorption
        when the abstraction has a POSITION predicate.
        """
        if last and self.position is not None:
            return (
                (self.obs_s, self.starts, self.out_s1, None) if top else (self.obs_t, self.terminals, self.out_t1, None)
            )
        if top:
            return self.obs_s, self.starts, self.out_s, self.true_s
        return self.obs_t, self.terminals, self.out_t, self.true_t


def _subgoal_zero(terminals, edr: bool) -> set:
    """R^0 as terminal cells: the goal's, or with error detection every terminal place."""
    return {c for c, cell in enumerate(terminals) if cell.in_goal or edr}


def possible_subgoals(
    L: int, terminals, out_t, members, last=None, edr: bool = False, mid=None, timed=frozenset()
) -> Dict[int, set]:
    """Cells that can belong to R^l at all: an over-approximation by levels.

    ``possible[0]`` is the goal (with ``edr``: every terminal place); a cell is possible at level l if it is in the
    goal or some direction class takes it into ``possible[l−1]``.  Cells
    outside are fixed to false, which shrinks the encoding without changing
    its models.  ``last`` (optional) is the terminal cells' Out table of the
    last motion, level 1, with absorption: there a cell is possible if
    either table takes it into the goal.  ``mid`` (optional) is the terminal
    cells' table of the motions before the last ending by VELOCITY: above
    level 1 a cell is possible if either table takes it into the level below.
    ``timed``: cells a TIME motion takes into the goal (possible at level 1).
    """
    reps = [m[0] for m in members]
    possible = {0: _subgoal_zero(terminals, edr)}
    for level in range(1, L):
        prev = possible[level - 1]
        cur = set(prev) | (set(timed) if level == 1 else set())
        tables = [out_t, last] if level == 1 and last is not None else [out_t]
        if level >= 2 and mid is not None:
            tables.append(mid)
        for c in range(len(terminals)):
            if c in cur:
                continue
            if any(t[j][c] is not FAIL and t[j][c] <= prev for t in tables for j in reps):
                cur.add(c)
        possible[level] = cur
    return possible


class _InLiteral:
    """in[level][c] as a literal: a variable name, or a constant bool.

    Level 0 is the goal (constant); a cell outside ``possible[level]`` is
    constant false.
    """

    def __init__(self, possible: Dict[int, set]):
        self.goal = possible[0]
        # Names made once: the clauses ask for them many times over.
        self.names = {
            level: {c: SmtVar.name("in", level, c) for c in cells} for level, cells in possible.items() if level > 0
        }

    def __call__(self, level: int, c: int):
        if level == 0:
            return c in self.goal
        return self.names[level].get(c, False)


def _choice_clauses(x: str, M, row, level: int, top: bool, in_lit: _InLiteral) -> Optional[List[str]]:
    """Clauses of choice variable ``x`` (set M takes the class whose Out row is ``row``).

    LMT's condition (§3.3): x ∧ in[level][c] ⇒ in[level−1][c'] for every c'
    ∈ Out(c), for every c of M.  At the top level every c of M is a start
    piece (no guard).  Returns None when the choice can never hold there (a
    start piece would FAIL or leave the possible subgoal).
    """
    clauses = []
    for c in M:
        guard = None if top else in_lit(level, c)
        if guard is False:
            continue
        dest = row[c]
        if dest is FAIL:
            if guard is None:
                return None
            clauses.append(f"(or (not {x}) (not {guard}))")
            continue
        for d in dest:
            tgt = in_lit(level - 1, d)
            if tgt is True:
                continue
            if tgt is False:
                if guard is None:
                    return None
                clauses.append(f"(or (not {x}) (not {guard}))")
                break
            clauses.append(f"(or (not {x}) {tgt})" if guard is None else f"(or (not {x}) (not {guard}) {tgt})")
    return clauses


def _encode_set(
    level: int, top: bool, mi: int, M, ab: Abstraction, in_lit: _InLiteral, decl: List[str], asserts: List[str]
) -> None:
    """Declarations and assertions of maximal consistent set ``M`` (index ``mi``) at ``level``.

    Every set that may meet R^level needs a choice: a direction class whose
    clauses hold, or ``done`` (the goal is recognized: at the top level only
    if every piece of M is in the goal, below only where no cell of M
    outside the goal is in R^level).  With a POSITION predicate the last
    motion's classes come twice: ending by sticking (``choice``, Out
    without absorption) and by position (``position``, Out with it), so
    each set may take whichever works.
    """
    _, cells, table, _ = ab.level(top)
    flavours = [] if level >= 2 and ab.mid is not None and ab.prefer_mid else [("choice", table)]
    if level == 1 and ab.position is not None:
        flavours.append(("position", ab.level(top, True)[2]))
    if level >= 2 and ab.mid is not None:
        flavours.append(("velocity", ab.mid_table(top)))
    choice: List[str] = []
    for kind, tab in flavours:
        for k, j in enumerate(m[0] for m in ab.members):
            if ab.edr and level == 1 and not _may_reach_goal(tab[j], M, ab.terminals):
                continue  # error detection still has to try for the goal
            x = SmtVar.name(kind, level, mi, k)
            clauses = _choice_clauses(x, M, tab[j], level, top, in_lit)
            if clauses is None:
                continue
            decl.append(f"(declare-const {x} Bool)")
            asserts.extend(dict.fromkeys(clauses))
            choice.append(x)
    if level == 1 and not top and ab.timed is not None:
        _encode_time(mi, M, ab, in_lit, decl, asserts, choice)
    if not top or all(cells[c].in_goal for c in M):
        dn = SmtVar.name("done", level, mi)
        decl.append(f"(declare-const {dn} Bool)")
        if not top:
            for c in M:
                g = in_lit(level, c)
                if not cells[c].in_goal and g is not False:
                    asserts.append(f"(or (not {dn}) (not {g}))")
        choice.append(dn)
    body = " ".join(choice) if choice else "false"
    if top:
        asserts.append(f"(or {body} false)")
    else:
        guards = " ".join(g for g in (in_lit(level, c) for c in M) if g is not False)
        if guards:
            asserts.append(f"(or (not (or {guards} false)) {body} false)")


def _encode_time(mi: int, M, ab: Abstraction, in_lit: _InLiteral, decl: List[str], asserts: List[str], choice) -> None:
    """TIME choices of set M at level 1: along each direction j, the duration most of its
    vertex cells share (:func:`timing.common_duration`); every other cell of M must then be
    out of R^1 (dead reckoning needs a known start)."""
    assert ab.timed is not None
    for j in range(len(ab.directions)):
        _, ok = timing.common_duration(ab.timed.feasible, M, j)
        if not ok:
            continue
        x = SmtVar.name("time", 1, mi, j)
        decl.append(f"(declare-const {x} Bool)")
        for c in M:
            g = in_lit(1, c)
            if c not in ok and g is not False:
                asserts.append(f"(or (not {x}) (not {g}))")
        choice.append(x)


def _may_reach_goal(row, M, terminals) -> bool:
    """Some cell of M may end its motion (the class whose Out row is ``row``) in the goal."""
    return any(row[c] is not FAIL and any(terminals[d].in_goal for d in row[c]) for c in M)


def encode(L: int, ab: Abstraction, check: Callable[[], None] = lambda: None) -> str:
    """SMT-LIB text of the L-motion problem (see module docstring); ``check`` is
    called every :data:`finemotion.core.projection.CHECK_EVERY` consistent sets
    (it stops the encoding by raising)."""
    # A vertex cell a TIME motion takes into the goal may be in R^1.
    timed = frozenset(c for c, _ in ab.timed.feasible) if ab.timed is not None else frozenset()
    possible = possible_subgoals(
        L, ab.terminals, ab.out_t, ab.members, ab.out_t1 if ab.position else None, ab.edr, ab.out_tm, timed
    )
    in_lit = _InLiteral(possible)
    decl = [
        f"(declare-const {SmtVar.name('in', level, c)} Bool)" for level in range(1, L) for c in sorted(possible[level])
    ]
    asserts: List[str] = []
    for level in range(L, 0, -1):
        top = level == L
        obs = ab.obs_s if top else ab.obs_t
        for mi, M in enumerate(obs.maximal):
            if mi % CHECK_EVERY == 0:
                check()
            _encode_set(level, top, mi, M, ab, in_lit, decl, asserts)
    return "\n".join(decl + [f"(assert {a})" for a in asserts])


# ---------------------------------------------------------------------------
# Solving
# ---------------------------------------------------------------------------

_TRUE_DEF = re.compile(r"\(define-fun (\S+) \(\) Bool\s+true\)")
_DECLARED = re.compile(r"\(declare-const (\S+) Bool\)")


def _enlarge(
    z3, ctx, solver, text: str, true_names: set, level: int, rounds: int = 6, arm: Callable[[], None] = lambda: None
) -> set:
    """Prefer a larger subgoal R^level (level = L − 1): a bigger subgoal leaves the first
    motion more room, so its commands get wider safe intervals.  Greedy:
    assume every such cell is in, drop the cells of each unsat core, retry.
    Any model is a valid strategy; this only picks a better one.  ``arm()``
    is called before each solver call (it sets the solver's timeout to the time left).
    """
    names = sorted({n for n in _DECLARED.findall(text) if (SmtVar.parse(n) or ("", -1))[:2] == ("in", level)})
    want = {n: z3.Bool(n, ctx) for n in names if n not in true_names}
    for _ in range(rounds):
        if not want:
            break
        arm()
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
    if want:
        arm()
    res = solver.check(*want.values()) if want else z3.unknown
    return set(_TRUE_DEF.findall(solver.model().sexpr())) if res == z3.sat else true_names


def _solve(text: str, time_left: float, termination: Optional[Termination], seed: int, enlarge_level: int = 0):
    """Solve ``text`` in a fresh context: ``(status, names true in the model, why unknown)``.

    Z3 gives up after ``time_left`` seconds, or when ``termination`` comes to
    hold (wired to the context's interrupt, which also stops the parsing of
    ``text``); every solver call gets the time then left as its timeout.
    With ``enlarge_level`` > 0 the model is one with a larger subgoal at that
    level (:func:`_enlarge`), within the same time.
    """
    deadline = time.monotonic() + time_left

    def arm() -> None:
        left = deadline - time.monotonic()
        if termination is not None:
            left = min(left, termination.time_left())
        if math.isfinite(left):
            solver.set("timeout", max(1, int(left * 1000)))

    ctx = z3.Context()
    solver = z3.Solver(ctx=ctx)
    solver.set("random_seed", seed)
    with termination.watch(ctx.interrupt) if termination is not None else contextlib.nullcontext():
        try:
            solver.from_string(text)
        except z3.Z3Exception as e:  # interrupted while parsing
            if termination is not None and termination.should_stop():
                return "unknown", set(), f"interrupted while reading the problem ({e})"
            raise
        arm()
        res = solver.check()
        if res == z3.sat:
            # Reading the model's text is far cheaper than one API call per variable.
            true_names = set(_TRUE_DEF.findall(solver.model().sexpr()))
            if enlarge_level:
                true_names = _enlarge(z3, ctx, solver, text, true_names, enlarge_level, arm=arm)
            return "sat", true_names, ""
        if res == z3.unsat:
            return "unsat", set(), ""
        return "unknown", set(), solver.reason_unknown()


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
    assert best is not None, "a preferred direction lies in some safe run"
    idx, lo, hi = best
    mid = (lo + hi) / 2
    pick = min(idx, key=lambda i: mech.angular_distance(directions[i], mid))
    theta = directions[pick]
    # Proven at the sampling resolution: every sample from lo to hi is safe.
    t_un = lo + ((theta - lo) % (2 * math.pi))
    margin = min(t_un - lo, hi - t_un) if not all(safe) else math.pi
    return theta, lo, hi, margin


@dataclass(frozen=True)
class _Exact:
    """What a command's exact safe interval is computed from (:func:`_exact_command`).

    ``critical`` are the critical angles of the planning cone, of half-angle
    ``eps_plan`` = ε_v + ``min_margin`` (the Out tables are computed for it);
    ``project(θ, half_angle)`` is Out(·, θ) for a cone of that half-angle, as
    ``(terminal row, start row)``; ``slack`` keeps a verified cone's edges off
    the critical angles that bound the interval (more than the projection's η).
    ``project_last`` is the same with the POSITION predicate's absorbing core
    (the last motion's tables), None without one.
    """

    critical: Sequence[float]
    project: Callable[[float, float], Tuple[List, List]]
    eps_plan: float
    min_margin: float
    slack: float
    project_last: Optional[Callable[[float, float], Tuple[List, List]]] = None
    #: The same for a motion before the last ending by the abstraction's ``mid`` VELOCITY predicate.
    project_mid: Optional[Callable[[float, float], Tuple[List, List]]] = None


def _exact_command(directions, safe: List[bool], pick: int, live, target, ex: _Exact, top: bool, absorbing=False):
    """The centre of a command's exact safe interval, verified: (direction, lo, hi, margin) or None.

    The run of safe samples holding ``pick`` is extended on each side to the
    critical angle nearest the run's end sample, short of the unsafe sample
    beyond it (between two critical angles the contact behaviour is constant);
    with no critical angle in that gap the end sample bounds it.  The ends are
    open: the command is the centre θ* and the half-width h shrunk by
    ``slack``.  The interval is not taken on trust: Out(·, θ*) is computed for
    the cone widened by h, which holds every motion any command within h of θ*
    may make, and h counts only if that takes every cell of ``live`` into
    ``target`` (else h/2 is tried).  The margin reported adds ``min_margin``,
    which the planning cone already holds.

    With ``absorbing`` the motion ends by position in the core too
    (``ex.project_last``).  Whether the cone sweeps past the core changes
    at angles set by the core's corners and the cells, not only at the
    critical angles, so then the centre of the whole gap between the two
    unsafe samples around the run is also tried, with its half-width halved
    up to ``ABSORB_MARGIN_HALVINGS`` times: the first verified pair wins.
    """
    n = len(directions)
    a = b = pick
    while safe[(a - 1) % n]:
        a = (a - 1) % n
    while safe[(b + 1) % n]:
        b = (b + 1) % n
    base = directions[(a - 1) % n]  # the unsafe sample before the run: offsets count from it

    def ccw(x: float) -> float:
        return (x - base) % (2 * math.pi)

    first, last = ccw(directions[a]), ccw(directions[b])
    beyond = ccw(directions[(b + 1) % n]) or 2 * math.pi
    lo = max((ccw(c) for c in ex.critical if 0 < ccw(c) <= first), default=first)
    hi = min((ccw(c) for c in ex.critical if last <= ccw(c) < beyond), default=last)
    half = (hi - lo) / 2 - ex.slack
    tries = []
    if half > 0:
        centre = mech.wrap(base + (lo + hi) / 2)
        tries = [(centre, half), (centre, half / 2)]
    project = ex.project
    if absorbing and ex.project_last is not None:
        project = ex.project_last
        gap = beyond / 2 - ex.slack
        centre = mech.wrap(base + beyond / 2)
        tries += [(centre, gap / 2**k) for k in range(ABSORB_MARGIN_HALVINGS + 1) if gap / 2**k > ex.slack]
    for centre, extra in tries:
        if _widened_safe(project, ex, centre, extra, live, target, top):
            m = ex.min_margin + extra
            return centre, centre - m, centre + m, m
    return None


def _widened_safe(project, ex: "_Exact", theta: float, extra: float, live, target, top: bool) -> bool:
    """Out(·, θ) for the planning cone widened by ``extra`` takes every cell of ``live`` into
    ``target``: then every command within ``extra`` of θ does (the proof of a margin)."""
    row = project(theta, ex.eps_plan + extra)[1 if top else 0]
    return all(row[c] is not FAIL and row[c] <= target for c in live)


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


def _policy_groups(
    obs,
    members_here,
    cells,
    table,
    target,
    directions,
    is_done,
    is_chosen,
    true_table=None,
    exact=None,
    top_level=False,
    stick_table=None,
    alt_kind=model.PredicateKind.POSITION,
    skip_targets: Sequence[Tuple[int, set]] = (),
    skip_cost: Optional[Callable[[List[int], float, int], float]] = None,
    skip_limit: Optional[float] = None,
    prefer_alt: bool = False,
    alt_exact=None,
    exclude: Callable[[int], bool] = lambda mi: False,
):
    """Group consistent sets under shared commands (fewer, larger policy regions).

    Each set keeps a command that is safe for it; a group's command is safe
    for every set in the group (the intersection of their safe samples), and
    is the middle of the widest such run.  Greedy: the direction safe for the
    most remaining sets first.  ``true_table`` (the Out table before widening
    for a minimum margin) is what the reported margin is measured against.
    With ``exact`` (:class:`_Exact`) the command is the verified centre of its
    exact safe interval (:func:`_exact_command`); when that cannot be verified
    the sample stays, with the margin the planning cone proves (``min_margin``).

    ``stick_table`` (the last motion with a POSITION predicate) is the Out
    table of STICK termination while ``table`` is that with the absorbing
    core: the simplest predicate that works is preferred, so the sets with
    some safe direction in ``stick_table`` are grouped on it (STICK), the
    others on ``table`` (``alt_kind``: POSITION or VELOCITY).  Each group says its ``kind``.
    With ``prefer_alt`` the other way round: ``table`` first, where it has a
    safe direction.  ``alt_exact`` (default ``exact``) is what the commands on
    ``table`` get their exact safe intervals from.  Sets for which ``exclude``
    holds are grouped elsewhere (TIME motions, :func:`_time_groups`).

    ``skip_targets`` (level skipping) are ``(k, subgoal)`` pairs, most levels
    skipped first: a set some direction takes straight into the lower
    ``subgoal`` (by sticking, in ``table``) is grouped on it, and its group
    says ``skip`` = k, so that its motion saves k motions (fewest motions
    first).  Any model's sets may do so: the lower subgoals are the model's
    own.  A skip group's command is the sample, in the middle half of every
    member's safe run, with the shortest estimated worst execution time
    (``skip_cost(sets, θ, k)``: fewest motions first, then the shortest
    execution); a skip group whose
    verified margin is no more than the planning cone's (``min_margin``),
    or whose estimated worst execution exceeds ``skip_limit`` (the plain
    strategy's), gives its sets back to the plain grouping: a skip never
    trades away the slack the plain motions keep, nor makes the strategy's
    worst case slower (docs/DESIGN.md §3.9).
    """
    n = len(directions)
    todo: List[int] = []
    stick: List[int] = []
    done_sets: List[int] = []
    safes: Dict[int, List[bool]] = {}
    skips: Dict[int, List[int]] = {k: [] for k, _ in skip_targets}
    # Skips end by sticking: on the STICK table.
    plain = table if stick_table is None else stick_table

    def classify(mi: int, live: List[int]) -> None:
        """Put set mi on the table whose predicate is preferred and has a safe direction."""
        if stick_table is None:
            safes[mi] = _safe_samples(live, table, target, n)
            todo.append(mi)
            return
        order = [(table, todo), (stick_table, stick)] if prefer_alt else [(stick_table, stick), (table, todo)]
        for k, (tab, bucket) in enumerate(order):
            safe = _safe_samples(live, tab, target, n)
            if any(safe) or k == len(order) - 1:
                safes[mi] = safe
                bucket.append(mi)
                return

    for mi, M in enumerate(obs.maximal):
        live = [c for c in M if c in members_here]
        if not live or exclude(mi):
            continue
        if is_done(mi) and all(cells[c].in_goal for c in live):
            done_sets.append(mi)
            continue
        skip = next(
            ((k, safe) for k, tgt in skip_targets for safe in [_safe_samples(live, plain, tgt, n)] if any(safe)),
            None,
        )
        if skip is not None:
            skips[skip[0]].append(mi)
            safes[mi] = skip[1]
            continue
        classify(mi, live)
    groups = []
    if done_sets:
        groups.append({"sets": set(done_sets), "done": True})
    for k, tgt in skip_targets:
        for g in _greedy_groups(
            skips[k],
            safes,
            plain,
            true_table,
            obs,
            members_here,
            tgt,
            directions,
            exact,
            top_level,
            kind=model.PredicateKind.STICK,
            central=True,
            cost=None if skip_cost is None else functools.partial(_skip_cost_at, skip_cost, k),
        ):
            g = {**g, "skip": k}
            if g["margin"] > (exact.min_margin if exact is not None else 0.0) and (
                skip_limit is None or skip_cost is None or skip_cost(sorted(g["sets"]), g["direction"], k) <= skip_limit
            ):
                groups.append(g)
                continue
            for mi in g["sets"]:
                classify(mi, [c for c in obs.maximal[mi] if c in members_here])
    common = (obs, members_here, target, directions, exact, top_level)
    if stick_table is None:
        groups += _greedy_groups(todo, safes, table, true_table, *common, kind=model.PredicateKind.STICK)
    else:
        alt = (obs, members_here, target, directions, exact if alt_exact is None else alt_exact, top_level)
        groups += _greedy_groups(stick, safes, stick_table, None, *common, kind=model.PredicateKind.STICK)
        groups += _greedy_groups(todo, safes, table, None, *alt, kind=alt_kind)
    return groups


def _skip_cost_at(skip_cost: Callable[[List[int], float, int], float], k: int, sets: List[int], theta: float) -> float:
    """``skip_cost`` of a skip of ``k`` levels (bound with :func:`functools.partial`)."""
    return skip_cost(sets, theta, k)


def _run_core(directions, safe: List[bool]) -> List[bool]:
    """The samples in the middle half (by angle) of the widest run of ``safe`` samples.

    A command taken there keeps at least a quarter of the run's width on each
    side, and lies far from the ends, where slides are slowest.

    >>> _run_core([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7], [False, True, True, True, True, True, False, False])
    [False, False, True, True, True, False, False, False]
    """
    n = len(directions)
    if all(safe):
        return list(safe)
    best = None
    for a, b in _runs(safe):
        lo = directions[a]
        hi = directions[b] + (2 * math.pi if b < a else 0.0)
        if best is None or hi - lo > best[1] - best[0]:
            best = (lo, hi, a, b)
    core = [False] * n
    if best is None:
        return core
    lo, hi, a, b = best
    quarter = (hi - lo) / 4
    for k in range(((b - a) % n) + 1):
        i = (a + k) % n
        t = lo + ((directions[i] - lo) % (2 * math.pi))
        core[i] = lo + quarter - 1e-12 <= t <= hi - quarter + 1e-12
    if not any(core):  # a run too sparse for its middle: its middle sample
        core[(a + ((b - a) % n) // 2) % n] = True
    return core


def _greedy_groups(
    todo,
    safes,
    table,
    true_table,
    obs,
    members_here,
    target,
    directions,
    exact,
    top_level,
    *,
    kind,
    central=False,
    cost: Optional[Callable[[List[int], float], float]] = None,
):
    """The commanded groups of :func:`_policy_groups` for the sets ``todo`` (safe samples ``safes``
    in ``table``), each with a predicate of ``kind`` (POSITION: ``table`` has absorption).

    With ``central`` a group's command must lie in the middle half of each
    member's widest safe run (:func:`_run_core`), so that no set gives up
    most of its own margin to share a command with the others; with ``cost``
    too (``cost(sets, θ)``: their estimated worst execution time) the
    command is the cheapest sample there, not the run's centre, and its
    margin is verified as :func:`_exact_command` verifies one."""
    true_table = table if true_table is None else true_table
    n = len(directions)
    absorbing = kind in (model.PredicateKind.POSITION, model.PredicateKind.VELOCITY)
    member = {mi: _run_core(directions, safes[mi]) for mi in todo} if central else safes
    groups = []
    while todo:
        counts = [sum(member[mi][j] for mi in todo) for j in range(n)]
        top = max(counts)
        if top == 0:
            raise RuntimeError("internal: a consistent set has no safe direction in the model")

        def margin_of(j):
            grp = [mi for mi in todo if member[mi][j]]
            return _run_margin(directions, [all(safes[mi][k] for mi in grp) for k in range(n)], directions[j])

        # Among the directions safe for the most sets, the one with the widest margin.
        best = max((j for j in range(n) if counts[j] == top), key=margin_of)
        group = [mi for mi in todo if member[mi][best]]
        common = [all(safes[mi][j] for mi in group) for j in range(n)]
        theta, lo, hi, margin = _choose_direction(directions, common, {best})
        if cost is not None:
            cheapest = min(
                (j for j in range(n) if all(member[mi][j] for mi in group)), key=lambda j: cost(group, directions[j])
            )
            theta, lo, hi, margin = _verified_margin(
                directions, common, cheapest, group, obs, members_here, target, exact, top_level
            )
        elif exact is not None and not all(common):
            live = sorted({c for mi in group for c in obs.maximal[mi] if c in members_here})
            got = _exact_command(directions, common, directions.index(theta), live, target, exact, top_level, absorbing)
            mm = exact.min_margin
            theta, lo, hi, margin = got if got is not None else (theta, theta - mm, theta + mm, mm)
        elif true_table is not table:
            true_common = [
                all(
                    s_
                    for s_ in (
                        _safe_samples([c for c in obs.maximal[mi] if c in members_here], true_table, target, n)[j]
                        for mi in group
                    )
                )
                for j in range(n)
            ]
            margin = _run_margin(directions, true_common, theta)
        groups.append(
            {
                "sets": set(group),
                "done": False,
                "direction": theta,
                "lo": lo,
                "hi": hi,
                "margin": margin,
                "kind": kind,
            }
        )
        todo = [mi for mi in todo if mi not in group]
    return groups


def _verified_margin(directions, common, pick: int, group, obs, members_here, target, exact, top_level):
    """(direction, lo, hi, margin) of the sample ``pick``: the margin the planning cone holds
    (``min_margin``), widened by as much of the room to the ends of its safe run as a
    projection with the cone widened by it verifies (the room less the slack, halved up
    to ``SKIP_MARGIN_HALVINGS`` times)."""
    theta = directions[pick]
    mm = exact.min_margin if exact is not None else 0.0
    if exact is None:
        return theta, theta - mm, theta + mm, mm
    _, lo, hi, _ = _choose_direction(directions, common, {pick})
    t_un = lo + ((theta - lo) % (2 * math.pi))
    room = min(t_un - lo, hi - t_un) - exact.slack if not all(common) else math.pi / 2
    live = sorted({c for mi in group for c in obs.maximal[mi] if c in members_here})
    for extra in (room / 2**k for k in range(SKIP_MARGIN_HALVINGS + 1)):
        if extra <= exact.slack:
            break
        if _widened_safe(exact.project, exact, theta, extra, live, target, top_level):
            m = mm + extra
            return theta, theta - m, theta + m, m
    # No room between samples: the exact safe interval about the sample (its critical angles).
    got = _exact_command(directions, common, pick, live, target, exact, top_level)
    return got if got is not None else (theta, theta - mm, theta + mm, mm)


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


def _vec(p) -> model.Vec2:
    return model.Vec2(float(p[0]), float(p[1]))


def _polygon(ring) -> model.Polygon:
    return model.Polygon(tuple(_vec(p) for p in list(ring.coords)[:-1]))


def _area(poly: Polygon) -> model.Area:
    return model.Area(exterior=_polygon(poly.exterior), holes=tuple(_polygon(r) for r in poly.interiors))


def convex_polygons(geom) -> List[Polygon]:
    """Convex pieces of a polygonal geometry: convex parts as they are, the
    rest as constrained Delaunay triangles (whose vertices are the input's)."""
    polys = (
        [geom] if geom.geom_type == "Polygon" else [g for g in getattr(geom, "geoms", []) if g.geom_type == "Polygon"]
    )
    out = []
    for p in polys:
        if p.area <= 0:
            continue
        p = shapely.orient_polygons(p, exterior_cw=False)
        if not p.interiors and _exactly_convex(p):
            out.append(p)
        else:
            tris = [
                shapely.orient_polygons(t, exterior_cw=False)
                for t in shapely.constrained_delaunay_triangles(p).geoms
                if t.area > 0
            ]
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
        used: Set[int] = set()
        for (u, v), i in list(owner.items()):
            j = owner.get((v, u))
            if j is None or i == j or i in used or j in used or i not in alive or j not in alive:
                continue
            a, b = alive[i], alive[j]
            ia, jb = a.index(u), b.index(v)
            a_rot = a[ia + 1 :] + a[: ia + 1]  # v ... u
            b_rot = b[jb + 1 :] + b[: jb + 1]  # u ... v
            merged = a_rot + b_rot[1:-1]
            # Two convex pieces glued along an edge: only the turns at its
            # ends can fail (exact test there; the checker re-tests it all).
            if (
                _left_turn(a_rot[-2], u, b_rot[1])
                and _left_turn(b_rot[-2], v, a_rot[1])
                and len(set(merged)) == len(merged)
            ):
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


def _areas(geom) -> Tuple[model.Area, ...]:
    """Areas in the strategy are convex (the checker and executor rely on it)."""
    return tuple(_area(p) for p in convex_polygons(geom))


def _region(cells: Sequence[Cell], places=None) -> model.Region:
    """Region of the cells; ``places`` (a ``witness.PlaceSnapper``) moves
    intervals and corners onto the task's exact C-surfaces, written as doubles
    plus, where those differ, exact rationals for the checker."""
    intervals: List[Any] = []
    corners: List[Any] = []
    areas: List[Any] = []
    exact_corners: List[Any] = []
    for c in cells:
        if c.kind == "interval":
            a, b = c.geom.coords
            kind, g = places.interval(a, b) if places is not None else ("interval", (a, b))
            if kind == "interval":
                intervals.append(_segment(*g))
            else:
                corners.append(_vec(g))
                exact_corners.append(g)
        elif c.kind == "corner":
            p = c.geom.coords[0]
            g = places.corner(p) if places is not None else p
            corners.append(_vec(g))
            exact_corners.append(g)
        else:
            areas.extend(_areas(c.geom))
    exact = tuple(_exact_point(p) for p in exact_corners) if any(not _is_double(p) for p in exact_corners) else ()
    return model.Region(intervals=tuple(intervals), corners=tuple(corners), areas=tuple(areas), exact_corners=exact)


def _is_double(p) -> bool:
    return all(float(v) == v for v in p)


def _exact_point(p) -> model.ExactPoint:
    """A point as exact "p/q" strings."""
    return model.ExactPoint(str(Q(p[0])), str(Q(p[1])))


def _segment(a, b) -> model.Segment:
    if _is_double(a) and _is_double(b):
        return model.Segment(_vec(a), _vec(b))
    return model.Segment(_vec(a), _vec(b), _exact_point(a), _exact_point(b))


def _in_sets(L: int, model_names: set, terminals, edr: bool = False) -> Dict[int, set]:
    """R^0 (the goal's cells; with ``edr`` every terminal place) and, from the model,
    R^1 … R^(L−1) as terminal cell sets."""
    in_sets = {0: _subgoal_zero(terminals, edr)}
    for level in range(1, L):
        in_sets[level] = {c for c in range(len(terminals)) if SmtVar.name("in", level, c) in model_names}
    return in_sets


def _region_faces(group: dict, obs: Observation, members_here: set) -> BaseGeometry:
    """The union of the arrangement faces whose maximal set is in the group and
    that meet the level's cells."""
    faces = [
        obs.faces[f]
        for f in range(len(obs.faces))
        if obs.face_owner[f] in group["sets"] and any(c in members_here for c in obs.face_sets[f])
    ]
    # The faces form a coverage: merging them without re-noding keeps
    # every shared boundary identical, so policy regions never overlap.
    return shapely.coverage_union_all(faces) if faces else Polygon()


def with_halos(regions: Sequence[BaseGeometry], radius: float, steps: int = 2) -> List[List[BaseGeometry]]:
    """Each region, followed by the observations beyond the regions' union
    U = R ⊕ B (within ``HALO_WIDTH_REL`` × ``radius``) that lie nearest to it.

    Observations outside U are ruled out by the model, so any region may take
    them at no cost to any obligation; giving each to the nearest region lets
    a somewhat larger sensing error still find a region whose command is
    right (the checker's robustness radius proves how much larger).  Growth
    in ``steps`` rings approximates "nearest".  The region itself is kept as
    it is (its vertices are the arrangement's) and its halo pieces are
    separate areas that start ``HALO_OVERLAP_REL`` × ``radius`` inside what is
    already taken, so rounding leaves no gap; that sliver of U is far inside
    the margin by which the planner's dilations exceed the checker's, so
    recognition is unaffected.
    """
    width = tolerances.HALO_WIDTH_REL * radius
    overlap = tolerances.HALO_OVERLAP_REL * radius
    out = [[r] for r in regions]
    live = [r for r in regions if not r.is_empty]
    if width <= 0 or not live:
        return out
    union = unary_union(live)
    inside = union.buffer(overlap, join_style="mitre")
    shapely.prepare(inside)
    taken = union
    for k in range(1, steps + 1):
        for i, r in enumerate(regions):
            if r.is_empty:
                continue
            # GEOS's mitre joins can raise floating-point flags on nearly
            # repeated vertices while still giving a valid result; a halo is
            # optional, so one that is not finite and valid is left out.
            with np.errstate(divide="ignore", invalid="ignore"):
                grown = r.buffer(width * k / steps, join_style="mitre", mitre_limit=2.0)
                ring = grown.difference(taken.buffer(-overlap, join_style="mitre"))
            if ring.is_empty or ring.area <= 0 or not ring.is_valid:
                continue
            if not np.isfinite(shapely.get_coordinates(ring)).all():
                continue
            taken = taken.union(ring)
            # Convex pieces lying within U add nothing (U is covered already).
            out[i].extend(c for c in convex_polygons(ring) if not inside.contains(c))
    return out


def _policy_region(
    group: dict,
    pieces: Sequence[BaseGeometry],
    obs: Observation,
    members_here: set,
    local: Dict[int, int],
    opts,
    position: Union[Position, Velocity, None] = None,
) -> model.PolicyRegion:
    """One policy region of a level: its observation areas (the region, then its
    halo, :func:`with_halos`), its cells and its command (or done).

    A POSITION group's predicate carries the goal polygon P and the ball
    radius ρ of ``position`` (planning frame, like every other coordinate),
    and the STICK fields, as the predicate also ends a motion that sticks.
    """
    live = sorted({c for mi in group["sets"] for c in obs.maximal[mi] if c in members_here})
    areas = tuple(a for piece in pieces for a in _areas(piece))
    entry = model.PolicyRegion(observation=areas, consistent_cells=tuple(local[c] for c in live))
    if group["done"]:
        return replace(entry, done=True)
    predicate = model.TerminationPredicate(
        kind=model.PredicateKind.STICK, speed_threshold=opts.stop_speed_fraction, settle_time=opts.settle_time
    )
    if group["kind"] is model.PredicateKind.VELOCITY:
        assert isinstance(position, Velocity), "a VELOCITY group comes from an abstraction with a VELOCITY predicate"
        predicate = replace(
            predicate,
            kind=model.PredicateKind.VELOCITY,
            velocity_axis=position.axis,
            velocity_min=position.lo,
            velocity_max=position.hi,
        )
    if group["kind"] is model.PredicateKind.TIME:
        predicate = replace(predicate, kind=model.PredicateKind.TIME, max_duration=group["duration"])
    if group["kind"] is model.PredicateKind.POSITION:
        assert isinstance(position, Position), "a POSITION group comes from an abstraction with a POSITION predicate"
        predicate = replace(
            predicate,
            kind=model.PredicateKind.POSITION,
            goal=_polygon(position.goal.exterior),
            ball_radius=position.ball_radius,
        )
    return replace(
        entry,
        direction=group["direction"],
        safe_interval=model.SafeInterval(group["lo"], group["hi"]),
        margin=group["margin"],
        predicate=predicate,
        skip_levels=group.get("skip", 0),
    )


class _Durations:
    """Worst execution times to the goal, estimated by simulation: what a skipping region's
    command is chosen by (fewest motions first, then the shortest execution; docs/DESIGN.md §3.9).

    A heuristic that only chooses among commands already proved safe: never a
    bound, never part of a certificate.  Motions are simulated in the nominal
    world with the two constant errors at the cone's edges (slides are
    slowest there), the observation taken at the true position; a level's
    policy is known once it is registered (:meth:`register`), so levels are
    extracted from the last motion up.
    """

    def __init__(self, task: Task, space: FreeSpace, check: Callable[[], None] = lambda: None):
        self.world = DamperWorld(space)
        self.task = task
        self.check = check
        self.policies: Dict[int, List[Tuple[Any, dict]]] = {}
        self._motions: Dict[tuple, Tuple[float, Optional[tuple]]] = {}

    def register(self, level: int, groups: Sequence[dict], regions: Sequence[Sequence[BaseGeometry]]) -> None:
        """Level ``level``'s policy: each group with the union of its observation areas."""
        entries = []
        for g, pieces in zip(groups, regions):
            geom = unary_union([p for p in pieces if not p.is_empty])
            shapely.prepare(geom)
            entries.append((geom, g))
        self.policies[level] = entries

    def motion(self, p: tuple, theta: float, e: float) -> Tuple[float, Optional[tuple]]:
        """(time, end) of the motion from rest at ``p``; end None unless it stopped."""
        key = (p, theta, e)
        hit = self._motions.get(key)
        if hit is None:
            self.check()  # extraction may simulate hundreds of motions: each is a place to stop
            opts = self.task.options
            out = simulate_motion(
                self.world,
                p,
                theta,
                self.task.eps_v,
                constant(e),
                stop_speed_fraction=opts.stop_speed_fraction,
                settle_time=opts.settle_time,
            )
            end = (float(out.position[0]), float(out.position[1]))
            hit = (out.time, end if out.status == "stopped" else None)
            self._motions[key] = hit
        return hit

    def to_goal(self, level: int, p: tuple) -> float:
        """Worst time from rest at ``p`` in R^level to the goal under the registered policy."""
        if level <= 0:
            return 0.0
        pt = ShPoint(p)
        g = next((g for geom, g in self.policies.get(level, ()) if geom.covers(pt)), None)
        if g is None:
            return math.inf
        if g["done"]:
            return 0.0
        return self.after(level, p, g["direction"], g.get("skip", 0))

    def after(self, level: int, p: tuple, theta: float, skip: int) -> float:
        """Worst time of commanding ``theta`` at ``p`` in R^level, skipping ``skip`` levels, to the goal."""
        worst = 0.0
        for e in (-self.task.eps_v, self.task.eps_v):
            t, end = self.motion(p, theta, e)
            if end is None:
                return math.inf
            worst = max(worst, t + self.to_goal(level - 1 - skip, end))
        return worst


def _time_groups(ab: Abstraction, obs, members_here: set, cells, model_names: set, tables) -> List[dict]:
    """The last motion's TIME regions (LMT §2.5 (3)) for the consistent sets the model gives a
    ``time`` choice and no STICK (or other) command of ``tables`` takes into the goal; sets
    that share a direction and a duration share a region.

    The duration is one every cell of the set in R^1 shares along the chosen
    direction (the model excludes the others); the margin is the widest of
    half the direction spacing, halved up to four times, for which the planner's
    own test still holds for every cell with the cone widened by it.
    """
    assert ab.timed is not None and ab.exact is not None
    timed, n = ab.timed, len(ab.directions)
    goal = {c for c in range(len(ab.terminals)) if ab.terminals[c].in_goal}
    chosen: Dict[Tuple[int, int], List[Tuple[int, List[int]]]] = {}
    for mi, M in enumerate(obs.maximal):
        live = [c for c in M if c in members_here]
        js = [j for j in range(n) if SmtVar.name("time", 1, mi, j) in model_names]
        if not live or not js:
            continue
        if any(any(_safe_samples(live, t, goal, n)) for t in tables if t is not None):
            continue  # the simplest predicate that works: STICK (or the one the model also allows)
        j = js[0]
        ks = set.intersection(*(set(timed.feasible.get((c, j), ())) for c in live))
        if not ks:
            raise RuntimeError("internal: a TIME choice of the model has no shared duration")
        chosen.setdefault((j, min(ks)), []).append((mi, live))
    out = []
    spacing = 2 * math.pi / max(n, 1)
    for (j, k), members in sorted(chosen.items()):
        theta = ab.directions[j]
        points = {cells[c].geom.coords[0] for _, live in members for c in live}
        extra = next(
            (m for m in (spacing / 2 / 2**i for i in range(5)) if all(timed.holds(p, theta, k, m) for p in points)),
            0.0,
        )
        margin = ab.exact.min_margin + extra
        out.append(
            {
                "sets": {mi for mi, _ in members},
                "done": False,
                "direction": theta,
                "lo": theta - margin,
                "hi": theta + margin,
                "margin": margin,
                "kind": model.PredicateKind.TIME,
                "duration": timed.duration(k),
            }
        )
    return out


def _points_of(cells: Sequence[Cell], live: Sequence[int], k: int = 3) -> List[tuple]:
    """Up to ``k`` representative points of the cells ``live``, spread over the list."""
    pick = live if len(live) <= k else [live[round(i * (len(live) - 1) / (k - 1))] for i in range(k)]
    out = []
    for c in pick:
        q = cells[c].geom.representative_point()
        out.append((float(q.x), float(q.y)))
    return out


def _level(
    level: int,
    top: bool,
    ab: Abstraction,
    in_sets: Dict[int, set],
    model_names: set,
    opts,
    places,
    sensing: float,
    durations: Optional[_Durations] = None,
    check: Callable[[], None] = lambda: None,
) -> model.Level:
    """One level of the strategy: its subgoal R^level, its cells and its policy.

    The level's commands take every cell of R^level into R^(level−1)
    (``in_sets``); at the top level R^L is every start piece.  The last
    motion's (level 1's) may end by position when ``ab`` has a POSITION
    predicate, where STICK alone would not do (:func:`_policy_groups`).
    With ``durations`` (every lower level registered in it) a region skips
    levels where one command, with a margin, takes its cells straight into a
    lower subgoal (the command estimated fastest among such) and its
    estimated worst execution is no longer than the plain strategy's worst
    from this level; the level is then registered too.
    """
    last = level == 1 and ab.position is not None
    mid = level >= 2 and ab.mid is not None
    obs, cells, table, true_table = ab.level(top, last)
    alt = None
    if last:
        alt = ab.position
    elif mid:
        # A motion before the last may end by VELOCITY: its table is the alternative.
        alt = ab.mid
        table, true_table = ab.mid_table(top), None
    members_here = set(range(len(cells))) if top else in_sets[level]
    level_cells = sorted(members_here)
    local = {c: i for i, c in enumerate(level_cells)}
    group_args = (
        obs,
        members_here,
        cells,
        table,
        in_sets[level - 1],
        ab.directions,
        lambda mi: SmtVar.name("done", level, mi) in model_names,
        lambda mi, j: SmtVar.name("choice", level, mi, ab.class_of[j]) in model_names,
        true_table,
        ab.exact,
        top,
        ab.level(top)[2] if last or mid else None,
        alt.kind if alt is not None else model.PredicateKind.POSITION,
    )
    alt_args: Dict[str, Any] = {}
    if mid:
        assert ab.exact is not None and ab.exact.project_mid is not None, "a VELOCITY abstraction projects with it"
        alt_args = {
            "prefer_alt": ab.prefer_mid,
            "alt_exact": replace(ab.exact, project=ab.exact.project_mid, project_last=None),
        }
    skip_targets = [] if ab.edr or durations is None else [(level - 1 - k, in_sets[k]) for k in range(level - 1)]

    def skip_cost(sets, theta: float, k: int) -> float:
        assert durations is not None
        return max(
            (
                durations.after(level, p, theta, k)
                for mi in sets
                for p in _points_of(cells, [c for c in obs.maximal[mi] if c in members_here])
            ),
            default=0.0,
        )

    # Level skipping (fewest motions, then the shortest execution): straight into R^k,
    # k < level − 1, where a command does; not with error detection, whose R^0 is every
    # terminal place.
    skip_limit = None
    if skip_targets:
        # The plain strategy's worst execution from this level (each set under the command the
        # plain grouping gives it): skips may not make the strategy's worst case slower.
        plain = [g for g in _policy_groups(*group_args, **alt_args) if not g["done"]]
        skip_limit = max((skip_cost(sorted(g["sets"]), g["direction"], 0) for g in plain), default=math.inf)
    time_groups: List[dict] = []
    if level == 1 and not top and ab.timed is not None:
        time_groups = _time_groups(ab, obs, members_here, cells, model_names, [group_args[3], group_args[11]])
        taken = {mi for g in time_groups for mi in g["sets"]}
        alt_args["exclude"] = lambda mi: mi in taken
    groups = time_groups + _policy_groups(
        *group_args, skip_targets, skip_cost if skip_targets else None, skip_limit, **alt_args
    )
    chosen_cells = [cells[c] for c in level_cells]
    check()
    regions = with_halos([_region_faces(g, obs, members_here) for g in groups], sensing)
    check()
    if durations is not None:
        durations.register(level, groups, regions)
    policy = []
    for g, r in zip(groups, regions):
        check()
        policy.append(_policy_region(g, r, obs, members_here, local, opts, alt))
    check()
    return model.Level(
        level=level,
        subgoal=_region(chosen_cells, places),
        policy=tuple(policy),
        cells=tuple(_region([c], places) for c in chosen_cells),
    )


def extract(
    task,
    L: int,
    model_names: set,
    ab: Abstraction,
    *,
    eta: float,
    space: Optional[FreeSpace] = None,
    check: Callable[[], None] = lambda: None,
) -> model.Strategy:
    """The strategy (``finemotion.v1.Strategy``) of a model of the L-motion problem.

    ``model_names`` is the set of variable names (:class:`SmtVar`) true in it.
    ``task`` is in its planning frame (finemotion.core.frame), where the nominal speed
    is one frame unit per second; scaled back, one task length unit per second.
    The cells of a level are listed in the order consistent-cell indices use.
    A strategy with a POSITION predicate records the control period it was
    planned for (``assumptions.controlPeriod``); one without leaves it unset.
    With ``space`` (the task's free space) regions skip levels where they can
    (:func:`_level`); the levels are then read from the last up.  ``check``
    is called between levels and before each simulation that chooses a
    skipping command: it stops extraction by raising.
    """
    opts = task.options
    places = PlaceSnapper(task)
    in_sets = _in_sets(L, model_names, ab.terminals, ab.edr)
    durations = _Durations(task, space, check) if space is not None and L > 1 and not ab.edr else None
    read = []
    for level in range(1, L + 1):
        check()
        read.append(
            _level(level, level == L, ab, in_sets, model_names, opts, places, task.sensing_bound, durations, check)
        )
    levels = tuple(reversed(read))
    planned = model.Strategy(levels=levels)
    by_position = any(
        planned.uses_predicate(k)
        for k in (model.PredicateKind.POSITION, model.PredicateKind.VELOCITY, model.PredicateKind.TIME)
    )
    if ab.edr:
        # The verdict is a level of its own, without motion: labelled 1, the motions L + 1 … 2.
        levels = tuple(replace(lv, level=lv.level + 1) for lv in levels)
        levels += (_classification_level(ab, in_sets[0], places, task.sensing_bound),)
    return model.Strategy(
        format_version=FORMAT_VERSION,
        task_hash=task_hash(task),
        task_name=task.name,
        assumptions=model.ModelAssumptions(
            position_uncertainty=task.sensing_bound,
            velocity_angle=task.eps_v,
            friction=max([o.friction for o in task.obstacles] + [task.friction]),
            time_varying_error=True,
            stop_speed_fraction=opts.stop_speed_fraction,
            settle_time=opts.settle_time,
            cone_widening=eta,
            ball_sides=BALL_SIDES,
            nominal_speed=1.0,
            acceleration_time=opts.acceleration_time,
            stop_speed_margin=opts.stop_speed_margin,
            control_period=next(
                (p.control_period for p in (ab.position, ab.mid, ab.timed) if by_position and p is not None), 0.0
            ),
        ),
        levels=levels,
        goal=_region([c for c in ab.terminals if c.in_goal], places),
    )


def _classification_level(ab: Abstraction, rest: set, places, sensing: float) -> model.Level:
    """The last level of an error-detection strategy (Donald 1988): no motion, only
    the verdict on the observation of where the last motion ended (``rest``, R^0).

    A consistent set all of whose places lie in the goal is *done*; any other
    is *failed*: the robot may be off the goal, and says so.  Sound either way:
    "done" is proved like any done region, "failed" claims nothing of the place.
    """
    obs = ab.obs_t
    level_cells = sorted(rest)
    local = {c: i for i, c in enumerate(level_cells)}
    done: Set[int] = set()
    failed: Set[int] = set()
    for mi, M in enumerate(obs.maximal):
        live = [c for c in M if c in rest]
        if live:
            (done if all(ab.terminals[c].in_goal for c in live) else failed).add(mi)
    groups: List[Dict[str, Any]] = [
        g for g in ({"sets": done, "done": True}, {"sets": failed, "done": False}) if g["sets"]
    ]
    regions = with_halos([_region_faces(g, obs, rest) for g in groups], sensing)
    policy = []
    for g, pieces in zip(groups, regions):
        live = sorted({c for mi in g["sets"] for c in obs.maximal[mi] if c in rest})
        entry = model.PolicyRegion(
            observation=tuple(a for piece in pieces for a in _areas(piece)),
            consistent_cells=tuple(local[c] for c in live),
        )
        policy.append(
            replace(entry, done=True)
            if g["done"]
            else replace(entry, failed=True, failure="the last motion may have ended off the goal")
        )
    chosen = [ab.terminals[c] for c in level_cells]
    return model.Level(
        level=1,
        subgoal=_region(chosen, places),
        policy=tuple(policy),
        cells=tuple(_region([c], places) for c in chosen),
    )


# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------


def default_resolution(task: Task, space: FreeSpace) -> Tuple[float, float]:
    """Interval length for terminal places and grid side for start pieces."""
    total = sum(s.length for s in space.surfaces)
    h_t = max(task.eps_c / 2 if task.eps_c > 0 else 0.5, total / MAX_TERMINAL_CELLS, MIN_CELL_SIZE)
    h_s = max(task.eps_c if task.eps_c > 0 else 0.5, MIN_CELL_SIZE)
    return h_t, h_s


def abstraction_note(space: FreeSpace, h_t: float, h_s: float, unit: float = 1.0) -> str:
    """How fine the abstraction was, against the task's smallest feature.

    An INFEASIBLE answer holds for this class of strategies (docs/DESIGN.md §4): it
    says so, with the interval and piece sizes in the task's own units and
    the shortest C-surface edge (the smallest feature the cells must resolve).
    """
    feature = min((sf.length for sf in space.surfaces), default=math.inf)

    def than(h: float) -> str:
        return "finer" if h <= feature else "coarser"

    return (
        f"abstraction: terminal intervals of at most {h_t * unit:.3g} ({than(h_t)}) and start pieces of at "
        f"most {h_s * unit:.3g} ({than(h_s)}) (task units) than the smallest feature "
        f"(the shortest C-surface edge, {feature * unit:.3g}); every C-surface edge is split at its "
        "own ends, so features are resolved exactly, and a finer subdivision or more directions "
        "can only find more"
    )


@dataclass
class _Cells:
    """The geometry phase's output: goal, cells, boundary splits, directions and resolution."""

    goal: Polygon
    terminals: List[Cell]
    splits: Dict[int, List[float]]
    starts: List[Cell]
    directions: List[float]
    h_t: float
    h_s: float
    #: The last motion's POSITION predicate, None when the goal has no core.
    position: Optional[Position] = None
    #: The last motion's VELOCITY predicate, None without velocity sensing.
    velocity: Optional[Velocity] = None


def _stop_check(termination: Termination) -> Callable[[], None]:
    """A check that raises :class:`_Stop` once ``termination`` holds (ABORTED when cancelled, else TIMEOUT)."""

    def before_block(seconds: float) -> None:
        try:
            termination.check(block=seconds)
        except Stopped as stop:
            raise _Stop(PlanStatus.ABORTED if stop.cancelled else PlanStatus.TIMEOUT, stop.reason) from None

    def check():
        before_block(0.0)  # nothing blocks: the condition alone

    check.before_block = before_block  # type: ignore[attr-defined]
    return check


def _geometry_phase(
    task: Task,
    space: FreeSpace,
    stats: Dict[str, float],
    report,
    t0: float,
    unit: float,
    check: Callable[[], None] = lambda: None,
) -> _Cells:
    """Terminal places, start pieces (coarsened until at most MAX_START_PIECES) and directions.

    ``task`` is in its planning frame; ``unit`` is the frame's length unit
    (the start area in ``stats`` is reported in the task's own units);
    ``check`` is called between the steps and coarsenings.
    """
    opts = task.options
    goal = Polygon(task.goal)
    start_region = start_region_of(task, space)
    h_t, h_s = default_resolution(task, space)
    check()
    terminals, splits = terminal_cells(space, goal, h_t, check=check)
    while True:
        check()
        starts = start_pieces(start_region, goal, h_s)
        if len(starts) <= MAX_START_PIECES:
            break
        h_s *= 1.2
    check()
    # The analysis counts a slide as a possible end below k × s (task.may_end_speed).
    directions = candidate_directions(space, task.eps_v + opts.min_margin, opts.directions, task.may_end_speed)
    stats.update(
        terminal_cells=len(terminals),
        start_pieces=len(starts),
        directions=len(directions),
        start_area=start_region.area * unit**2,
    )
    report(
        Progress(
            "geometry",
            cells=len(terminals) + len(starts),
            directions=len(directions),
            elapsed=time.monotonic() - t0,
            done=1,
            total=1,
        )
    )
    return _Cells(
        goal, terminals, splits, starts, directions, h_t, h_s, position_option(task), velocity_option(task, space)
    )


def _projector(
    task: Task, space: FreeSpace, geo: _Cells, eta: float, check, t0: float, absorb=None, velocity=None, jobs: int = 1
):
    """``(project, project_one)``: Out tables for many directions (on ``jobs`` processes),
    and cached for one (:func:`out_table`), with the absorbing core ``absorb`` or without."""
    cache: Dict[Tuple[float, float], Tuple[List, List]] = {}

    def project(directions, half_angle, progress=lambda p: None, level: int = 0):
        return out_table(
            space,
            geo.terminals,
            geo.starts,
            geo.splits,
            directions,
            half_angle,
            geo.goal,
            eta=eta,
            stop_speed_fraction=task.may_end_speed,
            check=check,
            progress=progress,
            t0=t0,
            absorb=absorb,
            level=level,
            velocity=velocity,
            jobs=jobs,
        )

    def project_one(theta: float, half_angle: float) -> Tuple[List, List]:
        if (theta, half_angle) not in cache:
            out_t1, out_s1 = project([theta], half_angle)
            cache[theta, half_angle] = (out_t1[0], out_s1[0])
        return cache[theta, half_angle]

    return project, project_one


def _abstraction_phase(
    task: Task,
    space: FreeSpace,
    geo: _Cells,
    eta: float,
    stats: Dict[str, float],
    check,
    report,
    t0: float,
    jobs: int = 1,
) -> Abstraction:
    """Out tables, observation sets and direction classes.

    The Out tables are computed for the cone widened by ``min_margin``: every
    motion of a command within ``min_margin`` of θ is a motion of θ's wider
    cone, so a model on these tables keeps that margin exactly, not only at
    the sampled directions.
    """
    opts = task.options
    eps_plan = task.eps_v + opts.min_margin
    project, project_one = _projector(task, space, geo, eta, check, t0, jobs=jobs)
    out_t, out_s = project(geo.directions, eps_plan, report)
    stats["projection_time"] = time.monotonic() - t0
    critical = critical_angles(space, eps_plan, task.may_end_speed)
    # The projection counts a cone edge within a few η of a boundary as crossing it (measured:
    # 3.9 η on the chamfered peg), so a verified cone stays 5 η inside the critical angles.
    exact = _Exact(critical, project_one, eps_plan, opts.min_margin, 5 * eta)
    check()
    obs_t = observation_sets(geo.terminals, task.sensing_bound)
    check()
    obs_s = observation_sets(geo.starts, task.sensing_bound)
    check()
    class_of, members = _classes(out_t, out_s)
    stats.update(direction_classes=len(members), terminal_sets=len(obs_t.maximal), start_sets=len(obs_s.maximal))
    stats["geometry_time"] = time.monotonic() - t0
    return Abstraction(
        geo.terminals, geo.starts, obs_t, obs_s, out_t, out_s, geo.directions, class_of, members, exact=exact
    )


def _predicate_phase(
    task: Task,
    space: FreeSpace,
    geo: _Cells,
    ab: Abstraction,
    predicate: Union[Position, Velocity],
    eta: float,
    stats: Dict[str, float],
    check,
    report,
    t0: float,
    jobs: int = 1,
) -> Abstraction:
    """``ab`` with the last motion ending by ``predicate``: its Out tables on the complexes
    built with it (:func:`finemotion.core.projection.build_complex`: a POSITION
    predicate's core absorbs, a VELOCITY predicate marks its walls).

    Precondition: ``predicate`` is ``geo.position`` or ``geo.velocity``.  The
    tables of every other motion stay ``ab``'s; direction classes are
    recomputed over all four tables.
    """
    assert ab.exact is not None
    if isinstance(predicate, Position):
        marked = {"absorb": predicate.core}
        what = "its POSITION predicate's core"
    else:
        marked = {"velocity": predicate.mark}
        what = "its VELOCITY predicate"
    name = predicate.kind.name.lower()
    project, project_one = _projector(task, space, geo, eta, check, t0, jobs=jobs, **marked)
    ts = time.monotonic()
    out_t1, out_s1 = project(geo.directions, ab.exact.eps_plan, report, level=1)
    stats[f"{name}_projection_time"] = time.monotonic() - ts
    class_of, members = _classes(ab.out_t, ab.out_s, out_t1, out_s1)
    stats[f"{name}_direction_classes"] = len(members)
    report(
        Progress(
            name,
            cells=len(geo.terminals) + len(geo.starts),
            directions=len(geo.directions),
            elapsed=time.monotonic() - t0,
            message=f"Out tables of the last motion with {what}",
            done=len(geo.directions),
            total=len(geo.directions),
        )
    )
    return replace(
        ab,
        class_of=class_of,
        members=members,
        position=predicate,
        out_t1=out_t1,
        out_s1=out_s1,
        exact=replace(ab.exact, project_last=project_one),
    )


def _mid_phase(
    task: Task,
    space: FreeSpace,
    geo: _Cells,
    ab: Abstraction,
    mid: Velocity,
    eta: float,
    stats: Dict[str, float],
    check,
    report,
    t0: float,
    jobs: int = 1,
) -> Abstraction:
    """``ab`` with the motions before the last also able to end by ``mid`` (a VELOCITY
    predicate, :func:`velocity_mid_options`): their Out tables on complexes marked with it,
    where a wall or vertex cell it may fire on is a place the motion may end.

    The last motion's tables stay ``ab``'s (with its own predicate, if any); direction
    classes are recomputed over every table.
    """
    assert ab.exact is not None
    project, project_one = _projector(task, space, geo, eta, check, t0, jobs=jobs, velocity=mid.mark)
    ts = time.monotonic()
    out_tm, out_sm = project(geo.directions, ab.exact.eps_plan, report, level=2)
    stats["velocity_mid_projection_time"] = stats.get("velocity_mid_projection_time", 0.0) + time.monotonic() - ts
    last = [ab.out_t1, ab.out_s1] if ab.position is not None else []
    class_of, members = _classes(ab.out_t, ab.out_s, *last, out_tm, out_sm)
    stats["velocity_mid_direction_classes"] = len(members)
    return replace(
        ab,
        class_of=class_of,
        members=members,
        mid=mid,
        out_tm=out_tm,
        out_sm=out_sm,
        exact=replace(ab.exact, project_mid=project_one),
    )


def _time_phase(task: Task, space: FreeSpace, geo: _Cells, ab: Abstraction, eta: float, stats, report, t0: float):
    """``ab`` with the last motion able to end by TIME from a vertex cell (:mod:`timing`), or
    ``ab`` itself when the task declares no speed error (speedMin) or a time constant."""
    if task.speed_min is None or task.options.time_constant or ab.exact is None:
        return ab
    ts = time.monotonic()
    xmin, ymin, xmax, ymax = space.workspace
    points = [(c, cell.geom.coords[0]) for c, cell in enumerate(geo.terminals) if cell.kind == "corner"]
    timed = timing.build_timed(
        space,
        geo.goal,
        points,
        geo.directions,
        ab.exact.eps_plan + eta,
        task.speed_floor,
        task.options.acceleration_time,
        CONTROL_PERIOD,
        tol=1e-6 * max(xmax - xmin, ymax - ymin),
    )
    stats["time_phase_time"] = time.monotonic() - ts
    stats["time_options"] = len(timed.feasible)
    report(
        Progress(
            "time",
            cells=len(points),
            directions=len(geo.directions),
            elapsed=time.monotonic() - t0,
            message="TIME motions of the last motion from the vertices",
            done=1,
            total=1,
        )
    )
    return replace(ab, timed=timed) if timed.feasible else ab


def _solve_level(
    L: int,
    ab: Abstraction,
    stats: Dict[str, float],
    report,
    t0: float,
    termination: Termination,
    seed: int,
    max_motions: int = 0,
) -> Optional[set]:
    """Encode and solve the L-motion problem: the model's true names, or None when unsat.

    With a POSITION predicate in ``ab`` the stats' keys and the progress
    phase say so ("position").  Reports the level when it starts (``done``
    L − 1 of ``max_motions``) and when it is decided (``done`` L).  Raises
    :class:`_Stop` when the solver gives up (time limit or cancel).
    """
    phase = "velocity" if ab.mid is not None else "solve" if ab.position is None else ab.position.kind.name.lower()
    cells = len(ab.terminals) + len(ab.starts)
    report(
        Progress(
            phase,
            level=L,
            cells=cells,
            directions=len(ab.directions),
            elapsed=time.monotonic() - t0,
            solver_time=stats.get("solver_time", 0.0),
            message="solving",
            done=L - 1,
            total=max_motions,
        )
    )
    text = encode(L, ab, _stop_check(termination))
    tag = "_velocity_mid" if ab.mid is not None else "" if ab.position is None else f"_{phase}"
    stats[f"clauses_L{L}{tag}"] = text.count("(assert")
    stats[f"variables_L{L}{tag}"] = text.count("(declare-const")
    ts = time.monotonic()
    status, names, why = _solve(text, termination.time_left(), termination, seed, enlarge_level=L - 1)
    solver_time = stats.get("solver_time", 0.0) + (time.monotonic() - ts)
    stats["solver_time"] = solver_time
    if status != "unknown":
        report(
            Progress(
                phase,
                level=L,
                cells=cells,
                directions=len(ab.directions),
                elapsed=time.monotonic() - t0,
                solver_time=solver_time,
                message=status,
                done=L,
                total=max_motions,
            )
        )
    if status == "unknown":
        if termination.cancelled():
            raise _Stop(PlanStatus.ABORTED, f"cancelled ({why})")
        raise _Stop(PlanStatus.TIMEOUT, f"solver: {why}")
    return names if status == "sat" else None


def _certification_detail(certificate: Optional[model.Certificate]) -> str:
    """Why a strategy found is not certified, as ``SynthesisResult.certification_detail`` says it
    ("" when it is)."""
    if certificate is None:
        return "no certificate"
    if certificate.certified:
        return ""
    pending = certificate.not_proved()
    return f"{len(pending)} obligation(s) not proved" if pending else "the checker did not certify the strategy"


def _not_proved_reason(certificate: model.Certificate) -> str:
    failed = certificate.not_proved()
    return f"{len(failed)} obligation(s) not proved: " + "; ".join(
        f"{o.kind.name} level {o.level} region {o.region}: {o.verdict.name} ({o.detail})" for o in failed[:3]
    )


def _found(
    given: Task,
    strategy: model.Strategy,
    space: Optional[FreeSpace],
    L: int,
    infeasible: List[int],
    stats: Dict[str, float],
    report,
    t0: float,
    termination: Termination,
    certify: bool,
    solved: PlanStatus = PlanStatus.EXACT_SOLUTION,
) -> model.PlanResult:
    """The result for a strategy found (``solved``: its status once certified, EXACT_SOLUTION or EDR_SOLUTION).  With ``certify``: witnesses and the independent
    check (with replayed counterexamples) on the task as given, EXACT_SOLUTION only when
    it certifies; a check that raises leaves the strategy standing, not certified.
    Without: EXACT_SOLUTION, not certified."""

    def phase(name: str) -> None:
        report(Progress(name, level=L, elapsed=time.monotonic() - t0, done=0, total=1))

    found: Dict[str, Any] = dict(
        motions=L, infeasible_motions=tuple(infeasible), stats=stats, task_hash=strategy.task_hash
    )
    if not certify:
        stats["total_time"] = time.monotonic() - t0
        return model.PlanResult(
            status=solved,
            strategy=strategy,
            certification_detail="certificate check skipped on request",
            **found,
        )
    try:
        done = pipeline.certify_strategy(
            given, strategy, space=space, termination=termination, complete_evidence=True, progress=phase
        )
    except MemoryError:
        raise
    except Exception as err:  # noqa: BLE001 - the strategy stands; it is just not certified
        detail = f"the certificate check failed: {type(err).__name__}: {err}"
        stats["total_time"] = time.monotonic() - t0
        return model.PlanResult(
            status=PlanStatus.UNCERTIFIED, strategy=strategy, certification_detail=detail, reason=detail, **found
        )
    stats.update(done.stats)
    stats["total_time"] = time.monotonic() - t0
    report(Progress("certify", level=L, elapsed=stats["total_time"], done=1, total=1))
    # The strategy states the worst-case times the checker proved (docs/checker.md §1).
    checked, cert = pipeline.state_execution_bounds(done.strategy, done.certificate)
    return model.PlanResult(
        status=solved if cert.certified else PlanStatus.UNCERTIFIED,
        strategy=checked,
        certificate=cert,
        certified=cert.certified,
        certification_detail=_certification_detail(cert),
        reason="" if cert.certified else _not_proved_reason(cert),
        **found,
    )


def synthesize(
    task: Task,
    *,
    space: Optional[FreeSpace] = None,
    progress: Optional[Callable[[Progress], None]] = None,
    termination: Optional[Termination] = None,
    time_limit: Optional[float] = None,
    seed: int = 0,
    eta: float = DEFAULT_ETA,
    certify: bool = True,
    edr: bool = False,
    level_skipping: bool = True,
    jobs: int = 1,
) -> model.PlanResult:
    """Plan a strategy with the fewest motions up to ``task.options.max_motions``.

    With ``level_skipping`` (the default) a policy region whose cells one
    command takes straight into a lower subgoal skips the levels between
    (docs/DESIGN.md §3.9), so that a run often needs fewer motions than the
    strategy has levels; without, every motion ends in the next level's.

    With ``edr``, when no such strategy exists, plan one that ends in the goal
    or in a failure it recognizes (error detection, docs/DESIGN.md §3.7): the
    same solve with every terminal place allowed after the last motion, which
    must be able to reach the goal, and a last level that tells done from
    failed by the observation; EDR_SOLUTION once certified.

    Phases: geometry (cells, directions), abstraction (Out tables, observation
    sets), one solve per motion count L = 1, 2, … (the first sat L has the
    fewest motions), extraction, then, with ``certify``, witnesses and the
    independent check (:func:`finemotion.core.pipeline.certify_strategy`).
    Returns the ``SynthesisResult`` (:class:`finemotion.model.PlanResult`):
    ``certified`` only if every obligation was proved, UNCERTIFIED (with the
    certificate) otherwise; an INFEASIBLE reason ends with :func:`abstraction_note`.

    ``termination`` (:class:`finemotion.core.termination.Termination`; default
    ``time_limit`` seconds, else ``task.options.time_limit_seconds``; with both,
    the sooner) is checked between phases and inside their long loops (every
    direction's complex, the encoding), interrupts Z3 (whose every call also
    gets the time left as its timeout) and bounds the check, so that planning
    ends within about a second of it: stopped before a strategy is found, the
    result is ABORTED (cancelled) or TIMEOUT, with ``infeasible_motions`` the
    motion counts already proved impossible (the best proved answer: no
    strategy with that many motions); after, UNCERTIFIED with the undecided
    obligations UNKNOWN.

    ``progress`` gets :class:`Progress` reports with each phase's ``done`` of
    ``total`` (no I/O here: the caller draws them).

    ``jobs`` processes compute the per-direction Out tables (0: every usable
    core; :mod:`finemotion.core.parallel`); the strategy is the same for any
    number.
    """
    t0 = time.monotonic()
    jobs = parallel.resolve_jobs(jobs)
    opts = task.options
    if termination is None:
        termination = Termination.after(opts.time_limit_seconds if time_limit is None else time_limit)
    elif time_limit is not None:
        termination = termination.within(time_limit)
    # Plan in the task's frame (finemotion.core.frame): all tolerances below are stated
    # for that size; the strategy is scaled back exactly before it is checked.
    frame = Frame.of(task)
    given, task = task, frame.task_in(task)
    if not frame.identity:
        space = None
    report = progress or (lambda p: None)
    stats: Dict[str, float] = {}
    check = _stop_check(termination)
    hash_given = task_hash(given)
    #: The motion counts proved impossible so far (kept when the time limit stops the search).
    infeasible: List[int] = []
    try:
        report(Progress("geometry", elapsed=time.monotonic() - t0, done=0, total=1))
        space = space or build_free_space(task)
        check()
        geo = _geometry_phase(task, space, stats, report, t0, frame.unit, check)
        ab = _abstraction_phase(task, space, geo, eta, stats, check, report, t0, jobs)
        with_position: Optional[Abstraction] = None
        with_velocity: Optional[Abstraction] = None

        def found(L: int, names: set, used: Abstraction, solved: PlanStatus) -> model.PlanResult:
            report(Progress("extract", level=L, elapsed=time.monotonic() - t0, done=0, total=1))
            strategy = frame.strategy_out(
                extract(task, L, names, used, eta=eta, space=space if level_skipping else None, check=check)
            )
            check()
            report(Progress("extract", level=L, elapsed=time.monotonic() - t0, done=1, total=1))
            strategy = replace(strategy, task_hash=hash_given, task_name=given.name)
            space_given = space if frame.identity else None
            return _found(given, strategy, space_given, L, infeasible, stats, report, t0, termination, certify, solved)

        mids = velocity_mid_options(task, space) if opts.max_motions > 1 else []
        with_mid: Dict[Tuple[int, int], Abstraction] = {}
        with_time: Dict[int, Abstraction] = {}

        def solve_mid(L: int, base: Abstraction, only: bool):
            """Motions before the last may end by VELOCITY too (each axis in turn); with
            ``only``, they must (the predicate preferred: options.preferVelocity)."""
            for i, mid in enumerate(mids):
                key = (id(base), i)
                if key not in with_mid:
                    with_mid[key] = _mid_phase(task, space, geo, base, mid, eta, stats, check, report, t0, jobs)
                used = replace(with_mid[key], prefer_mid=only)
                got = _solve_level(L, used, stats, report, t0, termination, seed, opts.max_motions)
                if got is not None:
                    return got, used
            return None, base

        for L in range(1, opts.max_motions + 1):
            check()
            if L > 1 and opts.prefer_velocity and mids:
                # Asked for: the motions before the last end by VELOCITY where that works.
                names, used = solve_mid(L, ab, True)
                if names is not None:
                    return found(L, names, used, PlanStatus.EXACT_SOLUTION)
            # STICK termination first; where it fails and the goal has a core,
            # the last motion may also end by position (same L: fewest motions first).
            used = ab
            names = _solve_level(L, ab, stats, report, t0, termination, seed, opts.max_motions)
            if names is None and geo.position is not None:
                if with_position is None:
                    with_position = _predicate_phase(
                        task, space, geo, ab, geo.position, eta, stats, check, report, t0, jobs
                    )
                used = with_position
                names = _solve_level(L, used, stats, report, t0, termination, seed, opts.max_motions)
            if names is None and geo.velocity is not None:
                # Then by velocity (LMT §2.5 (2)), where neither sticking nor position certifies.
                if with_velocity is None:
                    with_velocity = _predicate_phase(
                        task, space, geo, ab, geo.velocity, eta, stats, check, report, t0, jobs
                    )
                used = with_velocity
                names = _solve_level(L, used, stats, report, t0, termination, seed, opts.max_motions)
            if names is None and L > 1 and task.speed_min is not None:
                # Then the last motion may end by time, from a vertex (dead reckoning, LMT §2.5 (3)).
                if id(used) not in with_time:
                    with_time[id(used)] = _time_phase(task, space, geo, used, eta, stats, report, t0)
                if with_time[id(used)] is not used:
                    used = with_time[id(used)]
                    names = _solve_level(L, used, stats, report, t0, termination, seed, opts.max_motions)
            if names is None and L > 1 and mids:
                # Then the motions before the last may end by velocity too, on the widest tables.
                names, used = solve_mid(L, used, False)
            if names is None:
                infeasible.append(L)
                continue
            return found(L, names, used, PlanStatus.EXACT_SOLUTION)
        if edr:
            ab_edr = replace(ab, edr=True)
            for L in range(1, opts.max_motions + 1):
                check()
                names = _solve_level(L, ab_edr, stats, report, t0, termination, seed, opts.max_motions)
                if names is not None:
                    return found(L, names, ab_edr, PlanStatus.EDR_SOLUTION)
        stats["total_time"] = time.monotonic() - t0
        note = abstraction_note(space, geo.h_t, geo.h_s, frame.unit)
        kept = f" keeping a margin of {opts.min_margin:g} rad (minMargin) to every command" if opts.min_margin else ""
        return model.PlanResult(
            status=PlanStatus.INFEASIBLE,
            reason=(
                f"no strategy with at most {opts.max_motions} motion(s){kept} within the limits"
                + (", and none that ends in the goal or a recognized failure" if edr else "")
                + f"; {note}"
            ),
            infeasible_motions=tuple(infeasible),
            stats=stats,
            task_hash=hash_given,
        )
    except _Stop as stop:
        stats["total_time"] = time.monotonic() - t0
        # The best answer proved so far: no strategy with the motion counts already excluded.
        proved = f"; proved: no strategy with {_counts_text(infeasible)} motion(s)" if infeasible else ""
        return model.PlanResult(
            status=stop.status,
            reason=stop.reason + proved,
            infeasible_motions=tuple(infeasible),
            stats=stats,
            task_hash=hash_given,
        )


def _counts_text(counts: Sequence[int]) -> str:
    """``1``, ``1..3`` or ``1, 3``: motion counts for messages.

    >>> _counts_text([1]), _counts_text([1, 2, 3]), _counts_text([1, 3])
    ('1', '1..3', '1, 3')
    """
    c = sorted(counts)
    if len(c) > 1 and c == list(range(c[0], c[-1] + 1)):
        return f"{c[0]}..{c[-1]}"
    return ", ".join(map(str, c))
