"""Conversions between the wire messages, the typed model and the solver's values.

The service speaks protobuf messages; the rest of finemotion speaks the typed
model (:mod:`finemotion.model`), whose dict form is the messages' canonical
proto3 JSON, and the solver also the plain dicts of that JSON and shapely
geometries.  A message becomes a model object through its canonical JSON
(:func:`from_message`) and back (:func:`to_message`); what the core returns
may be a model object or its dict, and both are accepted (``coerce``).
"""

from __future__ import annotations

import hashlib
from typing import Any, Iterable, List, Type, TypeVar

import shapely
from google.protobuf import json_format
from google.protobuf.message import Message

from finemotion import model
from finemotion.v1 import certificate_pb2, strategy_pb2, task_pb2
from finemotion.core.task import task_hash

M = TypeVar("M", bound=model.Message)
P = TypeVar("P", bound=Message)


def to_dict(msg: Message) -> dict:
    """The canonical proto3 JSON form of a message, as a dict.

    Fields with default values are omitted, as in a file written by
    ``json_format.MessageToJson``; every consumer in ``finemotion.core`` and
    ``finemotion.executor`` reads absent fields as their defaults.
    """
    return json_format.MessageToDict(msg)


def from_message(msg: Message, cls: Type[M]) -> M:
    """The model object of ``msg`` (``cls`` mirrors its message type).

    A message always converts: the model mirrors the messages field for field.
    """
    return cls.from_dict(json_format.MessageToDict(msg))


def to_message(value: Any, cls: Type[M], message_class: Type[P]) -> P:
    """The ``message_class`` message of ``value``, a ``cls`` model object or its dict.

    A dict is read strictly (:meth:`finemotion.model.Message.coerce`): a
    field the message does not have raises :class:`finemotion.model.ModelError`.
    """
    return json_format.ParseDict(cls.coerce(value).to_dict(), message_class())


def strategy_message(strategy: Any) -> strategy_pb2.Strategy:
    """A ``Strategy`` message from a :class:`finemotion.model.Strategy` or its JSON dict."""
    return to_message(strategy, model.Strategy, strategy_pb2.Strategy)


def certificate_message(certificate: Any) -> certificate_pb2.Certificate:
    """A ``Certificate`` message from the checker's :class:`finemotion.model.Certificate` or its JSON dict."""
    return to_message(certificate, model.Certificate, certificate_pb2.Certificate)


def strategy_model(msg: strategy_pb2.Strategy) -> model.Strategy:
    """The typed strategy of a ``Strategy`` message."""
    return from_message(msg, model.Strategy)


def _ring(coords) -> task_pb2.Polygon:
    pts = list(coords)[:-1]  # shapely repeats the first vertex at the end
    return task_pb2.Polygon(points=[task_pb2.Vec2(x=float(x), y=float(y)) for x, y in pts])


def areas(geom) -> List[strategy_pb2.Area]:
    """The 2-D part of a shapely geometry as ``Area`` messages.

    Exteriors are counter-clockwise and holes clockwise; pieces of zero
    area, lines and points are left out.
    """
    if geom is None or geom.is_empty:
        return []
    geom = shapely.orient_polygons(geom, exterior_cw=False)
    if geom.geom_type == "Polygon":
        polys: Iterable = [geom]
    else:
        polys = [g for g in getattr(geom, "geoms", []) if g.geom_type == "Polygon"]
    return [
        strategy_pb2.Area(exterior=_ring(p.exterior.coords), holes=[_ring(r.coords) for r in p.interiors])
        for p in polys
        if p.area > 0
    ]


def vec(p) -> task_pb2.Vec2:
    return task_pb2.Vec2(x=float(p[0]), y=float(p[1]))


def request_task_hash(msg: task_pb2.Task, task=None) -> str:
    """The hash logged for a request's task.

    For a valid task it is :func:`finemotion.core.task.task_hash` (the value a
    strategy carries in ``task_hash``); for one that could not be converted,
    the SHA-256 of its deterministic serialization, prefixed ``raw:``.
    """
    if task is not None:
        return task_hash(task)
    return "raw:" + hashlib.sha256(msg.SerializeToString(deterministic=True)).hexdigest()


def bytes_hash(data: bytes) -> str:
    """The hash logged for a request that could not be decoded."""
    return "raw:" + hashlib.sha256(data).hexdigest()


def synthesis_status(name: str) -> int:
    """``SynthesisStatus`` number of a :class:`finemotion.model.PlanStatus` name (``EXACT_SOLUTION``)."""
    return model.PlanStatus[name].number


def status_name(value: int) -> str:
    """Inverse of :func:`synthesis_status`: ``EXACT_SOLUTION`` etc."""
    return model.PlanStatus.parse(value, "status").name
