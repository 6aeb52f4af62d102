"""Conversions between the wire messages and the solver's plain values.

The solver speaks the canonical proto3 JSON form of Strategy and Certificate
(Python dicts) and shapely geometries; the service speaks messages.
"""

from __future__ import annotations

import hashlib
from typing import Iterable, List

import shapely
from google.protobuf import json_format
from google.protobuf.message import Message

from finemotion.v1 import certificate_pb2, planner_pb2, strategy_pb2, task_pb2
from finemotion.core.task import task_hash


def to_dict(msg: Message) -> dict:
    """The canonical proto3 JSON form of a message, as a dict.

    Fields with default values are omitted, as in a file written by
    ``json_format.MessageToJson``; every consumer in ``finemotion.core`` and
    ``finemotion.executor`` reads absent fields as their defaults.
    """
    return json_format.MessageToDict(msg)


def strategy_message(strategy: dict) -> strategy_pb2.Strategy:
    """A ``Strategy`` message from its JSON dict (unknown fields are errors)."""
    return json_format.ParseDict(strategy, strategy_pb2.Strategy())


def certificate_message(certificate: dict) -> certificate_pb2.Certificate:
    """A ``Certificate`` message from the checker's JSON dict."""
    return json_format.ParseDict(certificate, certificate_pb2.Certificate())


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
    return [strategy_pb2.Area(exterior=_ring(p.exterior.coords), holes=[_ring(r.coords) for r in p.interiors])
            for p in polys if p.area > 0]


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
    """``SynthesisStatus`` value of a :class:`finemotion.core.synthesis.Status` name."""
    return planner_pb2.SynthesisStatus.Value("SYNTHESIS_STATUS_" + name)


def status_name(value: int) -> str:
    """Inverse of :func:`synthesis_status`: ``EXACT_SOLUTION`` etc."""
    return planner_pb2.SynthesisStatus.Name(value).removeprefix("SYNTHESIS_STATUS_")
