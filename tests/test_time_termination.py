"""Time termination (LMT §2.5 (3)): docs/DESIGN.md §3.11.

* The task's ``uncertainty.speedMin``: validated (a field error naming it), and
  absent from the hash when absent.
* The checker's speed sets hold every velocity they stand for (brute force).
* The planner: ``dead-reckoning`` (a mid-air goal smaller than the sensing
  error) is infeasible without a speed declaration and plans, with it, to a
  STICK motion into the corner and a TIME motion out of it; certified, and every
  closed-loop run (sensing errors at their bound, speeds sampled in range)
  succeeds with the last motion ended by its duration.  A task in millimetres
  gets the same strategy, scaled.
* The checker, adversarially: durations, directions and obstacles that make
  the motion miss the goal or touch something are refused, and where a
  mutant is certified it succeeds in closed loop.
"""

from __future__ import annotations

import json
import math
import random
from dataclasses import replace
from pathlib import Path

import pytest

from finemotion.core import certify as cert
from finemotion.core import pipeline
from finemotion.core import synthesis as syn
from finemotion.core.closedloop import simulate_strategy
from finemotion.core.task import task_hash
from finemotion.executor import DecisionKind, Executor, UnsupportedStrategy
from finemotion.model import PlanStatus, PredicateKind, Strategy
from finemotion.taskmodel import TaskValidationError, parse_task_json

EXAMPLE = Path(__file__).resolve().parent.parent / "finemotion" / "examples" / "dead-reckoning.json"


def _dict() -> dict:
    return json.loads(EXAMPLE.read_text())


def _parse(d: dict):
    return parse_task_json(json.dumps(d))[1]


@pytest.fixture(scope="module")
def planned():
    task = _parse(_dict())
    return task, syn.synthesize(task)


def _timed_regions(strategy):
    return [p for lv in strategy.levels for p in lv.policy if p.predicate and p.predicate.kind is PredicateKind.TIME]


def _with_time(strategy, **change):
    levels = []
    for lv in strategy.levels:
        policy = tuple(
            replace(p, predicate=replace(p.predicate, **change))
            if p.predicate and p.predicate.kind is PredicateKind.TIME
            else p
            for p in lv.policy
        )
        levels.append(replace(lv, policy=policy))
    return replace(strategy, levels=tuple(levels))


def _with_time_direction(strategy, delta: float):
    levels = []
    for lv in strategy.levels:
        policy = tuple(
            replace(p, direction=p.direction + delta, margin=0.0)
            if p.predicate and p.predicate.kind is PredicateKind.TIME
            else p
            for p in lv.policy
        )
        levels.append(replace(lv, policy=policy))
    return replace(strategy, levels=tuple(levels))


# -- the task ----------------------------------------------------------------


@pytest.mark.parametrize(
    "value, extra, words",
    [
        (0.0, {}, "must lie in (0, 1]"),
        (1.2, {}, "must lie in (0, 1]"),
        (0.05, {}, "could read as stopped"),
        ("NaN", {}, "not a finite number"),
        (0.9, {"velocitySensing": 0.02}, "cannot be declared with uncertainty.velocity_sensing"),
    ],
)
def test_speed_min_is_validated(value, extra, words):
    d = _dict()
    d["uncertainty"]["speedMin"] = value
    d["uncertainty"].update(extra)
    with pytest.raises(TaskValidationError) as err:
        _parse(d)
    assert "uncertainty.speed_min" in str(err.value) and words in str(err.value)


def test_speed_min_is_optional_and_hashed_only_when_declared():
    d = _dict()
    task = _parse(d)
    assert task.speed_min == 0.95
    del d["uncertainty"]["speedMin"]
    bare = _parse(d)
    assert bare.speed_min is None and bare.speed_floor == 1.0
    assert task_hash(bare) == task_hash(replace(task, speed_min=None))
    assert task_hash(task) != task_hash(bare)
    # A slower part may make a slide slow enough to end a motion: the planner counts that.
    assert task.may_end_speed == pytest.approx(bare.may_end_speed / 0.95)


# -- the checker's speed sets ---------------------------------------------------


