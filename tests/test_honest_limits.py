"""Limits that fit their place, time limits kept, progress people can see.

* In-process the command line accepts what the machine can plan (4,096
  vertices per polygon by default, ``--max-vertices`` to change it); the
  service keeps its own quotas (``finemotion serve --max-vertices``, 256).
* Planning stops within a second of its time limit, even when one
  direction's complex takes seconds to build (the construction polls the
  termination condition), with the best proved answer so far.
* The planner reports each phase's ``done`` of ``total``; on a terminal the
  command line draws bars (tqdm), elsewhere plain lines; over gRPC the
  synthesis stream carries at least one event a second.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time

import pytest

from finemotion import model
from finemotion.cli.main import EXIT_INVALID, EXIT_OK, EXIT_TIME_LIMIT, main
from finemotion.cli.progress import PhaseProgress, Progress
from finemotion.core import synthesis as syn
from finemotion.core.termination import Termination
from finemotion.service.server import add_arguments, config_from_args
from finemotion.taskmodel import EMBEDDED_LIMITS, Limits, TaskValidationError, parse_task_json
from tests.service_helpers import ROOT, comb_task, example, with_options

#: A comb of this many teeth as one polygon: 402 vertices, over the service's
#: 256; one direction's complex takes about 2 s here (>> the polling interval),
#: and projecting its 360 directions far longer than any limit below.
TEETH = 100
#: The time limit of the tests that stop planning.
LIMIT = 3.0


def comb_file(tmp_path, teeth: int = TEETH, **options) -> str:
    path = tmp_path / f"comb-{teeth}.json"
    path.write_text(json.dumps(with_options(comb_task(teeth), **options)))
    return str(path)


# ---------------------------------------------------------------------------
# Limits


def test_embedded_limits_accept_what_the_service_refuses():
    text = json.dumps(comb_task(TEETH))
    with pytest.raises(TaskValidationError) as info:
        parse_task_json(text)  # the service's quota: 256 vertices per polygon
    assert [v.field for v in info.value.violations] == ["obstacles[0].points"]
    assert "too many vertices: 402 > limit 256" in info.value.violations[0].description
    _, task = parse_task_json(text, EMBEDDED_LIMITS)
    assert len(task.obstacles[0].points) == 4 * TEETH + 2
    assert EMBEDDED_LIMITS.max_vertices_per_polygon >= 4096 > Limits().max_vertices_per_polygon


def test_cli_max_vertices_is_the_in_process_limit(tmp_path, capsys):
    path = comb_file(tmp_path)
    assert main(["preimage", path, "--direction", "-90", "--json"]) == EXIT_OK
    out = json.loads(capsys.readouterr().out)
    assert out["strong_area"] > 0
    assert main(["preimage", path, "--direction", "-90", "--max-vertices", "256"]) == EXIT_INVALID
    err = capsys.readouterr().err
    assert "obstacles[0].points: too many vertices: 402 > limit 256" in err and "--max-vertices" in err
    assert "Traceback" not in err
    assert main(["preimage", path, "--direction", "-90", "--max-total-vertices", "100"]) == EXIT_INVALID
    assert "too many vertices in total" in capsys.readouterr().err


def test_service_keeps_its_quotas_as_options():
    import argparse

    p = argparse.ArgumentParser()
    add_arguments(p)
    assert config_from_args(p.parse_args([])).limits == Limits()
    raised = config_from_args(p.parse_args(["--max-vertices", "1024", "--max-obstacles", "9"])).limits
    assert raised.max_vertices_per_polygon == 1024 and raised.max_obstacles == 9
    assert raised.max_total_vertices == Limits().max_total_vertices


# ---------------------------------------------------------------------------
# Time limits


def test_planning_stops_within_a_second_of_its_time_limit():
    """Before the construction of a complex polled the condition, this plan ended
    several seconds late (8.6 s for a 3 s limit on the 2-core machine)."""
    _, task = parse_task_json(json.dumps(comb_task(TEETH)), EMBEDDED_LIMITS)
    events = []
    t0 = time.monotonic()
    result = syn.synthesize(task, termination=Termination.after(LIMIT), progress=events.append, certify=False)
    wall = time.monotonic() - t0
    assert result.status is model.PlanStatus.TIMEOUT and result.strategy is None
    assert result.reason.startswith(f"time limit of {LIMIT:g} s reached")
    # It stopped during the projection, well before its end: the task takes far longer than the limit.
    assert [e.phase for e in events][:2] == ["geometry", "geometry"] and events[1].done == events[1].total == 1
    projection = [e for e in events if e.phase == "projection"]
    assert all(e.phase in ("geometry", "projection") for e in events)
    assert not projection or projection[-1].done < projection[-1].total == result.stats["directions"]
    assert result.stats["total_time"] <= LIMIT + 1.0, result.stats
    assert wall <= LIMIT + 2.0, wall
    # Every report carries its phase's count.
    assert all(0 <= e.done <= e.total for e in events)
    assert [e.done for e in projection] == list(range(len(projection)))


def test_a_timeout_keeps_the_motion_counts_already_excluded(monkeypatch):
    """One motion is proved impossible, then the time limit passes while two are
    solved for: TIMEOUT, with 1 in infeasible_motions and said in the reason."""
    _, task = parse_task_json(json.dumps(example("lmt-fig17-sensing")))
    termination = Termination.never()
    real = syn._solve
    levels = []

    def solve(text, time_left, term, seed, enlarge_level=0):
        levels.append(enlarge_level + 1)
        if enlarge_level == 0:  # one motion: solved for real (unsat)
            return real(text, time_left, term, seed, enlarge_level)
        termination.deadline = time.monotonic() - 1.0  # the limit passes while solving for two
        return "unknown", set(), "timeout"

    monkeypatch.setattr(syn, "_solve", solve)
    result = syn.synthesize(task, termination=termination, certify=False)
    assert 1 in levels and levels[-1] == 2, levels
    assert result.status is model.PlanStatus.TIMEOUT and result.strategy is None
    assert list(result.infeasible_motions) == [1]
    assert result.reason.endswith("; proved: no strategy with 1 motion(s)"), result.reason


def test_a_sweep_stops_inside_a_direction():
    """The sweep polls its condition while each direction's complex is built (about 2 s here)."""
    from shapely.geometry import Polygon

    from finemotion.core.geometry import build_free_space
    from finemotion.core.sweep import SweepCancelled, direction_sweep

    _, task = parse_task_json(json.dumps(comb_task(TEETH)), EMBEDDED_LIMITS)
    space = build_free_space(task)
    start = Polygon(task.start).intersection(space.region)
    t0 = time.monotonic()
    with pytest.raises(SweepCancelled) as info:
        direction_sweep(space, Polygon(task.goal), start, task.eps_v, 360, termination=Termination.after(0.5))
    assert time.monotonic() - t0 <= 0.5 + 1.0
    assert info.value.total == 360 and len(info.value.points) < 360


