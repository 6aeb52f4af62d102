"""The ``finemotion.v1.PlannerService`` implementation.

Every RPC goes through the same steps, each of which can end it with a
status and exactly one log line:

1. *arrival*: the handler starts when the call starts; a call whose
   deadline has already passed is refused (DEADLINE_EXCEEDED), and so is
   any call while the server shuts down (UNAVAILABLE).  The request message
   must then arrive within ``ServiceConfig.request_arrival_seconds``, or the
   call is cancelled: a half-sent request holds a thread for a bounded time.
2. *decoding*: the handler reads the raw bytes itself, so that a message
   over ``max_message_bytes``, undecodable bytes and unknown fields are
   INVALID_ARGUMENT naming the problem (``google.rpc.BadRequest`` and
   ``ErrorInfo``), not gRPC's generic INTERNAL.
3. *validation* in the gRPC thread (cheap): task, strategy and their size
   limits (INVALID_ARGUMENT).
4. *admission* to the bounded :class:`~finemotion.service.pool.WorkerPool`
   (RESOURCE_EXHAUSTED when ``workers + max_queued`` requests are in).
5. *computation* in a killable child process (:mod:`finemotion.service.worker`) under
   the per-request memory budget; the RPC's end (deadline, cancellation,
   shutdown) kills the child at once.
"""

from __future__ import annotations

import functools
import importlib.util
import json
from concurrent import futures
import logging
import math
import os
import queue
import threading
import time
from typing import Callable, Dict, List, Optional, Tuple

import grpc
from google.protobuf import message as pb_message
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.unknown_fields import UnknownFieldSet
from google.rpc import status_pb2

from finemotion import engines, model, tolerancetask
from finemotion.executor import UnsupportedStrategy, check_supported
from finemotion.v1 import planner_pb2, task_pb2
from finemotion.core.mechanics import wrap
from finemotion.core.strategylimits import strategy_limit_violations
from finemotion.strategymodel import validate_strategy
from finemotion.taskmodel import FieldViolation, TaskValidationError, parse_task_json, task_from_proto, validate_task

from . import convert, worker
from .errors import RequestError, invalid, over_limit, prefixed, unavailable_checker
from .limits import ServiceConfig, format_bytes, task_limit_violations
from .operations import Operation, OperationStore
from .pool import WorkerPool
from .requestlog import RequestRecord, event

SERVICE_NAME = planner_pb2.DESCRIPTOR.services_by_name["PlannerService"].full_name
#: Runs of SimulateStrategy when the request leaves ``runs`` at 0.
DEFAULT_SIMULATION_RUNS = 100
CHECKER_MODULE = "finemotion.core.certify"
#: A termination this close to the deadline is the deadline (the client's
#: timer and the server's run a little apart).
DEADLINE_SLACK_SECONDS = 0.25

_DONE = object()
_CANCELLED = object()
_SHUTDOWN = object()

#: Method name -> (request message class, server-streaming response).
METHODS: Dict[str, Tuple[type, bool]] = {
    "SynthesizeStrategy": (planner_pb2.SynthesizeStrategyRequest, True),
    "ComputePreimage": (planner_pb2.ComputePreimageRequest, False),
    "VerifyStrategy": (planner_pb2.VerifyStrategyRequest, False),
    "SimulateStrategy": (planner_pb2.SimulateStrategyRequest, False),
    "DesignTolerance": (planner_pb2.DesignToleranceRequest, True),
    "StartSynthesis": (planner_pb2.StartSynthesisRequest, False),
}


#: What a unary handler returns when its RPC already ended (nobody reads it).
EMPTY_RESPONSES = {
    "StartSynthesis": planner_pb2.StartSynthesisResponse,
    "ComputePreimage": planner_pb2.ComputePreimageResponse,
    "VerifyStrategy": planner_pb2.VerifyStrategyResponse,
    "SimulateStrategy": planner_pb2.SimulateStrategyResponse,
}


def _with_request_violations(bad: list, load):
    """Run ``load()``; report the request's own field violations ``bad``
    together with the task's (one INVALID_ARGUMENT listing all of them)."""
    try:
        result = load()
    except RequestError as e:
        if bad and e.code == grpc.StatusCode.INVALID_ARGUMENT:
            raise RequestError(
                e.code, invalid(bad + e.violations).message, bad + e.violations, e.limits, e.reason, e.metadata
            ) from None
        raise
    if bad:
        raise invalid(bad)
    return result


