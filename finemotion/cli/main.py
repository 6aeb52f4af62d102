"""Command-line interface: ``python -m finemotion.cli.main`` (installed as ``finemotion``).

Subcommands::

    preimage TASK --direction DEG [--png OUT] [--json]
    sweep    TASK [--directions N] [--png OUT] [--json]
    plan     TASK -o STRATEGY.json [--png DIR] [--time-limit S] [--no-certify] [--edr] [--json]
    verify   TASK STRATEGY.json [--no-build-witness] [--json]
    simulate TASK STRATEGY.json [--runs N] [--seed S] [--sensing MODE] [--json]
    render   TASK -o OUT.png|OUT.svg|OUT.dxf [--direction DEG | --strategy STRATEGY.json [--animate OUT.gif]] [--units UNIT]
    import   DRAWING.dxf|DRAWING.svg --part NAME --fixtures NAME --goal NAME [--start NAME] --template TASK.json -o TASK.json
    export   STRATEGY.json --urscript --unit-m M -o PROGRAM.script [--task TASK.json]
    tolerance TASK --vary NAME[,NAME] [--range LO HI] [--precision F] [--out DIR] [--png OUT]
    serve    [--host HOST] [--port PORT] [--workers N] ...   (the gRPC service)

``--server HOST:PORT`` on a subcommand that has an RPC (``preimage``,
``plan``, ``verify``, ``simulate``) sends the same request to a running
service instead of computing in-process (:mod:`finemotion.cli.remote`); the output
is the same.

Exit codes (the same for every finemotion tool):

====  ==========================================================================
0     success
1     internal error (a message; the traceback only with ``--debug``)
2     invalid input: unreadable or malformed task file, invalid field, bad
      argument, unwritable output.  The message names the field and the reason.
3     infeasible: nothing found that certifies the task (``sweep``: no sampled
      direction certifies the start region in one motion)
4     time limit reached (``--time-limit``, default the task's
      ``options.timeLimitSeconds``)
5     not certified: a strategy was found (``plan``, and written) or given
      (``verify``, ``simulate``) but not every obligation of its certificate
      was proved, or a simulated run failed (``simulate``)
====  ==========================================================================

Each subcommand is one function decorated with :func:`subcommand`, which also
names the function that declares its arguments; adding one needs nothing else.
Results go to stdout, progress and errors to stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, NamedTuple, Optional, Sequence, Tuple

from shapely.geometry import Polygon

from finemotion import batch, engines
from finemotion.cli import cadimport, compare, demo, remote, tolerance
from finemotion.cli import export as export_cli
from finemotion.cli import limits as cli_limits
from finemotion.cli.progress import PhaseProgress, Progress
from finemotion.cli.strategies import (
    StrategyFileError,
    certificate_lines,
    closed_loop_runs,
    describe,
    failed_obligations,
    obligation_rows,
    read_strategy,
    simulation_report,
    strategy_lines,
    write_strategy,
)
from finemotion.cli.trajectories import SimulatorUnavailable, simulate_trajectories, summarize
from finemotion import model
from finemotion.client import DEFAULT_TIMEOUT

from finemotion.core import pipeline, strategylimits
from finemotion.core.closedloop import SENSING_MODES, simulate_strategy
from finemotion.core.geometry import build_free_space
from finemotion.core.mechanics import wrap
from finemotion.core.projection import preimage
from finemotion.core.sweep import (
    SweepCancelled,
    best_direction,
    certifying_intervals,
    direction_sweep,
    interval_middle,
    interval_width,
)
from finemotion.core.synthesis import synthesize, task_hash
from finemotion.core.task import DEFAULT_MAX_MOTIONS
from finemotion.core.termination import Termination
from finemotion.executor import Executor, UnsupportedStrategy

# `finemotion serve` runs the service in this process; the other subcommands
# reach a running one through the client (finemotion/cli/remote.py).
from finemotion.service import server
from finemotion.service.argtypes import finite_float, integer, positive_float
from finemotion.taskio import load_task
from finemotion.taskmodel import EMBEDDED_LIMITS, Limits, TaskValidationError, validate_start_in_free_space

#: How long ``plan --attach`` waits for its operation unless --timeout says (the longest task
#: time limit plus the certificate check).
ATTACH_TIMEOUT = 900.0
EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_INVALID = 2
EXIT_INFEASIBLE = 3
EXIT_TIME_LIMIT = 4
EXIT_NOT_CERTIFIED = 5
#: ``plan --edr``: no guaranteed strategy, but a certified one that ends in the goal or a recognized failure.
EXIT_EDR = 6

EXIT_CODES_TEXT = (
    "exit codes: 0 success, 1 internal error, 2 invalid input, 3 infeasible, 4 time limit, 5 not certified, "
    "6 error-detection strategy (plan --edr)"
)

PROG = "finemotion"
#: Largest number of directions the sweep accepts from the command line.
MAX_DIRECTIONS = 3600
#: Simulated trajectories drawn in pictures unless asked otherwise.
DEFAULT_TRAJECTORIES = 12


#: The in-process size limits of the running command (``--max-vertices`` …; set by :func:`main`).
_limits: Limits = EMBEDDED_LIMITS


class CliError(Exception):
    """An error with an exit code and a one-line message (no traceback)."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code
        self.message = message


# ---------------------------------------------------------------------------
# Subcommand registry
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Command:
    name: str
    help: str
    arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    epilog: Optional[str] = None


_COMMANDS: Dict[str, _Command] = {}


def subcommand(
    name: str, help: str, arguments: Callable[[argparse.ArgumentParser], None], epilog: Optional[str] = None
):
    """Register ``run(args) -> exit code`` as subcommand ``name``.

    ``arguments(parser)`` adds the subcommand's own arguments; the common ones
    (``--debug``, ``--quiet``) are added for every subcommand.  ``epilog`` is
    printed at the end of the subcommand's ``--help`` as written.
    """

    def register(run: Callable[[argparse.Namespace], int]):
        _COMMANDS[name] = _Command(name, help, arguments, run, epilog)
        return run

    return register


# ---------------------------------------------------------------------------
# Shared pieces
# ---------------------------------------------------------------------------


def _picture_path(option: str):
    def parse(text: str) -> Path:
        path = Path(text)
        if path.suffix.lower() not in (".png", ".svg"):
            raise argparse.ArgumentTypeError(f"{option}: the picture's name must end in .png or .svg, got {text!r}")
        return path

    return parse


def _deg(theta: float) -> float:
    return math.degrees(theta)


@dataclass
class LoadedTask:
    """A validated task with its free space, start region and goal."""

    path: str
    msg: object
    task: object
    space: object
    start: object
    goal: object


def load(path: str) -> LoadedTask:
    """Load, validate and prepare a task file (within the in-process limits, ``--max-vertices`` …).

    Raises
    ------
    finemotion.taskmodel.TaskValidationError
        Unreadable file, malformed JSON, invalid field, or a start region or
        goal that does not meet free space.
    """
    msg, task = load_task(path, _limits)
    space = build_free_space(task)
    violations = validate_start_in_free_space(task, space.region)
    if violations:
        raise TaskValidationError(violations, source=str(path))
    start = Polygon(task.start).intersection(space.region)
    return LoadedTask(str(path), msg, task, space, start, Polygon(task.goal))


def _note(args, text: str) -> None:
    if not getattr(args, "quiet", False):
        print(text, file=sys.stderr)


