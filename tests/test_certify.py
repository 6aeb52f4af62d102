"""Certificates (docs/DESIGN.md §3): reference strategies are proved, broken ones are refuted.

* Every reference strategy (``examples/*.json`` except the infeasible one)
  is planned once and must come back certified, every obligation PROVED.
* The mutation tests (commands rotated, regions enlarged, levels dropped,
  subgoals shrunk, the task changed after the fact) are in
  ``tests/test_certify_mutants.py``; here stale witnesses, the replay search
  and counterexamples.
* Margins and worst-case execution times: proved, or reported as not proved.
* A hand-written strategy (LMT's Fig. 11 plan typed in as JSON, no witness)
  is verified with the untrusted witness builder and the checker alone.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from fractions import Fraction
from typing import List, Tuple

import pytest
from google.protobuf import json_format

from finemotion import model
from finemotion.executor import Executor
from finemotion.v1 import certificate_pb2
from finemotion.core import replay as replay_mod
from finemotion.core.certify import Kind, Method, Verdict, check, level_number
from finemotion.core.closedloop import simulate_strategy
from finemotion.core.frame import scale_strategy, scale_task
from finemotion.core.geometry import build_free_space
from finemotion.core.replay import describe, make_replay, parse_spec, replay_counterexample
from finemotion.core.synthesis import synthesize
from finemotion.model import PlanStatus as Status
from finemotion.core.witness import attach_witnesses
from tests.geometries import example_names, load_example
from tests.test_certify_mutants import _past_margin, _strip, _turn

REFERENCE = tuple(n for n in example_names() if n != "infeasible-sticky")
DEG = math.pi / 180
#: Closed-loop runs of a hand-written strategy.
SIM_RUNS = 120


# ---------------------------------------------------------------------------
# Each reference task is planned once per module (the ``planned`` fixture of
# tests/conftest.py)
# ---------------------------------------------------------------------------


def _verdicts(cert: model.Certificate) -> List[model.Verdict]:
    return [o.verdict for o in cert.obligations]


def _unproved(cert: model.Certificate) -> List[tuple]:
    return [(o.kind.name, o.level, o.region, o.verdict.name, o.detail) for o in cert.not_proved()]


@pytest.mark.parametrize("name", REFERENCE)
def test_reference_strategy_is_fully_proved(planned, name):
    task, _, result = planned(name)
    assert result.status == Status.EXACT_SOLUTION, result.reason
    cert = result.certificate
    assert not _unproved(cert), f"{name}: unproved obligations {_unproved(cert)}"
    assert result.certified and cert.certified and result.certification_detail == ""
    # One pre-image and one termination entry per commanded region, coverage once.
    kinds = [o.kind for o in cert.obligations]
    regions = sum(1 for lv in result.strategy.levels for p in lv.policy if not p.done)
    assert kinds.count(Kind.PRE_IMAGE) == regions
    assert kinds.count(Kind.COVERAGE) == 1
    assert kinds.count(Kind.POLICY_TOTALITY) == len(result.strategy.levels)
    # Every stated margin is proved (the witness is built for the widened cone).
    stated = [
        (level_number(lv, li, len(result.strategy.levels)), ri, p.margin)
        for li, lv in enumerate(result.strategy.levels)
        for ri, p in enumerate(lv.policy)
        if not p.done and not p.failed and p.margin > 0
    ]
    assert [(m.level, m.region, m.margin) for m in cert.margins] == stated
    assert all(m.verdict is Verdict.PROVED for m in cert.margins), [m.detail for m in cert.margins]
    # Its dict is the proto3 JSON form of finemotion.v1.Certificate.
    assert (
        json_format.MessageToDict(json_format.ParseDict(cert.to_dict(), certificate_pb2.Certificate()))
        == cert.to_dict()
    )


def test_verdict_and_method_names_are_the_proto_enum_values():
    """The checker writes the proto's own value names (JSON parses them; no number is guessed)."""
    assert Verdict is model.Verdict and Method is model.Method  # one definition, the model's
    for ours, theirs in ((Verdict, certificate_pb2.Verdict), (Method, certificate_pb2.Method)):
        assert {m.value: m.number for m in ours} == dict(theirs.items())
    assert [(m.name, m.value) for m in Verdict if m.number] == [
        ("PROVED", "VERDICT_PROVED"),
        ("REFUTED", "VERDICT_REFUTED"),
        ("UNKNOWN", "VERDICT_UNKNOWN"),
    ]


