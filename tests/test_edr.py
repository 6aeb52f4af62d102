"""Error detection (Donald 1988): strategies that end in the goal or in a failure they recognize.

A hand-built strategy drops the part from the start region onto a floor, of
which only a short stretch is the goal.  No strategy can guarantee the goal
(the drift of the control cone spreads the landings over five times the
goal's width); this one always lands, and then its last level classifies the
observation: *done* where every consistent place is in the goal, *failed*
everywhere else.  The checker must prove it with the claim "goal or
recognized failure", refuse mutants that say done outside the goal or leave
an observation unclassified, and the closed loop must end every run in the
goal or in a failed region, never in a fault or "done" elsewhere.
"""

from __future__ import annotations

import copy
import json

import pytest

from finemotion import model
from finemotion.core import certify
from finemotion.core.closedloop import simulate_strategy
from finemotion.executor import DecisionKind, Executor
from finemotion.taskmodel import parse_task_json
from tests.geometries import floor_task_json, poly_json

EPS = 0.3
START = [(9, 14), (11, 14), (11, 15), (9, 15)]
GOAL = [(9.5, 0.5), (10.5, 0.5), (10.5, 1.5), (9.5, 1.5)]

TASK = floor_task_json("floor-with-a-short-goal", START, GOAL, eps_c=EPS)
_poly = poly_json


def _box(x0, y0, x1, y1):
    return [{"exterior": _poly([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])}]


def _piece(pts, rank):
    return {"rank": rank, "points": [{"x": str(x), "y": str(y)} for x, y in pts]}


def _interval(a, b):
    return {"intervals": [{"a": {"x": a, "y": 1}, "b": {"x": b, "y": 1}}]}


# Where the part may land: the corridor from the start widens faster than the cone.
LANDINGS = [(7.5, 9.5), (9.5, 10.5), (10.5, 12.5)]


def strategy() -> dict:
    fall = {
        "observation": _box(8.5, 13.5, 11.5, 15.5),
        "direction": -1.5707963267948966,
        "predicate": {"kind": "PREDICATE_KIND_STICK", "speedThreshold": 0.05, "settleTime": 0.2},
        "consistentCells": [0],
        "witness": {
            "pieces": [
                _piece([(7.5, 1), (12.5, 1), (11, 15), (9, 15)], 1),
                _piece([(7.5, 1), (12.5, 1)], 0),
            ]
        },
    }
    landed = [_interval(a, b) for a, b in LANDINGS]
    return {
        "formatVersion": "1",
        "assumptions": {"positionUncertainty": EPS, "velocityAngle": 0.05, "friction": 0.3},
        "levels": [
            {
                "level": 2,
                "subgoal": {"areas": _box(9, 14, 11, 15)},
                "cells": [{"areas": _box(9, 14, 11, 15)}],
                "policy": [fall],
            },
            {
                "level": 1,
                "subgoal": {"intervals": [i for c in landed for i in c["intervals"]]},
                "cells": landed,
                "policy": [
                    # Every place within ε_c of these observations lies in the goal.
                    {"observation": _box(9.85, 0.5, 10.15, 1.5), "done": True, "consistentCells": [1]},
                    {
                        "observation": _box(6.5, 0.5, 9.85, 1.5),
                        "failed": True,
                        "failure": "landed left of the goal, or cannot tell",
                        "consistentCells": [0, 1],
                    },
                    {
                        "observation": _box(10.15, 0.5, 13.5, 1.5),
                        "failed": True,
                        "failure": "landed right of the goal, or cannot tell",
                        "consistentCells": [1, 2],
                    },
                ],
            },
        ],
    }


@pytest.fixture(scope="module")
def task():
    return parse_task_json(json.dumps(TASK))[1]


def test_the_edr_strategy_is_certified_with_its_claim(task):
    cert = certify.check(task, strategy())
    assert cert.certified, [
        (o.kind.name, o.verdict.name, o.detail) for o in cert.obligations if o.verdict.name != "PROVED"
    ]
    assert cert.claim is model.Claim.GOAL_OR_RECOGNIZED_FAILURE


def test_a_strategy_without_failed_regions_claims_the_goal(task):
    s = strategy()
    s["levels"][1]["policy"] = [s["levels"][1]["policy"][0]]
    cert = certify.check(task, s)
    assert cert.claim is model.Claim.GOAL
    assert not cert.certified  # observations off the goal's stretch now fall in no region


def test_done_outside_the_goal_is_refused(task):
    s = strategy()
    done = s["levels"][1]["policy"][0]
    done["observation"] = _box(9.5, 0.5, 10.5, 1.5)
    done["consistentCells"] = [0, 1, 2]
    cert = certify.check(task, s)
    assert not cert.certified
    bad = [o for o in cert.obligations if o.verdict.name != "PROVED"]
    assert any(o.kind.name == "TERMINATION" and "not in the goal" in o.detail for o in bad), bad


