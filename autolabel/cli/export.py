"""`autolabel export`: a dataset as Hugging Face Parquet, WebDataset tars or an MCAP file."""

from __future__ import annotations

from pathlib import Path

import click
import pyarrow as pa
import pyarrow.parquet as pq

from autolabel.cli.common import progress, say
from autolabel.cli.options import FOLDER, overwrite_option, quiet_option
from autolabel.dataset import FRAMES, VIEWS, Dataset
from autolabel.export import FORMATS, export_dataset
from autolabel.export.annotate import ANNOTATION_FORMATS


@click.command("export")
@click.argument("dataset", type=FOLDER)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(FORMATS),
    required=True,
    help="hf: Parquet shards for Hugging Face datasets; webdataset: tar shards; mcap: one "
    "file for Foxglove (frames, masks, poses, fixes, field map, views); labelme, cvat (CVAT for "
    "images 1.1 XML), coco (RLE): the masks as pre-annotations with their images, to correct "
    "in an annotation tool and read back with 'autolabel evaluate --labels'.",
)
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path),
    required=True,
    help="Folder to write (hf, webdataset), or the .mcap file.",
)
@click.option(
    "--table",
    type=click.Choice(["frames", "views"]),
    default="frames",
    show_default=True,
    help="Export the frames or the virtual views (mcap holds both).",
)
@click.option(
    "--shard-mb",
    type=click.FloatRange(min=0, min_open=True),
    default=256.0,
    show_default=True,
    help="Size of a shard, MB (hf, webdataset).",
)
@click.option(
    "--view-format",
    type=click.Choice(["jpeg", "png"]),
    default="jpeg",
    show_default=True,
    help="How mcap stores the views' images: JPEG (quality 90, a tenth of the size) or the "
    "stored PNG.",
)
@overwrite_option("Replace an earlier export at --output.")
@quiet_option
def export_command(
    dataset: Path,
    fmt: str,
    output: Path,
    table: str,
    shard_mb: float,
    view_format: str,
    overwrite: bool,
    quiet: bool,
) -> None:
    """Export a dataset's images, masks, split and columns for training or viewing.

    Samples are split by the split column (autolabel split); without one all are train.
    The annotation formats (labelme, cvat, coco) hold every frame or view with a mask.
    """
    table_path = Dataset(dataset).path(VIEWS if table == "views" and fmt != "mcap" else FRAMES)
    try:
        rows: int | None = pq.read_metadata(table_path).num_rows
    except (OSError, pa.ArrowInvalid):
        rows = None  # export_dataset says what is missing
    with progress(rows, f"export {fmt}", quiet, unit="sample") as advance:
        r = export_dataset(
            dataset,
            fmt,
            output,
            table=table,
            shard_mb=shard_mb,
            overwrite=overwrite,
            advance=advance,
            view_format=view_format,
        )
    counts = ", ".join(f"{s} {n}" for s, n in r.samples.items())
    if fmt == "mcap":
        size = output.stat().st_size / 1e6
        say(quiet, f"export mcap: {counts} messages -> {output} ({size:.1f} MB)")
        return
    if fmt in ANNOTATION_FORMATS:
        say(quiet, f"export {fmt}: {counts} {table} with masks ({r.skipped} without) -> {output}")
        return
    nfiles = sum(len(f) for f in r.files.values())
    say(quiet, f"export {fmt}: {counts} ({r.skipped} without a split), {nfiles} shards -> {output}")
