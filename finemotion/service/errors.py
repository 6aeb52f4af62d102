"""Request errors and their gRPC status (google.rpc rich error model).

A :class:`RequestError` carries a status code, a message and, for bad input,
the field violations (sent as ``google.rpc.BadRequest``), the exceeded
limits (sent as ``google.rpc.QuotaFailure``) and a machine-readable reason
(``google.rpc.ErrorInfo``, domain ``finemotion.v1``), so that generic gRPC
clients and :class:`finemotion.client.Planner` can name the offending field.

Codes: INVALID_ARGUMENT for anything wrong with the request itself,
including a fixed size limit it breaks (retrying cannot help);
RESOURCE_EXHAUSTED only for "busy, retry later" and for a request that ran
out of its memory budget; UNAVAILABLE while the server shuts down.
"""

from __future__ import annotations

from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import grpc
from google.protobuf import any_pb2
from google.rpc import error_details_pb2, status_pb2
from grpc_status import rpc_status

from finemotion.taskmodel import FieldViolation

#: (limit name, subject, description) of one exceeded limit.
LimitViolation = Tuple[str, str, str]
#: ``google.rpc.ErrorInfo.domain`` of every error this service sends.
ERROR_DOMAIN = "finemotion.v1"


class RequestError(Exception):
    """A request the service refuses; becomes a gRPC status with details."""

    def __init__(
        self,
        code: grpc.StatusCode,
        message: str,
        violations: Sequence[FieldViolation] = (),
        limits: Sequence[LimitViolation] = (),
        reason: str = "",
        metadata: Optional[Dict[str, str]] = None,
    ):
        super().__init__(message)
        self.code = code
        self.message = message
        self.violations: List[FieldViolation] = list(violations)
        self.limits: List[LimitViolation] = list(limits)
        if not reason:
            reason = (
                ("LIMIT_EXCEEDED" if self.limits else "INVALID_REQUEST")
                if code == grpc.StatusCode.INVALID_ARGUMENT
                else ""
            )
        self.reason = reason
        self.metadata: Dict[str, str] = dict(metadata or {})
        if self.limits and "limits" not in self.metadata:
            self.metadata["limits"] = ",".join(dict.fromkeys(name for name, _, _ in self.limits))

    def status(self) -> grpc.Status:
        """The ``grpc.Status`` to abort the RPC with."""
        return rpc_status.to_status(self.status_proto())

    def status_proto(self) -> status_pb2.Status:
        """The ``google.rpc.Status`` (code, message, details), e.g. an operation's error."""
        details = []
        if self.violations:
            bad = error_details_pb2.BadRequest(
                field_violations=[
                    error_details_pb2.BadRequest.FieldViolation(field=v.field, description=v.description)
                    for v in self.violations
                ]
            )
            details.append(_pack(bad))
        if self.limits:
            quota = error_details_pb2.QuotaFailure(
                violations=[
                    error_details_pb2.QuotaFailure.Violation(subject=subject, description=description)
                    for _, subject, description in self.limits
                ]
            )
            details.append(_pack(quota))
        if self.reason:
            details.append(
                _pack(error_details_pb2.ErrorInfo(reason=self.reason, domain=ERROR_DOMAIN, metadata=self.metadata))
            )
        return status_pb2.Status(code=self.code.value[0], message=self.message, details=details)


def _pack(msg) -> any_pb2.Any:
    out = any_pb2.Any()
    out.Pack(msg)
    return out


def prefixed(violations: Iterable[FieldViolation], prefix: str) -> List[FieldViolation]:
    """Violations of a sub-message renamed to their path in the request.

    ``prefix`` is the sub-message's field (``"task"``); a violation on the
    whole sub-message (field ``"task"``) keeps the bare prefix.
    """
    out = []
    for v in violations:
        if v.field in ("", "task"):
            out.append(FieldViolation(prefix, v.description))
        else:
            out.append(FieldViolation(f"{prefix}.{v.field}", v.description))
    return out


def invalid(violations: Sequence[FieldViolation], what: str = "invalid request") -> RequestError:
    """INVALID_ARGUMENT naming every violation in the message as well."""
    head = "; ".join(f"{v.field}: {v.description}" for v in violations[:5])
    more = f" (and {len(violations) - 5} more)" if len(violations) > 5 else ""
    return RequestError(grpc.StatusCode.INVALID_ARGUMENT, f"{what}: {head}{more}", violations)


def over_limit(limits: Sequence[LimitViolation], violations: Sequence[FieldViolation] = ()) -> RequestError:
    """INVALID_ARGUMENT naming each exceeded size limit.

    A fixed limit is a property of the request, not of the server's load:
    retrying cannot help.  Every limit is also a field violation (its
    subject is the field's path), next to the request's other violations.
    """
    head = "; ".join(f"{subject}: {description}" for _, subject, description in limits)
    fields = [FieldViolation(subject, description) for _, subject, description in limits]
    return RequestError(
        grpc.StatusCode.INVALID_ARGUMENT,
        f"request exceeds service limits: {head}",
        fields + list(violations),
        limits,
        "LIMIT_EXCEEDED",
    )


def unavailable_checker(detail: str) -> RequestError:
    return RequestError(
        grpc.StatusCode.UNIMPLEMENTED,
        f"the certificate checker is not available on this server ({detail})",
        reason="CHECKER_UNAVAILABLE",
    )
