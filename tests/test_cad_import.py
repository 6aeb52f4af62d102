"""``finemotion import`` (finemotion/cad.py, finemotion/cli/cadimport.py) and ``render -o TASK.dxf``.

The chamfered peg-in-hole is drawn twice, as a DXF made here with ezdxf
(separate LINE and ARC entities joined into one fixture outline, the part
an LWPOLYLINE away from the origin with a POINT at its reference point) and
as the hand-written ``examples/chamfered-peg.svg``; both import to tasks
that plan to the strategy of the hand-written
``finemotion/examples/chamfered-peg.json``.  The flattening's conservatism
is checked against a dense sampling of the drawn curves.
"""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

import pytest
from google.protobuf import json_format
from shapely.geometry import Point, Polygon

ezdxf = pytest.importorskip("ezdxf")
pytest.importorskip("svgelements")

from finemotion import cad  # noqa: E402
from finemotion.cli.main import EXIT_INVALID, EXIT_OK, main  # noqa: E402
from finemotion.core.mechanics import wrap  # noqa: E402
from finemotion.core.synthesis import synthesize  # noqa: E402
from finemotion.taskio import load_task  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "finemotion" / "examples" / "chamfered-peg.json"
SVG = ROOT / "examples" / "chamfered-peg.svg"
LAYERS = ["--part", "PEG", "--fixtures", "FIXTURE", "--goal", "GOAL", "--start", "START"]

#: Where the DXF draws the part (its reference point, marked by a POINT).
PART_AT = (3.0, 8.0)
#: The fixture's rounded outer bottom corners (outside the workspace).
CORNER_RADIUS = 0.5


def peg_dxf(path: Path, scale: float = 1.0, insunits: int = 5, drop: int | None = None, extra=None) -> Path:
    """The reference task drawn in DXF: coordinates times ``scale``, ``$INSUNITS`` ``insunits``.

    The fixture is ten LINEs and two ARCs (its outer bottom corners rounded);
    ``drop`` deletes one of the fixture's entities (an open outline).
    """
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = insunits
    msp = doc.modelspace()

    def s(x, y):
        return (scale * x, scale * y)

    fix = {"layer": "FIXTURE"}
    r = CORNER_RADIUS
    pts = [
        (10, -4 + r),
        (10, 0),
        (1.6, 0),
        (1, -0.6),
        (1, -2),
        (-1, -2),
        (-1, -0.6),
        (-1.6, 0),
        (-10, 0),
        (-10, -4 + r),
    ]
    entities = [msp.add_line(s(*a), s(*b), dxfattribs=fix) for a, b in zip(pts, pts[1:])]
    entities.append(msp.add_arc(s(-10 + r, -4 + r), scale * r, 180, 270, dxfattribs=fix))
    entities.append(msp.add_line(s(-10 + r, -4), s(10 - r, -4), dxfattribs=fix))
    entities.append(msp.add_arc(s(10 - r, -4 + r), scale * r, 270, 360, dxfattribs=fix))
    px, py = PART_AT
    part = [(-0.9, 0), (0.9, 0), (0.9, 3), (-0.9, 3)]
    msp.add_lwpolyline([s(px + x, py + y) for x, y in part], close=True, dxfattribs={"layer": "PEG"})
    msp.add_point(s(px, py), dxfattribs={"layer": "PEG"})
    start = [(-0.6, 0.5), (0.6, 0.5), (0.6, 1.0), (-0.6, 1.0)]
    goal = [(-0.2, -2.2), (0.2, -2.2), (0.2, -1.9), (-0.2, -1.9)]
    msp.add_lwpolyline([s(*p) for p in start], close=True, dxfattribs={"layer": "START"})
    msp.add_lwpolyline([s(*p) for p in goal], close=True, dxfattribs={"layer": "GOAL"})
    msp.add_text("chamfered peg", dxfattribs={"layer": "FIXTURE"})  # an annotation: skipped
    if extra is not None:
        extra(msp, s)
    if drop is not None:
        msp.delete_entity(entities[drop])
    doc.saveas(path)
    return path


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def import_task(capsys, drawing, out: Path, *extra):
    code, _, err = run(capsys, "import", drawing, *extra, "--template", REFERENCE, "-o", out)
    assert code == EXIT_OK, err
    return load_task(out)


