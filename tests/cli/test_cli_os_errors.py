"""Errors of the operating system (full disk, file size limits) end in one line and exit 2.

The commands run as real processes: a full disk is a real, tiny tmpfs (skipped where this
process may not mount one), a file size limit a real RLIMIT_FSIZE.
"""

import resource
import subprocess
import sys

import cv2
import numpy as np
import pytest

from autolabel.camera import OcamCamera, write_ocam_calib


@pytest.fixture
def camera_and_image(tmp_path):
    cam = OcamCamera.fit_equidistant(320, 240, 190.0)
    write_ocam_calib(cam, tmp_path / "calib.txt")
    noise = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "frame.png"), noise)  # incompressible: a PNG of ~230 kB
    return tmp_path / "calib.txt", tmp_path / "frame.png"


def _camera_overlay(calib, image, out, **kwargs):
    command = [sys.executable, "-m", "autolabel", "camera", str(calib), "--image", str(image)]
    return subprocess.run(
        [*command, "-o", str(out)], capture_output=True, text=True, check=False, **kwargs
    )


def _one_error_line(result):
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    return lines[0]


def test_file_size_limit_is_one_line(camera_and_image, tmp_path):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    out = tmp_path / "drawn.png"
    result = _camera_overlay(*camera_and_image, out, preexec_fn=limit)
    assert result.returncode == 3
    line = _one_error_line(result)
    assert line.startswith(f"autolabel: error: {out}: file too large")
    assert not out.exists()
    assert not list(tmp_path.glob(".drawn.png.*.tmp"))  # the cut-short write is cleaned up


@pytest.fixture
def tiny_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    made = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)],
        capture_output=True,
        check=False,
    )
    if made.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    yield mount
    subprocess.run(["umount", str(mount)], check=False)


@pytest.mark.slow
def test_full_disk_is_one_line_and_the_retry_succeeds(camera_and_image, tiny_disk, tmp_path):
    out = tiny_disk / "drawn.png"
    result = _camera_overlay(*camera_and_image, out)
    assert result.returncode == 3
    line = _one_error_line(result)
    assert line == (
        f"autolabel: error: {out}: no space left on device: free space and re-run to resume"
    )
    assert list(tiny_disk.iterdir()) == []  # neither the file nor its temporary is left
    again = _camera_overlay(*camera_and_image, tmp_path / "drawn.png")
    assert again.returncode == 0, again.stderr