class _Call:
    """Per-RPC state: the log record, the cancellation event and an inbox.

    The inbox receives progress reports from the worker, then ``_DONE``
    when the job has finished; ``_CANCELLED`` arrives when the RPC ends
    early (deadline, cancellation), ``_SHUTDOWN`` when the server's grace
    period is over.
    """

    def __init__(
        self, method: str, context: grpc.ServicerContext, arrival_seconds: float, max_seconds: float = math.inf
    ):
        self.method = method
        self.context = context
        self.record = RequestRecord(method, context.peer() or "")
        self.cancel = threading.Event()
        self.inbox: "queue.Queue" = queue.Queue()
        self.completed = False  # the handler produced its answer
        self.shutdown_reason: Optional[str] = None
        self.arrival_seconds = arrival_seconds
        self.arrival_timed_out = False
        self.receiving = False  # waiting for the request message
        remaining = context.time_remaining()
        self.expired_on_arrival = remaining is not None and remaining <= 0
        self.deadline = None if remaining is None else time.monotonic() + remaining
        #: The server's own bound (ServiceConfig.max_request_seconds).
        self.max_seconds = max_seconds
        self.server_deadline = time.monotonic() + max_seconds if math.isfinite(max_seconds) else None
        if not context.add_callback(self._terminated):
            self._terminated()

    def _terminated(self) -> None:
        self.note_early_end()
        self.cancel.set()
        self.inbox.put(_CANCELLED)

    def note_early_end(self) -> None:
        """Record why the RPC ended before the handler answered (if it did).

        Called from the termination callback and when the handler leaves:
        either may run first, and the log line must not say OK when the
        handler leaves before the callback has run.
        """
        if not self.completed:
            if self.shutdown_reason is not None:
                self.record.set_code("UNAVAILABLE", self.shutdown_reason)
            elif self.arrival_timed_out:
                self.record.set_code(
                    "CANCELLED",
                    f"the request message did not arrive within {self.arrival_seconds:g} s (request_arrival_seconds)",
                )
            elif self.deadline is not None and time.monotonic() >= self.deadline - DEADLINE_SLACK_SECONDS:
                self.record.set_code("DEADLINE_EXCEEDED", "client deadline exceeded")
            elif self.receiving:
                # gRPC does not tell the handler why; both look the same here.
                self.record.set_code(
                    "CANCELLED",
                    "the call ended before its request message arrived: "
                    "cancelled by the client, or refused by the transport as "
                    "larger than its limit (the client then saw "
                    "RESOURCE_EXHAUSTED)",
                )
            else:
                self.record.set_code("CANCELLED", "cancelled by the client")

    def stop_for_shutdown(self, reason: str) -> None:
        self.shutdown_reason = reason
        self.inbox.put(_SHUTDOWN)
        self.cancel.set()

    def time_left(self) -> float:
        return math.inf if self.deadline is None else self.deadline - time.monotonic()

    def work_deadline(self) -> Optional[float]:
        """When the work must stop: the client's deadline or the server's bound."""
        ends = [t for t in (self.deadline, self.server_deadline) if t is not None]
        return min(ends) if ends else None


class _Detached:
    """The context of an operation's work, which outlives the RPC that started it: no
    client deadline and no termination callback (CancelOperation and the server's
    shutdown stop it; the server's ``max_request_seconds`` bounds it)."""

    def __init__(self, peer: str):
        self._peer = peer

    def peer(self) -> str:
        return self._peer

    def time_remaining(self) -> None:
        return None

    def add_callback(self, callback) -> bool:
        return True


class ArrivalWatchdog:
    """Cancels calls whose request message has not arrived in time (one thread)."""

    def __init__(self):
        self._lock = threading.Condition()
        self._calls: Dict[_Call, float] = {}
        self._thread: Optional[threading.Thread] = None

    def watch(self, call: _Call) -> None:
        if not math.isfinite(call.arrival_seconds):
            return
        with self._lock:
            self._calls[call] = time.monotonic() + call.arrival_seconds
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, daemon=True, name="finemotion-arrival")
                self._thread.start()
            self._lock.notify()

    def unwatch(self, call: _Call) -> None:
        with self._lock:
            self._calls.pop(call, None)

    def _run(self) -> None:
        while True:
            with self._lock:
                while not self._calls:
                    self._lock.wait()
                now = time.monotonic()
                late = [c for c, t in self._calls.items() if t <= now]
                for c in late:
                    del self._calls[c]
                wait = min(self._calls.values(), default=now + 1) - now
            for c in late:
                c.arrival_timed_out = True
                c.context.cancel()
            if not late:
                with self._lock:
                    self._lock.wait(timeout=max(0.01, min(wait, 1.0)))


def unknown_field_paths(msg: pb_message.Message, path: str, out: List[FieldViolation], limit: int = 10) -> None:
    """Field violations for every unknown field in ``msg`` (at most ``limit``)."""
    if len(out) >= limit:
        return
    for f in UnknownFieldSet(msg):
        if len(out) >= limit:
            return
        out.append(FieldViolation(path, f"unknown field number {f.field_number} (not in {msg.DESCRIPTOR.full_name})"))
    for fd, value in msg.ListFields():
        if fd.type != FieldDescriptor.TYPE_MESSAGE:
            continue
        sub = f"{path}.{fd.name}" if path else fd.name
        if fd.message_type.GetOptions().map_entry:
            vfd = fd.message_type.fields_by_name["value"]
            if vfd.type == FieldDescriptor.TYPE_MESSAGE:
                for k, v in value.items():
                    unknown_field_paths(v, f"{sub}[{k!r}]", out, limit)
        elif fd.is_repeated:
            for i, v in enumerate(value):
                unknown_field_paths(v, f"{sub}[{i}]", out, limit)
        else:
            unknown_field_paths(value, sub, out, limit)


def _has_unknown_fields(msg: pb_message.Message) -> bool:
    stripped = type(msg)()
    stripped.CopyFrom(msg)
    stripped.DiscardUnknownFields()
    return stripped.ByteSize() != msg.ByteSize()


def _checker_available(name: str) -> Optional[str]:
    """None when the checker module ``name`` can be imported, else why not."""
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        return f"module {name} is not installed"
    return None


def _progress_message(item) -> planner_pb2.SynthesisProgress:
    phase, level, cells, directions, elapsed, solver_time, message, done, total = item
    return planner_pb2.SynthesisProgress(
        phase=phase,
        level=level,
        cells=cells,
        directions=directions,
        elapsed_seconds=elapsed,
        solver_seconds=solver_time,
        message=message,
        done=done,
        total=total,
    )


