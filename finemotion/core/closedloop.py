"""Closed-loop Monte-Carlo validation of a strategy (issue: synthesis §5).

Runs a robot-side executor (``finemotion.executor.Executor`` or anything with
its ``start``/``step`` interface, built as ``factory(strategy, nominal_speed=s)``
with the speed the simulation drives at, and passed in so that the core
does not depend on the executor) against the independent damper simulator of
:mod:`finemotion.core.simulate`: random starts in the start region (its corners and
edges included), a fresh error history for every motion (constant at the
cone's edges, switching, random-walk, bang-bang) and sensing error up to
ε_c (:data:`SENSING_MODES`: by default a share of it exactly on the ε_c
circle; ``at-bound`` puts every error on it).

Every run happens in its own *world* (:class:`World`, :func:`sample_world`)
inside the task's tolerances (docs/DESIGN.md §3.2), fixed during the run and
unknown to the executor: the fixture displaced by an offset of length at most
δ (``tolerances.geometry``), which the executor sees as a bias of every
observation on top of the sensing error; each obstacle's friction anywhere
in its ``[mu_min, mu_max]``; each C-surface's friction cone turned by up to
ε_θ (``tolerances.orientation``; the walls themselves stay nominal).  A
share :data:`EXTREME_SHARE` of every parameter lies at its range's ends.
World ``k`` is drawn from its own generator seeded ``(seed, 1, k)``, so the
other random draws, and a task without tolerances, are those of a nominal
simulation.

The simulation runs in the task's frame (:mod:`finemotion.core.frame`), so its
tolerances and time step mean the same at every scale; reported positions
are in the task's units, failure texts in the frame's.

A :class:`finemotion.core.termination.Termination` ends the simulation
early: the report then covers the runs done and says why it stopped.

The motions are integrated by the built-in simulator unless an *engine* is
plugged in (``engine=``, e.g. ``finemotion.mujoco_engine.engine``): a
factory ``engine(task, space, dt=dt, speed=s)`` (task and free space in the
frame, the control step, the nominal speed) of a motion function with the
signature of :func:`~finemotion.core.simulate.simulate_motion` except that it
takes the run's :class:`World` in place of the damper world.  Everything
else (starts, error histories, sensing, worlds, the executor) is the same for
every engine, except that an engine may declare a ``contact_allowance``
(frame units): how far inside a wall its soft contacts may leave a part at
rest, by which the goal test is then looser.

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
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np
import shapely
from shapely.geometry import Point as ShPoint, Polygon

from ..executor import executor_runs
from .. import model
from . import tolerances
from .frame import Frame
from .geometry import GEOM_TOL, FreeSpace, build_free_space
from .simulate import DamperWorld, simulate_motion, standard_histories
from .task import Task
from .termination import Termination

#: The name of the built-in simulator in a report (``SimulationReport.engine``).
BUILTIN_ENGINE = "builtin"
#: Share of observations whose error lies exactly on the ε_c circle.
CIRCLE_SHARE = 0.3
#: Share of runs in which the executor sees every integration step (always,
#: for a motion whose predicate is POSITION: it watches every observation).
STEPWISE_SHARE = 0.05
#: finemotion/core/tolerances.py
GOAL_TOL = tolerances.GOAL_TOL
#: How the sensing error of each observation is drawn (``sensing=``).
SENSING_MODES = {
    "mixed": f"a share {CIRCLE_SHARE} exactly on the ε_c circle, the rest uniform in the disk",
    "at-bound": "every error exactly ε_c long, in a random direction",
    "adversarial": "every error exactly ε_c long, in one direction per run (the placement offset's, if any)",
    "uniform": "uniform in the ε_c disk",
}
DEFAULT_SENSING = "mixed"
#: Share of the runs in which each world parameter lies at an end of its
#: range (the offset on the δ circle, a friction at μmin or μmax, a tilt at ±ε_θ).
EXTREME_SHARE = CIRCLE_SHARE
# World k's generator is seeded (seed, _WORLD_STREAM, k): independent of the
# stream the starts, histories and sensing errors come from.
_WORLD_STREAM = 1


@dataclass(frozen=True)
class World:
    """The actual world of one run, within the task's tolerances.

    ``offset`` displaces the fixture (every observation the executor gets is
    biased by it); ``friction`` is each obstacle's μ (task order);
    ``tilt`` turns each C-surface's friction cone (radians, counter-clockwise;
    ``FreeSpace.surfaces`` order); ``sensing_direction`` (radians) is the
    direction of every sensing error in the ``adversarial`` mode.  Empty
    ``friction`` or ``tilt`` means nominal.  ``speed`` is the factor, within
    the task's [speedMin, 1], at which the part moves (of what the damper
    gives at the nominal speed; docs/DESIGN.md §3.11).
    """

    offset: Tuple[float, float] = (0.0, 0.0)
    friction: Tuple[float, ...] = ()
    tilt: Tuple[float, ...] = ()
    sensing_direction: float = 0.0
    speed: float = 1.0

    def scaled(self, k: float) -> "World":
        return replace(self, offset=(self.offset[0] * k, self.offset[1] * k))

    def describe(self) -> str:
        """The world in words, enough to rebuild it."""
        out = [f"offset ({self.offset[0]:.6g}, {self.offset[1]:.6g})"]
        if self.friction:
            out.append("friction per obstacle [" + ", ".join(f"{m:.6g}" for m in self.friction) + "]")
        if self.tilt:
            out.append("tilt per C-surface [" + ", ".join(f"{t:.6g}" for t in self.tilt) + "] rad")
        out.append(f"sensing direction {self.sensing_direction:.6g} rad")
        if self.speed != 1.0:
            out.append(f"speed factor {self.speed:.6g}")
        return "; ".join(out)


def sample_world(task: Task, n_surfaces: int, rng: np.random.Generator) -> World:
    """A world within ``task``'s tolerances (each parameter at an end of its range with share :data:`EXTREME_SHARE`).

    Examples
    --------
    >>> from finemotion.core.task import Obstacle, Tolerances
    >>> t = Task("t", None, (Obstacle(((0, 0), (1, 0), (1, 1)), 0.3, 0.2, 0.4),), (-2, -2, 2, 2),
    ...          ((0, 1), (1, 1), (1, 2)), ((0, 0), (1, 0), (1, 1)), 0.1, 0.1, 0.3, tolerances=Tolerances(0.05, 0.02))
    >>> w = sample_world(t, 3, np.random.default_rng(0))
    >>> bool(math.hypot(*w.offset) <= 0.05), bool(0.2 <= w.friction[0] <= 0.4), all(abs(a) <= 0.02 for a in w.tilt)
    (True, True, True)
    """
    delta, eps_t = task.tolerances.geometry, task.tolerances.orientation
    a = float(rng.uniform(0.0, 2.0 * math.pi))
    r = delta if rng.random() < EXTREME_SHARE else delta * math.sqrt(rng.random())
    offset = (r * math.cos(a), r * math.sin(a)) if delta > 0 else (0.0, 0.0)
    friction = tuple(_in_range(rng, o.mu_min, o.mu_max) for o in task.obstacles)
    tilt = tuple(_in_range(rng, -eps_t, eps_t) for _ in range(n_surfaces)) if eps_t > 0 else ()
    direction = a if r > 0 else float(rng.uniform(0.0, 2.0 * math.pi))
    # Drawn last and only when declared: a task without a speed error samples the worlds it always did.
    speed = _in_range(rng, task.speed_floor, 1.0) if task.speed_floor < 1.0 else 1.0
    return World(offset, friction, tilt, direction, speed)


def _in_range(rng: np.random.Generator, lo: float, hi: float) -> float:
    if not hi > lo:
        return float(lo)
    if rng.random() < EXTREME_SHARE:
        return float(lo if rng.random() < 0.5 else hi)
    return float(rng.uniform(lo, hi))


@dataclass
class RunFailure:
    start: tuple
    reason: str
    history: str
    positions: List[tuple]
    #: Index of the run (0-based) and the world it ran in.
    run: int = -1
    world: Optional[World] = None


@dataclass
class SimulationReport:
    runs: int
    successes: int
    mean_motions: float
    mean_time: float
    wall_time: float
    failures: List[RunFailure] = field(default_factory=list)
    #: The 99th percentile (nearest rank: the value 99 % of the successful runs
    #: do not exceed) and the largest number of motions and simulated time of
    #: the successful runs; 0 without one.
    p99_motions: int = 0
    max_motions: int = 0
    p99_time: float = 0.0
    max_time: float = 0.0
    #: Runs that ended in a failed region: a failure the strategy recognized and
    #: reported (error detection), counted apart from successes and failures.
    recognized_failures: int = 0
    #: Why the simulation stopped before its last run ("" when it did them all).
    stopped: str = ""
    #: What was sampled: the sensing mode, ε_c, δ, ε_θ, each obstacle's
    #: friction range, and how many distinct worlds the runs used (1: nominal).
    sensing: str = DEFAULT_SENSING
    eps_c: float = 0.0
    geometry: float = 0.0
    orientation: float = 0.0
    friction_ranges: Tuple[Tuple[float, float], ...] = ()
    worlds: int = 1
    #: The engine that integrated the motions, and what it does not model
    #: of the sampled worlds (in words; empty: everything).
    engine: str = BUILTIN_ENGINE
    engine_notes: Tuple[str, ...] = ()

    def scaled(self, k: float) -> "SimulationReport":
        """The same report with its lengths multiplied by ``k``."""

        def pt(p):
            return (p[0] * k, p[1] * k)

        return replace(
            self,
            eps_c=self.eps_c * k,
            geometry=self.geometry * k,
            failures=[
                replace(
                    f,
                    start=pt(f.start),
                    positions=[pt(p) for p in f.positions],
                    world=f.world.scaled(k) if f.world is not None else None,
                )
                for f in self.failures
            ],
        )

    def sampled(self) -> str:
        """What the runs sampled, in words."""
        ranges = ", ".join(f"[{lo:.6g}, {hi:.6g}]" for lo, hi in self.friction_ranges)
        return (
            f"{self.worlds} world(s) within δ {self.geometry:.6g}, ε_θ {self.orientation:.6g} rad, "
            f"friction per obstacle {ranges or 'none'}; sensing {self.sensing} with ε_c {self.eps_c:.6g}"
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
            p99_motions=self.p99_motions,
            max_motions=self.max_motions,
            p99_time=self.p99_time,
            max_time=self.max_time,
            recognized_failures=self.recognized_failures,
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


def nearest_rank(values: Sequence[float], q: float) -> float:
    """The nearest-rank ``q``-quantile: the smallest value that at least a share ``q`` of ``values`` do not exceed.

    It is one of the values (never interpolated), so a percentile of motion
    counts is a count; 0 for no values.

    Examples
    --------
    >>> nearest_rank([1, 2, 2, 2], 0.99), nearest_rank([1, 1, 2], 0.5), nearest_rank([], 0.99)
    (2, 1, 0)
    """
    if not 0.0 < q <= 1.0:
        raise ValueError(f"quantile {q!r} must be in (0, 1]")
    if not values:
        return 0
    ordered = sorted(values)
    return ordered[max(0, math.ceil(q * len(ordered)) - 1)]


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


def _noise(rng: np.random.Generator, eps_c: float, mode: str = DEFAULT_SENSING, direction: float = 0.0) -> np.ndarray:
    """One sensing error of length at most ``eps_c`` (:data:`SENSING_MODES`)."""
    if eps_c <= 0:
        return np.zeros(2)
    if mode == "adversarial":
        return np.array([eps_c * math.cos(direction), eps_c * math.sin(direction)])
    a = rng.uniform(0, 2 * math.pi)
    if mode == "at-bound":
        r = eps_c
    elif mode == "uniform":
        r = eps_c * math.sqrt(rng.random())
    else:
        r = eps_c if rng.random() < CIRCLE_SHARE else eps_c * math.sqrt(rng.random())
    return np.array([r * math.cos(a), r * math.sin(a)])


def surface_obstacles(task: Task, space: FreeSpace) -> List[Tuple[int, ...]]:
    """For each C-surface, the obstacles behind it (whose C-obstacle touches its midpoint).

    The rule :func:`finemotion.core.geometry.build_free_space` gives a
    C-surface its friction by (the largest of theirs), so a sampled world
    gives it the largest of their sampled ones.
    """
    xmin, ymin, xmax, ymax = task.workspace
    near = GEOM_TOL * max(1.0, xmax - xmin, ymax - ymin)
    tree = shapely.STRtree([c.boundary for c in space.c_obstacles])
    out = []
    for s in space.surfaces:
        mid = ShPoint((s.a[0] + s.b[0]) / 2, (s.a[1] + s.b[1]) / 2)
        out.append(tuple(sorted(int(i) for i in tree.query(mid, predicate="dwithin", distance=near))))
    return out


def _world_contact(loop: "_Loop", world: World) -> DamperWorld:
    """The damper world of ``world``: its frictions and tilts on the nominal walls."""
    mu = None
    if world.friction and any(m != o.friction for m, o in zip(world.friction, loop.task.obstacles)):
        mu = [
            max(world.friction[i] for i in obs) if obs else s.friction
            for s, obs in zip(loop.world.space.surfaces, loop.surface_obstacles)
        ]
    tilt = world.tilt if world.tilt and any(world.tilt) else None
    if mu is None and tilt is None:
        return loop.world
    return loop.world.with_contact(mu, tilt)


def _check_world(task: Task, n_surfaces: int, world: World) -> None:
    if world.friction and len(world.friction) != len(task.obstacles):
        raise ValueError(f"world.friction: {len(world.friction)} values for {len(task.obstacles)} obstacles")
    if world.tilt and len(world.tilt) != n_surfaces:
        raise ValueError(f"world.tilt: {len(world.tilt)} values for {n_surfaces} C-surfaces")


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
    sensing: str = DEFAULT_SENSING,
    world: Optional[World] = None,
    progress: Optional[Callable[[int, int], None]] = None,
    engine: Optional[Callable] = None,
) -> SimulationReport:
    """Execute ``strategy`` (a ``model.Strategy`` or its proto3 JSON) ``runs`` times
    in closed loop and report the outcome.

    A run succeeds when the executor says ``done`` and the robot is in the
    goal (within ``GOAL_TOL``); a fault, an escape, a timeout, too many
    motions or a ``done`` outside the goal is a failure.  Once
    ``termination`` holds no further run starts: the report counts the runs
    done and ``stopped`` says why.

    ``sensing`` is one of :data:`SENSING_MODES`.  Every run samples its own
    :class:`World` within the task's tolerances unless ``world`` (task
    units) is given, which then holds for every run (to replay a failure's).
    ``progress(done, total)``, if given, is called after every run.
    ``engine`` (module docstring) integrates the motions in place of the
    built-in simulator.
    """
    if sensing not in SENSING_MODES:
        raise ValueError(f"sensing: {sensing!r} is not one of {', '.join(SENSING_MODES)}")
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
            sensing=sensing,
            world=world.scaled(frame.to_frame(1.0)) if world is not None else None,
            progress=progress,
            engine=engine,
        )
        return report.scaled(frame.unit)
    t_wall = time.monotonic()
    rng = np.random.default_rng(seed)
    space = space or build_free_space(task)
    speed = (strategy.assumptions.nominal_speed if strategy.assumptions is not None else 0.0) or 1.0
    # A POSITION predicate is proved for an executor stepped at least every control period.
    period = (strategy.assumptions.control_period if strategy.assumptions is not None else 0.0) or 0.01
    if any(strategy.uses_predicate(k) for k in WATCHED):
        dt = min(dt, period)
    loop = _Loop(
        task,
        strategy,
        executor_factory,
        DamperWorld(space),
        speed,
        len(strategy.levels) + 1,
        dt,
        rng,
        sensing,
        surface_obstacles(task, space)
        if world is not None or any(o.mu_min != o.mu_max for o in task.obstacles)
        else [],
        engine(task, space, dt=dt, speed=speed) if engine is not None else None,
    )
    if world is not None:
        _check_world(task, len(space.surfaces), world)
    sampled = world is None and task.has_tolerances
    fixed = _world_contact(loop, world) if world is not None else loop.world
    # An engine with soft contacts stops a part a little inside a wall: its allowance.
    goal = Polygon(task.goal).buffer(GOAL_TOL + getattr(loop.motion, "contact_allowance", 0.0))
    starts = sample_starts(Polygon(task.start).intersection(space.region), runs, rng)
    successes, recognized = 0, 0
    motions: List[int] = []
    times: List[float] = []
    failures: List[RunFailure] = []
    stopped = ""
    for k, s in enumerate(starts):
        if termination is not None and termination.should_stop():
            stopped = f"{termination.reason()} after {k} of {len(starts)} runs"
            starts = starts[:k]
            break
        w = world
        if w is None:
            w = sample_world(task, len(space.surfaces), np.random.default_rng((seed, _WORLD_STREAM, k)))
        run = _execute(loop, s, w, _world_contact(loop, w) if sampled else fixed)
        reason = _failure_reason(run, goal)
        if reason == RECOGNIZED:
            recognized += 1
        elif not reason:
            successes += 1
            motions.append(run.motions)
            times.append(run.time)
        elif len(failures) < keep_failures:
            failures.append(RunFailure(tuple(s), reason, ",".join(run.histories), run.positions, k, w))
        else:
            failures.append(RunFailure(tuple(s), reason, "", [], k, w))
        if progress is not None:
            progress(k + 1, len(starts))
    return SimulationReport(
        runs=len(starts),
        successes=successes,
        mean_motions=sum(motions) / successes if successes else 0.0,
        mean_time=sum(times) / successes if successes else 0.0,
        p99_motions=int(nearest_rank(motions, 0.99)),
        max_motions=max(motions, default=0),
        p99_time=float(nearest_rank(times, 0.99)),
        max_time=max(times, default=0.0),
        wall_time=time.monotonic() - t_wall,
        failures=failures,
        recognized_failures=recognized,
        stopped=stopped,
        sensing=sensing,
        eps_c=task.eps_c,
        geometry=task.tolerances.geometry,
        orientation=task.tolerances.orientation,
        friction_ranges=tuple((o.mu_min, o.mu_max) for o in task.obstacles),
        worlds=len(starts) if sampled else 1,
        engine=getattr(loop.motion, "name", "custom") if loop.motion is not None else BUILTIN_ENGINE,
        engine_notes=tuple(getattr(loop.motion, "notes", ())),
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
    sensing: str = DEFAULT_SENSING
    #: :func:`surface_obstacles` (empty when no friction is uncertain).
    surface_obstacles: Sequence[Tuple[int, ...]] = ()
    #: The plugged-in engine's motion function (None: the built-in simulator).
    motion: Optional[Callable] = None
    #: A new executor for each run (:func:`finemotion.executor.executor_runs`).
    new_executor: Callable = field(init=False)

    def __post_init__(self) -> None:
        self.new_executor = executor_runs(self.factory, self.strategy, self.speed)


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
    world: World = field(default_factory=World)
    contact: Optional[DamperWorld] = None
    positions: List[tuple] = field(default_factory=list)
    histories: List[str] = field(default_factory=list)
    motions: int = 0
    time: float = 0.0
    decision: str = ""
    reason: str = ""


def _observe(loop: _Loop, run: _Run, pos) -> tuple:
    """What the executor senses at the true position ``pos``: biased by the placement offset, plus sensing error."""
    w = run.world
    noise = _noise(loop.rng, loop.task.eps_c, loop.sensing, w.sensing_direction)
    return tuple(np.asarray(pos) + np.asarray(w.offset) + noise)


def _observe_velocity(loop: _Loop, vel) -> tuple:
    """The observed velocity for the true velocity ``vel``: with the task's velocity sensing error
    ε_s (a fraction of the nominal speed; docs/DESIGN.md §3.8) every observation is off by at most
    ε_s × the speed, a share exactly on that bound (every one with ``sensing="at-bound"``); exact
    when the task declares none (and then no random number is drawn)."""
    eps_s = loop.task.eps_s or 0.0
    if eps_s <= 0:
        return (float(vel[0]), float(vel[1]))
    mode = "at-bound" if loop.sensing == "at-bound" else "mixed"
    e = _noise(loop.rng, eps_s * loop.speed, mode)
    return (float(vel[0]) + float(e[0]), float(vel[1]) + float(e[1]))


def _execute(loop: _Loop, start, world: Optional[World] = None, contact: Optional[DamperWorld] = None) -> _Run:
    """Run the executor from ``start`` in ``world`` until it is done, faults, or a motion fails."""
    rng = loop.rng
    ex = loop.new_executor()
    run = _Run(
        np.array(start, dtype=float),
        world if world is not None else World(),
        contact if contact is not None else loop.world,
    )
    run.positions.append(tuple(run.p))
    stepwise = rng.random() < STEPWISE_SHARE
    d = None
    try:
        d = ex.start(_observe(loop, run, run.p))
    except Exception as err:  # a fault of the strategy at the start
        run.reason = f"fault at start: {err}"
    if d is not None:
        run.decision = "command"
    else:
        run.decision = "fault" if run.reason else ("failed" if getattr(ex, "failure", "") else "done")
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
    rng, dt = loop.rng, loop.dt
    run.motions += 1
    name, hist = _pick_history(loop.task.eps_v, rng)
    run.histories.append(name)
    pred = _predicate(ex)
    seen: dict = {}
    stop_when = None
    if stepwise or _watches_position(ex):

        def stop_when(t, pos, vel):
            dec = ex.step(_observe(loop, run, pos), _observe_velocity(loop, vel), dt)
            if dec.kind != "continue":
                seen["decision"] = dec
                return True
            return False

    out = (simulate_motion if loop.motion is None else loop.motion)(
        run.contact if loop.motion is None else run.world,
        tuple(run.p),
        math.atan2(d[1], d[0]),
        loop.task.eps_v,
        hist,
        speed=loop.speed * run.world.speed,
        dt=dt,
        # The executor's threshold is a fraction of the nominal speed, not of the slower actual one.
        stop_speed_fraction=pred[0] / run.world.speed,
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
        dec = ex.step(_observe(loop, run, run.p), _observe_velocity(loop, (0.0, 0.0)), dt)
        guard += 1
        if guard > 10_000:
            break
    run.decision = dec.kind
    if dec.kind == "fault":
        run.reason = f"executor fault after motion {run.motions}: {dec.reason}"
    return dec.direction


#: What :func:`_failure_reason` says of a run that ended in a failed region.
RECOGNIZED = "recognized failure"


def _failure_reason(run: _Run, goal) -> str:
    """Why the run failed; empty for a success (``done`` in the goal); RECOGNIZED when a failed region ended it."""
    if not run.reason and run.decision == "failed":
        return RECOGNIZED
    if not run.reason and run.decision == "done":
        if goal.covers(ShPoint(run.p)):
            return ""
        return f"done outside the goal at {tuple(np.round(run.p, 6))}"
    return run.reason or f"ended with {run.decision}"


def _pick_history(eps_v: float, rng: np.random.Generator):
    hs = standard_histories(eps_v, rng, 4)
    name, h = hs[int(rng.integers(len(hs)))]
    return name, h


#: Predicates the executor tests at every step (not only where the part stops).
WATCHED = (model.PredicateKind.POSITION, model.PredicateKind.VELOCITY, model.PredicateKind.TIME)


def _watches_position(ex) -> bool:
    region = getattr(ex, "region", None)
    pred = region.predicate if region is not None else None
    return pred is not None and pred.kind in WATCHED


def _predicate(ex) -> tuple:
    """The running region's stop threshold and settle time (the executor's defaults when absent)."""
    region = ex.region
    pred = region.predicate if region is not None else None
    if pred is None:
        return 0.05, 0.2
    return pred.speed_threshold or 0.05, pred.settle_time or 0.2
