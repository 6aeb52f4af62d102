"""Adversarial regression tests: strategies that an earlier checker certified although they fail.

Each test builds a valid task and a strategy that the checker once
certified although it fails: the closed-loop simulator (or one hand-made
execution through the robot-side ``Executor`` from a legitimate start, with
sensing error ≤ ε_c and a constant control error inside ±ε_v) does not reach
the goal.  The tests assert the property "certified ⇒ every execution
succeeds", so each would fail again if its hole reopened.

The holes: (1) wall/corner pieces and stopping places outside the workspace
box; (2) overlapping equal-rank wall pieces ending at the same point counted
as each other's continuation; (3) ε_c = 0: the executor's float region lookup
(tolerance 0) disagreed with the exact recognition; (3b) the same with
ε_c = 1e-6 > 0 on a task shifted by 4e5 (tolerances relative to ε_c, rounding
relative to the coordinates).  The last test is a resource bound: hostile
policy regions made the checker's candidate index allocate a grid with
~1e13 cells; it must now answer within a small memory cap.
"""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

from finemotion.executor import Executor
from finemotion.core.closedloop import simulate_strategy
from tests.holes import E, P, certified, load, poly, run_once

ROOT = Path(__file__).resolve().parent.parent


# ---------------------------------------------------------------------------
# Finding 1: wall and corner pieces (and stopping places) are never confined
# to the workspace box.  Area pieces are (Geometry.free_polygon), but
# check_segment / check_corner / in_target do not look at the box, and the
# goal polygon may extend beyond the workspace (only goal ∩ workspace must
# have area).  A slide that leaves the workspace along a C-surface that
# extends past it is certified.
# ---------------------------------------------------------------------------

ESCAPE_TASK = {
    "name": "escape-along-wall",
    # Floor y <= 0 from x = -5 to 13 and a wall at x = 12: both reach past the workspace.
    "obstacles": [{"points": [P(-5, -2), P(13, -2), P(13, 5), P(12, 5), P(12, 0), P(-5, 0)], "friction": 0.1}],
    "workspace": {"min": P(0, -1), "max": P(10, 10)},
    "start": poly([(1, 2), (3, 2), (3, 4), (1, 4)]),
    "goal": poly([(8, 0), (14, 0), (14, 2), (8, 2)]),  # goal ∩ workspace = [8,10]×[0,2]
    "uncertainty": {"position": 0.1, "velocityAngle": 0.05},
    "friction": 0.1,
    "options": {"maxMotions": 2},
}
ESCAPE_STRATEGY = {
    "formatVersion": "1",
    "assumptions": {"positionUncertainty": 0.1},
    "levels": [
        {
            "level": 1,
            "subgoal": {"areas": [{"exterior": poly([(1, 2), (3, 2), (3, 4), (1, 4)])}]},
            "policy": [
                {
                    "observation": [{"exterior": poly([(0, 1), (4, 1), (4, 5), (0, 5)])}],
                    "direction": -math.pi / 4,
                    "predicate": {"kind": "PREDICATE_KIND_STICK"},
                    "consistentCells": [0],
                    "witness": {
                        "pieces": [
                            {"points": [E(1, 0), E(8, 0), E(3, 4), E(1, 4)], "rank": 3},  # free flight onto the floor
                            {"points": [E(1, 0), E(12, 0)], "rank": 2},  # slide right: passes x = 10 (the box edge)
                            {"points": [E(12, 0)], "rank": 1},  # sticks in the corner (12, 0), outside the workspace
                        ]
                    },
                }
            ],
        }
    ],
}


def test_slide_out_of_the_workspace_is_not_certified():
    task = load(ESCAPE_TASK)
    if certified(task, ESCAPE_STRATEGY):
        rep = simulate_strategy(task, ESCAPE_STRATEGY, Executor, 50)
        assert rep.successes == rep.runs, [f.reason for f in rep.failures[:3]]  # observed: 0/50, all 'escaped'


