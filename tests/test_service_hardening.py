"""The service bounds every request: time, memory, size, arrival, decoding.

In-process servers (``create_server`` on port 0) with their request log
captured; no test sleeps for timing or asserts a wall-clock race.  Where a
bound in seconds is the point (a heavy task must not delay a small request
past its own deadline by more than a second), it is measured against the
small request's own latency in the same run.
"""

from __future__ import annotations

import io
import json
import threading
import time

import grpc
import pytest
from google.protobuf import json_format

from finemotion import Planner, PlannerError
from finemotion.v1 import planner_pb2, task_pb2
from finemotion.service import requestlog, worker
from finemotion.service.limits import ServiceConfig
from finemotion.service.server import create_server
from finemotion.core.strategylimits import StrategyLimits
from tests.service_helpers import example, heavy_task, total_vertices

PREIMAGE = "/finemotion.v1.PlannerService/ComputePreimage"


class LoggedServer:
    """An in-process server whose JSON request log is kept in memory."""

    def __init__(self, **config):
        self.stream = io.StringIO()
        requestlog.configure(self.stream)
        self.server, self.port = create_server(0, config=ServiceConfig(**config))
        self.target = f"127.0.0.1:{self.port}"

    def requests(self, **match):
        out = []
        for line in self.stream.getvalue().splitlines():
            e = json.loads(line)
            if e.get("event") == "request" and all(e.get(k) == v for k, v in match.items()):
                out.append(e)
        return out

    def wait_for_request(self, timeout: float = 60.0, **match) -> dict:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            found = self.requests(**match)
            if found:
                return found[-1]
            time.sleep(0.02)
        raise AssertionError(f"no request log line matching {match}; log:\n{self.stream.getvalue()}")

    def close(self):
        self.server.stop(0).wait()
        requestlog.configure()


@pytest.fixture
def logged():
    servers = []

    def make(**config):
        s = LoggedServer(**config)
        servers.append(s)
        return s

    yield make
    for s in servers:
        s.close()


def preimage_bytes(task: dict, direction: float = -0.87) -> bytes:
    msg = planner_pb2.ComputePreimageRequest(task=json_format.ParseDict(task, task_pb2.Task()), direction=direction)
    return msg.SerializeToString()


def rss_kib() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS")


# --- time and memory -----------------------------------------------------------------------------

HEAVY = {"902 vertices": (128, 6, 128, 3), "3856 vertices": (256, 14, 256, 8)}


@pytest.mark.parametrize("name", list(HEAVY))
def test_heavy_task_past_its_deadline_frees_the_worker_and_its_memory(logged, name):
    task = heavy_task(*HEAVY[name])
    assert total_vertices(task) == int(name.split()[0])
    srv = logged(workers=1)  # one worker: the small request needs the heavy one's
    small = example("lmt-fig10-biased-search")
    with Planner(srv.target, timeout=60) as p:
        t = time.monotonic()
        assert p.preimage(small, -0.87).covers_start
        reference = time.monotonic() - t  # the small request's own latency, now
        rss0 = rss_kib()
        t0 = time.monotonic()
        with pytest.raises(PlannerError) as info:
            p.preimage(task, -1.57, timeout=5)
        assert info.value.code == grpc.StatusCode.DEADLINE_EXCEEDED
        assert p.preimage(small, -0.87).covers_start
        answered = time.monotonic() - t0
    # The small request, queued behind the heavy one on the only worker, is
    # answered within 1 s of the heavy one's deadline (plus its own latency).
    assert answered < 5 + 1 + 2 * reference, (answered, reference)
    line = srv.wait_for_request(method="ComputePreimage", status="DEADLINE_EXCEEDED")
    assert line["worker_killed"] is True
    assert line["worker_peak_rss_mib"] * 2**20 < ServiceConfig().request_memory_bytes
    # The memory was the worker's: the server itself did not grow.
    assert rss_kib() - rss0 < 64 * 1024


def test_a_request_over_its_memory_budget_fails_naming_the_budget(logged):
    # A budget small requests fit in (the worker's address space starts near
    # 190 MiB: the interpreter, Z3, GEOS, numpy) and the heavy task does not.
    budget = 320 * 2**20
    srv = logged(workers=2, request_memory_bytes=budget)
    heavy = heavy_task(*HEAVY["902 vertices"])
    small = example("lmt-fig10-biased-search")
    with Planner(srv.target, timeout=600) as p:
        other = {}

        def meanwhile():
            other["covers"] = p.preimage(small, -0.87).covers_start

        with pytest.raises(PlannerError) as info:
            t = threading.Thread(target=meanwhile)
            t.start()
            try:
                p.preimage(heavy, -1.57)
            finally:
                t.join(120)
        error = info.value
        assert error.code == grpc.StatusCode.RESOURCE_EXHAUSTED
        assert error.reason == "MEMORY_BUDGET_EXCEEDED"
        assert "per-request memory budget of 320 MiB" in error.message
        assert "request_memory_bytes" in error.message
        assert error.metadata["request_memory_bytes"] == str(budget)
        # Other requests are unaffected.
        assert other == {"covers": True}
        assert p.preimage(small, -0.87).covers_start
    line = srv.wait_for_request(method="ComputePreimage", status="RESOURCE_EXHAUSTED")
    assert "memory budget" in line["error"]


