"""Exit codes: 0 ok, 1 input or data, 2 usage, 3 environment, 130 interrupted; `autolabel -q`."""

import errno
from pathlib import Path

import pytest
from click.testing import CliRunner
from projection_fixtures import make_dataset, survey_path

from autolabel.cli import main
from autolabel.cli.common import exit_code
from autolabel.errors import BagError, DatasetError
from autolabel.stages.project import project_dataset
from autolabel.stages.scene import SceneOptions

DOCS = Path(__file__).resolve().parents[2] / "docs" / "cli.md"


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.mark.parametrize("suffix", [".bag", ".mcap", ".db3"])
def test_a_file_that_is_no_recording_is_a_data_error(tmp_path, suffix):
    junk = tmp_path / f"photo{suffix}"
    junk.write_bytes(bytes(range(256)) * 8)
    for args in (["info", junk], ["extract", junk, "-o", tmp_path / "ds", "--track-only"]):
        result = invoke(*args, "-q") if args[0] == "extract" else invoke(*args)
        assert result.exit_code == 1, result.output
        assert result.exception is None or isinstance(result.exception, SystemExit)
        line = result.output.strip().splitlines()[-1]
        assert line.startswith("autolabel: error: ")
        assert str(junk) in line
        assert "not a" in line
    assert not (tmp_path / "ds").exists()


def test_usage_errors_are_2_and_data_errors_1(tmp_path):
    assert invoke("export", tmp_path, "--format", "zip", "-o", tmp_path / "o").exit_code == 2
    assert invoke("info").exit_code == 2
    assert invoke("nosuchcommand").exit_code == 2
    result = invoke("export", tmp_path, "--format", "hf", "-o", tmp_path / "o")
    assert result.exit_code == 1
    assert "frames.parquet" in result.output


@pytest.mark.parametrize(
    "args",
    [
        ["evaluate", "DIR", "--predictions", "DIR"],
        ["extract", "FILE", "--track-only"],
        ["fieldmap", "FILE"],
        ["export", "DIR", "--format", "hf"],
    ],
)
def test_a_missing_output_is_a_usage_error(tmp_path, args):
    """Every command whose -o is required says so (click 8.3+ took a None default as given)."""
    (tmp_path / "f.csv").write_text("lat,lon\n")
    given = [tmp_path if a == "DIR" else tmp_path / "f.csv" if a == "FILE" else a for a in args]
    result = invoke(*given)
    assert result.exit_code == 2, result.output
    assert "Missing option '-o' / '--output'" in result.output


def test_the_environment_is_3():
    full = OSError(errno.ENOSPC, "No space left on device", "/d/x.png")
    assert exit_code(full) == 3
    assert exit_code(PermissionError(errno.EACCES, "Permission denied", "/d")) == 3
    wrapped = DatasetError("cannot write the report")
    wrapped.__cause__ = full
    assert exit_code(wrapped) == 3
    assert exit_code(FileNotFoundError(errno.ENOENT, "No such file", "/in.bag")) == 1
    assert exit_code(BagError("x.bag: no image topic")) == 1


def test_global_quiet_silences_every_command(tmp_path):
    root = make_dataset(tmp_path / "ds")
    project_dataset(root, scene=SceneOptions(field=survey_path(root)))
    loud = invoke("export", root, "--format", "labelme", "-o", tmp_path / "a")
    assert loud.exit_code == 0
    assert "export labelme" in loud.output
    quiet = invoke("-q", "export", root, "--format", "labelme", "-o", tmp_path / "b")
    assert quiet.exit_code == 0
    assert quiet.output == ""
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == sorted(
        p.name for p in (tmp_path / "a").iterdir()
    )


def test_docs_list_the_exit_codes():
    text = DOCS.read_text()
    for code in ("| 0 |", "| 1 |", "| 2 |", "| 3 |", "| 130 |"):
        assert code in text
    assert "autolabel -q COMMAND" in text
