"""What a worker process computes for each RPC (see :mod:`finemotion.service.worker`).

Each job takes a payload of plain values (the converted :class:`finemotion.core.task.Task`,
the request's parameters, the absolute ``deadline`` on the shared monotonic
clock) and a ``progress`` callable, and returns the serialized response
message.  Importing this module imports the solver and its native
libraries, which is why the fork server preloads it.
"""

from __future__ import annotations

import importlib
import inspect
import logging
import math
import threading
import time
from typing import Callable, Dict

from shapely.geometry import Polygon

from finemotion.v1 import certificate_pb2, planner_pb2
from finemotion.core import closedloop, geometry, mechanics, projection, synthesis, witness  # noqa: F401 - preload
from finemotion.core.replay import make_replay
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


def check_certificate(module, task, strategy: dict, cancel: threading.Event, time_left: float) -> dict:
    """``module.check(task, strategy)``, given a cancellation event and the
    remaining time when the checker accepts them (``cancel``, ``timeout``)."""
    check = module.check
    try:
        params = inspect.signature(check).parameters
    except (TypeError, ValueError):
        params = {}
    kwargs = {}
    if "cancel" in params:
        kwargs["cancel"] = cancel
    if "replay" in params:  # turns failed checks into replayed counterexamples, as the CLI does
        kwargs["replay"] = make_replay(task, strategy, executor_factory=Executor)
    if "timeout" in params and math.isfinite(time_left):
        default = params["timeout"].default
        limit = default if isinstance(default, (int, float)) and default > 0 else math.inf
        kwargs["timeout"] = max(0.1, min(limit, time_left))
    return check(task, strategy, **kwargs)


# ---------------------------------------------------------------------------
# Jobs

def synthesize_job(p: dict, progress: Callable) -> bytes:
    task, deadline = p["task"], p.get("deadline")
    cancel = threading.Event()  # never set: the parent kills this process instead
    space = free_space(task)
    limit = max(0.0, min(task.options.time_limit_seconds, _time_left(deadline)))

    def report(item):
        progress((str(item.phase), int(item.level), int(item.cells), int(item.directions),
                  float(item.elapsed), float(item.solver_time), str(item.message)))

    # Certification runs below, reported separately.
    result = synthesis.synthesize(task, space=space, progress=report, cancel=cancel, time_limit=limit,
                                  seed=p.get("seed", 0), certify=False)
    skip = p.get("skip_certification", False)
    if result.strategy is not None and not skip:
        witness.attach_witnesses(task, result.strategy, space)
    out = _synthesis_result(task, result, skip, p.get("checker", CHECKER_MODULE), cancel, deadline)
    return out.SerializeToString()


def _synthesis_result(task, result, skip: bool, checker_name: str, cancel, deadline) -> planner_pb2.SynthesisResult:
    out = planner_pb2.SynthesisResult(
        status=convert.synthesis_status(result.status.name), motions=int(result.motions),
        reason=result.reason, infeasible_motions=[int(m) for m in result.infeasible_motions],
        task_hash=synthesis.task_hash(task))
    for key, value in result.stats.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out.stats[key] = float(value)
    if result.strategy is None:
        return out
    out.strategy.CopyFrom(convert.strategy_message(result.strategy))
    if skip:
        out.certification_detail = "certificate check skipped on request"
        return out
    module = checker(checker_name)
    if module is None:
        out.certification_detail = f"the certificate checker is not available on this server " \
                                   f"(module {checker_name} is not installed)"
        return out
    t0 = time.monotonic()
    try:
        certificate = convert.certificate_message(
            check_certificate(module, task, result.strategy, cancel, _time_left(deadline)))
    except MemoryError:
        raise
    except Exception as e:  # the strategy stands; it is just not certified
        logging.getLogger("finemotion.service").debug("certificate check failed", exc_info=True)
        out.certification_detail = f"the certificate check failed: {type(e).__name__}: {e}"
        return out
    finally:
        out.stats["certificate_time"] = time.monotonic() - t0
    out.certificate.CopyFrom(certificate)
    out.certified = bool(out.certificate.certified)
    if not out.certified:
        out.status = convert.synthesis_status("UNCERTIFIED")
        pending = [o for o in out.certificate.obligations if o.verdict != certificate_pb2.VERDICT_PROVED]
        out.certification_detail = (f"{len(pending)} obligation(s) not proved" if pending
                                    else "the checker did not certify the strategy")
    return out


def preimage_job(p: dict, progress: Callable) -> bytes:
    task, theta = p["task"], p["direction"]
    space = free_space(task)
    start = Polygon(task.start).intersection(space.region)
    pre = projection.preimage(space, Polygon(task.goal), theta, task.eps_v,
                              stop_speed_fraction=task.options.stop_speed_fraction)
    strong, weak = pre.strong_region, pre.weak_region
    covers = bool(pre.strong_contains(start)) if not start.is_empty else False
    return planner_pb2.ComputePreimageResponse(
        direction=theta, strong=convert.areas(strong), weak=convert.areas(weak),
        strong_area=float(strong.area), weak_area=float(weak.area), start_area=float(start.area),
        covers_start=covers).SerializeToString()


def verify_job(p: dict, progress: Callable) -> bytes:
    task, strategy = p["task"], p["strategy"]
    free_space(task)
    module = checker(p.get("checker", CHECKER_MODULE))
    if module is None:
        raise RuntimeError(f"checker {p.get('checker')} disappeared")
    certificate = check_certificate(module, task, strategy, threading.Event(), _time_left(p.get("deadline")))
    return planner_pb2.VerifyStrategyResponse(
        certificate=convert.certificate_message(certificate)).SerializeToString()


def simulate_job(p: dict, progress: Callable) -> bytes:
    task, strategy = p["task"], p["strategy"]
    space = free_space(task)
    report = closedloop.simulate_strategy(task, strategy, Executor, p["runs"], seed=int(p.get("seed", 0)),
                                          space=space)
    return planner_pb2.SimulateStrategyResponse(
        runs=report.runs, successes=report.successes, success_rate=report.success_rate,
        mean_motions=report.mean_motions, mean_time=report.mean_time, wall_seconds=report.wall_time,
        failures=[planner_pb2.SimulatedFailure(start=convert.vec(f.start), reason=f.reason, history=f.history,
                                               path=[convert.vec(q) for q in f.positions])
                  for f in report.failures]).SerializeToString()


def allocate_job(p: dict, progress: Callable) -> bytes:
    """Test hook: hold ``bytes`` of memory for ``seconds`` (exercises the budget)."""
    block = bytearray(int(p["bytes"]))
    for i in range(0, len(block), 4096):
        block[i] = 1
    time.sleep(float(p.get("seconds", 0)))
    return b""


JOBS: Dict[str, Callable] = {"synthesize": synthesize_job, "preimage": preimage_job, "verify": verify_job,
                             "simulate": simulate_job, "allocate": allocate_job}
