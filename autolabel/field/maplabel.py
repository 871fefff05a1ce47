"""Ground labellers over a field map's curved polygons, for one frame at a time.

Both labellers take points in the frame's *ground frame*: the local field frame shifted to the
robot base (origin on the ground under the base, x east, y north, z up). They keep only what
lies in the look-ahead, base-frame x in [0, extent] (and |y| <= half_width), by clipping the
polygons to that box.

- `RasterLabeller` draws the clipped polygons into a uint8 grid aligned with the base, x
  forward (OpenCV `fillPoly`, sub-cell vertex precision), and labels a point by the cell it
  falls in: about 20 array operations per point. Cells that an edge may cross are marked and
  the few points falling in them are asked of the exact `PolygonLabeller`, so the labels are
  exact everywhere (no edge moves by a fraction of a cell) at nearly the raster's speed.
- `PolygonLabeller` asks shapely (`contains_xy` on prepared polygons) and is exact, but slower.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from autolabel.field.ground import Labels

F64 = NDArray[np.float64]
_SHIFT = 8
"""Fractional bits of the vertex coordinates handed to cv2.fillPoly."""
EDGE = 255
"""Grid value of a cell that an edge may cross: its points get the exact label."""
_EDGE_THICKNESS = 3
"""Width (cells) of the band marked along every edge. A cell can hold points on both sides of
an edge only when its centre is within half a diagonal (0.71 cell) of it; 3 covers 1.5."""


def clip_ahead(
    polygons: Sequence[tuple[int, BaseGeometry]],
    origin: tuple[float, float],
    yaw: float,
    extent: float,
    half_width: float,
) -> list[tuple[int, BaseGeometry]]:
    """Return the parts of local-frame (label, polygon)s inside a base's look-ahead box.

    The box is base-frame x in [0, extent], |y| <= half_width, for a base at local `origin`
    with `yaw` (rad). The parts stay in the local frame.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    corners = np.array(
        [[0.0, -half_width], [extent, -half_width], [extent, half_width], [0.0, half_width]]
    )
    box = shapely.Polygon(
        np.stack(
            [
                origin[0] + c * corners[:, 0] - s * corners[:, 1],
                origin[1] + s * corners[:, 0] + c * corners[:, 1],
            ],
            1,
        )
    )
    out = []
    for label, geom in polygons:
        if not shapely.intersects(geom, box):
            continue
        part = shapely.intersection(geom, box)
        if not part.is_empty and part.area > 0:
            out.append((label, part))
    return out


