"""The typed data model of finemotion's API: strategies, certificates, plan results.

One model, standard library only, read and written by the executor, the
checker, the CLI, the client and the service (docs/DESIGN.md §4).  Each class
mirrors one message of ``proto/finemotion/v1/*.proto`` field for field, and
its dict form is the message's canonical proto3 JSON:

* :meth:`Message.from_dict` reads proto3 JSON (lowerCamel or original field
  names, enums by name or number, doubles as numbers or "NaN"/"Infinity"
  strings) and refuses anything else with a :class:`ModelError` naming the
  field — an unknown field, a wrong type, an int32 out of range.  It decides
  no meaning: a non-finite direction parses, and the checker refuses it.
* :meth:`Message.to_dict` writes canonical proto3 JSON, as
  ``google.protobuf.json_format.MessageToDict`` does: fields at their default
  value (0, "", false, empty, unset) are left out.  Like proto3 itself the
  model cannot tell an absent number from 0.

Enums are :class:`ProtoEnum` members whose value is the proto name, so they
print as names (``PlanStatus.EXACT_SOLUTION``) and carry the proto number.

Example
-------
>>> s = Strategy.from_dict({"formatVersion": "1", "levels": [{"level": 1, "policy": [
...     {"direction": -1.5707963267948966, "predicate": {"kind": "PREDICATE_KIND_STICK"}}]}]})
>>> s.levels[0].policy[0].predicate.kind
<PredicateKind.STICK: 'PREDICATE_KIND_STICK'>
>>> s.to_dict()["levels"][0]["policy"][0]
{'direction': -1.5707963267948966, 'predicate': {'kind': 'PREDICATE_KIND_STICK'}}
>>> Strategy.from_dict({"levels": [{"policy": [{"direction": "east"}]}]})
Traceback (most recent call last):
...
finemotion.model.ModelError: strategy.levels[0].policy[0].direction: must be a number, got str 'east'
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Dict, NamedTuple, Optional, Tuple, Type, TypeVar

__all__ = [
    "ModelError",
    "ProtoEnum",
    "Message",
    "Vec2",
    "Polygon",
    "ExactPoint",
    "Segment",
    "Area",
    "Region",
    "PredicateKind",
    "TerminationPredicate",
    "SafeInterval",
    "WitnessPiece",
    "Witness",
    "PolicyRegion",
    "Level",
    "ModelAssumptions",
    "Strategy",
    "ObligationKind",
    "Verdict",
    "Method",
    "Counterexample",
    "Obligation",
    "Certificate",
    "PlanStatus",
    "PlanResult",
    "PlanProgress",
    "SimulatedFailure",
    "SimulationReport",
    "PreimageResult",
    "ToleranceParameter",
    "ToleranceSearch",
    "ProbeOutcome",
    "ToleranceRange",
    "ToleranceProbe",
    "ToleranceDesignResult",
]

M = TypeVar("M", bound="Message")

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
_DECIMAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_SPECIAL = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


class ModelError(ValueError):
    """A dict that is not the proto3 JSON of the message it was read as.

    ``field`` is the path of the offending field (``strategy.levels[0].policy[2].direction``),
    ``reason`` what is wrong with it.
    """

    def __init__(self, field: str, reason: str):
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


def _show(v: Any) -> str:
    text = repr(v)
    return f"{type(v).__name__} {text[:60] + '...' if len(text) > 60 else text}"


class ProtoEnum(enum.Enum):
    """An enum of the API: the value is the proto name, ``number`` the proto number."""

    number: int

    def __new__(cls, proto_name: str, number: int):
        member = object.__new__(cls)
        member._value_ = proto_name
        member.number = number
        return member

    @classmethod
    def parse(cls, v: Any, path: str):
        """The member named (or numbered) ``v``; a :class:`ModelError` for anything else."""
        if isinstance(v, str):
            for m in cls:
                if m.value == v:
                    return m
            raise ModelError(path, f"unknown {cls.__name__} {v!r}; one of {', '.join(m.value for m in cls)}")
        if isinstance(v, int) and not isinstance(v, bool):
            for m in cls:
                if m.number == v:
                    return m
            raise ModelError(path, f"unknown {cls.__name__} number {v}")
        raise ModelError(path, f"must be a {cls.__name__} name, got {_show(v)}")

    @classmethod
    def default(cls):
        return next(m for m in cls if m.number == 0)


# -- scalar readers: each returns the value or raises ModelError -------------


def _double(v: Any, path: str) -> float:
    if isinstance(v, bool):
        raise ModelError(path, f"must be a number, got {_show(v)}")
    if isinstance(v, (int, float)):
        try:
            return float(v)
        except OverflowError:
            raise ModelError(path, f"is beyond the range of a double: {_show(v)}") from None
    if isinstance(v, str):
        if v in _SPECIAL:
            return _SPECIAL[v]
        if _DECIMAL.fullmatch(v):
            return float(v)
    raise ModelError(path, f"must be a number, got {_show(v)}")


def _int32(v: Any, path: str) -> int:
    if isinstance(v, bool):
        raise ModelError(path, f"must be an integer, got {_show(v)}")
    if isinstance(v, float) and math.isfinite(v) and v.is_integer():
        v = int(v)
    elif isinstance(v, str) and re.fullmatch(r"[+-]?\d{1,12}", v):
        v = int(v)
    if not isinstance(v, int):
        raise ModelError(path, f"must be an integer, got {_show(v)}")
    if not INT32_MIN <= v <= INT32_MAX:
        raise ModelError(path, f"must be a 32-bit integer, got {v}")
    return v


def _bool(v: Any, path: str) -> bool:
    if not isinstance(v, bool):
        raise ModelError(path, f"must be true or false, got {_show(v)}")
    return v


def _string(v: Any, path: str) -> str:
    if not isinstance(v, str):
        raise ModelError(path, f"must be a string, got {_show(v)}")
    return v


_SCALARS = {"double": _double, "int32": _int32, "bool": _bool, "string": _string}


def _json_name(name: str) -> str:
    head, *rest = name.split("_")
    return head + "".join(p[:1].upper() + p[1:] for p in rest)


def proto_name_field(d: Any) -> str:
    """The path of the first key of a JSON dict spelled as a proto field name
    (snake_case) instead of its lowerCamelCase JSON name, or "".

    :meth:`Message.from_dict` accepts both, as protobuf does; a reader of the
    raw JSON that knows only the JSON names may not, so the checker and the
    CLI's strategy files refuse them.

    >>> proto_name_field({"levels": [{"policy": [{"safe_interval": {}}]}]})
    'levels[0].policy[0].safe_interval'
    >>> proto_name_field({"taskName": "t"})
    ''
    """
    if not _has_underscore_key(d):  # a quick pass; paths only when needed
        return ""
    return _underscore_path(d, "")


def _has_underscore_key(node: Any) -> bool:
    stack = [node]
    while stack:
        x = stack.pop()
        if isinstance(x, dict):
            for k, v in x.items():
                if "_" in str(k):
                    return True
                if isinstance(v, (dict, list)):
                    stack.append(v)
        elif isinstance(x, list):
            stack.extend(v for v in x if isinstance(v, (dict, list)))
    return False


def _underscore_path(node: Any, path: str) -> str:
    if isinstance(node, dict):
        for key, value in node.items():
            here = f"{path}.{key}" if path else str(key)
            if "_" in str(key):
                return here
            found = _underscore_path(value, here)
            if found:
                return found
    elif isinstance(node, list):
        for i, value in enumerate(node):
            found = _underscore_path(value, f"{path}[{i}]")
            if found:
                return found
    return ""


def _f(kind: Any, default: Any = None, *, repeated: bool = False, map_of: Optional[str] = None):
    """A message field: ``kind`` is a scalar name, a ProtoEnum or a Message class."""
    meta = {"kind": kind, "repeated": repeated, "map_of": map_of}
    if repeated:
        return field(default=(), metadata=meta)
    if map_of is not None:
        return field(default_factory=dict, metadata=meta)
    if isinstance(kind, type) and issubclass(kind, ProtoEnum):
        return field(default=kind.default(), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Message:
    """Base of the model's messages: strict proto3-JSON reading and canonical writing."""

    #: Name used at the root of error paths.
    ROOT: ClassVar[str] = "message"

    @classmethod
    def from_dict(cls: Type[M], d: Any, path: Optional[str] = None) -> M:
        """Read the canonical proto3 JSON dict ``d``; raises :class:`ModelError` naming the field."""
        path = cls.ROOT if path is None else path
        if not isinstance(d, dict):
            raise ModelError(path, f"must be an object, got {_show(d)}")
        known = _spec(cls)[1]
        values: Dict[str, Any] = {}
        for key, v in d.items():
            spec = known.get(key) if isinstance(key, str) else None
            if spec is None:
                raise ModelError(f"{path}.{key}", f"unknown field of {cls.__name__}")
            if spec.name in values:
                raise ModelError(f"{path}.{key}", "given twice (as lowerCamel and as the proto name)")
            if v is None:  # proto3 JSON: null means the default
                continue
            values[spec.name] = _read(spec, v, f"{path}.{spec.json}")
        return cls(**values)

    @classmethod
    def coerce(cls: Type[M], value: Any, path: Optional[str] = None) -> M:
        """``value`` itself if it is a ``cls``, else ``cls.from_dict(value)``: for functions that take either."""
        if isinstance(value, cls):
            return value
        return cls.from_dict(value, path)

    def to_dict(self) -> Dict[str, Any]:
        """The canonical proto3 JSON form: default-valued fields left out."""
        out: Dict[str, Any] = {}
        for spec in _spec(type(self))[0]:
            v = getattr(self, spec.name)
            if spec.map_of is not None:
                if v:
                    out[spec.json] = {k: _write(spec.map_of, x) for k, x in v.items()}
            elif spec.repeated:
                if v:
                    out[spec.json] = [_write(spec.kind, x) for x in v]
            elif not _is_default(spec.kind, v):
                out[spec.json] = _write(spec.kind, v)
        return out


