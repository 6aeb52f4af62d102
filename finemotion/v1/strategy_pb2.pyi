from finemotion.v1 import task_pb2 as _task_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class PredicateKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    PREDICATE_KIND_UNSPECIFIED: _ClassVar[PredicateKind]
    PREDICATE_KIND_STICK: _ClassVar[PredicateKind]
    PREDICATE_KIND_POSITION: _ClassVar[PredicateKind]
    PREDICATE_KIND_VELOCITY: _ClassVar[PredicateKind]
    PREDICATE_KIND_TIME: _ClassVar[PredicateKind]
PREDICATE_KIND_UNSPECIFIED: PredicateKind
PREDICATE_KIND_STICK: PredicateKind
PREDICATE_KIND_POSITION: PredicateKind
PREDICATE_KIND_VELOCITY: PredicateKind
PREDICATE_KIND_TIME: PredicateKind

class Segment(_message.Message):
    __slots__ = ("a", "b", "exact_a", "exact_b")
    A_FIELD_NUMBER: _ClassVar[int]
    B_FIELD_NUMBER: _ClassVar[int]
    EXACT_A_FIELD_NUMBER: _ClassVar[int]
    EXACT_B_FIELD_NUMBER: _ClassVar[int]
    a: _task_pb2.Vec2
    b: _task_pb2.Vec2
    exact_a: ExactPoint
    exact_b: ExactPoint
    def __init__(self, a: _Optional[_Union[_task_pb2.Vec2, _Mapping]] = ..., b: _Optional[_Union[_task_pb2.Vec2, _Mapping]] = ..., exact_a: _Optional[_Union[ExactPoint, _Mapping]] = ..., exact_b: _Optional[_Union[ExactPoint, _Mapping]] = ...) -> None: ...

class Area(_message.Message):
    __slots__ = ("exterior", "holes")
    EXTERIOR_FIELD_NUMBER: _ClassVar[int]
    HOLES_FIELD_NUMBER: _ClassVar[int]
    exterior: _task_pb2.Polygon
    holes: _containers.RepeatedCompositeFieldContainer[_task_pb2.Polygon]
    def __init__(self, exterior: _Optional[_Union[_task_pb2.Polygon, _Mapping]] = ..., holes: _Optional[_Iterable[_Union[_task_pb2.Polygon, _Mapping]]] = ...) -> None: ...

class Region(_message.Message):
    __slots__ = ("intervals", "corners", "areas", "exact_corners")
    INTERVALS_FIELD_NUMBER: _ClassVar[int]
    CORNERS_FIELD_NUMBER: _ClassVar[int]
    AREAS_FIELD_NUMBER: _ClassVar[int]
    EXACT_CORNERS_FIELD_NUMBER: _ClassVar[int]
    intervals: _containers.RepeatedCompositeFieldContainer[Segment]
    corners: _containers.RepeatedCompositeFieldContainer[_task_pb2.Vec2]
    areas: _containers.RepeatedCompositeFieldContainer[Area]
    exact_corners: _containers.RepeatedCompositeFieldContainer[ExactPoint]
    def __init__(self, intervals: _Optional[_Iterable[_Union[Segment, _Mapping]]] = ..., corners: _Optional[_Iterable[_Union[_task_pb2.Vec2, _Mapping]]] = ..., areas: _Optional[_Iterable[_Union[Area, _Mapping]]] = ..., exact_corners: _Optional[_Iterable[_Union[ExactPoint, _Mapping]]] = ...) -> None: ...

class TerminationPredicate(_message.Message):
    __slots__ = ("kind", "speed_threshold", "settle_time", "goal", "max_duration", "ball_radius", "velocity_axis", "velocity_min", "velocity_max")
    KIND_FIELD_NUMBER: _ClassVar[int]
    SPEED_THRESHOLD_FIELD_NUMBER: _ClassVar[int]
    SETTLE_TIME_FIELD_NUMBER: _ClassVar[int]
    GOAL_FIELD_NUMBER: _ClassVar[int]
    MAX_DURATION_FIELD_NUMBER: _ClassVar[int]
    BALL_RADIUS_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_AXIS_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_MIN_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_MAX_FIELD_NUMBER: _ClassVar[int]
    kind: PredicateKind
    speed_threshold: float
    settle_time: float
    goal: _task_pb2.Polygon
    max_duration: float
    ball_radius: float
    velocity_axis: float
    velocity_min: float
    velocity_max: float
    def __init__(self, kind: _Optional[_Union[PredicateKind, str]] = ..., speed_threshold: _Optional[float] = ..., settle_time: _Optional[float] = ..., goal: _Optional[_Union[_task_pb2.Polygon, _Mapping]] = ..., max_duration: _Optional[float] = ..., ball_radius: _Optional[float] = ..., velocity_axis: _Optional[float] = ..., velocity_min: _Optional[float] = ..., velocity_max: _Optional[float] = ...) -> None: ...

