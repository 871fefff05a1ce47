import json

import numpy as np
import pytest
from click.testing import CliRunner
from field_synth import FRAME, centreline, make_dataset, straight_xy, write_csv

from autolabel.cli import main
from autolabel.dataset import FRAMES, Dataset, read_png
from autolabel.field.io import read_geojson


def run(*args):
    return CliRunner().invoke(main, ["fieldmap", *map(str, args)])


@pytest.fixture
def survey(tmp_path):
    rows = [
        centreline(1, straight_xy(0, 1.25, 20.0, 0.0)),
        centreline(2, straight_xy(2, 1.25, 20.0, 0.0)),
    ]
    return write_csv(tmp_path / "rows.csv", rows)


@pytest.fixture
def dataset(tmp_path):
    t = np.linspace(1.0, 19.0, 40)
    x = np.concatenate([3.0 + t, [60.0]])
    y = np.concatenate([-2.0 + 0.1 * np.sin(t), [-2.0]])
    return make_dataset(tmp_path / "ds", x, y, np.zeros(len(x)))


def test_fieldmap_with_dataset_and_plot(tmp_path, survey, dataset):
    out, png = tmp_path / "field.geojson", tmp_path / "field.png"
    result = run(survey, "-o", out, "--dataset", dataset, "--plot", png, "--crop-fraction", 0.4)
    assert result.exit_code == 0, result.output
    assert "2 surveyed and 3 generated rows" in result.stderr
    assert "41 of 41 frames posed, 40 over a surveyed row" in result.stderr
    fmap = read_geojson(out)
    assert fmap.crop_width == pytest.approx(0.5)
    assert fmap.frame == FRAME
    table = Dataset(dataset).read(FRAMES)
    lateral = np.array(table.column("lateral_offset_m").to_pylist())
    t = np.linspace(1.0, 19.0, 40)
    np.testing.assert_allclose(lateral[:40], 0.1 * np.sin(t), atol=1e-6)
    assert table.column("on_row").to_pylist()[-1] is False
    stage = Dataset(dataset).stage("fieldmap")
    assert stage["complete"] is True
    assert stage["counts"]["on_row"] == 40
    assert stage["params"]["crop_width_m"] == pytest.approx(0.5)
    assert read_png(png).ndim == 3


def test_fieldmap_plot_by_default_with_a_dataset(tmp_path, survey, dataset):
    out = tmp_path / "maps" / "field.geojson"
    result = run(survey, "-o", out, "--dataset", dataset)
    assert result.exit_code == 0, result.output
    assert f"plot: {out.with_suffix('.png')}" in result.stderr
    assert read_png(out.with_suffix(".png")).ndim == 3
    bare = tmp_path / "bare.geojson"
    assert run(survey, "-o", bare).exit_code == 0
    assert not bare.with_suffix(".png").exists()  # no track to show: no plot unless asked


def test_fieldmap_geometry_from_the_rig(tmp_path, survey):
    rig = tmp_path / "rig.toml"
    rig.write_text(
        '[camera]\nintrinsics = "camera_info"\n'
        "[field]\nlane_spacing_m = 1.25\ncrop_width_m = 0.4\nrows_each_side = 2\n"
    )
    out = tmp_path / "f.geojson"
    result = run(survey, "-o", out, "--rig", rig, "-q")
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    meta = json.loads(out.read_text())["autolabel"]
    assert meta["crop_width_m"] == pytest.approx(0.4)
    assert meta["rows_each_side"] == 2
    # Options beat the rig; a field file keeps its geometry unless told otherwise.
    result = run(out, "-o", tmp_path / "g.geojson", "--rig", rig, "--crop-width", 0.3, "-q")
    assert result.exit_code == 0, result.output
    meta = json.loads((tmp_path / "g.geojson").read_text())["autolabel"]
    assert (meta["crop_width_m"], meta["rows_each_side"]) == (0.3, 2)


def test_fieldmap_from_track(tmp_path):
    t = np.arange(0.0, 25.0, 0.1)
    root = make_dataset(tmp_path / "ds", t, np.full_like(t, 1.0), np.zeros_like(t))
    out = tmp_path / "track.geojson"
    result = run("--from-track", root, "-o", out, "--plot", tmp_path / "t.png", "-q")
    assert result.exit_code == 0, result.output
    fmap = read_geojson(out)
    assert len([r for r in fmap.rows if r.surveyed]) == 1
    assert np.abs(fmap.rows[0].line[:, 1] - 1.0).max() < 1e-6


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            ["--crop-width", "1.25"],
            r"crop width 1.25 m must be > 0 and smaller than the lane spacing 1.25 m",
        ),
        (
            ["--lane-spacing", "0.5", "--crop-width", "0.6"],
            r"crop width 0.6 m must be > 0 and smaller than the lane spacing 0.5 m",
        ),
    ],
)
def test_fieldmap_bad_geometry(tmp_path, survey, extra, message):
    result = run(survey, "-o", tmp_path / "f.geojson", *extra)
    assert result.exit_code == 1
    assert result.stderr.strip().splitlines()[-1].startswith(f"autolabel: error: {survey}: ")
    assert message in result.stderr
    assert not (tmp_path / "f.geojson").exists()


def test_fieldmap_survey_far_from_the_dataset(tmp_path, survey):
    root = make_dataset(tmp_path / "far", [5000.0, 5001.0], [0.0, 0.0], [0.0, 0.0])
    result = run(survey, "-o", tmp_path / "f.geojson", "--dataset", root)
    assert result.exit_code == 1
    assert "the rows are 5.0 km from the track of" in result.stderr
    assert "is this the survey of that field?" in result.stderr


def test_fieldmap_usage_errors(tmp_path, survey, dataset):
    result = run(survey, "-o", tmp_path / "f.geojson", "--crop-width", 0.5, "--crop-fraction", 0.4)
    assert result.exit_code == 2  # click.UsageError
    assert "give --crop-width or --crop-fraction, not both" in result.output
    result = run("-o", tmp_path / "f.geojson")
    assert result.exit_code == 2  # click.UsageError
    assert "give CENTRELINES or --from-track DATASET" in result.output
    result = run(survey, "-o", tmp_path / "f.geojson", "--from-track", dataset)
    assert result.exit_code == 2  # click.UsageError
    result = run(survey, "-o", tmp_path / "f.geojson", "--dataset", tmp_path)
    assert result.exit_code == 1
    assert "not a dataset" in result.stderr


def test_fieldmap_help_is_documented():
    result = CliRunner().invoke(main, ["fieldmap", "--help"])
    assert result.exit_code == 0
    for option in (
        "--dataset",
        "--from-track",
        "--lane-spacing",
        "--crop-fraction",
        "--window",
        "--plot",
    ):
        assert option in result.output