def test_worker_memory_budget_and_kill():
    cancel = threading.Event()
    ok = worker.run("allocate", {"bytes": 16 * 2**20}, memory_bytes=1 * 2**30, cancel=cancel)
    assert not ok.stopped and ok.peak_rss_bytes >= 16 * 2**20
    with pytest.raises(worker.WorkerFailed) as info:
        worker.run("allocate", {"bytes": 2 * 2**30}, memory_bytes=1 * 2**30, cancel=cancel)
    assert info.value.kind == "memory"
    # A child that would sleep for an hour is killed when its request ends.
    timer = threading.Timer(0.2, cancel.set)
    timer.start()
    out = worker.run("allocate", {"bytes": 2**20, "seconds": 3600}, memory_bytes=0, cancel=cancel)
    assert out.stopped and out.exitcode == -9


# --- transport ------------------------------------------------------------------------------------


def test_90_half_sent_requests_on_one_connection_leave_health_and_planning_answered(logged):
    srv = logged(workers=2)
    release = threading.Event()
    held = []

    def blocked_body():
        # A call whose request message never arrives (headers sent, no body).
        release.wait()
        if False:
            yield b""

    attacker = grpc.insecure_channel(srv.target)
    hold = attacker.stream_unary(PREIMAGE, request_serializer=None, response_deserializer=None)
    try:
        for _ in range(90):
            held.append(hold.future(blocked_body(), timeout=600))
        # The server holds as many of them as one connection may open.
        end = time.monotonic() + 60
        while srv.server.servicer.active < ServiceConfig().max_concurrent_streams:
            assert time.monotonic() < end, srv.server.servicer.active
            time.sleep(0.01)
        # Health checks and a new planning call from another client are answered.
        with Planner(srv.target, timeout=60) as p:
            assert p.health() == "SERVING"
            assert p.preimage(example("lmt-fig10-biased-search"), -0.87).covers_start
            assert p.health("finemotion.v1.PlannerService") == "SERVING"
    finally:
        release.set()
        for f in held:
            f.cancel()
        attacker.close()
    assert srv.requests(method="ComputePreimage", status="OK")


def test_a_request_that_does_not_arrive_in_time_is_cancelled_and_logged(logged):
    srv = logged(workers=1, request_arrival_seconds=0.5)
    release = threading.Event()

    def blocked_body():
        release.wait(120)
        if False:
            yield b""

    with grpc.insecure_channel(srv.target) as channel:
        call = channel.stream_unary(PREIMAGE, request_serializer=None, response_deserializer=None)
        try:
            with pytest.raises(grpc.RpcError) as info:
                call(blocked_body(), timeout=120)
            assert info.value.code() == grpc.StatusCode.CANCELLED
        finally:
            release.set()
    line = srv.wait_for_request(method="ComputePreimage")
    assert line["status"] == "CANCELLED" and "did not arrive within 0.5 s" in line["error"]


class _LateCallbackContext:
    """A servicer context whose termination callback gRPC has not run yet."""

    def __init__(self):
        self.callbacks = []

    def peer(self):
        return "ipv4:127.0.0.1:1"

    def time_remaining(self):
        return None

    def add_callback(self, fn):
        self.callbacks.append(fn)
        return True


@pytest.mark.parametrize("arrival_timed_out", [False, True])
def test_a_call_that_ends_before_its_request_is_not_logged_ok_when_the_callback_comes_late(arrival_timed_out):
    # The handler can leave before gRPC runs the termination callback; the
    # request line is written when the handler leaves and must say why.
    from finemotion.service.planner import PlannerServicer

    stream = io.StringIO()
    requestlog.configure(stream)
    try:
        servicer = PlannerServicer(ServiceConfig(request_arrival_seconds=float("inf")), pool=None)
        context = _LateCallbackContext()

        def requests():
            call = next(iter(servicer._calls))
            call.arrival_timed_out = arrival_timed_out
            raise grpc.RpcError()
            yield b""

        servicer._unary("ComputePreimage", planner_pb2.ComputePreimageRequest, requests(), context)
        assert context.callbacks, "the termination callback was registered and has not run"
    finally:
        requestlog.configure()
    [line] = [json.loads(x) for x in stream.getvalue().splitlines() if '"request"' in x]
    assert line["status"] == "CANCELLED", line
    want = "did not arrive within" if arrival_timed_out else "ended before its request message arrived"
    assert want in line["error"], line


