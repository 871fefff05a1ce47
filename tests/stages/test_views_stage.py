import math

import numpy as np
import pytest
from projection_fixtures import POSES, make_dataset, survey_path

from autolabel.camera import OcamCamera
from autolabel.dataset import FRAMES, VIEWS, Dataset, read_png
from autolabel.errors import ViewError
from autolabel.stages.project import project_dataset
from autolabel.stages.sampling import PRESETS, Sampling, preset
from autolabel.stages.scene import SceneOptions
from autolabel.stages.views import views_dataset

SMALL = {"width": 48, "height": 36}


@pytest.fixture
def dataset(tmp_path):
    root = make_dataset(tmp_path / "ds")
    project_dataset(root, scene=SceneOptions(field=survey_path(root)))
    return root


def rows(root):
    return Dataset(root).read(VIEWS).to_pylist()


def test_fixed_yaws_angles_and_files(dataset):
    s = Sampling(fov_deg=140, yaw_deg=(-27.0, 0.0, 27.0), class_bins=(-13.5, 13.5), **SMALL)
    counts = views_dataset(dataset, s)
    assert counts.views == 12
    assert counts.frames_without_pose == 1
    table = rows(dataset)
    assert [r["view_id"] for r in table[:3]] == ["run1/0/0", "run1/0/1", "run1/0/2"]
    for r in table:
        pose = POSES[r["frame_id"]]
        image = read_png(dataset / r["image_path"])
        assert image.shape == (36, 48, 3)
        assert r["fov_deg"] == 140
        assert r["seed"] == 0
        if pose is None:
            assert r["mask_path"] is None
            assert r["row_angle_deg"] is None
            assert r["class"] is None
            assert r["crop_fraction"] is None
            continue
        # The papers' label is -yaw; ours adds the measured heading error.
        assert r["row_angle_deg"] == pytest.approx(-(r["yaw_deg"] + pose[2]), abs=1e-6)
        assert r["heading_error_deg"] == pytest.approx(pose[2], abs=1e-6)
        he = math.radians(pose[2])
        camera_y = pose[1] + 0.4 * math.sin(he) + 0.033 * math.cos(he)
        assert r["lateral_offset_m"] == pytest.approx(camera_y, abs=1e-6)
        mask = read_png(dataset / r["mask_path"])
        assert mask.shape == (36, 48)
        assert r["crop_fraction"] == pytest.approx(np.mean(mask == 1))
        assert 0.8 < r["valid_fraction"] <= 1.0
        if r["valid_fraction"] < 1:  # 140 deg at 27 deg yaw reaches past the image circle
            black = np.count_nonzero(image.sum(axis=2) == 0)
            assert black >= round((1 - r["valid_fraction"]) * 48 * 36)
            assert abs(r["yaw_deg"]) == 27
    assert [r["class"] for r in table[:3]] == ["left", "straight", "right"]


@pytest.mark.slow  # starts a worker pool
def test_draws_do_not_depend_on_the_workers(tmp_path):
    a, b = make_dataset(tmp_path / "a"), make_dataset(tmp_path / "b")
    s = preset("ranges-60", seed=7, **SMALL)
    views_dataset(a, s, scene=SceneOptions(field=survey_path(a)), jobs=1)
    views_dataset(b, s, scene=SceneOptions(field=survey_path(b)), jobs=2)
    assert [r["yaw_deg"] for r in rows(a)] == [r["yaw_deg"] for r in rows(b)]


def test_draws_are_seeded_per_frame_and_recorded(tmp_path):
    a = make_dataset(tmp_path / "a")
    s = preset("ranges-60", seed=7, **SMALL)
    views_dataset(a, s, scene=SceneOptions(field=survey_path(a)), jobs=1)
    ya = [r["yaw_deg"] for r in rows(a)]
    assert all(r["pitch_deg"] == 10.0 for r in rows(a))
    for k, (lo, hi) in enumerate(PRESETS["ranges-60"]["yaw_ranges"]):
        assert all(lo <= y <= hi for y in ya[k::3])
    assert len(set(ya)) == len(ya)
    assert Dataset(a).stage("views")["params"]["sampling"]["seed"] == 7
    other = preset("ranges-60", seed=8, **SMALL).draw("run1/0")
    assert [math.degrees(v.yaw) for v in other] != ya[:3]


def test_pitch_and_roll_ranges():
    s = Sampling(yaw_deg=(0.0, 10.0), pitch_range=(5.0, 15.0), roll_range=(-3.0, 3.0), **SMALL)
    views = s.draw("x/1")
    assert len(views) == 2
    assert all(5 <= math.degrees(v.pitch) <= 15 and -3 <= math.degrees(v.roll) <= 3 for v in views)
    combos = Sampling(yaw_deg=(0.0,), pitch_deg=(0.0, 10.0), roll_deg=(-2.0, 2.0)).draw("x/1")
    assert len(combos) == 4


