"""Monte-Carlo simulation of the generalized-damper motion model (docs/DESIGN.md §1).

This module is an *independent* implementation of the physics the planner
reasons about.  It shares only the data classes of :mod:`finemotion.core.geometry`
with the planner; all contact logic is derived here from the model, so that
agreement between the two is a genuine cross-check (docs/DESIGN.md §7).

Model
-----
The robot is a point in C-space.  Free space F is given by a
:class:`~finemotion.core.geometry.FreeSpace`: its ``surfaces`` are wall segments
``a -> b`` with F on the left, unit inward normal ``normal`` and friction
coefficient μ (friction angle φ = atan μ).

* The controller commands the unit direction θ; the actual nominal velocity
  is ``v0 = s·(cos(θ+e), sin(θ+e))`` where the error ``e(t)`` lies in
  ``[-eps_v, eps_v]`` and may vary arbitrarily in time (an *error history*,
  a callable ``t -> e``; values are clipped to the cone).
* In free space the velocity is ``v0``.
* On a C-surface with ``v0·n < 0``: with α the angle between ``v0`` and
  ``-n`` the robot sticks if ``α <= φ`` (the boundary counts as sticking,
  to within :data:`ANGLE_TOL`), otherwise it slides along the tangent
  toward ``sign(v0·t)`` with speed ``s(|v0·t| - μ|v0·n|)``.  With
  ``v0·n >= 0`` it moves freely (leaves, or grazes along the surface).
* At a vertex the local shape of F is a *sector* between two walls (rays
  leaving the vertex), of interior angle β:

  - ``v0`` points into the sector (closed): free motion.
  - concave corner (β <= π): sticks if ``-v0`` lies in the convex cone
    spanned by both walls' friction cones; otherwise it slides out, away
    from the vertex, along the wall that ``v0`` presses against and whose
    friction cone ``v0`` leaves.
  - convex vertex (β > π), ``v0`` pointing into the obstacle's wedge: the
    robot moves on to whichever wall it can slide along away from the
    vertex (when both are possible, the faster slide); if neither, it
    sticks.  Sliding off the end of a wall with ``v0`` pointing into the
    sector is free flight.
* Reaching the workspace box where no wall covers it is *escape*.
* Non-uniqueness: in a sharp concave corner with high friction both jamming
  and sliding out can be consistent with the damper and Coulomb's law (e.g.
  interior angle 0.5 rad, μ = 0 and 1, ``v0`` pointing 0.5 rad past the
  second wall); the rule above then sticks.  At a vertex where F has several
  sectors (obstacles touching at a point) the sector containing ``-v0`` (or
  nearest to it) is taken to be the robot's.
* The executor's stop rule ends the motion once the speed has stayed below
  ``stop_speed_fraction · s`` for ``settle_time``; ``max_time`` gives a
  timeout.

Integration is hybrid: the error is sampled at the start of each step of
length ``dt`` and held over the step; within a step the motion is solved
exactly (piecewise linear): free flight is ray-cast against every wall, so it
never tunnels, slides run exactly along their wall and stop at its end, and
the stop rule is evaluated in continuous time over the resulting pieces.
Runs of steps in one contact state are evaluated in bulk with numpy, and a
history that declares itself constant over an interval (``constant_until``)
is integrated over that interval in one exact step.

Example
-------
>>> from finemotion.core.geometry import CSurface, FreeSpace
>>> floor = CSurface(a=(-5.0, 0.0), b=(5.0, 0.0), normal=(0.0, 1.0), friction=0.25)
>>> space = FreeSpace(region=None, workspace=(-5.0, -1.0, 5.0, 5.0),
...                   c_obstacles=[], surfaces=(floor,))
>>> out = simulate_motion(space, (0.0, 2.0), -math.pi / 2, 0.1, constant(0.1))
>>> out.status, round(out.position[1], 9), out.stuck_surface
('stopped', 0.0, 0)
"""

from __future__ import annotations

import copy
import math
import weakref
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np
import shapely
from shapely.geometry import Point as _ShPoint, Polygon as _ShPolygon

from . import tolerances
from .geometry import FreeSpace
from .task import DEFAULT_SETTLE_TIME, DEFAULT_STOP_SPEED_FRACTION, Point

#: Distance within which the robot is in contact with a wall (or a vertex,
#: or the workspace box).  Contact points are snapped exactly onto the wall.
CONTACT_TOL = tolerances.CONTACT_TOL
#: Angular tolerance (radians) of the friction-cone tests; within it the
#: boundary case is taken, which is sticking.
ANGLE_TOL = tolerances.SIMULATOR_ANGLE_TOL
#: After this many consecutive contact events that consume no time (a
#: numerically degenerate spot) the robot is held for the rest of the step.
MAX_STALLED_EVENTS = 64
# Step and time tolerances (units and reasons: finemotion/core/tolerances.py).
START_TOL = tolerances.SIM_START_TOL
STEP_ROUNDING = tolerances.SIM_STEP_ROUNDING
SETTLE_TOL = tolerances.SIM_SETTLE_TOL
STALL_REL = tolerances.SIM_STALL_REL
IN_GOAL_TOL = tolerances.SIM_IN_GOAL_TOL
#: One recorded path point per this many integration steps (plus every
#: contact event).
PATH_STRIDE = 10
#: Default ``max_time`` is this many workspace diagonals divided by the speed.
MAX_TIME_DIAGONALS = 20.0

# Bulk evaluation: chunk sizes (steps) and the shortest constant interval
# (in steps) integrated as one exact step.
_CHUNK_MIN = 32
_CHUNK_MAX = 2048
_BIG_STEP_MIN = 32
# A bulk slide hands over to the exact stepper this close to a wall's end.
_END_MARGIN_FACTOR = 100.0

# Location kinds.
_LOC_ESCAPED, _LOC_FREE, _LOC_EDGE, _LOC_VERTEX = range(4)
# Local motion modes.  On an edge SLIDE_A means toward +t, SLIDE_B toward -t;
# at a vertex SLIDE_A is along the sector's clockwise ray, SLIDE_B along its
# counter-clockwise ray.
_M_FREE, _M_STICK, _M_SLIDE_A, _M_SLIDE_B = range(4)
_MODE_NAMES = {_M_FREE: "free", _M_STICK: "stick", _M_SLIDE_A: "slide", _M_SLIDE_B: "slide"}

_TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------------------
# Error histories
# ---------------------------------------------------------------------------


