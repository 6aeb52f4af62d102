"""Pictures of tasks, pre-images, direction sweeps and simulated trajectories.

Drawing functions take a matplotlib ``Axes`` and add to it; the ``save_*``
functions build a whole figure and write it to a file (PNG, or SVG when the path
ends in ``.svg``).  Figures are made with :class:`matplotlib.figure.Figure`
directly, never through ``pyplot``, so nothing here needs or touches a display
or the global backend; rasterizing uses Agg.

The strategy pictures follow LMT Figs. 17-18: one per level, with the level's
policy regions coloured by command, its subgoal and the next one, and
closed-loop simulated motions.  Each command is drawn in its region's own part
(:func:`command_anchor`) with its cone ±ε_v and the cone of its safe interval
(± margin); the labels are placed, once the figure's layout is final, where they
overlap no other label and no arrow (:func:`place_labels`); the legend
defines every glyph in plain words (:func:`glossary_handles`).

Every picture states its conventions (:func:`convention_text`): directions in
degrees, counter-clockwise from +x, and lengths in the task's unit ("task
units" when it declares none).  The animation of closed-loop runs is
:mod:`finemotion.cli.animation`.

The pre-image picture follows LMT Fig. 10: configuration space with the
C-obstacles, the goal, the start region, the strong pre-image of the goal for
one commanded direction (weak pre-image outlined), the commanded velocity with
its uncertainty cone, and a few simulated trajectories.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, FancyArrowPatch, Patch, PathPatch, Wedge
from matplotlib.path import Path as MplPath
from shapely.geometry import LineString, MultiLineString, MultiPolygon, Polygon, box
from shapely.geometry.polygon import orient
from shapely.ops import polylabel, unary_union

from finemotion.cli.strategies import area_union, level_number
from finemotion.model import PolicyRegion, Region, Strategy, Vec2
from finemotion.core.geometry import FreeSpace
from finemotion.core.task import Task

# Colours (kept together so every picture uses the same legend).
OBSTACLE_COLOR = "#b4b4b4"
SURFACE_COLOR = "#3a3a3a"
WORKSPACE_COLOR = "#555555"
START_COLOR = "#1f5fbf"
GOAL_COLOR = "#2e9e44"
STRONG_COLOR = "#ffb347"
STRONG_EDGE = "#d9822b"
WEAK_COLOR = "#7b4fa6"
CONE_COLOR = "#c0392b"
TRAJ_OK_COLOR = "#0b2e59"
TRAJ_FAIL_COLOR = "#d6336c"
TRAJ_RECOGNIZED_COLOR = "#d98200"  # a run that ended in a recognized failure (error detection)
BOUNDS_COLOR = "#117a65"

PathLike = Union[str, os.PathLike]

__all__ = [
    "render_task",
    "render_preimage",
    "render_trajectories",
    "render_command",
    "render_sweep",
    "save_task_png",
    "save_preimage_png",
    "save_sweep_png",
    "mu_label",
    "outcome_succeeded",
    "render_region",
    "render_policy",
    "command_anchor",
    "CommandMark",
    "place_labels",
    "label_boxes",
    "glossary_handles",
    "render_sensing_disk",
    "length_unit_name",
    "convention_text",
    "render_strategy_level",
    "strategy_level_figure",
    "save_strategy_level_png",
    "save_strategy_pngs",
    "strategy_png_paths",
    "save_frontier_png",
    "save_feasibility_map_png",
]


# ---------------------------------------------------------------------------
# Shapely -> matplotlib
# ---------------------------------------------------------------------------


def _polygons(geom) -> List[Polygon]:
    if geom is None or geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    if isinstance(geom, MultiPolygon):
        return list(geom.geoms)
    return [p for g in getattr(geom, "geoms", []) for p in _polygons(g)]


def _lines(geom) -> List[LineString]:
    if geom is None or geom.is_empty:
        return []
    if isinstance(geom, LineString):
        return [geom]
    if isinstance(geom, MultiLineString):
        return list(geom.geoms)
    if isinstance(geom, (Polygon, MultiPolygon)):
        return []
    return [ln for g in getattr(geom, "geoms", []) for ln in _lines(g)]


def _polygon_path(geom) -> Optional[MplPath]:
    """One matplotlib path for all polygons of ``geom``, holes included."""
    verts, codes = [], []
    for poly in _polygons(geom):
        poly = orient(poly, 1.0)  # exterior counter-clockwise, holes clockwise
        for ring in [poly.exterior, *poly.interiors]:
            pts = np.asarray(ring.coords)
            if len(pts) < 4:
                continue
            verts.extend(pts.tolist())
            codes.extend([MplPath.MOVETO] + [MplPath.LINETO] * (len(pts) - 2) + [MplPath.CLOSEPOLY])
    if not verts:
        return None
    return MplPath(np.asarray(verts, float), codes)


def _add_region(ax, geom, *, line_kw=None, **patch_kw) -> None:
    """Fill the 2-D part of ``geom``; draw any 1-D part as lines."""
    path = _polygon_path(geom)
    if path is not None:
        ax.add_patch(PathPatch(path, **patch_kw))
    for ln in _lines(geom):
        x, y = ln.xy
        kw = {"color": patch_kw.get("edgecolor", "k"), "linewidth": 2.5}
        kw.update(line_kw or {})
        ax.plot(x, y, **kw)


# ---------------------------------------------------------------------------
# Drawing on an Axes
# ---------------------------------------------------------------------------


def mu_label(task: Task, space: Optional[FreeSpace] = None) -> str:
    """``"0.25"`` for one friction coefficient, ``"0.1–0.3"`` for several."""
    values = sorted({round(s.friction, 6) for s in space.surfaces}) if space is not None else []
    if not values:
        values = sorted({round(o.friction, 6) for o in task.obstacles}) or [task.friction]
    if len(values) == 1:
        return f"{values[0]:g}"
    return f"{values[0]:g}–{values[-1]:g}"


def length_unit_name(task) -> str:
    """The task's declared length unit (``"mm"``, ...), or ``"task units"`` when it declares none.

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> length_unit_name(NS()), length_unit_name(NS(unit="mm")), length_unit_name(NS(unit=""))
    ('task units', 'mm', 'task units')
    """
    for attr in ("unit", "length_unit", "units"):
        value = getattr(task, attr, None)
        if isinstance(value, str) and value.strip():
            return value.strip()
    return "task units"


def convention_text(task) -> str:
    """The line every picture carries: the angle convention and the length unit.

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> convention_text(NS())
    'directions in degrees, counter-clockwise from +x;  lengths in task units'
    """
    return f"directions in degrees, counter-clockwise from +x;  lengths in {length_unit_name(task)}"


def _with_convention(title: str, task) -> str:
    """``title`` with the convention line added (once)."""
    line = convention_text(task)
    return title if line in title else f"{title}\n{line}"


def _diagonal(space: FreeSpace) -> float:
    xmin, ymin, xmax, ymax = space.workspace
    return math.hypot(xmax - xmin, ymax - ymin)


def _set_view(ax, space: FreeSpace) -> None:
    xmin, ymin, xmax, ymax = space.workspace
    mx, my = 0.03 * (xmax - xmin), 0.03 * (ymax - ymin)
    m = max(mx, my)
    ax.set_xlim(xmin - m, xmax + m)
    ax.set_ylim(ymin - m, ymax + m)
    ax.set_aspect("equal", adjustable="box")


def render_task(ax, task: Task, space: FreeSpace) -> None:
    """Draw the configuration space of a task.

    C-obstacles (clipped to the workspace) in grey, the C-surfaces as dark lines,
    the workspace box as a dash-dotted outline (it bounds the reference point; it
    is not a wall), the start region ``start ∩ F`` hatched blue and the goal
    ``goal ∩ F`` in green.  Sets equal aspect and the view to the workspace.

    Parameters
    ----------
    ax : matplotlib Axes
    task : finemotion.core.task.Task
    space : finemotion.core.geometry.FreeSpace
        Free space of ``task`` (:func:`finemotion.core.geometry.build_free_space`).
    """
    xmin, ymin, xmax, ymax = space.workspace
    ws = box(xmin, ymin, xmax, ymax)
    for cob in space.c_obstacles:
        _add_region(ax, cob.intersection(ws), facecolor=OBSTACLE_COLOR, edgecolor="none", zorder=1)
    for s in space.surfaces:
        ax.plot(
            [s.a[0], s.b[0]], [s.a[1], s.b[1]], color=SURFACE_COLOR, linewidth=1.6, solid_capstyle="round", zorder=6
        )
    ax.plot(
        [xmin, xmax, xmax, xmin, xmin],
        [ymin, ymin, ymax, ymax, ymin],
        color=WORKSPACE_COLOR,
        linewidth=1.0,
        linestyle="-.",
        zorder=6,
    )
    goal = Polygon(task.goal).intersection(space.region)
    _add_region(ax, goal, facecolor=GOAL_COLOR, edgecolor="#1d6b2d", linewidth=1.0, alpha=0.85, zorder=4)
    start = Polygon(task.start).intersection(space.region)
    _add_region(
        ax, start, facecolor=(0.12, 0.37, 0.75, 0.10), edgecolor=START_COLOR, hatch="///", linewidth=1.4, zorder=5
    )
    _set_view(ax, space)
    unit = length_unit_name(task)
    ax.set_xlabel(f"x ({unit})")
    ax.set_ylabel(f"y ({unit})")


def render_preimage(ax, pre) -> None:
    """Draw a pre-image: the strong pre-image filled, the weak one outlined dashed.

    Parameters
    ----------
    ax : matplotlib Axes
    pre : finemotion.core.projection.Preimage
    """
    strong = pre.strong_region
    weak = pre.weak_region
    _add_region(ax, strong, facecolor=STRONG_COLOR, edgecolor=STRONG_EDGE, linewidth=1.0, alpha=0.55, zorder=2)
    path = _polygon_path(weak)
    if path is not None:
        ax.add_patch(
            PathPatch(path, facecolor="none", edgecolor=WEAK_COLOR, linewidth=1.3, linestyle=(0, (5, 3)), zorder=3)
        )


_SUCCESS_STATUSES = {"goal", "success", "succeeded", "reached", "reached_goal", "in_goal", "ok"}
_FAILURE_STATUSES = {"escaped", "timeout", "failed", "failure", "error", "stuck_outside"}


def outcome_succeeded(outcome) -> Optional[bool]:
    """Whether a simulated motion reached the goal, or ``None`` if it cannot tell.

    An explicit ``success`` (or ``reached_goal``) attribute decides.  Otherwise a
    ``status`` decides when it is conclusive on its own (``"escaped"`` and
    ``"timeout"`` are failures); ``"stopped"`` says nothing without the goal.
    Plain point sequences give ``None``.

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> outcome_succeeded(NS(status="stopped", success=True)), outcome_succeeded(NS(status="escaped"))
    (True, False)
    >>> outcome_succeeded(NS(status="stopped")) is None, outcome_succeeded([(0, 0), (1, 1)]) is None
    (True, True)
    """
    for attr in ("success", "reached_goal", "succeeded"):
        value = getattr(outcome, attr, None)
        if isinstance(value, (bool, np.bool_)):
            return bool(value)
    status = getattr(outcome, "status", None)
    if status is None:
        return None
    if isinstance(status, (bool, np.bool_)):
        return bool(status)
    name = str(getattr(status, "name", status)).lower().rsplit(".", 1)[-1]
    if name in _SUCCESS_STATUSES:
        return True
    if name in _FAILURE_STATUSES:
        return False
    return None


def _as_points(item) -> np.ndarray:
    path = getattr(item, "path", item)
    pts = np.asarray(path, dtype=float)
    return pts.reshape(-1, 2) if pts.size else np.zeros((0, 2))


def render_trajectories(
    ax, paths: Iterable, *, color: Optional[str] = None, linewidth: float = 1.0
) -> Tuple[int, int, int]:
    """Draw trajectories as polylines with a dot at the start and a mark at the end.

    Parameters
    ----------
    ax : matplotlib Axes
    paths : iterable
        Each item is a sequence of ``(x, y)`` points, or an object with a
        ``path`` attribute (a simulated trajectory or outcome).  Items that say
        whether they reached the goal (:func:`outcome_succeeded`) are drawn dark
        with a square at the end when they did, in pink with a cross when they
        did not.
    color : str, optional
        Force one colour for every path.
    linewidth : float, optional

    Returns
    -------
    (int, int, int)
        Numbers of paths drawn that succeeded, failed, and whose result is unknown.
    """
    counts = [0, 0, 0]
    for item in paths:
        pts = _as_points(item)
        if len(pts) == 0:
            continue
        success = outcome_succeeded(item)
        failed = success is False
        c = color or (TRAJ_FAIL_COLOR if failed else TRAJ_OK_COLOR)
        ax.plot(pts[:, 0], pts[:, 1], color=c, linewidth=linewidth, alpha=0.9, zorder=7)
        ax.plot(pts[0, 0], pts[0, 1], "o", color=c, markersize=3.2, zorder=8)
        ax.plot(pts[-1, 0], pts[-1, 1], "x" if failed else "s", color=c, markersize=5 if failed else 3.2, zorder=8)
        counts[0 if success else 1 if failed else 2] += 1
    return tuple(counts)


_INSET_W, _INSET_H = 0.18, 0.36
_INSET_CORNERS = {
    "upper right": (0.805, 0.6),
    "lower right": (0.805, 0.02),
    "upper left": (0.01, 0.6),
    "lower left": (0.01, 0.02),
}


def _quiet_corner(ax, avoid: Sequence[Tuple[object, float]]) -> Tuple[float, float]:
    """The inset corner covering least of the weighted geometries ``avoid``."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    best, best_score = _INSET_CORNERS["upper right"], math.inf
    for fx, fy in _INSET_CORNERS.values():
        rect = box(
            x0 + fx * (x1 - x0), y0 + fy * (y1 - y0), x0 + (fx + _INSET_W) * (x1 - x0), y0 + (fy + _INSET_H) * (y1 - y0)
        )
        score = sum(w * rect.intersection(g).area for g, w in avoid if g is not None and not g.is_empty)
        if score < best_score - 1e-12:
            best, best_score = (fx, fy), score
    return best


