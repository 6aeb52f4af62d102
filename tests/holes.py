"""Helpers of the checker's adversarial regression tests (tests/test_redteam*_findings.py).

Tasks and strategies are written as proto3 JSON dicts; an execution is run
through the robot-side Executor on the independent damper simulator, in the
task's frame as simulate_strategy does.
"""

from __future__ import annotations

import json
import math

from shapely.geometry import Point, Polygon

from finemotion.core.certify import check
from finemotion.core.frame import Frame
from finemotion.core.geometry import build_free_space
from finemotion.core.simulate import DamperWorld, constant, simulate_motion
from finemotion.executor import DEFAULT_SETTLE_TIME, DEFAULT_SPEED_THRESHOLD, Executor
from finemotion.model import TerminationPredicate
from finemotion.taskmodel import parse_task_json


def P(x, y):
    return {"x": x, "y": y}


def poly(pts):
    return {"points": [P(x, y) for x, y in pts]}


def E(x, y):
    return {"x": str(x), "y": str(y)}


def load(task_json: dict):
    return parse_task_json(json.dumps(task_json))[1]


def certified(task, strategy) -> bool:
    return check(task, strategy).certified


def run_once(task, strategy, start, error: float, first_observation=None):
    """One execution through the Executor from ``start`` (task units): exact
    observations (sensing error 0) except ``first_observation`` if given (the
    caller checks it lies within ε_c of ``start``), constant control error
    ``error``.  Runs in the task's frame, like simulate_strategy.  Returns (ok, why)."""
    frame = Frame.of(task)
    ft, fs = frame.task_in(task), frame.strategy_in(strategy)
    k = 1.0 / frame.unit
    world = DamperWorld(build_free_space(ft))
    ex = Executor(fs, nominal_speed=1.0)
    p = (start[0] * k, start[1] * k)
    o = p if first_observation is None else (first_observation[0] * k, first_observation[1] * k)
    d = ex.start(o)
    for _ in range(len(fs.levels) + 1):
        if d is None:
            break
        pred = ex.region.predicate or TerminationPredicate()
        out = simulate_motion(
            world,
            p,
            math.atan2(d[1], d[0]),
            ft.eps_v,
            constant(error),
            speed=1.0,
            dt=0.01,
            stop_speed_fraction=pred.speed_threshold or DEFAULT_SPEED_THRESHOLD,
            settle_time=pred.settle_time or DEFAULT_SETTLE_TIME,
        )
        p = tuple(out.position)
        if out.status != "stopped":
            return False, f"motion {out.status} at {p}"
        dec = ex.step(p, (0.0, 0.0), 0.01)
        while dec.kind == "continue":
            dec = ex.step(p, (0.0, 0.0), 0.01)
        if dec.kind == "done":
            inside = Polygon(ft.goal).buffer(1e-6).covers(Point(p))
            return inside, f"done at {p} (goal: {inside})"
        if dec.kind == "fault":
            return False, dec.reason
        d = dec.direction
    return False, "too many motions"
