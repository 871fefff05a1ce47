"""`export_dataset`: write a dataset's frames or views in a training or viewing format."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from autolabel.dataset import Dataset, write_json
from autolabel.dataset.freshness import require_current, require_split_guard
from autolabel.errors import ExportError
from autolabel.export.annotate import ANNOTATION_FORMATS, annotated_rows, write_annotations
from autolabel.export.samples import TABLES, iter_samples, read_samples_table, splits_of

FORMATS = ("hf", "webdataset", "mcap", *ANNOTATION_FORMATS)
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
    """Refuse an output that is not ours to replace; remove an earlier export with --overwrite."""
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


@contextmanager
def _output(out: Path) -> Iterator[Path]:
    """Yield a temporary folder beside `out` to write in; on success it replaces `out`.

    On any failure the temporary folder (and parent folders this export made) are removed, and
    an earlier export at `out` is kept: a failed export leaves nothing behind.
    """
    made = [p for p in out.parents if not p.exists()]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.{os.getpid()}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
        if out.is_dir():
            shutil.rmtree(out)  # an earlier export, checked by _prepare
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for p in made:
            with suppress(OSError):
                p.rmdir()
        raise


def export_dataset(
    dataset: str | Path,
    fmt: str,
    output: str | Path,
    *,
    table: str = "frames",
    shard_mb: float = 256.0,
    overwrite: bool = False,
    advance: Callable[[int], None] | None = None,
    view_format: str = "jpeg",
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
        view_format: `jpeg` (the default) or `png`: how mcap stores the views' images.

    Returns:
        What was written; also recorded in the folder's export.json.
    """
    if fmt not in FORMATS:
        raise ExportError(f"--format {fmt!r}: give one of {', '.join(FORMATS)}")
    if not shard_mb > 0:
        raise ExportError(f"--shard-mb {shard_mb:g}: give a size > 0 MB")
    ds = Dataset(dataset)
    reads = ("project", "views") if fmt == "mcap" or table == "views" else ("project",)
    require_current(ds, (*reads, "split"), ExportError, "export")
    require_split_guard(ds, ExportError)
    step = advance or (lambda n: None)
    out = Path(output)
    if fmt == "mcap":
        from autolabel.export.mcap import write_mcap

        if not read_samples_table(ds, "frames").num_rows:
            raise ExportError(f"{ds.path(TABLES['frames'])}: no frames; nothing to export")
        _prepare(out, fmt, overwrite)
        samples = write_mcap(ds, out, step, view_format)
        return ExportResult(fmt, str(out), samples, 0, {"all": [out.name]})
    data = read_samples_table(ds, table)
    if fmt in ANNOTATION_FORMATS:
        return _export_annotations(ds, data, table, fmt, out, overwrite, step)
    splits = splits_of(data)
    names = [s for s in dict.fromkeys(splits) if s is not None]
    if not names:
        raise ExportError(
            f"{ds.path(TABLES[table])}: no {table} have a split ({splits.count(None)} guard or "
            "unposed rows); nothing to export: run 'autolabel split' with a shorter --guard"
        )
    _prepare(out, fmt, overwrite)
    limit = int(shard_mb * 1e6)
    files: dict[str, list[str]] = {}
    schema: Any = None
    if fmt == "hf":
        from autolabel.export.card import write_card
        from autolabel.export.hf import hf_schema, write_hf

        schema = hf_schema(data, table)
    with _output(out) as tmp:
        for split in sorted(names, key=lambda s: ("train", "val", "test", s).index(s)):
            rows = data.filter([s == split for s in splits])
            samples_ = iter_samples(ds, table, rows)
            if fmt == "hf":
                files[split] = write_hf(split, samples_, tmp, schema, limit, step)
            else:
                from autolabel.export.webdataset import write_webdataset

                files[split] = write_webdataset(split, samples_, tmp, limit, step)
        if fmt == "hf":
            write_card(tmp, table, files, schema, (ds.stage("split") or {}).get("params"))
        result = ExportResult(
            format=fmt,
            output=str(out),
            samples={s: splits.count(s) for s in files},
            skipped=splits.count(None),
            files=files,
        )
        _record(ds, tmp, out, table, result)
    return result


def _export_annotations(
    ds: Dataset,
    data: Any,
    table: str,
    fmt: str,
    out: Path,
    overwrite: bool,
    step: Callable[[int], None],
) -> ExportResult:
    """Write every row with a mask as pre-annotations for an annotation tool."""
    rows = annotated_rows(data)
    if not rows:
        raise ExportError(
            f"{ds.path(TABLES[table])}: no {table} have a mask; nothing to export: run "
            f"'autolabel {'project' if table == 'frames' else 'views'}' first"
        )
    _prepare(out, fmt, overwrite)
    with _output(out) as tmp:
        files = write_annotations(ds, table, rows, fmt, tmp, step)
        result = ExportResult(
            fmt, str(out), {"all": len(rows)}, data.num_rows - len(rows), {"all": files}
        )
        _record(ds, tmp, out, table, result)
    return result


def _record(ds: Dataset, tmp: Path, out: Path, table: str, result: ExportResult) -> None:
    """Write export.json: what was exported, the dataset named relative to the export."""
    split_params = (ds.stage("split") or {}).get("params")
    where = Path(os.path.relpath(ds.root.resolve(), out.resolve())).as_posix()
    write_json(
        tmp / RECORD,
        {
            "dataset": where,
            "dataset_name": ds.root.resolve().name,
            "table": table,
            "split": split_params,
            "tool": ds.manifest().get("tool"),
            **{**asdict(result), "output": out.name},
        },
    )