class _Field(NamedTuple):
    name: str
    json: str
    kind: Any
    repeated: bool
    map_of: Any


_SPECS: Dict[type, Tuple[Tuple[_Field, ...], Dict[str, _Field]]] = {}


def _spec(cls: type) -> Tuple[Tuple[_Field, ...], Dict[str, _Field]]:
    """A message class's fields in order, and by both their JSON and proto names (computed once)."""
    spec = _SPECS.get(cls)
    if spec is None:
        order = tuple(
            _Field(f.name, _json_name(f.name), f.metadata["kind"], f.metadata["repeated"], f.metadata["map_of"])
            for f in fields(cls)
        )
        by_name = {f.json: f for f in order}
        by_name.update({f.name: f for f in order})
        spec = _SPECS[cls] = (order, by_name)
    return spec


def _read_one(kind: Any, v: Any, path: str) -> Any:
    if isinstance(kind, str):
        return _SCALARS[kind](v, path)
    if issubclass(kind, ProtoEnum):
        return kind.parse(v, path)
    return kind.from_dict(v, path)


def _read(f: "_Field", v: Any, path: str) -> Any:
    kind, map_of = f.kind, f.map_of
    if map_of is not None:
        if not isinstance(v, dict):
            raise ModelError(path, f"must be an object, got {_show(v)}")
        return {_string(k, f"{path}.{k}"): _read_one(map_of, x, f"{path}.{k}") for k, x in v.items()}
    if f.repeated:
        if not isinstance(v, list):
            raise ModelError(path, f"must be a list, got {_show(v)}")
        return tuple(_read_one(kind, x, f"{path}[{i}]") for i, x in enumerate(v))
    return _read_one(kind, v, path)


