"""The field map: crop-row and lane polygons from surveyed centrelines, and row-relative poses.

`FieldMap` ties the pieces together: surveys are read by `autolabel.field.survey` (or the track is
split into rows by `autolabel.field.from_track`), polygons are built by `autolabel.field.geometry`,
row-relative poses come from `autolabel.field.rowpose`, and the curved-map ground labellers from
`autolabel.field.maplabel`. GeoJSON and dataset I/O live in `autolabel.field.io`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry.base import BaseGeometry

from autolabel.errors import FieldMapError
from autolabel.field.from_track import dedupe, split_track
from autolabel.field.geometry import (
    DEFAULT_CROP_FRACTION,
    Region,
    Row,
    check_crossing,
    crop_polygon,
    crop_width_of,
    generate_rows,
    lane_polygons,
    local_line,
)
from autolabel.field.ground import CROP, LANE, Ground, GroundLabeller, StraightRows, planar_pose
from autolabel.field.maplabel import LookAhead, PolygonLabeller, RasterLabeller
from autolabel.field.mapwindow import windows_for
from autolabel.field.rowpose import Polylines, RowPose
from autolabel.field.smooth import smooth_line
from autolabel.field.survey import Centreline, check_centreline, read_centrelines
from autolabel.field.windowed import WindowedRaster
from autolabel.geo import LocalFrame

__all__ = [
    "DEFAULT_CROP_FRACTION",
    "DEFAULT_WINDOW",
    "Centreline",
    "FieldMap",
    "Region",
    "Row",
    "local_line",
    "read_centrelines",
]

F64 = NDArray[np.float64]
DEFAULT_WINDOW = 2.0
"""Arc length (m) of centreline fitted for the local row direction."""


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
    smooth_survey: float = 0.0
    """Half-width (m) of the local fit the surveyed centrelines were smoothed with (0: none)."""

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
        smooth_survey: float = 0.0,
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
            smooth_survey: fit each surveyed centreline locally over this many metres of row either
                side of every point (`autolabel.field.smooth`) before building the polygons; 0
                keeps the points as surveyed. The centrelines themselves are kept as given.

        Raises:
            FieldMapError: for impossible geometry, duplicate row ids, or rows that cross or
                overlap.
        """
        if not centrelines:
            raise FieldMapError("survey: no rows to build a field map from")
        src = centrelines[0].source or "survey"
        width = crop_width_of(src, lane_spacing, crop_width, crop_fraction)
        if rows_each_side < 0:
            raise FieldMapError(f"{src}: rows each side must be >= 0, got {rows_each_side}")
        if not 0 <= smooth_survey < np.inf:
            raise FieldMapError(f"{src}: survey smoothing must be >= 0 m, got {smooth_survey}")
        ids = [c.row for c in centrelines]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise FieldMapError(f"{src}: row {dup[0]}: the id is used by more than one row")
        for c in centrelines:
            check_centreline(c)
        if frame is None:
            c0 = centrelines[0]
            frame = LocalFrame.enu(c0.lat[0], c0.lon[0], c0.alt[0])
        xy = [smooth_line(local_line(frame, c), smooth_survey) for c in centrelines]
        surveyed = [Row(c.row, p, True, c.row, 0) for c, p in zip(centrelines, xy, strict=True)]
        check_crossing(centrelines, surveyed, width)
        rows = surveyed + generate_rows(surveyed, lane_spacing, rows_each_side)
        crops = {r.id: crop_polygon(r.line, width) for r in rows}
        regions = [Region(CROP, (r.id,), crops[r.id]) for r in rows]
        lanes, neighbours = lane_polygons(rows, crops, lane_spacing)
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
            float(smooth_survey),
        )

    @classmethod
    def from_track(
        cls,
        frame: LocalFrame,
        tracks: Sequence[F64],
        *,
        lane_spacing: float = 1.25,
        crop_width: float | None = None,
        crop_fraction: float | None = None,
        rows_each_side: int = 1,
        turn_radius: float = 8.0,
        min_length: float = 5.0,
        smooth: float = 2.0,
        where: str = "the track",
    ) -> FieldMap:
        """Build a map from a robot's own RTK track: (N, 3) x, y, z (m) per drive, in `frame`.

        For drives straight and centred along each row (see `autolabel.field.from_track`): the
        track is split into rows where it turns tighter than `turn_radius` m, smoothed over
        `smooth` m, and rows shorter than `min_length` m are dropped. Rows are numbered 1, 2,
        ... in the order they were first driven.

        Raises:
            FieldMapError: when the dataset has no local frame or no straight stretch.
        """
        lines = [
            line
            for t in tracks
            for line in split_track(
                t[:, 0], t[:, 1], turn_radius=turn_radius, min_length=min_length, smooth=smooth
            )
        ]
        lines = dedupe(lines, lane_spacing, min_length)
        if not lines:
            raise FieldMapError(
                f"{where}: no straight stretch of {min_length:g} m or more; give a survey"
            )
        rows = []
        for i, line in enumerate(lines, start=1):
            lla = frame.to_wgs84(np.column_stack([line, np.zeros(len(line))]))
            rows.append(Centreline.from_points(i, lla[:, 0], lla[:, 1], lla[:, 2], where))
        return cls.build(
            rows,
            frame,
            lane_spacing=lane_spacing,
            crop_width=crop_width,
            crop_fraction=crop_fraction,
            rows_each_side=rows_each_side,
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
        """Return the geometry parameters; the survey smoothing only when there is one."""
        out: dict[str, Any] = {
            "lane_spacing_m": self.lane_spacing,
            "crop_width_m": self.crop_width,
            "rows_each_side": self.rows_each_side,
        }
        if self.smooth_survey > 0:
            out["smooth_survey_m"] = self.smooth_survey
        return out

    def row_pose(
        self, x: ArrayLike, y: ArrayLike, yaw: ArrayLike, window: float = DEFAULT_WINDOW
    ) -> RowPose:
        """Return the pose of bases at local (x, y) (m) with yaw (rad) relative to their row.

        The row is the nearest of the map's rows (surveyed or generated); `on_row` is True only
        over a surveyed row. See `autolabel.field.rowpose` for the definitions.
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
            rows = StraightRows(
                self.lane_spacing, self.crop_width, self.rows_each_side, float(extent)
            )
            T = planar_pose(0.0, float(pose.lateral_offset[0]), float(pose.heading_error[0]))
            return Ground(T, rows)
        if geometry == "map":
            polygons = self._nearby(int(pose.row[0]), float(pose.lateral_offset[0]))
            origin = (float(x), float(y))
            labeller: GroundLabeller
            ahead = LookAhead(origin, yaw, float(extent))
            if resolution is None:
                labeller = PolygonLabeller.clipped(polygons, ahead)
            else:
                # The map is static: frames share windows of it drawn once (mapwindow).
                shared = windows_for(self, polygons, resolution).cover(ahead)
                if shared is None:
                    labeller = RasterLabeller.clipped(polygons, ahead, resolution)
                else:
                    labeller = WindowedRaster(polygons, ahead, resolution, shared)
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
