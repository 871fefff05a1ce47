"""The one protocol every camera model follows, vectorised over whole arrays."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

Pixels = NDArray[np.float64]
"""(N, 2) pixel coordinates (u, v) = (column, row); integers are pixel centres."""

Rays = NDArray[np.float64]
"""(N, 3) unit direction vectors in the camera optical frame (x right, y down, z forward)."""


@runtime_checkable
class CameraModel(Protocol):
    """A calibrated camera: pixels to rays and back, whole arrays at a time.

    `pixel_to_ray` returns NaN rows for pixels the lens does not image (outside the image
    circle); `ray_to_pixel` returns NaN rows for rays that are not imaged (outside the field
    of view, behind a pinhole, or landing outside the image).
    """

    @property
    def width(self) -> int:
        """Image width in pixels (columns)."""
        ...

    @property
    def height(self) -> int:
        """Image height in pixels (rows)."""
        ...

    def pixel_to_ray(self, uv: Pixels) -> Rays:
        """Return unit rays (N, 3) for pixels (N, 2); NaN where the lens does not image."""
        ...

    def ray_to_pixel(self, rays: Rays) -> Pixels:
        """Return pixels (N, 2) for rays (N, 3) of any length; NaN where not imaged."""
        ...


def pixel_grid(width: int, height: int) -> Pixels:
    """Return the (height * width, 2) pixel centres (u, v) of an image in row-major order."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([u.ravel(), v.ravel()], axis=1)


def check_points(a: NDArray[np.float64], dim: int, what: str) -> NDArray[np.float64]:
    """Return `a` as float64 of shape (N, dim), raising ValueError for any other shape."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{what} must have shape (N, {dim}), got {arr.shape}")
    return arr
