"""The curved-map labellers are exactly shapely's, on and near every edge."""

import numpy as np
import pytest
import shapely
from field_synth import FRAME, arc_xy, centreline, straight_xy
from hypothesis import given, settings
from hypothesis import strategies as st

from autolabel.field.crossing import SegmentIndex, polygon_segments
from autolabel.field.fieldmap import FieldMap
from autolabel.field.maplabel import LookAhead, PolygonLabeller, RasterLabeller

RADIUS, CENTRE = 15.0, np.array([5.0, 40.0])
ARC = FieldMap.build(
    [centreline(1, arc_xy(RADIUS, 1.6, tuple(CENTRE)))], FRAME, lane_spacing=1.25, crop_width=0.6
)
GRID = FieldMap.build(
    [centreline(k + 3, straight_xy(k, 1.25, 20.0, 0.3)) for k in range(-2, 3)],
    FRAME,
    lane_spacing=1.25,
    crop_width=0.6,
    rows_each_side=1,
)


def edge_points(polygons, rng, n_random=20_000):
    """Uniform points, plus vertices and points 3-6 mm around them, points on segments and
    points 1e-12..1e-6 m off them."""
    segs = [polygon_segments(g)[:4] for g in polygons]
    x1, y1, x2, y2 = (np.concatenate([s[i] for s in segs]) for i in range(4))
    t = rng.random(len(x1))
    on = np.column_stack([x1 + t * (x2 - x1), y1 + t * (y2 - y1)])
    normal = np.column_stack([y1 - y2, x2 - x1])
    normal /= np.maximum(np.hypot(normal[:, 0], normal[:, 1]), 1e-300)[:, None]
    off = [on + d * normal for d in (1e-12, -1e-12, 1e-9, -1e-9, 1e-6, -1e-6, 4e-3, -4e-3)]
    angle = rng.uniform(0.0, 2.0 * np.pi, (2, len(x1)))
    around = [
        np.column_stack([x1 + r * np.cos(a), y1 + r * np.sin(a)])
        for r, a in zip((3e-3, 6e-3), angle, strict=True)
    ]
    lo = np.min([g.bounds[:2] for g in polygons], 0)
    hi = np.max([g.bounds[2:] for g in polygons], 0)
    uniform = rng.uniform(lo - 0.5, hi + 0.5, (n_random, 2))
    return np.concatenate([np.column_stack([x1, y1]), *around, on, *off, uniform])


def shapely_labels(parts, xy):
    out = np.zeros(len(xy), np.uint8)
    for label, geom in parts:
        out[shapely.contains_xy(geom, xy[:, 0], xy[:, 1])] = label
    return out


@pytest.mark.parametrize(
    ("fmap", "along", "turn"),
    [(ARC, 0.8, 0.0), (ARC, 0.3, 0.4), (ARC, 1.2, -2.8), (GRID, 0.0, 0.05), (GRID, 0.0, 1.2)],
)
@pytest.mark.parametrize("resolution", [0.01, 0.03])
def test_raster_labeller_is_shapely_on_and_near_edges(fmap, along, turn, resolution):
    if fmap is ARC:
        phi = -np.pi / 2 + along
        base = CENTRE + RADIUS * np.array([np.cos(phi), np.sin(phi)])
        yaw = phi + np.pi / 2 + turn
    else:
        base, yaw = np.array([3.0, -2.0]) + 8.0 * np.array([np.cos(0.3), np.sin(0.3)]), 0.3 + turn
    base = np.round(base * 64) / 64  # world - base is then exact: vertices stay vertices
    raster = fmap.ground(*base, yaw, geometry="map", extent=5.0, resolution=resolution).labeller
    exact = fmap.ground(*base, yaw, geometry="map", extent=5.0, resolution=None).labeller
    assert isinstance(raster, RasterLabeller)
    assert isinstance(exact, PolygonLabeller)
    parts = exact.parts
    world = edge_points([g for _, g in parts], np.random.default_rng(3))
    ground = world - base
    assert np.mean((ground + base == world).all(1)) > 0.9  # most points on vertices stay there
    world = ground + base  # the points the labellers see
    want = shapely_labels(parts, world)
    np.testing.assert_array_equal(raster.label(ground), want)
    np.testing.assert_array_equal(exact.label(ground), want)
    assert {0, 1, 2} <= set(np.unique(want).tolist())
    edges = shapely.union_all([g.boundary for _, g in parts])
    assert shapely.intersects_xy(edges, world[:, 0], world[:, 1]).sum() > 100  # on an edge
    # The projector's float32 offsets path: the same float64 points, the same labels.
    origin = (0.37, -0.21)
    dx = (ground[:, 0] - origin[0]).astype(np.float32)
    dy = (ground[:, 1] - origin[1]).astype(np.float32)
    points = np.column_stack([dx.astype(np.float64) + origin[0], dy.astype(np.float64) + origin[1]])
    got = raster.label_offsets(origin, dx.copy(), dy.copy())
    np.testing.assert_array_equal(got, shapely_labels(parts, points + base))


