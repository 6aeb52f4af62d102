"""Health probe: ``python -m finemotion.service.health [--target HOST:PORT]``.

Asks the server's ``grpc.health.v1.Health/Check`` and exits 0 if the answer
is SERVING, 1 otherwise (NOT_SERVING, unreachable, timeout).  The container's
HEALTHCHECK runs it; by default it reads the same ``FINEMOTION_PORT`` as the
server and asks 127.0.0.1.  It imports only grpc, so it is cheap to run.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Optional, Sequence

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

PORT_ENV = "FINEMOTION_PORT"
DEFAULT_PORT = 50051


def check(target: str, service: str = "", timeout: float = 3.0) -> str:
    """The serving status name (``SERVING``, ``NOT_SERVING``, ...) of ``target``.

    Raises ``grpc.RpcError`` when the server cannot be asked.
    """
    with grpc.insecure_channel(target) as channel:
        stub = health_pb2_grpc.HealthStub(channel)
        reply = stub.Check(health_pb2.HealthCheckRequest(service=service), timeout=timeout)
    return health_pb2.HealthCheckResponse.ServingStatus.Name(reply.status)


def main(argv: Optional[Sequence[str]] = None) -> int:
    port = os.environ.get(PORT_ENV) or str(DEFAULT_PORT)
    p = argparse.ArgumentParser(prog="python -m finemotion.service.health", description=__doc__.splitlines()[0])
    p.add_argument(
        "--target",
        default=f"127.0.0.1:{port}",
        help=f"server address (default 127.0.0.1:${PORT_ENV}, i.e. 127.0.0.1:{port})",
    )
    p.add_argument("--service", default="", help="service name to ask about (default: the whole server)")
    p.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the answer (default 3)")
    args = p.parse_args(argv)
    try:
        status = check(args.target, args.service, args.timeout)
    except grpc.RpcError as e:
        print(f"unhealthy: {args.target}: {e.code().name}: {e.details()}", file=sys.stderr)
        return 1
    print(f"{args.target}: {status}")
    return 0 if status == "SERVING" else 1


if __name__ == "__main__":
    sys.exit(main())