def render_command(
    ax,
    theta: float,
    eps_v: float,
    *,
    bounds=None,
    label: bool = True,
    avoid: Sequence[Tuple[object, float]] = (),
    intervals: Sequence[Tuple[float, float]] = (),
) -> None:
    """Draw the commanded direction θ with its cone [θ − ε_v, θ + ε_v] as an inset.

    The inset is a small compass in a corner of ``ax``: it shows the direction
    only (velocities have no position).  ``bounds`` ``(lo, hi)`` (radians), if
    given, is drawn as an arc outside the circle, e.g. the range of directions a
    theory predicts; ``intervals`` (radians), e.g. the certifying intervals of a
    sweep, are drawn as thick arcs on the circle.  ``avoid`` lists ``(geometry, weight)`` pairs in data
    coordinates; the corner covering the least weighted area is used (upper
    right when nothing is given).  Call it after the view limits are set.
    """
    fx, fy = _quiet_corner(ax, avoid) if avoid else _INSET_CORNERS["upper right"]
    inset = ax.inset_axes([fx, fy, _INSET_W, _INSET_H])
    inset.set_xlim(-1.3, 1.3)
    inset.set_ylim(-1.3, 1.55)
    inset.set_aspect("equal")
    inset.set_xticks([])
    inset.set_yticks([])
    inset.set_facecolor((1, 1, 1, 0.92))
    for spine in inset.spines.values():
        spine.set_edgecolor("#999999")
    t = np.linspace(0, 2 * math.pi, 120)
    inset.plot(np.cos(t), np.sin(t), color="#cccccc", linewidth=0.8)
    inset.plot([-1.1, 1.1], [0, 0], color="#dddddd", linewidth=0.6)
    inset.plot([0, 0], [-1.1, 1.1], color="#dddddd", linewidth=0.6)
    if bounds is not None:
        lo, hi = bounds
        arc = np.linspace(lo, hi, 60)
        inset.plot(1.12 * np.cos(arc), 1.12 * np.sin(arc), color=BOUNDS_COLOR, linewidth=2.2, solid_capstyle="butt")
    for lo, hi in intervals:
        arc = np.linspace(lo, hi, max(2, int(math.degrees(hi - lo)) + 2))
        inset.plot(np.cos(arc), np.sin(arc), color=STRONG_EDGE, linewidth=4.0, alpha=0.8, solid_capstyle="round")
    d0, d1 = math.degrees(theta - eps_v), math.degrees(theta + eps_v)
    inset.add_patch(Wedge((0, 0), 1.0, d0, d1, facecolor=CONE_COLOR, alpha=0.3, edgecolor=CONE_COLOR, linewidth=0.8))
    inset.add_patch(
        FancyArrowPatch(
            (0, 0),
            (math.cos(theta), math.sin(theta)),
            arrowstyle="-|>",
            mutation_scale=12,
            color=CONE_COLOR,
            linewidth=1.6,
        )
    )
    if label:
        inset.text(
            0.0,
            1.42,
            f"θ = {math.degrees(theta):.1f}° ± {math.degrees(eps_v):.1f}°",
            ha="center",
            va="center",
            fontsize=7.5,
        )


