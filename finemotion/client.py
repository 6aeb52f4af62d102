"""The in-process Python API of finemotion: :class:`Planner`.

``Planner()`` starts the service in this process (an embedded server on a
free loopback port, its solver in worker processes) and ``Planner("host:port")``
talks to a running one; both run the same service code and return the same
typed results, :mod:`finemotion.model` objects whose enums print as names:

=====================================  ==========================================
call                                   returns
=====================================  ==========================================
:meth:`Planner.plan`                   :class:`~finemotion.model.PlanResult`
                                       (``progress`` gets :class:`~finemotion.model.PlanProgress`)
:meth:`Planner.verify`                 :class:`~finemotion.model.Certificate`
:meth:`Planner.simulate`               :class:`~finemotion.model.SimulationReport`
:meth:`Planner.preimage`               :class:`~finemotion.model.PreimageResult`
:meth:`Planner.design_tolerance`       :class:`~finemotion.model.ToleranceDesignResult`
                                       (``progress`` gets :class:`~finemotion.model.ToleranceProbe`)
:meth:`Planner.plan_stream`            the raw ``SynthesizeStrategyResponse`` messages
=====================================  ==========================================

A task is given as the ``finemotion.v1.Task`` message or its canonical JSON
dict (what ``json.load`` gives for a task file); a strategy as a
:class:`~finemotion.model.Strategy`, its JSON dict or the message.  Every
result has ``to_dict()``, its canonical proto3 JSON (what the service sends).
A failed call raises :class:`PlannerError` with the gRPC status code, the
server's message, and the field violations / exceeded limits it named.

Example
-------
A one-motion task planned by the embedded service (a few seconds):

>>> from finemotion import Planner, model
>>> task = {"name": "slot", "friction": 0.2,
...         "obstacles": [{"points": [{"x": -3, "y": -2}, {"x": 3, "y": -2}, {"x": 3, "y": 0},
...                                   {"x": 0.3, "y": 0}, {"x": 0.3, "y": -1}, {"x": -0.3, "y": -1},
...                                   {"x": -0.3, "y": 0}, {"x": -3, "y": 0}]}],
...         "workspace": {"min": {"x": -3, "y": -2}, "max": {"x": 3, "y": 2}},
...         "start": {"points": [{"x": -0.2, "y": 0.5}, {"x": 0.2, "y": 0.5},
...                              {"x": 0.2, "y": 1}, {"x": -0.2, "y": 1}]},
...         "goal": {"points": [{"x": -0.3, "y": -1}, {"x": 0.3, "y": -1},
...                             {"x": 0.3, "y": -0.8}, {"x": -0.3, "y": -0.8}]},
...         "uncertainty": {"position": 0.05, "velocityAngle": 0.1},
...         "options": {"maxMotions": 1, "directions": 8}}
>>> with Planner() as planner:
...     result = planner.plan(task)
...     report = planner.simulate(task, result.strategy, runs=20)
>>> result.status, result.certified, result.motions
(<PlanStatus.EXACT_SOLUTION: 'SYNTHESIS_STATUS_EXACT_SOLUTION'>, True, 1)
>>> isinstance(result.strategy, model.Strategy), result.certificate.not_proved()
(True, ())
>>> report.successes == report.runs == 20
True

A running server is reached the same way:

>>> with Planner("127.0.0.1:50051") as planner:   # doctest: +SKIP
...     print(planner.plan(task).status.name)
EXACT_SOLUTION
"""

from __future__ import annotations

import math
import time
from typing import Callable, Iterator, List, NamedTuple, Optional, Sequence, Tuple, Type, TypeVar, Union

import grpc
from google.protobuf import json_format
from google.protobuf.message import Message
from google.longrunning import operations_pb2_grpc
from google.longrunning import operations_proto_pb2 as operations_pb2
from google.protobuf import duration_pb2
from google.rpc import error_details_pb2, status_pb2
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_status import rpc_status

from finemotion import model
from finemotion.v1 import planner_pb2, planner_pb2_grpc, strategy_pb2, task_pb2