def test_undecodable_bytes_are_invalid_argument_and_logged(logged):
    srv = logged(workers=1)
    with grpc.insecure_channel(srv.target) as channel:
        call = channel.unary_unary(PREIMAGE, request_serializer=None, response_deserializer=None)
        with pytest.raises(grpc.RpcError) as info:
            call(b"\xff\xff\xff\xff", timeout=30)
        assert info.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        error = PlannerError.from_rpc_error(info.value)
        assert error.reason == "UNDECODABLE_REQUEST"
        assert error.violations and error.violations[0].field == "request"
    line = srv.wait_for_request(method="ComputePreimage")
    assert line["status"] == "INVALID_ARGUMENT" and line["task_hash"].startswith("raw:")


def _varint(n: int) -> bytes:
    out = b""
    while True:
        b, n = n & 0x7F, n >> 7
        out += bytes([b | (0x80 if n else 0)])
        if not n:
            return out


def test_unknown_fields_are_invalid_argument_naming_the_message(logged):
    srv = logged(workers=1)
    good = preimage_bytes(example("lmt-fig10-biased-search"))
    top = good + _varint(99 << 3) + _varint(7)  # field 99 (varint) of the request
    # ... and one inside the task: rewrite field 1 (task) with an extra field 77.
    req = planner_pb2.ComputePreimageRequest.FromString(good)
    task_bytes = req.task.SerializeToString() + _varint(77 << 3) + _varint(1)
    nested = (
        _varint(1 << 3 | 2)
        + _varint(len(task_bytes))
        + task_bytes
        + planner_pb2.ComputePreimageRequest(direction=-0.87).SerializeToString()
    )
    with grpc.insecure_channel(srv.target) as channel:
        call = channel.unary_unary(PREIMAGE, request_serializer=None, response_deserializer=None)
        for data, field, number in ((top, "request", 99), (nested, "task", 77)):
            with pytest.raises(grpc.RpcError) as info:
                call(data, timeout=30)
            assert info.value.code() == grpc.StatusCode.INVALID_ARGUMENT
            error = PlannerError.from_rpc_error(info.value)
            assert error.reason == "UNKNOWN_FIELDS"
            assert [(v.field, f"number {number}" in v.description) for v in error.violations] == [(field, True)]
        assert planner_pb2.ComputePreimageResponse.FromString(call(good, timeout=30)).covers_start
    assert [e["status"] for e in srv.requests(method="ComputePreimage")] == [
        "INVALID_ARGUMENT",
        "INVALID_ARGUMENT",
        "OK",
    ]


def test_a_request_already_past_its_deadline_is_logged(logged):
    srv = logged(workers=1)
    with grpc.insecure_channel(srv.target) as channel:
        grpc.channel_ready_future(channel).result(timeout=30)
        call = channel.unary_unary(PREIMAGE, request_serializer=None, response_deserializer=None)
        data = preimage_bytes(example("lmt-fig10-biased-search"))
        # Tiny deadlines: whichever of these reach the server arrive expired
        # (or expire while arriving); each that reaches it is logged once.
        for _ in range(20):
            with pytest.raises(grpc.RpcError) as info:
                call(data, timeout=1e-4)
            assert info.value.code() == grpc.StatusCode.DEADLINE_EXCEEDED
        assert planner_pb2.ComputePreimageResponse.FromString(call(data, timeout=30)).covers_start
    srv.wait_for_request(method="ComputePreimage", status="OK")
    statuses = {e["status"] for e in srv.requests(method="ComputePreimage")}
    assert statuses <= {"DEADLINE_EXCEEDED", "OK"}, statuses


# --- strategy size limits ----------------------------------------------------------------------------


def _strategy(levels: int = 1, regions: int = 1, digits: int = 0) -> dict:
    region = {
        "observation": [{"exterior": {"points": [{"x": 0, "y": 0}, {"x": 1, "y": 0}, {"x": 0, "y": 1}]}}],
        "direction": -1.0,
    }
    if digits:
        region["witness"] = {"pieces": [{"rank": 0, "points": [{"x": "1" * digits + "/3", "y": "0"}]}]}
    return {"levels": [{"level": i + 1, "policy": [region] * regions} for i in range(levels)]}


