"""Robot-side executor of a finemotion strategy (needs neither Z3 nor gRPC).

The executor runs LMT's recursive strategy unrolled into levels (docs/DESIGN.md §1):
at level l it knows it is in subgoal R^l, reads the observed position c*,
finds the policy region containing c*, commands that region's direction and
watches the termination predicate; when it fires the robot is in R^(l-1), or
in R^(l-1-k) when the region skips k levels (``skipLevels``: its motion was
proved to end in that lower subgoal) and it continues there.

It reads the typed model (:class:`finemotion.model.Strategy`); a dict is
read as the strategy's proto3 JSON and a protobuf message is converted, so
that plain users need no protobuf.

Stop detection (the STICK predicate): the motion has ended when the observed
speed stays below ``speed_threshold × nominal_speed`` for ``settle_time``
seconds.  Both numbers come from the strategy (the planner proved the
strategy for exactly that rule; 0 or absent means the defaults 0.05 and
0.2 s); the planner counts every place where the slowest cone-consistent
slide can fall below the threshold as a place where the motion may end.
The rule is armed only once the motion has got going: the observed speed
has reached the threshold since the command, or the strategy's
``assumptions.accelerationTime`` (default 0.1 s) has passed since it,
whichever is first.  A part with mass starts from rest below the threshold,
and without arming a settle time shorter than its acceleration would end
every motion at its start; a motion that sticks at once still ends, after
the acceleration time and the settle time (docs/DESIGN.md §3.1, "Stopping").

Position termination (the POSITION predicate, LMT §2.5 (1)): the motion also
ends as soon as the disk of the predicate's ``ballRadius`` about the observed
position lies inside its polygon, checked at every step before the stick
rule.  The checker proves such a motion only if the executor is stepped at
least every ``assumptions.controlPeriod`` seconds (default 0.01); a POSITION
motion stepped more slowly faults rather than run on an unproved premise.

Velocity termination (the VELOCITY predicate, LMT §2.5 (2)): the motion also
ends as soon as the component u · v* / nominal speed of the observed velocity
v* along u = (cos velocityAxis, sin velocityAxis) lies in [velocityMin,
velocityMax], tested at every step once the predicate is armed (once the
acceleration time has passed since the command: not by speed, as the stick
rule is, since a part accelerating from rest passes through every slow free
flight), before the stick rule, which also ends it.
The checker proves such a motion for an executor stepped at least every
control period (docs/DESIGN.md §3.8); a VELOCITY motion stepped more slowly
faults, as a POSITION one does.

Time termination (the TIME predicate, LMT §2.5 (3)): the motion also ends at
the first step at which ``maxDuration`` seconds have elapsed since its
command, tested before everything else; stepped more slowly than the control
period it faults, as a POSITION one does (docs/DESIGN.md §3.11).

Example
-------
>>> strategy = {"levels": [{"level": 1, "policy": [
...     {"observation": [{"exterior": {"points": [
...         {"x": -1, "y": -1}, {"x": 1, "y": -1}, {"x": 1, "y": 1}, {"x": -1, "y": 1}]}}],
...      "direction": -1.5707963267948966,
...      "predicate": {"kind": "PREDICATE_KIND_STICK", "speedThreshold": 0.05, "settleTime": 0.2}}]}]}
>>> ex = Executor(strategy)
>>> ex.locate((0.0, 0.5))
Location(level=1, level_index=0, region_index=0, done=False)
>>> dx, dy = ex.start((0.0, 0.5))
>>> round(dx, 9), round(dy, 9)
(0.0, -1.0)
>>> ex.level, ex.region_index, ex.region.direction
(1, 0, -1.5707963267948966)
>>> ex.step((0.0, 0.2), (0.0, -1.0), 0.1).kind
<DecisionKind.CONTINUE: 'continue'>
>>> [str(ex.step((0.0, 0.0), (0.0, 0.0), 0.1).kind) for _ in range(2)]
['continue', 'done']
>>> ex.level, ex.region
(0, None)
"""

from __future__ import annotations

import copy
import enum
import math
import marshal
import dataclasses
from dataclasses import dataclass
from typing import Any, Dict, NamedTuple, Optional, Sequence, Tuple

from finemotion.model import (
    ModelAssumptions,
    ModelError,
    PolicyRegion,
    Polygon,
    PredicateKind,
    Strategy,
    TerminationPredicate,
)

