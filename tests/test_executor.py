"""The robot-side executor refuses, at construction, what it does not implement."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import pytest
from google.protobuf import json_format

from finemotion.cli import main as cli
from finemotion.executor import Executor, UnsupportedStrategy
from finemotion.v1 import strategy_pb2

ROOT = Path(__file__).resolve().parent.parent
CORPUS = ROOT / "tests" / "corpus"
FIG11 = json.loads((CORPUS / "lmt-fig11-two-motions.strategy.json").read_text())


def _with(path, value) -> dict:
    s = copy.deepcopy(FIG11)
    d = s
    for k in path[:-1]:
        d = d[k]
    if value is None:
        d.pop(path[-1], None)
    else:
        d[path[-1]] = value
    return s


REGION = ["levels", 1, "policy", 0]
PRED = REGION + ["predicate"]
OBS_X = REGION + ["observation", 0, "exterior", "points", 0, "x"]

REFUSED = [
    (["formatVersion"], "99", "formatVersion"),
    (["formatVersion"], 1, "formatVersion"),
    (PRED + ["kind"], "PREDICATE_KIND_TIME", "levels[1].policy[0].predicate.kind"),
    (PRED + ["kind"], "PREDICATE_KIND_POSITION", "levels[1].policy[0].predicate.kind"),
    (PRED + ["kind"], "PREDICATE_KIND_VELOCITY_SIGNATURE", "levels[1].policy[0].predicate.kind"),
    (PRED + ["kind"], "PREDICATE_KIND_UNSPECIFIED", "levels[1].policy[0].predicate.kind"),
    (PRED + ["speedThreshold"], 0.0, "levels[1].policy[0].predicate.speedThreshold"),
    (PRED + ["speedThreshold"], 1.0, "levels[1].policy[0].predicate.speedThreshold"),
    (PRED + ["speedThreshold"], float("nan"), "levels[1].policy[0].predicate.speedThreshold"),
    (PRED + ["speedThreshold"], "0.05", "levels[1].policy[0].predicate.speedThreshold"),
    (PRED + ["settleTime"], 0.0, "levels[1].policy[0].predicate.settleTime"),
    (PRED + ["settleTime"], float("inf"), "levels[1].policy[0].predicate.settleTime"),
    (PRED + ["maxDuration"], 5.0, "levels[1].policy[0].predicate.maxDuration"),
    (REGION + ["direction"], float("nan"), "levels[1].policy[0].direction"),
    (REGION + ["direction"], 1.0000000003082755e+17, "levels[1].policy[0].direction"),
    (REGION + ["direction"], 10 ** 400, "levels[1].policy[0].direction"),
    (REGION + ["done"], "yes", "levels[1].policy[0].done"),
    (OBS_X, float("nan"), "levels[1].policy[0].observation[0].exterior.points[0].x"),
    (REGION + ["observation", 0, "exterior", "points"], [], "levels[1].policy[0].observation[0].exterior.points"),
    (["levels", 0, "level"], "2", "levels[0].level"),
    (["levels"], [], "levels"),
]


@pytest.mark.parametrize("path, value, field", REFUSED, ids=[f"{r[2]}={r[1]!r}"[:60] for r in REFUSED])
def test_refuses_at_construction_naming_the_field(path, value, field):
    with pytest.raises(UnsupportedStrategy) as info:
        Executor(_with(path, value))
    assert isinstance(info.value, ValueError)
    assert info.value.field == field
    assert str(info.value).startswith(field + ":")


def test_runs_what_it_implements():
    for f in sorted(CORPUS.glob("*.strategy.json")):
        Executor(json.loads(f.read_text()))
    # Absent format version, predicate kind, threshold and settle time: "1", STICK and the defaults.
    s = _with(["formatVersion"], None)
    for lv in s["levels"]:
        for p in lv["policy"]:
            p["predicate"] = {}
    Executor(s)
    # The proto message works as well.
    Executor(json_format.ParseDict(FIG11, strategy_pb2.Strategy()))


def test_cli_simulate_refuses_with_exit_2(tmp_path, capsys):
    strategy = tmp_path / "s.json"
    strategy.write_text(json.dumps(_with(PRED + ["kind"], "PREDICATE_KIND_TIME")))
    code = cli.main(["simulate", str(ROOT / "examples" / "lmt-fig11-two-motions.json"), str(strategy),
                     "--runs", "3"])
    err = capsys.readouterr().err
    assert code == cli.EXIT_INVALID
    assert "levels[1].policy[0].predicate.kind" in err and "Traceback" not in err
    strategy.write_text(json.dumps(_with(["formatVersion"], "99")))
    assert cli.main(["simulate", str(ROOT / "examples" / "lmt-fig11-two-motions.json"), str(strategy)]) \
        == cli.EXIT_INVALID
    assert "formatVersion" in capsys.readouterr().err


def test_closed_loop_simulation_raises_the_refusal():
    from finemotion.taskio import load_task
    from finemotion.core.closedloop import simulate_strategy

    _, task = load_task(ROOT / "examples" / "lmt-fig11-two-motions.json")
    with pytest.raises(UnsupportedStrategy, match="formatVersion"):
        simulate_strategy(task, _with(["formatVersion"], "99"), Executor, 2)


#: Entries of REFUSED that proto3 JSON reads as valid values, and so does the
#: checker (it reads a dict as protobuf does, with finemotion.model): a 0
#: threshold or settle time is the same as absent (the executor's default),
#: UNSPECIFIED is an absent kind (STICK), a number may be written as a string.
#: The checker certifies the message it read; the CLI and the service hand the
#: executor that message's canonical JSON, which the executor runs.
PROTO3_READS_AS_VALID = {
    ("levels[1].policy[0].predicate.kind", "PREDICATE_KIND_UNSPECIFIED"),
    ("levels[1].policy[0].predicate.speedThreshold", 0.0),
    ("levels[1].policy[0].predicate.speedThreshold", "0.05"),
    ("levels[1].policy[0].predicate.settleTime", 0.0),
    ("levels[0].level", "2"),
}


def test_every_refusal_is_also_refused_by_the_checker():
    """The executor refuses nothing the checker would certify (so a certificate is always executable)."""
    from finemotion import model
    from finemotion.taskio import load_task
    from finemotion.core.certify import validate_strategy

    _, task = load_task(ROOT / "examples" / "lmt-fig11-two-motions.json")
    accepted = set()
    for path, value, field in REFUSED:
        strategy = _with(path, value)
        problems = validate_strategy(task, strategy)
        if not problems:
            accepted.add((field, value))
            Executor(model.Strategy.from_dict(strategy).to_dict())  # the message the checker read: runs
            continue
        assert any(p == field or p.startswith(field + ".") or p.startswith(field + "[") for p, _ in problems), \
            (field, problems)
    assert accepted == PROTO3_READS_AS_VALID
    assert validate_strategy(task, FIG11) == []
    assert math.isfinite(FIG11["levels"][0]["policy"][0]["direction"])
