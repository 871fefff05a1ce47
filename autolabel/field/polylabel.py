"""The map's polygons clipped to one frame's look-ahead, and labelled exactly by shapely.

`LookAhead.clip` keeps the parts of local-frame polygons inside a base's look-ahead box
(base-frame x in [0, extent], |y| <= half_width); `PolygonLabeller` labels ground points
by shapely's `contains_xy` on them, exact but slower than
`autolabel.field.maplabel.RasterLabeller`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from autolabel.field.ground import Labels

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class LookAhead:
    """A base's look-ahead box: base-frame x in [0, extent], |y| <= half_width (m).

    The base stands at local `origin` with heading `yaw` (rad). Both curved-map labellers
    clip the field's polygons to it, so they take it as one argument.
    """

    origin: tuple[float, float]
    yaw: float
    extent: float
    half_width: float = 20.0

    def clip(self, polygons: Sequence[tuple[int, BaseGeometry]]) -> list[tuple[int, BaseGeometry]]:
        """Return the parts of local-frame (label, polygon)s inside the box, in the local frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        e, h = self.extent, self.half_width
        corners = np.array([[0.0, -h], [e, -h], [e, h], [0.0, h]])
        box = shapely.Polygon(
            np.stack(
                [
                    self.origin[0] + c * corners[:, 0] - s * corners[:, 1],
                    self.origin[1] + s * corners[:, 0] + c * corners[:, 1],
                ],
                1,
            )
        )
        # One GEOS call per predicate over every polygon (the same geometries as one by one).
        geoms = np.empty(len(polygons), dtype=object)
        geoms[:] = [g for _, g in polygons]
        hit = np.flatnonzero(shapely.intersects(geoms, box))
        parts = shapely.intersection(geoms[hit], box)
        keep = ~shapely.is_empty(parts) & (shapely.area(parts) > 0)
        return [(polygons[i][0], p) for i, p, k in zip(hit.tolist(), parts, keep, strict=True) if k]


@dataclass(frozen=True, eq=False)
class PolygonLabeller:
    """Exact label ids of ground points from prepared shapely polygons (slower)."""

    parts: tuple[tuple[int, BaseGeometry], ...]
    """(label, polygon) in the local frame, later ones over earlier ones."""
    origin: tuple[float, float]
    """Local x, y (m) of the ground frame's origin (the base)."""

    @classmethod
    def clipped(
        cls, polygons: Sequence[tuple[int, BaseGeometry]], ahead: LookAhead
    ) -> PolygonLabeller:
        """Clip local-frame (label, polygon)s to a base's look-ahead, and prepare them."""
        return cls.prepared(ahead.clip(polygons), ahead.origin)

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