def render_sweep(
    ax,
    points: Sequence,
    *,
    intervals: Sequence[Tuple[float, float]] = (),
    bounds: Optional[Tuple[float, float]] = None,
    chosen: Optional[float] = None,
    unit: str = "task units",
) -> None:
    """Strong pre-image area against commanded direction, certifying samples marked.

    Parameters
    ----------
    ax : matplotlib Axes
    points : sequence of finemotion.core.sweep.SweepPoint
    intervals : sequence of (lo, hi), optional
        Certifying intervals (radians) to shade.
    bounds : (lo, hi), optional
        A predicted range of directions (radians), outlined.
    chosen : float, optional
        The direction shown in the companion picture, marked by a line.
    unit : str, optional
        The task's length unit (areas are in its square).
    """
    deg = np.array([math.degrees(p.theta) for p in points])
    area = np.array([p.strong_area for p in points])
    cov = np.array([bool(p.covers_start) for p in points])
    order = np.argsort(deg)
    deg, area, cov = deg[order], area[order], cov[order]

    def spans(lo, hi):
        a, b = math.degrees(lo), math.degrees(hi)
        while a >= 180:
            a, b = a - 360, b - 360
        if b <= 180:
            return [(a, b)]
        return [(a, 180.0), (-180.0, b - 360)]

    if bounds is not None:
        for a, b in spans(*bounds):
            ax.axvline(a, color=BOUNDS_COLOR, linewidth=1.0, linestyle="--", zorder=2)
            ax.axvline(b, color=BOUNDS_COLOR, linewidth=1.0, linestyle="--", zorder=2)
    for lo, hi in intervals:
        for a, b in spans(lo, hi):
            ax.axvspan(a, b, color=STRONG_COLOR, alpha=0.45, zorder=1, linewidth=0)
    ax.plot(deg, area, color="#555555", linewidth=1.0, zorder=2)
    ax.plot(deg[~cov], area[~cov], "o", color="#999999", markersize=2.5, zorder=3)
    ax.plot(deg[cov], area[cov], "o", color=STRONG_EDGE, markersize=3.5, zorder=4)
    if chosen is not None:
        ax.axvline(math.degrees(chosen), color=CONE_COLOR, linewidth=1.4, zorder=5)
    ax.set_xlim(-180, 180)
    ax.set_xticks(range(-180, 181, 45))
    ax.set_xlabel("commanded direction θ (degrees, counter-clockwise from +x)")
    ax.set_ylabel(f"strong pre-image\narea ({unit}²)")
    ax.grid(True, linewidth=0.4, alpha=0.5)


# ---------------------------------------------------------------------------
# Whole figures
# ---------------------------------------------------------------------------


def _task_legend_handles() -> list:
    """The legend entries of the task itself: C-obstacles and C-surfaces, the workspace, start and goal."""
    return [
        Patch(facecolor=OBSTACLE_COLOR, edgecolor="none", label="C-obstacle: positions the part cannot take"),
        Line2D([], [], color=SURFACE_COLOR, linewidth=1.6, label="C-surface: where the part touches a fixture"),
        Line2D([], [], color=WORKSPACE_COLOR, linewidth=1.0, linestyle="-.", label="workspace bound (not a wall)"),
        Patch(
            facecolor=(0.12, 0.37, 0.75, 0.10),
            edgecolor=START_COLOR,
            hatch="///",
            label="start region: where the part may start",
        ),
        Patch(facecolor=GOAL_COLOR, edgecolor="#1d6b2d", alpha=0.85, label="goal: where the part must end"),
    ]


def _legend_handles(
    *,
    pre: bool,
    command: bool,
    trajectories: Tuple[int, ...],
    bounds: bool = False,
    bounds_label: str = "predicted range of θ",
    intervals: bool = False,
) -> list:
    handles = _task_legend_handles()
    if pre:
        handles += [
            Patch(
                facecolor=STRONG_COLOR,
                edgecolor=STRONG_EDGE,
                alpha=0.55,
                label="strong pre-image: from here every motion ends in the goal",
            ),
            Patch(
                facecolor="none",
                edgecolor=WEAK_COLOR,
                linestyle=(0, (5, 3)),
                linewidth=1.3,
                label="weak pre-image: from here some motion ends in the goal",
            ),
        ]
    if command:
        handles.append(
            Patch(
                facecolor=CONE_COLOR,
                alpha=0.3,
                edgecolor=CONE_COLOR,
                label="command θ ± ε_v: the velocities the controller may produce",
            )
        )
    if intervals:
        handles.append(Line2D([], [], color=STRONG_EDGE, linewidth=4.0, alpha=0.8, label="certifying θ (sampled)"))
    if bounds:
        handles.append(Line2D([], [], color=BOUNDS_COLOR, linewidth=2.0, label=bounds_label))
    ok, bad, unknown = (tuple(trajectories) + (0,))[:3]
    if ok:
        handles.append(
            Line2D(
                [],
                [],
                color=TRAJ_OK_COLOR,
                marker="s",
                markersize=3.2,
                linewidth=1.0,
                label=f"simulated, stopped in goal ({ok})",
            )
        )
    if unknown:
        handles.append(
            Line2D(
                [], [], color=TRAJ_OK_COLOR, marker="s", markersize=3.2, linewidth=1.0, label=f"simulated ({unknown})"
            )
        )
    if bad:
        handles.append(
            Line2D(
                [],
                [],
                color=TRAJ_FAIL_COLOR,
                marker="x",
                markersize=5,
                linewidth=1.0,
                label=f"simulated, failed ({bad})",
            )
        )
    return handles


def _new_figure(
    task: Task, space: FreeSpace, height_ratios=None, view=None, legend_rows: int = 0
) -> Tuple[Figure, list]:
    xmin, ymin, xmax, ymax = view if view is not None else space.workspace
    aspect = (ymax - ymin) / (xmax - xmin)
    width = 10.0
    plot_h = min(max(width * 0.82 * aspect, 3.0), 9.0)
    extra = 0.0 if height_ratios is None else plot_h * height_ratios[1] / height_ratios[0]
    fig = Figure(figsize=(width, plot_h + extra + 1.9 + 0.16 * max(0, legend_rows - 3)), dpi=150, layout="constrained")
    FigureCanvasAgg(fig)
    fig.get_layout_engine().set(h_pad=0.06, w_pad=0.06)
    if height_ratios is None:
        axes = [fig.add_subplot(1, 1, 1)]
    else:
        axes = list(fig.subplots(2, 1, height_ratios=height_ratios))
    # An equal-aspect axes shrinks inside its layout box; keeping it at the top
    # leaves its title where the layout made room for it.
    axes[0].set_anchor("N")
    return fig, axes


