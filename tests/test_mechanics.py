"""Direct table of the generalized-damper contact rules in ``finemotion.core.mechanics``.

Expected values are derived by hand from ``docs/DESIGN.md §1``, never by
calling the code under test:

* on a C-surface with inward normal n and friction μ (φ = atan μ) a direction
  at angle α from −n sticks for α ≤ φ (boundary: may stick *and* may slide),
  slides toward the sign of v0·t for φ ≤ α ≤ 90°, leaves for v0·n ≥ 0
  (t is n turned −90°: F lies on the left of the C-surface a → b, so "forward"
  is toward b and "back" toward a);
* sliding speed with unit v0 is |v0·t| − μ|v0·n|; below the stop-speed
  fraction s the executor calls it stopped, so the stop angle is the α where
  sin α − μ cos α = s (values below solved once by bisection of that speed);
* a concave corner sticks inside the negated cone spanned by both friction
  cones, else slides out along the favoured edge or leaves into the free
  wedge; a convex vertex leaves unless pushed into the tip or into either
  edge's friction cone at its end.

Rows sit within 1e-6 rad on either side of every boundary, so a rule that is
off by more than that fails a row.  Hypothesis tests compare the cone-level
answers with a brute-force point classifier written from the same rules.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from finemotion.core import mechanics as m

PI = math.pi
MU = 0.25
PHI = math.atan(MU)  # 0.2449786631268641
E = 1e-6  # "just inside / just outside" a boundary, in radians

FLOOR = PI / 2  # inward normal of a floor (F above it), t = +x
DOWN = -PI / 2  # −n of the floor


def stop_by_formula(mu: float, s: float) -> float:
    """docs/DESIGN.md §1: the α ≤ 90° where sin α − μ cos α = s (sin(α−φ)/cos φ = s)."""
    phi = math.atan(mu)
    return min(PI / 2, phi + math.asin(min(1.0, s * math.cos(phi))))


ALPHA_S = stop_by_formula(MU, 0.1)  # 0.3421457405149101 (μ = 0.25, s = 0.1)


class B(NamedTuple):
    """Expected Behaviour fields, in the dataclass's order."""

    may_stop: bool
    must_stop: bool
    slide_back: bool
    slide_forward: bool
    may_leave: bool
    covered: bool = True


T, F = True, False


def as_tuple(b: m.Behaviour) -> B:
    return B(b.may_stop, b.must_stop, b.slide_back, b.slide_forward, b.may_leave, b.covered)


# ---------------------------------------------------------------------------
# Angle helpers
# ---------------------------------------------------------------------------

WRAP_ROWS = [
    pytest.param(0.0, 0.0, id="zero"),
    pytest.param(PI, PI, id="pi-stays-pi"),
    pytest.param(-PI, PI, id="minus-pi-maps-to-pi (half-open range)"),
    pytest.param(3 * PI, PI, id="3pi"),
    pytest.param(-3 * PI, PI, id="-3pi"),
    pytest.param(2 * PI, 0.0, id="2pi"),
    pytest.param(PI / 2 + 2 * PI, PI / 2, id="quarter-plus-turn"),
    pytest.param(-PI / 2 - 4 * PI, -PI / 2, id="minus-quarter-minus-two-turns"),
    pytest.param(PI + E, -PI + E, id="just-past-pi wraps to just-above-minus-pi"),
    pytest.param(-PI + E, -PI + E, id="just-above-minus-pi unchanged"),
    pytest.param(PI - E, PI - E, id="just-below-pi unchanged"),
    pytest.param(7.0, 7.0 - 2 * PI, id="seven"),
    pytest.param(-7.0, -7.0 + 2 * PI, id="minus-seven"),
]


@pytest.mark.parametrize("a, expected", WRAP_ROWS)
def test_wrap(a, expected):
    got = m.wrap(a)
    assert -PI < got <= PI
    assert got == pytest.approx(expected, abs=1e-12)


ANGLE_OF_ROWS = [
    pytest.param((1.0, 0.0), 0.0, id="+x"),
    pytest.param((0.0, 2.0), PI / 2, id="+y (length ignored)"),
    pytest.param((-1.0, 0.0), PI, id="-x is +pi"),
    pytest.param((0.0, -1.0), -PI / 2, id="-y"),
    pytest.param((1.0, 1.0), PI / 4, id="diagonal"),
    pytest.param((-3.0, -3.0), -3 * PI / 4, id="third quadrant"),
]


@pytest.mark.parametrize("v, expected", ANGLE_OF_ROWS)
def test_angle_of(v, expected):
    assert m.angle_of(v) == pytest.approx(expected, abs=1e-12)


DIST_ROWS = [
    pytest.param(0.0, 0.0, 0.0, id="same"),
    pytest.param(0.1, -0.1, 0.2, id="across zero"),
    pytest.param(PI - 0.1, -PI + 0.1, 0.2, id="across pi (short way round)"),
    pytest.param(0.0, PI, PI, id="opposite"),
    pytest.param(PI / 2, -PI / 2, PI, id="opposite vertical"),
    pytest.param(3 * PI, 0.0, PI, id="unwrapped opposite"),
    pytest.param(1.0, 1.0 + 2 * PI, 0.0, id="one turn apart is the same direction"),
    pytest.param(0.0, 3.0, 3.0, id="long but under pi"),
    pytest.param(0.0, 3.5, 2 * PI - 3.5, id="over pi goes the other way"),
]


