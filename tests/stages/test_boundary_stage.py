"""`--boundary image` and `--far-field` in the project stage, the views stage and the CLI.

The frames of the tiny projection dataset are repainted from rows 0.80 m wide (the map says
0.6125 m), so the image has something to correct; its own coordinate images (no crop, no
lane) are the frames whose classes do not separate.
"""

import math

import numpy as np
import pyarrow.parquet as pq
import pytest
from boundary_fixtures import WavyRows, paint
from click.testing import CliRunner
from projection_fixtures import POSES, RPY_DEG, XYZ, make_dataset, survey_path

from autolabel.camera import load_camera
from autolabel.cli import main
from autolabel.dataset import FRAMES, Dataset, read_png, write_png
from autolabel.errors import AutolabelError, ProjectError
from autolabel.field.ground import CROP, IGNORE, planar_pose
from autolabel.label.band import Band
from autolabel.label.project import label_image
from autolabel.refine.boundary import Boundary
from autolabel.stages.boundary import COLUMNS
from autolabel.stages.options import parse_options, project_boundary
from autolabel.stages.project import project_dataset
from autolabel.stages.scene import SceneOptions
from autolabel.stages.views import views_dataset
from autolabel.transform import camera_mount

SIZE = (320, 240)
IMAGE = Boundary("image")


def repaint(root, crop_width=0.80):
    """Paint every posed frame from rows `crop_width` wide at its true pose; return truths."""
    camera = load_camera(root / "camera" / "calib_results.txt")
    mount = camera_mount(XYZ, np.radians(RPY_DEG))
    truths = {}
    for i, pose in enumerate(POSES):
        if pose is None:
            continue
        _, lateral, heading, _, _ = pose
        T = planar_pose(0.0, lateral, math.radians(heading)) @ mount
        truth = label_image(camera, T, WavyRows(crop_width))
        write_png(root / f"frames/run1/{i:06d}.png", paint(truth, seed=i))
        truths[i] = truth
    return truths


@pytest.fixture
def painted(tmp_path):
    root = make_dataset(tmp_path / "ds", size=SIZE)
    return root, repaint(root)


def masks(root):
    ds = Dataset(root)
    rows = ds.read(FRAMES).to_pylist()
    return {r["frame_id"]: read_png(ds.path(r["mask_path"])) for r in rows if r["mask_path"]}


def iou(a, b, k):
    return np.sum((a == k) & (b == k)) / np.sum((a == k) | (b == k))


def test_image_mode_redraws_records_and_keeps_background(painted, tmp_path):
    root, truths = painted
    field = survey_path(root)
    strips_root = make_dataset(tmp_path / "strips", size=SIZE)
    repaint(strips_root)
    project_dataset(
        strips_root, scene=SceneOptions(field=survey_path(strips_root), geometry="local")
    )
    counts = project_dataset(
        root, scene=SceneOptions(field=field, geometry="local"), boundary=IMAGE
    )
    assert (counts.projected, counts.redrawn, counts.boundary_fallback) == (3, 3, 0)
    strips, image = masks(strips_root), masks(root)
    for i, truth in truths.items():
        assert np.array_equal(image[i] == 0, strips[i] == 0)
        assert iou(image[i], truth, CROP) > iou(strips[i], truth, CROP) + 0.04
    table = pq.read_table(root / "frames.parquet").to_pylist()
    for row in table:
        if row["mask_path"] is None:
            assert all(row[c] is None for c in COLUMNS)
            continue
        assert row["boundary_fallback"] is False
        assert row["boundary_separation"] > 0.15
        assert 0 < row["boundary_moved_fraction"] < 0.5
        widths = row["crop_width_fit_m"]
        assert len(widths) == 3  # the rows seen, left to right, each a list of sections
        # The row under the robot: both its edges border lanes (an outer row's outer edge
        # borders background, which the image never moves).
        seen = [v for v in widths[1] if v is not None]
        assert np.median(seen) == pytest.approx(0.80, abs=0.06)
    params = Dataset(root).stage("project")["params"]
    assert params["boundary"] == {"mode": "image", "band_m": 0.15, "cue": "learned",
                                  "uncertain": "keep"}  # fmt: skip
    assert "boundary" not in Dataset(strips_root).stage("project")["params"]


