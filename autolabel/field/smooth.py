"""Smoothing a surveyed centreline: a local quadratic fit along the row (LOESS).

An RTK survey puts each point a centimetre or two off the row, independently, and a map built
from the points as they are carries that zigzag into every crop edge (on the demo, 1 cm of
survey noise every 0.25 m costs the labels 0.02 of mean IoU with every pose exact). Rows are
planted smooth over metres, so each point is replaced by a weighted least-squares quadratic in
arc length through the points within `half` metres of it (tricube weights), for x and y alike:
a straight or circular row keeps its shape (on a 15 m radius a noise-free arc moves by 0.01 mm
with `half` 2 m, 0.1 mm with 4 m), the noise is averaged over the points in reach, and the
first and last points are fitted from one side, so a row keeps its length.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["smooth_line"]

F64 = NDArray[np.float64]
_MIN_POINTS = 4
"""Points with weight needed around a point for its quadratic; with fewer it stays as it is."""


def smooth_line(line: F64, half: float) -> F64:
    """Return a centreline (N, 2) (m) fitted locally over `half` m of arc either side.

    `half` <= 0 returns the line as it is. A point with fewer than `_MIN_POINTS` points
    (itself included) strictly within `half` m stays as surveyed: a sparse survey is kept.
    """
    xy = np.asarray(line, np.float64)
    if not half > 0 or len(xy) < _MIN_POINTS:
        return xy.copy()
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    lo = np.searchsorted(s, s - half, side="right")
    hi = np.searchsorted(s, s + half, side="left")
    width = int((hi - lo).max())
    # Each point's neighbours as a padded (N, width) block of indices; padding weighs 0.
    k = lo[:, None] + np.arange(width)
    valid = k < hi[:, None]
    k = np.minimum(k, len(xy) - 1)
    t = (s[k] - s[:, None]) / half
    w = np.where(valid, (1.0 - np.minimum(np.abs(t), 1.0) ** 3) ** 3, 0.0)
    # Normal equations of the weighted fit a + b t + c t^2, t scaled by `half` (well posed).
    powers = t[:, :, None] ** np.arange(5)
    moments = np.einsum("nk,nkp->np", w, powers)
    normal = moments[:, [[0, 1, 2], [1, 2, 3], [2, 3, 4]]]
    rhs = np.einsum("nk,nkp,nkd->npd", w, powers[:, :, :3], xy[k])
    enough = (w > 0).sum(axis=1) >= _MIN_POINTS
    out = xy.copy()
    if enough.any():
        fitted = np.linalg.solve(normal[enough], rhs[enough])
        out[enough] = fitted[:, 0, :]
    return out
