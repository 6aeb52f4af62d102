"""Building and running the gRPC server.

``create_server(port=0)`` gives a started server on a free loopback port
(tests, embedding); ``python -m service`` and ``finemotion serve`` run one
until SIGTERM or SIGINT, then shut down gracefully: health turns
NOT_SERVING, running requests get ``--grace`` seconds, then they are
cancelled (which interrupts the solver) and the process exits 0.
"""

from __future__ import annotations

import argparse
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

from finemotion.v1 import planner_pb2_grpc
from solver.taskmodel import Limits

from . import requestlog
from .limits import ServiceConfig
from .planner import SERVICE_NAME, PlannerServicer
from .pool import WorkerPool

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 50051
#: Environment variables that give the defaults of --host and --port (the
#: container sets them; the health probe reads the same ones).
HOST_ENV = "FINEMOTION_HOST"
PORT_ENV = "FINEMOTION_PORT"


def address(host: str, port: int) -> str:
    """``host:port``, with an IPv6 host in brackets."""
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"{host}:{port}"


class PlannerServer:
    """A gRPC server with the planner, health checking and reflection.

    Attributes
    ----------
    port : int
        The bound port (useful when 0 was asked for).
    health : grpc_health.v1.health.HealthServicer
        SERVING for ``""`` and ``finemotion.v1.PlannerService`` once started,
        NOT_SERVING from the start of shutdown on.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = 0, config: Optional[ServiceConfig] = None):
        self.config = config or ServiceConfig()
        self.host = host
        self.pool = WorkerPool(self.config.workers, self.config.max_queued_requests)
        concurrent = self.config.maximum_concurrent_rpcs
        options = [
            ("grpc.max_receive_message_length", self.config.max_message_bytes),
            ("grpc.max_send_message_length", self.config.max_message_bytes),
            # Never share a port with another process silently.
            ("grpc.so_reuseport", 0),
        ]
        self._server = grpc.server(
            futures.ThreadPoolExecutor(max_workers=concurrent, thread_name_prefix="finemotion-rpc"),
            options=options, maximum_concurrent_rpcs=concurrent)
        self.servicer = PlannerServicer(self.config, self.pool)
        planner_pb2_grpc.add_PlannerServiceServicer_to_server(self.servicer, self._server)
        self.health = health.HealthServicer()
        health_pb2_grpc.add_HealthServicer_to_server(self.health, self._server)
        for name in ("", SERVICE_NAME):
            self.health.set(name, health_pb2.HealthCheckResponse.NOT_SERVING)
        reflection.enable_server_reflection(
            (SERVICE_NAME, health.SERVICE_NAME, reflection.SERVICE_NAME), self._server)
        try:
            self.port = self._server.add_insecure_port(address(host, port))
        except RuntimeError as e:
            raise OSError(f"cannot listen on {address(host, port)}: {e}") from None
        if not self.port:
            raise OSError(f"cannot listen on {address(host, port)}")
        self._stopping = threading.Lock()
        self._stopped: Optional[threading.Event] = None

    @property
    def target(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else ("::1" if self.host == "::" else self.host)
        return address(host, self.port)

    def start(self) -> "PlannerServer":
        self._server.start()
        for name in ("", SERVICE_NAME):
            self.health.set(name, health_pb2.HealthCheckResponse.SERVING)
        requestlog.event("serving", host=self.host, port=self.port, workers=self.config.workers,
                         max_queued_requests=self.config.max_queued_requests,
                         maximum_concurrent_rpcs=self.config.maximum_concurrent_rpcs)
        return self

    def stop(self, grace: Optional[float] = None, drain: Optional[float] = None) -> threading.Event:
        """Shut down: NOT_SERVING, ``drain`` s, then stop with ``grace`` s.

        Returns an event set once the gRPC server has terminated (running
        requests finished or cancelled).  Safe to call more than once.
        """
        with self._stopping:
            if self._stopped is not None:
                return self._stopped
            grace = self.config.shutdown_grace_seconds if grace is None else grace
            drain = self.config.drain_seconds if drain is None else drain
            self.health.enter_graceful_shutdown()
            running, waiting = self.pool.load()
            requestlog.event("shutdown", grace_s=grace, drain_s=drain, running=running, waiting=waiting)
            if drain > 0:
                time.sleep(drain)
            self._stopped = self._server.stop(grace)
            if grace:
                # gRPC waits for idle client connections until the grace
                # period ends; stop at once when no request is running.
                threading.Thread(target=self._stop_when_idle, args=(grace,), daemon=True,
                                 name="finemotion-shutdown").start()
            return self._stopped

    def _stop_when_idle(self, grace: float) -> None:
        end = time.monotonic() + grace
        while time.monotonic() < end and not self._stopped.is_set():
            if self.servicer.active == 0:
                self._server.stop(0)
                return
            time.sleep(0.02)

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


def create_server(port: int = 0, host: str = DEFAULT_HOST, config: Optional[ServiceConfig] = None,
                  start: bool = True) -> Tuple[PlannerServer, int]:
    """Build (and by default start) a server; returns ``(server, bound port)``.

    ``port=0`` binds a free port.  Stop it with ``server.stop(grace)``.
    """
    server = PlannerServer(host, port, config)
    if start:
        server.start()
    return server, server.port


# ---------------------------------------------------------------------------
# Command line (python -m service, finemotion serve)

def _env_port() -> int:
    text = os.environ.get(PORT_ENV)
    if not text:
        return DEFAULT_PORT
    try:
        return int(text)
    except ValueError:
        raise SystemExit(f"error: {PORT_ENV}={text!r} is not a port number") from None


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be between 0 and 65535, got {value}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The server's command-line options (shared by ``finemotion serve``)."""
    base = ServiceConfig()
    lim = base.limits
    p.add_argument("--host", default=os.environ.get(HOST_ENV, DEFAULT_HOST),
                   help=f"address to listen on (default ${HOST_ENV} or {DEFAULT_HOST}; 0.0.0.0 for all)")
    p.add_argument("--port", type=_port, default=None,
                   help=f"port to listen on, 0 for any free port (default ${PORT_ENV} or {DEFAULT_PORT})")
    p.add_argument("--workers", type=_positive_int, default=base.workers, metavar="N",
                   help=f"requests computed at the same time (default {base.workers})")
    p.add_argument("--max-queued", type=int, default=base.max_queued_requests, metavar="N",
                   help="requests that may wait for a worker before new ones are refused with "
                        f"RESOURCE_EXHAUSTED (default {base.max_queued_requests})")
    p.add_argument("--max-message-bytes", type=_positive_int, default=base.max_message_bytes, metavar="BYTES",
                   help=f"largest request or response (default {base.max_message_bytes})")
    p.add_argument("--max-vertices", type=_positive_int, default=lim.max_vertices_per_polygon, metavar="N",
                   help=f"vertices per polygon (default {lim.max_vertices_per_polygon})")
    p.add_argument("--max-total-vertices", type=_positive_int, default=lim.max_total_vertices, metavar="N",
                   help=f"vertices per task (default {lim.max_total_vertices})")
    p.add_argument("--max-directions", type=_positive_int, default=lim.max_directions, metavar="N",
                   help=f"largest options.directions (default {lim.max_directions})")
    p.add_argument("--max-motions", type=_positive_int, default=lim.max_motions, metavar="N",
                   help=f"largest options.maxMotions (default {lim.max_motions})")
    p.add_argument("--max-time-limit", type=_non_negative_float, default=lim.max_time_limit_seconds,
                   metavar="SECONDS",
                   help=f"largest options.timeLimitSeconds (default {lim.max_time_limit_seconds:g})")
    p.add_argument("--max-simulation-runs", type=_positive_int, default=base.max_simulation_runs, metavar="N",
                   help=f"largest SimulateStrategy runs (default {base.max_simulation_runs})")
    p.add_argument("--grace", type=_non_negative_float, default=base.shutdown_grace_seconds, metavar="SECONDS",
                   help="on SIGTERM, time running requests get before they are cancelled "
                        f"(default {base.shutdown_grace_seconds:g})")
    p.add_argument("--drain", type=_non_negative_float, default=base.drain_seconds, metavar="SECONDS",
                   help="on SIGTERM, time health checks answer NOT_SERVING before the server stops "
                        f"accepting requests (default {base.drain_seconds:g})")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"],
                   help="log level of the JSON log on stderr (default info)")


