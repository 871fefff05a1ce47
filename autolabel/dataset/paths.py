"""Resolve the file columns of a dataset's tables from any working directory.

`image_path` and `mask_path` are relative to the dataset folder, which is the folder that holds
frames.parquet and views.parquet; `read_resolved` turns them into absolute paths, so a table
read from anywhere (a notebook, a training job) opens its files.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc

from autolabel.dataset.files import read_table

PATH_COLUMNS = ("image_path", "mask_path")


def resolve_paths(table: pa.Table, root: str | Path) -> pa.Table:
    """Return `table` with its `*_path` columns made absolute under `root` (nulls stay null)."""
    prefix = Path(root).resolve().as_posix().rstrip("/") + "/"
    for name in PATH_COLUMNS:
        idx = table.schema.get_field_index(name)
        if idx >= 0:
            column = pc.binary_join_element_wise(prefix, table.column(name), "")
            table = table.set_column(idx, name, column)
    return table


def read_resolved(path: str | Path) -> pa.Table:
    """Read frames.parquet or views.parquet with absolute `image_path` and `mask_path`."""
    return resolve_paths(read_table(path), Path(path).parent)
