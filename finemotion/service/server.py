"""Building and running the gRPC server.

``create_server(port=0)`` gives a started server on a free loopback port
(tests, embedding); ``python -m finemotion.service`` and ``finemotion serve`` run one
until SIGTERM or SIGINT, then shut down: health turns NOT_SERVING, after
``--drain`` seconds new calls are refused (UNAVAILABLE), running requests
get ``--grace`` seconds, then their worker processes are killed and they are
answered UNAVAILABLE.  The process exits 0 when every request was answered
and logged and every worker reaped, 1 otherwise.  A second signal ends the
drain and grace periods at once.
"""

from __future__ import annotations

import argparse
import faulthandler
import logging
import os
import signal
import sys
import threading
import time
from concurrent import futures
from dataclasses import replace
from typing import Optional, Sequence, Tuple

import grpc
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from finemotion.core.strategylimits import StrategyLimits
from finemotion.taskmodel import Limits

from . import argtypes, operations, requestlog, worker
from .limits import ServiceConfig, format_bytes
from .planner import SERVICE_NAME, PlannerServicer
from .pool import WorkerPool

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 50051
#: Environment variables that give the defaults of --host and --port (the
#: container sets them; the health probe reads the same ones).
HOST_ENV = "FINEMOTION_HOST"
PORT_ENV = "FINEMOTION_PORT"
#: Smallest per-request memory budget accepted on the command line.
MIN_REQUEST_MEMORY = 256 * 2**20
#: How often the main thread wakes while it serves, to run a signal handler whose signal another
#: thread received (seconds).
SIGNAL_POLL_SECONDS = 0.25


def address(host: str, port: int) -> str:
    """``host:port``, with an IPv6 host in brackets."""
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"{host}:{port}"


class _OwnThreads:
    """Registers a servicer's handlers so that they run on their own threads.

    Health checks and reflection get a small thread pool of their own, so
    that they are answered however many planning calls hold the planning
    threads (gRPC python picks the pool from the handler's
    ``experimental_thread_pool``).
    """

    def __init__(self, server: grpc.Server, pool: futures.ThreadPoolExecutor):
        self._server = server
        self._pool = pool

    def _wrap(self, handler):
        pool = self._pool

        def wrapper(behavior):
            def run(*args, **kwargs):
                return behavior(*args, **kwargs)

            run.experimental_thread_pool = pool
            return run

        return grpc.experimental.wrap_server_method_handler(wrapper, handler) if handler else handler

    def add_generic_rpc_handlers(self, handlers) -> None:
        outer = self

        class Pooled(grpc.GenericRpcHandler):
            def __init__(self, inner):
                self._inner = inner

            def service(self, details):
                return outer._wrap(self._inner.service(details))

        self._server.add_generic_rpc_handlers(tuple(Pooled(h) for h in handlers))

    def add_registered_method_handlers(self, service_name, method_handlers) -> None:
        self._server.add_registered_method_handlers(
            service_name, {name: self._wrap(h) for name, h in method_handlers.items()}
        )


