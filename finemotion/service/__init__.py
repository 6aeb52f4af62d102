"""The gRPC planning service, a thin layer over finemotion/core/ (DESIGN §5).

``python -m finemotion.service [--host HOST] [--port PORT]`` (or ``finemotion serve``)
runs it; :func:`create_server` builds one in-process.  The names below are
imported lazily, so that ``python -m finemotion.service.health`` (the container's
health probe) loads neither the solver nor its dependencies.
"""

__all__ = ["PlannerServer", "ServiceConfig", "create_server"]


def __getattr__(name):
    if name == "ServiceConfig":
        from .limits import ServiceConfig
        return ServiceConfig
    if name in ("PlannerServer", "create_server"):
        from . import server
        return getattr(server, name)
    raise AttributeError(f"module 'finemotion.service' has no attribute {name!r}")
