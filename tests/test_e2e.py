"""End to end: a tiny synthetic recording in each container, through the CLI, against truth."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from autolabel.cli import main
from autolabel.synth.record import SynthConfig, write_synthetic
from autolabel.synth.scene import FieldScene
from autolabel.synth.score import load_scene, score, true_row_angle

W, H, FRAMES = 160, 120, 4
OPTIONS = """
[pipeline.views]
size = "80x60"
"""


def _record(tmp_path, container, **kw):
    config = SynthConfig(
        frames=FRAMES,
        width=W,
        height=H,
        container=container,
        position_noise=0.0,
        heading_noise=0.0,
        survey_noise=0.0,
        scene=FieldScene(rows=4),
        **kw,
    )
    return write_synthetic(tmp_path / "synthetic", config)


def _invoke(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result


@pytest.mark.parametrize("container", ["mcap", "ros1", "db3"])
def test_run_on_each_container(tmp_path, container):
    rec = _record(tmp_path, container)
    (tmp_path / "options.toml").write_text("[pipeline]\n" + OPTIONS)
    ds = tmp_path / "dataset"
    args = ["run", rec.rig, rec.recording, "-o", ds, "--options", tmp_path / "options.toml"]
    _invoke(*args, "--jobs", "1", "-q")

    frames = pd.read_parquet(ds / "frames.parquet")
    truth = pd.read_parquet(rec.truth / "poses.parquet")
    assert len(frames) == FRAMES
    assert frames.stamp_ns.tolist() == truth.stamp_ns.tolist()
    for path in frames.image_path:
        assert cv2.imread(str(ds / path)).shape == (H, W, 3)
    for path in frames.mask_path:
        mask = cv2.imread(str(ds / path), cv2.IMREAD_UNCHANGED)
        assert mask.shape == (H, W)
        assert mask.dtype == np.uint8
        assert set(np.unique(mask)) <= {0, 1, 2}

    # Masks against the rendered truth; the row-relative pose against the true drive.
    s = score(ds, rec.truth, view_masks=True)
    assert s.frames == FRAMES
    assert s.iou_crop >= 0.99
    assert s.iou_lane >= 0.99
    np.testing.assert_allclose(frames.lateral_offset_m, truth.lateral_offset_m, atol=2e-3)
    np.testing.assert_allclose(frames.heading_error_deg, truth.heading_error_deg, atol=0.02)

    # Views (the 60 deg preset: one yaw from each of three ranges), their angle labels
    # computed here from the true pose, their masks against masks rendered for them.
    views = pd.read_parquet(ds / "views.parquet")
    assert len(views) == 3 * FRAMES
    assert sorted(views.groupby("frame_id").size().unique()) == [3]
    scene, _ = load_scene(rec.truth)
    by_stamp = truth.set_index("stamp_ns")
    for v in views.to_dict("records"):
        pose = by_stamp.loc[v["stamp_ns"]].to_dict()
        want = math.degrees(true_row_angle(scene, pose, v))
        assert v["row_angle_deg"] == pytest.approx(want, abs=0.02)
        assert cv2.imread(str(ds / v["image_path"])).shape == (60, 80, 3)
        mask = cv2.imread(str(ds / v["mask_path"]), cv2.IMREAD_UNCHANGED)
        assert mask.shape == (60, 80)
    assert s.views == 3 * FRAMES
    assert s.view_iou >= 0.99
    assert set(views["class"]) <= {"left", "straight", "right"}
    assert cv2.imread(str(ds / "contact_sheet.png")) is not None

    # Running again finds everything done.
    out = _invoke(*args, "--jobs", "1").output
    assert f"project: 0 masks projected, {FRAMES} up to date" in out
    assert f"views: {3 * FRAMES} views of {FRAMES} frames ({FRAMES} reused)" in out


@pytest.mark.slow
def test_demo_command(tmp_path):
    out = tmp_path / "demo"
    args = ["demo", out, "--frames", "3", "--size", "96x72", "--no-noise", "--no-video", "-j", "1"]
    args += ["--scene", "ideal"]  # the labeller's own world: exact labels
    result = _invoke(*args)
    line = result.output.strip().splitlines()[-1]
    m = re.match(r"quality: mean IoU (\d\.\d+) of the projected masks", line)
    assert m, result.output
    assert float(m.group(1)) >= 0.99
    assert (out / "dataset" / "contact_sheet.png").is_file()
    assert (out / "recording" / "metadata.yaml").is_file()
    assert "autolabel run" in result.output
    # The second time it reuses the recording and the finished stages.
    again = _invoke(*args).output
    assert "reusing the synthetic recording" in again
    assert "up to date" in again


@pytest.fixture(scope="module")
def demo_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("examples") / "demo"
    _invoke("demo", out, "--frames", "3", "--size", "96x72", "--no-video", "-j", "1", "-q")
    return out / "dataset"


def test_load_dataset_example(demo_dataset):
    script = Path(__file__).resolve().parents[1] / "examples" / "load_dataset.py"
    run = subprocess.run(
        [sys.executable, str(script), str(demo_dataset)], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert "3 frames with masks from 1 recording(s)" in run.stdout
    assert "9 views with a row angle" in run.stdout


@pytest.mark.slow  # imports torch (~4 s of CPU) in a process of its own
def test_torch_dataset_example(demo_dataset):
    pytest.importorskip("torch")  # torch is not a dependency: the example is checked where it is
    script = Path(__file__).resolve().parents[1] / "examples" / "torch_dataset.py"
    run = subprocess.run(
        [sys.executable, str(script), str(demo_dataset)], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert "segmentation: 3 frames" in run.stdout


def test_tables_load_in_pyarrow_pandas_and_polars(demo_dataset):
    import polars as pl
    import pyarrow.parquet as pq

    for name in ("frames.parquet", "gnss.parquet", "views.parquet"):
        path = demo_dataset / name
        table = pq.read_table(path)
        frame = pd.read_parquet(path)
        polars = pl.read_parquet(path)
        assert table.num_rows == len(frame) == polars.height > 0
        assert table.column_names == list(frame.columns) == polars.columns
    frames = pl.read_parquet(demo_dataset / "frames.parquet")
    assert frames["stamp_ns"].dtype == pl.Int64
    assert frames["mask_path"].null_count() == 0


BLOCK_TEST_EXTRAS = """
import importlib.abc, sys

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.partition(".")[0] in ("pandas", "polars"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)

