"""Tests of the independent motion simulator (finemotion.core.simulate)."""

from __future__ import annotations

import doctest
import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point as ShPoint, Polygon, box
from shapely.ops import unary_union

from finemotion.core import simulate as sim
from finemotion.core.geometry import BoundaryEdge, CSurface, FreeSpace
from finemotion.core.simulate import (
    DamperWorld,
    MotionOutcome,
    bang_bang,
    constant,
    in_goal,
    random_walk,
    simulate_motion,
    standard_histories,
    switching,
)
from finemotion.core.task import DEFAULT_SETTLE_TIME, DEFAULT_STOP_SPEED_FRACTION

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
MU = 0.25
PHI = math.atan(MU)


# ---------------------------------------------------------------------------
# Building free spaces for a point robot by hand
# ---------------------------------------------------------------------------


def build_space(obstacles, workspace):
    """FreeSpace of a point robot: ``obstacles`` is a list of (points, friction)."""
    xmin, ymin, xmax, ymax = workspace
    polys = [Polygon(pts) for pts, _ in obstacles]
    free = shapely.orient_polygons(box(*workspace).difference(unary_union(polys)))
    parts = list(free.geoms) if hasattr(free, "geoms") else [free]

    def on_box(a, b):
        return any(
            abs(a[k] - c) < 1e-12 and abs(b[k] - c) < 1e-12 for k, c in ((0, xmin), (0, xmax), (1, ymin), (1, ymax))
        )

    surfaces, rings = [], []
    for part in parts:
        for ring in [part.exterior, *part.interiors]:
            coords = list(ring.coords)
            edges = []
            for a, b in zip(coords[:-1], coords[1:]):
                if on_box(a, b):
                    edges.append(BoundaryEdge(a, b, None))
                    continue
                mid = LineString([a, b]).interpolate(0.5, normalized=True)
                mu = max(f for (_, f), pg in zip(obstacles, polys) if pg.boundary.distance(mid) < 1e-9)
                length = math.hypot(b[0] - a[0], b[1] - a[1])
                normal = (-(b[1] - a[1]) / length, (b[0] - a[0]) / length)
                surfaces.append(CSurface(a, b, normal, mu))
                edges.append(BoundaryEdge(a, b, len(surfaces) - 1))
            rings.append(edges)
    return FreeSpace(free, tuple(workspace), polys, tuple(surfaces), rings)


def load_task_space(name):
    data = json.loads((EXAMPLES / name).read_text())
    obstacles = [
        ([(p["x"], p["y"]) for p in o["points"]], o.get("friction", data["friction"])) for o in data["obstacles"]
    ]
    ws = data["workspace"]
    workspace = (ws["min"]["x"], ws["min"]["y"], ws["max"]["x"], ws["max"]["y"])
    ring = lambda key: [(p["x"], p["y"]) for p in data[key]["points"]]  # noqa: E731
    return build_space(obstacles, workspace), Polygon(ring("start")), Polygon(ring("goal"))


def surface_index(space, a, b):
    for i, s in enumerate(space.surfaces):
        if np.allclose(s.a, a) and np.allclose(s.b, b):
            return i
    raise KeyError((a, b))


@pytest.fixture(scope="module")
def fig10():
    return load_task_space("lmt-fig10-biased-search.json")


@pytest.fixture(scope="module")
def floor():
    """A flat floor y = 0 (μ = 0.25) across the whole workspace."""
    return build_space([([(-10, -4), (10, -4), (10, 0), (-10, 0)], MU)], (-10, -4, 10, 6))


@pytest.fixture(scope="module")
def bent():
    """Floor flat for x < 0, then descending with slope -0.2 (a convex vertex at 0)."""
    return build_space([([(-10, -4), (10, -4), (10, -2), (0, 0), (-10, 0)], MU)], (-10, -4, 10, 6))


CLUTTER_OBSTACLES = [
    # chamfered hole at x in [-2, 2] and a V-notch at x in [4, 6]
    (
        [
            (-10, -4),
            (10, -4),
            (10, 0),
            (6, 0),
            (5, -1.5),
            (4, 0),
            (2, 0),
            (1, -1),
            (1, -3),
            (-1, -3),
            (-1, -1),
            (-2, 0),
            (-10, 0),
        ],
        0.25,
    ),
    ([(-6, 2), (-4, 2), (-5, 3.5)], 0.5),  # floating triangle
    ([(3, 3), (7, 3), (7, 3.05), (3, 3.05)], 0.1),  # thin plate
    ([(-9, 4), (-7, 4.5), (-8, 5.5)], 1.0),  # sharp spike
]