@pytest.mark.parametrize("a, b, expected", DIST_ROWS)
def test_angular_distance(a, b, expected):
    assert m.angular_distance(a, b) == pytest.approx(expected, abs=1e-12)
    assert m.angular_distance(b, a) == pytest.approx(expected, abs=1e-12)


INTERSECT_ROWS = [
    pytest.param((0.0, 0.1), (0.3, 0.2), T, id="touching ends (closed)"),
    pytest.param((0.0, 0.1), (0.3 + E, 0.2), F, id="gap of 1e-6"),
    pytest.param((0.0, 0.1), (0.3 + 5e-10, 0.2), T, id="gap below ANGLE_TOL counts as touching"),
    pytest.param((0.0, 0.1), (0.3 + 2e-9, 0.2), F, id="gap above ANGLE_TOL"),
    pytest.param((PI - 0.05, 0.1), (-PI + 0.05, 0.01), T, id="overlap across pi"),
    pytest.param((PI - 0.05, 0.01), (-PI + 0.05, 0.01), F, id="disjoint across pi"),
    pytest.param((0.0, -1.0), (0.0, 1.0), F, id="negative width is empty"),
    pytest.param((0.0, 1.0), (0.0, -1.0), F, id="empty on the other side"),
    pytest.param((0.0, PI), (2.0, 0.0), T, id="full circle meets everything"),
    pytest.param((1.0, 0.0), (1.0, 0.0), T, id="same point"),
]


@pytest.mark.parametrize("p, q, expected", INTERSECT_ROWS)
def test_arcs_intersect(p, q, expected):
    assert m.arcs_intersect(p, q) is expected
    assert m.arcs_intersect(q, p) is expected


WITHIN_ROWS = [
    pytest.param((0.0, 0.1), (0.0, 0.2), T, id="centred inside"),
    pytest.param((0.1 - E, 0.1), (0.0, 0.2), T, id="1e-6 short of the edge"),
    pytest.param((0.1, 0.1), (0.0, 0.2), F, id="reaching the edge is not strictly inside"),
    pytest.param((0.0, 0.2), (0.0, 0.2), F, id="equal arcs (strict)"),
    pytest.param((0.1 + E, 0.1), (0.0, 0.2), F, id="1e-6 past the edge"),
    pytest.param((PI, 0.05), (-PI + 0.02, 0.1), T, id="inside across pi"),
    pytest.param((0.0, 0.1), (PI, 0.5), F, id="opposite side"),
    pytest.param((2.0, 1.0), (0.0, PI), T, id="anything inside the full circle"),
    pytest.param((0.0, 3.2), (0.0, 3.0), F, id="wider than the container"),
]


@pytest.mark.parametrize("p, q, expected", WITHIN_ROWS)
def test_arc_within(p, q, expected):
    assert m.arc_within(p, q) is expected


FROM_TO_ROWS = [
    pytest.param(0.0, PI / 2, (PI / 4, PI / 4), id="first quadrant"),
    pytest.param(PI / 2, 0.0, (-3 * PI / 4, 3 * PI / 4), id="ccw the long way"),
    pytest.param(3.0, -3.0, (PI, PI - 3.0), id="short sweep across pi"),
    pytest.param(-PI / 2, PI / 2, (0.0, PI / 2), id="right half"),
    pytest.param(1.0, 1.0, (1.0, 0.0), id="start == end is a point"),
]


@pytest.mark.parametrize("start, end, expected", FROM_TO_ROWS)
def test_arc_from_to(start, end, expected):
    c, w = m.arc_from_to(start, end)
    assert m.angular_distance(c, expected[0]) == pytest.approx(0.0, abs=1e-12)
    assert w == pytest.approx(expected[1], abs=1e-12)


COVER_ROWS = [
    pytest.param((0.0, 0.2), [(-0.1, 0.15), (0.15, 0.1)], T, id="two overlapping arcs"),
    pytest.param((0.0, 0.2), [(-0.1, 0.05), (0.15, 0.1)], F, id="hole in the middle"),
    pytest.param((0.0, 0.2), [(-0.1, 0.1), (0.1, 0.1)], T, id="arcs touching at 0"),
    pytest.param((0.0, 0.2), [(-0.1, 0.1), (0.1 + E, 0.1)], F, id="gap of 1e-6"),
    pytest.param((0.0, 0.2), [(-0.1, 0.1), (0.1 + 5e-10, 0.1)], T, id="gap below ANGLE_TOL"),
    pytest.param((0.0, 0.2), [(0.0, 0.2 - E)], F, id="ends 1e-6 short both sides"),
    pytest.param((0.0, 0.2), [(0.05, 0.2)], F, id="misses the low end"),
    pytest.param((PI, 0.2), [(-PI + 0.05, 0.3)], T, id="one arc across pi"),
    pytest.param((PI, 0.2), [(PI - 0.1, 0.1), (-PI + 0.1, 0.1)], T, id="two arcs meeting at pi"),
    pytest.param((PI, 0.2), [(PI - 0.1, 0.1), (-PI + 0.1 + E, 0.1)], F, id="gap just past pi"),
    pytest.param((1.0, 0.5), [(-2.0, PI)], T, id="full-circle arc"),
    pytest.param((0.0, 0.2), [], F, id="no arcs"),
    pytest.param((0.0, 0.2), [(0.0, -1.0)], F, id="empty arc ignored"),
    pytest.param((0.3, 0.0), [(0.0, 0.5)], T, id="point cone inside an arc"),
    pytest.param((0.0, 0.0), [(0.0, 0.0)], T, id="point cone on a point arc"),
    # A cone narrower than ANGLE_TOL (eps_v = 0 is a valid task) was once
    # reported covered when no arc met it.
    pytest.param((0.0, 0.0), [(1.0, 0.1)], F, id="point cone outside every arc"),
    pytest.param((0.0, 0.0), [], F, id="point cone, no arcs"),
]


