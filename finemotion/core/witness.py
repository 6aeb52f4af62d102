"""Untrusted builder of inductive witnesses for the certificate checker.

For a policy region with command θ this builds the per-direction cell
complex (:mod:`finemotion.core.projection`), marks the cells where stopping is
allowed (those inside the next subgoal), computes the strong backprojection
and keeps the cells reachable from the region's consistent cells, each with
its rank (the position of its component in the condensation: every
successor has a smaller rank).  Coordinates are then made exact: points on a
C-obstacle vertex or edge are snapped onto it in rational arithmetic, so
that the checker's exact tests see the walls the pieces lie on.

A region whose predicate is POSITION (the last motion only) gets its
witness on the complex built with the predicate's absorbing core K
(:func:`finemotion.core.projection.absorbing_core`: the goal polygon eroded
by ε + ρ + one control period's travel, as the checker tests it): the cells
inside K are *absorbing* pieces, where the predicate is sure to fire, with
rank 0 below every other piece (whose ranks are then one more than their
component's), so every motion may flow into them.

Nothing here is trusted: :func:`finemotion.core.certify.check` verifies every piece.
"""

from __future__ import annotations

import math
from dataclasses import replace
from fractions import Fraction as Q
from typing import Dict, List, Optional, Sequence, Set, Tuple

import numpy as np
import shapely
from shapely.geometry import LineString, Point as ShPoint, Polygon
from shapely.ops import unary_union

from .. import model
from . import certify as cert
from . import tolerances
from .geometry import FreeSpace, GEOM_TOL
from .projection import (
    EDGE,
    FACE,
    VERTEX,
    VelocityMark,
    absorbing_core,
    absorbing_radius,
    backproject,
    build_complex,
    point_key,
    reachable,
)
from .task import Task, may_end_speed
from .termination import Termination

#: finemotion/core/tolerances.py
SNAP_TOL = tolerances.WITNESS_SNAP_TOL
#: The executor's control period when a strategy states none (its default).
DEFAULT_CONTROL_PERIOD = 0.01


