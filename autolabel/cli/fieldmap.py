"""`autolabel fieldmap`: crop-row and lane polygons from a survey, and row-relative poses."""

from __future__ import annotations

from pathlib import Path

import click

from autolabel.cli.common import progress, say
from autolabel.cli.options import (
    FILE,
    FOLDER,
    NEW_FILE,
    output_option,
    overwrite_option,
    quiet_option,
    rig_option,
    row_options,
)
from autolabel.field.fieldmap import DEFAULT_WINDOW
from autolabel.field.geometry import Geometry
from autolabel.rig import load_rig
from autolabel.stages.fieldmap import make_fieldmap


@click.command()
@click.argument("centrelines", required=False, type=FILE)
@output_option("Field map GeoJSON (WGS84) to write.", required=True)
@click.option(
    "--dataset",
    type=FOLDER,
    default=None,
    help="Use this dataset's local frame, check the survey against its track, and add the "
    "row-relative pose columns to its frames.parquet.",
)
@click.option(
    "--from-track",
    type=FOLDER,
    default=None,
    help="No survey: take the rows from this dataset's own RTK track (straight, centred drives).",
)
@row_options(
    "Centre of one crop row to the next, m (default: rig, else 1.25).",
    "Crop row width, m (default: rig, else 0.49 x lane spacing).",
    "Unsurveyed rows generated on each side of a surveyed one (default: rig, else 1).",
    strict=True,
)
@click.option(
    "--crop-fraction",
    type=click.FloatRange(min=0, max=1, min_open=True, max_open=True),
    default=None,
    help="Crop row width as a fraction of the lane spacing.",
)
@click.option(
    "--smooth-survey",
    "smooth_survey",
    type=click.FloatRange(min=0),
    default=None,
    metavar="M",
    help="Fit each surveyed centreline locally over M metres either side of every point "
    "(a quadratic in arc length) before building the map: averages out the survey's point "
    "noise (default: as the dataset's map was made, else 0, the points as surveyed).",
)
@rig_option("Rig file whose [field] table gives the defaults.")
@click.option(
    "--plot",
    type=NEW_FILE,
    default=None,
    help="PNG plot of the map, with the dataset's track (default with --dataset or "
    "--from-track: beside the GeoJSON, as .png).",
)
@click.option(
    "--window",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Length of centreline (m) fitted for the local row direction (default: as the "
    f"dataset's map was made, else {DEFAULT_WINDOW:g}).",
)
@overwrite_option("Replace the map a --dataset was labelled with, and every output made from it.")
@quiet_option
def fieldmap(
    centrelines: Path | None,
    output: Path,
    dataset: Path | None,
    from_track: Path | None,
    lane_spacing: float | None,
    crop_width: float | None,
    crop_fraction: float | None,
    rows_each_side: int | None,
    smooth_survey: float | None,
    rig: Path | None,
    plot: Path | None,
    window: float | None,
    overwrite: bool,
    quiet: bool,
) -> None:
    """Build the field map of CENTRELINES (a survey CSV/GeoJSON, or a field GeoJSON).

    Crop rows are the centrelines buffered by half the crop width; lanes fill the ground
    between neighbouring rows; unsurveyed neighbours are offsets of the surveyed rows. With
    --dataset, every frame gets row, lateral_offset_m, heading_error_deg, along_row_m and
    on_row columns.
    """
    if crop_width is not None and crop_fraction is not None:
        raise click.UsageError("give --crop-width or --crop-fraction, not both")
    if (centrelines is None) == (from_track is None):
        raise click.UsageError("give CENTRELINES or --from-track DATASET (one of them)")
    geometry = Geometry(lane_spacing, crop_width, crop_fraction, rows_each_side, smooth_survey)
    if plot is None and (dataset is not None or from_track is not None):
        plot = output.with_suffix(".png")
    defaults = load_rig(rig).field if rig is not None else None
    with progress(5, "fieldmap", quiet, unit="step") as advance:
        summary = make_fieldmap(
            centrelines,
            output,
            dataset=dataset,
            from_track=from_track,
            geometry=geometry,
            rig=defaults,
            window=window,
            plot=plot,
            advance=advance,
            overwrite=overwrite,
        )
    line = (
        f"{output}: {summary.rows_surveyed} surveyed and {summary.rows_generated} "
        f"generated rows, {summary.regions} polygons (lane spacing "
        f"{summary.lane_spacing_m:g} m, crop width {summary.crop_width_m:g} m)"
    )
    if dataset is not None and summary.frames:
        line += (
            f"; {dataset}: {summary.posed} of {summary.frames} frames posed, "
            f"{summary.on_row} over a surveyed row"
        )
    say(quiet, line)
    if plot is not None:
        say(quiet, f"plot: {plot}")
