"""Tests of multi-motion strategy synthesis (finemotion.core.synthesis).

* The acceptance table on the reference tasks of ``examples/``: number of
  motions, which motion counts were proved infeasible, and the qualitative
  shape of the commands (which way the biased search goes, which side the
  sensed second motion slides to).
* The form of every returned strategy: valid proto3 JSON of
  ``finemotion.v1.Strategy``, levels highest first, every command inside its
  safe interval, its margin a positive lower bound on the angular distance to
  a breaking direction.
* Closed loop: every reference strategy executed 2,000 times through
  ``finemotion.executor.Executor`` on the independent damper simulator.
* Termination: time limit, cancellation (also inside Z3), progress reports,
  one fresh Z3 context per solve and thread safety.
* Soundness (hypothesis): a certified strategy for a random small staircase or
  comb never fails in closed loop.

Planning alone takes about 0.5–3 s per reference task, so the plans used only
for their shape are made with ``certify=False`` and cached per module.
"""

from __future__ import annotations

import functools
import json
import math
import os
import threading
import time
from dataclasses import replace

import pytest
from google.protobuf import json_format
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon
from shapely.ops import unary_union

from finemotion import model
from finemotion.executor import Executor
from finemotion.model import PlanStatus as Status
from finemotion.v1 import strategy_pb2
from finemotion.core import synthesis as syn
from finemotion.core.closedloop import simulate_strategy
from finemotion.core.synthesis import Progress, synthesize
from finemotion.core.task import Options
from finemotion.core.termination import Termination
from tests import geometries as geo

FEASIBLE = (
    "lmt-fig10-biased-search",
    "lmt-fig11-two-motions",
    "lmt-fig17-sensing",
    "lmt-fig15-history",
    "chamfered-peg",
)
#: Closed-loop runs per reference strategy; ``FINEMOTION_CLOSED_LOOP_RUNS=2000``
#: gives the figure the design document quotes (300 keep the suite within CI's time).
CLOSED_LOOP_RUNS = int(os.environ.get("FINEMOTION_CLOSED_LOOP_RUNS", "300"))
ANGLE_TOL = 1e-9


@functools.lru_cache(maxsize=None)
def task_of(name: str):
    return geo.load_example(name)


@functools.lru_cache(maxsize=None)
def plan(name: str):
    """The uncertified plan of a reference task (deterministic, cached)."""
    return synthesize(task_of(name), certify=False)


def commands(level: model.Level):
    """The policy regions of a level that command a motion (not ``done``)."""
    return [p for p in level.policy if not p.done]


def friction_angle(task) -> float:
    return math.atan(max([o.friction for o in task.obstacles] + [task.friction]))


def observation_union(region: model.PolicyRegion):
    return unary_union([Polygon(a.exterior.coords, [h.coords for h in a.holes]) for a in region.observation])


def command_at(level: model.Level, obs):
    """The executor's first command at ``level`` for observation ``obs``.

    Returns the commanded angle, or None when the executor declares the goal
    reached; raises StrategyFault when no policy region holds ``obs``.
    """
    d = Executor(model.Strategy(levels=(level,))).start(tuple(obs))
    return None if d is None else math.atan2(d[1], d[0])


def in_interval(theta: float, lo: float, hi: float, tol: float = ANGLE_TOL) -> bool:
    """``theta`` lies in the counter-clockwise arc from ``lo`` to ``hi`` (closed)."""
    width = (hi - lo) % (2 * math.pi) if hi - lo < 2 * math.pi else 2 * math.pi
    return (theta - lo + tol) % (2 * math.pi) <= width + 2 * tol


# ---------------------------------------------------------------------------
# Acceptance table
# ---------------------------------------------------------------------------


