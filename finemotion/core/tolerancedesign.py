"""Tolerance design: how much error (or friction) a task can take and still be planned.

Given ``probe(value) -> Probe``, which plans the task with one parameter set
to ``value`` and says whether the answer was a certified strategy
(:data:`CERTIFIED`), a proof that no strategy of the class exists
(:data:`INFEASIBLE`), or neither (:data:`UNBACKED`: a time limit, a strategy
the checker did not prove, a cancellation), :func:`find_frontier` brackets
the frontier between a certified value and an infeasible one by k-section:
each round probes ``points_per_round`` values inside the bracket (in
parallel when the caller's ``map_probes`` runs them so).

Only backed answers move the bracket.  An unbacked probe says nothing about
its side of the frontier; it stays inside the bracket, later rounds probe
between it and the bracket's ends, and the result lists it.  The bracket is
therefore exactly as trustworthy as its two ends: a certified strategy at
one, an infeasibility proof at the other.

The search assumes that feasibility changes once over the range (more error
never helps); :attr:`Frontier.monotone` is False when the probes contradict
that (a certified value beyond an infeasible one).

:func:`feasibility_grid` evaluates a two-parameter grid (every point is
independent).  Nothing here reads or writes files.

Example
-------
A fake task that is certified below 0.3 and proved infeasible above:

>>> def probe(v):
...     return Probe(v, CERTIFIED if v < 0.3 else INFEASIBLE)
>>> f = find_frontier(probe, 0.0, 1.0, precision=0.01)
>>> f.backed, f.converged, round(f.below, 2), round(f.above, 2)
(True, True, 0.3, 0.3)
>>> f.above - f.below <= 0.01 * f.below
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, List, Optional, Sequence, Tuple

from .. import model
from .termination import Termination

__all__ = [
    "CERTIFIED",
    "INFEASIBLE",
    "UNBACKED",
    "Probe",
    "Frontier",
    "classify",
    "find_frontier",
    "grid_values",
    "feasibility_grid",
]

#: A certified strategy exists at the value (status EXACT_SOLUTION, every obligation proved).
CERTIFIED = "certified"
#: Proved: no strategy of the class with at most maxMotions motions (status INFEASIBLE).
INFEASIBLE = "infeasible"
#: Neither (TIMEOUT, UNCERTIFIED, ABORTED, ...): evidence for no side.
UNBACKED = "unbacked"

#: Probes :func:`find_frontier` makes at most unless told otherwise.
DEFAULT_MAX_PROBES = 64


@dataclass(frozen=True)
class Probe:
    """The outcome of planning at one value.

    Attributes
    ----------
    value : float or tuple of float
        The parameter value (a pair for a grid point).
    outcome : str
        :data:`CERTIFIED`, :data:`INFEASIBLE` or :data:`UNBACKED`.
    status : str
        The planner's status name (``EXACT_SOLUTION``, ``TIMEOUT``, ...).
    motions : int
        Motions of the strategy found (0 without one).
    seconds : float
        Wall time of the probe.
    reason : str
        The planner's reason or certification detail.
    data : Any
        Whatever the caller keeps with the probe (the result, the strategy).
    """

    value: Any
    outcome: str
    status: str = ""
    motions: int = 0
    seconds: float = 0.0
    reason: str = ""
    data: Any = field(default=None, compare=False, repr=False)


def classify(result: model.PlanResult) -> str:
    """Which side of the frontier a plan result backs.

    Certified only when the status is EXACT_SOLUTION, a strategy is present
    and its certificate says every obligation was proved; infeasible only for
    status INFEASIBLE; every other result backs neither side.

    >>> classify(model.PlanResult(status=model.PlanStatus.INFEASIBLE))
    'infeasible'
    >>> classify(model.PlanResult(status=model.PlanStatus.TIMEOUT))
    'unbacked'
    >>> classify(model.PlanResult(status=model.PlanStatus.EXACT_SOLUTION, certified=True))
    'unbacked'
    """
    status = result.status
    if status is model.PlanStatus.INFEASIBLE:
        return INFEASIBLE
    if (
        status is model.PlanStatus.EXACT_SOLUTION
        and result.certified
        and result.strategy is not None
        and result.certificate is not None
        and result.certificate.certified
    ):
        return CERTIFIED
    return UNBACKED


@dataclass(frozen=True)
class Frontier:
    """Where feasibility ends, as far as backed probes show.

    Values are in the caller's terms; ``find="max"`` means certified below
    the frontier and infeasible above it, ``find="min"`` the reverse.

    Attributes
    ----------
    find : str
        ``"max"`` (the largest certified value) or ``"min"`` (the smallest).
    lo, hi : float
        The range searched.
    below : float or None
        The certified value nearest the frontier (None: none certified).
    above : float or None
        The infeasible value nearest the frontier (None: none proved).
    probes : list of Probe
        Every probe, in the order made.
    unbacked : list of float
        Values of unbacked probes still inside the final bracket.
    converged : bool
        Both ends backed and the bracket no wider than ``precision`` times
        the certified value (or the absolute floor, for a value near 0).
    stop : str
        Why the search ended.
    monotone : bool
        False when a certified value lies beyond an infeasible one.
    """

    find: str
    lo: float
    hi: float
    below: Optional[float]
    above: Optional[float]
    probes: Tuple[Probe, ...]
    unbacked: Tuple[float, ...]
    converged: bool
    stop: str
    monotone: bool = True

    @property
    def backed(self) -> bool:
        """Both ends of the bracket backed (a certified value and an infeasible one)."""
        return self.below is not None and self.above is not None

    @property
    def width(self) -> Optional[float]:
        if self.below is None or self.above is None:
            return None
        return abs(self.above - self.below)

    def probe_at(self, value: Optional[float]) -> Optional[Probe]:
        """The backed probe made at ``value`` (None for None)."""
        if value is None:
            return None
        for p in self.probes:
            if p.value == value and p.outcome != UNBACKED:
                return p
        return None


def _run_map(probe: Callable[[Any], Probe], values: Sequence[Any]) -> List[Probe]:
    return [probe(v) for v in values]


def _spread(points: Sequence[float], k: int) -> List[float]:
    """``k`` new values in the gaps between sorted ``points``, the widest gaps first.

    Each next value goes to the gap whose pieces would stay widest, so with
    no unbacked points inside the bracket this is plain k-section.
    """
    gaps = [(points[i], points[i + 1]) for i in range(len(points) - 1) if points[i + 1] > points[i]]
    counts = [0] * len(gaps)
    for _ in range(k):
        i = max(range(len(gaps)), key=lambda j: (gaps[j][1] - gaps[j][0]) / (counts[j] + 1))
        counts[i] += 1
    out = []
    for (a, b), n in zip(gaps, counts):
        out += [a + (b - a) * (j + 1) / (n + 1) for j in range(n)]
    return out


def find_frontier(
    probe: Callable[[float], Probe],
    lo: float,
    hi: float,
    *,
    find: str = "max",
    precision: float = 0.01,
    points_per_round: int = 1,
    max_probes: int = DEFAULT_MAX_PROBES,
    termination: Optional[Termination] = None,
    map_probes: Optional[Callable[[Callable[[float], Probe], Sequence[float]], Iterable[Probe]]] = None,
) -> Frontier:
    """Bracket the frontier of feasibility in ``[lo, hi]`` by k-section.

    Parameters
    ----------
    probe : callable
        ``probe(value) -> Probe``; its ``value`` should be the value asked for.
    lo, hi : float
        The range, ``lo < hi``; both ends are probed first.
    find : {"max", "min"}
        ``"max"``: certified at small values, infeasible at large ones (an
        error bound); ``"min"``: the reverse.
    precision : float
        Relative: stop once the backed bracket is no wider than ``precision``
        times the certified value.  When that value is 0 (or nearly), the
        floor ``precision**2 * (hi - lo)`` is used instead.
    points_per_round : int
        Values probed per round (k-section; 1 is bisection).
    max_probes : int
        Stop after this many probes.
    termination : Termination, optional
        Checked between rounds; the rounds already made are kept.
    map_probes : callable, optional
        ``map_probes(probe, values)`` returns the probes of ``values`` in
        order (e.g. run in parallel); default one after the other.

    Returns
    -------
    Frontier
    """
    if find not in ("max", "min"):
        raise ValueError(f"find must be 'max' or 'min', got {find!r}")
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"the range must be finite with lo < hi, got [{lo!r}, {hi!r}]")
    if not precision > 0:
        raise ValueError(f"precision must be positive, got {precision!r}")
    if points_per_round < 1 or max_probes < 2:
        raise ValueError("points_per_round must be at least 1 and max_probes at least 2")
    run = map_probes or _run_map
    # Work in u = sign * value, where certified lies at small u.
    sign = 1.0 if find == "max" else -1.0
    u_lo, u_hi = sorted((sign * lo, sign * hi))
    probes: List[Probe] = []
    good: Optional[float] = None  # largest certified u
    bad: Optional[float] = None  # smallest infeasible u
    unbacked: List[float] = []
    monotone = True
    floor = precision**2 * (hi - lo)

    def record(batch: Iterable[Probe]) -> None:
        nonlocal good, bad, monotone
        for p in batch:
            probes.append(p)
            u = sign * float(p.value)
            if p.outcome == CERTIFIED:
                good = u if good is None else max(good, u)
            elif p.outcome == INFEASIBLE:
                bad = u if bad is None else min(bad, u)
            else:
                unbacked.append(u)
        if good is not None and bad is not None and good > bad:
            monotone = False

    def inside() -> List[float]:
        a = good if good is not None else u_lo
        b = bad if bad is not None else u_hi
        return sorted({u for u in unbacked if a < u < b})

    def done() -> Tuple[bool, str]:
        if not monotone:
            return True, "the probes contradict monotonicity (certified beyond infeasible)"
        if bad is not None and bad <= u_lo:
            return True, "infeasible at the end of the range where it should be easiest"
        if good is not None and good >= u_hi:
            return True, "certified across the whole range: the frontier lies beyond it"
        if good is not None and bad is not None:
            width = bad - good
            if width <= precision * abs(good):
                return True, "precision reached"
            if width <= floor:
                return True, "precision reached (as the absolute floor precision² × range: the value is near 0)"
        return False, ""

    def result(converged: bool, stop: str) -> Frontier:
        return Frontier(
            find,
            lo,
            hi,
            None if good is None else sign * good,
            None if bad is None else sign * bad,
            tuple(probes),
            tuple(sign * u for u in inside()),
            converged,
            stop,
            monotone,
        )

    # Both ends first: they say whether the frontier lies in the range at all.
    record(run(probe, [sign * u_lo, sign * u_hi]))
    while True:
        finished, why = done()
        if finished:
            return result(why.startswith("precision reached"), why)
        if len(probes) >= max_probes:
            return result(False, f"probe budget of {max_probes} spent")
        if termination is not None and termination.should_stop():
            return result(False, termination.reason())
        a = good if good is not None else u_lo
        b = bad if bad is not None else u_hi
        points = [a] + inside() + [b]
        # Gaps already no wider than the floor cannot be split usefully.
        if max(points[i + 1] - points[i] for i in range(len(points) - 1)) <= floor:
            return result(False, "the bracket is covered by unbacked probes")
        k = min(points_per_round, max_probes - len(probes))
        record(run(probe, [sign * u for u in _spread(points, k)]))


def grid_values(lo: float, hi: float, n: int) -> List[float]:
    """``n`` evenly spaced values from ``lo`` to ``hi`` (both included).

    >>> grid_values(0.0, 1.0, 3)
    [0.0, 0.5, 1.0]
    """
    if n < 1:
        raise ValueError(f"a grid needs at least one value, got {n}")
    if n == 1:
        return [lo]
    return [lo + (hi - lo) * i / (n - 1) for i in range(n)]


def feasibility_grid(
    probe: Callable[[Tuple[float, float]], Probe],
    xs: Sequence[float],
    ys: Sequence[float],
    *,
    map_probes: Optional[Callable[[Callable, Sequence], Iterable[Probe]]] = None,
) -> List[List[Probe]]:
    """Probe every point of ``xs`` × ``ys``: ``grid[j][i]`` is the probe at ``(xs[i], ys[j])``.

    >>> g = feasibility_grid(lambda p: Probe(p, CERTIFIED if sum(p) < 1 else INFEASIBLE), [0, 1], [0, 1])
    >>> [[p.outcome for p in row] for row in g]
    [['certified', 'infeasible'], ['infeasible', 'infeasible']]
    """
    run = map_probes or _run_map
    points = [(x, y) for y in ys for x in xs]
    flat = list(run(probe, points))
    return [flat[j * len(xs) : (j + 1) * len(xs)] for j in range(len(ys))]
