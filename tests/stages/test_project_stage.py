import dataclasses
import math

import numpy as np
import pytest
from projection_fixtures import POSES, RPY_DEG, XYZ, make_dataset, survey_path

from autolabel.camera import load_camera
from autolabel.dataset import FRAMES, Dataset, read_png
from autolabel.errors import FieldMapError, ProjectError, RigError
from autolabel.field.ground import CROP, LANE, StraightRows, planar_pose
from autolabel.label.band import Band
from autolabel.label.project import label_image
from autolabel.stages.project import ProjectResult, project_dataset
from autolabel.stages.runtime import dataset_camera, default_geometry
from autolabel.stages.scene import SceneOptions
from autolabel.transform import Rigid, camera_mount

MOUNT = camera_mount(XYZ, np.radians(RPY_DEG))
ROWS = StraightRows(1.25, 0.49 * 1.25, 1, 5.0)


@pytest.fixture
def dataset(tmp_path):
    return make_dataset(tmp_path / "ds")


def expected(root, pose, attitude=False, rows=ROWS):
    """The mask of a frame from its known row-relative pose, without the field map."""
    _, lateral, heading, roll, pitch = pose
    T = planar_pose(0.0, lateral, math.radians(heading))
    if attitude:
        T = T @ Rigid.from_xyz_rpy([0, 0, 0], np.radians([roll, pitch, 0.0]))
    camera = load_camera(root / "camera" / "calib_results.txt")
    return label_image(camera, T @ MOUNT, rows)


def test_masks_columns_and_manifest(dataset):
    counts = project_dataset(
        dataset, scene=SceneOptions(field=survey_path(dataset), geometry="local")
    )
    assert counts == ProjectResult(frames=4, projected=3, reused=0, skipped_no_pose=1)
    ds = Dataset(dataset)
    table = ds.read(FRAMES).to_pylist()
    for row, pose in zip(table, POSES, strict=True):
        if pose is None:
            assert row["mask_path"] is None
            assert row["crop_fraction"] is None
            assert row["lateral_offset_m"] is None
            continue
        mask = read_png(ds.path(row["mask_path"]))
        assert row["mask_path"] == f"masks/run1/{row['frame_id']}.png"
        assert mask.shape == (120, 160)
        assert mask.dtype == np.uint8
        assert np.count_nonzero(mask != expected(dataset, pose)) <= 2
        assert row["crop_fraction"] == pytest.approx(np.mean(mask == CROP))
        assert row["lane_fraction"] == pytest.approx(np.mean(mask == LANE))
        assert row["background_fraction"] == pytest.approx(np.mean(mask == 0))
        assert row["lateral_offset_m"] == pytest.approx(pose[1], abs=1e-6)
        assert row["heading_error_deg"] == pytest.approx(pose[2], abs=1e-6)
        assert row["on_row"]
    entry = ds.stage("project")
    assert entry["complete"]
    assert entry["params"]["geometry"] == "local"
    assert entry["params"]["extent_m"] == 5.0
    assert entry["counts"] == dataclasses.asdict(counts)


def test_resume_redoes_only_missing_masks(dataset):
    field = survey_path(dataset)
    project_dataset(dataset, scene=SceneOptions(field=field))
    ds = Dataset(dataset)
    kept = ds.path("masks/run1/1.png").stat().st_mtime_ns
    ds.path("masks/run1/3.png").unlink()
    counts = project_dataset(dataset, scene=SceneOptions(field=field))
    assert counts.projected == 1
    assert counts.reused == 2
    assert ds.path("masks/run1/3.png").is_file()
    assert ds.path("masks/run1/1.png").stat().st_mtime_ns == kept
    assert ds.read(FRAMES).column("crop_fraction").null_count == 1


def test_other_parameters_refuse_without_overwrite(dataset):
    field = survey_path(dataset)
    project_dataset(dataset, scene=SceneOptions(field=field))
    with pytest.raises(
        ProjectError,
        match=r"project stage ran here with other parameters \(extent_m: 5\.0 -> 3\.0\); "
        r"give --overwrite",
    ):
        project_dataset(dataset, scene=SceneOptions(field=field, extent=3.0))
    counts = project_dataset(dataset, scene=SceneOptions(field=field, extent=3.0), overwrite=True)
    assert counts.projected == 3


