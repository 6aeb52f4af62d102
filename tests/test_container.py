"""The container, tested without a Docker engine.

The Dockerfile's build stage is one script, ``docker/install.sh``; this test
reads the Dockerfile, runs the *same* command line it runs (building the
wheel with the generated code and installing it into a fresh virtual
environment), then starts the image's ENTRYPOINT with the image's ENV and
passes the image's HEALTHCHECK command, from a directory outside the source
tree so that only the installed wheel is used.  Needs network access to the
package index (as ``docker build`` does); takes about half a minute.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.service_helpers import ROOT, ServerProcess, free_port

DOCKERFILE = ROOT / "Dockerfile"
SCRIPT = "docker/install.sh"


def instructions(text: str):
    """(INSTRUCTION, arguments) of a Dockerfile, continuation lines joined."""
    joined = re.sub(r"\\\n", " ", text)
    out = []
    for line in joined.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        word, _, rest = line.partition(" ")
        out.append((word.upper(), rest.strip()))
    return out


def stages(text: str):
    """Instructions grouped by stage (each starts with FROM)."""
    groups = []
    for ins in instructions(text):
        if ins[0] == "FROM":
            groups.append([])
        if groups:
            groups[-1].append(ins)
    return groups


def exec_form(args: str):
    """The JSON (exec) form of CMD / ENTRYPOINT / HEALTHCHECK CMD."""
    value = json.loads(args)
    assert isinstance(value, list) and all(isinstance(v, str) for v in value), args
    return value


@pytest.fixture(scope="module")
def dockerfile():
    text = DOCKERFILE.read_text()
    groups = stages(text)
    args = {k: v for ins, rest in instructions(text) if ins == "ARG" and "=" in rest for k, v in [rest.split("=", 1)]}
    return text, groups, args


def test_dockerfile_shape(dockerfile):
    text, groups, args = dockerfile
    assert len(groups) >= 2, "multi-stage build"
    bases = [rest.split()[0] for (_, rest), *_ in groups]
    images = [re.sub(r"\$\{(\w+)\}", lambda m: args.get(m.group(1), m.group(0)), b) for b in bases]
    assert all(re.fullmatch(r"python:3\.11-slim(@sha256:[0-9a-f]+)?", image) for image in images), images
    build, runtime = groups[0], groups[-1]
    assert any(ins == "RUN" and SCRIPT in rest for ins, rest in build), "the build stage runs the install script"
    users = [rest for ins, rest in runtime if ins == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0"), "runs as a non-root user"
    assert any(ins == "COPY" and "--from=" in rest for ins, rest in runtime), "runtime copies the built venv"
    assert not any(ins == "RUN" and "pip" in rest for ins, rest in runtime), "nothing is built in the runtime stage"
    (entry,) = [exec_form(rest) for ins, rest in runtime if ins == "ENTRYPOINT"]
    assert entry[:2] == ["finemotion", "serve"]
    (health,) = [rest for ins, rest in runtime if ins == "HEALTHCHECK"]
    assert "CMD" in health and "finemotion.service.health" in health


def _build_command(groups):
    """The install script's command line from the build stage's RUN."""
    (run,) = [rest for ins, rest in groups[0] if ins == "RUN" and SCRIPT in rest]
    command = run.split("&&")[0]
    words = shlex.split(command)
    env = {}
    while words and re.fullmatch(r"\w+=.*", words[0]):
        k, v = words.pop(0).split("=", 1)
        env[k] = v
    i = next(k for k, w in enumerate(words) if w.endswith(SCRIPT))
    return env, words[:i], words[i + 1 :]


def _is_python311_or_later(name: str) -> bool:
    try:
        out = subprocess.run(
            [name, "-c", "import sys; print(sys.version_info >= (3, 11))"], capture_output=True, text=True, timeout=30
        )
    except OSError:
        return False
    return out.stdout.strip() == "True"


def _runtime_env(groups, venv_in_image: str, venv: Path, port: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    for ins, rest in groups[-1]:
        if ins != "ENV":
            continue
        for word in shlex.split(rest):
            key, _, value = word.partition("=")
            value = value.replace(venv_in_image, str(venv))
            env[key] = re.sub(r"\$\{?(\w+)\}?", lambda m: env.get(m.group(1), ""), value)
    env["FINEMOTION_HOST"] = "127.0.0.1"  # the image listens on 0.0.0.0; loopback suffices here
    env["FINEMOTION_PORT"] = str(port)
    return env


def test_wheel_installs_and_the_entrypoint_passes_its_healthcheck(dockerfile, tmp_path):
    _, groups, _ = dockerfile
    env_prefix, interpreter, script_args = _build_command(groups)
    assert len(script_args) >= 2, script_args
    venv_in_image = script_args[1]
    venv = tmp_path / "venv"
    build_env = dict(os.environ, **env_prefix)
    if "PYTHON" in env_prefix and not _is_python311_or_later(env_prefix["PYTHON"]):
        # The image's interpreter is 3.11; where that name is older here, use
        # the interpreter running the tests.
        build_env["PYTHON"] = sys.executable
    t0 = time.monotonic()
    proc = subprocess.run(
        [*(interpreter or ["sh"]), str(ROOT / SCRIPT), str(ROOT), str(venv), str(tmp_path / "build")],
        env=build_env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    build_seconds = time.monotonic() - t0

    # The installed package is the wheel's, with the generated code inside.
    site = subprocess.run(
        [
            str(venv / "bin" / "python"),
            "-c",
            "import finemotion.v1.planner_pb2 as m, finemotion.service, finemotion.cli.main; print(m.__file__)",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env={"PATH": os.environ["PATH"]},
    )
    assert site.returncode == 0, site.stderr
    assert str(venv) in site.stdout and str(ROOT) not in site.stdout

    port = free_port()
    env = _runtime_env(groups, venv_in_image, venv, port)
    (entry,) = [exec_form(rest) for ins, rest in groups[-1] if ins == "ENTRYPOINT"]
    (health,) = [rest for ins, rest in groups[-1] if ins == "HEALTHCHECK"]
    probe = exec_form(health[health.index("CMD") + 3 :].strip())
    assert (venv / "bin" / entry[0]).exists()

    server = ServerProcess(entry, tmp_path / "server.log", env=env, cwd=tmp_path)
    try:
        assert server.port == port
        deadline = time.monotonic() + 20
        while True:
            check = subprocess.run(probe, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=30)
            if check.returncode == 0 or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert check.returncode == 0, check.stdout + check.stderr
        assert "SERVING" in check.stdout
        # One real request against the installed code.
        from finemotion import Planner

        task = json.loads((ROOT / "examples" / "lmt-fig10-biased-search.json").read_text())
        with Planner(server.target, timeout=30) as planner:
            assert planner.preimage(task, -0.87).covers_start
        assert server.terminate() == 0
        # After shutdown the probe reports the server unhealthy.
        after = subprocess.run(probe, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=30)
        assert after.returncode == 1
    finally:
        server.kill()
    print(f"wheel build + install: {build_seconds:.1f} s")
