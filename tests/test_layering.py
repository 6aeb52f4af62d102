"""The architecture, enforced by reading every module's imports (docs/DESIGN.md §5).

* ``finemotion.core`` (planner, checker, simulator) imports neither the
  service, the CLI, the client, the generated protobuf modules nor
  protobuf/gRPC, and hides no import inside a function;
* the checker (``finemotion.core.certify``) imports only the task model,
  the API's typed data model (``finemotion.model``, itself standard library
  only), exact arithmetic and the standard library (plus shapely's triangulation of
  the task's own polygons), never the synthesis, projection or witness code
  whose work it checks;
* the robot-side executor imports only the standard library (protobuf only
  lazily, for a strategy handed over as a message);
* the service does not import the CLI.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "finemotion"
STDLIB = set(sys.stdlib_module_names)


def modules(sub: str = ""):
    base = PKG / sub if sub else PKG
    for path in sorted(base.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if "v1" in parts:  # generated code
            continue
        yield ".".join(parts), path


def imports(name: str, path: Path):
    """(imported module, line, inside a function) for every import of ``path``."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            nested = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                out.extend((a.name, child.lineno, in_function) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")
                    base = base[: len(base) - child.level + 1]
                    mod = ".".join(base + ([child.module] if child.module else []))
                else:
                    mod = child.module or ""
                if child.module is None or (child.level and not child.module):
                    out.extend((f"{mod}.{a.name}", child.lineno, in_function) for a in child.names)
                else:
                    out.append((mod, child.lineno, in_function))
            visit(child, nested)

    visit(tree, False)
    return out


def top(mod: str) -> str:
    return mod.split(".")[0]


CORE = list(modules("core"))
FORBIDDEN_IN_CORE = ("finemotion.service", "finemotion.cli", "finemotion.client", "finemotion.v1",
                     "finemotion.taskmodel", "finemotion.taskio", "google", "grpc", "grpc_status",
                     "grpc_health", "grpc_reflection")


def _starts(mod: str, prefixes) -> bool:
    return any(mod == p or mod.startswith(p + ".") for p in prefixes)


def test_the_layout_has_the_layers():
    names = {n for n, _ in modules()}
    assert {"finemotion.core.certify", "finemotion.core.synthesis", "finemotion.executor",
            "finemotion.service.server", "finemotion.cli.main"} <= names


@pytest.mark.parametrize("name,path", CORE, ids=[n for n, _ in CORE])
def test_core_imports_no_outer_layer_and_hides_no_import(name, path):
    bad = [(m, line) for m, line, _ in imports(name, path) if _starts(m, FORBIDDEN_IN_CORE)]
    assert not bad, f"{name} imports outer layers: {bad}"
    hidden = [(m, line) for m, line, inside in imports(name, path) if inside]
    assert not hidden, f"{name} imports inside functions: {hidden}"


def test_checker_imports_only_the_task_model_and_exact_arithmetic():
    path = PKG / "core" / "certify.py"
    allowed = {"finemotion.core.task", "finemotion.core.frame", "finemotion.model", "gmpy2", "z3", "shapely",
               "shapely.geometry"}
    found = {m for m, _, _ in imports("finemotion.core.certify", path)}
    extra = {m for m in found if top(m) not in STDLIB and m not in allowed and m != "__future__"}
    assert not extra, f"the checker imports {sorted(extra)}"
    # And the frame module it uses is itself only the task model.
    frame = {m for m, _, _ in imports("finemotion.core.frame", PKG / "core" / "frame.py")}
    assert {m for m in frame if top(m) not in STDLIB and m != "__future__"} <= {"finemotion.core.task"}
    # The typed model it reads strategies with is the standard library alone.
    data = {m for m, _, _ in imports("finemotion.model", PKG / "model.py")}
    assert {m for m in data if top(m) not in STDLIB and m != "__future__"} == set()


def test_executor_needs_only_the_standard_library():
    found = imports("finemotion.executor", PKG / "executor.py")
    outside = [(m, line) for m, line, inside in found if top(m) not in STDLIB and m != "__future__"
               and not (inside and top(m) == "google")]
    assert not outside, outside


@pytest.mark.parametrize("name,path", list(modules("service")), ids=[n for n, _ in modules("service")])
def test_service_does_not_import_the_cli(name, path):
    bad = [(m, line) for m, line, _ in imports(name, path) if _starts(m, ("finemotion.cli",))]
    assert not bad, bad


def test_the_rules_can_fail(tmp_path):
    # The reader finds imports at module level, in functions and relative ones.
    src = tmp_path / "finemotion" / "core" / "x.py"
    src.parent.mkdir(parents=True)
    src.write_text("import grpc\nfrom ..service import server\ndef f():\n    from . import certify\n")
    found = imports("finemotion.core.x", src)
    assert ("grpc", 1, False) in found
    assert ("finemotion.service", 2, False) in found or ("finemotion.service.server", 2, False) in found
    assert ("finemotion.core.certify", 4, True) in found