def test_attitude_applies_roll_and_pitch(dataset):
    project_dataset(
        dataset, scene=SceneOptions(field=survey_path(dataset), attitude=True, geometry="local")
    )
    ds = Dataset(dataset)
    tilted = read_png(ds.path("masks/run1/3.png"))
    assert np.count_nonzero(tilted != expected(dataset, POSES[3], attitude=True)) <= 2
    assert np.count_nonzero(tilted != expected(dataset, POSES[3])) > 100


@pytest.mark.slow
def test_worker_processes_give_the_same_masks(tmp_path):
    one, two = make_dataset(tmp_path / "one"), make_dataset(tmp_path / "two")
    project_dataset(one, scene=SceneOptions(field=survey_path(one)), jobs=1)
    project_dataset(two, scene=SceneOptions(field=survey_path(two)), jobs=2, overlay=True)
    for i in (0, 1, 3):
        a = read_png(one / f"masks/run1/{i}.png")
        b = read_png(two / f"masks/run1/{i}.png")
        np.testing.assert_array_equal(a, b)
        assert read_png(two / f"overlays/run1/{i}.jpg").shape == (120, 160, 3)


def test_map_geometry_agrees_with_local_on_a_straight_row(dataset):
    field = survey_path(dataset)
    project_dataset(dataset, scene=SceneOptions(field=field, geometry="map"))
    mask = read_png(dataset / "masks/run1/0.png")
    want = expected(dataset, POSES[0])
    for k in (CROP, LANE):
        inter = np.count_nonzero((mask == k) & (want == k))
        assert inter / np.count_nonzero((mask == k) | (want == k)) > 0.97


def test_progress_counts_every_frame(dataset):
    steps = []
    project_dataset(dataset, scene=SceneOptions(field=survey_path(dataset)), advance=steps.append)
    assert sum(steps) == 4


def test_camera_size_must_match_frames(tmp_path):
    root = make_dataset(tmp_path / "ds")
    from autolabel.camera.formats import write_ocam_calib
    from autolabel.camera.ocam import OcamCamera

    write_ocam_calib(OcamCamera.fit_equidistant(320, 240, 190.0), root / "camera/calib_results.txt")
    with pytest.raises(
        ProjectError, match=r"frame run1/0 is 160x120 px but the camera model is 320x240"
    ):
        project_dataset(root, scene=SceneOptions(field=survey_path(root)))


def test_no_field_map(dataset):
    with pytest.raises(ProjectError, match="no field map; give --field"):
        project_dataset(dataset)


def test_fieldmap_stage_field_is_the_default(dataset):
    entry = {"params": {"field": str(survey_path(dataset))}, "complete": True}
    Dataset(dataset).set_stage("fieldmap", entry)
    assert project_dataset(dataset).projected == 3


def test_field_far_from_the_track(tmp_path):
    root = make_dataset(tmp_path / "ds")
    far = tmp_path / "far.csv"
    far.write_text("lat,lon,row\n59.70,10.77,0\n59.7001,10.77,0\n59.7002,10.77,0\n")
    with pytest.raises(FieldMapError, match="from the track of"):
        project_dataset(root, scene=SceneOptions(field=far))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"extent": 0.0}, r"extent 0\.0 m: the look-ahead must be > 0 m"),
        ({"geometry": "curvy"}, "unknown geometry 'curvy': give 'local' or 'map'"),
    ],
)
def test_bad_parameters(dataset, kwargs, message):
    with pytest.raises(ProjectError, match=message):
        project_dataset(dataset, scene=SceneOptions(field=survey_path(dataset), **kwargs))


def test_camera_below_ground_in_manifest(dataset):
    ds = Dataset(dataset)
    cam = ds.manifest()["camera"] | {"xyz": [0.4, 0.0, -0.1]}
    ds.update_manifest(camera=cam)
    with pytest.raises(
        ProjectError, match=r"camera z -0\.1 m: the camera must be above the ground"
    ):
        project_dataset(dataset, scene=SceneOptions(field=survey_path(dataset)))


def test_rig_image_circle_narrows_the_labelled_region(dataset):
    ds = Dataset(dataset)
    camera, _, _ = dataset_camera(ds)
    wide = project_dataset(dataset, scene=SceneOptions(field=survey_path(dataset)))
    assert wide.projected == 3
    full = read_png(ds.path(ds.read(FRAMES).to_pylist()[0]["mask_path"]))
    entry = ds.manifest()["camera"]
    ds.update_manifest(camera={**entry, "max_incidence_deg": 60.0})
    narrow_camera, _, _ = dataset_camera(ds)
    assert narrow_camera.max_incidence == pytest.approx(np.radians(60.0))
    assert camera.max_incidence > narrow_camera.max_incidence
    project_dataset(dataset, scene=SceneOptions(field=survey_path(dataset)), overwrite=True)
    narrow = read_png(ds.path(ds.read(FRAMES).to_pylist()[0]["mask_path"]))
    grid = narrow_camera.pixel_to_ray(
        np.stack(np.meshgrid(np.arange(160.0), np.arange(120.0)), -1).reshape(-1, 2)
    )
    outside = ~np.isfinite(grid[:, 0]).reshape(120, 160)
    assert outside.any()
    assert not narrow[outside].any()
    np.testing.assert_array_equal(narrow[~outside], full[~outside])
    assert full[outside].any()  # the narrowed circle did drop labelled pixels