def _is_default(kind: Any, v: Any) -> bool:
    if kind == "double":  # protobuf keeps -0.0: only +0.0 is the default
        return v == 0.0 and math.copysign(1.0, v) > 0
    if isinstance(kind, str):
        return v == {"int32": 0, "bool": False, "string": ""}[kind]
    if issubclass(kind, ProtoEnum):
        return v.number == 0
    return v is None


def _write(kind: Any, v: Any) -> Any:
    if kind == "double":
        if math.isnan(v):
            return "NaN"
        if math.isinf(v):
            return "Infinity" if v > 0 else "-Infinity"
        return float(v)
    if isinstance(kind, str):
        return v
    if issubclass(kind, ProtoEnum):
        return v.value
    return v.to_dict()


# -- task.proto (the parts strategies use) -----------------------------------


@dataclass(frozen=True)
class Vec2(Message):
    """A point or vector (task units)."""

    ROOT: ClassVar[str] = "vec2"
    x: float = _f("double", 0.0)
    y: float = _f("double", 0.0)

    @property
    def xy(self) -> Tuple[float, float]:
        return (self.x, self.y)


@dataclass(frozen=True)
class Polygon(Message):
    """A simple polygon's vertices, in order."""

    ROOT: ClassVar[str] = "polygon"
    points: Tuple[Vec2, ...] = _f(Vec2, repeated=True)

    @property
    def coords(self) -> Tuple[Tuple[float, float], ...]:
        return tuple((p.x, p.y) for p in self.points)


