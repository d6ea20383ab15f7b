"""Parsing views of the hot-path replies, with ``Observation.vector`` read as raw bytes.

``Observation.vector`` is a ``repeated double``, which proto3 packs: on the wire it is one
length-delimited field holding the nine little-endian doubles, exactly like a ``bytes`` field
with the same number. Reading it through the generated class costs one Python float per
element (~0.8 µs per observation); read as ``bytes`` it goes to NumPy with one
``frombuffer``. This module derives, at import time, a copy of the explorer.v1 file descriptor
in which only that field is ``bytes`` (every other field, number and nesting is the
protocol's own, so the views cannot go stale), in a private descriptor pool.

The same holds for every column of ``BatchColumns``, the reply of ``RESULT_DETAIL_COLUMNS``,
which the protocol keeps fixed-width (``double``, ``bool``, ``fixed32``, ``fixed64``, and the
``Outcome`` enum, whose values are below 128): in the views they are ``bytes`` too, so a column
of N rows reaches NumPy in one ``frombuffer``.

A producer may legally split a packed field into several chunks or send it unpacked, and a
bool or enum may be a longer varint than the one byte that servers write; the view then
yields a length or bytes other than the expected ones (72 bytes for a vector; 8, 4 or 1 bytes
a row for a column, a bool's byte 0 or 1, an enum's below 128) and the readers here return
``None``, so callers fall back to the generated classes for that reply.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from ._proto import explorer_pb2 as pb

__all__ = [
    "StepResponseView",
    "StepBatchResponseView",
    "VECTOR_BYTES",
    "vectors_from_bytes",
    "column_from_bytes",
]

_SOURCE_PACKAGE = pb.DESCRIPTOR.package  # "explorer.v1"
_VIEW_PACKAGE = "explorer_client.views.v1"
VECTOR_BYTES = 9 * 8


# Packed fields read as bytes, besides every column of BatchColumns.
_AS_BYTES = {"Observation.vector"}
_F = descriptor_pb2.FieldDescriptorProto
_COLUMN_TYPES = (_F.TYPE_DOUBLE, _F.TYPE_BOOL, _F.TYPE_FIXED32, _F.TYPE_FIXED64, _F.TYPE_ENUM)


def _build_pool() -> descriptor_pool.DescriptorPool:
    fdp = descriptor_pb2.FileDescriptorProto()
    pb.DESCRIPTOR.CopyToProto(fdp)
    fdp.name = "explorer_client/views/v1/views.proto"
    fdp.package = _VIEW_PACKAGE
    del fdp.service[:]
    src, dst = f".{_SOURCE_PACKAGE}.", f".{_VIEW_PACKAGE}."

    def retarget(message: descriptor_pb2.DescriptorProto) -> None:
        for field in message.field:
            if field.type_name.startswith(src):
                field.type_name = dst + field.type_name[len(src):]
        for nested in message.nested_type:
            retarget(nested)

    F = descriptor_pb2.FieldDescriptorProto
    changed: list[str] = []
    for message in fdp.message_type:
        retarget(message)
        for field in message.field:
            name = f"{message.name}.{field.name}"
            packed_column = message.name == "BatchColumns" and field.label == F.LABEL_REPEATED
            if name in _AS_BYTES or packed_column:
                if field.type not in _COLUMN_TYPES or field.label != F.LABEL_REPEATED:
                    raise RuntimeError(f"explorer.v1 {name} is no longer a repeated fixed-width field")
                field.type = F.TYPE_BYTES
                field.label = F.LABEL_OPTIONAL
                field.ClearField("type_name")  # an enum's
                field.ClearField("options")
                changed.append(name)
    missing = _AS_BYTES - set(changed)
    if missing or not any(n.startswith("BatchColumns.") for n in changed):
        raise RuntimeError(f"explorer.v1 fields not found: {sorted(missing) or 'BatchColumns'}")
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    return pool


_POOL = _build_pool()


def _view(name: str) -> Any:
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"{_VIEW_PACKAGE}.{name}"))


StepResponseView: Any = _view("StepResponse")
StepBatchResponseView: Any = _view("StepBatchResponse")


def vectors_from_bytes(chunks: list[bytes], dtype: np.dtype[Any]) -> npt.NDArray[Any] | None:
    """The (len(chunks), 9) observation array, or ``None`` if a chunk is not 9 packed doubles."""
    if chunks and set(map(len, chunks)) != {VECTOR_BYTES}:
        return None
    return np.frombuffer(b"".join(chunks), dtype="<f8").reshape(len(chunks), 9).astype(dtype)


_BOOL_BYTES = b"\x00\x01"
_SMALL_VARINT_BYTES = bytes(range(128))
_WIRE_DTYPES = {name: np.dtype(name) for name in ("<f8", "<u4", "<u8", "?", "u1")}


def column_from_bytes(chunk: bytes, dtype: str, count: int) -> npt.NDArray[Any] | None:
    """A writable array of ``count`` values of a packed column of the wire type ``dtype``
    (``"<f8"``, ``"<u4"``, ``"<u8"``; ``"?"`` for bools, ``"u1"`` for an enum), or ``None``
    if ``chunk`` is not exactly that: a bool must be the one byte 0 or 1, an enum one byte
    below 128 (a one-byte varint), as servers write them."""
    wire = _WIRE_DTYPES[dtype]
    if len(chunk) != wire.itemsize * count:
        return None
    if dtype == "?" and chunk.translate(None, _BOOL_BYTES):
        return None
    if dtype == "u1" and chunk.translate(None, _SMALL_VARINT_BYTES):
        return None
    return np.frombuffer(bytearray(chunk), dtype=wire)
