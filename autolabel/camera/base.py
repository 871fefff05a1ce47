"""The one protocol every camera model follows, vectorised over whole arrays."""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from autolabel.errors import CameraError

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

    def linear_intrinsics(self) -> LinearIntrinsics | None:
        """Return (fx, fy, cx, cy) when every pixel's ray is K^-1 (u, v, 1), else None.

        True of a distortion-free pinhole whose whole image is valid: its rays are linear in
        (u, v), so projection needs no table of rays (the fast path of `label.project`).
        """
        ...


class LinearIntrinsics(NamedTuple):
    """The intrinsics of a camera whose rays are K^-1 (u, v, 1): focal lengths and centre, px."""

    fx: float
    fy: float
    cx: float
    cy: float

    def ray_terms(
        self, R: NDArray[np.float64], width: int, height: int
    ) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """Return, per row of R, the column and row terms of R K^-1 (u, v, 1).

        Component i of the rotated, unnormalised ray of pixel (u, v) is `col[u] + row[v]` of
        the i-th pair: two 1-D arrays instead of an (H, W) rotation.
        """
        u = (np.arange(width, dtype=np.float64) - self.cx) / self.fx
        v = (np.arange(height, dtype=np.float64) - self.cy) / self.fy
        return [(r[0] * u + r[2], r[1] * v) for r in np.asarray(R, dtype=np.float64)]

    def rays(
        self,
        R: NDArray[np.float64],
        width: int,
        height: int,
        out: tuple[NDArray[np.float32], ...] | None = None,
    ) -> tuple[NDArray[np.float32], ...]:
        """Return the unnormalised rays R K^-1 (u, v, 1) of every pixel as three (H, W) arrays."""
        bufs = out or tuple(np.empty((height, width), np.float32) for _ in range(3))
        for (col, row), buf in zip(self.ray_terms(R, width, height), bufs, strict=True):
            np.add(row.astype(np.float32)[:, None], col.astype(np.float32)[None, :], out=buf)
        return bufs

    @lru_cache(maxsize=8)  # noqa: B019 - a few immutable view cameras per process
    def ray_norm(self, width: int, height: int) -> NDArray[np.float32]:
        """Return |K^-1 (u, v, 1)| of every pixel (H, W): the length of the unnormalised ray."""
        u = (np.arange(width) - self.cx) / self.fx
        v = (np.arange(height) - self.cy) / self.fy
        norm: NDArray[np.float32] = np.sqrt(v[:, None] ** 2 + u[None, :] ** 2 + 1.0).astype(
            np.float32
        )
        norm.flags.writeable = False
        return norm


