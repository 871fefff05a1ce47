"""PNG encoding of images in OpenCV channel order, for every layer that stores pixels."""

from __future__ import annotations

from typing import Any

import cv2
from numpy.typing import NDArray


def encode_png(image: NDArray[Any]) -> bytes:
    """Return PNG bytes of an 8- or 16-bit image (grey, BGR or BGRA, OpenCV channel order)."""
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise ValueError(f"cannot encode an image of shape {image.shape} and {image.dtype} as PNG")
    return buf.tobytes()