def _title(task: Task, space: FreeSpace, theta: Optional[float]) -> str:
    parts = [task.name or "task"]
    detail = []
    if theta is not None:
        detail.append(f"θ = {math.degrees(theta):.1f}°")
    detail.append(f"ε_v = {math.degrees(task.eps_v):.1f}° ({task.eps_v:g} rad)")
    detail.append(f"ε_c = {task.eps_c:g}")
    detail.append(f"μ = {mu_label(task, space)}")
    return parts[0] + "\n" + ",  ".join(detail)


def _save(fig: Figure, path: PathLike) -> Path:
    out = Path(path)
    fmt = "svg" if out.suffix.lower() == ".svg" else "png"
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format=fmt)
    return out


def _compose(ax, task, space, pre, theta, trajectories, bounds, intervals=()) -> Tuple[int, int, int]:
    render_task(ax, task, space)
    if pre is not None:
        render_preimage(ax, pre)
    counts = (0, 0, 0)
    if trajectories:
        counts = render_trajectories(ax, trajectories)
    if theta is not None:
        avoid = [
            (Polygon(task.start).intersection(space.region), 10.0),
            (Polygon(task.goal).intersection(space.region), 10.0),
            (space.region, 1.0),
        ]
        if pre is not None:
            avoid.append((pre.strong_region, 3.0))
        for item in trajectories or ():
            pts = _as_points(item)
            if len(pts) >= 2:
                avoid.append((LineString(pts).buffer(0.01 * _diagonal(space)), 10.0))
        render_command(ax, theta, task.eps_v, bounds=bounds, avoid=avoid, intervals=intervals)
    return counts


def save_task_png(path: PathLike, task: Task, space: FreeSpace, title: Optional[str] = None) -> Path:
    """Write a picture of the task's configuration space (PNG, or SVG for ``.svg``).

    Returns the path written.
    """
    fig, (ax,) = _new_figure(task, space)
    counts = _compose(ax, task, space, None, None, None, None)
    ax.set_title(_with_convention(title or _title(task, space, None), task), fontsize=10.5)
    fig.legend(
        handles=_legend_handles(pre=False, command=False, trajectories=counts),
        loc="outside lower center",
        ncol=2,
        fontsize=8,
        frameon=False,
    )
    return _save(fig, path)


def save_preimage_png(
    path: PathLike,
    task: Task,
    space: FreeSpace,
    pre,
    theta: float,
    trajectories: Optional[Sequence] = None,
    title: Optional[str] = None,
    *,
    bounds: Optional[Tuple[float, float]] = None,
    bounds_label: str = "predicted range of θ",
    intervals: Sequence[Tuple[float, float]] = (),
) -> Path:
    """Write the pre-image picture for one commanded direction (after LMT Fig. 10).

    Parameters
    ----------
    path : str or path-like
        Output file; SVG if it ends in ``.svg``, PNG otherwise.  Missing parent
        directories are created.
    task, space :
        The task and its free space.
    pre : finemotion.core.projection.Preimage or None
        Pre-image of the goal for ``theta``; ``None`` draws no pre-image.
    theta : float
        Commanded direction (radians), drawn with its cone ±ε_v.
    trajectories : sequence, optional
        Simulated paths or outcomes (see :func:`render_trajectories`).
    title : str, optional
        Replaces the default title (task name, θ, ε_v, ε_c, μ).
    bounds : (lo, hi), optional
        A predicted range of directions (radians) drawn in the command inset,
        named ``bounds_label`` in the legend.
    intervals : sequence of (lo, hi), optional
        Certifying intervals of a sweep (radians), drawn in the command inset.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    fig, (ax,) = _new_figure(task, space)
    counts = _compose(ax, task, space, pre, theta, trajectories, bounds, intervals)
    ax.set_title(_with_convention(title or _title(task, space, theta), task), fontsize=10.5)
    fig.legend(
        handles=_legend_handles(
            pre=pre is not None,
            command=True,
            trajectories=counts,
            bounds=bounds is not None,
            bounds_label=bounds_label,
            intervals=bool(intervals),
        ),
        loc="outside lower center",
        ncol=2,
        fontsize=8,
        frameon=False,
    )
    return _save(fig, path)


def save_sweep_png(
    path: PathLike,
    task: Task,
    space: FreeSpace,
    points: Sequence,
    *,
    intervals: Sequence[Tuple[float, float]] = (),
    pre=None,
    theta: Optional[float] = None,
    trajectories: Optional[Sequence] = None,
    bounds: Optional[Tuple[float, float]] = None,
    title: Optional[str] = None,
) -> Path:
    """Write a direction-sweep picture: C-space with the pre-image for ``theta``
    above, strong pre-image area against direction below.

    Returns the path written.
    """
    fig, (ax, ax_sweep) = _new_figure(task, space, height_ratios=(3.0, 1.1))
    counts = _compose(ax, task, space, pre, theta, trajectories, bounds, intervals)
    ax.set_title(_with_convention(title or _title(task, space, theta), task), fontsize=10.5)
    render_sweep(ax_sweep, points, intervals=intervals, bounds=bounds, chosen=theta, unit=length_unit_name(task))
    handles = _legend_handles(
        pre=pre is not None,
        command=theta is not None,
        trajectories=counts,
        bounds=bounds is not None,
        intervals=bool(intervals),
    )
    fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    return _save(fig, path)


# ---------------------------------------------------------------------------
# Strategies (after LMT Figs. 17-18)
# ---------------------------------------------------------------------------

SUBGOAL_COLOR = "#e07b00"
NEXT_COLOR = "#0f6e3a"
DONE_COLOR = "#9ccc9c"
#: Failed regions (error detection: the goal was not reached, and the executor says so).
FAILED_COLOR = "#b0b0b0"
#: The sensing disk (radius ε_c around the true position).
SENSING_COLOR = "#6a1b9a"
#: Colours of the policy regions, one per distinct commanded direction.
POLICY_COLORS = (
    "#4c72b0",
    "#dd8452",
    "#55a868",
    "#c44e52",
    "#8172b3",
    "#937860",
    "#da8bc3",
    "#8c8c8c",
    "#ccb974",
    "#64b5cd",
)


_ORIGIN = Vec2()
_NO_REGION = Region()


def _region_geoms(region: Optional[Region]):
    """(areas, segments, corners) of a region as shapely geometry and point lists
    (an interval without an end point reads it as the origin, as the message does)."""
    region = region or _NO_REGION
    segs = [((s.a or _ORIGIN).xy, (s.b or _ORIGIN).xy) for s in region.intervals]
    corners = [c.xy for c in region.corners]
    return area_union(region.areas), segs, corners


def _next_subgoal(strategy: Strategy, index: int) -> Optional[Region]:
    """R^(l-1) of level ``index``: the next level's subgoal, the goal for the last level."""
    levels = strategy.levels
    return levels[index + 1].subgoal if index + 1 < len(levels) else strategy.goal


def render_region(
    ax,
    region,
    *,
    color: str,
    linewidth: float = 4.5,
    marker: str = "o",
    markersize: float = 7.0,
    fill_alpha: float = 0.0,
    zorder: float = 9,
) -> None:
    """Draw a :class:`~finemotion.model.Region` (or its dict, or None for an
    empty one): intervals as thick lines, corners as dots, areas outlined
    dashed (and filled with ``fill_alpha`` > 0)."""
    areas, segs, corners = _region_geoms(None if region is None else Region.coerce(region))
    if not areas.is_empty:
        if fill_alpha > 0:
            _add_region(ax, areas, facecolor=color, edgecolor="none", alpha=fill_alpha, zorder=zorder - 6)
        path = _polygon_path(areas)
        if path is not None:
            ax.add_patch(
                PathPatch(path, facecolor="none", edgecolor=color, linewidth=2.4, linestyle=(0, (6, 3)), zorder=zorder)
            )
    for a, b in segs:
        ax.plot(
            [a[0], b[0]],
            [a[1], b[1]],
            color=color,
            linewidth=linewidth,
            solid_capstyle="butt",
            alpha=0.9,
            zorder=zorder,
        )
    if corners:
        xs, ys = zip(*corners)
        ax.plot(
            xs,
            ys,
            marker,
            color=color,
            markersize=markersize,
            markeredgecolor="white",
            markeredgewidth=0.8,
            linestyle="none",
            zorder=zorder + 0.5,
        )