def signature(result):
    """Status, motion count and, level by level, each policy region's command and predicate."""
    levels = [
        [(p.direction, p.predicate.kind, p.predicate.speed_threshold, p.done) for p in lv.policy]
        for lv in result.strategy.levels
    ]
    return result.status, result.motions, levels


@pytest.fixture(scope="module")
def reference_plan(planned):
    _, _, result = planned(REFERENCE.stem)
    assert result.certified, result.reason
    return signature(result)


def assert_same_strategy(task, reference, angle_tol: float):
    result = synthesize(task)
    assert result.certified, result.certification_detail or result.reason
    status, motions, levels = signature(result)
    ref_status, ref_motions, ref_levels = reference
    assert (status, motions) == (ref_status, ref_motions)
    assert len(levels) == len(ref_levels)
    for got, want in zip(levels, ref_levels):
        assert len(got) == len(want)
        for (theta, kind, speed, done), (theta0, kind0, speed0, done0) in zip(got, want):
            assert abs(wrap(theta - theta0)) <= angle_tol, (theta, theta0)
            assert (kind, speed, done) == (kind0, speed0, done0)


def _angle_tol(msg) -> float:
    """Commands equal within the chordal tolerance: the angle the task's
    geometry tolerance subtends over the task's length unit (workspace side / 16)."""
    side = max(msg.workspace.max.x - msg.workspace.min.x, msg.workspace.max.y - msg.workspace.min.y)
    return msg.tolerances.geometry / (side / 16)


# --- the chamfered peg, from DXF and from SVG --------------------------------------------


def test_dxf_drawing_plans_to_the_reference_strategy(tmp_path, capsys, reference_plan):
    msg, task = import_task(capsys, peg_dxf(tmp_path / "peg.dxf"), tmp_path / "peg.json", *LAYERS)
    ref_msg, ref = load_task(REFERENCE)
    # The part in its own frame (the POINT: the drawing's coordinates minus the
    # reference point's, rounded once), start and goal exactly as typed.
    assert len(task.robot) == len(ref.robot)
    for p, q in zip(task.robot, ref.robot):
        assert p == pytest.approx(q, abs=1e-14)
    assert task.start == ref.start and task.goal == ref.goal
    assert task.workspace == ref.workspace and task.eps_c == ref.eps_c and task.friction == ref.friction
    # The flattened fixture contains the drawn one: the reference's straight
    # edges and every point of the two arcs.
    fixture = Polygon(task.obstacles[0].points)
    r = CORNER_RADIUS
    for cx, cy, a0 in ((-10 + r, -4 + r, math.pi), (10 - r, -4 + r, 1.5 * math.pi)):
        for k in range(2001):
            t = a0 + (math.pi / 2) * k / 2000
            assert fixture.buffer(1e-12).contains(Point(cx + r * math.cos(t), cy + r * math.sin(t)))
    drawn = Polygon(ref.obstacles[0].points).difference(fixture)  # only the corners cut off by the arcs
    assert drawn.area == pytest.approx((1 - math.pi / 4) * r * r * 2, rel=1e-2)
    # The geometric tolerance covers the chordal deviation, which is within the chordal tolerance.
    size = math.hypot(20, 15)  # the drawing's bounding box: x -10..10, y -4..11
    assert 0 < msg.tolerances.geometry <= cad.DEFAULT_CHORD_TOL_RELATIVE * size
    assert_same_strategy(task, reference_plan, _angle_tol(msg))