sys.meta_path.insert(0, Block())
from autolabel.cli import main
main(sys.argv[1:])
"""


@pytest.mark.slow
def test_demo_needs_only_the_runtime_dependencies(tmp_path):
    # pandas and polars are test extras: the tool itself must run without them.
    args = ["demo", tmp_path / "demo", "--frames", "3", "--size", "96x72", "--no-video", "-j", "1"]
    run = subprocess.run(
        [sys.executable, "-c", BLOCK_TEST_EXTRAS, *map(str, args)], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "quality: mean IoU" in run.stdout


def test_run_takes_a_time_window(tmp_path):
    rec = _record(tmp_path, "mcap")
    (tmp_path / "options.toml").write_text("[pipeline]\nstages = ['extract']\n")
    ds = tmp_path / "dataset"
    args = ["run", rec.rig, rec.recording, "-o", ds, "--options", tmp_path / "options.toml"]
    _invoke(*args, "--start", "0.3", "--end", "0.7", "-q")
    params = json.loads((ds / "dataset.json").read_text())["stages"]["extract"]["params"]["options"]
    assert (params["start"], params["end"]) == (0.3, 0.7)  # the window reached extract
    truth = pd.read_parquet(rec.truth / "poses.parquet").stamp_ns.tolist()
    kept = pd.read_parquet(ds / "frames.parquet").stamp_ns.tolist()
    assert 0 < len(kept) < FRAMES
    assert kept == truth[truth.index(kept[0]) : truth.index(kept[0]) + len(kept)]
