"""The canopy model the mount search labels with: its balance codes and crop rays."""

import math
from dataclasses import replace

import numpy as np

from autolabel.field.ground import CROP
from autolabel.field.terrain import Terrain
from autolabel.refine.balance import MAX_ROW
from autolabel.refine.calibrate import CalibrationFrame
from autolabel.refine.canopy_joint import TOLERANCE, _settled, canopy_model
from autolabel.refine.canopy_model import RowRays
from autolabel.refine.canopy_rows import row_terrain
from autolabel.transform import Rigid, camera_mount

SPACING, ROWS, EXTENT, WIDTH = 1.25, 1, 5.0, 0.6


class _Map:
    """The two things of a field map the model reads."""

    lane_spacing = SPACING
    rows_each_side = ROWS


def optical_rays(n=4000, seed=3):
    rng = np.random.default_rng(seed)
    d = np.c_[rng.uniform(-1.2, 1.2, n), rng.uniform(-0.2, 0.9, n), np.ones(n)]
    return (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)


def test_codes_are_the_ground_points_row_period_and_half():
    # A base 0.1 m left of its row, turned 2 deg, the camera rolled and pitched.
    T_row_base = Rigid.from_xyz_rpy([0.0, 0.1, 0.0], [0.0, 0.0, math.radians(2.0)])
    frame = CalibrationFrame(np.zeros((2, 2, 3), np.uint8), Rigid(), Rigid(), None)  # type: ignore[arg-type]
    bend = 0.01
    model = canopy_model(_Map(), [frame], [(T_row_base, (3, 1, 2), bend)], 0.3, WIDTH, EXTENT)
    mount = camera_mount([0.3, 0.05, 1.0], [math.radians(1.0), math.radians(22.5), 0.0])
    rays = optical_rays()
    codes, crop = model(0, [mount], rays)
    T = T_row_base @ mount
    d = rays.astype(np.float64) @ T.rotation.T
    o = T.translation
    t = -o[2] / d[:, 2]
    x, y = o[0] + t * d[:, 0], o[1] + t * d[:, 1]
    yb = y - 0.5 * bend * x * x
    k = np.floor(yb / SPACING + 0.5)
    ok = (d[:, 2] < 0) & (x >= 0) & (x <= EXTENT) & (np.abs(k) <= ROWS)
    want = np.where(ok, 1 + 2 * (k + MAX_ROW) + (yb > k * SPACING), 0)
    assert (codes[0] == want).mean() > 0.999  # rounding at a period's edge in float32
    assert len(np.unique(want[ok])) == 6  # three rows, two halves each
    rr = RowRays(o, d.astype(np.float32), SPACING, ROWS, EXTENT, bend)
    np.testing.assert_array_equal(
        crop[0], rr.labels(np.array([0.3]), np.array([WIDTH]))[0][0] == CROP
    )


def test_a_wider_side_row_moves_its_near_foot_only_on_that_side():
    T_row_base = Rigid()
    frame = CalibrationFrame(np.zeros((2, 2, 3), np.uint8), Rigid(), Rigid(), None)  # type: ignore[arg-type]
    mount = camera_mount([0.3, 0.0, 1.0], [0.0, math.radians(22.5), 0.0])
    rays = optical_rays()
    ids = (7, 8, 9)  # right, under, left
    same = canopy_model(_Map(), [frame], [(T_row_base, ids, 0.0)], 0.3, WIDTH, EXTENT)
    wide = canopy_model(
        _Map(), [frame], [(T_row_base, ids, 0.0)], 0.3, WIDTH, EXTENT, {9: WIDTH + 0.1}
    )
    (c0, a), (_, b) = same(0, [mount], rays), wide(0, [mount], rays)
    left = c0[0] >= 1 + 2 * (1 + MAX_ROW)
    assert (a[0] != b[0]).any()
    assert not (a[0] != b[0])[~left & (c0[0] > 0)].any()  # only row 9's period changed
    assert b[0].sum() > a[0].sum()