def test_svg_drawing_plans_to_the_reference_strategy(tmp_path, capsys, reference_plan):
    names = ["--part", "peg", "--fixtures", "fixtures", "--goal", "goal", "--start", "start"]
    msg, task = import_task(capsys, SVG, tmp_path / "svg.json", *names, "--units", "cm")
    _, ref = load_task(REFERENCE)
    # mm user units to cm, y flipped: the same numbers as the hand-typed file.
    assert sorted(task.robot) == sorted(ref.robot)
    assert sorted(task.start) == sorted(ref.start) and sorted(task.goal) == sorted(ref.goal)
    assert set(ref.obstacles[0].points) - {(-10, -4), (10, -4)} <= set(task.obstacles[0].points)
    # The two arcs round the corners off (not the long way round).
    cut = Polygon(ref.obstacles[0].points).difference(Polygon(task.obstacles[0].points))
    assert cut.area == pytest.approx((1 - math.pi / 4) * CORNER_RADIUS**2 * 2, rel=1e-2)
    assert Polygon(task.obstacles[0].points).difference(Polygon(ref.obstacles[0].points)).area < 1e-12
    assert_same_strategy(task, reference_plan, _angle_tol(msg))


# --- units -----------------------------------------------------------------------------


def _geometry(msg) -> dict:
    return {f: json_format.MessageToDict(getattr(msg, f)) for f in ("robot", "start", "goal", "tolerances")} | {
        "obstacles": [json_format.MessageToDict(o) for o in msg.obstacles]
    }


def test_a_mm_drawing_gives_the_same_task_as_the_cm_one(tmp_path, capsys):
    cm, _ = import_task(capsys, peg_dxf(tmp_path / "cm.dxf"), tmp_path / "cm.json", *LAYERS)
    mm, _ = import_task(
        capsys, peg_dxf(tmp_path / "mm.dxf", scale=10, insunits=4), tmp_path / "mm.json", *LAYERS, "--units", "cm"
    )
    # The same doubles (x / 10 is one correctly rounded division), so the same answer.
    assert _geometry(mm) == _geometry(cm)
    # In mm (with the template in mm: lengths of the template are in the output
    # unit) the task is the cm one times ten, the chordal tolerance relative to the drawing.
    data = json.loads(REFERENCE.read_text())
    for corner in ("min", "max"):
        data["workspace"][corner] = {k: 10 * v for k, v in data["workspace"][corner].items()}
    data["uncertainty"]["position"] *= 10
    (tmp_path / "mm-template.json").write_text(json.dumps(data))
    code, _, err = run(
        capsys,
        "import",
        tmp_path / "mm.dxf",
        *LAYERS,
        "--template",
        tmp_path / "mm-template.json",
        "-o",
        tmp_path / "mm-mm.json",
    )
    assert code == EXIT_OK, err
    mm_out, _ = load_task(tmp_path / "mm-mm.json")
    for a, b in zip(mm_out.obstacles[0].points, cm.obstacles[0].points):
        assert (a.x, a.y) == pytest.approx((10 * b.x, 10 * b.y), rel=1e-12, abs=1e-12)
    assert mm_out.tolerances.geometry == pytest.approx(10 * cm.tolerances.geometry, rel=1e-9)
    # Inches: 1 in = 2.54 cm exactly.
    inch, _ = import_task(
        capsys, peg_dxf(tmp_path / "in.dxf", scale=1 / 2.54, insunits=1), tmp_path / "in.json", *LAYERS, "--units", "cm"
    )
    for a, b in zip(inch.goal.points, cm.goal.points):
        assert (a.x, a.y) == pytest.approx((b.x, b.y), rel=1e-12, abs=1e-12)


def test_the_part_reference_from_the_command_line(tmp_path, capsys):
    # The SVG's part moved 50 mm right and 20 mm up (user units, y down), the reference given.
    text = SVG.read_text().replace('<rect id="peg" x="-9" y="-30"', '<rect id="peg" x="41" y="-50"')
    (tmp_path / "moved.svg").write_text(text)
    names = ["--part", "peg", "--fixtures", "fixtures", "--goal", "goal", "--units", "cm"]
    msg, task = import_task(capsys, tmp_path / "moved.svg", tmp_path / "m.json", *names, "--part-reference", "50,-20")
    _, ref = load_task(REFERENCE)
    for p, q in zip(sorted(task.robot), sorted(ref.robot)):
        assert p == pytest.approx(q, abs=1e-14)  # the drawing's coordinates minus the reference's, rounded once
    # With a POINT on the part's layer the flag is a contradiction.
    code, _, err = run(
        capsys,
        "import",
        peg_dxf(tmp_path / "p.dxf"),
        *LAYERS,
        "--part-reference",
        "0,0",
        "--template",
        REFERENCE,
        "-o",
        tmp_path / "x.json",
    )
    assert code == EXIT_INVALID and "contradicts" in err, err


