"""The wheel, built from what a fresh clone holds, works on its own.

The tracked (and not ignored) files are copied to a temporary directory, as
a clone would have them; ``pip wheel`` builds the package from there (the
generated protobuf modules are part of the tree, the example tasks package
data).  Then, from a directory outside any source tree:

* a clean virtual environment with the wheel and its dependencies (at the
  versions of constraints.txt; where the container image was built and run,
  ``FINEMOTION_IMAGE_TESTED``, which installs the wheel with its dependencies
  from the index itself, the dependencies are the test environment's, read
  after the wheel's own files) runs ``finemotion --help`` and ``finemotion
  plan`` on a bundled example with its pictures, then ``finemotion serve`` on
  a free port, plans through it with ``plan --server`` and stops it with
  SIGTERM (a clean shutdown exits 0);
* a second clean environment gets the wheel *without* dependencies, as a
  robot controller would, and runs the executor: it needs nothing but the
  standard library.

Needs the package index (as ``pip install .`` does); about a minute.
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
THIRD_PARTY = ("numpy", "shapely", "z3", "grpc", "google", "gmpy2", "matplotlib")


def _run(args, cwd, timeout=600, env=None):
    proc = subprocess.run(
        args,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env or {"PATH": os.environ["PATH"], "HOME": os.environ.get("HOME", str(cwd))},
    )
    return proc


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    tree = tmp_path_factory.mktemp("clone")
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split("\n")
    for f in filter(None, files):
        src = ROOT / f
        if not src.exists() or src.is_dir():
            continue
        dst = tree / f
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), dst)
        else:
            shutil.copy2(src, dst)
    dist = tmp_path_factory.mktemp("dist")
    proc = _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--disable-pip-version-check",
            "-w",
            str(dist),
            str(tree),
        ],
        cwd=dist,
        env=dict(os.environ),
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (whl,) = dist.glob("finemotion-*.whl")
    return whl


def _venv(path: Path) -> Path:
    subprocess.run([sys.executable, "-m", "venv", str(path)], check=True, timeout=300)
    return path / "bin"


def test_wheel_carries_the_generated_code_and_the_examples(wheel):
    import zipfile

    names = set(zipfile.ZipFile(wheel).namelist())
    for proto in ("task", "strategy", "certificate", "planner"):
        assert f"finemotion/v1/{proto}_pb2.py" in names
    assert "finemotion/examples/lmt-fig17-sensing.json" in names
    assert "finemotion/py.typed" in names
    assert not any(n.split("/")[0] in ("solver", "service", "clients", "tests") for n in names)


def _borrow_dependencies(bin_: Path) -> None:
    """Put the test environment's installed packages on the new environment's path, after its own
    (a path line in a ``.pth`` file: the editable install's own ``.pth`` files there are not read)."""
    import sysconfig

    own = _run([str(bin_ / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=bin_)
    assert own.returncode == 0, own.stderr
    paths = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (Path(own.stdout.strip()) / "test-dependencies.pth").write_text("".join(f"{p}\n" for p in paths))


def test_installed_wheel_runs_help_and_plan(wheel, tmp_path):
    bin_ = _venv(tmp_path / "venv")
    install = [str(bin_ / "pip"), "install", "-q", "--disable-pip-version-check", "-c", str(ROOT / "constraints.txt")]
    if os.environ.get("FINEMOTION_IMAGE_TESTED"):
        _borrow_dependencies(bin_)
        install += ["--no-deps", str(wheel)]
    else:
        install.append(f"{wheel}[plot]")
    proc = _run(install, cwd=tmp_path, env=dict(os.environ))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    help_ = _run([str(bin_ / "finemotion"), "--help"], cwd=work)
    assert help_.returncode == 0 and "demo" in help_.stdout and "plan" in help_.stdout, help_.stderr
    example = _run(
        [
            str(bin_ / "python"),
            "-c",
            "import finemotion, pathlib; print(pathlib.Path(finemotion.__file__).parent / 'examples')",
        ],
        cwd=work,
    ).stdout.strip()
    assert str(ROOT) not in example
    # Planning a bundled example with its pictures exercises the package data and the plot extra;
    # the demo itself (two plans and their simulations) is tested in-process (test_cli_plan).
    plan = _run(
        [str(bin_ / "finemotion"), "plan", f"{example}/lmt-fig10-biased-search.json", "-o", "s.json", "--png", "pics"],
        cwd=work,
    )
    assert plan.returncode == 0, plan.stdout + plan.stderr
    assert json.loads((work / "s.json").read_text())["levels"]
    assert list((work / "pics").glob("*.png"))
    _serve_and_plan_remotely(bin_, work, f"{example}/lmt-fig10-biased-search.json")


def _serve_and_plan_remotely(bin_: Path, work: Path, task: str) -> None:
    server = subprocess.Popen(
        [str(bin_ / "finemotion"), "serve", "--host", "127.0.0.1", "--port", "0", "--workers", "1"],
        cwd=work,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={"PATH": os.environ["PATH"], "HOME": str(work)},
    )
    lines: "queue.Queue[str]" = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in server.stdout], daemon=True).start()
    try:
        address = None
        while address is None:
            line = lines.get(timeout=120)  # the server prints its address once it accepts requests
            if "listening on" in line:
                address = line.rsplit(" ", 1)[-1].strip()
        plan = _run([str(bin_ / "finemotion"), "plan", task, "--server", address, "-o", "remote.json"], cwd=work)
        assert plan.returncode == 0, plan.stdout + plan.stderr
        assert json.loads((work / "remote.json").read_text())["levels"]
    finally:
        server.send_signal(signal.SIGTERM)
        try:
            code = server.wait(timeout=120)
        except subprocess.TimeoutExpired:
            server.kill()
            raise
    assert code == 0, server.stderr.read()[-2000:]


def test_the_executor_installs_without_dependencies(wheel, tmp_path):
    bin_ = _venv(tmp_path / "robot")
    proc = _run(
        [str(bin_ / "pip"), "install", "-q", "--no-deps", "--disable-pip-version-check", str(wheel)],
        cwd=tmp_path,
        env=dict(os.environ),
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    script = f"""
import sys, json
from finemotion.executor import Executor
strategy = {{"levels": [{{"level": 1, "policy": [{{"observation": [{{"exterior": {{"points": [
    {{"x": -1, "y": -1}}, {{"x": 1, "y": -1}}, {{"x": 1, "y": 1}}, {{"x": -1, "y": 1}}]}}}}],
    "direction": -1.5707963267948966,
    "predicate": {{"kind": "PREDICATE_KIND_STICK", "speedThreshold": 0.05, "settleTime": 0.2}}}}]}}]}}
ex = Executor(strategy)
d = ex.start((0.0, 0.5))
kinds = [ex.step((0.0, 0.0), (0.0, 0.0), 0.1).kind for _ in range(3)]
loaded = sorted(m for m in sys.modules if m.split(".")[0] in {THIRD_PARTY!r})
print(json.dumps({{"direction": d, "kinds": kinds, "third_party": loaded}}))
"""
    out = _run([str(bin_ / "python"), "-c", script], cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["third_party"] == []
    assert result["kinds"][-1] == "done" and abs(result["direction"][1] + 1) < 1e-12
