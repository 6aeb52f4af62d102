"""Robot-side executor of a finemotion strategy (needs neither Z3 nor gRPC).

The executor runs LMT's recursive strategy unrolled into levels (DESIGN §1):
at level l it knows it is in subgoal R^l, reads the observed position c*,
finds the policy region containing c*, commands that region's direction and
watches the termination predicate; when it fires the robot is in R^(l-1).

Stop detection (the STICK predicate): the motion has ended when the observed
speed stays below ``speed_threshold × nominal_speed`` for ``settle_time``
seconds.  Both numbers come from the strategy (the planner proved the
strategy for exactly that rule; defaults 0.05 and 0.2 s); the planner counts
every place where the slowest cone-consistent slide can fall below the
threshold as a place where the motion may end.

Example
-------
>>> strategy = {"levels": [{"level": 1, "policy": [
...     {"observation": [{"exterior": {"points": [
...         {"x": -1, "y": -1}, {"x": 1, "y": -1}, {"x": 1, "y": 1}, {"x": -1, "y": 1}]}}],
...      "direction": -1.5707963267948966,
...      "predicate": {"kind": "PREDICATE_KIND_STICK", "speedThreshold": 0.05, "settleTime": 0.2}}]}]}
>>> ex = Executor(strategy)
>>> dx, dy = ex.start((0.0, 0.5))
>>> round(dx, 9), round(dy, 9)
(0.0, -1.0)
>>> ex.step((0.0, 0.2), (0.0, -1.0), 0.1).kind
'continue'
>>> [ex.step((0.0, 0.0), (0.0, 0.0), 0.1).kind for _ in range(2)]
['continue', 'done']
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

Vec = Tuple[float, float]

DEFAULT_SPEED_THRESHOLD = 0.05
DEFAULT_SETTLE_TIME = 0.2


@dataclass(frozen=True)
class Decision:
    """What the robot should do now.

    ``kind`` is ``"continue"`` (keep the current command), ``"command"``
    (start a new motion along ``direction``, a unit (dx, dy)), ``"done"``
    (the goal is reached) or ``"fault"`` (an observation no level accounts
    for: the strategy's assumptions were violated; stop the robot).
    """

    kind: str
    direction: Optional[Vec] = None
    level: int = 0
    reason: str = ""


class StrategyFault(RuntimeError):
    """Raised by :meth:`Executor.start` when no policy region holds the observation."""


class UnsupportedStrategy(ValueError):
    """Raised by :class:`Executor` (at construction) for a strategy it cannot run as written.

    ``field`` is the path of the offending field (e.g.
    ``levels[0].policy[2].predicate.kind``), ``reason`` says what is wrong.
    """

    def __init__(self, field: str, reason: str):
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


#: Strategy format versions this executor implements (absent or "" counts as "1").
FORMAT_VERSIONS = ("", "1")
#: Predicate kinds this executor implements (absent counts as STICK).
STICK_KINDS = (None, "PREDICATE_KIND_STICK", 1)
#: Largest |direction| (radians) accepted, as the checker (finemotion.core.certify.MAX_DIRECTION).
MAX_DIRECTION = 4 * math.pi
#: Shortest settle time accepted: a motion ends once the low speed has lasted
#: settle − 1e-12 s, so a shorter one would end every motion at once.
MIN_SETTLE_TIME = 1e-9


def _finite(v, field: str, default: Optional[float] = None) -> float:
    if v is None and default is not None:
        return default
    try:
        x = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan
    except OverflowError:  # an integer beyond the doubles
        x = math.nan
    if not math.isfinite(x):
        raise UnsupportedStrategy(field, f"must be a finite number, got {v!r}"[:200])
    return x


def _check_polygon(poly, field: str) -> None:
    if not isinstance(poly, dict) or not isinstance(poly.get("points", []), list):
        raise UnsupportedStrategy(field, "must be a polygon (an object with a points list)")
    pts = poly.get("points", [])
    if len(pts) < 3:
        raise UnsupportedStrategy(f"{field}.points", f"a polygon needs at least 3 points, got {len(pts)}")
    for i, p in enumerate(pts):
        if not isinstance(p, dict):
            raise UnsupportedStrategy(f"{field}.points[{i}]", "must be an object with x and y")
        _finite(p.get("x", 0.0), f"{field}.points[{i}].x")
        _finite(p.get("y", 0.0), f"{field}.points[{i}].y")


def check_supported(strategy: dict) -> None:
    """Raise :class:`UnsupportedStrategy` unless this executor implements everything ``strategy`` asks.

    Checked: the format version; every level's number and policy list; in
    every policy region the observation polygons (finite points), ``done``,
    the direction (finite, within ±4π), and the termination predicate: STICK
    only, a speed threshold in (0, 1), a settle time of at least
    ``MIN_SETTLE_TIME`` (both finite; absent means the defaults), and no
    duration bound (``maxDuration``), which this executor does not implement.
    """
    if not isinstance(strategy, dict):
        raise UnsupportedStrategy("strategy", f"must be an object, got {type(strategy).__name__}")
    assumptions = strategy.get("assumptions", {})
    if not isinstance(assumptions, dict):
        raise UnsupportedStrategy("assumptions", "must be an object")
    eps = assumptions.get("positionUncertainty", 0.0)
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not (math.isfinite(eps) and eps >= 0):
        raise UnsupportedStrategy("assumptions.positionUncertainty",
                                  f"must be a finite number, not negative, got {eps!r}"[:200])
    version = strategy.get("formatVersion", "")
    if version not in FORMAT_VERSIONS:
        raise UnsupportedStrategy("formatVersion", f"format version {version!r} is not implemented "
                                                   "by this executor (it implements \"1\")"[:200])
    levels = strategy.get("levels", [])
    if not isinstance(levels, list):
        raise UnsupportedStrategy("levels", "must be a list")
    for li, level in enumerate(levels):
        lp = f"levels[{li}]"
        if not isinstance(level, dict):
            raise UnsupportedStrategy(lp, "must be an object")
        n = level.get("level", len(levels) - li)
        if isinstance(n, bool) or not isinstance(n, int):
            raise UnsupportedStrategy(f"{lp}.level", f"must be an integer, got {n!r}"[:200])
        policy = level.get("policy", [])
        if not isinstance(policy, list):
            raise UnsupportedStrategy(f"{lp}.policy", "must be a list")
        for ri, region in enumerate(policy):
            rp = f"{lp}.policy[{ri}]"
            if not isinstance(region, dict):
                raise UnsupportedStrategy(rp, "must be an object")
            areas = region.get("observation", [])
            if not isinstance(areas, list):
                raise UnsupportedStrategy(f"{rp}.observation", "must be a list")
            for ai, area in enumerate(areas):
                ap = f"{rp}.observation[{ai}]"
                if not isinstance(area, dict) or not isinstance(area.get("holes", []), list):
                    raise UnsupportedStrategy(ap, "must be an area (exterior and holes)")
                _check_polygon(area.get("exterior", {}), f"{ap}.exterior")
                for hi, hole in enumerate(area.get("holes", [])):
                    _check_polygon(hole, f"{ap}.holes[{hi}]")
            done = region.get("done", False)
            if not isinstance(done, bool):
                raise UnsupportedStrategy(f"{rp}.done", f"must be true or false, got {done!r}"[:200])
            if done:
                continue
            th = _finite(region.get("direction", 0.0), f"{rp}.direction")
            if abs(th) > MAX_DIRECTION:
                raise UnsupportedStrategy(f"{rp}.direction", f"{th!r} lies beyond ±4π")
            pred = region.get("predicate", {})
            if not isinstance(pred, dict):
                raise UnsupportedStrategy(f"{rp}.predicate", "must be an object")
            kind = pred.get("kind")
            if kind not in STICK_KINDS:
                raise UnsupportedStrategy(f"{rp}.predicate.kind", f"predicate kind {kind!r} is not "
                                                                  "implemented by this executor (STICK only)"[:200])
            s = _finite(pred.get("speedThreshold"), f"{rp}.predicate.speedThreshold", DEFAULT_SPEED_THRESHOLD)
            if not 0 < s < 1:
                raise UnsupportedStrategy(f"{rp}.predicate.speedThreshold",
                                          f"must lie strictly between 0 and 1, got {s!r}")
            t = _finite(pred.get("settleTime"), f"{rp}.predicate.settleTime", DEFAULT_SETTLE_TIME)
            if t < MIN_SETTLE_TIME:
                raise UnsupportedStrategy(f"{rp}.predicate.settleTime",
                                          f"must be at least {MIN_SETTLE_TIME:g} s, got {t!r}")
            if _finite(pred.get("maxDuration"), f"{rp}.predicate.maxDuration", 0.0) != 0:
                raise UnsupportedStrategy(f"{rp}.predicate.maxDuration",
                                          "a duration bound is not implemented by this executor")


def _ring(poly: dict) -> List[Vec]:
    return [(float(p.get("x", 0.0)), float(p.get("y", 0.0))) for p in poly.get("points", [])]


def _on_segment(p: Vec, a: Vec, b: Vec, tol: float) -> bool:
    ax, ay = b[0] - a[0], b[1] - a[1]
    px, py = p[0] - a[0], p[1] - a[1]
    L2 = ax * ax + ay * ay
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, (px * ax + py * ay) / L2))
    return math.hypot(px - t * ax, py - t * ay) <= tol


#: An observation within ``BOUNDARY_TOL_REL × ε_c + BOUNDARY_TOL_ULP × M`` of
#: a policy region counts as inside it (ε_c: the strategy's
#: ``assumptions.positionUncertainty``; M: the largest coordinate magnitude of
#: the strategy's observation regions).  The second term dwarfs the float
#: rounding of the point-in-polygon test (a few units of 2^-53 M), so rounding
#: never decides; both are relative, as every length here is (docs/DESIGN.md
#: §2.1), and the checker's recognition obligation covers twice the sum
#: beyond ε_c (docs/checker.md).
BOUNDARY_TOL_REL = 1e-8
BOUNDARY_TOL_ULP = 2.0 ** -44


def boundary_tolerance(strategy: dict) -> float:
    """How far outside a policy region an observation still counts as inside it."""
    m = 0.0
    for level in strategy.get("levels", []):
        for region in level.get("policy", []):
            for area in region.get("observation", []):
                for ring in [area.get("exterior", {})] + list(area.get("holes", [])):
                    for p in ring.get("points", []):
                        m = max(m, abs(float(p.get("x", 0.0))), abs(float(p.get("y", 0.0))))
    eps = float(strategy.get("assumptions", {}).get("positionUncertainty", 0.0))
    return BOUNDARY_TOL_REL * eps + BOUNDARY_TOL_ULP * m


def point_in_ring(p: Vec, ring: Sequence[Vec], tol: float = 0.0) -> bool:
    """Closed point-in-polygon test (boundary counts as inside).

    >>> point_in_ring((0.5, 0.5), [(0, 0), (1, 0), (1, 1), (0, 1)])
    True
    >>> point_in_ring((1.0, 0.3), [(0, 0), (1, 0), (1, 1), (0, 1)])
    True
    >>> point_in_ring((1.5, 0.3), [(0, 0), (1, 0), (1, 1), (0, 1)])
    False
    """
    n = len(ring)
    inside = False
    x, y = p
    for i in range(n):
        a, b = ring[i], ring[(i + 1) % n]
        if _on_segment(p, a, b, tol):
            return True
        if (a[1] > y) != (b[1] > y):
            xc = a[0] + (y - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
            if xc > x:
                inside = not inside
    return inside


def _in_area(p: Vec, area: dict, tol: float) -> bool:
    if not point_in_ring(p, _ring(area.get("exterior", {})), tol):
        return False
    return not any(point_in_ring(p, _ring(h), tol=-1.0) for h in area.get("holes", []))


def _as_dict(strategy) -> dict:
    if isinstance(strategy, dict):
        return strategy
    # A protobuf message: converted lazily so that plain-dict users need no protobuf.
    from google.protobuf import json_format

    return json_format.MessageToDict(strategy)


class Executor:
    """Runs a strategy on a robot.

    Parameters
    ----------
    strategy : dict or finemotion.v1.Strategy
        The parsed strategy JSON (a dict, top-level ``levels`` highest first)
        or the proto message.
    nominal_speed : float
        The robot's speed in free space (task units per second); the stop
        threshold scales with it.

    Raises
    ------
    UnsupportedStrategy
        (a ``ValueError``) when the strategy asks for something this
        executor does not implement or holds a malformed number in a field
        it uses (see :func:`check_supported`); the message names the field.
    """

    def __init__(self, strategy, nominal_speed: float = 1.0):
        if not nominal_speed > 0:
            raise ValueError("nominal_speed must be positive")
        self.strategy = _as_dict(strategy)
        check_supported(self.strategy)
        self.levels = list(self.strategy.get("levels", []))
        if not self.levels:
            raise UnsupportedStrategy("levels", "strategy has no levels")
        self.nominal_speed = float(nominal_speed)
        self._tol = boundary_tolerance(self.strategy)
        self._index = 0  # into self.levels
        self._region: Optional[dict] = None
        self._low_time = 0.0
        self._finished = False

    # -- policy lookup --------------------------------------------------------

    def _lookup(self, observed: Vec) -> Optional[dict]:
        for region in self.levels[self._index].get("policy", []):
            if any(_in_area(observed, a, self._tol) for a in region.get("observation", [])):
                return region
        return None

    def _decide(self, observed: Vec) -> Decision:
        level = int(self.levels[self._index].get("level", len(self.levels) - self._index))
        region = self._lookup(observed)
        if region is None:
            self._region = None
            return Decision("fault", level=level,
                            reason=f"observation {observed} is outside every policy region of level {level}")
        if region.get("done"):
            self._finished = True
            self._region = None
            return Decision("done", level=level, reason="goal recognized")
        self._region = region
        self._low_time = 0.0
        th = float(region.get("direction", 0.0))
        return Decision("command", (math.cos(th), math.sin(th)), level=level)

    # -- public API -----------------------------------------------------------

    @property
    def level(self) -> int:
        """The current level number (L … 1), 0 once done."""
        if self._finished:
            return 0
        return int(self.levels[self._index].get("level", len(self.levels) - self._index))

    def start(self, observed_position: Vec) -> Optional[Vec]:
        """First command from the observed start position.

        Returns the unit direction ``(dx, dy)``, or ``None`` when the goal is
        already recognized.  Raises :class:`StrategyFault` if the observation
        lies outside every policy region of the top level.
        """
        self._index = 0
        self._finished = False
        d = self._decide(tuple(map(float, observed_position)))
        if d.kind == "fault":
            raise StrategyFault(d.reason)
        return d.direction

    def step(self, observed_position: Vec, observed_velocity: Vec, dt: float) -> Decision:
        """Advance the executor by ``dt`` seconds of observations."""
        if self._finished:
            return Decision("done")
        if self._region is None:
            return Decision("fault", reason="no active motion (start() not called or a fault occurred)")
        pred = self._region.get("predicate", {})
        threshold = float(pred.get("speedThreshold", DEFAULT_SPEED_THRESHOLD)) * self.nominal_speed
        settle = float(pred.get("settleTime", DEFAULT_SETTLE_TIME))
        speed = math.hypot(float(observed_velocity[0]), float(observed_velocity[1]))
        if speed < threshold:
            self._low_time += dt
        else:
            self._low_time = 0.0
        if self._low_time + 1e-12 < settle:
            return Decision("continue", level=self.level)
        # The motion has ended: the robot is now in the next level's subgoal.
        if self._index + 1 >= len(self.levels):
            self._finished = True
            self._region = None
            return Decision("done", level=0, reason="last motion ended")
        self._index += 1
        return self._decide(tuple(map(float, observed_position)))