def test_a_drawing_without_units_is_refused_unless_its_unit_is_given(tmp_path, capsys):
    path = peg_dxf(tmp_path / "unitless.dxf", insunits=0)
    code, _, err = run(capsys, "import", path, *LAYERS, "--template", REFERENCE, "-o", tmp_path / "x.json")
    assert code == EXIT_INVALID and "states no unit" in err and "--drawing-units" in err, err
    assert not (tmp_path / "x.json").exists()
    msg, _ = import_task(capsys, path, tmp_path / "x.json", *LAYERS, "--drawing-units", "cm")
    assert len(msg.obstacles) == 1
    # A stated unit is not overridden.
    code, _, err = run(
        capsys,
        "import",
        peg_dxf(tmp_path / "mm.dxf", insunits=4),
        *LAYERS,
        "--drawing-units",
        "cm",
        "--template",
        REFERENCE,
        "-o",
        tmp_path / "y.json",
    )
    assert code == EXIT_INVALID and "contradicts" in err, err
    # An SVG whose width is in px (or has no unit) states no physical size either.
    text = SVG.read_text().replace('width="200mm" height="100mm"', 'width="200" height="100"')
    (tmp_path / "px.svg").write_text(text)
    names = ["--part", "peg", "--fixtures", "fixtures", "--goal", "goal"]
    code, _, err = run(
        capsys, "import", tmp_path / "px.svg", *names, "--template", REFERENCE, "-o", tmp_path / "z.json"
    )
    assert code == EXIT_INVALID and "states no unit" in err, err


# --- broken drawings ---------------------------------------------------------------------


def test_an_open_outline_names_the_entities_at_the_gap(tmp_path, capsys):
    doc = ezdxf.readfile(peg_dxf(tmp_path / "full.dxf"))
    lines = [e for e in doc.modelspace() if e.dxf.layer == "FIXTURE" and e.dxftype() == "LINE"]
    neighbours = {lines[2].dxf.handle, lines[4].dxf.handle}  # the lines on either side of lines[3]
    path = peg_dxf(tmp_path / "open.dxf", drop=3)
    code, out, err = run(capsys, "import", path, *LAYERS, "--template", REFERENCE, "-o", tmp_path / "x.json")
    assert code == EXIT_INVALID, err
    assert "open outline" in err and "layer 'FIXTURE'" in err and "Traceback" not in err
    named = set(re.findall(r"handle (\w+)", err))
    assert named == neighbours, err
    assert "(1, -0.6)" in err and "(1, -2)" in err


def test_a_self_crossing_outline_names_its_entity(tmp_path, capsys):
    def bow_tie(msp, s):
        e = msp.add_lwpolyline([s(-3, 4), s(-2, 5), s(-2, 4), s(-3, 5)], close=True, dxfattribs={"layer": "GOAL2"})
        bow_tie.handle = e.dxf.handle

    path = peg_dxf(tmp_path / "bow.dxf", extra=bow_tie)
    argv = ["--part", "PEG", "--fixtures", "FIXTURE", "--goal", "GOAL2", "--start", "START"]
    code, _, err = run(capsys, "import", path, *argv, "--template", REFERENCE, "-o", tmp_path / "x.json")
    assert code == EXIT_INVALID and "not simple" in err, err
    assert f"handle {bow_tie.handle}" in err and "layer 'GOAL2'" in err and "(-2.5, 4.5)" in err


