"""The fused project + views pass: the dataset the two stages make one after the other."""

import json

import numpy as np
import pytest
from projection_fixtures import make_dataset, survey_path

import autolabel.stages.label_pass as label_pass
from autolabel.dataset import FRAMES, VIEWS, Dataset, read_png
from autolabel.label.band import Band
from autolabel.refine.drive import DriveRefine
from autolabel.stages.project import project_dataset
from autolabel.stages.sampling import Sampling
from autolabel.stages.scene import SCENE_OPTIONS, SceneOptions
from autolabel.stages.views import views_dataset

SAMPLING = Sampling(yaw_deg=(-20.0, 0.0, 20.0), fov_deg=60, width=48, height=36)


def _options(root, **extra):
    scene = {"field": survey_path(root), "attitude": True}
    scene |= {k: extra.pop(k) for k in SCENE_OPTIONS if k in extra}
    project = {"scene": SceneOptions(**scene), "overlay": True} | extra
    return project, {"sampling": SAMPLING}


def _separate(root, **extra):
    project, views = _options(root, **extra)
    return project_dataset(root, **project), views_dataset(root, **views)


def _fused(root, jobs=1, **extra):
    return label_pass.label_dataset(root, *_options(root, **extra), jobs=jobs)


def _stages(root, counts=True):
    text = json.dumps(Dataset(root).manifest()["stages"])
    text = text.replace(str(root), "ROOT").replace(str(survey_path(root)), "SURVEY")
    stages = {k: v for k, v in json.loads(text).items() if k in ("project", "views")}
    for entry in stages.values():
        if not counts:  # a resumed stage counts what it reused, as it does run alone
            entry.pop("counts")
    return stages


def _images(root):
    files = sorted(
        p.relative_to(root).as_posix()
        for folder in ("masks", "overlays", "views")
        for p in (root / folder).rglob("*")
        if p.suffix in (".png", ".jpg")
    )
    return files, [read_png(root / f) for f in files]


def assert_same_dataset(a, b, counts=True):
    for table in (FRAMES, VIEWS):
        assert Dataset(a).read(table).equals(Dataset(b).read(table)), table
    assert _stages(a, counts) == _stages(b, counts)
    names_a, pixels_a = _images(a)
    names_b, pixels_b = _images(b)
    assert names_a == names_b
    assert len(names_a) == 3 + 3 + 4 * 3 + 3 * 3  # masks, overlays, view images, view masks
    for name, x, y in zip(names_a, pixels_a, pixels_b, strict=True):
        np.testing.assert_array_equal(x, y, err_msg=name)


def _mtimes(root):
    return {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


@pytest.mark.parametrize(
    ("jobs", "extra"),
    [
        (1, {}),
        (1, {"ignore_band": Band(2, "px"), "geometry": "local"}),
        (1, {"ground": "track", "canopy_height": 0.2}),
        pytest.param(2, {}, marks=pytest.mark.slow),  # a pool of two: spawning costs seconds
    ],
)
def test_fused_pass_makes_the_separate_stages_dataset(tmp_path, jobs, extra):
    a, b = make_dataset(tmp_path / "a"), make_dataset(tmp_path / "b")
    separate = _separate(a, **extra)
    fused = _fused(b, jobs, **extra)
    assert fused == separate
    assert fused[0].projected == 3
    assert fused[1].views == 12
    assert_same_dataset(a, b)
    # A later plain run of either stage finds it complete: nothing is redone or rewritten.
    before = _mtimes(b)
    project, views = _options(b, **extra)
    assert project_dataset(b, **project).projected == 0
    assert views_dataset(b, **views).reused_frames == 4
    assert _mtimes(b) == before


def test_fused_pass_with_refined_poses(tmp_path):
    a, b = make_dataset(tmp_path / "a"), make_dataset(tmp_path / "b")
    refine = DriveRefine(cue="exg", lateral_m=0.1, heading_deg=3.0, window_s=0.0)
    assert _fused(b, refine=refine) == _separate(a, refine=refine)
    assert "refined_lateral_offset_m" in Dataset(b).read(FRAMES).column_names
    assert_same_dataset(a, b)


def test_an_interrupted_pass_resumes_to_the_same_dataset(tmp_path, monkeypatch):
    a, b = make_dataset(tmp_path / "a"), make_dataset(tmp_path / "b")
    _separate(a)
    calls = []
    real = label_pass.view_frame

    def cut_short(task, *args):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(task.row)
        return real(task, *args)

    monkeypatch.setattr(label_pass, "view_frame", cut_short)
    with pytest.raises(KeyboardInterrupt):
        _fused(b)
    monkeypatch.undo()
    ds = Dataset(b)
    assert not ds.stage("project")["complete"]
    assert not ds.stage("views")["complete"]
    kept = {p: p.stat().st_mtime_ns for p in (b / "masks").rglob("*.png")}
    assert len(kept) == 2  # frames 0 and 1 were done, frame 2 has no pose
    project, views = _fused(b)
    assert (project.projected, project.reused) == (1, 2)
    assert (views.views, views.reused_frames) == (12, 2)
    assert {p: p.stat().st_mtime_ns for p in kept} == kept
    assert_same_dataset(a, b, counts=False)


def test_only_the_incomplete_stage_runs(tmp_path, monkeypatch):
    a, b = make_dataset(tmp_path / "a"), make_dataset(tmp_path / "b")
    _separate(a)
    _fused(b)
    (b / "views/masks/run1/1_2.png").unlink()
    masks = {p: p.stat().st_mtime_ns for p in (b / "masks").rglob("*.png")}
    project, views = _fused(b)
    assert project.projected == 0  # complete: returned as recorded, no task given to it
    assert views.reused_frames == 3
    assert {p: p.stat().st_mtime_ns for p in masks} == masks
    assert_same_dataset(a, b, counts=False)
    # And the other way round: a missing mask redoes that mask, the views stay complete.
    (b / "masks/run1/3.png").unlink()
    views_before = {p: p.stat().st_mtime_ns for p in (b / "views").rglob("*.png")}
    project, views = _fused(b)
    assert (project.projected, project.reused) == (1, 2)
    assert views.reused_frames == 4
    assert {p: p.stat().st_mtime_ns for p in (b / "views").rglob("*.png")} == views_before
    assert_same_dataset(a, b, counts=False)


def test_a_change_upstream_redoes_both(tmp_path):
    a, b = make_dataset(tmp_path / "a"), make_dataset(tmp_path / "b")
    _fused(b)
    project, views = _options(b, extent=3.0)
    fused = label_pass.label_dataset(b, project, views, overwrite=True)
    assert (fused[0].projected, fused[1].reused_frames) == (3, 0)
    assert Dataset(b).stage_params("views")["extent_m"] == 3.0
    _separate(a, extent=3.0)
    assert_same_dataset(a, b)