def test_the_loop_stops_when_a_round_moves_the_mount_less_than_the_tolerance():
    a = (0.0, 0.0, 0.0, -0.02, 0.0)
    assert _settled(a, (0.0, 0.0, 0.0, -0.02 + 0.9 * TOLERANCE[3], 0.0))
    assert not _settled(a, (0.0, 1.1 * TOLERANCE[1], 0.0, -0.02, 0.0))


def test_on_a_terrain_the_codes_are_its_ground_points_and_the_rows_stand_on_it():
    """A frame's terrain, given in the labeller's ground frame, is met in its row frame."""
    T_row_base = Rigid.from_xyz_rpy([0.0, 0.1, 0.0], [0.0, 0.0, math.radians(2.0)])
    T_ground_level = Rigid.from_xyz_rpy([12.0, -3.0, 0.0], [0.0, 0.0, math.radians(40.0)])
    # Rising 3 % along a heading 3 deg off the base's, curving over, 4 % across (rising left).
    heading = math.radians(43.0)
    # Its origin 0.4 m behind and 0.1 m right of the base, 1 cm below it.
    origin = (
        12.0 - 0.4 * math.cos(heading) + 0.1 * math.sin(heading),
        -3.0 - 0.4 * math.sin(heading) - 0.1 * math.cos(heading),
    )
    terrain = Terrain(origin, heading, (-0.01, 0.03, -0.005), (0.04,), (-5.0, 15.0))
    image = np.zeros((2, 2, 3), np.uint8)
    frame = CalibrationFrame(image, Rigid(), T_ground_level, None, None, terrain)  # type: ignore[arg-type]
    rows = [(T_row_base, (3, 1, 2), 0.01)]
    model = canopy_model(_Map(), [frame], rows, 0.3, WIDTH, EXTENT)
    mount = camera_mount([0.3, 0.05, 1.0], [math.radians(1.0), math.radians(22.5), 0.0])
    rays = optical_rays()
    codes, crop = model(0, [mount], rays)
    # Independently: the rays meet the terrain in the ground frame, the hits go to the row frame.
    T = T_ground_level @ mount
    d = rays.astype(np.float64) @ T.rotation.T
    t = terrain.intersect(T.translation, d[:, 0], d[:, 1], d[:, 2])
    hit = (T_row_base @ T_ground_level.inverse()).apply(T.translation + t[:, None] * d)
    x, yb = hit[:, 0], hit[:, 1] - 0.5 * 0.01 * hit[:, 0] ** 2
    k = np.floor(yb / SPACING + 0.5)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(t) & (x >= 0) & (x <= EXTENT) & (np.abs(k) <= ROWS)
    want = np.where(ok, 1 + 2 * (np.nan_to_num(k) + MAX_ROW) + (yb > k * SPACING), 0)
    assert (codes[0] == want).mean() > 0.999
    flat = canopy_model(_Map(), [replace(frame, terrain=None)], rows, 0.3, WIDTH, EXTENT)
    flat_codes, flat_crop = flat(0, [mount], rays)
    assert (flat_codes[0] != want).mean() > 0.005  # the terrain moved them
    # The crop: the rows standing on that terrain (the ground frame's terrain, re-placed).
    on = row_terrain(terrain, T_ground_level, T_row_base)
    assert on is not None
    np.testing.assert_allclose(on.height_at(hit[:, 0], hit[:, 1])[ok], hit[ok, 2], atol=1e-6)
    T_row = T_row_base @ mount
    rr = RowRays(
        T_row.translation,
        rays @ T_row.rotation.T.astype(np.float32),
        SPACING,
        ROWS,
        EXTENT,
        0.01,
        on,
    )
    np.testing.assert_array_equal(
        crop[0], rr.labels(np.array([0.3]), np.array([WIDTH]))[0][0] == CROP
    )
    assert (crop[0] != flat_crop[0]).mean() > 0.005