def test_a_branching_outline_and_a_missing_layer_are_named(tmp_path, capsys):
    def spur(msp, s):
        spur.handle = msp.add_line(s(1.6, 0), s(1.6, 2), dxfattribs={"layer": "FIXTURE"}).dxf.handle

    path = peg_dxf(tmp_path / "spur.dxf", extra=spur)
    code, _, err = run(capsys, "import", path, *LAYERS, "--template", REFERENCE, "-o", tmp_path / "x.json")
    assert code == EXIT_INVALID and f"handle {spur.handle}" in err, err
    assert "branching outline" in err or "open outline" in err
    argv = ["--part", "PEG", "--fixtures", "FIXTURES", "--goal", "GOAL"]
    code, _, err = run(
        capsys, "import", peg_dxf(tmp_path / "ok.dxf"), *argv, "--template", REFERENCE, "-o", tmp_path / "x.json"
    )
    assert code == EXIT_INVALID and "layer 'FIXTURES'" in err and "FIXTURE" in err.split("has:")[-1], err


def test_an_open_svg_path_names_its_id(tmp_path, capsys):
    text = SVG.read_text().replace("A 5 5 0 0 0 100 35 Z", "A 5 5 0 0 0 100 35")
    text = text.replace("M 100 35 L 100 0", "M 100 34 L 100 0")
    (tmp_path / "open.svg").write_text(text)
    names = ["--part", "peg", "--fixtures", "fixtures", "--goal", "goal"]
    code, _, err = run(
        capsys, "import", tmp_path / "open.svg", *names, "--template", REFERENCE, "-o", tmp_path / "x.json"
    )
    assert code == EXIT_INVALID and "open outline" in err and "id='block'" in err, err


def test_an_invalid_task_is_reported_by_the_task_validation(tmp_path, capsys):
    # A goal drawn inside the fixture: the task validation's own message.
    def buried(msp, s):
        msp.add_lwpolyline([s(-5, -3), s(-4, -3), s(-4, -2), s(-5, -2)], close=True, dxfattribs={"layer": "BURIED"})

    path = peg_dxf(tmp_path / "buried.dxf", extra=buried)
    argv = ["--part", "PEG", "--fixtures", "FIXTURE", "--goal", "BURIED", "--start", "START"]
    code, _, err = run(capsys, "import", path, *argv, "--template", REFERENCE, "-o", tmp_path / "x.json")
    assert code == EXIT_INVALID and "goal" in err and "free space" in err, err
    assert not (tmp_path / "x.json").exists()


# --- the geometric tolerance ---------------------------------------------------------------


def test_the_geometry_tolerance_is_raised_or_the_import_refused(tmp_path, capsys):
    path = peg_dxf(tmp_path / "peg.dxf")
    code, _, err = run(
        capsys, "import", path, *LAYERS, "--template", REFERENCE, "-o", tmp_path / "x.json", "--keep-geometry-tolerance"
    )
    assert code == EXIT_INVALID and "tolerances.geometry" in err, err
    # A finer chordal tolerance: a smaller deviation, still covered.
    coarse, _ = import_task(capsys, path, tmp_path / "a.json", *LAYERS, "--chord-tol", "0.01")
    fine, _ = import_task(capsys, path, tmp_path / "b.json", *LAYERS, "--chord-tol", "0.0003")
    assert 0 < fine.tolerances.geometry <= 3e-4 < coarse.tolerances.geometry <= 0.01
    assert len(fine.obstacles[0].points) > len(coarse.obstacles[0].points)
    # A template tolerance that already covers it is kept.
    data = json.loads(REFERENCE.read_text())
    data["tolerances"] = {"geometry": 0.02}
    (tmp_path / "t.json").write_text(json.dumps(data))
    code, _, err = run(
        capsys,
        "import",
        path,
        *LAYERS,
        "--template",
        tmp_path / "t.json",
        "-o",
        tmp_path / "c.json",
        "--chord-tol",
        "0.01",
        "--keep-geometry-tolerance",
    )
    assert code == EXIT_OK, err
    assert load_task(tmp_path / "c.json")[0].tolerances.geometry == 0.02


# --- the flattening against brute force ------------------------------------------------------


