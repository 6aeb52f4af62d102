"""Structural validation of ``finemotion.v1.Strategy`` messages.

The strategy counterpart of :mod:`finemotion.taskmodel`, at the same layer:
the service checks a strategy sent to VerifyStrategy or SimulateStrategy
with it, and the command line a strategy file, so that both refuse the same
strategies with the same field paths.  It is pure: no file I/O and no gRPC.
"""

from __future__ import annotations

import math
from typing import List, Optional

from finemotion.v1 import strategy_pb2, task_pb2
from finemotion.taskmodel import FieldViolation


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
