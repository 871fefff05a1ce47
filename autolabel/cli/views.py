"""`autolabel views`: virtual pinhole views of every frame, with masks and angle labels."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from autolabel.cli.common import default_jobs, frame_total, progress, say
from autolabel.cli.options import (
    FOLDER,
    executor_options,
    extent_option,
    field_option,
    geometry_option,
    jobs_option,
    overwrite_option,
    png_level_option,
    quiet_option,
)
from autolabel.stages.sampling import PRESETS, Sampling, preset
from autolabel.stages.scene import GEOMETRIES, SCENE_OPTIONS, SceneOptions
from autolabel.stages.views import views_dataset


class _Floats(click.ParamType):  # type: ignore[type-arg]
    """Comma-separated numbers: `-27,0,27`."""

    name = "LIST"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, tuple):
            return value
        try:
            return tuple(float(v) for v in str(value).split(","))
        except ValueError:
            self.fail(f"{value!r} is not a comma-separated list of numbers, e.g. -27,0,27")


class _Interval(click.ParamType):  # type: ignore[type-arg]
    """`LOW:HIGH` in degrees."""

    name = "LOW:HIGH"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, tuple):
            return value
        parts = str(value).split(":")
        try:
            lo, hi = (float(p) for p in parts)
        except ValueError:
            self.fail(f"{value!r} is not an interval LOW:HIGH, e.g. -15:-5")
        return (lo, hi)


class _Size(click.ParamType):  # type: ignore[type-arg]
    """`WxH` in pixels."""

    name = "WxH"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, tuple):
            return value
        try:
            w, h = (int(p) for p in str(value).lower().split("x"))
        except ValueError:
            self.fail(f"{value!r} is not a size WxH, e.g. 640x480")
        return (w, h)


@click.command()
@click.argument("dataset", type=FOLDER)
@click.option(
    "--preset",
    "preset_name",
    type=click.Choice(sorted(PRESETS)),
    default=None,
    help="The papers' settings: classes-140 (140 deg, yaw -27/0/27), regression-140 (yaw "
    "drawn in [-27, 27]), ranges-60 (60 deg, one yaw from each of [-15,-5], [-5,5], [5,15], "
    "pitch 10 down). Other options override it.",
)
@click.option("--fov", type=float, default=None, help="Horizontal field of view, deg [60].")
@click.option(
    "--size", type=_Size(), default=None, metavar="WxH", help="View size in pixels [640x480]."
)
@click.option("--yaw", type=_Floats(), default=None, help="Fixed yaws, deg (positive left) [0].")
@click.option(
    "--yaw-range",
    type=_Interval(),
    multiple=True,
    help="Draw yaws uniformly from LOW:HIGH deg (repeatable).",
)
@click.option(
    "--per-range", type=int, default=None, help="Draws from each yaw range per frame [1]."
)
@click.option("--pitch", type=_Floats(), default=None, help="Pitches, deg (positive down) [0].")
@click.option("--pitch-range", type=_Interval(), default=None, help="Draw each pitch, deg.")
@click.option("--roll", type=_Floats(), default=None, help="Rolls, deg [0].")
@click.option("--roll-range", type=_Interval(), default=None, help="Draw each roll, deg.")
@click.option(
    "--relative-to",
    type=click.Choice(["base", "camera"]),
    default=None,
    help="Angles relative to the robot base (level, straight ahead) or the fisheye [base].",
)
@click.option("--seed", type=int, default=None, help="Seed of the draws (recorded) [0].")
@click.option(
    "--class-bins",
    type=_Floats(),
    default=None,
    help="Row angle edges LOW,HIGH, deg: right below LOW, left above HIGH [-5,5].",
)
@field_option("Field map for masks and row labels (default: the project stage's).")
@geometry_option(
    GEOMETRIES, None, "Ground labels: local or map (default: the project stage's, else local)."
)
@extent_option("Look-ahead, m (default: project's).")
@click.option(
    "--attitude/--no-attitude",
    default=None,
    help="Apply measured roll and pitch (default: as the project stage did).",
)
@click.option(
    "--exact/--no-exact",
    default=None,
    help="Exact ray_to_pixel for every view pixel (slower; default: as last run, else not).",
)
@overwrite_option("Redo every view, even with other parameters.")
@jobs_option
@png_level_option
@executor_options
@quiet_option
def views(
    dataset: Path,
    preset_name: str | None,
    quiet: bool,
    jobs: int | None,
    **options: Any,
) -> None:
    """Cut virtual pinhole views with masks and angle labels from every frame.

    Writes views/images/..., views/masks/... and views.parquet (one row per view); resumable.
    Without any of the view options (--preset to --class-bins) a re-run makes the views the
    stage last made; with some, the others take their defaults.
    """
    size = options.pop("size")
    bins = options.pop("class_bins")
    if bins is not None and len(bins) != 2:
        raise click.BadParameter("give two edges LOW,HIGH", param_hint="--class-bins")
    sampling_options = {
        "fov_deg": options.pop("fov"),
        "width": size[0] if size else None,
        "height": size[1] if size else None,
        "yaw_deg": options.pop("yaw"),
        "yaw_ranges": tuple(options.pop("yaw_range")) or None,
        "per_range": options.pop("per_range"),
        "pitch_deg": options.pop("pitch"),
        "pitch_range": options.pop("pitch_range"),
        "roll_deg": options.pop("roll"),
        "roll_range": options.pop("roll_range"),
        "relative_to": options.pop("relative_to"),
        "seed": options.pop("seed"),
        "class_bins": bins,
    }
    given = {k: v for k, v in sampling_options.items() if v is not None}
    sampling: Sampling | None = None  # nothing given: as the stage last ran
    if preset_name is not None:
        sampling = preset(preset_name, **sampling_options)
    elif given:
        # The sampling is one option: given in part, the rest are the defaults
        sampling = Sampling(**given)
    with progress(frame_total(dataset), "views", quiet, unit="frame") as advance:
        scene = SceneOptions(**{k: options.pop(k) for k in SCENE_OPTIONS if k in options})
        counts = views_dataset(
            dataset, sampling, scene, jobs=default_jobs(jobs), advance=advance, **options
        )
    say(
        quiet,
        f"views: {counts.views} views of {counts.frames} frames "
        f"({counts.reused_frames} frames up to date, {counts.frames_without_labels} "
        f"without masks or row labels) -> {dataset / 'views.parquet'}",
    )
