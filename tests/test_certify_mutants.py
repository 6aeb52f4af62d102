"""Mutation tests of the checker (docs/DESIGN.md §3): broken strategies are refuted.

Each certified reference strategy is broken in the ways the certificate
issue lists (commands rotated past their margin, a policy region enlarged
over a deleted neighbour, a level dropped, two levels' commands swapped, a
subgoal shrunk, μ, ε_v or ε_c raised in the task after the fact).  Whether
a mutant *really* fails is decided by closed-loop simulation
(``simulate_strategy``) plus the adversarial search of
:mod:`finemotion.core.replay` — independently of the checker.  Then
``check(task', mutant, replay=make_replay(...))`` must

- never certify a mutant that really fails (a soundness bug: the test
  fails loudly with the failing execution), and
- refute it: some obligation REFUTED with a counterexample that
  :func:`finemotion.core.replay.replay_counterexample` re-runs to a failure.

The kill rate (refuted / really failing) is printed as a table
(``pytest -s``) and kept in :data:`KILL_RATE`.  Strategies that end a motion
by POSITION (``free-space-goal``), VELOCITY (``sliding-goal``) or TIME
(``dead-reckoning``) are refuted the same way: the counterexample search runs
the executor through those motions under the sensing it chooses
(docs/DESIGN.md §3).
(A file of its own, so that the test workers share the suite's longest
tests between them.)
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
import pytest
import shapely
from google.protobuf import json_format
from shapely import affinity
from shapely.geometry import LineString, Point as ShPoint, Polygon, box

from finemotion import model
from finemotion.executor import Executor
from finemotion.v1 import certificate_pb2
from finemotion.core.certify import Verdict, check
from finemotion.core.closedloop import WATCHED, sample_starts, simulate_strategy
from finemotion.core.geometry import build_free_space
from finemotion.core.replay import make_replay, replay_counterexample
from finemotion.core.simulate import constant, simulate_motion
from finemotion.core.witness import attach_witnesses
from tests.geometries import example_names


REFERENCE = tuple(n for n in example_names() if n != "infeasible-sticky")
DEG = math.pi / 180
#: Closed-loop runs per mutant (with the adversarial search and the checker's
#: counterexamples, the third kind of evidence that a mutant really fails).
SIM_RUNS = 40
#: Checking lmt-fig17-sensing takes ~15-30 s per mutant: only these kinds run there.
FIG17_KINDS = ("drop-top", "enlarge", "rotate-margin-top", "skip-unsafe")
#: Every kind of mutant, in a fixed order.  On the other STICK strategies each kind
#: runs on every other task (by this order and the task's place in
#: :data:`ROTATED`): every kind still meets two strategies (one without the deep cases).
KINDS = (
    "rotate-margin-top",
    "rotate-90-top",
    "enlarge",
    "rotate-margin-low",
    "rotate-90-low",
    "skip-unsafe",
    "drop-top",
    "drop-bottom",
    "swap",
    "shrink",
    "shrink-stale",
    "grow-start",
    "mu",
    "eps-v",
    "eps-c",
)
ROTATED = ("chamfered-peg", "lmt-fig10-biased-search", "lmt-fig11-two-motions", "lmt-fig15-history")
#: On the strategies that end a motion by POSITION, VELOCITY or TIME (the predicate
#: fires too early, too late or never): a command rotated past its margin, a level
#: dropped, a larger start region and a wider control cone.
WATCHED_KINDS = ("rotate-margin-top", "drop-top", "grow-start", "eps-v")
#: One row per evaluated mutant, filled by the mutation tests (see test_kill_rate).
KILL_RATE: List[dict] = []


# ---------------------------------------------------------------------------
# Mutants
# ---------------------------------------------------------------------------


@dataclass
class Mutant:
    kind: str
    label: str
    task: object
    strategy: dict


def _strip(strategy: dict) -> dict:
    """A copy without witnesses (each mutant gets fresh ones, as the planner would give it)."""
    out = copy.deepcopy(strategy)
    for lv in out["levels"]:
        for pol in lv["policy"]:
            pol.pop("witness", None)
    return out


def _past_margin(pol: dict, extra: float) -> float:
    """Rotation by margin + extra toward the nearer end of the safe interval."""
    d = float(pol.get("direction", 0.0))
    si = pol.get("safeInterval", {})
    lo, hi = float(si.get("lo", d)), float(si.get("hi", d))
    sign = -1.0 if d - lo <= hi - d else 1.0
    return sign * (float(pol.get("margin", 0.0)) + extra)


def _turn(pol: dict, delta: float) -> None:
    pol["direction"] = pol.get("direction", 0.0) + delta


def _cell_geom(cell: dict):
    cell = model.Region.coerce(cell)
    geoms = [LineString([s.a.xy, s.b.xy]) for s in cell.intervals]
    geoms += [ShPoint(c.xy) for c in cell.corners]
    geoms += [Polygon(a.exterior.coords) for a in cell.areas]
    return geoms


def _ends_of_top_level(task, space, strategy) -> List[Tuple[float, float]]:
    """Where the first motion ends (observation = true position, constant extreme errors)."""
    starts = sample_starts(Polygon(task.start).intersection(space.region), 40, np.random.default_rng(3))
    ends = []
    for s in starts:
        theta = Executor(strategy).start(s)
        if theta is None:
            continue
        for e in (task.eps_v, -task.eps_v, 0.0):
            out = simulate_motion(space, s, math.atan2(theta[1], theta[0]), task.eps_v, constant(e))
            if out.status == "stopped":
                ends.append(out.position)
    return ends


def _shrink(strategy: dict, drop: set, reindex: bool) -> dict:
    m = _strip(strategy)
    lv = m["levels"][-1]
    keep = [i for i in range(len(lv["cells"])) if i not in drop]
    new_index = {old: new for new, old in enumerate(keep)}
    lv["cells"] = [lv["cells"][i] for i in keep]
    subgoal: Dict[str, list] = {}
    for cell in lv["cells"]:
        for key, items in cell.items():
            subgoal.setdefault(key, []).extend(copy.deepcopy(items))
    lv["subgoal"] = subgoal
    if reindex:
        for pol in lv["policy"]:
            pol["consistentCells"] = [new_index[i] for i in pol.get("consistentCells", []) if i in new_index]
    return m


def mutants(name: str, task, space, strategy: dict) -> List[Mutant]:
    """The issue's mutants of one certified strategy."""
    out: List[Mutant] = []
    levels = strategy["levels"]
    for li, lv in enumerate(levels):
        where = "top" if li == 0 else "low"
        ri = max(range(len(lv["policy"])), key=lambda k: len(lv["policy"][k].get("consistentCells", [])))
        tag = f"L{lv['level']}R{ri}"
        m = _strip(strategy)
        pol = m["levels"][li]["policy"][ri]
        _turn(pol, _past_margin(pol, 10 * DEG))
        out.append(Mutant(f"rotate-margin-{where}", f"rotate {tag} by margin+10°", task, m))
        m = _strip(strategy)
        _turn(m["levels"][li]["policy"][ri], 90 * DEG)
        out.append(Mutant(f"rotate-90-{where}", f"rotate {tag} by 90°", task, m))
        if len(lv["policy"]) >= 2:
            # Region 0 swallows region 1's observations: its triangles are
            # scaled up by 1.5 and region 1 is deleted.
            m = _strip(strategy)
            pol = m["levels"][li]["policy"]
            for a in pol[0]["observation"]:
                big = affinity.scale(Polygon(model.Area.coerce(a).exterior.coords), 1.5, 1.5, origin="centroid")
                # Scaling can turn a nearly straight vertex reflex by rounding: keep
                # the mutant a valid strategy (convex CCW areas), only larger.
                big = shapely.orient_polygons(big.convex_hull, exterior_cw=False)
                a["exterior"]["points"] = [{"x": x, "y": y} for x, y in list(big.exterior.coords)[:-1]]
            del pol[1]
            out.append(Mutant("enlarge", f"enlarge L{lv['level']}R0, delete R1", task, m))
    if len(levels) >= 2:
        # Level skipping made unsafe: the top level's widest region that goes to the next
        # level is said to reach the goal straight away.
        plain = [
            k
            for k, p in enumerate(levels[0]["policy"])
            if not p.get("done") and not p.get("failed") and not p.get("skipLevels")
        ]
        if plain:
            ri = max(plain, key=lambda k: len(levels[0]["policy"][k].get("consistentCells", [])))
            m = _strip(strategy)
            m["levels"][0]["policy"][ri]["skipLevels"] = len(levels) - 1
            out.append(Mutant("skip-unsafe", f"L{levels[0]['level']}R{ri} skips to the goal", task, m))
        m = _strip(strategy)
        del m["levels"][0]
        out.append(Mutant("drop-top", f"drop level {levels[0]['level']}", task, m))
        m = _strip(strategy)
        del m["levels"][-1]
        out.append(Mutant("drop-bottom", f"drop level {levels[-1]['level']}", task, m))
        m = _strip(strategy)
        a, b = m["levels"][0]["policy"][0], m["levels"][1]["policy"][0]
        a["direction"], b["direction"] = b.get("direction", 0.0), a.get("direction", 0.0)
        out.append(Mutant("swap", f"swap L{levels[0]['level']}R0 / L{levels[1]['level']}R0 commands", task, m))
        # Shrink R^1 where the top-level motions actually end.
        ends = _ends_of_top_level(task, space, strategy)
        drop = {
            i
            for i, cell in enumerate(levels[-1]["cells"])
            if any(g.distance(ShPoint(p)) <= 1e-6 for g in _cell_geom(cell) for p in ends)
        }
    else:
        drop = {i for i in range(len(levels[-1]["cells"])) if i % 2 == 0}
    lowest = levels[-1]["level"]
    out.append(
        Mutant("shrink", f"shrink R{lowest} (-{len(drop)} cells, reindexed)", task, _shrink(strategy, drop, True))
    )
    out.append(
        Mutant(
            "shrink-stale",
            f"shrink R{lowest} (-{len(drop)} cells, stale indices)",
            task,
            _shrink(strategy, drop, False),
        )
    )
    start = affinity.scale(Polygon(task.start), 1.6, 1.6, origin="centroid").intersection(box(*task.workspace))
    out.append(
        Mutant(
            "grow-start",
            "task: start region x1.6",
            dataclasses.replace(task, start=tuple(list(start.exterior.coords)[:-1])),
            _strip(strategy),
        )
    )
    obstacles = tuple(dataclasses.replace(o, friction=o.friction + 0.5) for o in task.obstacles)
    out.append(
        Mutant(
            "mu",
            "task: μ + 0.5",
            dataclasses.replace(task, friction=task.friction + 0.5, obstacles=obstacles),
            _strip(strategy),
        )
    )
    out.append(Mutant("eps-v", "task: ε_v x3", dataclasses.replace(task, eps_v=3 * task.eps_v), _strip(strategy)))
    out.append(Mutant("eps-c", "task: ε_c x2", dataclasses.replace(task, eps_c=2 * task.eps_c), _strip(strategy)))
    kinds = (
        FIG17_KINDS
        if name == "lmt-fig17-sensing"
        else WATCHED_KINDS
        if _ends_by_watched_predicate(strategy)
        else tuple(k for i, k in enumerate(KINDS) if (i + ROTATED.index(name)) % 2 == 0)
        if name in ROTATED
        else None
    )
    assert {m.kind for m in out} <= set(KINDS), {m.kind for m in out} - set(KINDS)
    if kinds is not None:
        chosen = []
        for kind in kinds:
            chosen.extend([m for m in out if m.kind == kind][:1])
        out = chosen
    return out