# -- strategy.proto -----------------------------------------------------------


@dataclass(frozen=True)
class ExactPoint(Message):
    """A point with exact rational coordinates, as decimal or "p/q" strings."""

    ROOT: ClassVar[str] = "exactPoint"
    x: str = _f("string", "")
    y: str = _f("string", "")


@dataclass(frozen=True)
class Segment(Message):
    """A closed boundary segment a–b (with its exact end points when known)."""

    ROOT: ClassVar[str] = "segment"
    a: Optional[Vec2] = _f(Vec2)
    b: Optional[Vec2] = _f(Vec2)
    exact_a: Optional[ExactPoint] = _f(ExactPoint)
    exact_b: Optional[ExactPoint] = _f(ExactPoint)


@dataclass(frozen=True)
class Area(Message):
    """A polygon with holes."""

    ROOT: ClassVar[str] = "area"
    exterior: Optional[Polygon] = _f(Polygon)
    holes: Tuple[Polygon, ...] = _f(Polygon, repeated=True)


@dataclass(frozen=True)
class Region(Message):
    """A set of places: boundary intervals, corners and two-dimensional areas."""

    ROOT: ClassVar[str] = "region"
    intervals: Tuple[Segment, ...] = _f(Segment, repeated=True)
    corners: Tuple[Vec2, ...] = _f(Vec2, repeated=True)
    areas: Tuple[Area, ...] = _f(Area, repeated=True)
    exact_corners: Tuple[ExactPoint, ...] = _f(ExactPoint, repeated=True)


class PredicateKind(ProtoEnum):
    """Kind of termination predicate (LMT §3)."""

    UNSPECIFIED = ("PREDICATE_KIND_UNSPECIFIED", 0)
    STICK = ("PREDICATE_KIND_STICK", 1)
    POSITION = ("PREDICATE_KIND_POSITION", 2)
    VELOCITY = ("PREDICATE_KIND_VELOCITY", 3)
    TIME = ("PREDICATE_KIND_TIME", 4)


@dataclass(frozen=True)
class TerminationPredicate(Message):
    """When a motion ends: STICK is "observed speed below threshold × nominal speed for settle_time";
    POSITION is "the ball of ``ball_radius`` around the observation lies in ``goal``, or STICK";
    VELOCITY is "u · v* / nominal speed lies in [``velocity_min``, ``velocity_max``] for
    u = (cos ``velocity_axis``, sin ``velocity_axis``), once armed (the acceleration time has
    passed since the command), or STICK"."""

    ROOT: ClassVar[str] = "predicate"
    kind: PredicateKind = _f(PredicateKind)
    speed_threshold: float = _f("double", 0.0)
    settle_time: float = _f("double", 0.0)
    goal: Optional[Polygon] = _f(Polygon)
    max_duration: float = _f("double", 0.0)
    ball_radius: float = _f("double", 0.0)
    velocity_axis: float = _f("double", 0.0)
    velocity_min: float = _f("double", 0.0)
    velocity_max: float = _f("double", 0.0)


@dataclass(frozen=True)
class SafeInterval(Message):
    """Interval of commanded directions (radians) for which the region's motion still succeeds."""

    ROOT: ClassVar[str] = "safeInterval"
    lo: float = _f("double", 0.0)
    hi: float = _f("double", 0.0)


@dataclass(frozen=True)
class WitnessPiece(Message):
    """One convex piece of an inductive witness, with its rank (decreasing along every motion)."""

    ROOT: ClassVar[str] = "witnessPiece"
    rank: int = _f("int32", 0)
    points: Tuple[ExactPoint, ...] = _f(ExactPoint, repeated=True)
    absorbing: bool = _f("bool", False)


@dataclass(frozen=True)
class Witness(Message):
    """Untrusted evidence for a pre-image obligation; the checker verifies every piece."""

    ROOT: ClassVar[str] = "witness"
    pieces: Tuple[WitnessPiece, ...] = _f(WitnessPiece, repeated=True)


