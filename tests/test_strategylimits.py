"""Strategy size limits (finemotion/core/strategylimits.py) and the CLI's use of them."""

from __future__ import annotations

import json

import pytest

from finemotion.cli import main as cli
from finemotion.core.strategylimits import StrategyLimits, rational_digits, strategy_limit_violations
from tests.service_helpers import EXAMPLES

TRIANGLE = {"exterior": {"points": [{"x": 0, "y": 0}, {"x": 1, "y": 0}, {"x": 0, "y": 1}]}}


def strategy(levels=1, regions=1, pieces=0, digits=0) -> dict:
    region = {"observation": [TRIANGLE], "direction": -1.0}
    if pieces or digits:
        x = "1" * digits + "/7" if digits else "1/7"
        region["witness"] = {"pieces": [{"rank": 0, "points": [{"x": x, "y": "0"}]}] * max(1, pieces)}
    return {"levels": [{"level": i + 1, "policy": [region] * regions} for i in range(levels)]}


def names(violations):
    return {(name, field) for name, field, _ in violations}


def test_a_small_strategy_is_within_the_defaults():
    assert strategy_limit_violations(strategy(levels=2, regions=3, pieces=10, digits=40)) == []


def test_each_limit_is_named_with_its_field():
    lim = StrategyLimits(
        max_levels=3,
        max_regions_per_level=4,
        max_total_regions=10,
        max_total_vertices=100,
        max_witness_pieces=5,
        max_rational_digits=30,
    )
    assert names(strategy_limit_violations(strategy(levels=4), lim)) == {("max_levels", "strategy.levels")}
    assert names(strategy_limit_violations(strategy(regions=5), lim)) == {
        ("max_regions_per_level", "strategy.levels[0].policy")
    }
    assert ("max_total_regions", "strategy.levels") in names(strategy_limit_violations(strategy(3, 4), lim))
    assert ("max_total_vertices", "strategy") in names(strategy_limit_violations(strategy(3, 4, pieces=10), lim))
    assert ("max_witness_pieces", "strategy") in names(strategy_limit_violations(strategy(pieces=6), lim))
    got = strategy_limit_violations(strategy(digits=31), lim)
    assert names(got) == {("max_rational_digits", "strategy.levels[0].policy[0].witness.pieces[0].points[0].x")}
    assert "32 digits exceeds the limit max_rational_digits = 30" in got[0][2]


def test_rational_digits():
    assert rational_digits("12/345") == 5
    assert rational_digits("-0.25") == 3
    assert rational_digits("1e5000") == 5001
    assert rational_digits("1e" + "9" * 20) > 10**9


def test_the_planner_output_is_within_the_defaults():
    from google.protobuf import json_format

    from finemotion.v1 import task_pb2
    from finemotion.core.synthesis import synthesize
    from finemotion.taskmodel import task_from_proto

    d = json.loads((EXAMPLES / "lmt-fig15-history.json").read_text())
    d.setdefault("options", {})["directions"] = 4
    result = synthesize(task_from_proto(json_format.ParseDict(d, task_pb2.Task())), certify=False)
    assert result.strategy is not None and strategy_limit_violations(result.strategy) == []


@pytest.mark.parametrize("command", ["verify", "simulate"])
def test_cli_refuses_an_oversized_strategy_naming_the_field(tmp_path, capsys, command):
    path = tmp_path / "huge.json"
    path.write_text(json.dumps(strategy(levels=40)))
    task = str(EXAMPLES / "lmt-fig10-biased-search.json")
    assert cli.main([command, task, str(path)]) == cli.EXIT_INVALID
    err = capsys.readouterr().err
    assert "strategy.levels" in err and "max_levels" in err and str(path) in err
