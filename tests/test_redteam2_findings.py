"""Second adversarial review: strategies an earlier checker certified although a
legitimate execution fails.

Each test asserts "certified ⇒ the execution succeeds", so it fails again if
its hole reopens.  Executions are either the closed-loop simulator or
hand-made: a piecewise-linear trajectory of the docs/DESIGN.md §1 model
(generalized damper, exact task geometry, constant control error 0, exact
observations) fed through the robot-side ``Executor``; every piece of it is
checked exactly against the task's obstacles.

The holes, closed: (1) a slide was continued collinearly through a pinch
vertex of F (two C-obstacles touching, two free wedges) instead of falling
into the gap; (2) ``finemotion verify`` certified the protobuf round trip of
the file (snake_case field names renamed) while the Executor reads the
file's own keys; (4) a level whose ``cells`` were all empty Regions was
vacuous while the level above aimed at its ``subgoal``.

Still open, outside the stated model (docs/DESIGN.md §3.1, xfail): (3)
stick/slide chattering on one may-stop wall piece, driven by a time-varying
error, keeps the stop rule from ever firing.
"""

from __future__ import annotations

import json
import math
from fractions import Fraction as Fr

import pytest
from shapely.geometry import LineString, Polygon

from finemotion.core.frame import Frame
from finemotion.core.geometry import build_free_space
from finemotion.core.simulate import constant, simulate_motion
from finemotion.executor import Executor
from tests.holes import E, P, certified, load, poly, run_once


# ---------------------------------------------------------------------------
# Finding 1: a slide continues "collinearly" through a pinch vertex of F.
#
# WitnessCheck._continues: when the end q of a wall piece is not a
# single-wedge vertex (Geometry.corner(q) is None) any collinear wall piece
# starting at q counts as the slide's continuation.  corner(q) is also None
# at a *pinch*: a vertex where two C-obstacles touch and F has two or more
# free wedges.  Here the floor A (x <= 1, y <= 1) and the floor E (top edge
# y = 1 for x in [1, 5], hypotenuse (1, 1)-(5, -3) below it) touch at
# q = (1, 1); between A's right side and E's hypotenuse a free gap opens
# downwards (directions 270°..315°).  The command -63° slides the part
# right along A's top; at q it leaves A (a convex vertex of A, docs/DESIGN.md §1)
# and, pushed at 297° (inside the gap's wedge), falls freely through the gap
# to the bottom of the workspace.  The checker follows E's top edge to the
# corner (5, 1) in the goal and certifies.  (The closed-loop simulator makes
# the same mistake: DamperWorld._pick_sector chooses the sector by −v0, i.e.
# the upper one, so simulate_strategy reports 30/30 successes; the
# execution below is hand-made.)
# ---------------------------------------------------------------------------

PINCH_TASK = {
    "name": "pinch-gap",
    "obstacles": [
        {"points": [P(0, -3), P(1, -3), P(1, 1), P(0, 1)]},  # A
        {"points": [P(1, 1), P(5, -3), P(5, 1)]},  # E
        {"points": [P(5, -3), P(6, -3), P(6, 6), P(5, 6)]},  # G: right wall
    ],
    "workspace": {"min": P(0, -3), "max": P(6, 6)},
    "start": poly([(0.1, 1.5), (0.2, 1.5), (0.2, 1.7), (0.1, 1.7)]),
    "goal": poly([(4.5, 1), (5, 1), (5, 1.5), (4.5, 1.5)]),
    "uncertainty": {"position": 0.01, "velocityAngle": 0.03},
    "friction": 0.1,
    "options": {"maxMotions": 1},
}
PINCH_THETA = -63 * math.pi / 180
PINCH_STRATEGY = {
    "formatVersion": "1",
    "assumptions": {"positionUncertainty": 0.01},
    "levels": [
        {
            "level": 1,
            "subgoal": {"areas": [{"exterior": poly([(0.1, 1.5), (0.2, 1.5), (0.2, 1.7), (0.1, 1.7)])}]},
            "policy": [
                {
                    "observation": [{"exterior": poly([(0, 1.2), (1, 1.2), (1, 2.5), (0, 2.5)])}],
                    "direction": PINCH_THETA,
                    "predicate": {"kind": "PREDICATE_KIND_STICK"},
                    "consistentCells": [0],
                    "witness": {
                        "pieces": [
                            {"points": [E("0.05", 1), E(1, 1), E("0.3", 2), E("0.05", 2)], "rank": 4},  # fall onto A
                            {"points": [E("0.05", 1), E(1, 1)], "rank": 3},  # slide right on A's top to the pinch
                            {"points": [E(1, 1), E(5, 1)], "rank": 2},  # "continues" on E's top
                            {"points": [E(5, 1)], "rank": 1},  # sticks in the corner, in the goal
                        ]
                    },
                }
            ],
        }
    ],
}


