"""The command line: a thin click group over the library; each command lives in its own module."""

from __future__ import annotations

import click

from autolabel._version import __version__
from autolabel.cli.common import Group


@click.group(cls=Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="autolabel")
def main() -> None:
    """Robot-supervised crop-row labels from field-robot recordings.

    Turns ROS bags from a robot with a fisheye camera and RTK-GNSS into a dataset of frames,
    ground-projected label masks (0 background, 1 crop, 2 lane) and virtual pinhole views.
    """


# Commands register here, one module each.
from autolabel.cli.calibrate import calibrate  # noqa: E402
from autolabel.cli.camera import camera  # noqa: E402
from autolabel.cli.demo import demo  # noqa: E402
from autolabel.cli.evaluate import evaluate  # noqa: E402
from autolabel.cli.export import export_command  # noqa: E402
from autolabel.cli.extract import extract_command, info  # noqa: E402
from autolabel.cli.fieldmap import fieldmap  # noqa: E402
from autolabel.cli.preview import preview  # noqa: E402
from autolabel.cli.project import project  # noqa: E402
from autolabel.cli.run import run_command  # noqa: E402
from autolabel.cli.split import split  # noqa: E402
from autolabel.cli.views import views  # noqa: E402

main.add_command(calibrate)
main.add_command(camera)
main.add_command(demo)
main.add_command(evaluate)
main.add_command(export_command)
main.add_command(extract_command)
main.add_command(info)
main.add_command(fieldmap)
main.add_command(preview)
main.add_command(project)
main.add_command(run_command)
main.add_command(split)
main.add_command(views)