@dataclass(frozen=True)
class PolicyRegion(Message):
    """Where the observation falls, what to command: a direction and its termination predicate (or done)."""

    ROOT: ClassVar[str] = "policyRegion"
    observation: Tuple[Area, ...] = _f(Area, repeated=True)
    done: bool = _f("bool", False)
    direction: float = _f("double", 0.0)
    safe_interval: Optional[SafeInterval] = _f(SafeInterval)
    margin: float = _f("double", 0.0)
    predicate: Optional[TerminationPredicate] = _f(TerminationPredicate)
    consistent_cells: Tuple[int, ...] = _f("int32", repeated=True)
    witness: Optional[Witness] = _f(Witness)
    failed: bool = _f("bool", False)
    failure: str = _f("string", "")
    #: Level skipping: the motion ends in R^(l − 1 − skip_levels) (0: the level below).
    skip_levels: int = _f("int32", 0)


@dataclass(frozen=True)
class Level(Message):
    """Level l of the unrolled strategy: subgoal R^l and the policy that reaches R^(l-1) from it."""

    ROOT: ClassVar[str] = "level"
    level: int = _f("int32", 0)
    subgoal: Optional[Region] = _f(Region)
    policy: Tuple[PolicyRegion, ...] = _f(PolicyRegion, repeated=True)
    cells: Tuple[Region, ...] = _f(Region, repeated=True)
    #: Worst-case execution times the strategy states (0: none); the checker proves them or not.
    worst_case_seconds: float = _f("double", 0.0)
    worst_case_to_goal_seconds: float = _f("double", 0.0)


@dataclass(frozen=True)
class ModelAssumptions(Message):
    """The motion model the strategy was planned and proved for (docs/DESIGN.md §3)."""

    ROOT: ClassVar[str] = "assumptions"
    position_uncertainty: float = _f("double", 0.0)
    velocity_angle: float = _f("double", 0.0)
    friction: float = _f("double", 0.0)
    time_varying_error: bool = _f("bool", False)
    stop_speed_fraction: float = _f("double", 0.0)
    settle_time: float = _f("double", 0.0)
    cone_widening: float = _f("double", 0.0)
    ball_sides: int = _f("int32", 0)
    nominal_speed: float = _f("double", 0.0)
    acceleration_time: float = _f("double", 0.0)
    stop_speed_margin: float = _f("double", 0.0)
    control_period: float = _f("double", 0.0)


@dataclass(frozen=True)
class Strategy(Message):
    """A fine-motion strategy: LMT's recursive strategy unrolled into levels (docs/DESIGN.md §1)."""

    ROOT: ClassVar[str] = "strategy"
    format_version: str = _f("string", "")
    task_hash: str = _f("string", "")
    task_name: str = _f("string", "")
    assumptions: Optional[ModelAssumptions] = _f(ModelAssumptions)
    levels: Tuple[Level, ...] = _f(Level, repeated=True)
    goal: Optional[Region] = _f(Region)

    def uses_predicate(self, kind: PredicateKind) -> bool:
        """Whether some policy region's termination predicate is of ``kind``."""
        return any(p.predicate is not None and p.predicate.kind is kind for lv in self.levels for p in lv.policy)


# -- certificate.proto --------------------------------------------------------


class ObligationKind(ProtoEnum):
    """What an obligation states (docs/DESIGN.md §4)."""

    UNSPECIFIED = ("OBLIGATION_KIND_UNSPECIFIED", 0)
    COVERAGE = ("OBLIGATION_KIND_COVERAGE", 1)
    POLICY_TOTALITY = ("OBLIGATION_KIND_POLICY_TOTALITY", 2)
    PRE_IMAGE = ("OBLIGATION_KIND_PRE_IMAGE", 3)
    TERMINATION = ("OBLIGATION_KIND_TERMINATION", 4)
    RECOGNITION = ("OBLIGATION_KIND_RECOGNITION", 5)


class Verdict(ProtoEnum):
    """The checker's verdict on one obligation; only PROVED counts towards a certificate."""

    UNSPECIFIED = ("VERDICT_UNSPECIFIED", 0)
    PROVED = ("VERDICT_PROVED", 1)
    REFUTED = ("VERDICT_REFUTED", 2)
    UNKNOWN = ("VERDICT_UNKNOWN", 3)


class Method(ProtoEnum):
    """How a verdict was reached."""

    UNSPECIFIED = ("METHOD_UNSPECIFIED", 0)
    EXACT_RATIONAL = ("METHOD_EXACT_RATIONAL", 1)
    Z3_LRA = ("METHOD_Z3_LRA", 2)
    SIMULATION = ("METHOD_SIMULATION", 3)


