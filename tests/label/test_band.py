import math

import numpy as np
import pytest
from refine_fixtures import MOUNT, ROWS, camera

from autolabel.errors import ProjectError
from autolabel.field.ground import CROP, LANE, planar_pose
from autolabel.label.band import IGNORE, Band, apply_band
from autolabel.label.project import Projector, label_image
from autolabel.refine.agreement import level_points


def test_parse():
    assert Band.parse("0.05") == Band(0.05, "m")
    assert Band.parse("3px") == Band(3.0, "px")
    with pytest.raises(ProjectError, match=r"--ignore-band '-1': give a width > 0 in metres"):
        Band.parse("-1")


def test_metre_band_is_the_ground_within_its_width_of_a_crop_lane_edge():
    cam = camera(160)
    T = planar_pose(0.0, 0.08, math.radians(-2.0)) @ MOUNT
    mask = label_image(cam, T, ROWS)
    banded = apply_band(mask, Band(0.06), Projector(cam, T), T, ROWS)
    assert set(np.unique(banded)) == {0, CROP, LANE, IGNORE}
    assert np.array_equal(banded == 0, mask == 0)  # background is no crop/lane edge
    # Row-frame y of every pixel's ground hit: the band is |y - edge| < 6 cm, up to the
    # diamond of four shifts (a row edge runs along x, so the y shifts find it exactly).
    rays = cam.pixel_to_ray(
        np.stack(np.meshgrid(np.arange(160.0), np.arange(120.0)), -1).reshape(-1, 2)
    )
    y = level_points(np.nan_to_num(rays), T)[:, 1].reshape(mask.shape)
    half, s = 0.5 * ROWS.crop_width, ROWS.lane_spacing
    edge = np.abs(np.abs(y - np.rint(y / s) * s) - half)
    labelled = mask > 0
    inner = labelled & (np.abs(y) < s + half - 0.1)  # not the outer crop edges (background)
    assert (banded[inner & (edge < 0.05)] == IGNORE).mean() > 0.97
    assert (banded[inner & (edge > 0.07)] != IGNORE).mean() > 0.99


def test_pixel_band_is_an_image_dilation():
    cam = camera(160)
    T = planar_pose(0.0, 0.0, 0.0) @ MOUNT
    mask = label_image(cam, T, ROWS)
    banded = apply_band(mask, Band(2, "px"), Projector(cam, T), T, ROWS)
    band = banded == IGNORE
    assert band.any()
    for v, u in zip(*np.nonzero(band), strict=True):
        window = mask[max(0, v - 2) : v + 3, max(0, u - 2) : u + 3]
        own = mask[v, u]
        assert (LANE if own == CROP else CROP) in window
