"""Adversarial inputs against VELOCITY termination (docs/DESIGN.md §3.8).

Each test states an attack on the VELOCITY predicate and what must happen:
the checker refuses it (naming the field or the obligation), the executor
refuses to run it, or, where the attack leaves a sound strategy, the
strategy holds under the motion the model allows.  Most start from the
planned ``sliding-goal`` strategy (one motion straight down, ending when the
observed vertical velocity is within 0.060001 of zero).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from finemotion import urscript
from finemotion.cli.main import main as cli
from finemotion.core import certify as cert
from finemotion.core.closedloop import simulate_strategy
from finemotion.core.geometry import build_free_space
from finemotion.core.witness import attach_witnesses
from finemotion.executor import DecisionKind, Executor
from finemotion.model import Strategy
from finemotion.taskmodel import parse_task_json
from tests.geometries import with_predicate

ROOT = Path(__file__).resolve().parent.parent
TASK_FILE = ROOT / "examples" / "sliding-goal.json"


@pytest.fixture(scope="module")
def sliding(planned):
    task, _, result = planned("sliding-goal")
    assert result.certified
    return task, result.strategy


def _accelerate(strategy, start, dt: float, accel: float, steps: int = 60):
    """Run the executor on a part that accelerates linearly from rest to the command's velocity over
    ``accel`` seconds in free flight (no wall within reach), observed exactly, stepped every ``dt``;
    the decision that ended the motion (or None) and the part's position then."""
    ex = Executor(strategy)
    d = ex.start(start)
    p, t = list(start), 0.0
    for _ in range(steps):
        t += dt
        lam = min(1.0, t / accel)
        v = (d[0] * lam, d[1] * lam)
        p = [p[0] + v[0] * dt, p[1] + v[1] * dt]
        dec = ex.step(tuple(p), v, dt)
        if dec.kind is not DecisionKind.CONTINUE:
            return dec, p
    return None, p


# -- the finding: arming by speed let the predicate fire during the acceleration ---------------


@pytest.mark.parametrize("dt", [0.0055, 0.003, 0.01])
def test_the_velocity_predicate_does_not_fire_while_the_part_accelerates_from_rest(sliding, dt):
    """A real part accelerates from rest over up to accelerationTime (0.1 s), its velocity growing
    from 0 toward the command's (§3.8): at 0.055 of the nominal speed straight down it reads as
    "vertical component within 0.06 of zero".  Armed by the speed reaching the stop threshold
    (0.05), the predicate fired there, at the start, 6 units above the goal, for the certified
    strategy.  It is armed by the acceleration time only, so it never sees the acceleration."""
    task, strategy = sliding
    for x in (-0.5, 0.0, 0.7):
        dec, p = _accelerate(strategy, (x, 6.5), dt, 0.1)
        assert dec is None, (dt, x, dec, p)  # still in free flight after 60 steps: no decision yet
        assert p[1] > 0.1


def test_the_wider_interval_the_checker_certifies_does_not_fire_during_the_acceleration(sliding):
    """±0.5 (a mutant the checker certifies, free flight being at least 0.955 downward) read the
    whole acceleration below half the nominal speed as sliding."""
    task, strategy = sliding
    wide = with_predicate(strategy, velocity_min=-0.5, velocity_max=0.5)
    assert cert.check(task, wide, timeout=30).certified
    dec, p = _accelerate(wide, (0.0, 6.5), 0.01, 0.1)
    assert dec is None and p[1] > 0.1, (dec, p)


def _accelerating_engine(task, space, dt, speed):
    """The built-in simulator, with every velocity the executor observes ramped up from rest over the
    acceleration time (0.1 s) after the command: a real part's start (§3.8); positions as simulated."""
    from finemotion.core.simulate import DamperWorld, simulate_motion

    world = DamperWorld(space)  # the task has no tolerances: one world for every run

    def motion(_world, p, angle, eps_v, hist, *, speed, dt, stop_speed_fraction, settle_time, stop_when):
        ramp = None
        if stop_when is not None:

            def ramp(t, pos, vel):
                k = min(1.0, t / 0.1)
                return stop_when(t, pos, (vel[0] * k, vel[1] * k))

        return simulate_motion(
            world,
            p,
            angle,
            eps_v,
            hist,
            speed=speed,
            dt=dt,
            stop_speed_fraction=stop_speed_fraction,
            settle_time=settle_time,
            stop_when=ramp,
        )

    return motion


