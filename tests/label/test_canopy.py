"""Standing crop rows: masks against an independent ray march through box canopies."""

import math

import numpy as np
import pytest

from autolabel.camera.base import pixel_grid
from autolabel.camera.ocam import OcamCamera
from autolabel.camera.pinhole import PinholeCamera
from autolabel.errors import ProjectError
from autolabel.field.ground import BACKGROUND, CROP, LANE, StraightRows, planar_pose
from autolabel.field.terrain import Terrain
from autolabel.label.project import Projector
from autolabel.transform import Rigid, camera_mount

ROWS = StraightRows(lane_spacing=1.25, crop_width=0.6, rows_each_side=1, extent=5.0)
MOUNT = camera_mount([0.4, 0.033, 0.9], np.radians([0.0, 22.0, 0.0]))
HILL = Terrain((0.0, 0.1), 0.0, (0.0, 0.06, -0.015, 0.001), (0.03, 0.005), (-1.0, 6.0))


class Generic:
    """The same rows behind the plain labeller protocol: the sampled canopy path."""

    def label(self, xy):
        return ROWS.label(xy)


def ground_z(terrain, x, y):
    return np.zeros_like(x) if terrain is None else terrain.height_at(x, y)


def march(camera, T, terrain, canopy, step=0.005, reach=14.0):
    """Labels by marching every pixel's float64 ray through boxes of every row of the field."""
    rays = camera.pixel_to_ray(pixel_grid(camera.width, camera.height)) @ T.rotation.T
    o = T.translation
    n = len(rays)
    out = np.zeros(n, np.uint8)
    open_ = np.isfinite(rays[:, 0]) & (rays[:, 2] < 0.25)
    s, half = ROWS.lane_spacing, 0.5 * ROWS.crop_width
    for k in range(1, int(reach / step)):
        idx = np.flatnonzero(open_)
        if not idx.size:
            break
        p = o + (k * step) * rays[idx]
        g = ground_z(terrain, p[:, 0], p[:, 1])
        above = p[:, 2] - g
        row = np.rint(p[:, 1] / s)
        in_crop = (np.abs(p[:, 1] - row * s) <= half) & (above <= canopy) & (above >= 0)
        under = above < 0
        labelled = (np.abs(row) <= ROWS.rows_each_side) & (p[:, 0] >= 0) & (p[:, 0] <= 5.0)
        out[idx[in_crop & labelled]] = CROP
        done_ground = under & ~in_crop
        out[idx[done_ground]] = ROWS.label(p[done_ground, :2])
        open_[idx[in_crop | under]] = False
    return out.reshape(camera.height, camera.width)


CAMERAS = [
    OcamCamera.fit_equidistant(160, 120, 190.0),
    PinholeCamera.from_fov(160, 120, math.radians(100.0)),
]


@pytest.mark.parametrize("camera", CAMERAS, ids=["fisheye", "pinhole"])
@pytest.mark.parametrize("terrain", [None, HILL], ids=["plane", "hill"])
def test_straight_rows_canopy_matches_the_march(camera, terrain):
    T = Rigid.from_xyz_rpy([0.0, 0.15, 0.0], [0.03, -0.02, math.radians(6.0)]) @ MOUNT
    projector = Projector(camera, MOUNT)
    mask = projector.label(T, ROWS, terrain=terrain, canopy=0.3)
    want = march(camera, T, terrain, 0.3)
    flat = projector.label(T, ROWS, terrain=terrain)
    # Agreement but for pixels where the 5 mm march steps decide (a ray grazing an edge).
    assert np.mean(mask == want) >= 0.997
    # Standing crop covers more of the image than its footprint, and hides lane behind it.
    assert np.count_nonzero(want == CROP) > 1.15 * np.count_nonzero(flat == CROP)
    assert np.mean(flat == want) < 0.98
    assert np.count_nonzero(want == LANE) > 300


@pytest.mark.parametrize("terrain", [None, HILL], ids=["plane", "hill"])
def test_a_generic_labeller_samples_the_canopy_close_to_the_march(terrain):
    camera = CAMERAS[0]
    T = planar_pose(0.0, -0.1, math.radians(-4.0)) @ MOUNT
    mask = Projector(camera, MOUNT).label(T, Generic(), terrain=terrain, canopy=0.3)
    exact = Projector(camera, MOUNT).label(T, ROWS, terrain=terrain, canopy=0.3)
    want = march(camera, T, terrain, 0.3)
    # Unlike the exact path it cannot see the rows it does not label (their canopies hide
    # nothing) and samples the layer: close, but not exact.
    assert np.mean(mask == want) >= 0.98
    assert np.mean(exact == want) >= np.mean(mask == want)


def test_no_canopy_is_the_ground_and_the_camera_must_be_above_it():
    camera = CAMERAS[0]
    T = planar_pose(0.0, 0.0, 0.0) @ MOUNT
    projector = Projector(camera, MOUNT)
    np.testing.assert_array_equal(projector.label(T, ROWS, canopy=0.0), projector.label(T, ROWS))
    with pytest.raises(ProjectError, match="not above the canopy"):
        projector.label(T, ROWS, canopy=1.2)
    assert BACKGROUND == 0
