"""Command line (finemotion.cli.main), pictures (finemotion.cli.render) and the demo (finemotion.cli.demo)."""

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from shapely.geometry import Point

from finemotion.cli import main as cli
from finemotion.cli.demo import demo_fig10
from finemotion.cli.main import EXIT_INFEASIBLE, EXIT_INTERNAL, EXIT_INVALID, EXIT_OK, EXIT_TIME_LIMIT, main

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
FIG10 = str(EXAMPLES / "lmt-fig10-biased-search.json")
FIG11 = str(EXAMPLES / "lmt-fig11-two-motions.json")
STICKY = str(EXAMPLES / "infeasible-sticky.json")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def is_png(path: Path) -> bool:
    return path.is_file() and path.stat().st_size > 1000 and path.read_bytes()[:8] == PNG_MAGIC


def is_svg(path: Path) -> bool:
    return path.is_file() and b"<svg" in path.read_bytes()[:2000]


def fig10_json() -> dict:
    return json.loads(Path(FIG10).read_text())


def write_task(tmp_path, data, name="task.json") -> str:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return str(path)


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# --- preimage --------------------------------------------------------------------------


def test_preimage_covering_direction(capsys):
    code, out, err = run(capsys, "preimage", FIG10, "--direction", "-50")
    assert code == EXIT_OK, err
    assert "start covered     yes" in out
    assert "strong pre-image" in out and "weak pre-image" in out


def test_preimage_json(capsys):
    code, out, _ = run(capsys, "preimage", FIG10, "--direction", "-50", "--json")
    assert code == EXIT_OK
    result = json.loads(out)
    assert result["covers_start"] is True
    assert result["task"] == "lmt-fig10-biased-search"
    assert result["direction_deg"] == pytest.approx(-50)
    assert 0 < result["strong_area"] <= result["weak_area"]
    assert result["start_area"] == pytest.approx(6.0)


def test_preimage_straight_down_does_not_cover(capsys):
    code, out, _ = run(capsys, "preimage", FIG10, "-d", "-90", "--json")
    assert code == EXIT_OK  # a query, answered: the pre-image does not cover the start
    assert json.loads(out)["covers_start"] is False


def test_preimage_png(capsys, tmp_path):
    png = tmp_path / "pre.png"
    code, out, err = run(capsys, "preimage", FIG10, "--direction", "-50", "--png", str(png), "--trajectories", "4")
    assert code == EXIT_OK, err
    assert is_png(png)
    assert str(png) in out


def test_preimage_svg(capsys, tmp_path):
    svg = tmp_path / "sub" / "pre.svg"
    code, _, err = run(capsys, "preimage", FIG10, "--direction", "-50", "--png", str(svg), "--trajectories", "0")
    assert code == EXIT_OK, err
    assert is_svg(svg)


# --- sweep -----------------------------------------------------------------------------


def test_sweep_fig10(capsys):
    code, out, err = run(capsys, "sweep", FIG10, "--directions", "36")
    assert code == EXIT_OK, err
    assert "certifying intervals" in out
    assert out.count("\n") > 36
    assert "sweep: directions: 36/36" in err  # progress on stderr


def test_sweep_json_intervals_lie_down_right(capsys):
    code, out, _ = run(capsys, "sweep", FIG10, "-n", "72", "--json", "-q")
    assert code == EXIT_OK
    result = json.loads(out)
    assert len(result["points"]) == 72
    phi = math.degrees(math.atan(0.25))
    eps = math.degrees(0.1)
    assert result["intervals_deg"]
    for lo, hi in result["intervals_deg"]:
        assert -90 + phi + eps < lo <= hi < -phi - eps
    assert -90 + phi + eps < result["best_direction_deg"] < -phi - eps


def test_sweep_quiet_has_no_progress(capsys):
    code, _, err = run(capsys, "sweep", FIG10, "-n", "8", "--quiet")
    assert err == ""


def test_sweep_png(capsys, tmp_path):
    png = tmp_path / "sweep.png"
    code, _, err = run(capsys, "sweep", FIG10, "-n", "24", "--png", str(png), "--trajectories", "3", "-q")
    assert code == EXIT_OK, err
    assert is_png(png)


def test_sweep_infeasible_exit_3(capsys, tmp_path):
    png = tmp_path / "sticky.png"
    code, out, _ = run(capsys, "sweep", STICKY, "-n", "24", "-q", "--png", str(png), "--trajectories", "0")
    assert code == EXIT_INFEASIBLE
    assert "no sampled direction certifies" in out
    assert is_png(png)


def test_sweep_time_limit_exit_4(capsys):
    code, _, err = run(capsys, "sweep", FIG10, "-n", "72", "--time-limit", "1e-9", "-q")
    assert code == EXIT_TIME_LIMIT
    assert "time limit" in err