@pytest.fixture(scope="module")
def clutter():
    return build_space(CLUTTER_OBSTACLES, (-10, -4, 10, 6))


def unit(angle):
    return (math.cos(angle), math.sin(angle))


def slide_speed(alpha, mu=MU):
    """|v0·t| − μ|v0·n| for a unit v0 at angle alpha from the inward normal's opposite."""
    return math.sin(alpha) - mu * math.cos(alpha)


# ---------------------------------------------------------------------------
# Single steps
# ---------------------------------------------------------------------------


def test_free_flight_step_is_exact(fig10):
    space, _, _ = fig10
    world = DamperWorld(space)
    p, v, info = world.step((0.0, 2.0), (3.0, 4.0), 0.5, speed=2.0)
    assert p == pytest.approx([0.6, 2.8], abs=1e-15)
    assert v == pytest.approx([1.2, 1.6], abs=1e-15)
    assert info.mode == "free" and info.surface is None and info.surfaces == ()


def test_step_rejects_zero_direction(fig10):
    world = DamperWorld(fig10[0])
    with pytest.raises(ValueError):
        world.step((0.0, 2.0), (0.0, 0.0), 0.1)


@pytest.mark.parametrize("alpha", [0.3, 0.6, 1.0, 1.4])
@pytest.mark.parametrize("side", [+1, -1])
@pytest.mark.parametrize("speed", [1.0, 2.5])
def test_slide_speed_matches_damper_law(floor, alpha, side, speed):
    world = DamperWorld(floor)
    i = surface_index(floor, (-10, 0), (10, 0))
    v0 = unit(-math.pi / 2 + side * alpha)
    dt = 0.1
    p, v, info = world.step((0.0, 0.0), v0, dt, speed=speed)
    expected = speed * slide_speed(alpha)
    assert info.mode == "slide" and info.surface == i
    assert v[1] == 0.0 and v[0] == pytest.approx(side * expected, rel=1e-12)
    assert p[1] == 0.0 and p[0] == pytest.approx(side * expected * dt, rel=1e-12)


def test_friction_cone_boundary_sticks(floor):
    world = DamperWorld(floor)
    i = surface_index(floor, (-10, 0), (10, 0))
    for side in (+1, -1):
        p, v, info = world.step((2.0, 0.0), unit(-math.pi / 2 + side * PHI), 0.5)
        assert info.mode == "stick" and info.surface == i
        assert v.tolist() == [0.0, 0.0] and p.tolist() == [2.0, 0.0]
        # just outside the cone it slides, slowly
        p, v, info = world.step((2.0, 0.0), unit(-math.pi / 2 + side * (PHI + 1e-6)), 0.5)
        assert info.mode == "slide"
        assert 0 < side * v[0] == pytest.approx(slide_speed(PHI + 1e-6), rel=1e-6)


def test_leaving_a_surface_is_free_motion(floor):
    world = DamperWorld(floor)
    p, v, info = world.step((0.0, 0.0), unit(0.3), 0.1)
    assert info.mode == "free"
    assert p == pytest.approx([0.1 * math.cos(0.3), 0.1 * math.sin(0.3)], abs=1e-15)
    # exactly tangent: moves along the surface at full speed
    p, v, info = world.step((0.0, 0.0), (1.0, 0.0), 0.1)
    assert p.tolist() == [0.1, 0.0] and v.tolist() == [1.0, 0.0]


def test_step_resolves_several_events(fig10):
    """One long step: fall, slide to the lip, fall into the hole, slide to the corner."""
    space, _, _ = fig10
    world = DamperWorld(space)
    p, v, info = world.step((-4.0, 1.0), unit(-math.pi / 2 + 0.6), 100.0)
    assert p.tolist() == [1.0, -2.0] and v.tolist() == [0.0, 0.0]
    assert info.mode == "stick" and info.vertex == (1.0, -2.0)
    assert set(info.surfaces) == {surface_index(space, (-1, -2), (1, -2)), surface_index(space, (1, -2), (1, 0))}