def _trajectories(args, loaded: LoadedTask, theta: float, n: int) -> Tuple[list, str]:
    """Simulated motions for a picture, or ``([], reason)`` without a simulator."""
    if n <= 0:
        return [], ""

    try:
        options = loaded.task.options
        outcomes = simulate_trajectories(
            loaded.space,
            loaded.start,
            loaded.goal,
            theta,
            loaded.task.eps_v,
            n,
            seed=getattr(args, "seed", 0),
            stop_speed_fraction=options.stop_speed_fraction,
            settle_time=options.settle_time,
        )
    except SimulatorUnavailable as e:
        _note(args, f"note: no simulated trajectories in the picture: {e}")
        return [], f"no trajectories ({e})"
    return outcomes, summarize(outcomes)


def _no_plot(e: ImportError) -> CliError:
    """The error for a picture asked for without the ``plot`` extra (matplotlib)."""
    return CliError(
        EXIT_INVALID, f"pictures need matplotlib ({e.name} is not installed): pip install 'finemotion[plot]'"
    )


def _render():
    """The picture module; pictures need the ``plot`` extra (matplotlib)."""
    try:
        from finemotion.cli import render
    except ImportError as e:
        raise _no_plot(e) from None
    return render


def _render_animation(path: Path, loaded, strategy, runs) -> None:
    """Write the animation of ``runs`` (:mod:`finemotion.cli.animation`; the ``plot`` extra)."""
    _render()
    from finemotion.cli import animation

    animation.save_strategy_animation(path, loaded.task, loaded.space, strategy, runs)


def _write_picture(path: Path, draw: Callable[[], object]) -> str:
    try:
        draw()
    except OSError as e:
        raise CliError(EXIT_INVALID, f"cannot write picture {path}: {e.strerror or e}") from None
    except ImportError as e:  # matplotlib's own lazy imports
        raise _no_plot(e) from None
    return str(path)


def _bound_text(lo: float, hi: float) -> str:
    return f"[{_deg(lo):.1f}°, {_deg(hi):.1f}°]"


# ---------------------------------------------------------------------------
# preimage
# ---------------------------------------------------------------------------


def _drawn_motions_options(p: argparse.ArgumentParser) -> None:
    """``--trajectories`` and ``--seed`` of a picture of single motions (preimage, sweep)."""
    p.add_argument(
        "--trajectories",
        type=integer(0, 1000),
        default=DEFAULT_TRAJECTORIES,
        metavar="N",
        help=f"simulated motions drawn in the picture (default {DEFAULT_TRAJECTORIES})",
    )
    p.add_argument("--seed", type=int, default=0, help="seed for the simulated motions (default 0)")


def _preimage_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", help="task file (canonical proto3 JSON)")
    p.add_argument(
        "--direction",
        "-d",
        type=finite_float,
        required=True,
        metavar="DEG",
        help="commanded direction in degrees (0 = +x, 90 = +y)",
    )
    p.add_argument(
        "--png", type=_picture_path("--png"), metavar="OUT", help="write a picture (PNG, or SVG if OUT ends in .svg)"
    )
    _drawn_motions_options(p)
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    _server_option(p)


@subcommand("preimage", "strong and weak pre-image of the goal for one commanded direction", _preimage_arguments)
def cmd_preimage(args: argparse.Namespace) -> int:
    """Pre-image of the goal for ``--direction``; reports whether it covers the start.

    Exit 0 whether or not the start region is covered: the question asked was
    what the pre-image is.
    """
    if getattr(args, "server", None):
        return _print_preimage(args, _remote_preimage(args))

    loaded = load(args.task)
    task = loaded.task
    theta = wrap(math.radians(args.direction))
    pre = preimage(loaded.space, loaded.goal, theta, task.eps_v, stop_speed_fraction=task.options.stop_speed_fraction)
    covers = bool(pre.strong_contains(loaded.start)) if not loaded.start.is_empty else False
    result = {
        "task": task.name,
        "file": loaded.path,
        "direction_deg": _deg(theta),
        "direction_rad": theta,
        "eps_v_rad": task.eps_v,
        "friction": task.friction,
        "strong_area": float(pre.strong_region.area),
        "weak_area": float(pre.weak_region.area),
        "start_area": float(loaded.start.area),
        "covers_start": covers,
        "png": None,
        "trajectories": None,
    }
    if args.png is not None:
        paths, summary = _trajectories(args, loaded, theta, args.trajectories)
        result["png"] = _write_picture(
            args.png, lambda: _render().save_preimage_png(args.png, task, loaded.space, pre, theta, paths)
        )
        result["trajectories"] = summary or None
    return _print_preimage(args, result)


def _print_preimage(args: argparse.Namespace, result: dict) -> int:
    if args.json:
        print(json.dumps(result, indent=2))
        return EXIT_OK
    theta, covers = result["direction_rad"], result["covers_start"]
    print(f"task              {result['task']} ({result['file']})")
    print(f"command           θ = {_deg(theta):.2f}° ({theta:.4f} rad), cone ±{_deg(result['eps_v_rad']):.2f}°")
    print(f"strong pre-image  area {result['strong_area']:.6g}")
    print(f"weak pre-image    area {result['weak_area']:.6g}")
    print(f"start region      area {result['start_area']:.6g}")
    print(
        "start covered     "
        + (
            "yes: the strong pre-image contains the whole start region"
            if covers
            else "no: some start points are outside the strong pre-image"
        )
    )
    if result["png"]:
        extra = f" ({result['trajectories']})" if result["trajectories"] else ""
        print(f"picture           {result['png']}{extra}")
    return EXIT_OK


# ---------------------------------------------------------------------------
# sweep
# ---------------------------------------------------------------------------


def _sweep_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", help="task file (canonical proto3 JSON)")
    p.add_argument(
        "--directions",
        "-n",
        type=integer(1, MAX_DIRECTIONS),
        metavar="N",
        help="number of uniformly spaced directions (default: the task's options.directions)",
    )
    p.add_argument(
        "--png",
        type=_picture_path("--png"),
        metavar="OUT",
        help="write a picture of the best direction and the sweep (PNG, or SVG)",
    )
    _drawn_motions_options(p)
    p.add_argument(
        "--time-limit",
        type=positive_float,
        metavar="SECONDS",
        help="stop with exit code 4 after this long (default: the task's options.timeLimitSeconds)",
    )
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


@subcommand("sweep", "which commanded directions certify the start region in one motion", _sweep_arguments)
def cmd_sweep(args: argparse.Namespace) -> int:
    """Sweep uniformly spaced directions; print the table and the certifying intervals.

    Exit 3 when no sampled direction certifies, 4 on the time limit.
    """
    loaded = load(args.task)
    task = loaded.task
    n = args.directions or task.options.directions
    points = _sweep_points(args, loaded, n)
    intervals = certifying_intervals(points)
    best = best_direction(
        loaded.space,
        loaded.goal,
        loaded.start,
        task.eps_v,
        points,
        stop_speed_fraction=task.options.stop_speed_fraction,
    )
    result = {
        "task": task.name,
        "file": loaded.path,
        "directions": n,
        "step_deg": 360.0 / n,
        "eps_v_rad": task.eps_v,
        "points": [
            {"direction_deg": _deg(p.theta), "covers_start": p.covers_start, "strong_area": p.strong_area}
            for p in points
        ],
        "intervals_deg": [[_deg(lo), _deg(hi)] for lo, hi in intervals],
        "best_direction_deg": _deg(best[0]) if best else None,
        "png": None,
        "trajectories": None,
    }
    if args.png is not None:
        _sweep_picture(args, loaded, points, intervals, best, result)
    code = EXIT_OK if intervals else EXIT_INFEASIBLE
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        _print_sweep(loaded, points, intervals, best, result)
    return code


