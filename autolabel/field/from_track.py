"""Crop-row centrelines from the robot's own RTK track, for fields that were never surveyed.

The papers' assumption when no survey exists: the robot drove straight and centred along each
row. The track is resampled every `step` metres of path, split into rows where it turns
tighter than `turn_radius` (the headland turns) or jumps, smoothed with a moving average over
`smooth` metres, and rows shorter than `min_length` dropped. A row driven twice is kept once:
a later or shorter pass is kept only where it lies more than half a lane spacing from the
rows already taken.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def split_track(
    x: F64,
    y: F64,
    *,
    step: float = 0.25,
    turn_radius: float = 8.0,
    min_length: float = 5.0,
    smooth: float = 2.0,
    max_jump: float = 5.0,
) -> list[F64]:
    """Return the straight-ish stretches of one track (local x, y in m, in time order).

    Each stretch is an (N, 2) polyline with a point every `step` m, smoothed over `smooth` m.
    """
    ok = np.isfinite(x) & np.isfinite(y)
    xy = np.column_stack([x[ok], y[ok]])
    if len(xy) < 2:
        return []
    d = np.hypot(*np.diff(xy, axis=0).T)
    out: list[F64] = []
    cuts = np.flatnonzero(d > max_jump) + 1
    for part in np.split(xy, cuts):
        out += _stretches(part, step, turn_radius, min_length, smooth)
    return out


def _stretches(
    xy: F64, step: float, turn_radius: float, min_length: float, smooth: float
) -> list[F64]:
    d = np.hypot(*np.diff(xy, axis=0).T)
    moving = np.concatenate([[True], d > 1e-3])
    xy = xy[moving]
    if len(xy) < 2:
        return []
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    if s[-1] < min_length:
        return []
    stations = np.arange(0.0, s[-1], step)
    path = np.column_stack([np.interp(stations, s, xy[:, 0]), np.interp(stations, s, xy[:, 1])])
    heading = np.unwrap(np.arctan2(*np.diff(path, axis=0).T[::-1]))
    heading = np.concatenate([heading, heading[-1:]])
    # Turn rate over +-1 m of path: a row curves gently, a headland turn does not.
    h = max(1, round(1.0 / step))
    lo = np.clip(np.arange(len(path)) - h, 0, len(path) - 1)
    hi = np.clip(np.arange(len(path)) + h, 0, len(path) - 1)
    rate = np.abs(heading[hi] - heading[lo]) / np.maximum((hi - lo) * step, step)
    straight = rate <= 1.0 / turn_radius
    edges = np.flatnonzero(np.diff(np.concatenate([[0], straight.astype(np.int8), [0]])))
    out = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if (b - a - 1) * step >= min_length:
            out.append(_smooth(path[a:b], max(1, round(0.5 * smooth / step))))
    return out


def _smooth(path: F64, half: int) -> F64:
    """Moving average with a window that shrinks symmetrically at the ends."""
    n = len(path)
    k = np.arange(n)
    w = np.minimum(np.minimum(k, n - 1 - k), half)
    c = np.vstack([np.zeros((1, 2)), np.cumsum(path, axis=0)])
    out: F64 = (c[k + w + 1] - c[k - w]) / (2 * w + 1)[:, None]
    return out


def dedupe(lines: Sequence[F64], spacing: float, min_length: float = 5.0) -> list[F64]:
    """Return the rows in their given order, without the stretches that repeat a longer row.

    Rows are taken longest first; each keeps only its parts further than half a lane spacing
    from the rows taken before it, and parts shorter than `min_length` are dropped.
    """
    kept: list[tuple[int, shapely.LineString]] = []
    order = sorted(range(len(lines)), key=lambda i: -shapely.LineString(lines[i]).length)
    for i in order:
        g = shapely.LineString(lines[i])
        if kept:
            zone = shapely.union_all(
                [shapely.buffer(k, 0.5 * spacing, cap_style="flat") for _, k in kept]
            )
            # A cut can land next to a vertex: drop the near-duplicate it leaves.
            g = shapely.remove_repeated_points(
                shapely.line_merge(shapely.difference(g, zone)), 0.01
            )
        for part in shapely.get_parts(g):
            if not part.is_empty and part.length >= min_length:
                kept.append((i, part))
    kept.sort(key=lambda item: item[0])
    return [shapely.get_coordinates(k) for _, k in kept]
