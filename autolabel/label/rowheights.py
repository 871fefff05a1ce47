"""Canopy heights per field row, as one frame's labeller holds its rows (`canopy.Layer`).

A user gives heights by field row id (`[field] canopy_heights`, `--canopy-heights ROW=M,...`);
the rows not listed stand the single height (`canopy_height_m`). A frame's labeller knows its
rows differently: straight rows as -n .. n around the row under the robot, a curved-map
labeller as its crop polygons. `frame_layer` names the field row of each: for straight rows
the map's row nearest each row's position abeam of the base (as the canopy fit names them,
`refine.canopy_rows`; a position over a quarter spacing from every map row keeps the single
height), for the curved map the map's crop region that holds a point of each polygon.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import shapely

from autolabel.field.fieldmap import FieldMap
from autolabel.field.ground import CROP, Ground, StraightRows
from autolabel.label.canopy import Layer, crop_parts

RowHeights = tuple[tuple[int, float], ...]
"""(field row id, canopy height m) pairs, sorted by row id."""


def row_heights(table: Mapping[Any, Any] | str | None, where: str) -> RowHeights:
    """Return a {row id: height (m)} table as sorted pairs, or raise ValueError naming `where`.

    Row ids may be given as strings (TOML and JSON keys are); heights are finite and >= 0. A
    string is the command line's form, `ROW=M,ROW=M`.
    """
    if table is None:
        return ()
    if isinstance(table, str):
        pairs = [item.partition("=") for item in table.split(",") if item.strip()]
        if not pairs or any(not sep for _, sep, _ in pairs):
            raise ValueError(f"{where}: {table!r}: give ROW=M pairs, e.g. 3=0.25,4=0.3")
        table = {row.strip(): _number(h, where) for row, _, h in pairs}
    if not isinstance(table, Mapping):
        raise ValueError(f"{where}: expected a table of row id = height (m), got {table!r}")
    out: dict[int, float] = {}
    for key, value in table.items():
        try:
            row = int(key)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: row id {key!r} is not a whole number") from None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{where}: row {row}: height {value!r} is not a number (m)")
        if not 0 <= value < math.inf:
            raise ValueError(f"{where}: row {row}: height {value} m: give 0 or more")
        out[row] = float(value)
    return tuple(sorted(out.items()))


def _number(text: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{where}: height {text.strip()!r} is not a number (m)") from None


def recorded(rows: RowHeights) -> dict[str, float]:
    """Return per-row heights as a stage records them (JSON keys are strings)."""
    return {str(row): height for row, height in rows}


def frame_layer(
    fmap: FieldMap,
    ground: Ground,
    base: tuple[float, float, float],
    height: float,
    rows: RowHeights,
    window: float,
) -> float | Layer:
    """Return the canopy a frame's labeller labels with: `height`, or a `Layer` of its rows.

    `base`: the base's local x, y (m) and yaw (rad); `window`: the row-pose fit's (m).
    """
    if not rows:
        return height
    heights = dict(rows)
    labeller = ground.labeller
    if isinstance(labeller, StraightRows):
        ids = straight_row_ids(fmap, base, labeller.rows_each_side, window)
        return Layer(height, tuple(heights.get(r, height) if r >= 0 else height for r in ids))
    parts = crop_parts(labeller)
    if parts is None:
        return height
    polys, _ = parts
    crops = [g for g in fmap.regions if g.label == CROP]
    regions = np.empty(len(crops), dtype=object)
    regions[:] = [g.polygon for g in crops]
    out = []
    for poly in polys:
        held = np.flatnonzero(shapely.intersects(regions, shapely.point_on_surface(poly)))
        row = crops[int(held[0])].rows[0] if len(held) else -1
        out.append(heights.get(row, height))
    return Layer(height, tuple(out))


def straight_row_ids(
    fmap: FieldMap, base: tuple[float, float, float], n: int, window: float
) -> tuple[int, ...]:
    """Return the field row id of straight rows -n .. n at a base (-1: no map row there)."""
    x, y, yaw = base
    pose = fmap.row_pose([x], [y], [yaw], window=window)
    lat, d = float(pose.lateral_offset[0]), float(pose.direction[0])
    # The centreline point abeam of the base, then the rows' positions to its left (+y).
    cx, cy = x + lat * math.sin(d), y - lat * math.cos(d)
    s = fmap.lane_spacing
    ks = np.arange(-n, n + 1)
    px, py = cx - ks * s * math.sin(d), cy + ks * s * math.cos(d)
    beside = fmap.row_pose(px, py, np.full(len(ks), d), window=window)
    ok = (beside.row >= 0) & (np.abs(beside.lateral_offset) < 0.25 * s)
    return tuple(int(r) if g else -1 for r, g in zip(beside.row, ok, strict=True))
