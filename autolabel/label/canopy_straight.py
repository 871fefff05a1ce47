"""The exact first canopy a ray meets over straight rows (`autolabel.label.canopy`).

In the row frame a ray's lateral position is linear in t, so the first crop edge after the
canopy's top is one division; with heights per row, one per height over the few rows next
to the ray's track. Every row of the field stands (those beyond the labelled ones, and
beyond the look-ahead, hide what lies behind them as background).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import BACKGROUND, CROP, LANE, Labels, StraightRows
from autolabel.field.newton import compile_kernel

Floats = NDArray[np.floating]


def straight(
    rows: StraightRows,
    ox: float,
    oy: float,
    rx: Floats,
    ry: Floats,
    rz: Floats,
    hits: tuple[Floats, Floats] | tuple[float, float],
) -> Labels:
    """The exact first canopy met over straight rows (every row of the field stands).

    In the rays' precision (float32): the row frame's lateral offsets are metres, so a
    float32 lateral position is within a micrometre; x is compared relative to the camera.
    One compiled pass over the rays (`_straight_pass`), from where they meet the layer:
    `hits` (t_top, t_g) as a terrain's kernel solved them (`Terrain.intersect_lifted`, the
    top and the ground), tidied as `layer_tops` tidies them; or, on the plane, the camera's
    heights (m) above the top and above the ground, which each ray's z turns into its t.
    """
    f = rx.dtype.type
    s = rows.lane_spacing
    half = 0.5 * rows.crop_width / s  # in units of the spacing
    w, k = 0.5 * rows.crop_width, rows.rows_each_side
    top, ground = hits
    plane = isinstance(top, float)
    # On the plane the kernel divides the heights by each ray's z (its t_top, t_g: unused).
    heights = (-float(top), -float(ground)) if plane else (0.0, 0.0)
    t_top, t_g = (rz, rz) if plane else (top, ground)
    par = [ox, oy, 1.0 / s, oy / s, half, s, -ox, rows.extent - ox, k * s + w, k * s, w / s]
    par += [rows.extent, k, *heights, 0.0, 1.0, np.nan, np.inf]
    out = np.empty(len(rx), np.uint8)
    _compiled()(rx, ry, rz, t_top, t_g, plane, np.array(par, f), out)
    return out


def _straight_pass(
    rx: Floats,
    ry: Floats,
    rz: Floats,
    t_top: Floats,
    t_g: Floats,
    plane: bool,
    k: Floats,
    out: Labels,
) -> None:
    """The kernel of `straight`: per ray, its ground point's label, then the canopy met first.

    Operation for operation the whole-array form's (`layer_tops`, `label_rows` and the
    canopy's crossing), in the rays' type, so the labels are the same to the bit.
    """
    ox, oy, inv_s, oy_s, half, s, x_lo, x_hi = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7]
    inside_y, lane_y, crop_y, extent, n, h_top, h = k[8], k[9], k[10], k[11], k[12], k[13], k[14]
    zero, one, nan, inf = k[15], k[16], k[17], k[18]
    for i in range(len(rx)):
        xi, yi = rx[i], ry[i]
        if plane:
            zi = rz[i]  # read only here: a terrain's hits are given
            top = h_top / zi if zi < zero else nan
            g = h / zi if zi < zero else nan
        else:
            # A ray that meets the ground went through the top first (the camera is above
            # it); one that meets the top but not the ground within the span stays in the layer.
            top, g = t_top[i], t_g[i]
            top = top if (math.isfinite(top) and not top > g) else g
            g = inf if (math.isfinite(top) and math.isnan(g)) else g
        # The ground point's label, if no canopy is met (`label_rows`).
        gx = xi * g + ox if math.isfinite(g) else nan
        gy = abs(yi * g + oy) if math.isfinite(g) else nan
        ahead = gx >= zero and gx <= extent
        u = gy * inv_s
        crop = abs(u - np.rint(u)) <= crop_y
        ground = CROP if (gy <= inside_y and crop and ahead) else BACKGROUND
        ground = LANE if (gy < lane_y and not crop and ahead) else ground
        # The canopy: on top of strip m, or off it in the gap between rows m and m + 1:
        # moving left meets m + 1's near edge at (m + 1) - half, moving right m's at m + half.
        ya = top * yi * inv_s + oy_s
        strip = np.rint(ya)
        on_top = abs(ya - strip) <= half
        left = yi > zero
        gap = np.floor(ya) + (one if left else zero)
        edge = gap - half if left else gap + half
        t_hit = top if on_top else top + (edge - ya) * s / yi
        strip = strip if on_top else gap
        meets = math.isfinite(t_hit) and t_hit <= g
        x = t_hit * xi
        labelled = abs(strip) <= n and x >= x_lo and x <= x_hi
        out[i] = (CROP if labelled else BACKGROUND) if meets else ground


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


@functools.cache
def _compiled() -> Any:
    """Return `_straight_pass` compiled (`autolabel.field.newton.compile_kernel`)."""
    return compile_kernel(_straight_pass)