@pytest.mark.parametrize("k, arcs, expected", COVER_ROWS)
def test_arcs_cover(k, arcs, expected):
    assert m.arcs_cover(k, arcs) is expected


# ---------------------------------------------------------------------------
# Stop angle: sliding speed sin α − μ cos α falls to s
# ---------------------------------------------------------------------------

STOP_ROWS = [
    pytest.param(0.25, 0.0, 0.24497866312686414, id="s=0 is the friction angle atan(0.25)"),
    pytest.param(0.0, 0.0, 0.0, id="frictionless, s=0"),
    pytest.param(1.0, 0.0, PI / 4, id="mu=1 is 45 deg"),
    pytest.param(0.0, 0.5, PI / 6, id="frictionless: sin a = 0.5"),
    pytest.param(1.0, math.sqrt(0.5), 5 * PI / 12, id="mu=1: sqrt2 sin(a-45) = s"),
    pytest.param(0.25, 0.05, 0.2935048307057156, id="mu=.25 s=.05 (bisection)"),
    pytest.param(0.25, 0.1, 0.3421457405149101, id="mu=.25 s=.1 (bisection)"),
    pytest.param(0.5, 0.2, 0.6435011087932844, id="mu=.5 s=.2 (bisection)"),
    pytest.param(2.0, 0.1, 1.1518849978963377, id="mu=2 s=.1 (bisection)"),
    pytest.param(1e6, 0.5, 1.5707958267948965, id="huge mu stays below 90 deg"),
    pytest.param(0.25, 1.0, PI / 2, id="s=1: the fastest slide is 1"),
    pytest.param(0.25, 2.0, PI / 2, id="s>1 clamps to 90 deg"),
    pytest.param(0.0, 1.0, PI / 2, id="frictionless s=1"),
    pytest.param(0.25, -0.1, 0.24497866312686414, id="negative s is no threshold"),
]


@pytest.mark.parametrize("mu, s, expected", STOP_ROWS)
def test_stop_angle(mu, s, expected):
    assert m.stop_angle(mu, s) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def slide_speed(alpha: float, mu: float) -> float:
    """|v0·t| − μ|v0·n| for unit v0 at angle α from −n (n = +y, t = +x)."""
    v = (math.sin(alpha), -math.cos(alpha))
    return abs(v[0]) - mu * abs(v[1])


@settings(max_examples=150, deadline=None)
@given(mu=st.floats(0.0, 3.0), s=st.floats(0.0, 0.9))
def test_stop_angle_is_where_the_slide_speed_reaches_s(mu, s):
    a = m.stop_angle(mu, s)
    assert math.atan(mu) - 1e-12 <= a <= PI / 2
    if a < PI / 2 - 1e-6:
        assert slide_speed(max(0.0, a - 1e-7), mu) <= s + 1e-9
        assert slide_speed(a + 1e-7, mu) > s - 1e-9
        assert slide_speed(a, mu) == pytest.approx(s, abs=1e-9)
    else:  # every push along the surface is slower than s
        assert slide_speed(PI / 2 - 1e-6, mu) <= s + 1e-6


# ---------------------------------------------------------------------------
# One C-surface
# ---------------------------------------------------------------------------

