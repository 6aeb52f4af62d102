"""Long-running plans: the google.longrunning.Operations service of a finemotion server.

``PlannerService.StartSynthesis`` validates the task, starts the plan in a
worker process (as SynthesizeStrategy does, bounded by the same server
limits) and answers at once with an operation name.  This service then
answers for it, from the starting connection or any later one:

* ``GetOperation``: ``done``, ``metadata`` (the latest
  ``finemotion.v1.SynthesisProgress``) and, once done, ``response`` (the
  ``finemotion.v1.SynthesisResult``) or ``error`` (a ``google.rpc.Status``:
  CANCELLED after CancelOperation, UNAVAILABLE when the server shut down,
  DEADLINE_EXCEEDED past ``max_request_seconds``, RESOURCE_EXHAUSTED past
  the memory budget, with the same details as the streaming call).
* ``WaitOperation``: the same, once done or after the request's ``timeout``
  (at most :data:`MAX_WAIT_SECONDS`, and within the call's own deadline).
* ``ListOperations``: the operations kept, newest first, in pages.
* ``CancelOperation``: stops the work (its worker is killed); the operation
  ends with CANCELLED.  ``DeleteOperation``: forgets a finished operation.

Operations live in the server process: a restarted server knows none
(NOT_FOUND).  At most ``ServiceConfig.max_operations`` are kept, and a
finished one for ``ServiceConfig.operation_keep_seconds``.
"""

from __future__ import annotations

import re
import threading
import time
import uuid
from typing import Callable, Dict, List, Optional

import grpc
from google.longrunning import operations_proto_pb2 as operations_pb2
from google.longrunning import operations_pb2_grpc
from google.protobuf import empty_pb2
from google.protobuf import message as pb_message
from google.rpc import status_pb2

from .errors import FieldViolation, RequestError, invalid

#: The Operations service's full name (for health checking and reflection).
SERVICE_NAME = operations_pb2.DESCRIPTOR.services_by_name["Operations"].full_name
PREFIX = "operations/"
NAME = re.compile(r"operations/[0-9a-f]{32}\Z")
#: Longest wait of one WaitOperation call (a client waits again for longer).
MAX_WAIT_SECONDS = 60.0
#: Default and largest page of ListOperations.
DEFAULT_PAGE_SIZE = 50
MAX_PAGE_SIZE = 500


class Operation:
    """One long-running plan: its state, written by the job, read by the service."""

    def __init__(self, name: str, method: str, cancel: Callable[[], None]):
        self.name = name
        self.method = method
        self.created = time.monotonic()
        self.finished: Optional[float] = None
        self._cancel = cancel
        self.done = threading.Event()
        self.metadata: Optional[pb_message.Message] = None
        self.response: Optional[pb_message.Message] = None
        self.error: Optional[status_pb2.Status] = None

    def report(self, metadata: pb_message.Message) -> None:
        """The latest progress (the operation's ``metadata``)."""
        self.metadata = metadata

    def finish(self, response: Optional[pb_message.Message] = None, error: Optional[status_pb2.Status] = None) -> None:
        """Record the outcome (a response or an error) and wake the waiters."""
        self.response, self.error = response, error
        self.finished = time.monotonic()
        self.done.set()

    def cancel(self) -> None:
        """Stop the work (a no-op once done)."""
        if not self.done.is_set():
            self._cancel()

    def message(self) -> operations_pb2.Operation:
        """The ``google.longrunning.Operation`` as it stands."""
        op = operations_pb2.Operation(name=self.name, done=self.done.is_set())
        if self.metadata is not None:
            op.metadata.Pack(self.metadata)
        if op.done:
            if self.error is not None:
                op.error.CopyFrom(self.error)
            elif self.response is not None:
                op.response.Pack(self.response)
        return op


