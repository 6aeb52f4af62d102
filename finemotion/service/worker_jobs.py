"""What a worker process computes for each RPC (see :mod:`finemotion.service.worker`).

Each job takes a payload of plain values (the converted :class:`finemotion.core.task.Task`,
the request's parameters, the absolute ``deadline`` on the shared monotonic
clock) and a ``progress`` callable, and returns the serialized response
message.  Importing this module imports the solver and its native
libraries, which is why the fork server preloads it.
"""

from __future__ import annotations

import importlib
import math
import os
import time
from dataclasses import replace
from functools import partial
from typing import Callable, Dict

from google.protobuf import json_format
from shapely.geometry import Polygon

from finemotion import batch, engines, model, tolerancetask
from finemotion.v1 import planner_pb2
from finemotion.core import closedloop, geometry, mechanics, pipeline, projection, synthesis  # noqa: F401 - preload
from finemotion.core import tolerancedesign as td
from finemotion.core.termination import Termination
from finemotion.executor import Executor
from finemotion.taskmodel import FieldViolation, validate_start_in_free_space

from . import convert
from .worker import InvalidTask, Unavailable

CHECKER_MODULE = "finemotion.core.certify"

try:  # preload the checker too when it is there
    importlib.import_module(CHECKER_MODULE)
except ImportError:  # pragma: no cover - a build without the checker
    pass


def _time_left(deadline) -> float:
    return math.inf if deadline is None else deadline - time.monotonic()


def free_space(task):
    space = geometry.build_free_space(task)
    violations = validate_start_in_free_space(task, space.region)
    if violations:
        raise InvalidTask(violations)
    return space


def checker(name: str):
    """The checker module ``name``, or None when it is not installed."""
    try:
        module = importlib.import_module(name)
    except ModuleNotFoundError as e:
        if e.name in (name, name.split(".")[0]):
            return None
        raise
    return module if callable(getattr(module, "check", None)) else None


# ---------------------------------------------------------------------------
# Jobs


def _termination(deadline, limit: float = math.inf) -> Termination:
    """The job's termination condition: ``limit`` seconds, or less to the request's
    ``deadline``.  Nothing cancels it here: when the request ends early the
    parent kills this process."""
    return Termination.after(max(0.0, min(limit, _time_left(deadline))))


def synthesize_job(p: dict, progress: Callable) -> bytes:
    task, deadline = p["task"], p.get("deadline")
    space = free_space(task)

    def report(item):
        progress(
            (
                str(item.phase),
                int(item.level),
                int(item.cells),
                int(item.directions),
                float(item.elapsed),
                float(item.solver_time),
                str(item.message),
                int(item.done),
                int(item.total),
            )
        )

    skip = p.get("skip_certification", False)
    checker_name = p.get("checker", CHECKER_MODULE)
    available = skip or checker(checker_name) is not None
    result = synthesis.synthesize(
        task,
        space=space,
        progress=report,
        seed=p.get("seed", 0),
        termination=_termination(deadline, task.options.time_limit_seconds),
        certify=not skip and available,
        edr=bool(p.get("edr", False)),
    )
    if not available and result.strategy is not None:
        result = replace(
            result,
            certification_detail=f"the certificate checker is not available on this "
            f"server (module {checker_name} is not installed)",
        )
    return json_format.ParseDict(result.to_dict(), planner_pb2.SynthesisResult()).SerializeToString()


def preimage_job(p: dict, progress: Callable) -> bytes:
    task, theta = p["task"], p["direction"]
    space = free_space(task)
    start = Polygon(task.start).intersection(space.region)
    pre = projection.preimage(
        space, Polygon(task.goal), theta, task.eps_v, stop_speed_fraction=task.options.stop_speed_fraction
    )
    strong, weak = pre.strong_region, pre.weak_region
    covers = bool(pre.strong_contains(start)) if not start.is_empty else False
    return planner_pb2.ComputePreimageResponse(
        direction=theta,
        strong=convert.areas(strong),
        weak=convert.areas(weak),
        strong_area=float(strong.area),
        weak_area=float(weak.area),
        start_area=float(start.area),
        covers_start=covers,
    ).SerializeToString()


