"""The pieces of the synthesis (finemotion.core.synthesis), one at a time.

* The SMT variable names: one definition, round trip of ``name``/``parse``.
* The encoding against brute force: on small random abstractions, the
  L-motion problem is sat exactly when some subgoals R^1 … R^(L−1) satisfy
  LMT's condition (every consistent set that meets R^l has one command whose
  Out lies in R^(l−1), or recognizes the goal), and a model's subgoals do.
* Out(c, θ) of terminal cells against the forward projection of the complex.
* The phases of :func:`synthesize` and the tolerance parameters.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import time

import pytest
from hypothesis import given, settings, strategies as st
from shapely.geometry import Point, Polygon, box

from finemotion.core import projection as pj
from finemotion.core import synthesis as syn
from finemotion.core import tolerances
from finemotion.core.geometry import build_free_space
from finemotion.core.task import Obstacle, Task
from finemotion.core.termination import Termination
from finemotion.model import PlanStatus
from tests import geometries as geo

KINDS = ("in", "choice", "position", "done")


# ---------------------------------------------------------------------------
# Variable names
# ---------------------------------------------------------------------------


@given(st.sampled_from(KINDS), st.integers(0, 10**6), st.lists(st.integers(0, 10**6), min_size=2, max_size=2))
def test_variable_names_round_trip(kind, level, idx):
    index = tuple(idx[: syn.SmtVar.ARITY[kind]])
    name = syn.SmtVar.name(kind, level, *index)
    assert re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name)  # a plain SMT-LIB symbol
    assert syn.SmtVar.parse(name) == (kind, level, index)


def test_variable_names_are_distinct_across_kinds_levels_and_indices():
    names = {
        syn.SmtVar.name(k, lv, *ix)
        for k in KINDS
        for lv in range(12)
        for ix in itertools.product(range(12), repeat=syn.SmtVar.ARITY[k])
    }
    assert len(names) == 12 * 12 + 2 * 12 * 144 + 12 * 12


@pytest.mark.parametrize(
    "text", ["", "i1", "q1_2", "i01_2", "i1_02", "x1_2", "i1_2_3", "d1_2_3", "I1_2", "i1_2 ", "x1_2_", "i-1_2"]
)
def test_parse_refuses_what_name_never_makes(text):
    assert syn.SmtVar.parse(text) is None


def test_name_refuses_a_wrong_number_of_indices():
    with pytest.raises(ValueError, match="choice"):
        syn.SmtVar.name("choice", 1, 2)
    with pytest.raises(ValueError, match="'in'"):
        syn.SmtVar.name("in", 1, 2, 3)
    with pytest.raises(ValueError, match="unknown kind 'rank'"):
        syn.SmtVar.name("rank", 1, 2)


# ---------------------------------------------------------------------------
# The encoding against brute force
# ---------------------------------------------------------------------------


def _observation(maximal):
    return syn.Observation(dilated=[], faces=[], face_sets=[], maximal=[frozenset(m) for m in maximal], face_owner=[])


def _cover(draw, n):
    """A few sets covering range(n), as an observation's maximal sets would."""
    sets = draw(st.lists(st.sets(st.integers(0, n - 1), min_size=1), min_size=1, max_size=3))
    missing = set(range(n)) - set().union(*sets)
    return sets + [{c} for c in sorted(missing)]


@st.composite
def abstractions(draw):
    n_t = draw(st.integers(1, 4))
    n_s = draw(st.integers(1, 3))
    n_d = draw(st.integers(1, 3))
    terminals = [syn.Cell("interval", None, draw(st.booleans())) for _ in range(n_t)]
    starts = [syn.Cell("area", None, draw(st.booleans())) for _ in range(n_s)]
    dest = st.one_of(st.none(), st.frozensets(st.integers(0, n_t - 1)))
    out_t = [[draw(dest) for _ in range(n_t)] for _ in range(n_d)]
    out_s = [[draw(dest) for _ in range(n_s)] for _ in range(n_d)]
    class_of, members = syn._classes(out_t, out_s)
    return syn.Abstraction(
        terminals,
        starts,
        _observation(_cover(draw, n_t)),
        _observation(_cover(draw, n_s)),
        out_t,
        out_s,
        list(range(n_d)),
        class_of,
        members,
    )


def _level_ok(ab, top, R, target):
    """LMT's condition for one level: every set meeting R has a command into target, or is done."""
    obs, cells, table, _ = ab.level(top)
    for M in obs.maximal:
        live = [c for c in M if c in R]
        if not live:
            continue
        if all(cells[c].in_goal for c in live):
            continue
        if not any(all(table[m[0]][c] is not None and table[m[0]][c] <= target for c in live) for m in ab.members):
            return False
    return True


