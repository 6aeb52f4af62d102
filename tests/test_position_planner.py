"""Termination by position (LMT §2.5 (1)): absorbing cores and the planner's POSITION predicates.

* The per-direction complex cut by an absorbing core K: without one it is
  the complex of old (a core outside F changes nothing); with one, every
  cell inside K is absorbing and no absorbing cell reaches outside it
  (brute force on sample points of every cell), absorbing cells have no
  successors, and absorption only ever removes outcomes (forward
  projections from sample points).
* The planner: ``free-space-goal`` (a goal in mid-air) is infeasible with
  STICK predicates and plans to one motion with a POSITION predicate whose
  fields are the task's; its witness marks absorbing pieces that pass the
  checker's exact test; a task that STICK solves gets STICK only, even
  when the last motion may end by position; a two-motion task (STICK into
  a corner, then POSITION) is certified and succeeds in closed loop.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
from typing import List

import pytest
import shapely
from shapely.geometry import Point as ShPoint, Polygon

from finemotion.core import certify as cert
from finemotion.core import projection as pj
from finemotion.core import synthesis as syn
from finemotion.core.closedloop import simulate_strategy
from finemotion.core.geometry import build_free_space
from finemotion.core.task import Task
from finemotion.core.termination import Termination
from finemotion.core.witness import attach_witnesses, position_core
from finemotion.executor import Executor
from finemotion.model import PlanStatus, PredicateKind
from finemotion.taskmodel import parse_task_json
from tests.geometries import load_example

ETA = pj.DEFAULT_ETA
#: A point this far inside (outside) K is inside (outside) it whatever the rounding.
DEEP = 1e-6


def _free_space_goal() -> Task:
    return load_example("free-space-goal")


def _goal_on_floor(task: Task) -> Task:
    """free-space-goal with its goal box resting on the floor: STICK reaches it straight down."""
    return dataclasses.replace(task, name="goal-on-floor", goal=((-2.0, -1.0), (2.0, -1.0), (2.0, 3.0), (-2.0, 3.0)))


def _core(task: Task):
    rho = syn.position_ball_radius(task.sensing_bound, Polygon(task.goal))
    radius = pj.absorbing_radius(task.sensing_bound, rho, syn.CONTROL_PERIOD, syn.BALL_SIDES)
    return pj.absorbing_core(Polygon(task.goal), radius, box=task.workspace)


def _samples(cell, rng: random.Random, n: int = 12) -> List[ShPoint]:
    """Points of a cell: its vertex, points along its segment, or points inside its face."""
    g = cell.geom
    if cell.kind == pj.VERTEX:
        return [g]
    if cell.kind == pj.EDGE:
        return [g.interpolate(t, normalized=True) for t in [0.5] + [rng.uniform(0.01, 0.99) for _ in range(n)]]
    out = [g.representative_point()]
    xmin, ymin, xmax, ymax = g.bounds
    tries = 0
    while len(out) < n and tries < 50 * n:
        tries += 1
        p = ShPoint(rng.uniform(xmin, xmax), rng.uniform(ymin, ymax))
        if g.contains(p):
            out.append(p)
    return out


def _cells_key(cx):
    return [
        (c.kind, shapely.to_wkb(c.geom), tuple(c.succ), c.may_stop, c.in_goal, c.bad, c.leave_face, c.absorbing)
        for c in cx.cells
    ]


# ---------------------------------------------------------------------------
# The complex
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("theta", [-math.pi / 2, -1.2, 0.4, math.pi])
def test_a_core_outside_free_space_changes_nothing(theta):
    """absorb=None, an empty core and a core inside the floor (no point of F) give one complex, with no
    absorbing cell: the old complex is kept whenever there is nothing to absorb."""
    task = _free_space_goal()
    space = build_free_space(task)
    goal = Polygon(task.goal)
    inside_floor = Polygon([(-3, -3), (3, -3), (3, -1), (-3, -1)])
    plain = pj.build_complex(space, theta, task.eps_v, goal, eta=ETA)
    assert not any(c.absorbing for c in plain.cells)
    for absorb in (None, Polygon(), inside_floor):
        cx = pj.build_complex(space, theta, task.eps_v, goal, eta=ETA, absorb=absorb)
        assert _cells_key(cx) == _cells_key(plain)
        assert pj.reach_summary(cx) == pj.reach_summary(plain)


def _core_across_the_floor(task: Task):
    """A core that crosses the floor's C-surface, so that wall cells are split by it."""
    return Polygon([(-4.0, -1.0), (3.0, -1.0), (3.0, 2.5), (-4.0, 2.5)])


