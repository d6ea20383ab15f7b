"""Python exceptions for the server's gRPC status codes.

Every failed RPC becomes an :class:`ExplorerError` subclass chosen by its status code, carrying
the server's own message (``str(err)`` and ``err.message``), the code, and the method that
failed. Callers catch what they can handle — an unknown episode, a bad argument, a stepped
episode that already ended — instead of inspecting ``grpc.RpcError``.
"""

from __future__ import annotations

from typing import Any, Iterator, Sequence

import grpc

__all__ = [
    "ExplorerError",
    "EpisodeNotFound",
    "InvalidArgument",
    "FailedPrecondition",
    "ResourceExhausted",
    "Unauthenticated",
    "PermissionDenied",
    "DeadlineExceeded",
    "Unavailable",
    "Unimplemented",
    "ServerError",
    "EnvClosed",
    "from_rpc_error",
    "error_reply",
]


class ExplorerError(Exception):
    """A call to the Explorer server failed.

    Attributes:
        message: the server's message (``grpc`` status details), verbatim.
        code: the gRPC status code.
        method: the RPC that failed, e.g. ``"Step"``; empty when unknown.
        field_violations: the server's ``google.rpc.BadRequest`` field violations (unary
            calls) or the stream ``Error``'s ``field_violations``, as ``(field, description)``
            pairs, e.g. ``[("overrides.located_after", "must be ≥ 1")]``; empty when the
            error names no field.
    """

    code: grpc.StatusCode = grpc.StatusCode.UNKNOWN

    def __init__(
        self,
        message: str,
        *,
        code: grpc.StatusCode | None = None,
        method: str = "",
        field_violations: Sequence[tuple[str, str]] = (),
    ) -> None:
        super().__init__(message)
        self.message = message
        if code is not None:
            self.code = code
        self.method = method
        self.field_violations: list[tuple[str, str]] = [(str(f), str(d)) for f, d in field_violations]

    def __reduce__(self) -> Any:
        return (_rebuild, (type(self), self.message, self.code, self.method, self.field_violations))

    def __str__(self) -> str:
        where = f"{self.method}: " if self.method else ""
        return f"{where}{self.message} [{self.code.name}]"


class EpisodeNotFound(ExplorerError):
    """NOT_FOUND: the episode id is unknown to the server (never created, or closed)."""

    code = grpc.StatusCode.NOT_FOUND


class InvalidArgument(ExplorerError, ValueError):
    """INVALID_ARGUMENT: a request field is out of range (a NaN action, a bad level, ...)."""

    code = grpc.StatusCode.INVALID_ARGUMENT


class FailedPrecondition(ExplorerError):
    """FAILED_PRECONDITION: the episode is not in a state that allows the call (stepping an
    episode that has ended, before it is reset)."""

    code = grpc.StatusCode.FAILED_PRECONDITION


class ResourceExhausted(ExplorerError):
    """RESOURCE_EXHAUSTED: a server limit was reached (too many episodes, batch too large)."""

    code = grpc.StatusCode.RESOURCE_EXHAUSTED


class Unauthenticated(ExplorerError):
    """UNAUTHENTICATED: the server wants a token and none, or a wrong one, was sent."""

    code = grpc.StatusCode.UNAUTHENTICATED


class PermissionDenied(ExplorerError):
    """PERMISSION_DENIED: the token is valid but may not do this."""

    code = grpc.StatusCode.PERMISSION_DENIED


class DeadlineExceeded(ExplorerError, TimeoutError):
    """DEADLINE_EXCEEDED: the call's deadline passed before the server answered."""

    code = grpc.StatusCode.DEADLINE_EXCEEDED


class Unavailable(ExplorerError, ConnectionError):
    """UNAVAILABLE: the server cannot be reached (not started, stopped, wrong address)."""

    code = grpc.StatusCode.UNAVAILABLE


class Unimplemented(ExplorerError, NotImplementedError):
    """UNIMPLEMENTED: the server does not offer this RPC (an older server)."""

    code = grpc.StatusCode.UNIMPLEMENTED


class ServerError(ExplorerError):
    """Any other status (INTERNAL, UNKNOWN, ...): a fault on the server's side."""


class EnvClosed(ExplorerError, RuntimeError):
    """The environment was closed: ``reset``, ``step`` and ``render`` after ``close()`` raise
    this (raised by the client, no RPC is made)."""

    code = grpc.StatusCode.CANCELLED


