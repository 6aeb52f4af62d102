"""Closed-loop Monte-Carlo validation of a strategy (issue: synthesis §5).

Runs a robot-side executor (``finemotion.executor.Executor`` or anything with
its ``start``/``step`` interface, built as ``factory(strategy, nominal_speed=s)``
with the speed the simulation drives at, and passed in so that the core
does not depend on the executor) against the independent damper simulator of
:mod:`finemotion.core.simulate`: random starts in the start region (its corners and
edges included), a fresh error history for every motion (constant at the
cone's edges, switching, random-walk, bang-bang) and sensing error up to
ε_c, a share of it exactly on the ε_c circle.

The simulation runs in the task's frame (:mod:`finemotion.core.frame`), so its
tolerances and time step mean the same at every scale; reported positions
are in the task's units, failure texts in the frame's.

Two ways of ending a motion are exercised: most runs let the simulator apply
the stop rule (the same rule, with the strategy's own threshold and settle
time) and then hand the executor the observations of the settled robot; a
share of runs feeds the executor every integration step and lets *its*
decision end the motion.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable, List, Optional

import numpy as np
import shapely
from shapely.geometry import Point as ShPoint, Polygon

from . import tolerances
from .frame import Frame
from .geometry import FreeSpace, build_free_space
from .simulate import DamperWorld, simulate_motion, standard_histories
from .task import Task

#: Share of observations whose error lies exactly on the ε_c circle.
CIRCLE_SHARE = 0.3
#: Share of runs in which the executor sees every integration step.
STEPWISE_SHARE = 0.05
#: finemotion/core/tolerances.py
GOAL_TOL = tolerances.GOAL_TOL


@dataclass
class RunFailure:
    start: tuple
    reason: str
    history: str
    positions: List[tuple]


@dataclass
class SimulationReport:
    runs: int
    successes: int
    mean_motions: float
    mean_time: float
    wall_time: float
    failures: List[RunFailure] = field(default_factory=list)

    def scaled(self, k: float) -> "SimulationReport":
        """The same report with its positions multiplied by ``k``."""
        def pt(p):
            return (p[0] * k, p[1] * k)
        return replace(self, failures=[replace(f, start=pt(f.start), positions=[pt(p) for p in f.positions])
                                       for f in self.failures])

    @property
    def success_rate(self) -> float:
        return self.successes / self.runs if self.runs else 0.0


def sample_starts(region, n: int, rng: np.random.Generator) -> List[tuple]:
    """Random points of ``region``: its vertices, points on its boundary, interior."""
    pts: List[tuple] = []
    polys = [region] if region.geom_type == "Polygon" else list(getattr(region, "geoms", []))
    for poly in polys:
        if poly.geom_type == "Polygon":
            pts.extend(tuple(c) for c in list(poly.exterior.coords)[:-1])
    boundary = region.boundary
    n_b = max(1, n // 5)
    for t in rng.random(n_b):
        p = boundary.interpolate(float(t), normalized=True)
        pts.append((p.x, p.y))
    xmin, ymin, xmax, ymax = region.bounds
    shapely.prepare(region)
    while len(pts) < n:
        xs = rng.uniform(xmin, xmax, 256)
        ys = rng.uniform(ymin, ymax, 256)
        inside = shapely.covers(region, shapely.points(xs, ys))
        pts.extend((float(x), float(y)) for x, y, ok in zip(xs, ys, inside) if ok)
    rng.shuffle(pts)
    return pts[:n]


def _noise(rng: np.random.Generator, eps_c: float) -> np.ndarray:
    if eps_c <= 0:
        return np.zeros(2)
    a = rng.uniform(0, 2 * math.pi)
    r = eps_c if rng.random() < CIRCLE_SHARE else eps_c * math.sqrt(rng.random())
    return np.array([r * math.cos(a), r * math.sin(a)])


def simulate_strategy(task: Task, strategy: dict, executor_factory: Callable, runs: int, *,
                      seed: int = 0, space: Optional[FreeSpace] = None,
                      dt: float = 0.01, keep_failures: int = 10) -> SimulationReport:
    """Execute ``strategy`` ``runs`` times in closed loop and report the outcome.

    A run succeeds when the executor says ``done`` and the robot is in the
    goal (within ``GOAL_TOL``); a fault, an escape, a timeout, too many
    motions or a ``done`` outside the goal is a failure.
    """
    frame = Frame.of(task)
    if not frame.identity:  # simulated in the task's frame (finemotion.core.frame), like the planning
        report = simulate_strategy(frame.task_in(task), frame.strategy_in(strategy), executor_factory, runs,
                                   seed=seed, dt=dt, keep_failures=keep_failures)
        return report.scaled(frame.unit)
    t_wall = time.monotonic()
    rng = np.random.default_rng(seed)
    space = space or build_free_space(task)
    world = DamperWorld(space)
    goal = Polygon(task.goal).buffer(GOAL_TOL)
    start_region = Polygon(task.start).intersection(space.region)
    starts = sample_starts(start_region, runs, rng)
    assumptions = strategy.get("assumptions", {})
    speed = float(assumptions.get("nominalSpeed", 1.0)) or 1.0
    max_motions = len(strategy.get("levels", [])) + 1
    successes, motions_total, time_total = 0, 0, 0.0
    failures: List[RunFailure] = []
    for run, s in enumerate(starts):
        ex = executor_factory(strategy, nominal_speed=speed)
        p = np.array(s, dtype=float)
        positions = [tuple(p)]
        hist_names = []
        reason = ""
        t_run = 0.0
        n_mot = 0
        stepwise = rng.random() < STEPWISE_SHARE
        try:
            d = ex.start(tuple(p + _noise(rng, task.eps_c)))
        except Exception as err:  # a fault of the strategy at the start
            d, reason = None, f"fault at start: {err}"
        decision_kind = "command" if d is not None else ("done" if not reason else "fault")
        while decision_kind == "command":
            if n_mot >= max_motions:
                reason = "too many motions"
                break
            n_mot += 1
            name, hist = _pick_history(task.eps_v, rng)
            hist_names.append(name)
            theta = math.atan2(d[1], d[0])
            pred = _predicate(ex)
            seen = {}
            stop_when = None
            if stepwise:
                def stop_when(t, pos, vel, _seen=seen):
                    dec = ex.step(tuple(np.asarray(pos) + _noise(rng, task.eps_c)), vel, dt)
                    if dec.kind != "continue":
                        _seen["decision"] = dec
                        return True
                    return False
            out = simulate_motion(world, tuple(p), theta, task.eps_v, hist, speed=speed, dt=dt,
                                  stop_speed_fraction=pred[0], settle_time=pred[1],
                                  stop_when=stop_when)
            t_run += out.time
            p = np.array(out.position)
            positions.append(tuple(p))
            if out.status != "stopped":
                reason = f"motion {n_mot} {out.status}"
                break
            dec = seen.get("decision")
            guard = 0
            while dec is None or dec.kind == "continue":
                dec = ex.step(tuple(p + _noise(rng, task.eps_c)), (0.0, 0.0), dt)
                guard += 1
                if guard > 10_000:
                    break
            decision_kind = dec.kind
            d = dec.direction
            if dec.kind == "fault":
                reason = f"executor fault after motion {n_mot}: {dec.reason}"
        if not reason and decision_kind == "done":
            if goal.covers(ShPoint(p)):
                successes += 1
                motions_total += n_mot
                time_total += t_run
                continue
            reason = f"done outside the goal at {tuple(np.round(p, 6))}"
        if not reason:
            reason = f"ended with {decision_kind}"
        if len(failures) < keep_failures:
            failures.append(RunFailure(tuple(s), reason, ",".join(hist_names), positions))
        else:
            failures.append(RunFailure(tuple(s), reason, "", []))
    return SimulationReport(runs=len(starts), successes=successes,
                            mean_motions=motions_total / successes if successes else 0.0,
                            mean_time=time_total / successes if successes else 0.0,
                            wall_time=time.monotonic() - t_wall, failures=failures)


_HISTORY_CACHE = {}


def _pick_history(eps_v: float, rng: np.random.Generator):
    hs = standard_histories(eps_v, rng, 4)
    name, h = hs[int(rng.integers(len(hs)))]
    return name, h


def _predicate(ex) -> tuple:
    region = getattr(ex, "_region", None) or {}
    pred = region.get("predicate", {})
    return float(pred.get("speedThreshold", 0.05)), float(pred.get("settleTime", 0.2))
