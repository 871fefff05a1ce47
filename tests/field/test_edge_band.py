"""The rasters' edge bands hold every cell an edge may cross, by distances computed apart."""

import numpy as np
import pytest
import shapely

from autolabel.field.band import SHIFT, draw_band, mark_vertices
from autolabel.field.crossing import polygon_segments
from autolabel.field.edgesides import MANY, EdgeSides

SIZE = 64
CENTRES = np.stack(np.meshgrid(np.arange(SIZE), np.arange(SIZE)), -1).reshape(-1, 2).astype(float)


def segment_distance(points, a, b):
    """Distance (N,) of points (N, 2) from the segment a-b (cells)."""
    ab = b - a
    den = float(ab @ ab)
    t = np.clip(((points - a) @ ab) / den, 0.0, 1.0) if den > 0 else np.zeros(len(points))
    return np.hypot(*(points - (a + t[:, None] * ab)).T)


def random_ring(rng):
    """A closed ring (K, 2) in cells, 1/256-cell vertices, sides from 0.05 to 40 cells."""
    scale = rng.choice([0.05, 0.4, 3.0, 12.0, 40.0])
    ring = [rng.uniform(20.0, 44.0, 2)]
    for _ in range(rng.integers(2, 7)):
        angle = rng.uniform(0.0, 2.0 * np.pi)
        step = scale * rng.uniform(0.05, 1.0) * np.array([np.cos(angle), np.sin(angle)])
        ring.append(np.clip(ring[-1] + step, 6.0, SIZE - 7.0))
    return np.rint(np.array(ring) * (1 << SHIFT)) / (1 << SHIFT)


def ring_distance(ring):
    """Distance of every cell centre from a closed ring."""
    ends = zip(ring, np.roll(ring, -1, axis=0), strict=True)
    return np.min([segment_distance(CENTRES, a, b) for a, b in ends], axis=0)


@pytest.mark.parametrize(("thin", "reach"), [(True, 0.99), (False, 1.49)])
def test_a_band_holds_every_cell_centre_near_its_edges(thin, reach):
    # A cell holds points on both sides of an edge only when its centre is within 0.71.
    rng = np.random.default_rng(11)
    for _ in range(150):
        ring = random_ring(rng)
        img = np.zeros((SIZE, SIZE), np.uint8)
        draw_band(img, [np.rint(ring * (1 << SHIFT)).astype(np.int32)], 7, thin)
        near = ring_distance(ring) < reach
        assert (img.ravel()[near] == 7).all()


def test_the_thin_band_is_narrower_than_the_wide_one():
    rng = np.random.default_rng(3)
    counts = {True: 0, False: 0}
    for _ in range(50):
        contour = [np.rint(random_ring(rng) * (1 << SHIFT)).astype(np.int32)]
        for thin in counts:
            img = np.zeros((SIZE, SIZE), np.uint8)
            draw_band(img, contour, 1, thin)
            counts[thin] += int(img.sum())
    assert counts[True] < 0.75 * counts[False]


def test_vertex_blocks_hold_every_centre_within_one_and_a_half_cells_and_clip_at_the_border():
    rng = np.random.default_rng(4)
    points = np.vstack([rng.uniform(-3.0, SIZE + 3.0, (200, 2)), [[0.5, 0.5], [-1.6, 10.0]]])
    img = np.zeros((SIZE, SIZE), np.int16)
    mark_vertices(img, np.rint(points * (1 << SHIFT)).astype(np.int32), MANY, SHIFT)
    d = np.min(np.hypot(*(CENTRES[:, None, :] - points[None, :, :]).transpose(2, 0, 1)), axis=1)
    assert (img.ravel()[d < 1.5] == MANY).all()
    assert (img.ravel()[d > 2.0 * np.sqrt(2.0)] == 0).all()


@pytest.mark.parametrize(("thin", "reach"), [(True, 0.99), (False, 1.49)])
def test_edge_sides_name_a_segment_only_where_no_other_comes_near(thin, reach):
    # Per label, a cell names its one segment, MANY, or none (-1); a segment within the
    # band's reach of a centre (0.71 is what exactness needs) must be the one named there,
    # or the cell MANY.
    rng = np.random.default_rng(8)
    for _ in range(25):
        polygons = []
        while len(polygons) < 3:
            ring = random_ring(rng)
            poly = shapely.make_valid(shapely.Polygon(ring))
            if isinstance(poly, shapely.Polygon) and poly.area > 1.0:
                polygons.append(poly)
        labels = [1, 2, 1]
        segments = [polygon_segments(g) for g in polygons]

        def to_pixels(x, y):
            return (
                np.rint(x * (1 << SHIFT)).astype(np.int32),
                np.rint(y * (1 << SHIFT)).astype(np.int32),
            )

        sides = EdgeSides.draw(segments, labels, (SIZE, SIZE), to_pixels, thin, SHIFT)
        a = np.column_stack([sides.x1, sides.y1])
        b = np.column_stack([sides.x2, sides.y2])
        pairs = zip(segments, labels, strict=True)
        group = np.concatenate([np.full(len(s[0]), lab) for s, lab in pairs])
        kept = np.concatenate([(s[0] != s[2]) | (s[1] != s[3]) for s in segments])
        group = group[kept]
        distance = np.stack([segment_distance(CENTRES, a[k], b[k]) for k in range(len(a))], 1)
        for one, label in zip(sides.one, sorted(set(labels)), strict=True):
            named = one.ravel()
            for k in np.flatnonzero(group == label):
                near = distance[:, k] < reach
                assert np.isin(named[near], [k, MANY]).all()
