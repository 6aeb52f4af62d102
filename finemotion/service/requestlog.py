"""Structured logging: one JSON object per line on stderr.

Every request produces exactly one ``"event": "request"`` line, written
when the request is finished *and* its worker is free again, with the
method, the task hash, the gRPC status, the planner's result where there is
one, and the durations (total, waiting for a worker, computing).
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from datetime import datetime, timezone
from typing import Optional

LOGGER_NAME = "finemotion.service"


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        entry = {
            "ts": datetime.fromtimestamp(record.created, timezone.utc).isoformat(timespec="milliseconds"),
            "level": record.levelname.lower(),
        }
        fields = getattr(record, "fields", None)
        if fields:
            entry.update(fields)
        else:
            entry["message"] = record.getMessage()
        if record.exc_info:
            entry["traceback"] = self.formatException(record.exc_info)
        return json.dumps(entry, default=str, separators=(",", ":"))


def logger() -> logging.Logger:
    return logging.getLogger(LOGGER_NAME)


def configure(stream=None, level: int = logging.INFO) -> logging.Logger:
    """Send the service's log to ``stream`` (default stderr) as JSON lines."""
    log = logger()
    for h in list(log.handlers):
        if getattr(h, "_finemotion", False):
            log.removeHandler(h)
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(JsonFormatter())
    handler._finemotion = True  # type: ignore[attr-defined]
    log.addHandler(handler)
    log.setLevel(level)
    log.propagate = False
    return log


def event(name: str, level: int = logging.INFO, exc_info=None, **fields) -> None:
    logger().log(level, name, extra={"fields": {"event": name, **fields}}, exc_info=exc_info)


class RequestRecord:
    """What one request did; logged once, when every holder has released it.

    The handler holds the record for the RPC's lifetime and the worker job
    for its own, so the line is written only when both are done: a cancelled
    request is logged when its computation has actually stopped.
    """

    def __init__(self, method: str, peer: str = ""):
        self.method = method
        self.peer = peer
        self.t0 = time.monotonic()
        self.task_hash: Optional[str] = None
        self.code = "OK"
        self.result: Optional[str] = None
        self.error: Optional[str] = None
        self.worker_start: Optional[float] = None
        self.worker_end: Optional[float] = None
        self.extra: dict = {}
        self._holds = 1
        self._lock = threading.Lock()

    def hold(self) -> None:
        with self._lock:
            self._holds += 1

    def release(self) -> None:
        with self._lock:
            self._holds -= 1
            last = self._holds == 0
        if last:
            self._log()

    def set_code(self, code: str, error: Optional[str] = None) -> None:
        # The first non-OK code wins (a cancellation is not overwritten by
        # the late result of the interrupted computation).
        if self.code == "OK":
            self.code = code
            self.error = error

    def _log(self) -> None:
        now = time.monotonic()
        fields = {
            "method": self.method,
            "task_hash": self.task_hash,
            "status": self.code,
            "duration_s": round(now - self.t0, 6),
        }
        if self.result is not None:
            fields["result"] = self.result
        if self.worker_start is not None:
            fields["queue_s"] = round(self.worker_start - self.t0, 6)
            fields["worker_s"] = round((self.worker_end or now) - self.worker_start, 6)
        if self.error:
            fields["error"] = self.error
        if self.peer:
            fields["peer"] = self.peer
        fields.update(self.extra)
        level = logging.ERROR if self.code in ("INTERNAL", "UNKNOWN") else logging.INFO
        event("request", level, **fields)
