import json
import math

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from autolabel.camera import OcamCamera, describe, write_camera_info_yaml, write_ocam_calib
from autolabel.camera.overlay import OUTLINE_COLOUR, RING_COLOUR
from autolabel.cli import main

GREY = 90


@pytest.fixture
def fisheye(tmp_path):
    cam = OcamCamera.fit_equidistant(640, 480, 190.0, radius=300.0)
    path = tmp_path / "calib_results.txt"
    write_ocam_calib(cam, path)
    cv2.imwrite(str(tmp_path / "grey.png"), np.full((480, 640), GREY, np.uint8))
    return cam, path


def run(*args):
    return CliRunner().invoke(main, ["camera", *map(str, args)])


def test_prints_the_model(fisheye):
    cam, path = fisheye
    result = run(path)
    assert result.exit_code == 0, result.output
    assert "OcamCalib fisheye" in result.stdout
    assert "FOV image circle (deg)       190" in result.stdout
    assert "optical axis (u, v) px       319.5, 239.5" in result.stdout
    as_json = run(path, "--json")
    assert json.loads(as_json.stdout) == describe(cam)


def test_pinhole_yaml(tmp_path):
    path = tmp_path / "camera_info.yaml"
    write_camera_info_yaml(
        path, 640, 480, "plumb_bob", [-0.1, 0.01, 0, 0, 0], [400, 0, 319.5, 0, 400, 239.5, 0, 0, 1]
    )
    result = run(path)
    assert result.exit_code == 0, result.output
    assert "pinhole (plumb_bob)" in result.stdout
    assert "focal length (fx, fy) px     400, 400" in result.stdout


def colour_at(image, uv):
    return image[round(uv[1]), round(uv[0])].astype(int)


def test_draws_rings_and_outline(fisheye, tmp_path):
    cam, path = fisheye
    out = tmp_path / "overlay" / "out.png"
    result = run(path, "--image", tmp_path / "grey.png", "-o", out)
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in result.stderr
    drawn = cv2.imread(str(out))
    assert drawn.shape == (480, 640, 3)

    def at(deg, azimuth_deg):
        a, phi = math.radians(deg), math.radians(azimuth_deg)
        ray = [[math.sin(a) * math.cos(phi), math.sin(a) * math.sin(phi), math.cos(a)]]
        return cam.ray_to_pixel(np.array(ray))[0]

    for deg in (10, 40, 70):
        for azimuth in (0, 90, 200):
            colour = colour_at(drawn, at(deg, azimuth))
            assert np.abs(colour - RING_COLOUR).max() < 90, (deg, azimuth, colour)
    assert (colour_at(drawn, at(45, 0)) == GREY).all()  # between rings: untouched
    assert np.abs(colour_at(drawn, at(95, 0)) - OUTLINE_COLOUR).max() < 90  # the image circle
    assert np.abs(colour_at(drawn, [320, 0]) - OUTLINE_COLOUR).max() < 90  # cut by the border
    assert (colour_at(drawn, [5, 5]) == GREY).all()  # a corner outside the circle


def test_user_mistakes_exit_1(fisheye, tmp_path):
    _, path = fisheye
    cv2.imwrite(str(tmp_path / "small.png"), np.zeros((240, 320), np.uint8))
    result = run(path, "--image", tmp_path / "small.png", "-o", tmp_path / "x.png")
    assert result.exit_code == 1
    assert "small.png: the image is 320x240 px but the calibration is for 640x480" in result.stderr
    assert not (tmp_path / "x.png").exists()
    result = run(tmp_path / "nope.txt")
    assert result.exit_code == 1
    assert "nope.txt: calibration file not found" in result.stderr
    (tmp_path / "broken.png").write_bytes(b"not a png")
    result = run(path, "--image", tmp_path / "broken.png", "-o", tmp_path / "x.png")
    assert result.exit_code == 1
    assert "broken.png: cannot decode the image" in result.stderr
    result = run(path, "--image", tmp_path / "grey.png")
    assert result.exit_code == 2  # click: --image without -o
    assert "--image and --output go together" in result.output


def test_quiet(fisheye, tmp_path):
    _, path = fisheye
    result = run(path, "--image", tmp_path / "grey.png", "-o", tmp_path / "q.png", "--quiet")
    assert result.exit_code == 0
    assert "wrote" not in result.stderr
    assert (tmp_path / "q.png").is_file()


def test_help():
    result = run("--help")
    assert result.exit_code == 0
    assert "incidence" in result.output or "rings" in result.output
