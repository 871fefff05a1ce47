"""Standing crop: a pixel whose ray meets a crop row's volume before the ground is that row's.

Crop rows of height H are the crop regions raised H above the ground (on a `Terrain`, H above
it). A ray enters that layer where it meets the raised surface (t_top) and leaves it at the
ground (t_g). Between the two it is inside a row's canopy wherever its (x, y) is inside a
crop region: the first such point is where it meets the canopy (at t_top: the top; later: a
side), and the pixel is crop of that row, or background when that row is not labelled
(beyond the rows labelled, or outside the look-ahead). A ray that crosses no crop region in
the layer labels as its ground point.

For straight rows (`StraightRows`, in their row frame) the first crossing is exact: the
ray's lateral position is linear in t, so the first crop edge after t_top is one division.
Any other labeller (the curved map) is asked at `SAMPLES` points spread over the ray's
stretch in the layer, the first crop among them counting; it knows only the rows it labels,
so the canopies of rows beyond them do not hide anything.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import (
    BACKGROUND,
    CROP,
    GroundLabeller,
    Labels,
    StraightRows,
    label_rows,
)
from autolabel.field.newton import Scratch
from autolabel.field.terrain import Terrain

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Floats = NDArray[np.floating]

FAR = 1000.0
"""Beyond this distance (m) of the camera from the rows' origin, straight rows go float64."""
SAMPLES = 12
"""Points of a ray's stretch in the canopy layer a generic labeller is asked about."""


def layer_hits(
    origin: F64,
    rx: F32,
    ry: F32,
    rz: F32,
    terrain: Terrain | None,
    canopy: float,
    scratch: Scratch | None = None,
) -> tuple[F32, F32]:
    """Return (t_top, t_g): where each ray meets the canopy's top surface and the ground."""
    f = rx.dtype.type
    h = float(origin[2])
    if terrain is None:
        with np.errstate(invalid="ignore", divide="ignore"):
            down = rz < 0
            t_g = np.where(down, f(-h) / rz, f(np.nan))
            t_top = np.where(down, f(-(h - canopy)) / rz, f(np.nan))
        return t_top.astype(rx.dtype), t_g.astype(rx.dtype)
    t_g, t_top = terrain.intersect_lifted(origin, rx, ry, rz, (0.0, canopy), scratch)
    # A ray that meets the ground went through the top first (the camera is above it); one
    # that meets the top but not the ground within the span stays in the layer past it.
    t_top = np.where(np.isfinite(t_top) & ~(t_top > t_g), t_top, t_g)
    t_g = np.where(np.isfinite(t_top) & np.isnan(t_g), f(np.inf), t_g)
    return t_top, t_g


def canopy_labels(
    labeller: GroundLabeller,
    origin: F64,
    rx: F32,
    ry: F32,
    rz: F32,
    terrain: Terrain | None,
    canopy: float,
    scratch: Scratch | None = None,
) -> Labels:
    """Return the label of each ray over crop rows standing `canopy` m high (see module).

    `scratch`: the terrain's work arrays to reuse (`Terrain.intersect`).
    """
    t_top, t_g = layer_hits(origin, rx, ry, rz, terrain, canopy, scratch)
    ox, oy = float(origin[0]), float(origin[1])
    f = rx.dtype.type
    with np.errstate(invalid="ignore"):
        if isinstance(labeller, StraightRows):
            arrays: list[Floats] = [rx, ry, t_top, t_g]
            if max(abs(ox), abs(oy)) > FAR:  # far from the rows' origin: float64
                arrays = [a.astype(np.float64) for a in arrays]
            return _straight(labeller, ox, oy, *arrays)
        xy = np.empty((len(rx), 2))
        xy[:, 0] = ox + np.where(np.isfinite(t_g), t_g, np.nan) * rx
        xy[:, 1] = oy + np.where(np.isfinite(t_g), t_g, np.nan) * ry
        ground = np.asarray(labeller.label(xy), dtype=np.uint8)
        out = ground.copy()
        hit = np.zeros(len(rx), dtype=np.bool_)
        end = np.minimum(t_g, t_top + f(20.0))  # beyond the span: 20 m of the layer at most
        for k in range(SAMPLES):
            t = t_top + (end - t_top) * f(k / SAMPLES)
            xy[:, 0] = ox + t * rx
            xy[:, 1] = oy + t * ry
            crop = (np.asarray(labeller.label(xy)) == CROP) & ~hit
            out[crop] = CROP
            hit |= crop
    return out


def _straight(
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


def _bools(n: int) -> list[NDArray[np.bool_]]:
    """Return the five work buffers `label_rows` takes."""
    return [np.empty(n, dtype=np.bool_) for _ in range(5)]