def test_in_closed_loop_an_accelerating_part_ends_in_the_goal(sliding):
    """The same in closed loop, stepped every 5.5 ms with velocity errors at the bound: armed by
    speed, 4 of these 20 runs ended "done" 6 units above the goal; armed by time, none."""
    task, strategy = sliding
    report = simulate_strategy(
        task, strategy, Executor, 20, seed=1, sensing="at-bound", dt=0.0055, engine=_accelerating_engine
    )
    assert report.successes == report.runs == 20, [f.reason for f in report.failures]


def test_armed_by_time_the_predicate_still_fires_at_rest_and_on_the_floor(sliding):
    """The fix keeps what the proof relies on: armed once the acceleration time has passed, the
    predicate fires on a part sliding along the floor (and on a part at rest) at the next step."""
    _, strategy = sliding
    ex = Executor(strategy)
    for v in ((0.7, 0.0), (-0.3, 0.059), (0.0, 0.0)):
        ex = Executor(strategy)
        ex.start((0.0, 6.5))
        kinds = [ex.step((0.0, 0.0), v, 0.01).kind for _ in range(11)]
        assert kinds[:9] == [DecisionKind.CONTINUE] * 9 and kinds[9] is DecisionKind.DONE, v


# -- the finding: the URScript export dropped the VELOCITY guard -----------------------------