def test_resume_reads_records_back_and_redoes_a_frame_without_one(painted):
    root, _ = painted
    field = survey_path(root)
    project_dataset(root, scene=SceneOptions(field=field, geometry="local"), boundary=IMAGE)
    before = pq.read_table(root / "frames.parquet").select(list(COLUMNS)).to_pylist()
    again = project_dataset(root, scene=SceneOptions(field=field))  # as last run: image mode
    assert (again.projected, again.reused) == (0, 3)
    (root / "cache/boundary/run1/1.json").unlink()
    (root / "dataset.json").write_text(
        (root / "dataset.json").read_text().replace('"complete": true', '"complete": false')
    )
    resumed = project_dataset(root, scene=SceneOptions(field=field))
    assert (resumed.projected, resumed.reused) == (1, 2)
    after = pq.read_table(root / "frames.parquet").select(list(COLUMNS)).to_pylist()
    assert after == before


def test_changing_the_boundary_invalidates_masks_and_columns(painted):
    root, _ = painted
    field = survey_path(root)
    project_dataset(root, scene=SceneOptions(field=field, geometry="local"), boundary=IMAGE)
    with pytest.raises(ProjectError, match="overwrite"):
        project_dataset(
            root, scene=SceneOptions(field=field), boundary=Boundary("image", band_m=0.1)
        )
    with pytest.raises(ProjectError, match="overwrite"):
        project_dataset(root, scene=SceneOptions(field=field), boundary=Boundary())
    project_dataset(root, scene=SceneOptions(field=field), boundary=Boundary(), overwrite=True)
    names = pq.read_table(root / "frames.parquet").column_names
    assert not set(COLUMNS) & set(names)
    assert not (root / "cache/boundary").exists()
    camera = load_camera(root / "camera" / "calib_results.txt")
    mount = camera_mount(XYZ, np.radians(RPY_DEG))
    _, lateral, heading, _, _ = POSES[0]
    T = planar_pose(0.0, lateral, math.radians(heading)) @ mount
    from boundary_fixtures import MAP

    assert np.count_nonzero(masks(root)[0] != label_image(camera, T, MAP)) <= 2


def test_frames_without_separation_keep_the_strips(tmp_path):
    root = make_dataset(tmp_path / "ds", size=SIZE)  # coordinate images: no crop, no lane
    strips_root = make_dataset(tmp_path / "strips", size=SIZE)
    project_dataset(
        strips_root, scene=SceneOptions(field=survey_path(strips_root), geometry="local")
    )
    counts = project_dataset(
        root, scene=SceneOptions(field=survey_path(root), geometry="local"), boundary=IMAGE
    )
    assert (counts.redrawn, counts.boundary_fallback) == (0, 3)
    for i, mask in masks(root).items():
        assert np.array_equal(mask, masks(strips_root)[i])
    table = pq.read_table(root / "frames.parquet").to_pylist()
    for row in table:
        if row["mask_path"] is not None:
            assert row["boundary_fallback"] is True
            assert row["boundary_moved_fraction"] == 0.0
            assert row["boundary_separation"] < 0.15


def test_uncertain_ignore_and_far_field_ignore_mark_255(painted):
    root, _ = painted
    field = survey_path(root)
    project_dataset(
        root,
        scene=SceneOptions(field=field, geometry="local"),
        boundary=Boundary("image", uncertain="ignore"),
        far_field="ignore",
    )
    for mask in masks(root).values():
        assert np.any(mask == IGNORE)
    params = Dataset(root).stage("project")["params"]
    assert params["far_field"] == "ignore"
    assert params["boundary"]["uncertain"] == "ignore"


def test_image_mode_refuses_the_strips_ignore_band(painted):
    root, _ = painted
    with pytest.raises(ProjectError, match="--boundary-uncertain ignore"):
        project_dataset(
            root,
            scene=SceneOptions(field=survey_path(root)),
            boundary=IMAGE,
            ignore_band=Band(0.05, "m"),
        )


