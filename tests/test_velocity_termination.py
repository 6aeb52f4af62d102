"""Termination by velocity (LMT §2.5 (2)): docs/DESIGN.md §3.8.

* The task's ``uncertainty.velocitySensing`` ε_s: optional, validated against
  the stop rule (a field error naming it), absent from the hash when absent.
* The executor: a VELOCITY predicate fires on the observed velocity's
  component once armed by the acceleration time (never on the rest or the
  acceleration before it), and its
  numbers are validated, naming the field.
* The planner: ``sliding-goal`` is infeasible with STICK alone (and has no
  POSITION core) and plans to one motion ending by VELOCITY, certified,
  which succeeds in every closed-loop run with velocity errors at the bound.
* The checker, adversarially: mutants of the planned predicate (interval
  widened or moved, wrong component, the task's ε_s raised, a time constant
  declared, no velocity sensing) are refused, or, where certified, succeed
  in closed loop; the mutants the velocity model says must fail are refused.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
from shapely.geometry import Point as ShPoint, Polygon

from finemotion.core import certify as cert
from finemotion.core import synthesis as syn
from finemotion.core.closedloop import simulate_strategy
from finemotion.core.task import task_hash
from finemotion.executor import DecisionKind, Executor, UnsupportedStrategy
from finemotion.model import PlanStatus, PredicateKind
from finemotion.taskmodel import TaskValidationError, parse_task_json
from tests.geometries import load_example, with_predicate

EXAMPLE = Path(__file__).resolve().parent.parent / "finemotion" / "examples" / "sliding-goal.json"


def _task_dict() -> dict:
    return json.loads(EXAMPLE.read_text())


def _parse(d: dict):
    return parse_task_json(json.dumps(d))[1]


# -- the task ----------------------------------------------------------------


@pytest.mark.parametrize(
    "value, options, words",
    [
        (-0.01, {}, "must not be negative"),
        (0.05, {}, "not below the stop threshold"),
        (0.04, {"stopSpeedMargin": 1.5}, "exceeds (stop_speed_margin - 1)"),
        ("NaN", {}, "uncertainty.velocity_sensing"),
    ],
)
def test_velocity_sensing_is_validated(value, options, words):
    d = _task_dict()
    d["uncertainty"]["velocitySensing"] = value
    d["options"].update(options)
    with pytest.raises(TaskValidationError) as err:
        _parse(d)
    assert "uncertainty.velocity_sensing" in str(err.value) and words in str(err.value)


def test_velocity_sensing_is_optional_and_hashed_only_when_declared():
    d = _task_dict()
    task = _parse(d)
    assert task.eps_s == 0.04
    del d["uncertainty"]["velocitySensing"]
    bare = _parse(d)
    assert bare.eps_s is None
    # A task without it keeps the hash it always had; declaring it changes the hash.
    assert task_hash(bare) == task_hash(dataclasses.replace(bare, eps_s=None))
    assert task_hash(task) != task_hash(bare)


# -- the executor -------------------------------------------------------------


def _one_motion(pred: dict, accel: float = 0.1) -> dict:
    box = [{"x": -1, "y": -1}, {"x": 1, "y": -1}, {"x": 1, "y": 1}, {"x": -1, "y": 1}]
    return {
        "assumptions": {"accelerationTime": accel},
        "levels": [
            {
                "level": 1,
                "policy": [{"observation": [{"exterior": {"points": box}}], "direction": -1.5, "predicate": pred}],
            }
        ],
    }


VEL = {
    "kind": "PREDICATE_KIND_VELOCITY",
    "velocityAxis": math.pi / 2,
    "velocityMin": -0.06,
    "velocityMax": 0.06,
    "speedThreshold": 0.05,
    "settleTime": 0.2,
}


def test_executor_fires_on_the_velocity_component_once_armed():
    ex = Executor(_one_motion(VEL))
    ex.start((0.0, 0.0))
    # At rest before the acceleration time: unarmed, the zero velocity does not end the motion.
    for _ in range(9):
        assert ex.step((0.0, 0.0), (0.0, 0.0), 0.01).kind is DecisionKind.CONTINUE
    # Free flight down (armed by the acceleration time): the vertical component is far outside the interval.
    assert ex.step((0.0, -0.1), (0.1, -0.99), 0.01).kind is DecisionKind.CONTINUE
    # Sliding along the floor: the vertical component is within the interval.
    d = ex.step((0.0, -0.2), (0.8, 0.059), 0.01)
    assert d.kind is DecisionKind.DONE and "velocity" in d.reason


def test_executor_scales_by_the_nominal_speed():
    ex = Executor(_one_motion(VEL), nominal_speed=10.0)
    ex.start((0.0, 0.0))
    for _ in range(10):  # through the acceleration time, after which the predicate is armed
        assert ex.step((0.0, -0.1), (0.0, -9.0), 0.01).kind is DecisionKind.CONTINUE
    assert ex.step((0.0, -0.1), (5.0, 0.5), 0.01).kind is DecisionKind.DONE  # 0.5 / 10 = 0.05


def test_executor_armed_by_time_fires_at_rest():
    ex = Executor(_one_motion(VEL))
    ex.start((0.0, 0.0))
    kinds = [ex.step((0.0, 0.0), (0.0, 0.0), 0.01).kind for _ in range(11)]
    assert kinds[:9] == [DecisionKind.CONTINUE] * 9 and DecisionKind.DONE in kinds[9:]


@pytest.mark.parametrize(
    "change, field",
    [
        ({"velocityMin": 0.1, "velocityMax": -0.1}, "velocityMax"),
        ({"velocityAxis": "NaN"}, "velocityAxis"),
        ({"velocityAxis": 20.0}, "velocityAxis"),
        ({"velocityMin": "Infinity"}, "velocityMin"),
    ],
)
def test_executor_refuses_bad_velocity_numbers(change, field):
    with pytest.raises(UnsupportedStrategy) as err:
        Executor(_one_motion({**VEL, **change}))
    assert err.value.field == f"levels[0].policy[0].predicate.{field}"


def test_executor_faults_when_a_velocity_motion_is_stepped_slowly():
    ex = Executor(_one_motion(VEL))
    ex.start((0.0, 0.0))
    d = ex.step((0.0, -0.1), (0.0, -1.0), 0.05)
    assert d.kind is DecisionKind.FAULT and "velocity predicate" in d.reason


# -- the planner, the checker, the closed loop ----------------------------------


@pytest.fixture(scope="module")
def planned():
    task = load_example("sliding-goal")
    result = syn.synthesize(task, time_limit=120)
    return task, result


def test_sliding_goal_plans_to_velocity_termination(planned):
    task, result = planned
    assert result.status is PlanStatus.EXACT_SOLUTION and result.certified
    s = result.strategy
    assert len(s.levels) == 1
    preds = [p.predicate for p in s.levels[0].policy if not p.done]
    assert preds and all(p.kind is PredicateKind.VELOCITY for p in preds)
    # The predicate's axis is the floor's normal, its interval just wider than the sensing error.
    for p in preds:
        assert abs(p.velocity_axis - math.pi / 2) < 1e-12
        assert -p.velocity_min == p.velocity_max and task.eps_s < p.velocity_max < 2 * task.eps_s
    assert s.assumptions.control_period == pytest.approx(0.01)
    # Its witness has absorbing pieces, wall intervals on the floor inside the goal only.
    pieces = [w for p in s.levels[0].policy if p.witness for w in p.witness.pieces if w.absorbing]
    assert pieces and all(len(w.points) == 2 for w in pieces)
    goal = Polygon(task.goal)
    assert all(goal.covers(ShPoint(float(cert.Q(q.x)), float(cert.Q(q.y)))) for w in pieces for q in w.points)


def test_sliding_goal_is_infeasible_without_velocity_sensing():
    task = dataclasses.replace(load_example("sliding-goal"), eps_s=None)
    assert syn.position_option(task) is None  # no core for position termination either
    result = syn.synthesize(task, time_limit=120)
    assert result.status is PlanStatus.INFEASIBLE


def test_sliding_goal_succeeds_in_closed_loop(planned):
    task, result = planned
    report = simulate_strategy(task, result.strategy, Executor, 60, seed=5, sensing="at-bound")
    assert report.runs == 60 and report.successes == 60, [f.reason for f in report.failures]


def _certified(task, strategy) -> bool:
    return cert.check(task, strategy, timeout=30).certified


@pytest.mark.parametrize(
    "name, change",
    [
        # Wide enough that free flight (at least cos 0.3 = 0.955 downward) may satisfy it, above the floor.
        ("interval widened", {"velocity_min": -0.99, "velocity_max": 0.99}),
        # The floor's sliding velocities are horizontal: the x component is the slide's speed.
        ("wrong component", {"velocity_axis": 0.0}),
        # An interval that excludes the floor's zero vertical component never fires there.
        ("interval moved", {"velocity_min": 0.2, "velocity_max": 0.3}),
        # Narrower than the sensing error: a sliding part's observation may fall outside it.
        ("interval narrowed", {"velocity_min": -0.03, "velocity_max": 0.03}),
        ("axis tilted", {"velocity_axis": math.pi / 2 + 0.3}),
    ],
)
def test_predicate_mutants_that_must_fail_are_refused(planned, name, change):
    task, result = planned
    assert not _certified(task, with_predicate(result.strategy, **change)), name


@pytest.mark.parametrize(
    "name, task_change",
    [
        ("no velocity sensing", {"eps_s": None}),
        # Beyond the planned interval (0.06) and the predicate's stop threshold (0.05): a part at
        # rest may read as moving and a slide as off the floor (a task with stopSpeedMargin 3).
        ("eps_s raised", {"eps_s": 0.07}),
    ],
)
def test_task_mutants_are_refused(planned, name, task_change):
    task, result = planned
    t = dataclasses.replace(task, **task_change)
    if task_change.get("eps_s") == 0.07:
        t = dataclasses.replace(t, options=dataclasses.replace(t.options, stop_speed_margin=3.0))
        assert any("velocity sensing" in reason for _, reason in cert.validate_strategy(t, result.strategy))
    assert not _certified(t, result.strategy), name


def test_time_constant_is_refused(planned):
    task, result = planned
    t = dataclasses.replace(task, options=dataclasses.replace(task.options, time_constant=0.001))
    problems = cert.validate_strategy(t, result.strategy)
    assert any("timeConstant" in reason for _, reason in problems)


@pytest.mark.parametrize(
    "change",
    [
        {"velocity_min": -0.5, "velocity_max": 0.5},  # wider, still below free flight's component
        {"velocity_min": -0.045, "velocity_max": 0.2},  # lopsided, still around the floor's zero
        {"velocity_axis": math.pi / 2 - 1e-3},  # slightly tilted: the slide's component stays tiny
    ],
)
def test_sound_mutants_are_certified_and_succeed_in_closed_loop(planned, change):
    """Mutants the velocity model says still work: certified (the checker is not merely
    refusing everything that differs), and then they succeed in every closed-loop run."""
    task, result = planned
    mutant = with_predicate(result.strategy, **change)
    assert _certified(task, mutant)
    report = simulate_strategy(task, mutant, Executor, 25, seed=11, sensing="at-bound")
    assert report.successes == report.runs == 25, [f.reason for f in report.failures]


# -- the velocity sets, against brute force ----------------------------------------


def test_component_ranges_contain_every_sampled_velocity():
    """The planner's float range and the checker's exact bounds of u · v over a cone's unit
    vectors hold every sampled direction, and are tight (brute force over 400 directions)."""
    import random

    from finemotion.core.projection import VelocityMark

    rng = random.Random(3)
    for _ in range(60):
        theta, half, axis = rng.uniform(-4, 4), rng.uniform(0.0, 1.4), rng.uniform(-4, 4)
        samples = [math.cos(theta - half + 2 * half * k / 399 - axis) for k in range(400)]
        lo, hi = VelocityMark(axis, 0.0, 0.0, 0.0, 0.0).component_range(theta, half)
        assert lo <= min(samples) + 1e-12 and max(samples) <= hi + 1e-12
        assert min(samples) - lo < 1e-4 and hi - max(samples) < 1e-4
        cone = cert.cone_of(theta, half, 1e-4)
        rule = cert.VelocityRule(
            dataclasses.replace(_mutant_predicate(), velocity_axis=axis, velocity_min=0.0, velocity_max=0.0),
            cert.Q(0),
            cert.Q(0),
        )
        qlo, qhi = rule.free_range(cone)
        assert float(qlo) <= min(samples) + 1e-12 and max(samples) <= float(qhi) + 1e-12
        assert min(samples) - float(qlo) < 1e-3 and float(qhi) - max(samples) < 1e-3


def _mutant_predicate():
    from finemotion.model import TerminationPredicate

    return TerminationPredicate(kind=PredicateKind.VELOCITY)


def test_wall_velocity_tests_against_brute_force():
    """May fire: some σ t̂ (σ in one of the wall's speed spans) has a component in W; must fire:
    every s t̂ (|s| <= 1) has it in M (sampled σ).  The planner's may-fire test
    (``VelocityMark``) says so wherever the checker's does."""
    import random

    from finemotion.core.mechanics import Behaviour
    from finemotion.core.projection import VelocityMark
    from finemotion.model import TerminationPredicate

    rng = random.Random(8)
    fired = 0
    for _ in range(600):
        axis = rng.uniform(-4, 4)
        lo = rng.uniform(-1.2, 1.0)
        hi = lo + rng.uniform(0.0, 1.5)
        eps = rng.uniform(0.0, 0.1)
        s = rng.choice([0.05, 0.1, 0.3, 1.0])
        stop, fwd, back = (rng.random() < 0.5 for _ in range(3))
        t = (cert.Q(rng.randint(-5, 5)), cert.Q(rng.randint(-5, 5)))
        if t == (0, 0):
            continue
        pred = TerminationPredicate(kind=PredicateKind.VELOCITY, velocity_axis=axis, velocity_min=lo, velocity_max=hi)
        rule = cert.VelocityRule(pred, cert.Q(eps), cert.Q(0))
        n = math.hypot(float(t[0]), float(t[1]))
        a = (math.cos(axis) * float(t[0]) + math.sin(axis) * float(t[1])) / n
        e = eps + 1e-9
        if rule.wall_must_fire(t):
            assert all(lo + eps - 1e-9 <= a * (-1 + 2 * k / 200) <= hi - eps + 1e-9 for k in range(201))
        spans = rule.wall_speeds(stop, fwd, back, cert.Q(s))
        sigmas = [float(x0) + (float(x1) - float(x0)) * k / 100 for x0, x1 in spans for k in range(101)]
        # The spans are the wall's speeds: slow either way where it may stop, fast each way it slides.
        assert 0.0 in sigmas if stop else all(abs(x) >= s - 1e-12 for x in sigmas)
        may = rule.speeds_may_fire(t, spans)
        if any(lo - e <= a * x <= hi + e for x in sigmas):
            assert may
            fired += 1
        beh = Behaviour(
            may_stop=stop, must_stop=False, slide_back=back, slide_forward=fwd, may_leave=False, covered=True
        )
        mark = VelocityMark(axis, lo, hi, eps * (1 + 1e-3) + 1e-9, 0.0, terminal=True)
        if may:
            assert mark.speeds_may_fire((float(t[0]), float(t[1])), mark.wall_speeds(beh, s))
    assert fired > 50


def test_a_refused_mutant_really_fails(planned):
    """The mutants are not straw men: the widened interval, which the checker refuses, fires in
    free flight above the goal in closed loop (measured: 0 of 100 runs succeed; also 0/100 for
    the wrong component and 22/100 for the moved interval, too slow to simulate here)."""
    task, result = planned
    mutant = with_predicate(result.strategy, velocity_min=-0.99, velocity_max=0.99)
    assert not _certified(task, mutant)
    report = simulate_strategy(task, mutant, Executor, 10, seed=7, sensing="at-bound")
    assert report.successes < report.runs
    assert any("done outside the goal" in f.reason for f in report.failures)


def test_a_larger_sensing_error_within_the_interval_is_certified_and_succeeds(planned):
    """ε_s raised from 0.04 to 0.045, still below the planned interval's 0.06 and the stop
    threshold: certified, and every closed-loop run (velocity errors of 0.045) succeeds."""
    task, result = planned
    t = dataclasses.replace(task, eps_s=0.045)
    assert _certified(t, result.strategy)
    report = simulate_strategy(t, result.strategy, Executor, 25, seed=13, sensing="at-bound")
    assert report.successes == report.runs == 25, [f.reason for f in report.failures]
