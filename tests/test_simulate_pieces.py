"""Direct tests of the pieces of the simulator, the replay search and the closed loop.

Each piece of ``DamperWorld._advance``, ``simulate_motion``,
``replay._search`` and ``closedloop.simulate_strategy`` is exercised on its
own, against hand-computed values, together with the invariants its state
object states and the ``tol=`` keywords the pieces take.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from shapely.geometry import Point as ShPoint, Polygon, box

from finemotion import model
from finemotion.core import closedloop, replay, simulate as sim, tolerances
from finemotion.core.geometry import CSurface, FreeSpace
from finemotion.core.simulate import DamperWorld, constant, switching

MU = 0.25


@pytest.fixture(scope="module")
def floor_world():
    """A floor ``y = 0`` from x = -5 to 5 (μ = 0.25), F above it, region given."""
    floor = CSurface((-5.0, 0.0), (5.0, 0.0), (0.0, 1.0), MU)
    region = box(-5.0, 0.0, 5.0, 5.0)
    return DamperWorld(FreeSpace(region, (-5.0, -1.0, 5.0, 5.0), [], (floor,)))


def _unit(a):
    return (math.cos(a), math.sin(a))


# ---------------------------------------------------------------------------
# The state of one exact integration
# ---------------------------------------------------------------------------


def test_integration_pieces_are_back_to_back_and_consume_the_interval():
    st = sim._Integration(np.array([0.0, 1.0]), 1.0)
    st.piece(0.25, (0.0, -2.0), -1)
    st.p = np.array([0.0, 0.5])
    st.surface = 3
    st.hold()
    assert st.t_off == 1.0 and st.tau == 0.0
    assert st.pieces == [(0.0, 0.25, 0.0, 1.0, 0.0, -2.0, -1), (0.25, 0.75, 0.0, 0.5, 0.0, 0.0, 3)]
    for a, b in zip(st.pieces, st.pieces[1:]):
        assert a[0] + a[1] == b[0]
    assert st.mode == sim._M_STICK and st.vel == (0.0, 0.0)


def test_integration_counts_stalled_events():
    st = sim._Integration(np.array([0.0, 0.0]), 1.0)
    assert st.stalled(1e-13) == 0  # the first event has nothing to compare with
    assert st.stalled(1e-13) == 1  # no time passed
    st.tau -= 1e-14
    assert st.stalled(1e-13) == 2  # less than the limit
    st.tau -= 0.5
    assert st.stalled(1e-13) == 0  # time passed: the count restarts


# ---------------------------------------------------------------------------
# One contact step, against the damper law worked out by hand
# ---------------------------------------------------------------------------


def test_edge_motion_and_slide_match_a_hand_computed_slide(floor_world):
    # v0 points 0.5 rad below the +x axis: v0·t = cos 0.5, v0·n = -sin 0.5,
    # outside the friction cone (atan 0.25), so it slides toward +x at
    # cos 0.5 - 0.25 sin 0.5.
    v0 = _unit(-0.5)
    c = math.cos(0.5) - MU * math.sin(0.5)
    st = sim._Integration(np.array([1.0, 0.0]), 1.0)
    loc = floor_world._locate(st.p)
    assert loc.kind == sim._LOC_EDGE and loc.wall == 0
    ignore, slide = floor_world._local_motion(st, loc, v0, np.array([v0]), 1.0)
    assert ignore == () and st.mode == sim._M_SLIDE_A
    wall, u0, sigma, speed = slide
    assert (wall, u0, sigma) == (0, 6.0, 1.0)  # 6 along the wall from its end at x = -5
    assert speed == pytest.approx(c, abs=1e-15)
    floor_world._slide(st, *slide)
    assert st.p.tolist() == pytest.approx([1.0 + c, 0.0], abs=1e-15)
    assert st.vel == pytest.approx((c, 0.0), abs=1e-15)
    assert st.tau == 0.0 and st.surface == 0 and len(st.pieces) == 1


def test_slide_stops_at_the_end_of_its_wall(floor_world):
    c = math.cos(0.5) - MU * math.sin(0.5)
    st = sim._Integration(np.array([4.5, 0.0]), 1.0)
    floor_world._slide(st, 0, 9.5, 1.0, c)
    assert st.p.tolist() == [5.0, 0.0]
    assert st.t_off == pytest.approx(0.5 / c) and st.tau == pytest.approx(1.0 - 0.5 / c)


def test_inside_the_friction_cone_the_edge_sticks(floor_world):
    v0 = _unit(-math.pi / 2 + 0.2)  # 0.2 rad off the normal: inside atan 0.25 = 0.245
    st = sim._Integration(np.array([1.0, 0.0]), 1.0)
    loc = floor_world._locate(st.p)
    assert floor_world._local_motion(st, loc, v0, np.array([v0]), 1.0) == ((), None)
    assert st.mode == sim._M_STICK and st.surface == 0


def test_fly_stops_on_the_wall_it_hits(floor_world):
    st = sim._Integration(np.array([0.0, 1.0]), 2.0)
    floor_world._fly(st, (0.0, -1.0), 1.0, ())
    assert st.p.tolist() == [0.0, 0.0] and not st.escaped
    assert st.pieces == [(0.0, 1.0, 0.0, 1.0, 0.0, -1.0, -1)] and st.tau == 1.0


def test_fly_escapes_through_the_box(floor_world):
    st = sim._Integration(np.array([0.0, 1.0]), 10.0)
    floor_world._fly(st, (0.0, 1.0), 1.0, ())
    assert st.escaped and st.p.tolist() == pytest.approx([0.0, 5.0])
    assert floor_world._contact_info(st, None).mode == "escaped"


def test_advance_is_its_pieces_in_sequence(floor_world):
    # Fall 1 unit onto the floor, then slide for the remaining 1 time unit.
    v0 = _unit(-0.5)
    p, vel, info, pieces, escaped = floor_world._advance((0.0, math.sin(0.5)), v0, 2.0, 1.0)
    c = math.cos(0.5) - MU * math.sin(0.5)
    assert not escaped and info.mode == "slide" and info.surface == 0
    assert [pc[1] for pc in pieces] == pytest.approx([1.0, 1.0])
    assert p.tolist() == pytest.approx([math.cos(0.5) + c, 0.0])
    assert vel.tolist() == pytest.approx([c, 0.0])


def test_angle_tol_decides_the_friction_cone_boundary():
    # A direction a hair outside the friction cone sticks within the
    # default slack and slides without it.
    floor = CSurface((-5.0, 0.0), (5.0, 0.0), (0.0, 1.0), MU)
    space = FreeSpace(None, (-5.0, -1.0, 5.0, 5.0), [], (floor,))
    v0 = _unit(-math.pi / 2 + math.atan(MU) + 1e-10)
    assert DamperWorld(space).step((0.0, 0.0), v0, 1.0)[2].mode == "stick"
    assert DamperWorld(space, angle_tol=0.0).step((0.0, 0.0), v0, 1.0)[2].mode == "slide"
    with pytest.raises(ValueError, match="angle_tol"):
        DamperWorld(space, angle_tol=-1.0)


# ---------------------------------------------------------------------------
# One simulated motion, step by step
# ---------------------------------------------------------------------------


def _motion(world, start, theta, history, *, max_steps=1000, stop_when=None):
    p = np.array(start, dtype=float)
    return sim._Motion(
        world=world,
        hist=sim._HistoryEval(history, 0.1),
        theta=theta,
        speed=1.0,
        dt=0.01,
        max_steps=max_steps,
        det=sim._StopDetector(0.05, 0.2),
        stop_when=stop_when,
        p=p,
        path=[(p[0], p[1])],
    )


def test_motion_state_position_follows_the_step_count(floor_world):
    m = _motion(floor_world, (0.0, 0.5), -math.pi / 2, constant(0.0))
    assert m.exact_step(1) is None
    assert m.k == 1 and m.p.tolist() == pytest.approx([0.0, 0.49])
    out, whole = m.bulk_chunk()
    assert out is None and whole and m.k == 1 + sim._CHUNK_MIN
    assert m.chunk == 2 * sim._CHUNK_MIN  # a whole chunk doubles the next one
    assert m.p.tolist() == pytest.approx([0.0, 0.5 - 0.01 * m.k])
    assert m.path[0] == (0.0, 0.5)
    # The fall would reach the floor within the next chunk: only the steps
    # before it are taken, and the chunk after halves.
    k = m.k
    out, whole = m.bulk_chunk()
    assert out is None and not whole and 0 < m.k - k < 2 * sim._CHUNK_MIN
    assert m.chunk == sim._CHUNK_MIN
    assert m.p[1] == pytest.approx(0.5 - 0.01 * m.k) and m.p[1] > 0


def test_motion_run_ends_where_the_stop_rule_fires(floor_world):
    m = _motion(floor_world, (0.0, 1.0), -math.pi / 2, constant(0.0))
    out = m.run(True)
    # Lands at t = 1 and rests for the settle time 0.2.
    assert out.status == "stopped" and out.time == pytest.approx(1.2)
    assert out.position == (0.0, 0.0) and out.stuck_surface == 0
    assert out.path[0] == (0.0, 1.0) and out.path[-1] == out.position


def test_constant_steps_rounds_an_interval_ending_on_a_step(floor_world):
    m = _motion(floor_world, (0.0, 1.0), 0.0, switching([0.0, 0.1], 0.29))
    assert 0.29 / 0.01 < 29  # the division rounds below the 29 steps of the interval
    assert m.constant_steps() == 29
    assert m.constant_steps(tol=0.0) == 28
    m.k = 10
    assert m.constant_steps() == 19
    short = _motion(floor_world, (0.0, 1.0), 0.0, constant(0.0), max_steps=5)
    assert short.constant_steps() == 5  # never past the timeout


def test_timeout_counts_whole_steps_up_to_rounding(floor_world):
    assert 0.07 / 0.01 > 7  # a plain ceil would integrate an 8th step
    out = sim.simulate_motion(floor_world, (0.0, 1.0), 0.0, 0.0, constant(0.0), dt=0.01, max_time=0.07)
    assert out.status == "timeout" and out.time == pytest.approx(0.07)
    assert out.position[0] == pytest.approx(0.07)


def test_stop_detector_tolerates_rounding_of_the_settle_time():
    t0, dur, spd = np.array([0.0, 0.2]), np.array([0.2, 0.7]), np.zeros(2)
    assert t0[1] + dur[1] < 0.9  # the pieces add up to the settle time only up to rounding
    assert sim._StopDetector(0.05, 0.9).feed(t0, dur, spd) == (1, 0.9)
    assert sim._StopDetector(0.05, 0.9, tol=0.0).feed(t0, dur, spd) is None


def test_start_point_tolerance(floor_world):
    assert sim._start_point(floor_world, (0.0, -1e-7)).tolist() == [0.0, -1e-7]
    with pytest.raises(ValueError, match="not in free space"):
        sim._start_point(floor_world, (0.0, -1e-7), tol=1e-8)
    with pytest.raises(ValueError, match="finite"):
        sim._start_point(floor_world, (math.nan, 1.0))


def test_named_tolerances_keep_their_values():
    assert (sim.START_TOL, sim.STEP_ROUNDING, sim.SETTLE_TOL, sim.STALL_REL, sim.IN_GOAL_TOL) == (
        1e-6,
        1e-9,
        1e-12,
        1e-13,
        1e-9,
    )
    assert (replay.ERROR_TOL_REL, replay.ERROR_TOL, replay.DIRECTION_TOL) == (1e-12, 1e-12, 1e-12)
    assert tolerances.SIM_START_TOL is sim.START_TOL


# ---------------------------------------------------------------------------
# The replay search's pieces
# ---------------------------------------------------------------------------


def test_legitimate_histories_bounds():
    e = 0.1
    assert replay._legitimate_histories([("const", e * (1 + 1e-13))], [], e)
    assert not replay._legitimate_histories([("const", e * (1 + 1e-11))], [], e)
    assert not replay._legitimate_histories([("switch", e, -2 * e, 0.5)], [], e)
    assert replay._legitimate_histories([("const", 0.05)], [0.05 + 1e-13], e)
    assert not replay._legitimate_histories([("const", 0.05)], [0.05 + 1e-11], e)
    assert replay._legitimate_histories([("const", 0.05)], [0.05 + 1e-11], e, tol=1e-10)
    assert not replay._legitimate_histories([("const", 0.05)] * 2, [0.05], e)  # one error per motion


def test_histories_of_reads_the_failure_text_else_the_errors():
    cex = model.Counterexample(failure="motion 1 escaped; histories: const(0.1) switch(0.1,-0.1/0.5)")
    assert replay._histories_of(cex, [0.1, 0.1]) == [("const", 0.1), ("switch", 0.1, -0.1, 0.5)]
    assert replay._histories_of(model.Counterexample(failure="x"), [0.02]) == [("const", 0.02)]


class _Ctx:
    """The few attributes of replay._Context the pieces read."""

    def __init__(self, levels, start_region=None):
        self.levels = levels
        self.start_region = start_region if start_region is not None else Polygon()

    def is_start(self, p):
        return self.start_region.distance(ShPoint(p)) <= replay.START_TOL


def test_target_names_the_level_index_and_command():
    levels = model.Strategy.from_dict(
        {"levels": [{"level": 2, "policy": [{"direction": 1.5}, {"done": True}]}, {"level": 1}]}
    ).levels
    ctx = _Ctx(levels)
    assert replay._target(ctx, 2, 0) == (0, 1.5)
    assert replay._target(ctx, 2, 1) == (0, None)  # a done region has no command
    assert replay._target(ctx, 1, 0) == (1, None)  # no such region
    assert replay._target(ctx, 7, 0) == (None, None)


def test_search_starts_move_a_point_into_the_start_region():
    ctx = _Ctx([model.Level(level=1)], box(0.0, 0.0, 1.0, 1.0))
    rng = np.random.default_rng(0)
    primary, others = replay._search_starts(ctx, (3.0, 0.5), 0, 0, rng)
    assert primary == [(1.0, 0.5)]
    assert len(others) == 24 and all(0 <= x <= 1 and 0 <= y <= 1 for x, y in others)
    assert replay._search_starts(ctx, (0.5, 0.5), 0, 0, rng)[0] == [(0.5, 0.5)]
    assert replay._search_starts(ctx, None, 0, 0, rng)[0] == []


def test_search_puts_failing_decisions_first_then_the_own_command():
    search = replay._Search(_Ctx([]), np.random.default_rng(0), 10, 0, 1.0, None)
    own = replay._Decision("command", 1.0)
    assert search.is_target(own, 0)
    assert not search.is_target(own, 1)
    assert not search.is_target(replay._Decision("command", 1.0 + 1e-9), 0)
    assert search.is_target(replay._Decision("command", 1.0 + 1e-9), 0, tol=1e-8)
    assert not search.is_target(replay._Decision("done"), 0)


def test_confirm_never_exceeds_the_budget():
    class Ctx:
        sims = 9

    search = replay._Search(Ctx(), np.random.default_rng(0), 10, None, None, None)
    with pytest.raises(replay._Exhausted):
        search.confirm((0.0, 0.0), [], [("const", 0.0)] * 2, "x", [])
    assert Ctx.sims == 9 and search.found == []


# ---------------------------------------------------------------------------
# The closed loop's pieces
# ---------------------------------------------------------------------------


class _Step:
    def __init__(self, kind, direction=None, reason=""):
        self.kind, self.direction, self.reason = kind, direction, reason


class _DownThenDone:
    """An executor: command straight down, then done (or a fault) after the motion."""

    def __init__(self, strategy, nominal_speed):
        self.after = strategy["after"]
        self.region = model.PolicyRegion(predicate=model.TerminationPredicate(speed_threshold=0.05, settle_time=0.2))

    def start(self, obs):
        if self.after == "refuse":
            raise ValueError("no region")
        return (0.0, -1.0)

    def step(self, obs, vel, dt):
        return _Step(self.after, None, "outside" if self.after == "fault" else "")


def _loop(world, after, max_motions=2):
    task = type("T", (), {"eps_c": 0.0, "eps_v": 0.0, "eps_s": None})()
    return closedloop._Loop(
        task, {"after": after}, _DownThenDone, world, 1.0, max_motions, 0.01, np.random.default_rng(0)
    )


def test_execute_records_one_position_per_motion(floor_world):
    run = closedloop._execute(_loop(floor_world, "done"), (1.0, 2.0))
    assert run.decision == "done" and run.reason == "" and run.motions == 1
    assert run.positions == [(1.0, 2.0), (1.0, 0.0)] and run.positions[-1] == tuple(run.p)
    assert len(run.histories) == run.motions and run.time == pytest.approx(2.2)
    goal = box(0.0, -1.0, 2.0, 0.5)
    assert closedloop._failure_reason(run, goal) == ""
    assert closedloop._failure_reason(run, box(3.0, 0.0, 4.0, 1.0)).startswith("done outside the goal")


def test_execute_reports_faults(floor_world):
    run = closedloop._execute(_loop(floor_world, "fault"), (1.0, 2.0))
    assert run.decision == "fault" and run.reason == "executor fault after motion 1: outside"
    run = closedloop._execute(_loop(floor_world, "refuse"), (1.0, 2.0))
    assert run.motions == 0 and run.reason == "fault at start: no region"
    assert closedloop._failure_reason(run, box(0.0, -1.0, 2.0, 0.5)) == run.reason


def test_execute_counts_motions(floor_world):
    run = closedloop._execute(_loop(floor_world, "command", max_motions=1), (1.0, 2.0))
    # "command" after the motion keeps commanding: the second is one too many.
    assert run.motions == 1 and run.reason == "too many motions"


def test_simulate_strategy_stops_between_runs_when_told():
    """The runs done before the termination condition held are reported, and why it stopped."""
    from finemotion.core.termination import Termination
    from finemotion.executor import Executor
    from tests.geometries import load_example
    from tests.test_certify import lmt_fig11_by_hand

    task = load_example("lmt-fig11-two-motions")
    strategy = model.Strategy.from_dict(lmt_fig11_by_hand(-35 * math.pi / 180))
    termination = Termination.never()
    made = []

    class ThirdRunCancels(Executor):
        # Every run starts from a fresh copy of the executor built once.
        def fresh(self):
            made.append(1)
            if len(made) == 3:
                termination.cancel()
            return super().fresh()

    report = closedloop.simulate_strategy(task, strategy, ThirdRunCancels, 20, seed=1, termination=termination)
    assert report.runs == 3 and report.stopped == "cancelled after 3 of 20 runs"
    full = closedloop.simulate_strategy(task, strategy.to_dict(), Executor, 3, seed=1)
    assert (full.runs, full.successes, full.stopped) == (3, report.successes, "")
    late = closedloop.simulate_strategy(task, strategy, Executor, 20, termination=Termination(time.monotonic() - 1))
    assert late.runs == 0 and late.stopped == "time limit reached after 0 of 20 runs"


def test_runs_from_fresh_copies_are_the_runs_of_new_executors():
    """The closed loop copies one executor per run (``Executor.fresh``); an executor class
    without ``fresh`` is built anew each run: the same runs, the same figures."""
    from finemotion.executor import Executor
    from tests.geometries import load_example
    from tests.test_certify import lmt_fig11_by_hand

    task = load_example("lmt-fig11-two-motions")
    strategy = model.Strategy.from_dict(lmt_fig11_by_hand(-35 * math.pi / 180))
    built = []

    class Rebuilt:
        def __init__(self, s, nominal_speed):
            built.append(1)
            self._ex = Executor(s, nominal_speed=nominal_speed)

        def __getattr__(self, name):
            if name == "fresh":
                raise AttributeError(name)
            return getattr(self._ex, name)

    copied = closedloop.simulate_strategy(task, strategy, Executor, 30, seed=3, sensing="adversarial")
    rebuilt = closedloop.simulate_strategy(task, strategy, Rebuilt, 30, seed=3, sensing="adversarial")
    assert len(built) == 30
    for key in ("runs", "successes", "mean_motions", "mean_time"):
        assert getattr(copied, key) == getattr(rebuilt, key), key
    assert [f.reason for f in copied.failures] == [f.reason for f in rebuilt.failures]