def test_views_cut_their_masks_from_the_redrawn_masks(painted, tmp_path):
    root, _ = painted
    strips_root = make_dataset(tmp_path / "strips", size=SIZE)
    repaint(strips_root)
    project_dataset(
        strips_root, scene=SceneOptions(field=survey_path(strips_root), geometry="local")
    )
    project_dataset(
        root, scene=SceneOptions(field=survey_path(root), geometry="local"), boundary=IMAGE
    )
    views_dataset(root)
    views_dataset(strips_root)
    assert "masks_from_project" in Dataset(root).stage("views")["params"]
    assert "masks_from_project" not in Dataset(strips_root).stage("views")["params"]
    image = pq.read_table(root / "views.parquet").to_pylist()
    strips = pq.read_table(strips_root / "views.parquet").to_pylist()
    wider = 0
    for a, b in zip(image, strips, strict=True):
        assert a["mask_path"] == b["mask_path"]
        if a["mask_path"] is None:
            continue
        ma, mb = read_png(root / a["mask_path"]), read_png(strips_root / b["mask_path"])
        # The same views; background as projected (to the cut's nearest pixel), the rows
        # as the redrawn frame masks have them: wider (the truth is 0.80 m, the map 0.6125).
        assert np.mean((ma == 0) != (mb == 0)) < 0.01
        wider += int(np.sum(ma == CROP) > np.sum(mb == CROP))
    assert wider >= 3


def test_cli_boundary_options(painted):
    root, _ = painted
    runner = CliRunner()
    base = ["project", str(root), "-q", "-j", "1", "--field", str(survey_path(root))]
    bad = runner.invoke(main, [*base, "--boundary-band", "0.1"])
    assert bad.exit_code == 1
    assert "--boundary-band needs --boundary image" in bad.output
    ok = runner.invoke(main, [*base, "--geometry", "local", "--boundary", "image", "--cue", "exg"])
    assert ok.exit_code == 0, ok.output
    assert Dataset(root).stage("project")["params"]["boundary"]["cue"] == "exg"
    cue_alone = runner.invoke(main, [*base, "--cue", "exg", "--overwrite"])
    assert cue_alone.exit_code == 1
    assert "--cue needs --refine or --boundary image" in cue_alone.output


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"boundary-band": 0.1}, r"\[pipeline.project\]: --boundary-band needs --boundary image"),
        ({"boundary": "edges"}, r"--boundary 'edges': give one of strips, image"),
        ({"boundary": "image", "boundary-band": -1}, r"--boundary-band -1: give a width > 0"),
        ({"far-field": "grey"}, r"--far-field 'grey': give one of background, ignore"),
        ({"cue": "exg"}, r"--cue needs --refine or --boundary image"),
    ],
)
def test_pipeline_table_boundary_options_are_checked_before_any_work(table, message):
    with pytest.raises(AutolabelError, match=message):
        parse_options({"project": table}, where="rig.toml")


def test_pipeline_table_gives_the_boundary():
    o = parse_options({"project": {"boundary": "image", "boundary-band": 0.2, "cue": "exg"}})
    assert project_boundary(o.of("project")) == Boundary("image", 0.2, "exg", "keep")
    assert project_boundary(parse_options({}).of("project")) is None


def test_fused_pass_makes_the_separate_stages_dataset(tmp_path):
    from test_label_pass import SAMPLING, assert_same_dataset

    from autolabel.stages.label_pass import label_dataset

    a, b = (make_dataset(tmp_path / name, size=SIZE) for name in ("a", "b"))
    for root in (a, b):
        repaint(root)
    project = {"overlay": True, "boundary": IMAGE, "far_field": "ignore"}
    project_dataset(a, scene=SceneOptions(field=survey_path(a), geometry="local"), **project)
    views_dataset(a, SAMPLING)
    scene = SceneOptions(field=survey_path(b), geometry="local")
    label_dataset(b, {"scene": scene, **project}, {"sampling": SAMPLING})
    text_a = (a / "dataset.json").read_text().replace(str(a), "ROOT")
    assert "masks_from_project" in text_a
    assert_same_dataset(a, b)


def test_refine_then_boundary_image(painted):
    from autolabel.refine.drive import DriveRefine

    root, _ = painted
    counts = project_dataset(
        root,
        scene=SceneOptions(field=survey_path(root), geometry="local"),
        refine=DriveRefine(),
        boundary=IMAGE,
    )
    assert counts.redrawn + counts.boundary_fallback == 3
    params = Dataset(root).stage("project")["params"]
    assert {"refine", "boundary"} <= params.keys()
    names = pq.read_table(root / "frames.parquet").column_names
    assert {"refine_status", *COLUMNS} <= set(names)
