"""Adversarial inputs against POSITION termination and error detection (EDR).

Each test states an attack on the checker's new obligations and what must
happen: the checker refuses it (naming the field or obligation), or, where the
attack leaves a sound strategy, it certifies it and the closed loop agrees.
The strategies are variants of the hand-built mid-air strategy of
tests/test_position_termination.py.
"""

from __future__ import annotations

import copy
import json
import math
import multiprocessing as mp

import pytest

from finemotion.core import certify
from finemotion.core.closedloop import simulate_strategy
from finemotion.executor import Executor, ball_inside
from finemotion.taskmodel import parse_task_json
from tests import test_position_termination as pt

REGION = pt.REGION
_poly = pt._poly
OBSERVATION = [{"exterior": _poly([(8.5, 13.5), (11.5, 13.5), (11.5, 15.5), (8.5, 15.5)])}]


def _task(**options):
    tj = copy.deepcopy(pt.TASK)
    tj["options"].update(options)
    return parse_task_json(json.dumps(tj))[1]


@pytest.fixture(scope="module")
def task():
    return _task()


def _fields(task, s) -> list:
    return [p for p, _ in certify.validate_strategy(task, s)]


def _unproved(cert) -> list:
    return [(o.kind.name, o.verdict.name, o.detail) for o in cert.obligations if o.verdict.name != "PROVED"]


def _validate_in_child(q, ring):
    q.put(certify.validate_strategy(_task(), pt.strategy(**{f"{REGION}.predicate.goal": _poly(ring)})))


# -- POSITION: the polygon ----------------------------------------------------------------------


#: A ring that crosses itself many times; shapely's constrained triangulation
#: does not return on it (GEOS loops), so it must be refused before it is triangulated.
TANGLE = [(6 + 2 * x, 5 + y) for x, y in [(0, 1), (2, 3), (4, 3), (1, 0), (1, 4), (3, 3), (2, 0), (0, 0)]]


def test_a_tangled_position_polygon_is_refused_and_the_validator_returns():
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_validate_in_child, args=(q, TANGLE), daemon=True)
    p.start()
    p.join(60)
    hung = p.is_alive()
    if hung:
        p.kill()
        p.join()
    assert not hung, "validating a strategy with a self-crossing POSITION polygon did not return within 60 s"
    problems = q.get(timeout=10)
    assert any(f == "levels[0].policy[0].predicate.goal" and "simple polygon" in r for f, r in problems), problems


@pytest.mark.parametrize(
    "ring",
    [
        # Two lobes touching at a vertex, one of them outside the goal (x up to 16).
        [(10, 7.5), (10, 8.5), (7, 8.5), (7, 6.5), (10, 6.5), (10, 7.5), (16, 6.5), (16, 8.5)],
        # The goal's square wound twice.
        pt.GOAL + pt.GOAL,
        # A zero-width spike up into the start region.
        [(6, 6), (14, 6), (14, 9), (10, 9), (10, 14.5), (10, 9), (6, 9)],
    ],
    ids=["touching-lobes", "wound-twice", "spike"],
)
def test_a_position_polygon_that_is_not_simple_is_refused(task, ring):
    problems = certify.validate_strategy(task, pt.strategy(**{f"{REGION}.predicate.goal": _poly(ring)}))
    assert any(f == "levels[0].policy[0].predicate.goal" and "simple polygon" in r for f, r in problems), problems


@pytest.mark.parametrize("dx", [1e-9, math.ulp(14.0)])
def test_a_polygon_poking_out_of_the_goal_by_a_hair_is_not_certified(task, dx):
    poked = [(6, 6), (14 + dx, 6), (14, 9), (6, 9)]
    cert = certify.check(task, pt.strategy(**{f"{REGION}.predicate.goal": _poly(poked)}))
    assert not cert.certified
    assert any(k == "TERMINATION" and "not inside the goal" in d for k, _, d in _unproved(cert)), _unproved(cert)


