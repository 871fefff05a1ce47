"""The dataset's Parquet tables: their names, column helpers and the pose columns."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

FRAMES = "frames.parquet"
GNSS = "gnss.parquet"
VIEWS = "views.parquet"


def replace_columns(table: pa.Table, columns: dict[str, pa.Array | list[Any]]) -> pa.Table:
    """Return `table` with `columns` set (added, or replaced where the name exists)."""
    for name, values in columns.items():
        array = values if isinstance(values, pa.Array | pa.ChunkedArray) else pa.array(values)
        idx = table.schema.get_field_index(name)
        table = table.append_column(name, array) if idx < 0 else table.set_column(idx, name, array)
    return table


def float_column(table: pa.Table, name: str) -> NDArray[np.float64]:
    """Return a numeric column as float64, NaN for nulls, all NaN where the column is absent."""
    if name not in table.column_names:
        return np.full(table.num_rows, np.nan)
    column = table.column(name).cast(pa.float64()).fill_null(np.nan)
    return np.asarray(column.to_numpy(), dtype=np.float64)


@dataclass(frozen=True)
class FramePoses:
    """The base poses of a frames table in the local frame: metres and radians, NaN if none."""

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    yaw: NDArray[np.float64]
    roll: NDArray[np.float64]
    """Measured roll, 0 where the heading source measured none."""
    pitch: NDArray[np.float64]
    """Measured pitch, 0 where the heading source measured none."""

    @classmethod
    def of(cls, table: pa.Table) -> FramePoses:
        """Read the pose columns written by the extract stage."""
        return cls(
            float_column(table, "x_m"),
            float_column(table, "y_m"),
            np.radians(float_column(table, "yaw_deg")),
            np.nan_to_num(np.radians(float_column(table, "roll_deg"))),
            np.nan_to_num(np.radians(float_column(table, "pitch_deg"))),
        )

    @property
    def posed(self) -> NDArray[np.bool_]:
        """True for frames that have a pose."""
        return np.isfinite(self.x) & np.isfinite(self.y) & np.isfinite(self.yaw)


VIEW_COLUMNS = (
    "view_id",
    "recording",
    "frame_id",
    "stamp_ns",
    "image_path",
    "mask_path",
    "fov_deg",
    "width",
    "height",
    "relative_to",
    "yaw_deg",
    "pitch_deg",
    "roll_deg",
    "row_angle_deg",
    "heading_error_deg",
    "lateral_offset_m",
    "class",
    "background_fraction",
    "crop_fraction",
    "lane_fraction",
    "valid_fraction",
    "seed",
)
"""The columns of views.parquet, in order (an empty table has them too)."""
VIEW_TYPES = {
    "view_id": pa.string(),
    "recording": pa.string(),
    "stamp_ns": pa.int64(),
    "image_path": pa.string(),
    "mask_path": pa.string(),
    "width": pa.int32(),
    "height": pa.int32(),
    "relative_to": pa.string(),
    "class": pa.string(),
    "seed": pa.int64(),
}
"""Column types other than float64 (frame_id keeps the type it has in frames.parquet)."""