def _brute_force(ab, L):
    goal = {c for c, cell in enumerate(ab.terminals) if cell.in_goal}
    subsets = [
        set(s) for r in range(len(ab.terminals) + 1) for s in itertools.combinations(range(len(ab.terminals)), r)
    ]
    for chain in itertools.product(subsets, repeat=L - 1):
        R = [goal, *chain]
        if _level_ok(ab, True, set(range(len(ab.starts))), R[L - 1]) and all(
            _level_ok(ab, False, R[lv], R[lv - 1]) for lv in range(1, L)
        ):
            return True
    return False


@settings(max_examples=150, deadline=None)
@given(abstractions(), st.integers(1, 3))
def test_encoding_is_sat_exactly_when_brute_force_finds_subgoals(ab, L):
    text = syn.encode(L, ab)
    status, model, _ = syn._solve(text, 20.0, None, 0)
    assert status == ("sat" if _brute_force(ab, L) else "unsat")
    if status == "sat":
        goal = {c for c, cell in enumerate(ab.terminals) if cell.in_goal}
        R = {0: goal}
        for lv in range(1, L):
            R[lv] = {c for c in range(len(ab.terminals)) if syn.SmtVar.name("in", lv, c) in model}
        assert _level_ok(ab, True, set(range(len(ab.starts))), R[L - 1])
        assert all(_level_ok(ab, False, R[lv], R[lv - 1]) for lv in range(1, L))
    for declared in re.findall(r"\(declare-const (\S+) Bool\)", text):
        assert syn.SmtVar.parse(declared) is not None, declared


def _abstraction(terminals_in_goal, starts_in_goal, obs_t, obs_s, out_t, out_s):
    class_of, members = syn._classes(out_t, out_s)
    return syn.Abstraction(
        [syn.Cell("interval", None, g) for g in terminals_in_goal],
        [syn.Cell("area", None, g) for g in starts_in_goal],
        _observation(obs_t),
        _observation(obs_s),
        out_t,
        out_s,
        [float(j) for j in range(len(out_t))],
        class_of,
        members,
    )


def test_a_consistent_set_outside_the_goal_needs_one_command_for_all_its_cells():
    """Both start motions land on t1 or t2 (outside the goal, one observation
    for both); each has a command into the goal, but no command serves both,
    and the set is not done."""
    fail = syn.FAIL
    out_t = [[frozenset({0}), frozenset({0}), fail], [frozenset({0}), fail, frozenset({0})]]
    out_s = [[frozenset({1, 2})], [frozenset({1, 2})]]
    ab = _abstraction([True, False, False], [False], [{0}, {1, 2}], [{0}], out_t, out_s)
    assert not _brute_force(ab, 2)
    assert syn._solve(syn.encode(2, ab), 10.0, None, 0)[0] == "unsat"
    out_t[0][2] = frozenset({0})  # now command 0 serves both
    ab = _abstraction([True, False, False], [False], [{0}, {1, 2}], [{0}], out_t, out_s)
    assert _brute_force(ab, 2) and syn._solve(syn.encode(2, ab), 10.0, None, 0)[0] == "sat"


def test_choice_clauses_of_a_hand_made_row():
    lit = syn._InLiteral({0: {0}, 1: {0, 1, 2}})
    x = syn.SmtVar.name("choice", 1, 0, 0)
    # Top level (no guard): FAIL, or a target outside the possible subgoal, rules the choice out.
    assert syn._choice_clauses(x, frozenset({0}), [None], 1, True, lit) is None
    assert syn._choice_clauses(x, frozenset({0}), [frozenset({0})], 1, True, lit) == []
    # Below: x ∧ in[1][c] ⇒ in[0][c'], with in[0] the goal (constant).
    assert syn._choice_clauses(x, frozenset({1}), [None, None], 1, False, lit) == ["(or (not x1_0_0) (not i1_1))"]
    assert syn._choice_clauses(x, frozenset({1}), [None, frozenset({0})], 1, False, lit) == []
    assert syn._choice_clauses(x, frozenset({1}), [None, frozenset({2})], 1, False, lit) == [
        "(or (not x1_0_0) (not i1_1))"
    ]
    lit2 = syn._InLiteral({0: {0}, 1: {0, 1}, 2: {0, 1, 2}})
    x2 = syn.SmtVar.name("choice", 2, 0, 0)
    assert syn._choice_clauses(x2, frozenset({2}), [None, None, frozenset({1})], 2, False, lit2) == [
        "(or (not x2_0_0) (not i2_2) i1_1)"
    ]


def test_in_literal_is_constant_at_level_zero_and_outside_the_possible_cells():
    lit = syn._InLiteral({0: {1}, 1: {1, 2}})
    assert lit(0, 1) is True and lit(0, 2) is False
    assert lit(1, 2) == "i1_2" and lit(1, 3) is False


