"""``finemotion tolerance TASK --vary NAME``: the largest error a task can take.

Plans copies of the task with one parameter changed, in-process and exactly
as ``finemotion plan`` does (:func:`finemotion.core.synthesis.synthesize`,
certified by the independent checker), and brackets the value where planning
stops succeeding (:func:`finemotion.core.tolerancedesign.find_frontier`):
a certified strategy at the value below, an INFEASIBLE proof ("no strategy
of this class within maxMotions") at the value above.  A probe that ends
otherwise (time limit, not certified, cancelled) backs neither side and
never narrows the bracket; it is reported.

With two names (``--vary A,B``) it maps feasibility on a grid instead.

Probes run in a process pool (``--jobs``), or as Ray tasks (``--ray local``
starts a local instance, ``--ray ADDRESS`` joins a cluster; ``--jobs`` values
per round of a 1-D search), with the same probes and bracket as in one
process for the same ``--jobs``; each plans within the task's time limit (or
``--time-limit``).  With ``--server HOST:PORT`` the service's
DesignTolerance computes the same search, its probes one after another
(bisection; ``--jobs`` does not apply), and the result is printed and
written the same way.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from functools import partial
from pathlib import Path
from typing import Callable, List, Optional, Sequence, Tuple

from finemotion import batch, model
from finemotion.cli import remote
from finemotion.cli.progress import make_bar
from finemotion.cli.strategies import write_strategy
from finemotion.core import tolerancedesign as td
from finemotion.taskmodel import EMBEDDED_LIMITS, Limits, TaskValidationError, parse_task_json
from finemotion.service.argtypes import integer, positive_float
from finemotion.tolerancetask import (  # noqa: F401 - the CLI's names for the shared definitions
    PARAMETERS,
    RANGE_MULTIPLE,
    ProbeSpec,
    default_range,
    invalid_probe,
    limit,
    parse_probe_task,
    probe_of,
    task_at,
    task_value,
    with_value,
)

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_INVALID = 2
EXIT_INFEASIBLE = 3
EXIT_UNBACKED = 5

DEFAULT_GRID = 6
DEFAULT_PRECISION = 0.01

EPILOG = f"""\
--vary NAME sets one field of the task:
  position       uncertainty.position (ε_c)
  velocityAngle  uncertainty.velocityAngle (ε_v, rad)
  friction       the task's friction; every obstacle's own friction and every friction
                 range (tolerances/obstacles frictionMin, frictionMax) is scaled by the
                 same factor (value / the task's friction), so their ratios stay fixed
  geometry       tolerances.geometry (δ)
  orientation    tolerances.orientation (ε_θ, rad)
The error parameters are searched for their LARGEST feasible value (more error is
harder).  Friction: --find max by default (the fine motions slide along surfaces, which
more friction prevents); --find min for a strategy that relies on sticking.
Default range: from 0 to {RANGE_MULTIPLE:g} times the task's value, capped by the field's
validation limit (the limit itself when the task's value is 0).
Only backed probes narrow the bracket: CERTIFIED (EXACT_SOLUTION, every obligation
proved) on one side, INFEASIBLE (proved: no strategy of this class within maxMotions)
on the other; TIMEOUT, UNCERTIFIED and ABORTED probes are listed as unbacked.

exit codes:
  0  the frontier is bracketed to the precision by a certified and an infeasible value
     (a map: every grid point backed)
  2  invalid input (task file, option, range)
  3  infeasible even at the easy end of the range
  5  no backed bracket to the precision (unbacked probes, the frontier outside the
     range, the probe budget spent), or an unbacked grid point
"""


class ToleranceError(Exception):
    """Bad input: the message names the option; exit code 2 (or ``code``, for a failed --server call)."""

    def __init__(self, message: str, code: int = EXIT_INVALID):
        super().__init__(message)
        self.code = code


#: Plan and certify the task at a value (:func:`finemotion.batch.probe`, the service's too).
evaluate = batch.probe


def _probe_line(p: td.Probe, names: Sequence[str]) -> str:
    value = p.value if isinstance(p.value, tuple) else (p.value,)
    shown = ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, value))
    motions = f"{p.motions} motion(s)" if p.motions else "-"
    return f"tolerance: {shown:<28} {p.status:<15} {p.outcome:<10} {motions:<12} {p.seconds:6.1f} s"


def make_map(
    jobs: int,
    names: Sequence[str],
    quiet: bool,
    total: Optional[int] = None,
    ray: Optional[str] = None,
    cpus: Optional[int] = None,
) -> Tuple[Callable, Callable[[], None]]:
    """``map_probes`` for the core, and a function closing its pool (and its progress bar).

    Each probe is written to stderr as it finishes; on a terminal above a
    progress bar of the probes done of at most ``total`` (tqdm, when
    installed).  ``jobs`` > 1 runs them in a pool of spawned processes (a
    fresh interpreter: no solver state or threads inherited by a fork);
    ``ray`` (``"local"`` or an address) runs each as a Ray task instead
    (:func:`finemotion.raybatch.probe_map`; ``cpus`` for a local instance).
    """
    bar = make_bar(sys.stderr, "tolerance: probes", total, "probe") if not quiet and sys.stderr.isatty() else None

    def note(p: td.Probe) -> None:
        if quiet:
            return
        if bar is None:
            print(_probe_line(p, names), file=sys.stderr, flush=True)
            return
        bar.write(_probe_line(p, names), file=sys.stderr)
        bar.update(1)

    def close_bar() -> None:
        if bar is not None:
            bar.close()

    if ray is not None:
        try:
            from finemotion import raybatch
        except ImportError:
            close_bar()
            raise ToleranceError(
                "--ray: Ray is not installed: pip install 'finemotion[ray]' (or run without --ray)"
            ) from None
        try:
            on_ray, close_ray = raybatch.probe_map(ray, cpus, note)
        except batch.RayUnavailable as e:
            close_bar()
            raise ToleranceError(f"--ray: {e}", EXIT_INTERNAL) from None

        def close_all() -> None:
            close_ray()
            close_bar()

        return on_ray, close_all

    if jobs <= 1:

        def sequential(probe, values):
            out = []
            for v in values:
                out.append(probe(v))
                note(out[-1])
            return out

        return sequential, close_bar

    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))

    def parallel(probe, values):
        futures = [pool.submit(probe, v) for v in values]
        for f in as_completed(futures):
            note(f.result())
        return [f.result() for f in futures]

    def close() -> None:
        pool.shutdown(wait=True, cancel_futures=True)
        close_bar()

    return parallel, close


# ---------------------------------------------------------------------------
# Arguments
# ---------------------------------------------------------------------------


def _names(text: str) -> Tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(","))
    for n in names:
        if n not in PARAMETERS:
            raise argparse.ArgumentTypeError(f"unknown parameter {n!r}; choose from {', '.join(PARAMETERS)}")
    if len(names) > 2 or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"one parameter, or two different ones separated by a comma, got {text!r}")
    return names


def _precision(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and 0 < value < 1):
        raise argparse.ArgumentTypeError(f"must be a fraction strictly between 0 and 1 (0.01 = 1 %), got {text!r}")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", help="task file (canonical proto3 JSON)")
    p.add_argument(
        "--vary",
        type=_names,
        required=True,
        metavar="NAME[,NAME]",
        help=f"the parameter to search ({', '.join(PARAMETERS)}); two, comma-separated, map a grid",
    )
    p.add_argument(
        "--find",
        choices=("max", "min"),
        default=None,
        help="friction only: the largest (default) or smallest friction for which a strategy exists",
    )
    p.add_argument(
        "--range",
        nargs=2,
        type=float,
        action="append",
        metavar=("LO", "HI"),
        help="the range searched (once per varied parameter; default 0 to "
        f"{RANGE_MULTIPLE:g}x the task's value, capped by the field's limit)",
    )
    p.add_argument(
        "--precision",
        type=_precision,
        default=DEFAULT_PRECISION,
        metavar="FRACTION",
        help="stop once the bracket is no wider than this fraction of the value found (default 0.01)",
    )
    p.add_argument(
        "--max-motions",
        type=integer(1, 16),
        metavar="N",
        help="plan with at most N motions (default: the task's options.maxMotions)",
    )
    p.add_argument(
        "--time-limit",
        type=positive_float,
        metavar="SECONDS",
        help="time limit of each probe (default: the task's options.timeLimitSeconds)",
    )
    p.add_argument(
        "--max-probes", type=integer(2, 1000), default=td.DEFAULT_MAX_PROBES, help="probe budget of a 1-D search"
    )
    p.add_argument(
        "--grid", type=integer(2, 50), default=DEFAULT_GRID, metavar="N", help="grid points per axis of a 2-D map"
    )
    p.add_argument(
        "--jobs",
        "-j",
        type=integer(1, 256),
        default=os.cpu_count() or 1,
        metavar="N",
        help="probes run in parallel (default: the number of CPUs); a 1-D search probes N values per round "
        "(also with --ray: give the cluster's CPUs); "
        "with --server the service runs the probes one after another (bisection) and this does not apply",
    )
    p.add_argument(
        "--ray",
        metavar="local|ADDRESS",
        help="run the probes as Ray tasks: 'local' starts a local instance (stopped at the end), an address "
        "('auto', HOST:PORT) joins a running cluster whose nodes have finemotion installed",
    )
    p.add_argument("--cpus", type=integer(1), metavar="N", help="with --ray local: CPUs to use (default: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of the solver (default 0)")
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="write summary.json and both backed sides: below-task/-strategy/-certificate.json "
        "and above-task/-result.json",
    )
    p.add_argument("--png", type=Path, metavar="OUT", help="draw the frontier (or the map): .png or .svg")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")


# ---------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------


def _read(path: str, limits: Limits) -> dict:
    """The task file as a JSON dict, validated as a whole first (TaskValidationError)."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise ToleranceError(f"cannot read task file {path}: {e}") from None
    try:
        parse_task_json(text, limits)
        d = json.loads(text)
    except TaskValidationError as e:
        raise TaskValidationError(e.violations, source=path) from None
    return d


def _ranges(args, d: dict) -> List[Tuple[float, float]]:
    given = args.range or []
    if given and len(given) != len(args.vary):
        raise ToleranceError(f"--range: give it once per varied parameter ({len(args.vary)}), got {len(given)}")
    out = []
    for i, name in enumerate(args.vary):
        lo, hi = given[i] if given else default_range(d, name)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ToleranceError(f"--range: {name}: LO and HI must be finite numbers, got {lo:g} {hi:g}")
        if not lo < hi:
            raise ToleranceError(f"--range: {name}: LO ({lo:g}) must be less than HI ({hi:g})")
        out.append((lo, hi))
    return out


def _check_ends(spec: ProbeSpec, ranges: Sequence[Tuple[float, float]]) -> None:
    """Both ends of every range give a valid task (else exit 2 naming --range and the field)."""
    for i, (name, (lo, hi)) in enumerate(zip(spec.names, ranges)):
        for v in (lo, hi):
            value = tuple(v if j == i else ranges[j][0] for j in range(len(ranges)))
            try:
                parse_probe_task(task_at(spec, value if len(value) > 1 else value[0]), spec.limits)
            except TaskValidationError as e:
                why = "; ".join(f"{x.field}: {x.description}" for x in e.violations)
                raise ToleranceError(f"--range: {name} = {v:g} makes the task invalid: {why}") from None


def _writable_dir(path: Path, option: str) -> Path:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ToleranceError(f"{option}: cannot create directory {path}: {e.strerror or e}") from None
    return path


def _probe_row(p: td.Probe) -> dict:
    return {
        "value": list(p.value) if isinstance(p.value, tuple) else p.value,
        "outcome": p.outcome,
        "status": p.status,
        "motions": p.motions,
        "seconds": p.seconds,
        "reason": p.reason,
    }


def _write_json(path: Path, data) -> str:
    with open(path, "w", encoding="utf-8") as f:
        f.write(json.dumps(data, indent=2, default=str) + "\n")
    return str(path)


def _write_sides(out: Path, frontier: td.Frontier) -> List[str]:
    """The backed sides: the task, strategy and certificate below; the task and result above."""
    written = []
    below, above = frontier.probe_at(frontier.below), frontier.probe_at(frontier.above)
    if below is not None:
        result = model.PlanResult.from_dict(below.data["result"])
        written.append(_write_json(out / "below-task.json", below.data["task"]))
        written.append(write_strategy(out / "below-strategy.json", result.strategy))
        written.append(_write_json(out / "below-certificate.json", result.certificate.to_dict()))
    if above is not None:
        written.append(_write_json(out / "above-task.json", above.data["task"]))
        written.append(_write_json(out / "above-result.json", above.data["result"]))
    return written


def run(args: argparse.Namespace, render: Callable[[], object]) -> int:
    """``finemotion tolerance``; ``render()`` gives the picture module (matplotlib, loaded when drawing)."""
    names: Tuple[str, ...] = args.vary
    if args.find is not None and names != ("friction",):
        raise ToleranceError("--find: only for --vary friction (error parameters are searched for their maximum)")
    if args.png is not None and args.png.suffix.lower() not in (".png", ".svg"):
        raise ToleranceError(f"--png: the picture's name must end in .png or .svg, got {str(args.png)!r}")
    limits = getattr(args, "limits", None) or EMBEDDED_LIMITS
    d = _read(args.task, limits)
    ranges = _ranges(args, d)
    spec = ProbeSpec(d, names, args.max_motions, args.time_limit, args.seed, limits)
    if args.cpus is not None and args.ray != "local":
        raise ToleranceError("--cpus: only with --ray local")
    if getattr(args, "server", None):
        if args.ray is not None:
            raise ToleranceError("--ray: not with --server (the service runs the probes)")
        if args.out is not None:
            _writable_dir(args.out, "--out")
        return _remote(args, spec, ranges, render)
    _check_ends(spec, ranges)
    if args.out is not None:
        _writable_dir(args.out, "--out")
    # The probes are at most --max-probes (a frontier) or the grid's points (a map).
    mapper, close = make_map(
        args.jobs, names, args.quiet, args.max_probes if len(names) == 1 else args.grid**2, args.ray, args.cpus
    )
    t0 = time.monotonic()
    try:
        if len(names) == 1:
            return _one(args, spec, ranges[0], mapper, t0, render)
        return _two(args, spec, ranges, mapper, t0, render)
    finally:
        close()


def _td_probe(p: model.ToleranceProbe, data=None) -> td.Probe:
    outcome = {model.ProbeOutcome.CERTIFIED: td.CERTIFIED, model.ProbeOutcome.INFEASIBLE: td.INFEASIBLE}
    value = p.values[0] if len(p.values) == 1 else tuple(p.values)
    status = p.status.name if p.status is not model.PlanStatus.UNSPECIFIED else "INVALID"
    return td.Probe(value, outcome.get(p.outcome, td.UNBACKED), status, p.motions, p.seconds, p.reason, data)


def _remote(args, spec: ProbeSpec, ranges, render) -> int:
    """``tolerance --server``: DesignTolerance computes the search; printed and written as in-process."""
    t0 = time.monotonic()
    names = spec.names

    def note(p: model.ToleranceProbe) -> None:
        if not args.quiet:
            print(_probe_line(_td_probe(p), names), file=sys.stderr, flush=True)

    try:
        with remote.connect(args, source=args.task) as planner:
            r = planner.design_tolerance(
                spec.task,
                list(names),
                find=args.find,
                ranges=ranges,
                precision=args.precision,
                max_motions=args.max_motions or 0,
                max_probes=args.max_probes if len(names) == 1 else 0,
                grid=args.grid if len(names) == 2 else 0,
                probe_time_limit=args.time_limit or 0.0,
                seed=args.seed,
                progress=note,
                timeout=args.timeout,
            )
    except remote.RemoteError as e:
        raise ToleranceError(e.message, e.code) from None
    if len(names) == 2:
        row = len(r.x)
        cells = [_td_probe(c) for c in r.cells]
        grid = [cells[j * row : (j + 1) * row] for j in range(len(r.y))]
        return _two(args, spec, ranges, None, t0, render, done=(list(r.x), list(r.y), grid))
    sides = {}
    for side, result in ((r.below, r.below_result), (r.above, r.above_result)):
        if side is not None and result is not None:
            sides[side.values[0]] = {"task": task_at(spec, side.values[0]), "result": result.to_dict()}
    probes = [
        _td_probe(p, sides.get(p.values[0]) if p.outcome is not model.ProbeOutcome.UNBACKED else None) for p in r.probes
    ]
    frontier = td.Frontier(
        "min" if r.find is model.ToleranceSearch.MIN else "max",
        ranges[0][0],
        ranges[0][1],
        r.below.values[0] if r.below is not None else None,
        r.above.values[0] if r.above is not None else None,
        tuple(probes),
        tuple(r.unbacked),
        r.converged,
        r.stop,
        r.monotone,
    )
    return _one(args, spec, ranges[0], None, t0, render, done=frontier)


def _one(args, spec: ProbeSpec, rng: Tuple[float, float], mapper, t0: float, render, done=None) -> int:
    name = spec.names[0]
    find = args.find or "max"
    frontier = done or td.find_frontier(
        partial(evaluate, spec),
        rng[0],
        rng[1],
        find=find,
        precision=args.precision,
        points_per_round=max(1, args.jobs),
        max_probes=args.max_probes,
        map_probes=mapper,
    )
    wall = time.monotonic() - t0
    summary = {
        "task": str(args.task),
        "vary": name,
        "find": find,
        "range": list(rng),
        "precision": args.precision,
        "max_motions": args.max_motions,
        "time_limit": args.time_limit,
        "below": frontier.below,
        "above": frontier.above,
        "width": frontier.width,
        "backed": frontier.backed,
        "converged": frontier.converged,
        "monotone": frontier.monotone,
        "stop": frontier.stop,
        "unbacked_in_bracket": list(frontier.unbacked),
        "probes": [_probe_row(p) for p in frontier.probes],
        "wall_seconds": wall,
        "files": [],
        "png": None,
    }
    if args.out is not None:
        summary["files"] = _write_sides(args.out, frontier)
    if args.png is not None:
        summary["png"] = str(render().save_frontier_png(args.png, frontier, PARAMETERS[name], title=str(args.task)))
    if args.out is not None:
        summary["files"].append(_write_json(args.out / "summary.json", summary))
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        _print_one(frontier, summary, name)
    if frontier.converged:
        return EXIT_OK
    if frontier.below is None and frontier.above is not None and frontier.monotone:
        easy = rng[0] if find == "max" else rng[1]
        if frontier.above == easy:
            return EXIT_INFEASIBLE
    return EXIT_UNBACKED


def _print_one(frontier: td.Frontier, summary: dict, name: str) -> None:
    print(f"tolerance design of {summary['task']}: {PARAMETERS[name]}, {summary['find']}imum feasible value")
    print(f"{'#':>3}  {'value':>12}  {'status':<15} {'backs':<10} {'motions':>7}  {'seconds':>8}")
    for i, p in enumerate(frontier.probes, 1):
        print(f"{i:3d}  {p.value:12.6g}  {p.status:<15} {p.outcome:<10} {p.motions or '-':>7}  {p.seconds:8.1f}")
    below = "-" if frontier.below is None else f"{frontier.below:.6g}"
    above = "-" if frontier.above is None else f"{frontier.above:.6g}"
    print(f"bracket: certified at {below}, infeasible at {above}", end="")
    if frontier.backed and frontier.below:
        print(f" (width {frontier.width:.3g} = {100 * frontier.width / abs(frontier.below):.2f} % of the value)")
    else:
        print()
    if frontier.unbacked:
        print("unbacked probes inside the bracket: " + ", ".join(f"{v:.6g}" for v in frontier.unbacked))
    verdict = "converged" if frontier.converged else "NOT converged"
    print(f"result: {verdict}: {frontier.stop}; {len(frontier.probes)} probes in {summary['wall_seconds']:.1f} s")
    for path in summary["files"]:
        print(f"written: {path}")
    if summary["png"]:
        print(f"picture: {summary['png']}")


def _two(args, spec: ProbeSpec, ranges, mapper, t0: float, render, done=None) -> int:
    if done is not None:
        xs, ys, grid = done
    else:
        xs = td.grid_values(*ranges[0], args.grid)
        ys = td.grid_values(*ranges[1], args.grid)
        grid = td.feasibility_grid(partial(evaluate, spec), xs, ys, map_probes=mapper)
    wall = time.monotonic() - t0
    summary = {
        "task": str(args.task),
        "vary": list(spec.names),
        "x": xs,
        "y": ys,
        "max_motions": args.max_motions,
        "time_limit": args.time_limit,
        "grid": [[_probe_row(p) for p in row] for row in grid],
        "wall_seconds": wall,
        "files": [],
        "png": None,
    }
    if args.png is not None:
        summary["png"] = str(
            render().save_feasibility_map_png(
                args.png, xs, ys, grid, PARAMETERS[spec.names[0]], PARAMETERS[spec.names[1]], title=str(args.task)
            )
        )
    if args.out is not None:
        summary["files"].append(_write_json(args.out / "summary.json", summary))
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        _print_two(grid, xs, ys, spec.names, summary)
    return EXIT_OK if all(p.outcome != td.UNBACKED for row in grid for p in row) else EXIT_UNBACKED


def _cell(p: td.Probe) -> str:
    if p.outcome == td.CERTIFIED:
        return str(p.motions)
    return "×" if p.outcome == td.INFEASIBLE else "?"


def _print_two(grid, xs, ys, names, summary: dict) -> None:
    print(f"feasibility map of {summary['task']}: {names[1]} (rows) × {names[0]} (columns)")
    print("cell: motions of the certified strategy, × proved infeasible, ? unbacked (timeout, not certified)")
    print(f"{'':>10} " + " ".join(f"{x:>8.4g}" for x in xs))
    for y, row in reversed(list(zip(ys, grid))):
        print(f"{y:>10.4g} " + " ".join(f"{_cell(p):>8}" for p in row))
    unbacked = sum(p.outcome == td.UNBACKED for row in grid for p in row)
    print(f"{len(xs) * len(ys)} probes in {summary['wall_seconds']:.1f} s; {unbacked} unbacked")
    for path in summary["files"]:
        print(f"written: {path}")
    if summary["png"]:
        print(f"picture: {summary['png']}")