def test_fig10_one_motion_down_right_outside_the_friction_cone():
    task = task_of("lmt-fig10-biased-search")
    res = plan("lmt-fig10-biased-search")
    assert res.status is Status.EXACT_SOLUTION, res.reason
    assert res.motions == 1 and res.infeasible_motions == ()
    (level,) = res.strategy.levels
    cmds = commands(level)
    assert cmds
    phi, ev = friction_angle(task), task.eps_v
    for p in cmds:
        th = p.direction
        assert -math.pi / 2 < th < 0, f"not down-right: {math.degrees(th):.1f} deg"
        # Slides on the top surface (outside its friction cone, whatever the
        # error) and down the hole's right wall.
        assert -math.pi / 2 + phi + ev < th < -phi - ev, math.degrees(th)


def test_fig11_two_motions_one_proved_infeasible():
    res = plan("lmt-fig11-two-motions")
    assert res.status is Status.EXACT_SOLUTION, res.reason
    assert res.motions == 2
    assert res.infeasible_motions == (1,)
    first, last = res.strategy.levels
    assert first.level == 2 and last.level == 1
    assert commands(first) and commands(last)
    for p in commands(first):
        assert math.cos(p.direction) > 0, f"first motion not right-ish: {p.direction}"
    for p in commands(last):
        assert math.cos(p.direction) < 0 and math.sin(p.direction) < 0, f"last motion not down-left: {p.direction}"


def test_fig17_second_command_depends_on_the_sensed_side():
    task = task_of("lmt-fig17-sensing")
    res = plan("lmt-fig17-sensing")
    assert res.status is Status.EXACT_SOLUTION, res.reason
    assert res.motions == 2
    assert res.infeasible_motions == (1,)
    second = res.strategy.levels[1]
    assert second.level == 1
    cmds = commands(second)
    assert len(cmds) >= 2
    assert len({round(p.direction, 9) for p in cmds}) >= 2, "the second command does not depend on sensing"
    # Observations of resting places on the top surface left / right of the
    # hole (the midpoints of the subgoal's intervals there, observed exactly
    # and with the largest horizontal error that still lies off the hole).
    intervals = second.subgoal.intervals
    left, right = [], []
    for iv in intervals:
        (ax, ay), (bx, by) = iv.a.xy, iv.b.xy
        if abs(ay) > 1e-9 or abs(by) > 1e-9:
            continue
        mx = (ax + bx) / 2
        if max(ax, bx) <= -1:
            left.append(mx)
        elif min(ax, bx) >= 1:
            right.append(mx)
    assert left and right, "the second level's subgoal lacks the surface on both sides"
    sides = {"left": set(), "right": set()}
    for side, xs in (("left", left), ("right", right)):
        for x in xs:
            for dx in (0.0, -0.5 * task.eps_c, 0.5 * task.eps_c):
                ox = x + dx
                if -1 < ox < 1:
                    continue
                th = command_at(second, (ox, 0.0))
                if th is None:
                    continue
                sides[side].add(round(th, 6))
                if side == "left":
                    assert math.cos(th) > 0, f"left of the hole at x={ox:.2f} the command {th:.3f} does not slide right"
                else:
                    assert math.cos(th) < 0, f"right of the hole at x={ox:.2f} the command {th:.3f} does not slide left"
    assert sides["left"] and sides["right"]
    # The regions used on each side lie on that side of the hole.
    for p in cmds:
        th = p.direction
        u = observation_union(p)
        if round(th, 6) in sides["left"] - sides["right"]:
            assert u.centroid.x < 0
        if round(th, 6) in sides["right"] - sides["left"]:
            assert u.centroid.x > 0


def test_fig15_one_motion_down_left():
    res = plan("lmt-fig15-history")
    assert res.status is Status.EXACT_SOLUTION, res.reason
    assert res.motions == 1 and res.infeasible_motions == ()
    (level,) = res.strategy.levels
    cmds = commands(level)
    assert cmds
    for p in cmds:
        assert math.cos(p.direction) < 0 and math.sin(p.direction) < 0, p.direction


