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

A :class:`finemotion.core.termination.Termination` ends the simulation
early: the report then covers the runs done and says why it stopped.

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

from .. import model
from . import tolerances
from .frame import Frame
from .geometry import FreeSpace, build_free_space
from .simulate import DamperWorld, simulate_motion, standard_histories
from .task import Task
from .termination import Termination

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
    #: Why the simulation stopped before its last run ("" when it did them all).
    stopped: str = ""

    def scaled(self, k: float) -> "SimulationReport":
        """The same report with its positions multiplied by ``k``."""

        def pt(p):
            return (p[0] * k, p[1] * k)

        return replace(
            self,
            failures=[replace(f, start=pt(f.start), positions=[pt(p) for p in f.positions]) for f in self.failures],
        )

    @property
    def success_rate(self) -> float:
        return self.successes / self.runs if self.runs else 0.0

    def to_model(self) -> model.SimulationReport:
        """The report as the API's typed model (``SimulateStrategyResponse``)."""
        return model.SimulationReport(
            runs=self.runs,
            successes=self.successes,
            success_rate=self.success_rate,
            mean_motions=self.mean_motions,
            mean_time=self.mean_time,
            wall_seconds=self.wall_time,
            failures=tuple(
                model.SimulatedFailure(
                    start=model.Vec2(float(f.start[0]), float(f.start[1])),
                    reason=f.reason,
                    history=f.history,
                    path=tuple(model.Vec2(float(q[0]), float(q[1])) for q in f.positions),
                )
                for f in self.failures
            ),
        )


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


def simulate_strategy(
    task: Task,
    strategy,
    executor_factory: Callable,
    runs: int,
    *,
    seed: int = 0,
    space: Optional[FreeSpace] = None,
    dt: float = 0.01,
    keep_failures: int = 10,
    termination: Optional[Termination] = None,
) -> SimulationReport:
    """Execute ``strategy`` (a ``model.Strategy`` or its proto3 JSON) ``runs`` times
    in closed loop and report the outcome.

    A run succeeds when the executor says ``done`` and the robot is in the
    goal (within ``GOAL_TOL``); a fault, an escape, a timeout, too many
    motions or a ``done`` outside the goal is a failure.  Once
    ``termination`` holds no further run starts: the report counts the runs
    done and ``stopped`` says why.
    """
    strategy = model.Strategy.coerce(strategy)
    frame = Frame.of(task)
    if not frame.identity:  # simulated in the task's frame (finemotion.core.frame), like the planning
        report = simulate_strategy(
            frame.task_in(task),
            frame.strategy_in(strategy),
            executor_factory,
            runs,
            seed=seed,
            dt=dt,
            keep_failures=keep_failures,
            termination=termination,
        )
        return report.scaled(frame.unit)
    t_wall = time.monotonic()
    rng = np.random.default_rng(seed)
    space = space or build_free_space(task)
    speed = (strategy.assumptions.nominal_speed if strategy.assumptions is not None else 0.0) or 1.0
    loop = _Loop(task, strategy, executor_factory, DamperWorld(space), speed, len(strategy.levels) + 1, dt, rng)
    goal = Polygon(task.goal).buffer(GOAL_TOL)
    starts = sample_starts(Polygon(task.start).intersection(space.region), runs, rng)
    successes, motions_total, time_total = 0, 0, 0.0
    failures: List[RunFailure] = []
    stopped = ""
    for k, s in enumerate(starts):
        if termination is not None and termination.should_stop():
            stopped = f"{termination.reason()} after {k} of {len(starts)} runs"
            starts = starts[:k]
            break
        run = _execute(loop, s)
        reason = _failure_reason(run, goal)
        if not reason:
            successes += 1
            motions_total += run.motions
            time_total += run.time
        elif len(failures) < keep_failures:
            failures.append(RunFailure(tuple(s), reason, ",".join(run.histories), run.positions))
        else:
            failures.append(RunFailure(tuple(s), reason, "", []))
    return SimulationReport(
        runs=len(starts),
        successes=successes,
        mean_motions=motions_total / successes if successes else 0.0,
        mean_time=time_total / successes if successes else 0.0,
        wall_time=time.monotonic() - t_wall,
        failures=failures,
        stopped=stopped,
    )


