"""The checker's area-sum cover test against exact clipping (docs/checker.md §3).

``covered_by_partition`` adds up areas, so it needs parts with disjoint
interiors; ``disjoint_parts`` makes them so (each part minus the earlier
ones it overlaps) without changing their union.  Random convex covers
(tilings with slivers of overlap, large overlaps, gaps) are decided both
that way and by ``uncovered``, which clips the original parts exactly: the
two must agree, and the union of the disjoint pieces must have the area
of the original union.
"""

from __future__ import annotations

from fractions import Fraction as Q

import pytest
from hypothesis import given, settings, strategies as st

from finemotion.core.certify import (
    Geometry,
    _BoxIndex,
    area2,
    convex_ccw,
    covered_by_partition,
    disjoint_parts,
    interiors_disjoint,
    uncovered,
)
from tests.geometries import load_example


def _rect(x0, y0, x1, y1):
    return [(Q(x0), Q(y0)), (Q(x1), Q(y0)), (Q(x1), Q(y1)), (Q(x0), Q(y1))]


def _grid(n: int, grow: Q, holes=()):
    """An n × n tiling of [0, n]², each tile grown by ``grow`` (overlap) or shrunk (gap), some left out."""
    return [
        _rect(i - grow, j - grow, i + 1 + grow, j + 1 + grow) for i in range(n) for j in range(n) if (i, j) not in holes
    ]


def _decide(g, parts):
    index = _BoxIndex(parts)
    pieces, pindex = disjoint_parts(parts, index)
    return covered_by_partition(g, pieces, pindex), uncovered([g], parts, index) is None


def _query(box):
    """The rectangle spanned by a drawn (x, x, y, y), a small square where it is degenerate."""
    x0, x1 = sorted(box[:2])
    y0, y1 = sorted(box[2:])
    if x0 == x1 or y0 == y1:
        x1, y1 = x0 + Q(1, 3), y0 + Q(1, 3)
    return _rect(x0, y0, x1, y1)


coords = st.fractions(min_value=Q(-1, 2), max_value=Q(7, 2), max_denominator=64)


@settings(max_examples=100, deadline=None)
@given(
    n=st.integers(min_value=1, max_value=4),
    grow=st.fractions(min_value=Q(-1, 8), max_value=Q(1, 2), max_denominator=1000),
    hole=st.one_of(st.none(), st.tuples(st.integers(0, 3), st.integers(0, 3))),
    box=st.tuples(coords, coords, coords, coords),
)
def test_the_area_sum_over_disjoint_pieces_agrees_with_exact_clipping(n, grow, hole, box):
    g = _query(box)
    parts = _grid(n, grow, holes={hole} if hole else ())
    by_sum, by_clipping = _decide(g, parts)
    assert by_sum == by_clipping, (g, grow, hole)


def test_a_tiling_with_sliver_overlaps_is_proved_by_the_area_sum():
    parts = _grid(3, Q(1, 10**7))
    g = _rect(Q(1, 3), Q(1, 5), Q(8, 3), Q(14, 5))
    assert _decide(g, parts) == (True, True)
    pieces, _ = disjoint_parts(parts, _BoxIndex(parts))
    assert len(pieces) > len(parts)
    # Pairwise disjoint interiors, and the area of the union kept: the whole grown square.
    assert all(interiors_disjoint(p, q) for i, p in enumerate(pieces) for q in pieces[i + 1 :])
    side = 3 + 2 * Q(1, 10**7)
    assert sum(area2(p) for p in pieces) == 2 * side * side


def test_a_gap_is_never_covered_whatever_the_overlaps_elsewhere():
    parts = _grid(3, Q(1, 10**7), holes={(1, 1)})
    g = _rect(Q(1, 3), Q(1, 5), Q(8, 3), Q(14, 5))
    assert _decide(g, parts) == (False, False)
    # Large overlaps are made disjoint just the same.
    assert _decide(_rect(0, 0, 2, 2), _grid(2, Q(2, 5))) == (True, True)


def test_a_repeated_vertex_neither_separates_nor_doubles_an_area():
    """A repeated vertex (accepted by convex_ccw) makes a zero-length edge, which has no line: it
    must not count as a separating axis, or two copies of one part would add up to twice its area
    (a false cover, hence a false policy totality) and a polygon inside an obstacle would pass as
    free.  A regression: both happened."""
    g = _rect(0, 0, 10, 10)
    a = _rect(0, 0, 6, 10)
    b = [a[0]] + a  # the same rectangle, its first vertex repeated
    assert convex_ccw(b) and not interiors_disjoint(a, b) and not interiors_disjoint(b, a)
    assert _decide(g, [a, b]) == (False, False)
    task = load_example("chamfered-peg")
    geo = Geometry(task)
    inside = list(geo.pieces[0][0])
    assert not geo.free_polygon([inside[0]] + inside)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(min_value=1, max_value=3),
    grow=st.fractions(min_value=Q(-1, 8), max_value=Q(1, 2), max_denominator=1000),
    dup=st.lists(st.integers(0, 8), max_size=4),
    box=st.tuples(coords, coords, coords, coords),
)
def test_parts_with_repeated_vertices_agree_with_exact_clipping(n, grow, dup, box):
    parts = _grid(n, grow)
    # Some parts twice, the copy with a repeated vertex.
    parts += [[parts[k % len(parts)][0]] + parts[k % len(parts)] for k in dup]
    by_sum, by_clipping = _decide(_query(box), parts)
    assert by_sum == by_clipping, (box, grow, dup)


def test_convex_parts_refuses_a_triangulation_that_crosses_the_polygon(monkeypatch):
    """convex_parts trusts no triangulation: a U whose 'triangles' span its notch (the hull's) is
    refused for a side crossing the ring (the side candidates come from a box index, which must
    keep every ring edge a side could cross), and the real triangulation tiles the U exactly."""
    import shapely
    from shapely.geometry import GeometryCollection, Polygon

    from finemotion.core import certify

    u = [(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)]
    parts = certify.convex_parts(u)
    assert sum(certify.area2(p) for p in parts) == certify.area2([certify.qv(p) for p in u])
    hull = GeometryCollection([Polygon([(0, 0), (3, 0), (3, 3)]), Polygon([(0, 0), (3, 3), (0, 3)])])
    monkeypatch.setattr(shapely, "constrained_delaunay_triangles", lambda poly: hull)
    with pytest.raises(ValueError, match="crosses the polygon boundary"):
        certify.convex_parts(u)