def test_walls_off_the_planning_grid_still_certify():
    """Free space is rounded to a 1e-9 grid for planning, but the checker uses
    the exact walls.  A random staircase has walls at full double precision:
    its subgoal cells must be written on the exact walls, or motions that
    really end on a wall would be found stopping outside the subgoal."""
    from tests import geometries as geo

    st = geo.staircase(16, 0)
    gx = st.goal[1][0]
    task = dataclasses.replace(
        st,
        name="stair16-wide",
        start=geo.box_ring(gx - 3.0, 5.5, gx - 0.5, 6.5),
        options=dataclasses.replace(st.options, max_motions=3, directions=72),
    )
    result = synthesize(task)
    assert result.status == Status.EXACT_SOLUTION, result.reason
    assert not _unproved(result.certificate)
    assert result.motions >= 2  # the hard case: an intermediate subgoal on the walls


def test_subgoals_on_slanted_walls_carry_exact_points():
    """On the 45° chamfers of the peg task the exact C-surfaces hold almost no
    points with double coordinates: a 2-motion plan (wide start) must state
    its subgoal with exact rationals, and the checker must prove it."""
    from tests import geometries as geo

    peg = load_example("chamfered-peg")
    task = dataclasses.replace(peg, name="peg-wide", start=geo.box_ring(-1.0, 0.5, 1.0, 1.5))
    result = synthesize(task)
    assert result.status == Status.EXACT_SOLUTION, result.reason
    assert result.motions == 2
    assert not _unproved(result.certificate)
    segs = [s for lv in result.strategy.levels for s in lv.subgoal.intervals]
    exact = [s for s in segs if s.exact_a is not None]
    assert exact, "expected exact endpoints on the chamfer walls"
    for s in exact:  # the doubles are the rounding of the exact points
        for e, v in ((s.exact_a, s.a), (s.exact_b, s.b)):
            assert abs(float(Fraction(e.x)) - v.x) < 1e-12
            assert abs(float(Fraction(e.y)) - v.y) < 1e-12
    # Dropping the exact points leaves doubles off the walls: no longer proved.
    stripped = result.strategy.to_dict()
    for lv in stripped["levels"]:
        for r in [lv["subgoal"], *lv.get("cells", [])]:
            for s in r.get("intervals", []):
                s.pop("exactA", None)
                s.pop("exactB", None)
            r.pop("exactCorners", None)
        for pol in lv["policy"]:
            pol.pop("witness", None)
    stripped, _ = attach_witnesses(task, stripped, build_free_space(task))
    assert not check(task, stripped).certified


def test_exact_corners_must_match_the_corners(planned):
    task, _, result = planned("lmt-fig11-two-motions")
    bad = result.strategy.to_dict()
    lv = bad["levels"][-1]
    lv["subgoal"]["exactCorners"] = [{"x": "0", "y": "0"}] * (len(lv["subgoal"].get("corners", [])) + 1)
    for r in lv.get("cells", []):
        r["exactCorners"] = [{"x": "0", "y": "0"}] * (len(r.get("corners", [])) + 1)
    cert = check(task, bad)
    assert not cert.certified
    assert any("exactCorners" in o.detail for o in cert.obligations)


def _shifted(task, dx: float, dy: float):
    """The same task translated by (dx, dy): the same problem in other numbers."""

    def sh(ring):
        return tuple((x + dx, y + dy) for x, y in ring)

    x0, y0, x1, y1 = task.workspace
    return dataclasses.replace(
        task,
        obstacles=tuple(dataclasses.replace(o, points=sh(o.points)) for o in task.obstacles),
        workspace=(x0 + dx, y0 + dy, x1 + dx, y1 + dy),
        start=sh(task.start),
        goal=sh(task.goal),
    )


#: Variants of the reference tasks that once came back UNCERTIFIED though
#: their strategies were sound: non-dyadic coordinates (start pieces shaved
#: by rounding; spiky or sliver observation faces dropped) and a finer ε_c (a wall
#: piece touching a start area only at a vertex of F taken as a start).
VARIANTS = {
    "fig10 shifted by (1/3, 0.7)": lambda: _shifted(load_example("lmt-fig10-biased-search"), 1 / 3, 0.7),
    "fig11 with eps_c 2": lambda: dataclasses.replace(load_example("lmt-fig11-two-motions"), eps_c=2.0),
    "fig11 shifted by (0.1, 0.1)": lambda: _shifted(load_example("lmt-fig11-two-motions"), 0.1, 0.1),
    # The last terminal interval of a wall ended an ulp short of the vertex of
    # F (a + 1.0 * (b - a) != b), so its Out(c, θ) missed the corner's slide
    # off the shoulder; the checker's closed interval includes the corner.
    "fig17 shifted by (0.37, -0.21)": lambda: _shifted(load_example("lmt-fig17-sensing"), 0.37, -0.21),
    # A start piece's vertex at the rounded vertex of F captured the witness's
    # corner (the snapper took the first vertex within SNAP_TOL).
    "fig11 shifted by (1/3, 0.7)": lambda: _shifted(load_example("lmt-fig11-two-motions"), 1 / 3, 0.7),
    # Start pieces carved from the rounded F left a sliver of start ∩ F
    # between the rounded and the exact floor outside every piece.
    "fig15 shifted by (-5/3, -1/9)": lambda: _shifted(load_example("lmt-fig15-history"), -5 / 3, -1 / 9),
    "fig10 shifted by (-5/3, -1/9)": lambda: _shifted(load_example("lmt-fig10-biased-search"), -5 / 3, -1 / 9),
}