def test_a_raw_survey_takes_the_geometry_of_the_datasets_rig(dataset):
    ds = Dataset(dataset)
    rig = {"field": {"lane_spacing_m": 0.8, "crop_width_m": 0.3, "rows_each_side": 2}}
    ds.update_manifest(rig=rig)
    project_dataset(dataset, scene=SceneOptions(field=survey_path(dataset), geometry="local"))
    rows = StraightRows(0.8, 0.3, 2, 5.0)
    for row, pose in zip(ds.read(FRAMES).to_pylist(), POSES, strict=True):
        if pose is not None:
            mask = read_png(ds.path(row["mask_path"]))
            assert np.count_nonzero(mask != expected(dataset, pose, rows=rows)) <= 2
    ds.update_manifest(rig={"field": {"lane_spacing_m": 0.8, "crop_width_m": 0.9}})
    with pytest.raises(RigError, match=r"copy of the rig\): \[field\]\.crop_width_m: must be less"):
        project_dataset(dataset, scene=SceneOptions(field=survey_path(dataset)), overwrite=True)


def test_defaults_map_for_a_survey_and_a_plain_rerun_reuses_what_was_given(dataset):
    ds = Dataset(dataset)
    first = project_dataset(dataset, scene=SceneOptions(field=survey_path(dataset)))
    assert ds.stage_params("project")["geometry"] == "map"  # a survey: the curved polygons
    assert first.projected == 3
    # Options given once are the stage's until changed: a plain re-run resumes, no refusal
    scene = SceneOptions(geometry="local", attitude=True)
    project_dataset(dataset, scene=scene, ignore_band=Band(2, "px"), overwrite=True)
    masks = {p: p.read_bytes() for p in sorted((dataset / "masks").rglob("*.png"))}
    again = project_dataset(dataset)
    assert (again.projected, again.reused) == (0, 3)
    params = ds.stage_params("project")
    assert (params["geometry"], params["attitude"]) == ("local", True)
    assert params["ignore_band"] == {"width": 2.0, "unit": "px"}
    assert {p: p.read_bytes() for p in masks} == masks
    # Changing one still needs --overwrite; turning the band off is a change too
    with pytest.raises(ProjectError, match=r"other parameters \(attitude: True -> False\)"):
        project_dataset(dataset, scene=SceneOptions(attitude=False))
    with pytest.raises(ProjectError, match=r"other parameters \(ignore_band\)"):
        project_dataset(dataset, ignore_band=False)
    assert project_dataset(dataset, ignore_band=False, overwrite=True).projected == 3
    assert "ignore_band" not in ds.stage_params("project")


def test_rows_from_the_track_default_to_the_straight_model(dataset):
    ds = Dataset(dataset)
    fieldmap = ds.stage("fieldmap") or {}
    params = {**fieldmap.get("params", {}), "survey": str(dataset)}  # as --from-track records
    ds.set_stage("fieldmap", {**fieldmap, "params": params})
    assert default_geometry(ds, field_given=False) == "local"
    assert default_geometry(ds, field_given=True) == "map"
    params["survey"] = "rows.csv"
    ds.set_stage("fieldmap", {**fieldmap, "params": params})
    assert default_geometry(ds, field_given=False) == "map"


def test_a_moved_dataset_keeps_its_own_field_map(tmp_path):
    import shutil

    root = make_dataset(tmp_path / "ds")
    shutil.copy(survey_path(root), root / "rows.csv")
    project_dataset(root, scene=SceneOptions(field=root / "rows.csv"))
    assert Dataset(root).stage_params("project")["field"] == "rows.csv"
    moved = tmp_path / "elsewhere" / "ds"
    shutil.move(root, moved)
    counts = project_dataset(moved)  # the same parameters: nothing to redo, nothing missing
    assert counts.reused == 3
    assert counts.projected == 0
