"""DesignTolerance: the tolerance design as an RPC (in-process servers on port 0).

The service's search is the in-process one (:func:`finemotion.core.tolerancedesign.find_frontier`
over :func:`finemotion.cli.tolerance.evaluate`) made one probe after another:
with the same seed it probes the same values with the same outcomes.  The
strategy below the frontier is proved again here, by the checker, on the
client's side.
"""

from __future__ import annotations

import json
from functools import partial

import grpc
import pytest

from finemotion import Planner, PlannerError, model
from finemotion.cli import tolerance
from finemotion.cli.main import main
from finemotion.core import certify
from finemotion.core import tolerancedesign as td
from finemotion.service.limits import ServiceConfig
from finemotion.service.server import create_server
from finemotion.taskmodel import parse_task_json
from tests.service_helpers import EXAMPLES, example, heavy_task
from tests.test_service_hardening import HEAVY, LoggedServer

FIG15 = "lmt-fig15-history"
FIG10 = "lmt-fig10-biased-search"


@pytest.fixture(scope="module")
def target():
    server, port = create_server(0, config=ServiceConfig(workers=2, max_tolerance_probes=16))
    yield f"127.0.0.1:{port}"
    server.stop(0).wait()


def test_the_rpc_brackets_fig15_as_the_in_process_search_does(target):
    # Fig. 15's control error frontier for 2 motions lies near 0.43 rad: three probes, each a plan of
    # a few seconds (fig17's position frontier took twice as long for the same check).
    task = example(FIG15)
    seen = []
    with Planner(target, timeout=300) as p:
        r = p.design_tolerance(
            task, "velocityAngle", max_motions=2, ranges=[(0.35, 0.5)], precision=0.2, progress=seen.append
        )
    spec = tolerance.ProbeSpec(task, ("velocityAngle",), 2, None, 0)
    local = td.find_frontier(partial(tolerance.evaluate, spec), 0.35, 0.5, precision=0.2, points_per_round=1)
    # The same probes, in the same order, with the same outcomes.
    outcome = {td.CERTIFIED: "CERTIFIED", td.INFEASIBLE: "INFEASIBLE", td.UNBACKED: "UNBACKED"}
    assert [(x.values[0], x.outcome.name) for x in r.probes] == [(x.value, outcome[x.outcome]) for x in local.probes]
    assert r.below.values[0] == local.below and r.above.values[0] == local.above
    assert (r.backed, r.converged, r.monotone, r.stop) == (local.backed, local.converged, local.monotone, local.stop)
    assert r.converged and r.below.values[0] < r.above.values[0] <= 1.2 * r.below.values[0] + 1e-12
    # One progress message per probe, each as the result lists it.
    assert seen == list(r.probes) and len(seen) >= 3
    assert r.vary == (model.ToleranceParameter.VELOCITY_ANGLE,) and r.find is model.ToleranceSearch.MAX
    assert r.ranges == (model.ToleranceRange(0.35, 0.5),)
    # Below: a strategy the checker proves again for the task at that value.
    below = r.below_result
    assert below.status is model.PlanStatus.EXACT_SOLUTION and below.certified
    _, task_below = parse_task_json(json.dumps(tolerance.task_at(spec, r.below.values[0])))
    assert task_below.eps_v == pytest.approx(r.below.values[0])
    assert certify.check(task_below, below.strategy).certified
    # Above: proved infeasible.
    assert r.above_result.status is model.PlanStatus.INFEASIBLE and r.above_result.strategy is None
    assert r.above.outcome is model.ProbeOutcome.INFEASIBLE


def test_a_grid_has_one_cell_per_point(target):
    with Planner(target, timeout=300) as p:
        r = p.design_tolerance(example(FIG10), ["position", "velocityAngle"], ranges=[(0.0, 0.5), (0.0, 0.1)], grid=2)
    assert r.x == (0.0, 0.5) and r.y == (0.0, 0.1) and len(r.cells) == 4
    assert r.cell(1, 0).values == (0.5, 0.0) and r.cell(0, 1).values == (0.0, 0.1)
    # Fig. 10 at its own uncertainty is planned and certified (the example's premise).
    assert r.cell(1, 1).outcome is model.ProbeOutcome.CERTIFIED and r.cell(1, 1).motions >= 1
    assert r.below is None and r.probes == ()