@pytest.mark.parametrize("theta", [-math.pi / 2, -1.9, -0.3, 0.0, 2.0])
@pytest.mark.parametrize("which", ["free-space core", "core across a wall"])
def test_absorbing_cells_are_exactly_those_inside_the_core(theta, which):
    task = _free_space_goal()
    space = build_free_space(task)
    K = _core(task) if which == "free-space core" else _core_across_the_floor(task)
    assert not K.is_empty
    cx = pj.build_complex(space, theta, task.eps_v, Polygon(task.goal), eta=ETA, absorb=K)
    inner, outer = K.buffer(-DEEP), K.buffer(DEEP)
    rng = random.Random(7)
    kinds_absorbing = set()
    for i, c in enumerate(cx.cells):
        pts = _samples(c, rng)
        if c.absorbing:
            kinds_absorbing.add(c.kind)
            assert not c.succ, f"absorbing cell {i} has successors"
            assert all(outer.covers(p) for p in pts), f"absorbing {pj.KIND_NAMES[c.kind]} cell {i} reaches outside K"
        else:
            assert not any(inner.contains(p) for p in pts), (
                f"{pj.KIND_NAMES[c.kind]} cell {i} inside K is not absorbing"
            )
    assert pj.FACE in kinds_absorbing
    if which == "core across a wall":
        assert pj.EDGE in kinds_absorbing  # the floor is cut where K's boundary crosses it
    # The absorbing faces tile K ∩ F.
    area = sum(c.geom.area for c in cx.cells if c.absorbing and c.kind == pj.FACE)
    assert area == pytest.approx(K.intersection(space.region).area, rel=1e-9)


@pytest.mark.parametrize("theta", [-math.pi / 2, -1.3, -2.2, 0.2])
def test_absorption_only_removes_outcomes(theta):
    """From any point, the forward projection with a core rests only where the one without may
    rest, and fails only where it may fail: Out with absorption ⊆ Out without ∪ {success}."""
    task = _free_space_goal()
    space = build_free_space(task)
    goal = Polygon(task.goal)
    K = _core(task)
    plain = pj.build_complex(space, theta, task.eps_v, goal, eta=ETA)
    cut = pj.build_complex(space, theta, task.eps_v, goal, eta=ETA, absorb=K)
    rng = random.Random(3)
    xmin, ymin, xmax, ymax = task.workspace
    absorbed = 0
    for _ in range(60):
        p = ShPoint(rng.uniform(xmin + 0.5, xmax - 0.5), rng.uniform(0.3, ymax - 0.5))
        without, with_k = pj.forward_project(plain, p), pj.forward_project(cut, p)
        rest_before = shapely.union_all([g.buffer(1e-7) for g in without.rest]) if without.rest else Polygon()
        assert all(rest_before.covers(g) for g in with_k.rest)
        assert not with_k.may_escape or without.may_escape
        assert not with_k.may_not_stop or without.may_not_stop
        assert not with_k.unmodelled or without.unmodelled
        absorbed += with_k.absorbed
    assert absorbed > 0  # some trajectories do end in K


def test_the_core_lies_inside_the_true_erosion():
    """absorbing_core's result is inside the goal eroded by the radius, reflex corners included
    (GEOS's chords are allowed for): every vertex is at least the radius from the goal's boundary."""
    goal = Polygon([(0, 0), (6, 0), (6, 2), (2, 2), (2, 6), (0, 6)])  # an L: one reflex corner
    radius = 0.7
    core = pj.absorbing_core(goal, radius)
    assert not core.is_empty
    # Along the core's boundary, not only at its vertices: GEOS's chords sag between them.
    for x, y in shapely.get_coordinates(shapely.segmentize(core.exterior, radius / 200)):
        assert goal.exterior.distance(ShPoint(x, y)) >= radius * (1 - 1e-12)
    assert pj.absorbing_core(goal, 1.5).is_empty  # arms 2 wide, eroded by more than 1


# ---------------------------------------------------------------------------
# The planner
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def planned_free_space_goal():
    task = _free_space_goal()
    space = build_free_space(task)
    return task, space, syn.synthesize(task, space=space, certify=False)


def test_free_space_goal_is_infeasible_with_stick_termination_alone(monkeypatch):
    monkeypatch.setattr(syn, "position_option", lambda task, *a, **k: None)
    result = syn.synthesize(_free_space_goal(), certify=False)
    assert result.status == PlanStatus.INFEASIBLE
    assert list(result.infeasible_motions) == [1, 2]


