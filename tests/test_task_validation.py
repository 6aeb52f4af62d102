"""Task files: every reference example loads; every kind of bad input is rejected."""

import json
import math
from pathlib import Path

import pytest
from google.protobuf import json_format
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from finemotion.taskio import load_task, task_to_json
from finemotion.v1 import task_pb2
from finemotion.core import task as tm
from finemotion.taskmodel import (
    FieldViolation,
    Limits,
    TaskValidationError,
    parse_task_json,
    task_from_proto,
    validate_start_in_free_space,
    validate_task,
)

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
EXAMPLE_FILES = sorted(EXAMPLES.glob("*.json"))
FIG10 = EXAMPLES / "lmt-fig10-biased-search.json"


def fig10() -> task_pb2.Task:
    return json_format.Parse(FIG10.read_text(), task_pb2.Task())


def set_ring(polygon, coords):
    del polygon.points[:]
    for x, y in coords:
        polygon.points.add(x=x, y=y)


def square(x0=-1.0, y0=1.0, size=1.0):
    return [(x0, y0), (x0 + size, y0), (x0 + size, y0 + size), (x0, y0 + size)]


def rejected(msg, field, word, limits=Limits()):
    """Assert that ``field`` is reported with ``word`` in its reason."""
    violations = validate_task(msg, limits)
    reasons = [v.description for v in violations if v.field == field]
    assert reasons, f"no violation for {field}: {violations}"
    assert any(word.lower() in r.lower() for r in reasons), reasons
    with pytest.raises(TaskValidationError):
        task_from_proto(msg, limits)
    return violations


# --- the reference tasks -------------------------------------------------------------


def test_there_are_examples():
    assert len(EXAMPLE_FILES) >= 6


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.stem)
def test_example_loads_and_converts(path):
    msg, task = load_task(path)
    assert validate_task(msg) == []
    assert task.name == path.stem
    assert isinstance(task, tm.Task)
    assert len(task.start) >= 3 and len(task.goal) >= 3
    assert all(o.friction >= 0 for o in task.obstacles)
    # The canonical JSON form round-trips.
    again, task2 = parse_task_json(task_to_json(msg))
    assert again == msg and task2 == task


def test_fig10_values():
    _, task = load_task(FIG10)
    assert task.robot is None
    assert task.eps_v == 0.1
    assert task.eps_c == 0.5
    assert task.friction == 0.25
    assert task.workspace == (-10, -4, 10, 6)
    assert task.options.max_motions == 3
    # Options absent from the file take the documented defaults.
    assert task.options.directions == tm.DEFAULT_DIRECTIONS
    assert task.options.time_limit_seconds == tm.DEFAULT_TIME_LIMIT_SECONDS
    assert task.options.stop_speed_fraction == tm.DEFAULT_STOP_SPEED_FRACTION
    assert task.options.settle_time == tm.DEFAULT_SETTLE_TIME


def test_chamfered_peg_has_polygonal_robot():
    _, task = load_task(EXAMPLES / "chamfered-peg.json")
    assert task.robot == ((-0.9, 0.0), (0.9, 0.0), (0.9, 3.0), (-0.9, 3.0))
    assert task.obstacles[0].friction == 0.2


def test_obstacle_friction_overrides_task_friction():
    msg = fig10()
    msg.friction = 0.4
    extra = msg.obstacles.add()
    set_ring(extra, square(5, 3))
    task = task_from_proto(msg)
    assert task.obstacles[0].friction == 0.25  # its own
    assert task.obstacles[1].friction == 0.4  # inherited


def test_task_friction_may_be_absent_when_every_obstacle_has_its_own():
    msg = fig10()
    msg.ClearField("friction")
    task = task_from_proto(msg)
    assert task.friction == 0.0 and task.obstacles[0].friction == 0.25