def test_a_clockwise_polygon_with_repeated_and_collinear_points_means_the_same(task):
    """Valid input is not refused: the same goal, clockwise, with a repeated and a collinear vertex."""
    ring = [(6, 9), (14, 9), (14, 6), (10, 6), (6, 6), (6, 6)]
    s = pt.strategy(**{f"{REGION}.predicate.goal": _poly(ring)})
    cert = certify.check(task, s)
    assert cert.certified, _unproved(cert)
    report = simulate_strategy(task, s, Executor, 60, seed=11, sensing="adversarial")
    assert report.successes == report.runs == 60, report.failures[:2]


# -- POSITION: the ball and the control period ---------------------------------------------------


@pytest.mark.parametrize(
    "rho",
    [pt.EPS, pt.EPS * (1 + 5e-7), math.nextafter(pt.EPS * (1 + 1e-6), 0), float("nan"), float("inf"), 1e300, -pt.EPS],
)
def test_a_ball_at_or_just_below_the_bound_or_not_finite_is_refused(task, rho):
    assert "levels[0].policy[0].predicate.ballRadius" in _fields(
        task, pt.strategy(**{f"{REGION}.predicate.ballRadius": rho})
    )


@pytest.mark.parametrize("cp", [float("nan"), float("inf"), -0.01, 1.0 + 1e-9, 1e9])
def test_a_control_period_out_of_range_is_refused(task, cp):
    assert "assumptions.controlPeriod" in _fields(task, pt.strategy(**{"assumptions.controlPeriod": cp}))


def test_the_longest_control_period_leaves_no_absorbing_piece(task):
    cert = certify.check(task, pt.strategy(**{"assumptions.controlPeriod": 1.0}))
    assert not cert.certified
    assert any(k == "PRE_IMAGE" and "absorbing" in d for k, _, d in _unproved(cert)), _unproved(cert)


def test_a_tiny_control_period_is_certified_and_the_executor_holds_the_robot_to_it(task):
    s = pt.strategy(**{"assumptions.controlPeriod": 5e-324})
    assert certify.check(task, s).certified
    ex = Executor(s)
    ex.start((10.0, 14.5))
    assert ex.step((10.0, 14.4), (0.0, -1.0), 0.001).kind.value == "fault"


def _coasting_task(tau: float):
    """The mid-air task with a declared first-order time constant τ (seconds)."""
    return _task(timeConstant=tau, accelerationTime=0.4, settleTime=0.4)


def _coasting_strategy(rho: float) -> dict:
    s = pt.strategy(**{f"{REGION}.predicate.ballRadius": rho, f"{REGION}.predicate.settleTime": 0.4})
    s["assumptions"]["accelerationTime"] = 0.4
    return s


def test_a_part_with_mass_coasts_out_of_the_polygon_unless_the_ball_covers_it():
    """With a declared time constant τ the part, moving at the nominal speed when
    the predicate fires, coasts on for up to τ × speed after the command stops: the
    ball must exceed the sensing bound by that much, or the motion may end
    outside the goal.  Here τ = 3 s: a part falling through the 3-high goal fires
    near its top edge and coasts 3 units, below its bottom."""
    tau = 3.0
    task = _coasting_task(tau)
    # The firing point the adversary picks: the observation ε above the part, the ball touching the top edge.
    fire_y = 9 - (pt.EPS * 1.001) - pt.EPS
    assert ball_inside((10.0, fire_y + pt.EPS), pt.GOAL, pt.EPS * 1.001)
    assert fire_y - tau * 1.0 < 6  # first-order lag: it coasts τ × v before rest, out of the goal
    assert "levels[0].policy[0].predicate.ballRadius" in _fields(task, _coasting_strategy(pt.EPS * 1.001))
    # A ball that covers the coasting is accepted by validation (the absorbing core is then
    # too small for this goal, so the pre-image is what refuses it, not the ball).
    assert "levels[0].policy[0].predicate.ballRadius" not in _fields(task, _coasting_strategy(pt.EPS * 1.001 + tau))


