"""Compiled passes (numba) over a canopy frame's candidate rays: turned, and labels put.

`Projector._tilted_rays` forms each ground-frame component of the candidate rays as three
products summed left to right in the rays' type (five whole-array passes a component);
`rotate` does the same per ray in registers, one pass over the rays: the same operations,
so the same bits (numba contracts no multiply-add unless asked). `put` writes the rays'
labels to their pixels, as numpy's fancy assignment does, in a third of its time. Cached on
disk as the terrain's kernel (`autolabel.field.newton`).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autolabel.field.newton import compile_kernel

Floats = NDArray[np.floating]


def rotate(
    rays: tuple[Floats, Floats, Floats], rotation: NDArray[np.float64], out: tuple[Floats, ...]
) -> None:
    """Fill `out` (x, y, z) with `rotation` (3, 3) times the rays (x, y, z), in their type."""
    x = rays[0]
    _compiled()[0](*rays, np.asarray(rotation).astype(x.dtype).ravel(), *out)


def put(mask: NDArray[np.uint8], index: NDArray[np.integer], labels: NDArray[np.uint8]) -> None:
    """Set ``mask.reshape(-1)[index] = labels`` (`mask` C-contiguous, indices in range)."""
    _compiled()[1](mask.reshape(-1), index, labels)


def _put_pass(
    flat: NDArray[np.uint8], index: NDArray[np.integer], labels: NDArray[np.uint8]
) -> None:
    """The kernel of `put`."""
    for i in range(len(index)):
        flat[index[i]] = labels[i]


def _rotate_pass(
    x: Floats, y: Floats, z: Floats, r: Floats, dx: Floats, dy: Floats, dz: Floats
) -> None:
    """The kernel of `rotate`: per ray, the rotation's rows times it, summed left to right."""
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]
    for i in range(len(x)):
        xi, yi, zi = x[i], y[i], z[i]
        dx[i] = xi * r0 + yi * r1 + zi * r2
        dy[i] = xi * r3 + yi * r4 + zi * r5
        dz[i] = xi * r6 + yi * r7 + zi * r8


@functools.cache
def _compiled() -> tuple[Any, Any]:
    """Return the kernels compiled (`autolabel.field.newton.compile_kernel`)."""
    return compile_kernel(_rotate_pass), compile_kernel(_put_pass)
