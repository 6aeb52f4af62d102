"""Independent per-direction work on several cores: forked worker processes.

The Out tables of synthesis (:func:`finemotion.core.synthesis.out_table`) are
one independent computation per commanded direction.  :func:`map_indices`
computes ``fn(0, check) … fn(n − 1, check)`` in ``jobs`` forked children, each taking every
``jobs``-th index, and returns them in order: the values are the ones the
same calls make in this process, so the result does not depend on ``jobs``.

Why fork and not a pool of spawned workers: the children inherit the free
space, the cell index and the complex's inputs as they are, with nothing to
pickle on the way in and no import time (a spawned worker needs about a
second to import shapely, numpy and Z3); only the rows come back.  Fork is
used only where it is safe and cheap (Linux); elsewhere, and for ``jobs`` ≤ 1
or too few indices to pay for the children, the calls run in this process.

Limits (stated, not hidden):

* ``fn`` runs in the child with the parent's memory at the time of the fork;
  it must not rely on threads of the parent (none of the per-direction work
  uses any), and what it returns must pickle.
* The stop condition ``check`` runs in the parent while it waits: when it
  raises, every child is killed (SIGKILL) and the exception propagates, so a
  deadline or a cancellation ends the work as promptly as in-process.
* A child that dies (killed, out of memory) is an error (RuntimeError naming
  its exit code), never a hang.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import traceback
from typing import Any, Callable, List, Optional, cast

#: The fewest indices per child that make forking worth it (a fork of a large
#: process and the return of its rows cost a few milliseconds; one
#: direction's complex takes tens of milliseconds).
MIN_PER_JOB = 4
#: How long the parent waits for a child's message before it checks the stop condition again.
POLL_SECONDS = 0.05

#: The function the children run (set just before they are forked).
_FN: Optional[Callable[[int, Callable[[], None]], Any]] = None


def _no_stop() -> None:
    """The children's stop condition: the parent stops them (it kills them)."""


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the system reports it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def fork_available() -> bool:
    """Whether :func:`map_indices` may fork (Linux, where fork is the cheap and safe start method)."""
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def resolve_jobs(jobs: int) -> int:
    """``jobs`` as a number of processes: 0 means every usable core; at least 1."""
    return usable_cores() if jobs == 0 else max(1, jobs)


def _child(indices: List[int], conn) -> None:
    """Compute ``_FN`` on ``indices`` and send each ``(index, value)``, then ``None``."""
    # Ctrl-C reaches the whole process group: the parent stops (and kills) the children.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert _FN is not None
        for j in indices:
            conn.send((j, _FN(j, _no_stop)))
        conn.send(None)
    except BaseException:  # reported to the parent, which raises it
        try:
            conn.send(("error", traceback.format_exc()))
        except Exception:
            pass
    finally:
        conn.close()


def map_indices(
    fn: Callable[[int, Callable[[], None]], Any],
    n: int,
    jobs: int,
    check: Callable[[], None] = lambda: None,
    done: Callable[[int], None] = lambda k: None,
) -> List[Any]:
    """``[fn(0, check), …, fn(n − 1, check)]``, on ``jobs`` forked processes where that pays.

    In this process ``fn`` gets ``check`` to call while it works; in a child
    it gets a stop condition that never holds, and ``check`` is called here
    while waiting for the children.  An exception ``check`` raises stops the
    work (children are killed) and propagates.  ``done(k)`` is called with the number of values
    computed so far, each time it grows.
    """
    jobs = min(jobs, n // MIN_PER_JOB)
    if jobs <= 1 or not fork_available():
        out = []
        for j in range(n):
            check()
            out.append(fn(j, check))
            done(j + 1)
        return out
    return _forked(fn, n, jobs, check, done)


def _forked(fn, n: int, jobs: int, check, done) -> List[Any]:
    global _FN
    ctx = multiprocessing.get_context("fork")
    results: List[Any] = [None] * n
    got = 0
    procs, conns = [], []
    _FN = fn
    try:
        check()
        for w in range(jobs):
            recv, send = ctx.Pipe(duplex=False)
            p = ctx.Process(target=_child, args=(list(range(w, n, jobs)), send), daemon=True)
            p.start()
            send.close()
            procs.append(p)
            conns.append(recv)
        open_conns = {c: p for c, p in zip(conns, procs)}
        while open_conns:
            check()
            for ready in multiprocessing.connection.wait(list(open_conns), timeout=POLL_SECONDS):
                c = cast(Any, ready)
                try:
                    msg = c.recv()
                except EOFError:
                    p = open_conns.pop(c)
                    p.join()
                    raise RuntimeError(f"a direction worker ended without its results (exit code {p.exitcode})")
                if msg is None:
                    open_conns.pop(c).join()
                elif isinstance(msg, tuple) and len(msg) == 2 and msg[0] == "error":
                    raise RuntimeError(f"a direction worker failed:\n{msg[1]}")
                else:
                    j, value = msg
                    results[j] = value
                    got += 1
                    done(got)
    finally:
        _FN = None
        for p in procs:
            if p.is_alive():
                p.kill()
            p.join()
        for c in conns:
            c.close()
    return results
