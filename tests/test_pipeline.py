"""The one certification pipeline (finemotion.core.pipeline) and who goes through it.

* A strategy the checker does not prove is REFUTED, with the same
  counterexample-carrying verdicts, whether it was planned in-process
  (``synthesize``), by the service's job or by ``finemotion plan``.
* Evidence is completed in the task's planning frame, and only where it is missing.
* One termination condition: a passed deadline or a cancel before the check
  leaves every obligation undecided (UNKNOWN), never a guess.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time

import pytest
from google.protobuf import json_format

from finemotion import model
from finemotion.cli import main as cli
from finemotion.core import pipeline
from finemotion.core import synthesis as syn
from finemotion.core.frame import scale_strategy, scale_task
from finemotion.core.geometry import build_free_space
from finemotion.core.termination import Termination
from finemotion.model import ObligationKind as Kind, PlanStatus, Verdict
from finemotion.service import worker_jobs
from finemotion.v1 import planner_pb2
from tests.geometries import load_example
from tests.test_certify import lmt_fig11_by_hand

FIG15 = "finemotion/examples/lmt-fig15-history.json"


def _turned(strategy: model.Strategy, delta: float) -> model.Strategy:
    """The strategy with its top level's first command turned by ``delta``."""
    top = strategy.levels[0]
    pol = dataclasses.replace(top.policy[0], direction=top.policy[0].direction + delta)
    return dataclasses.replace(
        strategy, levels=(dataclasses.replace(top, policy=(pol, *top.policy[1:])), *strategy.levels[1:])
    )


@pytest.fixture
def misplanned(monkeypatch):
    """The planner's strategies come out with the first command turned by 90°: not certifiable."""
    real = syn.extract
    monkeypatch.setattr(syn, "extract", lambda *a, **k: _turned(real(*a, **k), math.pi / 2))


def _verdicts(obligations) -> list:
    """What was decided where, and whether a counterexample (an execution) came with it."""
    return [
        (o.kind, o.level, o.region, o.verdict, o.method, o.counterexample is not None and bool(o.counterexample.path))
        for o in obligations
    ]


def test_in_process_synthesis_refutes_where_the_service_and_the_cli_do(misplanned, tmp_path, capsys):
    task = load_example("lmt-fig15-history")
    local = syn.synthesize(task)
    assert local.status is PlanStatus.UNCERTIFIED and not local.certified
    refuted = [o for o in local.certificate.obligations if o.verdict is Verdict.REFUTED]
    assert [(o.kind, o.level, o.region) for o in refuted] == [(Kind.PRE_IMAGE, 1, 0)]
    assert refuted[0].method is model.Method.SIMULATION and refuted[0].counterexample.path
    assert local.certification_detail == "2 obligation(s) not proved"
    assert local.reason.startswith("2 obligation(s) not proved: PRE_IMAGE level 1 region 0: REFUTED")

    # The service's job, computed in this process (the same planner, turned the same way).
    data = worker_jobs.synthesize_job({"task": task, "seed": 0}, lambda item: None)
    served = planner_pb2.SynthesisResult.FromString(data)
    assert served.status == planner_pb2.SYNTHESIS_STATUS_UNCERTIFIED and not served.certified
    assert served.certification_detail == local.certification_detail and served.reason == local.reason
    as_model = model.PlanResult.from_dict(json_format.MessageToDict(served))
    assert _verdicts(as_model.certificate.obligations) == _verdicts(local.certificate.obligations)
    assert [o.counterexample for o in as_model.certificate.obligations if o.verdict is Verdict.REFUTED] == [
        refuted[0].counterexample
    ]
    assert as_model.strategy == local.strategy

    # finemotion plan prints the same table, REFUTED at the same place, and writes the strategy.
    out_path = tmp_path / "s.json"
    code = cli.main(["plan", FIG15, "-o", str(out_path)])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_NOT_CERTIFIED, err
    assert "  pre-image       1      0 REFUTED" in out and "counterexample:" in out
    assert model.Strategy.from_dict(json.loads(out_path.read_text())) == local.strategy