def test_free_space_goal_plans_one_motion_ending_by_position(planned_free_space_goal):
    task, _, result = planned_free_space_goal
    assert result.status == PlanStatus.EXACT_SOLUTION, result.reason
    assert result.motions == 1
    strategy = result.strategy
    assert strategy.assumptions.control_period == syn.CONTROL_PERIOD
    commanded = [p for lv in strategy.levels for p in lv.policy if not p.done]
    assert commanded
    opts = task.options
    for p in commanded:
        pred = p.predicate
        assert pred.kind is PredicateKind.POSITION
        assert [(v.x, v.y) for v in pred.goal.points] == [tuple(map(float, q)) for q in task.goal]
        assert pred.ball_radius >= task.sensing_bound * (1 + 1e-6)
        assert pred.speed_threshold == opts.stop_speed_fraction and pred.settle_time == opts.settle_time
        # Straight down, through the goal, with a margin that is verified, not zero.
        assert abs(p.direction + math.pi / 2) < p.margin
        assert p.margin > 0
        assert p.safe_interval.lo < p.direction < p.safe_interval.hi


def test_free_space_goal_witness_has_absorbing_pieces_the_checker_accepts(planned_free_space_goal):
    """Absorbing pieces: rank 0 below every other piece, and each passes the checker's exact test:
    the hull of its points plus the polygon circumscribing the disk of radius r_K (1 + 1e-6)
    (r_K = ε + ρ + the control period's travel) lies inside the predicate's goal."""
    task, space, result = planned_free_space_goal
    strategy, failed = attach_witnesses(task, result.strategy, space)
    assert failed == 0
    a = strategy.assumptions
    for lv in strategy.levels:
        for p in lv.policy:
            if p.done:
                continue
            pieces = p.witness.pieces
            absorbing = [w for w in pieces if w.absorbing]
            assert absorbing, "a POSITION region's witness ends in the core"
            assert {w.rank for w in absorbing} == {0}
            assert all(w.rank >= 1 for w in pieces if not w.absorbing)
            r_k = (
                cert.Q(task.sensing_bound)
                + cert.Q(p.predicate.ball_radius)
                + cert.Q(a.control_period * a.nominal_speed)
            )
            disk = cert.ball_polygon(r_k)
            goal = cert.hull([cert.qv((v.x, v.y)) for v in p.predicate.goal.points])  # the goal is a box
            for w in absorbing:
                pts = [cert.qv((cert.Q(e.x), cert.Q(e.y))) for e in w.points]
                grown = cert.hull([cert.add(x, d) for x in pts for d in disk])
                assert cert.convex_within(grown, goal), f"absorbing piece {pts[:3]}... is not deep in the goal"
            assert not position_core(task, p.predicate, a).is_empty


def test_a_task_stick_solves_gets_stick_only():
    """The goal sits on the floor and has a core: STICK solves it, so no predicate is POSITION and no
    control period is recorded — also when the last motion is allowed to end by position."""
    task = _goal_on_floor(_free_space_goal())
    assert syn.position_option(task) is not None
    result = syn.synthesize(task, certify=False)
    assert result.status == PlanStatus.EXACT_SOLUTION and result.motions == 1
    kinds = {p.predicate.kind for lv in result.strategy.levels for p in lv.policy if not p.done}
    assert kinds == {PredicateKind.STICK}
    assert result.strategy.assumptions.control_period == 0.0
    # With the POSITION option in the abstraction, each region still prefers STICK.
    space = build_free_space(task)
    stats: dict = {}
    geo = syn._geometry_phase(task, space, stats, lambda p: None, 0.0, 1.0)
    ab = syn._abstraction_phase(task, space, geo, ETA, stats, lambda: None, lambda p: None, 0.0)
    with_position = syn._predicate_phase(
        task, space, geo, ab, geo.position, ETA, stats, lambda: None, lambda p: None, 0.0
    )
    names = syn._solve_level(1, with_position, stats, lambda p: None, 0.0, Termination.after(120), 0)
    assert names is not None
    strategy = syn.extract(task, 1, names, with_position, eta=ETA)
    kinds = {p.predicate.kind for lv in strategy.levels for p in lv.policy if not p.done}
    assert kinds == {PredicateKind.STICK}
    assert strategy.assumptions.control_period == 0.0


