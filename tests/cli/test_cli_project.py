import numpy as np
from click.testing import CliRunner
from projection_fixtures import make_dataset, survey_path

from autolabel.cli import main
from autolabel.dataset import FRAMES, Dataset, read_png, write_png
from autolabel.field.ground import CROP, LANE

SINTEF = ["--camera-xyz", "0", "0.033", "0.9", "--camera-rpy", "0", "22.15", "0"]


def run(*args):
    return CliRunner().invoke(main, ["project", *map(str, args)])


def test_single_image_sintef(shared_data, tmp_path):
    folder = shared_data / "sintef"
    out, over = tmp_path / "mask.png", tmp_path / "overlay.png"
    result = run(
        folder / "straight.png",
        "--camera",
        folder / "realsense_model.xml",
        *SINTEF,
        "--lateral-offset",
        "0",
        "--yaw",
        "0",
        "--lane-spacing",
        "1.25",
        "--crop-width",
        0.49 * 1.25,
        "--rows-each-side",
        "1",
        "--extent",
        "5",
        "-o",
        out,
        "--overlay",
        over,
    )
    assert result.exit_code == 0, result.output
    assert "crop 33." in result.output
    mask = read_png(out)
    assert mask.shape == (480, 640)
    assert set(np.unique(mask)) == {0, CROP, LANE}
    assert read_png(over).shape == (480, 640, 3)
    # Turning the robot left moves the rows to the right in the image.
    turned = tmp_path / "turned.png"
    args = ["--camera", folder / "realsense_model.xml", *SINTEF, "--yaw", "10", "-o", turned]
    assert run(folder / "straight.png", *args).exit_code == 0
    assert crop_centre(read_png(turned)[400]) > crop_centre(mask[400]) + 20


def crop_centre(line):
    """Mean column of the crop row under the robot along one image row."""
    cols = np.flatnonzero(line == CROP)
    return cols[(cols > 150) & (cols < 500)].mean()


def test_single_image_errors(shared_data, tmp_path):
    folder = shared_data / "sintef"
    image, calib = folder / "straight.png", folder / "realsense_model.xml"
    result = run(image, "--camera", calib, "-o", tmp_path / "m.png")
    assert result.exit_code == 1
    assert "one image needs --camera-xyz, --camera-rpy" in result.output
    result = run(image, "--camera", calib, *SINTEF, "--extent", "0", "-o", tmp_path / "m.png")
    assert "extent 0.0 m: the look-ahead must be > 0 m" in result.output
    bad_z = ["--camera-xyz", "0", "0", "-0.5", "--camera-rpy", "0", "20", "0"]
    result = run(image, "--camera", calib, *bad_z, "-o", tmp_path / "m.png")
    assert "camera height -0.5 m: the camera must be above the ground" in result.output
    result = run(image, "--camera", calib, *SINTEF, "--crop-width", "2", "-o", tmp_path / "m.png")
    assert "crop width 2 m must be > 0 and less than the lane spacing 1.25 m" in result.output
    result = run(image, "--camera", calib, *SINTEF, "--attitude", "-o", tmp_path / "m.png")
    assert "--attitude is for a dataset" in result.output


def test_image_size_must_match_camera(shared_data, tmp_path):
    folder = shared_data / "sintef"
    small = tmp_path / "small.png"
    write_png(small, np.zeros((240, 320, 3), np.uint8))
    result = run(
        small, "--camera", folder / "realsense_model.xml", *SINTEF, "-o", tmp_path / "m.png"
    )
    assert result.exit_code == 1
    assert "small.png is 320x240 px but the camera model" in result.output
    assert "is 640x480" in result.output


def test_dataset_mode(tmp_path):
    root = make_dataset(tmp_path / "ds")
    result = run(root, "--field", survey_path(root), "--overlay", "-j", "1")
    assert result.exit_code == 0, result.output
    assert "3 masks written, 0 up to date, 1 frames without a pose skipped" in result.output
    assert (root / "overlays/run1/0.jpg").is_file()
    assert Dataset(root).read(FRAMES).column("mask_path").null_count == 1
    again = run(root, "--field", survey_path(root), "--overlay", "-q", "-j", "1")
    assert again.exit_code == 0
    assert again.output == ""
    other = run(root, "--field", survey_path(root), "--extent", "4", "-j", "1")
    assert other.exit_code == 1
    assert "give --overwrite to redo it" in other.output
    wrong = run(root, "--camera-xyz", "0", "0", "1")
    assert wrong.exit_code == 1
    assert "--camera-xyz is for one image" in wrong.output


def test_help():
    result = run("--help")
    assert result.exit_code == 0
    assert "TARGET is a dataset folder" in result.output


def test_unreadable_image_is_one_line(shared_data, tmp_path):
    bad = tmp_path / "photo.png"
    bad.write_bytes(b"not an image")
    calib = shared_data / "sintef" / "realsense_model.xml"
    result = run(bad, "--camera", calib, *SINTEF, "-o", tmp_path / "m.png")
    assert result.exit_code == 1
    assert "photo.png: not an image OpenCV can read (give a PNG or JPEG file)" in result.output


def test_a_plain_rerun_reuses_the_recorded_options(tmp_path):
    root = make_dataset(tmp_path / "ds")
    first = run(root, "--field", survey_path(root), "--geometry", "local", "--attitude", "-j", "1")
    assert first.exit_code == 0, first.output
    plain = run(root, "-j", "1")
    assert plain.exit_code == 0, plain.output
    assert "0 masks written, 3 up to date" in plain.output
    assert Dataset(root).stage_params("project")["attitude"] is True
    changed = run(root, "--no-attitude", "-j", "1")
    assert changed.exit_code == 1
    assert "attitude: True -> False" in changed.output
    assert "give --overwrite" in changed.output
    lone = run(root, "--cue", "exg")
    assert lone.exit_code == 1
    assert "--cue needs --refine" in lone.output