@pytest.mark.parametrize("method", ["verify", "simulate"])
def test_strategy_size_limits_are_invalid_argument_naming_the_field(logged, method):
    srv = logged(
        workers=1, strategy_limits=StrategyLimits(max_levels=4, max_regions_per_level=50, max_rational_digits=100)
    )
    task = example("lmt-fig10-biased-search")
    cases = [
        (_strategy(levels=5), "max_levels", "strategy.levels"),
        (_strategy(regions=60), "max_regions_per_level", "strategy.levels[0].policy"),
        (_strategy(digits=500), "max_rational_digits", "strategy.levels[0].policy[0].witness.pieces[0].points[0].x"),
    ]
    with Planner(srv.target, timeout=60) as p:
        for strategy, limit, field in cases:
            with pytest.raises(PlannerError) as info:
                if method == "verify":
                    p.verify(task, strategy)
                else:
                    p.simulate(task, strategy, runs=5)
            error = info.value
            assert error.code == grpc.StatusCode.INVALID_ARGUMENT, error
            assert error.reason == "LIMIT_EXCEEDED" and error.metadata["limits"] == limit
            fields = {v.field: v.description for v in error.violations}
            assert field in fields and limit in fields[field], fields
        assert p.health() == "SERVING"
    assert len(srv.requests(status="INVALID_ARGUMENT")) == len(cases)


def test_a_request_that_expires_while_queued_is_answered_and_logged_at_once(logged):
    from tests.service_helpers import comb_task

    srv = logged(workers=1, max_queued_requests=4)
    with Planner(srv.target, timeout=600) as p:
        stream = p.plan_stream(comb_task(24), timeout=600)
        assert next(stream).HasField("progress")
        with pytest.raises(PlannerError) as info:
            p.preimage(example("lmt-fig10-biased-search"), -0.87, timeout=0.5)
        assert info.value.code == grpc.StatusCode.DEADLINE_EXCEEDED
        line = srv.wait_for_request(method="ComputePreimage")
        assert line["status"] == "DEADLINE_EXCEEDED" and "worker_s" not in line
        # ... while the long plan still holds the only worker.
        assert not srv.requests(method="SynthesizeStrategy")
        stream.close()
    assert srv.wait_for_request(method="SynthesizeStrategy")["status"] == "CANCELLED"
    # Both slots are free again.
    assert srv.server.pool.load() == (0, 0)


def test_a_shutdown_that_cannot_stop_a_request_is_reported_unclean(logged, monkeypatch):
    """A worker that ignores its kill (simulated here) makes the shutdown
    unclean: ``finemotion serve`` then exits with status 1."""
    from finemotion.service import server as server_module

    stuck = threading.Event()
    release = threading.Event()

    def never_stops(kind, payload, **kwargs):
        stuck.set()
        release.wait(120)
        return worker.Outcome(stopped=True)

    monkeypatch.setattr(worker, "run", never_stops)
    monkeypatch.setattr(server_module.PlannerServer, "KILL_SECONDS", 0.5)
    srv = logged(workers=1)
    outcome = {}
    with Planner(srv.target, timeout=600) as p:

        def call():
            try:
                p.preimage(example("lmt-fig10-biased-search"), -0.87)
            except PlannerError as e:
                outcome["code"] = e.code.name

        t = threading.Thread(target=call)
        t.start()
        assert stuck.wait(60)
        srv.server.stop(grace=0).wait(60)
        report = srv.server.shutdown_report
        release.set()
        t.join(60)
    assert report["clean"] is False and report["stopped_at_grace"] == 1 and report["unfinished"] == 1, report


def test_a_request_without_a_deadline_is_bounded_by_the_server(logged):
    srv = logged(workers=1, max_request_seconds=1.0)
    with grpc.insecure_channel(srv.target) as channel:
        call = channel.unary_unary(PREIMAGE, request_serializer=None, response_deserializer=None)
        with pytest.raises(grpc.RpcError) as info:
            call(preimage_bytes(heavy_task(*HEAVY["902 vertices"]), -1.57))  # no deadline
        error = PlannerError.from_rpc_error(info.value)
        assert error.code == grpc.StatusCode.DEADLINE_EXCEEDED and error.reason == "SERVER_TIME_LIMIT"
        assert "max_request_seconds" in error.message
        small = planner_pb2.ComputePreimageResponse.FromString(
            call(preimage_bytes(example("lmt-fig10-biased-search")), timeout=60)
        )
        assert small.covers_start
    line = srv.wait_for_request(method="ComputePreimage", status="DEADLINE_EXCEEDED")
    assert line["worker_killed"] is True and "max_request_seconds" in line["error"]


