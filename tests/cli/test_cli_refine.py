import json

from click.testing import CliRunner

from autolabel.cli import main
from autolabel.dataset import read_png

SINTEF = ["--camera-xyz", "0", "0.033", "0.9", "--camera-rpy", "0", "22.15", "0"]
ROWS = ["--lane-spacing", "1.25", "--crop-width", str(0.49 * 1.25), "--extent", "5"]


def run(*args):
    return CliRunner().invoke(main, ["project", *map(str, args)])


def test_single_image_refine_brings_an_offset_pose_back(shared_data, tmp_path):
    folder = shared_data / "sintef"
    image, calib = folder / "straight.png", folder / "realsense_model.xml"
    out = tmp_path / "mask.png"
    offset = ["--lateral-offset", "0.1", "--yaw", "3"]
    result = run(image, "--camera", calib, *SINTEF, *ROWS, *offset, "--refine", "-o", out)
    assert result.exit_code == 0, result.output
    assert "refine: refined: lateral +0.100 -> " in result.output
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["given"] == {"lateral_offset_m": 0.1, "yaw_deg": 3.0}
    assert abs(record["refined"]["lateral_offset_m"]) < 0.03  # documented: 0
    assert abs(record["refined"]["yaw_deg"]) < 1.5
    assert record["score_after"] > record["score_before"] + 0.1
    assert record["status"] == "refined"
    assert record["cue"] == "learned"
    # The mask is the refined pose's: the same as projecting that pose directly.
    direct = tmp_path / "direct.png"
    refined = ["--lateral-offset", record["refined"]["lateral_offset_m"]]
    refined += ["--yaw", record["refined"]["yaw_deg"]]
    assert run(image, "--camera", calib, *SINTEF, *ROWS, *refined, "-o", direct).exit_code == 0
    assert (read_png(direct) != read_png(out)).mean() < 0.002


def test_refine_option_errors(shared_data, tmp_path):
    folder = shared_data / "sintef"
    image, calib = folder / "straight.png", folder / "realsense_model.xml"
    base = [image, "--camera", calib, *SINTEF, "-o", tmp_path / "m.png"]
    result = run(*base, "--refine-range", "0.1", "2")
    assert result.exit_code == 1
    assert "--refine-range needs --refine" in result.output
    result = run(*base, "--refine", "--cue", "ndvi")
    assert result.exit_code == 1
    assert "unknown cue 'ndvi'" in result.output
    result = run(*base, "--refine", "--refine-range", "0", "2")
    assert "--refine-range 0 2: give two values > 0 (m, degrees)" in result.output
