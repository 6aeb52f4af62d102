"""Strategy files for the command line: reading, writing, words and tables.

A strategy file is the canonical proto3 JSON form of ``finemotion.v1.Strategy``
(top level ``levels``, highest level first).  This module

* reads one and checks its shape (:func:`read_strategy`): JSON, the message's
  fields and types, and what the executor and checker need to read it (levels
  with policies, finite directions, polygons of at least three finite points,
  consistent-cell indices inside their level);
* writes one in canonical form (:func:`write_strategy`);
* describes a strategy in words (:func:`describe`, :func:`strategy_lines`) and
  a certificate as a table (:func:`certificate_lines`);
* adds what a hand-written strategy lacks — consistent cells and witnesses —
  from untrusted builders (:func:`add_missing_evidence`, which is
  :func:`finemotion.core.pipeline.complete_evidence`);
* runs a few closed-loop executions with full paths for pictures
  (:func:`closed_loop_runs`; :mod:`finemotion.core.closedloop` gives the statistics).

Nothing here decides whether a strategy is correct: that is the certificate
checker's job (:func:`finemotion.core.certify.check`).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import shapely
from google.protobuf import json_format
from shapely.geometry import Point as ShPoint, Polygon

from finemotion.v1 import strategy_pb2
from finemotion.core import pipeline
from finemotion.core.closedloop import sample_starts
from finemotion.core.simulate import DamperWorld, simulate_motion, standard_histories
from finemotion.executor import Executor, StrategyFault
from finemotion.strategymodel import validate_strategy

PathLike = Union[str, os.PathLike]

#: How an obligation kind, verdict and method are printed.
KIND_NAMES = {
    "OBLIGATION_KIND_COVERAGE": "coverage",
    "OBLIGATION_KIND_POLICY_TOTALITY": "totality",
    "OBLIGATION_KIND_PRE_IMAGE": "pre-image",
    "OBLIGATION_KIND_TERMINATION": "termination",
    "OBLIGATION_KIND_RECOGNITION": "recognition",
}
# The table keeps a verdict's short word; the certificate's JSON spells the
# enum value (VERDICT_PROVED).
VERDICT_NAMES = {"VERDICT_PROVED": "PROVED", "VERDICT_REFUTED": "REFUTED", "VERDICT_UNKNOWN": "UNKNOWN"}
PROVED = VERDICT_NAMES["VERDICT_PROVED"]
METHOD_NAMES = {"METHOD_EXACT_RATIONAL": "exact rational", "METHOD_Z3_LRA": "z3 (LRA)",
                "METHOD_SIMULATION": "simulation"}


class StrategyFileError(ValueError):
    """A strategy file that cannot be used; the message names the problem."""


# ---------------------------------------------------------------------------
# Reading and writing
# ---------------------------------------------------------------------------

def canonical(strategy: dict) -> dict:
    """The canonical proto3 JSON form of a strategy dict (round trip through the message).

    Raises ``StrategyFileError`` when the dict is not a ``Strategy``.
    """
    msg = strategy_pb2.Strategy()
    try:
        json_format.ParseDict(strategy, msg)
    except json_format.ParseError as e:
        raise StrategyFileError("not a finemotion.v1.Strategy: " + " ".join(str(e).split())) from None
    return json_format.MessageToDict(msg)


def shape_problems(strategy: dict) -> List[str]:
    """What keeps the executor or the checker from reading ``strategy`` ("field: reason")."""
    msg = json_format.ParseDict(strategy, strategy_pb2.Strategy())
    out = [f"{v.field}: {v.description}" for v in validate_strategy(msg, True)]
    for li, level in enumerate(msg.levels):
        # Without a cells list each piece of the subgoal is one cell (as the checker reads it).
        sg = level.subgoal
        n = len(level.cells) or len(sg.intervals) + len(sg.corners) + len(sg.areas)
        what = "cells" if level.cells else "subgoal pieces"
        for ri, region in enumerate(level.policy):
            bad = [i for i in region.consistent_cells if not 0 <= i < n]
            if bad:
                out.append(f"strategy.levels[{li}].policy[{ri}].consistent_cells: index {bad[0]} is outside "
                           f"the level's {n} {what}")
    return out


def _non_canonical_name(node, path: str) -> str:
    """The path of the first field named in snake_case (a proto field-name alias), or ""."""
    if isinstance(node, dict):
        for key, value in node.items():
            here = f"{path}.{key}" if path else str(key)
            if "_" in str(key):
                return here
            found = _non_canonical_name(value, here)
            if found:
                return found
    elif isinstance(node, list):
        for i, value in enumerate(node):
            found = _non_canonical_name(value, f"{path}[{i}]")
            if found:
                return found
    return ""


def read_strategy(path: PathLike) -> dict:
    """Read and shape-check a strategy file; returns its canonical JSON dict.

    Raises
    ------
    StrategyFileError
        The file cannot be read, is not JSON, is not a ``Strategy`` message,
        or lacks what the executor and the checker need.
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
    alias = _non_canonical_name(data, "")
    if alias:
        # protobuf's parser would accept it and rename it, so the checker would
        # read a strategy the robot's executor (which reads the file) does not.
        raise StrategyFileError(f"strategy {path}: {alias}: field names must be proto3 JSON's lowerCamelCase "
                                "(the executor reads only those)")
    try:
        strategy = canonical(data)
    except StrategyFileError as e:
        raise StrategyFileError(f"strategy {path}: {e}") from None
    problems = shape_problems(strategy)
    if problems:
        more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
        raise StrategyFileError(f"strategy {path}: " + "; ".join(problems[:3]) + more)
    return strategy