def test_speed_sets_hold_every_velocity():
    rng = random.Random(3)
    for _ in range(60):
        theta, eps = rng.uniform(-math.pi, math.pi), rng.uniform(0.0, 1.5)
        speed, floor = cert.Q(rng.choice([1, 2, 1 / 2])), cert.Q(rng.choice([1, 0.95, 0.5, 0.2]))
        c0, c1 = cert.speed_sets(cert.cone_of(theta, eps, 1e-4), speed, floor)
        assert cert.convex_ccw(c0) and cert.convex_ccw(c1)
        for _ in range(30):
            a = theta + rng.uniform(-eps, eps)
            u = (math.cos(a), math.sin(a))
            s_all = rng.uniform(0.0, 1.0) * float(speed)
            s_fast = float(floor * speed) + rng.uniform(0.0, 1.0) * float(speed - floor * speed)
            assert cert.locate_convex((cert.Q(u[0] * s_all), cert.Q(u[1] * s_all)), c0) is not None
            assert cert.locate_convex((cert.Q(u[0] * s_fast), cert.Q(u[1] * s_fast)), c1) is not None


# -- the executor ----------------------------------------------------------------


def test_the_executor_fires_at_the_first_step_after_the_duration(planned):
    _, result = planned
    last = replace(result.strategy, levels=result.strategy.levels[-1:])  # the TIME level alone
    ex = Executor(last, nominal_speed=result.strategy.assumptions.nominal_speed)
    assert ex.start((0.0, 0.0)) is not None
    duration = _timed_regions(result.strategy)[0].predicate.max_duration
    t, dec = 0.0, None
    for _ in range(int(duration / 0.01) + 10):
        dec = ex.step((0.1, 0.1), (0.5, 0.5), 0.01)
        t += 0.01
        if dec.kind != DecisionKind.CONTINUE:
            break
    assert dec is not None and dec.kind == DecisionKind.DONE and dec.reason == "time predicate fired"
    assert duration <= t + 1e-9 < duration + 0.01 + 1e-9
    # Stepped more slowly than the control period, it faults rather than run on an unproved premise.
    slow = Executor(last, nominal_speed=result.strategy.assumptions.nominal_speed)
    slow.start((0.0, 0.0))
    assert slow.step((0.1, 0.1), (0.5, 0.5), 0.05).kind == DecisionKind.FAULT


def test_a_duration_on_another_kind_and_a_bad_duration_are_refused(planned):
    _, result = planned
    stick = [p for p in result.strategy.levels[0].policy if not p.done][0]
    bad = replace(stick, predicate=replace(stick.predicate, max_duration=2.0))
    levels = (replace(result.strategy.levels[0], policy=(bad,)),) + result.strategy.levels[1:]
    with pytest.raises(UnsupportedStrategy, match="only a TIME predicate has a duration"):
        Executor(replace(result.strategy, levels=levels))
    for d in (0.0, -1.0, 1e9, float("nan")):
        with pytest.raises(UnsupportedStrategy, match="maxDuration"):
            Executor(_with_time(result.strategy, max_duration=d))


# -- the planner ------------------------------------------------------------------


def test_dead_reckoning_plans_a_corner_then_a_timed_motion(planned):
    task, result = planned
    assert result.status is PlanStatus.EXACT_SOLUTION and result.certified, result.reason
    first, last = result.strategy.levels
    assert {p.predicate.kind for p in first.policy if not p.done} == {PredicateKind.STICK}
    timed = _timed_regions(result.strategy)
    assert timed and all(p in last.policy for p in timed)
    for p in timed:
        assert p.predicate.max_duration > 0 and abs(p.direction - math.pi / 4) < 0.2
    assert all(o.verdict.name == "PROVED" for o in result.certificate.obligations)
    # Its worst-case time is proved too: the duration plus one control period.
    bounds = {e.level: e for e in result.certificate.execution}
    assert bounds[1].verdict.name == "PROVED"
    assert bounds[1].seconds == pytest.approx(max(p.predicate.max_duration for p in timed) + 0.01)


def test_dead_reckoning_succeeds_in_closed_loop(planned):
    task, result = planned
    report = simulate_strategy(task, result.strategy, Executor, 150, seed=2, sensing="at-bound")
    assert report.successes == report.runs == 150, [f.reason for f in report.failures]