@dataclass(frozen=True)
class Counterexample(Message):
    """A replayed run that violates an obligation."""

    ROOT: ClassVar[str] = "counterexample"
    start: Optional[Vec2] = _f(Vec2)
    error_history: Tuple[float, ...] = _f("double", repeated=True)
    observations: Tuple[Vec2, ...] = _f(Vec2, repeated=True)
    failure: str = _f("string", "")
    path: Tuple[Vec2, ...] = _f(Vec2, repeated=True)


@dataclass(frozen=True)
class Obligation(Message):
    """One proof obligation and the checker's verdict on it."""

    ROOT: ClassVar[str] = "obligation"
    kind: ObligationKind = _f(ObligationKind)
    level: int = _f("int32", 0)
    region: int = _f("int32", 0)
    verdict: Verdict = _f(Verdict)
    method: Method = _f(Method)
    seconds: float = _f("double", 0.0)
    detail: str = _f("string", "")
    counterexample: Optional[Counterexample] = _f(Counterexample)


@dataclass(frozen=True)
class FrictionRange(Message):
    """A closed range of friction coefficients."""

    ROOT: ClassVar[str] = "friction"
    min: float = _f("double", 0.0)
    max: float = _f("double", 0.0)


@dataclass(frozen=True)
class CertifiedTolerances(Message):
    """The tolerance set a certificate covers (docs/DESIGN.md §3.2)."""

    ROOT: ClassVar[str] = "tolerances"
    geometry: float = _f("double", 0.0)
    orientation: float = _f("double", 0.0)
    friction: Tuple[FrictionRange, ...] = _f(FrictionRange, repeated=True)


@dataclass(frozen=True)
class LevelRobustness(Message):
    """One level's robustness radius: extra position error its policy regions take."""

    ROOT: ClassVar[str] = "robustness"
    level: int = _f("int32", 0)
    radius: float = _f("double", 0.0)


@dataclass(frozen=True)
class RegionMargin(Message):
    """One policy region's margin, and whether the checker proved it (the widened cone)."""

    ROOT: ClassVar[str] = "margin"
    level: int = _f("int32", 0)
    region: int = _f("int32", 0)
    margin: float = _f("double", 0.0)
    verdict: Verdict = _f(Verdict)
    detail: str = _f("string", "")


@dataclass(frozen=True)
class LevelTime(Message):
    """One level's worst-case execution time, proved or not (docs/checker.md §1)."""

    ROOT: ClassVar[str] = "execution"
    level: int = _f("int32", 0)
    seconds: float = _f("double", 0.0)
    to_goal_seconds: float = _f("double", 0.0)
    nominal_speed: float = _f("double", 0.0)
    verdict: Verdict = _f(Verdict)
    detail: str = _f("string", "")
    stated_seconds: float = _f("double", 0.0)
    stated_to_goal_seconds: float = _f("double", 0.0)
    #: PROVED: the level's stated times are no shorter than the proved ones; UNSPECIFIED: none stated.
    stated: Verdict = _f(Verdict)


class Claim(ProtoEnum):
    """What a certificate proves of every execution (docs/DESIGN.md §3.7)."""

    UNSPECIFIED = ("CLAIM_UNSPECIFIED", 0)
    GOAL = ("CLAIM_GOAL", 1)
    GOAL_OR_RECOGNIZED_FAILURE = ("CLAIM_GOAL_OR_RECOGNIZED_FAILURE", 2)


@dataclass(frozen=True)
class Certificate(Message):
    """The independent checker's verdicts; ``certified`` only when every obligation is PROVED."""

    ROOT: ClassVar[str] = "certificate"
    format_version: str = _f("string", "")
    task_hash: str = _f("string", "")
    strategy_hash: str = _f("string", "")
    checker_version: str = _f("string", "")
    z3_version: str = _f("string", "")
    obligations: Tuple[Obligation, ...] = _f(Obligation, repeated=True)
    certified: bool = _f("bool", False)
    seconds: float = _f("double", 0.0)
    tolerances: Optional[CertifiedTolerances] = _f(CertifiedTolerances)
    robustness: Tuple[LevelRobustness, ...] = _f(LevelRobustness, repeated=True)
    claim: Claim = _f(Claim)
    margins: Tuple[RegionMargin, ...] = _f(RegionMargin, repeated=True)
    execution: Tuple[LevelTime, ...] = _f(LevelTime, repeated=True)

    def not_proved(self) -> Tuple[Obligation, ...]:
        """The obligations whose verdict is not PROVED."""
        return tuple(o for o in self.obligations if o.verdict is not Verdict.PROVED)


