"""The steps of the per-direction complex (finemotion.core.projection), one at a time.

Each step of :func:`build_complex` is checked on its own against brute force
with shapely or against geometry whose answer is known: rays against a
direct intersection with F's boundary, the faces against F's area, the
one-way ray faces against sampled velocities of the cone, the contact
successors against the floor's known stick and slide behaviour.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from shapely.geometry import LineString, Point, Polygon

from finemotion.core import mechanics as mech
from finemotion.core import projection as pj
from finemotion.core import tolerances
from finemotion.core.geometry import build_free_space
from finemotion.core.task import Obstacle, Task
from tests import geometries as geo

FLOOR = Obstacle(((-5, -1), (5, -1), (5, 0), (-5, 0)), 0.25)
BLOCK = Obstacle(((-1, 1), (1, 1), (1.5, 2), (-1, 2.5)), 0.25)


def _task(*obstacles, goal=((-1, 0), (1, 0), (1, 0.1), (-1, 0.1))) -> Task:
    return Task("t", None, tuple(obstacles), (-5, -1, 5, 5), ((0, 3), (1, 3), (1, 4)), goal, 0.1, 0.05, 0.25)


@lru_cache(maxsize=None)
def _space(name: str):
    task = {
        "floor": lambda: _task(FLOOR),
        "block": lambda: _task(FLOOR, BLOCK),
        "peg": geo.peg_in_hole,
        "staircase": lambda: geo.staircase(12, seed=2),
        "l_robot": geo.l_robot_scene,
    }[name]()
    return task, build_free_space(task)


SPACES = ("floor", "block", "peg", "staircase", "l_robot")
THETAS = (-math.pi / 2, -math.pi / 2 + 0.7, 0.3, 2.5, -2.9)


def _parts(name: str, theta: float, eps_v: float = 0.05, eta: float = pj.DEFAULT_ETA):
    """Steps 1-8 of build_complex, in its order: everything but contact behaviour."""
    task, space = _space(name)
    goal = Polygon(task.goal)
    cone, dirs = pj._widened_cone(theta, eps_v, eta)
    scale = pj._workspace_scale(space)
    A, B, surf = pj._boundary_arrays(space)
    goal_cuts, edge_sources, inner = pj._ray_sources(space, A, B, goal, (), scale)
    rays = pj._cast_rays(space, A, B, dirs, scale, edge_sources, inner)
    bsegs, bowner = pj._split_boundary(A, B, pj._boundary_cuts(rays, goal_cuts, None))
    faces, bseg_geoms = pj._arrangement_faces(space, bsegs, rays)
    parts = pj._vertex_cells(space, A)
    sides = pj._match_face_sides(faces, bsegs, bseg_geoms, 2 * pj.GEOM_TOL * scale)
    pj._face_cells(parts, faces, sides, bowner, surf, cone, pj.GEOM_TOL * scale)
    return dict(
        space=space,
        goal=goal,
        cone=cone,
        dirs=dirs,
        scale=scale,
        A=A,
        B=B,
        surf=surf,
        rays=rays,
        faces=faces,
        parts=parts,
        sides=sides,
        bsegs=bsegs,
    )


def _cone_velocities(cone, n: int = 401) -> np.ndarray:
    a = cone[0] + np.linspace(-cone[1], cone[1], n)
    return np.stack([np.cos(a), np.sin(a)], axis=1)


# ---------------------------------------------------------------------------
# Step 1: the widened cone
# ---------------------------------------------------------------------------


@given(st.floats(-math.pi, math.pi), st.floats(0.0, 1.2), st.floats(1e-6, 0.1))
def test_rays_follow_the_cone_widened_by_eta_and_behaviour_the_cone_widened_by_half(theta, eps_v, eta):
    cone, dirs = pj._widened_cone(theta, eps_v, eta)
    assert cone == (theta, eps_v + eta / 2)
    half = eps_v + eta
    edges = (theta + half, theta - half)
    assert sorted(dirs) == sorted([*edges, edges[0] + math.pi, edges[1] + math.pi])
    # The behaviour cone lies strictly inside the rays' cone: no ray is a
    # boundary of the cone the behaviours are tested with.
    assert all(mech.angular_distance(d, theta) > cone[1] for d in edges)


# ---------------------------------------------------------------------------
# Steps 2-3: ray sources and rays
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", SPACES)
@pytest.mark.parametrize("theta", THETAS)
def test_vertex_rays_are_exactly_the_directions_into_free_space(name, theta):
    _, space = _space(name)
    A, B, _ = pj._boundary_arrays(space)
    _, dirs = pj._widened_cone(theta, 0.05, pj.DEFAULT_ETA)
    got = {(tuple(p), a) for p, a, _ in pj._vertex_ray_sources(space, A, B - A, dirs)}
    want = set()
    for p in map(tuple, A):
        for a in dirs:
            step = 1e-4 * pj._unit(a)
            if space.region.contains(Point(p[0] + step[0], p[1] + step[1])):
                want.add((p, a))
    assert got == want


@pytest.mark.parametrize("name", SPACES)
def test_edge_rays_point_into_free_space(name):
    _, space = _space(name)
    A, B, _ = pj._boundary_arrays(space)
    D = B - A
    sources = [(e, 0.5) for e in range(len(A))]
    _, dirs = pj._widened_cone(0.4, 0.05, pj.DEFAULT_ETA)
    out = pj._edge_ray_sources(A, D, sources, dirs)
    assert out, "no edge ray at all"
    for e, u in sources:
        p = A[e] + u * D[e]
        got = {a for q, a, skip in out if skip == (e, e) and np.array_equal(q, p)}
        want = {a for a in dirs if space.region.contains(Point(*(p + 1e-4 * pj._unit(a))))}
        assert got == want, e


@pytest.mark.parametrize("name", SPACES)
@pytest.mark.parametrize("theta", THETAS)
def test_each_ray_ends_at_its_first_hit_on_the_boundary(name, theta):
    """Brute force: the nearest point where the ray meets F's boundary, by shapely."""
    _, space = _space(name)
    A, B, _ = pj._boundary_arrays(space)
    _, dirs = pj._widened_cone(theta, 0.05, pj.DEFAULT_ETA)
    scale = pj._workspace_scale(space)
    rays = pj._cast_rays(space, A, B, dirs, scale)
    sources = pj._vertex_ray_sources(space, A, B - A, dirs)
    assert len(rays) == len(sources)  # from inside F a ray always meets the boundary
    boundary = space.region.boundary
    for (s, e, edge, u), (p, a, _) in zip(rays, sources):
        assert s == tuple(p)
        far = np.asarray(s) + 100 * pj._unit(a)
        hits = LineString([s, far]).intersection(boundary)
        pts = [q for g in getattr(hits, "geoms", [hits]) for q in g.coords]
        first = min((q for q in pts if math.dist(q, s) > 1e-9), key=lambda q: math.dist(q, s))
        assert math.dist(first, e) < 1e-9
        assert math.dist(e, tuple(A[edge] + u * (B[edge] - A[edge]))) < 1e-12
        assert 0.0 <= u <= 1.0


