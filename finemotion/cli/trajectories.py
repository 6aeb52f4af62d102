"""A few simulated motions for pictures and demos.

Thin glue over the Monte-Carlo simulator :mod:`finemotion.core.simulate`: random start
points in a region, a mix of the simulator's standard error histories, one
simulated motion each.  These trajectories illustrate a pre-image; they are never
evidence for a certificate.

When the simulator is missing or its interface is not the one expected,
:func:`simulate_trajectories` raises :class:`SimulatorUnavailable` with the
reason, so callers can draw their picture without trajectories and say why.
"""

from __future__ import annotations

import importlib
from typing import Any, List, Optional, Sequence, Tuple

import numpy as np
from dataclasses import dataclass

from shapely.geometry import Point as ShPoint
from shapely.prepared import prep

from finemotion.core.geometry import FreeSpace


@dataclass(frozen=True)
class Trajectory:
    """One simulated motion, as drawn.

    Attributes
    ----------
    start : (x, y)
    history : str
        Name of the error history (``"const+"``, ``"bang-bang-3"``, ...).
    status : str
        The simulator's status: ``"stopped"``, ``"escaped"`` or ``"timeout"``.
    success : bool
        The motion stopped in the goal.
    path : list of (x, y)
    outcome : object
        The simulator's full outcome.
    """

    start: Tuple[float, float]
    history: str
    status: str
    success: bool
    path: list
    outcome: Any = None


class SimulatorUnavailable(RuntimeError):
    """The simulator cannot be used; the message says why."""


def _simulator():
    try:
        sim = importlib.import_module("finemotion.core.simulate")
    except ImportError as e:
        raise SimulatorUnavailable(f"no simulator ({e})") from None
    missing = [name for name in ("simulate_motion", "standard_histories") if not hasattr(sim, name)]
    if missing:
        raise SimulatorUnavailable(f"finemotion.core.simulate lacks {', '.join(missing)}")
    return sim


def simulator_available() -> bool:
    """Whether :func:`simulate_trajectories` can be expected to work."""
    try:
        _simulator()
    except SimulatorUnavailable:
        return False
    return True


def sample_points(region, n: int, rng: np.random.Generator) -> List[Tuple[float, float]]:
    """``n`` points drawn uniformly from ``region`` (by area; by length if it is 1-D).

    Examples
    --------
    >>> from shapely.geometry import box
    >>> pts = sample_points(box(0, 0, 2, 1), 5, np.random.default_rng(0))
    >>> len(pts), all(0 <= x <= 2 and 0 <= y <= 1 for x, y in pts)
    (5, True)
    """
    if region is None or region.is_empty or n <= 0:
        return []
    out: List[Tuple[float, float]] = []
    if region.area > 0:
        xmin, ymin, xmax, ymax = region.bounds
        inside = prep(region)
        tries = 0
        while len(out) < n and tries < 10000 * n:
            batch = rng.uniform((xmin, ymin), (xmax, ymax), size=(4 * n, 2))
            for x, y in batch:
                tries += 1
                if inside.contains(ShPoint(x, y)):
                    out.append((float(x), float(y)))
                    if len(out) == n:
                        break
        if len(out) < n:  # a sliver: fall back to points on it
            out += [tuple(region.representative_point().coords[0])] * (n - len(out))
        return out
    if region.length > 0:
        for s in rng.uniform(0, region.length, size=n):
            p = _interpolate(region, float(s))
            out.append((float(p.x), float(p.y)))
        return out
    p = region.representative_point()
    return [(float(p.x), float(p.y))] * n


def _interpolate(geom, s: float):
    """The point at distance ``s`` along the 1-D parts of ``geom``."""
    if geom.geom_type == "LineString":
        return geom.interpolate(s)
    for part in getattr(geom, "geoms", []):
        if s <= part.length:
            return _interpolate(part, s)
        s -= part.length
    return geom.representative_point()