#: Run by ``make test-deep`` only: shifts that found nothing of their own, and Fig. 17's
#: (planning it takes the longest; fig11 shifted by (1/3, 0.7) keeps an ulp-level regression).
DEEP_VARIANTS = ("fig11 shifted by (0.1, 0.1)", "fig10 shifted by (-5/3, -1/9)", "fig17 shifted by (0.37, -0.21)")


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=[pytest.mark.deep] if n in DEEP_VARIANTS else []) for n in sorted(VARIANTS)]
)
def test_reference_variants_certify(name):
    task = VARIANTS[name]()
    result = synthesize(task)
    assert result.status == Status.EXACT_SOLUTION, (result.status, result.reason)
    assert not _unproved(result.certificate)


def test_convex_areas_are_simple():
    """Observation areas are read as convex polygons; left turns alone would
    admit a pentagram (it winds twice, so its signed area counts its middle
    twice) and spikes."""
    from finemotion.core.certify import convex_ccw, qv

    star = [
        qv((math.cos(math.pi / 2 + k * 4 * math.pi / 5), math.sin(math.pi / 2 + k * 4 * math.pi / 5))) for k in range(5)
    ]
    assert not convex_ccw(star)
    assert not convex_ccw([qv(p) for p in [(0, 0), (2, 0), (1, 0), (1, 1)]])  # a spike
    assert not convex_ccw([qv(p) for p in [(0, 1), (1, 1), (1, 0), (0, 0)]])  # clockwise
    for ok in (
        [(0, 0), (1, 0), (1, 1), (0, 1)],
        [(1, 0), (1, 1), (0, 1), (0, 0)],
        [(0, 0), (1, 0), (2, 0), (2, 1), (0, 1)],
        [(0, 0), (1, 0), (1, 0), (1, 1), (0, 1)],
    ):
        assert convex_ccw([qv(p) for p in ok]), ok


def test_stale_witnesses_are_not_trusted(planned):
    """A rotated command with the original (now wrong) witness is never certified."""
    for name in ("lmt-fig11-two-motions", "lmt-fig15-history", "chamfered-peg"):
        task, space, result = planned(name)
        for delta in (90 * DEG, _past_margin(result.strategy.to_dict()["levels"][0]["policy"][0], 10 * DEG)):
            m = result.strategy.to_dict()
            _turn(m["levels"][0]["policy"][0], delta)
            cert = check(task, m, replay=make_replay(task, m, space, executor_factory=Executor))
            assert not cert.certified, name
            pre = [
                o
                for o in cert.obligations
                if o.kind is Kind.PRE_IMAGE and o.level == m["levels"][0]["level"] and o.region == 0
            ]
            assert pre and pre[0].verdict in (Verdict.REFUTED, Verdict.UNKNOWN)
            for o in cert.obligations:
                if o.verdict is Verdict.REFUTED:
                    assert replay_counterexample(task, m, o.counterexample, Executor, space=space)


# ---------------------------------------------------------------------------
# The replay search itself
# ---------------------------------------------------------------------------


def test_replay_respects_budget_and_finds_nothing_on_a_sound_strategy(planned, monkeypatch):
    task, space, result = planned("lmt-fig11-two-motions")
    calls = []
    real = replay_mod.simulate_motion

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(replay_mod, "simulate_motion", counting)
    replay = make_replay(task, result.strategy, space, executor_factory=Executor, budget_runs=120)
    assert replay("PRE_IMAGE", 2, 0, (-2.0, 0.5), (-1.0, 2.0)) is None
    assert 0 < len(calls) <= 120
    calls.clear()
    assert replay("PRE_IMAGE", 1, 0, (4.0, 0.5), None) is None  # not a start point: random starts
    assert 0 < len(calls) <= 120


