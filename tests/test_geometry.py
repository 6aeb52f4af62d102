"""C-space geometry (finemotion.core.geometry) against brute force with shapely.

The C-obstacle of obstacle B for a translating robot A is B ⊕ (−A): the
robot's reference point at c makes A + c overlap B exactly when c lies in
the C-obstacle's interior.  The brute force translates the robot polygon and
intersects it with the obstacles directly, without any Minkowski sum.
"""

from __future__ import annotations

import dataclasses
import math
import zlib

import numpy as np
import pytest
import shapely
from hypothesis import given, settings, strategies as st
from shapely import affinity
from shapely.geometry import LineString, MultiPoint, Point, Polygon
from shapely.ops import unary_union

from finemotion.core.geometry import FreeSpace, build_free_space, c_obstacle, convex_pieces, minkowski_convex
from tests import geometries as geo

#: Points this close to a C-obstacle boundary are ties (touching contact).
TIE = 1e-6
#: Positive-area threshold for an overlap of the translated robot.
AREA_EPS = 1e-9
#: Beyond this distance from a C-obstacle boundary a penetration has area
#: well above AREA_EPS (a robot corner 1e-4 deep into an edge overlaps it by
#: about 1e-8).  Closer than this (but beyond TIE) the overlap area can be as
#: small as ~1e-12, so there the test is "area > 0", which is exact: a robot
#: separated from the obstacle has an empty intersection.
NEAR = 1e-4
#: Offset along a normal used to step into / out of F.
STEP = 1e-4

ROBOT_TASKS = {
    "chamfered_peg": geo.chamfered_peg,
    "unchamfered_peg": geo.unchamfered_peg,
    "l_robot_scene": geo.l_robot_scene,
    "comb_rect_robot": lambda: geo.comb(3, seed=2, robot=geo.rect_robot(0.4, 1.0)),
    "staircase_triangle_robot": lambda: geo.staircase(11, seed=3, robot=((-0.2, 0.0), (0.25, 0.05), (0.0, 0.4))),
    "example_chamfered_peg": lambda: geo.load_example("chamfered-peg"),
}

ALL_TASKS = {
    **geo.FIXED,
    **ROBOT_TASKS,
    "staircase_9": lambda: geo.staircase(9, seed=1),
    "staircase_40": lambda: geo.staircase(40, seed=5),
    "comb_4": lambda: geo.comb(4, seed=7),
    **{f"example_{n}": (lambda n=n: geo.load_example(n)) for n in geo.example_names()},
}

_SPACES: dict = {}


def space_of(name: str):
    if name not in _SPACES:
        task = ALL_TASKS[name]()
        _SPACES[name] = (task, build_free_space(task))
    return _SPACES[name]


# ---------------------------------------------------------------------------
# Brute force
# ---------------------------------------------------------------------------


def overlap_flags(task, points: np.ndarray, area_eps: float = AREA_EPS) -> np.ndarray:
    """Whether the robot at each point overlaps some obstacle by more than ``area_eps``."""
    obstacles = [Polygon(o.points) for o in task.obstacles]
    if task.robot is None:
        pts = shapely.points(points)
        return np.any([shapely.contains(ob, pts) for ob in obstacles], axis=0)
    robot = Polygon(task.robot)
    placed = np.array([affinity.translate(robot, float(x), float(y)) for x, y in points], dtype=object)
    flags = np.zeros(len(points), dtype=bool)
    for ob in obstacles:
        flags |= shapely.area(shapely.intersection(placed, ob)) > area_eps
    return flags


