"""Turn a failed certificate check into a concrete failing execution.

:func:`finemotion.core.certify.check` proves obligations with local checks; when a
check fails it asks a ``replay(kind, level, region, point, observation)``
callable for a counterexample, and only a counterexample makes the verdict
REFUTED.  :func:`make_replay` builds that callable: a bounded, deterministic
search for a closed-loop execution of the strategy that really fails in the
independent simulator (:mod:`finemotion.core.simulate`).

An execution is a start point in start ∩ F, one error history per motion
and one observed position per decision (the start, and the end of every
motion).  The search is adversarial in all three:

* **starts**: the given point when it is a start point, else the start
  point nearest to it; then random points of the start region (its
  vertices and boundary included) — first of the obligation's own cells at
  the top level, then of the whole region.  They matter most when the
  point is not a start point or the obligation lies below the top level:
  the obligation then concerns states reached by earlier motions, and only
  an execution from a real start shows that such a state is reachable;
* **sensing**: at every decision the observation is chosen from the disc of
  radius ε_c around the true position so as to reach every distinct
  decision the executor can take there: an observation in no policy region
  (a fault), one in each policy region (computed by intersecting the disc
  with the regions), the given observation (or the point of the disc
  nearest to it) at the obligation's level, and points on the ε_c circle;
* **control**: histories constant at ±ε_v and 0, switching between ±ε_v at
  several periods and in both phases, random walks and bang-bang switching
  (seeded, hence replayable).

Every failure found is re-run from its counterexample alone by
:func:`replay_counterexample` before it is returned.  A failure is what
``simulate_strategy`` counts as one: a fault of the executor (an
observation in no policy region), a motion that escapes the workspace or
never stops, or "done" outside the goal.  Budget: at most ``budget_runs``
motion simulations per call, the confirming re-run included; motions
already simulated in an earlier call of the same replay are reused free.

A counterexample is a ``finemotion.model.Counterexample``
(``finemotion.v1.Counterexample``).  Its ``error_history`` holds the error (radians) each motion starts with, which
is the whole history for a constant one; the exact history of every motion
is also written at the end of ``failure`` as ``histories: h1 h2 …`` with
``h`` one of ``const(e)``, ``switch(a,b/period)``, ``walk(seed/sigma)``,
``bang(seed/dwell)``, so that the execution can be replayed exactly.
Observations are kept strictly inside the ε_c disc (shrunk by :data:`OBS_SHRINK`).
A search stops early, finding nothing, once its termination condition
(:class:`finemotion.core.termination.Termination`) holds.

Pure: no I/O.  The executor class is passed in (``executor_factory``, e.g.
``finemotion.executor.Executor``) so that the core does not import the executor.
"""

from __future__ import annotations

import math
import re
import zlib
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
import shapely
from shapely.geometry import Point as ShPoint, Polygon
from shapely.ops import nearest_points, unary_union

from ..executor import executor_runs
from .. import model
from . import tolerances
from .closedloop import GOAL_TOL, WATCHED, sample_starts
from .frame import Frame, scale_counterexample
from .geometry import FreeSpace, build_free_space
from .simulate import DamperWorld, bang_bang, constant, random_walk, simulate_motion, switching
from .task import Task
from .termination import Termination

#: Integration step of every simulated motion (as in ``simulate_strategy``).
DT = 0.01
#: Observations stay this relative amount inside the ε_c disc; a start point
#: may lie this far outside start ∩ F (finemotion/core/tolerances.py).
OBS_SHRINK = tolerances.REPLAY_OBS_SHRINK
START_TOL = tolerances.REPLAY_START_TOL
#: How far a counterexample's errors may exceed ε_v (relative) or differ
#: from their histories' first values (radians); two commands closer than
#: DIRECTION_TOL (radians) are one (finemotion/core/tolerances.py).
ERROR_TOL_REL = tolerances.REPLAY_ERROR_TOL_REL
ERROR_TOL = tolerances.REPLAY_ERROR_TOL
DIRECTION_TOL = tolerances.REPLAY_DIRECTION_TOL
#: Directions on the ε_c circle tried at every decision.
CIRCLE_DIRECTIONS = 8
#: Most points kept in a counterexample's path.
MAX_PATH_POINTS = 400

Vec = Tuple[float, float]
#: ("const", e) | ("switch", a, b, period) | ("walk", seed, sigma) | ("bang", seed, dwell); a motion
#: ended by a POSITION, VELOCITY or TIME predicate has its sensing appended (:data:`Sense`).
Spec = Tuple
#: ("sense", dx, dy, vx, vy, k): during the motion the executor observes the position off by
#: (dx, dy) and the velocity off by (vx, vy), and the part moves at k times the nominal speed.
Sense = Tuple
#: The sensing of a watched motion whose specification states none.
NO_SENSE: Sense = ("sense", 0.0, 0.0, 0.0, 0.0, 1.0)


# ---------------------------------------------------------------------------
# Error histories as replayable specifications
# ---------------------------------------------------------------------------


