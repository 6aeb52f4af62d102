"""Batch planning: many tasks (a part family, tolerance variants) planned in-process or on Ray.

:func:`plan_batch` plans every task with :func:`finemotion.core.synthesis.synthesize`
and yields each result as soon as it is ready.  In-process (``ray=None``) the
tasks are planned one after another in this process; with ``ray="local"`` a
local Ray instance is started (and stopped at the end) and every task is one
Ray task, so they run on every core; with ``ray="HOST:PORT"`` (or ``"auto"``)
the batch joins a running Ray cluster, whose nodes must have finemotion (and
its version) installed.  The planner is deterministic for a given task and
seed, so a task planned on Ray gives the very strategy it gives in-process.

:func:`probe` is one probe of a tolerance design, the unit of the batch work
``finemotion tolerance`` and the service's DesignTolerance make (in a process
pool, a worker process, or a Ray task).

What crosses to a Ray worker is the task's canonical JSON and the options;
what comes back is the result's proto3 JSON, read again with the strict
model reader.  Ray is optional (the ``ray`` extra); without it only the
in-process mode is available.

Example
-------
>>> from pathlib import Path
>>> import finemotion
>>> from finemotion.batch import plan_batch
>>> from finemotion.taskio import load_task
>>> task = load_task(Path(finemotion.__file__).parent / "examples" / "lmt-fig15-history.json")[1]
>>> [(item.name, item.result.status.name, item.result.certified) for item in plan_batch([("fig15", task)])]
[('fig15', 'EXACT_SOLUTION', True)]
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Iterator, NamedTuple, Optional, Sequence, Tuple

from finemotion import model, tolerancetask
from finemotion.core import tolerancedesign as td
from finemotion.core.synthesis import synthesize
from finemotion.core.task import Task
from finemotion.core.termination import Termination
from finemotion.taskmodel import TaskValidationError

#: What ``ray=`` accepts besides an address.
LOCAL = "local"


class BatchItem(NamedTuple):
    """One planned task of a batch: its name, its result and where and how long it was planned."""

    name: str
    result: model.PlanResult
    seconds: float
    where: str


class RayUnavailable(RuntimeError):
    """Ray is not installed, or the cluster cannot be reached."""


def check_names(names: Sequence[str]) -> None:
    """Raise ValueError naming the repeated ones unless ``names`` are unique."""
    dup = sorted({n for n in names if list(names).count(n) > 1})
    if dup:
        raise ValueError(f"task names must be unique, repeated: {', '.join(dup)}")


def _with_time_limit(task: Task, time_limit: Optional[float]) -> Task:
    if time_limit is None:
        return task
    return dataclasses.replace(task, options=dataclasses.replace(task.options, time_limit_seconds=time_limit))


def plan_one(task: Task, *, certify: bool = True, edr: bool = False, seed: int = 0) -> Tuple[dict, float]:
    """Plan ``task``; the result's proto3 JSON and the seconds it took (what a Ray worker returns)."""
    t0 = time.monotonic()
    result = synthesize(task, certify=certify, edr=edr, seed=seed)
    return result.to_dict(), time.monotonic() - t0


def probe(spec: tolerancetask.ProbeSpec, value, budget: float = math.inf, late: str = "") -> td.Probe:
    """One probe of a tolerance design: the task of ``spec`` at ``value`` planned and certified
    within its time limit (``spec.time_limit``, else the task's) and ``budget`` seconds; the probe
    carries the result and the task dict.  With the budget spent no probe is made (unbacked,
    ``late`` says why).  A function of plain values (no clock, no pipe), so a Ray worker elsewhere
    computes the same probe."""
    t0 = time.monotonic()
    d = tolerancetask.task_at(spec, value)
    if budget <= 0:
        return td.Probe(value, td.UNBACKED, "ABORTED", 0, 0.0, late, {"task": d})
    try:
        task, space = tolerancetask.parse_probe_task(d, spec.limits)
    except TaskValidationError as e:
        # Validated at both ends of the range before any probe; kept honest anyway.
        return tolerancetask.invalid_probe(value, d, e, t0)
    limit_s = spec.time_limit if spec.time_limit is not None else task.options.time_limit_seconds
    # A probe asks whether a strategy exists: level skipping changes how it runs, not that.
    result = synthesize(
        task,
        space=space,
        termination=Termination.after(max(0.0, min(limit_s, budget))),
        seed=spec.seed,
        certify=True,
        level_skipping=False,
    )
    return tolerancetask.probe_of(value, d, result, t0)


def plan_batch(
    tasks: Sequence[Tuple[str, Task]],
    *,
    ray: Optional[str] = None,
    certify: bool = True,
    edr: bool = False,
    seed: int = 0,
    time_limit: Optional[float] = None,
    num_cpus: Optional[int] = None,
) -> Iterator[BatchItem]:
    """Plan every ``(name, task)``; yield a :class:`BatchItem` per task as it finishes.

    Parameters
    ----------
    tasks : sequence of (str, Task)
        Names (unique; e.g. the task files' stems) and validated tasks.
    ray : str, optional
        None: in-process, in order.  ``"local"``: a local Ray instance with
        ``num_cpus`` CPUs (default: all), in order of completion.  Any other
        string: the address of a running Ray cluster (``"auto"``, ``"HOST:PORT"``).
    certify, edr, seed :
        As for :func:`finemotion.core.synthesis.synthesize`.
    time_limit : float, optional
        Seconds per task, replacing each task's ``options.timeLimitSeconds``.

    Raises
    ------
    RayUnavailable
        When ``ray`` is given and Ray is not installed or cannot start or connect.
    ValueError
        When two tasks have the same name.
    """
    check_names([n for n, _ in tasks])
    jobs = [(name, _with_time_limit(task, time_limit)) for name, task in tasks]
    if ray is None:
        for name, task in jobs:
            data, seconds = plan_one(task, certify=certify, edr=edr, seed=seed)
            yield BatchItem(name, model.PlanResult.from_dict(data), seconds, "in-process")
        return
    try:
        from finemotion import raybatch
    except ImportError:
        raise RayUnavailable(
            "Ray is not installed: pip install 'finemotion[ray]' (or plan in-process without --ray)"
        ) from None
    yield from raybatch.on_ray(jobs, ray, dict(certify=certify, edr=edr, seed=seed), num_cpus)
