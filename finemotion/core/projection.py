"""Forward projections and strong/weak backprojections for one command.

DESIGN §4.3–4.4 (LMT §2, Figs. 6–10; Erdmann's backprojections).  For a
commanded direction θ with control error ε_v (time-varying inside the cone)
free space is cut by the lines through every vertex of F (and every point
where the goal's boundary crosses a C-surface) parallel to the two extreme
directions of the cone *widened* by ``eta``.  Inside a 2-D cell of
that complex the flow is uniform, and a cell face lying on such a line is
crossed one way or not at all.  C-surfaces are split where rays land and
where the goal boundary crosses them (1-D cells); vertices of F are 0-D cells.

The *transition graph* over those cells over-approximates every trajectory:
a cell's successors are every cell the widened cone may carry the part into,
with the contact rules of :mod:`finemotion.core.mechanics`.  Then

* strong backprojection = least fixed point: a cell joins when it cannot
  end outside the goal, cannot reach the workspace boundary, and all its
  successors have joined.  Cycles never join unless they are *transient*
  (every velocity in them makes progress along θ, so the part leaves them
  in finite time);
* weak backprojection = cells with some path to a place where the motion
  may end inside the goal;
* forward projection of a set = the cells reachable from it, with the
  places where the motion may end and the failure modes reachable.

Termination here is by the motion ending (sticking, or sliding slower than
the stop threshold).  Because both directions use the same graph,
``c ∈ strong(G) ⇔ forward(c) ends only in G`` holds by construction; the
simulator (:mod:`finemotion.core.simulate`) is the independent check.

Limits (stated, not hidden): the abstraction is conservative, so near the
boundaries of the true pre-image it may leave out points that would succeed
(never the reverse); motion *through* the goal without stopping does not
count as reaching it (position termination is the synthesis layer's job).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
import shapely
from shapely.geometry import LineString, Point as ShPoint, Polygon
from shapely.ops import unary_union

from . import mechanics as mech
from . import tolerances
from .geometry import FreeSpace, GEOM_TOL
from .task import DEFAULT_STOP_SPEED_FRACTION, Point

#: Default widening of the control cone (radians).  Rays are cast along the
#: widened cone's edges and behaviour is tested with the widened cone, which
#: keeps ray faces one-way and only ever adds behaviours.
DEFAULT_ETA = tolerances.DEFAULT_ETA

FACE, EDGE, VERTEX = 0, 1, 2
KIND_NAMES = {FACE: "face", EDGE: "edge", VERTEX: "vertex"}


@dataclass
class Cell:
    """One cell of the per-direction complex."""

    kind: int
    geom: object
    surface: Optional[int] = None  # C-surface index for EDGE cells
    may_stop: bool = False
    in_goal: bool = False
    bad: bool = False  # may reach the workspace boundary or has an unmodelled behaviour
    reason: str = ""
    succ: List[int] = field(default_factory=list)


@dataclass
class Complex:
    """The cell complex and transition graph for one commanded direction."""

    theta: float
    eps_v: float
    eta: float
    cells: List[Cell]
    tree: object  # STRtree over cell geometries
    transient_scc: List[bool] = field(default_factory=list)
    scc_of: List[int] = field(default_factory=list)
    #: Strongly connected components, successors' components first.
    components: List[List[int]] = field(default_factory=list)

    def locate(self, geom) -> List[int]:
        """Indices of the cells whose closure meets ``geom``."""
        hits = self.tree.query(geom, predicate="intersects")
        if len(hits) == 0:
            # Points rounded just off a cell boundary: fall back to a tolerance.
            hits = self.tree.query(geom.buffer(GEOM_TOL * 10), predicate="intersects")
        return sorted(int(h) for h in hits)


@dataclass
class Preimage:
    """Strong and weak backprojection of a goal for one command."""

    complex: Complex
    strong: List[bool]
    weak: List[bool]

    def _region(self, flags) -> object:
        faces = [c.geom for c, f in zip(self.complex.cells, flags) if f and c.kind == FACE]
        return unary_union(faces) if faces else Polygon()

    @functools.cached_property
    def strong_region(self):
        """Union of the strong pre-image's 2-D cells (a shapely geometry)."""
        return self._region(self.strong)

    @functools.cached_property
    def weak_region(self):
        return self._region(self.weak)

    def strong_contains(self, geom) -> bool:
        """Every cell whose closure meets ``geom`` is in the strong pre-image.

        This is the conservative membership test: a point on the border of
        two cells is inside only if both are.
        """
        idx = self.complex.locate(geom)
        return bool(idx) and all(self.strong[i] for i in idx)

    def weak_contains(self, geom) -> bool:
        idx = self.complex.locate(geom)
        return any(self.weak[i] for i in idx)


