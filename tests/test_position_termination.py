"""POSITION termination (LMT §2.5 (1)): the checker, the executor and the closed loop.

The motion ends once the ball of ``ballRadius`` about the observed position
lies inside the predicate's polygon.  Here a hand-built strategy reaches a goal
in mid-air, which no STICK strategy can: the part falls from the start region
through the goal onto a floor far below it.  Its witness is a corridor from the
start down into an *absorbing* piece, where the predicate is sure to fire.  The
checker must prove it, and refuse every mutant that fires outside the goal,
may never fire, or relies on a slower executor; the closed loop (an independent
simulator with the executor in the loop) must succeed in every run, with the
sensing error at its bound.
"""

from __future__ import annotations

import copy
import dataclasses
import json

import pytest

from finemotion.core import certify
from finemotion.core.closedloop import simulate_strategy
from finemotion.executor import DEFAULT_CONTROL_PERIOD, DecisionKind, Executor
from finemotion.taskmodel import parse_task_json
from tests.geometries import floor_task_json, poly_json

EPS = 0.3
GOAL = [(6, 6), (14, 6), (14, 9), (6, 9)]
START = [(9, 14), (11, 14), (11, 15), (9, 15)]

TASK = floor_task_json("mid-air-goal", START, GOAL, eps_c=EPS)
_poly = poly_json


def _piece(pts, rank, absorbing=False):
    d = {"rank": rank, "points": [{"x": str(x), "y": str(y)} for x, y in pts]}
    if absorbing:
        d["absorbing"] = True
    return d


# The corridor from the start widens downward faster than the control cone
# (0.75 over 7 against ε_v = 0.05), so free flight leaves it only through its
# bottom edge, which is the top edge of the absorbing piece [7, 13] × [7, 8];
# that piece lies in the goal shrunk by ε_c + ρ + one control period's travel.
CORRIDOR = [(8.25, 8), (11.75, 8), (11, 15), (9, 15)]
ABSORBING = [(7, 7), (13, 7), (13, 8), (11.75, 8), (8.25, 8), (7, 8)]


def strategy(**changes) -> dict:
    region = {
        "observation": [{"exterior": _poly([(8.5, 13.5), (11.5, 13.5), (11.5, 15.5), (8.5, 15.5)])}],
        "direction": -1.5707963267948966,
        "predicate": {
            "kind": "PREDICATE_KIND_POSITION",
            "speedThreshold": 0.05,
            "settleTime": 0.2,
            "goal": _poly(GOAL),
            "ballRadius": EPS * 1.001,
        },
        "consistentCells": [0],
        "witness": {"pieces": [_piece(CORRIDOR, 1), _piece(ABSORBING, 0, absorbing=True)]},
    }
    s = {
        "formatVersion": "1",
        "assumptions": {"positionUncertainty": EPS, "velocityAngle": 0.05, "friction": 0.3},
        "levels": [
            {
                "level": 1,
                "subgoal": {"areas": [{"exterior": _poly(START)}]},
                "cells": [{"areas": [{"exterior": _poly(START)}]}],
                "policy": [region],
            }
        ],
    }
    for path, value in changes.items():
        d = s
        keys = path.split(".")
        for k in keys[:-1]:
            d = d[int(k)] if k.isdigit() else d[k]
        d[keys[-1]] = value
    return s


REGION = "levels.0.policy.0"


@pytest.fixture(scope="module")
def task():
    return parse_task_json(json.dumps(TASK))[1]


def _verdicts(cert) -> dict:
    return {(o.kind.name, o.level, o.region): o.verdict.name for o in cert.obligations}


def test_the_mid_air_strategy_is_certified(task):
    cert = certify.check(task, strategy())
    assert cert.certified, [(o.kind.name, o.verdict.name, o.detail) for o in cert.obligations]
    details = {o.kind.name: o.detail for o in cert.obligations}
    assert "1 absorbing" in details["PRE_IMAGE"]
    assert "position predicate" in details["TERMINATION"]


def test_the_executor_default_control_period_is_the_checkers():
    assert DEFAULT_CONTROL_PERIOD == certify.EXECUTOR_CONTROL_PERIOD


def _not_certified(task, s, kind) -> str:
    cert = certify.check(task, s)
    assert not cert.certified
    bad = [o for o in cert.obligations if o.verdict.name != "PROVED"]
    assert any(kind is None or o.kind.name == kind for o in bad), [(o.kind.name, o.detail) for o in bad]
    return " ".join(o.detail for o in bad)


def test_a_polygon_beyond_the_goal_may_fire_outside_it(task):
    wider = [(5, 5), (15, 5), (15, 10), (5, 10)]
    why = _not_certified(task, strategy(**{f"{REGION}.predicate.goal": _poly(wider)}), "TERMINATION")
    assert "outside the goal" in why