def _stopped_in(goal, outcome, sim, tol: float = 1e-9) -> bool:
    if hasattr(sim, "in_goal"):
        return bool(sim.in_goal(outcome, goal, tol))
    position = getattr(outcome, "position", None)
    return (
        getattr(outcome, "status", None) == "stopped"
        and position is not None
        and goal.distance(ShPoint(position)) <= tol
    )


def simulate_trajectories(
    space: FreeSpace,
    start_region,
    goal,
    theta: float,
    eps_v: float,
    n: int = 12,
    *,
    seed: int = 0,
    n_random: Optional[int] = None,
    **options: Any,
) -> List[Trajectory]:
    """Simulate ``n`` motions under command ``theta`` from random starts.

    Starts are drawn uniformly from ``start_region``; error histories are picked
    evenly from the simulator's standard family (constant, switching and random
    ones), so a dozen motions show the spread of the cone.

    Parameters
    ----------
    space : finemotion.core.geometry.FreeSpace
    start_region : shapely geometry
    goal : shapely geometry
        A motion succeeds when it stops in the goal.
    theta, eps_v : float
        Command and control uncertainty (radians).
    n : int
        Number of motions.
    seed : int
        Seed of the random generator (start points and random histories).
    n_random : int, optional
        Random histories requested from the simulator (default: enough to
        make ``n`` together with the deterministic ones, at least one).
    **options
        Passed on to ``simulate_motion`` (``stop_speed_fraction``,
        ``settle_time``, ...).

    Returns
    -------
    list of Trajectory

    Raises
    ------
    SimulatorUnavailable
        If there is no usable simulator.
    """
    sim = _simulator()
    rng = np.random.default_rng(seed)
    starts = sample_points(start_region, n, rng)
    if not starts:
        return []
    try:
        if n_random is None:
            # Every deterministic history once, random ones for the rest.
            base = len(sim.standard_histories(eps_v, rng, 0))
            n_random = max(1, n - base)
        family = list(sim.standard_histories(eps_v, rng, n_random))
    except TypeError as e:
        raise SimulatorUnavailable(f"unexpected standard_histories interface: {e}") from None
    if not family:
        raise SimulatorUnavailable("the simulator returned no error histories")
    named = [
        h if isinstance(h, tuple) and len(h) == 2 and callable(h[1]) else (f"history-{i}", h)
        for i, h in enumerate(family)
    ]
    # Mix the kinds of history: evenly spaced picks when there are more than n.
    if len(named) > n:
        picks = [named[int(i)] for i in np.linspace(0, len(named) - 1, n).round()]
    else:
        picks = [named[k % len(named)] for k in range(n)]
    out: List[Trajectory] = []
    for start, (name, history) in zip(starts, picks):
        try:
            outcome = sim.simulate_motion(space, start, theta, eps_v, history, **options)
        except TypeError as e:
            raise SimulatorUnavailable(f"unexpected simulate_motion interface: {e}") from None
        path = [tuple(map(float, p)) for p in getattr(outcome, "path", [])] or [start]
        status = str(getattr(outcome, "status", "unknown"))
        out.append(Trajectory(start, str(name), status, _stopped_in(goal, outcome, sim), path, outcome))
    return out


def summarize(trajectories: Sequence[Trajectory]) -> str:
    """One line such as ``"12 simulated: 11 reached the goal, 1 did not (1 stopped)"``."""
    if not trajectories:
        return "no simulated motions"
    ok = sum(1 for t in trajectories if t.success)
    text = f"{len(trajectories)} simulated: {ok} reached the goal"
    failed = [t for t in trajectories if not t.success]
    if failed:
        kinds: dict = {}
        for t in failed:
            kinds[t.status] = kinds.get(t.status, 0) + 1
        text += f", {len(failed)} did not (" + ", ".join(f"{v} {k}" for k, v in sorted(kinds.items())) + ")"
    return text
