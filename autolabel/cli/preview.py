"""`autolabel preview`: a contact sheet of a dataset, and optionally a video of the drive."""

from __future__ import annotations

from pathlib import Path

import click

from autolabel.cli.common import frame_total, progress, say
from autolabel.cli.options import NEW_FOLDER, output_option, quiet_option, video_option
from autolabel.stages.preview import write_contact_sheet, write_frame_sheet
from autolabel.stages.video import write_video


@click.command()
@click.argument("dataset", type=NEW_FOLDER)
@output_option(
    "PNG to write (default: DATASET/contact_sheet.png, or DATASET/frame_<ID>.png with --frame)."
)
@click.option(
    "--frame",
    "frame_id",
    default=None,
    metavar="ID",
    help="Draw this frame (its frame_id) large, with its outlines, pose and views, instead.",
)
@click.option(
    "--frames",
    type=click.IntRange(min=1),
    default=8,
    show_default=True,
    help="Frames on the sheet, spread evenly over the drive.",
)
@click.option(
    "--views",
    type=click.IntRange(min=0),
    default=16,
    show_default=True,
    help="Virtual views on the sheet (0: none).",
)
@click.option(
    "--columns",
    type=click.IntRange(min=1),
    default=4,
    show_default=True,
    help="Frames per row of the sheet (views use twice as many).",
)
@click.option(
    "--width",
    type=click.IntRange(min=64),
    default=1280,
    show_default=True,
    help="Sheet width, pixels.",
)
@click.option(
    "--bits",
    type=click.IntRange(1, 8),
    default=8,
    show_default=True,
    help="Bits kept per colour channel: fewer make a much smaller PNG (e.g. 5 for a web page).",
)
@video_option("Also render the drive with overlays to this .mp4 or .avi file.")
@click.option(
    "--fps",
    type=click.FloatRange(min=0.1),
    default=5.0,
    show_default=True,
    help="Frames per second of the video.",
)
@quiet_option
def preview(
    dataset: Path,
    output: Path | None,
    frame_id: str | None,
    frames: int,
    views: int,
    columns: int,
    width: int,
    bits: int,
    video: Path | None,
    fps: float,
    quiet: bool,
) -> None:
    """Draw a contact sheet of DATASET: frames with their masks, views with their row angles.

    Crop regions are outlined green and lane regions magenta; each view carries an arrow along
    the row direction its row_angle_deg gives, and its class.
    """
    if frame_id is not None:
        out = output or dataset / f"frame_{frame_id}.png"
        write_frame_sheet(dataset, frame_id, out, width=width)
        say(quiet, f"frame {frame_id}: {out}")
        return
    out = output or dataset / "contact_sheet.png"
    write_contact_sheet(
        dataset, out, bits=bits, frames=frames, views=views, columns=columns, width=width
    )
    say(quiet, f"contact sheet: {out}")
    if video is not None:
        with progress(frame_total(dataset), "video", quiet, unit="frame") as advance:
            n = write_video(dataset, video, fps=fps, advance=advance)
        say(quiet, f"video: {video} ({n} frames at {fps:g} fps)")