class SafeInterval(_message.Message):
    __slots__ = ("lo", "hi")
    LO_FIELD_NUMBER: _ClassVar[int]
    HI_FIELD_NUMBER: _ClassVar[int]
    lo: float
    hi: float
    def __init__(self, lo: _Optional[float] = ..., hi: _Optional[float] = ...) -> None: ...

class PolicyRegion(_message.Message):
    __slots__ = ("observation", "done", "direction", "safe_interval", "margin", "predicate", "consistent_cells", "witness", "failed", "failure", "skip_levels")
    OBSERVATION_FIELD_NUMBER: _ClassVar[int]
    DONE_FIELD_NUMBER: _ClassVar[int]
    DIRECTION_FIELD_NUMBER: _ClassVar[int]
    SAFE_INTERVAL_FIELD_NUMBER: _ClassVar[int]
    MARGIN_FIELD_NUMBER: _ClassVar[int]
    PREDICATE_FIELD_NUMBER: _ClassVar[int]
    CONSISTENT_CELLS_FIELD_NUMBER: _ClassVar[int]
    WITNESS_FIELD_NUMBER: _ClassVar[int]
    FAILED_FIELD_NUMBER: _ClassVar[int]
    FAILURE_FIELD_NUMBER: _ClassVar[int]
    SKIP_LEVELS_FIELD_NUMBER: _ClassVar[int]
    observation: _containers.RepeatedCompositeFieldContainer[Area]
    done: bool
    direction: float
    safe_interval: SafeInterval
    margin: float
    predicate: TerminationPredicate
    consistent_cells: _containers.RepeatedScalarFieldContainer[int]
    witness: Witness
    failed: bool
    failure: str
    skip_levels: int
    def __init__(self, observation: _Optional[_Iterable[_Union[Area, _Mapping]]] = ..., done: bool = ..., direction: _Optional[float] = ..., safe_interval: _Optional[_Union[SafeInterval, _Mapping]] = ..., margin: _Optional[float] = ..., predicate: _Optional[_Union[TerminationPredicate, _Mapping]] = ..., consistent_cells: _Optional[_Iterable[int]] = ..., witness: _Optional[_Union[Witness, _Mapping]] = ..., failed: bool = ..., failure: _Optional[str] = ..., skip_levels: _Optional[int] = ...) -> None: ...

class ExactPoint(_message.Message):
    __slots__ = ("x", "y")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    x: str
    y: str
    def __init__(self, x: _Optional[str] = ..., y: _Optional[str] = ...) -> None: ...

class WitnessPiece(_message.Message):
    __slots__ = ("rank", "points", "absorbing")
    RANK_FIELD_NUMBER: _ClassVar[int]
    POINTS_FIELD_NUMBER: _ClassVar[int]
    ABSORBING_FIELD_NUMBER: _ClassVar[int]
    rank: int
    points: _containers.RepeatedCompositeFieldContainer[ExactPoint]
    absorbing: bool
    def __init__(self, rank: _Optional[int] = ..., points: _Optional[_Iterable[_Union[ExactPoint, _Mapping]]] = ..., absorbing: bool = ...) -> None: ...

class Witness(_message.Message):
    __slots__ = ("pieces",)
    PIECES_FIELD_NUMBER: _ClassVar[int]
    pieces: _containers.RepeatedCompositeFieldContainer[WitnessPiece]
    def __init__(self, pieces: _Optional[_Iterable[_Union[WitnessPiece, _Mapping]]] = ...) -> None: ...