#: The synthesis stream sends a progress event at least this often (seconds):
#: when the planner has reported nothing new, the last report again, its
#: elapsed time brought up to date (docs/service.md).
HEARTBEAT_SECONDS = 0.5


class _ProgressBeat:
    """The progress items of one synthesis stream, and the repeats between them.

    :meth:`seen` passes on a report of the worker; :meth:`beat` is the last
    one again, its elapsed time brought up to date (before the first: phase
    "queued", the request waiting for or starting its worker).  Elapsed
    times never decrease along the stream (a report's is raised to the last
    repeat's, which differs from the worker's clock by the pipe's delay).
    """

    def __init__(self):
        self.started = time.monotonic()
        self.last = None
        self.at = self.started
        self.floor = 0.0

    def seen(self, item):
        phase, level, cells, directions, elapsed, solver_time, message, done, total = item
        item = (phase, level, cells, directions, max(elapsed, self.floor), solver_time, message, done, total)
        self.last, self.at, self.floor = item, time.monotonic(), item[4]
        return item

    def beat(self):
        now = time.monotonic()
        if self.last is None:
            item = ("queued", 0, 0, 0, now - self.started, 0.0, "waiting for a worker", 0, 0)
        else:
            phase, level, cells, directions, elapsed, solver_time, message, done, total = self.last
            item = (phase, level, cells, directions, elapsed + now - self.at, solver_time, message, done, total)
        self.floor = max(self.floor, item[4])
        return item


