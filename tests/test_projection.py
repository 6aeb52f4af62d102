"""Strong and weak backprojections and forward projections (finemotion.core.projection).

Deterministic checks only (no simulator): the qualitative results of the
paper figures and the chamfered peg, the agreement of the backward least
fixed point with the forward search, and properties the model must have.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np
import pytest
import shapely
from hypothesis import given, settings, strategies as st
from shapely.geometry import Point, Polygon, box

from finemotion.core.geometry import build_free_space
from finemotion.core.projection import forward_project, preimage
from tests import geometries as geo

DEG = math.pi / 180


@lru_cache(maxsize=None)
def _task_space(name: str):
    task = {
        "peg_in_hole": geo.peg_in_hole,
        "step_and_hole": geo.step_and_hole,
        "chamfered_peg": geo.chamfered_peg,
        "unchamfered_peg": geo.unchamfered_peg,
        "l_robot_scene": geo.l_robot_scene,
        "staircase": lambda: geo.staircase(24, seed=3),
        "comb": lambda: geo.comb(3, seed=1),
        "fig10_file": lambda: geo.load_example("lmt-fig10-biased-search"),
    }[name]()
    return task, build_free_space(task)


def _pre(name: str, theta: float, eps_v=None, goal=None):
    task, fs = _task_space(name)
    goal = Polygon(task.goal) if goal is None else goal
    return preimage(fs, goal, theta, task.eps_v if eps_v is None else eps_v)


def _start(name: str):
    task, fs = _task_space(name)
    return Polygon(task.start).intersection(fs.region)


def _covers_start(pre, name: str) -> bool:
    """Every cell meeting start ∩ F is in the strong pre-image."""
    return pre.strong_contains(_start(name))


def _points_in_free_space(name: str, n: int, seed: int, on_surfaces: int = 0) -> np.ndarray:
    """``n`` seeded uniform points of F, plus points on C-surfaces (parts at rest)."""
    task, fs = _task_space(name)
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = task.workspace
    out = []
    while sum(len(o) for o in out) < n:
        p = np.column_stack([rng.uniform(xmin, xmax, 4 * n), rng.uniform(ymin, ymax, 4 * n)])
        out.append(p[shapely.covers(fs.region, shapely.points(p))])
    pts = np.concatenate(out)[:n]
    if on_surfaces:
        idx = rng.integers(0, len(fs.surfaces), on_surfaces)
        t = rng.uniform(0.05, 0.95, on_surfaces)[:, None]
        a = np.array([fs.surfaces[i].a for i in idx])
        b = np.array([fs.surfaces[i].b for i in idx])
        pts = np.concatenate([pts, a + t * (b - a)])
    return pts


# ---------------------------------------------------------------------------
# LMT Fig. 10: the biased search
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["peg_in_hole", "fig10_file"])
def test_fig10_down_right_covers_start(name):
    pre = _pre(name, -45 * DEG)
    assert _covers_start(pre, name)
    assert pre.strong_region.buffer(1e-9).covers(_start(name))


@pytest.mark.parametrize("name", ["peg_in_hole", "fig10_file"])
def test_fig10_straight_down_sticks_on_top(name):
    pre = _pre(name, -90 * DEG)
    assert not _covers_start(pre, name)
    # Straight down still works from right above the hole.
    assert pre.strong_contains(Point(0.0, 3.0))
    assert not pre.strong_contains(Point(-4.0, 1.0))


def test_fig10_certifying_directions_lie_between_the_friction_cones():
    """A single motion must slide on the top surface and down the hole's right wall.

    Sliding right on the top (normal +y) needs θ more than φ + ε_v away from
    straight down; sliding down the right wall (normal −x) needs θ more than
    φ + ε_v below horizontal.  So θ ∈ (−π/2 + φ + ε_v, −φ − ε_v).
    """
    task, _ = _task_space("peg_in_hole")
    phi = math.atan(task.friction)
    lo, hi = -math.pi / 2 + phi + task.eps_v, -phi - task.eps_v
    thetas = [-math.pi + k * 2 * math.pi / 72 for k in range(72)]
    good = [th for th in thetas if _covers_start(_pre("peg_in_hole", th), "peg_in_hole")]
    assert any(abs(th + math.pi / 4) < 1e-12 for th in good)
    for th in good:
        assert lo < th < hi, math.degrees(th)
    # A biased search: every certifying command goes right.
    assert all(math.cos(th) > 0 for th in good)


# ---------------------------------------------------------------------------
# Chamfers (LMT §1.1)
# ---------------------------------------------------------------------------


def test_chamfered_peg_straight_down_covers_start():
    pre = _pre("chamfered_peg", -90 * DEG)
    assert _covers_start(pre, "chamfered_peg")


def test_unchamfered_peg_straight_down_does_not_cover_start():
    pre = _pre("unchamfered_peg", -90 * DEG)
    assert not _covers_start(pre, "unchamfered_peg")
    # Only the points right above the 0.2-wide C-space hole make it.
    assert pre.strong_contains(Point(0.0, 0.75))
    assert not pre.strong_contains(Point(-0.4, 0.75))
    assert not pre.strong_contains(Point(0.4, 0.75))


def test_chamfers_widen_the_straight_down_preimage():
    chamfered = _pre("chamfered_peg", -90 * DEG).strong_region
    plain = _pre("unchamfered_peg", -90 * DEG).strong_region
    probe = box(-3, 0.2, 3, 1.5)  # the same band above the hole in both tasks
    assert chamfered.intersection(probe).area > 3 * plain.intersection(probe).area


# ---------------------------------------------------------------------------
# Strong ⊆ weak; strong region inside F
# ---------------------------------------------------------------------------

NAMES = ["peg_in_hole", "step_and_hole", "chamfered_peg", "unchamfered_peg", "l_robot_scene", "staircase", "comb"]
THETAS = [-90 * DEG, -45 * DEG, -135 * DEG, -60 * DEG, -10 * DEG, 0.0, 170 * DEG]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("theta", THETAS)
def test_strong_cells_are_weak(name, theta):
    pre = _pre(name, theta)
    assert all(w for s, w in zip(pre.strong, pre.weak) if s)
    _, fs = _task_space(name)
    assert pre.strong_region.difference(fs.region).area < 1e-9
    assert pre.weak_region.difference(fs.region).area < 1e-9


# ---------------------------------------------------------------------------
# Forward / backward agreement
# ---------------------------------------------------------------------------


def _ends_only_in_goal(pre, point) -> bool:
    cells = pre.complex.cells
    fp = forward_project(pre.complex, point)
    # ends_only_in checks the flags of the cells where the motion may end
    # (may_stop and not bad); escape, never stopping and unmodelled contact
    # states are checked separately, so the flag is just "in the goal".
    return fp.ends_only_in([c.in_goal for c in cells])


@pytest.mark.parametrize("name", NAMES)
def test_strong_membership_agrees_with_forward_projection(name):
    pts = _points_in_free_space(name, 300, seed=len(name), on_surfaces=40)
    n_in = 0
    for theta in (-90 * DEG, -45 * DEG, -135 * DEG, 0.0):
        pre = _pre(name, theta)
        for x, y in pts:
            p = Point(x, y)
            strong = pre.strong_contains(p)
            assert strong == _ends_only_in_goal(pre, p), (name, math.degrees(theta), (x, y))
            n_in += strong
    assert n_in > 0


def test_forward_projection_of_start_region_fig10():
    pre = _pre("peg_in_hole", -45 * DEG)
    cells = pre.complex.cells
    fp = forward_project(pre.complex, _start("peg_in_hole"))
    assert not fp.may_escape and not fp.may_not_stop and not fp.unmodelled
    assert fp.rest_cells and all(cells[i].in_goal for i in fp.rest_cells)
    # Straight down: the part may stick on the top surface, outside the goal.
    pre = _pre("peg_in_hole", -90 * DEG)
    fp = forward_project(pre.complex, _start("peg_in_hole"))
    assert any(not pre.complex.cells[i].in_goal for i in fp.rest_cells)


# ---------------------------------------------------------------------------
# Properties the model must have
# ---------------------------------------------------------------------------

#: Goals for the monotonicity properties: the tasks' own goals (which end in
#: the middle of C-surfaces) and goals whose boundary meets F's boundary only
#: at vertices of F (whole floors, a whole hole, a whole tread).
MONO_GOALS = {
    **{
        f"{name}_task_goal": (name, "task")
        for name in ["peg_in_hole", "step_and_hole", "chamfered_peg", "l_robot_scene", "staircase", "comb"]
    },
    "peg_floor": ("peg_in_hole", box(-1, -2.2, 1, -2)),
    "peg_hole": ("peg_in_hole", box(-1, -2, 1, 0)),
    "step_floor": ("step_and_hole", box(-1, -2.2, 1, -2)),
    "chamfer_floor": ("chamfered_peg", box(-0.1, -2.2, 0.1, -2)),
    "plain_floor": ("unchamfered_peg", box(-0.1, -2.2, 0.1, -2)),
    "staircase_tread": ("staircase", None),
}


def _mono_goal(key):
    name, goal = MONO_GOALS[key]
    if isinstance(goal, str):
        goal = Polygon(_task_space(name)[0].goal)
    elif goal is None:
        _, fs = _task_space(name)
        treads = [s for s in fs.surfaces if abs(s.normal[0]) < 1e-12 and s.normal[1] > 0]
        s = treads[len(treads) // 2]
        goal = box(min(s.a[0], s.b[0]), s.a[1] - 0.2, max(s.a[0], s.b[0]), s.a[1])
    return name, goal


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(sorted(MONO_GOALS)), st.floats(-math.pi, math.pi), st.floats(0.0, 0.35), st.floats(0.0, 0.35))
def test_larger_control_error_never_enlarges_strong_preimage(key, theta, e1, e2):
    name, goal = _mono_goal(key)
    small, large = sorted((e1, e2))
    pre_s = _pre(name, theta, small, goal)
    pre_l = _pre(name, theta, large, goal)
    for x, y in _points_in_free_space(name, 150, seed=7):
        p = Point(x, y)
        if pre_l.strong_contains(p):
            assert pre_s.strong_contains(p), (name, theta, small, large, (x, y))


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(NAMES), st.floats(-math.pi, math.pi), st.floats(0.0, 0.3), st.floats(0.05, 1.0))
def test_larger_goal_never_shrinks_strong_preimage(name, theta, eps_v, grow):
    """G ⊆ G' ⇒ strong(G) ⊆ strong(G').

    Not asserted for the weak pre-image: it is computed over cells (a cell is
    weak if *some* path of the cell graph reaches a resting place in the
    goal), so it over-approximates, and the extra rays cast from the ends of
    a bigger goal can make the complex finer and the weak region smaller.
    """
    task, _ = _task_space(name)
    goal = Polygon(task.goal)
    bigger = goal.buffer(grow, join_style="mitre")
    pre, pre_big = _pre(name, theta, eps_v, goal), _pre(name, theta, eps_v, bigger)
    for x, y in _points_in_free_space(name, 150, seed=11, on_surfaces=20):
        p = Point(x, y)
        if pre.strong_contains(p):
            assert pre_big.strong_contains(p), (name, theta, eps_v, grow, (x, y))


def _mirror(task):
    m = lambda ring: tuple((-x, y) for x, y in ring)  # noqa: E731
    xmin, ymin, xmax, ymax = task.workspace
    return dataclasses.replace(
        task,
        robot=None if task.robot is None else m(task.robot),
        obstacles=tuple(dataclasses.replace(o, points=m(o.points)) for o in task.obstacles),
        workspace=(-xmax, ymin, -xmin, ymax),
        start=m(task.start),
        goal=m(task.goal),
    )


@settings(max_examples=15, deadline=None)
@given(
    st.sampled_from(["step_and_hole", "chamfered_peg", "l_robot_scene", "comb"]),
    st.floats(-math.pi, math.pi),
    st.floats(0.0, 0.3),
)
def test_mirror_symmetry(name, theta, eps_v):
    """Mirroring the task in x and the command (θ -> π − θ) mirrors the pre-images."""
    task, fs = _task_space(name)
    mirrored = _mirror(task)
    pre = preimage(fs, Polygon(task.goal), theta, eps_v)
    pre_m = preimage(build_free_space(mirrored), Polygon(mirrored.goal), math.pi - theta, eps_v)
    for x, y in _points_in_free_space(name, 150, seed=3):
        assert pre.strong_contains(Point(x, y)) == pre_m.strong_contains(Point(-x, y)), (x, y)
        assert pre.weak_contains(Point(x, y)) == pre_m.weak_contains(Point(-x, y)), (x, y)


def test_high_friction_makes_down_right_stick_on_top():
    """Raising the friction of the whole task past tan(45° − ε_v) kills θ = −45°."""
    task = geo.peg_in_hole(friction=1.2)
    fs = build_free_space(task)
    pre = preimage(fs, Polygon(task.goal), -45 * DEG, task.eps_v)
    assert not pre.strong_contains(Point(-4.0, 0.0))


# ---------------------------------------------------------------------------
# Goals that end in the middle of a C-surface
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("eps_v", [0.0, 0.02, 0.05])
def test_partial_wall_goal_reached_by_horizontal_motion(eps_v):
    """Moving right just above the hole floor ends on the lower 0.2 of the wall.

    From (−0.05, −1.958), with |error| ≤ 0.05 rad the part reaches x = 1 at
    y ∈ [−2, −1.9] (inside the goal y ≤ −1.8) and sticks there (the push is
    within the wall's friction cone), or first lands on the floor, slides
    right and stops in the corner: every outcome is in the goal.  This needs
    rays from the point where the goal's boundary crosses the wall; with rays
    from F's vertices only, the face beside the wall straddles the goal's end
    and the point is left out for small ε_v.
    """
    assert _pre("peg_in_hole", 0.0, eps_v).strong_contains(Point(-0.05, -1.958))
    # Higher up the part may stick on the wall above the goal.
    assert not _pre("peg_in_hole", 0.0, eps_v).strong_contains(Point(-0.05, -1.5))


def test_building_a_complex_leaves_the_garbage_collector_as_it_found_it():
    """build_complex pauses Python's cyclic collector while it allocates (a tenth of its time
    on 1,000 edges went to full collections); afterwards, and after a stop raised inside it,
    the collector is on or off as the caller had it."""
    import gc

    from finemotion.core.projection import build_complex

    task = geo.pins(3)
    space = build_free_space(task)
    seen = []

    def check():
        seen.append(gc.isenabled())

    class Stop(Exception):
        pass

    def stop():
        raise Stop

    was = gc.isenabled()
    try:
        for enabled in (True, False):
            gc.enable() if enabled else gc.disable()
            seen.clear()
            cx = build_complex(space, -math.pi / 2, task.eps_v, Polygon(task.goal), check=check)
            assert cx.cells and seen and not any(seen)  # paused throughout
            assert gc.isenabled() is enabled
            with pytest.raises(Stop):
                build_complex(space, -math.pi / 2, task.eps_v, check=stop)
            assert gc.isenabled() is enabled
    finally:
        gc.enable() if was else gc.disable()