def test_cli_plan_stops_within_a_second_of_its_time_limit(tmp_path):
    path = comb_file(tmp_path)
    out_path = tmp_path / "s.json"
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "finemotion", "plan", path, "-o", str(out_path), "--time-limit", str(LIMIT), "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    wall = time.monotonic() - t0
    assert proc.returncode == EXIT_TIME_LIMIT, proc.stderr
    out = json.loads(proc.stdout)
    assert out["status"] == "TIMEOUT" and not out_path.exists()
    assert out["stats"]["total_time"] <= LIMIT + 1.0, out["stats"]
    # The process: start-up, reading the task and its free space come on top (a loaded machine).
    assert wall <= LIMIT + 20.0, wall
    # Off a terminal, plain progress lines (the first phase's with its count of cells).
    assert proc.stderr.startswith("plan: geometry") and "plan: done        TIMEOUT" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


# ---------------------------------------------------------------------------
# Progress on the command line


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_counted_progress_is_a_bar_on_a_terminal_and_lines_elsewhere():
    pytest.importorskip("tqdm")
    tty = Terminal()
    bar = Progress("simulate: runs", stream=tty, unit="run")
    for k in range(1, 11):
        bar(k, 10)
    text = tty.getvalue()
    assert "simulate: runs" in text and "10/10" in text and "%" in text and "run/s" in text
    plain = io.StringIO()
    lines = Progress("simulate: runs", stream=plain)
    for k in range(1, 11):
        lines(k, 10)
    written = plain.getvalue().splitlines()
    assert [w.split()[2] for w in written] == ["2/10", "4/10", "6/10", "8/10", "10/10"]
    assert "\r" not in plain.getvalue()


def test_phase_progress_draws_a_bar_per_phase_on_a_terminal():
    pytest.importorskip("tqdm")
    tty = Terminal()
    bars = PhaseProgress(stream=tty)
    bars(syn.Progress("geometry", done=1, total=1))
    for j in range(1, 6):
        bars(syn.Progress("projection", cells=40, directions=j, done=j, total=5))
    bars(syn.Progress("solve", level=1, message="solving", done=0, total=3))
    bars(syn.Progress("solve", level=1, message="unsat", done=1, total=3))
    bars.flush()
    text = tty.getvalue()
    assert "plan: projection" in text and "5/5" in text and "cells 40" in text
    assert "plan: solve L1" in text and "proved: no strategy with 1 motion(s)" in text


# ---------------------------------------------------------------------------
# Progress over gRPC


