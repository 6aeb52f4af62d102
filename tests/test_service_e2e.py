"""End-to-end tests of the gRPC service against a real server process on loopback.

One server subprocess (``python -m finemotion.service --port 0``) serves the module;
tests that need other settings (a tiny pool, a small message limit, a drain
period) start their own, in-process (``create_server``) or as a subprocess.
"""

from __future__ import annotations

import dataclasses
import io
import json
import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import grpc
import pytest
from google.protobuf import descriptor_pool, json_format
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import ProtoReflectionDescriptorDatabase
from shapely.geometry import Polygon
from shapely.ops import unary_union

from finemotion import Planner, PlannerError, model
from finemotion.cli import main as cli
from finemotion.v1 import strategy_pb2, task_pb2
from finemotion.service import requestlog
from finemotion.service.limits import ServiceConfig
from finemotion.service.server import create_server
from finemotion.core.closedloop import simulate_strategy
from finemotion.core.synthesis import synthesize, task_hash
from finemotion.taskmodel import task_from_proto

from tests.service_helpers import EXAMPLES, ServerProcess, comb_task, example, service_argv, with_options

SERVICE = "finemotion.v1.PlannerService"
EXACT = model.PlanStatus.EXACT_SOLUTION
INFEASIBLE = model.PlanStatus.INFEASIBLE


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    proc = ServerProcess(
        service_argv("--workers", "4", "--max-queued", "32"), tmp_path_factory.mktemp("service") / "server.log"
    )
    yield proc
    code = proc.terminate()
    assert code == 0, proc.log_path.read_text()
    # Every request was logged as one structured line with the agreed fields.
    for entry in proc.requests():
        assert {"ts", "method", "task_hash", "status", "duration_s"} <= set(entry), entry
    assert proc.log()[-1]["event"] == "stopped"


@pytest.fixture(scope="module")
def planner(server):
    with Planner(server.target, timeout=60) as p:
        p.wait_until_ready(10)
        yield p


def task_message(d: dict) -> task_pb2.Task:
    return json_format.ParseDict(d, task_pb2.Task())


def in_process(d: dict, witnesses: bool = True):
    """The plan the service returns, computed in-process: synthesize, then the witnesses
    its certification adds (finemotion.core.pipeline), without the check."""
    from finemotion.core import pipeline

    task = task_from_proto(task_message(d))
    result = synthesize(task, certify=False)
    if result.strategy is not None and witnesses:
        strategy, added = pipeline.complete_evidence(task, result.strategy)
        assert added.witnesses and not added.witnesses_failed
        result = dataclasses.replace(result, strategy=strategy)
    return result


def canonical_strategy(strategy) -> dict:
    """The canonical JSON form of a strategy given as a model object, a dict or a message, without the
    worst-case times the check states in its levels (:func:`in_process` skips the check; the stated
    times are compared with the certificate where a test has one)."""
    if isinstance(strategy, model.Strategy):
        out = strategy.to_dict()
    else:
        if isinstance(strategy, dict):
            strategy = json_format.ParseDict(strategy, strategy_pb2.Strategy())
        out = json_format.MessageToDict(strategy)
    for lv in out.get("levels", []):
        lv.pop("worstCaseSeconds", None)
        lv.pop("worstCaseToGoalSeconds", None)
    return out


def violations_of(error: PlannerError) -> dict:
    return {v.field: v.description for v in error.violations}


def assert_well_formed_certificate(cert: model.Certificate) -> None:
    assert isinstance(cert, model.Certificate)
    assert cert.obligations, "a certificate lists its obligations"
    for ob in cert.obligations:
        assert ob.kind is not model.ObligationKind.UNSPECIFIED
        assert ob.verdict in (model.Verdict.PROVED, model.Verdict.REFUTED, model.Verdict.UNKNOWN)
    assert cert.certified == all(ob.verdict is model.Verdict.PROVED for ob in cert.obligations)


# --- health, reflection ------------------------------------------------------------------


def test_health_is_serving(planner):
    assert planner.health() == "SERVING"
    assert planner.health(SERVICE) == "SERVING"


