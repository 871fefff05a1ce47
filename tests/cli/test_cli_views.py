from click.testing import CliRunner
from projection_fixtures import make_dataset, survey_path

from autolabel.cli import main
from autolabel.dataset import VIEWS, Dataset
from autolabel.stages.project import project_dataset
from autolabel.stages.scene import SceneOptions


def run(*args):
    return CliRunner().invoke(main, ["views", *map(str, args)])


def test_preset_and_overrides(tmp_path):
    root = make_dataset(tmp_path / "ds")
    project_dataset(root, scene=SceneOptions(field=survey_path(root)))
    result = run(root, "--preset", "ranges-60", "--size", "48x36", "--seed", "5", "-j", "1")
    assert result.exit_code == 0, result.output
    assert (
        "12 views of 4 frames (0 frames up to date, 1 without masks or row labels)" in result.output
    )
    table = Dataset(root).read(VIEWS).to_pylist()
    assert {r["pitch_deg"] for r in table} == {10.0}
    assert {r["seed"] for r in table} == {5}
    assert {r["width"] for r in table} == {48}
    again = run(root, "--preset", "ranges-60", "--size", "48x36", "--seed", "5", "-q", "-j", "1")
    assert again.exit_code == 0
    assert again.output == ""
    # A plain re-run reuses the recorded options (the views and --exact), it does not refuse
    plain = run(root, "-j", "1")
    assert plain.exit_code == 0, plain.output
    assert "12 views of 4 frames (4 frames up to date" in plain.output
    assert Dataset(root).read(VIEWS).to_pylist() == table
    other = run(root, "--fov", "50", "-q", "-j", "1")
    assert other.exit_code == 1
    assert "ran here with other parameters" in other.output
    assert "--overwrite" in other.output


def test_lists_ranges_and_bins(tmp_path):
    root = make_dataset(tmp_path / "ds")
    args = ["--yaw", "-27,0,27", "--fov", "140", "--size", "32x24", "--class-bins", "-13.5,13.5"]
    result = run(root, *args, "--field", survey_path(root), "-q", "-j", "1")
    assert result.exit_code == 0, result.output
    table = Dataset(root).read(VIEWS).to_pylist()
    assert [r["yaw_deg"] for r in table[:3]] == [-27.0, 0.0, 27.0]
    assert [r["class"] for r in table[:3]] == ["left", "straight", "right"]
    ranges = ["--yaw-range", "-15:-5", "--yaw-range", "5:15", "--per-range", "2"]
    result = run(root, *ranges, "--size", "32x24", "--overwrite", "-q", "-j", "1")
    assert result.exit_code == 0, result.output
    assert Dataset(root).read(VIEWS).num_rows == 16


def test_bad_options(tmp_path):
    root = make_dataset(tmp_path / "ds")
    cases = [
        (["--fov", "180"], "--fov 180: a pinhole view needs a field of view in (0, 180) deg"),
        (["--size", "0x48"], "view size 0x48: give --size WxH with W, H > 0"),
        (["--yaw-range", "5:-5"], "--yaw-range 5:-5 is empty: give LOW:HIGH with LOW < HIGH"),
        (["--yaw-range", "5"], "'5' is not an interval LOW:HIGH"),
        (["--yaw", "a,b"], "'a,b' is not a comma-separated list of numbers"),
        (["--size", "640"], "'640' is not a size WxH"),
        (["--class-bins", "1,2,3"], "give two edges LOW,HIGH"),
    ]
    for args, message in cases:
        result = run(root, *args)
        # a value click cannot parse is a usage error (2); one it parses but autolabel refuses, 1
        assert result.exit_code == (2 if "is not" in message or "edges" in message else 1), args
        assert message in result.output, result.output
