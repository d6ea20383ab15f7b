"""The environments' hot path: ``Step`` or ``StepBatch`` sent on a ``StreamSteps`` stream of
their own, one request at a time, through grpcio's public API.

A unary call sets up a new HTTP/2 stream, headers and trailers every time; a message on an
open stream needs none of that. :class:`LockstepStream` opens one stream (the generated stub's
``StreamSteps``, fed by a queue) and then exchanges one request for one reply per call, so
that callers see the unary method: they pass its request message and get its reply message.
Only the errors differ: their field paths carry the stream's prefix (``step.action[0]``).

- The stream opens on the first call and again after it broke (the server stopped or
  drained, an oversized request, a deadline that cancelled it).
- An error reply raises its :class:`~explorer_client.errors.ExplorerError`; the stream goes
  on.
- ``timeout`` is per request: a watchdog thread (one per stream, waking every 50 ms) cancels
  the stream when a reply is late, and the call raises
  :class:`~explorer_client.errors.DeadlineExceeded`.
"""

from __future__ import annotations

import queue
import threading
import time
import weakref
from typing import Any, Callable, Sequence

import grpc

from ._proto import explorer_pb2 as pb
from .errors import DeadlineExceeded, ExplorerError, Unavailable, error_reply, from_rpc_error

__all__ = ["LockstepStream"]

_WATCH_PERIOD = 0.05  # s: how often a stream's watchdog checks the deadline
_END = object()  # ends a stream's request iterator, and so grpcio's thread that reads it

Metadata = Sequence[tuple[str, str]]


class LockstepStream:
    """``(request, timeout=) -> reply`` for one unary method, ``method`` (``"Step"`` or
    ``"StepBatch"``), sent as its request kind on one ``StreamSteps`` call (``open_stream``:
    the generated stub's ``StreamSteps``) with ``metadata``; see the module. The caller
    closes it (:meth:`close`)."""

    def __init__(self, open_stream: Callable[..., Any], method: str, metadata: Metadata = ()) -> None:
        self.method = method
        self._kind = {"Step": "step", "StepBatch": "step_batch"}[method]
        self._open_stream = open_stream
        self._metadata = tuple(metadata)
        self._requests: "queue.SimpleQueue[object] | None" = None
        self._responses: Any = None  # grpcio's call: an iterator of replies, and cancel()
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
    def is_open(self) -> bool:
        """Whether a stream is open (False before the first call and after a break)."""
        return self._responses is not None

    def __call__(self, request: Any, timeout: float | None = None, metadata: Metadata | None = None) -> Any:
        """The reply to ``request``; ``metadata`` is ignored (the stream's was given when it
        was made: a stream sends metadata once, when it opens)."""
        message = pb.StreamStepsRequest(**{self._kind: request})
        if self._responses is None:
            self._open()
        self._seq += 1
        seq = self._seq
        if timeout is not None:
            self._ensure_watchdog()
            with self._lock:
                self._deadline = time.monotonic() + max(timeout, 0.0)
                self._timeout = timeout
        try:
            try:
                reply = self._exchange(message, seq)
            except _Cancelled:
                # The watchdog cancelled the stream for the previous request just as its reply
                # came: this one was never sent. Send it on a new stream.
                self._cancelled_seq = -1
                self._open()
                reply = self._exchange(message, seq)
        finally:
            if timeout is not None:
                with self._lock:
                    self._deadline = 0.0
        which = reply.WhichOneof("response")
        if which == self._kind:
            return getattr(reply, which)
        if which == "error":
            raise error_reply(reply.error, self.method)
        raise ExplorerError(f"unexpected stream reply {which!r} for a {self._kind} request", method=self.method)

    def _open(self) -> None:
        requests: "queue.SimpleQueue[object]" = queue.SimpleQueue()
        self._responses = self._open_stream(iter(requests.get, _END), metadata=self._metadata or None)
        self._requests = requests
        # A stream that is never closed still ends grpcio's thread that reads its requests.
        weakref.finalize(self, requests.put, _END)

    def _exchange(self, message: pb.StreamStepsRequest, seq: int) -> pb.StreamStepsResponse:
        """Sends one request and returns its reply; raises when the stream ended (the next
        call opens a new one)."""
        assert self._requests is not None
        self._requests.put(message)
        try:
            return next(self._responses)
        except StopIteration:
            self._drop()
            raise Unavailable("the server ended the stream", method=self.method) from None
        except grpc.RpcError as e:
            self._drop()
            cancelled = self._cancelled_seq
            if cancelled == seq:
                raise DeadlineExceeded(f"no reply within {self._timeout} s", method=self.method) from None
            if cancelled != -1 and e.code() is grpc.StatusCode.CANCELLED:
                raise _Cancelled() from None
            raise from_rpc_error(e, self.method) from None

    def _drop(self) -> None:
        """Forgets the stream, ending it (and grpcio's thread that feeds it)."""
        with self._lock:
            responses, self._responses = self._responses, None
        if self._requests is not None:
            self._requests.put(_END)
            self._requests = None
        if responses is not None:
            responses.cancel()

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
            responses = self._responses
            if self._deadline and responses is not None and time.monotonic() > self._deadline:
                self._cancelled_seq = self._seq
                self._deadline = 0.0
                responses.cancel()

    def close(self) -> None:
        """Ends the stream (cancelling it) and the watchdog."""
        self._stop.set()
        self._drop()


class _Cancelled(Exception):
    """The stream was found cancelled for an earlier request (see ``LockstepStream.__call__``)."""


def _watch(stream: "weakref.ref[LockstepStream]", stop: threading.Event) -> None:
    """The watchdog of a :class:`LockstepStream`, until it is closed or collected."""
    while not stop.wait(_WATCH_PERIOD):
        alive = stream()
        if alive is None:
            return
        alive._enforce_deadline()
        del alive