def test_reflection_lists_the_planner_service(server):
    with grpc.insecure_channel(server.target) as channel:
        db = ProtoReflectionDescriptorDatabase(channel)
        services = set(db.get_services())
        assert SERVICE in services
        assert "grpc.health.v1.Health" in services
        # A generic client can learn the whole API from the server alone.
        pool = descriptor_pool.DescriptorPool(db)
        method = pool.FindServiceByName(SERVICE).FindMethodByName("SynthesizeStrategy")
        assert method.server_streaming
        assert "task" in method.input_type.fields_by_name


# --- planning -----------------------------------------------------------------------------


def test_plan_fig17_over_grpc_equals_in_process(planner, server, planned):
    task = example("lmt-fig17-sensing")
    events = []
    result = planner.plan(task, progress=events.append)
    local = planned("lmt-fig17-sensing")[2]  # planned and certified in-process, witnesses attached

    assert local.status.name == "EXACT_SOLUTION" and local.motions == 2
    assert isinstance(result, model.PlanResult) and result.status is EXACT
    assert result.motions == local.motions == 2
    assert list(result.infeasible_motions) == list(local.infeasible_motions) == [1]
    assert canonical_strategy(result.strategy) == canonical_strategy(local.strategy)
    assert result.task_hash == local.strategy.task_hash == local.task_hash
    # Progress arrived from the stream, in order, before the result.
    assert all(isinstance(e, model.PlanProgress) for e in events)
    # Phases in order (a phase's report repeats while it runs: at least one event a second).
    seq = [e.phase for e in events if e.phase != "queued"]
    phases = [p for i, p in enumerate(seq) if i == 0 or seq[i - 1] != p]
    assert phases[0] == "geometry" and "projection" in phases and phases[-3:] == ["extract", "witness", "certify"]
    assert phases[phases.index("extract") - 1] == "solve"
    assert all(0 <= e.done <= e.total for e in events) and any(e.total > 1 for e in events)
    assert [e.elapsed_seconds for e in events] == sorted(e.elapsed_seconds for e in events)
    assert result.stats["directions"] == local.stats["directions"]
    # Certification: whatever the checker says, it is reported consistently.
    if result.certificate is not None:
        assert_well_formed_certificate(result.certificate)
        assert result.certified == result.certificate.certified
    else:
        assert not result.certified and result.certification_detail
    line = server.wait_for_request(method="SynthesizeStrategy", task_hash=result.task_hash, status="OK")
    assert line["result"] == "EXACT_SOLUTION"


def test_infeasible_task_is_a_normal_answer(planner):
    task = with_options(example("infeasible-sticky"), directions=4)
    result = planner.plan(task, skip_certification=True)
    assert result.status is INFEASIBLE
    assert result.strategy is None and result.reason
    assert result.certification_detail == "" or not result.certified


# --- malformed input ----------------------------------------------------------------------


def _set(task: dict, path, value) -> dict:
    out = json.loads(json.dumps(task))
    node = out
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


_DELETE = object()
BOWTIE = {"points": [{"x": -8, "y": 1}, {"x": 8, "y": 4}, {"x": 8, "y": 1}, {"x": -8, "y": 4}]}
INSIDE_OBSTACLE = {"points": [{"x": -8, "y": -3}, {"x": -6, "y": -3}, {"x": -6, "y": -2}, {"x": -8, "y": -2}]}
FAR_AWAY = {"points": [{"x": 50, "y": 50}, {"x": 51, "y": 50}, {"x": 51, "y": 51}]}