def test_a_strategy_the_executor_cannot_run_is_invalid_argument_naming_the_field(logged):
    # SimulateStrategy runs the robot-side executor: what it refuses (here a
    # TIME predicate without its duration) is the client's error, named.
    srv = logged(workers=1)
    task = example("lmt-fig10-biased-search")
    strategy = _strategy()
    strategy["levels"][0]["policy"][0]["predicate"] = {"kind": "PREDICATE_KIND_TIME"}
    with Planner(srv.target, timeout=60) as p:
        with pytest.raises(PlannerError) as info:
            p.simulate(task, strategy, runs=5)
    error = info.value
    assert error.code == grpc.StatusCode.INVALID_ARGUMENT, error
    fields = {v.field: v.description for v in error.violations}
    assert "strategy.levels[0].policy[0].predicate.maxDuration" in fields, fields
    assert len(srv.requests(status="INVALID_ARGUMENT")) == 1


# --- conversions between the messages and the typed model ------------------------------------------


def test_convert_takes_the_model_or_its_dict_and_round_trips():
    from finemotion import model
    from finemotion.service import convert
    from finemotion.v1 import strategy_pb2

    d = _strategy(levels=2, digits=3)
    d["levels"][0]["policy"][0]["predicate"] = {"kind": "PREDICATE_KIND_STICK", "settleTime": 0.2}
    typed = model.Strategy.from_dict(d)
    msg = convert.strategy_message(typed)
    assert msg == convert.strategy_message(d) == json_format.ParseDict(d, strategy_pb2.Strategy())
    assert convert.strategy_model(msg) == typed
    assert convert.from_message(msg, model.Strategy).to_dict() == json_format.MessageToDict(msg)
    cert = {"obligations": [{"kind": "OBLIGATION_KIND_COVERAGE", "verdict": "VERDICT_PROVED"}], "certified": True}
    assert convert.certificate_message(cert) == convert.certificate_message(model.Certificate.from_dict(cert))
    # A dict the message does not describe is refused naming the field, never sent half-read.
    with pytest.raises(model.ModelError) as err:
        convert.certificate_message(dict(cert, verdicts=[]))
    assert err.value.field == "certificate.verdicts"
    assert convert.synthesis_status("UNCERTIFIED") == planner_pb2.SYNTHESIS_STATUS_UNCERTIFIED
    assert convert.status_name(planner_pb2.SYNTHESIS_STATUS_TIMEOUT) == "TIMEOUT"


def test_structural_validation_reads_the_typed_strategy_with_proto_field_paths():
    from finemotion import model
    from finemotion.strategymodel import validate_strategy

    good = _strategy()
    assert validate_strategy(model.Strategy.from_dict(good)) == []
    bad = _strategy(levels=2)
    bad["levels"][0]["policy"][0] = {
        "direction": "NaN",
        "predicate": {"settleTime": -1},
        "observation": [{"exterior": {"points": [{"x": 0, "y": "Infinity"}]}}, {}],
    }
    bad["levels"][1]["policy"] = []
    found = {v.field: v.description for v in validate_strategy(model.Strategy.from_dict(bad))}
    p = "strategy.levels[0].policy[0]"
    assert set(found) == {
        f"{p}.direction",
        f"{p}.predicate.settle_time",
        f"{p}.observation[0].exterior.points",
        f"{p}.observation[0].exterior.points[0].y",
        f"{p}.observation[1].exterior.points",
        "strategy.levels[1].policy",
    }, found
    assert "got 0" in found[f"{p}.observation[1].exterior.points"]  # an absent exterior has no points
    # A done region needs no direction; an absent strategy is required.
    done = {"levels": [{"policy": [{"done": True, "direction": "NaN"}]}]}
    assert validate_strategy(model.Strategy.from_dict(done)) == []
    assert [v.field for v in validate_strategy(None)] == ["strategy"]


def test_the_service_refuses_a_structurally_bad_strategy_naming_the_field(logged):
    srv = logged(workers=1)
    strategy = _strategy()
    strategy["levels"][0]["policy"][0]["direction"] = "Infinity"
    with Planner(srv.target, timeout=60) as p:
        for call in (
            lambda: p.verify(example("lmt-fig10-biased-search"), strategy),
            lambda: p.simulate(example("lmt-fig10-biased-search"), strategy, runs=3),
        ):
            with pytest.raises(PlannerError) as info:
                call()
            assert info.value.code == grpc.StatusCode.INVALID_ARGUMENT
            assert "strategy.levels[0].policy[0].direction" in {v.field for v in info.value.violations}