def sense_of(spec: Spec) -> Optional[Sense]:
    """The sensing ``spec`` states for a watched motion, or None."""
    return spec[-1] if spec and isinstance(spec[-1], tuple) else None


def base_of(spec: Spec) -> Spec:
    """``spec`` without its sensing: the error history alone."""
    return spec[:-1] if sense_of(spec) is not None else spec


def history_of(spec: Spec, eps_v: float):
    """A fresh error history for ``spec``."""
    spec = base_of(spec)
    kind = spec[0]
    if kind == "const":
        return constant(spec[1])
    if kind == "switch":
        return switching([spec[1], spec[2]], spec[3])
    if kind == "walk":
        return random_walk(int(spec[1]), eps_v, spec[2])
    if kind == "bang":
        return bang_bang(int(spec[1]), eps_v, spec[2])
    raise ValueError(f"unknown history {spec!r}")


def describe(spec: Spec) -> str:
    sense = sense_of(spec)
    if sense is not None:
        return describe(base_of(spec)) + "+sense(" + ",".join(repr(float(v)) for v in sense[1:]) + ")"
    kind = spec[0]
    if kind == "const":
        return f"const({spec[1]!r})"
    if kind == "switch":
        return f"switch({spec[1]!r},{spec[2]!r}/{spec[3]!r})"
    return f"{kind}({int(spec[1])}/{spec[2]!r})"


_SPEC_RE = re.compile(r"^(const|switch|walk|bang)\((.*)\)$")


def parse_spec(text: str) -> Spec:
    text = text.strip()
    if "+sense(" in text:
        head, _, tail = text.partition("+sense(")
        values = tuple(float(v) for v in tail.rstrip(")").split(","))
        if len(values) != 5 or not tail.endswith(")"):
            raise ValueError(f"not a sensing: {tail!r}")
        return parse_spec(head) + (("sense",) + values,)
    m = _SPEC_RE.match(text)
    if not m:
        raise ValueError(f"not a history: {text!r}")
    kind, body = m.groups()
    if kind == "const":
        return ("const", float(body))
    head, tail = body.split("/")
    if kind == "switch":
        a, b = head.split(",")
        return ("switch", float(a), float(b), float(tail))
    return (kind, int(head), float(tail))


def sense_family(task: Task, speed: float, rng: np.random.Generator, stage: int) -> List[Sense]:
    """Sensings tried for one watched motion: stage 0 the position off toward the ε_c circle's
    8 points (and exact), the velocity off along the axes, the slowest speed; 1 adds their
    combinations; 2 one random sensing."""
    r = task.sensing_bound * OBS_SHRINK
    rv = (task.eps_s or 0.0) * speed * OBS_SHRINK
    slow = [task.speed_floor] if task.speed_floor < 1.0 else []
    ring = [
        (r * math.cos(a), r * math.sin(a)) for a in np.arange(CIRCLE_DIRECTIONS) * (2 * math.pi / CIRCLE_DIRECTIONS)
    ]
    axes = [(rv, 0.0), (-rv, 0.0), (0.0, rv), (0.0, -rv)] if rv > 0 else []
    out: List[Sense] = [NO_SENSE]
    out += [("sense", dx, dy, 0.0, 0.0, 1.0) for dx, dy in ring]
    out += [("sense", 0.0, 0.0, vx, vy, 1.0) for vx, vy in axes]
    out += [("sense", 0.0, 0.0, 0.0, 0.0, k) for k in slow]
    if stage >= 1:
        out += [("sense", dx, dy, vx, vy, k) for dx, dy in ring for vx, vy in axes[:2] for k in [1.0] + slow]
        out += [("sense", dx, dy, 0.0, 0.0, k) for dx, dy in ring for k in slow]
    if stage >= 2:
        a, b = rng.uniform(0, 2 * math.pi, 2)
        ra, rb = r * math.sqrt(rng.uniform()), rv * math.sqrt(rng.uniform())
        k = float(rng.uniform(task.speed_floor, 1.0))
        out = [("sense", ra * math.cos(a), ra * math.sin(a), rb * math.cos(b), rb * math.sin(b), k)]
    return out


def legitimate_sense(sense: Sense, task: Task, speed: float) -> bool:
    """Is ``sense`` one an admissible world may show: within ε_c, the velocity sensing error, and
    the speed range (each with the replay's relative slack)?"""
    _, dx, dy, vx, vy, k = sense
    slack = 1 + ERROR_TOL_REL
    return (
        all(math.isfinite(v) for v in sense[1:])
        and math.hypot(dx, dy) <= task.sensing_bound * slack
        and math.hypot(vx, vy) <= (task.eps_s or 0.0) * speed * slack
        and task.speed_floor / slack <= k <= 1.0
    )


def first_value(spec: Spec, eps_v: float) -> float:
    return float(np.clip(float(history_of(spec, eps_v)(0.0)), -abs(eps_v), abs(eps_v)))


