"""Helpers for the service tests: a server process, its log, test tasks."""

from __future__ import annotations

import copy
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import List, Optional, Sequence

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
LISTENING = re.compile(r"listening on (\S+):(\d+)\s*$")


def example(name: str) -> dict:
    return json.loads((EXAMPLES / f"{name}.json").read_text())


def with_options(task: dict, **options) -> dict:
    out = copy.deepcopy(task)
    out.setdefault("options", {}).update(options)
    return out


def comb_task(teeth: int = 30) -> dict:
    """A hard task: a comb of ``teeth`` slots of three depths (4·teeth edges),
    360 directions, up to 4 motions and a long time limit: planning it takes
    far longer than any test waits."""
    w = 20.0 / teeth
    top = []
    for i in range(teeth):
        x0 = 10 - i * w
        depth = -1 - 0.5 * (i % 3)
        top += [(x0, 0), (x0 - w / 2, 0), (x0 - w / 2, depth), (x0 - w, depth)]
    pts = [(-10, -4), (10, -4)] + top[:-1] + [(-10, top[-1][1])]
    return {
        "name": f"comb-{teeth}",
        "obstacles": [{"points": [{"x": x, "y": y} for x, y in pts], "friction": 0.3}],
        "workspace": {"min": {"x": -10, "y": -4}, "max": {"x": 10, "y": 6}},
        "start": {"points": [{"x": -8, "y": 1}, {"x": 8, "y": 1}, {"x": 8, "y": 4}, {"x": -8, "y": 4}]},
        "goal": {
            "points": [{"x": -0.3, "y": -2.5}, {"x": 0.3, "y": -2.5}, {"x": 0.3, "y": -0.8}, {"x": -0.3, "y": -0.8}]
        },
        "uncertainty": {"position": 0.3, "velocityAngle": 0.05},
        "friction": 0.3,
        "options": {"maxMotions": 4, "directions": 360, "timeLimitSeconds": 600},
    }


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """A service subprocess; its JSON log goes to ``log_path``."""

    def __init__(
        self,
        argv: Sequence[str],
        log_path: Path,
        env: Optional[dict] = None,
        cwd: Optional[Path] = None,
        startup_timeout: float = 30.0,
    ):
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(
            list(argv), stdout=subprocess.PIPE, stderr=self._log, text=True, env=env, cwd=str(cwd or ROOT)
        )
        self.port = self._wait_listening(startup_timeout)
        self.target = f"127.0.0.1:{self.port}"

    def _wait_listening(self, timeout: float) -> int:
        # The first stdout line says where the server listens; a server that
        # dies first has no such line.
        import selectors

        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if sel.select(timeout=0.1):
                line = self.proc.stdout.readline()
                if not line:
                    break
                m = LISTENING.search(line)
                if m:
                    return int(m.group(2))
            if self.proc.poll() is not None:
                break
        self.kill()
        raise RuntimeError(f"server did not start; log:\n{self.log_path.read_text()}")

    def log(self) -> List[dict]:
        out = []
        for line in self.log_path.read_text().splitlines():
            line = line.strip()
            if line.startswith("{"):
                out.append(json.loads(line))
        return out

    def requests(self, **match) -> List[dict]:
        return [e for e in self.log() if e.get("event") == "request" and all(e.get(k) == v for k, v in match.items())]

    def wait_for_request(self, timeout: float = 10.0, **match) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            found = self.requests(**match)
            if found:
                return found[-1]
            time.sleep(0.02)
        raise AssertionError(f"no request log line matching {match} within {timeout} s")

    def rss_kib(self) -> int:
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
        raise RuntimeError("no VmRSS")

    def wait_exit(self, timeout: float = 60.0) -> int:
        """The exit status; if the server does not exit in time, the
        assertion carries every thread's stack (SIGUSR1) and the log."""
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.send_signal(signal.SIGUSR1)
            try:
                self.proc.wait(2)
            except subprocess.TimeoutExpired:
                pass
            raise AssertionError(
                f"the server did not exit within {timeout} s; stderr:\n" + self.log_path.read_text()[-20000:]
            ) from None

    def terminate(self, timeout: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout)
        finally:
            self._close()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self._close()

    def _close(self) -> None:
        if self.proc.stdout:
            self.proc.stdout.close()
        self._log.close()


def service_argv(*extra: str) -> List[str]:
    return [sys.executable, "-m", "finemotion.service", "--port", "0", *extra]


def clean_env() -> dict:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    return env


def _ngon(cx: float, cy: float, r: float, n: int, phase: float = 0.0, inner: float = 1.0) -> dict:
    """A regular n-gon of radius r; with ``inner`` < 1 every other vertex is
    pulled in to ``inner * r`` (a star: non-convex)."""
    import math

    return {
        "points": [
            {
                "x": cx + r * (inner if k % 2 else 1) * math.cos(phase + 2 * math.pi * k / n),
                "y": cy + r * (inner if k % 2 else 1) * math.sin(phase + 2 * math.pi * k / n),
            }
            for k in range(n)
        ]
    }


def heavy_task(
    robot_vertices: int = 128, obstacles: int = 6, obstacle_vertices: int = 128, region_vertices: int = 3
) -> dict:
    """A task inside every size limit whose free space is expensive: a
    star-shaped robot of ``robot_vertices`` among ``obstacles`` star-shaped
    obstacles of ``obstacle_vertices`` each (non-convex: the Minkowski sums
    have up to robot x obstacle vertices).  The defaults are the 902-vertex task (128 + 6 x 128 + 3 + 3);
    ``heavy_task(256, 14, 256, 8)`` is the 3,856-vertex one."""
    cols = 4
    obs = []
    for i in range(obstacles):
        row, col = divmod(i, cols)
        o = _ngon(-7.5 + 5 * col, -1.5 - 4 * row, 1.5, obstacle_vertices, phase=0.1 * i, inner=0.8)
        o["friction"] = 0.3
        obs.append(o)
    rows = (obstacles + cols - 1) // cols
    return {
        "name": f"heavy-{robot_vertices}-{obstacles}x{obstacle_vertices}",
        "robot": _ngon(0, 0, 0.4, robot_vertices, inner=0.8),
        "obstacles": obs,
        "workspace": {"min": {"x": -10, "y": -4 * rows - 1}, "max": {"x": 10, "y": 6}},
        "start": _ngon(0, 3.5, 0.5, region_vertices),
        "goal": _ngon(-5, 1.0, 0.3, region_vertices),
        "uncertainty": {"position": 0.2, "velocityAngle": 0.1},
        "friction": 0.3,
        "options": {"maxMotions": 2, "directions": 16},
    }


def total_vertices(task: dict) -> int:
    return (
        len(task.get("robot", {}).get("points", []))
        + len(task["start"]["points"])
        + len(task["goal"]["points"])
        + sum(len(o["points"]) for o in task["obstacles"])
    )