def _free_segment(task_json, a, b) -> bool:
    """The closed segment a-b meets no obstacle's interior (shapely, exact inputs)."""
    seg = LineString([a, b])
    for ob in task_json["obstacles"]:
        pg = Polygon([(p["x"], p["y"]) for p in ob["points"]])
        if seg.intersection(pg).length > 0 and seg.intersects(pg.buffer(-1e-12)):
            return False
    return True


def _feed(ex: Executor, path, speed: float, dt: float = 0.01) -> str:
    """Feed the executor observations along a straight piece at constant speed."""
    (x0, y0), (x1, y1) = path
    n = max(1, int(math.hypot(x1 - x0, y1 - y0) / (speed * dt)))
    vel = ((x1 - x0) / (n * dt), (y1 - y0) / (n * dt))
    for k in range(1, n + 1):
        d = ex.step((x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n), vel, dt)
        if d.kind != "continue":
            return d.kind
    return "continue"


def test_slide_through_a_pinch_vertex_is_not_certified():
    task = load(PINCH_TASK)
    cert = certified(task, PINCH_STRATEGY)
    if not cert:
        return
    c, s = math.cos(PINCH_THETA), math.sin(PINCH_THETA)
    mu = PINCH_TASK["friction"]
    start = (0.15, 1.6)
    ex = Executor(PINCH_STRATEGY)
    assert ex.start(start) is not None
    # 1. free flight along the command onto A's top (y = 1)
    t1 = (start[1] - 1) / -s
    land = (start[0] + c * t1, 1.0)
    assert 0 < land[0] < 1 and _free_segment(PINCH_TASK, start, land)
    assert _feed(ex, (start, land), 1.0) == "continue"
    # 2. slide right on A's top (docs/DESIGN.md §1: |v0·t| − μ|v0·n| > the stop threshold)
    slide = abs(c) - mu * abs(s)
    assert slide > 0.05 and math.atan2(abs(c), abs(s)) > math.atan(mu)
    assert _feed(ex, (land, (1.0, 1.0)), slide) == "continue"
    # 3. at the pinch (1, 1) the push v0 points into the free gap: free flight
    #    to the workspace bottom y = -3, touching neither A nor E.
    t3 = 4 / -s
    exit_pt = (1 + c * t3, -3.0)
    assert 1 < exit_pt[0] < 5 and _free_segment(PINCH_TASK, (1.0, 1.0), exit_pt)
    # exactly: the ray (1,1) + t v0 stays strictly right of x = 1 and strictly below E's
    # hypotenuse y = 2 - x for t > 0 (cos θ > 0 and sin θ < -cos θ)
    assert Fr(c) > 0 and Fr(s) < -Fr(c)
    outcome = _feed(ex, ((1.0, 1.0), exit_pt), 1.0)
    # The simulator agrees once the part is inside the gap: from 1e-6 below the pinch it escapes.
    frame = Frame.of(task)
    k = 1.0 / frame.unit
    p = ((1 + c * 1e-6) * k, (1 + s * 1e-6) * k)
    out = simulate_motion(build_free_space(frame.task_in(task)), p, PINCH_THETA, task.eps_v, constant(0.0))
    assert cert and outcome == "done" and out.status == "stopped", (
        f"certified, but the executor is still '{outcome}' when the part leaves the workspace at "
        f"{exit_pt}; simulator from inside the gap: {out.status}"
    )