def config_from_args(args: argparse.Namespace) -> ServiceConfig:
    if args.max_queued < 0:
        raise ValueError(f"--max-queued must not be negative, got {args.max_queued}")
    limits = replace(Limits(), max_vertices_per_polygon=args.max_vertices,
                     max_total_vertices=args.max_total_vertices, max_directions=args.max_directions,
                     max_motions=args.max_motions, max_time_limit_seconds=args.max_time_limit)
    return ServiceConfig(workers=args.workers, max_queued_requests=args.max_queued,
                         max_message_bytes=args.max_message_bytes, max_simulation_runs=args.max_simulation_runs,
                         limits=limits, shutdown_grace_seconds=args.grace, drain_seconds=args.drain)


def run(args: argparse.Namespace) -> int:
    """Serve until SIGTERM/SIGINT; returns the exit code (0 after a clean shutdown).

    Prints ``finemotion service listening on HOST:PORT`` on stdout once the
    server accepts requests (with the real port when 0 was asked for).
    """
    requestlog.configure(level=getattr(logging, args.log_level.upper()))
    port = _env_port() if args.port is None else args.port
    try:
        config = config_from_args(args)
        server, bound = create_server(port, args.host, config)
    except (OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2 if isinstance(e, ValueError) else 1
    stop = threading.Event()
    received = []

    def on_signal(signum, frame):
        received.append(signal.Signals(signum).name)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        print(f"finemotion service listening on {address(args.host, bound)}", flush=True)
        while not stop.wait(3600):
            pass
        requestlog.event("signal", signal=received[0] if received else "?")
        server.stop().wait()
        if not server.join_workers(timeout=max(5.0, config.shutdown_grace_seconds)):
            requestlog.event("stopped", logging.WARNING, clean=False,
                             message="workers still busy after shutdown; exiting anyway")
            logging.shutdown()
            os._exit(0)
        requestlog.event("stopped", clean=True)
        return 0
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m service", description="The finemotion gRPC planning service.")
    add_arguments(parser)
    args = parser.parse_args(argv)
    return run(args)
