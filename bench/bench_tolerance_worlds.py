"""Closed-loop runs of strategies planned within tolerances, in sampled worlds.

For every reference task this plans (with certification) the task with
``tolerances`` δ = 0.02 of the task's length unit, ε_θ = 0.01 rad (point-robot
tasks; a polygonal part's orientation error is refused) and friction ±20 %,
then executes the certified strategy ``--runs`` times (default 2000) in closed
loop: every run in its own world sampled inside the tolerances (placement
offset, friction per obstacle, tilt per C-surface; ends of each range in a
share of runs) with every observation's sensing error exactly ε_c.
Prints one table: planning status, runs, failures, runs/s.  A failure of a
certified strategy would be a soundness bug: the table says so loudly.

Run: ``.venv/bin/python bench/bench_tolerance_worlds.py [--runs N]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.bench_tolerances import tolerant  # noqa: E402
from finemotion.core.closedloop import simulate_strategy  # noqa: E402
from finemotion.core.synthesis import synthesize  # noqa: E402
from finemotion.executor import Executor  # noqa: E402
from tests.geometries import example_names, load_example  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    head = ("task", "planned", "runs", "failures", "runs/s")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    bad = 0
    for name in example_names():
        task = tolerant(load_example(name))
        r = synthesize(task)
        if not r.certified:
            print(f"| {name} | {r.status.name} ({r.reason[:60]}) | - | - | - |", flush=True)
            continue
        t0 = time.perf_counter()
        rep = simulate_strategy(task, r.strategy, Executor, args.runs, seed=args.seed, sensing="at-bound")
        dt = time.perf_counter() - t0
        fails = rep.runs - rep.successes
        bad += fails
        print(f"| {name} | certified, {r.motions} motions | {rep.runs} | {fails} | {rep.runs / dt:.0f} |", flush=True)
        for f in rep.failures[:3]:
            print(f"  FAILURE of a certified strategy: {f}", flush=True)
    print("every certified strategy succeeded in every run" if bad == 0 else f"{bad} FAILED RUNS")


if __name__ == "__main__":
    main()