def test_terminal_rows_with_absorption_keep_only_outcomes_without_it():
    """Level-1 Out tables of terminal places: with the core, a place is FAIL only where it was, and
    rests only where it could rest without the core (plus success in the core, which is no outcome)."""
    task = _goal_on_floor(_free_space_goal())
    space = build_free_space(task)
    stats: dict = {}
    geo = syn._geometry_phase(task, space, stats, lambda p: None, 0.0, 1.0)
    ab = syn._abstraction_phase(task, space, geo, ETA, stats, lambda: None, lambda p: None, 0.0)
    with_position = syn._predicate_phase(
        task, space, geo, ab, geo.position, ETA, stats, lambda: None, lambda p: None, 0.0
    )
    changed = 0
    for row, row1 in zip(ab.out_t, with_position.out_t1):
        for dest, dest1 in zip(row, row1):
            if dest is syn.FAIL:
                continue
            assert dest1 is not syn.FAIL and dest1 <= dest
            changed += dest1 != dest
    assert changed > 0  # the core does cut some motions short


#: Two motions: slide into the corner between the floor and a wall (STICK), then fly from the
#: corner through a goal in mid-air, which only a POSITION predicate can end the motion in.
CORNER_THEN_MID_AIR = {
    "name": "corner-then-mid-air",
    "obstacles": [
        {"points": [{"x": -10, "y": -4}, {"x": 10, "y": -4}, {"x": 10, "y": 0}, {"x": -10, "y": 0}]},
        {"points": [{"x": -10, "y": 0}, {"x": -8, "y": 0}, {"x": -8, "y": 12}, {"x": -10, "y": 12}]},
    ],
    "workspace": {"min": {"x": -10, "y": -4}, "max": {"x": 10, "y": 16}},
    "start": {"points": [{"x": -6, "y": 0}, {"x": 8, "y": 0}, {"x": 8, "y": 0.5}, {"x": -6, "y": 0.5}]},
    "goal": {"points": [{"x": -7, "y": 1.5}, {"x": -4.6, "y": 1.5}, {"x": -4.6, "y": 3.9}, {"x": -7, "y": 3.9}]},
    "uncertainty": {"position": 0.3, "velocityAngle": 0.05},
    "friction": 0.25,
    "options": {"maxMotions": 2},
}


def test_a_stick_motion_then_a_position_motion_is_planned_and_certified():
    """L = 2 with POSITION on the last motion only: its cells are a terminal place (the corner), and
    the motion from it passes K's corner, where the flight goes on only through the point itself
    (the complex's point passages), so the witness holds every face there and the checker proves it."""
    task = parse_task_json(json.dumps(CORNER_THEN_MID_AIR))[1]
    result = syn.synthesize(task)
    assert result.status == PlanStatus.EXACT_SOLUTION, result.reason
    assert result.motions == 2 and list(result.infeasible_motions) == [1]
    top, last = result.strategy.levels
    assert {p.predicate.kind for p in top.policy if not p.done} == {PredicateKind.STICK}
    assert {p.predicate.kind for p in last.policy if not p.done} == {PredicateKind.POSITION}
    assert result.certified, [(o.kind.name, o.level, o.verdict.name, o.detail) for o in result.certificate.not_proved()]
    report = simulate_strategy(task, result.strategy, Executor, 100, seed=2)
    assert report.successes == report.runs == 100


def test_free_space_goal_succeeds_in_every_closed_loop_run(planned_free_space_goal):
    """Every run ends in the goal, stopped by the predicate in mid-air (no fault, no stop on the
    floor), with every sensing error exactly ε_c long and aimed against the strategy.
    ``FINEMOTION_CLOSED_LOOP_RUNS`` runs (300; 2,000 for the figure the notes quote)."""
    task, space, result = planned_free_space_goal
    runs = int(os.environ.get("FINEMOTION_CLOSED_LOOP_RUNS", "300"))
    report = simulate_strategy(task, result.strategy, Executor, runs, seed=19, space=space, sensing="adversarial")
    assert report.successes == report.runs == runs, report.failures[:3]


def test_picture_runs_stop_in_mid_air_by_position(planned_free_space_goal):
    """The runs drawn in pictures watch the POSITION predicate as the executor does on the robot:
    every one stops inside the goal, above the floor (a run that is not watched falls to the floor)."""
    from finemotion.cli.strategies import closed_loop_runs

    task, space, result = planned_free_space_goal
    runs = closed_loop_runs(task, space, result.strategy, 30, seed=4)
    assert len(runs) == 30 and all(r.success for r in runs), [r.reason for r in runs if not r.success]
    goal = Polygon(task.goal)
    for r in runs:
        end = r.motions[-1].path[-1]
        assert goal.covers(ShPoint(end)) and end[1] > 1.0
        # Each motion is recorded with the level it executed (the pictures draw a level's motions),
        # not the level the executor moved on to while watching the predicate.
        assert [m.level for m in r.motions] == [1]
