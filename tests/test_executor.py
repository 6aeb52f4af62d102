"""The robot-side executor refuses, at construction, what it does not implement."""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path

import pytest
from google.protobuf import json_format

from finemotion.cli import main as cli
from finemotion.executor import (
    DEFAULT_ACCELERATION_TIME,
    DecisionKind,
    Executor,
    Location,
    StrategyFault,
    UnsupportedStrategy,
    boundary_tolerance,
    check_supported,
)
from finemotion.model import ModelError, Strategy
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
    # TIME is implemented, but needs its duration.
    (PRED + ["kind"], "PREDICATE_KIND_TIME", "levels[1].policy[0].predicate.maxDuration"),
    (PRED + ["kind"], 4, "levels[1].policy[0].predicate.maxDuration"),
    (PRED + ["kind"], 9, "levels[1].policy[0].predicate.kind"),
    # POSITION is implemented, but needs its polygon and a positive ball radius.
    (PRED + ["kind"], "PREDICATE_KIND_POSITION", "levels[1].policy[0].predicate.goal.points"),
    (
        PRED,
        {"kind": "PREDICATE_KIND_POSITION", "goal": {"points": [{"x": 0}, {"x": 1}, {"y": 1}]}},
        "levels[1].policy[0].predicate.ballRadius",
    ),
    (
        PRED,
        {"kind": "PREDICATE_KIND_POSITION", "goal": {"points": [{"x": 0}, {"x": 1}, {"y": 1}]}, "ballRadius": "NaN"},
        "levels[1].policy[0].predicate.ballRadius",
    ),
    (["assumptions", "controlPeriod"], -0.01, "assumptions.controlPeriod"),
    (
        PRED,
        {"kind": "PREDICATE_KIND_VELOCITY", "velocityMin": 0.1, "velocityMax": -0.1},
        "levels[1].policy[0].predicate.velocityMax",
    ),
    (PRED + ["kind"], "PREDICATE_KIND_NONE", "levels[1].policy[0].predicate.kind"),
    (PRED + ["speedThreshold"], -0.05, "levels[1].policy[0].predicate.speedThreshold"),
    (PRED + ["speedThreshold"], 1.0, "levels[1].policy[0].predicate.speedThreshold"),
    (PRED + ["speedThreshold"], float("nan"), "levels[1].policy[0].predicate.speedThreshold"),
    (PRED + ["speedThreshold"], "NaN", "levels[1].policy[0].predicate.speedThreshold"),
    (PRED + ["speedThreshold"], "slow", "levels[1].policy[0].predicate.speedThreshold"),
    (PRED + ["settleTime"], -0.2, "levels[1].policy[0].predicate.settleTime"),
    (PRED + ["settleTime"], 1e-10, "levels[1].policy[0].predicate.settleTime"),
    (PRED + ["settleTime"], float("inf"), "levels[1].policy[0].predicate.settleTime"),
    (PRED + ["settleTime"], "Infinity", "levels[1].policy[0].predicate.settleTime"),
    (PRED + ["maxDuration"], 5.0, "levels[1].policy[0].predicate.maxDuration"),
    (PRED + ["maxDuration"], "-Infinity", "levels[1].policy[0].predicate.maxDuration"),
    (REGION + ["direction"], float("nan"), "levels[1].policy[0].direction"),
    (REGION + ["direction"], "Infinity", "levels[1].policy[0].direction"),
    (REGION + ["direction"], 1.0000000003082755e17, "levels[1].policy[0].direction"),
    (REGION + ["direction"], 10**400, "levels[1].policy[0].direction"),
    (REGION + ["done"], "yes", "levels[1].policy[0].done"),
    (OBS_X, float("nan"), "levels[1].policy[0].observation[0].exterior.points[0].x"),
    (OBS_X, "-Infinity", "levels[1].policy[0].observation[0].exterior.points[0].x"),
    (REGION + ["observation", 0, "exterior", "points"], [], "levels[1].policy[0].observation[0].exterior.points"),
    (["assumptions", "positionUncertainty"], -0.1, "assumptions.positionUncertainty"),
    (["assumptions", "positionUncertainty"], "NaN", "assumptions.positionUncertainty"),
    (["levels", 0, "level"], 1.5, "levels[0].level"),
    (["levels", 0, "level"], "two", "levels[0].level"),
    (["levels"], [], "levels"),
]