def _dense(seg, n: int = 4000):
    if isinstance(seg, cad.Line):
        return [seg.p0]
    if isinstance(seg, cad.Conic):
        return [seg.at(seg.t0 + seg.sweep * k / n) for k in range(n)]
    ctrl = seg.ctrl
    out = []
    for k in range(n):
        t = k / n
        pts = list(ctrl)
        while len(pts) > 1:
            pts = [((1 - t) * a[0] + t * b[0], (1 - t) * a[1] + t * b[1]) for a, b in zip(pts, pts[1:])]
        out.append(pts[0])
    return out


CURVES = {
    # A square with its top edge replaced by a curve: convex or concave arcs
    # (DXF bulges of either sign), an elliptical arc, an S-shaped Bézier.
    "bulge out": lambda: cad._bulge_segment((2, 2), (-2, 2), 0.6),
    "bulge in": lambda: cad._bulge_segment((2, 2), (-2, 2), -0.6),
    "half circle out": lambda: cad._bulge_segment((2, 2), (-2, 2), 1.0),
    "ellipse": lambda: cad.Conic((0, 2), (2, 0), (0, 0.7), 0.0, math.pi),
    "ellipse in": lambda: cad.Conic(
        (0, 2.6), (3, 0), (0, -0.6 / math.sin(math.acos(2 / 3))), math.acos(2 / 3), math.pi - 2 * math.acos(2 / 3)
    ),
    "s bezier": lambda: cad.Bezier(((2, 2), (1, 4), (-1, 0), (-2, 2))),
    "quadratic": lambda: cad.Bezier(((2, 2), (0, 3.5), (-2, 2))),
}


@pytest.mark.parametrize("clockwise", [False, True])
@pytest.mark.parametrize("name", sorted(CURVES))
def test_outer_flattening_contains_and_inner_lies_in_the_drawn_region(name, clockwise):
    curve = CURVES[name]()
    segs = [curve, cad.Line((-2, 2), (-2, -2)), cad.Line((-2, -2), (2, -2)), cad.Line((2, -2), (2, 2))]
    if clockwise:  # the same region traversed the other way
        segs = [cad.Line((2, 2), (2, -2)), cad.Line((2, -2), (-2, -2)), cad.Line((-2, -2), (-2, 2)), _reverse(curve)]
    tol = 0.01
    outline = cad.Outline("test", segs, True)
    (loop,) = cad._join([outline], tol, 1e-9, "")
    assert 0 < loop.error <= tol
    drawn = Polygon([p for s in segs for p in _dense(s)])
    assert drawn.is_valid
    outer = Polygon(cad.region_polygon(loop, "outer"))
    inner = Polygon(cad.region_polygon(loop, "inner"))
    slack = 1e-5  # the dense polygon's own chordal error, far below tol
    assert drawn.difference(outer).area < slack * 1e-2, "the outer polygon misses part of the region"
    assert inner.difference(drawn).area < slack * 1e-2, "the inner polygon leaves the region"
    assert drawn.buffer(-slack).within(outer) and inner.buffer(-slack).within(drawn)
    # Within the chordal tolerance of the drawn boundary, both ways.
    assert outer.hausdorff_distance(drawn) <= tol + slack
    assert inner.hausdorff_distance(drawn) <= tol + slack
    assert outer.area > drawn.area > inner.area


def _reverse(seg):
    if isinstance(seg, cad.Conic):
        return cad.Conic(seg.c, seg.u, seg.v, seg.t0 + seg.sweep, -seg.sweep)
    return cad.Bezier(tuple(reversed(seg.ctrl)))