def overlap_brute_force(task, points: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """:func:`overlap_flags` with the area threshold chosen by distance to a tie."""
    out = np.zeros(len(points), dtype=bool)
    far = dist > NEAR
    out[far] = overlap_flags(task, points[far])
    out[~far] = overlap_flags(task, points[~far], area_eps=0.0)
    return out


def overlapping_obstacles(task, point) -> list:
    """Indices of the obstacles that the robot at ``point`` overlaps."""
    obstacles = [Polygon(o.points) for o in task.obstacles]
    if task.robot is None:
        return [i for i, ob in enumerate(obstacles) if ob.contains(Point(point))]
    placed = affinity.translate(Polygon(task.robot), point[0], point[1])
    return [i for i, ob in enumerate(obstacles) if placed.intersection(ob).area > AREA_EPS]


def sample_points(task, fs: FreeSpace, seed: int, n_uniform: int = 2500, per_surface: int = 25):
    """Uniform samples in the workspace plus samples just off every C-surface."""
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = task.workspace
    pts = [np.column_stack([rng.uniform(xmin, xmax, n_uniform), rng.uniform(ymin, ymax, n_uniform)])]
    for s in fs.surfaces:
        a, b, n = np.array(s.a), np.array(s.b), np.array(s.normal)
        t = rng.uniform(0, 1, per_surface)[:, None]
        off = rng.choice([-1.0, 1.0], per_surface)[:, None] * 10 ** rng.uniform(-5, -1, per_surface)[:, None]
        pts.append(a + t * (b - a) + off * n)
    pts = np.concatenate(pts)
    inside_ws = (pts[:, 0] > xmin) & (pts[:, 0] < xmax) & (pts[:, 1] > ymin) & (pts[:, 1] < ymax)
    return pts[inside_ws]


# ---------------------------------------------------------------------------
# C-obstacles and F against brute force
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(ROBOT_TASKS))
def test_c_obstacles_match_brute_force(name):
    task, fs = space_of(name)
    pts = sample_points(task, fs, seed=zlib.crc32(name.encode()))
    sp = shapely.points(pts)
    dist = np.min([shapely.distance(c.boundary, sp) for c in fs.c_obstacles], axis=0)
    keep = dist > TIE
    assert keep.sum() > 1000
    pts, sp, dist = pts[keep], sp[keep], dist[keep]
    in_cobs = np.any([shapely.contains(c, sp) for c in fs.c_obstacles], axis=0)
    overlap = overlap_brute_force(task, pts, dist)
    bad = np.nonzero(in_cobs != overlap)[0]
    assert len(bad) == 0, (
        f"{len(bad)} disagreements, e.g. c = {pts[bad[0]].tolist()}: "
        f"in C-obstacle {bool(in_cobs[bad[0]])}, robot overlaps {bool(overlap[bad[0]])}"
    )
    # Both outcomes are exercised.
    assert in_cobs.any() and (~in_cobs).any()


@pytest.mark.parametrize("name", sorted(ROBOT_TASKS))
def test_free_space_matches_brute_force(name):
    """c is in F (closed) ⇔ the robot at c overlaps nothing (away from ties)."""
    task, fs = space_of(name)
    pts = sample_points(task, fs, seed=zlib.crc32(name.encode()) + 1)
    sp = shapely.points(pts)
    dist = shapely.distance(fs.region.boundary, sp)
    keep = dist > TIE
    pts, sp, dist = pts[keep], sp[keep], dist[keep]
    in_f = shapely.covers(fs.region, sp)
    overlap = overlap_brute_force(task, pts, dist)
    bad = np.nonzero(in_f == overlap)[0]
    assert len(bad) == 0, f"{len(bad)} disagreements, e.g. c = {pts[bad[0]].tolist()}"


def test_robot_contact_configurations_touch():
    """On every chamfered-peg C-surface the robot touches the obstacle, area zero."""
    task, fs = space_of("chamfered_peg")
    ob = Polygon(task.obstacles[0].points)
    robot = Polygon(task.robot)
    for s in fs.surfaces:
        for t in (0.25, 0.5, 0.75):
            c = (s.a[0] + t * (s.b[0] - s.a[0]), s.a[1] + t * (s.b[1] - s.a[1]))
            placed = affinity.translate(robot, *c)
            assert placed.distance(ob) < 1e-9
            assert placed.intersection(ob).area < 1e-9


# ---------------------------------------------------------------------------
# C-surface and ring invariants
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(ALL_TASKS))
def test_surface_normals_point_into_free_space(name):
    task, fs = space_of(name)
    assert fs.surfaces
    region = fs.region
    for s in fs.surfaces:
        n = np.array(s.normal)
        assert abs(np.hypot(*n) - 1.0) < 1e-12
        t = np.array(s.tangent)
        assert abs(float(n @ t)) < 1e-9
        assert abs(float(t[0] * n[1] - t[1] * n[0]) - 1.0) < 1e-9  # F on the left of a -> b
        mid = (np.array(s.a) + np.array(s.b)) / 2
        assert region.covers(Point(mid + STEP * n)), (s, "mid + step*n should be in F")
        assert not region.covers(Point(mid - STEP * n)), (s, "mid - step*n should not be in F")