def history_family(eps_v: float, rng: np.random.Generator, stage: int) -> List[Spec]:
    """Histories tried for one motion: stage 0 constants, 1 adds switching, 2 adds random ones."""
    e = abs(float(eps_v))
    out: List[Spec] = [("const", e), ("const", -e), ("const", 0.0)]
    if stage >= 1:
        out += [("const", e / 2), ("const", -e / 2)]
        for period in (0.1, 0.5, 2.0, 0.25, 1.0):
            out += [("switch", e, -e, period), ("switch", -e, e, period)]
    if stage >= 2:
        for i in range(8):
            seed = int(rng.integers(2**31))
            if i % 2 == 0:
                out.append(("walk", seed, e * float(rng.uniform(0.5, 4.0))))
            else:
                out.append(("bang", seed, float(np.exp(rng.uniform(math.log(0.03), math.log(1.0))))))
    return out


# ---------------------------------------------------------------------------
# The execution model shared by the search and the replay
# ---------------------------------------------------------------------------


class _Exhausted(Exception):
    pass


@dataclass(frozen=True)
class _Decision:
    kind: str  # "command", "done" or "fault"
    theta: float = 0.0
    threshold: float = 0.05
    settle: float = 0.2
    reason: str = ""
    #: The region's ``skipLevels``: its motion ends k levels further down (docs/DESIGN.md §3.9).
    skip: int = 0
    #: Its predicate is tested at every step (:data:`WATCHED`): the motion runs with the executor.
    watched: bool = False

    @property
    def key(self):
        return (
            (self.kind, self.theta, self.threshold, self.settle, self.skip, self.watched)
            if self.kind == "command"
            else (self.kind,)
        )