def _sweep_points(args, loaded: LoadedTask, n: int) -> list:
    """The sweep of ``n`` directions, within the time limit (exit 4 past it)."""
    task = loaded.task
    limit = args.time_limit if args.time_limit is not None else task.options.time_limit_seconds
    deadline = time.monotonic() + limit
    try:
        return direction_sweep(
            loaded.space,
            loaded.goal,
            loaded.start,
            task.eps_v,
            n,
            stop_speed_fraction=task.options.stop_speed_fraction,
            progress=Progress("sweep: directions", quiet=args.quiet),
            cancel=lambda: time.monotonic() > deadline,
        )
    except SweepCancelled as e:
        raise CliError(
            EXIT_TIME_LIMIT, f"time limit of {limit:g} s reached after {len(e.points)} of {e.total} directions"
        ) from None


def _sweep_picture(args, loaded: LoadedTask, points, intervals, best, result: dict) -> None:
    """Draw the sweep with the best direction (or, when nothing certifies, the
    direction with the largest strong pre-image)."""
    task = loaded.task
    if best is not None:
        theta, pre = best
    else:
        theta = max(points, key=lambda p: p.strong_area).theta
        pre = preimage(
            loaded.space, loaded.goal, theta, task.eps_v, stop_speed_fraction=task.options.stop_speed_fraction
        )
    paths, summary = _trajectories(args, loaded, theta, args.trajectories)
    result["png"] = _write_picture(
        args.png,
        lambda: _render().save_sweep_png(
            args.png, task, loaded.space, points, intervals=intervals, pre=pre, theta=theta, trajectories=paths
        ),
    )
    result["trajectories"] = summary or None


def _print_sweep(loaded: LoadedTask, points, intervals, best, result: dict) -> None:
    """The sweep as a table, its certifying intervals and the best direction."""
    task, n, step = loaded.task, result["directions"], result["step_deg"]
    print(f"task {task.name} ({loaded.path}): {n} directions, step {step:.2f}°, cone ±{_deg(task.eps_v):.2f}°")
    print(f"{'θ (deg)':>9}  {'certifies':>9}  {'strong area':>11}")
    for p in points:
        print(f"{_deg(p.theta):9.2f}  {'yes' if p.covers_start else 'no':>9}  {p.strong_area:11.4f}")
    if intervals:
        print(
            f"certifying intervals (sampled every {step:.2f}°: the samples in them certify, directions "
            f"between samples were not checked, each end is known only to within one step):"
        )
        for iv in intervals:
            print(
                f"  θ ∈ {_bound_text(*iv)}  width {_deg(interval_width(iv)):.1f}°, "
                f"middle {_deg(interval_middle(iv)):.1f}°"
            )
        print(f"best direction: θ = {_deg(best[0]):.2f}° (middle of the widest interval, checked again)")
    else:
        print("no sampled direction certifies the start region in one motion")
    if result["png"]:
        extra = f" ({result['trajectories']})" if result["trajectories"] else ""
        print(f"picture: {result['png']}{extra}")


# ---------------------------------------------------------------------------
# render
# ---------------------------------------------------------------------------


def _render_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", help="task file (canonical proto3 JSON)")
    p.add_argument(
        "-o",
        "--output",
        type=cadimport.render_output,
        required=True,
        metavar="OUT",
        help="picture to write (.png or .svg), or the task's geometry as a drawing (.dxf, docs/cad.md)",
    )
    cadimport.add_render_arguments(p)
    what = p.add_mutually_exclusive_group()
    what.add_argument(
        "--direction",
        "-d",
        type=finite_float,
        metavar="DEG",
        help="also draw the pre-image of the goal for this direction (degrees)",
    )
    what.add_argument(
        "--strategy",
        metavar="STRATEGY.json",
        help="draw a strategy, one picture per level (the pictures of plan --png): OUT "
        "itself for one level, else OUT's name with -level-L added",
    )
    p.add_argument(
        "--trajectories",
        type=integer(0, 1000),
        default=None,
        metavar="N",
        help="simulated motions drawn with --direction (default 0), closed-loop runs per "
        f"picture with --strategy (default {DEFAULT_STRATEGY_TRAJECTORIES})",
    )
    p.add_argument("--seed", type=int, default=0, help="seed for the simulated motions (default 0)")
    p.add_argument(
        "--animate",
        type=_animation_path("--animate"),
        metavar="OUT.gif",
        help="with --strategy: also write an animation of the closed-loop runs from the start region "
        "stepping through the levels",
    )


def _animation_path(option: str):
    def parse(text: str) -> Path:
        if Path(text).suffix.lower() != ".gif":
            raise argparse.ArgumentTypeError(f"{option}: the animation's name must end in .gif, got {text!r}")
        return Path(text)

    return parse


@subcommand("render", "draw a task's configuration space (and a pre-image or a strategy)", _render_arguments)
def cmd_render(args: argparse.Namespace) -> int:
    """Picture of the task; with ``--direction`` also the pre-image for it;
    with ``--strategy`` one picture per level of the strategy; ``-o TASK.dxf``
    the task's geometry as a drawing (finemotion/cli/cadimport.py)."""

    if cadimport.is_dxf(args.output):
        return cadimport.render_dxf(args, load(args.task).task)
    if args.units is not None:
        raise CliError(EXIT_INVALID, "--units is for -o TASK.dxf")
    if args.strategy is not None:
        strategy = _read_strategy(args.strategy)
        loaded = load(args.task)
        _task_hash_note(args, loaded.task, strategy)
        n = DEFAULT_STRATEGY_TRAJECTORIES if args.trajectories is None else args.trajectories
        for written in _write_strategy_pictures(args.output, loaded, strategy, n, args.seed):
            print(written)
        if args.animate is not None:
            runs = closed_loop_runs(loaded.task, loaded.space, strategy, n, seed=args.seed)  # from the start
            print(_write_picture(args.animate, lambda: _render_animation(args.animate, loaded, strategy, runs)))
        return EXIT_OK
    if args.animate is not None:
        raise CliError(EXIT_INVALID, "--animate: needs --strategy (the animation shows a strategy's runs)")
    if args.trajectories is None:
        args.trajectories = 0
    loaded = load(args.task)
    task = loaded.task
    if args.direction is None:
        written = _write_picture(args.output, lambda: _render().save_task_png(args.output, task, loaded.space))
    else:
        theta = wrap(math.radians(args.direction))
        pre = preimage(
            loaded.space, loaded.goal, theta, task.eps_v, stop_speed_fraction=task.options.stop_speed_fraction
        )
        paths, _ = _trajectories(args, loaded, theta, args.trajectories)
        written = _write_picture(
            args.output, lambda: _render().save_preimage_png(args.output, task, loaded.space, pre, theta, paths)
        )
    print(written)
    return EXIT_OK


# ---------------------------------------------------------------------------
# plan, verify, simulate: strategies (finemotion/cli/strategies.py)
# ---------------------------------------------------------------------------

#: Closed-loop runs drawn per strategy picture unless asked otherwise.
DEFAULT_STRATEGY_TRAJECTORIES = 10
#: Closed-loop runs of ``simulate`` unless asked otherwise.
DEFAULT_SIMULATION_RUNS = 500
MAX_SIMULATION_RUNS = 1_000_000

