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
* no module of the package hides an import inside a function, except the
  few in :data:`LAZY`: the pictures (the ``plot`` extra, matplotlib), the
  executor's protobuf, and ``from finemotion import Planner``;
* the service imports neither the CLI nor the client; the client does not
  import the CLI;
* outside the service only :data:`SERVICE_USERS` import it: the client,
  whose ``Planner()`` creates an embedded server, and the CLI's main module,
  whose ``finemotion serve`` runs one (and whose options take the service's
  value types);
* importing the server or the client loads no solver (the solver runs in
  the worker processes), and the container's health probe no server.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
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


def _is_module(dotted: str) -> bool:
    """Whether ``dotted`` names a module or package of ours (``finemotion.service.server``)."""
    parts = dotted.split(".")
    if parts[0] != PKG.name:
        return False
    base = PKG.parent.joinpath(*parts)
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def imports(name: str, path: Path, source: str | None = None):
    """(imported module, line, inside a function) for every import of ``path``
    (or of ``source``, the text of a module ``name`` at ``path``).

    ``from P import m`` counts as an import of ``P.m`` when that is one of our
    modules, else of ``P``.
    """
    tree = ast.parse(path.read_text() if source is None else source, str(path))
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
                    out.extend(
                        (f"{mod}.{a.name}" if _is_module(f"{mod}.{a.name}") else mod, child.lineno, in_function)
                        for a in child.names
                    )
            visit(child, nested)

    visit(tree, False)
    return out


def top(mod: str) -> str:
    return mod.split(".")[0]


CORE = list(modules("core"))
FORBIDDEN_IN_CORE = (
    "finemotion.service",
    "finemotion.cli",
    "finemotion.client",
    "finemotion.v1",
    "finemotion.taskmodel",
    "finemotion.taskio",
    "google",
    "grpc",
    "grpc_status",
    "grpc_health",
    "grpc_reflection",
)


def _starts(mod: str, prefixes) -> bool:
    return any(mod == p or mod.startswith(p + ".") for p in prefixes)


def test_the_layout_has_the_layers():
    names = {n for n, _ in modules()}
    assert {
        "finemotion.core.certify",
        "finemotion.core.synthesis",
        "finemotion.executor",
        "finemotion.service.server",
        "finemotion.cli.main",
    } <= names


@pytest.mark.parametrize("name,path", CORE, ids=[n for n, _ in CORE])
def test_core_imports_no_outer_layer_and_hides_no_import(name, path):
    bad = [(m, line) for m, line, _ in imports(name, path) if _starts(m, FORBIDDEN_IN_CORE)]
    assert not bad, f"{name} imports outer layers: {bad}"
    hidden = [(m, line) for m, line, inside in imports(name, path) if inside]
    assert not hidden, f"{name} imports inside functions: {hidden}"


def test_checker_imports_only_the_task_model_and_exact_arithmetic():
    path = PKG / "core" / "certify.py"
    allowed = {
        "finemotion.core.task",
        "finemotion.core.frame",
        "finemotion.model",
        "gmpy2",
        "z3",
        "shapely",
        "shapely.geometry",
    }
    found = {m for m, _, _ in imports("finemotion.core.certify", path)}
    extra = {m for m in found if top(m) not in STDLIB and m not in allowed and m != "__future__"}
    assert not extra, f"the checker imports {sorted(extra)}"
    # And the frame module it uses is itself only the task model and the typed model.
    frame = {m for m, _, _ in imports("finemotion.core.frame", PKG / "core" / "frame.py")}
    assert {m for m in frame if top(m) not in STDLIB and m != "__future__"} <= {
        "finemotion.core.task",
        "finemotion.model",
    }
    # The typed model it reads strategies with is the standard library alone.
    data = {m for m, _, _ in imports("finemotion.model", PKG / "model.py")}
    assert {m for m in data if top(m) not in STDLIB and m != "__future__"} == set()


def test_executor_needs_only_the_standard_library():
    found = imports("finemotion.executor", PKG / "executor.py")
    outside = [
        (m, line)
        for m, line, inside in found
        if top(m) not in STDLIB
        and m != "__future__"
        and m != "finemotion.model"
        and not (inside and top(m) == "google")
    ]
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


