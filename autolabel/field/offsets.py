"""Ground points given as float32 offsets from a camera, for the raster labellers' lookups.

The projector hands a raster labeller its frame's ground points as offsets (dx, dy) from the
camera. A level camera's offsets are its stored footprint (a, b) turned by one rotation, so
`LevelOffsets` keeps them in that form: a lookup's grid coordinates are affine in (a, b) as
they are in (dx, dy), so the full offsets are never formed, only those of the few points the
exact test needs, with the projector's own float32 operations (the same values, bit for bit).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["LevelOffsets", "Offsets"]

F32 = NDArray[np.float32]
Index = NDArray[np.intp]


@dataclass(frozen=True, slots=True)
class Offsets:
    """Float32 ground offsets (N,) from a camera, in the ground frame's axes (m)."""

    dx: F32
    dy: F32

    def affine(self, p: float, q: float, r: float) -> F32:
        """Return `p dx + q dy + r` (N,) in float32."""
        return np.asarray(cv2.addWeighted(self.dx, p, self.dy, q, r), np.float32).reshape(-1)

    @property
    def size(self) -> int:
        """How many points these are."""
        return len(self.dx)

    def part(self, a: int, b: int) -> Offsets:
        """Return points a to b (views, not copies)."""
        return Offsets(self.dx[a:b], self.dy[a:b])

    def take(self, index: Index) -> tuple[F32, F32]:
        """Return the offsets (dx, dy) of the points `index`."""
        return self.dx[index], self.dy[index]


@dataclass(frozen=True, slots=True)
class LevelOffsets:
    """A level camera's offsets: `dx = a c - b s`, `dy = a s + b c`, each step in float32.

    `a`, `b` (N,) are the footprint per metre of camera height in the reference frame; `c`,
    `s` the float32 scalars of the frame's rotation times the height (`Projector._level`).
    """

    a: F32
    b: F32
    c: np.float32
    s: np.float32

    def affine(self, p: float, q: float, r: float) -> F32:
        """Return `p dx + q dy + r` (N,) in float32, straight from the footprint."""
        c, s = float(self.c), float(self.s)
        out = cv2.addWeighted(self.a, p * c + q * s, self.b, q * c - p * s, r)
        return np.asarray(out, np.float32).reshape(-1)

    @property
    def size(self) -> int:
        """How many points these are."""
        return len(self.a)

    def part(self, a: int, b: int) -> LevelOffsets:
        """Return points a to b (views, not copies)."""
        return LevelOffsets(self.a[a:b], self.b[a:b], self.c, self.s)

    def take(self, index: Index) -> tuple[F32, F32]:
        """Return the offsets (dx, dy) of the points `index`, as the projector forms them."""
        a, b = self.a[index], self.b[index]
        return a * self.c - b * self.s, a * self.s + b * self.c
