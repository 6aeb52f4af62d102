"""Service configuration, size limits and request validation.

Validation of a task is :func:`finemotion.taskmodel.validate_task`; this module
adds what is specific to the service: which violations are *limits* (answered
with RESOURCE_EXHAUSTED and the limit's name rather than INVALID_ARGUMENT),
and the fields of the requests around the task.  The structural check of a
strategy sent by a client is :func:`finemotion.strategymodel.validate_strategy`,
on the request's strategy read as the typed model (:class:`finemotion.model.Strategy`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import List

from finemotion.v1 import task_pb2
from finemotion.core.strategylimits import StrategyLimits
from finemotion.taskmodel import Limits

from .errors import LimitViolation


def _default_workers() -> int:
    return max(1, min(8, os.cpu_count() or 1))


@dataclass(frozen=True)
class ServiceConfig:
    """Everything that bounds what one server does.

    Attributes
    ----------
    workers : int
        Requests computed at the same time (the planning worker pool).
    max_queued_requests : int
        Requests admitted to wait for a worker; beyond workers + this many
        pending requests a new one is refused with RESOURCE_EXHAUSTED.
    max_message_bytes : int
        Largest request message: a larger one is INVALID_ARGUMENT naming the
        limit.  The transport itself refuses messages over
        ``transport_message_bytes`` (gRPC's own RESOURCE_EXHAUSTED).
    max_simulation_runs : int
        Upper bound of ``SimulateStrategyRequest.runs``.
    max_tolerance_probes : int
        Upper bound of the probes of one DesignTolerance request: its
        ``max_probes`` (a frontier search), ``grid`` squared (a grid).  Each
        probe is a whole synthesis, so the request's deadline (and
        ``max_request_seconds``) bounds it too.
    limits : finemotion.taskmodel.Limits
        Size limits of tasks (vertices, obstacles, directions, motions, time).
    strategy_limits : finemotion.core.strategylimits.StrategyLimits
        Size limits of strategies sent to VerifyStrategy and SimulateStrategy.
    request_memory_bytes : int
        Per-request memory budget: the address-space limit (``RLIMIT_AS``)
        of the worker process that computes the request (default 4 GiB;
        0 for none).  A request that needs more fails with
        RESOURCE_EXHAUSTED naming this budget; other requests are unaffected.
    extra_rpcs : int
        gRPC threads on top of the pool's capacity for planning calls whose
        request is still arriving (the health service has its own threads).
    max_concurrent_streams : int
        Concurrent calls per client connection (HTTP/2
        SETTINGS_MAX_CONCURRENT_STREAMS); more wait on the client's side.
    max_request_seconds : float
        The server's own bound on one request, from its arrival, whatever
        the client's deadline (default 900 s: the largest task time limit,
        600 s, plus the certificate check); past it the worker is killed and
        the request answered DEADLINE_EXCEEDED naming this limit.
    request_arrival_seconds : float
        Time a planning call's request message may take to arrive once the
        call has started; a call still waiting for it then is cancelled.
    health_threads : int
        Threads of the health and reflection services (never shared with
        planning calls, so health checks are answered while planning is
        saturated).
    shutdown_grace_seconds : float
        On SIGTERM: time given to running requests before they are stopped
        (worker killed, answered UNAVAILABLE).
    drain_seconds : float
        On SIGTERM: time the server keeps answering NOT_SERVING to health
        checks (so that load balancers stop routing to it) before it stops
        accepting requests.
    max_operations : int
        Long-running operations (StartSynthesis) the server keeps, running
        or finished; when full of running ones a new one is refused with
        RESOURCE_EXHAUSTED, and the oldest finished ones make room.
    operation_keep_seconds : float
        How long a finished operation's result stays available to
        GetOperation and WaitOperation (it is then forgotten).
    ray : str
        The address of a Ray cluster (``HOST:PORT`` or ``"auto"``; ``""``,
        the default: none) whose nodes have finemotion installed: a
        DesignTolerance request then runs its probes there as Ray tasks (a
        grid all at once, a frontier one per round as without Ray), from a
        worker process that is not under ``request_memory_bytes`` (a Ray
        driver maps the cluster's object store; the probes run under the
        cluster's limits).  Its deadline still holds.
    """

    workers: int = field(default_factory=_default_workers)
    max_queued_requests: int = 64
    max_message_bytes: int = 16 * 1024 * 1024
    max_simulation_runs: int = 10_000
    max_tolerance_probes: int = 256
    limits: Limits = Limits()
    strategy_limits: StrategyLimits = StrategyLimits()
    request_memory_bytes: int = 4 * 2**30
    extra_rpcs: int = 32
    max_concurrent_streams: int = 32
    max_request_seconds: float = 900.0
    request_arrival_seconds: float = 10.0
    health_threads: int = 8
    shutdown_grace_seconds: float = 10.0
    drain_seconds: float = 0.0
    max_operations: int = 64
    operation_keep_seconds: float = 3600.0
    ray: str = ""

    @property
    def planning_threads(self) -> int:
        """gRPC threads for planning calls: every admitted request holds one."""
        return self.workers + self.max_queued_requests + self.extra_rpcs

    @property
    def transport_message_bytes(self) -> int:
        """The transport's hard cap on a message (above ``max_message_bytes``,
        so that the service itself answers oversized requests)."""
        return self.max_message_bytes + max(1024 * 1024, self.max_message_bytes)


def format_bytes(n: int) -> str:
    """``4 GiB``, ``512 MiB``, ``3.5 MiB``: a byte count for messages."""
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            value = n / size
            return f"{value:.0f} {unit}" if value == int(value) else f"{value:.1f} {unit}"
    return f"{n} bytes"


def parse_bytes(text: str) -> int:
    """``4G``, ``512M``, ``64k``, ``1000`` (bytes): a byte count from the command line."""
    t = text.strip().upper().removesuffix("B").removesuffix("I")
    scale = {"K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}
    factor = 1
    if t and t[-1] in scale:
        factor, t = scale[t[-1]], t[:-1]
    value = float(t)
    if not value >= 0 or value == float("inf"):
        raise ValueError(f"not a byte count: {text!r}")
    return int(value * factor)


def task_limit_violations(msg: task_pb2.Task, limits: Limits) -> List[LimitViolation]:
    """The limits a task exceeds, as (limit name, field, description).

    Only "too large" is a limit; a malformed value (a negative number of
    directions, say) is a plain invalid argument and is not listed here.
    """
    out: List[LimitViolation] = []

    def exceeds(limit: str, subject: str, what: str, value, bound) -> None:
        out.append((limit, subject, f"{what} {value:g} exceeds the limit {limit} = {bound:g}"))

    polygons = [("start.points", msg.start.points), ("goal.points", msg.goal.points)]
    if msg.HasField("robot"):
        polygons.append(("robot.points", msg.robot.points))
    if len(msg.obstacles) > limits.max_obstacles:
        exceeds("max_obstacles", "obstacles", "number of obstacles", len(msg.obstacles), limits.max_obstacles)
    else:
        polygons += [(f"obstacles[{i}].points", o.points) for i, o in enumerate(msg.obstacles)]
    for path, points in polygons:
        if len(points) > limits.max_vertices_per_polygon:
            exceeds(
                "max_vertices_per_polygon", path, "number of vertices", len(points), limits.max_vertices_per_polygon
            )
    total = (
        len(msg.start.points) + len(msg.goal.points) + len(msg.robot.points) + sum(len(o.points) for o in msg.obstacles)
    )
    if total > limits.max_total_vertices:
        exceeds("max_total_vertices", "task", "total number of vertices", total, limits.max_total_vertices)
    o = msg.options
    if o.max_motions > limits.max_motions:
        exceeds("max_motions", "options.max_motions", "options.max_motions", o.max_motions, limits.max_motions)
    if o.directions > limits.max_directions:
        exceeds("max_directions", "options.directions", "options.directions", o.directions, limits.max_directions)
    if math.isfinite(o.time_limit_seconds) and o.time_limit_seconds > limits.max_time_limit_seconds:
        exceeds(
            "max_time_limit_seconds",
            "options.time_limit_seconds",
            "options.time_limit_seconds",
            o.time_limit_seconds,
            limits.max_time_limit_seconds,
        )
    return out