def test_an_unclassified_observation_is_refused(task):
    s = strategy()
    s["levels"][1]["policy"].pop()  # nothing for landings right of the goal
    cert = certify.check(task, s)
    assert not cert.certified
    assert any(o.kind.name == "POLICY_TOTALITY" and o.verdict.name != "PROVED" for o in cert.obligations)


def test_a_region_cannot_be_done_and_failed(task):
    s = strategy()
    s["levels"][1]["policy"][1]["done"] = True
    assert any(p == "levels[1].policy[1].failed" for p, _ in certify.validate_strategy(task, s))
    with pytest.raises(ValueError, match="failed"):
        Executor(s)


def test_failure_text_belongs_to_failed_regions(task):
    s = strategy()
    s["levels"][1]["policy"][0]["failure"] = "oops"
    assert any(p == "levels[1].policy[0].failure" for p, _ in certify.validate_strategy(task, s))


def test_the_executor_reports_the_recognized_failure():
    ex = Executor(strategy())
    ex.start((10.0, 14.5))
    d = None
    for _ in range(100):
        d = ex.step((8.0, 1.0), (0.0, 0.0), 0.01)
        if d.kind is not DecisionKind.CONTINUE:
            break
    assert d.kind is DecisionKind.FAILED and d.reason == "landed left of the goal, or cannot tell"
    assert ex.failure == d.reason and ex.level == 0


def test_every_closed_loop_run_ends_in_the_goal_or_a_recognized_failure(task):
    report = simulate_strategy(task, strategy(), Executor, 400, seed=3)
    assert not report.failures, report.failures[:3]
    assert report.successes + report.recognized_failures == report.runs == 400
    assert report.successes > 0 and report.recognized_failures > 0


def test_the_closed_loop_counts_a_wrong_done_as_a_failure(task):
    """The simulator is able to fail an EDR strategy: one that says done everywhere."""
    s = strategy()
    for pol in s["levels"][1]["policy"]:
        pol.pop("failed", None)
        pol.pop("failure", None)
        pol["done"] = True
    report = simulate_strategy(task, copy.deepcopy(s), Executor, 200, seed=3)
    assert report.failures and report.recognized_failures == 0
    assert all("done outside the goal" in f.reason for f in report.failures)


# -- planning error-detection strategies -----------------------------------------


@pytest.fixture(scope="module")
def planned(task):
    from finemotion.core.synthesis import synthesize

    return synthesize(task, edr=True)


def test_without_edr_the_task_is_infeasible(task):
    from finemotion.core.synthesis import synthesize

    r = synthesize(task)
    assert r.status is model.PlanStatus.INFEASIBLE and r.strategy is None


def test_the_planner_finds_a_certified_edr_strategy(planned):
    assert planned.status is model.PlanStatus.EDR_SOLUTION and planned.certified
    assert planned.certificate.claim is model.Claim.GOAL_OR_RECOGNIZED_FAILURE
    verdict = planned.strategy.levels[-1].policy
    assert all(p.done or p.failed for p in verdict)
    assert any(p.done for p in verdict) and any(p.failed for p in verdict)


def test_planned_edr_runs_end_in_the_goal_or_a_recognized_failure(task, planned):
    report = simulate_strategy(task, planned.strategy, Executor, 500, seed=11)
    assert not report.failures, report.failures[:3]
    assert report.successes > 0 and report.recognized_failures > 0
    assert report.successes + report.recognized_failures == report.runs


def test_picture_runs_tell_recognized_failures_from_failed_runs(task, planned):
    """The runs drawn in pictures end in the goal or in a failure the strategy recognizes, never otherwise."""
    from finemotion.cli.strategies import closed_loop_runs
    from finemotion.core.geometry import build_free_space

    runs = closed_loop_runs(task, build_free_space(task), planned.strategy, 40, seed=3)
    assert len(runs) == 40
    recognized = [r for r in runs if r.reason.startswith("recognized failure after motion")]
    assert all(r.success or r in recognized for r in runs), [r.reason for r in runs if not r.success]
    assert recognized and any(r.success for r in runs)


def test_infeasible_sticky_gets_an_edr_strategy_from_the_cli(tmp_path, capsys):
    from pathlib import Path

    from finemotion.cli import main as cli

    root = Path(__file__).resolve().parents[1]
    task_file = root / "examples" / "infeasible-sticky.json"
    out = tmp_path / "edr.json"
    assert cli.main(["plan", str(task_file), "-o", str(out)]) == cli.EXIT_INFEASIBLE
    assert cli.main(["plan", str(task_file), "-o", str(out), "--edr"]) == cli.EXIT_EDR
    text = capsys.readouterr().out
    assert "result: CERTIFIED (goal or recognized failure)" in text
    code = cli.main(["simulate", str(task_file), str(out), "--runs", "300", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == cli.EXIT_OK and not doc["failures"]
    assert doc["successes"] + doc["recognized_failures"] == doc["runs"] == 300
