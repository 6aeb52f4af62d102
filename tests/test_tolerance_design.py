"""Tolerance design: the bracketing logic (finemotion.core.tolerancedesign) and ``finemotion tolerance``."""

import json
import random
from pathlib import Path

import pytest

from finemotion import model
from finemotion.cli import tolerance
from finemotion.cli.main import EXIT_INVALID, main
from finemotion.core import certify
from finemotion.core import tolerancedesign as td
from finemotion.taskio import load_task

ROOT = Path(__file__).resolve().parent.parent
FIG17 = ROOT / "examples" / "lmt-fig17-sensing.json"


def monotone(threshold, find="max", unbacked=()):
    """A fake probe: certified on the easy side of ``threshold``, infeasible on the other;
    values in ``unbacked`` (predicates) time out.  It records every value asked."""
    asked = []

    def probe(v):
        asked.append(v)
        if any(u(v) for u in unbacked):
            return td.Probe(v, td.UNBACKED, "TIMEOUT")
        easy = v < threshold if find == "max" else v > threshold
        return td.Probe(v, td.CERTIFIED if easy else td.INFEASIBLE, "EXACT_SOLUTION" if easy else "INFEASIBLE")

    probe.asked = asked
    return probe


def check_bracket(f, threshold, precision, find="max"):
    assert f.backed and f.converged and f.monotone
    if find == "max":
        assert f.below < threshold <= f.above
    else:
        assert f.above <= threshold < f.below
    # Relative to the value found, or the documented floor for a value near 0.
    assert abs(f.above - f.below) <= max(precision * abs(f.below), precision**2 * (f.hi - f.lo)) + 1e-12
    # Each end is a probe that backs its side.
    assert f.probe_at(f.below).outcome == td.CERTIFIED
    assert f.probe_at(f.above).outcome == td.INFEASIBLE


@pytest.mark.parametrize("k", [1, 2, 3, 5])
@pytest.mark.parametrize("find", ["max", "min"])
def test_bracket_contains_a_random_threshold(k, find):
    rng = random.Random(1000 * k + len(find))
    for _ in range(25):
        lo, hi = sorted(rng.uniform(-2, 5) for _ in range(2))
        threshold = rng.uniform(lo + 0.1 * (hi - lo), hi)
        precision = rng.choice([0.1, 0.01, 0.001])
        probe = monotone(threshold, find)
        f = td.find_frontier(probe, lo, hi, find=find, precision=precision, points_per_round=k)
        check_bracket(f, threshold, precision, find)
        # Brute force: no probed value lies on the wrong side of the bracket.
        for p in f.probes:
            if p.outcome == td.CERTIFIED:
                assert (p.value <= f.below) if find == "max" else (p.value >= f.below)
            else:
                assert (p.value >= f.above) if find == "max" else (p.value <= f.above)


def test_k_section_needs_fewer_rounds():
    rounds = {}
    for k in (1, 4):
        calls = []

        def mapper(probe, values):
            calls.append(len(values))
            return [probe(v) for v in values]

        f = td.find_frontier(monotone(0.37), 0.0, 1.0, precision=0.001, points_per_round=k, map_probes=mapper)
        check_bracket(f, 0.37, 0.001)
        assert calls[0] == 2 and all(c <= k for c in calls[1:])
        rounds[k] = len(calls)
    assert rounds[4] < rounds[1]


def test_unbacked_probes_never_narrow_the_bracket():
    # Everything in (0.4, 0.6) times out: the bracket's ends must stay backed
    # values, never an unbacked one, and the unbacked values are reported.
    probe = monotone(0.5, unbacked=[lambda v: 0.4 < v < 0.6])
    f = td.find_frontier(probe, 0.0, 1.0, precision=0.01, max_probes=40)
    assert not f.converged
    assert f.below <= 0.4 and f.above >= 0.6
    assert f.probe_at(f.below).outcome == td.CERTIFIED and f.probe_at(f.above).outcome == td.INFEASIBLE
    assert f.unbacked and all(0.4 < u < 0.6 for u in f.unbacked)
    assert all(f.below < u < f.above for u in f.unbacked)


def test_an_unbacked_point_is_searched_around():
    # One value times out; the search still converges on the threshold next to it.
    probe = monotone(0.5, unbacked=[lambda v: v == 0.5])
    f = td.find_frontier(probe, 0.0, 1.0, precision=0.01)
    check_bracket(f, 0.5, 0.01)
    assert 0.5 in probe.asked


def test_unbacked_ends_are_not_taken_as_backed():
    f = td.find_frontier(monotone(0.5, unbacked=[lambda v: v >= 0.9]), 0.0, 1.0, precision=0.01, max_probes=30)
    # Above 0.9 nothing is backed, but infeasible values below it close the bracket.
    check_bracket(f, 0.5, 0.01)
    everything_unbacked = monotone(0.5, unbacked=[lambda v: True])
    f = td.find_frontier(everything_unbacked, 0.0, 1.0, max_probes=10)
    assert f.below is None and f.above is None and not f.backed and not f.converged
    assert len(f.probes) == 10