def test_enlarge_prefers_a_larger_subgoal_at_its_level_only():
    decl = [
        "(declare-const i1_0 Bool)",
        "(declare-const i1_1 Bool)",
        "(declare-const i11_0 Bool)",
        "(declare-const x1_0_0 Bool)",
    ]
    text = "\n".join(decl + ["(assert (or (not i1_0) x1_0_0))"])
    status, plain, _ = syn._solve(text, 10.0, None, 0)
    status2, enlarged, _ = syn._solve(text, 10.0, None, 0, enlarge_level=1)
    assert status == status2 == "sat"
    assert not plain & {"i1_0", "i1_1"}
    # Every in-variable of level 1 is in, with the choice it needs; level 11 is not level 1.
    assert {"i1_0", "i1_1", "x1_0_0"} <= enlarged and "i11_0" not in enlarged


def test_abstraction_is_frozen_and_gives_each_level_its_cells():
    ab = syn.Abstraction(
        ["t"],
        ["s"],
        _observation([{0}]),
        _observation([{0}]),
        [["ot"]],
        [["os"]],
        [0.0],
        [0],
        [[0]],
        [["tt"]],
        [["ts"]],
    )
    with pytest.raises(dataclasses.FrozenInstanceError):
        ab.out_t = []
    assert ab.level(True) == (ab.obs_s, ["s"], [["os"]], [["ts"]])
    assert ab.level(False) == (ab.obs_t, ["t"], [["ot"]], [["tt"]])


# ---------------------------------------------------------------------------
# Out(c, θ)
# ---------------------------------------------------------------------------


def test_out_row_unions_the_entry_cells_and_fails_where_it_must():
    mask = [0b011, 0b100, 0b000, 0b1000]
    fail = [False, False, True, False]
    term_of = {0: 10, 1: 11, 2: 12}  # rest cell 3 has no terminal cell
    pairs = [(0, 0), (0, 1), (1, 2), (3, 3), (4, 0)]
    row = syn._out_row(5, pairs, [False, False, False, False, True], mask, fail, term_of)
    assert row == [frozenset({10, 11, 12}), syn.FAIL, syn.FAIL, syn.FAIL, syn.FAIL]
    # 1: reaches failure; 2: enters nowhere; 3: rests off every terminal cell; 4: fails first.


@pytest.mark.parametrize("theta", [-math.pi / 2, -math.pi / 2 + 0.6, -0.2, -2.5])
def test_out_of_terminal_cells_is_their_forward_projection(theta):
    task = geo.peg_in_hole()
    space = build_free_space(task)
    goal = Polygon(task.goal)
    h_t, _ = syn.default_resolution(task, space)
    terminals, splits = syn.terminal_cells(space, goal, h_t)
    cx = pj.build_complex(space, theta, task.eps_v, goal, splits=splits)
    index = syn._CellIndex(terminals)
    t_geoms = [c.geom for c in terminals]
    import numpy as np

    row, _ = syn._direction_out(cx, index, np.array(t_geoms, dtype=object), np.array([], dtype=object), [], None)
    rest_term = {}
    for c, g in enumerate(t_geoms):
        fp = pj.forward_project(cx, g, at_rest_on_boundary=True)
        if not fp.reached or fp.may_escape or fp.may_not_stop or fp.unmodelled:
            want = syn.FAIL
        else:
            ks = index.of_rest(fp.rest)
            want = syn.FAIL if any(k is None for k in ks) else frozenset(ks)
        rest_term[c] = want
        assert row[c] == want, c
    assert any(v is not syn.FAIL for v in rest_term.values())


def test_a_start_piece_enters_at_the_walls_its_sweep_meets():
    floor = Obstacle(((-5, -1), (5, -1), (5, 0), (-5, 0)), 0.25)
    task = Task(
        "floor",
        None,
        (floor,),
        (-5, -1, 5, 5),
        ((0, 1), (1, 1), (1, 2)),
        ((-1, 0), (1, 0), (1, 0.1), (-1, 0.1)),
        0.1,
        0.05,
        0.25,
    )
    space = build_free_space(task)
    cx = pj.build_complex(space, -math.pi / 2, 0.05, Polygon(task.goal))
    contacts = syn._ContactIndex(cx)
    piece = box(0, 1, 1, 2)
    sweeps = syn._sweeps([syn.Cell("area", piece, False)], -math.pi / 2, 0.05, 20.0)
    import numpy as np

    pairs = contacts.entries(np.array([piece], dtype=object), False, sweeps)
    entered = {v for _, v in pairs}
    assert entered and all(cx.cells[v].kind != pj.FACE for v in entered)
    # Straight down from x in [0, 1]: the floor below it, not its far ends.
    xs = [cx.cells[v].geom.bounds for v in entered]
    assert all(b[1] == 0.0 and b[3] == 0.0 for b in xs)
    assert all(b[2] > -0.2 and b[0] < 1.2 for b in xs)
    assert min(b[0] for b in xs) <= 0.0 and max(b[2] for b in xs) >= 1.0
    # Resting on a wall: the contact cells it meets, and no sweep.
    wall = Point(0.5, 0.0)
    resting = {v for _, v in contacts.entries(np.array([wall], dtype=object), True, [])}
    assert resting == {v for v in cx.locate(wall) if cx.cells[v].kind != pj.FACE}


