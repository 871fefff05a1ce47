"""Outputs that no longer match the dataset are never read silently (issue 30).

A split by section made before the masks holds only for the extent it guarded; a stage marked
stale (a calibrated mount) or cut short is refused by the commands that read it; a stage re-run
after an upstream --overwrite keeps the options it ran with.
"""

import pytest
from click.testing import CliRunner
from projection_fixtures import make_dataset, survey_path

from autolabel.cli import main
from autolabel.dataset import FRAMES, VIEWS, Dataset
from autolabel.errors import EvaluateError, ExportError, PreviewError, SplitError
from autolabel.evaluate.run import evaluate_dataset
from autolabel.export.run import export_dataset
from autolabel.stages.calibrate import apply_calibration
from autolabel.stages.fieldmap import make_fieldmap
from autolabel.stages.preview import contact_sheet
from autolabel.stages.project import project_dataset
from autolabel.stages.sampling import Sampling
from autolabel.stages.scene import SceneOptions
from autolabel.stages.split import split_dataset
from autolabel.stages.views import views_dataset

HALVES = (0.5, 0.5, 0.0)
"""Train and val: stretches of 14 m on a 30 m row leave both some frames past a 10 m guard."""
SAMPLING = Sampling(fov_deg=80, yaw_ranges=((-30.0, 30.0),), per_range=3, width=48, height=36)


POSES = [(0.5 + i, 0.02 * (i % 3 - 1), 1.0 * (i % 2), 0.5, -0.5) for i in range(29)] + [None]
"""29 frames a metre apart along the 30 m row, one without a pose."""


@pytest.fixture
def mapped(tmp_path):
    """Frames along one row with their row poses (fieldmap), not yet projected."""
    root = make_dataset(tmp_path / "ds", poses=POSES)
    make_fieldmap(survey_path(root), root / "field.geojson", dataset=root)
    return root


@pytest.fixture
def labelled(mapped):
    project_dataset(mapped)
    views_dataset(mapped, SAMPLING)
    return mapped


def test_a_section_split_made_before_the_masks_refuses_once_they_label_further(mapped, tmp_path):
    split_dataset(mapped, "section", section_length=14.0, fractions=HALVES, seed=2)
    params = Dataset(mapped).stage_params("split")
    assert (params["guard_m"], params["extent_m"]) == (5.0, 5.0)  # no masks yet: the default
    project_dataset(
        mapped, scene=SceneOptions(extent=10.0)
    )  # a first run: nothing of the split was cleared
    assert Dataset(mapped).stage("split")["complete"] is True
    with pytest.raises(ExportError, match=r"the split guarded 5 m .* label 10 m ahead"):
        export_dataset(mapped, "webdataset", tmp_path / "out")
    assert not (tmp_path / "out").exists()
    with pytest.raises(SplitError, match=r"extent_m: 5\.0 -> 10\.0"):
        split_dataset(mapped, "section", section_length=14.0, fractions=HALVES, seed=2)
    split_dataset(mapped, "section", section_length=14.0, fractions=HALVES, seed=2, overwrite=True)
    assert Dataset(mapped).stage_params("split")["guard_m"] == 10.0
    export_dataset(mapped, "webdataset", tmp_path / "out")
    # A guard chosen smaller than the extent is the user's choice, kept while the extent holds.
    split_dataset(
        mapped, "section", section_length=14.0, fractions=HALVES, seed=2, guard=1.5, overwrite=True
    )
    export_dataset(mapped, "webdataset", tmp_path / "out", overwrite=True)
    views_dataset(
        mapped, SAMPLING, scene=SceneOptions(extent=12.0)
    )  # views label further than the masks
    with pytest.raises(ExportError, match=r"guarded 10 m .* label 12 m ahead"):
        export_dataset(mapped, "webdataset", tmp_path / "out", overwrite=True)


def test_a_split_by_recording_does_not_depend_on_the_extent(mapped, tmp_path):
    split_dataset(mapped, "recording", fractions=(1.0, 0.0, 0.0))
    project_dataset(mapped, scene=SceneOptions(extent=10.0))
    assert export_dataset(mapped, "webdataset", tmp_path / "out").samples == {"train": 30}