def test_probe_then_full_length_equals_one_full_length_pass():
    _, space = _space("staircase")
    A, B, _ = pj._boundary_arrays(space)
    D = B - A
    _, dirs = pj._widened_cone(-1.0, 0.05, pj.DEFAULT_ETA)
    src = pj._vertex_ray_sources(space, A, D, dirs)
    P = np.asarray([s for s, _, _ in src])
    R = np.asarray([pj._unit(a) for _, a, _ in src])
    skip = np.asarray([k for _, _, k in src], dtype=int)
    scale = pj._workspace_scale(space)
    best_e, best_u = pj._first_hits(A, B, P, R, skip, scale, 1e-12 * scale)
    import shapely

    tree = shapely.STRtree(shapely.linestrings(np.stack([A, B], axis=1)))
    t, u, ri, ei = pj._ray_hits(tree, P, R, A, D, skip, np.arange(len(P)), 3.0 * scale, 1e-12 * scale)
    for r in range(len(P)):
        mine = np.isfinite(t) & (ri == r)
        k = np.flatnonzero(mine)[np.argmin(t[mine])]
        assert best_e[r] == ei[k] and best_u[r] == u[k]
    # The probe is short: most rays do stop within it on this task, so both passes ran.
    assert np.sum(np.isfinite(t) & (t <= 0.05 * scale)) > 0