# The embedded server of Planner(); it runs the solver in worker processes
# only, so a client (embedded or remote) does not import the solver.
from finemotion.service.server import create_server

#: Deadline of a call when none is given (seconds).
DEFAULT_TIMEOUT = 120.0
#: Extra time a plan() call allows beyond the task's own time limit.
PLAN_MARGIN = 30.0
#: Largest message the client sends or accepts.
MAX_MESSAGE_BYTES = 64 * 1024 * 1024

TaskLike = Union[task_pb2.Task, dict]
StrategyLike = Union[model.Strategy, strategy_pb2.Strategy, dict]
PolygonLike = Union[model.Polygon, task_pb2.Polygon, dict]

M = TypeVar("M", bound=model.Message)


class FieldProblem(NamedTuple):
    """One field violation reported by the server (``google.rpc.BadRequest``)."""

    field: str
    description: str


class LimitProblem(NamedTuple):
    """One exceeded limit reported by the server (``google.rpc.QuotaFailure``)."""

    subject: str
    description: str


class PlannerError(Exception):
    """A call the server refused or could not complete.

    Attributes
    ----------
    code : grpc.StatusCode
        E.g. INVALID_ARGUMENT, RESOURCE_EXHAUSTED, DEADLINE_EXCEEDED, UNAVAILABLE.
    message : str
        The server's (or the channel's) message.
    violations : list of FieldProblem
        Field paths in the request (``task.start.points[3].x``) and reasons.
    limits : list of LimitProblem
        The limits exceeded (a fixed size limit: INVALID_ARGUMENT; the
        server's capacity or a request's memory budget: RESOURCE_EXHAUSTED).
    reason : str
        ``google.rpc.ErrorInfo.reason`` when the server sent one, e.g.
        ``LIMIT_EXCEEDED``, ``UNDECODABLE_REQUEST``, ``SERVER_BUSY``,
        ``MEMORY_BUDGET_EXCEEDED``, ``SHUTTING_DOWN``; ``metadata`` its map.
    """

    def __init__(self, code: grpc.StatusCode, message: str, violations=(), limits=(), reason: str = "", metadata=None):
        self.code = code
        self.message = message
        self.violations: List[FieldProblem] = list(violations)
        self.limits: List[LimitProblem] = list(limits)
        self.reason = reason
        self.metadata = dict(metadata or {})
        super().__init__(f"{code.name}: {message}")

    @classmethod
    def from_rpc_error(cls, error: grpc.RpcError) -> "PlannerError":
        code = error.code() if hasattr(error, "code") else grpc.StatusCode.UNKNOWN
        message = error.details() if hasattr(error, "details") else str(error)
        try:
            status = rpc_status.from_call(error)
        except ValueError:  # inconsistent status details; keep the plain message
            status = None
        return cls._with_details(code, message or "", status)

    @classmethod
    def from_status(cls, status: status_pb2.Status) -> "PlannerError":
        """The error of a ``google.rpc.Status`` (a long-running operation's ``error``)."""
        code = next((c for c in grpc.StatusCode if c.value[0] == status.code), grpc.StatusCode.UNKNOWN)
        return cls._with_details(code, status.message, status)

    @classmethod
    def _with_details(cls, code: grpc.StatusCode, message: str, status) -> "PlannerError":
        violations, limits = [], []
        reason, metadata = "", {}
        if status is not None:
            for detail in status.details:
                if detail.Is(error_details_pb2.BadRequest.DESCRIPTOR):
                    bad = error_details_pb2.BadRequest()
                    detail.Unpack(bad)
                    violations += [FieldProblem(v.field, v.description) for v in bad.field_violations]
                elif detail.Is(error_details_pb2.QuotaFailure.DESCRIPTOR):
                    quota = error_details_pb2.QuotaFailure()
                    detail.Unpack(quota)
                    limits += [LimitProblem(v.subject, v.description) for v in quota.violations]
                elif detail.Is(error_details_pb2.ErrorInfo.DESCRIPTOR):
                    info = error_details_pb2.ErrorInfo()
                    detail.Unpack(info)
                    reason, metadata = info.reason, dict(info.metadata)
        return cls(code, message, violations, limits, reason, metadata)