def _direction_colors(policy: Sequence[PolicyRegion]) -> dict:
    thetas = sorted({round(p.direction, 9) for p in policy if not p.done and not p.failed})
    return {t: POLICY_COLORS[i % len(POLICY_COLORS)] for i, t in enumerate(thetas)}


def _inscribed(geom, tol: float) -> Tuple[Optional[Tuple[float, float]], float]:
    """The pole of inaccessibility of the widest polygon of ``geom`` (the point
    farthest inside it) and its distance to the boundary; ``(None, 0)`` when
    ``geom`` has no area."""
    best, radius = None, 0.0
    for poly in _polygons(geom):
        if poly.area <= 0:
            continue
        pole = polylabel(poly, tolerance=tol)
        if not poly.contains(pole):  # polylabel's grid may end on the boundary of a sliver
            pole = poly.representative_point()
        r = poly.exterior.distance(pole)
        if poly.interiors:
            r = min(r, min(ring.distance(pole) for ring in poly.interiors))
        if best is None or r > radius:
            best, radius = (pole.x, pole.y), r
    return best, radius


#: The band kept around the other policy regions when an arrow's anchor is
#: chosen, as a fraction of the view's diagonal.
ANCHOR_CLEARANCE = 0.04


def command_anchor(
    policy: Sequence, index: int, space: FreeSpace, view=None
) -> Tuple[Optional[Tuple[float, float]], float]:
    """Where the arrow of policy region ``index`` sits, and how much room it has there.

    The anchor is the pole of inaccessibility (:func:`shapely.ops.polylabel`) of
    the region's own part: its observation area within the view and the free
    space, less the other regions of the level and a band of
    :data:`ANCHOR_CLEARANCE` times the view's diagonal around them, so that the
    arrow stands in its region, away from where regions overlap (and from the
    other arrows).  Without such a part, the same without the band; then the
    region's part within the view and the free space; then within the view;
    then the whole region.  Returns ``(anchor, radius)``, ``radius`` the
    anchor's distance to the part's boundary (``(None, 0)`` for a region
    without area).
    """
    policy = [PolicyRegion.coerce(p) for p in policy]
    geom = area_union(policy[index].observation)
    if geom.is_empty:
        return None, 0.0
    xmin, ymin, xmax, ymax = view if view is not None else space.workspace
    diag = math.hypot(xmax - xmin, ymax - ymin)
    tol = 1e-3 * diag
    inside = geom.intersection(box(xmin, ymin, xmax, ymax))
    free = inside.intersection(space.region)
    others = [area_union(p.observation) for j, p in enumerate(policy) if j != index]
    others = [g for g in others if not g.is_empty]
    if others:
        rest = unary_union(others)
        own = free.difference(rest)
        clear = own.difference(rest.buffer(ANCHOR_CLEARANCE * diag, quad_segs=4))
    else:
        own = clear = free
    for candidate in (clear, own, free, inside, geom):
        anchor, radius = _inscribed(candidate, tol)
        if anchor is not None:
            return anchor, radius
    return None, 0.0


@dataclass
class CommandMark:
    """A command drawn in a policy region: its arrow (data coordinates) and
    the label to place beside it (:func:`place_labels`)."""

    region: int
    anchor: Tuple[float, float]
    tail: Optional[Tuple[float, float]]
    head: Optional[Tuple[float, float]]
    text: str
    color: str


def _cone(ax, apex, radius: float, lo: float, hi: float, **kw) -> None:
    ax.add_patch(Wedge(apex, radius, math.degrees(lo), math.degrees(hi), **kw))


def _safe_interval(pol: PolicyRegion) -> Optional[Tuple[float, float]]:
    """The region's safe interval (radians), or θ ± margin, or None when neither is recorded."""
    si = pol.safe_interval
    if si is not None and si.hi > si.lo:
        return si.lo, si.hi
    if pol.margin > 0:
        return pol.direction - pol.margin, pol.direction + pol.margin
    return None


def _deg_text(theta: float) -> str:
    """``"−45°"`` (a true minus sign), the angle wrapped to (−180°, 180°]."""
    d = math.degrees(math.atan2(math.sin(theta), math.cos(theta)))
    d = 0.0 if abs(d) < 0.05 else d
    return f"{d:.0f}°".replace("-", "−")


def render_policy(
    ax,
    space: FreeSpace,
    policy: Sequence,
    *,
    eps_v: float = 0.0,
    view=None,
    marks: Optional[list] = None,
) -> list:
    """Fill the policy regions of one level (:class:`~finemotion.model.PolicyRegion`
    objects or their dicts) coloured by command, with the command drawn in each
    region's own part (:func:`command_anchor`): an arrow along θ, the cone
    θ ± ε_v of the velocities the controller may produce, and the wider cone of
    the region's safe interval (θ ± margin: every command in it still
    certifies).  Returns legend handles (one per command).

    ``view`` (xmin, ymin, xmax, ymax), the part of the plane shown, sizes the
    arrows and keeps them inside it (default: the workspace).  The labels
    (``"1: θ = −45° ± 19.6°"``) need the figure's final layout to be placed
    clear of each other and of the arrows: with ``marks`` (a list) they are
    appended to it for :func:`place_labels`; without, they are placed at once.
    """
    policy = [PolicyRegion.coerce(p) for p in policy]
    colors = _direction_colors(policy)
    view = tuple(view) if view is not None else tuple(space.workspace)
    diag = math.hypot(view[2] - view[0], view[3] - view[1])
    handles, seen, found = [], set(), []
    for ri, pol in enumerate(policy):
        geom = area_union(pol.observation)
        if geom.is_empty:
            continue
        done = pol.done or pol.failed  # no motion is issued from either
        theta = pol.direction
        color = DONE_COLOR if pol.done else FAILED_COLOR if pol.failed else colors[round(theta, 9)]
        _add_region(ax, geom, facecolor=color, edgecolor=color, alpha=0.30, linewidth=1.0, zorder=2)
        path = _polygon_path(geom)
        if path is not None:  # a crisp outline over the translucent fill
            ax.add_patch(PathPatch(path, facecolor="none", edgecolor=color, linewidth=1.2, zorder=2.5))
        anchor, room = command_anchor(policy, ri, space, view)
        safe = None if done else _safe_interval(pol)
        if anchor is not None and not done:
            x, y = anchor
            # Long enough to read its cones; near a narrow region's widest part it may reach past it.
            length = min(0.08 * diag, max(2.5 * room, 0.065 * diag))
            dx, dy = length * math.cos(theta), length * math.sin(theta)
            tail, head = (x - dx / 2, y - dy / 2), (x + dx / 2, y + dy / 2)
            if safe is not None:
                _cone(
                    ax,
                    tail,
                    length,
                    *safe,
                    facecolor=color,
                    alpha=0.16,
                    edgecolor=color,
                    linewidth=1.0,
                    linestyle=(0, (3, 2)),
                    zorder=10,
                )
            if eps_v > 0:
                _cone(
                    ax,
                    tail,
                    length,
                    theta - eps_v,
                    theta + eps_v,
                    facecolor=color,
                    alpha=0.55,
                    edgecolor="none",
                    zorder=10.5,
                )
            ax.add_patch(
                FancyArrowPatch(
                    tail,
                    head,
                    arrowstyle="-|>",
                    mutation_scale=16,
                    color="black",
                    linewidth=2.2,
                    zorder=11,
                    gid=f"command-{ri}",
                )
            )
            text = f"{ri}: θ = {_deg_text(theta)}"
            if safe is not None:
                text += f" ± {math.degrees((safe[1] - safe[0]) / 2):.1f}°"
            if pol.skip_levels:
                text += f", skips {pol.skip_levels}"
            found.append(CommandMark(ri, anchor, tail, head, text, color))
        elif anchor is not None:
            found.append(CommandMark(ri, anchor, None, None, f"{ri}: {'done' if pol.done else 'failed'}", color))
        key = "done" if pol.done else "failed" if pol.failed else round(theta, 9)
        if key not in seen:
            seen.add(key)
            label = (
                "policy region: sensed position here ⇒ done (in the goal, recognized)"
                if pol.done
                else "policy region: sensed position here ⇒ failed (goal missed, recognized)"
                if pol.failed
                else f"policy region: sensed position here ⇒ command θ = {math.degrees(theta):.1f}°"
                + (f" (margin ± {math.degrees((safe[1] - safe[0]) / 2):.1f}°)" if safe is not None else "")
                + (
                    f", skipping {pol.skip_levels} level{'s' * (pol.skip_levels != 1)} (ends in a lower subgoal)"
                    if pol.skip_levels
                    else ""
                )
            )
            handles.append(Patch(facecolor=color, edgecolor=color, alpha=0.45, label=label))
    if marks is None:
        place_labels(ax, found)
    else:
        marks.extend(found)
    return handles