# (cone, normal, alpha_stop, phi) -> expected
EDGE_ROWS = [
    # floor, μ = 0.25, no stop-speed band (alpha_stop = φ)
    pytest.param((DOWN, 0.0), FLOOR, PHI, PHI, B(T, T, F, F, F), id="straight down sticks"),
    pytest.param((DOWN, 0.1), FLOOR, PHI, PHI, B(T, T, F, F, F), id="cone inside friction cone sticks"),
    pytest.param((DOWN + PHI - E, 0.0), FLOOR, PHI, PHI, B(T, T, F, F, F), id="1e-6 inside, forward side"),
    pytest.param((DOWN + PHI, 0.0), FLOOR, PHI, PHI, B(T, F, F, T, F), id="on the boundary: may stick and may slide"),
    pytest.param((DOWN + PHI + E, 0.0), FLOOR, PHI, PHI, B(F, F, F, T, F), id="1e-6 outside slides toward +t"),
    pytest.param((DOWN - PHI + E, 0.0), FLOOR, PHI, PHI, B(T, T, F, F, F), id="1e-6 inside, back side"),
    pytest.param((DOWN - PHI, 0.0), FLOOR, PHI, PHI, B(T, F, T, F, F), id="back boundary"),
    pytest.param((DOWN - PHI - E, 0.0), FLOOR, PHI, PHI, B(F, F, T, F, F), id="1e-6 outside slides toward -t"),
    pytest.param((DOWN, PHI - E), FLOOR, PHI, PHI, B(T, T, F, F, F), id="cone 1e-6 narrower than friction cone"),
    pytest.param((DOWN, PHI + E), FLOOR, PHI, PHI, B(T, F, T, T, F), id="cone 1e-6 wider: both slides"),
    pytest.param((DOWN + 0.1, PHI - 0.1 - E), FLOOR, PHI, PHI, B(T, T, F, F, F), id="off-centre cone edge 1e-6 inside"),
    pytest.param(
        (DOWN + 0.1, PHI - 0.1 + E), FLOOR, PHI, PHI, B(T, F, F, T, F), id="off-centre cone edge 1e-6 outside"
    ),
    pytest.param(
        (DOWN + PHI + 0.1, 0.1 - E), FLOOR, PHI, PHI, B(F, F, F, T, F), id="slide cone 1e-6 short of friction cone"
    ),
    pytest.param(
        (DOWN + PHI + 0.1, 0.1 + E), FLOOR, PHI, PHI, B(T, F, F, T, F), id="slide cone 1e-6 into friction cone"
    ),
    pytest.param((-PI / 4, 0.1), FLOOR, PHI, PHI, B(F, F, F, T, F), id="down-right 45 slides forward"),
    pytest.param((-3 * PI / 4, 0.1), FLOOR, PHI, PHI, B(F, F, T, F, F), id="down-left 45 slides back"),
    pytest.param((0.0, 0.0), FLOOR, PHI, PHI, B(F, F, F, T, T), id="tangent +t: slide and leave (closed)"),
    pytest.param((PI, 0.0), FLOOR, PHI, PHI, B(F, F, T, F, T), id="tangent -t: slide back and leave"),
    pytest.param((-E, 0.0), FLOOR, PHI, PHI, B(F, F, F, T, F), id="1e-6 into the surface: slide only"),
    pytest.param((E, 0.0), FLOOR, PHI, PHI, B(F, F, F, F, T), id="1e-6 away from the surface: leave only"),
    pytest.param((-PI + E, 0.0), FLOOR, PHI, PHI, B(F, F, T, F, F), id="1e-6 into the surface near -t"),
    pytest.param((PI - E, 0.0), FLOOR, PHI, PHI, B(F, F, F, F, T), id="1e-6 away near -t"),
    pytest.param((PI / 2, 0.3), FLOOR, PHI, PHI, B(F, F, F, F, T), id="pointing away leaves"),
    pytest.param((0.0, 0.1), FLOOR, PHI, PHI, B(F, F, F, T, T), id="cone straddling the tangent"),
    pytest.param((DOWN, PI / 2 + 0.1), FLOOR, PHI, PHI, B(T, F, T, T, T), id="very wide cone may do everything"),
    # frictionless floor
    pytest.param((DOWN, 0.0), FLOOR, 0.0, 0.0, B(T, F, T, T, F), id="mu=0 straight down is impending both ways"),
    pytest.param((DOWN + E, 0.0), FLOOR, 0.0, 0.0, B(F, F, F, T, F), id="mu=0 1e-6 off slides"),
    # stop-speed band: μ = 0.25, s = 0.1 (slides start at φ, stopped until ALPHA_S)
    pytest.param((DOWN + PHI + 0.05, 0.0), FLOOR, ALPHA_S, PHI, B(T, T, F, T, F), id="creeping: may stop and slides"),
    pytest.param((DOWN + ALPHA_S - E, 0.0), FLOOR, ALPHA_S, PHI, B(T, T, F, T, F), id="1e-6 inside the stop angle"),
    pytest.param((DOWN + ALPHA_S + E, 0.0), FLOOR, ALPHA_S, PHI, B(F, F, F, T, F), id="1e-6 past the stop angle"),
    pytest.param((DOWN - ALPHA_S - E, 0.0), FLOOR, ALPHA_S, PHI, B(F, F, T, F, F), id="1e-6 past the stop angle, back"),
    pytest.param(
        (DOWN + PHI - E, 0.0), FLOOR, ALPHA_S, PHI, B(T, T, F, F, F), id="band: 1e-6 inside friction cone, no slide"
    ),
    pytest.param((DOWN + PHI + 0.05, 0.0), FLOOR, ALPHA_S, None, B(T, T, F, F, F), id="phi omitted: no creeping band"),
    # other orientations (exercise wrapping); t = n turned −90°
    pytest.param((PI, 0.0), 0.0, PHI, PHI, B(T, T, F, F, F), id="wall n=+x pushed -x sticks"),
    pytest.param((-PI + PHI + E, 0.0), 0.0, PHI, PHI, B(F, F, F, T, F), id="wall n=+x: slides toward t=-y"),
    pytest.param((PI - PHI - E, 0.0), 0.0, PHI, PHI, B(F, F, T, F, F), id="wall n=+x: slides toward -t=+y"),
    pytest.param((PI - PHI + E, 0.0), 0.0, PHI, PHI, B(T, T, F, F, F), id="wall n=+x: 1e-6 inside across pi"),
    pytest.param((PI / 4, 0.0), -PI / 2, PHI, PHI, B(F, F, T, F, F), id="ceiling pushed up-right slides toward -t=+x"),
    pytest.param(
        (3 * PI / 4, 0.0), -PI / 2, PHI, PHI, B(F, F, F, T, F), id="ceiling pushed up-left slides toward t=-x"
    ),
    pytest.param((-PI / 4 + PHI - E, 0.0), 3 * PI / 4, PHI, PHI, B(T, T, F, F, F), id="slanted n=135deg 1e-6 inside"),
    pytest.param((-PI / 4 + PHI + E, 0.0), 3 * PI / 4, PHI, PHI, B(F, F, F, T, F), id="slanted n=135deg 1e-6 outside"),
]