# ---------------------------------------------------------------------------
# Finding 2: overlapping wall pieces of equal rank that end at the same point
# q of a straight wall are each other's "continuation" (WitnessCheck._continues
# accepts any collinear piece with an endpoint at q, including one lying
# *behind* q; step_ok allows equal ranks between progressive pieces), so the
# slide past q is never analysed.  Here it slides to the workspace edge.
# ---------------------------------------------------------------------------

CORNER_TASK = {
    "name": "floor-and-left-wall",
    "obstacles": [{"points": [P(0, 0), P(10, 0), P(10, 1), P(2, 1), P(2, 10), P(0, 10)], "friction": 0.1}],
    "workspace": {"min": P(0, 0), "max": P(10, 10)},
    "start": poly([(3, 4), (5, 4), (4.5, 3)]),
    "goal": poly([(2, 1), (3, 1), (3, 2), (2, 2)]),
    "uncertainty": {"position": 0.1, "velocityAngle": 0.05},
    "friction": 0.1,
    "options": {"maxMotions": 1},
}
OVERLAP_STRATEGY = {
    "formatVersion": "1",
    "assumptions": {"positionUncertainty": 0.1},
    "levels": [
        {
            "level": 1,
            "subgoal": {"areas": [{"exterior": poly([(3, 4), (5, 4), (4.5, 3)])}]},
            "policy": [
                {
                    "observation": [{"exterior": poly([(2, 2), (6, 2), (6, 5), (2, 5)])}],
                    "direction": -math.pi / 4,  # away from the goal: slides right along the floor to x = 10
                    "predicate": {"kind": "PREDICATE_KIND_STICK"},
                    "consistentCells": [0],
                    "witness": {
                        "pieces": [
                            {"points": [E(3, 4), E("27/5", 1), E("35/4", 1), E(5, 4)], "rank": 3},
                            {"points": [E("27/5", 1), E("35/4", 1)], "rank": 2},
                            {"points": [E(6, 1), E("35/4", 1)], "rank": 2},  # "continues" the first at (35/4, 1)
                        ]
                    },
                }
            ],
        }
    ],
}


def test_equal_rank_wall_pieces_ending_together_do_not_continue_a_slide():
    task = load(CORNER_TASK)
    if certified(task, OVERLAP_STRATEGY):
        rep = simulate_strategy(task, OVERLAP_STRATEGY, Executor, 50)
        assert rep.successes == rep.runs, [f.reason for f in rep.failures[:3]]  # observed: 0/50, 'escaped'


# ---------------------------------------------------------------------------
# Finding 3: with ε_c = 0 the executor's boundary tolerance is 1e-8·0 = 0 and
# its float point-in-polygon test (crossing number with a rounded division)
# counts points lying ~4e-17 *outside* a region as inside; the checker's
# recognition ball for ε_c = 0 is the single point (0, 0), no padding, exact.
# A region Q2 put first, whose edge passes just outside the start vertex
# (6, 4), is proved unreachable from the start triangle (its one cell is a
# dummy start cell in the goal), yet the executor picks it at (6, 4).
# ---------------------------------------------------------------------------

Q2_A = (4.426785231624287, 2.6336448746220595)
Q2_B = (8.42243006713475, 6.103908382144508)
Q2_C = (3.4267852316242866, 7.103908382144508)
ZERO_EPS_TASK = dict(
    CORNER_TASK,
    name="zero-eps-rounding",
    start=poly([(6, 4), (8, 4), (7, 2.5)]),
    uncertainty={"position": 0.0, "velocityAngle": 0.05},
)
ZERO_EPS_HONEST = {
    "formatVersion": "1",
    "assumptions": {"positionUncertainty": 0.0},
    "levels": [
        {
            "level": 1,
            "subgoal": {"areas": [{"exterior": poly([(6, 4), (8, 4), (7, 2.5)])}]},
            "policy": [
                {
                    "observation": [{"exterior": poly([(5, 2), (9, 2), (9, 5), (5, 5)])}],
                    "direction": -3 * math.pi / 4,  # down-left: floor, slide left, stick in the corner (2, 1)
                    "predicate": {"kind": "PREDICATE_KIND_STICK"},
                    "consistentCells": [0],
                    "witness": {
                        "pieces": [
                            {"points": [E("9/4", 1), E(6, 1), E(8, 4), E(6, 4)], "rank": 3},
                            {"points": [E(2, 1), E(6, 1)], "rank": 2},
                            {"points": [E(2, 1)], "rank": 1},
                        ]
                    },
                }
            ],
        }
    ],
}