class ErrorHistory:
    """Base class of error histories: a callable ``t -> e`` (radians).

    Subclasses evaluate scalars and numpy arrays alike and may declare
    piecewise-constant intervals through :meth:`constant_until`.  Any plain
    callable ``t -> float`` is accepted wherever a history is expected.

    Examples
    --------
    >>> h = switching([0.1, -0.1], 0.5)
    >>> float(h(0.2)), float(h(0.7)), h.constant_until(0.2)
    (0.1, -0.1, 0.5)
    """

    #: Whether ``__call__`` accepts an array of times.
    vectorized = True

    def __call__(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def constant_until(self, t: float) -> float:
        """Return ``T >= t`` such that the history is constant on ``[t, T)``.

        ``T == t`` means no such interval is known.
        """
        return t


class _Constant(ErrorHistory):
    def __init__(self, e: float):
        self.e = float(e)

    def __call__(self, t):
        if np.ndim(t):
            return np.full(np.shape(t), self.e)
        return self.e

    def constant_until(self, t: float) -> float:
        return math.inf

    def __repr__(self) -> str:
        return f"constant({self.e!r})"


class _Switching(ErrorHistory):
    def __init__(self, values: Sequence[float], period: float):
        if period <= 0:
            raise ValueError("period must be positive")
        if len(values) == 0:
            raise ValueError("values must not be empty")
        self.values = np.asarray(values, dtype=float)
        self.period = float(period)

    def _index(self, t):
        return np.floor(np.asarray(t, dtype=float) / self.period).astype(np.int64)

    def __call__(self, t):
        out = self.values[self._index(t) % len(self.values)]
        return out if np.ndim(t) else float(out)

    def constant_until(self, t: float) -> float:
        return float(self._index(t) + 1) * self.period

    def __repr__(self) -> str:
        return f"switching({self.values.tolist()!r}, {self.period!r})"


class _RandomWalk(ErrorHistory):
    """Reflected Gaussian random walk on a time grid (piecewise constant)."""

    def __init__(self, rng, eps_v: float, sigma: float, step: float, start: Optional[float]):
        if step <= 0:
            raise ValueError("step must be positive")
        self.rng = rng
        self.eps = abs(float(eps_v))
        self.sigma = float(sigma)
        self.step = float(step)
        x0 = rng.uniform(-self.eps, self.eps) if start is None else float(start)
        self._raw = np.array([x0])
        self._vals = self._fold(self._raw)

    def _fold(self, x):
        if self.eps == 0.0:
            return np.zeros_like(x)
        w = 4.0 * self.eps
        y = np.mod(x + self.eps, w)
        return np.where(y <= 2.0 * self.eps, y, w - y) - self.eps

    def _extend(self, n: int) -> None:
        while len(self._raw) < n:
            m = max(len(self._raw), n - len(self._raw), 256)
            inc = self.rng.normal(0.0, self.sigma * math.sqrt(self.step), size=m)
            raw = self._raw[-1] + np.cumsum(inc)
            self._raw = np.concatenate([self._raw, raw])
            self._vals = np.concatenate([self._vals, self._fold(raw)])

    def _index(self, t):
        return np.maximum(np.floor(np.asarray(t, dtype=float) / self.step).astype(np.int64), 0)

    def __call__(self, t):
        idx = self._index(t)
        self._extend(int(np.max(idx)) + 1)
        out = self._vals[idx]
        return out if np.ndim(t) else float(out)

    def constant_until(self, t: float) -> float:
        return float(self._index(t) + 1) * self.step

    def __repr__(self) -> str:
        return f"random_walk(eps_v={self.eps!r}, sigma={self.sigma!r})"


class _BangBang(ErrorHistory):
    """Random switching between ±eps_v with exponential dwell times."""

    def __init__(self, rng, eps_v: float, mean_dwell: float):
        if mean_dwell <= 0:
            raise ValueError("mean_dwell must be positive")
        self.rng = rng
        self.eps = abs(float(eps_v))
        self.mean_dwell = float(mean_dwell)
        self.sign0 = 1.0 if rng.random() < 0.5 else -1.0
        self._switch = np.cumsum(rng.exponential(self.mean_dwell, size=64))

    def _extend(self, t_max: float) -> None:
        while self._switch[-1] <= t_max:
            more = self._switch[-1] + np.cumsum(self.rng.exponential(self.mean_dwell, size=len(self._switch)))
            self._switch = np.concatenate([self._switch, more])

    def __call__(self, t):
        ta = np.asarray(t, dtype=float)
        self._extend(float(np.max(ta)))
        n = np.searchsorted(self._switch, ta, side="right")
        out = self.eps * self.sign0 * np.where(n % 2 == 0, 1.0, -1.0)
        return out if np.ndim(t) else float(out)

    def constant_until(self, t: float) -> float:
        self._extend(t)
        return float(self._switch[np.searchsorted(self._switch, t, side="right")])

    def __repr__(self) -> str:
        return f"bang_bang(eps_v={self.eps!r}, mean_dwell={self.mean_dwell!r})"


def constant(e: float) -> ErrorHistory:
    """The constant error history ``t -> e``.

    Examples
    --------
    >>> constant(0.05)(3.0)
    0.05
    """
    return _Constant(e)


def switching(values: Sequence[float], period: float) -> ErrorHistory:
    """Cycle through ``values``, holding each for ``period`` time units.

    Examples
    --------
    >>> h = switching([0.1, -0.1], 1.0)
    >>> [float(h(t)) for t in (0.0, 0.99, 1.0, 2.5)]
    [0.1, 0.1, -0.1, 0.1]
    """
    return _Switching(values, period)


def random_walk(rng, eps_v: float, sigma: float, *, step: float = 0.01, start: Optional[float] = None) -> ErrorHistory:
    """A Gaussian random walk reflected into ``[-eps_v, eps_v]``.

    Parameters
    ----------
    rng : numpy.random.Generator or int
        Source of randomness (an int is used as a seed).
    eps_v : float
        Half-width of the cone.
    sigma : float
        Diffusion coefficient (radians per sqrt(time unit)).
    step : float
        The walk is constant on a grid of this spacing.
    start : float, optional
        Initial value; uniform in the cone by default.

    Examples
    --------
    >>> h = random_walk(0, 0.1, 0.5)
    >>> bool(abs(h(10.0)) <= 0.1) and h(10.0) == h(10.0)
    True
    """
    return _RandomWalk(np.random.default_rng(rng), eps_v, sigma, step, start)


def bang_bang(rng, eps_v: float, mean_dwell: float) -> ErrorHistory:
    """Random switching between ``+eps_v`` and ``-eps_v``.

    Dwell times are exponential with mean ``mean_dwell``; the initial sign is
    random.

    Examples
    --------
    >>> h = bang_bang(1, 0.1, 0.3)
    >>> sorted(set(abs(float(h(t))) for t in np.linspace(0, 5, 50)))
    [0.1]
    """
    return _BangBang(np.random.default_rng(rng), eps_v, mean_dwell)


def standard_histories(eps_v: float, rng=None, n_random: int = 8) -> List[Tuple[str, Callable]]:
    """A standard family of adversarial and random error histories.

    Always contains the constants ``-eps_v``, ``0`` and ``+eps_v`` and
    switching between ``±eps_v`` (both phases) at periods 0.1, 0.5 and 2;
    then ``n_random`` random ones, alternating reflected random walks and
    bang-bang switching with random mean dwell times.

    Examples
    --------
    >>> names = [name for name, _ in standard_histories(0.1, 0, n_random=2)]
    >>> names[:3], len(names)
    (['const-', 'const0', 'const+'], 11)
    """
    rng = np.random.default_rng(rng)
    e = abs(float(eps_v))
    out: List[Tuple[str, Callable]] = [("const-", constant(-e)), ("const0", constant(0.0)), ("const+", constant(e))]
    for period in (0.1, 0.5, 2.0):
        out.append((f"switch+-{period:g}", switching([e, -e], period)))
        out.append((f"switch-+{period:g}", switching([-e, e], period)))
    for i in range(n_random):
        child = np.random.default_rng(rng.integers(2**63))
        if i % 2 == 0:
            sigma = e * float(rng.uniform(0.5, 4.0))
            out.append((f"random-walk-{i}", random_walk(child, e, sigma)))
        else:
            dwell = float(np.exp(rng.uniform(math.log(0.03), math.log(1.0))))
            out.append((f"bang-bang-{i}", bang_bang(child, e, dwell)))
    return out


class _HistoryEval:
    """Clipped, validated evaluation of any history, scalar or in bulk."""

    def __init__(self, history: Callable, eps_v: float):
        self.h = history
        self.eps = abs(float(eps_v))
        self.vec = getattr(history, "vectorized", None)
        cu = getattr(history, "constant_until", None)
        self.cu = cu if callable(cu) else None

    def _check(self, e):
        if not np.all(np.isfinite(e)):
            raise ValueError("error history returned a non-finite value")
        return np.clip(e, -self.eps, self.eps)

    def value(self, t: float) -> float:
        return float(self._check(float(self.h(float(t)))))

    def values(self, ts: np.ndarray) -> np.ndarray:
        if self.vec is None:
            try:
                arr = np.broadcast_to(np.asarray(self.h(ts), dtype=float), ts.shape)
                ok = arr[0] == float(self.h(float(ts[0])))
            except Exception:  # noqa: BLE001 - scalar-only callable
                ok = False
            self.vec = bool(ok)
            if ok:
                return self._check(np.array(arr))
        if self.vec:
            arr = np.broadcast_to(np.asarray(self.h(ts), dtype=float), ts.shape)
            return self._check(np.array(arr))
        return self._check(np.array([float(self.h(float(t))) for t in ts]))

    def constant_until(self, t: float) -> float:
        if self.cu is None:
            return t
        return float(self.cu(t))


# ---------------------------------------------------------------------------
# The contact world
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ContactInfo:
    """What happened in the last piece of a :meth:`DamperWorld.step`.

    Attributes
    ----------
    mode : str
        ``'free'``, ``'slide'``, ``'stick'`` or ``'escaped'``.
    surface : int or None
        The C-surface slid on or stuck to (for a corner, the wall pressed
        hardest), ``None`` in free flight.
    surfaces : tuple of int
        Every C-surface within the contact tolerance of the final position.
    vertex : (x, y) or None
        The vertex of F the robot is at, if any.
    """

    mode: str
    surface: Optional[int]
    surfaces: Tuple[int, ...] = ()
    vertex: Optional[Point] = None


class _Sector:
    """One free sector at a vertex: from ray ``cw`` counter-clockwise to ``ccw``."""

    __slots__ = (
        "cw_wall",
        "ccw_wall",
        "r_cw",
        "r_ccw",
        "n_cw",
        "n_ccw",
        "mu_cw",
        "mu_ccw",
        "phi_cw",
        "phi_ccw",
        "tau_cw",
        "tau_ccw",
        "beta",
        "start",
        "span",
        "whole",
        "single",
        "r_mid",
    )

    # Set by DamperWorld._sectors; the wall on each side, its ray away from
    # the vertex, inward normal, friction coefficient and friction angle.
    cw_wall: int
    ccw_wall: int
    r_cw: Tuple[float, float]
    r_ccw: Tuple[float, float]
    n_cw: Tuple[float, float]
    n_ccw: Tuple[float, float]
    mu_cw: float
    mu_ccw: float
    phi_cw: float
    phi_ccw: float
    #: Each wall's cone tilt seen from its ray (counter-clockwise positive
    #: toward the ray, so that a slide away from the vertex compares
    #: ``angle(-n, v0) - tau`` with φ).
    tau_cw: float
    tau_ccw: float
    #: Opening angle (2π for a lone wall end).
    beta: float
    #: The union of both friction cones: its first direction, angular span,
    #: and whether it covers every direction.
    start: Tuple[float, float]
    span: float
    whole: bool
    #: One wall ending here, no second side.
    single: bool
    r_mid: Tuple[float, float]


class _Vertex:
    __slots__ = ("point", "walls", "rays", "sectors")

    point: np.ndarray
    walls: Tuple[int, ...]
    #: ``(angle, direction, typ, wall)`` of every wall leaving the vertex, by angle.
    rays: list
    sectors: List[_Sector]


class _Loc:
    __slots__ = ("kind", "wall", "u", "vertex", "active")

    def __init__(self, kind, wall=-1, u=0.0, vertex=None, active=()):
        self.kind = kind
        self.wall = wall
        self.u = u
        self.vertex = vertex
        self.active = active


@dataclass
class _Integration:
    """State of one exact integration over an interval (:meth:`DamperWorld._advance`).

    Maintains: ``pieces`` are the linear pieces ``(t_offset, dur, x, y, vx,
    vy, surface)`` integrated so far, back to back from offset 0 to
    ``t_off``; ``p`` is the position at ``t_off``; ``tau`` is the time left
    (``t_off + tau`` is the interval's length, up to rounding); ``mode``,
    ``surface`` (-1: none) and ``vel`` are those of the latest piece.
    """

    p: np.ndarray
    tau: float
    t_off: float = 0.0
    vel: Tuple[float, float] = (0.0, 0.0)
    mode: int = _M_FREE
    surface: int = -1
    escaped: bool = False
    pieces: List[tuple] = field(default_factory=list)
    tau_prev: Optional[float] = None
    n_stalled: int = 0

    def piece(self, dur: float, vel, surface: int) -> None:
        """Append a piece of length ``dur`` from ``p`` at ``vel``; the caller moves ``p``."""
        self.pieces.append((self.t_off, dur, self.p[0], self.p[1], vel[0], vel[1], surface))
        self.t_off += dur
        self.tau -= dur

    def hold(self) -> None:
        """Stick at ``p`` (on ``surface``) for the rest of the interval."""
        self.mode, self.vel = _M_STICK, (0.0, 0.0)
        self.piece(self.tau, self.vel, self.surface)

    def stalled(self, limit: float) -> int:
        """Count one more event; return how many in a row advanced time by at most ``limit``."""
        if self.tau_prev is not None:
            self.n_stalled = self.n_stalled + 1 if self.tau_prev - self.tau <= limit else 0
        self.tau_prev = self.tau
        return self.n_stalled


def _rot(v, ang):
    c, s = math.cos(ang), math.sin(ang)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1])


