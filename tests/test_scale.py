"""No absolute lengths: a task in any unit of length gets the same answer.

* Every reference task scaled by 1e-5, 1e-3, 1e3 and 1e5, and translated by
  1e6, plans to the same verdict and number of motions as at scale 1, is
  certified by the checker on the scaled task itself, and succeeds in every
  closed-loop run of the simulator on that task.
* A power-of-two scaling is exact: the strategy of the scaled task is the
  scaled strategy, number for number (finemotion.core.frame).
* The strategy mapping scales every point a real strategy carries.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from pathlib import Path

import pytest

from finemotion import model
from finemotion.executor import Executor
from finemotion.core.closedloop import simulate_strategy
from finemotion.core.frame import Frame, length_unit, scale_counterexample, scale_strategy
from finemotion.core.synthesis import synthesize
from finemotion.model import PlanStatus as Status
from finemotion.taskmodel import parse_task_json

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
REFERENCE = sorted(p.stem for p in EXAMPLES.glob("*.json"))
RUNS = 40
VARIANTS = {
    "x1e-5": (1e-5, 0.0),
    "x1e-3": (1e-3, 0.0),
    "x1e3": (1e3, 0.0),
    "x1e5": (1e5, 0.0),
    "shift1e6": (1.0, 1e6),
}
#: Every variant for the polygonal part; for each other task one scale far
#: from 1 (tiny and huge spread over the tasks), and the far shift for half of
#: them, so that every variant is covered on several tasks.
SCALE_OF = {
    "free-space-goal": "x1e5",
    "infeasible-sticky": "x1e-5",
    "lmt-fig10-biased-search": "x1e5",
    "lmt-fig11-two-motions": "x1e-5",
    "lmt-fig15-history": "x1e3",
    "sliding-goal": "x1e-5",
    "dead-reckoning": "x1e3",
}


#: The tasks besides the polygonal part planned shifted far from the origin.
SHIFTED = ("infeasible-sticky", "lmt-fig15-history", "sliding-goal", "dead-reckoning")


#: Not planned at other scales here: LMT Fig. 17 (tests/test_certify.py plans it shifted, a deep case, and
#: the scale-free frame is the same code for every task).
UNSCALED = ("lmt-fig17-sensing",)


#: Run by ``make test-deep`` only.  The default run keeps at least one variant
#: of every task and every variant on at least one task.
DEEP = {
    ("chamfered-peg", "x1e3"),
    ("sliding-goal", "x1e-5"),
    ("dead-reckoning", "x1e3"),
}


def variants_of(name: str):
    if name in UNSCALED:
        return ()
    if name not in SCALE_OF:
        return tuple(VARIANTS)
    return (SCALE_OF[name], "shift1e6") if name in SHIFTED else (SCALE_OF[name],)


def transformed(doc: dict, k: float, shift: float = 0.0) -> dict:
    """The task document with lengths times ``k`` and C-space shifted by ``shift``."""
    d = copy.deepcopy(doc)

    def moved(p):
        return {"x": p.get("x", 0.0) * k + shift, "y": p.get("y", 0.0) * k + shift}

    if "robot" in d:
        d["robot"]["points"] = [{"x": p.get("x", 0.0) * k, "y": p.get("y", 0.0) * k} for p in d["robot"]["points"]]
    for poly in d["obstacles"] + [d["start"], d["goal"]]:
        poly["points"] = [moved(p) for p in poly["points"]]
    d["workspace"] = {"min": moved(d["workspace"]["min"]), "max": moved(d["workspace"]["max"])}
    d.setdefault("uncertainty", {})["position"] = d["uncertainty"].get("position", 0.0) * k
    return d


def load(doc: dict):
    return parse_task_json(json.dumps(doc))[1]


@pytest.fixture
def reference(planned):
    """``reference(name) -> (task document, SynthesisResult)``, planned once per test worker."""

    def get(name: str):
        return json.loads((EXAMPLES / f"{name}.json").read_text()), planned(name)[2]

    return get


def _all_succeed(task, strategy) -> bool:
    report = simulate_strategy(task, strategy, Executor, RUNS, seed=3)
    assert report.runs == RUNS
    return report.successes == RUNS


@pytest.mark.parametrize(
    "name, variant",
    [
        pytest.param(name, VARIANTS[v], id=f"{name}-{v}", marks=[pytest.mark.deep] if (name, v) in DEEP else [])
        for name in REFERENCE
        for v in variants_of(name)
    ],
)
def test_same_answer_at_every_scale(reference, name, variant):
    doc, base = reference(name)
    assert base.status in (Status.EXACT_SOLUTION, Status.INFEASIBLE), base.reason
    task = load(transformed(doc, *variant))
    result = synthesize(task)
    assert (result.status, result.motions) == (base.status, base.motions), result.reason
    if result.status == Status.EXACT_SOLUTION:
        assert result.certified
        assert _all_succeed(task, result.strategy)
    else:
        assert "than the smallest feature" in result.reason
        assert "(finer)" in result.reason.split("start pieces")[0]


def test_closed_loop_runs_of_a_scaled_strategy_succeed_like_the_original(reference):
    # The simulator is scale-free too: at scale 1e-5 the reference strategy,
    # scaled by hand, succeeds exactly as often as at scale 1 (the closed
    # loop used to time out on every run of a small task).
    doc, base = reference("lmt-fig10-biased-search")
    small = load(transformed(doc, 2.0**-17))
    strategy = scale_strategy(base.strategy, 2.0**-17)
    at_one = simulate_strategy(load(doc), base.strategy, Executor, 60, seed=1)
    scaled = simulate_strategy(small, strategy, Executor, 60, seed=1)
    assert at_one.successes == scaled.successes == 60
    assert scaled.mean_motions == at_one.mean_motions
    assert (scaled.p99_motions, scaled.max_motions) == (at_one.p99_motions, at_one.max_motions)


def _without_hash(strategy: model.Strategy) -> model.Strategy:
    return dataclasses.replace(strategy, task_hash="")


def test_power_of_two_scaling_is_exact(reference):
    doc, base = reference("lmt-fig11-two-motions")
    k = 2.0**-17
    result = synthesize(load(transformed(doc, k)))
    assert result.certified
    assert _without_hash(result.strategy) == _without_hash(scale_strategy(base.strategy, k))


def _points(node, path=""):
    """Every {x, y} point anywhere in a JSON tree, with its path."""
    if isinstance(node, dict):
        if set(node) <= {"x", "y"} and node:
            yield path, node
            return
        for key, value in node.items():
            yield from _points(value, f"{path}.{key}")
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _points(value, f"{path}[{i}]")


def test_scale_strategy_scales_every_point(reference):
    _, base = reference("lmt-fig17-sensing")
    k = 2.0**5
    scaled = scale_strategy(base.strategy, k)
    assert isinstance(scaled, model.Strategy)
    before, after = dict(_points(base.strategy.to_dict())), dict(_points(scaled.to_dict()))
    assert before.keys() == after.keys() and len(before) > 100
    for path, p in before.items():
        q = after[path]
        for axis in ("x", "y"):
            if isinstance(p.get(axis), str):  # an exact "p/q"
                from fractions import Fraction

                assert Fraction(q[axis]) == Fraction(p[axis]) * k, path
            else:
                assert q.get(axis, 0.0) == p.get(axis, 0.0) * k, path
    assert scale_strategy(scaled, 1 / k) == base.strategy
    assert scale_strategy(scaled.to_dict(), 1 / k) == base.strategy  # its proto3 JSON maps alike
    a, b = scaled.assumptions, base.strategy.assumptions
    assert (a.position_uncertainty, a.nominal_speed) == (b.position_uncertainty * k, b.nominal_speed * k)
    assert (a.velocity_angle, a.friction, a.settle_time) == (b.velocity_angle, b.friction, b.settle_time)


def test_scale_counterexample_scales_its_points():
    cex = model.Counterexample(
        start=model.Vec2(1.0, -2.0),
        error_history=(0.1, -0.1),
        observations=(model.Vec2(0.5, 0.25),),
        failure="why",
        path=(model.Vec2(1.0, -2.0), model.Vec2(3.0, 4.0)),
    )
    scaled = scale_counterexample(cex.to_dict(), 4.0)
    assert scaled == dataclasses.replace(
        cex,
        start=model.Vec2(4.0, -8.0),
        observations=(model.Vec2(2.0, 1.0),),
        path=(model.Vec2(4.0, -8.0), model.Vec2(12.0, 16.0)),
    )


@pytest.mark.parametrize("side", [1e-30, 3e-7, 1.0, 16.0, 31.999, 32.0, 1e30])
def test_length_unit_brings_the_workspace_into_the_frame(side):
    unit = length_unit((0.0, 0.0, side, side / 3))
    assert math.frexp(unit)[0] == 0.5  # a power of two
    assert 16.0 <= side / unit < 32.0
    assert Frame(unit).identity == (16.0 <= side < 32.0)
