"""A frame's curved-map labeller that looks its points up in a shared map window.

`WindowedRaster` labels the projector's float32 offsets in one lookup in the window's coarse
grid (`autolabel.field.mapwindow`) with the frame's look-ahead box drawn into it (outside 0,
a band along its sides marked `BOX`); the points in edge cells (of a polygon or of the box)
are looked up again in the window's fine grid, also in float32; the band's points clearly
inside or outside the box are settled by a float32 box test, and only those in fine edge cells
or within `_SIDE_MARGIN` of a box side go on in float64: the box, and the exact test against
the window's (unclipped) segments. The reference is shapely on the polygons *clipped* to the box
(`PolygonLabeller.clipped`). The clip keeps every input vertex and segment inside the box and
cuts the others on its sides (snapping the cuts to a polygon's precision grid, the lanes'
1e-6 m), so the clipped and unclipped polygons hold the same points except within that
rounding (`tolerance`, per label `label_tolerances`) of a cut segment's line or of a box
side: background there stays background, a point deeper inside than its label's rounding
keeps its label, and the rest are asked of shapely on the clipped pieces near them. The labels
are therefore shapely's, as `RasterLabeller`'s are.

`WindowedRaster` is a `RasterLabeller`: its per-frame raster in the base frame (`grid`, ...,
what pose refinement scores against, and its float64 `label`) is drawn on first use only, so
projection never pays for it.

Long because the lookups, the float32 box-band test, the float64 settling and the shapely
fallback are one labeller's steps, each relying on what the step before leaves it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import cached_property
from typing import Any

import cv2
import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from autolabel.field.band import SHIFT, draw_band
from autolabel.field.ground import Labels
from autolabel.field.maplabel import EDGE, RasterLabeller
from autolabel.field.mapwindow import MapWindow, turn
from autolabel.field.offsets import LevelOffsets, Offsets
from autolabel.field.polylabel import LookAhead, PolygonLabeller

__all__ = ["WindowedRaster", "label_tolerances", "tolerance"]

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Parts = Sequence[tuple[int, BaseGeometry]]
_NEAR = 0.25
"""Metres around the points the exact fallback asks about, of polygon kept for its clip."""
BOX = 254
"""Value of the window grid's cells along the frame's look-ahead box sides: the box is tested
in float64 there (`EDGE` marks the polygons' edges)."""
_ULPS = 1024.0
"""Rounding (in units of eps times the coordinates' size) the clip may move an edge by."""
_SIDE_MARGIN = np.float32(1e-4)
"""Metres from a box side beyond which float32's box test is trusted (its rounding on
offsets of ten metres is under 1e-5 m), and `_settle`'s float64 one is not needed."""


def tolerance(ahead: LookAhead, polygons: Parts) -> float:
    """Return the distance (m) within which the clip may move an edge it cuts, or a box side.

    Float rounding of the cut points; for a polygon with a precision grid (the lanes'), the
    clip's result is snapped to that grid, which moves a cut edge by up to 0.71 grid.
    """
    return float(label_tolerances(ahead, polygons).max())


def label_tolerances(ahead: LookAhead, polygons: Parts) -> F64:
    """Return per label id (256,) `tolerance` of only the polygons of that label."""
    size = abs(ahead.origin[0]) + abs(ahead.origin[1]) + ahead.extent + ahead.half_width
    out = np.full(256, _ULPS * float(np.finfo(np.float64).eps) * (1.0 + size))
    if polygons:
        geoms = np.empty(len(polygons), dtype=object)
        geoms[:] = [g for _, g in polygons]
        labels = np.array([label for label, _ in polygons], np.intp)
        np.maximum.at(out, labels, 2.0 * shapely.get_precision(geoms))
    return out


class WindowedRaster(RasterLabeller):
    """A frame's exact curved-map labeller that looks points up in a shared `MapWindow`.

    The inherited fields (`grid`, `near`, ...: the frame's own raster in the base frame) are
    drawn on first use, for the callers that score against the raster itself.
    """

    _polygons: tuple[tuple[int, BaseGeometry], ...]
    _ahead: LookAhead
    _resolution: float
    window: MapWindow

    def __init__(
        self,
        polygons: Parts,
        ahead: LookAhead,
        resolution: float,
        window: MapWindow,
    ) -> None:
        """Label `ahead`'s look-ahead of local-frame (label, polygon)s through `window`."""
        object.__setattr__(self, "_polygons", tuple(polygons))
        object.__setattr__(self, "_ahead", ahead)
        object.__setattr__(self, "_resolution", float(resolution))
        object.__setattr__(self, "window", window)

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as the arguments (the cached rasters are rebuilt where they are used)."""
        return (WindowedRaster, (self._polygons, self._ahead, self._resolution, self.window))

    @cached_property
    def frame_raster(self) -> RasterLabeller:
        """The frame's own raster in the base frame, drawn on first use."""
        return RasterLabeller.clipped(self._polygons, self._ahead, self._resolution)

    @cached_property
    def clipped_parts(self) -> tuple[tuple[int, BaseGeometry], ...]:
        """The polygons clipped to the look-ahead box, as the frame's raster holds them."""
        return tuple(self._ahead.clip(self._polygons))

    def _shapely(self, xy: F64, tol: float | None = None) -> Labels:
        """Return the reference ids of ground points: shapely on the polygons clipped to the box.

        The points are few and close together (within rounding of an edge), so only the
        polygons' pieces within `_NEAR` m of them are clipped, in drawing order: a piece keeps
        every vertex and segment there (`clip_by_rect`), and a polygon's precision grid, so
        the box's clip cuts and snaps the same segments at the same points as in the whole
        polygon, and the pieces hold the points exactly when the clipped polygons do. A
        polygon farther than twice the clip's rounding (`tol`, by default `tolerance`) from
        every point holds none of them, clipped or not: it is left out.
        """
        lx, ly = xy[:, 0] + self._ahead.origin[0], xy[:, 1] + self._ahead.origin[1]
        r = _NEAR
        lo_x, lo_y, hi_x, hi_y = lx.min() - r, ly.min() - r, lx.max() + r, ly.max() + r
        geoms = np.empty(len(self._polygons), dtype=object)
        geoms[:] = [g for _, g in self._polygons]
        reach = 2.0 * (float(self._tolerances.max()) if tol is None else tol)
        close = shapely.dwithin(geoms[:, None], shapely.points(lx, ly)[None, :], reach).any(1)
        near = []
        for (label, g), keep in zip(self._polygons, close.tolist(), strict=True):
            b = g.bounds
            if keep and b[0] <= hi_x and lo_x <= b[2] and b[1] <= hi_y and lo_y <= b[3]:
                piece = shapely.clip_by_rect(g, lo_x, lo_y, hi_x, hi_y)
                grid = float(shapely.get_precision(g))
                if grid > 0:
                    piece = shapely.set_precision(piece, grid)
                if not piece.is_empty:
                    near.append((label, piece))
        return PolygonLabeller.clipped(near, self._ahead).label(xy)

    # The inherited fields, from the frame's own raster (drawn on first use).
    grid = property(lambda self: self.frame_raster.grid)
    x0 = property(lambda self: self.frame_raster.x0)
    y0 = property(lambda self: self.frame_raster.y0)
    resolution = property(lambda self: self._resolution)
    yaw = property(lambda self: self._ahead.yaw)
    origin = property(lambda self: (float(self._ahead.origin[0]), float(self._ahead.origin[1])))
    labels = property(lambda self: self.frame_raster.labels)
    index = property(lambda self: self.frame_raster.index)
    near = property(lambda self: self.frame_raster.near)
    inside = property(lambda self: self.frame_raster.inside)
    sides = property(lambda self: self.frame_raster.sides)
    fine = property(lambda self: self.frame_raster.fine)
    parts = property(lambda self: self.clipped_parts)

    def _cut_slack(self, tol: float) -> Callable[[F64, F64, F64, F64], F64]:
        """Return the slack per local-frame segment: `tol` unless it lies well inside the box.

        The clip keeps a segment wholly inside the box as it is, and rounds those it cuts.
        """
        ahead = self._ahead
        c, s = math.cos(ahead.yaw), math.sin(ahead.yaw)
        ox, oy = ahead.origin
        e, h, m = ahead.extent, ahead.half_width, 4.0 * tol

        def inside(x: F64, y: F64) -> NDArray[np.bool_]:
            px, py = c * (x - ox) + s * (y - oy), c * (y - oy) - s * (x - ox)
            kept: NDArray[np.bool_] = (px > m) & (px < e - m) & (np.abs(py) < h - m)
            return kept

        def slack(x1: F64, y1: F64, x2: F64, y2: F64) -> F64:
            kept = inside(x1, y1) & inside(x2, y2)
            out: F64 = np.where(kept, 0.0, tol)
            return out

        return slack

    def label(self, xy: F64) -> Labels:
        """Return uint8 ids (N,) of ground-frame points (N, 2), from the frame's own raster."""
        return self.frame_raster.label(xy)

    @cached_property
    def _tolerances(self) -> F64:
        """`label_tolerances` of the look-ahead and polygons (the same for every lookup)."""
        return label_tolerances(self._ahead, self._polygons)

    @cached_property
    def _box_grid(self) -> NDArray[np.uint8]:
        """`_boxed` of the window, drawn once: a frame's mask and its views all look it up."""
        grid = self._boxed(self.window.raster)
        grid.flags.writeable = False
        return grid

    def _boxed(self, w: RasterLabeller) -> NDArray[np.uint8]:
        """Return the window's grid with this frame's look-ahead box drawn into it.

        Outside the box 0, inside the window's ids (or `EDGE`), and `BOX` over a band along the
        box's sides, the window's thin edge band (`autolabel.field.band`): only points there
        need the box tested.
        """
        a = self._ahead
        c, s = math.cos(a.yaw), math.sin(a.yaw)
        e, h = a.extent, a.half_width
        bx = np.array([0.0, e, e, 0.0])
        by = np.array([-h, -h, h, h])
        corners = np.column_stack([a.origin[0] + c * bx - s * by, a.origin[1] + s * bx + c * by])
        u, v = turn(corners, w.origin, w.yaw)
        scale = (1 << SHIFT) / w.resolution
        half = 1 << (SHIFT - 1)
        ring = np.rint(np.column_stack([(u - w.x0) * scale - half, (v - w.y0) * scale - half]))
        contour = [ring.astype(np.int32)]
        grid = np.zeros_like(w.grid)
        # The box is convex; cells near its sides are BOX, whatever the fill gives there.
        cv2.fillConvexPoly(grid, contour[0], 255, cv2.LINE_8, SHIFT)
        cv2.bitwise_and(w.grid, grid, dst=grid)
        draw_band(grid, contour, BOX, thin=True)
        return grid

    def label_offsets(self, origin: tuple[float, float], dx: F32, dy: F32) -> Labels:
        """Return the ids of ground points `origin + (dx, dy)` given as float32 offsets.

        The ids `label` gives the float64 points `float64(dx) + origin[0]`, ... (shapely's).
        One float32 lookup in the window's grid with this frame's box drawn into it, a second
        in its fine grid for the points in edge cells; only the points in fine edge cells, or
        in the band along the box's sides, are settled in float64.
        """
        return self.label_from(origin, Offsets(dx.reshape(-1), dy.reshape(-1)))

    def label_from(self, origin: tuple[float, float], offsets: Offsets | LevelOffsets) -> Labels:
        """Return the ids of ground points `origin + offsets`, as `label_offsets` does."""
        ahead, w = self._ahead, self.window.raster
        ox, oy = float(origin[0]), float(origin[1])
        bx, by = ahead.origin
        grid = self._box_grid
        wo = (ox + bx - w.origin[0], oy + by - w.origin[1])
        out = RasterLabeller(grid, w.x0, w.y0, w.resolution, w.yaw).lookup(wo, offsets)
        edge = np.flatnonzero(out >= BOX)
        if not len(edge):
            return out
        # The fine lookup is float32 too: a cell outside the (thin) edge band is over 0.28
        # cells (0.7 mm) from every edge, far more than float32's rounding of offsets of a
        # few metres.
        dx, dy = offsets.take(edge)
        labels = w.lookup(wo, Offsets(dx, dy))
        boxed = out[edge] == BOX
        self._clear_of_sides(dx, dy, (ox, oy), labels, boxed)
        settle = np.flatnonzero(boxed | (labels == EDGE))
        if len(settle):
            labels[settle] = self._settle(
                dx[settle], dy[settle], (ox, oy), labels[settle], boxed[settle]
            )
        out[edge] = labels
        return out

    def _clear_of_sides(
        self,
        dx: F32,
        dy: F32,
        origin: tuple[float, float],
        labels: Labels,
        boxed: NDArray[np.bool_],
    ) -> None:
        """Settle in float32 the points of the box's band clearly inside or outside the box.

        The band is cells wide; most of its points are millimetres from every side, where
        float32's rounding (a few micrometres on offsets of metres) cannot change the side:
        outside ones become 0, inside ones keep their fine label (`EDGE` ones still get the
        exact test). Only points within `_SIDE_MARGIN` of a side stay `boxed`, for `_settle`.
        """
        band = np.flatnonzero(boxed)
        if not len(band):
            return
        a = self._ahead
        c, s = math.cos(a.yaw), math.sin(a.yaw)
        x, y = dx[band], dy[band]
        # The box frame's coordinates of origin + (x, y), as `_settle` has them in float64.
        px = np.float32(c) * x + np.float32(s) * y + np.float32(c * origin[0] + s * origin[1])
        py = np.float32(c) * y - np.float32(s) * x + np.float32(c * origin[1] - s * origin[0])
        e, h = np.float32(a.extent), np.float32(a.half_width)
        depth = np.minimum(np.minimum(px, e - px), h - np.abs(py))
        outside = depth < -_SIDE_MARGIN
        labels[band[outside]] = 0
        boxed[band[outside | (depth > _SIDE_MARGIN)]] = False

    def _settle(
        self, dx: F32, dy: F32, origin: tuple[float, float], fine: Labels, boxed: NDArray[np.bool_]
    ) -> Labels:
        """Return the ids of the points in fine edge cells or near the box's sides, in float64.

        `fine`: their fine-grid values (ids, or `EDGE`); `boxed`: near a box side.
        """
        ahead, w = self._ahead, self.window.raster
        bx, by = ahead.origin
        gx = dx.astype(np.float64) + origin[0]
        gy = dy.astype(np.float64) + origin[1]
        labels = fine.copy()
        bad = np.zeros(len(gx), np.bool_)
        tols = self._tolerances
        tol = float(tols.max())
        box = np.flatnonzero(boxed)
        c, s, e, h = math.cos(ahead.yaw), math.sin(ahead.yaw), ahead.extent, ahead.half_width
        depth = np.empty(0)
        if len(box):
            # The box in float64: inside, outside, or within the clip's rounding of a side.
            px, py = c * gx[box] + s * gy[box], c * gy[box] - s * gx[box]
            # Signed distance inside the box (> 0 inside), from its nearest side.
            depth = np.minimum(np.minimum(px, e - px), h - np.abs(py))
            labels[box[depth < -tol]] = 0
        near = np.flatnonzero(labels == EDGE)
        if len(near):
            exact, unsure = w.exact_local(gx[near] + bx, gy[near] + by, self._cut_slack(tol))
            labels[near] = exact
            bad[near[unsure]] = True
        if len(box):
            # Within the clip's rounding of a side: background stays background, and the
            # label of a point deeper inside than its own polygons' rounding (the crops':
            # float64 cuts, 1e-11 m) is kept; the rest (a lane's snapped cut) asks shapely.
            edge = np.abs(depth) <= tol
            held = labels[box] > 0
            bad[box[edge & held & (depth <= tols[labels[box]])]] = True
        ask = np.flatnonzero(bad)
        if len(ask):
            labels[ask] = self._shapely(np.column_stack([gx[ask], gy[ask]]), tol)
        return labels