def test_without_a_speed_declaration_the_mid_air_goal_is_infeasible():
    d = _dict()
    del d["uncertainty"]["speedMin"]
    result = syn.synthesize(_parse(d), certify=False)
    assert result.status is PlanStatus.INFEASIBLE


def test_a_task_in_millimetres_gets_the_same_durations(planned):
    _, result = planned
    d = _dict()
    k = 1000.0
    for ob in d["obstacles"]:
        for p in ob["points"]:
            p["x"], p["y"] = p["x"] * k, p["y"] * k
    for key in ("start", "goal"):
        for p in d[key]["points"]:
            p["x"], p["y"] = p["x"] * k, p["y"] * k
    for key in ("min", "max"):
        d["workspace"][key] = {a: v * k for a, v in d["workspace"][key].items()}
    d["uncertainty"]["position"] *= k
    mm = syn.synthesize(_parse(d), certify=False)
    assert mm.status is PlanStatus.EXACT_SOLUTION

    # The nominal speed is one length unit per second, the unit a power of two per task (docs/DESIGN.md
    # §2.1): 1 cm/s here, 512 mm/s there, so the two tasks differ in how far the acceleration time and
    # a control period carry the part, and the duration grid lands on another feasible value.  The
    # command is the same, and so, to within a few grid steps, is the distance travelled.
    def travel(strategy, scale):
        speed = strategy.assumptions.nominal_speed
        return sorted(
            (round(p.direction, 9), p.predicate.max_duration * speed / scale) for p in _timed_regions(strategy)
        )

    got, want = travel(mm.strategy, k), travel(result.strategy, 1.0)
    assert [g[0] for g in got] == [w[0] for w in want]
    assert all(g[1] == pytest.approx(w[1], rel=0.05) for g, w in zip(got, want)), (got, want)


# -- the checker, adversarially ---------------------------------------------------


def _certified(task, strategy) -> bool:
    return pipeline.certify_strategy(task, strategy).certificate.certified


@pytest.mark.parametrize("factor", [0.7, 0.8, 1.35, 1.5])
def test_a_duration_off_the_goal_is_refused(planned, factor):
    task, result = planned
    t = _timed_regions(result.strategy)[0].predicate.max_duration
    mutant = _with_time(result.strategy, max_duration=t * factor)
    r = cert.check(task, mutant)
    assert not r.certified
    assert any("may end outside the goal" in o.detail for o in r.obligations), [o.detail for o in r.obligations]


def test_a_turned_command_is_refused(planned):
    """Turned by 0.35 rad the part passes 0.9 beside the goal's centre, whose half-diagonal is 0.57."""
    task, result = planned
    r = cert.check(task, _with_time_direction(result.strategy, 0.35))
    assert not r.certified
    assert any("may end outside the goal" in o.detail for o in r.obligations)


def test_an_obstacle_in_the_way_is_refused(planned):
    task, result = planned
    d = _dict()
    d["obstacles"].append(
        {"points": [{"x": 1.0, "y": 0.9}, {"x": 1.2, "y": 0.9}, {"x": 1.2, "y": 1.1}, {"x": 1.0, "y": 1.1}]}
    )
    blocked = _parse(d)
    r = cert.check(blocked, replace(result.strategy, task_hash=task_hash(blocked)))
    assert not r.certified
    assert any("may touch an obstacle" in o.detail for o in r.obligations)


def test_time_on_an_earlier_motion_and_without_speed_min_are_refused(planned):
    task, result = planned
    first = result.strategy.levels[0]
    timed_first = tuple(
        replace(p, predicate=replace(p.predicate, kind=PredicateKind.TIME, max_duration=1.0)) if not p.done else p
        for p in first.policy
    )
    early = replace(result.strategy, levels=(replace(first, policy=timed_first),) + result.strategy.levels[1:])
    assert any("only on the last motion" in why for _, why in cert.validate_strategy(task, early))
    bare = replace(task, speed_min=None)
    assert any("uncertainty.speedMin" in why for _, why in cert.validate_strategy(bare, result.strategy))


