"""Adversarial tests of level skipping (``PolicyRegion.skipLevels``, docs/DESIGN.md §3.9).

Each one failed before its fix.
"""

from __future__ import annotations

import copy
import json

import pytest

from finemotion.core import certify
from finemotion.core.geometry import build_free_space
from finemotion.core.replay import make_replay, replay_counterexample
from finemotion.executor import Executor
from finemotion.taskmodel import parse_task_json
from tests.geometries import poly_json
from tests.test_edr import TASK, _box
from tests.test_edr import strategy as _edr_strategy

DOWN = -1.5707963267948966


@pytest.fixture(scope="module")
def floor():
    t = copy.deepcopy(TASK)
    t["options"]["maxMotions"] = 3
    t["goal"] = poly_json([(5, 0.5), (15, 0.5), (15, 1.5), (5, 1.5)])
    task = parse_task_json(json.dumps(t))[1]
    return task, build_free_space(task)


def _skipping_strategy() -> dict:
    """The part falls onto the floor (a proved motion) and skips a level the executor never
    visits; the last level's one region takes only observations within 0.05 of the floor,
    so an observation ε_c off a landing faults there."""
    s = _edr_strategy()
    top, verdict = s["levels"]
    top["level"] = 3
    top["policy"][0]["skipLevels"] = 1
    stick = {"kind": "PREDICATE_KIND_STICK"}
    never = {"observation": _box(0, 0, 20, 20), "direction": DOWN, "predicate": stick}
    thin = {"observation": _box(0, 0.95, 20, 1.05), "direction": DOWN, "predicate": stick}
    cells = {"subgoal": verdict["subgoal"], "cells": verdict["cells"]}
    return {**s, "levels": [top, {"level": 2, **cells, "policy": [never]}, {"level": 1, **cells, "policy": [thin]}]}


def test_the_counterexample_search_looks_at_the_level_a_skip_lands_in(floor):
    """After a skipping motion the search chose observations by the regions of the level
    whose index is the number of motions so far (the skipped one, one region covering
    everything), so it never tried the observation the executor faults on."""
    task, space = floor
    s = _skipping_strategy()
    replay = make_replay(task, s, space, executor_factory=Executor, seed=3)
    cex = replay(certify.Kind.POLICY_TOTALITY, 1, -1, None, None)
    assert cex is not None
    assert "outside every policy region of level 1" in cex.failure
    assert replay_counterexample(task, s, cex, Executor, space=space)


def test_the_counterexample_search_tells_apart_commands_that_differ_only_in_their_skip(floor):
    """Two regions with the same command, one skipping to the goal and one not, were one
    decision to the search: it followed the first (safe) and never the second, whose
    motion goes on to a level that faults on an observation ε_c off the floor."""
    task, space = floor
    s = _skipping_strategy()
    top, _, last = s["levels"]
    fall = top["policy"][0]
    # Only observations (never true starts) reach the strip right of the start box.
    strip = {**copy.deepcopy(fall), "observation": _box(11.1, 13.5, 11.3, 15.5), "consistentCells": [0]}
    strip.pop("skipLevels")
    top["level"] = 2
    s["levels"] = [{**top, "policy": [strip, fall]}, last]
    replay = make_replay(task, s, space, executor_factory=Executor, seed=3)
    cex = replay(certify.Kind.POLICY_TOTALITY, 1, -1, None, None)
    assert cex is not None
    assert "outside every policy region of level 1" in cex.failure
    assert replay_counterexample(task, s, cex, Executor, space=space)