Vec = Tuple[float, float]
Ring = Tuple[Vec, ...]

DEFAULT_SPEED_THRESHOLD = 0.05
DEFAULT_SETTLE_TIME = 0.2
DEFAULT_ACCELERATION_TIME = 0.1
#: The longest time between two steps when ``assumptions.controlPeriod`` is 0
#: or absent (seconds): a POSITION motion stepped more slowly faults.
DEFAULT_CONTROL_PERIOD = 0.01


class DecisionKind(str, enum.Enum):
    """What a :class:`Decision` tells the robot; equal to its value (``DecisionKind.DONE == "done"``)."""

    CONTINUE = "continue"
    COMMAND = "command"
    DONE = "done"
    #: A failed region holds the observation: the goal was not reached, and the strategy knows it (EDR).
    FAILED = "failed"
    FAULT = "fault"

    # Messages built with f-strings show the value, as they did when the kinds were plain strings.
    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)


@dataclass(frozen=True)
class Decision:
    """What the robot should do now.

    ``kind`` is ``CONTINUE`` (keep the current command), ``COMMAND`` (start
    a new motion along ``direction``, a unit (dx, dy)), ``DONE`` (the goal
    is reached), ``FAILED`` (a recognized failure: the observation lies in a
    failed region, error detection; ``reason`` says what was recognized) or
    ``FAULT`` (an observation no level accounts for: the strategy's
    assumptions were violated; stop the robot).
    """

    kind: DecisionKind
    direction: Optional[Vec] = None
    level: int = 0
    reason: str = ""


@dataclass(frozen=True)
class Location:
    """Which policy region of which level holds an observation (see :meth:`Executor.locate`).

    ``level`` is the level number (L … 1), ``level_index`` its index in
    ``strategy.levels``, ``region_index`` the region's index in that level's
    policy and ``region`` the region itself; ``done`` is the region's
    ``done`` flag (the goal is recognized there).
    """

    level: int
    level_index: int
    region_index: int
    region: PolicyRegion = dataclasses.field(repr=False)
    done: bool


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


#: Strategy format versions this executor implements ("" — absent — counts as "1").
FORMAT_VERSIONS = ("", "1")
#: Predicate kinds this executor implements: STICK, and UNSPECIFIED, which is
#: what an absent kind reads as (proto3 cannot tell the two apart).
STICK_KINDS = (PredicateKind.UNSPECIFIED, PredicateKind.STICK)
#: Largest |direction| (radians) accepted, as the checker (finemotion.core.certify.MAX_DIRECTION).
MAX_DIRECTION = 4 * math.pi
#: Longest duration of a TIME predicate accepted (seconds).
MAX_TIME_DURATION = 3600.0
#: Shortest settle time accepted: a motion ends once the low speed has lasted
#: settle − 1e-12 s, so a shorter one would end every motion at once.
MIN_SETTLE_TIME = 1e-9


def _as_strategy(strategy: Any) -> Strategy:
    """``strategy`` as the typed model: a Strategy as it is, a dict read as its proto3 JSON, a message converted.

    A dict that is not a strategy's proto3 JSON raises :class:`UnsupportedStrategy` naming the field.
    """
    if isinstance(strategy, Strategy):
        return strategy
    if not isinstance(strategy, dict) and hasattr(strategy, "DESCRIPTOR"):
        # A protobuf message: converted lazily so that plain users need no protobuf.
        from google.protobuf import json_format

        strategy = json_format.MessageToDict(strategy)
    try:
        return _read_dict(strategy)
    except ModelError as e:
        # The model's paths start at "strategy."; the executor's, as the checker's, at the field.
        prefix = Strategy.ROOT + "."
        raise UnsupportedStrategy(e.field[len(prefix) :] if e.field.startswith(prefix) else e.field, e.reason) from None


#: Strategies read from dicts, by the marshal serialization of the dict, at
#: most ``_READ_LIMIT`` of them: a caller that builds an executor per run from
#: one dict (``json.load`` of a file) would otherwise read it every time, and
#: reading is most of the construction time.  The model object needs no cache.
#: marshal takes only the exact built-in types (what json.load gives) and
#: writes the type and exact value of each (bool is not int, tuple is not
#: list, a float is its bits), so equal bytes are read alike.
_READ: Dict[bytes, Strategy] = {}
_READ_LIMIT = 4


