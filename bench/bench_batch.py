"""Benchmark: a part family planned as one batch, in-process and on a local Ray instance.

The family is the chamfered peg of ``examples/chamfered-peg.json`` in
``--widths`` peg widths times ``--chamfers`` chamfer sizes (default 5 × 4 = 20
variants; the hole stays 2 wide).  Every variant is planned with
certification in-process (one after another) and on a local Ray instance
with every core, and the table gives each variant's status and motions in
both, whether the two strategies are identical, and the wall times and the
speed-up measured in the same run (Ray's start-up included).  Nothing is
asserted.

Run: ``.venv/bin/python bench/bench_batch.py`` (needs the ``ray`` extra).
"""

from __future__ import annotations

import copy
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from finemotion.batch import LOCAL, plan_batch  # noqa: E402
from finemotion.taskmodel import parse_task_json  # noqa: E402

WIDTHS = (1.5, 1.6, 1.7, 1.8, 1.9)  # peg widths (the hole is 2 wide)
CHAMFERS = (0.3, 0.45, 0.6, 0.75)  # chamfer run and drop


def variant(doc: dict, width: float, chamfer: float) -> dict:
    d = copy.deepcopy(doc)
    h = width / 2
    d["name"] = f"peg-w{width:g}-c{chamfer:g}"
    d["robot"]["points"] = [{"x": -h, "y": 0}, {"x": h, "y": 0}, {"x": h, "y": 3}, {"x": -h, "y": 3}]
    pts = d["obstacles"][0]["points"]
    # The chamfer corners: (±(1 + c), 0) and (±1, −c).
    for p in pts:
        if p["y"] == 0 and abs(p["x"]) == 1.6:
            p["x"] = (1 + chamfer) * (1 if p["x"] > 0 else -1)
        if p["y"] == -0.6:
            p["y"] = -chamfer
    return d


def main() -> None:
    doc = json.loads((ROOT / "examples" / "chamfered-peg.json").read_text())
    tasks = []
    for w in WIDTHS:
        for c in CHAMFERS:
            d = variant(doc, w, c)
            tasks.append((d["name"], parse_task_json(json.dumps(d))[1]))
    print(f"# python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs; {len(tasks)} variants")
    t0 = time.perf_counter()
    here = {i.name: i for i in plan_batch(tasks)}
    t_here = time.perf_counter() - t0
    t0 = time.perf_counter()
    there = {i.name: i for i in plan_batch(tasks, ray=LOCAL)}
    t_there = time.perf_counter() - t0
    print("| variant | in-process | Ray | identical strategy |")
    print("|---|---|---|---|")
    same = 0
    for name, _ in tasks:
        a, b = here[name].result, there[name].result
        ident = (a.strategy.to_dict() if a.strategy else None) == (b.strategy.to_dict() if b.strategy else None)
        same += ident
        print(
            f"| {name} | {a.status.name} {a.motions} {'cert' if a.certified else '-'} | "
            f"{b.status.name} {b.motions} {'cert' if b.certified else '-'} | {ident} |"
        )
    print()
    print(f"identical: {same}/{len(tasks)}")
    print(f"in-process {t_here:.1f} s, Ray local {t_there:.1f} s, speed-up {t_here / t_there:.2f}x")


if __name__ == "__main__":
    main()