def test_resume_and_parameters(dataset):
    s = Sampling(yaw_deg=(0.0, 20.0), **SMALL)
    views_dataset(dataset, s)
    kept = (dataset / "views/images/run1/1_0.png").stat().st_mtime_ns
    (dataset / "views/masks/run1/3_1.png").unlink()
    counts = views_dataset(dataset, s)
    assert counts.reused_frames == 3
    assert (dataset / "views/masks/run1/3_1.png").is_file()
    assert (dataset / "views/images/run1/1_0.png").stat().st_mtime_ns == kept
    first = rows(dataset)
    assert len(first) == 8
    with pytest.raises(
        ViewError, match=r"views stage ran here with other parameters \(sampling\.\w+"
    ):
        views_dataset(dataset, Sampling(yaw_deg=(5.0,), **SMALL))
    assert views_dataset(dataset, Sampling(yaw_deg=(5.0,), **SMALL), overwrite=True).views == 4
    # The second view of each frame went with the old parameters: no file of it lingers.
    on_disk = sorted(p.relative_to(dataset).as_posix() for p in (dataset / "views").rglob("*.png"))
    listed = sorted(r[k] for r in rows(dataset) for k in ("image_path", "mask_path") if r[k])
    assert on_disk == listed
    assert not (dataset / "views/images/run1/1_1.png").exists()


def test_project_parameters_are_the_default(dataset):
    views_dataset(dataset, Sampling(**SMALL))
    params = Dataset(dataset).stage("views")["params"]
    assert params["field"] == str(survey_path(dataset).resolve())
    assert params["geometry"] == Dataset(dataset).stage_params("project")["geometry"] == "map"


def test_without_field_map_views_are_images_only(tmp_path):
    root = make_dataset(tmp_path / "ds")
    counts = views_dataset(root, Sampling(**SMALL))
    assert counts.frames_without_labels == 4
    assert all(r["mask_path"] is None and r["row_angle_deg"] is None for r in rows(root))
    assert all(read_png(root / r["image_path"]).shape == (36, 48, 3) for r in rows(root))


def test_no_frames_give_an_empty_table_with_every_column(tmp_path):
    full = make_dataset(tmp_path / "full")
    views_dataset(full, Sampling(**SMALL))
    empty = make_dataset(tmp_path / "empty")
    ds = Dataset(empty)
    ds.write(FRAMES, ds.read(FRAMES).slice(0, 0))
    assert views_dataset(empty, Sampling(**SMALL)).views == 0
    table = ds.read(VIEWS)
    assert table.num_rows == 0
    assert table.schema == Dataset(full).read(VIEWS).schema


def test_camera_size_must_match_frames(tmp_path):
    from autolabel.camera.formats import write_ocam_calib

    root = make_dataset(tmp_path / "ds")
    write_ocam_calib(OcamCamera.fit_equidistant(320, 240, 190.0), root / "camera/calib_results.txt")
    with pytest.raises(
        ViewError,
        match=r"frame run1/0 is 160x120 px but the camera model is 320x240: .*\(4 frames differ\)",
    ):
        views_dataset(root, Sampling(**SMALL))
    assert not (root / VIEWS).exists()


def test_view_that_sees_nothing(tmp_path):
    narrow = OcamCamera.fit_equidistant(160, 120, 100.0)
    root = make_dataset(tmp_path / "ds", camera=narrow)
    with pytest.raises(ViewError, match=r"view yaw 180, pitch 0, roll 0 deg sees nothing"):
        views_dataset(root, Sampling(yaw_deg=(180.0,), fov_deg=30, **SMALL))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"fov_deg": 180.0}, r"--fov 180: a pinhole view needs a field of view in \(0, 180\)"),
        ({"width": 0}, "view size 0x36: give --size WxH with W, H > 0"),
        ({"yaw_ranges": ((5.0, -5.0),)}, "--yaw-range 5:-5 is empty"),
        ({"pitch_range": (3.0, 3.0)}, "--pitch-range 3:3 is empty"),
        ({"per_range": 0}, "--per-range 0: give 1 or more"),
        ({"class_bins": (5.0, -5.0)}, "--class-bins"),
    ],
)
def test_bad_sampling(kwargs, message):
    with pytest.raises(ViewError, match=message):
        Sampling(**(SMALL | kwargs))


def test_unknown_preset():
    with pytest.raises(ViewError, match="unknown preset 'wide': choose one of classes-140"):
        preset("wide")


def test_preset_yaws_are_replaced_by_given_ones():
    s = preset("ranges-60", yaw_deg=(0.0,))
    assert s.yaw_ranges == ()
    assert s.pitch_deg == (10.0,)


@pytest.mark.parametrize("jobs", [1, pytest.param(2, marks=pytest.mark.slow)])  # 2: a pool
def test_exact_views_use_ray_to_pixel_for_every_pixel(dataset, jobs):
    from autolabel.label.views import View, ViewCutter
    from autolabel.stages.runtime import dataset_camera

    s = Sampling(fov_deg=100, yaw_deg=(20.0,), **SMALL)
    views_dataset(dataset, s, exact=True, jobs=jobs)
    assert not (dataset / "cache").exists() or not list((dataset / "cache").rglob("*stereo*"))
    camera, mount, _ = dataset_camera(ds := Dataset(dataset))
    cutter = ViewCutter(camera, mount, 48, 36, math.radians(100), exact=True)
    maps, _ = cutter.map(View(math.radians(20.0)))
    row = ds.read(VIEWS).to_pylist()[0]
    frame = read_png(dataset / ds.read(FRAMES).to_pylist()[0]["image_path"])
    np.testing.assert_array_equal(read_png(dataset / row["image_path"]), cutter.image(frame, maps))
