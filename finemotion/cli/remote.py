"""The CLI's remote mode: ``--server HOST:PORT`` sends the request to a service.

Each function here is the remote twin of an in-process call and returns the
same kind of value, so that a subcommand prints the same output whichever
way it computed it:

==========================  ==============================================
in-process                  remote (this module)
==========================  ==============================================
``synthesize(task)``        :func:`plan` → ``SynthesisResult`` + certificate
``preimage(...)``           :func:`preimage` → areas, covers_start
``certify.check(...)``      :func:`verify` → certificate dict
``simulate_strategy(...)``  :func:`simulate` → ``SimulationReport``
==========================  ==============================================

Server errors become :class:`RemoteError` (or ``TaskValidationError`` for
an invalid task, printed like a local one) carrying the CLI's exit code: 2
invalid input or a limit exceeded, 4 deadline exceeded, 1 anything else
(server unreachable or busy, internal error).
"""

from __future__ import annotations

import argparse
import sys
from contextlib import contextmanager
from typing import Iterator, NamedTuple, Optional, TextIO

import grpc
from google.protobuf import json_format

from finemotion.v1 import planner_pb2, task_pb2
from finemotion.client import DEFAULT_TIMEOUT, Planner, PlannerError, to_dict
from finemotion.core.closedloop import RunFailure, SimulationReport
from finemotion.core.synthesis import Status, SynthesisResult
from finemotion.taskmodel import FieldViolation, TaskValidationError, parse_task_json

EXIT_INTERNAL = 1
EXIT_INVALID = 2
EXIT_TIME_LIMIT = 4


def read_task(path: str) -> task_pb2.Task:
    """Parse a task file into a message without validating it (the server does).

    Raises ``TaskValidationError`` for an unreadable file or malformed JSON,
    with the same messages as the in-process CLI.
    """
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise TaskValidationError([FieldViolation("task", f"cannot read file: {e}")], source=str(path)) from None
    msg = task_pb2.Task()
    try:
        json_format.Parse(text, msg)
        if not text.lstrip(" \t\r\n").startswith("{"):
            raise json_format.ParseError("a task must be a JSON object")
    except json_format.ParseError:
        # The local parser names the field of a parse error; reuse its message.
        try:
            parse_task_json(text)
        except TaskValidationError as e:
            raise TaskValidationError(e.violations, source=str(path)) from None
        raise
    return msg


class RemoteError(Exception):
    """A failed call, with the CLI exit code and a one-line message."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code
        self.message = message


def _error(error: PlannerError, source: Optional[str], target: str) -> Exception:
    """The CLI exception for a failed call."""
    code = error.code
    if code == grpc.StatusCode.INVALID_ARGUMENT and error.violations:
        task_fields = [v for v in error.violations if v.field == "task" or v.field.startswith("task.")]
        if len(task_fields) == len(error.violations):
            return TaskValidationError([FieldViolation(v.field[5:] or "task", v.description)
                                        for v in error.violations], source=source)
        return RemoteError(EXIT_INVALID, "invalid request: " + "; ".join(
            f"{v.field}: {v.description}" for v in error.violations))
    if code == grpc.StatusCode.RESOURCE_EXHAUSTED:
        if error.limits and all(lim.subject != "server" for lim in error.limits):
            where = f" {source}" if source else ""
            return RemoteError(EXIT_INVALID, f"task{where} exceeds the server's limits: " + "; ".join(
                lim.description for lim in error.limits))
        if "larger than max" in error.message.lower():  # gRPC's message size limit
            return RemoteError(EXIT_INVALID, f"the request is too large for the server {target}: {error.message}")
        return RemoteError(EXIT_INTERNAL, f"server {target} is busy, retry later: {error.message}")
    if code == grpc.StatusCode.DEADLINE_EXCEEDED:
        return RemoteError(EXIT_TIME_LIMIT, f"no answer from {target} before the deadline (--timeout)")
    if code == grpc.StatusCode.UNAVAILABLE:
        return RemoteError(EXIT_INTERNAL, f"cannot reach the service at {target}: {error.message}")
    if code == grpc.StatusCode.INVALID_ARGUMENT:
        return RemoteError(EXIT_INVALID, f"invalid request: {error.message}")
    return RemoteError(EXIT_INTERNAL, f"the service at {target} answered {code.name}: {error.message}")


@contextmanager
def connect(args: argparse.Namespace, source: Optional[str] = None) -> Iterator[Planner]:
    """A Planner for ``args.server``; a PlannerError becomes RemoteError or TaskValidationError."""
    planner = Planner(args.server, timeout=getattr(args, "timeout", None) or DEFAULT_TIMEOUT)
    try:
        yield planner
    except PlannerError as e:
        raise _error(e, source, args.server) from None
    finally:
        planner.close()


class StreamProgress:
    """Writes a synthesis stream's progress events on stderr (one line each)."""

    def __init__(self, stream: Optional[TextIO] = None, quiet: bool = False):
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet

    def __call__(self, p) -> None:
        if self.quiet:
            return
        if p.phase == "solve":
            text = f"plan: {p.level} motion(s): {p.message or 'solved'} ({p.elapsed_seconds:.1f} s)"
        elif p.phase == "projection":
            text = f"plan: projection: {p.directions} directions ({p.elapsed_seconds:.1f} s)"
        else:
            text = f"plan: {p.phase}: {p.cells} cells, {p.directions} directions ({p.elapsed_seconds:.1f} s)"
        self.stream.write(text + "\n")
        self.stream.flush()


