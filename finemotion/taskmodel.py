"""Validation and conversion of ``finemotion.v1.Task`` messages.

This module is the only place where the wire form of a task (the proto
message, or its canonical JSON) meets the solver's :class:`finemotion.core.task.Task`.
It is pure: no file I/O and no gRPC.  Validation collects *every* problem it
can find, each as a :class:`FieldViolation` naming the field by its proto
path (``obstacles[2].points``, ``start.points[3].x``,
``uncertainty.velocity_angle``), so that a caller can report them all at once
(docs/DESIGN.md §2: "never a crash, never a silent repair").

Whether the start and goal meet free space depends on the C-space geometry,
which is computed elsewhere; :func:`validate_start_in_free_space` is the hook
to call once free space is known.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import NamedTuple, Optional, Sequence

import shapely
from google.protobuf import json_format
from shapely.geometry import Polygon, box

from finemotion.v1 import task_pb2
from finemotion.core import task as tm
from finemotion.core.frame import length_unit

#: Friction coefficients above this are treated as input errors: mu = 100 is
#: already a friction angle of 89.4 degrees, i.e. everything sticks.
MAX_FRICTION = 100.0
#: The floating-point range lengths may span (any unit of length): coordinates
#: within ±MAX_MAGNITUDE and a workspace side of at least MIN_SIDE keep every
#: quantity the planner derives, in its frame (finemotion.core.frame), a normal double.
MAX_MAGNITUDE = 1e30
MIN_SIDE = 1e-30


class FieldViolation(NamedTuple):
    """One problem with one field of a task.

    Attributes
    ----------
    field : str
        Path of the field in proto names, e.g. ``obstacles[2].points[0].x``;
        ``"task"`` when the problem concerns the whole message.
    description : str
        Why the value is rejected, in words a user can act on.
    """

    field: str
    description: str


class TaskValidationError(ValueError):
    """A task was rejected; ``violations`` lists every reason found.

    Parameters
    ----------
    violations : sequence of FieldViolation
        The problems, at least one.
    source : str, optional
        Where the task came from (e.g. a file name), for the message.
    """

    def __init__(self, violations: Sequence[FieldViolation], source: Optional[str] = None):
        self.violations: list[FieldViolation] = list(violations)
        self.source = source
        super().__init__(str(self))

    def __str__(self) -> str:
        head = f"invalid task {self.source}" if self.source else "invalid task"
        lines = [f"  {v.field}: {v.description}" for v in self.violations]
        return "\n".join([head + ":"] + lines)


@dataclass(frozen=True)
class Limits:
    """Size limits a service enforces on tasks (they bound planning cost).

    The defaults are the service's quotas (docs/service.md); in-process
    planning uses :data:`EMBEDDED_LIMITS`.

    Attributes
    ----------
    max_vertices_per_polygon, max_total_vertices, max_obstacles : int
        Geometry size limits.
    max_motions, max_directions : int
        Upper bounds for ``options.max_motions`` and ``options.directions``.
    max_time_limit_seconds : float
        Upper bound for ``options.time_limit_seconds``.
    max_coordinate_units : float
        Largest accepted coordinate magnitude, in the task's length units
        (``finemotion.core.frame.length_unit``: the power of two that brings the
        workspace's larger side into [16, 32)).  Beyond it the planner's
        snapping grid, 1e-9 units, would fall below the coordinates' own
        floating-point resolution.  Relative, so a task and the same task
        in other units of length are accepted alike.
    """

    max_vertices_per_polygon: int = 256
    max_total_vertices: int = 4096
    max_obstacles: int = 512
    max_motions: int = 8
    max_directions: int = 720
    max_time_limit_seconds: float = 600.0
    max_coordinate_units: float = 2.0**20


_DEFAULT_LIMITS = Limits()

#: The limits of in-process planning (the CLI without ``--server``, the
#: library): what the machine can plan rather than a shared server's quota.
#: A polygon of up to 4,096 vertices (a 1,000-tooth comb as one profile), a
#: task of up to 65,536, a time limit of up to a day, 3,600 directions (the
#: sweep's own bound); the number of motions keeps the service's bound, which
#: is the planner's.  The CLI's ``--max-vertices``, ``--max-total-vertices``
#: and ``--max-obstacles`` change them; the service's quotas are
#: :class:`Limits`' defaults (``finemotion serve --max-vertices`` and so on).
EMBEDDED_LIMITS = Limits(
    max_vertices_per_polygon=4096,
    max_total_vertices=65536,
    max_obstacles=4096,
    max_directions=3600,
    max_time_limit_seconds=86400.0,
)


# --------------------------------------------------------------------------
# Field checks.  Each appends its violations to ``out``; where a value feeds
# a later cross-field check, it returns the value (or None if unusable).


def _check_number(path: str, value: float, out: list[FieldViolation]) -> bool:
    if not math.isfinite(value):
        out.append(FieldViolation(path, f"not a finite number ({value})"))
        return False
    return True


def _check_ring(
    path: str, points, limits: Limits, out: list[FieldViolation], unit: Optional[float]
) -> Optional[Polygon]:
    """Check that ``points`` (repeated Vec2 at ``path``) form a simple polygon.

    ``unit`` is the task's length unit (None when the workspace is unusable,
    then only the floating-point range is checked).  Returns the shapely
    polygon when it is valid, else ``None``.
    """
    bound = MAX_MAGNITUDE if unit is None else min(MAX_MAGNITUDE, limits.max_coordinate_units * unit)
    n = len(points)
    if n > limits.max_vertices_per_polygon:
        # Checked first so that an oversized polygon costs no geometry work.
        out.append(FieldViolation(path, f"too many vertices: {n} > limit {limits.max_vertices_per_polygon}"))
        return None
    ok = True
    far = 0
    for i, p in enumerate(points):
        for axis in ("x", "y"):
            value = getattr(p, axis)
            if not _check_number(f"{path}[{i}].{axis}", value, out):
                ok = False
            elif abs(value) > bound and (far := far + 1) > 1:  # one violation per polygon is enough
                ok = False
            elif abs(value) > bound:
                why = (
                    f"outside the supported range ±{MAX_MAGNITUDE:g}"
                    if unit is None or bound == MAX_MAGNITUDE
                    else f"more than {limits.max_coordinate_units:g} times the task's length unit "
                    f"({unit:g}, from the workspace size) from the origin; move the task nearer "
                    "the origin or enlarge the workspace"
                )
                out.append(FieldViolation(f"{path}[{i}].{axis}", f"magnitude {abs(value):g} is {why}"))
                ok = False
    if n < 3:
        out.append(FieldViolation(path, f"a polygon needs at least 3 points, got {n}"))
        return None
    if not ok:
        return None
    coords = [(p.x, p.y) for p in points]
    for i in range(1, n):
        if coords[i] == coords[i - 1]:
            out.append(FieldViolation(f"{path}[{i}]", f"repeats the previous vertex {path}[{i - 1}]"))
            ok = False
    if coords[-1] == coords[0]:
        # The ring closes implicitly; a repeated closing vertex would be a
        # zero-length edge.
        out.append(
            FieldViolation(f"{path}[{n - 1}]", f"repeats the first vertex {path}[0] (do not close the ring explicitly)")
        )
        ok = False
    if not ok:
        return None
    poly = Polygon(coords)
    xmin, ymin, xmax, ymax = poly.bounds
    # Relative tolerance: rounding of collinear input leaves a tiny hull area.
    if poly.convex_hull.area <= 1e-12 * ((xmax - xmin) ** 2 + (ymax - ymin) ** 2):
        out.append(FieldViolation(path, "degenerate polygon: zero area (all vertices collinear)"))
        return None
    if not poly.is_valid:
        out.append(FieldViolation(path, f"polygon is not simple: {shapely.is_valid_reason(poly)}"))
        return None
    return poly


def _check_friction(path: str, value: float, out: list[FieldViolation]) -> None:
    if not _check_number(path, value, out):
        return
    if value < 0:
        out.append(FieldViolation(path, f"friction coefficient must not be negative, got {value:g}"))
    elif value > MAX_FRICTION:
        out.append(
            FieldViolation(path, f"friction coefficient {value:g} is implausibly large (more than {MAX_FRICTION:g})")
        )


def _check_workspace(msg, out: list[FieldViolation]) -> Optional[Polygon]:
    if not msg.HasField("workspace"):
        out.append(FieldViolation("workspace", "required"))
        return None
    ws = msg.workspace
    ok = True
    for corner in ("min", "max"):
        if not ws.HasField(corner):
            out.append(FieldViolation(f"workspace.{corner}", "required"))
            ok = False
            continue
        for axis in ("x", "y"):
            value = getattr(getattr(ws, corner), axis)
            if _check_number(f"workspace.{corner}.{axis}", value, out) and abs(value) > MAX_MAGNITUDE:
                out.append(
                    FieldViolation(
                        f"workspace.{corner}.{axis}",
                        f"magnitude {abs(value):g} is outside the supported range ±{MAX_MAGNITUDE:g}",
                    )
                )
                ok = False
            ok &= math.isfinite(value)
    if not ok:
        return None
    for axis in ("x", "y"):
        lo, hi = getattr(ws.min, axis), getattr(ws.max, axis)
        if lo >= hi:
            out.append(FieldViolation("workspace", f"min.{axis} ({lo:g}) must be less than max.{axis} ({hi:g})"))
            ok = False
    if ok and max(ws.max.x - ws.min.x, ws.max.y - ws.min.y) < MIN_SIDE:
        out.append(FieldViolation("workspace", f"smaller than the supported {MIN_SIDE:g} on both sides"))
        ok = False
    return box(ws.min.x, ws.min.y, ws.max.x, ws.max.y) if ok else None


def _check_uncertainty(msg, workspace: Optional[Polygon], out: list[FieldViolation]) -> None:
    if not msg.HasField("uncertainty"):
        # Required so that perfect sensing and control are never assumed by
        # omission; an explicit {} (all zero) is accepted.
        out.append(FieldViolation("uncertainty", "required (use zeros for perfect sensing and control)"))
        return
    u = msg.uncertainty
    if _check_number("uncertainty.position", u.position, out):
        if u.position < 0:
            out.append(FieldViolation("uncertainty.position", f"must not be negative, got {u.position:g}"))
        elif workspace is not None:
            xmin, ymin, xmax, ymax = workspace.bounds
            diagonal = math.hypot(xmax - xmin, ymax - ymin)
            if u.position > diagonal:
                out.append(
                    FieldViolation(
                        "uncertainty.position", f"{u.position:g} is larger than the workspace diagonal ({diagonal:g})"
                    )
                )
    if _check_number("uncertainty.velocity_angle", u.velocity_angle, out):
        if u.velocity_angle < 0:
            out.append(
                FieldViolation("uncertainty.velocity_angle", f"must not be negative, got {u.velocity_angle:g} rad")
            )
        elif u.velocity_angle >= math.pi / 2:
            out.append(
                FieldViolation(
                    "uncertainty.velocity_angle",
                    f"{u.velocity_angle:g} rad is not below pi/2: a control cone of half-angle >= 90 degrees "
                    "has no progress direction",
                )
            )


def _check_speed_min(msg, out: list[FieldViolation]) -> None:
    """``uncertainty.speed_min`` (docs/DESIGN.md §3.11): a finite fraction in (0, 1], and not
    with velocity sensing (the velocity model holds at the nominal speed only)."""
    u = msg.uncertainty
    if not msg.HasField("uncertainty") or not u.HasField("speed_min"):
        return
    name = "uncertainty.speed_min"
    if not _check_number(name, u.speed_min, out):
        return
    o = msg.options
    s = o.stop_speed_fraction or tm.DEFAULT_STOP_SPEED_FRACTION
    k = o.stop_speed_margin or tm.DEFAULT_STOP_SPEED_MARGIN
    floor = tm.may_end_speed(s, k) if math.isfinite(s) and math.isfinite(k) else 0.0
    if not 0 < u.speed_min <= 1:
        out.append(FieldViolation(name, f"must lie in (0, 1] (a fraction of the nominal speed), got {u.speed_min:g}"))
    elif u.speed_min < floor:
        out.append(
            FieldViolation(
                name,
                f"{u.speed_min:g} is below stop_speed_margin x stop_speed_fraction = {floor:g}: free flight that "
                "slow could read as stopped",
            )
        )
    elif u.HasField("velocity_sensing") and u.speed_min < 1:
        out.append(
            FieldViolation(
                name,
                "below 1 it cannot be declared with uncertainty.velocity_sensing (velocity termination is "
                "proved at the nominal speed only)",
            )
        )


def _check_velocity_sensing(msg, out: list[FieldViolation]) -> None:
    """``uncertainty.velocity_sensing`` ε_s (docs/DESIGN.md §3.8): finite, not negative, below the
    stop threshold s and at most (k − 1) s (k the stop-speed margin), so that the stop rule, which
    reads the observed speed, still fires on a part at rest and never on a slide faster than k s."""
    u = msg.uncertainty
    if not msg.HasField("uncertainty") or not u.HasField("velocity_sensing"):
        return
    name = "uncertainty.velocity_sensing"
    if not _check_number(name, u.velocity_sensing, out):
        return
    e = u.velocity_sensing
    if e < 0:
        out.append(FieldViolation(name, f"must not be negative, got {e:g}"))
        return
    o = msg.options
    s = o.stop_speed_fraction or tm.DEFAULT_STOP_SPEED_FRACTION
    k = o.stop_speed_margin or tm.DEFAULT_STOP_SPEED_MARGIN
    if not (math.isfinite(s) and math.isfinite(k) and 0 < s < 1 and k >= 1):
        return  # the options' own violations say why
    if not e < s:
        out.append(
            FieldViolation(
                name,
                f"{e:g} is not below the stop threshold {s:g} (options.stop_speed_fraction): "
                "a part at rest could read as moving and the stop rule might never fire",
            )
        )
    elif e > (k - 1) * s:
        out.append(
            FieldViolation(
                name,
                f"{e:g} exceeds (stop_speed_margin - 1) x stop_speed_fraction = {(k - 1) * s:g}: "
                "a slide the planner counts on could read as stopped (raise options.stop_speed_margin)",
            )
        )


def _check_options(msg, limits: Limits, out: list[FieldViolation]) -> None:
    o = msg.options  # An absent message reads as all zeros, i.e. all defaults.

    def bad(name: str, reason: str) -> None:
        out.append(FieldViolation(f"options.{name}", reason))

    if o.prefer_velocity and not (msg.HasField("uncertainty") and msg.uncertainty.HasField("velocity_sensing")):
        bad("prefer_velocity", "needs uncertainty.velocity_sensing (a VELOCITY predicate reads the observed velocity)")

    if o.max_motions < 0 or o.max_motions > limits.max_motions:
        bad("max_motions", f"must be between 1 and {limits.max_motions} (0 for the default), got {o.max_motions}")
    if o.directions != 0 and not 4 <= o.directions <= limits.max_directions:
        bad("directions", f"must be between 4 and {limits.max_directions} (0 for the default), got {o.directions}")
    if _check_number("options.time_limit_seconds", o.time_limit_seconds, out):
        if o.time_limit_seconds < 0 or o.time_limit_seconds > limits.max_time_limit_seconds:
            bad(
                "time_limit_seconds",
                f"must be positive and at most {limits.max_time_limit_seconds:g} s (0 for the default), "
                f"got {o.time_limit_seconds:g}",
            )
    if _check_number("options.stop_speed_fraction", o.stop_speed_fraction, out):
        if o.stop_speed_fraction != 0 and not 0 < o.stop_speed_fraction < 1:
            bad("stop_speed_fraction", f"must lie strictly between 0 and 1, got {o.stop_speed_fraction:g}")
    if _check_number("options.settle_time", o.settle_time, out):
        if o.settle_time < 0:
            bad("settle_time", f"must be positive (0 for the default), got {o.settle_time:g}")
    if _check_number("options.min_margin", o.min_margin, out):
        if not 0 <= o.min_margin < math.pi:
            bad("min_margin", f"must lie in [0, pi) rad, got {o.min_margin:g}")
    if _check_number("options.stop_speed_margin", o.stop_speed_margin, out):
        if o.stop_speed_margin != 0 and not 1 <= o.stop_speed_margin <= MAX_STOP_SPEED_MARGIN:
            bad(
                "stop_speed_margin",
                f"must lie in [1, {MAX_STOP_SPEED_MARGIN:g}] (0 for the default), got {o.stop_speed_margin:g}",
            )
    accel_ok = _check_number("options.acceleration_time", o.acceleration_time, out)
    if accel_ok and not 0 <= o.acceleration_time <= MAX_ACCELERATION_TIME:
        bad(
            "acceleration_time",
            f"must be positive and at most {MAX_ACCELERATION_TIME:g} s (0 for the default), "
            f"got {o.acceleration_time:g}",
        )
        accel_ok = False
    if _check_number("options.time_constant", o.time_constant, out):
        if o.time_constant < 0:
            bad("time_constant", f"must not be negative (0 or absent: not declared), got {o.time_constant:g}")
        elif o.time_constant > 0:
            _check_dynamics(o, accel_ok, bad)


def _check_dynamics(o, accel_ok: bool, bad) -> None:
    """The stop rule's times against the declared time constant τ (docs/DESIGN.md §3.1, "Stopping").

    From rest the speed reaches the threshold s after t_s = −τ ln(1 − s):
    the stop rule must not be armed by time before then, and a dip below the
    threshold as long as t_s (the part recovering after an impact) must not
    pass for a stop; both times must be at least ``ACCELERATION_MARGIN`` t_s.
    Options already reported invalid are not checked again.
    """
    s = o.stop_speed_fraction or tm.DEFAULT_STOP_SPEED_FRACTION
    if not (math.isfinite(s) and 0 < s < 1):
        return
    t_s = tm.threshold_time(o.time_constant, s)
    need = tm.ACCELERATION_MARGIN * t_s
    why = (
        f"the declared time_constant {o.time_constant:g} s needs t_s = -tau ln(1 - {s:g}) = {t_s:.4g} s "
        f"to reach the stop threshold from rest; at least {tm.ACCELERATION_MARGIN:g} t_s = {need:.4g} s is required"
    )
    if accel_ok:
        a = o.acceleration_time or tm.DEFAULT_ACCELERATION_TIME
        if a < need:
            given = f"{a:g} s" + ("" if o.acceleration_time else " (the default)")
            bad("acceleration_time", f"{given} is too short: {why} (else the stop rule may arm before the part moves)")
    if math.isfinite(o.settle_time) and o.settle_time >= 0:
        t = o.settle_time or tm.DEFAULT_SETTLE_TIME
        if t < need:
            given = f"{t:g} s" + ("" if o.settle_time else " (the default)")
            bad(
                "settle_time",
                f"{given} is too short: {why} (else the part recovering from an impact may pass for stopped)",
            )


def validate_task(msg: task_pb2.Task, limits: Limits = _DEFAULT_LIMITS) -> list[FieldViolation]:
    """Find every problem with a task message that needs no C-space geometry.

    Parameters
    ----------
    msg : finemotion.v1.Task
        The task as received.
    limits : Limits, optional
        Size limits to enforce.

    Returns
    -------
    list of FieldViolation
        Empty if the task is acceptable.
    """
    out: list[FieldViolation] = []
    polygons = [msg.start.points, msg.goal.points, msg.robot.points] + [o.points for o in msg.obstacles]
    total = sum(len(p) for p in polygons)
    if total > limits.max_total_vertices:
        out.append(FieldViolation("task", f"too many vertices in total: {total} > limit {limits.max_total_vertices}"))

    workspace = _check_workspace(msg, out)
    unit = None if workspace is None else length_unit(workspace.bounds)

    if msg.HasField("robot"):
        _check_ring("robot.points", msg.robot.points, limits, out, unit)

    if len(msg.obstacles) > limits.max_obstacles:
        # Do not spend time on each of an excessive number of obstacles.
        out.append(
            FieldViolation("obstacles", f"too many obstacles: {len(msg.obstacles)} > limit {limits.max_obstacles}")
        )
    else:
        for i, obstacle in enumerate(msg.obstacles):
            _check_ring(f"obstacles[{i}].points", obstacle.points, limits, out, unit)
            if obstacle.HasField("friction"):
                _check_friction(f"obstacles[{i}].friction", obstacle.friction, out)

    regions = {}
    for name in ("start", "goal"):
        if not msg.HasField(name):
            out.append(FieldViolation(name, "required"))
        else:
            regions[name] = _check_ring(f"{name}.points", getattr(msg, name).points, limits, out, unit)
    if workspace is not None:
        start, goal = regions.get("start"), regions.get("goal")
        if start is not None and not start.intersects(workspace):
            out.append(FieldViolation("start", "start region lies outside the workspace"))
        # The goal set must be 2-D: a goal that only touches the box could
        # never be recognized by position.
        if goal is not None and goal.intersection(workspace).area <= 0:
            out.append(FieldViolation("goal", "goal region is empty after intersecting it with the workspace"))

    _check_uncertainty(msg, workspace, out)

    if msg.HasField("friction"):
        _check_friction("friction", msg.friction, out)
    elif any(not o.HasField("friction") for o in msg.obstacles):
        out.append(FieldViolation("friction", "required when an obstacle has no friction of its own"))

    _check_options(msg, limits, out)
    _check_velocity_sensing(msg, out)
    _check_speed_min(msg, out)
    _check_tolerances(msg, workspace, out)
    return out


#: Largest orientation error accepted (radians): the widened contact arcs
#: stay far from degenerate, and a part that may turn by more is not a
#: fine-motion task.
MAX_ORIENTATION_ERROR = 0.2
#: Longest acceleration time accepted (seconds): a motion that sticks at once
#: waits this long before its stop rule is armed, and a part that needs
#: longer to get going is not doing fine motion.
MAX_ACCELERATION_TIME = 10.0
#: Largest stop-speed margin factor accepted.
MAX_STOP_SPEED_MARGIN = 10.0


def _check_tolerances(msg, workspace: Optional[Polygon], out: list[FieldViolation]) -> None:
    t = msg.tolerances
    if _check_number("tolerances.geometry", t.geometry, out):
        if t.geometry < 0:
            out.append(FieldViolation("tolerances.geometry", f"must not be negative, got {t.geometry:g}"))
        elif workspace is not None and math.isfinite(msg.uncertainty.position):
            xmin, ymin, xmax, ymax = workspace.bounds
            diagonal = math.hypot(xmax - xmin, ymax - ymin)
            if msg.uncertainty.position + t.geometry > diagonal:
                out.append(
                    FieldViolation(
                        "tolerances.geometry",
                        f"uncertainty.position + tolerances.geometry = {msg.uncertainty.position + t.geometry:g} "
                        f"is larger than the workspace diagonal ({diagonal:g})",
                    )
                )
    if _check_number("tolerances.orientation", t.orientation, out):
        if not 0 <= t.orientation <= MAX_ORIENTATION_ERROR:
            out.append(
                FieldViolation(
                    "tolerances.orientation",
                    f"must lie in [0, {MAX_ORIENTATION_ERROR:g}] rad, got {t.orientation:g}",
                )
            )
        elif t.orientation > 0 and msg.HasField("robot"):
            out.append(
                FieldViolation(
                    "tolerances.orientation",
                    "not supported for a polygonal robot yet: turning the part moves its C-surfaces "
                    "(by up to its radius times the angle), which the planner does not model; use 0",
                )
            )
    default_friction = msg.friction if msg.HasField("friction") else None
    for name in ("friction_min", "friction_max"):
        if t.HasField(name):
            _check_friction(f"tolerances.{name}", getattr(t, name), out)
    for i, ob in enumerate(msg.obstacles):
        mu = ob.friction if ob.HasField("friction") else default_friction
        if mu is None or not math.isfinite(mu):
            continue
        for name, sign in (("friction_min", 1), ("friction_max", -1)):
            own = ob.HasField(name)
            if own:
                _check_friction(f"obstacles[{i}].{name}", getattr(ob, name), out)
            value = getattr(ob, name) if own else getattr(t, name) if t.HasField(name) else mu
            if not math.isfinite(value):
                continue
            if sign * (mu - value) < 0:
                field = f"obstacles[{i}].{name}" if own else f"tolerances.{name}"
                side = "more" if sign > 0 else "less"
                out.append(
                    FieldViolation(
                        field,
                        f"{value:g} is {side} than the friction {mu:g} of obstacles[{i}]: "
                        "a friction range must contain the nominal friction",
                    )
                )


def validate_start_in_free_space(task: tm.Task, free_region) -> list[FieldViolation]:
    """Check that start and goal meet free space (needs the C-space geometry).

    Parameters
    ----------
    task : finemotion.core.task.Task
        A converted (hence already validated) task.
    free_region : shapely geometry
        Free space F, closed (contact configurations belong to it).

    Returns
    -------
    list of FieldViolation
        Violations for fields ``start`` and ``goal``; empty if both meet F.
    """
    out = []
    # ``intersects`` (not area) so that a start region touching F only along
    # a C-surface, e.g. resting on a surface, is still accepted.
    if not Polygon(task.start).intersects(free_region):
        out.append(
            FieldViolation(
                "start", "start region does not meet free space (it lies inside obstacles or outside the workspace)"
            )
        )
    if not Polygon(task.goal).intersects(free_region):
        out.append(FieldViolation("goal", "goal does not meet free space"))
    return out


def _ring(points) -> tm.Ring:
    return tuple((float(p.x), float(p.y)) for p in points)


def task_from_proto(msg: task_pb2.Task, limits: Limits = _DEFAULT_LIMITS) -> tm.Task:
    """Validate a task message and convert it to the solver's :class:`Task`.

    Absent obstacle friction takes the task's friction; zero or absent
    options take the defaults of :mod:`finemotion.core.task`.

    Raises
    ------
    TaskValidationError
        With every violation found by :func:`validate_task`.
    """
    violations = validate_task(msg, limits)
    if violations:
        raise TaskValidationError(violations)
    # Validation guarantees the task friction is present whenever an obstacle
    # lacks its own, so 0.0 here is never used for an actual surface.
    friction = msg.friction if msg.HasField("friction") else 0.0
    o = msg.options
    options = tm.Options(
        max_motions=o.max_motions or tm.DEFAULT_MAX_MOTIONS,
        directions=o.directions or tm.DEFAULT_DIRECTIONS,
        time_limit_seconds=o.time_limit_seconds or tm.DEFAULT_TIME_LIMIT_SECONDS,
        stop_speed_fraction=o.stop_speed_fraction or tm.DEFAULT_STOP_SPEED_FRACTION,
        settle_time=o.settle_time or tm.DEFAULT_SETTLE_TIME,
        min_margin=o.min_margin,
        acceleration_time=o.acceleration_time or tm.DEFAULT_ACCELERATION_TIME,
        time_constant=o.time_constant,
        stop_speed_margin=o.stop_speed_margin or tm.DEFAULT_STOP_SPEED_MARGIN,
        prefer_velocity=o.prefer_velocity,
    )
    ws = msg.workspace
    return tm.Task(
        name=msg.name,
        description=msg.description,
        robot=_ring(msg.robot.points) if msg.HasField("robot") else None,
        obstacles=tuple(_obstacle(ob, friction, msg.tolerances) for ob in msg.obstacles),
        workspace=(ws.min.x, ws.min.y, ws.max.x, ws.max.y),
        start=_ring(msg.start.points),
        goal=_ring(msg.goal.points),
        eps_c=msg.uncertainty.position,
        eps_v=msg.uncertainty.velocity_angle,
        friction=friction,
        options=options,
        tolerances=tm.Tolerances(geometry=msg.tolerances.geometry, orientation=msg.tolerances.orientation),
        eps_s=msg.uncertainty.velocity_sensing if msg.uncertainty.HasField("velocity_sensing") else None,
        speed_min=msg.uncertainty.speed_min if msg.uncertainty.HasField("speed_min") else None,
    )


def _obstacle(ob, friction: float, tol) -> tm.Obstacle:
    mu = ob.friction if ob.HasField("friction") else friction

    def bound(name: str) -> Optional[float]:
        if ob.HasField(name):
            return getattr(ob, name)
        if tol.HasField(name):
            return getattr(tol, name)
        return None

    return tm.Obstacle(_ring(ob.points), mu, bound("friction_min"), bound("friction_max"))


_AT_PATH = re.compile(r' at "?Task((?:\.\w+|\[\d+\])*)"?')
_FAILED_FIELD = re.compile(r"Failed to parse (\w+) field: ")
_UNKNOWN_FIELD = re.compile(r'has no field named "(\w+)"')


def _snake(path: str) -> str:
    return re.sub(r"[A-Z]", lambda m: "_" + m.group(0).lower(), path)


def _parse_error_violation(error: json_format.ParseError) -> FieldViolation:
    """Turn a json_format error into a violation naming the field if it can."""
    text = str(error)
    if text.startswith("Failed to load JSON: "):
        return FieldViolation("task", "invalid JSON: " + text[len("Failed to load JSON: ") :].rstrip("."))
    chain = _FAILED_FIELD.findall(text)
    at = _AT_PATH.search(text)
    if at:
        # The location names the message; the chain of "Failed to parse X
        # field" names may go one field deeper (a wrongly typed repeated field).
        located = at.group(1).lstrip(".")
        depth = len(re.findall(r"\w+", re.sub(r"\[\d+\]", "", located)))
        parts = ([located] if located else []) + chain[depth:]
        unknown = _UNKNOWN_FIELD.search(text)
        if unknown:
            parts.append(unknown.group(1))
    else:
        # Without a location the chain still gives the path (without
        # repeated-field indices).
        parts = chain
    field = _snake(".".join(parts)) if parts else "task"
    reason = _AT_PATH.sub("", _FAILED_FIELD.sub("", text), count=1)
    return FieldViolation(field, " ".join(reason.split()).rstrip("."))


def parse_task_json(text: str, limits: Limits = _DEFAULT_LIMITS) -> tuple[task_pb2.Task, tm.Task]:
    """Parse the canonical JSON form of a task, validate and convert it.

    Unknown fields are errors, not ignored: a misspelt option must not
    silently fall back to its default.

    Returns
    -------
    (finemotion.v1.Task, finemotion.core.task.Task)

    Raises
    ------
    TaskValidationError
        For malformed JSON (with line and column), a field of the wrong type
        or name, and every violation of :func:`validate_task`.
    """
    msg = task_pb2.Task()
    try:
        json_format.Parse(text, msg)
    except json_format.ParseError as e:
        raise TaskValidationError([_parse_error_violation(e)]) from None
    # json_format accepts any JSON value at the top level (``[]`` parses as
    # an empty task); valid JSON starting with "{" is an object.
    if not text.lstrip(" \t\r\n").startswith("{"):
        raise TaskValidationError([FieldViolation("task", "a task must be a JSON object")])
    return msg, task_from_proto(msg, limits)
