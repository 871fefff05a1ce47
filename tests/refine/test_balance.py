import math

import numpy as np
import pytest

from autolabel.field.ground import CROP, LANE
from autolabel.field.maplabel import RasterLabeller
from autolabel.refine.agreement import agreement, core_labeller
from autolabel.refine.balance import (
    MAX_ROW,
    RANGES,
    balance_frame,
    balance_sums,
    gauss_newton_step,
    ground_areas,
    half_rows,
    row_numbers,
)
from autolabel.refine.quadratic import design
from autolabel.transform import Rigid

SPACING, WIDTH, RES = 1.25, 0.6, 0.01


def rows_raster() -> RasterLabeller:
    """Crop bands 0.6 m wide at y = 0 and +-1.25 m, lanes between, x in [0, 6] m (1 cm cells)."""
    y0, x0 = -2.0, 0.0
    ys = y0 + (np.arange(400) + 0.5) * RES
    d = np.abs(ys - np.rint(ys / SPACING) * SPACING)
    column = np.where(d <= WIDTH / 2, CROP, LANE).astype(np.uint8)
    column[np.abs(ys) > SPACING + WIDTH / 2] = 0
    return RasterLabeller(np.repeat(column[:, None], 600, axis=1), x0, y0, RES, 0.0)


def test_row_numbers_follow_the_rows_as_the_base_weaves():
    on_row = row_numbers(np.array([0.0, 1.25, -1.25, 2.5]), SPACING)
    assert on_row.tolist() == [0, 1, -1, 2]
    in_lane = row_numbers(np.array([0.625, -0.625, 1.875]), SPACING)
    assert in_lane.tolist() == [1, -1, 2]
    assert row_numbers(np.array([0.2, -0.2, 1.05]), SPACING).tolist() == [0, 0, 1]
    assert row_numbers(np.array([1e3]), SPACING).tolist() == [MAX_ROW]


def test_half_rows_splits_each_band_at_its_centreline():
    halves = half_rows(rows_raster(), SPACING).grid[:, 0].astype(int)
    ys = -2.0 + (np.arange(400) + 0.5) * RES
    for row in (-1, 0, 1):
        left, right = 1 + 2 * (row + MAX_ROW) + 1, 1 + 2 * (row + MAX_ROW)
        assert np.all(ys[halves == left] > row * SPACING)
        assert np.all(ys[halves == right] < row * SPACING)
        assert (halves == left).sum() == (halves == right).sum() == 30
    assert np.all(halves[np.abs(ys - np.rint(ys / SPACING) * SPACING) > WIDTH / 2] == 0)


