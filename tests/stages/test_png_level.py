"""`--png-level`: the command's PNG compression, in this process and in every worker."""

import click
import pytest
from click.testing import CliRunner

from autolabel import png
from autolabel.cli.options import png_level_option
from autolabel.stages.runtime import run_tasks


def _level(task):
    return png.current_level()


def _nothing():
    pass


@pytest.fixture
def restore_level():
    before = png.current_level()
    yield
    png.set_level(before)


@pytest.mark.slow
def test_workers_write_at_the_parents_level(restore_level):
    png.set_level(7)
    assert list(run_tasks(range(4), _level, _nothing, (), jobs=2)) == [7, 7, 7, 7]


def test_the_option_sets_the_level(restore_level):
    @click.command()
    @png_level_option
    def command():
        click.echo(png.current_level())

    assert CliRunner().invoke(command, ["--png-level", "9"]).output == "9\n"
    bad = CliRunner().invoke(command, ["--png-level", "10"])
    assert bad.exit_code == 2
    assert "0<=x<=9" in bad.output
