"""Benchmark: multi-motion strategy synthesis on the reference tasks and scaled variants.

Rows
----
* the six reference tasks of ``examples/`` with certification (witnesses and
  the independent checker), as the planner runs them by default;
* direction scaling: ``lmt-fig17-sensing`` and ``chamfered-peg`` with 36, 72
  and 144 grid directions;
* wider start regions: ``lmt-fig10-biased-search``, ``lmt-fig15-history``
  and ``chamfered-peg`` with their start boxes enlarged;
* more surface features: random staircases and combs
  (``tests.geometries``) of 16–65 C-surfaces, with start regions above them;
* the issue's size target: two 200-edge tasks, 72 directions, at most 3
  motions — a 200-edge staircase whose start region spans several treads above
  the goal corner (certified), and a 25-slot comb (201 edges) whose start
  region spans the neighbouring slots (all three levels solved).

Columns
-------
``edges`` C-surfaces of F; ``dirs`` the grid size asked for / candidate
directions actually examined (grid plus critical-angle representatives);
``cells`` terminal places + start pieces; ``vars/clauses`` the Z3 encoding
for each number of motions tried (L = 1, 2, …); ``geom`` the time to build
F, the cells, Out(c, θ) for every direction and the observation sets;
``solve`` the time spent in Z3; ``cert`` witnesses plus the independent
checker, run on the planned strategy as ``synthesize(certify=True)`` runs
them (``-`` when not asked for); ``total`` wall-clock of planning plus
certification; ``L`` motions of the strategy; ``status`` the planner's
answer without certification; ``certified`` the checker's verdict (an
exception there is reported, not raised).
Times are wall-clock seconds on this machine; nothing is asserted.

Run: ``.venv/bin/python bench/bench_synthesis.py [--quick]`` (``--quick``
skips the 200-edge rows), or ``make bench``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from finemotion.core.geometry import build_free_space  # noqa: E402
from finemotion.core.synthesis import synthesize  # noqa: E402
from tests import geometries as geo  # noqa: E402

REFERENCE = (
    "lmt-fig10-biased-search",
    "lmt-fig11-two-motions",
    "lmt-fig17-sensing",
    "lmt-fig15-history",
    "chamfered-peg",
    "infeasible-sticky",
)


def with_options(task, name=None, **kw):
    opts = replace(task.options, **kw)
    return replace(task, name=name or task.name, options=opts)


def with_start(task, name, xmin, ymin, xmax, ymax):
    return replace(task, name=name, start=geo.box_ring(xmin, ymin, xmax, ymax))


def cases(quick: bool):
    """(label, task, certify) for every row, in print order."""
    out = [(n, geo.load_example(n), True) for n in REFERENCE]
    for n in ("lmt-fig17-sensing", "chamfered-peg"):
        for d in (36, 72, 144):
            out.append((f"{n} @{d}", with_options(geo.load_example(n), directions=d), False))
    fig10 = geo.load_example("lmt-fig10-biased-search")
    out.append(("fig10 start x2.25 area", with_start(fig10, "fig10-wide", -8.0, 0.0, -2.0, 2.25), False))
    fig15 = geo.load_example("lmt-fig15-history")
    out.append(("fig15 start 1.0..3.0", with_start(fig15, "fig15-wide", 1.0, 0.0, 3.0, 0.05), False))
    peg = geo.load_example("chamfered-peg")
    out.append(("chamfered start 2.0 wide", with_start(peg, "peg-wide", -1.0, 0.5, 1.0, 1.5), False))
    for n in (16, 64):
        st = geo.staircase(n, 0)
        gx = st.goal[1][0]
        out.append(
            (
                f"staircase-{n} wide start",
                with_options(
                    with_start(st, f"stair{n}-wide", gx - 3.0, 5.5, gx - 0.5, 6.5), max_motions=3, directions=72
                ),
                False,
            )
        )
    for k in (2, 4, 8):
        cb = geo.comb(k, 0)
        x0 = cb.start[0][0]
        out.append(
            (
                f"comb-{k} start 2.0 wide",
                with_options(
                    with_start(cb, f"comb{k}-wide", x0 - 1.0, 0.5, x0 + 1.0, 1.5), max_motions=3, directions=72
                ),
                False,
            )
        )
    if not quick:
        (stair, stair_task), (comb, comb_task) = size_target()
        out += [(stair, stair_task, True), (comb, comb_task, False)]
    return out


def size_target():
    """(label, task) of the issue's size target: a 200-edge staircase whose start spans several
    treads above the goal corner, and a 25-slot comb (201 edges) whose start spans the
    neighbouring slots; 72 directions, at most 3 motions."""
    st = geo.staircase(200, 0)
    gx = st.goal[1][0]
    cb = geo.comb(25, 0)
    x0 = cb.start[0][0]
    limits = dict(max_motions=3, directions=72, time_limit_seconds=600)
    return [
        (
            "staircase-200 wide start",
            with_options(with_start(st, "stair200-wide", gx - 3.0, 5.5, gx - 0.5, 6.5), **limits),
        ),
        ("comb-25 start 4.0 wide", with_options(with_start(cb, "comb25-wide", x0 - 2.0, 0.5, x0 + 2.0, 1.5), **limits)),
    ]


COLUMNS = [
    ("task", 26, "<"),
    ("edges", 5, ">"),
    ("dirs", 7, ">"),
    ("cells", 8, ">"),
    ("vars/clauses by L", 30, "<"),
    ("geom", 6, ">"),
    ("solve", 6, ">"),
    ("cert", 6, ">"),
    ("total", 6, ">"),
    ("L", 2, ">"),
    ("status", 14, "<"),
    ("certified", 9, "<"),
]


def fmt_row(values):
    return "  ".join(f"{str(v):{align}{w}}" for v, (_, w, align) in zip(values, COLUMNS))


def certify_strategy(task, strategy, space):
    """Witnesses plus the independent checker, as ``synthesize(certify=True)`` runs them
    (:func:`finemotion.core.pipeline.certify_strategy`).

    Returns (seconds, verdict) with verdict "yes", "no" or "ERROR: …".
    """
    from finemotion.core import pipeline

    t0 = time.monotonic()
    try:
        done = pipeline.certify_strategy(
            task, strategy, space=space, complete_evidence=True, timeout=task.options.time_limit_seconds
        )
        verdict = "yes" if done.certified else "no"
    except Exception as err:  # a crash is a finding, not the end of the benchmark
        verdict = f"ERROR: {type(err).__name__}: {err}"
    return time.monotonic() - t0, verdict


def row(label, task, certify):
    space = build_free_space(task)
    t0 = time.monotonic()
    try:
        res = synthesize(task, space=space, certify=False)
    except Exception as err:
        return [
            label,
            len(space.surfaces),
            task.options.directions,
            "-",
            "-",
            "-",
            "-",
            "-",
            f"{time.monotonic() - t0:.2f}",
            "-",
            "ERROR",
            f"{type(err).__name__}: {err}",
        ], None
    s = res.stats
    levels = sorted(int(k[len("variables_L") :]) for k in s if k.startswith("variables_L"))
    enc = " ".join(f"{int(s[f'variables_L{L}'])}/{int(s[f'clauses_L{L}'])}" for L in levels) or "-"
    cert, verdict = "-", "-"
    if certify and res.strategy is not None:
        seconds, verdict = certify_strategy(task, res.strategy, space)
        cert = f"{seconds:.2f}"
    total = time.monotonic() - t0
    cells = f"{int(s.get('terminal_cells', 0))}+{int(s.get('start_pieces', 0))}"
    dirs = f"{task.options.directions}/{int(s.get('directions', 0))}"
    return [
        label,
        len(space.surfaces),
        dirs,
        cells,
        enc,
        f"{s.get('geometry_time', float('nan')):.2f}",
        f"{s.get('solver_time', 0.0):.2f}",
        cert,
        f"{total:.2f}",
        res.motions or "-",
        res.status.name,
        verdict,
    ], res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="skip the 200-edge rows")
    args = ap.parse_args(argv)
    print(
        f"# finemotion synthesis benchmark — {platform.python_implementation()} "
        f"{platform.python_version()}, {os.cpu_count()} CPUs, {platform.machine()}"
    )
    print("# times in seconds; geom includes the forward projections; cert = witnesses + checker")
    print(fmt_row([c for c, _, _ in COLUMNS]))
    print(fmt_row(["-" * w for _, w, _ in COLUMNS]))
    t_all = time.monotonic()
    ref_plan = []
    ref_total = []  # planning plus witnesses and checker
    for label, task, certify in cases(args.quick):
        values, res = row(label, task, certify)
        print(fmt_row(values), flush=True)
        if res is not None and label in REFERENCE:
            ref_plan.append((label, res.stats.get("total_time", 0.0)))
            ref_total.append((label, float(values[8])))
        if res is not None and res.reason and res.status.name not in ("EXACT_SOLUTION", "INFEASIBLE"):
            print(f"    {res.reason[:160]}")
    print()
    worst = max(ref_plan, key=lambda x: x[1])
    print(
        f"# reference tasks, planning without certification: slowest {worst[0]} {worst[1]:.2f} s "
        f"(target < 2 s: {'met' if worst[1] < 2.0 else 'missed'})"
    )
    worst = max(ref_total, key=lambda x: x[1])
    print(
        f"# reference tasks, planning plus certification: slowest {worst[0]} {worst[1]:.2f} s "
        f"({'under' if worst[1] < 2.0 else 'over'} 2 s)"
    )
    print(f"# whole benchmark: {time.monotonic() - t_all:.1f} s")


if __name__ == "__main__":
    main()