class RemotePlan(NamedTuple):
    """What :func:`plan` returns."""

    #: The planner's answer, as ``finemotion.core.synthesis.synthesize`` returns it.
    result: object
    #: The checker's certificate (JSON dict), or None if it did not run.
    certificate: Optional[dict]
    certified: bool
    #: Why a strategy found is not certified ("" when it is).
    certification_detail: str


def _stat(key: str, value: float):
    # Counts travel as doubles; give them back as ints like the solver does.
    if float(value).is_integer() and not (key.endswith("_time") or key.endswith("_area")):
        return int(value)
    return value


def plan(planner: Planner, task: task_pb2.Task, *, progress=None, seed: int = 0,
         skip_certification: bool = False, timeout: Optional[float] = None) -> RemotePlan:
    """SynthesizeStrategy, with ``progress`` called for each event of the stream."""
    r = planner.plan(task, progress=progress, seed=seed, skip_certification=skip_certification, timeout=timeout)
    result = SynthesisResult(
        status=Status[planner_pb2.SynthesisStatus.Name(r.status).removeprefix("SYNTHESIS_STATUS_")],
        strategy=to_dict(r.strategy) if r.HasField("strategy") else None,
        motions=r.motions, reason=r.reason, infeasible_motions=list(r.infeasible_motions),
        stats={k: _stat(k, v) for k, v in r.stats.items()})
    certificate = to_dict(r.certificate) if r.HasField("certificate") else None
    return RemotePlan(result, certificate, r.certified, r.certification_detail)


def preimage(planner: Planner, task: task_pb2.Task, theta: float, *, timeout: Optional[float] = None):
    """ComputePreimage; returns the response message (areas, covers_start, ...)."""
    return planner.preimage(task, theta, timeout=timeout)


def verify(planner: Planner, task: task_pb2.Task, strategy: dict, *, timeout: Optional[float] = None) -> dict:
    """VerifyStrategy; returns the certificate as its JSON dict (like ``certify.check``)."""
    return to_dict(planner.verify(task, strategy, timeout=timeout))


def simulate(planner: Planner, task: task_pb2.Task, strategy: dict, runs: int, *, seed: int = 0,
             timeout: Optional[float] = None):
    """SimulateStrategy; returns a ``finemotion.core.closedloop.SimulationReport``."""
    r = planner.simulate(task, strategy, runs, seed=seed, timeout=timeout)
    return SimulationReport(
        runs=r.runs, successes=r.successes, mean_motions=r.mean_motions, mean_time=r.mean_time,
        wall_time=r.wall_seconds,
        failures=[RunFailure(start=(f.start.x, f.start.y), reason=f.reason, history=f.history,
                             positions=[(p.x, p.y) for p in f.path]) for f in r.failures])