def test_chamfered_peg_one_motion_straight_down():
    res = plan("chamfered-peg")
    assert res.status is Status.EXACT_SOLUTION, res.reason
    assert res.motions == 1 and res.infeasible_motions == ()
    (level,) = res.strategy.levels
    cmds = commands(level)
    assert cmds
    for p in cmds:
        off = abs(math.remainder(p.direction + math.pi / 2, 2 * math.pi))
        assert off <= math.radians(10), f"{math.degrees(p.direction):.1f} deg is not straight down"


@pytest.mark.parametrize("dx,dy", [(0.0, 0.0), (0.37, -0.21), (1 / 3, 0.7), (-0.77, 0.45)])
def test_terminal_intervals_end_exactly_on_the_vertices_of_free_space(dx, dy):
    """Each wall's intervals start and end on its own vertices (not an ulp off:
    the last interval must touch the corner, or Out(c, θ) misses its motion),
    and consecutive intervals share their end points."""
    from finemotion.core.geometry import build_free_space

    base = task_of("lmt-fig17-sensing")
    sh = lambda ring: tuple((x + dx, y + dy) for x, y in ring)  # noqa: E731
    ws = base.workspace
    task = replace(
        base,
        obstacles=tuple(replace(o, points=sh(o.points)) for o in base.obstacles),
        workspace=(ws[0] + dx, ws[1] + dy, ws[2] + dx, ws[3] + dy),
        start=sh(base.start),
        goal=sh(base.goal),
    )
    space = build_free_space(task)
    cells, _ = syn.terminal_cells(space, Polygon(task.goal), syn.default_resolution(task, space)[0])
    intervals = [tuple(c.geom.coords) for c in cells if c.kind == "interval"]
    k = 0
    for ring in space.rings:
        for e in ring:
            if e.surface is None:
                continue
            run = []
            while k < len(intervals) and (not run or intervals[k][0] == run[-1][1]) and intervals[k][0] != tuple(e.b):
                run.append(intervals[k])
                k += 1
                if run[-1][1] == tuple(e.b):
                    break
            assert run and run[0][0] == tuple(e.a) and run[-1][1] == tuple(e.b), (e.a, e.b, run[:1], run[-1:])
    assert k == len(intervals)


def test_infeasible_sticky_is_proved_infeasible_quickly():
    task = task_of("infeasible-sticky")
    t0 = time.monotonic()
    res = synthesize(task)
    elapsed = time.monotonic() - t0
    assert res.status is Status.INFEASIBLE, res.reason
    assert res.strategy is None and res.certificate is None and not res.certified
    assert res.infeasible_motions == tuple(range(1, task.options.max_motions + 1))
    assert res.motions == 0
    assert "motion" in res.reason and "abstraction: terminal intervals of at most" in res.reason
    assert res.task_hash == syn.task_hash(task)
    assert elapsed < 10.0, f"took {elapsed:.1f} s"


@pytest.mark.parametrize("name", FEASIBLE)
def test_strategy_form(name):
    res = plan(name)
    s = res.strategy
    assert isinstance(s, model.Strategy)
    # Its dict is proto3 JSON of finemotion.v1.Strategy: parses strictly, from
    # the dict and from its JSON text, and reads back as the same strategy.
    d = s.to_dict()
    msg = json_format.ParseDict(d, strategy_pb2.Strategy())
    json_format.Parse(json.dumps(d), strategy_pb2.Strategy())
    assert json_format.MessageToDict(msg) == d and model.Strategy.from_dict(d) == s
    assert len(msg.levels) == res.motions
    assert [lv.level for lv in s.levels] == list(range(res.motions, 0, -1))
    assert s.assumptions.time_varying_error is True
    task = task_of(name)
    assert s.assumptions.position_uncertainty == pytest.approx(task.eps_c)
    assert s.assumptions.velocity_angle == pytest.approx(task.eps_v)
    assert s.task_hash == res.task_hash == syn.task_hash(task)
    for lv in s.levels:
        assert lv.policy
        for p in lv.policy:
            assert p.observation
            if p.done:
                continue
            th = p.direction
            si = p.safe_interval
            assert in_interval(th, si.lo, si.hi), (lv.level, th, si)
            # The margin is a proved lower bound: no wider than the safe
            # interval leaves on either side of the command.
            room = min((th - si.lo) % (2 * math.pi), (si.hi - th) % (2 * math.pi))
            assert 0 <= p.margin <= room + 1e-9 or p.margin == pytest.approx(math.pi)
            assert p.predicate.kind is model.PredicateKind.STICK
            assert p.predicate.speed_threshold > 0 and p.predicate.settle_time > 0


