"""Clients of finemotion: the gRPC client library, the CLI and the executor.

``from clients import Planner`` gives the client of a running service
(:mod:`clients.planner`); it is imported lazily so that the robot-side
executor (:mod:`clients.executor`) needs neither gRPC nor Z3.
"""

__all__ = ["Planner", "PlannerError"]


def __getattr__(name):
    if name in __all__:
        from . import planner
        return getattr(planner, name)
    raise AttributeError(f"module 'clients' has no attribute {name!r}")
