"""Regenerate the planner strategies of the adversarial corpus (tests/corpus/).

    .venv/bin/python -m tests.corpus.regenerate

Plans every corpus task with the planner (``finemotion.core.synthesis.synthesize``),
and writes ``<name>.strategy.json`` (compact JSON) only for certified plans.
The hand-built mutants (``mutants.json``) refer to these files by name and to
fields by path; check them after regenerating (``pytest
tests/test_checker_adversarial.py``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
#: Corpus entries: name -> task file (relative to the repository root).
TASKS = {
    "lmt-fig10-biased-search": "examples/lmt-fig10-biased-search.json",
    "lmt-fig11-two-motions": "examples/lmt-fig11-two-motions.json",
    "lmt-fig15-history": "examples/lmt-fig15-history.json",
    "peg-wide": "tests/corpus/peg-wide.task.json",
}


def main() -> int:
    sys.path.insert(0, str(ROOT))
    from finemotion.taskio import load_task
    from finemotion.core.synthesis import synthesize

    for name, rel in TASKS.items():
        _, task = load_task(ROOT / rel)
        result = synthesize(task)
        if not result.certified:
            print(f"{name}: not certified ({result.status}); file left as it was", file=sys.stderr)
            continue
        out = HERE / f"{name}.strategy.json"
        out.write_text(json.dumps(result.strategy.to_dict(), separators=(",", ":"), sort_keys=True) + "\n")
        print(f"{name}: {out.stat().st_size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
