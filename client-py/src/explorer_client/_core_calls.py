"""The environments' hot paths (``Step``, ``StepBatch``) on grpcio's core channel, under its
public multicallables.

grpcio's ``UnaryUnaryMultiCallable.__call__`` wraps every call in Python bookkeeping: an RPC
state object, metadata and compression plumbing, an event handler and an observability hook.
On the 2-core bench machine that is about 35 µs of the ~165 µs of client CPU that one unary
``Step`` costs, and the call's own set-up (headers, trailers, a new HTTP/2 stream) is most of
the rest. So:

- :class:`LockstepStream`, what the environments use: one ``StreamSteps`` call per
  environment, one request at a time, each request and reply the unary method's own bytes
  wrapped in the stream's message. About 75 µs of client CPU per ``Step``.
- :class:`CoreUnary`: the six batch operations of one unary call issued in one
  ``segregated_call``, reading the reply and the status straight from the completed batch.
  It is the stream's fallback, and :class:`CoreStub` puts it under every unary method of
  :class:`~explorer_client.ExplorerClient`.

Both are grpcio's private API, so:

- they are used only when the channel exposes it (grpcio ≥ 1.86, the package's minimum);
- a ``TypeError`` or ``AttributeError`` raised while a call is being set up, before anything
  is sent, switches that callable to its fallback for good (the stream to :class:`CoreUnary`,
  which falls back to the public multicallable);
- ``EXPLORER_CLIENT_CORE_CALLS=0`` in the environment turns both off;
- the tests run the environments both ways and compare them (``tests/test_core_calls.py``).

A failed call raises :class:`CoreRpcError`, a ``grpc.RpcError`` with the ``code()``,
``details()`` and ``trailing_metadata()`` of grpcio's own error, so callers treat every path
alike.
"""

from __future__ import annotations

import os
import threading
import time
import weakref
from typing import Any, Callable, Sequence

import grpc

from ._wire import _key, _len_delimited
from .errors import status_code

try:  # grpcio's private module: absent or different in other versions
    from grpc._cython import cygrpc

    _HAVE_CORE = True
except ImportError:  # pragma: no cover - depends on the installed grpcio
    _HAVE_CORE = False

__all__ = ["CoreUnary", "CoreStub", "CoreRpcError", "core_calls_enabled", "CORE_CALLS_ENV"]

CORE_CALLS_ENV = "EXPLORER_CLIENT_CORE_CALLS"
"""Set to ``0`` to send every call through grpcio's public API."""

Metadata = Sequence[tuple[str, str]]


def core_calls_enabled() -> bool:
    """Whether new :class:`CoreUnary` callables try the core channel (see the module)."""
    return _HAVE_CORE and os.environ.get(CORE_CALLS_ENV, "1") != "0"


def _core_channel(channel: grpc.Channel) -> Any:
    """The Cython channel under ``channel``, or None where it is off or absent."""
    core = getattr(channel, "_channel", None) if core_calls_enabled() else None
    return core if core is not None and hasattr(core, "segregated_call") else None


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
        self._core: Any = _core_channel(channel)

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
        code = status_code(status.code())
        if code is not grpc.StatusCode.OK:
            raise CoreRpcError(code, status.details(), status.trailing_metadata())
        if message is None:
            raise CoreRpcError(grpc.StatusCode.INTERNAL, "the server answered OK without a message", None)
        return message


class _TypedUnary:
    """A :class:`CoreUnary` that takes and returns messages, like a generated stub's method."""

    __slots__ = ("raw", "_parse")

    def __init__(self, raw: CoreUnary, reply_class: Any) -> None:
        self.raw = raw
        self._parse = reply_class.FromString

    def __call__(self, request: Any, timeout: float | None = None, metadata: Metadata | None = None) -> Any:
        return self._parse(self.raw(request.SerializeToString(), timeout, metadata))


class CoreStub:
    """Every unary method of ``service`` (a protobuf ``ServiceDescriptor``) as an attribute
    that is called like a generated stub's, ``(request, timeout=, metadata=) -> reply``, on
    :class:`CoreUnary` (so on the core channel where it can be). Streaming methods are left
    to the generated stub."""

    def __init__(self, channel: grpc.Channel, service: Any) -> None:
        from google.protobuf import message_factory

        for method in service.methods:
            if method.client_streaming or method.server_streaming:
                continue
            raw = CoreUnary(channel, f"/{service.full_name}/{method.name}")
            setattr(self, method.name, _TypedUnary(raw, message_factory.GetMessageClass(method.output_type)))