_STRATEGY_EXIT_TEXT = """\
exit codes:
  0  {ok}
  1  internal error
  2  invalid input (task or strategy file, argument, unwritable output)
{extra}  5  {five}
"""

_PLAN_EPILOG = _STRATEGY_EXIT_TEXT.format(
    ok="a strategy was found, written, and every obligation of its certificate PROVED",
    extra=(
        "  3  infeasible: proved that no strategy of this class (candidate directions,\n"
        "     subgoal cells, stick termination, and position and velocity termination\n"
        "     of the last motion) has 1..maxMotions motions; nothing written\n"
        "  4  time limit reached (--time-limit, default the task's options.timeLimitSeconds)\n"
    ),
    five=(
        "strategy found but NOT certified: it is written, the obligations that were\n"
        "     not proved are listed (also with --no-certify, which skips the check)\n"
        "  6  (--edr) no guaranteed strategy exists, but one that ends in the goal or in\n"
        "     a failure it recognizes and reports was found, written and certified"
    ),
)
_VERIFY_EPILOG = _STRATEGY_EXIT_TEXT.format(
    ok="every obligation PROVED (certified)",
    extra="",
    five="NOT certified: some obligation REFUTED or UNKNOWN (listed, with counterexamples)",
)
_SIMULATE_EPILOG = _STRATEGY_EXIT_TEXT.format(
    ok="every simulated run reached the goal",
    extra="",
    five="some run failed (listed); a simulation never certifies a strategy",
)


def _read_strategy(path) -> model.Strategy:
    """Read a strategy file; exit 2 naming the field when it is malformed or
    exceeds a size limit of :mod:`finemotion.core.strategylimits` (levels, regions,
    vertices, witness pieces, digits of exact rationals)."""
    try:
        strategy = read_strategy(path)
    except StrategyFileError as e:
        raise CliError(EXIT_INVALID, str(e)) from None
    too_large = strategylimits.strategy_limit_violations(strategy)
    if too_large:
        raise CliError(EXIT_INVALID, f"strategy {path} exceeds the size limits: {strategylimits.describe(too_large)}")
    return strategy


def _writable_file(path: Path, option: str) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise CliError(EXIT_INVALID, f"{option}: {path} is a directory")
    if not parent.is_dir():
        raise CliError(EXIT_INVALID, f"{option}: cannot write {path}: directory {parent} does not exist")


def _picture_dir(path: Path, option: str) -> Path:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CliError(EXIT_INVALID, f"{option}: cannot create directory {path}: {e.strerror or e}") from None
    return path


def _task_hash_note(args, task, strategy: model.Strategy) -> None:
    planned = strategy.task_hash
    if planned and planned != task_hash(task):
        _note(
            args,
            "note: the strategy was planned for a different task (its taskHash differs); "
            "it is checked against this one",
        )


def _strategy_runs(task, space, strategy: model.Strategy, n: int, seed: int) -> dict:
    """Closed-loop runs for the pictures: from the start region for the top
    level, from each lower level's subgoal for that level."""
    try:
        return {
            i: closed_loop_runs(task, space, strategy, n, seed=seed, level_index=i) for i in range(len(strategy.levels))
        }
    except UnsupportedStrategy as e:
        raise CliError(EXIT_INVALID, f"the executor cannot run this strategy: {e}") from None


def _write_strategy_pictures(
    out, loaded: LoadedTask, strategy: model.Strategy, n: int, seed: int, *, prefix: Optional[str] = None
) -> list:
    runs = _strategy_runs(loaded.task, loaded.space, strategy, n, seed)
    written = []
    _write_picture(
        Path(out),
        lambda: written.extend(
            _render().save_strategy_pngs(out, loaded.task, loaded.space, strategy, runs, prefix=prefix)
        ),
    )
    return [str(p) for p in written]


def _print_lines(lines) -> None:
    for line in lines:
        print(line)


def _certificate_json(certificate: Optional[model.Certificate]) -> Optional[dict]:
    if certificate is None:
        return None
    out = {
        "certified": certificate.certified,
        "seconds": certificate.seconds,
        "obligations": obligation_rows(certificate),
    }
    full = certificate.to_dict()
    for key in ("tolerances", "robustness", "margins", "execution", "claim"):
        if key in full:
            out[key] = full[key]
    return out


def _plan_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", help="task file (canonical proto3 JSON)")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="STRATEGY.json",
        help="where to write the strategy (canonical proto3 JSON of finemotion.v1.Strategy)",
    )
    p.add_argument("--png", type=Path, metavar="DIR", help="write one picture per level to DIR (TASKFILE-level-L.png)")
    p.add_argument(
        "--trajectories",
        type=integer(0, 1000),
        default=DEFAULT_STRATEGY_TRAJECTORIES,
        metavar="N",
        help=f"closed-loop simulated runs drawn per picture (default {DEFAULT_STRATEGY_TRAJECTORIES})",
    )
    p.add_argument(
        "--time-limit",
        type=positive_float,
        metavar="SECONDS",
        help="stop with exit code 4 after this long (default: the task's options.timeLimitSeconds)",
    )
    p.add_argument(
        "--no-certify",
        action="store_true",
        help="skip the certificate check (the strategy is then NOT certified: exit code 5)",
    )
    p.add_argument(
        "--edr",
        action="store_true",
        help="when no guaranteed strategy exists, plan one that ends in the goal or in a failure it "
        "recognizes (error detection; exit code 6)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the solver and of the pictures' runs (default 0)")
    p.add_argument(
        "--jobs",
        type=integer(0, 256),
        default=0,
        metavar="N",
        help="processes that compute the per-direction projections (default 0: every usable core; "
        "the strategy is the same for any N; in-process plans only)",
    )
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    _server_option(p)
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--detach",
        action="store_true",
        help="with --server: start the plan as a long-running operation, print its name and exit 0 "
        "(nothing is written; the plan runs on the server whatever happens to this command)",
    )
    group.add_argument(
        "--attach",
        metavar="OPERATION",
        help="with --server: do not start a plan, wait for the operation OPERATION (printed by --detach, "
        "from any machine) and report and write its result as if planned now (--timeout bounds the wait)",
    )


@subcommand("plan", "synthesize a certified multi-motion strategy for a task", _plan_arguments, _PLAN_EPILOG)
def cmd_plan(args: argparse.Namespace) -> int:
    """Plan, certify, print the strategy in words and its certificate, write it."""
    if (args.detach or args.attach) and not getattr(args, "server", None):
        raise CliError(EXIT_INVALID, f"{'--detach' if args.detach else '--attach'} needs --server HOST:PORT")
    if args.detach:
        return _detach_plan(args)
    _writable_file(args.output, "-o")
    if args.png is not None:
        _picture_dir(args.png, "--png")
    progress = PhaseProgress(quiet=args.quiet)
    t0 = time.monotonic()
    planned = _remote_plan(args, progress) if getattr(args, "server", None) else _local_plan(args, progress)
    progress.flush()
    seconds = time.monotonic() - t0
    result = planned.result
    status = result.status
    _note(args, f"plan: done        {status.name} after {seconds:.1f} s")
    out = {
        "task": planned.name,
        "file": str(args.task),
        "status": status.name,
        "motions": int(result.motions),
        "infeasible_motions": list(result.infeasible_motions),
        "reason": result.reason,
        "certified": False,
        "certification": "",
        "strategy_file": None,
        "png": [],
        "seconds": seconds,
        "stats": dict(result.stats),
    }
    lines = []
    found = (model.PlanStatus.EXACT_SOLUTION, model.PlanStatus.EDR_SOLUTION, model.PlanStatus.UNCERTIFIED)
    if status in found and result.strategy is not None:
        code = _plan_found(args, planned, seconds, out, lines)
    else:
        code = _plan_not_found(planned, seconds, out, lines)
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        _print_lines(lines)
    if code == EXIT_NOT_CERTIFIED:
        _note(args, f"warning: {out['certification']}")
    return code


