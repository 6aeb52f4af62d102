"""Strategy files for the command line: reading, writing, words and tables.

A strategy file is the canonical proto3 JSON form of ``finemotion.v1.Strategy``
(top level ``levels``, highest level first), read as the typed model
:class:`finemotion.model.Strategy`.  This module

* reads one and checks its shape (:func:`read_strategy`): JSON, the message's
  fields and types (:meth:`finemotion.model.Strategy.from_dict`), and what the
  executor and checker need to read it (levels with policies, finite
  directions, polygons of at least three finite points, consistent-cell
  indices inside their level);
* writes one in canonical form (:func:`write_strategy`: zero-valued fields
  left out, as protobuf writes them);
* describes a strategy in words (:func:`describe`, :func:`strategy_lines`) and
  a certificate as a table (:func:`certificate_lines`);
* adds what a hand-written strategy lacks — consistent cells and witnesses —
  from untrusted builders (:func:`add_missing_evidence`, which is
  :func:`finemotion.core.pipeline.complete_evidence`);
* runs a few closed-loop executions with full paths for pictures
  (:func:`closed_loop_runs`; :mod:`finemotion.core.closedloop` gives the statistics).

Every function takes a strategy (or certificate) as the model object or its
JSON dict.  Nothing here decides whether a
strategy is correct: that is the certificate checker's job
(:func:`finemotion.core.certify.check`).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import shapely
from shapely.geometry import Point as ShPoint, Polygon

from finemotion import model
from finemotion.core import pipeline
from finemotion.model import (
    Area,
    Certificate,
    Claim,
    Counterexample,
    ModelAssumptions,
    ModelError,
    ObligationKind,
    PolicyRegion,
    PredicateKind,
    Region,
    SimulationReport,
    Strategy,
    TerminationPredicate,
    Vec2,
    Verdict,
)
from finemotion.core.closedloop import sample_starts
from finemotion.core.simulate import DamperWorld, simulate_motion, standard_histories
from finemotion.executor import Executor, StrategyFault
from finemotion.strategymodel import validate_strategy

PathLike = Union[str, os.PathLike]

#: How an obligation kind, verdict and method are printed.
KIND_NAMES = {
    ObligationKind.COVERAGE: "coverage",
    ObligationKind.POLICY_TOTALITY: "totality",
    ObligationKind.PRE_IMAGE: "pre-image",
    ObligationKind.TERMINATION: "termination",
    ObligationKind.RECOGNITION: "recognition",
}
# The table keeps a verdict's short word; the certificate's JSON spells the
# enum value (VERDICT_PROVED).  An unspecified verdict is spelled out: it is
# never a word a reader could take for a decision.
VERDICT_NAMES = {Verdict.PROVED: "PROVED", Verdict.REFUTED: "REFUTED", Verdict.UNKNOWN: "UNKNOWN"}
PROVED = VERDICT_NAMES[Verdict.PROVED]
METHOD_NAMES = {
    model.Method.EXACT_RATIONAL: "exact rational",
    model.Method.Z3_LRA: "z3 (LRA)",
    model.Method.SIMULATION: "simulation",
}

_ORIGIN = Vec2()
_NO_REGION = Region()
_NO_PREDICATE = TerminationPredicate()
_NO_ASSUMPTIONS = ModelAssumptions()


class StrategyFileError(ValueError):
    """A strategy file that cannot be used; the message names the problem."""


# ---------------------------------------------------------------------------
# Reading and writing
# ---------------------------------------------------------------------------


def canonical(strategy: Any) -> dict:
    """The canonical proto3 JSON form of a strategy (a model object or a dict).

    Raises ``StrategyFileError`` when the dict is not a ``Strategy``.
    """
    try:
        return Strategy.coerce(strategy).to_dict()
    except ModelError as e:
        raise StrategyFileError(f"not a finemotion.v1.Strategy: {e}") from None


def shape_problems(strategy: Strategy) -> List[str]:
    """What keeps the executor or the checker from reading ``strategy`` ("field: reason")."""
    out = [f"{v.field}: {v.description}" for v in validate_strategy(strategy)]
    for li, level in enumerate(strategy.levels):
        # Without a cells list each piece of the subgoal is one cell (as the checker reads it).
        sg = level.subgoal or _NO_REGION
        n = len(level.cells) or len(sg.intervals) + len(sg.corners) + len(sg.areas)
        what = "cells" if level.cells else "subgoal pieces"
        for ri, region in enumerate(level.policy):
            bad = [i for i in region.consistent_cells if not 0 <= i < n]
            if bad:
                out.append(
                    f"strategy.levels[{li}].policy[{ri}].consistent_cells: index {bad[0]} is outside "
                    f"the level's {n} {what}"
                )
    return out


def read_strategy(path: PathLike) -> Strategy:
    """Read and shape-check a strategy file.

    Raises
    ------
    StrategyFileError
        The file cannot be read, is not JSON, is not a ``Strategy`` message
        (the message names the field, as :class:`finemotion.model.ModelError`
        does), or lacks what the executor and the checker need.
    """
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise StrategyFileError(f"strategy {path}: cannot read file: {getattr(e, 'strerror', None) or e}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise StrategyFileError(f"strategy {path}: not JSON: {e.msg} at line {e.lineno}, column {e.colno}") from None
    if not isinstance(data, dict):
        raise StrategyFileError(f"strategy {path}: a strategy must be a JSON object, got {type(data).__name__}")
    alias = model.proto_name_field(data)
    if alias:
        # The model would accept it as the proto name, so the checker would
        # read a strategy that a robot-side reader of lowerCamel JSON does not.
        raise StrategyFileError(
            f"strategy {path}: {alias}: field names must be proto3 JSON's lowerCamelCase "
            "(a reader of the raw JSON may know only those)"
        )
    try:
        strategy = Strategy.from_dict(data)
    except ModelError as e:
        raise StrategyFileError(f"strategy {path}: not a finemotion.v1.Strategy: {e.field}: {e.reason}") from None
    problems = shape_problems(strategy)
    if problems:
        more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
        raise StrategyFileError(f"strategy {path}: " + "; ".join(problems[:3]) + more)
    return strategy


def write_strategy(path: PathLike, strategy: Any) -> str:
    """Write ``strategy`` in canonical form (one JSON object, newline-terminated)."""
    text = json.dumps(canonical(strategy), indent=1) + "\n"
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    return str(path)


# Completing a hand-written strategy's evidence and building the replay are
# steps of the core's one certification pipeline (finemotion.core.pipeline).
Completion = pipeline.Evidence
add_missing_evidence = pipeline.complete_evidence
make_replay = pipeline.make_replay


# ---------------------------------------------------------------------------
# Words
# ---------------------------------------------------------------------------


def _polys(areas: Sequence[Area]):
    out = []
    for a in areas:
        ext = list(a.exterior.coords) if a.exterior is not None else []
        holes = [list(h.coords) for h in a.holes]
        if len(ext) >= 3:
            out.append(Polygon(ext, [h for h in holes if len(h) >= 3]))
    return out


def area_union(areas: Sequence[Area]):
    """The union of a list of areas as a shapely geometry (possibly empty)."""
    polys = [p if p.is_valid else p.buffer(0) for p in _polys(areas)]
    return shapely.union_all(polys) if polys else Polygon()


def _bbox(geom) -> Optional[List[float]]:
    if geom is None or geom.is_empty:
        return None
    return [float(v) for v in geom.bounds]


def region_summary(region: Optional[Region]) -> dict:
    """Sizes of a region: interval count and length, corners, areas and area."""
    region = region or _NO_REGION
    intervals = region.intervals
    # An interval without an end point reads it as the origin, as the message does.
    ends = [((s.a or _ORIGIN).xy, (s.b or _ORIGIN).xy) for s in intervals]
    length = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in ends)
    union = area_union(region.areas)
    pts = [p for pair in ends for p in pair] + [c.xy for c in region.corners]
    bounds = _bbox(union)
    if pts:
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        b = [min(xs), min(ys), max(xs), max(ys)]
        bounds = (
            b
            if bounds is None
            else [min(b[0], bounds[0]), min(b[1], bounds[1]), max(b[2], bounds[2]), max(b[3], bounds[3])]
        )
    return {
        "intervals": len(intervals),
        "interval_length": length,
        "corners": len(region.corners),
        "areas": len(region.areas),
        "area": float(union.area),
        "bbox": bounds,
    }


def predicate_text(pred: Optional[TerminationPredicate]) -> str:
    """A termination predicate in words."""
    pred = pred or _NO_PREDICATE
    if pred.kind is PredicateKind.STICK:
        return f"stop when the speed stays below {pred.speed_threshold:g} × nominal for {pred.settle_time:g} s"
    if pred.kind is PredicateKind.POSITION:
        return (
            f"stop when every position within {pred.ball_radius:g} of the observed one lies in the goal, "
            f"or when the speed stays below {pred.speed_threshold:g} × nominal for {pred.settle_time:g} s"
        )
    if pred.kind is PredicateKind.VELOCITY:
        return (
            f"stop when the observed velocity's component along {pred.velocity_axis:.6g} rad lies in "
            f"[{pred.velocity_min:g}, {pred.velocity_max:g}] × nominal, "
            f"or when the speed stays below {pred.speed_threshold:g} × nominal for {pred.settle_time:g} s"
        )
    if pred.kind is PredicateKind.TIME:
        return f"stop after {pred.max_duration:g} s"
    return "no termination predicate"


def _region_entry(ri: int, pol: PolicyRegion) -> dict:
    obs = area_union(pol.observation)
    entry = {
        "region": ri,
        "observation_bbox": _bbox(obs),
        "observation_area": float(obs.area),
        "observation_pieces": len(pol.observation),
        "consistent_cells": len(pol.consistent_cells),
    }
    if pol.done:
        entry["done"] = True
        return entry
    if pol.failed:
        entry.update({"done": False, "failed": True, "failure": pol.failure or "recognized failure"})
        return entry
    theta, safe = pol.direction, pol.safe_interval
    entry.update(
        {
            "done": False,
            "direction_deg": math.degrees(theta),
            "direction_rad": theta,
            "safe_interval_deg": [math.degrees(safe.lo), math.degrees(safe.hi)] if safe is not None else None,
            "margin_deg": math.degrees(pol.margin),
            "predicate": predicate_text(pol.predicate),
            "witness_pieces": len(pol.witness.pieces) if pol.witness is not None else 0,
            "skip_levels": pol.skip_levels,
        }
    )
    return entry


def level_number(strategy: Strategy, index: int) -> int:
    """The number of level ``index`` (0 = highest); proto3's absent 0 means its position from the end."""
    return strategy.levels[index].level or len(strategy.levels) - index