MALFORMED = {
    "missing workspace": (("workspace",), _DELETE, "task.workspace"),
    "missing uncertainty": (("uncertainty",), _DELETE, "task.uncertainty"),
    "self-intersecting start": (("start",), BOWTIE, "task.start.points"),
    "too few goal points": (("goal", "points"), [{"x": 0, "y": 0}, {"x": 1, "y": 0}], "task.goal.points"),
    "repeated vertex": (("obstacles", 0, "points", 1), {"x": -10, "y": -4}, "task.obstacles[0].points[1]"),
    "NaN coordinate": (("goal", "points", 0, "x"), "NaN", "task.goal.points[0].x"),
    "infinite coordinate": (("start", "points", 2, "y"), "Infinity", "task.start.points[2].y"),
    "velocity error out of range": (("uncertainty", "velocityAngle"), 2.0, "task.uncertainty.velocity_angle"),
    "negative sensing error": (("uncertainty", "position"), -0.1, "task.uncertainty.position"),
    "negative friction": (("friction",), -1.0, "task.friction"),
    "empty goal": (("goal",), FAR_AWAY, "task.goal"),
    "start outside free space": (("start",), INSIDE_OBSTACLE, "task.start"),
    "negative max motions": (("options", "maxMotions"), -1, "task.options.max_motions"),
    "bad stop speed": (("options", "stopSpeedFraction"), 1.5, "task.options.stop_speed_fraction"),
    "inverted workspace": (("workspace", "min", "x"), 20, "task.workspace"),
}


@pytest.mark.parametrize("kind", list(MALFORMED))
def test_malformed_task_is_invalid_argument_naming_the_field(planner, kind):
    path, value, field = MALFORMED[kind]
    task = _set(example("lmt-fig11-two-motions"), path, value)
    with pytest.raises(PlannerError) as info:
        planner.plan(task)
    error = info.value
    assert error.code == grpc.StatusCode.INVALID_ARGUMENT
    assert field in violations_of(error), error.violations
    assert field in error.message
    # Still serving, and serving correctly.
    assert planner.health() == "SERVING"
    assert planner.preimage(example("lmt-fig10-biased-search"), -0.87).covers_start


def test_malformed_preimage_and_simulate_requests(planner):
    task = example("lmt-fig10-biased-search")
    with pytest.raises(PlannerError) as info:
        planner.preimage(task, float("nan"))
    assert info.value.code == grpc.StatusCode.INVALID_ARGUMENT and "direction" in violations_of(info.value)
    with pytest.raises(PlannerError) as info:
        planner.preimage(task, 0.0, goal={"points": [{"x": 0, "y": 0}, {"x": 1, "y": 1}]})
    assert "goal.points" in violations_of(info.value)
    with pytest.raises(PlannerError) as info:
        planner.simulate(task, {"levels": []}, runs=5)
    assert "strategy.levels" in violations_of(info.value)
    # A JSON dict that is not a task fails before it is sent, naming the reason.
    with pytest.raises(PlannerError) as info:
        planner.plan(dict(task, maxMotion=3))
    assert info.value.code == grpc.StatusCode.INVALID_ARGUMENT and "maxMotion" in info.value.message


def test_limits_are_invalid_argument_and_named(planner, server):
    """A fixed size limit is a property of the request: INVALID_ARGUMENT (not
    retryable), the field as a violation, the limit in ErrorInfo and QuotaFailure."""
    task = example("lmt-fig10-biased-search")
    cases = [
        (with_options(task, directions=100_000), "max_directions", "task.options.directions"),
        (with_options(task, maxMotions=50), "max_motions", "task.options.max_motions"),
        (with_options(task, timeLimitSeconds=1e6), "max_time_limit_seconds", "task.options.time_limit_seconds"),
        (
            _set(task, ("obstacles", 0, "points"), [{"x": float(i), "y": float(i * i % 7)} for i in range(300)]),
            "max_vertices_per_polygon",
            "task.obstacles[0].points",
        ),
    ]
    for bad, limit, field in cases:
        with pytest.raises(PlannerError) as info:
            planner.plan(bad)
        error = info.value
        assert error.code == grpc.StatusCode.INVALID_ARGUMENT, (limit, error)
        assert error.reason == "LIMIT_EXCEEDED" and limit in error.metadata["limits"].split(",")
        assert limit in error.message
        assert field in violations_of(error) and limit in violations_of(error)[field]
        assert any(lim.subject == field and limit in lim.description for lim in error.limits), error.limits
    with pytest.raises(PlannerError) as info:
        planner.simulate(task, {"levels": [{"level": 1, "policy": [{"done": True}]}]}, runs=10**7)
    assert info.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert "max_simulation_runs" in info.value.message and "runs" in violations_of(info.value)
    server.wait_for_request(method="SimulateStrategy", status="INVALID_ARGUMENT")
    assert planner.health() == "SERVING"