@pytest.mark.parametrize("name", FEASIBLE)
def test_commands_sit_at_the_centre_of_their_exact_safe_interval(name):
    """Every command keeps a positive margin, measured on its exact safe interval.

    The interval ends at critical angles, not at grid samples, so a command
    whose room is narrower than the 5° grid still has a margin (the chamfered
    peg: −90° with about ±2.84° of room, once reported as [−90°, −90°] with
    margin 0), and the command is the interval's centre.
    """
    for lv in plan(name).strategy.levels:
        for p in commands(lv):
            si = p.safe_interval
            where = (
                f"level {lv.level}: command {math.degrees(p.direction):.3f} deg, "
                f"safe interval [{math.degrees(si.lo):.3f}, {math.degrees(si.hi):.3f}] deg"
            )
            assert p.margin > 0, where
            assert p.direction - si.lo == pytest.approx(p.margin, abs=1e-9), where
            assert si.hi - p.direction == pytest.approx(p.margin, abs=1e-9), where
    if name == "chamfered-peg":
        (p,) = commands(plan(name).strategy.levels[0])
        assert math.degrees(p.margin) == pytest.approx(2.84, abs=0.02)


def _with_min_margin(name: str, margin: float):
    task = task_of(name)
    return replace(task, options=replace(task.options, min_margin=margin, directions=72))


@pytest.mark.parametrize(
    "name, margin", [("chamfered-peg", 0.04), pytest.param("lmt-fig17-sensing", 0.05, marks=pytest.mark.deep)]
)
def test_min_margin_below_the_grid_spacing_is_kept(name, margin):
    """``minMargin`` smaller than the 5° grid spacing is kept by every command.

    On a sampled safe interval such a margin had no effect (the chamfered
    peg's command was reported with margin 0 under ``minMargin 0.05``); the
    planning cone is widened by it instead, and the strategy is certified.
    """
    task = _with_min_margin(name, margin)
    res = synthesize(task)
    assert res.status is Status.EXACT_SOLUTION and res.certified, res.reason
    margins = [p.margin for lv in res.strategy.levels for p in commands(lv)]
    assert margins and min(margins) >= margin, margins
    rep = simulate_strategy(task, res.strategy, Executor, 300, seed=11)
    assert rep.successes == rep.runs == 300


def test_min_margin_that_no_command_can_keep_is_infeasible():
    """No strategy of the chamfered peg within 3 motions keeps 0.2 rad: INFEASIBLE, saying why.

    (0.06 rad, beyond its one-motion command's 0.0495 rad of room, still has a
    two-motion strategy.)
    """
    res = synthesize(_with_min_margin("chamfered-peg", 0.2))
    assert res.status is Status.INFEASIBLE and res.strategy is None
    assert "minMargin" in res.reason and "0.2 rad" in res.reason, res.reason


