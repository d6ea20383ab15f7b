"""Hand-encoded requests for the environments' hot paths (Step and StepBatch).

Building a ``StepBatchRequest`` of 64 items through the protobuf API costs one Python call per
action element; here the request's bytes are laid out once and only the 16 bytes of each
action are rewritten per step, with one NumPy assignment. In the packed form (servers with the
``batch_packed`` capability) the actions are the request's last field, so a step's request is
the fixed prefix followed by the actions' bytes. The encoding is protobuf's canonical
one for these messages (fields in number order, ``action`` packed little-endian doubles);
``tests/test_wire.py`` checks it byte for byte against the protobuf library's own output, so a
change of the proto that these messages depend on fails there.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
import numpy.typing as npt

from ._proto import explorer_pb2 as pb

__all__ = ["StepEncoder", "StepBatchEncoder"]

_ACTION_BYTES = 16  # two little-endian float64
_LE_F64 = np.dtype("<f8")


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _key(field: int, wire_type: int) -> bytes:
    return _varint(field << 3 | wire_type)


def _len_delimited(field: int, payload: bytes) -> bytes:
    return _key(field, 2) + _varint(len(payload)) + payload


def _field_number(message: Any, name: str) -> int:
    return int(message.DESCRIPTOR.fields_by_name[name].number)


# Field numbers from the generated descriptors, so a renumbering cannot go unnoticed.
_STEP_EPISODE = _field_number(pb.StepRequest, "episode_id")
_STEP_ACTION = _field_number(pb.StepRequest, "action")
_ITEM_EPISODE = _field_number(pb.StepBatchItem, "episode_id")
_ITEM_ACTION = _field_number(pb.StepBatchItem, "action")
_BATCH_ITEMS = _field_number(pb.StepBatchRequest, "items")
_BATCH_AUTO_RESET = _field_number(pb.StepBatchRequest, "auto_reset")
_BATCH_DETAIL = _field_number(pb.StepBatchRequest, "detail")
_BATCH_IDS = _field_number(pb.StepBatchRequest, "episode_ids")
_BATCH_ACTIONS = _field_number(pb.StepBatchRequest, "actions")
if not _BATCH_DETAIL < _BATCH_IDS < _BATCH_ACTIONS:
    raise RuntimeError("StepBatchRequest.actions is no longer its last field")


def _item_prefix(episode_field: int, action_field: int, episode_id: str) -> bytes:
    """The bytes of ``{episode_id, action}`` up to the 16 action bytes."""
    ident = episode_id.encode()
    head = _len_delimited(episode_field, ident) if ident else b""
    return head + _key(action_field, 2) + _varint(_ACTION_BYTES)


class StepEncoder:
    """Serialized ``StepRequest`` for one episode: a fixed prefix plus the action's bytes."""

    def __init__(self, episode_id: str) -> None:
        self._prefix = _item_prefix(_STEP_EPISODE, _STEP_ACTION, episode_id)
        self._pack = struct.Struct("<dd").pack

    def encode(self, a0: float, a1: float) -> bytes:
        return self._prefix + self._pack(a0, a1)


def _modes(auto_reset: int, detail: int) -> bytes:
    """The ``auto_reset`` and ``detail`` fields of a StepBatchRequest (absent when 0)."""
    out = _key(_BATCH_AUTO_RESET, 0) + _varint(auto_reset) if auto_reset else b""
    if detail:
        out += _key(_BATCH_DETAIL, 0) + _varint(detail)
    return out


class StepBatchEncoder:
    """Serialized ``StepBatchRequest`` for fixed episode ids, autoreset mode and result
    detail (``ResultDetail``), in the per-item form or, with ``packed``, the packed one."""

    def __init__(self, episode_ids: list[str], auto_reset: int, detail: int = 0, packed: bool = False) -> None:
        self.n = len(episode_ids)
        self.packed = packed
        if packed:
            head = _modes(auto_reset, detail)
            head += b"".join(_len_delimited(_BATCH_IDS, e.encode()) for e in episode_ids)
            if episode_ids:
                head += _key(_BATCH_ACTIONS, 2) + _varint(_ACTION_BYTES * self.n)
            self._head = head
            return
        chunks: list[bytes] = []
        slots: list[int] = []
        offset = 0
        for eid in episode_ids:
            body = _item_prefix(_ITEM_EPISODE, _ITEM_ACTION, eid)
            head = _key(_BATCH_ITEMS, 2) + _varint(len(body) + _ACTION_BYTES)
            chunk = head + body + bytes(_ACTION_BYTES)
            slots.append(offset + len(head) + len(body))
            chunks.append(chunk)
            offset += len(chunk)
        self._template = np.frombuffer(b"".join(chunks) + _modes(auto_reset, detail), dtype=np.uint8).copy()
        self._index = (np.asarray(slots, dtype=np.intp)[:, None] + np.arange(_ACTION_BYTES, dtype=np.intp)).reshape(-1)

    def encode(self, actions: npt.NDArray[np.float64]) -> bytes:
        """The request for an ``(n, 2)`` array of actions."""
        if self.packed:
            return self._head + np.ascontiguousarray(actions, dtype=_LE_F64).tobytes()
        raw = np.ascontiguousarray(actions, dtype=_LE_F64).view(np.uint8).reshape(-1)
        buf = self._template.copy()
        buf[self._index] = raw
        return buf.tobytes()