def test_a_parallel_ray_does_not_hit_the_edge_it_runs_along():
    A = np.array([[0.0, 0.0], [0.0, 1.0]])
    B = np.array([[4.0, 0.0], [4.0, 1.0]])
    D = B - A
    import shapely

    tree = shapely.STRtree(shapely.linestrings(np.stack([A, B], axis=1)))
    P = np.array([[1.0, 0.0], [1.0, 0.5]])
    R = np.array([[1.0, 0.0], [0.0, 1.0]])
    skip = np.full((2, 2), -1)
    t, u, ri, ei = pj._ray_hits(tree, P, R, A, D, skip, np.arange(2), 10.0, 1e-12)
    valid = {(int(r), int(e)): (float(tt), float(uu)) for tt, uu, r, e in zip(t, u, ri, ei) if np.isfinite(tt)}
    # Ray 0 runs along edge 0 (parallel: no hit); ray 1 goes up to edge 1 at x = 1.
    assert (0, 0) not in valid
    assert valid == {(1, 1): (0.5, 0.25)}


def test_a_nearly_parallel_ray_hits_nothing_within_the_parallel_tolerance():
    import shapely

    A, B = np.array([[0.0, 0.0]]), np.array([[4.0, 0.0]])
    tree = shapely.STRtree(shapely.linestrings(np.stack([A, B], axis=1)))
    # From just below the edge, crossing its line at x = 2 (t = 1, u = 0.5)
    # with |unit ray x edge| = 4e-16, below RAY_PARALLEL_TOL.
    P, R = np.array([[1.0, -1e-16]]), np.array([[1.0, 1e-16]])
    args = (tree, P, R, A, B - A, np.full((1, 2), -1), np.arange(1), 10.0, 1e-12)
    t, u, _, _ = pj._ray_hits(*args)
    assert not np.isfinite(t).any()
    t, u, _, _ = pj._ray_hits(*args, parallel_tol=0.0)
    assert t.tolist() == [1.0] and u.tolist() == [0.5]


def test_a_ray_never_hits_the_edges_its_source_lies_on():
    """Even with no minimum distance, the skipped edges are not hits."""
    _, space = _space("block")
    A, B, _ = pj._boundary_arrays(space)
    D = B - A
    _, dirs = pj._widened_cone(0.3, 0.05, pj.DEFAULT_ETA)
    src = pj._vertex_ray_sources(space, A, D, dirs)
    src += pj._edge_ray_sources(A, D, [(e, 0.5) for e in range(len(A))], dirs)
    P = np.asarray([s for s, _, _ in src])
    R = np.asarray([pj._unit(a) for _, a, _ in src])
    skip = np.asarray([k for _, _, k in src], dtype=int)
    import shapely

    tree = shapely.STRtree(shapely.linestrings(np.stack([A, B], axis=1)))
    t, _, ri, ei = pj._ray_hits(tree, P, R, A, D, skip, np.arange(len(P)), 30.0, 0.0)
    ok = np.isfinite(t)
    assert ok.any()
    assert not ((ei[ok] == skip[ri[ok], 0]) | (ei[ok] == skip[ri[ok], 1])).any()


def test_classify_sources_interior_edge_and_outside_points():
    _, space = _space("block")
    A, B, _ = pj._boundary_arrays(space)
    scale = pj._workspace_scale(space)
    floor = next(e for e in range(len(A)) if A[e][1] == 0.0 and B[e][1] == 0.0)
    on_floor = tuple(A[floor] + 0.25 * (B[floor] - A[floor]))
    pts = [(0.0, 4.0), on_floor, (0.0, 1.5), (-5.0, 0.0), (0.0, -0.5)]
    inner, on_edge = pj._classify_sources(space, A, B, pts, scale)
    # Inside the block and inside the floor are dropped; F's corner is already a vertex.
    assert inner == [(0.0, 4.0)]
    assert len(on_edge) == 1 and on_edge[0][0] == floor and on_edge[0][1] == pytest.approx(0.25)
    # A point 1e-7 above the floor is on it at the default tolerance, inside F at a finer one.
    off = (on_floor[0], on_floor[1] + 1e-7)
    assert pj._classify_sources(space, A, B, [off], scale)[1] != []
    assert pj._classify_sources(space, A, B, [off], scale, tol=1e-9)[0] == [off]