def describe(strategy: Any) -> dict:
    """A strategy summarized level by level (what the text and ``--json`` print)."""
    strategy = Strategy.coerce(strategy)
    out = [
        {
            "level": level_number(strategy, li),
            "subgoal": region_summary(lv.subgoal),
            "policy": [_region_entry(ri, pol) for ri, pol in enumerate(lv.policy)],
        }
        for li, lv in enumerate(strategy.levels)
    ]
    a = strategy.assumptions or _NO_ASSUMPTIONS
    return {
        "task": strategy.task_name,
        # A level whose regions are all done or failed issues no motion (error detection's verdict).
        "motions": sum(1 for lv in strategy.levels if any(not p.done and not p.failed for p in lv.policy)),
        "levels": out,
        "assumptions": {"eps_c": a.position_uncertainty, "eps_v": a.velocity_angle, "friction": a.friction},
    }


def _num(v: float) -> str:
    return f"{v:.3g}" if abs(v) < 1e-3 or abs(v) >= 1e4 else f"{v:.2f}".rstrip("0").rstrip(".")


def _box_text(b: Optional[Sequence[float]]) -> str:
    if not b:
        return "nowhere"
    return f"x ∈ [{_num(b[0])}, {_num(b[2])}], y ∈ [{_num(b[1])}, {_num(b[3])}]"