@pytest.mark.parametrize("bulge", [0.3, -0.3, 1.0, -1.0, 2.5, -2.5])
def test_bulges_are_the_arcs_ezdxf_draws(bulge):
    p, q = (1.5, -0.5), (-2.0, 1.0)
    arc = cad._bulge_segment(p, q, bulge)
    # Counter-clockwise from a0 to a1 (from p to q for a positive bulge, from q to p for a negative one).
    center, a0, a1, radius = ezdxf.math.bulge_to_arc(p, q, bulge)
    assert arc.c == pytest.approx((center.x, center.y), abs=1e-12)
    assert math.hypot(*arc.u) == pytest.approx(radius, rel=1e-12)
    assert (arc.start, arc.end) == (p, q)
    sweep = (a1 - a0) % (2 * math.pi)
    mid = a0 + sweep / 2  # the middle of the arc ezdxf draws
    got = arc.at(arc.t0 + arc.sweep / 2)
    assert got == pytest.approx((center.x + radius * math.cos(mid), center.y + radius * math.sin(mid)), abs=1e-12)


def test_a_spline_and_an_ellipse_from_dxf_are_flattened_conservatively(tmp_path, capsys):
    def shapes(msp, s):
        # A fixture beside the peg: a spline top on a straight base, and an elliptical boss.
        msp.add_spline([s(4, 1), s(5, 2), s(6, 1.5), s(7, 2.5)], dxfattribs={"layer": "BOSS"})
        msp.add_line(s(7, 2.5), s(7, 0.5), dxfattribs={"layer": "BOSS"})
        msp.add_line(s(7, 0.5), s(4, 0.5), dxfattribs={"layer": "BOSS"})
        msp.add_line(s(4, 0.5), s(4, 1), dxfattribs={"layer": "BOSS"})
        msp.add_ellipse(s(-6, 3), major_axis=(1.0, 0.5), ratio=0.4, dxfattribs={"layer": "BOSS"})
        shapes.spline = msp.query("SPLINE")[0].construction_tool()

    path = peg_dxf(tmp_path / "boss.dxf", extra=shapes)
    argv = ["--part", "PEG", "--fixtures", "BOSS", "--goal", "GOAL", "--start", "START"]
    msg, task = import_task(capsys, path, tmp_path / "boss.json", *argv, "--chord-tol", "0.002")
    polys = [Polygon(o.points) for o in task.obstacles]
    assert len(polys) == 2
    curve = [(p.x, p.y) for p in (shapes.spline.point(k / 2000) for k in range(2001))]
    ellipse = [
        (-6 + math.cos(t) * 1.0 - math.sin(t) * 0.2, 3 + math.cos(t) * 0.5 + math.sin(t) * 0.4)
        for t in (2 * math.pi * k / 2000 for k in range(2000))
    ]
    grown = [p.buffer(1e-12) for p in polys]
    rings = [p.exterior for p in polys]
    for x, y in curve + ellipse:
        point = Point(x, y)
        assert any(g.contains(point) for g in grown), (x, y)
        assert min(r.distance(point) for r in rings) <= 0.002 + 1e-12
    assert 0 < msg.tolerances.geometry <= 0.002


# --- round trip: render -o TASK.dxf ------------------------------------------------------------


def test_render_writes_a_dxf_that_imports_to_the_same_task(tmp_path, capsys):
    out = tmp_path / "peg.dxf"
    code, stdout, err = run(capsys, "render", REFERENCE, "-o", out, "--units", "cm")
    assert code == EXIT_OK and stdout.strip() == str(out), err
    doc = ezdxf.readfile(out)
    assert doc.header["$INSUNITS"] == 5
    assert {e.dxf.layer for e in doc.modelspace()} == set(cad.DXF_LAYERS.values())
    layers = [f"--{role}={name}" for role, name in cad.DXF_LAYERS.items()]
    got, task = import_task(capsys, out, tmp_path / "back.json", *layers)
    ref_msg, ref = load_task(REFERENCE)
    assert task.robot == ref.robot and task.goal == ref.goal and task.start == ref.start
    assert [o.points for o in task.obstacles] == [o.points for o in ref.obstacles]
    assert task.workspace == ref.workspace and got.tolerances == ref_msg.tolerances
    # Without --units the drawing is unitless, and --units is only for a drawing.
    code, _, err = run(capsys, "render", REFERENCE, "-o", tmp_path / "plain.dxf")
    assert code == EXIT_OK and ezdxf.readfile(tmp_path / "plain.dxf").header["$INSUNITS"] == 0
    code, _, err = run(capsys, "render", REFERENCE, "-o", tmp_path / "x.dxf", "--direction", "-90")
    assert code == EXIT_INVALID and "geometry only" in err
    code, _, err = run(capsys, "render", REFERENCE, "-o", tmp_path / "x.png", "--units", "cm")
    assert code == EXIT_INVALID and "--units" in err