class PlanOperation(NamedTuple):
    """A long-running plan (:meth:`Planner.start_plan`) as the server last reported it.

    ``progress`` is the latest progress event (None before the first),
    ``result`` the plan's result once ``done`` without ``error``, ``error``
    what ended it otherwise (CANCELLED after :meth:`Planner.cancel_operation`,
    UNAVAILABLE when the server shut down, ...).
    """

    name: str
    done: bool
    progress: Optional[model.PlanProgress]
    result: Optional[model.PlanResult]
    error: Optional[PlannerError]


def _message(value, cls, what: str):
    if isinstance(value, cls):
        return value
    if isinstance(value, Message):
        raise TypeError(f"{what}: expected {cls.DESCRIPTOR.full_name}, got {value.DESCRIPTOR.full_name}")
    if isinstance(value, model.Message):
        value = value.to_dict()
    if isinstance(value, dict):
        try:
            return json_format.ParseDict(value, cls())
        except json_format.ParseError as e:
            raise PlannerError(grpc.StatusCode.INVALID_ARGUMENT, f"{what}: {e}", [FieldProblem(what, str(e))]) from None
    raise TypeError(
        f"{what}: expected a {cls.DESCRIPTOR.full_name} message, its model or its JSON dict, got {type(value).__name__}"
    )


def task_message(task: TaskLike) -> task_pb2.Task:
    """A ``Task`` message from a message or its canonical JSON dict."""
    return _message(task, task_pb2.Task, "task")


def strategy_message(strategy: StrategyLike) -> strategy_pb2.Strategy:
    """A ``Strategy`` message from a :class:`finemotion.model.Strategy`, a message or its JSON dict."""
    if isinstance(strategy, model.Message) and not isinstance(strategy, model.Strategy):
        raise TypeError(f"strategy: expected a finemotion.model.Strategy, got {type(strategy).__name__}")
    return _message(strategy, strategy_pb2.Strategy, "strategy")


def typed(msg: Message, cls: Type[M]) -> M:
    """The :mod:`finemotion.model` object of a response message (``cls`` mirrors its type).

    The conversion goes through the message's canonical proto3 JSON, which
    the model reads field for field.
    """
    return cls.from_dict(json_format.MessageToDict(msg))


def to_dict(value) -> dict:
    """The canonical proto3 JSON form of a message or a model object, as a dict."""
    if isinstance(value, model.Message):
        return value.to_dict()
    return json_format.MessageToDict(value)


