"""The row pose read from a mask: the project stage's own masks at known poses are fitted back."""

import math

import numpy as np
import pytest

from autolabel.camera import OcamCamera
from autolabel.evaluate.pose import PoseFitter, Search
from autolabel.field.ground import Ground, StraightRows, planar_pose
from autolabel.label.project import label_image
from autolabel.transform import Rigid, camera_mount

ROWS = StraightRows(1.25, 0.6125, 1, 5.0)
MOUNT = camera_mount([0.3, 0.0, 1.0], np.radians([0.0, 22.5, 0.0]))
CAMERA = OcamCamera.fit_equidistant(160, 120, 190.0)


@pytest.mark.parametrize(
    ("shift", "turn_deg", "tilt"),
    [(0.031, 0.7, None), (-0.12, -3.3, (0.02, 0.015)), (0.0, 0.0, (0.0, 0.03))],
)
def test_a_mask_drawn_at_a_known_pose_is_fitted_back(shift, turn_deg, tilt):
    lateral, heading = 0.05, math.radians(2.0)
    attitude = Rigid.from_xyz_rpy([0, 0, 0], [*tilt, 0.0]) if tilt else Rigid.identity()
    true = planar_pose(0.0, lateral + shift, heading + math.radians(turn_deg)) @ attitude
    mask = label_image(CAMERA, true @ MOUNT, ROWS)
    mask[:10, :] = 255  # not scored: must not matter
    reference = Ground(planar_pose(0.0, lateral, heading) @ attitude, ROWS)
    fit = PoseFitter(CAMERA, MOUNT).fit(mask, reference)
    assert fit.lateral == pytest.approx(shift, abs=0.005)
    assert math.degrees(fit.heading) == pytest.approx(turn_deg, abs=0.1)
    assert fit.agreement > 0.99


def test_a_mask_without_rows_has_no_pose():
    ground = Ground(planar_pose(0.0, 0.0, 0.0), ROWS)
    fit = PoseFitter(CAMERA, MOUNT).fit(np.zeros((120, 160), np.uint8), ground)
    assert math.isnan(fit.lateral)
    assert math.isnan(fit.heading)


def test_search_levels_need_pixel_budgets():
    with pytest.raises(ValueError, match="one pixel budget per search level"):
        PoseFitter(CAMERA, MOUNT, Search(steps=(21, 11), pixels=(4000,)))
