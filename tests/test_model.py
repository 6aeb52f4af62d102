"""The typed model (finemotion.model) against the proto API it mirrors.

* every model class has exactly its message's fields, kinds and enum values;
* reading then writing a strategy gives what protobuf's own
  ``MessageToDict(ParseDict(...))`` gives (the corpus and hypothesis-built dicts);
* hostile dicts are refused by both, the model naming the field.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from google.protobuf import json_format
from google.protobuf.descriptor import FieldDescriptor
from hypothesis import given, settings
from hypothesis import strategies as st

from finemotion import model
from finemotion.v1 import certificate_pb2, planner_pb2, strategy_pb2, task_pb2

CORPUS = Path(__file__).parent / "corpus"

PAIRS = [
    (model.Vec2, task_pb2.Vec2),
    (model.Polygon, task_pb2.Polygon),
    (model.ExactPoint, strategy_pb2.ExactPoint),
    (model.Segment, strategy_pb2.Segment),
    (model.Area, strategy_pb2.Area),
    (model.Region, strategy_pb2.Region),
    (model.TerminationPredicate, strategy_pb2.TerminationPredicate),
    (model.SafeInterval, strategy_pb2.SafeInterval),
    (model.WitnessPiece, strategy_pb2.WitnessPiece),
    (model.Witness, strategy_pb2.Witness),
    (model.PolicyRegion, strategy_pb2.PolicyRegion),
    (model.Level, strategy_pb2.Level),
    (model.ModelAssumptions, strategy_pb2.ModelAssumptions),
    (model.Strategy, strategy_pb2.Strategy),
    (model.Counterexample, certificate_pb2.Counterexample),
    (model.Obligation, certificate_pb2.Obligation),
    (model.FrictionRange, certificate_pb2.FrictionRange),
    (model.CertifiedTolerances, certificate_pb2.CertifiedTolerances),
    (model.LevelRobustness, certificate_pb2.LevelRobustness),
    (model.RegionMargin, certificate_pb2.RegionMargin),
    (model.LevelTime, certificate_pb2.LevelTime),
    (model.Certificate, certificate_pb2.Certificate),
    (model.PlanProgress, planner_pb2.SynthesisProgress),
    (model.PlanResult, planner_pb2.SynthesisResult),
    (model.SimulatedFailure, planner_pb2.SimulatedFailure),
    (model.SimulationReport, planner_pb2.SimulateStrategyResponse),
    (model.PreimageResult, planner_pb2.ComputePreimageResponse),
    (model.ToleranceRange, planner_pb2.ToleranceRange),
    (model.ToleranceProbe, planner_pb2.ToleranceProbe),
    (model.ToleranceDesignResult, planner_pb2.ToleranceDesignResult),
]
ENUMS = [
    (model.PredicateKind, strategy_pb2.PredicateKind),
    (model.ObligationKind, certificate_pb2.ObligationKind),
    (model.Verdict, certificate_pb2.Verdict),
    (model.Method, certificate_pb2.Method),
    (model.Claim, certificate_pb2.Claim),
    (model.PlanStatus, planner_pb2.SynthesisStatus),
    (model.ToleranceParameter, planner_pb2.ToleranceParameter),
    (model.ToleranceSearch, planner_pb2.ToleranceSearch),
    (model.ProbeOutcome, planner_pb2.ProbeOutcome),
]
SCALAR = {
    FieldDescriptor.TYPE_DOUBLE: "double",
    FieldDescriptor.TYPE_INT32: "int32",
    FieldDescriptor.TYPE_BOOL: "bool",
    FieldDescriptor.TYPE_STRING: "string",
}
BY_PROTO = {pb.DESCRIPTOR.full_name: cls for cls, pb in PAIRS}
ENUM_BY_PROTO = {pb.DESCRIPTOR.full_name: cls for cls, pb in ENUMS}


def _kind(fd):
    if fd.message_type is not None and fd.message_type.GetOptions().map_entry:
        return ("map", _kind(fd.message_type.fields_by_name["value"])[1])
    if fd.type == FieldDescriptor.TYPE_MESSAGE:
        return ("message", BY_PROTO.get(fd.message_type.full_name))
    if fd.type == FieldDescriptor.TYPE_ENUM:
        return ("enum", ENUM_BY_PROTO.get(fd.enum_type.full_name))
    return ("scalar", SCALAR.get(fd.type))


@pytest.mark.parametrize("cls,pb", PAIRS, ids=[c.__name__ for c, _ in PAIRS])
def test_model_mirrors_the_message(cls, pb):
    specs = model._spec(cls)[0]
    assert [s.name for s in specs] == [f.name for f in pb.DESCRIPTOR.fields]
    for s, fd in zip(specs, pb.DESCRIPTOR.fields):
        kind = _kind(fd)
        if kind[0] == "map":
            assert s.map_of == kind[1], s.name
            continue
        assert kind[1] is not None, f"{fd.full_name} has no model counterpart"
        assert s.kind == kind[1], s.name
        repeated = fd.is_repeated if hasattr(fd, "is_repeated") else fd.label == FieldDescriptor.LABEL_REPEATED
        assert s.repeated == repeated, s.name
        assert s.json == fd.json_name, s.name


@pytest.mark.parametrize("cls,pb", ENUMS, ids=[c.__name__ for c, _ in ENUMS])
def test_enum_mirrors_the_proto_enum(cls, pb):
    assert [(m.value, m.number) for m in cls] == [(v.name, v.number) for v in pb.DESCRIPTOR.values]
    assert cls.default().number == 0


def _canonical(d: dict, pb=strategy_pb2.Strategy) -> dict:
    return json_format.MessageToDict(json_format.ParseDict(d, pb()))


@pytest.mark.parametrize("path", sorted(CORPUS.glob("*.strategy.json")), ids=lambda p: p.name)
def test_corpus_strategies_round_trip_as_protobuf_does(path):
    d = json.loads(path.read_text())
    s = model.Strategy.from_dict(d)
    assert s.to_dict() == _canonical(d)
    assert model.Strategy.from_dict(s.to_dict()) == s
    assert s.levels and s.levels[0].policy, "the corpus strategy should not be empty"


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
vec = st.fixed_dictionaries({}, optional={"x": finite, "y": finite})
exact = st.fixed_dictionaries({}, optional={"x": st.text(max_size=5), "y": st.text(max_size=5)})
poly = st.fixed_dictionaries({}, optional={"points": st.lists(vec, max_size=4)})
area = st.fixed_dictionaries({}, optional={"exterior": poly, "holes": st.lists(poly, max_size=2)})
region = st.fixed_dictionaries(
    {},
    optional={
        "intervals": st.lists(st.fixed_dictionaries({}, optional={"a": vec, "b": vec, "exactA": exact}), max_size=2),
        "corners": st.lists(vec, max_size=2),
        "areas": st.lists(area, max_size=2),
        "exactCorners": st.lists(exact, max_size=2),
    },
)
predicate = st.fixed_dictionaries(
    {},
    optional={
        "kind": st.sampled_from([m.value for m in model.PredicateKind] + [0, 1, 2]),
        "speedThreshold": finite | st.sampled_from(["NaN", "Infinity", "-Infinity", "1e3"]),
        "settleTime": finite,
        "goal": poly,
        "maxDuration": finite,
    },
)
policy = st.fixed_dictionaries(
    {},
    optional={
        "observation": st.lists(area, max_size=2),
        "done": st.booleans(),
        "direction": finite,
        "safeInterval": st.fixed_dictionaries({}, optional={"lo": finite, "hi": finite}),
        "margin": finite,
        "predicate": predicate,
        "consistent_cells": st.lists(st.integers(-(2**31), 2**31 - 1), max_size=3),
        "witness": st.fixed_dictionaries(
            {},
            optional={
                "pieces": st.lists(
                    st.fixed_dictionaries(
                        {}, optional={"rank": st.integers(0, 100), "points": st.lists(exact, max_size=3)}
                    ),
                    max_size=2,
                )
            },
        ),
    },
)
strategy = st.fixed_dictionaries(
    {},
    optional={
        "formatVersion": st.text(max_size=3),
        "task_hash": st.text(max_size=8),
        "taskName": st.text(max_size=8),
        "assumptions": st.fixed_dictionaries(
            {},
            optional={
                "positionUncertainty": finite,
                "timeVaryingError": st.booleans(),
                "ballSides": st.integers(0, 64),
            },
        ),
        "levels": st.lists(
            st.fixed_dictionaries(
                {},
                optional={
                    "level": st.integers(-5, 5),
                    "subgoal": region,
                    "policy": st.lists(policy, max_size=2),
                    "cells": st.lists(region, max_size=2),
                },
            ),
            max_size=2,
        ),
        "goal": region,
    },
)


def _same(a, b) -> bool:
    """Equal dicts where NaN equals NaN."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