@dataclass
class ForwardProjection:
    """Where a command may take the part from a set (DESIGN §1)."""

    rest: List[object]  # geometries of places where the motion may end
    rest_cells: List[int]
    may_escape: bool
    may_not_stop: bool
    unmodelled: bool
    reached: List[int]

    def ends_only_in(self, goal_cells_flags) -> bool:
        return (not self.may_escape and not self.may_not_stop and not self.unmodelled
                and all(goal_cells_flags[i] for i in self.rest_cells))


# ---------------------------------------------------------------------------
# Building the complex
# ---------------------------------------------------------------------------

def _unit(a: float) -> np.ndarray:
    return np.array([math.cos(a), math.sin(a)])


def _boundary_arrays(space: FreeSpace):
    """Segments of F's boundary as arrays, with ring structure."""
    A, B, surf = [], [], []
    for ring in space.rings:
        for e in ring:
            A.append(e.a)
            B.append(e.b)
            surf.append(-1 if e.surface is None else e.surface)
    return np.asarray(A, float), np.asarray(B, float), np.asarray(surf, int)


def _cast_rays(space: FreeSpace, A: np.ndarray, B: np.ndarray, dirs: Sequence[float], scale: float,
               extra_sources: Sequence[Tuple[int, float]] = (),
               point_sources: Sequence[Point] = ()):
    """Rays from every F vertex along ``dirs`` into F, clipped at the first hit.

    Returns a list of (start, end, edge_index, t_on_edge) for rays that
    enter F's interior.  A ray leaving a vertex along an incident edge or
    into the obstacle is skipped.
    """
    n_edges = len(A)
    rays = []
    if n_edges == 0:
        return rays
    D = B - A
    eps_t = 1e-12 * scale
    ring_start = 0
    starts, ds, skip_pairs = [], [], []
    for ring in space.rings:
        m = len(ring)
        for k in range(m):
            i_out = ring_start + k
            i_in = ring_start + (k - 1) % m
            v = A[i_out]
            t_in = math.atan2(*(D[i_in][::-1]))
            t_out = math.atan2(*(D[i_out][::-1]))
            # Free wedge at the vertex: from t_out counter-clockwise to −t_in.
            wedge = (t_in + math.pi - t_out) % mech.TWO_PI
            for a in dirs:
                off = (a - t_out) % mech.TWO_PI
                if 1e-9 < off < wedge - 1e-9:
                    starts.append(v)
                    ds.append(_unit(a))
                    skip_pairs.append((i_in, i_out))
        ring_start += m
    # Points inside a boundary edge (where the goal's boundary crosses it):
    # rays go into the open half-plane on F's side of that edge.
    for e, u in extra_sources:
        t_e = math.atan2(*(D[e][::-1]))
        for a in dirs:
            off = (a - t_e) % mech.TWO_PI
            if 1e-9 < off < math.pi - 1e-9:
                starts.append(A[e] + u * D[e])
                ds.append(_unit(a))
                skip_pairs.append((e, e))
    for p in point_sources:
        for a in dirs:
            starts.append(np.asarray(p, float))
            ds.append(_unit(a))
            skip_pairs.append((-1, -1))
    if not starts:
        return rays
    P = np.asarray(starts)
    R = np.asarray(ds)
    tree = shapely.STRtree(shapely.linestrings(np.stack([A, B], axis=1)))
    skip = np.asarray(skip_pairs, dtype=int)
    # Most rays stop near their source: a short probe first, then the full
    # length for the rays it did not stop.  A valid hit within the probe is
    # the first hit of the whole ray, so the result is the same.
    best_t = np.full(len(P), np.inf)
    best_e = np.full(len(P), -1)
    best_u = np.zeros(len(P))
    todo = np.arange(len(P))
    for length in (0.05 * scale, 3.0 * scale):
        if not len(todo):
            break
        t, u, ri, ei = _ray_hits(tree, P, R, A, D, skip, todo, length, eps_t)
        np.minimum.at(best_t, ri, t)
        hit = np.isfinite(t) & (t == best_t[ri])
        best_e[ri[hit]] = ei[hit]
        best_u[ri[hit]] = u[hit]
        todo = todo[~np.isfinite(best_t[todo])]
    rays = []
    for r in range(len(P)):
        e = int(best_e[r])
        if e < 0:
            continue
        uu = min(1.0, max(0.0, float(best_u[r])))
        end = A[e] + uu * D[e]
        rays.append((tuple(P[r]), (float(end[0]), float(end[1])), e, uu))
    return rays