@pytest.mark.parametrize("name", sorted(ALL_TASKS))
def test_surface_friction_is_the_generating_obstacles(name):
    """Friction of a C-surface = friction of the obstacle the robot hits behind it."""
    task, fs = space_of(name)
    for s in fs.surfaces:
        mid = (np.array(s.a) + np.array(s.b)) / 2
        behind = mid - STEP * np.array(s.normal)
        hit = overlapping_obstacles(task, behind)
        assert hit, (s, "no obstacle behind the surface")
        assert s.friction == max(task.obstacles[i].friction for i in hit), s


@pytest.mark.parametrize("name", sorted(ALL_TASKS))
def test_boundary_rings_are_closed_cycles(name):
    task, fs = space_of(name)
    polys = list(getattr(fs.region, "geoms", [fs.region]))
    assert len(fs.rings) == sum(1 + len(p.interiors) for p in polys)
    total = 0.0
    used = []
    for ring in fs.rings:
        assert len(ring) >= 3
        for e, f in zip(ring, ring[1:] + ring[:1]):
            assert e.b == f.a
            assert e.a != e.b
            total += math.dist(e.a, e.b)
            if e.surface is not None:
                s = fs.surfaces[e.surface]
                assert (s.a, s.b) == (e.a, e.b)
                used.append(e.surface)
        # F lies to the left of every edge: a tiny step left of the midpoint is in F.
        for e in ring:
            mx, my = (e.a[0] + e.b[0]) / 2, (e.a[1] + e.b[1]) / 2
            dx, dy = e.b[0] - e.a[0], e.b[1] - e.a[1]
            L = math.hypot(dx, dy)
            assert fs.region.covers(Point(mx - STEP * dy / L, my + STEP * dx / L))
    assert sorted(used) == list(range(len(fs.surfaces)))
    assert total == pytest.approx(fs.region.boundary.length, rel=1e-12)


def _on_box_side(e, ws, tol=1e-9) -> bool:
    xmin, ymin, xmax, ymax = ws
    (ax, ay), (bx, by) = e.a, e.b
    return any(
        [
            abs(ax - xmin) < tol and abs(bx - xmin) < tol,
            abs(ax - xmax) < tol and abs(bx - xmax) < tol,
            abs(ay - ymin) < tol and abs(by - ymin) < tol,
            abs(ay - ymax) < tol and abs(by - ymax) < tol,
        ]
    )


@pytest.mark.parametrize("name", sorted(ALL_TASKS))
def test_workspace_box_edges_have_no_surface(name):
    task, fs = space_of(name)
    edges = [e for ring in fs.rings for e in ring]
    assert any(e.surface is None for e in edges)
    for e in edges:
        assert (e.surface is None) == _on_box_side(e, task.workspace), e


def test_l_scene_free_space_has_holes():
    _, fs = space_of("l_robot_scene")
    assert fs.region.geom_type == "Polygon"
    assert len(fs.region.interiors) == 3  # triangle, quadrilateral, cup
    # Ring edges of a hole bound a C-obstacle: all are C-surfaces.
    for ring in fs.rings[1:]:
        assert all(e.surface is not None for e in ring)


def test_random_families_have_the_requested_edge_counts():
    for n in (3, 4, 9, 16, 33, 64):
        assert len(build_free_space(geo.staircase(n, seed=n)).surfaces) == n
    for k in (1, 2, 5):
        assert len(build_free_space(geo.comb(k, seed=k)).surfaces) == 8 * k + 1
    assert geo.staircase(20, seed=4) == geo.staircase(20, seed=4)
    assert geo.comb(3, seed=4) == geo.comb(3, seed=4)
    assert geo.comb(3, seed=4) != geo.comb(3, seed=5)


# ---------------------------------------------------------------------------
# Chamfered peg
# ---------------------------------------------------------------------------


def _free_intervals_at(fs, y):
    cut = fs.region.intersection(LineString([(fs.workspace[0], y), (fs.workspace[2], y)]))
    segs = list(getattr(cut, "geoms", [cut]))
    return sorted((min(s.xy[0]), max(s.xy[0])) for s in segs)


