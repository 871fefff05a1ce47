"""Work arrays kept between frames (`Scratch`): full-size outputs not allocated anew each frame."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray


class Scratch:
    """Work arrays reused by name, so repeated frames do not allocate their outputs anew.

    A frame's arrays are megabytes; allocated each frame, the allocator may give them back to
    the system between frames and every page faults in again (in the project stage, 6,700-9,500
    minor faults a terrain frame before). Not thread-safe: one per projector.
    """

    def __init__(self) -> None:
        self._arrays: dict[str, NDArray[Any]] = {}

    def take(self, name: str, like: NDArray[Any], dtype: Any = None) -> NDArray[Any]:
        """Return the (uninitialised) array `name` of `like`'s length and dtype (or `dtype`)."""
        kind = np.dtype(like.dtype if dtype is None else dtype)
        n = len(like)
        held = self._arrays.get(name)
        if held is None or held.dtype != kind or len(held) < n:
            held = self._arrays[name] = np.empty(n, kind)
        return held[:n]

    def take2(self, name: str, rows: int, like: NDArray[Any]) -> NDArray[Any]:
        """Return the (uninitialised) (rows, len(like)) array `name` of `like`'s dtype."""
        n = len(like)
        held = self._arrays.get(name)
        if held is None or held.dtype != like.dtype or held.size < rows * n:
            held = self._arrays[name] = np.empty(rows * n, like.dtype)
        return held[: rows * n].reshape(rows, n)