@dataclass(frozen=True, eq=False)
class RasterLabeller:
    """Label ids of ground points from a grid drawn in the base grid frame."""

    grid: NDArray[np.uint8]
    """(H, W) label ids; cell (i, j) covers base x in [j, j + 1) * resolution and base y in
    y0 + [i, i + 1) * resolution."""
    y0: float
    resolution: float
    yaw: float
    """Yaw (rad) of the base grid frame's x axis in the ground frame."""
    exact: PolygonLabeller | None = None
    """Asked for the points in cells marked `EDGE`."""

    @classmethod
    def clipped(
        cls,
        polygons: Sequence[tuple[int, BaseGeometry]],
        *,
        origin: tuple[float, float],
        yaw: float,
        extent: float,
        resolution: float = 0.01,
        half_width: float = 20.0,
    ) -> RasterLabeller:
        """Rasterise local-frame (label, polygon)s for a base at `origin` with `yaw` (rad).

        Later polygons are drawn over earlier ones; only base-frame x in [0, extent] and
        |y| <= half_width are kept.
        """
        if not resolution > 0:
            raise ValueError(f"resolution must be > 0 m, got {resolution}")
        c, s = math.cos(yaw), math.sin(yaw)

        def to_base(xy: F64) -> F64:
            dx, dy = xy[:, 0] - origin[0], xy[:, 1] - origin[1]
            return np.stack([c * dx + s * dy, c * dy - s * dx], axis=1)

        clipped = clip_ahead(polygons, origin, yaw, extent, half_width)
        exact = PolygonLabeller.prepared(clipped, origin)
        parts = [(label, shapely.transform(g, to_base)) for label, g in clipped]
        width = max(1, math.ceil(extent / resolution - 1e-9))
        if not parts:
            return cls(np.zeros((1, width), np.uint8), 0.0, resolution, yaw)
        ymin = min(g.bounds[1] for _, g in parts)
        ymax = max(g.bounds[3] for _, g in parts)
        y0 = math.floor(ymin / resolution) * resolution
        height = max(1, math.ceil((ymax - y0) / resolution))
        grid = np.zeros((height, width), np.uint8)
        scale = (1 << _SHIFT) / resolution
        edges = []
        for label, geom in parts:
            for poly in shapely.get_parts(geom):
                if not isinstance(poly, shapely.Polygon):
                    continue
                rings = [poly.exterior, *poly.interiors]
                contours = []
                for ring in rings:
                    xy = shapely.get_coordinates(ring)
                    # OpenCV puts integer coordinates at cell centres.
                    px = xy[:, 0] * scale - (1 << (_SHIFT - 1))
                    py = (xy[:, 1] - y0) * scale - (1 << (_SHIFT - 1))
                    contours.append(np.rint(np.stack([px, py], 1)).astype(np.int32))
                cv2.fillPoly(grid, contours, int(label), lineType=cv2.LINE_8, shift=_SHIFT)
                edges += contours
        cv2.polylines(grid, edges, True, EDGE, _EDGE_THICKNESS, lineType=cv2.LINE_8, shift=_SHIFT)
        return cls(grid, y0, resolution, yaw, exact)

    def label(self, xy: F64) -> Labels:
        """Return uint8 ids (N,) of ground-frame points (N, 2); NaN points are background."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        x, y = xy[:, 0], xy[:, 1]
        inv = 1.0 / self.resolution
        u = (c * inv) * x + (s * inv) * y
        v = (c * inv) * y - (s * inv) * x - self.y0 * inv
        h, w = self.grid.shape
        with np.errstate(invalid="ignore"):
            ok = (u >= 0.0) & (u < w) & (v >= 0.0) & (v < h)
        out = np.zeros(x.shape, dtype=np.uint8)
        idx = v[ok].astype(np.intp) * w + u[ok].astype(np.intp)
        out[ok] = self.grid.ravel()[idx]
        near = np.flatnonzero(out == EDGE)
        if len(near):
            out[near] = self.exact.label(xy[near]) if self.exact is not None else 0
        return out


@dataclass(frozen=True, eq=False)
class PolygonLabeller:
    """Exact label ids of ground points from prepared shapely polygons (slower)."""

    parts: tuple[tuple[int, BaseGeometry], ...]
    """(label, polygon) in the local frame, later ones over earlier ones."""
    origin: tuple[float, float]
    """Local x, y (m) of the ground frame's origin (the base)."""

    @classmethod
    def clipped(
        cls,
        polygons: Sequence[tuple[int, BaseGeometry]],
        *,
        origin: tuple[float, float],
        yaw: float,
        extent: float,
        half_width: float = 20.0,
    ) -> PolygonLabeller:
        """Clip local-frame (label, polygon)s like `RasterLabeller.clipped`, and prepare them."""
        return cls.prepared(clip_ahead(polygons, origin, yaw, extent, half_width), origin)

    @classmethod
    def prepared(
        cls, parts: Sequence[tuple[int, BaseGeometry]], origin: tuple[float, float]
    ) -> PolygonLabeller:
        """Prepare already clipped local-frame (label, polygon)s for repeated queries."""
        for _, g in parts:
            shapely.prepare(g)
        return cls(tuple(parts), (float(origin[0]), float(origin[1])))

    def label(self, xy: F64) -> Labels:
        """Return uint8 ids (N,) of ground-frame points (N, 2); NaN points are background."""
        x, y = xy[:, 0] + self.origin[0], xy[:, 1] + self.origin[1]
        out = np.zeros(x.shape, dtype=np.uint8)
        for label, geom in self.parts:
            out[shapely.contains_xy(geom, x, y)] = label
        return out