def test_raster_labeller_with_many_polygons_and_holes():
    # More than 8 polygons (no per-polygon bit grids) and a polygon with a hole.
    squares = [shapely.box(i * 0.5, 0.0, i * 0.5 + 0.3, 1.0 + 0.1 * i) for i in range(10)]
    ring = shapely.box(-1.0, -2.0, 6.0, -0.5).difference(shapely.box(0.0, -1.5, 2.0, -1.0))
    parts = [(2, ring), *[(1 + i % 2, sq) for i, sq in enumerate(squares)]]
    origin = (100.0, 50.0)
    moved = [(label, shapely.transform(g, lambda xy: xy + origin)) for label, g in parts]
    ahead = LookAhead(origin, 0.2, 6.0)
    raster = RasterLabeller.clipped(moved, ahead, resolution=0.02)
    exact = PolygonLabeller.clipped(moved, ahead)
    world = edge_points([g for _, g in exact.parts], np.random.default_rng(5))
    got = raster.label(world - origin)
    np.testing.assert_array_equal(got, shapely_labels(exact.parts, world))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_segment_index_is_shapely_contains(seed):
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-1e3, 1e3, 2)
    angles = np.sort(rng.uniform(0, 2 * np.pi, 12))
    radii = rng.uniform(0.5, 2.0, 12)
    rim = np.column_stack([np.cos(angles), np.sin(angles)]) * radii[:, None]
    star = shapely.Polygon(centre + rim)
    star = shapely.make_valid(star)
    boxy = shapely.box(*(centre - 1.0), *(centre + 0.2))  # horizontal and vertical edges
    hole = shapely.box(*(centre - 0.5), *(centre - 0.2))
    polys = [star, boxy.difference(hole), shapely.union(star, boxy)]
    index = SegmentIndex.of([polygon_segments(g) for g in polys], 0.01)
    xy = edge_points(polys, rng, 2000)
    point = np.repeat(np.arange(len(xy)), len(polys))
    polygon = np.tile(np.arange(len(polys)), len(xy))
    inside, unsure = index.contains(xy[:, 0], xy[:, 1], point, polygon)
    want = np.stack([shapely.contains_xy(g, xy[:, 0], xy[:, 1]) for g in polys], 1).reshape(-1)
    # Exact everywhere: the points float64 cannot settle (on an edge's line, within 1e-12 m
    # of it) are settled in exact arithmetic; without a slack none is left unsure.
    np.testing.assert_array_equal(inside, want)
    assert not unsure.any()


def test_the_exact_fallback_on_edges_vertices_and_within_rounding():
    # Points exactly on segments (by construction, on their line in exact arithmetic), on
    # vertices, and a few ulps off a segment's line: float64's orientation cannot certify
    # their sign; the exact fallback gives shapely's answer (on the boundary: not contained).
    rng = np.random.default_rng(11)
    poly = shapely.Polygon([(0.0, 0.0), (3.0, 1.0), (2.0, 4.0), (-1.0, 2.0)])
    hole = shapely.Polygon([(0.5, 1.0), (1.5, 1.5), (1.0, 2.5)])
    polys = [poly.difference(hole), shapely.box(-2.0, -1.0, 0.5, 0.5)]
    segs = [polygon_segments(g) for g in polys]
    index = SegmentIndex.of(segs, 0.01)
    x1, y1, x2, y2 = (np.concatenate([sg[i] for sg in segs]) for i in range(4))
    t = rng.random(3000)
    k = rng.integers(0, len(x1), 3000)
    on = np.column_stack([x1[k] + t * (x2[k] - x1[k]), y1[k] + t * (y2[k] - y1[k])])
    ulps = on + rng.integers(-4, 5, (3000, 2)) * np.spacing(np.abs(on))
    dyadic = np.column_stack([np.full(9, 0.5), np.linspace(0.0, 0.5, 9)])  # on the box side
    xy = np.concatenate([np.column_stack([x1, y1]), on, ulps, dyadic])
    point = np.repeat(np.arange(len(xy)), len(polys))
    polygon = np.tile(np.arange(len(polys)), len(xy))
    x1s, y1s, x2s, y2s = (np.asarray(a)[k] for a in (x1, y1, x2, y2))
    left = (x1s - on[:, 0]) * (y2s - on[:, 1])
    right = (y1s - on[:, 1]) * (x2s - on[:, 0])
    assert (np.abs(left - right) <= 1e-15 * (np.abs(left) + np.abs(right) + 1)).mean() > 0.5
    inside, unsure = index.contains(xy[:, 0], xy[:, 1], point, polygon)
    want = np.stack([shapely.contains_xy(g, xy[:, 0], xy[:, 1]) for g in polys], 1).reshape(-1)
    np.testing.assert_array_equal(inside, want)
    assert not unsure.any()
    assert want.any()
    assert not want.all()
    # With a slack, the points within it of a segment's line stay open (and only those).
    inside, unsure = index.contains(xy[:, 0], xy[:, 1], point, polygon, 1e-9)
    assert unsure[len(x1) :][: len(on)].mean() > 0.9
    sure = ~unsure[point]
    np.testing.assert_array_equal(inside[sure], want[sure])