def write_strategy(path: PathLike, strategy: dict) -> str:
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

def _polys(areas: Sequence[dict]):
    out = []
    for a in areas:
        ext = [(float(p.get("x", 0.0)), float(p.get("y", 0.0))) for p in a.get("exterior", {}).get("points", [])]
        holes = [[(float(p.get("x", 0.0)), float(p.get("y", 0.0))) for p in h.get("points", [])]
                 for h in a.get("holes", [])]
        if len(ext) >= 3:
            out.append(Polygon(ext, [h for h in holes if len(h) >= 3]))
    return out


def area_union(areas: Sequence[dict]):
    """The union of a list of Area dicts as a shapely geometry (possibly empty)."""
    polys = [p if p.is_valid else p.buffer(0) for p in _polys(areas)]
    return shapely.union_all(polys) if polys else Polygon()


def _bbox(geom) -> Optional[List[float]]:
    if geom is None or geom.is_empty:
        return None
    return [float(v) for v in geom.bounds]


def region_summary(region: dict) -> dict:
    """Sizes of a Region dict: interval count and length, corners, areas and area."""
    intervals = region.get("intervals", [])
    length = sum(math.hypot(float(s.get("b", {}).get("x", 0.0)) - float(s.get("a", {}).get("x", 0.0)),
                            float(s.get("b", {}).get("y", 0.0)) - float(s.get("a", {}).get("y", 0.0)))
                 for s in intervals)
    areas = region.get("areas", [])
    union = area_union(areas)
    pts = [(float(p.get(k, {}).get("x", 0.0)), float(p.get(k, {}).get("y", 0.0)))
           for p in intervals for k in ("a", "b")]
    pts += [(float(c.get("x", 0.0)), float(c.get("y", 0.0))) for c in region.get("corners", [])]
    bounds = _bbox(union)
    if pts:
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        b = [min(xs), min(ys), max(xs), max(ys)]
        bounds = b if bounds is None else [min(b[0], bounds[0]), min(b[1], bounds[1]),
                                           max(b[2], bounds[2]), max(b[3], bounds[3])]
    return {"intervals": len(intervals), "interval_length": length, "corners": len(region.get("corners", [])),
            "areas": len(areas), "area": float(union.area), "bbox": bounds}


def predicate_text(pred: dict) -> str:
    """A termination predicate in words."""
    kind = pred.get("kind", "PREDICATE_KIND_UNSPECIFIED")
    if kind == "PREDICATE_KIND_STICK":
        return (f"stop when the speed stays below {float(pred.get('speedThreshold', 0.0)):g} × nominal "
                f"for {float(pred.get('settleTime', 0.0)):g} s")
    if kind == "PREDICATE_KIND_POSITION":
        return "stop when the observation ball lies in the goal"
    if kind == "PREDICATE_KIND_VELOCITY_SIGNATURE":
        return "stop on the goal surface's velocity signature"
    if kind == "PREDICATE_KIND_TIME":
        return f"stop after {float(pred.get('maxDuration', 0.0)):g} s"
    return "no termination predicate"


