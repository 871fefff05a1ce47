"""The training examples: a few epochs on a tiny demo, the loss falls, `evaluate` reads the output.

torch is not a dependency of autolabel: these tests skip where it is absent, except in CI
(`CI` set), where `.ci/run` installs the `[train]` extra and a missing torch is a failure.
"""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from autolabel.cli import main
from autolabel.dataset import read_png, read_table

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
pytestmark = pytest.mark.slow  # each script imports torch (~4 s of CPU) in its own process


@pytest.fixture(scope="module", autouse=True)
def _torch():
    if os.environ.get("CI"):
        import torch  # noqa: F401  (CI installs the [train] extra: absent is a failure there)
    else:
        pytest.importorskip("torch")
        pytest.importorskip("torchvision")


def _invoke(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result


def _script(name, *args):
    return subprocess.run(
        [sys.executable, str(EXAMPLES / name), *map(str, args)], capture_output=True, text=True
    )


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A 10-frame 96x72 demo (ideal scene: quick), an unsplit copy, the split one (5/3/2)."""
    out = tmp_path_factory.mktemp("train")
    _invoke(
        "demo", out / "demo", "--frames", "10", "--size", "96x72", "--scene", "ideal",
        "--no-video", "-j", "1", "-q",
    )  # fmt: skip
    dataset = out / "demo" / "dataset"
    shutil.copytree(dataset, out / "unsplit")
    _invoke("split", dataset, "--by", "section", "--section-length", "0.25", "--guard", "0", "-q")
    return out, dataset


def _held(dataset, table="frames"):
    rows = read_table(dataset / f"{table}.parquet").to_pylist()
    return [r for r in rows if r["split"] == "test"]


SEG_ARGS = ("--epochs", "8", "--size", "48x36", "--threads", "1", "--patience", "100", "-q")


@pytest.fixture(scope="module")
def seg_run(tiny):
    out, dataset = tiny
    proc = _script("train_segmentation.py", dataset, "-o", out / "seg", *SEG_ARGS)
    assert proc.returncode == 0, proc.stderr
    return out / "seg"


def test_segmentation_loss_falls_and_evaluate_reads_the_predictions(tiny, seg_run):
    _, dataset = tiny
    run = seg_run
    record = json.loads((run / "training.json").read_text())
    losses = record["train_loss"]
    assert len(losses) == 8
    assert losses[-1] < 0.8 * losses[0], losses
    assert record["settings"]["seed"] == 0
    assert record["samples"] == {"train": 5, "val": 3, "test": 2}
    assert record["predictions"]["split"] == "test"
    held = _held(dataset)
    for row in held:  # one class-id PNG per test frame, at the frame's own size
        mask = read_png(run / "predictions" / row["recording"] / f"{row['frame_id']}.png")
        assert mask.shape == (72, 96)
        assert mask.dtype == np.uint8
        assert set(np.unique(mask)) <= {0, 1, 2}
    assert len(list((run / "predictions").rglob("*.png"))) == len(held) == 2
    _invoke(
        "evaluate", dataset, "--predictions", run / "predictions", "-o", run / "eval", "-j", "1"
    )
    report = json.loads((run / "eval" / "report.json").read_text())
    assert report["predictions"]["matched"] == report["frames"] == 2
    assert report["predictions"]["unmatched"] == []
    assert 0.0 <= report["miou"] <= 1.0


def test_segmentation_from_the_hf_export_is_the_same_run(tiny, seg_run):
    """The export holds the same samples: the same seed gives the same losses, bit for bit."""
    pytest.importorskip("datasets")
    out, dataset = tiny
    _invoke("export", dataset, "--format", "hf", "-o", out / "hf", "-q")
    proc = _script("train_segmentation.py", out / "hf", "-o", out / "from_hf", *SEG_ARGS)
    assert proc.returncode == 0, proc.stderr
    a, b = (json.loads((r / "training.json").read_text()) for r in (seg_run, out / "from_hf"))
    assert a["train_loss"] == b["train_loss"]
    assert a["val_loss"] == b["val_loss"]
    assert a["held_out_iou_vs_labels"] == b["held_out_iou_vs_labels"]
    for path in (seg_run / "predictions").rglob("*.png"):
        other = out / "from_hf" / "predictions" / path.relative_to(seg_run / "predictions")
        assert np.array_equal(read_png(path), read_png(other))


def test_heading_loss_falls_and_evaluate_reads_the_predictions(tiny):
    out, dataset = tiny
    run = out / "heading"
    args = ["--epochs", "6", "--size", "32x24", "--threads", "1", "--patience", "100", "-q"]
    proc = _script("train_heading.py", dataset, "-o", run, *args)
    assert proc.returncode == 0, proc.stderr
    record = json.loads((run / "training.json").read_text())
    assert record["train_loss"][-1] < record["train_loss"][0], record["train_loss"]
    with (run / "views_predictions.csv").open() as f:
        rows = list(csv.DictReader(f))
    held = {r["view_id"] for r in _held(dataset, "views")}
    assert {r["view_id"] for r in rows} == held
    assert len(held) == 6
    low, high = record["settings"]["class_bins"]
    for r in rows:  # the class follows the predicted angle and the views stage's bins
        angle = float(r["row_angle_deg"])
        expected = "left" if angle > high else "right" if angle < low else "straight"
        assert r["class"] == expected
    _invoke(
        "evaluate",
        dataset,
        "--views-predictions",
        run / "views_predictions.csv",
        "-o",
        run / "eval",
        "-j",
        "1",
    )
    report = json.loads((run / "eval" / "report.json").read_text())
    assert report["views"]["views"] == 6
    assert report["views"]["unmatched"] == []
    assert report["views"]["angle_mae_deg"] >= 0


def test_an_unsplit_dataset_is_one_line_and_exit_2(tiny):
    out, _ = tiny
    proc = _script("train_segmentation.py", out / "unsplit", "-o", out / "none")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"error: {out / 'unsplit' / 'frames.parquet'}: has no split column; "
        f"run 'autolabel split {out / 'unsplit'}' first"
    ]
    assert not (out / "none").exists()
