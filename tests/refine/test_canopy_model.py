from dataclasses import replace

import numpy as np
import pytest

from autolabel.field.ground import BACKGROUND, CROP, LANE, StraightRows
from autolabel.field.terrain import Terrain
from autolabel.label.canopy import canopy_labels
from autolabel.refine.canopy_model import NO_ROW, RowRays

SPACING, ROWS, EXTENT = 1.25, 1, 5.0


def rays(n=6000, seed=1):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d[:, 0] = np.abs(d[:, 0]) * 2.0
    d[:, 2] = -np.abs(d[:, 2]) - 0.05
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def walk(p, z, g, height, width, shape, curvature):
    """The label and row of one ray through points p (z above the ground) to its ground point g."""
    lat = p[:, 1] - 0.5 * curvature * p[:, 0] ** 2
    k = np.rint(lat / SPACING)
    u = (lat - k * SPACING) / (0.5 * width)
    top = height * np.sqrt(np.clip(1 - u * u, 0, 1)) if shape == "mound" else height
    inside = (np.abs(u) <= 1) & (z <= top) & (np.abs(k) <= ROWS + 1)
    if height > 0 and inside.any():
        j = int(np.argmax(inside))
        if abs(k[j]) <= ROWS and 0 <= p[j, 0] <= EXTENT:
            return CROP, int(k[j])
        return BACKGROUND, NO_ROW
    lat_g = g[1] - 0.5 * curvature * g[0] ** 2
    kg = np.rint(lat_g / SPACING)
    ahead = 0 <= g[0] <= EXTENT
    if ahead and abs(lat_g - kg * SPACING) <= 0.5 * width and abs(kg) <= ROWS:
        return CROP, int(kg)
    if ahead and abs(lat_g) < ROWS * SPACING:
        return LANE, NO_ROW
    return 0, NO_ROW


def march(origin, d, height, width, shape, curvature=0.0, step=0.002):
    """Labels by walking each ray in 2 mm steps: the first point inside a row volume decides."""
    out = np.zeros(len(d), np.uint8)
    rows = np.full(len(d), NO_ROW, np.int8)
    for i, di in enumerate(d):
        t_g = -origin[2] / di[2]
        t = np.arange(max(0.0, (origin[2] - height - 0.01) / -di[2]), t_g, step)
        p = origin + t[:, None] * di
        out[i], rows[i] = walk(p, p[:, 2], origin + t_g * di, height, width, shape, curvature)
    return out, rows


def test_box_rows_label_as_the_labellers_canopy():
    """The fit's box canopy is `label.canopy`'s exactly, on straight rows."""
    d = rays(20000)
    origin = np.array([0.1, 0.03, 0.9])
    rr = RowRays(origin, d.astype(np.float32), SPACING, ROWS, EXTENT)
    for height, width in [(0.3, 0.6), (0.12, 0.5), (0.0, 0.7)]:
        labels, _ = rr.labels(np.array([height]), np.array([width]), "box")
        rows = StraightRows(SPACING, width, ROWS, EXTENT)
        f32 = [d[:, i].astype(np.float32) for i in range(3)]
        if height > 0:
            ref = canopy_labels(rows, origin, *f32, None, height)
        else:
            ref = rows.label(origin[:2] + (-origin[2] / d[:, 2])[:, None] * d[:, :2])
        assert (labels[0] == ref).all()
        assert (labels[0] == CROP).sum() > 1000


@pytest.mark.parametrize("shape", ["mound", "box"])
@pytest.mark.parametrize("curvature", [0.0, 1 / 30.0])
def test_row_volumes_match_a_ray_march(shape, curvature):
    d = rays(1500, seed=2)
    origin = np.array([0.2, -0.07, 1.0])
    rr = RowRays(origin, d.astype(np.float32), SPACING, ROWS, EXTENT, curvature)
    labels, rows = rr.labels(np.array([0.3]), np.array([0.6]), shape)
    ref, ref_rows = march(origin, d, 0.3, 0.6, shape, curvature)
    # The march steps 2 mm; the bend is taken at the ray's hit: a few rays graze an edge.
    assert (labels[0] == ref).mean() > 0.995
    assert (rows[0] == ref_rows).mean() > 0.995
    assert {-1, 0, 1} <= set(rows[0][labels[0] == CROP].tolist())