def test_message_size_limit_is_invalid_argument_and_logged():
    log = io.StringIO()
    requestlog.configure(log)
    server, port = create_server(0, config=ServiceConfig(workers=1, max_message_bytes=32 * 1024))
    try:
        task = example("lmt-fig10-biased-search")
        task["description"] = "x" * 64 * 1024
        with Planner(f"127.0.0.1:{port}", timeout=10) as p:
            with pytest.raises(PlannerError) as info:
                p.plan(task)
            assert info.value.code == grpc.StatusCode.INVALID_ARGUMENT
            assert "max_message_bytes" in info.value.message and info.value.reason == "LIMIT_EXCEEDED"
            assert p.health() == "SERVING"
    finally:
        server.stop(0).wait()
        requestlog.configure()
    lines = [json.loads(x) for x in log.getvalue().splitlines() if '"request"' in x]
    assert [(e["method"], e["status"]) for e in lines] == [("SynthesizeStrategy", "INVALID_ARGUMENT")]
    assert "max_message_bytes" in lines[0]["error"]


# --- deadlines and cancellation ------------------------------------------------------------


def test_deadline_interrupts_a_hard_task_and_frees_the_worker(planner, server):
    hard = comb_task(30)
    hard_hash = task_hash(task_from_proto(task_message(hard)))

    def cancelled_plan():
        with pytest.raises(PlannerError) as info:
            planner.plan(hard, timeout=0.1)
        assert info.value.code == grpc.StatusCode.DEADLINE_EXCEEDED

    before = len(server.requests(method="SynthesizeStrategy", task_hash=hard_hash))
    cancelled_plan()
    # The worker stopped: the request's line is written when its worker
    # process has been killed and reaped, with the status the client saw.
    line = server.wait_for_request(timeout=60, method="SynthesizeStrategy", task_hash=hard_hash)
    assert line["status"] == "DEADLINE_EXCEEDED", line
    # Killed, or (when the deadline had nearly passed as it started) it
    # stopped on its own at the time limit it was given; never a failure.
    assert line.get("worker_killed") is True or "worker_error" not in line, line
    # The next request is served normally.
    quick = with_options(example("lmt-fig15-history"), directions=4)
    assert planner.plan(quick, skip_certification=True).status == EXACT

    # Memory returns to its level: more cancelled hard requests leave no residue.
    rss0 = server.rss_kib()
    for _ in range(3):
        cancelled_plan()
    deadline = time.monotonic() + 60
    while len(server.requests(method="SynthesizeStrategy", task_hash=hard_hash)) < before + 4:
        assert time.monotonic() < deadline, "a cancelled request was never logged (worker stuck?)"
        time.sleep(0.02)
    growth = server.rss_kib() - rss0
    assert growth < 40 * 1024, f"RSS grew by {growth} KiB over 3 cancelled requests"


def test_closing_the_stream_cancels_the_work(planner, server):
    hard = comb_task(24)
    hard_hash = task_hash(task_from_proto(task_message(hard)))
    stream = planner.plan_stream(hard, timeout=60)
    first = next(stream)
    assert first.HasField("progress")
    stream.close()
    line = server.wait_for_request(method="SynthesizeStrategy", task_hash=hard_hash, timeout=30)
    assert line["status"] == "CANCELLED" and line["worker_killed"] is True, line
    assert planner.preimage(example("lmt-fig10-biased-search"), -0.87).covers_start


# --- concurrency ---------------------------------------------------------------------------

CONCURRENT_TASKS = [
    with_options(example(name), directions=4)
    for name in ("lmt-fig15-history", "lmt-fig11-two-motions", "infeasible-sticky", "lmt-fig10-biased-search")
]