def _calibrate(root):
    record = {
        "camera": {"xyz": [0.4, 0.033, 0.92], "rpy_deg": [0.3, 23.0, -0.2]},
        "delta": {"pitch_deg": 0.5},
        "score_before": 0.5,
        "score_after": 0.6,
    }
    apply_calibration(Dataset(root), record, root / "calibration.json")


def test_stale_masks_are_refused_by_every_command_that_reads_them(labelled, tmp_path):
    _calibrate(labelled)
    stale = r"the project stage is stale \(camera mount calibrated\)"
    fix = rf"run 'autolabel project {labelled} --overwrite' first"
    with pytest.raises(ExportError, match=rf"{stale}, so export .*; {fix}"):
        export_dataset(labelled, "hf", tmp_path / "hf")
    with pytest.raises(ExportError, match=stale):
        export_dataset(labelled, "mcap", tmp_path / "d.mcap")
    (tmp_path / "pred").mkdir()
    with pytest.raises(EvaluateError, match=rf"{stale}, so evaluate"):
        evaluate_dataset(labelled, tmp_path / "report", predictions=tmp_path / "pred")
    with pytest.raises(PreviewError, match=stale):
        contact_sheet(labelled)
    result = CliRunner().invoke(
        main, ["export", str(labelled), "-q", "--format", "webdataset", "-o", str(tmp_path / "wds")]
    )
    assert result.exit_code == 1  # data the user can fix (docs/cli.md)
    assert result.output.count("\n") == 1
    assert "autolabel project" in result.output
    assert not (tmp_path / "hf").exists()
    assert not (tmp_path / "d.mcap").exists()
    assert not (tmp_path / "report").exists()
    project_dataset(labelled, overwrite=True)  # clears views too, which keep their sampling
    views_dataset(labelled)
    assert export_dataset(labelled, "webdataset", tmp_path / "wds2").samples == {"train": 30}


def test_a_stage_cut_short_is_refused_and_named(labelled, tmp_path):
    ds = Dataset(labelled)
    ds.set_stage("views", {**ds.stage("views"), "complete": False})
    with pytest.raises(ExportError, match=r"views stage is incomplete .* 'autolabel views "):
        export_dataset(labelled, "webdataset", tmp_path / "out", table="views")
    # The frames' export reads no view: it goes on.
    assert export_dataset(labelled, "webdataset", tmp_path / "out").samples == {"train": 30}


def test_views_rerun_after_an_upstream_overwrite_keep_their_sampling(labelled):
    before = Dataset(labelled).read(VIEWS)
    sampling = Dataset(labelled).stage_params("views")["sampling"]
    assert before.num_rows == 30 * 3  # three draws a frame (the one without a pose: no mask)
    project_dataset(labelled, scene=SceneOptions(extent=6.0), overwrite=True)
    assert Dataset(labelled).stage("views") is None  # cleared with the masks
    result = views_dataset(labelled)  # no sampling given: the one it ran with
    assert result.views == before.num_rows
    assert Dataset(labelled).stage_params("views")["sampling"] == sampling
    after = Dataset(labelled).read(VIEWS)
    assert after.column("view_id").to_pylist() == before.column("view_id").to_pylist()
    assert after.column("yaw_deg").to_pylist() == before.column("yaw_deg").to_pylist()
    # The project stage keeps its own: a fieldmap --overwrite does not forget extent 6.
    make_fieldmap(survey_path(labelled), labelled / "field.geojson", dataset=labelled, window=3.0,
                  overwrite=True)  # fmt: skip
    project_dataset(labelled)
    assert Dataset(labelled).stage_params("project")["extent_m"] == 6.0


def test_clearing_the_split_drops_its_column_from_both_tables(labelled):
    split_dataset(labelled, "recording", fractions=(1.0, 0.0, 0.0))
    ds = Dataset(labelled)
    assert "split" in ds.read(VIEWS).column_names
    removed = ds.clear_from("split")
    assert {f"{FRAMES}:split", f"{VIEWS}:split"} <= set(removed)
    assert "split" not in ds.read(FRAMES).column_names
    assert "split" not in ds.read(VIEWS).column_names
    assert ds.read(VIEWS).num_rows == 90
