"""`export_dataset`: write a dataset's frames or views in a training or viewing format."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from autolabel.dataset import Dataset, write_json
from autolabel.dataset.freshness import require_current, require_split_guard
from autolabel.errors import ExportError
from autolabel.export.samples import iter_samples, read_samples_table, splits_of

FORMATS = ("hf", "webdataset", "mcap")
RECORD = "export.json"
"""What an export folder records about itself (and what --overwrite looks for)."""


@dataclass(frozen=True)
class ExportResult:
    """What an export wrote."""

    format: str
    output: str
    samples: dict[str, int]
    """Samples per split (mcap: messages per kind: frames, masks, poses, fixes, views, field)."""
    skipped: int
    """Rows without a split (guard frames, frames without a row pose)."""
    files: dict[str, list[str]]
    """Files written per split (relative to the output folder; the file itself for mcap)."""


def _prepare(out: Path, fmt: str, overwrite: bool) -> None:
    if fmt == "mcap":
        if out.exists() and (out.is_dir() or not overwrite):
            raise ExportError(f"{out}: exists already; give --overwrite to replace it")
        return
    if out.is_file():
        raise ExportError(f"{out}: is a file; give a folder for --format {fmt}")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise ExportError(f"{out}: exists and is not empty; give --overwrite to replace it")
        if not (out / RECORD).is_file():
            raise ExportError(f"{out}: holds no {RECORD}, so it is not an export; not removing it")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)


def export_dataset(
    dataset: str | Path,
    fmt: str,
    output: str | Path,
    *,
    table: str = "frames",
    shard_mb: float = 256.0,
    overwrite: bool = False,
    advance: Callable[[int], None] | None = None,
) -> ExportResult:
    """Export a dataset's frames or views (with masks, split and columns).

    Args:
        dataset: The dataset folder.
        fmt: `hf` (Parquet shards for Hugging Face datasets), `webdataset` (tar shards) or
            `mcap` (one file for Foxglove: frames, masks, poses, fixes, field map, views).
        output: The folder to write (`hf`, `webdataset`) or the .mcap file.
        table: `frames` or `views` (`hf`, `webdataset`; mcap holds both).
        shard_mb: Size of a shard, MB (`hf`, `webdataset`).
        overwrite: Replace an earlier export at `output`.
        advance: Progress callback, one unit per sample.

    Returns:
        What was written; also recorded in the folder's export.json.
    """
    if fmt not in FORMATS:
        raise ExportError(f"--format {fmt!r}: give one of {', '.join(FORMATS)}")
    if not shard_mb > 0:
        raise ExportError(f"--shard-mb {shard_mb:g}: give a size > 0 MB")
    ds = Dataset(dataset)
    manifest = ds.manifest()
    reads = ("project", "views") if fmt == "mcap" or table == "views" else ("project",)
    require_current(ds, (*reads, "split"), ExportError, "export")
    require_split_guard(ds, ExportError)
    step = advance or (lambda n: None)
    out = Path(output)
    if fmt == "mcap":
        from autolabel.export.mcap import write_mcap

        _prepare(out, fmt, overwrite)
        samples = write_mcap(ds, out, step)
        return ExportResult(fmt, str(out), samples, 0, {"all": [out.name]})
    data = read_samples_table(ds, table)
    splits = splits_of(data)
    names = [s for s in dict.fromkeys(splits) if s is not None]
    _prepare(out, fmt, overwrite)
    limit = int(shard_mb * 1e6)
    files: dict[str, list[str]] = {}
    schema: Any = None
    if fmt == "hf":
        from autolabel.export.hf import hf_schema, write_card, write_hf

        schema = hf_schema(data, table)
    for split in sorted(names, key=lambda s: ("train", "val", "test", s).index(s)):
        rows = data.filter([s == split for s in splits])
        samples_ = iter_samples(ds, table, rows)
        if fmt == "hf":
            files[split] = write_hf(split, samples_, out, schema, limit, step)
        else:
            from autolabel.export.webdataset import write_webdataset

            files[split] = write_webdataset(split, samples_, out, limit, step)
    if fmt == "hf":
        write_card(out, table, files, table == "views")
    result = ExportResult(
        format=fmt,
        output=str(out),
        samples={s: splits.count(s) for s in files},
        skipped=splits.count(None),
        files=files,
    )
    split_params = (ds.stage("split") or {}).get("params")
    write_json(
        out / RECORD,
        {
            "dataset": str(ds.root.resolve()),
            "table": table,
            "split": split_params,
            "tool": manifest.get("tool"),
            **asdict(result),
        },
    )
    return result