def subgoal_text(s: dict) -> str:
    """``"22 intervals (length 9.6), 4 corners"`` etc. for a region summary."""
    parts = []
    if s["intervals"]:
        parts.append(
            f"{s['intervals']} C-surface interval{'s' * (s['intervals'] != 1)} "
            f"(total length {_num(s['interval_length'])})"
        )
    if s["corners"]:
        parts.append(f"{s['corners']} corner{'s' * (s['corners'] != 1)}")
    if s["areas"]:
        parts.append(f"{s['areas']} area{'s' * (s['areas'] != 1)} (area {_num(s['area'])})")
    return (", ".join(parts) or "empty") + (f"; {_box_text(s['bbox'])}" if s["bbox"] else "")


def _verdict_only(level: dict) -> bool:
    """Whether a described level only says done or failed (error detection's verdict): it issues no motion."""
    return all(r["done"] or r.get("failed") for r in level["policy"])


def _motion_levels_text(d: dict) -> str:
    """Which levels issue motions ("levels 3 … 1", "level 2"): not the verdict level of error detection."""
    labels = [lv["level"] for lv in d["levels"] if not _verdict_only(lv)]
    if not labels:
        return "no level"
    return f"levels {labels[0]} … {labels[-1]}" if len(labels) > 1 else f"level {labels[0]}"


