"""The projector's public contracts: output buffers, its cache, label fractions, view tables."""

import math

import numpy as np
import pytest

from autolabel.camera import OcamCamera
from autolabel.errors import ProjectError, ViewError
from autolabel.field.ground import CROP, IGNORE, LANE, StraightRows
from autolabel.label import project
from autolabel.label.project import Projector, label_fractions, label_image
from autolabel.label.views import StereoTable, ViewCutter
from autolabel.transform import Rigid, camera_mount

CAM = OcamCamera.fit_equidistant(160, 120, 190.0)
ROWS = StraightRows(1.25, 0.6, 1, 5.0)
MOUNT = camera_mount([0.2, 0.03, 0.9], np.radians([2.0, 20.0, -3.0]))


def test_out_is_filled_in_place_or_refused():
    projector = Projector(CAM, MOUNT)
    want = projector.label(MOUNT, ROWS)
    out = np.full((120, 160), 7, np.uint8)
    assert projector.label(MOUNT, ROWS, out=out) is out
    assert np.array_equal(out, want)
    strided = np.zeros((120, 320), np.uint8)[:, ::2]
    with pytest.raises(ProjectError, match="C-contiguous"):
        projector.label(MOUNT, ROWS, out=strided)
    with pytest.raises(ProjectError, match=r"\(120, 160\) uint8 array, got \(120, 161\) uint8"):
        projector.label(MOUNT, ROWS, out=np.zeros((120, 161), np.uint8))
    with pytest.raises(ProjectError, match=r"uint8 array, got .* int32"):
        projector.label(MOUNT, ROWS, out=np.zeros((120, 160), np.int32))


def test_level_frames_share_a_projector_whatever_the_heading():
    project._CACHE.clear()
    for yaw in (0.0, math.pi, -math.pi / 2, 1.0):  # cos/sin give -0.0 entries for some
        T = Rigid.from_xyz_rpy([3.0, -1.0, 0.0], [0.0, 0.0, yaw]) @ MOUNT
        label_image(CAM, T, ROWS)
    assert len(project._CACHE) == 1


def test_fractions_sum_to_one_and_skip_ignore():
    mask = np.array([[0, 1, 2, IGNORE], [1, 1, 2, IGNORE]], np.uint8)
    fractions = label_fractions(mask)
    assert fractions == pytest.approx((1 / 6, 3 / 6, 2 / 6))
    assert sum(fractions) == pytest.approx(1.0)
    assert all(math.isnan(f) for f in label_fractions(np.full((2, 2), IGNORE, np.uint8)))
    with pytest.raises(ProjectError, match="label id 3"):
        label_fractions(np.array([[CROP, LANE, 3]], np.uint8))


def test_a_stereo_table_of_another_camera_is_refused():
    other = OcamCamera.fit_equidistant(160, 120, 180.0)
    with pytest.raises(ViewError, match="another camera"):
        ViewCutter(CAM, MOUNT, 64, 48, math.radians(60), table=StereoTable(other))
    ViewCutter(CAM, MOUNT, 64, 48, math.radians(60), table=StereoTable(CAM))  # its own: fine