def _ground_rays(height: float) -> tuple[np.ndarray, tuple[int, int], Rigid]:
    """Rays of a camera `height` m up to ground points 2 mm apart across the rows (25 cm along),
    symmetric about every row's centreline."""
    xs, ys = np.arange(0.3, 5.0, 0.25), (np.arange(-950, 950) + 0.5) * 0.002
    gx, gy = np.meshgrid(xs, ys)
    d = np.stack([gx.ravel(), gy.ravel(), -height * np.ones(gx.size)], axis=1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d, gx.shape, Rigid.from_xyz_rpy([0.0, 0.0, height], [0.0, 0.0, 0.0])


def _codes(labeller: RasterLabeller, rays: np.ndarray, height: float) -> np.ndarray:
    xy = -height / rays[:, 2:3] * rays[:, :2]
    return labeller.label(xy)


def test_the_true_mount_balances_the_rows_where_the_agreement_prefers_a_lower_one():
    # Evidence 1 on the crop bands, 0 elsewhere, seen from 1 m: flat inside the cores.
    rows = rows_raster()
    rays, shape, camera = _ground_rays(1.0)
    frame = balance_frame(
        rows, SPACING, rays, np.arange(rays.shape[0]), shape, camera, Rigid.identity()
    )
    evidence = (_codes(rows, frame.rays.astype(np.float64), 1.0) == CROP).astype(np.float32)
    nb = len(RANGES) - 1

    def balances(height: float) -> np.ndarray:
        codes = _codes(frame.halves, frame.rays.astype(np.float64), height)
        signed, total = balance_sums(codes[None], evidence, frame)
        row = lambda r: slice((r + MAX_ROW) * nb, (r + MAX_ROW + 1) * nb)  # noqa: E731
        s = np.array([signed[0, row(r)].sum() for r in (-1, 0, 1)])
        t = np.array([total[0, row(r)].sum() for r in (-1, 0, 1)])
        return s / t

    assert np.abs(balances(1.0)).max() < 0.01
    # From a mount taken 2 cm higher the map's outer rows land 2.5 cm inward of the plants:
    # their outer halves (left of the left row, right of the right one) hold more of the
    # crop, by (0.294 - 0.2755) / 0.5695 = 0.032 of it.
    higher = balances(1.02)
    assert higher[2] == pytest.approx(0.032, abs=0.006)
    assert higher[0] == pytest.approx(-0.032, abs=0.006)
    assert abs(higher[1]) < 0.005
    # The agreement over a fixed set of these pixels (the cores 0.15 m clear of the edges)
    # scores the lower mount better though the evidence is exactly right at 1 m.
    cores = core_labeller(rows, 0.15)
    kept = frame.rays.astype(np.float64)
    score = lambda h: agreement(_codes(cores, kept, h)[None], evidence)[0]  # noqa: E731
    assert score(0.98) > score(1.0)


def test_gauss_newton_step_finds_the_zero_of_linear_balances():
    unit = design(2)
    b0, jac = np.array([0.1, -0.2, 0.05]), np.array([[1.0, 0.5], [0.0, 2.0], [1.0, -1.0]])
    true_step = np.linalg.lstsq(jac, -b0, rcond=None)[0]
    total = np.ones((len(unit), 3))
    signed = (b0 + unit @ jac.T) * total
    step = gauss_newton_step(unit, signed, total)
    np.testing.assert_allclose(step, np.clip(true_step, -2, 2))
    assert np.abs(gauss_newton_step(unit, 0 * signed, total)).max() == pytest.approx(0.0)


def test_gauss_newton_step_zeroes_the_balances_less_a_target():
    # A canopy's own balances as the target: the step is the zero of (image - target).
    unit = design(2)
    b0, jac = np.array([0.1, -0.2, 0.05]), np.array([[1.0, 0.5], [0.0, 2.0], [1.0, -1.0]])
    t0, tjac = np.array([0.04, -0.1, 0.0]), np.array([[0.2, 0.0], [0.0, 0.5], [0.1, 0.1]])
    total = np.full((len(unit), 3), 2.0)
    signed = (b0 + unit @ jac.T) * total
    target = t0 + unit @ tjac.T
    want = np.linalg.lstsq(jac - tjac, -(b0 - t0), rcond=None)[0]
    np.testing.assert_allclose(gauss_newton_step(unit, signed, total, target), np.clip(want, -2, 2))
    # The image's balances equal to the target: no step.
    step = gauss_newton_step(unit, target * total, total, target)
    assert np.abs(step).max() == pytest.approx(0.0, abs=1e-12)


def test_row_numbers_switch_a_quarter_spacing_out():
    # 0.3125 m (a quarter of 1.25) from the base the next row's number begins.
    got = row_numbers(np.array([0.31, 0.32, -0.32, 1.55, 1.57, -1.57, 2.8]), SPACING)
    assert got.tolist() == [0, 1, -1, 1, 2, -2, 2]


def test_half_rows_leave_a_band_s_middle_cell_out():
    """A band of an odd number of cells: its middle cell is on neither half."""
    ys = -0.505 + (np.arange(101) + 0.5) * RES  # a cell centred on y = 0
    column = np.where(np.abs(ys) < 0.305, CROP, LANE).astype(np.uint8)  # 61 cells of crop
    assert (column == CROP).sum() == 61
    raster = RasterLabeller(np.repeat(column[:, None], 5, axis=1), 0.0, -0.505, RES, 0.0)
    halves = half_rows(raster, SPACING).grid[:, 0].astype(int)
    left, right = 1 + 2 * MAX_ROW + 1, 1 + 2 * MAX_ROW
    assert (halves == left).sum() == (halves == right).sum() == 30
    crop = np.flatnonzero(column == CROP)
    assert halves[crop[30]] == 0  # the middle one
    assert np.all(ys[halves == left] > 0)
    assert np.all(ys[halves == right] < 0)


def test_ground_areas_are_the_blocks_parallelograms():
    """Hits on an affine (sheared) grid: every inner block's area is |det| of its two steps."""
    ch, cw = 5, 6
    a, b = np.array([0.3, 0.1]), np.array([-0.05, 0.2])  # the steps of u and of v
    iy, ix = np.divmod(np.arange(ch * cw), cw)
    points = np.outer(ix, a) + np.outer(iy, b) + np.array([1.0, -2.0])
    index = np.arange(ch * cw)
    area = ground_areas(points, (ch, cw), index).reshape(ch, cw)
    det = abs(a[0] * b[1] - a[1] * b[0])
    np.testing.assert_allclose(area[1:-1, 1:-1], det, rtol=1e-12)
    assert np.all(area[[0, -1], :] == 0)
    assert np.all(area[:, [0, -1]] == 0)
    # A block whose neighbour has no ground hit has none either.
    points[index == 2 * cw + 3] = np.nan
    area = ground_areas(points, (ch, cw), index).reshape(ch, cw)
    assert area[1, 3] == area[3, 3] == area[2, 2] == area[2, 4] == 0.0
    assert area[1, 1] == pytest.approx(det)


def test_balance_frame_keeps_blocks_with_area_in_the_raster_and_bands_by_range():
    rows = rows_raster()
    xs, ys = np.arange(0.3, 6.0, 0.25), (np.arange(-950, 950) + 0.5) * 0.002
    gx, gy = np.meshgrid(xs, ys)
    rays = np.stack([gx.ravel(), gy.ravel(), -np.ones(gx.size)], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    camera = Rigid.from_xyz_rpy([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    frame = balance_frame(
        rows, SPACING, rays, np.arange(rays.shape[0]), gx.shape, camera, Rigid.identity()
    )
    assert np.all(frame.weights > 0)
    assert len(frame.weights) < rays.shape[0]  # the border blocks (no neighbour) are left out
    xs = (-1.0 / frame.rays[:, 2] * frame.rays[:, 0]).astype(np.float64)
    want = np.digitize(xs, RANGES) - 1
    want[want >= len(RANGES) - 1] = -1
    assert frame.bands.tolist() == want.tolist()
    assert set(frame.bands.tolist()) == {-1, 0, 1, 2, 3}  # the rays reach 5.8 m
    assert np.all(frame.bands[xs >= RANGES[-1]] == -1)


def test_balance_sums_equal_a_loop_over_the_blocks():
    rng = np.random.default_rng(4)
    n, m = 300, 3
    nb = len(RANGES) - 1
    codes = rng.integers(0, 2 * (2 * MAX_ROW + 1) + 1, (m, n)).astype(np.uint8)
    evidence = rng.uniform(0.0, 1.0, n).astype(np.float32)
    weights = rng.uniform(0.001, 0.01, n).astype(np.float32)
    bands = rng.integers(-1, nb, n)
    frame = type("F", (), {"weights": weights, "bands": bands})()
    signed, total = balance_sums(codes, evidence, frame)
    want_s, want_t = np.zeros_like(signed), np.zeros_like(total)
    for k in range(m):
        for i in range(n):
            c = int(codes[k, i])
            if c == 0 or bands[i] < 0:
                continue
            row, left = divmod(c - 1, 2)  # code 1 + 2 (row + MAX_ROW) + (1 on the left half)
            g = row * nb + bands[i]
            mass = float(weights[i]) * float(evidence[i])
            want_t[k, g] += mass
            want_s[k, g] += mass if left else -mass
    np.testing.assert_allclose(total, want_t, rtol=1e-5, atol=1e-12)  # float32 masses
    np.testing.assert_allclose(signed, want_s, rtol=1e-5, atol=1e-9)


def test_gauss_newton_step_weighs_groups_by_mass_and_clips():
    """Three groups, two parameters, no exact zero: the mass-weighted least squares, and a step
    beyond two half-widths clipped to them."""
    unit = design(2)
    b0, jac = np.array([0.1, -0.2, 0.3]), np.array([[1.0, 0.5], [0.0, 2.0], [1.0, -1.0]])
    mass = np.array([1.0, 4.0, 0.25])
    total = np.tile(mass, (len(unit), 1))
    signed = (b0 + unit @ jac.T) * total
    w = np.sqrt(mass / mass.sum())
    want = np.linalg.lstsq(jac * w[:, None], -b0 * w, rcond=None)[0]
    assert np.abs(want).max() < 2  # inside the clip
    unweighted = np.linalg.lstsq(jac, -b0, rcond=None)[0]
    assert np.abs(want - unweighted).max() > 0.01  # the weights matter here
    np.testing.assert_allclose(gauss_newton_step(unit, signed, total), want, rtol=1e-9)
    far = (30 * b0 + unit @ jac.T) * total
    step = gauss_newton_step(unit, far, total)
    assert np.abs(step).max() == pytest.approx(2.0)
    np.testing.assert_allclose(step, np.clip(30 * want, -2, 2), rtol=1e-9)


def test_half_rows_of_a_map_raster_place_the_midlines_by_its_fine_drawing():
    """Slanted strips on 1 cm cells: halves split (and leave out) within 4 mm of the centreline."""
    import shapely

    from autolabel.field.polylabel import LookAhead

    yaw = math.radians(3.0)  # the rows turned against the raster: their midline staircases
    c, s = math.cos(yaw), math.sin(yaw)
    polys = []
    for k in (-1, 0, 1):
        strip = shapely.box(-1.0, k * SPACING - WIDTH / 2, 7.0, k * SPACING + WIDTH / 2)
        polys.append((CROP, shapely.affinity.rotate(strip, yaw, origin=(0, 0), use_radians=True)))
    raster = RasterLabeller.clipped(polys, LookAhead((0.0, 0.0), 0.0, 5.0), RES)
    halves = half_rows(raster, SPACING)
    rng = np.random.default_rng(1)
    x = rng.uniform(0.5, 4.5, 200_000)
    row = rng.integers(-1, 2, x.size)
    off = rng.uniform(-0.01, 0.01, x.size)  # across the row, from its centreline
    pts = np.stack([c * x - s * (row * SPACING + off), s * x + c * (row * SPACING + off)], 1)
    codes = halves.label(pts).astype(int)
    coded = codes > 0
    left = (codes - 1) % 2 == 1
    wrong = coded & (left != (off > 0))
    assert np.abs(off[wrong]).max() < 0.002  # 1 cm cells alone: up to 5 mm
    assert np.all((codes[coded] - 1) // 2 - MAX_ROW == row[coded])
    # The cells on a midline are on neither half: 5 mm cells, the midline placed to 1.25 mm,
    # leave out 3.75 mm at most either side (the raster's 1 cm cells alone: 1 cm).
    assert np.abs(off[~coded]).max() < 0.004
