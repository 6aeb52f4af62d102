"""Killable worker processes: every planning request is computed in a child.

The gRPC process validates a request, then one thread of the
:class:`~finemotion.service.pool.WorkerPool` starts a child process for it
(``multiprocessing`` *forkserver*: the fork server has imported the solver,
Z3, shapely and numpy once, so a child starts in about 10 ms) and relays
what the child sends back over a pipe: progress reports, then one result.

The child

- runs under ``RLIMIT_AS`` = the request's memory budget
  (``ServiceConfig.request_memory_bytes``), so a request that would need more
  fails there (MemoryError, or an allocation failure inside GEOS or Z3)
  instead of growing the server;
- is killed (SIGKILL) by the parent when the request ends early: client
  deadline, client cancellation, server shutdown.  Nothing inside the solver
  needs to be interruptible: the kernel takes the process and all of its
  memory back at once.

Jobs are plain picklable values (``kind``, serialized task message,
parameters); the child answers with serialized response messages, so no
solver object crosses the process boundary.
"""

from __future__ import annotations

import importlib
import multiprocessing
import multiprocessing.connection
import os
import resource
import signal
import threading
import time
import traceback
from dataclasses import dataclass
from multiprocessing import spawn
from typing import Any, Callable, Dict, List, Optional, Tuple

from finemotion.taskmodel import FieldViolation

#: The jobs a child computes (:mod:`finemotion.service.worker_jobs`).  This
#: process never imports it: it imports the solver, Z3 and the native
#: libraries, which only the children need.  The fork server imports it by
#: this name before it forks any child.
JOBS_MODULE = "finemotion.service.worker_jobs"
#: Modules the fork server imports once, before it forks any child.
PRELOAD = [JOBS_MODULE]
#: How often the parent looks at a running child (cancellation, memory).
POLL_SECONDS = 0.02

_ctx_lock = threading.Lock()
_ctx = None
#: Worker processes are named with this prefix.
NAME_PREFIX = "finemotion-"


def _install_preparation_filter() -> None:
    """Children need not re-run the parent's ``__main__``.

    multiprocessing re-imports the parent's main script in every child
    (``init_main_from_path``), which would run a script without a
    ``__main__`` guard (a benchmark, an embedding program) once per request.
    The job function lives in this module, so for this module's processes
    that step is dropped.
    """
    original = spawn.get_preparation_data
    if getattr(original, "_finemotion", False):
        return

    def get_preparation_data(name):
        data = original(name)
        if isinstance(name, str) and name.startswith(NAME_PREFIX):
            data.pop("init_main_from_path", None)
            data.pop("init_main_from_name", None)
        return data

    get_preparation_data._finemotion = True
    spawn.get_preparation_data = get_preparation_data


def context():
    """The forkserver multiprocessing context, with the solver preloaded."""
    global _ctx
    with _ctx_lock:
        if _ctx is None:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(PRELOAD)
            _install_preparation_filter()
            _ctx = ctx
        return _ctx


def warm_up(timeout: float = 60.0) -> float:
    """Start the fork server now (not on the first request); returns seconds."""
    t0 = time.monotonic()
    ctx = context()
    r, w = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child_main, args=(w, "ping", {}, 0), daemon=True, name=NAME_PREFIX + "ping")
    p.start()
    w.close()
    try:
        if r.poll(timeout):
            r.recv()
    except EOFError:
        pass
    finally:
        r.close()
    p.join(timeout)
    return time.monotonic() - t0


class InvalidTask(Exception):
    """Raised by a job: the task is well-formed but unusable (e.g. its start is
    not in free space); the child answers ``("invalid", violations)``."""

    def __init__(self, violations: List[FieldViolation]):
        super().__init__("invalid task")
        self.violations = violations


class Unavailable(Exception):
    """Raised by a job: a service it needs (a Ray cluster) cannot be reached; the child
    answers ``("unavailable", message)`` and the call is UNAVAILABLE, worth a retry."""


class WorkerFailed(Exception):
    """The child failed in a way that is not the request's answer."""

    def __init__(self, kind: str, message: str, detail: str = ""):
        super().__init__(message)
        self.kind = kind  # "memory", "crash", "internal", "invalid", "unavailable"
        self.message = message
        self.detail = detail
        self.payload: Any = None
        self.peak_rss_bytes = 0


@dataclass
class Outcome:
    """What a child did: its answer (or None if it was stopped) and figures."""

    value: Any = None
    stopped: bool = False  # killed because the request ended
    timed_out: bool = False  # killed at the server's own time bound
    peak_rss_bytes: int = 0
    start_seconds: float = 0.0
    exitcode: Optional[int] = None


def _status_bytes(pid: int) -> Dict[str, int]:
    out = {}
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(("VmHWM:", "VmRSS:", "VmSize:", "VmPeak:")):
                    name, value = line.split(":", 1)
                    out[name] = int(value.split()[0]) * 1024
    except (OSError, ValueError):
        pass
    return out


