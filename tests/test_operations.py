"""Long-running plans over gRPC: ``PlannerService.StartSynthesis`` and the server's
``google.longrunning.Operations`` service (finemotion/service/operations.py, docs/service.md).

A plan started as an operation gives the same strategy as the streaming call; it can
be fetched by name from another connection, waited on, listed, cancelled (its work
stops: CANCELLED) and deleted; bad names, unknown operations and a full store are
clear errors; ``finemotion plan --server --detach`` / ``--attach`` drive it from the
command line.
"""

from __future__ import annotations

import json

import grpc
import pytest

from finemotion.cli.main import main
from finemotion.client import Planner, PlannerError
from finemotion.service.limits import ServiceConfig
from finemotion.service.server import create_server
from tests.geometries import EXAMPLES

QUICK = EXAMPLES / "chamfered-peg.json"
LONG = EXAMPLES / "lmt-fig17-sensing.json"


def _task(path) -> dict:
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def target():
    server, port = create_server(0, config=ServiceConfig(workers=2, max_operations=3))
    yield f"127.0.0.1:{port}"
    server.stop(0).wait()


def _wait_for_progress(planner: Planner, name: str):
    """The operation once it has reported progress (or finished)."""
    op = planner.operation(name)
    while not op.done and op.progress is None:
        op = planner.wait_operation(name, timeout=0.2)
    return op


def test_an_operation_gives_the_streamed_result_and_outlives_its_connection(target):
    with Planner(target) as planner:
        streamed = planner.plan(_task(QUICK))
        name = planner.start_plan(_task(QUICK))
        assert name.startswith("operations/")
    # Another connection, as after a reconnect.
    with Planner(target) as other:
        op = other.wait_operation(name, timeout=120)
        assert op.done and op.error is None and op.result is not None
        assert op.result.certified and op.result.status == streamed.status
        assert op.result.strategy.to_dict() == streamed.strategy.to_dict()
        assert op.progress is not None  # the last progress event stays readable
        assert name in [o.name for o in other.operations()]
        other.delete_operation(name)
        with pytest.raises(PlannerError) as err:
            other.operation(name)
        assert err.value.code == grpc.StatusCode.NOT_FOUND


def test_cancelling_an_operation_stops_its_work(target):
    with Planner(target) as planner:
        name = planner.start_plan(_task(LONG))
        op = _wait_for_progress(planner, name)
        assert not op.done
        with pytest.raises(PlannerError) as err:
            planner.delete_operation(name)  # still running
        assert err.value.code == grpc.StatusCode.FAILED_PRECONDITION
        planner.cancel_operation(name)
        op = planner.wait_operation(name, timeout=60)
        assert op.done and op.result is None
        assert op.error is not None and op.error.code == grpc.StatusCode.CANCELLED


def test_an_invalid_task_is_refused_when_the_operation_starts(target):
    task = _task(QUICK)
    task["uncertainty"]["position"] = -1
    with Planner(target) as planner:
        with pytest.raises(PlannerError) as err:
            planner.start_plan(task)
    assert err.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert any(v.field.startswith("task.uncertainty") for v in err.value.violations)


@pytest.mark.parametrize("name, code", [("bogus", "INVALID_ARGUMENT"), ("operations/" + "0" * 32, "NOT_FOUND")])
def test_a_bad_or_unknown_name_is_a_clear_error(target, name, code):
    with Planner(target) as planner:
        with pytest.raises(PlannerError) as err:
            planner.operation(name)
    assert err.value.code.name == code
    if code == "INVALID_ARGUMENT":
        assert [v.field for v in err.value.violations] == ["name"]


def test_a_full_store_refuses_new_operations_until_one_finishes():
    server, port = create_server(0, config=ServiceConfig(workers=1, max_operations=1))
    try:
        with Planner(f"127.0.0.1:{port}") as planner:
            first = planner.start_plan(_task(LONG))
            with pytest.raises(PlannerError) as err:
                planner.start_plan(_task(QUICK))
            assert err.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED
            assert [lim.subject for lim in err.value.limits] == ["request"]
            assert "max_operations" in err.value.message
            planner.cancel_operation(first)
            assert planner.wait_operation(first, timeout=60).done
            # A finished operation makes room.
            second = planner.start_plan(_task(QUICK))
            assert planner.wait_operation(second, timeout=120).result.certified
    finally:
        server.stop(0).wait()


def test_cli_detach_then_attach(target, tmp_path, capsys):
    out = tmp_path / "strategy.json"
    code = main(["--quiet", "plan", str(QUICK), "-o", str(out), "--server", target, "--detach", "--json"])
    assert code == 0 and not out.exists()
    name = json.loads(capsys.readouterr().out)["operation"]
    code = main(["--quiet", "plan", str(QUICK), "-o", str(out), "--server", target, "--attach", name])
    assert code == 0, capsys.readouterr()
    assert "CERTIFIED" in capsys.readouterr().out
    assert json.loads(out.read_text())["levels"]


def test_cli_detach_needs_a_server(tmp_path, capsys):
    code = main(["plan", str(QUICK), "-o", str(tmp_path / "s.json"), "--detach"])
    assert code == 2 and "--server" in capsys.readouterr().err