def test_a_verified_strategy_gets_the_certificate_of_its_plan(misplanned):
    """VerifyStrategy's job and certify_strategy decide what synthesize decided."""
    task = load_example("lmt-fig15-history")
    local = syn.synthesize(task)
    data = worker_jobs.verify_job({"task": task, "strategy": local.strategy.to_dict()}, lambda item: None)
    cert = model.Certificate.from_dict(
        json_format.MessageToDict(planner_pb2.VerifyStrategyResponse.FromString(data).certificate)
    )
    assert _verdicts(cert.obligations) == _verdicts(local.certificate.obligations)
    assert cert.strategy_hash == local.certificate.strategy_hash
    again = pipeline.certify_strategy(task, local.strategy)
    assert _verdicts(again.certificate.obligations) == _verdicts(local.certificate.obligations)
    assert again.added == pipeline.Evidence() and again.strategy is local.strategy


def test_evidence_is_added_only_where_missing_and_in_the_planning_frame():
    task = load_example("lmt-fig11-two-motions")
    space = build_free_space(task)
    hand = lmt_fig11_by_hand(-35 * math.pi / 180)
    for lv in hand["levels"]:
        for pol in lv["policy"]:
            del pol["consistentCells"]
    done, added = pipeline.complete_evidence(task, hand, space)
    assert added == pipeline.Evidence(consistent_cells=2, witnesses=2, witnesses_failed=0)
    assert [p.consistent_cells for lv in done.levels for p in lv.policy] == [(0,), (0, 1, 2, 3, 4)]
    assert all(p.witness.pieces for lv in done.levels for p in lv.policy)
    # Complete evidence is kept as it is.
    same, nothing = pipeline.complete_evidence(task, done, space)
    assert same is done and nothing == pipeline.Evidence()
    # The same task at 1/1024 the size: the same evidence, scaled exactly (built in the frame).
    k = 2.0**-10
    small, added_small = pipeline.complete_evidence(scale_task(task, k), scale_strategy(hand, k))
    assert added_small == added and small == scale_strategy(done, k)
    checked = pipeline.certify_strategy(task, hand, space=space, complete_evidence=True)
    assert checked.certified and checked.added == added and checked.strategy == done
    assert set(checked.stats) == {"witness_time", "witness_failures", "certify_time"}


def test_an_unreadable_strategy_is_handed_to_the_checker_as_it_is():
    task = load_example("lmt-fig15-history")
    bad = {"levels": [{"level": 1, "policy": [{"direction": "east"}]}]}
    checked = pipeline.certify_strategy(task, bad, complete_evidence=True)
    assert checked.strategy is bad and checked.added == pipeline.Evidence() and not checked.certified
    (only,) = checked.certificate.obligations
    assert only.verdict is Verdict.UNKNOWN and "levels[0].policy[0].direction" in only.detail


@pytest.mark.parametrize(
    "stop, why",
    [
        (lambda: Termination(time.monotonic() - 1.0), "time limit reached"),
        (lambda: Termination.after(0.0), "time limit of 0 s reached"),
        (lambda: _cancelled(), "cancelled"),
    ],
)
def test_a_condition_that_holds_decides_nothing(stop, why):
    task = load_example("lmt-fig11-two-motions")
    hand = lmt_fig11_by_hand(-35 * math.pi / 180)
    checked = pipeline.certify_strategy(task, hand, termination=stop(), complete_evidence=True)
    # No witness was built, no obligation decided, and nothing was guessed.
    assert checked.added == pipeline.Evidence(witnesses_failed=2)
    (only,) = checked.certificate.obligations
    assert (
        only.verdict is Verdict.UNKNOWN and only.detail == f"check stopped ({why}); remaining obligations not decided"
    )
    assert not checked.certified


def _cancelled() -> Termination:
    t = Termination.never()
    t.cancel()
    return t


def test_the_replay_finds_nothing_once_stopped():
    task = load_example("lmt-fig11-two-motions")
    strategy = _turned(model.Strategy.from_dict(lmt_fig11_by_hand(0.0)), math.pi)
    live = pipeline.make_replay(task, strategy)("PRE_IMAGE", 2, 0, (-2.0, 0.5), None)
    assert isinstance(live, model.Counterexample)
    stopped = pipeline.make_replay(task, strategy, termination=_cancelled())
    assert stopped("PRE_IMAGE", 2, 0, (-2.0, 0.5), None) is None


def test_a_check_that_raises_leaves_the_strategy_uncertified(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("out of order")

    monkeypatch.setattr(pipeline, "certify_strategy", broken)
    res = syn.synthesize(load_example("lmt-fig15-history"))
    assert res.status is PlanStatus.UNCERTIFIED and res.strategy is not None and res.certificate is None
    assert not res.certified and res.certification_detail == "the certificate check failed: RuntimeError: out of order"