def describe(strategy: dict) -> dict:
    """A strategy summarized level by level (what the text and ``--json`` print)."""
    levels = strategy.get("levels", [])
    out = []
    for li, lv in enumerate(levels):
        level = int(lv.get("level", len(levels) - li))
        regions = []
        for ri, pol in enumerate(lv.get("policy", [])):
            obs = area_union(pol.get("observation", []))
            entry = {"region": ri, "observation_bbox": _bbox(obs), "observation_area": float(obs.area),
                     "observation_pieces": len(pol.get("observation", [])),
                     "consistent_cells": len(pol.get("consistentCells", []))}
            if pol.get("done"):
                entry["done"] = True
            else:
                theta = float(pol.get("direction", 0.0))
                safe = pol.get("safeInterval")
                entry.update({
                    "done": False,
                    "direction_deg": math.degrees(theta),
                    "direction_rad": theta,
                    "safe_interval_deg": ([math.degrees(float(safe.get("lo", 0.0))),
                                           math.degrees(float(safe.get("hi", 0.0)))] if safe else None),
                    "margin_deg": math.degrees(float(pol.get("margin", 0.0))),
                    "predicate": predicate_text(pol.get("predicate", {})),
                    "witness_pieces": len(pol.get("witness", {}).get("pieces", [])),
                })
            regions.append(entry)
        out.append({"level": level, "subgoal": region_summary(lv.get("subgoal", {})), "policy": regions})
    a = strategy.get("assumptions", {})
    return {"task": strategy.get("taskName", ""), "motions": len(levels), "levels": out,
            "assumptions": {"eps_c": float(a.get("positionUncertainty", 0.0)),
                            "eps_v": float(a.get("velocityAngle", 0.0)),
                            "friction": float(a.get("friction", 0.0))}}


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
        parts.append(f"{s['intervals']} C-surface interval{'s' * (s['intervals'] != 1)} "
                     f"(total length {_num(s['interval_length'])})")
    if s["corners"]:
        parts.append(f"{s['corners']} corner{'s' * (s['corners'] != 1)}")
    if s["areas"]:
        parts.append(f"{s['areas']} area{'s' * (s['areas'] != 1)} (area {_num(s['area'])})")
    return (", ".join(parts) or "empty") + (f"; {_box_text(s['bbox'])}" if s["bbox"] else "")


def strategy_lines(strategy: dict) -> List[str]:
    """The strategy in words, one level after the other."""
    d = describe(strategy)
    a = d["assumptions"]
    n = d["motions"]
    lines = [f"strategy for {d['task'] or 'the task'}: {n} motion{'s' * (n != 1)} "
             f"({f'levels {n} … 1' if n > 1 else 'level 1'}); ε_c = {a['eps_c']:g}, ε_v = {a['eps_v']:g} rad "
             f"({math.degrees(a['eps_v']):.1f}°), μ ≤ {a['friction']:g}"]
    for lv in d["levels"]:
        level = lv["level"]
        nxt = "the goal" if level == 1 else f"R^{level - 1}"
        lines.append(f"level {level}: the robot is in R^{level} = {subgoal_text(lv['subgoal'])}")
        lines.append(f"  reads its position c* and commands by region ({len(lv['policy'])} region"
                     f"{'s' * (len(lv['policy']) != 1)}); the motion ends in {nxt}")
        for r in lv["policy"]:
            where = (f"c* in {_box_text(r['observation_bbox'])} (area {_num(r['observation_area'])}, "
                     f"{r['observation_pieces']} convex piece{'s' * (r['observation_pieces'] != 1)})")
            if r["done"]:
                lines.append(f"  region {r['region']}: {where}: done, the goal is recognized")
                continue
            safe = r["safe_interval_deg"]
            safe_text = f"safe [{safe[0]:.1f}°, {safe[1]:.1f}°], " if safe else ""
            lines.append(f"  region {r['region']}: {where}")
            lines.append(f"    command θ = {r['direction_deg']:.1f}° ({safe_text}margin {r['margin_deg']:.1f}°); "
                         f"{r['predicate']}")
    return lines


# ---------------------------------------------------------------------------
# Certificates
# ---------------------------------------------------------------------------

