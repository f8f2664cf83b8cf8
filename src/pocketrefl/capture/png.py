"""The first rows of a PNG frame, decoded without the rest (a frame folder read faster).

A capture's chart and target rarely fill the whole frame: in the default simulated capture
they lie between rows 218 and 516 of 720. PNG stores the rows top to bottom in one zlib stream,
each row filtered against the one above, so the rows above the region must be decoded, but the
rows below it need not be: :func:`read_png_rows` inflates only the bytes of the first ``rows``
rows and undoes their filters (PNG 1.2 §6, filters 0-4: None, Sub, Up, Average, Paeth). On the
default capture's 1280 x 720 frames that is about 6 ms a frame against cv2's 20 ms for the
whole image (inflated with ISA-L, ``isal``, when installed, else zlib); the decoded values
are the file's exact codes, the same as ``cv2.imread``'s.

Only plain images take this path: 8- or 16-bit grey, grey + alpha, RGB or RGBA, not
interlaced. Anything else (palette, 1/2/4-bit, Adam7 interlacing, a malformed or truncated
file) returns None and the caller reads the whole image with cv2, which also reports errors.
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray

from .._shared.numba import njit

try:  # ISA-L's inflate: zlib's bytes, about 3x faster (3.4 against 10.9 ms a 1280 x 720 frame)
    from isal.isal_zlib import decompressobj as _decompressobj
    from isal.isal_zlib import error as _InflateError
except ImportError:  # pragma: no cover - isal is a dependency; zlib is the fallback
    from zlib import decompressobj as _decompressobj
    from zlib import error as _InflateError

__all__ = ["png_header", "read_png_rows"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Channels of the PNG colour types this reader decodes (0 grey, 2 RGB, 4 grey + alpha, 6 RGBA).
_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}


def png_header(data: bytes) -> tuple[int, int, int, int, int] | None:
    """``(width, height, bit_depth, colour_type, interlace)`` of a PNG, or None if not one."""
    if len(data) < 33 or data[:8] != _SIGNATURE or data[12:16] != b"IHDR":
        return None
    w, h, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", data[16:29])
    return int(w), int(h), int(depth), int(ctype), int(interlace)


def _idat(data: bytes) -> bytes | None:
    """The concatenated IDAT payloads (None if the chunk structure is broken)."""
    parts = []
    pos = 8
    n = len(data)
    while pos + 8 <= n:
        length, kind = struct.unpack(">I4s", data[pos : pos + 8])
        end = pos + 12 + length
        if end > n:
            return None
        if kind == b"IDAT":
            parts.append(data[pos + 8 : pos + 8 + length])
        elif kind == b"IEND":
            break
        pos = end
    return b"".join(parts) if parts else None


@njit
def unfilter_rows(raw, rows, stride, bpp, out):
    """Undo the PNG filters of ``rows`` rows: raw (>= rows * (stride + 1),) uint8, each row a
    filter byte and ``stride`` bytes; out (rows, stride) uint8. ``bpp``: bytes per pixel
    (at least 1), the distance of the "left" byte. Returns False on an unknown filter type.
    One loop per filter type (the type is per row), in 32-bit integer arithmetic mod 256."""
    for r in range(rows):
        base = r * (stride + 1)
        ft = raw[base]
        src = base + 1
        o = out[r]
        if ft == 0:
            for x in range(stride):
                o[x] = raw[src + x]
        elif ft == 1:
            for x in range(min(bpp, stride)):
                o[x] = raw[src + x]
            for x in range(bpp, stride):
                o[x] = np.uint8((np.int32(raw[src + x]) + np.int32(o[x - bpp])) & 0xFF)
        elif ft == 2:
            if r == 0:
                for x in range(stride):
                    o[x] = raw[src + x]
            else:
                up = out[r - 1]
                for x in range(stride):
                    o[x] = np.uint8((np.int32(raw[src + x]) + np.int32(up[x])) & 0xFF)
        elif ft == 3 or ft == 4:
            for x in range(stride):
                a = np.int32(o[x - bpp]) if x >= bpp else np.int32(0)
                b = np.int32(out[r - 1, x]) if r > 0 else np.int32(0)
                if ft == 3:
                    pred = (a + b) >> 1
                else:
                    c = np.int32(out[r - 1, x - bpp]) if (r > 0 and x >= bpp) else np.int32(0)
                    p = a + b - c
                    pa = abs(p - a)
                    pb = abs(p - b)
                    pc = abs(p - c)
                    if pa <= pb and pa <= pc:
                        pred = a
                    elif pb <= pc:
                        pred = b
                    else:
                        pred = c
                o[x] = np.uint8((np.int32(raw[src + x]) + pred) & 0xFF)
        else:
            return False
    return True


def read_png_rows(data: bytes, rows: int) -> NDArray[np.uint8] | NDArray[np.uint16] | None:
    """The first ``rows`` rows of a PNG as ``(rows, W, 3)`` RGB codes (uint8 or uint16).

    Grey is repeated over the three channels and alpha dropped, as
    :func:`~pocketrefl.capture.frames.read_image` does. ``rows`` is clipped to the image's
    height. Returns None for what this reader leaves to cv2 (module docstring).
    """
    head = png_header(data)
    if head is None:
        return None
    w, h, depth, ctype, interlace = head
    if interlace != 0 or depth not in (8, 16) or ctype not in _CHANNELS or w < 1 or h < 1:
        return None
    rows = max(1, min(int(rows), h))
    ch = _CHANNELS[ctype]
    bpp = ch * depth // 8
    stride = w * bpp
    stream = _idat(data)
    if stream is None:
        return None
    need = rows * (stride + 1)
    try:
        raw = _decompressobj().decompress(stream, need)
    except _InflateError:
        return None
    if len(raw) < need:
        return None
    out = np.empty((rows, stride), np.uint8)
    if not unfilter_rows(np.frombuffer(raw, np.uint8), rows, stride, bpp, out):
        return None
    if depth == 16:
        img = out.view(">u2").astype(np.uint16).reshape(rows, w, ch)
    else:
        img = out.reshape(rows, w, ch)
    if ch < 3:  # grey (+ alpha): the grey value on every channel
        return np.ascontiguousarray(np.repeat(img[:, :, :1], 3, axis=2))
    return np.ascontiguousarray(img[:, :, :3])