@settings(max_examples=150, deadline=None)
@given(strategy)
def test_any_strategy_round_trips_as_protobuf_does(d):
    assert _same(model.Strategy.from_dict(d).to_dict(), _canonical(d))


HOSTILE = [
    ({"levels": {"level": 1}}, "strategy.levels", "must be a list"),
    ({"levels": [{"policy": [{"direction": "east"}]}]}, "strategy.levels[0].policy[0].direction", "number"),
    ({"levels": [{"policy": [{"direction": True}]}]}, "strategy.levels[0].policy[0].direction", "number"),
    ({"levels": [{"level": 2**31}]}, "strategy.levels[0].level", "32-bit"),
    ({"levels": [{"level": 1.5}]}, "strategy.levels[0].level", "integer"),
    (
        {"levels": [{"policy": [{"predicate": {"kind": "PREDICATE_KIND_MAGIC"}}]}]},
        "strategy.levels[0].policy[0].predicate.kind",
        "unknown PredicateKind",
    ),
    (
        {"levels": [{"policy": [{"predicate": {"kind": 9}}]}]},
        "strategy.levels[0].policy[0].predicate.kind",
        "unknown PredicateKind number",
    ),
    ({"levels": [{"policy": [{"done": "yes"}]}]}, "strategy.levels[0].policy[0].done", "true or false"),
    ({"taskHash": 5}, "strategy.taskHash", "string"),
    ({"levels": [{"polcy": []}]}, "strategy.levels[0].polcy", "unknown field"),
    ({"taskHash": "a", "task_hash": "b"}, "strategy.task_hash", "given twice"),
    ({"goal": {"corners": [{"x": 10**400}]}}, "strategy.goal.corners[0].x", "range of a double"),
    (
        {"levels": [{"policy": [{"witness": {"pieces": [{"points": [{"x": 1}]}]}}]}]},
        "strategy.levels[0].policy[0].witness.pieces[0].points[0].x",
        "string",
    ),
]