def pixel_grid(width: int, height: int) -> Pixels:
    """Return the (height * width, 2) pixel centres (u, v) of an image in row-major order."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([u.ravel(), v.ravel()], axis=1)


def check_points(a: NDArray[np.float64], dim: int, what: str) -> NDArray[np.float64]:
    """Return `a` as float64 of shape (N, dim), raising CameraError for any other shape."""
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise CameraError(f"{what} must be numbers of shape (N, {dim}): {err}") from err
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise CameraError(f"{what} must have shape (N, {dim}), got {arr.shape}")
    return arr


def finite_numbers(values: Sequence[object], what: str) -> list[float]:
    """Return `values` as floats; any real number type (numpy's too) is accepted.

    Raises:
        CameraError: naming `what`, when one is not a finite real number.
    """
    if not all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in values):
        raise CameraError(f"{what} must be finite numbers, got {list(values)}")
    out = [float(x) for x in values]  # type: ignore[arg-type]
    if not all(math.isfinite(x) for x in out):
        raise CameraError(f"{what} must be finite numbers, got {out}")
    return out


def image_size(width: object, height: object) -> tuple[int, int]:
    """Return a camera's image size as ints, refusing sizes that are not positive whole numbers."""
    ok = all(
        isinstance(n, numbers.Real)
        and not isinstance(n, bool)
        and float(n).is_integer()
        and float(n) > 0
        for n in (width, height)
    )
    if not ok:
        raise CameraError(f"image size must be positive whole numbers, got {width}x{height}")
    return int(width), int(height)  # type: ignore[call-overload]


def ring_rays(angles: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """Return (len(angles), n + 1, 3) closed rings of unit rays at incidence `angles` (rad)."""
    phi = np.linspace(0.0, 2 * np.pi, n + 1)
    a = np.asarray(angles, dtype=np.float64)[:, None]
    return np.stack(
        [np.sin(a) * np.cos(phi), np.sin(a) * np.sin(phi), np.cos(a) * np.ones_like(phi)], axis=-1
    )


EDGE_SLACK = 1e-9
"""Pixels (px) and angles (rad) this close outside a bound still count as inside (rounding)."""

BLOCK = 1 << 14
"""Rows per block for whole-array work: cache-sized blocks run 2-3x faster than one pass."""


def outside_image(
    u: NDArray[np.float64], v: NDArray[np.float64], width: int, height: int
) -> NDArray[np.bool_]:
    """Return where pixels are NaN or outside [-0.5, width - 0.5] x [-0.5, height - 0.5]."""
    d = np.abs(u - (width - 1) / 2)
    bad = ~(d <= width / 2 + EDGE_SLACK)
    np.abs(v - (height - 1) / 2, out=d)
    bad |= ~(d <= height / 2 + EDGE_SLACK)
    return np.asarray(bad, dtype=np.bool_)


def blockwise(
    func: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    points: NDArray[np.float64],
    out_dim: int,
) -> NDArray[np.float64]:
    """Apply a vectorised row-wise `func` to `points` in blocks of `BLOCK` rows."""
    out = np.empty((len(points), out_dim))
    for i in range(0, len(points), BLOCK):
        out[i : i + BLOCK] = func(points[i : i + BLOCK])
    return out


def monotonic_limit(
    slope: Callable[[NDArray[np.float64]], NDArray[np.float64]], hi: float, floor: float, n: int
) -> float:
    """Return the first t in [0, hi] where `slope(t)` falls to `floor` (or `hi` if it never does).

    `slope` is sampled at `n` points and the crossing refined by bisection; NaN counts as below.
    """
    t = np.linspace(0.0, hi, n)
    bad = np.flatnonzero(~(slope(t) > floor))
    if bad.size == 0:
        return hi
    if bad[0] == 0:
        return 0.0
    lo_hi = np.array([t[bad[0] - 1], t[bad[0]]])
    for _ in range(60):  # bisection on one scalar, at construction only
        mid = lo_hi.mean()
        lo_hi[0 if slope(np.array([mid]))[0] > floor else 1] = mid
    return float(lo_hi[0])


@dataclass(frozen=True, eq=False)
class InverseTable:
    """The inverse x(y) of a monotonic y(x), tabulated at uniform nodes y in [0, hi].

    Both camera models invert a radial function (OcamCalib's rho of the incidence, a lens'
    distorted radius) this way: a table lookup that a fixed number of Newton steps then
    refines over the whole array. The arrays are read-only, since cameras are shared and used
    as cache keys.
    """

    values: NDArray[np.float64]
    """x at each node."""
    slope: NDArray[np.float64]
    """values[i + 1] - values[i] (0 at the last node)."""
    scale: float
    """Nodes per unit of y: node i sits at y = i / scale."""

    @classmethod
    def fit(
        cls, x: NDArray[np.float64], y: NDArray[np.float64], hi: float, size: int
    ) -> InverseTable:
        """Tabulate the inverse of dense samples y(x) (y increasing) at `size` nodes up to `hi`."""
        return cls.of(np.interp(cls.node_values(hi, size), y, x), hi)

    @classmethod
    def of(cls, values: NDArray[np.float64], hi: float) -> InverseTable:
        """Return the table of given node values over [0, hi]."""
        values = np.array(values, dtype=np.float64)
        slope = np.append(np.diff(values), 0.0)
        values.flags.writeable = False
        slope.flags.writeable = False
        return cls(values, slope, (len(values) - 1) / hi)

    @staticmethod
    def node_values(hi: float, size: int) -> NDArray[np.float64]:
        """Return the nodes' y: `size` uniform values over [0, hi]."""
        return np.linspace(0.0, hi, size)

    @property
    def nodes(self) -> NDArray[np.float64]:
        """The y of every node."""
        return self.node_values((len(self.values) - 1) / self.scale, len(self.values))

    def __call__(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Return x at `y` (>= 0; beyond the last node it is clamped) by linear interpolation."""
        t = y * self.scale
        np.minimum(t, len(self.values) - 1, out=t)
        i = t.astype(np.intp)
        np.minimum(i, len(self.values) - 2, out=i)
        t -= i
        x = self.slope[i]
        x *= t
        x += self.values[i]
        return x
