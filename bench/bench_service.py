"""Benchmark: the gRPC service against the same work done in-process.

Starts a real server process (``python -m finemotion.service --port 0 --workers 16``)
and, for ComputePreimage (lmt-fig10, θ = −50°) and SynthesizeStrategy
(lmt-fig10, the whole stream), runs 1, 4 and 16 concurrent clients (one
thread and one channel each) issuing requests back to back.  The in-process
baseline runs the same solver work in the same number of threads of this
process:

* preimage: convert the task, build free space, check the start, compute
  the pre-image and its areas;
* synthesis: convert the task and ``synthesize`` it.

The certificate check is skipped on both sides (``skip_certification``) so
that both do the same work whether or not the checker is installed.

Prints one table: requests/s, p50 and p99 latency for each (method, clients)
over gRPC and in-process, and the gRPC overhead as the ratio of the p50
latencies (gRPC / in-process; 1.00 means no overhead).  The target is an
overhead under 10% for SynthesizeStrategy.  Nothing is asserted.

Run: ``.venv/bin/python bench/bench_service.py [--quick]`` (or ``make bench``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from google.protobuf import json_format  # noqa: E402
from shapely.geometry import Polygon  # noqa: E402

from finemotion import Planner  # noqa: E402
from finemotion.v1 import task_pb2  # noqa: E402
from finemotion.core.geometry import build_free_space  # noqa: E402
from finemotion.core.projection import preimage  # noqa: E402
from finemotion.core.synthesis import synthesize  # noqa: E402
from finemotion.taskmodel import task_from_proto, validate_start_in_free_space  # noqa: E402

CLIENTS = (1, 4, 16)
THETA = math.radians(-50)
TASK = ROOT / "examples" / "lmt-fig10-biased-search.json"
TARGET_OVERHEAD = 0.10


def start_server(workers: int):
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "finemotion.service",
            "--port",
            "0",
            "--workers",
            str(workers),
            "--log-level",
            "warning",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    line = proc.stdout.readline()
    m = re.search(r":(\d+)\s*$", line)
    if not m:
        proc.kill()
        raise SystemExit(f"server did not start: {line!r}")
    return proc, f"127.0.0.1:{m.group(1)}"


def in_process_preimage(msg):
    task = task_from_proto(msg)
    space = build_free_space(task)
    assert not validate_start_in_free_space(task, space.region)
    start = Polygon(task.start).intersection(space.region)
    pre = preimage(space, Polygon(task.goal), THETA, task.eps_v, stop_speed_fraction=task.options.stop_speed_fraction)
    return pre.strong_region.area, pre.weak_region.area, pre.strong_contains(start)


def in_process_synthesis(msg):
    return synthesize(task_from_proto(msg), certify=False).status


def run_clients(n_clients: int, per_client: int, make_call):
    """``make_call()`` gives each client its call; returns (latencies, wall seconds)."""
    calls = [make_call() for _ in range(n_clients)]
    latencies = []
    lock = threading.Lock()
    barrier = threading.Barrier(n_clients + 1)

    def client(call):
        mine = []
        barrier.wait()
        for _ in range(per_client):
            t0 = time.perf_counter()
            call()
            mine.append(time.perf_counter() - t0)
        with lock:
            latencies.extend(mine)

    threads = [threading.Thread(target=client, args=(c,)) for c in calls]
    for t in threads:
        t.start()
    barrier.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    return latencies, time.perf_counter() - t0


def percentile(values, q: float) -> float:
    s = sorted(values)
    if not s:
        return float("nan")
    k = (len(s) - 1) * q
    lo, hi = math.floor(k), math.ceil(k)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer requests (a rough table in about a minute)")
    args = ap.parse_args(argv)
    task_json = json.loads(TASK.read_text())
    msg = json_format.ParseDict(task_json, task_pb2.Task())
    # Requests per client for each concurrency level.
    budget = {"ComputePreimage": {1: 200, 4: 100, 16: 40}, "SynthesizeStrategy": {1: 5, 4: 2, 16: 1}}
    if args.quick:
        budget = {"ComputePreimage": {1: 60, 4: 30, 16: 10}, "SynthesizeStrategy": {1: 2, 4: 1, 16: 1}}

    proc, target = start_server(max(CLIENTS))
    rows = []
    try:
        planners = []

        def remote(method):
            def make():
                p = Planner(target, timeout=600)
                p.wait_until_ready(10)
                planners.append(p)
                if method == "ComputePreimage":
                    return lambda: p.preimage(msg, THETA)
                return lambda: p.plan(msg, skip_certification=True)

            return make

        def local(method):
            fn = in_process_preimage if method == "ComputePreimage" else in_process_synthesis
            return lambda: lambda: fn(msg)

        # Warm both sides up (imports, caches, connections).
        remote("ComputePreimage")()()
        remote("SynthesizeStrategy")()()
        local("ComputePreimage")()()
        local("SynthesizeStrategy")()()
        for method in ("ComputePreimage", "SynthesizeStrategy"):
            for n in CLIENTS:
                per = budget[method][n]
                g_lat, g_wall = run_clients(n, per, remote(method))
                l_lat, l_wall = run_clients(n, per, local(method))
                rows.append(
                    (
                        method,
                        n,
                        len(g_lat),
                        len(g_lat) / g_wall,
                        percentile(g_lat, 0.5),
                        percentile(g_lat, 0.99),
                        len(l_lat) / l_wall,
                        percentile(l_lat, 0.5),
                        percentile(l_lat, 0.99),
                    )
                )
                print(f"  {method} × {n}: done", file=sys.stderr, flush=True)
        for p in planners:
            p.close()
    finally:
        proc.terminate()
        proc.wait(30)

    print(
        f"finemotion service benchmark — {platform.python_implementation()} {platform.python_version()}, "
        f"{os.cpu_count()} CPUs, task {TASK.stem}, server workers {max(CLIENTS)}"
    )
    head = (
        f"{'method':<19} {'clients':>7} {'requests':>8}  {'gRPC req/s':>10} {'p50 ms':>9} {'p99 ms':>9}  "
        f"{'local req/s':>11} {'p50 ms':>9} {'p99 ms':>9}  {'p50 ratio':>9}"
    )
    print(head)
    print("-" * len(head))
    for method, n, count, g_rps, g50, g99, l_rps, l50, l99 in rows:
        print(
            f"{method:<19} {n:>7} {count:>8}  {g_rps:>10.2f} {g50 * 1e3:>9.1f} {g99 * 1e3:>9.1f}  "
            f"{l_rps:>11.2f} {l50 * 1e3:>9.1f} {l99 * 1e3:>9.1f}  {g50 / l50:>9.2f}"
        )
    synth = [r for r in rows if r[0] == "SynthesizeStrategy" and r[1] == 1][0]
    pre = [r for r in rows if r[0] == "ComputePreimage" and r[1] == 1][0]
    overhead = synth[4] / synth[7] - 1
    print(
        f"gRPC overhead, 1 client (p50 gRPC / in-process − 1): SynthesizeStrategy {overhead:+.1%} "
        f"(target < {TARGET_OVERHEAD:.0%}: {'met' if overhead < TARGET_OVERHEAD else 'NOT met'}), "
        f"ComputePreimage {pre[4] / pre[7] - 1:+.1%} (+{(pre[4] - pre[7]) * 1e3:.1f} ms per call)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