def _ray_hits(tree, P, R, A, D, skip, todo, length: float, eps_t: float):
    """Valid (ray, edge) hits of rays ``todo`` cut at ``length``: t (inf when not valid), u, ray, edge."""
    lines = shapely.linestrings(np.stack([P[todo], P[todo] + R[todo] * length], axis=1))
    qi, ei = tree.query(lines, predicate="intersects")
    ri = todo[qi]
    Rr, Pr, Ae, De = R[ri], P[ri], A[ei], D[ei]
    denom = Rr[:, 0] * De[:, 1] - Rr[:, 1] * De[:, 0]
    diff = Ae - Pr
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (diff[:, 0] * De[:, 1] - diff[:, 1] * De[:, 0]) / denom
        u = (diff[:, 0] * Rr[:, 1] - diff[:, 1] * Rr[:, 0]) / denom
    # t <= length: a hit GEOS reports just past the probe's end is left to
    # the longer pass, which also sees every edge before it.
    ok = (np.abs(denom) > 1e-15) & (t > eps_t) & (t <= length) & (u >= -1e-12) & (u <= 1 + 1e-12)
    ok &= (ei != skip[ri, 0]) & (ei != skip[ri, 1])
    return np.where(ok, t, np.inf), u, ri, ei


def _classify_sources(space: FreeSpace, A, B, points, scale: float):
    """Split extra ray sources into interior points and (edge, parameter) pairs."""
    inner, on_edge = [], []
    if not len(points):
        return inner, on_edge
    region = space.region
    D = B - A
    L2 = np.einsum("ij,ij->i", D, D)
    for p in points:
        p = np.asarray(p, float)
        u = np.clip(np.einsum("ij,ij->i", p - A, D) / L2, 0.0, 1.0)
        dist = np.hypot(*(A + u[:, None] * D - p).T)
        e = int(np.argmin(dist))
        if dist[e] <= GEOM_TOL * scale:
            if 1e-12 < u[e] < 1 - 1e-12:
                on_edge.append((e, float(u[e])))
        elif region.contains(ShPoint(p)):
            inner.append(tuple(p))
    return inner, on_edge


def _split_boundary(A, B, splits: Dict[int, List[float]]):
    """Boundary edges split at the given parameters, as coordinate pairs."""
    segs, owner = [], []
    for e in range(len(A)):
        us = sorted(set(u for u in splits.get(e, []) if 1e-12 < u < 1 - 1e-12))
        pts = [tuple(A[e])] + [tuple(A[e] + u * (B[e] - A[e])) for u in us] + [tuple(B[e])]
        for p, q in zip(pts[:-1], pts[1:]):
            if p != q:
                segs.append((p, q))
                owner.append(e)
    return segs, owner


def _goal_splits(A, B, goal) -> Dict[int, List[float]]:
    """Parameters where the goal's boundary crosses each boundary edge."""
    out: Dict[int, List[float]] = {}
    if goal is None or goal.is_empty:
        return out
    gb = goal.boundary
    for e in range(len(A)):
        seg = LineString([A[e], B[e]])
        if not seg.intersects(gb):
            continue
        inter = seg.intersection(gb)
        d = B[e] - A[e]
        L2 = float(d @ d)
        pts = []
        for g in getattr(inter, "geoms", [inter]):
            pts.extend(g.coords)
        for x, y in pts:
            out.setdefault(e, []).append(float(((x - A[e][0]) * d[0] + (y - A[e][1]) * d[1]) / L2))
    return out


def point_key(p) -> Tuple[float, float]:
    """A point rounded to 1e-9: how cells of one complex find shared vertices."""
    return (round(p[0], 9), round(p[1], 9))


def _face_rings(faces) -> List[List[List[Tuple[float, float]]]]:
    """Per face, its rings (exterior first) as open lists of (x, y) tuples."""
    if not faces:
        return []
    rings, owner = shapely.get_rings(np.asarray(faces, dtype=object), return_index=True)
    coords, ring_of = shapely.get_coordinates(rings, return_index=True)
    bounds = [0, *(np.flatnonzero(np.diff(ring_of)) + 1).tolist(), len(coords)]
    pts = list(map(tuple, coords.tolist()))
    out: List[List[List[Tuple[float, float]]]] = [[] for _ in faces]
    for f, lo, hi in zip(owner.tolist(), bounds[:-1], bounds[1:]):
        out[f].append(pts[lo:hi - 1])  # rings are closed: drop the repeated point
    return out