def test_16_concurrent_plans_all_complete_correctly(planner):
    expected = []
    for task in CONCURRENT_TASKS:
        r = in_process(task, witnesses=False)
        expected.append((r.status.name, canonical_strategy(r.strategy) if r.strategy else None))
    jobs = [i % len(CONCURRENT_TASKS) for i in range(16)]

    def one(k):
        r = planner.plan(CONCURRENT_TASKS[k], skip_certification=True)
        got = (r.status.name, canonical_strategy(r.strategy) if r.strategy is not None else None)
        return k, got

    with ThreadPoolExecutor(16) as ex:
        results = list(ex.map(one, jobs))
    assert len(results) == 16
    for k, got in results:
        assert got == expected[k], CONCURRENT_TASKS[k]["name"]


def test_requests_beyond_the_pool_are_queued_or_refused_never_lost():
    workers, queued, n = 1, 1, 6
    server, port = create_server(0, config=ServiceConfig(workers=workers, max_queued_requests=queued))
    task = with_options(example("lmt-fig15-history"), directions=4)
    expected = canonical_strategy(in_process(task, witnesses=False).strategy)
    outcomes = []
    lock = threading.Lock()
    barrier = threading.Barrier(n)
    try:
        with Planner(f"127.0.0.1:{port}", timeout=60) as p:
            p.wait_until_ready(10)

            def one(_):
                barrier.wait()
                try:
                    r = p.plan(task, skip_certification=True)
                    outcome = ("ok", canonical_strategy(r.strategy) == expected)
                except PlannerError as e:
                    outcome = (e.code.name, [lim.description for lim in e.limits])
                with lock:
                    outcomes.append(outcome)

            with ThreadPoolExecutor(n) as ex:
                list(ex.map(one, range(n)))
            assert len(outcomes) == n  # every request got an answer
            ok = [o for o in outcomes if o[0] == "ok"]
            refused = [o for o in outcomes if o[0] != "ok"]
            assert all(correct for _, correct in ok)
            assert len(ok) >= workers + queued, outcomes
            assert refused, outcomes
            for code, limits in refused:
                assert code == "RESOURCE_EXHAUSTED"  # busy: retry later
                assert any("max_queued_requests" in text for text in limits), limits
            # Once the pool drains, it serves again.
            assert p.plan(task, skip_certification=True).status == EXACT
    finally:
        server.stop(0).wait()


# --- pre-images, verification, simulation ---------------------------------------------------


def test_preimage_equals_in_process(planner):
    from finemotion.core.geometry import build_free_space
    from finemotion.core.projection import preimage

    d = example("lmt-fig10-biased-search")
    r = planner.preimage(d, -0.87)
    task = task_from_proto(task_message(d))
    space = build_free_space(task)
    pre = preimage(space, Polygon(task.goal), -0.87, task.eps_v, stop_speed_fraction=task.options.stop_speed_fraction)
    assert r.covers_start and r.strong_area == pytest.approx(pre.strong_region.area, rel=1e-12)
    assert r.weak_area == pytest.approx(pre.weak_region.area, rel=1e-12)

    def union(areas):
        return unary_union(
            [
                Polygon([(p.x, p.y) for p in a.exterior.points], [[(p.x, p.y) for p in h.points] for h in a.holes])
                for a in areas
            ]
        )

    assert union(r.strong).area == pytest.approx(r.strong_area, rel=1e-9)
    assert union(r.strong).symmetric_difference(pre.strong_region).area < 1e-9
    assert union(r.weak).buffer(1e-9).covers(union(r.strong))


def test_verify_and_simulate_a_planned_strategy(planner, planned):
    from finemotion.executor import Executor

    d = example("lmt-fig17-sensing")
    local = planned("lmt-fig17-sensing")[2]  # with its witnesses, as the service returns it
    cert = planner.verify(d, local.strategy.to_dict())
    assert_well_formed_certificate(cert)
    assert cert.certified, [o.detail for o in cert.not_proved()]
    sim = planner.simulate(d, local.strategy, runs=40, seed=3)
    assert isinstance(sim, model.SimulationReport)
    report = simulate_strategy(task_from_proto(task_message(d)), local.strategy, Executor, 40, seed=3)
    assert (sim.runs, sim.successes) == (report.runs, report.successes) == (40, 40)
    assert sim.success_rate == 1.0 and not sim.failures
    # The worst-case figures cross the API unchanged.
    figures = ("mean_motions", "p99_motions", "max_motions", "mean_time", "p99_time", "max_time")
    assert [getattr(sim, f) for f in figures] == pytest.approx([getattr(report, f) for f in figures], rel=1e-12)
    assert 1 <= sim.mean_motions <= sim.p99_motions <= sim.max_motions <= 2
    assert 0 < sim.mean_time <= sim.p99_time <= sim.max_time


