"""No stage is left complete with outputs made from other inputs or parameters (issue 16).

A change upstream (another field map, an edited calibration, a re-extract) either refuses
without --overwrite or removes every output it invalidates, with the stages that made them.
"""

import numpy as np
import pytest
from drive_fixtures import rig, write_drive
from projection_fixtures import make_dataset, survey_path

from autolabel.atomic import write_bytes
from autolabel.camera import OcamCamera, write_ocam_calib
from autolabel.dataset import Dataset, read_png
from autolabel.errors import FieldMapError, ProjectError
from autolabel.field.geometry import Geometry
from autolabel.stages.extract import ExtractOptions, extract
from autolabel.stages.fieldmap import make_fieldmap
from autolabel.stages.project import project_dataset
from autolabel.stages.scene import SceneOptions
from autolabel.stages.views import views_dataset


@pytest.fixture
def labelled(tmp_path):
    """A dataset with a field map (1.25 m lanes) made by the fieldmap stage, and its masks."""
    root = make_dataset(tmp_path / "ds")
    make_fieldmap(survey_path(root), root / "field.geojson", dataset=root, plot=root / "field.png")
    assert project_dataset(root, overlay=True).projected == 3
    return root


def _masks(root):
    return {p.name: read_png(p) for p in sorted((root / "masks").rglob("*.png"))}


def test_another_field_map_is_refused_then_replaces_the_masks(labelled):
    before = _masks(labelled)
    field = (labelled / "field.geojson").read_bytes()
    again = {"dataset": labelled, "geometry": Geometry(lane_spacing=1.5)}
    with pytest.raises(FieldMapError, match=r"fieldmap stage ran here with other parameters"):
        make_fieldmap(survey_path(labelled), labelled / "field.geojson", **again)
    assert (labelled / "field.geojson").read_bytes() == field  # a refused run changes nothing
    make_fieldmap(survey_path(labelled), labelled / "field.geojson", **again, overwrite=True)
    ds = Dataset(labelled)
    assert ds.stage("project") is None  # its masks were of the old map: gone with it
    assert not (labelled / "masks").exists()
    assert not (labelled / "overlays").exists()
    assert not (labelled / "field.png").exists()  # the plot was not asked for this time
    assert project_dataset(labelled).projected == 3
    after = _masks(labelled)
    assert after.keys() == before.keys()
    assert any(not np.array_equal(before[k], after[k]) for k in before)


def test_a_plain_fieldmap_rerun_keeps_the_recorded_geometry(labelled):
    field = labelled / "field.geojson"
    wide = {"dataset": labelled, "geometry": Geometry(lane_spacing=1.5), "plot": None}
    make_fieldmap(survey_path(labelled), field, **wide, window=3.0, overwrite=True)
    assert project_dataset(labelled).projected == 3
    before, text, made = _masks(labelled), field.read_bytes(), field.stat().st_mtime_ns
    # No geometry and no window: those the map was made with, so nothing is stale or refused,
    # and nothing is redone (the map is not even rewritten)
    again = make_fieldmap(survey_path(labelled), field, dataset=labelled)
    assert field.stat().st_mtime_ns == made
    assert (again.lane_spacing_m, Dataset(labelled).stage_params("fieldmap")["window_m"]) == (
        1.5,
        3.0,
    )
    assert field.read_bytes() == text
    assert project_dataset(labelled).reused == 3
    assert all(np.array_equal(before[k], v) for k, v in _masks(labelled).items())


def test_a_field_map_edited_in_place_is_noticed(labelled):
    text = (labelled / "field.geojson").read_text()
    write_bytes(
        labelled / "field.geojson",
        text.replace('"lane_spacing_m": 1.25', '"lane_spacing_m": 1.3').encode(),
    )
    with pytest.raises(ProjectError, match=r"field_sha256"):
        project_dataset(labelled)


def test_an_edited_calibration_is_noticed(labelled):
    write_ocam_calib(
        OcamCamera.fit_equidistant(160, 120, 180.0), labelled / "camera" / "calib_results.txt"
    )
    with pytest.raises(ProjectError, match=r"camera_sha256"):
        project_dataset(labelled)