@pytest.mark.parametrize("cone, normal, alpha_stop, phi, expected", EDGE_ROWS)
def test_edge_behaviour(cone, normal, alpha_stop, phi, expected):
    assert as_tuple(m.edge_behaviour(cone, normal, alpha_stop, phi)) == expected


# ---------------------------------------------------------------------------
# Vertices
# ---------------------------------------------------------------------------

# Concave corner: floor (n_in = +y, t_in = +x) then a wall going up
# (t_out = +y, n_out = −x), turn +90°.  Stop [−90°−φ, φ], slide back (along
# the floor, −x) [−180°, −90°−φ], forward (up the wall) [φ, 90°], free [90°, 180°].
CONCAVE = dict(n_in=PI / 2, n_out=PI, turn=PI / 2)
# Convex vertex: floor then a wall going down (t_out = −y, n_out = +x), turn −90°.
# Stop [−180°−φ, −90°+φ] (into the tip or either edge's friction cone),
# back [−180°, −90°−φ], forward (down the wall) [−180°+φ, −90°], free [−90°, 180°].
CONVEX = dict(n_in=PI / 2, n_out=0.0, turn=-PI / 2)
# Acute concave corner: floor then an edge going up-left (t_out = 135°,
# n_out = −135°), turn +135°.  Stop [−90°−φ, 45°+φ], forward [45°+φ, 135°],
# free [135°, 180°].
ACUTE = dict(n_in=PI / 2, n_out=-3 * PI / 4, turn=3 * PI / 4)

VERTEX_ROWS = [
    pytest.param(CONCAVE, (-PI / 4, 0.1), B(T, T, F, F, F), id="concave: into the corner sticks"),
    pytest.param(CONCAVE, (0.0, 0.0), B(T, T, F, F, F), id="concave: straight into the wall sticks"),
    pytest.param(CONCAVE, (DOWN, 0.0), B(T, T, F, F, F), id="concave: straight into the floor sticks"),
    pytest.param(CONCAVE, (PHI - E, 0.0), B(T, T, F, F, F), id="concave: 1e-6 inside wall's friction edge"),
    pytest.param(CONCAVE, (PHI, 0.0), B(T, F, F, T, F), id="concave: on the wall's friction edge"),
    pytest.param(CONCAVE, (PHI + E, 0.0), B(F, F, F, T, F), id="concave: 1e-6 outside slides up the wall"),
    pytest.param(CONCAVE, (DOWN - PHI + E, 0.0), B(T, T, F, F, F), id="concave: 1e-6 inside floor's friction edge"),
    pytest.param(CONCAVE, (DOWN - PHI - E, 0.0), B(F, F, T, F, F), id="concave: 1e-6 outside slides back on the floor"),
    pytest.param(
        CONCAVE, (-PI / 4, PI / 4 + PHI - E), B(T, T, F, F, F), id="concave: cone 1e-6 inside the spanned cone"
    ),
    pytest.param(CONCAVE, (-PI / 4, PI / 4 + PHI + E), B(T, F, T, T, F), id="concave: cone 1e-6 wider, both slides"),
    pytest.param(CONCAVE, (3 * PI / 4, 0.1), B(F, F, F, F, T), id="concave: up-left leaves"),
    pytest.param(CONCAVE, (PI / 2, 0.0), B(F, F, F, T, T), id="concave: straight up, along the wall"),
    pytest.param(CONCAVE, (PI / 2 - E, 0.0), B(F, F, F, T, F), id="concave: 1e-6 into the wall slides"),
    pytest.param(CONCAVE, (PI / 2 + E, 0.0), B(F, F, F, F, T), id="concave: 1e-6 off the wall leaves"),
    pytest.param(CONCAVE, (PI, 0.0), B(F, F, T, F, T), id="concave: straight left, along the floor"),
    pytest.param(CONCAVE, (-PI + E, 0.0), B(F, F, T, F, F), id="concave: 1e-6 into the floor slides back"),
    pytest.param(ACUTE, (0.0, 0.0), B(T, T, F, F, F), id="acute: into the corner sticks"),
    pytest.param(ACUTE, (PI / 4 + PHI - E, 0.0), B(T, T, F, F, F), id="acute: 1e-6 inside outgoing friction edge"),
    pytest.param(ACUTE, (PI / 4 + PHI + E, 0.0), B(F, F, F, T, F), id="acute: 1e-6 outside slides up-left"),
    pytest.param(ACUTE, (-2 * PI / 3, 0.0), B(F, F, T, F, F), id="acute: down-left slides back"),
    pytest.param(ACUTE, (5 * PI / 6, 0.0), B(F, F, F, F, T), id="acute: into the wedge leaves"),
    # A concave corner narrower than φ_in + φ_out (interior angle 0.3 rad, 2φ = 0.49).
    # A groove whose friction cones together span 180 degrees or more: pulling
    # out into the free wedge touches neither wall, so the part leaves (the
    # stop cone is the pushes into the corner; docs/DESIGN.md §1).
    pytest.param(
        dict(n_in=PI / 2, n_out=-PI / 2 - 0.3, turn=PI - 0.3),
        (PI - 0.15, 0.0),
        B(F, F, F, F, T),
        id="narrow groove: pulling out into the free wedge leaves",
    ),
    pytest.param(CONVEX, (-PI / 4, 0.0), B(F, F, F, F, T), id="convex: down-right past friction leaves"),
    pytest.param(CONVEX, (0.0, 0.1), B(F, F, F, F, T), id="convex: away from the wall leaves"),
    pytest.param(CONVEX, (DOWN + PHI + E, 0.0), B(F, F, F, F, T), id="convex: 1e-6 past floor friction leaves"),
    pytest.param(
        CONVEX, (DOWN + PHI - E, 0.0), B(T, T, F, F, T), id="convex: 1e-6 inside floor friction may stick at the end"
    ),
    pytest.param(CONVEX, (DOWN, 0.0), B(T, T, F, T, T), id="convex: straight down (along the wall)"),
    pytest.param(CONVEX, (-3 * PI / 4, 0.0), B(T, T, T, T, F), id="convex: into the tip"),
    pytest.param(CONVEX, (PI - PHI - E, 0.0), B(F, F, F, F, T), id="convex: 1e-6 past wall friction leaves"),
    pytest.param(CONVEX, (PI - PHI + E, 0.0), B(T, T, F, F, T), id="convex: 1e-6 inside wall friction"),
    pytest.param(CONVEX, (PI / 2, 0.2), B(F, F, F, F, T), id="convex: up leaves"),
]