def test_certified_durations_succeed_and_refused_ones_are_refused_for_a_reason(planned):
    """Sweep the duration across the goal: every certified one succeeds in closed loop, and the
    certified ones form one interval around the planned duration."""
    task, result = planned
    t0 = _timed_regions(result.strategy)[0].predicate.max_duration
    verdicts = []
    for f in (0.9, 0.95, 1.0, 1.05, 1.1):
        mutant = _with_time(result.strategy, max_duration=t0 * f)
        ok = cert.check(task, mutant).certified
        verdicts.append(ok)
        if ok:
            report = simulate_strategy(task, mutant, Executor, 25, seed=int(f * 100), sensing="at-bound")
            assert report.successes == report.runs, (f, [x.reason for x in report.failures])
    assert verdicts[2]
    first, last = verdicts.index(True), len(verdicts) - 1 - verdicts[::-1].index(True)
    assert all(verdicts[first : last + 1])


def test_the_strategy_file_round_trips(planned):
    _, result = planned
    again = Strategy.from_dict(json.loads(json.dumps(result.strategy.to_dict())))
    assert _timed_regions(again)[0].predicate.max_duration == _timed_regions(result.strategy)[0].predicate.max_duration


def test_the_urscript_export_refuses_a_timed_motion(planned):
    from finemotion.urscript import ExportError, URScriptOptions, build_program

    _, result = planned
    with pytest.raises(ExportError) as err:
        build_program(result.strategy, URScriptOptions(unit_m=0.01))
    assert "TIME" in str(err.value) and "predicate.kind" in str(err.value)


# -- found by review: both certified before their fix, and really failed ----------------------


def _wide_cone_case(duration: float = 8.0):
    """A TIME region under a 70° control error (ε_v = 1.2217), the goal the checker's own end set
    grown by 1e-4: full speed along one edge of the cone ends outside it."""
    theta, eps = math.radians(110), 1.2217
    start = [(-0.1, -0.1), (0.1, -0.1), (0.1, 0.1), (-0.1, 0.1)]
    cone = cert.cone_of(theta, eps, 1e-4)
    speed = 0.5  # the length unit of a 20-wide workspace
    # The end set as the checker computed it before the fix: C1 clipped by the edges' σ V l alone.
    c0, _ = cert.speed_sets(cone, cert.Q(speed), cert.Q(95, 100))
    e1, e2 = cert.dir_of(cone[0]), cert.dir_of(cone[0] + cone[1])
    m = cert.add(e1, e2)
    low = min(cert.dot(e, m) / cert._sqrt_upper(cert.dot(e, e)) for e in (e1, e2))
    c1 = cert.hull(cert._clip_dot(c0, m, cert.Q(95, 100) * cert.Q(speed) * low))
    t, accel, step = cert.Q(duration), cert.Q(1, 10), cert.Q(1, 100)
    end = cert.minkowski(
        cert.minkowski([cert.scale(p, accel) for p in c0], [cert.scale(p, t - accel) for p in c1]),
        [cert.scale(p, step) for p in c0],
    )
    final = cert.minkowski([(cert.Q(x), cert.Q(y)) for x, y in start], end)
    cx = sum(float(p[0]) for p in final) / len(final)
    cy = sum(float(p[1]) for p in final) / len(final)
    goal = [(cx + (float(x) - cx) * 1.0001, cy + (float(y) - cy) * 1.0001) for x, y in final]

    def pts(ring):
        return [{"x": x, "y": y} for x, y in ring]

    d = {
        "name": "wide-cone-time",
        "obstacles": [{"points": pts([(-9, -9), (-8, -9), (-8, -8), (-9, -8)]), "friction": 0.3}],
        "workspace": {"min": {"x": -10, "y": -10}, "max": {"x": 10, "y": 10}},
        "start": {"points": pts(start)},
        "goal": {"points": pts(goal)},
        "uncertainty": {"position": 0.05, "velocityAngle": eps, "speedMin": 0.95},
        "friction": 0.3,
        "options": {"maxMotions": 1},
    }
    task = _parse(d)
    area = {"exterior": {"points": pts(start)}}
    strategy = {
        "formatVersion": "1",
        "taskHash": task_hash(task),
        "taskName": d["name"],
        "assumptions": {
            "positionUncertainty": 0.05,
            "velocityAngle": eps,
            "friction": 0.3,
            "timeVaryingError": True,
            "stopSpeedFraction": 0.05,
            "settleTime": 0.2,
            "coneWidening": 0.0001,
            "ballSides": 16,
            "nominalSpeed": speed,
            "accelerationTime": 0.1,
            "stopSpeedMargin": 2.0,
            "controlPeriod": 0.01,
        },
        "levels": [
            {
                "level": 1,
                "subgoal": {"areas": [area]},
                "cells": [{"areas": [area]}],
                "policy": [
                    {
                        "observation": [{"exterior": {"points": pts([(-1, -1), (1, -1), (1, 1), (-1, 1)])}}],
                        "direction": theta,
                        "predicate": {
                            "kind": "PREDICATE_KIND_TIME",
                            "speedThreshold": 0.05,
                            "settleTime": 0.2,
                            "maxDuration": duration,
                        },
                        "consistentCells": [0],
                    }
                ],
            }
        ],
        "goal": {},
    }
    return task, strategy, theta - eps, speed