def zero_eps_mutant() -> dict:
    """The honest strategy plus a region Q2, put first, commanding nearly straight down.

    Q2 is proved for one cell only, a small dummy start cell in the goal
    (observed through Q2's second area), where falling straight down sticks
    in the goal; its first area, the triangle A-B-C, is exactly disjoint from
    the start triangle, so recognition proves no start state observed in it.
    (Q2 lists a consistent cell so that ``finemotion verify`` does not rebuild
    an empty list: the CLI certifies this file too.)
    """
    s = copy.deepcopy(ZERO_EPS_HONEST)
    lv = s["levels"][0]
    lv["subgoal"]["areas"].append({"exterior": poly([(2.2, 1.2), (2.4, 1.2), (2.2, 1.4)])})
    lv["policy"].insert(
        0,
        {
            "observation": [
                {"exterior": poly([Q2_A, Q2_B, Q2_C])},
                {"exterior": poly([(2.1, 1.1), (2.5, 1.1), (2.5, 1.5), (2.1, 1.5)])},
            ],
            "direction": -95 * math.pi / 180,  # nearly straight down: sticks on the floor where it lands
            "predicate": {"kind": "PREDICATE_KIND_STICK"},
            "consistentCells": [1],
            "witness": {
                "pieces": [
                    {"points": [E("2.1", 1), E("2.4", 1), E("2.4", "1.4"), E("2.2", "1.4")], "rank": 3},
                    {"points": [E(2, 1), E("2.4", 1)], "rank": 2},
                    {"points": [E(2, 1)], "rank": 1},
                ]
            },
        },
    )
    return s


def test_zero_eps_honest_strategy_is_certified_and_works():
    task = load(ZERO_EPS_TASK)
    assert certified(task, ZERO_EPS_HONEST)
    assert run_once(task, ZERO_EPS_HONEST, (6.0, 4.0), 0.0)[0]


def test_zero_eps_region_just_outside_a_start_is_not_certified():
    task = load(ZERO_EPS_TASK)
    mutant = zero_eps_mutant()
    if certified(task, mutant):
        # The start vertex (6, 4) is exactly outside Q2 (cross product −3.9e-17), but:
        ex = Executor(mutant)
        ex.start((6.0, 4.0))
        assert ex.region is ex.strategy.levels[0].policy[0]  # the executor picked Q2
        ok, why = run_once(task, mutant, (6.0, 4.0), 0.0)
        assert ok, why  # observed: done at (≈5.74, 1) on the floor, outside the goal


# ---------------------------------------------------------------------------
# Finding 3b: the same hole with ε_c > 0 (1e-6) and the strategy's honest
# positionUncertainty = ε_c, on the task shifted by 4e5 (within the
# documented 2^20 length units).  The executor's boundary tolerance is
# 1e-8·ε_c = 1e-14 and recognition pads by ε_c·1e-6 = 1e-12, but the float
# crossing test at |x| = 4e5 rounds by up to ulp/2 ≈ 2.9e-11: an observation
# within ε_c of the start vertex (400008, 400004) and exactly outside Q2
# (its edge is ~1e-11 beyond the checker's recognition ball) is counted
# inside Q2.  Neither tolerance is relative to the coordinates' magnitude.
# ---------------------------------------------------------------------------

SHIFT = 400000.0
BIG_EPS = 1e-6
BIG_Q2 = (
    (400007.8086592076, 400004.4619401489),
    (400008.1913426402, 400003.5380606164),
    (400009.0000009239, 400004.00000038266),
)
BIG_START = (400008.0, 400004.0)
BIG_OBSERVATION = (400008.0000009239, 400004.00000038266)


def _sh(pts):
    return [(x + SHIFT, y + SHIFT) for x, y in pts]