#: Directions (degrees, relative to the arrow) tried for a label, in order:
#: beside the arrow first, then beyond its head, behind its tail, and between.
_LABEL_SIDES = (90, -90, 0, 180, 45, -45, 135, -135)
#: Distances tried (multiples of the arrow's half length in display units, at least 12 px).
_LABEL_DISTANCES = (0.35, 0.8, 1.4, 2.2, 3.2)


def _renderer(fig: Figure):
    """The figure's renderer (Agg's, or whatever its canvas draws with)."""
    get = getattr(fig.canvas, "get_renderer", None)
    return get() if get is not None else fig._get_renderer()


def _display_box(bb, pad: float):
    return box(bb.x0 - pad, bb.y0 - pad, bb.x1 + pad, bb.y1 + pad)


def label_boxes(ax, renderer=None) -> list:
    """The display-coordinate boxes (shapely) of the command labels of ``ax``
    (texts whose gid starts with ``label-``), bounding-box patch included."""
    renderer = renderer or _renderer(ax.figure)
    out = []
    for t in ax.texts:
        if (t.get_gid() or "").startswith("label-"):
            patch = t.get_bbox_patch()
            bb = patch.get_window_extent(renderer) if patch is not None else t.get_window_extent(renderer)
            out.append(_display_box(bb, 0.0))
    return out


def place_labels(ax, marks: Sequence[CommandMark], *, fontsize: float = 8.0) -> list:
    """Put each mark's label beside its anchor where it overlaps no other
    label, no arrow and stays inside the axes; returns the texts.

    A simple deterministic placement, in display coordinates (so call it once
    the figure's layout is final): candidate centres at increasing distances
    from the anchor in the directions :data:`_LABEL_SIDES` relative to the
    arrow; the first whose box is free wins, else the one overlapping least.
    """
    if not marks:
        return []
    fig = ax.figure
    renderer = _renderer(fig)
    to_px = ax.transData.transform
    to_data = ax.transData.inverted().transform
    frame = _display_box(ax.get_window_extent(renderer), -2.0)
    px = fig.dpi / 72.0
    blocked = []  # arrows (shaft and head), as display-space geometry
    for m in marks:
        if m.tail is not None:
            (x0, y0), (x1, y1) = to_px([m.tail, m.head])
            blocked.append(LineString([(x0, y0), (x1, y1)]).buffer(5.0 * px))
    placed = []
    texts = []
    for m in marks:
        t = ax.text(
            *m.anchor,
            m.text,
            fontsize=fontsize,
            color="black",
            zorder=12,
            ha="center",
            va="center",
            gid=f"label-{m.region}",
            bbox=dict(boxstyle="round,pad=0.2", facecolor="white", edgecolor=m.color, alpha=0.9),
        )
        bb = t.get_window_extent(renderer)
        w, h = bb.width + 5 * px, bb.height + 5 * px  # the bounding-box patch's pad, and a little air
        ax_, ay_ = to_px([m.anchor])[0]
        if m.tail is not None:
            (x0, y0), (x1, y1) = to_px([m.tail, m.head])
            alpha = math.atan2(y1 - y0, x1 - x0)
            half = max(math.hypot(x1 - x0, y1 - y0) / 2, 12.0 * px)
        else:
            alpha, half = 0.0, 12.0 * px
        best, best_cost = (ax_, ay_), math.inf
        for dist in _LABEL_DISTANCES:
            for side in _LABEL_SIDES:
                phi = alpha + math.radians(side)
                ux, uy = math.cos(phi), math.sin(phi)
                # Push the box out until its nearest edge is ``dist * half`` away along phi.
                reach = dist * half + 0.5 * (abs(ux) * w + abs(uy) * h)
                cx, cy = ax_ + reach * ux, ay_ + reach * uy
                cand = box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
                cost = sum(cand.intersection(g).area for g in (*blocked, *placed))
                cost += cand.difference(frame).area
                if cost < best_cost - 1e-9:
                    best, best_cost = (cx, cy), cost
                if cost <= 0:
                    break
            if best_cost <= 0:
                break
        cx, cy = best
        t.set_position(tuple(to_data([(cx, cy)])[0]))
        placed.append(box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2))
        texts.append(t)
    return texts


def strategy_view(task: Task, space: FreeSpace, strategy, index: int, runs: Sequence = ()):
    """The part of the plane a level's picture shows: its policy regions,
    subgoals, start, goal and drawn motions with a margin, within the
    workspace (a little beyond it, so that its outline shows)."""
    strategy = Strategy.coerce(strategy)
    lv = strategy.levels[index]
    parts = [Polygon(task.start).intersection(space.region), Polygon(task.goal).intersection(space.region)]
    parts += [area_union(p.observation) for p in lv.policy]
    for region in (lv.subgoal, _next_subgoal(strategy, index)):
        areas, segs, corners = _region_geoms(region)
        parts.append(areas)
        parts += [LineString(sg) for sg in segs if sg[0] != sg[1]]
        parts += [box(x, y, x, y) for x, y in corners]
    level = level_number(strategy, index)
    for run in runs:
        for m in run.motions:
            if m.level == level and len(m.path) >= 2:
                parts.append(LineString(m.path))
    parts = [g for g in parts if g is not None and not g.is_empty]
    wx0, wy0, wx1, wy1 = space.workspace
    pad_w = 0.03 * max(wx1 - wx0, wy1 - wy0)
    if not parts:
        return (wx0 - pad_w, wy0 - pad_w, wx1 + pad_w, wy1 + pad_w)
    x0, y0, x1, y1 = unary_union(parts).bounds
    pad = max(0.12 * max(x1 - x0, y1 - y0), 0.04 * max(wx1 - wx0, wy1 - wy0))
    x0, y0, x1, y1 = (
        max(x0 - pad, wx0 - pad_w),
        max(y0 - pad, wy0 - pad_w),
        min(x1 + pad, wx1 + pad_w),
        min(y1 + pad, wy1 + pad_w),
    )
    return (x0, y0, x1, y1)