def strategy_lines(strategy: dict) -> List[str]:
    """The strategy in words, one level after the other."""
    d = describe(strategy)
    a = d["assumptions"]
    n = d["motions"]
    lines = [
        f"strategy for {d['task'] or 'the task'}: {n} motion{'s' * (n != 1)} "
        f"({_motion_levels_text(d)}); ε_c = {a['eps_c']:g}, ε_v = {a['eps_v']:g} rad "
        f"({math.degrees(a['eps_v']):.1f}°), μ ≤ {a['friction']:g} nominal"
    ]
    for lv in d["levels"]:
        level = lv["level"]
        nxt = "the goal" if level == 1 else f"R^{level - 1}"
        lines.append(f"level {level}: the robot is in R^{level} = {subgoal_text(lv['subgoal'])}")
        if _verdict_only(lv):
            lines.append(
                "  no motion: reads its position c* and says done where it proves the goal reached, "
                "failed (a recognized failure) elsewhere"
            )
        else:
            lines.append(
                f"  reads its position c* and commands by region ({len(lv['policy'])} region"
                f"{'s' * (len(lv['policy']) != 1)}); the motion ends in {nxt}"
            )
        for r in lv["policy"]:
            where = (
                f"c* in {_box_text(r['observation_bbox'])} (area {_num(r['observation_area'])}, "
                f"{r['observation_pieces']} convex piece{'s' * (r['observation_pieces'] != 1)})"
            )
            if r["done"]:
                lines.append(f"  region {r['region']}: {where}: done, the goal is recognized")
                continue
            if r.get("failed"):
                lines.append(f"  region {r['region']}: {where}: failed ({r['failure']})")
                continue
            safe = r["safe_interval_deg"]
            safe_text = f"safe [{safe[0]:.1f}°, {safe[1]:.1f}°], " if safe else ""
            lines.append(f"  region {r['region']}: {where}")
            lines.append(
                f"    command θ = {r['direction_deg']:.1f}° ({safe_text}margin {r['margin_deg']:.1f}°); "
                f"{r['predicate']}"
            )
            skip = r.get("skip_levels", 0)
            if skip:
                to = level - 1 - skip
                lines.append(
                    f"    skips {skip} level{'s' * (skip != 1)}: this motion ends in "
                    f"{'the goal' if to == 0 else f'R^{to}'} (the observation already tells which way to go)"
                )
    return lines


# ---------------------------------------------------------------------------
# Certificates
# ---------------------------------------------------------------------------


def obligation_rows(certificate: Any) -> List[dict]:
    """One plain row per obligation: kind, level, region, verdict, method, seconds, detail,
    counterexample (its JSON dict, or None)."""
    return [
        {
            "kind": KIND_NAMES.get(o.kind, o.kind.name.lower()),
            "level": o.level,
            "region": "-" if o.region < 0 else str(o.region),
            "verdict": VERDICT_NAMES.get(o.verdict, o.verdict.value),
            "method": METHOD_NAMES.get(o.method, "?"),
            "seconds": o.seconds,
            "detail": o.detail,
            "counterexample": o.counterexample.to_dict() if o.counterexample is not None else None,
        }
        for o in Certificate.coerce(certificate).obligations
    ]


def _pt(p: Optional[Vec2]) -> str:
    if p is None:
        return "?"
    return f"({p.x:.4g}, {p.y:.4g})"


def counterexample_lines(cex: Counterexample, indent: str = "      ") -> List[str]:
    """A counterexample in words: start, error history, observations, failure."""
    cex = Counterexample.coerce(cex)
    lines = [f"{indent}start {_pt(cex.start)}"]
    if cex.error_history:
        lines.append(f"{indent}error history (rad per motion) " + ", ".join(f"{e:+.4f}" for e in cex.error_history))
    if cex.observations:
        obs = cex.observations
        shown = ", ".join(_pt(p) for p in obs[:6]) + (f", … ({len(obs)} in all)" if len(obs) > 6 else "")
        lines.append(f"{indent}observations {shown}")
    if cex.failure:
        lines.append(f"{indent}failure: {cex.failure}")
    return lines