@pytest.mark.parametrize("d,path,reason", HOSTILE, ids=[h[1] + ":" + h[2] for h in HOSTILE])
def test_hostile_strategy_is_refused_naming_the_field(d, path, reason):
    with pytest.raises(model.ModelError) as err:
        model.Strategy.from_dict(d)
    assert err.value.field == path
    assert reason in err.value.reason
    # Stricter than protobuf only where protobuf would accept a bool as a
    # number, an enum number it does not know, a key twice or an overflow.
    lenient = ("given twice", "range of a double", "unknown PredicateKind number")
    if not any(x in reason for x in lenient) and "True" not in repr(d):
        with pytest.raises(json_format.ParseError):  # protobuf refuses it as well
            json_format.ParseDict(d, strategy_pb2.Strategy())


def test_enums_print_as_names_and_carry_numbers():
    r = model.PlanResult.from_dict({"status": "SYNTHESIS_STATUS_INFEASIBLE", "infeasibleMotions": [1, 2]})
    assert r.status is model.PlanStatus.INFEASIBLE and r.status.name == "INFEASIBLE"
    assert r.status.number == planner_pb2.SYNTHESIS_STATUS_INFEASIBLE
    assert model.PlanResult.from_dict({"status": 2}).status is model.PlanStatus.INFEASIBLE
    assert r.infeasible_motions == (1, 2) and r.strategy is None


def test_non_finite_doubles_parse_and_write_as_protobuf_does():
    d = {"direction": "NaN", "margin": "-Infinity"}
    p = model.PolicyRegion.from_dict(d)
    assert math.isnan(p.direction) and p.margin == -math.inf
    assert p.to_dict() == _canonical(d, strategy_pb2.PolicyRegion)


def test_certificate_not_proved_lists_exactly_the_others():
    c = model.Certificate.from_dict(
        {
            "obligations": [
                {"kind": "OBLIGATION_KIND_COVERAGE", "verdict": "VERDICT_PROVED"},
                {"kind": "OBLIGATION_KIND_PRE_IMAGE", "verdict": "VERDICT_UNKNOWN", "region": 3},
            ]
        }
    )
    assert [o.region for o in c.not_proved()] == [3]
    assert c.not_proved()[0].kind is model.ObligationKind.PRE_IMAGE


def test_coerce_takes_the_model_or_its_dict_and_nothing_else():
    s = model.Strategy.from_dict({"taskName": "t"})
    assert model.Strategy.coerce(s) is s
    assert model.Strategy.coerce({"taskName": "t"}) == s
    with pytest.raises(model.ModelError) as err:
        model.Strategy.coerce([1, 2])
    assert err.value.field == "strategy"