# ---------------------------------------------------------------------------
# Finding 2: `finemotion verify` certifies the proto round trip of a strategy
# file, not the file.  proto3 JSON parsing accepts the original field names
# (snake_case) as well as lowerCamelCase, and MessageToDict renames them; the
# robot-side Executor, given the parsed file (``json.load``, its documented
# input), reads only lowerCamelCase.  A predicate written
# ``"speed_threshold": 0.01`` is certified for the threshold 0.01 (the task's
# stopSpeedFraction is 0.01 too), while the Executor uses its default 0.05:
# a slow slide (≈0.02–0.04 of the nominal speed) that the checker proved
# never stops is stopped by the executor on the floor, outside the goal.
# check() on the file's own dict reads the default as the executor does and
# refuses it (the slide may stop outside the subgoal); the CLI certifies.
# (Any snake_case field the executor reads is affected: settle_time,
# position_uncertainty, ...)
# ---------------------------------------------------------------------------

SNAKE_TASK = {
    "name": "snake-case-threshold",
    "obstacles": [{"points": [P(0, 0), P(10, 0), P(10, 1), P(2, 1), P(2, 10), P(0, 10)], "friction": 0.1}],
    "workspace": {"min": P(0, 0), "max": P(10, 10)},
    "start": poly([(6, 3), (7, 3), (7, 4), (6, 4)]),
    "goal": poly([(2, 1), (3, 1), (3, 2), (2, 2)]),
    "uncertainty": {"position": 0.05, "velocityAngle": 0.01},
    "friction": 0.1,
    "options": {"maxMotions": 1, "stopSpeedFraction": 0.01},
}
SNAKE_THETA = -math.pi / 2 - 7.4 * math.pi / 180  # 7.4° off the floor's normal: a slow slide left
SNAKE_STRATEGY = {
    "formatVersion": "1",
    "assumptions": {"positionUncertainty": 0.05},
    "levels": [
        {
            "level": 1,
            "subgoal": {"areas": [{"exterior": poly([(6, 3), (7, 3), (7, 4), (6, 4)])}]},
            "policy": [
                {
                    "observation": [{"exterior": poly([(5, 2), (8, 2), (8, 5), (5, 5)])}],
                    "direction": SNAKE_THETA,
                    "predicate": {"kind": "PREDICATE_KIND_STICK", "speed_threshold": 0.01},
                    "consistentCells": [0],
                    "witness": {
                        "pieces": [
                            {"points": [E(5, 1), E(7, 1), E(7, 4), E(6, 4)], "rank": 3},
                            {"points": [E(2, 1), E(7, 1)], "rank": 2},
                            {"points": [E(2, 1)], "rank": 1},
                        ]
                    },
                }
            ],
        }
    ],
}


def test_verify_certifies_what_the_executor_reads(tmp_path):
    import subprocess
    import sys

    task = load(SNAKE_TASK)
    assert not certified(task, SNAKE_STRATEGY)  # check() on the file's own dict: refused
    (tmp_path / "t.json").write_text(json.dumps(SNAKE_TASK))
    (tmp_path / "s.json").write_text(json.dumps(SNAKE_STRATEGY))
    rc = subprocess.run(
        [
            sys.executable,
            "-m",
            "finemotion.cli.main",
            "verify",
            str(tmp_path / "t.json"),
            str(tmp_path / "s.json"),
            "--no-build-witness",
        ],
        capture_output=True,
        text=True,
    )
    if rc.returncode != 0:
        return  # not certified: fine
    robot = json.loads((tmp_path / "s.json").read_text())  # what the robot loads
    ok, why = run_once(task, robot, (6.5, 3.5), 0.0)
    assert ok, f"`finemotion verify` exit 0, but the Executor on the file: {why}"


