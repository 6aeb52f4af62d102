"""The planning frame: every task is planned and simulated at one size.

No absolute lengths: the planner's and the simulator's tolerances
(``geometry.SNAP_GRID``, ``geometry.GEOM_TOL``, the resolution floors of
``synthesis.default_resolution``, ``simulate.CONTACT_TOL``, …) are stated for
a task whose workspace's larger side lies in [16, 32).  A task of any other
size is scaled into that range by a power of two — exact in binary floating
point, so the scaled task is exactly similar to the given one — planned or
simulated there, and its strategy is scaled back, again exactly.  A task in
metres and the same task in millimetres are therefore planned as the same
numbers up to the last bit of their decimal input.

The *length unit* of a task is that power of two: ``2**(e - 4)`` for a
workspace whose larger side lies in [2**e, 2**(e+1)).  The reference tasks
(sides 18-20) have unit 1 and are planned exactly as given.  Translations
are not normalized (they are not exact in floating point); validation
bounds coordinates relative to the unit instead
(``taskmodel.Limits.max_coordinate_units``).

Strategy fields that carry lengths (and so scale): every ``Vec2`` and
``ExactPoint`` (subgoal and cell regions, observation areas, witness pieces,
the goal region, position predicates' goals), position predicates'
``ballRadius``, ``assumptions.positionUncertainty`` and
``assumptions.nominalSpeed`` (length per second).  Angles, friction, speed
*fractions*, times (``controlPeriod`` too: the length it stands for is
``controlPeriod`` × ``nominalSpeed``, which scales) and counts do not scale.

>>> from finemotion.core.frame import length_unit
>>> length_unit((-9.0, -4.0, 9.0, 6.0)), length_unit((0.0, 0.0, 1e-4, 1e-4))
(1.0, 3.814697265625e-06)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from fractions import Fraction
from typing import Any, Callable, Optional, Tuple, TypeVar

from .. import model

from .task import Task

#: The larger workspace side of a task in the planning frame lies in
#: [FRAME_SIDE, 2 * FRAME_SIDE).
FRAME_SIDE = 16.0


def length_unit(workspace: Tuple[float, float, float, float]) -> float:
    """The task's length unit: the power of two that brings its workspace's
    larger side into [FRAME_SIDE, 2 FRAME_SIDE).

    Precondition: the sides are finite and not both zero (validation).
    """
    xmin, ymin, xmax, ymax = workspace
    side = max(xmax - xmin, ymax - ymin)
    _, e = math.frexp(side)  # side = m * 2**e with m in [0.5, 1)
    _, f = math.frexp(FRAME_SIDE)
    return math.ldexp(1.0, e - f)


def _pt(p, k: float):
    return (p[0] * k, p[1] * k)


def _ring(ring, k: float):
    return tuple(_pt(p, k) for p in ring)


def scale_task(task: Task, k: float) -> Task:
    """``task`` with every length multiplied by the power of two ``k``."""
    if k == 1.0:
        return task
    return replace(
        task,
        robot=None if task.robot is None else _ring(task.robot, k),
        obstacles=tuple(replace(o, points=_ring(o.points, k)) for o in task.obstacles),
        workspace=(task.workspace[0] * k, task.workspace[1] * k, task.workspace[2] * k, task.workspace[3] * k),
        start=_ring(task.start, k),
        goal=_ring(task.goal, k),
        eps_c=task.eps_c * k,
        tolerances=replace(task.tolerances, geometry=task.tolerances.geometry * k),
    )


def _exact(s: str, k: Fraction) -> str:
    return str(Fraction(s or "0") * k)


T = TypeVar("T")


def _maybe(scale: Callable[..., T], v: Optional[Any], *k: Any) -> Optional[T]:
    """``scale(v, *k)`` for a message field that may be unset (None stays None)."""
    return None if v is None else scale(v, *k)


def _vec(v: model.Vec2, k: float) -> model.Vec2:
    return model.Vec2(float(v.x) * k, float(v.y) * k)


def _exact_point(v: model.ExactPoint, k: Fraction) -> model.ExactPoint:
    return model.ExactPoint(_exact(v.x, k), _exact(v.y, k))


def _polygon(p: model.Polygon, k: float) -> model.Polygon:
    return replace(p, points=tuple(_vec(v, k) for v in p.points))


def _area(a: model.Area, k: float) -> model.Area:
    return replace(a, exterior=_maybe(_polygon, a.exterior, k), holes=tuple(_polygon(h, k) for h in a.holes))


def _region(r: model.Region, k: float, q: Fraction) -> model.Region:
    return replace(
        r,
        intervals=tuple(_segment(s, k, q) for s in r.intervals),
        corners=tuple(_vec(c, k) for c in r.corners),
        areas=tuple(_area(a, k) for a in r.areas),
        exact_corners=tuple(_exact_point(c, q) for c in r.exact_corners),
    )


def _segment(s: model.Segment, k: float, q: Fraction) -> model.Segment:
    return replace(
        s,
        a=_maybe(_vec, s.a, k),
        b=_maybe(_vec, s.b, k),
        exact_a=_maybe(_exact_point, s.exact_a, q),
        exact_b=_maybe(_exact_point, s.exact_b, q),
    )


def _policy_region(p: model.PolicyRegion, k: float, q: Fraction) -> model.PolicyRegion:
    pred = p.predicate
    if pred is not None:
        pred = replace(pred, goal=_maybe(_polygon, pred.goal, k), ball_radius=pred.ball_radius * k)
    witness = p.witness
    if witness is not None:
        witness = replace(
            witness,
            pieces=tuple(replace(w, points=tuple(_exact_point(v, q) for v in w.points)) for w in witness.pieces),
        )
    return replace(p, observation=tuple(_area(a, k) for a in p.observation), predicate=pred, witness=witness)


def _level(lv: model.Level, k: float, q: Fraction) -> model.Level:
    return replace(
        lv,
        subgoal=_maybe(_region, lv.subgoal, k, q),
        cells=tuple(_region(c, k, q) for c in lv.cells),
        policy=tuple(_policy_region(p, k, q) for p in lv.policy),
    )


def scale_strategy(strategy, k: float) -> model.Strategy:
    """``strategy`` (a ``model.Strategy`` or its proto3 JSON) with every length
    multiplied by the power of two ``k``; exact points stay exact."""
    strategy = model.Strategy.coerce(strategy)
    if k == 1.0:
        return strategy
    q = Fraction(k)
    a = strategy.assumptions
    if a is not None:
        a = replace(a, position_uncertainty=a.position_uncertainty * k, nominal_speed=a.nominal_speed * k)
    return replace(
        strategy,
        assumptions=a,
        levels=tuple(_level(lv, k, q) for lv in strategy.levels),
        goal=_maybe(_region, strategy.goal, k, q),
    )


@dataclass(frozen=True)
class Frame:
    """The planning frame of one task: lengths there are ``1 / unit`` times
    the task's.

    >>> f = Frame(0.5)
    >>> f.to_frame(3.0), f.from_frame(6.0)
    (6.0, 3.0)
    """

    unit: float

    @classmethod
    def of(cls, task: Task) -> "Frame":
        return cls(length_unit(task.workspace))

    @property
    def identity(self) -> bool:
        return self.unit == 1.0

    def to_frame(self, length: float) -> float:
        return length / self.unit

    def from_frame(self, length: float) -> float:
        return length * self.unit

    def task_in(self, task: Task) -> Task:
        return scale_task(task, 1.0 / self.unit)

    def strategy_in(self, strategy) -> model.Strategy:
        return scale_strategy(strategy, 1.0 / self.unit)

    def strategy_out(self, strategy) -> model.Strategy:
        return scale_strategy(strategy, self.unit)


def scale_counterexample(cex, k: float) -> model.Counterexample:
    """A counterexample (a ``model.Counterexample`` or its proto3 JSON) with its points scaled by ``k``."""
    cex = model.Counterexample.coerce(cex)
    return replace(
        cex,
        start=_maybe(_vec, cex.start, k),
        observations=tuple(_vec(p, k) for p in cex.observations),
        path=tuple(_vec(p, k) for p in cex.path),
    )