def obligation_rows(certificate: dict) -> List[dict]:
    """One plain row per obligation: kind, level, region, verdict, method, seconds, detail."""
    rows = []
    for o in certificate.get("obligations", []):
        region = int(o.get("region", 0))
        rows.append({
            "kind": KIND_NAMES.get(o.get("kind", ""), o.get("kind", "?").removeprefix("OBLIGATION_KIND_").lower()),
            "level": int(o.get("level", 0)),
            "region": "-" if region < 0 else str(region),
            "verdict": VERDICT_NAMES.get(o.get("verdict", ""), o.get("verdict", "VERDICT_UNSPECIFIED")),
            "method": METHOD_NAMES.get(o.get("method", ""), o.get("method", "?")),
            "seconds": float(o.get("seconds", 0.0)),
            "detail": o.get("detail", ""),
            "counterexample": o.get("counterexample"),
        })
    return rows


def _pt(p: Optional[dict]) -> str:
    if not p:
        return "?"
    return f"({float(p.get('x', 0.0)):.4g}, {float(p.get('y', 0.0)):.4g})"


def counterexample_lines(cex: dict, indent: str = "      ") -> List[str]:
    """A counterexample in words: start, error history, observations, failure."""
    lines = [f"{indent}start {_pt(cex.get('start'))}"]
    if cex.get("errorHistory"):
        lines.append(f"{indent}error history (rad per motion) "
                     + ", ".join(f"{float(e):+.4f}" for e in cex["errorHistory"]))
    if cex.get("observations"):
        obs = cex["observations"]
        shown = ", ".join(_pt(p) for p in obs[:6]) + (f", … ({len(obs)} in all)" if len(obs) > 6 else "")
        lines.append(f"{indent}observations {shown}")
    if cex.get("failure"):
        lines.append(f"{indent}failure: {cex['failure']}")
    return lines


def certificate_lines(certificate: dict) -> List[str]:
    """The certificate as a table, then what was not proved (with counterexamples)."""
    rows = obligation_rows(certificate)
    counts: Dict[str, int] = {}
    for r in rows:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    tally = ", ".join(f"{counts[v]} {v}" for v in (*VERDICT_NAMES.values(), "VERDICT_UNSPECIFIED")
                      if counts.get(v))
    certified = bool(certificate.get("certified"))
    head = "CERTIFIED: every obligation PROVED" if certified else "NOT CERTIFIED"
    lines = [f"certificate: {head} ({len(rows)} obligations: {tally or 'none'}; "
             f"checked in {float(certificate.get('seconds', 0.0)):.1f} s)"]
    widths = (11, 5, 6, 7, 14, 8)
    lines.append(f"  {'obligation':<{widths[0]}} {'level':>{widths[1]}} {'region':>{widths[2]}} "
                 f"{'verdict':<{widths[3]}} {'method':<{widths[4]}} {'seconds':>{widths[5]}}  detail")
    for r in rows:
        detail = r["detail"] if len(r["detail"]) <= 100 else r["detail"][:97] + "..."
        lines.append(f"  {r['kind']:<{widths[0]}} {r['level']:>{widths[1]}} {r['region']:>{widths[2]}} "
                     f"{r['verdict']:<{widths[3]}} {r['method']:<{widths[4]}} {r['seconds']:>{widths[5]}.2f}  "
                     f"{detail}")
    failed = [r for r in rows if r["verdict"] != PROVED]
    if failed:
        lines.append(f"not proved ({len(failed)}):")
        for r in failed:
            where = f"level {r['level']}" + ("" if r["region"] == "-" else f", region {r['region']}")
            lines.append(f"  {r['kind']} ({where}): {r['verdict']}: {r['detail']}")
            if r["counterexample"]:
                lines.append("    counterexample:")
                lines.extend(counterexample_lines(r["counterexample"]))
    return lines


def failed_obligations(certificate: Optional[dict]) -> List[dict]:
    return [r for r in obligation_rows(certificate or {}) if r["verdict"] != PROVED]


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


