"""Level skipping (``PolicyRegion.skipLevels``): a region whose motion is proved to end in a
lower subgoal than the next level's, so the executor continues there (docs/DESIGN.md §3.9).

Checked here: the executor's jump and its refusals, the checker's refusals naming the
field, the planner's skips on LMT Fig. 17 (certified, fewer motions in closed loop, no
slower, every run in the goal), and that an unsafe skip is refuted with a counterexample
that replays (the mutation tests add it to their kill-rate table too).
"""

from __future__ import annotations

import pytest

from finemotion.core.certify import check, validate_strategy
from finemotion.core.closedloop import simulate_strategy
from finemotion.core.replay import make_replay, replay_counterexample
from finemotion.core.witness import attach_witnesses
from finemotion.executor import DecisionKind, Executor, UnsupportedStrategy
from finemotion.model import Verdict

SQUARE = [{"x": -1, "y": -1}, {"x": 1, "y": -1}, {"x": 1, "y": 1}, {"x": -1, "y": 1}]
DOWN = -1.5707963267948966


def _region(skip: int = 0, done: bool = False) -> dict:
    r: dict = {"observation": [{"exterior": {"points": SQUARE}}]}
    if done:
        r["done"] = True
        return r
    r.update({"direction": DOWN, "predicate": {"kind": "PREDICATE_KIND_STICK"}})
    if skip:
        r["skipLevels"] = skip
    return r


def _three_levels(top_skip: int) -> dict:
    return {
        "formatVersion": "1",
        "levels": [
            {"level": 3, "policy": [_region(top_skip)]},
            {"level": 2, "policy": [_region()]},
            {"level": 1, "policy": [_region()]},
        ],
    }


def _run_to_rest(ex: Executor):
    """Step the executor at rest until its decision is not CONTINUE."""
    d = ex.step((0.0, 0.0), (0.0, 0.0), 0.1)
    while d.kind is DecisionKind.CONTINUE:
        d = ex.step((0.0, 0.0), (0.0, 0.0), 0.1)
    return d


@pytest.mark.parametrize("skip, levels_after", [(0, [2, 1]), (1, [1]), (2, [])])
def test_executor_continues_at_the_level_the_motion_skips_to(skip, levels_after):
    ex = Executor(_three_levels(skip))
    ex.start((0.0, 0.5))
    seen = []
    d = _run_to_rest(ex)
    while d.kind is DecisionKind.COMMAND:
        seen.append(ex.level)
        d = _run_to_rest(ex)
    assert d.kind is DecisionKind.DONE
    assert seen == levels_after


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda s: s["levels"][0]["policy"][0].update(skipLevels=3), "levels[0].policy[0].skipLevels"),
        (lambda s: s["levels"][0]["policy"][0].update(skipLevels=-1), "levels[0].policy[0].skipLevels"),
        (lambda s: s["levels"][2]["policy"][0].update(skipLevels=1), "levels[2].policy[0].skipLevels"),
        (
            lambda s: s["levels"][1]["policy"].__setitem__(0, _region(done=True) | {"skipLevels": 1}),
            "levels[1].policy[0].skipLevels",
        ),
    ],
)
def test_executor_refuses_a_skip_past_the_last_level(mutate, field):
    s = _three_levels(0)
    mutate(s)
    with pytest.raises(UnsupportedStrategy) as err:
        Executor(s)
    assert err.value.field == field


@pytest.fixture(scope="module")
def fig17(planned):
    task, space, result = planned("lmt-fig17-sensing")
    assert result.certified, result.certification_detail
    return task, space, result.strategy


def test_fig17_strategy_skips_and_is_certified(fig17):
    _, _, strategy = fig17
    top = strategy.levels[0]
    skips = [p for p in top.policy if p.skip_levels]
    plain = [p for p in top.policy if not p.done and not p.skip_levels]
    # Starts whose first observation tells the side of the hole go straight in; the others land first.
    assert skips and plain
    assert all(p.skip_levels == len(strategy.levels) - 1 for p in skips)
    assert all(p.margin > 0 for p in skips)


def test_fig17_skips_save_motions_in_closed_loop_and_reach_the_goal(fig17):
    task, space, strategy = fig17
    rep = simulate_strategy(task, strategy, Executor, 300, space=space, seed=4, sensing="at-bound")
    assert rep.successes == rep.runs, rep.failures[:2]
    levels = len(strategy.levels)
    # Some runs skip (fewer motions than levels), and none takes more than the levels.
    assert rep.mean_motions < levels
    assert rep.max_motions == levels


@pytest.mark.parametrize("skip", [2, -1])
def test_checker_refuses_a_skip_out_of_range_naming_the_field(fig17, skip):
    task, _, strategy = fig17
    d = strategy.to_dict()
    d["levels"][0]["policy"][0]["skipLevels"] = skip
    problems = validate_strategy(task, d)
    assert any(path.endswith("levels[0].policy[0].skipLevels") for path, _ in problems), problems


def test_checker_refutes_an_unsafe_skip(fig17):
    """The top level's landing region said to reach the goal: its motion stops on the surface."""
    task, space, strategy = fig17
    d = strategy.to_dict()
    top = d["levels"][0]["policy"]
    ri = next(i for i, p in enumerate(top) if not p.get("done") and not p.get("skipLevels"))
    top[ri]["skipLevels"] = len(d["levels"]) - 1
    for lv in d["levels"]:
        for p in lv["policy"]:
            p.pop("witness", None)
    mutant, _ = attach_witnesses(task, d, space)
    replay = make_replay(task, mutant, space, executor_factory=Executor, seed=5)
    cert = check(task, mutant, replay=replay)
    assert not cert.certified
    mine = [o for o in cert.obligations if o.region == ri and o.level == d["levels"][0]["level"]]
    refuted = [o for o in mine if o.verdict is Verdict.REFUTED and o.counterexample is not None]
    assert refuted, [(o.kind.name, o.verdict.name, o.detail) for o in mine]
    assert any(replay_counterexample(task, mutant, o.counterexample, Executor, space=space) for o in refuted)