# ---------------------------------------------------------------------------
# The whole package: hidden imports, and who may import the service

#: The only imports allowed inside a function: (importing module, imported
#: module) -> why it is lazy.
LAZY = {
    (
        "finemotion",
        "finemotion.client",
    ): "`from finemotion import Planner`: importing the executor needs neither gRPC nor the service",
    (
        "finemotion.executor",
        "google.protobuf",
    ): "a strategy handed over as a message; the robot side is otherwise standard library only",
    ("finemotion.cli.main", "finemotion.cli.render"): "the pictures need the plot extra (matplotlib)",
    ("finemotion.cli.demo", "finemotion.cli.render"): "the demo's figures need the plot extra (matplotlib)",
    ("finemotion.cli.cadimport", "finemotion.cad"): "drawings (import, render -o TASK.dxf) need the cad extra",
    ("finemotion.cli.main", "finemotion.cli.animation"): "the animation needs the plot extra (matplotlib)",
    ("finemotion.cli.demo", "finemotion.cli.animation"): "the demo's animation needs the plot extra (matplotlib)",
    ("finemotion.engines", "finemotion.mujoco_engine"): "the MuJoCo engine needs the mujoco extra",
    ("finemotion.cli.progress", "finemotion.cli.bars"): "progress bars need the progress extra (tqdm)",
    ("finemotion.batch", "finemotion.raybatch"): "batches on Ray need the ray extra",
    ("finemotion.cli.tolerance", "finemotion.raybatch"): "tolerance probes on Ray need the ray extra",
    ("finemotion.service.worker_jobs", "finemotion.raybatch"): "a service's probes on Ray (--ray) need the ray extra",
}
#: Our modules that need an optional extra (pyproject.toml), by extra; modules
#: of the same extra may import each other at the top.
EXTRA_MODULES = {
    "finemotion.cli.render": "plot",
    "finemotion.cli.animation": "plot",
    "finemotion.cad": "cad",
    "finemotion.mujoco_engine": "mujoco",
    "finemotion.cli.bars": "progress",
    "finemotion.raybatch": "ray",
}
#: The modules outside the service that may import it, and what they import.
SERVICE_USERS = {
    "finemotion.client": {"finemotion.service.server"},  # Planner(): an embedded server
    "finemotion.cli.main": {
        "finemotion.service.server",  # finemotion serve
        "finemotion.service.argtypes",
    },  # the same option value types
    "finemotion.cli.tolerance": {"finemotion.service.argtypes"},  # the same option value types
    "finemotion.cli.limits": {"finemotion.service.argtypes"},  # the same option value types
}


def problems(name: str, path: Path, source: str | None = None) -> list:
    """Every break of the package-wide rules by module ``name``."""
    out = []
    for mod, line, inside in imports(name, path, source):
        if inside and (name, mod) not in LAZY:
            out.append(f"line {line}: imports {mod} inside a function")
        if _starts(name, ("finemotion.service",)) and _starts(mod, ("finemotion.cli", "finemotion.client")):
            out.append(f"line {line}: the service imports {mod}")
        if name == "finemotion.client" and _starts(mod, ("finemotion.cli",)):
            out.append(f"line {line}: the client imports {mod}")
        if (
            _starts(mod, ("finemotion.service",))
            and not _starts(name, ("finemotion.service",))
            and mod not in SERVICE_USERS.get(name, ())
        ):
            out.append(f"line {line}: imports {mod}, but only {sorted(SERVICE_USERS)} import the service")
    return out


ALL = list(modules())


@pytest.mark.parametrize("name,path", ALL, ids=[n for n, _ in ALL])
def test_no_hidden_import_and_no_import_across_the_layers(name, path):
    assert not problems(name, path), f"{name}: {problems(name, path)}"


def test_every_lazy_import_is_in_use():
    found = {(name, mod) for name, path in ALL for mod, _, inside in imports(name, path) if inside}
    assert set(LAZY) <= found, f"stale entries: {sorted(set(LAZY) - found)}"