@pytest.mark.parametrize("corner, cone, expected", VERTEX_ROWS)
def test_vertex_behaviour(corner, cone, expected):
    b = m.vertex_behaviour(cone, corner["n_in"], corner["n_out"], PHI, PHI, corner["turn"], PHI, PHI)
    assert as_tuple(b) == expected


# ---------------------------------------------------------------------------
# Properties: cone answers against a brute-force point classifier
# ---------------------------------------------------------------------------


def unit(a):
    return (math.cos(a), math.sin(a))


def dot(u, v):
    return u[0] * v[0] + u[1] * v[1]


def point_on_edge(d, normal, mu, s, tol):
    """Behaviours of one direction on a surface, by the docs/DESIGN.md §1 vector rule.

    ``tol`` widens every boundary (tol > 0) or narrows it (tol < 0).
    """
    v, n = unit(d), unit(normal)
    t = (n[1], -n[0])  # n turned −90°
    vn, vt = dot(v, n), dot(v, t)
    out = set()
    if vn >= -tol:
        out.add("leave")
    if vn <= tol:
        speed = abs(vt) - mu * abs(vn)  # LMT Fig. 19
        if speed <= s + tol:
            out.add("stop")
        if speed >= -tol:
            if vt >= -tol:
                out.add("forward")
            if vt <= tol:
                out.add("back")
    return out


def cone_samples(cone, k=301):
    c, w = cone
    return [c - w + 2 * w * i / (k - 1) for i in range(k)]


angles = st.floats(-PI, PI)


@settings(max_examples=200, deadline=None)
@given(
    normal=angles, theta=angles, eps=st.floats(0.0, 0.6), mu=st.floats(0.0, 2.0), s=st.sampled_from([0.0, 0.05, 0.2])
)
def test_edge_cone_against_brute_force(normal, theta, eps, mu, s):
    phi = math.atan(mu)
    b = m.edge_behaviour((theta, eps), normal, stop_by_formula(mu, s), phi)
    seen = set()
    every_stops = True
    for d in cone_samples((theta, eps)):
        strict = point_on_edge(d, normal, mu, s, -1e-7)  # robustly true for d
        loose = point_on_edge(d, normal, mu, s, 1e-7)
        seen |= strict
        every_stops &= "stop" in loose
        # sound: whatever a sampled direction surely does, the cone may do
        assert ("stop" not in strict) or b.may_stop
        assert ("forward" not in strict) or b.slide_forward
        assert ("back" not in strict) or b.slide_back
        assert ("leave" not in strict) or b.may_leave
    if b.must_stop:
        assert every_stops
    assert b.covered