# --- render ----------------------------------------------------------------------------


@pytest.mark.parametrize("task", [FIG10, FIG11], ids=["fig10", "fig11"])
def test_render_png(capsys, tmp_path, task):
    png = tmp_path / "task.png"
    code, out, err = run(capsys, "render", task, "-o", str(png))
    assert code == EXIT_OK, err
    assert is_png(png)
    assert out.strip() == str(png)


def test_render_svg_with_direction(capsys, tmp_path):
    svg = tmp_path / "task.svg"
    code, _, err = run(capsys, "render", FIG10, "-o", str(svg), "--direction", "-45")
    assert code == EXIT_OK, err
    assert is_svg(svg)


def test_render_rejects_other_formats(capsys, tmp_path):
    code, _, err = run(capsys, "render", FIG10, "-o", str(tmp_path / "x.pdf"))
    assert code == EXIT_INVALID
    assert ".png or .svg" in err


def test_unwritable_picture_is_invalid_input(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    code, _, err = run(capsys, "render", FIG10, "-o", str(blocker / "x.png"))
    assert code == EXIT_INVALID
    assert "cannot write picture" in err


# --- invalid input: exit 2 naming the field --------------------------------------------


def test_missing_file(capsys, tmp_path):
    missing = str(tmp_path / "nope.json")
    code, out, err = run(capsys, "preimage", missing, "--direction", "0")
    assert code == EXIT_INVALID
    assert f"error: invalid task {missing}: task: cannot read file" in err
    assert "Traceback" not in err and out == ""


def test_broken_json(capsys, tmp_path):
    path = write_task(tmp_path, '{"name": "x", "start": ')
    code, _, err = run(capsys, "sweep", path)
    assert code == EXIT_INVALID
    assert "task: invalid JSON" in err


def test_nan_coordinate(capsys, tmp_path):
    data = fig10_json()
    data["start"]["points"][1]["x"] = "NaN"
    code, _, err = run(capsys, "preimage", write_task(tmp_path, data), "--direction", "-50")
    assert code == EXIT_INVALID
    assert "start.points[1].x" in err and "finite" in err


def test_velocity_angle_out_of_range(capsys, tmp_path):
    data = fig10_json()
    data["uncertainty"]["velocityAngle"] = 2.0
    path = write_task(tmp_path, data)
    code, _, err = run(capsys, "render", path, "-o", str(tmp_path / "x.png"))
    assert code == EXIT_INVALID
    assert err.startswith(f"error: invalid task {path}: uncertainty.velocity_angle: ")
    assert not (tmp_path / "x.png").exists()


def test_start_inside_obstacle(capsys, tmp_path):
    data = fig10_json()
    data["start"]["points"] = [{"x": -6, "y": -3}, {"x": -2, "y": -3}, {"x": -2, "y": -1}, {"x": -6, "y": -1}]
    code, _, err = run(capsys, "sweep", write_task(tmp_path, data), "-n", "8")
    assert code == EXIT_INVALID
    assert ": start: " in err and "free space" in err


def test_every_violation_is_reported(capsys, tmp_path):
    data = fig10_json()
    data["uncertainty"]["velocityAngle"] = -1
    data["friction"] = -0.5
    code, _, err = run(capsys, "preimage", write_task(tmp_path, data), "-d", "0")
    assert code == EXIT_INVALID
    assert "uncertainty.velocity_angle" in err and "friction" in err
    assert len([line for line in err.splitlines() if line.startswith("error: ")]) >= 2


@pytest.mark.parametrize(
    "argv, word",
    [
        (["preimage", FIG10, "--direction", "nan"], "finite"),
        (["preimage", FIG10], "--direction"),
        (["sweep", FIG10, "--directions", "0"], "between"),
        (["sweep", FIG10, "--time-limit", "-1"], "positive"),
        (["frobnicate", FIG10], "invalid choice"),
        ([], "COMMAND"),
    ],
)
def test_bad_arguments(capsys, argv, word):
    code, _, err = run(capsys, *argv)
    assert code == EXIT_INVALID
    assert word in err


def test_help(capsys):
    code, out, _ = run(capsys, "--help")
    assert code == EXIT_OK
    for name in ("preimage", "sweep", "render"):
        assert name in out


# --- option values: one definition, shared with the service ------------------------------


@pytest.mark.parametrize(
    "argv,message",
    [
        (["serve", "--port", "65536"], "argument --port: must be between 0 and 65535, got 65536"),
        (["serve", "--port", "http"], "argument --port: not a port number: 'http'"),
        (["serve", "--workers", "0"], "argument --workers: must be at least 1, got 0"),
        (["serve", "--grace", "inf"], "argument --grace: must be a finite number >= 0, got 'inf'"),
        (["serve", "--request-memory", "lots"], "argument --request-memory: not a byte count"),
        (["sweep", FIG10, "-n", "0"], "argument --directions/-n: must be between 1 and 3600, got 0"),
        (["sweep", FIG10, "--time-limit", "-1"], "argument --time-limit: must be positive, got '-1'"),
        (["plan", FIG10, "-o", "x.json", "--timeout", "0"], "argument --timeout: must be positive, got '0'"),
        (["preimage", FIG10, "-d", "nan"], "argument --direction/-d: not a finite number: 'nan'"),
        (["simulate", FIG10, "s.json", "--runs", "x"], "argument --runs/-n: not an integer: 'x'"),
    ],
)
def test_bad_option_values_exit_2_naming_the_option(capsys, argv, message):
    code = cli.main(argv)
    assert code == EXIT_INVALID
    assert message in capsys.readouterr().err


def test_the_cli_and_the_server_check_option_values_with_the_same_functions():
    from finemotion.service import argtypes, server

    def types(parser):
        return {a.dest: a.type for a in parser._actions if a.type is not None}

    sub = next(a for a in cli.build_parser()._actions if a.dest == "command").choices
    serve = argparse.ArgumentParser()
    server.add_arguments(serve)
    assert types(sub["serve"]) == types(serve)
    assert types(serve)["port"] is argtypes.port and types(serve)["workers"] is argtypes.positive_int
    assert types(sub["sweep"])["time_limit"] is argtypes.positive_float
    assert types(sub["plan"])["timeout"] is argtypes.positive_float
    assert types(sub["preimage"])["direction"] is argtypes.finite_float


# --- internal errors -------------------------------------------------------------------


def test_internal_error_without_traceback(capsys, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("kaboom")

    monkeypatch.setattr(cli, "preimage", boom)  # the core's function, as the CLI imported it
    code, _, err = run(capsys, "preimage", FIG10, "-d", "-50")
    assert code == EXIT_INTERNAL
    assert "internal error: RuntimeError: kaboom" in err
    assert "Traceback" not in err and "--debug" in err

    code, _, err = run(capsys, "preimage", FIG10, "-d", "-50", "--debug")
    assert code == EXIT_INTERNAL
    assert "Traceback" in err and "kaboom" in err


def test_subcommands_are_registered_once():
    assert {"preimage", "sweep", "render"} <= set(cli._COMMANDS)


def test_module_runs_as_a_program(tmp_path):
    png = tmp_path / "t.png"
    proc = subprocess.run(
        [sys.executable, "-m", "finemotion.cli.main", "render", FIG10, "-o", str(png)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert is_png(png)
    proc = subprocess.run(
        [sys.executable, "-m", "finemotion.cli.main", "preimage", str(tmp_path / "missing.json"), "-d", "0"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == EXIT_INVALID and "cannot read file" in proc.stderr


# --- rendering helpers -----------------------------------------------------------------


def test_render_functions_on_an_axes(tmp_path):
    from matplotlib.figure import Figure
    from shapely.geometry import Polygon

    from finemotion.cli.render import render_preimage, render_task, render_trajectories
    from finemotion.taskio import load_task
    from finemotion.core.geometry import build_free_space
    from finemotion.core.projection import preimage

    _, task = load_task(FIG10)
    space = build_free_space(task)
    fig = Figure()
    ax = fig.add_subplot()
    render_task(ax, task, space)
    render_preimage(ax, preimage(space, Polygon(task.goal), -0.9, task.eps_v))
    counts = render_trajectories(ax, [[(-4, 1), (-1, 0), (1, -2)], [(0, 0)], []])
    assert counts == (0, 0, 2)
    assert ax.get_aspect() == 1.0
    fig.savefig(tmp_path / "axes.png")
    assert is_png(tmp_path / "axes.png")


# --- demo ------------------------------------------------------------------------------


def test_demo_fig10(tmp_path):
    result = demo_fig10(tmp_path, stream=False)
    assert is_png(Path(result["png"]))
    assert Path(result["png"]).parent == tmp_path
    lo_bound, hi_bound = result["bound_deg"]
    phi = math.degrees(math.atan(0.25))
    assert lo_bound == pytest.approx(-90 + phi + math.degrees(0.1))
    assert hi_bound == pytest.approx(-phi - math.degrees(0.1))
    assert result["intervals_deg"]
    for lo, hi in result["intervals_deg"]:
        assert lo_bound < lo <= hi < hi_bound
    assert result["inside"] is True
    assert result["side"] == "down-right"
    assert result["best_covers"] is True
    assert lo_bound < result["best_direction_deg"] < hi_bound
    assert result["directions"] == 180


def test_demo_main(tmp_path, capsys, monkeypatch):
    from finemotion.cli import demo

    # The Fig. 17 part is test_cli_plan.py::test_demo_fig17's: here only what main hands it.
    handed = {}

    def fig17(out_dir, runs, seed):
        handed.update(out_dir=out_dir, runs=runs)
        return {"strategy_file": "fig17.json", "certified": True, "successes": runs, "runs": runs}

    monkeypatch.setattr(demo, "demo_fig17", fig17)
    code = demo.main(["--out-dir", str(tmp_path), "--directions", "36", "--runs", "20"])
    out, _ = capsys.readouterr()
    assert code == 0 and handed == {"out_dir": str(tmp_path), "runs": 20}
    assert "down-right" in out and "inside that range: yes" in out
    assert str(tmp_path / "fig10-preimage.png") in out
    assert is_png(tmp_path / "fig10-preimage.png")


# --- simulated trajectories ------------------------------------------------------------


def test_module_doctests():
    import doctest

    import finemotion.cli.render
    import finemotion.cli.trajectories

    for module in (finemotion.cli.render, finemotion.cli.trajectories):
        result = doctest.testmod(module)
        assert result.attempted > 0 and result.failed == 0, module.__name__


def test_sample_points_in_areas_and_on_lines():
    import numpy as np
    from shapely.geometry import LineString, MultiLineString, box

    from finemotion.cli.trajectories import sample_points

    rng = np.random.default_rng(1)
    region = box(0, 0, 1, 1).difference(box(0.2, 0.2, 0.8, 0.8))
    pts = sample_points(region, 50, rng)
    assert len(pts) == 50 and all(region.buffer(1e-12).contains(Point(p)) for p in pts)
    line = MultiLineString([LineString([(0, 0), (1, 0)]), LineString([(5, 5), (5, 6)])])
    pts = sample_points(line, 20, rng)
    assert len(pts) == 20 and all(line.distance(Point(p)) < 1e-9 for p in pts)
    assert sample_points(box(0, 0, 1, 1).intersection(box(2, 2, 3, 3)), 5, rng) == []


def test_simulated_trajectories_of_a_certifying_direction_reach_the_goal():
    from shapely.geometry import Polygon

    from finemotion.taskio import load_task
    from finemotion.cli.trajectories import simulate_trajectories, simulator_available, summarize
    from finemotion.core.geometry import build_free_space

    if not simulator_available():
        pytest.skip("no simulator")
    _, task = load_task(FIG10)
    space = build_free_space(task)
    start = Polygon(task.start).intersection(space.region)
    runs = simulate_trajectories(
        space,
        start,
        Polygon(task.goal),
        math.radians(-50),
        task.eps_v,
        12,
        seed=3,
        stop_speed_fraction=task.options.stop_speed_fraction,
        settle_time=task.options.settle_time,
    )
    assert len(runs) == 12
    assert len({r.history for r in runs}) >= 10  # mixed error histories
    assert all(r.success for r in runs), summarize(runs)
    assert all(start.buffer(1e-9).covers(Point(r.start)) for r in runs)
    assert summarize(runs) == "12 simulated: 12 reached the goal"


def test_pictures_without_a_simulator(capsys, tmp_path, monkeypatch):
    import finemotion.cli.trajectories as traj

    def unavailable():
        raise traj.SimulatorUnavailable("no simulator (test)")

    monkeypatch.setattr(traj, "_simulator", unavailable)
    png = tmp_path / "p.png"
    code, out, err = run(capsys, "preimage", FIG10, "-d", "-50", "--png", str(png))
    assert code == EXIT_OK
    assert is_png(png)
    assert "no simulated trajectories" in err
    result = demo_fig10(tmp_path, stream=False, directions=24)
    assert result["n_trajectories"] == 0 and is_png(Path(result["png"]))


def test_pictures_without_the_plot_extra_name_it(monkeypatch, capsys, tmp_path):
    # matplotlib is the `plot` extra: a picture asked for without it is a clear
    # error naming the extra (exit 2), never a traceback.
    import sys as _sys

    import finemotion.cli

    monkeypatch.setitem(_sys.modules, "matplotlib", None)
    monkeypatch.setitem(_sys.modules, "finemotion.cli.render", None)
    monkeypatch.delattr(finemotion.cli, "render", raising=False)  # imported by an earlier test
    code = cli.main(["render", FIG10, "-o", str(tmp_path / "t.png")])
    err = capsys.readouterr().err
    assert code == EXIT_INVALID and "finemotion[plot]" in err, err
    assert not (tmp_path / "t.png").exists()