def test_counterexample_replays_exactly_and_tampering_is_rejected(planned):
    task, space, result = planned("lmt-fig11-two-motions")
    m = _strip(result.strategy.to_dict())
    _turn(m["levels"][1]["policy"][0], 90 * DEG)  # level 1 now pushes up-left
    found = make_replay(task, m, space, executor_factory=Executor)("PRE_IMAGE", 1, 0, (1.0, -1.0), None)
    assert isinstance(found, model.Counterexample)
    cex = found.to_dict()
    json_format.ParseDict(cex, certificate_pb2.Counterexample())
    assert replay_counterexample(task, m, found, Executor, space=space)
    assert replay_counterexample(task, m, cex, Executor, space=space)
    assert len(cex["errorHistory"]) >= 2 and len(cex["observations"]) >= 2 and len(cex["path"]) >= 2
    # The original strategy survives the same execution.
    assert not replay_counterexample(task, result.strategy, cex, Executor, space=space)
    # Illegitimate executions are not counterexamples.
    far = copy.deepcopy(cex)
    far["observations"][0] = {"x": found.start.x + 2 * task.eps_c, "y": found.start.y}
    assert not replay_counterexample(task, m, far, Executor, space=space)
    outside = copy.deepcopy(cex)
    outside["start"] = {"x": 9.0, "y": 5.0}
    assert not replay_counterexample(task, m, outside, Executor, space=space)
    wild = copy.deepcopy(cex)
    wild["errorHistory"] = [3 * task.eps_v] * len(cex["errorHistory"])
    wild["failure"] = "tampered; histories: " + " ".join(f"const({3 * task.eps_v!r})" for _ in cex["errorHistory"])
    assert not replay_counterexample(task, m, wild, Executor, space=space)
    for spec in (("const", -0.1), ("switch", 0.1, -0.1, 0.25), ("walk", 12345, 0.2), ("bang", 7, 0.3)):
        assert parse_spec(describe(spec)) == spec


# ---------------------------------------------------------------------------
# A strategy typed in by hand: LMT's Fig. 11 plan
# ---------------------------------------------------------------------------


def _pt(x, y):
    return {"x": x, "y": y}


def _rect(x0, y0, x1, y1):
    return {"exterior": {"points": [_pt(x0, y0), _pt(x1, y0), _pt(x1, y1), _pt(x0, y1)]}}


STICK = {"kind": "PREDICATE_KIND_STICK", "speedThreshold": 0.05, "settleTime": 0.2}


def lmt_fig11_by_hand(first_direction: float) -> dict:
    """LMT's Fig. 11 plan as a user would type it (no witness, no planner).

    Level 2: whatever is observed, move right (or down-right) until the walls
    right of the hole stop the part; level 1: whatever is observed, move
    down-left into the bottom-left corner of the hole.
    """
    walls = [
        {"intervals": [{"a": _pt(4, 0), "b": _pt(4, 3)}]},  # the step's wall right of the hole
        {"intervals": [{"a": _pt(1, -2), "b": _pt(1, 0)}]},  # the hole's right wall
        {"corners": [_pt(4, 0)]},  # the foot of the step
        {"corners": [_pt(1, 0)]},  # the rim of the hole
        {"corners": [_pt(1, -2)]},  # the hole's bottom-right corner
    ]
    return {
        "formatVersion": "1",
        "taskName": "lmt-fig11-two-motions",
        "levels": [
            {
                "level": 2,
                "subgoal": {"areas": [_rect(-6, 0, 3.5, 1)]},
                "cells": [{"areas": [_rect(-6, 0, 3.5, 1)]}],
                "policy": [
                    {
                        "observation": [_rect(-20, -20, 20, 20)],
                        "direction": first_direction,
                        "predicate": STICK,
                        "consistentCells": [0],
                    }
                ],
            },
            {
                "level": 1,
                "subgoal": {
                    "intervals": [w["intervals"][0] for w in walls if "intervals" in w],
                    "corners": [w["corners"][0] for w in walls if "corners" in w],
                },
                "cells": walls,
                "policy": [
                    {
                        "observation": [_rect(-20, -20, 20, 20)],
                        "direction": -135 * DEG,
                        "predicate": STICK,
                        "consistentCells": list(range(len(walls))),
                    }
                ],
            },
        ],
    }


@pytest.mark.parametrize("first", [0.0, -35 * DEG], ids=["right", "down-right-35"])
def test_hand_written_fig11_strategy(first):
    task = load_example("lmt-fig11-two-motions")
    space = build_free_space(task)
    strategy, failed = attach_witnesses(task, lmt_fig11_by_hand(first), space)
    cert = check(task, strategy, replay=make_replay(task, strategy, space, executor_factory=Executor))
    rep = simulate_strategy(task, strategy, Executor, SIM_RUNS, space=space, seed=2)
    print(
        f"\nhand-written Fig. 11 plan, first command {math.degrees(first):.0f}°: "
        f"witness failures {failed}, certified {cert.certified}, simulation {rep.successes}/{rep.runs}"
    )
    for o in cert.obligations:
        print(f"  {o.kind.name:16s} L{o.level} R{o.region:>2d} {o.verdict.name:8s} {o.detail[:90]}")
    for o in cert.obligations:
        if o.verdict is Verdict.REFUTED:
            assert replay_counterexample(task, strategy, o.counterexample, Executor, space=space)
    if cert.certified:
        assert rep.successes == rep.runs, rep.failures[:3]
    if first != 0.0:
        # With the command down-right the plan is fully proved.
        assert cert.certified, _unproved(cert)