def _read_dict(d: Any) -> Strategy:
    try:
        key: Optional[bytes] = marshal.dumps(d)
    except ValueError:  # a type marshal does not take: read without the cache
        key = None
    s = _READ.get(key) if key is not None else None
    if s is None:
        s = Strategy.from_dict(d)
        if key is not None:
            if len(_READ) >= _READ_LIMIT:
                _READ.clear()
            _READ[key] = s
    return s


def _finite(v: Any, field: str) -> float:
    # A typed model built by hand may hold anything; one parsed from "NaN"/"Infinity" holds non-finite floats.
    x = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan
    if not math.isfinite(x):
        raise UnsupportedStrategy(field, f"must be a finite number, got {v!r}"[:200])
    return x


def _setting(v: Any, field: str, default: float) -> float:
    """A predicate number: 0 is proto3's absent and means ``default``."""
    x = _finite(v, field)
    return default if x == 0 else x


def _check_polygon(poly: Optional[Polygon], field: str) -> None:
    pts = poly.points if poly is not None else ()
    if len(pts) < 3:
        raise UnsupportedStrategy(f"{field}.points", f"a polygon needs at least 3 points, got {len(pts)}")
    for i, p in enumerate(pts):
        _finite(p.x, f"{field}.points[{i}].x")
        _finite(p.y, f"{field}.points[{i}].y")


def _check_predicate(pred: TerminationPredicate, path: str) -> None:
    if pred.kind is PredicateKind.POSITION:
        _check_polygon(pred.goal, f"{path}.goal")
        r = _finite(pred.ball_radius, f"{path}.ballRadius")
        if not r > 0:
            raise UnsupportedStrategy(f"{path}.ballRadius", f"a POSITION predicate needs a positive radius, got {r!r}")
    elif pred.kind is PredicateKind.VELOCITY:
        if abs(_finite(pred.velocity_axis, f"{path}.velocityAxis")) > MAX_DIRECTION:
            raise UnsupportedStrategy(f"{path}.velocityAxis", f"{pred.velocity_axis!r} lies beyond ±4π")
        lo = _finite(pred.velocity_min, f"{path}.velocityMin")
        hi = _finite(pred.velocity_max, f"{path}.velocityMax")
        if not lo <= hi:
            raise UnsupportedStrategy(f"{path}.velocityMax", f"must not be below velocityMin ({lo!r}), got {hi!r}")
    elif pred.kind is PredicateKind.TIME:
        d = _finite(pred.max_duration, f"{path}.maxDuration")
        if not 0 < d <= MAX_TIME_DURATION:
            raise UnsupportedStrategy(
                f"{path}.maxDuration", f"a TIME predicate needs a duration in (0, {MAX_TIME_DURATION:g}] s, got {d!r}"
            )
    elif pred.kind not in STICK_KINDS:
        raise UnsupportedStrategy(
            f"{path}.kind",
            f"predicate kind {pred.kind.value!r} is not implemented by this executor (STICK, POSITION, VELOCITY "
            "and TIME)",
        )
    s = _setting(pred.speed_threshold, f"{path}.speedThreshold", DEFAULT_SPEED_THRESHOLD)
    if not 0 < s < 1:
        raise UnsupportedStrategy(f"{path}.speedThreshold", f"must lie strictly between 0 and 1, got {s!r}")
    t = _setting(pred.settle_time, f"{path}.settleTime", DEFAULT_SETTLE_TIME)
    if t < MIN_SETTLE_TIME:
        raise UnsupportedStrategy(f"{path}.settleTime", f"must be at least {MIN_SETTLE_TIME:g} s, got {t!r}")
    if pred.kind is not PredicateKind.TIME and _finite(pred.max_duration, f"{path}.maxDuration") != 0:
        raise UnsupportedStrategy(f"{path}.maxDuration", "only a TIME predicate has a duration")