def _subgoal_points(region: dict, n: int, rng) -> List[Tuple[float, float]]:
    """``n`` random points of a Region dict: its corners, points on its intervals, in its areas."""
    union = area_union(region.get("areas", []))
    if not union.is_empty:
        return sample_starts(union, n, rng)
    segs = [((float(s["a"].get("x", 0.0)), float(s["a"].get("y", 0.0))),
             (float(s["b"].get("x", 0.0)), float(s["b"].get("y", 0.0))))
            for s in region.get("intervals", []) if "a" in s and "b" in s]
    corners = [(float(c.get("x", 0.0)), float(c.get("y", 0.0))) for c in region.get("corners", [])]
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


@dataclass
class _ClosedLoop:
    """What the runs of :func:`closed_loop_runs` share: the task, the
    simulator's world, the strategy executed and one random generator (each
    run draws its sensing errors and error histories from it in turn)."""

    task: object
    world: DamperWorld
    strategy: dict
    rng: np.random.Generator
    dt: float

    def __post_init__(self):
        self.assumptions = self.strategy.get("assumptions", {})
        self.speed = float(self.assumptions.get("nominalSpeed", 1.0)) or 1.0
        self.max_motions = len(self.strategy.get("levels", [])) + 1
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
            p = self._motion(ex, run, p, d)
            if run.reason:
                break
            dec = self._decision(ex, p)
            kind, d = dec.kind, dec.direction
            if kind == "fault":
                run.reason = f"executor fault after motion {len(run.motions)}: {dec.reason}"
        if not run.reason and kind == "done":
            run.success = bool(self.goal.covers(ShPoint(p)))
            if not run.success:
                run.reason = f"done outside the goal at ({p[0]:.4g}, {p[1]:.4g})"
        return run

    def _motion(self, ex: Executor, run: Run, p: np.ndarray, d) -> np.ndarray:
        """Simulate the motion commanded along ``d`` from ``p`` under a random
        error history and add it to ``run``; returns where it came to rest
        (``run.reason`` says why when it did not)."""
        task, a = self.task, self.assumptions
        pred = (getattr(ex, "_region", None) or {}).get("predicate", {})
        thr = float(pred.get("speedThreshold", a.get("stopSpeedFraction", task.options.stop_speed_fraction)))
        settle = float(pred.get("settleTime", a.get("settleTime", task.options.settle_time)))
        hs = standard_histories(task.eps_v, self.rng, 4)
        _, hist = hs[int(self.rng.integers(len(hs)))]
        theta = math.atan2(d[1], d[0])
        out = simulate_motion(self.world, tuple(p), theta, task.eps_v, hist, speed=self.speed, dt=self.dt,
                              stop_speed_fraction=thr, settle_time=settle)
        run.motions.append(Motion(ex.level, theta, [tuple(map(float, q)) for q in out.path], out.status))
        if out.status != "stopped":
            run.reason = f"motion {len(run.motions)} {out.status}"
        return np.array(out.position, dtype=float)

    def _decision(self, ex: Executor, p: np.ndarray):
        """The executor's next decision for the robot at rest at ``p`` (sensed with error)."""
        for _ in range(10_000):
            dec = ex.step(tuple(p + self.noise()), (0.0, 0.0), self.dt)
            if dec.kind != "continue":
                break
        return dec


def closed_loop_runs(task, space, strategy: dict, n: int, *, seed: int = 0, level_index: int = 0,
                     dt: float = 0.01) -> List[Run]:
    """Execute ``strategy`` ``n`` times with the executor on the damper simulator, keeping paths.

    With ``level_index`` 0 the runs start at random points of start ∩ F; with
    ``level_index`` k > 0 they start at random points of that level's
    subgoal R^l (the robot at rest there, as after the motion before) and
    execute levels l … 1.  Sensing error up to ε_c (a share of it on the
    circle), a random error history per motion from the simulator's standard
    family.  These runs illustrate a strategy; they are no evidence for it.
    """
    levels = strategy.get("levels", [])
    if n <= 0 or not 0 <= level_index < len(levels):
        return []
    rng = np.random.default_rng(seed)
    world = DamperWorld(space)
    if level_index == 0:
        start_region = Polygon(task.start).intersection(space.region)
        starts = sample_starts(start_region, n, rng) if not start_region.is_empty else []
    else:
        starts = _subgoal_points(levels[level_index].get("subgoal", {}), n, rng)
        strategy = dict(strategy, levels=levels[level_index:])
    loop = _ClosedLoop(task, world, strategy, rng, dt)
    return [loop.run(s) for s in starts]
