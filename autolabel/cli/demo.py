"""`autolabel demo`: the whole tool on a synthetic field recording, with a quality score."""

from __future__ import annotations

import dataclasses
import math
import shlex
import sys
from pathlib import Path
from typing import Any

import click

from autolabel.bagwriter import HEADING_KINDS
from autolabel.cli.common import default_jobs, say
from autolabel.cli.options import NEW_FOLDER, jobs_option, png_level_option, quiet_option
from autolabel.cli.run import bars, outputs_lines, stage_line
from autolabel.evaluate.truth import LABELS, write_truth_labelme
from autolabel.synth.demo import DATASET, run_demo
from autolabel.synth.record import CONTAINERS, SynthConfig, SynthRecording
from autolabel.synth.scene import FieldScene
from autolabel.synth.score import NEAR_EDGE_M, Score
from autolabel.synth.world import SCENES


def _size(ctx: click.Context, param: click.Parameter, value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{value!r}: give WIDTHxHEIGHT, e.g. 640x480") from None
    if w < 16 or h < 16:
        raise click.BadParameter(f"{value!r}: give at least 16x16 pixels")
    return w, h


def quality_line(s: Score) -> str:
    """Return the demo's quality line."""
    line = (
        f"quality: mean IoU {s.mean_iou:.4f} of the projected masks against the true masks "
        f"(crop {s.iou_crop:.4f}, lane {s.iou_lane:.4f}, fwIoU {s.fwiou:.4f}; {s.frames} frames)"
    )
    if s.error_pixels:
        line += (
            f"; {100 * s.near_edge_share:.0f} % of the wrong pixels lie within "
            f"{100 * NEAR_EDGE_M:.0f} cm of a true row edge, {100 * (1 - s.near_edge_share):.0f} % "
            "elsewhere"
        )
    if math.isfinite(s.lateral_rms_m):
        line += (
            f"; row-relative pose error rms {100 * s.lateral_rms_m:.1f} cm, "
            f"{s.heading_rms_deg:.2f} deg"
        )
    if s.views:
        line += (
            f"; {s.views} views: row angle error rms {s.row_angle_rms_deg:.2f} deg "
            f"(max {s.row_angle_max_deg:.2f}), mask IoU {s.view_iou:.4f}"
        )
    return line


def _synth_line(rec: SynthRecording, reused: bool) -> str:
    what = "reusing the synthetic recording" if reused else "synthesised"
    return (
        f"{what}: {rec.recording} ({rec.frames} frames), rig {rec.rig.name}, calibration "
        f"{rec.calibration.name}, survey {rec.centrelines.name}, truth {rec.truth.name}/"
    )


@click.command()
@click.argument(
    "out",
    required=False,
    default="demo",
    type=NEW_FOLDER,
)
@click.option(
    "--frames",
    type=click.IntRange(min=2),
    default=100,
    show_default=True,
    help="Frames of the drive (5 per second at 0.5 m/s).",
)
@click.option(
    "--size",
    default="640x480",
    show_default=True,
    callback=_size,
    help="Fisheye image size, WIDTHxHEIGHT.",
)
@click.option(
    "--container",
    type=click.Choice(list(CONTAINERS)),
    default="mcap",
    show_default=True,
    help="ROS 2 MCAP, ROS 2 sqlite3 (db3) or ROS 1 .bag.",
)
@click.option(
    "--noise/--no-noise",
    default=True,
    show_default=True,
    help="Sensor noise (GNSS, attitude, survey); --no-noise sets all three to 0.",
)
@click.option(
    "--position-noise",
    type=click.FloatRange(min=0),
    default=0.015,
    show_default=True,
    help="RTK fix noise per horizontal axis, m.",
)
@click.option(
    "--heading-noise",
    type=click.FloatRange(min=0),
    default=0.3,
    show_default=True,
    help="Heading (and roll, pitch) noise, degrees.",
)
@click.option(
    "--survey-noise",
    type=click.FloatRange(min=0),
    default=0.01,
    show_default=True,
    help="Noise of the surveyed centreline points, m.",
)
@click.option(
    "--heading-kind",
    type=click.Choice(HEADING_KINDS),
    default="imu",
    show_default=True,
    help="Message type of the attitude stream.",
)
@click.option(
    "--scene",
    "scene_name",
    type=click.Choice(list(SCENES)),
    default="realistic",
    show_default=True,
    help="The field: ideal (the labeller's own model: straight-edged strips on flat ground), "
    "realistic (strawberry rows with ragged outlines and a 0.15 m canopy on gently rolling "
    "ground) or hilly (grades to 6 %, cross-slope, a 0.25 m canopy).",
)
@click.option(
    "--canopy-height",
    type=click.FloatRange(min=0, max=1.0),
    default=None,
    help="Height of the plants, m (default: the scene's; 0 lays them flat).",
)
@click.option(
    "--terrain-grade",
    type=click.FloatRange(min=0, max=20.0),
    default=None,
    help="Steepest grade along the rows, % (default: the scene's); the cross-slope scales "
    "with it, 0 makes the ground flat.",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of all noise.")
@click.option(
    "--video/--no-video",
    default=True,
    show_default=True,
    help="Render the drive with its overlays to DATASET/drive.mp4.",
)
@click.option(
    "--labelme",
    is_flag=True,
    help="Also write the true masks as Labelme JSON to OUT/labels, to try autolabel evaluate.",
)
@jobs_option
@png_level_option
@quiet_option
def demo(
    out: Path,
    frames: int,
    size: tuple[int, int],
    container: str,
    noise: bool,
    position_noise: float,
    heading_noise: float,
    survey_noise: float,
    heading_kind: str,
    scene_name: str,
    canopy_height: float | None,
    terrain_grade: float | None,
    seed: int,
    video: bool,
    labelme: bool,
    jobs: int | None,
    quiet: bool,
) -> None:
    """Show the whole tool on a synthetic field recording written to OUT.

    Renders a robot driving a slalom along a curved crop row (a ~190 deg fisheye, RTK fixes,
    dual-antenna GNSS/INS attitude), writes it as a real ROS recording with its rig file,
    calibration and surveyed centreline, then runs extract -> fieldmap -> project -> views
    -> preview on it into OUT/dataset and scores the masks against the true ones.

    The true masks are those of the scene itself, not of the labeller's model: in the
    realistic and hilly scenes the rows' traced outlines, what the camera sees of the
    canopy, and the ground under it. The score says how much of the error lies within
    10 cm of a row's edge.
    """
    scale = 1.0 if noise else 0.0
    world = SCENES[scene_name]
    if canopy_height is not None:
        world = dataclasses.replace(world, canopy_height_m=canopy_height)
    if terrain_grade is not None:
        world = world.with_terrain_grade(terrain_grade)
    config = SynthConfig(
        scene=FieldScene(world=world),
        frames=frames,
        width=size[0],
        height=size[1],
        container=container,
        position_noise=scale * position_noise,
        heading_noise=scale * math.radians(heading_noise),
        survey_noise=scale * survey_noise,
        heading_kind=heading_kind,
        seed=seed,
    )

    def on_stage(name: str, summary: Any) -> None:
        if name == "synthesise":
            say(quiet, _synth_line(summary, reused))
        elif name != "score":
            say(quiet, stage_line(name, summary))

    reused = (out / "truth" / "truth.json").is_file()
    say(quiet, f"autolabel demo in {out}")
    result = run_demo(
        out,
        config,
        jobs=default_jobs(jobs),
        video="drive.mp4" if video else None,
        command_line=shlex.join(["autolabel", *sys.argv[1:]]),
        progress=bars(quiet),
        on_stage=on_stage,
    )
    for line in outputs_lines(result.pipeline):
        say(quiet, line)
    say(quiet, f"truth: {result.recording.truth} ({scene_name} scene)")
    say(
        quiet,
        f"score any labels against it: autolabel evaluate {out / DATASET} --labels "
        f"{result.recording.truth / 'masks'} -o {out / 'evaluation'}",
    )
    if labelme:
        labels = out / LABELS
        n = write_truth_labelme(out / DATASET, result.recording.truth, labels)
        say(
            quiet,
            f"hand labels (the truth of {n} frames as Labelme JSON): {labels}; score the dataset: "
            f"autolabel evaluate {out / DATASET} --labels {labels} -o {out / 'evaluation'}",
        )
    say(
        quiet,
        f"again, or on your own robot: autolabel run {result.recording.rig} "
        f"{result.recording.recording} -o {out / DATASET}",
    )
    click.echo(quality_line(result.score))