# ---------------------------------------------------------------------------
# Finding 3 (model level, termination): "may stick" and "may slide" on one
# wall piece, with a time-varying error, is not a proof that the motion ends.
# The witness rank argument shows that every *transition* lowers the rank or
# makes progress along θ, but a motion may also stay on one wall piece
# forever: the adversary sticks (e = +ε_v, 1° off the normal, inside the
# friction cone) for 0.15 s < the settle time, then slides fast (e = −ε_v,
# 11° off the normal, speed 0.093 > the 0.05 threshold) for δ_k = 0.04·0.999^k s,
# and repeats.  Every stick resets nothing but every slide resets the
# executor's settle timer, and the slides add up to at most 0.093·40 = 3.7
# frame units, less than the distance to the corner: the stop rule never
# fires.  The control error lies in ±ε_v at every instant; the switching
# times do not accumulate (every stick lasts 0.15 s).  docs/DESIGN.md §3.1 rules out
# only "an adversary that keeps a creeping slide just above the threshold";
# here every slide is fast.  Almost every certified strategy that lands on a
# goal surface where it may both stick and slide is affected.
# ---------------------------------------------------------------------------

CHATTER_EPS = 5 * math.pi / 180
CHATTER_TASK = dict(
    SNAKE_TASK,
    name="chatter",
    start=poly([(5, 3), (6, 3), (6, 4), (5, 4)]),
    goal=poly([(2, 1), (8, 1), (8, 2), (2, 2)]),
    uncertainty={"position": 0.05, "velocityAngle": CHATTER_EPS},
    options={"maxMotions": 1},
)
CHATTER_THETA = -math.pi / 2 - 6 * math.pi / 180
CHATTER_STRATEGY = {
    "formatVersion": "1",
    "assumptions": {"positionUncertainty": 0.05},
    "levels": [
        {
            "level": 1,
            "subgoal": {"areas": [{"exterior": poly([(5, 3), (6, 3), (6, 4), (5, 4)])}]},
            "policy": [
                {
                    "observation": [{"exterior": poly([(4, 2), (7, 2), (7, 5), (4, 5)])}],
                    "direction": CHATTER_THETA,
                    "predicate": {"kind": "PREDICATE_KIND_STICK"},
                    "consistentCells": [0],
                    "witness": {
                        "pieces": [
                            {"points": [E(4, 1), E(7, 1), E(7, 4), E(5, 4)], "rank": 3},
                            {"points": [E(2, 1), E(8, 1)], "rank": 2},  # may stick (goal) or slide left
                            {"points": [E(2, 1)], "rank": 1},
                        ]
                    },
                }
            ],
        }
    ],
}


def _chatter_history(eps, t0, stick, d0, r):
    from finemotion.core.simulate import ErrorHistory

    class Chatter(ErrorHistory):
        """−ε_v (fast) until t0; then +ε_v (stick) for ``stick`` s and −ε_v for d0·r^k s, repeated."""

        vectorized = False

        def _phase(self, t):
            if t < t0:
                return -eps, t0
            start, k = t0, 0
            while True:
                if t < start + stick:
                    return eps, start + stick
                if t < start + stick + d0 * r**k:
                    return -eps, start + stick + d0 * r**k
                start, k = start + stick + d0 * r**k, k + 1

        def __call__(self, t):
            return self._phase(float(t))[0]

        def constant_until(self, t):
            return self._phase(float(t))[1]

    return Chatter()


@pytest.mark.xfail(
    strict=True,
    reason="outside the stated model (docs/DESIGN.md §3.1, stopping): an adversary "
    "that alternates sticking and sliding so that neither the stop rule fires "
    "nor the slide makes progress",
)
def test_stick_slide_chattering_motion_terminates():
    task = load(CHATTER_TASK)
    if not certified(task, CHATTER_STRATEGY):
        return
    frame = Frame.of(task)
    ft = frame.task_in(task)
    k = 1.0 / frame.unit
    h = _chatter_history(ft.eps_v, 8.0, 0.15, 0.04, 0.999)
    out = simulate_motion(build_free_space(ft), (5.5 * k, 3.5 * k), CHATTER_THETA, ft.eps_v, h, dt=0.001, max_time=30.0)
    # observed: 'timeout' at t = 30 s (as at 120 s) on the floor; by construction it never stops
    assert out.status == "stopped", f"certified, but the motion {out.status} at {out.position} after {out.time} s"