class _Context:
    """Task, strategy and simulator state shared by one search or replay."""

    def __init__(self, task: Task, strategy: model.Strategy, space: Optional[FreeSpace], executor_factory: Callable):
        self.task = task
        self.strategy = strategy
        self.factory = executor_factory
        self.space = space or build_free_space(task)
        self.world = DamperWorld(self.space)
        self.levels = strategy.levels
        self.goal = Polygon(task.goal).buffer(GOAL_TOL)
        shapely.prepare(self.goal)
        self.start_region = Polygon(task.start).intersection(self.space.region)
        a = strategy.assumptions or model.ModelAssumptions()
        self.speed = a.nominal_speed or 1.0
        self.default_pred = (
            a.stop_speed_fraction or task.options.stop_speed_fraction,
            a.settle_time or task.options.settle_time,
        )
        self.max_motions = len(self.levels) + 1
        self.sims = 0
        #: Ends the current search when it holds (None: only the budget does).
        self.termination: Optional[Termination] = None
        self._motions: Dict[tuple, object] = {}
        self._regions: Dict[int, tuple] = {}
        self._new_executor = executor_runs(executor_factory, strategy, self.speed)
        # Watched predicates are tested once per control period: their motions are stepped no slower.
        self.dt = min(DT, a.control_period) if a.control_period and a.control_period > 0 else DT

    # -- the executor, as a function of the observations ------------------------

    def decide(self, observations: Sequence[Vec]) -> _Decision:
        """The executor's decision after ``observations`` (start, then one per ended motion)."""
        return self.executor_at(observations)[1]

    def executor_at(self, observations: Sequence[Vec]):
        """``(executor, decision)`` after ``observations``: the executor as it starts the
        decision's motion (None after a fault at the start).

        Premise (the executor's): what it decides once a motion has ended depends
        on the observation at its end, not on how the motion ended (its predicate
        or the stick rule it is ORed with).
        """
        ex = self._new_executor()
        try:
            d = ex.start(tuple(observations[0]))
        except Exception as err:  # noqa: BLE001 - any refusal of the start observation is a fault
            return None, _Decision("fault", reason=f"fault at start: {err}")
        dec = self._as_decision(ex, "command" if d is not None else "done", d, "")
        for obs in observations[1:]:
            if dec.kind != "command":
                break
            step = ex.step(tuple(obs), (0.0, 0.0), self.dt)
            guard = 0
            while step.kind == "continue" and guard < 100_000:
                step = ex.step(tuple(obs), (0.0, 0.0), self.dt)
                guard += 1
            dec = self._as_decision(ex, step.kind, step.direction, step.reason)
        return ex, dec

    def _as_decision(self, ex, kind, direction, reason) -> _Decision:
        if kind != "command":
            return _Decision(kind if kind in ("done", "fault") else "fault", reason=reason or kind)
        region = ex.region
        pred = region.predicate if region is not None else None
        thr = pred.speed_threshold if pred is not None and pred.speed_threshold else self.default_pred[0]
        settle = pred.settle_time if pred is not None and pred.settle_time else self.default_pred[1]
        skip = region.skip_levels if region is not None else 0
        watched = pred is not None and pred.kind in WATCHED
        return _Decision("command", math.atan2(direction[1], direction[0]), thr, settle, skip=skip, watched=watched)

    # -- motions ----------------------------------------------------------------

    def motion(self, p: Vec, dec: _Decision, spec: Spec, budget: Optional[int], observations: Sequence[Vec] = ()):
        """The motion of command ``dec`` from ``p`` under ``spec``; a watched one (``dec.watched``)
        runs with the executor as it is after ``observations`` (the ones ``dec`` was made after),
        stepped at every integration step with the observations ``spec``'s sensing gives."""
        sense = (sense_of(spec) or NO_SENSE) if dec.watched else None
        key = (p, dec.theta, dec.threshold, dec.settle, spec, tuple(observations) if dec.watched else ())
        hit = self._motions.get(key)
        if hit is not None:
            return hit
        if budget is not None and (self.sims >= budget or self.stopped()):
            raise _Exhausted()
        self.sims += 1
        k, stop_when = 1.0, None
        if sense is not None:
            _, dx, dy, vx, vy, k = sense
            ex, _ = self.executor_at(observations)

            def stop_when(t, pos, vel):
                step = ex.step(
                    (float(pos[0]) + dx, float(pos[1]) + dy), (float(vel[0]) + vx, float(vel[1]) + vy), self.dt
                )
                return step.kind != "continue"

        out = simulate_motion(
            self.world,
            p,
            dec.theta,
            self.task.eps_v,
            history_of(spec, self.task.eps_v),
            speed=self.speed * k,
            dt=self.dt if sense is not None else DT,
            # The executor's threshold is a fraction of the nominal speed, not of the slower actual one.
            stop_speed_fraction=dec.threshold / k,
            settle_time=dec.settle,
            stop_when=stop_when,
        )
        self._motions[key] = out
        return out

    def observed_end(self, q: Vec, dec: _Decision, spec: Spec) -> Optional[Vec]:
        """What the executor observed where a watched motion ended (None: not a watched motion)."""
        if not dec.watched:
            return None
        _, dx, dy, _, _, _ = sense_of(spec) or NO_SENSE
        return (q[0] + dx, q[1] + dy)

    def stopped(self) -> bool:
        return self.termination is not None and self.termination.should_stop()

    def in_goal(self, p: Vec) -> bool:
        return bool(self.goal.covers(ShPoint(p)))

    def is_start(self, p: Vec, *, tol: float = START_TOL) -> bool:
        """Is ``p`` within ``tol`` (frame units) of start ∩ F?"""
        return bool(self.start_region.distance(ShPoint(p)) <= tol)

    # -- observation candidates ---------------------------------------------------

    def _level_regions(self, li: int):
        if li not in self._regions:
            regions: List[Any] = []
            done_before: List[Any] = []
            for k, pol in enumerate(self.levels[li].policy):
                polys = []
                for a in pol.observation:
                    ext = a.exterior.coords if a.exterior is not None else ()
                    if len(ext) >= 3:
                        polys.append(Polygon(ext, [h.coords for h in a.holes]).buffer(0))
                geom = unary_union(polys) if polys else Polygon()
                # The executor takes the first region that holds the observation.
                eff = geom.difference(unary_union(done_before)) if done_before else geom
                done_before.append(geom)
                regions.append((k, eff))
            union = unary_union([g for _, g in regions]) if regions else Polygon()
            for _, g in regions:
                shapely.prepare(g)
            self._regions[li] = (regions, union)
        return self._regions[li]

    def predicted_region(self, q: Vec, li: int) -> int:
        """The policy region of level index ``li`` holding ``q`` (-1: none), by shapely.

        Only used to skip observations the executor would treat alike; the
        decision itself always comes from the executor.
        """
        if li >= len(self.levels):
            return -2
        regions, _ = self._level_regions(li)
        pt = ShPoint(q)
        for k, geom in regions:
            if not geom.is_empty and geom.covers(pt):
                return k
        return -1

    def observation_candidates(self, p: Vec, li: int, hint: Optional[Vec]) -> List[Vec]:
        """Observations of the true position ``p`` (all within ε_c) reaching every distinct decision."""
        eps = float(self.task.sensing_bound)
        out: List[Vec] = []
        if hint is not None:
            out.append(_toward(p, hint, eps * OBS_SHRINK))
        out.append(p)
        if eps <= 0 or li >= len(self.levels):
            return out
        r = eps * OBS_SHRINK
        disc = ShPoint(p).buffer(r, quad_segs=8)  # inscribed polygon: inside the disc
        regions, union = self._level_regions(li)
        gap = disc.difference(union)
        out.extend(_representatives(gap))
        for _, geom in regions:
            if geom.is_empty or not geom.intersects(disc):
                continue
            out.extend(_representatives(disc.intersection(geom)))
        for j in range(CIRCLE_DIRECTIONS):
            a = 2 * math.pi * (j + 0.5) / CIRCLE_DIRECTIONS
            out.append((p[0] + r * math.cos(a), p[1] + r * math.sin(a)))
        return [q for q in out if math.hypot(q[0] - p[0], q[1] - p[1]) <= eps]