@dataclass
class Outcome:
    task_name: str
    mutant: Mutant
    really_fails: bool
    evidence: str
    certified: bool
    counts: Dict[str, int]
    refuted: List[model.Obligation]
    confirmed: List[bool]
    seconds: float
    failing_run: Optional[str] = None
    notes: List[str] = field(default_factory=list)

    @property
    def killed(self) -> bool:
        return bool(self.refuted) and all(self.confirmed)


def _ends_by_watched_predicate(strategy: dict) -> bool:
    """Some motion ends by POSITION, VELOCITY or TIME (the executor tests it at every step)."""
    s = model.Strategy.coerce(strategy)
    return any(s.uses_predicate(k) for k in WATCHED)


def evaluate(name: str, m: Mutant) -> Outcome:
    """Decide independently whether the mutant really fails, then check it."""
    t0 = time.monotonic()
    task = m.task
    space = build_free_space(task)
    # The obligations are under test here, not the margins (tests/test_certify.py tests those):
    # without a stated margin the witness is built, and checked, for the nominal cone only.
    plain = copy.deepcopy(m.strategy)
    for lv in plain["levels"]:
        for pol in lv["policy"]:
            pol.pop("margin", None)
    strategy, _ = attach_witnesses(task, plain, space)
    failing_run = None
    evidence = ""
    rep = simulate_strategy(task, strategy, Executor, SIM_RUNS, space=space, seed=11)
    # One search for the test's own attempt and the checker's: the motions it has
    # simulated are cached, so the checker does not simulate them again.
    replay = make_replay(task, strategy, space, executor_factory=Executor, seed=5)
    if rep.failures:
        f = rep.failures[0]
        evidence = f"simulation {len(rep.failures)}/{rep.runs}"
        failing_run = f"start {f.start}: {f.reason} ({f.history})"
    else:
        top = strategy.levels[0].level or len(strategy.levels)
        cex = replay("PRE_IMAGE", top, -1, None, None)
        if cex is not None:
            evidence = "adversarial search"
            failing_run = f"start {cex.start}: {cex.failure}"
    cert = check(task, strategy, replay=replay)
    refuted = [o for o in cert.obligations if o.verdict is Verdict.REFUTED]
    confirmed = [replay_counterexample(task, strategy, o.counterexample, Executor, space=space) for o in refuted]
    for o in refuted:  # its dict is the proto3 JSON form of finemotion.v1.Counterexample
        json_format.ParseDict(o.counterexample.to_dict(), certificate_pb2.Counterexample())
    if not evidence and any(confirmed):
        evidence = "checker's counterexample"
        o = refuted[confirmed.index(True)]
        failing_run = f"start {o.counterexample.start}: {o.counterexample.failure}"
    vs = [o.verdict for o in cert.obligations]
    return Outcome(
        name,
        m,
        bool(evidence),
        evidence or "none found",
        cert.certified,
        {v.name: vs.count(v) for v in Verdict if v.number},
        refuted,
        confirmed,
        time.monotonic() - t0,
        failing_run,
    )