# ---------------------------------------------------------------------------
# Step 4: boundary cuts
# ---------------------------------------------------------------------------


@given(st.lists(st.floats(-0.5, 1.5), max_size=8), st.floats(1e-14, 1e-3))
def test_split_boundary_tiles_each_edge_and_drops_cuts_near_its_ends(us, tol):
    A = np.array([[0.0, 0.0], [3.0, 0.0]])
    B = np.array([[3.0, 0.0], [3.0, 2.0]])
    segs, owner = pj._split_boundary(A, B, {0: list(us)}, tol=tol)
    inside = sorted({u for u in us if tol < u < 1 - tol})
    pieces = [s for s, o in zip(segs, owner) if o == 0]
    # Consecutive, from A[0] to B[0], cut exactly at A + u (B - A).
    assert pieces[0][0] == (0.0, 0.0) and pieces[-1][1] == (3.0, 0.0)
    assert all(p[1] == q[0] for p, q in zip(pieces[:-1], pieces[1:]))
    cuts = [p[1] for p in pieces[:-1]]
    assert cuts == [p for p in dict.fromkeys(tuple(A[0] + u * (B[0] - A[0])) for u in inside) if p != (3.0, 0.0)]
    assert [s for s, o in zip(segs, owner) if o == 1] == [((3.0, 0.0), (3.0, 2.0))]


def test_boundary_cuts_merge_ray_feet_goal_crossings_and_extra_cuts():
    rays = [((0, 1), (0, 0), 0, 0.5), ((1, 1), (1, 0), 2, 0.25)]
    cuts = pj._boundary_cuts(rays, {0: [0.75], 1: [0.1]}, {2: [0.9]})
    assert cuts == {0: [0.5, 0.75], 2: [0.25, 0.9], 1: [0.1]}
    assert pj._boundary_cuts([], {}, None) == {}


# ---------------------------------------------------------------------------
# Steps 5-8: faces, vertex, edge cells
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", SPACES)
@pytest.mark.parametrize("theta", THETAS[:3])
def test_faces_tile_free_space(name, theta):
    from shapely.ops import unary_union

    p = _parts(name, theta)
    area = p["space"].region.area
    faces = p["faces"]
    assert sum(f.area for f in faces) == pytest.approx(area, rel=1e-9)
    assert unary_union(faces).area == pytest.approx(area, rel=1e-9)
    assert all(f.exterior.is_ccw for f in faces)
    # Every ray segment lies on the faces' boundaries (it cuts F).
    edges = unary_union([f.boundary for f in faces]).buffer(1e-9)
    assert all(edges.covers(LineString([s, e])) for s, e, _, _ in p["rays"] if s != e)


@pytest.mark.parametrize("name", SPACES)
def test_vertex_cells_are_the_vertices_of_free_space_in_ring_order(name):
    _, space = _space(name)
    A, B, _ = pj._boundary_arrays(space)
    parts = pj._vertex_cells(space, A)
    assert len(parts.cells) == len(A)
    for i, c in enumerate(parts.cells):
        assert c.kind == pj.VERTEX and c.geom.coords[0] == tuple(A[i])
        assert parts.vertex_index[pj.point_key(tuple(A[i]))] == i
        i_in, i_out = parts.vertex_edges[i]
        assert i_out == i and tuple(B[i_in]) == tuple(A[i])  # the incoming edge ends here


