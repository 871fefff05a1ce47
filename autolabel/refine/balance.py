"""The balance of crop evidence about each row's centreline: a mount score widths cannot move.

The agreement over a fixed support (`agreement.agreement`) changes with how much of the
support each class's core takes, so a mount that makes the rows look wider or narrower (a
height or pitch error) gains or loses by that alone: on the demo it favours a mount about
5 mm too low even with the true masks as evidence (docs/refine.md). The balance does not:
for each crop band under a candidate mount, the crop evidence e on the half of the band to
the left of its centreline minus that on the half to the right, over both, each block
weighted by its ground area,

    balance = (sum_left(a e) - sum_right(a e)) / (sum_left(a e) + sum_right(a e))

grouped by row (numbered outward from the base) and range band, summed over all frames. It
is zero at the true mount for any plant cover symmetric about the row, whatever its width;
a height error moves the rows on the two sides apart (balances of opposite sign), a pitch
error does so by range. The calibration drives the balances to zero by Gauss-Newton.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autolabel.field.ground import CROP
from autolabel.field.maplabel import FINE, RasterLabeller
from autolabel.field.terrain import Terrain
from autolabel.refine.agreement import level_points
from autolabel.transform import Rigid

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

RANGES = (0.0, 1.0, 2.0, 3.5, 5.5)
"""Edges (m ahead of the base) of the range bands the balances are grouped by."""
MAX_ROW = 20
"""Rows numbered on each side of the base (farther ones share the last number)."""
ROWS = 2 * MAX_ROW + 1


def row_numbers(centre_y: F64, spacing: float) -> NDArray[np.int64]:
    """Return row numbers of crop bands from the lateral position (m, left +) of their centre.

    0 within a quarter of the spacing of the base, else 1, 2, ... outward on the left and
    -1, -2, ... on the right: the same physical row keeps its number while the base weaves
    about a row or a lane.
    """
    q = 0.25 * spacing
    out = np.sign(centre_y) * (1 + np.floor((np.abs(centre_y) - q) / spacing))
    out = np.where(np.abs(centre_y) < q, 0.0, out)
    return np.clip(out, -MAX_ROW, MAX_ROW).astype(np.int64)


def half_rows(labeller: RasterLabeller, spacing: float) -> RasterLabeller:
    """Return a raster of the crop bands' cells coded by row and half, 0 elsewhere.

    Code 1 + 2 (row + MAX_ROW) + (1 on the half left of the centreline, 0 right). The halves
    split each band across the raster's y axis (the base's left), at its midpoint; cells on
    the midpoint are 0. Edge cells count as background, as in `fast_labeller`.

    A map raster with a `FINE` drawing is split on every other cell of it (cells of half the
    raster's), so the midpoints are placed to a quarter of its cells: the balance changes sign
    there, and the raster's 1 cm cells placed them only to 5 mm, which a mount roll of 0.3 deg
    moves the rows by (the search followed those steps by up to 0.5 deg; docs/refine.md).
    """
    grid, res, x0, y0 = labeller.grid, labeller.resolution, labeller.x0, labeller.y0
    if labeller.fine is not None:
        step = max(1, FINE // 2)
        fine = res / FINE
        # Cell (i, j) of the subsample is centred on fine cell (step i + step / 2, ...).
        grid, res = labeller.fine[step // 2 :: step, step // 2 :: step], step * fine
        shift = (step // 2 + 0.5) * fine - 0.5 * res
        x0, y0 = x0 + shift, y0 + shift
    crop = grid == CROP
    h = crop.shape[0]
    i = np.arange(h)[:, None]
    below = np.maximum.accumulate(np.where(~crop, i, -1), axis=0)
    above = np.flip(np.minimum.accumulate(np.flip(np.where(~crop, i, h), 0), axis=0), 0)
    d_lo, d_hi = i - below, above - i
    centre = y0 + (i + 0.5) * res + 0.5 * (d_hi - d_lo) * res
    row = row_numbers(np.broadcast_to(centre, crop.shape).astype(np.float64), spacing)
    code = 1 + 2 * (row + MAX_ROW) + (d_lo > d_hi)
    keep = crop & (d_lo != d_hi)
    codes = np.where(keep, code, 0).astype(np.uint8)
    return RasterLabeller(codes, x0, y0, res, labeller.yaw, labeller.origin)


def ground_areas(points: F64, shape: tuple[int, int], index: NDArray[np.intp]) -> F64:
    """Return the ground area (m^2) of the blocks at `index` from their neighbours' hits.

    `points` (N, 2) are the ground hits of the blocks at `index` (flat, in a coarse image of
    `shape`); a block's area is the cross product of its central differences. Blocks with a
    neighbour missing or off the ground get 0.
    """
    ch, cw = shape
    full = np.full((ch + 2, cw + 2, 2), np.nan)
    iy, ix = np.divmod(index, cw)
    full[iy + 1, ix + 1] = points
    du = 0.5 * (full[iy + 1, ix + 2] - full[iy + 1, ix])
    dv = 0.5 * (full[iy + 2, ix + 1] - full[iy, ix + 1])
    area = np.abs(du[:, 0] * dv[:, 1] - du[:, 1] * dv[:, 0])
    return np.where(np.isfinite(area), area, 0.0)


@dataclass(frozen=True, eq=False)
class BalanceFrame:
    """One frame's blocks for the balance: every block whose ray meets the map's raster."""

    pixels: NDArray[np.intp]
    """Flat coarse-image index of the blocks."""
    rays: F32
    """(N, 3) their optical-frame rays."""
    weights: F32
    """(N,) their ground area at the reference mount, m^2."""
    bands: NDArray[np.intp]
    """(N,) their range band at the reference mount (-1: outside `RANGES`)."""
    halves: RasterLabeller


def balance_frame(
    labeller: RasterLabeller,
    spacing: float,
    rays: F64,
    index: NDArray[np.intp],
    shape: tuple[int, int],
    T_ground_camera: Rigid,
    T_ground_level: Rigid,
    terrain: Terrain | None = None,
) -> BalanceFrame:
    """Return a frame's balance blocks, placed by the reference camera pose in the ground.

    `terrain`: the ground surface in the ground frame (None: the plane z = 0).
    """
    xy = level_points(rays, T_ground_camera, terrain)
    area = ground_areas(xy, shape, index)
    h, w = labeller.grid.shape
    c, s = np.cos(labeller.yaw), np.sin(labeller.yaw)
    with np.errstate(invalid="ignore"):
        u = (c * xy[:, 0] + s * xy[:, 1] - labeller.x0) / labeller.resolution
        v = (c * xy[:, 1] - s * xy[:, 0] - labeller.y0) / labeller.resolution
        keep = (u >= 1) & (v >= 1) & (u < w - 1) & (v < h - 1) & (area > 0)
    level = T_ground_level.inverse().apply(np.c_[xy[keep], np.zeros(int(keep.sum()))])
    bands = np.digitize(level[:, 0], RANGES) - 1
    bands = np.where(bands >= len(RANGES) - 1, -1, bands)
    return BalanceFrame(
        index[keep],
        rays[keep].astype(np.float32),
        area[keep].astype(np.float32),
        bands.astype(np.intp),
        half_rows(labeller, spacing),
    )


def balance_sums(codes: NDArray[np.uint8], evidence: F32, frame: BalanceFrame) -> tuple[F64, F64]:
    """Return (M, G) signed and total area-weighted evidence per group of M candidates' codes.

    A group is a row and a range band (`ROWS` x len(RANGES) - 1).
    """
    nb = len(RANGES) - 1
    groups = ROWS * nb
    c = codes.astype(np.intp)
    ok = (c > 0) & (frame.bands >= 0)[None]
    g = np.where(ok, ((c - 1) // 2) * nb + frame.bands[None], 0)
    sign = np.where((c - 1) % 2 == 1, 1.0, -1.0)
    mass = (frame.weights * evidence).astype(np.float64)
    m = len(codes)
    flat = (np.arange(m)[:, None] * groups + g)[ok]
    w = np.broadcast_to(mass, codes.shape)[ok]
    total = np.bincount(flat, w, minlength=m * groups).reshape(m, groups)
    signed = np.bincount(flat, (w * sign[ok]), minlength=m * groups).reshape(m, groups)
    return signed.astype(np.float64), total.astype(np.float64)


def gauss_newton_step(
    unit: F64, signed: F64, total: F64, target: F64 | None = None, limit: float = 2.0
) -> F64:
    """Return the step (design units) that zeroes the groups' balances, mass-weighted.

    `signed` and `total` (M, G) are the summed groups at the M design points `unit` (M, p).
    A linear model of each group's balance over the design is solved for its least-squares
    zero; the step is clipped to `limit` design half-widths. `target` (M, G): balances the
    groups should have at each design point instead of zero (a standing canopy's own).
    """
    ok = total[0] > 0
    b = signed[:, ok] / np.maximum(total[:, ok], 1e-300)
    if target is not None:
        b = b - target[:, ok]
    x = np.hstack([np.ones((len(unit), 1)), unit])
    coef = np.linalg.lstsq(x, b, rcond=None)[0]
    b0, jac = coef[0], coef[1:].T
    sw = np.sqrt(total[0, ok] / total[0, ok].sum())
    step = np.linalg.lstsq(jac * sw[:, None], -b0 * sw, rcond=None)[0]
    return np.asarray(np.clip(step, -limit, limit), dtype=np.float64)
