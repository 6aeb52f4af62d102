"""Every doctest example in the project's modules, one test per module.

Modules are discovered by walking each package in :data:`PACKAGES` with
:func:`pkgutil.walk_packages`, so new or moved modules are picked up without
editing this file.  A module skips only when importing it fails for want of a
third-party dependency (the skip names it); a failing import of the project's
own code fails the test.  ``__main__`` modules are entry points that run the
program when imported, so they are not imported: a separate test checks that
their source holds no ``>>>`` example that would go unrun.
"""

from __future__ import annotations

import doctest
import importlib
import io
import pkgutil
from pathlib import Path

import pytest

#: The project's top-level packages (one ``finemotion`` package after the move).
PACKAGES = ["finemotion"]

OPTIONFLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _is_entry_point(name: str) -> bool:
    return name.rsplit(".", 1)[-1] == "__main__"


def _discover():
    """(importable modules, entry-point modules) under PACKAGES, sorted."""
    found = set()
    for pkg_name in PACKAGES:
        pkg = importlib.import_module(pkg_name)
        found.add(pkg_name)

        def onerror(name):  # a subpackage whose __init__ fails to import
            found.add(name)  # kept: its test reports the import error

        for info in pkgutil.walk_packages(pkg.__path__, prefix=pkg_name + ".", onerror=onerror):
            found.add(info.name)
    mods = sorted(n for n in found if not _is_entry_point(n))
    mains = sorted(n for n in found if _is_entry_point(n))
    return mods, mains


MODULES, ENTRY_POINTS = _discover()


def _import(name: str):
    try:
        return importlib.import_module(name)
    except ImportError as e:
        missing = (e.name or "").split(".")[0]
        if missing and missing not in PACKAGES:
            pytest.skip(f"{name}: optional dependency {missing!r} not importable ({e})")
        raise


def run_doctests(module):
    """(examples attempted, failures, runner output) for one module."""
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(optionflags=OPTIONFLAGS)
    out = io.StringIO()
    for test in sorted(finder.find(module, module.__name__), key=lambda t: t.name):
        runner.run(test, out=out.write)
    return runner.tries, runner.failures, out.getvalue()


def test_modules_were_found():
    for pkg in PACKAGES:
        assert any(n == pkg or n.startswith(pkg + ".") for n in MODULES), pkg
    assert len(MODULES) > len(PACKAGES)


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name):
    module = _import(name)
    tries, failures, output = run_doctests(module)
    assert failures == 0, f"{failures} of {tries} doctest examples failed in {name}:\n{output}"


@pytest.mark.parametrize("name", ENTRY_POINTS)
def test_entry_points_have_no_doctests(name):
    pkg, _, _ = name.rpartition(".")
    path = Path(importlib.import_module(pkg).__path__[0]) / "__main__.py"
    assert ">>>" not in path.read_text(encoding="utf-8"), (
        f"{name} is not imported by this test (it runs the program); move its examples elsewhere"
    )
