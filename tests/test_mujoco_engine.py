"""The closed loop in MuJoCo (finemotion/mujoco_engine.py, docs/mujoco.md).

* One motion against a wall sticks or slides as the built-in simulator says,
  for commands inside and outside the friction cone (away from its edge,
  where the soft contact's creep may decide either way), and ends where it
  does; a polygon part (the chamfered peg) drops into its hole as there.
* The fixtures of a point part are the obstacles eroded by the sphere's
  radius: the sphere's centre rests on the C-surface, not a radius off it.
* A reference strategy (LMT Fig. 15) succeeds in every run of a few, in the
  CLI's side-by-side table and through SimulateStrategy.
* SimulateStrategyRequest.engine is validated: an unknown engine, or MuJoCo
  on a server without it, is INVALID_ARGUMENT naming the field.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import grpc
import pytest
import shapely
from shapely.geometry import Point, Polygon
from shapely.ops import unary_union

from finemotion import Planner, PlannerError, engines
from finemotion.core import closedloop
from finemotion.core.closedloop import World, simulate_strategy
from finemotion.core.geometry import build_free_space
from finemotion.core.simulate import DamperWorld, constant, simulate_motion
from finemotion.core.task import Obstacle, Task
from finemotion.executor import Executor
from finemotion.model import PlanStatus
from finemotion.taskmodel import parse_task_json

mujoco_engine = pytest.importorskip(
    "finemotion.mujoco_engine",
    reason='MuJoCo is not installed: pip install "finemotion[mujoco]" (make venv installs it)',
)

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
MU = 0.25
PHI = math.atan(MU)


def _box(x0, y0, x1, y1):
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def _floor_and_wall(robot=None) -> Task:
    """A floor (top at y = 0) and a wall on its right (x >= 4), both of friction MU, workspace 20 x 10."""
    return Task(
        "floor and wall",
        robot,
        (Obstacle(_box(-10, -4, 10, 0), MU), Obstacle(_box(4, 0, 10, 6), MU)),
        (-10, -4, 10, 6),
        _box(-1, 1, 1, 2),
        _box(3, 0, 4, 1),
        0.1,
        0.1,
        MU,
    )


@pytest.mark.parametrize(
    "off,expect",
    [
        (0.0, "stick"),
        (PHI - 0.1, "stick"),
        (-(PHI - 0.1), "stick"),
        (PHI + 0.1, "slide"),
        (PHI + 0.6, "slide"),
    ],
    ids=["normal", "inside-right", "inside-left", "outside", "far-outside"],
)
def test_one_motion_against_a_wall_sticks_or_slides_as_the_builtin_simulator_says(off, expect):
    task = _floor_and_wall()
    space = build_free_space(task)
    side = 20.0
    theta = -math.pi / 2 + off  # off the floor's inward normal by `off`
    start = (2.0, 1.0)
    ours = simulate_motion(space, start, theta, 0.0, constant(0.0))
    motion = mujoco_engine.MujocoMotion(task, 0.01)
    theirs = motion(None, start, theta, 0.0, constant(0.0))
    assert ours.status == theirs.status == "stopped", (ours, theirs)
    # A stick ends where the part lands; a slide ends in the corner with the wall at x = 4.
    landing = start[0] + start[1] * math.tan(off)
    wanted = (landing, 0.0) if expect == "stick" else (4.0, 0.0)
    assert math.dist(ours.position, wanted) < 1e-6, ours
    # The same end within the damper's lag and the soft contact's penetration.
    assert math.dist(theirs.position, ours.position) < 1e-3 * side, (theirs.position, ours.position)
    assert abs(theirs.position[1]) <= motion.contact_allowance
    assert theirs.time == pytest.approx(ours.time, rel=0.05, abs=0.05)


def test_a_sampled_friction_turns_stick_into_slide_as_in_the_builtin_simulator():
    # Inside the nominal cone (μ 0.25) but outside that of μ 0.05: the run's world decides.
    task = _floor_and_wall()
    space = build_free_space(task)
    theta, start = -math.pi / 2 + PHI - 0.1, (2.0, 1.0)
    world = World(friction=(0.05, 0.05))
    damper = closedloop._world_contact(
        SimpleNamespace(
            task=task, world=DamperWorld(space), surface_obstacles=closedloop.surface_obstacles(task, space)
        ),
        world,
    )
    motion = mujoco_engine.MujocoMotion(task, 0.01)
    for w, contact, wanted_x in ((None, DamperWorld(space), 2.0 + math.tan(PHI - 0.1)), (world, damper, 4.0)):
        ours = simulate_motion(contact, start, theta, 0.0, constant(0.0))
        theirs = motion(w, start, theta, 0.0, constant(0.0))
        assert ours.position[0] == pytest.approx(wanted_x, abs=1e-6)
        assert theirs.position[0] == pytest.approx(wanted_x, abs=0.02), (w, theirs.position)


def test_a_point_part_rests_on_the_c_surface_not_a_radius_off_it():
    task = _floor_and_wall()
    radius = mujoco_engine.point_radius(task)
    assert radius == pytest.approx(mujoco_engine.POINT_RADIUS_REL * 20.0)
    pieces = mujoco_engine.fixture_pieces(task, radius)
    fixtures = unary_union([Polygon(p) for _, p in pieces])
    # The floor's top offset down by the radius, the wall's face left by it ...
    assert fixtures.covers(Point(0.0, -radius)) and not fixtures.covers(Point(0.0, -0.99 * radius))
    assert fixtures.covers(Point(4.0 + radius, 3.0)) and not fixtures.covers(Point(4.0 + 0.99 * radius, 3.0))
    # ... and no gap where the wall stands on the floor (the union is eroded, not each obstacle).
    assert fixtures.covers(Point(5.0, 0.0))
    assert {i for i, _ in pieces} == {0, 1}
    motion = mujoco_engine.MujocoMotion(task, 0.01)
    out = motion(None, (0.0, 1.0), -math.pi / 2, 0.0, constant(0.0))
    assert abs(out.position[1]) <= motion.contact_allowance < 0.1 * radius, out.position
    # An obstacle thinner than the sphere is refused, named.
    thin = Task(
        "thin", None, (Obstacle(_box(-1, 0, 1, radius / 2), MU),), task.workspace, task.start, task.goal, 0.1, 0.1, MU
    )
    with pytest.raises(ValueError, match=r"obstacles\[0\]"):
        mujoco_engine.fixture_pieces(thin, radius)


def test_the_fixtures_are_convex_pieces_that_tile_the_eroded_obstacles():
    from tests.service_helpers import comb_task

    task = parse_task_json(json.dumps(comb_task(12)))[1]  # a non-convex obstacle with many reflex corners
    for radius in (0.0, mujoco_engine.point_radius(task)):
        pieces = mujoco_engine.fixture_pieces(task, radius)
        polys = [Polygon(p) for _, p in pieces]
        assert all(p.convex_hull.area - p.area <= 1e-9 * max(1.0, p.area) for p in polys)
        assert sum(p.area for p in polys) == pytest.approx(unary_union(polys).area)  # no overlaps
        union = unary_union([Polygon(o.points) for o in task.obstacles])
        wanted = union.buffer(-radius, join_style="mitre", mitre_limit=10.0) if radius else union
        assert unary_union(polys).symmetric_difference(wanted).area <= 1e-9 * wanted.area
        assert len(polys) < len(shapely.constrained_delaunay_triangles(wanted).geoms)  # triangles merged


def test_the_chamfered_peg_drops_into_its_hole_as_in_the_builtin_simulator():
    task = parse_task_json((EXAMPLES / "chamfered-peg.json").read_text())[1]
    assert task.robot is not None  # a polygon part: its own shape against the obstacle
    space = build_free_space(task)
    for x in (-0.6, 0.0, 0.6):  # across the start region: the chamfers funnel every start into the hole
        ours = simulate_motion(space, (x, 1.0), -math.pi / 2, task.eps_v, constant(task.eps_v))
        theirs = mujoco_engine.MujocoMotion(task, 0.01)(None, (x, 1.0), -math.pi / 2, task.eps_v, constant(task.eps_v))
        assert ours.status == theirs.status == "stopped"
        assert math.dist(ours.position, theirs.position) < 0.02, (x, ours.position, theirs.position)
        assert Polygon(task.goal).covers(Point(theirs.position)), theirs.position


@pytest.fixture(scope="module")
def fig15(planned):
    path = EXAMPLES / "lmt-fig15-history.json"
    task, _, result = planned(path.stem)
    assert result.status == PlanStatus.EXACT_SOLUTION
    return path, task, result.strategy


def test_a_reference_strategy_succeeds_in_mujoco_as_in_the_builtin_simulator(fig15):
    _, task, strategy = fig15
    space = build_free_space(task)
    kw = dict(seed=3, space=space, sensing="at-bound")
    builtin = simulate_strategy(task, strategy, Executor, 6, **kw)
    ours = simulate_strategy(task, strategy, Executor, 6, engine=engines.factory("mujoco"), **kw)
    assert (builtin.engine, ours.engine) == ("builtin", "mujoco")
    assert builtin.successes == builtin.runs == 6
    assert ours.successes == ours.runs == 6, [f.reason for f in ours.failures]
    assert any("penetration at rest" in n and "EXCEEDS" not in n for n in ours.engine_notes), ours.engine_notes


def test_the_cli_prints_both_engines_in_one_table(fig15, tmp_path, capsys):
    from finemotion.cli.main import main

    path, _, strategy = fig15
    s = tmp_path / "s.json"
    s.write_text(json.dumps(strategy.to_dict()))
    assert main(["simulate", str(path), str(s), "--engine", "mujoco", "-n", "4", "--quiet", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = {e["engine"]: e for e in doc["engines"]}
    assert set(rows) == {"builtin", "mujoco"}
    assert all(r["runs"] == r["successes"] == 4 for r in rows.values()), rows
    assert main(["simulate", str(path), str(s), "--engine", "mujoco", "-n", "1", "--quiet"]) == 0
    text = capsys.readouterr().out
    table = [line.split() for line in text.splitlines() if line.split()[:1] in (["builtin"], ["mujoco"])]
    assert [r[0] for r in table] == ["builtin", "mujoco"] and all(r[1] == r[2] == "1" for r in table), text


def test_the_cli_refuses_mujoco_where_it_is_not_installed(fig15, tmp_path, capsys, monkeypatch):
    from finemotion.cli.main import main

    path, _, strategy = fig15
    s = tmp_path / "s.json"
    s.write_text(json.dumps(strategy.to_dict()))
    monkeypatch.setattr(engines, "_installed", lambda module: False)
    assert main(["simulate", str(path), str(s), "--engine", "mujoco", "-n", "2", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--engine mujoco: MuJoCo is not installed" in err and "Traceback" not in err, err


def _with_thin_plate(task: dict) -> dict:
    """``task`` (JSON) with a plate 0.015 thick far from the part's way: thinner than a point part's sphere (0.01)."""
    plate = [{"x": -9, "y": 5}, {"x": -8, "y": 5}, {"x": -8, "y": 5.015}, {"x": -9, "y": 5.015}]
    return dict(task, obstacles=task["obstacles"] + [{"points": plate}])


def test_a_task_mujoco_cannot_model_is_a_clear_error_naming_the_obstacle(fig15, tmp_path, capsys):
    from finemotion.cli.main import main

    path, _, strategy = fig15
    task = _with_thin_plate(json.loads(path.read_text()))
    t, s = tmp_path / "t.json", tmp_path / "s.json"
    t.write_text(json.dumps(task))
    s.write_text(json.dumps(strategy.to_dict()))
    assert main(["simulate", str(t), str(s), "--engine", "mujoco", "-n", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "obstacles[1]: narrower than twice the point part's radius" in err and "Traceback" not in err, err


@pytest.fixture
def server():
    from finemotion.service.limits import ServiceConfig
    from finemotion.service.server import create_server

    srv, port = create_server(0, config=ServiceConfig(workers=1))
    yield f"127.0.0.1:{port}"
    srv.stop(0).wait()


def test_the_engine_field_is_validated_and_mujoco_runs_through_the_service(
    fig15, server, monkeypatch, tmp_path, capsys
):
    from finemotion.cli.main import main

    path, _, strategy = fig15
    task = json.loads(path.read_text())
    with Planner(server, timeout=120) as p:
        with pytest.raises(PlannerError) as info:
            p.simulate(task, strategy, runs=2, engine="ode")
        assert info.value.code == grpc.StatusCode.INVALID_ARGUMENT
        fields = {v.field: v.description for v in info.value.violations}
        assert "unknown engine 'ode'" in fields.get("engine", ""), fields
        report = p.simulate(task, strategy, runs=3, engine="mujoco")
        assert report.runs == report.successes == 3, report
    # The CLI sends one request per engine and prints the same table.
    s = tmp_path / "s.json"
    s.write_text(json.dumps(strategy.to_dict()))
    assert main(["simulate", str(path), str(s), "--engine", "mujoco", "-n", "2", "--server", server, "--json"]) == 0
    rows = {e["engine"]: e for e in json.loads(capsys.readouterr().out)["engines"]}
    assert rows.keys() == {"builtin", "mujoco"} and all(r["successes"] == 2 for r in rows.values()), rows
    with Planner(server, timeout=120) as p:
        # A task the engine cannot model is the client's error, named.
        with pytest.raises(PlannerError) as info:
            p.simulate(_with_thin_plate(task), strategy, runs=1, engine="mujoco")
        assert info.value.code == grpc.StatusCode.INVALID_ARGUMENT
        fields = {v.field: v.description for v in info.value.violations}
        assert "narrower than twice" in fields.get("task.obstacles[1]", ""), fields
        # A server without MuJoCo refuses it, naming the field, before any run.
        monkeypatch.setattr(engines, "_installed", lambda module: False)
        with pytest.raises(PlannerError) as info:
            p.simulate(task, strategy, runs=2, engine="mujoco")
        assert info.value.code == grpc.StatusCode.INVALID_ARGUMENT
        fields = {v.field: v.description for v in info.value.violations}
        assert "MuJoCo is not installed" in fields.get("engine", "") and "on this server" in fields["engine"], fields
