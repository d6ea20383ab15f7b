"""Python exceptions for the server's gRPC status codes.

Every failed RPC becomes an :class:`ExplorerError` subclass chosen by its status code, carrying
the server's own message (``str(err)`` and ``err.message``), the code, and the method that
failed. Callers catch what they can handle — an unknown episode, a bad argument, a stepped
episode that already ended — instead of inspecting ``grpc.RpcError``.
"""

from __future__ import annotations

from typing import Any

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
    "from_rpc_error",
    "error_reply",
]


class ExplorerError(Exception):
    """A call to the Explorer server failed.

    Attributes:
        message: the server's message (``grpc`` status details), verbatim.
        code: the gRPC status code.
        method: the RPC that failed, e.g. ``"Step"``; empty when unknown.
    """

    code: grpc.StatusCode = grpc.StatusCode.UNKNOWN

    def __init__(self, message: str, *, code: grpc.StatusCode | None = None, method: str = "") -> None:
        super().__init__(message)
        self.message = message
        if code is not None:
            self.code = code
        self.method = method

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
    return cls(message, code=code, method=method)


def error_reply(error: Any, method: str = "") -> ExplorerError:
    """The :class:`ExplorerError` for an error reply inside a stream (the protocol's
    ``Error`` message: a status code and the server's message)."""
    code = status_code(error.code)
    return _BY_CODE.get(code, ServerError)(error.message, code=code, method=method)
