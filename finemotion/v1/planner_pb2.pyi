from finemotion.v1 import certificate_pb2 as _certificate_pb2
from finemotion.v1 import strategy_pb2 as _strategy_pb2
from finemotion.v1 import task_pb2 as _task_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class SynthesisStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SYNTHESIS_STATUS_UNSPECIFIED: _ClassVar[SynthesisStatus]
    SYNTHESIS_STATUS_EXACT_SOLUTION: _ClassVar[SynthesisStatus]
    SYNTHESIS_STATUS_INFEASIBLE: _ClassVar[SynthesisStatus]
    SYNTHESIS_STATUS_TIMEOUT: _ClassVar[SynthesisStatus]
    SYNTHESIS_STATUS_ABORTED: _ClassVar[SynthesisStatus]
    SYNTHESIS_STATUS_UNCERTIFIED: _ClassVar[SynthesisStatus]
    SYNTHESIS_STATUS_EDR_SOLUTION: _ClassVar[SynthesisStatus]

class ToleranceParameter(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TOLERANCE_PARAMETER_UNSPECIFIED: _ClassVar[ToleranceParameter]
    TOLERANCE_PARAMETER_POSITION: _ClassVar[ToleranceParameter]
    TOLERANCE_PARAMETER_VELOCITY_ANGLE: _ClassVar[ToleranceParameter]
    TOLERANCE_PARAMETER_FRICTION: _ClassVar[ToleranceParameter]
    TOLERANCE_PARAMETER_GEOMETRY: _ClassVar[ToleranceParameter]
    TOLERANCE_PARAMETER_ORIENTATION: _ClassVar[ToleranceParameter]

class ToleranceSearch(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TOLERANCE_SEARCH_UNSPECIFIED: _ClassVar[ToleranceSearch]
    TOLERANCE_SEARCH_MAX: _ClassVar[ToleranceSearch]
    TOLERANCE_SEARCH_MIN: _ClassVar[ToleranceSearch]

class ProbeOutcome(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    PROBE_OUTCOME_UNSPECIFIED: _ClassVar[ProbeOutcome]
    PROBE_OUTCOME_CERTIFIED: _ClassVar[ProbeOutcome]
    PROBE_OUTCOME_INFEASIBLE: _ClassVar[ProbeOutcome]
    PROBE_OUTCOME_UNBACKED: _ClassVar[ProbeOutcome]
SYNTHESIS_STATUS_UNSPECIFIED: SynthesisStatus
SYNTHESIS_STATUS_EXACT_SOLUTION: SynthesisStatus
SYNTHESIS_STATUS_INFEASIBLE: SynthesisStatus
SYNTHESIS_STATUS_TIMEOUT: SynthesisStatus
SYNTHESIS_STATUS_ABORTED: SynthesisStatus
SYNTHESIS_STATUS_UNCERTIFIED: SynthesisStatus
SYNTHESIS_STATUS_EDR_SOLUTION: SynthesisStatus
TOLERANCE_PARAMETER_UNSPECIFIED: ToleranceParameter
TOLERANCE_PARAMETER_POSITION: ToleranceParameter
TOLERANCE_PARAMETER_VELOCITY_ANGLE: ToleranceParameter
TOLERANCE_PARAMETER_FRICTION: ToleranceParameter
TOLERANCE_PARAMETER_GEOMETRY: ToleranceParameter
TOLERANCE_PARAMETER_ORIENTATION: ToleranceParameter
TOLERANCE_SEARCH_UNSPECIFIED: ToleranceSearch
TOLERANCE_SEARCH_MAX: ToleranceSearch
TOLERANCE_SEARCH_MIN: ToleranceSearch
PROBE_OUTCOME_UNSPECIFIED: ProbeOutcome
PROBE_OUTCOME_CERTIFIED: ProbeOutcome
PROBE_OUTCOME_INFEASIBLE: ProbeOutcome
PROBE_OUTCOME_UNBACKED: ProbeOutcome

class SynthesizeStrategyRequest(_message.Message):
    __slots__ = ("task", "seed", "skip_certification", "edr")
    TASK_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    SKIP_CERTIFICATION_FIELD_NUMBER: _ClassVar[int]
    EDR_FIELD_NUMBER: _ClassVar[int]
    task: _task_pb2.Task
    seed: int
    skip_certification: bool
    edr: bool
    def __init__(self, task: _Optional[_Union[_task_pb2.Task, _Mapping]] = ..., seed: _Optional[int] = ..., skip_certification: bool = ..., edr: bool = ...) -> None: ...

class SynthesisProgress(_message.Message):
    __slots__ = ("phase", "level", "cells", "directions", "elapsed_seconds", "solver_seconds", "message", "done", "total")
    PHASE_FIELD_NUMBER: _ClassVar[int]
    LEVEL_FIELD_NUMBER: _ClassVar[int]
    CELLS_FIELD_NUMBER: _ClassVar[int]
    DIRECTIONS_FIELD_NUMBER: _ClassVar[int]
    ELAPSED_SECONDS_FIELD_NUMBER: _ClassVar[int]
    SOLVER_SECONDS_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    DONE_FIELD_NUMBER: _ClassVar[int]
    TOTAL_FIELD_NUMBER: _ClassVar[int]
    phase: str
    level: int
    cells: int
    directions: int
    elapsed_seconds: float
    solver_seconds: float
    message: str
    done: int
    total: int
    def __init__(self, phase: _Optional[str] = ..., level: _Optional[int] = ..., cells: _Optional[int] = ..., directions: _Optional[int] = ..., elapsed_seconds: _Optional[float] = ..., solver_seconds: _Optional[float] = ..., message: _Optional[str] = ..., done: _Optional[int] = ..., total: _Optional[int] = ...) -> None: ...

class SynthesisResult(_message.Message):
    __slots__ = ("status", "strategy", "certificate", "certified", "certification_detail", "motions", "reason", "infeasible_motions", "stats", "task_hash")
    class StatsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    STATUS_FIELD_NUMBER: _ClassVar[int]
    STRATEGY_FIELD_NUMBER: _ClassVar[int]
    CERTIFICATE_FIELD_NUMBER: _ClassVar[int]
    CERTIFIED_FIELD_NUMBER: _ClassVar[int]
    CERTIFICATION_DETAIL_FIELD_NUMBER: _ClassVar[int]
    MOTIONS_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    INFEASIBLE_MOTIONS_FIELD_NUMBER: _ClassVar[int]
    STATS_FIELD_NUMBER: _ClassVar[int]
    TASK_HASH_FIELD_NUMBER: _ClassVar[int]
    status: SynthesisStatus
    strategy: _strategy_pb2.Strategy
    certificate: _certificate_pb2.Certificate
    certified: bool
    certification_detail: str
    motions: int
    reason: str
    infeasible_motions: _containers.RepeatedScalarFieldContainer[int]
    stats: _containers.ScalarMap[str, float]
    task_hash: str
    def __init__(self, status: _Optional[_Union[SynthesisStatus, str]] = ..., strategy: _Optional[_Union[_strategy_pb2.Strategy, _Mapping]] = ..., certificate: _Optional[_Union[_certificate_pb2.Certificate, _Mapping]] = ..., certified: bool = ..., certification_detail: _Optional[str] = ..., motions: _Optional[int] = ..., reason: _Optional[str] = ..., infeasible_motions: _Optional[_Iterable[int]] = ..., stats: _Optional[_Mapping[str, float]] = ..., task_hash: _Optional[str] = ...) -> None: ...

class SynthesizeStrategyResponse(_message.Message):
    __slots__ = ("progress", "result")
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    RESULT_FIELD_NUMBER: _ClassVar[int]
    progress: SynthesisProgress
    result: SynthesisResult
    def __init__(self, progress: _Optional[_Union[SynthesisProgress, _Mapping]] = ..., result: _Optional[_Union[SynthesisResult, _Mapping]] = ...) -> None: ...

class StartSynthesisRequest(_message.Message):
    __slots__ = ("task", "seed", "skip_certification", "edr")
    TASK_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    SKIP_CERTIFICATION_FIELD_NUMBER: _ClassVar[int]
    EDR_FIELD_NUMBER: _ClassVar[int]
    task: _task_pb2.Task
    seed: int
    skip_certification: bool
    edr: bool
    def __init__(self, task: _Optional[_Union[_task_pb2.Task, _Mapping]] = ..., seed: _Optional[int] = ..., skip_certification: bool = ..., edr: bool = ...) -> None: ...

class StartSynthesisResponse(_message.Message):
    __slots__ = ("operation_name",)
    OPERATION_NAME_FIELD_NUMBER: _ClassVar[int]
    operation_name: str
    def __init__(self, operation_name: _Optional[str] = ...) -> None: ...

class ComputePreimageRequest(_message.Message):
    __slots__ = ("task", "direction", "goal")
    TASK_FIELD_NUMBER: _ClassVar[int]
    DIRECTION_FIELD_NUMBER: _ClassVar[int]
    GOAL_FIELD_NUMBER: _ClassVar[int]
    task: _task_pb2.Task
    direction: float
    goal: _task_pb2.Polygon
    def __init__(self, task: _Optional[_Union[_task_pb2.Task, _Mapping]] = ..., direction: _Optional[float] = ..., goal: _Optional[_Union[_task_pb2.Polygon, _Mapping]] = ...) -> None: ...

class ComputePreimageResponse(_message.Message):
    __slots__ = ("direction", "strong", "weak", "strong_area", "weak_area", "start_area", "covers_start")
    DIRECTION_FIELD_NUMBER: _ClassVar[int]
    STRONG_FIELD_NUMBER: _ClassVar[int]
    WEAK_FIELD_NUMBER: _ClassVar[int]
    STRONG_AREA_FIELD_NUMBER: _ClassVar[int]
    WEAK_AREA_FIELD_NUMBER: _ClassVar[int]
    START_AREA_FIELD_NUMBER: _ClassVar[int]
    COVERS_START_FIELD_NUMBER: _ClassVar[int]
    direction: float
    strong: _containers.RepeatedCompositeFieldContainer[_strategy_pb2.Area]
    weak: _containers.RepeatedCompositeFieldContainer[_strategy_pb2.Area]
    strong_area: float
    weak_area: float
    start_area: float
    covers_start: bool
    def __init__(self, direction: _Optional[float] = ..., strong: _Optional[_Iterable[_Union[_strategy_pb2.Area, _Mapping]]] = ..., weak: _Optional[_Iterable[_Union[_strategy_pb2.Area, _Mapping]]] = ..., strong_area: _Optional[float] = ..., weak_area: _Optional[float] = ..., start_area: _Optional[float] = ..., covers_start: bool = ...) -> None: ...

class VerifyStrategyRequest(_message.Message):
    __slots__ = ("task", "strategy")
    TASK_FIELD_NUMBER: _ClassVar[int]
    STRATEGY_FIELD_NUMBER: _ClassVar[int]
    task: _task_pb2.Task
    strategy: _strategy_pb2.Strategy
    def __init__(self, task: _Optional[_Union[_task_pb2.Task, _Mapping]] = ..., strategy: _Optional[_Union[_strategy_pb2.Strategy, _Mapping]] = ...) -> None: ...

class VerifyStrategyResponse(_message.Message):
    __slots__ = ("certificate",)
    CERTIFICATE_FIELD_NUMBER: _ClassVar[int]
    certificate: _certificate_pb2.Certificate
    def __init__(self, certificate: _Optional[_Union[_certificate_pb2.Certificate, _Mapping]] = ...) -> None: ...

class SimulateStrategyRequest(_message.Message):
    __slots__ = ("task", "strategy", "runs", "seed", "engine")
    TASK_FIELD_NUMBER: _ClassVar[int]
    STRATEGY_FIELD_NUMBER: _ClassVar[int]
    RUNS_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    ENGINE_FIELD_NUMBER: _ClassVar[int]
    task: _task_pb2.Task
    strategy: _strategy_pb2.Strategy
    runs: int
    seed: int
    engine: str
    def __init__(self, task: _Optional[_Union[_task_pb2.Task, _Mapping]] = ..., strategy: _Optional[_Union[_strategy_pb2.Strategy, _Mapping]] = ..., runs: _Optional[int] = ..., seed: _Optional[int] = ..., engine: _Optional[str] = ...) -> None: ...

class SimulatedFailure(_message.Message):
    __slots__ = ("start", "reason", "history", "path")
    START_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    HISTORY_FIELD_NUMBER: _ClassVar[int]
    PATH_FIELD_NUMBER: _ClassVar[int]
    start: _task_pb2.Vec2
    reason: str
    history: str
    path: _containers.RepeatedCompositeFieldContainer[_task_pb2.Vec2]
    def __init__(self, start: _Optional[_Union[_task_pb2.Vec2, _Mapping]] = ..., reason: _Optional[str] = ..., history: _Optional[str] = ..., path: _Optional[_Iterable[_Union[_task_pb2.Vec2, _Mapping]]] = ...) -> None: ...

class SimulateStrategyResponse(_message.Message):
    __slots__ = ("runs", "successes", "success_rate", "mean_motions", "mean_time", "wall_seconds", "failures", "recognized_failures", "p99_motions", "max_motions", "p99_time", "max_time")
    RUNS_FIELD_NUMBER: _ClassVar[int]
    SUCCESSES_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_RATE_FIELD_NUMBER: _ClassVar[int]
    MEAN_MOTIONS_FIELD_NUMBER: _ClassVar[int]
    MEAN_TIME_FIELD_NUMBER: _ClassVar[int]
    WALL_SECONDS_FIELD_NUMBER: _ClassVar[int]
    FAILURES_FIELD_NUMBER: _ClassVar[int]
    RECOGNIZED_FAILURES_FIELD_NUMBER: _ClassVar[int]
    P99_MOTIONS_FIELD_NUMBER: _ClassVar[int]
    MAX_MOTIONS_FIELD_NUMBER: _ClassVar[int]
    P99_TIME_FIELD_NUMBER: _ClassVar[int]
    MAX_TIME_FIELD_NUMBER: _ClassVar[int]
    runs: int
    successes: int
    success_rate: float
    mean_motions: float
    mean_time: float
    wall_seconds: float
    failures: _containers.RepeatedCompositeFieldContainer[SimulatedFailure]
    recognized_failures: int
    p99_motions: int
    max_motions: int
    p99_time: float
    max_time: float
    def __init__(self, runs: _Optional[int] = ..., successes: _Optional[int] = ..., success_rate: _Optional[float] = ..., mean_motions: _Optional[float] = ..., mean_time: _Optional[float] = ..., wall_seconds: _Optional[float] = ..., failures: _Optional[_Iterable[_Union[SimulatedFailure, _Mapping]]] = ..., recognized_failures: _Optional[int] = ..., p99_motions: _Optional[int] = ..., max_motions: _Optional[int] = ..., p99_time: _Optional[float] = ..., max_time: _Optional[float] = ...) -> None: ...

class ToleranceRange(_message.Message):
    __slots__ = ("lo", "hi")
    LO_FIELD_NUMBER: _ClassVar[int]
    HI_FIELD_NUMBER: _ClassVar[int]
    lo: float
    hi: float
    def __init__(self, lo: _Optional[float] = ..., hi: _Optional[float] = ...) -> None: ...

class DesignToleranceRequest(_message.Message):
    __slots__ = ("task", "vary", "find", "ranges", "precision", "max_motions", "max_probes", "grid", "probe_time_limit_seconds", "seed")
    TASK_FIELD_NUMBER: _ClassVar[int]
    VARY_FIELD_NUMBER: _ClassVar[int]
    FIND_FIELD_NUMBER: _ClassVar[int]
    RANGES_FIELD_NUMBER: _ClassVar[int]
    PRECISION_FIELD_NUMBER: _ClassVar[int]
    MAX_MOTIONS_FIELD_NUMBER: _ClassVar[int]
    MAX_PROBES_FIELD_NUMBER: _ClassVar[int]
    GRID_FIELD_NUMBER: _ClassVar[int]
    PROBE_TIME_LIMIT_SECONDS_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    task: _task_pb2.Task
    vary: _containers.RepeatedScalarFieldContainer[ToleranceParameter]
    find: ToleranceSearch
    ranges: _containers.RepeatedCompositeFieldContainer[ToleranceRange]
    precision: float
    max_motions: int
    max_probes: int
    grid: int
    probe_time_limit_seconds: float
    seed: int
    def __init__(self, task: _Optional[_Union[_task_pb2.Task, _Mapping]] = ..., vary: _Optional[_Iterable[_Union[ToleranceParameter, str]]] = ..., find: _Optional[_Union[ToleranceSearch, str]] = ..., ranges: _Optional[_Iterable[_Union[ToleranceRange, _Mapping]]] = ..., precision: _Optional[float] = ..., max_motions: _Optional[int] = ..., max_probes: _Optional[int] = ..., grid: _Optional[int] = ..., probe_time_limit_seconds: _Optional[float] = ..., seed: _Optional[int] = ...) -> None: ...

class ToleranceProbe(_message.Message):
    __slots__ = ("values", "status", "outcome", "motions", "seconds", "reason")
    VALUES_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    OUTCOME_FIELD_NUMBER: _ClassVar[int]
    MOTIONS_FIELD_NUMBER: _ClassVar[int]
    SECONDS_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    values: _containers.RepeatedScalarFieldContainer[float]
    status: SynthesisStatus
    outcome: ProbeOutcome
    motions: int
    seconds: float
    reason: str
    def __init__(self, values: _Optional[_Iterable[float]] = ..., status: _Optional[_Union[SynthesisStatus, str]] = ..., outcome: _Optional[_Union[ProbeOutcome, str]] = ..., motions: _Optional[int] = ..., seconds: _Optional[float] = ..., reason: _Optional[str] = ...) -> None: ...

class ToleranceDesignResult(_message.Message):
    __slots__ = ("vary", "find", "ranges", "below", "above", "backed", "converged", "monotone", "stop", "unbacked", "probes", "below_result", "above_result", "x", "y", "cells", "wall_seconds")
    VARY_FIELD_NUMBER: _ClassVar[int]
    FIND_FIELD_NUMBER: _ClassVar[int]
    RANGES_FIELD_NUMBER: _ClassVar[int]
    BELOW_FIELD_NUMBER: _ClassVar[int]
    ABOVE_FIELD_NUMBER: _ClassVar[int]
    BACKED_FIELD_NUMBER: _ClassVar[int]
    CONVERGED_FIELD_NUMBER: _ClassVar[int]
    MONOTONE_FIELD_NUMBER: _ClassVar[int]
    STOP_FIELD_NUMBER: _ClassVar[int]
    UNBACKED_FIELD_NUMBER: _ClassVar[int]
    PROBES_FIELD_NUMBER: _ClassVar[int]
    BELOW_RESULT_FIELD_NUMBER: _ClassVar[int]
    ABOVE_RESULT_FIELD_NUMBER: _ClassVar[int]
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    CELLS_FIELD_NUMBER: _ClassVar[int]
    WALL_SECONDS_FIELD_NUMBER: _ClassVar[int]
    vary: _containers.RepeatedScalarFieldContainer[ToleranceParameter]
    find: ToleranceSearch
    ranges: _containers.RepeatedCompositeFieldContainer[ToleranceRange]
    below: ToleranceProbe
    above: ToleranceProbe
    backed: bool
    converged: bool
    monotone: bool
    stop: str
    unbacked: _containers.RepeatedScalarFieldContainer[float]
    probes: _containers.RepeatedCompositeFieldContainer[ToleranceProbe]
    below_result: SynthesisResult
    above_result: SynthesisResult
    x: _containers.RepeatedScalarFieldContainer[float]
    y: _containers.RepeatedScalarFieldContainer[float]
    cells: _containers.RepeatedCompositeFieldContainer[ToleranceProbe]
    wall_seconds: float
    def __init__(self, vary: _Optional[_Iterable[_Union[ToleranceParameter, str]]] = ..., find: _Optional[_Union[ToleranceSearch, str]] = ..., ranges: _Optional[_Iterable[_Union[ToleranceRange, _Mapping]]] = ..., below: _Optional[_Union[ToleranceProbe, _Mapping]] = ..., above: _Optional[_Union[ToleranceProbe, _Mapping]] = ..., backed: bool = ..., converged: bool = ..., monotone: bool = ..., stop: _Optional[str] = ..., unbacked: _Optional[_Iterable[float]] = ..., probes: _Optional[_Iterable[_Union[ToleranceProbe, _Mapping]]] = ..., below_result: _Optional[_Union[SynthesisResult, _Mapping]] = ..., above_result: _Optional[_Union[SynthesisResult, _Mapping]] = ..., x: _Optional[_Iterable[float]] = ..., y: _Optional[_Iterable[float]] = ..., cells: _Optional[_Iterable[_Union[ToleranceProbe, _Mapping]]] = ..., wall_seconds: _Optional[float] = ...) -> None: ...

class DesignToleranceResponse(_message.Message):
    __slots__ = ("progress", "result")
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    RESULT_FIELD_NUMBER: _ClassVar[int]
    progress: ToleranceProbe
    result: ToleranceDesignResult
    def __init__(self, progress: _Optional[_Union[ToleranceProbe, _Mapping]] = ..., result: _Optional[_Union[ToleranceDesignResult, _Mapping]] = ...) -> None: ...
