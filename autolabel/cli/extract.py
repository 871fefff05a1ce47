"""`autolabel extract`: frames with time-synchronised base poses from recordings."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Any

import click

from autolabel.cli.common import as_recorded, default_jobs, progress, say
from autolabel.cli.options import (
    executor_options,
    field_option,
    jobs_option,
    msg_dir_option,
    output_option,
    overwrite_option,
    png_level_option,
    quiet_option,
    recordings_from_option,
    rig_option,
    time_window_options,
)
from autolabel.dataset import Dataset
from autolabel.recording.containers import expand_recordings
from autolabel.rig import load_rig
from autolabel.stages.extract.stage import NO_HEADING, STAGE, ExtractOptions, extract
from autolabel.stages.extract.windows import DEFAULT_WINDOW_S
from autolabel.sync.checks import describe_checks

_msg_dir = msg_dir_option
"""--msg-dir (`autolabel info` has it too)."""


@click.command("extract")
@click.argument("recordings", nargs=-1, type=click.Path(path_type=Path))
@recordings_from_option
@output_option("Dataset folder to write (or resume).", folder=True, required=True)
@rig_option("Rig TOML: topics, antenna lever arm, camera calibration and mount.")
@click.option("--image-topic", default=None, help="Image topic (Image or CompressedImage).")
@click.option("--fix-topic", default=None, help="sensor_msgs/NavSatFix topic.")
@click.option(
    "--heading-topic",
    default=None,
    help=f"Heading/attitude topic; '{NO_HEADING}' uses the course over ground.",
)
@_msg_dir
@click.option("--every-distance", type=float, default=None, help="Keep a frame every M metres.")
@click.option("--every-time", type=float, default=None, help="Keep a frame every S seconds.")
@click.option("--stride", type=click.IntRange(min=1), default=1, help="Keep every Nth frame.")
@time_window_options("each recording")
@click.option(
    "--min-status",
    type=int,
    default=0,
    show_default=True,
    help="Lowest NavSatStatus kept (-1 none, 0 fix, 1 SBAS, 2 GBAS/RTK).",
)
@click.option(
    "--max-std", type=float, default=None, help="Largest horizontal standard deviation, m."
)
@click.option(
    "--clock",
    type=click.Choice(["auto", "header", "receive"]),
    default="auto",
    show_default=True,
    help="Time stamps: header when plausible (auto), or forced.",
)
@click.option(
    "--max-gap",
    type=float,
    default=0.3,
    show_default=True,
    help="Largest time from a frame to the fix on either side, s.",
)
@click.option(
    "--max-heading-gap",
    type=float,
    default=1.0,
    show_default=True,
    help="Largest time from a frame to the heading sample on either side, s.",
)
@click.option(
    "--track-only/--no-track-only",
    default=False,
    help="Write the GNSS track alone (no camera).",
)
@click.option(
    "--accept-heading-offset/--no-accept-heading-offset",
    default=False,
    help="Go on when the heading disagrees with the course over ground (see the summary).",
)
@click.option(
    "--accept-tilt/--no-accept-tilt",
    default=False,
    help="Go on when the median roll or pitch is over the limit.",
)
@field_option("Surveyed centrelines: the local frame's datum is their first point.")
@click.option("--crs", default=None, help="Projected CRS for the local frame, e.g. EPSG:25832.")
@overwrite_option("Replace a dataset made with other parameters.")
@click.option(
    "--window-s",
    type=click.FloatRange(min=0, min_open=True),
    default=DEFAULT_WINDOW_S,
    show_default=True,
    help="With fewer drives than workers, split a drive longer than this into tasks of this "
    "many seconds (the dataset is the same).",
)
@jobs_option
@png_level_option
@executor_options
@quiet_option
def extract_command(
    recordings: tuple[Path, ...],
    recordings_from: Path | None,
    output: Path,
    rig: Path | None,
    image_topic: str | None,
    fix_topic: str | None,
    heading_topic: str | None,
    msg_dir: Path | None,
    every_distance: float | None,
    every_time: float | None,
    stride: int,
    start: float | str | None,
    end: float | str | None,
    min_status: int,
    max_std: float | None,
    clock: str,
    max_gap: float,
    max_heading_gap: float,
    track_only: bool,
    accept_heading_offset: bool,
    accept_tilt: bool,
    field: Path | None,
    crs: str | None,
    overwrite: bool,
    window_s: float,
    jobs: int | None,
    quiet: bool,
) -> None:
    """Extract camera frames with time-synchronised base poses from RECORDINGS.

    Split files of one drive are read as one recording; separate drives stay separate and
    are extracted in parallel (one drive per worker: --jobs, --executor; a long drive with
    spare workers, one time window per worker: --window-s). RECORDINGS may be
    quoted glob patterns ('drives/*.bag'). Re-running on the same OUTPUT resumes, with the
    options it last ran with where none are given; other parameters need --overwrite.
    """
    given = dict(
        image_topic=image_topic,
        fix_topic=fix_topic,
        heading_topic=heading_topic,
        msg_dir=str(msg_dir) if msg_dir else None,
        every_distance=every_distance,
        every_time=every_time,
        stride=stride,
        start=start,
        end=end,
        min_status=min_status,
        max_std=max_std,
        clock=clock,
        max_gap=max_gap,
        max_heading_gap=max_heading_gap,
        track_only=track_only,
        accept_heading_offset=accept_heading_offset,
        accept_tilt=accept_tilt,
        field=str(field) if field else None,
        crs=crs,
    )
    ds = Dataset(output)
    recorded = ds.stage_params(STAGE).get("options") if ds.exists() else None
    options = ExtractOptions(**as_recorded(click.get_current_context(), given, recorded))
    loaded = load_rig(rig, camera=not track_only) if rig else None
    command = shlex.join(["autolabel", *sys.argv[1:]])
    with progress(None, "extract", quiet, unit="msg") as advance:
        result = extract(
            expand_recordings(recordings, recordings_from), output, loaded, options,
            overwrite=overwrite, command_line=command, advance=advance, jobs=default_jobs(jobs),
            window_s=window_s,
        )  # fmt: skip
    for note in result.notes:
        say(quiet, f"note: {note}")
    if result.already_complete:
        say(quiet, f"{output}: already complete ({result.frames} frames); nothing to do")
        return
    for r in result.recordings:
        dropped = ", ".join(f"{k} {v}" for k, v in r["frames_dropped"].items()) or "none"
        say(
            quiet,
            f"{r['name']}: {r['frames']} frames (dropped: {dropped}); "
            f"{r['gnss']['fixes_used']}/{r['gnss']['fixes']} fixes; clock {r['clock']}; "
            f"heading {r['heading_source']}",
        )
        warned = r.get("jpeg_warnings", {}).get("frames", 0)
        if warned:
            say(
                quiet,
                f"  {warned} frame(s) with libjpeg warnings (kept; listed in the manifest's "
                "recordings[].jpeg_warnings)",
            )
        for d in r.get("damage", []):
            say(quiet, f"  cut short or damaged: {_damage_line(d)}")
        checked = describe_checks(r.get("checks", {}))
        if checked:
            say(quiet, f"  checks: {checked}")
    say(quiet, f"{output}: {result.frames} frames, {result.fixes} fixes")


def _damage_line(d: dict[str, Any]) -> str:
    """Return what one recording file lost (see `recording.salvage.Damage`) as one clause."""
    parts = []
    if d["truncated"]:
        parts.append(f"truncated at byte {d['read_to']} ({d['bytes_lost']} bytes lost)")
    elif d["summary_missing"]:
        parts.append("index or summary missing (no message lost)")
    if d["damaged_chunks"]:
        parts.append(
            f"{d['damaged_chunks']} damaged chunk(s) skipped "
            f"({d['messages_in_damaged_chunks']} messages)"
        )
    return f"{Path(d['path']).name}: " + ", ".join(parts)
