"""The Ray backend of :func:`finemotion.batch.plan_batch` (the ``ray`` extra).

Every task is one Ray task needing one CPU; a local instance (``"local"``)
is started with the CPUs asked for and a small object store (tasks and
results are kilobytes) and stopped at the end; an address joins a running
cluster, which is left running.  Results come back in order of completion.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Tuple

import ray

from finemotion import model
from finemotion.batch import LOCAL, BatchItem, RayUnavailable, plan_one
from finemotion.core.task import Task


def on_ray(jobs: List[Tuple[str, Task]], address: str, options: Dict[str, Any], num_cpus: Optional[int]):
    """Plan ``jobs`` as Ray tasks (see :func:`finemotion.batch.plan_batch`); yield each as it finishes."""
    started = not ray.is_initialized()
    if started:
        try:
            if address == LOCAL:
                ray.init(
                    num_cpus=num_cpus,
                    include_dashboard=False,
                    log_to_driver=False,
                    configure_logging=False,
                    # The object store holds only the tasks and results (kilobytes each).
                    object_store_memory=100 * 2**20,
                )
            else:
                ray.init(address=address, log_to_driver=False, configure_logging=False)
        except Exception as e:  # noqa: BLE001 - Ray raises many kinds; all mean "no cluster"
            raise RayUnavailable(f"cannot start or join Ray ({address}): {type(e).__name__}: {e}") from None
    pending: Dict[Any, str] = {}
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_plan_on_worker)
        pending.update({remote.remote(task, options): name for name, task in jobs})
        where = "ray-local" if address == LOCAL else f"ray {address}"
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                name = pending.pop(ref)
                data, seconds = ray.get(ref)
                yield BatchItem(name, model.PlanResult.from_dict(data), seconds, where)
    except BaseException:  # an interrupt, or the caller closed the generator: stop the rest
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def _plan_on_worker(task: Task, options: Dict[str, Any]) -> Tuple[dict, float]:
    return plan_one(task, **options)