def check_supported(strategy: Any) -> None:
    """Raise :class:`UnsupportedStrategy` unless this executor implements everything ``strategy`` asks.

    ``strategy`` is a :class:`~finemotion.model.Strategy`, its proto3 JSON
    dict (read strictly: an unknown field or a wrong type is refused) or the
    protobuf message.  Checked: ``assumptions.positionUncertainty`` and
    ``assumptions.accelerationTime`` (finite, not negative); the format version; at least one level; every level's number (an integer; 0,
    proto3's absent, means its position from the end); in every policy
    region the observation polygons (at least 3 finite points), and unless
    ``done`` the direction (finite, within ±4π), ``skipLevels`` (from 0 to
    the number of levels below the region's) and the termination
    predicate: STICK (UNSPECIFIED is an absent kind and counts as STICK) or
    POSITION (a polygon of at least 3 finite points and a positive ball
    radius), a speed threshold in (0, 1), a settle time of at least
    ``MIN_SETTLE_TIME``, and no duration bound (``maxDuration``), which this
    executor does not implement; ``assumptions.controlPeriod`` not negative.

    As in proto3, a threshold or settle time of 0 is the same as absent and
    means the default (``DEFAULT_SPEED_THRESHOLD``, ``DEFAULT_SETTLE_TIME``),
    exactly as the checker reads it.  Non-finite numbers (JSON "NaN",
    "Infinity") are refused, naming the field.
    """
    s = _as_strategy(strategy)
    a = s.assumptions or ModelAssumptions()
    eps = a.position_uncertainty
    if not _finite(eps, "assumptions.positionUncertainty") >= 0:
        raise UnsupportedStrategy("assumptions.positionUncertainty", f"must not be negative, got {eps!r}")
    if not _finite(a.control_period, "assumptions.controlPeriod") >= 0:
        raise UnsupportedStrategy(
            "assumptions.controlPeriod", f"must not be negative (0 or absent: the default), got {a.control_period!r}"
        )
    if not _finite(a.acceleration_time, "assumptions.accelerationTime") >= 0:
        raise UnsupportedStrategy(
            "assumptions.accelerationTime",
            f"must not be negative (0 or absent: the default), got {a.acceleration_time!r}",
        )
    if s.format_version not in FORMAT_VERSIONS:
        raise UnsupportedStrategy(
            "formatVersion",
            f'format version {s.format_version!r} is not implemented by this executor (it implements "1")'[:200],
        )
    if not s.levels:
        raise UnsupportedStrategy("levels", "strategy has no levels")
    for li, level in enumerate(s.levels):
        lp = f"levels[{li}]"
        if isinstance(level.level, bool) or not isinstance(level.level, int):
            raise UnsupportedStrategy(f"{lp}.level", f"must be an integer, got {level.level!r}"[:200])
        for ri, region in enumerate(level.policy):
            rp = f"{lp}.policy[{ri}]"
            for ai, area in enumerate(region.observation):
                ap = f"{rp}.observation[{ai}]"
                _check_polygon(area.exterior, f"{ap}.exterior")
                for hi, hole in enumerate(area.holes):
                    _check_polygon(hole, f"{ap}.holes[{hi}]")
            if region.done and region.failed:
                raise UnsupportedStrategy(f"{rp}.failed", "a region is done or failed, not both")
            skip = region.skip_levels
            if isinstance(skip, bool) or not isinstance(skip, int) or not 0 <= skip <= len(s.levels) - li - 1:
                raise UnsupportedStrategy(
                    f"{rp}.skipLevels",
                    f"must be an integer from 0 to {len(s.levels) - li - 1} (the levels below this one), got {skip!r}"[
                        :200
                    ],
                )
            if skip and (region.done or region.failed):
                raise UnsupportedStrategy(f"{rp}.skipLevels", "a done or failed region issues no motion to skip with")
            if region.done or region.failed:
                continue
            if abs(_finite(region.direction, f"{rp}.direction")) > MAX_DIRECTION:
                raise UnsupportedStrategy(f"{rp}.direction", f"{region.direction!r} lies beyond ±4π")
            _check_predicate(region.predicate or TerminationPredicate(), f"{rp}.predicate")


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
BOUNDARY_TOL_ULP = 2.0**-44


def boundary_tolerance(strategy: Strategy) -> float:
    """How far outside a policy region an observation still counts as inside it.

    ``strategy`` is the typed model (a dict or message is read as by
    :func:`check_supported`).
    """
    s = _as_strategy(strategy)
    m = 0.0
    for level in s.levels:
        for region in level.policy:
            for area in region.observation:
                for ring in ((area.exterior,) if area.exterior is not None else ()) + area.holes:
                    for p in ring.points:
                        m = max(m, abs(p.x), abs(p.y))
    eps = (s.assumptions or ModelAssumptions()).position_uncertainty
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


