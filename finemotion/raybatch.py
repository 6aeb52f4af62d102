"""The Ray backend of batch work (the ``ray`` extra): :func:`finemotion.batch.plan_batch`
and the probes of ``finemotion tolerance`` (:func:`probe_map`).

Every task or probe is one Ray task needing one CPU; a local instance
(``"local"``) is started with the CPUs asked for and a small object store
(tasks and results are kilobytes) and stopped at the end; an address joins a
running cluster, which is left running.  An instance this process already
runs is used as it is and left running.  Results come back in order of
completion.
"""

from __future__ import annotations

import socket
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import ray

from finemotion import model
from finemotion.batch import LOCAL, BatchItem, RayUnavailable, plan_one
from finemotion.core.task import Task


#: Seconds to wait for a cluster's GCS port to accept a connection before giving up.
REACH_TIMEOUT = 5.0


def _reach(address: str, timeout: float = REACH_TIMEOUT) -> None:
    """Raise RayUnavailable unless a ``HOST:PORT`` address accepts a TCP connection within ``timeout``.

    ``ray.init`` retries an address nobody answers at for minutes; this turns
    that into a prompt error.  Other forms (``auto``, ``ray://…``) are left to Ray.

    Examples
    --------
    >>> _reach("auto")  # not HOST:PORT: Ray resolves it
    """
    host, sep, port = address.rpartition(":")
    if not sep or not host or "://" in address or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise RayUnavailable(
            f"cannot join Ray ({address}): no connection within {timeout:g} s ({e}); "
            "is the cluster running (`ray start --head`) and the address its GCS address?"
        ) from None


def _join(address: str, num_cpus: Optional[int]) -> bool:
    """Start (``"local"``) or join Ray unless this process runs it already; True when this call did."""
    if address != LOCAL:
        _reach(address)  # even when this process runs Ray: an address nobody answers at is an error
    if ray.is_initialized():
        return False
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
    return True


def on_ray(jobs: List[Tuple[str, Task]], address: str, options: Dict[str, Any], num_cpus: Optional[int]):
    """Plan ``jobs`` as Ray tasks (see :func:`finemotion.batch.plan_batch`); yield each as it finishes."""
    started = _join(address, num_cpus)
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


def probe_map(
    address: str, num_cpus: Optional[int], note: Callable[[Any], None]
) -> Tuple[Callable[[Callable[[Any], Any], Sequence[Any]], List[Any]], Callable[[], None]]:
    """``(map_probes, close)`` for :func:`finemotion.core.tolerancedesign.find_frontier` and
    ``feasibility_grid``: each value of a round is probed as a Ray task, ``note`` sees every probe
    as it finishes, and the probes come back in the order of the values (so the search is the one a
    single process makes with the same values per round).  ``close()`` stops what this call started."""
    started = _join(address, num_cpus)
    remote = ray.remote(num_cpus=1, max_retries=0)(_probe_on_worker)

    def run(probe: Callable[[Any], Any], values: Sequence[Any]) -> List[Any]:
        pending = {remote.remote(probe, v): i for i, v in enumerate(values)}
        out: Dict[int, Any] = {}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    i = pending.pop(ref)
                    out[i] = ray.get(ref)
                    note(out[i])
        except BaseException:  # an interrupt, or a probe that raised: stop the rest of the round
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        return [out[i] for i in range(len(values))]

    def close() -> None:
        if started:
            ray.shutdown()

    return run, close


def _probe_on_worker(probe: Callable[[Any], Any], value: Any) -> Any:
    return probe(value)