class Planner:
    """Client of a finemotion service: an embedded one by default, or a running one.

    ``Planner()`` starts the service in this process, on a free loopback
    port, and stops it on :meth:`close`; ``Planner("host:50051")`` talks to a
    running server.  Both run the very same service code, so results, errors,
    limits, cancellation and time limits are the same.

    Parameters
    ----------
    target : str, optional
        ``host:port`` of the server; None (the default) for an embedded one.
    timeout : float, optional
        Default deadline of each call in seconds.  ``plan`` allows at least
        the task's own time limit plus a margin.
    channel : grpc.Channel, optional
        Use this channel instead of opening an insecure one to ``target``.
    config : finemotion.service.limits.ServiceConfig, optional
        Configuration of the embedded server (with ``target`` None only).
    """

    def __init__(
        self,
        target: Optional[str] = None,
        timeout: float = DEFAULT_TIMEOUT,
        channel: Optional[grpc.Channel] = None,
        config=None,
    ):
        if not (timeout > 0 and math.isfinite(timeout)):
            raise ValueError(f"timeout must be a positive number of seconds, got {timeout!r}")
        if config is not None and (target is not None or channel is not None):
            raise ValueError("config configures the embedded server: give it without target or channel")
        self._server = None
        if target is None and channel is None:
            self._server, port = create_server(0, config=config)
            target = f"127.0.0.1:{port}"
        self.target = target
        self.timeout = timeout
        self._own = channel is None
        self._channel = channel or grpc.insecure_channel(
            target,
            options=[
                ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
                ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
            ],
        )
        self._stub = planner_pb2_grpc.PlannerServiceStub(self._channel)
        self._operations = operations_pb2_grpc.OperationsStub(self._channel)

    # -- lifecycle -----------------------------------------------------------

    def close(self) -> None:
        if self._own:
            self._channel.close()
        if self._server is not None:
            self._server.stop(0).wait()
            self._server = None

    def __enter__(self) -> "Planner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def wait_until_ready(self, timeout: float = 10.0) -> None:
        """Block until the channel is connected; raises PlannerError(UNAVAILABLE)."""
        try:
            grpc.channel_ready_future(self._channel).result(timeout=timeout)
        except grpc.FutureTimeoutError:
            raise PlannerError(
                grpc.StatusCode.UNAVAILABLE, f"no server at {self.target} within {timeout:g} s"
            ) from None

    def health(self, service: str = "", timeout: float = 5.0) -> str:
        """The server's health status name (``SERVING``, ``NOT_SERVING``, ...)."""
        stub = health_pb2_grpc.HealthStub(self._channel)
        try:
            reply = stub.Check(health_pb2.HealthCheckRequest(service=service), timeout=timeout)
        except grpc.RpcError as e:
            raise PlannerError.from_rpc_error(e) from None
        return health_pb2.HealthCheckResponse.ServingStatus.Name(reply.status)

    # -- calls ---------------------------------------------------------------

    def _timeout(self, timeout: Optional[float]) -> float:
        return self.timeout if timeout is None else timeout

    def plan_stream(
        self,
        task: TaskLike,
        *,
        seed: int = 0,
        skip_certification: bool = False,
        edr: bool = False,
        timeout: Optional[float] = None,
    ) -> Iterator[planner_pb2.SynthesizeStrategyResponse]:
        """The raw SynthesizeStrategy stream: progress events, then the result, as protobuf messages.

        The escape hatch below :meth:`plan`, for callers that want the wire
        messages themselves (e.g. to forward them); :func:`typed` converts
        one.  Closing the iterator early cancels the call (and the server's work).
        """
        msg = task_message(task)
        if timeout is None:
            limit = msg.options.time_limit_seconds or 60.0
            timeout = max(self.timeout, limit + PLAN_MARGIN) if math.isfinite(limit) else self.timeout
        request = planner_pb2.SynthesizeStrategyRequest(
            task=msg, seed=seed, skip_certification=skip_certification, edr=edr
        )
        call = self._stub.SynthesizeStrategy(request, timeout=timeout)
        try:
            for response in call:
                yield response
        except grpc.RpcError as e:
            raise PlannerError.from_rpc_error(e) from None
        finally:
            call.cancel()  # a no-op once the stream has ended

    def plan(
        self,
        task: TaskLike,
        *,
        progress: Optional[Callable[[model.PlanProgress], None]] = None,
        seed: int = 0,
        skip_certification: bool = False,
        edr: bool = False,
        timeout: Optional[float] = None,
    ) -> model.PlanResult:
        """Plan a strategy; ``progress`` is called with each progress event.

        With ``edr``, when no guaranteed strategy exists the planner looks for
        one that ends in the goal or a recognized failure (status
        ``PlanStatus.EDR_SOLUTION``).

        Returns the final result (an infeasible task is a result with status
        ``PlanStatus.INFEASIBLE``, not an error; a task time limit reached is
        ``PlanStatus.TIMEOUT``).
        """
        stream = self.plan_stream(task, seed=seed, skip_certification=skip_certification, edr=edr, timeout=timeout)
        try:
            for response in stream:
                if response.HasField("progress"):
                    if progress is not None:
                        progress(typed(response.progress, model.PlanProgress))
                elif response.HasField("result"):
                    return typed(response.result, model.PlanResult)
        finally:
            stream.close()
        raise PlannerError(grpc.StatusCode.INTERNAL, "the server's stream ended without a result")

    # -- long-running plans ----------------------------------------------------

    def start_plan(self, task: TaskLike, *, seed: int = 0, skip_certification: bool = False, edr: bool = False) -> str:
        """Start a plan as a long-running operation and return its name at once.

        The plan runs on the server whatever happens to this client; any
        client may then ask for it by name (:meth:`operation`,
        :meth:`wait_operation`, :meth:`cancel_operation`).  An invalid task is
        refused here (PlannerError INVALID_ARGUMENT, as by :meth:`plan`).
        """
        request = planner_pb2.StartSynthesisRequest(
            task=task_message(task), seed=seed, skip_certification=skip_certification, edr=edr
        )
        return self._unary(self._stub.StartSynthesis, request, None).operation_name

    @staticmethod
    def _operation(op: operations_pb2.Operation) -> PlanOperation:
        progress = result = error = None
        if op.HasField("metadata"):
            meta = planner_pb2.SynthesisProgress()
            if op.metadata.Unpack(meta):
                progress = typed(meta, model.PlanProgress)
        if op.done and op.HasField("error"):
            error = PlannerError.from_status(op.error)
        elif op.done and op.HasField("response"):
            res = planner_pb2.SynthesisResult()
            if op.response.Unpack(res):
                result = typed(res, model.PlanResult)
        return PlanOperation(op.name, op.done, progress, result, error)

    def operation(self, name: str, *, timeout: Optional[float] = None) -> PlanOperation:
        """The operation ``name`` as it stands (PlannerError NOT_FOUND when the server has no such one)."""
        return self._operation(
            self._unary(self._operations.GetOperation, operations_pb2.GetOperationRequest(name=name), timeout)
        )

    def wait_operation(
        self, name: str, *, timeout: float, progress: Optional[Callable[[model.PlanProgress], None]] = None
    ) -> PlanOperation:
        """Wait up to ``timeout`` seconds for the operation to finish; it as it then stands.

        Waits in calls of at most a minute each (the server's bound on one
        WaitOperation), so a long wait survives nothing worse than a lost
        connection between two of them; ``progress`` gets the latest event
        after each.
        """
        end = time.monotonic() + timeout
        while True:
            left = max(0.0, end - time.monotonic())
            step = min(left, 55.0)
            request = operations_pb2.WaitOperationRequest(
                name=name, timeout=duration_pb2.Duration(seconds=int(step), nanos=int((step % 1) * 1e9))
            )
            op = self._operation(self._unary(self._operations.WaitOperation, request, step + 10.0))
            if progress is not None and op.progress is not None:
                progress(op.progress)
            if op.done or time.monotonic() >= end:
                return op

    def cancel_operation(self, name: str, *, timeout: Optional[float] = None) -> None:
        """Stop the operation's work; it then ends with CANCELLED."""
        self._unary(self._operations.CancelOperation, operations_pb2.CancelOperationRequest(name=name), timeout)

    def delete_operation(self, name: str, *, timeout: Optional[float] = None) -> None:
        """Forget a finished operation (FAILED_PRECONDITION while it runs)."""
        self._unary(self._operations.DeleteOperation, operations_pb2.DeleteOperationRequest(name=name), timeout)

    def operations(self, *, timeout: Optional[float] = None) -> List[PlanOperation]:
        """Every operation the server keeps, newest first."""
        out: List[PlanOperation] = []
        token = ""
        while True:
            reply = self._unary(
                self._operations.ListOperations, operations_pb2.ListOperationsRequest(page_token=token), timeout
            )
            out += [self._operation(op) for op in reply.operations]
            token = reply.next_page_token
            if not token:
                return out

    def preimage(
        self, task: TaskLike, direction: float, *, goal: Optional[PolygonLike] = None, timeout: Optional[float] = None
    ) -> model.PreimageResult:
        """Strong and weak pre-images of the goal (or ``goal``) for ``direction`` (radians)."""
        request = planner_pb2.ComputePreimageRequest(task=task_message(task), direction=float(direction))
        if goal is not None:
            request.goal.CopyFrom(_message(goal, task_pb2.Polygon, "goal"))
        return typed(self._unary(self._stub.ComputePreimage, request, timeout), model.PreimageResult)

    def verify(self, task: TaskLike, strategy: StrategyLike, *, timeout: Optional[float] = None) -> model.Certificate:
        """The independent checker's certificate for ``strategy``."""
        request = planner_pb2.VerifyStrategyRequest(task=task_message(task), strategy=strategy_message(strategy))
        return typed(self._unary(self._stub.VerifyStrategy, request, timeout).certificate, model.Certificate)

    def simulate(
        self,
        task: TaskLike,
        strategy: StrategyLike,
        runs: int = 100,
        *,
        seed: int = 0,
        timeout: Optional[float] = None,
        engine: str = "",
    ) -> model.SimulationReport:
        """Closed-loop Monte-Carlo execution: ``runs`` runs with ``seed`` in ``engine`` ("": built in)."""
        request = planner_pb2.SimulateStrategyRequest(
            task=task_message(task), strategy=strategy_message(strategy), runs=runs, seed=seed, engine=engine
        )
        return typed(self._unary(self._stub.SimulateStrategy, request, timeout), model.SimulationReport)

    def design_tolerance(
        self,
        task: TaskLike,
        vary: Union[str, model.ToleranceParameter, Sequence[Union[str, model.ToleranceParameter]]],
        *,
        find: Union[None, str, model.ToleranceSearch] = None,
        ranges: Optional[Sequence[Tuple[float, float]]] = None,
        precision: float = 0.0,
        max_motions: int = 0,
        max_probes: int = 0,
        grid: int = 0,
        probe_time_limit: float = 0.0,
        seed: int = 0,
        progress: Optional[Callable[[model.ToleranceProbe], None]] = None,
        timeout: Optional[float] = None,
    ) -> model.ToleranceDesignResult:
        """Tolerance design by the service: a frontier bracket (one parameter) or a grid (two).

        ``vary`` names the parameter(s) as the task format does
        (``"position"``, ``"velocityAngle"``, ``"friction"``, ``"geometry"``,
        ``"orientation"``) or as :class:`~finemotion.model.ToleranceParameter`;
        ``find`` is ``"max"`` (the default) or ``"min"`` (friction only);
        ``ranges`` one ``(lo, hi)`` per parameter (None: the defaults).  Zero
        for a number means the service's default (DesignToleranceRequest).
        ``progress`` is called with each probe as it finishes.  The probes run
        one after another on the server, within ``timeout`` (default: the
        planner's): about a second before it the server stops probing and
        answers with what it found; a probe that cannot stop in time ends
        the call DEADLINE_EXCEEDED.
        """
        names = [vary] if isinstance(vary, (str, model.ToleranceParameter)) else list(vary)
        params = [
            v if isinstance(v, model.ToleranceParameter) else model.ToleranceParameter.of_task_name(v) for v in names
        ]
        if find is None or isinstance(find, model.ToleranceSearch):
            search = find or model.ToleranceSearch.UNSPECIFIED
        elif find in ("max", "min"):
            search = model.ToleranceSearch.MAX if find == "max" else model.ToleranceSearch.MIN
        else:
            raise ValueError(f"find must be 'max' or 'min', got {find!r}")
        request = planner_pb2.DesignToleranceRequest(
            task=task_message(task),
            vary=[p.number for p in params],
            find=search.number,
            ranges=[planner_pb2.ToleranceRange(lo=float(lo), hi=float(hi)) for lo, hi in (ranges or ())],
            precision=precision,
            max_motions=max_motions,
            max_probes=max_probes,
            grid=grid,
            probe_time_limit_seconds=probe_time_limit,
            seed=seed,
        )
        call = self._stub.DesignTolerance(request, timeout=self._timeout(timeout))
        try:
            for response in call:
                if response.HasField("progress"):
                    if progress is not None:
                        progress(typed(response.progress, model.ToleranceProbe))
                elif response.HasField("result"):
                    return typed(response.result, model.ToleranceDesignResult)
        except grpc.RpcError as e:
            raise PlannerError.from_rpc_error(e) from None
        finally:
            call.cancel()  # a no-op once the stream has ended
        raise PlannerError(grpc.StatusCode.INTERNAL, "the server's stream ended without a result")

    def _unary(self, method, request, timeout):
        try:
            return method(request, timeout=self._timeout(timeout))
        except grpc.RpcError as e:
            raise PlannerError.from_rpc_error(e) from None
