"""Fast decoding of grey 8-bit PNG masks, the same pixels as OpenCV's decoder.

Decoding two 1920x1200 masks was most of a frame's evaluation: OpenCV (libpng and zlib)
spends half of a mask in zlib's inflate and most of the rest un-filtering rows byte by byte.
Here a grey 8-bit, non-interlaced PNG is decoded by the first backend that takes it:

- `spng`: libspng (`pip install pyspng`), when installed: any such file.
- `isal`: the chunks read here (CRCs checked), the zlib stream inflated by ISA-L (`isal`, a
  dependency of the PNG writer) and the rows un-filtered by numpy, one vectorised operation
  per row, when every row uses the None, Sub or Up filter (the masks autolabel writes use Up;
  libpng's adaptive filtering picks Average and Paeth too, which go to OpenCV).

Anything else (colour, 16-bit, palette, transparency, interlace, a damaged file) is left to
OpenCV, so what is read, and which files are refused, does not change.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

Mask = NDArray[np.uint8]
Decoder = Callable[[bytes, int, int], Mask | None]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_NONE, _SUB, _UP = 0, 1, 2
"""PNG row filter types un-filtered here."""


def _header(data: bytes) -> tuple[int, int] | None:
    """Return (width, height) of a grey 8-bit, non-interlaced PNG without transparency."""
    if len(data) < 33 or not data.startswith(_SIGNATURE) or data[12:16] != b"IHDR":
        return None
    width, height, depth, colour, compression, filtering, interlace = struct.unpack(
        ">IIBBBBB", data[16:29]
    )
    if (depth, colour, compression, filtering, interlace) != (8, 0, 0, 0, 0) or b"tRNS" in data:
        # A grey image with a transparent grey level: OpenCV may add an alpha channel.
        return None
    return width, height


def _idat(data: bytes) -> bytes | None:
    """Return the joined IDAT payload, None when a chunk is cut short or fails its CRC."""
    parts = []
    pos = len(_SIGNATURE)
    while pos + 12 <= len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        end = pos + 8 + n
        if end + 4 > len(data):
            return None
        kind = data[pos + 4 : pos + 8]
        (crc,) = struct.unpack(">I", data[end : end + 4])
        if kind == b"IDAT" or kind == b"IHDR":
            if zlib.crc32(data[pos + 4 : end]) != crc:
                return None
            if kind == b"IDAT":
                parts.append(data[pos + 8 : end])
        elif kind == b"IEND":
            return b"".join(parts)
        pos = end + 4
    return None


def _isal(data: bytes, width: int, height: int) -> Mask | None:
    """Inflate with ISA-L and un-filter None/Sub/Up rows; None for other filters."""
    from isal import isal_zlib

    stream = _idat(data)
    if stream is None:
        return None
    try:
        raw = isal_zlib.decompress(stream)
    except Exception:  # isal's IsalError (untyped): a damaged stream is OpenCV's to refuse
        return None
    if len(raw) != height * (width + 1):
        return None
    rows = np.frombuffer(raw, np.uint8).reshape(height, width + 1)
    kinds = rows[:, 0]
    if int(kinds.max(initial=0)) > _UP:
        return None
    pixels = rows[:, 1:]
    out = np.empty((height, width), np.uint8)
    above = np.zeros(width, np.uint8)
    for i, kind in enumerate(kinds.tolist()):
        if kind == _UP:
            np.add(above, pixels[i], out=out[i])  # uint8 arithmetic wraps: mod 256
        elif kind == _NONE:
            out[i] = pixels[i]
        else:
            np.cumsum(pixels[i], dtype=np.uint8, out=out[i])
        above = out[i]
    return out


def _spng(data: bytes, width: int, height: int) -> Mask | None:
    """Decode with libspng (pyspng)."""
    import pyspng

    try:
        image = np.asarray(pyspng.load(data))
    except Exception:  # pyspng raises plain exceptions: a damaged file is OpenCV's to refuse
        return None
    if image.shape != (height, width) or image.dtype != np.uint8:
        return None
    return image


def _backends() -> dict[str, Decoder]:
    """Return the usable fast decoders, first choice first."""
    found: dict[str, Decoder] = {}
    try:
        import pyspng  # noqa: F401

        found["spng"] = _spng
    except ImportError:
        pass
    try:
        from isal import isal_zlib  # noqa: F401

        found["isal"] = _isal
    except ImportError:  # pragma: no cover - isal is a dependency
        pass
    return found


BACKENDS = _backends()
"""Fast decoders by name, in the order they are tried."""


def decode_png(data: bytes, backends: tuple[str, ...] | None = None) -> NDArray[Any] | None:
    """Decode a PNG (or any image OpenCV reads) unchanged; None when it cannot be decoded.

    `backends` names the fast decoders to try (default: all of `BACKENDS`; `()`: OpenCV only).
    """
    size = _header(data)
    if size is not None:
        for name in BACKENDS if backends is None else backends:
            image = BACKENDS[name](data, *size)
            if image is not None:
                return image
    decoded: NDArray[Any] | None = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    return decoded


def read_image(path: Path) -> NDArray[Any] | None:
    """Read and decode an image file (see `decode_png`); None when it cannot be decoded."""
    return decode_png(path.read_bytes())