def build_complex(space: FreeSpace, theta: float, eps_v: float, goal=None, *,
                  eta: float = DEFAULT_ETA,
                  stop_speed_fraction: float = DEFAULT_STOP_SPEED_FRACTION,
                  splits: Optional[Dict[int, List[float]]] = None,
                  point_sources: Sequence[Point] = ()) -> Complex:
    """Cell complex and transition graph for command θ (DESIGN §4.3–4.4).

    Parameters
    ----------
    space : FreeSpace
    theta : commanded direction (radians)
    eps_v : control error half-angle (radians), ``0 <= eps_v < pi/2``
    goal : shapely Polygon or None
        C-surfaces are split where its boundary crosses them so that every
        1-D cell is inside or outside it.
    eta : widening of the cone (radians), > 0
    stop_speed_fraction : the executor's stop threshold (fraction of the
        nominal speed); slides slower than this count as stopping.
    splits : {boundary edge index: [parameters in (0, 1)]}, optional
        Extra cut points on F's boundary edges (edge order as in
        ``space.rings``), so that 1-D cells nest inside caller-defined
        intervals.
    point_sources : points of F's interior, optional
        Extra ray sources (rays in all four directions), e.g. the corners of
        a start piece, so that free cells split along its shadow.
    """
    # Rays follow the cone widened by eta; behaviour is tested with the cone
    # widened by eta/2, so a sector bounded by rays is entered only if the
    # true cone really points into it, and still only behaviours are added.
    half = eps_v + eta
    cone = (theta, eps_v + eta / 2)
    xmin, ymin, xmax, ymax = space.workspace
    scale = max(xmax - xmin, ymax - ymin, 1.0)
    A, B, surf = _boundary_arrays(space)
    dirs = [theta + half, theta - half, theta + half + math.pi, theta - half + math.pi]
    goal_splits = _goal_splits(A, B, goal)
    inner, on_edge = _classify_sources(space, A, B, point_sources, scale)
    for e, u in on_edge:
        goal_splits.setdefault(e, []).append(u)
    rays = _cast_rays(space, A, B, dirs, scale,
                      [(e, u) for e, us in goal_splits.items() for u in us if 1e-12 < u < 1 - 1e-12],
                      inner)
    extra_splits = splits
    splits: Dict[int, List[float]] = {}
    for _, _, e, u in rays:
        splits.setdefault(e, []).append(u)
    for e, us in goal_splits.items():
        splits.setdefault(e, []).extend(us)
    for e, us in (extra_splits or {}).items():
        splits.setdefault(e, []).extend(us)
    bsegs, bowner = _split_boundary(A, B, splits)
    # Ray ends coincide with split points (same formula), so each foot is a
    # shared vertex after noding.  Whole arrays go to GEOS at once.
    ray_segs = [(s, e) for s, e, _, _ in rays if s != e]
    bseg_geoms = shapely.linestrings(np.asarray(bsegs, float).reshape(-1, 2, 2))
    all_lines = bseg_geoms
    if ray_segs:
        all_lines = np.concatenate([bseg_geoms, shapely.linestrings(np.asarray(ray_segs, float))])
    noded = shapely.union_all(all_lines)
    raw_faces = shapely.get_parts(shapely.polygonize([noded]))
    region = space.region
    shapely.prepare(region)
    keep = np.zeros(len(raw_faces), bool)
    if len(raw_faces):
        keep = (shapely.area(raw_faces) > 0) & shapely.contains(region, shapely.point_on_surface(raw_faces))
    faces = list(shapely.orient_polygons(raw_faces[keep], exterior_cw=False))

    cells: List[Cell] = []
    # Boundary segments (after noding) -> owner edge via nearest lookup on midpoints.
    btree = shapely.STRtree(bseg_geoms)

    # Vertex cells: every vertex of F.
    vertex_index: Dict[Tuple[float, float], int] = {}
    ring_start = 0
    vertex_edges = {}
    for ring in space.rings:
        m = len(ring)
        for k in range(m):
            i_out = ring_start + k
            i_in = ring_start + (k - 1) % m
            p = tuple(A[i_out])
            vertex_index[point_key(p)] = len(cells)
            vertex_edges[len(cells)] = (i_in, i_out)
            cells.append(Cell(VERTEX, None))
        ring_start += m
    if cells:  # the vertex points, made in one batch
        for c, g in zip(cells, shapely.points(A[: len(cells)])):
            c.geom = g

    edge_cells: Dict[Tuple, int] = {}
    edge_ends: Dict[int, Tuple[Tuple[float, float], Tuple[float, float]]] = {}
    seg_faces: Dict[Tuple, List[Tuple[int, np.ndarray]]] = {}
    face_vertex_sectors: List[Tuple[int, int, float, float]] = []  # (face cell, vertex cell, from, to)
    face_ids = []
    # One nearest-boundary query for every ring segment of every face.
    rings_of = _face_rings(faces)
    # A face segment equal to a split boundary segment is found by its end
    # keys; the rest (ray segments, and any piece GEOS noded differently)
    # fall back to the nearest boundary segment by midpoint.
    seg_of_key: Dict[Tuple, Optional[int]] = {}
    memo: Dict[Tuple[float, float], Tuple[float, float]] = {}

    def key_of(p):  # point_key, once per distinct point
        k = memo.get(p)
        if k is None:
            k = memo[p] = point_key(p)
        return k

    for k, (p, q) in enumerate(bsegs):
        kp, kq = key_of(p), key_of(q)
        kk = (kp, kq) if kp < kq else (kq, kp)
        # Keys shared by two segments, or by both ends of a tiny one, are
        # ambiguous: those go to the nearest-segment query.
        seg_of_key[kk] = None if (kk in seg_of_key or kp == kq) else k
    keys_of = [[[key_of(p) for p in c] for c in rs] for rs in rings_of]
    all_segs = [(c[i], c[(i + 1) % len(c)]) for rs in rings_of for c in rs for i in range(len(c))]
    all_keys = [(ks[i], ks[(i + 1) % len(ks)]) for rk in keys_of for ks in rk for i in range(len(ks))]
    nearest_all = np.full(len(all_segs), -1)
    dist_all = np.full(len(all_segs), np.inf)
    misses = []
    for j, (kp, kq) in enumerate(all_keys):
        k = seg_of_key.get((kp, kq) if kp < kq else (kq, kp))
        if k is None:
            misses.append(j)
        else:
            nearest_all[j], dist_all[j] = k, 0.0
    if misses:
        mids = [((all_segs[j][0][0] + all_segs[j][1][0]) / 2, (all_segs[j][0][1] + all_segs[j][1][1]) / 2)
                for j in misses]
        # Only distances up to the boundary tolerance matter below.
        near, dist = btree.query_nearest(shapely.points(mids), max_distance=2 * GEOM_TOL * scale,
                                         return_distance=True, all_matches=False)
        miss = np.asarray(misses)
        nearest_all[miss[near[0]]] = near[1]
        dist_all[miss[near[0]]] = dist
    cursor = 0
    boundary_tol = GEOM_TOL * scale
    for f, rings, ring_keys in zip(faces, rings_of, keys_of):
        fid = len(cells)
        face_ids.append(fid)
        cells.append(Cell(FACE, f))
        for coords, keys in zip(rings, ring_keys):
            m = len(coords)
            for i in range(m):
                p, q = coords[i], coords[(i + 1) % m]
                dx, dy = q[0] - p[0], q[1] - p[1]
                ln = math.hypot(dx, dy) or 1e-300
                out_angle = math.atan2(-dx / ln, dy / ln)
                kp, kq = keys[i], keys[(i + 1) % m]
                key = (kp, kq) if kp < kq else (kq, kp)
                j = cursor + i
                if dist_all[j] <= boundary_tol:
                    e = bowner[int(nearest_all[j])]
                    s = int(surf[e])
                    if s < 0:
                        # Workspace box: crossing it is failure.
                        if mech.arcs_intersect(cone, (out_angle, math.pi / 2)):
                            cells[fid].bad = True
                            cells[fid].reason = "may leave the workspace"
                        continue
                    if key not in edge_cells:
                        edge_cells[key] = len(cells)
                        # Geometry made in one batch by _add_contact_behaviour.
                        cells.append(Cell(EDGE, None, surface=s))
                        edge_ends[len(cells) - 1] = (p, q)
                    ec = edge_cells[key]
                    cells[ec].succ.append(fid)  # leaving is filtered below
                    cells[ec].leave_face = fid  # type: ignore[attr-defined]
                    if mech.arcs_intersect(cone, (out_angle, math.pi / 2)):
                        cells[fid].succ.append(ec)
                else:
                    seg_faces.setdefault(key, []).append((fid, out_angle))
            cursor += m
            # Angular sector of this face at each F vertex on its boundary.
            for i in range(m):
                vc = vertex_index.get(keys[i])
                if vc is None:
                    continue
                prev_p, nxt_p = coords[(i - 1) % m], coords[(i + 1) % m]
                a_from = math.atan2(nxt_p[1] - coords[i][1], nxt_p[0] - coords[i][0])
                a_to = math.atan2(prev_p[1] - coords[i][1], prev_p[0] - coords[i][0])
                face_vertex_sectors.append((fid, vc, a_from, a_to))

    # Face-to-face crossings through ray segments: one-way by construction.
    for key, lst in seg_faces.items():
        for fid, out_angle in lst:
            if mech.arcs_intersect(cone, (out_angle, math.pi / 2)):
                for gid, _ in lst:
                    if gid != fid:
                        cells[fid].succ.append(gid)

    _add_contact_behaviour(space, cells, edge_cells, edge_ends, vertex_index, vertex_edges,
                           face_vertex_sectors, A, B, surf, cone, goal, stop_speed_fraction)
    tree = shapely.STRtree([c.geom for c in cells])
    cx = Complex(theta=theta, eps_v=eps_v, eta=eta, cells=cells, tree=tree)
    _mark_sccs(cx)
    return cx