# -- planner.proto ------------------------------------------------------------


class PlanStatus(ProtoEnum):
    """Outcome of planning (OMPL's planner status)."""

    UNSPECIFIED = ("SYNTHESIS_STATUS_UNSPECIFIED", 0)
    EXACT_SOLUTION = ("SYNTHESIS_STATUS_EXACT_SOLUTION", 1)
    INFEASIBLE = ("SYNTHESIS_STATUS_INFEASIBLE", 2)
    TIMEOUT = ("SYNTHESIS_STATUS_TIMEOUT", 3)
    ABORTED = ("SYNTHESIS_STATUS_ABORTED", 4)
    #: A strategy was found, but the checker did not prove every obligation.
    UNCERTIFIED = ("SYNTHESIS_STATUS_UNCERTIFIED", 5)
    #: No guaranteed strategy within the limits; one that ends in the goal or a recognized failure.
    EDR_SOLUTION = ("SYNTHESIS_STATUS_EDR_SOLUTION", 6)


@dataclass(frozen=True)
class PlanProgress(Message):
    """One progress event of planning."""

    ROOT: ClassVar[str] = "progress"
    phase: str = _f("string", "")
    level: int = _f("int32", 0)
    cells: int = _f("int32", 0)
    directions: int = _f("int32", 0)
    elapsed_seconds: float = _f("double", 0.0)
    solver_seconds: float = _f("double", 0.0)
    message: str = _f("string", "")
    #: The phase's count: ``done`` of ``total`` (0: not known).
    done: int = _f("int32", 0)
    total: int = _f("int32", 0)


@dataclass(frozen=True)
class PlanResult(Message):
    """The result of planning a task (``SynthesisResult``)."""

    ROOT: ClassVar[str] = "result"
    status: PlanStatus = _f(PlanStatus)
    strategy: Optional[Strategy] = _f(Strategy)
    certificate: Optional[Certificate] = _f(Certificate)
    certified: bool = _f("bool", False)
    certification_detail: str = _f("string", "")
    motions: int = _f("int32", 0)
    reason: str = _f("string", "")
    infeasible_motions: Tuple[int, ...] = _f("int32", repeated=True)
    stats: Dict[str, float] = _f("double", map_of="double")
    task_hash: str = _f("string", "")


@dataclass(frozen=True)
class SimulatedFailure(Message):
    """One closed-loop run that did not reach the goal."""

    ROOT: ClassVar[str] = "failure"
    start: Optional[Vec2] = _f(Vec2)
    reason: str = _f("string", "")
    history: str = _f("string", "")
    path: Tuple[Vec2, ...] = _f(Vec2, repeated=True)


@dataclass(frozen=True)
class SimulationReport(Message):
    """Closed-loop Monte-Carlo execution of a strategy (``SimulateStrategyResponse``)."""

    ROOT: ClassVar[str] = "simulation"
    runs: int = _f("int32", 0)
    successes: int = _f("int32", 0)
    success_rate: float = _f("double", 0.0)
    mean_motions: float = _f("double", 0.0)
    mean_time: float = _f("double", 0.0)
    wall_seconds: float = _f("double", 0.0)
    failures: Tuple[SimulatedFailure, ...] = _f(SimulatedFailure, repeated=True)
    recognized_failures: int = _f("int32", 0)
    p99_motions: int = _f("int32", 0)
    max_motions: int = _f("int32", 0)
    p99_time: float = _f("double", 0.0)
    max_time: float = _f("double", 0.0)


@dataclass(frozen=True)
class PreimageResult(Message):
    """Strong and weak pre-images of a goal for one commanded direction (``ComputePreimageResponse``)."""

    ROOT: ClassVar[str] = "preimage"
    direction: float = _f("double", 0.0)
    strong: Tuple[Area, ...] = _f(Area, repeated=True)
    weak: Tuple[Area, ...] = _f(Area, repeated=True)
    strong_area: float = _f("double", 0.0)
    weak_area: float = _f("double", 0.0)
    start_area: float = _f("double", 0.0)
    covers_start: bool = _f("bool", False)