def test_chamfered_peg_c_space_hole():
    _, fs = space_of("chamfered_peg")
    ((lo, hi),) = _free_intervals_at(fs, -1.0)
    assert lo == pytest.approx(-0.1, abs=1e-9) and hi == pytest.approx(0.1, abs=1e-9)
    # The chamfers widen the mouth: at y = -0.3 the free interval is 0.8 wide.
    ((lo, hi),) = _free_intervals_at(fs, -0.3)
    assert hi - lo == pytest.approx(0.8, abs=1e-9)
    diag = [s for s in fs.surfaces if abs(s.normal[0]) > 1e-9 and abs(s.normal[1]) > 1e-9]
    assert len(diag) == 2
    for s in diag:
        tilt = math.degrees(math.atan2(s.normal[0], s.normal[1]))  # from +y
        assert abs(abs(tilt) - 45.0) < 1e-9
        assert s.length == pytest.approx(0.6 * math.sqrt(2), abs=1e-9)
        assert s.friction == 0.2
    assert sorted(round(math.degrees(math.atan2(s.normal[0], s.normal[1]))) for s in diag) == [-45, 45]
    ends = sorted(sorted([s.a, s.b]) for s in diag)
    assert ends == [[(-0.7, 0.0), (-0.1, -0.6)], [(0.1, -0.6), (0.7, 0.0)]]


def test_unchamfered_peg_c_space_hole():
    _, fs = space_of("unchamfered_peg")
    for y in (-1.9, -1.0, -0.3, -0.01):
        ((lo, hi),) = _free_intervals_at(fs, y)
        assert (lo, hi) == (pytest.approx(-0.1, abs=1e-9), pytest.approx(0.1, abs=1e-9))
    assert all(abs(s.normal[0]) < 1e-12 or abs(s.normal[1]) < 1e-12 for s in fs.surfaces)


# ---------------------------------------------------------------------------
# convex_pieces and minkowski_convex
# ---------------------------------------------------------------------------


def _is_convex(ring) -> bool:
    p = Polygon(ring)
    return abs(p.convex_hull.area - p.area) <= 1e-12 * max(1.0, p.area)


NONCONVEX = {
    "L": [(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)],
    "U": list(geo.l_robot_scene().obstacles[3].points),
    "L_robot": list(geo.L_ROBOT),
    "peg_obstacle": list(geo.peg_in_hole().obstacles[0].points),
    "chamfer_obstacle": list(geo.chamfered_peg().obstacles[0].points),
    "staircase": list(geo.staircase(25, seed=9).obstacles[0].points),
    "comb": list(geo.comb(3, seed=9).obstacles[0].points),
    "star": [
        (math.cos(k * math.pi / 5) * (2 if k % 2 == 0 else 0.7), math.sin(k * math.pi / 5) * (2 if k % 2 == 0 else 0.7))
        for k in range(10)
    ],
}


@pytest.mark.parametrize("name", sorted(NONCONVEX))
def test_convex_pieces_cover_polygon_exactly(name):
    ring = NONCONVEX[name]
    poly = Polygon(ring)
    pieces = convex_pieces(ring)
    assert len(pieces) >= 2
    polys = [Polygon(p) for p in pieces]
    assert all(p.is_valid and p.area > 0 and _is_convex(p.exterior.coords[:-1]) for p in polys)
    union = unary_union(polys)
    assert union.area == pytest.approx(poly.area, rel=1e-9)
    assert sum(p.area for p in polys) == pytest.approx(poly.area, rel=1e-9)  # no overlaps
    assert union.symmetric_difference(poly).area < 1e-9 * poly.area


@pytest.mark.parametrize(
    "ring",
    [
        [(0, 0), (2, 0), (2, 2), (0, 2)],
        [(0, 0), (2, 0), (2, 2), (0, 2)][::-1],
        [(0, 0), (3, 0), (1, 2)],
        [(0, 0), (1, 0), (2, 0), (2, 1), (0, 1)],  # collinear vertex
    ],
)
def test_convex_pieces_keeps_convex_polygon_whole(ring):
    pieces = convex_pieces(ring)
    assert len(pieces) == 1
    assert Polygon(pieces[0]).symmetric_difference(Polygon(ring)).area < 1e-12


def test_minkowski_square_square():
    sq = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], float)
    s = minkowski_convex(sq, sq)
    assert s.area == pytest.approx(4.0)
    assert s.bounds == (0.0, 0.0, 2.0, 2.0)
    big = np.array([(0, 0), (3, 0), (3, 3), (0, 3)], float)
    assert minkowski_convex(sq, big - 1.5).area == pytest.approx(16.0)


