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
import time
from dataclasses import replace
from typing import Callable, Dict

from google.protobuf import json_format
from shapely.geometry import Polygon

from finemotion import model
from finemotion.v1 import planner_pb2
from finemotion.core import closedloop, geometry, mechanics, pipeline, projection, synthesis  # noqa: F401 - preload
from finemotion.core.termination import Termination
from finemotion.executor import Executor
from finemotion.taskmodel import validate_start_in_free_space

from . import convert
from .worker import InvalidTask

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
    report = closedloop.simulate_strategy(task, strategy, Executor, p["runs"], seed=int(p.get("seed", 0)), space=space)
    response = convert.to_message(report.to_model(), model.SimulationReport, planner_pb2.SimulateStrategyResponse)
    return response.SerializeToString()


def allocate_job(p: dict, progress: Callable) -> bytes:
    """Test hook: hold ``bytes`` of memory for ``seconds`` (exercises the budget)."""
    block = bytearray(int(p["bytes"]))
    for i in range(0, len(block), 4096):
        block[i] = 1
    time.sleep(float(p.get("seconds", 0)))
    return b""


JOBS: Dict[str, Callable] = {
    "synthesize": synthesize_job,
    "preimage": preimage_job,
    "verify": verify_job,
    "simulate": simulate_job,
    "allocate": allocate_job,
}