@pytest.fixture(scope="module")
def outcomes(planned) -> Callable[[str], List[Outcome]]:
    cache: Dict[str, List[Outcome]] = {}

    def get(name: str) -> List[Outcome]:
        if name not in cache:
            task, space, result = planned(name)
            assert result.certified, f"{name}: reference strategy not certified"
            cache[name] = [evaluate(name, m) for m in mutants(name, task, space, result.strategy.to_dict())]
        return cache[name]

    get.evaluated = cache  # type: ignore[attr-defined]
    return get


#: Run by ``make test-deep`` only: of the four strategies the kinds alternate over
#: (:data:`ROTATED`), these two; the other two still meet every kind.
DEEP = ("chamfered-peg", "lmt-fig10-biased-search")


@pytest.mark.parametrize("name", [pytest.param(n, marks=[pytest.mark.deep] if n in DEEP else []) for n in REFERENCE])
def test_mutants_are_refuted_when_they_really_fail(outcomes, name):
    results = outcomes(name)
    assert len(results) >= 2
    for r in results:
        row = {
            "task": name,
            "mutant": r.mutant.label,
            "really_fails": r.really_fails,
            "evidence": r.evidence,
            "certified": r.certified,
            "killed": r.killed,
            **r.counts,
            "seconds": round(r.seconds, 2),
        }
        if row not in KILL_RATE:
            KILL_RATE.append(row)
    for r in results:
        what = f"{name} / {r.mutant.label}"
        # Soundness: a certified mutant must not fail in simulation.
        if r.certified and r.really_fails:
            pytest.fail(f"SOUNDNESS BUG: {what} is certified but really fails ({r.evidence}): {r.failing_run}")
        # Every refutation carries a counterexample that replays to a failure.
        for o, ok in zip(r.refuted, r.confirmed):
            assert ok, (
                f"{what}: {o.kind.name} L{o.level}R{o.region} refuted, but its counterexample "
                f"does not replay to a failure: {o.counterexample}"
            )
        if r.really_fails:
            assert not r.certified
    # Mutants that really fail are refuted (and not merely UNKNOWN).
    missed = [f"{r.mutant.label} ({r.evidence}; {r.counts})" for r in results if r.really_fails and not r.killed]
    assert not missed, f"{name}: really failing mutants not refuted: {missed}"


