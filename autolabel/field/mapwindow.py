"""Windows of a field map's polygons, drawn once and shared by the frames they cover.

The map is static and only the pose changes, so `MapWindow` draws a `RasterLabeller` of the
map's (unclipped) polygons once, along one heading, over a rectangle that covers one
look-ahead and the road ahead of it (`WINDOW_AHEAD` m further, `WINDOW_TURN` rad either way).
`Windows` keeps the last few per field map and set of polygons (`windows_for`) and hands a
frame the one that covers what its look-ahead box may hold, drawing a new one only when the
base has left it. The frame's labeller is `autolabel.field.windowed.WindowedRaster`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any
from weakref import WeakKeyDictionary

import numpy as np
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from autolabel.field.crossing import Segments
from autolabel.field.maplabel import FINE, RasterLabeller
from autolabel.field.polylabel import LookAhead

__all__ = [
    "KEEP",
    "WINDOW_AHEAD",
    "WINDOW_TURN",
    "MapWindow",
    "Windows",
    "turn",
    "windows_for",
]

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


def _reach(ahead: LookAhead, length: float, segs: F64, pad: float) -> F64 | None:
    """Return the corners (4, 2) (local) of what polygons may hold in `ahead`'s box made longer.

    The box is made `length` m long and `pad` m wider on every side.

    Along the box: [0, length]. Across it: the range of the endpoints of the segments that
    reach into the strip 0 <= x <= length (base frame), within |y| <= half_width. A point
    held by a polygon has, on each side across the strip, a boundary crossing between the
    endpoints of a segment in the strip, so this range holds every held point. None: none.
    """
    c, s = math.cos(ahead.yaw), math.sin(ahead.yaw)
    ox, oy = ahead.origin
    dx, dy = segs[:, 0::2] - ox, segs[:, 1::2] - oy
    px, py = c * dx + s * dy, c * dy - s * dx
    # Two columns: elementwise minimum and maximum (an axis reduction is far slower).
    a, b = px[:, 0], px[:, 1]
    strip = (np.minimum(a, b) <= length) & (np.maximum(a, b) >= 0.0)
    if not strip.any():
        return None
    h = ahead.half_width
    lo, hi = float(py[strip].min()), float(py[strip].max())
    lo, hi = max(-h, lo), min(h, hi)
    if lo > hi:
        return None
    bx = np.array([-pad, length + pad, length + pad, -pad])
    by = np.array([lo - pad, lo - pad, hi + pad, hi + pad])
    corners = np.column_stack([ox + c * bx - s * by, oy + s * bx + c * by])
    return corners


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
        x, y = turn(corners, ahead.origin, ahead.yaw)
        x0, y0, x1, y1 = float(x.min()), float(y.min()), float(x.max()), float(y.max())
        c, s = math.cos(ahead.yaw), math.sin(ahead.yaw)
        ym = 0.5 * (y0 + y1)
        at = (ahead.origin[0] + c * x0 - s * ym, ahead.origin[1] + s * x0 + c * ym)
        box = LookAhead(at, ahead.yaw, x1 - x0, 0.5 * (y1 - y0))
        raster = RasterLabeller.clipped(polygons, box, resolution, thin=True)
        return cls(raster, (0.0, y0 - ym, x1 - x0, y1 - ym))

    def covers(self, corners: F64) -> bool:
        """Return whether the local points `corners` (K, 2) lie inside this window."""
        x, y = turn(corners, self.raster.origin, self.raster.yaw)
        b = self.bounds
        return bool(b[0] <= x.min() and b[1] <= y.min() and x.max() <= b[2] and y.max() <= b[3])


def turn(xy: F64, origin: tuple[float, float], yaw: float) -> tuple[F64, F64]:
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
        s = Segments.of_polygons([g for _, g in polygons])
        return cls(tuple(polygons), float(resolution), np.column_stack([s.x1, s.y1, s.x2, s.y2]))

    def cover(self, ahead: LookAhead) -> MapWindow | None:
        """Return a window covering what polygons may hold in `ahead`'s box, or None.

        None when no polygon reaches into the box, or when the window would be too large (the
        caller then draws a raster for the frame alone).
        """
        need = _reach(ahead, ahead.extent, self.segments, WINDOW_MARGIN)
        if need is None:
            return None
        for i, w in enumerate(self.kept):
            if w.covers(need):
                if i:
                    self.kept.insert(0, self.kept.pop(i))
                return w
        # What look-ahead boxes WINDOW_AHEAD m longer, turned by up to WINDOW_TURN, may hold:
        # the frames further on along the row fit too.
        longer = ahead.extent + WINDOW_AHEAD
        corners = [need]
        for angle in (-WINDOW_TURN, 0.0, WINDOW_TURN):
            turned = LookAhead(ahead.origin, ahead.yaw + angle, ahead.extent, ahead.half_width)
            more = _reach(turned, longer, self.segments, WINDOW_MARGIN)
            if more is not None:
                corners.append(more)
        every = np.concatenate(corners)
        x, y = turn(every, ahead.origin, ahead.yaw)
        cells = (np.ptp(x) * np.ptp(y)) / (self.resolution / FINE) ** 2
        if cells > MAX_FINE_CELLS:
            return None
        window = MapWindow.around(self.polygons, every, ahead, self.resolution)
        self.built += 1
        self.kept.insert(0, window)
        del self.kept[KEEP:]
        return window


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