def _rebuild(cls: type[ExplorerError], message: str, code: grpc.StatusCode, method: str, violations: Any) -> ExplorerError:
    return cls(message, code=code, method=method, field_violations=violations)


_BAD_REQUEST_URL = "type.googleapis.com/google.rpc.BadRequest"


def _fields(buf: bytes) -> Iterator[tuple[int, int, Any]]:
    """(field number, wire type, value) of a serialized protobuf message: varints as ints,
    length-delimited fields as bytes (enough for google.rpc.Status, Any and BadRequest)."""
    pos, n = 0, len(buf)

    def varint() -> int:
        nonlocal pos
        shift = result = 0
        while True:
            b = buf[pos]
            pos += 1
            result |= (b & 0x7F) << shift
            if not b & 0x80:
                return result
            shift += 7

    while pos < n:
        key = varint()
        number, wire = key >> 3, key & 7
        if wire == 0:
            yield number, wire, varint()
        elif wire == 2:
            size = varint()
            yield number, wire, buf[pos : pos + size]
            pos += size
        elif wire == 1:
            pos += 8
        elif wire == 5:
            pos += 4
        else:
            raise ValueError(f"unsupported wire type {wire}")


def parse_status_details(details: bytes) -> list[tuple[str, str]]:
    """The field violations of a serialized ``google.rpc.Status`` (the ``grpc-status-details-bin``
    trailer): its ``google.rpc.BadRequest`` details' ``(field, description)`` pairs."""
    out: list[tuple[str, str]] = []
    try:
        for number, wire, value in _fields(details):
            if number != 3 or wire != 2:  # Status.details: repeated Any
                continue
            any_fields = {k: v for k, w, v in _fields(value) if w == 2}
            if any_fields.get(1, b"").decode() != _BAD_REQUEST_URL:
                continue
            for k, w, violation in _fields(any_fields.get(2, b"")):
                if k == 1 and w == 2:  # BadRequest.field_violations
                    fv = {k2: v2 for k2, w2, v2 in _fields(violation) if w2 == 2}
                    out.append((fv.get(1, b"").decode(), fv.get(2, b"").decode()))
    except (IndexError, ValueError, UnicodeDecodeError):
        return out  # malformed details: keep what was read; the message still says it all
    return out


def _trailing_violations(err: Any) -> list[tuple[str, str]]:
    trailing = getattr(err, "trailing_metadata", None)
    if not callable(trailing):
        return []
    try:
        metadata = trailing() or ()
    except Exception:
        return []
    for key, value in metadata:
        if key == "grpc-status-details-bin" and isinstance(value, bytes):
            return parse_status_details(value)
    return []


_BY_CODE: dict[grpc.StatusCode, type[ExplorerError]] = {
    cls.code: cls
    for cls in (
        EpisodeNotFound,
        InvalidArgument,
        FailedPrecondition,
        ResourceExhausted,
        Unauthenticated,
        PermissionDenied,
        DeadlineExceeded,
        Unavailable,
        Unimplemented,
    )
}


_CODE_BY_NUMBER: dict[int, grpc.StatusCode] = {code.value[0]: code for code in grpc.StatusCode}


def status_code(number: int) -> grpc.StatusCode:
    """The ``grpc.StatusCode`` of a status number (google.rpc.Code; grpcio's core uses the
    same numbers), UNKNOWN for one it does not know."""
    return _CODE_BY_NUMBER.get(number, grpc.StatusCode.UNKNOWN)


def from_rpc_error(err: grpc.RpcError, method: str = "") -> ExplorerError:
    """The :class:`ExplorerError` for a failed call, keeping the server's message."""
    code_fn = getattr(err, "code", None)
    details_fn = getattr(err, "details", None)
    code = code_fn() if callable(code_fn) else grpc.StatusCode.UNKNOWN
    details = details_fn() if callable(details_fn) else None
    message = details if details else str(err)
    cls = _BY_CODE.get(code, ServerError)
    return cls(message, code=code, method=method, field_violations=_trailing_violations(err))


def error_reply(error: Any, method: str = "") -> ExplorerError:
    """The :class:`ExplorerError` for an error reply inside a stream (the protocol's
    ``Error`` message: a status code and the server's message)."""
    code = status_code(error.code)
    violations = [(v.field, v.description) for v in getattr(error, "field_violations", ())]
    return _BY_CODE.get(code, ServerError)(error.message, code=code, method=method, field_violations=violations)