@pytest.mark.parametrize("path, value, field", REFUSED, ids=[f"{r[2]}={r[1]!r}"[:60] for r in REFUSED])
def test_refuses_at_construction_naming_the_field(path, value, field):
    for strategy in (_with(path, value), Strategy.from_dict(_with(path, value)) if _parses(path, value) else None):
        if strategy is None:
            continue
        with pytest.raises(UnsupportedStrategy) as info:
            Executor(strategy)
        assert isinstance(info.value, ValueError)
        assert info.value.field == field
        assert str(info.value).startswith(field + ":")
        with pytest.raises(UnsupportedStrategy, match=re.escape(field)):
            check_supported(strategy)


def _parses(path, value) -> bool:
    try:
        Strategy.from_dict(_with(path, value))
        return True
    except ModelError:
        return False


def test_refuses_what_is_not_a_strategy_naming_the_field():
    """The dict is read strictly as proto3 JSON: what is not a strategy is refused, naming the field."""
    cases = [
        (_with(REGION + ["directoin"], 1.0), "levels[1].policy[0].directoin", "unknown field"),
        (_with(["levels", 0, "policy"], {"direction": 1.0}), "levels[0].policy", "list"),
        ([FIG11], "strategy", "object"),
    ]
    for strategy, field, reason in cases:
        with pytest.raises(UnsupportedStrategy) as info:
            Executor(strategy)
        assert info.value.field == field and reason in info.value.reason, str(info.value)


def _motion_end(strategy, speeds, dt=0.05):
    """After how many steps the first motion ends, fed ``speeds`` (fractions of the nominal speed) in turn."""
    ex = Executor(strategy, nominal_speed=2.0)
    start = ex.strategy.levels[0].policy[0].observation[0].exterior.points[0].xy
    assert ex.start(start) is not None
    for n, v in enumerate(speeds):
        if ex.step(start, (2.0 * v, 0.0), dt).kind != DecisionKind.CONTINUE:
            return n
    return None


def test_zero_threshold_and_settle_time_mean_the_defaults():
    """proto3 cannot tell 0 from absent: a 0 threshold or settle time is the default (0.05, 0.2 s)."""

    def with_pred(**pred):
        s = copy.deepcopy(FIG11)
        for lv in s["levels"]:
            for p in lv["policy"]:
                if not p.get("done"):
                    p["predicate"] = pred
        return s

    speeds = [0.049] * 3 + [0.051] + [0.049] * 4 + [0.0] * 2  # low for 0.15 s, fast, low for 0.2 s
    assert _motion_end(with_pred(), speeds) == 7
    for pred in (
        {"speedThreshold": 0.0, "settleTime": 0.0},
        {"speedThreshold": 0, "settleTime": 0},
        {"kind": "PREDICATE_KIND_UNSPECIFIED"},
        {"kind": 0},
        {"kind": 1, "speedThreshold": "0.05"},
        {"speedThreshold": 0.05, "settleTime": 0.2},
    ):
        assert _motion_end(with_pred(**pred), speeds) == 7, pred
    # The numbers are read: another threshold or settle time decides otherwise.
    assert _motion_end(with_pred(speedThreshold=0.04), speeds) is None
    # 0.051 is low too: never armed by speed, so armed 0.1 s (the acceleration time) after the
    # command, then stopped 0.2 s later.
    assert _motion_end(with_pred(speedThreshold=0.06), speeds) == 5
    # Armed by time after 2 steps, reset by the 0.051, then 0.1 s low.
    assert _motion_end(with_pred(settleTime=0.1), speeds) == 5


def test_runs_what_it_implements():
    for f in sorted(CORPUS.glob("*.strategy.json")):
        Executor(json.loads(f.read_text()))
    # Absent format version, predicate kind, threshold and settle time: "1", STICK and the defaults.
    s = _with(["formatVersion"], None)
    for lv in s["levels"]:
        for p in lv["policy"]:
            p["predicate"] = {}
    Executor(s)
    Executor(_with(["levels", 0, "level"], "2"))  # an int32 may be a JSON string


def test_reads_the_typed_model_the_dict_and_the_message_alike():
    typed = Strategy.from_dict(FIG11)
    ex = Executor(typed)
    assert ex.strategy is typed
    assert Executor(FIG11).strategy == typed
    assert Executor(json_format.ParseDict(FIG11, strategy_pb2.Strategy())).strategy == typed
    check_supported(typed)
    assert boundary_tolerance(typed) == boundary_tolerance(FIG11) > 0


