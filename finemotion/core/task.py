"""The task model used by the solver core.

A :class:`Task` is the plain, immutable counterpart of the proto message
``finemotion.v1.Task`` (docs/DESIGN.md §2).  The solver never sees protobuf or JSON:
``finemotion.taskmodel.task_from_proto`` converts a *validated* message into a
:class:`Task`.  All lengths are in the user's unit, angles in radians.

Preconditions (enforced by validation, assumed here): polygons are simple,
non-degenerate and finite; ``0 <= eps_c``; ``0 <= eps_v < pi/2``;
``friction >= 0``.
"""

from __future__ import annotations

import hashlib
import math
import json
from dataclasses import dataclass, field
from typing import Optional, Tuple

Point = Tuple[float, float]
Ring = Tuple[Point, ...]

#: Default planning limits (docs/DESIGN.md §2 ``options``); every option has one.
DEFAULT_MAX_MOTIONS = 3
DEFAULT_DIRECTIONS = 72
DEFAULT_TIME_LIMIT_SECONDS = 60.0
#: The executor calls a motion stopped when the observed speed stays below
#: this fraction of the nominal speed for ``DEFAULT_SETTLE_TIME`` (docs/DESIGN.md §1,
#: "sliding speed and stopped").  The planner counts every place where the
#: slowest cone-consistent slide can fall below it as a place the motion may end.
DEFAULT_STOP_SPEED_FRACTION = 0.05
DEFAULT_SETTLE_TIME = 0.2
#: The executor arms the stop rule once the speed has reached the threshold
#: or this long after the command (docs/DESIGN.md §3.1, "Stopping").  A
#: motion that gets going arms at once, so only a motion that sticks at once
#: pays it (it stops after 0.3 s instead of 0.2 s); it covers dynamics that
#: reach the threshold within 0.05 s (``ACCELERATION_MARGIN``), nine times
#: the 5.6 ms measured for a part with mass in two rigid-body engines.
DEFAULT_ACCELERATION_TIME = 0.1
#: A slide counts as a place where the motion may end unless it is faster
#: than this many times the stop threshold: in physics a slide 5 % above the
#: threshold stalled on the ridge contact slop leaves at a polygon joint.
DEFAULT_STOP_SPEED_MARGIN = 2.0
#: With a declared time constant τ, the acceleration time and every settle
#: time must be at least this many times t_s = −τ ln(1 − s), the time the
#: dynamics need from rest to the stop threshold s.
ACCELERATION_MARGIN = 2.0


def may_end_speed(stop_speed_fraction: float, stop_speed_margin: float) -> float:
    """k × s, capped at the nominal speed: slides slower than this fraction of it may end a motion.

    A margin below 1 counts as 1 (the threshold itself always counts).

    >>> may_end_speed(0.05, 2.0), may_end_speed(0.6, 2.0), may_end_speed(0.05, 0.0)
    (0.1, 1.0, 0.05)
    """
    return min(1.0, stop_speed_fraction * max(stop_speed_margin, 1.0))


def threshold_time(time_constant: float, stop_speed_fraction: float) -> float:
    """t_s = −τ ln(1 − s): how long first-order dynamics need from rest to speed ``s`` × nominal.

    >>> round(threshold_time(0.1, 0.05), 6)
    0.005129
    >>> threshold_time(0.0, 0.05)
    0.0
    """
    return -time_constant * math.log1p(-stop_speed_fraction) if time_constant > 0 else 0.0


@dataclass(frozen=True)
class Obstacle:
    """A polygonal obstacle (a C-obstacle when the robot is a point).

    ``friction`` is the nominal μ; the actual world's lies anywhere in
    ``[friction_min, friction_max]`` (docs/DESIGN.md §3.2), which default
    to ``friction`` (exact).
    """

    points: Ring
    friction: float
    friction_min: Optional[float] = None
    friction_max: Optional[float] = None

    @property
    def mu_min(self) -> float:
        return self.friction if self.friction_min is None else self.friction_min

    @property
    def mu_max(self) -> float:
        return self.friction if self.friction_max is None else self.friction_max