class PlannerServer:
    """A gRPC server with the planner, health checking and reflection.

    Attributes
    ----------
    port : int
        The bound port (useful when 0 was asked for).
    health : grpc_health.v1.health.HealthServicer
        SERVING for ``""`` and ``finemotion.v1.PlannerService`` once started,
        NOT_SERVING from the start of shutdown on.
    shutdown_report : dict
        After :meth:`stop` has finished: ``clean`` (every request ended and
        every worker process was reaped in time), ``stopped_at_grace`` (requests
        still running when the grace period ended, answered UNAVAILABLE),
        ``duration_s``.
    """

    #: After the grace period, time allowed for the stopped requests'
    #: workers to be killed and their handlers to answer.
    KILL_SECONDS = 5.0

    def __init__(self, host: str = DEFAULT_HOST, port: int = 0, config: Optional[ServiceConfig] = None):
        self.config = config or ServiceConfig()
        self.host = host
        self.pool = WorkerPool(self.config.workers, self.config.max_queued_requests)
        options = [
            # The service answers requests over max_message_bytes itself
            # (INVALID_ARGUMENT, logged); the transport refuses far larger ones.
            ("grpc.max_receive_message_length", self.config.transport_message_bytes),
            ("grpc.max_send_message_length", self.config.max_message_bytes),
            # Calls per connection: one client cannot hold every thread.
            ("grpc.max_concurrent_streams", self.config.max_concurrent_streams),
            # Dead peers are found; abusive pings are refused.
            ("grpc.keepalive_time_ms", 60_000),
            ("grpc.keepalive_timeout_ms", 20_000),
            ("grpc.http2.min_ping_interval_without_data_ms", 10_000),
            ("grpc.http2.max_ping_strikes", 2),
            ("grpc.max_connection_idle_ms", 15 * 60_000),
            # Never share a port with another process silently.
            ("grpc.so_reuseport", 0),
        ]
        # No maximum_concurrent_rpcs: it would refuse health checks too.
        # Admission is the worker pool's (RESOURCE_EXHAUSTED, logged).
        self._server = grpc.server(
            futures.ThreadPoolExecutor(max_workers=self.config.planning_threads, thread_name_prefix="finemotion-rpc"),
            options=options,
        )
        self._health_threads = futures.ThreadPoolExecutor(
            max_workers=self.config.health_threads, thread_name_prefix="finemotion-health"
        )
        own = _OwnThreads(self._server, self._health_threads)
        self.servicer = PlannerServicer(self.config, self.pool)
        self.servicer.add_to_server(self._server)
        # Long-running plans: WaitOperation may block, so it runs on the planning threads.
        self.operations = operations.add_to_server(self.servicer.operations, self._server)
        self.health = health.HealthServicer()
        health_pb2_grpc.add_HealthServicer_to_server(self.health, own)
        for name in ("", SERVICE_NAME):
            self.health.set(name, health_pb2.HealthCheckResponse.NOT_SERVING)
        reflection.enable_server_reflection(
            (SERVICE_NAME, operations.SERVICE_NAME, health.SERVICE_NAME, reflection.SERVICE_NAME), own
        )
        try:
            self.port = self._server.add_insecure_port(address(host, port))
        except RuntimeError as e:
            raise OSError(f"cannot listen on {address(host, port)}: {e}") from None
        if not self.port:
            raise OSError(f"cannot listen on {address(host, port)}")
        self._stopping = threading.Lock()
        self._stopped: Optional[threading.Event] = None
        self._hurry = threading.Event()
        self.shutdown_report: dict = {}

    @property
    def target(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else ("::1" if self.host == "::" else self.host)
        return address(host, self.port)

    def start(self) -> "PlannerServer":
        # Start the worker processes' fork server now, not on the first request.
        warm = worker.warm_up()
        self._server.start()
        for name in ("", SERVICE_NAME):
            self.health.set(name, health_pb2.HealthCheckResponse.SERVING)
        requestlog.event(
            "serving",
            host=self.host,
            port=self.port,
            workers=self.config.workers,
            max_queued_requests=self.config.max_queued_requests,
            request_memory_bytes=self.config.request_memory_bytes,
            max_concurrent_streams=self.config.max_concurrent_streams,
            worker_start_s=round(warm, 3),
        )
        return self

    def stop(self, grace: Optional[float] = None, drain: Optional[float] = None) -> threading.Event:
        """Shut down: NOT_SERVING, ``drain`` s, refuse new calls, give running
        ones ``grace`` s, then stop them (workers killed, UNAVAILABLE).

        Returns an event set once the gRPC server has terminated; the outcome
        is in :attr:`shutdown_report`.  Safe to call more than once.
        """
        with self._stopping:
            if self._stopped is not None:
                return self._stopped
            grace = self.config.shutdown_grace_seconds if grace is None else grace
            drain = self.config.drain_seconds if drain is None else drain
            self.health.enter_graceful_shutdown()
            running, waiting = self.pool.load()
            requestlog.event(
                "shutdown", grace_s=grace, drain_s=drain, running=running, waiting=waiting, calls=self.servicer.active
            )
            self._stopped = threading.Event()
            threading.Thread(
                target=self._shutdown, args=(grace, drain), daemon=True, name="finemotion-shutdown"
            ).start()
            return self._stopped

    def hurry(self) -> None:
        """End the drain and grace periods of a shutdown now (a second signal)."""
        self._hurry.set()

    def _wait_idle(self, seconds: float) -> bool:
        end = time.monotonic() + seconds
        while self.servicer.active:
            left = end - time.monotonic()
            if left <= 0:
                return False
            if self._hurry.wait(min(0.02, left)):
                return self.servicer.active == 0
        return True

    def _shutdown(self, grace: float, drain: float) -> None:
        t0 = time.monotonic()
        try:
            if drain > 0:
                self._hurry.wait(drain)
            self.servicer.refuse_new("the server is shutting down; retry on another server")
            stopped = 0
            if not self._wait_idle(grace):
                stopped = self.servicer.stop_all(
                    f"the server is shutting down: the request did not finish within the shutdown grace "
                    f"period of {grace:g} s; retry on another server"
                )
            self._hurry.clear()
            finished = self._wait_idle(self.KILL_SECONDS)
            self._server.stop(0).wait(self.KILL_SECONDS)
            self._health_threads.shutdown(wait=False, cancel_futures=True)
            self.shutdown_report = {
                "clean": finished,
                "stopped_at_grace": stopped,
                "unfinished": self.servicer.active,
                "duration_s": round(time.monotonic() - t0, 3),
            }
        except Exception as e:  # noqa: BLE001 - reported, and the shutdown is not clean
            requestlog.event("shutdown_error", logging.ERROR, exc_info=True)
            self.shutdown_report = {
                "clean": False,
                "error": f"{type(e).__name__}: {e}",
                "unfinished": self.servicer.active,
                "duration_s": round(time.monotonic() - t0, 3),
            }
        finally:
            self._stopped.set()

    def wait_for_termination(self, timeout: Optional[float] = None) -> bool:
        return self._server.wait_for_termination(timeout)

    def join_workers(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the worker pool to finish its jobs."""
        done = threading.Event()

        def shut():
            self.pool.shutdown(wait=True)
            done.set()

        threading.Thread(target=shut, daemon=True).start()
        return done.wait(timeout)


def create_server(
    port: int = 0, host: str = DEFAULT_HOST, config: Optional[ServiceConfig] = None, start: bool = True
) -> Tuple[PlannerServer, int]:
    """Build (and by default start) a server; returns ``(server, bound port)``.

    ``port=0`` binds a free port.  Stop it with ``server.stop(grace)``.
    """
    server = PlannerServer(host, port, config)
    if start:
        server.start()
    return server, server.port


# ---------------------------------------------------------------------------
# Command line (python -m finemotion.service, finemotion serve)


def _env_port() -> int:
    text = os.environ.get(PORT_ENV)
    if not text:
        return DEFAULT_PORT
    try:
        return int(text)
    except ValueError:
        raise SystemExit(f"error: {PORT_ENV}={text!r} is not a port number") from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The server's command-line options (shared by ``finemotion serve``)."""
    base = ServiceConfig()
    lim = base.limits
    p.add_argument(
        "--host",
        default=os.environ.get(HOST_ENV, DEFAULT_HOST),
        help=f"address to listen on (default ${HOST_ENV} or {DEFAULT_HOST}; 0.0.0.0 for all)",
    )
    p.add_argument(
        "--port",
        type=argtypes.port,
        default=None,
        help=f"port to listen on, 0 for any free port (default ${PORT_ENV} or {DEFAULT_PORT})",
    )
    p.add_argument(
        "--workers",
        type=argtypes.positive_int,
        default=base.workers,
        metavar="N",
        help=f"requests computed at the same time (default {base.workers})",
    )
    p.add_argument(
        "--max-queued",
        type=int,
        default=base.max_queued_requests,
        metavar="N",
        help="requests that may wait for a worker before new ones are refused with "
        f"RESOURCE_EXHAUSTED (default {base.max_queued_requests})",
    )
    p.add_argument(
        "--max-message-bytes",
        type=argtypes.positive_int,
        default=base.max_message_bytes,
        metavar="BYTES",
        help=f"largest request or response (default {base.max_message_bytes})",
    )
    argtypes.add_task_size_options(p, lim)
    p.add_argument(
        "--max-directions",
        type=argtypes.positive_int,
        default=lim.max_directions,
        metavar="N",
        help=f"largest options.directions (default {lim.max_directions})",
    )
    p.add_argument(
        "--max-motions",
        type=argtypes.positive_int,
        default=lim.max_motions,
        metavar="N",
        help=f"largest options.maxMotions (default {lim.max_motions})",
    )
    p.add_argument(
        "--max-time-limit",
        type=argtypes.non_negative_float,
        default=lim.max_time_limit_seconds,
        metavar="SECONDS",
        help=f"largest options.timeLimitSeconds (default {lim.max_time_limit_seconds:g})",
    )
    p.add_argument(
        "--max-simulation-runs",
        type=argtypes.positive_int,
        default=base.max_simulation_runs,
        metavar="N",
        help=f"largest SimulateStrategy runs (default {base.max_simulation_runs})",
    )
    sl = base.strategy_limits
    p.add_argument(
        "--request-memory",
        type=argtypes.byte_count,
        default=base.request_memory_bytes,
        metavar="BYTES",
        help="per-request memory budget: address-space limit of the worker process that computes "
        f"a request, e.g. 4G or 512M, 0 for none (default {format_bytes(base.request_memory_bytes)})",
    )
    p.add_argument(
        "--max-concurrent-streams",
        type=argtypes.positive_int,
        default=base.max_concurrent_streams,
        metavar="N",
        help=f"concurrent calls per client connection (default {base.max_concurrent_streams})",
    )
    p.add_argument(
        "--max-request-seconds",
        type=argtypes.non_negative_float,
        default=base.max_request_seconds,
        metavar="SECONDS",
        help="the server's bound on one request, whatever the client's deadline, 0 for none "
        f"(default {base.max_request_seconds:g})",
    )
    p.add_argument(
        "--request-arrival",
        type=argtypes.non_negative_float,
        default=base.request_arrival_seconds,
        metavar="SECONDS",
        help="time a request message may take to arrive once its call has started, 0 for no "
        f"bound (default {base.request_arrival_seconds:g})",
    )
    p.add_argument(
        "--max-strategy-levels",
        type=argtypes.positive_int,
        default=sl.max_levels,
        metavar="N",
        help=f"levels of a strategy sent to VerifyStrategy/SimulateStrategy (default {sl.max_levels})",
    )
    p.add_argument(
        "--max-strategy-regions",
        type=argtypes.positive_int,
        default=sl.max_total_regions,
        metavar="N",
        help=f"policy regions of such a strategy (default {sl.max_total_regions})",
    )
    p.add_argument(
        "--max-strategy-vertices",
        type=argtypes.positive_int,
        default=sl.max_total_vertices,
        metavar="N",
        help=f"vertices of such a strategy (default {sl.max_total_vertices})",
    )
    p.add_argument(
        "--grace",
        type=argtypes.non_negative_float,
        default=base.shutdown_grace_seconds,
        metavar="SECONDS",
        help="on SIGTERM, time running requests get before they are cancelled "
        f"(default {base.shutdown_grace_seconds:g})",
    )
    p.add_argument(
        "--drain",
        type=argtypes.non_negative_float,
        default=base.drain_seconds,
        metavar="SECONDS",
        help="on SIGTERM, time health checks answer NOT_SERVING before the server stops "
        f"accepting requests (default {base.drain_seconds:g})",
    )
    p.add_argument(
        "--max-operations",
        type=argtypes.positive_int,
        default=base.max_operations,
        metavar="N",
        help="long-running operations (StartSynthesis) kept, running or finished; when all run, a new one is "
        f"refused with RESOURCE_EXHAUSTED (default {base.max_operations})",
    )
    p.add_argument(
        "--operation-keep-seconds",
        type=argtypes.positive_float,
        default=base.operation_keep_seconds,
        metavar="SECONDS",
        help=f"how long a finished operation's result stays available (default {base.operation_keep_seconds:g})",
    )
    p.add_argument(
        "--ray",
        default=base.ray,
        metavar="ADDRESS",
        help="a Ray cluster (HOST:PORT or 'auto') whose nodes have finemotion installed: DesignTolerance "
        "runs its probes there (a grid all at once), outside --request-memory (default: none, in the worker)",
    )
    p.add_argument(
        "--log-level",
        default="info",
        choices=["debug", "info", "warning", "error"],
        help="log level of the JSON log on stderr (default info)",
    )


def config_from_args(args: argparse.Namespace) -> ServiceConfig:
    if args.max_queued < 0:
        raise ValueError(f"--max-queued must not be negative, got {args.max_queued}")
    if 0 < args.max_request_seconds < args.max_time_limit:
        raise ValueError(
            f"--max-request-seconds ({args.max_request_seconds:g}) must be 0 (no bound) or at least "
            f"--max-time-limit ({args.max_time_limit:g}): planning would be cut short"
        )
    if args.ray == "local":
        raise ValueError("--ray: a cluster's address (HOST:PORT or 'auto'); start one with `ray start --head`")
    if 0 < args.request_memory < MIN_REQUEST_MEMORY:
        raise ValueError(
            f"--request-memory must be 0 (no budget) or at least {format_bytes(MIN_REQUEST_MEMORY)} "
            f"(a worker process maps about 190 MiB when it starts), got {args.request_memory}"
        )
    limits = replace(
        Limits(),
        max_vertices_per_polygon=args.max_vertices,
        max_total_vertices=args.max_total_vertices,
        max_obstacles=args.max_obstacles,
        max_directions=args.max_directions,
        max_motions=args.max_motions,
        max_time_limit_seconds=args.max_time_limit,
    )
    strategy_limits = replace(
        StrategyLimits(),
        max_levels=args.max_strategy_levels,
        max_total_regions=args.max_strategy_regions,
        max_regions_per_level=min(StrategyLimits().max_regions_per_level, args.max_strategy_regions),
        max_total_vertices=args.max_strategy_vertices,
    )
    return ServiceConfig(
        workers=args.workers,
        max_queued_requests=args.max_queued,
        max_message_bytes=args.max_message_bytes,
        max_simulation_runs=args.max_simulation_runs,
        limits=limits,
        strategy_limits=strategy_limits,
        request_memory_bytes=args.request_memory,
        max_concurrent_streams=args.max_concurrent_streams,
        request_arrival_seconds=args.request_arrival or float("inf"),
        max_request_seconds=args.max_request_seconds or float("inf"),
        shutdown_grace_seconds=args.grace,
        drain_seconds=args.drain,
        max_operations=args.max_operations,
        operation_keep_seconds=args.operation_keep_seconds,
        ray=args.ray,
    )


def run(args: argparse.Namespace) -> int:
    """Serve until SIGTERM/SIGINT; returns the exit code (0 after a clean shutdown).

    Prints ``finemotion service listening on HOST:PORT`` on stdout once the
    server accepts requests (with the real port when 0 was asked for).
    Shutdown is clean when every request was answered and logged and every
    worker process reaped within drain + grace + a few seconds; otherwise
    the exit status is 1.
    """
    requestlog.configure(level=getattr(logging, args.log_level.upper()))
    # SIGUSR1 prints every thread's stack on stderr (a stuck shutdown, say).
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    port = _env_port() if args.port is None else args.port
    stop = threading.Event()
    received = []
    server: Optional[PlannerServer] = None

    def on_signal(signum, frame):
        received.append(signal.Signals(signum).name)
        if stop.is_set() and server is not None:  # a second signal: do not wait any longer
            server.hurry()
        stop.set()

    # Installed before the server starts: a SIGTERM that arrives as soon as it
    # serves (a health check has answered) is a clean shutdown, not the default
    # action's abrupt end.
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        try:
            config = config_from_args(args)
            server, bound = create_server(port, args.host, config)
        except (OSError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2 if isinstance(e, ValueError) else 1
        print(f"finemotion service listening on {address(args.host, bound)}", flush=True)
        # A short wait, not one long one: a signal another thread receives only sets a flag,
        # which this thread reads when it next runs (a long wait slept through a SIGTERM).
        while not stop.wait(SIGNAL_POLL_SECONDS):
            pass
        t0 = time.monotonic()
        requestlog.event("signal", signal=received[0] if received else "?")
        done = server.stop()
        while not done.wait(0.1):
            pass
        report = dict(server.shutdown_report)
        workers_done = server.join_workers(timeout=PlannerServer.KILL_SECONDS)
        clean = bool(report.get("clean")) and workers_done
        report.update(clean=clean, workers_reaped=workers_done, duration_s=round(time.monotonic() - t0, 3))
        if clean:
            requestlog.event("stopped", **report)
        else:
            requestlog.event(
                "stopped",
                logging.WARNING,
                **report,
                message="requests or workers still running after shutdown; exiting with status 1",
            )
        # Exit now: the interpreter's own exit would join every thread pool
        # thread without a time limit (a gRPC thread still sending to a slow
        # client, say), and the shutdown's bound would no longer hold.
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0 if clean else 1)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m finemotion.service", description="The finemotion gRPC planning service."
    )
    add_arguments(parser)
    args = parser.parse_args(argv)
    return run(args)
