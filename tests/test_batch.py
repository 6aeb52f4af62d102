"""Batch work in-process and on a local Ray instance, with the very results one process gives:
planning (finemotion/batch.py, ``finemotion batch``) and the probes of ``finemotion tolerance``
(a frontier and a 2-D map, finemotion/raybatch.py ``probe_map``)."""

from __future__ import annotations

import contextlib
import functools
import io
import os
import json
from dataclasses import replace

import pytest

from finemotion import batch
from finemotion.cli.main import main
from tests.geometries import EXAMPLES, load_example

#: Quick reference tasks (a few seconds each).
NAMES = ("lmt-fig15-history", "chamfered-peg")


def _tasks():
    # A time limit no load reaches: the test compares strategies, not speed (a Ray worker sharing
    # two cores with the other test worker has taken over 60 s for a 5 s plan).
    out = []
    for n in NAMES:
        t = load_example(n)
        out.append((n, replace(t, options=replace(t.options, time_limit_seconds=600.0))))
    return out


def test_cli_batch_in_process_writes_one_certified_strategy_per_task(tmp_path, capsys, planned):
    out = tmp_path / "out"
    code = main(["--quiet", "batch", *(str(EXAMPLES / f"{n}.json") for n in NAMES), "-o", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary["tasks"]) == set(NAMES)
    assert json.loads((out / "batch.json").read_text()) == summary
    for name in NAMES:
        row = summary["tasks"][name]
        assert row["certified"] and row["where"] == "in-process"
        written = json.loads((out / f"{name}.strategy.json").read_text())
        # The same strategy a single plan writes.
        assert written["levels"] == planned(name)[2].strategy.to_dict()["levels"]


def test_batch_on_a_local_ray_instance_equals_in_process(planned):
    pytest.importorskip("ray")
    there = {item.name: item for item in batch.plan_batch(_tasks(), ray=batch.LOCAL, num_cpus=2)}
    assert set(there) == set(NAMES)
    for name in NAMES:
        a, b = planned(name)[2], there[name].result  # in-process: the batch's in-process path is the test above
        assert b.certified and b.status == a.status
        assert b.strategy.to_dict() == a.strategy.to_dict()
        assert there[name].where == "ray-local"


def test_batch_refuses_bad_input_before_planning(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    doc = json.loads((EXAMPLES / "chamfered-peg.json").read_text())
    doc["uncertainty"]["position"] = -1
    bad.write_text(json.dumps(doc))
    out = tmp_path / "out"
    assert main(["batch", str(EXAMPLES / "chamfered-peg.json"), str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "uncertainty" in err
    assert not (out / "chamfered-peg.strategy.json").exists()  # nothing planned
    twice = [str(EXAMPLES / "chamfered-peg.json")] * 2
    assert main(["batch", *twice, "-o", str(out)]) == 2
    assert "distinct names" in capsys.readouterr().err
    assert main(["batch", twice[0], "-o", str(out), "--cpus", "2"]) == 2
    assert "--ray local" in capsys.readouterr().err


def test_plan_batch_refuses_repeated_names():
    task = load_example("lmt-fig15-history")
    with pytest.raises(ValueError, match="unique"):
        list(batch.plan_batch([("a", task), ("a", task)]))


#: A 1-D search of Fig. 10's control error with one motion: certified at 0, infeasible at 0.4, and
#: one probe between (the budget): the same three probes however many values a round sends.
FRONTIER = ["--vary", "velocityAngle", "--range", "0", "0.4", "--max-motions", "1", "--max-probes", "3"]


@pytest.fixture(scope="module")
def cluster():
    """A local Ray instance this test module starts (after the batch test, which starts its own).

    The service's fork server is started first, as in a server that ran before Ray did: its
    workers do not inherit what ``ray.init`` puts in this process's environment (the token mode)."""
    ray = pytest.importorskip("ray")
    from finemotion.service import worker

    worker.warm_up()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=100 * 2**20)
    yield ray
    ray.shutdown()


@functools.lru_cache(maxsize=None)
def _in_process_frontier() -> str:
    return json.dumps(_tolerance_json([str(EXAMPLES / "lmt-fig10-biased-search.json"), *FRONTIER, "-j", "1"]))


def _tolerance_json(argv) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["tolerance", *argv, "--json", "--quiet"])
    assert code in (0, 5), out.getvalue()  # 5: the probe budget ends the search before its precision
    return json.loads(out.getvalue())


def _outcomes(rows):
    return [(r["value"], r["outcome"], r["status"], r["motions"]) for r in rows]


def test_tolerance_probes_on_ray_are_the_in_process_search(cluster):
    """``tolerance --ray local -j 2``: both ends in one round of Ray tasks, then the middle; the
    probes, outcomes and bracket of the same search in one process.  An instance the process
    already runs is used and left running."""
    there = _tolerance_json([str(EXAMPLES / "lmt-fig10-biased-search.json"), *FRONTIER, "-j", "2", "--ray", "local"])
    assert cluster.is_initialized()
    here = json.loads(_in_process_frontier())
    assert _outcomes(there["probes"]) == _outcomes(here["probes"])
    assert [r["outcome"] for r in here["probes"]] == ["certified", "infeasible", "certified"]
    for key in ("below", "above", "backed", "stop"):
        assert there[key] == here[key], key


def test_design_tolerance_runs_its_probes_on_the_services_ray_cluster(cluster):
    """``ServiceConfig.ray``: DesignTolerance joins the cluster, runs its probes there and answers
    with the probes of the same search in one process."""
    from finemotion import Planner
    from finemotion.service.limits import ServiceConfig
    from finemotion.service.server import create_server
    from tests.service_helpers import example

    from ray._private import state  # Ray's own job table: which drivers joined

    drivers = len(state.state.job_table())
    server, port = create_server(0, config=ServiceConfig(workers=1, ray=cluster.get_runtime_context().gcs_address))
    try:
        with Planner(f"127.0.0.1:{port}", timeout=300) as p:
            r = p.design_tolerance(
                example("lmt-fig10-biased-search"),
                "velocityAngle",
                ranges=[(0.0, 0.4)],
                max_motions=1,
                max_probes=3,
            )
    finally:
        server.stop(0).wait()
    assert len(state.state.job_table()) == drivers + 1  # the worker computing the request
    here = json.loads(_in_process_frontier())
    assert [(x.values[0], x.outcome.name.lower(), x.motions or None) for x in r.probes] == [
        (row["value"], row["outcome"], row["motions"] or None) for row in here["probes"]
    ]
    assert r.below.values[0] == here["below"] and r.above.values[0] == here["above"]


def _closed_port() -> int:
    """A local TCP port nothing listens at (bound, then released)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_cluster_nobody_answers_at_is_a_prompt_error(capsys):
    """``ray.init`` retries an address nobody answers at for minutes: the CLI exits 1 at once naming
    ``--ray``, and a service's DesignTolerance answers UNAVAILABLE (reason RAY_UNAVAILABLE)."""
    import time

    import grpc

    from finemotion import Planner, PlannerError, raybatch
    from finemotion.service.limits import ServiceConfig
    from finemotion.service.server import create_server
    from tests.service_helpers import example

    address = f"127.0.0.1:{_closed_port()}"
    t0 = time.monotonic()
    task = str(EXAMPLES / "lmt-fig10-biased-search.json")
    code = main(["tolerance", task, "--vary", "velocityAngle", "--range", "0", "0.4", "--ray", address])
    assert code == 1
    err = capsys.readouterr().err
    assert "--ray" in err and address in err and "no connection" in err and "Traceback" not in err
    server, port = create_server(0, config=ServiceConfig(workers=1, ray=address))
    try:
        with Planner(f"127.0.0.1:{port}", timeout=120) as p:
            with pytest.raises(PlannerError) as e:
                p.design_tolerance(example("lmt-fig10-biased-search"), "velocityAngle", ranges=[(0.0, 0.4)])
    finally:
        server.stop(0).wait()
    assert e.value.code == grpc.StatusCode.UNAVAILABLE and e.value.reason == "RAY_UNAVAILABLE", e.value
    assert address in str(e.value)
    # Both within the reach timeout, not Ray's minutes of retries.
    assert time.monotonic() - t0 < 4 * raybatch.REACH_TIMEOUT + 60


def test_the_worker_joins_ray_with_the_servers_token(tmp_path, monkeypatch):
    """What a service's worker takes along to join its cluster: the ``RAY_*`` variables, and the
    token Ray would use in the server's process (the variable, else the file named, else the
    default file), whatever the environment its fork server was started with."""
    from finemotion.service.planner import _ray_environment

    for key in [k for k in os.environ if k.startswith("RAY_")]:
        monkeypatch.delenv(key)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert _ray_environment() == {}  # no token anywhere: Ray's own error at the join
    (tmp_path / ".ray").mkdir()
    (tmp_path / ".ray" / "auth_token").write_text("default-token\n")
    assert _ray_environment() == {"RAY_AUTH_TOKEN": "default-token"}
    named = tmp_path / "token"
    named.write_text("named-token")
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(named))
    monkeypatch.setenv("RAY_AUTH_MODE", "token")
    assert _ray_environment() == {
        "RAY_AUTH_TOKEN_PATH": str(named),
        "RAY_AUTH_MODE": "token",
        "RAY_AUTH_TOKEN": "named-token",
    }
    monkeypatch.setenv("RAY_AUTH_TOKEN", "given")
    assert _ray_environment()["RAY_AUTH_TOKEN"] == "given"