def coverage_lines(certificate: Certificate) -> List[str]:
    """Which worlds the certificate covers, and each level's robustness radius."""
    t = certificate.tolerances
    if t is None:
        lines = ["  covers: the nominal world (the task states no tolerances)"]
    else:
        frictions = ", ".join(f"[{f.min:g}, {f.max:g}]" for f in t.friction)
        lines = [
            f"  covers: every world within placement δ = {t.geometry:g}, orientation ε_θ = {t.orientation:g} rad, "
            f"friction per obstacle {frictions}"
        ]
    if certificate.robustness:
        radii = "; ".join(f"level {r.level}: {r.radius:.4g}" for r in certificate.robustness)
        lines.append(f"  robustness radius (extra position error beyond ε_c + δ, proved): {radii}")
    if certificate.execution:
        speed = certificate.execution[0].nominal_speed or 1.0
        parts = [
            f"level {e.level}: {e.seconds:.3g} s (to the goal {e.to_goal_seconds:.3g} s)"
            if e.verdict is Verdict.PROVED
            else f"level {e.level}: no bound proved ({e.detail})"
            for e in certificate.execution
        ]
        lines.append(f"  worst-case execution at nominal speed {speed:g} (proved where stated): " + "; ".join(parts))
        stated = [e for e in certificate.execution if e.stated is not Verdict.UNSPECIFIED]
        if stated:
            backed = [e for e in stated if e.stated is Verdict.PROVED]
            lines.append(
                f"  worst-case times the strategy states, backed by these bounds: {len(backed)} of {len(stated)} levels"
            )
            for e in stated:
                if e.stated is not Verdict.PROVED:
                    lines.append(
                        f"    level {e.level}: states {e.stated_seconds:.6g} s "
                        f"(to the goal {e.stated_to_goal_seconds:.6g} s): not backed"
                    )
    if certificate.margins:
        proved = [m for m in certificate.margins if m.verdict is Verdict.PROVED]
        lines.append(
            f"  command margins proved (every command that close is safe): {len(proved)} of {len(certificate.margins)}"
        )
        for m in certificate.margins:
            if m.verdict is not Verdict.PROVED:
                lines.append(
                    f"    level {m.level} region {m.region}: margin {math.degrees(m.margin):.2f}° not proved ({m.detail})"
                )
    return lines


def certificate_lines(certificate: Any) -> List[str]:
    """The certificate as a table, then what was not proved (with counterexamples)."""
    certificate = Certificate.coerce(certificate)
    rows = obligation_rows(certificate)
    counts: Dict[str, int] = {}
    for r in rows:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    tally = ", ".join(f"{counts[v]} {v}" for v in (*VERDICT_NAMES.values(), Verdict.UNSPECIFIED.value) if counts.get(v))
    head = "CERTIFIED: every obligation PROVED" if certificate.certified else "NOT CERTIFIED"
    lines = [
        f"certificate: {head} ({len(rows)} obligations: {tally or 'none'}; checked in {certificate.seconds:.1f} s)"
    ]
    if certificate.claim is Claim.GOAL_OR_RECOGNIZED_FAILURE:
        lines.append(
            "  claim: every execution ends in the goal or in a failure the executor recognizes and reports "
            "(error detection), never done outside the goal"
        )
    lines.extend(coverage_lines(certificate))
    widths = (11, 5, 6, 7, 14, 8)
    lines.append(
        f"  {'obligation':<{widths[0]}} {'level':>{widths[1]}} {'region':>{widths[2]}} "
        f"{'verdict':<{widths[3]}} {'method':<{widths[4]}} {'seconds':>{widths[5]}}  detail"
    )
    for r in rows:
        detail = r["detail"] if len(r["detail"]) <= 100 else r["detail"][:97] + "..."
        lines.append(
            f"  {r['kind']:<{widths[0]}} {r['level']:>{widths[1]}} {r['region']:>{widths[2]}} "
            f"{r['verdict']:<{widths[3]}} {r['method']:<{widths[4]}} {r['seconds']:>{widths[5]}.2f}  "
            f"{detail}"
        )
    failed = [(r, o) for r, o in zip(rows, certificate.obligations) if r["verdict"] != PROVED]
    if failed:
        lines.append(f"not proved ({len(failed)}):")
        for r, o in failed:
            where = f"level {r['level']}" + ("" if r["region"] == "-" else f", region {r['region']}")
            lines.append(f"  {r['kind']} ({where}): {r['verdict']}: {r['detail']}")
            if o.counterexample is not None:
                lines.append("    counterexample:")
                lines.extend(counterexample_lines(o.counterexample))
    return lines


