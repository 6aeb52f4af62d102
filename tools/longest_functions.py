"""Print the longest functions of the package (lines from ``def`` to the last line).

Usage: python tools/longest_functions.py [N] [path ...]   (default: 15, finemotion/)
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path


def functions(root: Path):
    for path in sorted(root.rglob("*.py")):
        if "v1" in path.parts:  # generated code
            continue
        tree = ast.parse(path.read_text(), str(path))
        stack = [(tree, "")]
        while stack:
            node, prefix = stack.pop()
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    name = f"{prefix}{child.name}"
                    yield child.end_lineno - child.lineno + 1, f"{path}:{child.lineno}", name
                    stack.append((child, name + "."))
                elif isinstance(child, ast.ClassDef):
                    stack.append((child, f"{prefix}{child.name}."))


def main(argv):
    n = int(argv[0]) if argv and argv[0].isdigit() else 15
    roots = [Path(a) for a in argv[1:] if not a.isdigit()] or [Path("finemotion")]
    rows = sorted((r for root in roots for r in functions(root)), reverse=True)
    print(f"{'lines':>5}  {'function':<45} where")
    for lines, where, name in rows[:n]:
        print(f"{lines:>5}  {name:<45} {where}")
    over = sum(1 for r in rows if r[0] > 60)
    print(f"{len(rows)} functions; {over} longer than 60 lines; longest {rows[0][0] if rows else 0}")


if __name__ == "__main__":
    main(sys.argv[1:])