def test_without_the_cad_extra_the_command_says_what_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ezdxf", None)
    monkeypatch.delitem(sys.modules, "finemotion.cad")
    monkeypatch.delattr(sys.modules["finemotion"], "cad")
    code, _, err = run(
        capsys, "import", SVG, "--part", "peg", "--fixtures", "fixtures", "--goal", "goal", "-o", tmp_path / "x.json"
    )
    assert code == EXIT_INVALID and "pip install 'finemotion[cad]'" in err and "ezdxf" in err, err


def test_a_point_robot_task_round_trips_with_point_robot(tmp_path, capsys):
    fig10 = ROOT / "finemotion" / "examples" / "lmt-fig10-biased-search.json"
    code, _, err = run(capsys, "render", fig10, "-o", tmp_path / "fig10.dxf", "--units", "mm")
    assert code == EXIT_OK, err
    assert "part" not in {e.dxf.layer for e in ezdxf.readfile(tmp_path / "fig10.dxf").modelspace()}
    layers = ["--fixtures=fixtures", "--goal=goal", "--start=start", "--workspace=workspace"]
    code, _, err = run(
        capsys,
        "import",
        tmp_path / "fig10.dxf",
        "--point-robot",
        *layers,
        "--template",
        fig10,
        "-o",
        tmp_path / "b.json",
    )
    assert code == EXIT_OK, err
    (msg, task), (ref_msg, ref) = load_task(tmp_path / "b.json"), load_task(fig10)
    assert task.robot is None and task.goal == ref.goal and task.start == ref.start
    assert [o.points for o in task.obstacles] == [o.points for o in ref.obstacles]
    assert [o.friction for o in task.obstacles] == [ref.friction] * len(ref.obstacles)
    assert msg.uncertainty == ref_msg.uncertainty and msg.options == ref_msg.options


def test_fixtures_of_their_own_friction_round_trip(tmp_path, capsys):
    data = json.loads(REFERENCE.read_text())
    block = [{"x": x, "y": y} for x, y in ((-8.5, 5), (-8, 5), (-8, 5.5), (-8.5, 5.5))]
    data["obstacles"].append({"points": block, "friction": 0.5})  # a second fixture, of another material
    (tmp_path / "mixed.json").write_text(json.dumps(data))
    code, _, err = run(capsys, "render", tmp_path / "mixed.json", "-o", tmp_path / "mixed.dxf", "--units", "mm")
    assert code == EXIT_OK, err
    layer = cad.fixture_layer(0.5)
    assert layer in {e.dxf.layer for e in ezdxf.readfile(tmp_path / "mixed.dxf").modelspace()}
    argv = ["--part", "part", "--fixtures", "fixtures", "--fixtures", f"{layer}=0.5", "--goal", "goal"]
    argv += ["--start", "start", "--template", tmp_path / "mixed.json", "-o", tmp_path / "b.json"]
    code, _, err = run(capsys, "import", tmp_path / "mixed.dxf", *argv)
    assert code == EXIT_OK, err
    (_, task), (_, ref) = load_task(tmp_path / "b.json"), load_task(tmp_path / "mixed.json")
    assert sorted((o.points, o.friction) for o in task.obstacles) == sorted(
        (o.points, o.friction) for o in ref.obstacles
    )
    # One layer named for two regions is refused.
    code, _, err = run(
        capsys,
        "import",
        tmp_path / "mixed.dxf",
        "--point-robot",
        "--fixtures",
        "goal",
        "--goal",
        "GOAL",
        "-o",
        tmp_path / "c.json",
    )
    assert code == EXIT_INVALID and "named for two regions" in err, err
