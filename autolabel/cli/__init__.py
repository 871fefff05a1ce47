"""The command line: a thin click group over the library; each command lives in its own module."""

from __future__ import annotations

import click

from autolabel._version import __version__
from autolabel.cli.common import Group

_COMMANDS = {
    "calibrate": "autolabel.cli.calibrate:calibrate",
    "camera": "autolabel.cli.camera:camera",
    "demo": "autolabel.cli.demo:demo",
    "evaluate": "autolabel.cli.evaluate:evaluate",
    "export": "autolabel.cli.export:export_command",
    "extract": "autolabel.cli.extract:extract_command",
    "fieldmap": "autolabel.cli.fieldmap:fieldmap",
    "info": "autolabel.cli.info:info",
    "preview": "autolabel.cli.preview:preview",
    "project": "autolabel.cli.project:project",
    "run": "autolabel.cli.run:run_command",
    "split": "autolabel.cli.split:split",
    "views": "autolabel.cli.views:views",
}
"""The commands, one module each, imported when run (`Group.lazy`)."""

_SUMMARIES = {
    "calibrate": "Estimate the camera mount's roll, pitch, yaw and height from the crop in the "
    "frames.",
    "camera": "Print what calibration CALIB describes; with --image, draw it on the image.",
    "demo": "Show the whole tool on a synthetic field recording written to OUT.",
    "evaluate": "Score DATASET's labels against hand labels, or a network's predictions against "
    "labels.",
    "export": "Export a dataset's images, masks, split and columns for training or viewing.",
    "extract": "Extract camera frames with time-synchronised base poses from RECORDINGS.",
    "fieldmap": "Build the field map of CENTRELINES (a survey CSV/GeoJSON, or a field GeoJSON).",
    "info": "List the topics of RECORDINGS with types, counts, rates and time ranges.",
    "preview": "Draw a contact sheet of DATASET: frames with their masks, views with their row "
    "angles.",
    "project": "Label every pixel by the field-map region its ray hits on the ground.",
    "run": "Turn RECORDING(s) of the robot in RIG into a finished dataset.",
    "split": "Add a split column (train/val/test) to frames.parquet and views.parquet.",
    "views": "Cut virtual pinhole views with masks and angle labels from every frame.",
}
"""Each command's first help paragraph, for `autolabel --help` without importing the commands
(a test keeps them equal to the commands' own)."""


@click.group(
    cls=Group,
    lazy=_COMMANDS,
    summaries=_SUMMARIES,
    context_settings={"help_option_names": ["-h", "--help"]},
)
@click.version_option(__version__, prog_name="autolabel")
@click.option(
    "--quiet", "-q", is_flag=True, help="Silence every command's progress bars and summaries."
)
def main(quiet: bool) -> None:
    """Robot-supervised crop-row labels from field-robot recordings.

    Turns ROS bags from a robot with a fisheye camera and RTK-GNSS into a dataset of frames,
    ground-projected label masks (0 background, 1 crop, 2 lane) and virtual pinhole views.

    Exit codes: 0 ok, 1 an input or data problem to fix, 2 a usage error, 3 the environment
    (disk full, permission, the OS), 130 interrupted.
    """