# ---------------------------------------------------------------------------
# Reading the strategy: the typed model, one hash, proto3's defaults
# ---------------------------------------------------------------------------


def _corpus(name: str) -> Tuple[object, dict]:
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parent
    return load_example(name), json.loads((root / "corpus" / f"{name}.strategy.json").read_text())


def _decided(cert: model.Certificate) -> List[tuple]:
    """The certificate without its timings: what was decided."""
    return [(o.kind, o.level, o.region, o.verdict, o.method, o.detail) for o in cert.obligations]


def test_one_strategy_one_hash_and_one_certificate():
    """A dict with explicit zeros, protobuf's JSON of it and the typed model are one
    strategy: the same hash (of the canonical JSON, witnesses included) and the same verdicts."""
    from finemotion.v1 import strategy_pb2

    task, s = _corpus("lmt-fig15-history")
    proto = json_format.MessageToDict(json_format.ParseDict(s, strategy_pb2.Strategy()))
    assert proto != s  # the corpus file writes zeros (as the planner once did); protobuf drops them
    certs = [check(task, x) for x in (s, proto, model.Strategy.from_dict(s))]
    assert all(c.certified for c in certs)
    assert len({c.strategy_hash for c in certs}) == 1
    assert _decided(certs[0]) == _decided(certs[1]) == _decided(certs[2])
    import hashlib
    import json

    assert (
        certs[0].strategy_hash
        == hashlib.sha256(json.dumps(proto, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    )
    moved = copy.deepcopy(s)
    point = moved["levels"][0]["policy"][0]["witness"]["pieces"][0]["points"][0]
    point["x"] = str(Fraction(point["x"]) + Fraction(1, 10**9))
    assert check(task, moved).strategy_hash != certs[0].strategy_hash


@pytest.mark.parametrize("field, value", [("speedThreshold", 0.0), ("settleTime", 0.0), ("kind", 0)])
def test_a_zero_is_the_default_as_in_proto3(field, value):
    """0 (or the UNSPECIFIED kind) cannot be told from absent: it reads as the executor's
    default (0.05, 0.2 s, STICK), the same strategy as with the field left out."""
    task, s = _corpus("lmt-fig15-history")
    zero, absent = copy.deepcopy(s), copy.deepcopy(s)
    zero["levels"][0]["policy"][0]["predicate"][field] = value
    del absent["levels"][0]["policy"][0]["predicate"][field]
    a, b = check(task, zero), check(task, absent)
    assert a.certified and b.certified
    assert a.strategy_hash == b.strategy_hash and _decided(a) == _decided(b)
    negative = copy.deepcopy(s)
    negative["levels"][0]["policy"][0]["predicate"]["speedThreshold"] = -0.0  # written out by protobuf: a value
    assert not check(task, negative).certified


@pytest.mark.parametrize(
    "path, value, field",
    [
        (["levels", 0, "policy", 0, "direction"], "east", "levels[0].policy[0].direction"),
        (["levels", 0, "policy", 0, "done"], 1, "levels[0].policy[0].done"),
        (["levels", 0, "policy", 0, "consistentCells"], [0, 1.5], "levels[0].policy[0].consistentCells[1]"),
        (["levels", 0, "policy", 0, "predicate", "kind"], "stick", "levels[0].policy[0].predicate.kind"),
        (
            ["levels", 0, "policy", 0, "predicate", "speed_threshold"],
            0.01,
            "levels[0].policy[0].predicate.speed_threshold",
        ),
        (["levels", 0, "cells", 0, "areas", 0, "colour"], "red", "levels[0].cells[0].areas[0].colour"),
        (["assumptions"], [], "assumptions"),
    ],
)
def test_an_unreadable_strategy_decides_nothing(path, value, field):
    """A dict that is not a Strategy's proto3 JSON (wrong type, unknown field, a proto field
    name the executor would not read) is refused before any obligation, the field named."""
    task, s = _corpus("lmt-fig15-history")
    d = s
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value
    cert = check(task, s)
    assert not cert.certified
    assert cert.obligations and all(o.verdict is Verdict.UNKNOWN for o in cert.obligations)
    assert cert.obligations[0].detail.startswith(f"invalid strategy, no obligation decided: {field}: "), (
        cert.obligations[0].detail
    )
    assert cert.strategy_hash == ""  # no strategy was read
    from finemotion.core.certify import validate_strategy

    assert [p for p, _ in validate_strategy(task, s)] == [field]


def test_a_typed_strategy_is_checked_like_its_dict():
    """A model.Strategy is read again from its canonical JSON: in-process nothing checks the
    types of a dataclass's fields, so a wrong one is refused, never raised or certified."""
    import dataclasses as dc

    task, s = _corpus("lmt-fig15-history")
    typed = model.Strategy.from_dict(s)
    assert _decided(check(task, typed)) == _decided(check(task, s))
    region = dc.replace(typed.levels[0].policy[0], direction="east")
    broken = dc.replace(typed, levels=(dc.replace(typed.levels[0], policy=(region,)),))
    cert = check(task, broken)
    assert not cert.certified and all(o.verdict is Verdict.UNKNOWN for o in cert.obligations)
    assert "invalid strategy" in cert.obligations[0].detail


def test_an_absent_level_number_is_its_place():
    """proto3 reads an absent level number as 0: the level is labelled by its place (L … 1)."""
    task, s = _corpus("lmt-fig11-two-motions")
    for lv in s["levels"]:
        lv.pop("level")
    cert = check(task, s)
    assert cert.certified
    assert sorted({o.level for o in cert.obligations}) == [1, 2]


# ---------------------------------------------------------------------------
# Margins (Certificate.margins): proved for the widened cone, never taken on trust
# ---------------------------------------------------------------------------


def _certified_at(task, space, strategy: dict, li: int, ri: int, delta: float) -> bool:
    """The strategy with one command turned by ``delta``, fresh witnesses, checked for the nominal cone."""
    m = _strip(strategy)
    _turn(m["levels"][li]["policy"][ri], delta)
    for pol in m["levels"][li]["policy"]:
        pol.pop("margin", None)
    built, _ = attach_witnesses(task, m, space)
    return check(task, built).certified


def test_a_proved_margin_holds_at_both_ends_and_an_inflated_one_is_not_proved(planned):
    """Cross-check against the nominal checker: a margin m the certificate proves means that the
    commands θ ± m certify on their own; a margin stated wider than the commands that certify is
    not proved, and the strategy stays certified for its nominal cone."""
    task, space, result = planned("lmt-fig11-two-motions")
    base = result.strategy.to_dict()
    li, ri = 0, 0
    pol = result.strategy.levels[li].policy[ri]
    proved = {(m.level, m.region): m for m in result.certificate.margins}
    mine = proved[(level_number(result.strategy.levels[li], li, len(result.strategy.levels)), ri)]
    assert mine.verdict is Verdict.PROVED and mine.margin == pol.margin > 0
    for sign in (-1.0, 1.0):
        assert _certified_at(task, space, base, li, ri, sign * pol.margin * 0.999)
    # Inflate the margin past a turn that no longer certifies.
    past = abs(_past_margin(base["levels"][li]["policy"][ri], 10 * DEG))
    sign = math.copysign(1.0, _past_margin(base["levels"][li]["policy"][ri], 10 * DEG))
    assert not _certified_at(task, space, base, li, ri, sign * past)
    m = copy.deepcopy(base)
    m["levels"][li]["policy"][ri]["margin"] = past
    cert = check(task, m)
    assert cert.certified, _unproved(cert)
    entry = [x for x in cert.margins if (x.level, x.region) == (mine.level, ri)]
    assert entry and entry[0].verdict is Verdict.UNKNOWN and "not proved" in entry[0].detail
    # The other regions keep their proved margins.
    assert all(x.verdict is Verdict.PROVED for x in cert.margins if (x.level, x.region) != (mine.level, ri))


def test_a_margin_too_wide_for_any_cone_is_not_proved_and_does_not_crash(planned):
    task, _, result = planned("lmt-fig11-two-motions")
    m = result.strategy.to_dict()
    m["levels"][0]["policy"][0]["margin"] = math.pi  # ε_v + m is wider than a half-plane
    cert = check(task, m)
    assert cert.certified, _unproved(cert)
    top = level_number(result.strategy.levels[0], 0, len(result.strategy.levels))
    entry = [x for x in cert.margins if (x.level, x.region) == (top, 0)]
    assert entry and entry[0].verdict is Verdict.UNKNOWN
    # A region without a margin states none, and none is recorded.
    m["levels"][0]["policy"][0]["margin"] = 0.0
    assert all((x.level, x.region) != (top, 0) for x in check(task, m).margins)


def test_a_hand_written_strategy_gets_a_witness_for_its_stated_margin(planned):
    """The untrusted builder makes the witness for the widened cone, so a hand-written
    strategy's stated margin is proved when it holds."""
    task, space, result = planned("lmt-fig11-two-motions")
    m = _strip(result.strategy.to_dict())
    built, failed = attach_witnesses(task, m, space)
    assert failed == 0
    cert = check(task, built)
    assert cert.certified and cert.margins and all(x.verdict is Verdict.PROVED for x in cert.margins)


def test_a_widened_witness_that_fails_falls_back_to_the_nominal_one(monkeypatch):
    """When the witness for the cone widened by a region's margin does not hold, certification
    rebuilds that region's witness for the nominal cone and checks again: the strategy is
    certified as before, and its margin is reported as not proved."""
    from finemotion.core import pipeline, witness

    task = load_example("chamfered-peg")
    space = build_free_space(task)
    plain = synthesize(task, space=space, certify=False)
    assert plain.status == Status.EXACT_SOLUTION
    stripped = model.Strategy.coerce(_strip(plain.strategy.to_dict()))
    assert any(p.margin > 0 for lv in stripped.levels for p in lv.policy)
    monkeypatch.setattr(witness.RegionWitnesses, "build_for_margin", lambda self, li, ri: model.Witness(()))
    done = pipeline.certify_strategy(task, stripped, space=space, complete_evidence=True)
    assert done.certificate.certified, _unproved(done.certificate)
    assert done.certificate.margins and all(m.verdict is Verdict.UNKNOWN for m in done.certificate.margins)
    assert all(
        p.witness is not None and p.witness.pieces for lv in done.strategy.levels for p in lv.policy if not p.done
    )


# ---------------------------------------------------------------------------
# Worst-case execution times the checker proves (Certificate.execution, docs/checker.md §1)
# * Where a bound is PROVED no closed-loop run takes longer: every reference
#   strategy's proved bound from the top level is checked against the slowest
#   of many runs with the sensing error at its bound, adversarial and mixed.
# * Where the part may creep (stick and slide slowly by turns) the model admits
#   no bound, and the certificate says so with the place, instead of a number.
# * A declared time constant (a part with mass) gets no bound.
# * The same task in another length unit gets the same times.
# ---------------------------------------------------------------------------

#: Closed-loop runs per sensing mode.
BOUND_RUNS = 60


@pytest.mark.parametrize("name", ["chamfered-peg", "lmt-fig10-biased-search", "lmt-fig11-two-motions", "sliding-goal"])
def test_no_run_takes_longer_than_a_proved_bound(planned, name):
    task, space, result = planned(name)
    cert = result.certificate
    assert cert.certified and len(cert.execution) == len(result.strategy.levels)
    top = cert.execution[0]
    if top.verdict is not Verdict.PROVED:
        # The only reason these tasks have: a place where the part may creep (the test below).
        assert "creep" in top.detail and top.to_goal_seconds == 0, top.detail
        return
    assert top.to_goal_seconds >= top.seconds > 0
    # The strategy states the proved bound itself, backed.
    stated = result.strategy.levels[0]
    assert (stated.worst_case_seconds, stated.worst_case_to_goal_seconds) == (top.seconds, top.to_goal_seconds)
    assert top.stated is Verdict.PROVED
    for sensing in ("at-bound", "adversarial", "mixed"):
        rep = simulate_strategy(task, result.strategy, Executor, BOUND_RUNS, seed=7, space=space, sensing=sensing)
        assert rep.successes == rep.runs == BOUND_RUNS
        assert rep.max_time <= top.to_goal_seconds, (sensing, rep.max_time, top.to_goal_seconds)


def test_a_place_where_the_part_may_creep_gets_no_bound(planned):
    """fig17's level 2 ends one region's motion at the hole's edge, where a push may stick or slide
    slowly: under a time-varying error the part can creep there without the stop rule firing."""
    task, _, result = planned("lmt-fig17-sensing")
    by_level = {e.level: e for e in result.certificate.execution}
    top = by_level[max(by_level)]
    assert top.verdict is Verdict.UNKNOWN and "creep" in top.detail and top.seconds == 0
    # The level below is bounded on its own.
    low = by_level[min(by_level)]
    assert low.verdict is Verdict.PROVED and low.seconds > 0


@pytest.mark.parametrize("name", ["sliding-goal", "lmt-fig17-sensing"])
def test_the_stated_times_are_the_certificate_a_fresh_check_gives(planned, name):
    """The planner writes each proved bound into its level after the check and derives the
    certificate (pipeline.state_execution_bounds); checking the strategy it returns from scratch
    must give that certificate: the same hash, obligations, margins and times, stated verdicts
    included.  fig17's top level has no bound (it may creep) and so states none."""
    task, space, result = planned(name)
    cert = result.certificate
    by_level = {e.level: e for e in cert.execution}
    n = len(result.strategy.levels)
    for li, lv in enumerate(result.strategy.levels):
        e = by_level[level_number(lv, li, n)]
        if e.verdict is Verdict.PROVED:
            assert (lv.worst_case_seconds, lv.worst_case_to_goal_seconds) == (e.seconds, e.to_goal_seconds) != (0, 0)
            assert e.stated is Verdict.PROVED and "backed" in e.detail
        else:
            assert lv.worst_case_seconds == lv.worst_case_to_goal_seconds == 0 and e.stated is Verdict.UNSPECIFIED
    fresh = check(task, result.strategy)
    assert fresh.certified and fresh.strategy_hash == cert.strategy_hash
    assert fresh.execution == cert.execution
    assert [(o.kind, o.level, o.region, o.verdict) for o in fresh.obligations] == [
        (o.kind, o.level, o.region, o.verdict) for o in cert.obligations
    ]
    assert [(m.level, m.region, m.verdict) for m in fresh.margins] == [
        (m.level, m.region, m.verdict) for m in cert.margins
    ]


def test_a_stated_time_the_proof_does_not_reach_is_not_backed(planned):
    """Stated times are claims, never trusted: one shorter than the checker's bound, or one on a
    level with no bound (fig17's top level, where the part may creep), is UNKNOWN with the reason.
    It does not decide certification, which is about reaching the goal."""
    task, _, result = planned("lmt-fig17-sensing")
    m = result.strategy.to_dict()
    low = next(i for i, lv in enumerate(m["levels"]) if lv.get("worstCaseSeconds"))
    top = next(i for i, lv in enumerate(m["levels"]) if not lv.get("worstCaseSeconds"))
    m["levels"][low]["worstCaseToGoalSeconds"] *= 0.5
    m["levels"][top]["worstCaseSeconds"] = 30.0
    cert = check(task, m)
    assert cert.certified
    n = len(m["levels"])
    by_index = {li: e for li, e in enumerate(cert.execution)}
    assert by_index[low].stated is Verdict.UNKNOWN and "proved only" in by_index[low].detail
    assert by_index[top].stated is Verdict.UNKNOWN and "no bound proved" in by_index[top].detail
    assert by_index[low].stated_to_goal_seconds == m["levels"][low]["worstCaseToGoalSeconds"]
    assert len(by_index) == n
    from finemotion.cli.strategies import coverage_lines

    text = "\n".join(coverage_lines(cert))
    assert "backed by these bounds: 0 of 2 levels" in text and "not backed" in text


@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf")])
def test_a_stated_time_must_be_a_number_of_seconds(planned, value):
    task, _, result = planned("sliding-goal")
    m = result.strategy.to_dict()
    m["levels"][0]["worstCaseSeconds"] = value
    cert = check(task, m)
    assert not cert.certified
    assert any("levels[0].worstCaseSeconds" in o.detail for o in cert.obligations), [o.detail for o in cert.obligations]


def test_a_part_with_mass_gets_no_bound_and_the_length_unit_does_not_matter(planned):
    task, _, result = planned("chamfered-peg")
    heavy = dataclasses.replace(task, options=dataclasses.replace(task.options, time_constant=0.01))
    cert = check(heavy, result.strategy)
    if cert.certified:
        assert all(e.verdict is Verdict.UNKNOWN and "mass" in e.detail for e in cert.execution)
    # The same task and strategy in a unit 1024 times smaller: the same times.
    base = result.certificate.execution[0]
    assert base.verdict is Verdict.PROVED
    scaled = check(scale_task(task, 1024.0), scale_strategy(result.strategy, 1024.0))
    assert scaled.certified
    big = scaled.execution[0]
    assert big.verdict is Verdict.PROVED and big.nominal_speed == 1024 * base.nominal_speed
    assert big.seconds == pytest.approx(base.seconds, rel=1e-6)


def test_a_doubled_region_with_a_repeated_vertex_does_not_fake_totality(planned):
    """A regression found by review: the policy region replaced by two copies of a box that misses
    part of R ⊕ B(ε_c), one copy with a repeated vertex (which convex_ccw accepts).  The
    zero-length edge once passed as a separating axis, the copies' areas were added twice, and
    totality was PROVED: the executor then faulted on an observation outside both."""
    task, _, result = planned("sliding-goal")
    m = result.strategy.to_dict()
    pol = m["levels"][0]["policy"][0]
    xs = [p.get("x", 0.0) for a in pol["observation"] for p in a["exterior"]["points"]]
    ys = [p.get("y", 0.0) for a in pol["observation"] for p in a["exterior"]["points"]]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    x1 -= 0.15 * (x1 - x0)
    pts = [{"x": x0, "y": y0}, {"x": x1, "y": y0}, {"x": x1, "y": y1}, {"x": x0, "y": y1}]
    pol["observation"] = [{"exterior": {"points": pts}}, {"exterior": {"points": [pts[0]] + pts}}]
    cert = check(task, m)
    assert not cert.certified
    tot = [o for o in cert.obligations if o.kind is Kind.POLICY_TOTALITY]
    assert tot and tot[0].verdict is not Verdict.PROVED
