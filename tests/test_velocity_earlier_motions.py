"""VELOCITY termination of a motion before the last (LMT §2.5 (2), Fig. 11): docs/DESIGN.md §3.8, §4 step 8.

* LMT Fig. 11 with velocity sensing and ``options.preferVelocity`` plans the
  way LMT describe it: the first motion ends when the x component of the
  observed velocity is (within the sensing error of) zero, on the hole's
  right wall or the step's, the second by sticking in the hole's
  bottom-left corner; certified, and every closed-loop run (sensing errors
  at their bounds) succeeds with the first motion ended by the predicate.
* Without ``preferVelocity`` the simplest predicate that certifies, STICK,
  is kept.
* Mutants of the first motion's predicate that may fire on the floor or in
  free flight are refused (one really fails in closed loop); a narrower
  interval, which only fires less, stays certified and succeeds.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from finemotion.core import certify as cert
from finemotion.core import pipeline
from finemotion.core import synthesis as syn
from finemotion.core.closedloop import simulate_strategy
from finemotion.executor import Executor
from finemotion.model import PlanStatus, PredicateKind
from finemotion.taskmodel import TaskValidationError, parse_task_json

EXAMPLE = Path(__file__).resolve().parent.parent / "finemotion" / "examples" / "lmt-fig11-two-motions.json"


def _task(prefer: bool = True, sensing=0.02):
    d = json.loads(EXAMPLE.read_text())
    if sensing is not None:
        d["uncertainty"]["velocitySensing"] = sensing
    if prefer:
        d["options"]["preferVelocity"] = True
    return parse_task_json(json.dumps(d))[1]


@pytest.fixture(scope="module")
def planned():
    task = _task()
    return task, syn.synthesize(task)


def _first_motion(strategy):
    return [p for p in strategy.levels[0].policy if not p.done]


def _with_first_predicate(strategy, **change):
    """``strategy`` with ``change`` made to the first motion's predicates, its witnesses dropped."""
    first = strategy.levels[0]
    policy = tuple(
        p if p.done else replace(p, predicate=replace(p.predicate, **change), witness=None) for p in first.policy
    )
    return replace(strategy, levels=(replace(first, policy=policy), *strategy.levels[1:]))


def _certified(task, strategy) -> bool:
    """Certified with the witnesses the builder makes for it (the checker alone decides)."""
    return cert.check(task, pipeline.complete_evidence(task, strategy)[0]).certified


class _Counting(Executor):
    """The executor, counting why the first motion of each run ended."""

    ended: list = []

    def _motion_ended(self, observed_position, why):
        if self._index == 0:
            _Counting.ended.append(why)
        return super()._motion_ended(observed_position, why)


def test_lmt_fig11_ends_its_first_motion_by_velocity(planned):
    task, result = planned
    assert result.certified, result.reason
    strategy = result.strategy
    assert len(strategy.levels) == 2
    first = _first_motion(strategy)
    assert first and all(p.predicate.kind is PredicateKind.VELOCITY for p in first)
    for p in first:
        # "The x component of observed velocity is zero": the axis is x (modulo a half-turn), the interval
        # holds 0 and is no wider than the sensing error allows to mean "on a vertical wall".
        assert abs(math.sin(p.predicate.velocity_axis)) < 1e-9
        assert p.predicate.velocity_min < 0 < p.predicate.velocity_max <= 0.1
        assert math.cos(p.direction) > 0.9  # to the right, toward the walls right of the hole
    last = [p for p in strategy.levels[1].policy if not p.done]
    assert last and all(p.predicate.kind is PredicateKind.STICK for p in last)
    # The certificate proves every obligation of the VELOCITY motion (none UNKNOWN).
    assert all(o.verdict.name == "PROVED" for o in result.certificate.obligations)


def test_lmt_fig11_velocity_strategy_succeeds_in_closed_loop(planned):
    task, result = planned
    _Counting.ended = []
    report = simulate_strategy(task, result.strategy, _Counting, 60, seed=3, sensing="at-bound")
    assert report.successes == report.runs == 60, [f.reason for f in report.failures]
    assert _Counting.ended.count("velocity predicate fired") == 60, _Counting.ended


def test_without_the_preference_sticking_is_kept():
    result = syn.synthesize(_task(prefer=False), certify=False)
    assert result.status is PlanStatus.EXACT_SOLUTION
    kinds = {p.predicate.kind for lv in result.strategy.levels for p in lv.policy if not p.done}
    assert kinds == {PredicateKind.STICK}


@pytest.mark.parametrize(
    "name, change",
    [
        # "y component zero": sliding along the floor reads so; the floor left of the hole is no subgoal place.
        ("y axis", {"velocity_axis": math.pi / 2}),
        # Sliding right along the floor (faster than the stop speed) reads as 0.1 .. 1.
        ("interval off zero", {"velocity_min": 0.2, "velocity_max": 0.4}),
        # Free flight reads as up to 1 along x: it may fire in mid-air.
        ("interval widened", {"velocity_min": -0.99, "velocity_max": 0.99}),
    ],
)
def test_mutants_that_may_fire_outside_the_subgoal_are_refused(planned, name, change):
    task, result = planned
    assert not _certified(task, _with_first_predicate(result.strategy, **change)), name


def test_a_refused_mutant_really_fails(planned):
    """The y-axis mutant ends the first motion on the floor left of the hole, from where the second
    motion cannot reach the goal."""
    task, result = planned
    mutant = _with_first_predicate(result.strategy, velocity_axis=math.pi / 2)
    mutant = pipeline.complete_evidence(task, mutant)[0]
    report = simulate_strategy(task, mutant, Executor, 30, seed=5, sensing="at-bound")
    assert report.successes < report.runs


def test_a_narrower_interval_only_fires_less_and_stays_certified(planned):
    task, result = planned
    narrow = _with_first_predicate(result.strategy, velocity_min=-1e-3, velocity_max=1e-3)
    assert _certified(task, narrow)
    narrow = pipeline.complete_evidence(task, narrow)[0]
    report = simulate_strategy(task, narrow, Executor, 20, seed=6, sensing="at-bound")
    assert report.successes == report.runs == 20, [f.reason for f in report.failures]


def test_prefer_velocity_needs_velocity_sensing():
    d = json.loads(EXAMPLE.read_text())
    d["options"]["preferVelocity"] = True
    with pytest.raises(TaskValidationError) as err:
        parse_task_json(json.dumps(d))
    assert "options.prefer_velocity" in str(err.value) and "velocity_sensing" in str(err.value)