def _shift_strategy(s: dict) -> dict:
    from fractions import Fraction

    s = copy.deepcopy(s)
    s["assumptions"]["positionUncertainty"] = BIG_EPS
    for lv in s["levels"]:
        for a in lv["subgoal"]["areas"]:
            a["exterior"] = poly(_sh([(q["x"], q["y"]) for q in a["exterior"]["points"]]))
        for pol in lv["policy"]:
            for a in pol["observation"]:
                a["exterior"] = poly(_sh([(q["x"], q["y"]) for q in a["exterior"]["points"]]))
            for pc in pol["witness"]["pieces"]:
                pc["points"] = [
                    {"x": str(Fraction(q["x"]) + Fraction(SHIFT)), "y": str(Fraction(q["y"]) + Fraction(SHIFT))}
                    for q in pc["points"]
                ]
    return s


BIG_TASK = dict(
    ZERO_EPS_TASK,
    name="shifted-small-eps",
    obstacles=[
        {
            "points": [P(x + SHIFT, y + SHIFT) for x, y in [(0, 0), (10, 0), (10, 1), (2, 1), (2, 10), (0, 10)]],
            "friction": 0.1,
        }
    ],
    workspace={"min": P(SHIFT, SHIFT), "max": P(SHIFT + 10, SHIFT + 10)},
    start=poly(_sh([(6, 4), (8, 4), (7, 2.5)])),
    goal=poly(_sh([(2, 1), (3, 1), (3, 2), (2, 2)])),
    uncertainty={"position": BIG_EPS, "velocityAngle": 0.05},
)


def big_shift_mutant() -> dict:
    s = zero_eps_mutant()
    # A dummy cell with binary coordinates, so that it shifts exactly.
    s["levels"][0]["subgoal"]["areas"][1] = {"exterior": poly([(2.25, 1.25), (2.375, 1.25), (2.25, 1.375)])}
    s = _shift_strategy(s)
    s["levels"][0]["policy"][0]["observation"][0]["exterior"] = poly(BIG_Q2)
    return s


def test_shifted_task_small_eps_region_lookup_is_sound():
    from fractions import Fraction

    task = load(BIG_TASK)
    mutant = big_shift_mutant()
    d2 = sum((Fraction(a) - Fraction(b)) ** 2 for a, b in zip(BIG_OBSERVATION, BIG_START))
    assert d2 <= Fraction(BIG_EPS) ** 2  # a legitimate observation of the start vertex
    if certified(task, mutant):
        ex = Executor(mutant)
        ex.start(BIG_OBSERVATION)
        assert ex.region is ex.strategy.levels[0].policy[0]  # the executor picked Q2
        ok, why = run_once(task, mutant, BIG_START, 0.0, first_observation=BIG_OBSERVATION)
        assert ok, why  # observed: done on the floor near (400007.7, 400001), outside the goal


# ---------------------------------------------------------------------------
# Resource finding: _BoxIndex sizes its grid by the *median* box span and then
# enumerates every grid cell every box covers.  Three 1e-7-wide observation
# triangles next to one ordinary region make the grid cell 1e-6 wide and the
# ordinary region cover ~1.6e13 cells: unbounded memory and time in check().
# ---------------------------------------------------------------------------


def test_tiny_observation_regions_do_not_blow_up_the_checker():
    code = textwrap.dedent(f"""
        import json, math, resource, sys, time
        sys.path.insert(0, {str(ROOT)!r})
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))
        from tests.test_redteam_findings import ESCAPE_TASK, ESCAPE_STRATEGY, poly, load
        from finemotion.core.certify import check
        import copy
        s = copy.deepcopy(ESCAPE_STRATEGY)
        def tiny(x):
            return {{"observation": [{{"exterior": poly([(x, 9), (x + 1e-7, 9), (x, 9 + 1e-7)])}}],
                    "direction": -math.pi / 4, "consistentCells": []}}
        s["levels"][0]["policy"] += [tiny(5), tiny(6), tiny(7)]
        t = time.monotonic()
        cert = check(load(ESCAPE_TASK), s, timeout=10)
        print(json.dumps({{"seconds": time.monotonic() - t,
                          "errors": [o.detail for o in cert.obligations if "MemoryError" in o.detail]}}))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert not res["errors"] and res["seconds"] < 5, res
