"""Worst-case execution times the checker proves (Certificate.execution, docs/checker.md §1).

* Where a bound is PROVED no closed-loop run takes longer: every reference
  strategy's proved bound from the top level is checked against the slowest
  of many runs with the sensing error at its bound, adversarial and mixed.
* Where the part may creep (stick and slide slowly by turns) the model admits
  no bound, and the certificate says so with the place, instead of a number.
* A declared time constant (a part with mass) gets no bound.
* The same task in another length unit gets the same times.
"""

from __future__ import annotations

import dataclasses

import pytest

from finemotion.core.certify import Verdict, check
from finemotion.core.closedloop import simulate_strategy
from finemotion.core.frame import scale_strategy, scale_task
from finemotion.executor import Executor

#: Closed-loop runs per sensing mode.
RUNS = 150


@pytest.mark.parametrize("name", ["chamfered-peg", "lmt-fig10-biased-search", "lmt-fig11-two-motions", "sliding-goal"])
def test_no_run_takes_longer_than_a_proved_bound(planned, name):
    task, space, result = planned(name)
    cert = result.certificate
    assert cert.certified and len(cert.execution) == len(result.strategy.levels)
    top = cert.execution[0]
    if top.verdict is not Verdict.PROVED:
        # The only reason these tasks have: a place where the part may creep (the test below).
        assert "creep" in top.detail and top.to_goal_seconds == 0, top.detail
        return
    assert top.to_goal_seconds >= top.seconds > 0
    for sensing in ("at-bound", "adversarial", "mixed"):
        rep = simulate_strategy(task, result.strategy, Executor, RUNS, seed=7, space=space, sensing=sensing)
        assert rep.successes == rep.runs == RUNS
        assert rep.max_time <= top.to_goal_seconds, (sensing, rep.max_time, top.to_goal_seconds)


def test_a_place_where_the_part_may_creep_gets_no_bound(planned):
    """fig17's level 2 ends one region's motion at the hole's edge, where a push may stick or slide
    slowly: under a time-varying error the part can creep there without the stop rule firing."""
    task, _, result = planned("lmt-fig17-sensing")
    by_level = {e.level: e for e in result.certificate.execution}
    top = by_level[max(by_level)]
    assert top.verdict is Verdict.UNKNOWN and "creep" in top.detail and top.seconds == 0
    # The level below is bounded on its own.
    low = by_level[min(by_level)]
    assert low.verdict is Verdict.PROVED and low.seconds > 0


def test_a_part_with_mass_gets_no_bound_and_the_length_unit_does_not_matter(planned):
    task, _, result = planned("chamfered-peg")
    heavy = dataclasses.replace(task, options=dataclasses.replace(task.options, time_constant=0.01))
    cert = check(heavy, result.strategy)
    if cert.certified:
        assert all(e.verdict is Verdict.UNKNOWN and "mass" in e.detail for e in cert.execution)
    # The same task and strategy in a unit 1024 times smaller: the same times.
    base = result.certificate.execution[0]
    assert base.verdict is Verdict.PROVED
    scaled = check(scale_task(task, 1024.0), scale_strategy(result.strategy, 1024.0))
    assert scaled.certified
    big = scaled.execution[0]
    assert big.verdict is Verdict.PROVED and big.nominal_speed == 1024 * base.nominal_speed
    assert big.seconds == pytest.approx(base.seconds, rel=1e-6)