def _tilt(vt, vn, tau: float):
    """Tangential and normal components in the frame of a normal turned by ``tau`` (counter-clockwise toward the tangent)."""
    c, s = math.cos(tau), math.sin(tau)
    return vt * c + vn * s, vn * c - vt * s


def _ccw_angle(a, b):
    """Counter-clockwise angle from direction ``a`` to ``b`` in ``[0, 2π)``."""
    ang = math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])
    return ang + _TWO_PI if ang < 0 else ang


class DamperWorld:
    """The generalized-damper dynamics of a point robot in a free space.

    Parameters
    ----------
    space : FreeSpace
        Free space; only ``surfaces`` and ``workspace`` are used.  Each
        surface's ``normal`` decides its free side.  The escape boundary is
        the workspace box minus the walls lying on it.
    contact_tol : float
        Contact distance (default :data:`CONTACT_TOL`).
    angle_tol : float
        Slack (radians) of the friction-cone and sector tests, within which
        the boundary case is taken (default :data:`ANGLE_TOL`).

    Examples
    --------
    >>> from finemotion.core.geometry import CSurface, FreeSpace
    >>> floor = CSurface((-5.0, 0.0), (5.0, 0.0), (0.0, 1.0), 0.25)
    >>> world = DamperWorld(FreeSpace(None, (-5.0, -1.0, 5.0, 5.0), [], (floor,)))
    >>> p, v, info = world.step((0.0, 0.0), (math.cos(-1.0), math.sin(-1.0)), 0.1)
    >>> info.mode, info.surface, round(float(v[0]), 6), float(v[1])
    ('slide', 0, 0.329935, 0.0)
    """

    def __init__(self, space: FreeSpace, *, contact_tol: float = CONTACT_TOL, angle_tol: float = ANGLE_TOL):
        if not contact_tol > 0:
            raise ValueError("contact_tol must be positive")
        if not angle_tol >= 0:
            raise ValueError("angle_tol must be non-negative")
        self.space = space
        self.contact_tol = float(contact_tol)
        self.angle_tol = float(angle_tol)
        xmin, ymin, xmax, ymax = (float(c) for c in space.workspace)
        if not (xmin < xmax and ymin < ymax):
            raise ValueError("workspace box is empty")
        self.box = (xmin, ymin, xmax, ymax)
        self._init_walls(space.surfaces)
        self._init_escape()
        self._init_vertices()
        self._margin = 2.0 * self.contact_tol
        self._end_margin = _END_MARGIN_FACTOR * self.contact_tol

    def with_contact(self, friction=None, tilt=None) -> "DamperWorld":
        """The same walls with other friction coefficients and friction-cone tilts.

        Parameters
        ----------
        friction : sequence of float, optional
            μ of each wall (in ``space.surfaces`` order); default unchanged.
        tilt : sequence of float, optional
            Radians each wall's friction cone is turned by, counter-clockwise
            (the contact normal's error; the wall itself stays where it is);
            default unchanged.

        Examples
        --------
        >>> from finemotion.core.geometry import CSurface, FreeSpace
        >>> floor = CSurface((-5.0, 0.0), (5.0, 0.0), (0.0, 1.0), 0.25)
        >>> world = DamperWorld(FreeSpace(None, (-5.0, -1.0, 5.0, 5.0), [], (floor,)))
        >>> # 0.17 rad off the normal: outside the cone of μ 0.1 (0.0997 rad), inside it turned by 0.1
        >>> v0 = (math.cos(-1.4), math.sin(-1.4))
        >>> [w.step((0.0, 0.0), v0, 0.1)[2].mode for w in (world.with_contact([0.1]), world.with_contact([0.1], [0.1]))]
        ['slide', 'stick']
        """
        w = copy.copy(self)
        if friction is not None:
            mu = np.array(friction, dtype=float).reshape(-1)
            if mu.shape != (self.m,) or not np.all(np.isfinite(mu)) or np.any(mu < 0):
                raise ValueError(f"friction must be {self.m} finite non-negative values")
            w.MU, w.PHI = mu, np.arctan(mu)
        if tilt is not None:
            tau = np.array(tilt, dtype=float).reshape(-1)
            if tau.shape != (self.m,) or not np.all(np.abs(tau) < 0.5 * math.pi):
                raise ValueError(f"tilt must be {self.m} values of magnitude below pi/2")
            w.TAU, w.tilted = tau, bool(np.any(tau))
        w.vertices = []
        for v in self.vertices:
            nv = _Vertex()
            nv.point, nv.walls, nv.rays = v.point, v.walls, v.rays
            nv.sectors = w._sectors(v.rays)
            w.vertices.append(nv)
        return w

    # -- preprocessing ----------------------------------------------------

    def _init_walls(self, surfaces) -> None:
        A, B, N, MU = [], [], [], []
        for i, s in enumerate(surfaces):
            a = (float(s.a[0]), float(s.a[1]))
            b = (float(s.b[0]), float(s.b[1]))
            dx, dy = b[0] - a[0], b[1] - a[1]
            length = math.hypot(dx, dy)
            if not length > 0 or not math.isfinite(length):
                raise ValueError(f"surface {i} is degenerate")
            left = (-dy / length, dx / length)
            if left[0] * s.normal[0] + left[1] * s.normal[1] < 0:
                a, b = b, a  # keep F on the left of a -> b
                left = (-left[0], -left[1])
            if not s.friction >= 0:
                raise ValueError(f"surface {i} has invalid friction")
            A.append(a)
            B.append(b)
            N.append(left)
            MU.append(float(s.friction))
        m = len(A)
        self.m = m
        self.A = np.array(A, dtype=float).reshape(m, 2)
        self.B = np.array(B, dtype=float).reshape(m, 2)
        D = self.B - self.A
        self.L = np.hypot(D[:, 0], D[:, 1])
        self.T = D / self.L[:, None] if m else D
        self.N = np.array(N, dtype=float).reshape(m, 2)
        self.MU = np.array(MU, dtype=float)
        self.PHI = np.arctan(self.MU)
        # Friction-cone tilt per wall (:meth:`with_contact`); all zero takes
        # the untilted code paths, bit for bit those of a nominal world.
        self.TAU = np.zeros(m)
        self.tilted = False
        self.cN = np.einsum("ij,ij->i", self.A, self.N)
        self.cT = np.einsum("ij,ij->i", self.A, self.T)

    def _init_escape(self) -> None:
        """Box sides (inward normals) minus the walls lying along them."""
        xmin, ymin, xmax, ymax = self.box
        tol = self.contact_tol
        sides = [  # start, unit direction, length, inward normal
            ((xmin, ymin), (1.0, 0.0), xmax - xmin, (0.0, 1.0)),
            ((xmax, ymin), (0.0, 1.0), ymax - ymin, (-1.0, 0.0)),
            ((xmax, ymax), (-1.0, 0.0), xmax - xmin, (0.0, -1.0)),
            ((xmin, ymax), (0.0, -1.0), ymax - ymin, (1.0, 0.0)),
        ]
        EA, EB, EN = [], [], []
        for o, d, length, n in sides:
            covered = []
            for i in range(self.m):
                ha = (self.A[i, 0] - o[0]) * n[0] + (self.A[i, 1] - o[1]) * n[1]
                hb = (self.B[i, 0] - o[0]) * n[0] + (self.B[i, 1] - o[1]) * n[1]
                if abs(ha) <= tol and abs(hb) <= tol:
                    ua = (self.A[i, 0] - o[0]) * d[0] + (self.A[i, 1] - o[1]) * d[1]
                    ub = (self.B[i, 0] - o[0]) * d[0] + (self.B[i, 1] - o[1]) * d[1]
                    covered.append((min(ua, ub), max(ua, ub)))
            covered.sort()
            pieces, cur = [], 0.0
            for lo, hi in covered:
                if lo > cur + tol:
                    pieces.append((cur, lo))
                cur = max(cur, hi)
            if cur < length - tol:
                pieces.append((cur, length))
            for lo, hi in pieces:
                EA.append((o[0] + lo * d[0], o[1] + lo * d[1]))
                EB.append((o[0] + hi * d[0], o[1] + hi * d[1]))
                EN.append(n)
        k = len(EA)
        self.ne = k
        self.EA = np.array(EA, dtype=float).reshape(k, 2)
        self.EB = np.array(EB, dtype=float).reshape(k, 2)
        D = self.EB - self.EA
        self.EL = np.hypot(D[:, 0], D[:, 1])
        self.ET = D / self.EL[:, None] if k else D
        self.EN = np.array(EN, dtype=float).reshape(k, 2)

    def _init_vertices(self) -> None:
        tol = self.contact_tol
        m = self.m
        ends = np.concatenate([self.A, self.B]) if m else np.zeros((0, 2))
        vid = -np.ones(2 * m, dtype=np.int64)
        points: List[Tuple[float, float]] = []
        for k in range(2 * m):
            if vid[k] >= 0:
                continue
            d = np.hypot(ends[:, 0] - ends[k, 0], ends[:, 1] - ends[k, 1])
            same = (d <= tol) & (vid < 0)
            vid[same] = len(points)
            points.append((float(ends[k, 0]), float(ends[k, 1])))
        self.end_vid = vid.reshape(2, m).T if m else np.zeros((0, 2), dtype=np.int64)
        self.vertices: List[_Vertex] = []
        for j, pt in enumerate(points):
            spokes: List[Tuple[Tuple[float, float], int, int]] = []  # (dir, typ, wall); typ +1: F on the CCW side
            for i in range(m):
                if self.end_vid[i, 0] == j:
                    spokes.append((tuple(self.T[i]), +1, i))
                elif self.end_vid[i, 1] == j:
                    spokes.append(((-self.T[i, 0], -self.T[i, 1]), -1, i))
                else:  # a wall passing through the vertex (T-junction)
                    w = (pt[0] - self.A[i, 0], pt[1] - self.A[i, 1])
                    u = w[0] * self.T[i, 0] + w[1] * self.T[i, 1]
                    h = w[0] * self.N[i, 0] + w[1] * self.N[i, 1]
                    if abs(h) <= tol and tol < u < self.L[i] - tol:
                        spokes.append((tuple(self.T[i]), +1, i))
                        spokes.append(((-self.T[i, 0], -self.T[i, 1]), -1, i))
            rays = [(math.atan2(d[1], d[0]), d, typ, i) for (d, typ, i) in spokes]  # (angle, dir, typ, wall)
            rays.sort(key=lambda r: r[0])
            v = _Vertex()
            v.point = np.array(pt)
            v.walls = tuple(sorted({r[3] for r in rays}))
            v.rays = rays
            v.sectors = self._sectors(rays)
            self.vertices.append(v)
        self.vpts = np.array([v.point for v in self.vertices], dtype=float).reshape(-1, 2)

    def _sectors(self, rays) -> List[_Sector]:
        out = []
        if len(rays) == 1:
            _, d, typ, i = rays[0]
            s = _Sector()
            s.single = True
            s.cw_wall = s.ccw_wall = i
            s.r_cw = s.r_ccw = d
            s.n_cw = s.n_ccw = tuple(self.N[i])
            s.mu_cw = s.mu_ccw = float(self.MU[i])
            s.phi_cw = s.phi_ccw = float(self.PHI[i])
            s.tau_cw = s.tau_ccw = typ * float(self.TAU[i])
            s.beta = _TWO_PI
            s.start, s.span, s.whole = (0.0, 0.0), 0.0, False
            s.r_mid = (-d[0], -d[1])
            out.append(s)
            return out
        r = len(rays)
        for k in range(r):
            a, b = rays[k], rays[(k + 1) % r]
            if not (a[2] == +1 and b[2] == -1):
                continue
            beta = _ccw_angle(a[1], b[1])
            if beta <= 0.0:
                continue
            s = _Sector()
            s.single = False
            s.cw_wall, s.ccw_wall = a[3], b[3]
            s.r_cw, s.r_ccw = a[1], b[1]
            s.n_cw, s.n_ccw = tuple(self.N[a[3]]), tuple(self.N[b[3]])
            s.mu_cw, s.mu_ccw = float(self.MU[a[3]]), float(self.MU[b[3]])
            s.phi_cw, s.phi_ccw = float(self.PHI[a[3]]), float(self.PHI[b[3]])
            tilt_cw, tilt_ccw = float(self.TAU[a[3]]), float(self.TAU[b[3]])
            s.tau_cw, s.tau_ccw = a[2] * tilt_cw, b[2] * tilt_ccw
            s.beta = beta
            # Cone spanned by both friction cones, angles relative to n_ccw
            # (n_cw lies pi - beta counter-clockwise of n_ccw).
            off = _ccw_angle(s.n_ccw, s.n_cw)
            if off > math.pi:
                off -= _TWO_PI
            # A tilt turns a wall's cone with its normal.
            angs = (
                tilt_ccw - s.phi_ccw,
                tilt_ccw + s.phi_ccw,
                off + tilt_cw - s.phi_cw,
                off + tilt_cw + s.phi_cw,
            )
            lo, hi = min(angs), max(angs)
            s.start = _rot(s.n_ccw, lo)
            s.span = hi - lo
            s.whole = s.span > math.pi + self.angle_tol
            s.r_mid = _rot(s.r_cw, 0.5 * beta)
            out.append(s)
        return out

    # -- location ---------------------------------------------------------

    def _escaped_at(self, x: float, y: float) -> bool:
        xmin, ymin, xmax, ymax = self.box
        tol = self.contact_tol
        if x < xmin - tol or x > xmax + tol or y < ymin - tol or y > ymax + tol:
            return True
        if not (x <= xmin + tol or x >= xmax - tol or y <= ymin + tol or y >= ymax - tol):
            return False
        if self.ne == 0:
            return False
        wx = x - self.EA[:, 0]
        wy = y - self.EA[:, 1]
        u = np.clip(wx * self.ET[:, 0] + wy * self.ET[:, 1], 0.0, self.EL)
        dx = wx - u * self.ET[:, 0]
        dy = wy - u * self.ET[:, 1]
        return bool(np.any(dx * dx + dy * dy <= tol * tol))

    def _locate(self, p) -> _Loc:
        x, y = float(p[0]), float(p[1])
        if self._escaped_at(x, y):
            return _Loc(_LOC_ESCAPED)
        if self.m == 0:
            return _Loc(_LOC_FREE)
        tol = self.contact_tol
        wx = x - self.A[:, 0]
        wy = y - self.A[:, 1]
        u = wx * self.T[:, 0] + wy * self.T[:, 1]
        uc = np.clip(u, 0.0, self.L)
        dx = wx - uc * self.T[:, 0]
        dy = wy - uc * self.T[:, 1]
        d2 = dx * dx + dy * dy
        act = np.flatnonzero(d2 <= tol * tol)
        if act.size == 0:
            return _Loc(_LOC_FREE)
        active = tuple(int(i) for i in act)
        # Vertex: within tol of it, or two active walls meeting there.
        best, best_d = None, math.inf
        for vj in set(self.end_vid[act].ravel().tolist()):
            vtx = self.vertices[vj]
            dv = math.hypot(x - vtx.point[0], y - vtx.point[1])
            if dv <= tol or sum(1 for i in active if i in vtx.walls) >= 2:
                if dv < best_d:
                    best, best_d = vj, dv
        if best is not None:
            return _Loc(_LOC_VERTEX, vertex=best, active=active)
        i = int(act[np.argmin(d2[act])])
        return _Loc(_LOC_EDGE, wall=i, u=float(u[i]), active=active)

    # -- local classification (vectorized over a batch of directions) ------

    def _edge_modes(self, i: int, V0: np.ndarray, s: float):
        n = self.N[i]
        t = self.T[i]
        vn = V0[:, 0] * n[0] + V0[:, 1] * n[1]
        vt = V0[:, 0] * t[0] + V0[:, 1] * t[1]
        if self.tilted and self.TAU[i]:
            return self._tilted_edge_modes(i, vn, vt, s)
        alpha = np.arctan2(np.abs(vt), -vn)
        stick = alpha <= self.PHI[i] + self.angle_tol
        mode = np.where(vn >= 0, _M_FREE, np.where(stick, _M_STICK, np.where(vt > 0, _M_SLIDE_A, _M_SLIDE_B)))
        speed = np.where(mode >= _M_SLIDE_A, s * np.maximum(np.abs(vt) - self.MU[i] * np.abs(vn), 0.0), 0.0)
        return mode, speed

    def _tilted_edge_modes(self, i: int, vn, vt, s: float):
        """:meth:`_edge_modes` with wall ``i``'s friction cone turned by ``TAU[i]``.

        The wall stays where it is (pressing into it or not is decided by the
        nominal normal); only stick or slide, and the slide's direction and
        speed, are decided in the frame of the tilted normal.
        """
        vt2, vn2 = _tilt(vt, vn, float(self.TAU[i]))
        stick = np.arctan2(np.abs(vt2), -vn2) <= self.PHI[i] + self.angle_tol
        mode = np.where(vn >= 0, _M_FREE, np.where(stick, _M_STICK, np.where(vt2 > 0, _M_SLIDE_A, _M_SLIDE_B)))
        slide = np.maximum(np.abs(vt2) - self.MU[i] * np.maximum(-vn2, 0.0), 0.0)
        return mode, np.where(mode >= _M_SLIDE_A, s * slide, 0.0)

    def _slide_ok(self, V0, r, n, mu, phi, tau: float = 0.0):
        """Can the robot slide along ray ``r`` (away from the vertex) on a wall (cone tilted by ``tau`` toward ``r``)?"""
        vn = V0[:, 0] * n[0] + V0[:, 1] * n[1]
        vr = V0[:, 0] * r[0] + V0[:, 1] * r[1]
        if tau:
            vr2, vn2 = _tilt(vr, vn, tau)
            ok = (vn < 0) & (vr2 > 0) & (np.arctan2(vr2, -vn2) > phi + self.angle_tol)
            return ok, np.maximum(vr2 - mu * np.maximum(-vn2, 0.0), 0.0), vn
        ok = (vn < 0) & (vr > 0) & (np.arctan2(vr, -vn) > phi + self.angle_tol)
        return ok, np.maximum(vr - mu * np.abs(vn), 0.0), vn

    def _sector_modes(self, sec: _Sector, V0: np.ndarray, s: float):
        """Mode, speed and contact wall for each direction in ``V0`` at a vertex."""
        if sec.single:
            n, r = sec.n_cw, sec.r_cw
            vn = V0[:, 0] * n[0] + V0[:, 1] * n[1]
            vr = V0[:, 0] * r[0] + V0[:, 1] * r[1]
            free = (vn >= 0) | (vr <= 0)
            ok, spd, _ = self._slide_ok(V0, r, n, sec.mu_cw, sec.phi_cw, sec.tau_cw)
            mode = np.where(free, _M_FREE, np.where(ok, _M_SLIDE_A, _M_STICK))
            speed = np.where(mode == _M_SLIDE_A, s * spd, 0.0)
            surf = np.where(free, -1, sec.cw_wall)
            return mode, speed, surf
        ok_a, spd_a, vn_a = self._slide_ok(V0, sec.r_cw, sec.n_cw, sec.mu_cw, sec.phi_cw, sec.tau_cw)
        ok_b, spd_b, vn_b = self._slide_ok(V0, sec.r_ccw, sec.n_ccw, sec.mu_ccw, sec.phi_ccw, sec.tau_ccw)
        concave = sec.beta <= math.pi + self.angle_tol
        if concave:
            free = (vn_a >= 0) & (vn_b >= 0)
            if sec.whole:
                cone = np.ones(len(V0), dtype=bool)
            else:
                st = sec.start
                wx, wy = -V0[:, 0], -V0[:, 1]
                ang = np.mod(np.arctan2(st[0] * wy - st[1] * wx, st[0] * wx + st[1] * wy), _TWO_PI)
                cone = (ang <= sec.span + self.angle_tol) | (ang >= _TWO_PI - self.angle_tol)
            ok_a &= ~cone
            ok_b &= ~cone
        else:
            free = (vn_a >= 0) | (vn_b >= 0)
        pick_a = ok_a & (~ok_b | (spd_a >= spd_b))
        pick_b = ok_b & ~pick_a
        mode = np.where(free, _M_FREE, np.where(pick_a, _M_SLIDE_A, np.where(pick_b, _M_SLIDE_B, _M_STICK)))
        speed = np.where(mode == _M_SLIDE_A, s * spd_a, np.where(mode == _M_SLIDE_B, s * spd_b, 0.0))
        # Stuck: report the wall pressed hardest.
        stick_wall = np.where(vn_a <= vn_b, sec.cw_wall, sec.ccw_wall)
        surf = np.where(
            mode == _M_SLIDE_A,
            sec.cw_wall,
            np.where(mode == _M_SLIDE_B, sec.ccw_wall, np.where(mode == _M_STICK, stick_wall, -1)),
        )
        return mode, speed, surf

    def _pick_sector(self, vtx: _Vertex, v0) -> Optional[_Sector]:
        if not vtx.sectors:
            return None
        if len(vtx.sectors) == 1:
            return vtx.sectors[0]
        w = (-v0[0], -v0[1])
        best, best_a = None, math.inf
        for sec in vtx.sectors:
            a = _ccw_angle(sec.r_cw, w)
            if a <= sec.beta:
                return sec
            gap = min(a - sec.beta, _TWO_PI - a)
            if gap < best_a:
                best, best_a = sec, gap
        return best

    # -- exact integration --------------------------------------------------

    def _raycast(self, p, d, ignore):
        """First hit of segment ``p -> p + d``: (lambda, is_escape, index) or None."""
        tol = self.contact_tol
        dlen = math.hypot(d[0], d[1])
        if dlen == 0.0:
            return None
        best = (math.inf, False, -1)
        if self.m:
            dn = self.N[:, 0] * d[0] + self.N[:, 1] * d[1]
            h = self.N[:, 0] * p[0] + self.N[:, 1] * p[1] - self.cN
            cand = (dn < 0) & (h >= -tol) & (h <= -dn + tol)
            if ignore:
                cand[list(ignore)] = False
            idx = np.flatnonzero(cand)
            if idx.size:
                lam = np.maximum(h[idx], 0.0) / -dn[idx]
                lam = np.minimum(lam, 1.0)
                qx = p[0] + lam * d[0]
                qy = p[1] + lam * d[1]
                u = qx * self.T[idx, 0] + qy * self.T[idx, 1] - self.cT[idx]
                hit = (u >= -tol) & (u <= self.L[idx] + tol)
                if hit.any():
                    k = int(np.argmin(np.where(hit, lam, np.inf)))
                    best = (float(lam[k]), False, int(idx[k]))
        if self.ne:
            dn = self.EN[:, 0] * d[0] + self.EN[:, 1] * d[1]
            h = (p[0] - self.EA[:, 0]) * self.EN[:, 0] + (p[1] - self.EA[:, 1]) * self.EN[:, 1]
            cand = (dn < 0) & (h <= -dn + tol)
            idx = np.flatnonzero(cand)
            if idx.size:
                lam = np.minimum(np.maximum(h[idx], 0.0) / -dn[idx], 1.0)
                qx = p[0] + lam * d[0] - self.EA[idx, 0]
                qy = p[1] + lam * d[1] - self.EA[idx, 1]
                u = qx * self.ET[idx, 0] + qy * self.ET[idx, 1]
                hit = (u >= -tol) & (u <= self.EL[idx] + tol)
                if hit.any():
                    k = int(np.argmin(np.where(hit, lam, np.inf)))
                    if float(lam[k]) <= best[0] + tol / dlen:
                        best = (float(lam[k]), True, int(idx[k]))
        return None if best[2] < 0 else best

    def _snap_to_wall(self, q, i):
        u = (q[0] - self.A[i, 0]) * self.T[i, 0] + (q[1] - self.A[i, 1]) * self.T[i, 1]
        u = min(max(u, 0.0), float(self.L[i]))
        return np.array([self.A[i, 0] + u * self.T[i, 0], self.A[i, 1] + u * self.T[i, 1]])

    def _advance(self, p, v0, duration: float, s: float, *, stall_tol: float = STALL_REL):
        """Integrate exactly for ``duration`` under constant unit ``v0``.

        Each pass of the loop is one contact event: locate the robot, choose
        its local motion there (:meth:`_local_motion`), then fly
        (:meth:`_fly`), stick or slide (:meth:`_slide`) until the next event
        or the end of the interval.  ``stall_tol`` (relative to
        ``duration``) is the time an event may consume and still count as
        consuming none.

        Returns ``(p, velocity, info, pieces, escaped)`` where ``pieces`` is a
        list of ``(t_offset, dur, x, y, vx, vy, surface)`` linear pieces.
        """
        st = _Integration(np.array(p, dtype=float), float(duration))
        v0 = (float(v0[0]), float(v0[1]))
        V0 = np.array([v0])
        loc = None
        while True:
            loc = self._locate(st.p)
            if loc.kind == _LOC_ESCAPED:
                st.escaped = True
                break
            if st.tau <= 0.0:
                break
            if st.stalled(stall_tol * duration) > MAX_STALLED_EVENTS:
                # Events that consume no time (a numerically degenerate
                # spot): hold the robot for the rest of the interval.
                st.hold()
                continue
            ignore, slide = self._local_motion(st, loc, v0, V0, s)
            if st.mode == _M_FREE:
                self._fly(st, v0, s, ignore)
                if st.escaped:
                    break
            elif st.mode == _M_STICK or slide is None or slide[3] <= 0.0:
                st.hold()
            else:
                self._slide(st, *slide)
        return st.p, np.array(st.vel), self._contact_info(st, loc), st.pieces, st.escaped

    def _local_motion(self, st: "_Integration", loc: _Loc, v0, V0, s: float):
        """Snap ``st.p`` onto the contact at ``loc`` and choose the motion there.

        Sets ``st.mode`` (free, stick or slide) and, where the contact
        decides it, ``st.surface``.  Returns ``(ignore, slide)``: the walls
        free flight leaves from (not hit again at once), and for a slide
        ``(wall, u0, sigma, speed)`` (arc length on the wall, ``±1`` along
        its tangent, speed), else None.
        """
        if loc.kind == _LOC_FREE:
            st.mode = _M_FREE
            return (), None
        if loc.kind == _LOC_EDGE:
            return self._edge_motion(st, loc, V0, s)
        return self._vertex_motion(st, loc, v0, V0, s)

    def _edge_motion(self, st: "_Integration", loc: _Loc, V0, s: float):
        """:meth:`_local_motion` on the interior of one wall."""
        i = loc.wall
        st.p = self._snap_to_wall(st.p, i)
        m, c = self._edge_modes(i, V0, s)
        st.mode = int(m[0])
        if st.mode == _M_FREE:
            return (i,), None
        if st.mode == _M_STICK:
            st.surface = i
            return (), None
        sigma = 1.0 if st.mode == _M_SLIDE_A else -1.0
        u0 = min(max(loc.u, 0.0), float(self.L[i]))
        return (), (i, u0, sigma, float(c[0]))

    def _vertex_motion(self, st: "_Integration", loc: _Loc, v0, V0, s: float):
        """:meth:`_local_motion` at a vertex (the sector holding ``-v0``)."""
        vtx = self.vertices[loc.vertex]
        st.p = vtx.point.copy()
        sec = self._pick_sector(vtx, v0)
        if sec is None:
            st.mode, st.surface = _M_STICK, vtx.walls[0]
            return (), None
        m, c, sf = self._sector_modes(sec, V0, s)
        st.mode, st.surface = int(m[0]), int(sf[0])
        if st.mode == _M_FREE:
            return vtx.walls, None
        if st.mode not in (_M_SLIDE_A, _M_SLIDE_B):
            return (), None
        j = st.surface
        r = sec.r_cw if st.mode == _M_SLIDE_A else sec.r_ccw
        sigma = 1.0 if r[0] * self.T[j, 0] + r[1] * self.T[j, 1] > 0 else -1.0
        u0 = (st.p[0] - self.A[j, 0]) * self.T[j, 0] + (st.p[1] - self.A[j, 1]) * self.T[j, 1]
        u0 = min(max(u0, 0.0), float(self.L[j]))
        return (), (j, u0, sigma, float(c[0]))

    def _fly(self, st: "_Integration", v0, s: float, ignore) -> None:
        """Free flight at ``s * v0`` to the first wall or box side hit, or for the rest of ``st.tau``.

        A wall hit leaves ``st.p`` snapped onto it; reaching the escape
        boundary sets ``st.escaped``.
        """
        st.surface = -1
        vel = (s * v0[0], s * v0[1])
        st.vel = vel
        d = (vel[0] * st.tau, vel[1] * st.tau)
        hit = self._raycast(st.p, d, ignore)
        if hit is None:
            st.piece(st.tau, vel, -1)
            st.p = np.array([st.p[0] + d[0], st.p[1] + d[1]])
            return
        lam, is_esc, k = hit
        q = np.array([st.p[0] + lam * d[0], st.p[1] + lam * d[1]])
        st.piece(lam * st.tau, vel, -1)
        if is_esc:
            st.p = q
            st.escaped = True
            return
        st.p = self._snap_to_wall(q, k)

    def _slide(self, st: "_Integration", j: int, u0: float, sigma: float, c: float) -> None:
        """Slide on wall ``j`` from arc length ``u0`` at speed ``c`` toward ``sigma * t``.

        Runs for the rest of ``st.tau`` or, if the wall ends first, to the
        vertex at its end.
        """
        st.surface = j
        st.mode = _M_SLIDE_A
        tx, ty = float(self.T[j, 0]), float(self.T[j, 1])
        vel = (sigma * c * tx, sigma * c * ty)
        st.vel = vel
        dist = (float(self.L[j]) - u0) if sigma > 0 else u0
        if c * st.tau < dist:
            u1 = u0 + sigma * c * st.tau
            st.piece(st.tau, vel, j)
            st.p = np.array([self.A[j, 0] + u1 * tx, self.A[j, 1] + u1 * ty])
            return
        st.piece(dist / c, vel, j)
        end = 1 if sigma > 0 else 0
        st.p = self.vertices[int(self.end_vid[j, end])].point.copy()

    def _contact_info(self, st: "_Integration", loc: Optional[_Loc]) -> ContactInfo:
        """The :class:`ContactInfo` of an integration that ended at ``loc``."""
        if st.escaped:
            return ContactInfo("escaped", None, (), None)
        vertex = None
        if loc is not None and loc.kind == _LOC_VERTEX:
            pt = self.vertices[loc.vertex].point
            vertex = (float(pt[0]), float(pt[1]))
        active = loc.active if loc is not None else ()
        return ContactInfo(_MODE_NAMES[st.mode], None if st.surface < 0 else st.surface, tuple(active), vertex)

    def step(self, p, v0, dt: float, speed: float = 1.0):
        """Integrate one step of length ``dt`` under a constant nominal velocity.

        Parameters
        ----------
        p : (x, y)
            Current position (in F).
        v0 : (x, y)
            Direction of the nominal velocity (normalized here); the nominal
            velocity is ``speed * v0 / |v0|``.
        dt : float
            Step length (time).
        speed : float
            Nominal speed.

        Returns
        -------
        p_new : ndarray, shape (2,)
        velocity : ndarray, shape (2,)
            The velocity at the end of the step.
        contact_info : ContactInfo

        Examples
        --------
        >>> from finemotion.core.geometry import CSurface, FreeSpace
        >>> floor = CSurface((-5.0, 0.0), (5.0, 0.0), (0.0, 1.0), 0.25)
        >>> world = DamperWorld(FreeSpace(None, (-5.0, -1.0, 5.0, 5.0), [], (floor,)))
        >>> p, v, info = world.step((1.0, 0.5), (0.0, -1.0), 1.0)
        >>> p.tolist(), v.tolist(), info.mode
        ([1.0, 0.0], [0.0, 0.0], 'stick')
        """
        nv = math.hypot(float(v0[0]), float(v0[1]))
        if not nv > 0 or not math.isfinite(nv):
            raise ValueError("v0 must be a finite non-zero vector")
        if dt < 0 or speed < 0:
            raise ValueError("dt and speed must be non-negative")
        u = (float(v0[0]) / nv, float(v0[1]) / nv)
        p_new, vel, info, _, _ = self._advance(p, u, dt, float(speed))
        return p_new, vel, info

    # -- bulk evaluation of runs of steps in one contact state ---------------

    def _free_chunk(self, p, V0, dt, s):
        """Steps of free flight before the first step that may touch anything.

        Returns ``(n_ok, P)`` with ``P[k]`` the position after ``k`` steps.
        """
        D = V0 * (s * dt)
        P = np.empty((len(V0) + 1, 2))
        P[0] = p
        np.cumsum(D, axis=0, out=P[1:])
        P[1:] += p
        Ps, Pe = P[:-1], P[1:]
        mg = self._margin
        xmin, ymin, xmax, ymax = self.box
        bad = (Pe[:, 0] <= xmin + mg) | (Pe[:, 0] >= xmax - mg) | (Pe[:, 1] <= ymin + mg) | (Pe[:, 1] >= ymax - mg)
        if self.m:
            hs = Ps[:, :1] * self.N[:, 0] + Ps[:, 1:] * self.N[:, 1] - self.cN
            dn = D[:, :1] * self.N[:, 0] + D[:, 1:] * self.N[:, 1]
            cand = (dn < 0) & (hs + dn <= mg) & (hs >= -mg)
            ki, mi = np.nonzero(cand)
            if ki.size:
                lam1 = np.clip((hs[ki, mi] - mg) / -dn[ki, mi], 0.0, 1.0)
                us = Ps[ki, 0] * self.T[mi, 0] + Ps[ki, 1] * self.T[mi, 1] - self.cT[mi]
                du = D[ki, 0] * self.T[mi, 0] + D[ki, 1] * self.T[mi, 1]
                u1 = us + lam1 * du
                u2 = us + du
                hit = (np.maximum(u1, u2) >= -mg) & (np.minimum(u1, u2) <= self.L[mi] + mg)
                bad[ki[hit]] = True
        n_ok = int(np.argmax(bad)) if bad.any() else len(V0)
        return n_ok, P

    def _edge_chunk(self, i, u0, V0, dt, s):
        """Steps sliding/sticking on wall ``i`` before leaving it or nearing an end."""
        mode, speed = self._edge_modes(i, V0, s)
        du = np.where(mode == _M_SLIDE_A, speed, np.where(mode == _M_SLIDE_B, -speed, 0.0)) * dt
        U = u0 + np.cumsum(du)
        em = self._end_margin
        bad = (mode == _M_FREE) | (U < em) | (U > self.L[i] - em)
        n_ok = int(np.argmax(bad)) if bad.any() else len(V0)
        Uall = np.concatenate([[u0], U])
        P = self.A[i] + Uall[:, None] * self.T[i]
        vel = (du / dt)[:, None] * self.T[i] if dt > 0 else np.zeros((len(V0), 2))
        return n_ok, P, vel

    def _vertex_chunk(self, vtx, sec, V0, s):
        """Steps stuck at a vertex before the first that is not sticking."""
        mode, _, surf = self._sector_modes(sec, V0, s)
        bad = mode != _M_STICK
        n_ok = int(np.argmax(bad)) if bad.any() else len(V0)
        return n_ok, surf