@pytest.mark.parametrize("name", SPACES)
def test_face_sides_are_matched_to_the_boundary_exactly_when_they_lie_on_it(name):
    p = _parts(name, 0.3)
    boundary = p["space"].region.boundary
    tol = pj.GEOM_TOL * p["scale"]
    k = 0
    for rings in p["sides"].rings:
        for coords in rings:
            for i in range(len(coords)):
                a, b = coords[i], coords[(i + 1) % len(coords)]
                on = boundary.distance(Point((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)) <= tol / 10
                assert (p["sides"].dist[k] <= tol) == on, (a, b)
                if on:
                    piece = p["bsegs"][int(p["sides"].nearest[k])]
                    assert LineString(piece).buffer(1e-9).covers(LineString([a, b]))
                k += 1
    assert k == len(p["sides"].dist)


@pytest.mark.parametrize("name", SPACES)
@pytest.mark.parametrize("theta", THETAS)
def test_edge_cells_partition_the_c_surfaces_and_leave_into_the_face_beside_them(name, theta):
    p = _parts(name, theta)
    parts, space = p["parts"], p["space"]
    edges = [i for i, c in enumerate(parts.cells) if c.kind == pj.EDGE]
    assert len(edges) == len(parts.edge_cells) == len(parts.edge_ends)
    length = sum(math.dist(*parts.edge_ends[i]) for i in edges)
    assert length == pytest.approx(sum(s.length for s in space.surfaces), rel=1e-9)
    for i in edges:
        c = parts.cells[i]
        face = parts.cells[c.leave_face]
        assert face.kind == pj.FACE
        seg = LineString(parts.edge_ends[i])
        assert face.geom.boundary.buffer(1e-9).covers(seg)
        s = space.surfaces[c.surface]
        assert LineString([s.a, s.b]).buffer(1e-9).covers(seg)
    assert all(c.leave_face is None for c in parts.cells if c.kind != pj.EDGE)


@pytest.mark.parametrize("name", SPACES)
@pytest.mark.parametrize("theta", THETAS)
def test_face_transitions_match_sampled_velocities_and_are_one_way(name, theta):
    """A face reaches the faces and edges across a side iff some velocity of the cone crosses it."""
    p = _parts(name, theta)
    parts, cone = p["parts"], p["cone"]
    v = _cone_velocities(cone)
    for lst in parts.seg_faces.values():
        for fid, out_angle in lst:
            want = float(np.max(v @ pj._unit(out_angle))) > 0
            assert pj._crosses(cone, out_angle) == want
    pj._ray_face_crossings(parts, cone)
    cells = parts.cells
    for f, c in enumerate(cells):
        if c.kind != pj.FACE:
            continue
        for g in c.succ:
            if cells[g].kind == pj.FACE:
                assert f not in cells[g].succ, "a ray face crossed both ways"


def test_face_side_on_the_workspace_box_makes_the_face_bad_only_when_the_cone_crosses_it():
    for theta, bad in ((math.pi / 2, True), (-math.pi / 2, False)):
        p = _parts("floor", theta)
        # Faces on the box's top side only (those on its left or right sides
        # may cross those under either command).
        top = [
            f
            for f, c in enumerate(p["parts"].cells)
            if c.kind == pj.FACE and c.geom.bounds[3] == 5.0 and -5.0 < c.geom.bounds[0] and c.geom.bounds[2] < 5.0
        ]
        assert top and all(p["parts"].cells[f].bad == bad for f in top)
        if bad:
            assert all("workspace" in p["parts"].cells[f].reason for f in top)


# ---------------------------------------------------------------------------
# Step 9: contact behaviour
# ---------------------------------------------------------------------------


def _contact(name, theta, eps_v=0.05):
    p = _parts(name, theta, eps_v)
    pj._ray_face_crossings(p["parts"], p["cone"])
    pj._add_contact_behaviour(p["space"], p["parts"], p["A"], p["B"], p["surf"], p["cone"], p["goal"], 0.05)
    return p


def test_edge_pieces_are_ordered_along_their_surface_and_touch_end_to_end():
    p = _parts("block", 0.3)
    surfaces = p["space"].surfaces
    pieces_on, order, ends = pj._edge_pieces(p["parts"], surfaces)
    assert sorted(order) == sorted(p["parts"].edge_cells.values())
    end_of = dict(zip(order, ends))
    for s_idx, lst in pieces_on.items():
        s = surfaces[s_idx]
        chain = [end_of[ec] for _, ec in lst]
        assert [u for u, _ in lst] == sorted(u for u, _ in lst)
        assert math.dist(chain[0][0], s.a) < 1e-9 and math.dist(chain[-1][1], s.b) < 1e-9
        assert all(math.dist(x[1], y[0]) < 1e-9 for x, y in zip(chain[:-1], chain[1:]))


def test_straight_down_onto_the_floor_sticks_everywhere_on_it():
    p = _contact("floor", -math.pi / 2)
    cells = p["parts"].cells
    floor = [c for c in cells if c.kind == pj.EDGE]
    assert floor and all(c.may_stop and not c.bad for c in floor)
    assert all(cells[s].kind != pj.EDGE for c in floor for s in c.succ)  # no slide
    assert all(c.succ == sorted(set(c.succ)) for c in cells)


def test_down_right_outside_the_friction_cone_slides_right_along_the_floor():
    p = _contact("floor", -math.pi / 2 + 1.0)  # 57° off the normal, φ = atan 0.25 = 14°
    cells = p["parts"].cells
    floor = sorted((c.geom.bounds[0], i) for i, c in enumerate(cells) if c.kind == pj.EDGE)
    assert len(floor) > 2
    for (_, i), (_, j) in zip(floor[:-1], floor[1:]):
        assert j in cells[i].succ and not cells[i].may_stop
    assert all(
        cells[s].geom.bounds[0] >= cells[i].geom.bounds[0]
        for _, i in floor
        for s in cells[i].succ
        if cells[s].kind != pj.FACE
    )
    # The last piece slides into the floor's right end, a vertex on the workspace box.
    end = cells[floor[-1][1]].succ
    assert any(cells[s].kind == pj.VERTEX and cells[s].bad for s in end)


def test_faces_reach_a_vertex_only_when_the_cone_points_into_it():
    p = _parts("peg", -math.pi / 2)
    parts, cone = p["parts"], p["cone"]
    sectors_at = pj._face_vertex_entries(parts, cone)
    assert sum(len(v) for v in sectors_at.values()) == len(parts.face_vertex_sectors)
    v = _cone_velocities(cone)
    for fid, vc, a_from, a_to in parts.face_vertex_sectors:
        # Brute force: some velocity arrives at the vertex from inside the
        # face's sector, i.e. its reverse points into the sector.
        width = (a_to - a_from) % (2 * math.pi)
        rev = np.arctan2(-v[:, 1], -v[:, 0])
        inside = ((rev - a_from) % (2 * math.pi)) <= width
        if inside[1:-1].any():
            assert vc in parts.cells[fid].succ
        elif not inside.any():
            assert vc not in parts.cells[fid].succ


# ---------------------------------------------------------------------------
# The assembled complex and its tolerances
# ---------------------------------------------------------------------------


def test_cell_declares_leave_face():
    assert "leave_face" in {f.name for f in dataclasses.fields(pj.Cell)}
    cx = pj.build_complex(_space("peg")[1], -math.pi / 2, 0.1, Polygon(_space("peg")[0].goal))
    edges = [c for c in cx.cells if c.kind == pj.EDGE]
    assert edges and all(cx.cells[c.leave_face].kind == pj.FACE for c in edges)


def test_build_complex_keeps_the_callers_splits_separate_from_its_own():
    task, space = _space("floor")
    floor = next(k for k, e in enumerate(e for r in space.rings for e in r) if e.surface is not None)
    extra = {floor: [0.123]}
    before = {k: list(v) for k, v in extra.items()}
    cx = pj.build_complex(space, -math.pi / 2, 0.05, Polygon(task.goal), splits=extra)
    assert extra == before
    x = -5 + 0.123 * 10
    assert any(c.kind == pj.EDGE and abs(c.geom.coords[0][0] - x) < 1e-9 for c in cx.cells)


def test_locate_falls_back_to_its_tolerance():
    task, space = _space("floor")
    cx = pj.build_complex(space, -math.pi / 2, 0.05, Polygon(task.goal))
    off = Point(0.0, 5.0 + 5e-7)  # just outside the workspace
    assert cx.locate(off) and cx.locate(off) == cx.locate(Point(0.0, 5.0))
    assert cx.locate(off, tol=1e-7) == []
    assert tolerances.LOCATE_TOL == 10 * tolerances.GEOM_TOL


@settings(max_examples=60, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(0.0, 1.5))
def test_crosses_agrees_with_sampled_velocities(out_angle, half):
    cone = (0.3, half)
    v = _cone_velocities(cone, 2001)
    best = float(np.max(v @ pj._unit(out_angle)))
    if abs(best) > 1e-3:  # away from tangency, where sampling cannot decide
        assert pj._crosses(cone, out_angle) == (best > 0)
