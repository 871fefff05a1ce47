"""Fast decoding of grey 8-bit PNG masks, the same pixels as OpenCV's decoder.

Decoding the two 1920x1200 masks of a frame was almost half of its evaluation: OpenCV
(libpng and zlib) takes about 6 ms a mask. libspng (`pip install pyspng`, not a dependency)
decodes the same file in about 2.5: a grey 8-bit, non-interlaced PNG without transparency
goes to it when it is installed. Anything else (colour, 16-bit, palette, transparency,
interlace, a damaged file, or no pyspng) is left to OpenCV, so what is read, and which files
are refused, does not change.

(An ISA-L inflate with numpy un-filtering row by row was tried: faster on one file in a loop,
no faster than OpenCV inside whole runs, so it is not here.)
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

Mask = NDArray[np.uint8]
Decoder = Callable[[bytes, int, int], Mask | None]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"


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