def test_tolerances_resolve_per_obstacle_and_change_the_hash_only_when_present():
    msg = fig10()
    plain = task_from_proto(msg)
    assert not plain.has_tolerances and plain.sensing_bound == plain.eps_c
    msg.tolerances.geometry = 0.02
    msg.tolerances.orientation = 0.01
    msg.tolerances.friction_min = 0.2
    msg.tolerances.friction_max = 0.3
    extra = msg.obstacles.add(friction=0.5, friction_min=0.45)
    set_ring(extra, square(5, 3))
    msg.obstacles[1].friction_max = 0.6
    task = task_from_proto(msg)
    assert (task.obstacles[0].mu_min, task.obstacles[0].mu_max) == (0.2, 0.3)  # the task's range
    assert (task.obstacles[1].mu_min, task.obstacles[1].mu_max) == (0.45, 0.6)  # its own
    assert task.sensing_bound == pytest.approx(plain.eps_c + 0.02)
    assert task.has_tolerances
    msg.ClearField("tolerances")
    del msg.obstacles[1]
    assert tm.task_hash(task_from_proto(msg)) == tm.task_hash(plain)
    msg.tolerances.friction_max = 0.3
    assert tm.task_hash(task_from_proto(msg)) != tm.task_hash(plain)


@pytest.mark.parametrize(
    "field, value, word",
    [
        ("geometry", -0.1, "negative"),
        ("geometry", math.inf, "finite"),
        ("geometry", 1e6, "diagonal"),
        ("orientation", 0.5, "[0, 0.2]"),
        ("orientation", math.nan, "finite"),
        ("friction_min", 0.3, "contain the nominal"),
        ("friction_max", 0.2, "contain the nominal"),
        ("friction_max", -1.0, "negative"),
    ],
)
def test_bad_tolerances_are_rejected_naming_the_field(field, value, word):
    msg = fig10()
    setattr(msg.tolerances, field, value)
    rejected(msg, f"tolerances.{field}", word)


def test_an_obstacle_friction_range_must_contain_its_friction():
    msg = fig10()
    msg.obstacles[0].friction_max = 0.1
    rejected(msg, "obstacles[0].friction_max", "contain the nominal")


@pytest.mark.parametrize("value, word", [(11.0, "at most 10"), (-1.0, "positive")])
def test_an_acceleration_time_out_of_range_is_refused(value, word):
    msg = fig10()
    msg.options.acceleration_time = value
    rejected(msg, "options.acceleration_time", word)


def test_orientation_error_of_a_polygonal_part_is_refused_with_the_reason():
    msg = json_format.Parse((EXAMPLES / "chamfered-peg.json").read_text(), task_pb2.Task())
    msg.tolerances.orientation = 0.01
    rejected(msg, "tolerances.orientation", "polygonal robot")


def test_explicit_options_are_kept():
    msg = fig10()
    o = msg.options
    o.max_motions, o.directions, o.time_limit_seconds = 2, 144, 5.5
    o.stop_speed_fraction, o.settle_time, o.min_margin = 0.1, 0.5, 0.01
    assert task_from_proto(msg).options == tm.Options(2, 144, 5.5, 0.1, 0.5, 0.01)


def test_robot_need_not_contain_its_reference_point():
    msg = fig10()
    set_ring(msg.robot, square(2, 2))
    assert validate_task(msg) == []


# --- rejections: numbers -------------------------------------------------------------


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_coordinate(value):
    msg = fig10()
    msg.start.points[3].x = value
    rejected(msg, "start.points[3].x", "finite")


def test_non_finite_values_elsewhere():
    msg = fig10()
    msg.workspace.max.y = math.inf
    msg.obstacles[0].points[5].y = math.nan
    msg.uncertainty.position = math.nan
    msg.options.time_limit_seconds = math.inf
    violations = rejected(msg, "workspace.max.y", "finite")
    fields = {v.field for v in violations}
    assert {"obstacles[0].points[5].y", "uncertainty.position", "options.time_limit_seconds"} <= fields


def test_nan_from_json_is_rejected():
    text = FIG10.read_text().replace('"x": -6', '"x": "NaN"', 1)
    with pytest.raises(TaskValidationError) as err:
        parse_task_json(text)
    assert err.value.violations == [FieldViolation("start.points[0].x", "not a finite number (nan)")]


