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
the goal region, position predicates' goals), ``assumptions.positionUncertainty``
and ``assumptions.nominalSpeed`` (length per second).  Angles, friction,
speed *fractions*, times and counts do not scale.

>>> from finemotion.core.frame import length_unit
>>> length_unit((-9.0, -4.0, 9.0, 6.0)), length_unit((0.0, 0.0, 1e-4, 1e-4))
(1.0, 3.814697265625e-06)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from fractions import Fraction
from typing import Tuple

from .task import Obstacle, Task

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
        obstacles=tuple(Obstacle(_ring(o.points, k), o.friction) for o in task.obstacles),
        workspace=tuple(v * k for v in task.workspace),
        start=_ring(task.start, k),
        goal=_ring(task.goal, k),
        eps_c=task.eps_c * k,
    )


def _exact(s: str, k: Fraction) -> str:
    return str(Fraction(s) * k)


def _vec(v: dict, k: float) -> dict:
    return {a: float(v.get(a, 0.0)) * k for a in ("x", "y")}


def _exact_point(v: dict, k: Fraction) -> dict:
    return {a: _exact(v.get(a, "0"), k) for a in ("x", "y")}


def _polygon(p: dict, k: float) -> dict:
    return {**p, "points": [_vec(v, k) for v in p.get("points", [])]}


def _area(a: dict, k: float) -> dict:
    out = dict(a)
    if "exterior" in a:
        out["exterior"] = _polygon(a["exterior"], k)
    if "holes" in a:
        out["holes"] = [_polygon(h, k) for h in a["holes"]]
    return out


def _region(r: dict, k: float, q: Fraction) -> dict:
    out = dict(r)
    if "intervals" in r:
        out["intervals"] = [_segment(s, k, q) for s in r["intervals"]]
    if "corners" in r:
        out["corners"] = [_vec(c, k) for c in r["corners"]]
    if "areas" in r:
        out["areas"] = [_area(a, k) for a in r["areas"]]
    if "exactCorners" in r:
        out["exactCorners"] = [_exact_point(c, q) for c in r["exactCorners"]]
    return out


def _segment(s: dict, k: float, q: Fraction) -> dict:
    out = dict(s)
    for name in ("a", "b"):
        if name in s:
            out[name] = _vec(s[name], k)
    for name in ("exactA", "exactB"):
        if name in s:
            out[name] = _exact_point(s[name], q)
    return out


def _policy_region(p: dict, k: float, q: Fraction) -> dict:
    out = dict(p)
    if "observation" in p:
        out["observation"] = [_area(a, k) for a in p["observation"]]
    if "predicate" in p and "goal" in p["predicate"]:
        out["predicate"] = {**p["predicate"], "goal": _polygon(p["predicate"]["goal"], k)}
    if "witness" in p:
        out["witness"] = {**p["witness"], "pieces": [
            {**w, "points": [_exact_point(v, q) for v in w.get("points", [])]}
            for w in p["witness"].get("pieces", [])]}
    return out


def scale_strategy(strategy: dict, k: float) -> dict:
    """A copy of ``strategy`` (proto3 JSON) with every length multiplied by
    the power of two ``k``; exact points stay exact."""
    if k == 1.0:
        return strategy
    q = Fraction(k)
    out = dict(strategy)
    if "assumptions" in strategy:
        a = dict(strategy["assumptions"])
        for name in ("positionUncertainty", "nominalSpeed"):
            if name in a:
                a[name] = float(a[name]) * k
        out["assumptions"] = a
    if "levels" in strategy:
        out["levels"] = [{
            **lv,
            **({"subgoal": _region(lv["subgoal"], k, q)} if "subgoal" in lv else {}),
            **({"cells": [_region(c, k, q) for c in lv["cells"]]} if "cells" in lv else {}),
            **({"policy": [_policy_region(p, k, q) for p in lv["policy"]]} if "policy" in lv else {}),
        } for lv in strategy["levels"]]
    if "goal" in strategy:
        out["goal"] = _region(strategy["goal"], k, q)
    return out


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

    def strategy_in(self, strategy: dict) -> dict:
        return scale_strategy(strategy, 1.0 / self.unit)

    def strategy_out(self, strategy: dict) -> dict:
        return scale_strategy(strategy, self.unit)


def scale_counterexample(cex: dict, k: float) -> dict:
    """A copy of a Counterexample dict (proto3 JSON) with its points scaled by ``k``."""
    out = dict(cex)
    if "start" in cex:
        out["start"] = _vec(cex["start"], k)
    for name in ("observations", "path"):
        if name in cex:
            out[name] = [_vec(p, k) for p in cex[name]]
    return out