# ---------------------------------------------------------------------------
# Whole motions
# ---------------------------------------------------------------------------


def test_free_flight_goes_straight_and_escapes(fig10):
    space, _, _ = fig10
    theta = math.pi / 3
    out = simulate_motion(space, (0.0, 1.0), theta, 0.0, constant(0.0))
    assert out.status == "escaped"
    assert out.position == pytest.approx((5 / math.tan(theta), 6.0), abs=1e-12)
    assert out.time == pytest.approx(5 / math.sin(theta), abs=1e-12)
    for x, y in out.path:
        assert abs((x - 0.0) * math.sin(theta) - (y - 1.0) * math.cos(theta)) < 1e-12


def test_moving_up_escapes_for_every_history(fig10):
    space, _, _ = fig10
    for name, h in standard_histories(0.1, 7, n_random=6):
        out = simulate_motion(space, (-3.0, 0.0), math.pi / 2, 0.1, h)
        assert out.status == "escaped", name
        assert out.position[1] == pytest.approx(6.0, abs=1e-9), name
        assert abs(out.position[0] + 3.0) <= 6.0 * math.tan(0.1) + 1e-9, name


def test_falling_onto_the_floor_sticks_at_the_right_x(floor):
    i = surface_index(floor, (-10, 0), (10, 0))
    out = simulate_motion(floor, (-3.3, 4.0), -math.pi / 2, 0.0, constant(0.0))
    assert out.status == "stopped"
    assert out.position == pytest.approx((-3.3, 0.0), abs=1e-12)
    assert out.stuck_surface == i
    assert out.time == pytest.approx(4.0 + DEFAULT_SETTLE_TIME, abs=1e-9)


def test_straight_down_sticks_where_it_lands(floor):
    """ε_v = 0.1 < φ: whatever the history, the robot sticks at its landing point."""
    i = surface_index(floor, (-10, 0), (10, 0))
    for name, h in standard_histories(0.1, 3, n_random=8):
        out = simulate_motion(floor, (1.0, 3.0), -math.pi / 2, 0.1, h)
        assert out.status == "stopped" and out.stuck_surface == i, name
        on_floor = [pt for pt in out.path if abs(pt[1]) <= 1e-12]
        assert on_floor, name
        assert all(pt == on_floor[0] for pt in on_floor), name
        assert out.position == on_floor[0], name
        assert abs(out.position[0] - 1.0) <= 3.0 * math.tan(0.1) + 1e-9, name


def test_sliding_off_the_lip_falls_into_the_hole(fig10):
    space, _, _ = fig10
    alpha = 0.6
    out = simulate_motion(space, (-4.0, 0.0), -math.pi / 2 + alpha, 0.0, constant(0.0))
    assert out.status == "stopped"
    assert out.position == pytest.approx((1.0, -2.0), abs=1e-12)
    path = np.array(out.path)
    # it slid along the top to the lip, then flew down to the bottom ...
    assert np.any(np.all(np.abs(path - [-1.0, 0.0]) < 1e-12, axis=1))
    landing = (-1.0 + 2.0 * math.tan(alpha), -2.0)
    assert np.any(np.all(np.abs(path - landing) < 1e-9, axis=1))
    assert np.all(path[path[:, 0] < -1.0 + 1e-12][:, 1] >= -1e-12)  # on top until the lip
    # ... and the time is the sum of the three pieces
    expected = (
        3.0 / slide_speed(alpha) + 2.0 / math.cos(alpha) + (1.0 - landing[0]) / slide_speed(alpha) + DEFAULT_SETTLE_TIME
    )
    assert out.time == pytest.approx(expected, abs=1e-9)


def test_fig10_biased_search_reaches_the_corner_for_every_history(fig10):
    """LMT Fig. 10: down and to the right at -45° ends in the hole's right corner."""
    space, start, goal = fig10
    world = DamperWorld(space)
    corner_walls = {surface_index(space, (-1, -2), (1, -2)), surface_index(space, (1, -2), (1, 0))}
    rng = np.random.default_rng(10)
    xmin, ymin, xmax, ymax = start.bounds
    starts = [(xmin, ymin), (xmax, ymin), (xmin, ymax), (xmax, ymax)]
    starts += [tuple(q) for q in np.column_stack([rng.uniform(xmin, xmax, 6), rng.uniform(ymin, ymax, 6)])]
    histories = standard_histories(0.1, rng, n_random=10)
    for s in starts:
        for name, h in histories:
            out = simulate_motion(world, s, -math.pi / 4, 0.1, h)
            assert out.status == "stopped", (s, name)
            assert out.position == pytest.approx((1.0, -2.0), abs=1e-9), (s, name)
            assert out.stuck_surface in corner_walls
            assert in_goal(out, goal, 1e-9)