class PlannerServicer:
    """The planner RPCs as raw-bytes handlers (see the module docstring)."""

    def __init__(self, config: ServiceConfig, pool: WorkerPool):
        self.config = config
        self.limits = config.limits
        self.strategy_limits = config.strategy_limits
        self.pool = pool
        self._lock = threading.Lock()
        self._calls: set = set()
        self._refusing: Optional[str] = None
        self.watchdog = ArrivalWatchdog()
        #: Long-running plans (StartSynthesis; the Operations service reads them).
        self.operations = OperationStore(config.max_operations, config.operation_keep_seconds)

    # ------------------------------------------------------------------
    # Registration, lifecycle

    def add_to_server(self, server: grpc.Server) -> None:
        serialize = lambda m: m.SerializeToString()  # noqa: E731
        handlers = {}
        for name, (cls, streaming) in METHODS.items():
            if streaming:
                handlers[name] = grpc.stream_stream_rpc_method_handler(
                    functools.partial(self._streaming, name, cls),
                    request_deserializer=None,
                    response_serializer=serialize,
                )
            else:
                handlers[name] = grpc.stream_unary_rpc_method_handler(
                    functools.partial(self._unary, name, cls), request_deserializer=None, response_serializer=serialize
                )
        server.add_generic_rpc_handlers((grpc.method_handlers_generic_handler(SERVICE_NAME, handlers),))

    @property
    def active(self) -> int:
        """RPCs of this service whose handler has not returned yet."""
        with self._lock:
            return len(self._calls)

    def refuse_new(self, reason: str) -> None:
        """From now on, answer new calls UNAVAILABLE with ``reason``."""
        with self._lock:
            self._refusing = reason

    def stop_all(self, reason: str) -> int:
        """End every running call with UNAVAILABLE ``reason`` (its worker is killed)."""
        with self._lock:
            calls = [c for c in self._calls if not c.completed]  # answered ones are just leaving
        for call in calls:
            call.stop_for_shutdown(reason)
        return len(calls)

    def _enter(self, method: str, context) -> _Call:
        call = _Call(method, context, self.config.request_arrival_seconds, self.config.max_request_seconds)
        with self._lock:
            self._calls.add(call)
            refusing = self._refusing
        if call.expired_on_arrival:
            call.record.set_code("DEADLINE_EXCEEDED", "the deadline had passed when the request arrived")
        elif refusing is not None:
            call.record.set_code("UNAVAILABLE", refusing)
        return call

    def _leave(self, call: _Call) -> None:
        with self._lock:
            self._calls.discard(call)
        # The handler can leave before gRPC runs the termination callback.
        call.note_early_end()
        call.record.release()

    # ------------------------------------------------------------------
    # Arrival and decoding

    def _receive(self, call: _Call, requests, cls):
        """The decoded request, or None when the call ended before it arrived."""
        if call.expired_on_arrival:
            call.completed = True
            raise RequestError(
                grpc.StatusCode.DEADLINE_EXCEEDED,
                "the deadline had passed when the request arrived",
                reason="DEADLINE_ON_ARRIVAL",
            )
        if call.record.code == "UNAVAILABLE":
            raise RequestError(
                grpc.StatusCode.UNAVAILABLE, call.record.error or "the server is shutting down", reason="SHUTTING_DOWN"
            )
        self.watchdog.watch(call)
        call.receiving = True
        try:
            data = next(requests)
        except StopIteration:
            if call.arrival_timed_out or call.cancel.is_set():
                return None  # the stream ended because the call was cancelled (logged as such)
            raise RequestError(
                grpc.StatusCode.INVALID_ARGUMENT,
                "the call ended without a request message",
                [FieldViolation("request", "missing")],
                reason="MISSING_REQUEST",
            ) from None
        except grpc.RpcError:
            return None  # cancelled (logged as such)
        finally:
            self.watchdog.unwatch(call)
        call.receiving = False
        call.record.extra["request_bytes"] = len(data)
        limit = self.config.max_message_bytes
        if len(data) > limit:
            text = f"request of {len(data):,} bytes exceeds the limit max_message_bytes = {limit:,}"
            raise over_limit([("max_message_bytes", "request", text)])
        try:
            msg = cls.FromString(data)
        except pb_message.DecodeError as e:
            call.record.task_hash = convert.bytes_hash(data)
            raise RequestError(
                grpc.StatusCode.INVALID_ARGUMENT,
                f"the request is not a valid {cls.DESCRIPTOR.full_name} message: {e}",
                [FieldViolation("request", f"cannot be decoded as {cls.DESCRIPTOR.full_name}: {e}")],
                reason="UNDECODABLE_REQUEST",
            ) from None
        if _has_unknown_fields(msg):
            found: List[FieldViolation] = []
            unknown_field_paths(msg, "", found)
            if found:
                found = [FieldViolation(v.field or "request", v.description) for v in found]
                if msg.HasField("task") if "task" in cls.DESCRIPTOR.fields_by_name else False:
                    call.record.task_hash = convert.request_task_hash(msg.task)
                raise RequestError(
                    grpc.StatusCode.INVALID_ARGUMENT,
                    invalid(found, "request has unknown fields").message,
                    found,
                    reason="UNKNOWN_FIELDS",
                )
        return msg

    # ------------------------------------------------------------------
    # The handlers

    def _fail(self, call: _Call, context, e: Exception):
        call.completed = True
        if isinstance(e, RequestError):
            call.record.set_code(e.code.name, e.message)
            context.abort_with_status(e.status())
        call.record.set_code("INTERNAL", f"{type(e).__name__}: {e}")
        event("internal_error", logging.ERROR, method=call.method, exc_info=(type(e), e, e.__traceback__))
        context.abort(grpc.StatusCode.INTERNAL, f"internal error: {type(e).__name__}: {e}")

    def _unary(self, method: str, cls, requests, context):
        call = self._enter(method, context)
        try:
            request = self._receive(call, requests, cls)
            if request is None:
                return EMPTY_RESPONSES[method]()
            response = getattr(self, "_" + method)(call, request)
            if response is None:  # the RPC already ended; nobody reads this
                return EMPTY_RESPONSES[method]()
            call.completed = True
            return response
        except Exception as e:  # noqa: BLE001 - RequestError or a bug (INTERNAL)
            self._fail(call, context, e)
        finally:
            call.cancel.set()
            self._leave(call)

    def _streaming(self, method: str, cls, requests, context):
        call = self._enter(method, context)
        try:
            request = self._receive(call, requests, cls)
            if request is not None:
                yield from getattr(self, "_" + method)(call, request)
        except Exception as e:  # noqa: BLE001
            self._fail(call, context, e)
        finally:
            # Also reached when the stream is closed early: stop the work.
            call.cancel.set()
            self._leave(call)

    # ------------------------------------------------------------------
    # Shared plumbing

    def _task(self, call: _Call, request, goal: Optional[task_pb2.Polygon] = None):
        """Validate ``request.task`` (and a replacing goal) and convert it."""
        if not request.HasField("task"):
            raise invalid([FieldViolation("task", "required")])
        msg = request.task
        if goal is not None:
            msg = task_pb2.Task()
            msg.CopyFrom(request.task)
            msg.goal.CopyFrom(goal)
        rename = self._renamer(goal is not None)
        limits = [(name, rename(subject), text) for name, subject, text in task_limit_violations(msg, self.limits)]
        if limits:
            call.record.task_hash = convert.request_task_hash(msg)
            raise over_limit(limits)
        violations = rename_all(validate_task(msg, self.limits), rename)
        if violations:
            call.record.task_hash = convert.request_task_hash(msg)
            raise invalid(violations, "invalid task")
        task = task_from_proto(msg, self.limits)
        call.record.task_hash = convert.request_task_hash(msg, task)
        return msg, task, rename

    @staticmethod
    def _renamer(goal_in_request: bool) -> Callable[[str], str]:
        def rename(field: str) -> str:
            if goal_in_request and (field == "goal" or field.startswith("goal.")):
                return field
            return prefixed([FieldViolation(field, "")], "task")[0].field

        return rename

    def _compute(self, call: _Call, kind: str, payload: dict, rename, on_progress=None):
        """Run job ``kind`` in a worker process; the serialized answer, or None
        if the RPC ended first.  Blocks until the worker has stopped."""
        record = call.record
        payload = dict(payload, deadline=call.work_deadline())
        # A Ray driver maps the cluster's object store: the budget bounds the work, which runs on
        # the cluster under its own limits (ServiceConfig.ray).
        budget = 0 if payload.get("ray") else self.config.request_memory_bytes

        def job():
            record.worker_start = time.monotonic()
            try:
                outcome = worker.run(
                    kind,
                    payload,
                    memory_bytes=budget,
                    cancel=call.cancel,
                    deadline=call.server_deadline,
                    on_message=(lambda item: call.inbox.put(item)) if on_progress else None,
                )
            except worker.WorkerFailed as e:
                record.extra["worker_peak_rss_mib"] = round(e.peak_rss_bytes / 2**20, 1)
                record.extra["worker_error"] = f"{e.kind}: {e.message}"
                raise
            except BaseException as e:
                record.extra["worker_error"] = f"{type(e).__name__}: {e}"
                raise
            else:
                record.extra["worker_peak_rss_mib"] = round(outcome.peak_rss_bytes / 2**20, 1)
                if outcome.stopped:
                    record.extra["worker_killed"] = True
                return outcome
            finally:
                record.worker_end = time.monotonic()

        future = self.pool.submit(job, call.cancel)
        record.hold()
        future.add_done_callback(lambda f: (record.release(), call.inbox.put(_DONE)))
        while True:
            item = call.inbox.get()
            if item is _DONE or future.done():
                break
            if item is _SHUTDOWN or item is _CANCELLED:
                # Not started yet: it never will.  Running: its worker is
                # being killed; wait for it so that the request is answered
                # (and logged) with its memory released.
                if not future.cancel():
                    futures.wait([future])
                break
            if on_progress is not None:
                on_progress(item)
        if call.shutdown_reason is not None:
            raise RequestError(grpc.StatusCode.UNAVAILABLE, call.shutdown_reason, reason="SHUTTING_DOWN")
        if future.cancelled():
            return None
        try:
            outcome = future.result()
        except worker.WorkerFailed as e:
            raise self._worker_error(e, rename) from None
        if outcome is not None and outcome.timed_out and not call.cancel.is_set():
            text = (
                f"the request ran longer than the server's limit of {call.max_seconds:g} s per request "
                f"(ServiceConfig.max_request_seconds, --max-request-seconds)"
            )
            raise RequestError(
                grpc.StatusCode.DEADLINE_EXCEEDED,
                text,
                limits=[("max_request_seconds", "request", text)],
                reason="SERVER_TIME_LIMIT",
            )
        if outcome is None or outcome.stopped:
            if call.shutdown_reason is not None:
                raise RequestError(grpc.StatusCode.UNAVAILABLE, call.shutdown_reason, reason="SHUTTING_DOWN")
            return None
        return outcome.value

    def _worker_error(self, e: "worker.WorkerFailed", rename) -> Exception:
        if e.kind == "invalid":
            return invalid(rename_all([FieldViolation(f, d) for f, d in e.payload], rename), "invalid task")
        if e.kind == "memory":
            budget = self.config.request_memory_bytes
            text = (
                f"per-request memory budget of {format_bytes(budget)} (ServiceConfig.request_memory_bytes, "
                f"--request-memory) exceeded"
            )
            return RequestError(
                grpc.StatusCode.RESOURCE_EXHAUSTED,
                f"{text}: {e.message}",
                limits=[("request_memory_bytes", "request", text)],
                reason="MEMORY_BUDGET_EXCEEDED",
                metadata={"request_memory_bytes": str(budget)},
            )
        if e.kind == "unavailable":
            return RequestError(grpc.StatusCode.UNAVAILABLE, e.message, reason="RAY_UNAVAILABLE")
        if e.kind == "crash":
            return RuntimeError(e.message)
        return RuntimeError(f"{e.message}\n{e.detail}" if e.detail else e.message)

    def _strategy(self, call: _Call, request) -> dict:
        """The request's strategy, checked (limits, structure), as the proto3 JSON dict the core reads."""
        if not request.HasField("strategy"):
            raise invalid(validate_strategy(None), "invalid strategy")
        levels = request.strategy.levels
        sl = self.strategy_limits
        # Refuse the obviously oversized before converting the message.
        quick = (
            [
                (
                    "max_levels",
                    "strategy.levels",
                    f"number of levels {len(levels):,} exceeds the limit max_levels = {sl.max_levels:,}",
                )
            ]
            if len(levels) > sl.max_levels
            else []
        )
        quick += [
            (
                "max_regions_per_level",
                f"strategy.levels[{i}].policy",
                f"number of policy regions {len(lv.policy):,} exceeds the limit "
                f"max_regions_per_level = {sl.max_regions_per_level:,}",
            )
            for i, lv in enumerate(levels)
            if len(lv.policy) > sl.max_regions_per_level
        ][:10]
        if quick:
            raise over_limit(quick)
        data = convert.to_dict(request.strategy)
        limits = strategy_limit_violations(data, sl)
        if limits:
            raise over_limit(limits)
        # The dict of a message always reads: the model mirrors the message.
        violations = validate_strategy(model.Strategy.from_dict(data))
        if violations:
            raise invalid(violations, "invalid strategy")
        return data

    def _task_and_strategy(self, call: _Call, request):
        errors: List[FieldViolation] = []
        limits: list = []
        task = rename = strategy = None
        for load in (lambda: self._task(call, request), lambda: self._strategy(call, request)):
            try:
                got = load()
            except RequestError as e:
                if e.code != grpc.StatusCode.INVALID_ARGUMENT:
                    raise
                errors.extend(e.violations)
                limits.extend(e.limits)
                continue
            if isinstance(got, tuple):
                _, task, rename = got
            else:
                strategy = got
        if limits:
            raise RequestError(
                grpc.StatusCode.INVALID_ARGUMENT, over_limit(limits).message, errors, limits, "LIMIT_EXCEEDED"
            )
        if errors:
            raise invalid(errors)
        return task, rename, strategy

    # ------------------------------------------------------------------
    # SynthesizeStrategy

    def _SynthesizeStrategy(self, call: _Call, request):
        _, task, rename = self._task(call, request)
        payload = self._synthesis_payload(task, request)
        response = yield from self._relay(
            call,
            "synthesize",
            payload,
            rename,
            lambda item: planner_pb2.SynthesizeStrategyResponse(progress=_progress_message(item)),
            heartbeat=_ProgressBeat(),
        )
        if response is None:
            return
        result = planner_pb2.SynthesisResult.FromString(response)
        call.record.result = convert.status_name(result.status)
        call.completed = True
        yield planner_pb2.SynthesizeStrategyResponse(result=result)

    def _synthesis_payload(self, task, request) -> dict:
        return {
            "task": task,
            "seed": request.seed,
            "skip_certification": request.skip_certification,
            "edr": request.edr,
            "checker": CHECKER_MODULE,
        }

    # ------------------------------------------------------------------
    # StartSynthesis: the same plan as a long-running operation

    def _StartSynthesis(self, call: _Call, request):
        _, task, rename = self._task(call, request)
        work = _Call(
            "StartSynthesis.operation",
            _Detached(call.context.peer() or ""),
            self.config.request_arrival_seconds,
            self.config.max_request_seconds,
        )

        def cancel() -> None:
            work.cancel.set()
            work.inbox.put(_CANCELLED)

        op = self.operations.create("SynthesizeStrategy", cancel)
        work.record.task_hash = call.record.task_hash
        work.record.extra["operation"] = op.name
        call.record.extra["operation"] = op.name
        with self._lock:
            self._calls.add(work)
        threading.Thread(
            target=self._operate,
            args=(op, work, self._synthesis_payload(task, request), rename),
            daemon=True,
            name="finemotion-operation",
        ).start()
        return planner_pb2.StartSynthesisResponse(operation_name=op.name)

    def _operate(self, op: Operation, work: _Call, payload: dict, rename) -> None:
        """Run an operation's plan to its end and record the outcome in ``op``."""
        try:
            response = self._compute(
                work,
                "synthesize",
                payload,
                rename,
                on_progress=lambda item: op.report(_progress_message(item)),
            )
            if response is None:
                text = "cancelled (CancelOperation)"
                work.record.set_code("CANCELLED", text)
                op.finish(error=status_pb2.Status(code=grpc.StatusCode.CANCELLED.value[0], message=text))
            else:
                result = planner_pb2.SynthesisResult.FromString(response)
                work.record.result = convert.status_name(result.status)
                op.finish(response=result)
        except RequestError as e:
            work.record.set_code(e.code.name, e.message)
            op.finish(error=e.status_proto())
        except Exception as e:  # noqa: BLE001 - a bug: the operation says so (INTERNAL)
            work.record.set_code("INTERNAL", f"{type(e).__name__}: {e}")
            event("internal_error", logging.ERROR, method=work.method, exc_info=(type(e), e, e.__traceback__))
            text = f"internal error: {type(e).__name__}: {e}"
            op.finish(error=status_pb2.Status(code=grpc.StatusCode.INTERNAL.value[0], message=text))
        finally:
            work.completed = True  # its code is set: the log line must not say it was cut short
            work.cancel.set()
            self._leave(work)

    def _relay(self, call: _Call, kind: str, payload: dict, rename, progress_response, heartbeat=None):
        """Run job ``kind`` and yield ``progress_response(item)`` for each progress item;
        returns the job's serialized answer (None if the RPC ended first).

        With ``heartbeat`` (a :class:`_ProgressBeat`) every item passes through
        its ``seen`` and its ``beat()`` is yielded every :data:`HEARTBEAT_SECONDS`
        that passes without one.
        """
        pending: "queue.SimpleQueue" = queue.SimpleQueue()
        result: list = []
        failure: list = []

        def compute():
            try:
                result.append(self._compute(call, kind, payload, rename, on_progress=pending.put))
            except BaseException as e:  # noqa: BLE001 - handed to the handler thread
                failure.append(e)
            finally:
                pending.put(_DONE)

        # The handler thread yields progress while a helper waits for the worker.
        helper = threading.Thread(target=compute, daemon=True, name="finemotion-relay")
        helper.start()
        while True:
            try:
                item = pending.get(timeout=HEARTBEAT_SECONDS) if heartbeat is not None else pending.get()
            except queue.Empty:
                assert heartbeat is not None
                yield progress_response(heartbeat.beat())
                continue
            if item is _DONE:
                break
            yield progress_response(heartbeat.seen(item) if heartbeat is not None else item)
        helper.join()
        if failure:
            raise failure[0]
        return result[0] if result else None

    # ------------------------------------------------------------------
    # DesignTolerance

    def _DesignTolerance(self, call: _Call, request):
        options, bad, limits = self._tolerance_options(request)
        if limits:
            raise over_limit(limits, bad)
        msg, _, rename = _with_request_violations(bad, lambda: self._task(call, request))
        missing = _checker_available(CHECKER_MODULE)
        if missing:
            raise unavailable_checker(missing)
        d = convert.to_dict(msg)
        ranges, bad = self._tolerance_ranges(request, d, options)
        if bad:
            raise invalid(bad)
        payload = dict(options, task=d, ranges=ranges, limits=self.limits, ray=self.config.ray)
        if self.config.ray:
            call.record.extra["ray"] = self.config.ray
            payload["ray_env"] = _ray_environment()
        response = yield from self._relay(
            call,
            "tolerance",
            payload,
            rename,
            lambda item: planner_pb2.DesignToleranceResponse(progress=planner_pb2.ToleranceProbe.FromString(item)),
        )
        if response is None:
            return
        result = planner_pb2.ToleranceDesignResult.FromString(response)
        if len(options["names"]) == 1:
            call.record.result = "converged" if result.converged else ("backed" if result.backed else "not_backed")
        else:
            unbacked = sum(c.outcome == planner_pb2.PROBE_OUTCOME_UNBACKED for c in result.cells)
            call.record.result = f"grid {len(result.cells) - unbacked}/{len(result.cells)} backed"
        call.completed = True
        yield planner_pb2.DesignToleranceResponse(result=result)

    def _tolerance_options(self, request) -> Tuple[dict, List[FieldViolation], list]:
        """The request's search options with defaults filled in, its field violations and exceeded limits."""
        bad: List[FieldViolation] = []
        limits: list = []
        known = ", ".join(m.value for m in model.ToleranceParameter if m is not model.ToleranceParameter.UNSPECIFIED)
        names: List[str] = []
        vary = list(request.vary)
        if not 1 <= len(vary) <= 2:
            bad.append(
                FieldViolation("vary", f"give one parameter (a frontier search) or two (a grid), got {len(vary)}")
            )
        for i, number in enumerate(vary):
            member = next((m for m in model.ToleranceParameter if m.number == number), None)
            if member is None or member is model.ToleranceParameter.UNSPECIFIED:
                bad.append(FieldViolation(f"vary[{i}]", f"not a parameter ({number}); one of {known}"))
            else:
                names.append(member.task_name)
        if len(set(vary)) != len(vary):
            bad.append(FieldViolation("vary", "the two parameters of a grid must differ"))
        find = {0: "max", 1: "max", 2: "min"}.get(request.find)
        if find is None:
            bad.append(FieldViolation("find", f"not a ToleranceSearch ({request.find})"))
        elif find == "min" and names != ["friction"]:
            bad.append(FieldViolation("find", "TOLERANCE_SEARCH_MIN is only for TOLERANCE_PARAMETER_FRICTION alone"))
        precision = request.precision or tolerancetask.DEFAULT_PRECISION
        if not (math.isfinite(precision) and 0 < precision < 1):
            bad.append(FieldViolation("precision", f"must be a fraction strictly between 0 and 1, got {precision!r}"))
        max_motions = request.max_motions or None
        if max_motions is not None and max_motions < 0:
            bad.append(FieldViolation("max_motions", f"must be positive (0: the task's), got {max_motions}"))
        elif max_motions is not None and max_motions > self.limits.max_motions:
            text = f"max_motions {max_motions} exceeds the limit max_motions = {self.limits.max_motions}"
            limits.append(("max_motions", "max_motions", text))
        cap = self.config.max_tolerance_probes
        # The default budget is the service's limit when that is smaller.
        max_probes = request.max_probes or min(tolerancetask.DEFAULT_MAX_PROBES, cap)
        if max_probes < 2:
            bad.append(
                FieldViolation(
                    "max_probes", f"must be at least 2 (0: {tolerancetask.DEFAULT_MAX_PROBES}), got {max_probes}"
                )
            )
        elif len(vary) == 1 and max_probes > cap:
            limits.append(
                (
                    "max_tolerance_probes",
                    "max_probes",
                    f"max_probes {max_probes} exceeds the limit max_tolerance_probes = {cap}",
                )
            )
        grid = request.grid or tolerancetask.DEFAULT_GRID
        if grid < 2:
            bad.append(FieldViolation("grid", f"must be at least 2 (0: {tolerancetask.DEFAULT_GRID}), got {grid}"))
        elif len(vary) == 2 and grid * grid > cap:
            limits.append(
                (
                    "max_tolerance_probes",
                    "grid",
                    f"grid {grid} gives {grid * grid} probes, over the limit max_tolerance_probes = {cap}",
                )
            )
        probe_limit = request.probe_time_limit_seconds or None
        if probe_limit is not None and not (math.isfinite(probe_limit) and probe_limit > 0):
            bad.append(
                FieldViolation(
                    "probe_time_limit_seconds",
                    f"must be a positive number of seconds (0: the task's), got {probe_limit!r}",
                )
            )
        elif probe_limit is not None and probe_limit > self.limits.max_time_limit_seconds:
            text = f"probe_time_limit_seconds {probe_limit:g} exceeds the limit max_time_limit_seconds = {self.limits.max_time_limit_seconds:g}"
            limits.append(("max_time_limit_seconds", "probe_time_limit_seconds", text))
        options = {
            "names": names,
            "find": find or "max",
            "precision": precision,
            "max_motions": max_motions,
            "max_probes": max_probes,
            "grid": grid,
            "probe_time_limit": probe_limit,
            "seed": int(request.seed),
        }
        return options, bad, limits

    def _tolerance_ranges(
        self, request, d: dict, options: dict
    ) -> Tuple[List[Tuple[float, float]], List[FieldViolation]]:
        """The ranges searched (given, or the defaults of the task ``d``) and their violations.

        Both ends of every range must give a valid task (validated as a task
        file is, without free space: a start outside it is an unbacked probe).
        """
        names = options["names"]
        given = list(request.ranges)
        bad: List[FieldViolation] = []
        if given and len(given) != len(names):
            return [], [
                FieldViolation(
                    "ranges", f"give one range per varied parameter ({len(names)}) or none, got {len(given)}"
                )
            ]
        ranges: List[Tuple[float, float]] = []
        for i, name in enumerate(names):
            lo, hi = (given[i].lo, given[i].hi) if given else tolerancetask.default_range(d, name)
            where = f"ranges[{i}]" if given else "ranges"
            if not (math.isfinite(lo) and math.isfinite(hi)):
                bad.append(FieldViolation(where, f"lo and hi must be finite numbers, got {lo!r}, {hi!r}"))
            elif not lo < hi:
                bad.append(
                    FieldViolation(
                        where,
                        f"lo ({lo:g}) must be less than hi ({hi:g})"
                        + ("" if given else f" (the default range of {name})"),
                    )
                )
            ranges.append((lo, hi))
        if bad:
            return ranges, bad
        spec = tolerancetask.ProbeSpec(d, tuple(names), options["max_motions"], None)
        for i, name in enumerate(names):
            for end, v in (("lo", ranges[i][0]), ("hi", ranges[i][1])):
                value = tuple(v if j == i else ranges[j][0] for j in range(len(names)))
                try:
                    parse_task_json(
                        json.dumps(tolerancetask.task_at(spec, value if len(value) > 1 else value[0])), self.limits
                    )
                except TaskValidationError as e:
                    why = "; ".join(f"{x.field}: {x.description}" for x in e.violations)
                    where = f"ranges[{i}].{end}" if given else "ranges"
                    bad.append(FieldViolation(where, f"{name} = {v:g} makes the task invalid: {why}"))
        return ranges, bad

    # ------------------------------------------------------------------
    # ComputePreimage

    def _ComputePreimage(self, call: _Call, request):
        goal = request.goal if request.HasField("goal") else None
        bad = []
        if not math.isfinite(request.direction):
            bad.append(FieldViolation("direction", f"not a finite number ({request.direction})"))
        _, task, rename = _with_request_violations(bad, lambda: self._task(call, request, goal))
        data = self._compute(call, "preimage", {"task": task, "direction": wrap(request.direction)}, rename)
        if data is None:
            return None
        response = planner_pb2.ComputePreimageResponse.FromString(data)
        call.record.result = "covers_start" if response.covers_start else "does_not_cover_start"
        return response

    # ------------------------------------------------------------------
    # VerifyStrategy

    def _VerifyStrategy(self, call: _Call, request):
        task, rename, strategy = self._task_and_strategy(call, request)
        missing = _checker_available(CHECKER_MODULE)
        if missing:
            raise unavailable_checker(missing)
        data = self._compute(call, "verify", {"task": task, "strategy": strategy, "checker": CHECKER_MODULE}, rename)
        if data is None:
            return None
        response = planner_pb2.VerifyStrategyResponse.FromString(data)
        call.record.result = "certified" if response.certificate.certified else "not_certified"
        return response

    # ------------------------------------------------------------------
    # SimulateStrategy

    def _SimulateStrategy(self, call: _Call, request):
        runs = request.runs or DEFAULT_SIMULATION_RUNS
        bad = []
        if runs < 0:
            bad.append(
                FieldViolation("runs", f"must be positive (0 for the default {DEFAULT_SIMULATION_RUNS}), got {runs}")
            )
        if request.seed < 0:
            bad.append(FieldViolation("seed", f"must not be negative, got {request.seed}"))
        engine = request.engine or engines.DEFAULT_ENGINE
        why = engines.unavailable(engine)
        if why:
            bad.append(FieldViolation("engine", why + (" on this server" if engine in engines.ENGINES else "")))
        if runs > self.config.max_simulation_runs:
            text = f"runs {runs} exceeds the limit max_simulation_runs = {self.config.max_simulation_runs}"
            raise over_limit([("max_simulation_runs", "runs", text)], bad)
        task, rename, strategy = _with_request_violations(bad, lambda: self._task_and_strategy(call, request))
        try:  # what the robot-side executor would refuse is the client's error, not ours
            check_supported(strategy)
        except UnsupportedStrategy as e:
            raise invalid([FieldViolation(f"strategy.{e.field}", e.reason)], "strategy not executable") from None
        data = self._compute(
            call,
            "simulate",
            {"task": task, "strategy": strategy, "runs": runs, "seed": int(request.seed), "engine": engine},
            rename,
        )
        if data is None:
            return None
        response = planner_pb2.SimulateStrategyResponse.FromString(data)
        call.record.result = f"{response.successes}/{response.runs}"
        return response


def rename_all(violations, rename: Callable[[str], str]) -> List[FieldViolation]:
    return [FieldViolation(rename(v.field), v.description) for v in violations]


def _ray_environment() -> Dict[str, str]:
    """What the worker that joins the Ray cluster (ServiceConfig.ray) takes from this process:
    its ``RAY_*`` variables, and the token Ray would use here (``RAY_AUTH_TOKEN``, else the file
    ``RAY_AUTH_TOKEN_PATH`` names, else ``~/.ray/auth_token``, Ray's documented order), so that the
    worker joins as this process would even when its fork server was started before they were set
    or with another home directory."""
    env = {k: v for k, v in os.environ.items() if k.startswith("RAY_")}
    if not env.get("RAY_AUTH_TOKEN"):
        path = env.get("RAY_AUTH_TOKEN_PATH") or os.path.expanduser(os.path.join("~", ".ray", "auth_token"))
        try:
            with open(path, encoding="utf-8") as f:
                token = f.read().strip()
        except OSError:
            token = ""
        if token:
            env["RAY_AUTH_TOKEN"] = token
    return env