def failed_obligations(certificate: Any) -> List[dict]:
    """The rows of :func:`obligation_rows` whose verdict is not PROVED (none without a certificate)."""
    if certificate is None:
        return []
    return [r for r in obligation_rows(certificate) if r["verdict"] != PROVED]


def simulation_report(report: Any) -> SimulationReport:
    """The typed report of closed-loop runs (:func:`finemotion.core.closedloop.simulate_strategy`'s, or one already typed)."""
    return report if isinstance(report, SimulationReport) else report.to_model()


# ---------------------------------------------------------------------------
# Closed-loop runs with full paths (for pictures)
# ---------------------------------------------------------------------------


@dataclass
class Motion:
    """One motion of a run: the level it executed, the path and how it ended."""

    level: int
    direction: float
    path: List[Tuple[float, float]]
    status: str


@dataclass
class Run:
    """One closed-loop execution of a strategy from ``start``."""

    start: Tuple[float, float]
    success: bool
    reason: str
    motions: List[Motion] = field(default_factory=list)


def _subgoal_points(region: Optional[Region], n: int, rng) -> List[Tuple[float, float]]:
    """``n`` random points of a region: its corners, points on its intervals, in its areas."""
    region = region or _NO_REGION
    union = area_union(region.areas)
    if not union.is_empty:
        return sample_starts(union, n, rng)
    segs = [(s.a.xy, s.b.xy) for s in region.intervals if s.a is not None and s.b is not None]
    corners = [c.xy for c in region.corners]
    lengths = [math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in segs]
    total = sum(lengths)
    pts: List[Tuple[float, float]] = []
    for _ in range(n):
        if corners and (total <= 0 or rng.random() < 0.15):
            pts.append(corners[int(rng.integers(len(corners)))])
            continue
        if total <= 0:
            break
        u = rng.random() * total
        for (a, b), length in zip(segs, lengths):
            if u <= length or (a, b) == segs[-1]:
                t = min(1.0, u / length) if length > 0 else 0.0
                pts.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
                break
            u -= length
    return pts


def _active_predicate(ex: Executor) -> TerminationPredicate:
    """The termination predicate of the motion ``ex`` is running."""
    region = ex.region
    return (region.predicate if region is not None else None) or _NO_PREDICATE


