"""A dataset moved elsewhere (its recording and survey gone) still works: make, move, use."""

import json
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from autolabel.cli import main
from autolabel.synth.record import SynthConfig, write_synthetic
from autolabel.synth.scene import FieldScene

OPTIONS = '[pipeline]\n[pipeline.views]\nsize = "80x60"\n'


def invoke(*args, code=0):
    result = CliRunner().invoke(main, [str(a) for a in args])
    assert result.exit_code == code, result.output
    return result


def absolute_strings(obj, machine, where=""):
    """Yield (where, value) of every string in a JSON value that names a path on `machine`."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from absolute_strings(v, machine, f"{where}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from absolute_strings(v, machine, f"{where}[{i}]")
    elif isinstance(obj, str) and (machine in obj or obj.startswith(("/tmp", "/home"))):
        yield where, obj


@pytest.fixture
def made(tmp_path):
    """A finished dataset made in one folder, its inputs in another."""
    config = SynthConfig(
        frames=4, width=160, height=120, position_noise=0.0, heading_noise=0.0,
        survey_noise=0.0, scene=FieldScene(rows=4),
    )  # fmt: skip
    rec = write_synthetic(tmp_path / "machine_a" / "inputs", config)
    (tmp_path / "options.toml").write_text(OPTIONS)
    ds = tmp_path / "machine_a" / "dataset"
    invoke("run", rec.rig, rec.recording, "-o", ds, "--options", tmp_path / "options.toml",
           "-j", "1", "-q")  # fmt: skip
    invoke("export", ds, "--format", "labelme", "-o", ds / "labelme", "-q")
    return rec, ds


def test_no_record_holds_an_absolute_path(made, tmp_path):
    rec, ds = made
    manifest = json.loads((ds / "dataset.json").read_text())
    assert list(absolute_strings(manifest, str(tmp_path))) == []
    record = json.loads((ds / "labelme" / "export.json").read_text())
    assert list(absolute_strings(record, str(tmp_path))) == []
    for table in ds.rglob("*.parquet"):
        data = pq.read_table(table)
        for name in data.column_names:
            if name.endswith("_path"):
                values = [v for v in data.column(name).to_pylist() if v]
                assert values, (table, name)
                assert not any(Path(v).is_absolute() for v in values), (table, name)
    # the inputs outside the dataset are known by name and bytes
    files = {i["path"]: i["sha256"] for i in manifest["inputs"]}
    assert set(files) == {p.name for p in rec.recording.iterdir() if p.is_file()}


def test_a_moved_dataset_works_without_its_recording(made, tmp_path):
    rec, ds = made
    rig_copy = tmp_path / "rig_copy"
    shutil.copytree(rec.root, rig_copy)  # the rig travels; the recording is deleted below
    moved = tmp_path / "machine_b" / "unpacked" / "dataset"
    moved.parent.mkdir(parents=True)
    shutil.move(str(ds), str(moved))
    shutil.rmtree(tmp_path / "machine_a")
    invoke("preview", moved, "-q")
    invoke("split", moved, "--by", "section", "--section-length", "0.1", "--guard", "0", "-q")
    invoke("export", moved, "--format", "hf", "-o", tmp_path / "hf", "-q")
    invoke("export", moved, "--format", "coco", "-o", tmp_path / "coco", "-q")
    report = tmp_path / "report"
    invoke("evaluate", moved, "--labels", moved / "labelme", "-o", report, "-j", "1", "-q")
    assert json.loads((report / "report.json").read_text())["miou"] >= 0.999
    # the run resumes: without its recording, and with a copy of it somewhere else
    resumed = invoke("run", rig_copy / "rig.toml", "-o", moved, "--options",
                     tmp_path / "options.toml", "-j", "1")  # fmt: skip
    assert "already complete" in resumed.output
    assert "4 up to date" in resumed.output
    again = invoke("run", rig_copy / "rig.toml", rig_copy / "recording", "-o", moved,
                   "--options", tmp_path / "options.toml", "-j", "1")  # fmt: skip
    assert "already complete" in again.output
    # a different recording under the same name is a different input: refused
    (rig_copy / "recording" / "metadata.yaml").write_text("changed: 1\n")
    invoke("run", rig_copy / "rig.toml", rig_copy / "recording", "-o", moved, "--options",
           tmp_path / "options.toml", "-j", "1", "-q", code=1)  # fmt: skip