def _region_point(region: Optional[Region]) -> Optional[Tuple[float, float]]:
    """A point of a region: its first corner, else the middle of its first interval, else inside its areas."""
    areas, segs, corners = _region_geoms(region)
    if corners:
        return corners[0]
    if segs:
        (a, b) = segs[len(segs) // 2]
        return ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
    if not areas.is_empty:
        p = areas.representative_point()
        return (p.x, p.y)
    return None


def render_sensing_disk(ax, center: Tuple[float, float], eps_c: float, *, zorder: float = 15) -> None:
    """The sensing disk at ``center``: every position the robot may sense there (radius ε_c)."""
    if eps_c <= 0:
        return
    ax.add_patch(
        Circle(
            center,
            eps_c,
            facecolor=SENSING_COLOR,
            alpha=0.2,
            edgecolor=SENSING_COLOR,
            linewidth=1.2,
            linestyle=(0, (2, 1.5)),
            zorder=zorder,
        )
    )
    ax.plot(*center, "o", color=SENSING_COLOR, markersize=3.0, zorder=zorder + 0.1)


def glossary_handles(
    task: Task, level: Optional[int] = None, *, what: str = "places", eps_v: bool = True, commands: bool = True
) -> list:
    """Legend entries that define the glyphs of a strategy picture in plain words.

    ``level`` l names the subgoals R^l and R^(l-1) (None: R^l in general);
    ``what`` says whether R^l is made of ``"places"`` (surfaces and corners)
    or ``"areas"``; without ``commands`` (a level that issues no motion) the
    arrow and its cones are left out.
    """
    unit = length_unit_name(task)
    if level is None:
        r_this = "$R^l$: subgoal of level $l$, where level $l$'s motion starts"
        r_next = "$R^{l-1}$: where that motion must end ($R^0$: the goal)"
    else:
        r_this = f"$R^{{{level}}}$: subgoal of level {level}, where its motion starts ({what})"
        r_next = (
            "$R^0$: the goal, where this last motion must end"
            if level == 1
            else f"$R^{{{level - 1}}}$: subgoal of level {level - 1}, where this motion must end"
        )
    handles = _task_legend_handles() + [
        Line2D(
            [],
            [],
            color=SUBGOAL_COLOR,
            linewidth=4.0,
            marker="o",
            markersize=6,
            linestyle=(0, (6, 3)) if what == "areas" else "-",
            label=r_this,
        ),
        Line2D([], [], color=NEXT_COLOR, linewidth=3.0, marker="D", markersize=5, label=r_next),
    ]
    if commands:
        handles.append(
            Line2D([], [], color="black", linewidth=2.0, marker=">", markersize=5, label="arrow: commanded direction θ")
        )
    if commands and eps_v:
        handles.append(
            Patch(
                facecolor="#777777",
                alpha=0.55,
                edgecolor="none",
                label=f"θ ± ε_v (ε_v = {math.degrees(task.eps_v):.1f}°): velocities the controller may produce",
            )
        )
    if commands:
        handles.append(
            Patch(
                facecolor="#777777",
                alpha=0.16,
                edgecolor="#555555",
                linestyle=(0, (3, 2)),
                label="θ ± margin: commands that still certify (safe interval)",
            )
        )
    if task.eps_c > 0:
        handles.append(
            Patch(
                facecolor=SENSING_COLOR,
                alpha=0.2,
                edgecolor=SENSING_COLOR,
                linestyle=(0, (2, 1.5)),
                label=f"sensing disk (radius ε_c = {task.eps_c:g} {unit}): where the sensed position may be",
            )
        )
    return handles


def render_strategy_level(
    ax, task: Task, space: FreeSpace, strategy, index: int, runs: Sequence = (), *, marks: Optional[list] = None
) -> Tuple[list, Tuple[int, int]]:
    """Draw level ``strategy.levels[index]``: C-space, its policy regions
    coloured by command (arrow, ε_v cone and safe-interval cone in each), the
    subgoal R^l, the next subgoal R^(l-1) (the goal for level 1), the motions
    of ``runs`` (:func:`finemotion.cli.strategies.closed_loop_runs`) that
    executed this level and the sensing disk at the first one's start.

    Returns the legend handles (:func:`glossary_handles` first) and the
    numbers of drawn motions of successful and failed runs.  ``marks``: as
    for :func:`render_policy` (the command labels wait for :func:`place_labels`).
    """
    strategy = Strategy.coerce(strategy)
    lv = strategy.levels[index]
    level = level_number(strategy, index)
    view = strategy_view(task, space, strategy, index, runs)
    render_task(ax, task, space)
    handles = render_policy(ax, space, lv.policy, eps_v=task.eps_v, view=view, marks=marks)
    render_region(ax, lv.subgoal, color=SUBGOAL_COLOR, linewidth=5.0, markersize=8)
    render_region(
        ax, _next_subgoal(strategy, index), color=NEXT_COLOR, linewidth=3.0, marker="D", markersize=6, zorder=9.2
    )
    ok = bad = rec = earlier = 0
    disk_at = None
    for run in runs:
        for m in run.motions:
            if m.level > level and len(m.path) >= 2:  # how the robot got here, for context
                pts = np.asarray(m.path, float)
                ax.plot(pts[:, 0], pts[:, 1], color="#8a8a8a", linewidth=0.8, alpha=0.7, zorder=12)
                earlier += 1
            if m.level != level or len(m.path) < 1:
                continue
            pts = np.asarray(m.path, float)
            if disk_at is None:
                disk_at = (float(pts[0, 0]), float(pts[0, 1]))
            # An error-detection strategy's recognized failure is an outcome it claims, not a failed run.
            recognized = not run.success and run.reason.startswith("recognized failure")
            c = TRAJ_OK_COLOR if run.success else TRAJ_RECOGNIZED_COLOR if recognized else TRAJ_FAIL_COLOR
            ax.plot(pts[:, 0], pts[:, 1], color=c, linewidth=1.1, alpha=0.9, zorder=13)
            ax.plot(pts[0, 0], pts[0, 1], "o", color=c, markersize=3.2, zorder=14)
            ax.plot(
                pts[-1, 0],
                pts[-1, 1],
                "s" if run.success else "D" if recognized else "x",
                color=c,
                markersize=3.5 if run.success or recognized else 6,
                zorder=14,
            )
            if run.success:
                ok += 1
            elif recognized:
                rec += 1
            else:
                bad += 1
    if disk_at is None:
        disk_at = _region_point(lv.subgoal)
    if disk_at is not None:
        render_sensing_disk(ax, disk_at, task.eps_c)
    ax.set_xlim(view[0], view[2])
    ax.set_ylim(view[1], view[3])
    ax.set_aspect("equal", adjustable="box")
    what = "areas" if lv.subgoal is not None and lv.subgoal.areas else "places"
    commands = any(not (p.done or p.failed) for p in lv.policy)
    legend = glossary_handles(task, level, what=what, eps_v=task.eps_v > 0, commands=commands) + handles
    if ok:
        legend.append(
            Line2D(
                [],
                [],
                color=TRAJ_OK_COLOR,
                marker="s",
                markersize=3.2,
                linewidth=1.0,
                label=f"simulated motion, run succeeded ({ok})",
            )
        )
    if rec:
        legend.append(
            Line2D(
                [],
                [],
                color=TRAJ_RECOGNIZED_COLOR,
                marker="D",
                markersize=3.5,
                linewidth=1.0,
                label=f"simulated motion, failure recognized ({rec})",
            )
        )
    if bad:
        legend.append(
            Line2D(
                [],
                [],
                color=TRAJ_FAIL_COLOR,
                marker="x",
                markersize=5,
                linewidth=1.0,
                label=f"simulated motion, run failed ({bad})",
            )
        )
    if earlier:
        legend.append(Line2D([], [], color="#8a8a8a", linewidth=0.8, label="earlier motions of those runs"))
    return legend, (ok, bad)


def strategy_level_figure(
    task: Task, space: FreeSpace, strategy, index: int, runs: Sequence = (), title: Optional[str] = None
) -> Figure:
    """The whole picture of one strategy level, laid out, labels placed (not saved)."""
    strategy = Strategy.coerce(strategy)
    levels = strategy.levels
    level = level_number(strategy, index)
    lv = levels[index]
    rows = (len(glossary_handles(task, level)) + len(lv.policy) + 4) // 2
    fig, (ax,) = _new_figure(task, space, view=strategy_view(task, space, strategy, index, runs), legend_rows=rows)
    marks: list = []
    legend, _ = render_strategy_level(ax, task, space, strategy, index, runs, marks=marks)
    n = len(levels)
    policy = levels[index].policy
    target = "the goal" if level == 1 else f"$R^{{{level - 1}}}$"
    default = (
        f"{task.name or 'task'}: level {level} of {n} (motion {n - level + 1}) — from $R^{{{level}}}$ "
        f"to {target}\n"
        f"{len(policy)} policy region{'s' * (len(policy) != 1)} chosen by the sensed position;  "
        f"ε_c = {task.eps_c:g},  ε_v = {math.degrees(task.eps_v):.1f}°,  μ = {mu_label(task, space)}"
    )
    ax.set_title(_with_convention(title or default, task), fontsize=10.5)
    fig.legend(handles=legend, loc="outside lower center", ncol=2, fontsize=7.5, frameon=False)
    # Labels are placed in display coordinates: fix the layout first.
    freeze_layout(fig)
    place_labels(ax, marks)
    return fig


def freeze_layout(fig: Figure) -> None:
    """Lay ``fig`` out (constrained layout, to convergence: one pass after a
    draw) and keep that layout from then on, so that display coordinates
    computed now stay true when it is saved."""
    fig.canvas.draw()
    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)
    fig.set_layout_engine("none")
    for ax in fig.axes:
        ax.apply_aspect()