@settings(max_examples=200, deadline=None)
@given(normal=angles, theta=angles, eps=st.floats(0.0, 0.6), mu=st.floats(0.0, 2.0))
def test_edge_cone_is_tight(normal, theta, eps, mu):
    """A "may" answer is backed by some direction within the sampling step of the cone."""
    phi = math.atan(mu)
    b = m.edge_behaviour((theta, eps), normal, phi, phi)
    k = 601
    # A sample lies within one step of any cone direction; dot products move by
    # at most the angle, the slide speed by (1 + μ) times it.
    tol = (1 + mu) * 2 * eps / (k - 1) + 1e-7
    seen = set()
    for d in cone_samples((theta, eps), k):
        seen |= point_on_edge(d, normal, mu, 0.0, tol)
    for flag, name in (
        (b.may_stop, "stop"),
        (b.slide_forward, "forward"),
        (b.slide_back, "back"),
        (b.may_leave, "leave"),
    ):
        if flag:
            assert name in seen, name


def point_at_vertex(d, n_in, n_out, mu, concave, tol):
    """Behaviours of one direction at a vertex (docs/DESIGN.md §1, s = 0).

    Sticks when −v0 is a nonnegative combination of the two friction cones'
    edge rays (concave: two contacts; convex: one contact whose normal may be
    anything between n_out and n_in); valid while the rays span < 180°.
    """
    v = unit(d)
    ni, no = unit(n_in), unit(n_out)
    ti, to = (ni[1], -ni[0]), (no[1], -no[0])
    vi, vo = dot(v, ni), dot(v, no)
    out = set()
    # Slides: pushing into an edge, beyond its friction cone, away from the vertex.
    if vi <= tol and dot(v, ti) <= tol and abs(dot(v, ti)) - mu * abs(vi) >= -tol:
        out.add("back")
    if vo <= tol and dot(v, to) >= -tol and abs(dot(v, to)) - mu * abs(vo) >= -tol:
        out.add("forward")
    # Free space near the vertex: both half-planes (concave) or either (convex).
    if (vi >= -tol and vo >= -tol) if concave else (vi >= -tol or vo >= -tol):
        out.add("leave")
    rays = [unit(n + sgn * math.atan(mu)) for n in (n_in, n_out) for sgn in (-1, 1)]
    w = (-v[0], -v[1])
    for i in range(4):
        for j in range(i + 1, 4):
            a, c = rays[i], rays[j]
            det = a[0] * c[1] - a[1] * c[0]
            if abs(det) < 1e-9:
                continue
            x = (w[0] * c[1] - w[1] * c[0]) / det
            y = (a[0] * w[1] - a[1] * w[0]) / det
            if x >= -tol and y >= -tol:
                out.add("stop")
    return out


# Vertices whose friction cones together span less than 180° (see the jamming
# row in VERTEX_ROWS for the narrower concave corners).
vertex_cases = st.tuples(angles, st.one_of(st.floats(0.05, 2.5), st.floats(-2.5, -0.05)), st.floats(0.0, 0.5)).filter(
    lambda c: abs(c[1]) + 2 * math.atan(c[2]) < PI - 0.01
)


@settings(max_examples=200, deadline=None)
@given(case=vertex_cases, theta=angles, eps=st.floats(0.0, 0.5))
def test_vertex_cone_against_brute_force(case, theta, eps):
    n_in, turn, mu = case
    n_out = m.wrap(n_in + turn)
    phi = math.atan(mu)
    b = m.vertex_behaviour((theta, eps), n_in, n_out, phi, phi, turn, phi, phi)
    every_stops = True
    for d in cone_samples((theta, eps)):
        strict = point_at_vertex(d, n_in, n_out, mu, turn > 0, -1e-7)
        every_stops &= "stop" in point_at_vertex(d, n_in, n_out, mu, turn > 0, 1e-7)
        assert ("stop" not in strict) or b.may_stop, (d, strict)
        assert ("back" not in strict) or b.slide_back, (d, strict)
        assert ("forward" not in strict) or b.slide_forward, (d, strict)
        assert ("leave" not in strict) or b.may_leave, (d, strict)
        # every direction does something
        assert point_at_vertex(d, n_in, n_out, mu, turn > 0, 1e-7)
    if b.must_stop:
        assert every_stops
    assert b.covered


@settings(max_examples=200, deadline=None)
@given(case=vertex_cases, theta=angles, eps=st.floats(0.0, 0.5))
def test_vertex_cone_is_the_union_of_its_directions(case, theta, eps):
    n_in, turn, mu = case
    """The cone answer equals the OR (must_stop: the AND) of point answers, up to the sampling step."""
    n_out = m.wrap(n_in + turn)
    phi = math.atan(mu)
    args = (n_in, n_out, phi, phi, turn, phi, phi)
    b = m.vertex_behaviour((theta, eps), *args)
    pts = [m.vertex_behaviour((d, 0.0), *args) for d in cone_samples((theta, eps), 201)]
    for name in ("may_stop", "slide_back", "slide_forward", "may_leave"):
        if any(getattr(p, name) for p in pts):
            assert getattr(b, name), name
    if b.must_stop:
        assert all(p.must_stop for p in pts)


