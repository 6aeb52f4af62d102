"""Closed-loop runs in worlds sampled within the task's tolerances (finemotion.core.closedloop).

* Sampled worlds stay inside δ, ε_θ and the friction ranges, and hit their ends.
* A task without tolerances, and a nominal world, run exactly as a nominal
  simulation (same seed, same report).
* The placement offset biases every observation: fig17 planned for ε_c
  alone fails in worlds displaced by up to δ = 1 (the hole is 2 wide).
* A tilt or another friction turns slide into stick near the cone's edge,
  on a wall and in a corner.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from finemotion.cli.main import main
from finemotion.core import closedloop
from finemotion.core.closedloop import World, sample_world, simulate_strategy
from finemotion.core.geometry import CSurface, FreeSpace, build_free_space
from finemotion.core.simulate import DamperWorld
from finemotion.core.task import Obstacle, Task, Tolerances
from finemotion.executor import Executor
from finemotion.model import PlanStatus
from finemotion.taskmodel import parse_task_json

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
FIG17 = EXAMPLES / "lmt-fig17-sensing.json"
DELTA = 1.0  # fig17's hole is 2 wide and ε_c 0.6: with δ 1 the side of the hole is no longer known


def _with_tolerances(task: Task, delta: float, eps_t: float = 0.0, mu=None) -> Task:
    obstacles = task.obstacles
    if mu is not None:
        obstacles = tuple(dataclasses.replace(o, friction_min=mu[0], friction_max=mu[1]) for o in obstacles)
    return dataclasses.replace(task, obstacles=obstacles, tolerances=Tolerances(delta, eps_t))


@pytest.fixture(scope="module")
def fig17(planned):
    task, _, result = planned("lmt-fig17-sensing")
    assert result.status == PlanStatus.EXACT_SOLUTION
    return task, result.strategy


def _box(x0, y0, x1, y1):
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def test_sampled_worlds_stay_inside_the_tolerances_and_reach_their_ends():
    delta, eps_t = 0.05, 0.02
    task = Task(
        "two blocks",
        None,
        (Obstacle(_box(-2, -2, 0, -1), 0.3, 0.2, 0.4), Obstacle(_box(0.5, -2, 2, -1), 0.25)),
        (-2, -2, 2, 2),
        _box(-1, 0, 1, 1),
        _box(-1, -1, 0, -0.5),
        0.1,
        0.1,
        0.3,
        tolerances=Tolerances(delta, eps_t),
    )
    n_surf = 7
    worlds = [sample_world(task, n_surf, np.random.default_rng((seed, 1, 0))) for seed in range(3000)]
    radii = np.array([math.hypot(*w.offset) for w in worlds])
    mus = np.array([w.friction[0] for w in worlds])
    tilts = np.array([w.tilt for w in worlds]).ravel()
    assert np.all(radii <= delta * (1 + 1e-12))
    assert np.all((mus >= 0.2) & (mus <= 0.4))
    assert all(w.friction[1] == 0.25 for w in worlds)  # an exact friction stays exact
    assert np.all(np.abs(tilts) <= eps_t) and len(tilts) == 3000 * n_surf
    # The ends are hit, and so is the inside of every range.
    on_circle = np.isclose(radii, delta, rtol=1e-12, atol=0)
    assert 0.2 < on_circle.mean() < 0.4 and np.any(radii < 0.5 * delta)
    assert np.any(mus == 0.2) and np.any(mus == 0.4) and np.any((mus > 0.2) & (mus < 0.4))
    assert np.any(tilts == eps_t) and np.any(tilts == -eps_t) and np.any(np.abs(tilts) < eps_t)
    # The offset's direction is spread around the circle.
    angles = np.array([math.atan2(w.offset[1], w.offset[0]) for w in worlds])
    assert np.histogram(angles, bins=8, range=(-math.pi, math.pi))[0].min() > 200


def test_a_nominal_task_samples_no_world():
    task = Task(
        "t",
        None,
        (Obstacle(_box(-2, -2, 2, -1), 0.3),),
        (-2, -2, 2, 2),
        _box(-1, 0, 1, 1),
        _box(-1, -1, 0, -0.5),
        0.1,
        0.1,
        0.3,
    )
    w = sample_world(task, 4, np.random.default_rng(3))
    assert w.offset == (0.0, 0.0) and w.friction == (0.3,) and w.tilt == ()


def _key(report):
    return (
        report.runs,
        report.successes,
        report.mean_motions,
        report.mean_time,
        [(f.start, f.reason, f.history, f.positions) for f in report.failures],
    )


def test_a_nominal_world_runs_exactly_the_nominal_simulation(fig17):
    """The world stream is separate: tolerances present but the world nominal give the nominal report, draw for draw."""
    task, strategy = fig17
    nominal = simulate_strategy(task, strategy, Executor, 120, seed=11)
    tolerant = _with_tolerances(task, DELTA, 0.1, (0.1, 0.4))
    replayed = simulate_strategy(tolerant, strategy, Executor, 120, seed=11, world=World(friction=(0.25,)))
    assert _key(replayed) == _key(nominal)
    assert nominal.worlds == 1 and nominal.geometry == 0.0 and nominal.sensing == "mixed"
    # A sampled world changes the runs (so the comparison above can fail).
    sampled = simulate_strategy(tolerant, strategy, Executor, 120, seed=11)
    assert sampled.worlds == 120 and _key(sampled) != _key(nominal)


def test_nominal_contact_is_the_same_world():
    """with_contact with the nominal friction and zero tilt simulates exactly as the world it came from."""
    task = parse_task_json(FIG17.read_text())[1]
    space = build_free_space(task)
    base = DamperWorld(space)
    same = base.with_contact([s.friction for s in space.surfaces], [0.0] * len(space.surfaces))
    rng = np.random.default_rng(0)
    for _ in range(300):
        p = (float(rng.uniform(-10, 10)), float(rng.choice([0.0, -2.0, float(rng.uniform(0, 6))])))
        a = float(rng.uniform(0, 2 * math.pi))
        v = (math.cos(a), math.sin(a))
        out_a, out_b = base.step(p, v, 0.05), same.step(p, v, 0.05)
        assert np.array_equal(out_a[0], out_b[0]) and np.array_equal(out_a[1], out_b[1]) and out_a[2] == out_b[2]


def test_the_placement_offset_makes_a_strategy_planned_without_it_fail(fig17):
    task, strategy = fig17
    at_bound = simulate_strategy(task, strategy, Executor, 150, seed=2, sensing="at-bound")
    assert at_bound.successes == at_bound.runs == 150  # certified for ε_c: holds with every error at ε_c
    displaced = _with_tolerances(task, DELTA)
    report = simulate_strategy(displaced, strategy, Executor, 150, seed=2, sensing="at-bound")
    assert report.successes < report.runs
    assert report.geometry == DELTA and report.worlds == 150
    for f in report.failures:
        assert f.world is not None and 0 <= f.run < 150
        assert math.hypot(*f.world.offset) <= DELTA * (1 + 1e-12)
    # A failure is reproduced from the seed, world and all.
    again = simulate_strategy(displaced, strategy, Executor, 150, seed=2, sensing="at-bound")
    assert _key(again) == _key(report)
    assert [(f.run, f.world) for f in again.failures] == [(f.run, f.world) for f in report.failures]
    # Its world alone makes runs fail again: the offset is what breaks the strategy.
    worst = report.failures[0].world
    replay = simulate_strategy(displaced, strategy, Executor, 60, seed=5, sensing="at-bound", world=worst)
    assert replay.successes < replay.runs and replay.worlds == 1


def _loop(eps_c, sensing, seed=0):
    return SimpleNamespace(rng=np.random.default_rng(seed), task=SimpleNamespace(eps_c=eps_c), sensing=sensing)


@pytest.mark.parametrize("mode", list(closedloop.SENSING_MODES))
def test_every_observation_is_biased_by_the_offset_and_its_error_within_eps_c(mode):
    world = World(offset=(0.3, -0.4), sensing_direction=1.0)
    loop, run = _loop(0.2, mode), SimpleNamespace(world=world)
    pos = np.array([1.0, 2.0])
    errs = np.array([np.subtract(closedloop._observe(loop, run, pos), pos + world.offset) for _ in range(2000)])
    r = np.hypot(errs[:, 0], errs[:, 1])
    assert np.all(r <= 0.2 * (1 + 1e-12))
    if mode in ("at-bound", "adversarial"):
        assert np.allclose(r, 0.2, rtol=1e-12, atol=0)
    else:
        assert r.min() < 0.1
    directions = np.arctan2(errs[:, 1], errs[:, 0])
    if mode == "adversarial":
        assert np.allclose(directions, 1.0)
    else:
        assert np.ptp(directions) > 6.0


def test_an_unknown_sensing_mode_is_refused(fig17):
    task, strategy = fig17
    with pytest.raises(ValueError, match="sensing"):
        simulate_strategy(task, strategy, Executor, 1, sensing="gaussian")


# -- the stick decision near the cone's edge -----------------------------------

FLOOR = CSurface((0.0, 0.0), (5.0, 0.0), (0.0, 1.0), 0.1)  # φ = atan 0.1 = 0.0997 rad
WALL = CSurface((0.0, 5.0), (0.0, 0.0), (1.0, 0.0), 0.1)
#: 0.17 rad off the floor's inward normal, toward +x: just outside its friction cone.
V0 = (math.cos(-math.pi / 2 + 0.17), math.sin(-math.pi / 2 + 0.17))


def _mode(world, p):
    return world.step(p, V0, 0.05)[2].mode


@pytest.mark.parametrize("where", ["edge", "corner"])
def test_tilt_and_friction_change_sticking_near_the_cone_edge(where):
    surfaces = (FLOOR,) if where == "edge" else (FLOOR, WALL)
    p = (2.0, 0.0) if where == "edge" else (0.0, 0.0)
    world = DamperWorld(FreeSpace(None, (-1.0, -1.0, 6.0, 6.0), [], surfaces))
    rest = [0.0] * (len(surfaces) - 1)
    mus = [0.1] * len(surfaces)
    assert _mode(world, p) == "slide"
    assert _mode(world.with_contact(tilt=[0.1] + rest), p) == "stick"  # the cone turned toward v0
    assert _mode(world.with_contact(tilt=[0.06] + rest), p) == "slide"  # 0.17 - 0.06 > φ
    assert _mode(world.with_contact(tilt=[-0.1] + rest), p) == "slide"  # turned away
    assert _mode(world.with_contact(friction=[0.2] + mus[1:]), p) == "stick"  # atan 0.2 = 0.197 > 0.17
    # The tilted slide is slower: less of v0 lies outside the turned cone.
    v_nominal = world.step(p, V0, 0.05)[1]
    v_tilted = world.with_contact(tilt=[0.05] + rest).step(p, V0, 0.05)[1]
    assert 0 < v_tilted[0] < v_nominal[0]


def test_with_contact_refuses_bad_values():
    world = DamperWorld(FreeSpace(None, (-1.0, -1.0, 6.0, 6.0), [], (FLOOR,)))
    with pytest.raises(ValueError, match="friction"):
        world.with_contact(friction=[-0.1])
    with pytest.raises(ValueError, match="tilt"):
        world.with_contact(tilt=[0.1, 0.2])


def test_surface_obstacles_name_the_obstacle_behind_each_c_surface():
    task = Task(
        "two blocks",
        None,
        (Obstacle(_box(-2, -2, 0, -1), 0.3), Obstacle(_box(0.5, -2, 2, -1), 0.25)),
        (-2, -2, 2, 2),
        _box(-1, 0, 1, 1),
        _box(-1, -1, 0, -0.5),
        0.1,
        0.1,
        0.3,
    )
    space = build_free_space(task)
    owners = closedloop.surface_obstacles(task, space)
    for s, obs in zip(space.surfaces, owners):
        assert len(obs) == 1
        xs = (s.a[0] + s.b[0]) / 2
        assert obs[0] == (0 if xs <= 0 else 1)


# -- the CLI --------------------------------------------------------------------


def test_cli_states_what_was_sampled_and_each_failures_world(capsys, tmp_path, fig17):
    _, strategy = fig17
    doc = json.loads(FIG17.read_text())
    doc["tolerances"] = {"geometry": DELTA, "orientation": 0.05}
    task_path, strategy_path = tmp_path / "task.json", tmp_path / "strategy.json"
    task_path.write_text(json.dumps(doc))
    strategy_path.write_text(json.dumps(strategy.to_dict()))
    code = main(["--quiet", "simulate", str(task_path), str(strategy_path), "--runs", "60", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code != 0 and out["successes"] < out["runs"]
    assert out["sampled"]["sensing"] == "at-bound" and out["sampled"]["geometry"] == DELTA
    assert out["sampled"]["worlds"] == 60 and out["sampled"]["orientation"] == 0.05
    f = out["failures"][0]
    assert math.hypot(*f["world"]["offset"]) <= DELTA * (1 + 1e-12) and 0 <= f["run"] < 60
    assert len(f["world"]["tilt"]) > 0 and all(abs(t) <= 0.05 for t in f["world"]["tilt"])
    code = main(["simulate", str(task_path), str(strategy_path), "--runs", "60", "--sensing", "mixed"])
    text = capsys.readouterr().out
    assert "sensing mixed" in text and "60 world(s) within δ 1" in text and "world: offset (" in text
    code = main(["simulate", str(task_path), str(strategy_path), "--sensing", "gaussian"])
    assert code == 2 and "--sensing" in capsys.readouterr().err


@pytest.mark.parametrize("seed", range(20))
def test_nearest_rank_is_a_value_that_the_share_does_not_exceed(seed):
    """The worst-case figures of a report: against the definition, by brute force."""
    rng = np.random.default_rng(seed)
    values = list(rng.integers(1, 5, size=int(rng.integers(1, 300))).astype(float))
    for q in (0.5, 0.9, 0.99, 1.0):
        r = closedloop.nearest_rank(values, q)
        assert r in values
        # The smallest value v with #{x <= v} >= q n.
        ok = [v for v in sorted(set(values)) if sum(x <= v for x in values) >= q * len(values)]
        assert r == ok[0]
    assert closedloop.nearest_rank(values, 1.0) == max(values)
    with pytest.raises(ValueError, match="quantile"):
        closedloop.nearest_rank(values, 0.0)