class _Planned(NamedTuple):
    """What ``plan`` computed, in-process or by a service."""

    #: In-process and from a service alike.
    result: model.PlanResult
    name: str
    max_motions: int
    #: The task as loaded in-process (None when a service planned it).
    loaded: Optional[LoadedTask]


def _local_plan(args, progress) -> _Planned:
    loaded = load(args.task)
    task = loaded.task
    result = _synthesize(loaded, progress, args)
    return _Planned(result, task.name, task.options.max_motions, loaded)


def _plan_not_found(planned: _Planned, seconds: float, out: dict, lines: list) -> int:
    """The result of a plan without a strategy (infeasible, time limit, other): its exit code and lines."""
    result, name, status = planned.result, planned.name, planned.result.status
    if status is model.PlanStatus.INFEASIBLE:
        # In-process the reason ends with the abstraction's resolution (synthesis.abstraction_note).
        note = (
            result.reason[result.reason.find("abstraction: ") :]
            if planned.loaded is not None and "abstraction: " in result.reason
            else ""
        )
        upto = max(list(result.infeasible_motions) or [planned.max_motions])
        out["reason"] = (
            f"proved infeasible for 1..{upto} motions: no strategy of this class (candidate "
            f"directions, subgoal cells, stick termination, and position and velocity termination of "
            f"the last motion) has at most {upto} motion(s); "
            f"no strategy written" + (f"; {note}" if note else "")
        )
        lines.append(f"task {name}: INFEASIBLE — {out['reason']} ({seconds:.1f} s)")
        return EXIT_INFEASIBLE
    if status is model.PlanStatus.TIMEOUT:
        out["reason"] = f"time limit reached: {result.reason}; no strategy written"
        lines.append(f"task {name}: TIMEOUT — {out['reason']}")
        return EXIT_TIME_LIMIT
    lines.append(f"task {name}: {status.name} — {result.reason or 'no strategy'}")
    return EXIT_INTERNAL


def _plan_found(args, planned: _Planned, seconds: float, out: dict, lines: list) -> int:
    """Write the strategy found, describe it and its certificate, draw it: the exit code."""
    result = planned.result
    certificate = result.certificate
    strategy = model.Strategy.coerce(result.strategy)
    try:
        out["strategy_file"] = write_strategy(args.output, strategy)
    except OSError as e:
        raise CliError(EXIT_INVALID, f"-o: cannot write {args.output}: {e.strerror or e}") from None
    impossible = list(result.infeasible_motions)
    lines.append(
        f"task {planned.name}: {result.motions} motion(s)"
        + (f"; {', '.join(map(str, impossible))} motion(s) proved impossible" if impossible else "")
        + f" ({seconds:.1f} s)"
    )
    lines.extend(_strategy_text(strategy))
    out["strategy"] = describe(strategy)
    out["certificate"] = _certificate_json(certificate)
    if certificate is not None:
        lines.extend(certificate_lines(certificate))
    if args.png is not None:
        loaded = planned.loaded if planned.loaded is not None else load(args.task)
        out["png"] = _write_strategy_pictures(
            args.png, loaded, strategy, args.trajectories, args.seed, prefix=Path(args.task).stem
        )
    certified = certificate is not None and certificate.certified
    out["certified"] = certified
    if certified and result.status is model.PlanStatus.EDR_SOLUTION:
        code = EXIT_EDR
        out["certification"] = (
            "certified as an error-detection strategy: every obligation PROVED for the claim "
            "'the goal or a recognized failure' (no guaranteed strategy exists within the limits)"
        )
    elif certified:
        code = EXIT_OK
        out["certification"] = "certified: every obligation PROVED"
    else:
        code = EXIT_NOT_CERTIFIED
        out["certification"] = (
            f"strategy found but NOT certified: {_not_certified(args, certificate, result.certification_detail)}"
        )
    lines.append(f"strategy written to {out['strategy_file']}")
    for path in out["png"]:
        lines.append(f"picture: {path}")
    lines.append(
        ("result: CERTIFIED (goal or recognized failure)" if code == EXIT_EDR else "result: CERTIFIED")
        if certified
        else "result: " + out["certification"]
    )
    return code


def _not_certified(args, certificate: Optional[model.Certificate], detail: str) -> str:
    """Why a strategy found is not certified."""
    if args.no_certify:
        return "the certificate check was skipped (--no-certify)"
    if certificate is None:
        return detail or "no certificate"
    failed = failed_obligations(certificate)
    return (
        f"{len(failed)} obligation(s) not proved: "
        + "; ".join(f"{r['kind']} level {r['level']} region {r['region']} {r['verdict']}" for r in failed[:6])
        + (" ..." if len(failed) > 6 else "")
    )


def _strategy_text(strategy: model.Strategy) -> list:
    return strategy_lines(strategy)


