"""Camera models refuse what they cannot represent, and accept every real number type."""

import numpy as np
import pytest

from autolabel.camera import OcamCamera, PinholeCamera
from autolabel.camera.ocam import fit_invpol
from autolabel.errors import CameraError


def test_numpy_scalars_are_intrinsics():
    cam = PinholeCamera(np.float32(300), np.float64(300), np.float32(159.5), 119.5, 320, 240)
    assert type(cam.fx) is float
    assert cam.fx == 300.0
    assert cam.linear_intrinsics() == (300.0, 300.0, 159.5, 119.5)


@pytest.mark.parametrize("size", [(160.9, 120), (160, 0), (True, 120), ("160", 120)])
def test_sizes_must_be_positive_whole_numbers(size):
    with pytest.raises(CameraError, match="image size must be positive whole numbers"):
        PinholeCamera(300, 300, 80, 60, *size)
    with pytest.raises(CameraError, match="image size must be positive whole numbers"):
        OcamCamera((-100.0, 0.0, 1e-4), 60, 80, 1, 0, 0, *size)


def test_a_whole_float_size_is_an_int():
    assert PinholeCamera(300, 300, 80, 60, 160.0, np.int64(120)).width == 160


def test_private_tables_are_read_only():
    cam = PinholeCamera(300, 300, 80, 60, 160, 120, "plumb_bob", (0.1, -0.05, 0, 0, 0))
    fish = OcamCamera.fit_equidistant(160, 120, 190.0)
    for array in (cam._k, cam._table.values, fish._a, fish._ainv, fish._table.slope):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 1.0


def test_fits_that_miss_their_tolerance_are_errors():
    with pytest.raises(CameraError, match=r"no pol of degree 4..12 .* within 1e-09 px"):
        OcamCamera.fit_equidistant(160, 120, 250.0, tol_px=1e-9)
    fish = OcamCamera.fit_equidistant(160, 120, 190.0)
    with pytest.raises(CameraError, match=r"no invpol of up to 3 terms .* within 1e-06 px"):
        fit_invpol(fish, tol_px=1e-6, max_terms=3)