def _ring(poly: Optional[Polygon]) -> Ring:
    return tuple((p.x, p.y) for p in poly.points) if poly is not None else ()


class _Region(NamedTuple):
    """A policy region compiled for the control loop: what lookup and every step read."""

    # Not "index": a NamedTuple field of that name would hide tuple.index.
    policy_index: int  # in its level's policy
    region: PolicyRegion
    areas: Tuple[Tuple[Ring, Tuple[Ring, ...]], ...]  # (exterior, holes) of each observation area
    direction: Vec  # the commanded unit vector
    threshold: float  # speed threshold × nominal speed
    settle: float
    #: POSITION: (polygon, ball radius); the motion also ends once the ball about the observation lies inside.
    position: Optional[Tuple[Ring, float]] = None
    #: VELOCITY: (u_x, u_y, lo, hi); the motion also ends once armed and lo <= u · v* / nominal speed <= hi.
    velocity: Optional[Tuple[float, float, float, float]] = None
    #: TIME: the duration (s); the motion also ends at the first step once it has lasted that long.
    time: Optional[float] = None


class _Level(NamedTuple):
    number: int
    regions: Tuple[_Region, ...]


def _compile_region(index: int, region: PolicyRegion, nominal_speed: float) -> _Region:
    areas = tuple((_ring(a.exterior), tuple(_ring(h) for h in a.holes)) for a in region.observation)
    pred = region.predicate or TerminationPredicate()
    th = region.direction
    return _Region(
        index,
        region,
        areas,
        (math.cos(th), math.sin(th)),
        (pred.speed_threshold or DEFAULT_SPEED_THRESHOLD) * nominal_speed,
        pred.settle_time or DEFAULT_SETTLE_TIME,
        (_ring(pred.goal), pred.ball_radius) if pred.kind is PredicateKind.POSITION else None,
        (math.cos(pred.velocity_axis), math.sin(pred.velocity_axis), pred.velocity_min, pred.velocity_max)
        if pred.kind is PredicateKind.VELOCITY
        else None,
        pred.max_duration if pred.kind is PredicateKind.TIME else None,
    )


def ball_inside(p: Vec, ring: Sequence[Vec], radius: float) -> bool:
    """The closed disk of ``radius`` about ``p`` lies inside the polygon ``ring`` (LMT §2.5 (1)).

    >>> square = [(0, 0), (4, 0), (4, 4), (0, 4)]
    >>> ball_inside((2, 2), square, 1.0), ball_inside((2, 3.5), square, 1.0), ball_inside((5, 2), square, 0.1)
    (True, False, False)
    """
    if not point_in_ring(p, ring):
        return False
    n = len(ring)
    return all(not _on_segment(p, ring[i], ring[(i + 1) % n], radius) for i in range(n))


