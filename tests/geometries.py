"""Canonical test geometries, shared by the tests and the benchmarks.

Every function returns a :class:`finemotion.core.task.Task`.  Random generators are
deterministic functions of their arguments (a ``seed`` drives a
``numpy.random.default_rng``), so a failing case can be rebuilt from its
parameters alone.

Catalogue
---------
``peg_in_hole``          point robot, 2-D peg-in-hole C-space (LMT Fig. 10 values)
``step_and_hole``        hole plus a raised step to its right (LMT Fig. 11)
``chamfered_peg``        rectangular 1.8-wide peg, 2.0-wide chamfered hole
``unchamfered_peg``      the same task with the chamfers removed
``l_robot_scene``        L-shaped robot among two convex obstacles, a
                         non-convex (U-shaped) obstacle and a floor
``staircase(n, seed)``   random staircase of ``n`` C-surface edges, goal in
                         the corner at the foot of one rising step
``comb(k, seed)``        ``k`` chamfered slots with a stepped floor
                         (``8k + 1`` C-surface edges), goal at the bottom of
                         one slot
``load_example(name)``   ``examples/NAME.json`` through ``finemotion.taskio``
``sliced(task, pieces)`` the same task with every obstacle cut into vertical
                         slabs (same F, many obstacles: for union benchmarks)

Polygon helpers: :func:`box_ring`, :func:`rect_robot`.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Optional, Sequence, Tuple

import numpy as np

from finemotion.core.task import Obstacle, Options, Ring, Task

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


# ---------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------


def _ring(points: Sequence[Sequence[float]]) -> Ring:
    return tuple((float(x), float(y)) for x, y in points)


def box_ring(xmin: float, ymin: float, xmax: float, ymax: float) -> Ring:
    """Counter-clockwise rectangle."""
    return _ring([(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)])


def rect_robot(width: float, height: float) -> Ring:
    """Rectangular peg, reference point at the middle of its bottom edge."""
    w = width / 2.0
    return box_ring(-w, 0.0, w, height)


# ---------------------------------------------------------------------------
# Paper figures and the chamfered peg
# ---------------------------------------------------------------------------

#: The fig10 / fig11 hole: half-width 1, depth 2, top surface at y = 0.
_HOLE = [(1, 0), (1, -2), (-1, -2), (-1, 0)]


def peg_in_hole(friction: float = 0.25, eps_v: float = 0.1, eps_c: float = 0.5) -> Task:
    """Point robot in a 2.0-wide, 2.0-deep hole (LMT Fig. 10 values).

    Goal: the bottom strip of the hole (y in [-2, -1.8]); start: a box on
    the top surface left of the hole (x in [-6, -2], y in [0, 1.5]).
    """
    ob = Obstacle(_ring([(-10, -4), (10, -4), (10, 0), *_HOLE, (-10, 0)]), friction)
    return Task(
        name="peg-in-hole",
        robot=None,
        obstacles=(ob,),
        workspace=(-10.0, -4.0, 10.0, 6.0),
        start=box_ring(-6, 0, -2, 1.5),
        goal=box_ring(-1, -2, 1, -1.8),
        eps_c=eps_c,
        eps_v=eps_v,
        friction=friction,
        options=Options(max_motions=3),
        description="point robot, hole half-width 1 and depth 2 (LMT Fig. 10)",
    )


def step_and_hole(friction: float = 0.25, eps_v: float = 0.1, eps_c: float = 4.0) -> Task:
    """The fig10 hole with a 3-high step from x = 4 rightwards (LMT Fig. 11)."""
    ob = Obstacle(_ring([(-10, -4), (10, -4), (10, 3), (4, 3), (4, 0), *_HOLE, (-10, 0)]), friction)
    return Task(
        name="step-and-hole",
        robot=None,
        obstacles=(ob,),
        workspace=(-10.0, -4.0, 10.0, 6.0),
        start=box_ring(-6, 0, 3.5, 1),
        goal=box_ring(-1, -2, 1, -1.8),
        eps_c=eps_c,
        eps_v=eps_v,
        friction=friction,
        options=Options(max_motions=4),
        description="hole plus a raised step to its right (LMT Fig. 11)",
    )


def _peg_task(name: str, obstacle: Ring, description: str, friction: float, eps_v: float) -> Task:
    return Task(
        name=name,
        robot=rect_robot(1.8, 3.0),
        obstacles=(Obstacle(obstacle, friction),),
        workspace=(-9.0, -4.0, 9.0, 6.0),
        start=box_ring(-0.6, 0.5, 0.6, 1.0),
        goal=box_ring(-0.2, -2.2, 0.2, -1.9),
        eps_c=0.3,
        eps_v=eps_v,
        friction=friction,
        options=Options(max_motions=3),
        description=description,
    )


def chamfered_peg(friction: float = 0.2, eps_v: float = 0.05) -> Task:
    """A 1.8 x 3 peg and a 2.0-wide hole with 0.6 x 0.6 chamfers.

    C-space: the hole is x in [-0.1, 0.1] below y = -0.6 and the chamfer
    C-surfaces run from (±0.7, 0) to (±0.1, -0.6) (normals at 45° from +y).
    """
    ob = _ring([(-10, -4), (10, -4), (10, 0), (1.6, 0), (1, -0.6), (1, -2), (-1, -2), (-1, -0.6), (-1.6, 0), (-10, 0)])
    return _peg_task("chamfered-peg", ob, "1.8-wide peg, 2.0-wide hole with 0.6 chamfers", friction, eps_v)


def unchamfered_peg(friction: float = 0.2, eps_v: float = 0.05) -> Task:
    """:func:`chamfered_peg` with a plain 2.0-wide hole (C-space hole 0.2 wide)."""
    ob = _ring([(-10, -4), (10, -4), (10, 0), *_HOLE, (-10, 0)])
    return _peg_task("unchamfered-peg", ob, "1.8-wide peg, plain 2.0-wide hole", friction, eps_v)


# ---------------------------------------------------------------------------
# A non-convex robot among mixed obstacles
# ---------------------------------------------------------------------------

#: L-shaped robot; the reference point (origin) lies inside its long bar.
L_ROBOT = _ring([(-0.5, -0.2), (1.0, -0.2), (1.0, 0.2), (-0.1, 0.2), (-0.1, 1.0), (-0.5, 1.0)])


def l_robot_scene(eps_v: float = 0.1) -> Task:
    """L-shaped robot, a floor, a triangle, a quadrilateral and a U-shaped cup.

    Every obstacle has its own friction so that C-surface friction can be
    traced to its obstacle.  The triangle is given clockwise (either
    orientation is allowed).  The floor extends beyond the workspace.  The
    triangle's and the quadrilateral's C-obstacles float in free space, so F
    has holes.
    """
    floor = Obstacle(_ring([(-1, -1), (13, -1), (13, 0.5), (-1, 0.5)]), 0.25)
    triangle = Obstacle(_ring([(2, 2.5), (3, 4.5), (4, 2.5)]), 0.3)  # clockwise
    quad = Obstacle(_ring([(7, 2), (9, 2.5), (8.5, 4.5), (6.5, 4)]), 0.1)
    cup = Obstacle(_ring([(3, 6), (9, 6), (9, 9), (8, 9), (8, 7), (4, 7), (4, 9), (3, 9)]), 0.5)
    return Task(
        name="l-robot-scene",
        robot=L_ROBOT,
        obstacles=(floor, triangle, quad, cup),
        workspace=(0.0, 0.0, 12.0, 10.5),
        start=box_ring(10.5, 8.5, 11.0, 9.0),
        goal=box_ring(5.0, 7.0, 7.0, 7.5),
        eps_c=0.2,
        eps_v=eps_v,
        friction=0.25,
        description="L-shaped robot among convex and non-convex obstacles",
    )


# ---------------------------------------------------------------------------
# Random families for sweeps and benchmarks
# ---------------------------------------------------------------------------


def staircase(
    n_edges: int = 16, seed: int = 0, *, robot: Optional[Ring] = None, friction: float = 0.25, eps_v: float = 0.1
) -> Task:
    """A random staircase whose top is a polyline of ``n_edges`` edges.

    Treads (width 0.5–1.5) alternate with risers (height 0.3–1.0, randomly up
    or down, kept in y ∈ [1, 5]).  The first tread starts beyond the left
    side of the workspace.  Odd ``n_edges``: the last tread runs out through
    the right side; even: the last edge is a riser dropping below the
    workspace 0.5 before its right side.  With a point robot F therefore has
    exactly ``n_edges`` C-surfaces.  The goal is a 0.3 x 0.2 box in the
    concave corner at the foot of a rising riser near the middle; the start
    is a small box just left of it.
    """
    if n_edges < 3:
        raise ValueError("a staircase needs at least 3 edges")
    rng = np.random.default_rng(seed)
    n_treads = (n_edges + 1) // 2
    drop = n_edges % 2 == 0
    widths = rng.uniform(0.5, 1.5, n_treads)
    heights = rng.uniform(0.3, 1.0, n_treads - 1)
    signs = rng.choice([-1.0, 1.0], n_treads - 1)
    y_lo, y_hi = 1.0, 5.0
    ymin, ymax = 0.0, y_hi + 3.0
    xs = np.concatenate([[0.0], np.cumsum(widths)])
    ys = [3.0]
    for h, s in zip(heights, signs):
        y = ys[-1] + s * h
        if not y_lo <= y <= y_hi:
            y = ys[-1] - s * h
        ys.append(y)
    top = []
    for i in range(n_treads):
        top.append((float(xs[i]), ys[i]))
        top.append((float(xs[i + 1]), ys[i]))
    top[0] = (-1.0, ys[0])
    if drop:
        width = float(xs[-1]) + 0.5
        top.append((float(xs[-1]), ymin - 1.0))
        right = top[-1]
    else:
        width = float(xs[-1])
        top[-1] = (width + 1.0, ys[-1])
        right = (width + 1.0, ymin - 1.0)
    # Counter-clockwise: bottom-left, bottom-right, then the top right to left.
    ring = [(-1.0, ymin - 1.0)] + ([] if drop else [right]) + list(reversed(top))
    ob = Obstacle(_ring(ring), friction)
    rises = [i for i in range(n_treads - 1) if ys[i + 1] > ys[i]]
    j = rises[len(rises) // 2] if rises else n_treads // 2 - 1
    cx, cy = float(xs[j + 1]), float(ys[j])
    goal = box_ring(cx - 0.3, cy, cx, cy + 0.2)
    start = box_ring(cx - 0.45, cy + 0.1, cx - 0.35, cy + 0.25)
    return Task(
        name=f"staircase-{n_edges}-{seed}",
        robot=robot,
        obstacles=(ob,),
        workspace=(0.0, ymin, width, ymax),
        start=start,
        goal=goal,
        eps_c=0.1,
        eps_v=eps_v,
        friction=friction,
        description=f"random staircase, {n_edges} edges, seed {seed}",
    )


def comb(
    k_slots: int = 4, seed: int = 0, *, robot: Optional[Ring] = None, friction: float = 0.25, eps_v: float = 0.1
) -> Task:
    """``k_slots`` chamfered slots in a comb whose teeth tops are at y = 0.

    Per slot, left to right: tooth top, chamfer, wall down, lower floor,
    riser, upper floor, wall up, chamfer (8 edges); a last tooth top closes
    the comb, so a point robot sees ``8 k + 1`` C-surfaces.  Dimensions are
    drawn from ``seed``: teeth 0.6–1.4 wide, chamfers 0.1–0.3, depth
    1.2–2.0, floors 0.6–1.2 each, riser 0.2–0.5.  The goal covers the floor
    of the middle slot up to 0.1 above the upper floor; the start is a box
    above that slot.
    """
    if k_slots < 1:
        raise ValueError("a comb needs at least one slot")
    rng = np.random.default_rng(seed)
    pts = []
    x = 0.0
    slots = []
    for _ in range(k_slots):
        tooth = rng.uniform(0.6, 1.4)
        ch = rng.uniform(0.1, 0.3)
        depth = rng.uniform(1.2, 2.0)
        fl, fr = rng.uniform(0.6, 1.2, 2)
        riser = rng.uniform(0.2, 0.5)
        pts.append((x, 0.0))
        x += tooth
        pts.append((x, 0.0))
        x0 = x
        x += ch
        pts.append((x, -ch))
        pts.append((x, -depth))
        x += fl
        pts.append((x, -depth))
        pts.append((x, -depth + riser))
        x += fr
        pts.append((x, -depth + riser))
        pts.append((x, -ch))
        x += ch
        slots.append((x0, x, depth, riser))
    pts.append((x, 0.0))
    width = x + rng.uniform(0.6, 1.4)
    pts[0] = (-1.0, 0.0)
    pts.append((width + 1.0, 0.0))
    ymin, ymax = -3.0, 4.0
    # Counter-clockwise: bottom-left, bottom-right, then the top right to left.
    ring = _ring([(-1.0, ymin - 1.0), (width + 1.0, ymin - 1.0), *reversed(pts)])
    ob = Obstacle(ring, friction)
    x0, x1, depth, riser = slots[k_slots // 2]
    goal = box_ring(x0, -depth, x1, -depth + riser + 0.1)
    start = box_ring(x0 - 0.5, 0.5, x0, 1.0)
    return Task(
        name=f"comb-{k_slots}-{seed}",
        robot=robot,
        obstacles=(ob,),
        workspace=(0.0, ymin, width, ymax),
        start=start,
        goal=goal,
        eps_c=0.1,
        eps_v=eps_v,
        friction=friction,
        description=f"comb of {k_slots} chamfered slots, seed {seed}",
    )


def pins(n_pins: int = 8, *, friction: float = 0.25, eps_v: float = 0.1) -> Task:
    """A floor carrying ``n_pins`` separate rectangular pins that overlap it (each its own obstacle).

    The floor's top is y = 1; pin i spans x ∈ [1.5 + 2i, 2.1 + 2i], y ∈ [0.5, 1.8], so
    every pin meets the floor and F has 4 C-surfaces per pin plus the floor's.  The goal
    is a box in the corner between the floor and the first pin (where a push down and to
    the right ends), the start a box above and left of it.
    """
    width = 2.0 * n_pins + 2.0
    obstacles = [Obstacle(box_ring(-1.0, -1.0, width + 1.0, 1.0), friction)]
    for i in range(n_pins):
        x = 1.5 + 2.0 * i
        obstacles.append(Obstacle(box_ring(x, 0.5, x + 0.6, 1.8), friction))
    return Task(
        name=f"pins-{n_pins}",
        robot=None,
        obstacles=tuple(obstacles),
        workspace=(0.0, -1.0, width, 6.0),
        start=box_ring(0.2, 3.0, 0.8, 3.5),
        goal=box_ring(1.2, 1.0, 1.5, 1.2),
        eps_c=0.1,
        eps_v=eps_v,
        friction=friction,
        description=f"floor with {n_pins} separate pins overlapping it",
    )


def sliced(task: Task, pieces: int) -> Task:
    """``task`` with every obstacle cut into ``pieces`` vertical slabs of about equal width.

    The slabs share their cut edges, so the union of the pieces, and hence
    F and its C-surfaces, are those of ``task``; only the number of
    obstacles changes.
    """
    from shapely.geometry import Polygon, box

    out = []
    for ob in task.obstacles:
        poly = Polygon(ob.points)
        xmin, ymin, xmax, ymax = poly.bounds
        # Keep cuts off slanted edges: cutting one leaves a vertex on it that is
        # collinear only up to rounding.
        pts = np.asarray(ob.points, float)
        nxt = np.roll(pts, -1, axis=0)
        slanted = (pts[:, 0] != nxt[:, 0]) & (pts[:, 1] != nxt[:, 1])
        spans = sorted(zip(np.minimum(pts, nxt)[slanted, 0], np.maximum(pts, nxt)[slanted, 0]))
        cuts = list(np.linspace(xmin, xmax, pieces + 1))
        for i in range(1, pieces):
            for lo, hi in spans:
                if lo <= cuts[i] <= hi:
                    cuts[i] = hi + 1e-3 * (hi - lo + 1e-3)
        cuts = sorted(set(c for c in cuts if xmin <= c <= xmax))
        for x0, x1 in zip(cuts[:-1], cuts[1:]):
            part = poly.intersection(box(x0, ymin - 1.0, x1, ymax + 1.0))
            for g in getattr(part, "geoms", [part]):
                if g.geom_type == "Polygon" and g.area > 0:
                    ring = g.exterior.coords[:-1]
                    out.append(Obstacle(_ring(ring), ob.friction))
    return replace(task, obstacles=tuple(out), name=f"{task.name}-sliced-{pieces}")


# ---------------------------------------------------------------------------
# Example files
# ---------------------------------------------------------------------------


def load_example(name: str) -> Task:
    """Load ``examples/NAME.json`` (validated) as a :class:`finemotion.core.task.Task`."""
    from finemotion.taskio import load_task

    _, task = load_task(EXAMPLES / f"{name}.json")
    return task


def example_names() -> Tuple[str, ...]:
    """Names of the task files in ``examples/``."""
    return tuple(sorted(p.stem for p in EXAMPLES.glob("*.json")))


#: Fixed geometries by name (the random families are parameterized separately).
FIXED = {
    "peg_in_hole": peg_in_hole,
    "step_and_hole": step_and_hole,
    "chamfered_peg": chamfered_peg,
    "unchamfered_peg": unchamfered_peg,
    "l_robot_scene": l_robot_scene,
}


def poly_json(points: Sequence[Sequence[float]]) -> dict:
    """A polygon as task/strategy JSON (``{"points": [{"x": …, "y": …}, …]}``)."""
    return {"points": [{"x": x, "y": y} for x, y in points]}


def floor_task_json(name: str, start, goal, eps_c: float = 0.3, friction: float = 0.3) -> dict:
    """Task JSON: a 20 × 1 floor at the bottom of a 20 × 20 workspace, the part
    starting at rest in ``start`` and the goal ``goal`` (point lists), up to 2 motions."""
    return {
        "name": name,
        "obstacles": [poly_json([(0, 0), (20, 0), (20, 1), (0, 1)])],
        "workspace": {"min": {"x": 0, "y": 0}, "max": {"x": 20, "y": 20}},
        "start": poly_json(start),
        "goal": poly_json(goal),
        "uncertainty": {"position": eps_c, "velocityAngle": 0.05},
        "friction": friction,
        "options": {"maxMotions": 2},
    }


def with_predicate(strategy, **change):
    """``strategy`` (a ``model.Strategy``) with ``change`` made to the predicate of every motion."""
    levels = []
    for lv in strategy.levels:
        policy = tuple(replace(p, predicate=replace(p.predicate, **change)) if not p.done else p for p in lv.policy)
        levels.append(replace(lv, policy=policy))
    return replace(strategy, levels=tuple(levels))
