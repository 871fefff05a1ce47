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


def _scored_agreement(mask, T_base, rows=ROWS):
    """The fraction of scored pixels with a ray whose label at `T_base` equals the mask's."""
    again = label_image(CAMERA, T_base @ MOUNT, rows)
    u, v = np.meshgrid(np.arange(160.0), np.arange(120.0))
    rays = CAMERA.pixel_to_ray(np.stack([u.ravel(), v.ravel()], axis=1))
    scored = (mask != 255) & np.isfinite(rays).all(axis=1).reshape(mask.shape)
    return float((again == mask)[scored].mean())


@pytest.mark.parametrize(
    ("shift", "turn_deg", "tilt"),
    [(0.031, 0.7, None), (-0.12, -3.3, (0.02, 0.015)), (-0.33, 8.5, (0.01, -0.02))],
)
@pytest.mark.parametrize("prune", [True, False])
def test_the_fit_is_as_fine_as_its_last_grid_and_its_agreement_exact(shift, turn_deg, tilt, prune):
    """The last level's grid steps 0.8 mm and 0.016 deg: the fit is within a step of the truth,
    and its agreement is the independently relabelled mask's at the fitted pose (pruned or not:
    the same numbers), never above 1."""
    lateral, heading = 0.05, math.radians(2.0)
    attitude = Rigid.from_xyz_rpy([0, 0, 0], [*tilt, 0.0]) if tilt else Rigid.identity()
    true = planar_pose(0.0, lateral + shift, heading + math.radians(turn_deg)) @ attitude
    mask = label_image(CAMERA, true @ MOUNT, ROWS)
    mask[:10, :] = 255
    reference = Ground(planar_pose(0.0, lateral, heading) @ attitude, ROWS)
    fit = PoseFitter(CAMERA, MOUNT, Search(prune=prune)).fit(mask, reference)
    assert abs(fit.lateral - shift) <= 0.001
    assert abs(math.degrees(fit.heading) - turn_deg) <= 0.03
    fitted = planar_pose(0.0, lateral + fit.lateral, heading + fit.heading) @ attitude
    assert fit.agreement == pytest.approx(_scored_agreement(mask, fitted), abs=1e-12)
    assert 0.999 <= fit.agreement <= 1.0


def test_the_look_ahead_clip_leaves_ground_beyond_it_out():
    """A labeller that labels 50 m of rows fitted to a 5 m mask: clipped, nothing is off."""
    far = StraightRows(1.25, 0.6125, 1, 50.0)
    true = planar_pose(0.0, 0.08, math.radians(1.5))
    mask = label_image(CAMERA, true @ MOUNT, ROWS)  # rows to 5 m, background beyond
    reference = Ground(planar_pose(0.0, 0.0, 0.0), far)
    fit = PoseFitter(CAMERA, MOUNT).fit(mask, reference, clip_extent=5.0)
    assert abs(fit.lateral - 0.08) <= 0.001
    assert abs(math.degrees(fit.heading) - 1.5) <= 0.03
    # The clip is along the base's heading, the mask's rows end across the row: 0.2 % apart.
    assert 0.995 <= fit.agreement <= 1.0
    unclipped = PoseFitter(CAMERA, MOUNT).fit(mask, reference)
    assert unclipped.agreement < fit.agreement - 0.003  # the far rows disagree with the mask


def test_a_mask_whose_rows_are_only_off_the_ground_has_no_pose():
    """Crop marked only where no pixel meets the ground (the sky): nothing to fit."""
    ground = Ground(planar_pose(0.0, 0.0, 0.0), ROWS)
    mask = np.zeros((120, 160), np.uint8)
    mask[:3, :] = 1  # the top rows of a 190 deg fisheye look above the horizon
    fit = PoseFitter(CAMERA, MOUNT).fit(mask, ground)
    assert math.isnan(fit.lateral)
    assert math.isnan(fit.heading)
    assert math.isnan(fit.agreement)