def test_the_urscript_export_refuses_a_velocity_strategy_naming_the_predicate(sliding, tmp_path, capsys):
    """The export ran a VELOCITY motion on the stick guard alone: on sliding-goal's floor, where a
    push may slide either way and never stick, the program would not end the motion in the goal.
    It refuses such a strategy, naming the predicate's kind (exit 2 from the CLI, no program)."""
    _, strategy = sliding
    with pytest.raises(urscript.ExportError) as e:
        urscript.build_program(strategy, urscript.URScriptOptions(unit_m=0.001))
    assert e.value.field == "strategy.levels[0].policy[0].predicate.kind"
    path = tmp_path / "s.json"
    path.write_text(json.dumps(strategy.to_dict()))
    out = tmp_path / "p.script"
    code = cli(["--quiet", "export", str(path), "--urscript", "--unit-m", "0.001", "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "predicate.kind" in err and "VELOCITY" in err and "Traceback" not in err
    assert not out.exists()


# -- attacks the checker refuses ----------------------------------------------------------------


def _json(strategy: Strategy) -> dict:
    return json.loads(json.dumps(strategy.to_dict()))


def _task(**goal_x):
    d = json.loads(TASK_FILE.read_text())
    a = goal_x.get("half_width")
    if a is not None:
        d["goal"]["points"] = [{"x": -a, "y": -0.5}, {"x": a, "y": -0.5}, {"x": a, "y": 0.1}, {"x": -a, "y": 0.1}]
    return parse_task_json(json.dumps(d))[1]


def _nominal(task, strategy) -> Strategy:
    """``strategy`` with its witnesses built for the nominal cone.  The planner builds them for
    the cone widened by each region's margin; checked against a goal other than the one it was
    planned for, such a witness also covers places only the wider cone reaches, and may be
    refused there first (the planner then rebuilds it for the nominal cone)."""
    m = _json(strategy)
    for pol in m["levels"][0]["policy"]:
        pol.pop("witness", None)
        pol.pop("margin", None)
    nominal, failed = attach_witnesses(task, Strategy.coerce(m), build_free_space(task))
    assert failed == 0
    return nominal


def _refusals(task, strategy) -> list:
    r = cert.check(task, strategy, timeout=30)
    assert not r.certified
    return [(o.kind.value, o.verdict.value, o.detail) for o in r.obligations if o.verdict.value != "VERDICT_PROVED"]


def _absorbing_area(m: dict) -> None:
    for w in m["levels"][0]["policy"][0]["witness"]["pieces"]:
        if len(w["points"]) > 2:
            w["absorbing"] = True
            return
    raise AssertionError("no area piece")


def _on_the_first_of_two_motions(m: dict) -> None:
    first = copy.deepcopy(m["levels"][0])
    first["level"] = 2
    m["levels"][0]["level"] = 1
    m["levels"].insert(0, first)


def _predicate(**change):
    return lambda m: m["levels"][0]["policy"][0]["predicate"].update(change)


@pytest.mark.parametrize(
    "name, mutate, kind, words",
    [
        # The x component: free flight within 0.3 rad of straight down has |v_x| <= 0.296.
        (
            "horizontal axis",
            _predicate(velocityAxis=0.0, velocityMin=-1.5, velocityMax=1.5),
            "PRE_IMAGE",
            "may fire on area piece",
        ),
        # Reaching down to -4 takes in free flight's -1 .. -0.955.
        ("interval down to free flight", _predicate(velocityMin=-4.0), "PRE_IMAGE", "may fire on area piece"),
        # Excluding the floor's zero (within the sensing error): the floor does not absorb.
        (
            "interval off zero",
            _predicate(velocityMin=0.0, velocityMax=0.2),
            "PRE_IMAGE",
            "some velocity along it may not satisfy the predicate",
        ),
        ("absorbing area", _absorbing_area, "PRE_IMAGE", "absorbs on wall intervals only"),
        # Accepted before the last motion, but proved into R^1 (the start pieces here), not the goal.
        ("on a non-last motion", _on_the_first_of_two_motions, "PRE_IMAGE", "outside the subgoal it must end in"),
    ],
)
def test_strategy_attacks_are_refused(sliding, name, mutate, kind, words):
    task, strategy = sliding
    m = _json(strategy)
    mutate(m)
    problems = _refusals(task, Strategy.coerce(m))
    assert any(k == f"OBLIGATION_KIND_{kind}" and v != "VERDICT_PROVED" and words in d for k, v, d in problems), (
        name,
        problems,
    )


@pytest.mark.parametrize(
    "half_width, words",
    [
        # The outermost absorbing interval ends at x = -3.166; grown by the travel before the predicate
        # fires (0.11) it leaves a goal that ends at -3.2, mid-floor.
        (3.2, "the travel before the velocity predicate fires may leave the goal"),
        # The part lands beyond the goal's end, on the floor, where it may stick.
        (1.6, "may stop outside the subgoal it must end in"),
    ],
)
def test_a_goal_ending_mid_floor_is_refused(sliding, half_width, words):
    problems = _refusals(_task(half_width=half_width), _nominal(*sliding))
    assert any(k == "OBLIGATION_KIND_PRE_IMAGE" and words in d for k, _, d in problems), problems


def test_a_goal_ending_just_beyond_the_travel_is_certified_and_succeeds(sliding):
    """The same goal ending at x = ±3.3, just beyond the absorbing intervals grown by 0.11:
    certified, and the part stops in it in every closed-loop run (adversarial sensing)."""
    strategy = _nominal(*sliding)
    task = _task(half_width=3.3)
    assert cert.check(task, strategy, timeout=30).certified
    report = simulate_strategy(task, strategy, Executor, 20, seed=4, sensing="adversarial")
    assert report.successes == report.runs == 20, [f.reason for f in report.failures]


@pytest.mark.parametrize(
    "change, field, words",
    [
        ({"velocityAxis": "NaN"}, "velocityAxis", "must be a finite number"),
        ({"velocityMin": "-Infinity"}, "velocityMin", "must be a finite number"),
        ({"velocityMax": 1e308}, "velocityMax", "lies beyond"),
        ({"velocityAxis": 1e300}, "velocityAxis", "lies beyond"),
        ({"velocityMin": 0.1, "velocityMax": -0.1}, "velocityMax", "must not be below velocityMin"),
        ({"ballRadius": 0.6}, "goal", "no polygon or ball radius"),
        ({"velocityAxis": "abc"}, "velocityAxis", "must be a number"),
    ],
)
def test_hostile_velocity_numbers_give_a_clear_error_from_verify(sliding, tmp_path, capsys, change, field, words):
    """``finemotion verify`` exits non-zero with a message naming the field, never a traceback."""
    _, strategy = sliding
    m = _json(strategy)
    m["levels"][0]["policy"][0]["predicate"].update(change)
    path = tmp_path / "s.json"
    path.write_text(json.dumps(m))
    code = cli(["verify", str(TASK_FILE), str(path)])
    out = capsys.readouterr()
    text = out.out + out.err
    assert code != 0 and "Traceback" not in text
    assert f"levels[0].policy[0].predicate.{field}" in text and words in text, text