def test_minkowski_triangle_reflected_triangle():
    tri = np.array([(0, 0), (2, 0), (0.5, 1.5)], float)
    s = minkowski_convex(tri, -tri)
    # T ⊕ (−T) is a centrally symmetric hexagon of six times the triangle's area.
    assert s.area == pytest.approx(6 * Polygon(tri).area)
    assert len(s.exterior.coords) - 1 == 6
    assert s.centroid.distance(Point(0, 0)) < 1e-12


def test_c_obstacle_of_squares_and_point_robot():
    sq = [(0, 0), (1, 0), (1, 1), (0, 1)]
    c = c_obstacle(sq, [(0, 0), (2, 0), (2, 1), (0, 1)])
    assert c.area == pytest.approx(6.0)
    assert c.bounds == (-2.0, -1.0, 1.0, 1.0)
    assert c_obstacle(sq, None).equals(Polygon(sq))


def test_c_obstacle_nonconvex_robot_and_obstacle_area():
    """L-robot against the U cup: compared to a fine brute-force raster."""
    task = geo.l_robot_scene()
    cup = task.obstacles[3].points
    cob = c_obstacle(cup, task.robot)
    assert cob.is_valid and cob.geom_type == "Polygon"
    xmin, ymin, xmax, ymax = cob.bounds
    rng = np.random.default_rng(11)
    pts = np.column_stack([rng.uniform(xmin - 0.1, xmax + 0.1, 3000), rng.uniform(ymin - 0.1, ymax + 0.1, 3000)])
    sp = shapely.points(pts)
    dist = shapely.distance(cob.boundary, sp)
    keep = dist > TIE
    sub = dataclasses.replace(task, obstacles=(task.obstacles[3],))
    assert np.array_equal(shapely.contains(cob, sp[keep]), overlap_brute_force(sub, pts[keep], dist[keep]))


# ---------------------------------------------------------------------------
# Property: b − a lies in the C-obstacle of B for robot A
# ---------------------------------------------------------------------------

coord = st.floats(-5, 5, allow_nan=False, allow_infinity=False, allow_subnormal=False)
point_sets = st.lists(st.tuples(coord, coord), min_size=3, max_size=8)


def _convex(points):
    hull = MultiPoint(points).convex_hull
    if hull.geom_type != "Polygon" or hull.area < 1e-2:
        return None
    ring = shapely.orient_polygons(hull).exterior.coords[:-1]
    # Reject slivers whose vertices are nearly collinear.
    if hull.area < 1e-3 * hull.length**2:
        return None
    return [tuple(p) for p in ring]


def _sample_in(ring, rng, n):
    v = np.array(ring)
    w = rng.dirichlet(np.ones(len(v)), n)
    return w @ v


@settings(max_examples=60, deadline=None)
@given(point_sets, point_sets, st.integers(0, 2**32 - 1))
def test_c_obstacle_contains_differences(pa, pb, seed):
    A, B = _convex(pa), _convex(pb)
    if A is None or B is None:
        return
    cob = c_obstacle(B, A)
    rng = np.random.default_rng(seed)
    a = _sample_in(A, rng, 40)
    b = _sample_in(B, rng, 40)
    # Include the vertex differences, which lie on the hull's boundary or inside it.
    d = np.concatenate([b - a, (np.array(B)[:, None, :] - np.array(A)[None, :, :]).reshape(-1, 2)])
    # The inputs are snapped to the 1e-9 grid before summing.
    assert np.all(shapely.distance(cob, shapely.points(d)) <= 1e-8)
    # The sum is not larger than it should be: the robot placed at any vertex
    # of the C-obstacle touches B without overlapping it.
    robot, ob = Polygon(A), Polygon(B)
    for x, y in cob.exterior.coords[:-1]:
        placed = affinity.translate(robot, x, y)
        assert placed.distance(ob) <= 1e-8
        assert placed.intersection(ob).area <= 1e-7


