"""The bounded worker pool that runs the solver for the service.

gRPC's own thread pool only carries requests; the solver runs in this pool
of ``workers`` threads, each of which runs one request at a time in a
killable child process (:mod:`finemotion.service.worker`).  At most ``workers + max_queued`` requests are
admitted at a time (running or waiting); one more is refused at once with
RESOURCE_EXHAUSTED, so that no request is ever silently dropped or left
waiting without bound.  Every job gets the request's cancellation event;
a job whose request was cancelled while it waited does not start.
"""

from __future__ import annotations

import threading
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Callable

import grpc

from .errors import RequestError


class WorkerPool:
    def __init__(self, workers: int, max_queued: int):
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        if max_queued < 0:
            raise ValueError(f"max_queued must not be negative, got {max_queued}")
        self.workers = workers
        self.max_queued = max_queued
        self._executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="finemotion-worker")
        self._lock = threading.Lock()
        self._admitted = 0
        self._running = 0

    @property
    def capacity(self) -> int:
        return self.workers + self.max_queued

    def load(self) -> tuple:
        """(running, waiting) jobs."""
        with self._lock:
            return self._running, self._admitted - self._running

    def submit(self, fn: Callable[[], object], cancel: threading.Event) -> Future:
        """Run ``fn()`` on a worker; raises RequestError(RESOURCE_EXHAUSTED) when full.

        The returned future's result is ``fn()``'s; if ``cancel`` is set before
        a worker picks the job up, ``fn`` is not called and the result is None.
        Cancelling the future before it starts releases its slot at once.
        """
        with self._lock:
            if self._admitted >= self.capacity:
                running, waiting = self._running, self._admitted - self._running
                limit = (
                    "max_queued_requests",
                    "server",
                    f"{running} requests running and {waiting} waiting: the server's limit of "
                    f"{self.workers} workers + max_queued_requests = {self.max_queued} is reached; "
                    "retry later",
                )
                raise RequestError(
                    grpc.StatusCode.RESOURCE_EXHAUSTED, "server busy: " + limit[2], limits=[limit], reason="SERVER_BUSY"
                )
            self._admitted += 1

        def run():
            with self._lock:
                self._running += 1
            try:
                if cancel.is_set():
                    return None
                return fn()
            finally:
                with self._lock:
                    self._running -= 1
                    self._admitted -= 1

        def forget(f: Future) -> None:
            if f.cancelled():  # never started: run() will not release its slot
                with self._lock:
                    self._admitted -= 1

        try:
            future = self._executor.submit(run)
            future.add_done_callback(forget)
            return future
        except RuntimeError:  # the pool is shut down
            with self._lock:
                self._admitted -= 1
            raise RequestError(
                grpc.StatusCode.UNAVAILABLE, "the server is shutting down", reason="SHUTTING_DOWN"
            ) from None

    def shutdown(self, wait: bool = True) -> None:
        self._executor.shutdown(wait=wait, cancel_futures=True)
