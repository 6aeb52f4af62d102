"""Batch planning (finemotion/batch.py, ``finemotion batch``): in-process and on a local
Ray instance, with the very strategies a single plan gives."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from finemotion import batch
from finemotion.cli.main import main
from tests.geometries import EXAMPLES, load_example

#: Quick reference tasks (a few seconds each).
NAMES = ("lmt-fig15-history", "chamfered-peg")


def _tasks():
    # A time limit no load reaches: the test compares strategies, not speed (a Ray worker sharing
    # two cores with the other test worker has taken over 60 s for a 5 s plan).
    out = []
    for n in NAMES:
        t = load_example(n)
        out.append((n, replace(t, options=replace(t.options, time_limit_seconds=600.0))))
    return out


def test_cli_batch_in_process_writes_one_certified_strategy_per_task(tmp_path, capsys, planned):
    out = tmp_path / "out"
    code = main(["--quiet", "batch", *(str(EXAMPLES / f"{n}.json") for n in NAMES), "-o", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary["tasks"]) == set(NAMES)
    assert json.loads((out / "batch.json").read_text()) == summary
    for name in NAMES:
        row = summary["tasks"][name]
        assert row["certified"] and row["where"] == "in-process"
        written = json.loads((out / f"{name}.strategy.json").read_text())
        # The same strategy a single plan writes.
        assert written["levels"] == planned(name)[2].strategy.to_dict()["levels"]


def test_batch_on_a_local_ray_instance_equals_in_process(planned):
    pytest.importorskip("ray")
    there = {item.name: item for item in batch.plan_batch(_tasks(), ray=batch.LOCAL, num_cpus=2)}
    assert set(there) == set(NAMES)
    for name in NAMES:
        a, b = planned(name)[2], there[name].result  # in-process: the batch's in-process path is the test above
        assert b.certified and b.status == a.status
        assert b.strategy.to_dict() == a.strategy.to_dict()
        assert there[name].where == "ray-local"


def test_batch_refuses_bad_input_before_planning(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    doc = json.loads((EXAMPLES / "chamfered-peg.json").read_text())
    doc["uncertainty"]["position"] = -1
    bad.write_text(json.dumps(doc))
    out = tmp_path / "out"
    assert main(["batch", str(EXAMPLES / "chamfered-peg.json"), str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "uncertainty" in err
    assert not (out / "chamfered-peg.strategy.json").exists()  # nothing planned
    twice = [str(EXAMPLES / "chamfered-peg.json")] * 2
    assert main(["batch", *twice, "-o", str(out)]) == 2
    assert "distinct names" in capsys.readouterr().err
    assert main(["batch", twice[0], "-o", str(out), "--cpus", "2"]) == 2
    assert "--ray local" in capsys.readouterr().err


def test_plan_batch_refuses_repeated_names():
    task = load_example("lmt-fig15-history")
    with pytest.raises(ValueError, match="unique"):
        list(batch.plan_batch([("a", task), ("a", task)]))
