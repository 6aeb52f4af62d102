"""The gRPC planning service, a thin layer over finemotion/core/ (docs/DESIGN.md §5).

``python -m finemotion.service [--host HOST] [--port PORT]`` (or ``finemotion serve``)
runs it; :func:`finemotion.service.server.create_server` builds one in-process,
configured by :class:`finemotion.service.limits.ServiceConfig`.  This package
module imports nothing, so that ``python -m finemotion.service.health`` (the
container's health probe) loads neither the server nor the solver.
"""
