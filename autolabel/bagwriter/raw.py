"""Raw image layouts: a BGR picture as each sensor_msgs/Image encoding stores it."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["encode_raw"]


def encode_raw(bgr: ArrayLike, encoding: str) -> NDArray[Any]:
    """Return a BGR (or BGR 16-bit, or grey) image laid out as `encoding` stores it.

    The inverse of decoding for tests and synthetic recordings: colour orders swap, bayer
    patterns sample one channel per pixel, YUV encodings use the BT.601 limited-range formulas
    (written out here, not OpenCV's, so decoding is checked independently). nv12/nv21
    return (1.5 H, W) arrays.
    """
    img = np.asarray(bgr)
    grey = img if img.ndim == 2 else None
    if encoding in {"mono8", "mono16"}:
        out = grey if grey is not None else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        return out.astype(np.uint16 if encoding == "mono16" else np.uint8)
    if img.ndim != 3:
        raise ValueError(f"{encoding} needs a colour (H, W, 3) image")
    b, g, r = img[..., 0], img[..., 1], img[..., 2]
    if encoding in {"bgr8", "bgr16"}:
        return img.copy()
    if encoding in {"rgb8", "rgb16"}:
        return img[..., ::-1].copy()
    alpha = np.full_like(b, np.iinfo(img.dtype).max)
    if encoding in {"bgra8", "bgra16"}:
        return np.dstack([b, g, r, alpha])
    if encoding in {"rgba8", "rgba16"}:
        return np.dstack([r, g, b, alpha])
    if encoding.startswith("bayer_"):
        pattern = encoding[6:10]
        channel = {"r": r, "g": g, "b": b}
        out = np.empty(img.shape[:2], dtype=img.dtype)
        for i, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
            out[dy::2, dx::2] = channel[pattern[i]][dy::2, dx::2]
        return out
    if img.dtype != np.uint8:
        raise ValueError(f"{encoding} is an 8-bit encoding")
    # BT.601 limited range (Y in 16..235), the variant camera drivers emit for YUV 4:2:x.
    f = img.astype(np.float64) / 255.0
    y = 16 + 65.481 * f[..., 2] + 128.553 * f[..., 1] + 24.966 * f[..., 0]
    u = 128 - 37.797 * f[..., 2] - 74.203 * f[..., 1] + 112.0 * f[..., 0]
    v = 128 + 112.0 * f[..., 2] - 93.786 * f[..., 1] - 18.214 * f[..., 0]

    def u8(a: NDArray[np.float64]) -> NDArray[np.uint8]:
        return np.clip(np.rint(a), 0, 255).astype(np.uint8)

    if encoding in {"uyvy", "yuv422", "yuyv", "yuv422_yuy2"}:
        u2 = (u[:, 0::2] + u[:, 1::2]) / 2
        v2 = (v[:, 0::2] + v[:, 1::2]) / 2
        chroma = np.empty(y.shape)
        chroma[:, 0::2], chroma[:, 1::2] = u2, v2
        first, second = (chroma, y) if encoding in {"uyvy", "yuv422"} else (y, chroma)
        return np.dstack([u8(first), u8(second)])
    if encoding in {"nv12", "nv21"}:
        h, w = y.shape
        u4 = u.reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))
        v4 = v.reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))
        uv = np.empty((h // 2, w))
        first, second = (u4, v4) if encoding == "nv12" else (v4, u4)
        uv[:, 0::2], uv[:, 1::2] = first, second
        return np.vstack([u8(y), u8(uv)])
    raise ValueError(f"encode_raw does not know encoding {encoding!r}")
