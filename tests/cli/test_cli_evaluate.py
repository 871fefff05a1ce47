"""The tutorial's evaluate workflow on the demo: `demo --labelme`, then `evaluate`."""

import json

import pytest
from click.testing import CliRunner

from autolabel.cli import main


@pytest.mark.slow
def test_demo_labelme_then_evaluate(tmp_path):
    out = tmp_path / "demo"
    args = ["demo", out, "--frames", "2", "--size", "64x48", "--no-video", "--labelme", "-j", "1"]
    run = CliRunner().invoke(main, [str(a) for a in args])
    assert run.exit_code == 0, run.output
    assert "hand labels (the truth of 2 frames as Labelme JSON)" in run.output
    files = sorted((out / "labels").glob("*.json"))
    assert [f.stem for f in files] == ["recording-000000", "recording-000001"]
    doc = json.loads(files[0].read_text())
    assert (files[0].parent / doc["imagePath"]).is_file()
    quality = next(line for line in run.output.splitlines() if line.startswith("quality:"))
    report_dir = out / "evaluation"
    args = ["evaluate", out / "dataset", "--labels", out / "labels", "-o", report_dir, "-j", "2"]
    run = CliRunner().invoke(main, [str(a) for a in args])
    assert run.exit_code == 0, run.output
    report = json.loads((report_dir / "report.json").read_text())
    assert report["labels"]["format"] == "labelme"
    # The demo prints the same mean IoU of the same masks against the same truth.
    assert f"mean IoU {report['miou']:.4f}" in quality
    assert (report_dir / "worst.png").is_file()
