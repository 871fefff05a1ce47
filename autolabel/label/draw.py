"""Draw labels onto images: 8-bit BGR conversion, class outlines and the class tint of a mask.

Shared by the project stage (overlays), the views stage (view images) and the previews, so it
lives below all of them.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from autolabel.errors import PreviewError
from autolabel.field.ground import CROP, LANE

Image = NDArray[np.uint8]

PALETTE = {CROP: (60, 210, 60), LANE: (200, 60, 220)}
"""BGR overlay colour of each label id."""


def to_bgr8(image: NDArray[Any]) -> Image:
    """Return a decoded image as 8-bit BGR: grey is expanded, 16-bit scaled, alpha dropped."""
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    elif image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    if image.ndim == 2:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
    if image.shape[2] == 4:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGRA2BGR), dtype=np.uint8)
    return np.asarray(image, dtype=np.uint8)


def tint(image: Image, mask: NDArray[np.uint8], alpha: float = 0.45) -> Image:
    """Return `image` (BGR) with labelled pixels of `mask` (same size) tinted by class."""
    if mask.shape[:2] != image.shape[:2]:
        raise PreviewError(f"mask of size {mask.shape[:2]} does not fit image {image.shape[:2]}")
    out = np.array(image, dtype=np.uint8, copy=True)
    # Per label present, a table of the float32 blend of each byte value with the label's
    # colour (truncated, as the per-pixel blend did), applied with cv2.LUT to its pixels.
    counts = cv2.calcHist([np.ascontiguousarray(mask)], [0], None, [256], [0, 256]).ravel()
    values = np.arange(256, dtype=np.float32)[:, None]
    for label in (np.flatnonzero(counts[1:]) + 1).tolist():
        colour = np.asarray(PALETTE.get(label, (0, 0, 0)), dtype=np.float32)
        table = (values * (1 - alpha) + colour * alpha).astype(np.uint8).reshape(1, 256, 3)
        where = np.ascontiguousarray(mask == label).view(np.uint8)
        cv2.copyTo(cv2.LUT(np.ascontiguousarray(image), table), where, out)
    return out


def outline(image: Image, mask: NDArray[np.uint8], thickness: int = 2) -> Image:
    """Return `image` (BGR) unaltered but for the class boundaries of `mask`, drawn over it.

    Each crop and lane region gets a `thickness` px line along its inside edge in its
    `PALETTE` colour, so whether the labels sit on the plants stays visible (a tint hides it).
    """
    if mask.shape[:2] != image.shape[:2]:
        raise PreviewError(f"mask of size {mask.shape[:2]} does not fit image {image.shape[:2]}")
    out = image.copy()
    kernel = np.ones((2 * thickness + 1, 2 * thickness + 1), np.uint8)
    for label, colour in PALETTE.items():
        inside = (mask == label).view(np.uint8)
        edge = inside > cv2.erode(inside, kernel, borderType=cv2.BORDER_REPLICATE)
        out[edge] = colour
    return out
