"""The samples an export writes: one per frame or view, with its split, bytes and columns.

Images and masks are the dataset's files, byte for byte (a recorded JPEG stays that JPEG). The
`split` column of `autolabel split` decides each sample's split; without it every sample is
`train`, and samples the split dropped (guard frames, frames without a row pose) are left out.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa

from autolabel.dataset import FRAMES, VIEWS, Dataset
from autolabel.errors import ExportError

TABLES = {"frames": FRAMES, "views": VIEWS}
PATHS = ("image_path", "mask_path", "split")
"""Columns that become the sample's files and split rather than its metadata."""
CLASSES = ("left", "straight", "right")
"""The views' `class` values, in class-label order."""


@dataclass(frozen=True)
class Sample:
    """One frame or view: a key safe in file names, its split, image and mask bytes, columns."""

    key: str
    split: str
    image: bytes
    image_ext: str
    """`jpg` or `png`, from the stored file."""
    mask: bytes | None
    """uint8 label ids as PNG; None where the frame or view has no mask."""
    columns: dict[str, Any]
    """Every other column of the row (no paths, no split)."""


def read_samples_table(ds: Dataset, table: str) -> pa.Table:
    """Return the frames or views table of a dataset, with a clear error for others."""
    if table not in TABLES:
        raise ExportError(f"--table {table!r}: give one of {', '.join(TABLES)}")
    path = ds.path(TABLES[table])
    if not path.is_file():
        raise ExportError(f"{path}: not found; run 'autolabel {table}' first")
    data = ds.read(TABLES[table])
    if "split" not in data.column_names and (ds.stage("split") or {}).get("complete"):
        # A stage rewrote the table after the split: exporting it all as train would leak.
        raise ExportError(
            f"{path}: has no split column although the dataset was split; "
            "run 'autolabel split' again"
        )
    return data


def splits_of(table: pa.Table) -> list[str | None]:
    """Return each row's split: the `split` column, else `train` for every row."""
    if "split" not in table.column_names:
        return ["train"] * table.num_rows
    return list(table.column("split").to_pylist())


def sample_key(table: str, row: dict[str, Any]) -> str:
    """Return a sample's key: the frame or view id with dots made underscores.

    WebDataset splits a member's name at its first dot into key and extension.
    """
    ident = str(row["view_id"] if table == "views" else row["frame_id"])
    return ident.replace(".", "_")


def iter_samples(ds: Dataset, table: str, data: pa.Table) -> Iterator[Sample]:
    """Yield the samples of `data` (a frames or views table) that have a split, in order."""
    for row, split in zip(data.to_pylist(), splits_of(data), strict=True):
        if split is None:
            continue
        image = Path(row["image_path"])
        mask = row.get("mask_path")
        yield Sample(
            key=sample_key(table, row),
            split=split,
            image=read_stored(ds, image.as_posix()),
            image_ext="jpg" if image.suffix.lower() in (".jpg", ".jpeg") else "png",
            mask=read_stored(ds, mask) if mask else None,
            columns={k: v for k, v in row.items() if k not in PATHS},
        )


def read_stored(ds: Dataset, relative: str) -> bytes:
    """Return the bytes of a file the dataset lists; one line naming it when it is gone."""
    path = ds.path(relative)
    try:
        return path.read_bytes()
    except FileNotFoundError as err:
        raise ExportError(f"{path}: not found; re-run the stage that writes it") from err


def shards(samples: Iterable[Sample], limit: int) -> Iterator[list[Sample]]:
    """Group consecutive samples into shards of at most `limit` bytes (one sample at least)."""
    shard: list[Sample] = []
    size = 0
    for s in samples:
        n = len(s.image) + len(s.mask or b"") + 1024
        if shard and size + n > limit:
            yield shard
            shard, size = [], 0
        shard.append(s)
        size += n
    if shard:
        yield shard