_WATCH_PERIOD = 0.05  # s: how often a lockstep stream's watchdog checks the deadline


def _varint(data: bytes, at: int) -> tuple[int, int]:
    """The varint at ``data[at:]`` and the offset after it."""
    value = shift = 0
    while True:
        byte = data[at]
        at += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, at
        shift += 7


class LockstepStream:
    """``(request: bytes, timeout=, metadata=) -> bytes`` for one method (``Step`` or
    ``StepBatch``) sent as that request kind on one ``StreamSteps`` call, one request at a time.

    A unary call sets up a call, headers and trailers every time; a message on an open stream
    needs none of that (on the bench, ~75 against ~130 µs of client CPU per ``Step``). The
    request bytes are the unary request's (the stream request wraps them with the kind's field
    and tag 0), and the result is the unary reply's bytes (the stream reply unwrapped), so
    callers cannot tell the paths apart, except that errors name their fields with the stream's
    prefix (``step.action[0]``).

    - The stream opens on the first call and again after it broke (the server stopped or
      drained, or a deadline cancelled it).
    - An error reply raises :class:`CoreRpcError` with its code and message; the stream goes
      on.
    - ``timeout`` is per request: a watchdog thread (one per stream, waking every 50 ms) cancels
      the stream with DEADLINE_EXCEEDED when a reply is late.
    - Without the core channel (see the module), or when opening fails the way a different
      grpcio would make it fail, every call goes to ``fallback`` instead.
    """

    def __init__(self, channel: grpc.Channel, service: str, kind: str, fallback: CoreUnary) -> None:
        from ._proto import explorer_pb2 as pb

        self._fallback = fallback
        self._method = f"/{service}/StreamSteps".encode()
        self._core: Any = _core_channel(channel)
        self._request_field = pb.StreamStepsRequest.DESCRIPTOR.fields_by_name[kind].number
        self._reply_field = pb.StreamStepsResponse.DESCRIPTOR.fields_by_name[kind].number
        reply_key = _key(self._reply_field, 2)
        if len(reply_key) != 1:
            raise RuntimeError("StreamStepsResponse's reply fields are no longer numbered below 16")
        self._reply_key = reply_key[0]
        self._response_type = pb.StreamStepsResponse
        self._call: Any = None
        self._status: Any = None
        # The pending request: its number, and the time.monotonic() by which its reply is due
        # (0: none), shared with the watchdog under the lock.
        self._lock = threading.Lock()
        self._seq = 0
        self._deadline = 0.0
        self._timeout: float | None = None
        self._cancelled_seq = -1  # the request the watchdog cancelled the stream for
        self._watchdog: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def on_core(self) -> bool:
        """Whether calls go over the stream (False after a fallback)."""
        return self._core is not None

    def __call__(self, request: bytes, timeout: float | None = None, metadata: Metadata | None = None) -> bytes:
        if self._core is None:
            return self._fallback(request, timeout=timeout, metadata=metadata)
        if self._call is None:
            try:
                self._open(metadata)
            except (TypeError, AttributeError):
                self._core = None  # grpcio's internals differ from 1.86's: nothing was sent
                return self._fallback(request, timeout=timeout, metadata=metadata)
        message = _len_delimited(self._request_field, request)
        self._seq += 1
        seq = self._seq
        if timeout is not None:
            self._ensure_watchdog()
            with self._lock:
                self._deadline = time.monotonic() + max(timeout, 0.0)
                self._timeout = timeout
        try:
            try:
                reply = self._exchange(message)
            except CoreRpcError:
                if self._cancelled_seq in (-1, seq):
                    raise
                # The watchdog cancelled the stream for the previous request just as its
                # reply came: this one was never sent. Send it on a new stream.
                self._cancelled_seq = -1
                self._open(metadata)
                reply = self._exchange(message)
        finally:
            if timeout is not None:
                with self._lock:
                    self._deadline = 0.0
        return self._unwrap(reply)

    def _open(self, metadata: Metadata | None) -> None:
        md = tuple(metadata) if metadata else None
        self._status = None
        self._call = self._core.segregated_call(
            cygrpc.PropagationConstants.GRPC_PROPAGATE_DEFAULTS,
            self._method,
            None,
            None,
            md,
            None,
            (
                ((cygrpc.SendInitialMetadataOperation(md, 0),), None),
                ((cygrpc.ReceiveInitialMetadataOperation(0),), None),
                ((cygrpc.ReceiveStatusOnClientOperation(0),), None),
            ),
            None,
            None,
        )

    def _exchange(self, message: bytes) -> bytes:
        """Sends one request and returns the raw reply; raises when the stream ended."""
        call = self._call
        try:
            call.operate((cygrpc.SendMessageOperation(message, 0), cygrpc.ReceiveMessageOperation(0)), None)
        except Exception:  # noqa: BLE001 - a call that has ended refuses new operations (KeyError in 1.86)
            self._call = None
            raise CoreRpcError(grpc.StatusCode.UNAVAILABLE, "the stream has ended", None) from None
        reply: bytes | None = None
        answered = False
        while not answered or (reply is None and self._status is None):
            event = call.next_event()
            for operation in event.batch_operations:
                kind = operation.type()
                if kind == cygrpc.OperationType.receive_message:
                    reply = operation.message()
                    answered = True
                elif kind == cygrpc.OperationType.receive_status_on_client:
                    self._status = operation
        if reply is not None:
            return reply
        # The stream ended (the server stopped, or the watchdog cancelled it): the next call
        # opens a new one.
        status, self._call = self._status, None
        code = status_code(status.code())
        if code is grpc.StatusCode.OK:
            raise CoreRpcError(grpc.StatusCode.UNAVAILABLE, "the server ended the stream", None)
        raise CoreRpcError(code, status.details(), status.trailing_metadata())

    def _unwrap(self, reply: bytes) -> bytes:
        """The inner reply of a ``StreamStepsResponse`` with tag 0: key, length, bytes."""
        if reply and reply[0] == self._reply_key:
            length, at = _varint(reply, 1)
            if at + length == len(reply):
                return reply[at:]
        message = self._response_type.FromString(reply)  # not the one-field layout: the general way
        which = message.WhichOneof("response")
        if which == "error":
            raise CoreRpcError(status_code(message.error.code), message.error.message, None)
        field = self._response_type.DESCRIPTOR.fields_by_name.get(which or "")
        if field is None or field.number != self._reply_field:
            raise CoreRpcError(grpc.StatusCode.INTERNAL, f"unexpected stream reply {which!r}", None)
        return getattr(message, which).SerializeToString()

    def _ensure_watchdog(self) -> None:
        if self._watchdog is None:
            # The thread holds the stream weakly, so an env that is never closed does not keep
            # it (or the thread) alive.
            self._watchdog = threading.Thread(
                target=_watch, args=(weakref.ref(self), self._stop), name="explorer-stream-deadline", daemon=True
            )
            self._watchdog.start()

    def _enforce_deadline(self) -> None:
        with self._lock:
            call = self._call
            if self._deadline and call is not None and time.monotonic() > self._deadline:
                call.cancel(cygrpc.StatusCode.deadline_exceeded, f"no reply within {self._timeout} s")
                self._cancelled_seq = self._seq
                self._deadline = 0.0

    def close(self) -> None:
        """Ends the stream (cancelling it) and the watchdog."""
        self._stop.set()
        call, self._call = self._call, None
        if call is not None:
            call.cancel(cygrpc.StatusCode.cancelled, "closed by the client")
            while self._status is None:
                for operation in call.next_event().batch_operations:
                    if operation.type() == cygrpc.OperationType.receive_status_on_client:
                        self._status = operation


def _watch(stream: "weakref.ref[LockstepStream]", stop: threading.Event) -> None:
    """The watchdog of a :class:`LockstepStream`, until it is closed or collected."""
    while not stop.wait(_WATCH_PERIOD):
        alive = stream()
        if alive is None:
            return
        alive._enforce_deadline()
        del alive