# ---------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", FEASIBLE)
def test_closed_loop_runs_never_fail(name):
    """``CLOSED_LOOP_RUNS`` closed-loop runs of the strategy through the robot-side executor.

    ``finemotion.core.closedloop.simulate_strategy`` draws starts in the start region
    (its vertices and boundary included), gives every motion a fresh error
    history from ``finemotion.core.simulate.standard_histories`` (constant at either
    cone edge and in the middle, switching between ±ε_v at three periods,
    reflected random walks and bang-bang switching with random dwell
    times), and adds sensing error of up to ε_c to every observation, 30 % of
    it exactly on the ε_c circle.  Most runs end motions by the simulator's
    stop rule, some feed the executor every step and let it end the motion.
    """
    task = task_of(name)
    res = plan(name)
    assert res.strategy is not None
    rep = simulate_strategy(task, res.strategy, Executor, CLOSED_LOOP_RUNS, seed=2024)
    assert rep.runs == CLOSED_LOOP_RUNS
    detail = "; ".join(f"start {f.start}: {f.reason} [{f.history}] {f.positions}" for f in rep.failures[:5])
    assert rep.successes == rep.runs, f"{rep.runs - rep.successes} failures: {detail}"
    assert 1 <= rep.mean_motions <= rep.p99_motions <= rep.max_motions <= res.motions
    assert 0 < rep.mean_time <= rep.p99_time <= rep.max_time


# ---------------------------------------------------------------------------
# Status and termination
# ---------------------------------------------------------------------------


def big_comb():
    return replace(geo.comb(8, 0), options=Options(max_motions=3, directions=72, time_limit_seconds=60))


def test_time_limit_gives_timeout():
    t0 = time.monotonic()
    res = synthesize(big_comb(), termination=Termination.after(0.5), certify=False)
    elapsed = time.monotonic() - t0
    assert res.status is Status.TIMEOUT
    assert res.strategy is None and not res.certified
    assert res.reason == "time limit of 0.5 s reached"
    assert elapsed < 3.0, f"returned after {elapsed:.2f} s"


def test_a_passed_deadline_gives_timeout_and_time_limit_narrows_it():
    res = synthesize(task_of("lmt-fig15-history"), termination=Termination(time.monotonic() - 1.0))
    assert res.status is Status.TIMEOUT and res.strategy is None and res.certificate is None
    assert res.reason == "time limit reached" and res.task_hash == syn.task_hash(task_of("lmt-fig15-history"))
    res = synthesize(task_of("lmt-fig15-history"), termination=Termination.never(), time_limit=0.0)
    assert res.status is Status.TIMEOUT and res.reason == "time limit of 0 s reached"


def test_task_time_limit_option_is_the_default():
    task = replace(big_comb(), options=Options(max_motions=3, directions=72, time_limit_seconds=0.3))
    t0 = time.monotonic()
    res = synthesize(task, certify=False)
    assert res.status is Status.TIMEOUT
    assert time.monotonic() - t0 < 3.0


def test_cancel_from_another_thread_aborts_quickly():
    termination = Termination.never()
    fired = {}

    def fire():
        time.sleep(0.5)
        fired["t"] = time.monotonic()
        termination.cancel()

    th = threading.Thread(target=fire)
    th.start()
    res = synthesize(big_comb(), termination=termination, certify=False)
    done = time.monotonic()
    th.join()
    assert res.status is Status.ABORTED, res.status
    assert res.strategy is None
    assert done - fired["t"] < 2.0, f"aborted {done - fired['t']:.2f} s after the cancel"


def test_cancel_set_before_the_call_aborts_at_once():
    termination = Termination.never()
    termination.cancel()
    t0 = time.monotonic()
    res = synthesize(task_of("lmt-fig15-history"), termination=termination)
    assert res.status is Status.ABORTED and res.reason == "cancelled"
    assert time.monotonic() - t0 < 1.0


def test_cancel_during_the_solve_aborts():
    """Cancelled once the first motion count is solved (from the progress report): ABORTED,
    without a strategy, before the second is tried."""
    termination = Termination.never()
    solves = []

    def on_progress(p):
        if p.phase == "solve":
            solves.append(p.level)
            termination.cancel()

    res = synthesize(task_of("lmt-fig11-two-motions"), termination=termination, progress=on_progress)
    assert res.status is Status.ABORTED and res.reason == "cancelled"
    assert res.strategy is None and res.certificate is None and not res.certified
    assert solves == [1] and res.motions == 0