# --- CLI --server ------------------------------------------------------------------------------


def test_cli_preimage_with_server_prints_the_same(server, capsys):
    fig10 = str(EXAMPLES / "lmt-fig10-biased-search.json")
    assert cli.main(["preimage", fig10, "-d", "-50", "--json"]) == 0
    local = json.loads(capsys.readouterr().out)
    assert cli.main(["preimage", fig10, "-d", "-50", "--json", "--server", server.target]) == 0
    remote = json.loads(capsys.readouterr().out)
    assert remote == local


def test_remote_functions_return_the_typed_model(planner):
    """finemotion.cli.remote gives the typed model, with the in-process values, for the CLI's printers."""
    from finemotion.cli import remote
    from finemotion.executor import Executor

    d = with_options(example("lmt-fig15-history"), directions=4)
    msg = task_message(d)
    local = in_process(d)
    got = remote.plan(planner, msg)
    assert isinstance(got, model.PlanResult)
    assert (got.status.name, got.motions) == (local.status.name, local.motions)
    assert canonical_strategy(got.strategy) == canonical_strategy(local.strategy)
    # The times the service's check proved are stated in the strategy it returns.
    times = [(e.seconds, e.to_goal_seconds) for e in got.certificate.execution]
    assert times and [(lv.worst_case_seconds, lv.worst_case_to_goal_seconds) for lv in got.strategy.levels] == times
    # Counts are ints again, as in-process; times stay floats.
    assert got.stats["directions"] == local.stats["directions"] and isinstance(got.stats["directions"], int)
    assert isinstance(got.stats["projection_time"], float)
    assert got.certified == (got.certificate is not None and got.certificate.certified)
    report = remote.simulate(planner, msg, got.strategy, 20, seed=5)
    expected = simulate_strategy(task_from_proto(msg), local.strategy, Executor, 20, seed=5)
    assert isinstance(report, model.SimulationReport)
    assert (report.runs, report.successes) == (expected.runs, expected.successes)
    cert = remote.verify(planner, msg, got.strategy)
    assert_well_formed_certificate(cert)
    pre = remote.preimage(planner, msg, -1.57)
    assert isinstance(pre, model.PreimageResult) and pre.direction == pytest.approx(-1.57)


def test_cli_server_errors_have_the_cli_exit_codes(server, tmp_path, capsys):
    bad = example("lmt-fig10-biased-search")
    bad["uncertainty"]["velocityAngle"] = 3.0
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    assert cli.main(["preimage", str(path), "-d", "0", "--server", server.target]) == cli.EXIT_INVALID
    err = capsys.readouterr().err
    assert "uncertainty.velocity_angle" in err and str(path) in err
    fig10 = str(EXAMPLES / "lmt-fig10-biased-search.json")
    assert cli.main(["preimage", fig10, "-d", "0", "--server", "127.0.0.1:1", "--timeout", "2"]) == cli.EXIT_INTERNAL
    assert "cannot reach" in capsys.readouterr().err


# --- shutdown -----------------------------------------------------------------------------------