@dataclass(frozen=True)
class Tolerances:
    """How far the actual world may differ from the nominal one (docs/DESIGN.md §3.2).

    ``geometry`` is the placement tolerance δ (length units): the whole
    fixture may be displaced by any fixed vector of length ≤ δ relative to
    the robot, which to the robot is a sensing bias, so consistency is
    decided with ε_c + δ.  ``orientation`` is ε_θ (radians): contact
    normals may lie within ε_θ of nominal, which widens the may-stick arcs
    and narrows the may-not-slide ones (LMT §2.4).
    """

    geometry: float = 0.0
    orientation: float = 0.0


@dataclass(frozen=True)
class Options:
    """Planning limits with documented defaults."""

    max_motions: int = DEFAULT_MAX_MOTIONS
    directions: int = DEFAULT_DIRECTIONS
    time_limit_seconds: float = DEFAULT_TIME_LIMIT_SECONDS
    stop_speed_fraction: float = DEFAULT_STOP_SPEED_FRACTION
    settle_time: float = DEFAULT_SETTLE_TIME
    min_margin: float = 0.0
    acceleration_time: float = DEFAULT_ACCELERATION_TIME
    #: The robot's first-order time constant τ (seconds); 0: not declared.
    time_constant: float = 0.0
    stop_speed_margin: float = DEFAULT_STOP_SPEED_MARGIN
    #: Motions before the last end by VELOCITY, where it works, before STICK.
    prefer_velocity: bool = False

    @property
    def may_end_speed(self) -> float:
        """k × s: slides slower than this fraction of nominal may end a motion."""
        return may_end_speed(self.stop_speed_fraction, self.stop_speed_margin)


@dataclass(frozen=True)
class Task:
    """A fine-motion task (docs/DESIGN.md §2).

    ``robot`` is ``None`` for a point robot, in which case ``obstacles`` are
    already C-obstacles.  ``workspace`` is ``(xmin, ymin, xmax, ymax)`` and
    bounds the robot's reference point; leaving it is failure.
    """

    name: str
    robot: Optional[Ring]
    obstacles: Tuple[Obstacle, ...]
    workspace: Tuple[float, float, float, float]
    start: Ring
    goal: Ring
    eps_c: float
    eps_v: float
    friction: float
    options: Options = field(default_factory=Options)
    description: str = ""
    tolerances: Tolerances = field(default_factory=Tolerances)
    #: Velocity sensing error bound ε_s (fraction of the nominal speed,
    #: docs/DESIGN.md §3.8); None: not declared, no velocity termination.
    eps_s: Optional[float] = None
    #: Slowest speed as a fraction of the nominal one (docs/DESIGN.md §3.11); None:
    #: not declared (exactly the nominal speed), no time termination.
    speed_min: Optional[float] = None

    @property
    def speed_floor(self) -> float:
        """The slowest speed factor: ``speed_min``, 1 when not declared."""
        return 1.0 if self.speed_min is None else self.speed_min

    @property
    def may_end_speed(self) -> float:
        """k × s / speed_min, capped at 1: a slide slower than this fraction of the nominal
        speed at nominal speed may be slower than k × s in fact, so it may end a motion."""
        return min(1.0, self.options.may_end_speed / self.speed_floor)

    @property
    def sensing_bound(self) -> float:
        """ε_c + δ: how far an observation may lie from the nominal-frame position."""
        return self.eps_c + self.tolerances.geometry

    @property
    def has_tolerances(self) -> bool:
        t = self.tolerances
        return bool(
            t.geometry or t.orientation or any(o.mu_min != o.friction or o.mu_max != o.friction for o in self.obstacles)
        )


def task_hash(task: Task) -> str:
    """SHA-256 of the task's content (independent of field order)."""
    content: dict = {
        "robot": task.robot,
        "obstacles": [(o.points, o.friction) for o in task.obstacles],
        "workspace": task.workspace,
        "start": task.start,
        "goal": task.goal,
        "eps_c": task.eps_c,
        "eps_v": task.eps_v,
        "friction": task.friction,
    }
    if task.has_tolerances:
        # Only then: a task without tolerances keeps the hash it always had.
        t = task.tolerances
        content["tolerances"] = [t.geometry, t.orientation, [(o.mu_min, o.mu_max) for o in task.obstacles]]
    if task.eps_s is not None:
        # Only then: a task without velocity sensing keeps the hash it always had.
        content["eps_s"] = task.eps_s
    if task.speed_min is not None:
        content["speed_min"] = task.speed_min
    payload = json.dumps(content, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()