_WORLD_CACHE: dict = {}


def _world_for(space) -> DamperWorld:
    if isinstance(space, DamperWorld):
        return space
    key = id(space)
    hit = _WORLD_CACHE.get(key)
    if hit is not None:
        ref, surfaces, workspace, world = hit
        if ref() is space and space.surfaces is surfaces and tuple(space.workspace) == workspace:
            return world
    world = DamperWorld(space)
    if len(_WORLD_CACHE) >= 16:
        _WORLD_CACHE.clear()
    try:
        _WORLD_CACHE[key] = (weakref.ref(space), space.surfaces, tuple(space.workspace), world)
    except TypeError:
        pass
    return world


# ---------------------------------------------------------------------------
# Motions
# ---------------------------------------------------------------------------


@dataclass
class MotionOutcome:
    """Result of one simulated motion.

    Attributes
    ----------
    status : str
        ``'stopped'`` (the stop rule or ``stop_when`` fired), ``'escaped'``
        (reached the workspace boundary) or ``'timeout'``.
    position : (x, y)
        Final position.
    time : float
        Time at which the motion ended.
    path : list of (x, y)
        Positions along the motion: every contact event plus one point per
        :data:`PATH_STRIDE` steps, and the final position.
    stuck_surface : int or None
        The C-surface the robot rests (or creeps) on when it stopped; for a
        corner the wall pressed hardest; ``None`` in free space.
    """

    status: str
    position: Point
    time: float
    path: List[Point] = field(default_factory=list)
    stuck_surface: Optional[int] = None