def test_overwrite_removes_the_overlays_of_the_old_masks(labelled):
    assert list((labelled / "overlays").rglob("*.jpg"))
    project_dataset(
        labelled, scene=SceneOptions(extent=3.0), overwrite=True
    )  # no overlays asked for now
    assert not (labelled / "overlays").exists()
    assert Dataset(labelled).stage("project")["params"]["extent_m"] == 3.0


def test_re_extracting_removes_every_later_output(tmp_path):
    path = write_drive(tmp_path / "drive.bag")
    out = tmp_path / "ds"
    extract([path], out, rig(tmp_path), ExtractOptions())
    (out / "overlays" / "run").mkdir(parents=True)
    (out / "overlays" / "run" / "1.jpg").write_bytes(b"old")
    (out / "field.geojson").write_text("{}")
    Dataset(out).set_stage(
        "fieldmap", {"params": {}, "complete": True, "outputs": ["field.geojson"]}
    )
    Dataset(out).set_stage("project", {"params": {}, "complete": True})
    extract([path], out, rig(tmp_path), ExtractOptions(stride=2), overwrite=True)
    assert not (out / "overlays").exists()
    assert not (out / "field.geojson").exists()
    assert set(Dataset(out).manifest()["stages"]) == {"extract"}


def test_a_folder_with_only_a_cut_short_manifest_write_is_a_new_dataset(tmp_path):
    path = write_drive(tmp_path / "drive.bag")
    out = tmp_path / "ds"
    out.mkdir()
    (out / ".dataset.json.k3j2.tmp").write_text("{")
    result = extract([path], out, rig(tmp_path), ExtractOptions())
    assert result.frames > 0
    assert not list(out.glob(".*.tmp"))


def test_resuming_extract_sweeps_its_temporaries(tmp_path):
    path = write_drive(tmp_path / "drive.bag")
    out = tmp_path / "ds"
    extract([path], out, rig(tmp_path), ExtractOptions())
    stale = [
        out / ".frames.parquet.x1.tmp",
        next((out / "frames").rglob("*.jpg")).with_name(".1.jpg.x2.tmp"),
    ]
    for p in stale:
        p.write_bytes(b"cut short")
    extract([path], out, rig(tmp_path), ExtractOptions())
    assert not any(p.exists() for p in stale)


def test_resuming_project_and_views_sweeps_the_camera_tables_cache(labelled):
    """A write of the tables' cache cut short (a Ctrl-C as the workers start) is swept."""
    views_dataset(labelled)
    cache = labelled / "cache"
    stale = [
        next(cache.glob("projector-*")) / ".band_end.npy.472c87e8.tmp",
        next(cache.glob("stereo-*")) / ".table.npy.0a1b2c3d.tmp",
    ]
    for p in stale:
        p.write_bytes(b"cut short")
    ds = Dataset(labelled)
    ds.set_stage("project", {**ds.stage("project"), "complete": False})  # as a Ctrl-C leaves it
    project_dataset(labelled, overlay=True)
    assert not stale[0].exists()
    stale[0].write_bytes(b"cut short")
    ds.set_stage("views", {**ds.stage("views"), "complete": False})
    views_dataset(labelled)
    assert not any(p.exists() for p in stale)
    assert sorted(p.name for p in next(cache.glob("stereo-*")).iterdir()) == [
        "done",
        "extent.npy",
        "table.npy",
    ]


@pytest.mark.parametrize(("name", "plot"), [("field.kml", None), ("field.geojson", "plot.jpg")])
def test_output_names_must_match_what_is_written(tmp_path, name, plot):
    root = make_dataset(tmp_path / "ds")
    with pytest.raises(FieldMapError, match=r"give a name ending in \.(geojson|png)"):
        make_fieldmap(survey_path(root), tmp_path / name, plot=tmp_path / plot if plot else None)
    assert not (tmp_path / name).exists()