def test_the_modules_of_an_extra_are_imported_lazily_only():
    project = tomllib.loads((PKG.parent / "pyproject.toml").read_text())["project"]
    required = {d.split(">")[0].split("<")[0].split("=")[0].strip() for d in project["dependencies"]}
    for module, extra in EXTRA_MODULES.items():
        wanted = {d.split(">")[0].split("<")[0].split("=")[0].strip() for d in project["optional-dependencies"][extra]}
        path = PKG.parent.joinpath(*module.split(".")).with_suffix(".py")
        needs = {top(m) for m, _, _ in imports(module, path)} & wanted
        assert needs and not needs & required, (module, extra, needs)
        for name, p in ALL:
            for mod, line, inside in imports(name, p):
                if mod == module or top(mod) in needs:
                    same_extra = EXTRA_MODULES.get(name) == extra
                    assert name == module or same_extra or (inside and (name, mod) in LAZY), (name, line, mod)
    # Every other lazy import is one of the two exceptions that are not extras.
    others = {k for k in LAZY if k[1] not in EXTRA_MODULES}
    assert others == {("finemotion", "finemotion.client"), ("finemotion.executor", "google.protobuf")}


@pytest.mark.parametrize(
    "module,absent",
    [
        # The solver runs in worker processes: the fork server imports
        # worker_jobs by name (finemotion.service.worker.JOBS_MODULE).
        (
            "finemotion.service.server",
            ["z3", "finemotion.core.synthesis", "finemotion.service.worker_jobs", "finemotion.cli", "matplotlib"],
        ),
        ("finemotion.client", ["z3", "finemotion.core.synthesis", "finemotion.service.worker_jobs", "finemotion.cli"]),
        ("finemotion.service.health", ["finemotion.service.server", "z3", "shapely"]),
        ("finemotion.executor", ["grpc", "google.protobuf", "z3", "shapely", "numpy"]),
    ],
)
def test_what_an_import_loads(module, absent):
    code = f"import sys, {module}; print(sorted(m for m in {absent!r} if m in sys.modules))"
    proc = subprocess.run([sys.executable, "-c", code], cwd=PKG.parent, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]", f"importing {module} loads {proc.stdout.strip()}"


@pytest.mark.parametrize(
    "name,source,caught",
    [
        ("finemotion.cli.strategies", "def f():\n    import numpy\n", "imports numpy inside a function"),
        (
            "finemotion.cli.strategies",
            "class A:\n    def m(self):\n        from json import dumps\n",
            "imports json inside a function",
        ),
        ("finemotion.service.planner", "async def f():\n    import os\n", "imports os inside a function"),
        (
            "finemotion.cli.render",
            "f = lambda: 1\ndef g():\n    from . import strategies\n",
            "imports finemotion.cli.strategies inside a function",
        ),
        # The allow-list is per importing module.
        (
            "finemotion.cli.strategies",
            "def f():\n    from finemotion.cli import render\n",
            "imports finemotion.cli.render inside a function",
        ),
        ("finemotion.cli.main", "def f():\n    from finemotion.cli import render\n", None),
        ("finemotion.cli.main", "import os\nif os.name:\n    import json\n", None),  # module level
        ("finemotion.service.server", "from finemotion.cli import main\n", "the service imports finemotion.cli.main"),
        ("finemotion.service.worker", "from ..client import Planner\n", "the service imports finemotion.client"),
        (
            "finemotion.client",
            "from finemotion.cli.remote import connect\n",
            "the client imports finemotion.cli.remote",
        ),
        (
            "finemotion.cli.remote",
            "from finemotion.service.server import create_server\n",
            "imports finemotion.service.server, but only",
        ),
        (
            "finemotion.cli.main",
            "from finemotion.service import planner\n",
            "imports finemotion.service.planner, but only",
        ),
        ("finemotion.cli.main", "from finemotion.service import server\n", None),
        (
            "finemotion.taskmodel",
            "from finemotion.service.limits import ServiceConfig\n",
            "imports finemotion.service.limits, but only",
        ),
    ],
)
def test_the_package_rules_catch(name, source, caught):
    path = PKG.parent.joinpath(*name.split(".")).with_suffix(".py")
    found = problems(name, path, source)
    if caught is None:
        assert found == []
    else:
        assert any(caught in f for f in found), found