@settings(max_examples=150, deadline=None)
@given(
    normal=angles,
    theta=angles,
    eps=st.floats(0.0, 0.6),
    mu=st.floats(0.0, 2.0),
    s=st.sampled_from([0.0, 0.1]),
    rot=angles,
    turn=st.one_of(st.floats(0.05, 2.5), st.floats(-2.5, -0.05)),
)
def test_rotation_and_reflection_invariance(normal, theta, eps, mu, s, rot, turn):
    """Rotating the whole configuration changes nothing; mirroring swaps the slides."""
    phi = math.atan(mu)
    a = stop_by_formula(mu, s)
    margin = 1e-7

    def robust(f):
        # Skip configurations within `margin` of a boundary: there a rounding
        # of 1e-16 may legitimately flip an inclusive test.
        return (
            f((theta, eps))
            == f((theta + margin, eps))
            == f((theta - margin, eps))
            == f((theta, eps + margin))
            == f((theta, max(0.0, eps - margin)))
        )

    edge = lambda r: lambda c: m.edge_behaviour((c[0] + r, c[1]), normal + r, a, phi)  # noqa: E731
    if robust(edge(0.0)):
        assert edge(rot)((theta, eps)) == edge(0.0)((theta, eps))
        # mirror in the normal's line: θ → 2n − θ swaps forward and back
        e0 = edge(0.0)((theta, eps))
        mir = m.edge_behaviour((2 * normal - theta, eps), normal, a, phi)
        assert (mir.may_stop, mir.must_stop, mir.may_leave) == (e0.may_stop, e0.must_stop, e0.may_leave)
        assert (mir.slide_back, mir.slide_forward) == (e0.slide_forward, e0.slide_back)

    n_out = normal + turn
    vert = lambda r: (  # noqa: E731
        lambda c: m.vertex_behaviour(
            (c[0] + r, c[1]),
            normal + r,
            n_out + r,
            a,
            a,
            turn,
            phi,
            phi,
        )
    )
    if robust(vert(0.0)):
        assert vert(rot)((theta, eps)) == vert(0.0)((theta, eps))


@settings(max_examples=200, deadline=None)
@given(a=st.floats(-50.0, 50.0), b=st.floats(-50.0, 50.0))
def test_wrap_and_distance_properties(a, b):
    w = m.wrap(a)
    assert -PI < w <= PI
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)
    d = m.angular_distance(a, b)
    assert 0.0 <= d <= PI
    # chord length of the two unit vectors is 2 sin(d/2)
    chord = math.hypot(math.cos(a) - math.cos(b), math.sin(a) - math.sin(b))
    assert chord == pytest.approx(2 * math.sin(d / 2), abs=1e-9)


@settings(max_examples=200, deadline=None)
# w >= 1e-6: cones narrower than ANGLE_TOL are rows of COVER_ROWS.
@given(c=angles, w=st.floats(1e-6, 1.5), arcs=st.lists(st.tuples(angles, st.floats(0.0, 1.0)), max_size=5))
def test_arcs_cover_against_sampling(c, w, arcs):
    """Covered ⇒ every sampled cone direction lies in some arc (with tolerance); a sample
    robustly outside every arc ⇒ not covered."""
    got = m.arcs_cover((c, w), arcs)
    outside = False
    for d in cone_samples((c, w), 401):
        dist = min((m.angular_distance(d, ac) - aw for ac, aw in arcs), default=math.inf)
        if got:
            assert dist <= 2 * w / 400 + 1e-8
        if dist > 1e-7:
            outside = True
    if outside:
        assert not got


@settings(max_examples=200, deadline=None)
@given(
    normal=angles,
    mu=st.floats(0.0, 2.0),
    s=st.sampled_from([0.0, 0.1]),
    eps=st.floats(0.0, 0.3),
    off=st.floats(-1e-3, 1e-3),
    side=st.sampled_from([-1, 1]),
)
def test_edge_cone_edge_near_the_stop_angle(normal, mu, s, eps, off, side):
    """A cone whose near edge sits ``off`` past the stop angle may stop iff off <= 0."""
    a, phi = stop_by_formula(mu, s), math.atan(mu)
    near, far = a + off, a + off + 2 * eps  # the cone's edges, as angles from −n
    if near <= 0 or far >= PI / 2 or abs(off) < 1e-8 or abs(far - a) < 1e-8 or abs(far - phi) < 1e-8:
        return  # rounding may decide these; the table has the exact boundary rows
    theta = normal + PI + side * (near + eps)
    b = m.edge_behaviour((theta, eps), normal, a, phi)
    assert b.may_stop is (off < 0)
    assert b.must_stop is (far < a)
    assert (b.slide_forward if side > 0 else b.slide_back) is (far >= phi)
    assert not (b.slide_back if side > 0 else b.slide_forward)


@settings(max_examples=200, deadline=None)
@given(c=angles, w=st.floats(0.01, 1.0), cut=st.floats(-0.9, 0.9), gap=st.sampled_from([0.0, 1e-10, 1e-7, 1e-6, 1e-3]))
def test_arcs_cover_with_one_gap(c, w, cut, gap):
    """Two arcs tiling the cone except for a hole of width ``gap`` at ``cut``."""
    x = cut * w  # hole [x, x + gap] in cone coordinates
    left = (m.wrap(c + (-w - 0.1 + x) / 2), (x + w + 0.1) / 2)  # [−w − 0.1, x]
    right = (m.wrap(c + (x + gap + w + 0.1) / 2), (w + 0.1 - x - gap) / 2)  # [x + gap, w + 0.1]
    assert m.arcs_cover((c, w), [right, left]) is (gap < 1e-9)