def test_a_ball_smaller_than_the_sensing_error_is_refused(task):
    why = _not_certified(task, strategy(**{f"{REGION}.predicate.ballRadius": EPS * 0.99}), None)
    assert "invalid strategy" in why and "ballRadius" in why


def test_an_absorbing_piece_where_the_predicate_may_not_fire_is_refuted(task):
    # Reaching down to y = 6.5 puts the piece within ε_c + ρ of the goal's edge.
    low = [(7, 6.5), (13, 6.5), (13, 8), (11.75, 8), (8.25, 8), (7, 8)]
    s = strategy()
    s["levels"][0]["policy"][0]["witness"]["pieces"][1] = _piece(low, 0, absorbing=True)
    why = _not_certified(task, s, "PRE_IMAGE")
    assert "absorbing" in why


def test_a_slow_control_period_breaks_the_guarantee(task):
    # Half a second of travel between observations: the part may cross the goal unseen.
    why = _not_certified(task, strategy(**{"assumptions.controlPeriod": 0.5}), "PRE_IMAGE")
    assert "absorbing" in why


def test_without_absorption_the_same_witness_proves_nothing(task):
    s = strategy()
    s["levels"][0]["policy"][0]["witness"]["pieces"][1].pop("absorbing")
    _not_certified(task, s, "PRE_IMAGE")


def test_absorbing_pieces_belong_to_position_predicates_only(task):
    s = strategy(**{f"{REGION}.predicate": {"kind": "PREDICATE_KIND_STICK", "speedThreshold": 0.05}})
    problems = certify.validate_strategy(task, s)
    assert any(p.endswith("witness.pieces[1].absorbing") for p, _ in problems), problems


def test_position_is_refused_before_the_last_motion(task):
    s = strategy()
    upper = copy.deepcopy(s["levels"][0])
    upper["level"] = 2
    s["levels"].insert(0, upper)
    problems = certify.validate_strategy(task, s)
    assert ("levels[0].policy[0].predicate.kind") in [p for p, _ in problems], problems
    assert "levels[1].policy[0].predicate.kind" not in [p for p, _ in problems]


@pytest.mark.parametrize(
    "goal, why",
    [
        (_poly([(6, 6), (14, 9), (14, 6), (6, 9)]), "simple polygon"),  # a bow tie
        (_poly([(6, 6), (14, 6)]), "at least 3 points"),
    ],
)
def test_the_polygon_must_be_a_simple_one(task, goal, why):
    problems = certify.validate_strategy(task, strategy(**{f"{REGION}.predicate.goal": goal}))
    assert any(p.startswith("levels[0].policy[0].predicate.goal") and why in r for p, r in problems), problems


def test_the_executor_ends_the_motion_inside_the_goal_and_faults_when_stepped_too_slowly():
    ex = Executor(strategy())
    assert ex.start((10.0, 14.5)) is not None
    assert ex.step((10.0, 10.0), (0.0, -1.0), 0.01).kind is DecisionKind.CONTINUE  # above the goal
    assert ex.step((10.0, 8.8), (0.0, -1.0), 0.01).kind is DecisionKind.CONTINUE  # ball crosses the top edge
    d = ex.step((10.0, 8.0), (0.0, -1.0), 0.01)
    assert d.kind is DecisionKind.DONE and d.reason == "position predicate fired"
    ex = Executor(strategy())
    ex.start((10.0, 14.5))
    assert ex.step((10.0, 8.0), (0.0, -1.0), 0.05).kind is DecisionKind.FAULT


@pytest.mark.parametrize("sensing", ["at-bound", "adversarial"])
def test_every_closed_loop_run_ends_in_the_goal(task, sensing):
    report = simulate_strategy(task, strategy(), Executor, 300, seed=7, sensing=sensing)
    assert report.successes == report.runs == 300, report.failures[:3]


def test_a_stick_predicate_on_the_same_command_fails_in_the_closed_loop(task):
    """The simulator is able to fail: without position termination the part lands on the floor."""
    s = strategy(**{f"{REGION}.predicate": {"kind": "PREDICATE_KIND_STICK", "speedThreshold": 0.05}})
    s["levels"][0]["policy"][0].pop("witness")
    report = simulate_strategy(task, s, Executor, 50, seed=7)
    assert report.successes == 0


