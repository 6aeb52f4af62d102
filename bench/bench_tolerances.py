"""Benchmark: what planning for every world within tolerances costs.

For every reference task this plans (with certification) the nominal task
and the same task with ``tolerances`` δ = 0.02 (as a fraction of the task's
length unit, so the figure means the same at any scale), ε_θ = 0.01 rad
(point-robot tasks only: a polygonal part's orientation error is refused)
and friction ±20 %, and prints one table: status, motions, the smallest
command margin, wall time of each and the ratio tolerant / nominal measured
in the same run.  Nothing is asserted.

Run: ``.venv/bin/python bench/bench_tolerances.py``.
"""

from __future__ import annotations

import dataclasses
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from finemotion.core.frame import length_unit  # noqa: E402
from finemotion.core.synthesis import synthesize  # noqa: E402
from finemotion.core.task import Tolerances  # noqa: E402
from tests.geometries import example_names, load_example  # noqa: E402


def tolerant(task):
    unit = length_unit(task.workspace)
    obstacles = tuple(
        dataclasses.replace(o, friction_min=o.friction * 0.8, friction_max=o.friction * 1.2) for o in task.obstacles
    )
    orientation = 0.01 if task.robot is None else 0.0
    return dataclasses.replace(
        task, obstacles=obstacles, tolerances=Tolerances(geometry=0.02 * unit, orientation=orientation)
    )


def margin(result) -> str:
    if result.strategy is None:
        return "-"
    ms = [p.margin for lv in result.strategy.levels for p in lv.policy if not p.done]
    return f"{min(ms):.4f}" if ms else "-"


def run(task) -> tuple:
    t0 = time.perf_counter()
    r = synthesize(task)
    return r, time.perf_counter() - t0


def main() -> None:
    print(f"# python {platform.python_version()}, {platform.machine()}")
    head = ("task", "nominal", "tolerant", "margin nom", "margin tol", "t nom s", "t tol s", "tol/nom")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name in example_names():
        task = load_example(name)
        nom, t_nom = run(task)
        tol, t_tol = run(tolerant(task))
        cells = (
            name,
            f"{nom.status.name} {nom.motions}",
            f"{tol.status.name} {tol.motions}",
            margin(nom),
            margin(tol),
            f"{t_nom:.2f}",
            f"{t_tol:.2f}",
            f"{t_tol / t_nom:.2f}",
        )
        print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
