"""Curved-map labelling against rasters of the map drawn once per window, not once per frame.

The map is static and only the pose changes, so `MapWindow` draws a `RasterLabeller` of the
map's (unclipped) polygons once, axis-aligned in the local frame, over a rectangle that covers
one look-ahead and the road ahead of it (`WINDOW_AHEAD`). `Windows` keeps the last few per
field map and set of polygons, and hands a frame the one that covers its look-ahead, building
a new one only when the base has moved out of it.

`WindowedRaster` is the frame's labeller: its points are looked up in the window (float32),
kept only inside the look-ahead box (base-frame x in [0, extent], |y| <= half_width), and the
points in edge cells get the exact test against the window's segments. The reference is shapely
on the polygons *clipped* to the box (`PolygonLabeller.clipped`). The clip keeps every input
vertex and adds vertices on the box's sides, so the clipped and unclipped polygons bound the
same points except within rounding (`tolerance`) of an edge's line or of the box's sides: such
points (essentially only constructed ones) are asked of shapely on the clipped polygons, which
are made only then. The labels are therefore shapely's, as `RasterLabeller`'s are.

`WindowedRaster` is a `RasterLabeller`: its per-frame raster in the base frame (`grid`, ...,
what pose refinement scores against) is drawn on first use only, so projection never pays it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any
from weakref import WeakKeyDictionary

import cv2
import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from autolabel.field.crossing import Index, polygon_segments
from autolabel.field.ground import Labels
from autolabel.field.maplabel import EDGE, EDGE_THICKNESS, FINE, SHIFT, RasterLabeller
from autolabel.field.polylabel import LookAhead, PolygonLabeller

__all__ = ["WINDOW_AHEAD", "WINDOW_TURN", "MapWindow", "WindowedRaster", "Windows", "windows_for"]

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Parts = Sequence[tuple[int, BaseGeometry]]
WINDOW_AHEAD = 3.0
"""Metres of travel a window covers beyond the look-ahead it is built for."""
WINDOW_MARGIN = 0.1
"""Metres a window reaches beyond the look-ahead boxes it serves on every side."""
WINDOW_TURN = 0.1
"""Turn (rad) of the heading, either way, that a window still covers."""
MAX_FINE_CELLS = 24_000_000
"""Larger windows (a huge look-ahead or a fine resolution) fall back to per-frame rasters."""
KEEP = 4
"""Windows kept per field map and set of polygons."""
_NEAR = 0.25
"""Metres around the points the exact fallback asks about, of polygon kept for its clip."""
_ULPS = 1024.0
"""Rounding (in units of eps times the coordinates' size) the clip may move an edge by."""


def _reach(ahead: LookAhead, length: float, segs: F64, pad: float) -> tuple[F64, bool] | None:
    """Return the corners (4, 2) (local) of what polygons may hold in `ahead`'s box made longer.

    The box is made `length` m long and `pad` m wider on every side. Also returns whether the
    polygons come within a metre of the box's long sides (|y| = half_width): if not, no
    point beyond them can be held, and the labeller need not test them.

    Along the box: [0, length]. Across it: the range of the endpoints of the segments that
    reach into the strip 0 <= x <= length (base frame), within |y| <= half_width. A point
    held by a polygon has, on each side across the strip, a boundary crossing between the
    endpoints of a segment in the strip, so this range holds every held point. None: none.
    """
    c, s = math.cos(ahead.yaw), math.sin(ahead.yaw)
    ox, oy = ahead.origin
    dx, dy = segs[:, 0::2] - ox, segs[:, 1::2] - oy
    px, py = c * dx + s * dy, c * dy - s * dx
    strip = (px.min(1) <= length) & (px.max(1) >= 0.0)
    if not strip.any():
        return None
    h = ahead.half_width
    lo, hi = float(py[strip].min()), float(py[strip].max())
    sideways = max(-lo, hi) > h - 1.0
    lo, hi = max(-h, lo), min(h, hi)
    if lo > hi:
        return None
    bx = np.array([-pad, length + pad, length + pad, -pad])
    by = np.array([lo - pad, lo - pad, hi + pad, hi + pad])
    corners = np.column_stack([ox + c * bx - s * by, oy + s * bx + c * by])
    return corners, sideways


@dataclass(frozen=True, eq=False)
class MapWindow:
    """A raster of unclipped map polygons over a rectangle along one heading."""

    raster: RasterLabeller
    """Drawn like a frame's (`RasterLabeller.clipped`) over the rectangle as its look-ahead
    box: its ground frame is the local frame shifted by `raster.origin`, its grid turned by
    `raster.yaw`."""
    bounds: tuple[float, float, float, float]
    """(x0, y0, x1, y1) of the rectangle in the frame of `raster.origin` and `raster.yaw`."""

    @classmethod
    def around(
        cls, polygons: Parts, corners: F64, ahead: LookAhead, resolution: float
    ) -> MapWindow:
        """Draw local-frame (label, polygon)s over the bounds of local `corners` (K, 2) (m).

        The rectangle is aligned with `ahead`'s heading and its near side holds its origin.
        """
        x, y = _turn(corners, ahead.origin, ahead.yaw)
        x0, y0, x1, y1 = float(x.min()), float(y.min()), float(x.max()), float(y.max())
        c, s = math.cos(ahead.yaw), math.sin(ahead.yaw)
        ym = 0.5 * (y0 + y1)
        at = (ahead.origin[0] + c * x0 - s * ym, ahead.origin[1] + s * x0 + c * ym)
        box = LookAhead(at, ahead.yaw, x1 - x0, 0.5 * (y1 - y0))
        raster = RasterLabeller.clipped(polygons, box, resolution)
        return cls(raster, (0.0, y0 - ym, x1 - x0, y1 - ym))

    def covers(self, corners: F64) -> bool:
        """Return whether the local points `corners` (K, 2) lie inside this window."""
        x, y = _turn(corners, self.raster.origin, self.raster.yaw)
        b = self.bounds
        return bool(b[0] <= x.min() and b[1] <= y.min() and x.max() <= b[2] and y.max() <= b[3])


def _turn(xy: F64, origin: tuple[float, float], yaw: float) -> tuple[F64, F64]:
    """Return local points (K, 2) in the frame at `origin` turned by `yaw`."""
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = xy[:, 0] - origin[0], xy[:, 1] - origin[1]
    return c * dx + s * dy, c * dy - s * dx


@dataclass(eq=False)
class Windows:
    """The last few `MapWindow`s of one set of polygons: the one that covers a look-ahead."""

    polygons: tuple[tuple[int, BaseGeometry], ...]
    resolution: float
    segments: F64
    """(S, 4) x1, y1, x2, y2 (local) of every polygon's ring segments."""
    kept: list[MapWindow] = field(default_factory=list)
    built: int = 0
    """Windows drawn so far (benchmarks report it)."""

    @classmethod
    def of(cls, polygons: Parts, resolution: float) -> Windows:
        """Prepare to draw windows of local-frame (label, polygon)s at `resolution` m."""
        segs = [polygon_segments(g)[:4] for _, g in polygons]
        cols = [np.concatenate([s[i] for s in segs]) if segs else np.empty(0) for i in range(4)]
        return cls(tuple(polygons), float(resolution), np.column_stack(cols))

    def cover(self, ahead: LookAhead) -> tuple[MapWindow, bool] | None:
        """Return a window covering what polygons may hold in `ahead`'s box, or None.

        With it, whether polygons come near the box's long sides (`_reach`). None when no
        polygon reaches into the box, or when the window would be too large (the caller then
        draws a raster for the frame alone).
        """
        reach = _reach(ahead, ahead.extent, self.segments, WINDOW_MARGIN)
        if reach is None:
            return None
        need, sideways = reach
        for i, w in enumerate(self.kept):
            if w.covers(need):
                if i:
                    self.kept.insert(0, self.kept.pop(i))
                return w, sideways
        # What look-ahead boxes WINDOW_AHEAD m longer, turned by up to WINDOW_TURN, may hold:
        # the frames further on along the row fit too.
        longer = ahead.extent + WINDOW_AHEAD
        corners = [need]
        for turn in (-WINDOW_TURN, 0.0, WINDOW_TURN):
            turned = LookAhead(ahead.origin, ahead.yaw + turn, ahead.extent, ahead.half_width)
            more = _reach(turned, longer, self.segments, WINDOW_MARGIN)
            if more is not None:
                corners.append(more[0])
        every = np.concatenate(corners)
        x, y = _turn(every, ahead.origin, ahead.yaw)
        cells = (np.ptp(x) * np.ptp(y)) / (self.resolution / FINE) ** 2
        if cells > MAX_FINE_CELLS:
            return None
        window = MapWindow.around(self.polygons, every, ahead, self.resolution)
        self.built += 1
        self.kept.insert(0, window)
        del self.kept[KEEP:]
        return window, sideways


_CACHE: WeakKeyDictionary[Any, dict[tuple[Any, ...], Windows]] = WeakKeyDictionary()


def windows_for(owner: Any, polygons: Parts, resolution: float) -> Windows:
    """Return the `Windows` of `owner`'s (a field map's) polygons, kept while `owner` lives.

    Keyed by the polygon objects themselves (the map's own, which live as long as it does).
    """
    per = _CACHE.setdefault(owner, {})
    key = (tuple(id(g) for _, g in polygons), tuple(label for label, _ in polygons), resolution)
    found = per.get(key)
    if found is None:
        found = per[key] = Windows.of(polygons, resolution)
    return found


def _fine_cells(w: RasterLabeller, lx: F64, ly: F64) -> tuple[NDArray[np.uint8], Index]:
    """Return a raster's fine grid (or its grid) and the flat cells of local points in it.

    The points are in the grid (a lookup found them there); rounding is clamped to it.
    """
    fine = w.grid if w.fine is None else w.fine
    c, s = math.cos(w.yaw), math.sin(w.yaw)
    inv = (FINE if fine is w.fine else 1.0) / w.resolution
    x, y = lx - w.origin[0], ly - w.origin[1]
    h, wd = fine.shape
    u = ((c * inv) * x + (s * inv) * y - w.x0 * inv).astype(np.intp)
    v = ((c * inv) * y - (s * inv) * x - w.y0 * inv).astype(np.intp)
    np.clip(u, 0, wd - 1, out=u)
    np.clip(v, 0, h - 1, out=v)
    v *= wd
    v += u
    return fine, v


def tolerance(ahead: LookAhead, polygons: Parts) -> float:
    """Return the distance (m) within which the clip may move an edge it cuts, or a box side.

    Float rounding of the cut points; for a polygon with a precision grid (the lanes'), the
    clip's result is snapped to that grid, which moves a cut edge by up to 0.71 grid.
    """
    size = abs(ahead.origin[0]) + abs(ahead.origin[1]) + ahead.extent + ahead.half_width
    grid = max((float(shapely.get_precision(g)) for _, g in polygons), default=0.0)
    return max(_ULPS * float(np.finfo(np.float64).eps) * (1.0 + size), 2.0 * grid)


class WindowedRaster(RasterLabeller):
    """A frame's exact curved-map labeller that looks points up in a shared `MapWindow`.

    The inherited fields (`grid`, `near`, ...: the frame's own raster in the base frame) are
    drawn on first use, for the callers that score against the raster itself.
    """

    _polygons: tuple[tuple[int, BaseGeometry], ...]
    _ahead: LookAhead
    _resolution: float
    _sideways: bool
    window: MapWindow

    def __init__(
        self,
        polygons: Parts,
        ahead: LookAhead,
        resolution: float,
        window: MapWindow,
        sideways: bool = True,
    ) -> None:
        """Label `ahead`'s look-ahead of local-frame (label, polygon)s through `window`.

        `sideways`: whether to test the box's long sides (False when `Windows.cover` found
        that no polygon comes near them).
        """
        object.__setattr__(self, "_polygons", tuple(polygons))
        object.__setattr__(self, "_ahead", ahead)
        object.__setattr__(self, "_resolution", float(resolution))
        object.__setattr__(self, "window", window)
        object.__setattr__(self, "_sideways", bool(sideways))

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as the arguments (the cached rasters are rebuilt where they are used)."""
        args = (self._polygons, self._ahead, self._resolution, self.window, self._sideways)
        return (WindowedRaster, args)

    @cached_property
    def frame_raster(self) -> RasterLabeller:
        """The frame's own raster in the base frame, drawn on first use."""
        return RasterLabeller.clipped(self._polygons, self._ahead, self._resolution)

    def _shapely(self, xy: F64) -> Labels:
        """Return the reference ids of ground points: shapely on the polygons clipped to the box.

        The points are few and close together (within rounding of an edge), so only the
        polygons' pieces within `_NEAR` m of them are clipped, in drawing order: a piece keeps
        every vertex and segment there (`clip_by_rect`), and a polygon's precision grid, so
        the box's clip cuts and snaps the same segments at the same points as in the whole
        polygon, and the pieces hold the points exactly when the clipped polygons do.
        """
        lx, ly = xy[:, 0] + self._ahead.origin[0], xy[:, 1] + self._ahead.origin[1]
        r = _NEAR
        lo_x, lo_y, hi_x, hi_y = lx.min() - r, ly.min() - r, lx.max() + r, ly.max() + r
        near = []
        for label, g in self._polygons:
            b = g.bounds
            if b[0] <= hi_x and lo_x <= b[2] and b[1] <= hi_y and lo_y <= b[3]:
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
    fallback = property(lambda self: self.frame_raster.fallback)
    fine = property(lambda self: self.frame_raster.fine)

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

    def _boxed(self, w: RasterLabeller) -> NDArray[np.uint8]:
        """Return the window's grid with this frame's look-ahead box drawn into it.

        Outside the box 0, inside the window's ids, and `EDGE` over a band along the box's
        sides as wide as the polygons' edge band: only points there need the box in float64.
        """
        a = self._ahead
        c, s = math.cos(a.yaw), math.sin(a.yaw)
        e, h = a.extent, a.half_width
        bx = np.array([0.0, e, e, 0.0])
        by = np.array([-h, -h, h, h])
        corners = np.column_stack([a.origin[0] + c * bx - s * by, a.origin[1] + s * bx + c * by])
        u, v = _turn(corners, w.origin, w.yaw)
        scale = (1 << SHIFT) / w.resolution
        half = 1 << (SHIFT - 1)
        ring = np.rint(np.column_stack([(u - w.x0) * scale - half, (v - w.y0) * scale - half]))
        contour = [ring.astype(np.int32)]
        box = np.zeros_like(w.grid)
        cv2.fillPoly(box, contour, 255, cv2.LINE_8, SHIFT)
        grid: NDArray[np.uint8] = np.asarray(cv2.bitwise_and(w.grid, box), np.uint8)
        cv2.polylines(grid, contour, True, EDGE, EDGE_THICKNESS, cv2.LINE_8, SHIFT)
        return grid

    def label_offsets(self, origin: tuple[float, float], dx: F32, dy: F32) -> Labels:
        """Return the ids of ground points `origin + (dx, dy)` given as float32 offsets.

        The ids `label` gives the float64 points `float64(dx) + origin[0]`, ... (shapely's).
        One float32 lookup in the window's grid with this frame's box drawn into it; the
        points in edge cells (of a polygon or of the box) are settled in float64.
        """
        ahead, w = self._ahead, self.window.raster
        ox, oy = float(origin[0]), float(origin[1])
        bx, by = ahead.origin
        dx, dy = dx.reshape(-1), dy.reshape(-1)
        grid = self._boxed(w)
        wo = (ox + bx - w.origin[0], oy + by - w.origin[1])
        out = RasterLabeller(grid, w.x0, w.y0, w.resolution, w.yaw).lookup_offsets(wo, dx, dy)
        edge = np.flatnonzero(out == EDGE)
        if not len(edge):
            return out
        gx = dx[edge].astype(np.float64) + ox
        gy = dy[edge].astype(np.float64) + oy
        # The box in float64: inside, outside, or within the clip's rounding of a side.
        c, s, e, h = math.cos(ahead.yaw), math.sin(ahead.yaw), ahead.extent, ahead.half_width
        tol = tolerance(ahead, self._polygons)
        px, py = c * gx + s * gy, c * gy - s * gx
        inside = (px > tol) & (px < e - tol) & (np.abs(py) < h - tol)
        outside = (px < -tol) | (px > e + tol) | (np.abs(py) > h + tol)
        lx, ly = gx + bx, gy + by
        # The window's own fine grid, then the exact test for its edge cells.
        fine, cell = _fine_cells(w, lx, ly)
        labels = fine.ravel()[cell]
        labels[outside] = 0
        near = np.flatnonzero(labels == EDGE)
        bad = ~inside & ~outside
        if len(near):
            # The coarse cell of a fine one: FINE x FINE fine cells each.
            fw, gw = fine.shape[1], w.grid.shape[1]
            coarse = (cell[near] // fw // FINE) * gw + (cell[near] % fw) // FINE
            labels[near], unsure = w.exact_local(
                lx[near], ly[near], self._cut_slack(tol), coarse if fine is w.fine else None
            )
            bad[near[unsure]] = True
        ask = np.flatnonzero(bad)
        if len(ask):
            labels[ask] = self._shapely(np.column_stack([gx[ask], gy[ask]]))
        out[edge] = labels
        result: Labels = out
        return result