class Snapper:
    """Maps float points to exact points on the task's exact C-obstacles."""

    def __init__(self, geo: cert.Geometry, extra_polys: Sequence[Sequence[cert.V]] = ()):
        self.geo = geo
        polys = [poly for poly, _ in geo.pieces] + [list(p) for p in extra_polys]
        # The C-obstacles' own vertices come first: a cell's vertex can sit
        # within SNAP_TOL of a vertex of F without being one (a start piece cut
        # by the planner's F, rounded to SNAP_GRID), and snapping onto it would
        # move the corner off the exact walls.
        own = sorted({v for poly, _ in geo.pieces for v in poly})
        self._own_vertices = len(own)
        self.vertices = own + sorted({v for poly in polys for v in poly} - set(own))
        self.edges = [
            (poly[i], poly[(i + 1) % len(poly)]) for poly in polys for i in range(len(poly)) if len(poly) >= 2
        ]
        xmin, ymin, xmax, ymax = geo.box
        self.box_lines = [
            ((xmin, ymin), (xmax, ymin)),
            ((xmax, ymin), (xmax, ymax)),
            ((xmax, ymax), (xmin, ymax)),
            ((xmin, ymax), (xmin, ymin)),
        ]
        self.cache: Dict[Tuple[float, float], cert.V] = {}
        # Float copies, only to find candidates; the snapped point is exact.
        self._vf = np.array([(float(v[0]), float(v[1])) for v in self.vertices], float).reshape(-1, 2)
        self._segs = [(a, b) for a, b in self.edges + self.box_lines]
        ef = np.array([(float(a[0]), float(a[1]), float(b[0]), float(b[1])) for a, b in self._segs], float).reshape(
            -1, 4
        )
        self._ea, self._ed = ef[:, :2], ef[:, 2:] - ef[:, :2]
        self._el2 = np.einsum("ij,ij->i", self._ed, self._ed)

    def with_cells(self, cells) -> "Snapper":
        """A snapper that also snaps onto the given cells' vertices and edges
        (so that pieces meet a start cell's boundary exactly, leaving no sliver)."""
        extra = [g for k, g in cells if k == "area"] + [list(g) for k, g in cells if k == "interval"]
        return Snapper(self.geo, extra) if extra else self

    def __call__(self, p) -> cert.V:
        key = (float(p[0]), float(p[1]))
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        x, y = key
        near = np.flatnonzero((np.abs(self._vf[:, 0] - x) <= SNAP_TOL) & (np.abs(self._vf[:, 1] - y) <= SNAP_TOL))
        if len(near):
            # An own vertex if there is one, else a cell's; the nearest of those.
            group = near[near < self._own_vertices] if (near < self._own_vertices).any() else near
            d2 = (self._vf[group, 0] - x) ** 2 + (self._vf[group, 1] - y) ** 2
            v = self.vertices[int(group[int(np.argmin(d2))])]
            self.cache[key] = v
            return v
        exact = (Q(x), Q(y))
        rx, ry = x - self._ea[:, 0], y - self._ea[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (rx * self._ed[:, 0] + ry * self._ed[:, 1]) / self._el2
            dist = np.abs(rx * self._ed[:, 1] - ry * self._ed[:, 0]) / np.sqrt(self._el2)
        ok = np.flatnonzero((self._el2 > 0) & (u >= -1e-9) & (u <= 1 + 1e-9) & (dist <= SNAP_TOL))
        if len(ok):
            a, b = self._segs[int(ok[0])]
            t = cert.sub(b, a)
            uq = cert.dot(cert.sub(exact, a), t) / cert.dot(t, t)
            exact = cert.add(a, cert.scale(t, uq))
        self.cache[key] = exact
        return exact


class PlaceSnapper:
    """Moves terminal places from the planner's free space onto the task's exact C-surfaces.

    The planner's F is rounded to ``geometry.SNAP_GRID`` while the checker
    works on the exact C-obstacles, so an interval or vertex of F as the
    planner has it can lie up to about 1e-9 off the wall the robot really
    rests on — and the checker then (rightly) finds the motion stopping
    outside the stated subgoal.  Each place is snapped onto the exact wall
    (rationals: on a slanted wall the points are rarely doubles) and the
    result is verified exactly: a corner must be a vertex of F, an interval
    a C-surface.  Anything else is left as it was.  Untrusted like the rest
    of this module: the checker re-derives every fact.
    """

    def __init__(self, task: Task):
        self.geo = cert.Geometry(task)
        self.snap = Snapper(self.geo)
        self._corners: Dict[Tuple[float, float], cert.V] = {}
        self._intervals: Dict[tuple, tuple] = {}
        self._index = cert._BoxIndex([poly for poly, _ in self.geo.pieces])

    def _near(self, pts) -> cert.Geometry:
        """The exact geometry restricted to the C-obstacle pieces whose boxes meet ``pts``'
        box: the same answers from ``wall`` and ``corner`` there (only pieces touching
        the segment or point enter them), much faster on many-edged tasks."""
        return cert.Geometry(self.geo.task, [self.geo.pieces[i] for i in sorted(self._index.near_box(pts))])

    def corner(self, p) -> cert.V:
        """The exact vertex of F at p, or p itself (exactly) when there is none."""
        key = (float(p[0]), float(p[1]))
        if key not in self._corners:
            e = self.snap(key)
            self._corners[key] = e if self._near([e]).corner(e) is not None else cert.qv(key)
        return self._corners[key]

    def interval(self, a, b):
        """("interval", (a, b)) with exact ends on the exact wall, or ("corner", p)
        when it collapses to a point; the given ends (exactly) when neither fits."""
        key = ((float(a[0]), float(a[1])), (float(b[0]), float(b[1])))
        if key not in self._intervals:
            self._intervals[key] = self._interval(*key)
        return self._intervals[key]

    def _interval(self, a, b):
        ea, eb = self.snap(a), self.snap(b)
        if ea == eb:  # a sliver between the rounded and the exact end of a wall
            return "corner", ea
        local = self._near([ea, eb])
        if local.wall(ea, eb) is None and local.wall(eb, ea) is None:
            return "interval", (cert.qv(a), cert.qv(b))
        return "interval", (ea, eb)


def _qs(v: cert.V) -> model.ExactPoint:
    return model.ExactPoint(str(v[0]), str(v[1]))


def _edge_splits(space: FreeSpace, points) -> Dict[int, List[float]]:
    edges = [e for ring in space.rings for e in ring]
    out: Dict[int, List[float]] = {}
    for p in points:
        for k, e in enumerate(edges):
            ax, ay = e.a
            dx, dy = e.b[0] - ax, e.b[1] - ay
            L2 = dx * dx + dy * dy
            u = ((p[0] - ax) * dx + (p[1] - ay) * dy) / L2
            if 1e-12 < u < 1 - 1e-12 and abs((p[0] - ax) * dy - (p[1] - ay) * dx) / math.sqrt(L2) <= GEOM_TOL:
                out.setdefault(k, []).append(u)
    return out


def _outline(polys) -> List[Tuple[float, float]]:
    """Vertices of the union of the state areas: its shadow edges are what matters."""
    if not polys:
        return []
    u = unary_union(polys)
    out = []
    for poly in getattr(u, "geoms", [u]):
        for ring in [poly.exterior, *poly.interiors]:
            out.extend(list(ring.coords)[:-1])
    return out


def _cell_geom(kind: str, g):
    if kind == "corner":
        return ShPoint(float(g[0]), float(g[1]))
    if kind == "interval":
        return LineString([(float(g[0][0]), float(g[0][1])), (float(g[1][0]), float(g[1][1]))])
    return Polygon([(float(x), float(y)) for x, y in g])


def build_witness(
    task: Task,
    space: FreeSpace,
    theta: float,
    states,
    target,
    goal_polygon,
    *,
    eta: float,
    stop_speed_fraction: float,
    snapper: Snapper,
    absorb=None,
    velocity=None,
) -> Optional[model.Witness]:
    """The witness of one policy region, or None if its motion is not provable this way.

    ``states`` and ``target`` are lists of checker cells ("interval", (p, q)),
    ("corner", p), ("area", pts); ``goal_polygon`` (shapely) replaces
    ``target`` on the last level.  ``absorb`` is the absorbing core of the
    region's POSITION predicate (:func:`position_core`), None for STICK;
    ``velocity`` the mark of its VELOCITY predicate (:func:`velocity_mark`).
    """
    geoms = [_cell_geom(k, g) for k, g in states]
    snapper = snapper.with_cells(states)
    tgeoms = [_cell_geom(k, g) for k, g in target]
    points = []
    for k, g in list(states) + list(target):
        if k == "corner":
            points.append((float(g[0]), float(g[1])))
        elif k == "interval":
            points.extend((float(p[0]), float(p[1])) for p in g)
        else:
            points.extend((float(p[0]), float(p[1])) for p in g)
    cx = build_complex(
        space,
        theta,
        task.eps_v,
        goal_polygon,
        eta=eta,
        stop_speed_fraction=stop_speed_fraction,
        splits=_edge_splits(space, points),
        point_sources=_outline([g for (k, _), g in zip(states, geoms) if k == "area"]),
        absorb=absorb,
        velocity=velocity,
    )
    target_geom = (
        goal_polygon.buffer(GEOM_TOL)
        if goal_polygon is not None
        else unary_union([g.buffer(GEOM_TOL) for g in tgeoms])
        if tgeoms
        else Polygon()
    )
    shapely.prepare(target_geom)
    for c in cx.cells:
        c.in_goal = c.kind != FACE and target_geom.covers(c.geom)
    pre = backproject(cx)
    start = set()
    for (kind, _), g in zip(states, geoms):
        hits = cx.locate(g)
        if kind != "area":
            # The complex is built on the planner's F (rounded to SNAP_GRID)
            # while the states lie on the exact walls: also take the 1-D and
            # 0-D cells that lie within SNAP_TOL of the state.
            tube = g.buffer(SNAP_TOL)
            near = cx.tree.query(tube, predicate="intersects")
            hits = sorted(
                {h for h in hits if cx.cells[h].kind != FACE}
                | {int(h) for h in near if cx.cells[h].kind != FACE and tube.covers(cx.cells[h].geom)}
            )
        else:
            # A point on a one-way face boundary moves into the downstream
            # cell, which the graph reaches anyway; the checker verifies it.
            # A wall piece that meets the area only at a vertex of F holds
            # no state but that vertex, whose own cell is a hit.
            vertices = {point_key(cx.cells[h].geom.coords[0]) for h in hits if cx.cells[h].kind == VERTEX}
            hits = [h for h in hits if _holds_states(cx.cells[h], g, vertices)]
        start.update(hits)
    seen = reachable(cx, start)
    if not seen or not all(pre.strong[v] for v in seen):
        return None
    pieces = []
    for v in seen:
        c = cx.cells[v]
        # Absorbing pieces lie below everything (rank 0), the others keep their order above them.
        rank = cx.scc_of[v] if absorb is None and velocity is None else 0 if c.absorbing else cx.scc_of[v] + 1
        if c.kind == FACE:
            ring = list(shapely.orient_polygons(c.geom, exterior_cw=False).exterior.coords)[:-1]
            pts = [snapper(p) for p in ring]
            dedup = [p for i, p in enumerate(pts) if p != pts[i - 1]]
            if len(dedup) < 3 or cert.area2(dedup) <= 0:
                continue  # collapsed by snapping: nothing left to cover
            pieces.append(model.WitnessPiece(rank, tuple(_qs(p) for p in dedup), c.absorbing))
        elif c.kind == EDGE:
            p, q = c.geom.coords
            a, b = snapper(p), snapper(q)
            if a == b:
                continue
            pieces.append(model.WitnessPiece(rank, (_qs(a), _qs(b)), c.absorbing))
        else:
            pieces.append(model.WitnessPiece(rank, (_qs(snapper(c.geom.coords[0])),), c.absorbing))
    return model.Witness(tuple(pieces))


def position_core(task: Task, predicate: model.TerminationPredicate, assumptions: model.ModelAssumptions):
    """The absorbing core of a POSITION predicate on ``task`` (shapely; empty when there is none).

    Its goal polygon eroded by ε + ρ + the travel of one control period
    (``controlPeriod`` × ``nominalSpeed``; 0 or absent: the executor's
    default period and one length unit per second), as the checker tests
    absorbing pieces (:func:`finemotion.core.projection.absorbing_radius`).
    All lengths in the frame ``task`` and the strategy share.
    """
    if predicate.goal is None or len(predicate.goal.points) < 3:
        return Polygon()
    goal = Polygon([(float(v.x), float(v.y)) for v in predicate.goal.points])
    if not goal.is_valid:
        return Polygon()
    travel = (assumptions.control_period or DEFAULT_CONTROL_PERIOD) * (assumptions.nominal_speed or 1.0)
    radius = absorbing_radius(task.sensing_bound, predicate.ball_radius, travel, cert.BALL_SIDES)
    return absorbing_core(goal, radius, box=task.workspace)


def velocity_mark(
    task: Task, predicate: model.TerminationPredicate, assumptions: model.ModelAssumptions, terminal: bool = False
):
    """The :class:`~finemotion.core.projection.VelocityMark` of a VELOCITY predicate on ``task``, with
    the task's ε_s and the travel (acceleration time + control period, at the nominal speed) enlarged
    over what the checker tests (``synthesis.VELOCITY_EPS_REL``), or None without velocity sensing.
    ``terminal``: the predicate ends a motion before the last (its places are terminal places)."""
    if task.eps_s is None:
        return None
    rel = 1e-3
    cp = assumptions.control_period or DEFAULT_CONTROL_PERIOD
    at = assumptions.acceleration_time or task.options.acceleration_time
    travel = (cp + at) * (assumptions.nominal_speed or 1.0) * (1 + rel)
    return VelocityMark(
        predicate.velocity_axis,
        predicate.velocity_min,
        predicate.velocity_max,
        task.eps_s * (1 + rel) + 1e-9,
        travel,
        terminal,
    )


def _holds_states(cell, area, vertices) -> bool:
    """Whether a complex cell that meets a state area holds states of its own."""
    if cell.kind == FACE:
        return cell.geom.intersection(area).area > 1e-12
    if cell.kind == EDGE:
        meet = cell.geom.intersection(area)
        pts = [point_key(tuple(q)) for q in shapely.get_coordinates(meet).tolist()]
        return meet.length > 0 or not pts or not all(q in vertices for q in pts)
    return True


#: The widest cone a witness is built for (the checker's cones are narrower than a half-plane).
MAX_WIDE_CONE = math.pi / 2 - 0.01


class RegionWitnesses:
    """Builds the witness of any commanded region of one strategy, for its cone or a widened one.

    The widening, stop threshold and targets are the ones the checker will
    use (``cert.motion_target``, the strategy's recorded assumptions).
    """

    def __init__(self, task: Task, strategy, space: FreeSpace):
        self.task, self.space = task, space
        self.strategy = model.Strategy.coerce(strategy)
        self.snapper = Snapper(cert.Geometry(task))
        a = self.strategy.assumptions or model.ModelAssumptions()
        self.assumptions = a
        # The widening and stop threshold the checker will use (0, absent: their defaults).
        self.eta = a.cone_widening or cert.DEFAULT_WIDENING
        # A speed error (speedMin) slows every slide: the checker divides by it too.
        self.stop = min(
            1.0,
            may_end_speed(
                a.stop_speed_fraction or task.options.stop_speed_fraction,
                max(a.stop_speed_margin, task.options.stop_speed_margin),
            )
            / task.speed_floor,
        )
        # The checker's own reading of each R^l.
        self.grouped = [cert.level_cells(lv) for lv in self.strategy.levels]

    def build(self, li: int, ri: int, widen: float = 0.0) -> Optional[model.Witness]:
        """The witness of region ``ri`` of level index ``li`` for the velocity cone widened by
        ``widen`` radians (0: the task's cone), or None if its motion is not provable this way."""
        task, levels = self.task, self.strategy.levels
        pol = levels[li].policy[ri]
        target, at_goal = cert.motion_target(levels, li, pol, True)
        goal_polygon = Polygon(task.goal) if at_goal else None
        pred = pol.predicate
        absorb = velocity = None
        if pred is not None:
            if pred.kind is model.PredicateKind.POSITION and goal_polygon is not None:
                absorb = position_core(task, pred, self.assumptions)
            elif pred.kind is model.PredicateKind.VELOCITY:
                # Before the last motion the places it fires are places the motion ends.
                velocity = velocity_mark(task, pred, self.assumptions, terminal=goal_polygon is None)
        grouped = self.grouped[li]
        states = [c for i in pol.consistent_cells if 0 <= i < len(grouped) for c in grouped[i]]
        return build_witness(
            replace(task, eps_v=task.eps_v + widen) if widen else task,
            self.space,
            pol.direction,
            states,
            target,
            goal_polygon,
            eta=self.eta,
            stop_speed_fraction=self.stop,
            snapper=self.snapper,
            absorb=absorb,
            velocity=velocity,
        )

    def build_for_margin(self, li: int, ri: int) -> Optional[model.Witness]:
        """The witness the checker proves the region's motion and margin m with: built for
        the cone widened by m, else (it does not hold there) for the task's cone."""
        m = self.strategy.levels[li].policy[ri].margin
        w = self.build(li, ri, m) if m > 0 and self.task.eps_v + m < MAX_WIDE_CONE else None
        return w if w is not None else self.build(li, ri)


def attach_witnesses(
    task: Task,
    strategy,
    space: FreeSpace,
    *,
    missing_only: bool = False,
    termination: Optional[Termination] = None,
    only: Optional[Set[Tuple[int, int]]] = None,
    for_margins: bool = True,
) -> Tuple[model.Strategy, int]:
    """``strategy`` (a ``model.Strategy`` or its proto3 JSON) with a new witness on
    every commanded policy region, and how many regions got none (they keep what
    they carried).

    With ``missing_only`` a region that carries witness pieces keeps them and
    is not counted.  Once ``termination`` holds no further witness is built
    (the regions left count as getting none).  With ``only`` (level index,
    region index) pairs, just those regions get one.  Each witness is built
    for the cone widened by its region's margin where that holds
    (:meth:`RegionWitnesses.build_for_margin`); without ``for_margins``, for
    the task's cone.
    """
    builder = RegionWitnesses(task, strategy, space)
    strategy = builder.strategy
    failed = 0
    out = []
    for li, lv in enumerate(strategy.levels):
        policy = []
        for ri, pol in enumerate(lv.policy):
            if (
                pol.done
                or pol.failed
                or (pol.predicate is not None and pol.predicate.kind is model.PredicateKind.TIME)
                or (missing_only and pol.witness is not None and pol.witness.pieces)
                or (only is not None and (li, ri) not in only)
            ):
                policy.append(pol)
                continue
            w = None
            if termination is None or not termination.should_stop():
                w = builder.build_for_margin(li, ri) if for_margins else builder.build(li, ri)
            failed += w is None
            policy.append(pol if w is None else replace(pol, witness=w))
        out.append(replace(lv, policy=tuple(policy)))
    return replace(strategy, levels=tuple(out)), failed
