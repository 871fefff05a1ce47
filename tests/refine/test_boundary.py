"""Boundaries drawn by the image (`--boundary image`): rendered scenes with known truth.

The scene's rows may be wider than the map's (the paper's second error): the image mode must
follow them, keep every row one piece, every lane a lane and background as projected, move
nothing where the image does not separate the classes, and stay in its band on the ground.
"""

import math

import cv2
import numpy as np
import pytest
import refine_fixtures as rf
from boundary_fixtures import MAP, WavyRows, paint

from autolabel.field.ground import CROP, IGNORE, LANE, StraightRows, planar_pose
from autolabel.label.project import Projector, RayGrid, label_image
from autolabel.refine.agreement import level_points
from autolabel.refine.boundary import Boundary, frame_band, work_grid
from autolabel.refine.cues import lab_counts
from autolabel.refine.edges import whole_cores
from autolabel.refine.redraw import interiors, redraw
from autolabel.stages.boundary import corridor, mark_far_field

WIDE = 0.80
T_BASE = planar_pose(0.0, rf.LATERAL, rf.HEADING)
T_CAM = T_BASE @ rf.MOUNT


def render(truth_rows=None, seed=3):
    """Return a painted frame, its truth, the strips, T_row_camera and T_row_base."""
    cam = rf.camera(480)
    truth = label_image(cam, T_CAM, truth_rows or WavyRows(MAP.crop_width))
    image = paint(truth, seed)
    return image, truth, label_image(cam, T_CAM, MAP), T_CAM, T_BASE


def run(image, strips, T, T_base, options=None, rows=MAP):
    options = options or Boundary("image")
    grid = work_grid(rf.camera(480))
    band = frame_band(grid, T, T_base, rows, options.fitted(rows.crop_width, 0.6375))
    return redraw(strips, grid.coarse(image), band, options, rows.crop_width)


def iou(a, b, k):
    return np.sum((a == k) & (b == k)) / np.sum((a == k) | (b == k))


def pieces(mask, k, connectivity):
    return cv2.connectedComponents((mask == k).astype(np.uint8), connectivity=connectivity)[0] - 1


@pytest.fixture(scope="module")
def wide():
    return render(WavyRows(WIDE))


def test_rows_wider_than_the_map_are_followed(wide):
    image, truth, strips, T, T_base = wide
    out = run(image, strips, T, T_base)
    assert not out.fallback
    assert out.separation > 0.5
    before, after = iou(strips, truth, CROP), iou(out.mask, truth, CROP)
    assert after > before + 0.05, (before, after)
    assert iou(out.mask, truth, LANE) > iou(strips, truth, LANE)
    assert 0.01 < out.moved < 0.3


def test_fitted_width_per_row_section_reports_the_wider_rows(wide):
    image, _, strips, T, T_base = wide
    out = run(image, strips, T, T_base)
    assert len(out.widths) == 3  # the row under the robot and one each side
    middle = np.array(out.widths[1], dtype=float)
    near = middle[1:4]  # 1-4 m ahead: well seen
    assert np.all(np.isfinite(near))
    # The band allows 0.15 m a side: the 0.80 m rows of a 0.6125 m map are within reach.
    assert np.all(np.abs(near - WIDE) < 0.08), middle
    image, _, strips, T, T_base = render()
    ideal = run(image, strips, T, T_base)
    assert np.nanmean(np.array(ideal.widths[1][1:4])) == pytest.approx(MAP.crop_width, abs=0.05)


def test_a_row_width_varying_along_the_row_is_followed():
    image, truth, strips, T, T_base = render(WavyRows(MAP.crop_width, 0.2))
    out = run(image, strips, T, T_base)
    assert iou(out.mask, truth, CROP) > iou(strips, truth, CROP) + 0.03
    middle = np.array(out.widths[1][:5], dtype=float)
    want = MAP.crop_width + 0.2 * np.sin(2 * np.pi * (np.arange(5) + 0.5) / 3.0)
    ok = np.isfinite(middle)
    assert ok.sum() >= 3
    # A metre's mean of the sine, clipped by the band (+-0.15 m a side)
    assert np.corrcoef(middle[ok], want[ok])[0, 1] > 0.8


def test_on_the_ideal_scene_it_is_no_worse_than_the_strips():
    image, truth, strips, T, T_base = render()
    out = run(image, strips, T, T_base)
    assert iou(out.mask, truth, CROP) >= iou(strips, truth, CROP) - 0.005
    assert iou(out.mask, truth, LANE) >= iou(strips, truth, LANE) - 0.005


def test_rows_stay_one_piece_lanes_stay_lanes_background_untouched(wide):
    image, _, strips, T, T_base = wide
    out = run(image, strips, T, T_base, Boundary("image", band_m=0.25))
    assert np.array_equal(out.mask == 0, strips == 0)
    for k, conn in ((CROP, 8), (CROP, 4), (LANE, 4), (LANE, 8)):
        assert pieces(out.mask, k, conn) == pieces(strips, k, 8 if k == CROP else 4)


