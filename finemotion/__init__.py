"""finemotion: certified fine-motion strategies (pre-image backchaining).

The package is laid out by layer (docs/DESIGN.md §5):

* :mod:`finemotion.core` — the pure planner, checker and simulator: no I/O,
  no gRPC, no protobuf;
* :mod:`finemotion.taskmodel`, :mod:`finemotion.taskio` — task validation and
  conversion at the API boundary (proto messages, task files);
* :mod:`finemotion.executor` — the robot-side executor, standard library only;
* :mod:`finemotion.client` — the gRPC client library (``Planner``);
* :mod:`finemotion.service` — the gRPC server;
* :mod:`finemotion.cli` — the command line, the demo and the pictures;
* :mod:`finemotion.v1` — the generated protobuf modules of the API.

``from finemotion import Planner`` is imported lazily, so that importing the
executor needs neither gRPC nor Z3.
"""

__all__ = ["Planner", "PlannerError"]


def __getattr__(name):
    if name in __all__:
        from . import client

        return getattr(client, name)
    raise AttributeError(f"module 'finemotion' has no attribute {name!r}")