def _toward(p: Vec, q: Vec, r: float) -> Vec:
    d = math.hypot(q[0] - p[0], q[1] - p[1])
    if d <= r:
        return (float(q[0]), float(q[1]))
    return (p[0] + (q[0] - p[0]) * r / d, p[1] + (q[1] - p[1]) * r / d)


def _representatives(geom, most: int = 3) -> List[Vec]:
    if geom is None or geom.is_empty:
        return []
    parts = [g for g in getattr(geom, "geoms", [geom]) if not g.is_empty]
    parts.sort(key=lambda g: -g.area)
    out = []
    for g in parts[:most]:
        q = g.point_on_surface() if g.area > 0 else g.representative_point()
        out.append((float(q.x), float(q.y)))
    return out


# ---------------------------------------------------------------------------
# Running one fixed execution
# ---------------------------------------------------------------------------


def _run(ctx: _Context, start: Vec, observations: Sequence[Vec], specs: Sequence[Spec]):
    """Run exactly this execution; returns (failure reason or None, path, observations used)."""
    obs = [(float(o[0]), float(o[1])) for o in observations]
    p = (float(start[0]), float(start[1]))
    path = [p]
    used = [obs[0] if obs else p]
    dec = ctx.decide(used)
    n = 0
    while dec.kind == "command":
        if n >= ctx.max_motions or n >= len(specs):
            return ("too many motions" if n >= ctx.max_motions else "incomplete"), path, used
        out = ctx.motion(p, dec, specs[n], None, used)
        n += 1
        path.extend((float(x), float(y)) for x, y in out.path[1:])
        p = (float(out.position[0]), float(out.position[1]))
        if out.status != "stopped":
            return f"motion {n} {out.status} at {_fmt(p)}", path, used
        # A watched motion ended where the executor observed it (its sensing's offset).
        seen = ctx.observed_end(p, dec, specs[n - 1])
        used.append(seen if seen is not None else obs[n] if n < len(obs) else p)
        dec = ctx.decide(used)
    if dec.kind == "fault":
        return f"executor fault after {n} motion(s): {dec.reason}", path, used
    if not ctx.in_goal(p):
        return f"done outside the goal at {_fmt(p)} after {n} motion(s)", path, used
    return None, path, used


def _fmt(p: Vec) -> str:
    return f"({p[0]:.6g}, {p[1]:.6g})"


def _v2(p: Vec) -> model.Vec2:
    return model.Vec2(float(p[0]), float(p[1]))


def _counterexample(
    ctx: _Context, start: Vec, observations: Sequence[Vec], specs: Sequence[Spec], reason: str, path: Sequence[Vec]
) -> model.Counterexample:
    if len(path) > MAX_PATH_POINTS:
        stride = math.ceil(len(path) / MAX_PATH_POINTS)
        path = list(path[::stride]) + [path[-1]]
    eps_v = ctx.task.eps_v
    return model.Counterexample(
        start=_v2(start),
        error_history=tuple(first_value(s, eps_v) for s in specs),
        observations=tuple(_v2(o) for o in observations),
        failure=f"{reason}; histories: " + " ".join(describe(s) for s in specs),
        path=tuple(_v2(p) for p in path),
    )


def replay_counterexample(
    task: Task, strategy, cex, executor_factory: Callable, *, space: Optional[FreeSpace] = None
) -> bool:
    """Re-run exactly the execution ``cex`` describes; True if it fails.

    ``strategy`` and ``cex`` are the model's (or their proto3 JSON).  The
    execution must be legitimate: the start in start ∩ F, every observation
    within ε_c of the true position, every error within ±ε_v.  A
    counterexample that is not (or that does not fail) gives False.
    """
    if not cex:
        return False
    cex = model.Counterexample.coerce(cex)
    if cex.start is None:
        return False
    frame = Frame.of(task)
    if not frame.identity:  # replayed in the task's frame (finemotion.core.frame), like the planning
        return replay_counterexample(
            frame.task_in(task),
            frame.strategy_in(strategy),
            scale_counterexample(cex, 1.0 / frame.unit),
            executor_factory,
        )
    ctx = _Context(task, model.Strategy.coerce(strategy), space, executor_factory)
    start = cex.start.xy
    if not ctx.is_start(start):
        return False
    errors = list(cex.error_history)
    specs = _histories_of(cex, errors)
    if not _legitimate_histories(specs, errors, task.eps_v):
        return False
    senses = [sense_of(sp) for sp in specs]
    if not all(sense is None or legitimate_sense(sense, task, ctx.speed) for sense in senses):
        return False
    observations = [o.xy for o in cex.observations]
    reason, path, used = _run(ctx, start, observations, specs)
    if reason in (None, "incomplete"):
        return False
    # Every observation must have been a possible one.
    positions = _decision_positions(ctx, start, used, specs)
    if positions is None:
        return False
    return all(math.hypot(o[0] - q[0], o[1] - q[1]) <= task.sensing_bound for o, q in zip(used, positions))