def test_coordinate_too_large():
    msg = fig10()
    msg.goal.points[1].x = 2e6
    rejected(msg, "goal.points[1].x", "times the task's length unit")


def _scaled(msg, k):
    out = task_pb2.Task()
    out.CopyFrom(msg)
    for ring in [out.start.points, out.goal.points] + [o.points for o in out.obstacles]:
        for p in ring:
            p.x, p.y = p.x * k, p.y * k
    for corner in (out.workspace.min, out.workspace.max):
        corner.x, corner.y = corner.x * k, corner.y * k
    out.uncertainty.position *= k
    return out


@pytest.mark.parametrize("k", [1e-5, 1e-3, 1e3, 1e5])
def test_coordinate_bound_is_relative_to_the_task_size(k):
    # The bound is 2**20 length units: the same far-off coordinate is refused
    # at every scale, and the task itself is accepted at every scale.
    assert validate_task(_scaled(fig10(), k)) == []
    far = fig10()
    far.goal.points[1].x = 2e6
    rejected(_scaled(far, k), "goal.points[1].x", "times the task's length unit")


def test_translated_far_from_the_origin_is_accepted_within_the_bound():
    msg = fig10()
    for ring in [msg.start.points, msg.goal.points] + [o.points for o in msg.obstacles]:
        for p in ring:
            p.x += 1e6
    msg.workspace.min.x += 1e6
    msg.workspace.max.x += 1e6
    assert validate_task(msg) == []


def test_floating_range_is_bounded():
    msg = fig10()
    msg.workspace.max.x = 1e31
    rejected(msg, "workspace.max.x", "supported range")


# --- rejections: polygons ------------------------------------------------------------


def test_fewer_than_three_points():
    msg = fig10()
    set_ring(msg.goal, [(0, 0), (1, 0)])
    rejected(msg, "goal.points", "at least 3")


def test_empty_robot_is_not_a_point_robot():
    msg = fig10()
    msg.robot.SetInParent()
    rejected(msg, "robot.points", "at least 3")


def test_repeated_consecutive_vertex():
    msg = fig10()
    set_ring(msg.obstacles[0], [(0, 0), (1, 0), (1, 0), (1, 1)])
    rejected(msg, "obstacles[0].points[2]", "repeats")


def test_explicitly_closed_ring():
    msg = fig10()
    set_ring(msg.start, square() + [square()[0]])
    rejected(msg, "start.points[4]", "first vertex")


def test_zero_area_polygon():
    msg = fig10()
    set_ring(msg.start, [(-5, 1), (-4, 1), (-3, 1)])
    rejected(msg, "start.points", "degenerate")


def test_self_intersecting_polygon():
    msg = fig10()
    set_ring(msg.obstacles[0], [(0, 1), (1, 2), (1, 1), (0, 2)])  # a bow tie
    rejected(msg, "obstacles[0].points", "self-intersection")


def test_self_touching_ring():
    msg = fig10()
    set_ring(msg.robot, [(0, 0), (2, 0), (2, 2), (1, 0), (0, 2)])
    rejected(msg, "robot.points", "not simple")


def test_too_many_vertices_in_one_polygon():
    msg = fig10()
    rejected(msg, "obstacles[0].points", "too many vertices", Limits(max_vertices_per_polygon=6))


def test_too_many_vertices_in_total():
    msg = fig10()
    rejected(msg, "task", "too many vertices", Limits(max_total_vertices=12))


def test_too_many_obstacles():
    msg = fig10()
    set_ring(msg.obstacles.add(), square(5, 3))
    rejected(msg, "obstacles", "too many obstacles", Limits(max_obstacles=1))


# --- rejections: workspace, start and goal -------------------------------------------


def test_workspace_min_not_below_max():
    msg = fig10()
    msg.workspace.min.x = 10
    rejected(msg, "workspace", "less than")


def test_workspace_required():
    msg = fig10()
    msg.ClearField("workspace")
    rejected(msg, "workspace", "required")


def test_workspace_corner_required():
    msg = fig10()
    msg.workspace.ClearField("max")
    rejected(msg, "workspace.max", "required")