class ToleranceParameter(ProtoEnum):
    """A task parameter a tolerance design varies (``finemotion tolerance --vary`` names)."""

    UNSPECIFIED = ("TOLERANCE_PARAMETER_UNSPECIFIED", 0)
    POSITION = ("TOLERANCE_PARAMETER_POSITION", 1)
    VELOCITY_ANGLE = ("TOLERANCE_PARAMETER_VELOCITY_ANGLE", 2)
    FRICTION = ("TOLERANCE_PARAMETER_FRICTION", 3)
    GEOMETRY = ("TOLERANCE_PARAMETER_GEOMETRY", 4)
    ORIENTATION = ("TOLERANCE_PARAMETER_ORIENTATION", 5)

    @property
    def task_name(self) -> str:
        """The parameter's name in the task format and the CLI (``velocityAngle``)."""
        return _TOLERANCE_NAMES[self.name]

    @classmethod
    def of_task_name(cls, name: str) -> "ToleranceParameter":
        """The member of a task-format name (``"position"``); ValueError for any other."""
        for m in cls:
            if m is not cls.UNSPECIFIED and m.task_name == name:
                return m
        raise ValueError(f"unknown parameter {name!r}; one of {', '.join(_TOLERANCE_NAMES.values())}")


_TOLERANCE_NAMES = {
    "UNSPECIFIED": "",
    "POSITION": "position",
    "VELOCITY_ANGLE": "velocityAngle",
    "FRICTION": "friction",
    "GEOMETRY": "geometry",
    "ORIENTATION": "orientation",
}


class ToleranceSearch(ProtoEnum):
    """Which end of the feasible values a one-parameter search looks for (UNSPECIFIED: MAX)."""

    UNSPECIFIED = ("TOLERANCE_SEARCH_UNSPECIFIED", 0)
    MAX = ("TOLERANCE_SEARCH_MAX", 1)
    MIN = ("TOLERANCE_SEARCH_MIN", 2)


class ProbeOutcome(ProtoEnum):
    """Which side of the frontier a probe backs."""

    UNSPECIFIED = ("PROBE_OUTCOME_UNSPECIFIED", 0)
    CERTIFIED = ("PROBE_OUTCOME_CERTIFIED", 1)
    INFEASIBLE = ("PROBE_OUTCOME_INFEASIBLE", 2)
    UNBACKED = ("PROBE_OUTCOME_UNBACKED", 3)


@dataclass(frozen=True)
class ToleranceRange(Message):
    """A closed range of one parameter's values."""

    ROOT: ClassVar[str] = "range"
    lo: float = _f("double", 0.0)
    hi: float = _f("double", 0.0)


@dataclass(frozen=True)
class ToleranceProbe(Message):
    """One finished probe of a tolerance design: the task planned at one value."""

    ROOT: ClassVar[str] = "probe"
    values: Tuple[float, ...] = _f("double", repeated=True)
    status: PlanStatus = _f(PlanStatus)
    outcome: ProbeOutcome = _f(ProbeOutcome)
    motions: int = _f("int32", 0)
    seconds: float = _f("double", 0.0)
    reason: str = _f("string", "")


@dataclass(frozen=True)
class ToleranceDesignResult(Message):
    """The outcome of a tolerance design (``ToleranceDesignResult``): a bracket, or a grid."""

    ROOT: ClassVar[str] = "result"
    vary: Tuple[ToleranceParameter, ...] = _f(ToleranceParameter, repeated=True)
    find: ToleranceSearch = _f(ToleranceSearch)
    ranges: Tuple[ToleranceRange, ...] = _f(ToleranceRange, repeated=True)
    below: Optional[ToleranceProbe] = _f(ToleranceProbe)
    above: Optional[ToleranceProbe] = _f(ToleranceProbe)
    backed: bool = _f("bool", False)
    converged: bool = _f("bool", False)
    monotone: bool = _f("bool", False)
    stop: str = _f("string", "")
    unbacked: Tuple[float, ...] = _f("double", repeated=True)
    probes: Tuple[ToleranceProbe, ...] = _f(ToleranceProbe, repeated=True)
    below_result: Optional[PlanResult] = _f(PlanResult)
    above_result: Optional[PlanResult] = _f(PlanResult)
    x: Tuple[float, ...] = _f("double", repeated=True)
    y: Tuple[float, ...] = _f("double", repeated=True)
    cells: Tuple[ToleranceProbe, ...] = _f(ToleranceProbe, repeated=True)
    wall_seconds: float = _f("double", 0.0)

    def cell(self, i: int, j: int) -> ToleranceProbe:
        """The grid probe at ``(x[i], y[j])``."""
        return self.cells[j * len(self.x) + i]