@contextlib.contextmanager
def _cancel_on_interrupt(termination: Termination):
    """Ctrl-C (SIGINT) cancels ``termination`` instead of raising: the computation
    stops at its next check and returns its honest outcome.  A second Ctrl-C
    interrupts as usual.  Only in the main thread, where signals arrive."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)

    def on_interrupt(signum, frame):
        termination.cancel()
        signal.signal(signal.SIGINT, previous)

    signal.signal(signal.SIGINT, on_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _synthesize(loaded: LoadedTask, progress, args):
    """Plan and certify in-process until ``--time-limit`` (default the task's) or Ctrl-C.

    An interrupted plan ends as any interrupted command does (KeyboardInterrupt:
    "error: interrupted", exit 130), once the planner has stopped.
    """
    limit = args.time_limit if args.time_limit is not None else loaded.task.options.time_limit_seconds
    termination = Termination.after(limit)
    with _cancel_on_interrupt(termination):
        result = synthesize(
            loaded.task,
            space=loaded.space,
            progress=progress,
            termination=termination,
            seed=args.seed,
            certify=not args.no_certify,
            edr=args.edr,
            jobs=args.jobs,
        )
    if termination.cancelled():
        raise KeyboardInterrupt
    return result


def _remote_task(args):
    """The task message of ``plan --server`` (unvalidated: the server validates it), with ``--time-limit``."""
    msg = remote.read_task(args.task)
    if args.time_limit is not None:
        msg.options.time_limit_seconds = args.time_limit
    return msg


def _remote_plan(args, progress):
    """``plan --server``: the same result, computed by the service (``--attach``: by an operation started earlier)."""
    msg = _remote_task(args)
    try:
        with remote.connect(args, source=args.task) as planner:
            if args.attach:
                wait = args.timeout if args.timeout is not None else ATTACH_TIMEOUT
                r = remote.attach(planner, args.attach, progress=progress, timeout=wait)
            else:
                r = remote.plan(
                    planner,
                    msg,
                    progress=progress,
                    seed=args.seed,
                    skip_certification=args.no_certify,
                    edr=args.edr,
                    timeout=args.timeout,
                )
    except remote.RemoteError as e:
        raise CliError(e.code, e.message) from None
    return _Planned(r, msg.name, msg.options.max_motions or DEFAULT_MAX_MOTIONS, None)


def _detach_plan(args) -> int:
    """``plan --server --detach``: start a long-running operation and print how to fetch it."""
    msg = _remote_task(args)
    try:
        with remote.connect(args, source=args.task) as planner:
            name = planner.start_plan(msg, seed=args.seed, skip_certification=args.no_certify, edr=args.edr)
    except remote.RemoteError as e:
        raise CliError(e.code, e.message) from None
    if args.json:
        print(json.dumps({"operation": name, "server": args.server, "task": str(args.task)}, indent=2))
    else:
        print(f"operation {name} started on {args.server}")
        print(f"fetch it with: finemotion plan {args.task} -o {args.output} --server {args.server} --attach {name}")
    return 0


def _verify_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", help="task file (canonical proto3 JSON)")
    p.add_argument("strategy", help="strategy file (canonical proto3 JSON of finemotion.v1.Strategy)")
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--build-witness",
        dest="build_witness",
        action="store_true",
        default=True,
        help="give every commanded policy region without a witness (or without consistent "
        "cells) one from the untrusted builder before checking (the default; the "
        "checker still proves everything)",
    )
    group.add_argument(
        "--no-build-witness",
        dest="build_witness",
        action="store_false",
        help="check the strategy exactly as written (regions without a witness are not proved)",
    )
    p.add_argument("--json", action="store_true", help="print the certificate as JSON")
    _server_option(p)


@subcommand(
    "verify", "check every proof obligation of a strategy (independent checker)", _verify_arguments, _VERIFY_EPILOG
)
def cmd_verify(args: argparse.Namespace) -> int:
    """Print the obligation table; exit 0 only when every obligation is PROVED."""
    typed = _read_strategy(args.strategy)
    remote_mode = bool(getattr(args, "server", None))
    loaded = None
    if not remote_mode or args.build_witness:
        loaded = load(args.task)
        _task_hash_note(args, loaded.task, typed)
    if args.build_witness:
        typed, added = pipeline.complete_evidence(loaded.task, typed, loaded.space)
        if added.consistent_cells:
            _note(
                args,
                f"verify: listed the consistent cells of {added.consistent_cells} policy region(s) "
                "that listed none (untrusted; checked by the recognition obligation)",
            )
        if added.witnesses or added.witnesses_failed:
            _note(
                args,
                f"verify: built witnesses for {added.witnesses} policy region(s) that carried none"
                + (
                    f"; the builder found none for {added.witnesses_failed} (their motion does not "
                    "provably reach the next subgoal)"
                    if added.witnesses_failed
                    else ""
                ),
            )
    if remote_mode:
        certificate = _remote_verify(args, loaded.msg if loaded is not None else None, typed)
    else:
        termination = Termination.never()
        with _cancel_on_interrupt(termination):
            certificate = pipeline.certify_strategy(
                loaded.task, typed, space=loaded.space, termination=termination
            ).certificate
        if termination.cancelled():
            raise KeyboardInterrupt
    certified = certificate.certified
    if args.json:
        print(
            json.dumps(
                {
                    "task": str(args.task),
                    "strategy": str(args.strategy),
                    "certified": certified,
                    "certificate": _certificate_json(certificate),
                },
                indent=2,
                default=str,
            )
        )
    else:
        _print_lines(certificate_lines(certificate))
    return EXIT_OK if certified else EXIT_NOT_CERTIFIED


def _remote_verify(args, msg, strategy) -> model.Certificate:
    if msg is None:
        msg = remote.read_task(args.task)
    try:
        with remote.connect(args, source=args.task) as planner:
            return remote.verify(planner, msg, strategy, timeout=args.timeout)
    except remote.RemoteError as e:
        raise CliError(e.code, e.message) from None


#: ``simulate`` tests what a certificate claims: every sensing error exactly ε_c long.
DEFAULT_SENSING = "at-bound"


def _simulate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", help="task file (canonical proto3 JSON)")
    p.add_argument("strategy", help="strategy file (canonical proto3 JSON of finemotion.v1.Strategy)")
    p.add_argument(
        "--runs",
        "-n",
        type=integer(1, MAX_SIMULATION_RUNS),
        default=DEFAULT_SIMULATION_RUNS,
        metavar="N",
        help=f"closed-loop runs (default {DEFAULT_SIMULATION_RUNS})",
    )
    p.add_argument("--seed", type=integer(0, 2**63 - 1), default=0, help="random seed (default 0)")
    p.add_argument(
        "--sensing",
        choices=tuple(SENSING_MODES),
        default=None,
        help=f"how each observation's sensing error is drawn (default {DEFAULT_SENSING}; not with --server): "
        + "; ".join(f"{k}: {v}" for k, v in SENSING_MODES.items()),
    )
    p.add_argument(
        "--engine",
        choices=tuple(engines.ENGINES),
        default=engines.DEFAULT_ENGINE,
        help=f"physics engine (default {engines.DEFAULT_ENGINE}); another than {engines.DEFAULT_ENGINE} runs the same "
        f"runs in both and prints one table: " + "; ".join(f"{k}: {v}" for k, v in engines.ENGINES.items()),
    )
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    _server_option(p)


@subcommand("simulate", "closed-loop Monte-Carlo execution of a strategy", _simulate_arguments, _SIMULATE_EPILOG)
def cmd_simulate(args: argparse.Namespace) -> int:
    """Success rate, mean motions and time over ``--runs`` runs; the failures listed.

    With ``--engine`` other than the built-in simulator the same runs are
    made in both engines and reported side by side (finemotion/cli/compare.py).
    """
    strategy = _read_strategy(args.strategy)
    engine = getattr(args, "engine", engines.DEFAULT_ENGINE)
    if engine == engines.DEFAULT_ENGINE:
        report, sampled = _simulate_in(args, strategy, engine)
        _print_simulation(args, report, sampled)
        return EXIT_OK if compare.ended_as_claimed(report) else EXIT_NOT_CERTIFIED
    if not getattr(args, "server", None) and engines.unavailable(engine):
        raise CliError(EXIT_INVALID, f"--engine {engine}: {engines.unavailable(engine)}")
    done = [(name, *_simulate_in(args, strategy, name)) for name in (engines.DEFAULT_ENGINE, engine)]
    sensing = None if getattr(args, "server", None) else args.sensing or DEFAULT_SENSING
    compare.print_engines(args, done, seed=args.seed, sensing=sensing)
    return EXIT_OK if all(compare.ended_as_claimed(r) for _, r, _ in done) else EXIT_NOT_CERTIFIED


def _simulate_in(args: argparse.Namespace, strategy, engine: str):
    """The typed report of ``args``'s runs in ``engine``, and the core's report (None for ``--server``)."""
    sampled = None
    if getattr(args, "server", None):
        if args.sensing is not None:
            raise CliError(EXIT_INVALID, "--sensing: the service draws its own sensing errors; omit it with --server")
        msg = remote.read_task(args.task)
        wire = "" if engine == engines.DEFAULT_ENGINE else engine
        try:
            with remote.connect(args, source=args.task) as planner:
                report = remote.simulate(
                    planner, msg, strategy, args.runs, seed=args.seed, timeout=args.timeout, engine=wire
                )
        except remote.RemoteError as e:
            raise CliError(e.code, e.message) from None
    else:
        loaded = load(args.task)
        _task_hash_note(args, loaded.task, strategy)
        try:
            Executor(strategy)  # refuses what it does not implement, before any run
        except UnsupportedStrategy as e:
            raise CliError(EXIT_INVALID, f"strategy {args.strategy}: the executor cannot run it: {e}") from None
        try:
            sampled = simulate_strategy(
                loaded.task,
                strategy,
                Executor,
                args.runs,
                seed=args.seed,
                space=loaded.space,
                sensing=args.sensing or DEFAULT_SENSING,
                progress=Progress(
                    "simulate: runs" + ("" if engine == engines.DEFAULT_ENGINE else f" ({engine})"), quiet=args.quiet
                ),
                engine=engines.factory(engine),
            )
        except engines.EngineModelError as e:
            raise CliError(EXIT_INVALID, f"task {args.task}: {e} (--engine {engine})") from None
        report = simulation_report(sampled)
    return report, sampled


def _world_json(world) -> dict:
    return {
        "offset": list(world.offset),
        "friction": list(world.friction),
        "tilt": list(world.tilt),
        "sensing_direction": world.sensing_direction,
    }


def _print_simulation(args, report: model.SimulationReport, sampled=None) -> None:
    """The closed-loop report as text or (``--json``) one JSON object.

    ``sampled`` (the core's report, in-process runs only) adds what the runs
    sampled and each failure's run index and world, so that it can be replayed.
    """
    origin = model.Vec2()
    failures: List[Dict[str, Any]] = [
        {
            "start": list((f.start or origin).xy),
            "reason": f.reason,
            "history": f.history,
            "rest_positions": [list(p.xy) for p in f.path],
        }
        for f in report.failures
    ]
    worlds = list(sampled.failures) if sampled is not None else []
    for row, w in zip(failures, worlds):
        row["run"] = w.run
        if w.world is not None:
            row["world"] = _world_json(w.world)
    if args.json:
        doc = {
            "task": str(args.task),
            "strategy": str(args.strategy),
            "runs": report.runs,
            "successes": report.successes,
            "success_rate": report.success_rate,
            "recognized_failures": report.recognized_failures,
            "mean_motions": report.mean_motions,
            "mean_time": report.mean_time,
            "p99_motions": report.p99_motions,
            "max_motions": report.max_motions,
            "p99_time": report.p99_time,
            "max_time": report.max_time,
            "wall_seconds": report.wall_seconds,
            "failures": failures,
        }
        if sampled is not None:
            doc["sampled"] = {
                "seed": args.seed,
                "sensing": sampled.sensing,
                "eps_c": sampled.eps_c,
                "geometry": sampled.geometry,
                "orientation": sampled.orientation,
                "friction_ranges": [list(r) for r in sampled.friction_ranges],
                "worlds": sampled.worlds,
            }
        print(json.dumps(doc, indent=2))
    else:
        print(f"closed-loop simulation of {args.strategy} on {args.task}: {report.runs} runs (seed {args.seed})")
        if sampled is not None:
            print(f"  sampled       {sampled.sampled()}")
        print(f"  success rate  {report.success_rate:.4f} ({report.successes}/{report.runs})")
        if report.recognized_failures:
            print(
                f"  recognized failures {report.recognized_failures / report.runs:.4f} "
                f"({report.recognized_failures}/{report.runs}; ended in a failed region, reported by the executor)"
            )
        print(
            f"  motions       mean {report.mean_motions:.2f}   99th percentile {report.p99_motions}   "
            f"max {report.max_motions}   (successful runs)"
        )
        print(
            f"  time          mean {report.mean_time:.2f} s   99th percentile {report.p99_time:.2f} s   "
            f"max {report.max_time:.2f} s   (simulated, successful runs)   wall {report.wall_seconds:.1f} s"
        )
        if failures:
            print(f"  failures ({len(failures)}):")
            for i, f in enumerate(report.failures[:20]):
                start = f.start or origin
                rest = " → ".join(f"({p.x:.3g}, {p.y:.3g})" for p in f.path[1:6])
                world = worlds[i] if i < len(worlds) else None
                print(
                    (f"    run {world.run} " if world is not None else "    ")
                    + f"start ({start.x:.4g}, {start.y:.4g}): {f.reason}"
                    + (f"; error histories {f.history}" if f.history else "")
                    + (f"; came to rest at {rest}" if rest else "")
                    + (f"\n      world: {world.world.describe()}" if world is not None and world.world else "")
                )
            if len(failures) > 20:
                print(f"    ... and {len(failures) - 20} more")
        else:
            print("  failures      none")


# ---------------------------------------------------------------------------
# serve, and --server for the subcommands that have an RPC (finemotion/cli/remote.py)


def _server_option(p: argparse.ArgumentParser) -> None:
    """``--server HOST:PORT`` and ``--timeout`` for a subcommand that has an RPC."""
    p.add_argument(
        "--server",
        metavar="HOST:PORT",
        help="send the request to a running finemotion service instead of computing in-process",
    )
    p.add_argument(
        "--timeout",
        type=positive_float,
        default=None,
        metavar="SECONDS",
        help=f"deadline of the request with --server (default {DEFAULT_TIMEOUT:g} s; "
        "plan: at least the task's time limit plus a margin)",
    )


def _remote_preimage(args: argparse.Namespace) -> dict:
    """``preimage --server``: the same result dict, computed by the service."""
    if args.png is not None:
        raise CliError(EXIT_INVALID, "--png draws the pre-image in-process; it cannot be combined with --server")
    msg = remote.read_task(args.task)
    theta = wrap(math.radians(args.direction))
    try:
        with remote.connect(args, source=args.task) as planner:
            r = remote.preimage(planner, msg, theta, timeout=args.timeout)
    except remote.RemoteError as e:
        raise CliError(e.code, e.message) from None
    return {
        "task": msg.name,
        "file": str(args.task),
        "direction_deg": _deg(r.direction),
        "direction_rad": r.direction,
        "eps_v_rad": msg.uncertainty.velocity_angle,
        "friction": msg.friction,
        "strong_area": r.strong_area,
        "weak_area": r.weak_area,
        "start_area": r.start_area,
        "covers_start": r.covers_start,
        "png": None,
        "trajectories": None,
    }


def _batch_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("tasks", nargs="+", metavar="TASK", help="task files (canonical proto3 JSON)")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="DIR",
        help="directory for the strategies, one per task named after its file (TASKFILE.strategy.json), "
        "and batch.json (every task's status, motions, certification and time)",
    )
    p.add_argument(
        "--ray",
        metavar="local|ADDRESS",
        help="plan on Ray: 'local' starts a local instance on every core (stopped at the end), an address "
        "('auto', HOST:PORT) joins a running cluster whose nodes have finemotion installed; "
        "default: one after another in this process",
    )
    p.add_argument("--cpus", type=integer(1), metavar="N", help="with --ray local: CPUs to use (default: all)")
    p.add_argument("--time-limit", type=positive_float, metavar="SECONDS", help="per task (default: each task's own)")
    p.add_argument("--no-certify", action="store_true", help="skip the certificate checks (exit code 5)")
    p.add_argument("--edr", action="store_true", help="plan with error detection where no guaranteed strategy exists")
    p.add_argument("--seed", type=int, default=0, help="seed of the solver (default 0)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")


_BATCH_EPILOG = """Results are printed as each task finishes. Exit code: 0 when every task has a
certified strategy, else that of `finemotion plan` for the first task (in the
order given) without one (3 infeasible, 4 time limit, 5 not certified, 6 EDR).
Every task file is read and validated before any is planned (exit 2 naming
the file and the field).
"""


@subcommand("batch", "plan many tasks (a part family, variants) in-process or on Ray", _batch_arguments, _BATCH_EPILOG)
def cmd_batch(args: argparse.Namespace) -> int:
    loaded = []
    for path in args.tasks:
        try:
            loaded.append((Path(path).stem, load(path).task))
        except TaskValidationError as e:
            raise CliError(EXIT_INVALID, f"{path}: {e}") from None
    stems = [n for n, _ in loaded]
    try:
        batch.check_names(stems)
    except ValueError as e:
        raise CliError(
            EXIT_INVALID, f"task files must have distinct names (the strategies are named after them): {e}"
        ) from None
    if args.cpus is not None and args.ray != batch.LOCAL:
        raise CliError(EXIT_INVALID, "--cpus: only with --ray local")
    try:
        args.output.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CliError(EXIT_INVALID, f"-o: cannot create {args.output}: {e.strerror or e}") from None
    t0 = time.monotonic()
    rows: Dict[str, dict] = {}
    try:
        for item in batch.plan_batch(
            loaded,
            ray=args.ray,
            certify=not args.no_certify,
            edr=args.edr,
            seed=args.seed,
            time_limit=args.time_limit,
            num_cpus=args.cpus,
        ):
            r = item.result
            row = {
                "status": r.status.name,
                "motions": int(r.motions),
                "certified": bool(r.certified),
                "seconds": round(item.seconds, 3),
                "where": item.where,
                "strategy_file": None,
                "reason": r.reason,
            }
            if r.strategy is not None:
                row["strategy_file"] = write_strategy(args.output / f"{item.name}.strategy.json", r.strategy)
            rows[item.name] = row
            if not args.json:
                _note(
                    args,
                    f"batch: {len(rows)}/{len(loaded)} {item.name}: {r.status.name}, {r.motions} motion(s), "
                    f"{'certified' if r.certified else 'not certified'}, {item.seconds:.1f} s ({item.where})",
                )
    except batch.RayUnavailable as e:
        raise CliError(EXIT_INTERNAL, str(e)) from None
    summary = {
        "tasks": {name: rows[name] for name in stems},
        "ray": args.ray,
        "seconds": round(time.monotonic() - t0, 3),
    }
    (args.output / "batch.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        for name in stems:
            row = rows[name]
            print(
                f"{name}: {row['status']}, {row['motions']} motion(s), "
                f"{'certified' if row['certified'] else 'NOT certified'}, {row['seconds']:.1f} s"
            )
        print(f"{len(stems)} task(s) in {summary['seconds']:.1f} s; strategies in {args.output}")
    for name in stems:
        row = rows[name]
        if row["status"] == "EXACT_SOLUTION" and row["certified"]:
            continue
        if row["status"] == "EDR_SOLUTION" and row["certified"]:
            return EXIT_EDR
        return _BATCH_EXIT.get(row["status"], EXIT_NOT_CERTIFIED)
    return EXIT_OK


_BATCH_EXIT = {"INFEASIBLE": EXIT_INFEASIBLE, "TIMEOUT": EXIT_TIME_LIMIT}


def _serve_arguments(p: argparse.ArgumentParser) -> None:
    server.add_arguments(p)


def _demo_arguments(p: argparse.ArgumentParser) -> None:
    demo.add_arguments(p)


@subcommand(
    "demo",
    "plan the bundled reference tasks of LMT's Figs. 10 and 17 (no server needed), print and draw them",
    _demo_arguments,
)
def cmd_demo(args: argparse.Namespace) -> int:
    return demo.run(args)


@subcommand(
    "tolerance",
    "the largest error (or friction) a task tolerates: bisection between a certified and an infeasible value",
    lambda p: (tolerance.add_arguments(p), _server_option(p)),
    tolerance.EPILOG,
)
def cmd_tolerance(args: argparse.Namespace) -> int:
    try:
        return tolerance.run(args, _render)
    except tolerance.ToleranceError as e:
        raise CliError(e.code, str(e)) from None


@subcommand(
    "import",
    "build a task from a DXF or SVG drawing (layers or ids name the part, fixtures, goal, start)",
    cadimport.add_arguments,
    cadimport.EPILOG,
)
def cmd_import(args: argparse.Namespace) -> int:
    """A task from a CAD drawing (finemotion/cli/cadimport.py, finemotion/cad.py; the cad extra)."""
    return cadimport.run(args)


@subcommand(
    "export",
    "write a robot program for a strategy: a URScript program for UR e-Series arms (not run on hardware)",
    export_cli.add_arguments,
    export_cli.EPILOG,
)
def cmd_export(args: argparse.Namespace) -> int:
    try:
        return export_cli.run(args)
    except export_cli.ExportCliError as e:
        raise CliError(e.code, e.message) from None


@subcommand("serve", "run the gRPC planning service (until SIGTERM or Ctrl-C)", _serve_arguments)
def cmd_serve(args: argparse.Namespace) -> int:
    """``python -m finemotion.service`` under the CLI: same options, exit 0 after a clean shutdown."""
    return server.run(args)


# ---------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show the traceback of internal errors"
    )
    common.add_argument(
        "--quiet", "-q", action="store_true", default=argparse.SUPPRESS, help="no progress or notes on stderr"
    )
    parser = argparse.ArgumentParser(
        prog=PROG,
        parents=[common],
        description="Certified fine-motion strategies: planning, checking, simulation, pre-images, "
        "direction sweeps and pictures.",
        epilog=EXIT_CODES_TEXT,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in _COMMANDS.values():
        p = sub.add_parser(
            command.name,
            help=command.help,
            description=command.help,
            parents=[common],
            epilog=command.epilog,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        command.arguments(p)
        if command.name != "serve":  # the service has its own quotas (server.add_arguments)
            cli_limits.add_arguments(p)
        p.set_defaults(_run=command.run)
    return parser


#: The option that raises the limit a violation's description names.
_LIMIT_OPTIONS = (
    ("too many vertices in total", "--max-total-vertices"),
    ("too many vertices", "--max-vertices"),
    ("too many obstacles", "--max-obstacles"),
)


def _report_invalid(error) -> None:
    source = f" {error.source}" if getattr(error, "source", None) else ""
    for v in error.violations:
        hint = next(
            (f" (in-process limit: {opt} raises it)" for text, opt in _LIMIT_OPTIONS if text in v.description), ""
        )
        print(f"error: invalid task{source}: {v.field}: {v.description}{hint}", file=sys.stderr)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command line; returns the exit code (never raises, never exits)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help (0) or a usage error (2), already printed
        return e.code if isinstance(e.code, int) else EXIT_INVALID
    args.debug = getattr(args, "debug", False)
    args.quiet = getattr(args, "quiet", False)
    global _limits
    _limits = args.limits = cli_limits.from_args(args)
    try:
        return args._run(args)
    except TaskValidationError as e:
        _report_invalid(e)
        return EXIT_INVALID
    except (CliError, cadimport.CadImportError) as e:
        print(f"error: {e.message}", file=sys.stderr)
        return e.code
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return EXIT_OK
    except Exception as e:  # the last resort: a message, not a crash
        if args.debug:
            traceback.print_exc()
        print(f"error: internal error: {type(e).__name__}: {e}", file=sys.stderr)
        if not args.debug:
            print("(run again with --debug to see the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