def _pigeonhole(n: int) -> str:
    """n + 1 pigeons in n holes: unsatisfiable and slow for plain CDCL."""
    lines = [f"(declare-const p{i}_{j} Bool)" for i in range(n + 1) for j in range(n)]
    for i in range(n + 1):
        lines.append("(assert (or " + " ".join(f"p{i}_{j}" for j in range(n)) + "))")
    for j in range(n):
        for a in range(n + 1):
            for b in range(a + 1, n + 1):
                lines.append(f"(assert (or (not p{a}_{j}) (not p{b}_{j})))")
    return "\n".join(lines)


def test_cancel_interrupts_z3():
    text = _pigeonhole(12)
    termination = Termination.never()
    timer = threading.Timer(0.3, termination.cancel)
    t0 = time.monotonic()
    timer.start()
    status, _, _ = syn._solve(text, 60.0, termination, 0)
    elapsed = time.monotonic() - t0
    timer.cancel()
    assert status == "unknown"
    assert elapsed < 3.0, f"Z3 ran {elapsed:.2f} s after a cancel at 0.3 s"


def test_time_limit_bounds_z3():
    t0 = time.monotonic()
    status, _, why = syn._solve(_pigeonhole(12), 0.3, None, 0)
    assert status == "unknown", why
    assert time.monotonic() - t0 < 3.0


def test_progress_phases_in_order_with_increasing_elapsed():
    reports = []
    task = task_of("lmt-fig11-two-motions")
    res = synthesize(task, progress=reports.append, certify=False)
    assert res.status is Status.EXACT_SOLUTION
    assert all(isinstance(p, Progress) for p in reports)
    phases = [p.phase for p in reports]
    first = {ph: phases.index(ph) for ph in ("geometry", "projection", "solve")}
    assert first["geometry"] < first["projection"] < first["solve"]
    assert phases[0] == "geometry"
    elapsed = [p.elapsed for p in reports]
    assert all(b >= a for a, b in zip(elapsed, elapsed[1:])), elapsed
    assert elapsed[-1] > elapsed[0]
    proj = [p.directions for p in reports if p.phase == "projection"]
    assert proj == sorted(proj) and proj[-1] == res.stats["directions"]
    # Each phase's count: directions projected; motion counts decided (reported as each starts and ends).
    assert [(p.done, p.total) for p in reports if p.phase == "projection"] == [(d, proj[-1]) for d in proj]
    solves = [p for p in reports if p.phase == "solve"]
    assert [p.level for p in solves] == [1, 1, 2, 2]
    assert [p.message for p in solves] == ["solving", "unsat", "solving", "sat"]
    total = task.options.max_motions
    assert [(p.done, p.total) for p in solves] == [(0, total), (1, total), (1, total), (2, total)]
    decided = [p for p in solves if p.message != "solving"]
    assert decided[-1].solver_time >= decided[0].solver_time > 0
    assert all(p.cells > 0 and p.directions > 0 for p in solves)
    assert all(0 <= p.done <= p.total for p in reports)


def test_fresh_z3_context_per_solve(monkeypatch):
    import z3

    made = []
    base = z3.Context

    class Counting(base):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            made.append(self)

    monkeypatch.setattr(z3, "Context", Counting)
    res = synthesize(task_of("lmt-fig11-two-motions"), certify=False)
    assert res.status is Status.EXACT_SOLUTION
    # One solve per motion count tried (1: unsat, 2: sat), each in its own context.
    assert len(made) == 2
    assert len({id(c) for c in made}) == 2
    assert all(c is not z3.main_ctx() for c in made)