def _histories_of(cex: model.Counterexample, errors: Sequence[float]) -> List[Spec]:
    """The history of every motion: from ``failure``'s ``histories:`` list, else constant ``errors``."""
    m = re.search(r"histories:((?: \S+)*)\s*$", cex.failure)
    if m and m.group(1).strip():
        return [parse_spec(s) for s in m.group(1).split()]
    return [("const", e) for e in errors]


def _legitimate_histories(
    specs: Sequence[Spec],
    errors: Sequence[float],
    eps_v: float,
    *,
    tol: float = ERROR_TOL,
    tol_rel: float = ERROR_TOL_REL,
) -> bool:
    """Do the histories stay within ±ε_v (``tol_rel`` relative) and start at ``errors`` (``tol`` radians)?

    ``errors`` is empty or has one error per history.
    """
    if len(errors) not in (0, len(specs)):
        return False
    eps_v = abs(float(eps_v))
    padded: Sequence[Optional[float]] = errors or [None] * len(specs)
    for s, e in zip((base_of(sp) for sp in specs), padded):
        if s[0] in ("const", "switch") and any(
            abs(v) > eps_v * (1 + tol_rel) for v in s[1 : 3 if s[0] == "switch" else 2]
        ):
            return False
        if e is not None and abs(first_value(s, eps_v) - e) > tol:
            return False
    return True


def _decision_positions(ctx: _Context, start: Vec, used: Sequence[Vec], specs: Sequence[Spec]):
    """True positions at each decision of the execution (re-derived from the cached motions)."""
    p = (float(start[0]), float(start[1]))
    out = [p]
    for n in range(1, len(used)):
        dec = ctx.decide(used[:n])
        if dec.kind != "command":
            return None
        o = ctx.motion(p, dec, specs[n - 1], None, used[:n])
        p = (float(o.position[0]), float(o.position[1]))
        out.append(p)
    return out


# ---------------------------------------------------------------------------
# The search
# ---------------------------------------------------------------------------


def make_replay(
    task: Task,
    strategy,
    space: Optional[FreeSpace] = None,
    *,
    executor_factory: Callable,
    seed: int = 0,
    budget_runs: int = 400,
    termination: Optional[Termination] = None,
) -> Callable:
    """A ``replay(kind, level, region, point, observation)`` for :func:`finemotion.core.certify.check`.

    ``strategy`` is a ``model.Strategy`` (or its proto3 JSON).  ``point`` (a
    state the failed check points at; may be None) and ``observation`` (an
    observation of it, or None) guide the search; ``level`` and ``region``
    say which policy region's motion to try first.  Each call simulates at
    most ``budget_runs`` motions and returns the first failing execution as
    a ``model.Counterexample``, or None; none either once ``termination``
    holds.  The simulator is set up at the first call (most checks need none).

    A motion ended by a POSITION, VELOCITY or TIME predicate runs with the
    executor stepped at every integration step, under a sensing the search
    chooses (:func:`sense_family`: constant offsets of the observed position
    and velocity within their bounds, and the speed factor within the declared
    range); the observation where it ends is the one the executor made there.
    """
    strategy = model.Strategy.coerce(strategy)
    frame = Frame.of(task)
    if not frame.identity:  # searched in the task's frame (finemotion.core.frame), like the planning
        inner = make_replay(
            frame.task_in(task),
            frame.strategy_in(strategy),
            executor_factory=executor_factory,
            seed=seed,
            budget_runs=budget_runs,
            termination=termination,
        )

        def in_frame(p):
            v = _vec(p)
            return None if v is None else (frame.to_frame(v[0]), frame.to_frame(v[1]))

        def replay_scaled(kind, level, region, point, observation) -> Optional[model.Counterexample]:
            cex = inner(kind, level, region, in_frame(point), in_frame(observation))
            return None if cex is None else scale_counterexample(cex, frame.unit)

        return replay_scaled
    made: List[_Context] = []

    def replay(kind, level, region, point, observation) -> Optional[model.Counterexample]:
        if termination is not None and termination.should_stop():
            return None
        if not made:
            made.append(_Context(task, strategy, space, executor_factory))
        ctx = made[0]
        if not ctx.levels or ctx.start_region.is_empty:
            return None
        ctx.sims = 0  # the budget counts this call's new simulations (earlier ones are cached)
        ctx.termination = termination
        salt = zlib.crc32(f"{kind}/{int(level)}/{int(region)}".encode())
        rng = np.random.default_rng([int(seed), salt])
        return _search(ctx, kind, int(level), int(region), _vec(point), _vec(observation), rng, budget_runs)

    return replay


def _vec(p) -> Optional[Vec]:
    if p is None:
        return None
    if isinstance(p, model.Vec2):
        return p.xy
    if isinstance(p, dict):
        return (float(p.get("x", 0.0)), float(p.get("y", 0.0)))
    return (float(p[0]), float(p[1]))