def test_kill_rate(outcomes):
    # The strategies this run's mutation tests evaluated (all of them when this test runs alone).
    names = [n for n in REFERENCE if n in outcomes.evaluated] or list(REFERENCE)
    rows = [r for name in names for r in outcomes(name)]
    failing = [r for r in rows if r.really_fails]
    killed = [r for r in failing if r.killed]
    watched = [r for r in failing if _ends_by_watched_predicate(r.mutant.strategy)]
    lines = [
        f"{'task':26s} {'mutant':40s} {'really fails':>24s} {'verdicts P/R/U':>15s} {'cert':>5s} "
        f"{'killed':>6s} {'s':>6s}"
    ]
    for r in rows:
        c = r.counts
        lines.append(
            f"{r.task_name:26s} {r.mutant.label:40s} {r.evidence if r.really_fails else 'no':>24s} "
            f"{c['PROVED']:>5d}/{c['REFUTED']}/{c['UNKNOWN']:<7d} {str(r.certified):>5s} "
            f"{('yes' if r.killed else 'NO') if r.really_fails else '-':>6s} "
            f"{r.seconds:6.1f}"
        )
    lines.append(
        f"kill rate: {len(killed)}/{len(failing)} really failing mutants refuted"
        f" ({100.0 * len(killed) / max(1, len(failing)):.0f}%); {len(rows) - len(failing)} mutants"
        f" do not fail ({sum(1 for r in rows if not r.really_fails and r.certified)} of them certified);"
        f" {sum(r.killed for r in watched)}/{len(watched)} of the failing ones ending a motion by POSITION,"
        " VELOCITY or TIME refuted"
    )
    print("\n" + "\n".join(lines))
    KILL_RATE[:] = [
        {
            "task": r.task_name,
            "mutant": r.mutant.label,
            "really_fails": r.really_fails,
            "evidence": r.evidence,
            "certified": r.certified,
            "killed": r.killed,
            **r.counts,
        }
        for r in rows
    ]
    assert failing, "no mutant fails: the mutants are too weak"
    assert not [r for r in failing if r.certified], "a really failing mutant was certified"
    assert len(killed) == len(failing), "kill rate below 100%"