def _add_contact_behaviour(space, cells, edge_cells, edge_ends, vertex_index, vertex_edges,
                           face_vertex_sectors, A, B, surf, cone, goal, stop_speed_fraction):
    """Successors of edge and vertex cells, and face-to-vertex transitions."""
    surfaces = space.surfaces
    stop_of = [mech.stop_angle(s.friction, stop_speed_fraction) for s in surfaces]
    phi_of = [math.atan(s.friction) for s in surfaces]
    normal_of = [mech.angle_of(s.normal) for s in surfaces]
    goal_prepared = None
    if goal is not None and not goal.is_empty:
        goal_prepared = goal.buffer(GEOM_TOL)
        shapely.prepare(goal_prepared)

    # Edge pieces ordered along each boundary edge, to find slide neighbours.
    pieces_on: Dict[int, List[Tuple[float, int]]] = {}
    order = list(edge_cells.values())
    ends = []
    for ec in order:
        c = cells[ec]
        p, q = edge_ends[ec]
        # Orient the piece like its C-surface (F on the left of a -> b).
        s = surfaces[c.surface]
        tx, ty = s.b[0] - s.a[0], s.b[1] - s.a[1]
        if (q[0] - p[0]) * tx + (q[1] - p[1]) * ty < 0:
            p, q = q, p
        ends.append((p, q))
        u0 = ((p[0] - s.a[0]) * tx + (p[1] - s.a[1]) * ty) / (tx * tx + ty * ty)
        pieces_on.setdefault(c.surface, []).append((u0, ec))
    for lst in pieces_on.values():
        lst.sort()
    if order:
        geoms = shapely.linestrings(np.asarray(ends, float))
        in_goal = shapely.covers(goal_prepared, geoms) if goal_prepared is not None else np.zeros(len(order), bool)
        for ec, g, ig in zip(order, geoms, in_goal.tolist()):
            cells[ec].geom = g
            cells[ec].in_goal = ig

    for s_idx, lst in pieces_on.items():
        s = surfaces[s_idx]
        beh = mech.edge_behaviour(cone, normal_of[s_idx], stop_of[s_idx], phi_of[s_idx])
        va = vertex_index.get(point_key(s.a))
        vb = vertex_index.get(point_key(s.b))
        for j, (_, ec) in enumerate(lst):
            c = cells[ec]
            leave_face = getattr(c, "leave_face", None)
            c.succ = []
            if beh.may_leave and leave_face is not None:
                c.succ.append(leave_face)
            if beh.slide_forward:
                c.succ.append(lst[j + 1][1] if j + 1 < len(lst) else vb)
            if beh.slide_back:
                c.succ.append(lst[j - 1][1] if j > 0 else va)
            c.may_stop = beh.may_stop
            if not beh.covered or any(x is None for x in c.succ):
                c.bad, c.reason = True, "unmodelled contact behaviour"

    # Vertex cells.
    sectors_at: Dict[int, List[Tuple[int, float, float]]] = {}
    for fid, vc, a_from, a_to in face_vertex_sectors:
        sectors_at.setdefault(vc, []).append((fid, a_from, a_to))
        # Face -> vertex: some velocity points from inside the face at the vertex.
        back_cone = (cone[0] + math.pi, cone[1])
        if mech.arcs_intersect(back_cone, mech.arc_from_to(a_from, a_to)):
            cells[fid].succ.append(vc)
    for vc, (i_in, i_out) in vertex_edges.items():
        c = cells[vc]
        s_in, s_out = int(surf[i_in]), int(surf[i_out])
        if s_in < 0 or s_out < 0:
            c.bad, c.reason = True, "on the workspace boundary"
            c.may_stop = True
            continue
        d_in, d_out = B[i_in] - A[i_in], B[i_out] - A[i_out]
        turn = mech.wrap(math.atan2(d_out[1], d_out[0]) - math.atan2(d_in[1], d_in[0]))
        beh = mech.vertex_behaviour(cone, normal_of[s_in], normal_of[s_out],
                                    stop_of[s_in], stop_of[s_out], turn, phi_of[s_in], phi_of[s_out])
        c.may_stop = beh.may_stop
        c.in_goal = goal_prepared is not None and goal_prepared.covers(c.geom)
        lst_in, lst_out = pieces_on.get(s_in, []), pieces_on.get(s_out, [])
        if beh.slide_back and lst_in:
            c.succ.append(lst_in[-1][1])
        if beh.slide_forward and lst_out:
            c.succ.append(lst_out[0][1])
        if beh.may_leave:
            for fid, a_from, a_to in sectors_at.get(vc, []):
                if mech.arcs_intersect(cone, mech.arc_from_to(a_from, a_to)):
                    c.succ.append(fid)
        if not beh.covered:
            c.bad, c.reason = True, "unmodelled contact behaviour"
    for c in cells:
        c.succ = sorted(set(c.succ))