def test_slide_that_decelerates_below_threshold_counts_as_stopped(floor):
    i = surface_index(floor, (-10, 0), (10, 0))
    thr = DEFAULT_STOP_SPEED_FRACTION
    # error angle at which the slide speed is 0.6 × the threshold
    e_slow = PHI + 0.01
    while slide_speed(e_slow) < 0.6 * thr:
        e_slow += 1e-5
    e_thr = PHI
    while slide_speed(e_thr) < thr:
        e_thr += 1e-6
    rate = 0.5
    history = lambda t: max(0.6 - rate * t, e_slow)  # noqa: E731  (scalar-only callable)
    out = simulate_motion(floor, (-5.0, 0.0), -math.pi / 2, 0.6, history)
    assert out.status == "stopped" and out.stuck_surface == i
    t_below = (0.6 - e_thr) / rate
    assert abs(out.time - (t_below + DEFAULT_SETTLE_TIME)) <= 0.011
    # distance slid = ∫ speed dt, evaluated with the same step-sampled error
    ts = np.arange(0.0, out.time, 0.01)
    dist = sum(slide_speed(history(t)) * min(0.01, out.time - t) for t in ts)
    assert out.position[1] == 0.0 and out.position[0] == pytest.approx(-5.0 + dist, abs=1e-9)
    # it was still creeping when the executor called it stopped
    world = DamperWorld(floor)
    _, v, info = world.step(out.position, unit(-math.pi / 2 + e_slow), 0.01)
    assert info.mode == "slide" and 0 < v[0] < thr
    # with a lower threshold the same motion never stops in time
    out2 = simulate_motion(
        floor, (-5.0, 0.0), -math.pi / 2, 0.6, history, stop_speed_fraction=0.5 * slide_speed(e_slow), max_time=20.0
    )
    assert out2.status == "timeout" and out2.time == pytest.approx(20.0)


def test_sign_flipping_history_on_a_flat_floor(floor):
    """Switching ±ε_v (ε_v > φ) about the normal: the robot slides back and forth.

    The damper has no mass, so at each switch the velocity jumps from +c to
    −c: the speed never passes through the low range.  With c above the stop
    threshold the motion never stops (timeout); with c below it the executor
    calls it stopped after the settle time although it keeps creeping.
    """
    thr = DEFAULT_STOP_SPEED_FRACTION
    eps_fast = 0.3
    assert slide_speed(eps_fast) > thr
    out = simulate_motion(
        floor, (0.0, 0.0), -math.pi / 2, eps_fast, switching([eps_fast, -eps_fast], 0.5), max_time=30.0
    )
    assert out.status == "timeout"
    xs = np.array(out.path)[:, 0]
    c = slide_speed(eps_fast)
    assert xs.max() == pytest.approx(0.5 * c, abs=1e-9) and xs.min() >= -1e-9
    assert abs(out.position[0]) <= 0.5 * c + 1e-9
    eps_slow = 0.27
    assert slide_speed(eps_slow) < thr
    out = simulate_motion(
        floor, (0.0, 0.0), -math.pi / 2, eps_slow, switching([eps_slow, -eps_slow], 0.5), max_time=30.0
    )
    assert out.status == "stopped"
    assert out.time == pytest.approx(DEFAULT_SETTLE_TIME)


def test_sliding_into_the_workspace_boundary_escapes(floor):
    out = simulate_motion(floor, (-5.0, 0.0), -math.pi / 2 - 1.0, 0.0, constant(0.0))
    assert out.status == "escaped"
    assert out.position == pytest.approx((-10.0, 0.0), abs=1e-12)
    assert out.time == pytest.approx(5.0 / slide_speed(1.0), abs=1e-9)