def test_the_replayer_never_refutes_a_sound_position_motion(task):
    """The counterexample search runs the executor through a POSITION motion: the part
    landing on the floor, which the stick rule alone would let happen, is one the
    predicate prevents, so on a sound strategy it finds no failure rather than refute it."""
    from finemotion.core.replay import make_replay

    s = strategy()
    s["levels"][0]["policy"][0]["witness"]["pieces"][1].pop("absorbing")  # the checker cannot prove this one
    cert = certify.check(task, s, replay=make_replay(task, s, executor_factory=Executor))
    assert not cert.certified
    assert all(o.verdict.name != "REFUTED" for o in cert.obligations)


def _mutants(rng, n):
    """Random mutants of the mid-air strategy: its polygon, ball, control period and absorbing pieces."""
    for k in range(n):
        s = strategy()
        region = s["levels"][0]["policy"][0]
        pred, pieces = region["predicate"], region["witness"]["pieces"]
        what = rng.choice(["polygon", "ball", "period", "absorbing-point", "flag", "direction"])
        if what == "polygon":
            i = rng.randrange(4)
            x, y = GOAL[i]
            pts = list(GOAL)
            pts[i] = (x + rng.uniform(-1.5, 1.5), y + rng.uniform(-1.5, 1.5))
            pred["goal"] = _poly(pts)
        elif what == "ball":
            pred["ballRadius"] = EPS * rng.choice([0.5, 0.999, 1.0, 1.000001, 1.5, 3.0])
        elif what == "period":
            s["assumptions"]["controlPeriod"] = rng.choice([0.005, 0.01, 0.05, 0.2, 0.6, 1.0])
        elif what == "absorbing-point":
            j = rng.randrange(len(pieces[1]["points"]))
            p = pieces[1]["points"][j]
            p["x"], p["y"] = str(float(p["x"]) + rng.uniform(-1, 1)), str(float(p["y"]) + rng.uniform(-1, 1))
        elif what == "flag":
            pieces[0]["absorbing"] = True
        else:
            region["direction"] = -1.5707963267948966 + rng.uniform(-0.4, 0.4)
        yield f"{k}: {what}", s


def test_no_mutant_is_certified_and_fails_in_the_closed_loop(task):
    """Soundness under mutation: every certified mutant succeeds in every simulated run.

    Prints the kill rate (mutants not certified) for the notes; a mutant that
    only makes the strategy more conservative may stay certified, and is then
    simulated like any other.
    """
    import random

    rng = random.Random(20261224)
    certified, total = 0, 0
    for what, s in _mutants(rng, 48):
        total += 1
        cert = certify.check(task, s)
        if not cert.certified:
            continue
        certified += 1
        report = simulate_strategy(task, s, Executor, 60, seed=5, sensing="adversarial")
        assert report.successes == report.runs, (what, report.failures[:2])
    print(f"POSITION mutants: {total - certified}/{total} refused, {certified} certified and simulated")
    assert certified < total


@pytest.mark.parametrize(
    "change, early",
    [
        ({f"{REGION}.predicate.goal": _poly([(5, 5), (15, 5), (15, 10), (5, 10)])}, True),  # fires above the goal
        ({f"{REGION}.predicate.goal": _poly([(20, 6), (28, 6), (28, 9), (20, 9)])}, False),  # never fires
    ],
    ids=["fires-too-early", "never-fires"],
)
def test_the_replayer_refutes_a_position_predicate_that_fires_too_early_or_never(task, change, early):
    """A mutant whose predicate fires above the goal, or nowhere on the way down, is REFUTED
    with an execution that re-runs to a failure, the motion run by the executor under the
    sensing the counterexample states."""
    from finemotion.core.replay import make_replay, replay_counterexample

    s = strategy(**change)
    cert = certify.check(task, s, replay=make_replay(task, s, executor_factory=Executor))
    refuted = [o for o in cert.obligations if o.verdict.name == "REFUTED"]
    assert not cert.certified and refuted, [(o.kind.name, o.verdict.name, o.detail) for o in cert.obligations]
    for o in refuted:
        cex = o.counterexample
        assert "+sense(" in cex.failure, cex.failure
        assert "done outside the goal" in cex.failure, cex.failure
        assert replay_counterexample(task, s, cex, Executor)
        end = cex.path[-1]
        assert (end.y > 9.0) if early else (end.y < 6.0), (end, cex.failure)
        # The same execution with a sensing offset beyond ε_c is no counterexample.
        tampered = dataclasses.replace(cex, failure=_with_offset(cex.failure, 3 * EPS))
        assert not replay_counterexample(task, s, tampered, Executor)


def _with_offset(failure: str, dx: float) -> str:
    """``failure`` with the first motion's sensing offset set to (dx, 0)."""
    head, _, tail = failure.partition("+sense(")
    values = tail.split(",")
    values[0], values[1] = repr(dx), "0.0"
    return head + "+sense(" + ",".join(values)