class OperationStore:
    """The operations one server keeps (thread-safe)."""

    def __init__(self, max_operations: int, keep_seconds: float):
        self.max_operations = max_operations
        self.keep_seconds = keep_seconds
        self._lock = threading.Lock()
        self._ops: Dict[str, Operation] = {}

    def create(self, method: str, cancel: Callable[[], None]) -> Operation:
        """A new running operation; RESOURCE_EXHAUSTED when every place holds a running one."""
        with self._lock:
            self._forget_old(time.monotonic())
            if len(self._ops) >= self.max_operations:
                finished = sorted((o for o in self._ops.values() if o.done.is_set()), key=lambda o: o.finished or 0)
                if not finished:
                    text = (
                        f"{len(self._ops)} operations are running, the server's limit "
                        f"(ServiceConfig.max_operations, --max-operations)"
                    )
                    raise RequestError(
                        grpc.StatusCode.RESOURCE_EXHAUSTED,
                        text,
                        limits=[("max_operations", "request", text)],
                        reason="TOO_MANY_OPERATIONS",
                    )
                del self._ops[finished[0].name]
            op = Operation(PREFIX + uuid.uuid4().hex, method, cancel)
            self._ops[op.name] = op
            return op

    def get(self, name: str) -> Optional[Operation]:
        with self._lock:
            self._forget_old(time.monotonic())
            return self._ops.get(name)

    def newest_first(self) -> List[Operation]:
        with self._lock:
            self._forget_old(time.monotonic())
            return sorted(self._ops.values(), key=lambda o: o.created, reverse=True)

    def delete(self, name: str) -> None:
        with self._lock:
            self._ops.pop(name, None)

    def _forget_old(self, now: float) -> None:
        for name in [
            n
            for n, o in self._ops.items()
            if o.done.is_set() and o.finished is not None and now - o.finished > self.keep_seconds
        ]:
            del self._ops[name]


def _abort(context, e: RequestError):
    context.abort_with_status(e.status())


class OperationsServicer(operations_pb2_grpc.OperationsServicer):
    """``google.longrunning.Operations`` over an :class:`OperationStore`."""

    def __init__(self, store: OperationStore):
        self.store = store

    def _find(self, name: str, context) -> Operation:
        if not NAME.match(name or ""):
            _abort(
                context,
                invalid(
                    [FieldViolation("name", f'must be "{PREFIX}" and 32 hexadecimal digits, got {name[:80]!r}')],
                    "not an operation name",
                ),
            )
        op = self.store.get(name)
        if op is None:
            context.abort(
                grpc.StatusCode.NOT_FOUND,
                f"no operation {name}: never started here, deleted, or finished more than "
                f"{self.store.keep_seconds:g} s ago (ServiceConfig.operation_keep_seconds), or the server restarted",
            )
        assert op is not None
        return op

    def GetOperation(self, request, context):
        return self._find(request.name, context).message()

    def WaitOperation(self, request, context):
        op = self._find(request.name, context)
        wait = MAX_WAIT_SECONDS
        if request.HasField("timeout"):
            asked = request.timeout.ToTimedelta().total_seconds()
            if asked < 0:
                _abort(context, invalid([FieldViolation("timeout", f"must not be negative, got {asked:g} s")]))
            wait = min(wait, asked)
        left = context.time_remaining()
        if left is not None:
            wait = min(wait, max(0.0, left - 0.2))  # answer before the caller's deadline
        op.done.wait(wait)
        return op.message()

    def ListOperations(self, request, context):
        bad = []
        if request.filter:
            bad.append(FieldViolation("filter", "filters are not supported; leave it empty"))
        if request.page_size < 0:
            bad.append(FieldViolation("page_size", f"must not be negative, got {request.page_size}"))
        start = 0
        if request.page_token:
            if not request.page_token.isdigit():
                bad.append(FieldViolation("page_token", "not a token this server gave"))
            else:
                start = int(request.page_token)
        if bad:
            _abort(context, invalid(bad))
        size = min(request.page_size or DEFAULT_PAGE_SIZE, MAX_PAGE_SIZE)
        ops = self.store.newest_first()
        page = ops[start : start + size]
        more = start + size < len(ops)
        return operations_pb2.ListOperationsResponse(
            operations=[o.message() for o in page], next_page_token=str(start + size) if more else ""
        )

    def CancelOperation(self, request, context):
        self._find(request.name, context).cancel()
        return empty_pb2.Empty()

    def DeleteOperation(self, request, context):
        op = self._find(request.name, context)
        if not op.done.is_set():
            context.abort(
                grpc.StatusCode.FAILED_PRECONDITION, f"{op.name} is still running: cancel it (CancelOperation) first"
            )
        self.store.delete(op.name)
        return empty_pb2.Empty()


def add_to_server(store: OperationStore, server) -> OperationsServicer:
    """Register the Operations service for ``store`` on ``server``."""
    servicer = OperationsServicer(store)
    operations_pb2_grpc.add_OperationsServicer_to_server(servicer, server)
    return servicer