def test_convex_vertex_moves_on_to_the_next_edge(bent):
    """Pressing into the obstacle past a slight convex bend: stays on the surface."""
    out = simulate_motion(bent, (-3.0, 0.0), -math.pi / 2 + 0.7, 0.0, constant(0.0))
    assert out.status == "escaped"
    assert out.position == pytest.approx((10.0, -2.0), abs=1e-9)
    top = LineString([(-10, 0), (0, 0), (10, -2)])
    assert all(top.distance(ShPoint(pt)) < 1e-9 for pt in out.path)
    # slide speed on the second edge follows the damper law
    edge2 = surface_index(bent, (0, 0), (10, -2))
    world = DamperWorld(bent)
    _, v, info = world.step((5.0, -1.0), unit(-math.pi / 2 + 0.7), 0.01)
    s = bent.surfaces[edge2]
    v0 = np.array(unit(-math.pi / 2 + 0.7))
    expected = abs(v0 @ s.tangent) - MU * abs(v0 @ s.normal)
    assert info.surface == edge2 and np.hypot(*v) == pytest.approx(expected, rel=1e-12)


def test_convex_vertex_flies_off_when_direction_points_into_free_space(bent):
    out = simulate_motion(bent, (-3.0, 0.0), -0.1, 0.0, constant(0.0))
    assert out.status == "escaped"
    assert out.position == pytest.approx((10.0, -10.0 * math.tan(0.1)), abs=1e-9)
    edge2 = LineString([(0, 0), (10, -2)])
    assert max(edge2.distance(ShPoint(pt)) for pt in out.path if pt[0] > 0.5) > 0.5


def test_large_steps_do_not_tunnel_through_a_thin_plate(clutter):
    # plate top is y = 3.05 for x in [3, 7]
    for dt in (0.5, 1.0, 3.0):
        out = simulate_motion(clutter, (5.0, 5.5), -math.pi / 2, 0.1, random_walk(1, 0.1, 0.3), dt=dt)
        assert out.status == "stopped", dt
        assert out.position[1] == pytest.approx(3.05, abs=1e-12), dt


def test_stop_when_ends_the_motion(fig10):
    space, _, _ = fig10
    out = simulate_motion(
        space, (-4.0, 1.0), -math.pi / 2 + 0.6, 0.0, constant(0.0), stop_when=lambda t, p, v: p[1] < -1.0
    )
    assert out.status == "stopped"
    assert -1.0 - 0.011 <= out.position[1] < -1.0
    assert out.stuck_surface is None


def test_timeout(fig10):
    space, _, _ = fig10
    out = simulate_motion(space, (-4.0, 5.0), 0.0, 0.0, constant(0.0), speed=0.1, max_time=3.0)
    assert out.status == "timeout"
    assert out.time == pytest.approx(3.0) and out.position == pytest.approx((-3.7, 5.0))


def test_default_max_time_scales_with_the_workspace(floor):
    out = simulate_motion(floor, (0.0, 0.0), -math.pi / 2, 0.3, switching([0.3, -0.3], 0.5))
    assert out.status == "timeout"
    # Plus twice the settle time, which the stop rule needs however fast the part is.
    assert out.time == pytest.approx(
        sim.MAX_TIME_DIAGONALS * math.hypot(20, 10) + 2 * sim.DEFAULT_SETTLE_TIME, abs=0.011
    )


def test_a_fast_part_that_comes_to_rest_is_not_a_timeout(floor):
    # At a speed that crosses the workspace in far less than the settle time,
    # the motion still ends by the stop rule.
    out = simulate_motion(floor, (0.0, 1.0), -math.pi / 2, 0.0, constant(0.0), speed=1e4)
    assert out.status == "stopped"


def test_history_values_are_clipped_to_the_cone(fig10):
    space, _, _ = fig10
    a = simulate_motion(space, (-4.0, 1.0), -math.pi / 2, 0.5, constant(3.0))
    b = simulate_motion(space, (-4.0, 1.0), -math.pi / 2, 0.5, constant(0.5))
    assert (a.status, a.position, a.time) == (b.status, b.position, b.time)


def test_start_outside_free_space_is_rejected(fig10):
    with pytest.raises(ValueError):
        simulate_motion(fig10[0], (0.0, -3.0), 0.0, 0.0, constant(0.0))