def save_strategy_level_png(
    path: PathLike, task: Task, space: FreeSpace, strategy, index: int, runs: Sequence = (), title: Optional[str] = None
) -> Path:
    """Write the picture of one strategy level (PNG, or SVG for ``.svg``)."""
    return _save(strategy_level_figure(task, space, strategy, index, runs, title), path)


def strategy_png_paths(out: PathLike, strategy, *, prefix: Optional[str] = None) -> List[Path]:
    """The file names :func:`save_strategy_pngs` writes, highest level first.

    With ``prefix`` (``out`` a directory): ``out/PREFIX-level-L.png``.  Without
    (``out`` a file): ``out`` itself for a one-level strategy, else
    ``STEM-level-L.SUFFIX`` next to it.
    """
    strategy = Strategy.coerce(strategy)
    levels = [level_number(strategy, i) for i in range(len(strategy.levels))]
    out = Path(out)
    if prefix is not None:
        return [out / f"{prefix}-level-{lv}.png" for lv in levels]
    if len(levels) == 1:
        return [out]
    return [out.with_name(f"{out.stem}-level-{lv}{out.suffix}") for lv in levels]


def save_strategy_pngs(
    out: PathLike, task: Task, space: FreeSpace, strategy, runs=(), *, prefix: Optional[str] = None
) -> List[Path]:
    """One picture per level of ``strategy`` (a :class:`~finemotion.model.Strategy`
    or its dict; names: :func:`strategy_png_paths`).

    ``runs`` is one sequence of runs drawn in every picture, or a dict from
    level index (0 = highest level) to the runs for that picture.
    """
    strategy = Strategy.coerce(strategy)
    paths = strategy_png_paths(out, strategy, prefix=prefix)
    return [
        save_strategy_level_png(p, task, space, strategy, i, runs.get(i, ()) if isinstance(runs, dict) else runs)
        for i, p in enumerate(paths)
    ]


# ---------------------------------------------------------------------------
# Tolerance design (finemotion tolerance)
# ---------------------------------------------------------------------------

#: Colours of probe outcomes (finemotion.core.tolerancedesign).
OUTCOME_COLORS = {"certified": GOAL_COLOR, "infeasible": CONE_COLOR, "unbacked": "#9e9e9e"}
OUTCOME_LABELS = {
    "certified": "certified strategy",
    "infeasible": "proved infeasible",
    "unbacked": "unbacked (timeout, not certified, aborted)",
}


#: The convention line of the tolerance pictures (their axes are task fields).
_TOLERANCE_UNITS = "lengths (ε_c, δ) in {unit}; angles (ε_v, ε_θ) in radians, as in the task file"


def save_frontier_png(
    path: PathLike, frontier, label: str, title: Optional[str] = None, *, unit: str = "task units"
) -> Path:
    """The probes of a 1-D tolerance search on one axis, coloured by outcome, the final bracket shaded.

    ``frontier`` is a :class:`finemotion.core.tolerancedesign.Frontier`; each
    probe is drawn at its value, raised by the round order so that repeated
    values stay visible.
    """
    fig = Figure(figsize=(8.0, 3.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    seen = set()
    for i, p in enumerate(frontier.probes):
        kind = p.outcome
        ax.scatter(
            [p.value],
            [i + 1],
            color=OUTCOME_COLORS.get(kind, "#000000"),
            marker={"certified": "o", "infeasible": "X"}.get(kind, "s"),
            s=46,
            zorder=3,
            label=OUTCOME_LABELS.get(kind, kind) if kind not in seen else None,
        )
        seen.add(kind)
    if frontier.backed:
        lo, hi = sorted((frontier.below, frontier.above))
        ax.axvspan(lo, hi, color=STRONG_COLOR, alpha=0.5, zorder=1, label="bracket")
        ax.axvline(frontier.below, color=GOAL_COLOR, lw=1.0, zorder=2)
        ax.axvline(frontier.above, color=CONE_COLOR, lw=1.0, zorder=2)
    ax.set_xlim(frontier.lo - 0.02 * (frontier.hi - frontier.lo), frontier.hi + 0.02 * (frontier.hi - frontier.lo))
    ax.set_xlabel(label)
    ax.set_ylabel("probe")
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    if frontier.backed:
        text = f"certified at {frontier.below:.4g}, infeasible at {frontier.above:.4g}" + (
            "" if frontier.converged else " (not converged)"
        )
    else:
        text = f"no backed bracket: {frontier.stop}"
    ax.set_title((title + "\n" if title else "") + text + "\n" + _TOLERANCE_UNITS.format(unit=unit), fontsize=10)
    return _save(fig, path)


def save_feasibility_map_png(
    path: PathLike,
    xs: Sequence[float],
    ys: Sequence[float],
    grid: Sequence[Sequence],
    xlabel: str,
    ylabel: str,
    title: Optional[str] = None,
    *,
    unit: str = "task units",
) -> Path:
    """A 2-D feasibility map: one cell per grid point, coloured by the motions
    of its certified strategy; proved-infeasible and unbacked cells in their own colours.

    ``grid[j][i]`` is the probe (:class:`finemotion.core.tolerancedesign.Probe`)
    at ``(xs[i], ys[j])``.
    """
    certified = [p.motions for row in grid for p in row if p.outcome == "certified"]
    most = max(certified, default=1)
    greens = colormaps["Greens"]
    shades = [greens(0.35 + 0.55 * (m - 1) / max(1, most - 1)) for m in range(1, most + 1)]
    # Codes: -2 unbacked, -1 infeasible, 1..most motions.
    colors = [OUTCOME_COLORS["unbacked"], OUTCOME_COLORS["infeasible"], "#ffffff"] + shades
    cmap = ListedColormap(colors)
    norm = BoundaryNorm([c - 0.5 for c in range(-2, most + 2)], cmap.N)
    codes = np.array(
        [
            [p.motions if p.outcome == "certified" else -1 if p.outcome == "infeasible" else -2 for p in row]
            for row in grid
        ]
    )

    def edges(v: Sequence[float]) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        if len(v) == 1:
            return np.array([v[0] - 0.5, v[0] + 0.5])
        mid = (v[1:] + v[:-1]) / 2
        return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])

    fig = Figure(figsize=(6.4, 5.4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.pcolormesh(edges(xs), edges(ys), codes, cmap=cmap, norm=norm, edgecolors="#ffffff", linewidth=1.0)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            c = codes[j][i]
            ax.text(x, y, str(c) if c > 0 else "×" if c == -1 else "?", ha="center", va="center", fontsize=9)
    handles = [Patch(color=shades[m - 1], label=f"certified, {m} motion(s)") for m in sorted(set(certified))]
    handles += [
        Patch(color=OUTCOME_COLORS["infeasible"], label=OUTCOME_LABELS["infeasible"]),
        Patch(color=OUTCOME_COLORS["unbacked"], label=OUTCOME_LABELS["unbacked"]),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=2, fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(
        (title + "\n" if title else "") + "feasibility map\n" + _TOLERANCE_UNITS.format(unit=unit), fontsize=10
    )
    return _save(fig, path)