def _search(
    ctx: _Context,
    kind,
    level: int,
    region: int,
    point: Optional[Vec],
    hint: Optional[Vec],
    rng: np.random.Generator,
    budget: int,
) -> Optional[model.Counterexample]:
    """One replay call's search: its target, its starts, then the staged executions."""
    target_li, target_theta = _target(ctx, level, region)
    primary, others = _search_starts(ctx, point, target_li, region, rng)
    return _Search(ctx, rng, budget, target_li, target_theta, hint).run(primary, others)


def _target(ctx: _Context, level: int, region: int) -> Tuple[Optional[int], Optional[float]]:
    """The level index of the obligation's level and its region's command (None: none or done)."""
    levels = ctx.levels
    numbers = [lv.level or len(levels) - i for i, lv in enumerate(levels)]
    target_li = numbers.index(level) if level in numbers else None
    target_theta = None
    if target_li is not None and 0 <= region < len(levels[target_li].policy):
        pol = levels[target_li].policy[region]
        if not pol.done and not pol.failed:
            target_theta = pol.direction
    return target_li, target_theta


def _search_starts(
    ctx: _Context, point: Optional[Vec], target_li: Optional[int], region: int, rng: np.random.Generator
) -> Tuple[List[Vec], List[Vec]]:
    """The starts of a search: ``(primary, others)``.

    ``primary`` is the given point, or the start point nearest to it.
    ``others`` are random starts: the obligation's own top-level cells
    first (the states its motion is claimed for), then the whole start
    region.  They are needed when the point is no start point or the
    obligation lies below the top level (it concerns reachable states);
    otherwise they only run once the given point is exhausted.
    """
    primary: List[Vec] = []
    if point is not None:
        if ctx.is_start(point):
            primary.append(point)
        else:
            near = nearest_points(ctx.start_region, ShPoint(point))[0]
            primary.append((float(near.x), float(near.y)))
    others: List[Vec] = []
    own = _own_start_area(ctx, target_li, region)
    if own is not None and not own.is_empty and own.area > 0:
        others.extend(sample_starts(own, 12, rng))
    others.extend(sample_starts(ctx.start_region, 24, rng))
    return primary, others


