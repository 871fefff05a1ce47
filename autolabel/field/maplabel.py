"""Ground labellers over a field map's curved polygons, for one frame at a time.

Both labellers take points in the frame's *ground frame*: the local field frame shifted to the
robot base (origin on the ground under the base, x east, y north, z up). They keep only what
lies in the look-ahead, base-frame x in [0, extent] (and |y| <= half_width), by clipping the
polygons to that box.

- `RasterLabeller` draws the clipped polygons into a uint8 grid aligned with the base, x
  forward (OpenCV `fillPoly`, sub-cell vertex precision), and labels a point by the cell it
  falls in (`cv2.remap`'s nearest lookup over float32 offsets from the projector), in a copy
  drawn `FINE` times finer, whose edge band is as many times thinner. Cells that an
  edge may cross are marked; the few points in them get the exact label from a vectorised ray
  crossing test (`autolabel.field.crossing`, GEOS's own rule) against only the polygons whose
  edge is near the cell, the others' side being read from per-polygon bit grids. The labels
  are shapely's everywhere (no edge moves by a fraction of a cell) at nearly the raster's speed.
- `PolygonLabeller` asks shapely (`contains_xy` on prepared polygons) and is exact, but slower.

Long because the raster's drawing, its two lookups and its exact test share one set of grids
and are read together; `autolabel.field.windowed` reuses all three over a map window.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from autolabel.field.band import SHIFT, draw_band
from autolabel.field.crossing import Index, SegmentIndex, Segments
from autolabel.field.edgesides import EdgeSides
from autolabel.field.ground import Labels
from autolabel.field.offsets import LevelOffsets, Offsets
from autolabel.field.polylabel import LookAhead, PolygonLabeller

__all__ = ["EDGE", "SHIFT", "LookAhead", "PolygonLabeller", "RasterLabeller"]

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
EDGE = 255
"""Grid value of a cell that an edge may cross: its points get the exact label."""
_PAD = 3
"""Cells of background around the drawn polygons: float rounding never drops a point off the grid
that an edge cell would have labelled exactly."""
FINE = 4
"""Cells of the first-lookup grid per cell of the bit grids, along each axis."""


@dataclass(frozen=True, eq=False)
class RasterLabeller:
    """Label ids of ground points from a grid drawn in the base grid frame, exact at edges."""

    grid: NDArray[np.uint8]
    """(H, W) label ids, or `EDGE`; cell (i, j) covers base x in x0 + [j, j + 1) * resolution
    and base y in y0 + [i, i + 1) * resolution. A border of `_PAD` cells is always 0."""
    x0: float
    y0: float
    resolution: float
    yaw: float
    """Yaw (rad) of the base grid frame's x axis in the ground frame."""
    origin: tuple[float, float] = (0.0, 0.0)
    """Local x, y (m) of the ground frame's origin (the base)."""
    labels: tuple[int, ...] = ()
    """Label id of each clipped polygon, in drawing order."""
    index: SegmentIndex | None = None
    """The clipped polygons' segments (local frame), for the exact test of edge cells."""
    near: NDArray[np.uint8] | None = None
    """(H, W) bit k set where polygon k's edge band covers the cell (at most 8 polygons)."""
    inside: NDArray[np.uint8] | None = None
    """(H, W) bit k set where polygon k holds the cell's centre (with `near`)."""
    sides: EdgeSides | None = None
    """The one-segment shortcut for most edge cells (with `near`)."""
    fine: NDArray[np.uint8] | None = None
    """The same drawing `FINE` times finer (cells `resolution / FINE`): the first lookup, whose
    thinner edge band leaves fewer points to the exact test."""
    parts: tuple[tuple[int, BaseGeometry], ...] = ()
    """The clipped (label, polygon)s it labels (local frame), in drawing order: what a standing
    canopy's exact test meets (`autolabel.label.canopy`)."""

    @classmethod
    def clipped(
        cls,
        polygons: Sequence[tuple[int, BaseGeometry]],
        ahead: LookAhead,
        resolution: float = 0.01,
        thin: bool = False,
    ) -> RasterLabeller:
        """Rasterise local-frame (label, polygon)s clipped to a base's look-ahead.

        Later polygons are drawn over earlier ones; the grid covers the look-ahead box. Edge
        cells are a wide band, or with `thin` a thin one (`autolabel.field.band`).
        """
        origin, yaw, extent = ahead.origin, ahead.yaw, ahead.extent
        if not resolution > 0:
            raise ValueError(f"resolution must be > 0 m, got {resolution}")
        c, s = math.cos(yaw), math.sin(yaw)

        def to_base(xy: F64) -> F64:
            dx, dy = xy[:, 0] - origin[0], xy[:, 1] - origin[1]
            return np.stack([c * dx + s * dy, c * dy - s * dx], axis=1)

        clipped = ahead.clip(polygons)
        at = (float(origin[0]), float(origin[1]))
        parts = [(label, shapely.transform(g, to_base)) for label, g in clipped]
        x0 = -_PAD * resolution
        width = max(1, math.ceil(extent / resolution - 1e-9)) + 2 * _PAD
        if not parts:
            return cls(np.zeros((1, width), np.uint8), x0, 0.0, resolution, yaw, at)
        ymin = min(g.bounds[1] for _, g in parts)
        ymax = max(g.bounds[3] for _, g in parts)
        y0 = (math.floor(ymin / resolution) - _PAD) * resolution
        height = math.ceil((ymax - y0) / resolution) + _PAD
        grid = np.zeros((height, width), np.uint8)
        bits = len(parts) <= 8
        near = np.zeros_like(grid) if bits else None
        inside = np.zeros_like(grid) if bits else None
        scratch = np.empty_like(grid)
        scale = (1 << SHIFT) / resolution
        fine = np.zeros((height * FINE, width * FINE), np.uint8)
        edges, fine_edges = [], []
        for k, (label, geom) in enumerate(parts):
            mine = []
            for poly in shapely.get_parts(geom):
                if not isinstance(poly, shapely.Polygon):
                    continue
                contours = _contours(poly, x0, y0, scale)
                cv2.fillPoly(grid, contours, int(label), lineType=cv2.LINE_8, shift=SHIFT)
                fine_edges += _contours(poly, x0, y0, scale * FINE)
                cv2.fillPoly(fine, fine_edges[-len(contours) :], int(label), cv2.LINE_8, SHIFT)
                if inside is not None:
                    scratch[...] = 0
                    cv2.fillPoly(scratch, contours, 1 << k, lineType=cv2.LINE_8, shift=SHIFT)
                    cv2.bitwise_or(inside, scratch, dst=inside)
                mine += contours
            if near is not None and mine:
                scratch[...] = 0
                draw_band(scratch, mine, 1 << k, thin)
                cv2.bitwise_or(near, scratch, dst=near)
            edges += mine
        draw_band(grid, edges, EDGE, thin)
        draw_band(fine, fine_edges, EDGE, thin)
        segments = Segments.of_polygons([g for _, g in clipped])
        index = SegmentIndex.of(segments, resolution)
        labels = tuple(int(label) for label, _ in clipped)
        sides = None
        if bits:

            def to_pixels(x: F64, y: F64) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
                dx, dy = x - at[0], y - at[1]
                u = (c * dx + s * dy - x0) * scale - (1 << (SHIFT - 1))
                v = (c * dy - s * dx - y0) * scale - (1 << (SHIFT - 1))
                return np.rint(u).astype(np.int32), np.rint(v).astype(np.int32)

            sides = EdgeSides.draw(segments, labels, grid.shape, to_pixels, thin, SHIFT)
        return cls(
            grid,
            x0,
            y0,
            resolution,
            yaw,
            at,
            labels,
            index,
            near,
            inside,
            sides,
            fine,
            tuple(clipped),
        )

    def grid_only(self, grid: NDArray[np.uint8] | None = None) -> RasterLabeller:
        """Return this labeller (or one of another grid in its frame) whose edge cells are 0."""
        g = self.grid if grid is None else grid
        return RasterLabeller(g, self.x0, self.y0, self.resolution, self.yaw, self.origin)

    def _cells(self, x: F64, y: F64, fine: bool = False) -> Index:
        """Return the flat grid cell of ground-frame points; outside and NaN: a border cell.

        The cell of `grid`, or with `fine` of the `fine` grid (when there is one).
        """
        grid = self.fine if fine and self.fine is not None else self.grid
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        inv = (FINE if grid is self.fine else 1.0) / self.resolution
        h, w = grid.shape
        u = (c * inv) * x + (s * inv) * y - self.x0 * inv
        v = (c * inv) * y - (s * inv) * x - self.y0 * inv
        # fmax maps NaN to 0: a border cell, which is background.
        u = np.fmin(np.fmax(u, 0.0), w - 1.0)
        v = np.fmin(np.fmax(v, 0.0), h - 1.0)
        cells: Index = v.astype(np.intp) * w + u.astype(np.intp)
        return cells

    def label(self, xy: F64) -> Labels:
        """Return uint8 ids (N,) of ground-frame points (N, 2); NaN points are background."""
        x, y = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
        grid = self.grid if self.fine is None else self.fine
        with np.errstate(invalid="ignore"):
            out = grid.ravel()[self._cells(x, y, fine=True)]
        near = np.flatnonzero(out == EDGE)
        if len(near):
            out[near] = self._exact(x[near], y[near])
        return out

    def lookup_offsets(self, origin: tuple[float, float], dx: F32, dy: F32) -> Labels:
        """Return the first lookup's values (ids, or `EDGE`) of ground points `origin + (dx, dy)`.

        Float32 arithmetic; a point off the grid (or NaN) gives 0.
        """
        return self.lookup(origin, Offsets(dx.reshape(-1), dy.reshape(-1)))

    def lookup(self, origin: tuple[float, float], offsets: Offsets | LevelOffsets) -> Labels:
        """Return the first lookup's values (ids, or `EDGE`) of ground points `origin + offsets`.

        Float32 arithmetic; a point off the grid (or NaN) gives 0.
        """
        ox, oy = float(origin[0]), float(origin[1])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        grid = self.grid if self.fine is None else self.fine
        inv = (1.0 if self.fine is None else FINE) / self.resolution
        # remap's nearest lookup rounds: cell j covers [j, j + 1) once shifted by half a cell.
        cu = (c * ox + s * oy - self.x0) * inv - 0.5
        cv = (c * oy - s * ox - self.y0) * inv - 0.5
        coefficients = ((c * inv, s * inv, cu), (-s * inv, c * inv, cv))
        n = offsets.size
        if n <= _LOOKUP_BLOCK:
            u, v = (offsets.affine(*k) for k in coefficients)
            return _remap(grid, u, v)
        # Block by block (each point's operations the same: the same bits). The grid
        # coordinates of a block are small arrays the allocator hands back block after
        # block, where two of the whole frame's size were fresh memory at every lookup:
        # ~9 ms instead of ~13 for a 1920x1200 frame's mask, ~6 instead of ~11 for three
        # 640x480 views' (bench_e2e's frames, fresh processes).
        out = np.empty(n, np.uint8)
        for a in range(0, n, _LOOKUP_BLOCK):
            part = offsets.part(a, min(n, a + _LOOKUP_BLOCK))
            u, v = (part.affine(*k) for k in coefficients)
            out[a : a + len(u)] = _remap(grid, u, v)
        return out

    def label_offsets(self, origin: tuple[float, float], dx: F32, dy: F32) -> Labels:
        """Return the ids of ground points `origin + (dx, dy)` given as float32 offsets.

        The same ids as `label` of the float64 points (what the projector would form), at the
        cost of float32 arithmetic for all but the points in edge cells.
        """
        return self.label_from(origin, Offsets(dx.reshape(-1), dy.reshape(-1)))

    def label_from(self, origin: tuple[float, float], offsets: Offsets | LevelOffsets) -> Labels:
        """Return the ids of ground points `origin + offsets`, as `label_offsets` does."""
        ox, oy = float(origin[0]), float(origin[1])
        out = self.lookup((ox, oy), offsets)
        near = np.flatnonzero(out == EDGE)
        if len(near):
            dx, dy = offsets.take(near)
            out[near] = self._exact(dx.astype(np.float64) + ox, dy.astype(np.float64) + oy)
        return out

    def _exact(self, x: F64, y: F64) -> Labels:
        """Return the exact ids of ground-frame points in (or next to) edge cells.

        Without a slack the exact test leaves no point unsure.
        """
        out, _ = self.exact_local(x + self.origin[0], y + self.origin[1])
        return out

    def exact_local(
        self,
        lx: F64,
        ly: F64,
        slack: Callable[[F64, F64, F64, F64], F64] | None = None,
        cell: Index | None = None,
    ) -> tuple[Labels, NDArray[np.bool_]]:
        """Return the exact ids of local-frame points in (or next to) edge cells, and the unsure.

        A point is unsure when float64 cannot certify its side of an edge's line, or when it
        lies within `slack(x1, y1, x2, y2)` m (one distance per segment) of that line; its id
        is then left 0. `cell`: the points' flat `grid` cells, when the caller has them.
        """
        out = np.zeros(len(lx), np.uint8)
        unsure_all = np.zeros(len(lx), np.bool_)
        if self.index is None:
            return out, unsure_all
        x, y = lx - self.origin[0], ly - self.origin[1]
        k = self.index.count
        rest = np.arange(len(x))
        if self.near is not None and self.inside is not None:
            if cell is None:
                with np.errstate(invalid="ignore"):
                    cell = self._cells(x, y)
            held = self.inside.ravel()[cell]
            if self.sides is not None:
                sd = self.sides
                near = 0.0 if slack is None else slack(sd.x1, sd.y1, sd.x2, sd.y2)
                labels, done = sd.label(cell, lx, ly, held, near)
                out[done] = labels[done]
                rest = np.flatnonzero(~done)
            ask = _bits(self.near.ravel()[cell[rest]], k)
            status = _bits(held[rest], k)
        else:
            ask = np.ones((len(x), k), np.bool_)
            status = np.zeros((len(x), k), np.bool_)
        point, polygon = np.nonzero(ask)
        ix = self.index
        near = 0.0 if slack is None else slack(ix.x1, ix.y1, ix.x2, ix.y2)
        status[point, polygon], unsure = ix.contains(lx[rest], ly[rest], point, polygon, near)
        part = np.zeros(len(rest), np.uint8)
        for j, label in enumerate(self.labels):
            part[status[:, j]] = label
        out[rest] = part
        unsure_all[rest[unsure]] = True
        return out, unsure_all