def test_in_goal(fig10):
    space, _, goal = fig10
    out = simulate_motion(space, (-3.0, 1.0), -math.pi / 4, 0.1, constant(0.0))
    assert in_goal(out, goal, 1e-9)
    assert in_goal(out, list(goal.exterior.coords)[:-1], 1e-9)
    far = MotionOutcome("stopped", (-3.0, 0.0), 1.0)
    d = math.hypot(2.0, 1.8)  # distance from (-3, 0) to the goal's corner (-1, -1.8)
    assert not in_goal(far, goal, d - 1e-6) and in_goal(far, goal, d + 1e-6)
    assert not in_goal(MotionOutcome("escaped", (0.0, -2.0), 1.0), goal, 1.0)


# ---------------------------------------------------------------------------
# Robustness and internal consistency
# ---------------------------------------------------------------------------


def _history(kind, seed, eps):
    rng = np.random.default_rng(seed)
    if kind == 0:
        return constant(rng.uniform(-eps, eps))
    if kind == 1:
        return switching([eps, -eps], rng.uniform(0.02, 2.0))
    if kind == 2:
        return random_walk(rng, eps, rng.uniform(0.1, 3.0))
    return bang_bang(rng, eps, rng.uniform(0.02, 1.0))


@pytest.fixture(scope="module")
def clutter_world(clutter):
    return DamperWorld(clutter), clutter.region.buffer(1e-6)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    x=st.floats(-10, 10),
    y=st.floats(-4, 6),
    theta=st.floats(-math.pi, math.pi),
    eps=st.floats(0.0, 0.4),
    kind=st.integers(0, 3),
    seed=st.integers(0, 2**32 - 1),
    dt=st.sampled_from([0.01, 0.05, 0.3]),
)
def test_never_inside_an_obstacle(clutter_world, clutter, x, y, theta, eps, kind, seed, dt):
    world, grown = clutter_world
    assume(clutter.region.contains(ShPoint(x, y)))
    out = simulate_motion(world, (x, y), theta, eps, _history(kind, seed, eps), dt=dt, max_time=40.0)
    assert out.status in ("stopped", "escaped", "timeout")
    pts = np.array(out.path + [out.position])
    assert shapely.contains_xy(grown, pts[:, 0], pts[:, 1]).all()
    if out.status == "escaped":
        xmin, ymin, xmax, ymax = clutter.workspace
        px, py = out.position
        assert min(px - xmin, xmax - px, py - ymin, ymax - py) <= 1e-9


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    x=st.floats(-10, 10),
    y=st.floats(-4, 6),
    theta=st.floats(-math.pi, math.pi),
    eps=st.floats(0.0, 0.4),
    kind=st.integers(0, 3),
    seed=st.integers(0, 2**32 - 1),
)
def test_bulk_and_stepwise_integration_agree(clutter_world, clutter, x, y, theta, eps, kind, seed):
    world, _ = clutter_world
    assume(clutter.region.contains(ShPoint(x, y)))
    a = simulate_motion(world, (x, y), theta, eps, _history(kind, seed, eps), max_time=15.0)
    b = simulate_motion(world, (x, y), theta, eps, _history(kind, seed, eps), max_time=15.0, vectorize=False)
    assert a.status == b.status
    assert a.position == pytest.approx(b.position, abs=1e-6)
    assert a.time == pytest.approx(b.time, abs=1e-6)
    assert a.stuck_surface == b.stuck_surface


def _corner_world(beta, mu_cw, mu_ccw):
    """Two walls meeting at the origin; F is the sector from angle 0 to beta."""
    far = 5.0 * np.array(unit(beta))
    w_cw = CSurface((0.0, 0.0), (5.0, 0.0), (0.0, 1.0), mu_cw)
    w_ccw = CSurface(tuple(far), (0.0, 0.0), (math.sin(beta), -math.cos(beta)), mu_ccw)
    return DamperWorld(FreeSpace(None, (-10, -10, 10, 10), [], (w_cw, w_ccw)))


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _in_cone(w, rays):
    """Is w a non-negative combination of two of ``rays``?  (Carathéodory in 2-D.)"""
    for i in range(len(rays)):
        for j in range(len(rays)):
            m = np.column_stack([rays[i], rays[j]])
            if abs(np.linalg.det(m)) < 1e-12:
                if abs(_cross(rays[i], w)) < 1e-12 and rays[i] @ w >= 0:
                    return True
                continue
            lam = np.linalg.solve(m, w)
            if (lam >= -1e-12).all():
                return True
    return False