def test_goal_outside_workspace():
    msg = fig10()
    set_ring(msg.goal, square(20, 20))
    rejected(msg, "goal", "empty")


def test_goal_only_touching_workspace():
    msg = fig10()
    set_ring(msg.goal, square(10, 0))
    rejected(msg, "goal", "empty")


def test_start_outside_workspace():
    msg = fig10()
    set_ring(msg.start, square(-30, 0))
    rejected(msg, "start", "outside the workspace")


@pytest.mark.parametrize("field", ["start", "goal"])
def test_start_and_goal_required(field):
    msg = fig10()
    msg.ClearField(field)
    rejected(msg, field, "required")


def free_space_of(task):
    xmin, ymin, xmax, ymax = task.workspace
    free = box(xmin, ymin, xmax, ymax)
    for obstacle in task.obstacles:
        free = free.difference(Polygon(obstacle.points))
    return free


def test_start_in_free_space_hook():
    _, task = load_task(FIG10)
    free = free_space_of(task)
    assert validate_start_in_free_space(task, free) == []
    # Resting on the top surface: meets the closed free space on a segment.
    touching = tm.Task(**{**task.__dict__, "start": tuple(square(-6, -1, 1))})
    assert validate_start_in_free_space(touching, free) == []
    buried = tm.Task(**{**task.__dict__, "start": tuple(square(-6, -3)), "goal": tuple(square(5, -3))})
    assert validate_start_in_free_space(buried, free) == [
        FieldViolation(
            "start", "start region does not meet free space (it lies inside obstacles or outside the workspace)"
        ),
        FieldViolation("goal", "goal does not meet free space"),
    ]


# --- rejections: friction and uncertainty --------------------------------------------


@pytest.mark.parametrize("value, word", [(-0.1, "negative"), (150.0, "large"), (math.nan, "finite")])
def test_bad_task_friction(value, word):
    msg = fig10()
    msg.friction = value
    rejected(msg, "friction", word)


@pytest.mark.parametrize("value, word", [(-1.0, "negative"), (101.0, "large"), (math.inf, "finite")])
def test_bad_obstacle_friction(value, word):
    msg = fig10()
    msg.obstacles[0].friction = value
    rejected(msg, "obstacles[0].friction", word)


def test_friction_required_when_an_obstacle_has_none():
    msg = fig10()
    msg.ClearField("friction")
    msg.obstacles[0].ClearField("friction")
    rejected(msg, "friction", "required")


def test_uncertainty_required():
    msg = fig10()
    msg.ClearField("uncertainty")
    rejected(msg, "uncertainty", "required")


def test_perfect_sensing_and_control_are_allowed():
    msg = fig10()
    msg.uncertainty.Clear()
    msg.uncertainty.SetInParent()
    task = task_from_proto(msg)
    assert task.eps_c == 0.0 and task.eps_v == 0.0


def test_negative_position_uncertainty():
    msg = fig10()
    msg.uncertainty.position = -0.5
    rejected(msg, "uncertainty.position", "negative")


def test_position_uncertainty_larger_than_workspace():
    msg = fig10()
    msg.uncertainty.position = 23.0  # the diagonal is sqrt(20^2 + 10^2) = 22.4
    rejected(msg, "uncertainty.position", "diagonal")


def test_negative_velocity_angle():
    msg = fig10()
    msg.uncertainty.velocity_angle = -0.1
    rejected(msg, "uncertainty.velocity_angle", "negative")


@pytest.mark.parametrize("value", [math.pi / 2, 2.0])
def test_velocity_cone_too_wide(value):
    msg = fig10()
    msg.uncertainty.velocity_angle = value
    rejected(msg, "uncertainty.velocity_angle", "progress direction")


# --- rejections: options -------------------------------------------------------------


