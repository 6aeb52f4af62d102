"""Generalized-damper contact rules under a velocity cone (docs/DESIGN.md §1; LMT appendix).

The controller's actual nominal velocity lies, at every instant, in the cone
``K(θ) = [θ − ε_v, θ + ε_v]`` and may change arbitrarily inside it.  These
functions answer, for a whole cone at once, what the part *may* do on a
C-surface or at a vertex: stick (or slide so slowly that the executor calls
it stopped), slide toward either end, or leave.  Every "may" answer is
inclusive at its boundary (impending motion counts as may-stick), so the
answers over-approximate the robot's behaviour, which is what a strong
pre-image needs.

Angles are radians; an *arc* is ``(centre, half_width)`` on the circle of
directions, closed.

Sliding speed (LMT Fig. 19): pushing with unit ``v0`` at angle α from the
inward-normal's opposite, the slide speed is ``sin α − μ cos α =
sin(α − φ) / cos φ``.  It falls below a threshold ``s`` exactly when
``α ≤ φ + asin(s cos φ)``, the *stop angle* returned by :func:`stop_angle`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, List, Optional, Sequence, Tuple

from .tolerances import MECHANICS_ANGLE_TOL

CentredArc = Tuple[float, float]  # (centre, half-width), closed

TWO_PI = 2.0 * math.pi
#: Slack added to every closed-arc intersection test so that rounding can
#: only ever add behaviours, never remove them (finemotion/core/tolerances.py).
ANGLE_TOL = MECHANICS_ANGLE_TOL


def wrap(a: float) -> float:
    """Angle in (−π, π].

    >>> round(wrap(3 * math.pi), 9)
    3.141592654
    """
    a = math.fmod(a + math.pi, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi


def angle_of(v: Sequence[float]) -> float:
    """Direction angle of vector ``v``."""
    return math.atan2(v[1], v[0])


def angular_distance(a: float, b: float) -> float:
    """Unsigned distance between two directions, in [0, π]."""
    return abs(wrap(a - b))


def arcs_intersect(p: CentredArc, q: CentredArc) -> bool:
    """Closed arcs intersect (with :data:`ANGLE_TOL` slack).

    >>> arcs_intersect((0.0, 0.1), (0.3, 0.2))
    True
    >>> arcs_intersect((0.0, 0.1), (0.5, 0.2))
    False
    """
    if p[1] < 0 or q[1] < 0:
        return False
    return angular_distance(p[0], q[0]) <= p[1] + q[1] + ANGLE_TOL


def arc_within(p: CentredArc, q: CentredArc) -> bool:
    """CentredArc ``p`` lies inside arc ``q`` (strictly conservative: no slack)."""
    if q[1] >= math.pi:
        return True
    return angular_distance(p[0], q[0]) + p[1] < q[1] - ANGLE_TOL


def arc_from_to(start: float, end: float) -> CentredArc:
    """The closed arc swept counter-clockwise from ``start`` to ``end``."""
    sweep = (end - start) % TWO_PI
    return (wrap(start + sweep / 2.0), sweep / 2.0)


def arcs_cover(k: CentredArc, arcs: Iterable[CentredArc]) -> bool:
    """Whether the union of closed ``arcs`` covers arc ``k``.

    Used as a safety net: a contact state whose rules leave some cone
    direction without a behaviour is treated as unsafe.

    >>> arcs_cover((0.0, 0.2), [(-0.1, 0.15), (0.15, 0.1)])
    True
    >>> arcs_cover((0.0, 0.2), [(-0.1, 0.05), (0.15, 0.1)])
    False
    """
    lo, hi = -k[1], k[1]
    spans = []
    for c, w in arcs:
        if w < 0:
            continue
        if w >= math.pi:
            return True
        d = wrap(c - k[0])
        for shift in (-TWO_PI, 0.0, TWO_PI):
            a, b = d + shift - w, d + shift + w
            if b >= lo - ANGLE_TOL and a <= hi + ANGLE_TOL:
                spans.append((a, b))
    spans.sort()
    reach = lo
    for a, b in spans:
        if a > reach + ANGLE_TOL:
            return False
        reach = max(reach, b)
        if reach >= hi:
            return True
    # No span at all covers nothing, not even a cone narrower than the slack.
    return bool(spans) and reach >= hi - ANGLE_TOL


def stop_angle(mu: float, stop_speed_fraction: float) -> float:
    """Largest angle from −n at which the part may stop on a surface.

    Sticks for α ≤ φ = atan μ; between φ and the returned angle it slides
    slower than ``stop_speed_fraction`` of the nominal speed, which the
    executor also calls stopped.

    >>> round(math.degrees(stop_angle(0.25, 0.0)), 6)
    14.036243
    >>> stop_angle(0.25, 0.05) > stop_angle(0.25, 0.0)
    True
    """
    phi = math.atan(mu)
    if stop_speed_fraction <= 0.0:
        return phi
    return min(math.pi / 2, phi + math.asin(min(1.0, stop_speed_fraction * math.cos(phi))))


def surface_angles(mu_lo: float, mu_hi: float, stop_speed_fraction: float, tilt: float = 0.0) -> Tuple[float, float]:
    """(stop angle, slide angle) of a surface whose friction lies in [μ_lo, μ_hi]
    and whose contact normal lies within ``tilt`` of nominal (docs/DESIGN.md §3.2).

    Both are measured from the nominal −n.  The part may stop for pushes up
    to the widest stop angle (μ_hi, the normal turned away by ``tilt``) and
    may slide from the narrowest friction angle on (μ_lo, turned toward):
    over every admissible world both are "may" answers, so the stop arc
    only grows and the slide arcs only grow (LMT §2.4: the sticking range
    "can be conservatively bounded by a cone, which may be wider").

    >>> a, p = surface_angles(0.25, 0.25, 0.0)
    >>> a == p == math.atan(0.25)
    True
    >>> a, p = surface_angles(0.2, 0.3, 0.0, tilt=0.01)
    >>> round(a - math.atan(0.3), 9), round(math.atan(0.2) - p, 9)
    (0.01, 0.01)
    """
    stop = min(math.pi / 2, stop_angle(mu_hi, stop_speed_fraction) + tilt)
    # The slide angle may be negative (μ_lo < tan tilt): on a tilted, nearly
    # frictionless wall a push a little behind the nominal normal may slide.
    return stop, min(stop, math.atan(mu_lo) - tilt)


@dataclass(frozen=True)
class Behaviour:
    """What a cone may do in one contact state (all inclusive "may" answers).

    ``slide_back``/``slide_forward`` are along the C-surface toward its start
    ``a`` / end ``b`` (F on the left of ``a -> b``); for a vertex they mean
    back along the incoming edge / forward along the outgoing edge.
    ``covered`` is False if some cone direction matched no rule; such a state
    must be treated as unsafe.
    """

    may_stop: bool
    must_stop: bool
    slide_back: bool
    slide_forward: bool
    may_leave: bool
    covered: bool = True


def _edge_arcs(normal_angle: float, alpha_stop: float, phi: Optional[float] = None, tilt: float = 0.0):
    """Stop, slide-forward, slide-back and leave arcs of one surface.

    Slides start at the friction angle φ (not at the stop angle): between φ
    and the stop angle the part slides slower than the stop threshold, so it
    *may* be called stopped, but it also creeps along the surface, and both
    behaviours must be kept.  With the contact normal uncertain by ``tilt``
    a push up to ``tilt`` past the tangent may still slide, and one up to
    ``tilt`` below it may leave: both arcs reach across the tangent.
    """
    phi = alpha_stop if phi is None else min(phi, alpha_stop)
    down = normal_angle + math.pi  # −n
    # Slide toward b (tangent t = −n rotated +90°) for α in [φ, 90° + tilt].
    half = max(0.0, (math.pi / 2 + tilt - phi) / 2.0)
    forward = (down + phi + half, half) if phi < math.pi / 2 else (0.0, -1.0)
    back = (down - phi - half, half) if phi < math.pi / 2 else (0.0, -1.0)
    stop = (down, alpha_stop)
    leave = (normal_angle, math.pi / 2 + tilt)
    return stop, forward, back, leave


def edge_behaviour(
    cone: CentredArc, normal_angle: float, alpha_stop: float, phi: Optional[float] = None, tilt: float = 0.0
) -> Behaviour:
    """Behaviour of the cone on the interior of a C-surface (docs/DESIGN.md §1).

    Parameters
    ----------
    cone : (θ, half-width)
    normal_angle : direction of the inward normal n
    alpha_stop : :func:`stop_angle` of the surface
    phi : friction angle atan μ (default: ``alpha_stop``, no creeping band)
    tilt : how far the contact normal may lie from ``normal_angle``
        (:func:`surface_angles` has already widened ``alpha_stop`` and
        narrowed ``phi`` by it)

    Examples
    --------
    Straight down onto a floor (n = +y) with μ = 0.25 sticks:

    >>> b = edge_behaviour((-math.pi / 2, 0.1), math.pi / 2, stop_angle(0.25, 0.0))
    >>> b.may_stop, b.must_stop, b.slide_forward, b.may_leave
    (True, True, False, False)

    Down and to the right at 45° slides toward +x (the surface's b end):

    >>> b = edge_behaviour((-math.pi / 4, 0.1), math.pi / 2, stop_angle(0.25, 0.0))
    >>> b.may_stop, b.slide_forward, b.slide_back
    (False, True, False)
    """
    stop, forward, back, leave = _edge_arcs(normal_angle, alpha_stop, phi, tilt)
    arcs = [stop, forward, back, leave]
    return Behaviour(
        may_stop=arcs_intersect(cone, stop),
        must_stop=arc_within(cone, stop),
        slide_back=arcs_intersect(cone, back),
        slide_forward=arcs_intersect(cone, forward),
        may_leave=arcs_intersect(cone, leave),
        covered=arcs_cover(cone, arcs),
    )


def vertex_arcs(
    n_in: float,
    n_out: float,
    stop_in: float,
    stop_out: float,
    turn: float,
    phi_in: Optional[float] = None,
    phi_out: Optional[float] = None,
    tilt: float = 0.0,
):
    """Stop, slide and free arcs at a vertex of F.

    ``n_in``/``n_out`` are the inward normals of the incoming and outgoing
    edges, ``turn`` the signed turn angle from the incoming to the outgoing
    tangent (> 0: concave corner, F's interior angle < 180°; < 0: convex).
    Returns ``(stop, slide_back, slide_forward, free)``.

    The stop arc spans −n_in … −n_out widened by the stop angles: in a
    concave corner this is LMT's negated cone spanned by both friction cones;
    at a convex vertex it covers pushing into the tip (the contact normal may
    be any direction between the two normals) and sticking at the end of
    either edge.
    """
    down_in = n_in + math.pi
    # Express −n_out relative to −n_in: it sits at +turn (normals turn with tangents).
    lo = min(-stop_in, turn - stop_out)
    hi = max(stop_in, turn + stop_out)
    stop = (down_in + (lo + hi) / 2.0, (hi - lo) / 2.0)
    t_out = n_out - math.pi / 2
    t_in = n_in - math.pi / 2
    if turn > 0 and hi - lo >= math.pi - ANGLE_TOL:
        # The cone the two stop cones span is the whole plane (a wedge: the
        # corner's angle is at most the sum of the stop angles), so every push
        # that does not leave into the free wedge may stick: all but the free
        # wedge shrunk by the normals' tilt.
        if math.pi - turn > 2 * tilt:
            stop = arc_from_to(t_in + math.pi - tilt, t_out + tilt)
        else:  # a tilted wedge may have no free directions left
            stop = (0.0, math.pi)
    _, _, back, _ = _edge_arcs(n_in, stop_in, phi_in, tilt)
    _, forward, _, _ = _edge_arcs(n_out, stop_out, phi_out, tilt)
    if turn > 0:
        # Concave: free directions form the wedge from t_out round to −t_in
        # (widened by the normals' tilt on both sides).
        free = [arc_from_to(t_out - tilt, t_in + math.pi + tilt)]
    else:
        # Convex: free unless pushing into both edges at once.
        free = [(n_in, math.pi / 2 + tilt), (n_out, math.pi / 2 + tilt)]
    return stop, back, forward, free


def vertex_behaviour(
    cone: CentredArc,
    n_in: float,
    n_out: float,
    stop_in: float,
    stop_out: float,
    turn: float,
    phi_in: Optional[float] = None,
    phi_out: Optional[float] = None,
    tilt: float = 0.0,
) -> Behaviour:
    """Behaviour of the cone at a vertex of F (concave corner or convex vertex).

    Examples
    --------
    Bottom-right corner of a hole (floor then a wall going up): pushing
    down-right sticks.

    >>> a = stop_angle(0.25, 0.0)
    >>> b = vertex_behaviour((-math.pi / 4, 0.1), math.pi / 2, math.pi, a, a, math.pi / 2)
    >>> b.must_stop, b.may_leave
    (True, False)
    """
    stop, back, forward, free = vertex_arcs(n_in, n_out, stop_in, stop_out, turn, phi_in, phi_out, tilt)
    arcs: List[CentredArc] = [stop, back, forward, *free]
    return Behaviour(
        may_stop=arcs_intersect(cone, stop),
        must_stop=arc_within(cone, stop),
        slide_back=arcs_intersect(cone, back),
        slide_forward=arcs_intersect(cone, forward),
        may_leave=any(arcs_intersect(cone, f) for f in free),
        covered=arcs_cover(cone, arcs),
    )
