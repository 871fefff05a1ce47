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
    "info": "autolabel.cli.extract:info",
    "preview": "autolabel.cli.preview:preview",
    "project": "autolabel.cli.project:project",
    "run": "autolabel.cli.run:run_command",
    "split": "autolabel.cli.split:split",
    "views": "autolabel.cli.views:views",
}
"""The commands, one module each, imported when run (`Group.lazy`)."""


@click.group(cls=Group, lazy=_COMMANDS, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="autolabel")
def main() -> None:
    """Robot-supervised crop-row labels from field-robot recordings.

    Turns ROS bags from a robot with a fisheye camera and RTK-GNSS into a dataset of frames,
    ground-projected label masks (0 background, 1 crop, 2 lane) and virtual pinhole views.
    """
