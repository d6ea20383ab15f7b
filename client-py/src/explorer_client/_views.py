"""Parsing views of the hot-path replies, with ``Observation.vector`` read as raw bytes.

``Observation.vector`` is a ``repeated double``, which proto3 packs: on the wire it is one
length-delimited field holding the nine little-endian doubles, exactly like a ``bytes`` field
with the same number. Reading it through the generated class costs one Python float per
element (~0.8 µs per observation); read as ``bytes`` it goes to NumPy with one
``frombuffer``. This module derives, at import time, a copy of the explorer.v1 file descriptor
in which only that field is ``bytes`` (every other field, number and nesting is the
protocol's own, so the views cannot go stale), in a private descriptor pool.

A producer may legally split a packed field into several chunks or send it unpacked; the
view then yields a length other than 72 bytes and :func:`vector_or_none` returns ``None``,
so callers fall back to the generated classes for that reply.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from ._proto import explorer_pb2 as pb

__all__ = ["StepResponseView", "StepBatchResponseView", "VECTOR_BYTES", "vectors_from_bytes"]

_SOURCE_PACKAGE = pb.DESCRIPTOR.package  # "explorer.v1"
_VIEW_PACKAGE = "explorer_client.views.v1"
VECTOR_BYTES = 9 * 8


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

    changed = 0
    for message in fdp.message_type:
        retarget(message)
        if message.name == "Observation":
            for field in message.field:
                if field.name == "vector":
                    if field.type != descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE or field.label != field.LABEL_REPEATED:
                        raise RuntimeError("explorer.v1 Observation.vector is no longer a repeated double")
                    field.type = descriptor_pb2.FieldDescriptorProto.TYPE_BYTES
                    field.label = descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL
                    field.ClearField("options")
                    changed += 1
    if changed != 1:
        raise RuntimeError("explorer.v1 Observation.vector not found")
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
