"""Structural validation of a strategy (:class:`finemotion.model.Strategy`).

The strategy counterpart of :mod:`finemotion.taskmodel`, at the same layer:
the service checks a strategy sent to VerifyStrategy or SimulateStrategy
with it, and the command line a strategy file, so that both refuse the same
strategies with the same field paths.  It is pure: no file I/O and no gRPC.

It lives beside the model rather than in it: :mod:`finemotion.model` only
mirrors the messages and decides no meaning (a non-finite direction parses),
while this module says what the executor and the checker need to read a
strategy at all.

Example
-------
>>> from finemotion.model import Strategy
>>> s = Strategy.from_dict({"levels": [{"level": 1, "policy": [{"direction": "NaN"}]}]})
>>> [f"{v.field}: {v.description}" for v in validate_strategy(s)]
['strategy.levels[0].policy[0].direction: not a finite number (nan)']
>>> validate_strategy(None)
[FieldViolation(field='strategy', description='required')]
"""

from __future__ import annotations

import math
from typing import List, Optional, Sequence

from finemotion.model import Area, Polygon, Strategy, TerminationPredicate
from finemotion.taskmodel import FieldViolation

_NO_POLYGON = Polygon()
_NO_PREDICATE = TerminationPredicate()


def _check_ring(path: str, ring: Optional[Polygon], out: List[FieldViolation]) -> None:
    points = (ring or _NO_POLYGON).points
    if len(points) < 3:
        out.append(FieldViolation(f"{path}.points", f"a polygon needs at least 3 points, got {len(points)}"))
    for i, p in enumerate(points):
        for axis in ("x", "y"):
            value = getattr(p, axis)
            if not math.isfinite(value):
                out.append(FieldViolation(f"{path}.points[{i}].{axis}", f"not a finite number ({value})"))


def _check_areas(path: str, areas: Sequence[Area], out: List[FieldViolation]) -> None:
    for i, area in enumerate(areas):
        _check_ring(f"{path}[{i}].exterior", area.exterior, out)
        for j, hole in enumerate(area.holes):
            _check_ring(f"{path}[{i}].holes[{j}]", hole, out)


def validate_strategy(strategy: Optional[Strategy], path: str = "strategy") -> List[FieldViolation]:
    """Structural problems of a strategy (``None``: the request carried none).

    This is not the certificate check: it only makes sure the executor and
    the checker get something they can read (levels with policies, finite
    directions, polygons with at least three finite vertices).  Field paths
    use the proto field names (``strategy.levels[0].policy[1].predicate.settle_time``).
    """
    if strategy is None:
        return [FieldViolation(path, "required")]
    out: List[FieldViolation] = []
    if not strategy.levels:
        out.append(FieldViolation(f"{path}.levels", "a strategy needs at least one level"))
    for li, level in enumerate(strategy.levels):
        lp = f"{path}.levels[{li}]"
        if not level.policy:
            out.append(FieldViolation(f"{lp}.policy", "a level needs at least one policy region"))
        for ri, region in enumerate(level.policy):
            rp = f"{lp}.policy[{ri}]"
            _check_areas(f"{rp}.observation", region.observation, out)
            if not region.done and not region.failed and not math.isfinite(region.direction):
                out.append(FieldViolation(f"{rp}.direction", f"not a finite number ({region.direction})"))
            pred = region.predicate or _NO_PREDICATE
            for name in ("speed_threshold", "settle_time", "max_duration", "ball_radius"):
                value = getattr(pred, name)
                if not math.isfinite(value) or value < 0:
                    out.append(FieldViolation(f"{rp}.predicate.{name}", f"must be a finite number >= 0, got {value}"))
    return out
