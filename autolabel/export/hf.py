"""Hugging Face Parquet shards: `data/<split>-<n>.parquet` with the images and masks embedded.

The schema carries the `datasets` features (`Image` for `image` and `mask`, a `ClassLabel` for
the views' `class`, plain values for the angle and pose columns) in the Parquet metadata, as
`datasets` itself writes them, so `load_dataset("parquet", data_dir=OUT)` and the Hub read the
shards with their features; `card.py` writes the README.md dataset card. `val` is
written as the Hub's `validation`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from autolabel.atomic import atomic_path
from autolabel.errors import ExportError
from autolabel.export.samples import CLASSES, PATHS, Sample, shards

HF_SPLITS = {"val": "validation"}
"""The Hub's names of our splits (`datasets` reads `val` files as `validation`)."""


def _datasets() -> Any:
    try:
        import datasets
    except ImportError as err:
        raise ExportError(
            "--format hf needs the Hugging Face datasets package: pip install 'autolabel[hf]'"
        ) from err
    return datasets


def hf_schema(table: pa.Table, name: str) -> pa.Schema:
    """Return the Arrow schema (with `datasets` features) of an export of `table`."""
    datasets = _datasets()
    fields = [f for f in table.schema if f.name not in PATHS]
    plain = datasets.Features.from_arrow_schema(pa.schema(fields))
    features: dict[str, Any] = {"image": datasets.Image(), "mask": datasets.Image()}
    for f in fields:
        if name == "views" and f.name == "class":
            features[f.name] = datasets.ClassLabel(names=list(CLASSES))
        else:
            features[f.name] = plain[f.name]
    schema: pa.Schema = datasets.Features(features).arrow_schema
    return schema


def _batch(shard: list[Sample], schema: pa.Schema) -> pa.Table:
    def image(s: Sample, data: bytes | None, ext: str) -> dict[str, Any] | None:
        return None if data is None else {"bytes": data, "path": f"{s.key}.{ext}"}

    columns: dict[str, list[Any]] = {
        "image": [image(s, s.image, s.image_ext) for s in shard],
        "mask": [image(s, s.mask, "png") for s in shard],
    }
    for name in schema.names[2:]:
        values = [s.columns.get(name) for s in shard]
        if name == "class" and pa.types.is_integer(schema.field(name).type):
            values = [None if v is None else CLASSES.index(v) for v in values]
        columns[name] = values
    return pa.table(columns, schema=schema)


def write_hf(
    split: str,
    samples: Iterable[Sample],
    out: Path,
    schema: pa.Schema,
    shard_bytes: int,
    advance: Callable[[int], None],
) -> list[str]:
    """Write one split's samples as Parquet shards of about `shard_bytes`; return their names."""
    names: list[str] = []
    for shard in shards(samples, shard_bytes):
        name = f"data/{HF_SPLITS.get(split, split)}-{len(names):05d}.parquet"
        with atomic_path(out / name) as tmp:
            pq.write_table(_batch(shard, schema), tmp, compression="zstd")
        advance(len(shard))
        names.append(name)
    return names
