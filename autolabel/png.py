"""Fast lossless PNG: filtered scanlines deflated by the fastest deflate installed.

OpenCV's encoder (libpng and zlib) spends most of a mask's write in zlib. This writer builds
the same kind of file (8- or 16-bit grey, RGB or RGBA, no interlace, one IDAT) with every
scanline's filter computed by numpy at once and the zlib stream deflated by ISA-L (`isal`,
a dependency) when it imports, else by zlib-ng (`zlib-ng`, if installed), else by the
standard library's zlib. Any decoder reads the files; the pixels are the same bytes.

`level` trades size for speed, as zlib's 0-9: 0 stores the data uncompressed, 1 (the default)
is the fastest compression, 9 the smallest. ISA-L has four levels (0-3), so 1-9 map onto them.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

DEFAULT_LEVEL = 1
"""The level `encode_png` uses unless told otherwise."""
_level = DEFAULT_LEVEL
_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_COLOUR_TYPES = {1: 0, 3: 2, 4: 6}
"""PNG colour type by channel count: grey, RGB (from BGR), RGBA (from BGRA)."""
_UP = 2
"""PNG filter type 'Up' (each byte minus the one above): cheap, and good on masks and views."""


Deflate = Callable[[memoryview, int], bytes]


def _deflate_backends() -> list[tuple[str, Deflate]]:
    """Return the importable deflate implementations, fastest first."""
    found: list[tuple[str, Deflate]] = []
    try:
        from isal import isal_zlib

        def isal(data: memoryview, level: int) -> bytes:
            return bytes(isal_zlib.compress(data, min(3, (level + 2) // 3)))

        found.append(("isal", isal))
    except ImportError:  # pragma: no cover - isal is a dependency; this is the fallback
        pass
    try:
        from zlib_ng import zlib_ng

        found.append(("zlib-ng", lambda data, level: bytes(zlib_ng.compress(data, level))))
    except ImportError:
        pass
    found.append(("zlib", lambda data, level: zlib.compress(data, level)))
    return found


BACKENDS = dict(_deflate_backends())
"""Deflate implementations available here, by name."""
BACKEND = next(iter(BACKENDS))
"""The one `encode_png` uses."""


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (
        struct.pack(">I", len(data))
        + kind
        + data
        + struct.pack(">I", zlib.crc32(data, zlib.crc32(kind)))
    )


def scanlines(image: NDArray[Any]) -> tuple[NDArray[np.uint8], int, int]:
    """Return the 'Up'-filtered scanlines of an image, its bit depth and PNG colour type.

    Args:
        image: (H, W) or (H, W, C) uint8 or uint16, C in 1, 3 (BGR), 4 (BGRA).

    Raises:
        ValueError: for another dtype or channel count.
    """
    if image.dtype not in (np.uint8, np.uint16) or image.ndim not in (2, 3):
        raise ValueError(f"cannot encode an image of shape {image.shape} and {image.dtype} as PNG")
    channels = 1 if image.ndim == 2 else image.shape[2]
    if channels not in _COLOUR_TYPES or image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"cannot encode an image of shape {image.shape} and {image.dtype} as PNG")
    h = image.shape[0]
    pixels = np.ascontiguousarray(image)
    if channels >= 3:  # OpenCV's BGR(A) -> PNG's RGB(A)
        pixels = cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB if channels == 3 else cv2.COLOR_BGRA2RGBA)
    if image.dtype == np.uint16:
        pixels = pixels.astype(">u2")
    rows = pixels.view(np.uint8).reshape(h, -1)
    out = np.empty((h, rows.shape[1] + 1), np.uint8)
    out[:, 0] = _UP
    out[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=out[1:, 1:])
    return out.reshape(-1), 8 * image.dtype.itemsize, _COLOUR_TYPES[channels]


def check_level(level: int) -> int:
    """Return a PNG level (0-9) as an int.

    Raises:
        ValueError: for a level outside 0-9.
    """
    if not 0 <= int(level) <= 9:
        raise ValueError(f"PNG level {level}: give 0 (fastest, largest) to 9 (smallest)")
    return int(level)


def set_level(level: int) -> None:
    """Set the level every later `encode_png` of this process uses (`--png-level`)."""
    global _level
    _level = check_level(level)


def current_level() -> int:
    """Return the level `encode_png` uses when given none."""
    return _level


def encode_png(image: NDArray[Any], level: int | None = None, backend: str | None = None) -> bytes:
    """Return PNG bytes of an 8- or 16-bit image (grey, BGR or BGRA, OpenCV channel order).

    Args:
        image: The pixels, as OpenCV holds them.
        level: 0 (stored) to 9 (smallest); None: `current_level()`.
        backend: A name from `BACKENDS`; None: the fastest (`BACKEND`).
    """
    level = _level if level is None else check_level(level)
    lines, depth, colour = scanlines(image)
    data = lines.data
    h, w = image.shape[:2]
    deflate = BACKENDS[backend or BACKEND]
    stream = zlib.compress(data, 0) if level == 0 else deflate(data, level)
    header = struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0)
    return _SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", stream) + _chunk(b"IEND", b"")