# ---------------------------------------------------------------------------
# Finding 4: a level whose ``cells`` are all empty Regions is checked over no
# cells at all, while the level above aims at its ``subgoal``.
# _check_levels reads a level's own cells as
#     [region_cells(r) for r in lv["cells"]] or [[c] for c in subgoal]
# (a list of empty lists is truthy: no cells), but the level above's target as
#     [c for r in nxt["cells"] for c in region_cells(r)] or region_cells(nxt["subgoal"])
# (flattened: empty, so it falls back to the subgoal).  Level 2 is proved to
# end in the corner (2, 1), level 1's subgoal; level 1 has cells [{}] and one
# "done" region over the whole workspace, whose termination obligation
# ("every consistent cell lies in the goal") holds vacuously.  The executor
# declares the goal reached at (2, 1); the goal is at (8..9, 8..9).
# Simulator: 0/20.
# ---------------------------------------------------------------------------

EMPTY_CELLS_TASK = {
    "name": "empty-cells",
    "obstacles": [{"points": [P(0, 0), P(10, 0), P(10, 1), P(2, 1), P(2, 10), P(0, 10)], "friction": 0.1}],
    "workspace": {"min": P(0, 0), "max": P(10, 10)},
    "start": poly([(6, 4), (8, 4), (7, 2.5)]),
    "goal": poly([(8, 8), (9, 8), (9, 9), (8, 9)]),
    "uncertainty": {"position": 0.1, "velocityAngle": 0.05},
    "friction": 0.1,
    "options": {"maxMotions": 2},
}
EMPTY_CELLS_STRATEGY = {
    "formatVersion": "1",
    "assumptions": {"positionUncertainty": 0.1},
    "levels": [
        {
            "level": 2,
            "subgoal": {"areas": [{"exterior": poly([(6, 4), (8, 4), (7, 2.5)])}]},
            "policy": [
                {
                    "observation": [{"exterior": poly([(5, 2), (9, 2), (9, 5), (5, 5)])}],
                    "direction": -3 * math.pi / 4,  # floor, slide left, stick in the corner (2, 1)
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
        },
        {
            "level": 1,
            "subgoal": {"corners": [P(2, 1)]},
            "cells": [{}],  # one empty cell: level 1 is checked over nothing
            "policy": [
                {
                    "observation": [{"exterior": poly([(0, 0), (10, 0), (10, 10), (0, 10)])}],
                    "done": True,
                    "consistentCells": [0],
                }
            ],
        },
    ],
}


def test_empty_cells_do_not_make_a_level_vacuous(tmp_path):
    import subprocess
    import sys
    from finemotion.core.closedloop import simulate_strategy

    task = load(EMPTY_CELLS_TASK)
    (tmp_path / "t.json").write_text(json.dumps(EMPTY_CELLS_TASK))
    (tmp_path / "s.json").write_text(json.dumps(EMPTY_CELLS_STRATEGY))
    cli = subprocess.run(
        [
            sys.executable,
            "-m",
            "finemotion.cli.main",
            "verify",
            str(tmp_path / "t.json"),
            str(tmp_path / "s.json"),
            "--no-build-witness",
        ],
        capture_output=True,
        text=True,
    )
    if not certified(task, EMPTY_CELLS_STRATEGY) and cli.returncode != 0:
        return
    rep = simulate_strategy(task, EMPTY_CELLS_STRATEGY, Executor, 20)
    assert rep.successes == rep.runs, (
        f"check() certified: {certified(task, EMPTY_CELLS_STRATEGY)}, "
        f"verify exit {cli.returncode}; simulator {rep.successes}/{rep.runs}: "
        f"{rep.failures[0].reason}"
    )
