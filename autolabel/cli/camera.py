"""`autolabel camera`: show what a calibration says, and draw it on an image."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import click
import cv2
import numpy as np

from autolabel.camera.describe import describe
from autolabel.camera.formats import load_camera
from autolabel.camera.overlay import draw_overlay
from autolabel.cli.common import say
from autolabel.cli.options import FILE, NEW_FILE, output_option, quiet_option
from autolabel.dataset import write_png
from autolabel.errors import CameraError

_LABELS = {
    "type": "type",
    "width": "width (px)",
    "height": "height (px)",
    "centre_uv": "optical axis (u, v) px",
    "focal_px": "focal length (fx, fy) px",
    "distortion": "distortion",
    "pol": "pol (ascending)",
    "invpol_terms": "invpol terms",
    "affine_cde": "affine c, d, e",
    "fov_horizontal_deg": "FOV horizontal (deg)",
    "fov_vertical_deg": "FOV vertical (deg)",
    "fov_circle_deg": "FOV image circle (deg)",
    "max_incidence_deg": "valid up to (deg from axis)",
}


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else "n/a"
    if isinstance(value, list):
        return ", ".join(_fmt(v) for v in value) if value else "-"
    return str(value)


@click.command("camera")
@click.argument("calib", type=NEW_FILE)
@click.option(
    "--image",
    type=FILE,
    help="An image from this camera to draw incidence rings and the valid region on.",
)
@output_option("Output PNG (with --image).")
@click.option("--step", type=click.FloatRange(min=1.0, max=90.0), default=10.0, show_default=True,
              help="Degrees between incidence rings.")  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print the description as JSON.")
@quiet_option
def camera(
    calib: Path, image: Path | None, output: Path | None, step: float, as_json: bool, quiet: bool
) -> None:
    """Print what calibration CALIB describes; with --image, draw it on the image.

    CALIB is an OcamCalib calib_results.txt, an autolabel cam_model XML or a ROS camera_info
    YAML. The drawing shows rings every --step degrees from the optical axis and, in red, the
    outline of the region the calibration is valid for.
    """
    if (image is None) != (output is None):
        raise click.UsageError("--image and --output go together")
    cam = load_camera(calib)
    info = describe(cam)
    if as_json:
        click.echo(json.dumps(info, indent=2))
    else:
        click.echo(f"{calib}:")
        for key, value in info.items():
            click.echo(f"  {_LABELS.get(key, key):<28} {_fmt(value)}")
    if image is not None and output is not None:
        pixels = cv2.imdecode(np.fromfile(str(image), dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        if pixels is None:
            raise CameraError(f"{image}: cannot decode the image")
        try:
            drawn = draw_overlay(cam, pixels, step)
        except CameraError as err:
            raise CameraError(f"{image}: {err}") from err
        write_png(output, drawn)
        say(quiet, f"wrote {output}")
