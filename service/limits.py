"""Service configuration, size limits and request validation.

Validation of a task is :func:`solver.taskmodel.validate_task`; this module
adds what is specific to the service: which violations are *limits* (answered
with RESOURCE_EXHAUSTED and the limit's name rather than INVALID_ARGUMENT),
the fields of the requests around the task, and a structural check of a
strategy sent by a client.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import List, Optional

from finemotion.v1 import strategy_pb2, task_pb2
from solver.taskmodel import FieldViolation, Limits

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
        Largest request and response message (gRPC refuses larger ones with
        RESOURCE_EXHAUSTED).
    max_simulation_runs : int
        Upper bound of ``SimulateStrategyRequest.runs``.
    limits : solver.taskmodel.Limits
        Size limits of tasks (vertices, obstacles, directions, motions, time).
    extra_rpcs : int
        Concurrent RPCs admitted on top of the pool's capacity, for cheap
        calls (health checks, reflection) that never wait for a worker.
    shutdown_grace_seconds : float
        On SIGTERM: time given to running requests before they are cancelled.
    drain_seconds : float
        On SIGTERM: time the server keeps answering NOT_SERVING to health
        checks (so that load balancers stop routing to it) before it stops
        accepting requests.
    """

    workers: int = field(default_factory=_default_workers)
    max_queued_requests: int = 64
    max_message_bytes: int = 16 * 1024 * 1024
    max_simulation_runs: int = 10_000
    limits: Limits = Limits()
    extra_rpcs: int = 16
    shutdown_grace_seconds: float = 10.0
    drain_seconds: float = 0.0

    @property
    def maximum_concurrent_rpcs(self) -> int:
        return self.workers + self.max_queued_requests + self.extra_rpcs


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
            exceeds("max_vertices_per_polygon", path, "number of vertices", len(points),
                    limits.max_vertices_per_polygon)
    total = len(msg.start.points) + len(msg.goal.points) + len(msg.robot.points) + sum(
        len(o.points) for o in msg.obstacles)
    if total > limits.max_total_vertices:
        exceeds("max_total_vertices", "task", "total number of vertices", total, limits.max_total_vertices)
    o = msg.options
    if o.max_motions > limits.max_motions:
        exceeds("max_motions", "options.max_motions", "options.max_motions", o.max_motions, limits.max_motions)
    if o.directions > limits.max_directions:
        exceeds("max_directions", "options.directions", "options.directions", o.directions,
                limits.max_directions)
    if math.isfinite(o.time_limit_seconds) and o.time_limit_seconds > limits.max_time_limit_seconds:
        exceeds("max_time_limit_seconds", "options.time_limit_seconds", "options.time_limit_seconds",
                o.time_limit_seconds, limits.max_time_limit_seconds)
    return out


def _check_ring(path: str, ring: task_pb2.Polygon, out: List[FieldViolation]) -> None:
    if len(ring.points) < 3:
        out.append(FieldViolation(f"{path}.points", f"a polygon needs at least 3 points, got {len(ring.points)}"))
    for i, p in enumerate(ring.points):
        for axis in ("x", "y"):
            value = getattr(p, axis)
            if not math.isfinite(value):
                out.append(FieldViolation(f"{path}.points[{i}].{axis}", f"not a finite number ({value})"))


def _check_areas(path: str, areas, out: List[FieldViolation]) -> None:
    for i, area in enumerate(areas):
        _check_ring(f"{path}[{i}].exterior", area.exterior, out)
        for j, hole in enumerate(area.holes):
            _check_ring(f"{path}[{i}].holes[{j}]", hole, out)


def validate_strategy(msg: Optional[strategy_pb2.Strategy], has_field: bool,
                      path: str = "strategy") -> List[FieldViolation]:
    """Structural problems of a strategy sent by a client.

    This is not the certificate check: it only makes sure the executor and
    the checker get something they can read (levels with policies, finite
    directions, polygons with at least three finite vertices).
    """
    if not has_field:
        return [FieldViolation(path, "required")]
    out: List[FieldViolation] = []
    if not msg.levels:
        out.append(FieldViolation(f"{path}.levels", "a strategy needs at least one level"))
    for li, level in enumerate(msg.levels):
        lp = f"{path}.levels[{li}]"
        if not level.policy:
            out.append(FieldViolation(f"{lp}.policy", "a level needs at least one policy region"))
        for ri, region in enumerate(level.policy):
            rp = f"{lp}.policy[{ri}]"
            _check_areas(f"{rp}.observation", region.observation, out)
            if not region.done and not math.isfinite(region.direction):
                out.append(FieldViolation(f"{rp}.direction", f"not a finite number ({region.direction})"))
            pred = region.predicate
            for name in ("speed_threshold", "settle_time", "max_duration"):
                value = getattr(pred, name)
                if not math.isfinite(value) or value < 0:
                    out.append(FieldViolation(f"{rp}.predicate.{name}",
                                              f"must be a finite number >= 0, got {value}"))
    return out