def verify_job(p: dict, progress: Callable) -> bytes:
    task, strategy = p["task"], p["strategy"]
    space = free_space(task)
    if checker(p.get("checker", CHECKER_MODULE)) is None:
        raise RuntimeError(f"checker {p.get('checker')} disappeared")
    done = pipeline.certify_strategy(task, strategy, space=space, termination=_termination(p.get("deadline")))
    return planner_pb2.VerifyStrategyResponse(
        certificate=convert.certificate_message(done.certificate.to_dict())
    ).SerializeToString()


def simulate_job(p: dict, progress: Callable) -> bytes:
    task, strategy = p["task"], p["strategy"]
    space = free_space(task)
    engine = engines.factory(p.get("engine", engines.DEFAULT_ENGINE))
    try:
        report = closedloop.simulate_strategy(
            task, strategy, Executor, p["runs"], seed=int(p.get("seed", 0)), space=space, engine=engine
        )
    except engines.EngineModelError as e:  # the task, not the server: named (the task's obstacle, in its units)
        raise InvalidTask([FieldViolation(e.field, f"{p.get('engine')}: {e.reason}")]) from None
    response = convert.to_message(report.to_model(), model.SimulationReport, planner_pb2.SimulateStrategyResponse)
    return response.SerializeToString()


def allocate_job(p: dict, progress: Callable) -> bytes:
    """Test hook: hold ``bytes`` of memory for ``seconds`` (exercises the budget)."""
    block = bytearray(int(p["bytes"]))
    for i in range(0, len(block), 4096):
        block[i] = 1
    time.sleep(float(p.get("seconds", 0)))
    return b""


#: Seconds before the request's deadline at which a tolerance design stops
#: probing and answers with what it found: the worker is killed at the
#: deadline, and the result must still reach the client.
TOLERANCE_RESERVE_SECONDS = 1.0

_OUTCOMES = {
    td.CERTIFIED: model.ProbeOutcome.CERTIFIED,
    td.INFEASIBLE: model.ProbeOutcome.INFEASIBLE,
    td.UNBACKED: model.ProbeOutcome.UNBACKED,
}


def probe_model(p: td.Probe) -> model.ToleranceProbe:
    """The API's form of a probe (an invalid task at the value has status UNSPECIFIED)."""
    values = p.value if isinstance(p.value, tuple) else (p.value,)
    status = model.PlanStatus.__members__.get(p.status, model.PlanStatus.UNSPECIFIED)
    return model.ToleranceProbe(
        values=tuple(float(v) for v in values),
        status=status,
        outcome=_OUTCOMES[p.outcome],
        motions=int(p.motions),
        seconds=float(p.seconds),
        reason=p.reason,
    )


def _probe_message(p: td.Probe) -> planner_pb2.ToleranceProbe:
    return json_format.ParseDict(probe_model(p).to_dict(), planner_pb2.ToleranceProbe())