def _contours(poly: shapely.Polygon, x0: float, y0: float, scale: float) -> list[NDArray[np.int32]]:
    """Return a polygon's rings as cv2 fixed-point contours (`SHIFT` bits, `scale` per m)."""
    out = []
    for ring in [poly.exterior, *poly.interiors]:
        xy = shapely.get_coordinates(ring)
        # OpenCV puts integer coordinates at cell centres.
        px = (xy[:, 0] - x0) * scale - (1 << (SHIFT - 1))
        py = (xy[:, 1] - y0) * scale - (1 << (SHIFT - 1))
        out.append(np.rint(np.stack([px, py], 1)).astype(np.int32))
    return out


def _bits(values: NDArray[np.uint8], k: int) -> NDArray[np.bool_]:
    """Return (N, k) bools: bit j of each value."""
    bits = np.unpackbits(values[:, None], axis=1, bitorder="little")[:, :k]
    return bits.astype(np.bool_)


_REMAP_COLS = 16384
"""cv2.remap takes maps narrower than 32767 columns: long point lists go in rows of this."""
_LOOKUP_BLOCK = 4 * _REMAP_COLS
"""Points a long lookup takes at a time."""


def _remap(grid: NDArray[np.uint8], u: F32, v: F32) -> NDArray[np.uint8]:
    """Return grid values at rounded (u, v) (column, row); outside and NaN give 0."""
    out = np.empty(len(u), np.uint8)
    rows = len(u) // _REMAP_COLS
    split = rows * _REMAP_COLS
    for a, b, shape in ((0, split, (rows, _REMAP_COLS)), (split, len(u), (1, len(u) - split))):
        if b > a:
            out[a:b] = cv2.remap(
                grid,
                u[a:b].reshape(shape),
                v[a:b].reshape(shape),
                cv2.INTER_NEAREST,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            ).reshape(-1)
    return out
