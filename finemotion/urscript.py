"""Export a strategy as a URScript program for Universal Robots e-Series arms (docs/robot.md).

The program is the robot-side executor (:mod:`finemotion.executor`) written
in URScript: the strategy's levels L … 1 as a state machine (LMT's recursive
strategy unrolled, docs/DESIGN.md §1), the policy-region lookup from the
sensed position, each region's command as a ``force_mode`` motion (the
generalized damper f = b(v − v0) of LMT §2.1 with v0 the commanded
velocity), the termination predicates as guards (STICK: the speed stays
below a threshold for a settle time once armed; POSITION, LMT §2.5 (1): the
disk of the predicate's radius about the sensed position lies inside its
polygon; a strategy with a VELOCITY predicate is refused, naming it), and a
fault, a recognized failure or the goal reported with ``popup``.

The export is built in two steps: :func:`build_program` reads the strategy
into a :class:`Program` (flat tables of numbers, exactly what the script
holds), and :func:`render` prints it.  The program has **not been run on
hardware**; the header of every generated file says so.

Only the standard library is used; the strategy is read as the executor
reads it (:class:`finemotion.executor.Executor`, which calls
:func:`~finemotion.executor.check_supported`), so the program accepts
exactly the strategies the executor runs.

Example
-------
>>> strategy = {"levels": [{"level": 1, "policy": [
...     {"observation": [{"exterior": {"points": [
...         {"x": -1, "y": -1}, {"x": 1, "y": -1}, {"x": 1, "y": 1}, {"x": -1, "y": 1}]}}],
...      "direction": -1.5707963267948966,
...      "predicate": {"kind": "PREDICATE_KIND_STICK", "speedThreshold": 0.05, "settleTime": 0.2}}]}]}
>>> program = build_program(strategy, URScriptOptions(unit_m=0.001))
>>> program.region_kind, program.level_numbers
((0,), (1,))
>>> "force_mode(" in render(program)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any, List, Optional, Sequence, Tuple

from finemotion.executor import (
    DEFAULT_ACCELERATION_TIME,
    DEFAULT_CONTROL_PERIOD,
    DEFAULT_SETTLE_TIME,
    DEFAULT_SPEED_THRESHOLD,
    Executor,
    UnsupportedStrategy,
    boundary_tolerance,
)
from finemotion.model import ModelAssumptions, PredicateKind, Strategy, TerminationPredicate

#: Region kinds in the program's ``FM_REG_KIND`` table.
KIND_MOVE = 0
KIND_DONE = 1
KIND_FAILED = 2

#: The default task frame: the task plane is the robot base's x–z plane, task
#: x along base x, task y along base z (up), origin at the base origin.  A
#: rotation of +90° about base x (axis-angle ``[π/2, 0, 0]``) maps the
#: frame's y axis onto base z.
DEFAULT_TASK_FRAME = (0.0, 0.0, 0.0, math.pi / 2, 0.0, 0.0)
#: The push force b·|v0| of the damper (newtons) unless asked otherwise.
DEFAULT_PUSH_FORCE = 10.0
#: ``force_mode_set_damping`` (UR's range [0, 1]) unless asked otherwise.
DEFAULT_DAMPING = 0.005
#: ``force_mode_set_gain_scaling`` (UR's range [0, 2]) unless asked otherwise.
DEFAULT_GAIN_SCALING = 0.5
#: Largest deviation of the non-compliant axes (metres, radians) unless asked otherwise.
DEFAULT_DEVIATION_M = 0.005
DEFAULT_DEVIATION_RAD = 0.05
#: Longest failure message put in a popup (characters).
MAX_MESSAGE = 120


class ExportError(ValueError):
    """A strategy or an option the exporter cannot turn into a program; ``field`` names it."""

    def __init__(self, field: str, reason: str):
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


@dataclass(frozen=True)
class URScriptOptions:
    """How the task maps onto the arm (docs/robot.md, "The mapping").

    Parameters
    ----------
    unit_m : float
        Metres per length unit of the task (required: never guessed).
    task_frame : tuple of 6 floats
        The pose of the task's frame in the robot base frame,
        ``(x, y, z, rx, ry, rz)`` in metres and axis-angle radians: task x
        runs along the frame's x axis, task y along its y axis; the frame's
        z axis is the plane's normal.  Default :data:`DEFAULT_TASK_FRAME`.
    speed_mps : float, optional
        The nominal speed |v0| in metres per second; default one task
        length unit per second (the strategy's ``nominalSpeed``).
    push_force_n : float
        The damper's force b·|v0| along the commanded direction (newtons).
    damping : float
        ``force_mode_set_damping`` argument, in [0, 1].
    gain_scaling : float
        ``force_mode_set_gain_scaling`` argument, in (0, 2].
    deviation_m, deviation_rad : float
        ``force_mode`` limits of the non-compliant axes (the plane's normal
        and the three rotations).
    name : str
        The URScript program name (letters, digits, underscores).
    """

    unit_m: float
    task_frame: Tuple[float, float, float, float, float, float] = DEFAULT_TASK_FRAME
    speed_mps: Optional[float] = None
    push_force_n: float = DEFAULT_PUSH_FORCE
    damping: float = DEFAULT_DAMPING
    gain_scaling: float = DEFAULT_GAIN_SCALING
    deviation_m: float = DEFAULT_DEVIATION_M
    deviation_rad: float = DEFAULT_DEVIATION_RAD
    name: str = "finemotion_strategy"


@dataclass(frozen=True)
class Program:
    """A strategy as the program's tables (every number as the script holds it).

    Rings are stored flat: ring ``k`` has the points
    ``(px[ring_start[k] + i], py[ring_start[k] + i])`` for ``i <
    ring_len[k]``.  Area ``a`` has exterior ring ``area_ext[a]`` and holes
    ``hole_ring[area_hole_start[a] + j]`` for ``j < area_hole_count[a]``.
    Region ``r`` holds the areas ``reg_area_start[r]`` … ``+ reg_area_count[r]``;
    level ``l`` (index into ``strategy.levels``) holds the regions
    ``level_reg_start[l]`` … ``+ level_reg_count[l]``, first match wins.
    """

    options: URScriptOptions
    task_name: str
    task_hash: str
    epsilon_c: float
    tolerance: float
    acceleration_time: float
    control_period: float
    speed_mps: float  # nominal speed |v0| in metres per second
    speed_task: float  # nominal speed in task length units per second
    px: Tuple[float, ...]
    py: Tuple[float, ...]
    ring_start: Tuple[int, ...]
    ring_len: Tuple[int, ...]
    area_ext: Tuple[int, ...]
    area_hole_start: Tuple[int, ...]
    area_hole_count: Tuple[int, ...]
    hole_ring: Tuple[int, ...]
    region_kind: Tuple[int, ...]
    reg_area_start: Tuple[int, ...]
    reg_area_count: Tuple[int, ...]
    reg_theta: Tuple[float, ...]
    reg_dx: Tuple[float, ...]
    reg_dy: Tuple[float, ...]
    reg_threshold: Tuple[float, ...]  # speed fraction of the nominal speed
    reg_settle: Tuple[float, ...]
    reg_pos_ring: Tuple[int, ...]  # -1: no POSITION predicate
    reg_pos_radius: Tuple[float, ...]
    reg_message: Tuple[str, ...]  # failed regions: what was recognized
    reg_skip: Tuple[int, ...]  # levels the region's motion skips (skipLevels)
    level_numbers: Tuple[int, ...]
    level_reg_start: Tuple[int, ...]
    level_reg_count: Tuple[int, ...]
    uses_position: bool = field(default=False)


def _finite(x: Any, name: str) -> float:
    v = float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan
    if not math.isfinite(v):
        raise ExportError(name, f"must be a finite number, got {x!r}")
    return v


def _check_options(o: URScriptOptions) -> None:
    if not _finite(o.unit_m, "unit_m") > 0:
        raise ExportError("unit_m", f"metres per task length unit must be positive, got {o.unit_m!r}")
    if len(o.task_frame) != 6:
        raise ExportError("task_frame", f"a pose has 6 numbers (x, y, z, rx, ry, rz), got {len(o.task_frame)}")
    for i, v in enumerate(o.task_frame):
        _finite(v, f"task_frame[{i}]")
    if o.speed_mps is not None and not _finite(o.speed_mps, "speed_mps") > 0:
        raise ExportError("speed_mps", f"must be positive, got {o.speed_mps!r}")
    if not _finite(o.push_force_n, "push_force_n") > 0:
        raise ExportError("push_force_n", f"must be positive, got {o.push_force_n!r}")
    if not 0 <= _finite(o.damping, "damping") <= 1:
        raise ExportError("damping", f"force_mode_set_damping takes a value in [0, 1], got {o.damping!r}")
    if not 0 < _finite(o.gain_scaling, "gain_scaling") <= 2:
        raise ExportError(
            "gain_scaling", f"force_mode_set_gain_scaling takes a value in (0, 2], got {o.gain_scaling!r}"
        )
    if not _finite(o.deviation_m, "deviation_m") > 0:
        raise ExportError("deviation_m", f"must be positive, got {o.deviation_m!r}")
    if not _finite(o.deviation_rad, "deviation_rad") > 0:
        raise ExportError("deviation_rad", f"must be positive, got {o.deviation_rad!r}")
    if not (o.name and (o.name[0].isalpha() or o.name[0] == "_") and all(c.isalnum() or c == "_" for c in o.name)):
        raise ExportError("name", f"a URScript name is letters, digits and underscores, got {o.name!r}")
    if not o.name.isascii():
        raise ExportError("name", f"a URScript name is ASCII, got {o.name!r}")


def _message(text: str) -> str:
    """``text`` as a URScript string literal's contents: printable ASCII, no quotes or backslashes."""
    clean = "".join(c if " " <= c <= "~" and c not in '"\\' else "'" if c == '"' else " " for c in text)
    return clean[:MAX_MESSAGE]


def build_program(strategy: Any, options: URScriptOptions) -> Program:
    """The program's tables for ``strategy`` (a Strategy, its proto3 JSON dict or the message).

    Raises
    ------
    ExportError
        An option is out of range, or the strategy is not one the executor
        runs (the message names the field, as
        :func:`finemotion.executor.check_supported` does).
    """
    _check_options(options)
    try:
        # Read and checked as the executor reads and checks it (check_supported).
        s: Strategy = Executor(strategy).strategy
    except UnsupportedStrategy as e:
        raise ExportError(f"strategy.{e.field}", e.reason) from None
    for li, level in enumerate(s.levels):
        for ri, region in enumerate(level.policy):
            kind = (region.predicate or TerminationPredicate()).kind
            if not (region.done or region.failed) and kind in (PredicateKind.VELOCITY, PredicateKind.TIME):
                # Run on the stick guard alone, the motion would not end where the certificate proves it does.
                raise ExportError(
                    f"strategy.levels[{li}].policy[{ri}].predicate.kind",
                    f"the URScript export has no {kind.name} guard (STICK and POSITION only): the program would "
                    "not end this motion where the strategy is proved to",
                )
    a = s.assumptions or ModelAssumptions()
    nominal = a.nominal_speed or 1.0  # task length units per second the strategy was planned at
    speed_mps = options.speed_mps if options.speed_mps is not None else nominal * options.unit_m
    px: List[float] = []
    py: List[float] = []
    ring_start: List[int] = []
    ring_len: List[int] = []

    def ring(poly) -> int:
        ring_start.append(len(px))
        ring_len.append(len(poly.points))
        for p in poly.points:
            px.append(float(p.x))
            py.append(float(p.y))
        return len(ring_start) - 1

    area_ext: List[int] = []
    area_hole_start: List[int] = []
    area_hole_count: List[int] = []
    hole_ring: List[int] = []
    kind: List[int] = []
    reg_area_start: List[int] = []
    reg_area_count: List[int] = []
    theta: List[float] = []
    dx: List[float] = []
    dy: List[float] = []
    threshold: List[float] = []
    settle: List[float] = []
    pos_ring: List[int] = []
    pos_radius: List[float] = []
    message: List[str] = []
    skip: List[int] = []
    level_numbers: List[int] = []
    level_reg_start: List[int] = []
    level_reg_count: List[int] = []
    n = len(s.levels)
    for li, level in enumerate(s.levels):
        level_numbers.append(level.level or n - li)
        level_reg_start.append(len(kind))
        level_reg_count.append(len(level.policy))
        for region in level.policy:
            reg_area_start.append(len(area_ext))
            reg_area_count.append(len(region.observation))
            for area in region.observation:
                area_ext.append(ring(area.exterior))
                area_hole_start.append(len(hole_ring))
                area_hole_count.append(len(area.holes))
                hole_ring.extend(ring(h) for h in area.holes)
            pred = region.predicate or TerminationPredicate()
            if region.done or region.failed:
                kind.append(KIND_DONE if region.done else KIND_FAILED)
                theta.append(0.0)
                dx.append(0.0)
                dy.append(0.0)
                threshold.append(0.0)
                settle.append(0.0)
                pos_ring.append(-1)
                pos_radius.append(0.0)
                message.append(_message(region.failure or "recognized failure") if region.failed else "")
                skip.append(0)
                continue
            kind.append(KIND_MOVE)
            th = float(region.direction)
            theta.append(th)
            # The executor's unit vector, exactly (the script holds it, it does not compute it).
            dx.append(math.cos(th))
            dy.append(math.sin(th))
            threshold.append(pred.speed_threshold or DEFAULT_SPEED_THRESHOLD)
            settle.append(pred.settle_time or DEFAULT_SETTLE_TIME)
            if pred.kind is PredicateKind.POSITION:
                pos_ring.append(ring(pred.goal))
                pos_radius.append(float(pred.ball_radius))
            else:
                pos_ring.append(-1)
                pos_radius.append(0.0)
            message.append("")
            skip.append(int(region.skip_levels))
    return Program(
        options=options,
        task_name=s.task_name,
        task_hash=s.task_hash,
        epsilon_c=float(a.position_uncertainty),
        tolerance=boundary_tolerance(s),
        acceleration_time=a.acceleration_time or DEFAULT_ACCELERATION_TIME,
        control_period=a.control_period or DEFAULT_CONTROL_PERIOD,
        speed_mps=speed_mps,
        speed_task=speed_mps / options.unit_m,
        px=tuple(px),
        py=tuple(py),
        ring_start=tuple(ring_start),
        ring_len=tuple(ring_len),
        area_ext=tuple(area_ext),
        area_hole_start=tuple(area_hole_start),
        area_hole_count=tuple(area_hole_count),
        hole_ring=tuple(hole_ring),
        region_kind=tuple(kind),
        reg_area_start=tuple(reg_area_start),
        reg_area_count=tuple(reg_area_count),
        reg_theta=tuple(theta),
        reg_dx=tuple(dx),
        reg_dy=tuple(dy),
        reg_threshold=tuple(threshold),
        reg_settle=tuple(settle),
        reg_pos_ring=tuple(pos_ring),
        reg_pos_radius=tuple(pos_radius),
        reg_message=tuple(message),
        reg_skip=tuple(skip),
        level_numbers=tuple(level_numbers),
        level_reg_start=tuple(level_reg_start),
        level_reg_count=tuple(level_reg_count),
        uses_position=any(r >= 0 for r in pos_ring),
    )


# -- printing -------------------------------------------------------------------


def number(x: float) -> str:
    """``x`` as a URScript float literal: positional decimal (no exponent) that reads back as exactly ``x``.

    >>> number(4.24e-08), number(-1.5), number(2.0), number(1e20)
    ('0.0000000424', '-1.5', '2.0', '100000000000000000000.0')
    """
    text = format(Decimal(repr(float(x))), "f")
    return text if "." in text else text + ".0"


def _floats(values: Sequence[float]) -> str:
    return "[" + ", ".join(number(v) for v in values) + "]"


def _ints(values: Sequence[int]) -> str:
    return "[" + ", ".join(str(int(v)) for v in values) + "]"


def _table(name: str, text: str) -> str:
    # URScript has no empty list literal of a type; a one-element placeholder is never read.
    return f"  {name} = {text if text != '[]' else '[0]'}"


HEADER = """\
# URScript program for Universal Robots e-Series arms, exported by `finemotion export --urscript`.
#
#   NOT RUN ON HARDWARE: this program has not been run on a robot.  It was tested
#   only against finemotion's own executor (tests/test_urscript.py).  Run it first
#   in URSim, then on the arm at reduced speed with the workcell guarded.
#
# Strategy: {task_name} (task hash {task_hash})
# {levels} level(s), {regions} policy region(s); sensing error eps_c = {eps} task length units.
#
# Mapping (docs/robot.md):
#   units      1 task length unit = {unit_m} m (FM_UNIT_M); angles in radians
#   task frame FM_TASK_FRAME, the pose of the task's frame in the base frame:
#              task x = its x axis, task y = its y axis, its z axis the plane's normal
#   sensing    c* = the TCP position in the task frame (get_actual_tcp_pose), in task
#              units; set the TCP to the part's reference point (the task's robot
#              origin); the arm's pose error must lie within eps_c
#   command    the generalized damper f = b(v - v0) with |v0| = FM_SPEED m/s along the
#              region's direction: force_mode in the task frame turned by the direction,
#              x and y compliant, wrench FM_PUSH N along x, speed limits FM_SPEED on x
#              and y, deviation limits on z and the rotations; b = FM_PUSH / FM_SPEED
#   STICK      the in-plane TCP speed (get_actual_tcp_speed) stays below the region's
#              fraction of the nominal speed for its settle time, once armed
#   POSITION   the disk of the predicate's radius about c* lies inside its polygon
#   ends       goal: popup; recognized failure or fault: end_force_mode, popup, halt
"""


def render(program: Program) -> str:
    """The URScript text of ``program`` (one statement per line; tables first, then the state machine)."""
    o = program.options
    lines: List[str] = [
        HEADER.format(
            task_name=_message(program.task_name) or "(unnamed)",
            task_hash=_message(program.task_hash) or "none",
            levels=len(program.level_numbers),
            regions=len(program.region_kind),
            eps=number(program.epsilon_c),
            unit_m=number(o.unit_m),
        ).rstrip("\n"),
        f"def {o.name}():",
        "  # -- the mapping (edit FM_TASK_FRAME to move the task in the cell) --",
        f"  FM_UNIT_M = {number(o.unit_m)}",
        "  FM_TASK_FRAME = p" + _floats(o.task_frame),
        f"  FM_SPEED = {number(program.speed_mps)}",
        f"  FM_SPEED_TASK = {number(program.speed_task)}",
        f"  FM_PUSH = {number(o.push_force_n)}",
        f"  FM_DAMPING = {number(o.damping)}",
        f"  FM_GAIN = {number(o.gain_scaling)}",
        f"  FM_DEV_M = {number(o.deviation_m)}",
        f"  FM_DEV_RAD = {number(o.deviation_rad)}",
        "  # -- the strategy's assumptions --",
        f"  FM_EPS_C = {number(program.epsilon_c)}",
        f"  FM_TOL = {number(program.tolerance)}",
        f"  FM_ACCEL_TIME = {number(program.acceleration_time)}",
        f"  FM_CONTROL_PERIOD = {number(program.control_period)}",
        "  # -- the policy tables (task length units) --",
        _table("FM_PX", _floats(program.px)),
        _table("FM_PY", _floats(program.py)),
        _table("FM_RING_START", _ints(program.ring_start)),
        _table("FM_RING_LEN", _ints(program.ring_len)),
        _table("FM_AREA_EXT", _ints(program.area_ext)),
        _table("FM_AREA_HOLE_START", _ints(program.area_hole_start)),
        _table("FM_AREA_HOLE_COUNT", _ints(program.area_hole_count)),
        _table("FM_HOLE_RING", _ints(program.hole_ring)),
        _table("FM_REG_KIND", _ints(program.region_kind)),
        _table("FM_REG_AREA_START", _ints(program.reg_area_start)),
        _table("FM_REG_AREA_COUNT", _ints(program.reg_area_count)),
        _table("FM_REG_THETA", _floats(program.reg_theta)),
        _table("FM_REG_THRESHOLD", _floats(program.reg_threshold)),
        _table("FM_REG_SETTLE", _floats(program.reg_settle)),
        _table("FM_REG_POS_RING", _ints(program.reg_pos_ring)),
        _table("FM_REG_POS_RADIUS", _floats(program.reg_pos_radius)),
        _table("FM_REG_SKIP", _ints(program.reg_skip)),
        _table("FM_LEVEL_NUMBER", _ints(program.level_numbers)),
        _table("FM_LEVEL_REG_START", _ints(program.level_reg_start)),
        _table("FM_LEVEL_REG_COUNT", _ints(program.level_reg_count)),
        f"  FM_LEVELS = {len(program.level_numbers)}",
    ]
    lines += _BODY.rstrip("\n").split("\n")
    lines.append("  def fm_failure(r):")
    first = True
    for r, k in enumerate(program.region_kind):
        if k == KIND_FAILED:
            lines.append(f"    {'if' if first else 'elif'} r == {r}:")
            lines.append(f'      return "{program.reg_message[r]}"')
            first = False
    if not first:
        lines.append("    end")
    lines.append('    return "recognized failure"')
    lines.append("  end")
    lines += _MAIN.rstrip("\n").split("\n")
    lines.append("end")
    return "\n".join(lines) + "\n"


# The functions: point in polygon and the disk test exactly as finemotion.executor
# computes them (point_in_ring, ball_inside), the lookup of a level's first region
# holding c*, and the sensing.  One statement per line.
_BODY = """\
  # -- geometry: the executor's closed point-in-polygon test, with a tolerance --
  def fm_on_segment(x, y, ax, ay, bx, by, tol):
    ex = bx - ax
    ey = by - ay
    qx = x - ax
    qy = y - ay
    l2 = ex * ex + ey * ey
    t = 0.0
    if l2 != 0.0:
      t = (qx * ex + qy * ey) / l2
      if t < 0.0:
        t = 0.0
      elif t > 1.0:
        t = 1.0
      end
    end
    ux = qx - t * ex
    uy = qy - t * ey
    return sqrt(ux * ux + uy * uy) <= tol
  end
  def fm_in_ring(x, y, k, tol):
    s = FM_RING_START[k]
    n = FM_RING_LEN[k]
    inside = False
    i = 0
    while i < n:
      j = i + 1
      if j == n:
        j = 0
      end
      ax = FM_PX[s + i]
      ay = FM_PY[s + i]
      bx = FM_PX[s + j]
      by = FM_PY[s + j]
      if fm_on_segment(x, y, ax, ay, bx, by, tol):
        return True
      end
      if (ay > y and not (by > y)) or (by > y and not (ay > y)):
        xc = ax + (y - ay) * (bx - ax) / (by - ay)
        if xc > x:
          inside = not inside
        end
      end
      i = i + 1
    end
    return inside
  end
  def fm_ball_inside(x, y, k, radius):
    if not fm_in_ring(x, y, k, 0.0):
      return False
    end
    s = FM_RING_START[k]
    n = FM_RING_LEN[k]
    i = 0
    while i < n:
      j = i + 1
      if j == n:
        j = 0
      end
      if fm_on_segment(x, y, FM_PX[s + i], FM_PY[s + i], FM_PX[s + j], FM_PY[s + j], radius):
        return False
      end
      i = i + 1
    end
    return True
  end
  # -- the policy lookup: the first region of level index li whose areas hold (x, y); -1: none --
  def fm_lookup(li, x, y):
    r = FM_LEVEL_REG_START[li]
    r_end = r + FM_LEVEL_REG_COUNT[li]
    while r < r_end:
      a = FM_REG_AREA_START[r]
      a_end = a + FM_REG_AREA_COUNT[r]
      while a < a_end:
        if fm_in_ring(x, y, FM_AREA_EXT[a], FM_TOL):
          in_hole = False
          h = FM_AREA_HOLE_START[a]
          h_end = h + FM_AREA_HOLE_COUNT[a]
          while h < h_end:
            if fm_in_ring(x, y, FM_HOLE_RING[h], -1.0):
              in_hole = True
            end
            h = h + 1
          end
          if not in_hole:
            return r
          end
        end
        # One area per controller step: the lookup runs with force mode ended, the arm holding still.
        sync()
        a = a + 1
      end
      r = r + 1
    end
    return -1
  end
  # -- sensing: the TCP in the task frame, in task length units --
  FM_TO_TASK = pose_inv(FM_TASK_FRAME)
  FM_ROT_TO_TASK = pose_inv(p[0.0, 0.0, 0.0, FM_TASK_FRAME[3], FM_TASK_FRAME[4], FM_TASK_FRAME[5]])
  def fm_sensed():
    c = pose_trans(FM_TO_TASK, get_actual_tcp_pose())
    return [c[0] / FM_UNIT_M, c[1] / FM_UNIT_M]
  end
  def fm_sensed_velocity():
    v = get_actual_tcp_speed()
    w = pose_trans(FM_ROT_TO_TASK, p[v[0], v[1], v[2], 0.0, 0.0, 0.0])
    return [w[0] / FM_UNIT_M, w[1] / FM_UNIT_M]
  end
  def fm_stop(title, text):
    end_force_mode()
    textmsg(title, text)
    popup(text, title, False, True, True)
    halt
  end
"""

# The state machine (finemotion.executor.Executor: _decide, step, _motion_ended).
_MAIN = """\
  # -- the state machine: level index st_li (level FM_LEVEL_NUMBER[st_li]), region st_r --
  force_mode_set_damping(FM_DAMPING)
  force_mode_set_gain_scaling(FM_GAIN)
  FM_LIMITS = [FM_SPEED, FM_SPEED, FM_DEV_M, FM_DEV_RAD, FM_DEV_RAD, FM_DEV_RAD]
  st_dt = get_steptime()
  st_li = 0
  # The TCP must lie in the task plane: far off it, FM_TASK_FRAME or the TCP is not what the task assumes.
  st_pose = pose_trans(FM_TO_TASK, get_actual_tcp_pose())
  st_off = st_pose[2]
  if st_off > FM_DEV_M or st_off < -FM_DEV_M:
    fm_stop("finemotion: fault", str_cat(str_cat("the TCP is ", to_str(st_off)), " m off the task plane: check FM_TASK_FRAME and the TCP"))
  end
  st_c = fm_sensed()
  st_decide = True
  st_running = True
  st_r = -1
  st_elapsed = 0.0
  st_low_time = 0.0
  st_armed = False
  while st_running:
    if st_decide:
      st_decide = False
      st_r = fm_lookup(st_li, st_c[0], st_c[1])
      if st_r < 0:
        fm_stop("finemotion: fault", str_cat(str_cat("observation outside every policy region of level ", to_str(FM_LEVEL_NUMBER[st_li])), str_cat(": ", to_str(st_c))))
      end
      if FM_REG_KIND[st_r] == 1:
        end_force_mode()
        textmsg("finemotion: done", "goal recognized")
        popup("goal recognized", "finemotion: done", False, False, False)
        st_running = False
      elif FM_REG_KIND[st_r] == 2:
        fm_stop("finemotion: failed", fm_failure(st_r))
      else:
        if FM_REG_POS_RING[st_r] >= 0 and st_dt > FM_CONTROL_PERIOD * (1.0 + 0.000000001):
          fm_stop("finemotion: fault", "the controller's step is longer than the strategy's control period")
        end
        textmsg("finemotion: command in region ", st_r)
        # The damper's v0 along the region's direction: the task frame turned about its normal.
        force_mode(pose_trans(FM_TASK_FRAME, p[0.0, 0.0, 0.0, 0.0, 0.0, FM_REG_THETA[st_r]]), [1, 1, 0, 0, 0, 0], [FM_PUSH, 0.0, 0.0, 0.0, 0.0, 0.0], 2, FM_LIMITS)
        st_elapsed = 0.0
        st_low_time = 0.0
        st_armed = False
      end
    end
    if st_running:
      sync()
      st_c = fm_sensed()
      st_v = fm_sensed_velocity()
      st_speed = sqrt(st_v[0] * st_v[0] + st_v[1] * st_v[1])
      st_elapsed = st_elapsed + st_dt
      st_ended = False
      if FM_REG_POS_RING[st_r] >= 0:
        if fm_ball_inside(st_c[0], st_c[1], FM_REG_POS_RING[st_r], FM_REG_POS_RADIUS[st_r]):
          st_ended = True
        end
      end
      if not st_ended:
        st_low = st_speed < FM_REG_THRESHOLD[st_r] * FM_SPEED_TASK
        if st_armed:
          if st_low:
            st_low_time = st_low_time + st_dt
          else:
            st_low_time = 0.0
          end
        elif not st_low:
          st_armed = True
        elif st_elapsed + 0.000000000001 >= FM_ACCEL_TIME:
          st_armed = True
          st_low_time = st_elapsed - FM_ACCEL_TIME
          if st_low_time < 0.0:
            st_low_time = 0.0
          end
        end
        if st_armed and st_low_time + 0.000000000001 >= FM_REG_SETTLE[st_r]:
          st_ended = True
        end
      end
      if st_ended:
        end_force_mode()
        st_li = st_li + 1 + FM_REG_SKIP[st_r]
        if st_li >= FM_LEVELS:
          textmsg("finemotion: done", "last motion ended")
          popup("last motion ended: the goal is reached", "finemotion: done", False, False, False)
          st_running = False
        else:
          st_decide = True
        end
      end
    end
  end
"""


def export_urscript(strategy: Any, options: URScriptOptions) -> str:
    """The URScript program for ``strategy`` (see :func:`build_program` for the errors)."""
    return render(build_program(strategy, options))