BAD = [
    (dict(vary=[]), "vary"),
    (dict(vary=[model.ToleranceParameter.UNSPECIFIED]), "vary[0]"),
    (dict(vary=["position", "position"]), "vary"),
    (dict(precision=1.5), "precision"),
    (dict(precision=-0.1), "precision"),
    (dict(ranges=[(1.0, 0.5)]), "ranges[0]"),
    (dict(ranges=[(0.0, 1.0), (0.0, 1.0)]), "ranges"),
    (dict(vary=["velocityAngle"], ranges=[(0.0, 2.0)]), "ranges[0].hi"),
    (dict(find="min"), "find"),
    (dict(max_probes=1), "max_probes"),
    (dict(max_motions=-1), "max_motions"),
    (dict(probe_time_limit=float("nan")), "probe_time_limit_seconds"),
]


@pytest.mark.parametrize("kwargs,field", BAD, ids=[f for _, f in BAD])
def test_a_bad_request_is_invalid_argument_naming_the_field(target, kwargs, field):
    kwargs = dict(kwargs)
    vary = kwargs.pop("vary", "position")
    with Planner(target, timeout=60) as p:
        with pytest.raises(PlannerError) as info:
            p.design_tolerance(example(FIG10), vary, **kwargs)
    error = info.value
    assert error.code == grpc.StatusCode.INVALID_ARGUMENT, error
    assert field in {v.field for v in error.violations}, error.violations


def test_a_grid_over_the_probe_limit_names_the_limit(target):
    with Planner(target, timeout=60) as p:
        with pytest.raises(PlannerError) as info:
            p.design_tolerance(example(FIG10), ["position", "friction"], grid=5)  # 25 > 16
    error = info.value
    assert error.code == grpc.StatusCode.INVALID_ARGUMENT and error.reason == "LIMIT_EXCEEDED"
    assert [lim.subject for lim in error.limits] == ["grid"] and "max_tolerance_probes" in error.limits[0].description


def test_a_request_past_its_deadline_frees_its_worker():
    srv = LoggedServer(workers=1)
    try:
        with Planner(srv.target, timeout=60) as p:
            with pytest.raises(PlannerError) as info:
                p.design_tolerance(heavy_task(*HEAVY["3856 vertices"]), "position", timeout=3)
            assert info.value.code == grpc.StatusCode.DEADLINE_EXCEEDED
            # The only worker is free again.
            assert p.preimage(example(FIG10), -0.87).covers_start
        line = srv.wait_for_request(method="DesignTolerance", status="DEADLINE_EXCEEDED")
        assert line["worker_killed"] is True
    finally:
        srv.close()


def test_the_cli_with_server_gives_the_in_process_summary(target, capsys):
    argv = [
        "tolerance",
        str(EXAMPLES / f"{FIG10}.json"),
        "--vary",
        "position",
        "--max-probes",
        "16",
        "--json",
        "--quiet",
    ]
    code = main(argv + ["--server", target])
    printed = capsys.readouterr()
    assert printed.out, printed.err
    remote = json.loads(printed.out)
    assert main(argv + ["--jobs", "1"]) == code
    local = json.loads(capsys.readouterr().out)
    # Fig. 10 is certified across the default range: no backed bracket (exit 5).
    assert code == tolerance.EXIT_UNBACKED and "whole range" in remote["stop"]
    for key in ("below", "above", "backed", "converged", "stop", "range"):
        assert remote[key] == local[key], key
    assert [(x["value"], x["outcome"]) for x in remote["probes"]] == [
        (x["value"], x["outcome"]) for x in local["probes"]
    ]


def test_the_cli_with_server_reports_a_refused_request(target, capsys):
    code = main(
        ["tolerance", str(EXAMPLES / f"{FIG10}.json"), "--vary", "position,friction", "--grid", "5", "--server", target]
    )
    err = capsys.readouterr().err
    assert code == 2 and "max_tolerance_probes" in err and "Traceback" not in err
