"""The ``finemotion.v1.PlannerService`` implementation.

Each handler validates its request in the gRPC thread (cheap), then hands
the computation to the bounded :class:`~service.pool.WorkerPool` together
with a cancellation event that the RPC's termination sets (client deadline,
client cancellation, server shutdown).  The solver gets that event as its
``cancel`` argument, so an abandoned synthesis stops and frees its worker.
"""

from __future__ import annotations

import importlib
import inspect
import logging
import math
import queue
import threading
import time
from typing import Callable, List, Optional

import grpc
from shapely.geometry import Polygon

from finemotion.v1 import planner_pb2, planner_pb2_grpc, task_pb2
from solver.taskmodel import FieldViolation, task_from_proto, validate_start_in_free_space, validate_task

from . import convert
from .errors import RequestError, invalid, over_limit, prefixed, unavailable_checker
from .limits import ServiceConfig, task_limit_violations, validate_strategy
from .pool import WorkerPool
from .requestlog import RequestRecord, event

SERVICE_NAME = planner_pb2.DESCRIPTOR.services_by_name["PlannerService"].full_name
#: Runs of SimulateStrategy when the request leaves ``runs`` at 0.
DEFAULT_SIMULATION_RUNS = 100
CHECKER_MODULE = "solver.certify"

_DONE = object()
_CANCELLED = object()


def _with_request_violations(bad: list, load):
    """Run ``load()``; report the request's own field violations ``bad``
    together with the task's (one INVALID_ARGUMENT listing all of them)."""
    try:
        result = load()
    except RequestError as e:
        if bad and e.code == grpc.StatusCode.INVALID_ARGUMENT:
            raise invalid(bad + e.violations) from None
        raise
    if bad:
        raise invalid(bad)
    return result


class _Call:
    """Per-RPC state: the log record, the cancellation event and an inbox.

    The inbox receives progress reports from the worker, then ``_DONE``
    when the job has finished; ``_CANCELLED`` arrives when the RPC ends
    early (deadline, cancellation, shutdown).
    """

    def __init__(self, method: str, context: grpc.ServicerContext):
        self.context = context
        self.record = RequestRecord(method, context.peer() or "")
        self.cancel = threading.Event()
        self.inbox: "queue.Queue" = queue.Queue()
        self.completed = False  # the handler produced its answer
        remaining = context.time_remaining()
        self.deadline = None if remaining is None else time.monotonic() + remaining
        if not context.add_callback(self._terminated):
            self._terminated()

    def _terminated(self) -> None:
        if not self.completed:
            # The RPC ended before the handler answered.
            if self.deadline is not None and time.monotonic() >= self.deadline - 1e-3:
                self.record.set_code("DEADLINE_EXCEEDED", "client deadline exceeded")
            else:
                self.record.set_code("CANCELLED", "cancelled by the client or by shutdown")
        self.cancel.set()
        self.inbox.put(_CANCELLED)

    def time_left(self) -> float:
        return math.inf if self.deadline is None else self.deadline - time.monotonic()


def _checker():
    """The certificate checker module, or raise RequestError(UNIMPLEMENTED)."""
    try:
        module = importlib.import_module(CHECKER_MODULE)
    except ModuleNotFoundError as e:
        if e.name in (CHECKER_MODULE, CHECKER_MODULE.split(".")[0]):
            raise unavailable_checker(f"module {CHECKER_MODULE} is not installed") from None
        raise
    if not callable(getattr(module, "check", None)):
        raise unavailable_checker(f"{CHECKER_MODULE} has no check(task, strategy)")
    return module


def _check_certificate(module, task, strategy: dict, cancel: threading.Event, time_left: float) -> dict:
    """``module.check(task, strategy)``, given the request's cancellation
    event and remaining time when the checker accepts them (``cancel``,
    ``timeout``)."""
    check = module.check
    try:
        params = inspect.signature(check).parameters
    except (TypeError, ValueError):
        params = {}
    kwargs = {}
    if "cancel" in params:
        kwargs["cancel"] = cancel
    if "replay" in params:  # turns failed checks into replayed counterexamples, as the CLI does
        replay = _replay(task, strategy)
        if replay is not None:
            kwargs["replay"] = replay
    if "timeout" in params and math.isfinite(time_left):
        default = params["timeout"].default
        limit = default if isinstance(default, (int, float)) and default > 0 else math.inf
        kwargs["timeout"] = max(0.1, min(limit, time_left))
    return check(task, strategy, **kwargs)