@settings(max_examples=400, deadline=None)
@given(
    beta=st.floats(0.15, math.pi - 0.01),
    mu_cw=st.floats(0.0, 1.5),
    mu_ccw=st.floats(0.0, 1.5),
    ang=st.floats(-math.pi, math.pi),
)
def test_concave_corner_obeys_coulomb_and_is_unique(beta, mu_cw, mu_ccw, ang):
    """At a concave corner a damper solution exists and the model's one is returned.

    Candidates: free (v = v0), stick (−v0 in the cone spanned by both
    friction cones) or sliding away along one wall with the Coulomb force on
    the edge of its friction cone.  Each is checked from its own physical
    conditions, independently of the simulator's classification.  At least
    one is always consistent.  In a sharp corner with high friction both
    jamming and sliding out can be consistent (e.g. β = 0.5, μ = (0, 1), v0 at
    1 rad); the model (docs/DESIGN.md §1) then sticks.  Otherwise the solution is
    unique.
    """
    world = _corner_world(beta, mu_cw, mu_ccw)
    v0 = np.array(unit(ang))
    walls = [
        (np.array([1.0, 0.0]), np.array([0.0, 1.0]), mu_cw),
        (np.array(unit(beta)), np.array([math.sin(beta), -math.cos(beta)]), mu_ccw),
    ]
    margin = 1e-6
    dots = [v0 @ n for _, n, _ in walls]
    valid = []
    if min(dots) >= 0:
        valid.append("free")
    rays = []  # edges of both friction cones
    for _, n, mu in walls:
        c, s = math.cos(math.atan(mu)), math.sin(math.atan(mu))
        rays += [
            np.array([c * n[0] - s * n[1], s * n[0] + c * n[1]]),
            np.array([c * n[0] + s * n[1], -s * n[0] + c * n[1]]),
        ]
    if min(dots) < 0 and _in_cone(-v0, rays):
        valid.append("stick")
    for k, (r, n, mu) in enumerate(walls):
        c = v0 @ r - mu * abs(v0 @ n)
        other = walls[1 - k][1]
        if v0 @ n < 0 and c > 0 and r @ other >= 0:
            valid.append(("slide", k))
    # skip near-degenerate configurations (boundary cases may admit two answers)
    near = [abs(d) < margin for d in dots]
    near += [abs(v0 @ r - mu * abs(v0 @ n)) < margin for r, n, mu in walls]
    assume(not any(near))
    for rot in rays:
        assume(abs(_cross(rot, -v0)) > margin)
    assert valid
    if "stick" not in valid:
        assert len(valid) == 1, valid
    p, v, info = world.step((0.0, 0.0), v0, 1e-3)
    kind = "stick" if "stick" in valid else valid[0]
    if kind == "free":
        assert info.mode == "free" and v == pytest.approx(v0, abs=1e-12)
    elif kind == "stick":
        assert info.mode == "stick" and v.tolist() == [0.0, 0.0] and p.tolist() == [0.0, 0.0]
    else:
        r, n, mu = walls[kind[1]]
        assert info.mode == "slide" and info.surface == kind[1]
        assert v == pytest.approx((v0 @ r - mu * abs(v0 @ n)) * r, abs=1e-12)
        f = v - v0  # damper force (b = 1): on the friction cone edge, opposing the motion
        assert f @ n > 0 and f @ r == pytest.approx(-mu * (f @ n), abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(
    beta=st.floats(math.pi + 0.01, 2 * math.pi - 0.15),
    mu_cw=st.floats(0.0, 1.5),
    mu_ccw=st.floats(0.0, 1.5),
    ang=st.floats(-math.pi, math.pi),
)
def test_convex_vertex_motion_is_physical(beta, mu_cw, mu_ccw, ang):
    """At a convex vertex the result stays in F and obeys Coulomb on its wall."""
    world = _corner_world(beta, mu_cw, mu_ccw)
    v0 = np.array(unit(ang))
    walls = [
        (np.array([1.0, 0.0]), np.array([0.0, 1.0]), mu_cw),
        (np.array(unit(beta)), np.array([math.sin(beta), -math.cos(beta)]), mu_ccw),
    ]
    dots = [v0 @ n for _, n, _ in walls]
    assume(min(abs(d) for d in dots) > 1e-6)
    p, v, info = world.step((0.0, 0.0), v0, 1e-3)
    # p in the closed sector [0, beta]
    a = math.atan2(p[1], p[0]) % (2 * math.pi) if np.hypot(*p) > 0 else 0.0
    assert a <= beta + 1e-9 or a >= 2 * math.pi - 1e-9
    if max(dots) >= 0:
        assert info.mode == "free" and v == pytest.approx(v0, abs=1e-12)
        return
    slides = [k for k, (r, n, mu) in enumerate(walls) if v0 @ r - mu * abs(v0 @ n) > 1e-6]
    if not slides:
        assert info.mode == "stick" and v.tolist() == [0.0, 0.0]
        return
    assert info.mode == "slide" and info.surface in slides
    r, n, mu = walls[info.surface]
    assert v == pytest.approx((v0 @ r - mu * abs(v0 @ n)) * r, abs=1e-12)


# ---------------------------------------------------------------------------
# Error histories
# ---------------------------------------------------------------------------


def test_constant_and_switching_histories():
    h = constant(-0.05)
    assert h(0.0) == -0.05 and h(1e6) == -0.05
    assert h(np.array([0.0, 3.0])).tolist() == [-0.05, -0.05]
    s = switching([0.1, 0.0, -0.1], 0.25)
    ts = np.array([0.0, 0.2, 0.25, 0.5, 0.74, 0.75])
    assert s(ts).tolist() == [0.1, 0.1, 0.0, -0.1, -0.1, 0.1]
    assert [s(float(t)) for t in ts] == s(ts).tolist()
    assert s.constant_until(0.3) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        switching([0.1], 0.0)


def test_random_walk_history():
    h = random_walk(5, 0.1, 2.0)
    ts = np.linspace(0, 50, 5001)
    vals = h(ts)
    assert np.all(np.abs(vals) <= 0.1)
    assert vals.max() > 0.05 and vals.min() < -0.05  # it wanders across the cone
    assert [h(float(t)) for t in ts[::97]] == vals[::97].tolist()  # a function of t
    assert h(3.21) == h(3.21)
    assert np.all(random_walk(5, 0.0, 2.0)(ts) == 0.0)


def test_bang_bang_history():
    h = bang_bang(3, 0.2, 0.5)
    ts = np.arange(0, 200, 0.01)
    vals = h(ts)
    assert set(np.unique(vals).tolist()) == {-0.2, 0.2}
    switches = np.count_nonzero(np.diff(vals))
    assert 300 < switches < 500  # mean dwell 0.5 over 200 time units
    t0 = 7.3
    until = h.constant_until(t0)
    assert until > t0 and h(until - 1e-9) == h(t0) and h(until) == -h(t0)


def test_standard_histories():
    hs = standard_histories(0.1, 0, n_random=6)
    names = [n for n, _ in hs]
    assert len(names) == len(set(names)) == 9 + 6
    values = {n: h(0.0) for n, h in hs}
    assert values["const-"] == -0.1 and values["const0"] == 0.0 and values["const+"] == 0.1
    switch = [h for n, h in hs if n.startswith("switch")]
    assert len(switch) >= 4
    for h in switch:
        assert set(np.unique(h(np.linspace(0, 10, 1001))).tolist()) == {-0.1, 0.1}
    rnd = [h for n, h in hs if n.startswith(("random-walk", "bang-bang"))]
    assert len(rnd) == 6
    for h in rnd:
        assert np.all(np.abs(h(np.linspace(0, 20, 2001))) <= 0.1 + 1e-15)


def test_plain_callables_are_accepted(fig10):
    space, _, _ = fig10
    ref = simulate_motion(space, (-4.0, 1.0), -math.pi / 4, 0.1, switching([0.1, -0.1], 0.37))
    scalar_only = lambda t: 0.1 if math.floor(t / 0.37) % 2 == 0 else -0.1  # noqa: E731
    out = simulate_motion(space, (-4.0, 1.0), -math.pi / 4, 0.1, scalar_only)
    assert (out.status, out.stuck_surface) == (ref.status, ref.stuck_surface)
    assert out.position == pytest.approx(ref.position, abs=1e-12)
    assert out.time == pytest.approx(ref.time, abs=1e-9)


def test_docstring_examples_run():
    result = doctest.testmod(sim, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 5 and result.failed == 0
