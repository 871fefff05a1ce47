"""`autolabel run`: the whole chain, recordings to a finished dataset, in one command."""

from __future__ import annotations

import contextlib
import dataclasses
import shlex
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from autolabel.cli.common import Advance, default_jobs, progress, say
from autolabel.cli.options import (
    FILE,
    executor_flags,
    field_option,
    jobs_option,
    output_option,
    overwrite_option,
    png_level_option,
    quiet_option,
    recordings_from_option,
    time_window_options,
    video_option,
)
from autolabel.errors import BagError, PipelineError
from autolabel.recording.containers import expand_recordings
from autolabel.rig import load_rig
from autolabel.stages.extract import ExtractResult
from autolabel.stages.fieldmap import FieldMapResult
from autolabel.stages.pipeline import (
    STAGES,
    PipelineResult,
    Progress,
    StageResult,
    rig_options,
    run,
)
from autolabel.stages.project import ProjectResult
from autolabel.stages.views import ViewsResult


def bars(quiet: bool) -> Progress:
    """Return the pipeline's progress factory: one tqdm bar per stage."""

    @contextlib.contextmanager
    def bar(name: str, total: int | None) -> Iterator[Advance]:
        unit = "msg" if name == "extract" else ("step" if name == "fieldmap" else "frame")
        with progress(total, name, quiet, unit=unit) as advance:
            yield advance

    return bar


def stage_line(name: str, s: StageResult) -> str:
    """Return a one-line summary of a finished stage."""
    if isinstance(s, ExtractResult):
        dropped = ", ".join(f"{k} {v}" for k, v in s.dropped.items()) or "none"
        note = " (already complete)" if s.already_complete else ""
        return f"extract: {s.frames} frames with poses{note}; dropped: {dropped}"
    if isinstance(s, FieldMapResult):
        return (
            f"fieldmap: {s.rows_surveyed} surveyed + {s.rows_generated} generated rows, "
            f"{s.on_row} of {s.frames} frames over a surveyed row"
        )
    if isinstance(s, ProjectResult):
        return (
            f"project: {s.projected} masks projected, {s.reused} up to date, "
            f"{s.skipped_no_pose} frames without a pose"
        )
    if isinstance(s, ViewsResult):
        return f"views: {s.views} views of {s.frames} frames ({s.reused_frames} reused)"
    line = f"preview: contact sheet {s.contact_sheet}"
    if s.video is not None:
        line += f", video {s.video} ({s.frames} frames)"
    return line


def report(quiet: bool) -> Callable[[str, StageResult], None]:
    """Return the pipeline's `on_stage` callback: a summary line per stage."""
    return lambda name, summary: say(quiet, stage_line(name, summary))


def outputs_lines(result: PipelineResult) -> list[str]:
    """Return lines telling where the outputs are."""
    lines = [f"dataset: {result.dataset}"]
    lines += [f"  {k}: {v}" for k, v in result.outputs.items()]
    return lines


def extracted(output: Path) -> bool:
    """Whether `output` is a dataset whose extract stage is complete."""
    from autolabel.dataset import Dataset

    return bool((Dataset(output).stage("extract") or {}).get("complete"))


@click.command("run")
@click.argument("rig", type=FILE)
@click.argument("recordings", nargs=-1, type=click.Path(path_type=Path))
@recordings_from_option
@output_option("Dataset folder to create or resume.", folder=True, required=True)
@field_option(
    "Surveyed centrelines (CSV/GeoJSON) or a field GeoJSON (default: [pipeline].field of "
    "the rig; without one the rows come from the robot's own track)."
)
@click.option(
    "--options",
    "options_file",
    type=FILE,
    default=None,
    help="TOML file with a [pipeline] table; it updates the rig's.",
)
@click.option(
    "--stages",
    default=None,
    metavar="LIST",
    help=f"Comma-separated stages to run (default: all: {','.join(STAGES)}).",
)
@video_option(
    "Also render the drive with overlays to this file in the dataset.",
    type=str,
    metavar="NAME.mp4",
)
@time_window_options("each recording")
@overwrite_option("Redo stages that ran with other parameters.")
@jobs_option
@png_level_option
@executor_flags
@quiet_option
def run_command(
    rig: Path,
    recordings: tuple[Path, ...],
    recordings_from: Path | None,
    output: Path,
    field: Path | None,
    options_file: Path | None,
    stages: str | None,
    video: str | None,
    start: float | str | None,
    end: float | str | None,
    overwrite: bool,
    jobs: int | None,
    executor: str | None,
    scheduler: str | None,
    quiet: bool,
) -> None:
    """Turn RECORDING(s) of the robot in RIG into a finished dataset.

    Runs extract -> fieldmap -> project -> views -> preview on one dataset folder, each stage
    with the options of the rig's [pipeline] table (or --options FILE). Every stage resumes:
    running the command again after an interruption finishes only the missing work. Several
    drives (RECORDINGS, quoted glob patterns such as 'drives/*.bag', or --recordings-from)
    make one dataset with a recording column, extracted one drive per worker. A dataset whose
    extract is complete resumes without RECORDINGS (moved, or on another machine).
    """
    paths = expand_recordings(recordings, recordings_from)
    if not paths and not extracted(output):
        raise BagError("no recording given: name recordings, a glob pattern or --recordings-from")
    missing = [p for p in paths if not p.exists()]
    if missing:
        raise BagError(f"{missing[0]}: no such recording")
    loaded = load_rig(rig)
    options = rig_options(loaded, options_file)
    changes: dict[str, Any] = {}
    if field is not None:
        changes["field"] = field
    if stages is not None:
        names = [s.strip() for s in stages.split(",") if s.strip()]
        bad = [s for s in names if s not in STAGES]
        if bad or not names:
            raise PipelineError(
                f"--stages: unknown stage {bad[0] if bad else ''!r}; stages are {','.join(STAGES)}"
            )
        changes["stages"] = tuple(s for s in STAGES if s in names)
    changes["jobs"] = default_jobs(jobs or options.jobs)
    if executor is not None or scheduler is not None:
        changes["executor"] = executor or "dask"
        changes["scheduler"] = scheduler
    stage = dict(options.stage)
    if video is not None:
        stage["preview"] = {**options.of("preview"), "video": video}
    window = {k: v for k, v in (("start", start), ("end", end)) if v is not None}
    if window:
        stage["extract"] = {**options.of("extract"), **window}
    changes["stage"] = stage
    options = dataclasses.replace(options, **changes)
    result = run(
        loaded,
        paths,
        output,
        options,
        overwrite=overwrite,
        command_line=shlex.join(["autolabel", *sys.argv[1:]]),
        progress=bars(quiet),
        on_stage=report(quiet),
    )
    for line in outputs_lines(result):
        say(quiet, line)