def test_a_frame_whose_classes_do_not_separate_keeps_the_strips(wide):
    _, _, strips, T, T_base = wide
    rng = np.random.default_rng(0)
    grey = np.clip(rng.normal(128, 20, (360, 480, 3)), 0, 255).astype(np.uint8)
    out = run(grey, strips, T, T_base)
    assert out.fallback
    assert out.separation < 0.15
    assert out.moved == 0.0
    assert np.array_equal(out.mask, strips)


def test_uncertain_pixels_marked_ignore_only_inside_the_band(wide):
    image, _, strips, T, T_base = wide
    keep = run(image, strips, T, T_base)
    marked = run(image, strips, T, T_base, Boundary("image", uncertain="ignore"))
    unsure = marked.mask == IGNORE
    assert not np.any(keep.mask == IGNORE)
    assert 0 < unsure.sum() < 0.5 * np.sum(strips != 0)
    assert np.all(strips[unsure] != 0)
    same = ~unsure
    assert np.array_equal(marked.mask[same], keep.mask[same])


def test_changes_stay_within_the_band_on_the_ground(wide):
    image, _, strips, T, T_base = wide
    band = 0.10
    out = run(image, strips, T, T_base, Boundary("image", band_m=band))
    moved = np.flatnonzero((out.mask != strips).ravel())
    assert moved.size > 100
    rays = RayGrid.of(rf.camera(480)).rays[moved].astype(np.float64)
    y = level_points(rays, T)[:, 1]
    edges = np.array([k * MAP.lane_spacing + s * MAP.crop_width / 2 for k in (-1, 0, 1)
                      for s in (-1, 1)])  # fmt: skip
    distance = np.min(np.abs(y[:, None] - edges[None, :]), axis=1)
    # Across the heading (2 deg off the rows) the band reaches band / cos(2 deg); the grid
    # block (4 px) adds its ground size at most.
    assert np.quantile(distance, 0.99) < band / math.cos(rf.HEADING) + 0.03
    assert distance.max() < band + 0.08


def test_band_narrows_with_distance_in_the_image():
    grid = work_grid(rf.camera(480))
    fb = frame_band(grid, T_CAM, T_BASE, MAP, 0.15)
    width = fb.band.sum(axis=1).astype(float)  # band nodes per image row
    rows = fb.band.any(axis=1)
    width, ahead = width[rows], np.nanmedian(np.where(fb.band, fb.ahead, np.nan)[rows], axis=1)
    near = width[(ahead > 1.2) & (ahead < 1.8)].mean()
    far = width[(ahead > 3.7) & (ahead < 4.3)].mean()
    assert near > 1.8 * far > 0


def test_far_field_marks_only_background_in_the_corridor_beyond_the_extent():
    cam = rf.camera(480)
    T = planar_pose(0.0, rf.LATERAL, rf.HEADING) @ rf.MOUNT
    strips = label_image(cam, T, MAP)
    far = mark_far_field(strips, Projector(cam, T), T, corridor(MAP))
    marked = far == IGNORE
    assert marked.any()
    assert np.array_equal(far[~marked], strips[~marked])
    assert np.all(strips[marked] == 0)
    rays = RayGrid.of(cam).rays[np.flatnonzero(marked.ravel())].astype(np.float64)
    xy = level_points(rays, T)
    assert np.all(xy[:, 0] > MAP.extent)
    half = MAP.rows_each_side * MAP.lane_spacing + MAP.crop_width / 2
    assert np.all(np.abs(xy[:, 1]) <= half + 1e-6)
    longer = StraightRows(MAP.lane_spacing, MAP.crop_width, MAP.rows_each_side, 5000.0)
    assert np.all(label_image(cam, T, longer)[marked] != 0)


def test_boundary_options_are_checked():
    with pytest.raises(Exception, match="--boundary 'edges'"):
        Boundary("edges")
    with pytest.raises(Exception, match="--boundary-band"):
        Boundary("image", band_m=0.0)
    with pytest.raises(Exception, match="--boundary-uncertain"):
        Boundary("image", uncertain="drop")
    assert Boundary("image", 0.3).fitted(0.6, 0.65) == pytest.approx(0.24)


def test_a_frame_with_too_little_evidence_borrows_the_drives_model(wide):
    image, _, _, T, T_base = wide
    grid = work_grid(rf.camera(480))
    band = whole_cores(frame_band(grid, T, T_base, MAP, 0.15))
    drive = lab_counts(grid.coarse(image), *interiors(band))  # another frame of the drive
    small = rf.camera(36)
    truth = label_image(small, T, WavyRows(WIDE))
    frame, few = paint(truth, seed=5), label_image(small, T, MAP)
    grid = work_grid(small)
    fb = frame_band(grid, T, T_base, MAP, 0.15)
    assert min(c.sum() for c in interiors(whole_cores(fb))) < 50
    alone = redraw(few, grid.coarse(frame), fb, Boundary("image"), MAP.crop_width)
    assert alone.fallback
    assert not alone.drive_model
    assert np.array_equal(alone.mask, few)
    helped = redraw(few, grid.coarse(frame), fb, Boundary("image"), MAP.crop_width,
                    drive=drive)  # fmt: skip
    assert helped.drive_model
    assert not helped.fallback
    assert iou(helped.mask, truth, CROP) > iou(few, truth, CROP) + 0.03