def test_sigterm_drains_then_stops_cleanly(tmp_path):
    # A long drain: health must be NOT_SERVING during it, whenever the check
    # happens; a second SIGTERM ends the drain (and the grace) at once.
    proc = ServerProcess(service_argv("--workers", "1", "--drain", "600", "--grace", "600"), tmp_path / "log")
    try:
        with Planner(proc.target, timeout=60) as p:
            assert p.health() == "SERVING", proc.log_path.read_text()
            proc.proc.send_signal(signal.SIGTERM)
            wait_for_event(proc, "shutdown")
            assert p.health() == "NOT_SERVING", proc.log_path.read_text()
            # Still draining: planning requests are still answered.
            assert p.preimage(example("lmt-fig10-biased-search"), -0.87).covers_start, proc.log_path.read_text()
            proc.proc.send_signal(signal.SIGTERM)
            code = proc.wait_exit(60)
        log = proc.log_path.read_text()
        assert code == 0, log
        stopped = proc.log()[-1]
        assert stopped["event"] == "stopped" and stopped["clean"] is True, log
        assert stopped["stopped_at_grace"] == 0, log
        assert [e["status"] for e in proc.requests()] == ["OK"], log
    finally:
        proc.kill()


def test_sigterm_stops_unfinished_work_with_a_clear_status(tmp_path):
    proc = ServerProcess(service_argv("--workers", "1", "--grace", "0.5"), tmp_path / "log")
    outcome = {}
    try:
        p = Planner(proc.target, timeout=600)
        hard = comb_task(24)
        started = threading.Event()

        def long_request():
            try:
                p.plan(hard, progress=lambda e: started.set())
                outcome["code"] = "OK"
            except PlannerError as e:
                outcome["code"], outcome["message"], outcome["reason"] = e.code.name, e.message, e.reason

        t = threading.Thread(target=long_request)
        t.start()
        assert started.wait(60), "no progress from the hard task"
        proc.proc.send_signal(signal.SIGTERM)
        code = proc.wait_exit(60)
        assert code == 0, proc.log_path.read_text()
        t.join(60)
        # The running request was stopped after the grace period and told why.
        assert outcome.get("code") == "UNAVAILABLE", outcome
        assert "grace period of 0.5 s" in outcome["message"] and outcome["reason"] == "SHUTTING_DOWN"
        line = proc.requests(method="SynthesizeStrategy")[-1]
        assert line["status"] == "UNAVAILABLE" and line["worker_killed"] is True, line
        stopped = proc.log()[-1]
        assert stopped["event"] == "stopped" and stopped["clean"] is True and stopped["stopped_at_grace"] == 1
        p.close()
    finally:
        proc.kill()


def wait_for_event(proc: ServerProcess, name: str, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = [e for e in proc.log() if e.get("event") == name]
        if found:
            return found[-1]
        time.sleep(0.02)
    raise AssertionError(f"no {name} event in the log within {timeout} s:\n{proc.log_path.read_text()}")


# --- without the certificate checker --------------------------------------------------------


def test_without_the_checker_verify_is_unimplemented_and_plans_are_not_certified(monkeypatch):
    import finemotion.service.planner

    monkeypatch.setattr(finemotion.service.planner, "CHECKER_MODULE", "finemotion.core.no_such_checker")
    server, port = create_server(0, config=ServiceConfig(workers=1))
    try:
        d = with_options(example("lmt-fig15-history"), directions=4)
        with Planner(f"127.0.0.1:{port}", timeout=30) as p:
            result = p.plan(d)
            assert result.status is EXACT and not result.certified
            assert result.certificate is None
            assert "not available" in result.certification_detail
            with pytest.raises(PlannerError) as info:
                p.verify(d, result.strategy)
            assert info.value.code == grpc.StatusCode.UNIMPLEMENTED
            assert p.health() == "SERVING"
    finally:
        server.stop(0).wait()


def test_the_embedded_default_plans_like_a_server(planned):
    # Planner() runs the same service in this process: same result as the
    # in-process solver, and the embedded server is gone after close().
    task = example("lmt-fig10-biased-search")
    with Planner(timeout=120) as embedded:
        assert embedded.health() == "SERVING"
        result = embedded.plan(task)
        target = embedded.target
    local = planned("lmt-fig10-biased-search")[2]
    assert result.status is EXACT and result.motions == local.motions == 1
    assert canonical_strategy(result.strategy) == canonical_strategy(local.strategy)
    assert result.certificate.certified
    with Planner(target, timeout=5) as gone:
        with pytest.raises(PlannerError) as info:
            gone.health(timeout=2)
    assert info.value.code in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)


