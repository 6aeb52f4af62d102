"""Benchmark: synthesis with the per-direction projections on one process and on every core.

For the reference tasks and the issue's size target (the 200-edge staircase
and the 201-edge comb of ``bench_synthesis.py``, 72 directions, at most 3
motions) this plans each task with ``jobs=1`` and with ``jobs=N`` (N the
usable cores, or ``--jobs``), without certification (the check runs in one
process either way), and prints per row the projection time (all Out tables)
and the total planning time of both, their ratios measured in the same run,
and whether the two strategies are identical (they must be).  Times are
wall-clock seconds on this machine; nothing is asserted.

Run: ``.venv/bin/python bench/bench_parallel.py [--quick] [--jobs N]``
(``--quick`` skips the 200-edge rows).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.bench_synthesis import size_target  # noqa: E402
from finemotion.core import parallel  # noqa: E402
from finemotion.core.geometry import build_free_space  # noqa: E402
from finemotion.core.synthesis import synthesize  # noqa: E402
from tests import geometries as geo  # noqa: E402

REFERENCE = ("chamfered-peg", "lmt-fig10-biased-search", "lmt-fig11-two-motions", "lmt-fig17-sensing")


def cases(quick: bool):
    out = [(n, geo.load_example(n)) for n in REFERENCE]
    return out if quick else out + size_target()


def _projection(stats) -> float:
    return sum(v for k, v in stats.items() if k.endswith("projection_time"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="skip the 200-edge rows")
    ap.add_argument("--jobs", type=int, default=0, help="processes of the parallel run (default: every usable core)")
    args = ap.parse_args()
    jobs = parallel.resolve_jobs(args.jobs)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores ({parallel.usable_cores()} usable), "
        f"Python {platform.python_version()}; parallel run: {jobs} processes; fork used: {parallel.fork_available()}"
    )
    header = (
        f"{'task':<26} {'status':<15} {'L':>2} {'proj 1':>7} {'proj N':>7} {'ratio':>6} "
        f"{'plan 1':>7} {'plan N':>7} {'ratio':>6} identical"
    )
    print(header)
    print("-" * len(header))
    for label, task in cases(args.quick):
        space = build_free_space(task)
        runs = []
        for j in (1, jobs):
            t0 = time.perf_counter()
            r = synthesize(task, space=space, certify=False, jobs=j)
            runs.append((r, time.perf_counter() - t0))
        (r1, t1), (rn, tn) = runs
        p1, pn = _projection(r1.stats), _projection(rn.stats)
        same = r1.status == rn.status and (r1.strategy is None) == (rn.strategy is None)
        if same and r1.strategy is not None:
            same = r1.strategy.to_dict() == rn.strategy.to_dict()
        print(
            f"{label:<26} {r1.status.name:<15} {r1.motions or '-':>2} {p1:>7.2f} {pn:>7.2f} {pn / p1:>6.2f} "
            f"{t1:>7.2f} {tn:>7.2f} {tn / t1:>6.2f} {'yes' if same else 'NO'}",
            flush=True,
        )


if __name__ == "__main__":
    main()