@pytest.mark.parametrize(
    "name, value, word",
    [
        ("max_motions", -1, "between 1"),
        ("max_motions", 9, "between 1 and 8"),
        ("directions", 3, "between 4"),
        ("directions", -5, "between 4"),
        ("directions", 721, "720"),
        ("time_limit_seconds", -1.0, "positive"),
        ("time_limit_seconds", 601.0, "at most 600"),
        ("stop_speed_fraction", 1.0, "between 0 and 1"),
        ("stop_speed_fraction", -0.1, "between 0 and 1"),
        ("settle_time", -0.2, "positive"),
        ("min_margin", -0.01, "[0, pi)"),
        ("min_margin", math.nan, "finite"),
        ("acceleration_time", -0.1, "positive"),
        ("acceleration_time", math.inf, "finite"),
        ("time_constant", -0.1, "negative"),
        ("time_constant", math.nan, "finite"),
    ],
)
def test_bad_option(name, value, word):
    msg = fig10()
    setattr(msg.options, name, value)
    rejected(msg, f"options.{name}", word)


# --- all at once, and JSON-level errors ----------------------------------------------


def test_all_violations_are_collected():
    msg = fig10()
    msg.start.points[0].y = math.nan
    set_ring(msg.goal, [(0, 0), (1, 0)])
    msg.uncertainty.velocity_angle = 3.0
    msg.options.directions = 2
    fields = [v.field for v in validate_task(msg)]
    assert fields == ["start.points[0].y", "goal.points", "uncertainty.velocity_angle", "options.directions"]
    with pytest.raises(TaskValidationError) as err:
        task_from_proto(msg)
    assert isinstance(err.value, ValueError)
    assert len(err.value.violations) == 4
    assert "\n  goal.points: a polygon needs at least 3 points, got 2" in str(err.value)


def test_invalid_json_reports_line_and_column():
    with pytest.raises(TaskValidationError) as err:
        parse_task_json('{\n  "name": "x",\n  "start": }\n')
    (v,) = err.value.violations
    assert v.field == "task" and "line 3 column 12" in v.description


def test_unknown_field_is_an_error():
    data = json.loads(FIG10.read_text())
    data["options"]["maxMotion"] = 2  # misspelt: must not silently default
    with pytest.raises(TaskValidationError) as err:
        parse_task_json(json.dumps(data))
    (v,) = err.value.violations
    assert v.field == "options.max_motion" and 'no field named "maxMotion"' in v.description


def test_wrongly_typed_field_is_named():
    data = json.loads(FIG10.read_text())
    data["obstacles"][0]["points"][2]["y"] = "high"
    with pytest.raises(TaskValidationError) as err:
        parse_task_json(json.dumps(data))
    (v,) = err.value.violations
    assert v.field == "obstacles[0].points[2].y" and "float" in v.description


def test_top_level_must_be_an_object():
    with pytest.raises(TaskValidationError) as err:
        parse_task_json("[]")
    assert err.value.violations[0].field == "task"


def test_unreadable_file(tmp_path):
    missing = tmp_path / "missing.json"
    with pytest.raises(TaskValidationError) as err:
        load_task(missing)
    (v,) = err.value.violations
    assert v.field == "task" and v.description.startswith("cannot read file:")
    assert str(missing) in str(err.value)


def test_invalid_file_names_its_path(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"name": }')
    with pytest.raises(TaskValidationError) as err:
        load_task(path)
    assert str(path) in str(err.value) and "line 1 column 10" in str(err.value)


# --- properties ----------------------------------------------------------------------


@st.composite
def convex_polygons(draw):
    """Strictly convex polygons: vertices on a circle at distinct whole degrees."""
    degrees = draw(st.lists(st.integers(0, 359), min_size=3, max_size=40, unique=True))
    # Inside the fig10 workspace (-10..10, -4..6) whatever the arc drawn.
    cx = draw(st.floats(-8, 8))
    cy = draw(st.floats(-2, 4))
    r = draw(st.floats(0.05, 1.9))
    pts = [(cx + r * math.cos(math.radians(d)), cy + r * math.sin(math.radians(d))) for d in sorted(degrees)]
    # Vertices may crowd into a narrow arc: a thin sliver, still a valid polygon.
    if draw(st.booleans()):
        pts.reverse()  # either orientation is accepted
    return pts