def test_a_wide_cone_keeps_the_fastest_velocity_along_its_edge():
    """C1 must hold full speed along an edge more than 90° from the sum of the edge vectors."""
    task, strategy, edge, speed = _wide_cone_case()
    assert not cert.check(task, strategy).certified
    # The motion the refused end set missed: constant full speed along the cone's edge, which the
    # executor ends by its duration outside the goal.
    ex = Executor(strategy, nominal_speed=speed)
    pos = (0.1, -0.1)
    ex.start(pos)
    v = (speed * math.cos(edge), speed * math.sin(edge))
    for _ in range(2000):
        pos = (pos[0] + v[0] * 0.01, pos[1] + v[1] * 0.01)
        dec = ex.step(pos, v, 0.01)
        if dec.kind != DecisionKind.CONTINUE:
            break
    assert dec.reason == "time predicate fired"
    goal = [(cert.Q(x), cert.Q(y)) for x, y in task.goal]
    assert cert.locate_convex((cert.Q(pos[0]), cert.Q(pos[1])), cert.hull(goal)) is None


def test_a_stop_threshold_above_the_slowest_free_flight_is_refused(planned):
    """With speedMin σ, free flight at σ × nominal must not read as stopped: a threshold above
    σ / k (k the stop margin) is refused, naming the field (a threshold of 0.6 with σ = 0.5 was
    certified on free-space-goal and failed 35 of 100 adversarial runs, stopped in mid-air)."""
    task, result = planned
    levels = tuple(
        replace(
            lv,
            policy=tuple(
                replace(p, predicate=replace(p.predicate, speed_threshold=0.6)) if p.predicate else p for p in lv.policy
            ),
        )
        for lv in result.strategy.levels
    )
    problems = cert.validate_strategy(task, replace(result.strategy, levels=levels))
    assert any(field.endswith("speedThreshold") and "speedMin" in why for field, why in problems), problems


@pytest.mark.parametrize("factor", [0.7, 1.5])
def test_a_duration_off_the_goal_is_refuted_by_a_timed_execution(planned, factor):
    """The counterexample search runs the timed motion with the executor: a duration that ends
    the motion short of the goal, or past it, is REFUTED by an execution that re-runs to a
    failure; the same execution at a speed below the declared minimum is no counterexample."""
    import dataclasses

    from finemotion.core.replay import make_replay, replay_counterexample

    task, result = planned
    t = _timed_regions(result.strategy)[0].predicate.max_duration
    mutant = _with_time(result.strategy, max_duration=t * factor)
    r = cert.check(task, mutant, replay=make_replay(task, mutant, executor_factory=Executor))
    refuted = [o for o in r.obligations if o.verdict.name == "REFUTED"]
    assert refuted, [(o.kind.name, o.verdict.name, o.detail) for o in r.obligations]
    cex = refuted[0].counterexample
    assert "+sense(" in cex.failure and replay_counterexample(task, mutant, cex, Executor), cex.failure
    head, _, tail = cex.failure.rpartition("+sense(")
    values = tail.rstrip(")").split(",")
    values[4] = repr(task.speed_min * 0.5)
    slow = dataclasses.replace(cex, failure=head + "+sense(" + ",".join(values) + ")")
    assert not replay_counterexample(task, mutant, slow, Executor)