def test_concurrent_calls_match_sequential():
    names = ("lmt-fig11-two-motions", "lmt-fig15-history")
    sequential = {n: plan(n) for n in names}
    out, errors = {}, []

    def run(n):
        try:
            out[n] = synthesize(task_of(n), certify=False)
        except BaseException as err:  # pragma: no cover - reported below
            errors.append(err)

    threads = [threading.Thread(target=run, args=(n,)) for n in names]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors, errors
    for n in names:
        assert out[n].status is sequential[n].status
        assert out[n].infeasible_motions == sequential[n].infeasible_motions
        assert out[n].strategy == sequential[n].strategy is not None


def test_sequential_calls_are_deterministic():
    a = synthesize(task_of("lmt-fig15-history"), certify=False)
    assert a.strategy == plan("lmt-fig15-history").strategy


def _stopped_check(res, why: str) -> None:
    """A strategy found, then its check stopped: UNCERTIFIED, the undecided obligations UNKNOWN."""
    assert res.status is Status.UNCERTIFIED and res.strategy is not None and not res.certified
    stop = res.certificate.obligations[-1]
    assert (
        stop.verdict is model.Verdict.UNKNOWN
        and stop.detail == f"check stopped ({why}); remaining obligations not decided"
    )
    assert not any(o.verdict is model.Verdict.REFUTED for o in res.certificate.obligations)
    assert res.certification_detail.endswith("obligation(s) not proved") and "UNKNOWN" in res.reason


def test_cancel_during_certification_leaves_the_rest_unknown():
    termination = Termination.never()
    fired = {}

    def on_progress(p):
        if p.phase == "certify" and not termination.cancelled():
            fired["t"] = time.monotonic()
            termination.cancel()

    res = synthesize(task_of("lmt-fig15-history"), termination=termination, progress=on_progress)
    assert "t" in fired, "no certify phase was reported"
    _stopped_check(res, "cancelled")
    # Cancelled before the first obligation: none was decided.
    assert len(res.certificate.obligations) == 1


def test_cancel_in_the_middle_of_certification_returns_quickly(monkeypatch):
    """Cancelled once the checker has decided its first pre-image (of several): the
    obligations decided stand, the rest are UNKNOWN, and the call returns at once."""
    from finemotion.core import certify

    termination = Termination.never()
    fired = {}
    real = certify._check_motion

    def first_then_cancel(*args, **kwargs):
        real(*args, **kwargs)
        if not termination.cancelled():
            fired["t"] = time.monotonic()
            termination.cancel()

    monkeypatch.setattr(certify, "_check_motion", first_then_cancel)
    res = synthesize(task_of("lmt-fig17-sensing"), termination=termination)
    done = time.monotonic()
    assert "t" in fired, "the checker decided no pre-image"
    assert done - fired["t"] < 2.0, f"returned {done - fired['t']:.2f} s after the cancel ({res.status})"
    _stopped_check(res, "cancelled")
    decided = [o for o in res.certificate.obligations if o.kind is model.ObligationKind.PRE_IMAGE]
    regions = sum(1 for lv in res.strategy.levels for p in lv.policy if not p.done)
    assert len(decided) == 1 < regions and decided[0].verdict is model.Verdict.PROVED


def test_time_limit_holds_during_certification():
    # Planning lmt-fig17-sensing takes a few seconds, certifying it much longer:
    # the limit falls inside certification (or earlier on a slow machine).
    limit = 6.0
    t0 = time.monotonic()
    res = synthesize(task_of("lmt-fig17-sensing"), time_limit=limit)
    elapsed = time.monotonic() - t0
    assert elapsed < limit + 2.0, f"returned after {elapsed:.1f} s with a {limit:g} s limit ({res.status})"
    if res.status is Status.UNCERTIFIED:
        _stopped_check(res, f"time limit of {limit:g} s reached")
    else:
        assert res.status is Status.TIMEOUT or res.certified


# ---------------------------------------------------------------------------
# Soundness property
# ---------------------------------------------------------------------------


