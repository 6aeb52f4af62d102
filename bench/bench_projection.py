"""Benchmark: free space and one strong backprojection against shapely's union.

For random staircases and combs of 8 … 1024 edges (point robot, goal in the
corner at the foot of one rising step / at the bottom of one slot), the comb
also as one polygon, and a floor carrying separate pins that overlap it
(``tests.geometries.pins``: many obstacles meeting), this times

* ``finemotion.core.geometry.build_free_space`` (median of 3 runs),
* ``finemotion.core.projection.preimage`` for the fixed command θ = −45° with the
  task's ε_v (median of 3 runs; includes building the cell complex), and
* ``shapely.unary_union`` of the same C-obstacles (median of many runs),
* the Python heap's peak during one more backprojection (``tracemalloc``;
  GEOS's own allocations are not in it), and the process's peak RSS at the end,

The staircase's and the comb's single obstacle is cut into n/2 vertical slabs
(``tests.geometries.sliced``: same F, same C-surfaces up to pieces split by
a cut through a slanted edge) so that the union does real work; the union of
one polygon alone takes microseconds whatever its size (the ``comb-1`` rows'
ratio is therefore large by construction).

prints one table with the ratio backprojection / unary_union, fits the growth
exponent (least-squares slope of log time against log edges over the sizes
≥ 64) and says whether the 1,024-edge case stays under 0.5 s.  "edges" is the
number of C-surfaces of F.  Times are wall-clock on this machine; nothing is
asserted.

Run: ``.venv/bin/python bench/bench_projection.py`` (or ``make bench``).
"""

from __future__ import annotations

import math
import os
import platform
import resource
import statistics
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import shapely  # noqa: E402
from shapely.geometry import Polygon  # noqa: E402

from finemotion.core.geometry import build_free_space  # noqa: E402
from finemotion.core.projection import preimage  # noqa: E402
from tests import geometries as geo  # noqa: E402

SIZES = (8, 16, 32, 64, 128, 256, 512, 1024)
THETA = -math.pi / 4
RUNS = 5
#: unary_union is timed this many times at least, and for at least UNION_BUDGET seconds.
UNION_MIN_RUNS = 15
UNION_BUDGET = 0.2
FIT_FROM = 64
TARGET_SECONDS = 0.5


def _median_time(fn, runs: int, best: Optional[list] = None):
    """Median wall time of ``runs`` calls and the last result; ``best`` gets the fastest run
    appended (the least disturbed by other work on a shared machine)."""
    times, out = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    if best is not None:
        best.append(min(times))
    return statistics.median(times), out


def _python_peak_mib(fn) -> float:
    """Peak of the Python heap (tracemalloc) while ``fn`` runs once, in MiB above its start.

    GEOS's own allocations are outside Python's heap and not counted; the
    cells, transitions and keys the complex holds are."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        fn()
        return (tracemalloc.get_traced_memory()[1] - base) / 2**20
    finally:
        tracemalloc.stop()


def _union_time(polys) -> float:
    times = []
    start = time.perf_counter()
    while len(times) < UNION_MIN_RUNS or time.perf_counter() - start < UNION_BUDGET:
        t0 = time.perf_counter()
        shapely.unary_union(polys)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


FAMILIES = ("staircase", "comb", "comb-1", "pins")


def _families(n: int):
    """The environments of about ``n`` edges: a staircase and a comb each cut into n/2 slabs,
    the comb as one polygon, and a floor with (n − 4) / 4 separate pins overlapping it."""
    yield "staircase", geo.sliced(geo.staircase(n, seed=n), n // 2)
    yield "comb", geo.sliced(geo.comb(max(1, round((n - 1) / 8)), seed=n), n // 2)
    yield "comb-1", geo.comb(max(1, round((n - 1) / 8)), seed=n)
    yield "pins", geo.pins(max(1, round((n - 4) / 4)))


def _slope(xs, ys) -> float:
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def main() -> None:
    cores = os.cpu_count()
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = cores
    print(
        f"machine: {platform.machine()}, {cores} cores ({usable} usable), "
        f"Python {platform.python_version()}, shapely {shapely.__version__} (GEOS {shapely.geos_version_string})"
    )
    print(
        f"command θ = {math.degrees(THETA):.0f}°, median of {RUNS} runs "
        f"(unary_union: median of >= {UNION_MIN_RUNS} runs)"
    )
    header = (
        f"{'family':<10} {'edges':>6} {'obst':>5} {'cells':>6} {'strong':>6} {'free space ms':>13} "
        f"{'backprojection ms':>17} {'unary_union ms':>14} {'ratio':>8} {'py peak MiB':>11}"
    )
    print(header)
    print("-" * len(header))
    rows = []
    t_all = time.perf_counter()
    for n in SIZES:
        for family, task in _families(n):
            t_fs, fs = _median_time(lambda: build_free_space(task), RUNS)
            goal = Polygon(task.goal)
            fastest: list = []
            t_pre, pre = _median_time(lambda: preimage(fs, goal, THETA, task.eps_v), RUNS, fastest)
            t_union = _union_time(fs.c_obstacles)
            peak = _python_peak_mib(lambda: preimage(fs, goal, THETA, task.eps_v))
            edges = len(fs.surfaces)
            cells = len(pre.complex.cells)
            rows.append((family, edges, cells, t_fs, t_pre, t_union, fastest[0], peak))
            print(
                f"{family:<10} {edges:>6} {len(task.obstacles):>5} {cells:>6} {sum(pre.strong):>6} {t_fs * 1e3:>13.2f} "
                f"{t_pre * 1e3:>17.2f} {t_union * 1e3:>14.4f} {t_pre / t_union:>8.0f} {peak:>11.1f}",
                flush=True,
            )
    print()
    for family in FAMILIES:
        for lo in (16, FIT_FROM):
            fam = [r for r in rows if r[0] == family and r[1] >= lo]
            edges = [r[1] for r in fam]
            print(
                f"{family}: growth exponent over edges >= {lo}: "
                f"backprojection {_slope(edges, [r[4] for r in fam]):.2f}, "
                f"free space {_slope(edges, [r[3] for r in fam]):.2f}, "
                f"cells {_slope(edges, [r[2] for r in fam]):.2f}"
            )
    for family in FAMILIES:
        big = max((r for r in rows if r[0] == family), key=lambda r: r[1])
        total = big[3] + big[4]
        verdict = "under" if big[4] < TARGET_SECONDS else "NOT under"
        print(
            f"{family} with {big[1]} edges: backprojection {big[4]:.3f} s, fastest run {big[6]:.3f} s "
            f"({verdict} {TARGET_SECONDS} s); with free space {total:.3f} s; {big[4] / big[5]:.0f}x unary_union; "
            f"Python heap peak {big[7]:.1f} MiB"
        )
    print(
        f"total benchmark time {time.perf_counter() - t_all:.1f} s; "
        f"process peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB"
    )


if __name__ == "__main__":
    main()