def test_a_dict_is_read_again_when_it_changes():
    """Dicts are read once per content (closed-loop runs share one); a change, even of type alone, is read anew."""
    s = copy.deepcopy(FIG11)
    first = Executor(s).strategy
    assert Executor(copy.deepcopy(FIG11)).strategy is first  # equal content: read once
    s["formatVersion"] = "99"
    with pytest.raises(UnsupportedStrategy, match="formatVersion"):
        Executor(s)
    s["formatVersion"] = "1"
    s["levels"][1]["policy"][0]["done"] = 0  # == False, but not a bool
    with pytest.raises(UnsupportedStrategy, match=re.escape("levels[1].policy[0].done")):
        Executor(s)
    s["levels"][1]["policy"][0]["done"] = False
    s["levels"][1]["policy"][0]["observation"] = tuple(s["levels"][1]["policy"][0]["observation"])
    with pytest.raises(UnsupportedStrategy, match=re.escape("levels[1].policy[0].observation")):
        Executor(s)


def test_the_level_and_region_are_public_and_locate_changes_nothing():
    ex = Executor(FIG11)
    assert (ex.level, ex.region, ex.region_index) == (2, None, None)
    top = ex.strategy.levels[0]
    inside = top.policy[0].observation[0].exterior.points[0].xy
    loc = ex.locate(inside)
    assert loc == Location(2, 0, 0, top.policy[0], False)
    assert (ex.level, ex.region, ex.region_index) == (2, None, None)  # locate() does not start
    assert ex.locate((1e6, 1e6)) is None
    d = ex.start(inside)
    assert ex.region is top.policy[0] and ex.region_index == 0 and ex.level == 2
    assert d == pytest.approx((math.cos(top.policy[0].direction), math.sin(top.policy[0].direction)))
    # The motion ends: the robot is in level 1's subgoal, where the executor looks next.
    lower = ex.strategy.levels[1]
    where = lower.policy[0].observation[0].exterior.points[0].xy
    assert ex.locate(inside) == loc  # during the motion, the current level is still the motion's
    dec = ex.step(where, (0.0, 0.0), 1.0)
    assert dec.kind == DecisionKind.COMMAND == "command" and dec.level == 1
    assert (ex.level, ex.region_index, ex.region) == (1, 0, lower.policy[0])
    assert ex.locate(where) == Location(1, 1, 0, lower.policy[0], False)
    dec = ex.step(where, (0.0, 0.0), 1.0)
    assert dec.kind is DecisionKind.DONE and f"{dec.kind}" == "done"
    assert (ex.level, ex.region, ex.region_index, ex.locate(where)) == (0, None, None, None)


def test_a_fault_leaves_no_active_region():
    ex = Executor(FIG11)
    with pytest.raises(StrategyFault):
        ex.start((1e6, 1e6))
    assert ex.region is None and ex.region_index is None
    assert ex.step((0.0, 0.0), (0.0, 0.0), 0.1).kind is DecisionKind.FAULT


def test_cli_simulate_refuses_with_exit_2(tmp_path, capsys):
    strategy = tmp_path / "s.json"
    strategy.write_text(json.dumps(_with(PRED + ["kind"], "PREDICATE_KIND_TIME")))
    code = cli.main(["simulate", str(ROOT / "examples" / "lmt-fig11-two-motions.json"), str(strategy), "--runs", "3"])
    err = capsys.readouterr().err
    assert code == cli.EXIT_INVALID
    assert "levels[1].policy[0].predicate.maxDuration" in err and "Traceback" not in err
    strategy.write_text(json.dumps(_with(["formatVersion"], "99")))
    assert (
        cli.main(["simulate", str(ROOT / "examples" / "lmt-fig11-two-motions.json"), str(strategy)]) == cli.EXIT_INVALID
    )
    assert "formatVersion" in capsys.readouterr().err


def test_closed_loop_simulation_raises_the_refusal():
    from finemotion.taskio import load_task
    from finemotion.core.closedloop import simulate_strategy

    _, task = load_task(ROOT / "examples" / "lmt-fig11-two-motions.json")
    with pytest.raises(UnsupportedStrategy, match="formatVersion"):
        simulate_strategy(task, _with(["formatVersion"], "99"), Executor, 2)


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
        assert any(p == field or p.startswith(field + ".") or p.startswith(field + "[") for p, _ in problems), (
            field,
            problems,
        )
    # Both read the strategy through finemotion.model, with proto3's reading
    # of zeros and UNSPECIFIED: nothing the executor refuses passes the checker.
    assert not accepted, accepted
    assert validate_strategy(task, FIG11) == []
    assert math.isfinite(FIG11["levels"][0]["policy"][0]["direction"])


# --- arming the stop rule ---------------------------------------------------------------

#: A part with mass: first-order lag reaching 5 % of the commanded speed after 5.6 ms.
TAU = 0.0056 / -math.log(0.95)


