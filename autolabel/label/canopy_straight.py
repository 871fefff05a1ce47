"""The exact first canopy a ray meets over straight rows (`autolabel.label.canopy`).

In the row frame a ray's lateral position is linear in t, so the first crop edge after the
canopy's top is one division; with heights per row, one per height over the few rows next
to the ray's track. Every row of the field stands (those beyond the labelled ones, and
beyond the look-ahead, hide what lies behind them as background).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import BACKGROUND, CROP, Labels, StraightRows, label_rows

Floats = NDArray[np.floating]


def straight(
    rows: StraightRows, ox: float, oy: float, rx: Floats, ry: Floats, t_top: Floats, t_g: Floats
) -> Labels:
    """The exact first canopy met over straight rows (every row of the field stands).

    In the rays' precision (float32): the row frame's lateral offsets are metres, so a
    float32 lateral position is within a micrometre; x is compared relative to the camera.
    """
    f = rx.dtype.type
    s = rows.lane_spacing
    half = 0.5 * rows.crop_width / s  # in units of the spacing
    n = len(rx)
    ground = np.empty(n, np.uint8)
    with np.errstate(invalid="ignore"):
        # The ground point's label (no canopy met): the labeller's, in place on copies.
        gx, gy = rx * t_g, ry * t_g
        gx += f(ox)
        gy += f(oy)
        gx[~np.isfinite(t_g)] = np.nan
        ground[:] = label_rows(rows, gx, gy, np.empty_like(gx), _bools(n))
        ya = t_top * ry
        ya *= f(1.0 / s)
        ya += f(oy / s)
        strip = np.rint(ya)
        on_top = np.abs(ya - strip) <= f(half)
        # Off the top: the gap between rows m and m + 1; moving left meets m + 1's near
        # edge at (m + 1) - half, moving right m's at m + half.
        left = ry > 0
        off = ~on_top
        gap = np.floor(ya[off]) + left[off]
        strip[off] = gap
        edge = np.where(left[off], gap - f(half), gap + f(half))
        t_hit = t_top.copy()
        t_hit[off] += (edge - ya[off]) * f(s) / ry[off]
    meets = np.isfinite(t_hit) & (t_hit <= t_g)
    x = t_hit * rx
    labelled = (np.abs(strip) <= rows.rows_each_side) & (x >= f(-ox)) & (x <= f(rows.extent - ox))
    labelled &= meets
    out = ground
    out[meets] = BACKGROUND
    out[labelled] = CROP
    return out


def straight_rows(
    rows: StraightRows,
    ox: float,
    oy: float,
    rx: Floats,
    ry: Floats,
    t_g: Floats,
    tops: list[Floats],
    levels: tuple[int, ...],
) -> Labels:
    """The exact first canopy met over straight rows of differing heights.

    Per height: the first row of that height the ray's track enters after that height's t_top
    (on top, or through the near edge of one of the next rows: the listed rows are the
    2n + 1 around the rows' origin, so within 2n + 2 rows the track reaches one of every
    height); the first of those over all heights is the one met.
    """
    f = rx.dtype.type
    s, n = rows.lane_spacing, rows.rows_each_side
    half = 0.5 * rows.crop_width / s
    table = np.zeros(2 * n + 1, np.intp)
    table[:] = levels
    best = np.full(len(rx), np.inf, rx.dtype)
    strip = np.full(len(rx), np.nan, rx.dtype)
    step = np.where(ry > 0, f(1.0), f(-1.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        for j, t_top in enumerate(tops):
            ya = t_top * ry
            ya *= f(1.0 / s)
            ya += f(oy / s)
            near = np.rint(ya)
            on_top = np.abs(ya - near) <= f(half)
            # Off the top: the first row ahead in the track's lateral direction.
            first = np.where(on_top, near, np.floor(ya) + (ry > 0))
            for i in range(2 * n + 3):
                m = first + step * f(i)
                edge = m - step * f(half)
                t = t_top + (edge - ya) * f(s) / ry
                t = np.where(on_top & (i == 0), t_top, t)
                k = np.clip(np.nan_to_num(m + n), 0, 2 * n).astype(np.intp)
                mine = np.where(np.abs(m) <= n, table[k] == j, j == 0)
                take = mine & np.isfinite(t) & (t <= t_g) & (t < best)
                best[take] = t[take]
                strip[take] = m[take]
    ground = rows.label(np.column_stack([ox + t_g * rx, oy + t_g * ry]).astype(np.float64))
    meets = np.isfinite(best)
    x = best * rx
    labelled = (np.abs(strip) <= n) & (x >= f(-ox)) & (x <= f(rows.extent - ox)) & meets
    ground[meets] = BACKGROUND
    ground[labelled] = CROP
    return ground


def _bools(n: int) -> list[NDArray[np.bool_]]:
    """Return the five work buffers `label_rows` takes."""
    return [np.empty(n, dtype=np.bool_) for _ in range(5)]
