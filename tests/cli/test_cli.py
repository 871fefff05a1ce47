import subprocess
import sys

from click.testing import CliRunner

from autolabel._version import __version__
from autolabel.cli import main


def test_help_and_version():
    runner = CliRunner()
    result = runner.invoke(main, ["--help"])
    assert result.exit_code == 0
    assert "crop-row" in result.output
    result = runner.invoke(main, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output


def test_python_m():
    out = subprocess.run(
        [sys.executable, "-m", "autolabel", "--version"], capture_output=True, text=True, check=True
    )
    assert __version__ in out.stdout