def _wall_strategy(settle: float, accel: float = 0.0) -> dict:
    """One motion straight down (−y) from the unit box onto the surface y = 0, STICK with ``settle``."""
    box = [{"x": -1.0, "y": -0.1}, {"x": 1.0, "y": -0.1}, {"x": 1.0, "y": 1.0}, {"x": -1.0, "y": 1.0}]
    s = {
        "levels": [
            {
                "level": 1,
                "policy": [
                    {
                        "observation": [{"exterior": {"points": box}}],
                        "direction": -math.pi / 2,
                        "predicate": {"kind": "PREDICATE_KIND_STICK", "speedThreshold": 0.05, "settleTime": settle},
                    }
                ],
            }
        ]
    }
    if accel:
        s["assumptions"] = {"accelerationTime": accel}
    return s


def _massive_run(ex: Executor, y0: float = 0.05, dt: float = 1e-4, t_end: float = 1.0):
    """Feed ``ex`` the observations of a part with time constant TAU commanded down from rest at
    height ``y0``, stopped by the surface y = 0; returns (time the executor ended the motion,
    time the part reached the surface)."""
    y, t, hit = y0, 0.0, None
    assert ex.start((0.0, y)) == pytest.approx((0.0, -1.0))
    while t < t_end:
        v = 0.0 if hit is not None else 1.0 - math.exp(-(t + dt) / TAU)
        y = max(0.0, y - v * dt)
        t += dt
        if hit is None and y == 0.0:
            hit, v = t, 0.0
        if ex.step((0.0, y), (0.0, -v), dt).kind != DecisionKind.CONTINUE:
            return t, hit
    return None, hit


def test_a_part_with_mass_is_not_stopped_at_the_start():
    """settleTime 2 ms, a part needing 5.6 ms to reach the threshold: without arming the rule
    fires at 2 ms (shown by an executor armed by time at once); armed, the motion ends only
    once the part has reached the surface and rested there for the settle time."""
    settle = 0.002
    # The speed is below the threshold for the whole first settle time ...
    assert 1 - math.exp(-settle / TAU) < 0.05
    end, hit = _massive_run(Executor(_wall_strategy(settle, accel=1e-9)))
    # ... so the unarmed rule stops the motion in mid-air,
    assert end == pytest.approx(settle, abs=2e-4) and (hit is None or end < hit)
    end, hit = _massive_run(Executor(_wall_strategy(settle)))
    assert hit is not None and end is not None
    assert end >= hit and end == pytest.approx(hit + settle, abs=2e-4)


def test_a_motion_that_sticks_at_once_stops_after_acceleration_and_settle_time():
    """Never faster than the threshold: armed by time, then ended after the settle time."""
    for accel, settle in ((0.0, 0.2), (0.05, 0.2), (0.3, 0.1)):
        ex = Executor(_wall_strategy(settle, accel))
        assert ex.acceleration_time == (accel or DEFAULT_ACCELERATION_TIME)
        ex.start((0.0, 0.0))
        dt, n = 0.01, 0
        while ex.step((0.0, 0.0), (0.0, 0.04), dt).kind == DecisionKind.CONTINUE:
            n += 1
            assert n < 1000
        assert (n + 1) * dt == pytest.approx(ex.acceleration_time + settle, abs=1e-9)


def test_arming_by_time_is_per_motion():
    """A new command restarts the acceleration time: the second motion is not armed by the first's."""
    s = _wall_strategy(0.1, accel=0.05)
    s["levels"].insert(0, copy.deepcopy(s["levels"][0]))
    s["levels"][0]["level"], s["levels"][1]["level"] = 2, 1
    ex = Executor(s)
    ex.start((0.0, 0.5))
    assert ex.step((0.0, 0.5), (0.0, -1.0), 0.01).kind == DecisionKind.CONTINUE  # armed by speed
    steps = [ex.step((0.0, 0.0), (0.0, 0.0), 0.01).kind for _ in range(10)]
    assert steps.index(DecisionKind.COMMAND) == 9  # 0.1 s low
    n = 0
    while ex.step((0.0, 0.0), (0.0, 0.0), 0.01).kind == DecisionKind.CONTINUE:
        n += 1
    assert (n + 1) * 0.01 == pytest.approx(0.05 + 0.1, abs=1e-9)


@pytest.mark.parametrize("value", [-0.1, -1e-300, "NaN", "Infinity"])
def test_refuses_a_bad_acceleration_time_naming_the_field(value):
    with pytest.raises(UnsupportedStrategy) as info:
        Executor(_wall_strategy(0.2, accel=value))
    assert info.value.field == "assumptions.accelerationTime"