@st.composite
def small_tasks(draw):
    if draw(st.booleans()):
        task = geo.staircase(
            draw(st.integers(3, 6)),
            draw(st.integers(0, 10_000)),
            friction=draw(st.sampled_from([0.1, 0.25, 0.5])),
            eps_v=draw(st.sampled_from([0.05, 0.1, 0.2])),
        )
    else:
        task = geo.comb(
            1,
            draw(st.integers(0, 10_000)),
            friction=draw(st.sampled_from([0.1, 0.25, 0.5])),
            eps_v=draw(st.sampled_from([0.05, 0.1, 0.2])),
        )
    # Widen the start region left and upward, inside the workspace.
    (x0, y0), (x1, _), (_, y1), _ = task.start
    xmin, ymin, xmax, ymax = task.workspace
    wide = draw(st.sampled_from([0.0, 0.5, 1.0]))
    up = draw(st.sampled_from([0.0, 1.0, 2.0]))
    start = geo.box_ring(max(xmin + 0.01, x0 - wide), y0, x1, min(ymax - 0.01, y1 + up))
    return replace(
        task,
        start=start,
        eps_c=draw(st.sampled_from([0.05, 0.1, 0.3])),
        options=Options(max_motions=2, directions=36, time_limit_seconds=60),
    )


# Each example plans and certifies (seconds each): few examples, no shrinking
# (a failing example is printed in full and rebuilds from its parameters).
@settings(
    max_examples=2,
    deadline=None,
    derandomize=True,
    print_blob=True,
    phases=(Phase.explicit, Phase.reuse, Phase.generate),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(small_tasks())
def test_certified_strategies_never_fail_in_closed_loop(task):
    """Soundness: whatever is reported certified succeeds in every closed-loop run."""
    res = synthesize(task, certify=True)
    assert res.status in (Status.EXACT_SOLUTION, Status.INFEASIBLE, Status.UNCERTIFIED), res.reason
    if res.status is Status.EXACT_SOLUTION:
        # A solution is only ever reported once the checker proved it.
        assert res.certified, res.reason
    if res.status is Status.EXACT_SOLUTION and res.certified:
        rep = simulate_strategy(task, res.strategy, Executor, 80, seed=7)
        detail = "; ".join(f"start {f.start}: {f.reason} [{f.history}]" for f in rep.failures[:5])
        assert rep.successes == rep.runs, f"certified strategy failed: {detail}"


def test_degenerate_witness_piece_does_not_crash_the_planner():
    """Regression: a witness of this staircase has a wall piece of zero length.

    A subgoal cell ends 3e-10 from a concave corner, so the complex has an
    edge cell that short; both its ends snap onto the corner.  The checker
    must reject (or ignore) such a piece and the planner must answer with a
    status; neither may raise.
    """
    res = synthesize(geo.staircase(5, 1))
    assert res.status in (Status.EXACT_SOLUTION, Status.UNCERTIFIED, Status.INFEASIBLE)
    if res.status is Status.EXACT_SOLUTION:
        assert res.certified


@pytest.mark.parametrize(
    "ring",
    [
        [(0, 0), (4, 0), (4, 1), (1, 1), (1, 3), (0, 3)],  # an L
        [(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)],  # a U
        [(0, 0), (2, 0), (3, 1), (2, 2), (0, 2), (-1, 1)],  # convex hexagon
    ],
)
def test_convex_pieces_tile_the_region_and_are_few(ring):
    """Policy areas: convex by the checker's exact test, tiling the region
    exactly, and merged far below the triangle count."""
    from finemotion.core.certify import convex_ccw, qv

    region = Polygon(ring)
    pieces = syn.convex_polygons(region)
    assert all(convex_ccw([qv(p) for p in list(q.exterior.coords)[:-1]]) for q in pieces)
    assert abs(sum(q.area for q in pieces) - region.area) < 1e-12
    assert unary_union(pieces).symmetric_difference(region).area < 1e-12
    triangles = len(ring) - 2
    assert len(pieces) < triangles or len(pieces) == 1
    if convex_ccw([qv(p) for p in ring]):
        assert len(pieces) == 1