class _StopDetector:
    """The executor's rule, in continuous time over linear pieces.

    ``tol`` (time units) is the slack on the settle time: pieces that add
    up to it only up to rounding still fire the rule.
    """

    def __init__(self, threshold: float, settle: float, *, tol: float = SETTLE_TOL):
        self.thr = threshold
        self.settle = settle
        self.tol = tol
        self.since: Optional[float] = None

    def feed(self, t0: np.ndarray, dur: np.ndarray, spd: np.ndarray):
        """Return ``(index, t_stop)`` of the first piece where it fires, or None."""
        below = spd < self.thr
        n = len(t0)
        idx = np.arange(n)
        last_not = np.maximum.accumulate(np.where(~below, idx, -1))
        rs_idx = last_not + 1
        first_start = self.since if self.since is not None else (t0[0] if n else 0.0)
        rs = np.where(rs_idx == 0, first_start, t0[np.minimum(rs_idx, n - 1)])
        fire = below & (t0 + dur - rs >= self.settle - self.tol)
        if fire.any():
            k = int(np.argmax(fire))
            return k, float(max(rs[k] + self.settle, t0[k]))
        if n:
            self.since = float(rs[-1]) if below[-1] else None
        return None


def _default_max_time(space, speed: float) -> float:
    xmin, ymin, xmax, ymax = space.workspace if not isinstance(space, DamperWorld) else space.box
    return MAX_TIME_DIAGONALS * math.hypot(xmax - xmin, ymax - ymin) / speed


