from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Vec2(_message.Message):
    __slots__ = ("x", "y")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ...) -> None: ...

class Polygon(_message.Message):
    __slots__ = ("points",)
    POINTS_FIELD_NUMBER: _ClassVar[int]
    points: _containers.RepeatedCompositeFieldContainer[Vec2]
    def __init__(self, points: _Optional[_Iterable[_Union[Vec2, _Mapping]]] = ...) -> None: ...

class Obstacle(_message.Message):
    __slots__ = ("points", "friction", "friction_min", "friction_max")
    POINTS_FIELD_NUMBER: _ClassVar[int]
    FRICTION_FIELD_NUMBER: _ClassVar[int]
    FRICTION_MIN_FIELD_NUMBER: _ClassVar[int]
    FRICTION_MAX_FIELD_NUMBER: _ClassVar[int]
    points: _containers.RepeatedCompositeFieldContainer[Vec2]
    friction: float
    friction_min: float
    friction_max: float
    def __init__(self, points: _Optional[_Iterable[_Union[Vec2, _Mapping]]] = ..., friction: _Optional[float] = ..., friction_min: _Optional[float] = ..., friction_max: _Optional[float] = ...) -> None: ...

class Box(_message.Message):
    __slots__ = ("min", "max")
    MIN_FIELD_NUMBER: _ClassVar[int]
    MAX_FIELD_NUMBER: _ClassVar[int]
    min: Vec2
    max: Vec2
    def __init__(self, min: _Optional[_Union[Vec2, _Mapping]] = ..., max: _Optional[_Union[Vec2, _Mapping]] = ...) -> None: ...

class Uncertainty(_message.Message):
    __slots__ = ("position", "velocity_angle", "velocity_sensing", "speed_min")
    POSITION_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_ANGLE_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_SENSING_FIELD_NUMBER: _ClassVar[int]
    SPEED_MIN_FIELD_NUMBER: _ClassVar[int]
    position: float
    velocity_angle: float
    velocity_sensing: float
    speed_min: float
    def __init__(self, position: _Optional[float] = ..., velocity_angle: _Optional[float] = ..., velocity_sensing: _Optional[float] = ..., speed_min: _Optional[float] = ...) -> None: ...

class Tolerances(_message.Message):
    __slots__ = ("geometry", "orientation", "friction_min", "friction_max")
    GEOMETRY_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_FIELD_NUMBER: _ClassVar[int]
    FRICTION_MIN_FIELD_NUMBER: _ClassVar[int]
    FRICTION_MAX_FIELD_NUMBER: _ClassVar[int]
    geometry: float
    orientation: float
    friction_min: float
    friction_max: float
    def __init__(self, geometry: _Optional[float] = ..., orientation: _Optional[float] = ..., friction_min: _Optional[float] = ..., friction_max: _Optional[float] = ...) -> None: ...

class PlanningOptions(_message.Message):
    __slots__ = ("max_motions", "directions", "time_limit_seconds", "stop_speed_fraction", "settle_time", "min_margin", "acceleration_time", "time_constant", "stop_speed_margin", "prefer_velocity")
    MAX_MOTIONS_FIELD_NUMBER: _ClassVar[int]
    DIRECTIONS_FIELD_NUMBER: _ClassVar[int]
    TIME_LIMIT_SECONDS_FIELD_NUMBER: _ClassVar[int]
    STOP_SPEED_FRACTION_FIELD_NUMBER: _ClassVar[int]
    SETTLE_TIME_FIELD_NUMBER: _ClassVar[int]
    MIN_MARGIN_FIELD_NUMBER: _ClassVar[int]
    ACCELERATION_TIME_FIELD_NUMBER: _ClassVar[int]
    TIME_CONSTANT_FIELD_NUMBER: _ClassVar[int]
    STOP_SPEED_MARGIN_FIELD_NUMBER: _ClassVar[int]
    PREFER_VELOCITY_FIELD_NUMBER: _ClassVar[int]
    max_motions: int
    directions: int
    time_limit_seconds: float
    stop_speed_fraction: float
    settle_time: float
    min_margin: float
    acceleration_time: float
    time_constant: float
    stop_speed_margin: float
    prefer_velocity: bool
    def __init__(self, max_motions: _Optional[int] = ..., directions: _Optional[int] = ..., time_limit_seconds: _Optional[float] = ..., stop_speed_fraction: _Optional[float] = ..., settle_time: _Optional[float] = ..., min_margin: _Optional[float] = ..., acceleration_time: _Optional[float] = ..., time_constant: _Optional[float] = ..., stop_speed_margin: _Optional[float] = ..., prefer_velocity: bool = ...) -> None: ...

class Task(_message.Message):
    __slots__ = ("name", "description", "robot", "obstacles", "workspace", "start", "goal", "uncertainty", "friction", "options", "tolerances")
    NAME_FIELD_NUMBER: _ClassVar[int]
    DESCRIPTION_FIELD_NUMBER: _ClassVar[int]
    ROBOT_FIELD_NUMBER: _ClassVar[int]
    OBSTACLES_FIELD_NUMBER: _ClassVar[int]
    WORKSPACE_FIELD_NUMBER: _ClassVar[int]
    START_FIELD_NUMBER: _ClassVar[int]
    GOAL_FIELD_NUMBER: _ClassVar[int]
    UNCERTAINTY_FIELD_NUMBER: _ClassVar[int]
    FRICTION_FIELD_NUMBER: _ClassVar[int]
    OPTIONS_FIELD_NUMBER: _ClassVar[int]
    TOLERANCES_FIELD_NUMBER: _ClassVar[int]
    name: str
    description: str
    robot: Polygon
    obstacles: _containers.RepeatedCompositeFieldContainer[Obstacle]
    workspace: Box
    start: Polygon
    goal: Polygon
    uncertainty: Uncertainty
    friction: float
    options: PlanningOptions
    tolerances: Tolerances
    def __init__(self, name: _Optional[str] = ..., description: _Optional[str] = ..., robot: _Optional[_Union[Polygon, _Mapping]] = ..., obstacles: _Optional[_Iterable[_Union[Obstacle, _Mapping]]] = ..., workspace: _Optional[_Union[Box, _Mapping]] = ..., start: _Optional[_Union[Polygon, _Mapping]] = ..., goal: _Optional[_Union[Polygon, _Mapping]] = ..., uncertainty: _Optional[_Union[Uncertainty, _Mapping]] = ..., friction: _Optional[float] = ..., options: _Optional[_Union[PlanningOptions, _Mapping]] = ..., tolerances: _Optional[_Union[Tolerances, _Mapping]] = ...) -> None: ...
