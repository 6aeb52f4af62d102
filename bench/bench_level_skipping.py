"""Benchmark: what level skipping (docs/DESIGN.md §3.9) saves in closed-loop execution.

For every reference task this plans (with certification) the strategy without
and with level skipping, runs each in the closed-loop simulator (the same
starts, seeds and sensing errors: every error exactly ε_c), and prints one
table: motions and simulated execution time of the successful runs (mean,
99th percentile, maximum), the success count, the planning time of each and
the ratios skip / plain measured in the same run.  Nothing is asserted.

Run: ``.venv/bin/python bench/bench_level_skipping.py [RUNS]`` (default 1000).
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from finemotion.core.closedloop import simulate_strategy  # noqa: E402
from finemotion.core.geometry import build_free_space  # noqa: E402
from finemotion.core.synthesis import synthesize  # noqa: E402
from finemotion.executor import Executor  # noqa: E402
from tests.geometries import example_names, load_example  # noqa: E402


def plan(task, space, skipping: bool):
    t0 = time.perf_counter()
    r = synthesize(task, space=space, level_skipping=skipping)
    return r, time.perf_counter() - t0


def figures(task, space, result, runs: int):
    if result.strategy is None or not result.certified:
        return None
    rep = simulate_strategy(task, result.strategy, Executor, runs, space=space, seed=0, sensing="at-bound")
    return rep


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    print(f"# python {platform.python_version()}, {platform.machine()}; {runs} closed-loop runs per strategy")
    head = (
        "task",
        "levels",
        "skipping regions",
        "ok plain/skip",
        "motions mean plain → skip",
        "time mean s plain → skip",
        "time p99 s",
        "time max s",
        "mean time skip/plain",
        "plan s plain / skip",
    )
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name in example_names():
        task = load_example(name)
        space = build_free_space(task)
        plain, t_plain = plan(task, space, False)
        skip, t_skip = plan(task, space, True)
        a, b = figures(task, space, plain, runs), figures(task, space, skip, runs)
        if a is None or b is None:
            print(
                f"| {name} | - | - | {plain.status.name} / {skip.status.name} | | | | | | {t_plain:.1f} / {t_skip:.1f} |"
            )
            continue
        n_skip = sum(1 for lv in skip.strategy.levels for p in lv.policy if p.skip_levels)
        print(
            f"| {name} | {len(skip.strategy.levels)} | {n_skip} | {a.successes}/{b.successes} | "
            f"{a.mean_motions:.2f} → {b.mean_motions:.2f} | {a.mean_time:.2f} → {b.mean_time:.2f} | "
            f"{a.p99_time:.2f} → {b.p99_time:.2f} | {a.max_time:.2f} → {b.max_time:.2f} | "
            f"{b.mean_time / a.mean_time:.3f} | {t_plain:.1f} / {t_skip:.1f} |"
        )


if __name__ == "__main__":
    main()
