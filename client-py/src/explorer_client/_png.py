"""A small PNG decoder in the standard library (``zlib`` and ``struct``) plus NumPy, so that
``render_mode="rgb_array"`` needs no Pillow.

It reads what ``explorer-server`` writes (server/src/render/png.rs: 8-bit RGBA, not
interlaced, any of the five row filters) and, beyond that, 8-bit greyscale, grey+alpha and RGB.
Palette images, other bit depths and Adam7 interlacing are refused with a ``ValueError``.
:meth:`explorer_client.types.Frame.to_rgb` uses Pillow where it is installed (the ``render``
extra: ~10x faster, about 20 ms against 0.25 s for a 1050x600 frame) and this decoder
otherwise; both give the same pixels.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import numpy.typing as npt

__all__ = ["decode_png_rgb"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}  # colour type -> samples per pixel (8-bit only)


def _paeth_row(line: bytes, prev: bytes, bpp: int) -> bytearray:
    """One Paeth-filtered row undone (sequential: each byte depends on the one to its left)."""
    out = bytearray(line)
    for i in range(len(out)):
        a = out[i - bpp] if i >= bpp else 0
        b = prev[i]
        c = prev[i - bpp] if i >= bpp else 0
        p = a + b - c
        pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
        pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
        out[i] = (out[i] + pred) & 0xFF
    return out


def _average_row(line: bytes, prev: bytes, bpp: int) -> bytearray:
    out = bytearray(line)
    for i in range(len(out)):
        a = out[i - bpp] if i >= bpp else 0
        out[i] = (out[i] + ((a + prev[i]) >> 1)) & 0xFF
    return out


def decode_png_rgb(data: bytes) -> npt.NDArray[np.uint8]:
    """The PNG ``data`` as a ``(height, width, 3)`` uint8 RGB array (alpha dropped)."""
    if not data.startswith(_SIGNATURE):
        raise ValueError("not a PNG (bad signature)")
    pos = len(_SIGNATURE)
    header = None
    idat: list[bytes] = []
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos : pos + 8])
        chunk = data[pos + 8 : pos + 8 + length]
        pos += 12 + length  # length, type, data, CRC
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", chunk)
        elif kind == b"IDAT":
            idat.append(chunk)
        elif kind == b"IEND":
            break
    if header is None:
        raise ValueError("PNG without IHDR")
    width, height, depth, colour, _compression, _filter, interlace = header
    if depth != 8 or colour not in _CHANNELS or interlace != 0:
        raise ValueError(
            f"unsupported PNG (bit depth {depth}, colour type {colour}, interlace {interlace}): "
            "this decoder reads 8-bit non-interlaced grey/RGB(A), which is what explorer-server writes"
        )
    bpp = _CHANNELS[colour]
    stride = width * bpp
    raw = zlib.decompress(b"".join(idat))
    if len(raw) != height * (stride + 1):
        raise ValueError(f"PNG image data has {len(raw)} bytes, expected {height * (stride + 1)}")
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(height, stride + 1)
    filters = rows[:, 0]
    pixels = rows[:, 1:].copy()
    prev = np.zeros(stride, dtype=np.uint8)
    for y in range(height):
        line = pixels[y]
        f = int(filters[y])
        if f == 1:  # Sub: a running sum per channel, modulo 256
            per_pixel = line.reshape(width, bpp)
            np.cumsum(per_pixel, axis=0, dtype=np.uint8, out=per_pixel)
        elif f == 2:  # Up
            line += prev
        elif f == 3:  # Average
            line[:] = np.frombuffer(_average_row(line.tobytes(), prev.tobytes(), bpp), dtype=np.uint8)
        elif f == 4:  # Paeth
            line[:] = np.frombuffer(_paeth_row(line.tobytes(), prev.tobytes(), bpp), dtype=np.uint8)
        elif f != 0:
            raise ValueError(f"PNG row {y} has unknown filter type {f}")
        prev = line
    image = pixels.reshape(height, width, bpp)
    if bpp in (1, 2):
        return np.repeat(image[:, :, :1], 3, axis=2)
    return np.ascontiguousarray(image[:, :, :3])