class _Search:
    """The executions one search tries, depth first over decisions and histories.

    Maintains: ``found`` holds only counterexamples confirmed by an
    independent re-run (:func:`replay_counterexample`); ``ctx.sims`` counts
    this call's motion simulations, confirmations included, and never
    exceeds ``budget``: a simulation past a stage's cap (or once
    ``ctx.termination`` holds), or a confirmation past the budget, raises
    :class:`_Exhausted`, which ends that stage's attempt.
    """

    def __init__(
        self,
        ctx: _Context,
        rng: np.random.Generator,
        budget: int,
        target_li: Optional[int],
        target_theta: Optional[float],
        hint: Optional[Vec],
    ):
        self.ctx = ctx
        self.rng = rng
        self.budget = budget
        self.target_li = target_li
        self.target_theta = target_theta
        self.hint = hint
        # The hint observes a state at the obligation's level.
        self.hint_li = target_li if hint is not None else None
        self.found: List[model.Counterexample] = []

    def run(self, primary: List[Vec], others: List[Vec]) -> Optional[model.Counterexample]:
        """Stages 0 (constant histories) and 1 (with switching) from the given
        point, stage 0 from the random starts, then random executions until
        the budget is spent; returns the first confirmed counterexample."""
        ctx = self.ctx
        # A confirmation re-run needs up to max_motions motions: keep them in reserve.
        room = max(0, self.budget - ctx.max_motions)
        plan = [
            (primary, 0, room),
            (primary, 1, int(0.5 * room)),
            (others, 0, int(0.85 * room)),
            (others[:6], 1, int(0.9 * room)),
        ]
        for starts, stage, cap in plan:
            if starts and ctx.sims < cap and self.attempt(starts, stage, cap):
                return self.found[0]
        pool = primary + others
        tries = 0
        while pool and ctx.sims < room and tries < 4 * self.budget and not ctx.stopped():
            tries += 1
            s = pool[int(self.rng.integers(len(pool)))]
            if self.attempt([s], 2, room):
                return self.found[0]
        return None

    def attempt(self, starts: Sequence[Vec], stage: int, cap: int) -> bool:
        """Explore from each start in turn, simulating while ``ctx.sims < cap``."""
        for s in starts:
            try:
                if self.explore(s, [], [], s, [s], stage, cap, 0):
                    return True
            except _Exhausted:
                return False
        return False

    def explore(
        self, start: Vec, obs: List[Vec], specs: List[Spec], p: Vec, path: List[Vec], stage: int, cap: int, li: int
    ) -> bool:
        """Try every distinct decision at true position ``p`` after ``obs`` and ``specs``, the
        executor being at level index ``li`` (not the number of motions once a region skips levels)."""
        for o, dec in self.branches(obs, p, li):
            if self.follow(start, obs + [o], specs, p, path, dec, stage, cap, li):
                return True
        return False

    def branches(self, obs: List[Vec], p: Vec, li: int) -> List[Tuple[Vec, _Decision]]:
        """One observation per distinct decision at ``p`` (level index ``li``): failing decisions
        first, then the obligation's own command."""
        ctx = self.ctx
        hint_here = self.hint if (self.hint_li is not None and li == self.hint_li) else None
        branches = []
        seen = set()
        classes = set()
        for o in ctx.observation_candidates(p, li, hint_here):
            cls = ctx.predicted_region(o, li)
            if cls in classes:
                continue  # the executor would (very likely) decide the same
            classes.add(cls)
            dec = ctx.decide(obs + [o])
            if dec.key in seen:
                continue
            seen.add(dec.key)
            branches.append((o, dec))
        branches.sort(key=lambda b: (b[1].kind == "command", not self.is_target(b[1], li)))
        return branches

    def is_target(self, dec: _Decision, li: int, *, tol: float = DIRECTION_TOL) -> bool:
        """Is ``dec`` the obligation's own command (to within ``tol`` radians)?"""
        return (
            self.target_li == li
            and dec.kind == "command"
            and self.target_theta is not None
            and abs(dec.theta - self.target_theta) < tol
        )

    def follow(
        self,
        start: Vec,
        o_seq: List[Vec],
        specs: List[Spec],
        p: Vec,
        path: List[Vec],
        dec: _Decision,
        stage: int,
        cap: int,
        li: int,
    ) -> bool:
        """Take decision ``dec`` (made after observations ``o_seq``) at ``p``, at level index ``li``."""
        n = len(specs)
        if dec.kind == "fault":
            return self.confirm(start, o_seq, specs, f"executor fault after {n} motion(s): {dec.reason}", path)
        if dec.kind == "done":
            return not self.ctx.in_goal(p) and self.confirm(
                start, o_seq, specs, f"done outside the goal at {_fmt(p)} after {n} motion(s)", path
            )
        if n >= self.ctx.max_motions:
            return self.confirm(start, o_seq, specs, "too many motions", path)
        return self.move(start, o_seq, specs, p, path, dec, stage, cap, li)

    def move(
        self,
        start: Vec,
        o_seq: List[Vec],
        specs: List[Spec],
        p: Vec,
        path: List[Vec],
        dec: _Decision,
        stage: int,
        cap: int,
        li: int,
    ) -> bool:
        """Run the command ``dec`` from ``p`` under each history of the stage's family."""
        ctx = self.ctx
        n = len(specs)
        fam = history_family(ctx.task.eps_v, self.rng, stage)
        if stage >= 2:
            fam = [fam[int(self.rng.integers(len(fam)))]]
        if dec.watched:
            senses = sense_family(ctx.task, ctx.speed, self.rng, stage)
            fam = [h + (sense,) for sense in senses for h in fam]
        for spec in fam:
            out = ctx.motion(p, dec, spec, cap, o_seq)
            q = (float(out.position[0]), float(out.position[1]))
            new_path = path + [(float(x), float(y)) for x, y in out.path[1:]]
            if out.status != "stopped":
                if self.confirm(start, o_seq, specs + [spec], f"motion {n + 1} {out.status} at {_fmt(q)}", new_path):
                    return True
                continue
            # The executor continues at the level the motion ends in (skipLevels further down).
            nxt = li + 1 + dec.skip
            seen = ctx.observed_end(q, dec, spec)
            if seen is not None:
                # It observed the end of a watched motion itself: that observation decides.
                o_next = o_seq + [seen]
                if self.follow(start, o_next, specs + [spec], q, new_path, ctx.decide(o_next), stage, cap, nxt):
                    return True
            elif self.explore(start, o_seq, specs + [spec], q, new_path, stage, cap, nxt):
                return True
        return False

    def confirm(self, start: Vec, obs: List[Vec], specs: List[Spec], reason: str, path: List[Vec]) -> bool:
        """Keep the failure found if an independent re-run (fresh simulator caches) confirms it.

        The re-run's motions count against the budget too.
        """
        ctx = self.ctx
        if ctx.sims + len(specs) > self.budget:
            raise _Exhausted()
        ctx.sims += len(specs)
        cex = _counterexample(ctx, start, obs, specs, reason, path)
        if replay_counterexample(ctx.task, ctx.strategy, cex, ctx.factory, space=ctx.space):
            self.found.append(cex)
            return True
        return False


def _own_start_area(ctx: _Context, li: Optional[int], region: int):
    """The top-level cells an obligation's region is claimed for, as a shapely geometry."""
    if li != 0 or not ctx.levels:
        return None
    lv = ctx.levels[0]
    if not 0 <= region < len(lv.policy):
        return None
    polys = []
    for i in lv.policy[region].consistent_cells:
        if 0 <= i < len(lv.cells):
            for a in lv.cells[i].areas:
                pts = a.exterior.coords if a.exterior is not None else ()
                if len(pts) >= 3:
                    polys.append(Polygon(pts).buffer(0))
    if not polys:
        return None
    return unary_union(polys).intersection(ctx.start_region)