class Executor:
    """Runs a strategy on a robot.

    Parameters
    ----------
    strategy : finemotion.model.Strategy, dict or finemotion.v1.Strategy
        The typed strategy, its proto3 JSON (a dict, top-level ``levels``
        highest first, read with ``Strategy.from_dict``) or the proto
        message.  ``self.strategy`` is the typed model.
    nominal_speed : float
        The robot's speed in free space (task units per second); the stop
        threshold scales with it.

    Raises
    ------
    UnsupportedStrategy
        (a ``ValueError``) when the strategy is not a strategy's proto3
        JSON, asks for something this executor does not implement or holds
        a malformed number in a field it uses (see :func:`check_supported`);
        the message names the field.
    """

    def __init__(self, strategy, nominal_speed: float = 1.0):
        if not nominal_speed > 0:
            raise ValueError("nominal_speed must be positive")
        self.strategy: Strategy = _as_strategy(strategy)
        check_supported(self.strategy)
        self.levels = self.strategy.levels
        self.nominal_speed = float(nominal_speed)
        self._tol = boundary_tolerance(self.strategy)
        #: Seconds after a command by which the stop rule is armed even if the speed never reached the threshold.
        self.acceleration_time = (
            self.strategy.assumptions or ModelAssumptions()
        ).acceleration_time or DEFAULT_ACCELERATION_TIME
        #: Longest step (seconds) a POSITION motion may be stepped with: at the
        #: nominal speed the part moves at most this far (× speed) between observations.
        self.control_period = (self.strategy.assumptions or ModelAssumptions()).control_period or DEFAULT_CONTROL_PERIOD
        # Compiled once: the lookup and the stop rule read plain tuples of floats, not the dataclasses.
        n = len(self.levels)
        self._levels = tuple(
            _Level(
                level.level or n - li,
                tuple(_compile_region(ri, r, self.nominal_speed) for ri, r in enumerate(level.policy)),
            )
            for li, level in enumerate(self.levels)
        )
        self._reset()

    def _reset(self) -> None:
        """The state of an executor that has not started (everything a run changes)."""
        self._index = 0  # into self.levels
        self._active: Optional[_Region] = None  # the region whose motion is running
        self._low_time = 0.0
        self._elapsed = 0.0  # since the running motion's command
        self._armed = False
        self._finished = False
        #: What a failed region recognized, once the executor has stopped in one ("" otherwise).
        self.failure = ""

    def fresh(self) -> "Executor":
        """A new executor of the same strategy and nominal speed, not started.

        The strategy was validated and compiled when this executor was made;
        the new one shares that (it is never modified), so it costs no
        validation: the closed-loop simulator and the counterexample search
        start thousands of runs of one strategy.

        >>> ex = Executor({"levels": [{"level": 1, "policy": [{"done": True,
        ...     "observation": [{"exterior": {"points": [{"x": 0, "y": 0}, {"x": 1, "y": 0}, {"x": 0, "y": 1}]}}]}]}]})
        >>> ex.start((0.2, 0.2)) is None
        True
        >>> again = ex.fresh()
        >>> again is not ex, again.strategy is ex.strategy, again.start((0.2, 0.2)) is None
        (True, True, True)
        """
        new = copy.copy(self)
        new._reset()
        return new

    # -- policy lookup --------------------------------------------------------

    def _lookup(self, observed: Vec, li: int) -> Optional[_Region]:
        tol = self._tol
        for region in self._levels[li].regions:
            for exterior, holes in region.areas:
                if point_in_ring(observed, exterior, tol) and not any(point_in_ring(observed, h, -1.0) for h in holes):
                    return region
        return None

    def _decide(self, observed: Vec) -> Decision:
        level = self._levels[self._index].number
        region = self._lookup(observed, self._index)
        if region is None:
            self._active = None
            return Decision(
                DecisionKind.FAULT,
                level=level,
                reason=f"observation {observed} is outside every policy region of level {level}",
            )
        if region.region.done:
            self._finished = True
            self._active = None
            return Decision(DecisionKind.DONE, level=level, reason="goal recognized")
        if region.region.failed:
            self._finished = True
            self._active = None
            self.failure = region.region.failure or "recognized failure"
            return Decision(DecisionKind.FAILED, level=level, reason=self.failure)
        self._active = region
        self._low_time = 0.0
        self._elapsed = 0.0
        self._armed = False
        return Decision(DecisionKind.COMMAND, region.direction, level=level)

    # -- public API -----------------------------------------------------------

    @property
    def level(self) -> int:
        """The current level number (L … 1), 0 once done."""
        if self._finished:
            return 0
        return self._levels[self._index].number

    @property
    def region(self) -> Optional[PolicyRegion]:
        """The policy region whose motion is running; ``None`` before :meth:`start`, once done or after a fault."""
        return self._active.region if self._active is not None else None

    @property
    def region_index(self) -> Optional[int]:
        """The index of :attr:`region` in the current level's policy, or ``None``."""
        return self._active.policy_index if self._active is not None else None

    def locate(self, observed_position: Vec) -> Optional[Location]:
        """The policy region of the current level that holds ``observed_position``, without changing state.

        The region is the one :meth:`start` (at the top level) or the end of
        the running motion would pick: the first in the level's policy whose
        observation areas hold the observation, within the boundary tolerance
        (:func:`boundary_tolerance`).  During a motion the current level is
        the motion's own; when it ends the executor looks in the next one
        (or, when the motion's region skips levels, the one it skips to).
        ``None`` when no region holds the observation (the executor would
        fault) or once done.
        """
        if self._finished:
            return None
        p = (float(observed_position[0]), float(observed_position[1]))
        region = self._lookup(p, self._index)
        if region is None:
            return None
        return Location(
            self._levels[self._index].number, self._index, region.policy_index, region.region, region.region.done
        )

    def start(self, observed_position: Vec) -> Optional[Vec]:
        """First command from the observed start position.

        Returns the unit direction ``(dx, dy)``, or ``None`` when the goal is
        already recognized or a failure is (then :attr:`failure` says which).
        Raises :class:`StrategyFault` if the observation lies outside every
        policy region of the top level.
        """
        self._index = 0
        self._finished = False
        self.failure = ""
        d = self._decide((float(observed_position[0]), float(observed_position[1])))
        if d.kind is DecisionKind.FAULT:
            raise StrategyFault(d.reason)
        return d.direction

    def step(self, observed_position: Vec, observed_velocity: Vec, dt: float) -> Decision:
        """Advance the executor by ``dt`` seconds of observations."""
        if self._finished:
            return Decision(DecisionKind.DONE)
        region = self._active
        if region is None:
            return Decision(DecisionKind.FAULT, reason="no active motion (start() not called or a fault occurred)")
        speed = math.hypot(float(observed_velocity[0]), float(observed_velocity[1]))
        self._elapsed += dt
        if region.position is not None or region.velocity is not None or region.time is not None:
            if not dt <= self.control_period * (1 + 1e-9):
                self._active = None
                kind = "position" if region.position else "velocity" if region.velocity else "time"
                return Decision(
                    DecisionKind.FAULT,
                    level=self._levels[self._index].number,
                    reason=f"stepped after {dt!r} s, longer than the strategy's control period "
                    f"{self.control_period!r} s, which its {kind} predicate relies on",
                )
        if region.time is not None and self._elapsed + 1e-12 >= region.time:
            # Dead reckoning (LMT §2.5 (3)): the duration since the command has elapsed.
            return self._motion_ended(observed_position, "time predicate fired")
        if region.position is not None:
            # Checked before the stick rule: where it must fire, it fires at the first step there.
            ring, radius = region.position
            if ball_inside((float(observed_position[0]), float(observed_position[1])), ring, radius):
                return self._motion_ended(observed_position, "position predicate fired")
        low = speed < region.threshold
        if self._armed:
            self._low_time = self._low_time + dt if low else 0.0
        elif not low:
            self._armed = True  # the motion has got going
        elif self._elapsed + 1e-12 >= self.acceleration_time:
            # Armed by time: only the part of this step after the acceleration time counts as settling.
            self._armed = True
            self._low_time = max(0.0, self._elapsed - self.acceleration_time)
        if region.velocity is not None and self._elapsed + 1e-12 >= self.acceleration_time:
            # Armed by the acceleration time only, never by speed: a part accelerating from rest
            # passes through every speed below the command's, and a slow free flight may read as
            # a velocity the predicate accepts (docs/DESIGN.md §3.8).
            ux, uy, lo, hi = region.velocity
            c = (ux * float(observed_velocity[0]) + uy * float(observed_velocity[1])) / self.nominal_speed
            if lo <= c <= hi:
                return self._motion_ended(observed_position, "velocity predicate fired")
        if not self._armed:
            return Decision(DecisionKind.CONTINUE, level=self._levels[self._index].number)
        if self._low_time + 1e-12 < region.settle:
            return Decision(DecisionKind.CONTINUE, level=self._levels[self._index].number)
        return self._motion_ended(observed_position, "last motion ended")

    def _motion_ended(self, observed_position: Vec, why: str) -> Decision:
        # The robot is now in the subgoal of the level the region's motion ends in: the next
        # level's, or a lower one's when the region skips levels (the goal after the last motion).
        skip = self._active.region.skip_levels if self._active is not None else 0
        if self._index + 1 + skip >= len(self._levels):
            self._finished = True
            self._active = None
            return Decision(DecisionKind.DONE, level=0, reason=why)
        self._index += 1 + skip
        return self._decide((float(observed_position[0]), float(observed_position[1])))


def executor_runs(factory: Any, strategy: Any, nominal_speed: float) -> Any:
    """A function that gives a new, unstarted executor of ``strategy`` for each run.

    ``factory(strategy, nominal_speed=...)`` is called once; when its executor
    has ``fresh()`` (as :class:`Executor` has), every run gets a fresh copy of
    that one, so the strategy is validated once, not per run.  Otherwise the
    factory is called for every run.
    """
    made: list = []

    def new() -> Any:
        if not made:
            ex = factory(strategy, nominal_speed=nominal_speed)
            if not callable(getattr(ex, "fresh", None)):
                return ex
            made.append(ex)
        return made[0].fresh()

    return new