def _start_point(world: DamperWorld, start, *, tol: float = START_TOL) -> np.ndarray:
    """``start`` as an array, checked to be finite and within ``tol`` (frame units) of F."""
    p = np.array([float(start[0]), float(start[1])])
    if not np.all(np.isfinite(p)):
        raise ValueError("start must be finite")
    region = getattr(world.space, "region", None)
    if region is not None:
        if shapely.distance(region, shapely.points(p[0], p[1])) > tol:
            raise ValueError(f"start {tuple(p)} is not in free space")
    return p


@dataclass
class _Motion:
    """One simulated motion between integration steps (:func:`simulate_motion`).

    Maintains: ``p`` is the robot's position at time ``k * dt`` and
    ``0 <= k <= max_steps``; ``path`` starts at the start position and ends
    with the latest recorded point; ``det`` has been fed every piece of
    ``[0, k * dt)``; ``_CHUNK_MIN <= chunk <= _CHUNK_MAX`` is the number of
    steps the next bulk evaluation tries.  Every step method either advances
    ``k`` (and ``p``) or returns the motion's :class:`MotionOutcome`.
    """

    world: DamperWorld
    hist: _HistoryEval
    theta: float
    speed: float
    dt: float
    max_steps: int
    det: _StopDetector
    stop_when: Optional[Callable]
    p: np.ndarray
    path: List[Point]
    k: int = 0
    chunk: int = _CHUNK_MIN

    def finish(self, status: str, pos, t: float, surf) -> MotionOutcome:
        """The outcome ending at ``pos`` at time ``t`` (``surf`` < 0 or None: no surface)."""
        pos = (float(pos[0]), float(pos[1]))
        if self.path[-1] != pos:
            self.path.append(pos)
        return MotionOutcome(status, pos, float(t), self.path, None if surf is None or surf < 0 else int(surf))

    def run(self, vectorize: bool) -> MotionOutcome:
        """Integrate until the motion stops, escapes or times out.

        Where the history is constant over at least :data:`_BIG_STEP_MIN`
        steps they are integrated as one exact step; otherwise runs of steps
        in one contact state are evaluated in bulk; the step where the state
        changes is integrated exactly.  A start on the escape boundary has
        escaped at time 0.
        """
        if self.k == 0 and self.world._locate(self.p).kind == _LOC_ESCAPED:
            return self.finish("escaped", self.p, 0.0, None)
        while self.k < self.max_steps:
            if vectorize and self.stop_when is None:
                n = self.constant_steps()
                if n >= _BIG_STEP_MIN:
                    out = self.exact_step(n)
                    if out is not None:
                        return out
                    continue
            if vectorize:
                out, whole = self.bulk_chunk()
                if out is not None:
                    return out
                if whole:
                    continue
                if self.k >= self.max_steps:
                    break
            out = self.exact_step(1)
            if out is not None:
                return out
        return self.finish("timeout", self.p, self.max_steps * self.dt, None)

    def constant_steps(self, *, tol: float = STEP_ROUNDING) -> int:
        """How many of the remaining steps the history is constant over, from step ``k``.

        ``tol`` (steps) absorbs the rounding of a constant interval that
        ends on a step.
        """
        t = self.k * self.dt
        horizon = self.hist.constant_until(t)
        n = int(math.floor((horizon - t) / self.dt + tol)) if math.isfinite(horizon) else self.max_steps
        return min(n, self.max_steps - self.k)

    def exact_step(self, n_steps: int) -> Optional[MotionOutcome]:
        """Integrate ``n_steps`` steps exactly under the error sampled at step ``k``."""
        t = self.k * self.dt
        e = self.hist.value(t)
        v0 = (math.cos(self.theta + e), math.sin(self.theta + e))
        p_new, vel, info, pieces, escaped = self.world._advance(self.p, v0, n_steps * self.dt, self.speed)
        out = self.record_pieces(pieces, t) if pieces else None
        if out is not None:
            return out
        self.k += n_steps
        self.p = p_new
        if escaped:
            t_end = t + (pieces[-1][0] + pieces[-1][1] if pieces else 0.0)
            return self.finish("escaped", self.p, t_end, None)
        if self.stop_when is not None and self.stop_when(self.k * self.dt, (self.p[0], self.p[1]), (vel[0], vel[1])):
            return self.finish("stopped", self.p, self.k * self.dt, info.surface)
        return None

    def record_pieces(self, pieces, t_base: float) -> Optional[MotionOutcome]:
        """Add the pieces of an exact step starting at ``t_base`` to the path and the stop rule.

        Returns the outcome if the stop rule fires within them.
        """
        arr = np.array(pieces, dtype=float).reshape(-1, 7)
        arr[:, 0] += t_base
        spd = np.hypot(arr[:, 4], arr[:, 5])
        fired = self.det.feed(arr[:, 0], arr[:, 1], spd)
        for pc in arr:
            pt = (float(pc[2]), float(pc[3]))
            if self.path[-1] != pt:
                self.path.append(pt)
        if fired is None:
            return None
        j, ts = fired
        pc = arr[j]
        pos = (pc[2] + pc[4] * (ts - pc[0]), pc[3] + pc[5] * (ts - pc[0]))
        return self.finish("stopped", pos, ts, int(pc[6]))

    def bulk_chunk(self) -> Tuple[Optional[MotionOutcome], bool]:
        """Evaluate up to ``chunk`` steps in bulk from the current contact state.

        Returns ``(outcome or None, whether every step tried was taken)``;
        ``chunk`` doubles after a whole chunk and halves otherwise.
        """
        K = min(self.chunk, self.max_steps - self.k)
        ts = (self.k + np.arange(K)) * self.dt
        E = self.hist.values(ts)
        V0 = np.column_stack([np.cos(self.theta + E), np.sin(self.theta + E)])
        n_ok, out = self.bulk_in_state(V0)
        if out is not None:
            return out, False
        if n_ok == K:
            self.chunk = min(2 * self.chunk, _CHUNK_MAX)
            return None, True
        self.chunk = max(_CHUNK_MIN, self.chunk // 2)
        return None, False

    def bulk_in_state(self, V0: np.ndarray) -> Tuple[int, Optional[MotionOutcome]]:
        """Take the leading steps of ``V0`` that keep the current contact state.

        Free flight, one wall's interior, or a vertex with one sector where
        the robot sticks; elsewhere (and at the first step that would change
        the state) none.  Returns ``(steps taken, outcome or None)``.
        """
        world, p, dt, s = self.world, self.p, self.dt, self.speed
        loc = world._locate(p)
        if loc.kind == _LOC_FREE:
            n_ok, P = world._free_chunk(p, V0, dt, s)
            if n_ok:
                return n_ok, self.accept_batch(n_ok, P, V0 * s, np.full(n_ok, -1))
            return 0, None
        if loc.kind == _LOC_EDGE and len(loc.active) == 1:
            n_ok, P, vel = world._edge_chunk(loc.wall, loc.u, V0, dt, s)
            if n_ok:
                return n_ok, self.accept_batch(n_ok, P, vel, np.full(n_ok, loc.wall))
            return 0, None
        if loc.kind == _LOC_VERTEX:
            vtx = world.vertices[loc.vertex]
            if len(vtx.sectors) == 1:
                n_ok, surf = world._vertex_chunk(vtx, vtx.sectors[0], V0, s)
                if n_ok:
                    P = np.repeat(vtx.point[None, :], n_ok + 1, axis=0)
                    return n_ok, self.accept_batch(n_ok, P, np.zeros((n_ok, 2)), surf)
        return 0, None

    def accept_batch(self, n_ok: int, P, vel, surf) -> Optional[MotionOutcome]:
        """Accept ``n_ok`` bulk steps (positions ``P``, velocities ``vel``, surfaces ``surf``).

        Stops at the first step where the stop rule or ``stop_when`` fires,
        whichever comes first.
        """
        k, dt = self.k, self.dt
        t0 = (k + np.arange(n_ok)) * dt
        spd = np.hypot(vel[:n_ok, 0], vel[:n_ok, 1])
        fired = self.det.feed(t0, np.full(n_ok, dt), spd)
        limit = n_ok if fired is None else fired[0] + 1
        pred = None
        if self.stop_when is not None:
            for j in range(limit):
                if self.stop_when((k + j + 1) * dt, (P[j + 1, 0], P[j + 1, 1]), (vel[j, 0], vel[j, 1])):
                    pred = j
                    break
        if pred is not None and (fired is None or pred < fired[0] or (k + pred + 1) * dt <= fired[1]):
            self._record_stride(P, pred + 1)
            return self.finish("stopped", P[pred + 1], (k + pred + 1) * dt, surf[pred])
        if fired is not None:
            j, ts = fired
            self._record_stride(P, j + 1)
            return self.finish("stopped", P[j] + vel[j] * (ts - t0[j]), ts, surf[j])
        self._record_stride(P, n_ok)
        self.p = P[n_ok].copy()
        self.k += n_ok
        return None

    def _record_stride(self, P, stop: int) -> None:
        """Record every :data:`PATH_STRIDE`-th of the positions ``P[1:stop]``."""
        self.path.extend((float(x), float(y)) for x, y in P[PATH_STRIDE:stop:PATH_STRIDE])


def simulate_motion(
    space,
    start,
    theta: float,
    eps_v: float,
    history: Callable,
    *,
    speed: float = 1.0,
    dt: float = 0.01,
    stop_speed_fraction: float = DEFAULT_STOP_SPEED_FRACTION,
    settle_time: float = DEFAULT_SETTLE_TIME,
    max_time: Optional[float] = None,
    stop_when: Optional[Callable] = None,
    vectorize: bool = True,
) -> MotionOutcome:
    """Simulate one guarded compliant motion from rest at ``start``.

    Parameters
    ----------
    space : FreeSpace or DamperWorld
        The free space (pass a :class:`DamperWorld` to reuse preprocessing).
    start : (x, y)
        Start position, in F.
    theta : float
        Commanded direction (radians).
    eps_v : float
        Control-error half-angle; history values are clipped to ``±eps_v``.
    history : callable
        Error history ``t -> e`` (radians), e.g. from :func:`standard_histories`.
    speed : float
        Nominal speed.
    dt : float
        Integration step: the error is sampled at multiples of ``dt``.
    stop_speed_fraction, settle_time : float
        The stop rule: speed below ``stop_speed_fraction * speed`` for
        ``settle_time``.
    max_time : float, optional
        Timeout; default :data:`MAX_TIME_DIAGONALS` workspace diagonals / speed,
        plus twice the settle time.
    stop_when : callable, optional
        ``stop_when(t, p, v) -> bool`` evaluated at the end of every step;
        True ends the motion with status ``'stopped'``.
    vectorize : bool
        Evaluate runs of steps in bulk (default).  False integrates step by
        step; results agree up to rounding.

    Returns
    -------
    MotionOutcome

    Examples
    --------
    >>> from finemotion.core.geometry import CSurface, FreeSpace
    >>> floor = CSurface((-5.0, 0.0), (5.0, 0.0), (0.0, 1.0), 0.25)
    >>> space = FreeSpace(None, (-5.0, -1.0, 5.0, 5.0), [], (floor,))
    >>> out = simulate_motion(space, (0.0, 1.0), math.pi / 2, 0.1, constant(0.0))
    >>> out.status, [round(c, 9) for c in out.position], round(out.time, 9)
    ('escaped', [0.0, 5.0], 4.0)
    """
    world = _world_for(space)
    if not (dt > 0 and speed > 0 and settle_time >= 0):
        raise ValueError("dt and speed must be positive, settle_time non-negative")
    if max_time is None:
        # The stop rule needs settle_time after the part comes to rest, however
        # fast it got there (a fast robot on a small part is not a timeout).
        max_time = _default_max_time(world, speed) + 2 * settle_time
    p = _start_point(world, start)
    motion = _Motion(
        world=world,
        hist=_HistoryEval(history, eps_v),
        theta=float(theta),
        speed=speed,
        dt=dt,
        max_steps=max(0, int(math.ceil(max_time / dt - STEP_ROUNDING))),
        det=_StopDetector(stop_speed_fraction * speed, settle_time),
        stop_when=stop_when,
        p=p,
        path=[(p[0], p[1])],
    )
    return motion.run(vectorize)


def in_goal(outcome: MotionOutcome, goal_polygon, tol: float = IN_GOAL_TOL) -> bool:
    """Did the motion stop within ``tol`` of the goal?

    Parameters
    ----------
    outcome : MotionOutcome
    goal_polygon : shapely geometry or sequence of (x, y)
    tol : float
        Distance (frame units) from the goal within which a stop counts as
        in it; default :data:`IN_GOAL_TOL`.

    Examples
    --------
    >>> out = MotionOutcome("stopped", (0.5, 0.0), 1.0)
    >>> in_goal(out, [(0, 0), (1, 0), (1, 1), (0, 1)]), in_goal(out, [(2, 2), (3, 2), (3, 3)])
    (True, False)
    """
    if outcome.status != "stopped":
        return False
    geom = goal_polygon
    if not isinstance(geom, shapely.Geometry):
        geom = _ShPolygon([(float(x), float(y)) for x, y in goal_polygon])
    return bool(geom.distance(_ShPoint(outcome.position)) <= tol)
