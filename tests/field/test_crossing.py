"""The one exact point-in-polygon test (`autolabel.field.crossing`) against shapely.

Boundary convention: a point on a polygon's boundary (on a segment or a vertex, of its shell
or a hole) is not inside. So the test is shapely's `contains` everywhere, and `covers` is it
plus the boundary. Every labeller that labels a point near an edge exactly (the raster's edge
cells, the map windows, the pose fit's edge map) decides through it, so each is checked here
on the same points.
"""

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from autolabel.evaluate.edgemap import EdgeMap
from autolabel.field.crossing import SegmentIndex, Segments, crossing, sides
from autolabel.field.geometry import crop_polygon
from autolabel.field.maplabel import LookAhead, PolygonLabeller, RasterLabeller

ORIGIN = np.array([1024.0, -512.0])
"""A far origin (exact in float64): the local frame's coordinates are large, as in a field."""


def integer_polygons(rng):
    """Polygons with vertices on a 1/8 m grid, slanted edges and a hole, moved to `ORIGIN`.

    Points a quarter of the way along their edges are exactly on them in float64.
    """
    quad = shapely.Polygon([(0, 0), (4, 1), (3, 5), (-1, 3)])
    hole = shapely.Polygon([(1, 1.5), (2, 2), (1.5, 3)])
    slanted = shapely.Polygon([(5, -2), (9, 0), (7, 4), (6, 1)])  # not convex
    boxy = shapely.box(-3, -3, 1, 0.5)  # horizontal and vertical edges
    polys = [quad.difference(hole), slanted, boxy]
    k = int(rng.integers(4, 12))
    return [shapely.transform(p, lambda xy, k=k: xy * (k / 8) + ORIGIN) for p in polys]


def curved_polygons(rng):
    """Crop strips along arcs (a turned, curved row, buffered as the field map does)."""
    out = []
    for _ in range(3):
        radius, start = rng.uniform(4.0, 20.0), rng.uniform(0.0, 2 * np.pi)
        phi = start + np.linspace(0.0, rng.uniform(0.3, 1.0), 25)
        line = ORIGIN + radius * np.column_stack([np.cos(phi), np.sin(phi)])
        out.append(crop_polygon(line, rng.uniform(0.2, 0.8)))
    return out


def probe_points(polys, rng, n=4000):
    """Vertices, points exactly on edges (quarter points of grid edges), points 1e-12..1e-3 m
    off the edges, and uniform points around the polygons."""
    segs = Segments.of_polygons(polys)
    x1, y1, x2, y2 = segs.x1, segs.y1, segs.x2, segs.y2
    quarter = [np.column_stack([x1 + f * (x2 - x1), y1 + f * (y2 - y1)]) for f in (0.25, 0.5)]
    t = rng.random(len(x1))
    along = np.column_stack([x1 + t * (x2 - x1), y1 + t * (y2 - y1)])
    normal = np.column_stack([y1 - y2, x2 - x1])
    normal /= np.hypot(normal[:, 0], normal[:, 1])[:, None]
    off = [along + d * normal for d in (1e-12, -1e-12, 1e-9, -1e-9, 1e-3, -1e-3)]
    lo = np.min([p.bounds[:2] for p in polys], 0) - 0.5
    hi = np.max([p.bounds[2:] for p in polys], 0) + 0.5
    uniform = rng.uniform(lo, hi, (n, 2))
    return np.concatenate([np.column_stack([x1, y1]), *quarter, along, *off, uniform])


def exact_test(polys, xy):
    """(N, K) the one test's answer for every point and polygon."""
    index = SegmentIndex.of(Segments.of_polygons(polys), 0.01)
    point = np.repeat(np.arange(len(xy)), len(polys))
    polygon = np.tile(np.arange(len(polys)), len(xy))
    inside, unsure = index.contains(xy[:, 0], xy[:, 1], point, polygon)
    assert not unsure.any()  # without a slack, exact arithmetic settles every point
    return inside.reshape(len(xy), len(polys))


@pytest.mark.parametrize("shapes", [integer_polygons, curved_polygons])
@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_exact_test_is_shapely_contains_and_its_boundary_is_outside(shapes, seed):
    rng = np.random.default_rng(seed)
    polys = shapes(rng)
    xy = probe_points(polys, rng)
    got = exact_test(polys, xy)
    points = shapely.points(xy)
    for k, poly in enumerate(polys):
        contains = shapely.contains(poly, points)
        covers = shapely.covers(poly, points)
        on_boundary = covers & ~contains
        np.testing.assert_array_equal(got[:, k], contains)
        # The convention: a boundary point is outside; covers is the test plus the boundary.
        assert not got[on_boundary, k].any()
        np.testing.assert_array_equal(got[:, k] | on_boundary, covers)
        assert on_boundary.sum() >= len(shapely.get_coordinates(poly.exterior)) - 1
        assert got[:, k].any()
        assert not got[:, k].all()


def test_every_exact_labeller_is_the_one_test():
    """The raster's edge cells, the map window's labels and the edge map, on the same points."""
    rng = np.random.default_rng(4)
    polys = [*curved_polygons(rng), *integer_polygons(rng)]
    parts = [(1 + k % 2, p) for k, p in enumerate(polys)]
    ahead = LookAhead(tuple(ORIGIN - (4.0, 0.0)), 0.3, 30.0)
    exact = PolygonLabeller.clipped(parts, ahead)
    clipped = [g for _, g in exact.parts]
    xy = probe_points(clipped, rng, 20_000)
    inside = exact_test(clipped, xy)
    want = np.zeros(len(xy), np.uint8)
    for k, (label, _) in enumerate(exact.parts):
        want[inside[:, k]] = label
    ground = xy - exact.origin
    assert (ground + exact.origin == xy).mean() > 0.9  # most probes stay where they were made
    want_ground = PolygonLabeller.prepared(exact.parts, exact.origin).label(ground)
    sure = (ground + exact.origin == xy).all(1)
    np.testing.assert_array_equal(want_ground[sure], want[sure])
    for thin in (False, True):
        raster = RasterLabeller.clipped(parts, ahead, resolution=0.02, thin=thin)
        np.testing.assert_array_equal(raster.label(ground), want_ground)
    edges = EdgeMap.of(exact, ahead.yaw)
    np.testing.assert_array_equal(edges.label(ground), want_ground)
    assert {0, 1, 2} <= set(np.unique(want_ground).tolist())


def test_sides_and_crossing_are_the_orientation_signs():
    # Points left and right of a slanted segment, and a path through its vertex (unsure).
    segs = Segments.of_polygons([shapely.Polygon([(0, 0), (4, 1), (3, 5)])])
    first = np.zeros(3, np.intp)  # (0, 0) -> (4, 1), interior on its left
    left, sure = sides(segs, first, np.array([2.0, 2.0, 2.0]), np.array([1.0, 0.0, 0.5]))
    np.testing.assert_array_equal(left, [True, False, False])
    np.testing.assert_array_equal(sure, [True, True, False])  # (2, 0.5) is on the segment
    assert segs.left[0]
    one = np.ones(3)
    cross, unsure = crossing(
        np.array([2.0, 2.0, 0.0]),
        np.array([-1.0, -1.0, -1.0]),
        np.array([2.0, 5.0, 0.0]),
        np.array([2.0, -1.0, 1.0]),
        0 * one,
        0 * one,
        4 * one,
        one,
    )
    np.testing.assert_array_equal(cross, [True, False, False])
    np.testing.assert_array_equal(unsure, [False, False, True])  # through the vertex (0, 0)