class Level(_message.Message):
    __slots__ = ("level", "subgoal", "policy", "cells", "worst_case_seconds", "worst_case_to_goal_seconds")
    LEVEL_FIELD_NUMBER: _ClassVar[int]
    SUBGOAL_FIELD_NUMBER: _ClassVar[int]
    POLICY_FIELD_NUMBER: _ClassVar[int]
    CELLS_FIELD_NUMBER: _ClassVar[int]
    WORST_CASE_SECONDS_FIELD_NUMBER: _ClassVar[int]
    WORST_CASE_TO_GOAL_SECONDS_FIELD_NUMBER: _ClassVar[int]
    level: int
    subgoal: Region
    policy: _containers.RepeatedCompositeFieldContainer[PolicyRegion]
    cells: _containers.RepeatedCompositeFieldContainer[Region]
    worst_case_seconds: float
    worst_case_to_goal_seconds: float
    def __init__(self, level: _Optional[int] = ..., subgoal: _Optional[_Union[Region, _Mapping]] = ..., policy: _Optional[_Iterable[_Union[PolicyRegion, _Mapping]]] = ..., cells: _Optional[_Iterable[_Union[Region, _Mapping]]] = ..., worst_case_seconds: _Optional[float] = ..., worst_case_to_goal_seconds: _Optional[float] = ...) -> None: ...

class ModelAssumptions(_message.Message):
    __slots__ = ("position_uncertainty", "velocity_angle", "friction", "time_varying_error", "stop_speed_fraction", "settle_time", "cone_widening", "ball_sides", "nominal_speed", "acceleration_time", "stop_speed_margin", "control_period")
    POSITION_UNCERTAINTY_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_ANGLE_FIELD_NUMBER: _ClassVar[int]
    FRICTION_FIELD_NUMBER: _ClassVar[int]
    TIME_VARYING_ERROR_FIELD_NUMBER: _ClassVar[int]
    STOP_SPEED_FRACTION_FIELD_NUMBER: _ClassVar[int]
    SETTLE_TIME_FIELD_NUMBER: _ClassVar[int]
    CONE_WIDENING_FIELD_NUMBER: _ClassVar[int]
    BALL_SIDES_FIELD_NUMBER: _ClassVar[int]
    NOMINAL_SPEED_FIELD_NUMBER: _ClassVar[int]
    ACCELERATION_TIME_FIELD_NUMBER: _ClassVar[int]
    STOP_SPEED_MARGIN_FIELD_NUMBER: _ClassVar[int]
    CONTROL_PERIOD_FIELD_NUMBER: _ClassVar[int]
    position_uncertainty: float
    velocity_angle: float
    friction: float
    time_varying_error: bool
    stop_speed_fraction: float
    settle_time: float
    cone_widening: float
    ball_sides: int
    nominal_speed: float
    acceleration_time: float
    stop_speed_margin: float
    control_period: float
    def __init__(self, position_uncertainty: _Optional[float] = ..., velocity_angle: _Optional[float] = ..., friction: _Optional[float] = ..., time_varying_error: bool = ..., stop_speed_fraction: _Optional[float] = ..., settle_time: _Optional[float] = ..., cone_widening: _Optional[float] = ..., ball_sides: _Optional[int] = ..., nominal_speed: _Optional[float] = ..., acceleration_time: _Optional[float] = ..., stop_speed_margin: _Optional[float] = ..., control_period: _Optional[float] = ...) -> None: ...

class Strategy(_message.Message):
    __slots__ = ("format_version", "task_hash", "task_name", "assumptions", "levels", "goal")
    FORMAT_VERSION_FIELD_NUMBER: _ClassVar[int]
    TASK_HASH_FIELD_NUMBER: _ClassVar[int]
    TASK_NAME_FIELD_NUMBER: _ClassVar[int]
    ASSUMPTIONS_FIELD_NUMBER: _ClassVar[int]
    LEVELS_FIELD_NUMBER: _ClassVar[int]
    GOAL_FIELD_NUMBER: _ClassVar[int]
    format_version: str
    task_hash: str
    task_name: str
    assumptions: ModelAssumptions
    levels: _containers.RepeatedCompositeFieldContainer[Level]
    goal: Region
    def __init__(self, format_version: _Optional[str] = ..., task_hash: _Optional[str] = ..., task_name: _Optional[str] = ..., assumptions: _Optional[_Union[ModelAssumptions, _Mapping]] = ..., levels: _Optional[_Iterable[_Union[Level, _Mapping]]] = ..., goal: _Optional[_Union[Region, _Mapping]] = ...) -> None: ...