@settings(max_examples=40, deadline=None)
@given(point_sets, point_sets, st.integers(0, 2**32 - 1))
def test_c_obstacle_interior_points_overlap(pa, pb, seed):
    """Conversely, the robot placed at a point well inside the C-obstacle overlaps B."""
    A, B = _convex(pa), _convex(pb)
    if A is None or B is None:
        return
    cob = c_obstacle(B, A)
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = cob.bounds
    pts = np.column_stack([rng.uniform(xmin, xmax, 60), rng.uniform(ymin, ymax, 60)])
    sp = shapely.points(pts)
    inside = shapely.contains(cob, sp) & (shapely.distance(cob.boundary, sp) > 1e-6)
    robot, ob = Polygon(A), Polygon(B)
    for x, y in pts[inside]:
        assert affinity.translate(robot, x, y).intersection(ob).area > 0


# ---------------------------------------------------------------------------
# Regressions: what lies behind an edge changes in the middle of a merged edge
# ---------------------------------------------------------------------------


def _floor_task(obstacles, robot=None):
    return geo.Task(
        "t",
        robot,
        tuple(obstacles),
        (-5.0, -1.0, 5.0, 5.0),
        geo.box_ring(0, 1, 1, 2),
        geo.box_ring(0, 0, 1, 1),
        0.1,
        0.1,
        0.3,
    )


@pytest.mark.parametrize("robot", [None, ((-0.5, 0.0), (0.5, 0.0), (0.0, 1.0))])
def test_collinear_floors_keep_their_own_friction(robot):
    ice = geo.Obstacle(geo.box_ring(-6, -1, 2, 0), 0.05)
    rubber = geo.Obstacle(geo.box_ring(2, -1, 6, 0), 0.9)
    task = _floor_task([ice, rubber], robot)
    fs = build_free_space(task)
    for s in fs.surfaces:
        mid = (np.array(s.a) + np.array(s.b)) / 2
        hit = overlapping_obstacles(task, mid - STEP * np.array(s.normal))
        assert s.friction == max(task.obstacles[i].friction for i in hit), s
        # Where both touch, either may be the one the part meets.
        assert s.mu_lo == min(task.obstacles[i].friction for i in hit), s
    assert sorted({s.friction for s in fs.surfaces}) == [0.05, 0.9]
    assert len([s for s in fs.surfaces if s.mu_lo == 0.05]) in (1, 2)


def test_obstacle_touching_part_of_a_box_side_from_outside():
    """Only the part of the box side that the obstacle covers is a wall."""
    floor = geo.Obstacle(geo.box_ring(-6, -2, 6, 0), 0.3)
    outside = geo.Obstacle(geo.box_ring(-7, 0, -5, 3), 0.3)
    fs = build_free_space(_floor_task([floor, outside]))
    left = sorted(
        (min(e.a[1], e.b[1]), max(e.a[1], e.b[1]), e.surface is None)
        for ring in fs.rings
        for e in ring
        if e.a[0] == e.b[0] == -5.0
    )
    assert left == [(0.0, 3.0, False), (3.0, 5.0, True)]


def test_c_obstacle_with_extreme_dynamic_range():
    """Convex hulls of vertex sums misbehave for coordinates like 1e-261."""
    robot = [(0.0, 0.0), (1.0, 1.8641873516967337e-75), (5.920919522259002e-261, 1.0)]
    tri = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]
    assert c_obstacle(tri, robot).area == pytest.approx(3.0)


@pytest.mark.parametrize(
    "task", [geo.staircase(30, seed=2), geo.comb(4, seed=3), geo.chamfered_peg()], ids=lambda t: t.name
)
def test_sliced_obstacles_give_the_same_free_space(task):
    fs = build_free_space(task)
    cut = geo.sliced(task, 13)
    assert len(cut.obstacles) >= 13
    fs_cut = build_free_space(cut)
    assert fs.region.symmetric_difference(fs_cut.region).area < 1e-9
    # A cut through a slanted edge leaves a vertex on it that is collinear only
    # up to rounding, so a C-surface may come in several pieces: compare each
    # piece with the C-surface of the uncut task it lies on.
    assert sum(s.length for s in fs_cut.surfaces) == pytest.approx(sum(s.length for s in fs.surfaces))
    for s in fs_cut.surfaces:
        piece = LineString([s.a, s.b])
        (orig,) = [o for o in fs.surfaces if LineString([o.a, o.b]).buffer(1e-8).covers(piece)]
        assert np.allclose(s.normal, orig.normal, atol=1e-9) and s.friction == orig.friction
