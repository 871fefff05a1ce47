"""The field map: crop-row and lane polygons from surveyed centrelines, and row-relative poses.

Each crop row is its centreline buffered by half the crop width with flat ends (mitred joins,
so a curved row is a chain of rectangles with no gaps or self-intersections). Unsurveyed
neighbour rows are the surveyed ones offset sideways by whole lane spacings, dropped where a
row already exists. A lane fills the space between two neighbouring crop rows: the ground
between their centrelines, minus the two crops. Surveys are read by `autolabel.survey`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry.base import BaseGeometry

from autolabel.errors import FieldMapError
from autolabel.geo import LocalFrame
from autolabel.ground import CROP, LANE, Ground, GroundLabeller, StraightRows, planar_pose
from autolabel.maplabel import PolygonLabeller, RasterLabeller
from autolabel.rowpose import Polylines, RowPose
from autolabel.survey import Centreline, check_centreline, read_centrelines

__all__ = [
    "DEFAULT_CROP_FRACTION",
    "DEFAULT_WINDOW",
    "Centreline",
    "FieldMap",
    "Region",
    "Row",
    "read_centrelines",
]

F64 = NDArray[np.float64]
DEFAULT_CROP_FRACTION = 0.49
"""Crop width as a fraction of the lane spacing when neither is given (the paper's value)."""
DEFAULT_WINDOW = 2.0
"""Arc length (m) of centreline fitted for the local row direction."""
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


@dataclass(frozen=True, eq=False)
class FieldMap:
    """Crop and lane polygons of a field in a local frame, and queries against them.

    Build with `FieldMap.build` (from centrelines) or `FieldMap.from_track`.
    """

    frame: LocalFrame
    centrelines: tuple[Centreline, ...]
    """The surveyed rows as given (WGS84)."""
    lane_spacing: float
    crop_width: float
    rows_each_side: int
    rows: tuple[Row, ...]
    regions: tuple[Region, ...]
    neighbours: dict[int, frozenset[int]]
    """Row id -> ids of the rows one lane away."""
    _index: Polylines = field(repr=False)

    @classmethod
    def build(
        cls,
        centrelines: Sequence[Centreline],
        frame: LocalFrame | None = None,
        *,
        lane_spacing: float = 1.25,
        crop_width: float | None = None,
        crop_fraction: float | None = None,
        rows_each_side: int = 1,
    ) -> FieldMap:
        """Build the map of surveyed centrelines.

        Args:
            centrelines: surveyed rows, each checked with `check_centreline`.
            frame: the local metric frame; default ENU at the first surveyed point.
            lane_spacing: centre of one crop row to the centre of the next (m).
            crop_width: width of a crop row (m); give this or `crop_fraction`.
            crop_fraction: crop width as a fraction of the lane spacing (default
                `DEFAULT_CROP_FRACTION` when neither is given).
            rows_each_side: unsurveyed neighbour rows generated on each side of a surveyed row.

        Raises:
            FieldMapError: for impossible geometry, duplicate row ids, or rows that cross or
                overlap.
        """
        if not centrelines:
            raise FieldMapError("survey: no rows to build a field map from")
        src = centrelines[0].source or "survey"
        width = _crop_width(src, lane_spacing, crop_width, crop_fraction)
        if rows_each_side < 0:
            raise FieldMapError(f"{src}: rows each side must be >= 0, got {rows_each_side}")
        ids = [c.row for c in centrelines]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise FieldMapError(f"{src}: row {dup[0]}: the id is used by more than one row")
        for c in centrelines:
            check_centreline(c)
        if frame is None:
            c0 = centrelines[0]
            frame = LocalFrame.enu(c0.lat[0], c0.lon[0], c0.alt[0])
        surveyed = [
            Row(c.row, frame.to_local(c.lat, c.lon, c.alt)[:, :2], True, c.row, 0)
            for c in centrelines
        ]
        _check_crossing(centrelines, surveyed, width)
        rows = surveyed + _generate(surveyed, lane_spacing, rows_each_side)
        crops = {r.id: _crop(r.line, width) for r in rows}
        regions = [Region(CROP, (r.id,), crops[r.id]) for r in rows]
        lanes, neighbours = _lanes(rows, crops, lane_spacing)
        regions += lanes
        index = Polylines([r.id for r in rows], [r.line for r in rows], [r.surveyed for r in rows])
        return cls(
            frame,
            tuple(centrelines),
            float(lane_spacing),
            width,
            int(rows_each_side),
            tuple(rows),
            tuple(regions),
            neighbours,
            index,
        )

    @property
    def row_ids(self) -> list[int]:
        """Ids of all rows, surveyed first."""
        return [r.id for r in self.rows]

    def row(self, row_id: int) -> Row:
        """Return the row with id `row_id`."""
        for r in self.rows:
            if r.id == row_id:
                return r
        raise KeyError(row_id)

    def geometry(self) -> dict[str, Any]:
        """Return the geometry parameters (lane spacing, crop width, rows each side)."""
        return {
            "lane_spacing_m": self.lane_spacing,
            "crop_width_m": self.crop_width,
            "rows_each_side": self.rows_each_side,
        }

    def row_pose(
        self, x: ArrayLike, y: ArrayLike, yaw: ArrayLike, window: float = DEFAULT_WINDOW
    ) -> RowPose:
        """Return the pose of bases at local (x, y) (m) with yaw (rad) relative to their row.

        The row is the nearest of the map's rows (surveyed or generated); `on_row` is True only
        over a surveyed row. See `autolabel.rowpose` for the definitions.
        """
        if not window > 0:
            raise FieldMapError(f"fit window must be > 0 m, got {window}")
        return self._index.pose(x, y, yaw, window=window, half_width=0.5 * self.lane_spacing)

    def ground(
        self,
        x: float,
        y: float,
        yaw: float,
        *,
        geometry: str = "local",
        extent: float = 5.0,
        window: float = DEFAULT_WINDOW,
        resolution: float | None = 0.01,
    ) -> Ground:
        """Return the ground one frame's camera sees, for a base at local (x, y) with yaw (rad).

        `local` (the paper's model): the row frame at the nearest centreline point (origin on
        the centreline abeam of the base, x along travel, y left, z up), holding straight rows
        (`StraightRows`) from row-frame x = 0 to `extent`; `T_ground_base` is (0, lateral
        offset, heading error). `map`: the local frame shifted to the base (origin under the
        base, axes east and north, z = 0 on the ground) with the map's curved polygons of the
        rows within `rows_each_side` lanes of the base's row, and the lanes between them,
        clipped to base-frame x in [0, extent] and rasterised at `resolution` metres
        (`RasterLabeller`), or exact shapely polygons when `resolution` is None
        (`PolygonLabeller`, slower); `T_ground_base` is (0, 0, yaw).

        Raises:
            FieldMapError: for an unknown geometry or an extent <= 0.
        """
        if not extent > 0:
            raise FieldMapError(f"extent must be > 0 m, got {extent}")
        pose = self.row_pose([x], [y], [yaw], window=window)
        if geometry == "local":
            labeller = StraightRows(
                self.lane_spacing, self.crop_width, self.rows_each_side, float(extent)
            )
            T = planar_pose(0.0, float(pose.lateral_offset[0]), float(pose.heading_error[0]))
            return Ground(T, labeller)
        if geometry == "map":
            polygons = self._nearby(int(pose.row[0]), float(pose.lateral_offset[0]))
            clip = {"origin": (x, y), "yaw": yaw, "extent": float(extent)}
            labeller: GroundLabeller = (
                PolygonLabeller.clipped(polygons, **clip)
                if resolution is None
                else RasterLabeller.clipped(polygons, resolution=resolution, **clip)
            )
            return Ground(planar_pose(0.0, 0.0, yaw), labeller)
        raise FieldMapError(f"unknown ground geometry {geometry!r}: give 'local' or 'map'")

    def _nearby(self, row: int, lateral: float) -> list[tuple[int, BaseGeometry]]:
        """Return (label, polygon) of the rows within `rows_each_side` lanes of `row`."""
        if row < 0 or abs(lateral) > (self.rows_each_side + 0.5) * self.lane_spacing:
            keep = set(self.row_ids)
        else:
            keep, edge = {row}, {row}
            for _ in range(self.rows_each_side):
                edge = {n for r in edge for n in self.neighbours.get(r, ())} - keep
                keep |= edge
        chosen = [g for g in self.regions if all(r in keep for r in g.rows)]
        # Lanes first: crops are drawn over them, so a shared edge is crop, as in StraightRows.
        chosen.sort(key=lambda g: g.label != LANE)
        return [(g.label, g.polygon) for g in chosen]


def _crop_width(src: str, spacing: float, width: float | None, fraction: float | None) -> float:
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


def _crop(line: F64, width: float) -> BaseGeometry:
    return shapely.buffer(
        shapely.LineString(line), 0.5 * width, cap_style="flat", join_style="mitre"
    )


def _check_crossing(cls: Sequence[Centreline], rows: Sequence[Row], width: float) -> None:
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


def _generate(surveyed: Sequence[Row], spacing: float, n: int) -> list[Row]:
    """Offset each surveyed row by 1..n lane spacings each side, where no row is yet."""
    taken = [shapely.LineString(r.line) for r in surveyed]
    next_id = max(r.id for r in surveyed) + 1
    out: list[Row] = []
    for k in range(1, n + 1):
        occupied = shapely.union_all(
            [shapely.buffer(g, 0.5 * spacing, cap_style="flat") for g in taken]
        )
        level: list[shapely.LineString] = []
        for r in surveyed:
            for side in (1, -1):
                offset = shapely.offset_curve(
                    shapely.LineString(r.line), side * k * spacing, join_style="mitre"
                )
                free = shapely.difference(offset, occupied)
                for part in shapely.get_parts(shapely.line_merge(free)):
                    if part.length < _MIN_PIECE or any(part.intersects(g) for g in level):
                        continue
                    out.append(Row(next_id, shapely.get_coordinates(part), False, r.id, side * k))
                    level.append(part)
                    next_id += 1
        taken += level
    return out


def _lanes(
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
    all_crops = shapely.union_all(list(crops.values()))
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
        lane = shapely.set_precision(shapely.difference(between, all_crops), _GRID)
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
