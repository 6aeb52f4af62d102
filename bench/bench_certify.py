"""Benchmark: the cost of certifying a strategy against the cost of planning it.

For every reference task (``examples/*.json`` except the infeasible one) this
times, once each,

* ``finemotion.core.synthesis.synthesize(task, certify=False)`` — planning alone,
* ``finemotion.core.witness.attach_witnesses`` — the untrusted witness builder,
* ``finemotion.core.certify.check`` — the independent checker,

and prints one table with the number of obligations (and how many were
proved), the number of witness pieces, and the ratios check / synthesis and
(witness + check) / synthesis.  The issue's target is that checking costs
less than synthesis (ratio < 1).  Times are wall-clock on this machine;
nothing is asserted.

Run: ``.venv/bin/python bench/bench_certify.py`` (or ``make bench``).
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from finemotion.core.certify import Verdict, check  # noqa: E402
from finemotion.core.geometry import build_free_space  # noqa: E402
from finemotion.core.synthesis import synthesize  # noqa: E402
from finemotion.core.witness import attach_witnesses  # noqa: E402
from tests.geometries import example_names, load_example  # noqa: E402

SKIP = {"infeasible-sticky"}


def bench_one(name: str) -> dict:
    task = load_example(name)
    space = build_free_space(task)
    t0 = time.perf_counter()
    result = synthesize(task, space=space, certify=False)
    t_syn = time.perf_counter() - t0
    strategy = result.strategy
    if strategy is None:
        return {"name": name, "status": result.status.name}
    t0 = time.perf_counter()
    strategy, failed = attach_witnesses(task, strategy, space)
    t_wit = time.perf_counter() - t0
    t0 = time.perf_counter()
    cert = check(task, strategy)
    t_chk = time.perf_counter() - t0
    obligations = cert.obligations
    pieces = sum(len(p.witness.pieces) for lv in strategy.levels for p in lv.policy if p.witness is not None)
    return {
        "name": name,
        "status": result.status.name,
        "motions": result.motions,
        "synthesis": t_syn,
        "witness": t_wit,
        "check": t_chk,
        "obligations": len(obligations),
        "proved": sum(o.verdict is Verdict.PROVED for o in obligations),
        "pieces": pieces,
        "witness_failures": failed,
        "certified": cert.certified,
    }


def main() -> None:
    print(f"bench_certify: python {platform.python_version()} on {platform.machine()}")
    rows = [bench_one(n) for n in example_names() if n not in SKIP]
    head = (
        f"{'task':26s} {'L':>2s} {'synth s':>8s} {'witness s':>9s} {'check s':>8s} "
        f"{'check/synth':>11s} {'(w+c)/synth':>11s} {'oblig.':>6s} {'proved':>6s} {'pieces':>7s} {'cert':>5s}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        if "synthesis" not in r:
            print(f"{r['name']:26s} {r['status']}")
            continue
        print(
            f"{r['name']:26s} {r['motions']:>2d} {r['synthesis']:8.2f} {r['witness']:9.2f} {r['check']:8.2f} "
            f"{r['check'] / r['synthesis']:11.2f} {(r['witness'] + r['check']) / r['synthesis']:11.2f} "
            f"{r['obligations']:>6d} {r['proved']:>6d} {r['pieces']:>7d} {str(r['certified']):>5s}"
        )
    done = [r for r in rows if "synthesis" in r]
    if done:
        syn = sum(r["synthesis"] for r in done)
        chk = sum(r["check"] for r in done)
        wit = sum(r["witness"] for r in done)
        print(f"{'total':26s} {'':>2s} {syn:8.2f} {wit:9.2f} {chk:8.2f} {chk / syn:11.2f} {(wit + chk) / syn:11.2f}")
        over = [r["name"] for r in done if r["check"] >= r["synthesis"]]
        print("target check < synthesis: " + ("met on every task" if not over else f"missed on {', '.join(over)}"))


if __name__ == "__main__":
    main()
