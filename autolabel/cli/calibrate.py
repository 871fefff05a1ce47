"""`autolabel calibrate`: the camera mount that best fits a dataset's crop (docs/refine.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from autolabel.cli.common import frame_total, progress, say
from autolabel.cli.options import field_option, ground_option, output_option, quiet_option
from autolabel.refine.canopy_error import CAMERA_HEIGHT_SD
from autolabel.refine.cues import Cue
from autolabel.stages.calibrate import SIGNIFICANT_SIGMA, calibrate_dataset, rig_snippet
from autolabel.stages.calibrate_canopy import canopy_summary
from autolabel.stages.scene import SceneOptions


@click.command()
@click.argument("dataset", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--cue",
    default="learned",
    show_default=True,
    metavar="learned|exg|exgr|cive|straw|masks:DIR",
    help="The crop evidence (masks:DIR reads plant masks DIR/<frame_id>.png).",
)
@click.option(
    "--frames",
    type=click.IntRange(min=1),
    default=200,
    show_default=True,
    help="Frames to use, one drawn from each of as many stretches of the drive.",
)
@click.option("--all-frames", is_flag=True, help="Use every posed frame.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the frame draw.")
@click.option(
    "--lateral", is_flag=True, help="Also fit the lateral mount offset (else it stays fixed)."
)
@field_option("Field map GeoJSON or centreline survey (default: the project stage's).")
@ground_option(
    "What the rays meet: plane, track or survey (default: the project stage's, else plane)."
)
@click.option(
    "--apply",
    is_flag=True,
    help="Record the corrected mount in dataset.json; project and views must then re-run.",
)
@click.option(
    "--canopy/--no-canopy",
    default=False,
    show_default=True,
    help="Also fit the crop rows' canopy height and crop width, overall and per row "
    "(20-25x the mount search's time).",
)
@click.option(
    "--canopy-mount",
    type=click.Choice(["calibrated", "measured"]),
    default="calibrated",
    show_default=True,
    help="The mount the canopy is fitted at: calibrated (its angles fitted with the canopy, "
    "in rounds; the camera's height held at the dataset's) or the dataset's own.",
)
@click.option(
    "--camera-height-sd",
    type=click.FloatRange(0.0, 1.0),
    default=CAMERA_HEIGHT_SD,
    show_default=True,
    metavar="M",
    help="Standard deviation (m) of the dataset's camera height above the ground the rows "
    "stand on (a tape measure, ruts): --canopy holds the height, so it enters the canopy's "
    "uncertainties.",
)
@output_option("calibration.json to write (default: DATASET/calibration.json; .toml beside it).")
@quiet_option
def calibrate(
    dataset: Path,
    cue: str,
    frames: int,
    all_frames: bool,
    seed: int,
    lateral: bool,
    field: Path | None,
    ground: str | None,
    apply: bool,
    canopy: bool,
    canopy_mount: str,
    camera_height_sd: float,
    output: Path | None,
    quiet: bool,
) -> None:
    """Estimate the camera mount's roll, pitch, yaw and height from the crop in the frames.

    Writes calibration.json (the corrected mount, the change, its uncertainty, the
    agreement before and after) and, when a correction exceeds 2 sigma of its uncertainty, a
    [camera] rig snippet beside it (else it says to keep the mount). With --canopy it also
    fits the canopy height and crop width (overall and per row, each with its
    uncertainty); --apply records a significant one in dataset.json's rig field.
    """
    n = None if all_frames else frames
    total = frame_total(dataset)
    if total is not None and n is not None:
        total = min(total, n)
    with progress(
        None if total is None else total + 10 + 10 * canopy, "calibrate", quiet, unit="step"
    ) as advance:
        record = calibrate_dataset(
            dataset,
            cue=Cue.parse(cue),
            frames=n,
            seed=seed,
            lateral=lateral,
            scene=SceneOptions(field=field, ground=ground),
            apply=apply,
            output=output,
            advance=advance,
            canopy=canopy,
            canopy_mount=canopy_mount,
            camera_height_sd=camera_height_sd,
        )
    d, u = record["delta"], record["uncertainty"]
    say(
        quiet,
        f"calibrate: {len(record['frames'])} frames, agreement {record['score_before']:.4f} -> "
        f"{record['score_after']:.4f} bits/pixel; change roll {d['roll_deg']:+.3f} "
        f"(+-{u['roll_deg']:.3f}), pitch {d['pitch_deg']:+.3f} (+-{u['pitch_deg']:.3f}), "
        f"yaw {d['yaw_deg']:+.3f} (+-{u['yaw_deg']:.3f}) deg, z {d['z_m'] * 100:+.2f} "
        f"(+-{u['z_m'] * 100:.2f}) cm",
    )
    if not record["significant"]:
        say(
            quiet,
            f"calibrate: no significant change: keep your mount (every correction is within "
            f"{SIGNIFICANT_SIGMA:g} sigma of its uncertainty)",
        )
    elif not quiet:
        click.echo(f"calibrate: a real change of {', '.join(record['significant'])}:")
        click.echo(rig_snippet(record), nl=False)
    if canopy:
        say_canopy(quiet, record)
    if apply:
        say(
            quiet,
            "calibrate: applied; re-run 'autolabel project' and 'autolabel views' with "
            "--overwrite to label with the corrected mount",
        )


def say_canopy(quiet: bool, record: dict[str, Any]) -> None:
    """Print the canopy fit's summary lines."""
    for line in canopy_summary(record):
        say(quiet, line)