@dataclass
class _Loop:
    """What every run of one :func:`simulate_strategy` shares (``rng`` is drawn from in run order)."""

    task: Task
    strategy: object  # what the executor factory is given
    factory: Callable
    world: DamperWorld
    speed: float
    max_motions: int
    dt: float
    rng: np.random.Generator


@dataclass
class _Run:
    """One closed-loop execution (:func:`_execute`).

    Maintains: ``p`` is the robot's true position; ``positions`` holds the
    start and then the end of every motion (``positions[-1] == tuple(p)``);
    ``histories`` names one error history per motion (``motions`` of them);
    ``time`` is the motions' total time; ``decision`` is the executor's
    latest decision kind; ``reason`` stays empty until the run fails.
    """

    p: np.ndarray
    positions: List[tuple] = field(default_factory=list)
    histories: List[str] = field(default_factory=list)
    motions: int = 0
    time: float = 0.0
    decision: str = ""
    reason: str = ""


def _execute(loop: _Loop, start) -> _Run:
    """Run the executor from ``start`` until it is done, faults, or a motion fails."""
    rng, eps_c = loop.rng, loop.task.eps_c
    ex = loop.factory(loop.strategy, nominal_speed=loop.speed)
    run = _Run(np.array(start, dtype=float))
    run.positions.append(tuple(run.p))
    stepwise = rng.random() < STEPWISE_SHARE
    d = None
    try:
        d = ex.start(tuple(run.p + _noise(rng, eps_c)))
    except Exception as err:  # a fault of the strategy at the start
        run.reason = f"fault at start: {err}"
    run.decision = "command" if d is not None else ("done" if not run.reason else "fault")
    while run.decision == "command" and not run.reason:
        if run.motions >= loop.max_motions:
            run.reason = "too many motions"
            break
        d = _motion(loop, run, ex, d, stepwise)
    return run


def _motion(loop: _Loop, run: _Run, ex, d, stepwise: bool):
    """One commanded motion along ``d`` and the executor's decision after it; returns its next direction.

    ``stepwise``: the executor sees every integration step and its decision
    may end the motion; otherwise the simulator's stop rule ends it and the
    executor then observes the settled robot.
    """
    rng, eps_c, dt = loop.rng, loop.task.eps_c, loop.dt
    run.motions += 1
    name, hist = _pick_history(loop.task.eps_v, rng)
    run.histories.append(name)
    pred = _predicate(ex)
    seen: dict = {}
    stop_when = None
    if stepwise:

        def stop_when(t, pos, vel):
            dec = ex.step(tuple(np.asarray(pos) + _noise(rng, eps_c)), vel, dt)
            if dec.kind != "continue":
                seen["decision"] = dec
                return True
            return False

    out = simulate_motion(
        loop.world,
        tuple(run.p),
        math.atan2(d[1], d[0]),
        loop.task.eps_v,
        hist,
        speed=loop.speed,
        dt=dt,
        stop_speed_fraction=pred[0],
        settle_time=pred[1],
        stop_when=stop_when,
    )
    run.time += out.time
    run.p = np.array(out.position)
    run.positions.append(tuple(run.p))
    if out.status != "stopped":
        run.reason = f"motion {run.motions} {out.status}"
        return d
    dec = seen.get("decision")
    guard = 0
    while dec is None or dec.kind == "continue":
        dec = ex.step(tuple(run.p + _noise(rng, eps_c)), (0.0, 0.0), dt)
        guard += 1
        if guard > 10_000:
            break
    run.decision = dec.kind
    if dec.kind == "fault":
        run.reason = f"executor fault after motion {run.motions}: {dec.reason}"
    return dec.direction


def _failure_reason(run: _Run, goal) -> str:
    """Why the run failed; empty for a success (``done`` in the goal)."""
    if not run.reason and run.decision == "done":
        if goal.covers(ShPoint(run.p)):
            return ""
        return f"done outside the goal at {tuple(np.round(run.p, 6))}"
    return run.reason or f"ended with {run.decision}"


def _pick_history(eps_v: float, rng: np.random.Generator):
    hs = standard_histories(eps_v, rng, 4)
    name, h = hs[int(rng.integers(len(hs)))]
    return name, h


def _predicate(ex) -> tuple:
    """The running region's stop threshold and settle time (the executor's defaults when absent)."""
    region = ex.region
    pred = region.predicate if region is not None else None
    if pred is None:
        return 0.05, 0.2
    return pred.speed_threshold or 0.05, pred.settle_time or 0.2