def run(
    kind: str,
    payload: dict,
    *,
    memory_bytes: int,
    cancel: threading.Event,
    deadline: Optional[float] = None,
    on_message: Optional[Callable[[Any], None]] = None,
    on_start: Optional[Callable[[int], None]] = None,
) -> Outcome:
    """Compute job ``kind`` in a child process; kill it when ``cancel`` is set.

    ``on_message`` gets every progress report; the outcome holds the final
    value (``None`` and ``stopped`` when the child was killed; also
    ``timed_out`` when it was killed at ``deadline``, a ``time.monotonic()``
    value).  Raises
    :class:`WorkerFailed` when the child ran out of its memory budget,
    crashed, or raised.
    """
    ctx = context()
    t0 = time.monotonic()
    r, w = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child_main, args=(w, kind, payload, memory_bytes), daemon=True, name=NAME_PREFIX + kind)
    proc.start()
    w.close()
    out = Outcome()
    if on_start is not None:
        on_start(proc.pid)
    result: Optional[Tuple] = None
    last: Dict[str, int] = {}
    try:
        result = _relay(proc, r, out, t0, cancel, deadline, on_message, last)
    finally:
        _reap(proc, r, out, kill=result is None and not out.stopped)
    if out.stopped:
        return out
    try:
        return _answer(out, result, last, memory_bytes, proc.exitcode)
    except WorkerFailed as e:
        e.peak_rss_bytes = out.peak_rss_bytes
        raise


def _relay(
    proc,
    r,
    out: Outcome,
    t0: float,
    cancel: threading.Event,
    deadline: Optional[float],
    on_message: Optional[Callable[[Any], None]],
    last: Dict[str, int],
) -> Optional[Tuple]:
    """Watch the child until it answers, dies, or has to be killed.

    Relays progress reports to ``on_message``, records the child's start
    time and peak memory in ``out`` (``last``: its latest memory sample), and
    kills it when ``cancel`` is set or at ``deadline`` (``out.stopped``).
    Returns the child's answer, or None when there is none.
    """
    while True:
        if cancel.is_set():
            proc.kill()
            out.stopped = True
            return None
        if deadline is not None and time.monotonic() >= deadline:
            proc.kill()
            out.stopped = out.timed_out = True
            return None
        ready = multiprocessing.connection.wait([r, proc.sentinel], timeout=POLL_SECONDS)
        sample = _status_bytes(proc.pid)
        if sample:
            last.clear()
            last.update(sample)
            out.peak_rss_bytes = max(out.peak_rss_bytes, sample.get("VmHWM", 0), sample.get("VmRSS", 0))
        if r in ready:
            try:
                msg = r.recv()
            except (EOFError, OSError):
                msg = None
            if msg is None:  # the child is gone without an answer
                proc.join(5)
                return None
            tag = msg[0]
            if tag == "started":
                out.start_seconds = time.monotonic() - t0
            elif tag == "progress":
                if on_message is not None:
                    on_message(msg[1])
            else:
                return msg
        elif proc.sentinel in ready and not r.poll():
            return None


def _reap(proc, r, out: Outcome, kill: bool) -> None:
    """Make sure the child is gone (killed first if ``kill``) and close the pipe."""
    if kill and proc.is_alive():
        proc.kill()
    proc.join(10)
    if proc.is_alive():  # should never happen after SIGKILL
        os.kill(proc.pid, signal.SIGKILL)
        proc.join(10)
    r.close()
    out.exitcode = proc.exitcode


def _answer(out: Outcome, result, last: Dict[str, int], memory_bytes: int, code) -> Outcome:
    if result is None:
        size = last.get("VmSize", 0)
        if memory_bytes and size >= 0.85 * memory_bytes:
            raise WorkerFailed(
                "memory", f"worker process died at {size / 2**20:.0f} MiB of address space (exit {code})"
            )
        how = f"signal {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit status {code}"
        raise WorkerFailed("crash", f"worker process died without an answer ({how})")
    tag = result[0]
    if tag == "result":
        out.value = result[1]
        return out
    if tag == "memory":
        raise WorkerFailed("memory", result[1])
    if tag == "unavailable":
        raise WorkerFailed("unavailable", result[1])
    if tag == "invalid":
        e = WorkerFailed("invalid", "invalid task")
        e.payload = result[1]
        raise e
    raise WorkerFailed("internal", result[1], result[2] if len(result) > 2 else "")


# ---------------------------------------------------------------------------
# The child


def _is_memory_error(e: BaseException) -> bool:
    if isinstance(e, MemoryError):
        return True
    text = f"{type(e).__name__}: {e}".lower()
    return any(s in text for s in ("bad_alloc", "out of memory", "cannot allocate memory", "memoryerror"))


def _child_main(conn, kind: str, payload: dict, memory_bytes: int) -> None:
    # The parent decides when the child stops; ^C in a terminal goes to the parent.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if memory_bytes:
        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    try:
        conn.send(("started",))
        if kind == "ping":
            conn.send(("result", None))
            return
        jobs = importlib.import_module(JOBS_MODULE).JOBS  # preloaded: already imported
        value = jobs[kind](payload, lambda item: conn.send(("progress", item)))
        conn.send(("result", value))
    except InvalidTask as e:
        conn.send(("invalid", [(v.field, v.description) for v in e.violations]))
    except Unavailable as e:
        conn.send(("unavailable", str(e)[:2000]))
    except BaseException as e:  # noqa: BLE001 - everything goes to the parent
        try:
            if _is_memory_error(e):
                conn.send(("memory", f"{type(e).__name__}: {e}"[:500]))
            else:
                conn.send(("internal", f"{type(e).__name__}: {e}"[:2000], traceback.format_exc()[-8000:]))
        except BaseException:  # noqa: BLE001 - no memory left even for that: die
            os._exit(70)
    finally:
        try:
            conn.close()
        except BaseException:  # noqa: BLE001
            pass