def test_per_row_parameters_move_only_that_row():
    d = rays(20000, seed=3)
    rr = RowRays(np.array([0.0, 0.0, 1.0]), d.astype(np.float32), SPACING, ROWS, EXTENT)
    same, _ = rr.labels(np.array([0.2]), np.array([0.6]), "mound")
    heights = np.full((1, 2 * ROWS + 3), 0.2)
    widths = np.full((1, 2 * ROWS + 3), 0.6)
    widths[0, ROWS + 2] = 0.8  # relative row +1 (left)
    wider, rows = rr.labels(heights, widths, "mound")
    changed = wider[0] != same[0]
    assert changed.any()
    assert set(rows[0][changed & (wider[0] == CROP)].tolist()) == {1}
    assert ((wider[0] == CROP) & (rows[0] == 1)).sum() > ((same[0] == CROP) & (rows[0] == 1)).sum()


def test_an_unknown_shape_is_refused():
    rr = RowRays(np.array([0.0, 0.0, 1.0]), rays(10).astype(np.float32), SPACING, ROWS, EXTENT)
    with pytest.raises(ValueError, match="canopy shape 'cone'"):
        rr.labels(np.array([0.2]), np.array([0.6]), "cone")


TERRAIN = Terrain((0.3, -0.2), 0.15, (0.0, 0.02, -0.004, 0.0004), (0.03, 0.003), (-4.0, 15.0))
"""A frame's ground in its row frame: rising 2 % then curving over, 3 % across (rising left)."""


def terrain_march(origin, d, height, width, shape, terrain, curvature=0.0, step=0.002):
    """Labels by walking each ray over a terrain in 2 mm steps (the heights from `height_at`)."""
    out = np.zeros(len(d), np.uint8)
    rows = np.full(len(d), NO_ROW, np.int8)
    t = np.arange(0.0, 14.0, step)
    for i, di in enumerate(d):
        p = origin + t[:, None] * di
        z = p[:, 2] - terrain.height_at(p[:, 0], p[:, 1])
        below = np.flatnonzero(z <= 0)
        if len(below):  # else no ground within 14 m: beyond the look-ahead, background
            j = below[0]
            out[i], rows[i] = walk(p[: j + 1], z[: j + 1], p[j], height, width, shape, curvature)
    return out, rows


@pytest.mark.parametrize("shape", ["mound", "box"])
@pytest.mark.parametrize("curvature", [0.0, 1 / 30.0])
def test_rows_on_a_terrain_match_a_ray_march(shape, curvature):
    d = rays(1500, seed=4)
    origin = np.array([0.2, -0.07, 1.0])
    rr = RowRays(origin, d.astype(np.float32), SPACING, ROWS, EXTENT, curvature, TERRAIN)
    labels, rows = rr.labels(np.array([0.3]), np.array([0.6]), shape)
    ref, ref_rows = terrain_march(origin, d, 0.3, 0.6, shape, TERRAIN, curvature)
    assert (labels[0] == ref).mean() > 0.995
    assert (rows[0] == ref_rows).mean() > 0.995
    assert {-1, 0, 1} <= set(rows[0][labels[0] == CROP].tolist())
    # The terrain matters: on the plane z = 0 the same rows label the march's rays otherwise.
    flat, _ = replace(rr, terrain=None).labels(np.array([0.3]), np.array([0.6]), shape)
    assert (flat[0] != ref).mean() > 0.02


def test_box_rows_on_a_terrain_label_as_the_labellers_canopy():
    """Over a terrain the fit's box is `label.canopy`'s (exact there) but for grazing rays."""
    d = rays(20000, seed=5)
    origin = np.array([0.1, 0.03, 0.9])
    rr = RowRays(origin, d.astype(np.float32), SPACING, ROWS, EXTENT, terrain=TERRAIN)
    f32 = [d[:, i].astype(np.float32) for i in range(3)]
    for height, width in [(0.3, 0.6), (0.12, 0.5)]:
        labels, _ = rr.labels(np.array([height]), np.array([width]), "box")
        ref = canopy_labels(
            StraightRows(SPACING, width, ROWS, EXTENT), origin, *f32, TERRAIN, height
        )
        assert (labels[0] == ref).mean() > 0.999
        assert (labels[0] == CROP).sum() > 1000


@pytest.mark.parametrize("shape", ["mound", "box"])
def test_a_level_plane_terrain_labels_as_the_plane(shape):
    """The terrain path on the plane z = 0 gives the plane's labels (rays' ground to 1e-6)."""
    d = rays(20000, seed=6)
    origin = np.array([0.1, 0.03, 0.9])
    plane = RowRays(origin, d.astype(np.float32), SPACING, ROWS, EXTENT)
    ground = replace(plane, terrain=Terrain.plane())
    hs, ws = np.array([0.0, 0.15, 0.3]), np.array([0.6, 0.55, 0.7])
    a, ra = plane.labels(hs, ws, shape)
    b, rb = ground.labels(hs, ws, shape)
    assert (a == b).mean() > 0.9999
    assert (ra == rb).mean() > 0.9999
