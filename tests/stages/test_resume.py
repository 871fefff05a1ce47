"""Resuming a complete dataset: nothing is rewritten, decoded or started again."""

import dataclasses

import pytest

import autolabel.stages.runtime as runtime
from autolabel.rig import load_rig
from autolabel.stages.pipeline import rig_options, run
from autolabel.synth.record import SynthConfig, write_synthetic
from autolabel.synth.scene import FieldScene


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    config = SynthConfig(frames=4, width=96, height=72, scene=FieldScene(rows=4))
    return write_synthetic(tmp_path_factory.mktemp("resume") / "synthetic", config)


def _files(root):
    return {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


@pytest.mark.slow
def test_a_complete_dataset_resumes_for_free(recording, tmp_path, monkeypatch):
    rig = load_rig(recording.rig)
    options = dataclasses.replace(rig_options(rig), jobs=2)
    out = tmp_path / "dataset"
    first = run(rig, [recording.recording], out, options)
    assert first.project.projected == 4
    assert (out / "cache").is_dir()  # the camera tables, built once
    before = _files(out)

    def no_pool(*args, **kwargs):
        raise AssertionError("a worker pool was started for a complete dataset")

    def no_decode(*args, **kwargs):
        raise AssertionError("a finished output was decoded again")

    monkeypatch.setattr(runtime, "ProcessPoolExecutor", no_pool)
    monkeypatch.setattr("autolabel.stages.project.read_png", no_decode)
    monkeypatch.setattr("autolabel.stages.views.read_png", no_decode)
    again = run(rig, [recording.recording], out, options)
    assert _files(out) == before  # nothing rewritten, not even the previews
    assert again.project.projected == 0
    assert again.project.reused == 4
    assert again.views.reused_frames == again.views.frames == 4
    assert again.views.views == first.views.views
    assert again.fieldmap == first.fieldmap


def test_a_deleted_mask_is_made_again(recording, tmp_path):
    rig = load_rig(recording.rig)
    options = dataclasses.replace(rig_options(rig), jobs=1)
    out = tmp_path / "dataset"
    run(rig, [recording.recording], out, options)
    masks = sorted((out / "masks").rglob("*.png"))
    want = masks[1].read_bytes()
    masks[1].unlink()
    again = run(rig, [recording.recording], out, options)
    assert again.project.projected == 1
    assert again.project.reused == 3
    assert masks[1].read_bytes() == want