# ---------------------------------------------------------------------------
# Phases of synthesize
# ---------------------------------------------------------------------------


def test_stop_check_raises_on_cancel_and_on_time():
    termination = Termination.after(60.0)
    check = syn._stop_check(termination)
    check()
    termination.cancel()
    with pytest.raises(syn._Stop) as e:
        check()
    assert e.value.status is PlanStatus.ABORTED and e.value.reason == "cancelled"
    with pytest.raises(syn._Stop) as e:
        syn._stop_check(Termination(time.monotonic() - 1.0, limit=1.0))()
    assert e.value.status is PlanStatus.TIMEOUT and e.value.reason == "time limit of 1 s reached"


def test_geometry_phase_pieces_tile_the_start_region_and_are_bounded():
    task = geo.load_example("lmt-fig17-sensing")
    space = build_free_space(task)
    stats, reports = {}, []
    cells = syn._geometry_phase(task, space, stats, reports.append, time.monotonic(), 1.0)
    region = syn.start_region_of(task, space)
    assert len(cells.starts) <= syn.MAX_START_PIECES
    assert sum(c.geom.area for c in cells.starts) == pytest.approx(region.area, rel=1e-9)
    assert stats["start_pieces"] == len(cells.starts) and stats["directions"] == len(cells.directions)
    assert [r.phase for r in reports] == ["geometry"]


def test_in_sets_read_the_model_through_the_variable_names():
    terminals = [syn.Cell("interval", None, g) for g in (True, False, False)]
    model = {syn.SmtVar.name("in", 1, 2), syn.SmtVar.name("in", 2, 1), syn.SmtVar.name("done", 1, 2), "junk"}
    assert syn._in_sets(3, model, terminals) == {0: {0}, 1: {2}, 2: {1}}


# ---------------------------------------------------------------------------
# Tolerances as parameters
# ---------------------------------------------------------------------------


def test_every_named_tolerance_is_in_the_table_with_a_unit():
    doc = tolerances.__doc__
    names = [n for n in vars(tolerances) if n.isupper()]
    rows = dict(re.findall(r"^([A-Z][A-Z_]+)\s+(frame|rad|relative|time)\s", doc, re.M))
    assert set(names) == set(rows), set(names) ^ set(rows)


def test_candidate_directions_merge_within_their_tolerance():
    space = build_free_space(geo.peg_in_hole())
    fine = syn.candidate_directions(space, 0.1, 8, 0.05)
    coarse = syn.candidate_directions(space, 0.1, 8, 0.05, tol=0.3)
    assert len(coarse) < len(fine)
    assert all(b - a > 0.3 for a, b in zip(coarse[:-1], coarse[1:]))
    assert all(b - a > tolerances.DIRECTION_RESOLUTION for a, b in zip(fine[:-1], fine[1:]))
    # Without a grid, only the critical intervals wider than tol have a representative.
    assert syn.candidate_directions(space, 0.1, 0, 0.05)
    assert syn.candidate_directions(space, 0.1, 0, 0.05, tol=7.0) == []


def test_convexity_tests_take_their_tolerance():
    from finemotion.core.geometry import convex_pieces

    dent = [(0, 0), (2, 0), (2, 2), (1, 2 - 1e-7), (0, 2)]  # hull larger by 1e-7
    assert not syn._is_convex(Polygon(dent))
    assert syn._is_convex(Polygon(dent), tol=1e-6)
    assert len(convex_pieces(dent)) > 1 and len(convex_pieces(dent, tol=1e-6)) == 1


def test_terminal_cells_and_observation_sets_take_their_tolerances():
    task = geo.peg_in_hole()
    space = build_free_space(task)
    shrunk = Polygon(task.goal).buffer(-1e-8, join_style="mitre")  # 1e-8 off the walls it lies on
    cells, _ = syn.terminal_cells(space, shrunk, 0.5)
    strict, _ = syn.terminal_cells(space, shrunk, 0.5, tol=0.0)
    assert [c.geom.wkb for c in cells] == [c.geom.wkb for c in strict]
    assert 0 == sum(c.in_goal for c in strict) < sum(c.in_goal for c in cells)
    obs = syn.observation_sets(cells[:6], 0.2)
    wide = syn.observation_sets(cells[:6], 0.2, tol=1.0)
    assert sum(map(len, wide.face_sets)) > sum(map(len, obs.face_sets))
