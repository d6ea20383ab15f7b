"""Unary calls of the environments' hot paths (``Step``, ``StepBatch``) issued on grpcio's core
channel, under its public multicallable.

grpcio's ``UnaryUnaryMultiCallable.__call__`` wraps every call in Python bookkeeping: an RPC
state object, metadata and compression plumbing, an event handler and an observability hook.
On the 2-core bench machine that is about 35 µs of the ~165 µs of client CPU that one ``Step``
costs. The core channel under it (``grpc._cython.cygrpc``) takes the same six batch operations
in one ``segregated_call``; :class:`CoreUnary` issues them itself and reads the reply and the
status straight from the completed batch.

That is grpcio's private API, so:

- it is used only when the channel exposes it (grpcio ≥ 1.86, the package's minimum): a
  ``TypeError`` or ``AttributeError`` raised while the call is being set up, before anything
  is sent, switches that callable to the public path for good;
- ``EXPLORER_CLIENT_CORE_CALLS=0`` in the environment turns it off;
- the tests run the environments both ways and compare them (``tests/test_core_calls.py``).

A failed call raises :class:`CoreRpcError`, a ``grpc.RpcError`` with the ``code()``,
``details()`` and ``trailing_metadata()`` of grpcio's own error, so callers treat both paths
alike.
"""

from __future__ import annotations

import os
import time
from typing import Any, Callable, Sequence

import grpc

try:  # grpcio's private modules: absent or different in other versions
    from grpc import _common
    from grpc._cython import cygrpc

    _HAVE_CORE = True
except ImportError:  # pragma: no cover - depends on the installed grpcio
    _HAVE_CORE = False

__all__ = ["CoreUnary", "CoreRpcError", "core_calls_enabled", "CORE_CALLS_ENV"]

CORE_CALLS_ENV = "EXPLORER_CLIENT_CORE_CALLS"
"""Set to ``0`` to send every call through grpcio's public API."""

Metadata = Sequence[tuple[str, str]]


def core_calls_enabled() -> bool:
    """Whether new :class:`CoreUnary` callables try the core channel (see the module)."""
    return _HAVE_CORE and os.environ.get(CORE_CALLS_ENV, "1") != "0"


class CoreRpcError(grpc.RpcError):
    """A failed call of the core path, shaped like grpcio's own ``RpcError``."""

    def __init__(self, code: grpc.StatusCode, details: str | None, trailing_metadata: Metadata | None) -> None:
        super().__init__(f"{code.name}: {details}")
        self._code = code
        self._details = details
        self._trailing = tuple(trailing_metadata or ())

    def code(self) -> grpc.StatusCode:
        return self._code

    def details(self) -> str | None:
        return self._details

    def trailing_metadata(self) -> Metadata:
        return self._trailing


class CoreUnary:
    """``(request: bytes, timeout=, metadata=) -> bytes`` for one unary method of ``channel``,
    on the core channel when possible (see the module), else on ``channel.unary_unary``."""

    def __init__(self, channel: grpc.Channel, path: str) -> None:
        self._public: Callable[..., bytes] = channel.unary_unary(
            path, request_serializer=None, response_deserializer=None
        )
        self._method = path.encode()
        core = getattr(channel, "_channel", None) if core_calls_enabled() else None
        self._core: Any = core if core is not None and hasattr(core, "segregated_call") else None

    @property
    def on_core(self) -> bool:
        """Whether calls go to the core channel (False after a fallback)."""
        return self._core is not None

    def __call__(self, request: bytes, timeout: float | None = None, metadata: Metadata | None = None) -> bytes:
        if self._core is not None:
            try:
                call = self._start(request, timeout, metadata)
            except (TypeError, AttributeError):
                self._core = None  # grpcio's internals differ from 1.86's: nothing was sent
            else:
                return self._finish(call)
        return self._public(request, timeout=timeout, metadata=metadata)

    def _start(self, request: bytes, timeout: float | None, metadata: Metadata | None) -> Any:
        md = tuple(metadata) if metadata else None
        operations = (
            cygrpc.SendInitialMetadataOperation(md, 0),
            cygrpc.SendMessageOperation(request, 0),
            cygrpc.SendCloseFromClientOperation(0),
            cygrpc.ReceiveInitialMetadataOperation(0),
            cygrpc.ReceiveMessageOperation(0),
            cygrpc.ReceiveStatusOnClientOperation(0),
        )
        deadline = None if timeout is None else time.time() + timeout
        return self._core.segregated_call(
            cygrpc.PropagationConstants.GRPC_PROPAGATE_DEFAULTS,
            self._method,
            None,
            deadline,
            md,
            None,
            ((operations, None),),
            None,
            None,
        )

    @staticmethod
    def _finish(call: Any) -> bytes:
        event = call.next_event()
        message: bytes | None = None
        status = None
        for operation in event.batch_operations:
            kind = operation.type()
            if kind == cygrpc.OperationType.receive_message:
                message = operation.message()
            elif kind == cygrpc.OperationType.receive_status_on_client:
                status = operation
        if status is None:
            raise CoreRpcError(grpc.StatusCode.UNKNOWN, "the call completed without a status", None)
        code = _common.CYGRPC_STATUS_CODE_TO_STATUS_CODE.get(status.code(), grpc.StatusCode.UNKNOWN)
        if code is not grpc.StatusCode.OK:
            raise CoreRpcError(code, status.details(), status.trailing_metadata())
        if message is None:
            raise CoreRpcError(grpc.StatusCode.INTERNAL, "the server answered OK without a message", None)
        return message