@dataclass
class _ClosedLoop:
    """What the runs of :func:`closed_loop_runs` share: the task, the
    simulator's world, the strategy executed and one random generator (each
    run draws its sensing errors and error histories from it in turn)."""

    task: object
    world: DamperWorld
    strategy: Strategy
    rng: np.random.Generator
    dt: float

    def __post_init__(self):
        self.assumptions = self.strategy.assumptions or _NO_ASSUMPTIONS
        self.speed = self.assumptions.nominal_speed or 1.0
        self.max_motions = len(self.strategy.levels) + 1
        self.goal = Polygon(self.task.goal).buffer(1e-6)

    def noise(self) -> np.ndarray:
        """A sensing error: up to ε_c, a share of it on the circle."""
        eps_c, rng = self.task.eps_c, self.rng
        if eps_c <= 0:
            return np.zeros(2)
        ang = rng.uniform(0, 2 * math.pi)
        r = eps_c if rng.random() < 0.3 else eps_c * math.sqrt(rng.random())
        return np.array([r * math.cos(ang), r * math.sin(ang)])

    def run(self, s) -> Run:
        """One execution from ``s`` until the executor is done, faults, or a motion does not stop."""
        p = np.array(s, dtype=float)
        ex = Executor(self.strategy, nominal_speed=self.speed)
        run = Run(tuple(map(float, s)), False, "")
        try:
            d = ex.start(tuple(p + self.noise()))
        except StrategyFault as e:
            run.reason = f"fault at start: {e}"
            return run
        kind = "done" if d is None else "command"
        while kind == "command":
            if len(run.motions) >= self.max_motions:
                run.reason = "too many motions"
                break
            p, dec = self._motion(ex, run, p, d)
            if run.reason:
                break
            dec = dec or self._decision(ex, p)
            kind, d = dec.kind, dec.direction
            if kind == "fault":
                run.reason = f"executor fault after motion {len(run.motions)}: {dec.reason}"
            elif kind == "failed":
                run.reason = f"recognized failure after motion {len(run.motions)}: {dec.reason}"
        if not run.reason and kind == "done":
            run.success = bool(self.goal.covers(ShPoint(p)))
            if not run.success:
                run.reason = f"done outside the goal at ({p[0]:.4g}, {p[1]:.4g})"
        return run

    def _motion(self, ex: Executor, run: Run, p: np.ndarray, d):
        """Simulate the motion commanded along ``d`` from ``p`` under a random
        error history and add it to ``run``; returns where it came to rest
        (``run.reason`` says why when it did not) and the executor's decision
        if it ended the motion.  A POSITION or VELOCITY motion is watched by the executor
        at every step (no coarser than the strategy's control period), as on
        the robot; any other ends by the simulator's stop rule."""
        task, a = self.task, self.assumptions
        # proto3: a zero is absent, and the next source decides (as the executor reads it).
        pred = _active_predicate(ex)
        thr = pred.speed_threshold or a.stop_speed_fraction or task.options.stop_speed_fraction
        settle = pred.settle_time or a.settle_time or task.options.settle_time
        hs = standard_histories(task.eps_v, self.rng, 4)
        _, hist = hs[int(self.rng.integers(len(hs)))]
        theta = math.atan2(d[1], d[0])
        level = ex.level  # the level this motion executes (a POSITION motion's steps may move the executor on)
        dt, seen, stop_when = self.dt, {}, None
        if pred.kind in (PredicateKind.POSITION, PredicateKind.VELOCITY):
            dt = min(dt, a.control_period or dt)

            def stop_when(t, pos, vel):
                dec = ex.step(tuple(np.asarray(pos, dtype=float) + self.noise()), vel, dt)
                if dec.kind != "continue":
                    seen["decision"] = dec
                    return True
                return False

        out = simulate_motion(
            self.world,
            tuple(p),
            theta,
            task.eps_v,
            hist,
            speed=self.speed,
            dt=dt,
            stop_speed_fraction=thr,
            settle_time=settle,
            stop_when=stop_when,
        )
        run.motions.append(Motion(level, theta, [tuple(map(float, q)) for q in out.path], out.status))
        if out.status != "stopped":
            run.reason = f"motion {len(run.motions)} {out.status}"
        return np.array(out.position, dtype=float), seen.get("decision")

    def _decision(self, ex: Executor, p: np.ndarray):
        """The executor's next decision for the robot at rest at ``p`` (sensed with error)."""
        for _ in range(10_000):
            dec = ex.step(tuple(p + self.noise()), (0.0, 0.0), self.dt)
            if dec.kind != "continue":
                break
        return dec


def closed_loop_runs(
    task, space, strategy: Any, n: int, *, seed: int = 0, level_index: int = 0, dt: float = 0.01
) -> List[Run]:
    """Execute ``strategy`` ``n`` times with the executor on the damper simulator, keeping paths.

    With ``level_index`` 0 the runs start at random points of start ∩ F; with
    ``level_index`` k > 0 they start at random points of that level's
    subgoal R^l (the robot at rest there, as after the motion before) and
    execute levels l … 1.  Sensing error up to ε_c (a share of it on the
    circle), a random error history per motion from the simulator's standard
    family.  These runs illustrate a strategy; they are no evidence for it.
    """
    strategy = Strategy.coerce(strategy)
    levels = strategy.levels
    if n <= 0 or not 0 <= level_index < len(levels):
        return []
    rng = np.random.default_rng(seed)
    world = DamperWorld(space)
    if level_index == 0:
        start_region = Polygon(task.start).intersection(space.region)
        starts = sample_starts(start_region, n, rng) if not start_region.is_empty else []
    else:
        starts = _subgoal_points(levels[level_index].subgoal, n, rng)
        strategy = replace(strategy, levels=levels[level_index:])
    loop = _ClosedLoop(task, world, strategy, rng, dt)
    return [loop.run(s) for s in starts]
