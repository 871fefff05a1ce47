"""Field-map geometry: rows, crop polygons, generated neighbour rows and the lanes between.

All in a local metric frame, with shapely. A crop row is its centreline buffered by half the
crop width, flat ends and mitred joins (a curved row is a chain of rectangles without gaps or
self-intersections, and its area is crop width x centreline length). A generated row is a
surveyed centreline offset sideways by k lane spacings, minus the stretches within half a lane
spacing of a row already placed. Two rows are neighbours when one runs within 1.5 lane
spacings beside the other; their lane is the ground between the two centrelines (the
intersection of the one-sided buffers facing each other) minus the crops.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from autolabel.errors import FieldMapError
from autolabel.field.ground import LANE
from autolabel.field.survey import Centreline
from autolabel.geo import LocalFrame
from autolabel.rig import FieldDefaults

F64 = NDArray[np.float64]
DEFAULT_CROP_FRACTION = 0.49
"""Crop width as a fraction of the lane spacing when neither is given (the paper's value)."""
_BAND = 1.5
"""Rows closer than this many lane spacings are neighbours, with a lane between them."""
_GRID = 1e-6
"""Polygon vertices are snapped to this grid (m), dropping the near-duplicate vertices that
buffering and differences leave."""
_MIN_PIECE = 0.5
"""Generated rows (and shared row stretches) shorter than this (m) are dropped."""


@dataclass(frozen=True, eq=False)
class Row:
    """One crop row of the map, in the local frame."""

    id: int
    line: F64
    """Centreline (N, 2), local x, y in metres, in survey order."""
    surveyed: bool
    parent: int
    """The surveyed row this one was generated from (its own id when surveyed)."""
    offset: int
    """Lane spacings to the left of `parent` (0 when surveyed)."""


@dataclass(frozen=True, eq=False)
class Region:
    """A labelled polygon of the map: a crop row or the lane between two rows."""

    label: int
    """1 crop, 2 lane."""
    rows: tuple[int, ...]
    """(row,) for a crop, the two neighbouring rows for a lane."""
    polygon: BaseGeometry
    """Polygon or MultiPolygon in the local frame."""

    @property
    def row(self) -> int:
        """The (first) row id the region belongs to."""
        return self.rows[0]

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle with the polygon's precision grid, which shapely's pickling drops.

        A lane clipped in a worker process then snaps to the grid as it does here, so the
        labels do not depend on where a frame is labelled.
        """
        grid = float(shapely.get_precision(self.polygon))
        return (_unpickled_region, (self.label, self.rows, self.polygon, grid))


def _unpickled_region(
    label: int, rows: tuple[int, ...], polygon: BaseGeometry, grid: float
) -> Region:
    """Return a pickled `Region` with its polygon's precision grid set again.

    Its vertices are on that grid already, so setting it point by point moves none of them
    and keeps their order.
    """
    kept = shapely.set_precision(polygon, grid, mode="pointwise") if grid > 0 else polygon
    return Region(label, rows, kept)


def local_line(frame: LocalFrame, c: Centreline) -> F64:
    """Return a centreline's (N, 2) local x, y (m).

    A survey without heights is taken at the datum's height, which keeps x, y exact near it.
    """
    alt = c.alt if c.has_alt or frame.datum is None else np.full(len(c), frame.datum[2])
    return frame.to_local(c.lat, c.lon, alt)[:, :2]


def crop_width_of(src: str, spacing: float, width: float | None, fraction: float | None) -> float:
    """Return the crop width (m) from a width or a fraction of the spacing, checked."""
    if not spacing > 0:
        raise FieldMapError(f"{src}: lane spacing must be > 0 m, got {spacing}")
    if width is not None and fraction is not None:
        raise FieldMapError(f"{src}: give a crop width or a crop fraction, not both")
    if width is None:
        fraction = DEFAULT_CROP_FRACTION if fraction is None else fraction
        if not 0 < fraction < 1:
            raise FieldMapError(f"{src}: crop fraction must be in (0, 1), got {fraction}")
        width = fraction * spacing
    if not 0 < width < spacing:
        raise FieldMapError(
            f"{src}: crop width {width:g} m must be > 0 and smaller than the lane spacing "
            f"{spacing:g} m"
        )
    return float(width)


def crop_polygon(line: F64, width: float) -> BaseGeometry:
    """Return a centreline (N, 2) buffered by half `width`, flat ends, mitred joins."""
    return shapely.buffer(
        shapely.LineString(line), 0.5 * width, cap_style="flat", join_style="mitre"
    )


def check_crossing(cls: Sequence[Centreline], rows: Sequence[Row], width: float) -> None:
    """Check that surveyed rows neither cross themselves or each other nor overlap.

    Raises:
        FieldMapError: naming the file and the rows.
    """
    geoms = [shapely.LineString(r.line) for r in rows]
    for i, g in enumerate(geoms):
        if not g.is_simple:
            raise FieldMapError(f"{cls[i].where}: the row crosses itself; check the point order")
    tree = shapely.STRtree(geoms)
    pairs = tree.query(geoms, predicate="dwithin", distance=width)
    for i, j in pairs.T:
        if i >= j:
            continue
        b = rows[j].id
        if geoms[i].intersects(geoms[j]):
            p = shapely.intersection(geoms[i], geoms[j])
            q = shapely.get_coordinates(p)[0]
            raise FieldMapError(
                f"{cls[i].where}: crosses row {b} at local ({q[0]:.2f}, {q[1]:.2f}) m; "
                "check the row ids"
            )
        d = float(geoms[i].distance(geoms[j]))
        raise FieldMapError(
            f"{cls[i].where}: only {d:.2f} m from row {b}, closer than the crop width "
            f"{width:g} m; check the row ids, the lane spacing and the crop width"
        )


def generate_rows(surveyed: Sequence[Row], spacing: float, n: int) -> list[Row]:
    """Offset each surveyed row by 1..n lane spacings each side, where no row is yet."""
    taken = [shapely.LineString(r.line) for r in surveyed]
    next_id = max(r.id for r in surveyed) + 1
    out: list[Row] = []
    for k in range(1, n + 1):
        zones = shapely.buffer(taken, 0.5 * spacing, cap_style="flat")
        tree = shapely.STRtree(zones)
        level: list[shapely.LineString] = []
        for r in surveyed:
            for side in (1, -1):
                offset = shapely.offset_curve(
                    shapely.LineString(r.line), side * k * spacing, join_style="mitre"
                )
                near = tree.query(offset, predicate="intersects")
                free = shapely.difference(offset, shapely.union_all(zones[near]))
                free = shapely.remove_repeated_points(shapely.line_merge(free), 0.01)
                for part in shapely.get_parts(free):
                    if part.length < _MIN_PIECE or any(part.intersects(g) for g in level):
                        continue
                    out.append(Row(next_id, shapely.get_coordinates(part), False, r.id, side * k))
                    level.append(part)
                    next_id += 1
        taken += level
    return out


def lane_polygons(
    rows: Sequence[Row], crops: dict[int, BaseGeometry], spacing: float
) -> tuple[list[Region], dict[int, frozenset[int]]]:
    """Return the lanes between neighbouring rows, and each row's neighbours."""
    band = _BAND * spacing
    lines = [shapely.LineString(r.line) for r in rows]
    sides = [
        {
            s: shapely.buffer(g, s * band, cap_style="flat", join_style="mitre", single_sided=True)
            for s in (1, -1)
        }
        for g in lines
    ]
    tree = shapely.STRtree(lines)
    near = tree.query(lines, predicate="dwithin", distance=band)
    crop_list = np.array(list(crops.values()), dtype=object)
    crop_tree = shapely.STRtree(crop_list)
    lanes: list[Region] = []
    neighbours: dict[int, set[int]] = {r.id: set() for r in rows}
    for i, j in near.T:
        if i >= j:
            continue
        side_i = _side(sides[i], lines[j])
        side_j = _side(sides[j], lines[i])
        if side_i == 0 or side_j == 0:
            continue
        between = shapely.intersection(sides[i][side_i], sides[j][side_j])
        crops_here = shapely.union_all(crop_list[crop_tree.query(between, predicate="intersects")])
        lane = shapely.set_precision(shapely.difference(between, crops_here), _GRID)
        parts = [p for p in shapely.get_parts(lane) if p.area > 1e-6]
        if not parts:
            continue
        a, b = rows[i].id, rows[j].id
        neighbours[a].add(b)
        neighbours[b].add(a)
        geom = parts[0] if len(parts) == 1 else shapely.MultiPolygon(parts)
        lanes.append(Region(LANE, (a, b), geom))
    return lanes, {k: frozenset(v) for k, v in neighbours.items()}


def _side(bands: dict[int, BaseGeometry], other: BaseGeometry) -> int:
    """Return +1 (left) or -1 (right): which side of a row `other` runs along; 0 for neither."""
    left = shapely.intersection(bands[1], other).length
    right = shapely.intersection(bands[-1], other).length
    if max(left, right) < _MIN_PIECE:
        return 0
    return 1 if left >= right else -1


@dataclass(frozen=True)
class Geometry:
    """Field geometry as the user gave it; None means: from the field file, rig or default."""

    lane_spacing: float | None = None
    crop_width: float | None = None
    crop_fraction: float | None = None
    rows_each_side: int | None = None
    smooth_survey: float | None = None
    """Survey smoothing (m either side, `FieldMap.build`); None: none."""

    def given(self) -> dict[str, Any]:
        """Return the values that were given."""
        return {k: v for k, v in self.__dict__.items() if v is not None}

    def resolved(self, rig: FieldDefaults | None) -> dict[str, Any]:
        """Return all values: given ones first, then the rig's, then the defaults."""
        out: dict[str, Any] = {
            "lane_spacing": (
                self.lane_spacing
                if self.lane_spacing is not None
                else (rig.lane_spacing if rig else 1.25)
            ),
            "rows_each_side": (
                self.rows_each_side
                if self.rows_each_side is not None
                else (rig.rows_each_side if rig else 1)
            ),
        }
        if self.smooth_survey is not None:
            out["smooth_survey"] = self.smooth_survey
        if self.crop_width is not None:
            out["crop_width"] = self.crop_width
        elif self.crop_fraction is not None:
            out["crop_fraction"] = self.crop_fraction
        elif rig is not None and (rig.crop_fraction is None or self.lane_spacing is None):
            out["crop_width"] = rig.crop_width
        elif rig is not None:  # the rig's width is its default fraction of another spacing
            out["crop_fraction"] = rig.crop_fraction
        else:
            out["crop_fraction"] = DEFAULT_CROP_FRACTION
        return out