@settings(max_examples=200, deadline=None)
@given(convex_polygons())
def test_convex_polygons_are_accepted(pts):
    msg = fig10()
    set_ring(msg.start, pts)
    set_ring(msg.robot, pts)
    assert validate_task(msg) == []
    task = task_from_proto(msg)
    assert task.start == tuple(pts)


@settings(max_examples=200, deadline=None)
@given(convex_polygons(), st.data())
def test_a_nan_coordinate_is_always_named(pts, data):
    i = data.draw(st.integers(0, len(pts) - 1))
    axis = data.draw(st.sampled_from(["x", "y"]))
    target = data.draw(st.sampled_from(["start", "goal", "robot", "obstacles[0]"]))
    msg = fig10()
    polygon = msg.obstacles[0] if target == "obstacles[0]" else getattr(msg, target)
    set_ring(polygon, pts)
    setattr(polygon.points[i], axis, math.nan)
    violations = validate_task(msg)
    assert FieldViolation(f"{target}.points[{i}].{axis}", "not a finite number (nan)") in violations
    with pytest.raises(TaskValidationError):
        task_from_proto(msg)


# --- declared dynamics ----------------------------------------------------------------

#: The time constant of a part that needs 5.6 ms to reach 5 % of the commanded speed.
TAU_5_6_MS = 0.0056 / -math.log(0.95)


def test_acceleration_and_time_constant_are_kept():
    msg = fig10()
    assert task_from_proto(msg).options.acceleration_time == tm.DEFAULT_ACCELERATION_TIME
    assert task_from_proto(msg).options.time_constant == 0.0
    msg.options.acceleration_time, msg.options.time_constant = 0.3, TAU_5_6_MS
    o = task_from_proto(msg).options
    assert (o.acceleration_time, o.time_constant) == (0.3, TAU_5_6_MS)


def test_threshold_time_is_the_first_order_rise_time():
    t_s = tm.threshold_time(TAU_5_6_MS, 0.05)
    assert t_s == pytest.approx(0.0056, rel=1e-12)
    # At t_s the first-order response has reached the threshold exactly.
    assert 1 - math.exp(-t_s / TAU_5_6_MS) == pytest.approx(0.05, rel=1e-12)


def test_settle_time_shorter_than_the_dynamics_is_rejected():
    """The rigid-body case: settleTime 0.002 s for a part that needs 5.6 ms to reach the threshold."""
    msg = fig10()
    msg.options.time_constant = TAU_5_6_MS
    assert validate_task(msg) == []  # the defaults (0.1 s, 0.2 s) are long enough
    msg.options.settle_time = 0.002
    violations = rejected(msg, "options.settle_time", "too short")
    assert [v.field for v in violations] == ["options.settle_time"]
    assert "t_s" in violations[0].description and "0.0056" in violations[0].description
    # At the margin (2 t_s) it is accepted, just below it is not.
    msg.options.settle_time = 2 * 0.0056 * (1 + 1e-9)
    assert validate_task(msg) == []
    msg.options.settle_time = 2 * 0.0056 * (1 - 1e-6)
    rejected(msg, "options.settle_time", "too short")


def test_acceleration_time_shorter_than_the_dynamics_is_rejected():
    msg = fig10()
    msg.options.time_constant = TAU_5_6_MS
    msg.options.acceleration_time = 0.01  # below 2 t_s = 11.2 ms
    violations = rejected(msg, "options.acceleration_time", "too short")
    assert [v.field for v in violations] == ["options.acceleration_time"]
    # A heavier part: the default acceleration time itself is too short, and said to be the default.
    msg.options.acceleration_time = 0.0
    msg.options.time_constant = 1.0  # t_s = 51 ms at the default threshold
    violations = rejected(msg, "options.acceleration_time", "(the default)")
    # The threshold is the task's: a higher one needs longer.
    msg = fig10()
    msg.options.time_constant = TAU_5_6_MS
    msg.options.acceleration_time = 0.02
    assert validate_task(msg) == []
    msg.options.stop_speed_fraction = 0.2
    rejected(msg, "options.acceleration_time", "too short")
    # Without a declared time constant nothing is checked against dynamics.
    msg.options.time_constant = 0.0
    assert validate_task(msg) == []