# ---------------------------------------------------------------------------
# Graph analysis
# ---------------------------------------------------------------------------

def _tarjan(succ: List[List[int]]) -> List[List[int]]:
    """Strongly connected components in reverse topological order (iterative)."""
    n = len(succ)
    index = [-1] * n
    low = [0] * n
    on = [False] * n
    stack: List[int] = []
    comps: List[List[int]] = []
    counter = 0
    for root in range(n):
        if index[root] >= 0:
            continue
        work = [(root, 0)]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on[root] = True
        while work:
            v, i = work[-1]
            if i < len(succ[v]):
                work[-1] = (v, i + 1)
                w = succ[v][i]
                if index[w] < 0:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on[w] = True
                    work.append((w, 0))
                elif on[w]:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    u = work[-1][0]
                    low[u] = min(low[u], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on[w] = False
                        comp.append(w)
                        if w == v:
                            break
                    comps.append(comp)
    return comps


def _progressive(cx: Complex, i: int) -> bool:
    """Every velocity the part may have in cell ``i`` has positive θ-progress."""
    c = cx.cells[i]
    if c.kind == FACE:
        return True
    if c.kind == VERTEX:
        return True  # a point: time spent there is zero unless the part stops
    p, q = (np.array(x) for x in c.geom.coords)
    t = q - p
    t /= np.linalg.norm(t)
    th = _unit(cx.theta)
    for nxt in c.succ:
        nc = cx.cells[nxt]
        if nc.kind == FACE:
            continue
        direction = t if _is_forward(cx, i, nxt, t) else -t
        if float(direction @ th) <= 1e-9:
            return False
    return True


def _is_forward(cx: Complex, i: int, j: int, t: np.ndarray) -> bool:
    pi = np.array(cx.cells[i].geom.centroid.coords[0])
    pj = np.array(cx.cells[j].geom.centroid.coords[0])
    return float((pj - pi) @ t) > 0


def _mark_sccs(cx: Complex) -> None:
    succ = [c.succ for c in cx.cells]
    comps = _tarjan(succ)
    cx.scc_of = [0] * len(cx.cells)
    cx.transient_scc = []
    cx.components = comps
    for k, comp in enumerate(comps):
        for v in comp:
            cx.scc_of[v] = k
        if len(comp) == 1:
            v = comp[0]
            cx.transient_scc.append(v not in cx.cells[v].succ)
        else:
            cx.transient_scc.append(all(_progressive(cx, v) for v in comp))


def backproject(cx: Complex) -> Preimage:
    """Strong and weak backprojections of the goal the complex was built with.

    Strong: the least fixed point described in the module docstring.
    Weak: cells with a path to a goal cell where the motion may end.
    """
    cells = cx.cells
    comps = cx.components
    strong = [False] * len(cells)
    for k, comp in enumerate(comps):  # reverse topological: successors first
        members = set(comp)
        ok = cx.transient_scc[k]
        for v in comp:
            c = cells[v]
            if not ok:
                break
            if c.bad or (c.may_stop and not c.in_goal) or (not c.succ and not c.may_stop):
                ok = False
                break
            for w in c.succ:
                if w not in members and not strong[w]:
                    ok = False
                    break
        if ok:
            for v in comp:
                strong[v] = True
    # Weak: reverse reachability from goal places where the motion may end.
    pred: List[List[int]] = [[] for _ in cells]
    for v, c in enumerate(cells):
        for w in c.succ:
            pred[w].append(v)
    weak = [False] * len(cells)
    frontier = [v for v, c in enumerate(cells) if c.may_stop and c.in_goal and not c.bad]
    for v in frontier:
        weak[v] = True
    while frontier:
        v = frontier.pop()
        for u in pred[v]:
            if not weak[u]:
                weak[u] = True
                frontier.append(u)
    return Preimage(complex=cx, strong=strong, weak=weak)


def reachable(cx: Complex, start: Iterable[int]) -> List[int]:
    """Cells reachable from ``start`` in the transition graph (``start``
    included), sorted."""
    seen = set(start)
    todo = list(seen)
    while todo:
        v = todo.pop()
        for w in cx.cells[v].succ:
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return sorted(seen)


def forward_project(cx: Complex, geom, *, at_rest_on_boundary: bool = False) -> ForwardProjection:
    """Forward projection of a point, segment or polygon under the command.

    Returns where the motion may end (terminal places), and whether the part
    may reach the workspace boundary, may never stop (a non-transient cycle),
    or meets a contact state the model does not cover.

    With ``at_rest_on_boundary`` the part is known to rest in contact on
    ``geom`` (a C-surface interval or vertex), so the motion starts from the
    1-D and 0-D cells only, not from the free cells beside them.
    """
    start = cx.locate(geom)
    if at_rest_on_boundary:
        start = [i for i in start if cx.cells[i].kind != FACE]
    reached = reachable(cx, start)
    cells = cx.cells
    rest = [v for v in reached if cells[v].may_stop and not cells[v].bad]
    escape = any(cells[v].bad and "workspace" in cells[v].reason for v in reached)
    unmodelled = any(cells[v].bad and "unmodelled" in cells[v].reason for v in reached)
    not_stop = any(not cx.transient_scc[cx.scc_of[v]] for v in reached)
    not_stop = not_stop or any(not cells[v].succ and not cells[v].may_stop for v in reached)
    return ForwardProjection(rest=[cells[v].geom for v in rest], rest_cells=rest,
                             may_escape=escape, may_not_stop=not_stop,
                             unmodelled=unmodelled, reached=reached)


def preimage(space: FreeSpace, goal, theta: float, eps_v: float, *,
             eta: float = DEFAULT_ETA,
             stop_speed_fraction: float = DEFAULT_STOP_SPEED_FRACTION) -> Preimage:
    """Strong and weak pre-images of ``goal`` (a shapely Polygon) under θ.

    Examples
    --------
    >>> from finemotion.core.task import Task, Obstacle
    >>> from finemotion.core.geometry import build_free_space
    >>> floor = Obstacle(((-5, -1), (5, -1), (5, 0), (-5, 0)), 0.25)
    >>> t = Task("floor", None, (floor,), (-5, -1, 5, 5), ((0, 1), (1, 1), (1, 2)),
    ...          ((-1, 0), (1, 0), (1, 0.1), (-1, 0.1)), 0.1, 0.05, 0.25)
    >>> pre = preimage(build_free_space(t), Polygon(t.goal), -math.pi / 2, 0.05)
    >>> pre.strong_contains(ShPoint(0, 2)), pre.strong_contains(ShPoint(3, 2))
    (True, False)
    """
    cx = build_complex(space, theta, eps_v, goal, eta=eta, stop_speed_fraction=stop_speed_fraction)
    return backproject(cx)


def reach_summary(cx: Complex) -> Tuple[List[int], List[bool]]:
    """For every cell: the bitmask of rest cells reachable, and whether failure is.

    Failure means the motion may reach the workspace boundary, may never stop
    (a non-transient cycle, or a cell with no way on that cannot stop), or
    meets an unmodelled contact state.  Computed once per complex over the
    condensation (successor components first), so that the forward
    projection of many sets costs one lookup each; it must agree with
    :func:`forward_project`.
    """
    cells = cx.cells
    comps = cx.components
    mask = [0] * len(cells)
    fail = [False] * len(cells)
    for k, comp in enumerate(comps):
        members = set(comp)
        m, f = 0, not cx.transient_scc[k]
        for v in comp:
            c = cells[v]
            if c.bad or (not c.succ and not c.may_stop):
                f = True
            elif c.may_stop:
                m |= 1 << v
            for w in c.succ:
                if w not in members:
                    m |= mask[w]
                    f = f or fail[w]
        for v in comp:
            mask[v] = m
            fail[v] = f
    return mask, fail