# --- Planner() and Planner("host:port"): the same typed results -----------------------------------


def _untimed(d):
    """A result's canonical JSON without what depends on the clock (``seconds``, ``wallSeconds``, ``*_time`` stats)."""
    if isinstance(d, dict):
        return {k: _untimed(v) for k, v in d.items() if not k.lower().endswith("seconds") and not k.endswith("_time")}
    if isinstance(d, list):
        return [_untimed(v) for v in d]
    return d


@pytest.fixture(scope="module")
def both_planners():
    """An embedded Planner() and a Planner("host:port") of a server started with create_server(0)."""
    server, port = create_server(0, config=ServiceConfig(workers=2))
    try:
        with Planner(timeout=120) as embedded, Planner(f"127.0.0.1:{port}", timeout=120) as remote:
            remote.wait_until_ready(10)
            yield {"embedded": embedded, "remote": remote}
    finally:
        server.stop(0).wait()


def test_embedded_and_remote_planners_give_the_same_typed_result(both_planners):
    task = example("lmt-fig15-history")
    results, events = {}, {}
    for name, planner in both_planners.items():
        events[name] = []
        results[name] = planner.plan(task, progress=events[name].append)
    embedded, remote = results["embedded"], results["remote"]
    for r in (embedded, remote):
        assert isinstance(r, model.PlanResult) and isinstance(r.strategy, model.Strategy)
        assert isinstance(r.certificate, model.Certificate) and r.certified
        # The status is the enum member, printed by name (the proto number is .number).
        assert r.status is model.PlanStatus.EXACT_SOLUTION and r.status.number == 1
        assert "EXACT_SOLUTION" in str(r.status) and str(r.status) != "1"
        assert {o.verdict for o in r.certificate.obligations} == {model.Verdict.PROVED}
    assert _untimed(embedded.to_dict()) == _untimed(remote.to_dict())
    assert embedded.strategy == remote.strategy  # the typed objects themselves are equal

    # The same reports; the stream also repeats the last one every HEARTBEAT_SECONDS while a
    # phase runs, as many times as the machine's speed makes it: those repeats are left out.
    def reports(evs):
        keys = [(e.phase, e.level, e.directions, e.done, e.total) for e in evs]
        return [k for i, k in enumerate(keys) if i == 0 or k != keys[i - 1]]

    assert reports(events["embedded"]) == reports(events["remote"])
    assert all(isinstance(e, model.PlanProgress) for e in events["embedded"] + events["remote"])
    # Verify, simulate and pre-image answer alike too.
    certs = [p.verify(task, embedded.strategy) for p in both_planners.values()]
    assert _untimed(certs[0].to_dict()) == _untimed(certs[1].to_dict()) and certs[0].certified
    sims = [p.simulate(task, embedded.strategy, runs=10, seed=2) for p in both_planners.values()]
    assert _untimed(sims[0].to_dict()) == _untimed(sims[1].to_dict()) and sims[0].successes == 10
    pres = [p.preimage(task, -1.2) for p in both_planners.values()]
    assert pres[0] == pres[1] and isinstance(pres[0], model.PreimageResult)


@pytest.mark.parametrize("which", ["embedded", "remote"])
def test_time_limit_and_cancellation_behave_alike(both_planners, which):
    planner = both_planners[which]
    # The task's own time limit reached: a normal answer, TIMEOUT, no strategy.
    r = planner.plan(with_options(example("lmt-fig17-sensing"), timeLimitSeconds=1e-3))
    assert r.status is model.PlanStatus.TIMEOUT and r.strategy is None and not r.certified
    assert r.reason
    # The call's deadline passed: an error, DEADLINE_EXCEEDED.
    with pytest.raises(PlannerError) as info:
        planner.plan(comb_task(24), timeout=0.2)
    assert info.value.code == grpc.StatusCode.DEADLINE_EXCEEDED
    # Closing the raw stream cancels; the planner serves on.
    stream = planner.plan_stream(comb_task(24), timeout=60)
    assert next(stream).HasField("progress")
    stream.close()
    assert planner.preimage(example("lmt-fig10-biased-search"), -0.87).covers_start