def test_synthesis_stream_carries_an_event_every_second():
    """A plan of a few seconds over gRPC: at least one event a second, each with done <= total,
    by the events' own elapsed times and by their arrival."""
    from finemotion.client import Planner, typed

    seconds = 4.0
    task = with_options(comb_task(24), timeLimitSeconds=seconds)
    events, arrivals = [], []
    with Planner() as planner:
        t0 = time.monotonic()
        for response in planner.plan_stream(task, timeout=60):
            arrivals.append(time.monotonic() - t0)
            if response.HasField("progress"):
                events.append(typed(response.progress, model.PlanProgress))
            else:
                result = typed(response.result, model.PlanResult)
    assert result.status is model.PlanStatus.TIMEOUT
    assert len(events) >= seconds
    assert all(0 <= e.done <= e.total for e in events)
    assert any(e.phase == "projection" and e.total > 1 for e in events)
    elapsed = [e.elapsed_seconds for e in events]
    assert elapsed == sorted(elapsed)
    gaps = [b - a for a, b in zip(elapsed, elapsed[1:])]
    assert max(gaps) <= 1.0 + 0.25, gaps
    # Arrival: from the first event to the result (the first waits for the server to start a worker).
    arrival_gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
    assert max(arrival_gaps) <= 1.0 + 0.5, arrival_gaps


def test_phase_progress_off_a_terminal_writes_each_state_once(monkeypatch):
    """Off a terminal: one line per phase with its final counts, and while a phase runs
    long an interim line every INTERIM_SECONDS, never the same report twice."""
    from finemotion.cli import progress as progress_module

    clock = [0.0]
    monkeypatch.setattr(progress_module.time, "monotonic", lambda: clock[0])
    plain = io.StringIO()
    lines = PhaseProgress(stream=plain)
    lines(syn.Progress("geometry", done=1, total=1))
    for j in range(1, 21):  # 20 directions, 1 s each
        clock[0] += 1.0
        lines(syn.Progress("projection", cells=40, directions=j, done=j, total=20))
    lines(syn.Progress("solve", level=1, message="solving", done=0, total=3))
    clock[0] += 6.0
    lines(syn.Progress("solve", level=1, message="unsat", done=1, total=3))
    lines(syn.Progress("certify", level=1, done=0, total=1))
    lines.flush()
    written = plain.getvalue().splitlines()
    assert [w.split()[1] for w in written] == ["geometry"] + ["projection"] * 4 + ["solve", "certify"], written
    # The phase began at 1 s: interim lines at 6, 11 and 16 s, the last at its end.
    counts = [w.split()[w.split().index("s") + 1] for w in written[1:5]]
    assert counts == ["6/20", "11/20", "16/20", "20/20"], written
    assert "about 14 s left" in written[1] and "left" not in written[4]
    assert "proved: no strategy with 1 motion(s)" in written[5] and len(set(written)) == len(written)


def test_a_step_that_cannot_be_interrupted_is_not_started_past_the_limit():
    """``check(block=s)``: a step of ``s`` seconds that nothing can stop is refused when it
    would end more than half a second past the deadline, and allowed otherwise."""
    from finemotion.core.termination import OVERRUN_SECONDS, Stopped

    term = Termination.after(60.0)
    term.check(block=30.0)  # ends well before the deadline
    term.deadline = time.monotonic() + 1.0
    term.check(block=1.0 + OVERRUN_SECONDS / 2)  # ends within the allowed overrun
    with pytest.raises(Stopped) as stop:
        term.check(block=1.0 + 4 * OVERRUN_SECONDS)
    assert stop.value.reason.startswith("time limit of 60 s reached: stopped ") and not stop.value.cancelled
    assert "cannot be interrupted" in stop.value.reason
    Termination.never().check(block=1e9)  # no deadline: nothing to overrun


def test_the_polygonization_is_announced_with_an_estimate_that_grows_with_the_complex():
    """Before the one step of a complex that holds the interpreter, ``check`` gets its
    estimated length; a complex of more cells gets a longer estimate."""
    from finemotion.core.geometry import build_free_space
    from finemotion.core.projection import build_complex

    blocks = {}
    for teeth in (5, 60):
        _, task = parse_task_json(json.dumps(comb_task(teeth)), EMBEDDED_LIMITS)
        space = build_free_space(task)
        seen: list = []

        def check():
            seen.append(0.0)

        check.before_block = seen.append  # type: ignore[attr-defined]
        build_complex(space, -1.5707963267948966, task.eps_v, None, check=check)
        blocks[teeth] = [b for b in seen if b > 0]
    assert len(blocks[5]) == len(blocks[60]) == 1, blocks
    assert blocks[60][0] > 2 * blocks[5][0] > 0, blocks


def test_extraction_stops_when_its_condition_holds(monkeypatch):
    """Extraction (level skipping simulates hundreds of motions) calls its check:
    a condition that comes to hold while it runs ends the plan as TIMEOUT."""
    _, task = parse_task_json(json.dumps(example("lmt-fig17-sensing")))
    termination = Termination.never()
    real = syn._Durations.motion
    calls = []

    def motion(self, p, theta, e):
        calls.append(1)
        if len(calls) == 3:
            termination.deadline = time.monotonic() - 1.0
        return real(self, p, theta, e)

    monkeypatch.setattr(syn._Durations, "motion", motion)
    result = syn.synthesize(task, termination=termination, certify=False)
    assert result.status is model.PlanStatus.TIMEOUT and result.strategy is None, result.status
    assert len(calls) == 3, len(calls)