def tolerance_job(p: dict, progress: Callable) -> bytes:
    """A tolerance design (:mod:`finemotion.core.tolerancedesign`), one probe after another.

    Every probe plans and certifies the task at one value exactly as
    ``finemotion tolerance`` does (:mod:`finemotion.tolerancetask`), within
    the probe's time limit and the request's deadline less
    :data:`TOLERANCE_RESERVE_SECONDS`; each finished probe is reported as a
    serialized ``ToleranceProbe``.  Once that time is spent no new probe
    starts and the result says so (its ``stop``); a probe whose planning
    cannot be interrupted in time loses the request to the deadline.

    With ``p["ray"]`` (a cluster's address, ``ServiceConfig.ray``) the probes are Ray tasks
    (:func:`finemotion.raybatch.probe_map`): a frontier still one per round (the same search), a
    grid all its points at once; each gets the time left to the deadline when its round starts.
    """
    t0 = time.monotonic()
    names = tuple(p["names"])
    spec = tolerancetask.ProbeSpec(
        p["task"], names, p.get("max_motions"), p.get("probe_time_limit"), p.get("seed", 0), p["limits"]
    )
    deadline = p.get("deadline")
    end = None if deadline is None else deadline - TOLERANCE_RESERVE_SECONDS
    late = f"the request's deadline is {TOLERANCE_RESERVE_SECONDS:g} s away: no further probe started"

    def report(found: td.Probe) -> None:
        progress(_probe_message(found).SerializeToString())

    def probe(value) -> td.Probe:
        found = batch.probe(spec, value, _time_left(end), late)
        report(found)
        return found

    map_probes, close = None, lambda: None
    if p.get("ray"):
        # Before Ray is imported: it reads its mode (RAY_AUTH_MODE) when it loads.
        os.environ.update(p.get("ray_env", {}))
        from finemotion import raybatch

        try:
            on_ray, close = raybatch.probe_map(p["ray"], None, report)
        except batch.RayUnavailable as e:
            raise Unavailable(f"the server's Ray cluster (--ray {p['ray']}): {e}") from None

        def map_probes(_, values):
            return on_ray(partial(batch.probe, spec, budget=_time_left(end), late=late), values)

    try:
        return _tolerance_result(p, names, t0, late, end, probe, map_probes)
    finally:
        close()


def _tolerance_result(p: dict, names, t0: float, late: str, end, probe, map_probes) -> bytes:
    """The search of :func:`tolerance_job` (a frontier or a grid) and its serialized result."""
    ranges = [tuple(r) for r in p["ranges"]]
    out = planner_pb2.ToleranceDesignResult(
        vary=[model.ToleranceParameter.of_task_name(n).number for n in names],
        ranges=[planner_pb2.ToleranceRange(lo=lo, hi=hi) for lo, hi in ranges],
    )
    if len(names) == 1:
        find = p.get("find", "max")
        stop_at = Termination.after(max(0.0, _time_left(end)))
        frontier = td.find_frontier(
            probe,
            ranges[0][0],
            ranges[0][1],
            find=find,
            precision=p["precision"],
            points_per_round=1,
            max_probes=p["max_probes"],
            termination=stop_at,
            map_probes=map_probes,
        )
        out.find = (model.ToleranceSearch.MAX if find == "max" else model.ToleranceSearch.MIN).number
        out.backed, out.converged, out.monotone = frontier.backed, frontier.converged, frontier.monotone
        out.stop = late if (stop_at.should_stop() and frontier.stop == stop_at.reason()) else frontier.stop
        out.unbacked.extend(frontier.unbacked)
        out.probes.extend(_probe_message(x) for x in frontier.probes)
        for side, result_field in (("below", "below_result"), ("above", "above_result")):
            found = frontier.probe_at(getattr(frontier, side))
            if found is not None:
                getattr(out, side).CopyFrom(_probe_message(found))
                json_format.ParseDict(found.data["result"], getattr(out, result_field))
    else:
        xs = td.grid_values(*ranges[0], p["grid"])
        ys = td.grid_values(*ranges[1], p["grid"])
        grid = td.feasibility_grid(probe, xs, ys, map_probes=map_probes)
        out.x.extend(xs)
        out.y.extend(ys)
        out.cells.extend(_probe_message(x) for row in grid for x in row)
        unbacked = sum(x.outcome == td.UNBACKED for row in grid for x in row)
        out.stop = f"{len(xs) * len(ys)} grid points probed, {unbacked} unbacked"
    out.wall_seconds = time.monotonic() - t0
    return out.SerializeToString()


JOBS: Dict[str, Callable] = {
    "tolerance": tolerance_job,
    "synthesize": synthesize_job,
    "preimage": preimage_job,
    "verify": verify_job,
    "simulate": simulate_job,
    "allocate": allocate_job,
}
