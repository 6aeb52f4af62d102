from finemotion.v1 import task_pb2 as _task_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class ObligationKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    OBLIGATION_KIND_UNSPECIFIED: _ClassVar[ObligationKind]
    OBLIGATION_KIND_COVERAGE: _ClassVar[ObligationKind]
    OBLIGATION_KIND_POLICY_TOTALITY: _ClassVar[ObligationKind]
    OBLIGATION_KIND_PRE_IMAGE: _ClassVar[ObligationKind]
    OBLIGATION_KIND_TERMINATION: _ClassVar[ObligationKind]
    OBLIGATION_KIND_RECOGNITION: _ClassVar[ObligationKind]

class Verdict(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    VERDICT_UNSPECIFIED: _ClassVar[Verdict]
    VERDICT_PROVED: _ClassVar[Verdict]
    VERDICT_REFUTED: _ClassVar[Verdict]
    VERDICT_UNKNOWN: _ClassVar[Verdict]

class Method(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    METHOD_UNSPECIFIED: _ClassVar[Method]
    METHOD_EXACT_RATIONAL: _ClassVar[Method]
    METHOD_Z3_LRA: _ClassVar[Method]
    METHOD_SIMULATION: _ClassVar[Method]

class Claim(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    CLAIM_UNSPECIFIED: _ClassVar[Claim]
    CLAIM_GOAL: _ClassVar[Claim]
    CLAIM_GOAL_OR_RECOGNIZED_FAILURE: _ClassVar[Claim]
OBLIGATION_KIND_UNSPECIFIED: ObligationKind
OBLIGATION_KIND_COVERAGE: ObligationKind
OBLIGATION_KIND_POLICY_TOTALITY: ObligationKind
OBLIGATION_KIND_PRE_IMAGE: ObligationKind
OBLIGATION_KIND_TERMINATION: ObligationKind
OBLIGATION_KIND_RECOGNITION: ObligationKind
VERDICT_UNSPECIFIED: Verdict
VERDICT_PROVED: Verdict
VERDICT_REFUTED: Verdict
VERDICT_UNKNOWN: Verdict
METHOD_UNSPECIFIED: Method
METHOD_EXACT_RATIONAL: Method
METHOD_Z3_LRA: Method
METHOD_SIMULATION: Method
CLAIM_UNSPECIFIED: Claim
CLAIM_GOAL: Claim
CLAIM_GOAL_OR_RECOGNIZED_FAILURE: Claim

class Counterexample(_message.Message):
    __slots__ = ("start", "error_history", "observations", "failure", "path")
    START_FIELD_NUMBER: _ClassVar[int]
    ERROR_HISTORY_FIELD_NUMBER: _ClassVar[int]
    OBSERVATIONS_FIELD_NUMBER: _ClassVar[int]
    FAILURE_FIELD_NUMBER: _ClassVar[int]
    PATH_FIELD_NUMBER: _ClassVar[int]
    start: _task_pb2.Vec2
    error_history: _containers.RepeatedScalarFieldContainer[float]
    observations: _containers.RepeatedCompositeFieldContainer[_task_pb2.Vec2]
    failure: str
    path: _containers.RepeatedCompositeFieldContainer[_task_pb2.Vec2]
    def __init__(self, start: _Optional[_Union[_task_pb2.Vec2, _Mapping]] = ..., error_history: _Optional[_Iterable[float]] = ..., observations: _Optional[_Iterable[_Union[_task_pb2.Vec2, _Mapping]]] = ..., failure: _Optional[str] = ..., path: _Optional[_Iterable[_Union[_task_pb2.Vec2, _Mapping]]] = ...) -> None: ...

class Obligation(_message.Message):
    __slots__ = ("kind", "level", "region", "verdict", "method", "seconds", "detail", "counterexample")
    KIND_FIELD_NUMBER: _ClassVar[int]
    LEVEL_FIELD_NUMBER: _ClassVar[int]
    REGION_FIELD_NUMBER: _ClassVar[int]
    VERDICT_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    SECONDS_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    COUNTEREXAMPLE_FIELD_NUMBER: _ClassVar[int]
    kind: ObligationKind
    level: int
    region: int
    verdict: Verdict
    method: Method
    seconds: float
    detail: str
    counterexample: Counterexample
    def __init__(self, kind: _Optional[_Union[ObligationKind, str]] = ..., level: _Optional[int] = ..., region: _Optional[int] = ..., verdict: _Optional[_Union[Verdict, str]] = ..., method: _Optional[_Union[Method, str]] = ..., seconds: _Optional[float] = ..., detail: _Optional[str] = ..., counterexample: _Optional[_Union[Counterexample, _Mapping]] = ...) -> None: ...

class Certificate(_message.Message):
    __slots__ = ("format_version", "task_hash", "strategy_hash", "checker_version", "z3_version", "obligations", "certified", "seconds", "tolerances", "robustness", "claim", "margins", "execution")
    FORMAT_VERSION_FIELD_NUMBER: _ClassVar[int]
    TASK_HASH_FIELD_NUMBER: _ClassVar[int]
    STRATEGY_HASH_FIELD_NUMBER: _ClassVar[int]
    CHECKER_VERSION_FIELD_NUMBER: _ClassVar[int]
    Z3_VERSION_FIELD_NUMBER: _ClassVar[int]
    OBLIGATIONS_FIELD_NUMBER: _ClassVar[int]
    CERTIFIED_FIELD_NUMBER: _ClassVar[int]
    SECONDS_FIELD_NUMBER: _ClassVar[int]
    TOLERANCES_FIELD_NUMBER: _ClassVar[int]
    ROBUSTNESS_FIELD_NUMBER: _ClassVar[int]
    CLAIM_FIELD_NUMBER: _ClassVar[int]
    MARGINS_FIELD_NUMBER: _ClassVar[int]
    EXECUTION_FIELD_NUMBER: _ClassVar[int]
    format_version: str
    task_hash: str
    strategy_hash: str
    checker_version: str
    z3_version: str
    obligations: _containers.RepeatedCompositeFieldContainer[Obligation]
    certified: bool
    seconds: float
    tolerances: CertifiedTolerances
    robustness: _containers.RepeatedCompositeFieldContainer[LevelRobustness]
    claim: Claim
    margins: _containers.RepeatedCompositeFieldContainer[RegionMargin]
    execution: _containers.RepeatedCompositeFieldContainer[LevelTime]
    def __init__(self, format_version: _Optional[str] = ..., task_hash: _Optional[str] = ..., strategy_hash: _Optional[str] = ..., checker_version: _Optional[str] = ..., z3_version: _Optional[str] = ..., obligations: _Optional[_Iterable[_Union[Obligation, _Mapping]]] = ..., certified: bool = ..., seconds: _Optional[float] = ..., tolerances: _Optional[_Union[CertifiedTolerances, _Mapping]] = ..., robustness: _Optional[_Iterable[_Union[LevelRobustness, _Mapping]]] = ..., claim: _Optional[_Union[Claim, str]] = ..., margins: _Optional[_Iterable[_Union[RegionMargin, _Mapping]]] = ..., execution: _Optional[_Iterable[_Union[LevelTime, _Mapping]]] = ...) -> None: ...

class LevelTime(_message.Message):
    __slots__ = ("level", "seconds", "to_goal_seconds", "nominal_speed", "verdict", "detail", "stated_seconds", "stated_to_goal_seconds", "stated")
    LEVEL_FIELD_NUMBER: _ClassVar[int]
    SECONDS_FIELD_NUMBER: _ClassVar[int]
    TO_GOAL_SECONDS_FIELD_NUMBER: _ClassVar[int]
    NOMINAL_SPEED_FIELD_NUMBER: _ClassVar[int]
    VERDICT_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    STATED_SECONDS_FIELD_NUMBER: _ClassVar[int]
    STATED_TO_GOAL_SECONDS_FIELD_NUMBER: _ClassVar[int]
    STATED_FIELD_NUMBER: _ClassVar[int]
    level: int
    seconds: float
    to_goal_seconds: float
    nominal_speed: float
    verdict: Verdict
    detail: str
    stated_seconds: float
    stated_to_goal_seconds: float
    stated: Verdict
    def __init__(self, level: _Optional[int] = ..., seconds: _Optional[float] = ..., to_goal_seconds: _Optional[float] = ..., nominal_speed: _Optional[float] = ..., verdict: _Optional[_Union[Verdict, str]] = ..., detail: _Optional[str] = ..., stated_seconds: _Optional[float] = ..., stated_to_goal_seconds: _Optional[float] = ..., stated: _Optional[_Union[Verdict, str]] = ...) -> None: ...

class RegionMargin(_message.Message):
    __slots__ = ("level", "region", "margin", "verdict", "detail")
    LEVEL_FIELD_NUMBER: _ClassVar[int]
    REGION_FIELD_NUMBER: _ClassVar[int]
    MARGIN_FIELD_NUMBER: _ClassVar[int]
    VERDICT_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    level: int
    region: int
    margin: float
    verdict: Verdict
    detail: str
    def __init__(self, level: _Optional[int] = ..., region: _Optional[int] = ..., margin: _Optional[float] = ..., verdict: _Optional[_Union[Verdict, str]] = ..., detail: _Optional[str] = ...) -> None: ...

class LevelRobustness(_message.Message):
    __slots__ = ("level", "radius")
    LEVEL_FIELD_NUMBER: _ClassVar[int]
    RADIUS_FIELD_NUMBER: _ClassVar[int]
    level: int
    radius: float
    def __init__(self, level: _Optional[int] = ..., radius: _Optional[float] = ...) -> None: ...

class CertifiedTolerances(_message.Message):
    __slots__ = ("geometry", "orientation", "friction")
    GEOMETRY_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_FIELD_NUMBER: _ClassVar[int]
    FRICTION_FIELD_NUMBER: _ClassVar[int]
    geometry: float
    orientation: float
    friction: _containers.RepeatedCompositeFieldContainer[FrictionRange]
    def __init__(self, geometry: _Optional[float] = ..., orientation: _Optional[float] = ..., friction: _Optional[_Iterable[_Union[FrictionRange, _Mapping]]] = ...) -> None: ...

class FrictionRange(_message.Message):
    __slots__ = ("min", "max")
    MIN_FIELD_NUMBER: _ClassVar[int]
    MAX_FIELD_NUMBER: _ClassVar[int]
    min: float
    max: float
    def __init__(self, min: _Optional[float] = ..., max: _Optional[float] = ...) -> None: ...
