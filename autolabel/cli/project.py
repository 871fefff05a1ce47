"""`autolabel project`: ground-projected label masks, for a dataset or for one image.

Long because the command has two modes (a dataset, one image) whose options it checks against
each other, and every way of labelling (ground, canopy, refinement, band, boundaries) is an
option of it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import click

from autolabel.cli.common import default_jobs, frame_total, progress, say
from autolabel.cli.options import (
    FILE,
    executor_options,
    extent_option,
    field_option,
    geometry_option,
    ground_option,
    jobs_option,
    output_option,
    overwrite_option,
    png_level_option,
    quiet_option,
    row_options,
)
from autolabel.errors import ProjectError
from autolabel.label.rowheights import row_heights
from autolabel.refine.boundary import DEFAULT_BAND, FAR_FIELD, MODES, UNCERTAIN
from autolabel.refine.cues import Cue
from autolabel.refine.drive import DriveRefine
from autolabel.refine.record import refine_summary
from autolabel.refine.search import SearchBox
from autolabel.stages.boundary import boundary_summary
from autolabel.stages.options import project_boundary, project_refine
from autolabel.stages.project import project_dataset, project_image
from autolabel.stages.scene import GEOMETRIES, SCENE_OPTIONS, SceneOptions

_SINGLE = ("camera", "camera_xyz", "camera_rpy", "output")
"""Options single-image mode needs."""
_SINGLE_ONLY = (
    "camera",
    "camera_xyz",
    "camera_rpy",
    "lateral_offset",
    "yaw",
    "lane_spacing",
    "crop_width",
    "rows_each_side",
    "output",
)


def _row_heights(value: str | None) -> dict[int, float] | None:
    """Parse `--canopy-heights ROW=M,...` into {row id: height m} (None: not given)."""
    if value is None:
        return None
    try:
        return dict(row_heights(value, "--canopy-heights"))
    except ValueError as err:
        raise click.BadParameter(str(err).removeprefix("--canopy-heights: ")) from None


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


@click.command()
@click.argument("target", type=click.Path(exists=True, path_type=Path))
@field_option(
    "Field map GeoJSON or centreline survey (default: the fieldmap stage's, else the last used)."
)
@geometry_option(
    GEOMETRIES,
    None,
    "local: straight rows at the nearest row (the paper's); map: the curved polygons "
    "(default: as last run, else map for a surveyed field, local for rows from the track).",
)
@extent_option("Look-ahead of the labels, m (default: the rig's, else 5).")
@click.option(
    "--attitude/--no-attitude",
    default=None,
    help="Apply the measured roll and pitch (default: as last run, else a level robot).",
)
@ground_option(
    "What the rays meet: plane (under the robot), track (the drive's own later heights "
    "and roll ahead; a frame near a drive's end or a turn falls back to the plane) or survey "
    "(the surveyed heights) (default: as last run, else plane)."
)
@click.option(
    "--canopy-height",
    type=click.FloatRange(min=0),
    default=None,
    metavar="M",
    help="Crop rows stand M metres high: a ray meeting a row's canopy (top or side) before "
    "the ground is crop (default: as last run, else the rig's [field] canopy_height_m, else 0).",
)
@click.option(
    "--canopy-heights",
    default=None,
    callback=lambda _ctx, _param, value: _row_heights(value),
    metavar="ROW=M,...",
    help="Canopy height per field row id, e.g. 3=0.25,4=0.3 (m; the rows not given stand "
    "--canopy-height high) (default: as last run, else the rig's [field] canopy_heights).",
)
@click.option(
    "--overlay",
    "overlay",
    is_flag=False,
    flag_value="",
    default=None,
    metavar="[OUT.png]",
    help="Also write colour overlays (dataset: overlays/...; one image: --overlay OUT.png).",
)
@overwrite_option("Redo every mask, even with other parameters.")
@click.option(
    "--refine/--no-refine",
    default=None,
    help="Fit each pose's lateral offset and heading to the crop seen (docs/refine.md; "
    "default: as last run, else not).",
)
@click.option(
    "--cue",
    default=None,
    metavar="learned|exg|exgr|cive|straw|masks:DIR",
    help="With --refine or --boundary image: the crop evidence (masks:DIR reads plant masks "
    "DIR/<name>.png) [learned].",
)
@click.option(
    "--refine-range",
    type=float,
    nargs=2,
    default=None,
    metavar="M DEG",
    help="With --refine: search +- M metres and +- DEG degrees (default: one image 0.25 6; "
    "a dataset 3 sigma of each pose).",
)
@click.option(
    "--ignore-band",
    default=None,
    metavar="M|PXpx|none",
    help="Mark pixels within M metres on the ground (or PX pixels: 3px) of a crop/lane "
    "boundary 255 (ignore); none: no band (default: as last run, else none).",
)
@click.option(
    "--boundary",
    type=click.Choice(MODES),
    default=None,
    help="strips: the projected strips; image: their crop/lane edges redrawn from each "
    "frame's image within a band on the ground (docs/project.md; default: as last run, "
    "else strips).",
)
@click.option(
    "--boundary-band",
    type=float,
    default=None,
    metavar="M",
    help=f"With --boundary image: half-width of the band the image may relabel, m on the "
    f"ground [{DEFAULT_BAND}].",
)
@click.option(
    "--boundary-uncertain",
    type=click.Choice(UNCERTAIN),
    default=None,
    help="With --boundary image: band pixels the image is unsure of keep its decision, or "
    "are marked 255 (ignore) [keep].",
)
@click.option(
    "--far-field",
    type=click.Choice(FAR_FIELD),
    default=None,
    help="The labelled rows' corridor beyond the extent: background (the paper's) or 255 "
    "(ignore) (default: as last run, else background).",
)
@click.option(
    "--refine-window",
    type=click.FloatRange(min=0),
    default=None,
    help="Dataset --refine: smooth the refined poses over this many seconds of the drive [3].",
)
@jobs_option
@png_level_option
@executor_options
@click.option(
    "--camera",
    type=FILE,
    default=None,
    help="One image: its calibration file.",
)
@click.option(
    "--camera-xyz",
    type=float,
    nargs=3,
    default=None,
    help="One image: camera position X Y Z in the base frame, m.",
)
@click.option(
    "--camera-rpy",
    type=float,
    nargs=3,
    default=None,
    help="One image: camera roll pitch yaw in the base frame, deg (positive pitch down).",
)
@click.option(
    "--lateral-offset",
    type=float,
    default=None,
    help="One image: the base's y in the row frame, m (positive left of the row) [0].",
)
@click.option(
    "--yaw",
    type=float,
    default=None,
    help="One image: robot heading relative to the row, deg (positive left) [0].",
)
@row_options(
    "One image: row to row, m [1.25].",
    "One image: crop row width, m [0.49 x lane spacing].",
    "One image: rows beside the one under the robot [1].",
)
@output_option("One image: the mask PNG to write.")
@quiet_option
def project(target: Path, quiet: bool, jobs: int | None, **options: Any) -> None:
    """Label every pixel by the field-map region its ray hits on the ground.

    TARGET is a dataset folder (masks/ for every posed frame, columns added to
    frames.parquet; resumable), or one IMAGE with --camera, --camera-xyz, --camera-rpy and -o.
    """
    if target.is_dir():
        given = [_flag(k) for k in _SINGLE_ONLY if options[k] is not None]
        if given:
            raise ProjectError(f"{given[0]} is for one image; TARGET {target} is a dataset")
        if options["overlay"]:
            raise ProjectError("--overlay takes no file name for a dataset (overlays/...)")
        drive, band = project_refine(options)
        refine: DriveRefine | Literal[False] | None = drive
        if drive is None and options["refine"] is not None:
            refine = False  # --no-refine
        with progress(frame_total(target), "project", quiet, unit="frame") as advance:
            counts = project_dataset(
                target,
                SceneOptions(**{k: options[k] for k in SCENE_OPTIONS}),
                overlay=options["overlay"] is not None,
                jobs=default_jobs(jobs),
                advance=advance,
                overwrite=options["overwrite"],
                refine=refine,
                ignore_band=band,
                boundary=project_boundary(options),
                far_field=options["far_field"],
            )
        say(
            quiet,
            f"project: {counts.projected} masks written, {counts.reused} up to date, "
            f"{counts.skipped_no_pose} frames without a pose skipped -> {target / 'masks'}",
        )
        if counts.ground_fallback:
            say(
                quiet,
                f"ground: {counts.ground_fallback} frames fell back to the plane "
                "(frames.parquet ground_note says why)",
            )
        if refine:
            say(
                quiet,
                f"refine: {counts.refined} poses refined, {counts.refine_weak} left as "
                "recorded (weak evidence or an optimum at the edge of the search)",
            )
        if counts.redrawn or counts.boundary_fallback:
            say(
                quiet,
                f"boundary: {counts.redrawn} masks redrawn by the image, "
                f"{counts.boundary_fallback} kept the strips (classes did not separate)",
            )
        return
    dataset_only = ("field", "attitude", "overwrite", "refine_window", "ground")
    for k in (*dataset_only, "canopy_height", "canopy_heights"):
        if options[k] is not None and options[k] is not False:
            raise ProjectError(f"{_flag(k)} is for a dataset; TARGET {target} is one image")
    missing = [_flag(k) for k in _SINGLE if options[k] is None]
    if missing:
        raise ProjectError(f"one image needs {', '.join(missing)} (see --help)")
    if options["overlay"] == "":
        raise ProjectError("--overlay needs a file name for one image: --overlay OUT.png")
    xyz = options["camera_xyz"]
    cue, box = _refine_options(options)
    fractions = project_image(
        target,
        options["camera"],
        options["output"],
        camera_xyz=xyz,
        camera_rpy=[math.radians(a) for a in options["camera_rpy"]],
        lateral_offset=options["lateral_offset"] or 0.0,
        yaw=math.radians(options["yaw"] or 0.0),
        lane_spacing=1.25 if options["lane_spacing"] is None else options["lane_spacing"],
        crop_width=options["crop_width"],
        rows_each_side=1 if options["rows_each_side"] is None else options["rows_each_side"],
        extent=5.0 if options["extent"] is None else options["extent"],
        overlay=options["overlay"],
        refine=cue,
        refine_box=box,
        ignore_band=project_refine(options)[1] or None,
        boundary=project_boundary(options),
        far_field=options["far_field"],
    )
    say(
        quiet,
        f"project: {options['output']} (crop {fractions[1]:.1%}, lane {fractions[2]:.1%})",
    )
    record = options["output"].with_suffix(".json")
    if cue is not None:
        say(quiet, f"refine: {refine_summary(record)}")
    if options["boundary"] == "image":
        say(quiet, f"boundary: {boundary_summary(record)}")


def _refine_options(options: dict[str, Any]) -> tuple[Cue | None, SearchBox | None]:
    """Return one image's cue and search box of --refine, --cue and --refine-range."""
    drive, _ = project_refine(options)
    if drive is None:
        return None, None
    if drive.lateral_m is None or drive.heading_deg is None:
        return Cue.parse(drive.cue), None
    return Cue.parse(drive.cue), SearchBox(drive.lateral_m, math.radians(drive.heading_deg))