def test_a_small_time_constant_keeps_the_strategy_certified_with_a_ball_to_match():
    tau = 0.05
    task = _coasting_task(tau)
    assert not certify.check(task, _coasting_strategy(pt.EPS * 1.001)).certified
    cert = certify.check(task, _coasting_strategy(pt.EPS * 1.001 + tau))
    assert cert.certified, _unproved(cert)


# -- POSITION: where it may appear ---------------------------------------------------------------


def test_absorbing_pieces_of_a_failed_or_done_region_are_refused(task):
    for flag in ("failed", "done"):
        s = pt.strategy()
        s["levels"][0]["policy"][0][flag] = True
        assert "levels[0].policy[0].witness.pieces[1].absorbing" in _fields(task, s), flag


def test_position_on_an_upper_level_is_refused_even_above_a_verdict_level(task):
    """Below a POSITION motion an all-done/failed level issues no motion; the
    POSITION motion is still not the last level and must be refused."""
    s = pt.strategy()
    goal_cell = {"areas": [{"exterior": _poly(pt.GOAL)}]}
    s["levels"].append(
        {
            "level": 0,
            "subgoal": goal_cell,
            "cells": [goal_cell],
            "policy": [
                {
                    "observation": [{"exterior": _poly([(0, 0), (20, 0), (20, 20), (0, 20)])}],
                    "done": True,
                    "consistentCells": [0],
                }
            ],
        }
    )
    s["levels"][0]["level"] = 1
    assert "levels[0].policy[0].predicate.kind" in _fields(task, s)


# -- EDR ------------------------------------------------------------------------------------------


def _with(s, *regions, first=True):
    s = copy.deepcopy(s)
    policy = s["levels"][0]["policy"]
    for r in regions:
        policy.insert(0, r) if first else policy.append(r)
    return s


def test_a_done_region_outside_the_goal_is_refuted_even_beside_a_failed_one(task):
    done = {"observation": OBSERVATION, "done": True, "consistentCells": [0]}
    failed = {"observation": OBSERVATION, "failed": True, "failure": "lost", "consistentCells": [0]}
    cert = certify.check(task, _with(pt.strategy(), done, failed))
    assert not cert.certified
    assert cert.claim.name == "GOAL_OR_RECOGNIZED_FAILURE"
    assert any(k == "TERMINATION" and "not in the goal" in d for k, _, d in _unproved(cert)), _unproved(cert)


def test_a_region_both_done_and_failed_or_a_failure_text_without_failed_is_refused(task):
    both = {"observation": OBSERVATION, "done": True, "failed": True, "consistentCells": [0]}
    assert "levels[0].policy[0].failed" in _fields(task, _with(pt.strategy(), both))
    text = {"observation": OBSERVATION, "failure": "lost", "consistentCells": [0]}
    assert "levels[0].policy[0].failure" in _fields(task, _with(pt.strategy(), text))


def test_a_failed_region_must_still_be_recognized(task):
    failed = {"observation": OBSERVATION, "failed": True, "failure": "lost"}  # no consistent cells
    cert = certify.check(task, _with(pt.strategy(), failed))
    assert not cert.certified
    assert any(k == "RECOGNITION" for k, _, _ in _unproved(cert)), _unproved(cert)


def test_a_failed_region_overlapping_a_position_motion_weakens_the_claim_only(task):
    """EDR with POSITION: a failed region over the start is sound, and the
    certificate then claims only the goal or a recognized failure; the closed
    loop ends every run in the goal or in that failure, never elsewhere."""
    failed = {"observation": OBSERVATION, "failed": True, "failure": "lost", "consistentCells": [0]}
    for first in (True, False):
        s = _with(pt.strategy(), failed, first=first)
        cert = certify.check(task, s)
        assert cert.certified, _unproved(cert)
        assert cert.claim.name == "GOAL_OR_RECOGNIZED_FAILURE"
        report = simulate_strategy(task, s, Executor, 40, seed=5, sensing="adversarial")
        assert report.successes + report.recognized_failures == report.runs == 40, report.failures[:2]
        if first:
            assert report.recognized_failures == 40
