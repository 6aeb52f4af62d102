"""The one certification pipeline: evidence, replay, independent check.

Everything that certifies a strategy goes through :func:`certify_strategy`:
``synthesize(certify=True)`` (:mod:`finemotion.core.synthesis`), the
service's SynthesizeStrategy and VerifyStrategy, and the CLI's ``plan`` and
``verify``, so that one strategy gets one certificate whoever asks.  It

1. optionally completes the untrusted evidence the strategy lacks
   (:func:`complete_evidence`): the consistent cells of a policy region that
   lists none, and an inductive witness (:mod:`finemotion.core.witness`) for a
   commanded region that carries none, built in the task's planning frame
   (:mod:`finemotion.core.frame`), where the planner builds its strategies;
2. builds the replay that turns a failed check into a concrete failing
   execution of the robot-side executor (:func:`make_replay`), so that a
   check that fails is REFUTED with a counterexample where one exists;
3. runs the independent checker (:func:`finemotion.core.certify.check`) on
   the task as given.

One :class:`~finemotion.core.termination.Termination` bounds all three: once
it holds no further witness is built, the replay finds nothing more, and the
checker leaves what it has not decided UNKNOWN.  Nothing built here is
trusted: the checker proves or refutes all of it.

Unlike the rest of the core this module runs the executor
(:class:`finemotion.executor.Executor`, standard library only): a
counterexample is an execution of the code that will run on the robot.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Dict, List, NamedTuple, Optional, Sequence, Tuple

import shapely
from shapely.geometry import LineString, Point as ShPoint, Polygon
from shapely.ops import unary_union

from .. import model
from ..executor import Executor
from . import certify, replay
from .frame import Frame
from .geometry import FreeSpace, build_free_space
from .task import Task
from .termination import Termination
from .witness import attach_witnesses

__all__ = ["Evidence", "Certification", "complete_evidence", "make_replay", "certify_strategy"]


class Evidence(NamedTuple):
    """What :func:`complete_evidence` added to a strategy: policy regions given
    consistent cells, given a witness, and left without one (the builder found
    none, or the termination condition held first)."""

    consistent_cells: int = 0
    witnesses: int = 0
    witnesses_failed: int = 0


@dataclass(frozen=True)
class Certification:
    """What :func:`certify_strategy` did.

    Attributes
    ----------
    certificate : finemotion.model.Certificate
        The checker's verdicts.
    strategy : finemotion.model.Strategy
        The strategy checked, with the evidence added (what was given when it
        is not a readable strategy: the certificate then names the field).
    added : Evidence
        The evidence added (nothing without ``complete_evidence``).
    stats : dict
        Seconds spent (``witness_time``, ``certify_time``) and
        ``witness_failures``.
    """

    certificate: model.Certificate
    strategy: Any
    added: Evidence = Evidence()
    stats: Dict[str, float] = field(default_factory=dict)

    @property
    def certified(self) -> bool:
        return self.certificate.certified


def _planning(task: Task, space: Optional[FreeSpace]) -> Tuple[Frame, Task, FreeSpace]:
    """The task's planning frame, the task in it and its free space there.

    ``space`` is the free space of ``task`` as given: used when the frame is
    the task's own, else built in the frame.
    """
    frame = Frame.of(task)
    if frame.identity:
        return frame, task, space if space is not None else build_free_space(task)
    inner = frame.task_in(task)
    return frame, inner, build_free_space(inner)


# ---------------------------------------------------------------------------
# Evidence
# ---------------------------------------------------------------------------


def _rings(areas: Sequence[model.Area]) -> List[Polygon]:
    out = []
    for a in areas:
        ext = a.exterior.coords if a.exterior is not None else ()
        if len(ext) >= 3:
            p = Polygon(ext, [h.coords for h in a.holes if len(h.points) >= 3])
            out.append(p if p.is_valid else p.buffer(0))
    return out


def _area_union(areas: Sequence[model.Area]):
    polys = _rings(areas)
    return shapely.union_all(polys) if polys else Polygon()


def _cell_geom(region: model.Region):
    """One cell as shapely geometry (None when it holds nothing)."""
    parts = [LineString([s.a.xy, s.b.xy]) for s in region.intervals if s.a is not None and s.b is not None]
    parts += [ShPoint(c.xy) for c in region.corners]
    areas = _area_union(region.areas)
    if not areas.is_empty:
        parts.append(areas)
    return unary_union(parts) if parts else None


def _subgoal_cells(region: Optional[model.Region]) -> List[model.Region]:
    """One cell per piece of a subgoal (intervals, then corners, then areas): how the checker
    indexes a level that lists no cells (:func:`finemotion.core.certify.level_cells`)."""
    if region is None:
        return []
    return (
        [model.Region(intervals=(i,)) for i in region.intervals]
        + [model.Region(corners=(c,)) for c in region.corners]
        + [model.Region(areas=(a,)) for a in region.areas]
    )


def _observable_cells(
    cells: Sequence[model.Region], observation: Sequence[model.Area], eps_c: float
) -> Tuple[int, ...]:
    """Indices of the cells that an observation in ``observation`` can come from:
    those whose dilation by a disk of radius ε_c / cos(π/8) (which contains
    every regular polygon of 8 or more sides circumscribing the ε_c-disk)
    meets the region."""
    obs = _area_union(observation)
    if obs.is_empty:
        return ()
    radius = eps_c / math.cos(math.pi / 8) * (1 + 1e-6) + 1e-9 if eps_c > 0 else 1e-9
    out = []
    for i, cell in enumerate(cells):
        g = _cell_geom(cell)
        if g is not None and not g.is_empty and g.distance(obs) <= radius:
            out.append(i)
    return tuple(out)


def _with_consistent_cells(strategy: model.Strategy, eps_c: float) -> Tuple[model.Strategy, int]:
    """Consistent cells for every policy region that lists none, and how many got some."""
    count = 0
    levels = []
    for lv in strategy.levels:
        cells = lv.cells or _subgoal_cells(lv.subgoal)
        policy = []
        for pol in lv.policy:
            if not pol.consistent_cells:
                found = _observable_cells(cells, pol.observation, eps_c)
                if found:
                    pol = replace(pol, consistent_cells=found)
                    count += 1
            policy.append(pol)
        levels.append(replace(lv, policy=tuple(policy)))
    return replace(strategy, levels=tuple(levels)), count


def _lacks_witness(pol: model.PolicyRegion) -> bool:
    """A commanded region the checker reads a witness for (a TIME motion is proved without one)."""
    timed = pol.predicate is not None and pol.predicate.kind is model.PredicateKind.TIME
    return not pol.done and not pol.failed and not timed and not (pol.witness is not None and pol.witness.pieces)


def complete_evidence(
    task: Task, strategy, space: Optional[FreeSpace] = None, *, termination: Optional[Termination] = None
) -> Tuple[model.Strategy, Evidence]:
    """``strategy`` with the evidence it lacks, from untrusted builders, and what was added.

    * a policy region without consistent cells gets the cells of its level
      an observation in the region can come from (the checker's recognition
      obligation verifies the list);
    * a commanded policy region without a witness gets one
      (:func:`finemotion.core.witness.attach_witnesses`).

    What the strategy carries is kept (it is checked as written).  Built in
    the task's planning frame; ``space`` is the free space of ``task`` as
    given (built when None).  A strategy that lacks nothing is returned as
    it is.
    """
    strategy = model.Strategy.coerce(strategy)
    if not any(_lacks_witness(p) or not p.consistent_cells for lv in strategy.levels for p in lv.policy):
        return strategy, Evidence()
    frame, inner, inner_space = _planning(task, space)
    built, cells = _with_consistent_cells(frame.strategy_in(strategy), inner.sensing_bound)
    missing = sum(_lacks_witness(p) for lv in built.levels for p in lv.policy)
    failed = 0
    if missing:
        built, failed = attach_witnesses(inner, built, inner_space, missing_only=True, termination=termination)
    if not cells and not missing:
        return strategy, Evidence()
    return frame.strategy_out(built), Evidence(cells, missing - failed, failed)


#: certify_strategy's keyword of the same name hides the function there.
_complete_evidence = complete_evidence


# ---------------------------------------------------------------------------
# Replay and check
# ---------------------------------------------------------------------------


def make_replay(
    task: Task,
    strategy,
    space: Optional[FreeSpace] = None,
    *,
    termination: Optional[Termination] = None,
    seed: int = 0,
    budget_runs: int = 400,
) -> Callable:
    """The replay that turns the checker's failed checks into counterexamples
    (:func:`finemotion.core.replay.make_replay`, running the robot-side executor)."""
    return replay.make_replay(
        task, strategy, space, executor_factory=Executor, seed=seed, budget_runs=budget_runs, termination=termination
    )


def _readable(task: Task, strategy) -> Optional[model.Strategy]:
    """``strategy`` as the model when the checker will decide its obligations, else None.

    A dict the checker refuses (malformed, proto field names, a value out of
    its bounds) goes to the checker as it is, which names the field; there is
    nothing to complete or replay.
    """
    if isinstance(strategy, model.Strategy):
        return strategy
    if certify.validate_strategy(task, strategy):
        return None
    return model.Strategy.from_dict(strategy)


def certify_strategy(
    task: Task,
    strategy,
    *,
    space: Optional[FreeSpace] = None,
    termination: Optional[Termination] = None,
    complete_evidence: bool = False,
    progress: Optional[Callable[[str], None]] = None,
    timeout: Optional[float] = None,
) -> Certification:
    """Check every obligation of ``strategy`` on ``task``, with replayed counterexamples.

    Parameters
    ----------
    task : finemotion.core.task.Task
        The task as given (not its planning frame).
    strategy : finemotion.model.Strategy or dict
        The strategy, or its proto3 JSON.
    space : finemotion.core.geometry.FreeSpace, optional
        The free space of ``task`` (built when needed and not given).
    termination : finemotion.core.termination.Termination, optional
        When to stop: evidence, replay and check all end once it holds, and
        what was not decided is UNKNOWN.  Never, without one.
    complete_evidence : bool
        First add the consistent cells and witnesses the strategy lacks
        (:func:`complete_evidence`; untrusted, like everything the checker reads).
    progress : callable, optional
        Called with the phase, ``"witness"`` (when completing evidence) and
        then ``"certify"``, as each begins.
    timeout : float, optional
        Time limit of each Z3 query (the checker's default when None).

    Returns
    -------
    Certification
        The certificate, the strategy checked (with the evidence added),
        what was added, and timings.
    """
    report = progress or (lambda phase: None)
    stats: Dict[str, float] = {}
    added = Evidence()
    typed = _readable(task, strategy)
    lacking = _regions_lacking_witness(typed) if typed is not None and complete_evidence else set()
    if typed is not None and complete_evidence:
        report("witness")
        t0 = time.monotonic()
        typed, added = _complete_evidence(task, typed, space, termination=termination)
        stats["witness_time"] = time.monotonic() - t0
        stats["witness_failures"] = added.witnesses_failed
    report("certify")
    t0 = time.monotonic()
    checked = typed if typed is not None else strategy
    kwargs: Dict[str, Any] = {} if timeout is None else {"timeout": timeout}
    if typed is not None:
        kwargs["replay"] = make_replay(task, typed, space, termination=termination)
    # Once certified, each level's robustness radius is proved and recorded too.
    certificate = certify.check(task, checked, termination=termination, robustness=True, **kwargs)
    retry = _widened_failures(typed, certificate, lacking) if typed is not None else []
    if typed is not None and retry and not (termination is not None and termination.should_stop()):
        # A witness built for the cone widened by its region's margin can fail where one
        # built for the nominal cone holds (it also covers places only the wider cone reaches).
        report("witness")
        rebuilt = _nominal_witnesses(task, typed, retry, space)
        report("certify")
        kwargs["replay"] = make_replay(task, rebuilt, space, termination=termination)
        again = certify.check(task, rebuilt, termination=termination, robustness=True, **kwargs)
        if again.certified:
            checked, certificate = rebuilt, again
    stats["certify_time"] = time.monotonic() - t0
    return Certification(certificate, checked, added, stats)


def state_execution_bounds(
    strategy: model.Strategy, certificate: model.Certificate
) -> Tuple[model.Strategy, model.Certificate]:
    """``strategy`` with each level's proved worst-case times stated in it, and its certificate.

    Stated times enter no obligation: the checker only compares them with its
    own bounds (:func:`finemotion.core.certify.stated_times`).  So the
    certificate of the strategy with them is ``certificate`` with the stated
    times, their verdicts and the new strategy's hash: what checking that
    strategy again gives (tests/test_certify.py checks it against a
    fresh check).  A level without a proved bound states none; both come
    back unchanged unless ``certificate`` certifies exactly ``strategy``.

    Examples
    --------
    >>> from finemotion import model
    >>> s = model.Strategy(levels=(model.Level(level=1),))
    >>> state_execution_bounds(s, model.Certificate())[0] is s  # not certified: nothing stated
    True
    """
    if not certificate.certified or certificate.strategy_hash != certify.strategy_hash(strategy):
        return strategy, certificate
    n = len(strategy.levels)
    times = {e.level: e for e in certificate.execution}
    levels, execution = [], []
    for li, lv in enumerate(strategy.levels):
        e = times.get(certify.level_number(lv, li, n))
        if e is None or e.verdict is not model.Verdict.PROVED:
            levels.append(lv)
            if e is not None:
                execution.append(e)
            continue
        stated_lv = replace(lv, worst_case_seconds=e.seconds, worst_case_to_goal_seconds=e.to_goal_seconds)
        verdict, note = certify.stated_times(stated_lv, e.seconds, e.to_goal_seconds)
        levels.append(stated_lv)
        execution.append(
            replace(
                e,
                stated_seconds=stated_lv.worst_case_seconds,
                stated_to_goal_seconds=stated_lv.worst_case_to_goal_seconds,
                stated=verdict,
                detail=e.detail + note,
            )
        )
    stated = replace(strategy, levels=tuple(levels))
    return stated, replace(certificate, execution=tuple(execution), strategy_hash=certify.strategy_hash(stated))


def _regions_lacking_witness(strategy: model.Strategy) -> set:
    """(level index, region index) of every commanded region without witness pieces."""
    return {(li, ri) for li, lv in enumerate(strategy.levels) for ri, p in enumerate(lv.policy) if _lacks_witness(p)}


def _widened_failures(strategy: model.Strategy, certificate: model.Certificate, built: set) -> List[Tuple[int, int]]:
    """The regions given a witness here for a margin > 0 whose pre-image was not proved."""
    n = len(strategy.levels)
    index = {certify.level_number(lv, li, n): li for li, lv in enumerate(strategy.levels)}
    out = []
    for o in certificate.not_proved():
        li = index.get(o.level)
        if o.kind is model.ObligationKind.PRE_IMAGE and li is not None and (li, o.region) in built:
            if strategy.levels[li].policy[o.region].margin > 0:
                out.append((li, o.region))
    return out


def _nominal_witnesses(
    task: Task, strategy: model.Strategy, regions: Sequence[Tuple[int, int]], space: Optional[FreeSpace]
) -> model.Strategy:
    """``strategy`` with the witness of each of ``regions`` rebuilt for the nominal cone (or kept)."""
    frame, inner, inner_space = _planning(task, space)
    built, _ = attach_witnesses(inner, frame.strategy_in(strategy), inner_space, only=set(regions), for_margins=False)
    return frame.strategy_out(built)