def test_outside_the_range():
    f = td.find_frontier(monotone(2.0), 0.0, 1.0)
    assert f.below == 1.0 and f.above is None and not f.converged and "beyond" in f.stop
    f = td.find_frontier(monotone(-1.0), 0.0, 1.0)
    assert f.above == 0.0 and f.below is None and not f.converged


def test_non_monotone_probes_are_reported():
    def probe(v):
        return td.Probe(v, td.INFEASIBLE if v == 0.0 else td.CERTIFIED)

    f = td.find_frontier(probe, 0.0, 1.0)
    assert not f.monotone and not f.converged


@pytest.mark.parametrize(
    "kwargs",
    [dict(lo=1.0, hi=1.0), dict(lo=0.0, hi=float("inf")), dict(precision=0.0), dict(find="middle")],
)
def test_bad_arguments(kwargs):
    args = dict(lo=0.0, hi=1.0) | kwargs
    with pytest.raises(ValueError):
        td.find_frontier(monotone(0.5), args.pop("lo"), args.pop("hi"), **args)


def test_classify_requires_a_proof():
    strategy = model.Strategy()
    proved = model.Certificate(certified=True)
    assert td.classify(model.PlanResult(model.PlanStatus.EXACT_SOLUTION, strategy, proved, True)) == td.CERTIFIED
    for status in (model.PlanStatus.UNCERTIFIED, model.PlanStatus.TIMEOUT, model.PlanStatus.ABORTED):
        assert td.classify(model.PlanResult(status, strategy, proved, True)) == td.UNBACKED
    unproved = model.Certificate(certified=False)
    assert td.classify(model.PlanResult(model.PlanStatus.EXACT_SOLUTION, strategy, unproved, True)) == td.UNBACKED
    assert td.classify(model.PlanResult(model.PlanStatus.INFEASIBLE)) == td.INFEASIBLE


def test_grid_is_indexed_row_by_y():
    g = td.feasibility_grid(lambda p: td.Probe(p, td.CERTIFIED, motions=int(p[0] + 10 * p[1])), [0, 1, 2], [0, 1])
    assert [[p.motions for p in row] for row in g] == [[0, 1, 2], [10, 11, 12]]


def test_friction_scales_every_friction_field():
    d = {
        "friction": 0.2,
        "tolerances": {"frictionMin": 0.1, "frictionMax": 0.3},
        "obstacles": [{"friction": 0.4, "frictionMax": 0.5}, {}],
    }
    out = tolerance.with_value(d, "friction", 0.5)
    assert out["friction"] == pytest.approx(0.5)
    assert out["tolerances"] == pytest.approx({"frictionMin": 0.25, "frictionMax": 0.75})
    assert out["obstacles"][0] == pytest.approx({"friction": 1.0, "frictionMax": 1.25})
    assert d["friction"] == 0.2  # the task itself is left alone


# ---------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--vary", "stiffness"], "--vary"),
        (["--vary", "position,position"], "--vary"),
        (["--vary", "position", "--precision", "0"], "--precision"),
        (["--vary", "position", "--precision", "-0.1"], "--precision"),
        (["--vary", "position", "--range", "1", "0.5"], "--range"),
        (["--vary", "position", "--range", "-1", "0.5"], "--range"),
        (["--vary", "velocityAngle", "--range", "0", "2"], "--range"),
        (["--vary", "position,velocityAngle", "--range", "0", "1"], "--range"),
        (["--vary", "position", "--find", "min"], "--find"),
        (["--vary", "position", "--png", "x.gif"], "--png"),
    ],
)
def test_bad_input_names_the_option(capsys, argv, needle):
    assert main(["tolerance", str(FIG17), *argv, "--jobs", "1"]) == EXIT_INVALID
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_end_to_end_fig17_both_sides_backed(tmp_path, capsys):
    """A coarse search of ε_c on Fig. 17 with two motions: the strategy written
    below is certified again by the checker, the result above is INFEASIBLE."""
    out = tmp_path / "out"
    code = main(
        [
            "tolerance",
            str(FIG17),
            "--vary",
            "position",
            "--max-motions",
            "2",
            # Around the frontier (between 0.875 and 1): the two ends are the two probes.
            "--range",
            "0.85",
            "1.05",
            "--precision",
            "0.25",
            "--jobs",
            "1",
            "--out",
            str(out),
            "--png",
            str(tmp_path / "frontier.png"),
            "--quiet",
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0, printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] and summary["backed"]
    below, above = summary["below"], summary["above"]
    assert below < above <= below * 1.25 + 1e-12
    assert "bracket: certified at" in printed
    # Below: the task written is the task at the value, and its strategy is proved again.
    _, task = load_task(out / "below-task.json")
    assert task.eps_c == pytest.approx(below) and task.options.max_motions == 2
    strategy = model.Strategy.from_dict(json.loads((out / "below-strategy.json").read_text()))
    assert certify.check(task, strategy).certified
    # Above: proved infeasible, with the reason.
    result = model.PlanResult.from_dict(json.loads((out / "above-result.json").read_text()))
    assert result.status is model.PlanStatus.INFEASIBLE and result.reason
    _, task_above = load_task(out / "above-task.json")
    assert task_above.eps_c == pytest.approx(above)
    assert (tmp_path / "frontier.png").read_bytes()[:4] == b"\x89PNG"
