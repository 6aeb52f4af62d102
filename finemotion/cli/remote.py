"""The CLI's remote mode: ``--server HOST:PORT`` sends the request to a service.

Each function here is the remote twin of an in-process call and returns the
typed model (:mod:`finemotion.model`), which the subcommands print whichever
way they computed it:

==========================  ==============================================
in-process                  remote (this module)
==========================  ==============================================
``synthesize(task)``        :func:`plan` → ``model.PlanResult`` (with its
                            certificate)
``preimage(...)``           :func:`preimage` → ``model.PreimageResult``
``certify.check(...)``      :func:`verify` → ``model.Certificate``
``simulate_strategy(...)``  :func:`simulate` → ``model.SimulationReport``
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
from dataclasses import replace
from typing import Any, Iterator, Optional, TextIO

import grpc
from google.protobuf import json_format

from finemotion import model
from finemotion.v1 import task_pb2
from finemotion.client import DEFAULT_TIMEOUT, Planner, PlannerError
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
            return TaskValidationError(
                [FieldViolation(v.field[5:] or "task", v.description) for v in error.violations], source=source
            )
        return RemoteError(
            EXIT_INVALID, "invalid request: " + "; ".join(f"{v.field}: {v.description}" for v in error.violations)
        )
    if code == grpc.StatusCode.RESOURCE_EXHAUSTED:
        if error.limits and all(lim.subject != "server" for lim in error.limits):
            where = f" {source}" if source else ""
            return RemoteError(
                EXIT_INVALID,
                f"task{where} exceeds the server's limits: " + "; ".join(lim.description for lim in error.limits),
            )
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


def _stat(key: str, value: float):
    # Counts travel as doubles; give them back as ints like the solver does.
    if float(value).is_integer() and not (key.endswith("_time") or key.endswith("_area")):
        return int(value)
    return value


def plan(
    planner: Planner,
    task: task_pb2.Task,
    *,
    progress=None,
    seed: int = 0,
    skip_certification: bool = False,
    edr: bool = False,
    timeout: Optional[float] = None,
) -> model.PlanResult:
    """SynthesizeStrategy, with ``progress`` called for each event of the stream.

    The counts among ``stats`` are ints again, as the in-process planner gives them.
    """
    r = planner.plan(
        task, progress=progress, seed=seed, skip_certification=skip_certification, edr=edr, timeout=timeout
    )
    return replace(r, stats={k: _stat(k, v) for k, v in r.stats.items()})


def attach(planner: Planner, name: str, *, progress=None, timeout: float) -> model.PlanResult:
    """Wait for the long-running plan ``name`` (started by ``plan --detach``) and return its result.

    An operation that ended in an error raises it as the streaming call
    would have (CANCELLED, UNAVAILABLE, ...); one still running after
    ``timeout`` seconds raises DEADLINE_EXCEEDED (it keeps running: attach
    again later).
    """
    op = planner.wait_operation(name, timeout=timeout, progress=progress)
    if not op.done:
        raise PlannerError(
            grpc.StatusCode.DEADLINE_EXCEEDED, f"{name} is still running after {timeout:g} s; attach again later"
        )
    if op.error is not None:
        raise op.error
    if op.result is None:
        raise PlannerError(grpc.StatusCode.INTERNAL, f"{name} ended without a result")
    r = op.result
    return replace(r, stats={k: _stat(k, v) for k, v in r.stats.items()})


def preimage(
    planner: Planner, task: task_pb2.Task, theta: float, *, timeout: Optional[float] = None
) -> model.PreimageResult:
    """ComputePreimage: areas, covers_start, ..."""
    return planner.preimage(task, theta, timeout=timeout)


def verify(
    planner: Planner, task: task_pb2.Task, strategy: Any, *, timeout: Optional[float] = None
) -> model.Certificate:
    """VerifyStrategy: the certificate (``strategy`` a model Strategy or its dict)."""
    return planner.verify(task, strategy, timeout=timeout)


def simulate(
    planner: Planner,
    task: task_pb2.Task,
    strategy: Any,
    runs: int,
    *,
    seed: int = 0,
    timeout: Optional[float] = None,
    engine: str = "",
) -> model.SimulationReport:
    """SimulateStrategy: the closed-loop report (in ``engine``, "": the built-in simulator)."""
    return planner.simulate(task, strategy, runs, seed=seed, timeout=timeout, engine=engine)
