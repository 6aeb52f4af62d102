"""Benchmark: how the service bounds requests (time, memory, size, shutdown).

Starts real server processes (``python -m finemotion.service --port 0``) and measures

* worker start-up: a child process from the preloaded fork server;
* time to free a worker after a deadline: ``SynthesizeStrategy`` on a hard
  task (comb-30) with a 0.1 s deadline; from the client's DEADLINE_EXCEEDED
  to the request's log line (written once the worker process is reaped);
* heavy tasks inside every size limit (902 and 3,856 vertices: a star-shaped
  robot among star-shaped obstacles) sent to ``ComputePreimage`` with a 5 s
  deadline: when the client gets DEADLINE_EXCEEDED, when a small request
  queued behind it on the only worker is answered, the worker's peak RSS, and
  the server process's RSS before and after;
* with ``--full``: the same heavy tasks without a deadline under the default
  memory budget (how they end, how long, peak RSS of the worker);
* strategy size limits: a strategy of 60,000 tiny policy regions (6 MB) and
  one of 300 levels sent to VerifyStrategy: time to the refusal;
* SIGTERM: an idle server, and one with unfinished work and ``--grace 2``:
  time from the signal to the exit, the exit status, the ``clean`` flag.

Prints tables; nothing is asserted.  Run:
``.venv/bin/python bench/bench_service_limits.py [--full]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import grpc  # noqa: E402

from finemotion import Planner, PlannerError  # noqa: E402
from tests.service_helpers import (  # noqa: E402
    ServerProcess,
    comb_task,
    example,
    heavy_task,
    service_argv,
    total_vertices,
)

HEAVY = [("902 vertices", (128, 6, 128, 3)), ("3,856 vertices", (256, 14, 256, 8))]


def table(title, header, rows):
    print(f"\n{title}")
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    for r in [header, ["-" * w for w in widths]] + rows:
        print("  ".join(str(x).ljust(w) for x, w in zip(r, widths)))


def wait_line(proc, n_before, method, timeout=600):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        lines = proc.requests(method=method)
        if len(lines) > n_before:
            return lines[n_before], time.monotonic()
        time.sleep(0.005)
    return None, time.monotonic()


def bench_worker_start():
    from finemotion.service import worker

    worker.warm_up()
    cancel = threading.Event()
    times = []
    for _ in range(20):
        t = time.monotonic()
        worker.run("allocate", {"bytes": 0}, memory_bytes=0, cancel=cancel)
        times.append(time.monotonic() - t)
    table(
        "worker process start-up (fork server, solver preloaded), 20 runs",
        ["median ms", "max ms"],
        [[f"{1000 * statistics.median(times):.1f}", f"{1000 * max(times):.1f}"]],
    )


def bench_deadline(tmp):
    proc = ServerProcess(service_argv("--workers", "1"), tmp / "deadline.log")
    rows = []
    try:
        with Planner(proc.target, timeout=600) as p:
            hard = comb_task(30)
            frees = []
            for _ in range(5):
                n = len(proc.requests(method="SynthesizeStrategy"))
                try:
                    p.plan(hard, timeout=0.1)
                except PlannerError:
                    pass
                t = time.monotonic()
                line, when = wait_line(proc, n, "SynthesizeStrategy")
                frees.append(when - t)
            rows.append(
                [
                    "comb-30 plan, 0.1 s deadline",
                    f"{1000 * statistics.median(frees):.0f}",
                    f"{1000 * max(frees):.0f}",
                    line and line.get("worker_peak_rss_mib"),
                ]
            )
    finally:
        proc.terminate()
    table(
        "time from the client's DEADLINE_EXCEEDED to the worker freed (log line), 5 runs",
        ["request", "median ms", "max ms", "worker peak RSS MiB"],
        rows,
    )


def bench_heavy(tmp, full: bool):
    small = example("lmt-fig10-biased-search")
    rows = []
    proc = ServerProcess(service_argv("--workers", "1"), tmp / "heavy.log")
    try:
        with Planner(proc.target, timeout=3600) as p:
            p.preimage(small, -0.87)
            for name, args in HEAVY:
                task = heavy_task(*args)
                size = len(json.dumps(task))
                rss0 = proc.rss_kib()
                n = len(proc.requests(method="ComputePreimage"))
                t0 = time.monotonic()
                result = {}

                def heavy_call():
                    try:
                        p.preimage(task, -1.57, timeout=5)
                        result["code"] = "OK"
                    except PlannerError as e:
                        result["code"] = e.code.name
                    result["t"] = time.monotonic() - t0

                th = threading.Thread(target=heavy_call)
                th.start()
                time.sleep(0.5)  # the heavy request takes the only worker; the small one queues
                p.preimage(small, -0.87)
                t_small = time.monotonic() - t0
                th.join()
                line = [e for e in proc.requests(method="ComputePreimage")[n:] if e["status"] != "OK"]
                peak = line[0].get("worker_peak_rss_mib") if line else None
                rows.append(
                    [
                        name,
                        f"{total_vertices(task)}",
                        f"{size / 1000:.0f} KB",
                        result["code"],
                        f"{result['t']:.2f}",
                        f"{t_small:.2f}",
                        peak,
                        f"{rss0 / 1024:.0f}",
                        f"{proc.rss_kib() / 1024:.0f}",
                    ]
                )
    finally:
        proc.terminate()
    table(
        "heavy ComputePreimage with a 5 s deadline, one worker; a small request queued behind it",
        [
            "task",
            "vertices",
            "size",
            "status",
            "answered s",
            "small answered s",
            "worker peak RSS MiB",
            "server RSS MiB before",
            "after",
        ],
        rows,
    )
    if not full:
        return
    rows = []
    proc = ServerProcess(service_argv("--workers", "1"), tmp / "full.log")
    try:
        with Planner(proc.target, timeout=3600) as p:
            for name, args in HEAVY:
                task = heavy_task(*args)
                t0 = time.monotonic()
                try:
                    p.preimage(task, -1.57, timeout=3600)
                    code, msg = "OK", ""
                except PlannerError as e:
                    code, msg = e.code.name, e.message[:80]
                line = proc.requests(method="ComputePreimage")[-1]
                rows.append([name, code, f"{time.monotonic() - t0:.1f}", line.get("worker_peak_rss_mib"), msg])
    finally:
        proc.terminate()
    table(
        "heavy ComputePreimage without a deadline, default memory budget (4 GiB)",
        ["task", "status", "seconds", "worker peak RSS MiB", "message"],
        rows,
    )


def bench_strategy_limits(tmp):
    proc = ServerProcess(service_argv("--workers", "1"), tmp / "strategy.log")
    tri = {"exterior": {"points": [{"x": 0, "y": 0}, {"x": 0.01, "y": 0}, {"x": 0, "y": 0.01}]}}
    many = {"levels": [{"level": 1, "policy": [{"observation": [tri], "direction": -1.0}] * 60_000}]}
    deep = {"levels": [{"level": i + 1, "policy": [{"observation": [tri], "direction": -1.0}]} for i in range(300)]}
    digits = {
        "levels": [
            {
                "level": 1,
                "policy": [
                    {
                        "observation": [tri],
                        "direction": -1.0,
                        "witness": {"pieces": [{"rank": 0, "points": [{"x": "1" * 100_000 + "/3", "y": "0"}]}]},
                    }
                ],
            }
        ]
    }
    rows = []
    try:
        with Planner(proc.target, timeout=600) as p:
            task = example("lmt-fig10-biased-search")
            for name, s in (
                ("60,000 policy regions", many),
                ("300 levels", deep),
                ("a 100,000-digit rational", digits),
            ):
                t = time.monotonic()
                try:
                    p.verify(task, s)
                    code, msg = "OK", ""
                except PlannerError as e:
                    code, msg = e.code.name, e.message[:90]
                rows.append([name, code, f"{1000 * (time.monotonic() - t):.0f}", msg])
    finally:
        proc.terminate()
    table("oversized strategies sent to VerifyStrategy", ["strategy", "status", "ms to answer", "message"], rows)


def bench_sigterm(tmp):
    rows = []
    for name, argv, busy in (("idle", [], False), ("unfinished work, --grace 2", ["--grace", "2"], True)):
        proc = ServerProcess(service_argv("--workers", "1", *argv), tmp / f"sigterm-{busy}.log")
        p = Planner(proc.target, timeout=600)
        outcome = {}
        th = None
        if busy:
            started = threading.Event()

            def run():
                try:
                    p.plan(comb_task(24), progress=lambda e: started.set())
                except PlannerError as e:
                    outcome["code"] = e.code.name

            th = threading.Thread(target=run)
            th.start()
            started.wait(60)
        t = time.monotonic()
        proc.proc.send_signal(signal.SIGTERM)
        code = proc.proc.wait(120)
        elapsed = time.monotonic() - t
        if th:
            th.join(30)
        stopped = proc.log()[-1]
        rows.append(
            [
                name,
                f"{elapsed:.2f}",
                code,
                stopped.get("clean"),
                stopped.get("stopped_at_grace"),
                outcome.get("code", "-"),
            ]
        )
        p.close()
        proc.kill()
    table("SIGTERM to exit", ["server", "seconds", "exit status", "clean", "stopped at grace", "client saw"], rows)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="also run the heavy tasks without a deadline (minutes)")
    args = ap.parse_args()
    print(f"python {platform.python_version()}, {os.cpu_count()} CPUs, grpc {grpc.__version__}")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        bench_worker_start()
        bench_deadline(tmp)
        bench_heavy(tmp, args.full)
        bench_strategy_limits(tmp)
        bench_sigterm(tmp)


if __name__ == "__main__":
    main()