def _replay(task, strategy: dict):
    """``solver.replay.make_replay`` for ``strategy``, or None when it is not available."""
    try:
        from solver.replay import make_replay
    except ImportError:
        return None
    from clients.executor import Executor

    try:
        params = inspect.signature(make_replay).parameters
    except (TypeError, ValueError):
        params = {}
    kwargs = {"executor_factory": Executor} if "executor_factory" in params else {}
    return make_replay(task, strategy, **kwargs)


class _SimulationCancelled(Exception):
    pass


class PlannerServicer(planner_pb2_grpc.PlannerServiceServicer):
    def __init__(self, config: ServiceConfig, pool: WorkerPool):
        self.config = config
        self.limits = config.limits
        self.pool = pool
        self._active = 0
        self._active_lock = threading.Lock()

    @property
    def active(self) -> int:
        """RPCs of this service whose handler has not returned yet."""
        with self._active_lock:
            return self._active

    def _enter(self, method: str, context) -> _Call:
        with self._active_lock:
            self._active += 1
        return _Call(method, context)

    def _leave(self, call: _Call) -> None:
        with self._active_lock:
            self._active -= 1
        call.record.release()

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
        violations = rename_all(validate_task(msg, self.limits), rename)
        if limits:
            call.record.task_hash = convert.request_task_hash(msg)
            raise over_limit(limits, violations)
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

    @staticmethod
    def _free_space(task, rename):
        from solver.geometry import build_free_space

        space = build_free_space(task)
        violations = validate_start_in_free_space(task, space.region)
        if violations:
            raise invalid(rename_all(violations, rename), "invalid task")
        return space

    def _submit(self, call: _Call, fn: Callable[[], object]):
        record = call.record

        def job():
            record.worker_start = time.monotonic()
            try:
                return fn()
            finally:
                record.worker_end = time.monotonic()

        future = self.pool.submit(job, call.cancel)
        record.hold()
        future.add_done_callback(lambda f: (record.release(), call.inbox.put(_DONE)))
        return future

    @staticmethod
    def _wait(call: _Call, future):
        """The job's result, or None if the RPC ended first."""
        while True:
            item = call.inbox.get()
            if item is _DONE or future.done():
                return future.result()
            if item is _CANCELLED:
                return None

    def _unary(self, method: str, context, body: Callable[[_Call], object], empty):
        call = self._enter(method, context)
        try:
            response = body(call)
            if response is None:  # the RPC already ended; nobody reads this
                return empty
            call.completed = True
            return response
        except RequestError as e:
            call.completed = True
            call.record.set_code(e.code.name, e.message)
            context.abort_with_status(e.status())
        except Exception as e:  # a bug, not the client's fault: say so, keep serving
            call.completed = True
            call.record.set_code("INTERNAL", f"{type(e).__name__}: {e}")
            event("internal_error", logging.ERROR, method=method, exc_info=True)
            context.abort(grpc.StatusCode.INTERNAL, f"internal error: {type(e).__name__}: {e}")
        finally:
            self._leave(call)

    # ------------------------------------------------------------------
    # SynthesizeStrategy

    def SynthesizeStrategy(self, request, context):
        call = self._enter("SynthesizeStrategy", context)
        try:
            yield from self._synthesize(call, request)
        except RequestError as e:
            call.completed = True
            call.record.set_code(e.code.name, e.message)
            context.abort_with_status(e.status())
        except Exception as e:
            call.completed = True
            call.record.set_code("INTERNAL", f"{type(e).__name__}: {e}")
            event("internal_error", logging.ERROR, method="SynthesizeStrategy", exc_info=True)
            context.abort(grpc.StatusCode.INTERNAL, f"internal error: {type(e).__name__}: {e}")
        finally:
            # Also reached when the stream is closed early: stop the work.
            call.cancel.set()
            self._leave(call)

    def _synthesize(self, call: _Call, request):
        from solver.synthesis import synthesize

        _, task, rename = self._task(call, request)
        skip = request.skip_certification
        seed = request.seed

        def job():
            space = self._free_space(task, rename)
            limit = min(task.options.time_limit_seconds, call.time_left())
            # Certification runs below, interruptible and reported separately.
            result = synthesize(task, space=space, progress=call.inbox.put, cancel=call.cancel,
                                time_limit=limit, seed=seed, certify=False)
            if result.strategy is not None and not skip and not call.cancel.is_set():
                from solver.witness import attach_witnesses

                attach_witnesses(task, result.strategy, space)
            return self._synthesis_result(task, result, skip, call.cancel, call.time_left)

        future = self._submit(call, job)
        while True:
            item = call.inbox.get()
            if item is _CANCELLED:
                return
            if item is _DONE:
                response = future.result()
                call.record.result = convert.status_name(response.status)
                call.completed = True
                yield planner_pb2.SynthesizeStrategyResponse(result=response)
                return
            yield planner_pb2.SynthesizeStrategyResponse(progress=planner_pb2.SynthesisProgress(
                phase=item.phase, level=int(item.level), cells=int(item.cells), directions=int(item.directions),
                elapsed_seconds=float(item.elapsed), solver_seconds=float(item.solver_time),
                message=str(item.message)))

    def _synthesis_result(self, task, result, skip: bool, cancel: threading.Event,
                          time_left: Callable[[], float]) -> planner_pb2.SynthesisResult:
        from solver.synthesis import task_hash

        out = planner_pb2.SynthesisResult(
            status=convert.synthesis_status(result.status.name), motions=int(result.motions),
            reason=result.reason, infeasible_motions=[int(m) for m in result.infeasible_motions],
            task_hash=task_hash(task))
        for key, value in result.stats.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                out.stats[key] = float(value)
        if result.strategy is None:
            return out
        out.strategy.CopyFrom(convert.strategy_message(result.strategy))
        if skip:
            out.certification_detail = "certificate check skipped on request"
            return out
        if cancel.is_set():
            out.certification_detail = "cancelled before the certificate check"
            return out
        try:
            module = _checker()
        except RequestError as e:
            out.certification_detail = e.message
            return out
        t0 = time.monotonic()
        try:
            certificate = convert.certificate_message(
                _check_certificate(module, task, result.strategy, cancel, time_left()))
        except Exception as e:  # the strategy stands; it is just not certified
            event("certificate_error", logging.ERROR, exc_info=True)
            out.certification_detail = f"the certificate check failed: {type(e).__name__}: {e}"
            return out
        finally:
            out.stats["certificate_time"] = time.monotonic() - t0
        out.certificate.CopyFrom(certificate)
        out.certified = bool(out.certificate.certified)
        if not out.certified:
            out.status = convert.synthesis_status("UNCERTIFIED")
        if not out.certified:
            pending = [o for o in out.certificate.obligations if o.verdict != 1]
            out.certification_detail = (f"{len(pending)} obligation(s) not proved" if pending
                                        else "the checker did not certify the strategy")
        return out

    # ------------------------------------------------------------------
    # ComputePreimage

    def ComputePreimage(self, request, context):
        return self._unary("ComputePreimage", context, lambda call: self._preimage(call, request),
                           planner_pb2.ComputePreimageResponse())

    def _preimage(self, call: _Call, request):
        from solver.mechanics import wrap
        from solver.projection import preimage

        goal = request.goal if request.HasField("goal") else None
        bad = []
        if not math.isfinite(request.direction):
            bad.append(FieldViolation("direction", f"not a finite number ({request.direction})"))
        _, task, rename = _with_request_violations(bad, lambda: self._task(call, request, goal))
        theta = wrap(request.direction)

        def job():
            space = self._free_space(task, rename)
            start = Polygon(task.start).intersection(space.region)
            pre = preimage(space, Polygon(task.goal), theta, task.eps_v,
                           stop_speed_fraction=task.options.stop_speed_fraction)
            strong, weak = pre.strong_region, pre.weak_region
            covers = bool(pre.strong_contains(start)) if not start.is_empty else False
            return planner_pb2.ComputePreimageResponse(
                direction=theta, strong=convert.areas(strong), weak=convert.areas(weak),
                strong_area=float(strong.area), weak_area=float(weak.area), start_area=float(start.area),
                covers_start=covers)

        response = self._wait(call, self._submit(call, job))
        if response is not None:
            call.record.result = "covers_start" if response.covers_start else "does_not_cover_start"
        return response

    # ------------------------------------------------------------------
    # VerifyStrategy

    def VerifyStrategy(self, request, context):
        return self._unary("VerifyStrategy", context, lambda call: self._verify(call, request),
                           planner_pb2.VerifyStrategyResponse())

    def _strategy(self, call: _Call, request) -> dict:
        violations = validate_strategy(request.strategy, request.HasField("strategy"))
        if violations:
            raise invalid(violations, "invalid strategy")
        return convert.to_dict(request.strategy)

    def _task_and_strategy(self, call: _Call, request):
        errors: List[FieldViolation] = []
        task = rename = None
        try:
            _, task, rename = self._task(call, request)
        except RequestError as e:
            if e.code != grpc.StatusCode.INVALID_ARGUMENT:
                raise
            errors.extend(e.violations)
        try:
            strategy = self._strategy(call, request)
        except RequestError as e:
            errors.extend(e.violations)
        if errors:
            raise invalid(errors)
        return task, rename, strategy

    def _verify(self, call: _Call, request):
        task, rename, strategy = self._task_and_strategy(call, request)
        module = _checker()

        def job():
            self._free_space(task, rename)
            certificate = _check_certificate(module, task, strategy, call.cancel, call.time_left())
            return planner_pb2.VerifyStrategyResponse(certificate=convert.certificate_message(certificate))

        response = self._wait(call, self._submit(call, job))
        if response is not None:
            call.record.result = "certified" if response.certificate.certified else "not_certified"
        return response

    # ------------------------------------------------------------------
    # SimulateStrategy

    def SimulateStrategy(self, request, context):
        return self._unary("SimulateStrategy", context, lambda call: self._simulate(call, request),
                           planner_pb2.SimulateStrategyResponse())

    def _simulate(self, call: _Call, request):
        from clients.executor import Executor
        from solver.closedloop import simulate_strategy

        runs = request.runs or DEFAULT_SIMULATION_RUNS
        bad = []
        if runs < 0:
            bad.append(FieldViolation("runs", f"must be positive (0 for the default {DEFAULT_SIMULATION_RUNS}), "
                                              f"got {runs}"))
        if request.seed < 0:
            bad.append(FieldViolation("seed", f"must not be negative, got {request.seed}"))
        if runs > self.config.max_simulation_runs:
            text = f"runs {runs} exceeds the limit max_simulation_runs = {self.config.max_simulation_runs}"
            raise RequestError(grpc.StatusCode.RESOURCE_EXHAUSTED, f"request exceeds service limits: runs: {text}",
                               [FieldViolation("runs", text)], [("max_simulation_runs", "runs", text)])
        task, rename, strategy = _with_request_violations(bad, lambda: self._task_and_strategy(call, request))
        cancel = call.cancel

        def executor(s, **kwargs):
            if cancel.is_set():  # checked before every run
                raise _SimulationCancelled()
            return Executor(s, **kwargs)

        def job():
            space = self._free_space(task, rename)
            try:
                report = simulate_strategy(task, strategy, executor, runs, seed=int(request.seed), space=space)
            except _SimulationCancelled:
                return None
            return planner_pb2.SimulateStrategyResponse(
                runs=report.runs, successes=report.successes, success_rate=report.success_rate,
                mean_motions=report.mean_motions, mean_time=report.mean_time, wall_seconds=report.wall_time,
                failures=[planner_pb2.SimulatedFailure(start=convert.vec(f.start), reason=f.reason,
                                                       history=f.history,
                                                       path=[convert.vec(p) for p in f.positions])
                          for f in report.failures])

        response = self._wait(call, self._submit(call, job))
        if response is not None:
            call.record.result = f"{response.successes}/{response.runs}"
        return response


def rename_all(violations, rename: Callable[[str], str]) -> List[FieldViolation]:
    return [FieldViolation(rename(v.field), v.description) for v in violations]

